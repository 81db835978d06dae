"""Go to goal with the unicycle barrier certificate (a Robotarium-style script).

N robots drive to random goal points; when all are there, new goals are drawn.  The nominal
single-integrator velocities go through the near-identity diffeomorphism to unicycle commands,
and the unicycle barrier certificate with boundary keeps the robots apart and inside the arena.

Only the plain Robotarium API is used, so ``harness export`` turns it into a testbed script that
also runs on the reference ``rps``: the random draws come from numpy's global generator seeded
with ``np.random.seed`` (rps's ``generate_initial_conditions`` takes no generator), and the goal
test is written out because rps 2020's ``at_position`` raises ``NameError``.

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
from harness.utilities.misc import generate_initial_conditions
from harness.utilities.transformations import create_si_to_uni_mapping

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--robots", type=int, default=10)
parser.add_argument("--iterations", type=int, default=2000)
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()

N = args.robots
np.random.seed(args.seed)  # noqa: NPY002 - rps draws from numpy's global generator
# start 0.5 m apart: the live testbed (V2) first drives the robots there from the chargers,
# and its start-up phase takes minutes, or never ends, for starts 0.3 m apart
initial_conditions = generate_initial_conditions(N, spacing=0.5, width=2.8, height=1.6)
r = Robotarium(
    number_of_robots=N,
    show_figure=True,
    sim_in_real_time=True,
    initial_conditions=initial_conditions,
)

si_controller = create_si_position_controller()
si_to_uni_dyn, uni_to_si_states = create_si_to_uni_mapping()
uni_barrier_cert = create_unicycle_barrier_certificate_with_boundary()

goals = generate_initial_conditions(N, spacing=0.3, width=2.8, height=1.6)[:2]
goals_reached = 0
for _ in range(args.iterations):
    x = r.get_poses()
    x_si = uni_to_si_states(x)
    if np.all(np.linalg.norm(x_si - goals, axis=0) <= 0.05):  # every robot within 5 cm
        goals = generate_initial_conditions(N, spacing=0.3, width=2.8, height=1.6)[:2]
        goals_reached += 1
    dxi = si_controller(x_si, goals)
    dxu = si_to_uni_dyn(dxi, x)
    dxu = uni_barrier_cert(dxu, x)
    r.set_velocities(np.arange(N), dxu)
    r.step()

print(f"goal sets reached: {goals_reached}")
r.call_at_scripts_end()
