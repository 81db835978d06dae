"""Sheet update time: mass–spring (dt = 0.01 s, Fig. 1) and ARAP (dt = 0.033 s, Figs. 2–3).

Each timed call is one control step, ``sheet.update(grasp_xy, dt)``, with the robots moving along
a slow breathing-and-turning path (so the ARAP iterations do real work instead of exiting at
once): grasp points ``R(θ_k) (s_k P) + t_k`` with ``s_k`` between 0.9 and 1, at most 2 mm per
step, like robots at the Robotarium's 0.2 m/s cap.

The rows of one model and mesh are timed in alternating rounds of one process
(:func:`alternating`), so that the current default and the previous implementation
(``baseline``: :mod:`benchmarks._baseline_arap`, :mod:`benchmarks._baseline_mass_spring`) see
the same machine load; on a shared machine their ratio is the figure to read.

ARAP's default (``kernels="auto"``) runs the compiled local step when the process has numba
imported (the Fig. 3 runs do: the safety filter's kernels), the numpy code otherwise; both are
timed (the numba row carries the target; the frames are the same bit for bit).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from benchmarks._baseline_arap import BaselineArapSheet
from benchmarks._baseline_mass_spring import BaselineMassSpringSheet
from benchmarks._timing import row
from robot_models.sheet import ArapSheet, MassSpringSheet, rectangle_mesh

_TARGET_US = {("mass_spring", 20): 1000.0, ("arap", 20): 700.0, ("arap", 40): 4000.0}


def alternating(
    fns: dict[str, Callable[[], object]], *, repeat: int, warmup: int, rounds: int = 10
) -> dict[str, dict]:
    """Time several callables in alternating rounds; ``{name: measure()-like stats}``.

    Each callable is warmed up ``warmup`` times, then ``rounds`` rounds each run every callable
    ``repeat // rounds`` times in turn, so that a change of machine load during the run affects
    all of them alike. Returns the median and p95 over all samples [µs] per name (wall clock),
    and ``cpu_median_us``, the median of the same calls in this thread's CPU time, which a
    shared machine's preemption does not inflate (it is written to the JSON, not the table).
    """
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    per_round = max(1, repeat // rounds)
    samples = {name: [] for name in fns}
    cpu = {name: [] for name in fns}
    clock, cpu_clock = time.perf_counter, time.thread_time
    for _ in range(rounds):
        for name, fn in fns.items():
            out, out_cpu = samples[name], cpu[name]
            for _ in range(per_round):
                c0 = cpu_clock()
                t0 = clock()
                fn()
                out.append(clock() - t0)
                out_cpu.append(cpu_clock() - c0)
    stats = {}
    for name, values in samples.items():
        us = np.asarray(values) * 1e6
        stats[name] = {
            "median_us": float(np.median(us)),
            "p95_us": float(np.percentile(us, 95)),
            "n": int(us.size),
            "cpu_median_us": float(np.median(cpu[name]) * 1e6),
        }
    return stats


def _path(rest: np.ndarray):
    """Generator of grasp positions ``(2, N)`` [m] along a smooth periodic robot path."""
    k = 0
    while True:
        phase = 2 * np.pi * k / 600.0
        s = 1.0 - 0.05 * (1.0 - np.cos(phase))
        th = 0.2 * np.sin(phase)
        c, sn = np.cos(th), np.sin(th)
        rot = np.array([[c, -sn], [sn, c]])
        yield rot @ (s * rest) + np.array([[0.1 * np.sin(phase)], [0.05 * np.cos(phase)]])
        k += 1


def _stepper(sheet, dt: float):
    path = _path(sheet.rest_grasp_xy)
    sheet.update(next(path), dt)

    def step():
        sheet.update(next(path), dt)

    return step


def _arap_cases(n: int) -> dict[str, ArapSheet]:
    mesh = rectangle_mesh(0.6, 0.75, n, n)
    cases = {
        "polar, 5 it, numba kernel (default)": ArapSheet(mesh, 6, kernels="numba"),
        "polar, 5 it, numpy": ArapSheet(mesh, 6, kernels="numpy"),
        "baseline: previous polar + band, 5 it": BaselineArapSheet(mesh, 6),
    }
    if n == 20:
        cases["svd, 5 it"] = ArapSheet(mesh, 6, rotation="svd")
        cases["baseline: previous svd + band, 5 it"] = BaselineArapSheet(mesh, 6, rotation="svd")
    return cases


def run(quick: bool = False) -> list[dict]:
    """Benchmark rows for 10×10, 20×20 and 40×40 meshes, both models."""
    repeat, warmup = (30, 5) if quick else (300, 50)
    rows = []
    for n in (10, 20, 40):
        rep = max(10, repeat // 4) if n == 40 else repeat
        mesh = rectangle_mesh(1.0, 1.0, n, n)
        springs = {
            "implicit (default)": MassSpringSheet(mesh, 6),
            "baseline: previous implicit (splu)": BaselineMassSpringSheet(mesh, 6),
        }
        if n == 20:
            springs["symplectic, k=100"] = MassSpringSheet(mesh, 6, integrator="symplectic")
        fns = {impl: _stepper(sheet, 0.01) for impl, sheet in springs.items()}
        stats = alternating(fns, repeat=rep, warmup=warmup, rounds=5 if quick else 10)
        for impl, st in stats.items():
            target = _TARGET_US.get(("mass_spring", n)) if impl.endswith("(default)") else None
            rows.append(row("sheet.mass_spring", f"{n}x{n} update, dt=0.01 s", impl, st, target))
        cases = _arap_cases(n)
        fns = {impl: _stepper(sheet, 0.033) for impl, sheet in cases.items()}
        stats = alternating(fns, repeat=rep, warmup=warmup, rounds=5 if quick else 10)
        for impl, st in stats.items():
            target = _TARGET_US.get(("arap", n)) if impl.endswith("(default)") else None
            rows.append(row("sheet.arap", f"{n}x{n} update, dt=0.033 s", impl, st, target))
    return rows


if __name__ == "__main__":  # pragma: no cover
    from benchmarks.run import format_table

    print(format_table(run()))
