"""Mutation check: does the test suite catch a short list of plausible bugs?

Each named mutation is a textual replacement in one source file (or a few, applied together)
that must match exactly the stated number of times (once unless said otherwise) — if the code
has changed and a pattern no longer matches, the check stops with an error naming it instead of
silently testing nothing.  The repository (without .git and outputs) is copied to a temporary
folder; there, the tests of each mutation are first run on the unmodified copy (they must pass),
then with the mutation applied (they should fail: the mutation is *killed*; if they pass it
*survived*).  The working tree is never modified.

Usage (from the repository root; not part of CI)::

    python tools/mutation_check.py                    # every mutation, its own tests
    python tools/mutation_check.py --list             # names, files and default tests
    python tools/mutation_check.py --only checks-abs-boundary --only filter-nominal-strict
    python tools/mutation_check.py --tests tests/harness   # one test selection for all
    python tools/mutation_check.py --full             # the whole suite for every mutation
    python tools/mutation_check.py --no-baseline      # skip the unmodified-copy runs

Prints ``killed`` / ``SURVIVED`` per mutation and exits 1 if any survived (2 on a setup error:
a pattern not found, or tests failing before any mutation).  Hypothesis runs with the
``mutation`` profile of tests/conftest.py (derandomized like ``ci``, so a result does not depend
on the examples drawn, and without shrinking, which only slows a failing run down).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_IGNORE = shutil.ignore_patterns(
    ".git",
    "__pycache__",
    "*.pyc",
    ".hypothesis",
    ".pytest_cache",
    ".ruff_cache",
    "results",
    "out",
    "build",
    "dist",
    "*.egg-info",
)


@dataclass(frozen=True)
class Mutation:
    """``edits``: (file, old, new, count) replacements applied together."""

    name: str
    why: str
    edits: tuple[tuple[str, str, str, int], ...]
    tests: tuple[str, ...]
    extra: dict = field(default_factory=dict)


def _m(name, why, tests, *edits):
    return Mutation(name, why, tuple((f, o, n, c) for f, o, n, c in edits), tuple(tests))


SAFETY = "tests/formation/safety"
MUTATIONS: list[Mutation] = [
    _m(
        "filter-nominal-strict",
        "the nominal input accepted only when every row holds strictly (< for <=)",
        [f"{SAFETY}/test_safety_nominal_boundary.py", f"{SAFETY}/test_safety_filter.py"],
        (  # the numpy path and the compiled kernel's test, both
            "formation/safety/filter.py",
            "met = bool((lhs0 <= (problem.h if every else problem.h[idx])).all())",
            "met = bool((lhs0 < (problem.h if every else problem.h[idx])).all())",
            1,
        ),
        (
            "formation/safety/_kernels.py",
            "        if not v <= hc[q]:\n            ok = False\n    return 2 if ok else 1",
            "        if not v < hc[q]:\n            ok = False\n    return 2 if ok else 1",
            1,
        ),
    ),
    _m(
        "checks-abs-boundary",
        "the boundary check as |x| > x_max (only right for an arena centred on the origin)",
        ["tests/harness/test_harness_checks.py"],
        (
            "harness/checks.py",
            "out2 = (xy < self._lo) | (xy > self._hi)",
            "out2 = np.abs(xy) > self._hi",
            1,
        ),
    ),
    _m(
        "checks-collision-strict",
        "a collision only when the centres are strictly closer than the diameter",
        ["tests/harness/test_harness_checks.py"],
        (
            "harness/checks.py",
            "hit = dx * dx + dy * dy <= self._pair_limit",
            "hit = np.sqrt(dx * dx + dy * dy) < self.diameter",
            1,
        ),
    ),
    _m(
        "wheels-swapped-both-ways",
        "left and right wheel swapped in both conversions (the round trip still holds)",
        ["tests/harness/test_harness_unicycle.py"],
        (
            "robot_models/unicycle.py",
            "left = 1 / (2 * r) * (v2 - lw)\n    right = 1 / (2 * r) * (v2 + lw)",
            "left = 1 / (2 * r) * (v2 + lw)\n    right = 1 / (2 * r) * (v2 - lw)",
            1,
        ),
        (
            "robot_models/unicycle.py",
            "r / l * (dxdd[1, :] - dxdd[0, :])",
            "r / l * (dxdd[0, :] - dxdd[1, :])",
            1,
        ),
    ),
    _m(
        "wheels-diameter-for-radius",
        "the wheel diameter used as the radius in both conversions (round trip still holds)",
        ["tests/harness/test_harness_unicycle.py"],
        (
            "robot_models/unicycle.py",
            "r, l = wheel_radius, base_length",
            "r, l = 2 * wheel_radius, base_length",
            2,
        ),
    ),
    _m(
        "variables-swap-h1-h2",
        "h1 and h2 swapped in formation/variables.py (the fused controller has its own copy)",
        ["tests/formation/test_formation_controller.py"],
        (
            "formation/variables.py",
            "h1 = float(np.sum(P_b * P_db)) / c_s\n    h2 = float(np.sum(P_b * SP_db)) / c_s",
            "h2 = float(np.sum(P_b * P_db)) / c_s\n    h1 = float(np.sum(P_b * SP_db)) / c_s",
            1,
        ),
    ),
    _m(
        "controller-uncoupling-sign",
        "the sign of the 2ṡθ̇/s term of the uncoupling input (eq. (43), erratum §F.3)",
        ["tests/formation/test_formation_controller.py"],
        (
            "formation/controller.py",
            "rho = k1t * e_theta - 2.0 * s_dot * theta_dot / s",
            "rho = k1t * e_theta + 2.0 * s_dot * theta_dot / s",
            1,
        ),
    ),
    _m(
        "barrier-tangential-sign",
        "the tangential term v⊥(‖Ṗ‖² − v⊥²) of the exact pair row added instead of subtracted",
        [f"{SAFETY}/test_safety_barriers.py"],
        (
            "formation/safety/_braking.py",
            "rhs -= vperp * (vx * vx + vy * vy - vperp * vperp)",
            "rhs += vperp * (vx * vx + vy * vy - vperp * vperp)",
            1,
        ),
    ),
    _m(
        "velocity-face-factor",
        "the octagon's face distance v_max·cos(π/8) replaced by v_max",
        [f"{SAFETY}/test_safety_barriers.py"],
        (
            "formation/safety/velocity.py",
            "self.v_face = v_max * np.cos(np.pi / 8.0)",
            "self.v_face = v_max",
            1,
        ),
    ),
    _m(
        "metrics-speed-axis",
        "max_speed_mps as the norm over robots instead of over (x, y)",
        [
            "tests/experiments/test_exp_commands.py::"
            "test_saved_metrics_match_values_recomputed_from_the_raw_log"
        ],
        (
            "analysis/metrics.py",
            'out["max_speed_mps"] = float(np.max(np.linalg.norm(log["V"], axis=1)))',
            'out["max_speed_mps"] = float(np.max(np.linalg.norm(log["V"], axis=2)))',
            1,
        ),
    ),
    _m(
        "regress-tolerance-not-relative",
        "the golden comparison's relative tolerance not multiplied by |golden|",
        [
            "tests/analysis/test_analysis_regress.py",
            "tests/experiments/test_exp_commands.py::"
            "test_regress_against_the_committed_golden_passes_and_tolerances_bite",
        ],
        (
            "analysis/regress.py",
            "allowed = tol.abs + tol.rel * abs(float(g))",
            "allowed = tol.abs + tol.rel",
            1,
        ),
    ),
]


def _apply(tree: Path, m: Mutation) -> dict[Path, str]:
    """Apply ``m`` in ``tree``; return the original texts.  Raises LookupError on a mismatch."""
    originals: dict[Path, str] = {}
    for rel, old, new, count in m.edits:
        path = tree / rel
        if not path.is_file():
            raise LookupError(f"{m.name}: {rel} does not exist")
        text = originals.get(path, path.read_text(encoding="utf-8"))
        current = path.read_text(encoding="utf-8")
        originals.setdefault(path, text)
        found = current.count(old)
        if found != count:
            raise LookupError(
                f"{m.name}: expected {count} occurrence(s) of {old!r} in {rel}, found {found}; "
                "the code has changed: update the mutation in tools/mutation_check.py"
            )
        path.write_text(current.replace(old, new), encoding="utf-8")
    return originals


def _restore(originals: dict[Path, str]) -> None:
    for path, text in originals.items():
        path.write_text(text, encoding="utf-8")


def _pytest(tree: Path, tests: list[str], timeout: float) -> tuple[str, float, str]:
    env = dict(os.environ, HYPOTHESIS_PROFILE="mutation", MPLBACKEND="Agg", PYTHONPATH=str(tree))
    # serial (-n 0): with -x an xdist run stops with exit 2, which would read as an error
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-n", "0", "-p", "no:cacheprovider", *tests]
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", time.perf_counter() - t0, ""
    code = {0: "passed", 1: "failed", 2: "error"}.get(r.returncode, f"exit {r.returncode}")
    tail = "\n".join((r.stdout + r.stderr).strip().splitlines()[-3:])
    return code, time.perf_counter() - t0, tail


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", action="append", metavar="NAME", help="run only this mutation")
    ap.add_argument("--tests", nargs="+", help="test selection for every mutation")
    ap.add_argument("--full", action="store_true", help="run the whole suite per mutation")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmodified runs")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per pytest run [s]")
    args = ap.parse_args(argv)
    chosen = MUTATIONS
    if args.only:
        known = {m.name for m in MUTATIONS}
        unknown = [n for n in args.only if n not in known]
        if unknown:
            ap.error(f"unknown mutation(s) {unknown}; known: {sorted(known)}")
        chosen = [m for m in MUTATIONS if m.name in args.only]
    if args.list:
        for m in chosen:
            files = sorted({e[0] for e in m.edits})
            print(f"{m.name}: {m.why}\n    in {', '.join(files)}; tests: {' '.join(m.tests)}")
        return 0

    def selection(m: Mutation) -> list[str]:
        return [] if args.full else list(args.tests or m.tests)

    with tempfile.TemporaryDirectory(prefix="mutation-check-") as tmp:
        tree = Path(tmp) / "repo"
        shutil.copytree(ROOT, tree, ignore=_IGNORE)
        # every pattern must match before anything runs
        try:
            for m in chosen:
                _restore(_apply(tree, m))
        except LookupError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        probe = subprocess.run(
            [sys.executable, "-c", "import formation; print(formation.__file__)"],
            cwd=tree,
            env=dict(os.environ, PYTHONPATH=str(tree)),
            capture_output=True,
            text=True,
        )
        if not probe.stdout.strip().startswith(str(tree)):
            print(
                f"error: the copy does not import its own modules ({probe.stdout.strip()})",
                file=sys.stderr,
            )
            return 2
        if not args.no_baseline:
            seen: set[tuple[str, ...]] = set()
            for m in chosen:
                sel = tuple(selection(m))
                if sel in seen:
                    continue
                seen.add(sel)
                status, secs, tail = _pytest(tree, list(sel), args.timeout)
                print(
                    f"baseline {' '.join(sel) or '(full suite)'}: {status} ({secs:.0f} s)",
                    flush=True,
                )
                if status != "passed":
                    print(tail, file=sys.stderr)
                    print("error: the tests fail without any mutation", file=sys.stderr)
                    return 2
        survived = []
        for m in chosen:
            originals = _apply(tree, m)
            try:
                status, secs, tail = _pytest(tree, selection(m), args.timeout)
            finally:
                _restore(originals)
            verdict = "SURVIVED" if status == "passed" else f"killed ({status})"
            if status == "passed":
                survived.append(m.name)
            print(f"{m.name:32s} {verdict:24s} {secs:6.0f} s   {m.why}", flush=True)
    print(
        f"{len(chosen) - len(survived)} of {len(chosen)} mutation(s) killed"
        + (f"; survived: {', '.join(survived)}" if survived else "")
    )
    return 1 if survived else 0


if __name__ == "__main__":
    raise SystemExit(main())
