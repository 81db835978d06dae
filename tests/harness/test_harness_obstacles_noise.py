"""harness.obstacles trajectories and harness.noise (seeded, deterministic)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation.errors import ConfigError, NonFiniteError, RangeError, UnknownOptionError
from harness import CircleObstacle, MovingCircleObstacle, NoiseModel, Robotarium

SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]]


def test_static_circle():
    ob = CircleObstacle([0.5, -0.2], 0.16)
    c, v, r = ob.state(12.0)
    np.testing.assert_array_equal(c, [0.5, -0.2])
    np.testing.assert_array_equal(v, [0.0, 0.0])
    assert r == 0.16
    with pytest.raises(ValueError):
        ob.center[0] = 1.0  # read-only


@pytest.mark.parametrize(
    ("mode", "t", "pos", "vel"),
    [
        # path length 1 + 1 (+ √2 back to the start in loop mode), speed 0.5 m/s
        ("loop", 1.0, [0.5, 0.0], [0.5, 0.0]),
        ("loop", 3.0, [1.0, 0.5], [0.0, 0.5]),
        ("loop", 2 * (2 + np.sqrt(2)), [0.0, 0.0], [0.5, 0.0]),  # one lap: back at the start
        ("loop", 4 + np.sqrt(2), [0.5, 0.5], [-0.5 / np.sqrt(2), -0.5 / np.sqrt(2)]),
        ("pingpong", 5.0, [1.0, 0.5], [0.0, -0.5]),
        ("pingpong", 7.0, [0.5, 0.0], [-0.5, 0.0]),
        ("stop", 3.0, [1.0, 0.5], [0.0, 0.5]),
        ("stop", 10.0, [1.0, 1.0], [0.0, 0.0]),
    ],
)
def test_waypoint_trajectory_known_positions(mode, t, pos, vel):
    ob = MovingCircleObstacle(0.1, waypoints=SQUARE, speed=0.5, mode=mode)
    np.testing.assert_allclose(ob.position(t), pos, atol=1e-12)
    np.testing.assert_allclose(ob.velocity(t), vel, atol=1e-12)


@given(st.floats(0.01, 30.0))
def test_waypoint_velocity_matches_finite_difference(t):
    ob = MovingCircleObstacle(0.1, waypoints=SQUARE, speed=0.5, mode="loop")
    h = 1e-7
    fd = (ob.position(t + h) - ob.position(t - h)) / (2 * h)
    # away from the corners (where the velocity jumps) the two agree
    if np.linalg.norm(fd) == pytest.approx(0.5, rel=1e-4):
        np.testing.assert_allclose(ob.velocity(t), fd, atol=1e-5)
    assert np.linalg.norm(ob.velocity(t)) == pytest.approx(0.5)


def test_callable_trajectory_with_and_without_velocity():
    circle = MovingCircleObstacle(
        0.16,
        trajectory=lambda t: (0.5 * np.cos(t), 0.5 * np.sin(t)),
        velocity=lambda t: (-0.5 * np.sin(t), 0.5 * np.cos(t)),
    )
    np.testing.assert_allclose(circle.position(np.pi / 2), [0.0, 0.5], atol=1e-15)
    np.testing.assert_allclose(circle.velocity(0.0), [0.0, 0.5])
    fd = MovingCircleObstacle(0.16, trajectory=lambda t: (0.5 * np.cos(t), 0.5 * np.sin(t)))
    np.testing.assert_allclose(fd.velocity(1.0), [-0.5 * np.sin(1.0), 0.5 * np.cos(1.0)], atol=1e-8)


def test_obstacle_errors():
    with pytest.raises(RangeError, match="radius must be > 0.0, got 0.0"):
        CircleObstacle((0, 0), 0.0)
    with pytest.raises(NonFiniteError, match="center must be finite"):
        CircleObstacle((np.nan, 0), 0.1)
    with pytest.raises(ConfigError, match="give exactly one of waypoints"):
        MovingCircleObstacle(0.1)
    with pytest.raises(ConfigError, match="speed is required with waypoints, got None"):
        MovingCircleObstacle(0.1, waypoints=SQUARE)
    with pytest.raises(ConfigError, match="at least 2 points, got 1"):
        MovingCircleObstacle(0.1, waypoints=[[0, 0]], speed=1.0)
    with pytest.raises(ConfigError, match="zero-length segment 0"):
        MovingCircleObstacle(0.1, waypoints=[[0, 0], [0, 0], [1, 1]], speed=1.0)
    with pytest.raises(
        RangeError, match="mode must be one of 'loop', 'pingpong', 'stop', got 'bounce'"
    ):
        MovingCircleObstacle(0.1, waypoints=SQUARE, speed=1.0, mode="bounce")
    with pytest.raises(ConfigError, match="trajectory must be callable"):
        MovingCircleObstacle(0.1, trajectory=3)


def _noisy_run(seed, physics=False):
    n = 5
    ic = np.vstack((np.linspace(-1, 1, n), np.zeros(n), np.zeros(n)))
    r = Robotarium(
        n,
        False,
        False,
        ic,
        noise=NoiseModel.default(),
        rng=np.random.default_rng(seed),
        physics=physics,
    )
    out = []
    for _ in range(80):
        x = r.get_poses()
        out.append(x)
        r.set_velocities(np.arange(n), np.vstack((np.full(n, 0.1), -0.5 * x[2])))
        r.step()
    return np.array(out), r.poses


@pytest.mark.parametrize("physics", [False, True])
def test_same_seed_same_noisy_run(physics):
    a, ta = _noisy_run(11, physics)
    b, tb = _noisy_run(11, physics)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ta, tb)
    c, _ = _noisy_run(12, physics)
    assert not np.array_equal(a, c)


def test_measurement_noise_statistics():
    model = NoiseModel(position_std=0.01, heading_std=0.05, wheel_std=0.0)
    rng = np.random.default_rng(0)
    poses = np.zeros((3, 20000))
    poses[2] = 3.1
    m = model.measure(poses, rng)
    assert np.std(m[0]) == pytest.approx(0.01, rel=0.03)
    assert np.std(m[1]) == pytest.approx(0.01, rel=0.03)
    err = np.arctan2(np.sin(m[2] - 3.1), np.cos(m[2] - 3.1))
    assert np.std(err) == pytest.approx(0.05, rel=0.03)
    assert np.all(np.abs(m[2]) <= np.pi)  # wrapped
    assert np.all(poses[:2] == 0)  # input untouched


def test_measurement_noise_does_not_move_the_robots():
    n = 3
    ic = np.vstack((np.linspace(-1, 1, n), np.zeros(n), np.zeros(n)))
    r = Robotarium(
        n, False, False, ic, noise=NoiseModel(wheel_std=0.0), rng=np.random.default_rng(0)
    )
    x = r.get_poses()
    assert not np.array_equal(x, ic)
    r.set_velocities(np.arange(n), np.zeros((2, n)))
    r.step()
    np.testing.assert_array_equal(r.poses, ic)  # true poses: still, noise is in the measurement


def test_actuation_noise_stays_within_wheel_limits():
    model = NoiseModel(wheel_std=1.0)
    w = model.actuate(np.full((2, 1000), 12.0), 12.5, np.random.default_rng(1))
    assert w.max() == 12.5 and w.min() < 11.0


def test_noise_model_validation_and_dict():
    with pytest.raises(RangeError, match="wheel_std must be >= 0.0, got -1.0"):
        NoiseModel(wheel_std=-1.0)
    with pytest.raises(UnknownOptionError, match=r"unknown option 'pos_std'"):
        NoiseModel.from_dict({"pos_std": 0.1})
    m = NoiseModel.from_dict({"position_std": 0.003})
    assert m.to_dict() == {"position_std": 0.003, "heading_std": 0.01, "wheel_std": 0.2}
    r = Robotarium(1, False, False, noise={"heading_std": 0.0}, rng=np.random.default_rng(0))
    assert r.noise.heading_std == 0.0
