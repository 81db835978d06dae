"""Multi-robot conflict scenarios for the safety filter (issue scenarios; shared by tests/bench).

Robots are double integrators stepped with the exact zero-order hold (``p += vΔt + uΔt²/2``,
``v += uΔt``) or the semi-implicit Euler update of the Robotarium scripts (``v += uΔt`` then
``p += vΔt``).  The nominal input is a PD go-to-goal law saturated to the box.  Every clearance
is recomputed here from the true state, independently of the filter.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formation.safety import Obstacle, SafetyFilter

DT = 0.01
D_MIN = 0.15
ACCEL = 1.0
R_OBS = 0.16
R_ROBOT = 0.055
MARGIN = 0.03
OBS_DMIN = R_OBS + R_ROBOT + MARGIN  # the filter's default rule r + robot_radius + margin
ARENA = (-1.6, 1.6, -1.0, 1.0)
KP, KD = 1.0, 1.6


def nominal(P, V, goals, accel=ACCEL, bias=0.3):
    """PD go-to-goal, ``kp (g - p) - kd v``, plus a tangential tie-breaker (``bias`` [m/s²] to
    the right of the goal direction while farther than 0.2 m from it: without one, a symmetric
    swap through the centre deadlocks for any CBF), clipped to the box."""
    e = goals - P
    dist = np.sqrt((e * e).sum(axis=0))
    right = np.stack([e[1], -e[0]]) / np.maximum(dist, 1e-9) * (bias * (dist > 0.2))
    return np.clip(KP * e - KD * V + right, -accel, accel)


def swap_start(n=6, radius=None):
    """N robots on a circle (radius 0.9 m, or larger so that neighbours start 0.25 m apart)
    and their antipodal goals."""
    if radius is None:
        radius = max(0.9, 0.25 * n / (2 * np.pi))
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + 0.1
    P0 = radius * np.stack([np.cos(ang), np.sin(ang)])
    return P0, -P0


def random_start(n, seed, arena=ARENA, spacing=0.25):
    """Starts and goals uniformly in the arena (inside 0.15 m of the walls), ≥ spacing apart."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = arena
    out = []
    for _ in range(2):
        pts = []
        while len(pts) < n:
            p = rng.uniform([x0 + 0.15, y0 + 0.15], [x1 - 0.15, y1 - 0.15])
            if all(np.hypot(*(p - q)) >= spacing for q in pts):
                pts.append(p)
        out.append(np.array(pts).T)
    return out[0], out[1]


def moving_obstacle(t):
    """Centre (0.6 cos 0.5t, 0), its velocity and the declared acceleration bound 0.15 m/s²."""
    c = np.array([0.6 * np.cos(0.5 * t), 0.0])
    v = np.array([-0.3 * np.sin(0.5 * t), 0.0])
    return c, v, 0.6 * 0.25


CHASE_ACCEL = 0.15  # [m/s²] declared and used by the pursuing obstacle
CHASE_SPEED = 0.4  # [m/s] the speed it steers towards


def chase_accel(c, v, P):
    """Acceleration (|a| = CHASE_ACCEL) of an obstacle pursuing the nearest robot: towards the
    velocity ``CHASE_SPEED`` along the line to it (an adversary within its declared bound)."""
    near = P[:, int(np.argmin(np.hypot(*(P - c[:, None]))))]
    to = (near - c) / max(float(np.hypot(*(near - c))), 1e-9)
    dv = CHASE_SPEED * to - v
    return CHASE_ACCEL * dv / max(float(np.hypot(*dv)), 1e-9)


@dataclass
class Outcome:
    steps: int
    min_pair: float = np.inf
    min_obstacle_clearance: float = np.inf  # min over steps of ‖p - c‖ - D_min(obstacle)
    min_wall_clearance: float = np.inf  # min distance to a wall minus the arena margin
    max_streak_s: float = 0.0
    fallbacks: int = 0
    relaxed: int = 0
    backtracks: int = 0
    final_goal_error: float = np.inf
    deadlock: bool = False  # stalled over the last 2 s of the run (not at the goals)
    stalled_s: float = 0.0  # time spent stalled over the run, resolved stalls included
    median_call_s: float = 0.0
    counts: dict = field(default_factory=dict)


def run(
    kind: str,
    n: int = 6,
    steps: int = 2000,
    integrator: str = "zoh",
    noise: bool = False,
    seed: int = 0,
    bias: float = 0.3,
    make_filter=SafetyFilter,
    **options,
) -> Outcome:
    """Run one scenario: ``kind`` in swap, swap_static, swap_moving, swap_chase (an obstacle
    pursuing the nearest robot at its declared acceleration bound), random.  ``make_filter``
    builds the filter from the options (default :class:`SafetyFilter`)."""
    rng = np.random.default_rng(seed + 1000)
    arena = None
    if kind == "random":
        P, goals = random_start(n, seed)
        arena = ARENA
    else:
        P, goals = swap_start(n)
    V = np.zeros_like(P)
    opts = {"d_min": D_MIN, "accel_max": ACCEL}
    if arena is not None:
        opts["arena"] = arena
    opts.update(options)
    f = make_filter(**opts)
    out = Outcome(steps=steps)
    streak = 0
    times = []
    errs: list[float] = []
    import time

    chase_c, chase_v = np.array([0.6, 0.0]), np.zeros(2)
    for k in range(steps):
        t = k * DT
        obs = []
        if kind == "swap_static":
            obs = [Obstacle((0.0, 0.0), (0.0, 0.0), R_OBS)]
        elif kind == "swap_moving":
            c, v, a = moving_obstacle(t)
            obs = [Obstacle(c, v, R_OBS, accel_max=a)]
        elif kind == "swap_chase":
            obs = [Obstacle(chase_c, chase_v, R_OBS, accel_max=CHASE_ACCEL)]
        Pm, Vm = P, V
        if noise:
            Pm = P + rng.normal(0.0, 0.002, P.shape)
            Vm = V + rng.normal(0.0, 0.002, V.shape)
        u_nom = nominal(Pm, Vm, goals, bias=bias)
        t0 = time.perf_counter()
        res = f.filter(Pm, Vm, u_nom, obstacles=obs)
        times.append(time.perf_counter() - t0)
        U = res.u
        streak = streak + 1 if res.fallback is not None else 0
        out.max_streak_s = max(out.max_streak_s, streak * DT)
        if integrator == "zoh":
            P = P + V * DT + 0.5 * DT * DT * U
            V = V + U * DT
        else:
            V = V + U * DT
            P = P + V * DT
        # independent clearances at the true state
        i, j = np.triu_indices(n, 1)
        out.min_pair = min(out.min_pair, float(np.hypot(*(P[:, i] - P[:, j])).min()))
        if kind == "swap_chase":  # the obstacle's acceleration, held over the step, exact
            a = chase_accel(chase_c, chase_v, P)
            chase_c = chase_c + chase_v * DT + 0.5 * a * DT * DT
            chase_v = chase_v + a * DT
        if obs:
            c1 = {"swap_static": np.zeros(2), "swap_chase": chase_c}.get(kind)
            if c1 is None:
                c1 = moving_obstacle(t + DT)[0]
            out.min_obstacle_clearance = min(
                out.min_obstacle_clearance, float(np.hypot(*(P - c1[:, None])).min() - OBS_DMIN)
            )
        if arena is not None:
            x0, x1, y0, y1 = arena
            wall = np.minimum.reduce([P[0] - x0, x1 - P[0], P[1] - y0, y1 - P[1]])
            out.min_wall_clearance = min(out.min_wall_clearance, float(wall.min()) - R_ROBOT)
        err = float(np.hypot(*(P - goals)).max())
        # stall: far from the goals and no progress over 2 s (the largest goal error fell by
        # less than 1 mm); robots may still jitter in place (the recovery rows keep them moving).
        # A deadlock is a stall at the end of the run; earlier stalls that resolved are counted.
        errs.append(err)
        window = round(2.0 / DT)
        stalled = len(errs) > window and err > 0.05 and errs[-1 - window] - err < 1e-3
        out.stalled_s += DT if stalled else 0.0
        out.deadlock = stalled
    out.final_goal_error = float(np.hypot(*(P - goals)).max())
    out.fallbacks = f.counts["brake"] + f.counts["keep_last"]
    out.relaxed = f.counts["relaxed"]
    out.backtracks = f.counts["backtrack"]
    out.counts = dict(f.counts)
    out.median_call_s = float(np.median(times))
    return out


def frame_case(rng, trial):
    """A random obstacle-frame state: N = 1..11 robots, one obstacle (declared a_o 0, 0.1 or
    0.15 m/s², at constant velocity or not), all pairs or none, one or both integrators."""
    N = int(rng.integers(1, 12))
    P = rng.uniform(-1.5, 1.5, (2, N))
    V = rng.normal(0.0, 0.3, (2, N)) * (rng.random() < 0.8)  # sometimes all at rest
    beta = np.full(N, 0.5) if trial % 3 else rng.uniform(0.3, 1.0, N)
    dt = (0.01, 0.033, 0.02)[trial % 3]
    a_o = (0.0, 0.1, 0.15)[trial % 3] if trial % 7 else 0.0
    center, v_o = rng.uniform(-0.5, 0.5, 2), rng.normal(0.0, 0.3, 2)
    i, j = (x.astype(np.intp) for x in np.triu_indices(N, 1))
    if trial % 5 == 0:
        i, j = i[:0], j[:0]
    cs = ((0.5,), (1.0,), (0.5, 1.0))[trial % 3]
    return (P, V, beta, dt, 3.0, (i, j), 0.15, center, v_o, a_o, 0.245, 0, cs)
