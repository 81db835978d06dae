"""V2's start-up phase: seeded and reproducible, and as long as the real code's over 10 seeds."""

from __future__ import annotations

import json
import math
import random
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

#: Six robots in a crowded block: V2's start-up deadlocks and draws waypoints for thousands of
#: steps (1470-4686 on V2's own code for seeds 0-5); the 10-seed comparison uses it.
IC = np.array(
    [
        [-0.9, -0.3, 0.3, 0.9, -0.5, 0.5],
        [0.3, -0.3, 0.3, -0.3, -0.1, 0.1],
        [0.0, 1.0, 2.0, -1.0, 3.0, -2.5],
    ]
)
#: Three robots, short start-ups (seed 0: 815 steps with one deadlock waypoint; seed 2: 513
#: steps, none): what the tests that run in CI use.
EASY = np.array([[-0.6, 0.0, 0.6], [0.0, 0.2, 0.0], [0.5, -1.0, 2.0]])


@pytest.mark.slow
def test_same_seed_same_start_up():
    a = startup_phase(EASY, seed=2)
    b = startup_phase(EASY, seed=2)
    assert a.reached and a.steps == b.steps
    np.testing.assert_array_equal(a.poses, b.poses)
    # it ends at the initial conditions, by V2's at-pose test (0.05 m, 0.2 rad)
    err = a.poses - EASY
    assert np.all(np.hypot(err[0], err[1]) <= 0.05 + 0.01)
    assert np.all(np.abs(np.arctan2(np.sin(err[2]), np.cos(err[2]))) <= 0.2 + 0.05)
    assert a.duration == pytest.approx(a.steps * 0.033)
    assert simulate_startup(EASY, seed=2) == a.duration
    # another seed: other charger slots, another start-up
    c = startup_phase(EASY, seed=1)
    assert c.reached and c.steps != a.steps


def test_truncated_start_up_is_reproducible_past_a_waypoint():
    # the crowded block draws its first waypoint at step 442 (seed 0; V2's code too); stop at
    # 16 s = 485 steps
    a = startup_phase(IC, seed=0, max_time=16.0)
    b = startup_phase(IC, seed=0, max_time=16.0)
    assert not a.reached and a.duration == math.inf and a.steps == b.steps == 485
    assert a.waypoints == b.waypoints >= 1
    np.testing.assert_array_equal(a.poses, b.poses)


def test_seed_chooses_the_charger_slots():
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
    state, pystate = np.random.get_state(), random.getstate()  # noqa: NPY002
    try:
        np.random.seed(2)  # noqa: NPY002
        random.seed(2)
        r = Robotarium(
            number_of_robots=3,
            show_figure=False,
            sim_in_real_time=False,
            initial_conditions=EASY.copy(),
            rps_version="v2",
        )
        assert r.startup_steps > 100
        assert r.iterations == r.startup_steps
        assert r.checker.v2_counts()["robots_too_close"] == 0  # no checks while initialising
        x = r.get_poses()
        assert np.all(np.hypot(*(x[:2] - EASY[:2])) < 0.07)
        r.step()
        skipped = Robotarium(
            number_of_robots=3,
            show_figure=False,
            initial_conditions=EASY.copy(),
            rps_version="v2",
            skip_initialization=True,
        )
        np.testing.assert_array_equal(skipped.get_poses(), EASY)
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
    rr.time = T  # sim_in_real_time's busy-wait returns at once
    ic = np.array({ic})
    for seed in {seeds}:
        random.seed(seed); np.random.seed(seed)
        with contextlib.redirect_stdout(io.StringIO()):
            r = rr.Robotarium(number_of_robots=ic.shape[1], show_figure=False,
                              initial_conditions=ic.copy())
        print(json.dumps({{"seed": seed, "steps": r._iteration, "poses": r._poses.tolist()}}))
    """
)


def _parse_real(out: str) -> dict[int, tuple[int, np.ndarray]]:
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return {d["seed"]: (d["steps"], np.array(d["poses"])) for d in rows}


def _real_startups(ic, seeds, timeout: int) -> dict[int, tuple[int, np.ndarray]]:
    """V2's own ``initialize`` for each seed (random and np.random seeded): steps and poses."""
    return _parse_real(
        refs.run_reference("v2", _REAL.format(ic=ic.tolist(), seeds=list(seeds)), timeout)
    )


#: Seeds of the step-for-step comparison on EASY: seed 0 draws a deadlock waypoint (so the
#: sensor draws V2 makes before it matter), seed 2 none.
PARITY_SEEDS = (0, 2)


@pytest.fixture(scope="module")
def real_parity():
    return _real_startups(EASY, PARITY_SEEDS, 1800)


def _wrapped(d):
    return np.arctan2(np.sin(d), np.cos(d))


@needs_shared
@pytest.mark.slow
def test_same_steps_and_poses_as_v2(real_parity):
    """startup_phase (reference solver) against V2's own code: same steps, same poses.

    The waypoints come from the same generator as V2's per-step sensor noise; a plant that
    skipped those draws drew other waypoints from the first deadlock on (IC, seed 0: 1712 steps
    against V2's 3758); EASY's seed 0 draws one.
    """
    for seed in PARITY_SEEDS:
        ours = startup_phase(EASY, seed=seed)
        steps, poses = real_parity[seed]
        assert ours.waypoints >= (1 if seed == 0 else 0)
        assert ours.reached and ours.steps == steps, (seed, ours.steps, steps)
        d = ours.poses - poses
        d[2] = _wrapped(d[2])
        assert np.max(np.abs(d)) <= 1e-6, (seed, np.max(np.abs(d)))


@needs_shared
@pytest.mark.slow
def test_v2_robotarium_start_up_equals_v2(real_parity):
    """The harness's V2 ``Robotarium`` (what ``harness run --as-rps`` builds) against V2."""
    import contextlib
    import io

    seed = PARITY_SEEDS[0]  # with its waypoint
    state, pystate = np.random.get_state(), random.getstate()  # noqa: NPY002
    try:
        random.seed(seed)
        np.random.seed(seed)  # noqa: NPY002
        with contextlib.redirect_stdout(io.StringIO()):
            r = Robotarium(
                number_of_robots=3,
                show_figure=False,
                sim_in_real_time=False,
                initial_conditions=EASY.copy(),
                rps_version="v2",
            )
    finally:
        np.random.set_state(state)  # noqa: NPY002
        random.setstate(pystate)
    steps, poses = real_parity[seed]
    assert r.startup_steps == r.iterations == steps
    d = r.poses - poses
    d[2] = _wrapped(d[2])
    assert np.max(np.abs(d)) <= 1e-6


def test_start_up_plant_draws_v2s_sensor_noise_from_the_waypoint_generator():
    """Each start-up step draws V2's sensor noise (encoders 2×N, accelerometer, gyro and
    magnetometer 3×N each, orientation N) from the generator the waypoints come from, as V2
    draws both from NumPy's global state; so a waypoint drawn after k steps is V2's."""
    from harness.startup import _Plant

    n = 4
    rng = np.random.RandomState(11)
    plant = _Plant(charger_poses(n, random.Random(0)), rng)
    plant.set_velocities(np.arange(n), np.array([[0.1, 0.2, -0.1, 0.0], [1.0, 0.0, 2.0, -3.0]]))
    for _ in range(3):
        plant.step()
    ref = np.random.RandomState(11)
    for _ in range(3):
        for shape in ((2, n), (3, n), (3, n), (3, n), (n,)):
            ref.randn(*shape)
    assert rng.uniform() == ref.uniform()
    # the readings are the ones those draws give (gyro z = ω + noise)
    assert plant.sensors.gyros.shape == (3, n)
    assert np.all(np.abs(plant.sensors.gyros[2] - plant.dxu[1]) < 0.02)


@needs_shared
@pytest.mark.heavy
def test_duration_within_the_real_codes_range_over_10_seeds():
    """Seeds 0-9 of the crowded block: the reference solver gives V2's step counts exactly.

    The harness's own solver (piqp, the exact optimum; what ``harness export`` uses to warn
    about slow start-ups) follows other trajectories from the first QP where cvxopt's
    1e-2-tolerance answer differs, hence other deadlocks and waypoints: only its scale is
    compared.  Measured (2026-12-15): V2 1045-4686 steps (median 2211.5), the harness's solver
    1207-5447 (median 3042) — not within V2's range at seeds 3 and 6 (docs/utilities.md).
    """
    seeds = range(10)
    # V2's runs in another process while the harness's run here (two cores: half the wait)
    background = refs.Reference("v2", _REAL.format(ic=IC.tolist(), seeds=list(seeds)))
    try:
        ours = [startup_phase(IC, seed=s) for s in seeds]
        theirs = [startup_phase(IC, seed=s, solver="harness") for s in seeds]
        real = _parse_real(background.result(7200))
    finally:
        background.stop()
    real_steps = [real[s][0] for s in seeds]
    assert [r.steps for r in ours] == real_steps
    for r, s in zip(ours, seeds):
        d = r.poses - real[s][1]
        d[2] = _wrapped(d[2])
        assert np.max(np.abs(d)) <= 1e-6, (s, np.max(np.abs(d)))
    lo, hi = min(real_steps), max(real_steps)
    assert lo <= min(r.steps for r in ours) and max(r.steps for r in ours) <= hi
    assert all(r.reached for r in theirs)
    assert lo / 2 <= min(r.steps for r in theirs) and max(r.steps for r in theirs) <= 2 * hi
