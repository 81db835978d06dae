id: fig1-shape-affine-v1
description: "Fig. 1(a), second case: shape only (gamma) from an affine stretch (slow E_GH mode), mass-spring sheet"
kind: double_integrator
paper_figure: "Fig. 1(a)"
seed: 0
# Fig. 1 simulations: 10 s at the paper's control step (Sect. V-A); the paper quotes e_s at t = 10 s.
duration_s: 10.0
dt_s: 0.01
n_robots: 6
coupled: false
# Final top view (the paper's left column) plus the start.
snapshots_s: [0.0, 10.0]
# Semi-implicit Euler (v += U dt, then p += v dt): the only one of the three integrators whose
# rotation-case e_s drift has the paper's sign and size (negative, ~1e-3; method-notes E.1).
# Explicit Euler gives a positive drift, exact ZOH ~1e-5.
integrator: semi_implicit
gains:  # the paper's simulation gains (Sect. V-A)
  k1H: 0.2
  k2H: 0.5
  k1G: 0.2
  k2G: 0.5
  alphaH: 1.0
  alphaG: 10.0
  k1s: 2.0
  k2s: 4.0
  k1g: 0.2
  k2g: 1.0
  k1theta: 2.0
  k2theta: 4.0
target:
  # P_d = the sheet's rest grasp layout (the undeformed square): the target is the flat sheet.
  shape: null
  g_d: [0.0, 0.0]
  s_d: 1.0
  theta_d: 0.0
sheet:
  # Square sheet (side not given by the paper: 1 m), 11 x 11 nodes (10 cm spacing).
  model: mass_spring
  width_m: 1.0
  height_m: 1.0
  nx: 11
  ny: 11
  update_every: 1   # the sheet is stepped with the robots, every 0.01 s
  log_every: 10     # nodes logged every 0.1 s (figures only)
  # 2 s before t = 0: the grasp points move from the undeformed layout to P(0) (1 s), then hold
  # (1 s), so the sheet starts deformed as P(0) requires, sagged and at rest.
  settle_s: 2.0
  options:
    # The 6 grasp points: 4 corners + midpoints of two opposite sides (method-notes C.1).
    grasp: corners_and_midpoints
    mass: 0.025      # paper: nodal mass 0.025 kg
    damping: 0.5     # paper: 0.5 N s/m
    # "varying stiffness": read as a different stiffness in each scenario (the sheet is never
    # fed back to the controller, so it only changes how the mesh looks). This run: 300 N/m.
    stiffness: 300
    gravity: 9.81
    integrator: implicit
initial:
  # gamma only: P(0) = H'^-1 D P_db + g_d with D a 1.25/0.8 stretch, so H(0) = I, g(0) = g_d
  # (method-notes E.1). An affine start: G P_db = D P_db / h1 differs from H P_db = P_db, so the
  # shape error lies in the slow E_GH mode (pole -0.021 1/s, tau ~ 47 s): gamma falls only from
  # 0.053 to 0.035 m^2 in 10 s. Not registered (run it with
  # `harness run experiments/configs/fig1-shape-affine-v1.yaml`); fig1-shape-v1 uses a
  # non-affine start that converges within the 10 s.
  scenario: shape
  deformation: [[1.25, 0.0], [0.0, 0.8]]
