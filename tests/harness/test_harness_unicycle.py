"""robot_models.unicycle: known answers, round trips and the two saturation rules."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from robot_models import unicycle as uni

finite = st.floats(-5, 5, allow_nan=False)


def test_constants_are_the_v1_values():
    assert uni.TIME_STEP == 0.033
    assert uni.BOUNDARIES == (-1.6, -1.0, 3.2, 2.0)
    assert uni.ROBOT_DIAMETER == 0.11
    assert uni.WHEEL_RADIUS == 0.016
    assert uni.BASE_LENGTH == 0.105
    assert uni.MAX_LINEAR_VELOCITY == 0.2
    assert uni.MAX_WHEEL_VELOCITY == pytest.approx(12.5, abs=1e-12)
    # 2·v_max/d with the body diameter (V1's formula), not the axle length.
    assert uni.MAX_ANGULAR_VELOCITY == pytest.approx(0.4 / 0.11, rel=1e-14)
    assert (uni.COLLISION_DIAMETER, uni.COLLISION_OFFSET) == (0.135, 0.025)


def test_uni_to_wheels_known_answer():
    # v = 0.1, ω = 1: φ̇_L = (0.2 − 0.105)/0.032 = 2.96875, φ̇_R = (0.2 + 0.105)/0.032 = 9.53125
    w = uni.uni_to_wheels(np.array([[0.1], [1.0]]))
    np.testing.assert_allclose(w, [[2.96875], [9.53125]], rtol=1e-14)
    # pure rotation: wheels opposite, |φ̇| = Lω/(2r)
    w = uni.uni_to_wheels(np.array([[0.0], [2.0]]))
    np.testing.assert_allclose(w[:, 0], [-0.105 * 2 / 0.032, 0.105 * 2 / 0.032], rtol=1e-14)


# The GRITSbot's published drive constants, as the Robotarium simulator defines them
# (robotarium/robotarium_python_simulator, rps/robotarium_abc.py: ``wheel_radius = 0.016``,
# ``base_length = 0.105``, ``max_linear_velocity = 0.2``, ``max_wheel_velocity =
# max_linear_velocity / wheel_radius``; the MATLAB simulator has the same values; tabulated in
# robotarium-api.md §1.3, with V2's BASE_LENGTH = 0.11 noted there as a discrepancy).
GRITSBOT_WHEEL_RADIUS = 0.016  # m
GRITSBOT_BASE_LENGTH = 0.105  # m
GRITSBOT_MAX_WHEEL_SPEED = 12.5  # rad/s


def test_wheel_constants_are_the_published_gritsbot_values():
    assert uni.WHEEL_RADIUS == GRITSBOT_WHEEL_RADIUS
    assert uni.BASE_LENGTH == GRITSBOT_BASE_LENGTH
    assert uni.MAX_WHEEL_VELOCITY == pytest.approx(GRITSBOT_MAX_WHEEL_SPEED, rel=1e-15)
    # full speed ahead puts both wheels exactly on the limit
    w = uni.uni_to_wheels(np.array([[0.2], [0.0]]))
    np.testing.assert_allclose(w[:, 0], [12.5, 12.5], rtol=1e-15)
    # turning on the spot, the wheels reach the limit at ω = 2 r φ̇_max / L = 0.4 / 0.105
    w = uni.uni_to_wheels(np.array([[0.0], [0.4 / 0.105]]))
    np.testing.assert_allclose(w[:, 0], [-12.5, 12.5], rtol=1e-14)


def test_wheels_to_uni_known_answers():
    # the inverse of test_uni_to_wheels_known_answer's numbers, by hand:
    # v = 0.016·(2.96875 + 9.53125)/2 = 0.1, ω = 0.016·(9.53125 − 2.96875)/0.105 = 1.0
    out = uni.wheels_to_uni(np.array([[2.96875, 12.5, -12.5], [9.53125, 12.5, 12.5]]))
    np.testing.assert_allclose(out[:, 0], [0.1, 1.0], rtol=1e-14)
    np.testing.assert_allclose(out[:, 1], [0.2, 0.0], rtol=1e-15, atol=0)
    # opposite wheels at the limit: v = 0, ω = 0.016·25/0.105 (counter-clockwise: right wheel +)
    np.testing.assert_allclose(out[:, 2], [0.0, 0.4 / 0.105], rtol=1e-14, atol=0)


@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=8))
def test_wheels_match_the_published_differential_drive_formulas(cmds):
    """Both maps against robotarium-api.md §1.4 written out with the published constants."""
    r, L = GRITSBOT_WHEEL_RADIUS, GRITSBOT_BASE_LENGTH
    x = np.array(cmds, dtype=float).T
    v, w = x
    left, right = (2 * v - L * w) / (2 * r), (2 * v + L * w) / (2 * r)
    scale = np.abs(v) / r + np.abs(w) * L / r  # magnitudes of the terms, for round-off
    got = uni.uni_to_wheels(x)
    assert np.all(np.abs(got - np.vstack((left, right))) <= 1e-14 * scale + 1e-300)
    # the same numbers read as wheel speeds [φ̇_L; φ̇_R]
    v_ref, w_ref = r * (x[0] + x[1]) / 2, r * (x[1] - x[0]) / L
    mag = np.abs(x[0]) + np.abs(x[1])
    got = uni.wheels_to_uni(x)
    assert np.all(np.abs(got[0] - v_ref) <= 4e-15 * r * mag + 1e-300)
    assert np.all(np.abs(got[1] - w_ref) <= 4e-15 * r / L * mag + 1e-300)


@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-20, 20)), min_size=1, max_size=8))
def test_threshold_wheels_keeps_wheels_within_limit(cmds):
    dxu = np.array(cmds, dtype=float).T
    out = uni.threshold_wheels(dxu)
    wheels_in = uni.uni_to_wheels(dxu)
    wheels_out = uni.uni_to_wheels(out)
    assert np.all(np.abs(wheels_out) <= uni.MAX_WHEEL_VELOCITY + 1e-9)
    inside = np.all(np.abs(wheels_in) <= uni.MAX_WHEEL_VELOCITY, axis=0)
    # unsaturated robots keep their command bit for bit
    np.testing.assert_array_equal(out[:, inside], dxu[:, inside])
    # saturated wheels sit exactly on the limit with their sign; the others are unchanged
    over = np.abs(wheels_in) > uni.MAX_WHEEL_VELOCITY
    np.testing.assert_allclose(
        wheels_out[over], uni.MAX_WHEEL_VELOCITY * np.sign(wheels_in[over]), atol=1e-9
    )
    np.testing.assert_allclose(wheels_out[~over], wheels_in[~over], atol=1e-9)


def test_threshold_wheels_known_answer_and_no_mutation():
    # v = 0.4 m/s straight: both wheels 25 rad/s → clipped to 12.5 → v = 0.2, ω = 0
    dxu = np.array([[0.4], [0.0]])
    out = uni.threshold_wheels(dxu)
    np.testing.assert_allclose(out, [[0.2], [0.0]], atol=1e-15)
    assert dxu[0, 0] == 0.4


def test_clamp_uni_is_the_2020_rule():
    dxu = np.array([[0.5, -0.3, 0.1], [10.0, -0.5, -9.0]])
    out = uni.clamp_uni(dxu)
    np.testing.assert_array_equal(out[0], [0.2, -0.2, 0.1])
    np.testing.assert_array_equal(
        out[1], [uni.MAX_ANGULAR_VELOCITY, -0.5, -uni.MAX_ANGULAR_VELOCITY]
    )
    assert dxu[0, 0] == 0.5  # caller's array untouched


def test_integrate_unicycle_known_answer_and_wrapping():
    poses = np.array([[0.0, 1.0], [0.0, -0.5], [0.0, np.pi - 0.01]])
    dxu = np.array([[0.1, 0.0], [0.0, 1.0]])
    out = uni.integrate_unicycle(poses, dxu, 0.033)
    np.testing.assert_allclose(out[:, 0], [0.0033, 0.0, 0.0], atol=1e-15)
    # θ = π − 0.01 + 0.033 wraps to −π + 0.023
    np.testing.assert_allclose(out[:, 1], [1.0, -0.5, -np.pi + 0.023], atol=1e-12)
    assert poses[2, 1] == np.pi - 0.01
