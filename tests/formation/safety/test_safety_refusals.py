"""Every refusal of the safety filter's new options raises its named error (and the builtin)."""

from __future__ import annotations

import numpy as np
import pytest

from formation.errors import FormationError, HarnessError, RangeError
from formation.safety import (
    Obstacle,
    ObstacleMarginError,
    SafetyFilter,
    SensingRadiusError,
)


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
    """Backup form: D_min + 2 s(σ_max) + 2(σ_max Δt + α Δt²)."""
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    f.barriers(20)
    V = np.zeros((2, 20))
    V[0, 3] = 0.8
    beta, dt, lam = 0.5, 0.01, 0.005
    eps = beta * dt
    s = 0.8**2 / (2 * beta) + lam * (np.sqrt(0.8**2 + eps**2) - eps)
    assert f.required_sensing_radius(V) == pytest.approx(0.15 + 2 * s + 2 * (0.8 * dt + dt * dt))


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
