"""Python 3.10 grammar and newer-stdlib checks of generated files."""

from __future__ import annotations

import pytest

from formation.errors import ExportError
from harness.export import check_python310


def test_valid_310_code_passes():
    src = (
        "from __future__ import annotations\n"
        "def f(x: int | None) -> list[int]:\n"
        "    match x:\n"
        "        case None:\n"
        "            return []\n"
        "    with (open('a') as a, open('b') as b):\n"
        "        pass\n"
        "    return [x]\n"
    )
    check_python310({"main.py": src})


@pytest.mark.parametrize(
    "src, line, what",
    [
        ("try:\n    pass\nexcept* ValueError:\n    pass\n", 4, "not valid Python 3.10 syntax"),
        ("def f[T](x: T) -> T:\n    return x\n", 1, "not valid Python 3.10 syntax"),
        ("from typing import Self\n", 1, "'typing.Self' needs Python 3.11"),
        ("import datetime\nnow = datetime.UTC\n", 2, "'datetime.UTC' needs Python 3.11"),
        (
            "import itertools as it\nb = it.batched([1], 1)\n",
            2,
            "'itertools.batched' needs Python 3.12",
        ),
        ("raise ExceptionGroup('x', [ValueError()])\n", 1, "'builtins.ExceptionGroup' needs"),
    ],
)
def test_newer_python_is_refused(src, line, what):
    with pytest.raises(ExportError, match=rf"main\.py:{line}: {what}"):
        check_python310({"main.py": src})


def test_local_name_shadowing_a_builtin_is_not_flagged():
    check_python310({"m.py": "from mylib import ExceptionGroup\nExceptionGroup()\n"})


# ------------------------------------------- the independent 3.10 check used on exported files


def _py310():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "py310_syntax", Path(__file__).with_name("py310_syntax.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


NEWER = {
    "except-star": "try:\n    pass\nexcept* ValueError:\n    pass\n",
    "type-statement": "type Point = tuple[float, float]\n",
    "generic-function": "def f[T](x: T) -> T:\n    return x\n",
    "generic-class": "class Box[T]:\n    pass\n",
    "star-subscript": "a = b[*c]\n",
    "star-subscript-tuple": "a = b[1, *c]\n",
    "star-args-annotation": "def f(*args: *Ts):\n    pass\n",
    "fstring-same-quotes": 'x = f"{"a"}"\n',
    "fstring-nested-same-quotes": "x = f'{f'{1}'}'\n",
    "fstring-backslash": "x = f\"{'\\\\n'.join(y)}\"\n",
    "fstring-comment": 'x = f"""{1 # one\n}"""\n',
    "fstring-line-break": 'x = f"{1 +\n 2}"\n',
}
VALID_310 = (
    "from __future__ import annotations\n"
    "def f(x: int | None, *args: int) -> list[int]:\n"
    "    match x:\n"
    "        case None:\n"
    "            return []\n"
    "    with (open('a') as a, open('b') as b):\n"
    "        pass\n"
    "    y = {'k': 1}\n"
    "    s = f\"{y['k']!r:>{x}} {f'{x}'} {x=}\"\n"
    "    t = f'''{\"a\" + 'b'}'''\n"
    "    return [x, *args][1:2]\n"
)


@pytest.mark.parametrize("name", sorted(NEWER))
def test_independent_310_scan_refuses_newer_syntax(name):
    py = _py310()
    assert py.scan({"m.py": NEWER[name]}), name


def test_independent_310_scan_accepts_310_code():
    assert _py310().scan({"m.py": VALID_310}) == []


def test_a_real_python_310_agrees_with_the_samples():
    py = _py310()
    exe = py.find_python310()
    if exe is None:
        pytest.skip("no Python 3.10 interpreter installed (set $PYTHON310 to use one)")
    assert py.compile_with_python310({"ok.py": VALID_310}, exe) == []
    problems = py.compile_with_python310({f"{k}.py": v for k, v in NEWER.items()}, exe)
    assert sorted(p.split(".py:")[0] for p in problems) == sorted(NEWER)
