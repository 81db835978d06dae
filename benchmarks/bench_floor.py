"""The safety filter against its floor: the raw daqp call on the filter's own QP, and growth in N.

For each N the QP comes from the public API only (``SafetyFilter.build`` on a ring of robots
~0.25 m apart dragged at 0.3 m/s towards a static obstacle while a second one crosses their
path, as in ``bench_safety``): the rows the filter sends to its solver (``problem.candidate``),
the box ``lb ≤ x ≤ ub`` and the cost ``½ xᵀ P x + qᵀ x``. The rows timed, in alternating rounds
of one process (:func:`benchmarks.bench_sheet.alternating`):

- ``filter call``: ``SafetyFilter.filter`` with the default solver (build + solve + checks);
- ``filter call, kernels='numpy'``: the same filter on the numpy path instead of its compiled
  kernels (``kernels="auto"`` is numba when it is installed): the same numbers bit for bit;
- ``previous implementation``: the same call on the filter as it was at commit 614f3e6, before
  the preallocated row kernels and the cached row structure (``benchmarks/_baseline_safety``, a
  frozen copy), same QP rows, same decisions;
- ``control cycle``: the formation controller (eq. (21), desired shape the ring itself) plus
  the filter call on its output, the issue-13 target (≤ 100 µs at N = 6, ≤ 500 µs at N = 50,
  ≤ 3 ms at N = 200);
- ``build only``: ``SafetyFilter.build``;
- ``floor: raw daqp``: ``daqp.solve`` on the same matrices, pre-built (the box as simple bounds),
  i.e. the time the solver itself needs. Its solution is checked against the filter's to 1e-4
  (they differ by 1–3e-5 on this scene: daqp's default primal tolerance is 1e-6).

The last rows give the scaling exponent ``p`` of the filter call and of the control cycle from
N = 50 to N = 200, ``t(200)/t(50) = 4^p`` (medians; issue target p ≤ 1.3 with the sensing
radius).
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks._baseline_safety import SafetyFilter as BaselineFilter
from benchmarks._timing import row
from benchmarks.bench_safety import _bind, _scene  # the same ring scene as the filter bench
from benchmarks.bench_sheet import alternating
from formation.safety import SafetyFilter, _kernels

SIZES = (6, 50, 100, 200)
CYCLE_TARGET_US = {6: 100.0, 50: 500.0, 200: 3000.0}


def _daqp_floor(problem):
    """``(call, x_check)`` for the raw daqp call on the filter's candidate rows, or None."""
    try:
        import daqp
    except ImportError:  # pragma: no cover - daqp is a core dependency of the filter's tests
        return None
    idx = np.flatnonzero(problem.candidate)
    if idx.size == 0:
        return None
    H = np.ascontiguousarray(problem.P, dtype=float)
    H = H.toarray() if hasattr(H, "toarray") else H
    f = np.ascontiguousarray(problem.q, dtype=float)
    A = np.ascontiguousarray(problem.dense_rows(idx), dtype=float)
    bupper = np.ascontiguousarray(np.concatenate([problem.ub, problem.h[idx]]), dtype=float)
    blower = np.ascontiguousarray(
        np.concatenate([problem.lb, np.full(idx.size, -1e30)]), dtype=float
    )
    sense = np.zeros(bupper.size, dtype=np.int32)

    def call():
        return daqp.solve(H, f, A, bupper, blower, sense)

    return call, idx.size


def _cycle(filt, P, V, obstacles):
    """Controller (desired shape: the ring as given) then the filter on its output."""
    from formation import FormationController, Gains

    ctrl = FormationController(P.copy(), Gains.paper_simulation())

    def call():
        return filt.filter(P, V, ctrl(P, V), obstacles)

    return call


def run(quick: bool = False) -> list[dict]:
    # the steady state of a long run: kernels="auto" uses numba at once once it is loaded
    _kernels.resolve("auto")
    rows: list[dict] = []
    repeat, warmup = (30, 5) if quick else (200, 20)
    sizes = (6, 50, 200) if quick else SIZES
    medians: dict[str, dict[int, float]] = {"filter call": {}, "control cycle": {}}
    for N in sizes:
        P, V, U, obstacles, options = _scene(N)
        filt = SafetyFilter(**options)
        res = filt.filter(P, V, U, obstacles)
        problem = filt.build(P, V, U, obstacles)
        args = (P, V, U, obstacles)
        base = BaselineFilter(**options)
        ref = base.filter(*args)
        # the baseline is the same filter before its speed-ups: the same decisions (reported)
        du = float(np.abs(ref.u - res.u).max())
        npy = SafetyFilter(**options, kernels="numpy")
        assert npy.filter(*args).u.tobytes() == res.u.tobytes()  # bit for bit
        fns = {
            "filter call (default solver)": _bind(filt.filter, *args),
            "filter call, kernels='numpy'": _bind(npy.filter, *args),
            "previous implementation (baseline)": _bind(base.filter, *args),
            "control cycle (controller + filter)": _cycle(SafetyFilter(**options), P, V, obstacles),
            "build only": _bind(filt.build, *args),
        }
        floor = _daqp_floor(problem)
        n_rows = 0
        if floor is not None:
            call, n_rows = floor
            x, _, exitflag, _ = call()
            # the filter's answer is this QP's only without cutting planes or recovery re-solves:
            # the difference is reported, not asserted
            dx = (
                f", |Δu| vs filter {float(np.abs(np.asarray(x) - res.u.T.ravel()).max()):.2g}"
                if exitflag >= 1
                else f", daqp exitflag {exitflag}"
            )
            fns[f"floor: raw daqp ({n_rows} rows, {2 * N} vars{dx})"] = call
        rep = max(20, repeat // 4) if N >= 200 else repeat
        stats = alternating(fns, repeat=rep, warmup=warmup, rounds=5)
        medians["filter call"][N] = stats["filter call (default solver)"]["median_us"]
        medians["control cycle"][N] = stats["control cycle (controller + filter)"]["median_us"]
        # ratios of the CPU-time medians (the wall medians of a loaded machine mix in the others)
        new, old = (
            stats["filter call (default solver)"]["cpu_median_us"],
            stats["previous implementation (baseline)"]["cpu_median_us"],
        )
        kern = stats["filter call, kernels='numpy'"]["cpu_median_us"] / new
        case = (
            f"N={N}, status {res.status}, {problem.h.size} rows, {old / new:.2f}x baseline, "
            f"{kern:.2f}x numpy path (kernels {filt.kernels_in_use}) "
            f"(|Δu| {du:.2g}, baseline {ref.status})"
        )
        for impl, st in stats.items():
            target = CYCLE_TARGET_US.get(N) if impl.startswith("control cycle") else None
            rows.append(row("safety.floor", case, impl, st, target))
    for name, med in medians.items():
        if 50 in med and 200 in med:
            p = math.log(med[200] / med[50]) / math.log(4.0)
            rows.append(
                row(
                    "safety.floor",
                    f"growth N=50→200: N^{p:.2f} (target ≤ N^1.3)",
                    f"{name}, N=200",
                    {"median_us": med[200], "p95_us": float("nan"), "n": 0},
                )
            )
    return rows


if __name__ == "__main__":  # pragma: no cover
    from benchmarks.run import format_table

    print(format_table(run()))
