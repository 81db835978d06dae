"""Deformable sheets driven by grasp points: mesh, mass-spring-damper (3D) and ARAP (3D)."""
