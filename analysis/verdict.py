"""The verdict of one run, computed from its metrics document only (a pure function).

Rules (the interface agreed for ``metrics.json``; a missing key counts as 0 / ``None``):

``"failed"``
    the Robotarium checks counted ``collisions`` > 0 or ``boundary_violations`` > 0, or a hard
    barrier's geometric clearance was violated (``hard_barrier_violations`` > 0), or the run
    diverged (a :class:`~formation.errors.DivergenceError`, or ``diverged`` true in the metrics)
    or raised (the document's ``failure`` section).
``"completed with fallbacks"``
    not failed, and the safety filter's fallback acted in some control cycle
    (``fallback_count`` > 0) or some cycle was solved by the relaxation with soft rows violated
    (``relaxed_count`` > 0). Without ``fallback_count`` (a log from before that metric existed),
    ``qp_infeasible_count`` is used: it counts the same cycles, those where the QP failed and
    the configured fallback acted.
``"completed"``
    otherwise.

:func:`verdict` returns ``{"verdict", "reasons", "fallback_count", "relaxed_count",
"worst_hard_h", "line"}``; ``line`` is the one line ``harness run`` ends with.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

__all__ = ["VERDICTS", "verdict", "verdict_line"]

VERDICTS = ("completed", "completed with fallbacks", "failed")

#: (metric, reason) of the failure rules, in the order the reasons are listed.
_FAIL_COUNTS = (
    ("collisions", "collisions"),
    ("boundary_violations", "boundary"),
    ("hard_barrier_violations", "barrier violated"),
)


def _count(metrics: Mapping[str, Any], key: str) -> int:
    """``metrics[key]`` as a count: missing, ``None`` or not a finite number -> 0."""
    value = metrics.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return 0
    if not math.isfinite(value):
        return 0
    return int(value)


def _number(metrics: Mapping[str, Any], key: str) -> float | None:
    value = metrics.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def verdict(doc: Mapping[str, Any]) -> dict[str, Any]:
    """The verdict of the metrics document ``doc`` (see the module docstring for the rules).

    ``doc`` needs no key at all: ``doc["metrics"]`` (a mapping) and ``doc["failure"]`` (a
    mapping with ``type``, written for a run that raised) are read when present.
    """
    metrics = doc.get("metrics") or {}
    if not isinstance(metrics, Mapping):
        metrics = {}
    failure = doc.get("failure")
    reasons = [reason for key, reason in _FAIL_COUNTS if _count(metrics, key) > 0]
    diverged = bool(metrics.get("diverged")) or (
        isinstance(failure, Mapping) and failure.get("type") == "DivergenceError"
    )
    if diverged:
        reasons.append("diverged")
    if failure and not (isinstance(failure, Mapping) and failure.get("type") == "DivergenceError"):
        reasons.append("error")
    if "fallback_count" in metrics and metrics["fallback_count"] is not None:
        fallbacks = _count(metrics, "fallback_count")
    else:
        fallbacks = _count(metrics, "qp_infeasible_count")
    relaxed = _count(metrics, "relaxed_count")
    if reasons:
        name = "failed"
    elif fallbacks or relaxed:
        name = "completed with fallbacks"
        if fallbacks:
            reasons.append(f"{fallbacks} fallback(s)")
        if relaxed:
            reasons.append(f"{relaxed} relaxed cycle(s)")
    else:
        name = "completed"
    out = {
        "verdict": name,
        "reasons": reasons,
        "fallback_count": fallbacks,
        "relaxed_count": relaxed,
        "worst_hard_h": _number(metrics, "worst_hard_h"),
    }
    out["line"] = verdict_line(out)
    return out


def verdict_line(v: Mapping[str, Any]) -> str:
    """One line for a verdict made by :func:`verdict`.

    ``completed``; ``completed with N fallbacks (worst h = H)`` (``fallback`` for N = 1;
    ``, M relaxed`` when the relaxation acted; no parenthesis without ``worst_hard_h``);
    ``failed (reason, ...)``.
    """
    name = v["verdict"]
    if name == "failed":
        return f"failed ({', '.join(v['reasons'])})"
    if name == "completed":
        return "completed"
    n = v["fallback_count"]
    text = f"completed with {n} fallback{'' if n == 1 else 's'}"
    if v.get("relaxed_count"):
        text += f", {v['relaxed_count']} relaxed"
    if v.get("worst_hard_h") is not None:
        text += f" (worst h = {v['worst_hard_h']:.3g})"
    return text
