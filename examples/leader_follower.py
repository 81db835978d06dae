"""Leader–follower formation (a Robotarium-style script).

Robot 0 visits four waypoints; the others follow in a chain, each keeping a desired distance
to its predecessor (a distance-based formation law on the path graph), with the unicycle
barrier certificate with boundary for safety.  Plain Robotarium API only (the waypoint test is
written out: rps 2020's ``at_position`` raises ``NameError``), so it exports and runs on rps.

    harness run examples/leader_follower.py --iterations 1500
"""

import argparse

import numpy as np

from harness.robotarium import Robotarium
from harness.utilities.barrier_certificates import (
    create_unicycle_barrier_certificate_with_boundary,
)
from harness.utilities.controllers import create_si_position_controller
from harness.utilities.graph import lineGL, topological_neighbors
from harness.utilities.transformations import create_si_to_uni_mapping

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--robots", type=int, default=4)
parser.add_argument("--iterations", type=int, default=1500)
args = parser.parse_args()

N = args.robots
spacing = 0.25  # desired distance between consecutive robots [m]
# a row 0.5 m apart: the live testbed (V2) first drives the robots there from the chargers; a
# row 0.3 m apart takes its start-up phase minutes (344 s measured on the V2 code, seed 0)
initial_conditions = np.vstack((-1.0 + 0.5 * np.arange(N), np.full(N, -0.6), np.zeros(N)))
r = Robotarium(
    number_of_robots=N,
    show_figure=True,
    sim_in_real_time=True,
    initial_conditions=initial_conditions,
)

waypoints = np.array([[-1.0, 1.0, 1.0, -1.0], [0.6, 0.6, -0.6, -0.6]])
L = lineGL(N)
predecessor = [None] + [int(min(topological_neighbors(L, i))) for i in range(1, N)]
formation_gain = 10.0
leader_controller = create_si_position_controller(velocity_magnitude_limit=0.1)
si_to_uni_dyn, uni_to_si_states = create_si_to_uni_mapping()
uni_barrier_cert = create_unicycle_barrier_certificate_with_boundary()

state = 0
laps = 0
for _ in range(args.iterations):
    x = r.get_poses()
    x_si = uni_to_si_states(x)
    dxi = np.zeros((2, N))
    for i in range(1, N):
        e = x_si[:, predecessor[i]] - x_si[:, i]
        d = np.linalg.norm(e)
        dxi[:, i] = formation_gain * (d**2 - spacing**2) * e
    # followers: saturate to the speed the robots can do
    norms = np.linalg.norm(dxi, axis=0)
    fast = norms > 0.15
    dxi[:, fast] *= 0.15 / norms[fast]
    goal = waypoints[:, [state]]
    dxi[:, [0]] = leader_controller(x_si[:, [0]], goal)
    if np.linalg.norm(x_si[:, 0] - goal[:, 0]) <= 0.05:  # the leader is within 5 cm
        state = (state + 1) % waypoints.shape[1]
        laps += state == 0
    dxu = uni_barrier_cert(si_to_uni_dyn(dxi, x), x)
    r.set_velocities(np.arange(N), dxu)
    r.step()

x_si = uni_to_si_states(r.get_poses())
gaps = np.linalg.norm(np.diff(x_si, axis=1), axis=0)
print(f"waypoints reached: {4 * laps + state}, gaps to the predecessor: {np.round(gaps, 3)}")
r.call_at_scripts_end()
