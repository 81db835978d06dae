"""CBF safety filter for double-integrator robots (method-notes §A, ref. [22] Sect. IV).

Imports numpy only; QP solvers are imported when first used.
"""

from formation.safety.arena import ArenaBarrier
from formation.safety.collision import RobotCollisionBarrier
from formation.safety.filter import CBF_FORMS, DEFAULTS, POLICIES, SafetyFilter, SafetyResult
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
    "ObstacleSet",
    "OverstretchBarrier",
    "QPSolver",
    "RobotCollisionBarrier",
    "RowInfo",
    "SafetyFilter",
    "SafetyProblem",
    "SafetyResult",
    "SheetObstacleBarrier",
    "VelocityLimitBarrier",
    "contour_edges",
    "cvxopt_qp",
    "make_solver",
    "obstacle_set",
]
