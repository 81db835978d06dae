"""The double-integrator robot model of eq. (1): ṗ_i = v_i, v̇_i = u_i, and its discrete steps.

Three one-step integrators for an input U held constant over the step (zero-order hold), chosen by
name:

- ``"euler"`` (forward Euler): P' = P + V dt, V' = V + U dt;
- ``"semi_implicit"`` (symplectic Euler): V' = V + U dt, P' = P + V' dt;
- ``"zoh"`` (exact for a held U): P' = P + V dt + ½ U dt², V' = V + U dt.

All arrays are (2, N) [m, m/s, m/s²]; dt in [s]. No harness imports.
"""

from __future__ import annotations

import numpy as np

from formation.errors import ShapeError
from formation.validation import as_array, check_choice, check_scalar

__all__ = ["METHODS", "DoubleIntegrator", "integrate"]

#: Names accepted by :func:`integrate` and :class:`DoubleIntegrator`.
METHODS = ("euler", "semi_implicit", "zoh")


def _step(
    P: np.ndarray, V: np.ndarray, U: np.ndarray, dt: float, method: str
) -> tuple[np.ndarray, np.ndarray]:
    V_new = V + dt * U
    if method == "zoh":
        P_new = P + dt * V + (0.5 * dt * dt) * U
    elif method == "semi_implicit":
        P_new = P + dt * V_new
    else:
        P_new = P + dt * V
    return P_new, V_new


def _check_states(P: object, V: object, U: object | None) -> tuple[np.ndarray, ...]:
    P = as_array("P", P, (2, None))
    V = as_array("V", V, (2, None))
    if V.shape != P.shape:
        raise ShapeError(f"V must have the shape of P {P.shape}, got shape {V.shape}")
    if U is None:
        return P, V
    U = as_array("U", U, (2, None))
    if U.shape != P.shape:
        raise ShapeError(f"U must have the shape of P {P.shape}, got shape {U.shape}")
    return P, V, U


def integrate(
    P: object, V: object, U: object, dt: float, method: str = "zoh"
) -> tuple[np.ndarray, np.ndarray]:
    """One step of eq. (1) with U held over ``dt``.

    Parameters
    ----------
    P, V, U : array_like, shape (2, N)
        Positions [m], velocities [m/s] and accelerations [m/s²].
    dt : float
        Step [s], > 0.
    method : {"euler", "semi_implicit", "zoh"}

    Returns
    -------
    (P_new, V_new) : tuple of ndarray (2, N)
    """
    P, V, U = _check_states(P, V, U)
    dt = check_scalar("dt", dt, low=0.0, low_open=True)
    method = check_choice("method", method, METHODS)
    return _step(P, V, U, dt, method)


class DoubleIntegrator:
    """N planar double integrators (eq. 1) with state (P, V) and a named integrator.

    Parameters
    ----------
    P0 : array_like (2, N)
        Initial positions [m].
    V0 : array_like (2, N), optional
        Initial velocities [m/s]; zeros (at rest) by default.
    method : {"euler", "semi_implicit", "zoh"}
        Integrator used by :meth:`step` (default: the exact zero-order hold).
    """

    def __init__(self, P0: object, V0: object | None = None, method: str = "zoh") -> None:
        P = as_array("P0", P0, (2, None))
        if V0 is None:
            V = np.zeros_like(P)
        else:
            V = as_array("V0", V0, (2, None))
            if V.shape != P.shape:
                raise ShapeError(f"V0 must have the shape of P0 {P.shape}, got shape {V.shape}")
        self._P = P.copy()
        self._V = V.copy()
        self.method = method
        self.time = 0.0

    @property
    def method(self) -> str:
        return self._method

    @method.setter
    def method(self, value: str) -> None:
        self._method = check_choice("method", value, METHODS)

    @property
    def N(self) -> int:
        return self._P.shape[1]

    @property
    def P(self) -> np.ndarray:
        """Positions (2, N) [m] (a copy)."""
        return self._P.copy()

    @property
    def V(self) -> np.ndarray:
        """Velocities (2, N) [m/s] (a copy)."""
        return self._V.copy()

    def step(self, U: object, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt`` [s] with acceleration U (2, N) [m/s²] held; return copies (P, V)."""
        N = self._P.shape[1]
        if type(U) is not np.ndarray or U.shape != (2, N) or U.dtype != np.float64:
            U = as_array("U", U, (2, None))
            if U.shape != self._P.shape:
                raise ShapeError(f"U must have shape {self._P.shape}, got shape {U.shape}")
        elif not np.isfinite(U).all():
            as_array("U", U)
        if type(dt) is not float or not dt > 0.0 or dt == float("inf"):
            dt = check_scalar("dt", dt, low=0.0, low_open=True)
        self._P, self._V = _step(self._P, self._V, U, dt, self._method)
        self.time += dt
        return self._P.copy(), self._V.copy()

    def __repr__(self) -> str:
        return f"DoubleIntegrator(N={self.N}, method={self._method!r}, time={self.time:.6g})"
