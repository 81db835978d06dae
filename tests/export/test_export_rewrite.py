"""Source rewriting: harness -> rps, flat formation modules, V2 names."""

from __future__ import annotations

import pytest

from formation.errors import ExportError
from harness.export.bundle import module_file
from harness.export.rewrite import ModuleMap, rewrite
from harness.export.v2names import load_v2_renames


def _map():
    return ModuleMap(resolver=module_file)


def test_v1_rewrites_only_imports_and_keeps_comments():
    src = (
        "import numpy as np  # keep me\n"
        "import harness.robotarium as robotarium\n"
        "from harness.utilities.transformations import create_si_to_uni_mapping\n"
        "from formation import FormationController\n"
        "from formation.safety import SafetyFilter\n"
        "r = robotarium.Robotarium(number_of_robots=2)\n"
        "r.call_at_scripts_end()\n"
    )
    m = _map()
    out = rewrite(src, "main.py", m)
    assert out == (
        "import numpy as np  # keep me\n"
        "import rps.robotarium as robotarium\n"
        "from rps.utilities.transformations import create_si_to_uni_mapping\n"
        "from formation import FormationController\n"
        "from formation_safety import SafetyFilter\n"
        "r = robotarium.Robotarium(number_of_robots=2)\n"
        "r.call_at_scripts_end()\n"
    )
    assert m.bundled == {"formation", "formation.safety"}


def test_dotted_module_references_are_renamed():
    src = (
        "import formation.safety\nimport harness.robotarium\nf = formation.safety.SafetyFilter\n"
        "r = harness.robotarium.Robotarium(number_of_robots=1)\n"
    )
    out = rewrite(src, "main.py", _map())
    assert out == (
        "import formation, formation_safety\nimport rps.robotarium\n"
        "f = formation_safety.SafetyFilter\n"
        "r = rps.robotarium.Robotarium(number_of_robots=1)\n"
    )


def test_submodule_from_imports_become_module_imports():
    src = "from formation import safety, Gains\nfrom harness import robotarium\n"
    out = rewrite(src, "main.py", _map())
    assert out == (
        "from formation import Gains; import formation_safety as safety\n"
        "import rps.robotarium as robotarium\n"
    )


def test_relative_imports_in_a_package_are_resolved():
    src = (
        "from .obstacle import Obstacle\nfrom .. import errors\nfrom ..errors import ExportError\n"
    )
    m = _map()
    out = rewrite(src, "formation/safety/filter.py", m, package="formation.safety")
    assert out == (
        "from formation_safety_obstacle import Obstacle\n"
        "import formation_errors as errors\n"
        "from formation_errors import ExportError\n"
    )


@pytest.mark.parametrize("mod", ["harness.checks", "experiments.runner", "analysis.runlog"])
def test_project_modules_without_an_rps_counterpart_are_refused(mod):
    with pytest.raises(ExportError, match=rf"main\.py:2: import of '{mod}' cannot be exported"):
        rewrite(f"import numpy\nimport {mod}\n", "main.py", _map())


def test_v2_renames_names_methods_and_constructor():
    src = (
        "import harness.robotarium as robotarium\n"
        "from harness.utilities.barrier_certificates import "
        "create_unicycle_barrier_certificate_with_boundary\n"
        "from harness.utilities import graph\n"
        "from harness.utilities.transformations import create_si_to_uni_mapping\n"
        "r = robotarium.Robotarium(4, False, True, x0)\n"
        "b = create_unicycle_barrier_certificate_with_boundary()\n"
        "L = graph.cycle_GL(4)\n"
        "f, g = create_si_to_uni_mapping(projection_distance=0.05, angular_velocity_limit=3.0)\n"
        "r.axes.plot([0], [0])\n"
        "r.call_at_scripts_end()\n"
    )
    notes = []
    out = rewrite(src, "main.py", _map(), v2=load_v2_renames(), notes=notes)
    assert out == (
        "import rps.robotarium as robotarium\n"
        "from rps.utilities.barrier_certificates import "
        "create_uni_barrier_certificate_with_boundary\n"
        "import rps.utilities.graph as graph\n"
        "from rps.utilities.transformations import create_si_to_uni_mapping\n"
        "r = robotarium.Robotarium(number_of_robots=4, show_figure=False, sim_in_real_time=True, "
        "initial_conditions=x0)\n"
        "b = create_uni_barrier_certificate_with_boundary()\n"
        "L = graph.cycleGL(4)\n"
        "f, g = create_si_to_uni_mapping(projection_distance=0.05)\n"
        "r._axes_handle.plot([0], [0])\n"
        "r.debug()\n"
    )
    assert len(notes) == 1 and "angular_velocity_limit" in notes[0]


@pytest.mark.parametrize(
    "src, why",
    [
        (
            # by attribute: the V1 helper cannot be swapped in (imported by name it can)
            "import harness.utilities.misc as misc\nmisc.at_pose(1, 2)\n",
            r"rps\.utilities\.misc\.at_pose has no drop-in V2 equivalent \(V2's create_at_pose.*"
            r"import it by name",
        ),
        (
            "from harness.utilities.barrier_certificates import "
            "create_unicycle_barrier_certificate2\n",
            r"create_unicycle_barrier_certificate2 has no drop-in V2 equivalent \(removed",
        ),
        (
            "import harness.robotarium as rb\n"
            "r = make(n=1) if make else rb.Robotarium(number_of_robots=1)\n"
            "b = r.boundaries\n",
            r"Robotarium attribute 'boundaries' has no drop-in V2 equivalent",
        ),
    ],
)
def test_v2_refuses_names_without_a_drop_in_equivalent(src, why):
    with pytest.raises(ExportError, match=why):
        rewrite(src, "main.py", _map(), v2=load_v2_renames())


def test_utf8_columns_are_handled():
    src = "x = 'é'; import harness.robotarium as r  # ü\n"
    assert rewrite(src, "m.py", _map()) == "x = 'é'; import rps.robotarium as r  # ü\n"


def test_v2_imports_the_v1_helpers_by_name_from_the_export():
    src = (
        "from harness.utilities.misc import determine_font_size, generate_initial_conditions\n"
        "from harness.utilities.misc import at_pose as done\n"
        "x = generate_initial_conditions(3)\n"
    )
    out = rewrite(src, "main.py", _map(), v2=load_v2_renames())
    assert out == (
        "from rps.utilities.misc import determine_font_size; "
        "from v1_helpers import generate_initial_conditions\n"
        "from v1_helpers import at_pose as done\n"
        "x = generate_initial_conditions(3)\n"
    )
    # V1 keeps the rps names
    assert "v1_helpers" not in rewrite(src, "main.py", _map())
