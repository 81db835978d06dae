"""Golden-metric regression: compare a run's metrics with ``analysis/golden/<id>.json``.

A measured value ``m`` matches the golden ``g`` when ``|m − g| <= abs + rel·|g|`` with the
metric's tolerance from :data:`TOLERANCES`; ``None`` (a metric that does not apply) matches only
``None``; counts must match exactly. The runs are deterministic (one seed, no wall-clock input),
so on one machine the metrics repeat bit for bit; the tolerances only absorb floating-point
differences between numpy/BLAS/solver builds, and are far below what the paper's claims need.
``harness regress --update`` rewrites the golden files on purpose.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from analysis.atomic import write_text
from analysis.runlog import jsonable, package_versions
from formation.errors import ConfigError

__all__ = [
    "GOLDEN_DIR",
    "TOLERANCES",
    "Mismatch",
    "Tolerance",
    "compare",
    "golden_path",
    "load_golden",
    "write_golden",
]

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"


@dataclass(frozen=True)
class Tolerance:
    """``|m − g| <= abs + rel·|g|``; ``reason`` says why this size."""

    abs: float
    rel: float
    reason: str


_EXACT = Tolerance(0.0, 0.0, "an event count: any change is a behaviour change")

#: Per-metric tolerances (documented in docs/experiments.md).
TOLERANCES: dict[str, Tolerance] = {
    "gamma_final": Tolerance(1e-8, 1e-3, "m²; converged values ~1e-20..1e-2"),
    "e_g_final_m": Tolerance(1e-6, 1e-3, "m; 1 µm is far below any visible error"),
    "e_s_final": Tolerance(1e-7, 1e-3, "dimensionless; the Fig. 1(c) drift is ~1e-3"),
    "e_theta_final_rad": Tolerance(1e-7, 1e-3, "rad"),
    "max_drift_gamma": Tolerance(1e-10, 1e-3, "round-off-level drifts must stay round-off"),
    "max_drift_e_g_m": Tolerance(1e-10, 1e-3, "as above [m]"),
    "max_drift_e_s": Tolerance(1e-10, 1e-3, "as above; 1e-3 relative on the 2e-3 rotation drift"),
    "max_drift_e_theta_rad": Tolerance(1e-10, 1e-3, "as above [rad]"),
    "e_s_at_10s": Tolerance(1e-8, 1e-3, "the paper's quoted number"),
    "e_s_min": Tolerance(1e-8, 1e-3, "the extreme of the Fig. 1(c) drift"),
    "min_obstacle_distance_m": Tolerance(1e-3, 0.0, "m; ARAP iterations stop at a tolerance"),
    "min_robot_distance_m": Tolerance(1e-4, 0.0, "m"),
    "max_stretch_ratio": Tolerance(1e-3, 0.0, "ratio; ARAP/mass-spring solve tolerances"),
    "collisions": _EXACT,
    "boundary_violations": _EXACT,
    "actuator_violations": _EXACT,
    "obstacle_hits": _EXACT,
    "qp_infeasible_count": _EXACT,
    "qp_active_steps": Tolerance(2.0, 0.02, "steps; activity is decided at a 1e-6 tolerance"),
    "max_speed_mps": Tolerance(1e-5, 0.0, "m/s"),
    "max_abs_omega_rad_s": Tolerance(1e-4, 0.0, "rad/s"),
    "settling_time_s": Tolerance(0.1, 0.0, "s; about 3 Robotarium steps"),
    "min_obstacle_clearance_m": Tolerance(1e-3, 0.0, "m; as min_obstacle_distance_m"),
    "fallback_count": _EXACT,
    "relaxed_count": _EXACT,
    "worst_hard_h": Tolerance(1e-6, 1e-3, "the filter's barrier units; QP tolerance 1e-6"),
    "hard_barrier_violations": _EXACT,
    "max_infeasible_streak_s": Tolerance(1e-9, 0.0, "s; a count of steps times dt"),
    "deadlock": _EXACT,
}
_DEFAULT = Tolerance(1e-9, 1e-6, "metric without a documented tolerance: near-exact")


@dataclass(frozen=True)
class Mismatch:
    """One metric outside its tolerance."""

    metric: str
    measured: Any
    golden: Any
    allowed: float | None

    def __str__(self) -> str:
        if self.allowed is None:
            return f"{self.metric}: measured {self.measured!r}, golden {self.golden!r}"
        return (
            f"{self.metric}: measured {self.measured!r}, golden {self.golden!r} "
            f"(allowed |diff| <= {self.allowed:.3g})"
        )


def compare(
    measured: Mapping[str, Any],
    golden: Mapping[str, Any],
    tolerances: Mapping[str, Tolerance] = TOLERANCES,
) -> list[Mismatch]:
    """Mismatches between ``measured`` and ``golden`` metric dicts (empty list = pass).

    A metric present on one side only is a mismatch.
    """
    out: list[Mismatch] = []
    for name in sorted(set(measured) | set(golden)):
        if name not in measured or name not in golden:
            out.append(
                Mismatch(name, measured.get(name, "<missing>"), golden.get(name, "<missing>"), None)
            )
            continue
        m, g = measured[name], golden[name]
        if m is None or g is None:
            if m is not g:
                out.append(Mismatch(name, m, g, None))
            continue
        tol = tolerances.get(name, _DEFAULT)
        allowed = tol.abs + tol.rel * abs(float(g))
        diff = abs(float(m) - float(g))
        if not math.isfinite(diff) or diff > allowed:
            out.append(Mismatch(name, m, g, allowed))
    return out


def golden_path(experiment: str, directory: str | Path | None = None) -> Path:
    return Path(directory or GOLDEN_DIR) / f"{experiment}.json"


def load_golden(experiment: str, directory: str | Path | None = None) -> dict[str, Any]:
    """The golden metrics of ``experiment``.

    Raises
    ------
    ConfigError
        If the file is missing or unreadable (run ``harness regress --update``).
    """
    path = golden_path(experiment, directory)
    if not path.is_file():
        raise ConfigError(
            f"no golden metrics for {experiment!r} at {path}; create them on purpose with "
            "`harness regress --update`"
        )
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: unreadable golden file ({exc})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("metrics"), dict):
        raise ConfigError(f"{path}: expected a mapping with a 'metrics' mapping")
    return doc["metrics"]


def write_golden(
    experiment: str, seed: int, metrics: Mapping[str, Any], directory: str | Path | None = None
) -> Path:
    """Write the golden file of ``experiment`` atomically."""
    path = golden_path(experiment, directory)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {
        "experiment": experiment,
        "seed": int(seed),
        "generated_by": "harness regress --update",
        "versions": package_versions(),
        "metrics": jsonable(dict(metrics)),
    }
    write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")
    return path
