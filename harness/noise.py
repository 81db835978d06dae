"""Seeded noise models: pose-measurement noise and actuation noise on the wheel speeds.

Off by default (``Robotarium(noise=None)``), which keeps runs identical to the reference
simulator.  All draws come from the ``numpy.random.Generator`` the caller injects, so one seed
gives one run.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from formation.errors import ConfigError
from formation.validation import check_scalar, reject_unknown

__all__ = ["NoiseModel"]


@dataclass(frozen=True)
class NoiseModel:
    """Gaussian noise on what the robots report and on what their motors do.

    Parameters
    ----------
    position_std : float
        Std of the measured x and y [m] (the tracking system's error), ≥ 0.
    heading_std : float
        Std of the measured heading [rad], ≥ 0 (the result is wrapped to (−π, π]).
    wheel_std : float
        Std of the additive error on each wheel speed [rad/s], ≥ 0, applied after saturation;
        the noisy speeds are clipped again to the wheel limit (motors cannot exceed it).
    """

    position_std: float = 0.002
    heading_std: float = 0.01
    wheel_std: float = 0.2

    def __post_init__(self) -> None:
        for name in ("position_std", "heading_std", "wheel_std"):
            check_scalar(name, getattr(self, name), low=0.0)

    @classmethod
    def default(cls) -> NoiseModel:
        """The ``--noise`` model: 2 mm, 0.01 rad, 0.2 rad/s (1.6 % of the wheel limit)."""
        return cls()

    @classmethod
    def from_dict(cls, d: dict) -> NoiseModel:
        """Build from a mapping, rejecting unknown keys."""
        if not isinstance(d, dict):
            raise ConfigError(f"noise must be a mapping, got {type(d).__name__}")
        reject_unknown("NoiseModel", d, ("position_std", "heading_std", "wheel_std"))
        return cls(**d)

    def to_dict(self) -> dict:
        """The three standard deviations as a dict."""
        return asdict(self)

    def measure(self, poses: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Measured poses: ``poses + noise`` (a new ``(3, N)`` array, heading wrapped)."""
        n = poses.shape[1]
        out = poses.copy()
        if self.position_std > 0:
            out[:2] += rng.normal(0.0, self.position_std, (2, n))
        if self.heading_std > 0:
            th = out[2] + rng.normal(0.0, self.heading_std, n)
            out[2] = np.arctan2(np.sin(th), np.cos(th))
        return out

    def actuate(
        self, wheels: np.ndarray, max_wheel_velocity: float, rng: np.random.Generator
    ) -> np.ndarray:
        """Wheel speeds the motors deliver: ``wheels + noise`` clipped to ±φ̇_max, ``(2, N)``."""
        if self.wheel_std == 0:
            return wheels.copy()
        out = wheels + rng.normal(0.0, self.wheel_std, wheels.shape)
        return np.clip(out, -max_wheel_velocity, max_wheel_velocity, out=out)
