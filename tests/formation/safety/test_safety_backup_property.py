"""Property: from any state inside the safe set of the default (backup) form, with any nominal
input, one filtered step keeps the state inside it (N = 2..8, static obstacles, arena walls),
for the exact zero-order hold and for semi-implicit Euler.

The safe set and its barriers are recomputed here from their definition (docs/safety.md):
``s(σ) = σ²/(2β) + λ(√(σ² + ε²) − ε)``, ``λ = Δt/2``, ``ε = βΔt``, and
``h = ‖p_i − p_j‖ − d_min − s_i − s_j`` (pairs), ``‖p_i − c‖ − D − s_i`` (obstacles, D = r + robot
radius + margin), ``(wall distance) − margin − s_i`` (walls).  The filter guarantees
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
DELTA = 1e-5


def _s(V):
    sig = np.hypot(V[0], V[1])
    lam, eps = DT / 2, BETA * DT
    return sig**2 / (2 * BETA) + lam * (np.sqrt(sig**2 + eps**2) - eps)


def _barriers(P, V, obstacles):
    s = _s(V)
    n = P.shape[1]
    i, j = np.triu_indices(n, 1)
    out = [np.hypot(*(P[:, i] - P[:, j])) - D_MIN - s[i] - s[j]]
    for c, r in obstacles:
        out.append(np.hypot(*(P - np.asarray(c)[:, None])) - (r + R_ROBOT + MARGIN) - s)
    x0, x1, y0, y1 = ARENA
    for dist in (P[0] - x0, x1 - P[0], P[1] - y0, y1 - P[1]):
        out.append(dist - R_ROBOT - s)
    return np.concatenate(out)


def _state(rng, n, m):
    """Rejection-sample a state with every barrier ≥ 0 (None if it takes too long)."""
    for _ in range(200):
        obstacles = [(rng.uniform(-0.6, 0.6, 2), rng.uniform(0.05, 0.2)) for _ in range(m)]
        P = rng.uniform(-0.9, 0.9, (2, n))
        V = rng.normal(0.0, 0.3, (2, n))
        h = _barriers(P, V, obstacles)
        if h.min() >= 0.0:
            return P, V, obstacles, h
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
