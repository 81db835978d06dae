"""Step-for-step parity of harness.robotarium.Robotarium with the reference rps package."""

import contextlib
import io

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from harness.robotarium import Robotarium
from robot_models import unicycle as uni

rps_robotarium = pytest.importorskip("rps.robotarium")
rps_abc = pytest.importorskip("rps.robotarium_abc")


@pytest.fixture(autouse=True)
def _fresh_rps_errors():
    # rps keeps _validate's error dict as a mutable default shared by every instance in the
    # process; empty it so each reference run starts from zero counts.
    rps_abc.RobotariumABC._validate.__defaults__[0].clear()
    yield
    rps_abc.RobotariumABC._validate.__defaults__[0].clear()


def _poses(rng, n):
    return np.vstack(
        (rng.uniform(-1.4, 1.4, n), rng.uniform(-0.8, 0.8, n), rng.uniform(-np.pi, np.pi, n))
    )


def _within_limits(rng, n):
    """Commands whose wheel speeds stay within ±12.5 rad/s (|v| ≤ 0.1, |ω| ≤ 1.5)."""
    return np.vstack((rng.uniform(-0.1, 0.1, n), rng.uniform(-1.5, 1.5, n)))


def _beyond_limits(rng, n):
    return np.vstack((rng.uniform(-0.5, 0.5, n), rng.uniform(-8, 8, n)))


@pytest.mark.slow
@settings(max_examples=15)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 12))
def test_default_run_equals_rps_within_limits(seed, n):
    rng = np.random.default_rng(seed)
    ic = _poses(rng, n)
    ours = Robotarium(n, False, False, ic.copy())
    ref = rps_robotarium.Robotarium(n, False, False, ic.copy())
    for _ in range(40):
        a, b = ours.get_poses(), ref.get_poses().copy()
        np.testing.assert_array_equal(a, b)
        dxu = _within_limits(rng, n)
        assert np.all(np.abs(uni.uni_to_wheels(dxu)) <= 12.5)
        ours.set_velocities(np.arange(n), dxu.copy())
        ref.set_velocities(np.arange(n), dxu.copy())
        ours.step()
        ref.step()
    np.testing.assert_array_equal(ours.get_poses(), ref.get_poses())


@settings(max_examples=10)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 10))
def test_v_omega_rule_equals_rps_beyond_limits(seed, n):
    rng = np.random.default_rng(seed)
    ic = _poses(rng, n)
    ours = Robotarium(n, False, False, ic.copy(), saturation="v_omega")
    ref = rps_robotarium.Robotarium(n, False, False, ic.copy())
    for _ in range(30):
        np.testing.assert_array_equal(ours.get_poses(), ref.get_poses())
        dxu = _beyond_limits(rng, n)
        ours.set_velocities(np.arange(n), dxu.copy())
        ref.set_velocities(np.arange(n), dxu.copy())
        ours.step()
        ref.step()
    np.testing.assert_array_equal(ours.get_poses(), ref.get_poses())


@settings(max_examples=10)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 10))
def test_per_wheel_rule_equals_rps_step_on_rps_thresholded_commands(seed, n):
    """Current master thresholds each wheel in step(); rps 2020 has the helpers but does not
    call them, so the reference is rps's own _uni_to_diff → clip → _diff_to_uni fed to its
    step() directly (bypassing its v/ω clamp)."""
    rng = np.random.default_rng(seed)
    ic = _poses(rng, n)
    ours = Robotarium(n, False, False, ic.copy())
    ref = rps_robotarium.Robotarium(n, False, False, ic.copy())
    differs = False
    for _ in range(30):
        np.testing.assert_allclose(ours.get_poses(), ref.get_poses(), rtol=0, atol=1e-12)
        dxu = _beyond_limits(rng, n)
        wheels = ref._uni_to_diff(dxu)
        over = np.abs(wheels) > ref.max_wheel_velocity
        wheels[over] = ref.max_wheel_velocity * np.sign(wheels[over])
        ref.velocities = ref._diff_to_uni(wheels)
        ours.set_velocities(np.arange(n), dxu.copy())
        differs |= not np.allclose(uni.clamp_uni(dxu), ref.velocities)
        ours.step()
        ref.step()
    np.testing.assert_allclose(ours.get_poses(), ref.get_poses(), rtol=0, atol=1e-12)
    # the two saturation rules really differ on these commands
    assert differs


def test_2020_checks_count_like_rps_and_print_the_same_report():
    rng = np.random.default_rng(7)
    n = 8
    # crowded start near a wall so that collisions and boundary errors happen
    ic = np.vstack((rng.uniform(1.3, 1.55, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-1, 1, n)))
    ours = Robotarium(n, False, False, ic.copy(), saturation="v_omega", checks="2020")
    ref = rps_robotarium.Robotarium(n, False, False, ic.copy())
    for _ in range(60):
        ours.get_poses()
        ref.get_poses()
        dxu = np.vstack((np.full(n, 0.3), rng.uniform(-6, 6, n)))
        ours.set_velocities(np.arange(n), dxu.copy())
        ref.set_velocities(np.arange(n), dxu.copy())
        ours.step()
        ref.step()
    errs = ref._errors
    assert errs["boundary"] > 0 and errs["collision"] > 0 and errs["actuator"] > 0
    got = ours.errors
    assert (got["boundary"], got["collision"], got["actuator"]) == (
        errs["boundary"],
        errs["collision"],
        errs["actuator"],
    )
    out_a, out_b = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out_a):
        ours.call_at_scripts_end()
    with contextlib.redirect_stdout(out_b):
        ref.call_at_scripts_end()
    assert out_a.getvalue() == out_b.getvalue()


def test_no_error_report_matches_rps():
    ic = np.array([[0.0, 0.5], [0.0, 0.0], [0.0, 0.0]])
    ours = Robotarium(2, False, False, ic.copy())
    ref = rps_robotarium.Robotarium(2, False, False, ic.copy())
    for r in (ours, ref):
        for _ in range(100):
            r.get_poses()
            r.set_velocities(np.arange(2), np.zeros((2, 2)))
            r.step()
    out_a, out_b = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out_a):
        ours.call_at_scripts_end()
    with contextlib.redirect_stdout(out_b):
        ref.call_at_scripts_end()
    assert out_a.getvalue() == out_b.getvalue()
    assert "approximately 4 real seconds" in out_a.getvalue()  # ceil(100 · 0.033)


def test_constants_equal_rps_attributes():
    ours = Robotarium(3, False, False)
    ref = rps_robotarium.Robotarium(3, False, False)
    for name in (
        "time_step",
        "boundaries",
        "robot_diameter",
        "wheel_radius",
        "base_length",
        "max_linear_velocity",
        "max_angular_velocity",
        "max_wheel_velocity",
        "robot_radius",
        "number_of_robots",
    ):
        assert getattr(ours, name) == getattr(ref, name), name


@pytest.mark.parametrize("n", [1, 6, 20])
def test_default_poses_follow_np_random_seed_like_rps(n):
    # a V1 script that seeds numpy's global generator and lets the Robotarium place the robots
    state = np.random.get_state()  # noqa: NPY002
    try:
        np.random.seed(42)  # noqa: NPY002
        ours = Robotarium(n, False, False).get_poses()
        np.random.seed(42)  # noqa: NPY002
        ref = rps_robotarium.Robotarium(n, False, False).get_poses().copy()
    finally:
        np.random.set_state(state)  # noqa: NPY002
    np.testing.assert_array_equal(ours, ref)
