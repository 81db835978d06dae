"""harness.utilities.transformations: parity with rps, known answers, finite differences."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from harness.utilities import transformations as ht

rt = pytest.importorskip("rps.utilities.transformations")

N_ROBOTS = st.integers(min_value=1, max_value=12)


@st.composite
def poses_and_commands(draw):
    n = draw(N_ROBOTS)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    poses = np.vstack(
        (rng.uniform(-1.6, 1.6, n), rng.uniform(-1, 1, n), rng.uniform(-np.pi, np.pi, n))
    )
    dxi = rng.uniform(-0.3, 0.3, (2, n))
    dxu = np.vstack((rng.uniform(-0.25, 0.25, n), rng.uniform(-4, 4, n)))
    return poses, dxi, dxu


@given(poses_and_commands(), st.floats(0.2, 2.0), st.floats(0.0, 5.0))
def test_si_to_uni_dynamics_matches_rps(data, gain, limit):
    poses, dxi, _ = data
    ours = ht.create_si_to_uni_dynamics(gain, limit)(dxi, poses)
    ref = rt.create_si_to_uni_dynamics(gain, limit)(dxi.copy(), poses.copy())
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


@given(poses_and_commands(), st.floats(0.01, 0.2), st.floats(0.0, 5.0))
def test_si_to_uni_mapping_matches_rps(data, l, limit):
    poses, dxi, _ = data
    ours_dyn, ours_states = ht.create_si_to_uni_mapping(l, limit)
    ref_dyn, ref_states = rt.create_si_to_uni_mapping(l, limit)
    np.testing.assert_allclose(ours_dyn(dxi, poses), ref_dyn(dxi.copy(), poses.copy()), atol=1e-9)
    np.testing.assert_allclose(ours_states(poses), ref_states(poses.copy()), atol=1e-9)


@given(poses_and_commands(), st.floats(0.01, 0.2))
def test_uni_to_si_dynamics_matches_rps(data, l):
    poses, _, dxu = data
    ours = ht.create_uni_to_si_dynamics(l)(dxu, poses)
    ref = rt.create_uni_to_si_dynamics(l)(dxu.copy(), poses.copy())
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


@given(poses_and_commands())
def test_uni_to_si_dynamics_is_the_derivative_of_the_point_map(data):
    # Finite difference: d/dt p(x(t)) along the exact unicycle flow equals ṗ = R(θ)diag(1, l)u.
    poses, _, dxu = data
    l = 0.05
    _, points = ht.create_si_to_uni_mapping(l)
    dyn = ht.create_uni_to_si_dynamics(l)
    eps = 1e-6

    def moved(t):
        x = poses.copy()
        x[0] += t * dxu[0] * np.cos(poses[2])
        x[1] += t * dxu[0] * np.sin(poses[2])
        x[2] += t * dxu[1]
        return x

    fd = (points(moved(eps)) - points(moved(-eps))) / (2 * eps)
    np.testing.assert_allclose(dyn(dxu, poses), fd, atol=1e-6)


@given(poses_and_commands())
def test_projection_mapping_inverts_forward_map_within_the_limit(data):
    poses, _, dxu = data
    dxu[1] = np.clip(dxu[1], -np.pi, np.pi)
    fwd = ht.create_uni_to_si_dynamics(0.05)
    inv, _ = ht.create_si_to_uni_mapping(0.05)
    np.testing.assert_allclose(inv(fwd(dxu, poses), poses), dxu, atol=1e-9)


def test_si_to_uni_mapping_clips_omega_and_inf_disables_the_clip():
    poses = np.array([[0.0], [0.0], [0.0]])
    dxi = np.array([[0.0], [0.5]])  # purely lateral: ω = 0.5 / 0.05 = 10 rad/s
    clipped, _ = ht.create_si_to_uni_mapping(0.05)
    free, _ = ht.create_si_to_uni_mapping(0.05, np.inf)
    np.testing.assert_allclose(clipped(dxi, poses), [[0.0], [np.pi]])
    np.testing.assert_allclose(free(dxi, poses), [[0.0], [10.0]])


def test_backwards_motion_known_answers():
    # Heading 0; targets ahead-left (45°) and behind-left (135°) with gain 1, ω_lim = π.
    f = ht.create_si_to_uni_dynamics_with_backwards_motion(1, np.pi)
    poses = np.zeros((3, 2))
    s = np.sqrt(0.5) * 0.2
    dxi = np.array([[s, -s], [s, s]])
    out = f(dxi, poses)
    # ahead-left: v = +0.2·cos45°, ω = π·(π/4)/(π/2) = π/2 (turn left)
    # behind-left: reverse; the robot's back points at 180°, target at 135° → the back must
    # turn right (clockwise) by 45°: v = −0.2·cos45°, ω = −π/2.
    np.testing.assert_allclose(out, [[s, -s], [np.pi / 2, -np.pi / 2]], atol=1e-12)
    # the forward-only mapping turns towards the target instead (90° + 45° → 1.5·π)
    fwd = ht.create_si_to_uni_dynamics(1, np.pi)(dxi, poses)
    np.testing.assert_allclose(fwd[1], [np.pi / 2, 1.5 * np.pi], atol=1e-12)


def test_v2_uni_to_si_mapping_round_trip():
    rng = np.random.default_rng(4)
    poses = np.vstack((rng.uniform(-1, 1, (2, 5)), rng.uniform(-np.pi, np.pi, 5)))
    dyn, back = ht.create_uni_to_si_mapping(0.03)
    _, to_points = ht.create_si_to_uni_mapping(0.03)
    np.testing.assert_allclose(back(poses, to_points(poses)), poses[:2], atol=1e-15)
    dxu = rng.uniform(-1, 1, (2, 5))
    np.testing.assert_allclose(dyn(dxu, poses), ht.create_uni_to_si_dynamics(0.03)(dxu, poses))


def test_inputs_are_not_modified():
    rng = np.random.default_rng(5)
    poses = np.vstack((rng.uniform(-1, 1, (2, 4)), rng.uniform(-np.pi, np.pi, 4)))
    dxi = rng.uniform(-1, 1, (2, 4)) * 5
    p0, d0 = poses.copy(), dxi.copy()
    ht.create_si_to_uni_mapping()[0](dxi, poses)
    ht.create_si_to_uni_dynamics()(dxi, poses)
    ht.create_si_to_uni_dynamics_with_backwards_motion()(dxi, poses)
    np.testing.assert_array_equal(poses, p0)
    np.testing.assert_array_equal(dxi, d0)
