"""The safety QP as data: barrier rows with metadata, and the assembled problem (method-notes §A.6).

The QP over the stacked input ``x = [u_1x, u_1y, …, u_Nx, u_Ny]`` (``x = U.ravel(order="F")``) is

    minimize ½ xᵀ P x + qᵀ x   subject to   G x ≤ h,   lb ≤ x ≤ ub,

with ``P = I``, ``q = -u_f`` (the same minimizer as ``Σ_i ‖u_i - u_f,i‖²``) and the box
``|u_i| ≤ α_i`` per component.  Every CBF row couples at most two robots, so rows are kept in a
compact form (two weighted 2-vectors) and the dense ``G`` is materialized only when asked for.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["KINDS", "BarrierRows", "RowInfo", "SafetyProblem"]

#: Row kinds, in the order the filter stacks them.
KINDS = ("collision", "obstacle", "sheet_obstacle", "overstretch", "arena", "velocity")


def _vec(value, k: int) -> np.ndarray:
    """A float (k,) array from a scalar or an array of k values."""
    if isinstance(value, np.ndarray) and value.ndim == 1:
        return value
    return np.full(k, float(value))


def stacked_values(C: np.ndarray, cols: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Row values ``ca·x_a + cb·x_b`` from the stacked coefficients ``C = [ca; cb]`` (4, m), their
    columns ``cols`` (4, m) in the stacked input ``x`` (2N,): the products
    ``ca_x x_a,x + ca_y x_a,y + cb_x x_b,x + cb_y x_b,y`` summed left to right, as
    :meth:`SafetyProblem.lhs` sums them (the same numbers bit for bit)."""
    t = C * x[cols]
    out = t[0] + t[1]
    out += t[2]
    out += t[3]
    return out


@dataclass(frozen=True)
class BarrierRows:
    """Rows ``(wa·c)ᵀ u_a + (wb·c)ᵀ u_b ≤ rhs`` contributed by one barrier (k rows).

    Attributes
    ----------
    kind : (k,) int8 codes into :data:`KINDS`.
    a, b : (k,) robot indices of the two input blocks (``b == a`` with ``wb == 0`` when a row
        involves one robot only).
    wa, wb : (k,) block weights: ``1, -1`` for a robot pair (``U_ij = u_i - u_j``), ``1, 0`` for
        robot–obstacle/wall, ``1 - ν, ν`` for a virtual agent on edge ``a → b``.
    coef : (2, k) coefficient of the relative input.
    rhs : (k,) right-hand side.
    h : (k,) barrier value of each row.
    scale : (k,) positive factor with ``row·u - rhs = -scale·(ḣ + ε(h))``.
    other : (k,) obstacle, wall or direction index (-1 for robot pairs).
    nu : (k,) virtual-agent position ν on its edge (NaN for other rows).
    """

    kind: np.ndarray
    a: np.ndarray
    b: np.ndarray
    wa: np.ndarray
    wb: np.ndarray
    coef: np.ndarray
    rhs: np.ndarray
    h: np.ndarray
    scale: np.ndarray
    other: np.ndarray
    nu: np.ndarray

    @property
    def size(self) -> int:
        return int(self.rhs.shape[0])

    @staticmethod
    def make_sampled(kind, a, b, wa, wb, coef2, rhs2, h, other=None, nu=None) -> BarrierRows:
        """Rows of a sampled-data barrier: two rows (lower, upper bound) per pair, k pairs."""
        k = h.shape[0]
        wa = _vec(wa, k)
        wb = _vec(wb, k)
        other = np.full(k, -1, dtype=np.intp) if other is None else np.asarray(other, np.intp)
        nu = np.full(k, np.nan) if nu is None else _vec(nu, k)
        two = np.concatenate
        return BarrierRows.make(
            kind,
            two([a, a]),
            two([b, b]),
            two([wa, wa]),
            two([wb, wb]),
            coef2,
            rhs2,
            two([h, h]),
            np.nan,
            two([other, other]),
            two([nu, nu]),
        )

    @staticmethod
    def make(kind, a, b, wa, wb, coef, rhs, h, scale, other=None, nu=None) -> BarrierRows:
        """Build rows, broadcasting scalar weights and filling absent ``other``/``nu``."""
        k = rhs.shape[0]
        if isinstance(kind, str):
            kind = np.full(k, KINDS.index(kind), dtype=np.int8)
        a = np.asarray(a, dtype=np.intp)
        b = np.asarray(b, dtype=np.intp)
        return BarrierRows(
            kind=kind,
            a=a,
            b=b,
            wa=_vec(wa, k),
            wb=_vec(wb, k),
            coef=coef,
            rhs=rhs,
            h=h,
            scale=_vec(scale, k),
            other=np.full(k, -1, dtype=np.intp) if other is None else np.asarray(other, np.intp),
            nu=np.full(k, np.nan) if nu is None else _vec(nu, k),
        )


@dataclass
class RowInfo:
    """Per-row metadata of an assembled problem (m rows).

    ``kind[r]`` names the barrier; ``robots[r] = (a, b)`` the robots whose inputs appear (``b`` is
    -1 for single-robot rows; for a virtual agent the two end robots of its edge); ``other[r]`` the
    obstacle / wall / direction index or -1; ``nu[r]`` the virtual agent's ν or NaN.
    """

    kind_code: np.ndarray
    robots: np.ndarray
    other: np.ndarray
    nu: np.ndarray

    @property
    def kind(self) -> np.ndarray:
        """(m,) row kind names (strings from :data:`KINDS`)."""
        return np.asarray(KINDS, dtype=object)[self.kind_code]

    def __len__(self) -> int:
        return int(self.kind_code.shape[0])

    def of(self, kind: str) -> np.ndarray:
        """Row indices of one barrier kind."""
        return np.flatnonzero(self.kind_code == KINDS.index(kind))


@dataclass
class SafetyProblem:
    """One control cycle's safety QP (method-notes §A.6) with per-row metadata.

    ``P`` (n, n) with ``n = 2N``, ``q`` (n,), ``h`` (m,), ``lb, ub`` (n,) follow the qpsolvers
    convention; ``G`` (m, n) is built on first access.  ``barrier`` (m,) holds each row's barrier
    value, ``rows`` its metadata, ``scale`` (m,) the factor of ``Gx - h = -scale·(ḣ + ε(h))``.
    ``candidate`` (m,) marks rows that can be active somewhere in the box (the others hold for every
    admissible input and are left out of the solver call without changing its solution).
    ``alpha`` (N,) is the box bound [m/s²] and ``velocity`` (2, N) the robots' velocities [m/s]
    (the brake fallback needs them).
    """

    n_robots: int
    P: np.ndarray
    q: np.ndarray
    h: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    barrier: np.ndarray
    scale: np.ndarray
    rows: RowInfo
    candidate: np.ndarray
    _a: np.ndarray = field(repr=False)
    _b: np.ndarray = field(repr=False)
    _ca: np.ndarray = field(repr=False)
    _cb: np.ndarray = field(repr=False)
    _G: np.ndarray | None = field(default=None, repr=False)
    alpha: np.ndarray | None = None
    velocity: np.ndarray | None = None
    build_time_s: float = 0.0
    #: (m,) bool: soft rows (sheet–obstacle, overstretch, speed), relaxed first; None: all hard.
    soft: np.ndarray | None = None
    #: (2, N) the backup input (brake along the velocity), None for the continuous forms.
    backup: np.ndarray | None = None
    #: position [m] and velocity [m/s] at the sample, for the exact discrete check.
    position: np.ndarray | None = None
    #: private data of the exact discrete check (backup form).
    _check: dict | None = field(default=None, repr=False)
    #: (4, m) the stacked coefficients ``[ca; cb]`` and (4, m) their columns in ``x``
    #: ``[2a, 2a + 1, 2b, 2b + 1]`` (set by the filter; :meth:`values`).
    _C: np.ndarray | None = field(default=None, repr=False)
    _cols: np.ndarray | None = field(default=None, repr=False)

    @property
    def hard(self) -> np.ndarray:
        """(m,) bool: the hard rows (robot–robot, obstacle, arena)."""
        if self.soft is None:
            return np.ones(self.h.shape[0], dtype=bool)
        return ~self.soft

    @property
    def worst_hard_h(self) -> float:
        """Smallest barrier value of the hard rows (``inf`` with none)."""
        hb = self.barrier[self.hard]
        return float(hb.min()) if hb.size else float("inf")

    @property
    def G(self) -> np.ndarray:
        """(m, 2N) dense constraint matrix of all rows."""
        if self._G is None:
            self._G = self.dense_rows(np.arange(self.h.shape[0]))
        return self._G

    def dense_rows(self, idx: np.ndarray) -> np.ndarray:
        """Dense rows ``idx`` of ``G`` as a (len(idx), 2N) array."""
        n = 2 * self.n_robots
        k = idx.shape[0]
        G = np.zeros((k, n))
        r = np.arange(k)
        a = 2 * self._a[idx]
        b = 2 * self._b[idx]
        ca = self._ca[:, idx]
        cb = self._cb[:, idx]
        G[r, a] = ca[0]
        G[r, a + 1] = ca[1]
        two = cb[0] != 0.0
        two |= cb[1] != 0.0
        G[r[two], b[two]] += cb[0, two]
        G[r[two], b[two] + 1] += cb[1, two]
        return G

    def lhs(self, U: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """Row values ``G x`` for an input ``U`` (2, N), without forming ``G``."""
        a, b, ca, cb = self._a, self._b, self._ca, self._cb
        if idx is not None:
            a, b, ca, cb = a[idx], b[idx], ca[:, idx], cb[:, idx]
        Ua = U[:, a]
        Ub = U[:, b]
        return ca[0] * Ua[0] + ca[1] * Ua[1] + cb[0] * Ub[0] + cb[1] * Ub[1]

    def values(self, x: np.ndarray) -> np.ndarray:
        """Row values ``G x`` of every row for a stacked input ``x`` (2N,) (``x =
        U.ravel(order="F")``): the same numbers as :meth:`lhs` (the same products, summed in
        the same order), from one gather of ``x``."""
        if self._C is None or self._cols is None:
            return self.lhs(x.reshape(self.n_robots, 2).T)
        return stacked_values(self._C, self._cols, x)

    def arrays(self, only_candidates: bool = True) -> tuple[np.ndarray, ...]:
        """``(P, q, G, h, lb, ub)`` for a solver call (candidate rows only by default)."""
        if only_candidates:
            idx = np.flatnonzero(self.candidate)
            return self.P, self.q, self.dense_rows(idx), self.h[idx], self.lb, self.ub
        return self.P, self.q, self.G, self.h, self.lb, self.ub
