"""The V1 -> V2 renames applied by the V2 export, read from ``harness/utilities/v2_names.json``.

Only *drop-in* renames are applied.  A V1 name that V2 removed (``null`` in the map), or whose
V2 counterpart has a different calling convention or meaning (below), makes the V2 export refuse
with a message that says why.
"""

from __future__ import annotations

from functools import lru_cache

from formation.errors import ExportError
from harness.export.rewrite import V2Renames

__all__ = ["HELPERS_FILE", "NOT_DROP_IN", "V1_HELPERS", "load_v2_renames", "v2_name_sets"]

#: The export file (stem) with V1 helpers written for V2 (``templates/v1_helpers.py``).
HELPERS_FILE = "v1_helpers"

#: V1 names that V2 lacks and that the V2 export provides in :data:`HELPERS_FILE`, when the
#: script imports them by name (``from rps.utilities.misc import generate_initial_conditions``).
V1_HELPERS = {"rps.utilities.misc": ("at_pose", "at_position", "generate_initial_conditions")}

#: V1 names whose V2 "rename" is not a drop-in replacement (robotarium-api.md §2, §3.2).
NOT_DROP_IN = {
    "create_uni_to_si_dynamics": "V2's create_uni_to_si_mapping returns two functions",
    "create_clf_unicycle_position_controller": (
        "V2's create_uni_position_controller is a different control law"
    ),
    "at_pose": "V2's create_at_pose is a factory returning (all_done, per_robot)",
    "at_position": "V2's create_at_position is a factory returning (all_done, per_robot)",
    "generate_initial_conditions": (
        "V2's generate_random_poses samples differently, with other defaults"
    ),
    "boundaries": "V2's BOUNDARIES is [x_min, x_max, y_min, y_max], not [x0, y0, width, height]",
}


def _table() -> dict:
    try:
        from harness.utilities import v2_names
    except ImportError as exc:  # pragma: no cover - the utilities are part of the project
        raise ExportError(
            f"cannot export to V2: the V1 -> V2 name map is missing ({exc})"
        ) from None
    return v2_names()


@lru_cache(maxsize=1)
def load_v2_renames() -> V2Renames:
    """The renames for the V2 target (rps module -> {V1 name: V2 name or None})."""
    table = _table()
    names: dict[str, dict[str, str | None]] = {}
    notes: dict[str, str] = {}
    for module, entry in table["utilities"].items():
        renamed = {}
        for v1, v2 in entry["renamed"].items():
            if v2 is None or v1 in NOT_DROP_IN:
                renamed[v1] = None
                notes[v1] = NOT_DROP_IN.get(v1, "removed in V2")
                if v1 in V1_HELPERS.get(f"rps.utilities.{module}", ()):
                    notes[v1] += (
                        f"; import it by name, `from rps.utilities.{module} import {v1}`, and "
                        f"the export provides a V1-compatible one in {HELPERS_FILE}.py"
                    )
            else:
                renamed[v1] = v2
        names[f"rps.utilities.{module}"] = renamed
    robot = table["robotarium"]["renamed"]
    attributes: dict[str, str | None] = {}
    for v1, v2 in robot.items():
        if v1 == "RobotariumABC":
            names.setdefault("rps.robotarium_abc", {})[v1] = v2
            continue
        if v1 == "call_at_scripts_end":  # rewritten at every call site, whatever the receiver
            continue
        if v1 in NOT_DROP_IN:
            attributes[v1] = None
            notes[v1] = NOT_DROP_IN[v1]
        else:
            attributes[v1] = v2
    helpers = {m: dict.fromkeys(ns, HELPERS_FILE) for m, ns in V1_HELPERS.items()}
    return V2Renames(names=names, notes=notes, attributes=attributes, helpers=helpers)


def v2_name_sets() -> dict[str, set[str]]:
    """Per rps module (``"rps.utilities.misc"``, ``"rps.robotarium"``), the names V2 has."""
    table = _table()
    out: dict[str, set[str]] = {}
    for module, entry in table["utilities"].items():
        out[f"rps.utilities.{module}"] = (
            {v for v in entry["renamed"].values() if v}
            | set(entry["unchanged"])
            | set(entry["v2_only"])
        )
    robot = table["robotarium"]
    out["rps.robotarium"] = (
        {v for v in robot["renamed"].values() if v}
        | set(robot["unchanged"])
        | set(robot["v2_only"])
    )
    return out
