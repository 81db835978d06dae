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

__all__ = ["ExactCheck", "approach_distance", "backup_input", "backup_rows", "stopping_distance"]

_TINY = 1e-12
_CODES = {"collision": 0, "obstacle": 1, "arena": 4}  # formation.safety.problem.KINDS
#: Tolerance δ [m] of the exact discrete check (clearance lost at most δ/γ, 0.33 mm at γ = 0.03).
CHECK_DELTA = 1e-5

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


def backup_input(V: np.ndarray, beta: np.ndarray, dt: float) -> np.ndarray:
    """(2, N) backup input ``-min(β, σ/Δt) v̂`` [m/s²]: brake along the velocity, never reverse."""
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

    Returns a dict with ``kind`` ("collision"/"obstacle"/"arena" codes as strings), ``a``, ``b``,
    ``ca``, ``cb`` (2, m), ``rhs``, ``rhs_safe``, ``h`` (m,), ``other``.  ``rhs`` asks for the
    recovery target ``(1 - γ)h`` at every ``h`` (also ``h < 0``: come back into the safe set);
    ``rhs_safe`` for the certified ``min(h, (1 - γ)h)``, which the backup always meets (the
    filter solves with it when the recovery rows are jointly infeasible).
    """
    lam = 0.5 * dt
    g = min(1.0, gain * dt)
    Ub = backup_input(V, beta, dt)
    if U0 is None:
        U0 = Ub
    V0 = V + U0 * dt
    s0_speed = np.sqrt((V0 * V0).sum(axis=0))
    # tangent of s(‖v + uΔt‖) at U0: s0 + grad·(u - u0), grad = Δt (v'/β + λ v̂')
    eps = beta * dt
    grad = dt * (V0 / beta + lam * V0 / np.sqrt(s0_speed * s0_speed + eps * eps))
    sb = stopping_distance(s0_speed, beta, lam) - (grad * U0).sum(axis=0)  # value at u = 0
    speed = np.sqrt((V * V).sum(axis=0))
    s = stopping_distance(speed, beta, lam)

    def target(h):
        # recovery: (1 - γ)h also for h < 0 (noise put the state outside: ask to come back);
        # the certified target min(h, (1 - γ)h), which the backup always meets, goes to
        # "rhs_safe" (the filter falls back to it when the recovery rows are infeasible)
        return (1.0 - g) * h

    out: dict[str, list] = {k: [] for k in ("kind", "a", "b", "ca", "cb", "rhs", "h", "other")}
    i, j = pairs
    if i.size:
        dp, d = pair_distances(P, i, j)
        h = d - d_min - s[i] - s[j]
        t = target(h)
        for c in cs:
            Pb, _ = _next(P, V, Ub, dt, c)
            db = Pb[:, i] - Pb[:, j]
            dn = np.sqrt((db * db).sum(axis=0))
            n = db / np.maximum(dn, _TINY)
            ai = (c * dt * dt) * n - grad[:, i]
            aj = -(c * dt * dt) * n - grad[:, j]
            lin = (c * dt * dt) * n
            K = dn - d_min - sb[i] - sb[j] - (lin * (Ub[:, i] - Ub[:, j])).sum(0)
            _append(out, "collision", i, j, -ai, -aj, K - t, h, np.full(i.size, -1))
    if obs_centers.shape[1]:
        # static obstacle: h = d - D - φ(v), φ = (n̂ᵀv)⁺ k(σ), n̂ from the robot to the centre
        # (the braking path is straight; its approach only shrinks as the robot passes)
        N = P.shape[1]
        M = obs_centers.shape[1]
        ri = np.repeat(np.arange(N), M)
        oj = np.tile(np.arange(M), N)
        eps_r = (beta * dt)[ri]
        beta_r = beta[ri]
        dp = P[:, ri] - obs_centers[:, oj]
        d = np.sqrt((dp * dp).sum(axis=0))
        h = d - obs_dmin[oj] - approach_distance(-dp / d, V[:, ri], beta_r, lam, eps_r)
        t = target(h)
        # the velocity after the backup step is the same for both integrators: its k(σ),
        # k'(σ) and v̂ per robot once (the elementwise steps of approach_distance/_approach_grad)
        kb, dkb, vhb = _k_terms(V + Ub * dt, beta, lam, beta * dt)
        kr, dkr, Vr, vhr = kb[ri], dkb[ri], (V + Ub * dt)[:, ri], vhb[:, ri]
        for c in cs:
            Pb, _Vb1 = _next(P, V, Ub, dt, c)
            db = Pb[:, ri] - obs_centers[:, oj]
            dn = np.sqrt((db * db).sum(axis=0))
            n = db / np.maximum(dn, _TINY)
            m = -n
            a = (m * Vr).sum(axis=0)
            phi = np.maximum(a, 0.0) * kr
            gphi = dt * ((m * kr + vhr * (a * dkr)) * (a > 0.0))
            ai = (c * dt * dt) * n - gphi
            K = dn - obs_dmin[oj] - phi - (ai * Ub[:, ri]).sum(0)
            _append(out, "obstacle", ri, ri, -ai, 0.0 * ai, K - t, h, obs_index[oj])
    if walls is not None:
        # wall: h = (off - nᵀp) - margin - φ(v), φ = (nᵀv)⁺ k(σ), n the outward normal
        wi, ww, wn, woff = walls
        eps_w = (beta * dt)[wi]
        beta_w = beta[wi]
        h = woff - (wn * P[:, wi]).sum(0) - approach_distance(wn, V[:, wi], beta_w, lam, eps_w)
        t = target(h)
        # φ and its gradient at the backup velocity do not depend on the integrator
        Vb1 = V + Ub * dt
        phi = approach_distance(wn, Vb1[:, wi], beta_w, lam, eps_w)
        gphi = dt * _approach_grad(wn, Vb1[:, wi], beta_w, lam, eps_w)
        for c in cs:
            Pb, _Vb1 = _next(P, V, Ub, dt, c)
            ai = -(c * dt * dt) * wn - gphi
            K = woff - (wn * Pb[:, wi]).sum(0) - phi - (ai * Ub[:, wi]).sum(0)
            _append(out, "arena", wi, wi, -ai, 0.0 * ai, K - t, h, ww)
    if not out["rhs"]:
        z = np.zeros(0)
        zi = np.zeros(0, dtype=np.intp)
        return {
            "kind": np.zeros(0, dtype=np.int8),
            "a": zi,
            "b": zi,
            "ca": np.zeros((2, 0)),
            "cb": np.zeros((2, 0)),
            "rhs": z,
            "rhs_safe": z,
            "h": z,
            "other": zi,
        }
    res = {
        k: np.concatenate(v, axis=-1) if k in ("ca", "cb") else np.concatenate(v)
        for k, v in out.items()
    }
    # certified right-hand side: target min(h, (1 - γ)h) instead of the recovery (1 - γ)h
    res["rhs_safe"] = res["rhs"] + np.maximum(-g * res["h"], 0.0)
    # unit-norm rows: the raw coefficients are O(Δt²), badly scaled for a solver's tolerances
    norm = np.sqrt((res["ca"] ** 2).sum(0) + (res["cb"] ** 2).sum(0))
    norm = np.maximum(norm, _TINY)
    res["ca"] = res["ca"] / norm
    res["cb"] = res["cb"] / norm
    res["rhs"] = res["rhs"] / norm
    res["rhs_safe"] = res["rhs_safe"] / norm
    return res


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
    integrators: ≥ 0 means every condition holds up to ``δ`` [m].  Then ``{h ≥ -δ/γ}`` is
    invariant (the fixed point of ``h⁺ = (1 - γ)h - δ``), and the backup, with ``h⁺ ≥ h``, passes
    at every state in it.  The QP rows ask for ``min(h, (1 - γ)h)``: the ``δ`` between the two
    absorbs the small under-estimate of the linearized stopping distance near its linearization
    point.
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
    ):
        self.P, self.V, self.beta, self.dt, self.cs = P, V, beta, dt, cs
        self.lam = 0.5 * dt
        g = min(1.0, gain * dt)
        s = stopping_distance(np.sqrt((V * V).sum(axis=0)), beta, self.lam)
        i, j = pairs
        N = P.shape[1]
        M = obs_centers.shape[1]
        # rows as (first body index, second body index or -1, fixed point, constant D)
        self.i, self.j = i, j
        self.d_min = d_min
        h0 = []
        if i.size:
            h0.append(np.hypot(*(P[:, i] - P[:, j])) - d_min - s[i] - s[j])
        if M:
            self.ri = np.repeat(np.arange(N), M)
            oj = np.tile(np.arange(M), N)
            self.oc = obs_centers[:, oj]
            self.od = obs_dmin[oj]
            self.br = beta[self.ri]
            self.er = (beta * dt)[self.ri]
            dp = P[:, self.ri] - self.oc
            d = np.sqrt((dp * dp).sum(axis=0))
            h0.append(
                d - self.od - approach_distance(-dp / d, V[:, self.ri], self.br, self.lam, self.er)
            )
        else:
            self.ri = None
        self.walls = walls
        if walls is not None:
            wi, _ww, wn, woff = walls
            self.bw = beta[wi]
            self.ew = (beta * dt)[wi]
            h0.append(
                woff
                - (wn * P[:, wi]).sum(0)
                - approach_distance(wn, V[:, wi], self.bw, self.lam, self.ew)
            )
        sizes = [x.size for x in h0]
        h0 = np.concatenate(h0) if h0 else np.zeros(0)
        self.target = np.minimum(h0, (1.0 - g) * h0 - delta)
        # per-block targets, and the position before the input term (U-independent)
        cuts = np.cumsum(sizes)[:-1]
        parts = np.split(self.target, cuts) if sizes else []
        it = iter(parts)
        self._t_pair = next(it) if i.size else None
        self._t_obs = next(it) if M else None
        self._t_wall = next(it) if walls is not None else None
        self._PV = P + V * dt
        self._eps = beta * dt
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
        rows = self._full
        if self._near is not None and np.all(np.abs(U) <= self._ulim):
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
        worst = np.full(U.shape[:-2], np.inf)
        for c in self.cs:
            P1 = self._PV + (c * dt * dt) * U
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
        return float(worst) if U.ndim == 2 else worst
