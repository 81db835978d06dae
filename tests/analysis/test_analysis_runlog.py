import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from analysis.runlog import Recorder, RunLog, jsonable
from formation.errors import ConfigError, ShapeError


def _log() -> RunLog:
    log = RunLog("demo-v1", {"id": "demo-v1", "gains": {"k1g": 0.2}}, 7, solver="piqp")
    log.add("t", np.arange(4) * 0.5, time="t", unit="s")
    log.add("P", np.arange(4 * 2 * 3, dtype=float).reshape(4, 2, 3), unit="m")
    log.add("qp_status", np.array([0, 2, 2, 3], dtype=np.int64))
    log.add("timing_cycle_s", np.array([1e-3, 2e-3, 1e-3, 4e-3]))
    log.add("mesh_triangles", np.array([[0, 1, 2]]), time=None)
    log.add_event(1.5, "qp_infeasible", "brake")
    log.summary["robotarium_errors"] = {"collision": 0}
    return log


def test_save_load_roundtrip(tmp_path):
    log = _log()
    log.save(tmp_path / "run")
    back = RunLog.load(tmp_path / "run")
    assert back.experiment == "demo-v1" and back.seed == 7 and back.solver == "piqp"
    assert back.config == {"id": "demo-v1", "gains": {"k1g": 0.2}}
    assert back.names() == log.names()
    for name in log.names():
        assert back[name].dtype == log[name].dtype
        np.testing.assert_array_equal(back[name], log[name])
    assert back.time_bases["mesh_triangles"] is None
    assert back.units["P"] == "m"
    assert back.events == [{"t": 1.5, "kind": "qp_infeasible", "message": "brake"}]
    assert back.summary["robotarium_errors"] == {"collision": 0}
    assert back.identical(log) == []


def test_run_json_has_versions_and_full_config(tmp_path):
    _log().save(tmp_path)
    info = json.loads((tmp_path / "run.json").read_text())
    assert info["config"]["gains"]["k1g"] == 0.2
    assert info["seed"] == 7 and info["solver"] == "piqp"
    assert {"numpy", "scipy", "python"} <= set(info["meta"]["versions"])
    assert info["signals"]["P"]["shape"] == [4, 2, 3]


def test_save_leaves_no_temporaries(tmp_path):
    _log().save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json", "run.npz"]


def test_half_written_run_never_looks_complete(tmp_path, monkeypatch):
    log = _log()
    log.save(tmp_path)

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        log.save(tmp_path)
    # the stale run.json is gone first, so the folder is not a complete run any more
    with pytest.raises(ConfigError, match="not a complete run log"):
        RunLog.load(tmp_path)
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_load_damaged_npz_is_a_named_error(tmp_path):
    _log().save(tmp_path)
    data = (tmp_path / "run.npz").read_bytes()
    (tmp_path / "run.npz").write_bytes(data[: len(data) // 2])  # damaged outside the harness
    with pytest.raises(ConfigError, match=r"run\.npz: unreadable run log"):
        RunLog.load(tmp_path)


def test_load_missing_npz(tmp_path):
    _log().save(tmp_path)
    (tmp_path / "run.npz").unlink()
    with pytest.raises(ConfigError, match=r"run.npz missing"):
        RunLog.load(tmp_path)


def test_identical_reports_changed_signals_and_ignores_timing():
    a, b = _log(), _log()
    b.signals["timing_cycle_s"] = b["timing_cycle_s"] * 2
    assert a.identical(b) == []
    b.signals["P"] = b["P"].copy()
    b.signals["P"][2, 1, 0] = np.nextafter(b["P"][2, 1, 0], np.inf)
    assert a.identical(b) == ["P"]
    b.add_event(2.0, "x")
    assert a.identical(b) == ["P", "events"]


def test_add_checks_length_and_names():
    log = _log()
    with pytest.raises(ShapeError, match=r"signal 'x' must have 4 samples .* got shape \(3,\)"):
        log.add("x", np.zeros(3))
    with pytest.raises(ConfigError, match="time base 'tt' is not a signal"):
        log.add("x", np.zeros(3), time="tt")
    with pytest.raises(ConfigError, match="identifier"):
        log.add("bad name", np.zeros(4))
    with pytest.raises(ShapeError, match="objects"):
        log.add("o", np.array([{}, {}, {}, {}], dtype=object))
    with pytest.raises(KeyError, match="has no signal 'nope'"):
        log["nope"]


def test_jsonable_converts_numpy_and_non_finite():
    out = jsonable(
        {
            "a": np.float64(1.5),
            "b": np.int32(3),
            "c": np.array([1.0, np.nan]),
            "d": (np.bool_(True), float("inf")),
        }
    )
    assert out == {"a": 1.5, "b": 3, "c": [1.0, None], "d": [True, None]}
    json.dumps(out, allow_nan=False)


def test_recorder_stacks_and_rejects_missing_keys():
    rec = Recorder()
    rec.append(0.0, {"a": np.array([1.0, 2.0]), "b": 1})
    rec.append(0.1, {"a": np.array([3.0, 4.0]), "b": 2})
    log = RunLog("r", {}, 0)
    rec.into(log, "t")
    np.testing.assert_array_equal(log["a"], [[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(log["t"], [0.0, 0.1])
    with pytest.raises(ShapeError, match="signal 'b' missing at t = 0.2"):
        rec.append(0.2, {"a": np.zeros(2)})


def test_recorder_copies_values():
    rec = Recorder()
    x = np.zeros(2)
    rec.append(0.0, {"x": x})
    x[0] = 5.0
    log = RunLog("r", {}, 0)
    rec.into(log)
    assert log["x"][0, 0] == 0.0


@pytest.mark.slow
@given(
    arrays=st.lists(
        hnp.arrays(
            dtype=st.sampled_from([np.float64, np.float32, np.int64, np.bool_]),
            shape=hnp.array_shapes(min_dims=1, max_dims=3, min_side=3, max_side=3),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_roundtrip_property(tmp_path_factory, arrays):
    log = RunLog("p", {"k": 1}, 0)
    log.add("t", np.arange(3.0), time="t")
    for i, arr in enumerate(arrays):
        log.add(f"s{i}", arr)
    out = tmp_path_factory.mktemp("rt")
    log.save(out)
    back = RunLog.load(out)
    assert back.identical(log) == []
    for i, arr in enumerate(arrays):
        assert back[f"s{i}"].dtype == arr.dtype
        np.testing.assert_array_equal(back[f"s{i}"], arr)


def test_recorder_grows_past_its_capacity_and_keeps_every_sample():
    rec = Recorder(capacity=2)
    rows = [{"a": np.full((2, 3), float(k)), "k": k} for k in range(9)]
    for k, row in enumerate(rows):
        rec.append(0.5 * k, row)
    assert len(rec) == 9
    log = RunLog("r", {}, 0)
    rec.into(log, "t")
    np.testing.assert_array_equal(log["t"], 0.5 * np.arange(9))
    np.testing.assert_array_equal(log["a"], np.stack([r["a"] for r in rows]))
    np.testing.assert_array_equal(log["k"], np.arange(9))
    assert log["a"].shape == (9, 2, 3) and log["k"].dtype == np.asarray(0).dtype


def test_recorder_widens_a_column_as_stacking_would():
    rec = Recorder()
    values = [0, 1, 2.5, True]  # an int first, then a float: the column becomes float
    for k, v in enumerate(values):
        rec.append(float(k), {"x": v, "s": np.array(["ab", "abcd"][k % 2])})
    log = RunLog("r", {}, 0)
    rec.into(log)
    want = np.stack([np.asarray(v) for v in values])
    assert log["x"].dtype == want.dtype == np.float64
    np.testing.assert_array_equal(log["x"], want)
    assert log["s"].tolist() == ["ab", "abcd", "ab", "abcd"]


def test_recorder_rejects_a_sample_of_another_shape_without_counting_it():
    rec = Recorder(capacity=1)
    rec.append(0.0, {"a": np.zeros(2), "b": 1.0})
    with pytest.raises(ShapeError, match=r"signal 'a' has shape \(3,\) at t = 0.1"):
        rec.append(0.1, {"b": 7.0, "a": np.zeros(3)})  # b is written before a fails
    with pytest.raises(ShapeError, match="signal 'c' missing at some earlier sample"):
        rec.append(0.1, {"a": np.zeros(2), "b": 1.0, "c": 0})
    assert len(rec) == 1
    rec.append(0.2, {"a": np.ones(2), "b": 2.0})
    log = RunLog("r", {}, 0)
    rec.into(log)
    np.testing.assert_array_equal(log["t"], [0.0, 0.2])
    np.testing.assert_array_equal(log["b"], [1.0, 2.0])
    np.testing.assert_array_equal(log["a"], [[0.0, 0.0], [1.0, 1.0]])


def test_empty_recorder_writes_only_its_time_base():
    log = RunLog("r", {}, 0)
    Recorder().into(log, "t_x")
    assert log.names() == ["t_x"] and log["t_x"].shape == (0,)


def test_recorder_fast_paths_store_what_the_general_path_stores():
    # a float into a float column and an array of the column's dtype and shape skip
    # np.asarray; every other value goes the general way, errors and widening included
    from analysis.runlog import Recorder

    rng = np.random.default_rng(1)
    rows = []
    for k in range(40):
        rows.append(
            {
                "f": float(rng.normal()) if k % 3 else (np.nan if k % 2 else -0.0),
                "a": rng.normal(size=(2, 3)),
                "i": int(k),
                "b": bool(k % 2),
                "n": np.float64(k),
                "view": rng.normal(size=(2, 6))[:, ::2],
            }
        )
    rec = Recorder(capacity=4)
    for k, row in enumerate(rows):
        rec.append(k * 0.1, row)
    for key in rows[0]:
        want = np.stack([np.asarray(r[key]) for r in rows])
        got = rec._cols[key][: len(rec)]
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes(), key
    # shape errors keep their messages on both paths
    with pytest.raises(ShapeError, match=r"signal 'a' has shape \(3, 2\)"):
        rec.append(9.0, {**rows[0], "a": np.zeros((3, 2))})
    with pytest.raises(ShapeError, match=r"signal 'f' has shape \(2,\)"):
        rec.append(9.0, {**rows[0], "f": np.zeros(2)})
    with pytest.raises(ShapeError, match=r"signal 'a' has shape \(\)"):
        rec.append(9.0, {**rows[0], "a": 1.5})
    assert len(rec) == len(rows)
    # a float into an int column widens it, as stacking would
    rec.append(9.0, {**rows[0], "i": 2.5})
    assert rec._cols["i"].dtype == float and rec._cols["i"][len(rec) - 1] == 2.5
