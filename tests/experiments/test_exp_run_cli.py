"""``harness run`` / ``reproduce`` as a user meets them: folders, errors, verdict line, output."""

import dataclasses
import io
import json
import os
import stat

import pytest

from experiments.runfolder import OutputExistsError
from formation.safety import SafetyFilter
from harness.cli import main
from harness.progress import display_available, progress_bar

SHORT = ["--set", "duration_s=0.1"]


@pytest.mark.slow
def test_run_without_out_makes_a_new_folder_each_time(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "fig1-scale-v1", "--seed", "3", *SHORT]) == 0
    assert main(["run", "fig1-scale-v1", "--seed", "3", *SHORT]) == 0
    out = capsys.readouterr().out
    folders = sorted((tmp_path / "runs" / "fig1-scale-v1").iterdir())
    assert len(folders) == 2
    assert all(f.name.endswith(("-seed3", "-seed3-2")) for f in folders)
    assert all((f / "metrics.json").is_file() for f in folders)
    assert not (tmp_path / "results").exists()  # never reproduce's folder
    assert out.splitlines()[-1] == "verdict: completed"
    assert out.count("verdict:") == 2  # one line per run


@pytest.mark.slow
def test_seed_from_the_config_names_the_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "fig1-scale-v1", *SHORT]) == 0
    (folder,) = (tmp_path / "runs" / "fig1-scale-v1").iterdir()
    assert folder.name.endswith("-seed0")  # the config's seed


def test_bad_set_leaves_no_folder(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["run", "fig1-scale-v1", "--set", "duration_s=-1"]) == 2
    assert "duration_s" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


@pytest.mark.slow
def test_non_empty_out_is_refused_unless_overwrite(tmp_path, capsys):
    out = tmp_path / "o"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert main(["run", "fig1-scale-v1", "--out", str(out), *SHORT]) == 2
    err = capsys.readouterr().err
    assert (
        f"harness run: error: --out {str(out)!r} is not empty; pass --overwrite to replace it "
        "whole, or choose a new folder"
    ) in err
    assert [p.name for p in out.iterdir()] == ["notes.txt"]
    assert main(["run", "fig1-scale-v1", "--out", str(out), "--overwrite", *SHORT]) == 0
    names = {p.name for p in out.iterdir()}
    assert "notes.txt" not in names and "metrics.json" in names


@pytest.mark.slow
def test_umask_applies_to_every_output_file(tmp_path):
    old = os.umask(0o077)
    try:
        # --pdf: the PDFs are output files too
        assert main(["run", "fig1-scale-v1", "--out", str(tmp_path / "a"), "--pdf", *SHORT]) == 0
    finally:
        os.umask(0o022)
    try:
        assert main(["run", "fig1-scale-v1", "--out", str(tmp_path / "b"), "--pdf", *SHORT]) == 0
    finally:
        os.umask(old)
    for name, want_file, want_dir in (("a", 0o600, 0o700), ("b", 0o644, 0o755)):
        folder = tmp_path / name
        assert stat.S_IMODE(folder.stat().st_mode) == want_dir
        modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in folder.iterdir()}
        assert len(modes) >= 7 and set(modes.values()) == {want_file}, modes


def _fallback_on(monkeypatch, steps):
    """Make the safety filter report its fallback at the given control steps."""
    real = SafetyFilter.__call__
    calls = {"n": 0}

    def wrapper(self, *args, **kwargs):
        res = real(self, *args, **kwargs)
        k = calls["n"]
        calls["n"] += 1
        return (
            dataclasses.replace(res, fallback="brake", status="infeasible") if k in steps else res
        )

    monkeypatch.setattr(SafetyFilter, "__call__", wrapper)


@pytest.mark.slow
def test_fallbacks_never_print_no_errors(tmp_path, monkeypatch, capsys):
    _fallback_on(monkeypatch, {3, 4, 10})
    out = tmp_path / "o"
    assert main(["run", "fig3-obstacles-v1", "--out", str(out), "--set", "duration_s=1"]) == 0
    text = capsys.readouterr().out
    assert "No errors in your simulation!" not in text
    assert "No Robotarium errors; 3 safety-filter fallbacks" in text
    assert text.splitlines()[-1].startswith("verdict: completed with 3 fallbacks")
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["verdict"]["verdict"] == "completed with fallbacks"


@pytest.mark.slow
def test_clean_robotarium_run_keeps_the_rps_text(tmp_path, capsys):
    assert main(["run", "fig3-obstacles-v1", "--out", str(tmp_path / "o"), *SHORT]) == 0
    text = capsys.readouterr().out
    assert "No errors in your simulation! Acceptance of your experiment is likely!" in text
    assert text.splitlines()[-1] == "verdict: completed"


@pytest.mark.slow
def test_collisions_fail_the_run(tmp_path, monkeypatch, capsys):
    import harness.checks

    real = harness.checks.ErrorChecker.counts

    def collided(self):
        return {**real(self), "collision": 2}

    monkeypatch.setattr(harness.checks.ErrorChecker, "counts", collided)
    assert main(["run", "fig3-obstacles-v1", "--out", str(tmp_path / "o"), *SHORT]) == 1
    assert capsys.readouterr().out.splitlines()[-1] == "verdict: failed (collisions)"
    doc = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert doc["verdict"]["reasons"] == ["collisions"] and "failure" not in doc


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out.startswith("harness ") and out.split()[1][0].isdigit()


@pytest.mark.slow
def test_show_without_display_warns_and_runs_headless(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    seen = {}
    import experiments.runfolder as rf

    real = rf.run_to_folder

    def spy(*args, **kwargs):
        seen["show"] = kwargs["show"]
        return real(*args, **kwargs)

    monkeypatch.setattr(rf, "run_to_folder", spy)
    assert main(["run", "fig1-scale-v1", "--out", str(tmp_path / "o"), "--show", *SHORT]) == 0
    err = capsys.readouterr().err
    assert "harness run: warning: --show: matplotlib backend 'Agg' cannot open a window" in err
    assert "running headless" in err and seen["show"] is False


def test_display_available_rules():
    assert display_available({}, "linux", "TkAgg") == (
        False,
        "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)",
    )
    assert display_available({"DISPLAY": ":0"}, "linux", "TkAgg") == (True, "")
    assert display_available({"WAYLAND_DISPLAY": "w"}, "linux", "QtAgg")[0]
    assert not display_available({"DISPLAY": ":0"}, "linux", "agg")[0]
    assert display_available({}, "darwin", "macosx")[0]  # no DISPLAY needed there


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_progress_bar_only_on_a_terminal():
    tty, pipe = _Tty(), io.StringIO()
    with progress_bar(10, "run", unit="step", stream=tty) as bar:
        bar.update(4)
        bar.refresh()
    text = tty.getvalue()
    assert "run:  40%" in text and "4/10" in text and "step/s" in text
    assert "<" in text.split("4/10")[1]  # elapsed<remaining: the ETA
    with progress_bar(10, "run", stream=pipe) as bar:
        bar.update(10)
    assert pipe.getvalue() == "" and bar.disable
    quiet = _Tty()
    with progress_bar(10, "run", stream=quiet, quiet=True) as bar:
        bar.update(5)
    assert quiet.getvalue() == ""


@pytest.mark.slow
def test_reproduce_replaces_its_folder_and_refuses_others(tmp_path, monkeypatch, capsys):
    import experiments.commands as commands

    real = commands.reproduce_jobs

    def short(out, **kw):
        jobs = [j for j in real(out, **kw) if j["target"] == "fig1-scale-v1"]
        for j in jobs:
            j["overrides"] = [*j["overrides"], "duration_s=0.1"]
        return jobs

    monkeypatch.setattr(commands, "reproduce_jobs", short)
    out = tmp_path / "results"
    args = ["reproduce", "--out", str(out), "--jobs", "1", "--no-gif", "--quiet"]
    assert main(args) == 0
    (out / "fig1-scale-v1" / "stale.png").write_bytes(b"from before")
    assert main(args) == 0  # a previous reproduce output: replaced whole
    assert not (out / "fig1-scale-v1" / "stale.png").exists()
    assert (out / "report.md").read_text().startswith("# Reproduction report")
    assert capsys.readouterr().err == ""  # --quiet
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("keep")
    assert main(["reproduce", "--out", str(other), "--jobs", "1", "--no-gif"]) == 2
    assert "is not empty; pass --overwrite" in capsys.readouterr().err
    assert [p.name for p in other.iterdir()] == ["thesis.tex"]
    assert issubclass(OutputExistsError, ValueError)
