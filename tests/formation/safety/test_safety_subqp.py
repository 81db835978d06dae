"""The default (backup) form solves only the sub-QP of the robots in violated rows, by constraint
generation; every other robot gets exactly its box-clipped nominal input.  Checked against the
full QP (every candidate row, every robot) solved independently by quadprog, on random states
with obstacles, and on synthetic rows including infeasible ones."""

from __future__ import annotations

import numpy as np
import pytest

import formation.safety.filter as filt
from formation.safety import Obstacle, SafetyFilter

quadprog = pytest.importorskip("quadprog")


def _full_qp(problem, idx):
    """min ½‖x - u_f‖² over the rows ``idx`` and the box, by quadprog (dense, all variables)."""
    G, h = problem.dense_rows(idx), problem.h[idx]
    n = problem.q.shape[0]
    C = np.vstack([-G, np.eye(n), -np.eye(n)]).T
    b = np.concatenate([-h, problem.lb, -problem.ub])
    try:
        return quadprog.solve_qp(np.eye(n), -problem.q, C, b)[0]
    except ValueError:  # "constraints are inconsistent, no solution"
        return None


def _random_state(rng, n):
    """Robots spread in a 4 × 3 m area, at least 0.3 m apart and 0.45 m from a static obstacle,
    random speeds and nominal inputs, and a moving obstacle."""
    c = rng.uniform([-1.5, -1.0], [1.5, 1.0])
    pts = []
    while len(pts) < n:
        p = rng.uniform([-2.0, -1.5], [2.0, 1.5])
        if np.hypot(*(p - c)) >= 0.45 and all(np.hypot(*(p - q)) >= 0.3 for q in pts):
            pts.append(p)
    P = np.array(pts).T
    V = rng.uniform(-0.4, 0.4, P.shape)
    U = rng.uniform(-1.5, 1.5, P.shape)  # partly outside the box |u| ≤ 1
    obstacles = [
        Obstacle(c, (0.0, 0.0), 0.16),
        Obstacle((0.0, -1.2), (0.0, 0.3), 0.12, accel_max=0.1),
    ]
    return P, V, U, obstacles


@pytest.mark.parametrize("n", [6, 12, 25, 50])
def test_subqp_is_the_full_qp_and_leaves_the_other_robots_clipped(n, monkeypatch):
    # force the sub-QP path even when the rows involve most robots
    monkeypatch.setattr(filt, "_FULL_QP_SHARE", 1.01)
    rng = np.random.default_rng(100 + n)
    f = SafetyFilter(d_min=0.15, accel_max=1.0, arena=(-2.2, 2.2, -1.7, 1.7))
    checked = partial = 0
    for _ in range(25):
        P, V, U, obstacles = _random_state(rng, n)
        problem = f.build(P, V, U, obstacles)
        idx = np.flatnonzero(problem.candidate)
        if idx.size == 0:
            continue
        x_sub, status = f._solve_rows(problem, idx)
        x_ref = _full_qp(problem, idx)
        if x_ref is None:
            assert x_sub is None
            continue
        assert x_sub is not None, status
        np.testing.assert_allclose(x_sub, x_ref, atol=1e-7, rtol=0)
        # robots in no violated row: exactly the clipped nominal input, bit for bit
        Xs = x_sub.reshape(n, 2).T
        clipped = np.clip(U, -1.0, 1.0)
        a, b = problem._a[idx], problem._b[idx]
        rows_of = np.zeros(n, dtype=bool)
        rows_of[a] = True
        rows_of[b] = True
        free = ~rows_of
        assert np.array_equal(Xs[:, free], clipped[:, free])
        moved = np.flatnonzero(np.any(Xs != clipped, axis=0))
        partial += moved.size < n
        checked += 1
    assert checked >= 10
    if n >= 25:
        assert partial > 0  # the sub-QP was smaller than the full one somewhere


def test_subqp_on_synthetic_rows_matches_the_full_qp_including_infeasible():
    rng = np.random.default_rng(7)
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    N = 10
    P = np.stack([np.arange(N) * 1.0, np.zeros(N)])
    problem = f.build(P, np.zeros((2, N)), np.zeros((2, N)))
    infeasible = feasible = 0
    for trial in range(200):
        m = int(rng.integers(1, 12))
        a = rng.integers(0, N, m)
        b = np.where(rng.random(m) < 0.5, a, rng.integers(0, N, m))
        ca = rng.normal(size=(2, m))
        cb = np.where(b != a, 1.0, 0.0) * rng.normal(size=(2, m))
        rhs = rng.normal(scale=1.0, size=m)
        if trial % 4 == 0:  # two opposite rows on one robot with an empty gap: infeasible
            a = np.append(a, [a[0], a[0]])
            b = np.append(b, [a[0], a[0]])
            ca = np.hstack([ca, [[1.0, -1.0], [0.0, 0.0]]])
            cb = np.hstack([cb, np.zeros((2, 2))])
            rhs = np.append(rhs, [-0.2, -0.2])  # u_x ≤ -0.2 and -u_x ≤ -0.2
        problem.q = -rng.uniform(-1.5, 1.5, 2 * N)
        x, status, _lhs = f._subqp(f._solver, problem, a, b, ca, cb, rhs)
        k = rhs.shape[0]
        G = np.zeros((k, 2 * N))
        r = np.arange(k)
        G[r, 2 * a] += ca[0]
        G[r, 2 * a + 1] += ca[1]
        G[r, 2 * b] += cb[0]
        G[r, 2 * b + 1] += cb[1]
        C = np.vstack([-G, np.eye(2 * N), -np.eye(2 * N)]).T
        bb = np.concatenate([-rhs, problem.lb, -problem.ub])
        try:
            ref = quadprog.solve_qp(np.eye(2 * N), -problem.q, C, bb)[0]
        except ValueError:
            ref = None
        if ref is None:
            assert x is None, f"trial {trial}: the full QP is infeasible, the sub-QP said {status}"
            infeasible += 1
        else:
            assert x is not None, f"trial {trial}: {status}"
            np.testing.assert_allclose(x, ref, atol=1e-7, rtol=0)
            feasible += 1
    assert infeasible >= 40 and feasible >= 40
