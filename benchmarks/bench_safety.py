"""CBF safety filter: build + solve time per control cycle (issue 5).

N = 4, 6, 10, 20, 50 robots on a ring (neighbours ~0.25 m apart) dragged at 0.3 m/s towards a
static obstacle while a second one crosses their path, with robot–robot, robot–obstacle,
virtual-agent (4 per edge) and overstretch rows; the nominal input keeps pushing, so CBF rows
bind and the solver runs every cycle.  Each selectable solver, the build alone, and the reference
Robotarium unicycle barrier certificate with boundary (``rps``, single-integrator CBF on the
unicycle, its own QP through cvxopt) for the same N, in the same run.

The default form (``cbf_form="backup"``: stopping-ball rows, daqp, cutting planes and the exact
discrete check; its compiled kernels, ``kernels="auto"``) is timed beside the same filter on the
numpy path (``kernels="numpy"``: the same numbers bit for bit, asserted), its previous
implementation (``benchmarks/_baseline_safety``:
a frozen copy of the filter modules at commit 614f3e6, before the preallocated row kernels and
the cached row structure; the same decisions, checked step by step in
``tests/formation/safety/test_safety_equivalence.py``) and the
former default (``cbf_form="exact"``, piqp), in alternating rounds of one process, on the same
scene and on states taken from the issue's conflict scenarios (six robots swapping through the
centre, without and with an obstacle moving through it — the moving obstacle's frame form of
``formation.safety.moving``; 50 robots with random goals in the arena), mid-run.  The case label
gives the ratio baseline / new of the same run.
"""

from __future__ import annotations

import numpy as np

from benchmarks._baseline_safety import SafetyFilter as BaselineFilter
from benchmarks._timing import measure, row
from benchmarks.bench_sheet import alternating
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


#: The former defaults (before the stopping-ball default form).
OLD_DEFAULT = dict(cbf_form="exact", on_infeasible="brake", solver="piqp", sensing_radius=1.0)


def _conflict_state(N: int, steps: int = 150):
    """A mid-run state of the swap (N = 6) or random-goal (N = 50) scenario, default filter."""
    rng = np.random.default_rng(0)
    if N <= 6:
        ang = np.linspace(0.0, 2 * np.pi, N, endpoint=False) + 0.1
        P = 0.9 * np.stack([np.cos(ang), np.sin(ang)])
        goals, arena = -P, None
    else:
        P = np.stack([np.linspace(-1.4, 1.4, N), rng.uniform(-0.8, 0.8, N)])
        P[0] = P[0][rng.permutation(N)]
        goals, arena = -P, (-1.6, 1.6, -1.0, 1.0)
    V = np.zeros_like(P)
    opts = dict(d_min=0.15, accel_max=1.0)
    if arena is not None:
        opts["arena"] = arena
    f = SafetyFilter(**opts)
    dt = 0.01
    for _ in range(steps):
        U = np.clip(goals - P - 1.6 * V, -1.0, 1.0)
        u = f.filter(P, V, U).u
        P, V = P + V * dt + 0.5 * u * dt * dt, V + u * dt
    U = np.clip(goals - P - 1.6 * V, -1.0, 1.0)
    return P, V, U, opts


def _moving_state(N: int = 6, steps: int = 150):
    """A mid-run state of the swap with the obstacle moving through the centre
    (``(0.6 cos 0.5t, 0)``, declared acceleration bound 0.15 m/s², r = 0.16 m), default filter:
    the moving obstacle's frame form (one moving obstacle, no walls)."""
    ang = np.linspace(0.0, 2 * np.pi, N, endpoint=False) + 0.1
    P = 0.9 * np.stack([np.cos(ang), np.sin(ang)])
    goals, V = -P, np.zeros_like(P)
    opts = dict(d_min=0.15, accel_max=1.0)
    f = SafetyFilter(**opts)
    dt = 0.01

    def obstacle(t):
        c = (0.6 * np.cos(0.5 * t), 0.0)
        return [Obstacle(c, (-0.3 * np.sin(0.5 * t), 0.0), 0.16, accel_max=0.15)]

    for k in range(steps):
        U = np.clip(goals - P - 1.6 * V, -1.0, 1.0)
        u = f.filter(P, V, U, obstacle(k * dt)).u
        P, V = P + V * dt + 0.5 * u * dt * dt, V + u * dt
    U = np.clip(goals - P - 1.6 * V, -1.0, 1.0)
    return P, V, U, obstacle(steps * dt), opts


def _side_by_side(case, options, args, repeat, target):
    """New default, its previous implementation and the old default, alternating rounds."""
    new, base = SafetyFilter(**options), BaselineFilter(**options)
    npy = SafetyFilter(**options, kernels="numpy")
    old = SafetyFilter(**options, **OLD_DEFAULT)
    r_new, r_base = new.filter(*args), base.filter(*args)
    # the compiled kernels and the numpy path: the same numbers bit for bit (asserted)
    r_npy = npy.filter(*args)
    assert r_npy.u.tobytes() == r_new.u.tobytes() and r_npy.status == r_new.status
    # the baseline is the same filter before its speed-ups: the same decisions (reported)
    du = float(np.abs(r_new.u - r_base.u).max())
    fns = {
        "build+solve new default (backup, daqp)": _bind(new.filter, *args),
        "build+solve new default, kernels='numpy'": _bind(npy.filter, *args),
        "build+solve previous implementation (baseline)": _bind(base.filter, *args),
        "build+solve old default (exact, piqp)": _bind(old.filter, *args),
    }
    stats = alternating(fns, repeat=repeat, warmup=5, rounds=5)
    t_new = stats["build+solve new default (backup, daqp)"]["median_us"]
    ratio = stats["build+solve previous implementation (baseline)"]["median_us"] / t_new
    r_kern = stats["build+solve new default, kernels='numpy'"]["median_us"] / t_new
    label = (
        f"{case} [{r_new.status}, θ {r_new.theta:.3g}; {ratio:.2f}x baseline, "
        f"{r_kern:.2f}x numpy path (kernels {new.kernels_in_use}), |Δu| {du:.2g} "
        f"(baseline {r_base.status})]"
    )
    return [
        row("safety", label, impl, st, target if impl.startswith("build+solve new") else None)
        for impl, st in stats.items()
    ]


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
        base = SafetyFilter(**{**options, **OLD_DEFAULT})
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
        rows.extend(_side_by_side(case, options, (P, V, U, obstacles), repeat, TARGET_US.get(N)))
        if N in (6, 50):
            Pc, Vc, Uc, oc = _conflict_state(N)
            label = "swap mid-run" if N == 6 else "random goals mid-run, arena"
            rows.extend(
                _side_by_side(f"N={N}, {label}", oc, (Pc, Vc, Uc, ()), repeat, TARGET_US.get(N))
            )
        if N == 6:  # the same swap with an obstacle moving through the centre (its frame form)
            Pm, Vm, Um, om, optm = _moving_state(N)
            rows.extend(
                _side_by_side(
                    f"N={N}, swap mid-run, moving obstacle", optm, (Pm, Vm, Um, om), repeat, None
                )
            )
        for solver in solvers:
            f = SafetyFilter(**{**options, **OLD_DEFAULT, "solver": solver})
            reps = repeat if solver not in ("osqp", "cvxopt", "proxqp") else max(20, repeat // 5)
            rows.append(
                row(
                    "safety",
                    case,
                    f"build+solve {solver}, exact form"
                    + (" (old default)" if solver == "piqp" else ""),
                    measure(_bind(f.filter, P, V, U, obstacles), repeat=reps),
                )
            )
        fs = SafetyFilter(**{**options, **OLD_DEFAULT, "cbf_form": "sampled", "sample_time": 0.033})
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
