"""`harness run SCRIPT.py`: trimmed tracebacks, file:line of harness errors, the `rps` import
refused without --as-rps, and --seed reaching the script."""

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from harness.cli import main
from harness.scripts import rps_guard, run_script, script_seed_argv

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def _script(tmp_path, text, name="user.py"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def _cli(args, capsys):
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


API_MISUSE = """\
    import numpy as np
    from harness.robotarium import Robotarium

    r = Robotarium(number_of_robots=3, show_figure=False, sim_in_real_time=False)
    r.get_poses()
    r.set_velocities(np.arange(3), np.zeros((2, 4)))
    """


def test_harness_api_error_names_the_script_file_and_line(tmp_path, capsys):
    path = _script(tmp_path, API_MISUSE)
    code, _, err = _cli(["run", str(path)], capsys)
    assert code == 2
    first = err.splitlines()[0]
    assert first.startswith(f"harness run: error: {path}:6: ")
    assert "velocities" in first and "(2, 4)" in first
    assert "r.set_velocities(np.arange(3), np.zeros((2, 4)))" in err
    assert "Traceback" not in err


def test_harness_error_in_a_user_function_names_the_innermost_user_line(tmp_path, capsys):
    helper = _script(
        tmp_path,
        """\
        from harness.robotarium import Robotarium

        def build(n):
            return Robotarium(number_of_robots=n, show_figure=False)
        """,
        name="helper.py",
    )
    path = _script(tmp_path, "import helper\nhelper.build(-1)\n")
    code, _, err = _cli(["run", str(path)], capsys)
    assert code == 2
    assert err.startswith(f"harness run: error: {helper}:4 (in build): ")
    assert "number_of_robots" in err


def test_other_exceptions_show_only_the_users_frames(tmp_path, capsys):
    path = _script(
        tmp_path,
        """\
        import numpy as np

        def f(x):
            return np.linalg.inv(x)

        f(np.zeros((2, 3)))
        """,
    )
    code, _, err = _cli(["run", str(path)], capsys)
    assert code == 1
    frames = [line for line in err.splitlines() if line.strip().startswith('File "')]
    assert frames[0].strip().startswith(f'File "{path}", line 6, in <module>')
    assert f'File "{path}", line 4, in f' in frames[1]
    for line in frames:  # no frame of the harness, runpy or importlib before the user's
        assert "runpy" not in line and "harness/scripts.py" not in line
        assert "harness/cli.py" not in line and "importlib" not in line
    assert "LinAlgError" in err and "raised LinAlgError" in err.splitlines()[-1]


@pytest.mark.slow
def test_trimmed_traceback_from_a_real_subprocess(tmp_path):
    path = _script(tmp_path, "x = 1\nraise KeyError('boom')\n")
    out = subprocess.run(
        [sys.executable, "-m", "harness", "run", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 1
    assert out.stderr.startswith("Traceback (most recent call last):\n")
    assert out.stderr.count('  File "') == 1
    assert f'File "{path}", line 2, in <module>' in out.stderr


def test_an_error_before_the_script_runs_is_unchanged(tmp_path, capsys):
    code, _, err = _cli(["run", str(tmp_path / "missing.py")], capsys)
    assert code == 2 and "SCRIPT must be an existing .py file" in err


# ----------------------------------------------------------------------------- rps


@pytest.mark.parametrize(
    "line", ["import rps", "import rps.robotarium as robotarium", "from rps.utilities import misc"]
)
def test_rps_import_without_as_rps_says_to_use_as_rps(tmp_path, capsys, line):
    path = _script(tmp_path, f"import numpy\n{line}\nopen('ran.txt', 'w').write('x')\n")
    code, _, err = _cli(["run", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    assert err.startswith(f"harness run: error: {path}:2: the script imports 'rps'")
    assert "use `harness run --as-rps user.py`" in err
    assert not (tmp_path / "o" / "ran.txt").exists()


def test_the_same_rps_script_runs_with_as_rps(tmp_path, capsys):
    path = _script(
        tmp_path,
        """\
        import rps.robotarium as robotarium
        r = robotarium.Robotarium(number_of_robots=2, show_figure=False)
        r.get_poses(); r.step()
        open('ran.txt', 'w').write(type(r).__module__)
        """,
    )
    code, _, _ = _cli(["run", "--as-rps", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 0
    assert (tmp_path / "o" / "ran.txt").read_text() == "harness.robotarium"


def test_rps_guard_hides_an_imported_rps_and_puts_it_back():
    import rps  # the real package, imported before

    with rps_guard("s.py"), pytest.raises(ModuleNotFoundError, match="--as-rps s.py"):
        import rps.robotarium
    assert sys.modules["rps"] is rps
    with rps_guard(), pytest.raises(ImportError):  # the builtin a caller may catch
        import rps


def test_a_module_named_like_rps_but_different_is_not_refused(tmp_path):
    _script(tmp_path, "VALUE = 3\n", name="rpsx.py")
    path = _script(tmp_path, "import rpsx\nassert rpsx.VALUE == 3\n")
    run_script(path)


# ----------------------------------------------------------------------------- --seed


def test_seed_is_appended_only_to_a_script_that_declares_it(tmp_path):
    declares = _script(
        tmp_path,
        "import argparse\np = argparse.ArgumentParser()\n"
        "p.add_argument('--n')\np.add_argument('--seed', type=int)\n",
        "a.py",
    )
    plain = _script(tmp_path, "import sys\nprint(sys.argv)\n# p.add_argument\n", "b.py")
    mentions = _script(tmp_path, "HELP = 'run with --seed'\n", "c.py")
    assert script_seed_argv(declares, ["--n", "2"], 7) == ["--n", "2", "--seed", "7"]
    assert script_seed_argv(declares, ["--seed", "3"], 7) == ["--seed", "3"]  # the user's wins
    assert script_seed_argv(declares, ["--seed=3"], 7) == ["--seed=3"]
    assert script_seed_argv(declares, [], None) == []
    assert script_seed_argv(plain, [], 7) == []
    assert script_seed_argv(mentions, [], 7) == []


SEEDED = """\
    import argparse, json, random, sys
    import numpy as np
    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out")
    a = p.parse_args()
    before = [float(np.random.random()), random.random()]  # the harness-seeded generators
    np.random.seed(a.seed)
    json.dump({"seed": a.seed, "before": before, "after": float(np.random.random())},
              open(a.out, "w"))
    """


def test_seed_reaches_a_script_both_ways(tmp_path):
    import json

    path = _script(tmp_path, SEEDED)
    runs = {}
    for seed in (1, 2, 1):
        out = tmp_path / f"r{seed}-{len(runs)}.json"
        run_script(path, ["--out", str(out)], seed=seed)
        runs[len(runs)] = json.loads(out.read_text())
    assert runs[0]["seed"] == 1 and runs[1]["seed"] == 2
    assert runs[0]["after"] == np.random.RandomState(1).random_sample()
    assert runs[0]["before"] == runs[2]["before"] != runs[1]["before"]
    assert runs[0]["after"] == runs[2]["after"] != runs[1]["after"]


def test_go_to_goal_example_differs_between_seeds_and_repeats(tmp_path):
    argv = ["--iterations", "60", "--robots", "4"]
    poses = [
        run_script(EXAMPLES / "go_to_goal_barrier.py", argv, seed=s)["r"].get_poses()
        for s in (1, 2, 1)
    ]
    assert not np.allclose(poses[0], poses[1])
    np.testing.assert_array_equal(poses[0], poses[2])


def test_cli_seed_reaches_the_script_and_script_args_win(tmp_path, capsys):
    import json

    path = _script(tmp_path, SEEDED)
    out = tmp_path / "a.json"
    assert main(["run", str(path), "--seed", "5", "--", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["seed"] == 5
    assert main(["run", str(path), "--seed", "5", "--", "--out", str(out), "--seed", "8"]) == 0
    assert json.loads(out.read_text())["seed"] == 8
