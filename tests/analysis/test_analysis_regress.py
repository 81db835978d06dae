import json

import pytest

from analysis.metrics import METRIC_NAMES
from analysis.regress import TOLERANCES, Tolerance, compare, load_golden, write_golden
from formation.errors import ConfigError


def test_every_metric_has_a_documented_tolerance():
    assert set(METRIC_NAMES) <= set(TOLERANCES)
    assert all(t.reason for t in TOLERANCES.values())


def test_within_and_outside_tolerance():
    tol = {"x": Tolerance(1e-3, 0.1, "test")}
    # allowed = 1e-3 + 0.1 * |2.0| = 0.201
    assert compare({"x": 2.2}, {"x": 2.0}, tol) == []
    bad = compare({"x": 2.21}, {"x": 2.0}, tol)
    assert [m.metric for m in bad] == ["x"]
    assert "allowed |diff| <= 0.201" in str(bad[0])


def test_counts_are_exact():
    assert compare({"collisions": 0}, {"collisions": 0}) == []
    assert [m.metric for m in compare({"collisions": 1}, {"collisions": 0})] == ["collisions"]


def test_none_matches_only_none_and_missing_keys_fail():
    assert compare({"a": None}, {"a": None}) == []
    assert len(compare({"a": None}, {"a": 0.0})) == 1
    assert len(compare({"a": 0.0}, {"a": None})) == 1
    out = compare({"a": 1.0}, {"b": 1.0})
    assert sorted(m.metric for m in out) == ["a", "b"]


def test_nan_never_matches():
    assert len(compare({"e_s_final": float("nan")}, {"e_s_final": 0.0})) == 1


def test_golden_roundtrip(tmp_path):
    path = write_golden("demo-v1", 4, {"gamma_final": 1e-20, "collisions": 0, "x": None}, tmp_path)
    doc = json.loads(path.read_text())
    assert doc["seed"] == 4 and "versions" in doc
    assert load_golden("demo-v1", tmp_path) == {"gamma_final": 1e-20, "collisions": 0, "x": None}


def test_missing_golden_says_how_to_create_it(tmp_path):
    with pytest.raises(ConfigError, match=r"regress --update"):
        load_golden("nope-v1", tmp_path)


def test_malformed_golden(tmp_path):
    (tmp_path / "bad-v1.json").write_text('{"metrics": 3}')
    with pytest.raises(ConfigError, match="'metrics' mapping"):
        load_golden("bad-v1", tmp_path)
