"""Property: from any state inside the safe set of the default (backup) form, with any nominal
input, one filtered step keeps the state inside it (N = 2..8, static obstacles, arena walls),
for the exact zero-order hold and for semi-implicit Euler.

The safe set and its barriers are recomputed here from their definition (docs/safety.md):
``s(σ) = σ²/(2β) + λ(√(σ² + ε²) − ε)``, ``λ = Δt/2``, ``ε = βΔt``, and
``h = ‖p_i − p_j‖ − d_min − s_i − s_j`` (pairs), ``‖p_i − c‖ − D − (approach speed)⁺ s_i/σ_i``
(obstacles, D = r + robot radius + margin), ``(wall distance) − margin − (normal speed)⁺ s_i/σ_i``
(walls).  The filter guarantees
``h(x⁺) ≥ min(h, (1 − kΔt)h − δ)`` with ``δ = 1e-5 m``, so from ``h ≥ 0`` every ``h(x⁺) ≥ −δ``.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.safety import Obstacle, SafetyFilter

DT = 0.01
ACCEL = 1.0
BETA = 0.5 * ACCEL  # the default braking bound of the backup form
D_MIN = 0.15
R_ROBOT, MARGIN = 0.055, 0.03
ARENA = (-1.0, 1.0, -1.0, 1.0)
DELTA = 1e-5 + 1e-9  # the check tolerance δ plus its absolute slack (filter._CHECK_TOL)


def _s(V):
    sig = np.hypot(V[0], V[1])
    lam, eps = DT / 2, BETA * DT
    return sig**2 / (2 * BETA) + lam * (np.sqrt(sig**2 + eps**2) - eps)


def _barriers(P, V, obstacles):
    s = _s(V)
    n = P.shape[1]
    i, j = np.triu_indices(n, 1)
    out = [np.hypot(*(P[:, i] - P[:, j])) - D_MIN - s[i] - s[j]]
    sig = np.maximum(np.hypot(V[0], V[1]), 1e-300)
    for c, r in obstacles:
        dp = P - np.asarray(c)[:, None]
        d = np.hypot(dp[0], dp[1])
        approach = np.maximum(-(dp * V).sum(0) / d, 0.0)  # speed towards the centre
        out.append(d - (r + R_ROBOT + MARGIN) - approach * s / sig)
    x0, x1, y0, y1 = ARENA
    for dist, vn in ((P[0] - x0, -V[0]), (x1 - P[0], V[0]), (P[1] - y0, -V[1]), (y1 - P[1], V[1])):
        out.append(dist - R_ROBOT - np.maximum(vn, 0.0) * s / sig)
    return np.concatenate(out)


def _state(rng, n, m):
    """A state inside the safe set and close to its boundary: random positions and velocity
    directions, the velocities scaled up (bisection) until the smallest barrier is in
    [0, 1 mm] (None if the positions alone are outside)."""
    for _ in range(200):
        obstacles = [(rng.uniform(-0.6, 0.6, 2), rng.uniform(0.05, 0.2)) for _ in range(m)]
        P = rng.uniform(-0.9, 0.9, (2, n))
        V = rng.normal(0.0, 1.0, (2, n))
        if _barriers(P, 0.0 * V, obstacles).min() < 1e-3:
            continue
        lo, hi = 0.0, 4.0
        if _barriers(P, hi * V, obstacles).min() >= 0.0:
            return P, hi * V, obstacles, _barriers(P, hi * V, obstacles)
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if _barriers(P, mid * V, obstacles).min() >= 0.0:
                lo = mid
            else:
                hi = mid
        return P, lo * V, obstacles, _barriers(P, lo * V, obstacles)
    return None


@settings(max_examples=60)
@given(
    seed=st.integers(0, 2**31 - 1),
    n=st.integers(2, 8),
    m=st.integers(0, 2),
    integrator=st.sampled_from(["zoh", "euler"]),
    scale=st.sampled_from([0.3, 1.0, 3.0]),
)
def test_safety_backup_one_step_stays_in_the_safe_set(seed, n, m, integrator, scale):
    rng = np.random.default_rng(seed)
    state = _state(rng, n, m)
    if state is None:
        return
    P, V, obstacles, _h = state
    f = SafetyFilter(d_min=D_MIN, accel_max=ACCEL, arena=ARENA)
    U_nom = rng.normal(0.0, scale, (2, n))
    res = f.filter(P, V, U_nom, [Obstacle(c, (0, 0), r) for c, r in obstacles])
    U = res.u
    assert np.all(np.abs(U) <= ACCEL + 1e-9)
    c = 0.5 if integrator == "zoh" else 1.0
    P1 = P + V * DT + c * DT * DT * U
    V1 = V + U * DT
    h1 = _barriers(P1, V1, obstacles)
    assert h1.min() >= -DELTA, (h1.min(), res.status, res.theta)
    assert res.fallback is None  # the braking backup is always a feasible point


def test_safety_backup_brake_is_the_fallback_point():
    """The backup input (brake along the velocity, never reversing) is what the brake policy
    applies, and it lies in the box."""
    P = np.array([[0.0, 0.5], [0.0, 0.0]])
    V = np.array([[0.3, 0.0], [0.4, 0.002]])
    f = SafetyFilter(d_min=D_MIN, accel_max=ACCEL)
    prob = f.build(P, V, np.zeros((2, 2)))
    ub = prob.backup
    np.testing.assert_allclose(ub[:, 0], -BETA * V[:, 0] / np.hypot(*V[:, 0]))
    np.testing.assert_allclose(ub[:, 1], -V[:, 1] / DT)  # slow: stopped in one step
    np.testing.assert_allclose(f.brake_input(prob), ub)
