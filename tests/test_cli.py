import subprocess
import sys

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
