"""Sweep throughput: the 2 x 2 grid x 3 seeds of a shortened Fig. 2 (12 runs, 2 s each, noise).

Rows (per-run wall time in µs; ``runs/min`` in the case text):

- ``serial harness run``: 12 separate ``harness run`` processes, one after the other (what a shell
  loop does: interpreter start, imports and figures every time);
- ``sweep, 1 process``: ``run_sweep(jobs=1)``, the pure run time with no pool;
- ``sweep, local pool``: the default backend, one process per core;
- ``sweep, Dask LocalCluster``: 2 worker processes, with and without the cluster's start-up.

The Dask overhead per run is ``(T_dask - T_pool) x workers / runs`` (worker time the Dask path adds
to each run over the process pool doing the same work); the target is <= 10 % of a serial run.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks._timing import row

_SHORT = "duration_s=2.0"
_GROUP = "sweep: Fig. 2 (2 s) 2x2 grid x 3 seeds, noise"


def _spec():
    from experiments.sweep import make_spec

    return make_spec(
        "fig2-transport-v1",
        base=[_SHORT],
        grid={"gains.k1g": [0.02, 0.05], "gains.k1s": [0.1, 0.2]},
        seeds="0:3",
        noise=True,
        name="bench",
    )


def _stats(per_run_s: float, n: int) -> dict:
    us = per_run_s * 1e6
    return {"median_us": us, "p95_us": us, "n": n}


def run(quick: bool = False) -> list[dict]:
    from experiments.sweep import expand, run_sweep

    spec = _spec()
    tasks = expand(spec)
    n = len(tasks)
    workers = 2  # the pool and the cluster get the same number of processes
    rows = []
    root = Path(__file__).resolve().parents[1]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        # serial `harness run` processes (a shell loop); quick: 4 of the 12
        shell = tasks[:4] if quick else tasks
        t0 = time.perf_counter()
        for k, task in enumerate(shell):
            cmd = [
                sys.executable,
                "-m",
                "harness",
                "run",
                task["target"],
                "--seed",
                str(task["seed"]),
                "--out",
                str(tmp / f"shell{k}"),
            ]
            for text in task["overrides"]:
                cmd += ["--set", text]
            subprocess.run(cmd, cwd=root, check=True, capture_output=True)
        serial = (time.perf_counter() - t0) / len(shell)
        rows.append(
            row(
                _GROUP,
                f"{60 / serial:.1f} runs/min",
                "serial harness run",
                _stats(serial, len(shell)),
            )
        )

        t0 = time.perf_counter()
        run_sweep(spec, tmp / "one", jobs=1, progress=False, say=lambda _m: None)
        one = (time.perf_counter() - t0) / n
        rows.append(row(_GROUP, f"{60 / one:.1f} runs/min", "sweep, 1 process", _stats(one, n)))

        t0 = time.perf_counter()
        run_sweep(spec, tmp / "pool", jobs=workers, progress=False, say=lambda _m: None)
        t_pool = time.perf_counter() - t0
        rows.append(
            row(
                _GROUP,
                f"{60 * n / t_pool:.1f} runs/min",
                f"sweep, local pool ({workers})",
                _stats(t_pool / n, n),
            )
        )

        try:
            import distributed
        except ImportError:
            return rows
        t0 = time.perf_counter()
        with distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            t_start = time.perf_counter() - t0
            address = cluster.scheduler_address
            t1 = time.perf_counter()
            run_sweep(spec, tmp / "dask", scheduler=address, progress=False, say=lambda _m: None)
            t_dask = time.perf_counter() - t1
        rows.append(
            row(
                _GROUP,
                f"{60 * n / t_dask:.1f} runs/min",
                "sweep, Dask LocalCluster (2)",
                _stats(t_dask / n, n),
            )
        )
        rows.append(
            row(
                _GROUP,
                f"{60 * n / (t_dask + t_start):.1f} runs/min, start-up {t_start:.1f} s",
                "sweep, Dask LocalCluster (2) incl. start-up",
                _stats((t_dask + t_start) / n, n),
            )
        )
        overhead = max(0.0, t_dask - t_pool) * workers / n
        rows.append(
            row(
                _GROUP,
                f"Dask overhead per run = {100 * overhead / serial:.1f} % of a serial run",
                "Dask overhead per run",
                _stats(overhead, n),
                target_us=0.1 * serial * 1e6,
            )
        )
    return rows
