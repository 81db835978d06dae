"""The safety filter's default path as it was before the fast path, sub-QP and native daqp
(a frozen copy of ``formation/safety/{filter,backup,solvers}.py`` at commit cf96268), kept
only as the baseline that ``harness bench`` times beside the library's filter.  Not part of the
library; the other modules (barriers, ``_pairs``, ``problem``, ``obstacle``) are the library's.
"""

from benchmarks._baseline_safety.filter import SafetyFilter

__all__ = ["SafetyFilter"]
