"""formation is copied into exported testbed scripts: it must not pull in harness or pymunk."""

from __future__ import annotations

import subprocess
import sys

import formation


def test_public_names_are_exported():
    for name in (
        "FormationController",
        "FormationErrors",
        "FormationVariables",
        "Gains",
        "variables",
        "U_H",
        "U_G",
        "U_gamma",
        "U_s",
        "U_g",
        "U_theta",
        "U_u",
    ):
        assert name in formation.__all__
        assert hasattr(formation, name)
    assert callable(formation.variables)


def test_importing_formation_pulls_no_harness_pymunk_or_safety():
    code = (
        "import sys, formation, robot_models.double_integrator\n"
        "bad = [m for m in ('harness', 'pymunk', 'formation.safety', 'matplotlib', 'experiments')"
        " if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert out.stdout.strip() == ""
