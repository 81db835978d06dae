"""The CBF safety filter: build the QP of method-notes §A.6 from the barriers, solve it, apply the
infeasibility policy.

The filter returns the input closest to the nominal one (eq. (21) of the paper, ``U_f`` in [22])
that satisfies every barrier row and the box ``|u_i| ≤ α_i``.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation.errors import (
    ConfigError,
    FormationError,
    InfeasibleSafetyQP,
    RangeError,
    RobotIdError,
    ShapeError,
)
from formation.safety import _kernels
from formation.safety import backup as _backup
from formation.safety import moving as _moving
from formation.safety._pairs import PairSpec
from formation.safety._pairs import evaluate as evaluate_pairs
from formation.safety.arena import _NORMALS, ArenaBarrier, check_arena_room
from formation.safety.collision import RobotCollisionBarrier
from formation.safety.obstacle import ObstacleBarrier, ObstacleSet, obstacle_set
from formation.safety.overstretch import OverstretchBarrier
from formation.safety.problem import KINDS, BarrierRows, RowInfo, SafetyProblem, stacked_values
from formation.safety.sheet_obstacle import SheetObstacleBarrier, contour_edges
from formation.safety.solvers import LARGE_QP_VARS, QPSolver, check_solver_name
from formation.safety.velocity import VelocityLimitBarrier
from formation.validation import as_array, check_choice, check_int, check_scalar, reject_unknown

__all__ = [
    "CBF_FORMS",
    "DEFAULTS",
    "POLICIES",
    "ObstacleMarginError",
    "SafetyFilter",
    "SafetyResult",
    "SensingRadiusError",
]


class SensingRadiusError(RangeError):
    """An explicit ``sensing_radius`` smaller than the radius at which no pair can enter the
    sensed set already in violation (docs/safety.md, *Sensing radius*)."""


class ObstacleMarginError(RangeError):
    """An explicit obstacle ``D_min`` (``obstacle_d_min``, ``sheet_d_min``) not above the
    radius of an obstacle it is applied to."""


#: Control period assumed by the sampled forms when ``sample_time`` is not given [s].
DEFAULT_SAMPLE_TIME = 0.01
#: Share of ``accel_max`` used as the braking bound of the default (backup) form.
BACKUP_BRAKE_SHARE = 0.5
#: Share of ``accel_max`` assumed for evading a moving obstacle in its rows (backup form).
MOVING_OBSTACLE_SHARE = 0.5
#: Relaxation weight (× relax_weight) of the backup-certified rows when the hard rows conflict
#: (only with moving obstacles); None keeps them hard and relaxes the moving-obstacle rows alone.
CERTIFIED_WEIGHT: float | None = 100.0

#: Keyword options of :class:`SafetyFilter` and their defaults.
DEFAULTS: dict[str, Any] = {
    "d_min": 0.15,
    "d_max": None,
    "accel_max": 0.5,
    "brake_accel": None,
    "links": None,
    "contour": None,
    "obstacle_d_min": None,
    "sheet_d_min": None,
    "robot_radius": 0.055,
    "obstacle_margin": 0.03,
    "sheet_margin": None,
    "virtual_agents_per_edge": 0,
    "arena": None,
    "arena_margin": None,
    "collision_gain": 3.0,
    "stretch_gain": 1.0,
    "cbf_form": "backup",
    "sample_time": None,
    "integrator": "any",
    "solver": None,
    "solver_options": None,
    "on_infeasible": "relax",
    "relax_weight": 1e6,
    "sensing_radius": "auto",
    "sensing_from": 20,
    "velocity_limit": None,
    "velocity_gain": 10.0,
    "kernels": "auto",
}

POLICIES = ("relax", "raise", "brake", "keep_last")
CBF_FORMS = ("backup", "exact", "paper_eq29", "sampled")
INTEGRATORS = ("any", "zoh", "euler")
#: Row kinds that are hard (never relaxed before the soft ones).
HARD_KINDS = ("collision", "obstacle", "arena")
_HARD_CODES = np.array([k in HARD_KINDS for k in KINDS])
_SQRT2 = float(np.sqrt(2.0))
_COINCIDENT_M = 1e-9  # [m] a robot this close to an obstacle's centre has no barrier direction
_SQP_STEPS = 2
_BISECT_STEPS = 6  # a multiple of 3 (see SafetyFilter._bisect)
_EIGHTHS = np.arange(1, 8) / 8.0
_ACCEPT_THETA = 0.75
_CHECK_TOL = 1e-9  # [m]; outside the safe set (h < -δ/γ, noise) h may drift by this per step

_ACTIVE_TOL = 1e-6
_FEAS_TOL = 1e-6
#: a row violated by more than this (× (1 + |rhs|)) joins the sub-QP's working set
_ADD_TOL = 1e-12
#: robots from which the exact check is told the box (to skip rows out of reach)
_REACH_FROM = 20
#: share of the robots in candidate rows above which the full QP is solved, not sub-QPs
_FULL_QP_SHARE = 0.5
#: rows from which the full QP of the sub-QP step goes to daqp without the rows that no iterate
#: can reach (SafetyFilter._reduced_qp; None: never), and that step's margins
_REDUCE_FROM: int | None = 64
_REDUCE_GROW = 1.01
_REDUCE_PAD = 1e-3
_REDUCE_TOL = 1e-9
_EMPTY_IDX = np.zeros(0, np.intp)
_EMPTY_IDX.setflags(write=False)
#: kernels="auto": calls of a filter on the numpy path before it loads numba (when the process
#: has not loaded it yet): ≈ the calls that pay for the import and the cache load (≈ 1.5 s)
_AUTO_KERNELS_AFTER = 1000
#: the state-independent fields of a row part (kind, a, b, scale, other, nu, rob_b)
_STATIC_FIELDS = (0, 1, 2, 7, 8, 9, 10)


@dataclass
class SafetyResult:
    """Outcome of one filter call.

    Attributes
    ----------
    u : (2, N) filtered acceleration [m/s²].
    status : ``"optimal"`` (solver), ``"nominal"`` (the nominal input already satisfied every row;
        no solver call), ``"box"`` (only the box could bind: the nominal input clipped), or the
        failing solver's status when a fallback was applied.
    active : (k,) indices of the rows active at ``u`` (into ``rows``/``h``).
    h : (m,) barrier value of every row.
    rows : per-row metadata (:class:`~formation.safety.problem.RowInfo`).
    build_time_s, solve_time_s : [s].
    fallback : None, or the fallback applied (``"brake"`` or ``"keep_last"``) instead of a QP
        solution.
    problem : the QP that was solved.
    theta : backup form: the share of the QP answer kept after the exact discrete check
        (1: the QP answer; 0: the backup brake; in between: moved towards it).
    relaxed : the soft rows (sheet–obstacle, overstretch, speed) were relaxed (least violation).
    """

    u: np.ndarray
    status: str
    active: np.ndarray
    h: np.ndarray
    rows: RowInfo
    build_time_s: float
    solve_time_s: float
    fallback: str | None
    problem: SafetyProblem
    theta: float = 1.0
    relaxed: bool = False

    @property
    def min_h(self) -> float:
        """Smallest barrier value (``inf`` with no rows)."""
        return float(self.h.min()) if self.h.size else math.inf

    @property
    def worst_hard_h(self) -> float:
        """Smallest barrier value of the hard rows (robot–robot, obstacle, arena)."""
        return self.problem.worst_hard_h


def prepare_kernels(expected_calls: int) -> bool:
    """Load the compiled kernels now when a run will call its filters more than
    ``_AUTO_KERNELS_AFTER`` (1000) times; returns whether they are loaded.

    A filter with ``kernels="auto"`` (the default) uses numba at once when the process has
    loaded it, else from its 1001st call, so that a short run does not pay the import and the
    cache load (≈ 1.5 s of CPU).  A script that knows its number of control cycles calls this
    once before its first ``filter`` call: a long run then takes the kernels from the first
    cycle, and the numbers are the same (the two paths agree bit for bit).  Without numba, or
    when numba cannot compile the kernels, it returns False and the filters stay on the numpy
    path, as ``"auto"`` does (an exported testbed script runs there)."""
    n = check_int("expected_calls", expected_calls, low=0)
    if n <= _AUTO_KERNELS_AFTER:
        return _kernels.loaded() is not None
    return _kernels.resolve("auto") is not None


def _opt_scalar(name, value, **kw):
    return None if value is None else check_scalar(name, value, **kw)


def _per_item(name: str, value: Any, low: float, low_open: bool) -> float | np.ndarray:
    """A positive scalar or a 1-D array of them (checked against N or L at call time)."""
    if np.isscalar(value) or isinstance(value, (int, float)):
        return check_scalar(name, value, low=low, low_open=low_open)
    arr = as_array(name, value, (None,))
    if arr.size == 0:
        raise ShapeError(f"{name} must be a scalar or a non-empty 1-D array, got an empty array")
    bad = arr <= low if low_open else arr < low
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        op = ">" if low_open else ">="
        raise RangeError(f"{name} must be {op} {low} everywhere, got {arr[k]} at index {k}")
    arr.setflags(write=False)
    return arr


def _index_pairs(name: str, value: Any) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be an (L, 2) array of robot index pairs") from None
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.intp)
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.integer):
        raise ShapeError(
            f"{name} must be an (L, 2) integer array of robot index pairs, got an array of "
            f"shape {arr.shape} and dtype {arr.dtype}"
        )
    same = arr[:, 0] == arr[:, 1]
    if same.any():
        k = int(np.flatnonzero(same)[0])
        raise RobotIdError(f"{name}[{k}] links robot {arr[k, 0]} to itself")
    if (arr < 0).any():
        raise RobotIdError(f"{name} has a negative robot index {int(arr.min())}")
    return arr.astype(np.intp)


def _columns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(4, m) columns of the coefficients ``[ca; cb]`` in ``x``: ``2a, 2a + 1, 2b, 2b + 1``."""
    cols = np.empty((4, a.shape[0]), dtype=np.intp)
    np.multiply(a, 2, out=cols[0])
    np.add(cols[0], 1, out=cols[1])
    np.multiply(b, 2, out=cols[2])
    np.add(cols[2], 1, out=cols[3])
    return cols


def _dense_all(n: int, pos: np.ndarray, C: np.ndarray) -> np.ndarray:
    """(k, n) dense rows from the stacked coefficients ``C`` (4, k) at the flat positions
    ``pos`` (4, k) (row r: ``r·n`` + its columns): ``ca`` set, then ``cb`` added on the rows
    whose ``cb`` is not zero (a single-robot row keeps its ``ca`` entries, zeros with their
    sign)."""
    k = C.shape[1]
    G = np.zeros(k * n)
    G[pos[:2]] = C[:2]
    two = C[2] != 0.0
    two |= C[3] != 0.0
    if two.all():  # robot pairs only
        G[pos[2:]] += C[2:]
    else:
        G[pos[2:, two]] += C[2:, two]
    return G.reshape(k, n)


def _dense(n: int, pa, pb, ca, cb) -> np.ndarray:
    """(k, n) dense rows of the compact rows: ``ca[:, r]`` at columns ``pa[r], pa[r] + 1``, then
    ``cb[:, r]`` added at ``pb[r], pb[r] + 1`` on every row (the sub-QP's matrix)."""
    k = pa.shape[0]
    G = np.zeros((k, n))
    r = np.arange(k)
    G[r, pa] = ca[0]
    G[r, pa + 1] = ca[1]
    G[r, pb] += cb[0]
    G[r, pb + 1] += cb[1]
    return G


def _reducible(solver, problem: SafetyProblem) -> bool:
    """The full QP may drop unreachable rows (:meth:`SafetyFilter._reduced_qp`): daqp with its
    default options, unpolished, and a backup input (the backup form; ``P = I``)."""
    return (
        _REDUCE_FROM is not None
        and solver.solver == "daqp"
        and not solver._user_options
        and not solver.polish
        and problem.backup is not None
    )


class SafetyFilter:
    """CBF safety filter for N double-integrator robots ([22] Sect. IV, method-notes §A).

    Keyword options (units SI; unknown names raise :class:`UnknownOptionError`):

    ``d_min`` [m] robot–robot D_min (None: no robot–robot rows); ``d_max`` [m] overstretch D_max,
    scalar or one per link, ``d_max[k]`` for ``links[k]`` (None: no overstretch rows; must
    exceed ``d_min``); ``accel_max``
    [m/s²] α, scalar or one per robot: the box ``|u_ix|, |u_iy| ≤ α_i``; ``brake_accel``
    [m/s²] the braking bound α_i inside the barriers (scalar or per robot, ≤ ``accel_max``;
    default ``accel_max`` as in [22]; smaller values leave authority to meet several barriers
    at once);
    ``links`` (L, 2) robot pairs held under ``d_max``, kept in the order given (default: the
    contour neighbours ``(c_k, c_{k+1 mod N})`` in contour order, k = 0..N-1, so a per-link
    ``d_max`` lists the contour sides in order); ``contour`` robot order around the object
    (default 0..N-1);
    ``obstacle_d_min`` [m] fixed robot–obstacle D_min (default the §A.5 rule
    ``r + robot_radius + obstacle_margin``); ``sheet_d_min`` [m] fixed virtual-agent–obstacle D_min
    (default ``r + obstacle_margin``); ``robot_radius`` [m]; ``obstacle_margin`` δ [m];
    ``virtual_agents_per_edge`` (0 disables the sheet rows); ``arena`` (x_min, x_max, y_min,
    y_max) [m] or None; ``arena_margin`` [m] (default ``robot_radius``); ``collision_gain`` k
    of ε(h) = k·h [1/s] (collision, obstacle, sheet and arena rows); ``stretch_gain`` k' of
    ε'(h') = k'·h' [1/s]; ``cbf_form`` ``"exact"`` (continuous-time condition ḣ ≥ -ε(h) with
    the exact Lie derivative) | ``"paper_eq29"`` (the printed [22] eqs. (29)/(34), without the
    tangential term) | ``"sampled"`` (the same barriers under the zero-order-hold condition
    h(t + Δt) ≥ (1 - kΔt) h(t), two rows per pair; robots integrated with the exact ZOH;
    see *Outside the safe set* below);
    ``sample_time`` Δt [s], the control step (required by, and only for, ``"sampled"``);
    ``solver`` a name from
    :data:`~formation.safety.solvers.SOLVERS` or a callable ``solve(P, q, G, h, lb, ub) ->
    (x | None, status)``; ``solver_options`` dict passed to the named solver per call;
    ``on_infeasible`` ``"raise"`` | ``"brake"`` | ``"keep_last"``; ``sensing_radius`` [m]: with
    at least ``sensing_from`` (20) robots only robot pairs closer than this get collision rows
    (None: all pairs); ``velocity_limit`` [m/s] adds speed-limit rows (off by default);
    ``velocity_gain`` [1/s] of those rows; ``kernels`` ``"auto"`` (default: numba when it can be
    imported — at once if the process has loaded the kernels, else from the 1001st call, so
    short runs do not pay its import —, else numpy) | ``"numba"`` (required:
    :class:`~formation.safety._kernels.KernelsUnavailableError` without it) | ``"numpy"``: how
    the backup form's rows and exact check are computed; the compiled kernels give the same
    numbers bit for bit (docs/safety.md, *Compiled kernels*).

    Default form ``cbf_form="backup"`` (docs/safety.md): stopping-ball barriers under the
    discrete condition ``h(x⁺) ≥ (1 - kΔt) h(x)`` for robot pairs, static obstacles and walls,
    with the braking backup as a certificate (:mod:`formation.safety.backup`); moving obstacles
    get the sampled rows with their declared ``accel_max`` reserved.  ``sample_time`` Δt [s]
    (default 0.01 s for ``"backup"``; the Robotarium's is 0.033 s and the experiments pass their
    ``dt_s``); ``integrator`` ``"any"`` (rows for the exact zero-order hold and the
    semi-implicit Euler update) | ``"zoh"`` | ``"euler"``; ``brake_accel`` defaults to
    ``accel_max/2`` there.  ``on_infeasible`` ``"relax"`` (default): slack on the soft rows
    (sheet–obstacle, overstretch, speed) with weight ``relax_weight``, then least violation of
    all rows (hard rows 100 × heavier), then the brake.  ``sheet_margin`` [m]: virtual-agent
    margin δ_s of ``D = r + δ_s`` (default ``obstacle_margin``).  ``sensing_radius``
    ``"auto"`` (default) computes, at every call, the smallest radius at which no pair can enter
    in violation (:meth:`required_sensing_radius`); an explicit smaller value raises
    :class:`SensingRadiusError`.  ``obstacle_d_min``/``sheet_d_min`` not above an obstacle's
    radius raise :class:`ObstacleMarginError`.

    Outside the safe set (h < 0, e.g. a robot resting on its barrier pushed across it by
    measurement noise): the continuous forms (``"exact"``, ``"paper_eq29"``) ask for
    ḣ ≥ -ε(h) > 0, but the input coefficient of a braking-barrier row is ``v⊥ P_ijᵀ``, so at
    ``v⊥ = 0`` every input gives ḣ = 0 (and for small ``|v⊥|`` the row needs more than the box
    allows): the row reads ``0 ≤ (d/2) ε(h) < 0`` and the QP is infeasible although pushing the
    pair apart would raise h over the next instants (its second derivative, not ḣ, carries the
    input there).  No continuous-time row can express that, so these forms keep the paper's
    condition and report it: the :class:`~formation.errors.InfeasibleSafetyQP` message (and
    the fallback's event) names the rows that no input in the box can satisfy.  The
    ``"sampled"`` form handles it: for a pair coordinate with rate ``w`` its interval
    ``lo ≤ b ≤ hi`` never empties; when ``(1 - kΔt) h`` is out of reach it shrinks to the
    ``b = A/2 - w/Δt`` that maximizes ``h(t + Δt)``, which raises h by ``(AΔt + 2w)²/4`` per
    step (``A²Δt²/4`` at rest, within the box since ``brake_accel ≤ accel_max``), so a pair at
    rest slightly inside its barrier is steered back (several such rows on one robot can still
    conflict).  While the nominal input keeps pushing inwards, the per-step QP then rides the
    boundary h ≈ 0 in a period-2 cycle (``v⊥`` and the radial input flip sign every step, with
    the nominal input's magnitude); h stays ≥ 0 on it.

    Attributes
    ----------
    events : list of dicts, one per fallback (cycle, status, policy, applied, min_h, rows: the
        indices of the rows no input in the box satisfies on its own, often empty: the rows
        then conflict only jointly).
    counts : dict of counters (cycles, optimal, nominal, box, infeasible, brake, keep_last).
    """

    def __init__(self, **options: Any) -> None:
        reject_unknown("SafetyFilter", options, DEFAULTS)
        cfg = {**DEFAULTS, **options}
        self._cfg = cfg
        self.d_min = _opt_scalar("d_min", cfg["d_min"], low=0.0, low_open=True)
        self.d_max = None if cfg["d_max"] is None else _per_item("d_max", cfg["d_max"], 0.0, True)
        if self.d_max is not None and self.d_min is not None:
            worst = float(np.min(self.d_max))
            if worst <= self.d_min:
                raise ConfigError(
                    f"d_max must exceed d_min = {self.d_min} m (D_max > D_min), got d_max {worst} m"
                )
        self.accel_max = _per_item("accel_max", cfg["accel_max"], 0.0, True)
        self.brake_accel = (
            None
            if cfg["brake_accel"] is None
            else _per_item("brake_accel", cfg["brake_accel"], 0.0, True)
        )
        self.links = None if cfg["links"] is None else _index_pairs("links", cfg["links"])
        if self.links is not None and isinstance(self.d_max, np.ndarray):
            if self.d_max.shape[0] != self.links.shape[0]:
                raise ShapeError(
                    f"d_max has {self.d_max.shape[0]} entries but links has "
                    f"{self.links.shape[0]} pairs; give one D_max per link or a scalar"
                )
        if cfg["contour"] is None:
            self.contour = None
        else:
            c = np.asarray(cfg["contour"])
            if c.ndim != 1 or not np.issubdtype(c.dtype, np.integer):
                raise ShapeError(f"contour must be a 1-D integer array, got {cfg['contour']!r:.60}")
            if np.unique(c).shape[0] != c.shape[0]:
                raise RobotIdError(f"contour must not repeat a robot, got {c.tolist()}")
            self.contour = c.astype(np.intp)
        self.obstacle_d_min = _opt_scalar(
            "obstacle_d_min", cfg["obstacle_d_min"], low=0.0, low_open=True
        )
        self.sheet_d_min = _opt_scalar("sheet_d_min", cfg["sheet_d_min"], low=0.0, low_open=True)
        self.robot_radius = check_scalar("robot_radius", cfg["robot_radius"], low=0.0)
        self.obstacle_margin = check_scalar("obstacle_margin", cfg["obstacle_margin"], low=0.0)
        self.sheet_margin = (
            self.obstacle_margin
            if cfg["sheet_margin"] is None
            else check_scalar("sheet_margin", cfg["sheet_margin"], low=0.0)
        )
        self.virtual_agents_per_edge = check_int(
            "virtual_agents_per_edge", cfg["virtual_agents_per_edge"], low=0
        )
        if cfg["arena"] is None:
            self.arena = None
        else:
            a = as_array("arena", cfg["arena"], (4,))
            if not (a[0] < a[1] and a[2] < a[3]):
                raise RangeError(
                    f"arena must be (x_min, x_max, y_min, y_max) with x_min < x_max and "
                    f"y_min < y_max, got {tuple(a.tolist())}"
                )
            self.arena = tuple(float(x) for x in a)
        self.arena_margin = (
            self.robot_radius
            if cfg["arena_margin"] is None
            else check_scalar("arena_margin", cfg["arena_margin"], low=0.0)
        )
        if self.arena is not None:
            check_arena_room(self.arena, self.arena_margin, "arena", "arena_margin")
        self.collision_gain = check_scalar(
            "collision_gain", cfg["collision_gain"], low=0.0, low_open=True
        )
        self.stretch_gain = check_scalar(
            "stretch_gain", cfg["stretch_gain"], low=0.0, low_open=True
        )
        self.cbf_form = check_choice("cbf_form", cfg["cbf_form"], CBF_FORMS)
        self.sample_time = _opt_scalar("sample_time", cfg["sample_time"], low=0.0, low_open=True)
        if self.cbf_form == "sampled" and self.sample_time is None:
            raise ConfigError("cbf_form='sampled' needs sample_time [s] (the control step)")
        if self.cbf_form in ("exact", "paper_eq29") and self.sample_time is not None:
            raise ConfigError(
                f"sample_time is only used with cbf_form='backup' or 'sampled', got cbf_form="
                f"{self.cbf_form!r} and sample_time={self.sample_time}"
            )
        if self.cbf_form == "backup" and self.sample_time is None:
            self.sample_time = DEFAULT_SAMPLE_TIME
        #: the step used by the brake fallback (never reverse a slow robot)
        self._dt = self.sample_time if self.sample_time is not None else DEFAULT_SAMPLE_TIME
        self.integrator = check_choice("integrator", cfg["integrator"], INTEGRATORS)
        self.relax_weight = check_scalar(
            "relax_weight", cfg["relax_weight"], low=1.0, low_open=False
        )
        solver = cfg["solver"]
        if solver is None:
            # the backup form solves a few small QPs per cycle (cutting planes): the dual
            # active-set daqp is 5-10x faster than piqp at these sizes; piqp for the others
            solver = "daqp" if self.cbf_form == "backup" else "piqp"
        if not callable(solver):
            check_solver_name(solver)  # in SOLVERS; a withdrawn one (proxqp) names the reason
        opts = cfg["solver_options"]
        if opts is not None and not isinstance(opts, dict):
            raise ConfigError(f"solver_options must be a dict or None, got {opts!r:.60}")
        self._solver = QPSolver(solver, opts)
        self._relax_solver = QPSolver(solver, opts)
        self._cut_solver = QPSolver(solver, opts)
        #: default backup form: large QPs go to piqp's sparse solver (LARGE_QP_VARS)
        self._large_solver = (
            QPSolver("piqp_sparse") if cfg["solver"] is None and self.cbf_form == "backup" else None
        )
        self.on_infeasible = check_choice("on_infeasible", cfg["on_infeasible"], POLICIES)
        if isinstance(cfg["sensing_radius"], str):
            check_choice("sensing_radius", cfg["sensing_radius"], ("auto",))
            self.sensing_radius = "auto"
        else:
            self.sensing_radius = _opt_scalar(
                "sensing_radius", cfg["sensing_radius"], low=0.0, low_open=True
            )
        self.sensing_from = check_int("sensing_from", cfg["sensing_from"], low=2)
        self.velocity_limit = _opt_scalar(
            "velocity_limit", cfg["velocity_limit"], low=0.0, low_open=True
        )
        self.velocity_gain = check_scalar(
            "velocity_gain", cfg["velocity_gain"], low=0.0, low_open=True
        )
        self.kernels = check_choice("kernels", cfg["kernels"], _kernels.KERNEL_CHOICES)
        if self.kernels == "numba":
            _kernels.resolve("numba")  # the named error now, not at the first call
        #: the compiled kernels of the backup form (resolved at the first set-up), or None
        self._kern = None
        #: "auto": backup-form calls left on the numpy path before numba is loaded (see _setup)
        self._kern_wait: int | None = None
        self.events: list[dict[str, Any]] = []
        self.counts: dict[str, int] = dict.fromkeys(
            (
                "cycles",
                "optimal",
                "nominal",
                "box",
                "infeasible",
                "relaxed",
                "backtrack",
                "brake",
                "keep_last",
            ),
            0,
        )
        self._eyes: dict[int, np.ndarray] = {}
        self._rows_cache: dict = {}
        self._robb_cache: dict = {}
        #: (radii array, obstacle_d_min, sheet_d_min) of the last margin check that passed
        self._checked_margins: tuple | None = None
        self._obs_last: ObstacleSet | None = None
        self._static_obs: tuple | None = None  # (set, margins, (sidx, centers, odmin)), last set
        self._n: int | None = None
        self._last_u: np.ndarray | None = None
        self._last_kept = False
        self._streak = 0
        #: longest run of consecutive cycles without a QP solution of the hard rows
        self.max_infeasible_streak = 0

    # ------------------------------------------------------------------ configuration
    @property
    def options(self) -> dict[str, Any]:
        """The keyword options as given (plus defaults); ``SafetyFilter(**f.options)`` rebuilds."""
        return dict(self._cfg)

    @property
    def solver_name(self) -> str:
        return self._solver.name

    @property
    def kernels_in_use(self) -> str:
        """``"numba"`` or ``"numpy"``: the path the backup form's rows take now (``"numpy"``
        before the first call, for the other forms, and while ``kernels="auto"`` waits)."""
        return "numpy" if self._kern is None else "numba"

    def barriers(self, n_robots: int) -> list[Any]:
        """The barrier objects used for ``n_robots`` robots, in row order."""
        self._setup(n_robots)
        return list(self._barriers)

    def _setup(self, N: int) -> None:
        if self._n == N:
            return
        exact = self.cbf_form != "paper_eq29"
        dt = self.sample_time
        contour = np.arange(N, dtype=np.intp) if self.contour is None else self.contour
        if contour.size and (contour.max() >= N or contour.min() < 0):
            bad = int(contour.max()) if contour.max() >= N else int(contour.min())
            raise RobotIdError(
                f"contour has robot index {bad}; expected indices 0..{N - 1} (N = {N})"
            )
        if self.contour is not None and contour.shape[0] != N:
            raise ShapeError(f"contour must list all {N} robots once, got {contour.shape[0]}")
        alpha = self.accel_max
        if isinstance(alpha, np.ndarray):
            if alpha.shape[0] != N:
                raise ShapeError(f"accel_max has {alpha.shape[0]} entries, expected N = {N}")
            alpha = alpha.astype(float)
        else:
            alpha = np.full(N, float(alpha))
        self._alpha = alpha
        brake = self.brake_accel
        if brake is None:
            brake = BACKUP_BRAKE_SHARE * alpha if self.cbf_form == "backup" else alpha
        elif isinstance(brake, np.ndarray):
            if brake.shape[0] != N:
                raise ShapeError(f"brake_accel has {brake.shape[0]} entries, expected N = {N}")
            brake = brake.astype(float)
        else:
            brake = np.full(N, float(brake))
        if np.any(brake > alpha):
            k = int(np.flatnonzero(brake > alpha)[0])
            raise RangeError(
                f"brake_accel must not exceed accel_max (robot {k}: {brake[k]} > {alpha[k]} m/s²)"
            )
        self._brake = brake
        self._obs_brake = MOVING_OBSTACLE_SHARE * alpha
        self._lb = np.repeat(-alpha, 2)
        self._ub = np.repeat(alpha, 2)
        self._P = np.eye(2 * N)
        edges = contour_edges(contour)
        barriers: list[Any] = []
        if self.d_min is not None and N >= 2:
            barriers.append(
                RobotCollisionBarrier(
                    self.d_min,
                    self.collision_gain,
                    exact,
                    None if self.sensing_radius == "auto" else self.sensing_radius,
                    self.sensing_from,
                    dt,
                )
            )
        barriers.append(
            ObstacleBarrier(
                self.robot_radius,
                self.obstacle_margin,
                self.obstacle_d_min,
                self.collision_gain,
                exact,
                dt,
            )
        )
        if self.virtual_agents_per_edge > 0 and edges.shape[0]:
            barriers.append(
                SheetObstacleBarrier(
                    edges,
                    self.virtual_agents_per_edge,
                    self.sheet_margin,
                    self.sheet_d_min,
                    self.collision_gain,
                    exact,
                    dt,
                )
            )
        if self.d_max is not None:
            # Row k of the overstretch barrier is link k and pairs with d_max[k]: the default
            # links are the contour edges in contour order (c_k, c_{k+1 mod N}), user links keep
            # the order given.  Never sort or deduplicate them, or a per-link d_max given in
            # that order would silently be applied to other links.
            links = edges if self.links is None else self.links
            if links.size and links.max() >= N:
                raise RobotIdError(f"links has robot index {int(links.max())} but N = {N}")
            d_max = self.d_max
            if isinstance(d_max, np.ndarray) and d_max.shape[0] != links.shape[0]:
                raise ShapeError(
                    f"d_max has {d_max.shape[0]} entries but there are {links.shape[0]} links"
                )
            if links.shape[0]:
                barriers.append(OverstretchBarrier(links, d_max, self.stretch_gain, exact, dt))
        if self.arena is not None:
            barriers.append(ArenaBarrier(self.arena, self.arena_margin, self.collision_gain, dt))
        if self.velocity_limit is not None:
            barriers.append(VelocityLimitBarrier(self.velocity_limit, self.velocity_gain))
        self._barriers = barriers
        self._pair_barriers = [b for b in barriers if hasattr(b, "spec")]
        self._row_barriers = [b for b in barriers if not hasattr(b, "spec")]
        if self.cbf_form == "backup":
            # robot pairs, static obstacles and walls get the stopping-ball rows instead
            self._pair_barriers = [
                b for b in self._pair_barriers if not isinstance(b, RobotCollisionBarrier)
            ]
            self._row_barriers = [b for b in self._row_barriers if not isinstance(b, ArenaBarrier)]
            if self.arena is not None:
                x0, x1, y0, y1 = self.arena
                off = np.array([-x0, x1, -y0, y1]) - self.arena_margin
                w = np.tile(np.arange(4), N)
                self._walls = (np.repeat(np.arange(N), 4), w, _NORMALS[:, w], off[w])
            else:
                self._walls = None
            self._cs = _backup.INTEGRATOR_C[self.integrator]
            # numba imported here, not with the module or the options; "auto" uses it at once
            # when this process has loaded it already, else after _AUTO_KERNELS_AFTER calls
            # (the two paths give the same numbers bit for bit, so the switch changes nothing
            # but the speed, and short runs do not pay the import and the cache load, ≈ 1.5 s)
            self._kern = _kernels.loaded() if self.kernels == "auto" else None
            self._kern_wait = None
            if self.kernels == "numba":
                self._kern = _kernels.resolve("numba")
            elif self._kern is None and self.kernels == "auto":
                self._kern_wait = _AUTO_KERNELS_AFTER
        self._specs: dict[int, PairSpec] = {}
        self._n = N
        self._last_u = None

    # ------------------------------------------------------------------ build / solve
    def required_sensing_radius(self, V: np.ndarray, obstacles_ignored: Any = None) -> float:
        """Smallest sensing radius [m] at which no robot pair can enter the sensed set already
        in violation, at the current speeds ``V`` (2, N) (docs/safety.md, *Sensing radius*).

        One step of any input in the box can raise a speed to ``σ⁺ = σ_max + √2 α_max Δt``
        (``‖u‖ ≤ √2 α`` for ``|u_x|, |u_y| ≤ α``) and close a pair by at most
        ``2(σ_max Δt + √2 α_max Δt²)`` (semi-implicit Euler; the zero-order hold moves less).
        Backup form: ``D_min + 2 s(σ⁺) + 2(σ_max Δt + √2 α_max Δt²)`` with ``s`` the stopping
        distance of :func:`formation.safety.backup.stopping_distance` at ``β_min``; continuous
        and sampled forms: the braking distance at the largest closing speed ``2σ⁺``,
        ``D_min + (2σ⁺)²/(4β_min)``, plus the same one-step motion.  A pair farther apart than
        this has ``h ≥ 0`` at the next step whatever the inputs, so a pair that enters the
        sensed set does so inside the safe set.
        """
        if self.d_min is None:
            return 0.0
        V = as_array("V", V, (2, None))
        if V.shape[1]:
            self._setup(V.shape[1])  # braking and box bounds (per robot) before the first call
        speed = float(np.sqrt((V * V).sum(axis=0)).max()) if V.size else 0.0
        beta = float(np.min(self._brake))
        amax = float(np.max(self._alpha))
        dt = self._dt
        gain = _SQRT2 * amax * dt  # the largest speed gain of one step [m/s]
        step = 2.0 * (speed * dt + gain * dt)
        fast = speed + gain
        if self.cbf_form == "backup":
            s = _backup.stopping_distance(fast, beta, 0.5 * dt)
            return self.d_min + 2.0 * s + step
        return self.d_min + (2.0 * fast) ** 2 / (4.0 * beta) + step

    def _sensed_pairs(self, P: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Robot pairs ``i < j`` that get collision rows (all of them below ``sensing_from``)."""
        from formation.safety.collision import _all_pairs

        N = P.shape[1]
        R = self.sensing_radius
        if R is None or N < self.sensing_from:
            return _all_pairs(N)
        need = self.required_sensing_radius(V)
        if R == "auto":
            R = need
        elif R < need:
            raise SensingRadiusError(
                f"sensing_radius = {R} m is below {need:.4g} m, the D_min plus braking distance "
                "at the robots' current largest closing speed (plus one step of motion): a pair "
                "could enter the sensed set already in violation; give sensing_radius='auto' or "
                f"at least {need:.4g} m"
            )
        from scipy.spatial import cKDTree

        pairs = cKDTree(P.T).query_pairs(R, output_type="ndarray")
        if pairs.shape[0] == 0:
            z = np.zeros(0, dtype=np.intp)
            return z, z
        i, j = pairs[:, 0].astype(np.intp), pairs[:, 1].astype(np.intp)
        sw = i > j
        i[sw], j[sw] = j[sw], i[sw]
        # read-only: the row structure of these pairs is built once for the cycle's rows and
        # cuts (formation.safety.backup._layout keeps it for read-only pair arrays)
        i.setflags(write=False)
        j.setflags(write=False)
        return i, j

    def _check_margins(self, obs: ObstacleSet) -> None:
        if not obs.size or (self.obstacle_d_min is None and self.sheet_d_min is None):
            return
        r = float(obs.radii.max())
        given = (("obstacle_d_min", self.obstacle_d_min), ("sheet_d_min", self.sheet_d_min))
        for name, value in given:
            if value is not None and value <= r:
                k = int(np.argmax(obs.radii))
                raise ObstacleMarginError(
                    f"{name} = {value} m is not above the radius {r} m of obstacle {k}; an "
                    f"explicit D_min must exceed every obstacle's radius (leave {name} unset to "
                    "derive it from each obstacle's own radius)"
                )

    def build(
        self,
        P: Any,
        V: Any,
        U_nominal: Any,
        obstacles: Iterable[Any] | ObstacleSet = (),
    ) -> SafetyProblem:
        """Assemble the QP of method-notes §A.6 for positions ``P``, velocities ``V`` (2, N)
        [m, m/s] and nominal accelerations ``U_nominal`` (2, N) [m/s²]."""
        t0 = time.perf_counter()
        P, V, Uf, obs = self._inputs(P, V, U_nominal, obstacles)
        if self._kern_wait is not None:
            self._kern_wait -= 1
            if self._kern_wait < 0:  # kernels="auto": numba from this call on, if importable
                self._kern, self._kern_wait = _kernels.resolve("auto"), None
        # backup form with one moving obstacle and no walls: every row in the obstacle's frame
        # (formation.safety.moving); the pair evaluation then leaves out all obstacle rows
        frame = (
            _moving.frame_obstacle(obs, self._brake)
            if self.cbf_form == "backup" and self._walls is None
            else None
        )
        parts = self._pair_parts(P, V, obs, frame is not None)
        bd = None
        if frame is not None:
            bd, backup_u = _moving.frame_problem(self, P, V, obs, frame, parts)
            bd["backup"] = backup_u
        elif self.cbf_form == "backup":
            bd = self._backup_data(P, V, obs)
            parts.append(self._backup_part(bd, Uf))
        return self._assemble(t0, P, V, Uf, parts, bd)

    def _inputs(self, P, V, U_nominal, obstacles):
        """Validated ``(P, V, U_nominal, ObstacleSet)``; sets up the per-N structure."""
        P = as_array("P", P, (2, None))
        N = P.shape[1]
        if N == 0:
            raise ShapeError("P must have at least one robot column, got shape (2, 0)")
        V = as_array("V", V, (2, N))
        Uf = as_array("U_nominal", U_nominal, (2, N))
        # the same set while the same Obstacle objects (or the same ObstacleSet) come back
        obs = self._obs_last = obstacle_set(obstacles, self._obs_last)
        # immutable radii: checked once per array and explicit margins (public attributes)
        key = (self.obstacle_d_min, self.sheet_d_min)
        done = self._checked_margins
        if done is None or done[0] is not obs.radii or done[1:] != key:
            self._check_margins(obs)
            self._checked_margins = (obs.radii, *key)
        if obs.size:
            d2 = ((P[:, :, None] - obs.centers[:, None, :]) ** 2).sum(axis=0)
            if d2.min() < _COINCIDENT_M**2:
                r, k = divmod(int(np.argmin(d2)), obs.size)
                raise FormationError(
                    f"SafetyFilter: obstacle barrier: robot {r} and obstacle {k} are at the same "
                    f"position (distance {np.sqrt(d2[r, k]):.3g} m); the CBF needs a nonzero "
                    "distance"
                )
        self._setup(N)
        return P, V, Uf, obs

    def _pair_parts(
        self, P: np.ndarray, V: np.ndarray, obs: ObstacleSet, frame: bool = False
    ) -> list[tuple]:
        """Row parts ``(kind, a, b, ca, cb, rhs, h, scale, other, nu, rob_b)`` of the pair
        barriers (one fused evaluation) and of the other row barriers (arena, speed).
        ``frame``: the obstacle rows come from the moving obstacle's frame, so none here."""
        N = P.shape[1]
        alpha = self._alpha
        backup_form = self.cbf_form == "backup"
        M = obs.size
        # backup form: robot–static-obstacle rows come from the stopping-ball barrier, so the
        # spec leaves them out (cached per obstacle count and static mask)
        static = obs.static if (backup_form and M) else None
        if frame and static is not None:
            static = np.ones(M, bool)  # drop every robot–obstacle row
        key = (M, None if static is None else static.tobytes())
        spec = self._specs.get(key)
        if spec is None:
            specs = [b.spec(N, M) for b in self._pair_barriers]
            spec = PairSpec.concat(specs) if specs else None
            if spec is not None and static is not None:
                mask = np.concatenate([np.zeros(N, bool), static, [False]])
                drop = (spec.kind == KINDS.index("obstacle")) & mask[spec.c]
                if drop.any():
                    keep = ~drop
                    spec = PairSpec(
                        **{n: getattr(spec, n)[keep] for n in PairSpec.__dataclass_fields__}
                    )
            self._specs[key] = spec
        blocks: list[BarrierRows] = []
        if spec is not None and spec.a.size:
            R = None
            if not backup_form and (
                self.sensing_radius == "auto"
                or (self.sensing_radius is not None and N >= self.sensing_from)
            ):
                if N >= self.sensing_from and self.d_min is not None:
                    need = self.required_sensing_radius(V)
                    R = need if self.sensing_radius == "auto" else self.sensing_radius
                    if R < need:
                        raise SensingRadiusError(
                            f"sensing_radius = {R} m is below {need:.4g} m, the D_min plus "
                            "braking distance at the robots' current largest closing speed; "
                            f"give sensing_radius='auto' or at least {need:.4g} m"
                        )
            exact = self.cbf_form != "paper_eq29"
            blocks.append(
                evaluate_pairs(
                    spec,
                    P,
                    V,
                    self._brake,
                    alpha,
                    obs,
                    exact,
                    self.sample_time,
                    R,
                    "SafetyFilter",
                    # moving obstacles: the robot may use this share of its box to get out of
                    # the way
                    self._obs_brake if backup_form else None,
                    cache=True,
                    kernels=self._kern,
                )
            )
        blocks.extend(b.rows(P, V, self._brake, obs, alpha) for b in self._row_barriers)
        return [
            (
                blk.kind,
                blk.a,
                blk.b,
                blk.coef * blk.wa,
                blk.coef * blk.wb,
                blk.rhs,
                blk.h,
                blk.scale,
                blk.other,
                blk.nu,
                self._rob_b(blk),
            )
            for blk in blocks
        ]

    def _rob_b(self, blk: BarrierRows) -> np.ndarray:
        """``b`` where the row has a second robot (``wb ≠ 0``), else -1; cached while a block
        hands back the same ``b`` and ``wb`` arrays (cached row structure)."""
        hit = self._robb_cache.get(id(blk.b))
        if hit is not None and hit[0] is blk.b and hit[1] is blk.wb:
            return hit[2]
        out = np.where(blk.wb != 0.0, blk.b, -1)
        if not (blk.b.flags.writeable or blk.wb.flags.writeable):  # read-only: cached arrays
            if len(self._robb_cache) > 8:
                self._robb_cache.clear()
            out.setflags(write=False)
            self._robb_cache[id(blk.b)] = (blk.b, blk.wb, out)
        return out

    def _backup_data(self, P: np.ndarray, V: np.ndarray, obs: ObstacleSet) -> dict:
        """Backup form: the sensed pairs, static obstacles, the exact check and the backup."""
        N = P.shape[1]
        M = obs.size
        pairs = (
            self._sensed_pairs(P, V)
            if self.d_min is not None and N >= 2
            else (np.zeros(0, np.intp), np.zeros(0, np.intp))
        )
        # the static obstacles' arrays, once per set (an ObstacleSet never changes) and margins
        key = (self.obstacle_d_min, self.robot_radius, self.obstacle_margin)
        cached = self._static_obs
        if cached is not None and cached[0] is obs and cached[1] == key:
            sidx, centers, odmin = cached[2]
        else:
            st = obs.static if M else np.zeros(0, bool)
            sidx = np.flatnonzero(st)
            centers = obs.centers[:, sidx]
            if self.obstacle_d_min is not None:
                odmin = np.full(sidx.size, self.obstacle_d_min)
            else:
                odmin = obs.radii[sidx] + self.robot_radius + self.obstacle_margin
            for arr in (sidx, centers, odmin):
                arr.setflags(write=False)
            self._static_obs = (obs, key, (sidx, centers, odmin))
        d_min = self.d_min if self.d_min is not None else 0.0
        kern = self._kern
        Ub = _backup.backup_input(V, self._brake, self._dt, kern)
        args = (
            P,
            V,
            self._brake,
            self._dt,
            self.collision_gain,
            pairs,
            d_min,
            centers,
            odmin,
            sidx,
            self._walls,
            self._cs,
        )
        exact = _backup.ExactCheck(
            P,
            V,
            self._brake,
            self._dt,
            self.collision_gain,
            pairs,
            d_min,
            centers,
            odmin,
            self._walls,
            self._cs,
            # the box lets the check skip rows out of reach: worth its set-up cost with many rows
            alpha=self._alpha if N >= _REACH_FROM else None,
            kernels=kern,
        )
        out = {
            "exact": exact,
            "pairs": pairs,
            "d_min": d_min,
            "centers": centers,
            "odmin": odmin,
            "sidx": sidx,
            "args": args,
            "backup": Ub,
            "count": len(self._cs) * int(exact.target.size),
        }
        if kern is not None:  # the cuts by the same kernels (the same rows as backup_rows')
            out["rows_fn"] = functools.partial(
                _backup.backup_rows, Ub=Ub, h_rest=exact.h_rest, kernels=kern
            )
        return out

    def _backup_part(self, bd: dict, Uf: np.ndarray) -> tuple:
        """The stopping-ball rows linearized at the last input (or the clipped nominal one)."""
        last = self._last_u
        alpha = self._alpha
        U0 = last if last is not None and last.shape == Uf.shape else np.clip(Uf, -alpha, alpha)
        rows = _backup.backup_rows(
            *bd["args"], U0=U0, Ub=bd["backup"], h_rest=bd["exact"].h_rest, kernels=self._kern
        )
        # the certified targets, where the recovery targets of h < 0 rows differ
        bd["rhs_safe"] = rows["rhs_safe"] if (rows["h"] < 0.0).any() else None
        return _backup.rows_part(rows)

    def _static_rows(self, parts: list[tuple]) -> dict:
        """The concatenated state-independent fields of the row parts (kind, robots, scale,
        other, nu, and the box bound per row), cached while every part hands back the same
        read-only arrays (a cached row structure); the same values as concatenating them."""
        refs = tuple(p[k] for p in parts for k in _STATIC_FIELDS)
        key = tuple(map(id, refs))
        hit = self._rows_cache.get(key)
        if hit is not None and all(x is y for x, y in zip(hit["_refs"], refs)):
            return hit
        alpha = self._alpha
        cat = np.concatenate
        kind, a, b, scale, other, nu, rob_b = (cat([p[k] for p in parts]) for k in _STATIC_FIELDS)
        keep = not any(p[k].flags.writeable for p in parts for k in _STATIC_FIELDS)
        out = {
            "kind": kind,
            "a": a,
            "b": b,
            "scale": scale,
            "other": other,
            "nu": nu,
            "robots": np.stack([a, rob_b], axis=1),
            "cols": _columns(a, b),
            "alpha_a": alpha[a],
            "alpha_b": alpha[b],
            "soft": ~_HARD_CODES[kind],
        }
        if not keep:  # a part built this cycle (sensed pairs): nothing to reuse
            return out
        for x in out.values():
            x.setflags(write=False)
        if len(self._rows_cache) > 8:
            self._rows_cache.clear()
        out["_refs"] = refs
        self._rows_cache[key] = out
        return out

    def _assemble(self, t0: float, P, V, Uf, parts: list[tuple], bd: dict | None) -> SafetyProblem:
        N = P.shape[1]
        alpha = self._alpha
        if parts:
            st = self._static_rows(parts)
            kind, a, b, scale, other, nu = (
                st[k] for k in ("kind", "a", "b", "scale", "other", "nu")
            )
            robots, alpha_a, alpha_b, soft = st["robots"], st["alpha_a"], st["alpha_b"], st["soft"]
            cols = st["cols"]
            if len(parts) == 1:
                ca, cb, rhs, hb = parts[0][3], parts[0][4], parts[0][5], parts[0][6]
                C = np.concatenate((ca, cb))  # (4, m): [ca; cb]
            else:
                cat = np.concatenate
                C = np.empty((4, sum(p[5].shape[0] for p in parts)))
                ca, cb = C[:2], C[2:]
                cat([p[3] for p in parts], axis=-1, out=ca)
                cat([p[4] for p in parts], axis=-1, out=cb)
                rhs = cat([p[5] for p in parts])
                hb = cat([p[6] for p in parts])
        else:
            z = np.zeros(0)
            zi = np.zeros(0, dtype=np.intp)
            kind, a, b, rhs, hb, scale, nu = np.zeros(0, np.int8), zi, zi, z, z, z, z
            other = zi
            ca = cb = np.zeros((2, 0))
            robots = np.stack([a, zi], axis=1)
            alpha_a, alpha_b, soft = alpha[a], alpha[b], ~_HARD_CODES[kind]
            cols = _columns(a, b)
            C = np.zeros((4, 0))
        # max over the box of each row's left side: rows that cannot bind are left to no solver
        if self._kern is not None:  # the same comparisons, compiled (formation.safety._kernels)
            candidate = np.empty(rhs.shape[0], bool)
            if self._kern.candidates(ca, cb, alpha_a, alpha_b, rhs, hb, candidate) >= 0:
                self._finite_rows(candidate, rhs, hb, kind, robots)  # raises, naming the row
        else:
            # (|ca_x| + |ca_y|) α_a + (|cb_x| + |cb_y|) α_b
            mag = np.abs(C)
            reach = (mag[0] + mag[1]) * alpha_a + (mag[2] + mag[3]) * alpha_b
            candidate = self._finite_rows(reach > rhs, rhs, hb, kind, robots)
        rows_info = RowInfo(kind_code=kind, robots=robots, other=other, nu=nu)
        problem = SafetyProblem(
            n_robots=N,
            P=self._P,
            q=-Uf.ravel(order="F"),
            h=rhs,
            lb=self._lb,
            ub=self._ub,
            barrier=hb,
            scale=scale,
            rows=rows_info,
            candidate=candidate,
            _a=a,
            _b=b,
            _ca=ca,
            _cb=cb,
            alpha=alpha,
            velocity=V,
            soft=soft,
            backup=bd["backup"] if bd is not None else None,
            position=P,
            _check=bd,
            _C=C,
            _cols=cols,
        )
        problem.build_time_s = time.perf_counter() - t0
        return problem

    @staticmethod
    def _finite_rows(candidate, rhs, hb, kind, robots) -> np.ndarray:
        """``candidate``, after checking that no row's bound or barrier value is NaN and no bound
        is infinite: such a row compares False everywhere and would silently drop out of the
        QP.  With finite, validated inputs and no coincident bodies that is a defect, so it
        raises :class:`~formation.errors.FormationError` naming the row."""
        if np.isfinite(rhs).all() and not np.isnan(hb).any():
            return candidate
        k = int(np.flatnonzero(~np.isfinite(rhs) | np.isnan(hb))[0])
        raise FormationError(
            f"SafetyFilter: {KINDS[int(kind[k])]} row {k} (robots {robots[k].tolist()}) has the "
            f"barrier value h = {hb[k]} and the bound {rhs[k]}; a non-finite row is a defect of "
            "the filter (please report the state)"
        )

    def _exact_margin(self, problem: SafetyProblem, U: np.ndarray) -> float:
        """Backup form: the worst margin of the exact discrete stopping-ball conditions at ``U``."""
        return problem._check["exact"].margin(U)

    def _verified(self, problem: SafetyProblem, x: np.ndarray) -> tuple[np.ndarray, float]:
        """Move ``x`` towards the backup until the exact discrete conditions hold.

        Returns the input and θ (1: the QP answer kept, 0: the backup).  The backup always
        satisfies them (module :mod:`formation.safety.backup`)."""
        if problem._check is None:
            return x, 1.0
        N = problem.n_robots
        U = x.reshape(N, 2).T
        Ub = problem.backup
        if self._exact_margin(problem, U) >= -_CHECK_TOL:
            return x, 1.0
        theta = self._bisect(problem, Ub, U)
        if theta >= _ACCEPT_THETA:
            return (Ub + theta * (U - Ub)).T.ravel(), theta
        # cutting planes (Kelley): with the distance linearized at the backup, each row's set
        # {u : s_i(u_i) + s_j(u_j) ≤ affine(u)} is convex and contains the backup, and every
        # tangent of the convex stopping distance gives a valid outer cut.  Add the cuts at the
        # answer and solve again; the backup stays feasible for all of them.
        idx = problem.candidate.nonzero()[0]
        hc = problem.h if idx.shape[0] == problem.h.shape[0] else problem.h[idx]
        cuts = [(*self._compact(problem, idx)[:4], hc)]
        best = (Ub + theta * (U - Ub), theta)
        for _ in range(_SQP_STEPS):
            cuts.append(self._cut_rows(problem, U))
            x2, _status = self._qp(problem, cuts)
            if x2 is None:
                break
            U = x2.reshape(N, 2).T
            if self._exact_margin(problem, U) >= -_CHECK_TOL:
                return x2, 1.0
        theta2 = self._bisect(problem, Ub, U)
        if theta2 > 0.0:
            best = (Ub + theta2 * (U - Ub), theta2)
        return best[0].T.ravel(), best[1]

    def _passes(self, problem: SafetyProblem, Ub, U, thetas: np.ndarray) -> np.ndarray:
        """(K,) bool: ``Ub + θ(U - Ub)`` passes the exact check, for each θ of ``thetas``."""
        Us = Ub + thetas[:, None, None] * (U - Ub)
        check = problem._check["exact"]
        if isinstance(check, (_backup.ExactCheck, _moving.FrameCheck)):  # the stack at once
            return check.margin(Us) >= -_CHECK_TOL
        return np.array([check.margin(u) for u in Us]) >= -_CHECK_TOL

    def _bisect(self, problem: SafetyProblem, Ub: np.ndarray, U: np.ndarray, ok=None) -> float:
        """Largest θ found by ``_BISECT_STEPS`` (6) bisection steps with ``Ub + θ(U - Ub)``
        passing the exact check.  The midpoints of three steps are dyadic (θ = lo + k/8ⁿ), so
        each group of three is decided from one evaluation of the check at its 7 candidate
        midpoints (``ok``: those of the first group, if already known); the same θ as six
        sequential tests, in two evaluations."""
        lo, hi = 0.0, 1.0
        for _group in range(_BISECT_STEPS // 3):
            lo0, width = lo, hi - lo
            if ok is None:
                ok = self._passes(problem, Ub, U, lo0 + width * _EIGHTHS)
            for _ in range(3):
                mid = 0.5 * (lo + hi)
                if ok[round((mid - lo0) / width * 8.0) - 1]:
                    lo = mid
                else:
                    hi = mid
            ok = None
        return lo

    @staticmethod
    def _certified(problem: SafetyProblem) -> np.ndarray:
        """(m,) bool: the stopping-ball rows (backup form), jointly feasible at the backup."""
        out = np.zeros(problem.h.shape[0], dtype=bool)
        if problem._check is not None and problem._check["count"]:
            out[-problem._check["count"] :] = True
        return out

    def _cut_rows(self, problem: SafetyProblem, U0: np.ndarray) -> tuple[np.ndarray, ...]:
        """Stopping-ball rows linearized at ``U0`` (2, N), compact ``(a, b, ca, cb, rhs)``:
        outer cuts of the convex set."""
        c = problem._check
        fn = c.get("rows_fn")
        if fn is None:
            rows = _backup.backup_rows(*c["args"], U0=U0, Ub=c["backup"], h_rest=c["exact"].h_rest)
        else:
            rows = fn(*c["args"], U0=U0)
        if c.get("used_safe"):
            rows["rhs"] = rows["rhs_safe"]
        return rows["a"], rows["b"], rows["ca"], rows["cb"], rows["rhs"]

    def _qp(self, problem: SafetyProblem, blocks: list[tuple[np.ndarray, ...]]):
        """The cutting-plane QP over compact row blocks ``(a, b, ca, cb, rhs)``."""
        cat = np.concatenate
        a, b, rhs = (cat([blk[k] for blk in blocks]) for k in (0, 1, 4))
        ca, cb = (cat([blk[k] for blk in blocks], axis=1) for k in (2, 3))
        # the cuts of every stopping-ball row: most of them far from binding (_reduced_qp)
        x, status, lhs = self._subqp(self._cut_solver, problem, a, b, ca, cb, rhs, reduce=True)
        if x is None:
            return None, status
        if (lhs - rhs > _FEAS_TOL * (1.0 + np.abs(rhs))).any():
            return None, f"inaccurate ({status})"
        return x.clip(problem.lb, problem.ub), "optimal"

    def _subqp(
        self,
        solver,
        problem: SafetyProblem,
        a,
        b,
        ca,
        cb,
        rhs,
        lhs0=None,
        C=None,
        cols=None,
        reduce=False,
    ):
        """Solve ``min ½‖x - u_f‖²`` over the box and the rows ``ca·u_a + cb·u_b ≤ rhs`` by
        constraint generation on the sub-QP of the robots in violated rows.

        ``P = I`` and the box are separable, so a robot that appears in no row of the working
        set gets exactly its box-clipped nominal input, and the QP over the working set's robots
        alone gives the others.  Start from the clipped nominal input with the rows it violates;
        solve; add the rows the answer violates; repeat.  The working set only grows, so this
        ends, and its answer satisfies every row: it is the answer of the full QP (a relaxation
        whose minimizer is feasible for the full problem is its minimizer, the QP being strictly
        convex), and an infeasible working set makes the full QP infeasible.  When the rows
        involve more than half of the robots, the full QP is solved at once instead.  ``lhs0``:
        the row values at the clipped nominal input, and ``C``, ``cols`` the stacked
        coefficients ``[ca; cb]`` and their columns (:func:`_columns`), if known.  ``reduce``:
        the full QP may go to daqp without its unreachable rows (:meth:`_reduced_qp`; the
        cutting planes, whose cuts are mostly far from binding).  Returns ``(x | None, status,
        row values at x)``."""
        N = problem.n_robots
        lb, ub = problem.lb, problem.ub
        if C is None:
            C = np.concatenate((ca, cb))
        if cols is None:
            cols = _columns(a, b)
        if self._robot_count(N, a, b) > _FULL_QP_SHARE * N:
            # rows on most robots: one solve of the full QP (every row, every robot)
            if self._large_solver is not None and 2 * N >= LARGE_QP_VARS:
                solver = self._large_solver
            elif reduce and _reducible(solver, problem) and rhs.shape[0] >= _REDUCE_FROM:
                out = self._reduced_qp(solver, problem, C, cols, rhs)
                if out is not None:
                    return out
            G = self._dense_full(2 * N, C, cols)
            x, status = solver(problem.P, problem.q, G, rhs, lb, ub)
            return x, status, (G @ x if x is not None else None)
        x0 = (-problem.q).clip(lb, ub)
        x = x0
        lhs = lhs0 if lhs0 is not None else stacked_values(C, cols, x0)
        tol = _ADD_TOL * (1.0 + np.abs(rhs))
        new = lhs - rhs > tol
        work = np.zeros(rhs.shape[0], dtype=bool)
        status = "optimal"
        pos = np.empty(N, dtype=np.intp)
        while new.any():
            work |= new
            w = work.nonzero()[0]
            aw, bw = a[w], b[w]
            mark = np.zeros(N, dtype=bool)
            mark[aw] = True
            mark[bw] = True
            robots = mark.nonzero()[0]  # = np.unique of aw, bw (sorted)
            R = robots.shape[0]
            pos[robots] = np.arange(R)
            sub = np.empty(2 * R, dtype=np.intp)
            sub[0::2] = 2 * robots
            sub[1::2] = 2 * robots + 1
            G = _dense(2 * R, 2 * pos[aw], 2 * pos[bw], ca[:, w], cb[:, w])
            use = solver
            if self._large_solver is not None and 2 * R >= LARGE_QP_VARS:
                use = self._large_solver
            xs, status = use(self._eye(2 * R), problem.q[sub], G, rhs[w], lb[sub], ub[sub])
            if xs is None:
                return None, status, lhs
            x = x0.copy()
            x[sub] = xs
            lhs = stacked_values(C, cols, x)
            new = (lhs - rhs > tol) & ~work
        return x, status, lhs

    def _dense_full(self, n: int, C: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """The (m, n) dense rows of :func:`_dense_all` (by the compiled kernels when loaded: the
        same matrix)."""
        if self._kern is not None:
            G = np.zeros((C.shape[1], n))
            self._kern.dense_rows(C, cols, _EMPTY_IDX, True, G)
            return G
        return _dense_all(n, self._positions(n, cols), C)

    def _reduced_qp(self, solver, problem: SafetyProblem, C, cols, rhs):
        """The full QP of :meth:`_subqp` solved by daqp without the rows that none of its
        iterates can violate: the same answer bit for bit, or None (then solve it whole).

        daqp (dual active set) with ``P = I`` works on each row by itself (its scaling, its
        value at an iterate; the identity Hessian is diagonal, so no factor mixes rows) and only
        ever adds the most violated row to its working set.  The iterate at which it looks for
        that row minimizes ``½‖x - u_f‖²`` over the rows of its working set (the multipliers
        are non-negative there), a relaxation of the QP, so it lies in the ball
        ``‖x - u_f‖ ≤ ‖x* - u_f‖`` of the QP's answer ``x*``.  A row whose largest value over
        that ball, ``g·u_f + ‖g‖ r``, stays below its bound is never violated, never added, and
        changes no operation on the others: dropping it gives the same iterates, the same
        answer.  The rows are chosen with the radius of the backup (feasible for every
        stopping-ball row and cut, so usually no nearer than ``x*``), and the choice is checked
        afterwards with the radius of the answer itself (which then solves the full QP, every
        dropped row holding strictly); both radii carry a margin of 1 % + 1e-3 for the
        rounding of the iterates.  ``None`` when too few rows can go, when the reduced QP has
        no solution, or when the check fails: the caller then solves the full QP."""
        uf = -problem.q
        d = problem.backup.T.ravel() - uf
        radius = _REDUCE_GROW * math.sqrt(float(d @ d)) + _REDUCE_PAD
        m = rhs.shape[0]
        n = 2 * problem.n_robots
        kern = self._kern
        if kern is not None:  # the same expressions, compiled (formation.safety._kernels)
            norm, room, far = np.empty(m), np.empty(m), np.empty(m, bool)
            nfar = kern.reach(C, cols, uf, rhs, _REDUCE_TOL, radius, norm, room, far)
        else:
            v0 = stacked_values(C, cols, uf)
            norm = np.sqrt(C[0] * C[0] + C[1] * C[1]) + np.sqrt(C[2] * C[2] + C[3] * C[3])
            room = rhs - _REDUCE_TOL * (1.0 + np.abs(rhs)) - v0
            far = norm * radius < room
            nfar = int(np.count_nonzero(far))
        if 4 * nfar < m:  # too few rows to drop
            return None
        keep = (~far).nonzero()[0]  # NaN rows stay
        if kern is not None:
            G = np.zeros((keep.shape[0], n))
            kern.dense_rows(C, cols, keep, False, G)
        else:
            G = _dense_all(n, self._positions(n, cols[:, keep]), C[:, keep])
        hk = rhs[keep]
        x, status = solver(problem.P, problem.q, G, hk, problem.lb, problem.ub)
        if x is None:
            return None
        dx = x - uf
        r = _REDUCE_GROW * math.sqrt(float(dx @ dx)) + _REDUCE_PAD
        if (far & ~(norm * r < room)).any():  # a dropped row within reach of the answer
            return None
        # the row values at x: the callers test lhs - rhs > 1e-6 (1 + |rhs|); the dropped rows
        # are far below their bounds at x (any evaluation gives the same test), the kept ones
        # get the matrix product, and one within rounding of that threshold gets the full
        # matrix's product (the old numbers)
        if kern is not None:
            lhs = np.empty(m)
            kern.values(C, cols, x, lhs)
        else:
            lhs = stacked_values(C, cols, x)
        lk = lhs[keep] = G @ x
        gap = lk - hk - _FEAS_TOL * (1.0 + np.abs(hk))
        if (np.abs(gap) <= 1e-9 * (1.0 + np.abs(hk))).any():
            return x, status, self._dense_full(n, C, cols) @ x
        return x, status, lhs

    def _robot_count(self, N: int, a: np.ndarray, b: np.ndarray) -> int:
        """How many of the ``N`` robots appear in the rows ``(a, b)``; kept for the same
        read-only ``a``, ``b`` (the cached row structure)."""
        hit = self.__dict__.get("_count_cache")  # set on first use
        if hit is not None and hit[0] is a and hit[1] is b and hit[2] == N:
            return hit[3]
        used = np.zeros(N, dtype=bool)
        used[a] = True
        used[b] = True
        count = int(np.count_nonzero(used))
        if not (a.flags.writeable or b.flags.writeable):
            self._count_cache = (a, b, N, count)
        return count

    def _positions(self, n: int, cols: np.ndarray) -> np.ndarray:
        """(4, k) flat positions in a (k, n) matrix of the coefficients at the columns ``cols``
        (row r: ``r·n + cols[:, r]``), kept for the same read-only ``cols`` (the cached row
        structure)."""
        hit = self.__dict__.get("_pos_cache")  # set on first use
        if hit is not None and hit[0] is cols and hit[1] == n:
            return hit[2]
        pos = cols + np.arange(0, cols.shape[1] * n, n)
        if not cols.flags.writeable:
            self._pos_cache = (cols, n, pos)
        return pos

    def _eye(self, n: int) -> np.ndarray:
        eye = self._eyes.get(n)
        if eye is None:
            eye = self._eyes[n] = np.eye(n)
        return eye

    @staticmethod
    def _compact(problem: SafetyProblem, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """The rows ``idx`` as compact ``(a, b, ca, cb, C, cols)`` (``C = [ca; cb]`` and
        ``cols`` of :class:`SafetyProblem`; the arrays themselves for every row)."""
        if idx.shape[0] == problem.h.shape[0]:  # idx = 0 .. m-1
            return problem._a, problem._b, problem._ca, problem._cb, problem._C, problem._cols
        C = problem._C[:, idx]
        return problem._a[idx], problem._b[idx], C[:2], C[2:], C, problem._cols[:, idx]

    def _box_tol(self, lb: np.ndarray, ub: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lb - _FEAS_TOL, ub + _FEAS_TOL)``, kept while the box arrays are the same."""
        hit = self.__dict__.get("_box_tols")  # set on first use (per box arrays)
        if hit is None or hit[0] is not lb or hit[1] is not ub:
            hit = self._box_tols = (lb, ub, lb - _FEAS_TOL, ub + _FEAS_TOL)
        return hit[2], hit[3]

    def _solve_rows(self, problem, idx, soft_idx=None, hard_weight=None, rows=None, lhs0=None):
        """QP over the candidate rows ``idx``; rows in ``soft_idx`` get slack variables.
        ``rows``: the compact rows ``idx`` (:meth:`_compact`) and ``lhs0`` their values at the
        clipped nominal input, if already known (backup form)."""
        N = problem.n_robots
        n = 2 * N
        lb, ub = problem.lb, problem.ub
        hc = problem.h if idx.shape[0] == problem.h.shape[0] else problem.h[idx]
        if soft_idx is None and problem._check is not None:
            # backup form: the sub-QP of the robots in violated rows (constraint generation)
            if rows is None:
                rows = self._compact(problem, idx)
            x, status, lhs = self._subqp(self._solver, problem, *rows[:4], hc, lhs0, *rows[4:])
            if x is None:
                return None, status
            lbt, ubt = self._box_tol(lb, ub)
            if self._kern is not None:  # the same tests and clip, compiled
                tol, xc = np.empty(hc.shape[0]), np.empty(n)
                ok = self._kern.accept(lhs, hc, x, lbt, ubt, lb, ub, tol, xc)
                self._row_tol = (hc, tol)
                return (xc, "optimal") if ok else (None, f"inaccurate ({status})")
            tol = _FEAS_TOL * (1.0 + np.abs(hc))
            self._row_tol = (hc, tol)  # the same tolerance marks the active rows (solve)
            if (lhs - hc > tol).any() or (x < lbt).any() or (x > ubt).any():
                return None, f"inaccurate ({status})"
            return x.clip(lb, ub), "optimal"
        uf = -problem.q
        G = problem.dense_rows(idx)
        if soft_idx is None:
            x, status = self._solver(problem.P, problem.q, G, hc, lb, ub)
            if x is not None:
                tol = _FEAS_TOL * (1.0 + np.abs(hc))
                if (
                    np.any(G @ x - hc > tol)
                    or np.any(x < lb - _FEAS_TOL)
                    or np.any(x > ub + _FEAS_TOL)
                ):
                    return None, f"inaccurate ({status})"
                return x.clip(lb, ub), "optimal"
            return None, status
        # relaxation: slack e_k ≥ 0 on the rows of soft_idx (positions within idx)
        k = soft_idx.shape[0]
        w = np.full(k, self.relax_weight)
        if hard_weight is not None:
            w = hard_weight
        Gs = np.zeros((idx.shape[0], n + k))
        Gs[:, :n] = G
        Gs[soft_idx, n + np.arange(k)] = -1.0
        Ps = np.zeros((n + k, n + k))
        Ps[:n, :n] = problem.P
        Ps[n + np.arange(k), n + np.arange(k)] = w
        qs = np.concatenate([problem.q, np.sqrt(w)])
        lbs = np.concatenate([lb, np.zeros(k)])
        # a finite slack bound, never active: row r needs at most its largest violation over
        # the box, max(G_r u) - h_r (an infinite bound breaks quadprog and cvxopt)
        Gk = G[soft_idx]
        worst = np.maximum(Gk * lb, Gk * ub).sum(axis=1) - hc[soft_idx]
        ubs = np.concatenate([ub, np.maximum(worst, 0.0) + 1.0])
        x, status = self._relax_solver(Ps, qs, Gs, hc, lbs, ubs)
        if x is None:
            return None, status
        slack = np.maximum(x[n:], 0.0)
        xs = np.clip(x[:n], lb, ub)
        viol = G @ xs - hc
        viol[soft_idx] -= slack
        if np.any(viol > 1e-6 * (1.0 + np.abs(hc))):
            return None, f"inaccurate ({status})"
        del uf
        return xs, "relaxed"

    def solve(self, problem: SafetyProblem) -> SafetyResult:
        """Solve a built problem and apply the ``on_infeasible`` policy."""
        t0 = time.perf_counter()
        N = problem.n_robots
        uf = -problem.q
        lb, ub = problem.lb, problem.ub
        idx = problem.candidate.nonzero()[0]
        fallback = None
        theta = 1.0
        self._row_tol = None
        self.counts["cycles"] += 1
        hard_ok = True
        certified_ok = False
        lhs_uf = None  # every row's value at u_f, when the nominal check computed them
        rows = lhs0 = None
        if idx.size:
            rows = self._compact(problem, idx)
        every = idx.shape[0] == problem.h.shape[0]
        kern = self._kern
        met = False  # u_f in the box meets every candidate row
        if kern is not None and idx.size:  # the same clip, values and tests, compiled
            xc, lhs0 = np.empty(uf.shape[0]), np.empty(idx.shape[0])
            hc = problem.h if every else problem.h[idx]
            code = kern.nominal(uf, lb, ub, rows[4], rows[5], hc, xc, lhs0)
            inbox, met = code > 0, code == 2
            if not inbox:
                lhs0 = None
        else:
            xc = uf.clip(lb, ub)
            inbox = bool((xc == uf).all())  # lb ≤ u_f ≤ ub
            if idx.size and inbox:
                # the candidate rows at u_f (= the clipped u_f, as it is in the box)
                lhs0 = stacked_values(rows[4], rows[5], uf)
                met = bool((lhs0 <= (problem.h if every else problem.h[idx])).all())
        if idx.size == 0:
            x = xc
            status = "nominal" if inbox else "box"
        elif met:
            x, status = uf, "nominal"
            if every:
                lhs_uf = lhs0
        else:
            x, status = self._solve_rows(problem, idx, rows=rows, lhs0=lhs0)
            safe = problem._check.get("rhs_safe") if problem._check is not None else None
            if x is None and safe is not None:
                # rows outside the safe set asked for recovery and cannot all get it: the
                # certified targets ("no worse"), which the backup meets
                problem.h = np.concatenate([problem.h[: -safe.size], safe])
                problem._check["used_safe"] = True
                x, status = self._solve_rows(problem, idx, rows=rows, lhs0=lhs0)
            if x is None and self.on_infeasible == "relax":
                soft = problem.soft[idx] if problem.soft is not None else np.zeros(idx.size, bool)
                x2, st2 = (None, status)
                if soft.any():
                    x2, st2 = self._solve_rows(problem, idx, np.flatnonzero(soft))
                certified = self._certified(problem)[idx]
                if x2 is None and certified.any() and CERTIFIED_WEIGHT is None:
                    # the hard rows the backup certifies (robot pairs, static obstacles, walls)
                    # are jointly feasible: keep them, relax the moving-obstacle rows too
                    # (weighted 100 × the soft rows), with the least violation
                    loose = np.flatnonzero(~certified)
                    w = np.where(soft[loose], self.relax_weight, 100.0 * self.relax_weight)
                    x2, st2 = self._solve_rows(problem, idx, loose, w)
                    hard_ok = False
                    certified_ok = x2 is not None
                if x2 is None:
                    # hard rows conflict too: least violation, hard rows weighted 100 × more
                    # than the soft ones (the certified ones CERTIFIED_WEIGHT ×)
                    w = np.where(soft, self.relax_weight, 100.0 * self.relax_weight)
                    if CERTIFIED_WEIGHT is not None:
                        w = np.where(certified, CERTIFIED_WEIGHT * self.relax_weight, w)
                    x2, st2 = self._solve_rows(problem, idx, np.arange(idx.size), w)
                    hard_ok = False
                    certified_ok = False
                if x2 is not None:
                    x, status = x2, "relaxed"
                    self.counts["relaxed"] += 1
                    self._event(problem, f"infeasible -> {st2}", "relax", "relax")
                else:
                    status = st2
            if x is None:
                hard_ok = False
                x, fallback = self._fallback(problem, status)
        if problem._check is not None and fallback is None and (hard_ok or certified_ok):
            x0 = x
            x, theta = self._verified(problem, x)
            if theta < 1.0:
                self.counts["backtrack"] += 1
            if status == "nominal" and x is not x0:
                # the nominal input passed the linear rows but not the exact check: the answer
                # is the cutting-plane QP's or the interpolation's, not the nominal input
                status = "optimal"
        counted = status if status in self.counts else "infeasible"
        if fallback is None and status != "relaxed":
            self.counts[counted] += 1
        if hard_ok:
            self._streak = 0
        else:
            self._streak += 1
            self.max_infeasible_streak = max(self.max_infeasible_streak, self._streak)
        U = x.reshape(N, 2).T.copy()
        tol = self._row_tol  # the sub-QP's check on every row: its tolerances (_ACTIVE_TOL)
        reuse = tol is not None and tol[0] is problem.h and _ACTIVE_TOL == _FEAS_TOL
        if kern is not None and problem._C is not None:  # the same values and test, compiled
            mask = np.empty(problem.h.shape[0], bool)
            h = problem.h
            kern.active(problem._C, problem._cols, x, h, tol[1] if reuse else h, reuse, mask)
            active = mask.nonzero()[0]
        else:
            # the nominal input returned as it is: its row values are the nominal check's
            slack = problem.h - (lhs_uf if lhs_uf is not None and x is uf else problem.values(x))
            if not reuse:
                tol = (None, _ACTIVE_TOL * (1.0 + np.abs(problem.h)))
            active = (slack <= tol[1]).nonzero()[0]
        self._last_u = U
        self._last_kept = fallback == "keep_last"
        return SafetyResult(
            u=U,
            status=status,
            active=active,
            h=problem.barrier,
            rows=problem.rows,
            build_time_s=problem.build_time_s,
            solve_time_s=time.perf_counter() - t0,
            fallback=fallback,
            problem=problem,
            theta=theta,
            relaxed=status == "relaxed",
        )

    @staticmethod
    def _unsatisfiable_rows(problem: SafetyProblem) -> np.ndarray:
        """Rows that no input in the box satisfies on their own (``min_box Gx > h``)."""
        lb, ub = problem.lb, problem.ub
        low = np.zeros(problem.h.shape[0])
        for blk, c in ((problem._a, problem._ca), (problem._b, problem._cb)):
            for k in (0, 1):  # x and y component of the block
                col = 2 * blk + k
                low += np.minimum(c[k] * lb[col], c[k] * ub[col])
        return np.flatnonzero(low > problem.h + _FEAS_TOL * (1.0 + np.abs(problem.h)))

    def _describe_rows(self, problem: SafetyProblem, idx: np.ndarray, limit: int = 3) -> str:
        rows = problem.rows
        parts = []
        for r in idx[:limit]:
            a, b = rows.robots[r]
            who = f"robot {a}" if b < 0 else f"robots {a}, {b}"
            if rows.other[r] >= 0:
                label = {"arena": "wall", "velocity": "octagon face"}.get(rows.kind[r], "obstacle")
                who += f", {label} {rows.other[r]}"
            parts.append(f"row {r} ({rows.kind[r]}: {who}, h = {problem.barrier[r]:.3g})")
        more = f" and {idx.size - limit} more" if idx.size > limit else ""
        hint = (
            " (h < 0: the row needs ḣ ≥ -ε(h) > 0, but its input coefficient v⊥ P_ijᵀ vanishes "
            "as the approach speed v⊥ → 0; cbf_form='sampled' steers a pair at rest back)"
            if self.cbf_form != "sampled"
            and np.any((problem.barrier[idx] < 0) & (rows.kind[idx] != "velocity"))
            else ""
        )
        return "; no input in the box satisfies " + ", ".join(parts) + more + hint

    def _event(self, problem: SafetyProblem, status: str, policy: str, applied: str) -> None:
        min_h = float(problem.barrier.min()) if problem.barrier.size else math.inf
        self.events.append(
            {
                "cycle": self.counts["cycles"] - 1,
                "status": status,
                "policy": policy,
                "applied": applied,
                "min_h": min_h,
                "worst_hard_h": problem.worst_hard_h,
                "rows": self._unsatisfiable_rows(problem).tolist(),
            }
        )

    def brake_input(self, problem: SafetyProblem) -> np.ndarray:
        """(2, N) brake along each robot's velocity, ``-min(β_i, σ_i/Δt) v̂_i`` [m/s²]: in the
        box (``β ≤ α``) and never reversing a slow robot (``Δt`` = ``sample_time``, default
        0.01 s)."""
        if problem.backup is not None:  # backup form: the certified backup (frame or world)
            return problem.backup
        return _backup.backup_input(problem.velocity, self._brake, self._dt)

    def _fallback(self, problem: SafetyProblem, status: str) -> tuple[np.ndarray, str]:
        """Apply ``on_infeasible``; returns the input and the fallback actually applied."""
        self.counts["infeasible"] += 1
        min_h = float(problem.barrier.min()) if problem.barrier.size else math.inf
        if self.on_infeasible == "raise":
            bad = self._unsatisfiable_rows(problem)
            why = self._describe_rows(problem, bad) if bad.size else ""
            raise InfeasibleSafetyQP(
                f"SafetyFilter: the safety QP has no solution (solver {self.solver_name!r}, "
                f"status {status!r}, {problem.h.shape[0]} rows, min barrier h = {min_h:.3g})"
                f"{why}; choose on_infeasible='relax' (least violation of the soft rows, then "
                "brake) or 'brake' to fall back instead",
                problem,
            )
        policy = self.on_infeasible
        if (
            policy == "keep_last"
            and self._last_u is not None
            and self._last_u.shape[1] == problem.n_robots
            and not self._last_kept
        ):
            # at most one step of the last command, then brake
            x = self._last_u.T.ravel()
            applied = "keep_last"
        else:
            x = self.brake_input(problem).T.ravel()
            applied = "brake"
        self.counts[applied] += 1
        self._event(problem, status, policy, applied)
        return x, applied

    def filter(
        self,
        P: Any,
        V: Any,
        U_nominal: Any,
        obstacles: Iterable[Any] | ObstacleSet = (),
    ) -> SafetyResult:
        """Return the safe input closest to ``U_nominal`` (2, N) [m/s²] (method-notes §A.6).

        A nominal input in the box that satisfies every candidate row is checked (backup form:
        against the exact discrete conditions) and returned without a solver call (status
        ``"nominal"``)."""
        return self.solve(self.build(P, V, U_nominal, obstacles))

    __call__ = filter

    def reset(self) -> None:
        """Forget the last command and clear events and counters."""
        self._last_u = None
        self.events.clear()
        for key in self.counts:
            self.counts[key] = 0
        self._last_kept = False
        self._streak = 0
        self.max_infeasible_streak = 0
