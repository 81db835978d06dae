"""Loader of ``v2_names.json`` (the V1 → V2 name map kept as data)."""

from __future__ import annotations

import copy
import json
from functools import lru_cache
from pathlib import Path

_PATH = Path(__file__).with_name("v2_names.json")


@lru_cache(maxsize=1)
def _load() -> dict:
    with _PATH.open(encoding="utf-8") as fh:
        return json.load(fh)


def v2_names() -> dict:
    """Return (a copy of) the V1 → V2 name map; see the file's ``description`` key."""
    return copy.deepcopy(_load())
