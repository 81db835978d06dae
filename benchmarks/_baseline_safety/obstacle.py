"""Circular obstacles and the robot–obstacle collision CBF (method-notes §A.2, §A.5)."""

from __future__ import annotations

import numpy as np

from benchmarks._baseline_safety._braking import pair_hdot
from benchmarks._baseline_safety._pairs import PairBarrier, PairSpec
from benchmarks._baseline_safety.problem import KINDS
from benchmarks._baseline_safety.validation import check_scalar
from formation.safety.obstacle import Obstacle, ObstacleSet, obstacle_set

__all__ = ["Obstacle", "ObstacleBarrier", "ObstacleSet", "obstacle_set"]


class ObstacleBarrier(PairBarrier):
    """Robot–obstacle collision CBF, one row per (robot, obstacle) pair (method-notes §A.2).

    ``P_ij = p_i - q_j``, ``w_j = 0``, ``α_j = 0`` so ``A = α_i``; ``h = 2α_i(d - D_min) - v⊥²``
    with ``D_min = r_j + robot_radius + margin`` (§A.5) or a fixed ``d_min``.

    Parameters
    ----------
    robot_radius, margin : [m] of the §A.5 rule ``D_min = r + r_robot + δ``.
    d_min : fixed ``D_min`` [m] for every obstacle instead of the rule (None = rule).
    gain : ε(h) = gain·h [1/s].
    exact : exact Lie derivative (True) or the printed [22] eq. (29) (False).
    sample_time : [s] if given, sampled-data rows (two per pair) replace the continuous one.
    """

    kind = "obstacle"
    what = "obstacle"

    def __init__(
        self,
        robot_radius: float = 0.055,
        margin: float = 0.03,
        d_min: float | None = None,
        gain: float = 3.0,
        exact: bool = True,
        sample_time: float | None = None,
    ) -> None:
        self.sample_time = (
            None
            if sample_time is None
            else check_scalar("ObstacleBarrier sample_time", sample_time, low=0.0, low_open=True)
        )
        self._key: tuple[int, int] | None = None
        self.robot_radius = check_scalar("ObstacleBarrier robot_radius", robot_radius, low=0.0)
        self.margin = check_scalar("ObstacleBarrier margin", margin, low=0.0)
        self.d_min = (
            None
            if d_min is None
            else check_scalar("ObstacleBarrier d_min", d_min, low=0.0, low_open=True)
        )
        self.gain = check_scalar("ObstacleBarrier gain", gain, low=0.0, low_open=True)
        self.exact = bool(exact)

    def distances(self, obs: ObstacleSet) -> np.ndarray:
        """(M,) ``D_min`` per obstacle [m]."""
        if self.d_min is not None:
            return np.full(obs.size, self.d_min)
        return obs.radii + self.robot_radius + self.margin

    def _pairs(self, P, V, alpha, obs):
        N, M = P.shape[1], obs.size
        if self._key != (N, M):
            self._ij = (np.repeat(np.arange(N), M), np.tile(np.arange(M), N))
            self._key = (N, M)
        i, j = self._ij
        Pij = P[:, i] - obs.centers[:, j]
        Vij = V[:, i] - obs.velocities[:, j]
        return i, j, Pij, Vij, alpha[i], self.distances(obs)[j]

    def spec(self, n_robots: int, n_obstacles: int) -> PairSpec:
        """Every (robot, obstacle) pair, robot-major; ``D = r + robot_radius + margin``."""
        N, M = n_robots, n_obstacles
        i = np.repeat(np.arange(N), M)
        j = np.tile(np.arange(M), N)
        if self.d_min is not None:
            D0, Dr = self.d_min, 0.0
        else:
            D0, Dr = self.robot_radius + self.margin, 1.0
        return PairSpec.make(
            KINDS.index(self.kind), i, i, N + j, 1.0, 0.0, 1.0, D0, Dr, self.gain, other=j
        )

    def evaluate(self, P, V, U, alpha, obs: ObstacleSet) -> tuple[np.ndarray, np.ndarray]:
        """``(h, ḣ)`` per (robot, obstacle) pair for inputs ``U`` (2, N) (exact ḣ)."""
        i, _j, Pij, Vij, A, D = self._pairs(P, V, alpha, obs)
        h = 2.0 * A * (np.sqrt((Pij * Pij).sum(0)) - D) - ((Pij * Vij).sum(0)) ** 2 / (
            Pij * Pij
        ).sum(0)
        return h, pair_hdot(Pij, Vij, U[:, i], A, False)
