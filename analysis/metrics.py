"""Metrics of one run computed from its :class:`~analysis.runlog.RunLog` only (design.md §3).

Definitions (all from logged signals; ``None`` where a metric does not apply):

- ``gamma_final`` [m²] (eq. 3), ``e_g_final_m`` (‖e_g‖ of eq. 16 at the last sample),
  ``e_s_final`` (e_s = s − s_d of eqs. 15/18, signed), ``e_theta_final_rad`` (e_θ of eqs. 17/19,
  signed): the formation errors at the end.
- ``max_drift_<v>``: for each formation variable that the scenario does not command (Fig. 1 only:
  config ``initial.scenario``), the largest deviation from its initial value,
  ``max_t |v(t) − v(0)|`` (‖·‖ for e_g). Robotarium runs command every variable: ``None``.
- ``e_s_at_10s``, ``e_s_min``: e_s at the logged sample closest to t = 10 s and its minimum
  (the paper quotes e_s = −2.3e-3 at t = 10 s in the rotation case).
- ``min_obstacle_distance_m``: minimum over the logged sheet updates of the planar distance from
  any mesh node to any obstacle centre (the paper's Fig. 3 quantity, compared with r = 0.16 m).
- ``min_robot_distance_m``: minimum distance between robot centres (unicycle poses; the
  double-integrator positions in Fig. 1) over the logged samples.
- ``max_stretch_ratio``: the largest mesh edge length over its rest length over the sheet updates.
- ``collisions``, ``boundary_violations``, ``actuator_violations``, ``obstacle_hits``: the
  harness Robotarium's end-of-run counts (``None`` without a Robotarium).
- ``qp_infeasible_count``: steps where the safety QP failed and the fallback acted (``None``
  without CBFs); ``qp_active_steps``: steps where the QP changed the nominal input.
- ``max_speed_mps``: max ‖v_si‖ commanded; ``max_abs_omega_rad_s``: max |ω| sent (Robotarium).
- Safety filter (``None`` without CBFs): ``fallback_count`` (control cycles where a fallback
  policy, brake or keep_last, acted instead of a QP solution), ``relaxed_count`` (cycles solved
  by the relaxation, soft rows violated), ``worst_hard_h`` (min over the logged cycles of the
  hard barriers' h: robot–robot, obstacle, arena; the filter's own units) and
  ``max_infeasible_streak_s`` (longest run of cycles without a QP solution of the hard rows),
  from the filter's cumulative counters logged every step. ``hard_barrier_violations``: logged
  samples where a hard barrier's *geometric* clearance is violated by more than 1 mm (two
  controlled points closer than ``d_min − 1e-3``; a controlled point within its obstacle's
  ``D_min − 1e-3``, ``D_min = r + robot_radius + obstacle_margin`` from each obstacle's actual
  radius, or the explicit ``obstacle_d_min``; nearer a wall than ``arena_margin − 1e-3``).
  ``deadlock``: the robots stood still (max speed < 2 mm/s) over the last 5 s while
  ‖e_g‖ > 5 cm and the filter was acting. ``min_obstacle_clearance_m``: min over the sheet
  updates of node-to-centre distance minus that obstacle's actual radius.

Timing (wall clock, never compared by ``regress``): median and 95th percentile of the control
cycle (controller + safety filter) in ms.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from analysis.runlog import RunLog

__all__ = [
    "COMMANDED",
    "METRIC_NAMES",
    "SETTLE_FRACTION",
    "compute_metrics",
    "metrics_document",
    "safety_metrics",
    "settling_time",
    "timing",
]

#: Band (fraction of the initial magnitude) that defines ``settling_time_s``.
SETTLE_FRACTION = 0.02

#: The formation variable each Fig. 1 scenario commands (the others must not move).
COMMANDED = {"shape": "gamma", "translation": "e_g", "rotation": "e_theta", "scale": "e_s"}

METRIC_NAMES = (
    "gamma_final",
    "e_g_final_m",
    "e_s_final",
    "e_theta_final_rad",
    "max_drift_gamma",
    "max_drift_e_g_m",
    "max_drift_e_s",
    "max_drift_e_theta_rad",
    "e_s_at_10s",
    "e_s_min",
    "min_obstacle_distance_m",
    "min_robot_distance_m",
    "max_stretch_ratio",
    "collisions",
    "boundary_violations",
    "actuator_violations",
    "obstacle_hits",
    "qp_infeasible_count",
    "qp_active_steps",
    "max_speed_mps",
    "max_abs_omega_rad_s",
    "settling_time_s",
    "min_obstacle_clearance_m",
    "fallback_count",
    "relaxed_count",
    "worst_hard_h",
    "hard_barrier_violations",
    "max_infeasible_streak_s",
    "deadlock",
)

#: Geometric tolerance of ``hard_barrier_violations`` [m].
HARD_TOLERANCE_M = 1e-3

_DRIFT_NAMES = {
    "gamma": "max_drift_gamma",
    "e_g": "max_drift_e_g_m",
    "e_s": "max_drift_e_s",
    "e_theta": "max_drift_e_theta_rad",
}


def _drift(log: RunLog, name: str) -> float:
    x = log[name]
    if x.ndim == 1:
        return float(np.max(np.abs(x - x[0])))
    return float(np.max(np.linalg.norm(x - x[0], axis=1)))


def _min_pair_distance(points: np.ndarray) -> float:
    """Min over samples and pairs i < j of ‖p_i − p_j‖, points (T, 2, N) [m]."""
    n = points.shape[2]
    i, j = np.triu_indices(n, k=1)
    d = points[:, :, i] - points[:, :, j]  # (T, 2, pairs)
    return float(np.sqrt(np.min(np.sum(d * d, axis=1))))


def _magnitude(log: RunLog, name: str) -> np.ndarray:
    x = np.asarray(log[name], dtype=float)
    return np.linalg.norm(x, axis=1) if x.ndim == 2 else np.abs(x)


def settling_time(t: np.ndarray, magnitude: np.ndarray, fraction: float = SETTLE_FRACTION):
    """First time [s] after which ``magnitude`` (T,) stays <= ``fraction`` of its initial value.

    Returns 0 for a signal that starts inside its band and stays there, ``None`` if the last
    sample is outside the band.
    """
    band = fraction * magnitude[0]
    outside = np.flatnonzero(magnitude > band)
    if outside.size == 0:
        return 0.0
    last = int(outside[-1])
    if last == len(t) - 1:
        return None
    return float(t[last + 1])


def compute_metrics(log: RunLog) -> dict[str, Any]:
    """The metrics of :data:`METRIC_NAMES` for ``log`` (numbers or ``None``)."""
    cfg = log.config
    out: dict[str, Any] = dict.fromkeys(METRIC_NAMES)
    t = log["t"]
    out["gamma_final"] = float(log["gamma"][-1])
    out["e_g_final_m"] = float(np.linalg.norm(log["e_g"][-1]))
    out["e_s_final"] = float(log["e_s"][-1])
    out["e_theta_final_rad"] = float(log["e_theta"][-1])
    scenario = cfg.get("initial", {}).get("scenario")
    if scenario in COMMANDED:
        for var, key in _DRIFT_NAMES.items():
            if var != COMMANDED[scenario]:
                out[key] = _drift(log, var)
    if t[-1] >= 10.0 - 1e-9:
        out["e_s_at_10s"] = float(log["e_s"][int(np.argmin(np.abs(t - 10.0)))])
    out["e_s_min"] = float(np.min(log["e_s"]))
    if "sheet_obstacle_distance" in log:
        out["min_obstacle_distance_m"] = float(np.min(log["sheet_obstacle_distance"]))
    centres = log["x"][:, :2, :] if "x" in log else log["P"]
    out["min_robot_distance_m"] = _min_pair_distance(centres)
    if "sheet_max_stretch" in log:
        out["max_stretch_ratio"] = float(np.max(log["sheet_max_stretch"]))
    errors = log.summary.get("robotarium_errors")
    if errors is not None:
        out["collisions"] = int(errors.get("collision", 0))
        out["boundary_violations"] = int(errors.get("boundary", 0))
        out["actuator_violations"] = int(errors.get("actuator", 0))
        out["obstacle_hits"] = int(errors.get("obstacle", 0))
    if "qp_status" in log:
        status = log["qp_status"]
        out["qp_infeasible_count"] = int(np.count_nonzero(status == 3))
        out["qp_active_steps"] = int(np.count_nonzero((status == 1) | (status == 2)))
    out["max_speed_mps"] = float(np.max(np.linalg.norm(log["V"], axis=1)))
    names = [COMMANDED[scenario]] if scenario in COMMANDED else list(_DRIFT_NAMES)
    times = []
    for name in names:
        mag = _magnitude(log, name)
        if mag[0] > 1e-9:
            times.append(settling_time(t, mag))
    if times:
        out["settling_time_s"] = None if None in times else max(times)
    if "dxu" in log:
        out["max_abs_omega_rad_s"] = float(np.max(np.abs(log["dxu"][:, 1, :])))
    if "sheet_obstacle_clearance" in log:
        out["min_obstacle_clearance_m"] = float(np.min(log["sheet_obstacle_clearance"]))
    out.update(safety_metrics(log))
    return out


def _last(log: RunLog, name: str) -> float | None:
    return float(np.asarray(log[name])[-1]) if name in log else None


def safety_metrics(log: RunLog) -> dict[str, Any]:
    """The safety-filter metrics (module docstring); all ``None`` without CBFs."""
    keys = (
        "fallback_count",
        "relaxed_count",
        "worst_hard_h",
        "hard_barrier_violations",
        "max_infeasible_streak_s",
        "deadlock",
    )
    out: dict[str, Any] = dict.fromkeys(keys)
    safety = log.config.get("safety") or {}
    if not safety.get("enabled") or "qp_status" not in log:
        return out
    status = np.asarray(log["qp_status"])
    dt = float(log.config.get("dt_s", 0.0))
    fb = _last(log, "qp_fallback_total")
    out["fallback_count"] = int(fb) if fb is not None else int(np.count_nonzero(status == 3))
    rel = _last(log, "qp_relaxed_total")
    out["relaxed_count"] = int(rel) if rel is not None else int(np.count_nonzero(status == 4))
    if "qp_hard_h_min" in log:
        out["worst_hard_h"] = float(np.min(log["qp_hard_h_min"]))
    streak = _last(log, "qp_infeasible_streak_max_s")
    if streak is None:
        runs, best = 0, 0
        for bad in status == 3:
            runs = runs + 1 if bad else 0
            best = max(best, runs)
        streak = best * dt
    out["max_infeasible_streak_s"] = float(streak)
    out["hard_barrier_violations"] = _hard_violations(log, safety.get("options", {}))
    out["deadlock"] = _deadlock(log)
    return out


def _hard_violations(log: RunLog, opts: dict[str, Any]) -> int:
    """Logged samples where a hard barrier's geometric clearance is violated by > 1 mm."""
    # (T, 2, N) controlled points: the true ones when measurement noise was on (logged as
    # P_true), since a violation is a fact about where the robots were, not where they seemed
    P = np.asarray(log["P_true" if "P_true" in log else "P"], dtype=float)
    T, _, n = P.shape
    bad = np.zeros(T, dtype=bool)
    tol = HARD_TOLERANCE_M
    d_min = opts.get("d_min", 0.15)
    if d_min is not None and n >= 2:
        i, j = np.triu_indices(n, k=1)
        d = np.sqrt(np.sum((P[:, :, i] - P[:, :, j]) ** 2, axis=1))
        bad |= np.min(d, axis=1) < d_min - tol
    if "obstacle_centers" in log and "obstacle_radii" in log:
        C = np.asarray(log["obstacle_centers"], dtype=float)  # (T, 2, M)
        radii = np.asarray(log["obstacle_radii"], dtype=float)
        fixed = opts.get("obstacle_d_min")
        rr = float(opts.get("robot_radius", 0.055))
        margin = float(opts.get("obstacle_margin", 0.03))
        D = np.full(radii.shape, float(fixed)) if fixed is not None else radii + rr + margin
        dist = np.sqrt(np.sum((P[:, :, :, None] - C[:, :, None, :]) ** 2, axis=1))  # (T, N, M)
        bad |= np.any(dist < D[None, None, :] - tol, axis=(1, 2))
    arena = opts.get("arena")
    if arena is not None:
        x0, x1, y0, y1 = (float(a) for a in arena)
        am = opts.get("arena_margin")
        am = float(opts.get("robot_radius", 0.055)) if am is None else float(am)
        wall = np.minimum.reduce([P[:, 0] - x0, x1 - P[:, 0], P[:, 1] - y0, y1 - P[:, 1]])
        bad |= np.min(wall, axis=1) < am - tol
    return int(np.count_nonzero(bad))


def _deadlock(log: RunLog, window_s: float = 5.0) -> bool:
    """Still (max speed < 2 mm/s) over the last ``window_s`` while far from the goal and the
    filter changing the input."""
    t = np.asarray(log["t"], dtype=float)
    if t[-1] - t[0] < window_s:
        return False
    last = t >= t[-1] - window_s
    speed = np.linalg.norm(np.asarray(log["V"], dtype=float)[last], axis=1)
    far = float(np.linalg.norm(log["e_g"][-1])) > 0.05
    acting = np.any(np.asarray(log["qp_status"])[last] >= 1)
    return bool(far and acting and float(np.max(speed)) < 2e-3)


def timing(log: RunLog) -> dict[str, Any]:
    """Wall time [s] and control-cycle time percentiles [ms] (median, p95, max)."""
    out: dict[str, Any] = {"wall_s": log.summary.get("timing_wall_s")}
    if "timing_cycle_s" in log:
        c = 1e3 * np.asarray(log["timing_cycle_s"], dtype=float)
        out["control_cycle_ms"] = {
            "median": float(np.median(c)),
            "p95": float(np.percentile(c, 95)),
            "max": float(np.max(c)),
        }
    if "timing_qp_solve_s" in log:
        q = 1e3 * np.asarray(log["timing_qp_solve_s"], dtype=float)
        out["qp_solve_ms"] = {"median": float(np.median(q)), "p95": float(np.percentile(q, 95))}
    return out


def metrics_document(log: RunLog) -> dict[str, Any]:
    """The ``metrics.json`` document of design.md §3 for ``log``."""
    return {
        "experiment": log.experiment,
        "seed": log.seed,
        "solver": log.solver,
        "config": log.config,
        "metrics": compute_metrics(log),
        "timing": timing(log),
    }
