"""The export dry run's progress bar (issue 11 item 5): the runner reports its steps on a pipe,
``harness export --dry-run`` shows them in a tqdm bar on a terminal, and is quiet otherwise or
with ``--quiet``."""

import os

import pytest

import harness.progress
from harness.cli import main as cli_main
from harness.export import export_script
from harness.export.commands import _read_progress, dry_run
from harness.export.rps_runner import _Progress

STEPS = 7
SCRIPT = f"""import numpy as np
import harness.robotarium as robotarium

r = robotarium.Robotarium(number_of_robots=2, show_figure=False, sim_in_real_time=False,
                          initial_conditions=np.array([[-0.5, 0.5], [0.0, 0.0], [0.0, 0.0]]))
for k in range({STEPS}):
    x = r.get_poses()
    r.set_velocities(np.arange(2), np.zeros((2, 2)))
    r.step()
r.call_at_scripts_end()
"""


def _drain(fd):
    os.set_blocking(fd, False)
    try:
        return os.read(fd, 1 << 16).decode()
    except BlockingIOError:
        return ""


def test_progress_lines_every_step_without_throttle():
    r, w = os.pipe()
    try:
        rep = _Progress(w, interval_s=0.0)
        for k in range(1, 4):
            rep.step(k)
        rep.startup()
        rep.close(3)  # 3 was not the last line sent: sent again
        assert _drain(r) == "s 1\ns 2\ns 3\ni 1\ns 3\n"
    finally:
        os.close(r)
        os.close(w)


def test_progress_lines_are_throttled_and_the_last_count_is_sent():
    r, w = os.pipe()
    try:
        rep = _Progress(w, interval_s=3600.0)
        for k in range(1, 1001):
            rep.step(k)
        rep.close(1000)
        assert _drain(r) == "s 1\ns 1000\n"  # the first line, then only the final count
    finally:
        os.close(r)
        os.close(w)


def test_progress_to_a_closed_reader_is_silent_and_harmless():
    r, w = os.pipe()
    os.close(r)
    rep = _Progress(w, interval_s=0.0)
    rep.step(1)  # EPIPE (SIGPIPE is ignored by Python): reporting stops, no exception
    rep.step(2)
    assert rep.fd is None
    os.close(w)
    _Progress(None).step(1)  # no descriptor: nothing at all


def test_reader_skips_garbage_and_survives_a_failing_callback():
    r, w = os.pipe()
    os.write(w, b"s 1\nnoise\ns x\nq 3\ni 2\ns 4\n")
    os.close(w)
    seen = []
    _read_progress(r, lambda kind, k: seen.append((kind, k)))
    assert seen == [("s", 1), ("i", 2), ("s", 4)]

    r, w = os.pipe()
    os.write(w, b"s 1\ns 2\n")
    os.close(w)
    calls = []

    def bad(kind, k):
        calls.append(k)
        raise RuntimeError("a broken bar")

    _read_progress(r, bad)  # drained to EOF, the callback called once and then dropped
    assert calls == [1]


def test_dry_run_reports_every_step_count_up_to_the_last(tmp_path):
    script = tmp_path / "still.py"
    script.write_text(SCRIPT)
    export_script(script, target="v1", out_dir=tmp_path / "e")
    seen = []
    res = dry_run(tmp_path / "e", progress=lambda kind, k: seen.append((kind, k)))
    assert res["experiment_steps"] == STEPS
    counts = [k for kind, k in seen if kind == "s"]
    assert counts and counts[-1] == STEPS
    assert counts == sorted(counts) and all(1 <= k <= STEPS for k in counts)


@pytest.mark.slow
@pytest.mark.parametrize("quiet", [False, True])
def test_cli_dry_run_bar_on_a_terminal_only_and_not_with_quiet(
    tmp_path, capsys, monkeypatch, quiet
):
    script = tmp_path / "still.py"
    script.write_text(SCRIPT)
    monkeypatch.setattr(harness.progress, "stream_is_terminal", lambda stream=None: True)
    bars = []
    make = harness.progress.progress_bar

    def keep(*args, **kwargs):
        bars.append(make(*args, **kwargs))
        return bars[-1]

    monkeypatch.setattr(harness.progress, "progress_bar", keep)
    args = ["export", str(script), "--target", "v1", "--out", str(tmp_path / "e"), "--dry-run"]
    rc = cli_main([*args, "--quiet"] if quiet else args)
    out, err = capsys.readouterr()
    assert rc == 0, out + err
    assert "dry run (v1 API, rps harness)" in out
    (bar,) = bars
    if quiet:  # a disabled bar: no output, and the runner was given no progress pipe
        assert "export dry run" not in err and bar.n == 0
    else:
        # a plain script: no total known beforehand; the bar counted every step
        assert "export dry run" in err and bar.total is None and bar.n == STEPS


@pytest.mark.slow
def test_cli_dry_run_of_an_experiment_has_a_total(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(harness.progress, "stream_is_terminal", lambda stream=None: True)
    bars = []
    make = harness.progress.progress_bar

    def keep(*args, **kwargs):
        bars.append(make(*args, **kwargs))
        return bars[-1]

    monkeypatch.setattr(harness.progress, "progress_bar", keep)
    out = tmp_path / "e"
    args = ["export", "fig2-transport-v1", "--target", "v1", "--out", str(out), "--dry-run"]
    assert cli_main([*args, "--set", "duration_s=0.33"]) == 0, capsys.readouterr()
    (bar,) = bars
    assert bar.total == 10 and bar.n == 10  # round(0.33 / 0.033) steps, all counted


@pytest.mark.slow
def test_cli_dry_run_no_bar_when_stderr_is_not_a_terminal(tmp_path, capsys):
    script = tmp_path / "still.py"
    script.write_text(SCRIPT)
    args = ["export", str(script), "--target", "v1", "--out", str(tmp_path / "e"), "--dry-run"]
    assert cli_main(args) == 0
    assert "export dry run" not in capsys.readouterr().err
