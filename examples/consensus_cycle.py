"""Consensus on a cycle graph (a Robotarium-style script).

Each robot moves towards the sum of its neighbours' relative positions on a cycle graph
(ẋ_i = Σ_j (x_j − x_i)), so all robots rendezvous; the single-integrator barrier certificate
keeps them apart while they gather, and the diffeomorphism turns the velocities into unicycle
commands.  Plain Robotarium API only (seeded through ``np.random.seed``: rps's
``generate_initial_conditions`` takes no generator), so it exports and runs on the reference rps.

    harness run examples/consensus_cycle.py --iterations 600
"""

import argparse

import numpy as np

from harness.robotarium import Robotarium
from harness.utilities.barrier_certificates import create_single_integrator_barrier_certificate
from harness.utilities.graph import cycle_GL, topological_neighbors
from harness.utilities.misc import generate_initial_conditions
from harness.utilities.transformations import create_si_to_uni_mapping

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--robots", type=int, default=8)
parser.add_argument("--iterations", type=int, default=1000)
parser.add_argument("--seed", type=int, default=1)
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

L = cycle_GL(N)
neighbours = [topological_neighbors(L, i) for i in range(N)]
si_barrier_cert = create_single_integrator_barrier_certificate()
si_to_uni_dyn, uni_to_si_states = create_si_to_uni_mapping()

for _ in range(args.iterations):
    x = r.get_poses()
    x_si = uni_to_si_states(x)
    dxi = np.zeros((2, N))
    for i in range(N):
        dxi[:, i] = np.sum(x_si[:, neighbours[i]] - x_si[:, [i]], axis=1)
    # slow enough that the diffeomorphism's turn rates stay within the wheel limits
    norms = np.linalg.norm(dxi, axis=0)
    fast = norms > 0.08
    dxi[:, fast] *= 0.08 / norms[fast]
    dxi = si_barrier_cert(dxi, x_si)
    r.set_velocities(np.arange(N), si_to_uni_dyn(dxi, x))
    r.step()

x_si = uni_to_si_states(r.get_poses())
spread = np.max(np.linalg.norm(x_si - x_si.mean(axis=1, keepdims=True), axis=0))
print(f"largest distance to the centroid: {spread:.3f} m")
r.call_at_scripts_end()
