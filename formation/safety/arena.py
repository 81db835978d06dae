"""Arena-boundary CBF: each wall as a static obstacle plane (braking-distance form of §A.2)."""

from __future__ import annotations

import numpy as np

from formation.errors import RangeError
from formation.safety._braking import sampled_bounds
from formation.safety.obstacle import ObstacleSet
from formation.safety.problem import BarrierRows
from formation.validation import as_array, check_scalar

__all__ = ["ArenaBarrier"]

# Outward normals of the walls x >= x_min, x <= x_max, y >= y_min, y <= y_max.
_NORMALS = np.array([[-1.0, 1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 1.0]])


def check_arena_room(bounds: tuple, margin: float, name: str, margin_name: str) -> None:
    """Raise :class:`~formation.errors.RangeError` when ``bounds`` (x_min, x_max, y_min, y_max)
    [m] leave no room inside ``margin`` [m] from every wall."""
    x0, x1, y0, y1 = bounds
    if min(x1 - x0, y1 - y0) <= 2.0 * margin:
        raise RangeError(
            f"{name} = {tuple(bounds)} leaves no room inside {margin_name} = {margin} m from every "
            f"wall: expected an arena wider and taller than 2 × {margin_name} = {2.0 * margin} m"
        )


class ArenaBarrier:
    """Wall CBF ``h = 2α_i (δ_w - D_w) - v⊥²`` for each robot and each of the four walls.

    For a wall with outward normal n and offset s (the wall is ``nᵀp = s``), the distance is
    ``δ_w = s - nᵀp_i``, its rate ``v⊥ = -nᵀṗ_i`` and ``v̇⊥ = -nᵀu_i`` exactly (a plane has no
    tangential term).  The wall is a static body with ``α = 0``, so as in §A.2 ``A = α_i``.
    ``ḣ = 2α_i v⊥ + 2v⊥ nᵀu_i ≥ -gain·h`` gives, halved, the row
    ``-v⊥ nᵀ u_i ≤ α_i v⊥ + (gain/2) h``.

    Parameters
    ----------
    bounds : (x_min, x_max, y_min, y_max) [m].
    margin : D_w, distance kept from every wall [m].
    gain : ε(h) = gain·h [1/s].
    sample_time : [s] if given, the zero-order-hold rows ``lo ≤ -nᵀu_i ≤ hi`` of
        :func:`~formation.safety._braking.sampled_bounds` (exact for a wall) replace the
        continuous one.
    """

    kind = "arena"

    def __init__(
        self, bounds, margin: float = 0.055, gain: float = 3.0, sample_time: float | None = None
    ) -> None:
        self.sample_time = (
            None
            if sample_time is None
            else check_scalar("ArenaBarrier sample_time", sample_time, low=0.0, low_open=True)
        )
        self._n: int | None = None
        x0, x1, y0, y1 = as_array("ArenaBarrier bounds", bounds, (4,))
        if not (x0 < x1 and y0 < y1):
            raise RangeError(
                "ArenaBarrier bounds must be (x_min, x_max, y_min, y_max) with x_min < x_max and "
                f"y_min < y_max, got {(float(x0), float(x1), float(y0), float(y1))}"
            )
        self.offsets = np.array([-x0, x1, -y0, y1])
        self.margin = check_scalar("ArenaBarrier margin", margin, low=0.0)
        check_arena_room(
            (float(x0), float(x1), float(y0), float(y1)),
            self.margin,
            "ArenaBarrier bounds",
            "margin",
        )
        self.gain = check_scalar("ArenaBarrier gain", gain, low=0.0, low_open=True)

    def _terms(self, P, V, alpha):
        N = P.shape[1]
        if self._n != N:
            w = np.tile(np.arange(4), N)  # robot-major: 4 walls per robot
            self._iwn = (np.repeat(np.arange(N), 4), w, _NORMALS[:, w], self.offsets[w])
            self._n = N
        i, w, n, off = self._iwn
        dist = off - (n * P[:, i]).sum(0)
        vperp = -(n * V[:, i]).sum(0)
        A = alpha[i]
        h = 2.0 * A * (dist - self.margin) - vperp * vperp
        return i, w, n, vperp, A, h

    def rows(
        self,
        P: np.ndarray,
        V: np.ndarray,
        alpha: np.ndarray,
        obs: ObstacleSet,
        box: np.ndarray | None = None,
    ) -> BarrierRows:
        """Four rows per robot (walls in the order x_min, x_max, y_min, y_max)."""
        i, w, n, vperp, A, h = self._terms(P, V, alpha)
        if self.sample_time is not None:
            # x = δ_w - D_w, ẋ = v⊥, ẍ = -nᵀu exactly: lo ≤ -nᵀu ≤ hi
            lo, hi = sampled_bounds(vperp, h, A, self.gain, self.sample_time)
            coef = np.concatenate([n, -n], axis=1)
            rhs = np.concatenate([-lo, hi])
            return BarrierRows.make_sampled(self.kind, i, i, 1.0, 0.0, coef, rhs, h, other=w)
        rhs = A * vperp + 0.5 * self.gain * h
        return BarrierRows.make(self.kind, i, i, 1.0, 0.0, -vperp * n, rhs, h, 0.5, other=w)

    def evaluate(self, P, V, U, alpha, obs=None) -> tuple[np.ndarray, np.ndarray]:
        """``(h, ḣ)`` per (robot, wall) under inputs ``U`` (2, N)."""
        i, _w, n, vperp, A, h = self._terms(P, V, alpha)
        return h, 2.0 * A * vperp + 2.0 * vperp * (n * U[:, i]).sum(0)
