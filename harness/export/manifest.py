"""``MANIFEST.json`` of an export and the canonical hash of its config."""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from typing import Any

from formation.errors import ExportError

__all__ = ["canonical_config_json", "config_sha256", "sha256_text"]


def _check_json(value: Any, path: str) -> None:
    if isinstance(value, Mapping):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ExportError(f"config{path}: keys must be strings, got {k!r}")
            _check_json(v, f"{path}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_json(v, f"{path}[{i}]")
    elif isinstance(value, float):
        if not math.isfinite(value):
            raise ExportError(f"config{path}: must be finite to be exported, got {value}")
    elif not (value is None or isinstance(value, (str, bool, int))):
        raise ExportError(
            f"config{path}: must be plain JSON data (dict, list, str, number, bool, None), got "
            f"{type(value).__name__}"
        )


def canonical_config_json(config: Mapping[str, Any]) -> str:
    """The config as canonical JSON: sorted keys, no spaces, finite numbers, UTF-8 text.

    Raises
    ------
    ExportError
        If the config holds anything that is not plain JSON data (arrays, NaN, objects).
    """
    _check_json(config, "")
    return json.dumps(config, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def config_sha256(config: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of :func:`canonical_config_json` encoded as UTF-8."""
    return hashlib.sha256(canonical_config_json(config).encode("utf-8")).hexdigest()


def sha256_text(text: str) -> str:
    """SHA-256 (hex) of ``text`` encoded as UTF-8."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
