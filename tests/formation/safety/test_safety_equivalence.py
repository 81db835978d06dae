"""The filter decides exactly as its previous implementation, step by step, on real trajectories.

``benchmarks/_baseline_safety`` is a frozen copy of the default path before the fused kernels
and the preallocated buffers (commit 614f3e6).  Each scenario is run closed-loop through
``_twin.Twin``: at every control cycle both filters get the same state and the same nominal
input, and ``u``, ``status``, ``fallback``, ``theta``, ``relaxed``, ``h``, the active rows, the
worst hard ``h``, the counters and the number of events must agree (``u`` and ``h`` to 1e-12;
the bit-equal share is asserted too).  Scenes: the issue's conflict scenarios of
``_scenarios.py`` (swap, static and moving obstacle, a pursuing obstacle, random goals in the
arena with N = 20 and 50, both integrators, measurement noise) and the benchmark's ring scene
(two obstacles, one crossing, overstretch, 4 virtual agents per edge) driven by the formation
controller.  Row-level tests compare the stopping-ball rows and exact check, and the
moving-obstacle frame's rows, exact check (stacked inputs, the cutting planes reusing its terms)
and backup, array by array with the frozen copy.
"""

from __future__ import annotations

import numpy as np
import pytest

from . import _scenarios as S
from . import _twin as T

CASES = [
    # (kind, n, steps, integrator, noise)
    ("swap", 6, 250, "zoh", False),
    ("swap", 6, 150, "euler", True),
    ("swap_static", 6, 250, "euler", False),
    ("swap_moving", 6, 200, "zoh", False),
    ("swap_chase", 6, 150, "zoh", False),
    ("random", 20, 120, "zoh", False),
]
SLOW_CASES = [
    ("swap", 6, 1500, "euler", False),
    ("swap_static", 6, 1500, "zoh", False),
    ("swap_static", 6, 600, "zoh", True),
    ("swap_moving", 6, 500, "euler", False),
    ("swap_moving", 50, 60, "zoh", False),
    ("swap_static", 50, 150, "euler", False),
    ("random", 20, 500, "euler", True),
    ("random", 50, 200, "euler", False),
    ("random", 50, 100, "zoh", True),
]


def _run_case(kind, n, steps, integrator, noise):
    twins = []

    def make(**options):
        twins.append(T.Twin(**options))
        return twins[-1]

    S.run(kind, n=n, steps=steps, integrator=integrator, noise=noise, make_filter=make)
    (twin,) = twins
    assert twin.calls == steps
    # decisions identical at every call (Twin raises otherwise); the numbers bit for bit too
    assert twin.bit_equal == twin.calls, (twin.bit_equal, twin.calls, twin.max_du, twin.max_dh)
    return twin


@pytest.mark.parametrize(("kind", "n", "steps", "integrator", "noise"), CASES)
def test_scenarios_match_previous_implementation(kind, n, steps, integrator, noise):
    twin = _run_case(kind, n, steps, integrator, noise)
    # the runs exercise the solver, not only the nominal shortcut
    assert twin.statuses.get("optimal", 0) > 0, twin.statuses


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "n", "steps", "integrator", "noise"), SLOW_CASES)
def test_scenarios_match_previous_implementation_long(kind, n, steps, integrator, noise):
    _run_case(kind, n, steps, integrator, noise)


def _ring_run(N, steps, integrator="zoh"):
    """The benchmark's ring scene, closed loop: the formation controller towards a shifted
    copy of the ring, the obstacles of the scene (the second one crossing at 0.3 m/s)."""
    from benchmarks.bench_safety import _scene
    from formation import FormationController, Gains
    from formation.safety import Obstacle

    P, V, _U, obstacles, options = _scene(N)
    ctrl = FormationController(P + np.array([[0.8], [0.1]]), Gains.paper_simulation())
    twin = T.Twin(**options)
    dt = 0.01
    c2 = np.array(obstacles[1].center, dtype=float)
    for k in range(steps):
        obs = [obstacles[0], Obstacle(c2 + k * dt * np.array([0.0, 0.3]), (0.0, 0.3), 0.16)]
        u = twin.filter(P, V, ctrl(P, V), obs).u
        if integrator == "zoh":
            P, V = P + V * dt + 0.5 * u * dt * dt, V + u * dt
        else:
            V = V + u * dt
            P = P + V * dt
    assert twin.bit_equal == twin.calls
    return twin


def test_ring_scene_matches_previous_implementation():
    twin = _ring_run(6, 150)
    assert twin.statuses.get("optimal", 0) > 0, twin.statuses


@pytest.mark.slow
def test_ring_scene_n50_matches_previous_implementation():
    _ring_run(50, 40, "euler")


def test_twin_detects_a_changed_decision(monkeypatch):
    """The comparison can fail: a filter whose exact check tolerance is changed (so θ moves)
    is caught."""
    import formation.safety.filter as F

    monkeypatch.setattr(F, "_ACCEPT_THETA", 0.999)
    monkeypatch.setattr(F, "_CHECK_TOL", -1e-4)
    with pytest.raises(T.Mismatch):
        S.run("swap_static", n=6, steps=250, make_filter=T.Twin)


def _random_rows_case(rng, trial):
    from formation.safety.arena import _NORMALS

    N = int(rng.integers(2, 25))
    M = int(rng.integers(0, 3))
    P = rng.uniform(-1.5, 1.5, (2, N))
    V = rng.normal(0.0, 0.3, (2, N)) * (rng.random() < 0.8)  # sometimes all at rest
    beta, dt = np.full(N, 0.5), 0.01
    i, j = np.triu_indices(N, 1)
    if trial % 5 == 0:
        i, j = i[:0], j[:0]
    C = rng.uniform(-1.0, 1.0, (2, M))
    walls = None
    if trial % 2:
        w = np.tile(np.arange(4), N)
        off = np.array([1.6, 1.6, 1.0, 1.0]) - 0.055
        walls = (np.repeat(np.arange(N), 4), w, _NORMALS[:, w], off[w])
    cs = [(0.5,), (1.0,), (0.5, 1.0)][trial % 3]
    return P, V, beta, dt, (i, j), C, np.full(M, 0.245), np.arange(M), walls, cs


def test_row_kernels_bit_equal_to_previous_implementation():
    """``backup_rows`` (every array, the sign of zeros included, with and without the values
    handed over by the exact check) and ``ExactCheck`` (targets; margins of one input, of a
    stack, in and outside the box, with and without the box) equal the frozen copy's."""
    from benchmarks._baseline_safety import backup as old
    from formation.safety import backup as new

    rng = np.random.default_rng(7)
    for trial in range(120):
        P, V, beta, dt, pairs, C, od, oi, walls, cs = _random_rows_case(rng, trial)
        N = P.shape[1]
        U0 = None if trial % 4 == 0 else rng.uniform(-1.0, 1.0, (2, N))
        args = (P, V, beta, dt, 3.0, pairs, 0.15, C, od)
        alpha = np.ones(N) if trial % 2 else None
        ea, eb = (
            old.ExactCheck(*args, walls, cs, alpha=alpha),
            new.ExactCheck(*args, walls, cs, alpha=alpha),
        )
        assert np.array_equal(ea.target, eb.target)
        for U in (
            rng.uniform(-1, 1, (2, N)),
            rng.uniform(-1, 1, (7, 2, N)),
            3 * rng.uniform(-1, 1, (2, N)),
        ):
            assert np.array_equal(ea.margin(U), eb.margin(U))
        ra = old.backup_rows(*args, oi, walls, cs, U0=U0)
        for kw in ({}, {"Ub": new.backup_input(V, beta, dt), "h_rest": eb.h_rest}):
            rb = new.backup_rows(*args, oi, walls, cs, U0=U0, **kw)
            for key, a in ra.items():
                b = rb[key]
                assert a.dtype == b.dtype and np.array_equal(a, b), (trial, key)
                if a.dtype.kind == "f":
                    assert np.array_equal(np.signbit(a), np.signbit(b)), (trial, key)


def _same_rows(ra, rb, where):
    assert set(ra) <= set(rb), where
    for key, a in ra.items():
        b = rb[key]
        assert a.dtype == b.dtype and np.array_equal(a, b), (where, key)
        if a.dtype.kind == "f":
            assert np.array_equal(np.signbit(a), np.signbit(b)), (where, key)


def test_frame_kernels_bit_equal_to_previous_implementation():
    """The moving-obstacle frame (``formation.safety.moving``): the rows (every array, the
    sign of zeros included; at the backup, at a given linearization point, as cutting planes,
    and as cutting planes right after the exact check evaluated the same input, whose terms
    they reuse), the exact check's targets, its margins of one input and of a stack (against
    one call per input of the frozen copy), the per-gain next values and the backup equal the
    frozen copy's."""
    from benchmarks._baseline_safety import moving as old
    from formation.safety import moving as new

    rng = np.random.default_rng(11)
    for trial in range(150):
        args = S.frame_case(rng, trial)
        P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, _index, cs = args
        N = P.shape[1]
        U0 = rng.uniform(-1.0, 1.0, (2, N))
        for kw in ({}, {"U0": U0}, {"U0": U0, "cut": True}):
            _same_rows(old.frame_rows(*args, **kw), new.frame_rows(*args, **kw), (trial, kw))
        st = new.FrameState(*args)
        assert np.array_equal(st.Ub, old.frame_backup(P, V, c, v_o, beta, a_o, dt))
        ca = old.FrameCheck(P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, cs)
        cb = new.FrameCheck(P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, cs, state=st)
        assert np.array_equal(ca.target, cb.target)
        assert np.array_equal(ca.h_pair, cb.h_pair) and np.array_equal(ca.h_obs, cb.h_obs)
        scale = 1.0 + 2.0 * (trial % 2)  # in and outside the box
        Us = scale * rng.uniform(-1.0, 1.0, (7, 2, N))
        stacked = cb.margin(Us)
        assert stacked.shape == (7,)
        for k, U in enumerate(Us):
            m = ca.margin(U)
            assert cb.margin(U) == m == stacked[k], (trial, k)
            for gain_c in cs:
                for x, y in zip(ca.next_h(U, gain_c), cb.next_h(U, gain_c)):
                    assert np.array_equal(x, y) and np.array_equal(np.signbit(x), np.signbit(y))
            # the filter's order: check U, then cut at U (the terms of the check reused)
            cb.margin(U)
            rows = st.rows(U, cut=True)
            _same_rows(old.frame_rows(*args, U0=U, cut=True), rows, (trial, k, "memo"))


def test_frame_cut_rows_do_not_reuse_a_changed_input():
    """The cutting planes reuse the exact check's terms only for the very input it evaluated:
    an input changed in place after the check gets rows of its own (the frozen copy's)."""
    from benchmarks._baseline_safety import moving as old
    from formation.safety import moving as new

    rng = np.random.default_rng(5)
    args = S.frame_case(rng, 1)
    P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, _index, cs = args
    st = new.FrameState(*args)
    check = new.FrameCheck(P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, cs, state=st)
    U = rng.uniform(-1.0, 1.0, (2, P.shape[1]))
    check.margin(U)
    before = st.rows(U, cut=True)
    U[:, 0] += 0.25
    after = st.rows(U, cut=True)
    _same_rows(old.frame_rows(*args, U0=U, cut=True), after, "changed input")
    assert not np.array_equal(before["rhs"], after["rhs"])


def test_frame_margin_counts_nan_as_failed_per_input():
    """A NaN in one input of a stack fails that input alone (-inf), as one call per input
    does; the single-input margin is -inf too."""
    from formation.safety import moving as new

    rng = np.random.default_rng(2)
    args = S.frame_case(rng, 2)
    P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, _index, cs = args
    check = new.FrameCheck(P, V, beta, dt, gain, pairs, d_min, c, v_o, a_o, D, cs)
    Us = rng.uniform(-0.5, 0.5, (3, 2, P.shape[1]))
    Us[1, 0, 0] = np.nan
    m = check.margin(Us)
    assert m[1] == -np.inf and np.isfinite(m[[0, 2]]).all()
    assert check.margin(Us[1]) == -np.inf
    assert m[0] == check.margin(Us[0]) and m[2] == check.margin(Us[2])
