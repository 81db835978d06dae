"""The exact check of the backup form skips rows out of reach of any input in the box; that must
never change what the filter returns (same accept decisions, same inputs bit for bit)."""

from __future__ import annotations

import numpy as np
import pytest

from formation.safety import Obstacle, SafetyFilter
from formation.safety import backup as bk

from ._scenarios import ARENA, nominal, random_start


def _trajectory(steps, n, seed):
    """States of a random-goals run at N robots (the filtered closed loop, semi-implicit Euler)."""
    P, goals = random_start(n, seed)
    V = np.zeros_like(P)
    f = SafetyFilter(d_min=0.15, accel_max=1.0, arena=ARENA)
    obstacles = [Obstacle((0.2, -0.1), (0.0, 0.0), 0.16)]
    states = []
    for _ in range(steps):
        u = nominal(P, V, goals)
        states.append((P.copy(), V.copy(), u))
        U = f.filter(P, V, u, obstacles=obstacles).u
        V = V + 0.01 * U
        P = P + 0.01 * V
    return states, obstacles


@pytest.mark.slow
@pytest.mark.parametrize(("n", "seed"), [(30, 1), (50, 2)])
def test_skipping_rows_out_of_reach_changes_no_output(n, seed, monkeypatch):
    states, obstacles = _trajectory(120, n, seed)
    rng = np.random.default_rng(seed)

    def outputs():
        f = SafetyFilter(d_min=0.15, accel_max=1.0, arena=ARENA)
        out = []
        for P, V, u in states:
            # the recorded nominal input, and a random one anywhere in the box (more rows bind)
            for U in (u, rng.uniform(-1.0, 1.0, u.shape)):
                out.append(f.filter(P, V, U, obstacles=obstacles).u.copy())
        return out

    state = rng.bit_generator.state
    real_init = bk.ExactCheck.__init__
    skipped = []

    def counting(self, *args, **kw):
        real_init(self, *args, **kw)
        skipped.append(self._near is not None)

    monkeypatch.setattr(bk.ExactCheck, "__init__", counting)
    with_skipping = outputs()
    assert sum(skipped) > 0, "no check skipped rows: the comparison below would check nothing"
    used = []

    def full_check(self, *args, alpha=None, **kw):
        used.append(alpha is not None)
        real_init(self, *args, alpha=None, **kw)  # never skip

    monkeypatch.setattr(bk.ExactCheck, "__init__", full_check)
    rng.bit_generator.state = state
    without = outputs()
    assert any(used), "the filter never asked for row skipping: the test checks nothing"
    assert len(with_skipping) == len(without)
    for a, b in zip(with_skipping, without):
        assert a.tobytes() == b.tobytes()
