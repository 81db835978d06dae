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
import functools
import hashlib
import itertools
import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from formation.errors import ConfigError, UnknownOptionError
from formation.validation import did_you_mean

__all__ = [
    "KINDS",
    "SCHEMAS",
    "ExperimentConfig",
    "apply_overrides",
    "blame_override",
    "load_config",
    "parse_override",
    "read_config_text",
    "run_identity",
    "shape_degeneracy",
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
    "full_rate_within_m": _f(
        "float",
        low=0.0,
        default=0.0,
        doc="update the sheet every step while its last node-obstacle distance is below this [m]",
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
    "offsets": _f(
        "points",
        default=None,
        nullable=True,
        doc="shape scenario: N [dx, dy] displacements [m] added to D P_db (after "
        "`deformation`) before removing the similarity part; null = none",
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
    return _keyed(ConfigError(f"{where}: {key}: {message}"), key, message)


def _keyed(exc: Exception, key: str, detail: str) -> Exception:
    """Attach the dotted ``key`` and the bare ``detail`` to ``exc``, so that
    :func:`load_config` can blame a ``--set`` argument instead of the file."""
    exc.config_key = key
    exc.config_detail = detail
    return exc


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
            detail = (
                f"unknown key{did_you_mean(str(key), schema)}; "
                f"expected one of {', '.join(sorted(schema))}"
            )
            raise _keyed(UnknownOptionError(f"{where}: {full}: {detail}"), full, detail)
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
    offsets = (data.get("initial", {}) or {}).get("offsets")
    if offsets is not None and len(offsets) != n:
        raise _err(where, "initial.offsets", f"expected n_robots = {n} points, got {len(offsets)}")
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
    _check_target_shape(where, data["target"])
    return data


#: A 2x2 ``target.linear_map`` whose singular values differ by more than this factor is singular.
LINEAR_MAP_COND = 1e9


def shape_degeneracy(P: Any) -> str | None:
    """Why the desired shape ``P`` (2, N) [m] cannot be a formation target, or ``None``.

    Degenerate are: all points at one place, two coincident points (closer than
    ``COINCIDENT_TOL`` x the RMS radius), and points on one straight line (cond(P_db P_dbᵀ) >
    ``COLLINEAR_COND``: P_db⁺ of eq. 10 does not exist); the tolerances are those of
    :class:`formation.variables.DesiredShape`.
    """
    from formation.variables import COINCIDENT_TOL, COLLINEAR_COND

    P = np.asarray(P, dtype=float)
    Pb = P - P.mean(axis=1, keepdims=True)
    radius = math.sqrt(float(np.sum(Pb * Pb)) / P.shape[1])
    if not (radius > 0.0 and np.ptp(P, axis=1).max() > 0.0):
        return "all points coincide (the shape has no extent); expected distinct points"
    dist = np.hypot(P[0][:, None] - P[0][None, :], P[1][:, None] - P[1][None, :])
    dist[np.diag_indices(P.shape[1])] = np.inf
    i, j = sorted(int(k) for k in np.unravel_index(int(np.argmin(dist)), dist.shape))
    if dist[i, j] <= COINCIDENT_TOL * radius:
        return (
            f"points {i} and {j} coincide (both at [{P[0, i]:.6g}, {P[1, i]:.6g}]); "
            "expected distinct points"
        )
    eig = np.linalg.eigvalsh(Pb @ Pb.T)
    if not (eig[0] > 0.0 and eig[1] / eig[0] <= COLLINEAR_COND):
        return (
            "the points are collinear (on one straight line); expected a two-dimensional "
            "shape (U_G of eq. 10 needs P_db P_dbᵀ invertible)"
        )
    return None


def _check_target_shape(where: str, target: dict[str, Any]) -> None:
    """A singular ``target.linear_map`` or a degenerate ``target.shape``: error naming the key."""
    A = np.asarray(target["linear_map"], dtype=float)
    sv = np.linalg.svd(A, compute_uv=False)
    if not sv[1] * LINEAR_MAP_COND > sv[0]:
        raise _err(
            where,
            "target.linear_map",
            f"singular matrix {A.tolist()} (singular values {sv[0]:.3g}, {sv[1]:.3g}): it "
            "maps the shape onto a line or a point; expected an invertible 2x2 matrix",
        )
    if target["shape"] is not None:
        problem = shape_degeneracy(np.asarray(target["shape"], dtype=float).T)
        if problem:
            raise _err(where, "target.shape", f"degenerate target shape: {problem}")


# --------------------------------------------------------------------------- overrides


def parse_override(text: str) -> tuple[list[str], Any]:
    """Parse ``"a.b=value"`` into (``["a", "b"]``, value parsed as a YAML scalar or flow list).

    Raises
    ------
    ConfigError
        If ``text`` has no ``=``, an empty key, or a value that is not valid YAML.
    """
    if not isinstance(text, str) or "=" not in text:
        raise ConfigError(f"--set {text}: expected KEY=VALUE, e.g. --set gains.k1g=0.02")
    key, _, value = text.partition("=")
    path = key.strip().split(".")
    if not key.strip() or any(not p for p in path):
        raise ConfigError(f"--set {text}: expected a dotted key like gains.k1g, got {key!r}")
    try:
        parsed = yaml.safe_load(value) if value.strip() else None
    except yaml.YAMLError as exc:
        raise ConfigError(f"--set {text}: value is not valid YAML ({exc})") from None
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
                raise ConfigError(f"--set {text}: {sofar} is not a section")
            node = node.setdefault(part, {})
        last = path[-1]
        if isinstance(node, list):
            node[_list_index(text, ".".join(path[:-1]), last, node)] = value
        elif isinstance(node, dict):
            node[last] = value
        else:
            raise ConfigError(f"--set {text}: {'.'.join(path[:-1])} is not a section")
    return out


def _list_index(text: str, parent: str, part: str, node: list) -> int:
    try:
        index = int(part)
    except ValueError:
        raise ConfigError(
            f"--set {text}: {parent} is a list and needs an index, got {part!r}"
        ) from None
    if not node:
        raise ConfigError(f"--set {text}: {parent} is an empty list; there is no index {index}")
    if not 0 <= index < len(node):
        raise ConfigError(f"--set {text}: {parent}: index {index} outside [0, {len(node) - 1}]")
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
    text = read_config_text(path)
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
    try:
        data = validate_config(raw, where=str(path))
    except (ConfigError, UnknownOptionError) as exc:
        blamed = blame_override(exc, overrides)
        if blamed is None:
            raise
        raise blamed from None
    return ExperimentConfig(data=data, source=str(path), overrides=overrides)


def read_config_text(path: str | Path) -> str:
    """The text of a config file; an unreadable, binary or non-UTF-8 file is a ConfigError.

    Raises
    ------
    ConfigError
        Naming the file and the reason (missing, a folder, no permission, a NUL byte, or the
        first byte that is not UTF-8, with its offset).
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config ({exc.strerror})") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
            "expected a YAML config encoded as UTF-8"
        ) from None
    if "\x00" in text:
        nul = data.find(b"\x00")
        raise ConfigError(
            f"{path}: not UTF-8 text (NUL byte at offset {nul}: a binary "
            "file?); expected a YAML config encoded as UTF-8"
        )
    return text


def _override_key(text: str) -> str | None:
    """The dotted key of ``--set`` text as validation errors spell it (list indices as ``[i]``)."""
    key = text.partition("=")[0].strip()
    if not key:
        return None
    out = ""
    for part in key.split("."):
        if out and part.isdigit():
            out += f"[{part}]"
        else:
            out += f".{part}" if out else part
    return out


def blame_override(exc: Exception, overrides: Iterable[str]) -> Exception | None:
    """The error ``exc`` (from validating a config) restated as a ``--set`` argument's fault.

    When the key that ``exc`` names (``exc.config_key``, set by the validators) was set by one
    of ``overrides``, or lies under a section one of them set, returns an exception of the same
    class whose message starts with ``--set KEY=VALUE:`` (the last such override, since later
    ones win) instead of the file.  Returns ``None`` when no override is to blame.
    """
    key = getattr(exc, "config_key", None)
    detail = getattr(exc, "config_detail", None)
    if key is None or detail is None:
        return None
    for text in reversed(list(overrides)):
        okey = _override_key(text)
        if okey is None:
            continue
        if key == okey or key.startswith((okey + ".", okey + "[")):
            inner = "" if key == okey else f"{key}: "
            return _keyed(type(exc)(f"--set {text}: {inner}{detail}"), key, detail)
    return None


# --------------------------------------------------------------------------- run identity


def canonical_json(data: Any) -> str:
    """``data`` as canonical JSON: sorted keys, no whitespace, keys starting with ``_`` dropped.

    Floats are written with Python's shortest round-trip repr, so equal configs give equal text.
    """

    def clean(x: Any) -> Any:
        if isinstance(x, Mapping):
            return {str(k): clean(v) for k, v in x.items() if not str(k).startswith("_")}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.ndarray):
            return clean(x.tolist())
        if isinstance(x, np.generic):
            return x.item()
        return x

    return json.dumps(clean(data), sort_keys=True, separators=(",", ":"), allow_nan=False)


def _resolved(data: dict[str, Any]) -> dict[str, Any]:
    """``data`` resolved (:func:`experiments.resolve.resolve_config`) unless it already is."""
    if "points" in data.get("target", {}):
        return data
    from experiments.resolve import resolve_config

    return resolve_config(data)


@functools.lru_cache(maxsize=32)
def _registered_json(experiment_id: str, seed: int, mtime_ns: int) -> str:
    """Canonical JSON of the registered experiment's resolved config, run with ``seed``."""
    from experiments.registry import get

    config = load_config(get(experiment_id).config, seed=seed)
    data = dict(config.data)
    data["_source"] = config.source
    return canonical_json(_resolved(data))


def run_identity(
    config: ExperimentConfig | Mapping[str, Any], overrides: Iterable[str] | None = None
) -> dict[str, Any]:
    """What a run was: the registered experiment as it is, or a modified one.

    Parameters
    ----------
    config
        An :class:`ExperimentConfig` (from :func:`load_config`), or its ``data``, validated or
        already resolved (the config a script receives and the run log stores).
    overrides
        The ``--set`` strings given (default: ``config.overrides``); recorded, not re-applied.

    Returns
    -------
    dict
        ``modified`` (bool): True unless the config declares a registered id and, resolved, is
        identical to that id's registered config (the seed excepted: ``--seed`` picks a run of
        an experiment, it does not change the experiment); an override that sets a value to
        the one already registered leaves a run unmodified.  An unregistered id is always
        ``modified``.
        ``config_sha256`` (str): SHA-256 (hex) of :func:`canonical_json` of the resolved config
        (``metrics.json``'s ``config``), seed included.
        ``overrides`` (list of str), ``noise``, ``physics`` (bool, ``robotarium.noise`` and
        ``robotarium.physics``; False for a double-integrator config).
    """
    from experiments.registry import EXPERIMENTS

    if isinstance(config, ExperimentConfig):
        data = dict(config.data)
        data.setdefault("_source", config.source)
        if overrides is None:
            overrides = config.overrides
    else:
        data = dict(config)
    resolved = _resolved(data)
    text = canonical_json(resolved)
    eid = resolved.get("id")
    modified = True
    if eid in EXPERIMENTS:
        path = EXPERIMENTS[eid].config
        registered = _registered_json(eid, int(resolved["seed"]), path.stat().st_mtime_ns)
        modified = registered != text
    rcfg = resolved.get("robotarium") or {}
    return {
        "modified": bool(modified),
        "config_sha256": hashlib.sha256(text.encode("utf-8")).hexdigest(),
        "overrides": [str(o) for o in (overrides or [])],
        "noise": bool(rcfg.get("noise", False)),
        "physics": bool(rcfg.get("physics", False)),
    }
