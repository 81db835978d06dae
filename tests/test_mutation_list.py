"""tools/mutation_check.py's mutations still apply to the code: each replaced text occurs exactly
as often as the mutation expects, so a rewrite of a mutated line shows here, in CI, instead of
as a stale list the next time someone runs the (not-in-CI) mutation check."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _mutations():
    name = "_mutation_check_tool"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / "mutation_check.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # dataclasses resolve their module through sys.modules
        spec.loader.exec_module(module)
    return sys.modules[name].MUTATIONS


@pytest.mark.parametrize("mutation", _mutations(), ids=lambda m: m.name)
def test_every_mutation_applies_to_the_current_code(mutation):
    for path, old, new, count in mutation.edits:
        text = (ROOT / path).read_text(encoding="utf-8")
        assert text.count(old) == count, f"{mutation.name}: {path} has {text.count(old)} of {old!r}"
        assert old != new
    for test in mutation.tests:
        assert (ROOT / test.split("::")[0]).is_file(), f"{mutation.name}: no {test}"
