"""The physical arena: a pymunk space with the robots, the walls and the obstacles.

Robots are dynamic discs (radius 0.055 m) driven by their unicycle commands through a motor
model: each robot is tied to a kinematic "drive" body by a pivot joint (linear) and a gear joint
(angular), both without position correction (``max_bias = 0``) and with a finite force, so a robot
follows its command unless something resists harder, and contacts between robots, walls and
obstacles are solved together with the drive.  Per Robotarium step the drive's world velocity is
set once from the heading at the start of the step, ``(v cos θ, v sin θ)`` and ω, which is the
Robotarium's forward-Euler unicycle step; the space is then advanced in ``substeps`` sub-steps
so that contacts stay resolved (two robots meeting head-on at full speed interpenetrate by at
most the distance they close in one sub-step, 0.4 m/s · 0.033 s / 16 ≈ 0.8 mm).

Static obstacles are static circles; moving obstacles are kinematic circles placed on their
trajectory at the start of each step and given its velocity (so contacts see it).
"""

from __future__ import annotations

import numpy as np
import pymunk
import pymunk.batch as _batch

from formation.errors import ConfigError, DivergenceError
from formation.validation import check_int, check_scalar
from robot_models.unicycle import BOUNDARIES, ROBOT_RADIUS, TIME_STEP

__all__ = ["Arena"]

_WALL_RADIUS = 0.05


class Arena:
    """A pymunk space holding N robots, the arena walls and the obstacles.

    Parameters
    ----------
    poses : (3, N) array
        Initial poses [m, m, rad].
    obstacles : sequence of CircleObstacle / MovingCircleObstacle
    substeps : int
        Physics sub-steps per Robotarium step (≥ 1).
    robot_mass : float
        Mass of one robot [kg].
    max_acceleration : float
        Drive force limit per unit mass [m/s²]: how hard the motors push.
    walls : bool
        Put walls on the arena boundary.
    boundaries : (4,) sequence
        ``(x_min, y_min, width, height)`` [m].
    time_step : float
        The Robotarium step [s].
    """

    def __init__(
        self,
        poses: np.ndarray,
        obstacles=(),
        *,
        substeps: int = 16,
        robot_mass: float = 0.25,
        max_acceleration: float = 40.0,
        walls: bool = True,
        boundaries=BOUNDARIES,
        time_step: float = TIME_STEP,
    ) -> None:
        self.substeps = check_int("substeps", substeps, low=1, high=1000)
        mass = check_scalar("robot_mass", robot_mass, low=0.0, low_open=True)
        acc = check_scalar("max_acceleration", max_acceleration, low=0.0, low_open=True)
        self.dt = float(time_step)
        self._h = self.dt / self.substeps
        n = poses.shape[1]
        self.n = n
        space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.iterations = 10
        space.collision_slop = 1e-4
        space.sleep_time_threshold = float("inf")
        self.space = space

        moment = pymunk.moment_for_circle(mass, 0.0, ROBOT_RADIUS)
        self.robots: list[pymunk.Body] = []
        self.drives: list[pymunk.Body] = []
        # Torque limit: the same acceleration at the rim, r·m·a (a disc turning in place).
        torque = ROBOT_RADIUS * mass * acc
        for i in range(n):
            body = pymunk.Body(mass, moment)
            body.position = (float(poses[0, i]), float(poses[1, i]))
            body.angle = float(poses[2, i])
            shape = pymunk.Circle(body, ROBOT_RADIUS)
            shape.friction = 0.2
            shape.elasticity = 0.0
            drive = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            drive.position = body.position
            drive.angle = body.angle
            pivot = pymunk.PivotJoint(drive, body, (0.0, 0.0), (0.0, 0.0))
            pivot.max_bias = 0.0
            pivot.max_force = mass * acc
            gear = pymunk.GearJoint(drive, body, 0.0, 1.0)
            gear.max_bias = 0.0
            gear.max_force = torque
            space.add(body, shape, drive, pivot, gear)
            self.robots.append(body)
            self.drives.append(drive)

        if walls:
            x0, y0, w, h = (float(b) for b in boundaries)
            r = _WALL_RADIUS
            x1, y1 = x0 + w, y0 + h
            segs = [
                ((x0 - r, y0 - r), (x1 + r, y0 - r)),
                ((x1 + r, y0 - r), (x1 + r, y1 + r)),
                ((x1 + r, y1 + r), (x0 - r, y1 + r)),
                ((x0 - r, y1 + r), (x0 - r, y0 - r)),
            ]
            for a, b in segs:
                s = pymunk.Segment(space.static_body, a, b, r)
                s.friction = 0.2
                s.elasticity = 0.0
                space.add(s)

        self.obstacles = list(obstacles)
        self._moving: list[tuple[object, pymunk.Body]] = []
        for ob in self.obstacles:
            if getattr(ob, "moving", False):
                body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
                c = ob.position(0.0)
                body.position = (float(c[0]), float(c[1]))
                shape = pymunk.Circle(body, ob.radius)
                space.add(body, shape)
                self._moving.append((ob, body))
            else:
                c = ob.center
                shape = pymunk.Circle(space.static_body, ob.radius, (float(c[0]), float(c[1])))
                space.add(shape)
            shape.friction = 0.2
            shape.elasticity = 0.0

        # Batched read of the robot states: bodies come back in insertion order (robot, drive,
        # robot, drive, ..., moving obstacles); check that once and keep the robot rows.
        self._fields = (
            _batch.BodyFields.BODY_ID | _batch.BodyFields.ANGLE | _batch.BodyFields.POSITION
        )
        self._buf = _batch.Buffer()
        _batch.get_space_bodies(space, self._fields, self._buf)
        ids = np.frombuffer(self._buf.int_buf(), dtype=np.int64)
        want = np.array([b.id for b in self.robots], dtype=np.int64)
        rows = np.flatnonzero(np.isin(ids, want))
        if not np.array_equal(ids[rows], want):  # pragma: no cover - pymunk internals changed
            raise ConfigError("pymunk returned the robot bodies out of insertion order")
        self._rows = rows
        # Batched write of the drive velocities: read every body's (vx, vy, ω), overwrite the
        # drive rows, write back (robot and obstacle rows are written back unchanged).
        self._vfields = _batch.BodyFields.VELOCITY | _batch.BodyFields.ANGULAR_VELOCITY
        self._vget = _batch.Buffer()
        want = np.array([b.id for b in self.drives], dtype=np.int64)
        drive_rows = np.flatnonzero(np.isin(ids, want))
        if not np.array_equal(ids[drive_rows], want):  # pragma: no cover - pymunk changed
            raise ConfigError("pymunk returned the drive bodies out of insertion order")
        self._drive_rows = drive_rows
        self._vel = np.zeros((ids.size, 3))
        # A separate buffer bound once to self._vel (a bound buffer must never grow).
        self._vset = _batch.Buffer()
        self._vset.set_float_buf(self._vel)

    def step(self, dxu: np.ndarray, poses: np.ndarray, t: float) -> np.ndarray:
        """Advance one Robotarium step under commands ``dxu`` (2, N) [m/s, rad/s].

        ``poses`` (3, N) are the current poses (their headings orient the drive velocity) and
        ``t`` [s] the time at the start of the step.  Returns the new poses (3, N), heading
        wrapped to (−π, π].
        """
        vget = self._vget
        vget.clear()
        _batch.get_space_bodies(self.space, self._vfields, vget)
        vel = self._vel
        vel[:] = np.frombuffer(vget.float_buf(), dtype=float).reshape(-1, 3)
        rows = self._drive_rows
        vel[rows, 0] = dxu[0] * np.cos(poses[2])
        vel[rows, 1] = dxu[0] * np.sin(poses[2])
        vel[rows, 2] = dxu[1]
        _batch.set_space_bodies(self.space, self._vfields, self._vset)
        for ob, body in self._moving:
            c = ob.position(t)
            u = ob.velocity(t)
            body.position = (float(c[0]), float(c[1]))
            body.velocity = (float(u[0]), float(u[1]))
        h = self._h
        step = self.space.step
        for _ in range(self.substeps):
            step(h)
        return self.poses()

    def poses(self) -> np.ndarray:
        """Current robot poses (3, N) [m, m, rad], heading wrapped to (−π, π]."""
        buf = self._buf
        buf.clear()
        _batch.get_space_bodies(self.space, self._fields, buf)
        rec = np.frombuffer(buf.float_buf(), dtype=float).reshape(-1, 3)[self._rows]
        out = np.empty((3, self.n))
        out[0] = rec[:, 1]
        out[1] = rec[:, 2]
        out[2] = np.arctan2(np.sin(rec[:, 0]), np.cos(rec[:, 0]))
        if not np.all(np.isfinite(out)):
            raise DivergenceError("the physics space produced non-finite robot poses")
        return out
