"""Every example in examples/ exports for V1 and the exported main.py runs on the reference rps.

The exported script runs in its own process on the PyPI ``rps`` (robotarium-python-simulator),
with the project's packages made unimportable, so it can only use what a testbed has.  The only
change to the run: ``rps.robotarium.Robotarium`` is replaced by a subclass that passes
``show_figure=False`` and ``sim_in_real_time=False`` (rps 2020 cannot draw its robots with a
current matplotlib, and there is nothing to watch).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from harness.export import export_script

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

_RUN_ON_RPS = r"""
import importlib.abc, json, os, runpy, sys
import numpy as np

class _NoProject(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("harness", "formation", "experiments", "analysis"):
            raise ModuleNotFoundError(f"{name} is not on the testbed", name=name)
        return None

sys.meta_path.insert(0, _NoProject())
import rps.robotarium

base = rps.robotarium.Robotarium
made = []

class Headless(base):
    def __init__(self, number_of_robots=-1, show_figure=True, sim_in_real_time=True,
                 initial_conditions=np.array([])):
        super().__init__(number_of_robots, False, False, initial_conditions)
        made.append(self)

rps.robotarium.Robotarium = Headless
sys.argv = ["main.py", *sys.argv[2:]]
runpy.run_path("main.py", run_name="__main__")
r = made[0]
errors = {k: v for k, v in r._errors.items() if not k.endswith("_string")}
with open(os.environ["RESULT_JSON"], "w") as fh:
    json.dump({"rps_file": rps.__file__, "iterations": r._iterations, "errors": errors}, fh)
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "argv"),
    [
        ("go_to_goal_barrier.py", ["--iterations", "300", "--robots", "6"]),
        ("consensus_cycle.py", ["--iterations", "300"]),
        ("leader_follower.py", ["--iterations", "300"]),
    ],
)
def test_example_exports_and_runs_on_the_reference_rps(name, argv, tmp_path):
    res = export_script(EXAMPLES / name, target="v1", out_dir=tmp_path / "out")
    assert res.manifest["rps_calls_checked"] >= 3
    modules = {imp["module"].split(".")[0] for imp in res.manifest["imports"]}
    # the script's own imports, and the recorder's (standard library, numpy)
    allowed = {"argparse", "numpy", "rps", "testbed_record", "__future__", "json", "os", "time"}
    assert modules <= allowed, modules
    result = tmp_path / "result.json"
    proc = subprocess.run(
        [sys.executable, "-c", _RUN_ON_RPS, "main.py", *argv],
        cwd=res.out_dir,
        capture_output=True,
        text=True,
        timeout=300,
        env={"MPLBACKEND": "Agg", "PATH": "", "HOME": str(tmp_path), "RESULT_JSON": str(result)},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "##### DEBUG OUTPUT #####" in proc.stdout  # call_at_scripts_end() ran
    out = json.loads(result.read_text())
    assert "site-packages" in out["rps_file"]  # the PyPI package, not a stand-in
    assert out["iterations"] == int(argv[1])
    assert "collision" not in out["errors"] and "boundary" not in out["errors"]
    # the recorder saved the run and printed its one-line summary after call_at_scripts_end()
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("robotarium run summary: ")]
    assert len(line) == 1, proc.stdout[-2000:]
    summary = json.loads(line[0].split(": ", 1)[1])
    # one row per get_poses(): one per iteration, and one more if the script reads the poses
    # after its loop (consensus_cycle, leader_follower)
    assert out["iterations"] <= summary["experiment_steps"] <= out["iterations"] + 1
    assert summary["startup_steps"] == 0
    assert summary["collision"] == 0 and summary["boundary"] == 0
    for f in summary["files"]:
        assert (res.out_dir / f).is_file()
