"""Recovery outside the safe set (default form): a state that measurement noise or unmodelled
motion put at ``h < 0`` is asked to come back, ``h(x⁺) ≥ (1 − γ)h``, wherever the hard rows allow
it jointly; otherwise the certified "no worse" target ``h(x⁺) ≥ h`` that the braking backup always
meets (docs/safety.md, *Recovery and measurement noise*)."""

from __future__ import annotations

import numpy as np

from formation.safety import Obstacle, SafetyFilter

DT = 0.01
GAMMA = 3.0 * DT
D = 0.16 + 0.055 + 0.03  # the default D_min of an obstacle of radius 0.16 m


def _h_obstacle(P, V, c):
    """Static-obstacle barrier of the default form at rest (V = 0): ‖p − c‖ − D."""
    assert not np.any(V)
    return float(np.hypot(*(P[:, 0] - c))) - D


def test_safety_recovery_robot_at_rest_inside_the_barrier_is_pushed_back():
    c = np.array([0.0, 0.0])
    P = np.array([[D - 1e-3], [0.0]])  # 1 mm inside, at rest
    V = np.zeros((2, 1))
    f = SafetyFilter(d_min=0.15, accel_max=1.0, integrator="zoh")
    h0 = _h_obstacle(P, V, c)
    # the nominal input pushes straight into the obstacle at the box bound
    res = f.filter(P, V, np.array([[-1.0], [0.0]]), [Obstacle(c, (0, 0), 0.16)])
    U = res.u
    P1 = P + V * DT + 0.5 * DT * DT * U
    d1 = float(np.hypot(*(P1[:, 0] - c)))
    # the robot is accelerated away from the obstacle (the "no worse" target alone would let
    # it stay at rest), and the step keeps the next barrier (with the stopping distance of the
    # new speed, moving away: no approach term) at least (1 - γ)h0 up to the check tolerance
    assert U[0, 0] > 0.0
    assert d1 - D >= (1.0 - GAMMA) * h0 - 1e-9
    assert res.fallback is None and not res.relaxed


def test_safety_recovery_conflicting_rows_fall_back_to_the_certified_target():
    """Two robots squeezed between two obstacles, both inside: recovery for every row at once is
    impossible in one step; the filter then keeps every row "no worse" (no relaxation, no
    fallback) and the hard barriers do not decrease."""
    c1, c2 = np.array([-0.5, 0.0]), np.array([0.5, 0.0])
    gap = 1.0 - 2 * D  # between the two D circles: 0.51 m
    assert gap > 0.15
    P = np.array([[-0.5 + D - 1e-3, 0.5 - D + 1e-3], [0.0, 0.0]])
    V = np.zeros((2, 2))
    f = SafetyFilter(d_min=gap - 1e-3, accel_max=0.001, integrator="zoh")
    res = f.filter(P, V, np.zeros((2, 2)), [Obstacle(c1, (0, 0), 0.16), Obstacle(c2, (0, 0), 0.16)])
    assert res.fallback is None and not res.relaxed
    assert res.problem._check.get("used_safe") is True  # recovery needs 0.6 m/s² > the box
    P1 = P + 0.5 * DT * DT * res.u
    d = [float(np.hypot(*(P1[:, 0] - c1))) - D, float(np.hypot(*(P1[:, 1] - c2))) - D]
    assert min(d) >= -1e-3 - 1e-9  # no worse
