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
- ``settling_time_s``: the first logged time after which every settled error stays within
  :data:`SETTLE_FRACTION` (2 %) of its initial magnitude; the errors are the commanded one in
  Fig. 1, all four (γ, ‖e_g‖, |e_s|, |e_θ|, those with an initial magnitude > 1e-9) otherwise.
  ``None`` if some error is still outside at the end.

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
)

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
    return out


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
