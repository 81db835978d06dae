"""The V2 Robotarium's start-up phase: robots drive from the chargers to the initial conditions.

The live testbed (rps V2, b23069e) runs this phase before every experiment: its verifier always
does, and experiments whose initial conditions cannot be reached consistently are likely to be
rejected.  :func:`drive_to_initial_conditions` implements V2's rules on any plant with the
``get_poses / set_velocities / step`` API (the harness's V2 ``Robotarium`` uses it);
:func:`simulate_startup` runs them on a bare unicycle model, seeded, and returns the duration.

V2's rules (``Robotarium.initialize``):

* controller: V2 ``create_pose_controller_hybrid(angular_velocity_limit=π/3,
  position_epsilon=0.03, position_error=0.05, rotation_error=0.1)`` (its approach state is kept
  between calls and reset whenever the controller is called with a different robot count);
* safety: V2 ``create_uni_barrier_certificate()`` on all robots (cvxopt with rps's settings);
* done when V2 ``create_at_pose(0.05, 0.2)`` holds for every robot on the poses read at the
  start of the last iteration (the loop tests the poses before its last step);
* deadlock breaker, per robot considered (see below): a robot that has moved < 0.1 m from its
  reference pose for more than 150 steps gets a random waypoint (x, y each uniform between
  ±0.25 m around it, clamped to the arena, heading uniform in [−π, π)) and drives to it with the
  same controller until it has moved > 0.1 m (or another 150 steps pass: a new waypoint).  The
  reference pose and timer are refreshed while the robot moves > 0.1 m from it, or when its
  command to the goal is small (‖dxu‖ ≤ 0.1).  The first waypoints come from
  ``generate_random_poses(N, spacing=0.4, width=2.75, height=1.75)``.
* Which robots are considered: V2 computes them as the indices *not in* the values of the
  boolean at-pose mask, i.e. it tests ``np.isin(arange(N), mask)``: indices 0 and/or 1 (the
  values False/True) are dropped, whatever the robots' state.  This is mirrored.

Start poses (:func:`simulate_startup`): V2's charger slots, ``generate_initial_poses(N,
width=3.2 − 0.11, height=2 − 0.11)`` (22 slots, ``random.sample``).  Steps use V2's plant: the
wheel speeds clipped to ±12.5 rad/s with V2's BASE_LENGTH = 0.11 m, then a forward-Euler step
of 0.033 s, then V2's sensor simulation (encoders and IMU, and the distance sensors when
enabled), whose noise is drawn from the same generator as the waypoints: V2 draws both from
NumPy's global state, so the waypoints a seed gives depend on the sensor draws made before
them.  Durations are steps × 0.033 s, as V2's ``debug()`` counts them.

With the same seeds (``random.seed(s)`` and ``np.random.seed(s)`` before V2's constructor,
``seed=s`` here) and ``solver="rps"``, :func:`startup_phase` takes the same number of steps as
V2's ``initialize`` and ends on the same poses (agreement ~1e-12 m, the QP's round-off).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import numpy as np

from formation.errors import ConfigError, RangeError
from formation.validation import as_array
from robot_models import unicycle as _uni

__all__ = [
    "STARTUP_RULES",
    "StartupResult",
    "charger_poses",
    "drive_to_initial_conditions",
    "simulate_startup",
]

#: V2's start-up constants.
STARTUP_RULES = {
    "angular_velocity_limit": np.pi / 3.0,
    "position_epsilon": 0.03,
    "position_error": 0.05,
    "rotation_error": 0.1,
    "at_pose_position_error": 0.05,
    "at_pose_rotation_error": 0.2,
    "deadlock_steps": 5 * 30,
    "deadlock_epsilon": 0.1,
    "waypoint_reach": 0.25,
    "small_command": 0.1,
}

_V2_BOUNDARIES = (-1.6, 1.6, -1.0, 1.0)
_V2_BASE_LENGTH = 0.11
_V2_DIAMETER = 0.11


@dataclass(frozen=True)
class StartupResult:
    """Outcome of a start-up phase.

    Attributes
    ----------
    steps : int
        ``step()`` calls made (the one before the loop included).
    reached : bool
        Whether every robot reached its initial condition (False: ``max_steps`` hit).
    duration : float
        ``steps × 0.033`` [s] (``math.inf`` when not reached).
    poses : (3, N) array
        Poses at the end [m, m, rad].
    waypoints : int
        Deadlock-breaker waypoints drawn (each one takes three draws from the generator).
    """

    steps: int
    reached: bool
    duration: float
    poses: np.ndarray
    waypoints: int = 0


def charger_poses(n: int, rng: random.Random | None = None) -> np.ndarray:
    """V2's start poses: ``n`` of the 22 charger slots picked by ``random.sample``.

    ``rng`` is a :class:`random.Random`; without one, Python's global generator (as V2).
    Returns (3, n) [m, m, rad].
    """
    from harness.utilities.reference import v2_generate_initial_poses

    w = _V2_BOUNDARIES[1] - _V2_BOUNDARIES[0] - _V2_DIAMETER
    h = _V2_BOUNDARIES[3] - _V2_BOUNDARIES[2] - _V2_DIAMETER
    return v2_generate_initial_poses(n, width=w, height=h, rng=rng)


def _draw_waypoint(source, x: np.ndarray, reach: float, bounds) -> np.ndarray:
    # numpy's uniform(low, high) with low > high draws from (high, low]; V2 passes them so.
    return np.array(
        [
            source.uniform(low=min(x[0] + reach, bounds[1]), high=max(x[0] - reach, bounds[0])),
            source.uniform(low=min(x[1] + reach, bounds[3]), high=max(x[1] - reach, bounds[2])),
            source.uniform(low=-np.pi, high=np.pi),
        ]
    )


def drive_to_initial_conditions(
    plant,
    initial_conditions,
    *,
    rng=None,
    solver: str = "rps",
    max_steps: int | None = None,
    bounds=_V2_BOUNDARIES,
) -> StartupResult:
    """Drive ``plant``'s robots to ``initial_conditions`` (3, N) with V2's start-up rules.

    Parameters
    ----------
    plant
        Object with ``get_poses() -> (3, N)``, ``set_velocities(ids, (2, N))``, ``step()``.
    initial_conditions : (3, N) array
        Target poses [m, m, rad].
    rng : numpy.random.RandomState | numpy.random.Generator | None
        Source of the waypoint draws; None: NumPy's global generator (as V2).
    solver : {"rps", "harness"}
        ``"rps"``: V2's own QP (cvxopt with rps's settings); ``"harness"``: the harness's V2
        certificate (piqp).
    max_steps : int or None
        Stop (``reached=False``) after this many steps; None: no limit (as V2).
    """
    from harness.utilities import barrier_certificates as _bc
    from harness.utilities import controllers as _c
    from harness.utilities import misc as _m
    from harness.utilities import reference as _ref

    ic = np.asarray(initial_conditions, dtype=float)
    if ic.ndim != 2 or ic.shape[0] != 3:
        raise ConfigError(f"initial_conditions must have shape (3, N), got {ic.shape}")
    n = ic.shape[1]
    if solver not in ("rps", "harness"):
        raise ConfigError(f"solver must be 'rps' or 'harness', got {solver!r}")
    if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
        raise RangeError(f"max_steps must be a positive int or None, got {max_steps!r}")
    rules = STARTUP_RULES
    barrier = _ref.v2_uni_barrier() if solver == "rps" else _bc.create_uni_barrier_certificate()
    controller = _c.create_pose_controller_hybrid(
        angular_velocity_limit=rules["angular_velocity_limit"],
        position_epsilon=rules["position_epsilon"],
        position_error=rules["position_error"],
        rotation_error=rules["rotation_error"],
    )
    at_pose = _m.create_at_pose(rules["at_pose_position_error"], rules["at_pose_rotation_error"])
    source = np.random.mtrand._rand if rng is None else rng
    dl_steps, dl_eps = rules["deadlock_steps"], rules["deadlock_epsilon"]
    reach, small = rules["waypoint_reach"], rules["small_command"]

    x = plant.get_poses()
    step = 0
    timers = np.zeros(n, dtype=np.int64)
    last = x.copy()
    waypointing = np.zeros(n, dtype=bool)
    waypoints = _m.generate_random_poses(n, spacing=0.4, width=2.75, height=1.75, rng=source)
    steps = 1
    drawn = 0
    plant.step()
    ids = np.arange(n)
    while not at_pose(x, ic)[0]:
        if max_steps is not None and steps >= max_steps:
            return StartupResult(steps, False, math.inf, _final_poses(plant, x), drawn)
        x = plant.get_poses()
        dxu = controller(x, ic)
        done = at_pose(x, ic)[1]
        # V2: np.isin(arange(N), done) compares indices with the mask's values (0/1).
        considered = ids[~np.isin(ids, done)]
        for i in considered:
            moved = float(np.linalg.norm(last[:2, i] - x[:2, i]))
            if waypointing[i]:
                dxu[:, i] = controller(x[:, i : i + 1], waypoints[:, i : i + 1])[:, 0]
                if moved > dl_eps:
                    waypointing[i] = False
                elif step - timers[i] > dl_steps:
                    waypoints[:, i] = _draw_waypoint(source, x[:, i], reach, bounds)
                    timers[i] = step
                    drawn += 1
            elif step - timers[i] > dl_steps and moved < dl_eps:
                waypointing[i] = True
                waypoints[:, i] = _draw_waypoint(source, x[:, i], reach, bounds)
                timers[i] = step
                drawn += 1
            elif (
                moved > dl_eps
                or np.linalg.norm(controller(x[:, i : i + 1], ic[:, i : i + 1])[:, 0]) <= small
            ):
                timers[i] = step
                last[:, i] = x[:, i]
        step += 1
        plant.set_velocities(ids, barrier(dxu, x))
        plant.step()
        steps += 1
    return StartupResult(steps, True, steps * _uni.TIME_STEP, _final_poses(plant, x), drawn)


def _final_poses(plant, last_read: np.ndarray) -> np.ndarray:
    # A plant's ``poses`` attribute/property, which (unlike get_poses) does not arm step().
    poses = getattr(plant, "poses", None)
    return np.array(last_read if poses is None else poses, dtype=float)


class _Plant:
    """V2's unicycle plant without checks (per-wheel clip with L = 0.11 m), with its sensors.

    V2's ``step()`` simulates the encoders and the IMU on every step, the start-up steps
    included, drawing ``12 N`` normal variates from NumPy's global generator (and the distance
    sensors' draws when they are enabled) after the pose update.  The deadlock breaker's
    waypoints come from the same generator, so a start-up that draws a waypoint only matches
    V2's when the plant consumes the same draws in between: ``rng`` is shared with the
    waypoint draws, as V2 shares the global state.
    """

    def __init__(
        self, poses: np.ndarray, rng, *, use_distance_sensors: bool = False, obstacles=None
    ) -> None:
        from harness.sensors import SensorSuite

        self.poses = poses.copy()
        self.dxu = np.zeros((2, poses.shape[1]))
        self.sensors = SensorSuite(
            poses.shape[1],
            use_distance_sensors=use_distance_sensors,
            obstacles=obstacles,
            rng=rng,
            base_length=_V2_BASE_LENGTH,
        )

    def get_poses(self) -> np.ndarray:
        return self.poses.copy()

    def set_velocities(self, ids, dxu) -> None:
        self.dxu[:, ids] = dxu

    def step(self) -> None:
        dxu = _uni.threshold_wheels(
            self.dxu, _uni.MAX_WHEEL_VELOCITY, _uni.WHEEL_RADIUS, _V2_BASE_LENGTH
        )
        self.dxu = dxu
        self.poses = _uni.integrate_unicycle(self.poses, dxu, _uni.TIME_STEP)
        self.sensors.update(self.poses, dxu)


def simulate_startup(
    initial_conditions,
    *,
    seed: int | None,
    start_poses=None,
    solver: str = "rps",
    max_time: float = 600.0,
    use_distance_sensors: bool = False,
    obstacles=None,
) -> float:
    """Duration [s] of V2's start-up phase to ``initial_conditions`` (3, N), seeded.

    Parameters
    ----------
    initial_conditions : (3, N) array
        The experiment's start poses [m, m, rad], N in 1..22.
    seed : int or None
        Seeds the charger-slot choice (``random.Random(seed)``) and the waypoint draws
        (``numpy.random.RandomState(seed)``); the same seed gives the same duration.
    start_poses : (3, N) array, optional
        Where the robots start (default: V2's charger slots, chosen with the seed).
    solver : {"rps", "harness"}
        See :func:`drive_to_initial_conditions`.
    max_time : float
        Give up after this simulated time [s] and return ``math.inf``.
    use_distance_sensors : bool
        As V2's constructor key: with it, every start-up step also draws the distance
        sensors' noise (which moves the waypoint draws along NumPy's stream, as in V2).
    obstacles : (M, 2, 2) array or None
        Line segments the distance sensors see (V2's ``obstacles``; the start-up's barrier
        does not avoid them, as in V2).

    Returns
    -------
    float
        steps × 0.033 s, or ``math.inf`` if the robots did not all arrive within ``max_time``.
    """
    return startup_phase(
        initial_conditions,
        seed=seed,
        start_poses=start_poses,
        solver=solver,
        max_time=max_time,
        use_distance_sensors=use_distance_sensors,
        obstacles=obstacles,
    ).duration


def startup_phase(
    initial_conditions,
    *,
    seed: int | None,
    start_poses=None,
    solver: str = "rps",
    max_time: float = 600.0,
    use_distance_sensors: bool = False,
    obstacles=None,
) -> StartupResult:
    """:func:`simulate_startup` with the whole :class:`StartupResult`."""
    ic = np.asarray(initial_conditions, dtype=float)
    if ic.ndim != 2 or ic.shape[0] != 3 or not 1 <= ic.shape[1] <= 22:
        raise ConfigError(
            f"initial_conditions must have shape (3, N) with N in 1..22 (V2 has 22 charger "
            f"slots), got shape {ic.shape}"
        )
    if not np.all(np.isfinite(ic)):
        raise RangeError("initial_conditions must be finite")
    if not (isinstance(max_time, (int, float)) and max_time > 0):
        raise RangeError(f"max_time must be a positive number of seconds, got {max_time!r}")
    if seed is not None and not isinstance(seed, (int, np.integer)):
        raise ConfigError(f"seed must be an int or None, got {seed!r}")
    if not isinstance(use_distance_sensors, bool):
        raise ConfigError(f"use_distance_sensors must be a bool, got {use_distance_sensors!r}")
    n = ic.shape[1]
    if start_poses is None:
        start = charger_poses(n, random.Random(seed))
    else:
        start = as_array("start_poses", start_poses, (3, n)).copy()
    rng = np.random.RandomState(seed)
    plant = _Plant(start, rng, use_distance_sensors=use_distance_sensors, obstacles=obstacles)
    return drive_to_initial_conditions(
        plant,
        ic,
        rng=rng,
        solver=solver,
        max_steps=max(1, math.ceil(max_time / _uni.TIME_STEP)),
    )
