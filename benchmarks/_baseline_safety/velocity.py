"""Optional speed-limit rows (method-notes §D: the Robotarium caps speed at 0.2 m/s)."""

from __future__ import annotations

import numpy as np

from benchmarks._baseline_safety.obstacle import ObstacleSet
from benchmarks._baseline_safety.problem import BarrierRows
from benchmarks._baseline_safety.validation import check_scalar

__all__ = ["VelocityLimitBarrier"]


class VelocityLimitBarrier:
    """``h_m = v_f - n_mᵀ ṗ_i ≥ 0`` for the 8 face normals ``n_m`` of an octagon in the speed disc.

    The octagon's faces lie at ``v_f = v_max cos(π/8)``, so the octagon fits inside the disc
    ``‖ṗ_i‖ ≤ v_max``.  ``ḣ_m = -n_mᵀ u_i ≥ -gain·h_m`` gives the row ``n_mᵀ u_i ≤ gain·h_m``.
    With a control step Δt, ``gain·Δt ≤ 1`` keeps a sampled system inside the octagon.

    Parameters
    ----------
    v_max : speed limit [m/s]; gain [1/s].
    """

    kind = "velocity"

    def __init__(self, v_max: float, gain: float = 10.0) -> None:
        ang = np.arange(8) * (np.pi / 4.0)
        self.normals = np.stack([np.cos(ang), np.sin(ang)])
        v_max = check_scalar("VelocityLimitBarrier v_max", v_max, low=0.0, low_open=True)
        self.v_face = v_max * np.cos(np.pi / 8.0)
        self.gain = check_scalar("VelocityLimitBarrier gain", gain, low=0.0, low_open=True)

    def _terms(self, V):
        N = V.shape[1]
        m = np.tile(np.arange(8), N)
        i = np.repeat(np.arange(N), 8)
        n = self.normals[:, m]
        return i, m, n, self.v_face - (n * V[:, i]).sum(0)

    def rows(
        self,
        P: np.ndarray,
        V: np.ndarray,
        alpha: np.ndarray,
        obs: ObstacleSet,
        box: np.ndarray | None = None,
    ) -> BarrierRows:
        """Eight rows per robot."""
        i, m, n, h = self._terms(V)
        return BarrierRows.make(self.kind, i, i, 1.0, 0.0, n, self.gain * h, h, 1.0, other=m)

    def evaluate(self, P, V, U, alpha, obs=None) -> tuple[np.ndarray, np.ndarray]:
        """``(h, ḣ)`` per (robot, face) under inputs ``U`` (2, N)."""
        i, _m, n, h = self._terms(V)
        return h, -(n * U[:, i]).sum(0)
