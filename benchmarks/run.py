"""``harness bench``: run every ``benchmarks/bench_*.py`` module and print one table.

Each benchmark module defines ``run(quick: bool = False) -> list[dict]`` returning rows made by
:func:`benchmarks._timing.row` (group, case, impl, median_us, p95_us, n, optional target_us and
the ``result`` of the median against it: ``"pass"``, ``"FAIL"`` or ``None`` without a target).

The table and ``results.json`` go to ``--out`` (a folder; default ``bench-results/<UTC time>/``
under the current directory, never the package's own folder), written whole through
:class:`experiments.runfolder.RunFolder`. ``--check`` makes a missed target exit 1.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import platform
import sys
from pathlib import Path

import benchmarks
from benchmarks._timing import verdict_of

__all__ = ["cmd_bench", "default_out", "discover", "format_table", "run_all", "summary"]


def discover() -> list[str]:
    return sorted(
        m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_")
    )


def format_table(rows: list[dict]) -> str:
    """A Markdown table: median, p95, the target and whether the median met it."""
    lines = [
        "| group | case | impl | median [µs] | p95 [µs] | target [µs] | result |",
        "|---|---|---|---:|---:|---:|---|",
    ]
    for r in rows:
        target = f"≤ {r['target_us']:.0f}" if r.get("target_us") is not None else ""
        result = verdict_of(r) or ""
        lines.append(
            f"| {r['group']} | {r['case']} | {r['impl']} | {r['median_us']:.1f} | "
            f"{r['p95_us']:.1f} | {target} | {result} |"
        )
    return "\n".join(lines)


def summary(rows: list[dict]) -> tuple[int, int]:
    """``(targets, missed)``: rows with a target, and those whose median missed it."""
    judged = [verdict_of(r) for r in rows]
    return sum(v is not None for v in judged), sum(v == "FAIL" for v in judged)


def run_all(names: list[str], quick: bool, say=None, bar=None) -> list[dict]:
    rows: list[dict] = []
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        if say is not None:
            say(f"running {name} ...")
        rows.extend(module.run(quick=quick))
        if bar is not None:
            bar.update(1)
    for r in rows:
        r["result"] = verdict_of(r)
    return rows


def default_out() -> Path:
    """``./bench-results/<UTC time>/`` (a new folder name per run)."""
    from experiments.runfolder import utc_stamp

    base = Path("bench-results") / utc_stamp()
    path, n = base, 2
    while path.exists():
        path = base.with_name(f"{base.name}-{n}")
        n += 1
    return path


def _inside_package(path: Path) -> bool:
    pkg = Path(benchmarks.__file__).resolve().parent
    try:
        Path(os.path.abspath(path)).resolve().relative_to(pkg)
    except ValueError:
        return False
    return True


def cmd_bench(args: argparse.Namespace) -> int:
    from analysis.atomic import write_text
    from experiments.runfolder import RunFolder
    from formation.errors import ConfigError
    from harness.progress import progress_bar

    names = discover()
    if args.only:
        wanted = {n if n.startswith("bench_") else f"bench_{n}" for n in args.only}
        unknown = wanted - set(names)
        if unknown:
            raise ConfigError(
                f"--only: unknown benchmark(s) {sorted(unknown)}; expected some of {names}"
            )
        names = [n for n in names if n in wanted]
    out = Path(args.out) if args.out else default_out()
    if _inside_package(out):
        raise ConfigError(
            f"--out {str(args.out)!r} is inside the installed benchmarks package "
            f"({Path(benchmarks.__file__).parent}); choose a folder elsewhere"
        )
    quiet = bool(getattr(args, "quiet", False))
    with RunFolder(out, overwrite=bool(getattr(args, "overwrite", False))) as folder:
        assert folder.path is not None
        with progress_bar(len(names), "bench", unit="module", quiet=quiet) as bar:
            if quiet:
                say = None
            elif not bar.disable:
                say = bar.write
            else:

                def say(msg: str) -> None:
                    print(msg, file=sys.stderr, flush=True)

            rows = run_all(names, quick=args.quick, say=say, bar=bar)
        table = format_table(rows)
        targets, missed = summary(rows)
        payload = {
            "python": sys.version.split()[0],
            "machine": platform.machine(),
            "cores": os.cpu_count(),
            "quick": bool(args.quick),
            "targets": targets,
            "missed": missed,
            "rows": rows,
        }
        write_text(folder.path / "results.json", json.dumps(payload, indent=2) + "\n")
        write_text(folder.path / "results.md", table + "\n")
    print(table)
    print(
        f"{targets - missed} of {targets} target(s) met" + (f", {missed} missed" if missed else "")
    )
    print(f"wrote {out / 'results.json'} and results.md", file=sys.stderr)
    if missed and getattr(args, "check", False):
        return 1
    return 0
