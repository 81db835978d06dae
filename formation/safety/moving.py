"""Barriers in the frame of a moving obstacle (default form, one moving obstacle, no walls).

Braking to rest cannot certify a robot against an obstacle that keeps moving: a robot at rest in
its path is run over.  When the scene has exactly one obstacle, moving (velocity ``v_o``,
declared acceleration bound ``a_o`` [m/s²]), and no wall, every robot gets the same *evasive*
backup: brake the velocity relative to the obstacle's motion plus an outward drift,

    w̃_i = v_i - v_o - κ m̂_i,   m̂_i = (p_i - c)/‖p_i - c‖,   κ = 2 a_o Δt,
    u_b,i = -min(β_i, ‖w̃_i‖/Δt) ŵ̃_i                 (in the box: ‖u_b,i‖ ≤ β_i ≤ α_i)

i.e. come to rest in the obstacle's frame and ride along with it, drifting away at κ (which
cancels the velocity the obstacle can gain within a held step).  With ``β' = (1 - ν)β - a_o``,
``σ̄ = max(‖w̃‖, σ_f)`` and ``s̄ = s'(σ̄)`` the stopping ball with ``β'``:

    h_ij = ‖p_i - p_j‖ - d_min - min(s̄_i + s̄_j, B2_ij)                       (robot pair)
    B2 = (‖w̃_i - w̃_j‖ + κ(s̄_i + s̄_j)/D) (max(σ̄_i, σ̄_j)/β' + Δt)          (co-moving bound)
    h_io = ‖p_i - c‖ - D - (a_i)⁺ s̄_i/σ̄_i - a_o σ̄_i²/(4β'²),  a_i = -m̂_iᵀw̃_i   (obstacle)

Every ``h`` is non-decreasing along the backup of all robots at once, for every obstacle
acceleration within its bound (docs/safety.md, *Moving obstacle: the obstacle's frame*, with the
assumptions and what is not guaranteed).  The rows are the discrete condition
``h(x⁺) ≥ min(h, (1 - γ)h)`` made robust to the obstacle's motion within the step (centre within
``½a_oΔt²`` of ``c + v_oΔt``, velocity within ``a_oΔt`` of ``v_o``) and linearized so that the
backup is a feasible point; :class:`FrameCheck` evaluates the exact robust condition.
"""

from __future__ import annotations

import functools

import numpy as np

from formation.errors import FormationError
from formation.safety.backup import (
    CHECK_DELTA,
    backup_input,
    check_delta,
    pair_distances,
    rows_part,
    stopping_distance,
)

__all__ = [
    "FrameCheck",
    "FrameState",
    "frame_backup",
    "frame_obstacle",
    "frame_problem",
    "frame_rows",
    "frame_sensing_radius",
]

_TINY = 1e-12
_SQRT2 = float(np.sqrt(2.0))
#: Flee speed κ of the backup, as a multiple of ``a_oΔt`` (the velocity the obstacle can gain
#: within one step, which a held input cannot see): κ = 2 a_oΔt.
FLEE_FACTOR = 2.0
#: Share ν/β of the braking bound kept back for the turning of the flee direction (docs).
TURN_SHARE = 0.05


def params(beta: np.ndarray, a_o: float, dt: float, D: float):
    """``β' = (1 - ν)β - a_o`` (N,), flee speed ``κ = 2a_oΔt`` and speed floor ``σ_f``."""
    bp = (1.0 - TURN_SHARE) * beta - a_o
    if np.any(bp <= 0.0):
        raise FormationError(
            f"moving obstacle: declared accel_max {a_o} m/s² is not below the robots' braking "
            f"bound {float(np.min(beta))} m/s² × {1.0 - TURN_SHARE}; no robot could come to rest "
            "in its frame"
        )
    kappa = FLEE_FACTOR * a_o * dt
    return bp, kappa, _floor(a_o, dt, kappa, D)


def _s(speed, bp, dt, floor):
    """``s̄(σ) = s'(max(σ, σ_f))``: the stopping distance in the obstacle frame, floored at the
    speed the obstacle's acceleration can give within one step."""
    return stopping_distance(np.maximum(speed, floor), bp, 0.5 * dt, bp * dt)


_ADD = np.add.reduce
_MIN = np.minimum.reduce  # ndarray.min's reduction, without the method's wrapper


def _sum2(x):
    """``x.sum(axis=0)`` (the same reduction, without the method's wrapper)."""
    return _ADD(x, 0)


def _unit(x):
    n = np.sqrt((x * x).sum(axis=0))
    return x / np.maximum(n, _TINY), n


def relative(P, V, center, v_o, kappa):
    """``w̃ = v - v_o - κ m̂`` (2, N), ``m̂ = (p - c)/‖p - c‖``: the velocity relative to the
    obstacle's motion plus an outward drift at speed κ."""
    m, _ = _unit(P - center[:, None])
    return V - v_o[:, None] - kappa * m


def frame_backup(P, V, center, v_o, beta, a_o, dt) -> np.ndarray:
    """(2, N) evasive backup: brake ``w̃`` (velocity relative to the obstacle's motion and an
    outward drift κ) at ``β``, ``-min(β, ‖w̃‖/Δt) ŵ̃``."""
    kappa = FLEE_FACTOR * a_o * dt
    return backup_input(relative(P, V, center, v_o, kappa), beta, dt)


def frame_sensing_radius(P, V, center, v_o, beta, alpha, a_o, dt, d_min, D) -> float:
    """Smallest sensing radius [m] at which no pair can enter with ``h ≤ 0`` within a step:
    ``d_min + 2 s̄(σ̃_max + (√2 α_max + a_o)Δt + κ) + 2((σ̃_max + κ)Δt + √2 α_max Δt²)``,
    ``σ̃_max`` the largest ``‖w̃‖`` (a pair's relative velocity ``w_i - w_j`` is at most
    ``2(σ̃_max + κ)``; ``h ≥ d - d_min - s̄_i - s̄_j``; ``‖u‖ ≤ √2 α`` in the box)."""
    bp, kappa, floor = params(beta, a_o, dt, D)
    W = relative(P, V, center, v_o, kappa)
    sig = float(np.sqrt((W * W).sum(axis=0)).max()) if W.size else 0.0
    amax = _SQRT2 * float(np.max(alpha))  # the largest ‖u‖ in the box
    s = float(_s(sig + (amax + a_o) * dt + kappa, float(np.min(bp)), dt, floor))
    return d_min + 2.0 * s + 2.0 * ((sig + kappa) * dt + amax * dt * dt)


def _approach(xhat, Wt, sig, extra, bp, dt, floor, a_o, xturn=0.0):
    """``φ = (a + e)⁺ k̄(σ + e) + μ(σ + e)`` (N,) and its parts: the approach distance of a
    robot braking in the obstacle frame, ``a = -x̂ᵀw̃`` the approach speed along the line of
    centres (``x̂`` outward), ``k̄(σ) = s̄(σ)/σ̄``, ``μ(σ) = a_o σ̄²/(4β'²)`` (what the obstacle's
    acceleration can add to the approach while the robot brakes), ``σ̄ = max(σ, σ_f)``; ``e`` is
    the worst-case addition ``extra`` (next states; 0 now), ``xturn`` the worst-case addition to
    ``a`` from the uncertain line of centres."""
    a = -(xhat * Wt).sum(axis=0) + extra + xturn
    sg = np.maximum(sig + extra, floor)
    # k̄ → 0 at rest (s̄(0) = 0): with a_o = 0 the floor is 0, and a robot exactly at rest in
    # the frame (the backup's last step makes w̃ = 0 exactly) must not give 0/0
    k = _s(sg, bp, dt, floor) / np.maximum(sg, _TINY)
    mu = a_o * sg * sg / (4.0 * bp * bp)
    return np.maximum(a, 0.0) * k + mu, a, sg, k, mu


def _floor(a_o, dt, kappa, D):
    """``σ_f = a_oΔt + 2κa_oΔt²/D``: the largest worst-case addition to a relative speed."""
    return a_o * dt + 2.0 * kappa * a_o * dt * dt / D


def _co_moving(W, sig, s, i, j, bp, dt, floor, kappa, D, turn=None):
    """``B2 = (‖w̃_i - w̃_j‖ + ρ) T`` per pair, ``ρ = κ(s̄_i + s̄_j)/D``,
    ``T = max(σ̄_i, σ̄_j)/β' + Δt`` with ``σ̄ = max(σ, σ_f)``; ``turn`` (N,) adds the turning
    of m̂ by the obstacle's position uncertainty to ``‖w̃_i - w̃_j‖`` (next states).
    Returns ``B2`` and its parts ``(dr, nr, sb, T, rho, k)``, ``k`` the robot of the max."""
    dr = W[:, i] - W[:, j]
    nr = np.sqrt((dr * dr).sum(axis=0))
    if turn is not None:
        nr = nr + turn[i] + turn[j]
    sb = np.maximum(sig, floor)
    bpm = np.minimum(bp[i], bp[j])
    T = np.maximum(sb[i], sb[j]) / bpm + dt
    rho = kappa * (s[i] + s[j]) / D
    k = np.where(sb[i] >= sb[j], i, j)
    return (nr + rho) * T, (dr, nr, sb, T, rho, k, bpm)


class FrameState:
    """The state terms of the obstacle-frame barriers at one sample, computed once per cycle and
    shared by the rows (:meth:`rows`, at the backup and at the cutting-plane points), the exact
    check (:class:`FrameCheck`) and the backup (:attr:`Ub`).

    Parameters are those of :func:`frame_rows`.  Attributes: ``bp`` (N,) ``β'``, ``kappa`` κ,
    ``floor`` σ_f, ``W`` (2, N) ``w̃``, ``Ub`` (2, N) the evasive backup input [m/s²], ``h_o``
    (N,) and ``h_p`` (one per pair) the obstacle and pair barriers [m] with their certified targets
    ``t_o``, ``t_p``.  Every value is the same floating-point expression, with the same operands
    in the same order, as in the per-call form (so the rows and margins are bit for bit those of
    evaluating each call from the state)."""

    def __init__(
        self, P, V, beta, dt, gain, pairs, d_min, center, v_o, a_o, D, index, cs, kernels=None
    ):
        bp, kappa, floor = params(beta, a_o, dt, D)
        #: the compiled frame kernels (:func:`formation.safety._frame_kernels.load`), or None
        self._kern = kernels
        self.bp, self.kappa, self.floor = bp, kappa, floor
        self.P, self.V, self.dt, self.a_o, self.D, self.d_min = P, V, dt, a_o, D, d_min
        self.center, self.v_o, self.index, self.cs = center, v_o, index, tuple(cs)
        self.g = min(1.0, gain * dt)
        i, j = pairs
        self.i, self.j = i, j
        # the constants of s̄, s̄' and μ (each the same product as in the expressions)
        eps = bp * dt
        self._eps, self._eps2, self._lam = eps, eps * eps, 0.5 * dt
        self._2bp, self._4bp2, self._2bp2 = 2.0 * bp, 4.0 * bp * bp, 2.0 * bp * bp
        self._bpm = np.minimum(bp[i], bp[j])
        if kernels is not None and self._state_compiled(P, V, beta, dt, center, v_o) < 0:
            pass  # the state terms by the compiled kernel (a coincident pair: numpy, its error)
        else:
            self._state_numpy(P, V, beta, dt, center, v_o, d_min)
        # per-cycle constants of the next states (integrator gains on a leading axis)
        self._PV = P + V * dt
        self._cn = (center + v_o * dt)[:, None]
        self._vo = v_o[:, None]
        self._kc = kappa * a_o * dt * dt
        self._aodt = a_o * dt
        self._halfD = 0.5 * D
        self._half_ao = 0.5 * a_o * dt * dt
        gains = [c * dt * dt for c in self.cs]
        self._cc = np.array(gains).reshape(1, -1, 1)  # (1, C, 1)
        self._ncc = np.array([-c for c in gains]).reshape(1, -1, 1)
        self._cc4 = self._cc.reshape(1, -1, 1, 1)
        self._crow = np.arange(len(gains))[:, None]  # the integrator index, against (C, pairs)
        self._any2 = bool(self.use2.any())
        self._layout = None
        self._full: dict = {}  # the per-robot constants broadcast to an evaluation's shape
        self._memo = None  # (U, a copy of U, next-state terms) of the last single check

    def _state_compiled(self, P, V, beta, dt, center, v_o) -> int:
        """The state terms of :meth:`_state_numpy` by
        :func:`formation.safety._frame_kernels.frame_state` (the same numbers; the backup by
        the backup form's compiled kernel); returns its coincident-pair index (-1: none)."""
        from formation.safety import _kernels

        N, R = P.shape[1], self.i.size
        W = np.empty((2, N))
        h_o, t_o = np.empty(N), np.empty(N)
        h_p, t_p, b2, ss, hyp = (np.empty(R) for _ in range(5))
        use2 = np.empty(R, bool)
        bad = self._kern.frame_state(
            P, V, center, v_o, self.kappa, self.D, self.d_min, self.a_o, self.floor, self._lam,
            dt, 1.0 - self.g, self.bp, self._2bp, self._eps, self._eps2, self._4bp2, self._bpm,
            self.i, self.j, W, h_o, t_o, h_p, t_p, b2, ss, use2, hyp,
        )  # fmt: skip
        if bad >= 0:
            return bad
        self.W, self.h_o, self.t_o = W, h_o, t_o
        self.Ub = backup_input(W, beta, dt, kernels=_kernels.load())
        self.use2, self._ss, self.b2, self.h_p, self.t_p, self._hyp = use2, ss, b2, h_p, t_p, hyp
        return -1

    def _state_numpy(self, P, V, beta, dt, center, v_o, d_min):
        """``w̃``, the backup, the obstacle and pair barriers with their targets, the co-moving
        bounds and the exact check's pair distances (numpy; the reference)."""
        bp, kappa, floor, a_o, D = self.bp, self.kappa, self.floor, self.a_o, self.D
        i, j = self.i, self.j
        xh, d_o = _unit(P - center[:, None])  # m̂ of relative(), and the centre distance
        W = V - v_o[:, None] - kappa * xh
        self.W = W
        self.Ub = backup_input(W, beta, dt)
        sig = np.sqrt(_sum2(W * W))
        s = _s(sig, bp, dt, floor)
        self.h_o = d_o - D - _approach(xh, W, sig, 0.0, bp, dt, floor, a_o)[0]
        self.t_o = self._target(self.h_o)
        if i.size:
            dp, d = pair_distances(P, i, j)
            b2, _ = _co_moving(W, sig, s, i, j, bp, dt, floor, kappa, D)
            ss = s[i] + s[j]
            self.use2 = b2 < ss
            self._ss = ss
            self.b2 = b2
            self.h_p = d - d_min - np.minimum(ss, b2)
            self.t_p = self._target(self.h_p)
            self._hyp = np.hypot(*dp)  # the exact check's pair distances
        else:
            self.use2 = np.zeros(0, bool)
            self.b2 = self.h_p = self.t_p = self._hyp = self._ss = np.zeros(0)

    def _target(self, h):
        return np.where(h >= 0.0, (1.0 - self.g) * h, h)

    def _c(self, shape):
        """``(β', 2β', ε, ε², 4β'², 2β'²)`` broadcast to ``shape`` (C, [K,] N), contiguous: the
        same values, without numpy's broadcasting in each operation on these small arrays."""
        hit = self._full.get(shape)
        if hit is None:
            base = (self.bp, self._2bp, self._eps, self._eps2, self._4bp2, self._2bp2)
            hit = self._full[shape] = tuple(np.broadcast_to(x, shape).copy() for x in base)
        return hit

    def _sbar(self, x):
        """``s'(x)`` for ``x ≥ σ_f`` (:func:`stopping_distance` with ``β'``, ``λ = Δt/2``,
        ``ε = β'Δt``): ``_s`` without its floor, which ``x`` already meets."""
        _bp, b2, eps, eps2, _b4, _b22 = self._c(x.shape)
        xx = x * x
        return xx / b2 + self._lam * (np.sqrt(xx + eps2) - eps)

    def _dsbar(self, speed):
        """``ds̄/dσ`` at ``speed`` (0 below the floor σ_f)."""
        bp, _b2, _eps, eps2, _b4, _b22 = self._c(speed.shape)
        g = speed / bp + 0.5 * self.dt * speed / np.sqrt(speed * speed + eps2)
        return g * (speed > self.floor)

    def _next(self, U, cc):
        """Next-state terms for the input ``U`` (2, N) or a stack (2, K, N), for every
        integrator gain at once (``cc``: the gains c·Δt², on axis 1 of the result): the next
        position ``P⁺``, the next distance ``r⁺`` to the nominal obstacle centre ``c + v_oΔt``
        and its direction ``m̂⁺``, the nominal next ``w̃⁺`` (obstacle velocity ``v_o``), the
        worst-case addition to each ``‖w̃⁺‖`` — ``a_oΔt`` (the obstacle's velocity change,
        common to all robots) plus ``turn = κ a_oΔt²/max(r⁺, D/2)`` (its position change,
        ≤ ½a_oΔt², turns m̂ by at most twice that over ``r⁺``) — ``turn`` and
        ``max(r⁺, D/2)``; of shape (2, C, [K,] N) or (C, [K,] N)."""
        dt = self.dt
        col = (2,) + (1,) * U.ndim  # a (2,) vector against (2, C, [K,] N)
        if U.ndim == 2:
            PV, V = self._PV[:, None, :], self.V
        else:
            PV, V = self._PV[:, None, None, :], self.V[:, None, :]
        P1 = PV + cc * U[:, None]
        rel = P1 - self._cn.reshape(col)
        r1 = np.sqrt(_sum2(rel * rel))
        m1 = rel / np.maximum(r1, _TINY)
        VU = V + U * dt - self._vo.reshape(col[:-1])
        W1 = VU[:, None] - self.kappa * m1
        rD = np.maximum(r1, self._halfD)
        turn = self._kc / rD
        return P1, r1, m1, W1, self._aodt + turn, turn, rD

    def _terms(self, U, cc, pairs: bool = True) -> dict:
        """The next-state terms shared by the rows and the exact check at the input ``U``
        (2, N) or (2, K, N), every integrator gain at once: those of :meth:`_next`, ``n1 =
        ‖w̃⁺‖``, ``sgd = ‖w̃⁺‖ + extra``, ``sg = max(sgd, σ_f)``, ``s1 = s̄(sgd)``, the
        obstacle's ``xturn``, approach speed ``a``, ``k = k̄``, ``phi = φ⁺`` and, with
        ``pairs``, the co-moving bound ``b2`` with its parts ``dr``, ``nr0``, ``nr``, ``T``,
        ``ss = s̄_i + s̄_j``, ``rho``."""
        dt, a_o = self.dt, self.a_o
        P1, r1, m1, W1, extra, turn, rD = self._next(U, cc)
        n1 = np.sqrt(_sum2(W1 * W1))
        sgd = n1 + extra
        sg = np.maximum(sgd, self.floor)
        s1 = self._sbar(sg)
        t = {"P1": P1, "r1": r1, "m1": m1, "W1": W1, "extra": extra, "turn": turn}
        t.update(n1=n1, sgd=sgd, sg=sg, s1=s1)
        i, j = self.i, self.j
        if pairs and i.size:
            dr = W1.take(i, -1) - W1.take(j, -1)
            nr0 = np.sqrt(_sum2(dr * dr))
            nr = nr0 + turn.take(i, -1) + turn.take(j, -1)
            sgi, sgj = sg.take(i, -1), sg.take(j, -1)
            T = np.maximum(sgi, sgj) / self._bpm + dt
            ss = s1.take(i, -1) + s1.take(j, -1)
            rho = self.kappa * ss / self.D
            t.update(dr=dr, nr0=nr0, nr=nr, sgi=sgi, sgj=sgj, T=T, ss=ss, rho=rho)
            t["b2"] = (nr + rho) * T
        xturn = n1 * a_o * dt * dt / rD
        a = -_sum2(m1 * W1) + extra + xturn
        k = s1 / np.maximum(sg, _TINY)
        b4 = self._c(sg.shape)[4]
        t.update(a=a, k=k, phi=np.maximum(a, 0.0) * k + a_o * sg * sg / b4)
        return t

    def rows(self, U0: np.ndarray | None = None, cut: bool = False) -> dict[str, np.ndarray]:
        """The rows of :func:`frame_rows` at this state (same arguments ``U0``, ``cut``).  The
        cutting planes at the input of the exact check's last single evaluation reuse its
        next-state terms (the filter cuts at the input it has just checked)."""
        if U0 is None:
            U0 = self.Ub
        Ud = U0 if cut else self.Ub
        if self._kern is not None:
            return self._rows_compiled(U0, Ud)
        dt, a_o, D, kappa, floor = self.dt, self.a_o, self.D, self.kappa, self.floor
        i, j = self.i, self.j
        cc = self._cc
        memo = self._memo
        if cut and memo is not None and memo[0] is U0 and np.array_equal(memo[1], U0):
            t = memo[2]
        else:
            t = self._terms(Ud, cc, self._any2)
        Pd, rd, md, Wd, extra = (t[k] for k in ("P1", "r1", "m1", "W1", "extra"))
        sigd, sg = t["n1"], t["sg"]
        wdh = Wd / np.maximum(sigd, _TINY)
        # tangent of the convex s̄(‖w̃⁺(u)‖ + extra) at U0 (m̂ of w̃⁺ held at Pd); at U0 = Ud
        # (cutting planes) w̃⁺(U0) is Wd, the same expression, and the tangent's terms are the
        # co-moving bound's
        gs = None
        if U0 is Ud:
            gs = grad = (dt * self._dsbar(t["sgd"]))[None] * wdh
            s0 = t["s1"]
        else:
            W0 = (self.V + U0 * dt - self._vo)[:, None] - kappa * md
            sig0 = np.sqrt(_sum2(W0 * W0))
            w0hat = W0 / np.maximum(sig0, _TINY)
            sr = sig0 + extra
            grad = (dt * self._dsbar(sr))[None] * w0hat
            s0 = self._sbar(np.maximum(sr, floor))
        sb = s0 - _sum2(grad * U0[:, None])
        C, N, R = cc.shape[1], Ud.shape[1], i.size
        ca = np.empty((2, C, R + N))
        cb = np.empty((2, C, R + N))
        rhs = np.empty((C, R + N))
        if R:
            dP = Pd.take(i, -1) - Pd.take(j, -1)
            dn = np.sqrt(_sum2(dP * dP))
            n = dP / np.maximum(dn, _TINY)
            ln, nln = cc * n, self._ncc * n
            Udi, Udj = Ud.take(i, -1), Ud.take(j, -1)
            base = dn - self.d_min - _sum2(ln * (Udi - Udj)[:, None])
            ai = ln - grad.take(i, -1)
            aj = nln - grad.take(j, -1)
            K = base - sb.take(i, -1) - sb.take(j, -1)
            use2 = self.use2
            if self._any2:
                # co-moving bound at Ud: value and gradient (m̂ held fixed)
                if gs is None:  # ∂s̄⁺/∂u per robot
                    gs = (dt * self._dsbar(t["sgd"]))[None] * wdh
                dr, nr0, nr, T, rho = (t[k] for k in ("dr", "nr0", "nr", "T", "rho"))
                bpm = self._bpm
                km = np.where(t["sgi"] >= t["sgj"], i, j)
                rh = dr / np.maximum(nr0, _TINY)
                wk = wdh[:, self._crow, km]  # w̃⁺/‖w̃⁺‖ and σ̄ of each pair's robot k
                sk = sg[self._crow, km]
                gT = (dt / bpm) * wk * (sk > floor)  # ∂T/∂u_k, k the max robot
                fac = nr + rho
                kd = kappa / D
                gi = T * (dt * rh + kd * gs.take(i, -1)) + fac * gT * (km == i)
                gj = T * (-dt * rh + kd * gs.take(j, -1)) + fac * gT * (km == j)
                K2 = base - t["b2"] + _sum2(gi * Udi[:, None]) + _sum2(gj * Udj[:, None])
                ai = np.where(use2, ln - gi, ai)
                aj = np.where(use2, nln - gj, aj)
                K = np.where(use2, K2, K)
            ca[..., :R] = -ai
            cb[..., :R] = -aj
            rhs[:, :R] = K - self.t_p
        # obstacle: φ⁺ at Ud and its gradient (x̂⁺ and m̂ held)
        a, k, phi = t["a"], t["k"], t["phi"]
        dsg = self._dsbar(sg)  # s̄'(σ)
        above = sg > floor
        dk = np.where(above, (dsg - k) / np.maximum(sg, _TINY), 0.0)  # k̄'(σ)
        dmu = np.where(above, a_o * sg / self._c(sg.shape)[5], 0.0)
        gphi = dt * ((a > 0.0) * (k * -md + (np.maximum(a, 0.0) * dk) * wdh) + dmu * wdh)
        ao = cc * md - gphi
        K = rd - self._half_ao - D - phi - _sum2(ao * Ud[:, None])
        ca[..., R:] = -ao
        cb[..., R:] = 0.0 * ao
        rhs[:, R:] = K - self.t_o
        ca = ca.reshape(2, -1)
        cb = cb.reshape(2, -1)
        norm = np.maximum(np.sqrt(_sum2(ca**2) + _sum2(cb**2)), _TINY)
        res = dict(self.layout())
        res["ca"] = ca / norm
        res["cb"] = cb / norm
        res["rhs"] = rhs.reshape(-1) / norm
        return res

    def _rows_compiled(self, U0, Ud):
        """:meth:`rows` by :func:`formation.safety._frame_kernels.frame_rows` (the same
        numbers)."""
        M = len(self.cs) * (self.i.size + Ud.shape[1])
        ca, cb, rhs = np.empty((2, M)), np.empty((2, M)), np.empty(M)
        self._kern.frame_rows(
            self._PV, self.V, U0, Ud, self._cc.reshape(-1), self._cn.reshape(-1), self.v_o,
            self.kappa, self._kc, self._aodt, self._halfD, self._half_ao, self.floor, self._lam,
            self.a_o, self.dt, self.D, self.d_min, self.bp, self._2bp, self._eps, self._eps2,
            self._4bp2, self._2bp2, self._bpm, self.i, self.j, self.use2, self._any2, self.t_p,
            self.t_o, ca, cb, rhs,
        )  # fmt: skip
        res = dict(self.layout())
        res["ca"], res["cb"], res["rhs"] = ca, cb, rhs
        return res

    def layout(self) -> dict[str, np.ndarray]:
        """The state-independent fields of the rows (kind, a, b, other; per integrator gain the
        pair rows, then the robots' obstacle rows) and the barrier values ``h``.  With every
        pair (:func:`_all_pairs`, the same arrays every cycle) the fields are read-only and
        cached, so the filter reuses its concatenated row structure; with sensed pairs they
        are built per cycle."""
        if self._layout is not None:
            return self._layout
        i, j = self.i, self.j
        N, C = self.P.shape[1], len(self.cs)
        key = (N, C, self.index, id(i), id(j))
        hit = _LAYOUTS.get(key)
        if hit is None or hit["_i"] is not i or hit["_j"] is not j:
            r = np.arange(N, dtype=np.intp)
            R = i.size
            kind = np.tile(np.r_[np.zeros(R, np.int8), np.ones(N, np.int8)], C)
            a = np.tile(np.r_[np.asarray(i, np.intp), r], C)
            b = np.tile(np.r_[np.asarray(j, np.intp), r], C)
            other = np.tile(np.r_[np.full(R, -1, np.intp), np.full(N, self.index, np.intp)], C)
            hit = {
                "kind": kind,
                "a": a,
                "b": b,
                "other": other,
                "_layout": {"nan": np.full(kind.size, np.nan), "rob_b": np.where(b != a, b, -1)},
            }
            if _PAIRS.get(N, (None,))[0] is i:  # the cached full set: the same every cycle
                for x in (kind, a, b, other, *hit["_layout"].values()):
                    x.setflags(write=False)
                if len(_LAYOUTS) > 16:
                    _LAYOUTS.clear()
                _LAYOUTS[key] = {**hit, "_i": i, "_j": j}
        lay = {k: hit[k] for k in ("kind", "a", "b", "other", "_layout")}
        lay["h"] = np.concatenate([self.h_p, self.h_o] * C)
        self._layout = lay
        return lay


_LAYOUTS: dict = {}
_PAIRS: dict = {}


def _all_pairs(N: int) -> tuple[np.ndarray, np.ndarray]:
    """Every pair ``i < j`` (``np.triu_indices(N, 1)`` as intp), read-only, cached per N."""
    hit = _PAIRS.get(N)
    if hit is None:
        i, j = np.triu_indices(N, 1)
        hit = (i.astype(np.intp), j.astype(np.intp))
        for x in hit:
            x.setflags(write=False)
        _PAIRS[N] = hit
    return hit


def frame_rows(
    P: np.ndarray,
    V: np.ndarray,
    beta: np.ndarray,
    dt: float,
    gain: float,
    pairs: tuple[np.ndarray, np.ndarray],
    d_min: float,
    center: np.ndarray,
    v_o: np.ndarray,
    a_o: float,
    D: float,
    index: int,
    cs: tuple[float, ...],
    U0: np.ndarray | None = None,
    cut: bool = False,
) -> dict[str, np.ndarray]:
    """Linear rows ``ca·u_a + cb·u_b ≤ rhs`` of the obstacle-frame barriers.

    Per pair the smaller of the two bounds at the current state is linearized: the balls
    ``s̄_i + s̄_j`` (convex in the input: tangent of the stopping distance at ``U0``, a lower
    bound) or the co-moving bound ``B2`` (tangent at the backup, exact there).  The distances
    are linearized at the backup (convex: lower bound, exact there).  So the backup meets every
    row whenever it meets the exact robust conditions (:class:`FrameCheck`).

    Parameters
    ----------
    P, V : (2, N) positions [m], velocities [m/s]; beta (N,) braking bound [m/s²]; dt [s];
    gain k [1/s] (γ = kΔt); pairs (i, j) robot pairs; d_min [m];
    center, v_o : (2,) obstacle centre [m] and velocity [m/s]; a_o its declared acceleration
    bound [m/s²]; D its robot D_min [m]; index its index among the obstacles;
    cs : integrator position gains (½ ZOH, 1 semi-implicit Euler); U0 (2, N) linearization
    point of the stopping distance (default: the backup); cut: linearize everything at ``U0``
    (cutting planes at a QP answer) instead of the distances, the co-moving bound and the
    obstacle term at the backup.

    Returns the dict of :func:`formation.safety.backup.backup_rows` (unit-norm rows; the
    target is the certified ``min(h, (1 - γ)h)``, no ``rhs_safe``): per integrator gain the
    pair rows, then the obstacle rows of every robot.  One call of :meth:`FrameState.rows`
    (the state terms are computed once per state there).
    """
    st = FrameState(P, V, beta, dt, gain, pairs, d_min, center, v_o, a_o, D, index, cs)
    return st.rows(U0, cut)


class FrameCheck:
    """The exact robust discrete conditions of :func:`frame_rows` for repeated inputs ``U``.

    ``margin(U)`` is the smallest ``h⁺_worst(U) - min(h, (1 - γ)h - δ)`` over the rows and the
    integrators, with ``h⁺_worst`` a lower bound of the next barrier value over every obstacle
    motion within its acceleration bound (relative speed ``‖w̃⁺‖ + a_oΔt + turn``, obstacle
    distance minus ``½a_oΔt²``).  Same interface as :class:`formation.safety.backup.ExactCheck`:
    ``U`` (2, N) gives a float, a stack (K, 2, N) a (K,) array (every input and every
    integrator gain in one evaluation; the minimum is exact, so the same values as one pass
    per input).  ``state``: a :class:`FrameState` of the same sample, whose terms are reused.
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
        center,
        v_o,
        a_o,
        D,
        cs,
        delta=CHECK_DELTA,
        state: FrameState | None = None,
        kernels=None,
    ):
        if state is None:
            state = FrameState(P, V, beta, dt, gain, pairs, d_min, center, v_o, a_o, D, 0, cs)
        st = self.state = state
        self.bp, self.kappa, self.floor = st.bp, st.kappa, st.floor
        self.i, self.j = st.i, st.j
        g = st.g
        self.h_pair = st._hyp - st.d_min - np.minimum(st._ss, st.b2)
        self.h_obs = st.h_o
        delta = check_delta(g, delta)
        self._tp = np.minimum(self.h_pair, (1.0 - g) * self.h_pair - delta)
        self._to = np.minimum(self.h_obs, (1.0 - g) * self.h_obs - delta)
        self.target = np.concatenate([self._tp, self._to])
        #: the compiled frame kernels (:func:`formation.safety._frame_kernels.load`), or None
        self._kern = kernels
        if kernels is not None:
            self._kargs = (
                st._PV, st.V, st._cc.reshape(-1), st._cn.reshape(-1), st.v_o, st.kappa,
                st._kc, st._aodt, st._halfD, st._half_ao, st.floor, st._lam, st.a_o, st.dt,
                st.D, st.d_min, st._2bp, st._eps, st._eps2, st._4bp2, st._bpm, st.i, st.j,
                self._tp, self._to,
            )  # fmt: skip

    def next_h(self, U: np.ndarray, c: float | None = None):
        """Worst-case next barrier values (pairs (C, ..., K), obstacle (C, ..., N)) for input
        ``U`` (2, N) or a stack (M, 2, N), for every integrator gain of the state (``c``: that
        gain only, as ``(pairs, obstacle)`` of shape (K,), (N,) for ``U`` (2, N))."""
        st = self.state
        Ut = U if U.ndim == 2 else U.transpose(1, 0, 2)
        if c is None:
            cc = st._cc if U.ndim == 2 else st._cc4
        else:
            cc = np.full((1, 1) + (1,) * (Ut.ndim - 1), c * st.dt * st.dt)
        t = st._terms(Ut, cc)
        if c is None and U.ndim == 2:  # the filter's cutting planes may follow at this input
            st._memo = (U, U.copy(), t)
        hp = None
        if st.i.size:
            dP = t["P1"].take(st.i, -1) - t["P1"].take(st.j, -1)
            hp = np.hypot(dP[0], dP[1]) - st.d_min - np.minimum(t["ss"], t["b2"])
        ho = t["r1"] - st._half_ao - st.D - t["phi"]
        if c is not None:
            ho = ho[0]
            hp = hp[0] if hp is not None else np.zeros(0)
        return hp, ho

    def margin(self, U: np.ndarray) -> float | np.ndarray:
        """The worst margin of the exact conditions at ``U`` (2, N) (a float) or at each input
        of a stack (K, 2, N) (a (K,) array); a NaN counts as failed (-inf).  With the compiled
        kernels the same numbers by :func:`formation.safety._frame_kernels.frame_margin` (the
        next-state terms are then not kept for the cutting planes, which recompute them)."""
        if self._kern is not None:
            Us = U if U.ndim == 3 else U[None]
            out = np.empty(Us.shape[0])
            self._kern.frame_margin(*self._kargs[:2], Us, *self._kargs[2:], out)
            self.state._memo = None
            return float(out[0]) if U.ndim == 2 else out
        hp, ho = self.next_h(U)
        worst = _MIN(ho - self._to, -1)
        if hp is not None:
            worst = np.minimum(worst, _MIN(hp - self._tp, -1))
        worst = _MIN(worst, 0)  # over the integrators
        if U.ndim == 2:
            m = float(worst)
            return -np.inf if m != m else m
        return np.where(np.isnan(worst), -np.inf, worst)


def frame_obstacle(obs, beta: np.ndarray) -> int | None:
    """Index of the moving obstacle whose frame the backup uses, or None.

    Only a scene with exactly one obstacle, moving (nonzero velocity or declared acceleration),
    with ``accel_max`` below every robot's braking bound, and no walls (the caller checks) is
    certified this way: a static obstacle or a wall does not move with the frame, and two
    obstacles moving differently have no common frame (docs/safety.md).
    """
    if obs.size != 1 or bool(obs.static[0]):
        return None
    if float(obs.accel[0]) >= (1.0 - TURN_SHARE) * float(np.min(beta)):
        return None
    return 0


def frame_problem(filt, P, V, obs, k: int, parts: list) -> tuple[dict, np.ndarray]:
    """Rows, exact check and backup of the obstacle-frame form for a :class:`SafetyFilter`.

    Appends the rows to ``parts`` (the filter's row blocks, as tuples) and returns the check
    dict (``exact``, ``args``, ``rows_fn``, ``count``) and the backup input (2, N).
    """
    N = P.shape[1]
    center = obs.centers[:, k]
    v_o = obs.velocities[:, k]
    a_o = float(obs.accel[k])
    beta, dt, alpha = filt._brake, filt._dt, filt._alpha
    if filt.obstacle_d_min is not None:
        D = float(filt.obstacle_d_min)
    else:
        D = float(obs.radii[k]) + filt.robot_radius + filt.obstacle_margin
    d_min = filt.d_min if filt.d_min is not None else 0.0
    if filt.d_min is None or N < 2:
        z = np.zeros(0, np.intp)
        pairs = (z, z)
    elif filt.sensing_radius is None or N < filt.sensing_from:
        pairs = _all_pairs(N)
    else:
        from scipy.spatial import cKDTree

        from formation.safety.filter import SensingRadiusError

        need = frame_sensing_radius(P, V, center, v_o, beta, alpha, a_o, dt, d_min, D)
        R = need if filt.sensing_radius == "auto" else filt.sensing_radius
        if R < need:
            raise SensingRadiusError(
                f"sensing_radius = {R} m is below {need:.4g} m, the D_min plus the stopping "
                "distances in the moving obstacle's frame (plus one step of motion): a pair could "
                f"enter the sensed set already in violation; give sensing_radius='auto' or at "
                f"least {need:.4g} m"
            )
        pr = cKDTree(P.T).query_pairs(R, output_type="ndarray")
        i = np.minimum(pr[:, 0], pr[:, 1]).astype(np.intp)
        j = np.maximum(pr[:, 0], pr[:, 1]).astype(np.intp)
        pairs = (i, j)
    last = filt._last_u
    U0 = last if last is not None and last.shape == V.shape else None
    gain = filt.collision_gain
    fk = None
    if filt._kern is not None:  # the filter's kernels resolved to numba: the frame's too
        from formation.safety import _frame_kernels

        fk = _frame_kernels.load()
    cs = filt._cs
    st = FrameState(P, V, beta, dt, gain, pairs, d_min, center, v_o, a_o, D, k, cs, kernels=fk)
    rows = st.rows(U0)
    m = rows["rhs"].size
    parts.append(rows_part(rows))
    check = {
        "exact": FrameCheck(
            P,
            V,
            beta,
            dt,
            gain,
            pairs,
            d_min,
            center,
            v_o,
            a_o,
            D,
            filt._cs,
            state=st,
            kernels=fk,
        ),
        "args": (),
        "rows_fn": functools.partial(st.rows, cut=True),
        "count": int(m),
    }
    return check, st.Ub
