"""``harness export ID_OR_PATH --target v1|v2 --out DIR`` (the CLI handler).

``ID_OR_PATH`` is an experiment id, a YAML config, or a plain Robotarium script (``.py``, exported
as it is by :func:`~harness.export.exporter.export_script`).

The CLI is the composition root, so this handler may import ``experiments`` (lazily) to turn an
experiment id or YAML path into its resolved config; :func:`export_experiment` itself only takes
the resolved config.
"""

from __future__ import annotations

import argparse
import time

from formation.errors import ExportError

__all__ = ["cmd_export", "resolved_config"]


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
    overrides = getattr(args, "overrides", []) or []
    if str(args.target).endswith(".py"):
        if overrides:
            raise ExportError(
                f"--set: overrides apply to experiment configs, not to the script {args.target}"
            )
        result = export_script(args.target, target=args.api, out_dir=args.out)
    else:
        config = resolved_config(args.target, overrides)
        result = export_experiment(config, target=args.api, out_dir=args.out)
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
    return 0
