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
import warnings

import numpy as np

from formation.safety import _kernels

__all__ = ["load"]

_TINY = 1e-12
# rebound to the compiled helpers of formation.safety._kernels by load()
_mx = _kernels._mx
_mn = _kernels._mn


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
                a = -(mx * wx + my * wy) + extra + xturn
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


_NAMES = ("frame_margin",)
_LOADED = None


class _Compiled:
    """The compiled frame kernels (attributes named as the functions above)."""


def _signatures(types):
    f8 = types.float64

    def ro(dtype, nd):
        return types.Array(dtype, nd, "A", readonly=True)

    F1, F2, F3, I1 = ro(f8, 1), ro(f8, 2), ro(f8, 3), ro(types.intp, 1)
    O1 = types.Array(f8, 1, "C")
    scal = (f8,) * 11  # kappa .. d_min
    return {
        "frame_margin": types.void(
            F2, F2, F3, F1, F1, F1, *scal, F1, F1, F1, F1, F1, I1, I1, F1, F1, O1
        ),
    }


def load() -> _Compiled:
    """The frame kernels compiled with numba (once per process; raises ImportError without
    numba), with the options and the cache of :func:`formation.safety._kernels.load`."""
    global _LOADED, _mx, _mn
    if _LOADED is not None:
        return _LOADED
    _kernels.load()  # imports numba (ImportError without it) and compiles the shared helpers
    import numba
    from numba import types

    _mx, _mn = _kernels._mx, _kernels._mn  # the compiled helpers, inlined at compile time
    g = globals()
    opts = {"nogil": True, "error_model": "numpy", "fastmath": False}
    sigs = _signatures(types)
    ns = _Compiled()
    for name in _NAMES:
        try:
            fn = numba.njit(sigs[name], cache=_kernels._CACHE, **opts)(g[name])
        except (RuntimeError, OSError) as exc:  # no usable cache directory for this file
            warnings.warn(
                f"formation.safety frame kernels: numba cannot cache ({exc}); compiling in memory",
                RuntimeWarning,
                stacklevel=2,
            )
            fn = numba.njit(sigs[name], cache=False, **opts)(g[name])
        setattr(ns, name, fn)
    _LOADED = ns
    return ns
