"""Compiled kernels of the moving-obstacle frame's exact check (private).

:func:`frame_margin` is :meth:`formation.safety.moving.FrameCheck.margin` (the next-state terms of
``FrameState._next`` / ``FrameState._terms`` and the worst margin of ``FrameCheck.next_h``),
written out element by element, under the rules of :mod:`formation.safety._kernels`: every
floating-point expression keeps the operands and their order of the numpy code (each sum is
over two components, as there), ``max`` / ``min`` are numpy's (``_kernels._mx`` / ``_mn``),
``hypot`` is C's, no ``fastmath``, ``error_model="numpy"``.  So every margin is bit for bit the
numpy path's (tests/formation/safety/test_safety_frame_kernels.py); the numpy path stays the
reference.  :func:`load` compiles it with the mechanism of :func:`formation.safety._kernels.load`
(the same options, explicit signatures with read-only inputs of any layout, disk cache).
"""

from __future__ import annotations

import math

import numpy as np

from formation.safety import _kernels

__all__ = ["load"]

_TINY = 1e-12
# rebound to the compiled helpers of formation.safety._kernels by load()
_mx = _kernels._mx
_mn = _kernels._mn


def _s2(x0, x1):
    """``np.add.reduce([x0, x1])``: ``(0.0 + x0) + x1`` (the sum of two -0.0 is +0.0 there)."""
    return (0.0 + x0) + x1


def _sd(speed, bp, lam, eps2, floor):
    """``FrameState._dsbar``: ``ds̄/dσ`` at ``speed`` (×0.0 at or below the floor σ_f)."""
    g = speed / bp + lam * speed / math.sqrt(speed * speed + eps2)
    return g * (1.0 if speed > floor else 0.0)


def frame_margin(
    PV, V, U, cc, cn, vo, kappa, kc, aodt, halfD, half_ao, floor, lam, a_o, dt, D, d_min,
    b2, eps, eps2, b4, bpm, i, j, tp, to, out,
):  # fmt: skip
    """``out[q]`` ← ``FrameCheck.margin(U[q])`` for the stack ``U`` (K, 2, N): the smallest
    worst-case next barrier value minus its target over the integrator gains ``cc`` (``c Δt²``),
    the pairs ``(i, j)`` (targets ``tp``) and the robots' obstacle rows (targets ``to``); a NaN
    gives -inf.  ``PV = P + VΔt`` (2, N); ``cn = c + v_oΔt``, ``vo = v_o`` (2,); ``kc = κa_oΔt²``,
    ``aodt = a_oΔt``, ``halfD = D/2``, ``half_ao = ½a_oΔt²``, ``floor = σ_f``, ``lam = Δt/2``;
    per robot ``b2 = 2β'``, ``eps = β'Δt``, ``eps2 = ε²``, ``b4 = 4β'²`` (N,); per pair
    ``bpm = min(β'_i, β'_j)``."""
    N = PV.shape[1]
    R = i.shape[0]
    P1x = np.empty(N)
    P1y = np.empty(N)
    W1x = np.empty(N)
    W1y = np.empty(N)
    tn = np.empty(N)
    sg = np.empty(N)
    s1 = np.empty(N)
    for q in range(U.shape[0]):
        worst = 0.0
        for ic in range(cc.shape[0]):
            c = cc[ic]
            wo = 0.0
            for r in range(N):
                px = PV[0, r] + c * U[q, 0, r]
                py = PV[1, r] + c * U[q, 1, r]
                P1x[r] = px
                P1y[r] = py
                rx = px - cn[0]
                ry = py - cn[1]
                r1 = math.sqrt(rx * rx + ry * ry)
                rm = _mx(r1, _TINY)
                mx = rx / rm
                my = ry / rm
                wx = (V[0, r] + U[q, 0, r] * dt - vo[0]) - kappa * mx
                wy = (V[1, r] + U[q, 1, r] * dt - vo[1]) - kappa * my
                W1x[r] = wx
                W1y[r] = wy
                rD = _mx(r1, halfD)
                turn = kc / rD
                tn[r] = turn
                extra = aodt + turn
                n1 = math.sqrt(wx * wx + wy * wy)
                g = _mx(n1 + extra, floor)
                sg[r] = g
                xx = g * g
                s = xx / b2[r] + lam * (math.sqrt(xx + eps2[r]) - eps[r])
                s1[r] = s
                xturn = n1 * a_o * dt * dt / rD
                a = -_s2(mx * wx, my * wy) + extra + xturn
                k = s / _mx(g, _TINY)
                phi = _mx(a, 0.0) * k + a_o * g * g / b4[r]
                v = r1 - half_ao - D - phi - to[r]
                wo = v if r == 0 else _mn(wo, v)
            if R:
                wp = 0.0
                for p in range(R):
                    a, b = i[p], j[p]
                    dx = W1x[a] - W1x[b]
                    dy = W1y[a] - W1y[b]
                    nr = math.sqrt(dx * dx + dy * dy) + tn[a] + tn[b]
                    T = _mx(sg[a], sg[b]) / bpm[p] + dt
                    ss = s1[a] + s1[b]
                    rho = kappa * ss / D
                    bb = (nr + rho) * T
                    hp = math.hypot(P1x[a] - P1x[b], P1y[a] - P1y[b]) - d_min - _mn(ss, bb)
                    v = hp - tp[p]
                    wp = v if p == 0 else _mn(wp, v)
                wo = _mn(wo, wp)
            worst = wo if ic == 0 else _mn(worst, wo)
        out[q] = -np.inf if worst != worst else worst


def frame_rows(
    PV, V, U0, Ud, cc, cn, vo, kappa, kc, aodt, halfD, half_ao, floor, lam, a_o, dt, D, d_min,
    bp, b2, eps, eps2, b4, b22, bpm, i, j, use2, any2, tp, to, ca, cb, rhs,
):  # fmt: skip
    """``FrameState.rows``: the unit-norm rows ``ca``, ``cb`` (2, C(R + N)), ``rhs`` (C(R + N),)
    (per integrator gain ``cc`` the pair rows, then the robots' obstacle rows) linearized at
    ``U0`` (2, N), the distances, the co-moving bound (pairs of ``use2``; its terms only when
    ``any2``) and the obstacle term at ``Ud``; arguments as :func:`frame_margin`, ``bp = β'``,
    ``b22 = 2β'²`` (N,)."""
    N = PV.shape[1]
    R = i.shape[0]
    M = R + N
    Pdx, Pdy, Wdx, Wdy = np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    tn, sg, s1 = np.empty(N), np.empty(N), np.empty(N)
    gx, gy, sb = np.empty(N), np.empty(N), np.empty(N)
    gsx, gsy, whx, why = np.empty(N), np.empty(N), np.empty(N), np.empty(N)
    kd = kappa / D
    for ic in range(cc.shape[0]):
        c = cc[ic]
        o = ic * M
        for r in range(N):
            px = PV[0, r] + c * Ud[0, r]
            py = PV[1, r] + c * Ud[1, r]
            Pdx[r] = px
            Pdy[r] = py
            rx = px - cn[0]
            ry = py - cn[1]
            r1 = math.sqrt(rx * rx + ry * ry)
            rm = _mx(r1, _TINY)
            mx = rx / rm
            my = ry / rm
            wx = (V[0, r] + Ud[0, r] * dt - vo[0]) - kappa * mx
            wy = (V[1, r] + Ud[1, r] * dt - vo[1]) - kappa * my
            Wdx[r] = wx
            Wdy[r] = wy
            rD = _mx(r1, halfD)
            turn = kc / rD
            tn[r] = turn
            extra = aodt + turn
            n1 = math.sqrt(wx * wx + wy * wy)
            sgd = n1 + extra
            g = _mx(sgd, floor)
            sg[r] = g
            xx = g * g
            s = xx / b2[r] + lam * (math.sqrt(xx + eps2[r]) - eps[r])
            s1[r] = s
            xturn = n1 * a_o * dt * dt / rD
            a = -_s2(mx * wx, my * wy) + extra + xturn
            k = s / _mx(g, _TINY)
            phi = _mx(a, 0.0) * k + a_o * g * g / b4[r]
            nm = _mx(n1, _TINY)
            hx = wx / nm
            hy = wy / nm
            whx[r] = hx
            why[r] = hy
            # the tangent of s̄ at U0 (m̂ of Ud)
            w0x = (V[0, r] + U0[0, r] * dt - vo[0]) - kappa * mx
            w0y = (V[1, r] + U0[1, r] * dt - vo[1]) - kappa * my
            sig0 = math.sqrt(w0x * w0x + w0y * w0y)
            m0 = _mx(sig0, _TINY)
            sr = sig0 + extra
            dg = dt * _sd(sr, bp[r], lam, eps2[r], floor)
            grx = dg * (w0x / m0)
            gry = dg * (w0y / m0)
            gx[r] = grx
            gy[r] = gry
            x0 = _mx(sr, floor)
            xx0 = x0 * x0
            s0 = xx0 / b2[r] + lam * (math.sqrt(xx0 + eps2[r]) - eps[r])
            sb[r] = s0 - _s2(grx * U0[0, r], gry * U0[1, r])
            ds = dt * _sd(sgd, bp[r], lam, eps2[r], floor)
            gsx[r] = ds * hx
            gsy[r] = ds * hy
            # obstacle row of robot r: φ⁺ at Ud and its gradient (x̂⁺ and m̂ held)
            dsg = _sd(g, bp[r], lam, eps2[r], floor)
            above = g > floor
            dk = (dsg - k) / _mx(g, _TINY) if above else 0.0
            dmu = a_o * g / b22[r] if above else 0.0
            on = 1.0 if a > 0.0 else 0.0
            am = _mx(a, 0.0) * dk
            gpx = dt * (on * (k * -mx + am * hx) + dmu * hx)
            gpy = dt * (on * (k * -my + am * hy) + dmu * hy)
            aox = c * mx - gpx
            aoy = c * my - gpy
            K = r1 - half_ao - D - phi - _s2(aox * Ud[0, r], aoy * Ud[1, r])
            q = o + R + r
            ca[0, q] = -aox
            ca[1, q] = -aoy
            cb[0, q] = 0.0 * aox
            cb[1, q] = 0.0 * aoy
            rhs[q] = K - to[r]
        for p in range(R):
            a, b = i[p], j[p]
            dx = Pdx[a] - Pdx[b]
            dy = Pdy[a] - Pdy[b]
            dn = math.sqrt(dx * dx + dy * dy)
            dm = _mx(dn, _TINY)
            nx = dx / dm
            ny = dy / dm
            lx, ly = c * nx, c * ny
            mlx, mly = -c * nx, -c * ny
            uix, uiy, ujx, ujy = Ud[0, a], Ud[1, a], Ud[0, b], Ud[1, b]
            base = dn - d_min - _s2(lx * (uix - ujx), ly * (uiy - ujy))
            if any2 and use2[p]:
                drx = Wdx[a] - Wdx[b]
                dry = Wdy[a] - Wdy[b]
                nr0 = math.sqrt(drx * drx + dry * dry)
                nr = nr0 + tn[a] + tn[b]
                T = _mx(sg[a], sg[b]) / bpm[p] + dt
                ss = s1[a] + s1[b]
                rho = kappa * ss / D
                bb = (nr + rho) * T
                km = a if sg[a] >= sg[b] else b
                n0 = _mx(nr0, _TINY)
                rhx = drx / n0
                rhy = dry / n0
                on = 1.0 if sg[km] > floor else 0.0
                gTx = (dt / bpm[p]) * whx[km] * on
                gTy = (dt / bpm[p]) * why[km] * on
                fac = nr + rho
                fi = 1.0 if km == a else 0.0
                fj = 1.0 if km == b else 0.0
                gix = T * (dt * rhx + kd * gsx[a]) + fac * gTx * fi
                giy = T * (dt * rhy + kd * gsy[a]) + fac * gTy * fi
                gjx = T * (-dt * rhx + kd * gsx[b]) + fac * gTx * fj
                gjy = T * (-dt * rhy + kd * gsy[b]) + fac * gTy * fj
                K = base - bb + _s2(gix * uix, giy * uiy) + _s2(gjx * ujx, gjy * ujy)
                aix, aiy = lx - gix, ly - giy
                ajx, ajy = mlx - gjx, mly - gjy
            else:
                aix, aiy = lx - gx[a], ly - gy[a]
                ajx, ajy = mlx - gx[b], mly - gy[b]
                K = base - sb[a] - sb[b]
            q = o + p
            ca[0, q] = -aix
            ca[1, q] = -aiy
            cb[0, q] = -ajx
            cb[1, q] = -ajy
            rhs[q] = K - tp[p]
    for q in range(rhs.shape[0]):
        x0, x1, y0, y1 = ca[0, q], ca[1, q], cb[0, q], cb[1, q]
        nm = _mx(math.sqrt(_s2(x0 * x0, x1 * x1) + _s2(y0 * y0, y1 * y1)), _TINY)
        ca[0, q] = x0 / nm
        ca[1, q] = x1 / nm
        cb[0, q] = y0 / nm
        cb[1, q] = y1 / nm
        rhs[q] = rhs[q] / nm


def frame_state(
    P, V, center, vo, kappa, D, d_min, a_o, floor, lam, dt, keep, bp, b2, eps, eps2, b4, bpm,
    i, j, W, h_o, t_o, h_p, t_p, B2, ss, use2, hyp,
):  # fmt: skip
    """``FrameState``'s state terms: ``W`` (2, N) ``w̃``, the obstacle barriers ``h_o`` and
    the pair barriers ``h_p`` with their targets ``t_o``, ``t_p`` (``keep`` = ``1 - γ``), the
    co-moving bounds ``B2``, ``ss = s̄_i + s̄_j``, ``use2 = B2 < ss`` and the hypot distances
    ``hyp`` of the pairs ``(i, j)``.  Returns the first pair at distance < 1e-12 m, or -1
    (the numpy path raises its error then)."""
    N = P.shape[1]
    sig = np.empty(N)
    s = np.empty(N)
    for r in range(N):
        dx = P[0, r] - center[0]
        dy = P[1, r] - center[1]
        d = math.sqrt(_s2(dx * dx, dy * dy))
        dm = _mx(d, _TINY)
        mx = dx / dm
        my = dy / dm
        wx = V[0, r] - vo[0] - kappa * mx
        wy = V[1, r] - vo[1] - kappa * my
        W[0, r] = wx
        W[1, r] = wy
        sg0 = math.sqrt(_s2(wx * wx, wy * wy))
        sig[r] = sg0
        x = _mx(sg0, floor)
        s[r] = x * x / b2[r] + lam * (math.sqrt(x * x + eps2[r]) - eps[r])
        a = -_s2(mx * wx, my * wy) + 0.0 + 0.0
        g = _mx(sg0 + 0.0, floor)
        x = _mx(g, floor)
        k = (x * x / b2[r] + lam * (math.sqrt(x * x + eps2[r]) - eps[r])) / _mx(g, _TINY)
        mu = a_o * g * g / b4[r]
        h = d - D - (_mx(a, 0.0) * k + mu)
        h_o[r] = h
        t_o[r] = keep * h if h >= 0.0 else h
    bad = -1
    for p in range(i.shape[0]):
        a, b = i[p], j[p]
        dx = P[0, a] - P[0, b]
        dy = P[1, a] - P[1, b]
        d = math.sqrt(_s2(dx * dx, dy * dy))
        if bad < 0 and d < _TINY:
            bad = p
        drx = W[0, a] - W[0, b]
        dry = W[1, a] - W[1, b]
        nr = math.sqrt(_s2(drx * drx, dry * dry))
        T = _mx(_mx(sig[a], floor), _mx(sig[b], floor)) / bpm[p] + dt
        rho = kappa * (s[a] + s[b]) / D
        bb = (nr + rho) * T
        sp = s[a] + s[b]
        B2[p] = bb
        ss[p] = sp
        use2[p] = bb < sp
        h = d - d_min - _mn(sp, bb)
        h_p[p] = h
        t_p[p] = keep * h if h >= 0.0 else h
        hyp[p] = math.hypot(dx, dy)
    return bad


_NAMES = ("frame_margin", "frame_rows", "frame_state")
_LOADED = None


class _Compiled:
    """The compiled frame kernels (attributes named as the functions above); one per process,
    so a copy is the same object and a pickle loads them again where it is read."""

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __reduce__(self):
        return (load, ())


def _signatures(types):
    f8 = types.float64

    def ro(dtype, nd):
        return types.Array(dtype, nd, "A", readonly=True)

    F1, F2, F3, I1 = ro(f8, 1), ro(f8, 2), ro(f8, 3), ro(types.intp, 1)
    O1, O2 = types.Array(f8, 1, "C"), types.Array(f8, 2, "C")
    B1 = ro(types.boolean, 1)
    scal = (f8,) * 11  # kappa .. d_min
    return {
        "frame_margin": types.void(
            F2, F2, F3, F1, F1, F1, *scal, F1, F1, F1, F1, F1, I1, I1, F1, F1, O1
        ),
        "frame_state": types.intp(
            F2,
            F2,
            F1,
            F1,
            *(f8,) * 8,
            *(F1,) * 6,
            I1,
            I1,
            O2,
            O1,
            O1,
            O1,
            O1,
            O1,
            O1,
            types.Array(types.boolean, 1, "C"),
            O1,
        ),
        "frame_rows": types.void(
            F2,
            F2,
            F2,
            F2,
            F1,
            F1,
            F1,
            *scal,
            *(F1,) * 7,
            I1,
            I1,
            B1,
            types.boolean,
            F1,
            F1,
            O2,
            O2,
            O1,
        ),
    }


def load() -> _Compiled:
    """The frame kernels compiled with numba (once per process; raises ImportError without
    numba), with the options and the cache of :func:`formation.safety._kernels.load`."""
    global _LOADED, _mx, _mn, _s2, _sd
    if _LOADED is not None:
        return _LOADED
    _kernels.load()  # imports numba (ImportError without it) and compiles the shared helpers
    try:  # an optional back end: exported scripts run where numba is absent (numpy path)
        import numba
        from numba import types
    except ImportError:
        raise

    _mx, _mn = _kernels._mx, _kernels._mn  # the compiled helpers, inlined at compile time
    _LOADED = _kernels.jit_module(
        numba, globals(), ("_s2", "_sd"), _NAMES, _signatures(types), _Compiled(), "frame kernels"
    )
    return _LOADED
