"""harness.checks.ErrorChecker: geometry of the two rule sets, counting, reports."""

import numpy as np
import pytest

from formation.errors import RangeError
from harness.checks import ErrorChecker

STILL = np.zeros((2, 2))


def _pair(distance, heading_a, heading_b):
    return np.array([[0.0, distance], [0.0, 0.0], [heading_a, heading_b]])


def test_master_collision_uses_forward_offset_centres():
    # 0.17 m apart facing each other: offset centres 0.17 − 0.05 = 0.12 ≤ 0.135 → collision
    c = ErrorChecker(2, "master")
    c.check(_pair(0.17, 0.0, np.pi), STILL)
    assert c.counts()["collision"] == 1
    # same distance facing away: 0.17 + 0.05 = 0.22 → none
    c = ErrorChecker(2, "master")
    c.check(_pair(0.17, np.pi, 0.0), STILL)
    assert c.counts()["collision"] == 0
    # side by side (both facing +y): offsets cancel, 0.135 exactly is a collision (≤)
    c = ErrorChecker(2, "master")
    c.check(_pair(0.135, np.pi / 2, np.pi / 2), STILL)
    assert c.counts()["collision"] == 1


def test_2020_collision_uses_centre_distance_011():
    c = ErrorChecker(2, "2020")
    c.check(_pair(0.17, 0.0, np.pi), STILL)
    assert c.counts()["collision"] == 0
    c.check(_pair(0.109, 0.0, np.pi), STILL)
    assert c.counts()["collision"] == 1


def test_master_counts_per_robot_and_reports_the_maximum():
    # three robots in a row 0.12 apart, all facing +y: pairs (0,1), (1,2) collide, (0,2) not
    poses = np.array([[0.0, 0.12, 0.24], [0.0, 0.0, 0.0], [np.pi / 2] * 3])
    m, old = ErrorChecker(3, "master"), ErrorChecker(3, "2020")
    for _ in range(4):
        m.check(poses, np.zeros((2, 3)))
        old.check(poses, np.zeros((2, 3)))
    np.testing.assert_array_equal(m.collision_counts, [4, 8, 4])
    assert m.counts()["collision"] == 8
    # 2020 counts colliding pairs per step, master robot 1's partner count
    assert old.counts()["collision"] == 0  # 0.12 > 0.11
    assert m.v2_counts()["robots_too_close"] == 8


def test_boundary_counts_master_vs_2020_vs_v2():
    poses = np.array([[1.65, -1.7, 0.0], [0.0, 0.0, 1.01], [0.0, 0.0, 0.0]])
    m, old = ErrorChecker(3, "master"), ErrorChecker(3, "2020")
    for _ in range(3):
        m.check(poses, np.zeros((2, 3)))
        old.check(poses, np.zeros((2, 3)))
    assert m.counts()["boundary"] == 3  # each robot 3 times, max over robots
    assert old.counts()["boundary"] == 9  # 3 robots × 3 steps
    assert m.v2_counts()["robots_outside_boundaries"] == 3
    # exactly on the boundary is inside (strict inequalities, as V1)
    c = ErrorChecker(1)
    c.check(np.array([[1.6], [-1.0], [0.0]]), np.zeros((2, 1)))
    assert c.counts()["boundary"] == 0


def test_actuator_check_uses_wheel_speeds():
    c = ErrorChecker(1)
    c.check(np.zeros((3, 1)), np.array([[0.2], [0.0]]))  # both wheels 12.5: not over
    c.check(np.zeros((3, 1)), np.array([[0.0], [3.81]]))  # 0.105·3.81/0.032 = 12.50 → over
    c.check(np.zeros((3, 1)), np.array([[0.15], [1.5]]))  # (0.3 + 0.1575)/0.032 = 14.3
    assert c.counts()["actuator"] == 2


def test_obstacle_contacts_use_the_collision_geometry():
    obs = [(np.array([0.3, 0.0]), np.zeros(2), 0.2)]
    c = ErrorChecker(2)
    # robot 0 at x = 0.03 facing +x: offset centre 0.055, distance 0.245 ≤ 0.2 + 0.0675 → hit
    # robot 1 far away
    c.check(np.array([[0.03, -1.0], [0.0, 0.0], [0.0, 0.0]]), STILL, obs)
    np.testing.assert_array_equal(c.obstacle_counts, [1, 0])
    c2 = ErrorChecker(2, "2020")  # 2020 geometry: centre distance 0.27 > 0.2 + 0.055
    c2.check(np.array([[0.03, -1.0], [0.0, 0.0], [0.0, 0.0]]), STILL, obs)
    assert c2.counts()["obstacle"] == 0


def test_reports():
    c = ErrorChecker(2)
    assert "No errors in your simulation!" in c.report()
    c.check(_pair(0.17, 0.0, np.pi), np.array([[0.3, 0.0], [0.0, 0.0]]))
    text = c.report()
    assert "Simulation had 1 iteration(s) where robots collided." in text
    assert "Simulation had 1 iteration(s) where the actuator limits were exceeded." in text
    assert "boundaries" not in text
    assert "approximately 1 real seconds" in text
    dbg = c.debug_report()
    assert "Errors detected, your script will NOT run on the Robotarium!" in dbg
    only_act = ErrorChecker(1)
    for _ in range(4):
        only_act.check(np.zeros((3, 1)), np.array([[0.3], [0.0]]))
    assert "No hard errors detected" in only_act.debug_report()
    assert "4 iteration(s) (100.0 % of the run)" in only_act.debug_report()


def test_bad_rules():
    with pytest.raises(RangeError, match="checks must be one of 'master', '2020', got 'v3'"):
        ErrorChecker(2, "v3")


@pytest.mark.parametrize("rules", ["master", "2020"])
def test_boundary_check_of_an_off_centre_arena(rules):
    # arena (x0, y0, w, h) = (0, 0, 3.2, 2.0): [0, 3.2] × [0, 2], not symmetric about the origin
    c = ErrorChecker(6, rules, boundaries=(0.0, 0.0, 3.2, 2.0))
    poses = np.array(
        [
            [-0.1, 3.1, 1.0, 3.3, 1.0, 1.0],  # x: left of the arena, inside, inside, right
            [1.0, 1.0, -0.1, 1.0, 1.9, 2.1],  # y: inside, inside, below, inside, inside, above
            [0.0] * 6,
        ]
    )
    c.check(poses, np.zeros((2, 6)))
    np.testing.assert_array_equal(c.boundary_counts, [1, 0, 1, 1, 0, 1])
    assert c.v2_counts()["robots_outside_boundaries"] == 1
    # the arena's edges themselves are inside (strict inequalities)
    edges = ErrorChecker(4, rules, boundaries=(0.0, 0.0, 3.2, 2.0))
    edges.check(np.array([[0.0, 3.2, 1.0, 1.0], [1.0, 1.0, 0.0, 2.0], [0.0] * 4]), np.zeros((2, 4)))
    assert edges.counts()["boundary"] == 0
    # a shifted arena (x ∈ [1, 2], y ∈ [-3, -2]): the origin is outside
    far = ErrorChecker(1, rules, boundaries=(1.0, -3.0, 1.0, 1.0))
    far.check(np.zeros((3, 1)), np.zeros((2, 1)))
    far.check(np.array([[1.5], [-2.5], [0.0]]), np.zeros((2, 1)))
    assert far.boundary_counts.tolist() == [1]
