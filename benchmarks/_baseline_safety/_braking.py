"""Shared braking-distance pair terms of the collision and overstretch CBFs (method-notes §A.2–A.3).

Private helper: every pairwise barrier (robot–robot, robot–obstacle, virtual agent–obstacle,
overstretch) has the same structure, so the vectorized formula lives here once.
"""

from __future__ import annotations

import numpy as np

from formation.errors import FormationError

_TINY = 1e-12


def pair_terms(
    Pij: np.ndarray,
    Vij: np.ndarray,
    A: np.ndarray,
    D: np.ndarray,
    gain: float | np.ndarray,
    exact: bool,
    stretch: bool | np.ndarray,
    what: str,
) -> tuple[np.ndarray, ...]:
    """Barrier value and linear CBF row for k body pairs (method-notes §A.2 / §A.3).

    Collision (``stretch=False``, §A.2): ``h = 2A (d - D) - v⊥²`` and the row
    ``v⊥ Pᵀ U ≤ A Pᵀ Ṗ - v⊥(‖Ṗ‖² - v⊥²) + (d/2) gain·h`` ([22] eq. (29) with the exact
    Lie derivative).  Overstretch (``stretch=True``, §A.3, [22] eq. (34)):
    ``h' = 2A (D - d) - v⊥²`` and ``v⊥ Pᵀ U ≤ -A Pᵀ Ṗ - v⊥(‖Ṗ‖² - v⊥²) + (d/2) gain·h'``.
    ``exact=False`` drops the tangential term ``v⊥(‖Ṗ‖² - v⊥²)`` as printed in [22].

    Parameters
    ----------
    Pij, Vij : (2, k) relative position [m] and velocity [m/s] ``p_i - q_j``, ``ṗ_i - q̇_j``.
    A : (k,) summed braking bound ``α_i + α_j`` [m/s²].
    D : (k,) ``D_min`` or ``D_max`` [m].
    gain : linear class-K gain of ε(h) = gain·h [1/s] (scalar or (k,)).
    stretch : bool, or a (k,) sign array (+1 collision, -1 overstretch).

    Returns
    -------
    h : (k,) barrier values [m²/s²].
    coef : (2, k) coefficient ``v⊥ P_ij`` of the relative input ``U_ij`` [m²/s].
    rhs : (k,) right-hand side [m³/s³].
    scale : (k,) ``d/2`` [m], with ``coef·U_ij - rhs = -scale·(ḣ + gain·h)``.
    """
    px, py = Pij[0], Pij[1]
    vx, vy = Vij[0], Vij[1]
    d = np.sqrt(px * px + py * py)
    if d.size and d.min() < _TINY:
        k = int(np.argmin(d))
        raise FormationError(
            f"{what}: pair {k} has coincident positions (distance {d[k]:.3g} m); "
            "the CBF needs a nonzero distance"
        )
    pv = px * vx + py * vy
    vperp = pv / d
    sgn = stretch if isinstance(stretch, np.ndarray) else (-1.0 if stretch else 1.0)
    h = (2.0 * A) * (sgn * (d - D)) - vperp * vperp
    rhs = sgn * A * pv + (0.5 * gain) * d * h
    if exact:
        rhs -= vperp * (vx * vx + vy * vy - vperp * vperp)
    coef = Pij * vperp
    return h, coef, rhs, 0.5 * d


def pair_hdot(
    Pij: np.ndarray, Vij: np.ndarray, Uij: np.ndarray, A: np.ndarray, stretch: bool
) -> np.ndarray:
    """Exact time derivative of the pair barrier (method-notes §A.2, derived) [m²/s³].

    ``ḣ = ±2A v⊥ - (2 v⊥ / d)(‖Ṗ‖² - v⊥² + Pᵀ U)`` with ``+`` for collision, ``-`` for
    overstretch; ``Pij, Vij, Uij`` are (2, k), ``A`` (k,).
    """
    d = np.sqrt((Pij * Pij).sum(axis=0))
    vperp = (Pij * Vij).sum(axis=0) / d
    v2 = (Vij * Vij).sum(axis=0)
    lin = -2.0 * A * vperp if stretch else 2.0 * A * vperp
    return lin - (2.0 * vperp / d) * (v2 - vperp * vperp + (Pij * Uij).sum(axis=0))


def sampled_bounds(
    w: np.ndarray,
    h: np.ndarray,
    A: np.ndarray,
    gain: float,
    dt: float,
    margin: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Interval of constant accelerations ``b`` of a braking-distance coordinate over one step.

    For a coordinate ``x`` (distance to the limit) with rate ``w`` and barrier
    ``h = 2A x - w²``, holding ``ẍ = b`` for ``dt`` (zero-order hold) gives exactly
    ``h(dt) - h = (A - b)(2w + b dt) dt``.  The discrete condition
    ``h(dt) ≥ (1 - gain·dt) h`` is the concave quadratic inequality
    ``-dt b² + (A dt - 2w) b + 2wA + gain·h ≥ 0``, i.e. ``lo ≤ b ≤ hi`` with
    ``lo, hi = [(A dt - 2w) ∓ sqrt((A dt + 2w)² + 4 gain dt h)] / (2 dt)``.
    As ``dt → 0`` the bound that binds tends to the continuous row of §A.2.  ``margin`` [m²/s²]
    is subtracted from ``h(dt)`` (a bound on unmodelled higher-order terms).  When the
    discriminant is negative (``h < 0``), the interval shrinks to the ``b`` maximizing ``h(dt)``.

    Parameters
    ----------
    w : (k,) rate of x [m/s]; h : (k,) barrier [m²/s²]; A : (k,) braking bound [m/s²];
    gain : [1/s]; dt : sample time [s].

    Returns
    -------
    lo, hi : (k,) bounds on b [m/s²].
    """
    centre = (A * dt - 2.0 * w) / (2.0 * dt)
    disc = (A * dt + 2.0 * w) ** 2 + (4.0 * gain * dt) * h - 4.0 * margin
    half = np.sqrt(np.maximum(disc, 0.0)) / (2.0 * dt)
    return centre - half, centre + half


def sampled_pair_rows(
    Pij: np.ndarray,
    Vij: np.ndarray,
    A: np.ndarray,
    D: np.ndarray,
    gain: float | np.ndarray,
    dt: float,
    stretch: bool | np.ndarray,
    what: str,
    amax: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """Sampled-data (zero-order-hold) rows of a pair barrier: two rows per pair.

    With ``n = P_ij/d``, tangential velocity ``V_t = Ṗ_ij - v⊥ n`` (speed ``v_t``), the distance
    obeys ``d̈ = nᵀU_ij + v_t²/d`` and, for U held constant, ``d⃛ = 3(V_tᵀU_ij - v⊥ v_t²/d)/d``.
    The mean of ``d̈`` over the step, ``b̄ = d̈ + (dt/2) d⃛``, makes the end-of-step rate exact to
    O(dt³); :func:`sampled_bounds` on ``x = d - D`` (collision) or ``x = D - d`` (overstretch,
    ``ẍ = -d̈``) then bounds ``b̄``, which is linear in ``U_ij``:
    ``lo - off ≤ cᵀU_ij ≤ hi - off`` with ``c = ±(n + (3dt/2d) V_t)`` and
    ``off = ±(v_t²/d)(1 - 3 dt v⊥/(2d))``.  What the constant ``b̄`` leaves out is covered by a
    margin on ``h(dt)``, with every derivative bounded over the input box at the sample
    (``amax`` (k,) the largest ``‖U_ij‖`` there): the position error
    ``-d⃛ dt³/12 + d⁗ dt⁴/24`` enters as ``2A`` times its bound, and the rate error
    ``d⁗ dt³/6`` through ``w²`` as ``|w(dt) + w| ≤ 2|w| + 2(amax + v_t²/d) dt`` times its
    bound — the same O(dt³) order as the position term, and dominant for fast pairs.  With
    ``s = v_t²/d``, ``a_n = nᵀU``, ``a_t`` the tangential component of ``U``:
    ``d⁗ = (3/d)(a_t² - 2 s a_n - s² - 4 v⊥ v_t a_t/d + 4 v⊥² s/d)``.  The bounds are taken at
    the sample, so they hold while one step moves the pair little compared with ``d``.

    Returns
    -------
    h : (k,) barrier; coef : (2, 2k) (first the k lower-bound rows ``-cᵀU ≤ off - lo``, then the
    k upper-bound rows ``cᵀU ≤ hi - off``); rhs : (2k,).
    """
    px, py = Pij[0], Pij[1]
    vx, vy = Vij[0], Vij[1]
    d = np.sqrt(px * px + py * py)
    if d.size and d.min() < _TINY:
        k = int(np.argmin(d))
        raise FormationError(
            f"{what}: pair {k} has coincident positions (distance {d[k]:.3g} m); "
            "the CBF needs a nonzero distance"
        )
    vperp = (px * vx + py * vy) / d
    Vt = Vij - Pij * (vperp / d)
    vt2 = np.maximum(vx * vx + vy * vy - vperp * vperp, 0.0)
    sgn = stretch if isinstance(stretch, np.ndarray) else (-1.0 if stretch else 1.0)
    x = sgn * (d - D)
    w = sgn * vperp
    h = 2.0 * A * x - w * w
    k3 = 1.5 * dt / d
    vt = np.sqrt(vt2)
    s = vt2 / d
    av = np.abs(vperp)
    jerk = 3.0 * (vt * amax + av * s) / d  # max |d⃛| over the box
    snap = (3.0 / d) * (  # max |d⁗| over the box
        amax * amax + 2.0 * s * amax + s * s + 4.0 * av * vt * amax / d + 4.0 * av * av * s / d
    )
    margin = 2.0 * A * (jerk * dt**3 / 12.0 + snap * dt**4 / 24.0) + (
        2.0 * av + 2.0 * (amax + s) * dt
    ) * (snap * dt**3 / 6.0)
    lo, hi = sampled_bounds(w, h, A, gain, dt, margin)
    c = sgn * (Pij / d + k3 * Vt)
    off = sgn * (vt2 / d) * (1.0 - k3 * vperp)
    coef = np.concatenate([-c, c], axis=1)
    rhs = np.concatenate([off - lo, hi - off])
    return h, coef, rhs
