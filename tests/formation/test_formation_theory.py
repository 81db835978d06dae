"""The paper's formal results as tests: Propositions 1–4, Theorem 1, the proof identities
(eqs. 44–51, 54–56) and convergence to P_T (eq. 2).

Discrete-time notes. Under an exact zero-order hold (U held over a step), every variable that is
*linear* in P (g, h1, h2, H, G, E_γ, E_GH) evolves exactly as the held-input discretisation of its
continuous dynamics, because the identities behind eqs. (44)–(54) hold at every sample. So e_g and
E_γ are compared with that sampled closed form to round-off; s and θ are nonlinear in h and pick up
an O(dt) deviation, checked at a small step. The continuous-time statement is checked separately
with a tight-tolerance ODE solver against the matrix-exponential closed forms.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import formation
from formation import (
    U_G,
    U_H,
    DesiredShape,
    FormationController,
    Gains,
    U_g,
    U_gamma,
    U_s,
    U_theta,
)
from robot_models.double_integrator import integrate

S = np.array([[0.0, -1.0], [1.0, 0.0]])
SIM = Gains.paper_simulation()
#: Gains with fast, overdamped modes (slowest pole about -0.4 1/s) for convergence tests.
FAST = Gains(
    k1H=2.0,
    k2H=2.0,
    k1G=1.0,
    k2G=2.0,
    alphaH=1.0,
    alphaG=1.0,
    k1s=2.0,
    k2s=1.0,
    k1g=1.0,
    k2g=2.0,
    k1theta=2.0,
    k2theta=1.0,
)


def rot(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def make_problem(N, seed):
    """A random non-degenerate desired shape and a random start (s0 not tiny)."""
    rng = np.random.default_rng(seed)
    P_d = rng.normal(size=(2, N)) * rng.uniform(0.3, 2.0)
    shape = DesiredShape(P_d)
    assume(shape.cond < 1e4)
    P0 = rng.normal(size=(2, N)) * rng.uniform(0.3, 2.0) + rng.normal(size=(2, 1))
    fv0 = formation.variables(P0, np.zeros((2, N)), shape)
    assume(fv0.s > 0.2)
    return rng, shape, P0


def run_term(term, shape, P0, steps=150, dt=0.02):
    """Simulate ddot P = term(variables) from rest with the exact ZOH; return the variables."""
    P, V = P0, np.zeros_like(P0)
    out = [formation.variables(P, V, shape)]
    for _ in range(steps):
        P, V = integrate(P, V, term(out[-1]), dt, "zoh")
        out.append(formation.variables(P, V, shape))
    return out


def targets(rng):
    return rng.normal(size=2), float(rng.uniform(0.5, 2.0)), float(rng.uniform(-3.0, 3.0))


# ------------------------------------------------------------------------------ Propositions
@pytest.mark.slow
@settings(max_examples=15)
@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_proposition_1_gamma_invariant_under_Ug_Us_Utheta(N, seed):
    rng, shape, P0 = make_problem(N, seed)
    g_d, s_d, th_d = targets(rng)
    for term in (
        lambda fv: U_g(fv, SIM, g_d),
        lambda fv: U_s(fv, SIM, s_d),
        lambda fv: U_theta(fv, SIM, th_d),
    ):
        traj = run_term(term, shape, P0)
        scale = np.sum(traj[0].P_b ** 2)
        gam = np.array([fv.gamma for fv in traj])
        np.testing.assert_allclose(gam, gam[0], atol=1e-11 * scale)
        # non-vacuous: every term moved the robots
        moved = np.abs(traj[-1].P_b - traj[0].P_b).max() + np.abs(traj[-1].g - traj[0].g).max()
        assert moved > 1e-4


@pytest.mark.slow
@settings(max_examples=15)
@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_proposition_2_g_invariant_under_Ugamma_Us_Utheta(N, seed):
    rng, shape, P0 = make_problem(N, seed)
    _, s_d, th_d = targets(rng)
    for term in (
        lambda fv: U_gamma(fv, SIM),
        lambda fv: U_s(fv, SIM, s_d),
        lambda fv: U_theta(fv, SIM, th_d),
    ):
        traj = run_term(term, shape, P0)
        g = np.array([fv.g for fv in traj])
        np.testing.assert_allclose(g, g[[0] * len(g)], atol=1e-12 * (1 + np.abs(g[0]).max()))
        assert np.abs(traj[-1].P_b - traj[0].P_b).max() > 1e-4  # the robots did move


@pytest.mark.slow
@settings(max_examples=15)
@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_proposition_3_theta_invariant_under_Ugamma_Ug_Us(N, seed):
    rng, shape, P0 = make_problem(N, seed)
    g_d, s_d, _ = targets(rng)
    for name, term in (
        ("U_gamma", lambda fv: U_gamma(fv, SIM)),
        ("U_H", lambda fv: U_H(fv, SIM)),
        ("U_G", lambda fv: U_G(fv, SIM)),
        ("U_g", lambda fv: U_g(fv, SIM, g_d)),
        ("U_s", lambda fv: U_s(fv, SIM, s_d)),
    ):
        traj = run_term(term, shape, P0)
        th = np.array([fv.theta for fv in traj])
        np.testing.assert_allclose(th, th[0], atol=1e-11, err_msg=name)
    # U_γ really reduced the shape error: the test is not vacuous
    traj = run_term(lambda fv: U_gamma(fv, SIM), shape, P0)
    assert traj[-1].gamma < traj[0].gamma or traj[0].gamma < 1e-20


@pytest.mark.slow
@settings(max_examples=15)
@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_proposition_4_s_invariant_under_Ugamma_Ug_but_not_Utheta(N, seed):
    rng, shape, P0 = make_problem(N, seed)
    g_d, _, th_d = targets(rng)
    for term in (lambda fv: U_gamma(fv, SIM), lambda fv: U_g(fv, SIM, g_d)):
        traj = run_term(term, shape, P0)
        s = np.array([fv.s for fv in traj])
        np.testing.assert_allclose(s, s[0], rtol=1e-11)
    e_th0 = formation.wrap_angle(formation.variables(P0, 0 * P0, shape).theta - th_d)
    assume(abs(e_th0) > 0.3)
    traj = run_term(lambda fv: U_theta(fv, SIM, th_d), shape, P0, steps=150)
    s = np.array([fv.s for fv in traj])
    # s̈ = -k2θ ṡ + θ̇² s under U_θ alone (eq. 18 with eq. 38): s grows
    assert s[-1] > s[0] * (1 + 1e-4)
    assert np.all(np.diff(s) >= -1e-12 * s[0])


def test_proposition_4_example_quarter_turn_changes_s():
    P_d = np.array([[1.0, -1.0, -1.0, 1.0, 0.0], [1.0, 1.0, -1.0, -1.0, 0.5]])
    shape = DesiredShape(P_d)
    P0 = rot(math.pi / 2) @ shape.P_db
    traj = run_term(lambda fv: U_theta(fv, SIM, 0.0), shape, P0, steps=300)
    assert traj[0].s == pytest.approx(1.0)
    assert traj[-1].s - 1.0 > 1e-3
    assert abs(traj[-1].theta) < abs(traj[0].theta)


# ---------------------------------------------------------------------- identities (eqs. 44–56)
gains_st = st.builds(
    Gains,
    **{
        name: st.floats(0.05, 5.0)
        for name in "k1H k2H k1G k2G alphaH alphaG k1s k2s k1g k2g k1theta k2theta".split()
    },
)


@given(st.integers(3, 12), st.integers(0, 2**32 - 1), gains_st)
def test_proof_identities_hold_at_random_states_not_at_rest(N, seed, gains):
    rng = np.random.default_rng(seed)
    P_d = rng.normal(size=(2, N))
    assume(DesiredShape(P_d).cond < 1e4)
    P, V = rng.normal(size=(2, N)), rng.normal(size=(2, N))
    g_d, s_d, th_d = targets(rng)
    ctrl = FormationController(P_d, gains, g_d=g_d, s_d=s_d, theta_d=th_d)
    fv = ctrl.variables(P, V)
    assume(fv.s > 0.05)
    U = ctrl(P, V)
    Kb = np.eye(N) - np.ones((N, N)) / N
    Ub, Pdb = U @ Kb, fv.P_db
    cs = np.trace(Pdb @ Pdb.T)
    h1dd = np.trace(Ub @ Pdb.T) / cs
    h2dd = np.trace(Ub @ (S @ Pdb).T) / cs
    e_s = fv.s - s_d
    e_th = formation.wrap_angle(fv.theta - th_d)
    k2f = gains.k2g + gains.k2s + gains.k2theta
    eta = gains.k1s * e_s / fv.s + fv.theta_dot**2  # eq. (43)
    rho = gains.k1theta * e_th - 2 * fv.s_dot * fv.theta_dot / fv.s  # eq. (43), erratum §F.3
    size = 1 + abs(h1dd) + abs(h2dd) + abs(fv.h1_dot) + abs(fv.h2_dot)
    assert h1dd == pytest.approx(-k2f * fv.h1_dot - eta * fv.h1 + rho * fv.h2, abs=1e-11 * size)
    assert h2dd == pytest.approx(-k2f * fv.h2_dot - eta * fv.h2 - rho * fv.h1, abs=1e-11 * size)
    # eq. (54): g̈ = -k1g e_g - k2g ġ
    np.testing.assert_allclose(
        U.mean(axis=1), -gains.k1g * (fv.g - g_d) - gains.k2g * fv.g_dot, atol=1e-12 * size
    )
    # eqs. (18)/(55) and (19)/(56): s̈ and θ̈ from ḧ are the linear laws
    s_dd = (fv.h1 * h1dd + fv.h2 * h2dd) / fv.s + fv.theta_dot**2 * fv.s
    th_dd = (fv.h1 * h2dd - fv.h2 * h1dd) / fv.s**2 - 2 * fv.s_dot * fv.theta_dot / fv.s
    assert s_dd == pytest.approx(-gains.k1s * e_s - k2f * fv.s_dot, abs=1e-10 * size / fv.s)
    assert th_dd == pytest.approx(
        -gains.k1theta * e_th - k2f * fv.theta_dot, abs=1e-10 * size / fv.s**2
    )
    # eqs. (50)–(51): the shape errors
    H_dd = np.array([[h1dd, -h2dd], [h2dd, h1dd]])
    G_dd = Ub @ np.linalg.pinv(Pdb)
    E_dd = Ub - H_dd @ Pdb
    EGH_dd = (G_dd - H_dd) @ Pdb
    aH, aG = gains.alphaH, gains.alphaG
    a21 = -(aH * gains.k1H + aG * gains.k1G)
    a22 = -(aH * gains.k2H + aG * gains.k2G + k2f)
    a43, a44 = -aH * gains.k1H, -(aH * gains.k2H + k2f)
    rhs = a21 * fv.E_gamma + a22 * fv.E_gamma_dot + aG * gains.k1G * fv.E_GH
    rhs = rhs + aG * gains.k2G * fv.E_GH_dot
    scale = 1 + np.abs(E_dd).max()
    np.testing.assert_allclose(E_dd, rhs, atol=1e-10 * scale)
    np.testing.assert_allclose(EGH_dd, a43 * fv.E_GH + a44 * fv.E_GH_dot, atol=1e-10 * scale)


# ---------------------------------------------------------------------------------- Theorem 1
def sampled(k1, k2, x0, dt, n):
    """Held-input (ZOH) discretisation of ë = -k1 e - k2 ė, n steps from x0 = (e, ė)."""
    Phi = np.array([[1.0, dt], [0.0, 1.0]]) + np.outer([dt * dt / 2, dt], [-k1, -k2])
    return np.linalg.matrix_power(Phi, n) @ x0


def continuous(k1, k2, x0, t):
    return expm(np.array([[0.0, 1.0], [-k1, -k2]]) * t) @ x0


def shape_matrix(g):
    """A_e of eq. (52)."""
    k2f = g.k2g + g.k2s + g.k2theta
    return np.array(
        [
            [0, 1, 0, 0],
            [
                -(g.alphaH * g.k1H + g.alphaG * g.k1G),
                -(g.alphaH * g.k2H + g.alphaG * g.k2G + k2f),
                g.alphaG * g.k1G,
                g.alphaG * g.k2G,
            ],
            [0, 0, 0, 1],
            [0, 0, -g.alphaH * g.k1H, -(g.alphaH * g.k2H + k2f)],
        ]
    )


def zoh_run(ctrl, P0, V0, dt, n):
    P, V = P0, V0
    for _ in range(n):
        P, V = integrate(P, V, ctrl(P, V), dt, "zoh")
    return P, V


@pytest.mark.slow
@settings(max_examples=6)
@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_theorem_1_zoh_follows_the_linear_error_dynamics(N, seed):
    rng, shape, P0 = make_problem(N, seed)
    V0 = 0.1 * rng.normal(size=(2, N))  # Theorem 1 does not need rest (§F.12)
    g_d, s_d, th_d = targets(rng)
    ctrl = FormationController(shape.P_d, SIM, g_d=g_d, s_d=s_d, theta_d=th_d)
    T = 1.0
    fv0, e0 = ctrl.variables(P0, V0), ctrl.errors(P0, V0)
    assume(abs(e0.e_theta) < 2.5)
    k2f = SIM.k2f
    runs = {}
    for n in (1000, 2000):
        h = T / n
        P, V = zoh_run(ctrl, P0, V0, h, n)
        fv, e = ctrl.variables(P, V), ctrl.errors(P, V)
        runs[n] = e
        # e_g (eq. 54) is linear in P: exactly the held-input closed form
        for j in range(2):
            want = sampled(SIM.k1g, SIM.k2g, [e0.e_g[j], e0.e_g_dot[j]], h, n)
            assert [e.e_g[j], e.e_g_dot[j]] == pytest.approx(want, abs=1e-11)
        # γ via eq. (52): each component of (E_γ, E_GH) follows A_e, exactly under the hold
        A = shape_matrix(SIM)
        Phi = np.eye(4) + h * A
        Phi[0] += h * h / 2 * A[1]
        Phi[2] += h * h / 2 * A[3]
        Z0 = np.stack([fv0.E_gamma, fv0.E_gamma_dot, fv0.E_GH, fv0.E_GH_dot]).reshape(4, -1)
        Z = np.linalg.matrix_power(Phi, n) @ Z0
        scale = 1 + np.abs(Z0).max()
        np.testing.assert_allclose(fv.E_gamma.ravel(), Z[0], atol=1e-10 * scale)
        np.testing.assert_allclose(fv.E_GH.ravel(), Z[2], atol=1e-10 * scale)
        assert fv.gamma == pytest.approx(0.5 * np.sum(Z[0] ** 2), rel=1e-8, abs=1e-14)
        # e_s, e_θ (eqs. 55–56) are nonlinear in h: within O(dt) of the sampled closed form
        want = sampled(SIM.k1s, k2f, [e0.e_s, e0.e_s_dot], h, n)
        assert [e.e_s, e.e_s_dot] == pytest.approx(want, abs=0.2 * h)
        want = sampled(SIM.k1theta, k2f, [e0.e_theta, e0.e_theta_dot], h, n)
        assert [e.e_theta, e.e_theta_dot] == pytest.approx(want, abs=0.2 * h)
    # The hold costs O(dt) against the continuous closed forms; Richardson extrapolation of
    # the two steps removes it, leaving the continuous-time law of eqs. (54)–(56) to <= 1e-6.
    fine, coarse = runs[2000], runs[1000]
    for j in range(2):
        want = continuous(SIM.k1g, SIM.k2g, [e0.e_g[j], e0.e_g_dot[j]], T)
        assert 2 * fine.e_g[j] - coarse.e_g[j] == pytest.approx(want[0], abs=1e-6)
    want = continuous(SIM.k1s, k2f, [e0.e_s, e0.e_s_dot], T)
    assert 2 * fine.e_s - coarse.e_s == pytest.approx(want[0], abs=1e-6)
    assert 2 * fine.e_s_dot - coarse.e_s_dot == pytest.approx(want[1], abs=1e-6)
    want = continuous(SIM.k1theta, k2f, [e0.e_theta, e0.e_theta_dot], T)
    assert 2 * fine.e_theta - coarse.e_theta == pytest.approx(want[0], abs=1e-6)
    assert 2 * fine.e_theta_dot - coarse.e_theta_dot == pytest.approx(want[1], abs=1e-6)


def test_theorem_1_continuous_time_closed_forms():
    rng = np.random.default_rng(7)
    N = 6
    P_d = rng.normal(size=(2, N))
    P0 = 1.3 * rot(2.0) @ P_d + 0.3 * rng.normal(size=(2, N)) + np.array([[1.0], [-0.5]])
    V0 = 0.2 * rng.normal(size=(2, N))
    ctrl = FormationController(P_d, SIM, g_d=(-0.5, 0.2), s_d=0.8, theta_d=-0.3)

    def rhs(_t, x):
        P, V = x[: 2 * N].reshape(2, N), x[2 * N :].reshape(2, N)
        return np.concatenate([V.ravel(), ctrl(P, V).ravel()])

    t_eval = np.array([0.5, 1.5, 3.0])
    sol = solve_ivp(
        rhs,
        (0.0, 3.0),
        np.concatenate([P0.ravel(), V0.ravel()]),
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        t_eval=t_eval,
    )
    assert sol.success
    e0, fv0 = ctrl.errors(P0, V0), ctrl.variables(P0, V0)
    Z0 = np.stack([fv0.E_gamma, fv0.E_gamma_dot, fv0.E_GH, fv0.E_GH_dot]).reshape(4, -1)
    A = shape_matrix(SIM)
    for k, t in enumerate(t_eval):
        P = sol.y[: 2 * N, k].reshape(2, N)
        V = sol.y[2 * N :, k].reshape(2, N)
        e, fv = ctrl.errors(P, V), ctrl.variables(P, V)
        for j in range(2):
            want = continuous(SIM.k1g, SIM.k2g, [e0.e_g[j], e0.e_g_dot[j]], t)
            assert [e.e_g[j], e.e_g_dot[j]] == pytest.approx(want, abs=1e-8)
        want = continuous(SIM.k1s, SIM.k2f, [e0.e_s, e0.e_s_dot], t)
        assert [e.e_s, e.e_s_dot] == pytest.approx(want, abs=1e-8)
        want = continuous(SIM.k1theta, SIM.k2f, [e0.e_theta, e0.e_theta_dot], t)
        assert [e.e_theta, e.e_theta_dot] == pytest.approx(want, abs=1e-8)
        Z = expm(A * t) @ Z0
        np.testing.assert_allclose(fv.E_gamma.ravel(), Z[0], atol=1e-8)
        assert fv.gamma == pytest.approx(0.5 * np.sum(Z[0] ** 2), abs=1e-8)


def pure_rotation_drift(coupled, theta0=2.5, dt=1e-3, T=5.0, method="zoh"):
    P_d = np.array([[1.0, 0.5, -0.8, -1.0, -0.2, 0.9], [0.1, 1.0, 0.7, -0.4, -1.1, -0.6]])
    ctrl = FormationController(P_d, SIM, coupled, g_d=(0.0, 0.0))  # P starts centred at 0
    P = rot(theta0) @ ctrl.shape.P_db
    V = np.zeros_like(P)
    worst = 0.0
    for _ in range(round(T / dt)):
        P, V = integrate(P, V, ctrl(P, V), dt, method)
        worst = max(worst, abs(ctrl.errors(P, V).e_s))
    return worst


@pytest.mark.slow
def test_theorem_1_without_U_u_the_scale_drifts_at_least_10x_more():
    # pure-rotation start at rest: the linear response of e_s (eq. 55) is identically zero
    uncoupled = pure_rotation_drift(coupled=False)
    coupled = pure_rotation_drift(coupled=True)
    assert uncoupled < 1e-4  # O(dt) discretisation drift only
    assert coupled > 1e-3
    assert coupled >= 10 * uncoupled


# -------------------------------------------------------------------------------- convergence
@pytest.mark.slow
@settings(max_examples=8)
@given(st.integers(3, 12), st.integers(0, 2**32 - 1))
def test_convergence_to_the_target_configuration(N, seed):
    rng, shape, P0 = make_problem(N, seed)
    g_d, s_d, th_d = targets(rng)
    ctrl = FormationController(shape.P_d, FAST, g_d=g_d, s_d=s_d, theta_d=th_d)
    e0 = ctrl.errors(P0, 0 * P0)
    assume(abs(e0.e_theta) < math.pi - 0.05)
    P, V = P0, np.zeros_like(P0)
    for _ in range(800):  # 40 s, slowest mode about -0.4 1/s
        P, V = integrate(P, V, ctrl(P, V), 0.05, "zoh")
    P_T = ctrl.target_positions()
    size = 1 + np.abs(P_T).max() + np.abs(P0).max()
    np.testing.assert_allclose(P, P_T, atol=1e-5 * size)
    np.testing.assert_allclose(V, 0.0, atol=1e-5 * size)
    e = ctrl.errors(P, V)
    assert e.gamma < 1e-10 * size**2


@pytest.mark.slow
def test_convergence_with_the_robotarium_gains():
    # Fig. 2 setting: N = 6, g_d = (-0.75, 0.15), dt = 0.033 s, robots start as a rotated,
    # scaled, sheared rectangle elsewhere in the arena.
    P_d = np.array(
        [[-0.3, 0.0, 0.3, 0.3, 0.0, -0.3], [-0.375, -0.375, -0.375, 0.375, 0.375, 0.375]]
    )
    A = 0.8 * rot(1.0) @ np.array([[1.0, 0.2], [0.0, 0.9]])
    P0 = A @ P_d + np.array([[0.8], [-0.1]])
    ctrl = FormationController(P_d, Gains.paper_robotarium(), g_d=(-0.75, 0.15))
    P, V = P0, np.zeros_like(P0)
    for _ in range(int(300 / 0.033)):
        P, V = integrate(P, V, ctrl(P, V), 0.033, "semi_implicit")
    np.testing.assert_allclose(P, ctrl.target_positions(), atol=1e-5)
    np.testing.assert_allclose(V, 0.0, atol=1e-6)
