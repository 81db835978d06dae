"""Dry-run an export on the reference Robotarium simulator (``rps``), headless, before uploading.

``python -m harness.export.rps_runner DIR [--json OUT]`` imports ``DIR/main.py`` (with ``DIR``
first on ``sys.path``) and makes exactly the call of its ``__main__`` block,
``main(CONFIG, hooks=_TestbedHooks())``.  The only change to the run is the Robotarium's
constructor arguments: ``show_figure=False`` and ``sim_in_real_time=False`` (a subclass of
``rps.robotarium.Robotarium`` put in its place), so the run is headless and as fast as the
machine allows.  Matplotlib uses the Agg backend.

It prints and (with ``--json``) writes: the script's returned summary, the error counters of
rps's own checks (``r._errors``: boundary, collision, actuator; PyPI-2020 rules, collision =
centre distance ≤ 0.11 m), and the same checks under the current rules (centres offset
0.025 m forward, ≤ 0.135 m) computed from the poses of every step with
:class:`harness.checks.ErrorChecker`.

Run each export in its own process: rps PyPI-2020 keeps its error counters in a mutable default
argument, so they carry over between ``Robotarium`` instances of one process.

The file depends only on the standard library, numpy, matplotlib and rps, so it can also be run
*as a file* by another interpreter that has only the server's libraries (e.g. a Python 3.10 venv
with numpy 2.2.6, scipy 1.15.3, cvxopt 1.3.2, matplotlib 3.10.8 and rps):
``/path/to/python3.10 harness/export/rps_runner.py DIR``; the current-rule counts are then
``null`` (they need this project's ``harness.checks``).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
import time
from pathlib import Path

__all__ = ["main", "run_export"]


def run_export(export_dir: str | Path) -> dict:
    """Run ``export_dir/main.py`` on rps headless and return the summary and error counts."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np
    import rps.robotarium

    try:  # absent when the runner is run as a file by another interpreter (see module doc)
        from harness.checks import ErrorChecker
    except ImportError:
        ErrorChecker = None

    export_dir = Path(export_dir).resolve()
    main_py = export_dir / "main.py"
    if not main_py.is_file():
        raise FileNotFoundError(f"{main_py} does not exist (not an export folder?)")

    instances = []
    trace: list[tuple[np.ndarray, np.ndarray]] = []
    base = rps.robotarium.Robotarium

    class HeadlessRobotarium(base):
        """rps Robotarium with show_figure=False, sim_in_real_time=False; records poses."""

        def __init__(
            self,
            number_of_robots=-1,
            show_figure=True,
            sim_in_real_time=True,
            initial_conditions=None,
        ):
            if initial_conditions is None:
                initial_conditions = np.array([])
            super().__init__(number_of_robots, False, False, initial_conditions)
            instances.append(self)

        def step(self):
            trace.append((np.array(self.poses, dtype=float), np.array(self.velocities, float)))
            return super().step()

    rps.robotarium.Robotarium = HeadlessRobotarium
    sys.path.insert(0, str(export_dir))
    try:
        spec = importlib.util.spec_from_file_location("robotarium_export_main", main_py)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        t0 = time.perf_counter()
        summary = module.main(module.CONFIG, hooks=module._TestbedHooks())
        wall = time.perf_counter() - t0
    finally:
        rps.robotarium.Robotarium = base
        sys.path.remove(str(export_dir))
    if len(instances) != 1:
        raise RuntimeError(f"expected one Robotarium, the script made {len(instances)}")
    r = instances[0]
    rps_errors = {k: v for k, v in r._errors.items() if not k.endswith("_string")}
    master = None
    if ErrorChecker is not None:
        checker = ErrorChecker(r.number_of_robots, rules="master")
        for poses, dxu in trace:
            checker.check(poses, dxu)
        master = checker.counts()
    return {
        "summary": summary,
        "rps_errors": rps_errors,
        "master_counts": master,
        "rps_file": rps.robotarium.__file__,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "iterations": int(r._iterations),
        "final_poses": np.asarray(r.poses, dtype=float).tolist(),
        "wall_s": wall,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m harness.export.rps_runner",
        description="run an export folder's main.py on the reference rps simulator, headless",
    )
    parser.add_argument("export_dir")
    parser.add_argument("--json", default=None, help="write the results to this JSON file")
    args = parser.parse_args(argv)
    out = run_export(args.export_dir)
    text = json.dumps(out, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
