"""The Robotarium step's cheaper forms give the numbers of the direct formulas, bit for bit.

Each test writes the formula the code used before (the documented one: ``np.vstack`` of the
wheel rows, ``np.sqrt(dx² + dy²) <= d`` for collisions, ``np.clip`` for ω, ``as_array`` for
the utilities' inputs ...) and compares, on random and adversarial inputs: values at and one
ulp around the thresholds, ±0, NaN, inf, empty, integer and float32 arrays.
"""

import numpy as np
import pytest

from formation.errors import NonFiniteError, ShapeError
from harness.checks import ErrorChecker, _sqrt_limit
from harness.robotarium import Robotarium
from harness.utilities._checks import _rows
from harness.utilities.transformations import create_si_to_uni_mapping
from robot_models import unicycle as uni

RNG = np.random.default_rng(20261215)


# ---------------------------------------------------------------------- unicycle
def _wheels_formula(dxu, r=uni.WHEEL_RADIUS, l=uni.BASE_LENGTH):
    return np.vstack(
        (
            1 / (2 * r) * (2 * dxu[0, :] - l * dxu[1, :]),
            1 / (2 * r) * (2 * dxu[0, :] + l * dxu[1, :]),
        )
    )


@pytest.mark.parametrize(
    "dxu",
    [
        RNG.normal(size=(2, 7)),
        np.array(
            [[0.0, -0.0, np.nan, np.inf, -np.inf, 1e308], [-0.0, 0.0, 1.0, 1.0, np.nan, 1e308]]
        ),
        np.zeros((2, 0)),
        np.array([[1, -2, 3], [4, 0, -1]]),  # integers
        RNG.normal(size=(2, 5)).astype(np.float32),
    ],
    ids=["random", "specials", "empty", "int", "float32"],
)
def test_uni_to_wheels_is_the_vstack_formula(dxu):
    with np.errstate(all="ignore"):
        want = _wheels_formula(dxu)
        got = uni.uni_to_wheels(dxu)
    assert got.dtype == want.dtype and got.shape == want.shape
    assert got.tobytes() == want.tobytes()


def test_integrate_unicycle_with_the_callers_trig_is_the_same_step():
    poses = np.vstack((RNG.normal(size=(2, 9)), RNG.uniform(-4, 4, size=9)))
    poses[2, :3] = [np.pi, -np.pi, -0.0]
    dxu = RNG.normal(size=(2, 9))
    want = uni.integrate_unicycle(poses, dxu, 0.033)
    got = uni.integrate_unicycle(poses, dxu, 0.033, trig=(np.cos(poses[2]), np.sin(poses[2])))
    assert got.tobytes() == want.tobytes()


# ---------------------------------------------------------------------- checks
def _reference_counts(rules, poses, dxu, obstacles, steps=1):
    """The checker's documented formulas, written out (the pre-threshold form)."""
    n = poses.shape[1]
    off, diam = (0.025, 0.135) if rules == "master" else (0.0, 0.11)
    x, y, th = poses
    outside = (x < -1.6) | (x > 1.6) | (y < -1.0) | (y > 1.0)
    cx, cy = (x + off * np.cos(th), y + off * np.sin(th)) if off else (x, y)
    iu, ju = np.triu_indices(n, k=1)
    hit = np.sqrt((cx[iu] - cx[ju]) ** 2 + (cy[iu] - cy[ju]) ** 2) <= diam
    coll = np.zeros(n, dtype=np.int64)
    np.add.at(coll, iu[hit], 1)
    np.add.at(coll, ju[hit], 1)
    touch = np.zeros((n, 0), bool)
    if obstacles:
        c = np.array([o[0] for o in obstacles], dtype=float)
        rad = np.array([o[2] for o in obstacles], dtype=float)
        d = np.hypot(cx[:, None] - c[None, :, 0], cy[:, None] - c[None, :, 1])
        touch = d <= rad[None, :] + diam / 2
    over = np.abs(_wheels_formula(dxu)) > uni.MAX_WHEEL_VELOCITY
    return {
        "boundary_counts": steps * outside.astype(np.int64),
        "collision_counts": steps * coll,
        "obstacle_counts": steps * np.count_nonzero(touch, axis=1),
        "boundary_total": steps * int(np.count_nonzero(outside)),
        "collision_total": steps * int(np.count_nonzero(hit)),
        "obstacle_total": steps * int(np.count_nonzero(touch)),
        "actuator_steps": steps * int(over.any()),
        "boundary_steps": steps * int(outside.any()),
    }


def _assert_counts(checker, want):
    for key, value in want.items():
        np.testing.assert_array_equal(getattr(checker, key), value, err_msg=key)


def _near_pairs(rules):
    """Two robots at (and one ulp around) the collision distance, headings along the line."""
    diam = 0.135 if rules == "master" else 0.11
    out = []
    for dist in (diam, np.nextafter(diam, 0), np.nextafter(diam, 1), diam * (1 + 1e-15)):
        # facing +y: the offset centres are as far apart as the centres
        out.append(np.array([[0.3, 0.3 + dist], [0.1, 0.1], [np.pi / 2, np.pi / 2]]))
    return out


@pytest.mark.parametrize("rules", ["master", "2020"])
def test_checker_counts_equal_the_direct_formulas(rules):
    cases = []
    for _ in range(60):  # random crowds: some collide, some leave the arena
        n = int(RNG.integers(1, 9))
        poses = np.vstack(
            (RNG.uniform(-1.8, 1.8, n), RNG.uniform(-1.2, 1.2, n), RNG.uniform(-4, 4, n))
        )
        cases.append((poses, RNG.normal(scale=0.15, size=(2, n))))
    cases += [(p, np.zeros((2, 2))) for p in _near_pairs(rules)]
    edges = np.array([[1.6, -1.6, np.nextafter(1.6, 2), 0.0], [1.0, -1.0, 0.0, -1.0 - 1e-16]])
    cases.append((np.vstack((edges, np.zeros(4))), np.zeros((2, 4))))
    cases.append((np.array([[np.nan, 0.0], [0.0, np.inf], [0.0, np.nan]]), np.zeros((2, 2))))
    cases.append((np.zeros((3, 0)), np.zeros((2, 0))))
    cases.append((np.zeros((3, 1)), np.array([[0.2], [np.nextafter(0.0, 1)]])))  # 12.5 + tiny
    for poses, dxu in cases:
        n = poses.shape[1]
        obstacles = [
            (RNG.uniform(-1, 1, 2), np.zeros(2), float(RNG.uniform(0.05, 0.4))) for _ in range(3)
        ]
        # one obstacle exactly at contact distance of robot 0 (when there is one)
        if n and np.all(np.isfinite(poses[:, 0])):
            off = 0.025 if rules == "master" else 0.0
            c0 = poses[:2, 0] + off * np.array([np.cos(poses[2, 0]), np.sin(poses[2, 0])])
            obstacles.append(
                (c0 + np.array([0.2, 0.0]), np.zeros(2), 0.2 - (0.135 if off else 0.11) / 2)
            )
        for obs in (None, obstacles):
            checker = ErrorChecker(n, rules)
            with np.errstate(invalid="ignore"):
                for _ in range(2):
                    checker.check(poses, dxu, obs)
                want = _reference_counts(rules, poses, dxu, obs, steps=2)
            _assert_counts(checker, want)
            assert checker.iterations == 2


@pytest.mark.parametrize("rules", ["master", "2020"])
def test_checker_with_the_callers_trig_and_wheel_mask_counts_the_same(rules):
    for _ in range(30):
        n = int(RNG.integers(2, 7))
        poses = np.vstack(
            (RNG.uniform(-1.0, 1.0, n), RNG.uniform(-0.6, 0.6, n), RNG.uniform(-4, 4, n))
        )
        poses[:2] *= 0.1  # crowded: collisions
        dxu = RNG.normal(scale=0.2, size=(2, n))
        a, b = ErrorChecker(n, rules), ErrorChecker(n, rules)
        a.check(poses, dxu)
        over = np.abs(uni.uni_to_wheels(dxu)) > uni.MAX_WHEEL_VELOCITY
        b.check(poses, dxu, wheels_over=over, trig=(np.cos(poses[2]), np.sin(poses[2])))
        for key in ("collision_counts", "boundary_counts", "actuator_steps", "collision_total"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))


@pytest.mark.parametrize("d", [0.135, 0.11, 0.0, 1e-300, 5e-324, 1.0, 3.0, 1e150])
def test_sqrt_limit_is_the_exact_threshold(d):
    s = _sqrt_limit(d)
    assert np.sqrt(s) <= d
    assert np.sqrt(np.nextafter(s, np.inf)) > d
    for v in RNG.uniform(0, 2, 200) * d * d:
        assert (np.sqrt(v) <= d) == (v <= s)


# ---------------------------------------------------------------------- utilities' inputs
@pytest.mark.parametrize(
    "value",
    [
        RNG.normal(size=(3, 4)),
        np.asfortranarray(RNG.normal(size=(3, 4))),
        RNG.normal(size=(3, 8))[:, ::2],  # a strided view
        np.zeros((3, 0)),
        np.ones((3, 2), dtype=np.float32),
        np.ones((3, 2), dtype=int),
        np.ones((3, 2), dtype=">f8"),
        [[0.0, 1.0], [2.0, 3.0], [4.0, 5.0]],
    ],
    ids=["c", "fortran", "strided", "empty", "float32", "int", "big-endian", "list"],
)
def test_rows_returns_what_as_array_returns(value):
    from formation.validation import as_array

    want = as_array("w: poses", value, (3, None))
    got = _rows("w", "poses", value, 3)
    assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
    if isinstance(value, np.ndarray) and value.dtype == float:
        assert got is value  # never a copy


@pytest.mark.parametrize(
    ("value", "error", "message"),
    [
        (
            np.array([[0.0, np.nan], [1.0, 2.0], [3.0, 4.0]]),
            NonFiniteError,
            r"w: poses must be finite, got nan at index \(0, 1\)",
        ),
        (
            np.array([[0.0, 1.0], [np.inf, 2.0], [3.0, 4.0]]),
            NonFiniteError,
            r"got inf at index \(1, 0\)",
        ),
        (np.zeros((2, 4)), ShapeError, r"w: poses must have shape \(3, any\), got shape \(2, 4\)"),
        (np.zeros(3), ShapeError, r"got shape \(3,\)"),
        (np.zeros((3, 2, 1)), ShapeError, r"got shape \(3, 2, 1\)"),
        (np.zeros((3, 2), dtype=complex), ShapeError, "must be real"),
        ("abc", ShapeError, "must be a numeric array"),
    ],
)
def test_rows_keeps_the_named_errors(value, error, message):
    with pytest.raises(error, match=message):
        _rows("w", "poses", value, 3)


def test_si_to_uni_clip_is_np_clip():
    for limit in (np.pi, 0.0, np.inf, 1e-300):
        si_to_uni, _ = create_si_to_uni_mapping(
            projection_distance=0.05, angular_velocity_limit=limit
        )
        poses = np.vstack((RNG.normal(size=(2, 12)), RNG.uniform(-4, 4, 12)))
        dxi = RNG.normal(scale=0.3, size=(2, 12))
        dxi[:, :4] = [[0.0, -0.0, 1e300, -1e300], [-0.0, 0.0, 1e300, 1e-300]]
        with np.errstate(over="ignore", invalid="ignore"):
            got = si_to_uni(dxi, poses)
            c, s = np.cos(poses[2]), np.sin(poses[2])
            w = (1 / 0.05) * (-s * dxi[0] + c * dxi[1])
            np.clip(w, -limit, limit, out=w)
        assert got[1].tobytes() == w.tobytes()
        assert got[0].tobytes() == (c * dxi[0] + s * dxi[1]).tobytes()


def test_si_to_uni_keeps_its_input_errors():
    si_to_uni, uni_to_si = create_si_to_uni_mapping()
    poses = np.zeros((3, 2))
    with pytest.raises(NonFiniteError, match="si_to_uni_dyn: dxi must be finite"):
        si_to_uni(np.array([[np.nan, 0.0], [0.0, 0.0]]), poses)
    with pytest.raises(ShapeError, match="must have the same number of columns"):
        si_to_uni(np.zeros((2, 3)), poses)
    with pytest.raises(ShapeError, match=r"uni_to_si_states: poses must have shape \(3, any\)"):
        uni_to_si(np.zeros((2, 2)))


# ---------------------------------------------------------------------- the whole step
def _direct_steps(poses, commands, obstacles):
    """The step as its documented formulas (no thresholding needed: commands within limits)."""
    out = []
    for dxu in commands:
        th = poses[2]
        new = np.empty_like(poses)
        new[0] = poses[0] + 0.033 * np.cos(th) * dxu[0]
        new[1] = poses[1] + 0.033 * np.sin(th) * dxu[0]
        t2 = th + 0.033 * dxu[1]
        new[2] = np.arctan2(np.sin(t2), np.cos(t2))
        poses = new
        out.append(poses)
    return out


def test_robotarium_steps_equal_the_direct_formulas_and_counts():
    from harness.obstacles import CircleObstacle, MovingCircleObstacle

    n = 5
    start = np.vstack((np.linspace(-1.2, 1.2, n), np.linspace(-0.5, 0.5, n), RNG.uniform(-3, 3, n)))
    start[:2, 1] = start[:2, 0] + 0.08  # robots 0 and 1 start in contact
    commands = [np.vstack((RNG.uniform(-0.15, 0.15, n), RNG.uniform(-2, 2, n))) for _ in range(300)]
    for dxu in commands:  # keep every wheel within its limit (no thresholding)
        wheels = np.abs(_wheels_formula(dxu)).max(axis=0)
        dxu *= np.minimum(1.0, 12.0 / wheels)
    obstacles = [
        CircleObstacle([0.0, 0.0], 0.1),
        MovingCircleObstacle(0.15, waypoints=[[-1, -0.5], [1, 0.5]], speed=0.2),
    ]
    r = Robotarium(n, False, False, start, obstacles=obstacles)
    ids = np.arange(n)
    poses = start.copy()
    want = _direct_steps(start.copy(), commands, obstacles)
    total = None
    for k, dxu in enumerate(commands):
        x = r.get_poses()
        assert x.tobytes() == poses.tobytes()
        counts = _reference_counts("master", poses, dxu, [ob.state(k * 0.033) for ob in obstacles])
        total = counts if total is None else {key: total[key] + counts[key] for key in total}
        r.set_velocities(ids, dxu)
        r.step()
        poses = want[k]
    assert r.get_poses().tobytes() == poses.tobytes()
    _assert_counts(r.checker, total)
    assert total["collision_total"] > 0 and total["obstacle_total"] > 0  # counting paths ran
