"""Registered experiments: versioned ids -> (script module, YAML config).

An id names one experiment definition forever: when a config changes its results on purpose, it
gets a new version (``fig3-obstacles-v2``) and the old one stays reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml

from formation.errors import ConfigError
from formation.validation import did_you_mean

__all__ = ["CONFIG_DIR", "EXPERIMENTS", "Experiment", "get", "ids", "resolve_target"]

CONFIG_DIR = Path(__file__).resolve().parent / "configs"


@dataclass(frozen=True)
class Experiment:
    """A registered experiment: ``id``, its script module and YAML config path."""

    id: str
    script: str
    config: Path
    coupled_comparison: bool = False

    @property
    def description(self) -> str:
        """The config's one-line ``description``."""
        from experiments.config import read_config_text

        try:
            raw = yaml.safe_load(read_config_text(self.config)) or {}
        except yaml.YAMLError as exc:
            raise ConfigError(f"{self.config}: invalid YAML ({exc})") from None
        return str(raw.get("description", "")) if isinstance(raw, dict) else ""


_DI = "experiments.scripts.double_integrator_uncoupling"
_RT = "experiments.scripts.robotarium_transport"

EXPERIMENTS: dict[str, Experiment] = {
    e.id: e
    for e in (
        Experiment("fig1-shape-v1", _DI, CONFIG_DIR / "fig1-shape-v1.yaml", True),
        Experiment("fig1-translation-v1", _DI, CONFIG_DIR / "fig1-translation-v1.yaml", True),
        Experiment("fig1-rotation-v1", _DI, CONFIG_DIR / "fig1-rotation-v1.yaml", True),
        Experiment("fig1-scale-v1", _DI, CONFIG_DIR / "fig1-scale-v1.yaml", True),
        Experiment("fig2-transport-v1", _RT, CONFIG_DIR / "fig2-transport-v1.yaml"),
        Experiment("fig3-obstacles-v1", _RT, CONFIG_DIR / "fig3-obstacles-v1.yaml"),
    )
}


def ids() -> list[str]:
    """The registered ids, in the paper's order."""
    return list(EXPERIMENTS)


def get(experiment_id: str) -> Experiment:
    """The registered experiment ``experiment_id``.

    Raises
    ------
    ConfigError
        For an unknown id (with a "did you mean" hint).
    """
    try:
        return EXPERIMENTS[experiment_id]
    except KeyError:
        raise ConfigError(
            f"unknown experiment id {experiment_id!r}{did_you_mean(experiment_id, EXPERIMENTS)}; "
            f"registered: {', '.join(EXPERIMENTS)} (see `harness list`)"
        ) from None


def resolve_target(target: str | Path) -> Path:
    """The YAML config of an id or a path (``.yaml``/``.yml``).

    Raises
    ------
    ConfigError
        For an unknown id or a missing file.
    """
    text = str(target)
    if text.endswith((".yaml", ".yml")):
        path = Path(text)
        if path.is_dir():
            raise ConfigError(f"config file {text!r} is a folder; expected a YAML file")
        if not path.is_file():
            raise ConfigError(f"config file {text!r} does not exist")
        return path
    return get(text).config
