"""Single-integrator ↔ unicycle mappings: names and defaults of ``rps.utilities.transformations``.

Conventions: single-integrator (SI) velocities ``dxi`` and positions are ``(2, N)`` [m/s], [m];
unicycle poses ``(3, N)`` [x; y; θ] in [m, m, rad]; unicycle commands ``(2, N)`` [v; ω] in
[m/s, rad/s].  Every factory validates its parameters once and returns a closure that validates
its arrays; inputs are never modified.
"""

from __future__ import annotations

import numpy as np

from harness.utilities._checks import _gain, _rows, _same_columns

try:  # the ufunc np.clip applies to float arrays with both bounds (numpy >= 2), without its
    from numpy._core.umath import clip as _clip  # Python-level dispatch
except ImportError:  # pragma: no cover - other numpy layouts
    _clip = np.clip

__all__ = [
    "create_si_to_uni_dynamics",
    "create_si_to_uni_dynamics_with_backwards_motion",
    "create_si_to_uni_mapping",
    "create_uni_to_si_dynamics",
    "create_uni_to_si_mapping",
]


# -- vectorised kernels (no validation; used by the barrier certificates and controllers) ------
def _si_to_uni_dyn(dxi: np.ndarray, theta: np.ndarray, gain: float, limit: float) -> np.ndarray:
    """Heading-error mapping: v = k·(cos θ u_x + sin θ u_y), ω = ω_lim·atan2(e⊥·u, v)/(π/2).

    ``dxi`` (2, N) [m/s], ``theta`` (N,) [rad] → (2, N) [v; ω].
    """
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty((2, dxi.shape[1]))
    out[0] = gain * (c * dxi[0] + s * dxi[1])
    out[1] = limit * np.arctan2(-s * dxi[0] + c * dxi[1], out[0]) / (np.pi / 2)
    return out


def _si_to_uni_backwards(dxi: np.ndarray, theta: np.ndarray, gain: float, limit: float):
    """As :func:`_si_to_uni_dyn`, but a robot reverses when the target direction lies behind it.

    With ψ = wrap(atan2(u_y, u_x) − θ): |ψ| < π/2 → effective heading θ, sign +1; otherwise
    θ + π, sign −1.  v = sign·k·(e_fwd·u), ω = ω_lim·atan2(e_perp·u, k·e_fwd·u)/(π/2), with
    e_fwd, e_perp the unit vectors along/left of the effective heading.
    """
    psi = np.arctan2(dxi[1], dxi[0]) - theta
    psi = np.arctan2(np.sin(psi), np.cos(psi))
    forward = (psi > -np.pi / 2) & (psi < np.pi / 2)
    sign = np.where(forward, 1.0, -1.0)
    c, s = sign * np.cos(theta), sign * np.sin(theta)  # e_fwd of the effective heading
    along = gain * (c * dxi[0] + s * dxi[1])
    out = np.empty((2, dxi.shape[1]))
    out[0] = sign * along
    out[1] = limit * np.arctan2(-s * dxi[0] + c * dxi[1], along) / (np.pi / 2)
    return out


def _si_to_uni_projection(dxi: np.ndarray, theta: np.ndarray, l: float, limit: float):
    """Inverse of the near-identity diffeomorphism: v = e_fwd·u, ω = (e_perp·u)/l, |ω| ≤ limit.

    ``dxi`` (2, N) velocity of the point at distance ``l`` [m] ahead → (2, N) [v; ω].
    """
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty((2, dxi.shape[1]))
    out[0] = c * dxi[0] + s * dxi[1]
    out[1] = (1 / l) * (-s * dxi[0] + c * dxi[1])
    _clip(out[1], -limit, limit, out=out[1])  # np.clip(out[1], -limit, limit, out=out[1])
    return out


def _uni_to_si_points(poses: np.ndarray, l: float) -> np.ndarray:
    """p = (x + l cos θ, y + l sin θ): (3, N) poses → (2, N) projected points [m]."""
    out = np.empty((2, poses.shape[1]))
    out[0] = poses[0] + l * np.cos(poses[2])
    out[1] = poses[1] + l * np.sin(poses[2])
    return out


def _uni_to_si_dyn(dxu: np.ndarray, theta: np.ndarray, l: float) -> np.ndarray:
    """ṗ = R(θ)·diag(1, l)·[v; ω]: (2, N) unicycle commands → (2, N) point velocities [m/s]."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty((2, dxu.shape[1]))
    out[0] = c * dxu[0] - l * s * dxu[1]
    out[1] = s * dxu[0] + l * c * dxu[1]
    return out


def _checked_pair(where: str, a_name: str, a, rows_a: int, b_name: str, b, rows_b: int):
    a = _rows(where, a_name, a, rows_a)
    b = _rows(where, b_name, b, rows_b)
    _same_columns(where, a_name, a, b_name, b)
    return a, b


# -- public factories ----------------------------------------------------------------------------
def create_si_to_uni_dynamics(linear_velocity_gain=1, angular_velocity_limit=np.pi):
    """SI → unicycle mapping by heading error (rps V1 and V2).

    v = k·(cos θ u_x + sin θ u_y),  ω = ω_lim·atan2(−sin θ u_x + cos θ u_y, v)/(π/2).

    Parameters
    ----------
    linear_velocity_gain : float > 0
    angular_velocity_limit : float >= 0 [rad/s]
        ω at a 90° heading error (targets behind the robot give up to 2·ω_lim).

    Returns
    -------
    si_to_uni_dyn(dxi (2, N), poses (3, N)) -> dxu (2, N)
    """
    where = "create_si_to_uni_dynamics"
    k = _gain(where, "linear_velocity_gain", linear_velocity_gain)
    lim = _gain(where, "angular_velocity_limit", angular_velocity_limit, positive=False)

    def si_to_uni_dyn(dxi, poses):
        dxi, poses = _checked_pair("si_to_uni_dyn", "dxi", dxi, 2, "poses", poses, 3)
        return _si_to_uni_dyn(dxi, poses[2], k, lim)

    return si_to_uni_dyn


def create_si_to_uni_dynamics_with_backwards_motion(
    linear_velocity_gain=1, angular_velocity_limit=np.pi
):
    """SI → unicycle mapping that reverses when that needs less rotation.

    rps V1 returns the forward-only mapping here despite the name; this implements the documented
    behaviour (as rps V2 does), see docs/utilities.md.

    Returns
    -------
    si_to_uni_dyn(dxi (2, N), poses (3, N)) -> dxu (2, N)
    """
    where = "create_si_to_uni_dynamics_with_backwards_motion"
    k = _gain(where, "linear_velocity_gain", linear_velocity_gain)
    lim = _gain(where, "angular_velocity_limit", angular_velocity_limit, positive=False)

    def si_to_uni_dyn(dxi, poses):
        dxi, poses = _checked_pair("si_to_uni_dyn", "dxi", dxi, 2, "poses", poses, 3)
        return _si_to_uni_backwards(dxi, poses[2], k, lim)

    return si_to_uni_dyn


def create_si_to_uni_mapping(projection_distance=0.05, angular_velocity_limit=np.pi):
    """Near-identity diffeomorphism (point at ``projection_distance`` ahead of the wheel axle).

    State map p = (x + l cos θ, y + l sin θ); inverse dynamics v = cos θ u_x + sin θ u_y,
    ω = (−sin θ u_x + cos θ u_y)/l, then ω clipped to ±``angular_velocity_limit`` (V1; pass
    ``np.inf`` for V2's unclipped mapping).

    Parameters
    ----------
    projection_distance : float > 0 [m]
    angular_velocity_limit : float >= 0 [rad/s]

    Returns
    -------
    (si_to_uni_dyn(dxi (2, N), poses (3, N)) -> dxu (2, N),
     uni_to_si_states(poses (3, N)) -> points (2, N))
    """
    where = "create_si_to_uni_mapping"
    l = _gain(where, "projection_distance", projection_distance)
    if angular_velocity_limit == np.inf:
        lim = np.inf
    else:
        lim = _gain(where, "angular_velocity_limit", angular_velocity_limit, positive=False)

    def si_to_uni_dyn(dxi, poses):
        dxi, poses = _checked_pair("si_to_uni_dyn", "dxi", dxi, 2, "poses", poses, 3)
        return _si_to_uni_projection(dxi, poses[2], l, lim)

    def uni_to_si_states(poses):
        poses = _rows("uni_to_si_states", "poses", poses, 3)
        return _uni_to_si_points(poses, l)

    return si_to_uni_dyn, uni_to_si_states


def create_uni_to_si_dynamics(projection_distance=0.05):
    """Forward map of the diffeomorphism: ṗ_x = v cos θ − l ω sin θ, ṗ_y = v sin θ + l ω cos θ.

    Returns
    -------
    uni_to_si_dyn(dxu (2, N), poses (3, N)) -> dxi (2, N) [m/s]
    """
    l = _gain("create_uni_to_si_dynamics", "projection_distance", projection_distance)

    def uni_to_si_dyn(dxu, poses):
        dxu, poses = _checked_pair("uni_to_si_dyn", "dxu", dxu, 2, "poses", poses, 3)
        return _uni_to_si_dyn(dxu, poses[2], l)

    return uni_to_si_dyn


def create_uni_to_si_mapping(projection_distance=0.05):
    """V2: the forward map plus the inverse state map (p → unicycle position).

    Returns
    -------
    (uni_to_si_dyn(dxu (2, N), poses (3, N)) -> dxi (2, N),
     si_to_uni_states(uni_states (3, N), si_states (2, N)) -> positions (2, N)),
    the second being p − l·(cos θ, sin θ).
    """
    l = _gain("create_uni_to_si_mapping", "projection_distance", projection_distance)

    def uni_to_si_dyn(dxu, poses):
        dxu, poses = _checked_pair("uni_to_si_dyn", "dxu", dxu, 2, "poses", poses, 3)
        return _uni_to_si_dyn(dxu, poses[2], l)

    def si_to_uni_states(uni_states, si_states):
        uni_states, si_states = _checked_pair(
            "si_to_uni_states", "uni_states", uni_states, 3, "si_states", si_states, 2
        )
        out = np.empty((2, si_states.shape[1]))
        out[0] = si_states[0] - l * np.cos(uni_states[2])
        out[1] = si_states[1] - l * np.sin(uni_states[2])
        return out

    return uni_to_si_dyn, si_to_uni_states
