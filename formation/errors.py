"""The project's exception hierarchy (one root, :class:`HarnessError`).

It lives in ``formation`` because ``formation`` is the one package that every other part either
imports or is bundled with (exports copy it next to a testbed script that has no ``harness``);
``harness.errors`` re-exports the same classes.  Every subclass also inherits the builtin that
matches its meaning, so ``except ValueError`` keeps working for callers that do not know the
project.  Messages name the argument, the value received and what was expected.
"""

from __future__ import annotations

__all__ = [
    "CallOrderError",
    "ConfigError",
    "DivergenceError",
    "ExportError",
    "FormationError",
    "HarnessError",
    "HarnessWarning",
    "InfeasibleSafetyQP",
    "NonFiniteError",
    "RangeError",
    "RobotIdError",
    "ShapeError",
    "SolverError",
    "UnknownOptionError",
]


class HarnessError(Exception):
    """Root of every error this project raises on purpose."""


class ConfigError(HarnessError, ValueError):
    """A configuration value (file, key or keyword option) is invalid."""


class UnknownOptionError(HarnessError, TypeError):
    """A keyword option or config key that does not exist (the message suggests the closest)."""


class ShapeError(HarnessError, ValueError):
    """An array argument has the wrong shape."""


class NonFiniteError(HarnessError, ValueError):
    """An array argument contains NaN or infinity."""


class RangeError(HarnessError, ValueError):
    """A scalar argument lies outside its allowed range."""


class RobotIdError(HarnessError, IndexError):
    """A robot index is out of range."""


class CallOrderError(HarnessError, RuntimeError):
    """An API call out of the order the Robotarium requires (``step()`` before ``get_poses()``)."""


class FormationError(HarnessError, ValueError):
    """A formation is degenerate (scale s <= 0, coincident robots, ...)."""


class SolverError(HarnessError, RuntimeError):
    """A QP solver is unknown, unavailable or failed for a reason other than infeasibility."""


class InfeasibleSafetyQP(HarnessError, RuntimeError):
    """The CBF safety QP has no solution; ``problem`` holds the QP data that failed."""

    def __init__(self, message: str, problem: object = None) -> None:
        super().__init__(message)
        self.problem = problem


class DivergenceError(HarnessError, FloatingPointError):
    """A simulation produced non-finite or exploding state."""


class ExportError(HarnessError, ValueError):
    """An experiment cannot be exported for the real testbed."""


class HarnessWarning(UserWarning):
    """Warnings this project emits (tests turn them into errors unless expected)."""
