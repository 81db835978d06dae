"""Robotarium export: time to export fig3, and the CVXOPT QP adapter's solve time.

- ``export fig3-obstacles-v1`` (v1 and v2): resolve the config and write the folder + zip
  (target: <= 2 s);
- ``CvxoptQP`` on random feasible QPs of the safety filter's size: N = 4 (8 variables, 40 rows)
  and N = 20 (40 variables, 400 rows), box bounds included; the testbed's cycle is 33 ms.
"""

from __future__ import annotations

import tempfile

import numpy as np

from benchmarks._timing import measure, row


def _qp(n: int, m: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    P = 2.0 * np.eye(n)
    q = rng.normal(size=n)
    G = rng.normal(size=(m, n))
    h = G @ rng.normal(scale=0.1, size=n) + rng.uniform(0.0, 0.5, size=m)
    return P, q, G, h, -np.ones(n), np.ones(n)


def run(quick: bool = False) -> list[dict]:
    from harness.export import export_experiment
    from harness.export.commands import resolved_config
    from harness.export.templates.cvxopt_qp import CvxoptQP

    rows = []
    reps = 3 if quick else 10
    for target in ("v1", "v2"):
        with tempfile.TemporaryDirectory() as tmp:
            k = [0]

            def once(target=target, tmp=tmp, k=k):
                k[0] += 1
                export_experiment(
                    resolved_config("fig3-obstacles-v1"), target=target, out_dir=f"{tmp}/{k[0]}"
                )

            stats = measure(once, repeat=reps, warmup=1)
        rows.append(row("export", "fig3-obstacles-v1", f"export {target}", stats, 2e6))
    solver = CvxoptQP()
    for n_robots, m in ((4, 40), (20, 400)):
        problem = _qp(2 * n_robots, m)
        stats = measure(lambda p=problem: solver(*p), repeat=20 if quick else 200, warmup=5)
        rows.append(row("export", f"QP N={n_robots} ({m} rows)", "cvxopt adapter", stats))
    return rows
