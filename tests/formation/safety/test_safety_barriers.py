"""Every barrier's h and ḣ against an independent formula and finite differences (§A.2–A.5)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from formation.errors import NonFiniteError, RangeError, ShapeError
from formation.safety import (
    ArenaBarrier,
    ObstacleBarrier,
    OverstretchBarrier,
    RobotCollisionBarrier,
    SheetObstacleBarrier,
    VelocityLimitBarrier,
    obstacle_set,
)

N = 5
ALPHA = np.array([0.4, 0.5, 0.6, 0.7, 0.8])
EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [4, 0]])
LINKS = np.array([[0, 1], [1, 3], [2, 4]])
D_MAX = np.array([2.0, 2.5, 3.0])


def _state(seed: int):
    rng = np.random.default_rng(seed)
    P = rng.uniform(-1.0, 1.0, (2, N))
    V = rng.uniform(-0.5, 0.5, (2, N))
    U = rng.uniform(-1.0, 1.0, (2, N))
    obs = obstacle_set(
        [
            (rng.uniform(-2, 2, 2), rng.uniform(-0.3, 0.3, 2), 0.16),
            (rng.uniform(-2, 2, 2), (0.0, 0.0), 0.3),
        ]
    )
    return P, V, U, obs


def _braking(p, v, A, D, stretch=False):
    """Reference §A.2/§A.3 barrier for one pair, written out with scalars.

    Complex-analytic (no ``abs``, ``hypot`` or ``float``) so that it can be differentiated by
    complex step: d = √(pᵀp) is the principal root, with Re(pᵀp) > 0.
    """
    d = np.sqrt(p[0] * p[0] + p[1] * p[1])
    vperp = (p[0] * v[0] + p[1] * v[1]) / d
    return 2 * A * ((D - d) if stretch else (d - D)) - vperp**2


def _n2(x):
    return math.hypot(x[0], x[1])


def _pairs(kind, P, V, U, obs, magnitudes=True):
    """Each row of a pair barrier, in the barrier's row order: ``(p, v, a, A, D, stretch, sP, sV,
    sA)`` with p, v, a the relative position, velocity and input, and sP, sV, sA the summed
    magnitudes of the terms they are formed from (for the round-off bound; zeros without
    ``magnitudes``, so that complex states pass through)."""
    n2 = _n2 if magnitudes else (lambda x: 0.0)
    out = []
    if kind == "collision":
        for i in range(N):
            for j in range(i + 1, N):
                s = (
                    n2(P[:, i]) + n2(P[:, j]),
                    n2(V[:, i]) + n2(V[:, j]),
                    n2(U[:, i]) + n2(U[:, j]),
                )
                rel = (P[:, i] - P[:, j], V[:, i] - V[:, j], U[:, i] - U[:, j])
                out.append((*rel, ALPHA[i] + ALPHA[j], 0.3, False, *s))
    elif kind == "obstacle":
        for i in range(N):
            for m in range(obs.size):
                c, w = obs.centers[:, m], obs.velocities[:, m]
                D = obs.radii[m] + 0.055 + 0.03
                s = (n2(P[:, i]) + n2(c), n2(V[:, i]) + n2(w), n2(U[:, i]))
                out.append((P[:, i] - c, V[:, i] - w, U[:, i], ALPHA[i], D, False, *s))
    elif kind == "sheet":
        for a, b in EDGES:
            for nu in (0.25, 0.5, 0.75):
                for m in range(obs.size):
                    c, w = obs.centers[:, m], obs.velocities[:, m]
                    p = (1 - nu) * P[:, a] + nu * P[:, b] - c
                    v = (1 - nu) * V[:, a] + nu * V[:, b] - w
                    u = (1 - nu) * U[:, a] + nu * U[:, b]
                    A = (1 - nu) * ALPHA[a] + nu * ALPHA[b]
                    s = (
                        n2(P[:, a]) + n2(P[:, b]) + n2(c),
                        n2(V[:, a]) + n2(V[:, b]) + n2(w),
                        n2(U[:, a]) + n2(U[:, b]),
                    )
                    out.append((p, v, u, A, obs.radii[m] + 0.03, False, *s))
    elif kind == "overstretch":
        for (i, j), dmax in zip(LINKS, D_MAX):
            s = (
                n2(P[:, i]) + n2(P[:, j]),
                n2(V[:, i]) + n2(V[:, j]),
                n2(U[:, i]) + n2(U[:, j]),
            )
            rel = (P[:, i] - P[:, j], V[:, i] - V[:, j], U[:, i] - U[:, j])
            out.append((*rel, ALPHA[i] + ALPHA[j], dmax, True, *s))
    return out


ARENA = (-2.0, 2.5, -1.5, 1.8)


def _walls(P, V, U):
    """``(distance, rate, input along the rate, α)`` per (robot, wall) in the barrier's order."""
    x0, x1, y0, y1 = ARENA
    out = []
    for i in range(N):
        x, y = P[:, i]
        vx, vy = V[:, i]
        ux, uy = U[:, i]
        for w in ((x - x0, vx, ux), (x1 - x, -vx, -ux), (y - y0, vy, uy), (y1 - y, -vy, -uy)):
            out.append((*w, ALPHA[i]))
    return out


def _ref_values(kind, P, V, obs):
    """Independent barrier values in each barrier's row order (loops over pairs)."""
    U = np.zeros_like(P)
    if kind in ("collision", "obstacle", "sheet", "overstretch"):
        rows = _pairs(kind, P, V, U, obs, magnitudes=False)
        return np.array([_braking(p, v, A, D, st) for p, v, _, A, D, st, *_ in rows])
    if kind == "arena":
        return np.array([2 * A * (dist - 0.05) - r**2 for dist, r, _, A in _walls(P, V, U)])
    vf = 0.2 * np.cos(np.pi / 8)
    out = []
    for i in range(N):
        for m in range(8):
            n = np.array([np.cos(m * np.pi / 4), np.sin(m * np.pi / 4)])
            out.append(vf - n @ V[:, i])
    return np.array(out)


#: Complex step [s]. The truncation error of Im h(t + iτ)/τ is τ²|h‴|/6 (below 1e-150 of ḣ
#: for any state drawn here) and nothing is subtracted, so the estimate is exact to round-off.
TAU = 1e-100
#: Round-off of a short formula relative to the magnitudes of its terms: every compared
#: quantity is computed in ≲ 20 dependent floating-point operations, each off by at most
#: u = 2⁻⁵³ of its operands; 64u leaves a factor of 3 over that.
ROUND = 64 * 2.0**-53


def _complex_step_hdot(kind, P, V, U, obs):
    """ḣ of the reference barrier along the zero-order hold, by complex step."""
    return _ref_values(kind, *_advance(P, V, U, obs, 1j * TAU)).imag / TAU


def _error_bounds(kind, P, V, U, obs):
    """Per-row bounds ``(tol_h, tol_hdot)`` on |implementation − reference| from round-off alone.

    A pair barrier (§A.2/§A.3) with relative position p (d = ‖p‖), velocity v and input a:

        h = ±2A(d − D) − v⊥²,   ḣ = ±2A v⊥ − (2 v⊥/d)(‖v‖² − v⊥² + pᵀa),   v⊥ = pᵀv/d.

    Evaluating either formula in floating point errs by at most ROUND times the magnitudes of
    its terms (|v⊥| ≤ ‖v‖): M_h = 2A(d + D) + ‖v‖², M_ḣ = 2A‖v‖ + 2‖v‖W/d, W = 2‖v‖² + d‖a‖.
    Forming p, v, a from the robots' and obstacles' states (differences, the virtual agents'
    convex combinations, in whatever order an implementation chooses) errs by ROUND times the
    operands' magnitudes sP, sV, sA, amplified at most by the partial derivatives

        |∂h/∂p| ≤ 2A + 4‖v‖²/d,  |∂h/∂v| ≤ 2‖v‖,
        |∂ḣ/∂p| ≤ 4A‖v‖/d + 6‖v‖W/d² + 2‖v‖(4‖v‖²/d + ‖a‖)/d,
        |∂ḣ/∂v| ≤ 2A + 2W/d + 8‖v‖²/d,  |∂ḣ/∂a| ≤ 2‖v‖.

    The complex-step reference obeys the same bound (its imaginary parts go through the same
    operations), so twice the bound limits their difference in every state, while a wrong
    formula is off by O(M_ḣ). Walls: h = 2A(δ − D) − r², ḣ = 2A r + 2 r uₙ; velocity faces:
    h = v_f − nᵀv, ḣ = −nᵀu (no division, so the magnitudes of the terms suffice).
    """
    if kind in ("collision", "obstacle", "sheet", "overstretch"):
        th, td = [], []
        for p, v, a, A, D, _, sP, sV, sA in _pairs(kind, P, V, U, obs):
            d, vn, an = _n2(p), _n2(v), _n2(a)
            W = 2 * vn * vn + d * an
            m_h = 2 * A * (d + D) + vn * vn + (2 * A + 4 * vn * vn / d) * sP + 2 * vn * sV
            gp = 4 * A * vn / d + 6 * vn * W / d**2 + 2 * vn * (4 * vn * vn / d + an) / d
            gv = 2 * A + 2 * W / d + 8 * vn * vn / d
            m_hd = 2 * A * vn + 2 * vn * W / d + gp * sP + gv * sV + 2 * vn * sA
            th.append(2 * ROUND * m_h)
            td.append(2 * ROUND * m_hd)
        return np.array(th), np.array(td)
    if kind == "arena":
        scale = max(abs(b) for b in ARENA)
        th, td = [], []
        for dist, r, un, A in _walls(P, V, U):
            th.append(2 * ROUND * (2 * A * (abs(dist) + 0.05 + 2 * scale) + r * r))
            td.append(2 * ROUND * (2 * A * abs(r) + 2 * abs(r * un)))
        return np.array(th), np.array(td)
    th = [2 * ROUND * (0.2 + np.abs(V[:, i]).sum()) for i in range(N) for _ in range(8)]
    td = [2 * ROUND * np.abs(U[:, i]).sum() for i in range(N) for _ in range(8)]
    return np.array(th), np.array(td)


def _make(kind, form="exact", dt=None):
    exact = form != "paper_eq29"
    if kind == "collision":
        return RobotCollisionBarrier(0.3, 3.0, exact, sample_time=dt)
    if kind == "obstacle":
        return ObstacleBarrier(0.055, 0.03, None, 3.0, exact, sample_time=dt)
    if kind == "sheet":
        return SheetObstacleBarrier(EDGES, 3, 0.03, None, 3.0, exact, sample_time=dt)
    if kind == "overstretch":
        return OverstretchBarrier(LINKS, D_MAX, 1.0, exact, sample_time=dt)
    if kind == "arena":
        return ArenaBarrier(ARENA, 0.05, 3.0, sample_time=dt)
    return VelocityLimitBarrier(0.2, 10.0)


KINDS = ["collision", "obstacle", "sheet", "overstretch", "arena", "velocity"]
GAIN = {"collision": 3.0, "obstacle": 3.0, "sheet": 3.0, "overstretch": 1.0, "arena": 3.0}
GAIN["velocity"] = 10.0


def _advance(P, V, U, obs, t):
    """Zero-order-hold state after t seconds (obstacles at constant velocity); t may be complex."""
    centers = obs.centers + obs.velocities * t
    moved = SimpleNamespace(
        centers=centers, velocities=obs.velocities, radii=obs.radii, size=obs.size
    )
    return P + V * t + 0.5 * U * t * t, V + U * t, moved


#: The two property tests below were run once over seeds 0–19,999 for every kind (a plain
#: loop): ``python tools/check_barrier_seeds.py --seeds 20000``; result in the first docstring.
SEED = st.integers(0, 2**31 - 1)


@pytest.mark.parametrize("kind", KINDS)
@given(seed=SEED)
# the two seeds at which the former central difference (step 1e-5, rtol 1e-6) failed on correct
# code: robots 0.013 m and 0.007 m apart, where its truncation error reached 4e-6
@example(seed=15382)
@example(seed=2315)
def test_safety_h_matches_reference_and_hdot_matches_finite_difference(kind, seed):
    """h against the reference and ḣ against its complex-step derivative along the zero-order
    hold, both within the round-off bound of :func:`_error_bounds` derived from the state.

    The complex step has no truncation error to speak of (τ = 1e-100) and no cancellation, so
    the bound is round-off only and holds in every state, however close two bodies come.
    Checked once over seeds 0–19,999 for all six kinds, this test and the next, with
    ``python tools/check_barrier_seeds.py --seeds 20000``: 0 failing seeds; the largest
    |error|/bound seen was 0.014 for h, 0.031 for ḣ and 0.014 for the row (the bound is a
    worst case, about 1e-14 of the terms' magnitudes). The former central difference failed
    at 18 of these seeds.
    """
    P, V, U, obs = _state(seed)
    barrier = _make(kind)
    h, hdot = barrier.evaluate(P, V, U, ALPHA, obs)
    tol_h, tol_hd = _error_bounds(kind, P, V, U, obs)
    ref = _ref_values(kind, P, V, obs)
    cs = _complex_step_hdot(kind, P, V, U, obs)
    assert h.shape == ref.shape == tol_h.shape and hdot.shape == cs.shape
    bad = np.abs(h - ref) > tol_h
    assert not bad.any(), (h[bad], ref[bad], tol_h[bad])
    bad = np.abs(hdot - cs) > tol_hd
    assert not bad.any(), (hdot[bad], cs[bad], tol_hd[bad])


def _row_values(rows, U):
    """Left side of each row for input U, from the compact row data."""
    return (rows.coef * (rows.wa * U[:, rows.a] + rows.wb * U[:, rows.b])).sum(axis=0)


@pytest.mark.parametrize("kind", KINDS)
@given(seed=SEED)
@example(seed=15382)
@example(seed=2315)
def test_safety_exact_row_is_the_cbf_condition(kind, seed):
    """row·u - rhs = -scale·(ḣ + ε(h)), with ḣ by complex step: the row is eq. (29).

    Tolerance: scale·(bound on ḣ + gain·bound on h) for the two sides' inputs, plus the
    round-off of the row's own terms, which are at most ``2·scale·(M_ḣ + gain·M_h)`` (see
    :func:`_error_bounds`; the bounds there are ``2·ROUND`` times those magnitudes).
    """
    P, V, U, obs = _state(seed)
    rows = _make(kind).rows(P, V, ALPHA, obs)
    cs = _complex_step_hdot(kind, P, V, U, obs)
    h = _ref_values(kind, P, V, obs)
    tol_h, tol_hd = _error_bounds(kind, P, V, U, obs)
    lhs = _row_values(rows, U) - rows.rhs
    want = -rows.scale * (cs + GAIN[kind] * h)
    tol = 2 * rows.scale * (tol_hd + GAIN[kind] * tol_h)
    bad = np.abs(lhs - want) > tol
    assert not bad.any(), (lhs[bad], want[bad], tol[bad])
    bad = np.abs(rows.h - h) > tol_h
    assert not bad.any(), (rows.h[bad], h[bad], tol_h[bad])


@pytest.mark.parametrize("kind", ["collision", "obstacle", "overstretch"])
@given(seed=st.integers(0, 2**31 - 1))
def test_safety_paper_form_drops_exactly_the_tangential_term(kind, seed):
    P, V, _, obs = _state(seed)
    exact = _make(kind, "exact").rows(P, V, ALPHA, obs)
    paper = _make(kind, "paper_eq29").rows(P, V, ALPHA, obs)
    # the tangential term v⊥(‖Ṗ‖² - v⊥²) per pair, computed independently
    if kind == "collision":
        pairs = [(P[:, i] - P[:, j], V[:, i] - V[:, j]) for i in range(N) for j in range(i + 1, N)]
    elif kind == "overstretch":
        pairs = [(P[:, i] - P[:, j], V[:, i] - V[:, j]) for i, j in LINKS]
    else:
        pairs = [
            (P[:, i] - obs.centers[:, m], V[:, i] - obs.velocities[:, m])
            for i in range(N)
            for m in range(obs.size)
        ]
    term = []
    for p, v in pairs:
        vp = p @ v / np.linalg.norm(p)
        term.append(vp * (v @ v - vp**2))
    np.testing.assert_allclose(paper.rhs - exact.rhs, term, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(paper.coef, exact.coef)


def test_safety_paper_form_equals_exact_for_radial_motion():
    P = np.array([[0.0, 1.0], [0.0, 0.0]])
    V = np.array([[0.3, -0.2], [0.0, 0.0]])  # along the line joining the robots
    alpha = np.array([1.0, 1.0])
    exact = RobotCollisionBarrier(0.2, 3.0, True).rows(P, V, alpha, obstacle_set())
    paper = RobotCollisionBarrier(0.2, 3.0, False).rows(P, V, alpha, obstacle_set())
    np.testing.assert_allclose(exact.rhs, paper.rhs, rtol=0, atol=1e-15)
    # known answer: d = 1, v⊥ = -0.5, A = 2, h = 2·2·(1 - 0.2) - 0.25 = 2.95
    np.testing.assert_allclose(exact.h, [2.95])
    # rhs = A Pᵀ Ṗ + (d/2)·3h = 2·(-0.5) + 0.5·3·2.95
    np.testing.assert_allclose(exact.rhs, [-1.0 + 1.5 * 2.95])
    # coefficient v⊥ P_01 with P_01 = p_0 - p_1 = (-1, 0)
    np.testing.assert_allclose(exact.coef[:, 0], [0.5, 0.0])


def test_safety_squared_barrier_row_vanishes_at_rest():
    P = np.array([[0.0, 0.5], [0.0, 0.0]])
    rows = RobotCollisionBarrier(0.2).rows(P, np.zeros((2, 2)), np.ones(2), obstacle_set())
    np.testing.assert_array_equal(rows.coef, 0.0)
    assert rows.rhs[0] == pytest.approx(0.25 * 3.0 * 2 * 2 * 0.3)


# ---------------------------------------------------------------- sampled-data (ZOH) rows


def _wall_h(x, v, A, margin):
    return 2 * A * (x - margin) - v**2


@given(
    x=st.floats(0.06, 1.0),
    v=st.floats(-0.6, 0.6),
    dt=st.sampled_from([0.01, 0.02, 0.033]),
)
def test_safety_sampled_wall_rows_are_exact_zoh_condition(x, v, dt):
    """At either end of the sampled interval the next-step barrier is exactly (1 - k dt) h."""
    A, k, margin, x_max = 0.5, 3.0, 0.05, 1.2
    P = np.array([[x_max - x], [0.0]])  # distance x to the wall x <= x_max
    V = np.array([[-v], [0.0]])  # distance rate v
    bar = ArenaBarrier((-10.0, x_max, -10.0, 10.0), margin, k, sample_time=dt)
    rows = bar.rows(P, V, np.array([A]), obstacle_set())
    h0 = _wall_h(x, v, A, margin)
    assume(h0 >= 0)
    # wall 1 (x <= x_max) has normal (1, 0): rows 1 (lower bound) and 5 (upper bound)
    for r in (1, 5):
        ux = rows.rhs[r] / rows.coef[0, r]  # the row at equality
        U = np.array([[ux], [0.0]])
        P1 = P + V * dt + 0.5 * U * dt * dt
        V1 = V + U * dt
        h1 = _wall_h(x_max - P1[0, 0], -V1[0, 0], A, margin)
        assert h1 == pytest.approx((1 - k * dt) * h0, rel=1e-9, abs=1e-12)


@given(seed=st.integers(0, 2**31 - 1))
def test_safety_sampled_rows_tend_to_continuous_condition(seed):
    """For approaching pairs, the sampled lower bound tends to the continuous row as dt → 0."""
    P, V, _, obs = _state(seed)
    cont = _make("collision").rows(P, V, ALPHA, obs)
    fine = _make("collision", dt=1e-8).rows(P, V, ALPHA, obs)
    k = cont.size
    d = np.linalg.norm(P[:, cont.a] - P[:, cont.b], axis=0)
    vperp = np.einsum("ik,ik->k", P[:, cont.a] - P[:, cont.b], V[:, cont.a] - V[:, cont.b]) / d
    approach = (vperp < -0.05) & (cont.h > 1e-3)
    assume(approach.any())
    # continuous row v⊥ d (nᵀU) ≤ rhs with v⊥ < 0 is the lower bound -nᵀU ≤ -rhs/(v⊥ d)
    bound_cont = -cont.rhs / (vperp * d)
    bound_fine = fine.rhs[:k]
    np.testing.assert_allclose(bound_fine[approach], bound_cont[approach], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("kind", ["collision", "obstacle", "sheet", "overstretch", "arena"])
@given(seed=st.integers(0, 2**31 - 1), dt=st.sampled_from([0.01, 0.033]))
# a fast receding pair (v⊥ ≈ 0.42 m/s at d ≈ 0.03 m): the rate error d⁗ dt³/6 enters h via w²
@pytest.mark.slow
@example(seed=12916218, dt=0.033)
@example(seed=2510, dt=0.01)
def test_safety_sampled_rows_guarantee_the_zoh_decrease(kind, seed, dt):
    """Any box input meeting a pair's two sampled rows gives h(t+dt) ≥ (1 - k dt) h(t) under the
    exact zero-order hold (h recomputed from the integrated state)."""
    P, V, _, obs = _state(seed)
    rng = np.random.default_rng(seed + 1)
    rows = _make(kind, dt=dt).rows(P, V, ALPHA, obs, box=ALPHA)
    k = rows.size // 2
    h0 = _ref_values(kind, P, V, obs)
    lhs_tol = 0.0
    hits = 0
    for _ in range(20):
        U = rng.uniform(-1.0, 1.0, (2, N)) * ALPHA
        ok = _row_values(rows, U) <= rows.rhs + lhs_tol
        meets = ok[:k] & ok[k:] & (h0 >= 0)
        h1 = _ref_values(kind, *_advance(P, V, U, obs, dt))
        bad = meets & (h1 < (1 - GAIN[kind] * dt) * h0 - 1e-9)
        assert not bad.any(), (h1[bad], ((1 - GAIN[kind] * dt) * h0)[bad])
        hits += int(meets.sum())
    assume(hits > 0)


@pytest.mark.parametrize(
    ("make", "error", "match"),
    [
        (lambda: RobotCollisionBarrier("0.3"), RangeError, r"RobotCollisionBarrier d_min must be"),
        (lambda: RobotCollisionBarrier(0.3, -3.0), RangeError, r"gain must be > 0.0, got -3.0"),
        (lambda: RobotCollisionBarrier(0.3, sensing_from=1), RangeError, r"sensing_from must"),
        (
            lambda: OverstretchBarrier(LINKS, [1.0, 2.0]),
            ShapeError,
            r"d_max must be a scalar or have one entry per link \(3\), got shape \(2,\)",
        ),
        (lambda: OverstretchBarrier([[0, 1, 2]], 1.0), ShapeError, r"links must be an \(L, 2\)"),
        (lambda: OverstretchBarrier([[0.0, 1.0]], 1.0), ShapeError, r"dtype float64"),
        (lambda: OverstretchBarrier(LINKS, [1.0, -2.0, 3.0]), RangeError, r"d_max must be > 0"),
        (lambda: OverstretchBarrier(LINKS, np.nan), NonFiniteError, r"d_max must be finite"),
        (lambda: ObstacleBarrier(margin=-0.1), RangeError, r"ObstacleBarrier margin must be >= 0"),
        (lambda: ObstacleBarrier(sample_time=0.0), RangeError, r"sample_time must be > 0.0"),
        (lambda: SheetObstacleBarrier(EDGES, 0), RangeError, r"per_edge must be an integer"),
        (lambda: SheetObstacleBarrier([0, 1], 2), ShapeError, r"edges must be an \(E, 2\)"),
        (lambda: ArenaBarrier((1.0, 0.0, -1.0, 1.0)), RangeError, r"x_min < x_max"),
        (lambda: ArenaBarrier((1.0, 0.0)), ShapeError, r"bounds must have shape \(4\)"),
        (lambda: VelocityLimitBarrier(0.0), RangeError, r"v_max must be > 0.0, got 0.0"),
    ],
)
def test_safety_barrier_construction_errors_are_named(make, error, match):
    with pytest.raises(error, match=match):
        make()
