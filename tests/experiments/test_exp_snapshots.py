"""The top views show the sheet and the robots at the same time: the snapshot steps are logged.

The sheet is updated every ``sheet.update_every`` steps and logged every ``sheet.log_every``;
neither need divide the snapshot steps (Fig. 3: 15 s and 22 s at 0.033 s, logged every 30 steps;
Fig. 2 ends at step 5000, not a multiple of 3 or 30), so the harness updates and logs the sheet
at those steps as well.
"""

import numpy as np
import pytest

from analysis.figures import snapshot_samples
from experiments.runner import run_experiment


@pytest.fixture(scope="module")
def log():
    overrides = [
        "duration_s=2.0",  # 61 steps of 0.033 s: ends at 2.013 s, step 61
        "snapshots_s=[0.0, 0.5, 1.2, 2.0]",
        "sheet.update_every=3",
        "sheet.log_every=7",
    ]
    return run_experiment("fig2-transport-v1", overrides=overrides).log


@pytest.mark.parametrize("t", [0.0, 0.5, 1.2, 2.0])
def test_each_snapshot_has_a_sheet_frame_at_its_robot_sample(log, t):
    k, f = snapshot_samples(log, t)
    ts, tf = log["t"], log["t_sheet"]
    assert abs(ts[k] - t) <= 0.033 / 2
    assert tf[f] == ts[k]


def test_the_last_step_is_in_every_sheet_signal(log):
    t_end = log["t"][-1]
    assert t_end == pytest.approx(61 * 0.033)
    assert log["t_sheet"][-1] == t_end
    assert log["t_sheet_metric"][-1] == t_end


def test_the_final_frame_is_the_sheet_at_the_final_positions(log):
    # the frame logged at the last step comes from a sheet update at that step: its grasp nodes
    # sit on the final controlled points (ARAP handles are hard constraints)
    grasp = log["grasp_nodes"]
    nodes = log["sheet_nodes"][-1]
    np.testing.assert_allclose(nodes[:2, grasp], log["P"][-1], atol=1e-9)


def test_show_draws_the_sheet_on_the_live_figure(monkeypatch):
    import matplotlib.pyplot as plt

    import experiments.runner as runner

    made = []
    real = runner.HarnessHooks.make_robotarium

    def keep(self, **kw):
        made.append(real(self, **kw))
        return made[-1]

    monkeypatch.setattr(runner.HarnessHooks, "make_robotarium", keep)
    log = run_experiment("fig3-obstacles-v1", overrides=["duration_s=0.1"], show=True).log
    renderer = made[0]._renderer
    try:
        assert renderer is not None and renderer.show
        # every triangle of the mesh is drawn on the live figure
        assert len(renderer._sheet.get_paths()) == len(log["mesh_triangles"])
    finally:
        plt.close(renderer.figure)
