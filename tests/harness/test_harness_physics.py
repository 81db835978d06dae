"""physics=True: pymunk contacts between robots, walls and obstacles."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.errors import RangeError
from harness import CircleObstacle, MovingCircleObstacle, Robotarium
from robot_models.unicycle import integrate_unicycle


def _run(r, dxu, steps, record=None):
    n = r.number_of_robots
    for _ in range(steps):
        x = r.get_poses()
        if record is not None:
            record.append(x)
        r.set_velocities(np.arange(n), dxu(x) if callable(dxu) else dxu)
        r.step()
    return r.get_poses()


@pytest.mark.parametrize("offset", [0.0, 0.0021, 0.0047])
def test_head_on_robots_at_full_speed_never_overlap_more_than_1mm(offset):
    ic = np.array([[-0.4 - offset, 0.4], [0.0, 0.0], [0.0, np.pi]])
    r = Robotarium(2, False, False, ic, physics=True)
    full = np.array([[0.2, 0.2], [0.0, 0.0]])
    seen = []
    _run(r, full, 150, seen)
    d = np.array([np.hypot(*(x[:2, 0] - x[:2, 1])) for x in seen])
    assert d.min() >= 0.11 - 1e-3
    assert d.min() < 0.115  # they did meet (the test would be vacuous otherwise)
    # without physics they pass through each other
    k = Robotarium(2, False, False, ic)
    seen = []
    _run(k, full, 150, seen)
    assert min(np.hypot(*(x[:2, 0] - x[:2, 1])) for x in seen) < 0.01


@pytest.mark.parametrize("heading", [0.0, np.pi / 2, np.pi, -np.pi / 2, np.pi / 4, -3.0])
def test_robot_driven_into_a_wall_stays_inside(heading):
    ic = np.array([[0.2], [-0.1], [heading]])
    r = Robotarium(1, False, False, ic, physics=True)
    seen = []
    _run(r, np.array([[0.2], [0.0]]), 400, seen)  # 13 s at 0.2 m/s: 2.6 m of driving
    x = np.array(seen)[:, :, 0]
    rad = 0.055
    assert np.all(x[:, 0] >= -1.6 + rad - 1e-3) and np.all(x[:, 0] <= 1.6 - rad + 1e-3)
    assert np.all(x[:, 1] >= -1.0 + rad - 1e-3) and np.all(x[:, 1] <= 1.0 - rad + 1e-3)
    # it really reached a wall (it is pressed against one at the end)
    gap = min(x[-1, 0] + 1.6, 1.6 - x[-1, 0], x[-1, 1] + 1.0, 1.0 - x[-1, 1])
    assert gap < rad + 2e-3
    assert r.errors["boundary"] == 0
    # a kinematic robot leaves the arena
    k = Robotarium(1, False, False, ic)
    _run(k, np.array([[0.2], [0.0]]), 400)
    assert k.errors["boundary"] > 0


def test_static_obstacle_stops_the_robot():
    ob = CircleObstacle((0.5, 0.0), 0.16)
    r = Robotarium(1, False, False, np.array([[0.0], [0.0], [0.0]]), physics=True, obstacles=[ob])
    seen = []
    _run(r, np.array([[0.2], [0.0]]), 100, seen)
    d = np.array([np.hypot(x[0, 0] - 0.5, x[1, 0]) for x in seen])
    assert d.min() >= 0.16 + 0.055 - 1e-3
    assert r.errors["obstacle"] > 0  # it is in contact, and that is counted


def test_moving_obstacle_pushes_a_standing_robot():
    ob = MovingCircleObstacle(0.1, waypoints=[[-0.5, 0.0], [0.5, 0.0]], speed=0.1, mode="stop")
    r = Robotarium(1, False, False, np.array([[0.0], [0.0], [0.0]]), physics=True, obstacles=[ob])
    x = _run(r, np.zeros((2, 1)), 250)
    c = ob.position(r.time)
    assert x[0, 0] > 0.2  # pushed along +x
    assert np.hypot(x[0, 0] - c[0], x[1, 0] - c[1]) >= 0.155 - 1e-3


def test_free_motion_stays_close_to_the_kinematic_unicycle():
    rng = np.random.default_rng(3)
    n = 4
    ic = np.vstack((np.linspace(-1, 1, n), np.zeros(n), rng.uniform(-np.pi, np.pi, n)))
    r = Robotarium(n, False, False, ic, physics=True, walls=False)
    x = ic.copy()
    for k in range(60):
        dxu = np.vstack((np.full(n, 0.1), np.full(n, np.sin(k / 10))))
        p = r.get_poses()
        r.set_velocities(np.arange(n), dxu)
        r.step()
        x = integrate_unicycle(x, dxu)
    # the drive follows each new command within about one sub-step: mm-level agreement
    assert np.max(np.abs(r.get_poses()[:2] - x[:2])) < 3e-3
    del p


def test_physics_runs_are_deterministic():
    def run():
        ic = np.vstack((np.linspace(-0.3, 0.3, 5), np.zeros(5), np.zeros(5)))
        r = Robotarium(5, False, False, ic, physics=True)
        return _run(r, lambda x: np.vstack((0.2 * np.cos(x[2] * 3), np.full(5, 2.0))), 100)

    np.testing.assert_array_equal(run(), run())


def test_physics_option_validation():
    with pytest.raises(RangeError, match=r"substeps must be an integer in \[1, 1000\], got 0"):
        Robotarium(1, False, False, physics=True, substeps=0)
    with pytest.raises(RangeError, match="robot_mass must be > 0.0, got -1.0"):
        Robotarium(1, False, False, physics=True, robot_mass=-1.0)


@pytest.mark.slow
@settings(max_examples=5)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 10))
def test_crowd_driven_into_the_centre_never_overlaps_more_than_1mm(seed, n):
    rng = np.random.default_rng(seed)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    ang = (
        np.linspace(0, 2 * np.pi, n, endpoint=False)
        if np.min(np.diff(np.r_[ang, ang[0] + 2 * np.pi])) < 0.2
        else ang
    )
    ic = np.vstack((0.8 * np.cos(ang), 0.8 * np.sin(ang), ang + np.pi))
    r = Robotarium(n, False, False, ic, physics=True)
    iu = np.triu_indices(n, 1)
    closest = np.inf
    for _ in range(200):
        x = r.get_poses()
        closest = min(closest, np.hypot(*(x[:2, :, None] - x[:2, None, :]))[iu].min())
        err = np.arctan2(-x[1], -x[0]) - x[2]
        err = np.arctan2(np.sin(err), np.cos(err))
        r.set_velocities(np.arange(n), np.vstack((np.full(n, 0.2), 3.0 * err)))
        r.step()
    assert 0.11 - 1e-3 <= closest < 0.115
