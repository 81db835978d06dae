"""The CBF safety filter: build the QP of method-notes §A.6 from the barriers, solve it, apply the
infeasibility policy.

The filter returns the input closest to the nominal one (eq. (21) of the paper, ``U_f`` in [22])
that satisfies every barrier row and the box ``|u_i| ≤ α_i``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from formation.errors import (
    ConfigError,
    InfeasibleSafetyQP,
    RangeError,
    RobotIdError,
    ShapeError,
)
from formation.safety._pairs import PairSpec
from formation.safety._pairs import evaluate as evaluate_pairs
from formation.safety.arena import ArenaBarrier
from formation.safety.collision import RobotCollisionBarrier
from formation.safety.obstacle import ObstacleBarrier, ObstacleSet, obstacle_set
from formation.safety.overstretch import OverstretchBarrier
from formation.safety.problem import BarrierRows, RowInfo, SafetyProblem
from formation.safety.sheet_obstacle import SheetObstacleBarrier, contour_edges
from formation.safety.solvers import SOLVERS, QPSolver
from formation.safety.velocity import VelocityLimitBarrier
from formation.validation import as_array, check_choice, check_int, check_scalar, reject_unknown

__all__ = ["CBF_FORMS", "DEFAULTS", "POLICIES", "SafetyFilter", "SafetyResult"]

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
    "virtual_agents_per_edge": 4,
    "arena": None,
    "arena_margin": None,
    "collision_gain": 3.0,
    "stretch_gain": 1.0,
    "cbf_form": "exact",
    "sample_time": None,
    "solver": "piqp",
    "solver_options": None,
    "on_infeasible": "raise",
    "sensing_radius": 1.0,
    "sensing_from": 20,
    "velocity_limit": None,
    "velocity_gain": 10.0,
}

POLICIES = ("raise", "brake", "keep_last")
CBF_FORMS = ("exact", "paper_eq29", "sampled")

_ACTIVE_TOL = 1e-6
_FEAS_TOL = 1e-6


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
    fallback : None, or the fallback applied (``"brake"`` or ``"keep_last"``).
    problem : the QP that was solved.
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

    @property
    def min_h(self) -> float:
        """Smallest barrier value (``inf`` with no rows)."""
        return float(self.h.min()) if self.h.size else math.inf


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
    ``velocity_gain`` [1/s] of those rows.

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
        if self.cbf_form != "sampled" and self.sample_time is not None:
            raise ConfigError(
                f"sample_time is only used with cbf_form='sampled', got cbf_form="
                f"{self.cbf_form!r} and sample_time={self.sample_time}"
            )
        solver = cfg["solver"]
        if not callable(solver):
            check_choice("solver", solver, SOLVERS)
        opts = cfg["solver_options"]
        if opts is not None and not isinstance(opts, dict):
            raise ConfigError(f"solver_options must be a dict or None, got {opts!r:.60}")
        self._solver = QPSolver(solver, opts)
        self.on_infeasible = check_choice("on_infeasible", cfg["on_infeasible"], POLICIES)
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
        self.events: list[dict[str, Any]] = []
        self.counts: dict[str, int] = dict.fromkeys(
            ("cycles", "optimal", "nominal", "box", "infeasible", "brake", "keep_last"), 0
        )
        self._n: int | None = None
        self._last_u: np.ndarray | None = None

    # ------------------------------------------------------------------ configuration
    @property
    def options(self) -> dict[str, Any]:
        """The keyword options as given (plus defaults); ``SafetyFilter(**f.options)`` rebuilds."""
        return dict(self._cfg)

    @property
    def solver_name(self) -> str:
        return self._solver.name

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
            brake = alpha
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
                    self.sensing_radius,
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
                    self.obstacle_margin,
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
        self._specs: dict[int, PairSpec] = {}
        self._n = N
        self._last_u = None

    # ------------------------------------------------------------------ build / solve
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
        P = as_array("P", P, (2, None))
        N = P.shape[1]
        if N == 0:
            raise ShapeError("P must have at least one robot column, got shape (2, 0)")
        V = as_array("V", V, (2, N))
        Uf = as_array("U_nominal", U_nominal, (2, N))
        obs = obstacle_set(obstacles)
        self._setup(N)
        alpha = self._alpha
        M = obs.size
        spec = self._specs.get(M)
        if spec is None:
            spec = PairSpec.concat([b.spec(N, M) for b in self._pair_barriers])
            self._specs[M] = spec
        blocks: list[BarrierRows] = []
        if spec.a.size:
            R = self.sensing_radius if N >= self.sensing_from else None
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
                )
            )
        blocks.extend(b.rows(P, V, self._brake, obs, alpha) for b in self._row_barriers)
        if not blocks:
            z = np.zeros(0)
            blk = BarrierRows.make("collision", z, z, z, z, np.zeros((2, 0)), z, z, z)
        elif len(blocks) == 1:
            blk = blocks[0]
        else:
            cat = np.concatenate
            blk = BarrierRows(
                **{
                    name: cat([getattr(x, name) for x in blocks], axis=-1)
                    for name in BarrierRows.__dataclass_fields__
                }
            )
        a, b, coef, rhs = blk.a, blk.b, blk.coef, blk.rhs
        ca = coef * blk.wa
        cb = coef * blk.wb
        # max over the box of each row's left side: rows that cannot bind are left to no solver
        reach = (np.abs(ca[0]) + np.abs(ca[1])) * alpha[a] + (
            np.abs(cb[0]) + np.abs(cb[1])
        ) * alpha[b]
        rows = RowInfo(
            kind_code=blk.kind,
            robots=np.stack([a, np.where(blk.wb != 0.0, b, -1)], axis=1),
            other=blk.other,
            nu=blk.nu,
        )
        problem = SafetyProblem(
            n_robots=N,
            P=self._P,
            q=-Uf.ravel(order="F"),
            h=rhs,
            lb=self._lb,
            ub=self._ub,
            barrier=blk.h,
            scale=blk.scale,
            rows=rows,
            candidate=reach > rhs,
            _a=a,
            _b=b,
            _ca=ca,
            _cb=cb,
            alpha=alpha,
            velocity=V,
        )
        problem.build_time_s = time.perf_counter() - t0
        return problem

    def solve(self, problem: SafetyProblem) -> SafetyResult:
        """Solve a built problem and apply the ``on_infeasible`` policy."""
        t0 = time.perf_counter()
        N = problem.n_robots
        uf = -problem.q
        lb, ub = problem.lb, problem.ub
        idx = np.flatnonzero(problem.candidate)
        fallback = None
        self.counts["cycles"] += 1
        if idx.size == 0:
            x = np.clip(uf, lb, ub)
            status = "nominal" if np.array_equal(x, uf) else "box"
        elif (
            np.all(uf >= lb)
            and np.all(uf <= ub)
            and np.all(problem.lhs(uf.reshape(N, 2).T, idx) <= problem.h[idx])
        ):
            x, status = uf, "nominal"
        else:
            G = problem.dense_rows(idx)
            hc = problem.h[idx]
            x, status = self._solver(problem.P, problem.q, G, hc, lb, ub)
            if x is not None:
                tol = _FEAS_TOL * (1.0 + np.abs(hc))
                if (
                    np.any(G @ x - hc > tol)
                    or np.any(x < lb - _FEAS_TOL)
                    or np.any(x > ub + _FEAS_TOL)
                ):
                    x, status = None, f"inaccurate ({status})"
                else:
                    x = np.clip(x, lb, ub)
                    status = "optimal"
            if x is None:
                x, fallback = self._fallback(problem, status)
        self.counts[status if status in self.counts else "infeasible"] += fallback is None
        U = x.reshape(N, 2).T.copy()
        slack = problem.h - problem.lhs(U)
        active = np.flatnonzero(slack <= _ACTIVE_TOL * (1.0 + np.abs(problem.h)))
        self._last_u = U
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
                f"{why}; choose on_infeasible='brake' or 'keep_last' to fall back instead",
                problem,
            )
        policy = self.on_infeasible
        if (
            policy == "keep_last"
            and self._last_u is not None
            and self._last_u.shape[1] == problem.n_robots
        ):
            x = self._last_u.T.ravel()
            applied = "keep_last"
        else:
            # maximal braking, u_i = -α_i sign(ṗ_i) per component (method-notes §A.6)
            x = (-problem.alpha * np.sign(problem.velocity)).T.ravel()
            applied = "brake"
        self.counts[applied] += 1
        self.events.append(
            {
                "cycle": self.counts["cycles"] - 1,
                "status": status,
                "policy": policy,
                "applied": applied,
                "min_h": min_h,
                "rows": self._unsatisfiable_rows(problem).tolist(),
            }
        )
        return x, applied

    def filter(
        self,
        P: Any,
        V: Any,
        U_nominal: Any,
        obstacles: Iterable[Any] | ObstacleSet = (),
    ) -> SafetyResult:
        """Return the safe input closest to ``U_nominal`` (2, N) [m/s²] (method-notes §A.6)."""
        return self.solve(self.build(P, V, U_nominal, obstacles))

    __call__ = filter

    def reset(self) -> None:
        """Forget the last command and clear events and counters."""
        self._last_u = None
        self.events.clear()
        for key in self.counts:
            self.counts[key] = 0
