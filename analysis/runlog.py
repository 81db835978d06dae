"""The run log: named signals of one experiment run, saved atomically as ``run.npz`` + ``run.json``.

Signals are numpy arrays whose first axis is time; each names its time base (another signal,
``"t"`` by default, or ``None`` for static data such as the sheet mesh). ``run.json`` holds the full
config, the seed, the solver, package versions, signal metadata (time base, unit, shape), the
events and the summary. ``save`` writes both files to temporaries in the same folder and
``os.replace``-s them, the JSON last, so a half-written run never looks complete: ``load``
requires ``run.json``.
"""

from __future__ import annotations

import json
import math
import platform
import zipfile
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from analysis.atomic import atomic_write
from formation.errors import ConfigError, ShapeError

__all__ = ["FORMAT_VERSION", "Recorder", "RunLog", "jsonable", "package_versions"]

FORMAT_VERSION = 1
_NPZ = "run.npz"
_JSON = "run.json"
_PACKAGES = (
    "deformable-transport-harness",
    "numpy",
    "scipy",
    "matplotlib",
    "piqp",
    "qpsolvers",
    "pymunk",
    "pyyaml",
)


def package_versions(names: Iterable[str] = _PACKAGES) -> dict[str, str]:
    """Installed versions of ``names`` (``"not installed"`` when missing) and Python's."""
    out = {"python": platform.python_version()}
    for name in names:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def jsonable(value: Any) -> Any:
    """Convert numpy scalars/arrays, tuples and non-finite floats (-> None) to plain JSON data."""
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        x = float(value)
        return x if math.isfinite(x) else None
    return value


class RunLog:
    """Named signals of one run, plus config, seed, solver, events and summary.

    Parameters
    ----------
    experiment
        Experiment id.
    config
        The full (resolved) config, JSON-able.
    seed
        The run's seed.
    solver
        Name of the QP solver used (``None`` without CBFs).
    """

    def __init__(
        self,
        experiment: str,
        config: Mapping[str, Any],
        seed: int,
        *,
        solver: str | None = None,
        meta: Mapping[str, Any] | None = None,
    ) -> None:
        self.experiment = str(experiment)
        self.config = jsonable(dict(config))
        self.seed = int(seed)
        self.solver = solver
        self.meta: dict[str, Any] = dict(meta) if meta else {}
        self.meta.setdefault("versions", package_versions())
        self.signals: dict[str, np.ndarray] = {}
        self.time_bases: dict[str, str | None] = {}
        self.units: dict[str, str] = {}
        self.events: list[dict[str, Any]] = []
        self.summary: dict[str, Any] = {}

    # ------------------------------------------------------------------ signals
    def add(self, name: str, values: Any, *, time: str | None = "t", unit: str = "") -> None:
        """Add a signal; its first axis must match the length of its time base ``time``."""
        if not isinstance(name, str) or not name.isidentifier():
            raise ConfigError(f"signal name must be an identifier, got {name!r}")
        arr = np.asarray(values)
        if arr.dtype == object:
            raise ShapeError(f"signal {name!r} must be a numeric or string array, got objects")
        if time is not None and time != name:
            if time not in self.signals:
                raise ConfigError(f"signal {name!r}: time base {time!r} is not a signal yet")
            n = len(self.signals[time])
            if arr.ndim == 0 or arr.shape[0] != n:
                raise ShapeError(
                    f"signal {name!r} must have {n} samples (time base {time!r}), "
                    f"got shape {arr.shape}"
                )
        self.signals[name] = arr
        self.time_bases[name] = time
        self.units[name] = unit

    def add_event(self, t: float, kind: str, message: str = "") -> None:
        """Record an event (infeasible QP, fallback, Robotarium error ...) at time ``t`` [s]."""
        self.events.append({"t": float(t), "kind": str(kind), "message": str(message)})

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.signals[name]
        except KeyError:
            raise KeyError(
                f"run log of {self.experiment!r} has no signal {name!r}; "
                f"it has {', '.join(sorted(self.signals))}"
            ) from None

    def __contains__(self, name: object) -> bool:
        return name in self.signals

    def names(self) -> list[str]:
        return sorted(self.signals)

    def time_of(self, name: str) -> np.ndarray | None:
        """The time samples [s] of signal ``name`` (``None`` for static data)."""
        base = self.time_bases[name]
        return None if base is None else self.signals[base]

    # ------------------------------------------------------------------ comparison
    def identical(self, other: RunLog, *, ignore: Iterable[str] = ()) -> list[str]:
        """Names of the signals (and ``"events"``/``"summary"``) that differ bit for bit.

        Signals whose name starts with ``timing_`` (wall-clock measurements) and the names in
        ``ignore`` are skipped. An empty list means the runs are identical.
        """
        skip = set(ignore)
        diff = []
        names = set(self.signals) | set(other.signals)
        for name in sorted(names):
            if name.startswith("timing_") or name in skip:
                continue
            a, b = self.signals.get(name), other.signals.get(name)
            if a is None or b is None or a.shape != b.shape or a.dtype != b.dtype:
                diff.append(name)
            elif a.tobytes() != b.tobytes():
                diff.append(name)
        if self.events != other.events:
            diff.append("events")
        strip = {k: v for k, v in self.summary.items() if not k.startswith("timing")}
        strip_o = {k: v for k, v in other.summary.items() if not k.startswith("timing")}
        if strip != strip_o:
            diff.append("summary")
        return diff

    # ------------------------------------------------------------------ save / load
    def to_json(self) -> dict[str, Any]:
        return {
            "format_version": FORMAT_VERSION,
            "experiment": self.experiment,
            "seed": self.seed,
            "solver": self.solver,
            "config": self.config,
            "meta": jsonable(self.meta),
            "signals": {
                name: {
                    "time": self.time_bases[name],
                    "unit": self.units[name],
                    "shape": list(arr.shape),
                    "dtype": arr.dtype.str,
                }
                for name, arr in sorted(self.signals.items())
            },
            "events": jsonable(self.events),
            "summary": jsonable(self.summary),
        }

    def save(self, directory: str | Path) -> Path:
        """Write ``run.npz`` then ``run.json`` atomically into ``directory`` (created if needed)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        # A stale run.json beside a new run.npz would make a half-written run look complete.
        (directory / _JSON).unlink(missing_ok=True)
        atomic_write(directory / _NPZ, lambda fh: np.savez(fh, **self.signals))
        text = json.dumps(self.to_json(), indent=1, allow_nan=False, sort_keys=False)
        atomic_write(directory / _JSON, lambda fh: fh.write(text.encode("utf-8")))
        return directory

    @classmethod
    def load(cls, directory: str | Path) -> RunLog:
        """Load a run saved by :meth:`save`.

        Raises
        ------
        ConfigError
            If ``run.json`` or ``run.npz`` is missing (an incomplete run) or unreadable.
        """
        directory = Path(directory)
        jpath, npath = directory / _JSON, directory / _NPZ
        if not jpath.is_file():
            raise ConfigError(f"{directory}: no {_JSON}: not a complete run log")
        try:
            info = json.loads(jpath.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"{jpath}: unreadable run log ({exc})") from None
        if info.get("format_version") != FORMAT_VERSION:
            raise ConfigError(
                f"{jpath}: format_version {info.get('format_version')!r}, expected {FORMAT_VERSION}"
            )
        if not npath.is_file():
            raise ConfigError(f"{directory}: {_JSON} present but {_NPZ} missing")
        log = cls(
            info["experiment"],
            info["config"],
            info["seed"],
            solver=info.get("solver"),
            meta=info.get("meta"),
        )
        try:
            with np.load(npath, allow_pickle=False) as data:
                arrays = {name: data[name] for name in data.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ConfigError(f"{npath}: unreadable run log ({exc})") from None
        for name, spec in info["signals"].items():
            if name not in arrays:
                raise ConfigError(f"{npath}: signal {name!r} listed in {_JSON} is missing")
            log.signals[name] = arrays[name]
            log.time_bases[name] = spec["time"]
            log.units[name] = spec.get("unit", "")
        log.events = list(info.get("events", []))
        log.summary = dict(info.get("summary", {}))
        return log


_F64 = np.dtype(float)


class Recorder:
    """Collects per-step samples (dicts of arrays) into preallocated columns, one per key, and
    hands them to a :class:`RunLog` as signals.

    ``append(t, data)`` copies each value into row ``len(self)`` of its column (allocated at the
    first sample from its shape and dtype, grown by doubling; ``capacity`` presizes it when the
    number of samples is known). ``into(log, time=name)`` adds each column as one signal with
    time base ``time`` (the recorder's own times are written as that signal).

    Parameters
    ----------
    capacity
        Expected number of samples (a hint: more samples grow the columns).
    """

    def __init__(self, capacity: int = 64) -> None:
        self._cap = max(1, int(capacity))
        self._n = 0
        self._t = np.empty(self._cap)
        self._keys: dict[str, None] = {}  # the sample's keys, in first-sample order
        self._cols: dict[str, np.ndarray] = {}

    def __len__(self) -> int:
        return self._n

    @property
    def t(self) -> np.ndarray:
        """The sample times [s] recorded so far (a copy)."""
        return self._t[: self._n].copy()

    def _grow(self) -> None:
        cap = 2 * self._cap
        self._t = np.concatenate([self._t, np.empty(cap - self._cap)])
        for key, col in self._cols.items():
            new = np.empty((cap, *col.shape[1:]), dtype=col.dtype)
            new[: self._n] = col[: self._n]
            self._cols[key] = new
        self._cap = cap

    def append(self, t: float, data: Mapping[str, Any]) -> None:
        """Store a copy of ``data``'s values as the sample at time ``t`` [s].

        All or nothing: a sample with a missing or extra key, or a value whose shape differs
        from the key's earlier samples, raises :class:`ShapeError` before the sample counts, so
        the columns always have one length (a run that fails mid-step keeps a consistent
        partial log). A value of a wider dtype than the earlier ones widens its column (as
        stacking them would).
        """
        n = self._n
        if n == 0:
            self._keys = dict.fromkeys(data)
            self._cols = {}
            for key, value in data.items():
                v = np.asarray(value)
                self._cols[key] = np.empty((self._cap, *v.shape), dtype=v.dtype)
        elif data.keys() != self._keys.keys():
            missing = sorted(set(self._keys) - set(data))
            extra = sorted(set(data) - set(self._keys))
            if extra:
                raise ShapeError(f"recorder: signal {extra[0]!r} missing at some earlier sample")
            raise ShapeError(f"recorder: signal {missing[0]!r} missing at t = {t}")
        if n == self._cap:
            self._grow()
        cols = self._cols
        for key, value in data.items():
            col = cols[key]
            kind = type(value)
            if kind is float and col.dtype is _F64 and col.ndim == 1:
                col[n] = value  # a Python float into a float64 scalar column: exact
                continue
            if kind is np.ndarray and value.dtype is col.dtype and value.shape == col.shape[1:]:
                col[n] = value  # the array of the column's dtype and sample shape
                continue
            v = np.asarray(value)
            if v.shape != col.shape[1:]:
                raise ShapeError(
                    f"recorder: signal {key!r} has shape {v.shape} at t = {t}, "
                    f"its earlier samples {col.shape[1:]}"
                )
            if v.dtype != col.dtype and not np.can_cast(v.dtype, col.dtype):
                col = cols[key] = col.astype(np.result_type(col.dtype, v.dtype))
            col[n] = v  # row n is beyond the length until the whole sample is in
        self._t[n] = float(t)
        self._n = n + 1

    def into(self, log: RunLog, time: str = "t", units: Mapping[str, str] | None = None) -> None:
        """Add the recorded times as signal ``time`` and each column as a signal on it."""
        units = units or {}
        n = self._n
        log.add(time, self._t[:n].copy(), time=time, unit="s")
        for key, col in self._cols.items():
            log.add(key, col[:n].copy(), time=time, unit=units.get(key, ""))
