"""Sheet update time: mass–spring (dt = 0.01 s, Fig. 1) and ARAP (dt = 0.033 s, Figs. 2–3).

Each timed call is one control step, ``sheet.update(grasp_xy, dt)``, with the robots moving along
a slow breathing-and-turning path (so the ARAP iterations do real work instead of exiting at
once): grasp points ``R(θ_k) (s_k P) + t_k`` with ``s_k`` between 0.9 and 1, at most 2 mm per
step, like robots at the Robotarium's 0.2 m/s cap.
"""

from __future__ import annotations

import numpy as np

from benchmarks._timing import measure, row
from robot_models.sheet import ArapSheet, MassSpringSheet, rectangle_mesh

_TARGET_US = {("mass_spring", 20): 1000.0, ("arap", 20): 2000.0}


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


def run(quick: bool = False) -> list[dict]:
    """Benchmark rows for 10×10, 20×20 and 40×40 meshes, both models."""
    repeat, warmup = (30, 5) if quick else (300, 50)
    rows = []
    for n in (10, 20, 40):
        rep = max(10, repeat // 4) if n == 40 else repeat
        cases = [
            (
                "mass_spring",
                "implicit (default)",
                MassSpringSheet(rectangle_mesh(1.0, 1.0, n, n), 6),
                0.01,
            ),
            (
                "arap",
                "newton, 5 it (default)",
                ArapSheet(rectangle_mesh(0.6, 0.75, n, n), 6),
                0.033,
            ),
        ]
        if n == 20:
            cases += [
                (
                    "mass_spring",
                    "symplectic, k=100",
                    MassSpringSheet(rectangle_mesh(1.0, 1.0, n, n), 6, integrator="symplectic"),
                    0.01,
                ),
                (
                    "arap",
                    "svd, 5 it",
                    ArapSheet(rectangle_mesh(0.6, 0.75, n, n), 6, rotation="svd"),
                    0.033,
                ),
            ]
        for model, impl, sheet, dt in cases:
            stats = measure(_stepper(sheet, dt), repeat=rep, warmup=warmup)
            case = f"{n}x{n} update, dt={dt:g} s"
            target = _TARGET_US.get((model, n)) if impl.endswith("(default)") else None
            rows.append(row(f"sheet.{model}", case, impl, stats, target))
    return rows


if __name__ == "__main__":  # pragma: no cover
    from benchmarks.run import format_table

    print(format_table(run()))
