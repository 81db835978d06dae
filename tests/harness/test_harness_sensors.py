"""V2 sensors: shapes, the real code's readings for the same poses and seed, and statistics."""

from __future__ import annotations

import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from formation.errors import ConfigError, ShapeError
from harness import sensors
from harness.robotarium import Robotarium

sys.path.insert(0, str(Path(__file__).parent))
import _rps_refs as refs

needs_shared = pytest.mark.skipif(not refs.have_shared(), reason="../shared/data/rps absent")

WALLS = np.array(
    [[[-1.0, -0.5], [-1.0, 0.5]], [[0.6, -0.8], [0.6, 0.8]], [[-1.5, 0.9], [1.5, 0.9]]]
)
POSES = np.array([[-0.5, 0.0, 0.3], [0.0, 0.2, -0.3], [0.0, 2.0, -2.5]])
COMMANDS = np.array([[0.1, 0.05, -0.08], [0.6, -1.0, 2.0]])


def _robot(**kw):
    return Robotarium(
        number_of_robots=3,
        show_figure=False,
        sim_in_real_time=False,
        initial_conditions=POSES.copy(),
        rps_version="v2",
        skip_initialization=True,
        **kw,
    )


def test_readings_have_v2_shapes_and_types():
    r = _robot(use_distance_sensors=True, obstacles=WALLS)
    assert np.all(np.isnan(r.get_distances())) and r.get_distances().shape == (7, 3)
    r.get_poses()
    r.set_velocities(np.arange(3), COMMANDS)
    r.step()
    assert r.get_distances().shape == (7, 3)
    assert r.get_distance_endpoints().shape == (2, 7, 3)
    enc = r.get_encoders()
    assert enc.shape == (2, 3) and enc.dtype == np.int32
    assert r.get_accelerations().shape == (3, 3)
    assert r.get_gyros().shape == (3, 3)
    assert r.get_magnetic_fields().shape == (3, 3)
    o = r.get_orientations()
    assert o.shape == (3,) and np.all((o >= 0) & (o < 360))
    assert r.ENCODER_COUNTS_PER_REVOLUTION == 28 and r.MOTOR_GEAR_RATIO == 100.37
    d = r.get_distances()
    assert np.all((d == -1) | ((d >= 0) & (d <= 1.2)))


_REAL_CODE = textwrap.dedent(
    """
    import json, random, numpy as np
    import rps.robotarium as rr
    random.seed(4); np.random.seed(4)
    walls = np.array({walls})
    r = rr.Robotarium(number_of_robots=3, show_figure=False, sim_in_real_time=False,
                      initial_conditions=np.array({poses}), use_distance_sensors=True,
                      obstacles=walls, skip_initialization=True)
    out = []
    for k in range(25):
        r.get_poses()
        r.set_velocities(np.arange(3), np.array({cmd}) * (1 + 0.1 * k))
        r.step()
        out.append([r._poses.tolist(), r.get_distances().tolist(),
                    r.get_encoders().tolist(), r.get_accelerations().tolist(),
                    r.get_gyros().tolist(), r.get_magnetic_fields().tolist(),
                    r.get_orientations().tolist()])
    print(json.dumps(out))
    """
)


@needs_shared
def test_same_readings_as_v2_for_the_same_poses_and_seed():
    code = _REAL_CODE.format(walls=WALLS.tolist(), poses=POSES.tolist(), cmd=COMMANDS.tolist())
    real = json.loads(refs.run_reference("v2", code, timeout=300))
    import random

    state, pystate = np.random.get_state(), random.getstate()  # noqa: NPY002
    try:
        random.seed(4)
        np.random.seed(4)  # noqa: NPY002 - V2 draws from the global state
        r = _robot(use_distance_sensors=True, obstacles=WALLS)
        ours = []
        for k in range(25):
            r.get_poses()
            r.set_velocities(np.arange(3), COMMANDS * (1 + 0.1 * k))
            r.step()
            ours.append(
                [
                    r.poses,
                    r.get_distances(),
                    r.get_encoders(),
                    r.get_accelerations(),
                    r.get_gyros(),
                    r.get_magnetic_fields(),
                    r.get_orientations(),
                ]
            )
    finally:
        np.random.set_state(state)  # noqa: NPY002
        random.setstate(pystate)
    for k, (a, b) in enumerate(zip(ours, real)):
        for name, x, y in zip(("poses", "dist", "enc", "acc", "gyro", "mag", "ori"), a, b):
            np.testing.assert_allclose(
                x, np.array(y, dtype=float), atol=1e-9, err_msg=f"{name} {k}"
            )


@pytest.mark.slow
def test_distance_statistics_follow_the_v2_mixture_model():
    # one robot 0.5 m in front of a long wall: sensor 3 (straight ahead, mount x = 0.05) sees it
    wall = np.array([[[0.5, -2.0], [0.5, 2.0]]])
    pose = np.array([[0.0], [0.0], [0.0]])
    true = 0.5 - 0.01 - 0.05  # wall − centre offset − mount offset
    rng = np.random.default_rng(0)
    n = 20000
    vals = np.array(
        [sensors.simulate_distance_sensors(pose, wall, rng=rng)[3, 0] for _ in range(n)]
    )
    drop = np.mean(vals == -1)
    assert abs(drop - 0.035) < 4 * np.sqrt(0.035 * 0.965 / n)
    good = vals[vals >= 0]
    near = good[np.abs(good - true) < 5 * 0.03 * true]
    outliers = good.size - near.size
    # outliers: 1.4 % of non-dropped rays, uniform on [0, 1.2) (a few fall near the truth)
    p_out = 0.965 * 0.014 * (1 - 10 * 0.03 * true / 1.2)
    assert abs(outliers / n - p_out) < 5 * np.sqrt(p_out / n)
    assert abs(np.mean(near) - true) < 4 * 0.03 * true / np.sqrt(near.size)
    assert abs(np.std(near) / (0.03 * true) - 1) < 0.05
    # the rear sensors see nothing: −1 and no draws spent on them
    assert np.all(sensors.simulate_distance_sensors(pose, wall, rng=rng)[[0, 6], 0] == -1)


def test_robots_are_seen_as_discs():
    poses = np.array([[0.0, 0.4], [0.0, 0.0], [0.0, np.pi]])
    d = sensors.simulate_distance_sensors(
        poses,
        None,
        distance_sensor_error=0.0,
        distance_sensor_dropout_prob=0.0,
        distance_sensor_outlier_prob=0.0,
    )
    # front sensors face each other: gap = 0.4 − 2·0.01 (offsets) − 0.05 (mount) − 0.055
    np.testing.assert_allclose(d[3], [0.4 - 0.02 - 0.05 - 0.055] * 2, atol=1e-12)
    wo = sensors.simulate_distance_sensors_without_robots(poses, None)
    assert np.all(wo == -1)


def test_encoder_and_imu_statistics():
    n = 4000
    poses = np.zeros((3, n))
    dxu = np.tile([[0.1], [1.0]], (1, n))
    suite = sensors.SensorSuite(n, rng=np.random.default_rng(1))
    suite.update(poses, dxu)
    wheels = np.array([(2 * 0.1 - 0.11 * 1.0) / 0.032, (2 * 0.1 + 0.11 * 1.0) / 0.032])
    delta = wheels * 0.033 * 28 * 100.37 / (2 * np.pi)
    enc = suite.get_encoders()
    np.testing.assert_allclose(enc.mean(axis=1), delta, atol=0.05)
    np.testing.assert_allclose(
        enc.std(axis=1), np.sqrt(0.25**2 * delta + 1 / 12), rtol=0.1
    )  # Gaussian noise plus rounding
    np.testing.assert_allclose(suite.gyros[2].mean(), 1.0, atol=4 * 0.002372 / np.sqrt(n))
    np.testing.assert_allclose(suite.gyros.std(axis=1), sensors.GYRO_NOISE_STDS, rtol=0.06)
    centripetal = -1.0 * sensors.IMU_ORIENTATION[:2]
    np.testing.assert_allclose(suite.accelerations[:2].mean(axis=1), centripetal, atol=2e-3)
    np.testing.assert_allclose(suite.accelerations[2].mean(), -9.81, atol=3e-3)
    np.testing.assert_allclose(suite.magnetic_fields[2].mean(), -39.8594, atol=0.3)


def test_sensors_are_seeded():
    a = sensors.SensorSuite(2, rng=np.random.default_rng(9), use_distance_sensors=True)
    b = sensors.SensorSuite(2, rng=np.random.default_rng(9), use_distance_sensors=True)
    poses = np.array([[0.0, 0.3], [0.0, 0.0], [0.0, np.pi]])
    for s in (a, b):
        s.update(poses, np.array([[0.1, 0.1], [0.2, -0.2]]))
    np.testing.assert_array_equal(a.distances, b.distances)
    np.testing.assert_array_equal(a.accelerations, b.accelerations)


def test_bad_inputs():
    with pytest.raises(ShapeError, match=r"\(M, 2, 2\)"):
        sensors.simulate_distance_sensors(np.zeros((3, 1)), np.zeros((2, 2)))
    with pytest.raises(ShapeError, match=r"\(3, N\)"):
        sensors.simulate_distance_sensors(np.zeros((2, 1)), None)
    with pytest.raises(ConfigError, match="rng"):
        sensors.SensorSuite(1, rng=42)
    r = Robotarium(1, False, False, np.zeros((3, 1)))
    with pytest.raises(ConfigError, match="V2 rule set"):
        r.get_encoders()
    with pytest.raises(ConfigError, match="use_distance_sensors"):
        Robotarium(1, False, False, np.zeros((3, 1)), use_distance_sensors=True)
    with pytest.raises(ConfigError, match="use_distance_sensors"):
        _robot().get_distance_endpoints()
