"""Formation variables of the paper and their rates (eqs. 3–8, 11, 13, 18–19).

Conventions (method-notes, top): positions are columns, P = [p_1 … p_N] (2, N) [m];
S = [[0, -1], [1, 0]] (counter-clockwise rotation by π/2) and H = [[h1, -h2], [h2, h1]] =
h1 I + h2 S = s R(θ). Every quantity that depends on the desired shape P_d only is computed once in
:class:`DesiredShape` (P_db, S P_db, c_s = tr(P_db P_dbᵀ), the right pseudo-inverse P_db⁺) so that
evaluating the variables of a formation is a few small matrix products.

Because P_db is centred, tr(P_b P_dbᵀ) = tr(P P_dbᵀ) and P_b P_db⁺ = P P_db⁺: h1, h2 and G are
linear in P (and their rates linear in V) without forming P_b.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from formation.errors import FormationError, ShapeError
from formation.validation import as_array

__all__ = ["DesiredShape", "FormationVariables", "S", "variables", "wrap_angle"]

#: The rotation by +π/2 of eq. (4), S = [(0, 1)ᵀ, (-1, 0)ᵀ] as columns.
S = np.array([[0.0, -1.0], [1.0, 0.0]])
S.setflags(write=False)

#: Below this scale the formation is treated as collapsed (θ and 1/s undefined) [-].
SCALE_MIN = 1e-9
#: Above this condition number of P_db P_dbᵀ the desired shape counts as a straight line.
COLLINEAR_COND = 1e10
#: Desired points closer than this fraction of the shape's RMS radius count as coincident.
COINCIDENT_TOL = 1e-9


def wrap_angle(angle: float) -> float:
    """Wrap an angle to (-π, π] [rad] (used for e_θ = θ - θ_d, method-notes §B)."""
    return math.pi - (math.pi - angle) % (2.0 * math.pi)


class DesiredShape:
    """The desired shape P_d and everything the law needs from it, precomputed (eqs. 4, 6, 10).

    Parameters
    ----------
    desired_shape : array_like, shape (2, N)
        P_d [m], N >= 3 robots, no two points coincident, not all on one point.

    Attributes
    ----------
    N : int
    P_db : ndarray (2, N)
        P_d K_b, eq. (6) [m].
    SP_db : ndarray (2, N)
        S P_db [m].
    c_s : float
        tr(P_db P_dbᵀ) = ‖P_db‖_F² [m²].
    pinv : ndarray (N, 2) or None
        P_db⁺ = P_dbᵀ (P_db P_dbᵀ)⁻¹ (eq. 10) [1/m]; ``None`` for a straight-line shape.
    collinear : bool
        True when P_db P_dbᵀ is singular (condition number > ``COLLINEAR_COND``): U_G undefined.
    cond : float
        Condition number of P_db P_dbᵀ.
    """

    __slots__ = ("N", "P_d", "P_db", "SP_db", "c_s", "collinear", "cond", "pinv")

    def __init__(self, desired_shape: object) -> None:
        P_d = as_array("desired_shape", desired_shape, (2, None))
        N = P_d.shape[1]
        if N < 3:
            raise ShapeError(
                f"desired_shape must have at least 3 robots (columns), got shape {P_d.shape}"
            )
        P_db = P_d - P_d.mean(axis=1, keepdims=True)
        c_s = float(np.sum(P_db * P_db))
        radius = math.sqrt(c_s / N)
        if not radius > 0.0:
            raise FormationError(
                "desired_shape has all its points at one place (tr(P_db P_dbᵀ) = 0); "
                "expected at least two distinct points"
            )
        diff = P_d[:, :, None] - P_d[:, None, :]
        dist = np.sqrt(np.sum(diff * diff, axis=0))
        dist[np.diag_indices(N)] = np.inf
        i, j = np.unravel_index(np.argmin(dist), dist.shape)
        if dist[i, j] <= COINCIDENT_TOL * radius:
            raise FormationError(
                f"desired_shape has coincident robots {min(i, j)} and {max(i, j)} "
                f"(distance {dist[i, j]:.3g} m); expected distinct points"
            )
        M = P_db @ P_db.T
        eig = np.linalg.eigvalsh(M)
        cond = float(eig[1] / eig[0]) if eig[0] > 0.0 else math.inf
        collinear = not cond <= COLLINEAR_COND
        self.N = N
        self.P_d = _frozen(P_d.copy())
        self.P_db = _frozen(P_db)
        self.SP_db = _frozen(S @ P_db)
        self.c_s = c_s
        self.cond = cond
        self.collinear = collinear
        self.pinv = None if collinear else _frozen(P_db.T @ np.linalg.inv(M))

    def check_state(self, name: str, value: object) -> np.ndarray:
        """Validate a (2, N) position/velocity array for this shape (named errors)."""
        arr = as_array(name, value, (2, None))
        if arr.shape[1] != self.N:
            raise ShapeError(
                f"{name} must have shape (2, {self.N}) to match desired_shape, "
                f"got shape {arr.shape}"
            )
        return arr


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class FormationVariables:
    """The formation variables of a state (P, V) relative to a desired shape, and their rates.

    Shapes: N robots; matrices (2, N) unless noted. Units: positions [m], rates per second.

    Attributes
    ----------
    g, g_dot : ndarray (2,)
        Centroid g = P 1/N and ġ [m, m/s] (Sect. I).
    P_b, P_b_dot : ndarray (2, N)
        P K_b and Ṗ_b, eq. (5).
    P_db, SP_db : ndarray (2, N)
        P_d K_b (eq. 6) and S P_db.
    c_s : float
        tr(P_db P_dbᵀ) [m²].
    h1, h2, h1_dot, h2_dot : float
        Eq. (4) and their rates ḣ1 = tr(Ṗ_b P_dbᵀ)/c_s, ḣ2 = tr(Ṗ_b (S P_db)ᵀ)/c_s [-, 1/s].
    H, H_dot : ndarray (2, 2)
        H = h1 I + h2 S (eq. 4, column convention) and Ḣ = ḣ1 I + ḣ2 S.
    s, s_dot : float
        Scale s = ‖H‖₂ = √(h1² + h2²) and ṡ, eq. (18) [-, 1/s].
    theta, theta_dot : float
        θ = atan2(h2, h1) ∈ (-π, π] and θ̇, eq. (19) [rad, rad/s].
    HP_db, SHP_db : ndarray (2, N)
        H P_db (eq. 23) and S H P_db [m].
    E_gamma, E_gamma_dot : ndarray (2, N)
        E_γ = P_b - H P_db (eq. 7) and Ė_γ = Ṗ_b - Ḣ P_db.
    gamma, gamma_dot : float
        γ = ½ tr(E_γᵀ E_γ) (eqs. 3, 8) [m²] and γ̇, eq. (26) [m²/s].
    G, G_dot : ndarray (2, 2) or None
        G = P_b P_db⁺ (eq. 11) and Ġ = Ṗ_b P_db⁺; ``None`` for a straight-line desired shape.
    E_GH, E_GH_dot : ndarray (2, N) or None
        E_GH = G P_db - H P_db (eq. 13) and its rate; ``None`` for a straight-line shape.
    """

    g: np.ndarray
    g_dot: np.ndarray
    P_b: np.ndarray
    P_b_dot: np.ndarray
    P_db: np.ndarray
    SP_db: np.ndarray
    c_s: float
    h1: float
    h2: float
    h1_dot: float
    h2_dot: float
    H: np.ndarray
    H_dot: np.ndarray
    s: float
    s_dot: float
    theta: float
    theta_dot: float
    HP_db: np.ndarray
    SHP_db: np.ndarray
    E_gamma: np.ndarray
    E_gamma_dot: np.ndarray
    gamma: float
    gamma_dot: float
    G: np.ndarray | None
    G_dot: np.ndarray | None
    E_GH: np.ndarray | None
    E_GH_dot: np.ndarray | None

    @property
    def N(self) -> int:
        return self.P_b.shape[1]


def _check_scale(s: float) -> None:
    if not s > SCALE_MIN:
        raise FormationError(
            f"formation scale s = {s:.3g} <= {SCALE_MIN:g}: the formation has collapsed (all "
            "robots coincident, or P_b orthogonal to P_db and S P_db), so θ and 1/s are "
            "undefined (Assumption 1 requires s > 0)"
        )


def _compute(P: np.ndarray, V: np.ndarray, shape: DesiredShape) -> FormationVariables:
    """All variables of :class:`FormationVariables` for validated P, V (2, N)."""
    P_db, SP_db, c_s = shape.P_db, shape.SP_db, shape.c_s
    g = P.mean(axis=1)
    g_dot = V.mean(axis=1)
    P_b = P - g[:, None]
    P_b_dot = V - g_dot[:, None]
    # eq. (4) and its derivative (method-notes §B)
    h1 = float(np.sum(P_b * P_db)) / c_s
    h2 = float(np.sum(P_b * SP_db)) / c_s
    h1_dot = float(np.sum(P_b_dot * P_db)) / c_s
    h2_dot = float(np.sum(P_b_dot * SP_db)) / c_s
    s2 = h1 * h1 + h2 * h2
    s = math.sqrt(s2)
    _check_scale(s)
    theta = math.atan2(h2, h1)
    s_dot = (h1 * h1_dot + h2 * h2_dot) / s  # eq. (18)
    theta_dot = (h1 * h2_dot - h2 * h1_dot) / s2  # eq. (19)
    H = np.array([[h1, -h2], [h2, h1]])
    H_dot = np.array([[h1_dot, -h2_dot], [h2_dot, h1_dot]])
    HP_db = h1 * P_db + h2 * SP_db  # eq. (23)
    SHP_db = h1 * SP_db - h2 * P_db
    HdP_db = h1_dot * P_db + h2_dot * SP_db  # eq. (24)
    E_gamma = P_b - HP_db  # eq. (7)
    E_gamma_dot = P_b_dot - HdP_db
    gamma = 0.5 * float(np.sum(E_gamma * E_gamma))  # eq. (8)
    # eq. (26): γ̇ = tr(P_bᵀ Ṗ_b - P_dbᵀ Ḣᵀ P_b)
    gamma_dot = float(np.sum(P_b * P_b_dot)) - float(np.sum(HdP_db * P_b))
    if shape.pinv is None:
        G = G_dot = E_GH = E_GH_dot = None
    else:
        G = P @ shape.pinv  # eq. (11); P K_b P_db⁺ = P P_db⁺
        G_dot = V @ shape.pinv
        E_GH = G @ P_db - HP_db  # eq. (13)
        E_GH_dot = G_dot @ P_db - HdP_db
    return FormationVariables(
        g=g,
        g_dot=g_dot,
        P_b=P_b,
        P_b_dot=P_b_dot,
        P_db=P_db,
        SP_db=SP_db,
        c_s=c_s,
        h1=h1,
        h2=h2,
        h1_dot=h1_dot,
        h2_dot=h2_dot,
        H=H,
        H_dot=H_dot,
        s=s,
        s_dot=s_dot,
        theta=theta,
        theta_dot=theta_dot,
        HP_db=HP_db,
        SHP_db=SHP_db,
        E_gamma=E_gamma,
        E_gamma_dot=E_gamma_dot,
        gamma=gamma,
        gamma_dot=gamma_dot,
        G=G,
        G_dot=G_dot,
        E_GH=E_GH,
        E_GH_dot=E_GH_dot,
    )


def variables(P: object, V: object, desired_shape: object | DesiredShape) -> FormationVariables:
    """Formation variables and rates of positions ``P`` and velocities ``V`` (eqs. 3–8, 11, 13,
    18–19).

    Parameters
    ----------
    P : array_like, shape (2, N)
        Robot positions [m].
    V : array_like, shape (2, N)
        Robot velocities Ṗ [m/s].
    desired_shape : array_like (2, N) or DesiredShape
        P_d [m] (only its centred form P_db matters).

    Returns
    -------
    FormationVariables

    Raises
    ------
    ShapeError, NonFiniteError
        For arrays of the wrong shape (or that disagree in N) or with NaN/inf.
    FormationError
        For a degenerate desired shape or a collapsed formation (s <= 0).
    """
    shape = (
        desired_shape if isinstance(desired_shape, DesiredShape) else DesiredShape(desired_shape)
    )
    P = shape.check_state("P", P)
    V = shape.check_state("V", V)
    return _compute(P, V, shape)
