"""Export of plain Robotarium scripts (``harness export SCRIPT.py``) and the rps signature check."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from cvxopt import solvers

from formation.errors import ExportError
from harness.cli import main as cli_main
from harness.export import check_rps_calls, export_script, static_robot_setup

SCRIPT = '''"""Three robots turn in place for 40 steps."""
import numpy as np

import harness.robotarium as robotarium
from harness.utilities.transformations import create_si_to_uni_mapping

N = 3
x0 = np.array([[-0.5, 0.0, 0.5], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
r = robotarium.Robotarium(number_of_robots=N, show_figure=False, sim_in_real_time=False,
                          initial_conditions=np.array({ics}))
si_to_uni, uni_to_si = create_si_to_uni_mapping()
for k in range(40):
    x = r.get_poses()
    dxi = np.vstack([np.zeros(N), 0.05 * np.ones(N)])
    r.set_velocities(np.arange(N), si_to_uni(dxi, x))
    r.step()
np.save("final_poses.npy", r.get_poses())
r.call_at_scripts_end()
'''
_OK = "[[-0.5, 0.0, 0.5], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]"


def _write(tmp_path, text, name="turn.py"):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.slow
def test_plain_script_is_exported_as_it_is_and_runs_on_rps(tmp_path):
    script = _write(tmp_path, SCRIPT.format(ics=_OK))
    res = export_script(script, target="v1", out_dir=tmp_path / "out")
    m = res.manifest
    assert m["experiment"] == "turn" and m["n_robots"] == 3 and m["config_sha256"] is None
    assert [f["name"] for f in m["files"]] == ["main.py", "testbed_record.py"]
    assert m["rps_calls_checked"] >= 2
    main = res.files["main.py"]
    assert "import rps.robotarium as robotarium" in main and "CONFIG" not in main
    proc = subprocess.run(
        [sys.executable, "main.py"],
        cwd=res.out_dir,
        capture_output=True,
        text=True,
        timeout=120,
        env={"MPLBACKEND": "Agg", "PATH": "", "HOME": str(tmp_path)},
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "No errors in your simulation!" in proc.stdout
    assert (res.out_dir / "final_poses.npy").is_file()


def test_plain_script_v2(tmp_path):
    script = _write(tmp_path, SCRIPT.format(ics=_OK))
    res = export_script(script, target="v2", out_dir=tmp_path / "out")
    main = res.files["main.py"]
    assert "r.debug()" in main and "call_at_scripts_end" not in main


def test_literal_setup_is_read():
    n, poses = static_robot_setup(SCRIPT.format(ics=_OK))
    assert n == 3 and poses == [[-0.5, 0.0, 0.5], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    assert static_robot_setup("import x\nr = x.Robotarium(number_of_robots=n)\n") == (None, None)


def test_script_with_21_robots_is_refused(tmp_path):
    text = SCRIPT.format(ics=_OK).replace("N = 3", "N = 21")
    with pytest.raises(
        ExportError,
        match=r"^refusing to export: N = 21 robots, the Robotarium testbed runs 1 to 20$",
    ):
        export_script(_write(tmp_path, text), target="v1", out_dir=tmp_path / "out")


def test_script_with_colliding_start_is_refused(tmp_path):
    ics = "[[-0.5, -0.45, 0.5], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]"
    with pytest.raises(ExportError, match=r"robots 0 and 1 \(0\.050 m\) start closer"):
        export_script(_write(tmp_path, SCRIPT.format(ics=ics)), target="v1", out_dir=tmp_path / "o")


def test_harness_only_keywords_are_refused(tmp_path):
    text = SCRIPT.format(ics=_OK).replace(
        "sim_in_real_time=False,", "sim_in_real_time=False, physics=True,"
    )
    with pytest.raises(
        ExportError,
        match=r"main\.py:9: rps\.robotarium\.Robotarium\(\) on the Robotarium: got an "
        r"unexpected keyword argument 'physics'",
    ):
        export_script(_write(tmp_path, text), target="v1", out_dir=tmp_path / "out")


def test_rps_call_check_restores_cvxopt_options():
    saved = dict(solvers.options)
    try:
        solvers.options.clear()
        solvers.options["maxiters"] = 7
        src = "from rps.utilities.barrier_certificates import create_unicycle_barrier_certificate\n"
        src += "f = create_unicycle_barrier_certificate(barrier_gain=10)\n"
        assert check_rps_calls({"main.py": src}) == 1
        assert dict(solvers.options) == {"maxiters": 7}
    finally:
        solvers.options.clear()
        solvers.options.update(saved)


@pytest.mark.parametrize(
    ("module", "name", "why"),
    [
        ("misc", "at_position", r"raises NameError on rps 2020 .* or use at_pose"),
        (
            "barrier_certificates",
            "create_unicycle_differential_drive_barrier_certificate",
            r"raises NameError .* use create_unicycle_differential_drive_barrier_certificate_with",
        ),
    ],
)
def test_calls_of_functions_broken_in_rps_are_refused(module, name, why):
    # both bind to their rps signature, and both raise NameError whenever rps runs them
    args = "np.zeros((3, 1)), np.zeros((2, 1))" if name == "at_position" else ""
    src = f"import numpy as np\nfrom rps.utilities.{module} import {name}\n\n{name}({args})\n"
    with pytest.raises(
        ExportError, match=rf"main\.py:\d+: rps\.utilities\.{module}\.{name}\(\) {why}"
    ):
        check_rps_calls({"main.py": src})


def test_unknown_rps_name_is_refused():
    with pytest.raises(ExportError, match=r"main\.py:2: rps has no rps\.utilities\.misc\.nope"):
        check_rps_calls({"main.py": "from rps.utilities.misc import nope\nnope()\n"})


def test_cli_exports_a_script_and_rejects_overrides(tmp_path, capsys):
    script = _write(tmp_path, SCRIPT.format(ics=_OK))
    assert cli_main(["export", str(script), "--target", "v1", "--out", str(tmp_path / "a")]) == 0
    assert json.loads((tmp_path / "a" / "MANIFEST.json").read_text())["n_robots"] == 3
    rc = cli_main(
        ["export", str(script), "--target", "v1", "--out", str(tmp_path / "b"), "--set", "a=1"]
    )
    assert rc == 2 and "overrides apply to experiment configs" in capsys.readouterr().err


@pytest.mark.slow
def test_flat_bundle_runs_without_the_project(tmp_path):
    # dotted imports, submodule imports and relative imports inside formation all resolve to the
    # flat files; the export folder is first on sys.path, so they shadow the project's package
    text = (
        "import sys\n"
        "import numpy as np\n"
        "import formation.safety\n"
        "from formation import safety as s2, Gains\n"
        "f = formation.safety.SafetyFilter(solver='cvxopt', on_infeasible='brake')\n"
        "assert s2.SafetyFilter is formation.safety.SafetyFilter\n"
        "g = formation.Gains.paper_robotarium()\n"
        "assert isinstance(g, Gains)\n"
        "print(sorted(m for m in sys.modules if m.startswith('formation')))\n"
    )
    res = export_script(_write(tmp_path, text, "flat.py"), target="v1", out_dir=tmp_path / "o")
    proc = subprocess.run(
        [sys.executable, "-E", "-s", "main.py"],
        cwd=res.out_dir,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    loaded = eval(proc.stdout.strip().splitlines()[-1])  # a printed list of str
    assert "formation" in loaded and "formation_safety_filter" in loaded
    assert "formation.safety" not in loaded  # the project package was not used
