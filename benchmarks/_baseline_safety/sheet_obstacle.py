"""Sheet–obstacle CBF through virtual agents on the formation polygon (method-notes §A.4)."""

from __future__ import annotations

import numpy as np

from benchmarks._baseline_safety._braking import pair_hdot
from benchmarks._baseline_safety._pairs import PairBarrier, PairSpec
from benchmarks._baseline_safety.obstacle import ObstacleSet
from benchmarks._baseline_safety.problem import KINDS
from benchmarks._baseline_safety.validation import check_int, check_scalar
from formation.errors import ShapeError

__all__ = ["SheetObstacleBarrier", "contour_edges"]


def contour_edges(contour: np.ndarray) -> np.ndarray:
    """(E, 2) edges ``(c_k, c_{k+1 mod n})`` of the closed polygon through ``contour``.

    A two-robot contour has one edge, a one-robot contour none.
    """
    c = np.asarray(contour, dtype=np.intp)
    if c.shape[0] < 2:
        return np.zeros((0, 2), dtype=np.intp)
    if c.shape[0] == 2:
        return c.reshape(1, 2)
    return np.stack([c, np.roll(c, -1)], axis=1)


class SheetObstacleBarrier(PairBarrier):
    """Virtual agents ``p_v = (1-ν)p_a + ν p_b`` on each polygon edge ``a → b`` (§A.4).

    Each virtual agent moves with ``ṗ_v = (1-ν)ṗ_a + νṗ_b`` and input ``u_v = (1-ν)u_a + νu_b``
    (ν fixed, evenly spaced ``ν_m = m/(n_e+1)``, m = 1..n_e — the inferred reading of [22]) and has
    braking bound ``α_v = (1-ν)α_a + να_b``.  Each (virtual agent, obstacle) pair gets the §A.2
    collision row with ``A = α_v``; its coefficient enters block ``a`` times ``1-ν`` and block
    ``b`` times ``ν``.  ``D_min = r + margin`` (§A.5) or a fixed ``d_min``.

    Parameters
    ----------
    edges : (E, 2) robot index pairs (polygon edges).
    per_edge : n_e, virtual agents per edge (>= 1).
    margin : δ [m]; ``d_min`` fixed D_min [m] (None: the rule); ``gain`` of ε(h) [1/s];
    exact : exact Lie derivative (True) or [22] eq. (29) as printed (False).
    sample_time : [s] if given, sampled-data rows (two per pair) replace the continuous one.
    """

    kind = "sheet_obstacle"
    what = "sheet"

    def __init__(
        self,
        edges: np.ndarray,
        per_edge: int = 4,
        margin: float = 0.03,
        d_min: float | None = None,
        gain: float = 3.0,
        exact: bool = True,
        sample_time: float | None = None,
    ) -> None:
        self.sample_time = (
            None
            if sample_time is None
            else check_scalar(
                "SheetObstacleBarrier sample_time", sample_time, low=0.0, low_open=True
            )
        )
        self._m: int | None = None
        per_edge = check_int("SheetObstacleBarrier per_edge", per_edge, low=1)
        arr = np.asarray(edges)
        if arr.size == 0:
            arr = np.zeros((0, 2), dtype=np.intp)
        if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.integer):
            raise ShapeError(
                f"SheetObstacleBarrier edges must be an (E, 2) integer array of robot pairs, got "
                f"an array of shape {arr.shape} and dtype {arr.dtype}"
            )
        edges = arr.astype(np.intp)
        nu = np.arange(1, per_edge + 1) / (per_edge + 1.0)
        # virtual agents in edge-major order
        self.a = np.repeat(edges[:, 0], per_edge)
        self.b = np.repeat(edges[:, 1], per_edge)
        self.nu = np.tile(nu, edges.shape[0])
        self.margin = check_scalar("SheetObstacleBarrier margin", margin, low=0.0)
        self.d_min = (
            None
            if d_min is None
            else check_scalar("SheetObstacleBarrier d_min", d_min, low=0.0, low_open=True)
        )
        self.gain = check_scalar("SheetObstacleBarrier gain", gain, low=0.0, low_open=True)
        self.exact = bool(exact)

    def positions(self, P: np.ndarray) -> np.ndarray:
        """(2, K) virtual-agent positions [m] (the same blend gives velocities and inputs)."""
        return P[:, self.a] * (1.0 - self.nu) + P[:, self.b] * self.nu

    def _pairs(self, P, V, alpha, obs):
        K, M = self.a.shape[0], obs.size
        if self._m != M:
            k = np.repeat(np.arange(K), M)
            self._j = np.tile(np.arange(M), K)
            self._abn = (self.a[k], self.b[k], self.nu[k])
            self._m = M
        j = self._j
        a, b, nu = self._abn
        Pkj = P[:, a] * (1.0 - nu) + P[:, b] * nu - obs.centers[:, j]
        Vkj = V[:, a] * (1.0 - nu) + V[:, b] * nu - obs.velocities[:, j]
        A = alpha[a] * (1.0 - nu) + alpha[b] * nu
        D = (
            np.full(j.shape[0], self.d_min)
            if self.d_min is not None
            else obs.radii[j] + self.margin
        )
        return a, b, nu, j, Pkj, Vkj, A, D

    def spec(self, n_robots: int, n_obstacles: int) -> PairSpec:
        """Every (virtual agent, obstacle) pair, agent-major; ``D = r + margin``."""
        K, M = self.a.shape[0], n_obstacles
        k = np.repeat(np.arange(K), M)
        j = np.tile(np.arange(M), K)
        nu = self.nu[k]
        D0, Dr = (self.d_min, 0.0) if self.d_min is not None else (self.margin, 1.0)
        return PairSpec.make(
            KINDS.index(self.kind),
            self.a[k],
            self.b[k],
            n_robots + j,
            1.0 - nu,
            nu,
            1.0,
            D0,
            Dr,
            self.gain,
            other=j,
            nu=nu,
        )

    def evaluate(self, P, V, U, alpha, obs: ObstacleSet) -> tuple[np.ndarray, np.ndarray]:
        """``(h, ḣ)`` per (virtual agent, obstacle) pair under inputs ``U`` (2, N)."""
        a, b, nu, _j, Pkj, Vkj, A, D = self._pairs(P, V, alpha, obs)
        d = np.sqrt((Pkj * Pkj).sum(0))
        h = 2.0 * A * (d - D) - ((Pkj * Vkj).sum(0) / d) ** 2
        Ukj = U[:, a] * (1.0 - nu) + U[:, b] * nu
        return h, pair_hdot(Pkj, Vkj, Ukj, A, False)
