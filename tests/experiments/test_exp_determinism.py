"""Every registered experiment run twice with one seed gives identical logs (bit for bit), and
its metrics match the committed golden values of analysis/golden.

The two runs of an experiment execute in different processes (one process pool per round, so a
worker never runs the same experiment twice): no state carried inside one interpreter (caches,
solver warm starts, global random state) can make them agree by accident.  What is compared is
the log as saved and loaded back (``run.npz`` + ``run.json``): every signal's dtype, shape and
bytes, the events and the summary (wall-clock ``timing_*`` entries excepted).

The runs use each experiment's configured seed, the one ``harness regress`` and the golden files
use, so the first run's metrics are also compared with ``analysis/golden/<id>.json`` under the
documented per-metric tolerances (``analysis.regress.TOLERANCES``): the same check as
``harness regress``, inside pytest, at no extra run.
"""

import hashlib
import json
import os
import tempfile
from concurrent.futures import ProcessPoolExecutor

import pytest

from analysis.regress import compare, golden_path, load_golden
from experiments.registry import ids


def _fingerprint(eid: str) -> dict:
    from analysis.metrics import compute_metrics
    from analysis.runlog import RunLog
    from experiments.runner import run_experiment

    with tempfile.TemporaryDirectory() as tmp:
        result = run_experiment(eid)
        metrics = compute_metrics(result.log)
        result.log.save(tmp)
        log = RunLog.load(tmp)
    sig = {
        name: (arr.dtype.str, arr.shape, hashlib.sha256(arr.tobytes()).hexdigest())
        for name, arr in log.signals.items()
        if not name.startswith("timing_")
    }
    summary = {k: v for k, v in log.summary.items() if not k.startswith("timing")}
    return {
        "signals": sig,
        "events": log.events,
        "summary": summary,
        "seed": log.seed,
        "pid": os.getpid(),
        "metrics": metrics,
    }


def _round() -> list[dict]:
    with ProcessPoolExecutor(max_workers=2) as pool:
        return list(pool.map(_fingerprint, ids()))


@pytest.fixture(scope="module")
def fingerprints():
    first, second = _round(), _round()
    return dict(zip(ids(), zip(first, second)))


@pytest.mark.slow
@pytest.mark.parametrize("eid", ids())
def test_same_seed_same_log(fingerprints, eid):
    first, second = fingerprints[eid]
    assert first["pid"] != second["pid"]  # two interpreters
    assert first["seed"] == second["seed"] == json.loads(golden_path(eid).read_text())["seed"]
    assert len(first["signals"]) > 10
    assert first["signals"].keys() == second["signals"].keys()
    differing = sorted(k for k in first["signals"] if first["signals"][k] != second["signals"][k])
    assert differing == []
    assert first["events"] == second["events"]
    assert first["summary"] == second["summary"]


@pytest.mark.slow
@pytest.mark.parametrize("eid", ids())
def test_metrics_match_the_committed_golden(fingerprints, eid):
    first, second = fingerprints[eid]
    golden = load_golden(eid)
    assert len(golden) >= 20
    mismatches = compare(first["metrics"], golden)
    assert mismatches == [], "\n".join(str(m) for m in mismatches)
    assert first["metrics"] == second["metrics"]
