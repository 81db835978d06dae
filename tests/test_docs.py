"""Every code block and command of README.md and docs/*.md runs.

What runs is decided by the block's language tag, so the test follows the docs as they change:

- fenced ```` ```python ```` / ```` ```py ```` blocks are executed, each in a fresh namespace, in a
  temporary working folder (shared by the blocks and commands of one document, in order);
- fenced ```` ```bash ```` / ``sh`` / ``shell`` / ``console`` blocks, and the lines of indented
  (4-space) code blocks that start with a command word of :data:`COMMAND_WORDS`, are run with
  bash, one logical line (``\\``-continuations joined) at a time, in that folder; ``harness`` and
  ``python`` there mean ``sys.executable -m harness`` / ``sys.executable`` on this checkout;
- untagged fences and ```` ```text ```` (synopses, sample output) are not run.

Exceptions, each with its reason, are the lists below; keep them short:

- :data:`SKIP`: commands that cannot run inside the test suite (installing the package into the
  running environment, the test suite itself, Docker, a second interpreter from the network).
  A skipped part of a ``a && b`` line is replaced by ``true`` and the rest runs.
- :data:`SLOW`: commands and blocks that run whole experiments; they run in the full suite (CI)
  and are marked ``slow``, so ``pytest -m "not slow"`` leaves them out.
- :data:`PLACEHOLDERS`: files the docs name as an example of the user's own (``my_script.py``)
  are created in the working folder before the document's first command.
- :data:`KNOWN_BROKEN`: a block that fails today for a reason recorded there; strict ``xfail``,
  so the entry must be removed once the document is fixed.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

PYTHON_TAGS = {"python", "py", "python3"}
SHELL_TAGS = {"bash", "sh", "shell", "console"}
COMMAND_WORDS = ("harness", "python", "python3", "pip", "pytest", "docker", "cd")

#: (regex on one ``&&`` part of a command, reason): never run here.
SKIP = [
    (r"^pip install\b", "installs the package into the running environment (.ci/run does it)"),
    (r"^(HYPOTHESIS_PROFILE=\S+ )?pytest\b", "the test suite itself"),
    (r"^python tools/mutation_check\.py\b", "runs the test suite once per planted bug (minutes)"),
    (r"^for i in .*\bpytest\b", "runs the test files 20 times (about half an hour)"),
    (r"^docker\b", "needs Docker; tests/experiments/test_exp_docker.py checks the Dockerfile"),
    (
        r"^harness regress$",
        "the same comparison with analysis/golden runs in pytest "
        "(tests/experiments/test_exp_determinism.py)",
    ),
    (
        r"^(python3\.10 -m venv|~/robotarium-py310/)",
        "a Python 3.10 interpreter and packages from the network; tests/export runs this check "
        "when ROBOTARIUM_SERVER_PYTHON is set",
    ),
]

#: (regex on a command or on a python block's text, reason): run only in the full suite.
SLOW = [
    (r"^harness (reproduce|regress)\b", "runs every registered experiment"),
    (r"^harness run fig[0-9]", "runs a whole experiment"),
    (r"^harness run .*\.py\b", "a script run in a new process (tests/harness runs scripts)"),
    (r"^harness bench\b", "runs the benchmarks"),
    (r"^harness sweep\b", "runs an experiment many times (shortened: FAST_VARIANTS)"),
    (r"run_sweep\(", "runs a sweep of 6 short experiments"),
    (r"^python -m harness\.export\.rps_runner\b", "runs an exported experiment on rps"),
    (r"^harness export\b", "a whole export in a new process (2-3 s of CPU each)"),
    (r"export_experiment\(", "a whole export (the fast subset has tests/export)"),
]


#: (regex on a python block's text, reason): needs software or hardware this machine has not;
#: the block is compiled (its syntax checked), not executed.
COMPILE_ONLY = [
    (r"from dask_jobqueue import", "starts batch jobs on a Slurm/PBS cluster (docs/sweeps.md)"),
]


#: a faster but equivalent variant of an expensive command: (regex, replacement).
def _fast_sweep(m: re.Match) -> str:
    """A documented sweep cut to one seed, 0.5 s runs and at most 2 random draws."""
    args = re.sub(r"\s--seeds\s+\S+", "", m.group(1))
    args = re.sub(r"--count\s+\d+", "--count 2", args)
    return f"harness sweep{args} --seeds 0:1 --set duration_s=0.5 --jobs 1 --quiet"


FAST_VARIANTS = [
    (r"^harness bench\b(?!.*--quick)", "harness bench --quick"),
    (r"^harness sweep\b(.*)$", _fast_sweep),
]

#: (document name, regex the block's text matches): reason.  Strict xfail.
KNOWN_BROKEN: dict[tuple[str, str], str] = {}

MY_SCRIPT = """\
import numpy as np
from harness.robotarium import Robotarium

r = Robotarium(number_of_robots=3, show_figure=True, sim_in_real_time=True)
for _ in range(20):
    r.get_poses()
    r.set_velocities(np.arange(3), np.full((2, 3), 0.05))
    r.step()
r.call_at_scripts_end()
"""

RPS_SCRIPT = """\
import numpy as np
import rps.robotarium as robotarium
from rps.utilities.transformations import create_si_to_uni_mapping

r = robotarium.Robotarium(number_of_robots=3, show_figure=True, sim_in_real_time=True)
si_to_uni_dyn, uni_to_si_states = create_si_to_uni_mapping()
for _ in range(20):
    x = r.get_poses()
    r.set_velocities(np.arange(3), si_to_uni_dyn(np.full((2, 3), 0.05), x))
    r.step()
r.call_at_scripts_end()
"""


def _my_config(folder: Path) -> None:
    # a user's copy of a registered config, shortened
    text = (ROOT / "experiments" / "configs" / "fig3-obstacles-v1.yaml").read_text()
    (folder / "my-config.yaml").write_text(text)


PLACEHOLDERS = {
    "my_script.py": lambda folder: (folder / "my_script.py").write_text(MY_SCRIPT),
    "unmodified_rps_script.py": lambda f: (f / "unmodified_rps_script.py").write_text(RPS_SCRIPT),
    "my-config.yaml": _my_config,
}


# ----------------------------------------------------------------------------------- parsing


@dataclass(frozen=True)
class Snippet:
    doc: Path
    line: int  # 1-based line of the first code line
    kind: str  # "python" | "shell"
    text: str

    @property
    def id(self) -> str:
        first = self.text.strip().splitlines()[0] if self.text.strip() else ""
        return f"{self.doc.name}:{self.line}:{first[:50]}"


_FENCE = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})\s*(?P<info>[^`]*)$")


def parse(doc: Path) -> list[Snippet]:
    """The runnable snippets of one Markdown document, in document order."""
    lines = doc.read_text(encoding="utf-8").splitlines()
    out: list[Snippet] = []
    i = 0
    prev_blank = True
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if m:
            indent, fence = len(m["indent"]), m["fence"]
            tag = (m["info"].split() or [""])[0].lower()
            body, j = [], i + 1
            while j < len(lines):
                close = _FENCE.match(lines[j])
                if (
                    close
                    and close["fence"][0] == fence[0]
                    and len(close["fence"]) >= len(fence)
                    and not close["info"].strip()
                ):
                    break
                body.append(lines[j][indent:] if lines[j][:indent].strip() == "" else lines[j])
                j += 1
            text = "\n".join(body) + "\n"
            if tag in PYTHON_TAGS:
                out.append(Snippet(doc, i + 2, "python", text))
            elif tag in SHELL_TAGS:
                out.extend(_commands(doc, i + 2, body))
            i, prev_blank = j + 1, False
            continue
        if prev_blank and lines[i].startswith("    ") and lines[i].strip():
            # an indented code block: its command lines
            j = i
            while j < len(lines) and (lines[j].startswith("    ") or not lines[j].strip()):
                j += 1
            block = [line[4:] for line in lines[i:j]]
            out.extend(
                s
                for s in _commands(doc, i + 1, block)
                if s.text.split(maxsplit=1)[0] in COMMAND_WORDS
            )
            i, prev_blank = j, False
            continue
        prev_blank = not lines[i].strip()
        i += 1
    return out


def _commands(doc: Path, first_line: int, body: list[str]) -> list[Snippet]:
    out, k = [], 0
    while k < len(body):
        start, text = k, body[k]
        while text.rstrip().endswith("\\") and k + 1 < len(body):
            k += 1
            text = text.rstrip()[:-1].rstrip() + " " + body[k].strip()
        k += 1
        text = text.strip()
        if text.startswith("$ "):
            text = text[2:]
        if text and not text.startswith("#"):
            out.append(Snippet(doc, first_line + start, "shell", text))
    return out


def _strip_comment(command: str) -> str:
    """The command without a trailing ``# comment`` (outside quotes)."""
    # find the first '#' that starts a word and is not inside quotes
    quote = None
    for pos, ch in enumerate(command):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (pos == 0 or command[pos - 1].isspace()):
            return command[:pos].rstrip()
    return command.rstrip()


def _match(rules, text):
    for pattern, reason in rules:
        if re.search(pattern, text, flags=re.MULTILINE):
            return reason
    return None


def _snippets() -> list:
    params = []
    for doc in DOCUMENTS:
        for s in parse(doc):
            marks = []
            if s.kind == "shell":
                parts = [p.strip() for p in _strip_comment(s.text).split("&&")]
                slow = next((r for p in parts if (r := _match(SLOW, p))), None)
            else:
                slow = _match(SLOW, s.text)
            if slow:
                marks.append(pytest.mark.slow)
            for (name, pattern), reason in KNOWN_BROKEN.items():
                if doc.name == name and re.search(pattern, s.text):
                    marks.append(pytest.mark.xfail(strict=True, reason=reason))
            params.append(pytest.param(s, id=s.id, marks=marks))
    return params


# ----------------------------------------------------------------------------------- running


@pytest.fixture(scope="module")
def workdirs(tmp_path_factory):
    """One working folder per document (its snippets run there in order)."""
    made: dict[str, Path] = {}

    def get(doc: Path) -> Path:
        if doc.name not in made:
            folder = tmp_path_factory.mktemp(doc.stem)
            for make in PLACEHOLDERS.values():
                make(folder)
            made[doc.name] = folder
        return made[doc.name]

    return get


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["MPLBACKEND"] = "Agg"
    return env


def _shell(command: str, cwd: Path) -> subprocess.CompletedProcess:
    parts = []
    skipped = []
    for part in _strip_comment(command).split("&&"):
        part = part.strip()
        reason = _match(SKIP, part)
        if reason:
            skipped.append(f"{part!r}: {reason}")
            parts.append("true")
            continue
        for pattern, replacement in FAST_VARIANTS:
            part = re.sub(pattern, replacement, part)
        parts.append(part)
    if all(p == "true" for p in parts):
        pytest.skip("; ".join(skipped))
    py = shlex.quote(sys.executable)
    prelude = f'harness() {{ {py} -m harness "$@"; }}\npython() {{ {py} "$@"; }}\nset -e\n'
    return subprocess.run(
        ["bash", "-c", prelude + " && ".join(parts)],
        cwd=cwd,
        env=_env(),
        capture_output=True,
        text=True,
        timeout=1200,
        check=False,
    )


@pytest.mark.parametrize("snippet", _snippets())
def test_doc_snippet_runs(snippet: Snippet, workdirs, monkeypatch):
    cwd = workdirs(snippet.doc)
    if snippet.kind == "shell":
        out = _shell(snippet.text, cwd)
        assert out.returncode == 0, (
            f"{snippet.id}: `{snippet.text}` exited {out.returncode}\n"
            f"--- stdout\n{out.stdout[-3000:]}\n--- stderr\n{out.stderr[-3000:]}"
        )
        return
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(sys, "argv", [str(snippet.doc)])
    code = compile(snippet.text, f"{snippet.doc}:{snippet.line}", "exec")
    if any(re.search(pattern, snippet.text) for pattern, _ in COMPILE_ONLY):
        return
    namespace = {"__name__": "__doc_snippet__"}
    try:
        exec(code, namespace)
    finally:
        import matplotlib.pyplot as plt

        plt.close("all")


# ----------------------------------------------------------------------------------- the parser


def test_parser_finds_tagged_fences_indented_commands_and_skips_text(tmp_path):
    doc = tmp_path / "d.md"
    doc.write_text(
        textwrap.dedent(
            """\
            # Title

                harness list          # an indented command
                (m I + h L) v = f     # an indented formula: not a command

            1. In a list:

               ```bash
               harness export a --target v1 \\
                   --out b
               # a comment line
               ```

            ```python
            x = 1
            ```

            ```
            harness run SCRIPT.py [--physics]
            ```

            ```text
            harness run: error: sample output
            ```
            """
        )
    )
    got = [(s.kind, s.line, s.text.strip()) for s in parse(doc)]
    assert got == [
        ("shell", 3, "harness list          # an indented command"),
        ("shell", 9, "harness export a --target v1 --out b"),
        ("python", 15, "x = 1"),
    ]
    assert _strip_comment("harness list   # note") == "harness list"
    assert _strip_comment("harness run x --set 'a=#1'") == "harness run x --set 'a=#1'"


def test_every_document_has_its_snippets_found():
    # a guard against the parser silently finding nothing (e.g. after a format change)
    found = {doc.name: parse(doc) for doc in DOCUMENTS}
    assert any(s.kind == "python" for s in found["README.md"])
    assert any(s.text.startswith("harness list") for s in found["README.md"])
    for name in ("formation.md", "harness.md", "safety.md", "sheet.md", "utilities.md"):
        assert any(s.kind == "python" for s in found[name]), name


def test_known_broken_entries_still_match_a_block():
    for (name, pattern), _reason in KNOWN_BROKEN.items():
        doc = next(d for d in DOCUMENTS if d.name == name)
        assert any(re.search(pattern, s.text) for s in parse(doc)), (name, pattern)
