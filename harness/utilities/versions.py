"""Rule sets of the reference Robotarium versions, and the ``rps`` modules each one shows a script.

``harness run --as-rps --rps-version VERSION`` runs a script as the given reference would:

================  ==========  ===========  =====  =========================================
version           checks      saturation   L [m]  default start poses
================  ==========  ===========  =====  =========================================
``0.0.0``         ``2020``    ``v_omega``  0.105  grid (``generate_initial_conditions``)
``v1-master``     ``master``  per wheel    0.105  rejection sampling (5ec16db)
``v2``            ``master``  per wheel    0.11   chargers, start-up phase to
                  (V2 counts)                     ``generate_random_poses(N, 0.5, 2.75, 1.75)``
================  ==========  ===========  =====  =========================================

The modules (:func:`rps_modules`) carry exactly the public names of the reference's modules
(``rps_namespaces.json``, collected from the references), so ``from rps.utilities.misc import *``
gives a script the same names, ``np`` and ``plt`` included.  The names are bound to the harness's
implementations, with the reference's signatures, defaults and behaviour where the harness's
own defaults deliberately differ (:mod:`harness.utilities.reference`): V1's
``create_si_to_uni_dynamics_with_backwards_motion`` is the forward-only mapping; 5ec16db's
hybrid controller defaults to ``position_epsilon=0.03`` with the closure keyword
``approach_state``; V2's graph builders take ``n``; the barrier certificates solve the
reference's QP with cvxopt at rps's settings (``solver="rps"``) or the harness's solver
(``solver="harness"``: piqp, the harness's formulation).
"""

from __future__ import annotations

import importlib
import json
import re
import types
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from formation.errors import ConfigError

__all__ = [
    "RPS_SOLVERS",
    "RPS_VERSIONS",
    "RULE_SETS",
    "RuleSet",
    "infer_rps_version",
    "rps_modules",
    "rule_set",
]

RPS_VERSIONS = ("0.0.0", "v1-master", "v2")
RPS_SOLVERS = ("rps", "harness")


@dataclass(frozen=True)
class RuleSet:
    """What one reference does differently (see the module docstring's table)."""

    version: str
    api: str  # "v1" | "v2"
    checks: str  # harness.checks rule name
    saturation: str  # harness.robotarium.SATURATION_RULES
    base_length: float  # [m] used by the wheel saturation and checks
    initial_conditions: str  # "grid" | "rejection" | "v2"
    description: str


RULE_SETS = {
    "0.0.0": RuleSet(
        "0.0.0", "v1", "2020", "v_omega", 0.105, "grid", "PyPI robotarium-python-simulator 0.0.0"
    ),
    "v1-master": RuleSet(
        "v1-master", "v1", "master", "per_wheel", 0.105, "rejection", "GitHub master 5ec16db"
    ),
    "v2": RuleSet("v2", "v2", "master", "per_wheel", 0.11, "v2", "GitHub master b23069e (V2)"),
}


def rule_set(version: str) -> RuleSet:
    """The :class:`RuleSet` of ``version`` (one of :data:`RPS_VERSIONS`)."""
    if version not in RULE_SETS:
        raise ConfigError(
            f"--rps-version must be one of {', '.join(RPS_VERSIONS)}, got {version!r}"
        )
    return RULE_SETS[version]


_NAMESPACES = Path(__file__).with_name("rps_namespaces.json")


@lru_cache(maxsize=1)
def _namespaces() -> dict:
    with _NAMESPACES.open(encoding="utf-8") as fh:
        return json.load(fh)["versions"]


# -- inference ------------------------------------------------------------------------------------
_V2_MARKERS = (
    "ARobotarium",
    "debug",
    "skip_initialization",
    "create_si_barrier_certificate",
    "create_si_barrier_certificate_with_boundary",
    "create_uni_barrier_certificate",
    "create_uni_barrier_certificate_with_boundary",
    "create_uni_position_controller",
    "create_pose_controller_clf",
    "create_pose_controller_hybrid",
    "create_pose_parking_controller_clf",
    "create_pose_parking_controller_hybrid",
    "create_uni_to_si_mapping",
    "cycleGL",
    "generate_random_poses",
    "generate_random_positions",
    "generate_initial_poses",
    "create_at_pose",
    "create_at_position",
    "get_encoders",
    "get_distances",
    "get_accelerations",
    "get_gyros",
    "get_orientations",
    "get_magnetic_fields",
    "use_distance_sensors",
    "ENCODER_COUNTS_PER_REVOLUTION",
    "TIME_STEP",
    "BOUNDARIES",
    "_axes_handle",
    "_fig",
    "_solve_qp",
)
_V1_MARKERS = (
    "RobotariumABC",
    "call_at_scripts_end",
    "create_single_integrator_barrier_certificate",
    "create_single_integrator_barrier_certificate_with_boundary",
    "create_single_integrator_barrier_certificate2",
    "create_unicycle_barrier_certificate",
    "create_unicycle_barrier_certificate_with_boundary",
    "create_unicycle_barrier_certificate2",
    "create_unicycle_differential_drive_barrier_certificate",
    "create_unicycle_differential_drive_barrier_certificate_with_boundary",
    "create_clf_unicycle_position_controller",
    "create_clf_unicycle_pose_controller",
    "create_hybrid_unicycle_pose_controller",
    "create_uni_to_si_dynamics",
    "cycle_GL",
    "generate_initial_conditions",
    "at_pose",
    "at_position",
    "determine_marker_size",
    "barrier_certificates2",
)
_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def infer_rps_version(source: str) -> tuple[str, str]:
    """Guess the reference a script was written for from the names it uses.

    Returns ``(version, reason)``.  V2-only names → ``v2``; V1-only names → ``v1-master``, or
    ``0.0.0`` if the script passes the 2020 hybrid controller's ``input_approach_state``
    keyword (5ec16db renamed it ``approach_state``).  Both kinds, or neither: the side with more
    names (ties: ``v1-master``, the harness's default rules).
    """
    names = set(_IDENT.findall(source))
    v2 = sorted(names.intersection(_V2_MARKERS))
    v1 = sorted(names.intersection(_V1_MARKERS))
    if "input_approach_state" in names:
        return "0.0.0", "uses input_approach_state (the 2020 hybrid controller's keyword)"
    if len(v2) > len(v1):
        return "v2", f"uses V2 names ({', '.join(v2[:4])}{', …' if len(v2) > 4 else ''})"
    if v1:
        extra = " (0.0.0 and v1-master share these names; pass --rps-version 0.0.0 for 2020)"
        return (
            "v1-master",
            f"uses V1 names ({', '.join(v1[:4])}{', …' if len(v1) > 4 else ''}){extra}",
        )
    return "v1-master", "no version-specific names found; the V1 master rules by default"


# -- module views --------------------------------------------------------------------------------
def _unavailable(name: str, version: str):
    def f(*args, **kwargs):
        raise ConfigError(
            f"--as-rps: {name} (rps {version}) has no harness counterpart; it is not simulated"
        )

    f.__name__ = name
    return f


def _v2_graph():
    from harness.utilities import graph as g

    def completeGL(n):
        """V2 ``completeGL(n)``: L = n·I − 11ᵀ."""
        return g.completeGL(n)

    def lineGL(n):
        """V2 ``lineGL(n)``: the path graph's Laplacian (n ≥ 2)."""
        return g.lineGL(n)

    def cycleGL(n):
        """V2 ``cycleGL(n)``: the cycle graph's Laplacian (n ≥ 3)."""
        return g.cycleGL(n)

    return {"completeGL": completeGL, "lineGL": lineGL, "cycleGL": cycleGL}


def _overrides(version: str, solver: str) -> dict[str, object]:
    """Names whose reference behaviour differs from the harness's own implementation."""
    from harness.utilities import controllers as c
    from harness.utilities import reference as ref
    from harness.utilities import transformations as t

    o: dict[str, object] = {}
    if version in ("0.0.0", "v1-master"):
        o["create_si_to_uni_dynamics_with_backwards_motion"] = t.create_si_to_uni_dynamics
        if version == "0.0.0":
            o["create_hybrid_unicycle_pose_controller"] = ref.v1_hybrid_pose_controller(
                "input_approach_state", 0.02
            )
        else:
            o["create_hybrid_unicycle_pose_controller"] = ref.v1_hybrid_pose_controller(
                "approach_state", 0.03
            )
            o["generate_initial_conditions"] = ref.v1_generate_initial_conditions_rejection
        if solver == "rps":
            o.update(
                create_single_integrator_barrier_certificate=ref.v1_si_barrier,
                create_single_integrator_barrier_certificate_with_boundary=(
                    ref.v1_si_barrier_with_boundary
                ),
                create_single_integrator_barrier_certificate2=ref.v1_si_barrier2,
                create_unicycle_barrier_certificate=ref.v1_uni_barrier,
                create_unicycle_barrier_certificate_with_boundary=ref.v1_uni_barrier_with_boundary,
                create_unicycle_barrier_certificate2=ref.v1_uni_barrier2,
                create_unicycle_differential_drive_barrier_certificate_with_boundary=(
                    ref.v1_dd_barrier_with_boundary
                ),
            )
    else:

        def create_si_to_uni_mapping(projection_distance=0.05):
            """V2 ``create_si_to_uni_mapping``: the projection mapping without an ω clip."""
            return t.create_si_to_uni_mapping(projection_distance, angular_velocity_limit=np.inf)

        def create_si_position_controller(
            x_velocity_gain=0.8, y_velocity_gain=0.8, velocity_magnitude_limit=0.15
        ):
            """V2 ``create_si_position_controller`` (gains 0.8 by default)."""
            return c.create_si_position_controller(
                x_velocity_gain, y_velocity_gain, velocity_magnitude_limit
            )

        o.update(
            create_si_to_uni_dynamics=ref.v2_si_to_uni_dynamics,
            create_si_to_uni_mapping=create_si_to_uni_mapping,
            create_si_position_controller=create_si_position_controller,
            generate_initial_poses=ref.v2_generate_initial_poses,
            _solve_qp=ref.v2_solve_qp,
            **_v2_graph(),
        )
        if solver == "rps":
            o.update(
                create_si_barrier_certificate=ref.v2_si_barrier,
                create_si_barrier_certificate_with_boundary=ref.v2_si_barrier_with_boundary,
                create_uni_barrier_certificate=ref.v2_uni_barrier,
                create_uni_barrier_certificate_with_boundary=ref.v2_uni_barrier_with_boundary,
            )
    return o


def _harness_sources():
    import harness.robotarium as hr
    from harness.utilities import (
        barrier_certificates,
        controllers,
        graph,
        misc,
        transformations,
    )

    sources = [transformations, barrier_certificates, controllers, graph, misc, hr]
    try:
        import harness.sensors as sensors

        sources.append(sensors)
    except ImportError:  # pragma: no cover - sensors absent
        pass
    return sources


def _resolve(spec, name: str):
    if spec[0] == "module":
        return importlib.import_module(spec[1])
    if spec[0] == "object":
        obj = importlib.import_module(spec[1])
        for part in spec[2].split("."):
            obj = getattr(obj, part)
        return obj
    if name == "options":  # cvxopt.solvers.options, which rps's modules re-export
        return importlib.import_module("cvxopt.solvers").options
    return None


def rps_modules(version: str, solver: str = "rps") -> dict[str, types.ModuleType]:
    """Fresh module objects named ``rps``, ``rps.robotarium``, … for ``version``.

    Every public name of the reference module is present (bound as described in the module
    docstring); a reference function the harness does not simulate raises ``ConfigError``
    when called.  ``solver`` selects the barrier QPs (:data:`RPS_SOLVERS`).
    """
    rule_set(version)
    if solver not in RPS_SOLVERS:
        raise ConfigError(f"solver must be one of {', '.join(RPS_SOLVERS)}, got {solver!r}")
    import harness.robotarium as hr

    table = _namespaces()[version]
    overrides = _overrides(version, solver)
    sources = _harness_sources()
    specials = {
        "Robotarium": hr.Robotarium,
        "RobotariumABC": hr.RobotariumABC,
        "ARobotarium": hr.RobotariumABC,
    }
    modules: dict[str, types.ModuleType] = {}
    names = sorted(table, key=lambda m: m.count("."), reverse=True)  # leaves first
    for modname in names:
        mod = types.ModuleType(modname, f"rps {version} {modname} (harness --as-rps)")
        mod.__file__ = hr.__file__
        if modname in ("rps", "rps.utilities"):
            mod.__path__ = []
        modules[modname] = mod
    for modname in names:
        mod = modules[modname]
        for name, spec in table[modname].items():
            if spec == "rps":
                if name in specials:
                    value = specials[name]
                elif name in overrides:
                    value = overrides[name]
                else:
                    value = next((getattr(s, name) for s in sources if hasattr(s, name)), None)
                    if value is None:
                        value = _unavailable(name, version)
            elif spec[0] == "module" and spec[1] in modules:
                value = modules[spec[1]]
            else:
                value = _resolve(spec, name)
            setattr(mod, name, value)
        if "_solve_qp" in overrides and modname == "rps.utilities.barrier_certificates":
            mod._solve_qp = overrides["_solve_qp"]
    # parents know their children (``import rps.utilities.misc`` then ``rps.utilities.misc``)
    for modname, mod in modules.items():
        parent, _, leaf = modname.rpartition(".")
        if parent in modules:
            setattr(modules[parent], leaf, mod)
    return modules
