"""Every CLI error of the config and script paths: exit code 2 and a message naming the source."""

import subprocess
import sys
from pathlib import Path

import pytest

from experiments.registry import EXPERIMENTS
from harness.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _run(args, capsys):
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"id: caf\xe9\n", "bad.yaml: not UTF-8 text (byte 0xe9 at offset 7)"),
        (b"\x89PNG\r\n\x1a\n\x00\x00", "bad.yaml: not UTF-8 text (byte 0x89 at offset 0)"),
        (b"id: x\x00\n", "bad.yaml: not UTF-8 text (NUL byte at offset 5"),
    ],
)
def test_run_on_a_non_utf8_or_binary_config(tmp_path, capsys, data, message):
    path = tmp_path / "bad.yaml"
    path.write_bytes(data)
    code, _, err = _run(["run", str(path), "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    assert err.startswith("harness run: error: ") and message in err
    assert "Traceback" not in err and "UnicodeDecodeError" not in err


def test_export_on_a_non_utf8_config(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_bytes(b"id: caf\xe9\n")
    code, _, err = _run(
        ["export", str(path), "--target", "v1", "--out", str(tmp_path / "e")], capsys
    )
    assert code == 2 and "bad.yaml: not UTF-8 text" in err


@pytest.mark.parametrize(
    ("setting", "message"),
    [
        ("gains.k1g=abc", "--set gains.k1g=abc: expected a number, got 'abc'"),
        ("gains.k1gg=0.1", "--set gains.k1gg=0.1: unknown key (did you mean 'k1g'?)"),
        ("target.g_d=[1]", "--set target.g_d=[1]: expected 2 numbers, got 1"),
        ("obstacles.0.radius_m=1", "--set obstacles.0.radius_m=1: obstacles is an empty list"),
        ("duration_s", "--set duration_s: expected KEY=VALUE"),
        (
            "target.linear_map=[[1,1],[2,2]]",
            "--set target.linear_map=[[1,1],[2,2]]: singular matrix",
        ),
    ],
)
def test_set_errors_name_the_set_argument(tmp_path, capsys, setting, message):
    code, _, err = _run(
        ["run", "fig2-transport-v1", "--set", setting, "--out", str(tmp_path / "o")], capsys
    )
    assert code == 2
    assert f"harness run: error: {message}" in err
    assert "fig2-transport-v1.yaml" not in err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


def test_set_error_on_a_config_file_names_the_set_argument_too(tmp_path, capsys):
    path = tmp_path / "mine.yaml"
    path.write_text(EXPERIMENTS["fig1-scale-v1"].config.read_text())
    code, _, err = _run(["run", str(path), "--set", "dt_s=0", "--out", str(tmp_path / "o")], capsys)
    assert code == 2 and "harness run: error: --set dt_s=0: expected a value > 0.0" in err
    assert "mine.yaml" not in err


def test_collinear_target_shape_is_not_blamed_on_the_taper(tmp_path, capsys):
    text = EXPERIMENTS["fig2-transport-v1"].config.read_text()
    path = tmp_path / "line.yaml"
    path.write_text(text)
    shape = "[" + ",".join(f"[{0.1 * i:.1f},0]" for i in range(6)) + "]"
    code, _, err = _run(
        ["run", str(path), "--set", f"target.shape={shape}", "--set", "target.taper=0.4"], capsys
    )
    assert code == 2
    assert f"--set target.shape={shape}: degenerate target shape: the points are collinear" in err
    assert "taper" not in err.split("collinear")[0]


@pytest.mark.slow
def test_a_config_error_in_a_subprocess_has_no_traceback(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_bytes(b"\xff\xfe\x00\x01")
    out = subprocess.run(
        [sys.executable, "-m", "harness", "run", str(path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 2
    assert "bad.yaml: not UTF-8 text" in out.stderr and "Traceback" not in out.stderr
