"""Physical models: the unicycle (GRITSbot), the double integrator and deformable sheets.

The sheet models live in :mod:`robot_models.sheet` (imported on demand).
"""

from robot_models.double_integrator import METHODS, DoubleIntegrator, integrate
from robot_models.unicycle import (
    clamp_uni,
    integrate_unicycle,
    threshold_wheels,
    uni_to_wheels,
    wheels_to_uni,
)

__all__ = [
    "METHODS",
    "DoubleIntegrator",
    "clamp_uni",
    "integrate",
    "integrate_unicycle",
    "threshold_wheels",
    "uni_to_wheels",
    "wheels_to_uni",
]
