"""Robot–robot collision CBF (method-notes §A.2; [22] eq. (29) with the exact Lie derivative)."""

from __future__ import annotations

import numpy as np

from benchmarks._baseline_safety._braking import pair_hdot
from benchmarks._baseline_safety._pairs import PairBarrier, PairSpec
from benchmarks._baseline_safety.problem import KINDS
from benchmarks._baseline_safety.validation import check_int, check_scalar

__all__ = ["RobotCollisionBarrier"]

_PAIRS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _all_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Cached ``np.triu_indices(n, 1)``: every robot pair once, ``i < j``."""
    pairs = _PAIRS.get(n)
    if pairs is None:
        pairs = np.triu_indices(n, 1)
        _PAIRS[n] = pairs
    return pairs


class RobotCollisionBarrier(PairBarrier):
    """``h_ij = 2(α_i + α_j)(‖p_i - p_j‖ - D_min) - v⊥²`` for robot pairs ``i < j`` (§A.2).

    Parameters
    ----------
    d_min : D_min [m].
    gain : ε(h) = gain·h [1/s] ([22]: 3).
    exact : exact Lie derivative (True) or the printed [22] eq. (29) (False).
    sensing_radius : [m]; with at least ``sensing_from`` robots only pairs closer than this get
        rows (None: all pairs).
    sensing_from : robot count from which the sensing radius applies (issue: 20).
    sample_time : [s] if given, the sampled-data rows of
        :func:`~formation.safety._braking.sampled_pair_rows` replace the continuous one.
    """

    kind = "collision"
    what = "robot collision"

    def __init__(
        self,
        d_min: float,
        gain: float = 3.0,
        exact: bool = True,
        sensing_radius: float | None = None,
        sensing_from: int = 20,
        sample_time: float | None = None,
    ) -> None:
        self.d_min = check_scalar("RobotCollisionBarrier d_min", d_min, low=0.0, low_open=True)
        self.gain = check_scalar("RobotCollisionBarrier gain", gain, low=0.0, low_open=True)
        self.exact = bool(exact)
        self.sensing_radius = (
            None
            if sensing_radius is None
            else check_scalar(
                "RobotCollisionBarrier sensing_radius", sensing_radius, low=0.0, low_open=True
            )
        )
        self.sensing_from = check_int("RobotCollisionBarrier sensing_from", sensing_from, low=2)
        self.sample_time = (
            None
            if sample_time is None
            else check_scalar(
                "RobotCollisionBarrier sample_time", sample_time, low=0.0, low_open=True
            )
        )

    def pairs(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Robot pairs ``(i, j)``, ``i < j``, that get rows at positions ``P`` (2, N)."""
        N = P.shape[1]
        i, j = _all_pairs(N)
        if self.sensing_radius is not None and N >= self.sensing_from:
            dx = P[0, i] - P[0, j]
            dy = P[1, i] - P[1, j]
            near = dx * dx + dy * dy <= self.sensing_radius**2
            i, j = i[near], j[near]
        return i, j

    def _sensing_radius(self, n_robots: int) -> float | None:
        return self.sensing_radius if n_robots >= self.sensing_from else None

    def spec(self, n_robots: int, n_obstacles: int = 0) -> PairSpec:
        """Every robot pair ``i < j`` (``np.triu_indices``); the sensing radius is applied later."""
        i, j = _all_pairs(n_robots)
        return PairSpec.make(
            KINDS.index(self.kind),
            i,
            j,
            n_robots + n_obstacles,
            1.0,
            -1.0,
            1.0,
            self.d_min,
            0.0,
            self.gain,
            sensed=True,
        )

    def evaluate(self, P, V, U, alpha, obs=None) -> tuple[np.ndarray, np.ndarray]:
        """``(h, ḣ)`` for the sensed pairs under inputs ``U`` (2, N) (exact ḣ)."""
        i, j = self.pairs(P)
        Pij, Vij = P[:, i] - P[:, j], V[:, i] - V[:, j]
        A = alpha[i] + alpha[j]
        d = np.sqrt((Pij * Pij).sum(0))
        h = 2.0 * A * (d - self.d_min) - ((Pij * Vij).sum(0) / d) ** 2
        return h, pair_hdot(Pij, Vij, U[:, i] - U[:, j], A, False)
