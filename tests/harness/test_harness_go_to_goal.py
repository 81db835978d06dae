"""Closed loop: 2,000 steps of go-to-goal with the unicycle barrier certificate with boundary."""

import numpy as np
import pytest

from harness.robotarium import Robotarium
from harness.utilities.barrier_certificates import (
    create_unicycle_barrier_certificate_with_boundary,
)
from harness.utilities.controllers import create_si_position_controller
from harness.utilities.misc import generate_initial_conditions
from harness.utilities.transformations import create_si_to_uni_mapping


@pytest.mark.slow
def test_2000_steps_10_robots_no_collision_no_boundary_violation():
    n = 10
    rng = np.random.default_rng(2024)
    ic = generate_initial_conditions(n, spacing=0.3, width=2.8, height=1.6, rng=rng)
    r = Robotarium(n, False, False, ic)
    controller = create_si_position_controller()
    si_to_uni_dyn, uni_to_si_states = create_si_to_uni_mapping()
    barrier = create_unicycle_barrier_certificate_with_boundary()

    def new_goals():
        # goals anywhere in the arena, up to the wall (the barrier must hold them off it)
        return np.vstack((rng.uniform(-1.6, 1.6, n), rng.uniform(-1.0, 1.0, n)))

    goals = new_goals()
    goal_sets = 0
    min_centre_distance = np.inf
    for _ in range(2000):
        x = r.get_poses()
        d = np.hypot(*(x[:2, :, None] - x[:2, None, :]))
        min_centre_distance = min(min_centre_distance, d[np.triu_indices(n, 1)].min())
        p = uni_to_si_states(x)
        if np.all(np.linalg.norm(p - goals, axis=0) < 0.1):
            goals, goal_sets = new_goals(), goal_sets + 1
        if r.iterations % 400 == 399:  # unreachable goals (in the wall margin): move on
            goals = new_goals()
        r.set_velocities(np.arange(n), barrier(si_to_uni_dyn(controller(p, goals), x), x))
        r.step()
    assert r.iterations == 2000
    assert r.errors["collision"] == 0
    assert r.errors["boundary"] == 0
    # the run was not trivial: robots travelled and came close to each other
    assert np.linalg.norm(r.poses[:2] - ic[:2], axis=0).min() > 0.1
    assert min_centre_distance < 0.25
