"""--as-rps rule sets: module namespaces, version-specific behaviour, inference, CLI selection."""

from __future__ import annotations

import inspect
import json
import sys
import textwrap
import warnings

import numpy as np
import pytest

from formation.errors import ConfigError, HarnessWarning
from harness.cli import main
from harness.scripts import legacy_numpy_names, rps_redirect, run_script
from harness.utilities import reference, versions
from harness.utilities import transformations as t

sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
import _rps_refs as refs

needs_shared = pytest.mark.skipif(not refs.have_shared(), reason="../shared/data/rps absent")
needs_pip = pytest.mark.skipif(not refs.have_pip_rps(), reason="rps 0.0.0 not installed")

_NAMES_CODE = textwrap.dedent(
    """
    import importlib, json
    mods = {MODS}
    out = {{}}
    for m in mods:
        mod = importlib.import_module(m)
        out[m] = sorted(k for k in vars(mod) if not k.startswith('_'))
    print(json.dumps(out))
    """
)


def _our_names(version):
    mods = versions.rps_modules(version)
    return {m: sorted(k for k in vars(mod) if not k.startswith("_")) for m, mod in mods.items()}


@pytest.mark.parametrize(
    "version",
    [
        pytest.param("0.0.0", marks=needs_pip),
        pytest.param("v1-master", marks=[needs_shared, pytest.mark.slow]),
        pytest.param("v2", marks=[needs_shared, pytest.mark.slow]),
    ],
)
def test_star_import_names_equal_the_real_modules(version):
    ours = _our_names(version)
    mods = [m for m in ours if m not in ("rps", "rps.utilities")]
    real = json.loads(refs.run_reference(version, _NAMES_CODE.format(MODS=mods)))
    for m in mods:
        assert ours[m] == real[m], m


def test_star_import_gives_np_and_plt_like_rps(tmp_path):
    script = tmp_path / "s.py"
    script.write_text(
        "from rps.utilities.misc import *\nfrom rps.utilities.graph import *\n"
        "import json, sys\n"
        "json.dump({'np': np.__name__, 'plt': plt.__name__, 'L': cycle_GL(4).tolist()},"
        " open(sys.argv[1], 'w'))\n"
    )
    out = tmp_path / "o.json"
    run_script(script, [str(out)], as_rps=True, rps_version="0.0.0")
    rep = json.loads(out.read_text())
    assert rep["np"] == "numpy" and rep["plt"] == "matplotlib.pyplot"
    assert rep["L"][0] == [2, -1, 0, -1]


def test_v1_names_missing_from_v2_and_back():
    v2 = versions.rps_modules("v2")
    v1 = versions.rps_modules("v1-master")
    assert not hasattr(v2["rps.utilities.graph"], "cycle_GL")
    assert hasattr(v2["rps.utilities.graph"], "cycleGL")
    assert not hasattr(v1["rps.utilities.misc"], "generate_random_poses")
    assert hasattr(v2["rps.utilities.barrier_certificates"], "_solve_qp")
    assert hasattr(v2["rps.robotarium"].Robotarium, "ENCODER_COUNTS_PER_REVOLUTION")


def test_v2_graph_parameter_names_are_n():
    g = versions.rps_modules("v2")["rps.utilities.graph"]
    for name in ("completeGL", "lineGL", "cycleGL"):
        assert list(inspect.signature(getattr(g, name)).parameters) == ["n"]
    np.testing.assert_array_equal(g.completeGL(n=3), 3 * np.eye(3) - np.ones((3, 3)))


def test_v1_backwards_motion_is_the_forward_mapping():
    rng = np.random.default_rng(3)
    dxi = rng.uniform(-0.2, 0.2, (2, 50))
    poses = np.vstack((rng.uniform(-1, 1, (2, 50)), rng.uniform(-np.pi, np.pi, 50)))
    for version in ("0.0.0", "v1-master"):
        tr = versions.rps_modules(version)["rps.utilities.transformations"]
        back = tr.create_si_to_uni_dynamics_with_backwards_motion()(dxi, poses)
        fwd = t.create_si_to_uni_dynamics()(dxi, poses)
        np.testing.assert_array_equal(back, fwd)
        # and it is not what the harness's own (reversing) mapping gives
        assert not np.allclose(
            back, t.create_si_to_uni_dynamics_with_backwards_motion()(dxi, poses)
        )


def test_hybrid_controller_defaults_and_keyword_per_version():
    c000 = versions.rps_modules("0.0.0")["rps.utilities.controllers"]
    cm = versions.rps_modules("v1-master")["rps.utilities.controllers"]
    p000 = inspect.signature(c000.create_hybrid_unicycle_pose_controller).parameters
    pm = inspect.signature(cm.create_hybrid_unicycle_pose_controller).parameters
    assert p000["position_epsilon"].default == 0.02
    assert pm["position_epsilon"].default == 0.03
    x = np.array([[0.0, 0.5], [0.0, 0.2], [0.0, 1.0]])
    g = np.array([[0.3, 0.5], [0.1, 0.2], [0.5, -1.0]])
    state = np.ones((1, 2))
    a = cm.create_hybrid_unicycle_pose_controller()(x, g, approach_state=state)
    b = c000.create_hybrid_unicycle_pose_controller()(x, g, input_approach_state=state)
    assert a.shape == b.shape == (2, 2)
    with pytest.raises(TypeError, match="approach_state"):
        cm.create_hybrid_unicycle_pose_controller()(x, g, input_approach_state=state)
    with pytest.raises(TypeError, match="input_approach_state"):
        c000.create_hybrid_unicycle_pose_controller()(x, g, approach_state=state)


@needs_shared
def test_hybrid_controller_equals_5ec16db():
    code = textwrap.dedent(
        """
        import json, numpy as np
        from rps.utilities.controllers import create_hybrid_unicycle_pose_controller as f
        rng = np.random.default_rng(5)
        x = np.vstack((rng.uniform(-1, 1, (2, 40)), rng.uniform(-3, 3, 40)))
        g = x + np.vstack((rng.uniform(-0.06, 0.06, (2, 40)), rng.uniform(-1, 1, 40)))
        print(json.dumps(f()(x, g).tolist()))
        """
    )
    real = np.array(json.loads(refs.run_reference("v1-master", code)))
    rng = np.random.default_rng(5)
    x = np.vstack((rng.uniform(-1, 1, (2, 40)), rng.uniform(-3, 3, 40)))
    g = x + np.vstack((rng.uniform(-0.06, 0.06, (2, 40)), rng.uniform(-1, 1, 40)))
    cm = versions.rps_modules("v1-master")["rps.utilities.controllers"]
    np.testing.assert_allclose(cm.create_hybrid_unicycle_pose_controller()(x, g), real, atol=1e-12)


@pytest.mark.parametrize(
    "version",
    [
        pytest.param("0.0.0", marks=needs_pip),
        pytest.param("v1-master", marks=[needs_shared, pytest.mark.slow]),
    ],
)
def test_generate_initial_conditions_equals_the_reference_for_a_seed(version):
    code = textwrap.dedent(
        """
        import json, numpy as np
        from rps.utilities.misc import generate_initial_conditions as g
        np.random.seed(11)
        a = g(7)
        b = g(5, spacing=0.2, width=2.5, height=1.5)
        print(json.dumps([a.tolist(), b.tolist()]))
        """
    )
    real = json.loads(refs.run_reference(version, code))
    misc = versions.rps_modules(version)["rps.utilities.misc"]
    state = np.random.get_state()  # noqa: NPY002 - rps draws from the global state
    try:
        np.random.seed(11)  # noqa: NPY002
        a = misc.generate_initial_conditions(7)
        b = misc.generate_initial_conditions(5, spacing=0.2, width=2.5, height=1.5)
    finally:
        np.random.set_state(state)  # noqa: NPY002
    np.testing.assert_allclose(a, real[0], atol=1e-12)
    np.testing.assert_allclose(b, real[1], atol=1e-12)


def test_the_two_v1_initial_condition_rules_differ():
    g000 = versions.rps_modules("0.0.0")["rps.utilities.misc"].generate_initial_conditions
    gmaster = versions.rps_modules("v1-master")["rps.utilities.misc"].generate_initial_conditions
    state = np.random.get_state()  # noqa: NPY002 - rps draws from the global state
    try:
        np.random.seed(2)  # noqa: NPY002
        grid = g000(5)
        np.random.seed(2)  # noqa: NPY002
        rej = gmaster(5)
    finally:
        np.random.set_state(state)  # noqa: NPY002
    # the grid puts x on multiples of the spacing from −w/2; rejection sampling does not
    assert np.allclose(((grid[0] + 1.5) / 0.3) % 1, 0, atol=1e-9) or np.allclose(
        ((grid[0] + 1.5) / 0.3) % 1, 1, atol=1e-9
    )
    assert not np.allclose(grid, rej)


@needs_shared
def test_v2_solve_qp_and_3xn_si_barriers_equal_v2():
    code = textwrap.dedent(
        """
        import json, numpy as np
        from rps.utilities import barrier_certificates as b
        rng = np.random.default_rng(8)
        x = np.vstack((rng.uniform(-1.4, 1.4, (1, 6)), rng.uniform(-0.8, 0.8, (1, 6)),
                       rng.uniform(-3, 3, (1, 6))))
        u = rng.uniform(-0.3, 0.3, (2, 6))
        A = rng.normal(size=(9, 2)); bb = np.abs(rng.normal(size=9))
        out = [b.create_si_barrier_certificate()(u, x).tolist(),
               b.create_si_barrier_certificate_with_boundary()(u, x).tolist(),
               b._solve_qp(1, u[:, :1], A, bb).tolist()]
        print(json.dumps(out))
        """
    )
    real = json.loads(refs.run_reference("v2", code))
    rng = np.random.default_rng(8)
    x = np.vstack(
        (rng.uniform(-1.4, 1.4, (1, 6)), rng.uniform(-0.8, 0.8, (1, 6)), rng.uniform(-3, 3, (1, 6)))
    )
    u = rng.uniform(-0.3, 0.3, (2, 6))
    A = rng.normal(size=(9, 2))
    bb = np.abs(rng.normal(size=9))
    bc = versions.rps_modules("v2")["rps.utilities.barrier_certificates"]
    np.testing.assert_allclose(bc.create_si_barrier_certificate()(u, x), real[0], atol=1e-9)
    np.testing.assert_allclose(
        bc.create_si_barrier_certificate_with_boundary()(u, x), real[1], atol=1e-9
    )
    np.testing.assert_allclose(bc._solve_qp(1, u[:, :1], A, bb), real[2], atol=1e-9)


def test_v2_si_barrier_accepts_3xn_with_the_harness_solver_too():
    bc = versions.rps_modules("v2", "harness")["rps.utilities.barrier_certificates"]
    x = np.array([[0.0, 0.3], [0.0, 0.0], [0.0, 1.0]])
    out = bc.create_si_barrier_certificate_with_boundary()(np.array([[0.1, -0.1], [0, 0]]), x)
    assert out.shape == (2, 2)


def test_reference_cvxopt_leaves_global_options_alone():
    from cvxopt import solvers

    before = dict(solvers.options)
    reference.v1_si_barrier()(np.array([[0.1, -0.1], [0.0, 0.0]]), np.array([[0, 0.2], [0, 0]]))
    assert dict(solvers.options) == before


@pytest.mark.parametrize(
    ("source", "version"),
    [
        ("r = robotarium.Robotarium(number_of_robots=3)\nr.debug()\n", "v2"),
        ("from rps.utilities.misc import generate_random_poses\n", "v2"),
        ("r.call_at_scripts_end()\nat_pose(x, g)\n", "v1-master"),
        ("c(x, g, input_approach_state=s)\nr.call_at_scripts_end()\n", "0.0.0"),
        ("print('hello')\n", "v1-master"),
    ],
)
def test_inference_from_names(source, version):
    got, reason = versions.infer_rps_version(source)
    assert got == version
    assert reason


def test_unknown_version_is_a_clear_error():
    with pytest.raises(ConfigError, match="--rps-version must be one of"):
        versions.rule_set("v3")
    with pytest.raises(ConfigError, match="solver"):
        versions.rps_modules("v2", "osqp")


def test_legacy_numpy_names_warn_once_and_go_away():
    had = hasattr(np, "mat")
    with legacy_numpy_names() as added:
        if not had:
            assert "mat" in added
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mat = getattr(np, "mat")  # noqa: B009 - a name NumPy 2 removed
            m1 = mat("1 2; 3 4")
            mat("1 2; 3 4")
        assert isinstance(m1, np.matrix)
        if not had:
            assert sum(issubclass(w.category, HarnessWarning) for w in caught) == 1
    assert hasattr(np, "mat") == had


def test_rps_examples_imports_resolve_to_the_scripts_folder(tmp_path):
    pkg = tmp_path / "state_estimation" / "ekf"
    pkg.mkdir(parents=True)
    (pkg / "helper.py").write_text("VALUE = 42\n")
    script = pkg / "main.py"
    script.write_text(
        "import json, sys\n"
        "from rps.examples.state_estimation.ekf.helper import VALUE\n"
        "json.dump(VALUE, open(sys.argv[1], 'w'))\n"
    )
    out = tmp_path / "o.json"
    run_script(script, [str(out)], as_rps=True, rps_version="v2")
    assert json.loads(out.read_text()) == 42
    assert "rps.examples" not in sys.modules


def test_rps_examples_missing_module_fails_clearly(tmp_path):
    script = tmp_path / "main.py"
    script.write_text("from rps.examples.nowhere.thing import X\n")
    with pytest.raises(ImportError):
        run_script(script, as_rps=True, rps_version="v2")


def test_cli_selects_and_reports_the_rule_set(tmp_path, capsys):
    script = tmp_path / "s.py"
    script.write_text(
        textwrap.dedent(
            """
            import json, sys
            import numpy as np
            import rps.robotarium as robotarium
            r = robotarium.Robotarium(number_of_robots=2, show_figure=False,
                                      initial_conditions=np.array([[0., .5], [0., 0.], [0., 0.]]),
                                      sim_in_real_time=False)
            for _ in range(3):
                r.get_poses(); r.set_velocities(np.arange(2), np.array([[0.5, 0.], [0., 0.]]))
                r.step()
            json.dump({"version": r.rps_version, "checks": r.checks, "sat": r.saturation,
                       "L": r.base_length}, open(sys.argv[1], "w"))
            """
        )
    )
    for version, checks, sat, L in (
        ("0.0.0", "2020", "v_omega", 0.105),
        ("v1-master", "master", "per_wheel", 0.105),
        ("v2", "master", "per_wheel", 0.11),
    ):
        out = tmp_path / f"{version}.json"
        code = main(
            ["run", "--as-rps", "--rps-version", version, "--skip-startup", str(script), str(out)]
        )
        assert code == 0
        rep = json.loads(out.read_text())
        assert rep == {"version": version, "checks": checks, "sat": sat, "L": L}
        assert f"rule set {version}" in capsys.readouterr().err
    out = tmp_path / "inferred.json"
    assert main(["run", "--as-rps", str(script), str(out)]) == 0
    assert "inferred" in capsys.readouterr().err
    assert json.loads(out.read_text())["version"] == "v1-master"


def test_max_steps_ends_an_endless_loop(tmp_path, capsys):
    script = tmp_path / "loop.py"
    script.write_text(
        "import numpy as np\nimport rps.robotarium as robotarium\n"
        "r = robotarium.Robotarium(number_of_robots=1, show_figure=False,"
        " initial_conditions=np.zeros((3, 1)), sim_in_real_time=True)\n"
        "while True:\n    r.get_poses(); r.step()\n"
    )
    assert main(["run", "--as-rps", "--max-steps", "50", str(script)]) == 0
    assert "max_steps=50" in capsys.readouterr().err


def test_redirect_is_undone():
    with rps_redirect("v2") as table:
        import rps.utilities.misc as m

        assert m is table["rps.utilities.misc"]
    assert "rps.utilities.misc" not in sys.modules or sys.modules["rps.utilities.misc"] is not m


_POSITIONAL = (
    "import numpy as np\nimport rps.robotarium as robotarium\n"
    "r = robotarium.Robotarium(2, False, False, np.array([[0., .5], [0., 0.], [0., 0.]]))\n"
    "r.get_poses(); r.step()\n"
)


def test_v2_construction_is_keyword_only(tmp_path):
    from harness.robotarium import KeywordOnlyError, Robotarium

    ic = np.array([[0.0, 0.5], [0.0, 0.0], [0.0, 0.0]])
    with pytest.raises(TypeError, match="keyword arguments only") as info:
        Robotarium(2, False, rps_version="v2", skip_initialization=True)
    assert isinstance(info.value, KeywordOnlyError)
    assert "number_of_robots=2, show_figure=False" in str(info.value)
    # one positional argument is enough, whatever the others
    with pytest.raises(KeywordOnlyError):
        Robotarium(2, rps_version="v2", initial_conditions=ic, skip_initialization=True)
    # by name it builds, and V2's show_figure default (False) applies
    r = Robotarium(number_of_robots=2, initial_conditions=ic, rps_version="v2", skip_startup=True)
    assert r.show_figure is False and r.rps_version == "v2"
    # the V1 rule sets and the harness's own mode keep V1's positional constructor
    for version in ("0.0.0", "v1-master", None):
        r = Robotarium(2, False, False, ic, rps_version=version)
        assert r.number_of_robots == 2 and r.show_figure is False
    assert Robotarium(number_of_robots=1, sim_in_real_time=False).show_figure is True


def test_v2_script_with_positional_construction_fails_under_as_rps(tmp_path):
    script = tmp_path / "pos.py"
    script.write_text(_POSITIONAL)
    with pytest.raises(TypeError, match="keyword arguments only"):
        run_script(script, as_rps=True, rps_version="v2", skip_startup=True)
    for version in ("0.0.0", "v1-master"):
        run_script(script, as_rps=True, rps_version=version)  # positional is V1's API


@needs_shared
def test_real_v2_rejects_positional_construction_too():
    code = textwrap.dedent(
        """
        import rps.robotarium as rr
        try:
            rr.Robotarium(2, False)
        except TypeError as e:
            print("TypeError")
        else:
            print("built")
        """
    )
    assert refs.run_reference("v2", code, 300).strip().splitlines()[-1] == "TypeError"
