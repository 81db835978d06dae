"""The uncoupled double-integrator formation law U of eq. (21) and each of its terms.

Each term is its own function of the formation variables (:mod:`formation.variables`), written
exactly as the paper with the errata of method-notes §F applied (eq. 15 uses Ṗ_b):

- :func:`U_H` eq. (9), :func:`U_G` eqs. (10, 12), :func:`U_gamma` eq. (14) — shape;
- :func:`U_s` eq. (15) — scale; :func:`U_g` eq. (16) — translation; :func:`U_theta` eq. (17) —
  rotation; :func:`U_u` eq. (20) — the uncoupling term.

:class:`FormationController` evaluates their sum, eq. (21), through an algebraically identical fused
form (method-notes §F, "verified nominal law"): with a = α_H k1H + α_G k1G,
b = α_H k2H + α_G k2G + k2s + k2θ, η = k1s e_s/s + θ̇² and ρ = k1θ e_θ - 2ṡθ̇/s (eq. 43),

    U = M P_db - a P - (b + k2g) V + (a g + b ġ - k1g e_g) 1ᵀ,
    M = α_H k1H H + α_H k2H Ḣ + α_G (k1G G + k2G Ġ) - η H - ρ S H,

which is one (2, 7) @ (7, N) product after a (4, N) @ (N, 7) product for the variables.
"""

from __future__ import annotations

import math
import warnings
from typing import NamedTuple

import numpy as np

from formation.errors import ConfigError, FormationError, HarnessWarning
from formation.gains import Gains
from formation.validation import as_array, check_scalar
from formation.variables import (
    COLLINEAR_COND,
    DesiredShape,
    FormationVariables,
    _check_scale,
    _compute,
    wrap_angle,
)

__all__ = [
    "U_G",
    "U_H",
    "FormationController",
    "FormationErrors",
    "U_g",
    "U_gamma",
    "U_s",
    "U_theta",
    "U_u",
]


# ---------------------------------------------------------------------------------------- terms
def U_H(fv: FormationVariables, gains: Gains) -> np.ndarray:
    """Shape term, eq. (9): k1H (H P_db - P_b) + k2H (Ḣ P_db - Ṗ_b) [m/s²], shape (2, N)."""
    return -gains.k1H * fv.E_gamma - gains.k2H * fv.E_gamma_dot


def U_G(fv: FormationVariables, gains: Gains) -> np.ndarray:
    """Affine correction, eqs. (10, 12): k1G (G P_db - P_b) + k2G (Ġ P_db - Ṗ_b) [m/s²], (2, N).

    Raises
    ------
    FormationError
        For a straight-line desired shape, where P_db⁺ of eq. (10) does not exist.
    """
    if fv.G is None or fv.G_dot is None:
        raise FormationError(
            "U_G (eq. 10) is undefined for a straight-line desired shape: P_db P_dbᵀ is singular"
        )
    return gains.k1G * (fv.G @ fv.P_db - fv.P_b) + gains.k2G * (fv.G_dot @ fv.P_db - fv.P_b_dot)


def U_gamma(fv: FormationVariables, gains: Gains) -> np.ndarray:
    """Shape controller, eq. (14): α_H U_H + α_G U_G [m/s²], shape (2, N).

    U_G is left out when ``gains.alphaG == 0`` or when the desired shape is a straight line
    (method-notes §F.11).
    """
    U = gains.alphaH * U_H(fv, gains)
    if gains.alphaG > 0.0 and fv.G is not None:
        U = U + gains.alphaG * U_G(fv, gains)
    return U


def U_s(fv: FormationVariables, gains: Gains, s_d: float = 1.0) -> np.ndarray:
    """Scale term, eq. (15) with erratum §F.1: -k1s e_s (1/s) H P_db - k2s Ṗ_b [m/s²], (2, N).

    e_s = s - s_d [-].
    """
    e_s = fv.s - s_d
    return -(gains.k1s * e_s / fv.s) * fv.HP_db - gains.k2s * fv.P_b_dot


def U_g(fv: FormationVariables, gains: Gains, g_d: object) -> np.ndarray:
    """Translation term, eq. (16): -k1g e_g 1ᵀ - k2g Ṗ [m/s²], (2, N); e_g = g - g_d [m].

    ``g_d`` (2,) [m] has no default: ``fv`` holds only the centred shape P_db, so the term
    cannot know the centroid of P_d that :class:`FormationController` defaults to.
    """
    e_g = fv.g - np.asarray(g_d, dtype=float)
    P_dot = fv.P_b_dot + fv.g_dot[:, None]
    return -gains.k1g * e_g[:, None] - gains.k2g * P_dot


def U_theta(fv: FormationVariables, gains: Gains, theta_d: float = 0.0) -> np.ndarray:
    """Rotation term, eq. (17): -k1θ e_θ S H P_db - k2θ Ṗ_b [m/s²], (2, N).

    e_θ = wrap(θ - θ_d) ∈ (-π, π] [rad].
    """
    e_theta = wrap_angle(fv.theta - theta_d)
    return -gains.k1theta * e_theta * fv.SHP_db - gains.k2theta * fv.P_b_dot


def U_u(fv: FormationVariables) -> np.ndarray:
    """Uncoupling term, eq. (20): -θ̇² H P_db + (2 ṡ θ̇ / s) S H P_db [m/s²], (2, N)."""
    return -(fv.theta_dot**2) * fv.HP_db + (2.0 * fv.s_dot * fv.theta_dot / fv.s) * fv.SHP_db


# --------------------------------------------------------------------------------------- errors
class FormationErrors(NamedTuple):
    """Control errors of a state and their rates (Sects. II–IV); an immutable named tuple.

    Attributes
    ----------
    gamma, gamma_dot : float
        Shape error γ (eq. 3) [m²] and γ̇ [m²/s].
    e_g, e_g_dot : ndarray (2,)
        Translation error g - g_d [m] and ġ [m/s].
    e_s, e_s_dot : float
        Scale error s - s_d [-] and ṡ [1/s].
    e_theta, e_theta_dot : float
        Orientation error wrap(θ - θ_d) ∈ (-π, π] [rad] and θ̇ [rad/s].
    """

    gamma: float
    e_g: np.ndarray
    e_s: float
    e_theta: float
    gamma_dot: float
    e_g_dot: np.ndarray
    e_s_dot: float
    e_theta_dot: float

    def as_dict(self) -> dict[str, float]:
        """Flat ``{name: float}`` (e_g split into e_g_x, e_g_y) for logging."""
        return {
            "gamma": self.gamma,
            "e_g_x": float(self.e_g[0]),
            "e_g_y": float(self.e_g[1]),
            "e_s": self.e_s,
            "e_theta": self.e_theta,
            "gamma_dot": self.gamma_dot,
            "e_g_x_dot": float(self.e_g_dot[0]),
            "e_g_y_dot": float(self.e_g_dot[1]),
            "e_s_dot": self.e_s_dot,
            "e_theta_dot": self.e_theta_dot,
        }


# ----------------------------------------------------------------------------------- controller
class FormationController:
    """The formation law U = U_γ + U_g + U_s + U_θ + U_u of eq. (21) for N double integrators.

    Parameters
    ----------
    desired_shape : array_like, shape (2, N)
        P_d [m]; only its centred form P_db = P_d K_b is used, so the target configuration is
        P_T = s_d R(θ_d) P_db + g_d 1ᵀ (eq. 2).
    gains : Gains
    coupled : bool
        ``True`` drops U_u: the earlier (coupled) law U_γ + U_g + U_s + U_θ, for comparison.
    g_d : array_like (2,), optional
        Desired centroid [m]. Default: the centroid of ``desired_shape``, so that
        ``FormationController(P_d, gains)`` targets P_d itself (P_T = P_d with the default s_d
        and θ_d); pass ``g_d`` to place the formation elsewhere.
    s_d : float
        Desired scale, > 0 [-].
    theta_d : float
        Desired orientation [rad].

    Notes
    -----
    For a straight-line desired shape (P_db P_dbᵀ singular) U_G is switched off with a
    :class:`~formation.errors.HarnessWarning`; it is never replaced by an SVD pseudo-inverse, which
    would break the uncoupling (method-notes §F.11).

    Calling the controller is not thread-safe: it reuses one (7, N) work buffer.
    """

    def __init__(
        self,
        desired_shape: object,
        gains: Gains,
        coupled: bool = False,
        *,
        g_d: object = None,
        s_d: float = 1.0,
        theta_d: float = 0.0,
    ) -> None:
        self._shape = DesiredShape(desired_shape)
        if not isinstance(coupled, bool):
            raise ConfigError(f"coupled must be True or False, got {coupled!r}")
        self._coupled = coupled
        shape = self._shape
        N = shape.N
        self._uses_UG = not shape.collinear
        if shape.collinear:
            warnings.warn(
                f"desired_shape is a straight line (cond(P_db P_dbᵀ) = {shape.cond:.3g} > "
                f"{COLLINEAR_COND:g}): U_G (eq. 10) is switched off (alphaG treated as 0)",
                HarnessWarning,
                stacklevel=2,
            )
        # B = [1/N, P_dbᵀ/c_s, (S P_db)ᵀ/c_s, P_db⁺]  (N, 7): [P; V] @ B gives g, h, G at once.
        B = np.zeros((N, 7))
        B[:, 0] = 1.0 / N
        B[:, 1:3] = shape.P_db.T / shape.c_s
        B[:, 3:5] = shape.SP_db.T / shape.c_s
        if shape.pinv is not None:
            B[:, 5:7] = shape.pinv
        self._B = B
        # work buffer rows: [P_db (2); 1ᵀ; P (2); V (2)]
        buf = np.empty((7, N))
        buf[0:2] = shape.P_db
        buf[2] = 1.0
        self._buf = buf
        self._state = buf[3:7]
        self._K = np.zeros((2, 7))
        self._Ke = np.zeros((4, 7))
        self._Ke[0, 3] = self._Ke[1, 4] = self._Ke[2, 5] = self._Ke[3, 6] = 1.0
        self.gains = gains
        self.g_d = shape.P_d.mean(axis=1) if g_d is None else g_d
        self.s_d = s_d
        self.theta_d = theta_d

    # ---------------------------------------------------------------- properties
    @property
    def N(self) -> int:
        """Number of robots."""
        return self._shape.N

    @property
    def desired_shape(self) -> np.ndarray:
        """P_d as given (read-only copy), (2, N) [m]."""
        return self._shape.P_d

    @property
    def shape(self) -> DesiredShape:
        """The precomputed desired shape (P_db, S P_db, c_s, P_db⁺)."""
        return self._shape

    @property
    def coupled(self) -> bool:
        """True when U_u is dropped (the coupled law)."""
        return self._coupled

    @property
    def uses_UG(self) -> bool:
        """False when U_G is off (straight-line desired shape or ``alphaG == 0``)."""
        return self._uses_UG and self._gains.alphaG > 0.0

    @property
    def gains(self) -> Gains:
        return self._gains

    @gains.setter
    def gains(self, gains: Gains) -> None:
        if not isinstance(gains, Gains):
            raise ConfigError(
                f"gains must be a formation.Gains, got {type(gains).__name__} "
                "(use Gains.from_dict for a mapping)"
            )
        self._gains = gains
        aG = gains.alphaG if self._uses_UG else 0.0
        self._c = (
            gains.alphaH * gains.k1H,
            gains.alphaH * gains.k2H,
            aG * gains.k1G,
            aG * gains.k2G,
            gains.alphaH * gains.k1H + aG * gains.k1G,  # a
            gains.alphaH * gains.k2H + aG * gains.k2G + gains.k2s + gains.k2theta,  # b
            gains.k1g,
            gains.k2g,
            gains.k1s,
            gains.k1theta,
        )

    @property
    def g_d(self) -> np.ndarray:
        """Desired centroid, (2,) [m]."""
        return np.array(self._g_d)

    @g_d.setter
    def g_d(self, value: object) -> None:
        arr = as_array("g_d", value, (2,))
        self._g_d = (float(arr[0]), float(arr[1]))

    @property
    def s_d(self) -> float:
        """Desired scale [-]."""
        return self._s_d

    @s_d.setter
    def s_d(self, value: float) -> None:
        self._s_d = check_scalar("s_d", value, low=0.0, low_open=True)

    @property
    def theta_d(self) -> float:
        """Desired orientation [rad]."""
        return self._theta_d

    @theta_d.setter
    def theta_d(self, value: float) -> None:
        self._theta_d = check_scalar("theta_d", value)

    def target_positions(self) -> np.ndarray:
        """P_T = s_d R(θ_d) P_db + g_d 1ᵀ, eq. (2) [m], shape (2, N)."""
        c, s = math.cos(self._theta_d), math.sin(self._theta_d)
        R = np.array([[c, -s], [s, c]])
        return self._s_d * (R @ self._shape.P_db) + np.array(self._g_d)[:, None]

    def variables(self, P: object, V: object) -> FormationVariables:
        """The formation variables of (P, V) for this desired shape (see formation.variables)."""
        shape = self._shape
        return _compute(shape.check_state("P", P), shape.check_state("V", V), shape)

    # ---------------------------------------------------------------- evaluation
    def _load(self, P: object, V: object) -> list[float]:
        """Copy P, V into the work buffer; return [P; V] @ B flattened (28 floats)."""
        N = self._shape.N
        if type(P) is not np.ndarray or P.shape != (2, N) or P.dtype != np.float64:
            P = self._shape.check_state("P", P)
        if type(V) is not np.ndarray or V.shape != (2, N) or V.dtype != np.float64:
            V = self._shape.check_state("V", V)
        st = self._state
        st[0:2] = P
        st[2:4] = V
        if not np.isfinite(st).all():
            as_array("P", P)
            as_array("V", V)
        return (st @ self._B).ravel().tolist()

    def _errors(self, c: list[float]) -> tuple:
        h1, h2 = c[1] + c[9], c[3] + c[11]
        hd1, hd2 = c[15] + c[23], c[17] + c[25]
        s2 = h1 * h1 + h2 * h2
        s = math.sqrt(s2)
        _check_scale(s)
        s_dot = (h1 * hd1 + h2 * hd2) / s  # eq. (18)
        theta_dot = (h1 * hd2 - h2 * hd1) / s2  # eq. (19)
        e_s = s - self._s_d
        e_theta = wrap_angle(math.atan2(h2, h1) - self._theta_d)
        return h1, h2, hd1, hd2, s, s_dot, theta_dot, e_s, e_theta

    def _control(self, c: list[float], e: tuple) -> np.ndarray:
        h1, h2, hd1, hd2, s, s_dot, theta_dot, e_s, e_theta = e
        aHk1, aHk2, aGk1, aGk2, a, b, k1g, k2g, k1s, k1t = self._c
        if self._coupled:
            eta = k1s * e_s / s
            rho = k1t * e_theta
        else:  # eq. (43) with erratum §F.3; U_u of eq. (20) enters through η and ρ
            eta = k1s * e_s / s + theta_dot * theta_dot
            rho = k1t * e_theta - 2.0 * s_dot * theta_dot / s
        c1 = aHk1 * h1 + aHk2 * hd1 - eta * h1 + rho * h2
        c2 = aHk1 * h2 + aHk2 * hd2 - eta * h2 - rho * h1
        gx, gy, gdx, gdy = c[0], c[7], c[14], c[21]
        K = self._K
        # M = c1 I + c2 S + α_G (k1G G + k2G Ġ); G = [[c5, c6], [c12, c13]], Ġ likewise + 14.
        K[0, 0] = c1 + aGk1 * c[5] + aGk2 * c[19]
        K[0, 1] = -c2 + aGk1 * c[6] + aGk2 * c[20]
        K[1, 0] = c2 + aGk1 * c[12] + aGk2 * c[26]
        K[1, 1] = c1 + aGk1 * c[13] + aGk2 * c[27]
        K[0, 2] = a * gx + b * gdx - k1g * (gx - self._g_d[0])
        K[1, 2] = a * gy + b * gdy - k1g * (gy - self._g_d[1])
        K[0, 3] = K[1, 4] = -a
        K[0, 5] = K[1, 6] = -(b + k2g)
        return K @ self._buf

    def _formation_errors(self, c: list[float], e: tuple) -> FormationErrors:
        h1, h2, hd1, hd2, _s, s_dot, theta_dot, e_s, e_theta = e
        gx, gy, gdx, gdy = c[0], c[7], c[14], c[21]
        Ke = self._Ke
        # rows: E_γ = P - g 1ᵀ - H P_db and Ė_γ = V - ġ 1ᵀ - Ḣ P_db (eq. 7)
        Ke[0, 0], Ke[0, 1], Ke[0, 2] = -h1, h2, -gx
        Ke[1, 0], Ke[1, 1], Ke[1, 2] = -h2, -h1, -gy
        Ke[2, 0], Ke[2, 1], Ke[2, 2] = -hd1, hd2, -gdx
        Ke[3, 0], Ke[3, 1], Ke[3, 2] = -hd2, -hd1, -gdy
        E = (Ke @ self._buf).reshape(2, -1)  # rows: vec(E_γ), vec(Ė_γ)
        gg, gd_ = (E @ E[0]).tolist()
        g_d = self._g_d
        return FormationErrors(
            0.5 * gg,
            np.array((gx - g_d[0], gy - g_d[1])),
            e_s,
            e_theta,
            gd_,
            np.array((gdx, gdy)),
            s_dot,
            theta_dot,
        )

    def __call__(self, P: object, V: object) -> np.ndarray:
        """The acceleration U of eq. (21) (eq. 42 with errata §F.2–3) [m/s²], shape (2, N).

        Parameters
        ----------
        P : array_like (2, N)
            Positions [m].
        V : array_like (2, N)
            Velocities [m/s].

        Raises
        ------
        ShapeError, NonFiniteError
            For arrays of the wrong shape or with NaN/inf.
        FormationError
            If the formation has collapsed (s <= 0).
        """
        c = self._load(P, V)
        return self._control(c, self._errors(c))

    def errors(self, P: object, V: object) -> FormationErrors:
        """γ, e_g, e_s, e_θ and their rates at (P, V)."""
        c = self._load(P, V)
        return self._formation_errors(c, self._errors(c))

    def evaluate(self, P: object, V: object) -> tuple[np.ndarray, FormationErrors]:
        """``(controller(P, V), controller.errors(P, V))`` sharing one evaluation."""
        c = self._load(P, V)
        e = self._errors(c)
        return self._control(c, e), self._formation_errors(c, e)

    def terms(self, P: object, V: object) -> dict[str, np.ndarray]:
        """Each term of eq. (21) separately (``U_gamma, U_g, U_s, U_theta, U_u``), for analysis.

        ``U_u`` is zeros when ``coupled``. Slower than calling the controller.
        """
        fv = self.variables(P, V)
        g = self._gains
        if not self._uses_UG:
            g = g.replace(alphaG=0.0)
        out = {
            "U_gamma": U_gamma(fv, g),
            "U_g": U_g(fv, g, self._g_d),
            "U_s": U_s(fv, g, self._s_d),
            "U_theta": U_theta(fv, g, self._theta_d),
            "U_u": np.zeros_like(fv.P_b) if self._coupled else U_u(fv),
        }
        return out

    def __repr__(self) -> str:
        return (
            f"FormationController(N={self.N}, coupled={self._coupled}, g_d={self._g_d}, "
            f"s_d={self._s_d}, theta_d={self._theta_d}, gains={self._gains!r})"
        )
