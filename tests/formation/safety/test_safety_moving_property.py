"""Property: with one moving obstacle, from any state inside the safe set of the default form,
with any nominal input and any obstacle acceleration within the declared bound, one filtered step
keeps the state inside it (N = 2..8), for the exact zero-order hold and for semi-implicit Euler.

The barriers are recomputed here from their definition in docs/safety.md (*Moving obstacle: the
obstacle's frame*), not from the filter's code: with ``w̃ = v − v_o − κ m̂`` (``m̂`` from the
obstacle centre to the robot, ``κ = 2a_oΔt``), ``β' = 0.95β − a_o``, ``σ̄ = max(‖w̃‖, σ_f)``,
``σ_f = a_oΔt + 2κa_oΔt²/D``, ``s̄ = σ̄²/(2β') + λ(√(σ̄² + ε'²) − ε')`` (``λ = Δt/2``,
``ε' = β'Δt``):

    pairs:     h = ‖p_i − p_j‖ − d_min − min(s̄_i + s̄_j, (‖w̃_i − w̃_j‖ + κ(s̄_i + s̄_j)/D) T),
               T = max(σ̄_i, σ̄_j)/β' + Δt
    obstacle:  h = ‖p − c‖ − D − (a)⁺ s̄/σ̄ − a_o σ̄²/(4β'²),  a = −m̂ᵀw̃

The filter guarantees ``h(x⁺) ≥ min(h, (1 − kΔt)h − δ)`` (δ = 1e-5 m) for every obstacle
acceleration within the bound, so from ``h ≥ 0`` every ``h(x⁺) ≥ −δ``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.safety import Obstacle, SafetyFilter

DT = 0.01
ACCEL = 1.0
BETA = 0.5 * ACCEL
D_MIN = 0.15
R_OBS = 0.16
D = R_OBS + 0.055 + 0.03
DELTA = 1e-5 + 1e-9  # the check tolerance δ plus its absolute slack (filter._CHECK_TOL)


def _barriers(P, V, c, v_o, a_o):
    bp = 0.95 * BETA - a_o
    kappa = 2.0 * a_o * DT
    floor = a_o * DT + 2.0 * kappa * a_o * DT * DT / D
    lam, eps = DT / 2, bp * DT
    rel = P - c[:, None]
    d_o = np.hypot(rel[0], rel[1])
    m = rel / d_o
    W = V - v_o[:, None] - kappa * m
    sig = np.maximum(np.hypot(W[0], W[1]), floor)
    s = sig**2 / (2 * bp) + lam * (np.sqrt(sig**2 + eps**2) - eps)
    n = P.shape[1]
    i, j = np.triu_indices(n, 1)
    dr = np.hypot(*(W[:, i] - W[:, j]))
    T = np.maximum(sig[i], sig[j]) / bp + DT
    b2 = (dr + kappa * (s[i] + s[j]) / D) * T
    pairs = np.hypot(*(P[:, i] - P[:, j])) - D_MIN - np.minimum(s[i] + s[j], b2)
    a = -(m * W).sum(0)
    obs = d_o - D - np.maximum(a, 0.0) * s / sig - a_o * sig**2 / (4 * bp * bp)
    return np.concatenate([pairs, obs])


def _state(rng, n):
    """A state inside the safe set and close to its boundary (the velocities scaled up by
    bisection until the smallest barrier is in [0, 1 mm]); None if the positions are outside."""
    for _ in range(200):
        a_o = float(rng.uniform(0.0, 0.3))
        c = rng.uniform(-0.3, 0.3, 2)
        v_o = rng.normal(0.0, 0.3, 2)
        P = rng.uniform(-0.8, 0.8, (2, n))
        dirs = rng.normal(0.0, 1.0, (2, n))
        if rng.random() < 0.5:  # robots co-moving with the obstacle plus a spread
            dirs = 0.2 * dirs

        def h(scale, P=P, dirs=dirs, c=c, v_o=v_o, a_o=a_o):
            return _barriers(P, v_o[:, None] + scale * dirs, c, v_o, a_o)

        if np.hypot(*(P - c[:, None])).min() < D + 0.02 or h(0.0).min() < 1e-3:
            continue
        lo, hi = 0.0, 4.0
        if h(hi).min() >= 0.0:
            return P, v_o[:, None] + hi * dirs, c, v_o, a_o
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if h(mid).min() >= 0.0:
                lo = mid
            else:
                hi = mid
        return P, v_o[:, None] + lo * dirs, c, v_o, a_o
    return None


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 8),
    integrator=st.sampled_from(["zoh", "euler"]),
    scale=st.sampled_from([0.3, 1.0, 3.0]),
    accel=st.sampled_from(["toward", "away", "random", "none"]),
)
def test_safety_moving_obstacle_one_step_stays_in_the_safe_set(seed, n, integrator, scale, accel):
    rng = np.random.default_rng(seed)
    state = _state(rng, n)
    if state is None:
        return
    P, V, c, v_o, a_o = state
    f = SafetyFilter(d_min=D_MIN, accel_max=ACCEL)  # defaults: rows for both integrators
    U_nom = rng.normal(0.0, scale, (2, n))
    res = f.filter(P, V, U_nom, [Obstacle(c, v_o, R_OBS, accel_max=a_o)])
    U = res.u
    assert np.all(np.abs(U) <= ACCEL + 1e-9)
    # the obstacle's acceleration over the step, within its bound
    k = int(np.argmin(np.hypot(*(P - c[:, None]))))
    toward = (P[:, k] - c) / np.hypot(*(P[:, k] - c))
    a = {
        "toward": a_o * toward,
        "away": -a_o * toward,
        "random": a_o * rng.uniform(0, 1) * np.array([np.cos(t := rng.uniform(0, 6.3)), np.sin(t)]),
        "none": np.zeros(2),
    }[accel]
    cc = 0.5 if integrator == "zoh" else 1.0
    P1 = P + V * DT + cc * DT * DT * U
    V1 = V + U * DT
    c1 = c + v_o * DT + 0.5 * a * DT * DT
    v1 = v_o + a * DT
    h1 = _barriers(P1, V1, c1, v1, a_o)
    assert h1.min() >= -DELTA, (h1.min(), res.status, res.theta)
    assert res.fallback is None


def test_safety_moving_obstacle_backup_follows_the_obstacle():
    """The backup brakes the velocity relative to the obstacle's motion (plus the outward
    drift κ m̂), within β: a robot at rest beside an obstacle moving at 0.3 m/s accelerates
    along the obstacle's velocity at β."""
    P = np.array([[0.0, 1.0], [0.5, 0.5]])
    V = np.zeros((2, 2))
    f = SafetyFilter(d_min=D_MIN, accel_max=ACCEL)
    ob = Obstacle((0.0, 0.0), (0.3, 0.0), R_OBS, accel_max=0.1)
    prob = f.build(P, V, np.zeros((2, 2)), [ob])
    kappa = 2 * 0.1 * DT
    for r in range(2):
        m = P[:, r] / np.hypot(*P[:, r])
        w = -np.array([0.3, 0.0]) - kappa * m
        np.testing.assert_allclose(prob.backup[:, r], -BETA * w / np.hypot(*w))
    np.testing.assert_allclose(f.brake_input(prob), prob.backup)
