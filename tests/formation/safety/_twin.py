"""The library's safety filter run beside its previous implementation, compared at every call.

``benchmarks/_baseline_safety`` is a frozen copy of the filter before its fused kernels (commit
614f3e6).  :class:`Twin` builds both from the same options, calls both on the same inputs and
checks that every decision and every logged number agrees: the input ``u``, ``status``,
``fallback``, ``theta``, ``relaxed``, the barrier values ``h``, the active rows, the worst hard
``h`` and the counters.  It returns the library's result, so a closed loop driven through it
follows the library's filter (and, as long as nothing differs, the baseline's too: both keep
their own last command, the next linearization point).
"""

from __future__ import annotations

import numpy as np

from benchmarks._baseline_safety import SafetyFilter as BaselineFilter
from formation.safety import ObstacleSet, SafetyFilter

#: largest difference allowed in u and h (the goal is bit equality; counted separately)
TOL = 1e-12


class Mismatch(AssertionError):
    pass


class Twin:
    """``SafetyFilter(**options)`` and the baseline with the same options, compared per call."""

    def __init__(self, **options):
        self.new = SafetyFilter(**options)
        # the baseline has no kernels option (it is the numpy path)
        self.old = BaselineFilter(**{k: v for k, v in options.items() if k != "kernels"})
        self.calls = 0
        self.bit_equal = 0  # calls whose u and h were bit for bit equal
        self.max_du = 0.0
        self.max_dh = 0.0
        self.statuses: dict[str, int] = {}

    def __getattr__(self, name):  # counts, events, ... of the library's filter
        return getattr(self.new, name)

    def filter(self, P, V, U_nominal, obstacles=()):
        if not isinstance(obstacles, ObstacleSet):
            obstacles = list(obstacles)
        a = self.new.filter(P, V, U_nominal, obstacles)
        b = self.old.filter(P, V, U_nominal, obstacles)
        self.compare(a, b)
        return a

    __call__ = filter

    def compare(self, a, b) -> None:
        k = self.calls
        self.calls += 1
        self.statuses[a.status] = self.statuses.get(a.status, 0) + 1

        def fail(what):
            raise Mismatch(f"call {k}: {what} (new status {a.status!r}, old {b.status!r})")

        for name in ("status", "fallback", "relaxed"):
            if getattr(a, name) != getattr(b, name):
                fail(f"{name} {getattr(a, name)!r} != {getattr(b, name)!r}")
        if a.theta != b.theta:
            fail(f"theta {a.theta!r} != {b.theta!r}")
        if a.u.shape != b.u.shape or a.h.shape != b.h.shape:
            fail(f"shapes u {a.u.shape}/{b.u.shape}, h {a.h.shape}/{b.h.shape}")
        du = float(np.abs(a.u - b.u).max()) if a.u.size else 0.0
        dh = float(np.abs(a.h - b.h).max()) if a.h.size else 0.0
        self.max_du, self.max_dh = max(self.max_du, du), max(self.max_dh, dh)
        if du > TOL:
            fail(f"|du| = {du:.3g}")
        if dh > TOL:
            fail(f"|dh| = {dh:.3g}")
        if not np.array_equal(a.active, b.active):
            fail(f"active rows {a.active.tolist()} != {b.active.tolist()}")
        if not np.array_equal(a.rows.kind_code, b.rows.kind_code) or not np.array_equal(
            a.rows.robots, b.rows.robots
        ):
            fail("row metadata differ")
        wa, wb = a.worst_hard_h, b.worst_hard_h
        if not (wa == wb or abs(wa - wb) <= TOL):
            fail(f"worst_hard_h {wa!r} != {wb!r}")
        if self.new.counts != self.old.counts:
            fail(f"counts {self.new.counts} != {self.old.counts}")
        if len(self.new.events) != len(self.old.events):
            fail("number of events")
        if np.array_equal(a.u, b.u) and np.array_equal(a.h, b.h):
            self.bit_equal += 1
