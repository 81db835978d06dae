"""formation.variables: known-answer fixtures, the identities of [4], finite-difference rates."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import formation
from formation.errors import FormationError, NonFiniteError, ShapeError
from formation.variables import DesiredShape, wrap_angle

S = np.array([[0.0, -1.0], [1.0, 0.0]])


def rot(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def hexagon():
    """Regular hexagon of radius 1 centred at (5, -3): P_db P_dbᵀ = 3 I, c_s = 6."""
    ang = np.arange(6) * math.pi / 3
    return np.vstack([np.cos(ang), np.sin(ang)]) + np.array([[5.0], [-3.0]])


HEX_DB = hexagon() - np.array([[5.0], [-3.0]])


def test_hexagon_similarity_at_rest():
    s0, th0, g0 = 2.0, 0.5, np.array([1.0, -2.0])
    P = s0 * rot(th0) @ HEX_DB + g0[:, None]
    fv = formation.variables(P, np.zeros((2, 6)), hexagon())
    assert fv.g == pytest.approx(g0)
    assert fv.c_s == pytest.approx(6.0)
    assert fv.h1 == pytest.approx(2 * math.cos(0.5))
    assert fv.h2 == pytest.approx(2 * math.sin(0.5))
    assert fv.s == pytest.approx(2.0)
    assert fv.theta == pytest.approx(0.5)
    assert fv.gamma == pytest.approx(0.0, abs=1e-24)
    np.testing.assert_allclose(fv.H, s0 * rot(th0), atol=1e-15)
    np.testing.assert_allclose(fv.G, s0 * rot(th0), atol=1e-15)
    np.testing.assert_allclose(fv.E_GH, 0.0, atol=1e-14)
    np.testing.assert_allclose(fv.P_db, HEX_DB, atol=1e-15)
    for rate in (fv.s_dot, fv.theta_dot, fv.gamma_dot, fv.h1_dot, fv.h2_dot):
        assert rate == 0.0
    assert fv.N == 6


def test_hexagon_affine_deformation_known_answers():
    # P_b = A P_db: G = A, h1 = tr(A)/2, h2 = (A21 - A12)/2, γ = 3/2 ‖A - H‖_F² (P_db P_dbᵀ = 3 I)
    A = np.array([[1.5, 0.4], [-0.2, 0.7]])
    P = A @ HEX_DB + np.array([[0.3], [0.1]])
    fv = formation.variables(P, np.zeros((2, 6)), hexagon())
    h1, h2 = (1.5 + 0.7) / 2, (-0.2 - 0.4) / 2
    assert fv.h1 == pytest.approx(h1)
    assert fv.h2 == pytest.approx(h2)
    assert fv.s == pytest.approx(math.hypot(h1, h2))
    assert fv.theta == pytest.approx(math.atan2(h2, h1))
    np.testing.assert_allclose(fv.G, A, atol=1e-14)
    H = np.array([[h1, -h2], [h2, h1]])
    assert fv.gamma == pytest.approx(1.5 * np.sum((A - H) ** 2))
    np.testing.assert_allclose(fv.E_GH, (A - H) @ HEX_DB, atol=1e-14)


def test_known_rates_pure_rotation_and_pure_scaling():
    P = 1.3 * rot(-0.4) @ HEX_DB + np.array([[2.0], [1.0]])
    P_b = P - P.mean(axis=1, keepdims=True)
    omega, sigma, gdot = 0.7, -0.25, np.array([0.1, -0.3])
    fv = formation.variables(P, omega * S @ P_b + gdot[:, None], hexagon())
    assert fv.theta_dot == pytest.approx(omega)
    assert fv.s_dot == pytest.approx(0.0, abs=1e-15)
    assert fv.g_dot == pytest.approx(gdot)
    fv = formation.variables(P, sigma * P_b, hexagon())
    assert fv.s_dot == pytest.approx(sigma * 1.3)
    assert fv.theta_dot == pytest.approx(0.0, abs=1e-15)


def test_wrap_angle_half_open_interval():
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(0.0) == 0.0
    assert wrap_angle(-2 * math.pi + 0.2) == pytest.approx(0.2)
    assert wrap_angle(3 * math.pi - 0.1) == pytest.approx(math.pi - 0.1)
    assert wrap_angle(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)


def random_shape(rng, N):
    return rng.normal(size=(2, N)) * rng.uniform(0.3, 3.0)


@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_identities_of_reference_4(N, seed):
    # method-notes §B: the trace identities and the Pythagoras split.
    rng = np.random.default_rng(seed)
    P_d = random_shape(rng, N)
    shape = DesiredShape(P_d)
    assume(shape.cond < 1e6)
    P = rng.normal(size=(2, N))
    fv = formation.variables(P, rng.normal(size=(2, N)), shape)
    assume(fv.s > 1e-3)
    P_b, P_db, c_s = fv.P_b, fv.P_db, fv.c_s
    tr = np.trace
    assert tr(P_b @ P_db.T) == pytest.approx(tr(fv.H @ P_db @ P_db.T))
    assert tr(P_b @ P_db.T) == pytest.approx(fv.h1 * c_s)
    assert tr(P_b @ (S @ P_db).T) == pytest.approx(fv.h2 * c_s)
    assert tr(P_b @ (fv.H @ P_db).T) == pytest.approx(fv.s**2 * c_s)
    scale = np.sum(P_b**2)
    assert abs(tr(P_b @ (S @ fv.H @ P_db).T)) <= 1e-12 * scale
    np.testing.assert_allclose(fv.HP_db, fv.h1 * P_db + fv.h2 * S @ P_db, atol=1e-12)
    np.testing.assert_allclose(fv.SHP_db, -fv.h2 * P_db + fv.h1 * S @ P_db, atol=1e-12)
    U_H = fv.HP_db - P_b
    U_G = fv.G @ P_db - P_b
    assert np.sum(U_H**2) == pytest.approx(np.sum(U_G**2) + np.sum((U_H - U_G) ** 2))
    # s = ‖H‖₂ (spectral norm), θ from H = s R(θ)
    assert np.linalg.norm(fv.H, 2) == pytest.approx(fv.s)
    np.testing.assert_allclose(fv.H, fv.s * rot(fv.theta), atol=1e-12 * fv.s)
    # G = P_b P_db⁺ with numpy's SVD pseudo-inverse
    np.testing.assert_allclose(fv.G, P_b @ np.linalg.pinv(P_db), rtol=1e-9, atol=1e-12)


@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_analytic_rates_match_finite_differences(N, seed):
    rng = np.random.default_rng(seed)
    shape = DesiredShape(random_shape(rng, N))
    assume(shape.cond < 1e6)
    P0, V0, A0, B = (rng.normal(size=(2, N)) for _ in range(4))

    def traj(t):
        return P0 + V0 * t + 0.5 * A0 * t * t + B * np.sin(t)

    def traj_dot(t):
        return V0 + A0 * t + B * np.cos(t)

    t, d = 0.3, 1e-6
    fv = formation.variables(traj(t), traj_dot(t), shape)
    assume(fv.s > 0.05 and abs(abs(fv.theta) - math.pi) > 0.1)
    fp = formation.variables(traj(t + d), traj_dot(t + d), shape)
    fm = formation.variables(traj(t - d), traj_dot(t - d), shape)

    def fd(name):
        return (np.asarray(getattr(fp, name)) - np.asarray(getattr(fm, name))) / (2 * d)

    tol = dict(rtol=1e-5, atol=1e-6)
    for name, rate in [
        ("g", "g_dot"),
        ("P_b", "P_b_dot"),
        ("h1", "h1_dot"),
        ("h2", "h2_dot"),
        ("H", "H_dot"),
        ("s", "s_dot"),
        ("theta", "theta_dot"),
        ("gamma", "gamma_dot"),
        ("E_gamma", "E_gamma_dot"),
        ("G", "G_dot"),
        ("E_GH", "E_GH_dot"),
    ]:
        np.testing.assert_allclose(getattr(fv, rate), fd(name), err_msg=name, **tol)


def test_straight_line_shape_has_no_G():
    P_d = np.array([[0.0, 1.0, 2.0, 3.0], [0.0, 0.5, 1.0, 1.5]])
    rng = np.random.default_rng(3)
    fv = formation.variables(rng.normal(size=(2, 4)), np.zeros((2, 4)), P_d)
    assert fv.G is None and fv.G_dot is None and fv.E_GH is None
    assert fv.s > 0
    assert DesiredShape(P_d).collinear


@pytest.mark.parametrize(
    ("P", "V", "P_d", "exc", "match"),
    [
        (np.zeros((2, 5)), np.zeros((2, 6)), hexagon(), ShapeError, r"P must have shape \(2, 6\)"),
        (hexagon(), np.zeros((2, 5)), hexagon(), ShapeError, r"V must .*\(2, 6\).*\(2, 5\)"),
        (hexagon().T, np.zeros((6, 2)), hexagon(), ShapeError, r"P must have shape \(2, any\)"),
        (hexagon(), np.zeros((2, 6)), hexagon()[:, :2], ShapeError, "at least 3 robots"),
        (
            np.where(np.eye(2, 6) > 0, np.nan, hexagon()),
            np.zeros((2, 6)),
            hexagon(),
            NonFiniteError,
            r"P must be finite, got nan at index \(0, 0\)",
        ),
        (hexagon(), np.full((2, 6), np.inf), hexagon(), NonFiniteError, "V must be finite"),
        (
            hexagon(),
            np.zeros((2, 6)),
            np.where(np.eye(2, 6) > 0, np.nan, hexagon()),
            NonFiniteError,
            "desired_shape must be finite",
        ),
        (np.ones((2, 6)), np.zeros((2, 6)), hexagon(), FormationError, r"scale s = 0 .*collapsed"),
        (
            hexagon(),
            np.zeros((2, 6)),
            hexagon()[:, [0, 1, 2, 3, 4, 1]],
            FormationError,
            "coincident robots 1 and 5",
        ),
        (hexagon(), np.zeros((2, 6)), np.ones((2, 6)), FormationError, "all its points at one"),
        ([["a"] * 6] * 2, np.zeros((2, 6)), hexagon(), ShapeError, "P must be a numeric array"),
    ],
)
def test_bad_input_is_named(P, V, P_d, exc, match):
    with pytest.raises(exc, match=match):
        formation.variables(P, V, P_d)


def test_reflected_formation_with_zero_scale_raises():
    # A mirror image of a square: P_b ⟂ P_db and S P_db, so h = 0 although no robot coincides.
    P_d = np.array([[1.0, -1.0, -1.0, 1.0], [1.0, 1.0, -1.0, -1.0]]) * np.array([[2.0], [1.0]])
    mirror = np.array([[1.0, 0.0], [0.0, -1.0]]) @ P_d
    fv = formation.variables(mirror, np.zeros((2, 4)), P_d)  # reflection of a rectangle: s > 0
    assert fv.s > 0
    square = np.array([[1.0, -1.0, -1.0, 1.0], [1.0, 1.0, -1.0, -1.0]])
    swapped = square[:, [1, 0, 3, 2]]  # ordering reversed: a reflection, h1 = h2 = 0
    with pytest.raises(FormationError, match="collapsed"):
        formation.variables(swapped, np.zeros((2, 4)), square)
