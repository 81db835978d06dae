"""What the real Robotarium cannot run: refusals checked before anything is written.

* more than :data:`MAX_TESTBED_ROBOTS` robots (the testbed has 1–20, robotarium-api.md §1.3);
* a robot whose initial pose is outside the arena ``[-1.6, 1.6] × [-1, 1]`` m;
* two robots whose initial poses already collide by the current rule (centres shifted
  0.025 m forward along each heading ≤ 0.135 m apart, §1.8).

The checks are the harness's own (:class:`harness.checks.ErrorChecker`, ``rules="master"``).
"""

from __future__ import annotations

import numpy as np

from formation.errors import ExportError
from harness.checks import ErrorChecker
from robot_models.unicycle import BOUNDARIES, COLLISION_DIAMETER, COLLISION_OFFSET

__all__ = ["MAX_TESTBED_ROBOTS", "check_robot_count", "check_testbed"]

#: The most robots the testbed runs (Robotarium guide §2.1).
MAX_TESTBED_ROBOTS = 20


def check_robot_count(n_robots: int) -> int:
    """Refuse N outside 1..:data:`MAX_TESTBED_ROBOTS`; return N as an int.

    Raises
    ------
    ExportError
        ``"refusing to export: N = 21 robots, the Robotarium testbed runs 1 to 20"``.
    """
    if isinstance(n_robots, bool) or not isinstance(n_robots, (int, np.integer)):
        raise ExportError(f"refusing to export: n_robots must be an integer, got {n_robots!r}")
    n = int(n_robots)
    if n > MAX_TESTBED_ROBOTS or n < 1:
        raise ExportError(
            f"refusing to export: N = {n} robots, the Robotarium testbed runs 1 to "
            f"{MAX_TESTBED_ROBOTS}"
        )
    return n


def check_testbed(n_robots: int, initial_poses) -> None:
    """Refuse an experiment the Robotarium testbed cannot run.

    Parameters
    ----------
    n_robots : int
        Number of robots N.
    initial_poses : (3, N) array_like
        Initial unicycle poses ``[x; y; θ]`` [m, m, rad].

    Raises
    ------
    ExportError
        ``"refusing to export: N = 21 robots, the Robotarium testbed runs at most 20"``; or
        naming the robots that start outside the arena or closer than the collision distance.
    """
    n = check_robot_count(n_robots)
    poses = np.asarray(initial_poses, dtype=float)
    if poses.shape != (3, n):
        raise ExportError(
            f"refusing to export: the initial poses must have shape (3, {n}), got {poses.shape}"
        )
    if not np.all(np.isfinite(poses)):
        raise ExportError("refusing to export: the initial poses are not all finite")
    checker = ErrorChecker(n, rules="master")
    checker.check(poses, np.zeros((2, n)))
    problems = []
    outside = np.flatnonzero(checker.boundary_counts)
    if outside.size:
        x0, y0, w, h = BOUNDARIES
        where = ", ".join(f"robot {i} at ({poses[0, i]:.3f}, {poses[1, i]:.3f})" for i in outside)
        problems.append(f"{where} start(s) outside the arena [{x0}, {x0 + w}] x [{y0}, {y0 + h}] m")
    close = np.flatnonzero(checker.collision_counts)
    if close.size:
        c = poses[:2] + COLLISION_OFFSET * np.vstack([np.cos(poses[2]), np.sin(poses[2])])
        iu, ju = np.triu_indices(n, k=1)
        d = np.hypot(c[0, iu] - c[0, ju], c[1, iu] - c[1, ju])
        bad = d <= COLLISION_DIAMETER
        pairs = ", ".join(
            f"robots {i} and {j} ({dist:.3f} m)" for i, j, dist in zip(iu[bad], ju[bad], d[bad])
        )
        problems.append(
            f"{pairs} start closer than the collision distance {COLLISION_DIAMETER} m "
            f"(centres offset {COLLISION_OFFSET} m along the heading)"
        )
    if problems:
        raise ExportError(
            "refusing to export: the Robotarium would flag the initial poses: "
            + "; ".join(problems)
        )
