id: fig3-obstacles-v1
description: "Fig. 3: 4 unicycles carry a 0.45 x 0.56 m ARAP sheet to a trapezoid around a static and a moving obstacle (CBFs)"
kind: robotarium
paper_figure: "Fig. 3"
seed: 0
duration_s: 165.0
dt_s: 0.033
n_robots: 4
coupled: false
snapshots_s: [0.0, 15.0, 22.0, 165.0]   # the paper's snapshot times
gains:  # as Fig. 2 except k1g = 0.01 (paper)
  k1H: 0.1
  k2H: 0.65
  k1G: 0.1
  k2G: 0.65
  alphaH: 4.0
  alphaG: 2.0
  k1s: 0.1
  k2s: 0.3
  k1g: 0.01
  k2g: 0.3
  k1theta: 0.1
  k2theta: 0.3
target:
  # A trapezoid (sides not given by the paper): the rest corner layout with the top side
  # (y = +0.28 m) shortened to 65 % of the 0.45 m bottom side, height kept: the sheet is compressed
  # along the top edge only, so no link is stretched beyond its rest length.
  shape: null
  taper: 0.35
  g_d: [-0.8, 0.25]   # paper
  s_d: 1.0            # paper
  theta_d: 0.0        # paper
initial:
  # Not given: the undeformed sheet on the right, robots heading towards -x.
  centroid: [0.95, -0.3]
  rotation_rad: 0.0
  heading_rad: 3.141592653589793
sheet:
  model: arap
  width_m: 0.45   # paper: 0.45 x 0.56 m, grasped at the four corners
  height_m: 0.56
  nx: 10          # 5 cm x 4 cm spacing
  ny: 15
  # The sheet is a visual/metric layer (never fed back), updated only as often as the figures
  # and metrics need: every 10 steps (0.33 s; the figures take a frame every 30 steps, so every
  # frame is an update) and at every control step while its last node-to-obstacle-centre
  # distance is below 0.30 m, so the paper's Fig. 3 metric (min node-to-obstacle distance,
  # 0.188 m) is measured at the full 0.033 s rate wherever it can be decided. Between two
  # updates 10 steps apart a node moves <= 16.4 mm (the largest logged sheet_motion_m) and an
  # obstacle <= 10 mm (0.03 m/s), so a skipped step is >= 0.27 m from every centre.
  # Measured (the same run's grasp points replayed through the sheet): min distance and max
  # stretch equal to 1e-14 to updating at every step (and to the previous update_every: 3),
  # with 1552 updates instead of 5001 (2449 with update_every: 3). The max stretch (1.2018 at
  # t = 49.9 s) falls inside the full-rate zone; with full_rate_within_m: 0.25 it would be
  # 6.7e-4 lower.
  update_every: 10
  full_rate_within_m: 0.30
  log_every: 30
  settle_s: 0.0
  options:
    grasp: corners
    sag: 0.05
    iterations: 3   # warm-started local/global iterations: the min mesh-obstacle distance
                    # differs by 3e-5 m from 10 iterations, at a third of the cost
robotarium:
  projection_distance_m: 0.05
  angular_velocity_limit: 3.141592653589793
  max_speed_mps: 0.13   # see fig2-transport-v1.yaml: no wheel over 12.5 rad/s at any heading
  unicycle_barrier: false
  physics: false
  noise: false
safety:
  enabled: true
  # D_max of each side = 1.15 x its rest length (method-notes A.5: a 1.1-1.3 stretch ratio; the
  # trapezoid only shortens sides, so the target is allowed).
  d_max_ratio: 1.15
  options:
    d_min: 0.2            # robot-robot D_min [m]: 0.135 Robotarium collision diameter + margin
    accel_max: 0.3        # alpha_i [m/s^2]: the controller needs < 0.05; 0.2 m/s stops in 0.7 s
    # Each obstacle's D_min follows its own radius r (obstacles.*.radius_m):
    # robot-obstacle D_min = r + robot_radius + obstacle_margin = r + 0.11 + 0.06 (0.33 m for
    # r = 0.16) from the controlled point; robot_radius 0.11 = the 0.05 m projection distance
    # + 0.055 m body radius + 5 mm (the body never touches the circle).
    robot_radius: 0.11
    obstacle_margin: 0.06
    # Virtual-agent-obstacle D_min = r + sheet_margin = r + 0.11 (0.27 m for r = 0.16): the ARAP
    # sheet bows out of the robots' polygon by up to ~8 cm when compressed (measured on this
    # mesh), plus 3 cm; between two agents (< 0.12 m apart) the side stays >=
    # sqrt(0.27^2 - 0.06^2) = 0.26 m from the centre.
    sheet_margin: 0.11
    virtual_agents_per_edge: 4
    arena: [-1.6, 1.6, -1.0, 1.0]
    arena_margin: 0.12    # robot body (0.105 m from the controlled point) stays inside
    collision_gain: 3.0   # epsilon(h) = 3 h ([22])
    stretch_gain: 1.0     # epsilon'(h') = h' ([22])
    # The filter's default form (docs/safety.md): discrete-time stopping-ball barriers with a
    # braking backup, sample_time = dt_s; relaxation of the soft (sheet, overstretch) rows, then
    # the brake.  The paper's continuous form stays available: cbf_form: exact (or paper_eq29),
    # solver: piqp, on_infeasible: brake.
    solver: daqp          # the default of the default form, named so the run records it
obstacles:
  # Static obstacle 0.30 m to the left of the straight centroid path at 40 % of it: the sheet
  # (half-size 0.28 m) plus D_min would overlap it, so the formation must deflect to the right;
  # off the path (not on it) so the QP slides the formation past instead of a head-on deadlock.
  # Met at t ~ 10-22 s (the paper's snapshots at 15 and 22 s).
  - name: static
    radius_m: 0.16   # paper
    times_s: [0.0]
    points: [[0.34, 0.21]]
  # Moving obstacle crossing the path downwards at x = -0.35 m at 0.03 m/s, through the region the
  # formation reaches at t ~ 30-45 s, then parked at the bottom of the arena.
  - name: moving
    radius_m: 0.16   # paper
    times_s: [0.0, 56.67]
    points: [[-0.35, 0.9], [-0.35, -0.8]]
