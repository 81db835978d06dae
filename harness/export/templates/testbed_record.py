"""Records an exported script's run on the Robotarium and saves it where the testbed returns it.

Copied into every export as ``testbed_record.py``; it needs only the standard library, numpy and
the ``rps`` the script runs on.  Importing it wraps two public methods of
``rps.robotarium.Robotarium`` (whatever class that is on the server):

* ``get_poses()``: every returned pose array (3, N) [m, m, rad] starts a new row; rows taken
  while the V2 constructor drives the robots to their start poses (``r.initializing`` true) are
  marked as start-up rows;
* ``set_velocities(ids, dxu)``: the commanded unicycle velocities (2, N) [m/s, rad/s] of the
  current row (NaN for robots never commanded in that row).

An exported experiment also passes :meth:`Recorder.on_step` as its ``hooks.on_step``, which
records the experiment's own signals (controlled points, double-integrator velocities, inputs,
formation errors, QP status) at every step.

At the end (:func:`finish`: after ``main()`` for an experiment, right after the script's
``r.debug()`` / ``r.call_at_scripts_end()`` for a plain script) it

1. saves the run with ``np.save`` into the working directory, the folder whose data files the
   testbed returns:

   ``robotarium_run_robots.npy``   (K, 1 + 5N) float: ``[startup, x (3N), dxu (2N)]`` per row,
                                   each block row-major (``x.reshape(-1)``);
   ``robotarium_run_signals.npy``  (S, C) float: the experiment's signals, one row per step
                                   (experiments only), columns named in the meta file;
   ``robotarium_run_meta.npy``     uint8: UTF-8 JSON (format, experiment, target, config and its
                                   SHA-256, column layouts, the summary); numbers only, so
                                   ``np.load(..., allow_pickle=False)`` reads every file;

2. prints one line, ``robotarium run summary: {...}`` (JSON), with the final formation errors (an
   experiment), the step counts, the collision and boundary counts by the current rule from the
   recorded poses, rps's own error counters when it has them, and the start-up time.

Each file is written to a temporary in the same folder and renamed, so a file that is there is
complete.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

__all__ = ["FORMAT", "PREFIX", "QP_STATUS", "Recorder", "finish", "recorder"]

#: Version of the saved layout (read by ``harness analyze``).
FORMAT = 1
#: File-name prefix of the saved files.
PREFIX = "robotarium_run"
#: Codes of the recorded QP status (the harness run log's ``qp_status``).
QP_STATUS = {"nominal": 0, "box": 1, "optimal": 2, "fallback": 3, "relaxed": 4}

# The current collision and arena rules (robotarium-api.md §1.8): centres shifted 0.025 m forward
# along the heading closer than 0.135 m collide; the arena is [-1.6, 1.6] x [-1, 1] m.
_COLLISION_OFFSET = 0.025
_COLLISION_DIAMETER = 0.135
_ARENA = (-1.6, 1.6, -1.0, 1.0)
_DT = 0.033

# experiment signals recorded by on_step: name -> shape given N (None: scalar)
_SIGNALS = (
    ("x", (3, "N")),
    ("P", (2, "N")),
    ("V", (2, "N")),
    ("u_nom", (2, "N")),
    ("u", (2, "N")),
    ("dxu", (2, "N")),
    ("e_g", (2,)),
    ("gamma", ()),
    ("e_s", ()),
    ("e_theta", ()),
    ("timing_cycle_s", ()),
    ("qp_status", ()),
    ("qp_active", ()),
    ("qp_h_min", ()),
    ("timing_qp_build_s", ()),
    ("timing_qp_solve_s", ()),
)


class _Rows:
    """A growable (K, width) float array (doubling; no allocation in most appends)."""

    def __init__(self, width: int) -> None:
        self.data = np.full((512, width), np.nan)
        self.n = 0

    def new_row(self) -> np.ndarray:
        if self.n == len(self.data):
            grown = np.full((2 * len(self.data), self.data.shape[1]), np.nan)
            grown[: self.n] = self.data
            self.data = grown
        row = self.data[self.n]
        self.n += 1
        return row

    def array(self) -> np.ndarray:
        return self.data[: self.n].copy()


class Recorder:
    """The run of one script: robot rows (every ``get_poses``) and experiment signals."""

    def __init__(self) -> None:
        self.meta: dict = {}
        self.robot = None  # the Robotarium instance (the first one that reports poses)
        self.n = None
        self.rows = None
        self.row = None
        self.signals = None
        self.columns = None
        self.t0 = time.time()
        self.t_start = None  # wall time of the first experiment row
        self.finished = False
        self.auto_finish = True  # plain scripts: finish right after the end call

    # ------------------------------------------------------------------ robot rows
    def _poses(self, robot, poses) -> None:
        if self.robot is None:
            self.robot = robot
            self.n = int(np.shape(poses)[1])
            self.rows = _Rows(1 + 5 * self.n)
        if robot is not self.robot:
            return
        startup = bool(getattr(robot, "initializing", False))
        if not startup and self.t_start is None:
            self.t_start = time.time()
        self.row = self.rows.new_row()
        self.row[0] = 1.0 if startup else 0.0
        self.row[1 : 1 + 3 * self.n] = np.asarray(poses, dtype=float).reshape(-1)

    def _velocities(self, robot, ids, dxu) -> None:
        if robot is not self.robot or self.row is None:
            return
        dxu = np.asarray(dxu, dtype=float).reshape(2, -1)
        block = self.row[1 + 3 * self.n :].reshape(2, self.n)
        block[:, np.asarray(ids, dtype=int).reshape(-1)] = dxu

    # ------------------------------------------------------------------ experiment signals
    def on_step(self, k, t, data) -> None:
        """``hooks.on_step`` of an exported experiment: one signals row per step."""
        if self.signals is None:
            n = int(np.shape(data["P"])[1])
            self.columns = {}
            start = 1  # column 0: t
            for name, shape in _SIGNALS:
                shape = tuple(n if s == "N" else s for s in shape)
                size = int(np.prod(shape)) if shape else 1
                self.columns[name] = [start, list(shape)]
                start += size
            self.signals = _Rows(start)
        row = self.signals.new_row()
        row[0] = float(t)
        for name, (start, shape) in self.columns.items():
            value = data.get(name)
            if name.startswith(("qp_", "timing_qp_")):
                value = _qp_value(name, data.get("qp"))
            if value is None:
                continue
            size = int(np.prod(shape)) if shape else 1
            row[start : start + size] = np.asarray(value, dtype=float).reshape(-1)


def _qp_value(name, qp):
    if qp is None:
        return None
    if name == "qp_status":
        status = "fallback" if getattr(qp, "fallback", None) is not None else qp.status
        return QP_STATUS.get(status, QP_STATUS["fallback"])
    if name == "qp_active":
        return int(np.count_nonzero(qp.active))
    if name == "qp_h_min":
        h = np.asarray(qp.h, dtype=float)
        return float(np.min(h)) if h.size else np.inf
    return float(getattr(qp, name[len("timing_qp_") :] + "_time_s", np.nan))


#: The recorder of this process (one script, one Robotarium).
recorder = Recorder()


def _counts(poses: np.ndarray) -> dict:
    """Steps with a robot outside the arena, and robot pairs too close summed over steps."""
    if poses.shape[0] == 0:
        return {"collision": 0, "boundary": 0}
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    cx = x + _COLLISION_OFFSET * np.cos(th)
    cy = y + _COLLISION_OFFSET * np.sin(th)
    i, j = np.triu_indices(poses.shape[2], k=1)
    d = np.hypot(cx[:, i] - cx[:, j], cy[:, i] - cy[:, j])
    x0, x1, y0, y1 = _ARENA
    outside = (x < x0) | (x > x1) | (y < y0) | (y > y1)
    return {
        "collision": int(np.count_nonzero(d <= _COLLISION_DIAMETER)),
        "boundary": int(np.count_nonzero(np.any(outside, axis=1))),
    }


def _save(name: str, array: np.ndarray) -> str:
    tmp = f".{name}.tmp"
    with open(tmp, "wb") as fh:
        np.save(fh, array, allow_pickle=False)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, name)
    return name


def _plain(value):
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value


def finish(summary=None) -> dict:
    """Save the run files, print the one-line summary and return it (once per process)."""
    rec = recorder
    if rec.finished:
        return {}
    rec.finished = True
    out = {"experiment": rec.meta.get("experiment"), "target": rec.meta.get("target")}
    if summary:
        out.update(_plain(summary))
    files = []
    if rec.rows is not None:
        rows = rec.rows.array()
        n = rec.n
        poses = rows[:, 1 : 1 + 3 * n].reshape(-1, 3, n)
        startup = rows[:, 0] > 0.5
        out["startup_steps"] = int(np.count_nonzero(startup))
        out["startup_s"] = round(out["startup_steps"] * _DT, 3)
        out["experiment_steps"] = int(np.count_nonzero(~startup))
        out.update(_counts(poses[~startup]))
        files.append(_save(f"{PREFIX}_robots.npy", rows))
    errors = getattr(rec.robot, "_errors", None)
    if isinstance(errors, dict):
        out["rps_errors"] = {
            str(k): int(v) for k, v in errors.items() if isinstance(v, (int, np.integer))
        }
    if rec.t_start is not None:
        out["experiment_wall_s"] = round(time.time() - rec.t_start, 3)
    if rec.signals is not None:
        files.append(_save(f"{PREFIX}_signals.npy", rec.signals.array()))
    meta = dict(rec.meta)
    meta.update(
        {
            "format": FORMAT,
            "n_robots": rec.n,
            "robots_columns": None
            if rec.n is None
            else {"startup": [0, []], "x": [1, [3, rec.n]], "dxu": [1 + 3 * rec.n, [2, rec.n]]},
            "signals_columns": rec.columns,
            "summary": out,
            "files": [*files, f"{PREFIX}_meta.npy"],
        }
    )
    text = json.dumps(_plain(meta), sort_keys=True, separators=(",", ":"))
    _save(f"{PREFIX}_meta.npy", np.frombuffer(text.encode("utf-8"), dtype=np.uint8))
    out["files"] = meta["files"]
    print("robotarium run summary: " + json.dumps(out, sort_keys=True, separators=(", ", ": ")))
    return out


def _install() -> None:
    import rps.robotarium

    cls = rps.robotarium.Robotarium
    if getattr(cls, "_testbed_record_installed", False):
        return
    get_poses, set_velocities = cls.get_poses, cls.set_velocities

    def recorded_get_poses(self, *args, **kwargs):
        poses = get_poses(self, *args, **kwargs)
        recorder._poses(self, poses)
        return poses

    def recorded_set_velocities(self, ids, velocities, *args, **kwargs):
        recorder._velocities(self, ids, velocities)
        return set_velocities(self, ids, velocities, *args, **kwargs)

    cls.get_poses = recorded_get_poses
    cls.set_velocities = recorded_set_velocities
    for end in ("debug", "call_at_scripts_end"):
        original = getattr(cls, end, None)
        if original is None:
            continue

        def ended(self, *args, _original=original, **kwargs):
            result = _original(self, *args, **kwargs)
            if recorder.auto_finish and self is recorder.robot:
                finish()
            return result

        setattr(cls, end, ended)
    cls._testbed_record_installed = True


_install()
