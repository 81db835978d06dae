"""QP back ends for the safety filter, imported lazily (none is needed to import the package).

A solver is either a name from :data:`SOLVERS` or a callable
``solve(P, q, G, h, lb, ub) -> (x | None, status)`` where ``status == "optimal"`` means solved;
exported testbed scripts plug in :func:`cvxopt_qp` (or their own adapter) that way.

Names: ``"piqp"`` (default; called natively, warm-started when the problem size repeats),
``"daqp"`` (called natively with the arrays qpsolvers would pass), ``"quadprog"``,
``"osqp"`` through qpsolvers, and ``"cvxopt"`` called
directly with its options passed per call (``cvxopt.solvers.options`` is never written; qpsolvers
writes it when imported, so the import below restores the caller's options).

``"proxqp"`` is no longer selectable (:data:`WITHDRAWN`, docs/safety.md *QP corpus*).

Polishing.  For the solvers in :data:`POLISHED` an ``"optimal"`` answer is handed to
:func:`formation.safety.qp_polish.polish`, which solves the KKT system on the active set read off
the answer exactly and keeps the result only when it verifies as a KKT point (primal feasibility
to 1e-9, non-negative multipliers, stationarity to 1e-9 per component); otherwise the solver's
answer is kept.  Only answers already reported optimal are polished, so an infeasible verdict is
never changed.  The interior-point (piqp, cvxopt) and first-order (osqp) solvers stop at their
tolerance, up to 3.6e-3 from the solution on the filter's degenerate QPs (a bound or row active
with a zero multiplier); polished they agree with daqp to 5e-13 on the QP corpus.  daqp (the
default) and the internal sparse piqp are not polished: daqp's answer is already an exact
vertex solution, and both sit on the control loop.  ``solver_options={"kkt_polish": False}``
switches it off, ``True`` on (also for daqp).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from formation.errors import ConfigError, SolverError
from formation.safety.qp_polish import polish
from formation.validation import check_choice, did_you_mean

__all__ = [
    "DEFAULT_OPTIONS",
    "POLISHED",
    "SOLVERS",
    "WITHDRAWN",
    "QPSolver",
    "check_solver_name",
    "cvxopt_qp",
    "make_solver",
]

#: Selectable solver names.
SOLVERS = ("piqp", "daqp", "quadprog", "osqp", "cvxopt")
#: Variables from which the default safety filter (backup form) hands a QP to piqp's sparse
#: solver instead of daqp (``"piqp_sparse"``, internal; see :class:`_PiqpSparse`).
LARGE_QP_VARS = 160
#: Back ends the filter selects itself, not selectable by name in a config.
_INTERNAL = ("piqp_sparse",)
#: Solvers whose "optimal" answers are polished (:func:`formation.safety.qp_polish.polish`)
#: unless ``kkt_polish=False`` is among the options.
POLISHED = ("piqp", "quadprog", "osqp", "cvxopt")

#: Solvers no longer selectable, with the reason (measured on the QP corpus of
#: tests/formation/safety/data, tools/record_qp_corpus.py).
WITHDRAWN: dict[str, str] = {
    "proxqp": (
        "no proxqp (proxsuite) settings were found that are both accurate and terminating "
        "on the filter's QPs: at eps_abs 1e-12 it runs to max_iter (10,000 iterations, "
        "minutes) on the relaxation QPs (slack weights 1e6-1e8) and the filter then brakes; at "
        "eps_abs 1e-9 its answers are off by up to 1.1e-4 (it checks no complementarity), and "
        "with its duality-gap check it again hits max_iter on 2 of 137 corpus QPs (225 s on one)"
    ),
}


def check_solver_name(name: str) -> str:
    """Return ``name`` if it is in :data:`SOLVERS`; a withdrawn name raises
    :class:`~formation.errors.ConfigError` with the reason, any other name a ``RangeError``."""
    if name in WITHDRAWN:
        raise ConfigError(
            f"solver {name!r} is no longer selectable: {WITHDRAWN[name]}; choose one of "
            f"{', '.join(map(repr, SOLVERS))} (or pass a callable solve(P, q, G, h, lb, ub))"
        )
    return check_choice("solver", name, SOLVERS)


#: Per-solver options used unless overridden.  The accuracy of piqp, osqp and cvxopt comes
#: from the KKT polish (:data:`POLISHED`); their own tolerances only need to find the active set
#: (measured on the QP corpus, tests/formation/safety/test_safety_qp_corpus.py).
DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    # the duality gap stays at piqp's default (1e-8): unpolished, its interior point ends up to
    # 3.6e-3 from daqp on degenerate corpus QPs; at a gap of 1e-14 it reaches max_iter on 2
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 500},
    # daqp's default primal tolerance (1e-6) accepts a row violated by 7e-7 and then ends on
    # another vertex, up to 2.7e-4 from the optimum on coupled QPs (N >= 50; QP corpus)
    "daqp": {"primal_tol": 1e-9},
    "quadprog": {},
    # at eps 1e-10 osqp needed up to 200,000 iterations (20-40 s) and still failed on 3 corpus
    # QPs; at 1e-6 it finds the active set of all of them in < 0.5 s each and the polish
    # makes the answer exact (at 1e-5 the polish fails on 2, the answer then 1.8e-3 off)
    "osqp": {
        "eps_abs": 1e-6,
        "eps_rel": 1e-6,
        "max_iter": 50000,
        "polishing": True,
        "verbose": False,
        "raise_error": False,
    },
    # one step of iterative refinement of the KKT solves (as the export's adapter,
    # harness/export/templates/cvxopt_qp.py): without it cvxopt stopped "unknown" on a
    # feasible N = 20 corpus QP (p074)
    "cvxopt": {
        "abstol": 1e-10,
        "reltol": 1e-10,
        "feastol": 1e-10,
        "maxiters": 200,
        "refinement": 1,
    },
}

SolveFn = Callable[..., tuple[Any, str]]


def cvxopt_qp(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    options: Mapping[str, Any] | None = None,
) -> tuple[np.ndarray | None, str]:
    """Solve the QP with ``cvxopt.solvers.qp``, box bounds stacked as rows, options per call.

    Depends on numpy and cvxopt only, so it runs on the Robotarium server.
    """
    try:
        import cvxopt
        from cvxopt import solvers
    except ImportError as exc:  # pragma: no cover - cvxopt is installed in CI
        raise SolverError(f"solver 'cvxopt' is not available: {exc}") from None
    n = q.shape[0]
    eye = np.eye(n)
    Gs = np.vstack([G, eye, -eye])
    hs = np.concatenate([h, ub, -lb])
    opts = {"show_progress": False, **DEFAULT_OPTIONS["cvxopt"], **dict(options or {})}
    try:
        res = solvers.qp(
            cvxopt.matrix(np.asarray(P, dtype=float)),
            cvxopt.matrix(np.asarray(q, dtype=float)),
            cvxopt.matrix(Gs),
            cvxopt.matrix(hs),
            options=opts,
        )
    except (ValueError, ArithmeticError) as exc:
        return None, f"cvxopt: {exc}"
    if res["status"] != "optimal":
        return None, str(res["status"])
    return np.array(res["x"]).reshape(-1), "optimal"


def _import_qpsolvers():
    """Import qpsolvers without leaving its write to ``cvxopt.solvers.options`` behind."""
    try:
        from cvxopt import solvers as cvx_solvers
    except ImportError:  # pragma: no cover
        cvx_solvers = None
    saved = dict(cvx_solvers.options) if cvx_solvers is not None else None
    try:
        import qpsolvers
    except ImportError as exc:  # pragma: no cover
        raise SolverError(f"qpsolvers is not available: {exc}") from None
    finally:
        if cvx_solvers is not None:
            cvx_solvers.options.clear()
            cvx_solvers.options.update(saved)
    return qpsolvers


class _Piqp:
    """Native piqp dense solver, re-set-up when the size changes, updated (warm) otherwise."""

    def __init__(self, options: Mapping[str, Any]) -> None:
        try:
            import piqp
        except ImportError as exc:
            raise SolverError(f"solver 'piqp' is not available: {exc}") from None
        self._piqp = piqp
        self._options = dict(options)
        self._solver = None
        self._shape: tuple[int, int] | None = None

    def __call__(self, P, q, G, h, lb, ub):
        piqp = self._piqp
        Gf = np.asfortranarray(G)
        shape = Gf.shape
        if self._solver is None or shape != self._shape:
            s = piqp.DenseSolver()
            s.settings.verbose = False
            for key, value in self._options.items():
                if not hasattr(s.settings, key):
                    names = [k for k in dir(s.settings) if not k.startswith("_")]
                    raise ConfigError(
                        f"solver_options: piqp has no setting {key!r}{did_you_mean(key, names)}"
                    )
                setattr(s.settings, key, value)
            s.setup(np.asfortranarray(P), q, None, None, Gf, None, h, lb, ub)
            self._solver, self._shape = s, shape
        else:
            self._solver.update(c=q, G=Gf, h_u=h, x_l=lb, x_u=ub)
        status = self._solver.solve()
        if status == piqp.PIQP_SOLVED:
            return np.array(self._solver.result.x), "optimal"
        if status == piqp.PIQP_PRIMAL_INFEASIBLE:
            self._solver = None
            return None, "infeasible"
        self._solver = None
        return None, f"piqp: {status}"


class _PiqpSparse:
    """Native piqp sparse solver, set up per call (the sizes change from cycle to cycle).

    Used by the default safety filter for large coupled QPs (:data:`LARGE_QP_VARS` variables or
    more), where the dense daqp's cost grows as n³ and its primal tolerance (1e-6) let it stop
    2.7e-4 away from the optimum on a 400-variable filter QP that piqp and quadprog agreed on to
    3e-11.  Not a selectable name."""

    def __init__(self, options: Mapping[str, Any]) -> None:
        try:
            import piqp
            from scipy import sparse
        except ImportError as exc:
            raise SolverError(f"solver 'piqp' (sparse) is not available: {exc}") from None
        self._piqp = piqp
        self._sparse = sparse
        self._options = dict(options)

    def __call__(self, P, q, G, h, lb, ub):
        piqp, sparse = self._piqp, self._sparse
        s = piqp.SparseSolver()
        s.settings.verbose = False
        for key, value in self._options.items():
            setattr(s.settings, key, value)
        s.setup(sparse.csc_matrix(P), q, None, None, sparse.csc_matrix(G), None, h, lb, ub)
        status = s.solve()
        if status == piqp.PIQP_SOLVED:
            return np.array(s.result.x), "optimal"
        if status == piqp.PIQP_PRIMAL_INFEASIBLE:
            return None, "infeasible"
        return None, f"piqp: {status}"


class _Daqp:
    """Native daqp (dual active set), called as qpsolvers calls it (same arrays, so the same
    answer) without building a qpsolvers ``Problem`` per call: box bounds as the first ``n``
    simple constraints, then the rows ``G x ≤ h`` (lower bound -1e30)."""

    def __init__(self, options: Mapping[str, Any]) -> None:
        try:
            import daqp
        except ImportError as exc:
            raise SolverError(f"solver 'daqp' is not available: {exc}") from None
        from ctypes import c_int

        self._solve = daqp.solve
        # the ctypes int as a numpy dtype once (converting the ctypes type costs more than the
        # array it types)
        self._sense_dtype = np.dtype(c_int)
        self._low = np.full(0, -1e30)
        self._options = dict(options)

    def __call__(self, P, q, G, h, lb, ub):
        n, m = q.shape[0], G.shape[0]
        bupper = np.concatenate((ub, h))
        low = self._low
        if low.shape[0] < m:  # -1e30 below every row, kept for the largest row count seen
            low = self._low = np.full(m, -1e30)
        blower = np.concatenate((lb, low[:m]))
        A = G if m else np.zeros((0, n))
        sense = np.zeros(n + m, dtype=self._sense_dtype)
        try:
            x, _obj, exitflag, _info = self._solve(
                P, q, A, bupper, blower, sense, primal_start=None, **self._options
            )
        except Exception as exc:  # daqp's own argument errors
            return None, f"daqp: {type(exc).__name__}: {exc}"
        if exitflag > 0:
            return x, "optimal"
        return None, "not_found"


class _QpSolvers:
    """A qpsolvers back end by name.

    quadprog is called on the Jacobi-scaled problem ``x = D y``, ``D = diag(P)^(-1/2)`` (unit
    diagonal Hessian): on a relaxation QP whose ``P`` diagonal spans 1 to 1e8 (slack weights)
    its dual active-set method declared feasible rows "inconsistent" (QP corpus p000).  With
    ``P = I`` the scaling is the identity, exactly."""

    def __init__(self, name: str, options: Mapping[str, Any]) -> None:
        qpsolvers = _import_qpsolvers()
        if name not in qpsolvers.available_solvers:
            raise SolverError(
                f"solver {name!r} is not installed (qpsolvers has {qpsolvers.available_solvers})"
            )
        self._qp = qpsolvers
        self._name = name
        self._options = dict(options)
        self._sparse = name == "osqp"
        self._jacobi = name == "quadprog"

    def __call__(self, P, q, G, h, lb, ub):
        P_, G_ = P, G
        s = None
        if self._jacobi:
            d = np.diag(P)
            if np.all(d > 0.0) and np.all(np.isfinite(d)):
                s = 1.0 / np.sqrt(d)
                P_, q, G_, lb, ub = P * np.outer(s, s), q * s, G * s, lb / s, ub / s
        if self._sparse:
            from scipy import sparse

            P_, G_ = sparse.csc_matrix(P), sparse.csc_matrix(G)
        problem = self._qp.Problem(
            P_, q, G_ if G.shape[0] else None, h if G.shape[0] else None, lb=lb, ub=ub
        )
        try:
            sol = self._qp.solve_problem(problem, solver=self._name, **self._options)
        except Exception as exc:  # the back end's own error types differ per solver
            return None, f"{self._name}: {type(exc).__name__}: {exc}"
        if not sol.found or sol.x is None:
            return None, "not_found"
        x = np.asarray(sol.x, dtype=float)
        return (x if s is None else x * s), "optimal"


class _Cvxopt:
    def __init__(self, options: Mapping[str, Any]) -> None:
        self._options = dict(options)

    def __call__(self, P, q, G, h, lb, ub):
        return cvxopt_qp(P, q, G, h, lb, ub, self._options)


class QPSolver:
    """A named back end (or a user callable) with a uniform call ``(P, q, G, h, lb, ub)``.

    The back end is created on first call, so constructing this imports nothing.
    """

    def __init__(self, solver: str | SolveFn = "piqp", options: Mapping[str, Any] | None = None):
        if isinstance(solver, str) and solver not in _INTERNAL:
            check_solver_name(solver)
        self.solver = solver
        self.name = solver if isinstance(solver, str) else getattr(solver, "__name__", "callable")
        user = dict(options or {})
        flag = user.pop("kkt_polish", None)
        if flag is not None and not isinstance(flag, bool):
            raise ConfigError(f"solver_options: kkt_polish must be True or False, got {flag!r}")
        #: polish "optimal" answers (:mod:`formation.safety.qp_polish`)
        self.polish = flag if flag is not None else solver in POLISHED
        self._user_options = user
        self._impl: SolveFn | None = None if isinstance(solver, str) else solver

    def _make(self) -> SolveFn:
        name = self.solver
        opts = {**DEFAULT_OPTIONS.get(name, {}), **self._user_options}
        if name == "piqp":
            return _Piqp(opts)
        if name == "cvxopt":
            return _Cvxopt(opts)
        if name == "daqp":
            return _Daqp(opts)
        if name == "piqp_sparse":
            return _PiqpSparse({**DEFAULT_OPTIONS["piqp"], **self._user_options})
        return _QpSolvers(name, opts)

    def __call__(self, P, q, G, h, lb, ub) -> tuple[np.ndarray | None, str]:
        """Solve; returns ``(x, "optimal")`` or ``(None, status)``."""
        if self._impl is None:
            self._impl = self._make()
        out = self._impl(P, q, G, h, lb, ub)
        try:
            x, status = out
        except (TypeError, ValueError):
            raise SolverError(
                f"solver {self.name!r} must return (x or None, status str), got {out!r:.80}"
            ) from None
        if x is None:
            return None, str(status)
        if type(x) is not np.ndarray or x.dtype != np.float64 or x.ndim != 1:
            x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape[0] != q.shape[0]:
            raise SolverError(
                f"solver {self.name!r} returned x of length {x.shape[0]}, expected {q.shape[0]}"
            )
        if not np.isfinite(x).all():
            return None, "non_finite_solution"
        if self.polish and status == "optimal":
            xp = polish(P, q, G, h, lb, ub, x)
            if xp is not None:
                x = xp
        return x, str(status)


def make_solver(solver: str | SolveFn = "piqp", options: Mapping[str, Any] | None = None):
    """Return a :class:`QPSolver` for a name from :data:`SOLVERS` or a callable."""
    return QPSolver(solver, options)
