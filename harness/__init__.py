"""A Robotarium-compatible experiment harness (V1 API, V2 names accepted) on a 2D pymunk arena."""
