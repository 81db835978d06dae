"""Typed, validated experiment configs read from YAML (``yaml.safe_load``).

A config file is a mapping with the sections of :data:`SCHEMAS` (common keys plus the keys of its
``kind``). Every key is checked for type and range, unknown keys are rejected with a "did you mean"
hint, defaults are filled in, and every error names the file and the dotted key. ``--set a.b=v``
overrides are applied to the raw mapping before validation; their values are parsed as YAML
scalars (``--set coupled=true`` gives a bool, ``--set target.g_d=[0,0]`` a list).

The validated config is a plain JSON-able ``dict`` (see :class:`ExperimentConfig`), which is what
experiment scripts receive (after :func:`experiments.resolve.resolve_config`).
"""

from __future__ import annotations

import copy
import itertools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from formation.errors import ConfigError, UnknownOptionError
from formation.validation import did_you_mean

__all__ = [
    "KINDS",
    "SCHEMAS",
    "ExperimentConfig",
    "apply_overrides",
    "load_config",
    "parse_override",
    "validate_config",
]

KINDS = ("double_integrator", "robotarium")
_REQUIRED = object()


@dataclass(frozen=True)
class _Field:
    """One config key: its type, range, choices, default and documentation."""

    kind: str  # float | int | bool | str | choice | vec | matrix | points | mapping | items
    default: Any = _REQUIRED
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()
    length: int | None = None  # vec length / matrix columns
    rows: int | None = None  # matrix rows
    nullable: bool = False
    items: Mapping[str, Any] | None = None  # schema of each element of an ``items`` list
    doc: str = ""


def _f(kind: str, **kw: Any) -> _Field:
    return _Field(kind, **kw)


_NONNEG = {"low": 0.0}
_POS = {"low": 0.0, "low_open": True}

# the ranges of formation.Gains: every gain positive, alphaG >= 0 (U_G may be switched off)
_GAINS = {
    name: _f("float", **(_NONNEG if name == "alphaG" else _POS), doc=doc)
    for name, doc in (
        ("k1H", "stiffness of U_H (eq. 9) [1/s^2]"),
        ("k2H", "damping of U_H (eq. 9) [1/s]"),
        ("k1G", "stiffness of U_G (eq. 10) [1/s^2]"),
        ("k2G", "damping of U_G (eq. 10) [1/s]"),
        ("alphaH", "weight of U_H in U_gamma (eq. 14)"),
        ("alphaG", "weight of U_G in U_gamma (eq. 14)"),
        ("k1s", "scale stiffness (eq. 15) [1/s^2]"),
        ("k2s", "scale damping (eq. 15) [1/s]"),
        ("k1g", "translation stiffness (eq. 16) [1/s^2]"),
        ("k2g", "translation damping (eq. 16) [1/s]"),
        ("k1theta", "rotation stiffness (eq. 17) [1/s^2]"),
        ("k2theta", "rotation damping (eq. 17) [1/s]"),
    )
}

_TARGET = {
    "shape": _f(
        "points",
        default=None,
        nullable=True,
        doc="desired shape P_d as N [x, y] points [m]; null = the sheet's rest grasp layout",
    ),
    "linear_map": _f(
        "matrix",
        rows=2,
        length=2,
        default=[[1.0, 0.0], [0.0, 1.0]],
        doc="2x2 matrix applied to the centred shape (scales/rotates the rest layout)",
    ),
    "taper": _f(
        "float",
        low=-0.9,
        high=0.9,
        default=0.0,
        doc="trapezoid taper: x *= 1 - taper * (y - y_min) / (y_max - y_min) after linear_map",
    ),
    "g_d": _f("vec", length=2, doc="desired centroid [m]"),
    "s_d": _f("float", **_POS, default=1.0, doc="desired scale"),
    "theta_d": _f("float", default=0.0, doc="desired orientation [rad]"),
}

_SHEET = {
    "model": _f("choice", choices=("mass_spring", "arap")),
    "width_m": _f("float", **_POS, doc="sheet size along x at rest [m]"),
    "height_m": _f("float", **_POS, doc="sheet size along y at rest [m]"),
    "nx": _f("int", low=2, high=200, doc="mesh nodes along x"),
    "ny": _f("int", low=2, high=200, doc="mesh nodes along y"),
    "update_every": _f(
        "int", low=1, default=1, doc="update the sheet every this many control steps"
    ),
    "log_every": _f("int", low=1, default=10, doc="log the sheet nodes every this many steps"),
    "settle_s": _f("float", low=0.0, high=100.0, default=0.0, doc="settling time before t = 0 [s]"),
    "options": _f(
        "mapping", default={}, doc="keyword options of the sheet model (validated by the model)"
    ),
}

_LOG = {
    "every": _f("int", low=1, default=1, doc="log the robot signals every this many steps"),
}

_COMMON: dict[str, Any] = {
    "id": _f("str", doc="versioned experiment id, e.g. fig1-shape-v1"),
    "description": _f("str", default="", doc="one line for `harness list`"),
    "kind": _f("choice", choices=KINDS, doc="double_integrator (Fig. 1) or robotarium"),
    "script": _f("str", default=None, nullable=True, doc="script module (default by kind)"),
    "paper_figure": _f("str", default="", doc="the paper's figure/panel this reproduces"),
    "seed": _f("int", low=0, default=0, doc="seed of the run's numpy Generator"),
    "duration_s": _f("float", **_POS, high=10000.0, doc="simulated time [s]"),
    "dt_s": _f("float", **_POS, high=1.0, doc="control step [s]"),
    "n_robots": _f("int", low=3, high=50, doc="number of robots N"),
    "coupled": _f("bool", default=False, doc="drop U_u (the coupled comparison controller)"),
    "snapshots_s": _f("vec", default=[], doc="times of the top-view snapshots [s]"),
    "gains": _GAINS,
    "target": _TARGET,
    "sheet": _SHEET,
    "log": _LOG,
}

_DI_INITIAL = {
    "scenario": _f(
        "choice",
        choices=("shape", "translation", "rotation", "scale"),
        doc="the one formation variable that differs from the target at t = 0 (method-notes E.1)",
    ),
    "delta_g": _f("vec", length=2, default=[0.0, 0.0], doc="translation scenario: g(0) - g_d [m]"),
    "theta0_rad": _f("float", default=0.0, doc="rotation scenario: theta(0) - theta_d [rad]"),
    "s0": _f("float", **_POS, default=1.0, doc="scale scenario: s(0)/s_d"),
    "deformation": _f(
        "matrix",
        rows=2,
        length=2,
        default=[[1.0, 0.0], [0.0, 1.0]],
        doc="shape scenario: affine map applied to P_db before removing its similarity part",
    ),
}

_DI: dict[str, Any] = {
    "integrator": _f(
        "choice",
        choices=("semi_implicit", "euler", "zoh"),
        default="semi_implicit",
        doc="robot integrator (robot_models.double_integrator)",
    ),
    "initial": _DI_INITIAL,
}

_OBSTACLE = {
    "name": _f("str", default="", doc="label"),
    "radius_m": _f("float", **_POS, doc="circumscribed radius [m]"),
    "times_s": _f(
        "vec", default=[0.0], doc="waypoint times [s], increasing (held before/after the ends)"
    ),
    "points": _f("points", doc="waypoint centres [m], one [x, y] per time"),
    "accel_max_mps2": _f(
        "float",
        **_NONNEG,
        default=0.0,
        doc="declared acceleration bound [m/s²], reserved by the safety filter's obstacle rows",
    ),
}

_ROBOTARIUM_INITIAL = {
    "centroid": _f("vec", length=2, doc="centroid of the controlled points at t = 0 [m]"),
    "rotation_rad": _f("float", default=0.0, doc="rotation of the rest layout at t = 0 [rad]"),
    "heading_rad": _f("float", default=0.0, doc="heading of every robot at t = 0 [rad]"),
}

_ROBOTARIUM = {
    "projection_distance_m": _f(
        "float", **_POS, high=0.2, default=0.05, doc="near-identity diffeomorphism distance l [m]"
    ),
    "angular_velocity_limit": _f(
        "float", **_POS, default=math.pi, doc="clip of omega in create_si_to_uni_mapping [rad/s]"
    ),
    "max_speed_mps": _f(
        "float", **_POS, high=0.2, default=0.19, doc="saturation of |v_si| per robot [m/s]"
    ),
    "unicycle_barrier": _f("bool", default=False, doc="Robotarium unicycle barrier certificate"),
    "physics": _f("bool", default=False, doc="pymunk contacts in the harness arena"),
    "noise": _f("bool", default=False, doc="seeded pose/actuation noise in the harness"),
}

_SAFETY = {
    "enabled": _f("bool", default=False, doc="filter U through the CBF QP (method-notes A)"),
    "d_max_ratio": _f(
        "float",
        low=1.0,
        low_open=True,
        high=5.0,
        default=None,
        nullable=True,
        doc="D_max of each contour link = ratio x its rest length (sets options.d_max, links)",
    ),
    "options": _f("mapping", default={}, doc="keyword options of formation.safety.SafetyFilter"),
}

_ROBOT: dict[str, Any] = {
    "initial": _ROBOTARIUM_INITIAL,
    "robotarium": _ROBOTARIUM,
    "safety": _SAFETY,
    "obstacles": _f("items", default=[], items=_OBSTACLE, doc="circular obstacles"),
}

SCHEMAS: dict[str, dict[str, Any]] = {
    "double_integrator": {**_COMMON, **_DI},
    "robotarium": {**_COMMON, **_ROBOT},
}


@dataclass
class ExperimentConfig:
    """A validated config: ``data`` (plain JSON-able dict), its ``source`` and overrides used."""

    data: dict[str, Any]
    source: str = "<dict>"
    overrides: list[str] = field(default_factory=list)

    @property
    def id(self) -> str:
        return self.data["id"]

    @property
    def kind(self) -> str:
        return self.data["kind"]

    def __getitem__(self, key: str) -> Any:
        return self.data[key]


# --------------------------------------------------------------------------- validation


def _err(where: str, key: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {key}: {message}")


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _number(where: str, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _err(where, key, f"expected a number, got {_describe(value)}")
    x = float(value)
    if not math.isfinite(x):
        raise _err(where, key, f"expected a finite number, got {x}")
    return x


def _check_range(where: str, key: str, x: float, spec: _Field) -> None:
    if spec.low is not None and (x < spec.low or (spec.low_open and x == spec.low)):
        op = ">" if spec.low_open else ">="
        raise _err(where, key, f"expected a value {op} {spec.low}, got {x}")
    if spec.high is not None and x > spec.high:
        raise _err(where, key, f"expected a value <= {spec.high}, got {x}")


def _vector(where: str, key: str, value: Any, length: int | None) -> list[float]:
    if not isinstance(value, (list, tuple)):
        raise _err(where, key, f"expected a list of numbers, got {_describe(value)}")
    if length is not None and len(value) != length:
        raise _err(where, key, f"expected {length} numbers, got {len(value)}")
    return [_number(where, f"{key}[{i}]", v) for i, v in enumerate(value)]


def _value(where: str, key: str, value: Any, spec: _Field) -> Any:
    if value is None:
        if spec.nullable:
            return None
        raise _err(where, key, f"expected a {spec.kind} value, got null")
    kind = spec.kind
    if kind == "float":
        x = _number(where, key, value)
        _check_range(where, key, x, spec)
        return x
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise _err(where, key, f"expected an integer, got {_describe(value)}")
        _check_range(where, key, value, spec)
        return int(value)
    if kind == "bool":
        if not isinstance(value, bool):
            raise _err(where, key, f"expected true or false, got {_describe(value)}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise _err(where, key, f"expected a string, got {_describe(value)}")
        return value
    if kind == "choice":
        if not isinstance(value, str) or value not in spec.choices:
            hint = did_you_mean(value, spec.choices) if isinstance(value, str) else ""
            raise _err(
                where,
                key,
                f"expected one of {', '.join(map(repr, spec.choices))}, "
                f"got {_describe(value)}{hint}",
            )
        return value
    if kind == "vec":
        return _vector(where, key, value, spec.length)
    if kind == "matrix":
        if not isinstance(value, (list, tuple)) or len(value) != spec.rows:
            raise _err(where, key, f"expected {spec.rows} rows, got {_describe(value)}")
        return [_vector(where, f"{key}[{i}]", row, spec.length) for i, row in enumerate(value)]
    if kind == "points":
        if not isinstance(value, (list, tuple)) or not value:
            raise _err(where, key, f"expected a list of [x, y] points, got {_describe(value)}")
        return [_vector(where, f"{key}[{i}]", p, 2) for i, p in enumerate(value)]
    if kind == "mapping":
        if not isinstance(value, Mapping):
            raise _err(where, key, f"expected a mapping, got {_describe(value)}")
        for k in value:
            if not isinstance(k, str):
                raise _err(where, key, f"keys must be strings, got {_describe(k)}")
        return copy.deepcopy(dict(value))
    if kind == "items":
        if not isinstance(value, (list, tuple)):
            raise _err(where, key, f"expected a list, got {_describe(value)}")
        return [
            _section(where, f"{key}[{i}]", item, spec.items or {}) for i, item in enumerate(value)
        ]
    raise ConfigError(f"{where}: {key}: schema has unknown field kind {kind!r}")


def _section(where: str, prefix: str, raw: Any, schema: Mapping[str, Any]) -> dict[str, Any]:
    label = prefix or "top level"
    if not isinstance(raw, Mapping):
        raise _err(where, label, f"expected a mapping, got {_describe(raw)}")
    for key in raw:
        if key not in schema:
            full = f"{prefix}.{key}" if prefix else str(key)
            raise UnknownOptionError(
                f"{where}: {full}: unknown key{did_you_mean(str(key), schema)}; "
                f"expected one of {', '.join(sorted(schema))}"
            )
    out: dict[str, Any] = {}
    for key, spec in schema.items():
        full = f"{prefix}.{key}" if prefix else key
        if isinstance(spec, Mapping):
            out[key] = _section(where, full, raw.get(key, {}), spec)
            continue
        if key not in raw:
            if spec.default is _REQUIRED:
                raise _err(where, full, "missing required key")
            out[key] = copy.deepcopy(spec.default)
            continue
        out[key] = _value(where, full, raw[key], spec)
    return out


def _check_consistency(where: str, data: dict[str, Any]) -> None:
    n = data["n_robots"]
    shape = data["target"]["shape"]
    if shape is not None and len(shape) != n:
        raise _err(where, "target.shape", f"expected n_robots = {n} points, got {len(shape)}")
    if data["duration_s"] < data["dt_s"]:
        raise _err(where, "duration_s", f"must be >= dt_s = {data['dt_s']}")
    for i, obs in enumerate(data.get("obstacles", [])):
        times, points = obs["times_s"], obs["points"]
        if len(times) != len(points):
            raise _err(
                where,
                f"obstacles[{i}].points",
                f"expected one point per time ({len(times)}), got {len(points)}",
            )
        if any(b <= a for a, b in itertools.pairwise(times)):
            raise _err(where, f"obstacles[{i}].times_s", f"must increase, got {times}")


def validate_config(raw: Any, where: str = "<dict>") -> dict[str, Any]:
    """Validate a raw config mapping and fill in defaults.

    Parameters
    ----------
    raw
        The mapping read from YAML (after overrides).
    where
        Name of the source (file path) used in error messages.

    Returns
    -------
    dict
        The validated, JSON-able config.

    Raises
    ------
    ConfigError, UnknownOptionError
        Naming ``where`` and the dotted key.
    """
    if not isinstance(raw, Mapping):
        raise _err(where, "top level", f"expected a mapping, got {_describe(raw)}")
    kind = _value(where, "kind", raw.get("kind"), _COMMON["kind"])
    data = _section(where, "", raw, SCHEMAS[kind])
    _check_consistency(where, data)
    return data


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``"a.b=value"`` into (``["a", "b"]``, value parsed as a YAML scalar or flow list).

    Raises
    ------
    ConfigError
        If ``text`` has no ``=``, an empty key, or a value that is not valid YAML.
    """
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"--set {text!r}: expected KEY=VALUE, e.g. --set gains.k1g=0.02")
    key, _, value = text.partition("=")
    path = key.strip().split(".")
    if not key.strip() or any(not p for p in path):
        raise ConfigError(f"--set {text!r}: expected a dotted key like gains.k1g, got {key!r}")
    try:
        parsed = yaml.safe_load(value) if value.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {text!r}: value is not valid YAML ({exc})") from None
    if isinstance(parsed, str):
        # YAML 1.1 reads "1e-3" (no dot) as a string; on the command line it means a number
        try:
            parsed = float(parsed) if parsed.strip().lower().lstrip("+-")[:1].isdigit() else parsed
        except ValueError:
            pass
    return path, parsed


def apply_overrides(raw: dict[str, Any], overrides: Iterable[str]) -> dict[str, Any]:
    """Return a copy of ``raw`` with each ``KEY=VALUE`` override applied (lists by index)."""
    out = copy.deepcopy(raw)
    for text in overrides:
        path, value = parse_override(text)
        node: Any = out
        for i, part in enumerate(path[:-1]):
            sofar = ".".join(path[: i + 1])
            if isinstance(node, list):
                node = node[_list_index(text, ".".join(path[:i]), part, node)]
                continue
            if not isinstance(node, dict):
                raise ConfigError(f"--set {text!r}: {sofar} is not a section")
            node = node.setdefault(part, {})
        last = path[-1]
        if isinstance(node, list):
            node[_list_index(text, ".".join(path[:-1]), last, node)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ConfigError(f"--set {text!r}: {'.'.join(path[:-1])} is not a section")
    return out


def _list_index(text: str, parent: str, part: str, node: list) -> int:
    try:
        index = int(part)
    except ValueError:
        raise ConfigError(
            f"--set {text!r}: {parent} is a list and needs an index, got {part!r}"
        ) from None
    if not 0 <= index < len(node):
        raise ConfigError(f"--set {text!r}: {parent}: index {index} outside [0, {len(node) - 1}]")
    return index


def load_config(
    path: str | Path, overrides: Iterable[str] = (), *, seed: int | None = None
) -> ExperimentConfig:
    """Read a YAML config with ``yaml.safe_load``, apply ``--set`` overrides and validate it.

    Parameters
    ----------
    path
        YAML file.
    overrides
        ``"a.b=value"`` strings (``--set``).
    seed
        Replaces ``seed`` when given (``--seed``).

    Raises
    ------
    ConfigError
        Unreadable file, invalid YAML, or an invalid value (the message names file and key).
    UnknownOptionError
        An unknown key (with a "did you mean" hint).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: invalid YAML ({exc})") from None
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {_describe(raw)}")
    overrides = list(overrides)
    raw = apply_overrides(raw, overrides)
    if seed is not None:
        raw["seed"] = seed
    data = validate_config(raw, where=str(path))
    return ExperimentConfig(data=data, source=str(path), overrides=overrides)
