"""The GRITSbot unicycle: constants, differential-drive conversion, saturation, Euler integration.

The constants are those of the Robotarium's V1 simulator (robotarium-api.md §1.3).  Every
function works on all robots at once: poses are ``(3, N)`` ``[x; y; θ]`` [m, m, rad], unicycle
commands ``(2, N)`` ``[v; ω]`` [m/s, rad/s], wheel speeds ``(2, N)`` ``[φ̇_L; φ̇_R]`` [rad/s].

The arithmetic follows the reference simulator's order of operations so that results agree to
the last bit where the reference computes the same quantity.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BASE_LENGTH",
    "BOUNDARIES",
    "COLLISION_DIAMETER",
    "COLLISION_OFFSET",
    "MAX_ANGULAR_VELOCITY",
    "MAX_LINEAR_VELOCITY",
    "MAX_WHEEL_VELOCITY",
    "ROBOT_DIAMETER",
    "ROBOT_RADIUS",
    "TIME_STEP",
    "WHEEL_RADIUS",
    "clamp_uni",
    "integrate_unicycle",
    "threshold_wheels",
    "uni_to_wheels",
    "wheels_to_uni",
]

#: Control period of the Robotarium [s].
TIME_STEP = 0.033
#: Arena as ``(x_min, y_min, width, height)`` [m] (the V1 ``boundaries`` layout).
BOUNDARIES = (-1.6, -1.0, 3.2, 2.0)
#: GRITSbot body diameter [m] (also the 2020 collision distance between centres).
ROBOT_DIAMETER = 0.11
#: GRITSbot body radius [m].
ROBOT_RADIUS = ROBOT_DIAMETER / 2
#: Wheel radius r [m].
WHEEL_RADIUS = 0.016
#: Axle (base) length L [m].
BASE_LENGTH = 0.105
#: Linear speed limit [m/s].
MAX_LINEAR_VELOCITY = 0.2
#: Angular speed limit 2·(r/d)·(v_max/r) [rad/s]; V1 uses the body diameter d, not L.
MAX_ANGULAR_VELOCITY = 2 * (WHEEL_RADIUS / ROBOT_DIAMETER) * (MAX_LINEAR_VELOCITY / WHEEL_RADIUS)
#: Wheel speed limit v_max / r [rad/s] (12.5).
MAX_WHEEL_VELOCITY = MAX_LINEAR_VELOCITY / WHEEL_RADIUS
#: Current-master collision test: diameter between offset centres [m].
COLLISION_DIAMETER = 0.135
#: Current-master collision test: forward offset of each robot's centre [m].
COLLISION_OFFSET = 0.025


def uni_to_wheels(
    dxu: np.ndarray, wheel_radius: float = WHEEL_RADIUS, base_length: float = BASE_LENGTH
) -> np.ndarray:
    """Unicycle commands to wheel speeds, φ̇_L = (2v − Lω)/(2r), φ̇_R = (2v + Lω)/(2r).

    Parameters
    ----------
    dxu : (2, N) array
        ``[v; ω]`` [m/s; rad/s].
    wheel_radius, base_length : float
        r and L [m].

    Returns
    -------
    (2, N) array
        ``[φ̇_L; φ̇_R]`` [rad/s].
    """
    r, l = wheel_radius, base_length
    v2, lw = 2 * dxu[0, :], l * dxu[1, :]
    left = 1 / (2 * r) * (v2 - lw)
    right = 1 / (2 * r) * (v2 + lw)
    out = np.empty((2, left.shape[0]), dtype=np.result_type(left, right))  # np.vstack's result
    out[0] = left
    out[1] = right
    return out


def wheels_to_uni(
    dxdd: np.ndarray, wheel_radius: float = WHEEL_RADIUS, base_length: float = BASE_LENGTH
) -> np.ndarray:
    """Wheel speeds to unicycle commands, v = r(φ̇_L + φ̇_R)/2, ω = r(φ̇_R − φ̇_L)/L.

    Parameters
    ----------
    dxdd : (2, N) array
        ``[φ̇_L; φ̇_R]`` [rad/s].

    Returns
    -------
    (2, N) array
        ``[v; ω]`` [m/s; rad/s].
    """
    r, l = wheel_radius, base_length
    return np.vstack((r / 2 * (dxdd[0, :] + dxdd[1, :]), r / l * (dxdd[1, :] - dxdd[0, :])))


def threshold_wheels(
    dxu: np.ndarray,
    max_wheel_velocity: float = MAX_WHEEL_VELOCITY,
    wheel_radius: float = WHEEL_RADIUS,
    base_length: float = BASE_LENGTH,
    *,
    wheels: np.ndarray | None = None,
) -> np.ndarray:
    """Per-wheel saturation (the Robotarium's current rule): clip each wheel to ±φ̇_max.

    Each wheel is clipped independently, which does not keep the commanded arc.  Robots whose
    two wheels are both within the limit keep their command exactly (no round trip through the
    wheel speeds, so no rounding change).

    Parameters
    ----------
    dxu : (2, N) array
        ``[v; ω]`` [m/s; rad/s].
    max_wheel_velocity : float
        φ̇_max [rad/s].
    wheels : (2, N) array, optional
        ``uni_to_wheels(dxu)`` when the caller has it already.

    Returns
    -------
    (2, N) array
        The saturated ``[v; ω]`` (a new array).
    """
    dxdd = uni_to_wheels(dxu, wheel_radius, base_length) if wheels is None else wheels
    over = np.abs(dxdd) > max_wheel_velocity
    out = np.array(dxu, dtype=float, copy=True)
    if over.any():
        cols = np.any(over, axis=0)
        clipped = np.where(over, max_wheel_velocity * np.sign(dxdd), dxdd)[:, cols]
        out[:, cols] = wheels_to_uni(clipped, wheel_radius, base_length)
    return out


def clamp_uni(
    dxu: np.ndarray,
    max_linear_velocity: float = MAX_LINEAR_VELOCITY,
    max_angular_velocity: float = MAX_ANGULAR_VELOCITY,
) -> np.ndarray:
    """The 2020 rule: clamp |v| ≤ v_max and |ω| ≤ ω_max independently.

    Parameters
    ----------
    dxu : (2, N) array
        ``[v; ω]`` [m/s; rad/s].

    Returns
    -------
    (2, N) array
        The clamped command (a new array; the caller's array is not modified).
    """
    out = np.array(dxu, dtype=float, copy=True)
    np.clip(out[0], -max_linear_velocity, max_linear_velocity, out=out[0])
    np.clip(out[1], -max_angular_velocity, max_angular_velocity, out=out[1])
    return out


def integrate_unicycle(
    poses: np.ndarray,
    dxu: np.ndarray,
    dt: float = TIME_STEP,
    *,
    trig: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """One forward-Euler unicycle step with the pre-update heading, then θ wrapped to (−π, π].

    x ← x + dt·cos θ·v,  y ← y + dt·sin θ·v,  θ ← atan2(sin(θ + dt·ω), cos(θ + dt·ω)).

    Parameters
    ----------
    poses : (3, N) array
        ``[x; y; θ]`` [m; m; rad].
    dxu : (2, N) array
        ``[v; ω]`` [m/s; rad/s].
    dt : float
        Time step [s].
    trig : ((N,), (N,)) arrays, optional
        ``(np.cos(θ), np.sin(θ))`` of ``poses`` when the caller has them already (the
        Robotarium's step computes them for its collision check).

    Returns
    -------
    (3, N) array
        The new poses (a new array).
    """
    out = np.empty_like(poses, dtype=float)
    theta = poses[2, :]
    cos, sin = (np.cos(theta), np.sin(theta)) if trig is None else trig
    out[0, :] = poses[0, :] + dt * cos * dxu[0, :]
    out[1, :] = poses[1, :] + dt * sin * dxu[0, :]
    th = theta + dt * dxu[1, :]
    out[2, :] = np.arctan2(np.sin(th), np.cos(th))
    return out
