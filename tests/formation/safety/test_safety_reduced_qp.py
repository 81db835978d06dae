"""The full QP of the sub-QP step goes to daqp without the rows that no iterate can reach, and
gives the same answer bit for bit (``SafetyFilter._reduced_qp``).

Checked against daqp on every row: on closed loops with many robots (every filter decision and
number compared with a filter that never drops a row, numpy path and compiled kernels), and on
synthetic QPs with ``P = I`` and the box, including the cases where the rows must not be
dropped (the backup nearer to ``u_f`` than the answer, an infeasible QP, NaN rows, a row that
the reduced answer violates).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import formation.safety.filter as F
from formation.safety import SafetyFilter, _kernels
from formation.safety.solvers import QPSolver

pytest.importorskip("daqp")


from . import _scenarios as S


def _same(ra, rb) -> bool:
    return (
        ra.u.tobytes() == rb.u.tobytes()
        and ra.h.tobytes() == rb.h.tobytes()
        and ra.active.tobytes() == rb.active.tobytes()
        and ra.status == rb.status
        and ra.theta == rb.theta
        and ra.fallback == rb.fallback
        and ra.relaxed == rb.relaxed
    )


def _kernel_choices():
    out = ["numpy"]
    try:
        import numba  # noqa: F401
    except ImportError:
        pass
    else:
        out.append("numba")
    return out


def _crossing_start(n, seed):
    """Robots on a grid of columns with random heights, each heading for its mirror image
    through the centre (the benchmark's random-goal scene): many pairs brake at once, so the
    exact check rejects the QP answer and the cutting planes solve full QPs."""
    rng = np.random.default_rng(seed)
    P = np.stack([np.linspace(-1.4, 1.4, n), rng.uniform(-0.8, 0.8, n)])
    P[0] = P[0][rng.permutation(n)]
    return P, -P


@pytest.mark.parametrize("kernels", _kernel_choices())
@pytest.mark.parametrize(("n", "seed", "steps"), [(50, 0, 40), (30, 3, 60), (40, 5, 50)])
def test_closed_loop_identical_to_the_full_qp(kernels, n, seed, steps, monkeypatch):
    """The filter that drops rows and the one that never does agree in every field of every
    call, and in the counters; the reduced QP was used."""
    used = {"reduced": 0, "refused": 0}
    reduced = SafetyFilter._reduced_qp

    def counting(self, *args):
        out = reduced(self, *args)
        used["reduced" if out is not None else "refused"] += 1
        return out

    monkeypatch.setattr(SafetyFilter, "_reduced_qp", counting)
    P, goals = _crossing_start(n, seed)
    V = np.zeros_like(P)
    opts = dict(d_min=S.D_MIN, accel_max=S.ACCEL, arena=(-1.6, 1.6, -1.0, 1.0), kernels=kernels)
    fa, fb = SafetyFilter(**opts), SafetyFilter(**opts)
    for _k in range(steps):
        U = np.clip(goals - P - 1.6 * V, -1.0, 1.0)
        monkeypatch.setattr(F, "_REDUCE_FROM", 64)
        ra = fa.filter(P, V, U)
        monkeypatch.setattr(F, "_REDUCE_FROM", None)
        rb = fb.filter(P, V, U)
        assert _same(ra, rb)
        P, V = P + V * S.DT + 0.5 * S.DT * S.DT * ra.u, V + ra.u * S.DT
    assert fa.counts == fb.counts and len(fa.events) == len(fb.events)
    assert fa.counts["backtrack"] > 0
    assert used["reduced"] > 5, used


def _filter(kernels):
    """A filter whose ``_reduced_qp`` runs on the numpy path or on the compiled kernels."""
    f = SafetyFilter()
    f._kern = _kernels.resolve(kernels)
    return f


def _synthetic(rng, N, m, far_share=0.8):
    """``P = I`` over 2N inputs, the box ``|x| ≤ 1``, m unit-norm two-robot rows: a share far
    from binding (large bounds), the others near the nominal input; a backup in the box that
    meets every row."""
    a = rng.integers(0, N, m)
    b = (a + rng.integers(1, N, m)) % N
    C = rng.normal(size=(4, m))
    C /= np.sqrt((C * C).sum(0))
    cols = F._columns(a, b)
    uf = rng.uniform(-1.5, 1.5, 2 * N)
    Ub = rng.uniform(-0.2, 0.2, 2 * N)
    at_b = (C * Ub[cols]).sum(0)
    rhs = at_b + rng.uniform(0.0, 0.5, m)  # the backup meets every row
    far = rng.random(m) < far_share
    rhs[far] += rng.uniform(10.0, 1e4, int(far.sum()))
    problem = SimpleNamespace(
        n_robots=N,
        P=np.eye(2 * N),
        q=-uf,
        lb=-np.ones(2 * N),
        ub=np.ones(2 * N),
        backup=Ub.reshape(N, 2).T,
    )
    return problem, C, cols, rhs


def _full(solver, problem, C, cols, rhs):
    n = 2 * problem.n_robots
    G = F._dense_all(n, cols + np.arange(0, cols.shape[1] * n, n), C)
    x, status = solver(problem.P, problem.q, G, rhs, problem.lb, problem.ub)
    return x, status, (G @ x if x is not None else None)


@pytest.mark.parametrize("kernels", _kernel_choices())
def test_reduced_qp_bit_equal_on_synthetic_rows(kernels):
    rng = np.random.default_rng(7)
    f = _filter(kernels)
    solver = QPSolver("daqp")
    done = 0
    for trial in range(120):
        N = int(rng.integers(3, 40))
        m = int(rng.integers(64, 400))
        problem, C, cols, rhs = _synthetic(rng, N, m, far_share=rng.uniform(0.3, 0.95))
        out = f._reduced_qp(solver, problem, C, cols, rhs)
        x, status, lhs = _full(solver, problem, C, cols, rhs)
        if out is None:
            continue
        done += 1
        assert x is not None, trial
        assert out[0].tobytes() == x.tobytes(), trial
        assert out[1] == status
        tol = F._FEAS_TOL * (1.0 + np.abs(rhs))
        assert np.array_equal(out[2] - rhs > tol, lhs - rhs > tol)
        np.testing.assert_allclose(out[2], lhs, rtol=0, atol=1e-12)
    assert done > 60, done


@pytest.mark.parametrize("kernels", _kernel_choices())
def test_reduced_qp_refuses_when_it_cannot_prove_the_answer(kernels):
    rng = np.random.default_rng(11)
    f = _filter(kernels)
    solver = QPSolver("daqp")
    N, m = 10, 200
    problem, C, cols, rhs = _synthetic(rng, N, m)
    assert f._reduced_qp(solver, problem, C, cols, rhs) is not None
    # the backup at u_f itself: a zero radius drops every row u_f meets, then the reduced answer
    # (u_f clipped into the box, or a row's projection) may leave the ball: checked, refused
    # unless the dropped rows hold with room
    near = SimpleNamespace(**{**vars(problem), "backup": (-problem.q).reshape(N, 2).T})
    rhs2 = rhs.copy()
    v0 = (C * (-problem.q)[cols]).sum(0)
    rhs2[:20] = v0[:20] + 1e-4  # barely met at u_f: within any radius of the clipped answer
    out = f._reduced_qp(solver, near, C, cols, rhs2)
    full = _full(solver, near, C, cols, rhs2)
    assert out is None or out[0].tobytes() == full[0].tobytes()
    # infeasible rows: refused (the caller solves the full QP and gets its status)
    bad = rhs.copy()
    bad[0] = -1e3
    assert f._reduced_qp(solver, problem, C, cols, bad) is None
    # a NaN row is never dropped: with it, too few rows go only if the rest is near
    nan = rhs.copy()
    nan[5] = np.nan
    kept = []
    solve = solver

    def spy(P, q, G, h, lb, ub):
        kept.append(h.copy())
        return solve(P, q, G, h, lb, ub)

    f._reduced_qp(spy, problem, C, cols, nan)
    assert kept and np.isnan(kept[0]).any()


@pytest.mark.parametrize("kernels", _kernel_choices())
def test_reduced_qp_refuses_a_dropped_row_that_the_answer_violates(kernels):
    """The backup at u_f (radius 0 for choosing the rows): a row met at u_f is dropped; when the
    reduced answer violates it, the check with the answer's own radius refuses the answer."""
    f = _filter(kernels)
    solver = QPSolver("daqp")
    N = 2
    uf = np.array([0.5, -0.5, -0.5, 0.0])
    # robot 0: x_0x <= 0 and x_0y >= 0.3 (both violated at u_f, kept); robot 1: 70 far rows
    a = np.array([0, 0] + [1] * 70)
    C = np.zeros((4, 72))
    C[0, 0] = 1.0
    C[1, 1] = -1.0
    C[0, 2:] = 1.0
    rhs = np.concatenate([[0.0, -0.3], np.full(70, 5.0)])
    problem = SimpleNamespace(
        n_robots=N, P=np.eye(4), q=-uf, lb=-np.ones(4), ub=np.ones(4), backup=uf.reshape(N, 2).T
    )
    kept = []

    def spy(P, q, G, h, lb, ub):
        kept.append(h.shape[0])
        return solver(P, q, G, h, lb, ub)

    def reduced(C, a, rhs):
        cols = F._columns(a, a)
        return f._reduced_qp(spy, problem, C, cols, rhs), _full(solver, problem, C, cols, rhs)

    out, full = reduced(C, a, rhs)
    assert kept == [2]  # the far rows dropped, the answer (0, 0.3, -0.5, 0) proven
    assert out is not None and out[0].tobytes() == full[0].tobytes()
    np.testing.assert_allclose(out[0], [0.0, 0.3, -0.5, 0.0], atol=1e-12)
    # add x_0x + x_0y <= 0.2: met at u_f (0.0), violated by the reduced answer (0.3)
    C2 = np.concatenate([C, np.array([[1.0], [1.0], [0.0], [0.0]])], axis=1)
    kept.clear()
    out, full = reduced(C2, np.append(a, 0), np.append(rhs, 0.2))
    assert kept == [2]  # it was dropped, and then the answer refused
    assert out is None
    assert full[0] is not None and full[0][0] + full[0][1] <= 0.2 + 1e-9
