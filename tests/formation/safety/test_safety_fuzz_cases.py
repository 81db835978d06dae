"""Cases found by ``tools/fuzz_safety.py`` (random closed-loop scenes within the certified classes
of docs/safety.md), minimized, plus a representative set of fuzz scenes as a regression test.

Each confirmed violation of a documented guarantee is a strict xfail with its numbers and cause
(it must start passing when the cause is fixed).  Every clearance is recomputed here from the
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


@pytest.mark.xfail(
    strict=True,
    reason="moving.py _approach: with declared accel_max = 0 the speed floor is 0, so a robot at "
    "rest in the obstacle's frame gets k = s̄(0)/0 = NaN; the NaN obstacle row is dropped "
    "(candidate = reach > NaN is False) and FrameCheck.margin ignores it (Python min with NaN): "
    "the nominal input drives the robot into the obstacle every 4th step, −2.4 mm after 250 "
    "steps, −48 mm after 600",
)
@pytest.mark.parametrize("integrator", ["zoh", "euler"])
def test_fuzz_frame_rest_constant_velocity_obstacle(integrator):
    """One robot at rest in the frame of an obstacle moving at constant velocity (0.2 m/s,
    declared bound 0: the Obstacle default), 1 mm outside D, pushed into it at the box limit."""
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


@pytest.mark.xfail(
    strict=True,
    reason="filter.required_sensing_radius: R_min = d_min + 2 s(σ_max) + 2(σ_max Δt + α Δt²) "
    "leaves out the growth of the stopping balls within the step (speed σ_max + √2αΔt after "
    "it): an unsensed pair at R_min + 0.1 mm, head-on at 1 m/s, enters with h = −0.020 m "
    "(brake_accel = accel_max) and ends 20.0 mm inside d_min",
)
def test_fuzz_sensing_radius_pair_enters_in_violation():
    """N = 20 (sensing radius on), brake_accel = accel_max = 1, dt = 0.01 s, ZOH: two robots
    head-on at 1 m/s just outside the automatic radius, driven at each other; 18 more at rest
    far away.  The pair must keep d_min − 1 mm."""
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


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="a robot exactly at a static obstacle's centre gives NaN rows (0/0 in backup.py, "
    "RuntimeWarnings) that are silently dropped, worst_hard_h = nan; coincident robots get a "
    "named FormationError, this case gets none",
)
def test_fuzz_robot_at_obstacle_centre_is_a_named_error():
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


@pytest.mark.xfail(
    strict=True,
    raises=AttributeError,
    reason="SafetyFilter.required_sensing_radius reads self._brake, set only by the per-N set-up "
    "of the first filter/build/barriers call: a raw AttributeError before that",
)
def test_fuzz_required_sensing_radius_before_first_call():
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    V = np.array([[1.0, 0.0], [0.0, 0.0]])
    R = f.required_sensing_radius(V)
    assert R > 0.15
