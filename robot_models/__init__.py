"""Physical models: the unicycle (GRITSbot), the double integrator and deformable sheets."""
