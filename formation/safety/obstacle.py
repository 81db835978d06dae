"""Circular obstacles and the robot–obstacle collision CBF (method-notes §A.2, §A.5)."""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation.errors import RangeError, ShapeError
from formation.safety._braking import pair_hdot
from formation.safety._pairs import PairBarrier, PairSpec
from formation.safety.problem import KINDS
from formation.validation import as_array, check_scalar

__all__ = ["Obstacle", "ObstacleBarrier", "ObstacleSet", "obstacle_set"]


@dataclass(frozen=True, init=False)
class Obstacle:
    """A circular obstacle: the circumscribed circle of the real one (method-notes §A.5).

    Parameters
    ----------
    center : (2,) measured centre [m].
    velocity : (2,) measured velocity [m/s] (zeros for a static obstacle); its acceleration is
        taken as zero ([22]).
    radius : circumscribed radius [m], > 0.
    accel_max : declared bound on the obstacle's acceleration [m/s²] (default 0: constant
        velocity, as in [22]).  The filter reserves it out of the robots' braking authority in
        this obstacle's rows; an obstacle that accelerates harder voids the guarantee.

    An obstacle with zero velocity and zero ``accel_max`` is *static*: the default filter form
    treats it with the stopping-ball barrier of :mod:`formation.safety.backup`.
    """

    center: np.ndarray
    velocity: np.ndarray
    radius: float
    accel_max: float

    def __init__(
        self,
        center: Any,
        velocity: Any = (0.0, 0.0),
        radius: Any = None,
        accel_max: Any = 0.0,
    ) -> None:
        if radius is None:
            raise RangeError("Obstacle radius must be given (a positive number in m), got None")
        if "center" in self.__dict__:
            raise AttributeError("an Obstacle cannot be changed; make a new one")
        # immutable copies: the caller's arrays stay theirs, and an Obstacle never changes
        # (the filter reuses the ObstacleSet of a repeated list of the same Obstacle objects)
        c = _frozen(as_array("Obstacle center", center, (2,)))
        v = _frozen(as_array("Obstacle velocity", velocity, (2,)))
        r = check_scalar("Obstacle radius", radius, low=0.0, low_open=True)
        a = check_scalar("Obstacle accel_max", accel_max, low=0.0)
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "velocity", v)
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "accel_max", a)

    @property
    def static(self) -> bool:
        """No velocity and no declared acceleration."""
        return self.accel_max == 0.0 and not np.any(self.velocity)

    def __reduce__(self):
        # copies and pickles go through the constructor: their arrays are immutable again
        return (Obstacle, (self.center, self.velocity, self.radius, self.accel_max))


@dataclass(frozen=True)
class ObstacleSet:
    """M circular obstacles as arrays, validated once: pass the same set to every
    :meth:`~formation.safety.SafetyFilter.filter` call instead of building :class:`Obstacle`
    objects each cycle (the filter accepts either).

    Parameters
    ----------
    centers : (2, M) measured centres [m].
    velocities : (2, M) measured velocities [m/s] (default zeros: static obstacles).
    radii : (M,) circumscribed radii [m], > 0.
    accels : (M,) declared acceleration bounds [m/s²], ≥ 0 (None: all zero, as in [22]).

    The arrays are copied onto immutable buffers (read-only for good).  For obstacles that
    move, :meth:`moved` returns the set at new centres (and velocities) with the same radii and
    bounds, validating only the new arrays; the filter checks the radii against explicit
    margins once per radii array and margin values.
    An obstacle with zero velocity and zero bound is *static* (:attr:`static`).

    Example: ``obs = ObstacleSet([[0.0, 0.5], [0.0, 0.2]], radii=[0.16, 0.1])`` then
    ``f.filter(P, V, U, obs)`` each cycle, or ``obs = obs.moved(c, v)`` for moving ones.
    """

    centers: np.ndarray
    velocities: np.ndarray | None = None
    radii: np.ndarray | None = None
    accels: np.ndarray | None = None

    #: the Obstacle objects the set was built from by :func:`obstacle_set` (else None)
    _items = None

    def __post_init__(self) -> None:
        c = _frozen(as_array("ObstacleSet centers", self.centers, (2, None)))
        M = c.shape[1]
        if self.radii is None:
            raise RangeError(
                "ObstacleSet radii must be given ((M,) positive numbers in m), got None"
            )
        r = _frozen(as_array("ObstacleSet radii", self.radii, (M,)))
        if r.size and np.any(r <= 0.0):
            k = int(np.flatnonzero(r <= 0.0)[0])
            raise RangeError(f"ObstacleSet radii must be > 0 m, got {r[k]} at index {k}")
        v = (
            _frozen(np.zeros((2, M)))
            if self.velocities is None
            else _frozen(as_array("ObstacleSet velocities", self.velocities, (2, M)))
        )
        acc = None
        if self.accels is not None:
            acc = _frozen(as_array("ObstacleSet accels", self.accels, (M,)))
            if acc.size and np.any(acc < 0.0):
                k = int(np.flatnonzero(acc < 0.0)[0])
                raise RangeError(f"ObstacleSet accels must be >= 0 m/s², got {acc[k]} at index {k}")
        object.__setattr__(self, "centers", c)
        object.__setattr__(self, "velocities", v)
        object.__setattr__(self, "radii", r)
        object.__setattr__(self, "accels", acc)

    @classmethod
    def _trusted(cls, centers, velocities, radii, accels) -> ObstacleSet:
        """A set from arrays already validated (read-only), without checking them again."""
        obj = object.__new__(cls)
        for name, value in (
            ("centers", centers),
            ("velocities", velocities),
            ("radii", radii),
            ("accels", accels),
        ):
            object.__setattr__(obj, name, value)
        return obj

    def __reduce__(self):
        # copies and pickles are validated and frozen again (and never reused for a list)
        return (ObstacleSet, (self.centers, self.velocities, self.radii, self.accels))

    def moved(self, centers: Any, velocities: Any = None) -> ObstacleSet:
        """The same obstacles (radii, bounds) at ``centers`` (2, M) [m] with ``velocities``
        (2, M) [m/s] (default: unchanged)."""
        M = self.size
        c = _frozen(as_array("ObstacleSet centers", centers, (2, M)))
        v = (
            self.velocities
            if velocities is None
            else _frozen(as_array("ObstacleSet velocities", velocities, (2, M)))
        )
        return ObstacleSet._trusted(c, v, self.radii, self.accels)

    @functools.cached_property
    def accel(self) -> np.ndarray:
        """(M,) declared acceleration bounds [m/s²] (read-only; computed once per set)."""
        return _frozen(np.zeros(self.size)) if self.accels is None else self.accels

    @functools.cached_property
    def static(self) -> np.ndarray:
        """(M,) bool: zero velocity and zero declared acceleration (read-only; once per set)."""
        out = (self.accel == 0.0) & ~np.any(self.velocities != 0.0, axis=0)
        return np.frombuffer(out.tobytes(), dtype=bool).reshape(out.shape)  # immutable

    @property
    def size(self) -> int:
        return int(self.radii.shape[0])


def _frozen(arr: np.ndarray) -> np.ndarray:
    """A float copy of ``arr`` on an immutable buffer: read-only for good (the WRITEABLE flag of
    an array that owns its memory could be set again)."""
    a = np.ascontiguousarray(arr, dtype=float)
    return np.frombuffer(a.tobytes(), dtype=float).reshape(a.shape)


_EMPTY = ObstacleSet(np.zeros((2, 0)), np.zeros((2, 0)), np.zeros(0), np.zeros(0))


def obstacle_set(
    obstacles: Iterable[Any] | ObstacleSet = (), last: ObstacleSet | None = None
) -> ObstacleSet:
    """Validate obstacles given as :class:`Obstacle` or ``(center, velocity, radius)`` triples.

    ``last``: a set this function returned before.  When ``obstacles`` is a list or tuple of
    the very :class:`Obstacle` objects ``last`` was built from (the same objects in the same
    order), ``last`` itself is returned: an Obstacle is immutable (frozen, read-only copies of
    its arrays), so the set would be the same.  A caller that passes the same obstacles every
    cycle then gets the same set, with its per-set terms (:attr:`ObstacleSet.static`) computed
    once."""
    if isinstance(obstacles, ObstacleSet):
        return obstacles
    if type(last) is ObstacleSet and type(obstacles) in (list, tuple):
        items = last.__dict__.get("_items")
        if (
            items is not None
            and len(obstacles) == len(items)
            and all(a is b for a, b in zip(obstacles, items))
        ):
            return last
    if isinstance(obstacles, Obstacle):
        obstacles = (obstacles,)
    try:
        items = list(obstacles)
    except TypeError:
        raise ShapeError(
            "obstacles must be a sequence of Obstacle or (center, velocity, radius[, accel_max]) "
            "tuples, "
            f"got {type(obstacles).__name__}"
        ) from None
    if not items:
        return _EMPTY
    out = []
    for k, ob in enumerate(items):
        if isinstance(ob, Obstacle):
            out.append(ob)
            continue
        try:
            fields = tuple(ob)
            if len(fields) not in (3, 4):
                raise ValueError
        except (TypeError, ValueError):
            raise ShapeError(
                f"obstacles[{k}] must be an Obstacle or a (center, velocity, radius[, accel_max]) "
                f"tuple, got {ob!r:.60}"
            ) from None
        try:
            out.append(Obstacle(*fields))
        except (RangeError, ShapeError) as exc:
            raise type(exc)(f"obstacles[{k}]: {exc}") from None
    centers = _frozen(np.stack([o.center for o in out], axis=1))
    velocities = _frozen(np.stack([o.velocity for o in out], axis=1))
    radii = _frozen([o.radius for o in out])
    accels = _frozen([o.accel_max for o in out])
    out_set = ObstacleSet._trusted(centers, velocities, radii, accels)
    if all(type(ob) is Obstacle for ob in items):  # built from Obstacle objects only: reusable
        object.__setattr__(out_set, "_items", tuple(items))
    return out_set


class ObstacleBarrier(PairBarrier):
    """Robot–obstacle collision CBF, one row per (robot, obstacle) pair (method-notes §A.2).

    ``P_ij = p_i - q_j``, ``w_j = 0``, ``α_j = 0`` so ``A = α_i``; ``h = 2α_i(d - D_min) - v⊥²``
    with ``D_min = r_j + robot_radius + margin`` (§A.5) or a fixed ``d_min``.

    Parameters
    ----------
    robot_radius, margin : [m] of the §A.5 rule ``D_min = r + r_robot + δ``.
    d_min : fixed ``D_min`` [m] for every obstacle instead of the rule (None = rule).
    gain : ε(h) = gain·h [1/s].
    exact : exact Lie derivative (True) or the printed [22] eq. (29) (False).
    sample_time : [s] if given, sampled-data rows (two per pair) replace the continuous one.
    """

    kind = "obstacle"
    what = "obstacle"

    def __init__(
        self,
        robot_radius: float = 0.055,
        margin: float = 0.03,
        d_min: float | None = None,
        gain: float = 3.0,
        exact: bool = True,
        sample_time: float | None = None,
    ) -> None:
        self.sample_time = (
            None
            if sample_time is None
            else check_scalar("ObstacleBarrier sample_time", sample_time, low=0.0, low_open=True)
        )
        self._key: tuple[int, int] | None = None
        self.robot_radius = check_scalar("ObstacleBarrier robot_radius", robot_radius, low=0.0)
        self.margin = check_scalar("ObstacleBarrier margin", margin, low=0.0)
        self.d_min = (
            None
            if d_min is None
            else check_scalar("ObstacleBarrier d_min", d_min, low=0.0, low_open=True)
        )
        self.gain = check_scalar("ObstacleBarrier gain", gain, low=0.0, low_open=True)
        self.exact = bool(exact)

    def distances(self, obs: ObstacleSet) -> np.ndarray:
        """(M,) ``D_min`` per obstacle [m]."""
        if self.d_min is not None:
            return np.full(obs.size, self.d_min)
        return obs.radii + self.robot_radius + self.margin

    def _pairs(self, P, V, alpha, obs):
        N, M = P.shape[1], obs.size
        if self._key != (N, M):
            self._ij = (np.repeat(np.arange(N), M), np.tile(np.arange(M), N))
            self._key = (N, M)
        i, j = self._ij
        Pij = P[:, i] - obs.centers[:, j]
        Vij = V[:, i] - obs.velocities[:, j]
        return i, j, Pij, Vij, alpha[i], self.distances(obs)[j]

    def spec(self, n_robots: int, n_obstacles: int) -> PairSpec:
        """Every (robot, obstacle) pair, robot-major; ``D = r + robot_radius + margin``."""
        N, M = n_robots, n_obstacles
        i = np.repeat(np.arange(N), M)
        j = np.tile(np.arange(M), N)
        if self.d_min is not None:
            D0, Dr = self.d_min, 0.0
        else:
            D0, Dr = self.robot_radius + self.margin, 1.0
        return PairSpec.make(
            KINDS.index(self.kind), i, i, N + j, 1.0, 0.0, 1.0, D0, Dr, self.gain, other=j
        )

    def evaluate(self, P, V, U, alpha, obs: ObstacleSet) -> tuple[np.ndarray, np.ndarray]:
        """``(h, ḣ)`` per (robot, obstacle) pair for inputs ``U`` (2, N) (exact ḣ)."""
        i, _j, Pij, Vij, A, D = self._pairs(P, V, alpha, obs)
        h = 2.0 * A * (np.sqrt((Pij * Pij).sum(0)) - D) - ((Pij * Vij).sum(0)) ** 2 / (
            Pij * Pij
        ).sum(0)
        return h, pair_hdot(Pij, Vij, U[:, i], A, False)
