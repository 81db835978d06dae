"""Every example script of the reference rps code, side by side with the harness (--as-rps).

Each example runs twice in its own process (``rps_side_by_side.py``): on the real code and on
``harness run --as-rps --rps-version REF --skip-startup``, both seeded with the same seed,
headless, without real-time waits, for at most ``STEPS`` steps.  The two runs must end the same
way (both reach the end or the step cap, or both raise the same exception type), with the same
error counts and the same poses at every step: to 1e-9 without a QP, to 1e-6 with one (the
rule set then solves the reference's QP with cvxopt at rps's settings).

The full table (every example × 0.0.0, v1-master, v2) is marked ``heavy``::

    python -m pytest tests/harness/test_harness_rps_examples.py -m heavy -p no:cacheprovider

and a representative subset runs in normal CI.  Everything skips without ../shared/data/rps.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
import _rps_refs as refs
from rps_side_by_side import compare

RUNNER = Path(__file__).with_name("rps_side_by_side.py")
STEPS = 600
SEED = 7

#: Examples that fail on the real code too (same exception on both sides, reported in
#: docs/utilities.md): the script's own bug.
FAILS_ON_REAL = {("consensus_fewer_errors", "v1"): "NameError"}

#: Measured differences that are not parity failures, with the reason (docs/utilities.md).
KNOWN_DIFFERENCES: dict[tuple[str, str], str] = {}


def _examples(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    return sorted(
        p
        for p in (folder / "rps" / "examples").rglob("*.py")
        if p.name not in ("__init__.py", "uni_ekf.py")
    )


V1_EXAMPLES = _examples(refs.V1_MASTER)
V2_EXAMPLES = _examples(refs.V2)
CASES = [(p, ref) for p in V1_EXAMPLES for ref in ("0.0.0", "v1-master")] + [
    (p, "v2") for p in V2_EXAMPLES
]
SUBSET = {
    ("si_go_to_point", "v1-master"),  # QP, ends by convergence (needs V1's forward-only mapping)
    ("uni_go_to_pose_hybrid", "0.0.0"),  # 2020 rules, hybrid controller, V1 pose aliasing
    ("go_to_pose_hybrid", "v2"),  # V2 names, V2 QP, V2 hybrid controller
}


def _uses_qp(script: Path) -> bool:
    text = script.read_text(encoding="utf-8", errors="replace")
    return "barrier" in text or "_solve_qp" in text


def _run(impl: str, ref: str, script: Path, out: Path, steps: int) -> dict:
    cmd = [sys.executable, str(RUNNER), impl, ref, str(SEED), str(out), str(script)]
    cmd += ["--max-steps", str(steps)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=1800, cwd=str(refs.REPO))
    return json.loads(out.read_text())


def _side_by_side(script: Path, ref: str, tmp_path: Path, steps: int = STEPS) -> dict:
    if ref == "0.0.0" and not refs.have_pip_rps():
        pytest.skip("rps 0.0.0 not installed")
    real, ours = tmp_path / "real.json", tmp_path / "ours.json"
    _run("real", ref, script, real, steps)
    _run("harness", ref, script, ours, steps)
    return compare(real, ours)


def _check(script: Path, ref: str, res: dict) -> None:
    name = script.stem
    line = "v2" if ref == "v2" else "v1"
    if (name, line) in FAILS_ON_REAL:
        assert res["real_status"] == res["harness_status"] == "error"
        want = FAILS_ON_REAL[(name, line)]
        assert res["real_error"].startswith(want) and res["harness_error"].startswith(want)
        return
    assert res["real_status"] != "error", res["real_error"]
    assert res["harness_status"] == res["real_status"], res
    assert res["harness_steps"] == res["real_steps"]
    if (name, line) in KNOWN_DIFFERENCES:
        pytest.xfail(KNOWN_DIFFERENCES[(name, line)])
    assert res["harness_errors"] == res["real_errors"]
    tol = 1e-6 if _uses_qp(script) else 1e-9
    assert res["max_pose_diff"] is not None and res["max_pose_diff"] <= tol, res["max_pose_diff"]


def _id(case) -> str:
    return f"{case[1]}-{case[0].stem}"


pytestmark = pytest.mark.skipif(not refs.have_shared(), reason="../shared/data/rps absent")


@pytest.mark.heavy
@pytest.mark.slow  # heavy implies slow: -m "not slow" replaces -m "not heavy"
@pytest.mark.parametrize("case", CASES, ids=_id)
def test_example_side_by_side(case, tmp_path):
    script, ref = case
    _check(script, ref, _side_by_side(script, ref, tmp_path))


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in CASES if (c[0].stem, c[1]) in SUBSET], ids=_id)
def test_example_side_by_side_subset(case, tmp_path):
    script, ref = case
    _check(script, ref, _side_by_side(script, ref, tmp_path, steps=250))


@pytest.mark.heavy
@pytest.mark.slow  # heavy implies slow: -m "not slow" replaces -m "not heavy"
@pytest.mark.parametrize("case", CASES, ids=_id)
def test_example_runs_to_the_end_on_the_harness(case, tmp_path):
    """Without a short step cap: the script ends (its loop, or the 20 000-step default)."""
    script, ref = case
    line = "v2" if ref == "v2" else "v1"
    res = _run("harness", ref, script, tmp_path / "h.json", 20_000)
    if (script.stem, line) in FAILS_ON_REAL:
        assert res["status"] == "error"
    else:
        assert res["status"] in ("ok", "step cap"), res["error"]
