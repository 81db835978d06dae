"""Cases found by ``tools/fuzz_safety.py`` (random closed-loop scenes within the certified classes
of docs/safety.md), minimized, plus a representative set of fuzz scenes as a regression test.

Each confirmed violation of a documented guarantee is a test with its numbers and cause: a plain
regression test once fixed (the docstring gives the numbers before the fix), a strict xfail
while open.  Every clearance is recomputed here from the
true state, independently of the filter's own ``h``.
"""

from __future__ import annotations

import importlib.util
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from formation.errors import HarnessError
from formation.safety import Obstacle, SafetyFilter

ROOT = Path(__file__).resolve().parents[3]
TOL = 1e-3  # [m] the guarantee's slack (docs/safety.md)


def _load_fuzz():
    name = "_fuzz_safety"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / "fuzz_safety.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def _step(P, V, U, dt, integrator):
    if integrator == "zoh":
        return P + V * dt + 0.5 * dt * dt * U, V + U * dt
    V = V + U * dt
    return P + V * dt, V


@pytest.mark.slow
@pytest.mark.parametrize("integrator", ["zoh", "euler"])
def test_fuzz_frame_rest_constant_velocity_obstacle(integrator):
    """One robot at rest in the frame of an obstacle moving at constant velocity (0.2 m/s,
    declared bound 0: the Obstacle default), 1 mm outside D, pushed into it at the box limit.

    Before the fix: the speed floor was 0 for a_o = 0, so at rest in the frame k = s̄(0)/0 = NaN;
    the NaN obstacle row dropped out of the QP and the exact check: −19 mm after 600 steps."""
    dt, r_o = 0.01, 0.1
    D = r_o + 0.055 + 0.03
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    c, v_o = np.zeros(2), np.array([0.2, 0.0])
    P = np.array([[D + 1e-3], [0.0]])
    V = v_o[:, None].copy()
    U = np.array([[-1.0], [0.0]])
    worst = np.inf
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for _ in range(300):
            u = f.filter(P, V, U, [Obstacle(c, v_o, r_o, accel_max=0.0)]).u
            P, V = _step(P, V, u, dt, integrator)
            c = c + v_o * dt
            worst = min(worst, float(np.hypot(*(P[:, 0] - c))) - D)
    assert worst >= -TOL, f"centre clearance {worst * 1e3:.2f} mm"


def test_fuzz_sensing_radius_pair_enters_in_violation():
    """N = 20 (sensing radius on), brake_accel = accel_max = 1, dt = 0.01 s, ZOH: two robots
    head-on at 1 m/s just outside the automatic radius, driven at each other; 18 more at rest
    far away.  The pair must keep d_min − 1 mm.

    Before the fix the radius left out the growth of the stopping balls within the step: the
    pair entered with h = −0.020 m and ended 20.0 mm inside d_min."""
    dt, n = 0.01, 20
    f = SafetyFilter(d_min=0.15, accel_max=1.0, brake_accel=1.0)
    f.barriers(n)  # set up for N robots (required_sensing_radius needs it, see below)
    V = np.zeros((2, n))
    V[0, 0], V[0, 1] = 1.0, -1.0
    R = f.required_sensing_radius(V)
    P = np.zeros((2, n))
    P[0, 0], P[0, 1] = -(R + 1e-4) / 2, (R + 1e-4) / 2
    P[0, 2:] = np.arange(n - 2) * 0.5 - 4.0
    P[1, 2:] = 5.0
    U = np.zeros((2, n))
    U[0, 0], U[0, 1] = 1.0, -1.0
    worst = np.inf
    for _ in range(150):
        u = f.filter(P, V, U).u
        P, V = _step(P, V, u, dt, "zoh")
        worst = min(worst, float(np.hypot(*(P[:, 0] - P[:, 1]))))
    assert worst >= 0.15 - TOL, f"pair distance {worst:.5f} m"


@pytest.mark.parametrize(("accel", "dt", "integrator"), [(1.0, 0.033, "euler"), (2.0, 0.05, "zoh")])
def test_fuzz_sensing_radius_pair_at_rest_defaults(accel, dt, integrator):
    """N = 20 with the defaults (only d_min, accel_max and sample_time given): two robots at rest
    on a diagonal 1e-7 m outside the automatic sensing radius, driven at each other along the box
    diagonal; 18 more at rest far away.  Measured: −4.0 mm (α = 1, Δt = 0.033, Euler — the
    Robotarium's step and update) and −18.4 mm (α = 2, Δt = 0.05, ZOH) before the fix (the
    radius at rest was d_min + 2αΔt²; the pair entered with h = −5.83αΔt²)."""
    n = 20
    f = SafetyFilter(d_min=0.15, accel_max=accel, sample_time=dt)
    f.barriers(n)
    V = np.zeros((2, n))
    R = f.required_sensing_radius(V)
    e = np.array([1.0, 1.0]) / np.sqrt(2.0)
    P = np.zeros((2, n))
    P[:, 0], P[:, 1] = -(R + 1e-7) / 2 * e, (R + 1e-7) / 2 * e
    P[0, 2:] = np.arange(n - 2) * 0.5 - 4.0
    P[1, 2:] = 5.0
    U = np.zeros((2, n))
    U[:, 0], U[:, 1] = accel, -accel
    worst = np.inf
    for _ in range(100):
        u = f.filter(P, V, U).u
        P, V = _step(P, V, u, dt, integrator)
        worst = min(worst, float(np.hypot(*(P[:, 0] - P[:, 1]))))
    assert worst >= 0.15 - TOL, f"pair distance {worst:.5f} m"


def test_fuzz_sensing_radius_default_brake_keeps_distance_on_spare_authority():
    """The same start with the default brake_accel (accel_max/2): the pair enters with h < 0 too,
    but braking harder than β recovers it (a regression guard for the geometric outcome)."""
    dt, n = 0.01, 20
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    f.barriers(n)
    V = np.zeros((2, n))
    V[0, 0], V[0, 1] = 1.0, -1.0
    R = f.required_sensing_radius(V)
    P = np.zeros((2, n))
    P[0, 0], P[0, 1] = -(R + 1e-4) / 2, (R + 1e-4) / 2
    P[0, 2:] = np.arange(n - 2) * 0.5 - 4.0
    P[1, 2:] = 5.0
    U = np.zeros((2, n))
    U[0, 0], U[0, 1] = 1.0, -1.0
    worst = np.inf
    for _ in range(300):
        u = f.filter(P, V, U).u
        P, V = _step(P, V, u, dt, "zoh")
        worst = min(worst, float(np.hypot(*(P[:, 0] - P[:, 1]))))
    assert worst >= 0.15 - TOL


def test_fuzz_robot_at_obstacle_centre_is_a_named_error():
    """Before the fix: NaN rows (0/0), silently dropped, worst_hard_h = nan, no error."""
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P = np.array([[0.0, 0.5], [0.0, 0.0]])
    V = np.array([[0.0, 0.3], [0.0, 0.0]])
    U = np.array([[0.0, 1.0], [0.0, 0.0]])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        try:
            res = f.filter(P, V, U, [Obstacle((0.5, 0.0), (0.0, 0.0), 0.1)])
        except HarnessError as exc:
            assert "obstacle" in str(exc)
            return
    assert np.isfinite(res.worst_hard_h), "no named error and a NaN barrier"


def test_fuzz_required_sensing_radius_before_first_call():
    """Before the fix: a raw AttributeError (``_brake`` is set by the per-N set-up)."""
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    V = np.array([[1.0, 0.0], [0.0, 0.0]])
    R = f.required_sensing_radius(V)
    assert R > 0.15


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="the last, partial braking step of the zero-order hold (σ < βΔt, u = −v/Δt) travels "
    "σΔt/2 but the smoothed stopping ball s(σ) is smaller for σ ≈ 0.34βΔt (by 0.168·βΔt²/2 per "
    "robot); the backup itself then fails the exact check (θ = 0) and the pair loses "
    "0.168·βΔt² = 1.05 mm at β = 2.5 m/s², Δt = 0.05 s — within the docs' bound "
    "d_min − δ/γ − 2λε, outside the 1 mm of the guarantee",
)
def test_fuzz_final_braking_step_large_beta_dt():
    """Two robots head-on exactly on their pair barrier (h = 0), speed 0.34βΔt, β = accel_max
    = brake_accel = 2.5 m/s², Δt = 0.05 s, ZOH, driven at each other: one step."""
    beta, dt, d_min = 2.5, 0.05, 0.1
    sig = 0.34 * beta * dt
    eps = beta * dt
    s = sig * sig / (2 * beta) + 0.5 * dt * (np.sqrt(sig * sig + eps * eps) - eps)
    d = d_min + 2 * s
    f = SafetyFilter(d_min=d_min, accel_max=beta, brake_accel=beta, sample_time=dt)
    P = np.array([[-d / 2, d / 2], [0.0, 0.0]])
    V = np.array([[sig, -sig], [0.0, 0.0]])
    u = f.filter(P, V, np.array([[beta, -beta], [0.0, 0.0]])).u
    P, V = _step(P, V, u, dt, "zoh")
    assert float(np.hypot(*(P[:, 0] - P[:, 1]))) >= d_min - TOL


@pytest.mark.slow
@pytest.mark.parametrize(("accel", "dt", "integrator"), [(1.0, 0.033, "euler"), (2.0, 0.05, "zoh")])
def test_fuzz_frame_sensing_radius_pair_at_rest(accel, dt, integrator):
    """The previous case in the moving-obstacle frame: one obstacle 50 m away, at rest but
    declaring a_o = 0.01 m/s² (so the frame form applies), N = 20, defaults; the pair starts at
    rest in the frame (v = κ m̂), 1e-7 m outside ``frame_sensing_radius``.  Before the fix
    (α instead of √2α in the radius): −1.8 mm (α = 1, Δt = 0.033, Euler), −9.0 mm (α = 2,
    Δt = 0.05, ZOH)."""
    from formation.safety import moving

    n, a_o, r_o = 20, 0.01, 0.1
    D = r_o + 0.055 + 0.03
    f = SafetyFilter(d_min=0.15, accel_max=accel, sample_time=dt)
    c, v_o = np.array([0.0, -50.0]), np.zeros(2)
    kappa = 2 * a_o * dt
    P = np.zeros((2, n))
    P[0, 2:] = np.arange(n - 2) * 0.5 - 4.0
    P[1, 2:] = 5.0
    e = np.array([1.0, 1.0]) / np.sqrt(2.0)

    def at_rest(P):
        dp = P - c[:, None]
        return v_o[:, None] + kappa * dp / np.hypot(dp[0], dp[1])

    for _ in range(3):  # the radius depends on the pair's own position through m̂
        V = at_rest(P)
        beta, alpha = np.full(n, accel / 2), np.full(n, accel)
        R = moving.frame_sensing_radius(P, V, c, v_o, beta, alpha, a_o, dt, 0.15, D)
        P[:, 0], P[:, 1] = -(R + 1e-7) / 2 * e, (R + 1e-7) / 2 * e
    V = at_rest(P)
    U = np.zeros((2, n))
    U[:, 0], U[:, 1] = accel, -accel
    worst = np.inf
    for _ in range(100):
        u = f.filter(P, V, U, [Obstacle(c, v_o, r_o, accel_max=a_o)]).u
        P, V = _step(P, V, u, dt, integrator)
        worst = min(worst, float(np.hypot(*(P[:, 0] - P[:, 1]))))
    assert worst >= 0.15 - TOL, f"pair distance {worst:.5f} m"


@pytest.mark.slow
def test_fuzz_small_sample_time_invariant_set_exceeds_tolerance():
    """Δt = 2 ms (a 500 Hz controller), semi-implicit Euler, defaults: two robots pushed at each
    other (nominal ±1 m/s² plus uniform noise of ±0.3 m/s², seed 0) for 3,000 steps.  Before
    the fix (δ = 1e-5 m fixed, invariant set −δ/γ = −1.67 mm here): −1.23 mm."""
    dt = 0.002
    f = SafetyFilter(d_min=0.15, accel_max=1.0, sample_time=dt)
    rng = np.random.default_rng(0)
    P = np.array([[-0.1, 0.1], [0.0, 0.0]])
    V = np.zeros((2, 2))
    worst = np.inf
    for _ in range(3000):
        U = np.array([[1.0, -1.0], [0.0, 0.0]]) + rng.uniform(-0.3, 0.3, (2, 2))
        u = f.filter(P, V, U).u
        P, V = _step(P, V, u, dt, "euler")
        worst = min(worst, float(np.hypot(*(P[:, 0] - P[:, 1]))))
    assert worst >= 0.15 - TOL, f"pair distance {worst:.5f} m"


#: Fuzz scenes (``tools/fuzz_safety.py --classes CLASS --seed S``) run here as a regression test:
#: static obstacles (overlapping ones, off-centre arenas) with lattice, contact and on-the-barrier
#: starts, both integrators; one moving obstacle pursuing the nearest robot / on a sinusoid.
#: All passed 400 steps in the fuzz run; shortened here.
REPRESENTATIVE = [
    ("static", 2002, 250),  # N 5, lattice at d_min, arena, 2 obstacles, Euler, dt 0.015
    ("static", 2009, 250),  # N 5, robots on obstacle/wall margins, ZOH, dt 0.048, brake_accel
    ("static", 2011, 250),  # N 3, at speed on their barriers, 4 obstacles, Euler, dt 0.044
    ("static", 2015, 250),  # N 5, lattice, 3 obstacles, no arena, ZOH, dt 0.041
    ("moving", 2003, 100),  # N 2, pursuing obstacle a_o 0.36, contact start, ZOH, dt 0.010
    ("moving", 2013, 100),  # N 2, sinusoid a_o 0.15, on the barrier, Euler, dt 0.018
]


@pytest.mark.slow
@pytest.mark.parametrize(("cls", "seed", "steps"), REPRESENTATIVE)
def test_fuzz_representative_scenes_hold(cls, seed, steps):
    """Every guarantee checked by the fuzzer, from the true state at every step: pairs, static
    and moving obstacle clearances, walls (−1 mm), the box, finite inputs, no exception, no
    fallback or relaxation (certified scenes), and the start inside the safe set by the
    fuzzer's own barrier formulas, which must equal the filter's worst hard h there."""
    fz = _load_fuzz()
    sc = fz.scene(seed, cls)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = fz.run_scene(sc, steps)
    assert r.error is None, r.error
    assert not r.violations, (r.violations[:3], sc.describe())
    assert r.start_h >= -1e-7  # the fuzzer's starts: inside the safe set to 0.1 µm
    assert abs(r.start_h - r.start_h_filter) <= 1e-9
    assert r.max_u_ratio <= 1.0 + 1e-9
    assert r.fallbacks == 0 and r.relaxed == 0
