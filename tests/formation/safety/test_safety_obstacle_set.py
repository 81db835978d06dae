"""``ObstacleSet``: obstacles passed once as arrays, validated at construction; the filter gives
the same answers as with ``Obstacle`` objects."""

from __future__ import annotations

import numpy as np
import pytest

from formation.errors import HarnessError, NonFiniteError, RangeError, ShapeError
from formation.safety import Obstacle, ObstacleMarginError, ObstacleSet, SafetyFilter
from formation.safety.obstacle import obstacle_set


def test_arrays_are_copied_read_only_and_defaults_filled():
    c = np.array([[0.0, 1.0], [0.5, -0.5]])
    obs = ObstacleSet(c, radii=[0.16, 0.1])
    c[0, 0] = 9.0  # the set keeps its own copy
    assert obs.centers[0, 0] == 0.0
    assert obs.size == 2
    np.testing.assert_array_equal(obs.velocities, np.zeros((2, 2)))
    np.testing.assert_array_equal(obs.accel, np.zeros(2))
    np.testing.assert_array_equal(obs.static, [True, True])
    for arr in (obs.centers, obs.velocities, obs.radii):
        with pytest.raises(ValueError):
            arr[0] = 1.0
    moving = ObstacleSet(c, [[0.0, 0.3], [0.0, 0.0]], [0.16, 0.1], [0.0, 0.05])
    np.testing.assert_array_equal(moving.static, [True, False])


@pytest.mark.parametrize(
    ("kwargs", "error", "words"),
    [
        (dict(centers=[0.0, 1.0], radii=[0.1]), ShapeError, "centers must have shape (2, any)"),
        (dict(centers=[[0.0], [1.0]], radii=[0.1, 0.2]), ShapeError, "radii must have shape (1)"),
        (dict(centers=[[0.0], [1.0]]), RangeError, "radii must be given"),
        (dict(centers=[[0.0], [1.0]], radii=[0.0]), RangeError, "radii must be > 0 m, got 0.0"),
        (dict(centers=[[0.0], [1.0]], radii=[-1.0]), RangeError, "got -1.0 at index 0"),
        (dict(centers=[[np.nan], [1.0]], radii=[0.1]), NonFiniteError, "centers must be finite"),
        (
            dict(centers=[[0.0], [1.0]], radii=[0.1], velocities=[[0.0, 1.0], [0.0, 0.0]]),
            ShapeError,
            "velocities must have shape (2, 1)",
        ),
        (
            dict(centers=[[0.0], [1.0]], radii=[0.1], accels=[-0.1]),
            RangeError,
            "accels must be >= 0",
        ),
    ],
)
def test_bad_arrays_are_refused_with_a_named_error(kwargs, error, words):
    with pytest.raises(error) as info:
        ObstacleSet(**kwargs)
    assert isinstance(info.value, HarnessError)
    assert words in str(info.value)


def test_moved_keeps_radii_and_bounds_and_validates_the_new_centres():
    obs = ObstacleSet([[0.0], [0.0]], [[0.0], [0.3]], [0.16], [0.1])
    later = obs.moved([[0.0], [0.03]])
    assert later.radii is obs.radii and later.accels is obs.accels
    np.testing.assert_array_equal(later.centers, [[0.0], [0.03]])
    np.testing.assert_array_equal(later.velocities, obs.velocities)
    with pytest.raises(ShapeError):
        obs.moved([[0.0, 1.0], [0.0, 1.0]])
    with pytest.raises(NonFiniteError):
        obs.moved([[np.inf], [0.0]])


def _run(obstacles_at, steps=80):
    ang = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    P = 0.9 * np.stack([np.cos(ang), np.sin(ang)])
    goals = -P
    V = np.zeros_like(P)
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    out = []
    for k in range(steps):
        U = np.clip(goals - P - 1.6 * V, -1.0, 1.0)
        res = f.filter(P, V, U, obstacles_at(k))
        out.append((res.status, res.u.copy()))
        P, V = P + 0.01 * V + 0.5e-4 * res.u, V + 0.01 * res.u
    return out


def test_the_filter_answers_the_same_for_a_set_and_for_obstacle_objects():
    def centre(k):
        return np.array([0.6 * np.cos(0.005 * k), 0.0]), np.array([-0.003 * np.sin(0.005 * k), 0])

    base = ObstacleSet([[0.0, 0.0], [0.0, 0.0]], radii=[0.16, 0.12], accels=[0.15, 0.0])

    def as_objects(k):
        c, v = centre(k)
        return [Obstacle(c, v, 0.16, accel_max=0.15), Obstacle((0.0, 0.6), (0.0, 0.0), 0.12)]

    def as_set(k):
        c, v = centre(k)
        return base.moved(np.stack([c, [0.0, 0.6]], axis=1), np.stack([v, [0.0, 0.0]], axis=1))

    a, b = _run(as_objects), _run(as_set)
    assert [s for s, _ in a] == [s for s, _ in b]
    for (_, ua), (_, ub) in zip(a, b):
        np.testing.assert_array_equal(ua, ub)


def test_an_explicit_margin_below_a_radius_is_refused_for_a_set_too():
    f = SafetyFilter(d_min=0.15, accel_max=1.0, obstacle_d_min=0.2)
    obs = ObstacleSet([[0.0], [0.0]], radii=[0.25])
    P = np.array([[1.0, 1.5], [0.0, 0.0]])
    with pytest.raises(ObstacleMarginError):
        f.filter(P, np.zeros((2, 2)), np.zeros((2, 2)), obs)
    with pytest.raises(ObstacleMarginError):  # checked again for a set with new radii
        f.filter(P, np.zeros((2, 2)), np.zeros((2, 2)), ObstacleSet([[0.0], [0.0]], radii=[0.3]))
    ok = ObstacleSet([[0.0], [0.0]], radii=[0.1])
    assert f.filter(P, np.zeros((2, 2)), np.zeros((2, 2)), ok).status == "nominal"


def test_an_obstacle_copies_its_arrays_and_leaves_the_callers_writable():
    c, v = np.array([0.3, -0.2]), np.array([0.0, 0.1])
    ob = Obstacle(c, v, 0.16)
    c[0], v[1] = 9.0, 9.0  # the caller's arrays stay writable and are not the obstacle's
    assert ob.center.tolist() == [0.3, -0.2] and ob.velocity.tolist() == [0.0, 0.1]
    for arr in (ob.center, ob.velocity):
        with pytest.raises(ValueError):
            arr[0] = 1.0


def test_the_same_obstacle_objects_give_the_same_set_and_new_ones_a_new_set():
    a, b = Obstacle((0.0, 0.0), (0.0, 0.0), 0.16), Obstacle((1.0, 0.0), (0.2, 0.0), 0.1)
    first = obstacle_set([a, b])
    assert obstacle_set([a, b], first) is first  # list or tuple, the very same objects
    assert obstacle_set((a, b), first) is first
    for other in ([b, a], [a], [a, b, a], [a, Obstacle((1.0, 0.0), (0.2, 0.0), 0.1)]):
        new = obstacle_set(other, first)
        assert new is not first
        np.testing.assert_array_equal(new.radii, [o.radius for o in other])
    # triples are not reusable (their arrays may change between calls): a new set each time
    c = np.array([0.5, 0.5])
    triples = [(c, (0.0, 0.0), 0.2)]
    t1 = obstacle_set(triples)
    c[0] = -0.5
    t2 = obstacle_set(triples, t1)
    assert t2 is not t1 and t2.centers[0, 0] == -0.5 and t1.centers[0, 0] == 0.5


def test_the_filter_reuses_a_repeated_obstacle_list_and_follows_a_new_one():
    """Passing the same list every cycle gives the answers of passing a new list of equal
    obstacles every cycle, and of the ObstacleSet; a list with a moved obstacle is followed."""
    P = np.array([[-0.5, 0.5, 0.0], [0.0, 0.0, 0.6]])
    V = np.array([[0.3, -0.3, 0.0], [0.0, 0.0, -0.3]])
    U = np.array([[0.8, -0.8, 0.0], [0.0, 0.0, -0.8]])

    def objects(x):
        return [Obstacle((x, 0.25), (0.0, 0.0), 0.1), Obstacle((0.9, -0.6), (0.0, 0.0), 0.12)]

    same, fresh, as_set = (SafetyFilter(d_min=0.15, accel_max=1.0) for _ in range(3))
    kept = objects(0.0)
    for _ in range(3):
        rs = same.filter(P, V, U, kept)
        rf = fresh.filter(P, V, U, objects(0.0))
        ro = as_set.filter(P, V, U, ObstacleSet([[0.0, 0.9], [0.25, -0.6]], radii=[0.1, 0.12]))
        assert rs.status == rf.status == ro.status and rs.status != "nominal"
        assert rs.u.tobytes() == rf.u.tobytes() == ro.u.tobytes()
    moved = objects(-0.5)  # the first obstacle now sits between robots 0 and 2
    r_moved = same.filter(P, V, U, moved)
    r_ref = fresh.filter(P, V, U, objects(-0.5))  # the same history (last input) as `same`
    assert r_moved.u.tobytes() == r_ref.u.tobytes() and r_moved.status == r_ref.status
    assert r_moved.u.tobytes() != rs.u.tobytes()


def test_a_changed_obstacle_margin_is_followed_for_the_same_set():
    obs = ObstacleSet([[0.0], [0.32]], radii=[0.16])  # D_min 0.245 m, then 0.275 m
    P, V = np.array([[0.0], [0.0]]), np.array([[0.0], [0.2]])  # inside the safe set for both
    U = np.array([[0.0], [1.0]])
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    r1 = f.filter(P, V, U, obs)
    f.obstacle_margin = 0.06  # a public attribute: the static-obstacle arrays follow it
    r2 = f.filter(P, V, U, obs)
    g = SafetyFilter(d_min=0.15, accel_max=1.0, obstacle_margin=0.06)
    assert r2.u.tobytes() == g.filter(P, V, U, obs).u.tobytes()
    assert r1.status == r2.status == "optimal"
    assert r1.u[1, 0] > r2.u[1, 0]  # the larger margin holds the robot back harder


def test_obstacle_and_set_arrays_cannot_be_made_writable_again():
    ob = Obstacle((0.3, -0.2), (0.0, 0.1), 0.16)
    obs = obstacle_set([ob])
    full = ObstacleSet([[0.0, 1.0], [0.5, -0.5]], radii=[0.16, 0.1], accels=[0.0, 0.1])
    arrays = [ob.center, ob.velocity, obs.centers, obs.velocities, obs.radii, obs.accels]
    arrays += [full.centers, full.velocities, full.radii, full.accels, full.static, full.accel]
    arrays += [full.moved([[0.1, 1.1], [0.5, -0.5]]).centers]
    for arr in arrays:
        with pytest.raises(ValueError):
            arr.setflags(write=True)
    with pytest.raises(AttributeError, match="cannot be changed"):
        Obstacle.__init__(ob, (9.0, 9.0), (0.0, 0.0), 0.1)
    assert ob.center.tolist() == [0.3, -0.2]


def test_copies_and_pickles_are_immutable_new_objects_and_never_reused():
    import copy
    import pickle

    ob = Obstacle((0.3, -0.2), (0.0, 0.1), 0.16, accel_max=0.05)
    first = obstacle_set([ob])
    for twin in (copy.copy(ob), copy.deepcopy(ob), pickle.loads(pickle.dumps(ob))):
        assert type(twin) is Obstacle and twin is not ob
        assert (twin.center.tolist(), twin.velocity.tolist()) == ([0.3, -0.2], [0.0, 0.1])
        assert (twin.radius, twin.accel_max) == (0.16, 0.05)
        with pytest.raises(ValueError):
            twin.center.setflags(write=True)
        assert obstacle_set([twin], first) is not first
    for twin_set in (copy.deepcopy(first), pickle.loads(pickle.dumps(first))):
        assert type(twin_set) is ObstacleSet
        np.testing.assert_array_equal(twin_set.centers, first.centers)
        with pytest.raises(ValueError):
            twin_set.centers.setflags(write=True)
        assert obstacle_set([ob], twin_set) is not twin_set  # a copy keeps no Obstacle list


def test_a_set_subclass_is_never_taken_for_a_cached_list():
    from dataclasses import dataclass, field

    @dataclass(frozen=True)
    class Predicted(ObstacleSet):
        _items: tuple = field(default=())

    q = Obstacle((0.0, 0.5), (0.0, 0.0), 0.16)
    pred = Predicted([[0.0], [0.3]], radii=[0.16], _items=(q,))
    got = obstacle_set([q], pred)
    assert got is not pred and got.centers[:, 0].tolist() == [0.0, 0.5]


def test_explicit_margins_changed_between_calls_are_checked_again_for_a_reused_list():
    f = SafetyFilter(d_min=0.15, accel_max=1.0, obstacle_d_min=0.3)
    obs = [Obstacle((0.0, 0.8), (0.0, 0.0), 0.2)]
    P, Z = np.array([[0.0], [0.0]]), np.zeros((2, 1))
    f.filter(P, Z, Z, obs)
    f.obstacle_d_min = 0.1  # below the radius: refused, as for a first call
    with pytest.raises(ObstacleMarginError, match="obstacle_d_min = 0.1 m"):
        f.filter(P, Z, Z, obs)
    f.obstacle_d_min, f.sheet_d_min = 0.3, 0.15
    with pytest.raises(ObstacleMarginError, match="sheet_d_min = 0.15 m"):
        f.filter(P, Z, Z, obs)
