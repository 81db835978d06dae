"""v2_names.json: every name it lists exists where it says (here and, for V1, in rps)."""

import importlib

import pytest

from harness import utilities
from harness.utilities import v2_names

MODULES = ["barrier_certificates", "controllers", "graph", "misc", "transformations"]


def test_every_listed_utility_name_exists_in_the_harness():
    names = v2_names()
    assert sorted(names["utilities"]) == MODULES
    for module, entry in names["utilities"].items():
        mod = getattr(utilities, module)
        listed = (
            list(entry["renamed"])
            + [v for v in entry["renamed"].values() if v is not None]
            + entry["unchanged"]
            + entry["v2_only"]
        )
        for name in listed:
            if name == "determine_marker_size" or name in mod.__all__:
                assert callable(getattr(mod, name)), f"{module}.{name}"
            else:
                pytest.fail(f"{module}.{name} listed in v2_names.json but not exported")


def test_every_v1_name_exists_in_the_reference_rps():
    pytest.importorskip("rps")
    for module, entry in v2_names()["utilities"].items():
        ref = importlib.import_module(f"rps.utilities.{module}")
        for name in list(entry["renamed"]) + entry["unchanged"]:
            assert hasattr(ref, name), f"rps.utilities.{module}.{name}"


def test_every_public_function_is_in_the_map():
    names = v2_names()
    for module in MODULES:
        entry = names["utilities"][module]
        listed = set(entry["renamed"]) | set(entry["unchanged"]) | set(entry["v2_only"])
        listed |= {v for v in entry["renamed"].values() if v}
        assert set(getattr(utilities, module).__all__) == listed, module


def test_returns_a_copy():
    a = v2_names()
    a["utilities"].clear()
    assert v2_names()["utilities"]
