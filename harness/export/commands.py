"""``harness export ID_OR_PATH [--target v1|v2] --out DIR [--dry-run]`` (the CLI handler).

``--target`` defaults to ``v2`` (what the live testbed runs).  ``--dry-run`` then runs the export
headless in a new process (:mod:`harness.export.rps_runner`): on the harness in the target's
mode, or with ``--rps-path`` on the Robotarium code in that folder; the run's data files and
``log.txt`` go to ``DIR.dry-run``, ready for ``harness analyze DIR.dry-run``.

``ID_OR_PATH`` is an experiment id, a YAML config, or a plain Robotarium script (``.py``, exported
as it is by :func:`~harness.export.exporter.export_script`).

The CLI is the composition root, so this handler may import ``experiments`` (lazily) to turn an
experiment id or YAML path into its resolved config; :func:`export_experiment` itself only takes
the resolved config.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from formation.errors import ExportError

__all__ = ["cmd_export", "dry_run", "resolved_config"]


def resolved_config(target: str, overrides=()) -> dict:
    """The resolved config (plain data) of an experiment id or YAML config path.

    Same steps as a harness run: load and validate the YAML, apply ``--set`` overrides, build the
    sheet's rest layout and resolve the shapes and initial poses.
    """
    from experiments.config import load_config
    from experiments.registry import resolve_target
    from experiments.resolve import build_sheet, resolve_config

    config = load_config(resolve_target(target), list(overrides))
    data = dict(config.data)
    data["_source"] = config.source
    resolved = resolve_config(data, build_sheet(data))
    resolved.pop("_source", None)
    return resolved


def cmd_export(args: argparse.Namespace) -> int:
    """Write the export folder and zip; print where, and the manifest's summary."""
    from harness.export.exporter import export_experiment, export_script

    t0 = time.perf_counter()
    rps_path = getattr(args, "rps_path", None)
    if (rps_path or getattr(args, "skip_startup", False)) and not getattr(args, "dry_run", False):
        raise ExportError("--rps-path and --skip-startup apply to --dry-run only")
    if rps_path is not None:
        _check_rps_path(rps_path)
    overrides = getattr(args, "overrides", []) or []
    if str(args.target).endswith(".py"):
        if overrides:
            raise ExportError(
                f"--set: overrides apply to experiment configs, not to the script {args.target}"
            )
        result = export_script(args.target, target=getattr(args, "api", "v2"), out_dir=args.out)
    else:
        config = resolved_config(args.target, overrides)
        result = export_experiment(config, target=getattr(args, "api", "v2"), out_dir=args.out)
    wall = time.perf_counter() - t0
    m = result.manifest
    robots = f"{m['n_robots']} robots" if m["n_robots"] is not None else "N not checked"
    print(
        f"exported {m['experiment']} for the Robotarium {m['target'].upper()} API "
        f"({robots}) to {result.out_dir} in {wall:.2f} s"
    )
    for f in m["files"]:
        print(f"  {f['name']:<40} {f['bytes']:>7} bytes")
    if m["config_sha256"]:
        print(f"  MANIFEST.json (config sha256 {m['config_sha256'][:16]}...)")
    else:
        print("  MANIFEST.json")
    print(f"zip: {result.zip_path}")
    print(f"upload the .py files (main file: {m['main']}); see docs/export.md")
    for note in m["notes"]:
        print(f"note: {note}")
    if getattr(args, "dry_run", False):
        from harness.progress import progress_bar

        # an experiment's script steps round(duration_s / dt_s) times; a plain script's count is
        # unknown beforehand (the bar then shows the count and the rate, without an ETA)
        total = None
        if not str(args.target).endswith(".py"):
            total = round(float(config["duration_s"]) / float(config["dt_s"]))
        quiet = bool(getattr(args, "quiet", False))
        with progress_bar(total, "export dry run", unit="step", quiet=quiet) as bar:
            res = dry_run(
                result.out_dir,
                rps_path=getattr(args, "rps_path", None),
                skip_startup=bool(getattr(args, "skip_startup", False)),
                progress=None if bar.disable else _bar_progress(bar),
            )
        return _print_dry_run(res)
    return 0


def _bar_progress(bar):
    """A :func:`dry_run` ``progress(kind, k)`` that drives the tqdm ``bar``."""

    def progress(kind: str, k: int) -> None:
        if kind == "i":
            bar.set_postfix_str(f"V2 start-up phase, step {k}")
        else:
            if bar.postfix:
                bar.set_postfix_str("", refresh=False)
            bar.update(k - bar.n)

    return progress


def _check_rps_path(rps_path) -> None:
    if not (Path(rps_path) / "rps" / "robotarium.py").is_file():
        raise ExportError(
            f"--rps-path: {str(rps_path)!r} holds no rps/robotarium.py; pass the folder that "
            "contains the rps package (e.g. a clone of robotarium_python_simulator)"
        )


def dry_run(
    export_dir: str | os.PathLike,
    *,
    rps_path: str | os.PathLike | None = None,
    skip_startup: bool = False,
    out_dir: str | os.PathLike | None = None,
    timeout_s: float = 3600.0,
    script_args=(),
    progress: Callable[[str, int], object] | None = None,
) -> dict:
    """Run an export headless in a new process; return the runner's result (a dict).

    On the harness (``rps_path=None``) or on the rps code in ``rps_path``.  Data files and
    ``log.txt`` go to ``out_dir`` (default ``<export_dir>.dry-run``); ``script_args`` are the
    script's command-line arguments. ``progress(kind, k)`` is called from a reader thread while
    the run goes on: ``("s", k)`` after experiment step k, ``("i", k)`` during V2's start-up
    phase (the runner's ``--progress-fd`` lines, at most every 0.1 s, and the final count).

    Raises
    ------
    ExportError
        If ``rps_path`` holds no ``rps/robotarium.py`` or the run fails (its last output lines).
    """
    export_dir = Path(export_dir)
    if rps_path is not None:
        _check_rps_path(rps_path)
    out = (
        Path(out_dir) if out_dir is not None else export_dir.with_name(export_dir.name + ".dry-run")
    )
    out.mkdir(parents=True, exist_ok=True)
    js = out / "dry-run.json"
    cmd = [sys.executable, "-m", "harness.export.rps_runner", str(export_dir), "--out", str(out)]
    cmd += ["--json", str(js)]
    cmd += ["--rps-path", str(rps_path)] if rps_path is not None else ["--harness"]
    if skip_startup:
        cmd.append("--skip-startup")
    read_fd = write_fd = None
    if progress is not None:
        read_fd, write_fd = os.pipe()
        cmd += ["--progress-fd", str(write_fd)]
    if script_args:
        cmd += ["--", *map(str, script_args)]
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    reader = None
    try:
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            pass_fds=() if write_fd is None else (write_fd,),
        )
    except BaseException:
        if read_fd is not None:
            os.close(read_fd)
        raise
    finally:
        if write_fd is not None:
            os.close(write_fd)  # the child holds its copy: EOF here when the child ends
    if read_fd is not None:
        reader = threading.Thread(target=_read_progress, args=(read_fd, progress), daemon=True)
        reader.start()
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except BaseException:  # a timeout or Ctrl-C: the child must not outlive the command
        proc.kill()
        proc.communicate()
        raise
    finally:
        if reader is not None:
            reader.join()
    if proc.returncode != 0 or not js.is_file():
        tail = "\n".join((stderr or stdout).splitlines()[-12:])
        raise ExportError(f"dry run of {export_dir} failed:\n{tail}")
    return json.loads(js.read_text(encoding="utf-8"))


def _read_progress(fd: int, progress: Callable[[str, int], object]) -> None:
    """Read the runner's progress lines (``s K`` / ``i K``) from ``fd`` until EOF; call
    ``progress(kind, K)`` for each well-formed line. A failing callback stops the calls, never
    the run."""
    with os.fdopen(fd, "rb") as fh:
        for raw in fh:
            parts = raw.split()
            if len(parts) != 2 or parts[0] not in (b"s", b"i") or not parts[1].isdigit():
                continue
            if progress is None:
                continue
            try:
                progress(parts[0].decode(), int(parts[1]))
            except Exception:
                progress = None  # keep draining the pipe, so the child never blocks on it


def _print_dry_run(res: dict) -> int:
    where = res.get("rps_file")
    print(f"dry run ({res.get('api')} API, rps {where}) in {res.get('wall_s', 0):.1f} s:")
    summary = res.get("summary") or {}
    for key in ("gamma", "e_g", "e_s", "e_theta", "qp_infeasible", "startup_s"):
        if key in summary:
            print(f"  {key:<14} {summary[key]}")
    print(f"  experiment steps {res.get('experiment_steps')}, rps errors {res.get('rps_errors')}")
    print(f"  current-rule counts {res.get('master_counts')}")
    print(
        f"  data files and log.txt in {res.get('out_dir')} (harness analyze {res.get('out_dir')})"
    )
    counts = res.get("master_counts") or {}
    bad = int(counts.get("collision", 0) or 0) + int(counts.get("boundary", 0) or 0)
    return 1 if bad else 0
