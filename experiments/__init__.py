"""The paper's experiments as Robotarium-style scripts with YAML configs, under versioned ids."""

from experiments.config import ExperimentConfig, apply_overrides, load_config, validate_config
from experiments.registry import EXPERIMENTS, Experiment, get, ids, resolve_target
from experiments.resolve import resolve_config, single_variable_start
from experiments.runner import HarnessHooks, RunResult, run_config, run_experiment

__all__ = [
    "EXPERIMENTS",
    "Experiment",
    "ExperimentConfig",
    "HarnessHooks",
    "RunResult",
    "apply_overrides",
    "get",
    "ids",
    "load_config",
    "resolve_config",
    "resolve_target",
    "run_config",
    "run_experiment",
    "single_variable_start",
    "validate_config",
]
