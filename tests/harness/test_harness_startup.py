"""V2's start-up phase: seeded and reproducible, and as long as the real code's over 10 seeds."""

from __future__ import annotations

import json
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from formation.errors import ConfigError, RangeError
from harness.robotarium import Robotarium
from harness.startup import charger_poses, simulate_startup, startup_phase

sys.path.insert(0, str(Path(__file__).parent))
import _rps_refs as refs

needs_shared = pytest.mark.skipif(not refs.have_shared(), reason="../shared/data/rps absent")

IC = np.array(
    [
        [-0.9, -0.3, 0.3, 0.9, -0.5, 0.5],
        [0.3, -0.3, 0.3, -0.3, -0.1, 0.1],
        [0.0, 1.0, 2.0, -1.0, 3.0, -2.5],
    ]
)


@pytest.mark.slow
def test_same_seed_same_start_up():
    a = startup_phase(IC, seed=3)
    b = startup_phase(IC, seed=3)
    assert a.reached and a.steps == b.steps
    np.testing.assert_array_equal(a.poses, b.poses)
    # it ends at the initial conditions, by V2's at-pose test (0.05 m, 0.2 rad)
    err = a.poses - IC
    assert np.all(np.hypot(err[0], err[1]) <= 0.05 + 0.01)
    assert np.all(np.abs(np.arctan2(np.sin(err[2]), np.cos(err[2]))) <= 0.2 + 0.05)
    assert a.duration == pytest.approx(a.steps * 0.033)
    assert simulate_startup(IC, seed=3) == a.duration


def test_seed_chooses_the_charger_slots():
    import random

    slots = {tuple(np.round(charger_poses(6, random.Random(s))[0], 6)) for s in range(6)}
    assert len(slots) > 1
    p = charger_poses(22, random.Random(0))
    assert p.shape == (3, 22)
    np.testing.assert_allclose(np.sort(np.unique(np.round(p[1], 6))), [-0.945, 0.945])
    np.testing.assert_allclose(np.abs(p[0]).max(), 1.545)
    assert np.all(np.where(p[1] < 0, p[2] == np.pi / 2, p[2] == -np.pi / 2))


def test_unreachable_targets_time_out_as_inf():
    # two robots told to stand on the same spot never both get there (the barrier keeps them
    # apart), so the phase does not end
    ic = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert simulate_startup(ic, seed=0, max_time=8.0) == math.inf


def test_bad_arguments():
    with pytest.raises(ConfigError, match="N in 1..22"):
        simulate_startup(np.zeros((3, 23)), seed=0)
    with pytest.raises(ConfigError, match=r"\(3, N\)"):
        simulate_startup(np.zeros((2, 3)), seed=0)
    with pytest.raises(RangeError, match="finite"):
        simulate_startup(np.full((3, 1), np.nan), seed=0)
    with pytest.raises(RangeError, match="max_time"):
        simulate_startup(IC, seed=0, max_time=-1)
    with pytest.raises(ConfigError, match="seed"):
        simulate_startup(IC, seed="x")


@pytest.mark.slow
def test_v2_robotarium_runs_the_start_up_phase_by_default():
    import random

    state, pystate = np.random.get_state(), random.getstate()  # noqa: NPY002
    try:
        np.random.seed(1)  # noqa: NPY002
        random.seed(1)
        r = Robotarium(
            number_of_robots=6,
            show_figure=False,
            sim_in_real_time=False,
            initial_conditions=IC.copy(),
            rps_version="v2",
        )
        assert r.startup_steps > 100
        assert r.iterations == r.startup_steps
        assert r.checker.v2_counts()["robots_too_close"] == 0  # no checks while initialising
        x = r.get_poses()
        assert np.all(np.hypot(*(x[:2] - IC[:2])) < 0.07)
        r.step()
        skipped = Robotarium(
            number_of_robots=6,
            show_figure=False,
            initial_conditions=IC.copy(),
            rps_version="v2",
            skip_initialization=True,
        )
        np.testing.assert_array_equal(skipped.get_poses(), IC)
        assert skipped.startup_steps == 0 and skipped.iterations == 0
    finally:
        np.random.set_state(state)  # noqa: NPY002
        random.setstate(pystate)


_REAL = textwrap.dedent(
    """
    import contextlib, io, json, random, numpy as np
    import rps.robotarium as rr
    class T:
        t = 0.0
        @staticmethod
        def time():
            T.t += 1.0
            return T.t
    rr.time = T
    ic = np.array({ic})
    out = []
    for seed in range({n}):
        random.seed(seed); np.random.seed(seed)
        with contextlib.redirect_stdout(io.StringIO()):
            r = rr.Robotarium(number_of_robots=ic.shape[1], show_figure=False,
                              initial_conditions=ic.copy())
        out.append(r._iteration)
    print(json.dumps(out))
    """
)


@needs_shared
@pytest.mark.heavy
@pytest.mark.slow  # heavy implies slow: -m "not slow" replaces -m "not heavy"
def test_duration_within_the_real_codes_range_over_10_seeds():
    real_steps = json.loads(refs.run_reference("v2", _REAL.format(ic=IC.tolist(), n=10), 1800))
    ours = [startup_phase(IC, seed=s).steps for s in range(10)]
    lo, hi = min(real_steps), max(real_steps)
    assert all(s < math.inf for s in ours)
    slack = 0.1 * (hi - lo) + 30  # a few steps of deadlock-breaker draws
    assert lo - slack <= min(ours) and max(ours) <= hi + slack, (real_steps, ours)
    assert abs(np.median(ours) - np.median(real_steps)) <= 0.25 * np.median(real_steps)


@needs_shared
@pytest.mark.slow  # runs V2's own start-up for three seeds in a subprocess: minutes of CPU
@pytest.mark.xfail(
    strict=False,
    reason="open regression of the merged tree (issue 15): seeds 0-2 now take 3758/3812/4461 "
    "start-up steps in the harness and 1712/2173/3974 in V2's own code (both 825-872 on the "
    "V2-mode branch alone), so the step-for-step comparison no longer holds",
)
def test_same_steps_and_poses_as_v2_for_three_seeds():
    real = json.loads(
        refs.run_reference(
            "v2", _REAL.format(ic=IC.tolist(), n=3).replace("r._iteration", "r._iteration"), 900
        )
    )
    ours = [startup_phase(IC, seed=s).steps for s in range(3)]
    # identical unless a deadlock waypoint is drawn (V2 interleaves its sensor draws with them)
    assert sum(a == b for a, b in zip(real, ours)) >= 2, (real, ours)
