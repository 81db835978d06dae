"""CLI handlers: ``harness run``, ``list``, ``reproduce`` and ``regress`` (see harness/cli.py)."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any

from analysis.atomic import write_text
from formation.errors import ConfigError

__all__ = [
    "cmd_list",
    "cmd_regress",
    "cmd_reproduce",
    "cmd_run",
    "render_job",
    "reproduce_jobs",
    "run_job",
    "run_jobs",
]


def run_job(job: dict[str, Any]) -> dict[str, Any]:
    """Run one experiment (a picklable job dict) and return its metrics document.

    Keys: ``target`` (id or YAML path), ``overrides`` (list), ``seed`` (int or None), ``out``
    (``None``: nothing saved; else a new folder, e.g. inside a :class:`RunFolder` stage, written
    by :func:`~experiments.runfolder.write_run`), ``figures`` (bool), ``gif`` (bool), ``pdf``
    (bool: PDF files beside the PNGs), ``label`` (str), ``show`` (bool). A run that raised is
    not an exception here: its document has verdict ``"failed"`` and a ``failure`` section (and
    its partial log is saved in ``out``).
    """
    from experiments.runfolder import run_document, write_run
    from experiments.runner import RunFailedError, run_experiment

    t0 = time.perf_counter()
    try:
        result = run_experiment(
            job["target"],
            seed=job.get("seed"),
            overrides=job.get("overrides", ()),
            show=job.get("show", False),
        )
    except RunFailedError as exc:
        result = exc.result
    out = job.get("out")
    figures, gif, pdf = job.get("figures", True), job.get("gif", False), job.get("pdf", False)
    # deferred: the figures are drawn by render_job tasks from the saved run (a run that
    # failed draws its best-effort figures here, as write_run does)
    defer = bool(job.get("defer_figures")) and out is not None and figures
    defer = defer and result.failure is None
    if out is not None:
        doc = write_run(result, out, figures=figures and not defer, gif=gif, pdf=pdf)
    else:
        doc = run_document(result.log, result.failure)
    doc["timing"]["job_wall_s"] = time.perf_counter() - t0
    res = {"label": job.get("label", str(job["target"])), "job": job, "doc": doc}
    if defer:
        res["render"] = [{"out": out, "panels": True, "gif": False, "pdf": pdf}]
        if gif:
            res["render"].append({"out": out, "panels": False, "gif": True, "pdf": False})
    return res


def render_job(task: dict[str, Any]) -> dict[str, Any]:
    """Draw the figures of a run folder written by :func:`run_job` with ``defer_figures``.

    ``task``: ``out`` (the folder, holding run.npz/run.json), ``panels`` (bool: the PNG
    panels, with ``pdf`` the PDFs too), ``gif`` (bool: the animation). The log is read back
    from the folder (the same arrays as in memory). Returns ``{"out", "wall_s"}``.
    """
    from analysis.figures import formats_for, make_figures
    from analysis.runlog import RunLog

    t0 = time.perf_counter()
    log = RunLog.load(task["out"])
    make_figures(
        log,
        task["out"],
        gif=bool(task.get("gif")),
        formats=formats_for(bool(task.get("pdf"))),
        panels=bool(task.get("panels", True)),
    )
    return {"out": task["out"], "wall_s": time.perf_counter() - t0}


def run_jobs(
    jobs: Sequence[dict[str, Any]],
    n_procs: int | None = None,
    progress: Callable[[str], None] | None = None,
    *,
    bar: Any = None,
) -> list[dict[str, Any]]:
    """Run ``jobs`` in ``n_procs`` processes (in this process when 1); results in job order.

    ``progress(line)`` gets one line per finished run; ``bar`` (a
    :func:`harness.progress.progress_bar`) advances by one per finished run.
    """
    n_procs = max(1, min(n_procs or os.cpu_count() or 1, len(jobs)))
    say = progress or (lambda _msg: None)
    t0 = time.perf_counter()
    results: list[dict[str, Any] | None] = [None] * len(jobs)
    done = 0

    def report(i: int, res: dict[str, Any]) -> None:
        nonlocal done
        done += 1
        results[i] = res
        line = res["doc"].get("verdict", {}).get("line", "")
        say(
            f"[{done}/{len(jobs)}] {res['label']:<30} {res['doc']['timing']['job_wall_s']:6.1f} s"
            f"   (elapsed {time.perf_counter() - t0:5.1f} s)  {line}"
        )
        if bar is not None:
            bar.update(1)

    def rendered(i: int, info: dict[str, Any]) -> None:
        timing = results[i]["doc"]["timing"]
        timing["figures_wall_s"] = timing.get("figures_wall_s", 0.0) + info["wall_s"]

    say(f"running {len(jobs)} run(s) in {n_procs} process(es) ...")
    if n_procs == 1:
        for i, job in enumerate(jobs):
            res = run_job(job)
            report(i, res)
            for task in res.pop("render", []):
                rendered(i, render_job(task))
    else:
        # a job with deferred figures returns render tasks: they go to the pool as soon as
        # its run is saved, so the panels and the animation of the longest run are drawn by
        # whichever processes are free instead of after it, one by one
        with ProcessPoolExecutor(max_workers=n_procs) as pool:
            futures = {pool.submit(run_job, job): ("run", i) for i, job in enumerate(jobs)}
            while futures:
                done_now, _ = wait(futures, return_when=FIRST_COMPLETED)
                for fut in done_now:
                    kind, i = futures.pop(fut)
                    if kind == "render":
                        rendered(i, fut.result())
                        continue
                    res = fut.result()
                    report(i, res)
                    for task in res.pop("render", []):
                        futures[pool.submit(render_job, task)] = ("render", i)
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


def _quiet(args: argparse.Namespace) -> bool:
    return bool(getattr(args, "quiet", False))


def _lines(args: argparse.Namespace, bar: Any = None) -> Callable[[str], None]:
    """Where per-run lines go: above the bar on a terminal, stderr otherwise, nowhere if quiet."""
    if _quiet(args):
        return lambda _msg: None
    if bar is not None and not bar.disable:
        return bar.write
    return lambda msg: print(msg, file=sys.stderr, flush=True)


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


def _print_failure(command: str, doc: dict[str, Any]) -> None:
    fail = doc.get("failure") or {}
    where = f" (at {fail['where']})" if fail.get("where") else ""
    print(
        f"harness {command}: error: the run failed at step {fail.get('step')} "
        f"(t = {fail.get('t_s', 0.0):.3f} s): {fail.get('type')}: {fail.get('message')}{where}",
        file=sys.stderr,
    )


def cmd_run(args: argparse.Namespace) -> int:
    """``harness run ID_OR_PATH``: one experiment into a new run folder (see experiments.runfolder).

    Without ``--out`` the folder is ``runs/<id>/<UTC time>-seed<k>/``; ``--out DIR`` must be new
    or empty unless ``--overwrite``. Exit 0 when the verdict is ``completed`` or ``completed with
    fallbacks``, 1 when ``failed`` (the data is kept), 2 for a usage or config error.
    """
    from experiments.config import load_config
    from experiments.registry import resolve_target
    from experiments.runfolder import default_run_dir, run_to_folder
    from harness.progress import progress_bar

    path = resolve_target(args.target)  # unknown id / missing file: clear error before any work
    overrides = _flag_overrides(args)
    config = load_config(path, overrides, seed=args.seed)  # bad --set: error before any folder
    claimed = None
    if args.out:
        out = _out_dir(args.out)
    else:
        out = claimed = default_run_dir(config.id, config.data["seed"])
    n_steps = round(float(config.data["duration_s"]) / float(config.data["dt_s"])) + 1
    bar = progress_bar(n_steps, f"{config.id}", unit="step", quiet=_quiet(args))

    def step_done(k: int) -> None:
        bar.update(1)
        if k == n_steps - 1:  # the last step: the log and figures are written next
            bar.set_postfix_str("writing the run log and figures")

    try:
        with bar:
            doc = run_to_folder(
                path,
                out,
                seed=args.seed,
                overrides=overrides,
                overwrite=bool(getattr(args, "overwrite", False)),
                show=bool(args.show),
                pdf=bool(getattr(args, "pdf", False)),
                progress=step_done,
            )
    except BaseException:
        if claimed is not None:
            with contextlib.suppress(OSError):
                claimed.rmdir()  # only if the run left it empty
        raise
    _print_metrics(doc)
    written = doc["out"]
    if doc.get("failure"):
        _print_failure("run", doc)
        print(f"wrote the partial run to {written}/ (run.npz, run.json, error.txt, metrics.json)")
    else:
        print(f"wrote {written}/run.npz, run.json, metrics.json and figures")
    verdict = doc["verdict"]
    print(f"verdict: {verdict['line']}")
    return 1 if verdict["verdict"] == "failed" else 0


def cmd_list(args: argparse.Namespace) -> int:
    """``harness list``: registered ids with one-line descriptions."""
    from experiments.registry import EXPERIMENTS

    width = max(len(i) for i in EXPERIMENTS)
    for eid, exp in EXPERIMENTS.items():
        print(f"{eid:<{width}}  {exp.description}")
    return 0


def _cost_rank(eid: str) -> int:
    """Sort key, longest run first: Fig. 3 (CBF QP every step), Fig. 2 (165 s, ARAP), the rest."""
    for rank, prefix in enumerate(("fig3", "fig2")):
        if eid.startswith(prefix):
            return rank
    return 2


def reproduce_jobs(
    out: Path,
    *,
    gif: bool = True,
    coupled: bool = True,
    figures: bool = True,
    pdf: bool = False,
    coupled_figures: bool = False,
) -> list[dict[str, Any]]:
    """The jobs of ``harness reproduce`` (longest first, so parallel processes finish together).

    ``pdf`` adds the PDF files of every figure. The coupled-controller comparison runs write
    their run logs and metrics; their own panels only with ``coupled_figures`` (the report
    draws the coupled-vs-uncoupled overlay from the two saved logs either way).
    """
    from experiments.registry import EXPERIMENTS

    jobs = []
    order = sorted(EXPERIMENTS.values(), key=lambda e: _cost_rank(e.id))
    for exp in order:
        jobs.append(
            {
                "target": exp.id,
                "overrides": [],
                "out": str(out / exp.id),
                "figures": figures,
                "gif": gif,
                "pdf": pdf,
                "defer_figures": True,  # drawn by render_job tasks (see run_jobs)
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
                        "figures": figures and coupled_figures,
                        "gif": False,
                        "pdf": pdf,
                        "label": f"{exp.id} (coupled)",
                    }
                )
    return jobs


def _is_reproduce_output(path: Path) -> bool:
    """Whether ``path`` is a folder ``harness reproduce`` wrote (its report.md's title)."""
    report = path / "report.md"
    try:
        with report.open(encoding="utf-8") as fh:
            return fh.readline().strip() == "# Reproduction report"
    except (OSError, UnicodeDecodeError):
        return False


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``harness reproduce``: every experiment, every figure, ``report.md``, in one folder.

    The folder is written whole (see experiments.runfolder) and replaces an earlier reproduce
    output at ``--out``; any other non-empty folder is refused unless ``--overwrite``.
    """
    from analysis.report import build_report
    from experiments.runfolder import RunFolder
    from harness.progress import progress_bar

    out = _out_dir(args.out)
    overwrite = bool(getattr(args, "overwrite", False)) or _is_reproduce_output(out)
    n_procs_arg = _jobs(args)
    with RunFolder(out, overwrite=overwrite) as folder:
        stage = folder.path
        assert stage is not None
        pdf = bool(getattr(args, "pdf", False))
        jobs = reproduce_jobs(
            stage,
            gif=not args.no_gif,
            coupled=not args.no_coupled,
            pdf=pdf,
            coupled_figures=bool(getattr(args, "coupled_figures", False)),
        )
        t0 = time.perf_counter()
        with progress_bar(len(jobs), "reproduce", unit="run", quiet=_quiet(args)) as bar:
            results = run_jobs(jobs, n_procs_arg, _lines(args, bar), bar=bar)
        wall = time.perf_counter() - t0
        primary = {r["doc"]["experiment"]: r["doc"] for r in results if "coupled" not in r["label"]}
        coupled = {r["doc"]["experiment"]: r["doc"] for r in results if "coupled" in r["label"]}
        n_procs = max(1, min(n_procs_arg or os.cpu_count() or 1, len(jobs)))
        from analysis.figures import formats_for

        formats = formats_for(pdf)
        text = build_report(primary, coupled, wall_s=wall, jobs=n_procs, out=stage, formats=formats)
        write_text(stage / "report.md", text)
        summary = {eid: doc["metrics"] for eid, doc in primary.items()}
        write_text(stage / "metrics.json", json.dumps(summary, indent=1, allow_nan=False) + "\n")
    failed = [r["label"] for r in results if r["doc"]["verdict"]["verdict"] == "failed"]
    print(f"reproduced {len(primary)} experiments (+{len(coupled)} coupled) in {wall:.1f} s")
    print(f"wrote {out / 'report.md'}")
    if failed:
        for r in results:
            if r["label"] in failed:
                print(f"{r['label']}: {r['doc']['verdict']['line']}")
        return 1
    return 0


def cmd_regress(args: argparse.Namespace) -> int:
    """``harness regress``: compare every experiment's metrics with analysis/golden."""
    from analysis.regress import compare, load_golden, write_golden
    from experiments.registry import EXPERIMENTS, get
    from harness.progress import progress_bar

    ids = list(args.only) if args.only else list(EXPERIMENTS)
    for eid in ids:
        get(eid)
    ids.sort(key=_cost_rank)  # longest first: better packing
    jobs = [{"target": eid, "overrides": [], "out": None, "label": eid} for eid in ids]
    n_procs = _jobs(args)
    with progress_bar(len(jobs), "regress", unit="run", quiet=_quiet(args)) as bar:
        results = run_jobs(jobs, n_procs, _lines(args, bar), bar=bar)
    failed = 0
    for res in results:
        doc = res["doc"]
        eid = doc["experiment"]
        if doc.get("failure"):  # never written as a golden either
            failed += 1
            print(f"{eid}: FAIL ({doc['verdict']['line']})")
            _print_failure("regress", doc)
            continue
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
