"""``harness bench``: run every ``benchmarks/bench_*.py`` module and print one table.

Each benchmark module defines ``run(quick: bool = False) -> list[dict]`` returning rows made by
:func:`benchmarks._timing.row` (group, case, impl, median_us, p95_us, n, optional target_us).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import platform
import sys
import tempfile
from pathlib import Path

import benchmarks


def discover() -> list[str]:
    return sorted(
        m.name for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_")
    )


def format_table(rows: list[dict]) -> str:
    lines = [
        "| group | case | impl | median [µs] | p95 [µs] | target [µs] |",
        "|---|---|---|---:|---:|---:|",
    ]
    for r in rows:
        target = f"{r['target_us']:.0f}" if "target_us" in r else ""
        lines.append(
            f"| {r['group']} | {r['case']} | {r['impl']} | {r['median_us']:.1f} | "
            f"{r['p95_us']:.1f} | {target} |"
        )
    return "\n".join(lines)


def run_all(names: list[str], quick: bool) -> list[dict]:
    rows: list[dict] = []
    for name in names:
        module = importlib.import_module(f"benchmarks.{name}")
        print(f"running {name} ...", file=sys.stderr, flush=True)
        rows.extend(module.run(quick=quick))
    return rows


def cmd_bench(args: argparse.Namespace) -> int:
    names = discover()
    if args.only:
        wanted = {n if n.startswith("bench_") else f"bench_{n}" for n in args.only}
        unknown = wanted - set(names)
        if unknown:
            from formation.errors import ConfigError

            raise ConfigError(
                f"--only: unknown benchmark(s) {sorted(unknown)}; expected some of {names}"
            )
        names = [n for n in names if n in wanted]
    rows = run_all(names, quick=args.quick)
    print(format_table(rows))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "cores": os.cpu_count(),
        "rows": rows,
    }
    with tempfile.NamedTemporaryFile("w", dir=out.parent, delete=False, suffix=".tmp") as fh:
        json.dump(payload, fh, indent=2)
    os.replace(fh.name, out)
    print(f"wrote {out}", file=sys.stderr)
    return 0
