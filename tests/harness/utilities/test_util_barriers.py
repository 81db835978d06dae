"""harness.utilities.barrier_certificates against an independent QP and the reference rps.

The reference QP is rebuilt here with plain loops from the formulas of robotarium-api.md §2.2 and
solved exactly with quadprog (through qpsolvers).  rps solves the same QP with cvxopt at
reltol = feastol = 1e-2, so it only agrees to that tolerance: with f(u) = ‖u − û‖² and optimum
u*, P = 2I gives ‖u − u*‖² ≤ f(u) − f(u*) for every feasible u, and cvxopt's relative gap bounds
f(u_rps) − f(u*) ≤ 1e-2·|f(u*) − ‖û‖²|.  Those two inequalities are what "agree to rps's
tolerance" means below; "never less safe" means our solution violates no constraint (1e-7)
while rps's may.
"""

import numpy as np
import pytest
import qpsolvers
from hypothesis import given, settings
from hypothesis import strategies as st

from formation.errors import InfeasibleSafetyQP, ShapeError, SolverError
from harness.utilities import barrier_certificates as hb

rb = pytest.importorskip("rps.utilities.barrier_certificates")

ARENA = np.array([-1.6, 1.6, -1.0, 1.0])
#: The certificates' QP solved exactly (quadprog, a dual active-set method) wherever a test
#: claims "the exact QP" or rps's tolerance: piqp, the default, stops at its interior-point
#: tolerances, which bound the duality measure of the problem it scales, not the distance to
#: the optimum (on a differential-drive QP of objective curvature 2.4e-4 it ended 2.3e-5 rad/s
#: inside an active wheel bound, 1.5e-8 above the optimal objective: the complementarity
#: z·s = 6.7e-4 · 2.3e-5 of that bound, while piqp reported a gap of 1.5e-9).  The default
#: solver is held to its accuracy on fixed cases in
#: test_default_solver_is_within_its_accuracy_of_the_exact_solver.
EXACT = {"solver": "quadprog"}


# -- independent reference ----------------------------------------------------------------------
def reference_rows(x, gamma, ds, boundary=None, unsafe_gain=None):
    """G, h of the SI certificate, one row at a time."""
    n = x.shape[1]
    G, h = [], []
    for i in range(n):
        for j in range(i + 1, n):
            e = x[:, i] - x[:, j]
            hij = e @ e - ds**2
            row = np.zeros(2 * n)
            row[2 * i : 2 * i + 2] = -2 * e
            row[2 * j : 2 * j + 2] = 2 * e
            G.append(row)
            g = gamma if (unsafe_gain is None or hij >= 0) else unsafe_gain
            h.append(g * hij**3)
    if boundary is not None:
        xmin, xmax, ymin, ymax = boundary
        for k in range(n):
            for axis, sign, room in (
                (1, 1, ymax - ds / 2 - x[1, k]),
                (1, -1, x[1, k] - ymin - ds / 2),
                (0, 1, xmax - ds / 2 - x[0, k]),
                (0, -1, x[0, k] - xmin - ds / 2),
            ):
                row = np.zeros(2 * n)
                row[2 * k + axis] = sign
                G.append(row)
                h.append(0.4 * gamma * room**3)
    return np.array(G).reshape(-1, 2 * n), np.array(h)


def clip_columns(u, limit):
    norms = np.linalg.norm(u, axis=0)
    return u * np.where(norms > limit, limit / np.maximum(norms, 1e-300), 1.0)


def exact_qp(nominal, G, h, extra_G=None, extra_h=None):
    n = nominal.shape[1]
    if extra_G is not None:
        G, h = np.vstack((G, extra_G)), np.concatenate((h, extra_h))
    q = -2 * nominal.T.reshape(-1)
    sol = qpsolvers.solve_qp(2 * np.eye(2 * n), q, G, h, solver="quadprog")
    assert sol is not None
    return sol.reshape(n, 2).T


def flat(u):
    return u.T.reshape(-1)


def objective(u, nominal):
    return float(((u - nominal) ** 2).sum())


def check_exact(ours, exact, nominal, G, h):
    """Ours (solved by :data:`EXACT`) is the optimum: both sides are exact active-set solutions
    of independently built QPs, equal up to rounding, far inside ``tol``.

    With P = 2I, ‖u − u*‖² ≤ f(u) − f(u*) ≤ tol, hence the distance bound √tol.
    """
    tol = 1e-8 * max(1.0, objective(exact, nominal))
    gap = objective(ours, nominal) - objective(exact, nominal)
    assert gap <= tol
    np.testing.assert_allclose(ours, exact, rtol=0, atol=np.sqrt(tol) * 1.01)
    assert np.max((G @ flat(ours) - h) / np.maximum(1.0, np.abs(h)), initial=0.0) <= 1e-7


def cvxopt_converges(nominal, G, h, P=None, q=None):
    """Whether cvxopt with rps's settings (passed per call) reaches status 'optimal'."""
    cvxopt = pytest.importorskip("cvxopt")
    n = nominal.size
    sol = cvxopt.solvers.qp(
        cvxopt.matrix(2 * np.eye(n) if P is None else P),
        cvxopt.matrix(-2 * flat(nominal) if q is None else q),
        cvxopt.matrix(G),
        cvxopt.matrix(h),
        options={"show_progress": False, "reltol": 1e-2, "feastol": 1e-2, "maxiters": 50},
    )
    return sol["status"] == "optimal"


@st.composite
def scene(draw, min_n=1, max_n=10, margin=0.1):
    n = draw(st.integers(min_n, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    x = np.vstack(
        (rng.uniform(-1.6 + margin, 1.6 - margin, n), rng.uniform(-1 + margin, 1 - margin, n))
    )
    u = rng.uniform(-0.3, 0.3, (2, n))
    return x, u


def check_against_rps(ours, ref, nominal, G, h):
    """The two inequalities of the module docstring, plus "never less safe"."""
    scale = np.maximum(1.0, np.abs(h))
    ours_violation = np.max((G @ flat(ours) - h) / scale, initial=0.0)
    ref_violation = np.max((G @ flat(ref) - h) / scale, initial=0.0)
    assert ours_violation <= 1e-7
    assert ours_violation <= ref_violation + 1e-7
    if not cvxopt_converges(nominal, G, h):
        return  # rps returned an unconverged iterate: nothing is promised but our safety
    gap = objective(ref, nominal) - objective(ours, nominal)
    allowed = 1e-2 * abs(objective(ours, nominal) - float((nominal**2).sum())) + 1e-7
    # cvxopt's stopping test: ‖Gx + s − h‖ ≤ feastol·max(1, ‖h‖) with slack s ≥ 0
    assert np.max(G @ flat(ref) - h, initial=0.0) <= 1e-2 * max(1.0, np.linalg.norm(h))
    assert gap <= allowed
    if ref_violation <= 1e-12:
        # rps feasible: it cannot beat the optimum, and strong convexity bounds the distance
        assert gap >= -1e-8
        assert float(((ref - ours) ** 2).sum()) <= gap + 2e-8
    # else rps's iterate is infeasible and may even beat the optimum's objective: where it does,
    # ours is the safer of the two (checked above)


# -- SI certificates ------------------------------------------------------------------------------
@given(scene(min_n=2))
def test_si_certificate_is_the_exact_qp_and_agrees_with_rps(data):
    x, u = data
    ours = hb.create_single_integrator_barrier_certificate(**EXACT)(u, x)
    ref = rb.create_single_integrator_barrier_certificate()(u.copy(), x.copy())
    nominal = clip_columns(u, 0.2)
    G, h = reference_rows(x, 100, 0.17)
    check_exact(ours, exact_qp(nominal, G, h), nominal, G, h)
    check_against_rps(ours, ref, nominal, G, h)


@pytest.mark.slow
@given(scene())
def test_si_certificate_with_boundary_is_the_exact_qp_and_agrees_with_rps(data):
    x, u = data
    ours = hb.create_single_integrator_barrier_certificate_with_boundary(**EXACT)(u, x)
    ref = rb.create_single_integrator_barrier_certificate_with_boundary()(u.copy(), x.copy())
    nominal = clip_columns(u, 0.2)
    G, h = reference_rows(x, 100, 0.17, ARENA)
    check_exact(ours, exact_qp(nominal, G, h), nominal, G, h)
    check_against_rps(ours, ref, nominal, G, h)


@settings(max_examples=20)
@given(scene(min_n=2))
def test_si_certificate2_uses_the_unsafe_gain_inside_the_unsafe_set(data):
    x, u = data
    ours = hb.create_single_integrator_barrier_certificate2(**EXACT)(u, x)
    ref = rb.create_single_integrator_barrier_certificate2()(u.copy(), x.copy())
    nominal = clip_columns(u, 0.2)
    G, h = reference_rows(x, 100, 0.17, unsafe_gain=1e6)
    check_exact(ours, exact_qp(nominal, G, h), nominal, G, h)
    check_against_rps(ours, ref, nominal, G, h)


# -- unicycle certificates ------------------------------------------------------------------------
def unicycle_reference(dxu, poses, l, ds, boundary=None, limit=0.2, omega_limit=np.pi):
    """Projection → exact SI QP → inverse mapping, written out from the formulas."""
    c, s = np.cos(poses[2]), np.sin(poses[2])
    p = poses[:2] + l * np.vstack((c, s))
    dxi = np.vstack((c * dxu[0] - l * s * dxu[1], s * dxu[0] + l * c * dxu[1]))
    nominal = clip_columns(dxi, limit)
    G, h = reference_rows(p, 100, ds, boundary)
    u = exact_qp(nominal, G, h)
    v = c * u[0] + s * u[1]
    w = np.clip((-s * u[0] + c * u[1]) / l, -omega_limit, omega_limit)
    return np.vstack((v, w)), nominal, G, h


@st.composite
def uni_scene(draw, min_n=1, max_n=10):
    x, _ = draw(scene(min_n, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = x.shape[1]
    poses = np.vstack((x, rng.uniform(-np.pi, np.pi, n)))
    dxu = np.vstack((rng.uniform(-0.2, 0.2, n), rng.uniform(-3.6, 3.6, n)))
    return poses, dxu


def to_si(dxu, poses, l):
    c, s = np.cos(poses[2]), np.sin(poses[2])
    return np.vstack((c * dxu[0] - l * s * dxu[1], s * dxu[0] + l * c * dxu[1]))


def check_unicycle(ours, ref, expected, nominal, G, h, poses, l):
    # (v, lω) is a rotation of the SI velocity and the ω clip is 1-Lipschitz, so the SI bound of
    # check_exact carries over to the distance in (v, lω).
    d2 = float(((ours[0] - expected[0]) ** 2 + (l * (ours[1] - expected[1])) ** 2).sum())
    assert d2 <= 1e-8
    if np.all(np.abs(ours[1]) < np.pi - 1e-9) and np.all(np.abs(ref[1]) < np.pi - 1e-9):
        # no ω clipped: both SI solutions are recovered exactly from the commands
        check_against_rps(to_si(ours, poses, l), to_si(ref, poses, l), nominal, G, h)


@pytest.mark.slow
@given(uni_scene(min_n=2))
def test_unicycle_certificate_matches_reference_and_rps(data):
    poses, dxu = data
    ours = hb.create_unicycle_barrier_certificate(**EXACT)(dxu, poses)
    ref = rb.create_unicycle_barrier_certificate()(dxu.copy(), poses.copy())
    expected, nominal, G, h = unicycle_reference(dxu, poses, 0.05, 0.17)
    check_unicycle(ours, ref, expected, nominal, G, h, poses, 0.05)


@given(uni_scene())
def test_unicycle_certificate_with_boundary_matches_reference_and_rps(data):
    poses, dxu = data
    ours = hb.create_unicycle_barrier_certificate_with_boundary(**EXACT)(dxu, poses)
    ref = rb.create_unicycle_barrier_certificate_with_boundary()(dxu.copy(), poses.copy())
    expected, nominal, G, h = unicycle_reference(dxu, poses, 0.05, 0.17, ARENA)
    check_unicycle(ours, ref, expected, nominal, G, h, poses, 0.05)


def test_unicycle_certificate_forwards_magnitude_limit():
    poses = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    dxu = np.array([[0.2, 0.0], [0.0, 0.0]])  # robots far apart: only the pre-clip acts
    out = hb.create_unicycle_barrier_certificate(magnitude_limit=0.1)(dxu, poses)
    np.testing.assert_allclose(out, [[0.1, 0.0], [0.0, 0.0]], atol=1e-7)


@settings(max_examples=15)
@given(uni_scene(min_n=2, max_n=6))
def test_unicycle_certificate2_matches_reference_and_rps(data):
    poses, dxu = data
    ours = hb.create_unicycle_barrier_certificate2(**EXACT)(dxu, poses)
    ref = rb.create_unicycle_barrier_certificate2()(dxu.copy(), poses.copy())
    l = 0.05
    c, s = np.cos(poses[2]), np.sin(poses[2])
    p = poses[:2] + l * np.vstack((c, s))
    nominal = clip_columns(to_si(dxu, poses, l), 0.2)
    G, h = reference_rows(p, 500, 0.17, unsafe_gain=1e6)
    u = exact_qp(nominal, G, h)
    expected = np.vstack((c * u[0] + s * u[1], np.clip((-s * u[0] + c * u[1]) / l, -np.pi, np.pi)))
    check_unicycle(ours, ref, expected, nominal, G, h, poses, l)


def test_closed_loop_keeps_projected_points_apart_and_inside():
    # 10 robots driven to random goals; the certificate keeps every pair of projected points at
    # least D_s apart (h ≥ 0 is forward invariant up to the Euler step) and inside the margin.
    n, dt, l, ds = 10, 0.033, 0.05, 0.17
    rng = np.random.default_rng(21)
    grid = np.stack(np.meshgrid(np.linspace(-1.2, 1.2, 5), np.linspace(-0.6, 0.6, 3)), 0)
    cells = grid.reshape(2, -1)[:, rng.permutation(15)]
    poses = np.vstack((cells[:, :n], rng.uniform(-np.pi, np.pi, n)))
    goals = cells[:, rng.permutation(15)[:n]]
    cert = hb.create_unicycle_barrier_certificate_with_boundary()
    start = np.linalg.norm(goals - poses[:2], axis=0).sum()
    worst_gap, worst_wall = np.inf, np.inf
    i, j = np.triu_indices(n, 1)
    for _ in range(300):
        c, s = np.cos(poses[2]), np.sin(poses[2])
        p = poses[:2] + l * np.vstack((c, s))
        u = clip_columns(goals - p, 0.15)
        dxu = np.vstack((c * u[0] + s * u[1], np.clip((-s * u[0] + c * u[1]) / l, -np.pi, np.pi)))
        dxu = cert(dxu, poses)
        poses = poses + dt * np.vstack((dxu[0] * c, dxu[0] * s, dxu[1]))
        p = poses[:2] + l * np.vstack((np.cos(poses[2]), np.sin(poses[2])))
        worst_gap = min(worst_gap, np.min(np.linalg.norm(p[:, i] - p[:, j], axis=0)))
        worst_wall = min(worst_wall, np.min(np.r_[1.6 - np.abs(p[0]), 1.0 - np.abs(p[1])]))
    assert worst_gap >= ds - 5e-3
    assert worst_wall >= ds / 2 - 5e-3
    assert np.linalg.norm(goals - poses[:2], axis=0).sum() < 0.5 * start  # and they moved on


# -- differential-drive certificate ---------------------------------------------------------------
def dd_reference(dxu, poses, boundary, r=0.016, L=0.105, l=0.05, gamma=150, rs=0.17, d=5):
    """The robust wheel-speed QP of robotarium-api.md §2.2, row by row: (H, f, G, h, bound)."""
    n = dxu.shape[1]
    D = np.array([[r / 2, r / 2], [-r / L, r / L]])
    Lm = np.diag([1, l]) @ D
    box = np.array([[-d, -d, d, d], [-d, d, d, -d]])
    MD, p = [], []
    for k in range(n):
        c, s = np.cos(poses[2, k]), np.sin(poses[2, k])
        MD.append(np.array([[c, -l * s], [s, l * c]]) @ D)
        p.append(poses[:2, k] + l * np.array([c, s]))
    G, h = [], []
    for i in range(n):
        for j in range(i + 1, n):
            e = p[i] - p[j]
            ai, aj = 2 * e @ MD[i], -2 * e @ MD[j]
            row = np.zeros(2 * n)
            row[2 * i : 2 * i + 2], row[2 * j : 2 * j + 2] = -ai, -aj
            G.append(row)
            h.append(gamma * (e @ e - rs**2) ** 3 + np.min(ai @ box) + np.min(aj @ box))
    if boundary is not None:
        xmin, xmax, ymin, ymax = boundary
        for k in range(n):
            for axis, sign, room in (
                (1, 1, ymax - rs / 2 - p[k][1]),
                (1, -1, p[k][1] - ymin - rs / 2),
                (0, 1, xmax - rs / 2 - p[k][0]),
                (0, -1, p[k][0] - xmin - rs / 2),
            ):
                row = np.zeros(2 * n)
                row[2 * k : 2 * k + 2] = sign * MD[k][axis]
                G.append(row)
                h.append(0.4 * gamma * room**3)
    H = 2 * np.kron(np.eye(n), Lm.T @ Lm)
    phi_hat = np.linalg.solve(D, dxu).T.reshape(-1)
    return H, -H @ phi_hat, np.array(G).reshape(-1, 2 * n), np.array(h), D, Lm, phi_hat


@settings(max_examples=25)
@given(uni_scene(min_n=1, max_n=6))
def test_differential_drive_with_boundary_is_the_exact_qp_and_agrees_with_rps(data):
    poses, dxu = data
    H, f, G, h, D, Lm, _ = dd_reference(dxu, poses, ARENA)
    bound = np.full(f.size, 12.5)
    exact = qpsolvers.solve_qp(H, f, G, h, lb=-bound, ub=bound, solver="quadprog")
    cert = hb.create_unicycle_differential_drive_barrier_certificate_with_boundary(**EXACT)
    if exact is None:  # genuinely infeasible (robots too close for the robust margin)
        with pytest.raises(InfeasibleSafetyQP, match="has no solution"):
            cert(dxu, poses)
        return
    ours = cert(dxu, poses)
    phi = np.linalg.solve(D, ours).T.reshape(-1)
    obj = lambda x: 0.5 * x @ H @ x + f @ x  # noqa: E731
    tol = 1e-8 * max(1.0, abs(obj(exact)))
    assert obj(phi) - obj(exact) <= tol
    assert np.max(G @ phi - h, initial=0.0) <= 1e-7 * max(1.0, np.abs(h).max())
    assert np.max(np.abs(phi)) <= 12.5 + 1e-7
    # ½xᵀHx is ‖L_all x‖², so the strong-convexity bound holds in the L-weighted norm
    dist2 = float(((np.kron(np.eye(f.size // 2), Lm) @ (phi - exact)) ** 2).sum())
    assert dist2 <= tol * 1.01 + 1e-15
    ref = rb.create_unicycle_differential_drive_barrier_certificate_with_boundary()(
        dxu.copy(), poses.copy()
    )
    phi_ref = np.linalg.solve(D, ref).T.reshape(-1)
    viol_ref = np.max(G @ phi_ref - h, initial=0.0)
    assert np.max(G @ phi - h, initial=0.0) <= viol_ref + 1e-7  # never less safe
    Gb = np.vstack((G, np.eye(f.size), -np.eye(f.size)))  # rps's rows, bounds included
    hb_ = np.concatenate((h, bound, bound))
    if viol_ref <= 0 and cvxopt_converges(phi, Gb, hb_, H, f):
        # rps feasible and converged: ours is no worse, rps within cvxopt's relative gap
        assert obj(phi) <= obj(phi_ref) + 1e-7
        assert obj(phi_ref) - obj(phi) <= 1e-2 * abs(obj(phi)) + 1e-7


#: (seed, N) of the fixed accuracy cases: the random-profile example where piqp ended 2.3e-5
#: rad/s inside a wheel bound, and a spread of crowded and sparse scenes
_ACCURACY_CASES = [(s, n) for s in range(12) for n in (1, 3, 6)]


@pytest.mark.parametrize(("seed", "n"), _ACCURACY_CASES)
def test_default_solver_is_within_its_accuracy_of_the_exact_solver(seed, n):
    """The default solver (piqp at its default tolerances) against the exact solver on the same
    certificates: within 1e-4 in every command (the docs' "about 1e-8" tolerance gives
    √1e-8 = 1e-4 on a unit-curvature objective), never less safe.  Fixed cases: an accuracy
    record of the default, not a bound proved for every state (see :data:`EXACT`)."""
    rng = np.random.default_rng(seed)
    x = np.vstack((rng.uniform(-1.5, 1.5, n), rng.uniform(-0.9, 0.9, n)))
    poses = np.vstack((x, rng.uniform(-np.pi, np.pi, n)))
    dxu = np.vstack((rng.uniform(-0.2, 0.2, n), rng.uniform(-3.6, 3.6, n)))
    u = rng.uniform(-0.3, 0.3, (2, n))
    if seed == 0 and n == 1:  # the random-profile example (differential drive, boundary)
        poses = np.array([[0.32998934], [-0.82927438], [1.24437907]])
        dxu = np.array([[-0.1028217], [-2.69286623]])
    makers = [
        (hb.create_unicycle_differential_drive_barrier_certificate_with_boundary, dxu, poses),
        (hb.create_unicycle_barrier_certificate_with_boundary, dxu, poses),
        (hb.create_single_integrator_barrier_certificate_with_boundary, u, x),
    ]
    for make, cmd, state in makers:
        try:
            exact = make(**EXACT)(cmd, state)
        except InfeasibleSafetyQP:
            with pytest.raises(InfeasibleSafetyQP):
                make()(cmd, state)
            continue
        default = make()(cmd, state)
        np.testing.assert_allclose(default, exact, rtol=0, atol=1e-4, err_msg=make.__name__)


def test_differential_drive_without_boundary_works_and_keeps_wheel_limits():
    # rps raises NameError here; ours solves the same robust QP without boundary rows.
    poses = np.array([[0.0, 0.16], [0.0, 0.0], [0.0, np.pi]])
    dxu = np.array([[0.2, 0.2], [0.0, 0.0]])  # head-on, 0.16 m apart
    cert = hb.create_unicycle_differential_drive_barrier_certificate()
    out = cert(dxu, poses)
    r, L = 0.016, 0.105
    wheels = np.linalg.solve(np.array([[r / 2, r / 2], [-r / L, r / L]]), out)
    assert np.max(np.abs(wheels)) <= 12.5 + 1e-6
    assert out[0, 0] < 0.2 and out[0, 1] < 0.2  # both slowed down
    far = np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(cert(dxu, far), dxu, atol=1e-4)  # only the wheel bound (active)
    obstacle = np.array([[0.15], [0.0]])
    single = cert(dxu[:, :1], poses[:, :1], obstacle)
    assert single[0, 0] < 0.2


# -- V2 names -------------------------------------------------------------------------------------
def octagon_rows(n, limit):
    ang = np.arange(8) * np.pi / 4
    G = np.zeros((8 * n, 2 * n))
    for k in range(n):
        G[8 * k : 8 * k + 8, 2 * k] = np.cos(ang)
        G[8 * k : 8 * k + 8, 2 * k + 1] = np.sin(ang)
    return G, np.full(8 * n, limit * np.cos(np.pi / 8))


@given(scene())
def test_v2_si_certificates_use_the_speed_octagon(data):
    x, u = data
    n = x.shape[1]
    Go, ho = octagon_rows(n, 0.2)
    G, h = reference_rows(x, 100, 0.15)
    plain = hb.create_si_barrier_certificate()(u, x)
    np.testing.assert_allclose(plain, exact_qp(u, G, h, Go, ho), atol=1e-4)
    G, h = reference_rows(x, 100, 0.15, np.array([-1.7, 1.7, -1.1, 1.1]))
    boxed = hb.create_si_barrier_certificate_with_boundary()(u, x)
    np.testing.assert_allclose(boxed, exact_qp(u, G, h, Go, ho), atol=1e-4)


def test_v2_single_robot_is_still_kept_inside_the_boundary():
    # rps V2 returns the nominal command for N < 2; the boundary must still hold.
    x = np.array([[1.55], [0.0]])  # 0.05 m from the wall, margin 0.075 m: must move inward
    out = hb.create_si_barrier_certificate_with_boundary(boundary_points=ARENA)(
        np.array([[0.2], [0.0]]), x
    )
    assert out[0, 0] <= 0.4 * 100 * (1.6 - 0.075 - 1.55) ** 3 + 1e-9


def test_v2_uni_certificate_uses_radius_plus_two_projection_distances():
    # Two robots facing each other: the projected points must stay r_s + 2l = 0.25 m apart.
    poses = np.array([[0.0, 0.36], [0.0, 0.0], [0.0, np.pi]])  # points 0.26 m apart
    dxu = np.array([[0.2, 0.2], [0.0, 0.0]])
    out = hb.create_uni_barrier_certificate()(dxu, poses)
    e = 0.26
    # −2e(u_0 − u_1)_x ≤ γ(e² − 0.25²)³ with u_x = v cos θ
    lhs = -2 * (-e) * (out[0, 0] - (-out[0, 1]))
    assert lhs <= 100 * (e**2 - 0.25**2) ** 3 + 1e-7
    assert np.all(out[0] < 0.2)


def test_v2_uni_with_boundary_obstacles_are_fixed_points():
    poses = np.array([[0.0], [0.0], [0.0]])
    dxu = np.array([[0.2], [0.0]])
    obstacle = np.array([[0.25], [0.0]])  # 0.22 m ahead of the projected point (l = 0.03)
    cert = hb.create_uni_barrier_certificate_with_boundary()
    free = cert(dxu, poses)
    blocked = cert(dxu, poses, obstacle)
    # no obstacle: only the speed octagon acts (face at 0.2·cos(π/8) along +x)
    np.testing.assert_allclose(free, [[0.2 * np.cos(np.pi / 8)], [0.0]], atol=1e-6)
    e, ds = 0.22, 0.12 + 2 * 0.03
    assert -2 * (-e) * blocked[0, 0] <= 150 * (e**2 - ds**2) ** 3 + 1e-7
    assert blocked[0, 0] < free[0, 0] - 1e-3


# -- solvers, errors, purity ----------------------------------------------------------------------
@pytest.mark.parametrize("solver", ["daqp", "quadprog", "cvxopt", "osqp", "proxqp"])
def test_solver_selectable_by_name_gives_the_same_solution(solver):
    rng = np.random.default_rng(11)
    x = rng.uniform(-0.5, 0.5, (2, 6))
    u = rng.uniform(-0.2, 0.2, (2, 6))
    base = hb.create_single_integrator_barrier_certificate_with_boundary()(u, x)
    opts = {"eps_abs": 1e-9, "eps_rel": 0.0, "polishing": True, "raise_error": False}
    if solver != "osqp":
        opts = None
    if solver == "proxqp":
        opts = {"eps_abs": 1e-10}
    other = hb.create_single_integrator_barrier_certificate_with_boundary(
        solver=solver, solver_options=opts
    )(u, x)
    np.testing.assert_allclose(other, base, atol=1e-5)


def test_cvxopt_global_options_are_left_alone():
    cvxopt = pytest.importorskip("cvxopt")
    before = dict(cvxopt.solvers.options)
    rng = np.random.default_rng(12)
    x, u = rng.uniform(-0.5, 0.5, (2, 5)), rng.uniform(-0.2, 0.2, (2, 5))
    hb.create_single_integrator_barrier_certificate(
        solver="cvxopt", solver_options={"reltol": 1e-9, "abstol": 1e-9, "feastol": 1e-9}
    )(u, x)
    assert dict(cvxopt.solvers.options) == before


def test_unknown_solver_is_rejected_with_a_hint():
    with pytest.raises(SolverError, match=r"solver must be one of .* got 'piqpp' \(did you mean"):
        hb.create_unicycle_barrier_certificate_with_boundary(solver="piqpp")
    with pytest.raises(SolverError, match="unknown piqp setting 'eps_abss'"):
        hb.create_unicycle_barrier_certificate(solver_options={"eps_abss": 1e-9})


def test_callable_solver_adapter():
    calls = []

    def solve(P, q, G, h, lb, ub):
        calls.append(G.shape)
        return qpsolvers.solve_qp(P, q, G, h, lb=lb, ub=ub, solver="quadprog"), "optimal"

    rng = np.random.default_rng(13)
    x, u = rng.uniform(-0.5, 0.5, (2, 4)), rng.uniform(-0.2, 0.2, (2, 4))
    out = hb.create_single_integrator_barrier_certificate(solver=solve)(u, x)
    np.testing.assert_allclose(
        out, hb.create_single_integrator_barrier_certificate()(u, x), atol=1e-6
    )
    assert calls == [(6, 8)]


def test_infeasible_qp_raises_with_the_problem():
    # A box narrower than the safety margin: +y and −y rows contradict each other.
    cert = hb.create_single_integrator_barrier_certificate_with_boundary(
        boundary_points=np.array([-0.05, 0.05, -0.05, 0.05])
    )
    with pytest.raises(InfeasibleSafetyQP, match="has no solution") as info:
        cert(np.zeros((2, 1)), np.zeros((2, 1)))
    assert info.value.problem["G"].shape == (4, 2)
    # the solver is set up again afterwards and keeps working
    ok = hb.create_single_integrator_barrier_certificate_with_boundary()
    np.testing.assert_allclose(ok(np.zeros((2, 1)), np.zeros((2, 1))), 0, atol=1e-8)


def test_inputs_are_not_modified_and_shapes_are_checked():
    rng = np.random.default_rng(14)
    x, u = rng.uniform(-0.5, 0.5, (2, 4)), rng.uniform(-2, 2, (2, 4))
    x0, u0 = x.copy(), u.copy()
    hb.create_single_integrator_barrier_certificate()(u, x)
    np.testing.assert_array_equal(u, u0)
    np.testing.assert_array_equal(x, x0)
    cert = hb.create_unicycle_barrier_certificate_with_boundary()
    with pytest.raises(ShapeError, match=r"x must have shape \(3, any\), got shape \(2, 4\)"):
        cert(u, x)
    with pytest.raises(ShapeError, match="dxu and x must have the same number of columns"):
        cert(u[:, :3], np.vstack((x, np.zeros(4))))


def test_changing_robot_count_between_calls():
    cert = hb.create_unicycle_barrier_certificate_with_boundary()
    for n in (3, 5, 3, 1, 5):
        poses = np.vstack((np.linspace(-1, 1, n), np.zeros(n), np.zeros(n)))
        out = cert(np.vstack((np.full(n, 0.1), np.zeros(n))), poses)
        np.testing.assert_allclose(out, np.vstack((np.full(n, 0.1), np.zeros(n))), atol=1e-6)
