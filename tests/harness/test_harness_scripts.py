"""harness run SCRIPT.py and harness run --as-rps SCRIPT.py; the three examples, headless."""

import json
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from formation.errors import ConfigError
from harness import robotarium as harness_robotarium
from harness.cli import main
from harness.scripts import robotarium_session, rps_redirect, run_script

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

RPS_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    import rps
    import rps.robotarium as robotarium
    from rps.robotarium_abc import *
    from rps.utilities.transformations import *
    from rps.utilities.barrier_certificates import *
    from rps.utilities.misc import *
    from rps.utilities.controllers import *
    from rps.utilities.graph import cycle_GL

    N = 4
    initial_conditions = np.array([[-0.6, -0.2, 0.2, 0.6], [0.0, 0.1, -0.1, 0.0], [0.0] * 4])
    r = robotarium.Robotarium(number_of_robots=N, show_figure=True,
                              initial_conditions=initial_conditions, sim_in_real_time=True)
    si_to_uni_dyn, uni_to_si_states = create_si_to_uni_mapping()
    barrier = create_single_integrator_barrier_certificate_with_boundary()
    controller = create_si_position_controller()
    goals = np.array([[0.6, 0.2, -0.2, -0.6], [0.0, -0.1, 0.1, 0.0]])
    for _ in range(int(sys.argv[2])):
        x = r.get_poses()
        x_si = uni_to_si_states(x)
        dxi = barrier(controller(x_si, goals), x_si)
        r.set_velocities(np.arange(N), si_to_uni_dyn(dxi, x))
        r.step()
    r.axes.plot([0, 1], [0, 1])  # scripts draw on r.axes; works headless
    with open(sys.argv[1], "w") as fh:
        json.dump({
            "class_module": type(r).__module__,
            "rps_file": rps.robotarium.__file__,
            "utilities_module": create_si_to_uni_mapping.__module__,
            "physics": r.physics, "noise": r.noise is not None,
            "poses": r.get_poses().tolist(), "laplacian": cycle_GL(4).tolist(),
            "errors": r.errors,
        }, fh)
    r.call_at_scripts_end()
    """
)


@pytest.fixture
def rps_script(tmp_path):
    path = tmp_path / "experiment.py"
    path.write_text(RPS_SCRIPT)
    return path


def _report(path):
    return json.loads(Path(path).read_text())


def test_as_rps_runs_an_unmodified_rps_script_on_the_harness(rps_script, tmp_path, capsys):
    out = tmp_path / "out.json"
    code = main(["run", "--as-rps", str(rps_script), str(out), "200"])
    assert code == 0
    rep = _report(out)
    assert rep["class_module"] == "harness.robotarium"
    assert rep["rps_file"] == harness_robotarium.__file__
    assert rep["utilities_module"].startswith("harness.utilities")
    assert rep["physics"] is False and rep["noise"] is False
    assert rep["errors"]["collision"] == 0
    np.testing.assert_array_equal(rep["laplacian"][0], [2, -1, 0, -1])
    assert "##### DEBUG OUTPUT #####" in capsys.readouterr().out


def test_real_rps_wins_again_after_the_run(rps_script, tmp_path):
    import rps.robotarium as real_before  # the installed reference package

    run_script(rps_script, [str(tmp_path / "o.json"), "2"], as_rps=True)
    import rps.robotarium as real_after

    assert real_after is real_before
    assert "site-packages" in real_after.__file__ or "harness" not in real_after.__file__
    assert real_after.Robotarium is not harness_robotarium.Robotarium
    assert sys.modules["rps.robotarium"] is real_before


@pytest.mark.slow
def test_flags_reach_the_robotarium_and_seed_makes_runs_identical(rps_script, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for out in (a, b):
        assert (
            main(
                [
                    "run",
                    "--as-rps",
                    "--physics",
                    "--noise",
                    "--seed",
                    "5",
                    str(rps_script),
                    str(out),
                    "60",
                ]
            )
            == 0
        )
    ra, rb = _report(a), _report(b)
    assert ra["physics"] is True and ra["noise"] is True
    assert ra["poses"] == rb["poses"]
    c = tmp_path / "c.json"
    main(["run", "--as-rps", "--noise", "--seed", "6", str(rps_script), str(c), "60"])
    assert _report(c)["poses"] != ra["poses"]
    # the session defaults do not leak out of the run
    assert harness_robotarium._session == {"options": {}, "headless": False}


def test_without_as_rps_an_rps_import_is_refused_even_if_rps_is_installed(tmp_path):
    import importlib.util

    from harness.scripts import RpsImportError

    assert importlib.util.find_spec("rps") is not None  # the real package (test dependency)
    script = tmp_path / "plain.py"
    script.write_text(
        "import sys, rps.robotarium as rr\n"
        "r = rr.Robotarium(2, False, False)\n"
        "open(sys.argv[1], 'w').write(type(r).__module__)\n"
    )
    out = tmp_path / "real.txt"
    with pytest.raises(RpsImportError, match=r"use `harness run --as-rps plain\.py`"):
        run_script(script, [str(out)], as_rps=False)
    assert not out.exists()  # no other simulator ran


def test_unknown_rps_module_is_a_clear_error():
    with rps_redirect(), pytest.raises(ModuleNotFoundError, match="rps.utilities.nonexistent"):
        import rps.utilities.nonexistent  # noqa: F401


def test_script_options_win_over_session_defaults():
    with robotarium_session(physics=True, seed=1):
        r = harness_robotarium.Robotarium(2, False, False, physics=False)
        s = harness_robotarium.Robotarium(2, False, False)
    assert r.physics is False and s.physics is True


def test_bad_script_arguments(tmp_path, capsys):
    with pytest.raises(ConfigError, match="SCRIPT must be an existing .py file, got 'nope.py'"):
        run_script("nope.py")
    assert main(["run", "--as-rps", str(tmp_path / "missing.py")]) == 2
    assert "SCRIPT must be an existing .py file" in capsys.readouterr().err
    script = tmp_path / "s.py"
    script.write_text("raise SystemExit(3)\n")
    assert main(["run", str(script)]) == 3
    assert main(["run", "--coupled", str(script)]) == 2
    for out in (script, script / "sub"):  # an --out that is (under) a file: named error
        assert main(["run", str(script), "--out", str(out)]) == 2
        assert f"--out {str(out)!r}: " in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "argv", "check"),
    [
        ("go_to_goal_barrier.py", ["--iterations", "600", "--robots", "6"], "goals_reached"),
        # robots start up to ~1.6 m from the centroid and move at <= 0.08 m/s: gathering takes
        # more than 600 steps (20 s), so run the example's default 1000
        ("consensus_cycle.py", ["--iterations", "1000"], "spread"),
        ("leader_follower.py", ["--iterations", "500"], "gaps"),
    ],
)
def test_examples_run_headless_without_errors(name, argv, check, capsys):
    ns = run_script(EXAMPLES / name, argv)
    r = ns["r"]
    assert r._renderer is None or r._renderer.show is False
    assert r.errors["collision"] == 0 and r.errors["boundary"] == 0
    assert r.iterations == int(argv[1])
    if check == "goals_reached":
        assert ns["goals_reached"] >= 1
    elif check == "spread":
        assert ns["spread"] < 0.5  # gathered from a 2.8 × 1.6 m spread
    else:
        assert np.all(np.abs(ns["gaps"] - ns["spacing"]) < 0.1)
    assert "DEBUG OUTPUT" in capsys.readouterr().out


V2_SCRIPT = textwrap.dedent(
    """
    import numpy as np
    import rps.robotarium as robotarium
    from rps.utilities.barrier_certificates import create_uni_barrier_certificate_with_boundary
    from rps.utilities.controllers import create_pose_controller_hybrid
    from rps.utilities.misc import create_at_pose, generate_random_poses

    N = 4
    start = np.array([[-1.0, -0.4, 0.4, 1.0], [-0.5, 0.5, -0.5, 0.5], [0.0, 1.0, 2.0, 3.0]])
    r = robotarium.Robotarium(number_of_robots=N, show_figure=False, sim_in_real_time=False,
                              initial_conditions=start)
    assert generate_random_poses(N).shape == (3, N)
    goals = start[:, ::-1] * np.array([[1.0], [-1.0], [1.0]])
    controller = create_pose_controller_hybrid()
    barrier = create_uni_barrier_certificate_with_boundary()
    at_pose = create_at_pose()
    done = False
    for k in range(1500):
        x = r.get_poses()
        done, _ = at_pose(x, goals)
        if done:
            break
        r.set_velocities(np.arange(N), barrier(controller(x, goals), x))
        r.step()
    r._axes_handle.plot([0], [0])
    r.debug()
    """
)


@pytest.mark.slow
def test_as_rps_runs_a_v2_script(tmp_path, capsys):
    script = tmp_path / "v2.py"
    script.write_text(V2_SCRIPT)
    ns = run_script(script, as_rps=True, seed=1)
    assert bool(ns["done"])  # all robots reached their goal poses
    assert ns["r"].errors["collision"] == 0
    assert "real seconds when deployed on the Robotarium." in capsys.readouterr().out
