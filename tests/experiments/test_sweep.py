"""``harness sweep``: spec parsing and refusals, backends giving one table, resume, failed rows."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from experiments import sweep as sw
from formation.errors import ConfigError, HarnessError

ROOT = Path(__file__).resolve().parents[2]
SHORT = "duration_s=2.0"  # Fig. 2 shortened to 61 control steps


def small_spec(**kw) -> sw.SweepSpec:
    """The 2 x 2 grid x 3 seeds of a shortened Fig. 2 (with noise, so seeds matter)."""
    args = dict(
        base=[SHORT],
        grid={"gains.k1g": [0.02, 0.05], "gains.k1s": [0.1, 0.2]},
        seeds="0:3",
        noise=True,
        name="small",
    )
    args.update(kw)
    return sw.make_spec("fig2-transport-v1", **args)


def table(out: Path) -> list[dict[str, str]]:
    """results.csv without the timing column."""
    with open(out / "results.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.pop("wall_s")
    return rows


# --------------------------------------------------------------------------- spec


def test_points_are_grid_product_times_zip_rows_times_random_draws():
    spec = sw.make_spec(
        "fig2-transport-v1",
        grid={"a.x": [1, 2], "a.y": [3, 4, 5]},
        zip={"b.p": [1, 2], "b.q": [10, 20]},
        random={"c.r": "uniform(0, 1)"},
        count=4,
        seeds="0:2",
    )
    pts = sw.points(spec)
    assert len(pts) == 2 * 3 * 2 * 4
    assert {(p["a.x"], p["a.y"]) for p in pts} == {(x, y) for x in (1, 2) for y in (3, 4, 5)}
    # zipped keys vary together, never crossed
    assert {(p["b.p"], p["b.q"]) for p in pts} == {(1, 10), (2, 20)}
    draws = sorted({p["c.r"] for p in pts})
    assert len(draws) == 4 and all(0 <= d < 1 for d in draws)
    # the draws come from the spec's seed: same spec, same draws; another seed, others
    assert sw.points(spec) == pts
    other = sw.points(
        sw.make_spec("fig2-transport-v1", random={"c.r": "uniform(0, 1)"}, count=4, random_seed=1)
    )
    assert sorted(p["c.r"] for p in other) != draws


def test_distributions_draw_inside_their_ranges():
    spec = sw.make_spec(
        "fig2-transport-v1",
        random={
            "a": "loguniform(0.001, 0.1)",
            "b": "randint(2, 4)",
            "c": "choice(piqp, daqp)",
        },
        count=200,
    )
    pts = sw.points(spec)
    assert all(0.001 <= p["a"] < 0.1 for p in pts)
    assert {p["b"] for p in pts} == {2, 3, 4}
    assert {p["c"] for p in pts} == {"piqp", "daqp"}
    # log-uniform: about half the draws below the geometric mean 0.01
    below = sum(p["a"] < 0.01 for p in pts)
    assert 70 < below < 130


@pytest.mark.parametrize(
    ("text", "expected"),
    [("0:3", (0, 1, 2)), ("5", (5,)), ("1,4,7", (1, 4, 7)), ([2, 3], (2, 3)), (4, (4,))],
)
def test_seed_forms(text, expected):
    assert sw.parse_seeds("--seeds", text) == expected


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"grid": {"gains.k1g": []}}, "grid.gains.k1g must be a non-empty list"),
        ({"zip": {"a": [1, 2], "b": [1]}}, "zip lists must have one length"),
        ({"random": {"a": "uniform(2, 1)"}, "count": 3}, "needs a < b, got a = 2, b = 1"),
        ({"random": {"a": "loguniform(0, 1)"}, "count": 3}, "needs 0 < a"),
        ({"random": {"a": "gauss(0, 1)"}, "count": 3}, "unknown distribution 'gauss'"),
        ({"random": {"a": "uniform(0)"}, "count": 3}, "needs two finite numbers"),
        ({"random": {"a": "uniform(0, 1)"}}, "need a count > 0"),
        ({"count": 3}, "no random parameter"),
        ({"seeds": "5:2"}, "empty seed range '5:2'"),
        ({"seeds": "0:x"}, "expected A:B with integers"),
        ({"seeds": [1, 1]}, "repeated seed"),
        ({"seeds": [-1]}, "seeds must be integers >= 0, got -1"),
        ({"grid": {"a": [1]}, "zip": {"a": [2]}}, "'a' is varied twice"),
        ({"grid": {"a": [1]}, "base": ["a=3"]}, "'a' is both set ('a=3') and varied"),
    ],
)
def test_bad_specs_are_refused_with_a_named_error(kwargs, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        sw.make_spec("fig2-transport-v1", **kwargs)


@pytest.mark.parametrize(
    ("option", "text", "message"),
    [
        ("--grid", "gains.k1g", "expected KEY=V1,V2"),
        ("--grid", "gains.k1g=", "empty value list"),
        ("--zip", "=1,2", "expected a dotted key"),
        ("--grid", "gains.k1g=0.1,,0.2", "empty value list"),
    ],
)
def test_bad_value_lists_name_the_option(option, text, message):
    with pytest.raises(ConfigError, match=f"{option} '{text}': {message}"):
        sw.parse_values(option, text)


def test_values_parse_as_yaml_with_lists_kept_whole():
    assert sw.parse_values("--grid", "a=1,2.5,1e-3,true,piqp") == (
        "a",
        [1, 2.5, 0.001, True, "piqp"],
    )
    assert sw.parse_values("--zip", "target.g_d=[0, 0.1],[0.2, 0]") == (
        "target.g_d",
        [[0, 0.1], [0.2, 0]],
    )


def test_unknown_config_key_is_refused_before_any_run(tmp_path):
    spec = sw.make_spec("fig2-transport-v1", grid={"gains.k1x": [0.1, 0.2]})
    with pytest.raises(HarnessError, match=r"sweep point gains.k1x=0.1: .*k1x"):
        sw.run_sweep(spec, tmp_path / "out", jobs=1, progress=False)
    assert not (tmp_path / "out").exists()  # nothing created, nothing run


def test_bad_value_is_refused_before_any_run(tmp_path):
    spec = sw.make_spec("fig2-transport-v1", grid={"gains.k1g": [0.02, -1.0]})
    with pytest.raises(ConfigError, match=r"sweep point gains.k1g=-1.0: .*k1g"):
        sw.run_sweep(spec, tmp_path / "out", jobs=1, progress=False)
    assert not (tmp_path / "out").exists()


def test_a_varied_value_that_changes_nothing_is_refused():
    spec = sw.make_spec("fig2-transport-v1", grid={"gains.k1g": [0.02, 0.020]})
    with pytest.raises(ConfigError, match="give the same config"):
        sw.expand(spec)


def test_sweep_file_errors_name_the_file_and_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("experiment: fig2-transport-v1\ngird:\n  gains.k1g: [1, 2]\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: unknown key 'gird'.*grid"):
        sw.load_sweep(bad)
    bad.write_text("experiment: fig2-transport-v1\nrandom:\n  cont: 3\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: unknown key random.cont.*count"):
        sw.load_sweep(bad)
    bad.write_bytes(b"experiment: \xff\xfe\n")
    with pytest.raises(ConfigError, match="bad.yaml: not a UTF-8 text file"):
        sw.load_sweep(bad)
    bad.write_text("grid: {a: [1]}\n")
    with pytest.raises(ConfigError, match="missing 'experiment'"):
        sw.load_sweep(bad)


def test_shipped_sweep_files_load_and_expand():
    names = sorted(p.stem for p in sw.SWEEP_DIR.glob("*.yaml"))
    assert {"fig3-noise-robustness", "fig3-k1g-dmin-grid"} <= set(names)
    noise = sw.load_sweep(sw.find_sweep_file("fig3-noise-robustness"))
    assert noise.noise and noise.seeds == tuple(range(50)) and not noise.varied
    assert len(sw.expand(noise)) == 50
    grid = sw.load_sweep(sw.find_sweep_file("fig3-k1g-dmin-grid"))
    assert grid.varied == ["gains.k1g", "safety.options.d_min"]
    tasks = sw.expand(grid)
    assert len(tasks) == 3 * 3 * 5
    assert len({t["key"] for t in tasks}) == len(tasks)


def test_run_keys_follow_the_resolved_config_and_seed():
    a = sw.expand(sw.make_spec("fig2-transport-v1", base=[SHORT], seeds="0:2"))
    b = sw.expand(sw.make_spec("fig2-transport-v1", base=[SHORT, "gains.k1g=0.02"], seeds="0:2"))
    # k1g = 0.02 is the config's own value: the same resolved config, so the same keys
    assert [t["key"] for t in a] == [t["key"] for t in b]
    c = sw.expand(sw.make_spec("fig2-transport-v1", base=[SHORT, "gains.k1g=0.03"], seeds="0:2"))
    assert {t["key"] for t in a}.isdisjoint(t["key"] for t in c)
    assert [t["key"][-6:] for t in a] == ["-seed0", "-seed1"]


# --------------------------------------------------------------------------- runs


@pytest.mark.slow
def test_a_run_that_raises_is_a_failed_row_and_the_others_complete(tmp_path, monkeypatch):
    from experiments import runfolder

    real = runfolder.run_to_folder

    def flaky(target, out, *, seed, **kw):
        if seed == 1:
            raise RuntimeError("solver exploded at step 7")
        return real(target, out, seed=seed, **kw)

    monkeypatch.setattr(runfolder, "run_to_folder", flaky)
    spec = sw.make_spec("fig2-transport-v1", base=[SHORT], seeds="0:3", name="f")
    res = sw.run_sweep(spec, tmp_path, jobs=1, progress=False)
    assert [r["verdict"] for r in res.rows] == ["completed", "failed", "completed"]
    failed = res.rows[1]
    assert "RuntimeError: solver exploded at step 7" in failed["error"]
    assert failed["e_g_final_m"] is None
    for row in (res.rows[0], res.rows[2]):
        assert (
            row["e_g_final_m"] > 0 and (tmp_path / "runs" / row["key"] / "metrics.json").is_file()
        )
    rows = table(tmp_path)
    assert [r["verdict"] for r in rows] == ["completed", "failed", "completed"]
    # re-running re-executes only the failed run
    monkeypatch.setattr(runfolder, "run_to_folder", real)
    again = sw.run_sweep(spec, tmp_path, jobs=1, progress=False)
    assert (again.executed, again.skipped) == (1, 2)
    assert [r["verdict"] for r in again.rows] == ["completed"] * 3


@pytest.mark.slow
def test_outputs_summary_and_plots(tmp_path):
    spec = sw.make_spec(
        "fig2-transport-v1",
        base=[SHORT],
        grid={"gains.k1g": [0.02, 0.05]},
        zip={"gains.k1s": [0.1, 0.2], "gains.k2s": [0.3, 0.4]},
        seeds="0:1",
        name="o",
    )
    res = sw.run_sweep(spec, tmp_path, jobs=1, progress=False)
    assert len(res.rows) == 4
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert doc["runs"] == 4 and doc["executed"] == 4 and doc["failed"] == 0
    for name in doc["files"]:
        assert (tmp_path / name).stat().st_size > 0, name
    for stem in ("success_gains_k1g", "success_gains_k1s", "final_errors", "min_pair_distance"):
        assert (tmp_path / f"{stem}.png").is_file() and (tmp_path / f"{stem}.pdf").is_file()
    assert not (tmp_path / "success_heatmap.png").exists()  # not a 2-D grid
    summary = (tmp_path / "summary.md").read_text()
    assert "| gains.k1g | runs | success |" in summary
    assert "| 0.02 | 2 | 100% |" in summary
    header = (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["key", "gains.k1g", "gains.k1s", "gains.k2s", "seed"]
    pq = pytest.importorskip("pyarrow.parquet")
    tab = pq.read_table(tmp_path / "results.parquet")
    assert tab.num_rows == 4 and tab.column("gains.k1g").to_pylist() == [0.02, 0.02, 0.05, 0.05]


def test_worker_lost_is_retried_once_then_failed():
    """The retry rule of the Dask backend, on a client whose futures lose their worker."""

    class Lost(Exception):
        pass

    class Future:
        def __init__(self, key, ok):
            self.key, self.ok = key, ok

        def result(self):
            if not self.ok:
                raise Lost("worker died")
            return {"row": {"verdict": "completed", "key": self.key}, "files": {}}

    class Client:
        def __init__(self, losses):
            self.losses, self.submitted = losses, []

        def submit(self, fn, task, key, pure):
            self.submitted.append(key)
            lost = self.losses.get(task["key"], 0) > 0
            self.losses[task["key"]] = self.losses.get(task["key"], 0) - 1
            return Future(key, not lost)

        def scheduler_info(self):
            return {"workers": {"w0": {}, "w1": {}}}

    class AsCompleted:
        """distributed.as_completed's interface: iterate, and add while iterating."""

        def __init__(self, futures):
            self.queue = list(futures)

        def add(self, fut):
            self.queue.append(fut)

        def __iter__(self):
            while self.queue:
                yield self.queue.pop(0)

    pytest.importorskip("distributed")
    tasks = [{"key": k, "params": {}, "seed": 0, "index": i} for i, k in enumerate(("a", "b", "c"))]
    client = Client({"b": 1, "c": 2})  # b loses one worker, c two
    done = {}
    backend = sw._Dask(None, None, client=client, as_completed=AsCompleted)
    assert backend.workers == 2
    backend.run(tasks, lambda task, res: done.__setitem__(task["key"], res["row"]))
    assert done["a"]["verdict"] == "completed"
    assert done["b"]["verdict"] == "completed"  # the retry succeeded
    assert done["c"]["verdict"] == "failed" and "worker lost twice" in done["c"]["error"]
    assert sorted(client.submitted) == sorted(
        ["sweep-a-0", "sweep-b-0", "sweep-b-1", "sweep-c-0", "sweep-c-1"]
    )


def test_backend_options_are_checked(tmp_path):
    spec = small_spec()
    with pytest.raises(ConfigError, match="exclude each other"):
        sw.run_sweep(spec, tmp_path, scheduler="tcp://127.0.0.1:1", dask_local=2)
    with pytest.raises(ConfigError, match="--scheduler 'localhost': expected an address"):
        sw.run_sweep(spec, tmp_path, scheduler="localhost")
    with pytest.raises(ConfigError, match="--jobs must be a positive integer, got 0"):
        sw.run_sweep(spec, tmp_path, jobs=0)


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_local_pool_localcluster_and_a_real_scheduler_give_one_table(tmp_path):
    pytest.importorskip("distributed")
    spec = small_spec()
    serial = sw.run_sweep(spec, tmp_path / "serial", jobs=1, progress=False)
    assert len(serial.rows) == 12 and serial.failed == 0
    pool = sw.run_sweep(spec, tmp_path / "pool", jobs=2, progress=False)
    cluster = sw.run_sweep(spec, tmp_path / "cluster", dask_local=2, progress=False)
    assert table(tmp_path / "pool") == table(tmp_path / "serial")
    assert table(tmp_path / "cluster") == table(tmp_path / "serial")
    assert pool.executed == cluster.executed == 12
    # noise makes the seeds matter: three distinct results per grid point
    rows = table(tmp_path / "serial")
    assert len({r["e_g_final_m"] for r in rows}) == 12

    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    sched_file = tmp_path / "scheduler.json"
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "distributed.cli.dask_scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
                "--no-dashboard",
                "--scheduler-file",
                str(sched_file),
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    ]
    try:
        address = f"tcp://127.0.0.1:{port}"
        procs.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "distributed.cli.dask_worker",
                    address,
                    "--nworkers",
                    "2",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                ],
                env=env,
                cwd=str(ROOT),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
        )
        from distributed import Client

        deadline = time.monotonic() + 60
        with Client(address, timeout="30s") as c:
            while len(c.scheduler_info()["workers"]) < 2:
                assert time.monotonic() < deadline, "dask workers did not start"
                time.sleep(0.2)
        remote = sw.run_sweep(spec, tmp_path / "remote", scheduler=address, progress=False)
        assert remote.executed == 12
        assert table(tmp_path / "remote") == table(tmp_path / "serial")
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


@pytest.mark.slow
def test_sigint_halfway_keeps_completed_runs_and_resume_runs_only_the_rest(tmp_path):
    out = tmp_path / "sweep"
    cmd = [
        sys.executable,
        "-m",
        "harness",
        "sweep",
        "fig2-transport-v1",
        "--set",
        SHORT,
        "--grid",
        "gains.k1g=0.02,0.05",
        "--grid",
        "gains.k1s=0.1,0.2",
        "--seeds",
        "0:3",
        "--noise",
        "--jobs",
        "1",
        "--quiet",
        "--out",
        str(out),
    ]
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # SIGINT at its default disposition whatever this process inherited (a background
        # job of a non-interactive shell ignores it, and its children inherit that)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 240
    runs = out / "runs"
    while not (
        runs.is_dir()
        and len([p for p in runs.iterdir() if p.is_dir() and not p.name.startswith(".")]) >= 4
    ):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    done = sorted(p.name for p in runs.iterdir() if not p.name.startswith("."))
    assert 4 <= len(done) < 12
    for name in done:  # every folder under runs/ is a complete run
        assert (runs / name / "metrics.json").is_file()
    partial = table(out)
    assert [r["key"] for r in partial] == done or sorted(r["key"] for r in partial) == done
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    doc = json.loads((out / "sweep.json").read_text())
    assert (doc["executed"], doc["skipped"]) == (12 - len(done), len(done))
    assert len(table(out)) == 12


def test_cli_names_a_missing_sweep_file_and_a_sweep_that_varies_nothing(tmp_path, capsys):
    from harness.cli import main

    assert main(["sweep", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.yaml: no such file" in capsys.readouterr().err
    assert main(["sweep", "fig2-transport-v1", "--out", str(tmp_path / "o")]) == 2
    assert "nothing varies; give --grid, --zip, --random or --seeds" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_ctrl_c_right_after_a_run_folder_is_installed_keeps_its_row(tmp_path, monkeypatch):
    """Deterministic form of the SIGINT race: the signal arrives just after a run's folder is
    installed under runs/; the interrupted sweep's table still lists every installed run."""
    real = sw._install
    calls = {"n": 0}

    def install_then_sigint(*args, **kwargs):
        out = real(*args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 2:
            os.kill(os.getpid(), signal.SIGINT)
        return out

    monkeypatch.setattr(sw, "_install", install_then_sigint)
    spec = sw.make_spec(
        "fig2-transport-v1", base=["duration_s=0.3"], grid={"gains.k1g": [0.02, 0.05, 0.1]},
        seeds="0:1", name="c",
    )  # fmt: skip
    # Python's Ctrl-C handler, also where the test runner was started with SIGINT ignored (a
    # background job of a non-interactive shell: the disposition is inherited)
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            sw.run_sweep(spec, tmp_path, jobs=1, progress=False)
    finally:
        signal.signal(signal.SIGINT, previous)
    runs = sorted(p.name for p in (tmp_path / "runs").iterdir() if not p.name.startswith("."))
    assert len(runs) == 2
    assert sorted(r["key"] for r in table(tmp_path)) == runs
