import json

import pytest

import analysis.regress as regress
import experiments.commands as commands
from experiments.registry import EXPERIMENTS, get, resolve_target
from formation.errors import ConfigError
from harness.cli import main


def test_list_shows_every_id_with_description(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for eid in EXPERIMENTS:
        assert eid in out
    assert "Fig. 1(c): rotation only" in out


def test_unknown_id_is_a_clear_error(capsys):
    assert main(["run", "fig1-rotaton-v1"]) == 2
    err = capsys.readouterr().err
    assert "unknown experiment id 'fig1-rotaton-v1' (did you mean 'fig1-rotation-v1'?)" in err
    with pytest.raises(ConfigError, match="does not exist"):
        resolve_target("nope.yaml")
    with pytest.raises(ConfigError, match="see `harness list`"):
        get("fig9-v1")


def test_run_writes_log_metrics_and_figures(tmp_path, capsys):
    out = tmp_path / "scale"
    code = main(
        [
            "run",
            "fig1-scale-v1",
            "--out",
            str(out),
            "--seed",
            "5",
            "--set",
            "duration_s=0.5",
            "--coupled",
        ]
    )
    assert code == 0
    names = {p.name for p in out.iterdir()}
    assert {
        "run.npz",
        "run.json",
        "metrics.json",
        "top_view.png",
        "top_view.pdf",
        "errors.png",
        "errors.pdf",
    } <= names
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["experiment"] == "fig1-scale-v1" and doc["seed"] == 5
    assert doc["config"]["coupled"] is True and doc["config"]["duration_s"] == 0.5
    assert set(doc["timing"]["control_cycle_ms"]) == {"median", "p95", "max"}
    assert "e_s_final" in capsys.readouterr().out


def test_run_yaml_path(tmp_path):
    src = EXPERIMENTS["fig1-translation-v1"].config
    path = tmp_path / "mine.yaml"
    path.write_text(src.read_text())
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--set", "duration_s=0.2"]) == 0
    assert (tmp_path / "o" / "run.json").is_file()


def test_regress_update_then_pass_then_fail(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(regress, "GOLDEN_DIR", tmp_path)
    args = ["regress", "--only", "fig1-shape-v1", "--jobs", "1"]
    assert main([*args, "--update"]) == 0
    assert main(args) == 0
    assert "fig1-shape-v1: ok" in capsys.readouterr().out
    path = tmp_path / "fig1-shape-v1.json"
    doc = json.loads(path.read_text())
    doc["metrics"]["gamma_final"] *= 1.01
    path.write_text(json.dumps(doc))
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "fig1-shape-v1: FAIL" in out and "gamma_final: measured" in out


def test_regress_unknown_id():
    with pytest.raises(ConfigError, match="unknown experiment id"):
        commands.cmd_regress(type("A", (), {"only": ["x"], "jobs": 1, "update": False})())


def test_reproduce_writes_report(tmp_path, monkeypatch, capsys):
    real = commands.reproduce_jobs

    def short(out, **kw):
        jobs = [
            j for j in real(out, **kw) if j["target"] in ("fig1-rotation-v1", "fig3-obstacles-v1")
        ]
        for j in jobs:
            j["overrides"] = [*j["overrides"], "duration_s=1.0"]
        return jobs

    monkeypatch.setattr(commands, "reproduce_jobs", short)
    assert main(["reproduce", "--out", str(tmp_path), "--jobs", "1", "--no-gif"]) == 0
    report = (tmp_path / "report.md").read_text()
    assert "| C3.2 | Fig. 3: min mesh-node-to-obstacle-centre distance |" in report
    assert (tmp_path / "fig1-rotation-v1" / "coupled_vs_uncoupled.png").is_file()
    assert "(fig1-rotation-v1/coupled_vs_uncoupled.png)" in report
    assert "## Coupled vs uncoupled (Fig. 1)" in report
    assert (tmp_path / "coupled" / "fig1-rotation-v1" / "metrics.json").is_file()
    assert (tmp_path / "fig3-obstacles-v1" / "obstacle_distance.png").is_file()
    err = capsys.readouterr().err
    assert "[3/3]" in err


def test_metrics_recomputed_from_the_saved_log_match(tmp_path):
    from analysis.metrics import compute_metrics
    from analysis.runlog import RunLog

    out = tmp_path / "r"
    assert main(["run", "fig3-obstacles-v1", "--out", str(out), "--set", "duration_s=2"]) == 0
    saved = json.loads((out / "metrics.json").read_text())["metrics"]
    assert compute_metrics(RunLog.load(out)) == saved


def test_run_jobs_in_processes_keeps_job_order():
    msgs = []
    jobs = [
        {"target": eid, "overrides": ["duration_s=0.3"], "out": None, "label": eid}
        for eid in ("fig1-scale-v1", "fig1-shape-v1", "fig1-rotation-v1")
    ]
    res = commands.run_jobs(jobs, 2, msgs.append)
    assert [r["doc"]["experiment"] for r in res] == [j["target"] for j in jobs]
    assert msgs[0] == "running 3 run(s) in 2 process(es) ..."
    assert sorted(m.split("]")[0] for m in msgs[1:]) == ["[1/3", "[2/3", "[3/3"]


@pytest.mark.parametrize("command", ["reproduce", "regress"])
def test_jobs_must_be_positive(command, tmp_path, capsys):
    args = [command, "--jobs", "0"] + (["--out", str(tmp_path)] if command == "reproduce" else [])
    assert main(args) == 2
    assert "--jobs must be a positive integer, got 0" in capsys.readouterr().err


def test_run_interrupted_while_saving_leaves_no_metrics_json(tmp_path, monkeypatch):
    # a complete earlier run in the folder, then a rerun that dies while drawing its figures:
    # the folder must not keep the old metrics.json beside the new run log
    import analysis.figures

    out = tmp_path / "r"
    job = {"target": "fig1-scale-v1", "overrides": ["duration_s=0.2"], "seed": 1, "out": str(out)}
    commands.run_job(job)
    assert json.loads((out / "metrics.json").read_text())["seed"] == 1

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis.figures, "make_figures", interrupted)
    with pytest.raises(KeyboardInterrupt):
        commands.run_job({**job, "seed": 2})
    names = {p.name for p in out.iterdir()}
    assert "metrics.json" not in names
    assert not [n for n in names if n.endswith(".tmp")]
    assert json.loads((out / "run.json").read_text())["seed"] == 2  # the new log, complete


@pytest.mark.parametrize("command", ["run", "reproduce"])
def test_out_that_is_a_file_is_refused_before_any_run(command, tmp_path, capsys, monkeypatch):
    def no_run(*args, **kwargs):
        raise AssertionError("ran an experiment although --out is unusable")

    monkeypatch.setattr(commands, "run_job", no_run)
    monkeypatch.setattr(commands, "run_jobs", no_run)
    afile = tmp_path / "afile"
    afile.write_text("mine")
    target = ["fig1-scale-v1"] if command == "run" else []
    for out in (afile, afile / "sub"):
        assert main([command, *target, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert f"--out {str(out)!r}: {str(afile)!r} exists and is not a folder" in err
    assert afile.read_text() == "mine"
