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


@given(st.lists(st.tuples(finite, finite), min_size=1, max_size=8))
def test_wheels_round_trip(cmds):
    dxu = np.array(cmds, dtype=float).T
    back = uni.wheels_to_uni(uni.uni_to_wheels(dxu))
    np.testing.assert_allclose(back, dxu, atol=1e-12)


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
