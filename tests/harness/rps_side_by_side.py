"""Run one Robotarium example script on the real rps code or on the harness, and record it.

Used by ``tests/harness/test_harness_rps_examples.py`` (each run in its own process)::

    python tests/harness/rps_side_by_side.py real|harness REF SEED OUT.json SCRIPT.py \
        [--solver rps|harness] [--max-steps K]

REF is ``0.0.0`` (the pip-installed rps), ``v1-master`` or ``v2`` (the folders of
``../shared/data/rps``).  Both sides: headless (Agg), no real-time waits, NumPy's and Python's
global generators seeded with SEED, noise off, V2's start-up phase off (the real V2 is built
with ``skip_initialization=True``; the harness with ``--skip-startup``), and at most
``MAX_STEPS`` steps.  The real side gets ``np.mat`` (removed in NumPy 2) so that it can run the
2020 scripts at all, and 0.0.0 a ``RegularPolygon`` that takes its positional arguments (its
constructor fails on matplotlib ≥ 3.6 otherwise).  OUT gets ``{"status", "error", "steps",
"errors"}``; OUT.npy the poses after every step (K, 3, N).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import sys
import traceback
from pathlib import Path

import numpy as np

MAX_STEPS = 20_000
REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared" / "data" / "rps"
REF_DIRS = {"v1-master": SHARED / "v1-master-5ec16db", "v2": SHARED / "v2-master-b23069e"}


class StepCap(BaseException):
    """Raised when a script runs past MAX_STEPS (its loop would not end)."""


class _FastTime:
    """Stands in for ``time`` in the real rps.robotarium: each call is 1 s later (no waits)."""

    def __init__(self, real):
        self._real = real
        self._t = 0.0

    def time(self):
        self._t += 1.0
        return self._t

    def __getattr__(self, name):
        return getattr(self._real, name)


def _regular_polygon_shim() -> None:
    """rps 0.0.0 calls ``RegularPolygon(xy, n, radius, orientation)``, positional arguments
    matplotlib ≥ 3.6 refuses; accept them (in this test process only) so 0.0.0 can run."""
    import matplotlib.patches as mpatches

    base = mpatches.RegularPolygon

    class RegularPolygon(base):
        def __init__(self, xy, numVertices, *args, **kwargs):
            if args:
                kwargs.setdefault("radius", args[0])
            if len(args) > 1:
                kwargs.setdefault("orientation", args[1])
            super().__init__(xy, numVertices, **kwargs)

    mpatches.RegularPolygon = RegularPolygon


def _errors_real(robot) -> dict:
    errs = dict(getattr(robot, "_errors", {}) or {})
    out = {}
    for key, value in errs.items():
        if key.endswith("_string"):
            continue
        out[key] = max(value.values()) if isinstance(value, dict) else int(value)
    return out


def _errors_harness(robot) -> dict:
    c = robot.checker
    version = getattr(robot, "rps_version", None)
    if version == "v2":
        v2 = c.v2_counts() if hasattr(c, "v2_counts") else {}
        return {k: int(v) for k, v in v2.items() if v}
    counts = robot.errors
    names = {"boundary": "boundary", "collision": "collision", "actuator": "actuator"}
    return {names[k]: int(v) for k, v in counts.items() if k in names and v}


def main(argv: list[str]) -> int:
    impl, ref, seed, out, script = argv[:5]
    solver = argv[argv.index("--solver") + 1] if "--solver" in argv else "rps"
    global MAX_STEPS
    if "--max-steps" in argv:
        MAX_STEPS = int(argv[argv.index("--max-steps") + 1])
    seed = int(seed)
    os.environ["MPLBACKEND"] = "Agg"
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    plt.show = lambda *a, **k: None
    plt.pause = lambda *a, **k: None
    record: dict = {"poses": [], "status": "ok", "error": None, "robots": []}

    if impl == "real":
        if ref in REF_DIRS:
            sys.path.insert(0, str(REF_DIRS[ref]))
        if not hasattr(np, "mat"):
            setattr(np, "mat", np.asmatrix)  # noqa: B010 - removed in NumPy 2
        if ref == "0.0.0":
            _regular_polygon_shim()
        import rps.robotarium as rr

        rr.time = _FastTime(rr.time)
        cls = rr.Robotarium
        orig_init, orig_step = cls.__init__, cls.step

        def init(self, *args, **kwargs):
            if ref == "v2":
                kwargs["skip_initialization"] = True
            with contextlib.redirect_stdout(io.StringIO()):
                orig_init(self, *args, **kwargs)
            record["robots"].append(self)

        def step(self):
            orig_step(self)
            poses = self._poses if ref == "v2" else self.poses
            record["poses"].append(np.array(poses, dtype=float).copy())
            if len(record["poses"]) >= MAX_STEPS:
                raise StepCap

        cls.__init__, cls.step = init, step
        sys.path.insert(0, str(Path(script).resolve().parent))
        sys.argv = [script]
        np.random.seed(seed)  # noqa: NPY002 - rps draws from the global state
        random.seed(seed)
        runner = lambda: __import__("runpy").run_path(script, run_name="__main__")  # noqa: E731
        errors_of = _errors_real
    else:
        sys.path.insert(0, str(REPO))
        from harness import robotarium as hr
        from harness.scripts import run_script

        cls = hr.Robotarium
        orig_init, orig_step = cls.__init__, cls.step

        def init(self, *args, **kwargs):
            orig_init(self, *args, **kwargs)
            record["robots"].append(self)

        def step(self):
            orig_step(self)
            record["poses"].append(self._poses.copy())
            if len(record["poses"]) >= MAX_STEPS:
                raise StepCap

        cls.__init__, cls.step = init, step
        runner = lambda: run_script(  # noqa: E731
            script, as_rps=True, seed=seed, rps_version=ref, skip_startup=True, rps_solver=solver
        )
        errors_of = _errors_harness

    script = str(Path(script).resolve())
    os.chdir(Path(script).parent)  # as a user runs it: from its own folder (GTLogo.png …)
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            runner()
    except StepCap:
        record["status"] = "step cap"
    except SystemExit as exc:
        if exc.code not in (None, 0):
            record["status"] = "error"
            record["error"] = f"SystemExit({exc.code})"
    except BaseException as exc:
        record["status"] = "error"
        tb = traceback.extract_tb(exc.__traceback__)
        where = next((f"{Path(f.filename).name}:{f.lineno}" for f in reversed(tb)), "?")
        record["error"] = f"{type(exc).__name__}: {exc} ({where})"[:400]
    robot = record["robots"][-1] if record["robots"] else None
    result = {
        "status": record["status"],
        "error": record["error"],
        "steps": len(record["poses"]),
        "errors": errors_of(robot) if robot is not None else {},
    }
    Path(out).write_text(json.dumps(result))
    if record["poses"] and len({p.shape for p in record["poses"]}) == 1:
        np.save(str(out) + ".npy", np.stack(record["poses"]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


def compare(real_out: str | Path, harness_out: str | Path) -> dict:
    """Compare two recorded runs: status, steps, error counts, max |Δpose| over common steps."""
    real = json.loads(Path(real_out).read_text())
    ours = json.loads(Path(harness_out).read_text())
    res = {
        "real_status": real["status"],
        "real_error": real["error"],
        "harness_status": ours["status"],
        "harness_error": ours["error"],
        "real_steps": real["steps"],
        "harness_steps": ours["steps"],
        "real_errors": real["errors"],
        "harness_errors": ours["errors"],
        "max_pose_diff": None,
    }
    a, b = Path(str(real_out) + ".npy"), Path(str(harness_out) + ".npy")
    if a.is_file() and b.is_file():
        pa, pb = np.load(a), np.load(b)
        k = min(len(pa), len(pb))
        if k and pa.shape[1:] == pb.shape[1:]:
            d = pa[:k] - pb[:k]
            d[:, 2] = np.arctan2(np.sin(d[:, 2]), np.cos(d[:, 2]))
            res["max_pose_diff"] = float(np.max(np.abs(d)))
    return res
