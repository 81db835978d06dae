"""Parameter sweeps and Monte-Carlo studies: ``harness sweep`` and :func:`run_sweep`.

A sweep is one experiment (a registered id or a YAML config) run over a set of override points
and seeds. The points are the Cartesian product of three groups, each of which may be empty:

- ``grid``: ``{key: [v1, v2, ...]}``, the Cartesian product of the keys' values;
- ``zip``: ``{key: [v1, v2, ...]}``, all lists of one length, varied together;
- ``random``: ``{key: "uniform(a, b)" | "loguniform(a, b)" | "randint(a, b)" | "choice(v, ...)"}``,
  ``count`` draws from a Generator seeded by the spec (``random_seed``), never by a worker.

Every point runs once per seed of ``seeds``. A run is a normal run folder
``SWEEP/runs/<run-key>/`` (``<config sha256[:12]>-seed<k>``, the hash of the resolved config
without its seed), installed atomically: a folder there is always a complete run. The sweep then
writes ``results.csv`` (always), ``results.parquet`` (with pyarrow), ``summary.md``, ``sweep.json``
and the plots (PNG + PDF) from the rows.

Backends: a local process pool (default, every core, nothing to start); an existing Dask
distributed cluster (``scheduler="tcp://HOST:PORT"``); or a ``distributed.LocalCluster`` started
for the sweep (``dask_local=N`` workers). A worker runs into a private temporary folder and
returns the folder's files; the client installs them, so workers need no shared file system.
The rows depend only on the spec: the same spec gives the same table (timings aside) on every
backend and worker count.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import itertools
import json
import math
import os
import re
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from analysis.atomic import write_text
from formation.errors import ConfigError, HarnessError

__all__ = [
    "SWEEP_DIR",
    "SweepResult",
    "SweepSpec",
    "expand",
    "load_sweep",
    "parse_random",
    "parse_seeds",
    "parse_values",
    "run_sweep",
]

#: The shipped sweep files (``harness sweep NAME`` finds ``experiments/sweeps/NAME.yaml``).
SWEEP_DIR = Path(__file__).resolve().parent / "sweeps"

#: Metrics copied from each run's metrics.json into its row, in this order.
ROW_METRICS = (
    "gamma_final",
    "e_g_final_m",
    "e_s_final",
    "e_theta_final_rad",
    "min_robot_distance_m",
    "min_obstacle_distance_m",
    "qp_infeasible_count",
    "fallback_count",
    "relaxed_count",
    "collisions",
    "boundary_violations",
    "actuator_violations",
    "obstacle_hits",
)
#: The final errors of the box plot (absolute values; ``e_g_final_m`` is already a norm).
FINAL_ERRORS = ("gamma_final", "e_g_final_m", "e_s_final", "e_theta_final_rad")
_SPEC_KEYS = {
    "description",
    "experiment",
    "set",
    "grid",
    "zip",
    "random",
    "seeds",
    "noise",
    "physics",
    "figures",
}
_RANDOM_KEYS = {"count", "seed", "params"}
_DISTRIBUTIONS = ("uniform", "loguniform", "randint", "choice")


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep runs (see the module docstring).

    Attributes
    ----------
    target
        Registered experiment id or YAML config path.
    base
        ``KEY=VALUE`` overrides applied to every run (``--set``).
    grid, zip
        ``{key: [values]}`` (dicts keep their order: it is the table's column order).
    random
        ``{key: (distribution, args)}`` as returned by :func:`parse_random`.
    count
        Number of random draws (required, > 0, when ``random`` is given).
    random_seed
        Seed of the draws' Generator.
    seeds
        The run seeds; every point runs once per seed.
    noise, physics
        As ``harness run --noise / --physics``.
    figures
        Write each run's figures too (off: sweeps are about the table).
    name
        Used for the default output folder ``sweeps/<name>``.
    """

    target: str
    base: tuple[str, ...] = ()
    grid: Mapping[str, Sequence[Any]] = field(default_factory=dict)
    zip: Mapping[str, Sequence[Any]] = field(default_factory=dict)
    random: Mapping[str, tuple[str, tuple[Any, ...]]] = field(default_factory=dict)
    count: int = 0
    random_seed: int = 0
    seeds: tuple[int, ...] = (0,)
    noise: bool = False
    physics: bool = False
    figures: bool = False
    name: str = ""

    @property
    def varied(self) -> list[str]:
        """The varied keys, in column order (grid, zip, random)."""
        return [*self.grid, *self.zip, *self.random]

    def to_json(self) -> dict[str, Any]:
        """A JSON-able description (``sweep.json``)."""
        return {
            "target": self.target,
            "set": list(self.base),
            "grid": {k: list(v) for k, v in self.grid.items()},
            "zip": {k: list(v) for k, v in self.zip.items()},
            "random": {k: [d, list(a)] for k, (d, a) in self.random.items()},
            "count": self.count,
            "random_seed": self.random_seed,
            "seeds": list(self.seeds),
            "noise": self.noise,
            "physics": self.physics,
            "figures": self.figures,
        }


def _split_top(text: str) -> list[str]:
    """Split ``text`` on the commas outside brackets and parentheses."""
    parts, depth, cur = [], 0, []
    for ch in text:
        if ch in "[({":
            depth += 1
        elif ch in "])}":
            depth -= 1
        if ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def _scalar(where: str, text: str) -> Any:
    """A value written on the command line, read as YAML (numbers like ``1e-3`` as numbers)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: value {text!r} is not valid YAML ({exc})") from None
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def parse_values(option: str, text: str) -> tuple[str, list[Any]]:
    """``"key=v1,v2,..."`` (``--grid`` / ``--zip``) -> ``(key, [values])``.

    Raises
    ------
    ConfigError
        No ``=``, an empty key, an empty value list or an empty value (names the option).
    """
    where = f"{option} {text!r}"
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"{where}: expected KEY=V1,V2,..., e.g. {option} gains.k1g=0.01,0.02")
    key, _, values = text.partition("=")
    key = key.strip()
    if not key or any(not p for p in key.split(".")):
        raise ConfigError(f"{where}: expected a dotted key like gains.k1g, got {key!r}")
    items = _split_top(values)
    if not values.strip() or any(not v for v in items):
        raise ConfigError(f"{where}: empty value list; give at least one value")
    return key, [_scalar(where, v) for v in items]


_CALL = re.compile(r"^\s*([a-z]+)\s*\((.*)\)\s*$", re.DOTALL)


def parse_random(where: str, text: Any) -> tuple[str, tuple[Any, ...]]:
    """``"uniform(a, b)"`` and friends -> ``(distribution, args)``, checked.

    ``uniform(a, b)``: a <= x < b; ``loguniform(a, b)``: log x uniform, 0 < a < b;
    ``randint(a, b)``: integers a <= x <= b; ``choice(v1, v2, ...)``: one of the values.

    Raises
    ------
    ConfigError
        An unknown distribution, a wrong argument count or a bad range (names ``where``).
    """
    m = _CALL.match(text) if isinstance(text, str) else None
    if m is None:
        raise ConfigError(
            f"{where}: expected a distribution like uniform(0.01, 0.05), got {text!r} "
            f"(one of {', '.join(d + '(...)' for d in _DISTRIBUTIONS)})"
        )
    name, inner = m.group(1), m.group(2)
    if name not in _DISTRIBUTIONS:
        raise ConfigError(
            f"{where}: unknown distribution {name!r}; expected one of {', '.join(_DISTRIBUTIONS)}"
        )
    args = [_scalar(where, a) for a in _split_top(inner)] if inner.strip() else []
    if name == "choice":
        if not args:
            raise ConfigError(f"{where}: choice() needs at least one value")
        return name, tuple(args)
    if len(args) != 2 or not all(
        isinstance(a, (int, float)) and not isinstance(a, bool) and math.isfinite(a) for a in args
    ):
        raise ConfigError(f"{where}: {name}(a, b) needs two finite numbers, got {inner!r}")
    a, b = args
    if not a < b:
        raise ConfigError(f"{where}: {name}(a, b) needs a < b, got a = {a}, b = {b}")
    if name == "loguniform" and a <= 0:
        raise ConfigError(f"{where}: loguniform(a, b) needs 0 < a, got a = {a}")
    if name == "randint" and (a != int(a) or b != int(b)):
        raise ConfigError(f"{where}: randint(a, b) needs integers, got {inner!r}")
    return name, (a, b)


def parse_seeds(where: str, value: Any) -> tuple[int, ...]:
    """Seeds as ``"A:B"`` (A <= k < B), ``"3"``, ``"1,4,7"``, an int or a list of ints.

    Raises
    ------
    ConfigError
        An empty or reversed range, a negative seed, a repeated seed or a non-integer.
    """
    if isinstance(value, bool):
        raise ConfigError(f"{where}: expected seeds like 0:100 or [0, 1, 2], got {value!r}")
    if isinstance(value, int):
        items: list[Any] = [value]
    elif isinstance(value, str):
        text = value.strip()
        if ":" in text:
            lo, _, hi = text.partition(":")
            try:
                a, b = int(lo), int(hi)
            except ValueError:
                raise ConfigError(f"{where}: expected A:B with integers, got {value!r}") from None
            if b <= a:
                raise ConfigError(f"{where}: empty seed range {value!r} (A:B needs A < B)")
            items = list(range(a, b))
        else:
            try:
                items = [int(s) for s in text.split(",")]
            except ValueError:
                raise ConfigError(
                    f"{where}: expected seeds like 0:100 or 1,4,7, got {value!r}"
                ) from None
    elif isinstance(value, (list, tuple)):
        items = list(value)
    else:
        raise ConfigError(f"{where}: expected seeds like 0:100 or [0, 1, 2], got {value!r}")
    if not items:
        raise ConfigError(f"{where}: no seeds given")
    for s in items:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ConfigError(f"{where}: seeds must be integers >= 0, got {s!r}")
    if len(set(items)) != len(items):
        raise ConfigError(f"{where}: repeated seed in {value!r}")
    return tuple(items)


def _check_lists(where: str, group: str, raw: Any, *, same_length: bool) -> dict[str, list]:
    if not isinstance(raw, Mapping):
        raise ConfigError(f"{where}: {group} must map keys to lists of values, got {raw!r}")
    out: dict[str, list] = {}
    for key, values in raw.items():
        if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
            raise ConfigError(f"{where}: {group} key {key!r} is not a dotted config key")
        if not isinstance(values, (list, tuple)) or not values:
            raise ConfigError(
                f"{where}: {group}.{key} must be a non-empty list of values, got {values!r}"
            )
        out[key] = list(values)
    if same_length and len({len(v) for v in out.values()}) > 1:
        lengths = ", ".join(f"{k}: {len(v)}" for k, v in out.items())
        raise ConfigError(f"{where}: zip lists must have one length, got {lengths}")
    return out


def make_spec(
    target: str,
    *,
    base: Iterable[str] = (),
    grid: Mapping[str, Sequence[Any]] | None = None,
    zip: Mapping[str, Sequence[Any]] | None = None,
    random: Mapping[str, Any] | None = None,
    count: int = 0,
    random_seed: int = 0,
    seeds: Any = (0,),
    noise: bool = False,
    physics: bool = False,
    figures: bool = False,
    name: str = "",
    where: str = "sweep spec",
) -> SweepSpec:
    """A checked :class:`SweepSpec` (random distributions given as strings or parsed tuples).

    Raises
    ------
    ConfigError
        Empty lists, unequal zip lengths, a key varied twice, bad distributions or seeds, a random
        group without a positive ``count`` (or a count without a random group).
    """
    grid = _check_lists(where, "grid", grid or {}, same_length=False)
    zipped = _check_lists(where, "zip", zip or {}, same_length=True)
    rnd: dict[str, tuple[str, tuple[Any, ...]]] = {}
    if not isinstance(random or {}, Mapping):
        raise ConfigError(f"{where}: random must map keys to distributions, got {random!r}")
    for key, dist in (random or {}).items():
        rnd[key] = (
            (dist[0], tuple(dist[1]))
            if isinstance(dist, tuple)
            else parse_random(f"{where}: random.{key}", dist)
        )
    seen: set[str] = set()
    for key in [*grid, *zipped, *rnd]:
        if key in seen:
            raise ConfigError(f"{where}: {key!r} is varied twice (grid, zip and random overlap)")
        seen.add(key)
    for key in seen:
        for text in base:
            if text.partition("=")[0].strip() == key:
                raise ConfigError(f"{where}: {key!r} is both set ({text!r}) and varied")
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise ConfigError(f"{where}: random count must be an integer >= 0, got {count!r}")
    if rnd and count == 0:
        raise ConfigError(f"{where}: random parameters need a count > 0 (--count N)")
    if count and not rnd:
        raise ConfigError(f"{where}: a random count of {count} but no random parameter")
    if isinstance(random_seed, bool) or not isinstance(random_seed, int) or random_seed < 0:
        raise ConfigError(f"{where}: random seed must be an integer >= 0, got {random_seed!r}")
    for text in base:
        if not isinstance(text, str) or "=" not in text:
            raise ConfigError(f"{where}: set entries must be KEY=VALUE, got {text!r}")
    for flag, value in (("noise", noise), ("physics", physics), ("figures", figures)):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: {flag} must be true or false, got {value!r}")
    return SweepSpec(
        target=str(target),
        base=tuple(base),
        grid=grid,
        zip=zipped,
        random=rnd,
        count=count,
        random_seed=random_seed,
        seeds=parse_seeds(f"{where}: seeds", seeds),
        noise=noise,
        physics=physics,
        figures=figures,
        name=name or Path(str(target)).stem,
    )


def find_sweep_file(text: str) -> Path | None:
    """The sweep file ``text`` names (a path, or a name under :data:`SWEEP_DIR`), else None."""
    path = Path(text)
    if path.suffix in (".yaml", ".yml") and path.is_file():
        try:
            raw = yaml.safe_load(path.read_bytes().decode("utf-8"))
        except (UnicodeDecodeError, yaml.YAMLError):
            return None
        return path if isinstance(raw, dict) and "experiment" in raw else None
    shipped = SWEEP_DIR / f"{text}.yaml"
    return shipped if shipped.is_file() else None


def load_sweep(path: str | Path) -> SweepSpec:
    """Read a sweep file (YAML; see ``experiments/sweeps/`` for the format).

    Raises
    ------
    ConfigError
        Unreadable, not UTF-8, invalid YAML, an unknown key (with a hint), or a bad value.
    """
    from formation.validation import did_you_mean

    path = Path(path)
    where = str(path)
    try:
        raw = yaml.safe_load(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise ConfigError(f"{where}: cannot read sweep file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: not a UTF-8 text file") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: invalid YAML ({exc})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level")
    for key in raw:
        if key not in _SPEC_KEYS:
            raise ConfigError(
                f"{where}: unknown key {key!r}{did_you_mean(str(key), _SPEC_KEYS)}; "
                f"expected {', '.join(sorted(_SPEC_KEYS))}"
            )
    if "experiment" not in raw:
        raise ConfigError(f"{where}: missing 'experiment' (an id or a YAML config path)")
    target = str(raw["experiment"])
    if target.endswith((".yaml", ".yml")) and not Path(target).is_absolute():
        target = str((path.parent / target).resolve())
    random = raw.get("random") or {}
    if not isinstance(random, dict):
        raise ConfigError(f"{where}: random must be a mapping with count, seed and params")
    for key in random:
        if key not in _RANDOM_KEYS:
            raise ConfigError(
                f"{where}: unknown key random.{key}{did_you_mean(str(key), _RANDOM_KEYS)}; "
                f"expected {', '.join(sorted(_RANDOM_KEYS))}"
            )
    base = raw.get("set") or []
    if not isinstance(base, list):
        raise ConfigError(f"{where}: set must be a list of KEY=VALUE strings")
    return make_spec(
        target,
        base=[str(s) for s in base],
        grid=raw.get("grid") or {},
        zip=raw.get("zip") or {},
        random=random.get("params") or {},
        count=random.get("count", 0),
        random_seed=random.get("seed", 0),
        seeds=raw.get("seeds", [0]),
        noise=raw.get("noise", False),
        physics=raw.get("physics", False),
        figures=raw.get("figures", False),
        name=path.stem,
        where=where,
    )


# --------------------------------------------------------------------------- expansion


def _draw(rng: np.random.Generator, dist: str, args: tuple[Any, ...]) -> Any:
    if dist == "uniform":
        return float(rng.uniform(args[0], args[1]))
    if dist == "loguniform":
        return float(np.exp(rng.uniform(np.log(args[0]), np.log(args[1]))))
    if dist == "randint":
        return int(rng.integers(int(args[0]), int(args[1]) + 1))
    return args[int(rng.integers(len(args)))]


def points(spec: SweepSpec) -> list[dict[str, Any]]:
    """The override points: grid product x zip rows x random draws (each group >= 1 point)."""
    grid = [dict(zip(spec.grid, combo)) for combo in itertools.product(*spec.grid.values())]
    n_zip = len(next(iter(spec.zip.values()))) if spec.zip else 0
    zipped = [{k: v[i] for k, v in spec.zip.items()} for i in range(n_zip)] or [{}]
    rng = np.random.default_rng(spec.random_seed)
    drawn = [
        {k: _draw(rng, d, a) for k, (d, a) in spec.random.items()} for _ in range(spec.count)
    ] or [{}]
    return [{**g, **z, **r} for g in grid for z in zipped for r in drawn]


def _override(key: str, value: Any) -> str:
    # JSON is YAML: numbers keep their exact repr, lists and strings parse back as given.
    return f"{key}={json.dumps(value)}"


def _flags(spec: SweepSpec) -> list[str]:
    out = []
    if spec.physics:
        out.append("robotarium.physics=true")
    if spec.noise:
        out.append("robotarium.noise=true")
    return out


def config_hash(data: Mapping[str, Any]) -> str:
    """SHA-256 of a resolved config's canonical JSON, without its ``seed``."""
    body = {k: v for k, v in data.items() if k != "seed"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def expand(spec: SweepSpec) -> list[dict[str, Any]]:
    """The sweep's tasks, in table order, every config loaded and checked before any run.

    Each task: ``index``, ``key`` (run key), ``params`` (the varied values), ``seed``,
    ``overrides`` (all ``KEY=VALUE`` strings), ``target`` (the config path) and ``figures``.

    Raises
    ------
    ConfigError
        A config that does not load with a point's overrides (unknown key, bad value), naming
        the point; two points that resolve to the same config.
    """
    from experiments.config import load_config
    from experiments.registry import resolve_target

    path = resolve_target(spec.target)
    tasks = []
    seen: dict[str, dict[str, Any]] = {}
    for point in points(spec):
        overrides = [*spec.base, *(_override(k, v) for k, v in point.items()), *_flags(spec)]
        try:
            cfg = load_config(path, overrides)
        except HarnessError as exc:  # ConfigError, UnknownOptionError, ... : same class, named
            shown = ", ".join(f"{k}={v!r}" for k, v in point.items()) or "(no varied key)"
            raise type(exc)(f"sweep point {shown}: {exc}") from None
        digest = config_hash(cfg.data)
        if digest in seen and point:
            raise ConfigError(
                f"sweep points {seen[digest]} and {point} give the same config: "
                "a value that does not change the config is varied"
            )
        seen[digest] = point
        for seed in spec.seeds:
            tasks.append(
                {
                    "key": f"{digest[:12]}-seed{seed}",
                    "params": dict(point),
                    "seed": int(seed),
                    "overrides": overrides,
                    "target": str(path),
                    "figures": spec.figures,
                }
            )
    for i, task in enumerate(tasks):
        task["index"] = i
    return tasks


# --------------------------------------------------------------------------- one run


def _row(task: Mapping[str, Any], doc: Mapping[str, Any] | None, **extra: Any) -> dict[str, Any]:
    """The table row of ``task`` from its metrics document (None: the run produced none)."""
    row: dict[str, Any] = {"key": task["key"], **task["params"], "seed": task["seed"]}
    metrics = (doc or {}).get("metrics", {})
    verdict = (doc or {}).get("verdict") or {}
    row["verdict"] = verdict.get("verdict", "failed") if doc else "failed"
    for name in ROW_METRICS:
        row[name] = metrics.get(name)
    row["wall_s"] = (doc or {}).get("timing", {}).get("wall_s")
    failure = (doc or {}).get("failure") or {}
    if row["verdict"] != "failed":
        row["error"] = ""
    elif failure:
        where = f" at step {failure['step']}" if failure.get("step") is not None else ""
        row["error"] = f"{failure.get('type')}: {failure.get('message')}{where}"
    else:
        row["error"] = "; ".join(verdict.get("reasons", []))
    row.update(extra)
    return row


def execute_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """Run one task in a private temporary folder; return its row and the folder's files.

    Picklable and self-contained: this is what a pool process or a Dask worker runs. A run that
    fails (raises mid-run, or is refused before it starts) still returns a row (verdict
    ``failed``, with the error) and whatever files it wrote (a failed run keeps its partial log).
    """
    from experiments.runfolder import run_to_folder

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="harness-sweep-") as tmp:
        out = Path(tmp) / "run"
        error = ""
        captured = io.StringIO()
        try:
            with contextlib.redirect_stdout(captured):
                doc = run_to_folder(
                    task["target"],
                    out,
                    seed=task["seed"],
                    overrides=task["overrides"],
                    figures=task["figures"],
                )
        except Exception as exc:  # the sweep goes on: the row says what happened
            doc = None
            error = f"{type(exc).__name__}: {exc}"
        files = {}
        if captured.getvalue():  # what the script printed (the Robotarium's report among it)
            files["stdout.txt"] = captured.getvalue().encode("utf-8")
        if out.is_dir():
            for f in sorted(out.iterdir()):
                if f.is_file():
                    files[f.name] = f.read_bytes()
    row = _row(task, doc)
    if error:
        row["error"] = error
    row["wall_s"] = row["wall_s"] if row["wall_s"] is not None else time.perf_counter() - t0
    return {"row": row, "files": files}


def _install(files: Mapping[str, bytes], target: Path) -> None:
    """Put a run's files at ``target`` whole (the run-folder mechanism: stage, one rename)."""
    from analysis.atomic import write_bytes
    from experiments.runfolder import RunFolder

    with RunFolder(target, overwrite=True, what="sweep run") as folder:
        for name, data in files.items():
            write_bytes(folder.path / name, data)


def _complete_row(task: Mapping[str, Any], folder: Path) -> dict[str, Any] | None:
    """The row of a run already in ``folder`` if it completed (resume), else None."""
    path = folder / "metrics.json"
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    row = _row(task, doc)
    return None if row["verdict"] == "failed" else row


# --------------------------------------------------------------------------- backends


def _warm() -> None:
    """Import what a run needs (a worker's start-up, not part of any run's time)."""
    import analysis.metrics  # noqa: F401
    import experiments.runner
    import experiments.scripts.double_integrator_uncoupling
    import experiments.scripts.robotarium_transport  # noqa: F401
    import harness.robotarium  # noqa: F401


class _Local:
    """A process pool (``workers`` processes; 1: this process)."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self.pool = None

    def run(self, tasks, on_done: Callable[[Mapping, dict], None]) -> None:
        if self.workers == 1:
            for task in tasks:
                on_done(task, execute_task(task))
            return
        from concurrent.futures import ProcessPoolExecutor, as_completed

        self.pool = ProcessPoolExecutor(max_workers=self.workers, initializer=_warm)
        try:
            futures = {self.pool.submit(execute_task, t): t for t in tasks}
            for fut in as_completed(futures):
                on_done(futures[fut], fut.result())
        finally:
            self.pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        pass


class _Dask:
    """A Dask distributed client: an existing scheduler, or a LocalCluster started here."""

    def __init__(
        self,
        scheduler: str | None,
        local_workers: int | None,
        *,
        client: Any = None,
        as_completed: Any = None,
    ) -> None:
        self.cluster = None
        self._as_completed = as_completed
        if client is not None:
            self.client = client
        else:
            try:
                import dask
                from distributed import Client, LocalCluster
            except ImportError:
                raise ConfigError(
                    "the Dask backends need dask[distributed]: pip install -e '.[dask]'"
                ) from None
            if scheduler is not None:
                try:
                    self.client = Client(scheduler, timeout="10s")
                except OSError as exc:
                    raise ConfigError(
                        f"--scheduler {scheduler}: no Dask scheduler answers there ({exc})"
                    ) from None
            else:
                # the scheduler does not re-run a task whose worker died: the client retries
                # it once itself (see run), so "retried once, then failed" holds exactly
                with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
                    self.cluster = LocalCluster(
                        n_workers=local_workers,
                        threads_per_worker=1,
                        processes=True,
                        dashboard_address=None,
                    )
                self.client = Client(self.cluster)
        self.workers = max(1, len(self.client.scheduler_info().get("workers", {})))
        if client is None:
            self.client.run(_warm)

    def run(self, tasks, on_done) -> None:
        as_completed = self._as_completed
        if as_completed is None:
            from distributed import as_completed

        def submit(task, attempt):
            fut = self.client.submit(
                execute_task, task, key=f"sweep-{task['key']}-{attempt}", pure=False
            )
            owner[fut.key] = (task, attempt)
            return fut

        owner: dict[str, tuple[Mapping, int]] = {}
        pending = as_completed([submit(t, 0) for t in tasks])
        for fut in pending:
            task, attempt = owner.pop(fut.key)
            try:
                result = fut.result()
            except Exception as exc:  # a lost worker (KilledWorker) or a transport error
                if attempt == 0:
                    pending.add(submit(task, 1))
                    continue
                row = _row(task, None)
                row["error"] = f"worker lost twice: {type(exc).__name__}: {exc}"
                result = {"row": row, "files": {}}
            on_done(task, result)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


# --------------------------------------------------------------------------- the sweep


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the rows (table order), counts and the output folder."""

    out: Path
    rows: list[dict[str, Any]]
    executed: int
    skipped: int
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def failed(self) -> int:
        return sum(1 for r in self.rows if r["verdict"] == "failed")


def run_sweep(
    spec: SweepSpec | str | Path,
    out: str | Path | None = None,
    *,
    jobs: int | None = None,
    scheduler: str | None = None,
    dask_local: int | None = None,
    progress: bool | None = None,
    say: Callable[[str], None] | None = None,
) -> SweepResult:
    """Run a sweep (see the module docstring) and write its tables and plots into ``out``.

    Parameters
    ----------
    spec
        A :class:`SweepSpec`, or a sweep file path / shipped sweep name.
    out
        Output folder (default ``sweeps/<spec name>``). Runs already complete there are
        skipped by key; failed or incomplete ones run again.
    jobs
        Local pool size (default: every core). Ignored with a Dask backend.
    scheduler
        ``tcp://HOST:PORT`` of an existing Dask scheduler.
    dask_local
        Start a ``distributed.LocalCluster`` with this many worker processes.
    progress
        Show a progress bar (default: when stderr is a terminal).

    Raises
    ------
    ConfigError
        A bad spec (before any run starts), or conflicting backend options.
    KeyboardInterrupt
        After Ctrl-C, once the completed runs' table has been written.
    """
    if not isinstance(spec, SweepSpec):
        path = find_sweep_file(str(spec))
        if path is None:
            raise ConfigError(f"sweep spec {str(spec)!r}: no such sweep file")
        spec = load_sweep(path)
    if scheduler is not None and dask_local is not None:
        raise ConfigError("--scheduler and --dask-local exclude each other; give one")
    if scheduler is not None and not re.match(r"^(tcp|tls|inproc|ucx)://\S+$", str(scheduler)):
        raise ConfigError(f"--scheduler {scheduler!r}: expected an address like tcp://HOST:PORT")
    for name, value in (("--jobs", jobs), ("--dask-local", dask_local)):
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or value < 1
        ):
            raise ConfigError(f"{name} must be a positive integer, got {value!r}")
    tasks = expand(spec)  # every config checked before anything runs
    out = Path(out) if out is not None else Path("sweeps") / spec.name
    say = say or (lambda msg: print(msg, file=sys.stderr, flush=True))
    runs = out / "runs"
    runs.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()

    from experiments.runfolder import locked

    with locked(out, what="sweep --out"):
        rows: dict[int, dict[str, Any]] = {}
        todo = []
        for task in tasks:
            row = _complete_row(task, runs / task["key"])
            if row is None:
                todo.append(task)
            else:
                rows[task["index"]] = row
        skipped = len(rows)
        if scheduler is not None or dask_local is not None:
            backend: Any = _Dask(scheduler, dask_local)
        else:
            backend = _Local(min(jobs or os.cpu_count() or 1, max(1, len(todo))))
        say(
            f"sweep {spec.name}: {len(tasks)} run(s), {skipped} already complete, "
            f"{len(todo)} to run on {type(backend).__name__.strip('_').lower()} "
            f"({backend.workers} worker(s)) -> {out}"
        )
        bar = _bar(len(todo), progress)
        n_failed = 0

        def on_done(task: Mapping[str, Any], result: dict[str, Any]) -> None:
            nonlocal n_failed
            from experiments.runfolder import _signals_held

            # a Ctrl-C between publishing the run folder and recording its row would leave a
            # folder the table does not list: the signal waits until both are done
            with _signals_held():
                if result["files"]:
                    _install(result["files"], runs / task["key"])
                rows[task["index"]] = result["row"]
            n_failed += result["row"]["verdict"] == "failed"
            bar.set_postfix(failed=n_failed, refresh=False)
            bar.update(1)

        interrupted = False
        try:
            backend.run(todo, on_done)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
            backend.close()
        ordered = [rows[i] for i in sorted(rows)]
        result = SweepResult(
            out=out,
            rows=ordered,
            executed=len(rows) - skipped,
            skipped=skipped,
            interrupted=interrupted,
            wall_s=time.perf_counter() - t0,
        )
        write_outputs(spec, result)
    if interrupted:
        say(f"interrupted: {len(ordered)} of {len(tasks)} run(s) complete, table written")
        raise KeyboardInterrupt
    return result


def _bar(total: int, progress: bool | None):
    from harness.progress import progress_bar

    return progress_bar(total, "sweep", unit="run", quiet=progress is False, force=bool(progress))


def _columns(spec: SweepSpec) -> list[str]:
    return ["key", *spec.varied, "seed", "verdict", *ROW_METRICS, "wall_s", "error"]


def _csv_value(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, dict)):
        return json.dumps(value)
    return value


def write_outputs(spec: SweepSpec, result: SweepResult) -> None:
    """``results.csv`` (+ ``results.parquet`` with pyarrow), ``summary.md``, ``sweep.json``, plots.

    Every file is written atomically; ``sweep.json`` last.
    """
    out = result.out
    cols = _columns(spec)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for row in result.rows:
        writer.writerow([_csv_value(row.get(c)) for c in cols])
    write_text(out / "results.csv", buf.getvalue())
    parquet = _write_parquet(out / "results.parquet", cols, result.rows)
    write_text(out / "summary.md", summary_markdown(spec, result))
    from analysis.sweep_figures import sweep_figures

    figures = sweep_figures(spec, result.rows, out, d_min=_d_min(spec))
    doc = {
        "spec": spec.to_json(),
        "runs": len(result.rows),
        "executed": result.executed,
        "skipped": result.skipped,
        "failed": result.failed,
        "interrupted": result.interrupted,
        "wall_s": result.wall_s,
        "files": ["results.csv", *(["results.parquet"] if parquet else []), "summary.md", *figures],
    }
    write_text(out / "sweep.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")


def _write_parquet(path: Path, cols: list[str], rows: list[dict[str, Any]]) -> bool:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    from analysis.atomic import atomic_write

    data = {}
    for c in cols:
        values = [r.get(c) for r in rows]
        if any(isinstance(v, (list, dict)) for v in values):
            values = [None if v is None else json.dumps(v) for v in values]
        data[c] = values
    table = pa.table(data)
    atomic_write(path, lambda fh: pq.write_table(table, fh))
    return True


def _d_min(spec: SweepSpec) -> float | None:
    """The robot-robot D_min of the sweep's base config (for the histogram line)."""
    from experiments.config import load_config
    from experiments.registry import resolve_target

    if "safety.options.d_min" in spec.varied:
        return None
    cfg = load_config(resolve_target(spec.target), spec.base).data
    safety = cfg.get("safety", {})
    if not safety.get("enabled"):
        return None
    d = (safety.get("options") or {}).get("d_min")
    return float(d) if d is not None else None


def _fmt(x: Any) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def summary_markdown(spec: SweepSpec, result: SweepResult) -> str:
    """Success rates per varied value, and median / p5 / p95 of every metric."""
    rows = result.rows
    ok = [r for r in rows if r["verdict"] != "failed"]
    lines = [
        f"# Sweep `{spec.name}`",
        "",
        f"Experiment `{spec.target}`; {len(rows)} run(s) over {len(spec.seeds)} seed(s)"
        f"{' with noise' if spec.noise else ''}{' with physics' if spec.physics else ''}; "
        f"{len(ok)} succeeded, {len(rows) - len(ok)} failed"
        f"{' (interrupted: incomplete)' if result.interrupted else ''}.",
        "",
        "A run succeeds unless its verdict is `failed` (collisions, boundary violations, a hard "
        "barrier violated, divergence or an error).",
        "",
    ]
    verdicts: dict[str, int] = {}
    for r in rows:
        verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
    lines += ["| verdict | runs |", "|---|---:|"]
    lines += [f"| {v} | {n} |" for v, n in sorted(verdicts.items())]
    lines.append("")
    for key in spec.varied:
        lines += [
            f"## Success rate by `{key}`",
            "",
            f"| {key} | runs | success |",
            "|---|---:|---:|",
        ]
        for value, group in _groups(rows, key):
            n_ok = sum(1 for r in group if r["verdict"] != "failed")
            lines.append(f"| {_fmt(value)} | {len(group)} | {n_ok / len(group):.0%} |")
        lines.append("")
    lines += [
        "## Metrics over all runs",
        "",
        "| metric | median | p5 | p95 |",
        "|---|---:|---:|---:|",
    ]
    for name in (*ROW_METRICS, "wall_s"):
        vals = np.array(
            [r[name] for r in rows if isinstance(r.get(name), (int, float))], dtype=float
        )
        vals = vals[np.isfinite(vals)]
        if vals.size:
            p5, med, p95 = np.percentile(vals, [5, 50, 95])
            lines.append(f"| {name} | {_fmt(med)} | {_fmt(p5)} | {_fmt(p95)} |")
    lines.append("")
    return "\n".join(lines)


def _groups(rows: Sequence[Mapping[str, Any]], key: str) -> list[tuple[Any, list]]:
    """Rows grouped by their value of ``key``, in sorted value order where values sort."""
    groups: dict[str, tuple[Any, list]] = {}
    for r in rows:
        value = r.get(key)
        groups.setdefault(json.dumps(value, sort_keys=True), (value, []))[1].append(r)
    items = list(groups.values())
    try:
        items.sort(key=lambda it: it[0])
    except TypeError:
        pass
    return items


def with_cli(spec: SweepSpec | None, target: str | None, **cli: Any) -> SweepSpec:
    """A spec from ``harness sweep`` arguments, extending a sweep file's spec when given."""
    grid = dict(spec.grid) if spec else {}
    zipped = dict(spec.zip) if spec else {}
    rnd: dict[str, Any] = dict(spec.random) if spec else {}
    for text in cli.get("grid") or []:
        key, values = parse_values("--grid", text)
        grid[key] = values
    for text in cli.get("zip") or []:
        key, values = parse_values("--zip", text)
        zipped[key] = values
    for text in cli.get("random") or []:
        if "=" not in text:
            raise ConfigError(f"--random {text!r}: expected KEY=uniform(a,b)")
        key, _, dist = text.partition("=")
        rnd[key.strip()] = parse_random(f"--random {text!r}", dist)
    base = [*(spec.base if spec else ()), *(cli.get("set") or [])]
    count = cli.get("count")
    seeds = cli.get("seeds")
    new = make_spec(
        spec.target if spec else str(target),
        base=base,
        grid=grid,
        zip=zipped,
        random=rnd,
        count=(spec.count if spec else 0) if count is None else count,
        random_seed=(spec.random_seed if spec else 0)
        if cli.get("random_seed") is None
        else cli["random_seed"],
        seeds=(spec.seeds if spec else (0,)) if seeds is None else seeds,
        noise=bool(cli.get("noise")) or (spec.noise if spec else False),
        physics=bool(cli.get("physics")) or (spec.physics if spec else False),
        figures=bool(cli.get("figures")) or (spec.figures if spec else False),
        name=spec.name if spec else "",
        where="harness sweep",
    )
    return replace(new, name=new.name or Path(str(target)).stem)


def cmd_sweep(args) -> int:
    """``harness sweep SPEC``: run the sweep, print where the tables are; 1 if a run failed."""
    path = find_sweep_file(args.spec)
    if (
        path is None
        and str(args.spec).endswith((".yaml", ".yml"))
        and not Path(args.spec).is_file()
    ):
        raise ConfigError(f"harness sweep {args.spec}: no such file")
    base = load_sweep(path) if path is not None else None
    spec = with_cli(
        base,
        None if base else args.spec,
        grid=args.grid,
        zip=args.zip,
        random=args.random,
        set=args.set,
        count=args.count,
        random_seed=args.random_seed,
        seeds=args.seeds,
        noise=args.noise,
        physics=args.physics,
        figures=args.figures,
    )
    if base is None and not spec.varied and len(spec.seeds) == 1:
        raise ConfigError(
            f"harness sweep {args.spec}: nothing varies; give --grid, --zip, --random or --seeds"
        )
    result = run_sweep(
        spec,
        args.out,
        jobs=args.jobs,
        scheduler=args.scheduler,
        dask_local=args.dask_local,
        progress=False if args.quiet else None,
    )
    print(
        f"sweep {spec.name}: {len(result.rows)} run(s): {result.executed} run, "
        f"{result.skipped} already complete, {result.failed} failed, in {result.wall_s:.1f} s"
    )
    print(f"wrote {result.out / 'results.csv'}, summary.md and plots")
    return 1 if result.failed else 0
