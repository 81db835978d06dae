"""Run folders: one writer at a time, written whole, never lost or mixed (experiments.runfolder)."""

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments.runfolder import (
    OutputExistsError,
    OutputLockedError,
    RunFolder,
    default_run_dir,
    run_to_folder,
)
from formation.errors import ConfigError, HarnessError

ROOT = Path(__file__).resolve().parents[2]
SHORT = ["--set", "duration_s=0.1"]


def _tree(path: Path) -> dict[str, bytes]:
    """Every file under ``path`` (relative name -> bytes)."""
    return {
        str(p.relative_to(path)): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()
    }


def _leftovers(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{name}."))


# --------------------------------------------------------------------------- RunFolder in-process


def test_publish_new_folder_and_nothing_left_beside(tmp_path):
    target = tmp_path / "a" / "b"
    with RunFolder(target) as f:
        assert f.path.parent == target.parent and f.path.name.startswith(".b.run-")
        assert not target.exists()  # nothing visible while the run writes
        (f.path / "x.txt").write_text("new")
    assert f.published == target
    assert _tree(target) == {"x.txt": b"new"}
    assert _leftovers(target.parent, "b") == []


def test_refuses_non_empty_without_overwrite_and_accepts_empty(tmp_path):
    target = tmp_path / "r"
    target.mkdir()
    (target / "old.txt").write_text("old")
    with pytest.raises(OutputExistsError, match=r"--out '.*/r' is not empty; pass --overwrite"):
        with RunFolder(target):
            pytest.fail("the block must not run")
    assert isinstance(OutputExistsError("x"), ConfigError)
    assert _tree(target) == {"old.txt": b"old"}
    assert _leftovers(tmp_path, "r") == []
    empty = tmp_path / "e"
    empty.mkdir()
    with RunFolder(empty) as f:
        (f.path / "n").write_text("1")
    assert _tree(empty) == {"n": b"1"}


def test_overwrite_replaces_whole_folder(tmp_path):
    # a former fig3 folder: none of its files may survive beside the new run's
    target = tmp_path / "r"
    target.mkdir()
    (target / "obstacle_distance.png").write_bytes(b"fig3")
    (target / "sub").mkdir()
    (target / "sub" / "deep.txt").write_text("old")
    with RunFolder(target, overwrite=True) as f:
        assert f.had_files
        (f.path / "metrics.json").write_text("{}")
    assert _tree(target) == {"metrics.json": b"{}"}
    assert _leftovers(tmp_path, "r") == []


def test_overwrite_never_replaces_the_current_directory(tmp_path, monkeypatch):
    work = tmp_path / "work"
    (work / "sub").mkdir(parents=True)
    (work / "thesis.tex").write_text("keep")
    for cwd in (work, work / "sub"):
        monkeypatch.chdir(cwd)
        for target in (work, Path(".") if cwd == work else Path("..")):
            with pytest.raises(OutputExistsError, match="contains the current directory"):
                RunFolder(target, overwrite=True).__enter__()
    assert (work / "thesis.tex").read_text() == "keep"
    assert _leftovers(tmp_path, "work") == []


def test_overwriting_a_symlinked_folder_replaces_the_link_only(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    (real / "keep.txt").write_text("data the link pointed to")
    (tmp_path / "o").symlink_to(real, target_is_directory=True)
    with RunFolder(tmp_path / "o", overwrite=True) as f:
        (f.path / "new").write_text("n")
    assert not (tmp_path / "o").is_symlink() and _tree(tmp_path / "o") == {"new": b"n"}
    assert _tree(real) == {"keep.txt": b"data the link pointed to"}
    assert _leftovers(tmp_path, "o") == []


def test_exception_in_block_keeps_previous_and_removes_stage(tmp_path):
    target = tmp_path / "r"
    target.mkdir()
    (target / "run.json").write_text("old run")
    with pytest.raises(RuntimeError, match="boom"):
        with RunFolder(target, overwrite=True) as f:
            (f.path / "run.json").write_text("half")
            raise RuntimeError("boom")
    assert _tree(target) == {"run.json": b"old run"}
    assert _leftovers(tmp_path, "r") == []


def test_target_that_is_a_file_is_a_config_error(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        RunFolder(tmp_path / "f").__enter__()
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        RunFolder(tmp_path / "f" / "sub").__enter__()


def test_second_writer_in_process_is_refused_at_once(tmp_path):
    target = tmp_path / "r"
    with RunFolder(target) as first:
        t0 = time.monotonic()
        with pytest.raises(
            OutputLockedError, match=rf"being written by another run \(PID {os.getpid()}"
        ):
            RunFolder(target, overwrite=True).__enter__()
        assert time.monotonic() - t0 < 1.0
        (first.path / "a").write_text("first")
    assert isinstance(OutputLockedError("x"), HarnessError)
    assert _tree(target) == {"a": b"first"}
    # released: the next writer gets it, and the lock file is gone
    assert not (tmp_path / ".r.lock").exists()
    with RunFolder(target, overwrite=True) as f:
        (f.path / "b").write_text("second")
    assert _tree(target) == {"b": b"second"}


def test_a_different_target_with_a_similar_name_is_not_touched(tmp_path):
    # the leftovers cleanup of "r" must not delete the stage of "r.x" or "r.run-..."
    with RunFolder(tmp_path / "r.x") as other:
        (other.path / "keep").write_text("1")
        with RunFolder(tmp_path / "r") as f:
            (f.path / "z").write_text("2")
        assert other.path.is_dir() and (other.path / "keep").is_file()
    assert _tree(tmp_path / "r.x") == {"keep": b"1"}


def test_recovery_of_a_writer_killed_between_the_renames(tmp_path):
    # state after a SIGKILL between rename(target, old) and rename(stage, target)
    (tmp_path / ".r.old-0123abcd").mkdir()
    (tmp_path / ".r.old-0123abcd" / "run.json").write_text("previous")
    (tmp_path / ".r.run-89abcdef.tmp").mkdir()
    (tmp_path / ".r.run-89abcdef.tmp" / "run.json").write_text("new, complete")
    with pytest.raises(OutputExistsError):
        with RunFolder(tmp_path / "r"):
            pass
    assert _tree(tmp_path / "r") == {"run.json": b"previous"}  # put back
    assert _leftovers(tmp_path, "r") == []
    # an old folder beside a present target: the publish had completed, the delete had not
    (tmp_path / ".r.old-00000000").mkdir()
    with RunFolder(tmp_path / "r", overwrite=True) as f:
        (f.path / "run.json").write_text("newer")
    assert _tree(tmp_path / "r") == {"run.json": b"newer"}
    assert _leftovers(tmp_path, "r") == []


def test_modes_follow_the_umask(tmp_path):
    from analysis.atomic import write_text

    old = os.umask(0o027)
    try:
        with RunFolder(tmp_path / "r") as f:
            write_text(f.path / "atomic.txt", "a")
            fd = os.open(f.path / "private.bin", os.O_WRONLY | os.O_CREAT, 0o600)  # a 0600 writer
            os.close(fd)
            (f.path / "d").mkdir()
        write_text(tmp_path / "plain.txt", "p")
    finally:
        os.umask(old)
    mode = {p.name: stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "r").rglob("*")}
    assert mode == {"atomic.txt": 0o640, "private.bin": 0o640, "d": 0o750}
    assert stat.S_IMODE((tmp_path / "r").stat().st_mode) == 0o750
    assert stat.S_IMODE((tmp_path / "plain.txt").stat().st_mode) == 0o640
    old = os.umask(0o002)
    try:
        write_text(tmp_path / "group.txt", "g")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "group.txt").stat().st_mode) == 0o664


def test_default_run_dir_is_new_per_run(tmp_path):
    a = default_run_dir("fig1-scale-v1", 3, root=tmp_path / "runs", stamp="20260101T000000Z")
    b = default_run_dir("fig1-scale-v1", 3, root=tmp_path / "runs", stamp="20260101T000000Z")
    assert a == tmp_path / "runs" / "fig1-scale-v1" / "20260101T000000Z-seed3"
    assert b.name == "20260101T000000Z-seed3-2"
    assert a.is_dir() and b.is_dir()


def test_run_to_folder_api_and_refusal(tmp_path):
    out = tmp_path / "o"
    doc = run_to_folder("fig1-scale-v1", out, seed=2, overrides=["duration_s=0.1"], figures=False)
    assert doc["out"] == str(out) and doc["seed"] == 2
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["verdict"]["verdict"] == "completed" and "out" not in saved
    assert saved["modified"] is True and saved["overrides"] == ["duration_s=0.1"]
    assert json.loads((out / "run.json").read_text())["seed"] == 2
    before = _tree(out)
    with pytest.raises(OutputExistsError):
        run_to_folder("fig1-scale-v1", out, seed=4, overrides=["duration_s=0.1"], figures=False)
    assert _tree(out) == before
    run_to_folder(
        "fig1-scale-v1", out, seed=4, overrides=["duration_s=0.1"], figures=False, overwrite=True
    )
    assert json.loads((out / "run.json").read_text())["seed"] == 4
    assert json.loads((out / "metrics.json").read_text())["seed"] == 4


@pytest.mark.slow
def test_config_hash_and_modified_flag(tmp_path):
    a = run_to_folder("fig1-scale-v1", tmp_path / "a", figures=False, seed=7)
    b = run_to_folder("fig1-scale-v1", tmp_path / "b", figures=False, seed=8)
    c = run_to_folder(
        "fig1-scale-v1", tmp_path / "c", figures=False, overrides=["gains.k1s=0.2"], seed=7
    )
    assert a["modified"] is False and a["overrides"] == []
    assert b["modified"] is False  # --seed picks a run of the experiment, it does not modify it
    assert c["modified"] is True and c["config_sha256"] != a["config_sha256"]
    assert len(a["config_sha256"]) == 64 and int(a["config_sha256"], 16) >= 0
    # a copy of the registered YAML under another id is not the registered experiment
    src = (ROOT / "experiments" / "configs" / "fig1-scale-v1.yaml").read_text()
    mine = tmp_path / "mine.yaml"
    mine.write_text(src.replace("id: fig1-scale-v1", "id: my-scale"))
    d = run_to_folder(mine, tmp_path / "d", figures=False, seed=7)
    assert d["experiment"] == "my-scale" and d["modified"] is True
    run = json.loads((tmp_path / "c" / "run.json").read_text())["meta"]["run"]
    assert run == {k: c[k] for k in ("modified", "config_sha256", "overrides", "noise", "physics")}


# --------------------------------------------------------------------------- processes


def _env(pause: str | None = None, flags: Path | None = None) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    env.pop("HARNESS_TEST_PAUSE_AT", None)
    if pause:
        env["HARNESS_TEST_PAUSE_AT"] = f"{pause}:{flags}"
    return env


def _default_sigint() -> None:
    """In the child before exec: SIGINT at its default disposition, unblocked.  A test that
    interrupts a child must not depend on how it was started itself: a command started in the
    background by a non-interactive shell ignores SIGINT, and its children inherit that."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _harness(*args, cwd, env, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "harness", *args],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
        **kw,
    )


def _wait_for(path: Path, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while not path.exists():
        if proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"process ended before {path.name}: {proc.returncode}\n{out}\n{err}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"timeout waiting for {path.name}")
        time.sleep(0.02)


@pytest.mark.slow
def test_two_concurrent_runs_into_one_out(tmp_path):
    out = tmp_path / "o"
    flags = tmp_path / "flags"
    flags.mkdir()
    first = _harness(
        "run", "fig1-scale-v1", "--out", str(out), "--seed", "1", *SHORT,
        cwd=tmp_path, env=_env("staged", flags),
    )  # fmt: skip
    _wait_for(flags / "staged.reached", first)
    second = _harness(
        "run", "fig1-scale-v1", "--out", str(out), "--seed", "2", "--overwrite", *SHORT,
        cwd=tmp_path, env=_env(),
    )  # fmt: skip
    _, err2 = second.communicate(timeout=120)
    assert second.returncode == 2, err2
    assert f"is being written by another run (PID {first.pid}" in err2
    (flags / "staged.go").write_text("")
    out1, err1 = first.communicate(timeout=300)
    assert first.returncode == 0, err1
    assert "verdict: completed" in out1.splitlines()[-1]
    # consistent: every file from the one run that succeeded
    assert json.loads((out / "run.json").read_text())["seed"] == 1
    assert json.loads((out / "metrics.json").read_text())["seed"] == 1
    assert _leftovers(tmp_path, "o") == []


@pytest.fixture(scope="module")
def previous_run(tmp_path_factory):
    """A complete earlier run folder (with figures), made once and copied by each test."""
    out = tmp_path_factory.mktemp("previous") / "o"
    run_to_folder("fig1-scale-v1", out, seed=1, overrides=["duration_s=0.1"])
    return out


@pytest.mark.parametrize(
    "point",
    [
        pytest.param("locked", marks=pytest.mark.slow),
        pytest.param("staged", marks=pytest.mark.slow),
        pytest.param("written", marks=pytest.mark.slow),
        pytest.param("swapped", marks=pytest.mark.slow),
    ],
)
def test_sigint_during_a_rerun_keeps_the_previous_results(tmp_path, point, previous_run):
    out = tmp_path / "o"
    shutil.copytree(previous_run, out)
    before = _tree(out)
    assert {"run.json", "run.npz", "metrics.json", "top_view.png"} <= set(before)
    flags = tmp_path / "flags"
    flags.mkdir()
    rerun = _harness(
        "run", "fig1-scale-v1", "--out", str(out), "--seed", "2", "--overwrite", *SHORT,
        cwd=tmp_path, env=_env(point, flags),
    )  # fmt: skip
    _wait_for(flags / f"{point}.reached", rerun)
    rerun.send_signal(signal.SIGINT)
    if point == "swapped":  # signals are held back there: the publish finishes first
        time.sleep(0.3)
        (flags / f"{point}.go").write_text("")
    _, err = rerun.communicate(timeout=120)
    assert rerun.returncode == 130, err
    assert "interrupted" in err
    after = _tree(out)
    if point == "swapped":
        assert json.loads(after["run.json"])["seed"] == 2  # the complete new run, whole
        assert json.loads(after["metrics.json"])["seed"] == 2
        assert set(after) == set(before)
    else:
        assert after == before  # bit for bit
    assert _leftovers(tmp_path, "o") == []


@pytest.mark.slow
def test_sigkill_between_the_renames_is_recovered(tmp_path):
    out = tmp_path / "o"
    with RunFolder(out) as f:
        (f.path / "run.json").write_text("previous")
    flags = tmp_path / "flags"
    flags.mkdir()
    code = (
        "from experiments.runfolder import RunFolder\n"
        f"with RunFolder({str(out)!r}, overwrite=True) as f:\n"
        "    (f.path / 'run.json').write_text('new')\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code], cwd=ROOT, env=_env("swapped", flags), stderr=subprocess.PIPE
    )
    _wait_for(flags / "swapped.reached", proc)
    proc.kill()
    proc.wait(timeout=60)
    assert not out.exists()  # the window the recovery is for
    with pytest.raises(OutputExistsError):
        RunFolder(out).__enter__()
    assert _tree(out) == {"run.json": b"previous"}
    assert _leftovers(tmp_path, "o") == []


@pytest.mark.slow
def test_two_unsynchronised_overwriting_runs_never_mix(tmp_path):
    # started together, both with --overwrite: each either completes whole or is refused by the
    # lock; the folder always holds the files of one run
    out = tmp_path / "o"
    procs = [
        _harness(
            "run",
            "fig1-scale-v1",
            "--out",
            str(out),
            "--seed",
            str(seed),
            "--overwrite",
            *SHORT,
            cwd=tmp_path,
            env=_env(),
        )
        for seed in (1, 2)
    ]
    results = [(p.wait(timeout=300), p.communicate()[1]) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes in ([0, 0], [0, 2]), results
    for code, err in results:
        if code == 2:
            assert "is being written by another run" in err
    seeds = {json.loads((out / name).read_text())["seed"] for name in ("run.json", "metrics.json")}
    assert len(seeds) == 1
    assert _leftovers(tmp_path, "o") == []
