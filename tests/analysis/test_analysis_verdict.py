"""The verdict rules (analysis.verdict), from metrics documents written by hand."""

import json
import math

import pytest

from analysis.verdict import VERDICTS, verdict, verdict_line


def _v(failure=None, **metrics):
    doc = {"metrics": metrics}
    if failure is not None:
        doc["failure"] = failure
    return verdict(doc)


def test_clean_run_is_completed():
    v = _v(collisions=0, boundary_violations=0, hard_barrier_violations=0, fallback_count=0)
    assert v["verdict"] == "completed" and v["reasons"] == [] and v["line"] == "completed"


@pytest.mark.parametrize(
    "doc",
    [{}, {"metrics": None}, {"metrics": {}}, {"metrics": "garbage"}, {"metrics": {"x": 1}}],
)
def test_missing_keys_count_as_zero(doc):
    assert verdict(doc)["verdict"] == "completed"


@pytest.mark.parametrize(
    ("key", "reason"),
    [
        ("collisions", "collisions"),
        ("boundary_violations", "boundary"),
        ("hard_barrier_violations", "barrier violated"),
    ],
)
def test_each_failure_count(key, reason):
    v = _v(**{key: 1}, fallback_count=4)
    assert v["verdict"] == "failed" and v["reasons"] == [reason]
    assert v["line"] == f"failed ({reason})"
    assert v["fallback_count"] == 4  # still reported


def test_all_reasons_in_order():
    v = _v(
        failure={"type": "ValueError", "message": "x"},
        collisions=2,
        boundary_violations=1,
        hard_barrier_violations=7,
        diverged=True,
    )
    assert v["line"] == "failed (collisions, boundary, barrier violated, diverged, error)"


def test_divergence_error_is_diverged_not_error():
    v = _v(failure={"type": "DivergenceError", "message": "nan"})
    assert v["reasons"] == ["diverged"]
    assert _v(failure={"type": "RuntimeError"})["reasons"] == ["error"]


def test_fallbacks_and_relaxed():
    v = _v(fallback_count=3, worst_hard_h=0.00123456, collisions=0)
    assert v["verdict"] == "completed with fallbacks"
    assert v["line"] == "completed with 3 fallbacks (worst h = 0.00123)"
    assert _v(fallback_count=1)["line"] == "completed with 1 fallback"
    v = _v(relaxed_count=2)
    assert v["verdict"] == "completed with fallbacks"
    assert v["line"] == "completed with 0 fallbacks, 2 relaxed"
    assert v["reasons"] == ["2 relaxed cycle(s)"]


def test_qp_infeasible_count_stands_in_for_a_missing_fallback_count():
    assert _v(qp_infeasible_count=5)["fallback_count"] == 5
    # an explicit fallback_count wins, also when it is 0
    assert _v(qp_infeasible_count=5, fallback_count=0)["verdict"] == "completed"
    assert _v(qp_infeasible_count=5, fallback_count=None)["fallback_count"] == 5


@pytest.mark.parametrize("bad", [None, True, "3", math.nan, math.inf, [1]])
def test_non_counts_are_not_failures(bad):
    assert _v(collisions=bad, boundary_violations=bad)["verdict"] == "completed"


def test_negative_worst_h_is_reported_but_the_geometric_count_decides():
    # h < 0 by less than the 1 mm tolerance: a fallback run, not a failure
    v = _v(fallback_count=2, worst_hard_h=-0.0004, hard_barrier_violations=0)
    assert v["verdict"] == "completed with fallbacks" and "worst h = -0.0004" in v["line"]


def test_result_is_json_and_pure():
    doc = {"metrics": {"collisions": 1}, "failure": None}
    snapshot = json.dumps(doc)
    v = verdict(doc)
    assert json.dumps(doc) == snapshot  # the input is not modified
    assert json.loads(json.dumps(v)) == v
    assert v["verdict"] in VERDICTS
    assert verdict_line(v) == v["line"]
