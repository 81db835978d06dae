"""A run that raises mid-run keeps its data: partial log, verdict "failed", step, time, error."""

import json

import numpy as np
import pytest

from analysis.runlog import RunLog
from experiments.runfolder import run_to_folder
from experiments.runner import RunFailedError, run_experiment
from formation import FormationController
from formation.errors import DivergenceError, InfeasibleSafetyQP
from formation.safety import SafetyFilter
from harness.cli import main


def _raise_on_call(monkeypatch, cls, n, exc):
    """Make ``cls.__call__`` raise ``exc`` on its ``n``-th call (0-based)."""
    real = cls.__call__
    calls = {"n": 0}

    def wrapper(self, *args, **kwargs):
        k = calls["n"]
        calls["n"] += 1
        if k == n:
            raise exc
        return real(self, *args, **kwargs)

    monkeypatch.setattr(cls, "__call__", wrapper)


@pytest.mark.slow
def test_filter_raising_mid_run_cli(tmp_path, monkeypatch, capsys):
    # fig3: the safety filter is called once per control step k = 0, 1, ...; it raises at k = 20
    _raise_on_call(monkeypatch, SafetyFilter, 20, InfeasibleSafetyQP("no input satisfies row 3"))
    out = tmp_path / "o"
    code = main(["run", "fig3-obstacles-v1", "--out", str(out), "--set", "duration_s=3"])
    assert code == 1
    std = capsys.readouterr()
    assert std.out.splitlines()[-1] == "verdict: failed (error)"
    assert (
        "harness run: error: the run failed at step 20 (t = 0.660 s): "
        "InfeasibleSafetyQP: no input satisfies row 3 (at " in std.err
    )
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["verdict"]["verdict"] == "failed" and doc["verdict"]["reasons"] == ["error"]
    fail = doc["failure"]
    assert fail["type"] == "InfeasibleSafetyQP" and fail["message"] == "no input satisfies row 3"
    assert fail["step"] == 20 and fail["t_s"] == pytest.approx(20 * 0.033)
    assert fail["where"].endswith(".py:" + fail["where"].rsplit(":", 1)[1])
    assert "traceback" not in fail
    assert "InfeasibleSafetyQP: no input satisfies row 3" in (out / "error.txt").read_text()
    log = RunLog.load(out)  # the partial log, steps 0..19, consistent
    assert log["t"].shape == (20,) and log["t"][-1] == pytest.approx(19 * 0.033)
    assert log["P"].shape == (20, 2, 4)
    assert log.summary["failure"]["step"] == 20
    assert doc["metrics"]["min_robot_distance_m"] > 0  # metrics of what was recorded


@pytest.mark.slow
def test_script_raising_without_a_robotarium(tmp_path, monkeypatch):
    # fig1 (no Robotarium): the controller raises in step 15, after step 14 was recorded
    _raise_on_call(monkeypatch, FormationController, 15, DivergenceError("state exploded"))
    with pytest.raises(RunFailedError) as info:
        run_experiment("fig1-scale-v1", overrides=["duration_s=0.5"])
    assert isinstance(info.value.__cause__, DivergenceError)
    result = info.value.result
    assert result.failure["step"] == 15 and result.failure["t_s"] == pytest.approx(0.15)
    assert result.log["t"].shape == (15,)
    doc = run_to_folder("fig1-scale-v1", tmp_path / "o", overrides=["duration_s=0.5"])
    # (the wrapper only raises once: this second run completes)
    assert doc["verdict"]["verdict"] == "completed"


def test_failure_at_the_first_step_still_writes_a_document(tmp_path, monkeypatch):
    _raise_on_call(monkeypatch, SafetyFilter, 0, ValueError("bad obstacle"))
    doc = run_to_folder("fig3-obstacles-v1", tmp_path / "o", overrides=["duration_s=1"])
    assert doc["verdict"]["line"] == "failed (error)"
    assert doc["failure"]["step"] == 0 and doc["failure"]["t_s"] == 0.0
    assert doc["metrics"] == {} and "no signal" in doc["metrics_error"]
    assert RunLog.load(tmp_path / "o")["t"].shape == (0,)
    saved = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert saved["failure"] == doc["failure"]


def test_failed_rerun_goes_beside_the_previous_results(tmp_path, monkeypatch):
    out = tmp_path / "o"
    run_to_folder("fig1-scale-v1", out, seed=1, overrides=["duration_s=0.2"], figures=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    _raise_on_call(monkeypatch, FormationController, 3, DivergenceError("nan"))
    doc = run_to_folder(
        "fig1-scale-v1", out, seed=2, overrides=["duration_s=0.2"], figures=False, overwrite=True
    )
    assert doc["verdict"]["line"] == "failed (diverged)"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # intact
    aside = tmp_path / doc["out"]
    assert aside.parent == tmp_path and aside.name.startswith("o.failed-")
    assert json.loads((aside / "metrics.json").read_text())["seed"] == 2
    assert np.asarray(RunLog.load(aside)["t"]).shape == (3,)


def test_regress_reports_a_failed_run_and_writes_no_golden(tmp_path, monkeypatch, capsys):
    import analysis.regress as regress

    monkeypatch.setattr(regress, "GOLDEN_DIR", tmp_path)
    _raise_on_call(monkeypatch, FormationController, 2, RuntimeError("boom"))
    assert main(["regress", "--only", "fig1-shape-v1", "--jobs", "1", "--update"]) == 1
    out = capsys.readouterr()
    assert "fig1-shape-v1: FAIL (failed (error))" in out.out
    assert "RuntimeError: boom" in out.err
    assert not list(tmp_path.iterdir())
