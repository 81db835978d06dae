# Fig. 3 under the harness's seeded pose and actuation noise, over 50 seeds: how often does the
# formation carry the sheet past both obstacles with no collision, boundary error or violated
# hard barrier, and how do the final errors and the minimum distances spread?
#   harness sweep fig3-noise-robustness            (~50 runs; every core)
description: "Fig. 3 robustness to measurement and actuation noise over 50 seeds"
experiment: fig3-obstacles-v1
noise: true
seeds: "0:50"
