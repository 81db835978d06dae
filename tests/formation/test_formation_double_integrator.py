"""robot_models.double_integrator: the three integrators against closed forms, and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from formation.errors import NonFiniteError, RangeError, ShapeError
from robot_models.double_integrator import METHODS, DoubleIntegrator, integrate


def test_one_step_by_hand():
    P = np.array([[1.0, 2.0, 3.0], [0.0, -1.0, 0.5]])
    V = np.array([[0.5, 0.0, -1.0], [1.0, 2.0, 0.0]])
    U = np.array([[2.0, -4.0, 0.0], [0.0, 1.0, 10.0]])
    dt = 0.1
    P1, V1 = integrate(P, V, U, dt, "euler")
    np.testing.assert_allclose(P1, [[1.05, 2.0, 2.9], [0.1, -0.8, 0.5]])
    np.testing.assert_allclose(V1, [[0.7, -0.4, -1.0], [1.0, 2.1, 1.0]])
    P1, V1 = integrate(P, V, U, dt, "semi_implicit")
    np.testing.assert_allclose(P1, [[1.07, 1.96, 2.9], [0.1, -0.79, 0.6]])
    np.testing.assert_allclose(V1, [[0.7, -0.4, -1.0], [1.0, 2.1, 1.0]])
    P1, V1 = integrate(P, V, U, dt, "zoh")
    np.testing.assert_allclose(P1, [[1.06, 1.98, 2.9], [0.1, -0.795, 0.55]])
    np.testing.assert_allclose(V1, [[0.7, -0.4, -1.0], [1.0, 2.1, 1.0]])


@pytest.mark.parametrize(
    ("method", "factor"),
    [("euler", lambda n: n * (n - 1) / 2), ("semi_implicit", lambda n: n * (n + 1) / 2)],
)
def test_constant_input_from_rest_closed_forms(method, factor):
    # P_n = U dt² Σ_{k<n} k (euler) or Σ_{k<=n} k (semi-implicit)
    U = np.array([[1.0, -2.0, 0.5], [3.0, 0.0, -1.0]])
    dt, n = 0.05, 40
    sim = DoubleIntegrator(np.zeros((2, 3)), method=method)
    for _ in range(n):
        P, V = sim.step(U, dt)
    np.testing.assert_allclose(P, U * dt * dt * factor(n), rtol=1e-12)
    np.testing.assert_allclose(V, U * dt * n, rtol=1e-12)
    assert sim.time == pytest.approx(n * dt)


def test_zoh_is_exact_for_piecewise_constant_input():
    rng = np.random.default_rng(0)
    P0, V0 = rng.normal(size=(2, 4)), rng.normal(size=(2, 4))
    U1, U2 = rng.normal(size=(2, 4)), rng.normal(size=(2, 4))
    sim = DoubleIntegrator(P0, V0)  # default method is the exact ZOH
    assert sim.method == "zoh"
    for _ in range(10):
        sim.step(U1, 0.03)
    for _ in range(7):
        P, V = sim.step(U2, 0.02)
    t1, t2 = 0.3, 0.14
    P1 = P0 + V0 * t1 + 0.5 * U1 * t1**2
    V1 = V0 + U1 * t1
    np.testing.assert_allclose(P, P1 + V1 * t2 + 0.5 * U2 * t2**2, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(V, V1 + U2 * t2, rtol=1e-12, atol=1e-13)


def test_state_is_not_aliased():
    P0 = np.zeros((2, 3))
    sim = DoubleIntegrator(P0)
    P, _ = sim.step(np.ones((2, 3)), 0.1)
    P[:] = 99.0
    P0[:] = 5.0
    np.testing.assert_allclose(sim.P, 0.005)
    sim.V[:] = 7.0
    np.testing.assert_allclose(sim.V, 0.1)
    assert sim.N == 3 and "zoh" in repr(sim)


def test_methods_listed():
    assert METHODS == ("euler", "semi_implicit", "zoh")


def test_bad_input_is_named():
    Z = np.zeros((2, 3))
    with pytest.raises(RangeError, match=r"method must be one of .*got 'zho'.*did you mean 'zoh'"):
        integrate(Z, Z, Z, 0.1, "zho")
    with pytest.raises(RangeError, match=r"method must be one of"):
        DoubleIntegrator(Z, method="rk4")
    with pytest.raises(RangeError, match=r"dt must be > 0.0, got 0\.0"):
        integrate(Z, Z, Z, 0.0)
    with pytest.raises(RangeError, match=r"dt must be > 0.0, got -0\.1"):
        DoubleIntegrator(Z).step(Z, -0.1)
    with pytest.raises(NonFiniteError, match="dt must be finite"):
        DoubleIntegrator(Z).step(Z, float("nan"))
    with pytest.raises(ShapeError, match=r"V must have the shape of P \(2, 3\), got .*\(2, 4\)"):
        integrate(Z, np.zeros((2, 4)), Z, 0.1)
    with pytest.raises(ShapeError, match=r"U must have shape \(2, any\), got shape \(3, 3\)"):
        integrate(Z, Z, np.zeros((3, 3)), 0.1)
    with pytest.raises(ShapeError, match=r"U must have the shape of P \(2, 3\), got .*\(2, 5\)"):
        integrate(Z, Z, np.zeros((2, 5)), 0.1)
    with pytest.raises(ShapeError, match=r"V0 must have the shape of P0"):
        DoubleIntegrator(Z, np.zeros((2, 2)))
    with pytest.raises(ShapeError, match=r"U must have shape \(2, 3\), got shape \(2, 2\)"):
        DoubleIntegrator(Z).step(np.zeros((2, 2)), 0.1)
    bad = Z.copy()
    bad[1, 1] = np.nan
    with pytest.raises(NonFiniteError, match=r"U must be finite, got nan at index \(1, 1\)"):
        DoubleIntegrator(Z).step(bad, 0.1)
    with pytest.raises(NonFiniteError, match="P0 must be finite"):
        DoubleIntegrator(bad)
    with pytest.raises(ShapeError, match=r"P must have shape \(2, any\)"):
        integrate(np.zeros(3), Z, Z, 0.1)
