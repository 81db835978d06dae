"""Deformable sheets driven by grasp points: mesh, mass-spring-damper (3D) and ARAP (3D).

Both models share one interface: ``sheet.update(grasp_xy (2, N), dt) -> nodes (3, M)``, with
``sheet.rest_grasp_xy (2, N)`` (the undeformed grasp points centred at the origin, counter-
clockwise around the contour) and ``sheet.rest_nodes (3, M)``. They depend on numpy and scipy
only.
"""

from . import metrics
from .arap import ArapSheet, arap_weights, best_rotations
from .mass_spring import MAX_STIFFNESS, SPRING_TYPES, MassSpringSheet, sheet_springs
from .mesh import GRASP_LAYOUTS, SheetMesh, polygon_mesh, rectangle_mesh
from .metrics import (
    formation_polygon,
    max_stretch_ratio,
    min_distance_to_centers,
    min_distance_to_circles,
    sag,
)

__all__ = [
    "GRASP_LAYOUTS",
    "MAX_STIFFNESS",
    "SPRING_TYPES",
    "ArapSheet",
    "MassSpringSheet",
    "SheetMesh",
    "arap_weights",
    "best_rotations",
    "formation_polygon",
    "max_stretch_ratio",
    "metrics",
    "min_distance_to_centers",
    "min_distance_to_circles",
    "polygon_mesh",
    "rectangle_mesh",
    "sag",
    "sheet_springs",
]
