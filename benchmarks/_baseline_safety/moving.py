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

from benchmarks._baseline_safety.backup import (
    CHECK_DELTA,
    _append,
    backup_input,
    pair_distances,
    rows_part,
    stopping_distance,
)
from formation.errors import FormationError

__all__ = [
    "FrameCheck",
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


def _ds(speed, bp, dt, floor):
    """``ds̄/dσ`` (0 below the floor)."""
    eps = bp * dt
    g = speed / bp + 0.5 * dt * speed / np.sqrt(speed * speed + eps * eps)
    return g * (speed > floor)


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


def _next_speed_terms(P, V, U, center, v_o, a_o, dt, c, kappa, D):
    """Nominal next ``w̃⁺`` (2, N) for input ``U`` (obstacle at ``c + v_oΔt``, velocity ``v_o``),
    the next position ``P⁺``, the next distance ``r⁺`` to the nominal obstacle centre, the
    worst-case addition to each ``‖w̃⁺‖`` — ``a_oΔt`` (the obstacle's velocity change, common
    to all robots) plus ``turn = κ a_oΔt²/max(r⁺, D/2)`` (its position change, ≤ ½a_oΔt², turns
    m̂ by at most twice that over ``r⁺``) — and ``turn``."""
    P1 = P + V * dt + (c * dt * dt) * U
    rel = P1 - (center + v_o * dt)[:, None]
    m1, r1 = _unit(rel)
    W1 = V + U * dt - v_o[:, None] - kappa * m1
    turn = kappa * a_o * dt * dt / np.maximum(r1, 0.5 * D)
    return W1, P1, r1, m1, a_o * dt + turn, turn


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
    target is the certified ``min(h, (1 - γ)h)``, no ``rhs_safe``).
    """
    bp, kappa, floor = params(beta, a_o, dt, D)
    g = min(1.0, gain * dt)
    W = relative(P, V, center, v_o, kappa)
    Ub = backup_input(W, beta, dt)
    if U0 is None:
        U0 = Ub
    sig = np.sqrt((W * W).sum(axis=0))
    s = _s(sig, bp, dt, floor)

    def target(h):
        return np.where(h >= 0.0, (1.0 - g) * h, h)

    i, j = pairs
    N = P.shape[1]
    r = np.arange(N)
    xh, d_o = _unit(P - center[:, None])
    h_o = d_o - D - _approach(xh, W, sig, 0.0, bp, dt, floor, a_o)[0]
    t_o = target(h_o)
    if i.size:
        _, d = pair_distances(P, i, j)
        b2, _ = _co_moving(W, sig, s, i, j, bp, dt, floor, kappa, D)
        use2 = b2 < s[i] + s[j]
        h_p = d - d_min - np.minimum(s[i] + s[j], b2)
        t_p = target(h_p)
    # the distances, the co-moving bound and the obstacle's approach term (not all convex) are
    # linearized at the backup (exact there, so the backup meets its rows) or, for the cutting
    # planes at a QP answer (``cut=True``), at ``U0``; the ball bound always at ``U0``
    Ud = U0 if cut else Ub
    out: dict[str, list] = {k: [] for k in ("kind", "a", "b", "ca", "cb", "rhs", "h", "other")}
    for c in cs:
        Wd, Pd, rd, md, extra, turn = _next_speed_terms(P, V, Ud, center, v_o, a_o, dt, c, kappa, D)
        # tangent of the convex s̄(‖w̃⁺(u)‖ + extra) at U0 (m̂ of w̃⁺ held at Pd)
        W0 = V + U0 * dt - v_o[:, None] - kappa * md
        w0hat, sig0 = _unit(W0)
        sr = sig0 + extra
        grad = (dt * _ds(sr, bp, dt, floor)) * w0hat
        sb = _s(sr, bp, dt, floor) - (grad * U0).sum(axis=0)  # the tangent's value at u = 0
        lin = c * dt * dt
        wdh, sigd = _unit(Wd)
        if i.size:
            n, dn = _unit(Pd[:, i] - Pd[:, j])
            base = dn - d_min - (lin * n * (Ud[:, i] - Ud[:, j])).sum(0)
            # ball bound
            ai = lin * n - grad[:, i]
            aj = -lin * n - grad[:, j]
            K = base - sb[i] - sb[j]
            if use2.any():
                # co-moving bound at Ud: value and gradient (m̂ held fixed)
                sgd = sigd + extra
                s1 = _s(sgd, bp, dt, floor)
                gs = (dt * _ds(sgd, bp, dt, floor)) * wdh  # ∂s̄⁺/∂u per robot
                B2, (dr, nr, sbar, T, rho, km, bpm) = _co_moving(
                    Wd, sgd, s1, i, j, bp, dt, floor, kappa, D, turn
                )
                rh = dr / np.maximum(np.sqrt((dr * dr).sum(0)), _TINY)
                gT = (dt / bpm) * wdh[:, km] * (sbar[km] > floor)  # ∂T/∂u_k, k the max robot
                fac = nr + rho
                gi = T * (dt * rh + (kappa / D) * gs[:, i]) + fac * gT * (km == i)
                gj = T * (-dt * rh + (kappa / D) * gs[:, j]) + fac * gT * (km == j)
                K2 = base - B2 + (gi * Ud[:, i]).sum(0) + (gj * Ud[:, j]).sum(0)
                ai = np.where(use2, lin * n - gi, ai)
                aj = np.where(use2, -lin * n - gj, aj)
                K = np.where(use2, K2, K)
            _append(out, "collision", i, j, -ai, -aj, K - t_p, h_p, np.full(i.size, -1))
        # obstacle: φ⁺ at Ud and its gradient (x̂⁺ and m̂ held)
        xturn = sigd * a_o * dt * dt / np.maximum(rd, 0.5 * D)
        phi, a, sg, k, _mu = _approach(md, Wd, sigd, extra, bp, dt, floor, a_o, xturn)
        dsg = _ds(sg, bp, dt, floor)  # s̄'(σ)
        dk = np.where(sg > floor, (dsg - k) / np.maximum(sg, _TINY), 0.0)  # k̄'(σ)
        dmu = np.where(sg > floor, a_o * sg / (2.0 * bp * bp), 0.0)
        gphi = dt * ((a > 0.0) * (k * -md + (np.maximum(a, 0.0) * dk) * wdh) + dmu * wdh)
        ai = lin * md - gphi
        K = rd - 0.5 * a_o * dt * dt - D - phi - (ai * Ud).sum(0)
        _append(out, "obstacle", r, r, -ai, 0.0 * ai, K - t_o, h_o, np.full(N, index))
    res = {
        k: np.concatenate(v, axis=-1) if k in ("ca", "cb") else np.concatenate(v)
        for k, v in out.items()
    }
    norm = np.maximum(np.sqrt((res["ca"] ** 2).sum(0) + (res["cb"] ** 2).sum(0)), _TINY)
    res["ca"] = res["ca"] / norm
    res["cb"] = res["cb"] / norm
    res["rhs"] = res["rhs"] / norm
    return res


class FrameCheck:
    """The exact robust discrete conditions of :func:`frame_rows` for repeated inputs ``U``.

    ``margin(U)`` is the smallest ``h⁺_worst(U) - min(h, (1 - γ)h - δ)`` over the rows and the
    integrators, with ``h⁺_worst`` a lower bound of the next barrier value over every obstacle
    motion within its acceleration bound (relative speed ``‖w̃⁺‖ + a_oΔt + turn``, obstacle
    distance minus ``½a_oΔt²``).  Same interface as :class:`formation.safety.backup.ExactCheck`.
    """

    def __init__(
        self, P, V, beta, dt, gain, pairs, d_min, center, v_o, a_o, D, cs, delta=CHECK_DELTA
    ):
        self.bp, self.kappa, self.floor = params(beta, a_o, dt, D)
        self.P, self.V, self.center, self.v_o = P, V, center, v_o
        self.dt, self.cs, self.a_o, self.D, self.d_min = dt, cs, a_o, D, d_min
        self.i, self.j = pairs
        g = min(1.0, gain * dt)
        W = relative(P, V, center, v_o, self.kappa)
        sig = np.sqrt((W * W).sum(axis=0))
        s = _s(sig, self.bp, dt, self.floor)
        i, j = self.i, self.j
        b2, _ = _co_moving(W, sig, s, i, j, self.bp, dt, self.floor, self.kappa, D)
        self.h_pair = np.hypot(*(P[:, i] - P[:, j])) - d_min - np.minimum(s[i] + s[j], b2)
        xh, d_o = _unit(P - center[:, None])
        self.h_obs = d_o - D - _approach(xh, W, sig, 0.0, self.bp, dt, self.floor, a_o)[0]
        self._tp = np.minimum(self.h_pair, (1.0 - g) * self.h_pair - delta)
        self._to = np.minimum(self.h_obs, (1.0 - g) * self.h_obs - delta)
        self.target = np.concatenate([self._tp, self._to])

    def next_h(self, U: np.ndarray, c: float) -> tuple[np.ndarray, np.ndarray]:
        """Worst-case next barrier values (pairs, obstacle) for input ``U`` and gain ``c``."""
        dt, a_o, D = self.dt, self.a_o, self.D
        W1, P1, r1, m1, extra, turn = _next_speed_terms(
            self.P, self.V, U, self.center, self.v_o, a_o, dt, c, self.kappa, D
        )
        n1 = np.sqrt((W1 * W1).sum(axis=0))
        sig1 = n1 + extra
        s1 = _s(sig1, self.bp, dt, self.floor)
        i, j = self.i, self.j
        hp = np.zeros(0)
        if i.size:
            b2, _ = _co_moving(W1, sig1, s1, i, j, self.bp, dt, self.floor, self.kappa, D, turn)
            hp = np.hypot(*(P1[:, i] - P1[:, j])) - self.d_min - np.minimum(s1[i] + s1[j], b2)
        xturn = n1 * a_o * dt * dt / np.maximum(r1, 0.5 * D)
        phi = _approach(m1, W1, n1, extra, self.bp, dt, self.floor, a_o, xturn)[0]
        ho = r1 - 0.5 * a_o * dt * dt - D - phi
        return hp, ho

    def margin(self, U: np.ndarray) -> float:
        """The worst margin of the exact conditions at ``U``; a NaN counts as failed (-inf)."""
        worst = np.inf
        for c in self.cs:
            hp, ho = self.next_h(U, c)
            for m in ((hp - self._tp).min() if hp.size else np.inf, (ho - self._to).min()):
                m = float(m)  # numpy's min keeps a NaN; Python's min() would drop it
                if m != m:
                    return -np.inf
                worst = min(worst, m)
        return worst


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
        pairs = np.triu_indices(N, 1)
        pairs = (pairs[0].astype(np.intp), pairs[1].astype(np.intp))
    else:
        from scipy.spatial import cKDTree

        from benchmarks._baseline_safety.filter import SensingRadiusError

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
    args = (P, V, beta, dt, filt.collision_gain, pairs, d_min, center, v_o, a_o, D, k, filt._cs)
    rows = frame_rows(*args, U0=U0)
    m = rows["rhs"].size
    parts.append(rows_part(rows))
    check = {
        "exact": FrameCheck(
            P, V, beta, dt, filt.collision_gain, pairs, d_min, center, v_o, a_o, D, filt._cs
        ),
        "args": args,
        "rows_fn": functools.partial(frame_rows, cut=True),
        "count": int(m),
    }
    return check, frame_backup(P, V, center, v_o, beta, a_o, dt)
