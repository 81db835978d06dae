"""Back from the testbed: a Robotarium run of an exported script as a harness run log.

``harness analyze DIR [--out OUT] [--compare RUN_DIR]``.  ``DIR`` is what the testbed returned
for an export (``harness export``): the data files the exported script saved in its working
directory (``robotarium_run_robots.npy``, ``robotarium_run_signals.npy`` for an experiment,
``robotarium_run_meta.npy``; layout in ``harness/export/templates/testbed_record.py``) and
``log.txt`` (its stdout).  Only ``np.load(..., allow_pickle=False)`` reads them.

For an exported experiment, :func:`testbed_runlog` rebuilds the :class:`~analysis.runlog.RunLog`
a harness run of the same config writes: every recorded step goes through the harness's own
step logger (:class:`experiments.runner.HarnessHooks`: logging period, sheet model driven by
the real controlled points, QP status), and the Robotarium counters are recounted from the real
poses with the harness's :class:`~harness.checks.ErrorChecker` (current rules, the config's
obstacles).  :func:`analyze` then writes the same ``run.npz``/``run.json``, ``metrics.json`` and
figures as ``harness run``, plus ``report.md``.  A plain script's run (an exported example) gets
the poses, the counters and a paths figure.

``--compare RUN_DIR`` (a ``harness run`` output folder) adds ``compare_errors.png`` (the four
formation errors of both runs over time on one plot) and ``compare.md``/``compare.json`` (the
final metrics of both and their differences, testbed − harness).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from analysis.atomic import atomic_write
from analysis.runlog import RunLog
from formation.errors import ConfigError

__all__ = [
    "DATA_PREFIX",
    "TestbedRun",
    "analyze",
    "cmd_analyze",
    "compare_runs",
    "load_testbed_run",
    "testbed_runlog",
]

#: File-name prefix of the exported script's data files.
DATA_PREFIX = "robotarium_run"
_FORMAT = 1
_SUMMARY_TAG = "robotarium run summary: "
_QP_NAMES = {0: "nominal", 1: "box", 2: "optimal", 3: "fallback", 4: "relaxed"}


@dataclass
class TestbedRun:
    """The files of one testbed run.

    Attributes
    ----------
    meta : dict
        The meta file's JSON (experiment, target, config, column layouts, summary).
    robots : (K, 1 + 5N) array
        One row per ``get_poses``: start-up flag, poses, commanded velocities.
    signals : (S, C) array or None
        One row per experiment step (exported experiments only).
    log_summary : dict or None
        The summary line of ``log.txt`` (``None`` when there is no log or no line).
    log_text : str
        ``log.txt`` (empty when absent).
    """

    meta: dict[str, Any]
    robots: np.ndarray
    signals: np.ndarray | None
    log_summary: dict[str, Any] | None = None
    log_text: str = ""
    source: Path = field(default_factory=Path)

    @property
    def n_robots(self) -> int:
        return int(self.meta["n_robots"])

    def _block(self, layout: dict, rows: np.ndarray, name: str) -> np.ndarray:
        start, shape = layout[name]
        size = int(np.prod(shape)) if shape else 1
        return rows[:, start : start + size].reshape((rows.shape[0], *shape))

    @property
    def startup(self) -> np.ndarray:
        """(K,) bool: rows of V2's start-up phase."""
        return self.robots[:, 0] > 0.5

    def poses(self) -> np.ndarray:
        """(K, 3, N) poses of every row [m, m, rad]."""
        return self._block(self.meta["robots_columns"], self.robots, "x")

    def velocities(self) -> np.ndarray:
        """(K, 2, N) commanded velocities of every row [m/s, rad/s] (NaN: none sent)."""
        return self._block(self.meta["robots_columns"], self.robots, "dxu")

    def signal(self, name: str) -> np.ndarray:
        """(S, ...) the experiment signal ``name`` (``t`` is column 0)."""
        if self.signals is None:
            raise ConfigError(f"{self.source}: a plain script's run has no signal {name!r}")
        if name == "t":
            return self.signals[:, 0]
        return self._block(self.meta["signals_columns"], self.signals, name)


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise ConfigError(f"{path}: unreadable data file ({exc})") from None


def _log_summary(text: str) -> dict[str, Any] | None:
    found = None
    for line in text.splitlines():
        at = line.find(_SUMMARY_TAG)
        if at >= 0:
            try:
                found = json.loads(line[at + len(_SUMMARY_TAG) :])
            except json.JSONDecodeError:
                continue
    return found


def load_testbed_run(directory: str | Path) -> TestbedRun:
    """Read what the testbed returned for an exported script.

    Raises
    ------
    ConfigError
        If the folder lacks the meta or robots file, a file is unreadable, or the layout is of
        another format or inconsistent.
    """
    d = Path(directory)
    if not d.is_dir():
        raise ConfigError(f"DIR {str(d)!r} is not a folder")
    meta_path = d / f"{DATA_PREFIX}_meta.npy"
    robots_path = d / f"{DATA_PREFIX}_robots.npy"
    for p in (meta_path, robots_path):
        if not p.is_file():
            raise ConfigError(
                f"{d}: no {p.name}; expected the data files an exported script saves "
                f"({DATA_PREFIX}_meta.npy, {DATA_PREFIX}_robots.npy, ...) and log.txt"
            )
    raw = _load_npy(meta_path)
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise ConfigError(
            f"{meta_path}: expected a uint8 vector of JSON, got {raw.dtype}{raw.shape}"
        )
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{meta_path}: not the JSON of a testbed run ({exc})") from None
    if meta.get("format") != _FORMAT:
        raise ConfigError(f"{meta_path}: format {meta.get('format')!r}, expected {_FORMAT}")
    robots = _load_npy(robots_path)
    n = meta.get("n_robots")
    if not isinstance(n, int) or robots.ndim != 2 or robots.shape[1] != 1 + 5 * n:
        raise ConfigError(
            f"{robots_path}: shape {robots.shape} does not match N = {n} robots (1 + 5N columns)"
        )
    signals = None
    if meta.get("signals_columns"):
        sig_path = d / f"{DATA_PREFIX}_signals.npy"
        if not sig_path.is_file():
            raise ConfigError(
                f"{d}: the meta file lists experiment signals but {sig_path.name} is missing"
            )
        signals = _load_npy(sig_path)
        width = max(
            s + (int(np.prod(sh)) if sh else 1) for s, sh in meta["signals_columns"].values()
        )
        if signals.ndim != 2 or signals.shape[1] != width:
            raise ConfigError(f"{sig_path}: shape {signals.shape}, expected (S, {width})")
    log_path = d / "log.txt"
    text = log_path.read_text(encoding="utf-8", errors="replace") if log_path.is_file() else ""
    return TestbedRun(meta, robots, signals, _log_summary(text), text, d)


# ---------------------------------------------------------------------------- run log
def _counts(run: TestbedRun, config: dict | None, times: np.ndarray | None) -> dict[str, int]:
    """The harness's Robotarium counters (current rules) from the experiment rows."""
    from harness.checks import ErrorChecker

    keep = ~run.startup
    poses = run.poses()[keep]
    vel = np.nan_to_num(run.velocities()[keep])
    checker = ErrorChecker(run.n_robots, rules="master")
    obstacles = list((config or {}).get("obstacles", []))
    dt = float((config or {}).get("dt_s", 0.033))
    fns = []
    if obstacles:
        from experiments.runner import _obstacle_functions

        fns = [(_obstacle_functions(ob), float(ob["radius_m"])) for ob in obstacles]
    for k in range(poses.shape[0]):
        obs = None
        if fns:
            t = k * dt
            obs = [(pos(t), vel_(t), r) for (pos, vel_), r in fns]
        checker.check(poses[k], vel[k], obstacles=obs) if obs else checker.check(poses[k], vel[k])
    return {k: int(v) for k, v in checker.counts().items()}


def testbed_runlog(run: TestbedRun) -> RunLog:
    """The :class:`RunLog` of a testbed run, as a harness run of its config would write it."""
    meta = run.meta
    config = meta.get("config")
    summary = meta.get("summary") or run.log_summary or {}
    testbed = {
        "source": str(run.source),
        "target": meta.get("target"),
        "startup_steps": int(np.count_nonzero(run.startup)),
        "startup_s": summary.get("startup_s"),
        "rps_errors": summary.get("rps_errors"),
        "experiment_wall_s": summary.get("experiment_wall_s"),
        "log_summary": run.log_summary,
    }
    run_meta = {
        "modified": False,
        "config_sha256": meta.get("config_sha256"),
        "overrides": [],
        "noise": None,
        "physics": None,
        "testbed": True,
    }
    if config is None:  # a plain script: poses and velocities only
        log = RunLog(meta.get("experiment") or "script", {}, 0, meta={"testbed": testbed})
        log.meta["run"] = run_meta
        keep = ~run.startup
        poses = run.poses()[keep]
        log.add("t", 0.033 * np.arange(poses.shape[0]), unit="s")
        log.add("x", poses, unit="m, m, rad")
        log.add("dxu", run.velocities()[keep], unit="m/s, rad/s")
        log.summary["robotarium_errors"] = _counts(run, None, None)
        log.summary["script"] = summary
        return log
    from experiments.resolve import build_sheet
    from experiments.runner import QP_STATUS, HarnessHooks, _settle_sheet

    if QP_STATUS != {v: k for k, v in _QP_NAMES.items()}:  # pragma: no cover - guards the copy
        raise ConfigError("the recorded QP status codes differ from experiments.runner.QP_STATUS")
    sheet = build_sheet(dict(config))
    hooks = HarnessHooks(config, sheet, np.random.default_rng(int(config.get("seed", 0))))
    t = run.signal("t")
    # The sheet is settled where the robots really start: after V2's start-up phase each robot
    # is only within 5 cm / 0.2 rad of its initial pose, so P(0) differs from the config's.
    settle = dict(config)
    settle["initial"] = {**config["initial"], "positions": run.signal("P")[0].tolist()}
    _settle_sheet(sheet, settle)
    names = list(meta["signals_columns"])
    arrays = {name: run.signal(name) for name in names}
    has_qp = bool(config.get("safety", {}).get("enabled")) and np.any(
        np.isfinite(arrays["qp_status"])
    )
    for k in range(len(t)):
        data = {
            name: arrays[name][k] for name in names if not name.startswith(("qp_", "timing_qp"))
        }
        for name in ("gamma", "e_s", "e_theta", "timing_cycle_s"):
            data[name] = float(data[name])
        if has_qp:
            code = int(arrays["qp_status"][k])
            status = _QP_NAMES.get(code, "fallback")
            data["qp"] = SimpleNamespace(
                status=status,
                fallback="recorded" if status == "fallback" else None,
                active=np.ones(int(arrays["qp_active"][k]), dtype=bool),
                h=np.array([arrays["qp_h_min"][k]]),
                build_time_s=float(arrays["timing_qp_build_s"][k]),
                solve_time_s=float(arrays["timing_qp_solve_s"][k]),
            )
        hooks.on_step(k, float(t[k]), data)
    solver = "cvxopt (testbed export)" if has_qp else None
    log = RunLog(
        meta.get("experiment") or config.get("id"),
        config,
        int(config.get("seed", 0)),
        solver=solver,
        meta={"testbed": testbed},
    )
    log.meta["run"] = run_meta
    hooks.into(log)
    log.summary["robotarium_errors"] = _counts(run, config, t)
    script = {
        k: summary[k]
        for k in ("gamma", "e_g", "e_s", "e_theta", "qp_infeasible", "steps")
        if k in summary
    }
    log.summary["script"] = script
    wall = summary.get("experiment_wall_s")
    if wall is not None:
        log.summary["timing_wall_s"] = float(wall)
    return log


# ---------------------------------------------------------------------------- outputs
def _fmt(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, float):
        return f"{x:.6g}" if math.isfinite(x) else str(x)
    return str(x)


def _verdict(doc: dict) -> dict | None:
    try:
        from analysis.verdict import verdict  # the runs work; absent in older trees
    except ImportError:
        return None
    try:
        return verdict(doc)
    except Exception:  # a verdict is an extra; the metrics stand without it
        return None


def _write(path: Path, text: str) -> None:
    atomic_write(path, lambda fh: fh.write(text.encode("utf-8")))


def _new_figure(w: float, h: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _paths_figure(log: RunLog, out: Path) -> list[Path]:
    from matplotlib.patches import Rectangle

    from analysis import figures

    x = log["x"]
    fig = _new_figure(6.4, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    for i in range(x.shape[2]):
        ax.plot(x[:, 0, i], x[:, 1, i], lw=1)
        ax.plot(x[0, 0, i], x[0, 1, i], "o", ms=3, color="k")
    ax.add_patch(Rectangle((-1.6, -1.0), 3.2, 2.0, fill=False, lw=1.5))
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{log.experiment}: robot paths on the testbed (start: dots)")
    return figures.save(fig, out, "paths")


def analyze(
    directory: str | Path,
    out: str | Path | None = None,
    *,
    compare: str | Path | None = None,
    figures: bool = True,
) -> dict[str, Any]:
    """Write run log, ``metrics.json``, figures and ``report.md`` of a testbed run to ``out``.

    Returns the metrics document (with ``"compare"`` when ``compare`` is given).
    """
    from analysis.metrics import metrics_document

    run = load_testbed_run(directory)
    log = testbed_runlog(run)
    out = Path(out) if out is not None else Path(directory) / "analysis"
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").unlink(missing_ok=True)
    log.save(out)
    experiment = bool(log.config)
    if experiment:
        doc = metrics_document(log)
    else:
        errors = log.summary["robotarium_errors"]
        doc = {
            "experiment": log.experiment,
            "seed": None,
            "solver": None,
            "config": {},
            "metrics": {
                "collisions": errors.get("collision"),
                "boundary_violations": errors.get("boundary"),
                "actuator_violations": errors.get("actuator"),
                "min_robot_distance_m": _min_distance(log["x"]),
                "experiment_steps": int(log["x"].shape[0]),
            },
            "timing": {},
        }
    doc.update({k: v for k, v in log.meta["run"].items()})
    verdict = _verdict(doc)
    if verdict is not None:
        doc["verdict"] = verdict
    doc["testbed"] = log.meta["testbed"]
    written = []
    if figures:
        if experiment:
            from analysis.figures import make_figures

            written += make_figures(log, out)
        else:
            written += _paths_figure(log, out)
    comparison = None
    if compare is not None:
        comparison = compare_runs(log, compare, out, figures=figures)
        doc["compare"] = comparison
    _write(out / "report.md", _report(log, doc, comparison))
    _write(out / "metrics.json", json.dumps(_json(doc), indent=1, allow_nan=False) + "\n")
    doc["written"] = [str(p) for p in written]
    return doc


def _min_distance(x: np.ndarray) -> float | None:
    n = x.shape[2]
    if n < 2 or x.shape[0] == 0:
        return None
    i, j = np.triu_indices(n, k=1)
    d = x[:, :2, i] - x[:, :2, j]
    return float(np.sqrt(np.min(np.sum(d * d, axis=1))))


def _json(value: Any) -> Any:
    from analysis.runlog import jsonable

    return jsonable(value)


def _report(log: RunLog, doc: dict, comparison: dict | None) -> str:
    tb = doc["testbed"]
    lines = [
        f"# Testbed run of {log.experiment}",
        "",
        f"Source: `{tb['source']}` (target {tb['target']}, config sha256 "
        f"`{(doc.get('config_sha256') or '–')[:16]}`).",
        f"Start-up phase: {tb['startup_steps']} steps ({_fmt(tb['startup_s'])} s); "
        f"rps's own error counters: {tb['rps_errors'] or '{}'}.",
    ]
    if "verdict" in doc:
        lines.append(f"Verdict: **{doc['verdict'].get('verdict')}**.")
    lines += ["", "| metric | value |", "|---|---:|"]
    for key, value in doc["metrics"].items():
        if value is not None:
            lines.append(f"| {key} | {_fmt(value)} |")
    if comparison is not None:
        lines += ["", comparison["table_md"]]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- compare
def compare_runs(
    log: RunLog, run_dir: str | Path, out: str | Path, *, figures: bool = True
) -> dict[str, Any]:
    """Testbed run ``log`` beside the harness run in ``run_dir``: plot and metrics table.

    Raises
    ------
    ConfigError
        If ``run_dir`` is not a complete harness run, or the runs are of different configs
        (config SHA-256 when both have one, else the experiment id).
    """
    from analysis.metrics import compute_metrics

    sim = RunLog.load(run_dir)
    if not log.config:
        raise ConfigError("--compare: a plain script's testbed run has no formation errors")
    if sim.experiment != log.experiment:
        raise ConfigError(
            f"--compare: the harness run in {run_dir} is of {sim.experiment!r}, the testbed run "
            f"of {log.experiment!r}"
        )
    from harness.export.manifest import config_sha256

    sha_sim = config_sha256(sim.config)
    sha_real = log.meta["run"].get("config_sha256")
    same_config = sha_real is None or sha_sim == sha_real
    real_m, sim_m = compute_metrics(log), compute_metrics(sim)
    rows = []
    for key, a in real_m.items():
        b = sim_m.get(key)
        diff = None
        if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
            diff = a - b
        rows.append({"metric": key, "testbed": a, "harness": b, "difference": diff})
    table = [
        f"## Testbed vs harness (`{run_dir}`)",
        "",
        "Same config: " + ("yes" if same_config else f"**no** (harness {sha_sim[:16]})") + ".",
        "",
        "| metric | testbed | harness | testbed − harness |",
        "|---|---:|---:|---:|",
    ]
    for r in rows:
        if r["testbed"] is None and r["harness"] is None:
            continue
        table.append(
            f"| {r['metric']} | {_fmt(r['testbed'])} | {_fmt(r['harness'])} | "
            f"{_fmt(r['difference'])} |"
        )
    out = Path(out)
    result = {"harness_run": str(run_dir), "same_config": same_config, "rows": rows}
    if figures:
        result["figure"] = [str(p) for p in _compare_figure(log, sim, out)]
    result["table_md"] = "\n".join(table)
    _write(out / "compare.md", result["table_md"] + "\n")
    _write(out / "compare.json", json.dumps(_json(result), indent=1, allow_nan=False) + "\n")
    return result


def _error_series(log: RunLog) -> dict[str, np.ndarray]:
    return {
        "γ [m²]": np.abs(log["gamma"]),
        "‖e_g‖ [m]": np.linalg.norm(log["e_g"], axis=1),
        "|e_s|": np.abs(log["e_s"]),
        "|e_θ| [rad]": np.abs(log["e_theta"]),
    }


def _compare_figure(real: RunLog, sim: RunLog, out: Path) -> list[Path]:
    from analysis import figures

    fig = _new_figure(7.0, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    colors = ("C0", "C1", "C2", "C3")
    for (label, a), (_, b), c in zip(
        _error_series(real).items(), _error_series(sim).items(), colors
    ):
        ax.semilogy(real["t"], np.maximum(a, 1e-16), color=c, lw=1.6, label=f"{label} testbed")
        ax.semilogy(
            sim["t"], np.maximum(b, 1e-16), color=c, lw=1.0, ls="--", label=f"{label} harness"
        )
    ax.set_xlabel("t [s]")
    ax.set_ylabel("error magnitude")
    ax.set_title(f"{real.experiment}: formation errors, testbed (solid) vs harness (dashed)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    return figures.save(fig, out, "compare_errors")


# ---------------------------------------------------------------------------- CLI
def cmd_analyze(args: argparse.Namespace) -> int:
    """``harness analyze DIR [--out OUT] [--compare RUN_DIR] [--no-figures]``."""
    doc = analyze(
        args.dir,
        args.out,
        compare=getattr(args, "compare", None),
        figures=not getattr(args, "no_figures", False),
    )
    out = Path(args.out) if args.out else Path(args.dir) / "analysis"
    print(f"{doc['experiment']} on the testbed ({doc['testbed']['target']}):")
    for key, value in doc["metrics"].items():
        if value is not None:
            print(f"  {key:<26} {_fmt(value)}")
    if "compare" in doc:
        print(doc["compare"]["table_md"])
    print(f"wrote {out}/run.npz, run.json, metrics.json, report.md and figures")
    return 0
