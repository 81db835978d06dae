"""The active-set KKT polish (formation.safety.qp_polish) on adversarial QPs.

Every accepted answer is checked here against an independent KKT test (non-negative least
squares for the multipliers of the constraints tight at the answer, not the polish's own
multipliers) and against daqp at tolerances 1e-12; infeasible problems must never be polished
into a solution.
"""

from __future__ import annotations

from ctypes import c_int

import numpy as np
import pytest
from scipy.optimize import nnls

from formation.errors import ConfigError
from formation.safety import solvers
from formation.safety.qp_polish import _polish, polish

daqp = pytest.importorskip("daqp")


def _exact(P, q, G, h, lb, ub):
    """daqp at primal/dual tolerances 1e-12: ``(x, exitflag)``."""
    n, m = q.shape[0], h.shape[0]
    bu = np.concatenate([np.where(np.isfinite(ub), ub, 1e30), h])
    bl = np.concatenate([np.where(np.isfinite(lb), lb, -1e30), np.full(m, -1e30)])
    x, _f, flag, _info = daqp.solve(
        P, q, G, bu, bl, np.zeros(n + m, dtype=c_int), primal_tol=1e-12, dual_tol=1e-12
    )
    return np.array(x), int(flag)


def _is_kkt(P, q, G, h, lb, ub, x, tol=1e-8) -> bool:
    """Feasible to ``tol`` and stationary with multipliers ≥ 0 on the constraints tight at x
    (found by NNLS), component by component to ``tol (1 + |q| + |Px|)``."""
    n = q.shape[0]
    if np.any(G @ x - h > tol * (1 + np.abs(h))):
        return False
    fl, fu = np.isfinite(lb), np.isfinite(ub)
    if np.any(x[fl] < lb[fl] - tol * (1 + np.abs(lb[fl]))):
        return False
    if np.any(x[fu] > ub[fu] + tol * (1 + np.abs(ub[fu]))):
        return False
    tight_r = h - G @ x <= 1e-9 * (1 + np.abs(h))
    up = fu & (np.where(fu, ub, 0) - x <= 1e-9 * (1 + np.abs(np.where(fu, ub, 0))))
    lo = fl & (x - np.where(fl, lb, 0) <= 1e-9 * (1 + np.abs(np.where(fl, lb, 0))))
    eye = np.eye(n)
    A = np.hstack([G[tight_r].T, eye[:, up], -eye[:, lo]])
    g = P @ x + q
    if A.shape[1] == 0:
        res = g
    else:
        mu, _ = nnls(A, -g, maxiter=100 * A.shape[1])
        res = g + A @ mu
    return bool(np.all(np.abs(res) <= tol * (1 + np.abs(q) + np.abs(P @ x))))


def _random_qp(rng, n, m, dense_p=False):
    """A feasible QP with a box [-1, 1] and rows through a point strictly inside the box, the
    unconstrained minimizer pushed outside so that rows and bounds bind."""
    if dense_p:
        A = rng.standard_normal((n, n))
        P = A @ A.T + 0.5 * np.eye(n)
    else:
        P = np.diag(rng.uniform(0.5, 2.0, n))
    x_in = rng.uniform(-0.5, 0.5, n)
    G = rng.standard_normal((m, n))
    h = G @ x_in + rng.uniform(0.0, 0.3, m)
    q = -P @ rng.uniform(-3, 3, n)
    return P, q, G, h, -np.ones(n), np.ones(n)


# ------------------------------------------------------------------------------ exactness
@pytest.mark.parametrize("dense_p", [False, True])
@pytest.mark.parametrize("seed", range(12))
def test_polish_from_a_perturbed_answer_is_exact(seed, dense_p):
    """From the exact answer perturbed by 1e-5 (an interior point's accuracy), the polish
    returns the exact solution; it is a KKT point by the independent check."""
    rng = np.random.default_rng(seed)
    P, q, G, h, lb, ub = _random_qp(
        rng, int(rng.integers(4, 25)), int(rng.integers(2, 30)), dense_p
    )
    x_ref, flag = _exact(P, q, G, h, lb, ub)
    assert flag == 1
    x0 = x_ref + 1e-5 * rng.standard_normal(x_ref.shape)
    x = polish(P, q, G, h, lb, ub, x0)
    assert x is not None
    assert np.max(np.abs(x - x_ref)) <= 1e-9
    assert _is_kkt(P, q, G, h, lb, ub, x)


@pytest.mark.parametrize("seed", range(8))
def test_polish_of_an_interior_point_answer(seed):
    """piqp with polishing off ends ~1e-6–1e-5 from the solution when a bound binds with a
    zero multiplier (the unconstrained minimizer exactly on the box); polished it is exact."""
    pytest.importorskip("piqp")
    rng = np.random.default_rng(100 + seed)
    n, m = 10, 8
    P, q, G, h, lb, ub = _random_qp(rng, n, m)
    # components 0..2: unconstrained minimizer exactly on a bound (degenerate: zero multiplier)
    q[:3] = -np.diag(P)[:3] * np.array([1.0, -1.0, 1.0])
    x_ref, flag = _exact(P, q, G, h, lb, ub)
    assert flag == 1
    x_ipm, status = solvers.QPSolver("piqp", {"kkt_polish": False})(P, q, G, h, lb, ub)
    assert status == "optimal"
    x = polish(P, q, G, h, lb, ub, x_ipm)
    assert x is not None and _is_kkt(P, q, G, h, lb, ub, x)
    assert np.max(np.abs(x - x_ref)) <= 1e-9
    x_pol, _ = solvers.QPSolver("piqp")(P, q, G, h, lb, ub)
    assert np.max(np.abs(x_pol - x_ref)) <= 1e-9


def test_polish_handles_duplicated_and_scaled_rows():
    """The same half-plane three times (once scaled by 2, once by 1e-3): the tight rows are
    linearly dependent, the multipliers not unique; the answer is still the projection."""
    P, q = np.eye(2), -np.array([2.0, 2.0])  # minimizer (2, 2) outside x + y ≤ 1
    G = np.array([[1.0, 1.0], [2.0, 2.0], [1e-3, 1e-3]])
    h = np.array([1.0, 2.0, 1e-3])
    lb, ub = -np.full(2, 5.0), np.full(2, 5.0)
    for x0 in ([0.5, 0.5], [0.500003, 0.499999], [0.4, 0.4], [0.6, 0.6]):
        x = polish(P, q, G, h, lb, ub, np.array(x0))
        assert x is not None
        np.testing.assert_allclose(x, [0.5, 0.5], atol=1e-12)
        assert _is_kkt(P, q, G, h, lb, ub, x)


def test_polish_at_a_vertex_with_more_tight_rows_than_variables():
    """Five lines through (1, 1) in 2-D, the minimizer (3, 3) beyond all of them: the solution
    is the vertex, tight on five rows (degenerate; the multipliers are not unique)."""
    P, q = np.eye(2), -np.array([3.0, 3.0])
    angles = np.linspace(0.1, 1.4, 5)
    G = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    h = G @ np.array([1.0, 1.0])
    lb, ub = -np.full(2, 10.0), np.full(2, 10.0)
    x_ref, flag = _exact(P, q, G, h, lb, ub)
    assert flag == 1
    np.testing.assert_allclose(x_ref, [1.0, 1.0], atol=1e-9)
    for x0 in ([1.0, 1.0], [1.00001, 0.99998], [0.9, 0.95]):
        x, why, _ = _polish(P, q, G, h, lb, ub, np.array(x0))
        assert x is not None, why
        np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-12)
        assert _is_kkt(P, q, G, h, lb, ub, x)


@pytest.mark.parametrize("eps", [1e-4, 1e-8, 1e-10, 1e-14, 0.0])
def test_polish_with_nearly_parallel_rows(eps):
    """Two rows at an angle ~``eps`` (nearly parallel; identical for eps = 0), the second one
    binding and the first within 5e-9 of it: the answer is a KKT point within 1e-8 of daqp's."""
    P, q = np.eye(3), -np.array([2.0, 2.0, 0.5])
    G = np.array([[1.0, 1.0, 0.0], [1.0, 1.0 + eps, 0.0], [0.0, 0.0, 1.0]])
    h = np.array([1.0, 1.0, 1.0])
    lb, ub = -np.full(3, 4.0), np.full(3, 4.0)
    x_ref, flag = _exact(P, q, G, h, lb, ub)
    assert flag == 1
    x0 = x_ref + np.array([3e-6, -2e-6, 1e-6])
    x = polish(P, q, G, h, lb, ub, x0)
    assert x is not None  # the least-squares solve of the dependent rows, then one dropped
    assert _is_kkt(P, q, G, h, lb, ub, x)
    assert np.max(np.abs(x - x_ref)) <= 1e-8


def test_polish_with_fixed_infinite_and_zero_multiplier_bounds():
    """A variable with lb = ub, one unbounded above, and the minimizer exactly on a bound."""
    P = np.diag([1.0, 2.0, 1.0, 1e8])
    q = -np.array([1.0, 0.0, 2.0, 0.0])  # x0* = 1 = ub0 (zero multiplier); x2 pushed to 2
    G = np.array([[0.0, 0.0, 1.0, -1.0]])  # x2 - s ≤ 1.5, s a heavily weighted slack
    h = np.array([1.5])
    lb = np.array([-1.0, 0.3, -np.inf, 0.0])
    ub = np.array([1.0, 0.3, np.inf, np.inf])
    x_ref, flag = _exact(P, q, G, h, lb, ub)
    assert flag == 1
    x = polish(P, q, G, h, lb, ub, x_ref + 1e-6)
    assert x is not None
    assert x[1] == 0.3 and x[0] == 1.0
    assert np.max(np.abs(x - x_ref)) <= 1e-9
    assert _is_kkt(P, q, G, h, lb, ub, x)


# ------------------------------------------------------------------------------ refusals
def _infeasible_qps():
    n = 4
    eye = np.eye(n)
    box = (-np.ones(n), np.ones(n))
    yield (
        "row beyond the box",
        eye,
        np.zeros(n),
        np.array([[-1.0, 0, 0, 0]]),
        np.array([-2.0]),
        *box,
    )
    yield (
        "two conflicting rows",
        eye,
        np.zeros(n),
        np.array([[1.0, 1, 0, 0], [-1.0, -1, 0, 0]]),
        np.array([-0.5, -0.5]),
        *box,
    )
    yield "constant row 0 ≤ -1", eye, np.zeros(n), np.zeros((1, n)), np.array([-1.0]), *box
    # infeasible by 1e-7 (a hundred times the polish's primal tolerance) and by 1e-5
    for margin in (1e-7, 1e-5):
        yield (
            f"infeasible by {margin:g}",
            eye,
            -np.full(n, 3.0),
            np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]]),
            np.array([0.2, -0.2 - margin]),
            *box,
        )
    yield "lb > ub", eye, np.zeros(n), np.zeros((0, n)), np.zeros(0), np.ones(n), -np.ones(n)


@pytest.mark.filterwarnings("ignore:OSQP exited with status:UserWarning")  # its verdict
@pytest.mark.parametrize("case", list(_infeasible_qps()), ids=lambda c: c[0])
def test_polish_never_turns_an_infeasible_qp_into_a_solution(case):
    """From any starting point (the least-violating one, random ones, the box centre), the
    polish of an infeasible QP returns None; QPSolver keeps the back end's verdict."""
    _name, P, q, G, h, lb, ub = case
    rng = np.random.default_rng(7)
    lo, hi = np.minimum(lb, ub), np.maximum(lb, ub)
    starts = [np.zeros(4), np.clip(-q, lo, hi)] + [rng.uniform(lo, hi) for _ in range(20)]
    if G.shape[0]:
        starts.append(np.clip(np.linalg.lstsq(G, h, rcond=None)[0], lo, hi))
    for x0 in starts:
        x, why, _ = _polish(P, q, G, h, lb, ub, x0)
        assert x is None, f"polished into {x} from {x0} ({why})"
    # a back end that claims "optimal" on it: the polish refuses and its answer is passed on
    # unchanged (the filter's own feasibility post-check then rejects it)
    x_claim = np.zeros(4)
    liar = solvers.QPSolver(lambda *a: (x_claim.copy(), "optimal"), {"kkt_polish": True})
    x, status = liar(P, q, G, h, lb, ub)
    assert status == "optimal" and np.array_equal(x, x_claim)
    for name in ("piqp", "osqp", "cvxopt", "quadprog"):
        if name == "quadprog" or name == "osqp":
            pytest.importorskip("qpsolvers")
        pytest.importorskip(name)
        if np.any(lb > ub):
            continue  # qpsolvers refuses lb > ub with its own error type (not a verdict)
        x, status = solvers.QPSolver(name)(P, q, G, h, lb, ub)
        if name == "osqp" and _name == "infeasible by 1e-07":
            # below osqp's own tolerance (eps_abs 1e-6): it returns a point splitting the
            # violation (5e-8 per row), which the polish refuses and the filter's own 1e-6
            # feasibility check accepts; at 1e-5 it reports no solution (next case)
            assert x is None or np.max(G @ x - h) <= solvers.DEFAULT_OPTIONS["osqp"]["eps_abs"]
            continue
        assert x is None, f"{name} returned a solution of the {_name} QP"


def test_polish_refuses_what_it_cannot_certify():
    """No step budget, a Hessian with a zero diagonal, and an answer whose KKT system cannot
    be met: None, and QPSolver keeps the back end's answer."""
    rng = np.random.default_rng(3)
    P, q, G, h, lb, ub = _random_qp(rng, 6, 5)
    x_ref, _ = _exact(P, q, G, h, lb, ub)
    assert _polish(P, q, G, h, lb, ub, x_ref, max_iter=0)[0] is None
    P0 = P.copy()
    P0[0, 0] = 0.0
    assert polish(P0, q, G, h, lb, ub, x_ref) is None
    garbage = np.full(6, 0.123)
    kept = solvers.QPSolver(lambda *a: (garbage.copy(), "optimal"), {"kkt_polish": True})
    x, _ = kept(P, q, G, h, lb, ub)
    # either the exact solution (certified) or the garbage unchanged, nothing in between
    assert np.array_equal(x, garbage) or (
        np.max(np.abs(x - x_ref)) <= 1e-9 and _is_kkt(P, q, G, h, lb, ub, x)
    )


@pytest.mark.parametrize("seed", range(20))
def test_polish_from_any_point_is_exact_or_refused(seed):
    """From a random point of the box (no relation to the solution): whatever is returned is
    a KKT point at daqp's solution."""
    rng = np.random.default_rng(500 + seed)
    P, q, G, h, lb, ub = _random_qp(rng, 8, 10, dense_p=bool(seed % 2))
    x_ref, flag = _exact(P, q, G, h, lb, ub)
    assert flag == 1
    x = polish(P, q, G, h, lb, ub, rng.uniform(-1, 1, 8))
    if x is not None:
        assert _is_kkt(P, q, G, h, lb, ub, x)
        assert np.max(np.abs(x - x_ref)) <= 1e-9


# ------------------------------------------------------------------------------ QPSolver
def test_qpsolver_polish_flags_and_option():
    """Polished by default: piqp, osqp, cvxopt, quadprog; not daqp (the default on the control
    loop, exact already) nor the internal sparse piqp; ``kkt_polish`` overrides, and is checked."""
    assert set(solvers.POLISHED) == {"piqp", "osqp", "cvxopt", "quadprog"}
    for name in solvers.SOLVERS:
        assert solvers.QPSolver(name).polish is (name in solvers.POLISHED)
    assert solvers.QPSolver("piqp_sparse").polish is False
    assert solvers.QPSolver("daqp", {"kkt_polish": True}).polish is True
    assert solvers.QPSolver("piqp", {"kkt_polish": False}).polish is False
    assert solvers.QPSolver(lambda *a: (None, "x")).polish is False
    with pytest.raises(ConfigError, match=r"kkt_polish must be True or False, got 'yes'"):
        solvers.QPSolver("piqp", {"kkt_polish": "yes"})
    # the flag is not passed on to the back end (piqp would reject an unknown setting)
    P, q, G, h, lb, ub = _random_qp(np.random.default_rng(0), 4, 2)
    _x, status = solvers.QPSolver("piqp", {"kkt_polish": True})(P, q, G, h, lb, ub)
    assert status == "optimal"
