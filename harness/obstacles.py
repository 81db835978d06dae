"""Circular obstacles for the simulated arena: static circles and circles moving on a trajectory.

An obstacle is its circumscribed circle (method-notes §A.5): a centre ``(2,)`` [m], a velocity
``(2,)`` [m/s] and a radius [m].  :meth:`state` gives all three at a time ``t`` [s]; the
velocity is analytic (piecewise constant along waypoints, or the derivative the caller supplies
with a callable trajectory).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from formation.errors import ConfigError
from formation.validation import as_array, check_choice, check_scalar

__all__ = ["CircleObstacle", "MovingCircleObstacle", "ObstacleState"]

#: ``(center (2,), velocity (2,), radius)`` at one time.
ObstacleState = tuple[np.ndarray, np.ndarray, float]


class CircleObstacle:
    """A static circular obstacle.

    Parameters
    ----------
    center : (2,) array_like
        Centre [m].
    radius : float
        Radius [m], > 0.
    """

    moving = False

    def __init__(self, center, radius: float) -> None:
        self._center = as_array("center", center, (2,)).copy()
        self._center.flags.writeable = False
        self.radius = check_scalar("radius", radius, low=0.0, low_open=True)
        self._zero = np.zeros(2)
        self._zero.flags.writeable = False

    @property
    def center(self) -> np.ndarray:
        """Centre ``(2,)`` [m] (read-only)."""
        return self._center

    def position(self, t: float = 0.0) -> np.ndarray:
        """Centre ``(2,)`` [m] at time ``t`` [s] (constant)."""
        return self._center.copy()

    def velocity(self, t: float = 0.0) -> np.ndarray:
        """Velocity ``(2,)`` [m/s] (zero)."""
        return np.zeros(2)

    def state(self, t: float = 0.0) -> ObstacleState:
        """``(center (2,), velocity (2,), radius)`` at time ``t`` [s]."""
        return self._center.copy(), np.zeros(2), self.radius

    def __repr__(self) -> str:
        c = self._center
        return f"CircleObstacle(center=({c[0]:g}, {c[1]:g}), radius={self.radius:g})"


class MovingCircleObstacle:
    """A circular obstacle moving on a trajectory.

    Give either ``waypoints`` with ``speed`` (straight segments at constant speed) or
    ``trajectory``, a callable ``t -> (2,)`` position [m], with an optional ``velocity`` callable
    ``t -> (2,)`` [m/s] (when omitted, the velocity is a central difference with step 1e-6 s).

    Parameters
    ----------
    radius : float
        Radius [m], > 0.
    waypoints : (K, 2) array_like, optional
        Positions [m] visited in order, K ≥ 2; the obstacle starts at the first one at ``t = 0``.
    speed : float, optional
        Speed along the waypoints [m/s], > 0.
    mode : {"loop", "pingpong", "stop"}
        After the last waypoint: go back to the first one (closing the polygon), retrace the path
        backwards, or stop there.
    trajectory, velocity : callable, optional
        Position and velocity as functions of time [s].
    """

    moving = True

    def __init__(
        self,
        radius: float,
        *,
        waypoints=None,
        speed: float | None = None,
        mode: str = "loop",
        trajectory: Callable[[float], object] | None = None,
        velocity: Callable[[float], object] | None = None,
    ) -> None:
        self.radius = check_scalar("radius", radius, low=0.0, low_open=True)
        self.mode = check_choice("mode", mode, ("loop", "pingpong", "stop"))
        if (waypoints is None) == (trajectory is None):
            raise ConfigError(
                "MovingCircleObstacle: give exactly one of waypoints (with speed) or trajectory, "
                f"got waypoints={'set' if waypoints is not None else None}, "
                f"trajectory={'set' if trajectory is not None else None}"
            )
        self._traj = None
        self._vel = None
        if trajectory is not None:
            if not callable(trajectory):
                raise ConfigError(f"trajectory must be callable t -> (2,), got {trajectory!r}")
            if velocity is not None and not callable(velocity):
                raise ConfigError(f"velocity must be callable t -> (2,), got {velocity!r}")
            if speed is not None:
                raise ConfigError("speed applies to waypoints only; got speed with trajectory")
            self._traj = trajectory
            self._vel = velocity
            as_array("trajectory(0)", trajectory(0.0), (2,))
            return
        if velocity is not None:
            raise ConfigError(
                "velocity applies to a trajectory callable only; got it with waypoints"
            )
        pts = as_array("waypoints", waypoints, (None, 2))
        if pts.shape[0] < 2:
            raise ConfigError(f"waypoints must hold at least 2 points, got {pts.shape[0]}")
        if speed is None:
            raise ConfigError("speed is required with waypoints, got None")
        self.speed = check_scalar("speed", speed, low=0.0, low_open=True)
        if self.mode == "loop":
            path = np.vstack((pts, pts[:1]))
        elif self.mode == "pingpong":
            path = np.vstack((pts, pts[-2::-1]))
        else:
            path = pts
        seg = np.diff(path, axis=0)
        length = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(length == 0):
            k = int(np.argmax(length == 0))
            raise ConfigError(
                f"waypoints must not repeat consecutively, got a zero-length segment {k}"
            )
        self._path = path
        self._seg_dir = seg / length[:, None]
        self._cum = np.concatenate(([0.0], np.cumsum(length)))
        self.waypoints = pts

    def _arc(self, t: float) -> tuple[int, float, bool]:
        s = self.speed * t
        total = self._cum[-1]
        stopped = False
        if self.mode == "stop":
            if s >= total:
                return len(self._cum) - 2, self._cum[-1] - self._cum[-2], True
            s = max(s, 0.0)
        else:
            s = s % total
        k = int(np.searchsorted(self._cum, s, side="right") - 1)
        k = min(max(k, 0), len(self._cum) - 2)
        return k, s - self._cum[k], stopped

    def position(self, t: float) -> np.ndarray:
        """Centre ``(2,)`` [m] at time ``t`` [s]."""
        if self._traj is not None:
            return as_array("trajectory(t)", self._traj(float(t)), (2,)).copy()
        k, ds, _ = self._arc(t)
        return self._path[k] + ds * self._seg_dir[k]

    def velocity(self, t: float) -> np.ndarray:
        """Velocity ``(2,)`` [m/s] at time ``t`` [s] (the current segment's, zero once stopped)."""
        if self._traj is not None:
            if self._vel is not None:
                return as_array("velocity(t)", self._vel(float(t)), (2,)).copy()
            h = 1e-6
            p1 = as_array("trajectory(t)", self._traj(float(t) + h), (2,))
            p0 = as_array("trajectory(t)", self._traj(float(t) - h), (2,))
            return (p1 - p0) / (2 * h)
        k, _, stopped = self._arc(t)
        if stopped:
            return np.zeros(2)
        return self.speed * self._seg_dir[k]

    def state(self, t: float) -> ObstacleState:
        """``(center (2,), velocity (2,), radius)`` at time ``t`` [s]."""
        return self.position(t), self.velocity(t), self.radius

    def __repr__(self) -> str:
        kind = "trajectory" if self._traj is not None else f"{len(self.waypoints)} waypoints"
        return f"MovingCircleObstacle(radius={self.radius:g}, {kind}, mode={self.mode!r})"
