"""Run one experiment in the harness: config -> script ``main(config, hooks)`` -> :class:`RunLog`.

The runner is the harness side of the script contract: :class:`HarnessHooks` builds the harness
Robotarium (no live figure, no real-time wait, obstacles from the config's waypoint data, optional
physics and noise from a seeded Generator), records each step's data, and updates the sheet from
the controlled points (the sheet is a visual/metric layer, never fed back to the controller).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from analysis.runlog import Recorder, RunLog
from experiments.config import ExperimentConfig, load_config
from experiments.registry import resolve_target
from experiments.resolve import build_sheet, resolve_config
from formation.errors import ConfigError, HarnessError

__all__ = [
    "QP_STATUS",
    "HarnessHooks",
    "RunFailedError",
    "RunResult",
    "config_sha256",
    "run_config",
    "run_experiment",
    "run_metadata",
]

#: Codes of the logged ``qp_status``: the nominal input was safe, only the box bound, the QP was
#: solved, or the QP failed and the config's fallback acted.
QP_STATUS = {"nominal": 0, "box": 1, "optimal": 2, "fallback": 3, "relaxed": 4}


class _Waypoints:
    """Centres and velocities ``(2, M)`` of obstacles' waypoint data at a time ``t`` [s].

    The rule is the script's (``experiments.scripts.robotarium_transport.track_states``, one
    implementation), tabulated once at the run's step times ``t = k dt`` (k = 0 … n_steps); a
    time that is not one of them exactly is computed when asked. So every step reads its
    obstacles from the table, with the values a call at that time gives, bit for bit.
    """

    def __init__(self, obstacles: list, dt: float | None = None, n_steps: int = 0) -> None:
        self._tracks: list = []
        self._dt = dt
        self._times: list[float] = []
        self._c = np.zeros((1, 2, 0))
        if not obstacles:  # (the script module is imported only when there are obstacles)
            return
        from experiments.scripts.robotarium_transport import obstacle_tracks, track_states

        self._track_states = track_states
        self._tracks = obstacle_tracks(obstacles)
        if dt is not None:
            self._times = [k * dt for k in range(n_steps + 1)]
            self._c, self._v = track_states(self._tracks, self._times)
            self._c.setflags(write=False)

    @property
    def tabulated(self) -> bool:
        """Whether the step times are tabulated (obstacles and ``dt`` given)."""
        return bool(self._times)

    def _index(self, t: float) -> int | None:
        if self._times and math.isfinite(t):
            k = round(t / self._dt)
            if 0 <= k < len(self._times) and self._times[k] == t:
                return k
        return None

    def centres(self, t: float) -> np.ndarray:
        """Centres ``(2, M)`` [m] at ``t`` (a read-only row of the table, or a new array)."""
        if not self._tracks:
            return self._c[0]
        k = self._index(t)
        return self._track_states(self._tracks, (t,))[0][0] if k is None else self._c[k]

    def states(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres and velocities ``(2, M)`` at ``t`` (new arrays)."""
        k = self._index(t)
        if k is None:
            c, v = self._track_states(self._tracks, (t,))
            return c[0], v[0]
        return self._c[k].copy(), self._v[k].copy()


_TABULATED: list = []  # the class below, made at its first use (harness imported only then)


def _tabulated_obstacle(radius: float, table: _Waypoints, j: int, position, velocity):
    """A ``MovingCircleObstacle`` (trajectory ``position``, ``velocity``) of column ``j`` of
    ``table``, whose :meth:`state` at a step time ``t = k dt`` reads row ``k`` of the table.

    Those rows are what the callables return at ``t`` (the same ``_Waypoints`` rule), so each
    state is the callables' one bit for bit, without the calls and their validation of each
    result (the table was made from the validated config); any other time asks the callables.
    """
    if not _TABULATED:
        from harness.obstacles import MovingCircleObstacle

        class TabulatedObstacle(MovingCircleObstacle):
            def __init__(self, radius, table, j, position, velocity) -> None:
                super().__init__(radius, trajectory=position, velocity=velocity)
                self._table = table
                self._centres = np.ascontiguousarray(table._c[:, :, j])  # (K, 2) [m]
                self._velocities = np.ascontiguousarray(table._v[:, :, j])  # (K, 2) [m/s]

            def state(self, t: float):
                k = self._table._index(t)
                if k is None:
                    return super().state(t)
                return self._centres[k].copy(), self._velocities[k].copy(), self.radius

        _TABULATED.append(TabulatedObstacle)
    return _TABULATED[0](radius, table, j, position, velocity)


def _obstacle_functions(ob: dict[str, Any], dt: float | None = None, n_steps: int = 0):
    """``(position(t), velocity(t))`` (2,) of one obstacle's waypoint data (see _Waypoints;
    tabulated at ``t = k dt``, k = 0 … n_steps, when ``dt`` is given)."""
    table = _Waypoints([ob], dt, n_steps)

    def position(t: float) -> np.ndarray:
        return table.states(t)[0][:, 0]

    def velocity(t: float) -> np.ndarray:
        return table.states(t)[1][:, 0]

    return position, velocity


class HarnessHooks:
    """The ``hooks`` object handed to an experiment script in the harness.

    Parameters
    ----------
    config
        The resolved config.
    sheet
        The sheet model driven by the controlled points (updated every ``sheet.update_every``
        steps, and every step while its last node–obstacle distance is below
        ``sheet.full_rate_within_m``; its nodes logged every ``sheet.log_every`` steps).
    rng
        The run's Generator (Robotarium noise).
    show
        Show the live Robotarium figure.
    solver
        Optional QP solver override (name or callable) for the safety filter.
    progress
        Optional ``progress(k)`` called after each step ``k`` has been recorded (a progress bar).
    """

    def __init__(
        self,
        config: dict[str, Any],
        sheet,
        rng: np.random.Generator,
        *,
        show: bool = False,
        solver: Any = None,
        progress: Callable[[int], object] | None = None,
    ) -> None:
        self.config = config
        self.progress = progress
        self.last_step: int | None = None  # the last step k whose on_step completed
        self._step_started: int | None = None
        self.sheet = sheet
        self.rng = rng
        self.show = show
        self.solver = solver
        self.robotarium = None
        self.events: list[tuple[float, str, str]] = []
        self._log_every = config["log"]["every"]
        self._sheet_every = config["sheet"]["update_every"]
        self._frame_every = config["sheet"]["log_every"]
        self._dt = float(config["dt_s"])
        # The steps the top views show (the samples nearest to snapshots_s, and the last one):
        # the sheet is brought up to date and logged there whatever the logging periods, so a
        # snapshot never shows a mesh from another time than its robots.
        n_steps = round(float(config["duration_s"]) / self._dt)
        self._snapshot_steps = {
            min(n_steps, round(float(s) / self._dt)) for s in config.get("snapshots_s", [])
        } | {0, n_steps}
        # columns presized for the whole run (steps 0..n_steps); the sheet metrics for the
        # sheet's own period (updates near obstacles grow them)
        extra = len(self._snapshot_steps) + 1
        self.steps = Recorder(capacity=n_steps // self._log_every + extra)
        self.sheet_frames = Recorder(capacity=n_steps // self._frame_every + extra)
        self.sheet_metrics = Recorder(capacity=n_steps // self._sheet_every + extra)
        self._obstacles = list(config.get("obstacles", []))
        self._obs_fn = [
            _obstacle_functions(ob, self._dt, n_steps) for ob in self._obstacles
        ]  # the Robotarium's obstacles
        self._waypoints = _Waypoints(self._obstacles, self._dt, n_steps)  # the logged centres
        self._radii = np.array([ob["radius_m"] for ob in self._obstacles], dtype=float)
        mesh = sheet.mesh
        self._edge_i = np.ascontiguousarray(mesh.edges[:, 0])  # (contiguous: faster gathers)
        self._edge_j = np.ascontiguousarray(mesh.edges[:, 1])
        self._rest_len = mesh.edge_lengths()
        self._nodes = sheet.nodes
        self._last_sheet_k = None
        # Sheet scheduling: full rate near obstacles, where the Fig. 3 metric is decided.
        self._full_rate_within = float(config["sheet"].get("full_rate_within_m", 0.0))
        self._sheet_distance = np.inf  # node–obstacle-centre distance at the last update [m]

    # ------------------------------------------------------------------ Robotarium
    def make_robotarium(self, **kwargs):
        """Build the harness Robotarium: headless, not real-time, with the config's extras."""
        from harness.obstacles import CircleObstacle, MovingCircleObstacle
        from harness.robotarium import Robotarium

        rcfg = self.config["robotarium"]
        obstacles = []
        for j, (ob, (pos, vel)) in enumerate(zip(self._obstacles, self._obs_fn)):
            if len(ob["points"]) == 1:
                obstacles.append(CircleObstacle(ob["points"][0], ob["radius_m"]))
            elif self._waypoints.tabulated:
                obstacles.append(_tabulated_obstacle(ob["radius_m"], self._waypoints, j, pos, vel))
            else:
                obstacles.append(MovingCircleObstacle(ob["radius_m"], trajectory=pos, velocity=vel))
        extras: dict[str, Any] = {"physics": rcfg["physics"], "obstacles": tuple(obstacles)}
        if rcfg["noise"]:
            from harness.noise import NoiseModel

            extras["noise"] = NoiseModel.default()
            extras["rng"] = self.rng
        kwargs = dict(kwargs)
        kwargs["show_figure"] = self.show
        kwargs["sim_in_real_time"] = False
        self.robotarium = Robotarium(**kwargs, **extras)
        return self.robotarium

    # ------------------------------------------------------------------ logging
    def _obstacle_centres(self, t: float) -> np.ndarray:
        """Obstacle centres ``(2, K)`` at ``t`` (from the table of the run's step times)."""
        return self._waypoints.centres(t)

    def _sheet_due(self, k: int, snapshot: bool) -> bool:
        """Whether step ``k`` updates the sheet: its period, a snapshot, or near an obstacle."""
        return (
            k % self._sheet_every == 0 or snapshot or self._sheet_distance < self._full_rate_within
        )

    def _update_sheet(self, k: int, t: float, P: np.ndarray) -> None:
        first = self._last_sheet_k is None
        if first:
            nodes = self.sheet.update(P, self._dt)  # first call places the sheet at rest
        else:
            nodes = self.sheet.update(P, (k - self._last_sheet_k) * self._dt)
        self._last_sheet_k = k
        # the largest node displacement since the previous update [m] (0 at the placement):
        # bounds how far the node-obstacle distance can have moved between two updates
        step = nodes - self._nodes
        motion = 0.0 if first else float(np.sqrt(np.max(np.einsum("ij,ij->j", step, step))))
        self._nodes = nodes
        if self.show and self.robotarium is not None:  # the live figure shows the sheet too
            self.robotarium.draw_sheet(nodes, self.sheet.mesh.triangles)
        e = nodes[:, self._edge_j] - nodes[:, self._edge_i]
        ell = np.sqrt(np.add.reduce(e * e, axis=0))  # np.linalg.norm(e, axis=0), its formula
        metrics = {"sheet_max_stretch": np.max(ell / self._rest_len), "sheet_motion_m": motion}
        if self._radii.size:
            c = self._obstacle_centres(t)
            d = np.hypot(nodes[0][:, None] - c[0][None, :], nodes[1][:, None] - c[1][None, :])
            self._sheet_distance = float(np.min(d))
            metrics["sheet_obstacle_distance"] = self._sheet_distance
            metrics["sheet_obstacle_clearance"] = np.min(d - self._radii[None, :])
        self.sheet_metrics.append(t, metrics)

    def on_step(self, k: int, t: float, data: dict[str, Any]) -> None:
        """Record step ``k`` (time ``t`` [s]) and update the sheet from the controlled points."""
        self._step_started = k
        qp = data.get("qp")
        if qp is not None and qp.fallback is not None and self.robotarium is not None:
            # the end-of-run report must not claim "no errors" beside safety-filter fallbacks
            r = self.robotarium
            r.safety_fallbacks = getattr(r, "safety_fallbacks", 0) + 1
        self._record(k, t, data)
        self.last_step = k
        if self.progress is not None:
            self.progress(k)

    def failed_step(self) -> int:
        """The step during which the run failed (the Robotarium's iteration count if any)."""
        if self.robotarium is not None:
            return int(self.robotarium.iterations)
        if self._step_started is None:
            return 0
        if self._step_started == self.last_step:
            return self._step_started + 1
        return self._step_started

    def _record(self, k: int, t: float, data: dict[str, Any]) -> None:
        P = data["P"]
        snapshot = k in self._snapshot_steps
        if self._sheet_due(k, snapshot):
            self._update_sheet(k, t, P)
        if k % self._frame_every == 0 or snapshot:
            self.sheet_frames.append(t, {"sheet_nodes": self._nodes})
        if k % self._log_every != 0 and not snapshot:
            return
        row = {name: data[name] for name in ("P", "V", "u_nom", "u", "gamma", "e_s", "e_theta")}
        row["e_g"] = data["e_g"]
        row["timing_cycle_s"] = data["timing_cycle_s"]
        if "P_true" in data:  # true controlled points (measurement noise on)
            row["P_true"] = data["P_true"]
        if "x" in data:
            row["x"] = data["x"]
            row["dxu"] = data["dxu"]
        if self._radii.size:
            row["obstacle_centers"] = self._obstacle_centres(t)
        qp = data.get("qp")
        if qp is not None:
            status = "fallback" if qp.fallback is not None else qp.status
            row["qp_status"] = QP_STATUS.get(status, QP_STATUS["fallback"])
            row["qp_active"] = int(np.count_nonzero(qp.active))
            h = np.asarray(qp.h, dtype=float)
            row["qp_h_min"] = float(h.min()) if h.size else np.inf
            row["timing_qp_build_s"] = float(qp.build_time_s)
            row["timing_qp_solve_s"] = float(qp.solve_time_s)
            hard = getattr(qp, "worst_hard_h", None)
            if hard is not None:
                row["qp_hard_h_min"] = float(hard) if np.isfinite(hard) else np.inf
            totals = data.get("qp_totals")
            if totals is not None:  # the filter's cumulative counters (exact at any log period)
                row["qp_fallback_total"] = int(totals["fallbacks"])
                row["qp_relaxed_total"] = int(totals["relaxed"])
                row["qp_infeasible_streak_max_s"] = float(totals["max_streak_s"])
            if status == "fallback":
                self.events.append(
                    (t, "qp_infeasible", f"safety QP {qp.status!r}, fallback {qp.fallback!r}")
                )
            elif status == "relaxed":
                self.events.append((t, "qp_relaxed", "safety QP relaxed (least violation)"))
        self.steps.append(t, row)

    # ------------------------------------------------------------------ result
    def into(self, log: RunLog) -> None:
        """Write the recorded signals, the mesh and the Robotarium counters into ``log``."""
        self.steps.into(log, "t")
        self.sheet_frames.into(log, "t_sheet")
        self.sheet_metrics.into(log, "t_sheet_metric")
        mesh = self.sheet.mesh
        log.add("mesh_triangles", np.asarray(mesh.triangles), time=None)
        log.add("mesh_edges", np.asarray(mesh.edges), time=None)
        log.add("mesh_rest_nodes", np.asarray(mesh.nodes), time=None, unit="m")
        log.add("grasp_nodes", np.asarray(self.sheet.grasp_nodes), time=None)
        if self._radii.size:
            log.add("obstacle_radii", self._radii, time=None, unit="m")
        for t, kind, message in self.events:
            log.add_event(t, kind, message)
        if self.robotarium is not None:
            errors = getattr(self.robotarium, "errors", None)
            if errors is not None:
                log.summary["robotarium_errors"] = {k: int(v) for k, v in dict(errors).items()}


@dataclass
class RunResult:
    """A finished run: its log, the script's summary and the wall time [s].

    ``failure`` is ``None`` for a run that ran to its end; for a run that raised (see
    :class:`RunFailedError`) it is ``{"type", "message", "step", "t_s", "where", "traceback"}``.
    """

    log: RunLog
    summary: dict[str, Any]
    wall_s: float
    failure: dict[str, Any] | None = None


class RunFailedError(HarnessError, RuntimeError):
    """The experiment script (or the safety filter, the sheet model ...) raised mid-run.

    ``result`` is the partial :class:`RunResult`: the log holds every step recorded before the
    failure and ``log.summary["failure"]`` (= ``result.failure``) says when and what failed.
    The original exception is ``__cause__``.
    """

    def __init__(self, message: str, result: RunResult) -> None:
        super().__init__(message)
        self.result = result

    @property
    def failure(self) -> dict[str, Any]:
        return self.result.failure or {}


def _failure_info(exc: BaseException, step: int, dt: float) -> dict[str, Any]:
    """What, where and when: exception type and message, step k, t = k dt [s], innermost frame."""
    frames = traceback.extract_tb(exc.__traceback__)
    where = f"{frames[-1].filename}:{frames[-1].lineno}" if frames else None
    return {
        "type": type(exc).__name__,
        "message": str(exc),
        "step": int(step),
        "t_s": float(step * dt),
        "where": where,
        "traceback": "".join(traceback.format_exception(type(exc), exc, exc.__traceback__)),
    }


def config_sha256(data: dict[str, Any]) -> str:
    """SHA-256 (hex) of a validated config's canonical JSON (sorted keys, no NaN), seed included."""
    body = {k: v for k, v in data.items() if k != "_source"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def run_metadata(config: ExperimentConfig) -> dict[str, Any]:
    """``RunLog.meta["run"]``: ``modified``, ``config_sha256``, ``overrides``, ``noise``,
    ``physics``.

    The config layer's ``experiments.config.run_identity`` computes it when it exists (one place
    for the rule); otherwise: ``modified`` is false only when the config declares a registered id
    and equals the registered config read with no overrides (the seed excepted: ``--seed``
    picks a run of an experiment, it does not change it); an unregistered id is modified.
    """
    try:
        from experiments.config import run_identity  # type: ignore[attr-defined]
    except ImportError:
        run_identity = None
    if run_identity is not None:
        return dict(run_identity(config))
    from experiments.registry import EXPERIMENTS

    data = config.data
    modified = True
    exp = EXPERIMENTS.get(data.get("id"))
    if exp is not None:
        registered = load_config(exp.config, seed=int(data["seed"])).data
        modified = config_sha256(data) != config_sha256(registered)
    rob = data.get("robotarium") or {}
    return {
        "modified": bool(modified),
        "config_sha256": config_sha256(data),
        "overrides": list(config.overrides),
        "noise": bool(rob.get("noise", False)),
        "physics": bool(rob.get("physics", False)),
    }


def run_config(
    config: ExperimentConfig,
    *,
    show: bool = False,
    solver: Any = None,
    progress: Callable[[int], object] | None = None,
) -> RunResult:
    """Run a validated config in the harness and return its :class:`RunResult`.

    ``progress(k)`` is called after each recorded step k (of ``round(duration_s / dt_s) + 1``).

    Raises
    ------
    RunFailedError
        If the script raised an :class:`Exception` mid-run; it carries the partial result.
    """
    data = dict(config.data)
    data["_source"] = config.source
    sheet = build_sheet(data)
    resolved = resolve_config(data, sheet)
    resolved.pop("_source", None)
    module = importlib.import_module(resolved["script"])
    if not hasattr(module, "main"):
        raise ConfigError(f"{config.source}: script {resolved['script']!r} has no main()")
    rng = np.random.default_rng(resolved["seed"])
    hooks = HarnessHooks(resolved, sheet, rng, show=show, solver=solver, progress=progress)
    _settle_sheet(sheet, resolved)
    t0 = time.perf_counter()
    error: Exception | None = None
    try:
        summary = module.main(resolved, hooks)
    except Exception as exc:  # kept with the partial log, re-raised below
        error, summary = exc, None
    wall = time.perf_counter() - t0
    safety = resolved.get("safety", {})
    solver_name = None
    if safety.get("enabled"):
        solver_name = str(safety["options"].get("solver", "default"))
        if solver is not None:
            solver_name = getattr(solver, "__name__", str(solver))
    log = RunLog(resolved["id"], resolved, resolved["seed"], solver=solver_name)
    log.meta["run"] = run_metadata(config)
    hooks.into(log)
    log.summary["script"] = summary or {}
    log.summary["timing_wall_s"] = wall
    if error is None:
        return RunResult(log=log, summary=summary or {}, wall_s=wall)
    failure = _failure_info(error, hooks.failed_step(), float(resolved["dt_s"]))
    log.summary["failure"] = {k: v for k, v in failure.items() if k != "traceback"}
    result = RunResult(log=log, summary={}, wall_s=wall, failure=failure)
    raise RunFailedError(
        f"{resolved['id']}: the run failed at step {failure['step']} "
        f"(t = {failure['t_s']:.3f} s): {failure['type']}: {failure['message']}",
        result,
    ) from error


def _settle_sheet(sheet, config: dict[str, Any]) -> None:
    """Bring the sheet to rest at the start P(0) before t = 0 (``sheet.settle_s`` [s], not logged).

    The grasp points start at the rest layout rigidly fitted to P(0) (the sheet undeformed), move
    linearly to P(0) during the first half of ``settle_s`` and are held there for the second
    half, so the sheet starts sagged and deformed as the start requires, and at rest (every
    experiment starts at rest). Nothing is done when ``settle_s`` is 0.
    """
    settle = float(config["sheet"].get("settle_s", 0.0))
    if settle <= 0:
        return
    P0 = np.asarray(config["initial"]["positions"], dtype=float)
    rest = np.asarray(sheet.rest_grasp_xy, dtype=float)
    rest_c = rest - rest.mean(axis=1, keepdims=True)
    P0_c = P0 - P0.mean(axis=1, keepdims=True)
    angle = np.arctan2(np.sum(rest_c[0] * P0_c[1] - rest_c[1] * P0_c[0]), np.sum(rest_c * P0_c))
    c, s = np.cos(angle), np.sin(angle)
    start = np.array([[c, -s], [s, c]]) @ rest_c + P0.mean(axis=1, keepdims=True)
    dt = float(config["dt_s"])
    n = max(2, round(settle / dt))
    ramp = n // 2
    for k in range(n):
        a = min(1.0, k / ramp)
        sheet.update((1.0 - a) * start + a * P0, dt)


def run_experiment(
    target: str | Path,
    *,
    seed: int | None = None,
    overrides: Iterable[str] = (),
    show: bool = False,
    solver: Any = None,
    progress: Callable[[int], object] | None = None,
) -> RunResult:
    """Run a registered experiment id or a YAML config path (see :func:`run_config`)."""
    path = resolve_target(target)
    config = load_config(path, overrides, seed=seed)
    return run_config(config, show=show, solver=solver, progress=progress)
