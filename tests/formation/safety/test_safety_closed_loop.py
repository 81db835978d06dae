"""Closed-loop adversarial runs: 10,000 steps with 6 and with 20 robots keep every h ≥ -1e-6.

The robots are exact zero-order-hold double integrators (p += v dt + u dt²/2, v += u dt) and the
filter uses the sampled-data form of the barriers (``cbf_form="sampled"``), which is what makes
the guarantee hold between samples; the continuous forms lose up to ~(α dt)² per step (see
docs/safety.md).  Every barrier value is recomputed here from the state, independently of the
filter's own bookkeeping.
"""

from __future__ import annotations

import numpy as np
import pytest

from formation.safety import Obstacle, SafetyFilter

DT = 0.01
STEPS = 10_000
ACCEL = 1.0  # box bound α [m/s²]
BRAKE = 0.3  # braking bound used inside the barriers [m/s²]
D_MIN = 0.15
R_OBS = 0.16
MARGIN = 0.03
R_ROBOT = 0.055
ARENA = (-3.0, 3.0, -2.5, 2.5)
ARENA_MARGIN = 0.05


def _barrier_values(P, V, links, d_max, obstacles):
    """All barrier values from scratch (method-notes §A.2–A.4 and the wall barrier)."""
    N = P.shape[1]
    A = BRAKE
    i, j = np.triu_indices(N, 1)
    dp = P[:, i] - P[:, j]
    dv = V[:, i] - V[:, j]
    d = np.hypot(dp[0], dp[1])
    vr = (dp * dv).sum(0) / d
    out = [2 * (2 * A) * (d - D_MIN) - vr**2]
    li, lj = links[:, 0], links[:, 1]
    dp = P[:, li] - P[:, lj]
    dv = V[:, li] - V[:, lj]
    d = np.hypot(dp[0], dp[1])
    vr = (dp * dv).sum(0) / d
    out.append(2 * (2 * A) * (d_max - d) - vr**2)
    nu = np.array([0.2, 0.4, 0.6, 0.8])
    a = np.arange(N)
    b = np.roll(a, -1)
    for ob in obstacles:
        for pts, vel, dmin in (
            (P, V, R_OBS + R_ROBOT + MARGIN),
            (
                (P[:, a, None] * (1 - nu) + P[:, b, None] * nu).reshape(2, -1),
                (V[:, a, None] * (1 - nu) + V[:, b, None] * nu).reshape(2, -1),
                R_OBS + MARGIN,
            ),
        ):
            dp = pts - ob.center[:, None]
            dv = vel - ob.velocity[:, None]
            d = np.hypot(dp[0], dp[1])
            vr = (dp * dv).sum(0) / d
            out.append(2 * A * (d - dmin) - vr**2)
    x0, x1, y0, y1 = ARENA
    for dist, rate in (
        (P[0] - x0, V[0]),
        (x1 - P[0], -V[0]),
        (P[1] - y0, V[1]),
        (y1 - P[1], -V[1]),
    ):
        out.append(2 * A * (dist - ARENA_MARGIN) - rate**2)
    return np.concatenate(out)


def _run(N: int, seed: int, steps: int = STEPS, **overrides) -> tuple[float, SafetyFilter]:
    rng = np.random.default_rng(seed)
    radius = 0.4 if N <= 6 else 0.8
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False)
    P0 = radius * np.stack([np.cos(ang), np.sin(ang)])
    rest = np.hypot(*(P0 - np.roll(P0, -1, axis=1)))[0]
    links = np.stack([np.arange(N), np.roll(np.arange(N), -1)], axis=1)
    d_max = 1.3 * rest
    options = dict(
        d_min=D_MIN,
        d_max=d_max,
        accel_max=ACCEL,
        brake_accel=BRAKE,
        robot_radius=R_ROBOT,
        obstacle_margin=MARGIN,
        virtual_agents_per_edge=4,
        arena=ARENA,
        arena_margin=ARENA_MARGIN,
        cbf_form="sampled",
        sample_time=DT,
        # every pair: this test is about the sampled form's invariance (an explicit 1.0 m
        # sensing radius is refused once the robots are fast enough for a pair to enter it in
        # violation; the sensing radius has its own tests)
        sensing_radius=None,
        on_infeasible="raise",
    )
    options.update(overrides)
    f = SafetyFilter(**options)
    static = Obstacle((1.8, 0.0), (0.0, 0.0), R_OBS)
    moving_start, moving_vel = np.array([0.3, -6.0]), np.array([0.0, 0.15])
    P, V = P0.copy(), np.zeros((2, N))
    vmax, kv = 0.5, 4.0
    targets = None
    worst = np.inf
    for s in range(steps):
        phase = s * 5 // steps
        if phase == 0:  # every robot straight at the antipodal one, through the centre
            T = -P0
        elif phase == 1:  # drag the sheet across the static obstacle
            T = P0 + np.array([[3.0], [0.0]])
        elif phase == 2:  # back, into the path of the moving obstacle
            T = P0 + np.array([[-1.0], [0.0]])
        elif phase == 3:  # pull linked robots apart
            T = 3.0 * P0
        else:  # random targets every second
            if s % 100 == 0:
                targets = rng.uniform(-2.5, 2.5, (2, N))
            T = targets
        E = T - P
        dist = np.hypot(E[0], E[1])
        U_nom = kv * (E * np.minimum(1.0, vmax / np.maximum(dist, 1e-9)) - V)
        obstacles = [static, Obstacle(moving_start + moving_vel * (s * DT), moving_vel, R_OBS)]
        u = f.filter(P, V, U_nom, obstacles).u
        P, V = P + V * DT + 0.5 * u * DT * DT, V + u * DT
        t1 = (s + 1) * DT
        after = [static, Obstacle(moving_start + moving_vel * t1, moving_vel, R_OBS)]
        worst = min(worst, float(_barrier_values(P, V, links, d_max, after).min()))
    return worst, f


@pytest.mark.slow
@pytest.mark.parametrize(("N", "seed"), [(6, 0), (20, 0)])
def test_safety_closed_loop_adversarial_keeps_every_barrier(N, seed):
    worst, f = _run(N, seed)
    assert worst >= -1e-6
    assert f.counts["infeasible"] == 0
    assert f.counts["cycles"] == STEPS
    assert f.counts["optimal"] > STEPS // 2  # the filter really was acting
