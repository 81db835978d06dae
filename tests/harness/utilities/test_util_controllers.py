"""harness.utilities.controllers: parity with rps (V1 names), known answers (V2 names)."""

import contextlib
import io

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.utilities import controllers as hc

rc = pytest.importorskip("rps.utilities.controllers")


@st.composite
def poses_and_goals(draw, max_n=10):
    n = draw(st.integers(1, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    states = np.vstack(
        (rng.uniform(-1.6, 1.6, n), rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n))
    )
    goals = np.vstack(
        (rng.uniform(-1.6, 1.6, n), rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n))
    )
    # a few robots close to (or at) their goal exercise the other branches
    near = rng.random(n) < 0.3
    goals[:2, near] = states[:2, near] + rng.normal(0, 0.02, (2, int(near.sum())))
    return states, goals


@given(poses_and_goals(), st.floats(0.1, 3), st.floats(0.1, 3), st.floats(0.0, 0.3))
def test_si_position_controller_matches_rps(data, kx, ky, limit):
    states, goals = data
    ours = hc.create_si_position_controller(kx, ky, limit)(states[:2], goals[:2])
    ref = rc.create_si_position_controller(kx, ky, limit)(states[:2].copy(), goals[:2].copy())
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


@given(poses_and_goals(), st.floats(0.0, 3), st.floats(0.0, 5))
def test_clf_position_controller_matches_rps(data, kv, kw):
    states, goals = data
    ours = hc.create_clf_unicycle_position_controller(kv, kw)(states, goals[:2])
    ref = rc.create_clf_unicycle_position_controller(kv, kw)(states.copy(), goals[:2].copy())
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


@given(poses_and_goals())
def test_clf_pose_controller_matches_rps_and_prints_nothing(data):
    states, goals = data
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        ours = hc.create_clf_unicycle_pose_controller()(states, goals)
    assert printed.getvalue() == ""
    with contextlib.redirect_stdout(io.StringIO()):  # rps prints γ, e, cos α per robot
        ref = rc.create_clf_unicycle_pose_controller()(states.copy(), goals.copy())
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


def test_clf_pose_controller_is_finite_at_zero_alpha():
    # Robot straight behind its goal, facing it: α = 0, where rps divides 0/0.
    states = np.array([[0.0], [0.0], [0.0]])
    goals = np.array([[0.5], [0.0], [0.0]])
    out = hc.create_clf_unicycle_pose_controller(1, 2.7, 1)(states, goals)
    # v = γ e cos 0 = 0.5; ω = kα + γ cos α·1·(α + hθ̃) = 0 with θ̃ = 0
    np.testing.assert_allclose(out, [[0.5], [0.0]], atol=1e-15)
    states = np.array([[0.0], [-0.5], [np.pi / 2]])  # goal frame: target at θ̃ = π/2 … α = 0
    goals = np.array([[0.0], [0.0], [0.0]])
    out = hc.create_clf_unicycle_pose_controller(1, 2.7, 1)(states, goals)
    np.testing.assert_allclose(out, [[0.5], [np.pi / 2]], atol=1e-12)


@given(poses_and_goals())
def test_hybrid_pose_controller_matches_rps(data):
    states, goals = data
    ours = hc.create_hybrid_unicycle_pose_controller()(states, goals)
    ref = rc.create_hybrid_unicycle_pose_controller()(states.copy(), goals.copy())
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


def test_hybrid_pose_controller_uses_a_given_approach_state():
    states = np.zeros((3, 2))
    goals = np.array([[0.5, 0.5], [0.0, 0.0], [1.0, 1.0]])
    state = np.array([1.0, 0.0])
    out = hc.create_hybrid_unicycle_pose_controller()(states, goals, state)
    assert out[0, 0] > 0  # approaching: drives towards the goal
    np.testing.assert_allclose(out[:, 1], [0.0, 2.0])  # not approaching: turns, k_ω·1 rad
    np.testing.assert_array_equal(state, [1.0, 0.0])  # read, not written


def test_v2_pose_controller_clf_scales_to_the_wheel_limit():
    states = np.zeros((3, 2))
    goals = np.array([[2.0, 0.01], [0.0, 0.0], [0.0, 0.0]])
    ours = hc.create_pose_controller_clf()(states, goals)
    v1 = hc.create_clf_unicycle_pose_controller()(states, goals)
    r, L = 0.016, 0.105
    wheels = np.vstack(
        ((2 * ours[0] - L * ours[1]) / (2 * r), (2 * ours[0] + L * ours[1]) / (2 * r))
    )
    # robot 0 (far): v = 2 m/s → scaled so the fastest wheel is exactly 10 rad/s
    assert np.max(np.abs(wheels[:, 0])) == pytest.approx(10.0)
    v1_wheel = np.max(np.abs([(2 * v1[0, 0] - L * v1[1, 0]), (2 * v1[0, 0] + L * v1[1, 0])]))
    np.testing.assert_allclose(ours[:, 0], v1[:, 0] * 10.0 / (v1_wheel / (2 * r)))
    np.testing.assert_allclose(ours[:, 1], v1[:, 1])  # robot 1 (near): untouched


def test_v2_hybrid_controller_keeps_its_state_between_calls():
    ctrl = hc.create_pose_controller_hybrid()
    states = np.zeros((3, 1))
    at_goal_wrong_heading = np.array([[0.0], [0.0], [1.0]])
    out = ctrl(states, at_goal_wrong_heading)
    np.testing.assert_allclose(out, [[0.0], [2.0]])  # turn at fixed gain 2
    # 0.025 m away now: > position_error − epsilon (0.02) but < position_error (0.03): the
    # robot stopped approaching on the previous call, so it keeps turning
    drifted = np.array([[0.025], [0.0], [1.0]])
    np.testing.assert_allclose(ctrl(states, drifted), [[0.0], [2.0]])
    fresh = hc.create_pose_controller_hybrid()
    assert fresh(states, drifted)[0, 0] > 0  # a fresh controller approaches instead
    out, flags = hc.create_pose_controller_hybrid()(states, drifted, np.array([0.0]))
    np.testing.assert_allclose(out, [[0.0], [2.0]])
    np.testing.assert_array_equal(flags, [0.0])


def test_v2_parking_controllers_stop_within_tolerance():
    states = np.zeros((3, 2))
    goals = np.array([[0.01, 1.0], [0.0, 0.0], [0.1, 0.0]])
    for ctrl in (
        hc.create_pose_parking_controller_clf(),
        hc.create_pose_parking_controller_hybrid(),
    ):
        out = ctrl(states, goals)
        np.testing.assert_array_equal(out[:, 0], [0.0, 0.0])
        assert out[0, 1] > 0


def test_v2_uni_position_controller_is_si_control_of_the_projected_point():
    states = np.array([[0.0], [0.0], [0.0]])
    goals = np.array([[0.03], [0.1]])  # the point (0.03, 0) must move straight up at 0.08
    out = hc.create_uni_position_controller()(states, goals)
    # SI: 0.8·(0, 0.1) = (0, 0.08), norm < 0.15; v = 0, ω = 0.08 / 0.03
    np.testing.assert_allclose(out, [[0.0], [0.08 / 0.03]], atol=1e-12)
