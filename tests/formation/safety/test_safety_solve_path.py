"""The solve path's shortcuts give the numbers of the plain expressions, bit for bit.

The filter evaluates the rows from the stacked coefficients ``[ca; cb]`` (one gather of the
stacked input), writes the dense rows of the full QP at flat positions, reuses the nominal
check's row values and the sub-QP's row tolerances for the active set, and gathers the
candidate rows once per cycle.  Each is checked here against an independent scalar (pure
Python float) evaluation of the documented expression, including the sign of zeros, on
adversarial rows (exact zeros of both signs, a single-robot row with a second block, huge and
tiny magnitudes), and call by call on closed-loop runs (the active rows and the nominal
decision recomputed from scratch).  The decisions against the previous implementation are
checked in test_safety_equivalence.py.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest

import formation.safety.filter as F
from formation.safety import Obstacle, SafetyFilter, SafetyProblem
from formation.safety.problem import stacked_values

from . import _scenarios as S


def _bits(v: float) -> bytes:
    return struct.pack("<d", v)


def _rows(rng, N, m):
    """Compact rows with the awkward values: ±0.0 coefficients, rows on one robot (b = a, cb
    zero of either sign, or even nonzero), huge and tiny magnitudes."""
    a = rng.integers(0, N, m)
    b = np.where(rng.random(m) < 0.5, a, rng.integers(0, N, m))
    pool = np.array([0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 1e300, 3.5, -2.25, 1e-17])
    C = np.where(rng.random((4, m)) < 0.4, rng.choice(pool, (4, m)), rng.normal(size=(4, m)))
    single = b == a
    # most single-robot rows have a zero second block, of either sign (as ai * 0.0 gives)
    zero = single & (rng.random(m) < 0.8)
    C[2:, zero] = rng.choice([0.0, -0.0], (2, int(zero.sum())))
    return a, b, C


def _ref_value(C, a, b, x, r):
    """Row r in Python floats: ((ca_x x_a,x + ca_y x_a,y) + cb_x x_b,x) + cb_y x_b,y."""
    c = [float(v) for v in C[:, r]]
    xa, ya = float(x[2 * a[r]]), float(x[2 * a[r] + 1])
    xb, yb = float(x[2 * b[r]]), float(x[2 * b[r] + 1])
    return c[0] * xa + c[1] * ya + c[2] * xb + c[3] * yb


def test_stacked_values_are_the_plain_sums_bit_for_bit():
    rng = np.random.default_rng(3)
    for _trial in range(60):
        N = int(rng.integers(1, 9))
        m = int(rng.integers(0, 40))
        a, b, C = _rows(rng, N, m)
        x = np.where(
            rng.random(2 * N) < 0.2, rng.choice([0.0, -0.0, 1.0], 2 * N), rng.normal(size=2 * N)
        )
        got = stacked_values(C, F._columns(a, b), x)
        assert got.shape == (m,)
        for r in range(m):
            assert _bits(got[r]) == _bits(_ref_value(C, a, b, x, r)), r


def _ref_dense(n, a, b, C, skip_zero):
    """The documented dense rows, entry by entry in Python floats (+0.0 start)."""
    G = [[0.0] * n for _ in range(C.shape[1])]
    for r in range(C.shape[1]):
        G[r][2 * a[r]] = float(C[0, r])
        G[r][2 * a[r] + 1] = float(C[1, r])
        if skip_zero and C[2, r] == 0.0 and C[3, r] == 0.0:
            continue
        G[r][2 * b[r]] = G[r][2 * b[r]] + float(C[2, r])
        G[r][2 * b[r] + 1] = G[r][2 * b[r] + 1] + float(C[3, r])
    return G


def _same_matrix(got, ref):
    assert got.shape == (len(ref), len(ref[0]) if ref else got.shape[1])
    for r, row in enumerate(ref):
        for c, v in enumerate(row):
            assert _bits(got[r, c]) == _bits(v), (r, c, got[r, c], v)


@pytest.mark.parametrize("pairs_only", [False, True])
def test_dense_rows_at_flat_positions_are_the_documented_matrix(pairs_only):
    rng = np.random.default_rng(11 + pairs_only)
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    for _trial in range(40):
        N = int(rng.integers(2, 8))
        m = int(rng.integers(1, 30))
        a, b, C = _rows(rng, N, m)
        if pairs_only:  # every row with a nonzero second block (the all-rows branch)
            b = (a + 1 + rng.integers(0, N - 1, m)) % N
            C[2:] = np.where(C[2:] == 0.0, 0.5, C[2:])
        n = 2 * N
        cols = F._columns(a, b)
        G = F._dense_all(n, f._positions(n, cols), C)
        _same_matrix(G, _ref_dense(n, a, b, C, True))
        # the sub-QP's matrix adds the second block on every row
        _same_matrix(F._dense(n, 2 * a, 2 * b, C[:2], C[2:]), _ref_dense(n, a, b, C, False))


def test_cached_positions_follow_the_row_structure():
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    a, b = np.array([0, 1, 2]), np.array([1, 2, 0])
    cols = F._columns(a, b)
    cols.setflags(write=False)  # a cached (read-only) structure: kept
    p1 = f._positions(6, cols)
    assert f._positions(6, cols) is p1
    assert np.array_equal(p1, cols + np.array([0, 6, 12]))
    p2 = f._positions(8, cols)  # another width: recomputed
    assert np.array_equal(p2, cols + np.array([0, 8, 16]))
    other = F._columns(a, b)  # equal values, another (writable) array: not taken from the cache
    assert f._positions(8, other) is not p2
    assert f._robot_count(5, a, b) == 3
    a2, b2 = np.array([0, 0]), np.array([0, 4])
    a2.setflags(write=False)
    b2.setflags(write=False)
    assert f._robot_count(5, a2, b2) == 2
    assert f._robot_count(5, a2, b2) == 2  # from the cache
    assert f._robot_count(9, a2, b2) == 2  # another N: counted again


def _scene_problems(steps=120):
    """Built problems of a closed-loop swap with a static obstacle (N = 6, every pair sensed),
    with the filter's own results."""
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P, goals = S.swap_start(6)
    V = np.zeros_like(P)
    out = []
    for _k in range(steps):
        obs = [Obstacle((0.0, 0.0), (0.0, 0.0), 0.16)]
        problem = f.build(P, V, S.nominal(P, V, goals), obs)
        h0 = problem.h.copy()
        res = f.solve(problem)
        out.append((problem, h0, res))
        P, V = P + V * S.DT + 0.5 * S.DT * S.DT * res.u, V + res.u * S.DT
    return f, out


def test_problem_values_and_compact_rows_match_the_plain_arrays():
    f, runs = _scene_problems(60)
    rng = np.random.default_rng(5)
    for problem, _h0, _res in runs:
        N = problem.n_robots
        x = rng.uniform(-1.5, 1.5, 2 * N)
        ref = problem.lhs(x.reshape(N, 2).T)  # the two-block expression
        assert problem.values(x).tobytes() == ref.tobytes()
        # the dense matrix of SafetyProblem is the filter's full-QP matrix
        every = np.arange(problem.h.shape[0])
        G = F._dense_all(2 * N, f._positions(2 * N, problem._cols), problem._C)
        assert G.tobytes() == problem.dense_rows(every).tobytes()
        idx = np.flatnonzero(rng.random(problem.h.shape[0]) < 0.5)
        a, b, ca, cb, C, cols = f._compact(problem, idx)
        assert np.array_equal(a, problem._a[idx]) and np.array_equal(b, problem._b[idx])
        assert ca.tobytes() == problem._ca[:, idx].tobytes()
        assert cb.tobytes() == problem._cb[:, idx].tobytes()
        assert stacked_values(C, cols, x).tobytes() == problem.lhs(x.reshape(N, 2).T, idx).tobytes()
        full = f._compact(problem, every)  # every row: the arrays themselves, no copies
        assert full[0] is problem._a and full[4] is problem._C


def _checking_solve(monkeypatch):
    """Wrap ``SafetyFilter.solve``: after each call, the active rows and the nominal decision
    are recomputed from scratch and compared; returns the counts of the reuse branches."""
    seen = {"nominal_reused": 0, "tol_reused": 0, "subset": 0, "calls": 0}
    solve = SafetyFilter.solve

    def checked(self, problem):
        h_before = problem.h
        res = solve(self, problem)
        h = problem.h  # the certified targets replace it when the recovery rows are infeasible
        slack = h - problem.lhs(res.u)
        assert np.array_equal(res.active, np.flatnonzero(slack <= 1e-6 * (1.0 + np.abs(h))))
        idx = np.flatnonzero(problem.candidate)
        uf = -problem.q
        in_box = bool(np.all(uf >= problem.lb) and np.all(uf <= problem.ub))
        rows_ok = in_box and bool(np.all(problem.lhs(uf.reshape(-1, 2).T, idx) <= h_before[idx]))
        if idx.size and res.theta == 1.0 and res.fallback is None:
            # nominal exactly when u_f is in the box and meets every candidate row
            assert (res.status == "nominal") == rows_ok, res.status
        every = idx.size == problem.h.shape[0] > 0
        seen["nominal_reused"] += res.status == "nominal" and every
        seen["tol_reused"] += self._row_tol is not None and self._row_tol[0] is problem.h
        seen["subset"] += 0 < idx.size < problem.h.shape[0]
        seen["calls"] += 1
        return res

    monkeypatch.setattr(SafetyFilter, "solve", checked)
    return seen


@pytest.mark.parametrize("kind", ["swap", "random"])
def test_active_rows_and_nominal_decision_recomputed_call_by_call(kind, monkeypatch):
    """The reused row values and tolerances give the active rows and the nominal decision that a
    computation from scratch gives, at every call of a closed loop."""
    seen = _checking_solve(monkeypatch)
    n = 20 if kind == "random" else 6
    S.run(kind, n=n, steps=150)
    assert seen["calls"] == 150
    if kind == "swap":  # every row a candidate: the sub-QP's tolerances reused
        assert seen["tol_reused"] > 50, seen
    assert seen["subset"] > 0, seen  # candidate subsets: the compact rows gathered


def test_nominal_row_values_reused_on_close_pairs(monkeypatch):
    """Two to four robots close together and approaching (every row a candidate), nominal inputs
    around braking: the nominal input's row values are reused for the active rows."""
    seen = _checking_solve(monkeypatch)
    rng = np.random.default_rng(21)
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    for _ in range(150):
        N = int(rng.integers(2, 5))
        P = np.stack([np.arange(N) * rng.uniform(0.18, 0.3), rng.normal(0.0, 0.02, N)])
        V = np.stack([np.linspace(0.2, -0.2, N) * rng.uniform(0.2, 1.5), np.zeros(N)])
        U = -V * rng.uniform(0.5, 3.0) + rng.normal(0.0, 0.05, (2, N))
        f.reset()
        f.filter(P, V, U)
    assert seen["nominal_reused"] > 10, seen
    assert seen["tol_reused"] > 10, seen


def test_problem_values_without_stacked_rows_falls_back_to_lhs():
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P = np.array([[0.0, 0.2, 0.5], [0.0, 0.0, 0.1]])
    problem = f.build(P, np.array([[0.3, -0.3, 0.0], [0.0, 0.0, 0.1]]), np.zeros((2, 3)))
    assert isinstance(problem, SafetyProblem)
    x = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    ref = problem.values(x)
    problem._C = None
    assert problem.values(x).tobytes() == ref.tobytes()
