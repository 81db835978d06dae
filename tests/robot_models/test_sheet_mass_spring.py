"""MassSpringSheet: springs, forces, equilibrium, rigid motions, damping, stability, bad input."""

import inspect
import warnings

import numpy as np
import pytest

from formation.errors import (
    HarnessWarning,
    NonFiniteError,
    RangeError,
    ShapeError,
    UnknownOptionError,
)
from robot_models.sheet import (
    MAX_STIFFNESS,
    MassSpringSheet,
    max_stretch_ratio,
    polygon_mesh,
    rectangle_mesh,
    sag,
    sheet_springs,
)


def _rot(th):
    return np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])


def test_spring_families_on_a_grid():
    m = rectangle_mesh(0.4, 0.4, 3, 3)  # spacing 0.2
    pairs, kind = sheet_springs(m)
    counts = np.bincount(kind, minlength=3)
    assert counts.tolist() == [12, 8, 6]  # structural, shear (2 per cell), bend
    length = np.linalg.norm(m.nodes[:, pairs[:, 1]] - m.nodes[:, pairs[:, 0]], axis=0)
    for code, want in enumerate([0.2, 0.2 * np.sqrt(2), 0.4]):
        np.testing.assert_allclose(length[kind == code], want, rtol=1e-12)


def test_damper_force_known_answer():
    # unit square, 4 nodes; node 1 moves along +x at 1 m/s, gravity off
    m = rectangle_mesh(1.0, 1.0, 2, 2)
    s = MassSpringSheet(m, 2, gravity=0.0, damping=0.5)
    x = s.rest_nodes.T.copy()
    v = np.zeros_like(x)
    v[1, 0] = 1.0
    f = s._forces(x, v)
    c = 0.5
    # spring 0-1 along x: relative speed 1 -> node 0 pulled +x by c; node 1 gets -c.
    # shear 1-2 along (-1, 1)/sqrt2: (v2 - v1).e = 1/sqrt2 -> node 1 gets c/2 (-1, 1).
    expected = np.array([[c, 0, 0], [-1.5 * c, 0.5 * c, 0], [0.5 * c, -0.5 * c, 0], [0, 0, 0]])
    np.testing.assert_allclose(f, expected, atol=1e-14)


def test_zero_length_spring_pushes_apart_along_its_rest_direction():
    # unit square; node 1 put exactly on node 0: spring 0-1 has length 0 and no direction
    m = rectangle_mesh(1.0, 1.0, 2, 2)
    k, c = 40.0, 0.5
    s = MassSpringSheet(m, 2, gravity=0.0, damping=c, stiffness=k)
    x = s.rest_nodes.T.copy()
    x[1] = x[0]
    v = np.zeros_like(x)
    v[1] = [0.3, 0.2, 0.1]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no 0/0 RuntimeWarning
        f = s._forces(x, v)
    assert np.all(np.isfinite(f))
    # node 0: springs 0-2 and 0-3 are at rest length and their dampers see no relative speed
    # along them; spring 0-1 takes its rest direction e0 = (1, 0, 0): [k (0 - 1) + c 0.3] e0
    np.testing.assert_allclose(f[0], [-k + c * 0.3, 0.0, 0.0], atol=1e-12)
    assert np.allclose(f.sum(axis=0), 0.0, atol=1e-12)  # internal forces only
    # the rule is the one-sided limit l -> 0 along e0
    x_eps = x.copy()
    x_eps[1, 0] += 1e-9
    np.testing.assert_allclose(s._forces(x_eps, v), f, atol=1e-6)


def test_grasp_point_dragged_onto_a_free_node_stays_finite():
    m = rectangle_mesh(0.5, 0.5, 3, 3)  # corners grasped, node 4 (the centre) free
    s = MassSpringSheet(m, 4, gravity=0.0)  # implicit, one step: forces at the coincidence
    p = s.rest_grasp_xy
    s.update(p, 0.01)
    q = p.copy()
    q[:, 0] = s.nodes[:2, 4]  # robot 0 ends the step exactly on the free centre node
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(300):
            x = s.update(q, 0.01)
    assert np.all(np.isfinite(x))
    # the compressed diagonal pushed the centre node off the grasp point, and it came to rest
    assert np.linalg.norm(x[:, 4] - x[:, s.grasp_nodes[0]]) > 0.02
    assert np.max(np.abs(s.velocities)) < 1e-6


def test_elastic_forces_are_minus_the_energy_gradient():
    m = rectangle_mesh(0.3, 0.3, 4, 4)
    s = MassSpringSheet(m, 4, gravity=0.0, damping=0.0, stiffness=30.0, bend_stiffness=7.0)
    rng = np.random.default_rng(1)
    x = s.rest_nodes.T + 0.02 * rng.standard_normal((m.n_nodes, 3))
    f = s._forces(x, np.zeros_like(x))

    def elastic(xx):
        s._x = xx
        return s.energy()["elastic"]

    h = 1e-6
    grad = np.zeros_like(x)
    for k in range(m.n_nodes):
        for d in range(3):
            xp, xm = x.copy(), x.copy()
            xp[k, d] += h
            xm[k, d] -= h
            grad[k, d] = (elastic(xp) - elastic(xm)) / (2 * h)
    np.testing.assert_allclose(f, -grad, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["implicit", "symplectic"])
def test_rest_is_an_equilibrium_without_gravity(integrator):
    m = rectangle_mesh(0.5, 0.5, 8, 8)
    s = MassSpringSheet(m, 6, gravity=0.0, integrator=integrator)
    p = s.rest_grasp_xy
    for _ in range(1000):
        x = s.update(p, 0.01)
    np.testing.assert_allclose(x, s.rest_nodes, atol=1e-12)
    assert np.max(np.abs(s.velocities)) < 1e-12


@pytest.mark.parametrize("n_robots", [5, 6])
def test_rest_grasp_points_are_centred_and_on_the_grasp_nodes(n_robots):
    m = rectangle_mesh(0.6, 0.75, 13, 16)
    s = MassSpringSheet(m, n_robots, grasp_height=0.1)
    np.testing.assert_allclose(s.rest_grasp_xy.mean(axis=1), 0.0, atol=1e-15)
    shift = s.rest_nodes[:2] - m.nodes[:2]  # one rigid shift of the whole mesh
    np.testing.assert_allclose(shift, np.broadcast_to(shift[:, :1], shift.shape), atol=1e-15)
    if n_robots == 5:
        assert np.linalg.norm(shift[:, 0]) > 1e-3  # the 5-point layout is not centred itself
    np.testing.assert_array_equal(s.rest_grasp_xy, s.rest_nodes[:2, s.grasp_nodes])
    np.testing.assert_array_equal(s.rest_nodes[2], 0.1)
    assert s.rest_nodes.shape == (3, m.n_nodes)
    assert s.mesh is m


def test_rigid_motion_settles_to_the_moved_rest_state():
    m = rectangle_mesh(0.5, 0.5, 8, 8)
    s = MassSpringSheet(m, 6, gravity=0.0)
    p = s.rest_grasp_xy
    s.update(p, 0.01)
    th, t = 0.7, np.array([[0.3], [-0.2]])
    for k in range(1, 101):  # 1 s of motion
        s.update(_rot(th * k / 100) @ p + t * k / 100, 0.01)
    moved = s.rest_nodes.copy()
    moved[:2] = _rot(th) @ moved[:2] + t
    for _ in range(500):
        x = s.update(_rot(th) @ p + t, 0.01)
    np.testing.assert_allclose(x, moved, atol=1e-9)


def test_first_update_places_the_sheet_rigidly_at_the_robots():
    m = rectangle_mesh(0.5, 0.5, 6, 6)
    s = MassSpringSheet(m, 4, gravity=0.0)
    th, t = -1.1, np.array([[1.0], [0.5]])
    x = s.update(_rot(th) @ s.rest_grasp_xy + t, 0.01)
    moved = s.rest_nodes.copy()
    moved[:2] = _rot(th) @ moved[:2] + t
    np.testing.assert_allclose(x, moved, atol=1e-12)


@pytest.mark.slow
def test_gravity_equilibrium_robots_carry_the_weight():
    m = rectangle_mesh(0.5, 0.5, 8, 8)
    s = MassSpringSheet(m, 6, mass=0.025)
    p = s.rest_grasp_xy
    x = s.settle(p, 0.01, speed_tol=1e-9, max_time=60.0)
    assert np.max(np.abs(s.velocities)) <= 1e-9
    total = s.grasp_forces.sum(axis=1)
    np.testing.assert_allclose(total, [0.0, 0.0, -m.n_nodes * 0.025 * 9.81], atol=1e-6)
    assert x[2].min() < -1e-3  # the interior hangs below the grasp points
    np.testing.assert_array_equal(x[2, s.grasp_nodes], 0.0)


@pytest.mark.slow
def test_implicit_and_symplectic_reach_the_same_equilibrium():
    m = rectangle_mesh(0.5, 0.5, 6, 6)
    a = MassSpringSheet(m, 4, stiffness=80.0)
    b = MassSpringSheet(m, 4, stiffness=80.0, integrator="symplectic")
    p = a.rest_grasp_xy * 0.9
    for _ in range(2000):
        xa = a.update(p, 0.01)
        xb = b.update(p, 0.01)
    assert np.max(np.abs(xa[2])) > 1e-2
    np.testing.assert_allclose(xa, xb, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("stiffness", [50.0, MAX_STIFFNESS])
@pytest.mark.parametrize("integrator", ["implicit", "symplectic"])
def test_energy_does_not_increase_without_input(stiffness, integrator):
    m = rectangle_mesh(0.5, 0.5, 7, 7)
    s = MassSpringSheet(m, 6, stiffness=stiffness, integrator=integrator)
    p = s.rest_grasp_xy
    s.update(p, 0.033)
    for k in range(20):  # deform the sheet, then hold the grasp points still
        s.update(p * (1 - 0.01 * k) + 0.005 * k, 0.033)
    held = p * 0.81 + 0.095
    s.update(held, 0.033)  # the last step still moves the grasp points; from here on none do
    energy = []
    for _ in range(300):
        s.update(held, 0.033)
        energy.append(s.energy()["total"])
    energy = np.array(energy)
    # the implicit step dissipates at every step; semi-implicit Euler conserves a shadow energy
    # that differs from the true one by O(h), so the true energy may tick up by a hair
    tol = 1e-9 if integrator == "implicit" else 1e-6
    assert np.all(np.diff(energy) <= tol * max(1.0, abs(energy[0])))
    assert energy[-1] < energy[0] - 1e-3 * abs(energy[0])


def test_stable_at_the_stiffest_setting_with_robotarium_step():
    m = rectangle_mesh(0.6, 0.75, 10, 12)
    s = MassSpringSheet(m, 6, stiffness=MAX_STIFFNESS)
    rng = np.random.default_rng(3)
    p = s.rest_grasp_xy
    for _ in range(300):  # random robot motion, up to 0.2 m/s
        p = p + 0.033 * 0.2 * rng.uniform(-1, 1, p.shape)
        x = s.update(p, 0.033)
        assert np.all(np.isfinite(x))
        assert np.max(np.abs(x[2])) < 0.75  # never farther below the robots than the sheet size
    s.update(p, 0.033)
    start = s.energy()
    for _ in range(300):
        x = s.update(p, 0.033)
    end = s.energy()
    assert np.all(np.isfinite(x))
    # decaying, not oscillating or growing (the constant-matrix implicit step overdamps the
    # modes softer than k, so at k = 1e4 N/m the last millimetres creep out slowly)
    assert end["total"] < start["total"]
    assert end["kinetic"] < 1e-2 * max(start["kinetic"], 1e-12)
    assert np.max(np.abs(s.velocities)) < 1e-2


@pytest.mark.slow
def test_stretch_grows_when_pulled_apart_and_sag_when_brought_together():
    m = rectangle_mesh(0.5, 0.5, 7, 7)
    stretch, sags = [], []
    for scale in [1.0, 1.05, 1.1, 1.15]:
        s = MassSpringSheet(m, 6, stiffness=100.0)
        p = s.rest_grasp_xy
        s.update(p, 0.01)
        for k in range(1, 51):
            s.update(p * (1 + (scale - 1) * k / 50), 0.01)
        for _ in range(400):
            x = s.update(p * scale, 0.01)
        stretch.append(max_stretch_ratio(m, x))
    for scale in [1.0, 0.95, 0.9, 0.8]:
        s = MassSpringSheet(m, 6, stiffness=100.0)
        p = s.rest_grasp_xy
        s.update(p, 0.01)
        for k in range(1, 51):
            s.update(p * (1 + (scale - 1) * k / 50), 0.01)
        for _ in range(400):
            x = s.update(p * scale, 0.01)
        sags.append(sag(m, x, reference_z=0.0)[0])
    assert np.all(np.diff(stretch) > 0), stretch
    assert np.all(np.diff(sags) > 0), sags


def test_stable_substep_bound_is_what_symplectic_uses():
    m = rectangle_mesh(0.5, 0.5, 6, 6)
    s = MassSpringSheet(m, 4, stiffness=1000.0, integrator="symplectic")
    h = s.stable_substep()
    # Gershgorin: node with most springs; interior node of a 6x6 grid has 4+4+4 springs
    k_max = 12 * 1000.0
    w2 = 2 * k_max / 0.025
    g = 0.5 * 2 * 12 / 0.025
    assert h**2 * w2 + 2 * h * g == pytest.approx(4 * 0.8, rel=1e-12)


def test_every_option_is_documented():
    doc = MassSpringSheet.__doc__
    for name in inspect.signature(MassSpringSheet._setup).parameters:
        if name in ("self", "mesh", "n_robots"):
            continue
        assert name in doc, name


@pytest.mark.parametrize(
    "options, err, match",
    [
        ({"stiffness": 0.0}, RangeError, "stiffness must be > 0.0, got 0.0"),
        ({"stiffness": -5.0}, RangeError, "stiffness must be > 0.0"),
        ({"stiffness": 2 * MAX_STIFFNESS}, RangeError, "stiffness must be <= 10000.0"),
        ({"shear_stiffness": 0}, RangeError, "shear_stiffness must be > 0.0"),
        ({"mass": 0.0}, RangeError, "mass must be > 0.0, got 0.0"),
        ({"mass": -1.0}, RangeError, "mass must be > 0.0"),
        ({"damping": -0.1}, RangeError, "damping must be >= 0.0"),
        ({"stiffness": float("nan")}, NonFiniteError, "stiffness must be finite"),
        ({"integrator": "euler"}, RangeError, "integrator must be one of 'implicit'"),
        ({"stifness": 10.0}, UnknownOptionError, "did you mean 'stiffness'"),
        ({"substeps": 0}, RangeError, "substeps must be an integer in"),
        ({"grasp": [0, 1, 2]}, ShapeError, "grasp must be a layout name or 4 integer"),
        ({"grasp": [0, 1, 2, 12]}, RangeError, "grasp nodes must lie on the contour, got node 12"),
        ({"grasp": [0, 1, 1, 3]}, RangeError, "grasp nodes must be distinct"),
        ({"grasp": "cornres"}, RangeError, "did you mean 'corners'"),
    ],
)
def test_bad_options(options, err, match):
    m = rectangle_mesh(0.5, 0.5, 5, 5)
    with pytest.raises(err, match=match):
        MassSpringSheet(m, 4, **options)


def test_bad_update_input():
    m = rectangle_mesh(0.5, 0.5, 5, 5)
    s = MassSpringSheet(m, 4)
    p = s.rest_grasp_xy
    with pytest.raises(ShapeError, match=r"grasp_xy must have shape \(2, 4\).*got shape \(2, 6\)"):
        s.update(np.zeros((2, 6)), 0.01)
    with pytest.raises(ShapeError, match=r"grasp_xy must have shape \(2, any\), got shape \(4,"):
        s.update(np.zeros((4, 2)), 0.01)
    bad = p.copy()
    bad[1, 2] = np.nan
    with pytest.raises(NonFiniteError, match=r"grasp_xy must be finite, got nan at index \(1, 2\)"):
        s.update(bad, 0.01)
    with pytest.raises(RangeError, match="dt must be > 0.0, got 0.0"):
        s.update(p, 0.0)
    with pytest.raises(ShapeError, match="mesh must be a SheetMesh"):
        MassSpringSheet(np.zeros((3, 4)), 4)
    with pytest.raises(RangeError, match=r"n_robots must be an integer in \[2, 16\], got 17"):
        MassSpringSheet(m, 17)


@pytest.mark.slow
def test_settle_reaches_rest_or_warns():
    m = rectangle_mesh(0.5, 0.5, 6, 6)
    s = MassSpringSheet(m, 4)
    x = s.settle(s.rest_grasp_xy, 0.01, speed_tol=1e-7)
    assert np.max(np.abs(s.velocities)) <= 1e-7
    assert x[2].min() < -1e-3
    fresh = MassSpringSheet(m, 4)
    with pytest.warns(HarnessWarning, match="still moving .* after max_time=0.05 s"):
        fresh.settle(fresh.rest_grasp_xy, 0.01, max_time=0.05)
    with pytest.raises(RangeError, match="speed_tol must be > 0.0"):
        fresh.settle(fresh.rest_grasp_xy, 0.01, speed_tol=0.0)


def test_polygon_sheet_springs_and_rest_equilibrium():

    m = polygon_mesh([[0.0, 1.0, 1.0, 0.5, 0.5, 0.0], [0.0, 0.0, 0.5, 0.5, 1.0, 1.0]], 0.1)
    _, kind = sheet_springs(m)
    # structural = triangle edges; one bend spring per interior edge: (3T - boundary) / 2
    n_interior = (3 * len(m.triangles) - len(m.contour)) // 2
    assert np.bincount(kind, minlength=3).tolist() == [len(m.edges), 0, n_interior]
    s = MassSpringSheet(m, 6, gravity=0.0)
    for _ in range(200):
        x = s.update(s.rest_grasp_xy, 0.01)
    np.testing.assert_allclose(x, s.rest_nodes, atol=1e-12)


def _step_jacobian(s, p, dt):
    """Finite-difference Jacobian of one update on the free nodes' state (x, v), grasp held."""
    free = np.setdiff1d(np.arange(s.mesh.n_nodes), s.grasp_nodes)
    x0, v0 = s._x.copy(), s._v.copy()

    def step(z):
        s._x, s._v = x0.copy(), v0.copy()
        s._x[free] += z[: 3 * len(free)].reshape(-1, 3)
        s._v[free] += z[3 * len(free) :].reshape(-1, 3)
        s.update(p, dt)
        return np.concatenate([s._x[free].ravel(), s._v[free].ravel()])

    n = 6 * len(free)
    base = step(np.zeros(n))
    eps = 1e-7
    jac = np.empty((n, n))
    for k in range(n):
        dz = np.zeros(n)
        dz[k] = eps
        jac[:, k] = (step(dz) - base) / eps
    s._x, s._v = x0, v0
    return jac


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["implicit", "symplectic"])
@pytest.mark.parametrize("pull", [1.0, 1.1])
def test_linear_stability_at_the_stiffest_setting(integrator, pull):
    # spectral radius of the one-step map about an equilibrium (at rest, and pre-stretched)
    m = rectangle_mesh(0.3, 0.3, 4, 4)
    s = MassSpringSheet(m, 4, stiffness=MAX_STIFFNESS, gravity=0.0, integrator=integrator)
    p = s.rest_grasp_xy * pull
    s.update(s.rest_grasp_xy, 0.033)
    for k in range(1, 21):
        s.update(s.rest_grasp_xy * (1 + (pull - 1) * k / 20), 0.033)
    s.settle(p, 0.033, speed_tol=1e-10)
    radius = np.max(np.abs(np.linalg.eigvals(_step_jacobian(s, p, 0.033))))
    assert radius <= 1.0 + 1e-6


def _reference_implicit_step(s, p, dt):
    """One linearly implicit Euler step of the docstring, solved on the free nodes by spsolve."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    m = s.mesh.n_nodes
    g = s.grasp_nodes
    fr = np.setdiff1d(np.arange(m), g)
    x, v = s._x.copy(), s._v.copy()
    x[g, :2] = p.T
    x[g, 2] = 0.0
    v[g, :2] = ((p - s._last_grasp) / dt).T
    v[g, 2] = 0.0
    pairs = s._pairs
    inc = sp.csr_matrix(
        (np.tile([-1.0, 1.0], len(pairs)), (np.repeat(np.arange(len(pairs)), 2), pairs.ravel())),
        shape=(len(pairs), m),
    )
    lap_k = (inc.T @ sp.diags(s._k) @ inc).tocsc()[fr][:, fr]
    lap_1 = (inc.T @ inc).tocsc()[fr][:, fr]
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    ell = np.linalg.norm(d, axis=1)
    e = d / ell[:, None]
    mag = s._k * (ell - s._l0) + s.damping * np.sum((v[pairs[:, 1]] - v[pairs[:, 0]]) * e, 1)
    f = np.zeros((m, 3))
    np.add.at(f, pairs[:, 0], mag[:, None] * e)
    np.add.at(f, pairs[:, 1], -mag[:, None] * e)
    f[:, 2] -= s.mass * s.gravity
    a = sp.identity(len(fr)) * s.mass + dt * s.damping * lap_1 + dt * dt * lap_k
    dv = spsolve(a.tocsc(), dt * (f[fr] - dt * (lap_k @ v[fr])))
    v[fr] += dv
    x[fr] += dt * v[fr]
    return x, v


@pytest.mark.parametrize(
    "mesh",
    [
        rectangle_mesh(0.6, 0.5, 9, 7),  # banded in node order
        polygon_mesh([[0.0, 1.0, 1.0, 0.5, 0.5, 0.0], [0.0, 0.0, 0.5, 0.5, 1.0, 1.0]], 0.15),
    ],
)
def test_implicit_step_matches_a_direct_solve_of_the_documented_system(mesh):
    s = MassSpringSheet(mesh, 5, stiffness=300.0)
    rng = np.random.default_rng(2)
    p = s.rest_grasp_xy
    s.update(p, 0.01)
    for _ in range(15):
        p = p + rng.uniform(-0.01, 0.01, p.shape)
        want_x, want_v = _reference_implicit_step(s, p, 0.01)
        got = s.update(p, 0.01)
        np.testing.assert_allclose(got, want_x.T, rtol=0, atol=1e-12)
        np.testing.assert_allclose(s.velocities, want_v.T, rtol=0, atol=1e-10)
        np.testing.assert_array_equal(got[:2, s.grasp_nodes], p)  # the grasp nodes exactly
    band, order, lu = s._factors[0.01]
    assert band is not None and lu is None
    assert (order is None) == (mesh.grid_shape is not None)


def test_sparse_lu_fallback_gives_the_band_trajectory(monkeypatch):
    m = rectangle_mesh(0.6, 0.5, 9, 7)
    band = MassSpringSheet(m, 6)
    p = band.rest_grasp_xy
    band.update(p, 0.01)  # factorized now (the factor is made at the first step of a dt)
    monkeypatch.setattr(MassSpringSheet, "_BAND_FILL", 0.0)
    lu = MassSpringSheet(m, 6)
    lu.update(p, 0.01)
    rng = np.random.default_rng(4)
    for _ in range(100):
        p = p + rng.uniform(-0.005, 0.005, p.shape)
        np.testing.assert_allclose(band.update(p, 0.01), lu.update(p, 0.01), atol=1e-12)
    assert band._factors[0.01][0] is not None and lu._factors[0.01][2] is not None
