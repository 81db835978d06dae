"""Overstretching CBF between linked robots (method-notes §A.3; [22] eq. (34), exact form)."""

from __future__ import annotations

import numpy as np

from benchmarks._baseline_safety._braking import pair_hdot
from benchmarks._baseline_safety._pairs import PairBarrier, PairSpec
from benchmarks._baseline_safety.problem import KINDS
from benchmarks._baseline_safety.validation import as_array, check_scalar
from formation.errors import RangeError, ShapeError

__all__ = ["OverstretchBarrier"]


class OverstretchBarrier(PairBarrier):
    """``h'_ij = 2(α_i + α_j)(D_max,ij - ‖p_i - p_j‖) - v⊥²`` for each link (§A.3).

    Parameters
    ----------
    links : (L, 2) int robot pairs held under ``d_max``.
    d_max : (L,) D_max per link [m].
    gain : ε'(h') = gain·h' [1/s] ([22]: 1).
    exact : exact Lie derivative (True) or the printed [22] eq. (34) (False).
    sample_time : [s] if given, sampled-data rows (two per link) replace the continuous one.
    """

    kind = "overstretch"
    what = "overstretch"

    def __init__(
        self,
        links: np.ndarray,
        d_max: np.ndarray,
        gain: float = 1.0,
        exact: bool = True,
        sample_time: float | None = None,
    ):
        arr = np.asarray(links)
        if arr.size == 0:
            arr = np.zeros((0, 2), dtype=np.intp)
        if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.integer):
            raise ShapeError(
                f"OverstretchBarrier links must be an (L, 2) integer array of robot pairs, got an "
                f"array of shape {arr.shape} and dtype {arr.dtype}"
            )
        L = arr.shape[0]
        dm = as_array("OverstretchBarrier d_max", d_max)
        if dm.ndim > 1 or (dm.ndim == 1 and dm.shape[0] != L):
            raise ShapeError(
                f"OverstretchBarrier d_max must be a scalar or have one entry per link ({L}), "
                f"got shape {dm.shape}"
            )
        if np.any(dm <= 0.0):
            raise RangeError(f"OverstretchBarrier d_max must be > 0 [m], got {dm}")
        self.i = arr[:, 0].astype(np.intp)
        self.j = arr[:, 1].astype(np.intp)
        self.d_max = np.broadcast_to(dm, (L,)).copy()
        self.gain = check_scalar("OverstretchBarrier gain", gain, low=0.0, low_open=True)
        self.exact = bool(exact)
        self.sample_time = (
            None
            if sample_time is None
            else check_scalar("OverstretchBarrier sample_time", sample_time, low=0.0, low_open=True)
        )

    def spec(self, n_robots: int, n_obstacles: int = 0) -> PairSpec:
        """One pair per link, ``D = D_max`` and sign -1 (keep ``d ≤ D``)."""
        return PairSpec.make(
            KINDS.index(self.kind),
            self.i,
            self.j,
            n_robots + n_obstacles,
            1.0,
            -1.0,
            -1.0,
            self.d_max,
            0.0,
            self.gain,
        )

    def evaluate(self, P, V, U, alpha, obs=None) -> tuple[np.ndarray, np.ndarray]:
        """``(h', ḣ')`` per link under inputs ``U`` (2, N) (exact ḣ')."""
        i, j = self.i, self.j
        Pij, Vij = P[:, i] - P[:, j], V[:, i] - V[:, j]
        A = alpha[i] + alpha[j]
        d = np.sqrt((Pij * Pij).sum(0))
        h = 2.0 * A * (self.d_max - d) - ((Pij * Vij).sum(0) / d) ** 2
        return h, pair_hdot(Pij, Vij, U[:, i] - U[:, j], A, True)
