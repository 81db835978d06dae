"""Figs. 2 and 3: transport of a virtual sheet by unicycles on the Robotarium (harness or testbed).

The script follows the Robotarium control loop of design.md §2 with the paper's method:

1. ``x = r.get_poses()``; controlled points P = near-identity projections at distance l;
2. ``u_nom = controller(P, v_si)`` (eq. 21);
3. ``u = SafetyFilter(P, v_si, u_nom, obstacles).u`` when CBFs are on (method-notes §A);
4. ``v_si += u dt`` (the double-integrator command), then ``|v_si| <= max_speed_mps`` per robot;
5. ``dxu = si_to_uni(v_si, x)`` (the diffeomorphism), optionally the Robotarium's unicycle
   barrier certificate (``robotarium.unicycle_barrier``), ``r.set_velocities``; ``r.step()``.

It imports only numpy, the ``formation`` package and Robotarium names through the ``rps``
module layout (``harness`` in place of ``rps``), so the exporter can rewrite the imports and run
it on the testbed. Obstacles are virtual: their centre and velocity are a pure function of
``t = k dt`` computed here from waypoint data (piecewise-linear, held before the first and after
the last waypoint). The sheet is not used for control; the harness updates it in
``hooks.on_step``.
"""

from __future__ import annotations

import time

import numpy as np

import harness.robotarium as robotarium
from formation import FormationController, Gains
from formation.safety import ObstacleSet, SafetyFilter, prepare_kernels
from harness.utilities.barrier_certificates import create_unicycle_barrier_certificate_with_boundary
from harness.utilities.transformations import create_si_to_uni_mapping

__all__ = ["main", "obstacle_states", "obstacle_tracks", "track_states"]


def obstacle_states(obstacles: list, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres (2, M) [m], velocities (2, M) [m/s] and radii (M,) [m] of the obstacles at ``t``.

    Each obstacle is ``{"times_s": [t_0, ...], "points": [[x, y], ...], "radius_m": r}``: its
    centre moves linearly between consecutive waypoints, the velocity is the current segment's
    slope (right-continuous at waypoint times), and both are held outside ``[t_0, t_last]``
    (the velocity is then zero). This is the one implementation of that waypoint rule: the
    harness (experiments.runner, the Robotarium's obstacles and the logged centres) uses
    :func:`obstacle_tracks` and :func:`track_states` too.
    """
    centers, velocities = track_states(obstacle_tracks(obstacles), [t])
    return centers[0], velocities[0], np.array([float(ob["radius_m"]) for ob in obstacles])


def obstacle_tracks(obstacles: list) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(times (K,) [s], points (K, 2) [m])`` of each obstacle's waypoints, as arrays."""
    return [
        (
            np.asarray(ob["times_s"], dtype=float),
            np.asarray(ob["points"], dtype=float).reshape(-1, 2),
        )
        for ob in obstacles
    ]


def track_states(tracks: list, times) -> tuple[np.ndarray, np.ndarray]:
    """Centres and velocities ``(T, 2, M)`` of the waypoint tracks at ``times (T,)`` [s].

    The rule of :func:`obstacle_states`, vectorized over time (``np.interp`` and the segment
    slopes per element, so each entry is what a call at that one time gives, bit for bit).
    """
    ts = np.asarray(times, dtype=float).reshape(-1)
    m = len(tracks)
    centers = np.zeros((ts.size, 2, m))
    velocities = np.zeros((ts.size, 2, m))
    for j, (tk, pts) in enumerate(tracks):
        centers[:, 0, j] = np.interp(ts, tk, pts[:, 0])
        centers[:, 1, j] = np.interp(ts, tk, pts[:, 1])
        if len(tk) > 1:
            seg = np.searchsorted(tk, ts, side="right") - 1
            inside = (seg >= 0) & (seg < len(tk) - 1)
            slope = (pts[1:] - pts[:-1]) / (tk[1:] - tk[:-1])[:, None]  # (K - 1, 2) [m/s]
            velocities[inside, :, j] = slope[seg[inside]]
    return centers, velocities


def _saturate(v: np.ndarray, v_max: float) -> np.ndarray:
    """Scale each column of ``v`` (2, N) [m/s] down to norm ``v_max`` where it is larger."""
    norm = np.sqrt(v[0] * v[0] + v[1] * v[1])  # np.sqrt(np.sum(v * v, axis=0)), same sum
    return v * np.minimum(1.0, v_max / np.maximum(norm, 1e-12))


def main(config: dict, hooks=None) -> dict:
    """Run the transport experiment; return the final errors and counters.

    Parameters
    ----------
    config
        Resolved experiment config (plain data): ``n_robots``, ``initial.poses`` (3, N),
        ``target`` (``points`` (2, N), ``g_d``, ``s_d``, ``theta_d``), ``gains``, ``dt_s``,
        ``duration_s``, ``robotarium``, ``safety``, ``obstacles``, ``coupled``.
    hooks
        ``None`` on the testbed; in the harness an object with optional ``make_robotarium``,
        ``on_step(k, t, data)`` and ``solver``.
    """
    n = int(config["n_robots"])
    dt = float(config["dt_s"])
    n_steps = round(float(config["duration_s"]) / dt)
    target = config["target"]
    rcfg = config["robotarium"]
    v_max = float(rcfg["max_speed_mps"])
    poses0 = np.array(config["initial"]["poses"], dtype=float)

    controller = FormationController(
        np.asarray(target["points"], dtype=float),
        Gains.from_dict(config["gains"]),
        coupled=bool(config.get("coupled", False)),
        g_d=target["g_d"],
        s_d=target["s_d"],
        theta_d=target["theta_d"],
    )
    safety = None
    if config["safety"]["enabled"]:
        options = dict(config["safety"]["options"])
        solver = getattr(hooks, "solver", None)
        if solver is not None:
            options["solver"] = solver
        safety = SafetyFilter(**options)
        if options.get("kernels", "auto") == "auto":
            prepare_kernels(n_steps)  # a long run: the compiled kernels from the first cycle
    obstacles = list(config.get("obstacles", []))

    make = getattr(hooks, "make_robotarium", None)
    kwargs = {
        "number_of_robots": n,
        "show_figure": True,
        "sim_in_real_time": True,
        "initial_conditions": poses0,
    }
    r = make(**kwargs) if make is not None else robotarium.Robotarium(**kwargs)
    on_step = getattr(hooks, "on_step", None)

    si_to_uni, uni_to_si = create_si_to_uni_mapping(
        projection_distance=float(rcfg["projection_distance_m"]),
        angular_velocity_limit=float(rcfg["angular_velocity_limit"]),
    )
    uni_barrier = (
        create_unicycle_barrier_certificate_with_boundary() if rcfg["unicycle_barrier"] else None
    )
    ids = np.arange(n)
    v_si = np.zeros((2, n))
    infeasible = 0
    relaxed = 0
    # The obstacles as one ObstacleSet, validated once: radii and declared acceleration bounds
    # [m/s²] (waypoint paths: 0 on each segment) are fixed, and each step moves the centres.
    # The centres and velocities of every step are computed at once (a pure function of
    # t = k dt); a step whose obstacles have not moved reuses the previous set.
    obstacle_set = None
    if safety is not None and obstacles:
        radii = np.array([float(ob["radius_m"]) for ob in obstacles])
        accels = [float(ob.get("accel_max_mps2", 0.0)) for ob in obstacles]
        centers_k, velocities_k = track_states(
            obstacle_tracks(obstacles), [k * dt for k in range(n_steps + 1)]
        )
        obstacle_set = ObstacleSet(centers_k[0], velocities_k[0], radii, np.array(accels))
        same = np.all(centers_k[1:] == centers_k[:-1], axis=(1, 2)) & np.all(
            velocities_k[1:] == velocities_k[:-1], axis=(1, 2)
        )
        unmoved = [False, *same.tolist()]  # step k has the obstacles of step k - 1
    errors = None
    for k in range(n_steps + 1):
        t = k * dt
        x = r.get_poses()
        t0 = time.perf_counter()
        P = uni_to_si(x)
        u_nom, errors = controller.evaluate(P, v_si)  # eq. (21) and the errors at (P, v_si)
        result = None
        if safety is not None:
            obs = ()
            if obstacle_set is not None:
                if k and not unmoved[k]:
                    obstacle_set = obstacle_set.moved(centers_k[k], velocities_k[k])
                obs = obstacle_set
            result = safety(P, v_si, u_nom, obstacles=obs)
            u = result.u
            if result.fallback is not None:  # the QP failed and the named fallback acted
                infeasible += 1
            if result.relaxed:
                relaxed += 1
        else:
            u = u_nom
        cycle_s = time.perf_counter() - t0
        data = {
            "x": x,
            "P": P,
            "V": v_si,
            "u_nom": u_nom,
            "u": u,
            "gamma": errors.gamma,
            "e_g": errors.e_g,
            "e_s": errors.e_s,
            "e_theta": errors.e_theta,
            "timing_cycle_s": cycle_s,
        }
        if getattr(r, "noise", None) is not None and hasattr(r, "poses"):
            # with measurement noise, the controlled points of the true poses (what the
            # geometric safety metrics count; the controller only sees the measured ones)
            data["P_true"] = uni_to_si(r.poses)
        if result is not None:
            data["qp"] = result
            data["qp_totals"] = {
                "fallbacks": infeasible,
                "relaxed": relaxed,
                "max_streak_s": safety.max_infeasible_streak * dt,
            }
        if k == n_steps:
            if on_step is not None:
                data["dxu"] = np.zeros((2, n))
                on_step(k, t, data)
            break
        v_si = _saturate(v_si + u * dt, v_max)
        dxu = si_to_uni(v_si, x)
        if uni_barrier is not None:  # the Robotarium's own certificate, off in the paper's runs
            dxu = uni_barrier(dxu, x)
        data["dxu"] = dxu
        if on_step is not None:
            on_step(k, t, data)
        r.set_velocities(ids, dxu)
        r.step()
    r.call_at_scripts_end()
    return {
        "gamma": float(errors.gamma),
        "e_g": [float(v) for v in errors.e_g],
        "e_s": float(errors.e_s),
        "e_theta": float(errors.e_theta),
        "qp_infeasible": infeasible,
        "qp_relaxed": relaxed,
        "steps": n_steps,
    }
