"""The simulated Robotarium: the V1 ``Robotarium`` API (V2 names accepted) with optional extras.

``Robotarium(number_of_robots, show_figure, sim_in_real_time, initial_conditions)`` behaves like
the Robotarium's V1 simulator (robotarium-api.md §1): ``get_poses()`` then ``set_velocities()``
then ``step()`` each iteration, ``call_at_scripts_end()`` at the end.  With the default options a
run equals the reference simulator step for step while the commands stay within the wheel
limits.  Keyword-only options (all off by default) add pymunk contacts (``physics=True``),
circular obstacles, seeded noise and a choice between the Robotarium versions' saturation and
check rules.  Differences from the reference, where it has bugs, are listed in docs/harness.md.
"""

from __future__ import annotations

import time as _time
from typing import Any

import numpy as np

from formation.errors import (
    CallOrderError,
    ConfigError,
    HarnessError,
    RangeError,
    RobotIdError,
    ShapeError,
)
from formation.validation import as_array, check_choice, check_int, reject_unknown
from harness import sensors as _sensors
from harness.checks import CHECK_RULES, ErrorChecker
from harness.noise import NoiseModel
from harness.obstacles import CircleObstacle, MovingCircleObstacle
from robot_models import unicycle as _uni

__all__ = [
    "SATURATION_RULES",
    "ARobotarium",
    "KeywordOnlyError",
    "Robotarium",
    "RobotariumABC",
    "StepLimitReached",
]

#: ``"per_wheel"``: clip each wheel in ``step()`` (current master, default);
#: ``"v_omega"``: clamp |v| and |ω| in ``set_velocities()`` (the 2020 PyPI package).
SATURATION_RULES = ("per_wheel", "v_omega")

_V2_FLAGS = (
    "skip_initialization",
    "show_arena_boundaries",
    "show_robot_patches",
    "show_distance_endpoints",
    "show_distance_rays",
    "show_obstacles",
    "use_distance_sensors",
)

_DEFAULTS: dict[str, Any] = {
    "physics": False,
    "obstacles": (),
    "noise": None,
    "rng": None,
    "saturation": "per_wheel",
    "checks": "master",
    "substeps": 16,
    "walls": True,
    "robot_mass": 0.25,
    "max_acceleration": 40.0,
    "skip_initialization": False,
    "show_arena_boundaries": True,
    "show_robot_patches": True,
    "show_distance_endpoints": True,
    "show_distance_rays": False,
    "show_obstacles": True,
    "use_distance_sensors": False,
    # --as-rps rule sets (harness.utilities.versions): the reference being mirrored, whether V2's
    # start-up phase is skipped, and the barrier QPs' solver inside the start-up phase.
    "rps_version": None,
    "skip_startup": False,
    "rps_solver": "rps",
    "max_steps": None,
}

_NO_POSES = np.array([])
_NO_POSES.flags.writeable = False

# Options set by ``harness run`` (--physics, --noise, --seed) for every Robotarium the script
# builds, unless the script passes them itself; ``headless`` forces show_figure off.
_session: dict[str, Any] = {"options": {}, "headless": False}


def _grid_initial_conditions(
    n: int, rng: np.random.Generator | None, spacing=0.2, width=2.5, height=1.5
) -> np.ndarray:
    """V1's default start poses: N distinct cells of a grid, heading uniform in [−π, π).

    Grid of floor(w/s) × floor(h/s) cells anchored at (−w/2, −h/2), cell index offset by one (the
    reference's layout), as a (3, N) array [m, m, rad].  The draws come from ``rng``; without
    one, from numpy's global generator in the reference's order (cells, then headings), so a
    script that calls ``np.random.seed`` gets the poses rps would give it.
    """
    gen = np.random.random_sample.__self__ if rng is None else rng  # the global RandomState
    nx, ny = int(np.floor(width / spacing)), int(np.floor(height / spacing))
    cells = gen.choice(nx * ny, n, replace=False) + 1
    ix, iy = np.divmod(cells, ny)
    poses = np.empty((3, n))
    poses[0] = ix * spacing - width / 2
    poses[1] = iy * spacing - height / 2
    u = gen.random_sample(n) if rng is None else gen.random(n)
    poses[2] = u * 2 * np.pi - np.pi
    return poses


class StepLimitReached(HarnessError, RuntimeError):
    """``step()`` was called more than ``max_steps`` times (``harness run --max-steps``)."""


class KeywordOnlyError(HarnessError, TypeError):
    """Positional constructor arguments under the V2 rule set (V2's ``Robotarium(**kwargs)``)."""


_V1_POSITIONAL = ("number_of_robots", "show_figure", "sim_in_real_time", "initial_conditions")


def _rps_default_poses(rules, n: int) -> np.ndarray:
    """The reference's default target poses when the script gives none (global generators)."""
    if rules.initial_conditions == "grid":
        return _grid_initial_conditions(n, None)
    if rules.initial_conditions == "rejection":
        from harness.utilities.reference import v1_generate_initial_conditions_rejection

        return v1_generate_initial_conditions_rejection(n, spacing=0.2, width=2.5, height=1.5)
    from harness.utilities.misc import generate_random_poses

    return generate_random_poses(n, spacing=0.5, width=2.75, height=1.75)


def _rps_charger_poses(n: int) -> np.ndarray:
    """V2's start poses (charger slots), drawn with Python's global ``random`` as V2 does."""
    from harness.startup import charger_poses

    return charger_poses(n)


class RobotariumABC:
    """Shared state, constants and validation of the simulated Robotarium (V1 base class).

    The V1 constants are instance attributes (``r.time_step`` ...); the V2 upper-case names are
    class attributes (``Robotarium.TIME_STEP`` ...).
    """

    TIME_STEP = _uni.TIME_STEP
    #: V2 layout ``[x_min, x_max, y_min, y_max]`` [m].
    BOUNDARIES = (-1.6, 1.6, -1.0, 1.0)
    ROBOT_DIAMETER = _uni.ROBOT_DIAMETER
    WHEEL_RADIUS = _uni.WHEEL_RADIUS
    #: 0.105 m as in V1 and MATLAB (V2 says 0.11; see docs/harness.md).
    BASE_LENGTH = _uni.BASE_LENGTH
    MAX_LINEAR_VELOCITY = _uni.MAX_LINEAR_VELOCITY
    MAX_ANGULAR_VELOCITY = _uni.MAX_ANGULAR_VELOCITY
    MAX_WHEEL_VELOCITY = _uni.MAX_WHEEL_VELOCITY
    COLLISION_DIAMETER = _uni.COLLISION_DIAMETER
    COLLISION_OFFSET = _uni.COLLISION_OFFSET
    # V2 sensor constants (harness.sensors).
    CENTER_OFFSET = _sensors.CENTER_OFFSET
    DISTANCE_SENSOR_ERROR = _sensors.DISTANCE_SENSOR_ERROR
    DISTANCE_SENSOR_DROPOUT_PROB = _sensors.DISTANCE_SENSOR_DROPOUT_PROB
    DISTANCE_SENSOR_OUTLIER_PROB = _sensors.DISTANCE_SENSOR_OUTLIER_PROB
    DISTANCE_SENSOR_RANGE = _sensors.DISTANCE_SENSOR_RANGE
    DISTANCE_SENSORS_ORIENTATION = _sensors.DISTANCE_SENSORS_ORIENTATION
    ENCODER_COUNTS_PER_REVOLUTION = _sensors.ENCODER_COUNTS_PER_REVOLUTION
    MOTOR_GEAR_RATIO = _sensors.MOTOR_GEAR_RATIO
    IMU_ORIENTATION = _sensors.IMU_ORIENTATION
    ENCODER_NOISE_STD = _sensors.ENCODER_NOISE_STD
    ACCELEROMETER_NOISE_STDS = _sensors.ACCELEROMETER_NOISE_STDS
    GYRO_NOISE_STDS = _sensors.GYRO_NOISE_STDS
    MAGNETOMETER_NOISE_STDS = _sensors.MAGNETOMETER_NOISE_STDS
    MAGNETOMETER_Z_AVG = _sensors.MAGNETOMETER_Z_AVG
    MAGNETOMETER_XY_AVG = _sensors.MAGNETOMETER_XY_AVG
    ORIENTATION_NOISE_STD = _sensors.ORIENTATION_NOISE_STD

    def __init__(
        self,
        number_of_robots: int = -1,
        show_figure: bool | None = None,
        sim_in_real_time: bool = True,
        initial_conditions=_NO_POSES,
        **options: Any,
    ) -> None:
        reject_unknown("Robotarium", options, _DEFAULTS)
        opts = {**_DEFAULTS, **_session["options"], **options}
        version = opts["rps_version"]
        if version is not None:
            from harness.utilities.versions import rule_set

            self.rule_set = rule_set(version)
        else:
            self.rule_set = None
        self.rps_version = version
        v2 = version == "v2"
        if show_figure is None:  # V1's default is True, V2's False
            show_figure = not v2
        # The V1 constructor asserts these exact types (robotarium-api.md §1.2): accepting more
        # would let a script run here and fail its assertions on the testbed.
        if isinstance(number_of_robots, np.integer):
            raise RangeError(
                "number_of_robots must be a Python int (the Robotarium asserts "
                f"isinstance(number_of_robots, int)), got {type(number_of_robots).__name__} "
                f"{number_of_robots}; pass int(...)"
            )
        n = check_int("number_of_robots", number_of_robots, low=0, high=50)
        for name, value in (("show_figure", show_figure), ("sim_in_real_time", sim_in_real_time)):
            if not isinstance(value, bool):
                raise ConfigError(f"{name} must be a bool, got {value!r}")
        if not isinstance(initial_conditions, np.ndarray):
            raise ConfigError(
                "initial_conditions must be a numpy.ndarray (the Robotarium asserts it), got "
                f"{type(initial_conditions).__name__} {initial_conditions!r:.60}"
            )
        for name in (*_V2_FLAGS, "physics", "walls"):
            if not isinstance(opts[name], (bool, np.bool_)):
                raise ConfigError(f"{name} must be a bool, got {opts[name]!r}")
        if opts["use_distance_sensors"] and not v2:
            raise ConfigError(
                "use_distance_sensors=True needs the V2 rule set (harness run --as-rps "
                "--rps-version v2, or rps_version='v2'), got True"
            )

        self.number_of_robots = n
        self.show_figure = bool(show_figure)
        # A headless ``harness run`` does not pace the loop (nothing to watch).
        self.sim_in_real_time = bool(sim_in_real_time) and not _session["headless"]
        self.saturation = check_choice("saturation", opts["saturation"], SATURATION_RULES)
        self.checks = check_choice("checks", opts["checks"], CHECK_RULES)
        self.physics = bool(opts["physics"])

        rng = opts["rng"]
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise ConfigError(f"rng must be a numpy.random.Generator or None, got {rng!r}")
        noise = opts["noise"]
        if noise is True:
            noise = NoiseModel.default()
        elif isinstance(noise, dict):
            noise = NoiseModel.from_dict(noise)
        elif noise is not None and noise is not False and not isinstance(noise, NoiseModel):
            raise ConfigError(f"noise must be a NoiseModel, a dict, True or None, got {noise!r}")
        self.noise = noise or None
        if self.noise is not None and rng is None:
            raise ConfigError("rng: noise needs an injected numpy.random.Generator, got None")
        self._rng = rng

        obstacles = opts["obstacles"]
        self._segments = None
        if obstacles is None:
            obstacles = ()
        if isinstance(obstacles, np.ndarray) and v2:
            # V2: line segments (M, 2, 2) seen by the distance sensors (not collided with).
            self._segments = _sensors._segments(obstacles)
            obstacles = ()
        if isinstance(obstacles, np.ndarray):
            raise ConfigError(
                "obstacles must be CircleObstacle / MovingCircleObstacle objects; line-segment "
                f"obstacles (V2) are not supported, got an array of shape {obstacles.shape}"
            )
        obstacles = list(obstacles)
        for k, ob in enumerate(obstacles):
            if not isinstance(ob, (CircleObstacle, MovingCircleObstacle)):
                raise ConfigError(
                    f"obstacles[{k}] must be a CircleObstacle or MovingCircleObstacle, got {ob!r}"
                )
        self.obstacles = obstacles

        # V1 attributes and constants.
        self.boundaries = list(_uni.BOUNDARIES)
        self.time_step = _uni.TIME_STEP
        self.robot_diameter = _uni.ROBOT_DIAMETER
        self.wheel_radius = _uni.WHEEL_RADIUS
        self.base_length = _uni.BASE_LENGTH
        self.max_linear_velocity = _uni.MAX_LINEAR_VELOCITY
        self.max_angular_velocity = _uni.MAX_ANGULAR_VELOCITY
        self.max_wheel_velocity = _uni.MAX_WHEEL_VELOCITY
        self.robot_radius = _uni.ROBOT_RADIUS
        self.collision_offset = _uni.COLLISION_OFFSET
        self.collision_diameter = _uni.COLLISION_DIAMETER
        self.robot_length = 0.095
        self.robot_width = 0.09

        if version is not None:
            self.base_length = self.rule_set.base_length
            self.BASE_LENGTH = self.rule_set.base_length
        ic = as_array("initial_conditions", initial_conditions)
        start = None
        if ic.size > 0:
            ic = as_array("initial_conditions", ic, (3, n)).copy()
        elif version is None:
            ic = _grid_initial_conditions(n, rng)
        else:
            ic = _rps_default_poses(self.rule_set, n)
        if v2:
            start = _rps_charger_poses(n)
        self.initial_conditions = ic.copy()
        self._poses = ic if start is None else start
        self.initializing = False
        self._max_steps = opts["max_steps"]
        self.sensors = None
        if v2:
            self.sensors = _sensors.SensorSuite(
                n,
                use_distance_sensors=bool(opts["use_distance_sensors"]),
                obstacles=self._segments,
                rng=None,
                wheel_radius=self.wheel_radius,
                base_length=self.base_length,
                time_step=self.time_step,
                robot_diameter=self.robot_diameter,
            )
        self.velocities = np.zeros((2, n))
        self._all_ids = np.arange(n)  # set_velocities: the ids of "every robot, in order"
        self._iterations = 0

        self._checker = ErrorChecker(n, self.checks, self.boundaries)
        self._arena = None
        if self.physics:
            from harness.arena import Arena

            self._arena = Arena(
                self._poses,
                obstacles,
                substeps=opts["substeps"],
                robot_mass=opts["robot_mass"],
                max_acceleration=opts["max_acceleration"],
                walls=bool(opts["walls"]),
                boundaries=self.boundaries,
                time_step=self.time_step,
            )
        self._show = {
            k: bool(opts[k])
            for k in ("show_arena_boundaries", "show_robot_patches", "show_obstacles")
        }
        self._renderer = None
        if self.show_figure and not _session["headless"]:
            self._make_renderer(show=True)
        self._startup = None
        self._pending_startup = None
        if v2 and start is not None:
            if opts["skip_initialization"] or opts["skip_startup"]:
                self._poses = ic.copy()
            else:
                self._pending_startup = (ic.copy(), opts["rps_solver"])

    # --- figure ---------------------------------------------------------------------------

    def _make_renderer(self, show: bool):
        from harness.render import Renderer

        self._renderer = Renderer(
            self._poses,
            self.obstacle_states(),
            show=show,
            boundaries=self.boundaries,
            **self._show,
        )
        return self._renderer

    @property
    def figure(self):
        """The matplotlib figure (created headless on first access when no window is shown)."""
        return (self._renderer or self._make_renderer(show=False)).figure

    @property
    def axes(self):
        """The matplotlib axes scripts draw on (arena coordinates [m])."""
        return (self._renderer or self._make_renderer(show=False)).axes

    # V2 private handles that V2 examples use.
    _fig = figure
    _axes_handle = axes

    # --- state ----------------------------------------------------------------------------

    @property
    def poses(self) -> np.ndarray:
        """True poses (3, N) [m, m, rad] (a copy; no noise)."""
        return self._poses.copy()

    @property
    def time(self) -> float:
        """Simulated time since the start [s] (iterations × time_step)."""
        return self._iterations * self.time_step

    @property
    def iterations(self) -> int:
        """Number of completed ``step()`` calls."""
        return self._iterations

    @property
    def errors(self) -> dict[str, int]:
        """Error counts ``boundary``, ``collision``, ``actuator``, ``obstacle`` (as reported)."""
        return self._checker.counts()

    @property
    def checker(self) -> ErrorChecker:
        """The :class:`~harness.checks.ErrorChecker` with per-robot counts."""
        return self._checker

    def obstacle_states(self) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """Obstacles now: a list of ``(center (2,) [m], velocity (2,) [m/s], radius [m])``."""
        t = self.time
        return [ob.state(t) for ob in self.obstacles]

    def set_velocities(self, ids, velocities) -> None:
        """Store unicycle commands ``velocities`` (2, K) [m/s; rad/s] for robots ``ids`` (K,).

        Other robots keep their previous command.  With ``saturation="v_omega"`` |v| and |ω|
        are clamped here (the 2020 rule); the caller's array is never modified.
        """
        n = self.number_of_robots
        if not isinstance(velocities, np.ndarray):  # rps indexes and clamps it as an array
            raise ShapeError(
                "velocities must be a numpy.ndarray of shape (2, N) (the Robotarium uses it as "
                f"an array), got {type(velocities).__name__} {velocities!r:.60}"
            )
        vel = as_array("velocities", velocities, (2, None))
        if (
            type(ids) is np.ndarray
            and ids.shape == (n,)
            and ids.dtype.kind in "iu"
            and vel.shape[1] == n
            and bool((ids == self._all_ids).all())
        ):  # every robot in index order (the usual call): nothing else to check or scatter
            if self.saturation == "v_omega":
                vel = _uni.clamp_uni(vel, self.max_linear_velocity, self.max_angular_velocity)
            self.velocities = vel.copy()
            return
        idx = np.asarray(ids)
        if idx.ndim == 0:
            idx = idx.reshape(1)
        if idx.ndim != 1 or (idx.size and not np.issubdtype(idx.dtype, np.integer)):
            raise RobotIdError(f"ids must be a 1-D array of robot indices, got {ids!r}")
        if idx.size != vel.shape[1]:
            raise ShapeError(
                f"velocities must have one column per id: ids has {idx.size} entries, "
                f"velocities has shape {vel.shape}"
            )
        bad = (idx < 0) | (idx >= n)
        if np.any(bad):
            raise RobotIdError(
                f"ids must lie in [0, {n - 1}], got {int(idx[np.argmax(bad)])} "
                f"in ids={idx.tolist()}"
            )
        if np.unique(idx).size != idx.size:
            raise RobotIdError(f"ids must not repeat, got ids={idx.tolist()}")
        if self.saturation == "v_omega":
            vel = _uni.clamp_uni(vel, self.max_linear_velocity, self.max_angular_velocity)
        new = self.velocities.copy()
        new[:, idx] = vel
        self.velocities = new

    def get_poses(self) -> np.ndarray:  # pragma: no cover - overridden
        raise NotImplementedError

    def step(self) -> None:  # pragma: no cover - overridden
        raise NotImplementedError


class Robotarium(RobotariumABC):
    """The simulated Robotarium (V1 API).

    Parameters
    ----------
    number_of_robots : int
        N in 0..50.
    show_figure : bool or None
        Open a window drawing the arena (``harness run`` without ``--show`` turns it off).
        None (the default): True, as V1; False under the V2 rule set, as V2.
    sim_in_real_time : bool
        Throttle ``step()`` to one step per 0.033 s of wall time.
    initial_conditions : (3, N) array, optional
        Start poses [m, m, rad] (copied); empty: random grid poses like V1.

    Other Parameters
    ----------------
    physics : bool
        Run a pymunk space with robot, wall and obstacle contacts (:mod:`harness.arena`).
    obstacles : sequence of CircleObstacle / MovingCircleObstacle
        Checked every step (robot–obstacle contacts are counted), drawn, and physical with
        ``physics=True``.
    noise : NoiseModel | dict | True | None
        Pose-measurement and wheel-speed noise (needs ``rng``).
    rng : numpy.random.Generator
        The source of every random draw (initial poses, noise).
    saturation : {"per_wheel", "v_omega"}
        Current master's per-wheel clip in ``step()`` (default) or the 2020 package's clamp of
        v and ω in ``set_velocities()``.
    checks : {"master", "2020"}
        Collision geometry and counting rules (:mod:`harness.checks`).
    substeps, walls, robot_mass, max_acceleration
        Physics settings (:class:`harness.arena.Arena`).
    skip_initialization, show_arena_boundaries, show_robot_patches, show_distance_endpoints, \
show_distance_rays, show_obstacles, use_distance_sensors
        V2 construction keys.  Under the V2 rule set (``rps_version="v2"``) the robots start
        on V2's charger slots and drive to ``initial_conditions`` with V2's start-up phase
        (:mod:`harness.startup`) unless ``skip_initialization`` (or ``skip_startup``) is set,
        and the sensors are simulated (:mod:`harness.sensors`); otherwise the keys are accepted
        and the robots start at their initial conditions, as V2 with
        ``skip_initialization=True``.
    rps_version : {"0.0.0", "v1-master", "v2"} or None
        The reference rule set mirrored (:mod:`harness.utilities.versions`).  Under ``"v2"``
        the constructor takes keyword arguments only, as V2's ``Robotarium(**kwargs)``:
        positional arguments raise :class:`KeywordOnlyError` (a ``TypeError``).
    """

    def __new__(cls, *args: Any, **options: Any):
        # V2's constructor is ``Robotarium(**kwargs)``: a positional argument is a TypeError
        # there, so under the V2 rule set (``rps_version="v2"``, or ``harness run --as-rps`` with
        # it) it is one here too.  The V1 rule sets and the harness's own mode stay positional.
        if args:
            version = options.get("rps_version", _session["options"].get("rps_version"))
            if version == "v2":
                given = ", ".join(
                    f"{name}={value!r:.40}" for name, value in zip(_V1_POSITIONAL, args)
                )
                raise KeywordOnlyError(
                    f"Robotarium() takes keyword arguments only under the V2 rule set (V2's "
                    f"constructor is Robotarium(**kwargs)), got {len(args)} positional "
                    f"argument(s) ({given}); pass them by name, e.g. "
                    "Robotarium(number_of_robots=N, show_figure=False, initial_conditions=ic)"
                )
        return super().__new__(cls)

    def __init__(
        self,
        number_of_robots: int = -1,
        show_figure: bool | None = None,
        sim_in_real_time: bool = True,
        initial_conditions=_NO_POSES,
        **options: Any,
    ) -> None:
        super().__init__(
            number_of_robots, show_figure, sim_in_real_time, initial_conditions, **options
        )
        self.previous_render_time = _time.time()
        self._called_step_already = True
        self._checked_poses_already = False
        if self._pending_startup is not None:
            target, solver = self._pending_startup
            self._pending_startup = None
            self.initialize(target, solver=solver)

    def initialize(self, initial_conditions, *, solver: str = "rps") -> None:
        """V2: drive the robots to ``initial_conditions`` (3, N) with V2's start-up rules.

        The steps count as iterations (V2's ``debug()`` duration includes them) but the error
        checks are off while ``initializing`` is True; the waypoint draws use NumPy's global
        generator, as V2 (``harness run --seed`` seeds it).  See :mod:`harness.startup`.
        """
        from harness.startup import drive_to_initial_conditions

        target = as_array("initial_conditions", initial_conditions, (3, self.number_of_robots))
        print(f"Initializing {self.number_of_robots} robots to initial conditions...")
        self.initializing = True
        try:
            self._startup = drive_to_initial_conditions(self, target, rng=None, solver=solver)
        finally:
            self.initializing = False
        print("At initial conditions... Starting Experiment")

    @property
    def startup_steps(self) -> int:
        """Steps the V2 start-up phase took (0 when it was skipped or not V2)."""
        return 0 if self._startup is None else self._startup.steps

    def get_poses(self) -> np.ndarray:
        """Poses (3, N) ``[x; y; θ]`` [m, m, rad] (a copy; measured, i.e. noisy, with noise on;
        under the V1 rule sets the live array, as V1 returns it).

        Raises
        ------
        CallOrderError
            If called twice without ``step()`` in between.
        """
        if self._checked_poses_already:
            raise CallOrderError(
                "get_poses() can only be called once per step(): call step() before calling "
                f"get_poses() again (iteration {self._iterations})"
            )
        self._called_step_already = False
        self._checked_poses_already = True
        if self.noise is not None:
            return self.noise.measure(self._poses, self._rng)
        if self.rps_version in ("0.0.0", "v1-master"):
            # V1 returns its own pose array, which step() then updates in place: a script that
            # keeps the array sees the new poses (loops testing it end one step earlier).
            return self._poses
        return self._poses.copy()

    def step(self) -> None:
        """Check, saturate and integrate one time step of 0.033 s.

        Order (current master): the checks run on the current poses and the stored command,
        the iteration counter increments, the wheels are thresholded, the unicycles move
        (forward Euler, or the pymunk space with ``physics=True``) and θ is wrapped.

        Raises
        ------
        CallOrderError
            If ``get_poses()`` was not called since the previous ``step()``.
        """
        if self._called_step_already:
            raise CallOrderError(
                "step() needs get_poses() first: call get_poses() once before every step() "
                f"(iteration {self._iterations})"
            )
        self._called_step_already = True
        self._checked_poses_already = False
        if self._max_steps is not None and self._iterations >= self._max_steps:
            raise StepLimitReached(
                f"step(): the run reached max_steps={self._max_steps} steps "
                f"({self._max_steps * self.time_step:.1f} s simulated); stopped"
            )

        t = self.time
        obstacles = [ob.state(t) for ob in self.obstacles] if self.obstacles else None
        dxu = self.velocities  # private: set_velocities stores a fresh array
        wheels = _uni.uni_to_wheels(dxu, self.wheel_radius, self.base_length)
        over = np.abs(wheels) > self.max_wheel_velocity
        # cos θ and sin θ of the current headings: the collision check's offset centres and the
        # Euler step use the same values, computed once
        theta = self._poses[2]
        trig = (np.cos(theta), np.sin(theta))
        if self.initializing:  # V2: no checks during the start-up phase, but it counts
            self._checker.iterations += 1
        else:
            self._checker.check(
                self._poses, dxu, obstacles, self.max_wheel_velocity, wheels_over=over, trig=trig
            )
        self._iterations += 1

        if self.saturation == "per_wheel" and over.any():
            dxu = _uni.threshold_wheels(
                dxu, self.max_wheel_velocity, self.wheel_radius, self.base_length, wheels=wheels
            )
            if self.rps_version is not None:  # rps stores the thresholded command
                self.velocities = dxu.copy()
        if self.noise is not None and self.noise.wheel_std > 0:
            wheels = _uni.uni_to_wheels(dxu, self.wheel_radius, self.base_length)
            wheels = self.noise.actuate(wheels, self.max_wheel_velocity, self._rng)
            dxu = _uni.wheels_to_uni(wheels, self.wheel_radius, self.base_length)

        if self._arena is not None:
            new_poses = self._arena.step(dxu, self._poses, t)
        else:
            new_poses = _uni.integrate_unicycle(self._poses, dxu, self.time_step, trig=trig)
        if self.rps_version in ("0.0.0", "v1-master"):
            self._poses[...] = new_poses  # in place, as V1 (see get_poses)
        else:
            self._poses = new_poses
        if self.sensors is not None:
            self.sensors.update(self._poses, dxu)

        if self.sim_in_real_time:
            now = _time.time()
            wait = self.time_step - (now - self.previous_render_time)
            if wait > 0:
                _time.sleep(wait)
                now = _time.time()
            self.previous_render_time = now
        if self._renderer is not None:
            self._renderer.update(self._poses, self.obstacle_states() if self.obstacles else ())

    def draw_sheet(self, nodes, triangles) -> None:
        """Overlay a sheet mesh: nodes (3, M) [m] (drawn as their xy projection), triangles (T, 3).

        A no-op (no validation, no copy) when no figure exists.
        """
        if self._renderer is None:
            return
        nodes = as_array("nodes", nodes, (3, None))
        tri = np.asarray(triangles)
        if tri.ndim != 2 or tri.shape[1] != 3 or not np.issubdtype(tri.dtype, np.integer):
            raise ShapeError(f"triangles must be an integer array of shape (T, 3), got {tri.shape}")
        if tri.size and (tri.min() < 0 or tri.max() >= nodes.shape[1]):
            raise RobotIdError(
                f"triangles must index nodes 0..{nodes.shape[1] - 1}, got values in "
                f"[{tri.min()}, {tri.max()}]"
            )
        self._renderer.draw_sheet(nodes, tri)

    # --- V2 sensors ---------------------------------------------------------------------------

    def _sensor(self, name: str):
        if self.sensors is None:
            raise ConfigError(
                f"{name}() is a V2 sensor: it needs the V2 rule set (harness run --as-rps "
                "--rps-version v2, or rps_version='v2')"
            )
        return self.sensors

    def get_distances(self) -> np.ndarray:
        """V2: distance readings (7, N) [m]; −1 no detection or drop-out, NaN before a step."""
        return self._sensor("get_distances").distances.copy()

    def get_distance_endpoints(self) -> np.ndarray:
        """V2: world coordinates (2, 7, N) [m] of each detection (NaN where none)."""
        s = self._sensor("get_distance_endpoints")
        if not s.use_distance_sensors:
            raise ConfigError("get_distance_endpoints() needs use_distance_sensors=True")
        return s.distance_endpoints.copy()

    def get_accelerations(self) -> np.ndarray:
        """V2: accelerometer (3, N) [m/s²] (gravity −9.81 on z)."""
        return self._sensor("get_accelerations").accelerations.copy()

    def get_orientations(self) -> np.ndarray:
        """V2: fused orientation (N,) [deg] in [0, 360)."""
        return self._sensor("get_orientations").orientations.copy()

    def get_magnetic_fields(self) -> np.ndarray:
        """V2: magnetometer (3, N) [µT]."""
        return self._sensor("get_magnetic_fields").magnetic_fields.copy()

    def get_gyros(self) -> np.ndarray:
        """V2: gyroscope (3, N) [rad/s]."""
        return self._sensor("get_gyros").gyros.copy()

    def get_encoders(self) -> np.ndarray:
        """V2: wheel encoder counts (2, N) int32 (left, right) since construction."""
        return self._sensor("get_encoders").get_encoders()

    def robot_colormap(self):
        """V2: matplotlib's ``tab20`` colormap (robot i has colour i % 20)."""
        import matplotlib.pyplot as plt

        return plt.get_cmap("tab20")

    def call_at_scripts_end(self) -> None:
        """Print the V1 end-of-run report: estimated duration and the error counts.

        The experiment runner sets ``safety_fallbacks`` (control cycles where a safety filter's
        fallback acted); a plain script never does and gets the Robotarium's text unchanged.
        """
        fallbacks = getattr(self, "safety_fallbacks", 0)
        print(self._checker.report(self.time_step, fallbacks=fallbacks))

    def debug(self) -> None:
        """Print the V2 end-of-run report (duration, hard errors vs actuator warnings)."""
        print(self._checker.debug_report(self.time_step))


#: V2 name of the base class.
ARobotarium = RobotariumABC
