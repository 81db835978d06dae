import ast
import sys
from pathlib import Path

import numpy as np
import pytest

from experiments.config import load_config
from experiments.registry import EXPERIMENTS
from experiments.resolve import resolve_config
from experiments.runner import run_experiment
from experiments.scripts import robotarium_transport
from experiments.scripts.robotarium_transport import main, obstacle_states

ALLOWED_TOP = {"numpy", "scipy", "formation"}
ALLOWED_HARNESS = {
    "harness.robotarium",
    "harness.utilities.transformations",
    "harness.utilities.barrier_certificates",
    "harness.utilities.misc",
}


def test_testbed_script_imports_only_the_export_contract():
    tree = ast.parse(Path(robotarium_transport.__file__).read_text())
    for node in tree.body:  # module level only
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [node.module]
        else:
            continue
        for name in names:
            top = name.split(".")[0]
            ok = (
                top in sys.stdlib_module_names
                or top in ALLOWED_TOP
                or name in ALLOWED_HARNESS
                or name == "__future__"
            )
            assert ok, f"robotarium_transport imports {name!r}"


def test_script_ends_with_call_at_scripts_end():
    src = Path(robotarium_transport.__file__).read_text()
    assert "r.call_at_scripts_end()" in src


def test_obstacle_states_known_answers():
    obs = [
        {"times_s": [0.0], "points": [[0.1, 0.2]], "radius_m": 0.16},
        {"times_s": [2.0, 4.0, 8.0], "points": [[0, 0], [1, 0], [1, 2]], "radius_m": 0.2},
    ]
    c, v, r = obstacle_states(obs, 3.0)
    np.testing.assert_allclose(c, [[0.1, 0.5], [0.2, 0.0]])
    np.testing.assert_allclose(v, [[0.0, 0.5], [0.0, 0.0]])
    np.testing.assert_allclose(r, [0.16, 0.2])
    c, v, _ = obstacle_states(obs, 6.0)
    np.testing.assert_allclose(c[:, 1], [1.0, 1.0])
    np.testing.assert_allclose(v[:, 1], [0.0, 0.5])
    for t, where in ((0.0, [0, 0]), (9.0, [1, 2])):  # held before the first / after the last
        c, v, _ = obstacle_states(obs, t)
        np.testing.assert_allclose(c[:, 1], where)
        np.testing.assert_allclose(v[:, 1], [0, 0])
    # right-continuous at a waypoint: the velocity of the segment that starts there
    _, v, _ = obstacle_states(obs, 4.0)
    np.testing.assert_allclose(v[:, 1], [0.0, 0.5])


def test_waypoint_rule_has_one_implementation_for_script_and_harness():
    # the script's vectorized track_states, its per-time obstacle_states and the harness's
    # per-obstacle callables (the Robotarium's obstacles) give the same numbers, bit for bit,
    # at waypoint times, between them, before the first and after the last, and for a track
    # with one waypoint; the values are the hand-computed ones of the test above
    from experiments.runner import _obstacle_functions
    from experiments.scripts.robotarium_transport import obstacle_tracks, track_states

    obs = [
        {"times_s": [0.0], "points": [[0.1, 0.2]], "radius_m": 0.16},
        {"times_s": [2.0, 4.0, 8.0], "points": [[0, 0], [1, 0], [1, 2]], "radius_m": 0.2},
    ]
    times = [-1.0, 0.0, 2.0, 3.0, 4.0, 6.0, 8.0, 9.0] + [k * 0.033 for k in range(300)]
    c_all, v_all = track_states(obstacle_tracks(obs), times)
    assert c_all.shape == v_all.shape == (len(times), 2, 2)
    fns = [_obstacle_functions(ob) for ob in obs]
    for i, t in enumerate(times):
        c, v, _ = obstacle_states(obs, t)
        assert np.array_equal(c_all[i], c) and np.array_equal(v_all[i], v)
        for j, (pos, vel) in enumerate(fns):
            assert np.array_equal(pos(t), c[:, j]) and np.array_equal(vel(t), v[:, j])
    np.testing.assert_allclose(c_all[3], [[0.1, 0.5], [0.2, 0.0]])  # t = 3 s
    np.testing.assert_allclose(v_all[4], [[0.0, 0.0], [0.0, 0.5]])  # t = 4 s: next segment
    np.testing.assert_allclose(v_all[[0, 6, 7], :, 1], 0.0)  # held: before, at and after the end
    # tabulated at step times (the harness's Robotarium obstacles): the same answers, also
    # off the table (not a multiple of dt, beyond the last step, not finite)
    pos, vel = _obstacle_functions(obs[1], 0.033, 100)
    for t in (0.0, 0.033 * 7, 3.0, 0.033 * 100, 9.0, np.inf):
        c, v, _ = obstacle_states(obs, t)
        assert np.array_equal(pos(t), c[:, 1]) and np.array_equal(vel(t), v[:, 1])
    assert np.all(np.isnan(pos(np.nan)))


def test_main_runs_without_hooks_like_on_the_testbed():
    cfg = resolve_config(
        load_config(EXPERIMENTS["fig2-transport-v1"].config, ["duration_s=0.165"]).data
    )
    out = main(cfg)
    assert out["steps"] == 5
    assert set(out) >= {"gamma", "e_g", "e_s", "e_theta", "qp_infeasible"}


def test_harness_run_logs_obstacles_and_qp():
    res = run_experiment("fig3-obstacles-v1", overrides=["duration_s=1.0"])
    log = res.log
    n = len(log["t"])
    assert n == 31
    assert log["x"].shape == (n, 3, 4) and log["dxu"].shape == (n, 2, 4)
    assert log["qp_status"].shape == (n,)
    c, _, _ = obstacle_states(log.config["obstacles"], float(log["t"][-1]))
    np.testing.assert_allclose(log["obstacle_centers"][-1], c)
    # the Robotarium drew/checked the same obstacles as the script computed
    assert log.summary["robotarium_errors"]["obstacle"] == 0
    # fig3 updates the sheet every update_every steps, and every step after an update that
    # found it closer than full_rate_within_m to an obstacle centre (tests/experiments/
    # test_exp_sheet_schedule.py checks the rule); here it starts far from both obstacles
    sheet = log.config["sheet"]
    k = np.round(log["t_sheet_metric"] / log.config["dt_s"]).astype(int)
    d = log["sheet_obstacle_distance"]
    assert set(range(0, n, sheet["update_every"])) <= set(k.tolist())
    extra = ~np.isin(k[1:], np.arange(0, n, sheet["update_every"]))
    assert np.all(d[:-1][extra] < sheet["full_rate_within_m"])
    # the logged min distance is the node-to-centre minimum of the logged frame
    nodes = log["sheet_nodes"][0]
    c0 = log["obstacle_centers"][0]
    d = np.hypot(nodes[0][:, None] - c0[0], nodes[1][:, None] - c0[1]).min()
    assert log["sheet_obstacle_distance"][0] == pytest.approx(d, abs=1e-15)


def test_speed_saturation_keeps_commands_under_the_limit():
    res = run_experiment(
        "fig2-transport-v1", overrides=["duration_s=6", "robotarium.max_speed_mps=0.05"]
    )
    V = res.log["V"]
    assert np.max(np.linalg.norm(V, axis=1)) <= 0.05 + 1e-12
    assert np.max(np.linalg.norm(V, axis=1)) > 0.049  # the limit is reached (so it is active)


@pytest.mark.slow
def test_noise_is_seeded():
    over = ["duration_s=2", "robotarium.noise=true"]
    a = run_experiment("fig2-transport-v1", seed=3, overrides=over).log
    b = run_experiment("fig2-transport-v1", seed=3, overrides=over).log
    c = run_experiment("fig2-transport-v1", seed=4, overrides=over).log
    assert a.identical(b) == []
    assert "x" in a.identical(c)


@pytest.mark.slow
def test_hooks_solver_slot_takes_a_callable():
    import qpsolvers

    calls = []

    def solve(P, q, G, h, lb, ub):
        calls.append(G.shape)
        x = qpsolvers.solve_qp(P, q, G, h, lb=lb, ub=ub, solver="piqp")
        return x, "optimal" if x is not None else "infeasible"

    over = ["duration_s=14"]
    mine = run_experiment("fig3-obstacles-v1", overrides=over, solver=solve).log
    named = run_experiment("fig3-obstacles-v1", overrides=over).log
    assert calls, "the QP was never solved: the test would not exercise the slot"
    assert mine.solver == "solve" and named.solver == "daqp"  # fig3's configured solver
    # same QP, same solver; its settings (tolerances) differ from the named adapter, and the
    # ~1e-6 differences per solve accumulate over the active steps: 1 mm
    np.testing.assert_allclose(mine["P"], named["P"], atol=1e-3)


def test_unicycle_barrier_option_filters_the_commands(monkeypatch):
    seen = []

    def fake_certificate():
        def certificate(dxu, x):
            seen.append(dxu.shape)
            return np.zeros_like(dxu)

        return certificate

    monkeypatch.setattr(
        robotarium_transport, "create_unicycle_barrier_certificate_with_boundary", fake_certificate
    )
    over = ["duration_s=1", "robotarium.unicycle_barrier=true"]
    log = run_experiment("fig2-transport-v1", overrides=over).log
    assert seen and seen[0] == (2, 6)
    np.testing.assert_array_equal(log["x"][-1], log["x"][0])  # zero commands: nobody moved


def test_harness_obstacles_read_from_the_table_equal_the_callables():
    # the Robotarium's moving obstacles of a run read their state from the run's table at step
    # times; every state (centre, velocity, radius) is what the config's callables give, bit
    # for bit, at step times, between them, beyond the table and at non-finite times
    from experiments.runner import HarnessHooks, _obstacle_functions
    from harness.obstacles import MovingCircleObstacle

    config = resolve_config(load_config(EXPERIMENTS["fig3-obstacles-v1"].config).data)
    sheet = __import__("experiments.resolve", fromlist=["build_sheet"]).build_sheet(config)
    hooks = HarnessHooks(config, sheet, np.random.default_rng(0))
    r = hooks.make_robotarium(
        number_of_robots=4, show_figure=False, sim_in_real_time=False,
        initial_conditions=np.array(config["initial"]["poses"], dtype=float),
    )  # fmt: skip
    moving = [ob for ob in r.obstacles if isinstance(ob, MovingCircleObstacle)]
    assert len(moving) == 1
    ob = moving[0]
    n_steps = round(config["duration_s"] / config["dt_s"])
    pos, vel = _obstacle_functions(config["obstacles"][1], config["dt_s"], n_steps)
    plain = MovingCircleObstacle(ob.radius, trajectory=pos, velocity=vel)
    times = [k * 0.033 for k in range(0, n_steps + 1, 7)] + [n_steps * 0.033]
    times += [0.0165, 30.0, (n_steps + 3) * 0.033, -0.033, 1e9]
    for t in times:
        got, want = ob.state(t), plain.state(t)
        assert got[0].tobytes() == want[0].tobytes() and got[1].tobytes() == want[1].tobytes()
        assert got[2] == want[2]
    from formation.errors import NonFiniteError

    for o in (ob, plain):  # not a step time: the callables, and their validation
        with pytest.raises(NonFiniteError, match=r"trajectory\(t\) must be finite"):
            o.state(np.nan)
    # the states are fresh arrays: changing one leaves the table alone
    a = ob.state(0.33)[0]
    a[:] = 99.0
    assert ob.state(0.33)[0].tobytes() == plain.state(0.33)[0].tobytes()


def test_saturate_is_the_norm_formula_bit_for_bit():
    from experiments.scripts.robotarium_transport import _saturate

    rng = np.random.default_rng(3)
    cases = [rng.normal(scale=0.2, size=(2, 9)) for _ in range(50)]
    cases.append(
        np.array(
            [
                [0.0, -0.0, 1e-200, 1e200, 0.13, np.nextafter(0.13, 1)],
                [-0.0, 0.0, 1e-200, 1e200, 0.0, 0.0],
            ]
        )
    )
    for v in cases:
        with np.errstate(over="ignore"):
            norm = np.sqrt(np.sum(v * v, axis=0))
            want = v * np.minimum(1.0, 0.13 / np.maximum(norm, 1e-12))
            got = _saturate(v, 0.13)
        assert got.tobytes() == want.tobytes()


def test_sheet_edge_lengths_are_the_norm_of_the_edge_vectors():
    # _update_sheet's stretch metric uses norm's formula written out: the same lengths
    from experiments.runner import HarnessHooks

    config = resolve_config(load_config(EXPERIMENTS["fig3-obstacles-v1"].config).data)
    sheet = __import__("experiments.resolve", fromlist=["build_sheet"]).build_sheet(config)
    hooks = HarnessHooks(config, sheet, np.random.default_rng(0))
    rng = np.random.default_rng(5)
    P = np.array(config["initial"]["positions"], dtype=float)
    for k in range(4):
        hooks._update_sheet(k, k * 0.033, P + rng.normal(scale=0.01, size=P.shape))
        nodes = hooks._nodes
        e = nodes[:, sheet.mesh.edges[:, 1]] - nodes[:, sheet.mesh.edges[:, 0]]
        ell = np.linalg.norm(e, axis=0)
        want = np.max(ell / sheet.mesh.edge_lengths())
        assert hooks.sheet_metrics._cols["sheet_max_stretch"][k] == want
