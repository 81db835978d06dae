"""Compiled kernels of the backup form's stopping-ball rows and exact check (private).

The functions below are the loops of :func:`formation.safety.backup.backup_rows`,
:func:`~formation.safety.backup.backup_input` and :class:`~formation.safety.backup.ExactCheck`,
written out element by element.  :func:`load` compiles them with numba (``nopython``, no
``fastmath``, ``error_model="numpy"``: IEEE division, no exceptions) and caches the machine code
on disk.  Every floating-point expression keeps the operands and their order of the numpy code
(each sum here is over two components, as there: no pairwise summation to imitate, but numpy's
reduction starts from ``+0.0``, which :func:`_s2` keeps for the signed sums), ``max`` and
``min`` are numpy's (``np.maximum(x, y)`` is ``x`` if ``x > y`` or ``x`` is NaN, else ``y``:
NaN propagates and ``max(-0.0, 0.0)`` is ``0.0``), a product with a boolean mask is a product
with 1.0 or 0.0: so every output is bit for bit the numpy path's (checked by
tests/formation/safety/test_safety_kernels.py), and the numpy path stays the reference.

numba is imported only by :func:`load` (not by ``import formation``): the first filter call of a
process that uses the kernels pays the import (≈ 0.6 s) and the cache load, or the compilation
when no cache can be written (docs/safety.md, *Compiled kernels*).
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np

from formation.errors import HarnessError

__all__ = ["KERNEL_CHOICES", "KernelsUnavailableError", "available", "load", "resolve"]

#: values of ``SafetyFilter(kernels=...)``
KERNEL_CHOICES = ("auto", "numba", "numpy")

_TINY = 1e-12
_SIG = 1e-9


class KernelsUnavailableError(HarnessError, ImportError):
    """``kernels="numba"`` was asked for and numba cannot be imported."""


# ---------------------------------------------------------------------------------- elementwise
def _mx(x, y):
    """``np.maximum(x, y)`` of two floats (NaN propagates; equal values give ``y``)."""
    if x > y or x != x:
        return x
    return y


def _mn(x, y):
    """``np.minimum(x, y)`` of two floats (NaN propagates; equal values give ``y``)."""
    if x < y or x != x:
        return x
    return y


def _s2(x0, x1):
    """numpy's sum of two components along an axis (``(x * y).sum(axis=0)`` and the like): the
    reduction starts from the identity ``+0.0``, so ``-0.0 + -0.0`` sums to ``+0.0`` (the
    value is ``x0 + x1`` otherwise; sums of squares need no care)."""
    return (0.0 + x0) + x1


def _stop(speed, beta, lam):
    """:func:`formation.safety.backup.stopping_distance` with its default ``ε = β(2λ)``."""
    eps = beta * (2.0 * lam)
    return speed * speed / (2.0 * beta) + lam * (math.sqrt(speed * speed + eps * eps) - eps)


def _kk(speed, beta, lam, eps):
    """``k(σ)`` of :func:`formation.safety.backup._k`."""
    sig = _mx(speed, _SIG)
    root = math.sqrt(sig * sig + eps * eps)
    g = (root - eps) / sig
    return sig / (2.0 * beta) + lam * g


def _kdk(speed, beta, lam, eps):
    """``(k(σ), k'(σ))`` of :func:`formation.safety.backup._k`."""
    sig = _mx(speed, _SIG)
    root = math.sqrt(sig * sig + eps * eps)
    g = (root - eps) / sig
    dg = (sig * sig / root - (root - eps)) / (sig * sig)
    return sig / (2.0 * beta) + lam * g, 1.0 / (2.0 * beta) + lam * dg


# -------------------------------------------------------------------------------------- kernels
def backup_input(V, beta, dt, out):
    """``out`` (2, N) ← ``-V (min(β, σ/Δt) / max(σ, 1e-12))``, :func:`backup.backup_input`."""
    for r in range(V.shape[1]):
        vx, vy = V[0, r], V[1, r]
        speed = math.sqrt(vx * vx + vy * vy)
        q = _mn(beta[r], speed / dt) / _mx(speed, _TINY)
        out[0, r] = -vx * q
        out[1, r] = -vy * q


def exact_setup(
    P, V, beta, dt, keep, delta, i, j, d_min, ri, oc, od, wi, wn, woff, h0, target, s0, PV
):
    """``ExactCheck``'s barrier values ``h0``, targets ``min(h0, (1 - γ)h0 - δ)``, the
    stopping distances ``s0`` (N,) and ``PV = P + VΔt`` (2, N) (``keep`` = ``1 - γ``).  Rows:
    the pairs ``(i, j)``, the obstacle rows ``(ri, oc (2, R), od (R,))``, the wall rows
    ``(wi, wn (2, W), woff (W,))``."""
    N = P.shape[1]
    lam = 0.5 * dt
    for r in range(N):
        vx, vy = V[0, r], V[1, r]
        s0[r] = _stop(math.sqrt(vx * vx + vy * vy), beta[r], lam)
        PV[0, r] = P[0, r] + vx * dt
        PV[1, r] = P[1, r] + vy * dt
    npair, nobs = i.shape[0], ri.shape[0]
    for k in range(npair):
        a, b = i[k], j[k]
        dx = P[0, a] - P[0, b]
        dy = P[1, a] - P[1, b]
        h0[k] = math.hypot(dx, dy) - d_min - s0[a] - s0[b]
    if nobs or wi.shape[0]:
        k0 = np.empty(N)
        for r in range(N):
            vx, vy = V[0, r], V[1, r]
            k0[r] = _kk(math.sqrt(vx * vx + vy * vy), beta[r], lam, beta[r] * dt)
        for k in range(nobs):
            r = ri[k]
            dx = P[0, r] - oc[0, k]
            dy = P[1, r] - oc[1, k]
            d = math.sqrt(dx * dx + dy * dy)
            a = _s2(-dx / d * V[0, r], -dy / d * V[1, r])
            h0[npair + k] = d - od[k] - _mx(a, 0.0) * k0[r]
        for k in range(wi.shape[0]):
            r = wi[k]
            a = _s2(wn[0, k] * V[0, r], wn[1, k] * V[1, r])
            h0[npair + nobs + k] = (
                woff[k] - _s2(wn[0, k] * P[0, r], wn[1, k] * P[1, r]) - _mx(a, 0.0) * k0[r]
            )
    for k in range(h0.shape[0]):
        target[k] = _mn(h0[k], keep * h0[k] - delta)


def within_reach(
    PV, V, beta, dt, alpha, grow, i, j, tp, d_min, ri, oc, od, to, wi, wn, woff, tw, kp, ko, kw
):
    """Masks ``kp``, ``ko``, ``kw`` of the rows of ``ExactCheck._within_reach`` (pairs,
    obstacles, walls) that can come within 1e-6 m of failing for an input in the box
    ``|u| ≤ α``; ``grow`` = ``max(c)Δt²``.  Returns the number of rows kept."""
    N = PV.shape[1]
    lam = 0.5 * dt
    a = np.empty(N)
    sbig = np.empty(N)
    for r in range(N):
        a[r] = math.sqrt(2.0) * alpha[r] * (1.0 + 1e-9)
        vx, vy = V[0, r], V[1, r]
        sbig[r] = _stop(math.sqrt(vx * vx + vy * vy) + a[r] * dt, beta[r], lam)
    kept = 0
    for k in range(i.shape[0]):
        p, q = i[k], j[k]
        dx = PV[0, p] - PV[0, q]
        dy = PV[1, p] - PV[1, q]
        low = math.sqrt(dx * dx + dy * dy) - grow * (a[p] + a[q]) - d_min
        kp[k] = (low - sbig[p] - sbig[q] - tp[k]) <= 1e-6
        kept += kp[k]
    for k in range(ri.shape[0]):
        r = ri[k]
        dx = PV[0, r] - oc[0, k]
        dy = PV[1, r] - oc[1, k]
        low = math.sqrt(dx * dx + dy * dy) - grow * a[r] - od[k] - sbig[r]
        ko[k] = (low - to[k]) <= 1e-6
        kept += ko[k]
    for k in range(wi.shape[0]):
        r = wi[k]
        nn = math.sqrt(wn[0, k] * wn[0, k] + wn[1, k] * wn[1, k])
        low = woff[k] - _s2(wn[0, k] * PV[0, r], wn[1, k] * PV[1, r]) - nn * (grow * a[r] + sbig[r])
        kw[k] = (low - tw[k]) <= 1e-6
        kept += kw[k]
    return kept


def margin(
    PV, V, beta, dt, cc, U, i, j, tp, d_min, ri, oc, od, to, wi, wn, woff, tw, ulim, kp, ko, kw,
    out,
):  # fmt: skip
    """``out[q]`` ← the smallest row value of ``ExactCheck.margin`` at ``U[q]`` (K, 2, N) over
    the integrator gains ``cc`` (``c Δt²``) and the rows (pairs ``(i, j, tp)``, obstacles
    ``(ri, oc, od, to)``, walls ``(wi, wn, woff, tw)``); ``PV`` = ``P + VΔt``; NaN propagates.
    With a box ``ulim`` (N,) (empty: none): while every ``|U| ≤ ulim``, only the rows of the
    masks ``kp``, ``ko``, ``kw`` (those of :func:`within_reach`)."""
    N = PV.shape[1]
    lam = 0.5 * dt
    near = ulim.shape[0] > 0
    if near:
        for q in range(U.shape[0]):
            for x in range(2):
                for r in range(N):
                    if not abs(U[q, x, r]) <= ulim[r]:
                        near = False
    s1 = np.empty(N)
    k1 = np.empty(N)
    V1 = np.empty((2, N))
    rest = ri.shape[0] or wi.shape[0]
    for q in range(U.shape[0]):
        for r in range(N):
            vx = V[0, r] + U[q, 0, r] * dt
            vy = V[1, r] + U[q, 1, r] * dt
            V1[0, r] = vx
            V1[1, r] = vy
            speed = math.sqrt(vx * vx + vy * vy)
            s1[r] = _stop(speed, beta[r], lam)
            if rest:
                k1[r] = _kk(speed, beta[r], lam, beta[r] * dt)
        worst = np.inf
        for c in cc:
            for k in range(i.shape[0]):
                if near and not kp[k]:
                    continue
                a, b = i[k], j[k]
                dx = (PV[0, a] + c * U[q, 0, a]) - (PV[0, b] + c * U[q, 0, b])
                dy = (PV[1, a] + c * U[q, 1, a]) - (PV[1, b] + c * U[q, 1, b])
                val = math.sqrt(dx * dx + dy * dy) - d_min - s1[a] - s1[b]
                worst = _mn(worst, val - tp[k])
            for k in range(ri.shape[0]):
                if near and not ko[k]:
                    continue
                r = ri[k]
                dx = (PV[0, r] + c * U[q, 0, r]) - oc[0, k]
                dy = (PV[1, r] + c * U[q, 1, r]) - oc[1, k]
                d = math.sqrt(dx * dx + dy * dy)
                phi = _mx(_s2(-dx / d * V1[0, r], -dy / d * V1[1, r]), 0.0) * k1[r]
                worst = _mn(worst, d - od[k] - phi - to[k])
            for k in range(wi.shape[0]):
                if near and not kw[k]:
                    continue
                r = wi[k]
                phi = _mx(_s2(wn[0, k] * V1[0, r], wn[1, k] * V1[1, r]), 0.0) * k1[r]
                val = (
                    woff[k]
                    - _s2(
                        wn[0, k] * (PV[0, r] + c * U[q, 0, r]),
                        wn[1, k] * (PV[1, r] + c * U[q, 1, r]),
                    )
                    - phi
                )
                worst = _mn(worst, val - tw[k])
        out[q] = worst


def rows(
    P, V, beta, dt, g, cc, U0, Ub, i, j, d_min, s, ri, oc, od, ho, wi, wn, woff, hw,
    ca, cb, rhs, rhs_safe, h,
):  # fmt: skip
    """The rows of :func:`formation.safety.backup.backup_rows` into ``ca``, ``cb`` (2, m),
    ``rhs``, ``rhs_safe``, ``h`` (m,): pair rows ``(i, j)`` (stopping distances ``s``), obstacle
    rows ``(ri, oc, od)`` with their ``h`` ``ho``, wall rows ``(wi, wn, woff)`` with ``hw``;
    each block gain-major over ``cc`` (``c Δt²``), linearized at ``U0``, ``g`` = ``min(1, kΔt)``.
    Returns the first pair at distance < 1e-12 m, or -1."""
    N = P.shape[1]
    nc = cc.shape[0]
    lam = 0.5 * dt
    keep = 1.0 - g
    # per robot: the tangent of the stopping distance at U0 and the backup step's k(σ), k'(σ), v̂
    grad = np.empty((2, N))
    sb = np.empty(N)
    PVt = np.empty((2, N))
    Vb = np.empty((2, N))
    kb = np.empty(N)
    dkb = np.empty(N)
    vh = np.empty((2, N))
    for r in range(N):
        v0x = V[0, r] + U0[0, r] * dt
        v0y = V[1, r] + U0[1, r] * dt
        sp = math.sqrt(v0x * v0x + v0y * v0y)
        eps = beta[r] * dt
        root = math.sqrt(sp * sp + eps * eps)
        gx = dt * (v0x / beta[r] + lam * v0x / root)
        gy = dt * (v0y / beta[r] + lam * v0y / root)
        grad[0, r] = gx
        grad[1, r] = gy
        sb[r] = _stop(sp, beta[r], lam) - _s2(gx * U0[0, r], gy * U0[1, r])
        PVt[0, r] = P[0, r] + V[0, r] * dt
        PVt[1, r] = P[1, r] + V[1, r] * dt
        vbx = V[0, r] + Ub[0, r] * dt
        vby = V[1, r] + Ub[1, r] * dt
        Vb[0, r] = vbx
        Vb[1, r] = vby
        spb = math.sqrt(vbx * vbx + vby * vby)
        kb[r], dkb[r] = _kdk(spb, beta[r], lam, eps)
        m = _mx(spb, _SIG)
        vh[0, r] = vbx / m
        vh[1, r] = vby / m
    npair, nobs, nw = i.shape[0], ri.shape[0], wi.shape[0]
    bad = -1
    row = 0
    for ic in range(nc):
        c = cc[ic]
        for k in range(npair):
            a, b = i[k], j[k]
            dx = P[0, a] - P[0, b]
            dy = P[1, a] - P[1, b]
            d = math.sqrt(dx * dx + dy * dy)
            if bad < 0 and not d >= _TINY:
                bad = k
            hp = d - d_min - s[a] - s[b]
            t = keep * hp
            bx = (PVt[0, a] + c * Ub[0, a]) - (PVt[0, b] + c * Ub[0, b])
            by = (PVt[1, a] + c * Ub[1, a]) - (PVt[1, b] + c * Ub[1, b])
            dn = math.sqrt(bx * bx + by * by)
            dm = _mx(dn, _TINY)
            nx = bx / dm
            ny = by / dm
            lx = c * nx
            ly = c * ny
            K = (
                dn
                - d_min
                - sb[a]
                - sb[b]
                - _s2(lx * (Ub[0, a] - Ub[0, b]), ly * (Ub[1, a] - Ub[1, b]))
            )
            ca[0, row] = -(lx - grad[0, a])
            ca[1, row] = -(ly - grad[1, a])
            cb[0, row] = -(-c * nx - grad[0, b])
            cb[1, row] = -(-c * ny - grad[1, b])
            rhs[row] = K - t
            h[row] = hp
            row += 1
    for ic in range(nc):
        c = cc[ic]
        for k in range(nobs):
            r = ri[k]
            t = keep * ho[k]
            bx = (PVt[0, r] + c * Ub[0, r]) - oc[0, k]
            by = (PVt[1, r] + c * Ub[1, r]) - oc[1, k]
            dn = math.sqrt(bx * bx + by * by)
            dm = _mx(dn, _TINY)
            nx = bx / dm
            ny = by / dm
            a = _s2(-nx * Vb[0, r], -ny * Vb[1, r])
            kr = kb[r]
            phi = _mx(a, 0.0) * kr
            on = 1.0 if a > 0.0 else 0.0
            adk = a * dkb[r]
            ax = c * nx - dt * ((-nx * kr + vh[0, r] * adk) * on)
            ay = c * ny - dt * ((-ny * kr + vh[1, r] * adk) * on)
            K = dn - od[k] - phi - _s2(ax * Ub[0, r], ay * Ub[1, r])
            ca[0, row] = -ax
            ca[1, row] = -ay
            cb[0, row] = ax * 0.0
            cb[1, row] = ay * 0.0
            rhs[row] = K - t
            h[row] = ho[k]
            row += 1
    for ic in range(nc):
        c = cc[ic]
        for k in range(nw):
            r = wi[k]
            t = keep * hw[k]
            kw = kb[r]
            a = _s2(wn[0, k] * Vb[0, r], wn[1, k] * Vb[1, r])
            phi = _mx(a, 0.0) * kw
            on = 1.0 if a > 0.0 else 0.0
            adk = a * dkb[r]
            ax = -c * wn[0, k] - dt * ((wn[0, k] * kw + vh[0, r] * adk) * on)
            ay = -c * wn[1, k] - dt * ((wn[1, k] * kw + vh[1, r] * adk) * on)
            pbx = PVt[0, r] + c * Ub[0, r]
            pby = PVt[1, r] + c * Ub[1, r]
            K = (
                woff[k]
                - _s2(wn[0, k] * pbx, wn[1, k] * pby)
                - phi
                - _s2(ax * Ub[0, r], ay * Ub[1, r])
            )
            ca[0, row] = -ax
            ca[1, row] = -ay
            cb[0, row] = ax * 0.0
            cb[1, row] = ay * 0.0
            rhs[row] = K - t
            h[row] = hw[k]
            row += 1
    # certified targets and unit-norm rows
    for k in range(row):
        rs = rhs[k] + _mx(-g * h[k], 0.0)
        x0, x1, y0, y1 = ca[0, k], ca[1, k], cb[0, k], cb[1, k]
        nm = _mx(math.sqrt((x0 * x0 + x1 * x1) + (y0 * y0 + y1 * y1)), _TINY)
        ca[0, k] = x0 / nm
        ca[1, k] = x1 / nm
        cb[0, k] = y0 / nm
        cb[1, k] = y1 / nm
        rhs[k] = rhs[k] / nm
        rhs_safe[k] = rs / nm
    return bad


def pair_rows(X, XV, a, b, c, wa, wb, sign, gain, A, D, amax, acc2, dt, dt3, dt4, h, coef, rhs):
    """The sampled-form pair rows of :func:`formation.safety._pairs.evaluate` (the relative
    states of the spec's bodies and :func:`formation.safety._braking.sampled_pair_rows`, less
    the reserved obstacle acceleration ``acc2`` (2k,) (empty: none)) into ``h`` (2k,: twice),
    ``coef`` (2, 2k), ``rhs`` (2k,); ``C``, ``CV`` (2, M) the obstacles' centres and
    velocities; ``dt3``, ``dt4`` = ``dt**3``, ``dt**4``.  Returns the first row whose bodies
    coincide (``d² < 1e-24``), or -1."""
    k = a.shape[0]
    half_dt = 2.0 * dt
    k3c = 1.5 * dt
    bad = -1
    for q in range(k):
        ia, ib, ic = a[q], b[q], c[q]
        px = (X[0, ia] * wa[q] + X[0, ib] * wb[q]) - X[0, ic]
        py = (X[1, ia] * wa[q] + X[1, ib] * wb[q]) - X[1, ic]
        vx = (XV[0, ia] * wa[q] + XV[0, ib] * wb[q]) - XV[0, ic]
        vy = (XV[1, ia] * wa[q] + XV[1, ib] * wb[q]) - XV[1, ic]
        d2 = px * px + py * py
        if bad < 0 and not d2 >= _TINY * _TINY:
            bad = q
        d = math.sqrt(d2)
        vperp = (px * vx + py * vy) / d
        tx = vx - px * (vperp / d)
        ty = vy - py * (vperp / d)
        vt2 = _mx(vx * vx + vy * vy - vperp * vperp, 0.0)
        sg = sign[q]
        x = sg * (d - D[q])
        w = sg * vperp
        Aq = A[q]
        hq = 2.0 * Aq * x - w * w
        k3 = k3c / d
        vt = math.sqrt(vt2)
        s = vt2 / d
        av = abs(vperp)
        am = amax[q]
        jerk = 3.0 * (vt * am + av * s) / d
        snap = (3.0 / d) * (
            am * am + 2.0 * s * am + s * s + 4.0 * av * vt * am / d + 4.0 * av * av * s / d
        )
        margin = 2.0 * Aq * (jerk * dt3 / 12.0 + snap * dt4 / 24.0) + (
            2.0 * av + 2.0 * (am + s) * dt
        ) * (snap * dt3 / 6.0)
        centre = (Aq * dt - 2.0 * w) / half_dt
        e = Aq * dt + 2.0 * w
        disc = e * e + (4.0 * gain[q] * dt) * hq - 4.0 * margin
        half = math.sqrt(_mx(disc, 0.0)) / half_dt
        lo = centre - half
        hi = centre + half
        cx = sg * (px / d + k3 * tx)
        cy = sg * (py / d + k3 * ty)
        off = sg * (vt2 / d) * (1.0 - k3 * vperp)
        h[q] = hq
        h[k + q] = hq
        coef[0, q] = -cx
        coef[1, q] = -cy
        coef[0, k + q] = cx
        coef[1, k + q] = cy
        rhs[q] = off - lo
        rhs[k + q] = hi - off
    if acc2.shape[0]:
        for q in range(2 * k):
            x0, x1 = coef[0, q], coef[1, q]
            rhs[q] = rhs[q] - acc2[q] * math.sqrt(x0 * x0 + x1 * x1)
    return bad


def candidates(ca, cb, alpha_a, alpha_b, rhs, hb, out):
    """``out`` ← the rows that can bind in the box (``SafetyFilter._assemble``:
    ``(|ca_x| + |ca_y|)α_a + (|cb_x| + |cb_y|)α_b > rhs``).  Returns the first row with a
    non-finite bound or a NaN barrier value, or -1."""
    bad = -1
    for k in range(rhs.shape[0]):
        reach = (abs(ca[0, k]) + abs(ca[1, k])) * alpha_a[k] + (
            abs(cb[0, k]) + abs(cb[1, k])
        ) * alpha_b[k]
        out[k] = reach > rhs[k]
        if bad < 0 and (not math.isfinite(rhs[k]) or hb[k] != hb[k]):
            bad = k
    return bad


def values(C, cols, x, out):
    """``out`` (m,) ← the row values ``((ca_x x_a,x + ca_y x_a,y) + cb_x x_b,x) + cb_y x_b,y`` of
    the stacked coefficients ``C`` (4, m) at their columns ``cols`` (4, m) of ``x``
    (:func:`formation.safety.problem.stacked_values`)."""
    for q in range(out.shape[0]):
        out[q] = (
            (C[0, q] * x[cols[0, q]] + C[1, q] * x[cols[1, q]]) + C[2, q] * x[cols[2, q]]
        ) + C[3, q] * x[cols[3, q]]


def dense_rows(C, cols, sel, every, G):
    """``G`` (k, n), zeros on entry ← the rows ``sel`` of ``C`` (all of them if ``every``), as
    ``SafetyFilter``'s ``_dense_all`` writes them: ``ca`` set at its columns, then ``cb`` added
    at its columns on the rows whose ``cb`` is not zero."""
    k = G.shape[0]
    for r in range(k):
        q = r if every else sel[r]
        G[r, cols[0, q]] = C[0, q]
        G[r, cols[1, q]] = C[1, q]
        if C[2, q] != 0.0 or C[3, q] != 0.0:
            G[r, cols[2, q]] = G[r, cols[2, q]] + C[2, q]
            G[r, cols[3, q]] = G[r, cols[3, q]] + C[3, q]


def reach(C, cols, x, rhs, tol, radius, norm, room, far):
    """The rows out of reach within ``radius`` of ``x`` (``SafetyFilter._reduced_qp``): ``norm``
    ← ``‖ca‖ + ‖cb‖``, ``room`` ← ``(rhs - tol (1 + |rhs|)) - value at x``, ``far`` ←
    ``norm · radius < room``; returns the number of far rows."""
    count = 0
    for q in range(rhs.shape[0]):
        c0, c1, c2, c3 = C[0, q], C[1, q], C[2, q], C[3, q]
        v = ((c0 * x[cols[0, q]] + c1 * x[cols[1, q]]) + c2 * x[cols[2, q]]) + c3 * x[cols[3, q]]
        nq = math.sqrt(c0 * c0 + c1 * c1) + math.sqrt(c2 * c2 + c3 * c3)
        rq = (rhs[q] - tol * (1.0 + abs(rhs[q]))) - v
        norm[q] = nq
        room[q] = rq
        f = nq * radius < rq
        far[q] = f
        if f:
            count += 1
    return count


def _row_value(C, cols, x, q):
    return ((C[0, q] * x[cols[0, q]] + C[1, q] * x[cols[1, q]]) + C[2, q] * x[cols[2, q]]) + C[
        3, q
    ] * x[cols[3, q]]


def nominal(uf, lb, ub, C, cols, hc, xc, lhs0):
    """``SafetyFilter.solve``'s nominal check: ``xc`` ← ``u_f`` clipped to the box; when it is
    in the box (``xc == u_f``), ``lhs0`` ← the rows' values at ``u_f`` (:func:`values`).
    Returns 0 (not in the box; ``lhs0`` untouched), 1 (in the box, a row above ``hc``) or 2 (in
    the box, every row ``≤ hc``)."""
    inbox = True
    for r in range(uf.shape[0]):
        v = _mn(_mx(uf[r], lb[r]), ub[r])
        xc[r] = v
        if not v == uf[r]:
            inbox = False
    if not inbox:
        return 0
    ok = True
    for q in range(hc.shape[0]):
        v = _row_value(C, cols, uf, q)
        lhs0[q] = v
        if not v <= hc[q]:
            ok = False
    return 2 if ok else 1


def accept(lhs, hc, x, lbt, ubt, lb, ub, tol, xc):
    """``SafetyFilter._solve_rows``' check of a sub-QP answer: ``tol`` ← ``1e-6 (1 + |hc|)``,
    ``xc`` ← ``x`` clipped to ``[lb, ub]``; returns 1 when no row exceeds ``hc + tol`` and ``x``
    is within ``[lbt, ubt]``, else 0 (inaccurate)."""
    ok = 1
    for q in range(hc.shape[0]):
        t = 1e-6 * (1.0 + abs(hc[q]))
        tol[q] = t
        if lhs[q] - hc[q] > t:
            ok = 0
    for r in range(x.shape[0]):
        if x[r] < lbt[r] or x[r] > ubt[r]:
            ok = 0
        xc[r] = _mn(_mx(x[r], lb[r]), ub[r])
    return ok


def active(C, cols, x, h, tol, have_tol, mask):
    """``mask`` ← the rows active at ``x``: ``h - value ≤ tol`` (``tol`` given, or
    ``1e-6 (1 + |h|)``), ``SafetyFilter.solve``'s active set."""
    for q in range(h.shape[0]):
        t = tol[q] if have_tol else 1e-6 * (1.0 + abs(h[q]))
        mask[q] = h[q] - _row_value(C, cols, x, q) <= t


# --------------------------------------------------------------------------------------- loader
_NAMES = (
    "backup_input",
    "exact_setup",
    "within_reach",
    "margin",
    "rows",
    "pair_rows",
    "candidates",
    "values",
    "dense_rows",
    "reach",
    "nominal",
    "accept",
    "active",
)
_HELPERS = ("_mx", "_mn", "_s2", "_stop", "_kk", "_kdk", "_row_value")
_LOADED = None


class _Compiled:
    """The compiled kernels (attributes named as the functions above); one per process, so a
    copy is the same object and a pickle loads them again where it is read."""

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __reduce__(self):
        return (load, ())


def available() -> bool:
    """numba can be imported (imports it)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def _signatures(types):
    """One signature per kernel: read-only inputs of any layout (so cached read-only index
    arrays, views and fresh arrays share one compiled version), C-contiguous outputs."""
    f8, ip = types.float64, types.intp

    def ro(dtype, nd):
        return types.Array(dtype, nd, "A", readonly=True)

    F1, F2, F3, I1, I2 = ro(f8, 1), ro(f8, 2), ro(f8, 3), ro(ip, 1), ro(ip, 2)
    O1, O2 = types.Array(f8, 1, "C"), types.Array(f8, 2, "C")
    B1, R1 = types.Array(types.boolean, 1, "C"), ro(types.boolean, 1)
    pairs, obs, walls = (I1, I1, F1, f8), (I1, F2, F1, F1), (I1, F2, F1, F1)
    rows = (F2, F2, F1, f8, f8, F1, F2, F2, I1, I1, f8, F1, I1, F2, F1, F1, I1, F2, F1, F1)
    pair = (F2, F2, I1, I1, I1, F1, F1, F1, F1, F1, F1, F1, F1, f8, f8, f8)
    return {
        "backup_input": types.void(F2, F1, f8, O2),
        "exact_setup": types.void(
            F2, F2, F1, f8, f8, f8, I1, I1, f8, I1, F2, F1, I1, F2, F1, O1, O1, O1, O2
        ),
        "within_reach": ip(F2, F2, F1, f8, F1, f8, *pairs, *obs, *walls, B1, B1, B1),
        "margin": types.void(F2, F2, F1, f8, F1, F3, *pairs, *obs, *walls, F1, R1, R1, R1, O1),
        "rows": ip(*rows, O2, O2, O1, O1, O1),
        "pair_rows": ip(*pair, O1, O2, O1),
        "candidates": ip(F2, F2, F1, F1, F1, F1, B1),
        "values": types.void(F2, I2, F1, O1),
        "dense_rows": types.void(F2, I2, I1, types.boolean, O2),
        "reach": ip(F2, I2, F1, F1, f8, f8, O1, O1, B1),
        "nominal": ip(F1, F1, F1, F2, I2, F1, O1, O1),
        "accept": ip(F1, F1, F1, F1, F1, F1, F1, O1, O1),
        "active": types.void(F2, I2, F1, F1, F1, types.boolean, B1),
    }


def load() -> _Compiled:
    """The kernels compiled with numba (once per process; raises ImportError without numba).

    ``cache=True`` keeps the machine code in ``__pycache__`` beside this file (or numba's
    user-wide cache directory when that is not writable); when no cache directory can be used
    at all, the kernels are compiled in memory (each process then compiles them again)."""
    global _LOADED
    if _LOADED is not None:
        return _LOADED
    try:  # an optional back end: exported scripts run where numba is absent (numpy path)
        import numba
        from numba import types
    except ImportError:
        raise

    _LOADED = jit_module(
        numba, globals(), _HELPERS, _NAMES, _signatures(types), _Compiled(), "kernels"
    )
    return _LOADED


def jit_module(numba, g: dict, helpers, names, sigs: dict, into, label: str):
    """Compile the kernels ``names`` of the module whose globals are ``g`` with their
    signatures ``sigs`` (without fastmath, numpy's error model, cached on disk unless
    ``FORMATION_KERNELS_NO_CACHE=1``), after rebinding its ``helpers`` to jitted versions
    (numba looks them up in the module's globals at compile time and compiles them into the
    kernels).  Without a usable cache folder the kernels are compiled in memory, with a
    ``RuntimeWarning``.  The compiled kernels become attributes of ``into`` (the module's own
    namespace class, which pickles as a reload of that module's kernels); returns it."""
    opts = {"nogil": True, "error_model": "numpy", "fastmath": False}
    for name in helpers:
        if not isinstance(g[name], numba.core.registry.CPUDispatcher):
            g[name] = numba.njit(**opts)(g[name])
    ns = into
    for name in names:
        try:
            fn = numba.njit(sigs[name], cache=_CACHE, **opts)(g[name])
        except (RuntimeError, OSError) as exc:  # no usable cache directory for this file
            warnings.warn(
                f"formation.safety {label}: numba cannot cache ({exc}); compiling in memory",
                RuntimeWarning,
                stacklevel=3,
            )
            fn = numba.njit(sigs[name], cache=False, **opts)(g[name])
        setattr(ns, name, fn)
    return ns


#: the disk cache (``FORMATION_KERNELS_NO_CACHE=1`` turns it off, e.g. to time the compilation)
_CACHE = os.environ.get("FORMATION_KERNELS_NO_CACHE", "") != "1"


def loaded():
    """The compiled kernels if this process has loaded them already, else None (no import)."""
    return _LOADED


def resolve(choice: str):
    """The kernels for ``SafetyFilter(kernels=choice)``: the compiled namespace, or None for the
    numpy path.  ``"auto"`` falls back to numpy without numba, or when numba fails to compile
    the kernels (a ``RuntimeWarning``, once per process); ``"numba"`` raises
    :class:`KernelsUnavailableError` then."""
    global _FAILED
    if choice == "numpy":
        return None
    if _FAILED is not None and choice == "auto":
        return None
    try:
        return load()
    except ImportError as exc:
        if choice == "numba":
            raise KernelsUnavailableError(
                f"kernels='numba' needs the numba package, which cannot be imported ({exc}); "
                "install numba or pass kernels='auto' (numba when importable, else numpy) or "
                "kernels='numpy'"
            ) from None
        return None
    except Exception as exc:  # numba present but unable to compile them (version, platform)
        if choice == "numba":
            raise KernelsUnavailableError(
                f"kernels='numba': numba cannot compile the safety filter's kernels "
                f"({type(exc).__name__}: {str(exc)[:300]}); pass kernels='numpy'"
            ) from exc
        _FAILED = exc
        warnings.warn(
            f"formation.safety kernels: numba cannot compile them ({type(exc).__name__}: "
            f"{str(exc)[:200]}); the safety filter uses its numpy path (the same numbers)",
            RuntimeWarning,
            stacklevel=3,
        )
        return None


#: the error of a failed compilation (kernels="auto" then stays on numpy in this process)
_FAILED: Exception | None = None
