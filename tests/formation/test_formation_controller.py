"""FormationController and the term functions against an independent reference of eqs. (9)–(21).

The reference below is written straight from the paper (explicit K_b, traces, numpy's SVD
pseudo-inverse, ‖H‖₂) with the errata of method-notes §F; it shares no code with the package.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import formation
from formation import (
    U_G,
    U_H,
    FormationController,
    Gains,
    U_g,
    U_gamma,
    U_s,
    U_theta,
    U_u,
)
from formation.errors import (
    ConfigError,
    FormationError,
    HarnessWarning,
    NonFiniteError,
    RangeError,
    ShapeError,
)

S = np.array([[0.0, -1.0], [1.0, 0.0]])


def reference_terms(P, V, P_d, k, g_d, s_d, theta_d, use_G=True):
    """Eqs. (9), (10), (14)–(17), (20) as printed, errata applied; k = gains dict."""
    N = P.shape[1]
    Kb = np.eye(N) - np.ones((N, N)) / N
    Pb, Vb, Pdb = P @ Kb, V @ Kb, P_d @ Kb
    cs = np.trace(Pdb @ Pdb.T)
    h1 = np.trace(Pb @ Pdb.T) / cs
    h2 = np.trace(Pb @ (S @ Pdb).T) / cs
    h1d = np.trace(Vb @ Pdb.T) / cs
    h2d = np.trace(Vb @ (S @ Pdb).T) / cs
    H = np.array([[h1, -h2], [h2, h1]])
    Hd = np.array([[h1d, -h2d], [h2d, h1d]])
    s = np.linalg.norm(H, 2)
    theta = np.arctan2(h2, h1)
    sdot = (h1 * h1d + h2 * h2d) / s
    thdot = (h1 * h2d - h2 * h1d) / s**2
    g = P @ np.ones(N) / N
    e_th = theta - theta_d
    e_th = math.atan2(math.sin(e_th), math.cos(e_th))
    UH = k["k1H"] * (H @ Pdb - Pb) + k["k2H"] * (Hd @ Pdb - Vb)
    pinv = np.linalg.pinv(Pdb)
    UG = k["k1G"] * (Pb @ pinv @ Pdb - Pb) + k["k2G"] * (Vb @ pinv @ Pdb - Vb)
    Ugam = k["alphaH"] * UH + (k["alphaG"] * UG if use_G else 0.0)
    Ug = -k["k1g"] * np.outer(g - g_d, np.ones(N)) - k["k2g"] * V
    Us = -k["k1s"] * (s - s_d) / s * H @ Pdb - k["k2s"] * Vb
    Uth = -k["k1theta"] * e_th * S @ H @ Pdb - k["k2theta"] * Vb
    Uu = -(thdot**2) * H @ Pdb + (2 * sdot * thdot / s) * S @ H @ Pdb
    return dict(U_H=UH, U_G=UG, U_gamma=Ugam, U_g=Ug, U_s=Us, U_theta=Uth, U_u=Uu)


gains_st = st.builds(
    Gains,
    **{
        name: st.floats(0.01, 10.0)
        for name in ("k1H k2H k1G k2G alphaH alphaG k1s k2s k1g k2g k1theta k2theta".split())
    },
)


@given(
    st.integers(3, 12),
    st.integers(0, 2**32 - 1),
    gains_st,
    st.floats(0.2, 3.0),
    st.floats(-3.0, 3.0),
)
def test_controller_and_terms_match_the_reference(N, seed, gains, s_d, theta_d):
    rng = np.random.default_rng(seed)
    P_d = rng.normal(size=(2, N))
    P, V = rng.normal(size=(2, N)), rng.normal(size=(2, N))
    g_d = rng.normal(size=2)
    fv = formation.variables(P, V, P_d)
    assume(fv.s > 1e-2 and formation.DesiredShape(P_d).cond < 1e6)
    # stay away from the e_θ = ±π branch cut, where the two wraps legitimately differ
    assume(abs(abs(formation.wrap_angle(fv.theta - theta_d)) - math.pi) > 1e-6)
    ref = reference_terms(P, V, P_d, gains.to_dict(), g_d, s_d, theta_d)
    got = {
        "U_H": U_H(fv, gains),
        "U_G": U_G(fv, gains),
        "U_gamma": U_gamma(fv, gains),
        "U_g": U_g(fv, gains, g_d),
        "U_s": U_s(fv, gains, s_d),
        "U_theta": U_theta(fv, gains, theta_d),
        "U_u": U_u(fv),
    }
    scale = max(1.0, max(np.abs(r).max() for r in ref.values()))
    for name in ref:
        np.testing.assert_allclose(got[name], ref[name], atol=1e-10 * scale, err_msg=name)
    ctrl = FormationController(P_d, gains, g_d=g_d, s_d=s_d, theta_d=theta_d)
    full = ref["U_gamma"] + ref["U_g"] + ref["U_s"] + ref["U_theta"] + ref["U_u"]
    np.testing.assert_allclose(ctrl(P, V), full, atol=1e-10 * scale)
    coupled = FormationController(P_d, gains, True, g_d=g_d, s_d=s_d, theta_d=theta_d)
    np.testing.assert_allclose(coupled(P, V), full - ref["U_u"], atol=1e-10 * scale)
    terms = ctrl.terms(P, V)
    np.testing.assert_allclose(sum(terms.values()), full, atol=1e-10 * scale)
    U, errs = ctrl.evaluate(P, V)
    np.testing.assert_allclose(U, full, atol=1e-10 * scale)
    assert errs.gamma == pytest.approx(fv.gamma, rel=1e-10, abs=1e-14)


@given(
    st.integers(3, 10),
    st.integers(0, 2**32 - 1),
    st.floats(0.2, 3.0),
    st.floats(-3.0, 3.0),
)
def test_fused_controller_uses_the_variables_of_formation_variables(N, seed, s_d, theta_d):
    """The fused controller computes h1, h2, ḣ1, ḣ2 itself (one matrix product); at random
    states they must agree with formation.variables, and both with eq. (4) written out here:
    h1 = tr(P_b P_dbᵀ)/c_s, h2 = tr(P_b (S P_db)ᵀ)/c_s (a swap of h1 and h2 in either place
    turns θ into π/2 − θ and fails here)."""
    rng = np.random.default_rng(seed)
    P_d = rng.normal(size=(2, N))
    P, V = rng.normal(size=(2, N)), rng.normal(size=(2, N))
    g_d = rng.normal(size=2)
    fv = formation.variables(P, V, P_d)
    assume(fv.s > 1e-2 and formation.DesiredShape(P_d).cond < 1e6)
    assume(abs(abs(formation.wrap_angle(fv.theta - theta_d)) - math.pi) > 1e-6)
    Pb = P - P.mean(axis=1, keepdims=True)
    Vb = V - V.mean(axis=1, keepdims=True)
    Db = P_d - P_d.mean(axis=1, keepdims=True)
    cs = np.trace(Db @ Db.T)
    h1, h2 = np.trace(Pb @ Db.T) / cs, np.trace(Pb @ (S @ Db).T) / cs
    h1d, h2d = np.trace(Vb @ Db.T) / cs, np.trace(Vb @ (S @ Db).T) / cs
    np.testing.assert_allclose(fv.H, [[h1, -h2], [h2, h1]], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(fv.H_dot, [[h1d, -h2d], [h2d, h1d]], rtol=1e-10, atol=1e-12)
    assert fv.theta == pytest.approx(math.atan2(h2, h1), abs=1e-10)
    gains = Gains.paper_simulation()
    ctrl = FormationController(P_d, gains, g_d=g_d, s_d=s_d, theta_d=theta_d)
    e = ctrl.errors(P, V)
    assert e.e_s == pytest.approx(fv.s - s_d, rel=1e-10, abs=1e-12)
    assert e.e_theta == pytest.approx(formation.wrap_angle(fv.theta - theta_d), abs=1e-10)
    assert e.e_s_dot == pytest.approx(fv.s_dot, rel=1e-9, abs=1e-10)
    assert e.e_theta_dot == pytest.approx(fv.theta_dot, rel=1e-9, abs=1e-10)
    assert e.gamma == pytest.approx(fv.gamma, rel=1e-9, abs=1e-12)
    assert e.gamma_dot == pytest.approx(fv.gamma_dot, rel=1e-9, abs=1e-10)
    np.testing.assert_allclose(e.e_g, fv.g - g_d, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(e.e_g_dot, fv.g_dot, rtol=1e-12, atol=1e-14)
    # the fused law equals the sum of the term functions evaluated on formation.variables
    terms = U_gamma(fv, gains) + U_g(fv, gains, g_d) + U_s(fv, gains, s_d)
    terms = terms + U_theta(fv, gains, theta_d) + U_u(fv)
    scale = max(1.0, float(np.abs(terms).max()))
    np.testing.assert_allclose(ctrl(P, V), terms, rtol=0, atol=1e-10 * scale)


def test_errors_match_variables_and_known_answers():
    ang = np.arange(5) * 2 * math.pi / 5
    P_d = np.vstack([np.cos(ang), np.sin(ang)])
    rot = np.array([[math.cos(0.3), -math.sin(0.3)], [math.sin(0.3), math.cos(0.3)]])
    P = 1.5 * rot @ P_d + np.array([[1.0], [2.0]])
    ctrl = FormationController(P_d, Gains.paper_simulation(), g_d=(0.5, -0.5), s_d=1.2, theta_d=0.1)
    e = ctrl.errors(P, np.zeros((2, 5)))
    assert e.gamma == pytest.approx(0.0, abs=1e-26)
    assert e.e_g == pytest.approx([0.5, 2.5])
    assert e.e_s == pytest.approx(0.3)
    assert e.e_theta == pytest.approx(0.2)
    assert e.e_s_dot == e.e_theta_dot == e.gamma_dot == 0.0
    d = e.as_dict()
    assert d["e_g_y"] == pytest.approx(2.5) and set(d) >= {"gamma", "e_s", "e_theta"}
    rng = np.random.default_rng(0)
    P, V = rng.normal(size=(2, 5)), rng.normal(size=(2, 5))
    e = ctrl.errors(P, V)
    fv = formation.variables(P, V, P_d)
    assert e.gamma == pytest.approx(fv.gamma)
    assert e.gamma_dot == pytest.approx(fv.gamma_dot)
    assert e.e_s_dot == pytest.approx(fv.s_dot)
    assert e.e_theta_dot == pytest.approx(fv.theta_dot)
    assert e.e_g_dot == pytest.approx(fv.g_dot)


def test_e_theta_is_wrapped_across_pi():
    P_d = np.array([[1.0, -1.0, -1.0, 1.0], [1.0, 1.0, -1.0, -1.0]])
    a = -math.pi + 0.1
    R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    ctrl = FormationController(P_d, Gains.paper_simulation(), theta_d=math.pi - 0.1)
    e = ctrl.errors(R @ P_d, np.zeros((2, 4)))
    assert e.e_theta == pytest.approx(0.2)
    ctrl.theta_d = 5 * math.pi  # same direction as π
    assert ctrl.errors(R @ P_d, np.zeros((2, 4))).e_theta == pytest.approx(0.1)


def test_targets_are_settable_and_validated():
    P_d = np.array([[1.0, -1.0, 0.0], [0.0, 0.0, 2.0]])
    ctrl = FormationController(P_d, Gains.paper_simulation())
    # the defaults target P_d itself: g_d is P_d's centroid (0, 2/3), not the origin
    assert ctrl.g_d == pytest.approx([0.0, 2.0 / 3.0]) and ctrl.s_d == 1.0 and ctrl.theta_d == 0.0
    np.testing.assert_allclose(ctrl.target_positions(), P_d, atol=1e-15)
    np.testing.assert_allclose(ctrl(P_d, np.zeros((2, 3))), 0.0, atol=1e-14)
    ctrl.g_d = [1.0, 2.0]
    ctrl.s_d = 2.0
    ctrl.theta_d = math.pi / 2
    P_db = P_d - P_d.mean(axis=1, keepdims=True)
    expected = 2.0 * np.vstack([-P_db[1], P_db[0]]) + np.array([[1.0], [2.0]])
    np.testing.assert_allclose(ctrl.target_positions(), expected, atol=1e-15)
    # at P_T and at rest the law is zero (the equilibrium of Theorem 1)
    np.testing.assert_allclose(ctrl(expected, np.zeros((2, 3))), 0.0, atol=1e-14)
    with pytest.raises(ShapeError, match=r"g_d must have shape \(2\), got shape \(3,\)"):
        ctrl.g_d = [1.0, 2.0, 3.0]
    with pytest.raises(RangeError, match=r"s_d must be > 0.0, got -1\.0"):
        ctrl.s_d = -1.0
    with pytest.raises(RangeError, match=r"s_d must be > 0.0, got 0\.0"):
        FormationController(P_d, Gains.paper_simulation(), s_d=0.0)
    with pytest.raises(NonFiniteError, match="theta_d must be finite"):
        ctrl.theta_d = float("nan")
    with pytest.raises(NonFiniteError, match="g_d must be finite"):
        ctrl.g_d = [np.nan, 0.0]


def test_bad_construction_and_calls_are_named():
    P_d = np.array([[1.0, -1.0, 0.0, 0.5], [0.0, 0.0, 2.0, -1.0]])
    g = Gains.paper_simulation()
    with pytest.raises(ConfigError, match="gains must be a formation.Gains, got dict"):
        FormationController(P_d, g.to_dict())  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="coupled must be True or False, got 'yes'"):
        FormationController(P_d, g, "yes")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="at least 3 robots"):
        FormationController(P_d[:, :2], g)
    ctrl = FormationController(P_d, g)
    Z = np.zeros((2, 4))
    with pytest.raises(ShapeError, match=r"P must have shape \(2, 4\) to match desired_shape"):
        ctrl(np.zeros((2, 5)), Z)
    with pytest.raises(ShapeError, match=r"V must have shape \(2, 4\).*got shape \(2, 3\)"):
        ctrl(P_d, np.zeros((2, 3)))
    bad = P_d.copy()
    bad[1, 2] = np.nan
    with pytest.raises(NonFiniteError, match=r"P must be finite, got nan at index \(1, 2\)"):
        ctrl(bad, Z)
    badv = Z.copy()
    badv[0, 3] = -np.inf
    with pytest.raises(NonFiniteError, match=r"V must be finite, got -inf at index \(0, 3\)"):
        ctrl.errors(P_d, badv)
    with pytest.raises(FormationError, match="collapsed"):
        ctrl(np.ones((2, 4)), Z)
    # list input is accepted (slow path) and gives the same answer as arrays
    rng = np.random.default_rng(1)
    P, V = rng.normal(size=(2, 4)), rng.normal(size=(2, 4))
    np.testing.assert_array_equal(ctrl(P.tolist(), V.tolist()), ctrl(P, V))
    np.testing.assert_array_equal(ctrl(np.asfortranarray(P), V), ctrl(P, V))


def test_straight_line_shape_switches_U_G_off_with_a_warning():
    P_d = np.array([[0.0, 1.0, 2.0, 4.0], [0.0, 1.0, 2.0, 4.0]])
    g = Gains.paper_simulation()
    with pytest.warns(HarnessWarning, match="straight line.*U_G .* switched off"):
        ctrl = FormationController(P_d, g)
    assert not ctrl.uses_UG
    rng = np.random.default_rng(2)
    P, V = rng.normal(size=(2, 4)), rng.normal(size=(2, 4))
    # the default g_d is P_d's centroid (1.75, 1.75) [m]
    ref = reference_terms(P, V, P_d, g.to_dict(), np.array([1.75, 1.75]), 1.0, 0.0, use_G=False)
    full = ref["U_gamma"] + ref["U_g"] + ref["U_s"] + ref["U_theta"] + ref["U_u"]
    np.testing.assert_allclose(ctrl(P, V), full, atol=1e-12)
    fv = ctrl.variables(P, V)
    with pytest.raises(FormationError, match="U_G .* undefined for a straight-line"):
        U_G(fv, g)
    np.testing.assert_allclose(sum(ctrl.terms(P, V).values()), full, atol=1e-12)


def test_non_collinear_shape_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ctrl = FormationController(np.array([[0.0, 1, 0], [0, 0, 1]]), Gains.paper_simulation())
    assert ctrl.uses_UG
    assert "N=3" in repr(ctrl)


def test_alphaG_zero_drops_U_G():
    rng = np.random.default_rng(4)
    P_d, P, V = (rng.normal(size=(2, 5)) for _ in range(3))
    g = Gains.paper_simulation().replace(alphaG=0.0)
    ctrl = FormationController(P_d, g)
    assert not ctrl.uses_UG
    ref = reference_terms(P, V, P_d, g.to_dict(), P_d.mean(axis=1), 1.0, 0.0, use_G=False)
    full = ref["U_gamma"] + ref["U_g"] + ref["U_s"] + ref["U_theta"] + ref["U_u"]
    np.testing.assert_allclose(ctrl(P, V), full, atol=1e-12)


def test_gains_can_be_swapped():
    rng = np.random.default_rng(5)
    P_d, P, V = (rng.normal(size=(2, 5)) for _ in range(3))
    ctrl = FormationController(P_d, Gains.paper_simulation())
    ctrl.gains = Gains.paper_robotarium()
    other = FormationController(P_d, Gains.paper_robotarium())
    np.testing.assert_array_equal(ctrl(P, V), other(P, V))


def test_output_is_fresh_and_inputs_untouched():
    rng = np.random.default_rng(6)
    P_d, P, V = (rng.normal(size=(2, 6)) for _ in range(3))
    P0, V0 = P.copy(), V.copy()
    ctrl = FormationController(P_d, Gains.paper_simulation())
    U1 = ctrl(P, V)
    U1_copy = U1.copy()
    ctrl(P + 1.0, V)
    np.testing.assert_array_equal(U1, U1_copy)
    np.testing.assert_array_equal(P, P0)
    np.testing.assert_array_equal(V, V0)
    with pytest.raises(ValueError, match="read-only"):
        ctrl.desired_shape[0, 0] = 1.0
