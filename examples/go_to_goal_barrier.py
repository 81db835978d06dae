"""Go to goal with the unicycle barrier certificate (a Robotarium-style script).

N robots drive to random goal points; when all are there, new goals are drawn.  The nominal
single-integrator velocities go through the near-identity diffeomorphism to unicycle commands,
and the unicycle barrier certificate with boundary keeps the robots apart and inside the arena.

    harness run examples/go_to_goal_barrier.py --iterations 1000
    python examples/go_to_goal_barrier.py           # with a live figure
"""

import argparse

import numpy as np

from harness.robotarium import Robotarium
from harness.utilities.barrier_certificates import (
    create_unicycle_barrier_certificate_with_boundary,
)
from harness.utilities.controllers import create_si_position_controller
from harness.utilities.misc import at_position, generate_initial_conditions
from harness.utilities.transformations import create_si_to_uni_mapping

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--robots", type=int, default=10)
parser.add_argument("--iterations", type=int, default=2000)
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()

N = args.robots
rng = np.random.default_rng(args.seed)
initial_conditions = generate_initial_conditions(N, spacing=0.3, width=2.8, height=1.6, rng=rng)
r = Robotarium(
    number_of_robots=N,
    show_figure=True,
    sim_in_real_time=True,
    initial_conditions=initial_conditions,
)

si_controller = create_si_position_controller()
si_to_uni_dyn, uni_to_si_states = create_si_to_uni_mapping()
uni_barrier_cert = create_unicycle_barrier_certificate_with_boundary()

goals = generate_initial_conditions(N, spacing=0.3, width=2.8, height=1.6, rng=rng)[:2]
goals_reached = 0
for _ in range(args.iterations):
    x = r.get_poses()
    x_si = uni_to_si_states(x)
    if np.size(at_position(np.vstack((x_si, x[2])), goals, position_error=0.05)) == N:
        goals = generate_initial_conditions(N, spacing=0.3, width=2.8, height=1.6, rng=rng)[:2]
        goals_reached += 1
    dxi = si_controller(x_si, goals)
    dxu = si_to_uni_dyn(dxi, x)
    dxu = uni_barrier_cert(dxu, x)
    r.set_velocities(np.arange(N), dxu)
    r.step()

print(f"goal sets reached: {goals_reached}")
r.call_at_scripts_end()
