"""Compiled kernel of the ARAP closed-form local step (private; optional numba).

:func:`planar_core` is :func:`robot_models.sheet.arap._planar_core` written out cell by cell:
the same floating-point operations on the same operands in the same order (each Gram entry is
the sum ``(x₀ + x₁) + x₂`` that numpy's reduction over the length-3 axis computes; products,
square roots and the division are IEEE-exact elementwise), compiled by numba without
``fastmath`` (no reassociation, no fused multiply–add contraction), so its rotations are the
numpy path's bit for bit (tests/robot_models/test_sheet_kernels.py). It also returns the
numpy path's "no weak cell" test, ``min s > c · max tr`` (false when any s or tr is NaN);
when that test fails the caller redoes the call with the numpy path, which handles the weak
cells. The numpy code stays the reference and the default wherever numba is absent.

numba is imported by :func:`load` only: ``ArapSheet(kernels="auto")`` uses the kernel when
numba is already imported by the process (e.g. by the safety filter's kernels), so a sheet
never pays the import (≈ 0.6 s, more than a Fig. 2 run's sheet updates would save);
``kernels="numba"`` imports it.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from formation.errors import HarnessError

__all__ = ["KERNEL_CHOICES", "KernelsUnavailableError", "load", "resolve"]

#: values of ``ArapSheet(kernels=...)``
KERNEL_CHOICES = ("auto", "numba", "numpy")


class KernelsUnavailableError(HarnessError, ImportError):
    """``kernels="numba"`` was asked for and numba cannot be imported."""


def planar_core(a, r, c):
    """Closed-form local step of ``a (2, 3, K)`` into ``r (2, 3, K)``; the "no weak cell" test.

    ``c`` is ``_GRAM_SQRT_RCOND``. Returns True when ``min_k s_k > c · max_k tr_k`` (then ``r``
    is the numpy path's answer for every cell), False otherwise (``r`` is then to be ignored).
    """
    k_n = a.shape[2]
    s_min = math.inf
    tr_max = -math.inf
    nan = False
    for k in range(k_n):
        a00, a01, a02 = a[0, 0, k], a[0, 1, k], a[0, 2, k]
        a10, a11, a12 = a[1, 0, k], a[1, 1, k], a[1, 2, k]
        g0 = (a00 * a00 + a01 * a01) + a02 * a02
        g1 = (a10 * a10 + a11 * a11) + a12 * a12
        g2 = (a00 * a10 + a01 * a11) + a02 * a12
        s = g0 * g1
        s = s - g2 * g2
        s = math.sqrt(s) if s >= 0.0 else math.nan
        tr = g0 + g1
        d = s + s
        d = d + tr
        d = math.sqrt(d) if d >= 0.0 else math.nan
        d = d * s
        d = 1.0 / d if d != 0.0 else math.inf
        c0 = (g1 + s) * d
        c1 = (g0 + s) * d
        g01 = g2 * d
        r[0, 0, k] = a00 * c0 - a10 * g01
        r[0, 1, k] = a01 * c0 - a11 * g01
        r[0, 2, k] = a02 * c0 - a12 * g01
        r[1, 0, k] = a10 * c1 - a00 * g01
        r[1, 1, k] = a11 * c1 - a01 * g01
        r[1, 2, k] = a12 * c1 - a02 * g01
        if s != s or tr != tr:
            nan = True
        elif s < s_min:
            s_min = s
        if tr > tr_max:
            tr_max = tr
    return (not nan) and s_min > c * tr_max


def max_abs_diff(x, y):
    """``max |x − y|`` over two ``(n, m)`` arrays (NaN if any difference is NaN), which is
    ``float(np.abs(x − y).max())`` exactly: a maximum does not depend on the order."""
    out = 0.0
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            d = abs(x[i, j] - y[i, j])
            if d != d:
                return math.nan
            if d > out:
                out = d
    return out


class _Compiled:
    """The compiled kernels (attributes named as the functions above)."""


_LOADED = None


def load():
    """The compiled :func:`planar_core` and :func:`max_abs_diff` (attributes of the result;
    numba imported, the machine code cached on disk)."""
    global _LOADED
    if _LOADED is None:
        try:
            import numba
        except ImportError as exc:
            raise KernelsUnavailableError(
                f"ArapSheet kernels='numba' needs numba, which cannot be imported ({exc}); "
                "use kernels='auto' or 'numpy'"
            ) from None
        f8, t = numba.types.float64, numba.types
        jit = {"cache": True, "nogil": True, "error_model": "numpy"}
        out = _Compiled()
        a3 = t.Array(f8, 3, "C", readonly=True)
        out.planar_core = numba.njit(t.boolean(a3, t.Array(f8, 3, "C"), f8), **jit)(planar_core)
        a2 = t.Array(f8, 2, "A", readonly=True)
        out.max_abs_diff = numba.njit(f8(a2, a2), **jit)(max_abs_diff)
        _LOADED = out
    return _LOADED


def resolve(kernels: str):
    """The kernel for a ``kernels`` choice now: compiled, or None for the numpy path.

    ``"numpy"``: None; ``"numba"``: compiled (raises :class:`KernelsUnavailableError` without
    numba); ``"auto"``: compiled if numba is already imported in this process, else None (the
    caller asks again later).
    """
    if kernels == "numpy":
        return None
    if kernels == "auto" and sys.modules.get("numba") is None:
        return None
    return load()


def reference(a: np.ndarray, c: float) -> tuple[np.ndarray, bool]:
    """:func:`planar_core` run as plain Python (no numba), for the tests: ``(r, ok)``."""
    r = np.empty_like(a)
    with np.errstate(all="ignore"):  # numpy scalars here: s = 0 divides by zero, as compiled
        return r, bool(planar_core(a, r, c))
