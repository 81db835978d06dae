"""CBF safety filter: build + solve time per control cycle (issue 5).

N = 4, 6, 10, 20, 50 robots on a ring (neighbours ~0.25 m apart) dragged at 0.3 m/s towards a
static obstacle while a second one crosses their path, with robot–robot, robot–obstacle,
virtual-agent (4 per edge) and overstretch rows; the nominal input keeps pushing, so CBF rows
bind and the solver runs every cycle.  Each selectable solver, the build alone, and the reference
Robotarium unicycle barrier certificate with boundary (``rps``, single-integrator CBF on the
unicycle, its own QP through cvxopt) for the same N, in the same run.
"""

from __future__ import annotations

import numpy as np

from benchmarks._timing import measure, row
from formation.safety import SOLVERS, Obstacle, SafetyFilter

SIZES = (4, 6, 10, 20, 50)
TARGET_US = {6: 300.0, 50: 3000.0}


def _bind(fn, *args):
    return lambda: fn(*args)


def _scene(N: int):
    radius = max(0.3, 0.25 * N / (2 * np.pi))
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False)
    P = radius * np.stack([np.cos(ang), np.sin(ang)])
    V = np.tile([[0.3], [0.0]], (1, N))
    U = np.tile([[1.0], [0.0]], (1, N))
    rest = np.hypot(*(P - np.roll(P, -1, axis=1)))[0]
    obstacles = [
        Obstacle((radius + 0.33, 0.0), (0.0, 0.0), 0.16),
        Obstacle((0.0, -radius - 0.4), (0.0, 0.3), 0.16),
    ]
    options = dict(d_min=0.15, d_max=1.3 * rest, accel_max=1.0, virtual_agents_per_edge=4)
    return P, V, U, obstacles, options


def _rps_case(N: int):
    from rps.utilities.barrier_certificates import (
        create_unicycle_barrier_certificate_with_boundary,
    )

    radius = max(0.3, 0.25 * N / (2 * np.pi))
    radius = min(radius, 0.95)  # inside the arena
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False)
    x = np.stack([radius * np.cos(ang), radius * np.sin(ang), ang + np.pi])  # facing the centre
    dxu = np.tile([[0.2], [0.0]], (1, N))
    cert = create_unicycle_barrier_certificate_with_boundary()
    return lambda: cert(dxu, x)


def run(quick: bool = False) -> list[dict]:
    rows: list[dict] = []
    sizes = (6, 50) if quick else SIZES
    solvers = ("piqp", "daqp") if quick else SOLVERS
    repeat = 30 if quick else 300
    for N in sizes:
        P, V, U, obstacles, options = _scene(N)
        case = f"N={N}, 2 obstacles, overstretch"
        base = SafetyFilter(**options)
        res = base.filter(P, V, U, obstacles)
        assert res.status == "optimal" and res.active.size > 0
        rows.append(
            row(
                "safety",
                case,
                f"build only ({res.h.size} rows)",
                measure(_bind(base.build, P, V, U, obstacles), repeat=repeat),
            )
        )
        for solver in solvers:
            f = SafetyFilter(solver=solver, **options)
            reps = repeat if solver not in ("osqp", "cvxopt", "proxqp") else max(20, repeat // 5)
            rows.append(
                row(
                    "safety",
                    case,
                    f"build+solve {solver}" + (" (default)" if solver == "piqp" else ""),
                    measure(_bind(f.filter, P, V, U, obstacles), repeat=reps),
                    TARGET_US.get(N) if solver == "piqp" else None,
                )
            )
        fs = SafetyFilter(solver="piqp", cbf_form="sampled", sample_time=0.033, **options)
        rows.append(
            row(
                "safety",
                case,
                "build+solve piqp, sampled form",
                measure(_bind(fs.filter, P, V, U, obstacles), repeat=repeat),
            )
        )
        try:
            cert = _rps_case(N)
        except ImportError:  # rps is a test dependency only
            continue
        rows.append(
            row(
                "safety",
                case.split(",")[0],
                "rps uni barrier cert. with boundary",
                measure(cert, repeat=max(20, repeat // 5)),
            )
        )
    return rows
