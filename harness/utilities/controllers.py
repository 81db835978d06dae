"""Position and pose controllers (the names and defaults of ``rps.utilities.controllers``).

Poses ``(3, N)`` [x; y; θ] in [m, m, rad], positions ``(2, N)`` [m], SI commands ``(2, N)`` [m/s],
unicycle commands ``(2, N)`` [v; ω] in [m/s, rad/s].  All laws are vectorised over robots; inputs
are never modified.  Differences from rps are listed in docs/utilities.md.
"""

from __future__ import annotations

import numpy as np

from harness.utilities._checks import _gain, _rows, _same_columns
from harness.utilities.transformations import (
    _si_to_uni_dyn,
    _si_to_uni_projection,
    _uni_to_si_points,
)

__all__ = [
    "create_clf_unicycle_pose_controller",
    "create_clf_unicycle_position_controller",
    "create_hybrid_unicycle_pose_controller",
    "create_pose_controller_clf",
    "create_pose_controller_hybrid",
    "create_pose_parking_controller_clf",
    "create_pose_parking_controller_hybrid",
    "create_si_position_controller",
    "create_uni_position_controller",
]


_NO_STATE = np.empty([0, 0])  # rps's default: every robot starts approaching


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.arctan2(np.sin(a), np.cos(a))


def _pair(where, a_name, a, rows_a, b_name, b, rows_b):
    a = _rows(where, a_name, a, rows_a)
    b = _rows(where, b_name, b, rows_b)
    _same_columns(where, a_name, a, b_name, b)
    return a, b


def _clip_norm(u: np.ndarray, limit: float) -> np.ndarray:
    """Scale each column with ‖u_i‖ > limit to norm ``limit`` (rps's rule: u·limit/‖u‖)."""
    norms = np.sqrt(u[0] * u[0] + u[1] * u[1])
    big = norms > limit
    if np.any(big):
        u = u.copy()
        u[:, big] *= limit / norms[big]
    return u


def create_si_position_controller(
    x_velocity_gain=1, y_velocity_gain=1, velocity_magnitude_limit=0.15
):
    """Proportional SI controller u = diag(k_x, k_y)(p_goal − p), column norms ≤ the limit.

    (rps V2 changed the default gains to 0.8; this name keeps V1's defaults.)

    Returns
    -------
    si_position_controller(xi (2, N), positions (2, N)) -> (2, N) [m/s]
    """
    where = "create_si_position_controller"
    kx = _gain(where, "x_velocity_gain", x_velocity_gain)
    ky = _gain(where, "y_velocity_gain", y_velocity_gain)
    lim = _gain(where, "velocity_magnitude_limit", velocity_magnitude_limit, positive=False)

    def si_position_controller(xi, positions):
        xi, positions = _pair("si_position_controller", "xi", xi, 2, "positions", positions, 2)
        u = np.empty_like(xi)
        u[0] = kx * (positions[0] - xi[0])
        u[1] = ky * (positions[1] - xi[1])
        return _clip_norm(u, lim)

    return si_position_controller


def create_clf_unicycle_position_controller(linear_velocity_gain=0.8, angular_velocity_gain=3):
    """CLF position controller: with e = p_goal − p, d = ‖e‖, φ = atan2(e_y, e_x),
    v = k_v d cos(φ − θ), ω = k_ω d sin(φ − θ).

    Returns
    -------
    position_uni_clf_controller(states (3, N), positions (2, N)) -> (2, N) [v; ω]
    """
    where = "create_clf_unicycle_position_controller"
    kv = _gain(where, "linear_velocity_gain", linear_velocity_gain, positive=False)
    kw = _gain(where, "angular_velocity_gain", angular_velocity_gain, positive=False)

    def position_uni_clf_controller(states, positions):
        states, positions = _pair(
            "position_uni_clf_controller", "states", states, 3, "positions", positions, 2
        )
        e = positions - states[:2]
        phi = np.arctan2(e[1], e[0])
        dist = np.sqrt(e[0] * e[0] + e[1] * e[1])
        out = np.empty((2, states.shape[1]))
        out[0] = kv * dist * np.cos(phi - states[2])
        out[1] = kw * dist * np.sin(phi - states[2])
        return out

    return position_uni_clf_controller


def _clf_pose(states, poses, gamma, k, h):
    """CLF pose law: t = R(−θ_g)(p_g − p), e = ‖t‖, θ̃ = atan2(t_y, t_x), α = wrap(θ̃ − (θ − θ_g));
    v = γ e cos α, ω = kα + γ cos α·sinc(α)·(α + hθ̃)  (sinc(α) = sin α/α, 1 at α = 0)."""
    cg, sg = np.cos(poses[2]), np.sin(poses[2])
    dx, dy = poses[0] - states[0], poses[1] - states[1]
    tx = cg * dx + sg * dy
    ty = -sg * dx + cg * dy
    e = np.sqrt(tx * tx + ty * ty)
    theta = np.arctan2(ty, tx)
    alpha = _wrap(theta - (states[2] - poses[2]))
    ca = np.cos(alpha)
    out = np.empty((2, states.shape[1]))
    out[0] = gamma * e * ca
    out[1] = k * alpha + gamma * (ca * np.sinc(alpha / np.pi)) * (alpha + h * theta)
    return out


def create_clf_unicycle_pose_controller(
    approach_angle_gain=1, desired_angle_gain=2.7, rotation_error_gain=1
):
    """CLF pose controller (rps V1 law, without its debug prints and with a guard at α = 0).

    Returns
    -------
    pose_uni_clf_controller(states (3, N), poses (3, N)) -> (2, N) [v; ω]
    """
    where = "create_clf_unicycle_pose_controller"
    gamma = _gain(where, "approach_angle_gain", approach_angle_gain, positive=False)
    k = _gain(where, "desired_angle_gain", desired_angle_gain, positive=False)
    h = _gain(where, "rotation_error_gain", rotation_error_gain, positive=False)

    def pose_uni_clf_controller(states, poses):
        states, poses = _pair("pose_uni_clf_controller", "states", states, 3, "poses", poses, 3)
        return _clf_pose(states, poses, gamma, k, h)

    return pose_uni_clf_controller


def _approach_state(where: str, value, n: int) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.size == 0:
        return np.ones(n, dtype=bool)
    flat = _rows(where, "input_approach_state", a.reshape(1, -1), 1)[0]
    if flat.size != n:
        from formation.errors import ShapeError

        raise ShapeError(
            f"{where}: input_approach_state must have one entry per robot ({n}), got shape "
            f"{a.shape}"
        )
    return flat != 0


def create_hybrid_unicycle_pose_controller(
    linear_velocity_gain=1,
    angular_velocity_gain=2,
    velocity_magnitude_limit=0.15,
    angular_velocity_limit=np.pi,
    position_error=0.05,
    position_epsilon=0.02,
    rotation_error=0.05,
):
    """Hybrid pose controller: drive straight, then turn in place, then stop (per robot).

    Robot i approaching and ‖p_g − p‖ > position_error − position_epsilon: SI error (norm ≤
    ``velocity_magnitude_limit``) through :func:`create_si_to_uni_dynamics`; else if the wrapped
    heading error exceeds ``rotation_error``: v = 0, ω = k_ω·error; else (0, 0).

    Returns
    -------
    pose_uni_hybrid_controller(states (3, N), poses (3, N), input_approach_state=empty) ->
    (2, N) [v; ω].  ``input_approach_state`` (N,) flags which robots are still approaching
    (default: all, as rps, which cannot use a given state); it is read, never written.
    """
    where = "create_hybrid_unicycle_pose_controller"
    kv = _gain(where, "linear_velocity_gain", linear_velocity_gain)
    kw = _gain(where, "angular_velocity_gain", angular_velocity_gain, positive=False)
    vlim = _gain(where, "velocity_magnitude_limit", velocity_magnitude_limit, positive=False)
    wlim = _gain(where, "angular_velocity_limit", angular_velocity_limit, positive=False)
    pe = _gain(where, "position_error", position_error, positive=False)
    eps = _gain(where, "position_epsilon", position_epsilon, positive=False)
    re = _gain(where, "rotation_error", rotation_error, positive=False)

    def pose_uni_hybrid_controller(states, poses, input_approach_state=_NO_STATE):
        states, poses = _pair("pose_uni_hybrid_controller", "states", states, 3, "poses", poses, 3)
        n = states.shape[1]
        approach = _approach_state("pose_uni_hybrid_controller", input_approach_state, n)
        wrapped = _wrap(poses[2] - states[2])
        dxi = poses[:2] - states[:2]
        norm = np.sqrt(dxi[0] * dxi[0] + dxi[1] * dxi[1])
        drive = approach & (norm > pe - eps)
        turn = ~drive & (np.abs(wrapped) > re)
        out = np.zeros((2, n))
        if np.any(drive):
            u = _clip_norm(dxi[:, drive], vlim)
            out[:, drive] = _si_to_uni_dyn(u, states[2, drive], kv, wlim)
        out[1, turn] = kw * wrapped[turn]
        return out

    return pose_uni_hybrid_controller


# -- V2 names -----------------------------------------------------------------------------------
def create_uni_position_controller(
    x_velocity_gain=0.8,
    y_velocity_gain=0.8,
    velocity_magnitude_limit=0.15,
    projection_distance=0.03,
):
    """V2: the SI position controller on the projected point, mapped back without ω clip.

    Returns
    -------
    position_controller_uni(states (3, N), poses (2, N)) -> (2, N) [v; ω]
    """
    where = "create_uni_position_controller"
    si = create_si_position_controller(x_velocity_gain, y_velocity_gain, velocity_magnitude_limit)
    l = _gain(where, "projection_distance", projection_distance)

    def position_controller_uni(states, poses):
        states, poses = _pair("position_controller_uni", "states", states, 3, "poses", poses, 2)
        p = _uni_to_si_points(states, l)
        return _si_to_uni_projection(si(p, poses), states[2], l, np.inf)

    return position_controller_uni


def _clf_v2_params(
    where,
    approach_angle_gain,
    desired_angle_gain,
    rotation_error_gain,
    wheel_velocity_limit,
    wheel_radius,
    base_length,
):
    gamma = _gain(where, "approach_angle_gain", approach_angle_gain, positive=False)
    k = _gain(where, "desired_angle_gain", desired_angle_gain, positive=False)
    h = _gain(where, "rotation_error_gain", rotation_error_gain, positive=False)
    wl = _gain(where, "wheel_velocity_limit", wheel_velocity_limit)
    r = _gain(where, "wheel_radius", wheel_radius)
    L = _gain(where, "base_length", base_length)
    return gamma, k, h, wl, r, L


def _scale_to_wheels(dxu: np.ndarray, limit: float, r: float, L: float) -> np.ndarray:
    """Scale each (v, ω) so its larger wheel speed |(2v ± Lω)/(2r)| is ≤ ``limit`` [rad/s]."""
    left = (2 * dxu[0] - L * dxu[1]) / (2 * r)
    right = (2 * dxu[0] + L * dxu[1]) / (2 * r)
    peak = np.maximum(np.abs(left), np.abs(right))
    scale = np.where(peak > limit, limit / np.where(peak > 0, peak, 1.0), 1.0)
    return dxu * scale


def create_pose_controller_clf(
    approach_angle_gain=1,
    desired_angle_gain=2.7,
    rotation_error_gain=1,
    wheel_velocity_limit=10.0,
    wheel_radius=0.016,
    base_length=0.105,
):
    """V2 CLF pose controller: the V1 law, each robot scaled so its wheels stay ≤ the limit.

    Returns
    -------
    controller_clf(states (3, N), poses (3, N)) -> (2, N) [v; ω]
    """
    gamma, k, h, wl, r, L = _clf_v2_params(
        "create_pose_controller_clf",
        approach_angle_gain,
        desired_angle_gain,
        rotation_error_gain,
        wheel_velocity_limit,
        wheel_radius,
        base_length,
    )

    def controller_clf(states, poses):
        states, poses = _pair("controller_clf", "states", states, 3, "poses", poses, 3)
        return _scale_to_wheels(_clf_pose(states, poses, gamma, k, h), wl, r, L)

    return controller_clf


def create_pose_controller_hybrid(
    linear_velocity_gain=0.8,
    angular_velocity_limit=np.pi,
    velocity_magnitude_limit=0.15,
    position_error=0.03,
    position_epsilon=0.01,
    rotation_error=0.05,
):
    """V2 hybrid pose controller with a persistent approach state (turn gain fixed at 2).

    A robot that finished approaching turns in place; while turning its flag becomes
    ``distance > position_error`` (so it resumes approaching if it drifted away).

    Returns
    -------
    controller_hybrid(states (3, N), poses (3, N), in_approach_state=None) -> (2, N), or
    ``(dxu, approach_state)`` when ``in_approach_state`` (N,) is given (it is not modified).
    """
    where = "create_pose_controller_hybrid"
    kv = _gain(where, "linear_velocity_gain", linear_velocity_gain)
    wlim = _gain(where, "angular_velocity_limit", angular_velocity_limit, positive=False)
    vlim = _gain(where, "velocity_magnitude_limit", velocity_magnitude_limit, positive=False)
    pe = _gain(where, "position_error", position_error, positive=False)
    eps = _gain(where, "position_epsilon", position_epsilon, positive=False)
    re = _gain(where, "rotation_error", rotation_error, positive=False)
    memory = {"state": np.ones(0, dtype=bool)}

    def controller_hybrid(states, poses, in_approach_state=None):
        states, poses = _pair("controller_hybrid", "states", states, 3, "poses", poses, 3)
        n = states.shape[1]
        if in_approach_state is not None:
            approach = _approach_state("controller_hybrid", in_approach_state, n).copy()
        else:
            if memory["state"].size != n:
                memory["state"] = np.ones(n, dtype=bool)
            approach = memory["state"]
        dxi = poses[:2] - states[:2]
        dist = np.sqrt(dxi[0] * dxi[0] + dxi[1] * dxi[1])
        err = _wrap(poses[2] - states[2])
        drive = approach & (dist > pe - eps)
        turn = ~drive & (np.abs(err) > re)
        out = np.zeros((2, n))
        if np.any(drive):
            u = _clip_norm(dxi[:, drive], vlim)
            # V2's mapping: ω = ω_lim·atan2(e⊥·u, e_fwd·u)/(π/2), without the gain (V1 uses v).
            out[:, drive] = _si_to_uni_dyn(u, states[2, drive], 1.0, wlim)
            out[0, drive] *= kv
        out[1, turn] = 2 * err[turn]
        approach[turn] = dist[turn] > pe
        if in_approach_state is not None:
            return out, approach.astype(float)
        return out

    return controller_hybrid


def _converged(states, poses, position_error, rotation_error):
    d = np.sqrt(((states[:2] - poses[:2]) ** 2).sum(0))
    return (d < position_error) & (np.abs(_wrap(states[2] - poses[2])) < rotation_error)


def create_pose_parking_controller_clf(
    approach_angle_gain=1,
    desired_angle_gain=2.7,
    rotation_error_gain=1,
    wheel_velocity_limit=10.0,
    wheel_radius=0.016,
    base_length=0.105,
    position_error=0.05,
    rotation_error=0.2,
):
    """V2: :func:`create_pose_controller_clf`, zero for robots within both tolerances (strict <).

    Returns
    -------
    controller_clf_parking(states (3, N), poses (3, N)) -> (2, N) [v; ω]
    """
    where = "create_pose_parking_controller_clf"
    clf = create_pose_controller_clf(
        approach_angle_gain,
        desired_angle_gain,
        rotation_error_gain,
        wheel_velocity_limit,
        wheel_radius,
        base_length,
    )
    pe = _gain(where, "position_error", position_error, positive=False)
    re = _gain(where, "rotation_error", rotation_error, positive=False)

    def controller_clf_parking(states, poses):
        out = clf(states, poses)
        out[:, _converged(np.asarray(states, float), np.asarray(poses, float), pe, re)] = 0.0
        return out

    return controller_clf_parking


def create_pose_parking_controller_hybrid(
    linear_velocity_gain=0.8,
    angular_velocity_limit=np.pi,
    velocity_magnitude_limit=0.15,
    position_error=0.05,
    position_epsilon=0.01,
    rotation_error=0.2,
):
    """V2: :func:`create_pose_controller_hybrid`, zero for robots within both tolerances.

    Returns
    -------
    controller_hybrid_parking(states (3, N), poses (3, N)) -> (2, N) [v; ω]
    """
    hybrid = create_pose_controller_hybrid(
        linear_velocity_gain,
        angular_velocity_limit,
        velocity_magnitude_limit,
        position_error,
        position_epsilon,
        rotation_error,
    )
    pe, re = float(position_error), float(rotation_error)

    def controller_hybrid_parking(states, poses):
        out = hybrid(states, poses)
        out[:, _converged(np.asarray(states, float), np.asarray(poses, float), pe, re)] = 0.0
        return out

    return controller_hybrid_parking
