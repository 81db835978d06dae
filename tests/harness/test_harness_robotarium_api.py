"""The V1 API of harness.robotarium.Robotarium: attributes, call order, bad input, V2 names."""

import contextlib
import io
import subprocess
import sys

import numpy as np
import pytest

from formation.errors import (
    CallOrderError,
    ConfigError,
    HarnessError,
    NonFiniteError,
    RangeError,
    RobotIdError,
    ShapeError,
    UnknownOptionError,
)
from harness import CircleObstacle, MovingCircleObstacle, Robotarium
from harness.robotarium import ARobotarium, RobotariumABC


def _r(n=3, **kw):
    ic = np.vstack((np.linspace(-0.5, 0.5, n), np.zeros(n), np.zeros(n)))
    return Robotarium(n, False, False, ic, **kw)


def test_v1_attributes():
    r = _r()
    assert r.time_step == 0.033
    assert r.boundaries == [-1.6, -1, 3.2, 2]
    assert r.robot_diameter == 0.11 and r.robot_radius == 0.055
    assert r.wheel_radius == 0.016 and r.base_length == 0.105
    assert r.max_linear_velocity == 0.2
    assert r.max_wheel_velocity == pytest.approx(12.5)
    assert r.max_angular_velocity == pytest.approx(3.6363636363636362)
    assert r.collision_offset == 0.025 and r.collision_diameter == 0.135
    assert r.number_of_robots == 3
    assert r.velocities.shape == (2, 3) and not r.velocities.any()


def test_v2_class_constants_and_names():
    assert ARobotarium is RobotariumABC
    assert issubclass(Robotarium, ARobotarium)
    assert Robotarium.TIME_STEP == 0.033
    assert Robotarium.BOUNDARIES == (-1.6, 1.6, -1.0, 1.0)
    assert Robotarium.MAX_WHEEL_VELOCITY == pytest.approx(12.5)
    # V2 keyword construction, with V2 display keys
    r = Robotarium(
        number_of_robots=2,
        show_figure=False,
        sim_in_real_time=False,
        skip_initialization=True,
        show_robot_patches=False,
    )
    assert r.get_poses().shape == (3, 2)
    r.set_velocities(np.arange(2), np.zeros((2, 2)))
    r.step()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        r.debug()
    assert "0.03 real seconds" in out.getvalue()
    assert "No errors detected, your script will run on the Robotarium." in out.getvalue()


def test_get_poses_returns_a_copy_and_initial_conditions_are_not_aliased():
    ic = np.array([[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]])
    keep = ic.copy()
    r = Robotarium(2, False, False, ic)
    x = r.get_poses()
    x[:] = 99.0
    r.set_velocities(np.arange(2), np.array([[0.1, 0.1], [0.0, 0.0]]))
    r.step()
    np.testing.assert_array_equal(ic, keep)  # the caller's array is never the pose array
    y = r.get_poses()
    assert np.all(y < 1.0)
    np.testing.assert_allclose(y[0], keep[0] + 0.033 * np.cos(keep[2]) * 0.1, rtol=1e-15)


def test_set_velocities_does_not_modify_the_callers_array_and_writes_ids_only():
    r = _r(3, saturation="v_omega")
    v = np.array([[1.0, -1.0], [10.0, 0.0]])
    r.set_velocities(np.array([2, 0]), v)
    np.testing.assert_array_equal(v, [[1.0, -1.0], [10.0, 0.0]])
    np.testing.assert_allclose(r.velocities[:, 2], [0.2, r.max_angular_velocity])
    np.testing.assert_allclose(r.velocities[:, 0], [-0.2, 0.0])
    np.testing.assert_array_equal(r.velocities[:, 1], [0.0, 0.0])


@pytest.mark.parametrize("saturation", ["per_wheel", "v_omega"])
def test_set_velocities_all_robots_in_order_equals_the_general_path(saturation):
    # ids = arange(N) (the scripts' call, checked in one comparison) stores what the same
    # command given robot by robot stores; neither keeps the caller's array
    v = np.array([[1.0, -0.05, 0.02, 0.3], [10.0, 0.0, -7.0, 0.5]])
    fast, slow = _r(4, saturation=saturation), _r(4, saturation=saturation)
    fast.set_velocities(np.arange(4), v)
    for i in (3, 1, 0, 2):
        slow.set_velocities(np.array([i]), v[:, [i]])
    np.testing.assert_array_equal(fast.velocities, slow.velocities)
    v[:] = 0.0
    assert np.all(fast.velocities[:, 3] != 0.0)
    if saturation == "v_omega":
        assert fast.velocities[1, 0] == fast.max_angular_velocity
    # not every robot, or not in order: the general path (ids checked, the rest kept)
    fast.set_velocities(np.array([3, 2, 1, 0]), np.array([[0.01, 0.02, 0.03, 0.04], [0.0] * 4]))
    np.testing.assert_array_equal(fast.velocities[0], [0.04, 0.03, 0.02, 0.01])
    with pytest.raises(RobotIdError, match="ids must not repeat"):
        fast.set_velocities(np.array([0, 1, 2, 2]), np.zeros((2, 4)))
    with pytest.raises(ShapeError, match="one column per id"):
        fast.set_velocities(np.arange(4), np.zeros((2, 3)))


def test_time_iterations_and_obstacle_states():
    ob = MovingCircleObstacle(0.1, waypoints=[[0.0, 0.5], [1.0, 0.5]], speed=0.5, mode="stop")
    r = _r(2, obstacles=[CircleObstacle((1.0, -0.5), 0.2), ob])
    assert r.time == 0.0
    for _ in range(10):
        r.get_poses()
        r.step()
    assert r.iterations == 10
    assert r.time == pytest.approx(0.33)
    (c0, v0, r0), (c1, v1, r1) = r.obstacle_states()
    np.testing.assert_array_equal(c0, [1.0, -0.5])
    np.testing.assert_array_equal(v0, [0.0, 0.0])  # (was after `and`: never evaluated)
    assert r0 == 0.2 and r1 == 0.1
    np.testing.assert_allclose(c1, [0.5 * 0.33, 0.5], atol=1e-12)
    np.testing.assert_allclose(v1, [0.5, 0.0])


def test_errors_property_counts_actuator_steps():
    r = _r(2)
    for k in range(5):
        r.get_poses()
        r.set_velocities(
            np.arange(2), np.array([[0.5, 0.0], [0.0, 0.0]]) if k < 3 else np.zeros((2, 2))
        )
        r.step()
    assert r.errors == {"boundary": 0, "collision": 0, "actuator": 3, "obstacle": 0}


def test_call_order_errors():
    r = _r()
    with pytest.raises(CallOrderError, match=r"step\(\) needs get_poses\(\) first"):
        r.step()
    r.get_poses()
    with pytest.raises(CallOrderError, match=r"get_poses\(\) can only be called once per step"):
        r.get_poses()
    r.step()
    with pytest.raises(CallOrderError, match="iteration 1"):
        r.step()
    assert issubclass(CallOrderError, RuntimeError) and issubclass(CallOrderError, HarnessError)


@pytest.mark.parametrize("n", [-1, 51, 100])
def test_number_of_robots_out_of_range(n):
    with pytest.raises(
        RangeError, match=rf"number_of_robots must be an integer in \[0, 50\], got {n}"
    ):
        Robotarium(n, False, False)


def test_number_of_robots_must_be_an_integer():
    with pytest.raises(RangeError, match=r"number_of_robots must be an integer, got 2\.5"):
        Robotarium(2.5, False, False)
    with pytest.raises(RangeError, match="number_of_robots must be an integer, got True"):
        Robotarium(True, False, False)
    # the Robotarium asserts isinstance(number_of_robots, int): numpy integers fail there
    with pytest.raises(RangeError, match=r"must be a Python int .* got int64 2; pass int"):
        Robotarium(np.int64(2), False, False)
    assert Robotarium(int(np.int64(2)), False, False).number_of_robots == 2


def test_bool_flags_and_initial_conditions_shape():
    with pytest.raises(ConfigError, match="show_figure must be a bool, got 1"):
        Robotarium(2, 1, False)
    with pytest.raises(ConfigError, match="sim_in_real_time must be a bool, got 'no'"):
        Robotarium(2, False, "no")
    with pytest.raises(
        ShapeError, match=r"initial_conditions must have shape \(3, 2\), got shape \(2, 2\)"
    ):
        Robotarium(2, False, False, np.zeros((2, 2)))
    with pytest.raises(NonFiniteError, match="initial_conditions must be finite, got nan"):
        Robotarium(1, False, False, np.array([[np.nan], [0.0], [0.0]]))


def test_unknown_option_with_hint():
    with pytest.raises(
        UnknownOptionError, match=r"unknown option 'physic' \(did you mean 'physics'\?\)"
    ):
        Robotarium(2, False, False, physic=True)
    with pytest.raises(TypeError):
        Robotarium(2, False, False, bogus_option=1)


def test_bad_option_values():
    with pytest.raises(
        RangeError, match=r"saturation must be one of 'per_wheel', 'v_omega', got 'wheel'"
    ):
        _r(saturation="wheel")
    with pytest.raises(RangeError, match="checks must be one of 'master', '2020', got 2020"):
        _r(checks=2020)
    with pytest.raises(ConfigError, match="rng: noise needs an injected numpy.random.Generator"):
        _r(noise=True)
    with pytest.raises(ConfigError, match="rng must be a numpy.random.Generator or None, got 3"):
        _r(rng=3)
    with pytest.raises(ConfigError, match=r"obstacles\[0\] must be a CircleObstacle"):
        _r(obstacles=[(0.0, 0.0, 0.1)])
    with pytest.raises(ConfigError, match="line-segment obstacles"):
        _r(obstacles=np.zeros((2, 2, 2)))
    with pytest.raises(ConfigError, match="use_distance_sensors=True needs the V2 rule set"):
        _r(use_distance_sensors=True)


@pytest.mark.parametrize(
    ("ids", "vel", "err", "msg"),
    [
        (
            np.arange(3),
            np.zeros((3, 3)),
            ShapeError,
            r"velocities must have shape \(2, any\), got shape \(3, 3\)",
        ),
        (np.arange(2), np.zeros((2, 3)), ShapeError, "one column per id: ids has 2 entries"),
        (
            np.arange(3),
            np.array([[0, np.nan, 0], [0, 0, 0]]),
            NonFiniteError,
            r"velocities must be finite, got nan at index \(0, 1\)",
        ),
        (
            np.arange(3),
            np.array([[0, 0, 0], [np.inf, 0, 0]]),
            NonFiniteError,
            r"velocities must be finite, got inf",
        ),
        (
            np.arange(3),
            [[0.0] * 3, [0.0] * 3],  # a list fails on the Robotarium (indexed as an array)
            ShapeError,
            r"velocities must be a numpy\.ndarray of shape \(2, N\) .*, got list",
        ),
        (np.array([0, 1, 3]), np.zeros((2, 3)), RobotIdError, r"ids must lie in \[0, 2\], got 3"),
        (np.array([-1]), np.zeros((2, 1)), RobotIdError, r"ids must lie in \[0, 2\], got -1"),
        (
            np.array([1, 1]),
            np.zeros((2, 2)),
            RobotIdError,
            r"ids must not repeat, got ids=\[1, 1\]",
        ),
        (
            np.array([0.5]),
            np.zeros((2, 1)),
            RobotIdError,
            "ids must be a 1-D array of robot indices",
        ),
    ],
)
def test_set_velocities_bad_input(ids, vel, err, msg):
    r = _r()
    with pytest.raises(err, match=msg):
        r.set_velocities(ids, vel)
    assert issubclass(err, HarnessError)


def test_robot_id_error_is_an_index_error_and_shape_error_a_value_error():
    assert issubclass(RobotIdError, IndexError)
    assert issubclass(ShapeError, ValueError)
    assert issubclass(UnknownOptionError, TypeError)


def test_default_initial_conditions_are_seeded_distinct_grid_cells():
    a = Robotarium(10, False, False, rng=np.random.default_rng(5)).get_poses()
    b = Robotarium(10, False, False, rng=np.random.default_rng(5)).get_poses()
    np.testing.assert_array_equal(a, b)
    # grid pitch 0.2 m inside ±1.25 × ±0.75, all cells distinct, headings in [−π, π)
    cells = np.round((a[:2] + np.array([[1.25], [0.75]])) / 0.2, 9)
    np.testing.assert_array_equal(cells, np.round(cells))
    assert len({tuple(c) for c in cells.T}) == 10
    assert np.all(np.abs(a[0]) <= 1.25) and np.all(np.abs(a[1]) <= 0.75)
    assert np.all((a[2] >= -np.pi) & (a[2] < np.pi))


def test_headless_figure_is_created_only_on_demand_and_draw_sheet():
    r = _r(2)
    assert r._renderer is None
    r.draw_sheet(np.zeros((3, 3)), np.array([[0, 1, 2]]))  # no figure: a no-op
    assert r._renderer is None
    ax = r.axes  # a script drawing on r.axes gets an Agg figure
    ax.plot([0, 1], [0, 1])
    nodes = np.array([[0.0, 0.3, 0.0], [0.0, 0.0, 0.3], [0.0, 0.0, 0.0]])
    r.draw_sheet(nodes, np.array([[0, 1, 2]]))
    with pytest.raises(ShapeError, match=r"triangles must be an integer array of shape \(T, 3\)"):
        r.draw_sheet(nodes, np.array([[0, 1]]))
    with pytest.raises(
        RobotIdError, match=r"triangles must index nodes 0\.\.2, got values in \[0, 5\]"
    ):
        r.draw_sheet(nodes, np.array([[0, 1, 5]]))
    r.get_poses()
    r.step()
    buf = io.BytesIO()
    r.figure.savefig(buf, format="png")
    assert buf.getvalue()[:4] == b"\x89PNG"


def test_importing_harness_creates_no_figure_and_needs_no_pyplot():
    code = (
        "import sys, numpy as np, harness\n"
        "r = harness.Robotarium(4, False, False)\n"
        "x = r.get_poses(); r.set_velocities(np.arange(4), np.zeros((2, 4))); r.step()\n"
        "print(sorted(m for m in sys.modules if m.startswith(('matplotlib', 'pymunk'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_non_numeric_initial_conditions_and_non_bool_physics():
    # the Robotarium asserts isinstance(initial_conditions, np.ndarray) (robotarium-api.md §1.2)
    for bad, kind in (("abc", "str"), ([], "list"), ([[0.0], [0.0], [0.0]], "list")):
        with pytest.raises(
            ConfigError, match=rf"initial_conditions must be a numpy\.ndarray .*, got {kind}"
        ):
            Robotarium(1, False, False, bad)
    with pytest.raises(ShapeError, match="initial_conditions must be a numeric array"):
        Robotarium(1, False, False, np.array(["abc"] * 3).reshape(3, 1))
    with pytest.raises(ConfigError, match="physics must be a bool, got 'yes'"):
        Robotarium(1, False, False, physics="yes")
    with pytest.raises(ConfigError, match="show_figure must be a bool, got np.True_"):
        Robotarium(1, np.bool_(True), False)
    assert Robotarium(1, False, False, np.array([])).get_poses().shape == (3, 1)
