"""The multi-robot conflict scenarios with the filter's defaults (only d_min, accel_max, obstacles
and, for the random-goal runs, the arena given).

Noise-free runs must keep every pair ≥ d_min − 1 mm, every robot centre ≥ its obstacle's D_min −
1 mm (static obstacle; an obstacle moving within its declared acceleration bound: the issue's
(0.6 cos 0.5t, 0), and one pursuing the nearest robot at its bound), the arena margin, and no
fallback streak longer than 0.5 s; they must not raise.  Scenes the default form certifies by a
backup argument (no walls; at most one obstacle) must also need no relaxation and no fallback.
N = 50 swaps start on a larger circle (neighbours 0.25 m apart, ``_scenarios.swap_start``).
Noisy runs report their figures.  2,000 steps each here (the CI subset, one integrator per
case); the full 10,000-step matrix over both integrators is marked ``heavy``.  Every
clearance is recomputed from the true state in ``_scenarios.run``.
"""

from __future__ import annotations

import pytest

from . import _scenarios as S

TOL = 1e-3

#: Scenes the default form certifies with a backup (docs/safety.md): besides the clearances,
#: no relaxation and no fallback may occur.  The moving-obstacle scenes (one obstacle, no walls)
#: are certified in the obstacle's frame.
CERTIFIED = ("swap", "swap_static", "swap_moving", "swap_chase")

CI_CASES = [
    ("swap", 6, "zoh"),
    ("swap_static", 6, "euler"),
    ("swap_moving", 6, "zoh"),
    ("swap_chase", 6, "euler"),
    ("random", 20, "euler"),
]


def _report(label, out):
    """One line of figures (shown with ``pytest -s``; the heavy matrix's record)."""
    print(
        f"\n{label}: min pair {out.min_pair:.5f} m, obstacle {out.min_obstacle_clearance:+.5f} m,"
        f" wall {out.min_wall_clearance:+.5f} m, fallbacks {out.fallbacks}, relaxed {out.relaxed},"
        f" backtracks {out.backtracks}, streak {out.max_streak_s} s, goal error"
        f" {out.final_goal_error:.3f} m, deadlock {out.deadlock} (stalled {out.stalled_s:.1f} s),"
        f" median call {1e3 * out.median_call_s:.2f} ms"
    )


def _check(out, kind=None):
    if kind in CERTIFIED:
        assert out.relaxed == 0 and out.fallbacks == 0, out.counts
    assert out.min_pair >= S.D_MIN - TOL, f"pair distance {out.min_pair:.4f} m"
    assert out.min_obstacle_clearance >= -TOL, f"obstacle clearance {out.min_obstacle_clearance}"
    assert out.min_wall_clearance >= -TOL, f"wall clearance {out.min_wall_clearance}"
    assert out.max_streak_s <= 0.5, f"fallback streak {out.max_streak_s} s"


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "n", "integrator"), CI_CASES)
def test_safety_scenario_defaults_hold(kind, n, integrator):
    out = S.run(kind, n=n, steps=2000, integrator=integrator)
    _check(out, kind)


@pytest.mark.slow
def test_safety_scenario_fifty_robots_hold():
    out = S.run("random", n=50, steps=2000, integrator="zoh")
    _check(out)


@pytest.mark.slow
@pytest.mark.parametrize(("kind", "n"), [("swap", 6), ("random", 20)])
def test_safety_scenario_with_noise_runs_and_reports(kind, n):
    out = S.run(kind, n=n, steps=2000, integrator="euler", noise=True)
    print(
        f"{kind} N={n} noise: min pair {out.min_pair:.4f} m, wall {out.min_wall_clearance:.4f} m,"
        f" fallbacks {out.fallbacks}, relaxed {out.relaxed}, streak {out.max_streak_s} s"
    )
    # σ = 2 mm measurement noise: figures reported, not held to d_min (measured, 2,000 steps:
    # swap 0.1489 m, 20 robots 0.1238 m); the robots' bodies (2 × 0.055 m) must never touch
    assert out.min_pair > 2 * S.R_ROBOT


@pytest.mark.slow
def test_safety_scenario_symmetric_swap_deadlock_is_detected():
    """Without a tie-breaker the antipodal swap stalls at the centre: reported as a deadlock,
    with every clearance kept."""
    out = S.run("swap", n=6, steps=1500, integrator="zoh", bias=0.0)
    assert out.deadlock
    _check(out)


@pytest.mark.heavy  # and slow (tests/conftest.py marks every heavy test slow)
@pytest.mark.parametrize("integrator", ["zoh", "euler"])
@pytest.mark.parametrize(
    ("kind", "n"),
    [
        ("swap", 6),
        ("swap", 50),
        ("swap_static", 6),
        ("swap_static", 50),
        ("swap_moving", 6),
        ("swap_moving", 50),
        ("swap_chase", 6),
        ("random", 20),
        ("random", 50),
    ],
)
def test_safety_scenario_ten_thousand_steps(kind, n, integrator):
    out = S.run(kind, n=n, steps=10_000, integrator=integrator)
    _report(f"{kind} N={n} {integrator}", out)
    _check(out, kind)


@pytest.mark.heavy  # and slow (tests/conftest.py marks every heavy test slow)
@pytest.mark.parametrize("integrator", ["zoh", "euler"])
@pytest.mark.parametrize(("kind", "n"), [("swap", 6), ("random", 20), ("random", 50)])
def test_safety_scenario_ten_thousand_steps_with_noise(kind, n, integrator):
    out = S.run(kind, n=n, steps=10_000, integrator=integrator, noise=True)
    _report(f"{kind} N={n} {integrator} noise", out)
    assert out.min_pair > 2 * S.R_ROBOT
