"""Timing helper shared by the benchmark modules."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np


def measure(fn: Callable[[], object], *, repeat: int = 200, warmup: int = 20) -> dict:
    """Call ``fn`` ``warmup`` times untimed, then ``repeat`` times; return median/p95 in µs."""
    for _ in range(warmup):
        fn()
    samples = np.empty(repeat)
    clock = time.perf_counter
    for k in range(repeat):
        t0 = clock()
        fn()
        samples[k] = clock() - t0
    samples *= 1e6
    return {
        "median_us": float(np.median(samples)),
        "p95_us": float(np.percentile(samples, 95)),
        "n": int(repeat),
    }


def row(group: str, case: str, impl: str, stats: dict, target_us: float | None = None) -> dict:
    """One benchmark table row; a target is met when the median is at most ``target_us``."""
    out = {"group": group, "case": case, "impl": impl, **stats}
    if target_us is not None:
        out["target_us"] = float(target_us)
    return out


def verdict_of(r: dict) -> str | None:
    """``"pass"`` if the row's median met its target (median <= target_us), ``"FAIL"`` if not,
    ``None`` for a row without a target."""
    target = r.get("target_us")
    if target is None:
        return None
    return "pass" if r["median_us"] <= target else "FAIL"
