import subprocess
import sys

import pytest

from harness.cli import build_parser


def test_help_lists_every_command():
    text = build_parser().format_help()
    for command in ("run", "list", "reproduce", "regress", "export", "bench"):
        assert command in text


def test_python_dash_m_harness_help():
    out = subprocess.run(
        [sys.executable, "-m", "harness", "--help"], capture_output=True, text=True, check=True
    )
    assert "reproduce" in out.stdout


def test_options_anywhere_and_script_args_after_double_dash(monkeypatch):
    import harness.cli as cli

    seen = {}

    def handler(name):
        def fake(args):
            seen.update(vars(args), handler=name)
            return 0

        return fake

    monkeypatch.setattr(cli, "_handler", handler)
    assert cli.main(["run", "s.py", "--physics", "--seed", "2", "--", "-n", "5"]) == 0
    assert seen["handler"] == "run-script" and seen["physics"] and seen["seed"] == 2
    assert seen["script_args"] == ["-n", "5"]
    assert cli.main(["run", "fig1-scale-v1", "--as-rps"]) == 0
    assert seen["handler"] == "run-script"
    assert cli.main(["run", "fig1-scale-v1", "--seed", "4"]) == 0
    assert seen["handler"] == "run" and seen["script_args"] == []
    assert cli.main(["run", "s.py", "a.json", "200"]) == 0
    assert seen["handler"] == "run-script" and seen["script_args"] == ["a.json", "200"]
    with pytest.raises(SystemExit):
        cli.main(["run", "fig1-scale-v1", "stray"])
