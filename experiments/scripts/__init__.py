"""Experiment scripts: each defines ``main(config: dict, hooks=None) -> dict``."""
