"""ArapSheet: weights, local step rotations, global step, rigid motions, sag, stretch, bad input."""

import inspect

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from formation.errors import NonFiniteError, RangeError, ShapeError, UnknownOptionError
from robot_models.sheet import (
    ArapSheet,
    arap_weights,
    best_rotations,
    max_stretch_ratio,
    polygon_mesh,
    rectangle_mesh,
    sag,
)


def _rot(th):
    return np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def _moved(nodes, th, t):
    out = nodes.copy()
    out[:2] = _rot(th) @ out[:2] + t
    return out


def test_cotangent_weights_on_a_grid_known_answer():
    dx, dy = 0.1, 0.05
    m = rectangle_mesh(0.3, 0.1, 4, 3)
    w = arap_weights(m, "cotangent")
    d = m.nodes[:, m.edges[:, 1]] - m.nodes[:, m.edges[:, 0]]
    horizontal = np.isclose(d[1], 0)
    vertical = np.isclose(d[0], 0)
    diagonal = ~horizontal & ~vertical
    on_boundary_y = np.isclose(np.abs(m.nodes[1, m.edges[:, 0]]), 0.05) & horizontal
    on_boundary_x = np.isclose(np.abs(m.nodes[0, m.edges[:, 0]]), 0.15) & vertical
    # right triangles: the angle opposite a leg a, with other leg b, has cot = b / a
    np.testing.assert_allclose(w[diagonal], 0.0, atol=1e-12)
    np.testing.assert_allclose(w[horizontal & ~on_boundary_y], dy / dx, rtol=1e-12)
    np.testing.assert_allclose(w[horizontal & on_boundary_y], dy / dx / 2, rtol=1e-12)
    np.testing.assert_allclose(w[vertical & ~on_boundary_x], dx / dy, rtol=1e-12)
    np.testing.assert_allclose(w[vertical & on_boundary_x], dx / dy / 2, rtol=1e-12)
    np.testing.assert_array_equal(arap_weights(m, "uniform"), 1.0)


_mats = arrays(np.float64, (3, 3), elements=st.floats(-2, 2, allow_subnormal=False))


@given(s=_mats, flat=st.booleans())
def test_newton_rotations_match_svd(s, flat):
    if flat:
        s = s.copy()
        s[2] = 0.0  # the rank-2 covariances of a flat rest sheet
    sv = np.linalg.svd(s, compute_uv=False)
    if sv[1] < 1e-3 * max(sv[0], 1e-12):
        return  # rank < 2: the optimal rotation is not unique
    r_svd = best_rotations(s[None], method="svd")[0]
    r_new = best_rotations(s[None], method="newton")[0]
    np.testing.assert_allclose(r_new, r_svd, atol=1e-9)
    for r in (r_svd, r_new):
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    # it is the maximizer: no random rotation does better
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    q *= np.sign(np.linalg.det(q))
    assert np.trace(q @ s) <= np.trace(r_svd @ s) + 1e-12


def test_svd_rotation_reflection_fix_known_answer():
    s = np.diag([1.0, 2.0, -3.0])  # det < 0: best proper rotation flips the two smallest |σ|
    r = best_rotations(s[None], method="svd")[0]
    np.testing.assert_allclose(r, np.diag([-1.0, 1.0, -1.0]), atol=1e-12)
    assert np.trace(r @ s) == pytest.approx(4.0)


@pytest.mark.slow
def test_rest_is_an_equilibrium_without_sag():
    m = rectangle_mesh(0.6, 0.75, 13, 16)
    a = ArapSheet(m, 6, sag=0.0)
    p = a.rest_grasp_xy
    for _ in range(1000):
        x = a.update(p, 0.033)
    np.testing.assert_allclose(x, a.rest_nodes, atol=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("sag_value", [0.0, 1e-2])
@pytest.mark.parametrize("n_robots", [4, 6])
def test_rigid_motion_moves_the_sheet_rigidly(sag_value, n_robots):
    m = rectangle_mesh(0.45, 0.56, 8, 9)
    a = ArapSheet(m, n_robots, sag=sag_value, iterations=3000, tol=1e-13)
    p = a.rest_grasp_xy * 0.9  # a deformed (and, with sag, drooping) start
    x0 = a.update(p, 0.033)
    a.iterations = 5
    for k, (th, t) in enumerate([(0.4, [[0.1], [0.0]]), (-1.3, [[0.5], [-0.3]])]):
        x = a.update(_rot(th) @ p + np.array(t), 0.033)
        np.testing.assert_allclose(x, _moved(x0, th, np.array(t)), atol=1e-8, err_msg=str(k))
    # without the rigid initial guess the iterations still converge to the rigid motion
    plain = ArapSheet(m, n_robots, sag=0.0, warm_start="previous", iterations=5000, tol=1e-12)
    q = plain.rest_grasp_xy
    plain.update(q, 0.033)
    x = plain.update(_rot(0.05) @ q + 0.01, 0.033)
    np.testing.assert_allclose(x, _moved(plain.rest_nodes, 0.05, 0.01), atol=1e-8)


@pytest.mark.slow
def test_iterations_decrease_the_objective():
    m = rectangle_mesh(0.45, 0.56, 8, 9)
    for rotation in ("svd", "newton"):
        a = ArapSheet(m, 4, sag=1e-2, iterations=1, rotation=rotation)
        p = a.rest_grasp_xy * 0.85
        energy = []
        for _ in range(150):
            a.update(p, 0.033)
            energy.append(a.energy())
        assert np.all(np.diff(energy) <= 1e-12), rotation
        assert energy[-1] < 0.5 * energy[0]


def test_objective_gradient_is_the_global_step_residual():
    # d/dx [min_R E + 4 sag sum A z] = 4 (L x - b(R*) + sag A e_z); zero at the converged shape
    m = rectangle_mesh(0.3, 0.4, 5, 6)
    sag_value = 0.05
    a = ArapSheet(m, 4, sag=sag_value, iterations=4000, tol=1e-14)
    p = a.rest_grasp_xy * 0.9
    x_conv = a.update(p, 0.033)
    rng = np.random.default_rng(2)
    x_pert = x_conv + 0.01 * rng.standard_normal(x_conv.shape)
    w = arap_weights(m)
    i, j = m.edges.T
    ebar = a.rest_nodes[:, i] - a.rest_nodes[:, j]
    areas = m.node_areas()
    for x, want_zero in ((x_conv, True), (x_pert, False)):
        e = x[:, i] - x[:, j]
        s = np.zeros((m.n_nodes, 3, 3))
        np.add.at(s, i, w[:, None, None] * np.einsum("ae,be->eab", ebar, e))
        np.add.at(s, j, w[:, None, None] * np.einsum("ae,be->eab", ebar, e))
        r = best_rotations(s, method="svd")
        t = 0.5 * w[None] * np.einsum("eab,be->ae", r[i] + r[j], ebar)
        lx = np.zeros_like(x)
        b = np.zeros_like(x)
        np.add.at(lx.T, i, (w * e).T)
        np.add.at(lx.T, j, -(w * e).T)
        np.add.at(b.T, i, t.T)
        np.add.at(b.T, j, -t.T)
        analytic = 4 * (lx - b)
        analytic[2] += 4 * sag_value * areas
        h = 1e-6
        free = np.setdiff1d(np.arange(m.n_nodes), a.grasp_nodes)[::3]
        for k in free:
            for d in range(3):
                xp, xm = x.copy(), x.copy()
                xp[d, k] += h
                xm[d, k] -= h
                fd = (a.energy(xp) - a.energy(xm)) / (2 * h)
                assert fd == pytest.approx(analytic[d, k], abs=1e-6)
        if want_zero:
            assert np.max(np.abs(analytic[:, free])) < 1e-8
        else:
            assert np.max(np.abs(analytic[:, free])) > 1e-3


def _converged(a, p):
    a.reset()
    a.update(p, 0.033)
    return a.update(p, 0.033)


@pytest.mark.slow
def test_stretch_grows_when_pulled_apart():
    m = rectangle_mesh(0.6, 0.75, 9, 11)
    a = ArapSheet(m, 6, sag=1e-3, iterations=2000, tol=1e-10)
    p = a.rest_grasp_xy
    stretch = [max_stretch_ratio(m, _converged(a, p * s)) for s in (1.0, 1.05, 1.1, 1.2)]
    assert stretch[0] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.diff(stretch) > 0), stretch


@pytest.mark.slow
def test_sag_grows_when_brought_together():
    m = rectangle_mesh(0.45, 0.56, 9, 11)
    a = ArapSheet(m, 4, sag=1e-3, iterations=2000, tol=1e-10)
    p = a.rest_grasp_xy
    sags = [sag(m, _converged(a, p * s), reference_z=0.0) for s in (1.0, 0.95, 0.9, 0.8)]
    means = [s[0] for s in sags]
    assert means[0] < 0.01
    assert np.all(np.diff(means) > 0), means
    assert sags[-1][1] > 0.05  # at 80 % the middle droops by centimetres
    # with no sag term the compressed sheet stays in the plane of the handles
    flat = ArapSheet(m, 4, sag=0.0, iterations=200)
    x = _converged(flat, p * 0.8)
    np.testing.assert_allclose(x[2], 0.0, atol=1e-12)


def test_grasp_nodes_follow_the_robots_and_dt_is_only_time():
    m = polygon_mesh([[0, 1, 1, 0], [0, 0, 0.5, 0.5]], 0.1)
    a = ArapSheet(m, 4, grasp_height=0.2)
    p = a.rest_grasp_xy + np.array([[0.3], [0.1]])
    x = a.update(p, 0.05)
    np.testing.assert_allclose(x[:2, a.grasp_nodes], p, atol=1e-15)
    np.testing.assert_array_equal(x[2, a.grasp_nodes], 0.2)
    assert a.time == pytest.approx(0.05)
    assert 1 <= a.iterations_used <= 5
    b = ArapSheet(m, 4, grasp_height=0.2)
    np.testing.assert_array_equal(b.update(p, 10.0), x)


def test_every_option_is_documented():
    doc = ArapSheet.__doc__
    for name in inspect.signature(ArapSheet._setup).parameters:
        if name in ("self", "mesh", "n_robots"):
            continue
        assert name in doc, name


@pytest.mark.parametrize(
    "options, err, match",
    [
        ({"sag": -1.0}, RangeError, "sag must be >= 0.0, got -1.0"),
        ({"iterations": 0}, RangeError, r"iterations must be an integer in \[1, inf\], got 0"),
        ({"tol": float("nan")}, NonFiniteError, "tol must be finite"),
        ({"weights": "cot"}, RangeError, "weights must be one of 'cotangent', 'uniform'"),
        ({"rotation": "svdd"}, RangeError, "did you mean 'svd'"),
        ({"warm_start": "none"}, RangeError, "warm_start must be one of 'rigid', 'previous'"),
        ({"iteration": 3}, UnknownOptionError, "did you mean 'iterations'"),
        ({"grasp": "corners"}, RangeError, "needs n_robots equal to the number of corners"),
    ],
)
def test_bad_options(options, err, match):
    m = rectangle_mesh(0.5, 0.5, 5, 5)
    with pytest.raises(err, match=match):
        ArapSheet(m, 6, **options)


def test_bad_update_input():
    m = rectangle_mesh(0.5, 0.5, 5, 5)
    a = ArapSheet(m, 6)
    with pytest.raises(ShapeError, match=r"grasp_xy must have shape \(2, 6\).*got shape \(2, 4\)"):
        a.update(np.zeros((2, 4)), 0.033)
    with pytest.raises(NonFiniteError, match="grasp_xy must be finite, got inf"):
        a.update(np.full((2, 6), np.inf), 0.033)
    with pytest.raises(RangeError, match="dt must be > 0.0, got -0.1"):
        a.update(a.rest_grasp_xy, -0.1)
    with pytest.raises(ShapeError, match="mesh must be a SheetMesh"):
        ArapSheet("mesh", 6)
    with pytest.raises(ShapeError, match=r"nodes must have shape \(3, 25\)"):
        a.energy(np.zeros((3, 24)))


def test_settle_converges_and_keeps_the_per_update_budget():
    m = rectangle_mesh(0.45, 0.56, 8, 9)
    a = ArapSheet(m, 4, sag=1e-2)
    p = a.rest_grasp_xy * 0.9
    x = a.settle(p, tol=1e-10)
    assert a.last_change <= 1e-10
    assert a.iterations == 5 and a.tol == 1e-6 and a.time == 0.0
    np.testing.assert_allclose(a.update(p, 0.033), x, atol=1e-9)  # already the solution
    assert a.iterations_used == 1


@pytest.mark.slow
def test_polygon_sheet_rest_and_droop():
    m = polygon_mesh([[0.0, 1.0, 1.0, 0.5, 0.5, 0.0], [0.0, 0.0, 0.5, 0.5, 1.0, 1.0]], 0.1)
    assert np.all(arap_weights(m) >= 0)
    flat = ArapSheet(m, 6, sag=0.0)
    for _ in range(50):
        x = flat.update(flat.rest_grasp_xy, 0.033)
    np.testing.assert_allclose(x, flat.rest_nodes, atol=1e-12)
    droop = ArapSheet(m, 6)
    x = droop.settle(droop.rest_grasp_xy * 0.9)
    assert sag(m, x, reference_z=0.0)[1] > 0.05


def test_best_rotations_bad_input():
    with pytest.raises(ShapeError, match=r"s must have shape \(any, 3, 3\), got shape \(3, 3\)"):
        best_rotations(np.eye(3))
    with pytest.raises(ShapeError, match=r"r0 must have shape \(2, 3, 3\)"):
        best_rotations(np.zeros((2, 3, 3)), np.zeros((3, 3, 3)), method="newton")
    with pytest.raises(RangeError, match="method must be one of 'polar', 'newton', 'svd'"):
        best_rotations(np.zeros((2, 3, 3)), method="quaternion")


_RIGID_MESH = rectangle_mesh(0.45, 0.56, 6, 7)


@pytest.mark.slow
@given(
    th=st.floats(-np.pi, np.pi),
    tx=st.floats(-1.5, 1.5),
    ty=st.floats(-1.0, 1.0),
    n=st.sampled_from([4, 6]),
)
def test_rigid_motion_property(th, tx, ty, n):
    a = ArapSheet(_RIGID_MESH, n, sag=0.0)
    p = a.rest_grasp_xy
    a.update(p, 0.033)
    t = np.array([[tx], [ty]])
    x = a.update(_rot(th) @ p + t, 0.033)
    np.testing.assert_allclose(x, _moved(a.rest_nodes, th, t), atol=1e-8)
    assert max_stretch_ratio(_RIGID_MESH, x) == pytest.approx(1.0, abs=1e-9)


# ---------------------------------------------------------------- closed-form (planar) local step
_flat_mats = arrays(np.float64, (2, 3), elements=st.floats(-2, 2, allow_subnormal=False))


def _polar_error_bound(sv: np.ndarray) -> float:
    """Bound on the closed-form rotation's departure from SO(3) (|RᵀR − I|, |det R − 1|) for a
    flat covariance of singular values ``sv``, from the error model of ``_planar_rotations``:
    the Gram-determinant form (used only while σ₁σ₂ > 1e-2 (σ₁² + σ₂²), i.e. κ = σ₁/σ₂ ≲ 100)
    errs by ~eps κ², the cross-product form (κ up to ≈ 1e6, the SVD beyond) by ~eps κ.  The
    factor 16 is over the largest ratios measured on 40,000 adversarial covariances (nearly
    parallel rows at κ from 1 to 1e8, rounded entries, exact zeros): 4.7 eps κ² (κ < 10) and
    2.1 eps κ (κ ≥ 100); command: ``python tools/polar_error_sweep.py``."""
    eps = np.finfo(float).eps
    kappa = sv[0] / sv[1] if sv[1] > 0.0 else np.inf
    growth = kappa * kappa if kappa <= 400.0 else min(kappa, 2e6)
    return 1e-12 + 16.0 * eps * growth


@pytest.mark.slow
@given(rows=_flat_mats, general=arrays(np.float64, (3,), elements=st.floats(-2, 2)))
def test_polar_rotations_match_svd(rows, general):
    """The closed form is a proper rotation to its error model (:func:`_polar_error_bound`:
    ~eps κ, so 1.6e-12 at κ = 2.8e4, the random-profile example below) and maximizes tr(R S)
    as the SVD does.  Checked beyond hypothesis's examples over 40,000 adversarial covariances,
    every error within the bound: ``python tools/polar_error_sweep.py``."""
    s = np.zeros((2, 3, 3))
    s[0, :2] = rows  # flat covariance: S_k[2] = 0 (the closed form)
    s[1, :2] = rows
    s[1, 2] = general  # a general one: the SVD fallback (flat too when general is zero)
    r_svd = best_rotations(s, method="svd")
    r_pol = best_rotations(s, method="polar")
    for k, r in enumerate(r_pol):
        sv_k = np.linalg.svd(s[k], compute_uv=False)
        tol = _polar_error_bound(sv_k)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=tol)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=tol)
        if sv_k[1] < 1e-3 * max(sv_k[0], 1e-12):
            # rank < 2: not unique, but still a maximizer (the trace errs by ≲ the rotation's
            # error times |S|_F)
            allowed = 1e-9 + 4.0 * tol * np.sqrt((s[k] ** 2).sum())
            assert np.trace(r @ s[k]) == pytest.approx(np.trace(r_svd[k] @ s[k]), abs=allowed)
        else:
            np.testing.assert_allclose(r, r_svd[k], atol=1e-9)


def test_polar_rotations_near_rank_one_random_profile_example():
    """The example the random profile found: rows 1e-4 apart (κ ≈ 2.8e4, cross-product form),
    1.6e-12 from orthonormal, within the error model's bound (1.0e-10 there)."""
    s = np.zeros((1, 3, 3))
    s[0, :2] = [[0.0, 1.0, 1.0], [1e-4, 1.0, 1.0]]
    r = best_rotations(s, method="polar")[0]
    tol = _polar_error_bound(np.linalg.svd(s[0], compute_uv=False))
    err = np.abs(r.T @ r - np.eye(3)).max()
    assert 1e-13 < err <= tol < 1e-9
    rs = best_rotations(s, method="svd")[0]
    allowed = 4.0 * tol * np.sqrt((s[0] ** 2).sum())  # as in test_polar_rotations_match_svd
    assert np.trace(r @ s[0]) == pytest.approx(np.trace(rs @ s[0]), abs=allowed)


def test_polar_rotation_known_answers_and_degenerate_input():
    th = 0.7
    q = np.array([[np.cos(th), -np.sin(th), 0.0], [np.sin(th), np.cos(th), 0.0], [0, 0, 1]])
    tilt = np.array([[1.0, 0, 0], [0, np.cos(0.3), -np.sin(0.3)], [0, np.sin(0.3), np.cos(0.3)]])
    want = tilt @ q
    a = want @ np.diag([2.0, 0.5, 0.0])  # A = R diag(σ): the optimum is R, whatever σ > 0
    s = np.stack([a.T, np.diag([1.0, 1.0, 0.0]), np.diag([1.0, -1.0, 0.0])])
    r = best_rotations(s, method="polar")
    np.testing.assert_allclose(r[0], want, atol=1e-14)
    np.testing.assert_allclose(r[1], np.eye(3), atol=1e-15)
    # A = diag(1, −1, 0): a rotation by π about x turns e_y into −e_y (tr = 2, the bound σ₁ + σ₂)
    assert np.trace(r[2] @ s[2]) == pytest.approx(2.0, abs=1e-14)
    # rank 1 and zero covariances go to the SVD: proper rotations, no NaN, no warning
    deg = np.zeros((3, 3, 3))
    deg[1, 0, :] = [1.0, 2.0, 0.0]
    deg[2, :2, :2] = [[1.0, 1.0], [1.0, 1.0 + 1e-9]]  # nearly rank 1: σ₂/σ₁ ≈ 2.5e-10
    with np.errstate(all="raise"):
        r = best_rotations(deg, method="polar")
    assert np.all(np.isfinite(r))
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    np.testing.assert_allclose(r, best_rotations(deg, method="svd"), atol=1e-12)


def _moving_path(rest, steps):
    for k in range(steps):
        ph = 2 * np.pi * k / 120
        s = 1.0 - 0.1 * (1 - np.cos(ph))
        yield _rot(0.3 * np.sin(ph)) @ (s * rest) + np.array([[0.2 * np.sin(ph)], [0.0]])


@pytest.mark.parametrize("n_robots", [4, 6])
def test_default_local_step_equals_the_svd_local_step_along_a_path(n_robots):
    # polar (closed form) and svd are two exact solvers of the same local step: the frames agree
    # to round-off, while the sheet buckles (nearly rank-1 cells appear at the folds)
    m = rectangle_mesh(0.45, 0.56, 9, 12)
    polar = ArapSheet(m, n_robots, sag=0.05, iterations=3)
    ref = ArapSheet(m, n_robots, sag=0.05, iterations=3, rotation="svd")
    assert polar.rotation == "polar" and polar._planar
    for p in _moving_path(polar.rest_grasp_xy, 150):
        np.testing.assert_allclose(polar.update(p, 0.033), ref.update(p, 0.033), atol=1e-11)
    np.testing.assert_allclose(polar.rotations, ref.rotations, atol=1e-10)
    assert sag(m, polar.nodes, reference_z=0.0)[1] > 0.02  # it did buckle


def test_global_step_solves_the_laplacian_system():
    # the banded Cholesky (RCM order) against scipy's sparse direct solve of L_ff
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    m = polygon_mesh([[0, 1, 1, 0.5, 0.5, 0], [0, 0, 0.5, 0.5, 1, 1]], 0.08)
    a = ArapSheet(m, 6)
    assert a._band is not None
    w = arap_weights(m)
    i, j = m.edges.T
    lap = sp.coo_matrix((np.r_[-w, -w], (np.r_[i, j], np.r_[j, i])), shape=(m.n_nodes,) * 2)
    lap = (lap - sp.diags(np.asarray(lap.sum(axis=1)).ravel())).tocsc()
    f = a._fo
    rhs = np.random.default_rng(3).standard_normal((3, len(f)))
    want = spsolve(lap[f][:, f].tocsc(), rhs.T).T
    np.testing.assert_allclose(a._solve(rhs.copy()), want, rtol=1e-10, atol=1e-12)


def test_sparse_map_direct_kernel_matches_the_public_product():
    import scipy.sparse as sp

    from robot_models.sheet.arap import _SparseMap

    mat = sp.random(40, 30, density=0.2, random_state=1, format="csr")
    x = np.random.default_rng(1).standard_normal(30)
    direct = _SparseMap(mat)
    fallback = _SparseMap(mat)
    fallback._direct = False
    base = np.arange(40.0)
    np.testing.assert_allclose(direct.add_to(x, base.copy()), base + mat @ x, rtol=1e-13)
    np.testing.assert_allclose(fallback.add_to(x, base.copy()), base + mat @ x, rtol=1e-13)


def test_non_flat_rest_mesh_uses_the_svd():
    from robot_models.sheet.mesh import SheetMesh

    flat = rectangle_mesh(0.4, 0.4, 6, 6)
    nodes = flat.nodes.copy()
    nodes[2] = 0.05 * np.sin(3 * nodes[0]) * np.cos(2 * nodes[1])  # a curved rest sheet
    m = SheetMesh(nodes, flat.triangles, flat.edges, flat.contour, flat.corners, flat.grid_shape)
    polar = ArapSheet(m, 4, weights="uniform")
    ref = ArapSheet(m, 4, weights="uniform", rotation="svd")
    assert not polar._planar
    for p in _moving_path(polar.rest_grasp_xy, 30):
        np.testing.assert_allclose(polar.update(p, 0.033), ref.update(p, 0.033), atol=1e-12)


def test_update_returns_a_fresh_array_and_does_not_keep_the_input():
    m = rectangle_mesh(0.45, 0.56, 6, 7)
    a = ArapSheet(m, 4)
    p = a.rest_grasp_xy * 0.95
    x1 = a.update(p, 0.033)
    x1[:] = 7.0  # the caller's copy
    p[:] = 0.0  # the caller's input
    x2 = a.update(a.rest_grasp_xy * 0.95, 0.033)
    assert np.max(np.abs(x2)) < 1.0
    np.testing.assert_allclose(a.nodes, x2, atol=0)
    b = ArapSheet(m, 4)
    b.update(b.rest_grasp_xy * 0.95, 0.033)
    np.testing.assert_allclose(b.update(b.rest_grasp_xy * 0.95, 0.033), x2, atol=1e-15)


def test_sparse_lu_fallback_gives_the_same_frames(monkeypatch):
    m = rectangle_mesh(0.45, 0.56, 9, 12)
    banded = ArapSheet(m, 6, sag=0.05)
    monkeypatch.setattr(ArapSheet, "_BAND_FILL", 0.0)  # never banded: scipy splu
    lu = ArapSheet(m, 6, sag=0.05)
    assert banded._band is not None and banded._lu is None
    assert lu._band is None and lu._lu is not None
    for p in _moving_path(banded.rest_grasp_xy, 40):
        np.testing.assert_allclose(banded.update(p, 0.033), lu.update(p, 0.033), atol=1e-12)


def test_gram_and_cross_forms_of_the_closed_form_across_conditioning():
    # the local step's two closed forms (s² = det G from the Gram entries for well-conditioned
    # cells, s = |a₀ × a₁| for the others) against the SVD, σ₂/σ₁ from 1 down to 1e-7
    from robot_models.sheet.arap import _planar_rotations, _planar_rotations_cross

    rng = np.random.default_rng(7)
    ratios = np.repeat(10.0 ** -np.r_[0.0, np.arange(0.25, 8, 0.5)], 8)  # none at 1e-6 itself
    q3 = np.linalg.qr(rng.standard_normal((len(ratios), 3, 3)))[0]
    q2 = np.linalg.qr(rng.standard_normal((len(ratios), 2, 2)))[0]
    sig = np.zeros((len(ratios), 3, 2))
    sig[:, 0, 0] = rng.uniform(0.1, 10.0, len(ratios))
    sig[:, 1, 1] = sig[:, 0, 0] * ratios
    b = q3 @ sig @ q2  # B = [a₀ a₁] (3 × 2) with the chosen singular values
    s = np.zeros((len(ratios), 3, 3))
    s[:, :2, :] = np.swapaxes(b, 1, 2)  # S_k = Aᵀ, third row zero
    want = best_rotations(s, method="svd")[:, :, :2]  # (K, 3, 2)
    a = np.ascontiguousarray(np.transpose(b, (2, 1, 0)))  # (2, 3, K)
    for fn in (_planar_rotations, _planar_rotations_cross):
        with np.errstate(all="raise"):
            r, bad = fn(a)
        assert np.array_equal(bad, ratios < 1e-6)  # the SVD takes exactly the folds
        got = np.transpose(r, (2, 1, 0))
        ok = ~bad
        # error ~ eps σ₁/σ₂ for both (the Gram form hands σ₂/σ₁ < 1e-2 to the cross form)
        err = np.abs(got[ok] - want[ok]).max(axis=(1, 2))
        assert np.all(err <= 1e-14 / ratios[ok] + 1e-13), (fn.__name__, err.max())


@pytest.mark.parametrize("sag_value", [1e-3, 0.05])
def test_default_frames_equal_the_svd_frames_under_random_deformations(sag_value):
    # random (non-smooth) robot moves: up to 3 cm per step in any direction, plus rigid turns
    m = rectangle_mesh(0.6, 0.75, 14, 16)
    polar = ArapSheet(m, 6, sag=sag_value)
    ref = ArapSheet(m, 6, sag=sag_value, rotation="svd")
    rng = np.random.default_rng(11)
    p = polar.rest_grasp_xy.copy()
    for _ in range(80):
        p = _rot(rng.uniform(-0.1, 0.1)) @ p + rng.uniform(-0.03, 0.03, p.shape)
        np.testing.assert_allclose(polar.update(p, 0.033), ref.update(p, 0.033), atol=1e-9)


def _grid_and_band(monkeypatch, m, n_robots, **options):
    monkeypatch.setattr(ArapSheet, "_GRID_MIN_NODES", 0)
    grid = ArapSheet(m, n_robots, **options)
    monkeypatch.setattr(ArapSheet, "_GRID_MIN_NODES", 10**9)
    band = ArapSheet(m, n_robots, **options)
    assert grid._grid is not None and grid._band is None and grid._lu is None
    assert band._grid is None and band._band is not None
    return grid, band


def test_grid_solver_solves_the_constrained_laplacian_system(monkeypatch):
    # the spectral solve with handles against scipy's sparse direct solve of L_ff
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    m = rectangle_mesh(0.45, 0.6, 7, 11)
    grid, _ = _grid_and_band(monkeypatch, m, 5)
    w = arap_weights(m)
    i, j = m.edges.T
    lap = sp.coo_matrix((np.r_[-w, -w], (np.r_[i, j], np.r_[j, i])), shape=(m.n_nodes,) * 2)
    lap = (lap - sp.diags(np.asarray(lap.sum(axis=1)).ravel())).tocsc()
    g = grid.grasp_nodes
    f = np.setdiff1d(np.arange(m.n_nodes), g)
    rng = np.random.default_rng(5)
    b = rng.standard_normal((3, m.n_nodes))
    xg = rng.standard_normal((3, len(g)))
    x = grid._grid.solve(b.copy(), xg)
    want = spsolve(lap[f][:, f].tocsc(), (b[:, f] - (lap[f][:, g] @ xg.T).T).T).T
    np.testing.assert_allclose(x[:, f], want, rtol=1e-11, atol=1e-11)
    np.testing.assert_allclose(x[:, g], xg, atol=1e-12)
    b[:, g] += 100.0  # the handles' rows of b do not matter
    np.testing.assert_allclose(grid._grid.solve(b, xg)[:, f], want, rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("n_robots", [4, 7])
def test_grid_solver_gives_the_band_frames(monkeypatch, n_robots):
    m = rectangle_mesh(0.45, 0.56, 9, 12)
    grid, band = _grid_and_band(monkeypatch, m, n_robots, sag=0.05)
    for p in _moving_path(band.rest_grasp_xy, 60):
        np.testing.assert_allclose(grid.update(p, 0.033), band.update(p, 0.033), atol=1e-12)
    assert grid.iterations_used == band.iterations_used
    np.testing.assert_allclose(grid.nodes, band.nodes, atol=1e-12)
    grid.reset(band.rest_grasp_xy)
    band.reset(band.rest_grasp_xy)
    p = band.rest_grasp_xy * 0.9
    np.testing.assert_allclose(grid.settle(p), band.settle(p), atol=1e-10)


def test_grid_solver_only_for_separable_laplacians(monkeypatch):
    monkeypatch.setattr(ArapSheet, "_GRID_MIN_NODES", 0)
    m = rectangle_mesh(0.45, 0.56, 9, 12)
    assert ArapSheet(m, 6)._grid is not None  # cotangent: the 5-point separable stencil
    assert ArapSheet(m, 6, weights="uniform")._grid is None  # the diagonals have weight 1
    poly = polygon_mesh([[0, 1, 1, 0], [0, 0, 1, 1]], 0.2)
    assert ArapSheet(poly, 4)._grid is None  # not a grid
    # the default threshold: 40 × 40 uses it, 20 × 20 keeps the band
    monkeypatch.undo()
    assert ArapSheet(rectangle_mesh(0.6, 0.75, 40, 40), 6)._grid is not None
    assert ArapSheet(rectangle_mesh(0.6, 0.75, 20, 20), 6)._grid is None


@pytest.mark.parametrize("model", ["arap", "mass_spring"])
def test_update_input_forms_give_the_same_frames(model):
    # the float64-array fast path of the input check and the full validation agree
    from robot_models.sheet import MassSpringSheet

    m = rectangle_mesh(0.45, 0.56, 6, 7)
    cls = ArapSheet if model == "arap" else MassSpringSheet
    p = np.round(cls(m, 4).rest_grasp_xy * 0.9 * 1024) / 1024  # exact in float32 too
    forms = [p, p.tolist(), p.astype(np.float32), np.asfortranarray(p)]
    dts = [0.02, np.float64(0.02), 0.02, 0.02]
    frames = []
    for q, dt in zip(forms, dts):
        s = cls(m, 4)
        frames.append([s.update(q, dt), s.update(q, dt)])
    for f in frames[1:]:
        np.testing.assert_array_equal(f, frames[0])
    s = cls(m, 4)
    with pytest.raises(NonFiniteError, match="dt must be finite, got nan"):
        s.update(p, float("nan"))
    with pytest.raises(NonFiniteError, match="dt must be finite, got inf"):
        s.update(p, float("inf"))
    bad = p.copy()
    bad[1, 2] = np.nan
    with pytest.raises(NonFiniteError, match=r"grasp_xy must be finite, got nan at index \(1, 2\)"):
        s.update(bad, 0.02)
    with pytest.raises(ShapeError, match=r"grasp_xy must have shape \(2, 4\)"):
        s.update(np.zeros((2, 5)), 0.02)
