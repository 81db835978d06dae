"""Check the ARAP closed-form rotation against its error bound on adversarial covariances, once.

``python tools/polar_error_sweep.py [--cases 40000] [--seed 0]`` draws flat covariances
``S = [a₀; a₁; 0]`` with entries in [-2, 2] whose rows are nearly parallel (a₁ = c a₀ + d with
|d| from 1e-8 to 1, so κ = σ₁/σ₂ spans 1 to 1e8), some rounded to integers or to four decimals
and some with exact zeros, computes ``best_rotations(S, method="polar")`` and prints, per decade
of κ, the largest |RᵀR − I| and its ratio to the bound ``_polar_error_bound`` of
``tests/robot_models/test_sheet_arap.py`` (a ratio ≤ 1 passes), and the largest |Δ tr(R S)|
against the SVD's maximizer.  Exits 1 if any case exceeds the bound.  Not part of CI: the
one-off check recorded in the test's docstring.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TEST_FILE = ROOT / "tests" / "robot_models" / "test_sheet_arap.py"


def _bound():
    sys.path.insert(0, str(ROOT))
    spec = importlib.util.spec_from_file_location("_arap_tests", TEST_FILE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod._polar_error_bound


def _cases(rng: np.random.Generator, k: int) -> np.ndarray:
    a0 = rng.uniform(-2.0, 2.0, (k, 3))
    mode = rng.integers(0, 4, k)
    a0[mode == 1] = np.round(a0[mode == 1])
    d = rng.normal(size=(k, 3)) * 10.0 ** rng.uniform(-8.0, 0.0, (k, 1))
    d[mode == 2] = np.round(d[mode == 2] * 1e4) / 1e4
    a0[mode == 3, rng.integers(0, 3)] = 0.0
    a1 = np.clip(a0 * rng.uniform(-1.5, 1.5, (k, 1)) + d, -2.0, 2.0)
    s = np.zeros((k, 3, 3))
    s[:, 0], s[:, 1] = a0, a1
    return s


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=40000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    from robot_models.sheet.arap import best_rotations

    bound = _bound()
    rng = np.random.default_rng(args.seed)
    kappa, err, ratio, dtr = [], [], [], []
    for start in range(0, args.cases, 500):
        s = _cases(rng, min(500, args.cases - start))
        r = best_rotations(s, method="polar")
        rs = best_rotations(s, method="svd")
        sv = np.linalg.svd(s, compute_uv=False)
        e = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max(axis=(1, 2))
        e = np.maximum(e, np.abs(np.linalg.det(r) - 1.0))
        b = np.array([bound(x) for x in sv])
        kappa.append(sv[:, 0] / np.maximum(sv[:, 1], 1e-300))
        err.append(e)
        ratio.append(e / b)
        dtr.append(np.abs(np.einsum("kij,kji->k", r, s) - np.einsum("kij,kji->k", rs, s)))
    kappa, err, ratio, dtr = (np.concatenate(x) for x in (kappa, err, ratio, dtr))
    print(f"{args.cases} covariances, seed {args.seed}")
    print("kappa decade      cases   max |RtR-I|, |det-1|   max ratio to bound   max |d tr|")
    for lo in 10.0 ** np.arange(0, 9):
        m = (kappa >= lo) & (kappa < 10 * lo)
        if m.any():
            print(
                f"[{lo:7.0e}, {10 * lo:7.0e})  {int(m.sum()):6d}   {err[m].max():20.3e}"
                f"   {ratio[m].max():18.3f}   {dtr[m].max():10.3e}"
            )
    worst = float(ratio.max())
    print(f"largest ratio to the bound: {worst:.3f} ({'pass' if worst <= 1.0 else 'FAIL'})")
    return 0 if worst <= 1.0 else 1


if __name__ == "__main__":
    sys.exit(main())
