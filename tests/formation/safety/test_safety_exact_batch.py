"""Speed paths of the default (backup) form that must not change its answers: the exact check
on a stack of inputs, and the bisection decided in two batched evaluations."""

from __future__ import annotations

import numpy as np
import pytest

from formation.safety import Obstacle, SafetyFilter

from ._scenarios import ARENA, nominal, random_start


def _states(n, steps, seed, gain=1.0):
    """Closed-loop states of a random-goals run (ZOH, nominal input × ``gain``), with a static
    obstacle."""
    P, goals = random_start(n, seed)
    V = np.zeros_like(P)
    obstacles = [Obstacle((0.1, 0.05), (0.0, 0.0), 0.16)]
    f = SafetyFilter(d_min=0.15, accel_max=1.0, arena=ARENA)
    out = []
    for _ in range(steps):
        u = gain * nominal(P, V, goals)
        out.append((P.copy(), V.copy(), u))
        U = f.filter(P, V, u, obstacles).u
        P, V = P + 0.01 * V + 0.5e-4 * U, V + 0.01 * U
    return out, obstacles


@pytest.mark.parametrize(("n", "seed"), [(6, 0), (20, 3)])
def test_margin_of_a_stack_is_the_margin_of_each_input_bit_for_bit(n, seed):
    states, obstacles = _states(n, 40, seed)
    rng = np.random.default_rng(seed)
    f = SafetyFilter(d_min=0.15, accel_max=1.0, arena=ARENA)
    for P, V, u in states[::4]:
        check = f.build(P, V, u, obstacles)._check["exact"]
        Us = rng.uniform(-1.0, 1.0, (5, 2, n))
        stacked = check.margin(Us)
        assert stacked.shape == (5,)
        for k in range(5):
            assert stacked[k] == check.margin(Us[k])


def _sequential_bisection(check, Ub, U, steps=6, tol=1e-9):
    lo, hi = 0.0, 1.0
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if check.margin(Ub + mid * (U - Ub)) >= -tol:
            lo = mid
        else:
            hi = mid
    return lo


def test_batched_bisection_gives_the_sequential_theta():
    states, obstacles = _states(6, 60, 1)
    rng = np.random.default_rng(5)
    f = SafetyFilter(d_min=0.15, accel_max=1.0, arena=ARENA)
    thetas = set()
    for P, V, u in states:
        problem = f.build(P, V, u, obstacles)
        check, Ub = problem._check["exact"], problem.backup
        for _ in range(3):
            U = rng.uniform(-1.0, 1.0, P.shape)
            want = _sequential_bisection(check, Ub, U)
            assert f._bisect(problem, Ub, U) == want
            thetas.add(want)
    assert len(thetas) >= 5  # the comparison covered several outcomes, not only 0 or 1


def test_a_nominal_input_outside_the_box_or_failing_the_check_is_not_returned():
    f = SafetyFilter(d_min=0.15, accel_max=1.0)
    P = np.array([[0.0, 0.4], [0.0, 0.0]])
    V = np.array([[0.5, -0.5], [0.0, 0.0]])  # closing at 1 m/s, 0.4 m apart
    res = f.filter(P, V, np.array([[1.0, -1.0], [0.0, 0.0]]))  # keep accelerating together
    assert res.status != "nominal"
    assert np.all(res.u[0, 0] < 1.0)
    res = f.filter(np.array([[0.0, 2.0], [0.0, 0.0]]), np.zeros((2, 2)), np.full((2, 2), 1.5))
    assert res.status in ("box", "optimal")  # only the box binds: clipped, not "nominal"
    np.testing.assert_array_equal(res.u, np.ones((2, 2)))
