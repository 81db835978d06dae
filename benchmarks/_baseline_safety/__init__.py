"""The safety filter as it was before the fused kernels, kept only as the baseline that
``harness bench`` times beside the library's filter and that
``tests/formation/safety/test_safety_equivalence.py`` runs beside it step by step.  Not part of
the library.

A frozen copy of ``formation/safety/{filter,backup,_pairs,_braking,moving,problem,obstacle,
collision,arena,overstretch,sheet_obstacle,velocity}.py`` and ``formation/validation.py`` at
commit 614f3e6, with the later correctness fixes applied to both sides: the sensing radius
counts the speed one step adds (442827a), and the moving obstacle's frame has no 0/0 at rest, a
NaN margin that fails and the √2 of the box in its sensing radius; a nominal input replaced by the
exact check's answer is labelled "optimal".  Shared with the library: the
QP back ends (``formation.safety.solvers``, so both sides call the same solver with the same
settings), the errors and the obstacle data classes (``Obstacle``, ``ObstacleSet``,
``obstacle_set``).
"""

from benchmarks._baseline_safety.filter import SafetyFilter

__all__ = ["SafetyFilter"]
