import numpy as np
import pytest

from analysis.metrics import METRIC_NAMES, compute_metrics, metrics_document, timing
from analysis.runlog import RunLog


def _di_log(scenario="rotation", T=11, dt=1.0):
    """A synthetic Fig. 1-style log whose metrics are known by construction."""
    log = RunLog("demo", {"kind": "double_integrator", "initial": {"scenario": scenario}}, 3)
    t = np.arange(T) * dt
    log.add("t", t, time="t")
    e_s = np.zeros(T)
    e_s[min(4, T - 1)], e_s[T - 1] = -2.0e-3, -1.0e-3
    log.add("e_s", e_s)
    log.add("gamma", np.full(T, 0.25))
    e_g = np.zeros((T, 2))
    e_g[:, 0] = 1.0
    e_g[min(7, T - 1)] = [1.0 + 3e-4, -4e-4]  # |e_g(7) - e_g(0)| = 5e-4
    log.add("e_g", e_g)
    log.add("e_theta", np.linspace(1.0, 0.1, T))
    # three robots on a 3-4-5 triangle: min distance 3 at every sample
    P = np.tile(np.array([[0.0, 3.0, 0.0], [0.0, 0.0, 4.0]]), (T, 1, 1))
    log.add("P", P)
    V = np.zeros((T, 2, 3))
    V[min(5, T - 1), :, 1] = [0.06, 0.08]  # speed 0.1
    log.add("V", V)
    log.add("timing_cycle_s", np.linspace(1e-3, 2e-3, T))
    return log


def test_fig1_metrics_known_values():
    m = compute_metrics(_di_log("rotation"))
    assert set(m) == set(METRIC_NAMES)
    assert m["e_s_final"] == -1.0e-3
    assert m["e_theta_final_rad"] == pytest.approx(0.1)
    assert m["gamma_final"] == 0.25
    assert m["e_g_final_m"] == pytest.approx(1.0)
    # rotation commands e_theta: its drift is not reported, the others are
    assert m["max_drift_e_theta_rad"] is None
    assert m["max_drift_e_s"] == pytest.approx(2.0e-3)
    assert m["max_drift_gamma"] == 0.0
    assert m["max_drift_e_g_m"] == pytest.approx(5e-4)
    assert m["e_s_at_10s"] == -1.0e-3
    assert m["e_s_min"] == -2.0e-3
    assert m["min_robot_distance_m"] == pytest.approx(3.0)
    assert m["max_speed_mps"] == pytest.approx(0.1)
    for key in (
        "collisions",
        "qp_infeasible_count",
        "min_obstacle_distance_m",
        "max_stretch_ratio",
    ):
        assert m[key] is None


@pytest.mark.parametrize(
    ("scenario", "commanded"),
    [("shape", "max_drift_gamma"), ("translation", "max_drift_e_g_m"), ("scale", "max_drift_e_s")],
)
def test_commanded_variable_has_no_drift_metric(scenario, commanded):
    m = compute_metrics(_di_log(scenario))
    assert m[commanded] is None
    others = {"max_drift_gamma", "max_drift_e_g_m", "max_drift_e_s", "max_drift_e_theta_rad"}
    assert all(m[k] is not None for k in others - {commanded})


def test_e_s_at_10s_needs_10_s():
    m = compute_metrics(_di_log(T=5))
    assert m["e_s_at_10s"] is None


def test_robotarium_metrics_from_signals_and_counts():
    log = _di_log()
    log.config = {"kind": "robotarium"}
    T = len(log["t"])
    x = np.zeros((T, 3, 3))
    x[:, 0, :] = [[0.0, 0.5, 1.5]]
    x[6, 0, 1] = 0.2  # robots 0 and 1 only 0.2 m apart at one sample
    log.add("x", x)
    dxu = np.zeros((T, 2, 3))
    dxu[3, 1, 2] = -1.25
    log.add("dxu", dxu)
    log.add("t_sheet_metric", np.arange(3) * 5.0, time="t_sheet_metric")
    log.add("sheet_obstacle_distance", np.array([0.5, 0.181, 0.3]), time="t_sheet_metric")
    log.add("sheet_max_stretch", np.array([1.0, 1.2, 1.05]), time="t_sheet_metric")
    log.add("qp_status", np.array([0, 0, 2, 2, 1, 3, 0, 0, 3, 0, 0]))
    log.summary["robotarium_errors"] = {"collision": 2, "boundary": 0, "actuator": 1, "obstacle": 0}
    m = compute_metrics(log)
    assert m["min_robot_distance_m"] == pytest.approx(0.2)  # poses, not the DI positions P
    assert m["max_abs_omega_rad_s"] == 1.25
    assert m["min_obstacle_distance_m"] == 0.181
    assert m["max_stretch_ratio"] == 1.2
    assert m["qp_infeasible_count"] == 2
    assert m["qp_active_steps"] == 3
    assert (m["collisions"], m["boundary_violations"], m["actuator_violations"]) == (2, 0, 1)
    assert m["max_drift_e_s"] is None  # no Fig. 1 scenario


def test_timing_percentiles_in_ms():
    log = _di_log()
    log.summary["timing_wall_s"] = 2.5
    tm = timing(log)
    assert tm["wall_s"] == 2.5
    assert tm["control_cycle_ms"]["median"] == pytest.approx(1.5)
    assert tm["control_cycle_ms"]["max"] == pytest.approx(2.0)


def test_metrics_document_layout():
    doc = metrics_document(_di_log())
    assert set(doc) == {"experiment", "seed", "solver", "config", "metrics", "timing"}
    assert doc["seed"] == 3 and doc["experiment"] == "demo"


def test_settling_time_known_answers():
    from analysis.metrics import settling_time

    t = np.arange(6.0)
    assert settling_time(t, np.array([1.0, 0.5, 0.03, 0.01, 0.02, 0.0])) == 3.0
    assert settling_time(t, np.array([1.0, 0.5, 0.01, 0.01, 0.01, 0.03])) is None
    assert settling_time(t, np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])) == 1.0
    assert settling_time(t, np.zeros(6)) == 0.0


def test_settling_time_metric_uses_the_commanded_variable():
    # rotation: e_theta goes linearly 1 -> 0.1 in the synthetic log, never within 2 %
    assert compute_metrics(_di_log("rotation"))["settling_time_s"] is None
    log = _di_log("shape")  # gamma constant 0.25: never settles
    assert compute_metrics(log)["settling_time_s"] is None
    log.signals["gamma"] = np.array([0.25, 0.1, 0.006, 0.0, 0, 0, 0, 0, 0, 0, 0])  # band 0.005
    assert compute_metrics(log)["settling_time_s"] == 3.0


def test_hard_barrier_violations_count_true_positions_when_logged():
    """With measurement noise the run logs the true controlled points as ``P_true``: a violation
    is counted where the robots were, not where the noisy measurement put them."""
    from analysis.metrics import safety_metrics

    log = _di_log()
    T = len(log["t"])
    opts = {"d_min": 0.15, "robot_radius": 0.11, "obstacle_margin": 0.06}
    log.config = {"kind": "robotarium", "safety": {"enabled": True, "options": opts}}
    log.add("qp_status", np.zeros(T, dtype=int))
    C = np.zeros((T, 2, 1))  # one obstacle of radius 0.16 at the origin: D = 0.33
    log.add("obstacle_centers", C)
    log.add("obstacle_radii", np.array([0.16]), time=None)
    P = np.tile(np.array([[1.0, 3.0, 0.0], [0.0, 0.0, 4.0]]), (T, 1, 1))
    measured = P.copy()
    measured[2:5, 0, 0] = 0.33 - 2e-3  # the measurement 2 mm inside D at three samples
    log.signals["P"] = measured
    assert safety_metrics(log)["hard_barrier_violations"] == 3  # measured only: counted
    true = P.copy()
    true[2:5, 0, 0] = 0.33 - 5e-4  # truly 0.5 mm inside (within the 1 mm tolerance)
    true[7, 0, 0] = 0.33 - 1.5e-3  # truly 1.5 mm inside once, measured outside
    log.add("P_true", true)
    assert safety_metrics(log)["hard_barrier_violations"] == 1
