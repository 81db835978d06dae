"""Run the barrier property tests over a range of seeds, once, and report the worst case.

``python tools/check_barrier_seeds.py --seeds 20000`` evaluates, for seeds 0 … N−1 and every
barrier kind, the h / ḣ / row comparisons of ``tests/formation/safety/test_safety_barriers.py``
and prints, per kind, the number of seeds that fail and the largest |error| / bound seen (a
ratio ≤ 1 passes).  With ``--all-tests`` it also calls every other seed-driven property test of
that file directly (the function under ``@given``), counting failures.  Not part of CI: it is
the one-off check recorded in the tests' docstrings.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TEST_FILE = ROOT / "tests" / "formation" / "safety" / "test_safety_barriers.py"


def _load():
    sys.path.insert(0, str(ROOT))
    spec = importlib.util.spec_from_file_location("_barrier_tests", TEST_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ratios(t, kind, seed):
    P, V, U, obs = t._state(seed)
    barrier = t._make(kind)
    h, hdot = barrier.evaluate(P, V, U, t.ALPHA, obs)
    rows = barrier.rows(P, V, t.ALPHA, obs)
    ref = t._ref_values(kind, P, V, obs)
    cs = t._complex_step_hdot(kind, P, V, U, obs)
    tol_h, tol_hd = t._error_bounds(kind, P, V, U, obs)
    lhs = t._row_values(rows, U) - rows.rhs
    want = -rows.scale * (cs + t.GAIN[kind] * ref)
    tol_row = 2 * rows.scale * (tol_hd + t.GAIN[kind] * tol_h)
    return (
        float(np.max(np.abs(h - ref) / tol_h)),
        float(np.max(np.abs(hdot - cs) / tol_hd)),
        float(np.max(np.abs(lhs - want) / tol_row)),
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20000)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--all-tests", action="store_true")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")  # hypothesis: assume() outside a property test
    t = _load()
    seeds = range(args.start, args.start + args.seeds)
    t0 = time.perf_counter()
    failed = 0
    for kind in t.KINDS:
        worst = [0.0, 0.0, 0.0]
        where = [None, None, None]
        bad = 0
        for seed in seeds:
            r = _ratios(t, kind, seed)
            bad += max(r) > 1.0
            for k in range(3):
                if r[k] > worst[k]:
                    worst[k], where[k] = r[k], seed
        failed += bad
        print(
            f"{kind:12s} failing seeds {bad:5d}   max |err|/bound: h {worst[0]:.3g} (seed "
            f"{where[0]}), hdot {worst[1]:.3g} (seed {where[1]}), row {worst[2]:.3g} "
            f"(seed {where[2]})",
            flush=True,
        )
    if args.all_tests:
        tests = {
            "test_safety_paper_form_drops_exactly_the_tangential_term": (
                ["collision", "obstacle", "overstretch"],
                [{}],
            ),
            "test_safety_sampled_rows_tend_to_continuous_condition": ([None], [{}]),
            "test_safety_sampled_rows_guarantee_the_zoh_decrease": (
                ["collision", "obstacle", "sheet", "overstretch", "arena"],
                [{"dt": 0.01}, {"dt": 0.033}],
            ),
        }
        from hypothesis.errors import UnsatisfiedAssumption

        for name, (kinds, extras) in tests.items():
            inner = getattr(t, name).hypothesis.inner_test
            for kind in kinds:
                for extra in extras:
                    bad = skipped = 0
                    for seed in seeds:
                        kw = dict(extra, seed=seed)
                        if kind is not None:
                            kw["kind"] = kind
                        try:
                            inner(**kw)
                        except UnsatisfiedAssumption:
                            skipped += 1
                        except AssertionError:
                            bad += 1
                    failed += bad
                    print(
                        f"{name}[{kind}]{extra or ''}: failing seeds {bad} "
                        f"(assumption not met: {skipped})",
                        flush=True,
                    )
    print(
        f"{failed} failure(s) over seeds {seeds.start}..{seeds.stop - 1} "
        f"in {time.perf_counter() - t0:.0f} s"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
