"""Discrete-time stopping-ball barriers with a braking backup (the default ``cbf_form="backup"``).

Every robot has a *backup*: brake along its own velocity at ``β_i`` (``brake_accel``) until at
rest, ``u_b,i = -min(β_i, σ_i/Δt) v̂_i`` (``σ_i = ‖v_i‖``), which lies in the box
``|u_ix|, |u_iy| ≤ α_i`` whenever ``β_i ≤ α_i``.  While braking, robot i never leaves the ball of
radius

    s_i = s(σ_i) = σ_i² / (2 β_i) + λ (√(σ_i² + ε_i²) - ε_i),     λ = Δt / 2,  ε_i = β_i Δt,

around its position, and one backup step lowers ``s_i`` by at least the distance travelled in the
step, for the exact zero-order hold (``p += vΔt + uΔt²/2``) and for the semi-implicit Euler
update (``v += uΔt; p += vΔt``) alike (docs/safety.md).  So with

    h_ij = ‖p_i - p_j‖ - D - s_i - s_j          (robot pair)
    h_io = ‖p_i - c_o‖ - D_o - φ_io             (static obstacle)
    h_iw = (off_w - n_wᵀ p_i) - D_w - φ_iw      (arena wall, outward normal n_w)

with ``φ = (nᵀv_i)⁺ s_i/σ_i`` the part of the straight braking path towards the obstacle (``n``
from the robot to its centre, whose approach only shrinks as the robot passes) or the wall: a
robot may slide along an obstacle or a wall at any speed.

every ``h`` is non-decreasing along the backup of all robots at once: the backup satisfies the
discrete condition ``h(x⁺) ≥ (1 - γ) h(x)`` (``γ = k Δt``) of every row simultaneously at every
state with ``h ≥ 0`` (and ``h(x⁺) ≥ h(x)`` where noise put a state at ``h < 0``).  The QP rows are
these conditions linearized at the backup input: the distance is convex in the input (its tangent
is a lower bound) and the tangent of the stopping distance is exact at the backup, so the backup
is a feasible point of the linear rows at every such state (recursive feasibility).  The tangent
of the convex ``s`` under-estimates it away from the backup; :class:`ExactCheck` evaluates the true
condition, and the filter moves the QP answer towards the backup until it holds.
"""

from __future__ import annotations

import numpy as np

from formation.errors import FormationError

__all__ = [
    "ExactCheck",
    "approach_distance",
    "backup_input",
    "backup_rows",
    "check_delta",
    "stopping_distance",
]

_TINY = 1e-12
_CODES = {"collision": 0, "obstacle": 1, "arena": 4}  # formation.safety.problem.KINDS
#: Tolerance δ [m] of the exact discrete check (clearance lost at most δ/γ, 0.33 mm at γ = 0.03).
CHECK_DELTA = 1e-5
#: Largest depth δ/γ [m] of the invariant set ``{h ≥ -δ/γ}``: below γ = 0.03 (Δt < 10 ms at the
#: default collision gain) δ shrinks with γ, so a short sample time does not widen the set.
CHECK_DEPTH = CHECK_DELTA / 0.03


def check_delta(gamma: float, delta: float = CHECK_DELTA) -> float:
    """The exact check's tolerance δ [m] at the discrete gain ``gamma``: ``min(δ, γ·CHECK_DEPTH)``.

    The fixed point of ``h⁺ = (1 − γ)h − δ`` is ``−δ/γ``; with a fixed δ it grows as 1/Δt (a
    2 ms sample time would allow 1.7 mm)."""
    return min(delta, gamma * CHECK_DEPTH)


#: Position gains of the supported integrators: ZOH ``p += vΔt + ½uΔt²`` and semi-implicit
#: Euler ``p += (v + uΔt)Δt``.
INTEGRATOR_C = {"zoh": (0.5,), "euler": (1.0,), "any": (0.5, 1.0)}


def stopping_distance(speed, beta, lam: float, eps=None):
    """``s(σ) = σ²/(2β) + λ(√(σ² + ε²) - ε)`` [m]: radius of the ball a braking robot stays in.

    ``λ = Δt/2`` covers the last, partial braking step of the zero-order hold (a robot at speed
    ``σ < βΔt`` stopped by ``u = -v/Δt`` still travels ``σΔt/2``); the smoothing ``ε = βΔt``
    (default) removes the kink at rest, where ``λσ`` alone would freeze a robot resting on its
    barrier (moving off costs as much stopping distance as it gains clearance), at a cost of at
    most ``λε = βΔt²/2`` of clearance at the final stop.
    """
    if eps is None:
        eps = beta * (2.0 * lam)
    return speed * speed / (2.0 * beta) + lam * (np.sqrt(speed * speed + eps * eps) - eps)


def _k(speed, beta, lam, eps):
    """``k(σ) = s(σ)/σ = σ/(2β) + λ g(σ)``, ``g = (√(σ² + ε²) − ε)/σ`` (0 at rest), and ``k'``."""
    sig = np.maximum(speed, 1e-9)
    root = np.sqrt(sig * sig + eps * eps)
    g = (root - eps) / sig
    dg = (sig * sig / root - (root - eps)) / (sig * sig)
    return sig / (2.0 * beta) + lam * g, 1.0 / (2.0 * beta) + lam * dg


def _k_terms(V, beta, lam, eps):
    """Per column of ``V``: ``k``, ``k'`` of :func:`_k` at ``σ = ‖v‖``; ``v̂ = v/max(σ, 1e-9)``."""
    speed = np.sqrt((V * V).sum(axis=0))
    k, dk = _k(speed, beta, lam, eps)
    return k, dk, V / np.maximum(speed, 1e-9)


def approach_distance(n: np.ndarray, V: np.ndarray, beta, lam: float, eps) -> np.ndarray:
    """``φ = (nᵀv)⁺ k(σ)`` [m]: how far a robot braking along its velocity gets towards a wall
    with outward normal ``n`` (2, k) (or an obstacle, ``n`` pointing from the robot to its
    centre): the straight braking path of length ``s(σ)`` covers ``(nᵀv̂) s(σ)`` along ``n``."""
    speed = np.sqrt((V * V).sum(axis=0))
    k, _ = _k(speed, beta, lam, eps)
    return np.maximum((n * V).sum(axis=0), 0.0) * k


def _approach_grad(n, V, beta, lam, eps):
    """``∂φ/∂v`` (2, k) of :func:`approach_distance` (0 where ``nᵀv ≤ 0``)."""
    speed = np.sqrt((V * V).sum(axis=0))
    k, dk = _k(speed, beta, lam, eps)
    a = (n * V).sum(axis=0)
    vhat = V / np.maximum(speed, 1e-9)
    return (n * k + vhat * (a * dk)) * (a > 0.0)


def backup_input(V: np.ndarray, beta: np.ndarray, dt: float, kernels=None) -> np.ndarray:
    """(2, N) backup input ``-min(β, σ/Δt) v̂`` [m/s²]: brake along the velocity, never reverse.

    ``kernels``: the compiled kernels (:func:`formation.safety._kernels.load`) or None (numpy);
    the same numbers bit for bit."""
    if kernels is not None:
        out = np.empty((2, V.shape[1]))
        kernels.backup_input(V, beta, float(dt), out)
        return out
    speed = np.sqrt((V * V).sum(axis=0))
    mag = np.minimum(beta, speed / dt)
    return -V * (mag / np.maximum(speed, _TINY))


def _next(P, V, U, dt, c):
    return P + V * dt + (c * dt * dt) * U, V + U * dt


def pair_distances(P: np.ndarray, i: np.ndarray, j: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(P_i - P_j, ‖P_i - P_j‖)`` of the pairs ``(i, j)``: (2, K) [m] and (K,) [m].

    Raises :class:`~formation.errors.FormationError` naming the robots when two coincide (the
    collision barriers need a direction)."""
    dp = P[:, i] - P[:, j]
    d = np.sqrt((dp * dp).sum(axis=0))
    if d.size and d.min() < _TINY:
        k = int(np.argmin(d))
        raise FormationError(
            f"SafetyFilter: robot collision barrier: robots {i[k]} and {j[k]} are at the "
            "same position (distance 0 m); the CBF needs a nonzero distance"
        )
    return dp, d


def rows_part(rows: dict) -> tuple:
    """A row dict of :func:`backup_rows` (or the moving-obstacle rows) as the filter's row part
    ``(kind, a, b, ca, cb, rhs, h, scale, other, nu, rob_b)``."""
    k = rows["rhs"].size
    lay = rows.get("_layout")
    if lay is not None:  # the cached structure of backup_rows: its constant fields
        nan = lay["nan"]
        return (
            *(rows[n] for n in ("kind", "a", "b", "ca", "cb", "rhs", "h")),
            nan,
            rows["other"],
            nan,
            lay["rob_b"],
        )
    return (
        rows["kind"],
        rows["a"],
        rows["b"],
        rows["ca"],
        rows["cb"],
        rows["rhs"],
        rows["h"],
        np.full(k, np.nan),
        rows["other"],
        np.full(k, np.nan),
        np.where(rows["b"] != rows["a"], rows["b"], -1),
    )


def backup_rows(
    P: np.ndarray,
    V: np.ndarray,
    beta: np.ndarray,
    dt: float,
    gain: float,
    pairs: tuple[np.ndarray, np.ndarray],
    d_min: float,
    obs_centers: np.ndarray,
    obs_dmin: np.ndarray,
    obs_index: np.ndarray,
    walls: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None,
    cs: tuple[float, ...],
    U0: np.ndarray | None = None,
    Ub: np.ndarray | None = None,
    h_rest: tuple | None = None,
    kernels=None,
) -> dict[str, np.ndarray]:
    """Linear rows ``ca·u_a + cb·u_b ≤ rhs`` of the stopping-ball barriers.

    The distance is linearized at the backup input (its tangent is a lower bound, exact there);
    the stopping distance of the next state at ``U0`` (2, N) (default: the backup).  Any tangent
    of the convex stopping distance under-estimates it, so the backup satisfies the rows whatever
    ``U0`` is; the filter re-linearizes at the QP answer (a few sequential QP steps).

    Parameters
    ----------
    P, V : (2, N) positions [m] and velocities [m/s]; beta (N,) [m/s²]; dt [s]; gain k [1/s].
    pairs : robot pairs (i, j) that get rows.
    obs_centers : (2, M') static obstacle centres [m]; obs_dmin (M',) their D [m]; obs_index
        (M',) their index among all obstacles.
    walls : (robot, wall index, normal (2, K), offset − margin (K,)) or None.
    cs : integrator position gains (one row per gain and barrier).
    Ub : the backup input :func:`backup_input` ``(V, beta, dt)`` if already computed.
    h_rest : ``(h of the obstacle rows, h of the wall rows, stopping distances (N,) or None)``
        if already computed (the :class:`ExactCheck` of the same state has them:
        ``ExactCheck.h_rest``).

    Returns a dict with ``kind`` ("collision"/"obstacle"/"arena" codes as strings), ``a``, ``b``,
    ``ca``, ``cb`` (2, m), ``rhs``, ``rhs_safe``, ``h`` (m,), ``other``.  ``rhs`` asks for the
    recovery target ``(1 - γ)h`` at every ``h`` (also ``h < 0``: come back into the safe set);
    ``rhs_safe`` for the certified ``min(h, (1 - γ)h)``, which the backup always meets (the
    filter solves with it when the recovery rows are jointly infeasible).

    ``kernels``: the compiled kernels (:func:`formation.safety._kernels.load`) compute the same
    arrays bit for bit; None (the default) is the numpy reference.
    """
    if kernels is not None:
        return _compiled_rows(
            kernels, P, V, beta, dt, gain, pairs, d_min, obs_centers, obs_dmin, obs_index,
            walls, cs, U0, Ub, h_rest,
        )  # fmt: skip
    lam = 0.5 * dt
    g = min(1.0, gain * dt)
    if Ub is None:
        Ub = backup_input(V, beta, dt)
    if U0 is None:
        U0 = Ub
    V0 = V + U0 * dt
    s0_speed = np.sqrt((V0 * V0).sum(axis=0))
    # tangent of s(‖v + uΔt‖) at U0: s0 + grad·(u - u0), grad = Δt (v'/β + λ v̂')
    eps = beta * dt
    grad = dt * (V0 / beta + lam * V0 / np.sqrt(s0_speed * s0_speed + eps * eps))
    sb = stopping_distance(s0_speed, beta, lam) - (grad * U0).sum(axis=0)  # value at u = 0
    i, j = pairs
    N = P.shape[1]
    M = obs_centers.shape[1]
    nw = 0 if walls is None else walls[0].size
    nc = len(cs)
    npair, nobs = i.size, N * M
    m = nc * (npair + nobs + nw)
    lay = _layout(N, i, j, M, obs_index, walls, nc)
    ca = np.empty((2, m))
    cb = np.empty((2, m))
    rhs = np.empty(m)
    h = np.empty(m)
    # the next positions under the backup, every integrator gain at once along a leading axis
    # (nc, 2, N), shared by every block; a block's rows are gain-major (all rows of cs[0] first)
    cc = np.array([c * dt * dt for c in cs]).reshape(nc, 1, 1)
    Pb = (P + V * dt) + cc * Ub
    r0 = 0

    def put(k, ai, aj, K, t, hb):
        # rows r0 .. r0 + nc·k of the block, written in place: ca = -ai, cb = -aj (or 0·ai),
        # rhs = K - t, h (the column slices of ca, cb split into (2, nc, k) are views)
        nonlocal r0
        r1 = r0 + nc * k
        ca3 = ca[:, r0:r1].reshape(2, nc, k)
        cb3 = cb[:, r0:r1].reshape(2, nc, k)
        if aj is None:
            np.multiply(ai.transpose(1, 0, 2), 0.0, out=cb3)
        else:
            np.negative(aj.transpose(1, 0, 2), out=cb3)
        np.negative(ai.transpose(1, 0, 2), out=ca3)
        np.subtract(K, t, out=rhs[r0:r1].reshape(nc, k))
        h[r0:r1].reshape(nc, k)[...] = hb
        r0 = r1

    if npair:
        dp, d = pair_distances(P, i, j)
        if h_rest is None or h_rest[2] is None:
            s = stopping_distance(np.sqrt((V * V).sum(axis=0)), beta, lam)
        else:
            s = h_rest[2]
        hp = d - d_min - s[i] - s[j]
        t = (1.0 - g) * hp
        db = Pb[:, :, i] - Pb[:, :, j]
        dn = np.sqrt((db * db).sum(axis=1))
        n = db / np.maximum(dn, _TINY)[:, None, :]
        lin = cc * n
        ai = lin - grad[:, i]
        aj = -cc * n - grad[:, j]
        K = dn - d_min - sb[i] - sb[j] - (lin * (Ub[:, i] - Ub[:, j])).sum(axis=1)
        put(npair, ai, aj, K, t, hp)
    if M or nw:
        # k(σ), k'(σ) and v̂ per robot: at the current velocity (for h) and after the backup
        # step (for the rows; the same for both integrators)
        if h_rest is None:
            k0, _dk0 = _k(np.sqrt((V * V).sum(axis=0)), beta, lam, eps)
        Vb1 = V + Ub * dt
        kb, dkb, vhb = _k_terms(Vb1, beta, lam, eps)
    if M:
        # static obstacle: h = d - D - φ(v), φ = (n̂ᵀv)⁺ k(σ), n̂ from the robot to the centre
        # (the braking path is straight; its approach only shrinks as the robot passes)
        ri, oj = lay["ri"], lay["oj"]
        cen = obs_centers[:, oj]
        od = obs_dmin[oj]
        if h_rest is None:
            dp = P[:, ri] - cen
            d = np.sqrt((dp * dp).sum(axis=0))
            ho = d - od - np.maximum((-dp / d * V[:, ri]).sum(axis=0), 0.0) * k0[ri]
        else:
            ho = h_rest[0]
        t = (1.0 - g) * ho
        kr = kb[ri]
        db = Pb[:, :, ri] - cen
        dn = np.sqrt((db * db).sum(axis=1))
        n = db / np.maximum(dn, _TINY)[:, None, :]
        mm = -n
        a = (mm * Vb1[:, ri]).sum(axis=1)
        phi = np.maximum(a, 0.0) * kr
        gphi = dt * ((mm * kr + vhb[:, ri] * (a * dkb[ri])[:, None, :]) * (a > 0.0)[:, None, :])
        ai = cc * n - gphi
        K = dn - od - phi - (ai * Ub[:, ri]).sum(axis=1)
        put(nobs, ai, None, K, t, ho)
    if nw:
        # wall: h = (off - nᵀp) - margin - φ(v), φ = (nᵀv)⁺ k(σ), n the outward normal
        wi, _ww, wn, woff = walls
        if h_rest is None:
            hw = (
                woff
                - (wn * P[:, wi]).sum(0)
                - np.maximum((wn * V[:, wi]).sum(axis=0), 0.0) * k0[wi]
            )
        else:
            hw = h_rest[1]
        t = (1.0 - g) * hw
        # φ and its gradient at the backup velocity do not depend on the integrator
        kw = kb[wi]
        aw = (wn * Vb1[:, wi]).sum(axis=0)
        phi = np.maximum(aw, 0.0) * kw
        gphi = dt * ((wn * kw + vhb[:, wi] * (aw * dkb[wi])) * (aw > 0.0))
        ai = -cc * wn - gphi
        K = woff - (wn * Pb[:, :, wi]).sum(axis=1) - phi - (ai * Ub[:, wi]).sum(axis=1)
        put(nw, ai, None, K, t, hw)
    res = {
        "kind": lay["kind"],
        "a": lay["a"],
        "b": lay["b"],
        "other": lay["other"],
        "h": h,
        "_layout": lay,
    }
    if not m:
        res.update(ca=ca, cb=cb, rhs=rhs, rhs_safe=rhs)
        return res
    # certified right-hand side: target min(h, (1 - γ)h) instead of the recovery (1 - γ)h
    rhs_safe = rhs + np.maximum(-g * h, 0.0)
    # unit-norm rows: the raw coefficients are O(Δt²), badly scaled for a solver's tolerances
    norm = np.sqrt((ca**2).sum(0) + (cb**2).sum(0))
    norm = np.maximum(norm, _TINY)
    res["ca"] = np.divide(ca, norm, out=ca)
    res["cb"] = np.divide(cb, norm, out=cb)
    res["rhs"] = np.divide(rhs, norm, out=rhs)
    res["rhs_safe"] = np.divide(rhs_safe, norm, out=rhs_safe)
    return res


_EMPTY_I = np.zeros(0, np.intp)
_EMPTY_F = np.zeros(0)
_EMPTY_F2 = np.zeros((2, 0))
_EMPTY_B = np.zeros(0, bool)
for _x in (_EMPTY_I, _EMPTY_F, _EMPTY_F2, _EMPTY_B):
    _x.setflags(write=False)
#: the compiled check's (box, row masks) when it does not skip rows
_NO_MASK = (_EMPTY_F, _EMPTY_B, _EMPTY_B, _EMPTY_B)
_GAINS: dict = {}


def _gains(cs, dt) -> np.ndarray:
    """``[c Δt² for c in cs]`` (read-only, cached per ``(cs, Δt)``): the products of the numpy
    path (``c * dt * dt``)."""
    key = (tuple(cs), dt)
    hit = _GAINS.get(key)
    if hit is None:
        hit = np.array([c * dt * dt for c in cs])
        hit.setflags(write=False)
        if len(_GAINS) > 16:
            _GAINS.clear()
        _GAINS[key] = hit
    return hit


def _wall_arrays(walls):
    if walls is None:
        return _EMPTY_I, _EMPTY_F2, _EMPTY_F
    return walls[0], walls[2], walls[3]


def _compiled_rows(
    kern, P, V, beta, dt, gain, pairs, d_min, obs_centers, obs_dmin, obs_index, walls, cs,
    U0, Ub, h_rest,
):  # fmt: skip
    """:func:`backup_rows` by the compiled kernels (the same dict, the same numbers)."""
    dt = float(dt)
    g = min(1.0, gain * dt)
    if Ub is None:
        Ub = backup_input(V, beta, dt, kern)
    if U0 is None:
        U0 = Ub
    i, j = pairs
    N = P.shape[1]
    M = obs_centers.shape[1]
    nw = 0 if walls is None else walls[0].size
    nc = len(cs)
    lay = _layout(N, i, j, M, obs_index, walls, nc)
    m = nc * (i.size + N * M + nw)
    wi, wn, woff = _wall_arrays(walls)
    if M:
        ri, oj = lay["ri"], lay["oj"]
        oc, od = obs_centers[:, oj], obs_dmin[oj]
    else:
        ri, oc, od = _EMPTY_I, _EMPTY_F2, _EMPTY_F
    if h_rest is None or (h_rest[2] is None and i.size):
        # the values ExactCheck hands over: the same expressions (pair rows need s only)
        h0 = np.empty(N * M + wi.size)
        s = np.empty(N)
        kern.exact_setup(
            P, V, beta, dt, 1.0, 0.0, _EMPTY_I, _EMPTY_I, 0.0, ri, oc, od, wi, wn, woff,
            h0, np.empty(h0.size), s, np.empty((2, N)),
        )  # fmt: skip
        ho, hw = h0[: N * M], h0[N * M :]
    else:
        ho, hw, s = h_rest
        if s is None:
            s = _EMPTY_F
    ca = np.empty((2, m))
    cb = np.empty((2, m))
    rhs = np.empty(m)
    rhs_safe = np.empty(m)
    h = np.empty(m)
    bad = kern.rows(
        P, V, beta, dt, g, _gains(cs, dt), U0, Ub, i, j, float(d_min), s, ri, oc, od, ho,
        wi, wn, woff, hw, ca, cb, rhs, rhs_safe, h,
    )  # fmt: skip
    if bad >= 0:
        pair_distances(P, i, j)  # raises the numpy path's error (naming the robots)
    res = {
        "kind": lay["kind"],
        "a": lay["a"],
        "b": lay["b"],
        "other": lay["other"],
        "h": h,
        "_layout": lay,
        "ca": ca,
        "cb": cb,
        "rhs": rhs,
        "rhs_safe": rhs_safe if m else rhs,
    }
    return res


_LAYOUTS: dict = {}
_OBS_LAYOUTS: dict = {}


def _obstacle_layout(N: int, M: int) -> tuple[np.ndarray, np.ndarray]:
    """``(robot, obstacle)`` index of every robot–obstacle row, robot-major (cached)."""
    hit = _OBS_LAYOUTS.get((N, M))
    if hit is None:
        hit = (np.repeat(np.arange(N), M), np.tile(np.arange(M), N))
        for x in hit:
            x.setflags(write=False)
        if len(_OBS_LAYOUTS) > 64:
            _OBS_LAYOUTS.clear()
        _OBS_LAYOUTS[(N, M)] = hit
    return hit


def _layout(N, i, j, M, obs_index, walls, nc) -> dict:
    """The row structure of :func:`backup_rows` (kinds, robots, other index, and the row part's
    ``rob_b`` and NaN fields), cached per pair arrays, obstacle indices and walls (the same
    objects each cycle below the sensing radius); with sensed pairs (new arrays each cycle) the
    obstacle and wall part comes from the cache and only the pair part is built."""
    wid = None if walls is None else id(walls)
    key = (N, id(i), id(j), i.size, M, obs_index.tobytes(), wid, nc)
    hit = _LAYOUTS.get(key)
    if hit is not None and hit["_i"] is i and hit["_j"] is j and hit["_w"] is walls:
        return hit
    rkey = ("rest", N, M, obs_index.tobytes(), wid, nc)
    rest = _LAYOUTS.get(rkey)
    if rest is None or rest["_w"] is not walls:
        rest = _rest_layout(N, M, obs_index, walls, nc)
    names = ("kind", "a", "b", "other", "rob_b", "nan")
    if i.size:
        pi = np.asarray(i, dtype=np.intp)
        pj = np.asarray(j, dtype=np.intp)
        k = pi.size * nc
        cat = np.concatenate
        out = {
            "kind": cat([np.full(k, _CODES["collision"], dtype=np.int8), rest["kind"]]),
            "a": cat([*([pi] * nc), rest["a"]]),
            "b": cat([*([pj] * nc), rest["b"]]),
            "other": cat([np.full(k, -1, dtype=np.intp), rest["other"]]),
            "rob_b": cat([*([np.where(pj != pi, pj, -1)] * nc), rest["rob_b"]]),
        }
        out["nan"] = np.full(out["kind"].size, np.nan)
    else:
        out = {name: rest[name] for name in names}
    out.update(ri=rest["ri"], oj=rest["oj"], _i=i, _j=j, _w=walls)
    if len(_LAYOUTS) > 64:
        _LAYOUTS.clear()
    # the keys hold ids: the entries keep their arrays alive (checked by identity above)
    _LAYOUTS[rkey] = rest
    if not i.size or _cached_pairs(N, i, j) or not (i.flags.writeable or j.flags.writeable):
        # the same pair arrays every cycle (all pairs, below the sensing radius), or read-only
        # ones (the filter's sensed pairs of this cycle, used by its rows and its cuts): keep
        # the structure, read-only (the filter then caches its concatenation too); writable
        # pair arrays may change in place, so their structure is never kept
        for name in names:
            out[name].setflags(write=False)
        _LAYOUTS[key] = out
    return out


def _cached_pairs(N, i, j) -> bool:
    """``(i, j)`` are the cached all-pairs arrays of ``N`` robots."""
    from formation.safety.collision import _PAIRS

    hit = _PAIRS.get(N)
    return hit is not None and hit[0] is i and hit[1] is j


def _rest_layout(N, M, obs_index, walls, nc) -> dict:
    """The obstacle and wall rows of :func:`_layout`."""
    kind, a, b, other = [np.zeros(0, np.int8)], [np.zeros(0, np.intp)], [], []
    b.append(a[0])
    other.append(a[0])
    ri, oj = _obstacle_layout(N, M)
    if M:
        for _ in range(nc):
            kind.append(np.full(ri.size, _CODES["obstacle"], dtype=np.int8))
            a.append(ri)
            b.append(ri)
            other.append(np.asarray(obs_index[oj], dtype=np.intp))
    if walls is not None and walls[0].size:
        wi, ww = walls[0], walls[1]
        for _ in range(nc):
            kind.append(np.full(wi.size, _CODES["arena"], dtype=np.int8))
            a.append(np.asarray(wi, dtype=np.intp))
            b.append(np.asarray(wi, dtype=np.intp))
            other.append(np.asarray(ww, dtype=np.intp))
    out = {
        "kind": np.concatenate(kind),
        "a": np.concatenate(a),
        "b": np.concatenate(b),
        "other": np.concatenate(other),
    }
    out["rob_b"] = np.where(out["b"] != out["a"], out["b"], -1)
    out["nan"] = np.full(out["kind"].size, np.nan)
    for v in out.values():
        v.setflags(write=False)
    out.update(ri=ri, oj=oj, _w=walls)
    return out


def _append(out, kind, a, b, ca, cb, rhs, h, other):
    out["kind"].append(np.full(a.size, _CODES[kind], dtype=np.int8))
    out["a"].append(np.asarray(a, dtype=np.intp))
    out["b"].append(np.asarray(b, dtype=np.intp))
    out["ca"].append(ca)
    out["cb"].append(cb)
    out["rhs"].append(rhs)
    out["h"].append(h)
    out["other"].append(np.asarray(other, dtype=np.intp))


class ExactCheck:
    """The exact discrete stopping-ball conditions at one sample, for repeated inputs ``U``.

    ``margin(U)`` is the smallest ``h(x⁺) - min(h, (1 - γ)h - δ)`` over the rows and the
    integrators: ≥ 0 means every condition holds up to ``δ`` [m] (:func:`check_delta`: at most
    ``γ·CHECK_DEPTH``).  Then ``{h ≥ -δ/γ}`` (at most 0.33 mm deep) is invariant (the fixed
    point of ``h⁺ = (1 - γ)h - δ``), and the backup, with ``h⁺ ≥ h``, passes at every state in
    it — except the zero-order hold's last, partial braking step, which can lose up to
    ``0.084 βΔt²`` per robot once (docs/safety.md, *Exact check and cutting planes*).  The QP
    rows ask for ``min(h, (1 - γ)h)``: the ``δ`` between the two absorbs the small
    under-estimate of the linearized stopping distance near its linearization point.
    """

    def __init__(
        self,
        P,
        V,
        beta,
        dt,
        gain,
        pairs,
        d_min,
        obs_centers,
        obs_dmin,
        walls,
        cs,
        delta=CHECK_DELTA,
        alpha=None,
        kernels=None,
    ):
        #: the compiled kernels (:func:`formation.safety._kernels.load`), or None: numpy
        self._kern = kernels
        if kernels is not None:
            self._setup_compiled(
                kernels, P, V, beta, dt, gain, pairs, d_min, obs_centers, obs_dmin, walls, cs,
                delta, alpha,
            )  # fmt: skip
            return
        self.P, self.V, self.beta, self.dt, self.cs = P, V, beta, dt, cs
        self.lam = lam = 0.5 * dt
        g = min(1.0, gain * dt)
        speed = np.sqrt((V * V).sum(axis=0))
        i, j = pairs
        N = P.shape[1]
        M = obs_centers.shape[1]
        # rows as (first body index, second body index or -1, fixed point, constant D)
        self.i, self.j = i, j
        self.d_min = d_min
        nw = 0 if walls is None else walls[0].size
        npair, nobs = i.size, N * M
        h0 = np.empty(npair + nobs + nw)
        #: the stopping distance of every robot at its velocity (None without pair rows)
        self.s0 = None
        if npair:
            s = self.s0 = stopping_distance(speed, beta, lam)
            h0[:npair] = np.hypot(*(P[:, i] - P[:, j])) - d_min - s[i] - s[j]
        self._eps = eps = beta * dt
        k0 = None
        if M or nw:
            k0, _ = _k(speed, beta, lam, eps)
        if M:
            lay = _obstacle_layout(N, M)
            self.ri = lay[0]
            oj = lay[1]
            self.oc = obs_centers[:, oj]
            self.od = obs_dmin[oj]
            dp = P[:, self.ri] - self.oc
            d = np.sqrt((dp * dp).sum(axis=0))
            h0[npair : npair + nobs] = (
                d - self.od - np.maximum((-dp / d * V[:, self.ri]).sum(axis=0), 0.0) * k0[self.ri]
            )
        else:
            self.ri = None
        self.walls = walls
        if walls is not None:
            wi, _ww, wn, woff = walls
            h0[npair + nobs :] = (
                woff
                - (wn * P[:, wi]).sum(0)
                - np.maximum((wn * V[:, wi]).sum(axis=0), 0.0) * k0[wi]
            )
        self.target = np.minimum(h0, (1.0 - g) * h0 - check_delta(g, delta))
        #: the obstacle and the wall barrier values (the same expressions as backup_rows'), and
        #: the robots' stopping distances: what :func:`backup_rows` can reuse
        self.h_rest = (h0[npair : npair + nobs], h0[npair + nobs :], self.s0)
        # per-block targets, and the position before the input term (U-independent)
        self._t_pair = self.target[:npair] if i.size else None
        self._t_obs = self.target[npair : npair + nobs] if M else None
        self._t_wall = self.target[npair + nobs :] if walls is not None else None
        self._PV = P + V * dt
        self._gains: dict[int, np.ndarray] = {}
        self._full = (
            self.i,
            self.j,
            self._t_pair,
            self.ri,
            getattr(self, "oc", None),
            getattr(self, "od", None),
            self._t_obs,
            self.walls,
            self._t_wall,
        )
        self._near = None
        if alpha is not None and self.target.size:
            near = self._within_reach(np.asarray(alpha, dtype=float) * np.ones(N))
            kept = near[0].size + (near[3].size if near[3] is not None else 0)
            kept += near[7][0].size if near[7] is not None else 0
            if 2 * kept <= self.target.size:  # worth the box test per call
                self._near = near

    def _setup_compiled(
        self, kern, P, V, beta, dt, gain, pairs, d_min, obs_centers, obs_dmin, walls, cs,
        delta, alpha,
    ):  # fmt: skip
        """``__init__`` by the compiled kernels: the same attributes, the same numbers."""
        self.P, self.V, self.beta, self.dt, self.cs = P, V, beta, dt, cs
        self.lam = 0.5 * dt
        g = min(1.0, gain * dt)
        i, j = pairs
        N = P.shape[1]
        M = obs_centers.shape[1]
        self.i, self.j = i, j
        self.d_min = d_min
        nw = 0 if walls is None else walls[0].size
        npair, nobs = i.size, N * M
        self._eps = beta * dt
        if M:
            self.ri, oj = _obstacle_layout(N, M)
            self.oc = obs_centers[:, oj]
            self.od = obs_dmin[oj]
            ri, oc, od = self.ri, self.oc, self.od
        else:
            self.ri = None
            ri, oc, od = _EMPTY_I, _EMPTY_F2, _EMPTY_F
        self.walls = walls
        wi, wn, woff = _wall_arrays(walls)
        h0 = np.empty(npair + nobs + nw)
        self.target = target = np.empty(h0.size)
        s0 = np.empty(N)
        self._PV = np.empty((2, N))
        kern.exact_setup(
            P, V, beta, float(dt), 1.0 - g, check_delta(g, delta), i, j, float(d_min), ri, oc,
            od, wi, wn, woff, h0, target, s0, self._PV,
        )  # fmt: skip
        self.s0 = s0 if npair else None
        self.h_rest = (h0[npair : npair + nobs], h0[npair + nobs :], self.s0)
        tp, to, tw = target[:npair], target[npair : npair + nobs], target[npair + nobs :]
        self._t_pair = tp if npair else None
        self._t_obs = to if M else None
        self._t_wall = tw if walls is not None else None
        self._gains = {}
        self._full = (
            i, j, self._t_pair, self.ri, getattr(self, "oc", None), getattr(self, "od", None),
            self._t_obs, walls, self._t_wall,
        )  # fmt: skip
        self._kfull = (i, j, tp, ri, oc, od, to, wi, wn, woff, tw)
        self._near = None
        self._kmask = _NO_MASK
        if alpha is not None and target.size:
            alpha = np.asarray(alpha, dtype=float) * np.ones(N)
            ulim = alpha * (1.0 + 1e-12)
            grow = max(cs) * dt * dt
            masks = (
                np.empty(npair, bool),
                np.empty(nobs, bool),
                np.empty(wi.size, bool),
            )
            kept = kern.within_reach(
                self._PV, V, beta, float(dt), alpha, float(grow), i, j, tp, float(d_min), ri,
                oc, od, to, wi, wn, woff, tw, *masks,
            )  # fmt: skip
            if 2 * kept <= target.size:  # worth the box test per call
                self._ulim = ulim
                self._kmask = (ulim, *masks)
                #: the rows kept (the numpy path's subsets; the kernels take the masks)
                self._near = masks

    def _margin_compiled(self, U):
        U3 = U[None] if U.ndim == 2 else U
        out = np.empty(U3.shape[0])
        rows = self._kfull
        self._kern.margin(
            self._PV, self.V, self.beta, float(self.dt), _gains(self.cs, self.dt), U3,
            *rows[:3], float(self.d_min), *rows[3:], *self._kmask, out,
        )  # fmt: skip
        return float(out[0]) if U.ndim == 2 else out

    @property
    def br(self):
        """(rows,) braking bound of the robot of each obstacle row [m/s²]."""
        return self.beta[self.ri]

    @property
    def er(self):
        """(rows,) smoothing ``ε = βΔt`` of the robot of each obstacle row [m/s]."""
        return self._eps[self.ri]

    @property
    def bw(self):
        return self.beta[self.walls[0]]

    @property
    def ew(self):
        return self._eps[self.walls[0]]

    def _within_reach(self, alpha):
        """The rows that can come within ``1e-6`` m of failing for some input in the box
        ``|u_x|, |u_y| ≤ α`` (a lower bound of each row over the box: positions move at most
        ``c Δt² ‖u‖`` from ``p + vΔt``, and ``φ ≤ s(σ') ≤ s(‖v‖ + ‖u‖Δt)``); rows outside
        cannot decide :meth:`margin`'s sign test and are skipped while ``U`` is in the box."""
        self._ulim = alpha * (1.0 + 1e-12)
        a = np.sqrt(2.0) * alpha * (1.0 + 1e-9)
        grow = max(self.cs) * self.dt * self.dt
        PV = self._PV
        sbig = stopping_distance(
            np.sqrt((self.V * self.V).sum(0)) + a * self.dt, self.beta, self.lam
        )
        floor = 1e-6
        i, j, tp, ri, oc, od, to, walls, tw = self._full
        if i.size:
            dp = PV[:, i] - PV[:, j]
            low = np.sqrt((dp * dp).sum(0)) - grow * (a[i] + a[j]) - self.d_min
            k = (low - sbig[i] - sbig[j] - tp) <= floor
            i, j, tp = i[k], j[k], tp[k]
        if ri is not None:
            dp = PV[:, ri] - oc
            low = np.sqrt((dp * dp).sum(0)) - grow * a[ri] - od - sbig[ri]
            k = (low - to) <= floor
            ri, oc, od, to = ri[k], oc[:, k], od[k], to[k]
        if walls is not None:
            wi, ww, wn, woff = walls
            nn = np.sqrt((wn * wn).sum(0))
            low = woff - (wn * PV[:, wi]).sum(0) - nn * (grow * a[wi] + sbig[wi])
            k = (low - tw) <= floor
            walls, tw = (wi[k], ww[k], wn[:, k], woff[k]), tw[k]
        return (i, j, tp, ri, oc, od, to, walls, tw)

    def margin(self, U: np.ndarray) -> float | np.ndarray:
        """Smallest row value at ``U`` (2, N), or per input of a stack ``U`` (K, 2, N) as a (K,)
        array; while every ``U`` is in the box given as ``alpha``, only over the rows within
        reach (the others are > 1e-6: the sign of a ``≥ -tol`` test is unchanged)."""
        if not self.target.size:
            return np.inf if U.ndim == 2 else np.full(U.shape[0], np.inf)
        if self._kern is not None:
            return self._margin_compiled(U)
        rows = self._full
        if self._near is not None and (np.abs(U) <= self._ulim).all():
            rows = self._near
        i, j, tp, ri, oc, od, to, walls, tw = rows
        dt, beta, lam = self.dt, self.beta, self.lam
        V1 = self.V + U * dt
        speed = np.sqrt((V1 * V1).sum(axis=-2))
        s1 = stopping_distance(speed, beta, lam)
        # k(σ) = s(σ)/σ per robot (the approach distance φ = (nᵀv)⁺ k), shared by the
        # integrators: the same elementwise operations as approach_distance on indexed copies
        k1 = None
        if ri is not None or walls is not None:
            sig = np.maximum(speed, 1e-9)
            eps = self._eps
            root = np.sqrt(sig * sig + eps * eps)
            k1 = sig / (2.0 * beta) + lam * ((root - eps) / sig)
        # every integrator gain at once: a leading axis over cs (the minimum is exact, so the
        # same value as one pass per gain)
        nc = len(self.cs)
        cc = self._gains.get(U.ndim)
        if cc is None:
            cc = self._gains[U.ndim] = np.array([c * dt * dt for c in self.cs]).reshape(
                (nc,) + (1,) * U.ndim
            )
        P1 = self._PV + cc * U
        worst = np.full((nc, *U.shape[:-2]), np.inf)
        if i.size:
            dp = P1[..., i] - P1[..., j]
            val = np.sqrt((dp * dp).sum(-2)) - self.d_min - s1[..., i] - s1[..., j]
            worst = np.minimum(worst, (val - tp).min(-1))
        if ri is not None and ri.size:
            dp = P1[..., ri] - oc
            d = np.sqrt((dp * dp).sum(-2))
            phi = np.maximum(((-dp / d[..., None, :]) * V1[..., ri]).sum(axis=-2), 0.0)
            phi = phi * k1[..., ri]
            worst = np.minimum(worst, (d - od - phi - to).min(-1))
        if walls is not None and walls[0].size:
            wi, _ww, wn, woff = walls
            phi = np.maximum((wn * V1[..., wi]).sum(axis=-2), 0.0) * k1[..., wi]
            val = woff - (wn * P1[..., wi]).sum(-2) - phi
            worst = np.minimum(worst, (val - tw).min(-1))
        worst = worst.min(0)
        return float(worst) if U.ndim == 2 else worst
