"""CVXOPT back end for the CBF safety filter's QP, for scripts that run on the Robotarium.

Copied into every export (as ``cvxopt_qp.py``, its ``formation`` import rewritten to the flat
copy); it needs only numpy, cvxopt (both on the Robotarium's servers) and ``formation.errors``.
It solves the safety filter's problem (method-notes §A.6)

    minimise  ½ xᵀ P x + qᵀ x   subject to   G x ≤ h,   lb ≤ x ≤ ub

with ``cvxopt.solvers.qp`` and passes its tolerances **per call** (``options=``): it never reads
or changes ``cvxopt.solvers.options``, which the Robotarium's ``rps.utilities.barrier_certificates``
overwrites on import (reltol = feastol = 1e-2, maxiters = 50).

It implements the safety filter's solver protocol ``solve(P, q, G, h, lb, ub) -> (x, status)``:
``x`` is the solution ``(n,)`` when CVXOPT reports ``"optimal"``, otherwise ``None`` with the
reason in ``status``; the safety filter then applies the experiment's infeasibility policy (its
``on_infeasible`` option), exactly as with any other back end.
"""

from __future__ import annotations

import numpy as np
from cvxopt import matrix, solvers

from formation.errors import ShapeError, UnknownOptionError

__all__ = ["DEFAULT_OPTIONS", "CvxoptQP", "solve"]

#: Options of every call (no global setting can leak in).  Tighter than CVXOPT's defaults
#: (abstol 1e-7, reltol 1e-6, feastol 1e-7): an interior-point method stops at a duality gap,
#: so its distance to the solution is about sqrt(gap) when a constraint is active at a flat
#: optimum; gap tolerances of 1e-10 keep the solution within ~1e-5 of the exact one.
DEFAULT_OPTIONS = {
    "show_progress": False,
    "maxiters": 200,
    "abstol": 1e-10,
    "reltol": 1e-10,
    "feastol": 1e-10,
    "refinement": 1,
}

_ZERO_ROW = 1e-12  # |row| below this is a constant constraint 0 ≤ h_k (a CBF at rest)
#: a box side of width at most this (times max(1, |bound|)) fixes its variable: an equality row
#: x_i = (lb_i + ub_i)/2 instead of two inequalities with no interior between them, which the
#: interior-point method cannot meet to its tolerances (it stops with status "unknown")
_FIXED_WIDTH = 1e-9


class CvxoptQP:
    """Callable QP solver ``(P, q, G, h, lb, ub) -> (x | None, status)`` on ``cvxopt.solvers.qp``.

    Parameters
    ----------
    options : dict, optional
        CVXOPT options overriding :data:`DEFAULT_OPTIONS` (keys ``show_progress``, ``maxiters``,
        ``abstol``, ``reltol``, ``feastol``, ``refinement``); unknown keys raise
        ``UnknownOptionError``.
    """

    def __init__(self, options: dict | None = None) -> None:
        merged = dict(DEFAULT_OPTIONS)
        for key, value in (options or {}).items():
            if key not in DEFAULT_OPTIONS:
                raise UnknownOptionError(
                    f"CvxoptQP: unknown option {key!r}; expected one of {sorted(DEFAULT_OPTIONS)}"
                )
            merged[key] = value
        self.options = merged
        self.name = "cvxopt"
        self.__name__ = "cvxopt_qp.CvxoptQP"  # how the safety filter names a callable solver
        self._eye_n = -1
        self._eye = np.zeros((0, 0))

    def _box_rows(self, n: int, lb, ub):
        """Inequality rows of the box, and the equality rows of the variables it fixes."""
        if self._eye_n != n:  # cache the identity for this problem size
            self._eye = np.eye(n)
            self._eye_n = n
        rows, rhs = [], []
        ub = None if ub is None else np.asarray(ub, dtype=float).reshape(-1)
        lb = None if lb is None else np.asarray(lb, dtype=float).reshape(-1)
        fixed = np.zeros(n, bool)
        if ub is not None and lb is not None:
            with np.errstate(invalid="ignore"):  # inf - inf: not fixed
                width = ub - lb
                scale = np.maximum(1.0, np.maximum(np.abs(lb), np.abs(ub)))
                fixed = np.isfinite(width) & (width <= _FIXED_WIDTH * scale)
        if ub is not None:
            keep = np.isfinite(ub) & ~fixed
            rows.append(self._eye[keep])
            rhs.append(ub[keep])
        if lb is not None:
            keep = np.isfinite(lb) & ~fixed
            rows.append(-self._eye[keep])
            rhs.append(-lb[keep])
        if not fixed.any():
            return rows, rhs, None
        return rows, rhs, (self._eye[fixed], 0.5 * (lb[fixed] + ub[fixed]))

    def __call__(self, P, q, G=None, h=None, lb=None, ub=None):
        """Solve the QP; see the module docstring.

        Parameters
        ----------
        P : (n, n) array or scipy sparse matrix, symmetric positive definite
        q : (n,) array
        G : (m, n) array or None
        h : (m,) array or None
        lb, ub : (n,) arrays or None (entries may be ±inf)

        Returns
        -------
        x : (n,) array or None
        status : str
            ``"optimal"``, ``"infeasible"`` (a constant row 0 ≤ h_k with h_k < 0, or lb > ub),
            ``"unknown"`` (CVXOPT stopped without meeting its tolerances) or ``"error: ..."``.
        """
        P = np.asarray(P.toarray() if hasattr(P, "toarray") else P, dtype=float)
        q = np.asarray(q, dtype=float).reshape(-1)
        n = q.size
        if P.shape != (n, n):
            raise ShapeError(f"CvxoptQP: P must have shape ({n}, {n}), got {P.shape}")
        blocks, rhs = [], []
        if G is not None and h is not None:
            G = np.asarray(G.toarray() if hasattr(G, "toarray") else G, dtype=float)
            h = np.asarray(h, dtype=float).reshape(-1)
            if G.size:
                G = G.reshape(-1, n)
                if G.shape[0] != h.size:
                    raise ShapeError(
                        f"CvxoptQP: G has {G.shape[0]} rows but h has {h.size} entries"
                    )
                zero = np.abs(G).max(axis=1) < _ZERO_ROW
                if np.any(h[zero] < 0.0):
                    return None, "infeasible"
                blocks.append(G[~zero])
                rhs.append(h[~zero])
        if lb is not None and ub is not None and np.any(np.asarray(lb) > np.asarray(ub)):
            return None, "infeasible"
        box, box_rhs, equal = self._box_rows(n, lb, ub)
        blocks += box
        rhs += box_rhs
        kwargs = {"options": dict(self.options)}
        if equal is not None:
            kwargs["A"] = matrix(np.asfortranarray(equal[0]))
            kwargs["b"] = matrix(equal[1])
        if blocks:
            G_all = np.vstack(blocks)
            h_all = np.concatenate(rhs)
            if G_all.shape[0]:
                kwargs["G"] = matrix(np.asfortranarray(G_all))
                kwargs["h"] = matrix(h_all)
        P_sym = 0.5 * (P + P.T)
        try:
            sol = solvers.qp(matrix(np.asfortranarray(P_sym)), matrix(q), **kwargs)
        except (ArithmeticError, ValueError) as exc:
            return None, f"error: {exc}"
        if sol["status"] != "optimal" or sol["x"] is None:
            return None, str(sol["status"])
        return np.array(sol["x"], dtype=float).reshape(-1), "optimal"


def solve(P, q, G=None, h=None, lb=None, ub=None, options=None):
    """One-shot form of :class:`CvxoptQP` (same arguments and return value)."""
    return CvxoptQP(options)(P, q, G, h, lb, ub)
