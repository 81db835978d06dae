"""CBF safety filter for double-integrator robots (method-notes §A, ref. [22] Sect. IV).

Imports numpy only (scipy's cKDTree when a sensing radius applies); QP solvers are imported
when first used.  Default form: stopping-ball barriers with a braking backup
(:mod:`formation.safety.backup`, docs/safety.md).
"""

from formation.safety.arena import ArenaBarrier
from formation.safety.collision import RobotCollisionBarrier
from formation.safety.filter import (
    CBF_FORMS,
    DEFAULTS,
    POLICIES,
    ObstacleMarginError,
    SafetyFilter,
    SafetyResult,
    SensingRadiusError,
    prepare_kernels,
)
from formation.safety.obstacle import Obstacle, ObstacleBarrier, ObstacleSet, obstacle_set
from formation.safety.overstretch import OverstretchBarrier
from formation.safety.problem import KINDS, BarrierRows, RowInfo, SafetyProblem
from formation.safety.sheet_obstacle import SheetObstacleBarrier, contour_edges
from formation.safety.solvers import SOLVERS, QPSolver, cvxopt_qp, make_solver
from formation.safety.velocity import VelocityLimitBarrier

__all__ = [
    "CBF_FORMS",
    "DEFAULTS",
    "KINDS",
    "POLICIES",
    "SOLVERS",
    "ArenaBarrier",
    "BarrierRows",
    "Obstacle",
    "ObstacleBarrier",
    "ObstacleMarginError",
    "ObstacleSet",
    "OverstretchBarrier",
    "QPSolver",
    "RobotCollisionBarrier",
    "RowInfo",
    "SafetyFilter",
    "SafetyProblem",
    "SafetyResult",
    "SensingRadiusError",
    "SheetObstacleBarrier",
    "VelocityLimitBarrier",
    "contour_edges",
    "cvxopt_qp",
    "make_solver",
    "obstacle_set",
    "prepare_kernels",
]
