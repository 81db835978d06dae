"""V2 exports for the live testbed, and their runs back into the analysis (``harness analyze``).

Unit parts (always run): the V1 helpers written for V2 against the harness's V1 functions, the
recorder's files and counts on a stand-in ``rps`` with known poses, the loader's refusals, the
start-up warning's decision, the fig1 refusal, ``--target`` defaulting to v2.

Real-code parts (skipped when ``../shared/data/rps`` is absent): exports run on the V2 code in
shared/ with ``sim_in_real_time=False`` (the start-up phase included; it runs as fast as the
machine allows), then ``harness analyze`` loads their data.  One representative (fig2, 30 s)
runs in CI; fig2, fig3 in full and every example are marked ``heavy``:
``python -m pytest tests/export/test_export_v2_testbed.py -m heavy -p no:cacheprovider``.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from formation.errors import ConfigError, ExportError, ShapeError

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data" / "rps"
V2 = SHARED / "v2-master-b23069e"
TEMPLATES = ROOT / "harness" / "export" / "templates"
needs_v2 = pytest.mark.skipif(
    not (V2 / "rps" / "robotarium.py").is_file(), reason="../shared/data/rps is absent"
)


def _helpers():
    import importlib.util

    spec = importlib.util.spec_from_file_location("v1_helpers_t", TEMPLATES / "v1_helpers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


# ---------------------------------------------------------------------------- V1 helpers
@pytest.mark.parametrize(
    ("seed", "n", "spacing", "width", "height"),
    [(0, 10, 0.3, 2.8, 1.6), (1, 8, 0.3, 2.8, 1.6), (7, 3, 0.5, 3.0, 1.8), (3, 14, 0.5, 3.2, 2.4)],
)
def test_v2_generate_initial_conditions_draws_what_the_harness_v1_function_draws(
    seed, n, spacing, width, height
):
    from harness.utilities.misc import generate_initial_conditions

    helpers = _helpers()
    np.random.seed(seed)  # noqa: NPY002 - both draw from the global generator, as rps
    ours = helpers.generate_initial_conditions(n, spacing=spacing, width=width, height=height)
    after = np.random.random_sample()  # noqa: NPY002 - same number of draws consumed
    np.random.seed(seed)  # noqa: NPY002
    ref = generate_initial_conditions(n, spacing=spacing, width=width, height=height)
    assert np.array_equal(ours, ref)
    assert np.random.random_sample() == after  # noqa: NPY002
    # the grid rule itself: distinct cells of pitch `spacing`, headings in [-pi, pi)
    cells = np.round((ours[:2] + np.array([[width / 2], [height / 2]])) / spacing)
    assert len({tuple(c) for c in cells.T}) == n
    assert np.all((ours[2] >= -np.pi) & (ours[2] < np.pi))


def test_v2_generate_initial_conditions_refuses_a_grid_too_small():
    helpers = _helpers()
    with pytest.raises(ValueError, match="cannot hold N = 6"):
        helpers.generate_initial_conditions(6, spacing=1.0, width=3.0, height=2.0)  # 3 x 2 cells
    with pytest.raises(ValueError, match="positive integer"):
        helpers.generate_initial_conditions(0)


def test_v2_at_pose_and_at_position_match_the_harness_v1_functions():
    from harness.utilities.misc import at_pose, at_position

    helpers = _helpers()
    rng = np.random.default_rng(4)
    states = rng.uniform(-1, 1, (3, 40))
    goals = states + rng.normal(0, 0.05, (3, 40))
    goals[2] += 2 * np.pi * rng.integers(-1, 2, 40)  # wrapped heading errors
    for kw in ({}, {"position_error": 0.08, "rotation_error": 0.05}):
        a, b = helpers.at_pose(states, goals, **kw), at_pose(states, goals, **kw)
        assert len(a) == 1 and np.array_equal(a[0], b[0])
    a, b = helpers.at_position(states, goals[:2]), at_position(states, goals[:2])
    assert np.array_equal(a[0], b[0]) and 0 < a[0].size < 40


# ---------------------------------------------------------------------------- recorder
_FAKE_RPS = """
import numpy as np
class Robotarium:
    def __init__(self, number_of_robots=-1, show_figure=False, sim_in_real_time=True,
                 initial_conditions=None):
        self.number_of_robots = number_of_robots
        self._poses = np.array(initial_conditions, dtype=float)
        self._errors = {"boundary": 2}
        self.initializing = True
        for _ in range(3):  # three start-up reads, as V2's constructor does
            self.get_poses(); self.step()
        self.initializing = False
    def get_poses(self):
        return self._poses.copy()
    def set_velocities(self, ids, v):
        self._v = v
    def step(self):
        pass
    def debug(self):
        print("DEBUG END")
"""

_SCRIPT = """
import numpy as np
import testbed_record
testbed_record.recorder.meta.update({"experiment": "fake", "target": "v2"})
from rps.robotarium import Robotarium
x0 = np.array([[0.0, 0.5, 1.7], [0.0, 0.0, 0.0], [0.0, np.pi, 0.0]])
r = Robotarium(number_of_robots=3, initial_conditions=x0)
for k in range(4):
    x = r.get_poses()
    if k == 1:   # robots 0 and 1 face each other 0.1 m apart: offset centres 0.05 m apart
        r._poses[:2, 1] = [0.1, 0.0]
    if k == 2:
        r._poses[:2, 1] = [0.5, 0.0]
    r.set_velocities(np.array([0, 2]), np.full((2, 2), 0.01 * k))
    r.step()
r.debug()
print("AFTER")
"""


def test_recorder_saves_rows_and_counts_what_the_poses_show(tmp_path):
    (tmp_path / "rps").mkdir()
    (tmp_path / "rps" / "__init__.py").write_text("")
    (tmp_path / "rps" / "robotarium.py").write_text(_FAKE_RPS)
    (tmp_path / "testbed_record.py").write_text((TEMPLATES / "testbed_record.py").read_text())
    (tmp_path / "main.py").write_text(_SCRIPT)
    proc = subprocess.run(
        [sys.executable, "main.py"], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    # the summary comes right after the script's end call, before what follows it
    assert lines.index("DEBUG END") < len(lines) - 2 and lines[-1] == "AFTER"
    summary = json.loads(lines[-2].split("robotarium run summary: ", 1)[1])
    assert summary["startup_steps"] == 3 and summary["experiment_steps"] == 4
    # robot 2 starts at x = 1.7 > 1.6: outside at all 4 experiment reads; one colliding pair at
    # the read after k = 1 (the poses are moved after that read, so the k = 2 read sees them)
    assert summary["boundary"] == 4 and summary["collision"] == 1
    assert summary["rps_errors"] == {"boundary": 2}
    from analysis.testbed import load_testbed_run

    (tmp_path / "log.txt").write_text(proc.stdout)
    run = load_testbed_run(tmp_path)
    assert run.signals is None and run.log_summary == summary
    assert np.array_equal(run.startup, [True] * 3 + [False] * 4)
    poses = run.poses()
    assert poses.shape == (7, 3, 3) and poses[5, 0, 1] == 0.1
    vel = run.velocities()
    assert np.all(np.isnan(vel[:, :, 1])) and np.allclose(vel[3:, 0, 0], 0.01 * np.arange(4))
    assert np.all(np.isnan(vel[:3]))  # start-up rows: the fake sent nothing


def test_loader_refuses_what_is_not_a_testbed_run(tmp_path):
    from analysis.testbed import load_testbed_run

    with pytest.raises(ConfigError, match="no robotarium_run_meta.npy"):
        load_testbed_run(tmp_path)
    np.save(tmp_path / "robotarium_run_robots.npy", np.zeros((2, 6)))
    np.save(tmp_path / "robotarium_run_meta.npy", np.arange(3.0))
    with pytest.raises(ConfigError, match="uint8 vector of JSON"):
        load_testbed_run(tmp_path)
    meta = {"format": 1, "n_robots": 2, "robots_columns": {}, "signals_columns": None}
    raw = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.save(tmp_path / "robotarium_run_meta.npy", raw)
    with pytest.raises(ConfigError, match=r"shape \(2, 6\) does not match N = 2"):
        load_testbed_run(tmp_path)
    meta["format"] = 9
    np.save(
        tmp_path / "robotarium_run_meta.npy", np.frombuffer(json.dumps(meta).encode(), np.uint8)
    )
    with pytest.raises(ConfigError, match="format 9, expected 1"):
        load_testbed_run(tmp_path)


# ---------------------------------------------------------------------------- export decisions
def test_export_target_defaults_to_v2():
    from harness.cli import build_parser

    args = build_parser().parse_args(["export", "fig2-transport-v1", "--out", "o"])
    assert args.api == "v2" and not args.dry_run


def test_fig1_is_refused_as_a_double_integrator_experiment(tmp_path):
    from harness.export import export_experiment
    from harness.export.commands import resolved_config

    with pytest.raises(ExportError, match="double-integrator experiment .* no Robotarium"):
        export_experiment(resolved_config("fig1-shape-v1"), target="v2", out_dir=tmp_path / "o")
    assert not (tmp_path / "o").exists()


def test_startup_warning_decides_on_crowding_then_measures(monkeypatch):
    import harness.startup
    from harness.export import startup

    row = np.vstack((-1.0 + 0.3 * np.arange(4), np.full(4, -0.6), np.zeros(4)))
    spread = np.array([[-1.0, 0.0, 1.0], [0.0, 0.3, -0.3], [0.0, 1.0, 2.0]])
    calls = []

    def fake(poses, *, seed, solver="rps", max_time=600.0):
        calls.append((poses.shape, seed, solver, max_time))
        return fake.value

    monkeypatch.setattr(harness.startup, "simulate_startup", fake)
    fake.value = 344.0
    assert startup.startup_warning(row, target="v1") is None  # V1 has no start-up phase
    assert startup.startup_warning(spread, target="v2") is None
    assert calls == []  # spread-out poses near the chargers are not simulated
    note = startup.startup_warning(row, target="v2", seed=5)
    assert "takes 344 s" in note and "seed 5" in note and "0.30 m apart" in note
    assert calls == [((3, 4), 5, "harness", startup.STARTUP_MAX_S)]
    fake.value = math.inf
    assert "has not reached them after 300 s" in startup.startup_warning(row, target="v2")
    fake.value = 20.0  # crowded but measured fast: no warning
    assert startup.startup_warning(row, target="v2") is None
    # without the harness's simulation: the estimate, said to be one
    monkeypatch.setitem(sys.modules, "harness.startup", None)
    note = startup.startup_warning(row, target="v2")
    assert "an estimate" in note and "block each other" in note
    with pytest.raises(ShapeError, match=r"shape \(3, N\)"):
        startup.startup_warning(np.zeros((2, 3)), target="v2")


def test_startup_lower_bound_is_the_slowest_straight_drive():
    from harness.export.startup import estimate_startup_time

    # one robot exactly above the middle charger (x = 0), 0.945 m from it: 0.945/0.2 + 2 * 1.5 s
    bound, gap = estimate_startup_time(np.array([[0.0], [0.0], [0.0]]))
    assert bound == pytest.approx((2.0 - 0.11) / 2 / 0.2 + 3.0) and gap == math.inf


def test_runner_tells_v1_from_v2_by_the_constructor():
    from harness.export.rps_runner import _is_v2

    class V1:
        def __init__(self, number_of_robots=-1, show_figure=True, sim_in_real_time=True):
            pass

    class V2:
        def __init__(self, **kwargs):
            pass

    assert not _is_v2(V1) and _is_v2(V2)


# ---------------------------------------------------------------------------- on the V2 code
def _export_and_run(tmp_path, target, overrides=(), script_args=(), skip_startup=False):
    from harness.export import export_experiment, export_script
    from harness.export.commands import dry_run, resolved_config

    out = tmp_path / "export"
    if str(target).endswith(".py"):
        export_script(target, target="v2", out_dir=out)
    else:
        export_experiment(resolved_config(target, list(overrides)), target="v2", out_dir=out)
    res = dry_run(
        out,
        rps_path=V2,
        out_dir=tmp_path / "returned",
        script_args=script_args,
        skip_startup=skip_startup,
    )
    assert res["api"] == "v2" and str(V2) in res["rps_file"]
    # V2 adds a key only when it counts one; actuator-limit steps are a warning, not an error
    hard = set(res["rps_errors"]) & {"robots_too_close", "robots_outside_boundaries"}
    assert not hard, res["rps_errors"]
    assert res["master_counts"]["collision"] == 0 and res["master_counts"]["boundary"] == 0
    log = (tmp_path / "returned" / "log.txt").read_text()
    assert "your script will run on the robotarium!" in log.lower()  # both of V2's OK lines
    assert "Errors detected" not in log
    return res


def _analyze(tmp_path, compare=None):
    from analysis.testbed import analyze

    return analyze(tmp_path / "returned", tmp_path / "analysis", compare=compare, figures=False)


def _harness_run(tmp_path, exp_id, overrides=()):
    from experiments.commands import run_job

    out = tmp_path / "harness"
    run_job({"target": exp_id, "overrides": list(overrides), "out": str(out), "figures": False})
    return out


def _check_experiment(tmp_path, exp_id, overrides=(), atol=2e-3):
    res = _export_and_run(tmp_path, exp_id, overrides)
    summary = res["summary"]
    assert summary["startup_steps"] > 0 and summary["collision"] == summary["boundary"] == 0
    run = _harness_run(tmp_path, exp_id, overrides)
    doc = _analyze(tmp_path, compare=run)
    m = doc["metrics"]
    assert m["collisions"] == 0 and m["boundary_violations"] == 0
    # the analysis recomputes the errors the script printed, from the same saved signals
    assert m["gamma_final"] == pytest.approx(summary["gamma"], abs=1e-15)
    assert m["e_s_final"] == pytest.approx(summary["e_s"], abs=1e-15)
    rows = {r["metric"]: r for r in doc["compare"]["rows"]}
    assert doc["compare"]["same_config"]
    for key in ("gamma_final", "e_g_final_m", "e_s_final", "e_theta_final_rad"):
        assert abs(rows[key]["difference"]) <= atol, rows[key]
    assert (tmp_path / "analysis" / "compare.md").is_file()
    return doc


@needs_v2
@pytest.mark.slow
def test_fig2_short_v2_export_runs_on_v2_code_and_comes_back_through_analyze(tmp_path):
    # the representative for CI: fig2 for 30 s (start-up phase included)
    _check_experiment(tmp_path, "fig2-transport-v1", ["duration_s=30"])


@needs_v2
@pytest.mark.heavy
@pytest.mark.slow  # heavy implies slow: -m "not slow" replaces -m "not heavy"
@pytest.mark.parametrize("exp_id", ["fig2-transport-v1", "fig3-obstacles-v1"])
def test_full_v2_export_runs_on_v2_code(tmp_path, exp_id):
    _check_experiment(tmp_path, exp_id)


@needs_v2
@pytest.mark.heavy
@pytest.mark.slow  # heavy implies slow: -m "not slow" replaces -m "not heavy"
@pytest.mark.parametrize(
    "name", sorted(p.name for p in (ROOT / "examples").glob("*.py") if p.name != "__init__.py")
)
def test_every_example_v2_export_runs_on_v2_code(tmp_path, name):
    res = _export_and_run(tmp_path, ROOT / "examples" / name)
    assert res["summary"]["collision"] == 0 and res["summary"]["boundary"] == 0
    doc = _analyze(tmp_path)
    assert doc["metrics"]["collisions"] == 0 and doc["metrics"]["boundary_violations"] == 0
    assert doc["metrics"]["experiment_steps"] == res["summary"]["experiment_steps"]


def test_dry_run_refuses_a_folder_without_rps(tmp_path):
    from harness.export.commands import dry_run

    with pytest.raises(ExportError, match="holds no rps/robotarium.py"):
        dry_run(tmp_path, rps_path=tmp_path)


@pytest.mark.slow
def test_v2_dry_run_on_the_harness(tmp_path):
    # the harness standing in for rps (its V2 names and debug()), a short fig3 with the QP
    from harness.export import export_experiment
    from harness.export.commands import dry_run, resolved_config

    config = resolved_config("fig3-obstacles-v1", ["duration_s=2"])
    export_experiment(config, target="v2", out_dir=tmp_path / "e")
    res = dry_run(tmp_path / "e", out_dir=tmp_path / "returned")
    assert res["rps_file"] == "harness"
    assert res["summary"]["steps"] == round(2 / config["dt_s"])
    doc = _analyze(tmp_path)
    assert doc["metrics"]["gamma_final"] == pytest.approx(res["summary"]["gamma"], abs=1e-15)


@pytest.mark.slow
def test_cli_v1_dry_run_on_the_harness_then_analyze_with_compare(tmp_path, capsys):
    from harness.cli import main as cli_main

    out = tmp_path / "e"
    args = ["export", "fig2-transport-v1", "--target", "v1", "--out", str(out), "--dry-run"]
    rc = cli_main([*args, "--set", "duration_s=2"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "dry run (v1 API, rps harness)" in text
    returned = tmp_path / "e.dry-run"
    assert (returned / "log.txt").is_file() and (returned / "robotarium_run_meta.npy").is_file()
    sim = _harness_run(tmp_path, "fig2-transport-v1", ["duration_s=2"])
    rc = cli_main(["analyze", str(returned), "--out", str(tmp_path / "a"), "--compare", str(sim)])
    text = capsys.readouterr().out
    assert rc == 0, text
    for name in ("run.json", "run.npz", "metrics.json", "report.md", "compare.md"):
        assert (tmp_path / "a" / name).is_file(), name
    assert (tmp_path / "a" / "compare_errors.png").is_file()
    comp = json.loads((tmp_path / "a" / "compare.json").read_text())
    rows = {r["metric"]: r for r in comp["rows"]}
    # V1 on the harness without a start-up phase: the very same run as `harness run`
    assert rows["e_s_final"]["difference"] == 0.0 and comp["same_config"]
    # a harness run of another experiment is refused
    other = tmp_path / "other"
    from experiments.commands import run_job

    run_job({"target": "fig3-obstacles-v1", "overrides": ["duration_s=1"], "out": str(other)})
    rc = cli_main(["analyze", str(returned), "--out", str(tmp_path / "b"), "--compare", str(other)])
    assert rc == 2 and "is of 'fig3-obstacles-v1'" in capsys.readouterr().err
