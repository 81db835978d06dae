"""What Figs. 2 and 3 must show (the paper's claims as thresholds, not golden values)."""

import pytest

from analysis.metrics import compute_metrics
from experiments.runner import run_experiment


@pytest.fixture(scope="module")
def fig2():
    return compute_metrics(run_experiment("fig2-transport-v1").log)


@pytest.fixture(scope="module")
def fig3():
    return compute_metrics(run_experiment("fig3-obstacles-v1").log)


@pytest.mark.slow
def test_fig2_reaches_the_target_without_robotarium_errors(fig2):
    assert fig2["e_g_final_m"] < 1e-3
    assert abs(fig2["e_s_final"]) < 1e-3 and abs(fig2["e_theta_final_rad"]) < 1e-3
    assert fig2["gamma_final"] < 1e-6
    assert (fig2["collisions"], fig2["boundary_violations"], fig2["actuator_violations"]) == (
        0,
        0,
        0,
    )
    assert fig2["max_speed_mps"] <= 0.2


@pytest.mark.slow
def test_fig3_sheet_stays_clear_of_the_obstacles(fig3):
    assert fig3["min_obstacle_distance_m"] > 0.16
    assert fig3["qp_infeasible_count"] == 0
    assert fig3["qp_active_steps"] > 0  # the obstacles did make the CBFs act
    assert (fig3["collisions"], fig3["boundary_violations"], fig3["obstacle_hits"]) == (0, 0, 0)
    assert fig3["actuator_violations"] == 0


@pytest.mark.slow
def test_fig3_errors_settle_near_zero(fig3):
    assert fig3["e_g_final_m"] < 0.05
    assert abs(fig3["e_s_final"]) < 1e-3 and abs(fig3["e_theta_final_rad"]) < 1e-3
    assert fig3["gamma_final"] < 1e-6
