"""The compiled kernels of the backup form (``SafetyFilter(kernels="numba")``) give the numpy
path's numbers bit for bit: every output array of ``backup_input``, ``backup_rows`` and
``ExactCheck`` on random and adversarial states (signed zeros included), and every call of the
closed-loop filter against the frozen previous implementation (``_twin.Twin``).  Also the
option's refusals and fallbacks: ``kernels="numba"`` without numba raises the named error,
``"auto"`` falls back to numpy, and a machine without a usable cache directory still compiles.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from formation.errors import FormationError, HarnessError, RangeError
from formation.safety import SafetyFilter, _kernels
from formation.safety import backup as bk
from formation.safety import filter as F
from formation.safety.arena import _NORMALS
from formation.safety.problem import stacked_values

from . import _scenarios as S
from . import _twin as T

numba = pytest.importorskip("numba")


@pytest.fixture(scope="module")
def kern():
    return _kernels.load()


def _same(a, b) -> bool:
    """Bit equality of two arrays (NaN where NaN, the sign of every zero)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind != "f":
        return np.array_equal(a, b)
    return a.tobytes() == b.tobytes() or (
        np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))
    )


def test_bit_comparison_sees_the_sign_of_zero_and_nan():
    assert _same(np.array([0.0, np.nan]), np.array([0.0, np.nan]))
    assert not _same(np.array([0.0]), np.array([-0.0]))
    assert not _same(np.array([1.0]), np.array([np.nextafter(1.0, 2.0)]))


def _state(rng, trial):
    """A random backup-form state: 2-24 robots, 0-3 static obstacles, walls on every other
    trial, all three integrator sets; adversarial variants: robots at rest (exact zeros and
    negative zeros), velocities exactly tangent to a wall or an obstacle, robots overlapping
    (h < 0), robots outside the arena, a robot on an obstacle's boundary."""
    N = int(rng.integers(2, 25))
    M = int(rng.integers(0, 4))
    P = rng.uniform(-1.5, 1.5, (2, N))
    V = rng.normal(0.0, 0.4, (2, N))
    kind = trial % 7
    if kind == 1:  # at rest, with signed zeros
        V = np.where(rng.random((2, N)) < 0.5, -0.0, 0.0)
    elif kind == 2:  # sliding along the walls / some components exactly zero
        V[rng.random((2, N)) < 0.5] = -0.0
    elif kind == 3:  # overlapping pairs (h < 0) and robots outside the box
        P[:, 1] = P[:, 0] + 0.03
        P[0, -1] = 2.0
    C = rng.uniform(-1.0, 1.0, (2, M))
    if M and kind == 4:  # a robot exactly on an obstacle's D and moving tangentially
        P[:, 0] = C[:, 0] + np.array([0.245, 0.0])
        V[:, 0] = (0.0, 0.3)
    if kind == 5:  # a robot moving exactly along its direction to an obstacle/wall normal
        V[1] = 0.0
    beta = rng.choice([0.25, 0.5, 1.0], N)
    dt = [0.01, 0.033, 0.002][(trial // 3) % 3]
    i, j = np.triu_indices(N, 1)
    if trial % 5 == 0:
        i, j = i[:0], j[:0]
    elif trial % 5 == 1:  # a subset (sensed pairs), as fresh writable arrays
        keep = rng.random(i.size) < 0.4
        i, j = i[keep].astype(np.intp), j[keep].astype(np.intp)
    walls = None
    if trial % 2:
        w = np.tile(np.arange(4), N)
        off = np.array([1.6, 1.6, 1.0, 1.0]) - 0.055
        walls = (np.repeat(np.arange(N), 4), w, _NORMALS[:, w], off[w])
    cs = [(0.5,), (1.0,), (0.5, 1.0)][trial % 3]
    od = rng.uniform(0.2, 0.3, M)
    return P, V, beta, dt, (i, j), C, od, np.arange(M), walls, cs


def _inputs(rng, N):
    """Inputs for the check: in the box, a stack, outside the box, exact zeros and -0.0."""
    return (
        rng.uniform(-1, 1, (2, N)),
        rng.uniform(-1, 1, (7, 2, N)),
        3 * rng.uniform(-1, 1, (2, N)),
        np.full((2, N), -0.0),
        rng.uniform(-1, 1, (2, 2 * N))[:, ::2],  # a strided view
    )


@pytest.mark.parametrize("seed", [0, 1])
def test_kernels_bit_equal_to_numpy_on_random_states(kern, seed):
    rng = np.random.default_rng(seed)
    for trial in range(150):
        P, V, beta, dt, pairs, C, od, oi, walls, cs = _state(rng, trial)
        N = P.shape[1]
        U0 = None if trial % 4 == 0 else rng.uniform(-1.0, 1.0, (2, N))
        if trial % 4 == 1:
            U0 = np.zeros((2, N)) * -1.0
        args = (P, V, beta, dt, 3.0, pairs, 0.15, C, od)
        alpha = np.ones(N) if trial % 2 else None
        ea = bk.ExactCheck(*args, walls, cs, alpha=alpha)
        eb = bk.ExactCheck(*args, walls, cs, alpha=alpha, kernels=kern)
        where = f"trial {trial}"
        assert _same(ea.target, eb.target), where
        assert _same(ea._PV, eb._PV), where
        for x, y in zip(ea.h_rest, eb.h_rest):
            assert (x is None) == (y is None), where
            if x is not None:
                assert _same(x, y), where
        assert (ea._near is None) == (eb._near is None), where
        if ea._near is not None:  # the same rows kept (the kernels take them as masks)
            kp, ko, kw = eb._near
            i, j = pairs
            assert _same(ea._near[0], i[kp]) and _same(ea._near[1], j[kp]), where
            if i.size:
                assert _same(ea._near[2], ea._t_pair[kp]), where
            if ea._near[3] is not None:
                assert _same(ea._near[3], ea.ri[ko]) and _same(ea._near[6], ea._t_obs[ko]), where
            if walls is not None:
                assert _same(ea._near[7][0], walls[0][kw]), where
                assert _same(ea._near[8], ea._t_wall[kw]), where
        for U in _inputs(rng, N):
            a, b = ea.margin(U), eb.margin(U)
            assert type(a) is type(b) and _same(a, b), (where, U.shape)
        assert _same(bk.backup_input(V, beta, dt), bk.backup_input(V, beta, dt, kern)), where
        ra = bk.backup_rows(*args, oi, walls, cs, U0=U0)
        hand = {"Ub": bk.backup_input(V, beta, dt), "h_rest": ea.h_rest}
        for kw in ({}, hand):
            rb = bk.backup_rows(*args, oi, walls, cs, U0=U0, kernels=kern, **kw)
            assert set(ra) == set(rb), where
            for key, a in ra.items():
                if key != "_layout":
                    assert _same(a, rb[key]), (where, key)
            rows = pairs[0].size + N * C.shape[1] + 4 * N * (trial % 2)
            assert rb["rhs"].size == len(cs) * rows


def test_signed_zero_sums_follow_numpy_reduction(kern):
    """numpy's axis sums start from +0.0 (``[-0.0, -0.0]`` sums to +0.0): a wall with offset
    -0.0 and a robot at rest at (-0.0, -0.0) gives the wall row ``h = -0.0`` there, where a
    plain ``x0 + x1`` would give +0.0; the kernels follow numpy."""
    P = np.array([[-0.0, 0.5], [-0.0, 0.3]])
    V = np.zeros((2, 2))
    wn = np.array([[1.0, 1.0], [0.0, 0.0]])
    walls = (np.array([0, 1]), np.array([0, 0]), wn, np.array([-0.0, 1.0]))
    none = np.zeros(0, np.intp)
    args = (P, V, np.full(2, 0.5), 0.01, 3.0, (none, none), 0.15, np.zeros((2, 0)), np.zeros(0))
    ea = bk.ExactCheck(*args, walls, (0.5, 1.0))
    eb = bk.ExactCheck(*args, walls, (0.5, 1.0), kernels=kern)
    assert np.signbit(ea.h_rest[1][0])  # the case is the one that tells the two sums apart
    assert _same(ea.h_rest[1], eb.h_rest[1]) and _same(ea.target, eb.target)
    for U in (np.zeros((2, 2)), np.full((2, 2), -0.0)):
        assert _same(ea.margin(U), eb.margin(U))
    for U0 in (None, np.full((2, 2), -0.0)):
        ra = bk.backup_rows(*args, none, walls, (0.5, 1.0), U0=U0)
        rb = bk.backup_rows(*args, none, walls, (0.5, 1.0), U0=U0, kernels=kern)
        for key in ("ca", "cb", "rhs", "rhs_safe", "h"):
            assert _same(ra[key], rb[key]), key


def test_kernels_propagate_nan_like_numpy(kern):
    """A non-finite state gives the same NaNs (the filter then names the row: no silent drop)."""
    rng = np.random.default_rng(3)
    P, V, beta, dt, pairs, C, od, oi, walls, cs = _state(rng, 1)
    V = V.copy()
    V[0, 0] = np.nan
    args = (P, V, beta, dt, 3.0, pairs, 0.15, C, od)
    ea = bk.ExactCheck(*args, walls, cs)
    eb = bk.ExactCheck(*args, walls, cs, kernels=kern)
    assert np.isnan(ea.target).any() and _same(ea.target, eb.target)
    U = rng.uniform(-1, 1, (2, P.shape[1]))
    assert np.isnan(ea.margin(U)) and np.isnan(eb.margin(U))
    ra = bk.backup_rows(*args, oi, walls, cs)
    rb = bk.backup_rows(*args, oi, walls, cs, kernels=kern)
    for key in ("ca", "cb", "rhs", "rhs_safe", "h"):
        assert _same(ra[key], rb[key]), key


def test_coincident_robots_raise_the_same_error(kern):
    P = np.array([[0.0, 0.5, 0.0], [0.0, 0.0, 0.0]])
    V = np.zeros((2, 3))
    args = (P, V, np.full(3, 0.5), 0.01, 3.0, np.triu_indices(3, 1), 0.15, np.zeros((2, 0)))
    with pytest.raises(FormationError) as a:
        bk.backup_rows(*args, np.zeros(0), np.zeros(0, np.intp), None, (0.5,))
    with pytest.raises(FormationError) as b:
        bk.backup_rows(*args, np.zeros(0), np.zeros(0, np.intp), None, (0.5,), kernels=kern)
    assert str(a.value) == str(b.value) and "robots 0 and 2" in str(a.value)


def _pair_case(rng, trial):
    """A random filter set-up with sheet (virtual agents), overstretch and moving-obstacle pair
    rows (the sampled pair rows of the default form), and a random state."""
    from formation.safety import ObstacleSet
    from formation.safety._pairs import PairSpec

    N = int(rng.integers(3, 12))
    M = int(rng.integers(0, 4))
    f = SafetyFilter(
        d_min=0.15,
        d_max=0.9,
        accel_max=rng.choice([0.5, 1.0]),
        virtual_agents_per_edge=int(rng.integers(0, 5)),
        sample_time=[0.01, 0.033][trial % 2],
    )
    f._setup(N)
    P = rng.uniform(-1.0, 1.0, (2, N))
    V = rng.normal(0.0, 0.3, (2, N))
    if trial % 4 == 1:
        V[:] = -0.0
    C = rng.uniform(-1.2, 1.2, (2, M))
    CV = rng.normal(0.0, 0.3, (2, M)) * (rng.random(M) < 0.7)
    acc = rng.uniform(0.0, 0.2, M) * (trial % 3 != 0)
    obs = ObstacleSet(C, CV, rng.uniform(0.1, 0.2, M), acc)
    spec = PairSpec.concat([b.spec(N, M) for b in f._pair_barriers])
    return f, spec, P, V, obs


def test_pair_rows_kernel_bit_equal_to_numpy(kern):
    """The sampled pair rows (robot–obstacle, virtual agent–obstacle, overstretch, with declared
    obstacle accelerations): every field of the rows bit for bit, cached and not."""
    from formation.safety._pairs import evaluate

    rng = np.random.default_rng(11)
    checked = 0
    for trial in range(80):
        f, spec, P, V, obs = _pair_case(rng, trial)
        args = (spec, P, V, f._brake, f._alpha, obs, True, f.sample_time, None, "T", f._obs_brake)
        for cache in (False, True):
            a = evaluate(*args, cache=cache)
            b = evaluate(*args, cache=cache, kernels=kern)
            for name in a.__dataclass_fields__:
                x, y = getattr(a, name), getattr(b, name)
                assert _same(x, y), (trial, name)
        checked += spec.a.size
    assert checked > 500


def test_pair_rows_kernel_raises_the_numpy_errors(kern):
    from formation.safety import ObstacleSet
    from formation.safety._pairs import evaluate

    rng = np.random.default_rng(5)
    f, spec, P, V, obs = _pair_case(rng, 2)
    assert obs.size
    # a robot at an obstacle's centre; an obstacle accelerating beyond the braking bound
    bad_p = P.copy()
    bad_p[:, 0] = obs.centers[:, 0]
    fast = ObstacleSet(obs.centers, obs.velocities, obs.radii, np.full(obs.size, 5.0))
    for P1, obs1 in ((bad_p, obs), (P, fast)):
        args = (spec, P1, V, f._brake, f._alpha, obs1, True, f.sample_time, None, "T", f._obs_brake)
        with pytest.raises(FormationError) as ea:
            evaluate(*args)
        with pytest.raises(FormationError) as eb:
            evaluate(*args, kernels=kern)
        assert str(ea.value) == str(eb.value)


def test_candidate_rows_kernel_equals_numpy(kern):
    """The rows that can bind in the box (``SafetyFilter._assemble``), with zeros of both signs,
    infinite and NaN entries: the same mask, and the same first non-finite row."""
    rng = np.random.default_rng(2)
    for trial in range(60):
        m = int(rng.integers(0, 40))
        ca, cb = rng.normal(0, 1, (2, m)), rng.normal(0, 1, (2, m)) * (rng.random(m) < 0.5)
        cb[:, rng.random(m) < 0.2] = -0.0
        aa, ab = rng.uniform(0.2, 1.0, m), rng.uniform(0.2, 1.0, m)
        rhs, hb = rng.normal(0, 1, m), rng.normal(0, 1, m)
        if m and trial % 3 == 1:
            rhs[rng.integers(m)] = [np.inf, -np.inf, np.nan][trial % 9 // 3]
        if m and trial % 5 == 2:
            hb[rng.integers(m)] = np.nan
        reach = (np.abs(ca[0]) + np.abs(ca[1])) * aa + (np.abs(cb[0]) + np.abs(cb[1])) * ab
        out = np.empty(m, bool)
        bad = kern.candidates(ca, cb, aa, ab, rhs, hb, out)
        assert np.array_equal(out, reach > rhs), trial
        flags = np.flatnonzero(~np.isfinite(rhs) | np.isnan(hb))
        assert bad == (flags[0] if flags.size else -1), trial


def _solve_rows_case(rng, trial):
    """Stacked rows ``C`` (4, m) with the awkward values (zeros of both signs, single-robot rows
    with a zero or -0.0 second block, huge and tiny magnitudes, NaN and inf), their columns and
    an input."""
    N = int(rng.integers(1, 12))
    m = int(rng.integers(0, 60))
    a = rng.integers(0, N, m)
    b = np.where(rng.random(m) < 0.4, a, rng.integers(0, N, m))
    pool = np.array([0.0, -0.0, 1.0, -1.0, 1e-300, -1e-300, 1e300, 3.5, -2.25, 1e-17])
    C = np.where(rng.random((4, m)) < 0.4, rng.choice(pool, (4, m)), rng.normal(size=(4, m)))
    zero = (b == a) & (rng.random(m) < 0.8)
    C[2:, zero] = rng.choice([0.0, -0.0], (2, int(zero.sum())))
    if m and trial % 4 == 3:
        C[rng.integers(4), rng.integers(m)] = [np.nan, np.inf][trial % 8 // 4]
    x = np.where(rng.random(2 * N) < 0.2, rng.choice([0.0, -0.0], 2 * N), rng.normal(size=2 * N))
    return N, F._columns(a, b), C, x


def test_solve_path_kernels_bit_equal_to_numpy(kern):
    """``values`` (= ``stacked_values``), ``dense_rows`` (= ``_dense_all``, all rows or a
    selection) and ``reach`` (the row selection of ``SafetyFilter._reduced_qp``): the same
    arrays bit for bit, zeros' signs and NaN included."""
    rng = np.random.default_rng(31)
    with np.errstate(all="ignore"):  # the reference on 1e300 and inf entries
        for trial in range(200):
            _check_solve_path_case(kern, rng, trial)


def _check_solve_path_case(kern, rng, trial):
    N, cols, C, x = _solve_rows_case(rng, trial)
    m, n = C.shape[1], 2 * N
    out = np.empty(m)
    kern.values(C, cols, x, out)
    assert _same(out, stacked_values(C, cols, x)), trial
    pos = cols + np.arange(0, m * n, n)
    G = np.zeros((m, n))
    kern.dense_rows(C, cols, np.zeros(0, np.intp), True, G)
    assert _same(G, F._dense_all(n, pos, C)), trial
    sel = np.flatnonzero(rng.random(m) < 0.5)
    Gs = np.zeros((sel.size, n))
    kern.dense_rows(C, cols, sel, False, Gs)
    ref = F._dense_all(n, cols[:, sel] + np.arange(0, sel.size * n, n), C[:, sel])
    assert _same(Gs, ref), trial
    # a selected row is the same row of the whole matrix
    assert _same(Gs, G[sel]), trial
    rhs = np.where(rng.random(m) < 0.3, rng.uniform(1.0, 1e4, m), rng.normal(size=m))
    if m and trial % 5 == 1:
        rhs[rng.integers(m)] = [np.nan, np.inf, -np.inf][trial % 15 // 5]
    radius = float(rng.choice([0.0, 1e-3, 0.7, 12.0]))
    norm, room, far = np.empty(m), np.empty(m), np.empty(m, bool)
    nfar = kern.reach(C, cols, x, rhs, F._REDUCE_TOL, radius, norm, room, far)
    v0 = stacked_values(C, cols, x)
    ref_norm = np.sqrt(C[0] * C[0] + C[1] * C[1]) + np.sqrt(C[2] * C[2] + C[3] * C[3])
    ref_room = rhs - F._REDUCE_TOL * (1.0 + np.abs(rhs)) - v0
    assert _same(norm, ref_norm) and _same(room, ref_room), trial
    assert np.array_equal(far, ref_norm * radius < ref_room), trial
    assert nfar == int(far.sum()), trial


def test_solve_decision_kernels_bit_equal_to_numpy(kern):
    """``nominal`` (clip, in-box test, row values, all rows met), ``accept`` (the sub-QP answer's
    tolerances, its tests and its clip) and ``active`` (the active rows) against the numpy
    expressions of ``SafetyFilter.solve`` / ``_solve_rows``: inputs on the box faces, ±0,
    rows exactly at their bounds, NaN values."""
    rng = np.random.default_rng(32)
    with np.errstate(all="ignore"):
        for trial in range(300):
            N, cols, C, x = _solve_rows_case(rng, trial)
            m, n = C.shape[1], 2 * N
            lb, ub = -np.ones(n), np.ones(n)
            uf = np.where(rng.random(n) < 0.3, rng.choice([-1.0, 1.0, 0.0, -0.0], n), x)
            if trial % 3 == 0:
                uf = uf.clip(-1.0, 1.0)  # in the box (faces included)
            v = stacked_values(C, cols, uf)
            # bounds at, above and below the values (ties are the edge of every test)
            hc = np.where(rng.random(m) < 0.3, v, v + rng.choice([-1.0, 1.0, 1e-300], m))
            xc, lhs0 = np.empty(n), np.full(m, 7.0)
            code = kern.nominal(uf, lb, ub, C, cols, hc, xc, lhs0)
            ref_xc = uf.clip(lb, ub)
            inbox = bool((ref_xc == uf).all())
            assert _same(xc, ref_xc), trial
            if not inbox:
                assert code == 0, trial
                continue
            assert _same(lhs0, v), trial
            assert code == (2 if bool((v <= hc).all()) else 1), trial
            # a sub-QP answer near the box and the rows
            xs = uf + rng.choice([0.0, 1e-7, -2e-6, 0.3], n)
            lhs = stacked_values(C, cols, xs)
            lbt, ubt = lb - 1e-6, ub + 1e-6
            tol, xcl = np.empty(m), np.empty(n)
            ok = kern.accept(lhs, hc, xs, lbt, ubt, lb, ub, tol, xcl)
            ref_tol = F._FEAS_TOL * (1.0 + np.abs(hc))
            bad = (lhs - hc > ref_tol).any() or (xs < lbt).any() or (xs > ubt).any()
            assert _same(tol, ref_tol) and _same(xcl, xs.clip(lb, ub)), trial
            assert ok == (0 if bad else 1), trial
            for reuse in (False, True):
                mask = np.empty(m, bool)
                kern.active(C, cols, xs, hc, ref_tol if reuse else hc, reuse, mask)
                t = ref_tol if reuse else F._ACTIVE_TOL * (1.0 + np.abs(hc))
                assert np.array_equal(mask, hc - stacked_values(C, cols, xs) <= t), trial


CLOSED_LOOP = [
    # (kind, n, steps, integrator, noise)
    ("swap", 6, 200, "zoh", False),
    ("swap_static", 6, 200, "euler", True),
    ("random", 20, 80, "euler", False),
]


@pytest.mark.parametrize(("kind", "n", "steps", "integrator", "noise"), CLOSED_LOOP)
def test_closed_loop_numba_filter_equals_previous_implementation(
    kern, kind, n, steps, integrator, noise
):
    twins = []

    def make(**options):
        twins.append(T.Twin(kernels="numba", **options))
        return twins[-1]

    S.run(kind, n=n, steps=steps, integrator=integrator, noise=noise, make_filter=make)
    (twin,) = twins
    assert twin.new._kern is kern  # the compiled path was the one compared
    assert twin.calls == steps and twin.bit_equal == twin.calls, (twin.max_du, twin.max_dh)
    assert twin.statuses.get("optimal", 0) > 0, twin.statuses


@pytest.mark.slow
@pytest.mark.parametrize(
    ("kind", "n", "steps", "integ"), [("swap_static", 6, 800, "zoh"), ("random", 50, 100, "zoh")]
)
def test_closed_loop_numba_filter_long_runs(kern, kind, n, steps, integ):
    twins = []

    def make(**options):
        twins.append(T.Twin(kernels="numba", **options))
        return twins[-1]

    S.run(kind, n=n, steps=steps, integrator=integ, make_filter=make)
    assert twins[0].bit_equal == twins[0].calls == steps


def test_a_filter_using_the_kernels_copies_and_pickles(kern):
    import copy
    import pickle

    f = SafetyFilter(d_min=0.15, accel_max=1.0, kernels="numba")
    P0, goals = S.swap_start(6)
    U = S.nominal(P0, np.zeros_like(P0), goals)
    f.filter(P0, np.zeros_like(P0), U)
    for g in (copy.deepcopy(f), pickle.loads(pickle.dumps(f))):
        assert g._kern is kern
        a, b = g.filter(P0, np.zeros_like(P0), U), f.filter(P0, np.zeros_like(P0), U)
        assert a.u.tobytes() == b.u.tobytes()


def test_kernels_option_is_checked():
    with pytest.raises(RangeError, match="kernels must be one of 'auto', 'numba', 'numpy'"):
        SafetyFilter(kernels="cython")
    assert SafetyFilter().options["kernels"] == "auto"


def test_numpy_choice_uses_no_kernels():
    f = SafetyFilter(d_min=0.15, accel_max=1.0, kernels="numpy")
    P0, goals = S.swap_start(4)
    f.filter(P0, np.zeros_like(P0), S.nominal(P0, np.zeros_like(P0), goals))
    assert f._kern is None


def test_without_numba_numba_is_refused_and_auto_falls_back(monkeypatch):
    import formation.safety.filter as F

    monkeypatch.setattr(F, "_AUTO_KERNELS_AFTER", 0)  # "auto" asks for numba at the first call
    monkeypatch.setattr(_kernels, "_LOADED", None)
    monkeypatch.setitem(sys.modules, "numba", None)  # `import numba` raises ImportError
    with pytest.raises(_kernels.KernelsUnavailableError, match=r"kernels='numba' needs") as e:
        SafetyFilter(kernels="numba")
    assert isinstance(e.value, HarnessError) and isinstance(e.value, ImportError)
    P0, goals = S.swap_start(6)
    V0 = np.zeros_like(P0)
    U = S.nominal(P0, V0, goals)
    auto = SafetyFilter(d_min=0.15, accel_max=1.0)
    ref = SafetyFilter(d_min=0.15, accel_max=1.0, kernels="numpy")
    a, b = auto.filter(P0, V0, U), ref.filter(P0, V0, U)
    assert auto._kern is None and auto._kern_wait is None  # asked, fell back, not asking again
    assert a.u.tobytes() == b.u.tobytes() and a.status == b.status


def test_a_failed_compilation_is_named_or_falls_back(monkeypatch):
    """numba importable but unable to compile (another version, a platform problem): "numba"
    names it, "auto" warns once and keeps the numpy path."""

    def broken():
        raise RuntimeError("no code generation here")

    monkeypatch.setattr(_kernels, "_LOADED", None)
    monkeypatch.setattr(_kernels, "_FAILED", None)
    monkeypatch.setattr(_kernels, "load", broken)
    with pytest.raises(_kernels.KernelsUnavailableError, match="cannot compile"):
        _kernels.resolve("numba")
    with pytest.warns(RuntimeWarning, match="uses its numpy path"):
        assert _kernels.resolve("auto") is None
    assert _kernels.resolve("auto") is None  # no second attempt, no second warning


def test_auto_switches_to_the_kernels_after_its_calls_without_a_change(kern, monkeypatch):
    """``kernels="auto"`` in a process without the kernels loaded: numpy for the first calls,
    then numba; the closed loop stays bit for bit on the previous implementation's across the
    switch.  With the kernels loaded already, it uses them at the first call."""
    import formation.safety.filter as F

    monkeypatch.setattr(F, "_AUTO_KERNELS_AFTER", 40)
    monkeypatch.setattr(_kernels, "_LOADED", None)
    monkeypatch.setattr(_kernels, "load", lambda: kern)  # loading = the compiled namespace
    twins, seen = [], []

    class Watch(T.Twin):
        def filter(self, *a, **k):
            out = super().filter(*a, **k)
            seen.append(self.new.kernels_in_use)
            return out

    def make(**options):
        twins.append(Watch(**options))
        return twins[-1]

    S.run("swap_static", n=6, steps=120, make_filter=make)
    assert seen[:40] == ["numpy"] * 40 and seen[40:] == ["numba"] * 80
    assert twins[0].bit_equal == twins[0].calls == 120
    monkeypatch.setattr(_kernels, "_LOADED", kern)
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P0, goals = S.swap_start(6)
    f.filter(P0, np.zeros_like(P0), S.nominal(P0, np.zeros_like(P0), goals))
    assert f.kernels_in_use == "numba"


def test_prepare_kernels_loads_them_for_a_long_run_only(kern, monkeypatch):
    """``prepare_kernels(n)``: more than ``_AUTO_KERNELS_AFTER`` calls load the kernels, and a
    filter created then uses them from its first call; fewer leave the process as it is; without
    numba it answers False and the filter stays on the numpy path."""
    import formation.safety.filter as F
    from formation.safety import prepare_kernels

    loads = []

    def load():
        loads.append(1)
        return kern

    monkeypatch.setattr(_kernels, "_LOADED", None)
    monkeypatch.setattr(_kernels, "load", load)
    P0, goals = S.swap_start(6)
    V0 = np.zeros_like(P0)
    U0 = S.nominal(P0, V0, goals)
    assert prepare_kernels(F._AUTO_KERNELS_AFTER) is False and loads == []
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    f.filter(P0, V0, U0)
    assert f.kernels_in_use == "numpy"
    assert prepare_kernels(F._AUTO_KERNELS_AFTER + 1) is True and loads == [1]
    monkeypatch.setattr(_kernels, "_LOADED", kern)  # what load() leaves behind
    g = SafetyFilter(d_min=0.15, accel_max=1.0)
    g.filter(P0, V0, U0)
    assert g.kernels_in_use == "numba"
    assert prepare_kernels(10) is True  # loaded already: said so, nothing loaded again
    assert loads == [1]

    def no_numba():
        raise ImportError("No module named 'numba'")

    monkeypatch.setattr(_kernels, "_LOADED", None)
    monkeypatch.setattr(_kernels, "load", no_numba)
    assert prepare_kernels(10_000) is False
    h = SafetyFilter(d_min=0.15, accel_max=1.0)
    h.filter(P0, V0, U0)
    assert h.kernels_in_use == "numpy"


@pytest.mark.parametrize("bad", [-1, 2.5, True, "1000", None])
def test_prepare_kernels_refuses_a_bad_call_count(bad):
    from formation.safety import prepare_kernels

    with pytest.raises(RangeError, match="expected_calls must be an integer"):
        prepare_kernels(bad)


def test_numba_is_not_imported_with_the_package():
    code = (
        "import sys, formation, formation.safety\n"
        "from formation.safety import SafetyFilter, prepare_kernels\n"
        "SafetyFilter(d_min=0.15)\n"
        "prepare_kernels(1000)\n"  # a short run: nothing loaded
        "print('numba' in sys.modules)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
    )
    assert out.stdout.strip() == "False"


@pytest.mark.slow
@pytest.mark.parametrize("blocked", ["tree", "all"])
def test_kernels_compile_without_a_writable_cache_beside_them(tmp_path, blocked):
    """``__pycache__`` beside the module unusable (a file of that name): numba caches in the
    user-wide cache instead, silently; with that blocked too (``all``), the kernels compile in
    memory with one warning per kernel.  Either way they compute the numpy path's numbers."""
    root = Path(__file__).resolve().parents[3]
    pkg = tmp_path / "pkg" / "formation"
    (pkg / "safety").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "safety" / "__init__.py").write_text("")
    shutil.copy(root / "formation" / "errors.py", pkg / "errors.py")
    shutil.copy(root / "formation" / "safety" / "_kernels.py", pkg / "safety" / "_kernels.py")
    (pkg / "safety" / "__pycache__").write_text("a file, not a folder")
    home = tmp_path / "home"
    home.mkdir()
    if blocked == "all":
        (home / ".cache").write_text("a file, not a folder")
    code = textwrap.dedent(
        """
        import warnings
        import numpy as np
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            from formation.safety import _kernels
            k = _kernels.load()
        print(_kernels.__file__)
        print(sum("cannot cache" in str(x.message) for x in w))
        V = np.array([[0.3, -0.0], [0.4, 0.0]])
        out = np.empty((2, 2))
        k.backup_input(V, np.array([0.5, 0.5]), 0.01, out)
        print(out.tolist())
        """
    )
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_") and k != "PYTHONPATH"}
    env.update(HOME=str(home), XDG_CACHE_HOME=str(home / ".cache" / "x"))
    out = subprocess.run(
        [sys.executable, "-c", code],
        cwd=tmp_path / "pkg",
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    lines = out.stdout.strip().splitlines()
    assert lines[0] == str(pkg / "safety" / "_kernels.py")  # the copy, not the project's
    if blocked == "all":
        assert int(lines[1]) == len(_kernels._NAMES)
    else:
        assert int(lines[1]) == 0
        assert list((home / ".cache" / "x").rglob("*.nbi")), "nothing cached user-wide"
    V = np.array([[0.3, -0.0], [0.4, 0.0]])
    assert lines[2] == str(bk.backup_input(V, np.array([0.5, 0.5]), 0.01).tolist())
