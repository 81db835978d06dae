"""SafetyFilter: QP assembly, solver agreement, infeasibility policies, options and errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from formation.errors import (
    ConfigError,
    FormationError,
    InfeasibleSafetyQP,
    NonFiniteError,
    RangeError,
    RobotIdError,
    ShapeError,
    SolverError,
    UnknownOptionError,
)
from formation.safety import (
    DEFAULTS,
    SOLVERS,
    Obstacle,
    SafetyFilter,
    SafetyProblem,
    cvxopt_qp,
)

#: The defaults before the stopping-ball default form: these tests exercise the paper's
#: continuous forms and the explicit policies (the default form has its own test files).
LEGACY = {
    "cbf_form": "exact",
    "on_infeasible": "raise",
    "virtual_agents_per_edge": 4,
    "sensing_radius": 1.0,
}


def _filter(**options):
    return SafetyFilter(**{**LEGACY, **options})


def _ring(n, radius=0.5):
    ang = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    return radius * np.stack([np.cos(ang), np.sin(ang)])


def test_safety_nominal_returned_unchanged_when_nothing_binds():
    P = _ring(6, 0.5)
    V = 0.01 * np.ones((2, 6))
    rng = np.random.default_rng(3)
    Un = rng.uniform(-0.2, 0.2, (2, 6))
    f = _filter(d_min=0.15, d_max=1.0, accel_max=0.5, arena=(-1.6, 1.6, -1, 1))
    res = f.filter(P, V, Un, [Obstacle((1.2, 0.6), (0, 0), 0.16)])
    assert np.array_equal(res.u, Un)
    assert res.status == "nominal"
    assert res.active.size == 0
    assert res.fallback is None
    assert np.all(res.h > 0)


@pytest.mark.parametrize("solver", SOLVERS)
def test_safety_solver_returns_nominal_when_it_is_feasible(solver):
    """The solver itself (no short cut) returns the nominal input when it satisfies the rows."""
    f = _filter(d_min=0.15, accel_max=0.5)
    P = np.array([[0.0, 0.3], [0.0, 0.0]])
    V = np.array([[0.2, -0.2], [0.0, 0.0]])  # approaching: row 0.12 (u_0x - u_1x) ≤ -0.057
    Un = np.array([[-0.3, 0.3], [0.05, 0.0]])  # braking hard enough: satisfies the row
    prob = f.build(P, V, Un)
    assert prob.candidate.any()
    Pm, q, G, h, lb, ub = prob.arrays()
    assert np.all(G @ -q <= h)
    x, status = _filter(solver=solver)._solver(Pm, q, G, h, lb, ub)
    assert status == "optimal"
    np.testing.assert_allclose(x, -q, atol=1e-6)


def _random_problem(seed):
    """A random state with approaching robots and obstacles, and a nominal input that violates."""
    rng = np.random.default_rng(seed)
    N = 6
    P = _ring(N, 0.35) + rng.uniform(-0.05, 0.05, (2, N))
    V = -P * rng.uniform(0.3, 0.8) + rng.uniform(-0.1, 0.1, (2, N))  # converging
    Un = -0.9 * P / np.linalg.norm(P, axis=0)  # keep pushing inwards (inside the box)
    obs = [Obstacle(rng.uniform(-0.6, 0.6, 2), rng.uniform(-0.2, 0.2, 2), 0.1)]
    return P, V, Un, obs


@pytest.mark.parametrize("solver", SOLVERS)
def test_safety_all_solvers_agree(solver):
    """On random feasible CBF problems whose nominal input violates a row, every back end finds
    the same minimizer (to 1e-6) as the exact active-set daqp, feasible for every row."""
    opts = dict(d_min=0.15, d_max=1.5, accel_max=1.0, obstacle_margin=0.0, robot_radius=0.02)
    used = 0
    for seed in range(30):
        P, V, Un, obs = _random_problem(seed)
        prob = _filter(**opts).build(P, V, Un, obs)
        Pm, q, G, h, lb, ub = prob.arrays()
        if not np.any(G @ -q > h):
            continue  # the nominal input is already safe: not a test of the solver
        ref, status = _filter(solver="daqp")._solver(Pm, q, G, h, lb, ub)
        if ref is None:
            continue  # infeasible draw
        used += 1
        x, status = _filter(solver=solver)._solver(Pm, q, G, h, lb, ub)
        assert status == "optimal"
        np.testing.assert_allclose(x, ref, atol=1e-6, err_msg=f"seed {seed}")
        assert np.all(G @ x <= h + 1e-7)
        assert np.all((x >= lb - 1e-9) & (x <= ub + 1e-9))
        assert np.any(np.abs(G @ x - h) < 1e-6)  # a CBF row is active
    assert used >= 10


@pytest.mark.parametrize("solver", SOLVERS)
def test_safety_all_solvers_agree_when_the_box_binds(solver):
    """As above with a nominal input outside the box, so box bounds and CBF rows bind together.

    Known answer first: two robots 0.3 m apart approaching at 0.4 m/s, nominal ±1 m/s² outside
    the box ±0.5: the row 0.12 (u_0x - u_1x) ≤ -0.057 binds, u_0x = -u_1x = -0.2375.
    """
    f = _filter(solver=solver, d_min=0.15, accel_max=0.5)
    res = f.filter([[0.0, 0.3], [0.0, 0.0]], [[0.2, -0.2], [0.0, 0.0]], [[1.0, -1.0], [0, 0]])
    assert res.status == "optimal"
    np.testing.assert_allclose(res.u, [[-0.2375, 0.2375], [0.0, 0.0]], atol=1e-6)
    opts = dict(d_min=0.15, d_max=1.5, accel_max=0.5, obstacle_margin=0.0, robot_radius=0.02)
    used = 0
    for seed in range(30):
        P, V, Un, obs = _random_problem(seed)
        prob = _filter(**opts).build(P, V, 3.0 * Un, obs)  # |u_nom| = 2.7 > 0.5
        Pm, q, G, h, lb, ub = prob.arrays()
        ref, _ = _filter(solver="daqp")._solver(Pm, q, G, h, lb, ub)
        if ref is None:
            continue  # infeasible draw
        assert np.any(np.isclose(np.abs(ref), 0.5, atol=1e-9))  # a box bound is active
        used += 1
        x, status = _filter(solver=solver)._solver(Pm, q, G, h, lb, ub)
        assert status == "optimal", f"seed {seed}: {status}"
        np.testing.assert_allclose(x, ref, atol=1e-6, err_msg=f"seed {seed}")
    assert used >= 10


def test_safety_callable_solver_and_cvxopt_adapter():
    opts = dict(d_min=0.15, accel_max=1.0, obstacle_margin=0.0, robot_radius=0.02)
    for seed in range(30):
        P, V, Un, obs = _random_problem(seed)
        try:
            ref = _filter(solver="quadprog", **opts).filter(P, V, Un, obs)
        except InfeasibleSafetyQP:
            continue
        if ref.status == "optimal":
            break
    calls = []

    def adapter(Pm, q, G, h, lb, ub):
        calls.append(G.shape)
        return cvxopt_qp(Pm, q, G, h, lb, ub)

    res = _filter(solver=adapter, **opts).filter(P, V, Un, obs)
    assert res.status == "optimal"
    assert calls and calls[0][1] == 12
    np.testing.assert_allclose(res.u, ref.u, atol=1e-6)


def test_safety_bad_callable_output_is_a_solver_error():
    P, V, Un, obs = _random_problem(1)
    f = _filter(solver=lambda *a: np.zeros(3), d_min=0.15, accel_max=1.0)
    with pytest.raises(SolverError, match="must return"):
        f.filter(P, V, Un, obs)
    f = _filter(solver=lambda *a: (np.zeros(3), "optimal"), d_min=0.15, accel_max=1.0)
    with pytest.raises(SolverError, match="length 3, expected 12"):
        f.filter(P, V, Un, obs)


def test_safety_cvxopt_global_options_untouched():
    from cvxopt import solvers

    solvers.options["sentinel"] = 7
    before = dict(solvers.options)
    P, V, Un, obs = _random_problem(2)
    for name in ("cvxopt", "daqp", "osqp"):
        try:
            _filter(solver=name, d_min=0.15, accel_max=1.0).filter(P, V, Un, obs)
        except InfeasibleSafetyQP:
            pass
    assert dict(solvers.options) == before
    del solvers.options["sentinel"]


# ---------------------------------------------------------------- infeasibility policies


def _infeasible_state():
    """Two robots closer than d_min with zero radial speed: 0·u ≤ (d/2)·3h < 0 has no solution."""
    P = np.array([[0.0, 0.1], [0.0, 0.0]])
    V = np.array([[0.0, 0.0], [0.2, 0.2]])  # moving in parallel: v⊥ = 0
    return P, V, np.zeros((2, 2))


def test_safety_infeasible_raises_with_problem():
    f = _filter(d_min=0.15, accel_max=0.5)
    with pytest.raises(InfeasibleSafetyQP, match="no solution") as info:
        f.filter(*_infeasible_state())
    assert isinstance(info.value.problem, SafetyProblem)
    assert info.value.problem.barrier.min() < 0
    assert f.counts["infeasible"] == 1


def test_safety_brake_fallback_logged_and_counted():
    f = _filter(d_min=0.15, accel_max=0.5, on_infeasible="brake")
    res = f.filter(*_infeasible_state())
    # brake along the velocity: -min(β, σ/Δt) v̂ with β = accel_max (the continuous forms)
    np.testing.assert_array_equal(res.u, [[0.0, 0.0], [-0.5, -0.5]])
    assert res.fallback == "brake"
    assert f.counts["brake"] == 1 and f.counts["infeasible"] == 1
    assert f.events == [
        {
            "cycle": 0,
            "status": "infeasible",
            "policy": "brake",
            "applied": "brake",
            "min_h": pytest.approx(2 * 1.0 * (0.1 - 0.15)),
            "worst_hard_h": pytest.approx(2 * 1.0 * (0.1 - 0.15)),
            "rows": [0],  # 0·u ≤ (d/2)·3h < 0
        }
    ]


# ---------------------------------------------------------------- outside the safe set at rest

D_OBS = 0.16 + 0.055 + 0.03  # default robot–obstacle D_min for a 0.16 m obstacle


def _resting_inside(case, depth=1e-3):
    """At rest, a little inside one barrier (what pose noise does to a robot resting on it).

    Returns P, V, obstacles, the robots (i, j or None) and the limit distance D [m].
    """
    if case == "obstacle":
        P = np.array([[D_OBS - depth, 1.0], [0.0, 0.5]])
        return P, np.zeros((2, 2)), [Obstacle((0.0, 0.0), (0.0, 0.0), 0.16)], (0, None), D_OBS
    P = np.array([[0.0, 0.15 - depth], [0.0, 0.0]])  # robots closer than d_min = 0.15
    return P, np.zeros((2, 2)), [], (0, 1), 0.15


def _h_pair(P, V, robots, obstacles, D, A):
    """h = 2A(d - D) - v⊥² from scratch (method-notes §A.2)."""
    i, j = robots
    q = obstacles[0].center if j is None else P[:, j]
    w = obstacles[0].velocity if j is None else V[:, j]
    p, v = P[:, i] - q, V[:, i] - w
    d = float(np.hypot(*p))
    return 2 * A * (d - D) - (float(p @ v) / d) ** 2


@pytest.mark.parametrize("case", ["obstacle", "pair"])
@pytest.mark.parametrize("form", ["exact", "paper_eq29"])
def test_safety_continuous_forms_name_the_row_no_input_can_satisfy(form, case):
    """h < 0 at v⊥ = 0: the row is 0·u ≤ (d/2)·3h < 0; the error says which row and why."""
    P, V, obs, _robots, _D = _resting_inside(case)
    f = _filter(d_min=0.15, accel_max=0.3, cbf_form=form)
    who = (
        r"obstacle: robot 0, obstacle 0, h = -0\.0006"
        if case == "obstacle"
        else (r"collision: robots 0, 1, h = -0\.0012")
    )
    row = 1 if case == "obstacle" else 0
    with pytest.raises(InfeasibleSafetyQP, match=rf"row {row} \({who}\).*cbf_form='sampled'"):
        f.filter(P, V, np.zeros((2, 2)), obs)
    g = _filter(d_min=0.15, accel_max=0.3, cbf_form=form, on_infeasible="brake")
    g.filter(P, V, np.zeros((2, 2)), obs)
    assert g.events[-1]["rows"] == [row]


def test_safety_unsatisfiable_wall_and_speed_rows_are_named():
    f = _filter(d_min=None, accel_max=0.3, arena=(-1, 1, -1, 1), arena_margin=0.1)
    with pytest.raises(InfeasibleSafetyQP, match=r"row 1 \(arena: robot 0, wall 1, h = -0\.03\)"):
        f.filter([[0.95], [0.0]], [[0.0], [0.0]], [[0.0], [0.0]])  # at rest inside the margin
    f = _filter(d_min=None, accel_max=0.3, velocity_limit=0.2, velocity_gain=1.0)
    with pytest.raises(InfeasibleSafetyQP, match=r"row 0 \(velocity: robot 0, octagon face 0") as e:
        f.filter([[0.0], [0.0]], [[2.0], [0.0]], [[0.0], [0.0]])  # 10x over the speed limit
    assert "cbf_form='sampled'" not in str(e.value)  # the v⊥ hint is for braking barriers only


@pytest.mark.slow
@pytest.mark.parametrize("case", ["obstacle", "pair"])
def test_safety_sampled_form_steers_a_resting_pair_back_out_of_its_barrier(case):
    """The sampled rows stay feasible at h < 0 and raise h by (AΔt)²/4 at rest, then recover."""
    P, V, obs, robots, D = _resting_inside(case)
    dt, alpha = 0.033, 0.3
    A = alpha if robots[1] is None else 2 * alpha
    f = _filter(d_min=0.15, accel_max=alpha, cbf_form="sampled", sample_time=dt)
    push = np.array([[-0.3, 0.3], [0.0, 0.0]])  # the nominal input drives the pair together
    h0 = _h_pair(P, V, robots, obs, D, A)
    assert h0 < 0
    res = f.filter(P, V, push, obs)
    assert res.status == "optimal" and res.fallback is None
    P, V = P + V * dt + 0.5 * res.u * dt * dt, V + res.u * dt
    # out of reach of (1 - kΔt) h0, the rows pin the maximizer of h(t + Δt)
    assert _h_pair(P, V, robots, obs, D, A) == pytest.approx(h0 + (A * dt) ** 2 / 4, rel=1e-6)
    history = []
    for _ in range(400):
        res = f.filter(P, V, push, obs)
        P, V = P + V * dt + 0.5 * res.u * dt * dt, V + res.u * dt
        history.append(_h_pair(P, V, robots, obs, D, A))
    history = np.array(history)
    assert f.counts["infeasible"] == 0
    back = int(np.argmax(history >= -1e-9))
    assert 0 < back < 300  # back in the safe set within 10 s, although pushed inwards
    assert np.all(np.diff(history[: back + 1]) > 0)  # h rises at every step while negative
    assert history[back:].min() >= -1e-9  # and stays in the safe set


def test_safety_keep_last_fallback():
    f = _filter(d_min=0.15, accel_max=0.5, on_infeasible="keep_last")
    P = np.array([[0.0, 1.0], [0.0, 0.0]])
    first = f.filter(P, np.zeros((2, 2)), np.array([[0.1, 0.2], [0.3, -0.4]]))
    res = f.filter(*_infeasible_state())
    np.testing.assert_array_equal(res.u, first.u)
    assert res.fallback == "keep_last"
    assert f.counts["keep_last"] == 1
    f.reset()
    res = f.filter(*_infeasible_state())  # nothing to keep: brakes, and says so
    assert f.events[-1]["applied"] == "brake" and res.fallback == "brake"
    np.testing.assert_array_equal(res.u, [[0.0, 0.0], [-0.5, -0.5]])


# ---------------------------------------------------------------- structure and metadata


def test_safety_rows_metadata_and_result_fields():
    N = 4
    f = _filter(
        d_min=0.1, d_max=2.0, accel_max=0.5, virtual_agents_per_edge=3, arena=(-3, 3, -3, 3)
    )
    P = _ring(N, 0.5)
    res = f.filter(P, np.zeros((2, N)), np.zeros((2, N)), [((2.0, 0.0), (0.0, 0.0), 0.2)])
    rows = res.rows
    assert len(rows) == res.h.shape[0] == res.problem.G.shape[0]
    assert rows.of("collision").size == 6  # all pairs i < j
    assert rows.of("obstacle").size == N
    assert rows.of("sheet_obstacle").size == 4 * 3
    assert rows.of("arena").size == 4 * N
    # default links: the contour sides in contour order (c_k, c_{k+1 mod N})
    np.testing.assert_array_equal(
        rows.robots[rows.of("overstretch")], [[0, 1], [1, 2], [2, 3], [3, 0]]
    )
    sheet = rows.of("sheet_obstacle")
    np.testing.assert_allclose(rows.nu[sheet][:3], [0.25, 0.5, 0.75])
    np.testing.assert_array_equal(rows.robots[sheet][:3], [[0, 1]] * 3)
    assert set(rows.kind) == {"collision", "obstacle", "sheet_obstacle", "overstretch", "arena"}
    assert res.build_time_s > 0 and res.solve_time_s > 0
    # the obstacle row's h, from scratch: robot 0 at (0.5, 0), at rest, D = 0.2 + 0.055 + 0.03
    np.testing.assert_allclose(res.h[rows.of("obstacle")[0]], 2 * 0.5 * (1.5 - 0.285))


def test_safety_sensing_radius_for_twenty_robots_or_more():
    for N in (19, 20, 30):
        P = np.stack([0.3 * np.arange(N), np.zeros(N)])
        f = _filter(d_min=0.1, sensing_radius=1.0, virtual_agents_per_edge=0)
        prob = f.build(P, np.zeros((2, N)), np.zeros((2, N)))
        got = prob.rows.of("collision").size
        gaps = np.abs(np.arange(N)[:, None] - np.arange(N)[None, :])[np.triu_indices(N, 1)]
        want = N * (N - 1) // 2 if N < 20 else int(np.sum(0.3 * gaps <= 1.0))
        assert got == want, N


def test_safety_options_round_trip_and_velocity_rows():
    f = _filter(d_min=0.12, velocity_limit=0.2, velocity_gain=20.0, accel_max=0.5)
    g = _filter(**f.options)
    assert g.options == f.options
    # push both robots to speed up for 2 s at dt = 0.02: speeds stay inside the 0.2 m/s disc
    P = np.array([[0.0, 1.0], [0.0, 0.0]])
    V = np.zeros((2, 2))
    dt = 0.02
    for _ in range(100):
        u = g.filter(P, V, np.array([[0.5, 0.5], [0.5, -0.5]])).u
        P, V = P + V * dt + 0.5 * u * dt * dt, V + u * dt
    assert np.max(np.linalg.norm(V, axis=0)) <= 0.2 + 1e-9
    assert np.max(np.linalg.norm(V, axis=0)) > 0.18


def test_safety_every_option_is_documented():
    doc = SafetyFilter.__doc__
    missing = [name for name in DEFAULTS if f"``{name}``" not in doc]
    assert missing == []


def test_safety_package_imports_no_solver():
    code = (
        "import sys, formation.safety;"
        "print(sorted(m for m in ('piqp','qpsolvers','cvxopt','daqp','osqp') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_safety_cvxopt_path_needs_no_piqp_or_qpsolvers():
    """What an exported script on the Robotarium server has: numpy, scipy, cvxopt."""
    code = (
        "import sys\n"
        "for m in ('piqp', 'qpsolvers', 'daqp', 'quadprog', 'osqp', 'proxsuite'):\n"
        "    sys.modules[m] = None\n"
        "import numpy as np\n"
        "from formation.safety import SafetyFilter\n"
        "f = SafetyFilter(solver='cvxopt', d_min=0.15, accel_max=0.5, cbf_form='exact')\n"
        "r = f.filter([[0.0, 0.3], [0.0, 0.0]], [[0.2, -0.2], [0.0, 0.0]], [[1.0, -1.0], [0, 0]])\n"
        "print(r.status, round(float(r.u[0, 0] - r.u[0, 1]), 6))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    status, rel = out.stdout.split()
    assert status == "optimal"
    # the single row 0.12 (u_0x - u_1x) ≤ -0.057 binds: u_0x - u_1x = -0.475
    assert float(rel) == pytest.approx(-0.475, abs=1e-5)


# ---------------------------------------------------------------- bad configurations


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        ({"d_min": 0.2, "d_max": 0.2}, ConfigError, r"d_max must exceed d_min = 0.2"),
        ({"d_min": 0.2, "d_max": [0.5, 0.1]}, ConfigError, r"d_max must exceed d_min"),
        ({"solver": "piqpp"}, RangeError, r"solver must be one of .*did you mean 'piqp'"),
        ({"accel_max": 0.0}, RangeError, r"accel_max must be > 0.0, got 0.0"),
        ({"accel_max": [0.5, -1.0]}, RangeError, r"accel_max must be > 0.0 everywhere"),
        ({"dmin": 0.1}, UnknownOptionError, r"unknown option 'dmin' \(did you mean 'd_min'\?\)"),
        ({"on_infeasible": "stop"}, RangeError, r"on_infeasible must be one of"),
        ({"cbf_form": "sampled"}, ConfigError, r"needs sample_time"),
        ({"sample_time": 0.01}, ConfigError, r"only used with cbf_form='backup' or 'sampled'"),
        ({"d_min": -0.1}, RangeError, r"d_min must be > 0.0, got -0.1"),
        ({"links": [[0, 0]]}, RobotIdError, r"links\[0\] links robot 0 to itself"),
        ({"arena": (1, 0, -1, 1)}, RangeError, r"arena must be"),
        ({"brake_accel": 1.0, "accel_max": 0.5}, RangeError, r"brake_accel must not exceed"),
        ({"contour": [0, -1, 2]}, RobotIdError, r"robot index -1; expected indices 0\.\.2"),
        ({"contour": [0, 1, 3]}, RobotIdError, r"robot index 3; expected indices 0\.\.2"),
        ({"links": [[0, 1, 2]]}, ShapeError, r"links must be an \(L, 2\).*shape \(1, 3\)"),
    ],
)
def test_safety_bad_config_errors(options, error, match):
    with pytest.raises(error, match=match):
        f = _filter(**options)
        f.build(_ring(3), np.zeros((2, 3)), np.zeros((2, 3)))


def test_safety_custom_links_contour_and_per_link_d_max():
    P = np.array([[0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
    V = np.zeros((2, 4))
    f = _filter(
        d_min=0.1,
        d_max=[1.2, 1.5],
        links=[[0, 2], [1, 3]],
        contour=[0, 2, 1, 3],
        accel_max=[0.1, 0.2, 0.3, 0.4],
        virtual_agents_per_edge=1,
    )
    prob = f.build(P, V, V, [((5.0, 5.0), (0.0, 0.0), 0.1)])
    rows = prob.rows
    links = rows.of("overstretch")
    np.testing.assert_array_equal(rows.robots[links], [[0, 2], [1, 3]])
    # h' = 2(α_i + α_j)(D_max - d) at rest, diagonals d = √2
    np.testing.assert_allclose(
        prob.barrier[links], [2 * 0.4 * (1.2 - np.sqrt(2)), 2 * 0.6 * (1.5 - np.sqrt(2))]
    )
    sheet = rows.of("sheet_obstacle")
    np.testing.assert_array_equal(rows.robots[sheet], [[0, 2], [2, 1], [1, 3], [3, 0]])
    with pytest.raises(ConfigError, match=r"piqp has no setting 'eps_ab' \(did you mean 'eps_abs'"):
        _filter(solver_options={"eps_ab": 1e-9}).filter(*_infeasible_state())


def _stretch_h(P, V, i, j, A, d_max):
    """h' = 2A (D_max - d) - v⊥² for one link, written out (method-notes §A.3)."""
    p, v = P[:, i] - P[:, j], V[:, i] - V[:, j]
    d = float(np.hypot(*p))
    return 2 * A * (d_max - d) - (float(p @ v) / d) ** 2


@pytest.mark.parametrize("contour", [None, [0, 2, 1, 3], [3, 1, 0, 2]])
def test_safety_per_link_d_max_follows_the_contour_order(contour):
    """A per-link d_max without links pairs d_max[k] with the side (c_k, c_{k+1 mod N})."""
    rng = np.random.default_rng(11)
    P = np.array([[0.0, 1.0, 1.2, -0.1], [0.0, 0.1, 1.0, 0.9]]) + 0.05 * rng.normal(size=(2, 4))
    V = 0.1 * rng.normal(size=(2, 4))
    alpha = np.array([0.1, 0.2, 0.3, 0.4])
    d_max = [1.6, 1.7, 1.8, 1.9]  # distinct, all above every side and diagonal length
    f = _filter(d_min=0.1, d_max=d_max, contour=contour, accel_max=alpha, virtual_agents_per_edge=0)
    prob = f.build(P, V, np.zeros((2, 4)))
    rows = prob.rows
    c = np.arange(4) if contour is None else np.array(contour)
    sides = np.stack([c, np.roll(c, -1)], axis=1)
    links = rows.of("overstretch")
    np.testing.assert_array_equal(rows.robots[links], sides)
    want = [_stretch_h(P, V, i, j, alpha[i] + alpha[j], D) for (i, j), D in zip(sides, d_max)]
    np.testing.assert_allclose(prob.barrier[links], want, rtol=1e-12)


def test_safety_user_links_keep_their_order():
    P = np.array([[0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
    V = np.zeros((2, 4))
    links = [[3, 1], [2, 0], [1, 0]]  # unsorted pairs, unsorted list
    d_max = [2.0, 2.5, 3.0]
    f = _filter(d_min=0.1, d_max=d_max, links=links, accel_max=0.5)
    prob = f.build(P, V, V)
    rows = prob.rows.of("overstretch")
    np.testing.assert_array_equal(prob.rows.robots[rows], links)
    want = [_stretch_h(P, V, i, j, 1.0, D) for (i, j), D in zip(links, d_max)]
    np.testing.assert_allclose(prob.barrier[rows], want, rtol=1e-12)


@pytest.mark.parametrize(
    ("P", "obstacle", "match"),
    [
        ([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]], None, r"collision barrier: robots 0 and 1 are at"),
        ([[0.0, 1.0, 1.0], [0.0, 0.0, 1.0]], (1.0, 1.0), r"obstacle barrier: robot 2 and obst"),
        (
            [[0.0, 1.0, 1.0], [0.0, 0.0, 1.0]],
            (0.5, 0.0),
            r"sheet_obstacle barrier: the virtual agent at ν = 0.5 on edge 0 → 1 and obstacle 0",
        ),
    ],
)
def test_safety_coincident_bodies_are_named(P, obstacle, match):
    obs = [] if obstacle is None else [Obstacle(obstacle, (0.0, 0.0), 0.1)]
    f = _filter(virtual_agents_per_edge=1)
    Z = np.zeros((2, 3))
    with pytest.raises(FormationError, match=match):
        f.filter(P, Z, Z, obs)


def test_safety_bad_obstacle_and_input_errors():
    with pytest.raises(RangeError, match=r"Obstacle radius must be > 0.0, got -0.1"):
        Obstacle((0, 0), (0, 0), -0.1)
    f = _filter()
    P, Z = _ring(3), np.zeros((2, 3))
    with pytest.raises(RangeError, match=r"obstacles\[1\]: Obstacle radius must be > 0"):
        f.filter(P, Z, Z, [((1, 1), (0, 0), 0.2), ((0, 2), (0, 0), -1.0)])
    with pytest.raises(ShapeError, match=r"obstacles\[0\] must be an Obstacle or a"):
        f.filter(P, Z, Z, [(1.0, 2.0)])
    with pytest.raises(ShapeError, match=r"V must have shape \(2, 3\), got shape \(2, 4\)"):
        f.filter(P, np.zeros((2, 4)), Z)
    with pytest.raises(NonFiniteError, match=r"U_nominal must be finite"):
        f.filter(P, Z, np.full((2, 3), np.nan))
    with pytest.raises(ShapeError, match=r"accel_max has 2 entries, expected N = 3"):
        _filter(accel_max=[0.5, 0.5]).filter(P, Z, Z)
    with pytest.raises(RobotIdError, match=r"links has robot index 5 but N = 3"):
        _filter(d_max=1.0, links=[[0, 5]]).filter(P, Z, Z)
