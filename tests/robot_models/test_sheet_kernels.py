"""The compiled ARAP local step (robot_models.sheet._kernels) against the numpy reference."""

import sys

import numpy as np
import pytest

from formation.errors import HarnessError
from robot_models.sheet import ArapSheet, rectangle_mesh
from robot_models.sheet import _kernels as K
from robot_models.sheet import arap as A

numba = pytest.importorskip("numba")
C = A._GRAM_SQRT_RCOND


def _cells(rng, k, cond=3.0):
    """``a (2, 3, K)``: column 1 = column 0 turned away from it, so σ₂/σ₁ is far from 0."""
    a0 = rng.standard_normal((3, k))
    a1 = cond * np.cross(a0.T, rng.standard_normal((k, 3))).T + 0.3 * a0
    return np.ascontiguousarray(np.stack([a0, a1]))


def _numpy(a):
    with np.errstate(all="ignore"):
        return A._planar_core(a)


def test_planar_core_is_the_numpy_closed_form_bit_for_bit():
    rng = np.random.default_rng(1)
    kern = K.load()
    for k in (1, 7, 400):
        a = _cells(rng, k)
        a *= 10.0 ** rng.uniform(-3, 1)  # any scale
        r = np.empty_like(a)
        ok = kern.planar_core(a, r, C)
        ref, bad = _numpy(a)
        quick = float(np.sqrt(np.min(_gram_det(a)))) > C * float(np.max(_gram_tr(a)))
        assert ok == quick
        if ok:
            assert bad is None and np.array_equal(r, ref)
        r_py, ok_py = K.reference(a, C)  # the same function, not compiled
        assert ok_py == ok and np.array_equal(r_py, r)


def _gram_det(a):
    g = np.einsum("jik,lik->jlk", a, a)
    return g[0, 0] * g[1, 1] - g[0, 1] ** 2


def _gram_tr(a):
    return np.einsum("jik,jik->k", a, a)


@pytest.mark.parametrize("case", ["rank1", "zero", "nan", "inf"])
def test_planar_core_reports_the_cells_the_numpy_path_must_handle(case):
    # a nearly rank-1 cell, a zero cell, a NaN or an infinity: the kernel says "not ok", so
    # the caller takes the numpy path (cross-product form, then SVD) for that call
    a = _cells(np.random.default_rng(2), 50)
    if case == "rank1":
        a[1, :, 17] = 2.0 * a[0, :, 17] + 1e-9
    elif case == "zero":
        a[:, :, 3] = 0.0
    elif case == "nan":
        a[0, 1, 9] = np.nan
    else:
        a[1, 2, 0] = np.inf
    r = np.empty_like(a)
    assert not K.load().planar_core(a, r, C)
    assert not K.reference(a, C)[1]


def test_max_abs_diff_is_numpys_max_of_abs_differences():
    rng = np.random.default_rng(3)
    kern = K.load()
    x, y = rng.standard_normal((3, 200)), rng.standard_normal((3, 200))
    assert kern.max_abs_diff(x, y) == float(np.abs(x - y).max())
    assert kern.max_abs_diff(x.T, y.T) == float(np.abs(x - y).max())  # any layout
    y[1, 5] = np.nan
    assert np.isnan(kern.max_abs_diff(x, y))
    assert kern.max_abs_diff(x, x) == 0.0


def _path(sheet, rng, n=120, step=0.03):
    """Rough grasp moves: random 3 cm steps and turns (so iterations do not settle)."""
    P = sheet.rest_grasp_xy.copy()
    for _ in range(n):
        a = rng.uniform(-0.2, 0.2)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        P = rot @ P + rng.uniform(-step, step, (2, 1)) + rng.uniform(-0.005, 0.005, P.shape)
        yield P


@pytest.mark.parametrize(
    "mesh, opts",
    [
        (rectangle_mesh(0.6, 0.75, 20, 20), {}),  # band solver
        (rectangle_mesh(0.45, 0.56, 10, 15), {"grasp": "corners", "sag": 0.05, "iterations": 3}),
        (rectangle_mesh(0.6, 0.75, 25, 25), {}),  # grid solver (>= 500 nodes)
        (rectangle_mesh(0.6, 0.75, 12, 12), {"sag": 1e-3, "iterations": 8, "tol": 0.0}),
    ],
)
def test_sheet_frames_with_the_kernels_equal_the_numpy_frames(mesh, opts):
    fast = ArapSheet(mesh, 4, kernels="numba", **opts)
    ref = ArapSheet(mesh, 4, kernels="numpy", **opts)
    for P in _path(ref, np.random.default_rng(4)):
        x_fast, x_ref = fast.update(P, 0.033), ref.update(P, 0.033)
        assert np.array_equal(x_fast, x_ref)
        assert fast.iterations_used == ref.iterations_used
        assert fast.last_change == ref.last_change
    assert np.array_equal(fast.rotations, ref.rotations)


def test_kernels_option_and_auto_rule(monkeypatch):
    mesh = rectangle_mesh(0.3, 0.3, 6, 6)
    with pytest.raises(HarnessError, match="kernels"):
        ArapSheet(mesh, 4, kernels="fast")
    assert K.resolve("numpy") is None
    assert K.resolve("auto") is K.load()  # numba is imported in this process
    monkeypatch.delitem(sys.modules, "numba")
    assert K.resolve("auto") is None  # not imported: the sheet does not import it itself
    monkeypatch.setattr(K, "_LOADED", None)
    monkeypatch.setitem(sys.modules, "numba", None)  # not installed
    with pytest.raises(K.KernelsUnavailableError, match="needs numba") as info:
        ArapSheet(mesh, 4, kernels="numba")
    assert isinstance(info.value, ImportError) and isinstance(info.value, HarnessError)
    sheet = ArapSheet(mesh, 4)  # auto still works (numpy)
    sheet.update(sheet.rest_grasp_xy + 0.01, 0.033)


def test_band_factorization_runs_on_one_blas_thread(monkeypatch):
    # OpenBLAS's threads made the narrow-band dpbtrf ~400x slower on 2 cores (robot_models/
    # sheet/_base.py): the factorization of both models runs with BLAS limited to one thread
    threadpoolctl = pytest.importorskip("threadpoolctl")
    from robot_models.sheet import MassSpringSheet, _base

    seen = []
    real = _base.lapack.dpbtrf

    def spy(*args, **kwargs):
        # the BLAS pools only: an OpenMP pool loaded by another library (numba's threading
        # layer, once some test has used it) is not limited and not asked to be
        info = threadpoolctl.threadpool_info()
        seen.append({i["num_threads"] for i in info if i["user_api"] == "blas"})
        return real(*args, **kwargs)

    monkeypatch.setattr(_base.lapack, "dpbtrf", spy)
    mesh = rectangle_mesh(0.5, 0.5, 8, 8)
    MassSpringSheet(mesh, 4).update(np.array([[0.0, 0.3, 0.3, 0.0], [0.0, 0.0, 0.3, 0.3]]), 0.01)
    ArapSheet(mesh, 4, kernels="numpy")
    assert len(seen) == 2 and all(s <= {1} for s in seen)
