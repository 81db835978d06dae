"""Refusal of experiments the real testbed cannot run (N, arena, initial collisions)."""

from __future__ import annotations

import numpy as np
import pytest

from formation.errors import ExportError
from harness.export import MAX_TESTBED_ROBOTS, check_testbed


def _line(n, spacing=0.25, heading=0.0):
    x = (np.arange(n) - (n - 1) / 2) * spacing
    return np.vstack([x, np.zeros(n), np.full(n, heading)])


def test_twenty_robots_in_the_arena_are_accepted():
    x = np.linspace(-1.4, 1.4, 10)
    poses = np.vstack([np.r_[x, x], np.r_[np.full(10, -0.5), np.full(10, 0.5)], np.zeros(20)])
    check_testbed(20, poses)


def test_twenty_one_robots_are_refused_with_the_documented_message():
    assert MAX_TESTBED_ROBOTS == 20
    with pytest.raises(
        ExportError,
        match=r"^refusing to export: N = 21 robots, the Robotarium testbed runs 1 to 20$",
    ):
        check_testbed(21, np.zeros((3, 21)))


def test_robot_outside_the_arena_is_refused():
    poses = _line(3)
    poses[:, 2] = [1.61, 0.0, 0.0]
    with pytest.raises(
        ExportError, match=r"robot 2 at \(1\.610, 0\.000\) start\(s\) outside the arena"
    ):
        check_testbed(3, poses)


def test_collision_distance_uses_the_forward_offset():
    # centres 0.15 m apart (> 0.135); facing each other the offset centres are 0.10 m apart
    facing = np.array([[0.0, 0.15], [0.0, 0.0], [0.0, np.pi]])
    with pytest.raises(
        ExportError,
        match=r"robots 0 and 1 \(0\.100 m\) start closer than the "
        r"collision distance 0\.135 m",
    ):
        check_testbed(2, facing)
    # facing away: offset centres 0.20 m apart -> accepted
    away = np.array([[0.0, 0.15], [0.0, 0.0], [np.pi, 0.0]])
    check_testbed(2, away)


def test_bad_pose_shapes_are_refused():
    with pytest.raises(ExportError, match=r"initial poses must have shape \(3, 2\), got \(2, 2\)"):
        check_testbed(2, np.zeros((2, 2)))
    with pytest.raises(ExportError, match="n_robots must be an integer, got 2.0"):
        check_testbed(2.0, np.zeros((3, 2)))
    with pytest.raises(ExportError, match="not all finite"):
        check_testbed(1, np.array([[np.nan], [0.0], [0.0]]))
