"""A Robotarium-compatible experiment harness (V1 API, V2 names accepted) on a 2D pymunk arena.

Importing :mod:`harness` creates no figure and needs no display; pymunk and matplotlib are
imported only when a Robotarium uses physics or a figure.
"""

from harness.checks import ErrorChecker
from harness.noise import NoiseModel
from harness.obstacles import CircleObstacle, MovingCircleObstacle
from harness.robotarium import ARobotarium, Robotarium, RobotariumABC

__all__ = [
    "ARobotarium",
    "CircleObstacle",
    "ErrorChecker",
    "MovingCircleObstacle",
    "NoiseModel",
    "Robotarium",
    "RobotariumABC",
]
