id: fig2-transport-v1
description: "Fig. 2: 6 unicycles carry a 0.6 x 0.75 m ARAP sheet to a rotated, scaled rectangle (no CBFs)"
kind: robotarium
paper_figure: "Fig. 2"
seed: 0
duration_s: 165.0   # paper: snapshots at t = 0 and 165 s
dt_s: 0.033         # the Robotarium time step (paper: control step 0.033 s)
n_robots: 6
coupled: false
snapshots_s: [0.0, 165.0]
gains:  # the paper's Robotarium gains (Sect. V-B; "k1q, k2q" are k1g, k2g, errata F.9)
  k1H: 0.1
  k2H: 0.65
  k1G: 0.1
  k2G: 0.65
  alphaH: 4.0
  alphaG: 2.0
  k1s: 0.1
  k2s: 0.3
  k1g: 0.02
  k2g: 0.3
  k1theta: 0.1
  k2theta: 0.3
target:
  # "a scaled and rotated rectangle": P_d is the rest grasp layout shrunk to 0.85 x 0.75 along
  # its width/height (so the ARAP sheet sags and the shape error gamma starts > 0) and turned by
  # 90 deg (the paper does not give P_d's sides; chosen so the whole sheet stays in the arena).
  shape: null
  linear_map: [[0.0, -0.75], [0.85, 0.0]]   # R(90 deg) @ diag(0.85, 0.75)
  g_d: [-0.75, 0.15]   # paper
  s_d: 1.0             # paper
  theta_d: 0.0         # paper
initial:
  # Not given by the paper: the undeformed sheet's grasp points on the right of the arena (so the
  # transport crosses the arena, 1.7 m), every robot heading towards -x (the direction of travel).
  centroid: [0.9, -0.25]
  rotation_rad: 0.0
  heading_rad: 3.141592653589793
sheet:
  model: arap
  width_m: 0.6    # paper: 0.6 x 0.75 m
  height_m: 0.75
  nx: 13          # 5 cm spacing
  ny: 16
  # Sheet updated every 10 steps (0.33 s): the figures and the GIF use the nodes logged every 30
  # steps, and the only sheet metric here, the max edge stretch, is the same to 1e-7 as with
  # updates every 3 steps (1.1256517; ARAP warm-starts, 3 iterations per update); a node moves
  # <= 4.3 cm between two updates (the largest logged sheet_motion_m). No obstacles.
  update_every: 10
  log_every: 30   # nodes logged every ~1 s (figures, GIF); a multiple of update_every
  settle_s: 0.0   # ARAP is quasi-static: no settling needed
  options:
    # 4 corners + the midpoints of the two long (0.75 m) sides (method-notes C.2, inferred).
    grasp: corners_and_midpoints
    # sag [1/m] of the gravity-augmented ARAP (method-notes C.2 (a); not given by the paper):
    # 0.05 gives ~2-4 cm droop at rest and ~15 cm when compressed to the target, a sheet-like look.
    sag: 0.05
    iterations: 3   # warm-started local/global iterations: the min mesh-obstacle distance
                    # differs by 3e-5 m from 10 iterations, at a third of the cost
robotarium:
  projection_distance_m: 0.05   # the Robotarium default of create_si_to_uni_mapping
  angular_velocity_limit: 3.141592653589793
  # |v_si| <= 0.13 m/s: with l = 0.05 m the diffeomorphism gives wheel speeds
  # (v +- w L/2)/R <= |v_si| sqrt(1 + (L/2l)^2)/R = 1.45 |v_si|/R, so 0.13 m/s stays under the
  # 0.2 m/s (12.5 rad/s wheel) limit at any heading: no actuator-limit errors, no thresholding.
  max_speed_mps: 0.13
  unicycle_barrier: false
  physics: false
  noise: false
safety:
  enabled: false   # paper: CBFs not used in this test
obstacles: []
