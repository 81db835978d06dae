"""Is this source valid Python 3.10 syntax?  Two methods, independent of harness.export.

1. :func:`compile_with_python310` compiles every file in a real Python 3.10 interpreter when one
   is found (``$PYTHON310``, ``python3.10`` on PATH, a pyenv 3.10 install); exact.
2. :func:`scan` otherwise: the running interpreter parses the file (anything it cannot parse is
   refused), then the tree and tokens are searched for each construct added after 3.10:
   ``except*`` (3.11, PEP 654), star-unpacking in subscripts and ``*args: *Ts`` (3.11, PEP 646),
   ``type`` statements and type parameter lists (3.12, PEP 695), and the f-strings that PEP 701
   (3.12) allows and 3.10 refuses (a quote of the enclosing f-string reused inside it, a
   backslash or a comment in a replacement field, a line break in a single-quoted one).

``ast.parse(feature_version=(3, 10))`` is not used: it is documented as best-effort and does not
reject every newer construct.  Standard library only, so that any interpreter can run it.
"""

from __future__ import annotations

import ast
import glob
import io
import json
import os
import shutil
import subprocess
import sys
import tokenize

_COMPILE_ALL = (
    "import json, sys\n"
    "out = []\n"
    "for name, src in json.load(sys.stdin).items():\n"
    "    try:\n"
    "        compile(src, name, 'exec', dont_inherit=True)\n"
    "    except SyntaxError as e:\n"
    "        out.append(f'{name}:{e.lineno}: {e.msg}')\n"
    "print(json.dumps([list(sys.version_info[:2]), out]))\n"
)


def find_python310() -> str | None:
    """Path of a working Python 3.10 interpreter, or None."""
    candidates = [os.environ.get("PYTHON310"), shutil.which("python3.10")]
    root = os.environ.get("PYENV_ROOT", os.path.expanduser("~/.pyenv"))
    candidates += sorted(glob.glob(os.path.join(root, "versions", "3.10*", "bin", "python3.10")))
    candidates += ["/usr/bin/python3.10", "/usr/local/bin/python3.10"]
    for exe in candidates:
        if not exe or not os.path.exists(exe):
            continue
        try:
            r = subprocess.run(
                [exe, "-c", "import sys; print(sys.version_info[:2] == (3, 10))"],
                capture_output=True,
                text=True,
                timeout=30,
            )
        except (OSError, subprocess.SubprocessError):
            continue
        if r.returncode == 0 and r.stdout.strip() == "True":
            return exe
    return None


def compile_with_python310(files: dict[str, str], exe: str) -> list[str]:
    """Problems (``file:line: message``) found by compiling ``files`` with Python 3.10."""
    r = subprocess.run(
        [exe, "-c", _COMPILE_ALL],
        input=json.dumps(files),
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    version, problems = json.loads(r.stdout)
    assert version == [3, 10], version
    return problems


def _fstring_problems(name: str, src: str) -> list[str]:
    """PEP 701 f-strings (tokenized as FSTRING_START … FSTRING_END from 3.12 on)."""
    if not hasattr(tokenize, "FSTRING_START"):
        return []  # before 3.12 the running parser itself refuses them
    out = []
    stack: list[str] = []  # quotes of the enclosing f-strings

    def quote(s: str) -> str:
        s = s.lstrip("rRbBuUfF")
        return s[:3] if s[:3] in ('"""', "'''") else s[:1]

    def clashes(q: str) -> bool:
        # inside f"…" any " ends the literal in 3.10; inside f"""…""" only """ does
        return any(q[0] == o[0] and (len(o) == 1 or len(q) == 3) for o in stack)

    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        line = tok.start[0]
        if tok.type == tokenize.FSTRING_START:
            if stack and clashes(quote(tok.string)):
                out.append(f"{name}:{line}: f-string reuses an enclosing f-string's quote")
            stack.append(quote(tok.string))
        elif tok.type == tokenize.FSTRING_END:
            stack.pop()
        elif stack:
            if tok.type == tokenize.STRING:
                if clashes(quote(tok.string)):
                    out.append(f"{name}:{line}: string reuses an enclosing f-string's quote")
                if "\\" in tok.string:
                    out.append(f"{name}:{line}: backslash in an f-string replacement field")
            elif tok.type == tokenize.COMMENT:
                out.append(f"{name}:{line}: comment in an f-string replacement field")
            elif tok.type == tokenize.NL and len(stack[-1]) == 1:
                out.append(f"{name}:{line}: line break in a single-quoted f-string")
    return out


def scan(files: dict[str, str]) -> list[str]:
    """Problems found by parsing with the running interpreter and searching for newer syntax."""
    out = []
    for name in sorted(files):
        src = files[name]
        try:
            tree = ast.parse(src, filename=name)
        except SyntaxError as e:
            out.append(
                f"{name}:{e.lineno}: {e.msg} (Python {sys.version_info[0]}."
                f"{sys.version_info[1]} cannot parse it)"
            )
            continue
        for node in ast.walk(tree):
            line = getattr(node, "lineno", "?")
            kind = type(node).__name__
            if kind == "TryStar":
                out.append(f"{name}:{line}: except* (Python 3.11)")
            elif kind == "TypeAlias":
                out.append(f"{name}:{line}: type statement (Python 3.12)")
            elif getattr(node, "type_params", None):
                out.append(f"{name}:{line}: type parameter list (Python 3.12)")
            elif isinstance(node, ast.Subscript) and (
                isinstance(node.slice, ast.Starred)
                or (
                    isinstance(node.slice, ast.Tuple)
                    and any(isinstance(e, ast.Starred) for e in node.slice.elts)
                )
            ):
                out.append(f"{name}:{line}: star-unpacking in a subscript (Python 3.11)")
            elif isinstance(node, ast.arguments) and node.vararg is not None:
                if isinstance(node.vararg.annotation, ast.Starred):
                    out.append(f"{name}:{line}: *args: *Ts annotation (Python 3.11)")
        out.extend(_fstring_problems(name, src))
    return out


if __name__ == "__main__":  # python py310_syntax.py FILE...: scan with this interpreter
    paths = sys.argv[1:]
    found = scan({p: open(p, encoding="utf-8").read() for p in paths})
    print("\n".join(found) or "no newer syntax found")
    raise SystemExit(1 if found else 0)
