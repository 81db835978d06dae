"""Every registered experiment run twice with one seed gives identical logs (bit for bit).

The two runs execute in separate processes, so no state carried inside one interpreter (caches,
solver warm starts, global random state) can make them agree by accident.
"""

import hashlib
from concurrent.futures import ProcessPoolExecutor

import pytest

from experiments.registry import ids


def _fingerprint(eid: str) -> dict:
    from experiments.runner import run_experiment

    log = run_experiment(eid, seed=11).log
    sig = {
        name: (arr.dtype.str, arr.shape, hashlib.sha256(arr.tobytes()).hexdigest())
        for name, arr in log.signals.items()
        if not name.startswith("timing_")
    }
    summary = {k: v for k, v in log.summary.items() if not k.startswith("timing")}
    return {"signals": sig, "events": log.events, "summary": summary, "seed": log.seed}


@pytest.fixture(scope="module")
def fingerprints():
    jobs = ids() * 2
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_fingerprint, jobs))
    n = len(ids())
    return dict(zip(ids(), zip(results[:n], results[n:])))


@pytest.mark.slow
@pytest.mark.parametrize("eid", ids())
def test_same_seed_same_log(fingerprints, eid):
    first, second = fingerprints[eid]
    assert first["seed"] == 11
    assert len(first["signals"]) > 10
    differing = sorted(k for k in first["signals"] if first["signals"][k] != second["signals"][k])
    assert differing == []
    assert first["signals"].keys() == second["signals"].keys()
    assert first["events"] == second["events"]
    assert first["summary"] == second["summary"]
