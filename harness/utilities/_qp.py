"""The quadratic programs behind the barrier certificates, solved without global solver settings.

Every certificate solves

    minimise ½ xᵀ P x + qᵀ x   subject to   G x ≤ h,   lb ≤ x ≤ ub

whose sparsity pattern is fixed for a given number of robots (and obstacles).  :class:`_QP` keeps,
per pattern, one set-up solver and only updates the numbers on later calls.  ``solver="piqp"`` (the
default) calls piqp's native sparse API directly (per-instance settings); any other name is passed
to :func:`qpsolvers.solve_problem`, imported only then, with the options given per call.  A
callable ``solve(P, q, G, h, lb, ub) -> (x | None, status)`` is accepted too (the same adapter
protocol as :mod:`formation.safety`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from formation.errors import InfeasibleSafetyQP, SolverError
from formation.validation import did_you_mean

_MAX_CACHED = 8  # set-up piqp solvers kept per certificate (one per robot/obstacle count)


class _Pattern:
    """A CSC matrix of fixed sparsity whose values are refilled from COO-ordered data.

    Parameters
    ----------
    rows, cols : (nnz,) int arrays
        Coordinates of the structural non-zeros, in the order the data will be given.
    shape : (m, n)
    """

    def __init__(self, rows: np.ndarray, cols: np.ndarray, shape: tuple[int, int]) -> None:
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        order = np.lexsort((rows, cols))  # column-major, as CSC stores it
        self.perm = order
        indptr = np.zeros(shape[1] + 1, dtype=np.int32)
        np.cumsum(np.bincount(cols, minlength=shape[1]), out=indptr[1:])
        self.matrix = sp.csc_matrix(
            (np.zeros(rows.size), rows[order].astype(np.int32), indptr), shape=shape
        )
        self.shape = shape

    def fill(self, data: np.ndarray) -> sp.csc_matrix:
        """Write ``data`` (COO order) into the matrix and return it (the same object each call)."""
        self.matrix.data[:] = data[self.perm]
        return self.matrix


def _describe_solvers() -> list[str]:
    try:
        import qpsolvers

        names = list(qpsolvers.available_solvers)
    except ImportError:  # pragma: no cover - qpsolvers is a declared dependency
        names = []
    if "piqp" not in names:
        names.append("piqp")
    return sorted(names)


def _check_solver(solver: Any, options: Mapping[str, Any] | None, where: str):
    """Validate a solver name (or callable) and its options; raise :class:`SolverError`."""
    if options is not None and not isinstance(options, Mapping):
        raise SolverError(
            f"{where}: solver_options must be a mapping of option names to values, got "
            f"{type(options).__name__}"
        )
    if callable(solver):
        return solver
    if not isinstance(solver, str):
        raise SolverError(
            f"{where}: solver must be a qpsolvers solver name or a callable "
            f"solve(P, q, G, h, lb, ub) -> (x, status), got {solver!r}"
        )
    if solver == "piqp":
        try:
            import piqp  # noqa: F401
        except ImportError as exc:  # pragma: no cover
            raise SolverError(f"{where}: solver 'piqp' is not installed ({exc})") from None
        if options:
            probe = _piqp_settings_names()
            for key in options:
                if key not in probe:
                    raise SolverError(
                        f"{where}: unknown piqp setting {key!r}{did_you_mean(key, probe)}; "
                        f"expected one of {', '.join(sorted(probe))}"
                    )
        return solver
    names = _describe_solvers()
    if solver not in names:
        raise SolverError(
            f"{where}: solver must be one of {', '.join(map(repr, names))}, "
            f"got {solver!r}{did_you_mean(solver, names)}"
        )
    return solver


def _piqp_settings_names() -> list[str]:
    import piqp

    settings = piqp.SparseSolver().settings
    return [n for n in dir(settings) if not n.startswith("_")]


class _QP:
    """Solve the certificate QPs with one named solver, re-using set-up work between calls."""

    def __init__(
        self,
        solver: str | Callable = "piqp",
        solver_options: Mapping[str, Any] | None = None,
        where: str = "barrier certificate",
    ) -> None:
        self.solver = _check_solver(solver, solver_options, where)
        self.options = dict(solver_options or {})
        self.where = where
        self._piqp: dict[tuple, Any] = {}

    # -- public ------------------------------------------------------------------------------
    def solve(
        self,
        key: tuple,
        P: sp.csc_matrix,
        q: np.ndarray,
        G: sp.csc_matrix,
        h: np.ndarray,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> np.ndarray:
        """Return the minimiser ``x`` (n,); raise on infeasibility or solver failure.

        ``key`` identifies the sparsity pattern (same key ⇒ same pattern of ``P`` and ``G``).
        """
        if self.solver == "piqp":
            return self._solve_piqp(key, P, q, G, h, lb, ub)
        if callable(self.solver):
            try:
                x, status = self.solver(P.toarray(), q, G.toarray(), h, lb, ub)
            except Exception as exc:
                raise SolverError(f"{self.where}: the solver callable raised {exc!r}") from exc
            if x is None:
                self._fail(str(status), P, q, G, h, lb, ub)
            return self._checked(np.asarray(x, dtype=float), P, q, G, h, lb, ub)
        return self._solve_qpsolvers(P, q, G, h, lb, ub)

    # -- backends ----------------------------------------------------------------------------
    def _solve_piqp(self, key, P, q, G, h, lb, ub) -> np.ndarray:
        import piqp

        cached = self._piqp.get(key)
        if cached is None:
            if len(self._piqp) >= _MAX_CACHED:
                self._piqp.pop(next(iter(self._piqp)))
            solver = piqp.SparseSolver()
            solver.settings.verbose = False
            for name, value in self.options.items():
                setattr(solver.settings, name, value)
            solver.setup(P, q, None, None, G, None, h, lb, ub)
            self._piqp[key] = (solver, P, lb, ub)
        else:
            solver, P0, lb0, ub0 = cached
            # P and the bounds are constant per pattern in every certificate: only q, G, h move
            # (updating P costs as much as a factorisation in piqp).
            if P is not P0:
                solver.update(P=P)
            if (lb is not lb0) or (ub is not ub0):
                solver.update(x_l=lb, x_u=ub)
                self._piqp[key] = (solver, P, lb, ub)
            solver.update(c=q, G=G, h_u=h)
        status = solver.solve()
        if status != piqp.PIQP_SOLVED:
            del self._piqp[key]  # never reuse a solver left in a failed state
            self._fail(
                str(status), P, q, G, h, lb, ub, infeasible=status == piqp.PIQP_PRIMAL_INFEASIBLE
            )
        return np.array(solver.result.x)

    def _solve_qpsolvers(self, P, q, G, h, lb, ub) -> np.ndarray:
        import qpsolvers

        sparse_only = self.solver in qpsolvers.sparse_solvers and (
            self.solver not in qpsolvers.dense_solvers
        )
        Pm, Gm = (P, G) if sparse_only else (P.toarray(), G.toarray())
        problem = qpsolvers.Problem(Pm, q, Gm, h, lb=lb, ub=ub)
        try:
            solution = qpsolvers.solve_problem(problem, solver=self.solver, **self.options)
        except Exception as exc:
            raise SolverError(f"{self.where}: solver {self.solver!r} raised {exc!r}") from exc
        if not solution.found or solution.x is None:
            self._fail("not found", P, q, G, h, lb, ub)
        return self._checked(np.asarray(solution.x, dtype=float), P, q, G, h, lb, ub)

    # -- helpers -----------------------------------------------------------------------------
    def _checked(self, x, P, q, G, h, lb, ub) -> np.ndarray:
        if x.shape != q.shape or not np.all(np.isfinite(x)):
            raise SolverError(
                f"{self.where}: solver {self.solver!r} returned an invalid solution "
                f"(shape {x.shape}, expected {q.shape}, finite={bool(np.all(np.isfinite(x)))})"
            )
        return x

    def _fail(self, status, P, q, G, h, lb, ub, infeasible: bool = True):
        name = (
            self.solver
            if isinstance(self.solver, str)
            else getattr(self.solver, "__name__", "callable")
        )
        problem = {"P": P.copy(), "q": q.copy(), "G": G.copy(), "h": h.copy(), "lb": lb, "ub": ub}
        if infeasible:
            raise InfeasibleSafetyQP(
                f"{self.where}: the safety QP ({q.size} variables, {h.size} constraints) has no "
                f"solution (solver {name!r}, status {status}); the robots are probably already "
                "deep inside each other's safety radius or outside the boundary",
                problem=problem,
            )
        raise SolverError(
            f"{self.where}: solver {name!r} failed on the safety QP with status {status} "
            f"({q.size} variables, {h.size} constraints)"
        )
