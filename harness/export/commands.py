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
import time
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
        res = dry_run(
            result.out_dir,
            rps_path=getattr(args, "rps_path", None),
            skip_startup=bool(getattr(args, "skip_startup", False)),
        )
        return _print_dry_run(res)
    return 0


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
) -> dict:
    """Run an export headless in a new process; return the runner's result (a dict).

    On the harness (``rps_path=None``) or on the rps code in ``rps_path``.  Data files and
    ``log.txt`` go to ``out_dir`` (default ``<export_dir>.dry-run``); ``script_args`` are the
    script's command-line arguments.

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
    if script_args:
        cmd += ["--", *map(str, script_args)]
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout_s)
    if proc.returncode != 0 or not js.is_file():
        tail = "\n".join((proc.stderr or proc.stdout).splitlines()[-12:])
        raise ExportError(f"dry run of {export_dir} failed:\n{tail}")
    return json.loads(js.read_text(encoding="utf-8"))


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
