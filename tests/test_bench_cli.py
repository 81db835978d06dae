"""``harness bench``: output folder, target and pass/fail per row, ``--check``."""

import json
import sys
import types
from pathlib import Path

import pytest

import benchmarks
import benchmarks.run as bench
from benchmarks._timing import row, verdict_of
from harness.cli import main


@pytest.fixture
def fake_bench(monkeypatch):
    """One benchmark module with a met target, a missed one and a row without a target."""
    module = types.ModuleType("benchmarks.bench_fake")

    def run(quick=False):
        stats = {"median_us": 10.0, "p95_us": 12.0, "n": 5}
        return [
            row("g", "met", "impl-a", stats, target_us=10.0),  # equal: met
            row("g", "missed", "impl-b", {**stats, "median_us": 10.5}, target_us=10.0),
            row("g", "untargeted", "impl-c", stats),
        ]

    module.run = run
    monkeypatch.setitem(sys.modules, "benchmarks.bench_fake", module)
    monkeypatch.setattr(bench, "discover", lambda: ["bench_fake"])
    return module


def test_rows_show_target_and_result(tmp_path, monkeypatch, fake_bench, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--quiet"]) == 0  # a missed target alone does not fail
    out = capsys.readouterr().out
    assert "| g | met | impl-a | 10.0 | 12.0 | ≤ 10 | pass |" in out
    assert "| g | missed | impl-b | 10.5 | 12.0 | ≤ 10 | FAIL |" in out
    assert "| g | untargeted | impl-c | 10.0 | 12.0 |  |  |" in out
    assert "1 of 2 target(s) met, 1 missed" in out
    (folder,) = (tmp_path / "bench-results").iterdir()  # a new folder under the cwd
    doc = json.loads((folder / "results.json").read_text())
    assert [r["result"] for r in doc["rows"]] == ["pass", "FAIL", None]
    assert doc["targets"] == 2 and doc["missed"] == 1
    assert (folder / "results.md").read_text().startswith("| group |")
    pkg = Path(benchmarks.__file__).parent
    assert not (pkg / "results.json").exists()


def test_check_exits_1_on_a_missed_target(tmp_path, fake_bench, monkeypatch):
    assert main(["bench", "--check", "--out", str(tmp_path / "a")]) == 1
    monkeypatch.setattr(
        fake_bench,
        "run",
        lambda quick=False: [row("g", "c", "i", {"median_us": 1.0, "p95_us": 2.0, "n": 1}, 5.0)],
    )
    assert main(["bench", "--check", "--out", str(tmp_path / "b")]) == 0


def test_out_refusals(tmp_path, fake_bench, capsys):
    inside = Path(benchmarks.__file__).parent / "results"
    assert main(["bench", "--out", str(inside)]) == 2
    assert "is inside the installed benchmarks package" in capsys.readouterr().err
    assert not inside.exists()
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("keep")
    assert main(["bench", "--out", str(full)]) == 2
    assert "is not empty; pass --overwrite" in capsys.readouterr().err
    assert main(["bench", "--out", str(full), "--overwrite"]) == 0
    assert sorted(p.name for p in full.iterdir()) == ["results.json", "results.md"]


def test_unknown_only(capsys):
    assert main(["bench", "--only", "nosuch"]) == 2
    assert "--only: unknown benchmark(s) ['bench_nosuch']" in capsys.readouterr().err


def test_verdict_of():
    assert verdict_of({"median_us": 3.0}) is None
    assert verdict_of({"median_us": 3.0, "target_us": None}) is None
    assert verdict_of({"median_us": 3.0, "target_us": 3.0}) == "pass"
    assert verdict_of({"median_us": 3.0001, "target_us": 3.0}) == "FAIL"
