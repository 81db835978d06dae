"""Dry-run an export on a Robotarium simulator, headless, before uploading (V1 and V2 exports).

``python -m harness.export.rps_runner DIR [--rps-path PATH | --harness] [--out RESULT_DIR]
[--skip-startup] [--seed S] [--json OUT]`` runs ``DIR/main.py`` as the testbed does (as
``__main__``, its folder first on ``sys.path``), with one change: the Robotarium is built with
``show_figure=False, sim_in_real_time=False`` (a subclass of ``rps.robotarium.Robotarium`` put
in its place), so the run is headless and as fast as the machine allows.  Matplotlib uses Agg.

Which ``rps``:

* ``--rps-path PATH``: the simulator's code in ``PATH`` (a folder holding ``rps/``), e.g. the
  V2 master or the V1 master 5ec16db; put first on ``sys.path``;
* ``--harness``: the harness standing in for ``rps`` (``harness run --as-rps``'s redirect), in
  its V1 or V2 mode after the export's target (``MANIFEST.json``);
* neither: the ``rps`` that Python finds (e.g. PyPI's ``robotarium-python-simulator``).

The V1 constructor is positional, ``(number_of_robots, show_figure, sim_in_real_time,
initial_conditions)``; V2's takes keywords only (``Robotarium(**kwargs)``) and first drives the
robots to the initial poses (its start-up phase; ``--skip-startup`` passes
``skip_initialization=True``).  The runner tells them apart by the constructor's signature.

The run's working directory is ``--out`` (default ``DIR.dry-run`` beside the export): the
exported script's data files (``robotarium_run_*.npy``) land there, with ``log.txt`` holding its
stdout, i.e. what the testbed returns, ready for ``harness analyze``.

With ``--progress-fd FD`` it reports its progress on that (inherited) file descriptor, for the
caller's progress bar: a line ``s K`` after experiment step K, and ``i K`` during V2's start-up
phase, at most every 0.1 s and once at the end.

It prints and (with ``--json``) writes: the script's summary line, rps's own error counters
(``r._errors``), the same checks under the current rules (centres offset 0.025 m forward,
≤ 0.135 m; arena) from the poses of every experiment step (start-up excluded) with
:class:`harness.checks.ErrorChecker`, the start-up steps and the wall time.

Run each export in its own process: rps PyPI-2020 keeps its error counters in a mutable default
argument, and the recorder wraps the Robotarium class once per process.

The file depends only on the standard library, numpy, matplotlib and rps, so it can also be run
*as a file* by another interpreter that has only the server's libraries:
``/path/to/python3.10 harness/export/rps_runner.py DIR``; the current-rule counts are then
``null`` (they need this project's ``harness.checks``).
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import io
import json
import os
import random
import runpy
import sys
import time
from pathlib import Path

__all__ = ["main", "run_export"]


class _Tee(io.TextIOBase):
    """Writes to several text streams (the console and log.txt)."""

    def __init__(self, *streams) -> None:
        self.streams = streams

    def write(self, text: str) -> int:
        for s in self.streams:
            s.write(text)
        return len(text)

    def flush(self) -> None:
        for s in self.streams:
            s.flush()


def _purge_rps() -> None:
    for name in [m for m in sys.modules if m == "rps" or m.startswith("rps.")]:
        del sys.modules[name]


def _is_v2(cls) -> bool:
    """V2's constructor takes only ``**kwargs``; V1's names its positional parameters."""
    try:
        params = list(inspect.signature(cls.__init__).parameters.values())[1:]
    except (TypeError, ValueError):  # pragma: no cover - a C-implemented constructor
        return False
    return bool(params) and all(p.kind is inspect.Parameter.VAR_KEYWORD for p in params)


def _harness_redirect(target: str | None):
    """The harness's ``rps`` redirect, in V2 mode for a V2 export when the harness has one."""
    from harness.scripts import rps_redirect

    params = inspect.signature(rps_redirect).parameters
    for name in ("rps_version", "version", "api"):
        if name in params and target is not None:
            return rps_redirect(**{name: "v2" if target == "v2" else "v1-master"})
    return rps_redirect()


def run_export(
    export_dir: str | Path,
    *,
    rps_path: str | Path | None = None,
    harness: bool = False,
    out_dir: str | Path | None = None,
    skip_startup: bool = False,
    seed: int | None = 0,
    echo: bool = True,
    script_args=(),
    progress_fd: int | None = None,
) -> dict:
    """Run ``export_dir/main.py`` headless; return the summary and error counts.

    Parameters
    ----------
    export_dir
        An export folder (``main.py``; ``MANIFEST.json`` names the target).
    rps_path
        Folder holding the ``rps`` package to run on (first on ``sys.path``).
    harness
        Run on the harness (``rps`` redirected to it) instead.
    out_dir
        Working directory of the run (data files, ``log.txt``); default ``<export_dir>.dry-run``.
    skip_startup
        V2: ``skip_initialization=True`` (no start-up phase).
    seed
        Seeds numpy's global generator and :mod:`random` before the script runs (V2's start-up
        draws from both; ``None``: unseeded, as on the testbed).
    echo
        Also print the script's output.
    script_args
        The script's command-line arguments (``sys.argv[1:]``), e.g. an example's
        ``--iterations 300``.
    progress_fd
        A file descriptor open for writing: progress lines ``s K`` (experiment steps) and
        ``i K`` (V2 start-up steps) go there, at most every 0.1 s (see :class:`_Progress`).
    """
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np

    if rps_path is not None and harness:
        raise ValueError("rps_path and harness are exclusive: run on one simulator")
    export_dir = Path(export_dir).resolve()
    main_py = export_dir / "main.py"
    if not main_py.is_file():
        raise FileNotFoundError(f"{main_py} does not exist (not an export folder?)")
    target = None
    manifest = export_dir / "MANIFEST.json"
    if manifest.is_file():
        target = json.loads(manifest.read_text(encoding="utf-8")).get("target")
    out = (
        Path(out_dir) if out_dir is not None else export_dir.with_name(export_dir.name + ".dry-run")
    )
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()

    old_path = sys.path[:]
    redirect = contextlib.nullcontext()
    if rps_path is not None:
        rps_dir = Path(rps_path).resolve()
        if not (rps_dir / "rps" / "robotarium.py").is_file():
            raise FileNotFoundError(f"{rps_dir}: no rps/robotarium.py there (--rps-path)")
        _purge_rps()
        sys.path.insert(0, str(rps_dir))
    elif harness:
        redirect = _harness_redirect(target)

    try:
        from harness.checks import ErrorChecker
    except ImportError:  # run as a file by an interpreter without this project
        ErrorChecker = None

    instances = []
    trace = []
    report = _Progress(progress_fd)
    cwd = os.getcwd()
    log_path = out / "log.txt"
    with redirect, open(log_path, "w", encoding="utf-8") as log:
        import rps.robotarium

        base = rps.robotarium.Robotarium
        v2 = _is_v2(base)

        if v2:

            class HeadlessRobotarium(base):
                def __init__(self, **kwargs):
                    kwargs.update(show_figure=False, sim_in_real_time=False)
                    if skip_startup:
                        kwargs["skip_initialization"] = True
                    instances.append(self)
                    super().__init__(**kwargs)

                def step(self, *args, **kwargs):
                    if not getattr(self, "initializing", False):
                        trace.append((np.array(self._poses, float), np.array(self._velocities)))
                        report.step(len(trace))
                    else:
                        report.startup()
                    return super().step(*args, **kwargs)

        else:

            class HeadlessRobotarium(base):
                def __init__(
                    self,
                    number_of_robots=-1,
                    show_figure=True,
                    sim_in_real_time=True,
                    initial_conditions=None,
                    **options,
                ):
                    if initial_conditions is None:
                        initial_conditions = np.array([])
                    instances.append(self)
                    super().__init__(number_of_robots, False, False, initial_conditions, **options)

                def step(self, *args, **kwargs):
                    poses = getattr(self, "poses", None)
                    if poses is None:
                        poses = self._poses
                    vel = getattr(self, "velocities", None)
                    if vel is None:
                        vel = self._velocities
                    trace.append((np.array(poses, dtype=float), np.array(vel, float)))
                    report.step(len(trace))
                    return super().step(*args, **kwargs)

        rps.robotarium.Robotarium = HeadlessRobotarium
        sys.path.insert(0, str(export_dir))
        argv = sys.argv[:]
        sys.argv = [str(main_py), *script_args]
        np_state, py_state = np.random.get_state(), random.getstate()  # noqa: NPY002
        if seed is not None:
            np.random.seed(seed)  # noqa: NPY002
            random.seed(seed)
        stream = _Tee(log, sys.stdout) if echo else log
        t0 = time.perf_counter()
        try:
            os.chdir(out)
            with contextlib.redirect_stdout(stream):
                runpy.run_path(str(main_py), run_name="__main__")
        finally:
            wall = time.perf_counter() - t0
            report.close(len(trace))
            os.chdir(cwd)
            sys.argv = argv
            rps.robotarium.Robotarium = base
            sys.path[:] = old_path
            np.random.set_state(np_state)  # noqa: NPY002
            random.setstate(py_state)
            for name in [m for m in sys.modules if m.split(".")[0] in _local_modules(export_dir)]:
                del sys.modules[name]
            if rps_path is not None:
                _purge_rps()
    if len(instances) != 1:
        raise RuntimeError(f"expected one Robotarium, the script made {len(instances)}")
    r = instances[0]
    rps_errors = {
        k: int(v) for k, v in dict(getattr(r, "_errors", {}) or {}).items() if isinstance(v, int)
    }
    master = None
    if ErrorChecker is not None and trace:
        checker = ErrorChecker(r.number_of_robots, rules="master")
        for poses, dxu in trace:
            checker.check(poses, dxu)
        master = checker.counts()
    summary = None
    for line in log_path.read_text(encoding="utf-8").splitlines():
        if line.startswith("robotarium run summary: "):
            summary = json.loads(line.split(": ", 1)[1])
    iterations = getattr(r, "_iterations", getattr(r, "_iteration", None))
    return {
        "summary": summary,
        "rps_errors": rps_errors,
        "master_counts": master,
        # on the harness (one class for both APIs) the export's target is the mode it ran in
        "api": (target or "v1") if harness else ("v2" if v2 else "v1"),
        "target": target,
        "rps_file": rps.robotarium.__file__ if not harness else "harness",
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "iterations": None if iterations is None else int(iterations),
        "experiment_steps": len(trace),
        "final_poses": np.asarray(trace[-1][0] if trace else r.get_poses(), float).tolist(),
        "wall_s": wall,
        "out_dir": str(out),
    }


class _Progress:
    """Progress lines on a file descriptor (``None``: nothing): ``s K`` after experiment step
    K, ``i K`` after V2 start-up step K; at most one line per ``interval_s`` (and the last
    count at :meth:`close`), so a fast run makes few system calls. A reader that went away
    (a closed pipe) silences it; the run itself is never disturbed."""

    def __init__(self, fd: int | None, interval_s: float = 0.1) -> None:
        self.fd = fd
        self.interval_s = interval_s
        self._next = 0.0
        self._startup = 0
        self._sent = None

    def _send(self, line: str, force: bool = False) -> None:
        if self.fd is None:
            return
        now = time.monotonic()
        if not force and now < self._next:
            return
        self._next = now + self.interval_s
        try:
            os.write(self.fd, line.encode("ascii"))
            self._sent = line
        except OSError:  # the reader is gone: stop reporting
            self.fd = None

    def step(self, k: int) -> None:
        self._send(f"s {k}\n")

    def startup(self) -> None:
        self._startup += 1
        self._send(f"i {self._startup}\n")

    def close(self, k: int) -> None:
        if self._sent != f"s {k}\n":
            self._send(f"s {k}\n", force=True)


def _local_modules(export_dir: Path) -> set[str]:
    return {p.stem for p in export_dir.glob("*.py")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m harness.export.rps_runner",
        description="run an export folder's main.py on a Robotarium simulator, headless",
    )
    parser.add_argument("export_dir")
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--rps-path", default=None, help="folder holding the rps package to use")
    where.add_argument("--harness", action="store_true", help="run on the harness (as rps)")
    parser.add_argument("--out", default=None, help="working directory (default DIR.dry-run)")
    parser.add_argument("--skip-startup", action="store_true", help="V2: no start-up phase")
    parser.add_argument("--seed", type=int, default=0, help="seed numpy and random (default 0)")
    parser.add_argument("--json", default=None, help="write the results to this JSON file")
    parser.add_argument(
        "--progress-fd", type=int, default=None, help="write progress lines to this descriptor"
    )
    parser.add_argument("script_args", nargs="*", help="the script's arguments (after --)")
    args = parser.parse_args(argv)
    out = run_export(
        args.export_dir,
        rps_path=args.rps_path,
        harness=args.harness,
        out_dir=args.out,
        skip_startup=args.skip_startup,
        seed=args.seed,
        script_args=args.script_args,
        progress_fd=args.progress_fd,
    )
    text = json.dumps(out, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
