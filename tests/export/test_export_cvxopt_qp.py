"""The CVXOPT QP adapter shipped in every export (harness/export/templates/cvxopt_qp.py)."""

from __future__ import annotations

import numpy as np
import pytest
from cvxopt import solvers
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.errors import ShapeError, UnknownOptionError
from harness.export.templates.cvxopt_qp import DEFAULT_OPTIONS, CvxoptQP, solve

# An interior-point solution is within ~sqrt(gap) = 1e-5 of the exact one when a constraint is
# active at a flat optimum (e.g. a = 0 on the boundary): hence 3e-5, not machine precision.
_ATOL = 3e-5

_vec = st.lists(st.floats(-2.0, 2.0), min_size=4, max_size=4).map(np.array)


@settings(max_examples=40, deadline=None)
@given(a=_vec, g=_vec, b=st.floats(-1.0, 1.0))
def test_projection_onto_a_half_space(a, g, b):
    # min |x - a|^2 s.t. g.x <= b has the closed form a - max(0, g.a - b) g / |g|^2
    if np.linalg.norm(g) < 1e-3:
        return
    x, status = solve(2 * np.eye(4), -2 * a, g[None, :], np.array([b]), None, None)
    expected = a - max(0.0, g @ a - b) / (g @ g) * g
    assert status == "optimal"
    np.testing.assert_allclose(x, expected, atol=_ATOL)


@settings(max_examples=30, deadline=None)
@given(a=_vec, lo=_vec, width=st.lists(st.floats(0.0, 2.0), min_size=4, max_size=4))
def test_box_bounds_clip(a, lo, width):
    hi = lo + np.array(width)
    x, status = solve(2 * np.eye(4), -2 * a, np.zeros((0, 4)), np.zeros(0), lo, hi)
    assert status == "optimal"
    np.testing.assert_allclose(x, np.clip(a, lo, hi), atol=_ATOL)


@pytest.mark.parametrize(
    "width",
    [
        [0.0, 0.15625, 0.0, 2.220446049250313e-16],  # the random profile's example: one ulp wide
        [0.0, 0.0, 0.0, 0.0],
        [1e-10, 0.0, 0.5, 1e-9],
    ],
)
def test_a_box_with_no_interior_fixes_its_variables(width):
    """Box sides of width ≤ 1e-9 (times the bound's size) become equality rows: with two
    inequalities and no room between them CVXOPT stopped with status "unknown"."""
    a, lo = np.array([0.0, 0.0, 1.0, 1.0]), np.array([0.0, 0.0, 1.0, 1.0])
    hi = lo + np.array(width)
    x, status = solve(2 * np.eye(4), -2 * a, np.zeros((0, 4)), np.zeros(0), lo, hi)
    assert status == "optimal"
    np.testing.assert_allclose(x, np.clip(a, lo, hi), atol=_ATOL)
    # with a row too, and an infeasible one reported as no solution
    g, b = np.array([[1.0, 1.0, 0.0, 0.0]]), np.array([0.05])
    x, status = solve(2 * np.eye(4), -2 * a, g, b, lo, hi)
    assert status == "optimal" and g @ x <= b + 1e-9 and np.all(x >= lo - 1e-9)
    x, status = solve(2 * np.eye(4), -2 * a, g, np.array([-1.0]), lo, hi)
    assert x is None and status != "optimal"


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_matches_an_independent_solver_on_random_feasible_qps(seed):
    import quadprog

    rng = np.random.default_rng(seed)
    n, m = 6, 8
    M = rng.normal(size=(n, n))
    P = M @ M.T + 0.5 * np.eye(n)
    q = rng.normal(size=n)
    G = rng.normal(size=(m, n))
    # a strictly feasible point inside the box too (a normal draw can leave the box [-3, 3],
    # and the QP is then infeasible for some seeds, e.g. 52098)
    h = G @ rng.uniform(-2.5, 2.5, size=n) + rng.uniform(0.1, 1.0, size=m)
    lb, ub = -3 * np.ones(n), 3 * np.ones(n)
    x, status = solve(P, q, G, h, lb, ub)
    C = np.vstack([-G, np.eye(n), -np.eye(n)]).T  # quadprog: C^T x >= b
    ref = quadprog.solve_qp(P, -q, C, np.concatenate([-h, lb, -ub]))[0]
    assert status == "optimal"
    np.testing.assert_allclose(x, ref, atol=_ATOL)


def test_global_cvxopt_options_are_neither_used_nor_changed():
    saved = dict(solvers.options)
    try:
        # what rps.utilities.barrier_certificates does on import, made worse
        solvers.options.clear()
        solvers.options.update(
            {"maxiters": 1, "reltol": 1e-1, "feastol": 1e-1, "show_progress": True}
        )
        before = dict(solvers.options)
        a = np.array([1.0, 2.0])
        x, status = CvxoptQP()(2 * np.eye(2), -2 * a, np.array([[1.0, 1.0]]), np.array([1.0]))
        assert status == "optimal"
        np.testing.assert_allclose(x, [0.0, 1.0], atol=1e-6)
        assert dict(solvers.options) == before
    finally:
        solvers.options.clear()
        solvers.options.update(saved)


def test_per_call_options_are_applied():
    # one iteration cannot reach the tolerances: status "unknown", reported as no solution
    a = np.array([1.0, 2.0])
    x, status = CvxoptQP({"maxiters": 1})(
        2 * np.eye(2), -2 * a, np.array([[1.0, 1.0], [1.0, -1.0]]), np.array([1.0, 0.0])
    )
    assert x is None and status == "unknown"


def test_constant_rows_at_rest():
    # a CBF row with zero coefficient (pair at rest) is 0 <= h: dropped if h >= 0, else infeasible
    P, q = 2 * np.eye(2), np.array([-2.0, 0.0])
    x, status = solve(P, q, np.zeros((1, 2)), np.array([0.5]), None, None)
    assert status == "optimal"
    np.testing.assert_allclose(x, [1.0, 0.0], atol=1e-7)
    assert solve(P, q, np.zeros((1, 2)), np.array([-0.5]), None, None) == (None, "infeasible")


def test_infeasible_problem_gives_no_solution():
    G = np.array([[1.0], [-1.0]])
    x, status = solve(2 * np.eye(1), np.zeros(1), G, np.array([-1.0, -1.0]), None, None)
    assert x is None and status != "optimal"
    assert solve(2 * np.eye(1), np.zeros(1), None, None, np.ones(1), np.zeros(1)) == (
        None,
        "infeasible",
    )


def test_bad_input_errors():
    with pytest.raises(UnknownOptionError, match=r"unknown option 'max_iter'"):
        CvxoptQP({"max_iter": 5})
    with pytest.raises(ShapeError, match=r"P must have shape \(3, 3\), got \(2, 2\)"):
        solve(np.eye(2), np.zeros(3))
    with pytest.raises(ShapeError, match=r"G has 2 rows but h has 1 entries"):
        solve(np.eye(2), np.zeros(2), np.ones((2, 2)), np.ones(1))


def test_default_tolerances_are_tighter_than_cvxopts_own():
    assert DEFAULT_OPTIONS["show_progress"] is False
    assert DEFAULT_OPTIONS["abstol"] <= 1e-7 and DEFAULT_OPTIONS["reltol"] <= 1e-6
    assert DEFAULT_OPTIONS["feastol"] <= 1e-7 and DEFAULT_OPTIONS["maxiters"] >= 100


def _approaching_pair():
    # two robots 0.3 m apart closing at 0.4 m/s, D_min = 0.2 m: the collision row binds
    P = np.array([[0.0, 0.3], [0.0, 0.0]])
    V = np.array([[0.2, -0.2], [0.0, 0.0]])
    return P, V, np.zeros((2, 2))


def test_safety_filter_with_the_adapter_matches_piqp():
    from formation.safety import SafetyFilter

    P, V, U = _approaching_pair()
    ref = SafetyFilter(solver="piqp", d_min=0.2)(P, V, U)
    got = SafetyFilter(solver=CvxoptQP(), d_min=0.2)(P, V, U)
    assert ref.status == got.status == "optimal" and got.fallback is None
    np.testing.assert_allclose(got.u, ref.u, atol=_ATOL)
    assert np.abs(got.u).max() > 0.1  # the constraint acted (braking apart)


@pytest.mark.parametrize("policy", ["brake", "keep_last"])
def test_no_solution_goes_through_the_filters_infeasibility_policy(policy):
    from formation.safety import SafetyFilter

    P, V, U = _approaching_pair()
    result = SafetyFilter(solver=CvxoptQP({"maxiters": 1}), on_infeasible=policy, d_min=0.2)(
        P, V, U
    )
    assert result.status == "unknown"  # CVXOPT's status, reported by the adapter
    assert result.fallback == "brake"  # keep_last has no previous command at the first call


def test_no_solution_with_the_raise_policy_raises():
    from formation.errors import InfeasibleSafetyQP
    from formation.safety import SafetyFilter

    P, V, U = _approaching_pair()
    f = SafetyFilter(solver=CvxoptQP({"maxiters": 1}), on_infeasible="raise", d_min=0.2)
    with pytest.raises(InfeasibleSafetyQP, match=r"solver 'cvxopt_qp\.CvxoptQP', status 'unknown'"):
        f(P, V, U)
