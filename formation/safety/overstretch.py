"""Overstretching CBF between linked robots (method-notes §A.3; [22] eq. (34), exact form)."""

from __future__ import annotations

import numpy as np

from formation.safety._braking import pair_hdot, pair_terms, sampled_pair_rows
from formation.safety.obstacle import ObstacleSet
from formation.safety.problem import BarrierRows

__all__ = ["OverstretchBarrier"]


class OverstretchBarrier:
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

    def __init__(
        self,
        links: np.ndarray,
        d_max: np.ndarray,
        gain: float = 1.0,
        exact: bool = True,
        sample_time: float | None = None,
    ):
        links = np.asarray(links, dtype=np.intp).reshape(-1, 2)
        self.i = links[:, 0].copy()
        self.j = links[:, 1].copy()
        self.d_max = np.broadcast_to(np.asarray(d_max, dtype=float), (links.shape[0],)).copy()
        self.gain = float(gain)
        self.exact = bool(exact)
        self.sample_time = None if sample_time is None else float(sample_time)

    def rows(
        self,
        P: np.ndarray,
        V: np.ndarray,
        alpha: np.ndarray,
        obs: ObstacleSet,
        box: np.ndarray | None = None,
    ) -> BarrierRows:
        """One row per link, with ``U_ij = u_i - u_j``."""
        i, j = self.i, self.j
        A = alpha[i] + alpha[j]
        if self.sample_time is not None:
            box = alpha if box is None else box
            h, coef, rhs = sampled_pair_rows(
                P[:, i] - P[:, j],
                V[:, i] - V[:, j],
                A,
                self.d_max,
                self.gain,
                self.sample_time,
                True,
                "overstretch",
                np.sqrt(2.0) * (box[i] + box[j]),
            )
            return BarrierRows.make_sampled(self.kind, i, j, 1.0, -1.0, coef, rhs, h)
        h, coef, rhs, scale = pair_terms(
            P[:, i] - P[:, j],
            V[:, i] - V[:, j],
            A,
            self.d_max,
            self.gain,
            self.exact,
            True,
            "overstretch",
        )
        return BarrierRows.make(self.kind, i, j, 1.0, -1.0, coef, rhs, h, scale)

    def evaluate(self, P, V, U, alpha, obs=None) -> tuple[np.ndarray, np.ndarray]:
        """``(h', ḣ')`` per link under inputs ``U`` (2, N) (exact ḣ')."""
        i, j = self.i, self.j
        Pij, Vij = P[:, i] - P[:, j], V[:, i] - V[:, j]
        A = alpha[i] + alpha[j]
        d = np.sqrt((Pij * Pij).sum(0))
        h = 2.0 * A * (self.d_max - d) - ((Pij * Vij).sum(0) / d) ** 2
        return h, pair_hdot(Pij, Vij, U[:, i] - U[:, j], A, True)
