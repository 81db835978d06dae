"""The paper's method: the uncoupled double-integrator formation controller and its CBF filter.

Depends on numpy and scipy only (and a QP solver in ``formation.safety``); it never imports
``harness`` or ``pymunk`` because exports copy it next to a testbed script.

Note that ``formation.variables`` is the function (eqs. 3–8, 11, 13, 18–19); the module of the same
name is reachable as ``from formation.variables import FormationVariables``.
"""

from formation.controller import (
    U_G,
    U_H,
    FormationController,
    FormationErrors,
    U_g,
    U_gamma,
    U_s,
    U_theta,
    U_u,
)
from formation.gains import Gains, ModeReport, OverdampingReport
from formation.variables import DesiredShape, FormationVariables, variables, wrap_angle

__all__ = [
    "U_G",
    "U_H",
    "DesiredShape",
    "FormationController",
    "FormationErrors",
    "FormationVariables",
    "Gains",
    "ModeReport",
    "OverdampingReport",
    "U_g",
    "U_gamma",
    "U_s",
    "U_theta",
    "U_u",
    "variables",
    "wrap_angle",
]
