import json
import math

import numpy as np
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


@pytest.mark.slow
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
            "--pdf",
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


@pytest.mark.slow
def test_run_yaml_path(tmp_path):
    src = EXPERIMENTS["fig1-translation-v1"].config
    path = tmp_path / "mine.yaml"
    path.write_text(src.read_text())
    assert main(["run", str(path), "--out", str(tmp_path / "o"), "--set", "duration_s=0.2"]) == 0
    assert (tmp_path / "o" / "run.json").is_file()


@pytest.mark.slow
def test_regress_update_mechanism_writes_a_golden_that_then_passes_and_detects_a_change(
    tmp_path, monkeypatch, capsys
):
    """The mechanism only: ``--update`` writes a golden file that the next run reads back and
    passes, and an edited golden is detected.  It compares the code with a golden it has just
    written, so it says nothing about whether the behaviour is right; the committed goldens are
    checked in the test below and in tests/experiments/test_exp_determinism.py."""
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


def test_regress_against_the_committed_golden_passes_and_tolerances_bite(
    tmp_path, monkeypatch, capsys
):
    """Behaviour: the run matches the committed analysis/golden file (written when the
    experiment was validated, not by this test), and a golden moved by less than a metric's
    documented tolerance still passes while one moved by more fails."""
    eid = "fig1-shape-v1"
    committed = json.loads(regress.golden_path(eid).read_text())
    args = ["regress", "--only", eid, "--jobs", "1"]
    real, runs = commands.run_jobs, []

    def run_once(*a, **kw):  # the experiment is deterministic: run it once, compare 4 times
        if not runs:
            runs.append(real(*a, **kw))
        return runs[0]

    monkeypatch.setattr(commands, "run_jobs", run_once)
    assert main(args) == 0
    assert f"{eid}: ok" in capsys.readouterr().out
    # gamma_final: |m − g| <= 1e-8 + 1e-3·|g| (analysis/regress.TOLERANCES); the shape start
    # (side midpoints 0.15 m in, corners 0.075 m out) decays from γ0 ≈ 0.034 m² to ≈ 0.0016 m²
    tol = regress.TOLERANCES["gamma_final"]
    g = committed["metrics"]["gamma_final"]
    assert 0.001 < g < 0.003
    allowed = tol.abs + tol.rel * abs(g)
    monkeypatch.setattr(regress, "GOLDEN_DIR", tmp_path)
    for shift, code in ((0.5 * allowed, 0), (2.0 * allowed, 1)):
        doc = json.loads(json.dumps(committed))
        doc["metrics"]["gamma_final"] = g + shift
        (tmp_path / f"{eid}.json").write_text(json.dumps(doc))
        assert main(args) == code, shift
        out = capsys.readouterr().out
        assert ("gamma_final: measured" in out) == (code == 1)
    # a metric that does not apply here (no Robotarium checks in Fig. 1: None) matches only None
    assert committed["metrics"]["collisions"] is None
    doc = json.loads(json.dumps(committed))
    doc["metrics"]["collisions"] = 0
    (tmp_path / f"{eid}.json").write_text(json.dumps(doc))
    assert main(args) == 1
    assert "collisions: measured" in capsys.readouterr().out


def test_regress_unknown_id():
    with pytest.raises(ConfigError, match="unknown experiment id"):
        commands.cmd_regress(type("A", (), {"only": ["x"], "jobs": 1, "update": False})())


@pytest.mark.slow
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
    # PNG only without --pdf; the comparison run keeps its log and metrics, not its panels
    assert not list(tmp_path.rglob("*.pdf"))
    assert not list((tmp_path / "coupled").rglob("*.png"))
    err = capsys.readouterr().err
    assert "[3/3]" in err


def test_reproduce_jobs_pdf_and_coupled_figures_only_on_request(tmp_path):
    jobs = commands.reproduce_jobs(tmp_path)
    primary = [j for j in jobs if "coupled=true" not in j["overrides"]]
    coupled = [j for j in jobs if "coupled=true" in j["overrides"]]
    assert primary and coupled
    assert primary[0]["target"] == "fig3-obstacles-v1"  # the longest run starts first
    assert all(j["figures"] and not j["pdf"] for j in primary)
    assert all(not j["figures"] and not j["gif"] and not j["pdf"] for j in coupled)
    asked = commands.reproduce_jobs(tmp_path, pdf=True, coupled_figures=True)
    assert all(j["figures"] and j["pdf"] for j in asked)
    none = commands.reproduce_jobs(tmp_path, figures=False, coupled_figures=True)
    assert not any(j["figures"] for j in none)


@pytest.mark.parametrize("n_procs", [1, 2])
def test_deferred_figures_are_the_figures_drawn_inline(tmp_path, n_procs):
    # reproduce's jobs defer their figures to render tasks (the panels and the animation of a
    # run in two tasks, drawn from the saved run.npz): the same files as drawn in the run's
    # own job, pixel for pixel, and no render key left in the results
    from PIL import Image, ImageSequence

    job = {"target": "fig3-obstacles-v1", "overrides": ["duration_s=1.0"], "gif": True}
    inline = {**job, "out": str(tmp_path / "inline"), "label": "inline"}
    deferred = {**job, "out": str(tmp_path / "deferred"), "defer_figures": True, "label": "d"}
    assert "render" not in commands.run_job(inline)
    res = commands.run_jobs([deferred], n_procs)
    assert "render" not in res[0] and res[0]["doc"]["timing"]["figures_wall_s"] > 0
    names = sorted(p.name for p in (tmp_path / "inline").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "deferred").iterdir())
    assert {"top_view.png", "obstacle_distance.png", "animation.gif"} <= set(names)
    for name in names:
        if name.endswith((".png", ".gif")):
            a, b = (Image.open(tmp_path / d / name) for d in ("inline", "deferred"))
            fa = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(a)]
            fb = [np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(b)]
            assert len(fa) == len(fb) and all(np.array_equal(x, y) for x, y in zip(fa, fb))


def test_a_failed_run_draws_its_figures_in_its_own_job(tmp_path, monkeypatch):
    # best effort, as write_run does, never deferred to render tasks
    from formation.controller import FormationController
    from formation.errors import DivergenceError

    real, calls = FormationController.__call__, []

    def fail_at_5(self, *args, **kwargs):
        calls.append(1)
        if len(calls) == 5:
            raise DivergenceError("state exploded")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(FormationController, "__call__", fail_at_5)
    job = {"target": "fig1-scale-v1", "overrides": ["duration_s=0.5"], "defer_figures": True}
    out = commands.run_job({**job, "out": str(tmp_path / "failed")})
    assert out["doc"]["verdict"]["verdict"] == "failed" and "render" not in out
    assert (tmp_path / "failed" / "top_view.png").is_file()


def _formation_errors_by_hand(P, P_d, g_d, s_d, theta_d):
    """γ (eq. 3), ‖e_g‖, e_s, e_θ of positions P (2, N) for desired shape P_d, from the
    definitions: centre both, fit the similarity H = h1 I + h2 S by least squares."""
    n = P.shape[1]
    Pb = P - P.mean(axis=1, keepdims=True)
    Db = P_d - P_d.mean(axis=1, keepdims=True)
    c = float((Db * Db).sum())
    h1 = sum(Pb[0, k] * Db[0, k] + Pb[1, k] * Db[1, k] for k in range(n)) / c
    h2 = sum(Pb[1, k] * Db[0, k] - Pb[0, k] * Db[1, k] for k in range(n)) / c
    E = Pb - np.array([[h1, -h2], [h2, h1]]) @ Db
    e_theta = math.atan2(h2, h1) - theta_d
    e_theta = math.atan2(math.sin(e_theta), math.cos(e_theta))
    e_g = math.hypot(*(P.mean(axis=1) - np.asarray(g_d)))
    return 0.5 * float((E * E).sum()), e_g, math.hypot(h1, h2) - s_d, e_theta


@pytest.mark.slow
def test_saved_metrics_match_values_recomputed_from_the_raw_log(tmp_path):
    """metrics.json against values recomputed here from the saved arrays (run.npz read with
    numpy, run.json with json; no package code): the formation errors from the final positions
    and the config's target, distances and speeds by explicit loops, counts from the summary."""
    out = tmp_path / "r"
    assert main(["run", "fig3-obstacles-v1", "--out", str(out), "--set", "duration_s=2"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    meta = json.loads((out / "run.json").read_text())
    with np.load(out / "run.npz") as z:
        sig = {k: z[k] for k in z.files}
    cfg = meta["config"]
    tgt = cfg["target"]
    assert cfg["duration_s"] == 2.0 and sig["t"][-1] == pytest.approx(2.0, abs=0.034)
    P_d = np.array(tgt["points"])
    gamma, e_g, e_s, e_theta = _formation_errors_by_hand(
        sig["P"][-1], P_d, tgt["g_d"], tgt["s_d"], tgt["theta_d"]
    )
    assert metrics["gamma_final"] == pytest.approx(gamma, rel=1e-9, abs=1e-15)
    assert metrics["e_g_final_m"] == pytest.approx(e_g, rel=1e-12)
    assert metrics["e_s_final"] == pytest.approx(e_s, rel=1e-9, abs=1e-12)
    assert metrics["e_theta_final_rad"] == pytest.approx(e_theta, rel=1e-9, abs=1e-12)
    # the run is 2 s long: no value at 10 s, and the obstacles scenario commands no single
    # variable, so no drift metrics
    assert metrics["e_s_at_10s"] is None and metrics["max_drift_e_s"] is None
    e_s_all = [_formation_errors_by_hand(P, P_d, tgt["g_d"], tgt["s_d"], 0.0)[2] for P in sig["P"]]
    assert metrics["e_s_min"] == pytest.approx(min(e_s_all), rel=1e-9, abs=1e-12)
    # closest pair of robot centres (x, y of the poses) over the run, by loops
    x = sig["x"]
    closest = min(
        math.hypot(x[k, 0, i] - x[k, 0, j], x[k, 1, i] - x[k, 1, j])
        for k in range(x.shape[0])
        for i in range(x.shape[2])
        for j in range(i + 1, x.shape[2])
    )
    assert metrics["min_robot_distance_m"] == pytest.approx(closest, rel=1e-12)
    V = sig["V"]
    fastest = max(
        math.hypot(V[k, 0, i], V[k, 1, i]) for k in range(V.shape[0]) for i in range(V.shape[2])
    )
    assert metrics["max_speed_mps"] == pytest.approx(fastest, rel=1e-12)
    assert metrics["max_abs_omega_rad_s"] == max(abs(w) for w in sig["dxu"][:, 1, :].ravel())
    assert metrics["min_obstacle_distance_m"] == min(sig["sheet_obstacle_distance"].tolist())
    assert metrics["max_stretch_ratio"] == max(sig["sheet_max_stretch"].tolist())
    errors = meta["summary"]["robotarium_errors"]
    assert [metrics[k] for k in ("collisions", "boundary_violations", "actuator_violations")] == [
        errors["collision"],
        errors["boundary"],
        errors["actuator"],
    ]
    # plausibility of the raw numbers themselves: 4 robots start 0.45 m / 0.56 m apart (a
    # rectangle, projected points 0.05 m ahead) and move slowly in 2 s
    assert 0.3 < closest < 0.46 and 0.0 < fastest < 0.2


@pytest.mark.slow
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


@pytest.mark.slow
def test_run_interrupted_while_saving_keeps_the_previous_run_whole(tmp_path, monkeypatch):
    # a complete earlier run in the folder, then a rerun that dies while drawing its figures:
    # the folder keeps the earlier run, every file of it, and nothing of the rerun
    import analysis.figures
    from experiments.runfolder import run_to_folder

    out = tmp_path / "r"
    run_to_folder("fig1-scale-v1", out, seed=1, overrides=["duration_s=0.2"])
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert json.loads(before["metrics.json"])["seed"] == 1

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(analysis.figures, "make_figures", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_to_folder("fig1-scale-v1", out, seed=2, overrides=["duration_s=0.2"], overwrite=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no stage, no lock left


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
