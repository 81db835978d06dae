"""Each exported V1 script runs on the reference rps (PyPI robotarium-python-simulator) to the end.

The export is run by :mod:`harness.export.rps_runner` in its own process (rps keeps its error
counters across instances of one process), headless: the runner only replaces the Robotarium's
constructor arguments ``show_figure`` and ``sim_in_real_time`` by ``False``.  Both experiments run
in parallel with the harness runs of the same experiments.

Final formation errors are compared with the harness run (``experiments.runner.run_experiment``,
piqp, harness Robotarium).  Tolerance, per error: ``|e_export - e_harness| <= ATOL = 2e-3``
(γ, e_s, e_θ [rad], each component of e_g [m]).  Why they are not equal: the export solves the
CBF QP with CVXOPT (interior point, gap tolerances 1e-10, so u is only within ~1e-5 of the exact
QP solution while a constraint is active) where the harness uses piqp (1e-10 residuals); over
5000 steps around the obstacles these differences move the robots by a little.  (rps PyPI-2020
also clamps |v| ≤ 0.2, |ω| ≤ 3.64 in ``set_velocities`` while the harness thresholds each
wheel; with ``max_speed_mps = 0.13`` no wheel exceeds 12.5 rad/s, so this does not act.)
Measured (2026-12-13): fig2 (no QP) bit-identical; fig3 |Δe_g| ≤ 1.6e-5 m, |Δe_s| = 5e-10,
|Δe_θ| = 6e-12, |Δγ| = 4e-18 (an earlier fig3 config, in which the formation stayed blocked
behind the static obstacle, differed by up to 6.3e-4 in e_s).  2e-3 leaves room for such
configs and is far below the errors' initial values (order 0.1-1), so a run that ends
elsewhere still fails.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from experiments.registry import CONFIG_DIR
from harness.export import export_experiment, rps_runner
from harness.export.commands import resolved_config

# fig3's config is written by the experiments part; skip it only while it is not in the tree
IDS = [
    "fig2-transport-v1",
    pytest.param(
        "fig3-obstacles-v1",
        marks=pytest.mark.skipif(
            not (CONFIG_DIR / "fig3-obstacles-v1.yaml").is_file(),
            reason="experiments/configs/fig3-obstacles-v1.yaml is not in the tree yet",
        ),
    ),
]
ATOL = 2e-3
_ALL = ("fig2-transport-v1", "fig3-obstacles-v1")


def _export(exp_id, tmp):
    out = tmp / exp_id
    export_experiment(resolved_config(exp_id), target="v1", out_dir=out)
    return out


def _rps_run(exp_id, out, tmp):
    js = tmp / f"{exp_id}.json"
    proc = subprocess.run(
        [sys.executable, "-m", "harness.export.rps_runner", str(out), "--json", str(js)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(js.read_text()), proc.stdout


_HARNESS = """
import json, sys
from experiments.runner import run_experiment
res = run_experiment(sys.argv[1])
json.dump(res.summary, open(sys.argv[2], "w"))
"""


def _harness_run(exp_id, tmp):
    js = tmp / f"{exp_id}-harness.json"
    proc = subprocess.run(
        [sys.executable, "-c", _HARNESS, exp_id, str(js)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(js.read_text())


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("rps-runs")
    ids = [i for i in _ALL if (CONFIG_DIR / f"{i}.yaml").is_file()]
    # export in this thread (CPython 3.11's ast.parse is not safe in concurrent threads),
    # then run the four simulations as parallel processes
    exports = {i: _export(i, tmp) for i in ids}
    with ThreadPoolExecutor(max_workers=2) as pool:
        rps = {i: pool.submit(_rps_run, i, exports[i], tmp) for i in ids}
        harness = {i: pool.submit(_harness_run, i, tmp) for i in ids}
        return {i: (rps[i].result(), harness[i].result()) for i in ids}


@pytest.mark.slow
@pytest.mark.parametrize("exp_id", IDS)
def test_export_runs_on_rps_to_the_end_without_collisions_or_boundary_violations(runs, exp_id):
    (result, stdout), _ = runs[exp_id]
    config = resolved_config(exp_id)
    n_steps = round(config["duration_s"] / config["dt_s"])
    # the PyPI package's simulator, not the harness standing in for it
    assert "site-packages" in result["rps_file"] and "harness" not in result["rps_file"]
    assert result["summary"]["steps"] == n_steps
    assert result["iterations"] == n_steps  # one step() per control step, to the end
    assert "##### DEBUG OUTPUT #####" in stdout  # call_at_scripts_end() ran
    assert "collision" not in result["rps_errors"]
    assert "boundary" not in result["rps_errors"]
    # and by the current rules (0.135 m at 0.025 m offset), from every step's poses
    assert result["master_counts"]["collision"] == 0
    assert result["master_counts"]["boundary"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("exp_id", IDS)
def test_final_formation_errors_match_the_harness_run(runs, exp_id):
    (result, _), harness = runs[exp_id]
    got, ref = result["summary"], harness
    for key in ("gamma", "e_s", "e_theta"):
        assert abs(got[key] - ref[key]) <= ATOL, (key, got[key], ref[key])
    np.testing.assert_allclose(got["e_g"], ref["e_g"], atol=ATOL, rtol=0)


_PY310 = os.environ.get("ROBOTARIUM_SERVER_PYTHON")


@pytest.mark.slow
@pytest.mark.skipif(
    not _PY310,
    reason="set ROBOTARIUM_SERVER_PYTHON to a Python 3.10 with the server's numpy 2.2.6, "
    "scipy 1.15.3, cvxopt 1.3.2, matplotlib 3.10.8 and rps (docs/export.md)",
)
def test_fig3_export_runs_on_the_servers_python_and_libraries(runs, tmp_path):
    (result, _), _ = runs["fig3-obstacles-v1"]
    out = tmp_path / "fig3"
    export_experiment(resolved_config("fig3-obstacles-v1"), target="v1", out_dir=out)
    js = tmp_path / "py310.json"
    runner = Path(rps_runner.__file__)
    proc = subprocess.run(
        [_PY310, str(runner), str(out), "--json", str(js)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(js.read_text())
    assert got["python"].startswith("3.10.") and got["numpy"] == "2.2.6"
    assert "collision" not in got["rps_errors"] and "boundary" not in got["rps_errors"]
    for key in ("gamma", "e_s", "e_theta"):
        assert abs(got["summary"][key] - result["summary"][key]) <= ATOL
    np.testing.assert_allclose(got["summary"]["e_g"], result["summary"]["e_g"], atol=ATOL, rtol=0)
