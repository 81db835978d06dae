"""CLI handlers: ``harness run``, ``list``, ``reproduce`` and ``regress`` (see harness/cli.py)."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from analysis.atomic import write_text
from formation.errors import ConfigError

__all__ = [
    "cmd_list",
    "cmd_regress",
    "cmd_reproduce",
    "cmd_run",
    "reproduce_jobs",
    "run_job",
    "run_jobs",
]


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Run one experiment (a picklable job dict) and return its metrics document.

    Keys: ``target`` (id or YAML path), ``overrides`` (list), ``seed`` (int or None), ``out``
    (folder or None: nothing saved), ``figures`` (bool), ``gif`` (bool), ``label`` (str),
    ``show`` (bool).
    """
    from analysis.figures import make_figures
    from analysis.metrics import metrics_document
    from experiments.runner import run_experiment

    t0 = time.perf_counter()
    result = run_experiment(
        job["target"],
        seed=job.get("seed"),
        overrides=job.get("overrides", ()),
        show=job.get("show", False),
    )
    doc = metrics_document(result.log)
    out = job.get("out")
    if out is not None:
        # metrics.json is written last, as the mark of a complete output folder: a stale one is
        # removed first, so a run interrupted while saving never sits beside an older run's
        # metrics (the run log itself is written atomically, run.json last; see RunLog.save).
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").unlink(missing_ok=True)
        result.log.save(out)
        if job.get("figures", True):
            make_figures(result.log, out, gif=job.get("gif", False))
        write_text(out / "metrics.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    doc["timing"]["job_wall_s"] = time.perf_counter() - t0
    return {"label": job.get("label", str(job["target"])), "job": job, "doc": doc}


def run_jobs(
    jobs: Sequence[dict[str, Any]],
    n_procs: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[dict[str, Any]]:
    """Run ``jobs`` in ``n_procs`` processes (in this process when 1); results in job order."""
    n_procs = max(1, min(n_procs or os.cpu_count() or 1, len(jobs)))
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    done = 0

    def report(i: int, res: dict[str, Any]) -> None:
        nonlocal done
        done += 1
        results[i] = res
        say(
            f"[{done}/{len(jobs)}] {res['label']:<30} {res['doc']['timing']['job_wall_s']:6.1f} s"
            f"   (elapsed {time.perf_counter() - t0:5.1f} s)"
        )

    say(f"running {len(jobs)} run(s) in {n_procs} process(es) ...")
    if n_procs == 1:
        for i, job in enumerate(jobs):
            report(i, run_job(job))
    else:
        with ProcessPoolExecutor(max_workers=n_procs) as pool:
            futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
            for fut in as_completed(futures):
                report(futures[fut], fut.result())
    return [r for r in results if r is not None]


def _jobs(args: argparse.Namespace) -> int | None:
    """``--jobs`` validated (None: one process per core)."""
    jobs = getattr(args, "jobs", None)
    if jobs is None:
        return None
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ConfigError(f"--jobs must be a positive integer, got {jobs!r}")
    return jobs


def _out_dir(text: str | os.PathLike) -> Path:
    """``--out`` checked before any work: a folder, or a path where one can be created.

    Raises
    ------
    ConfigError
        If the path (or one of its parents) exists and is not a folder.
    """
    path = Path(text)
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise ConfigError(f"--out {str(text)!r}: {str(p)!r} exists and is not a folder")
            break
    return path


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _flag_overrides(args: argparse.Namespace) -> list[str]:
    out = list(getattr(args, "overrides", []) or [])
    if getattr(args, "coupled", False):
        out.append("coupled=true")
    if getattr(args, "physics", False):
        out.append("robotarium.physics=true")
    if getattr(args, "noise", False):
        out.append("robotarium.noise=true")
    return out


def _print_metrics(doc: dict[str, Any]) -> None:
    print(f"{doc['experiment']} (seed {doc['seed']}):")
    for key, value in doc["metrics"].items():
        if value is not None:
            print(
                f"  {key:<26} {value:.6g}" if isinstance(value, float) else f"  {key:<26} {value}"
            )
    cyc = doc["timing"].get("control_cycle_ms")
    if cyc:
        print(f"  control cycle [ms]         median {cyc['median']:.3f}, p95 {cyc['p95']:.3f}")


def cmd_run(args: argparse.Namespace) -> int:
    """``harness run ID_OR_PATH``: one experiment; run log, metrics.json and figures in --out."""
    from experiments.registry import resolve_target

    resolve_target(args.target)  # unknown id / missing file: clear error before any work
    name = Path(args.target).stem if str(args.target).endswith((".yaml", ".yml")) else args.target
    out = _out_dir(args.out) if args.out else _out_dir(Path("results") / name)
    job = {
        "target": args.target,
        "overrides": _flag_overrides(args),
        "seed": args.seed,
        "out": str(out),
        "figures": True,
        "gif": False,
        "show": bool(args.show),
        "label": name,
    }
    res = run_job(job)
    _print_metrics(res["doc"])
    print(f"wrote {out}/run.npz, run.json, metrics.json and figures")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    """``harness list``: registered ids with one-line descriptions."""
    from experiments.registry import EXPERIMENTS

    width = max(len(i) for i in EXPERIMENTS)
    for eid, exp in EXPERIMENTS.items():
        print(f"{eid:<{width}}  {exp.description}")
    return 0


def reproduce_jobs(
    out: Path, *, gif: bool = True, coupled: bool = True, figures: bool = True
) -> list[dict[str, Any]]:
    """The jobs of ``harness reproduce`` (longest first, so parallel processes finish together)."""
    from experiments.registry import EXPERIMENTS

    jobs = []
    order = sorted(EXPERIMENTS.values(), key=lambda e: not e.id.startswith(("fig3", "fig2")))
    for exp in order:
        jobs.append(
            {
                "target": exp.id,
                "overrides": [],
                "out": str(out / exp.id),
                "figures": figures,
                "gif": gif,
                "label": exp.id,
            }
        )
    if coupled:
        for exp in EXPERIMENTS.values():
            if exp.coupled_comparison:
                jobs.append(
                    {
                        "target": exp.id,
                        "overrides": ["coupled=true"],
                        "out": str(out / "coupled" / exp.id),
                        "figures": figures,
                        "gif": False,
                        "label": f"{exp.id} (coupled)",
                    }
                )
    return jobs


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``harness reproduce``: every experiment, every figure, ``report.md``."""
    from analysis.report import build_report

    out = _out_dir(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = reproduce_jobs(out, gif=not args.no_gif, coupled=not args.no_coupled)
    t0 = time.perf_counter()
    results = run_jobs(jobs, _jobs(args), _progress)
    wall = time.perf_counter() - t0
    primary = {r["doc"]["experiment"]: r["doc"] for r in results if "coupled" not in r["label"]}
    coupled = {r["doc"]["experiment"]: r["doc"] for r in results if "coupled" in r["label"]}
    n_procs = max(1, min(_jobs(args) or os.cpu_count() or 1, len(jobs)))
    text = build_report(primary, coupled, wall_s=wall, jobs=n_procs, out=out)
    write_text(out / "report.md", text)
    summary = {eid: doc["metrics"] for eid, doc in primary.items()}
    write_text(out / "metrics.json", json.dumps(summary, indent=1, allow_nan=False) + "\n")
    print(f"reproduced {len(primary)} experiments (+{len(coupled)} coupled) in {wall:.1f} s")
    print(f"wrote {out / 'report.md'}")
    return 0


def cmd_regress(args: argparse.Namespace) -> int:
    """``harness regress``: compare every experiment's metrics with analysis/golden."""
    from analysis.regress import compare, load_golden, write_golden
    from experiments.registry import EXPERIMENTS, get

    ids = list(args.only) if args.only else list(EXPERIMENTS)
    for eid in ids:
        get(eid)
    ids.sort(key=lambda e: not e.startswith(("fig3", "fig2")))  # longest first: better packing
    jobs = [{"target": eid, "overrides": [], "out": None, "label": eid} for eid in ids]
    results = run_jobs(jobs, _jobs(args), _progress)
    failed = 0
    for res in results:
        doc = res["doc"]
        eid = doc["experiment"]
        if args.update:
            path = write_golden(eid, doc["seed"], doc["metrics"])
            print(f"{eid}: wrote {path}")
            continue
        mismatches = compare(doc["metrics"], load_golden(eid))
        if mismatches:
            failed += 1
            print(f"{eid}: FAIL")
            for m in mismatches:
                print(f"  {m}")
        else:
            print(f"{eid}: ok ({len(doc['metrics'])} metrics)")
    if failed:
        print(f"{failed} of {len(results)} experiment(s) differ from analysis/golden")
        return 1
    return 0
