"""Every refusal of the safety filter's new options raises its named error (and the builtin)."""

from __future__ import annotations

import numpy as np
import pytest

from formation.errors import FormationError, HarnessError, RangeError, ShapeError
from formation.safety import (
    Obstacle,
    ObstacleMarginError,
    SafetyFilter,
    SensingRadiusError,
)
from formation.safety.arena import ArenaBarrier


def _crowd(n=20, speed=0.5):
    rng = np.random.default_rng(0)
    P = np.stack([np.arange(n) * 0.3, np.zeros(n)])
    V = np.stack([np.full(n, speed), rng.normal(0, 0.01, n)])
    return P, V


@pytest.mark.parametrize("form", ["backup", "exact"])
def test_safety_small_explicit_sensing_radius_is_refused(form):
    P, V = _crowd()
    f = SafetyFilter(d_min=0.15, accel_max=1.0, sensing_radius=0.3, cbf_form=form)
    need = f.barriers(20) and f.required_sensing_radius(V)
    assert need > 0.3
    with pytest.raises(SensingRadiusError, match=r"sensing_radius = 0.3 m is below") as info:
        f.filter(P, V, np.zeros_like(P))
    assert isinstance(info.value, RangeError) and isinstance(info.value, ValueError)
    assert isinstance(info.value, HarnessError)


def test_safety_sensing_radius_auto_and_large_explicit_value_run():
    P, V = _crowd()
    SafetyFilter(d_min=0.15, accel_max=1.0).filter(P, V, np.zeros_like(P))
    SafetyFilter(d_min=0.15, accel_max=1.0, sensing_radius=5.0).filter(P, V, np.zeros_like(P))


def test_safety_required_sensing_radius_formula():
    """Backup form: D_min + 2 s(σ⁺) + 2(σ_max Δt + √2 α Δt²), σ⁺ = σ_max + √2 α Δt (by hand)."""
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    f.barriers(20)
    V = np.zeros((2, 20))
    V[0, 3] = 0.8
    beta, dt, lam = 0.5, 0.01, 0.005
    eps = beta * dt
    fast = 0.8 + np.sqrt(2) * dt
    s = fast**2 / (2 * beta) + lam * (np.sqrt(fast**2 + eps**2) - eps)
    expected = 0.15 + 2 * s + 2 * (0.8 * dt + np.sqrt(2) * dt * dt)
    assert f.required_sensing_radius(V) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("form", ["backup", "exact"])
@pytest.mark.parametrize("integrator", ["zoh", "euler"])
def test_safety_no_pair_enters_the_sensing_radius_in_violation(form, integrator):
    """A pair just outside the required radius has h ≥ 0 one step later, for the worst inputs
    in the box: the corners (‖u‖ = √2 α) and the line of centres clipped to the box, each robot
    towards the other, at random speeds up to the largest one and random directions.  (With
    the speed gain of the step left out of the radius, as before, h fell to -3.4 mm in one step
    on the 50-robot swap.)"""
    rng = np.random.default_rng(7)
    alpha, beta, dt, d_min = 1.0, 0.5 if form == "backup" else 1.0, 0.01, 0.15
    f = SafetyFilter(d_min=d_min, accel_max=alpha, cbf_form=form)
    f.barriers(20)
    lam, eps = 0.5 * dt, beta * dt
    corners = np.array([[1, 1], [1, -1], [-1, 1], [-1, -1]], float).T * alpha
    worst = np.inf
    for _ in range(400):
        smax = rng.uniform(0.0, 1.5)
        V = np.zeros((2, 20))
        V[:, 0] = smax * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
        V[:, 1] = rng.uniform(0, smax) * np.array(
            [np.cos(b := rng.uniform(0, 2 * np.pi)), np.sin(b)]
        )
        R = f.required_sensing_radius(V)
        n = np.array([np.cos(c := rng.uniform(0, 2 * np.pi)), np.sin(c)])
        p0, p1 = np.zeros(2), (R + 1e-9) * n
        toward = np.clip(n * alpha / max(abs(n[0]), abs(n[1])), -alpha, alpha)
        inputs = [(u0, u1) for u0 in [*corners.T, toward] for u1 in [*corners.T, -toward]]
        for u0, u1 in inputs:
            q, w = [], []
            for p, v, u in ((p0, V[:, 0], u0), (p1, V[:, 1], u1)):
                v1 = v + u * dt
                q.append(p + (v1 * dt if integrator == "euler" else v * dt + 0.5 * u * dt * dt))
                w.append(float(np.hypot(*v1)))
            d = float(np.hypot(*(q[0] - q[1])))
            if form == "backup":
                s = [x * x / (2 * beta) + lam * (np.sqrt(x * x + eps * eps) - eps) for x in w]
                h = d - d_min - s[0] - s[1]
            else:  # [22]: closing speed at most w0 + w1, braking 2β
                h = d - d_min - (w[0] + w[1]) ** 2 / (4 * beta)
            worst = min(worst, h)
    assert worst >= 0.0, worst


def test_safety_sensing_radius_keyword_refused():
    with pytest.raises(RangeError, match="sensing_radius"):
        SafetyFilter(sensing_radius="big")


@pytest.mark.parametrize("name", ["obstacle_d_min", "sheet_d_min"])
def test_safety_explicit_obstacle_margin_below_radius_is_refused(name):
    f = SafetyFilter(d_min=0.15, accel_max=1.0, **{name: 0.15})
    P = np.array([[0.0, 1.0], [0.0, 0.0]])
    with pytest.raises(ObstacleMarginError, match=rf"{name} = 0.15 m is not above the radius 0.2"):
        f.filter(P, np.zeros((2, 2)), np.zeros((2, 2)), [Obstacle((0.5, 0.5), (0, 0), 0.2)])
    # above the radius is accepted
    g = SafetyFilter(d_min=0.15, accel_max=1.0, **{name: 0.3})
    g.filter(P, np.zeros((2, 2)), np.zeros((2, 2)), [Obstacle((0.5, 0.8), (0, 0), 0.2)])


def test_safety_obstacle_accel_bound_validated_and_refused_beyond_authority():
    with pytest.raises(RangeError, match=r"Obstacle accel_max must be >= 0.0"):
        Obstacle((0, 0), (0, 0), 0.1, accel_max=-1.0)
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P = np.array([[0.0], [0.0]])
    with pytest.raises(FormationError, match=r"declares accel_max 1.5 m/s²"):
        f.filter(P, np.zeros((2, 1)), np.zeros((2, 1)), [Obstacle((1, 0), (-0.1, 0), 0.1, 1.5)])


def test_safety_obstacle_tuple_with_accel_and_static_flag():
    from formation.safety import obstacle_set

    obs = obstacle_set([((0, 0), (0, 0), 0.1), ((1, 0), (0, 0), 0.1, 0.2), ((2, 0), (0.1, 0), 0.1)])
    np.testing.assert_array_equal(obs.accel, [0.0, 0.2, 0.0])
    np.testing.assert_array_equal(obs.static, [True, False, False])
    assert Obstacle((0, 0), (0, 0), 0.1).static
    assert not Obstacle((0, 0), (0, 0), 0.1, accel_max=0.1).static


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"integrator": "rk4"}, "integrator must be one of"),
        ({"relax_weight": 0.5}, "relax_weight"),
        ({"sheet_margin": -0.1}, "sheet_margin"),
        ({"on_infeasible": "stop"}, "on_infeasible must be one of"),
    ],
)
def test_safety_new_option_values_refused(options, match):
    with pytest.raises(RangeError, match=match):
        SafetyFilter(**options)


def test_safety_arena_without_room_inside_its_margin_is_refused():
    with pytest.raises(RangeError, match=r"arena = \(0.0, 0.05, 0.0, 0.05\) leaves no room"):
        SafetyFilter(d_min=0.15, accel_max=1.0, arena=(0, 0.05, 0, 0.05))
    with pytest.raises(
        RangeError,
        match=r"ArenaBarrier bounds = \(0.0, 1.0, 0.0, 0.2\) leaves no room inside margin = 0.1 m",
    ):
        ArenaBarrier((0, 1.0, 0, 0.2), margin=0.1)
    SafetyFilter(d_min=0.15, accel_max=1.0, arena=(0, 0.2, 0, 0.2))  # 0.09 m of room: accepted


def test_safety_complex_positions_are_refused():
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P = np.array([[0.0, 1.0], [0.0, 0.0]]) + 1e-3j
    with pytest.raises(ShapeError, match=r"P must be real, got a complex array"):
        f.filter(P, np.zeros((2, 2)), np.zeros((2, 2)))


def test_safety_robot_at_an_obstacle_centre_is_named():
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P = np.array([[0.0, 1.0], [0.0, 0.0]])
    Z = np.zeros((2, 2))
    with pytest.raises(FormationError, match=r"robot 1 and obstacle 0 are at the same position"):
        f.filter(P, Z, Z, [Obstacle((1.0, 0.0), (0.0, 0.0), 0.1)])


def test_safety_required_sensing_radius_before_the_first_call():
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    V = np.zeros((2, 20))
    V[0, 0] = 0.5
    # by hand: β = 0.5, Δt = 0.01, σ⁺ = 0.5 + √2·0.01, s(σ) = σ²/(2β) + λ(√(σ² + ε²) − ε)
    fast, lam, eps = 0.5 + np.sqrt(2) * 0.01, 0.005, 0.005
    s = fast**2 + lam * (np.sqrt(fast**2 + eps**2) - eps)
    expected = 0.15 + 2 * s + 2 * (0.5 * 0.01 + np.sqrt(2) * 1e-4)
    assert f.required_sensing_radius(V) == pytest.approx(expected, rel=1e-12)
