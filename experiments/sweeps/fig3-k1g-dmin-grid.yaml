# A k1g x D_min grid on Fig. 3 with noise, 5 seeds a cell: which translation gain and robot-robot
# safety distance keep the run safe? (D_min >= 0.135 m, the Robotarium collision diameter.)
#   harness sweep fig3-k1g-dmin-grid               (3 x 3 x 5 = 45 runs)
description: "Fig. 3: translation gain k1g x robot-robot D_min, with noise, 5 seeds each"
experiment: fig3-obstacles-v1
noise: true
grid:
  gains.k1g: [0.005, 0.01, 0.02]
  safety.options.d_min: [0.16, 0.2, 0.24]
seeds: "0:5"
