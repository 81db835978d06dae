"""Active-set polishing of an approximate QP solution, accepted only with a KKT certificate.

The safety filter's QP (method-notes §A.6) is

    minimize ½ xᵀPx + qᵀx   subject to   G x ≤ h,   lb ≤ x ≤ ub,        P ≻ 0,

with ``P`` (n, n), ``G`` (m, n) and ``lb``/``ub`` entries possibly infinite.  Interior-point
(piqp, cvxopt) and first-order (osqp) solvers stop at a tolerance and can end 1e-5–1e-3 away
from the exact solution when a constraint is active with a zero or tiny multiplier.
:func:`polish` takes any solver's answer ``x``, guesses the active set from it (normalized
slack ≤ ``active_tol``), solves the equality-constrained QP on that set exactly (the Schur
complement ``G_W P_FF⁻¹ G_Wᵀ`` of the free variables, the active bounds fixed), corrects the
guess by primal–dual active-set steps (violated constraints added, wrong-signed multipliers
dropped; a working set whose equalities cannot hold releases bounds or rows), retries with a
guess 100 times wider and then one constraint at a time, and returns the result **only** when it
verifies as a KKT point:

1. primal feasibility: ``G x - h ≤ ε_p (1 + |h|)`` row by row and
   ``lb - ε_p (1 + |lb|) ≤ x ≤ ub + ε_p (1 + |ub|)`` (``ε_p = feas_tol``, default 1e-9, the
   filter's daqp primal tolerance);
2. dual feasibility and complementarity: multipliers ``λ ≥ 0`` (rows), ``μ ≥ 0`` (bounds) that
   are zero off the constraints the point meets with equality (to ``ε_p``; bounds exactly):
   taken from the equality solve and clipped at 0, or, when the tight rows are linearly
   dependent and those have a wrong sign, from non-negative least squares for the same point;
3. stationarity: ``|Px + q + Gᵀλ + μ_u - μ_l|_j ≤ ε_d (1 + |q_j| + |(Px)_j|)`` for every
   component ``j`` (``ε_d = stat_tol``, default 1e-9).

What an accepted ``x`` guarantees: it is the exact minimizer of a QP that differs from the given
one by at most ``ε_d (1 + |q_j| + |(Px)_j|)`` in each ``q_j`` and ``ε_p (1 + |·|)`` in each
right-hand side (a convex QP's KKT conditions are sufficient).  The ``q`` perturbation moves the
minimizer by at most ``‖r‖₂ / λ_min(P)`` (``r`` the stationarity residual); the right-hand-side
perturbation by an amount that depends on the active constraints' geometry.  ``x`` is never
accepted unless it satisfies every constraint to ``ε_p``, so a problem that is infeasible by
more than that can never be polished into a solution; and :func:`polish` is only called on an
answer a solver has already reported optimal (``QPSolver``), so an infeasible verdict is never
changed.  When the certificate fails (an active set not found within ``max_iter`` steps, a
singular reduced Hessian, the problem infeasible within the box), :func:`polish` returns
``None`` and the caller keeps the solver's answer.

The cost is one dense solve of the size of the active set per step (typically one or two
steps), i.e. ``O(n k² + k³)`` for ``k`` active rows; nothing is allocated per call beyond the
working arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["polish"]

#: default tolerances (see the module docstring)
FEAS_TOL = 1e-9
STAT_TOL = 1e-9
#: a constraint whose normalized slack at the solver's answer is below this is guessed active
ACTIVE_TOL = 1e-6
#: primal-dual active-set steps before giving up
MAX_ITER = 25
#: steps in which every wrong-signed multiplier is dropped at once (then one at a time)
_DROP_ALL_STEPS = 3


def _schur_solve(S: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, bool]:
    """Solve ``S λ = rhs`` for the positive semidefinite Schur complement ``S``: Cholesky when
    it is well conditioned, else the minimum-norm least-squares solution (dependent rows).
    Returns ``(λ, dependent)``."""
    if S.shape[0] == 0:
        return np.zeros(0), False
    from scipy.linalg import cho_factor, cho_solve  # imported on first use (package import)

    try:
        c, low = cho_factor(S, check_finite=False)
        d = np.abs(np.diag(c))
        if d.min() > 1e-7 * d.max():
            return cho_solve((c, low), rhs, check_finite=False), False
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(S, rhs, rcond=1e-12)[0], True


def polish(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    x: np.ndarray,
    *,
    feas_tol: float = FEAS_TOL,
    stat_tol: float = STAT_TOL,
    active_tol: float = ACTIVE_TOL,
    max_iter: int = MAX_ITER,
) -> np.ndarray | None:
    """The exact solution on the active set guessed from ``x``, or ``None`` if it does not
    verify as a KKT point (module docstring: what it checks and guarantees).

    Parameters
    ----------
    P : (n, n) symmetric positive definite array
    q : (n,) array
    G : (m, n) array;  h : (m,) array
    lb, ub : (n,) arrays (entries may be ±inf)
    x : (n,) array, an approximate solution (any solver's answer)
    feas_tol, stat_tol : primal and stationarity tolerances ``ε_p``, ``ε_d``
    active_tol : normalized slack below which a constraint is guessed active at ``x``
    max_iter : active-set corrections before giving up

    Returns
    -------
    (n,) array or None
    """
    return _polish(
        P, q, G, h, lb, ub, x,
        feas_tol=feas_tol, stat_tol=stat_tol, active_tol=active_tol, max_iter=max_iter,
    )[0]  # fmt: skip


def _polish(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray,
    h: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    x: np.ndarray,
    *,
    feas_tol: float = FEAS_TOL,
    stat_tol: float = STAT_TOL,
    active_tol: float = ACTIVE_TOL,
    max_iter: int = MAX_ITER,
) -> tuple[np.ndarray | None, str, int]:
    """:func:`polish` with the reason and the number of active-set steps."""
    P = np.asarray(P, dtype=float)
    q = np.asarray(q, dtype=float)
    G = np.asarray(G, dtype=float).reshape(-1, q.shape[0])
    h = np.asarray(h, dtype=float)
    m = h.shape[0]
    gn = np.abs(G).max(axis=1) if m else np.zeros(0)
    live = gn > 0.0
    rel_h = 1.0 + np.abs(h)
    tol_h = feas_tol * rel_h
    if not live.all() and np.any(h[~live] < -tol_h[~live]):
        return None, "constant row infeasible", 0  # 0 ≤ h_k < 0
    if np.any(lb > ub):
        return None, "lb > ub", 0
    fin_l, fin_u = np.isfinite(lb), np.isfinite(ub)
    lbz = np.where(fin_l, lb, 0.0)
    ubz = np.where(fin_u, ub, 0.0)
    rel_l, rel_u = 1.0 + np.abs(lbz), 1.0 + np.abs(ubz)
    tol_l, tol_u = feas_tol * rel_l, feas_tol * rel_u
    pd = np.diag(P)
    if not np.all(pd > 0.0):
        return None, "P has a non-positive diagonal", 0
    diagonal = np.count_nonzero(P) == np.count_nonzero(pd)
    gs = np.where(live, gn, 1.0)
    rel_gh = rel_h / gs  # the normalized slack's scale, 1 + |h|/‖G_i‖ up to the +1
    pinned = fin_u & fin_l & (lb == ub)  # a fixed variable sits on its (single) bound
    row_slack = h - G @ x
    lo_slack, up_slack = x - lbz, ubz - x

    def guess(tol):
        """Constraints (nearly) tight at x: slack ≤ tol (1 + |b|), rows by their norm."""
        work = live & (row_slack <= tol * gs * rel_gh)
        at_l = fin_l & (lo_slack <= tol * rel_l)
        at_u = (fin_u & (up_slack <= tol * rel_u) & ~at_l) | pinned
        return work, at_l & ~at_u, at_u

    def steps(work, at_l, at_u, bulk, budget):
        """Primal-dual active-set corrections from a guess: ``bulk`` adds every violated
        constraint and (first steps) drops every wrong-signed one; otherwise one at a time."""
        for it in range(budget):
            fixed = at_l | at_u
            free = ~fixed
            xk = np.where(at_l, lbz, np.where(at_u, ubz, 0.0))
            w = np.flatnonzero(work)
            Gw = G[w]
            GF = Gw[:, free]
            if fixed.any():
                xb = xk[fixed]
                r = h[w] - Gw[:, fixed] @ xb
                c = q[free] if diagonal else q[free] + P[np.ix_(free, fixed)] @ xb
            else:
                r, c = h[w], q
            if diagonal:
                dF = pd[free]
                xu = -c / dF
                Y = GF / dF  # G_F P_FF⁻¹
            else:
                from scipy.linalg import cho_factor, cho_solve

                try:
                    fac = cho_factor(P[np.ix_(free, free)], check_finite=False)
                except np.linalg.LinAlgError:
                    return None, "reduced Hessian not positive definite", it
                xu = -cho_solve(fac, c, check_finite=False)
                Y = cho_solve(fac, GF.T, check_finite=False).T
            # x_F = xu - P_FF⁻¹ G_Fᵀ λ with G_F x_F = r  ⇒  (G_F P_FF⁻¹ G_Fᵀ) λ = G_F xu - r
            lam, dependent = _schur_solve(Y @ GF.T, GF @ xu - r)
            xk[free] = xu - Y.T @ lam
            if not np.all(np.isfinite(xk)):
                return None, "non-finite equality solution", it

            # primal: add violated constraints to the working set
            vr = np.where(live & ~work, (G @ xk - h) / tol_h, 0.0)
            vl = np.where(free & fin_l, (lbz - xk) / tol_l, 0.0)
            vu = np.where(free & fin_u, (xk - ubz) / tol_u, 0.0)
            worst = max(vr.max(initial=0.0), vl.max(), vu.max())
            if worst > 1.0:
                if bulk:
                    work |= vr > 1.0
                    at_l |= vl > 1.0
                    at_u |= vu > 1.0
                elif vr.max(initial=0.0) == worst:
                    work[int(np.argmax(vr))] = True
                elif vl.max() == worst:
                    at_l[int(np.argmax(vl))] = True
                else:
                    at_u[int(np.argmax(vu))] = True
                continue
            gap = Gw @ xk - h[w]
            unmet = gap > tol_h[w]
            if unmet.any():
                # the working rows cannot all hold with the fixed variables where they are
                # (inconsistent equalities): release the bounds of the variables in those rows,
                # or with none fixed (nearly dependent rows, solved in the least-squares sense)
                # drop the working row with the most slack: the violated ones are the tighter
                release = fixed & np.any(Gw[unmet] != 0.0, axis=0)
                if release.any():
                    at_l &= ~release
                    at_u &= ~release
                else:
                    work[w[int(np.argmin(gap / tol_h[w]))]] = False
                continue
            loose = gap < -tol_h[w]
            if loose.any():
                # a least-squares solve left working rows with slack: they carry no multiplier
                # (complementarity), so they leave the working set
                work[w[loose]] = False
                continue

            # dual: multipliers clipped at zero, then stationarity component by component
            Px = pd * xk if diagonal else P @ xk
            g = Px + q
            scale = stat_tol * (1.0 + np.abs(q) + np.abs(Px))
            res = g + Gw.T @ np.maximum(lam, 0.0)
            if _stationary(res, at_l, at_u, scale):
                return xk, "kkt", it
            if dependent and np.any(lam < 0.0):
                # dependent tight rows (a degenerate vertex): λ is not unique and the
                # minimum-norm one may have a wrong sign; look for λ ≥ 0 for this same x
                lam_nn = _nonnegative_multipliers(Gw, g, at_l, at_u)
                if _stationary(g + Gw.T @ lam_nn, at_l, at_u, scale):
                    return xk, "kkt (non-negative multipliers of dependent rows)", it
            # wrong-signed multipliers, relative to their tolerance
            neg_r = -lam * gn[w] / (stat_tol * (1.0 + np.abs(g).max())) if w.size else lam
            neg_b = np.where(at_u, res, np.where(at_l, -res, 0.0)) / scale
            j_b = int(np.argmax(neg_b))
            i_r = int(np.argmax(neg_r)) if w.size else -1
            best_r = neg_r[i_r] if w.size else -np.inf
            if max(best_r, neg_b[j_b]) <= 1.0:
                return None, "signs hold but stationarity fails", it
            if bulk and it < _DROP_ALL_STEPS:
                work[w[neg_r > 1.0]] = False
                drop = neg_b > 1.0
                at_l[drop] = at_u[drop] = False
            elif best_r >= neg_b[j_b]:
                work[w[i_r]] = False
            else:
                at_l[j_b] = at_u[j_b] = False
        return None, "max_iter", budget

    # from the solver's answer in bulk steps, with the guess at active_tol and then 100 times
    # wider (an answer less accurate than active_tol); failing both, one constraint at a time
    # from the constraints it meets to the primal tolerance
    reasons, used = [], 0
    for tol, bulk in ((active_tol, True), (100.0 * active_tol, True), (feas_tol, False)):
        xk, why, k = steps(*guess(tol), bulk, max_iter)
        used += k
        if xk is not None:
            return xk, why, used
        reasons.append(why)
    return None, "; then ".join(reasons), used


def _stationary(res, at_l, at_u, scale) -> bool:
    """``res = Px + q + Gᵀλ`` (λ ≥ 0): do bound multipliers ``μ ≥ 0`` on the fixed variables
    make every component vanish to ``scale``?  Upper: ``μ_u = -res``; lower: ``μ_l = res``."""
    stat = np.where(at_u, np.maximum(res, 0.0), np.where(at_l, np.minimum(res, 0.0), res))
    return bool(np.all(np.abs(stat) <= scale))


def _nonnegative_multipliers(Gw, g, at_l, at_u) -> np.ndarray:
    """Row multipliers ``λ ≥ 0`` minimizing the stationarity residual over the free variables
    and the wrong-signed part on the fixed ones (non-negative least squares on
    ``[G_w; ±e_j]ᵀ (λ, μ) = -g``, every column scaled to unit norm)."""
    from scipy.optimize import nnls

    n = g.shape[0]
    fixed = np.flatnonzero(at_l | at_u)
    sign = np.where(at_u[fixed], 1.0, -1.0)
    E = np.zeros((n, fixed.shape[0]))
    E[fixed, np.arange(fixed.shape[0])] = sign
    A = np.hstack([Gw.T, E])
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0.0] = 1.0
    sol, _ = nnls(A / norms, -g, maxiter=50 * A.shape[1])
    return (sol / norms)[: Gw.shape[0]]
