"""Sheet update scheduling in the harness hooks: the period, full rate near obstacles, motion log.

The Fig. 3 metric (min sheet node-to-obstacle-centre distance) is a minimum over the sheet
updates; ``sheet.full_rate_within_m`` makes the updates every step wherever the last measured
distance is below it, so a reduced period elsewhere cannot change the minimum.
"""

import numpy as np
import pytest

from experiments.runner import HarnessHooks
from robot_models.sheet import ArapSheet, rectangle_mesh

DT = 0.033


def _config(update_every, within, n_steps, obstacle=(0.0, 0.0)):
    return {
        "log": {"every": 10**6},
        "sheet": {"update_every": update_every, "log_every": 30, "full_rate_within_m": within},
        "dt_s": DT,
        "duration_s": n_steps * DT,
        "snapshots_s": [],
        "obstacles": [{"radius_m": 0.05, "times_s": [0.0], "points": [list(obstacle)]}],
    }


def _data(P):
    z = np.zeros_like(P)
    return {
        "P": P,
        "V": z,
        "u_nom": z,
        "u": z,
        "gamma": 0.0,
        "e_s": 0.0,
        "e_theta": 0.0,
        "e_g": np.zeros(2),
        "timing_cycle_s": 0.0,
    }


def _drive(update_every, within, n_steps=120):
    """A 4-robot sheet passing 0.25 m beside the obstacle at 1 cm per step; the hooks' log."""
    sheet = ArapSheet(rectangle_mesh(0.2, 0.2, 5, 5), 4, sag=0.05, iterations=3)
    hooks = HarnessHooks(_config(update_every, within, n_steps), sheet, np.random.default_rng(0))
    rest = sheet.rest_grasp_xy
    for k in range(n_steps + 1):
        P = rest * (1.0 - 0.1 * np.sin(k / 15.0) ** 2) + np.array([[-0.6 + 0.01 * k], [0.35]])
        hooks.on_step(k, k * DT, _data(P))
    return hooks


def test_period_and_full_rate_near_obstacles():
    hooks = _drive(update_every=4, within=0.3)
    log = _as_dict(hooks)
    k = np.round(log["t"] / DT).astype(int)
    d = log["sheet_obstacle_distance"]
    gaps = np.diff(k)
    # every step after an update that measured d < 0.3 m, else the period of 4 steps
    assert np.all(gaps[d[:-1] < 0.3] == 1)
    assert np.all((gaps[d[:-1] >= 0.3] == 4) | (k[1:][d[:-1] >= 0.3] % 4 == 0))
    assert np.any(d < 0.3) and np.any(d >= 0.3) and 1 in gaps and 4 in gaps


def _as_dict(hooks):
    from analysis.runlog import RunLog

    log = RunLog("x", {}, 0)
    hooks.sheet_metrics.into(log, "t_sheet_metric")
    return {
        "t": np.asarray(log["t_sheet_metric"]),
        "sheet_obstacle_distance": np.asarray(log["sheet_obstacle_distance"]),
        "sheet_motion_m": np.asarray(log["sheet_motion_m"]),
    }


def test_the_minimum_distance_is_the_full_rate_one():
    full = _as_dict(_drive(update_every=1, within=0.0))
    sparse = _as_dict(_drive(update_every=4, within=0.3))
    plain = _as_dict(_drive(update_every=4, within=0.0))
    assert len(sparse["t"]) < 0.7 * len(full["t"])
    dmin = np.min(full["sheet_obstacle_distance"])
    assert dmin < 0.3
    # ARAP iterations per update differ away from the obstacle, so not bit for bit
    assert np.min(sparse["sheet_obstacle_distance"]) == pytest.approx(dmin, abs=1e-6)
    # the plain period misses the minimum (here by ~0.5 mm): the near-obstacle rule matters
    assert np.min(plain["sheet_obstacle_distance"]) > dmin + 1e-4


def test_motion_is_the_largest_node_displacement_between_updates():
    hooks = _drive(update_every=4, within=0.0, n_steps=12)
    log = _as_dict(hooks)
    motion = log["sheet_motion_m"]
    assert motion[0] == 0.0  # the placement is not a motion
    # robots move 1 cm per step: between updates 4 steps apart, the handles move 4 cm
    assert np.all(motion[1:] >= 0.04 - 1e-9) and np.all(motion[1:] < 0.1)
