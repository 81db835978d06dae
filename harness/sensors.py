"""The V2 Robotarium's sensors: 7 distance sensors, wheel encoders and the IMU, seeded.

Models and constants of rps V2 (b23069e, ``ARobotarium``; MATLAB-matched), per robot and step:

* **distance sensors** (7 per robot, body-frame mounts :data:`DISTANCE_SENSORS_ORIENTATION`
  ``[x; y; θ]`` about the robot centre shifted ``CENTER_OFFSET`` = 0.01 m forward): a ray of
  ``DISTANCE_SENSOR_RANGE`` = 1.2 m hits line-segment obstacles (M, 2, 2) and the other robots
  (discs of diameter 0.11 m about their shifted centres).  A ray with a hit nearer than the
  range returns, in this order of draws: drop-out (−1) with probability 0.035; else an outlier
  uniform in [0, 1.2) m with probability 0.014; else the distance d plus N(0, (0.03·d)²),
  clipped to [0, 1.2].  No hit: −1 (no draw).  Before the first step every reading is NaN.
* **encoders** (2, N) int32 counts: per step Δ = φ̇·dt·28·100.37/(2π) for each wheel speed φ̇
  [rad/s] of the (saturated) command, plus N(0, (0.25·√max(|Δ|, 1))²), rounded, accumulated.
* **accelerometer** (3, N) [m/s²]: translational (v − v_prev)/dt along x, tangential and
  centripetal terms of the IMU mount :data:`IMU_ORIENTATION`, gravity −9.81 on z, plus noise
  N(0, ACCELEROMETER_NOISE_STDS²).  As in V2, v_prev is the same step's command, so the
  translational and tangential terms are zero.
* **gyro** (3, N) [rad/s]: (0, 0, ω) + N(0, GYRO_NOISE_STDS²).
* **magnetometer** (3, N) [µT]: (6.0712 cos θ, −6.0712 sin θ, −39.8594) + N(0, stds²).
* **orientation** (N,) [deg]: θ·180/π + N(0, 0.31083²), mod 360.

Draws, in V2's order each step: distance sensors (if enabled; robot by robot, sensor by sensor),
encoders ``randn(2, N)``, accelerometer ``randn(3, N)``, gyro ``randn(3, N)``, magnetometer
``randn(3, N)``, orientation ``randn(N)``.  They come from an injected source: a
``numpy.random.Generator``, a ``numpy.random.RandomState``, or None for NumPy's global state
(what V2 uses, so a script seeded with ``np.random.seed`` gets V2's exact readings).
"""

from __future__ import annotations

import math

import numpy as np

from formation.errors import ConfigError, ShapeError

__all__ = [
    "ACCELEROMETER_NOISE_STDS",
    "CENTER_OFFSET",
    "DISTANCE_SENSORS_ORIENTATION",
    "DISTANCE_SENSOR_DROPOUT_PROB",
    "DISTANCE_SENSOR_ERROR",
    "DISTANCE_SENSOR_OUTLIER_PROB",
    "DISTANCE_SENSOR_RANGE",
    "ENCODER_COUNTS_PER_REVOLUTION",
    "ENCODER_NOISE_STD",
    "GYRO_NOISE_STDS",
    "IMU_ORIENTATION",
    "MAGNETOMETER_NOISE_STDS",
    "MAGNETOMETER_XY_AVG",
    "MAGNETOMETER_Z_AVG",
    "MOTOR_GEAR_RATIO",
    "ORIENTATION_NOISE_STD",
    "SensorSuite",
    "simulate_distance_sensors",
    "simulate_distance_sensors_without_robots",
]

CENTER_OFFSET = 0.01  # m
DISTANCE_SENSOR_ERROR = 0.03  # fraction of the distance (std)
DISTANCE_SENSOR_DROPOUT_PROB = 0.035
DISTANCE_SENSOR_OUTLIER_PROB = 0.014
DISTANCE_SENSOR_RANGE = 1.2  # m
DISTANCE_SENSORS_ORIENTATION = np.array(
    [
        [-0.04, 0.0, 0.04, 0.05, 0.04, 0.0, -0.04],
        [0.04, 0.06, 0.05, 0.0, -0.05, -0.06, -0.04],
        [math.pi, math.pi / 2, math.pi / 4, 0.0, -math.pi / 4, -math.pi / 2, -math.pi],
    ]
)
ENCODER_COUNTS_PER_REVOLUTION = 28
MOTOR_GEAR_RATIO = 100.37
IMU_ORIENTATION = np.array([0.0594 - 0.00319, 0.0344628 - 0.0475, 0.0])  # m, m, rad
ENCODER_NOISE_STD = 0.25  # counts
ACCELEROMETER_NOISE_STDS = np.array([0.012929, 0.012127, 0.052979])  # m/s²
GYRO_NOISE_STDS = np.array([0.001663, 0.001216, 0.002372])  # rad/s
MAGNETOMETER_NOISE_STDS = np.array([3.275843, 2.365798, 5.232685])  # µT
MAGNETOMETER_Z_AVG = -39.8594  # µT
MAGNETOMETER_XY_AVG = 6.0712  # µT
ORIENTATION_NOISE_STD = 0.310830  # deg
_GRAVITY = 9.81


class _Draws:
    """One interface over a Generator, a RandomState or NumPy's global state (None)."""

    def __init__(self, source) -> None:
        if source is None:
            source = np.random.mtrand._rand
        if isinstance(source, np.random.Generator):
            self.rand = source.random
            self.randn = lambda *shape: source.standard_normal(shape or None)
            self.uniform = source.uniform
        elif isinstance(source, np.random.RandomState):
            self.rand = source.rand
            self.randn = source.randn
            self.uniform = source.uniform
        else:
            raise ConfigError(
                f"rng must be a numpy.random.Generator, a RandomState or None, got {source!r}"
            )


def _segments(obstacles) -> np.ndarray:
    if obstacles is None:
        return np.zeros((0, 2, 2))
    ob = np.asarray(obstacles, dtype=float)
    if ob.size == 0:
        return np.zeros((0, 2, 2))
    if ob.ndim != 3 or ob.shape[1:] != (2, 2):
        raise ShapeError(
            f"obstacles must be line segments of shape (M, 2, 2) (start and end points), got "
            f"{ob.shape}"
        )
    return ob


def _ray_hits(poses, mounts, segments, rng_range, robots: bool, diameter: float) -> np.ndarray:
    """True distances (S, N) of each sensor's first hit; ``rng_range`` where nothing is hit."""
    n = poses.shape[1]
    th = poses[2]
    c, s = np.cos(th), np.sin(th)
    # sensor start points (2, S, N) and unit directions
    mx, my = mounts[0][:, None], mounts[1][:, None]
    sx = c * mx - s * my + poses[0]
    sy = s * mx + c * my + poses[1]
    ang = th + mounts[2][:, None]
    dx, dy = np.cos(ang), np.sin(ang)
    best = np.full(sx.shape, float(rng_range))
    rx, ry = rng_range * dx, rng_range * dy  # ray vectors
    for seg in segments:
        ox, oy = seg[1, 0] - seg[0, 0], seg[1, 1] - seg[0, 1]
        cross = rx * oy - ry * ox
        ok = np.abs(cross) >= 1e-10
        with np.errstate(divide="ignore", invalid="ignore"):
            wx, wy = seg[0, 0] - sx, seg[0, 1] - sy
            t = (wx * oy - wy * ox) / cross
            u = (wx * ry - wy * rx) / cross
            hit = ok & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
            d = np.hypot(t * rx, t * ry)
        best = np.where(hit, np.minimum(best, d), best)
    if robots and n > 1:
        r = diameter / 2
        for m in range(n):
            px, py = poses[0, m] - sx, poses[1, m] - sy
            proj = px * dx + py * dy
            perp = np.hypot(sx + proj * dx - poses[0, m], sy + proj * dy - poses[1, m])
            inside = (proj >= 0) & (proj <= rng_range) & (perp <= r)
            with np.errstate(invalid="ignore"):
                d = proj - np.sqrt(np.maximum(r * r - perp * perp, 0.0))
            hit = inside & (d >= 0)
            hit[:, m] = False
            best = np.where(hit, np.minimum(best, d), best)
    return best


def _noisy(true: np.ndarray, draws: _Draws, rng_range, error, dropout, outlier) -> np.ndarray:
    out = np.full(true.shape, -1.0)
    # V2 draws robot by robot (columns), sensor by sensor (rows), only for rays with a hit.
    for i in range(true.shape[1]):
        for j in range(true.shape[0]):
            d = true[j, i]
            if d >= rng_range:
                continue
            if draws.rand() < dropout:
                continue
            if draws.rand() < outlier:
                out[j, i] = draws.uniform(0, rng_range)
            else:
                out[j, i] = min(max(d + error * d * draws.randn(), 0.0), rng_range)
    return out


def simulate_distance_sensors(
    poses,
    obstacles,
    distance_sensors_orientation=DISTANCE_SENSORS_ORIENTATION,
    robot_diameter=0.11,
    robot_center_offset=CENTER_OFFSET,
    distance_sensor_range=DISTANCE_SENSOR_RANGE,
    distance_sensor_error=DISTANCE_SENSOR_ERROR,
    distance_sensor_dropout_prob=DISTANCE_SENSOR_DROPOUT_PROB,
    distance_sensor_outlier_prob=DISTANCE_SENSOR_OUTLIER_PROB,
    *,
    rng=None,
) -> np.ndarray:
    """V2 ``simulate_distance_sensors``: readings (S, N) [m] of every robot's sensors, −1 = none.

    ``poses`` (3, N); ``obstacles`` (M, 2, 2) segments or None; other robots are discs of
    ``robot_diameter`` about their centres shifted ``robot_center_offset`` forward.  ``rng``
    is the source of the noise draws (module docstring).
    """
    p = np.array(poses, dtype=float)
    if p.ndim != 2 or p.shape[0] != 3:
        raise ShapeError(f"poses must have shape (3, N), got {p.shape}")
    mounts = np.asarray(distance_sensors_orientation, dtype=float)
    p[0] += robot_center_offset * np.cos(p[2])
    p[1] += robot_center_offset * np.sin(p[2])
    true = _ray_hits(p, mounts, _segments(obstacles), distance_sensor_range, True, robot_diameter)
    return _noisy(
        true,
        _Draws(rng),
        distance_sensor_range,
        distance_sensor_error,
        distance_sensor_dropout_prob,
        distance_sensor_outlier_prob,
    )


def simulate_distance_sensors_without_robots(
    poses,
    obstacles,
    distance_sensors_orientation=DISTANCE_SENSORS_ORIENTATION,
    distance_sensor_range=DISTANCE_SENSOR_RANGE,
    distance_sensor_error=DISTANCE_SENSOR_ERROR,
    distance_sensor_dropout_prob=DISTANCE_SENSOR_DROPOUT_PROB,
    distance_sensor_outlier_prob=DISTANCE_SENSOR_OUTLIER_PROB,
    *,
    rng=None,
) -> np.ndarray:
    """V2 ``simulate_distance_sensors_without_robots``: obstacles only, mounts about the
    unshifted robot centre."""
    p = np.asarray(poses, dtype=float)
    if p.ndim != 2 or p.shape[0] != 3:
        raise ShapeError(f"poses must have shape (3, N), got {p.shape}")
    mounts = np.asarray(distance_sensors_orientation, dtype=float)
    true = _ray_hits(p, mounts, _segments(obstacles), distance_sensor_range, False, 0.0)
    return _noisy(
        true,
        _Draws(rng),
        distance_sensor_range,
        distance_sensor_error,
        distance_sensor_dropout_prob,
        distance_sensor_outlier_prob,
    )


class SensorSuite:
    """The sensor state of N robots, updated once per step (V2's order of draws).

    Parameters
    ----------
    number_of_robots : int
    use_distance_sensors : bool
    obstacles : (M, 2, 2) array or None
        Line segments seen by the distance sensors.
    rng : Generator | RandomState | None
        Source of every draw (None: NumPy's global state, as V2).
    wheel_radius, base_length, time_step, robot_diameter : float
        [m], [m], [s], [m].
    """

    def __init__(
        self,
        number_of_robots: int,
        *,
        use_distance_sensors: bool = False,
        obstacles=None,
        rng=None,
        wheel_radius: float = 0.016,
        base_length: float = 0.11,
        time_step: float = 0.033,
        robot_diameter: float = 0.11,
    ) -> None:
        n = int(number_of_robots)
        self.n = n
        self.use_distance_sensors = bool(use_distance_sensors)
        self.obstacles = None if obstacles is None else _segments(obstacles)
        self._draws = _Draws(rng)
        self._rng = rng
        self.r, self.L, self.dt, self.diameter = (
            wheel_radius,
            base_length,
            time_step,
            robot_diameter,
        )
        self.distances = np.full((7, n), np.nan)
        self.distance_endpoints = np.full((2, 7, n), np.nan)
        self.encoders = np.zeros((2, n))
        self.accelerations = np.zeros((3, n))
        self.gyros = np.zeros((3, n))
        self.magnetic_fields = np.zeros((3, n))
        self.orientations = np.zeros(n)

    def _endpoints(self, poses: np.ndarray, distances: np.ndarray) -> np.ndarray:
        th = poses[2]
        c, s = np.cos(th), np.sin(th)
        m = DISTANCE_SENSORS_ORIENTATION
        sx = c * m[0][:, None] - s * m[1][:, None] + poses[0]
        sy = s * m[0][:, None] + c * m[1][:, None] + poses[1]
        ang = th + m[2][:, None]
        out = np.full((2, 7, self.n), np.nan)
        ok = distances >= 0
        out[0][ok] = (sx + distances * np.cos(ang))[ok]
        out[1][ok] = (sy + distances * np.sin(ang))[ok]
        return out

    def update(self, poses: np.ndarray, dxu: np.ndarray, dxu_previous: np.ndarray | None = None):
        """One step: ``poses`` (3, N) after the step, ``dxu`` (2, N) the saturated command."""
        n, d = self.n, self._draws
        if self.use_distance_sensors:
            self.distances = simulate_distance_sensors(
                poses, self.obstacles, robot_diameter=self.diameter, rng=self._rng
            )
            self.distance_endpoints = self._endpoints(poses, self.distances)
        wheels = np.vstack(
            (
                (2 * dxu[0] - self.L * dxu[1]) / (2 * self.r),
                (2 * dxu[0] + self.L * dxu[1]) / (2 * self.r),
            )
        )
        delta = wheels * self.dt * ENCODER_COUNTS_PER_REVOLUTION * MOTOR_GEAR_RATIO / (2 * np.pi)
        delta = delta + ENCODER_NOISE_STD * np.sqrt(np.maximum(np.abs(delta), 1.0)) * d.randn(2, n)
        self.encoders += np.round(delta)

        prev = dxu if dxu_previous is None else dxu_previous
        lin = (dxu[0] - prev[0]) / self.dt
        ang = (dxu[1] - prev[1]) / self.dt
        w = dxu[1]
        acc = np.zeros((3, n))
        acc[0] = lin - ang * IMU_ORIENTATION[1] - w * w * IMU_ORIENTATION[0]
        acc[1] = ang * IMU_ORIENTATION[0] - w * w * IMU_ORIENTATION[1]
        acc[2] = -_GRAVITY
        self.accelerations = acc + ACCELEROMETER_NOISE_STDS[:, None] * d.randn(3, n)
        gyro = np.zeros((3, n))
        gyro[2] = w
        self.gyros = gyro + GYRO_NOISE_STDS[:, None] * d.randn(3, n)
        th = poses[2]
        mag = np.vstack(
            (
                MAGNETOMETER_XY_AVG * np.cos(th),
                -MAGNETOMETER_XY_AVG * np.sin(th),
                np.full(n, MAGNETOMETER_Z_AVG),
            )
        )
        self.magnetic_fields = mag + MAGNETOMETER_NOISE_STDS[:, None] * d.randn(3, n)
        self.orientations = np.mod(th * (180.0 / np.pi) + ORIENTATION_NOISE_STD * d.randn(n), 360.0)

    def get_encoders(self) -> np.ndarray:
        """Accumulated counts (2, N) int32 (left, right) since construction."""
        return np.int32(self.encoders)
