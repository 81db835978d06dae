"""Every barrier's h and ḣ against an independent formula and finite differences (§A.2–A.5)."""

from __future__ import annotations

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
    """Reference §A.2/§A.3 barrier for one pair, written out with scalars."""
    d = float(np.hypot(*p))
    vperp = float(p @ v) / d
    return 2 * A * ((D - d) if stretch else (d - D)) - vperp**2


def _ref_values(kind, P, V, obs):
    """Independent barrier values in each barrier's row order (loops over pairs)."""
    out = []
    if kind == "collision":
        for i in range(N):
            for j in range(i + 1, N):
                out.append(_braking(P[:, i] - P[:, j], V[:, i] - V[:, j], ALPHA[i] + ALPHA[j], 0.3))
    elif kind == "obstacle":
        for i in range(N):
            for m in range(obs.size):
                D = obs.radii[m] + 0.055 + 0.03
                out.append(
                    _braking(
                        P[:, i] - obs.centers[:, m], V[:, i] - obs.velocities[:, m], ALPHA[i], D
                    )
                )
    elif kind == "sheet":
        for a, b in EDGES:
            for nu in (0.25, 0.5, 0.75):
                for m in range(obs.size):
                    p = (1 - nu) * P[:, a] + nu * P[:, b] - obs.centers[:, m]
                    v = (1 - nu) * V[:, a] + nu * V[:, b] - obs.velocities[:, m]
                    A = (1 - nu) * ALPHA[a] + nu * ALPHA[b]
                    out.append(_braking(p, v, A, obs.radii[m] + 0.03))
    elif kind == "overstretch":
        for (i, j), dmax in zip(LINKS, D_MAX):
            out.append(
                _braking(P[:, i] - P[:, j], V[:, i] - V[:, j], ALPHA[i] + ALPHA[j], dmax, True)
            )
    elif kind == "arena":
        x0, x1, y0, y1 = -2.0, 2.5, -1.5, 1.8
        for i in range(N):
            x, y = P[:, i]
            vx, vy = V[:, i]
            for dist, rate in ((x - x0, vx), (x1 - x, -vx), (y - y0, vy), (y1 - y, -vy)):
                out.append(2 * ALPHA[i] * (dist - 0.05) - rate**2)
    elif kind == "velocity":
        vf = 0.2 * np.cos(np.pi / 8)
        for i in range(N):
            for m in range(8):
                n = np.array([np.cos(m * np.pi / 4), np.sin(m * np.pi / 4)])
                out.append(vf - n @ V[:, i])
    return np.array(out)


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
        return ArenaBarrier((-2.0, 2.5, -1.5, 1.8), 0.05, 3.0, sample_time=dt)
    return VelocityLimitBarrier(0.2, 10.0)


KINDS = ["collision", "obstacle", "sheet", "overstretch", "arena", "velocity"]
GAIN = {"collision": 3.0, "obstacle": 3.0, "sheet": 3.0, "overstretch": 1.0, "arena": 3.0}
GAIN["velocity"] = 10.0


def _advance(P, V, U, obs, t):
    """Zero-order-hold state after t seconds (obstacles at constant velocity)."""
    moved = obstacle_set(
        [
            (c + w * t, w, r)
            for c, w, r in zip(obs.centers.T, obs.velocities.T, obs.radii, strict=True)
        ]
    )
    return P + V * t + 0.5 * U * t * t, V + U * t, moved


@pytest.mark.parametrize("kind", KINDS)
@given(seed=st.integers(0, 2**31 - 1))
def test_safety_h_matches_reference_and_hdot_matches_finite_difference(kind, seed):
    P, V, U, obs = _state(seed)
    barrier = _make(kind)
    h, hdot = barrier.evaluate(P, V, U, ALPHA, obs)
    np.testing.assert_allclose(h, _ref_values(kind, P, V, obs), rtol=1e-12, atol=1e-12)
    eps = 1e-5
    hp = _ref_values(kind, *_advance(P, V, U, obs, eps))
    hm = _ref_values(kind, *_advance(P, V, U, obs, -eps))
    fd = (hp - hm) / (2 * eps)
    np.testing.assert_allclose(hdot, fd, rtol=1e-6, atol=1e-7)


def _row_values(rows, U):
    """Left side of each row for input U, from the compact row data."""
    return (rows.coef * (rows.wa * U[:, rows.a] + rows.wb * U[:, rows.b])).sum(axis=0)


@pytest.mark.parametrize("kind", KINDS)
@given(seed=st.integers(0, 2**31 - 1))
def test_safety_exact_row_is_the_cbf_condition(kind, seed):
    """row·u - rhs = -scale·(ḣ + ε(h)), with ḣ from finite differences: the row is eq. (29)."""
    P, V, U, obs = _state(seed)
    rows = _make(kind).rows(P, V, ALPHA, obs)
    eps = 1e-5
    fd = (
        _ref_values(kind, *_advance(P, V, U, obs, eps))
        - _ref_values(kind, *_advance(P, V, U, obs, -eps))
    ) / (2 * eps)
    h = _ref_values(kind, P, V, obs)
    lhs = _row_values(rows, U) - rows.rhs
    np.testing.assert_allclose(lhs, -rows.scale * (fd + GAIN[kind] * h), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(rows.h, h, rtol=1e-12, atol=1e-12)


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
