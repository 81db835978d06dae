"""Unicycle barrier certificate with boundary, harness vs the reference ``rps`` (same inputs).

Inputs are recorded from a closed-loop go-to-goal run (SI position controller on the projected
point → ``create_si_to_uni_mapping`` → barrier → Euler unicycle step at 0.033 s), as in the
timing probe of robotarium-api.md §7; both implementations are then timed on the same recorded
(nominal command, pose) pairs, cycling through them.  Targets: at least 5× faster than rps.
"""

from __future__ import annotations

import itertools

import numpy as np

from benchmarks._timing import measure, row

_DT = 0.033


def _record(n: int, steps: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    from harness.utilities import barrier_certificates, controllers, misc, transformations

    rng = np.random.default_rng(seed)
    x = misc.generate_initial_conditions(n, spacing=0.2, width=2.5, height=1.5, rng=rng)
    goals = misc.generate_initial_conditions(n, spacing=0.2, width=2.5, height=1.5, rng=rng)[:2]
    si_to_uni, uni_to_si = transformations.create_si_to_uni_mapping()
    ctrl = controllers.create_si_position_controller()
    cert = barrier_certificates.create_unicycle_barrier_certificate_with_boundary()
    out = []
    for k in range(steps):
        if k and k % 150 == 0:  # new goals keep robots moving and interacting
            goals = misc.generate_initial_conditions(
                n, spacing=0.2, width=2.5, height=1.5, rng=rng
            )[:2]
        dxu = si_to_uni(ctrl(uni_to_si(x), goals), x)
        out.append((dxu.copy(), x.copy()))
        dxu = cert(dxu, x)
        x = x.copy()
        x[0] += _DT * dxu[0] * np.cos(x[2])
        x[1] += _DT * dxu[0] * np.sin(x[2])
        x[2] = np.arctan2(np.sin(x[2] + _DT * dxu[1]), np.cos(x[2] + _DT * dxu[1]))
    return out


def _timed(fn, samples, repeat: int, warmup: int) -> dict:
    cycle = itertools.cycle(samples)

    def call():
        dxu, x = next(cycle)
        fn(dxu.copy(), x)  # rps writes into its input; give both a fresh copy

    return measure(call, repeat=repeat, warmup=warmup)


def run(quick: bool = False) -> list[dict]:
    from harness.utilities import barrier_certificates as ours

    rows = []
    try:
        from rps.utilities import barrier_certificates as ref  # sets cvxopt globals (reference)
    except ImportError:  # pragma: no cover - rps is a test extra
        ref = None
    for n, rps_ms in ((6, 2.8), (20, 10.0)):
        samples = _record(n, 60 if quick else 300, seed=n)
        repeat = 40 if quick else (600 if n == 6 else 300)
        warmup = 5 if quick else 20
        case = f"N={n}"
        group = "uni barrier w/ boundary"
        ref_stats = None
        if ref is not None:
            ref_stats = _timed(
                ref.create_unicycle_barrier_certificate_with_boundary(), samples, repeat, warmup
            )
            rows.append(row(group, case, "rps (cvxopt)", ref_stats))
        target = (ref_stats["median_us"] if ref_stats else rps_ms * 1e3) / 5
        for solver in ("piqp",) if quick else ("piqp", "daqp", "quadprog"):
            fn = ours.create_unicycle_barrier_certificate_with_boundary(solver=solver)
            stats = _timed(fn, samples, repeat, warmup)
            rows.append(
                row(
                    group,
                    case,
                    f"harness ({solver})",
                    stats,
                    target_us=target if solver == "piqp" else None,
                )
            )
    return rows


if __name__ == "__main__":  # pragma: no cover
    from benchmarks.run import format_table

    print(format_table(run()))
