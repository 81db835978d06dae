import re
from pathlib import Path

import pytest

from analysis.report import CLAIM_IDS, _fmt, build_report, claims

DOCS = Path(__file__).resolve().parents[2] / "docs" / "experiments.md"


def _doc(eid, scenario=None, **metrics):
    base = dict.fromkeys(
        ["max_drift_gamma", "max_drift_e_g_m", "max_drift_e_s", "max_drift_e_theta_rad"]
    )
    base.update(metrics)
    cfg = {"initial": {"scenario": scenario}} if scenario else {"initial": {}}
    return {"experiment": eid, "config": cfg, "metrics": base, "timing": {}}


def test_rotation_claim_shows_paper_and_measured_values():
    res = {
        "fig1-rotation-v1": _doc(
            "fig1-rotation-v1",
            "rotation",
            max_drift_gamma=1e-20,
            max_drift_e_g_m=1e-17,
            max_drift_e_s=2.27e-3,
            e_s_at_10s=-9.03e-4,
            e_s_min=-2.27e-3,
        )
    }
    rows = {r["id"]: r for r in claims(res)}
    assert "only e_θ changes" in rows["C1.3"]["claim"] and rows["C1.3"]["ok"] is True
    e_s_row = rows["C1.5"]
    assert e_s_row["paper"] == "e_s = −2.3e-3 at t = 10 s"
    assert "-9.03e-04" in e_s_row["measured"] and "-2.27e-03" in e_s_row["measured"]
    assert e_s_row["ok"] is False  # -0.9e-3 is not within 25 % of -2.3e-3


@pytest.mark.parametrize(("at10", "ok"), [(-2.3e-3, True), (-2.0e-3, True), (-1.6e-3, False),
                                          (2.3e-3, False), (None, False)])  # fmt: skip
def test_rotation_e_s_tolerance(at10, ok):
    doc = _doc("fig1-rotation-v1", "rotation", e_s_at_10s=at10, e_s_min=-2.3e-3)
    row = next(r for r in claims({"fig1-rotation-v1": doc}) if r["id"] == "C1.5")
    assert row["ok"] is ok


def test_large_drift_is_reported_as_differing():
    res = {
        "fig1-shape-v1": _doc(
            "fig1-shape-v1",
            "shape",
            max_drift_e_s=0.05,
            max_drift_e_g_m=0.0,
            max_drift_e_theta_rad=0.0,
        )
    }
    row = claims(res)[0]
    assert row["id"] == "C1.1" and row["ok"] is False


def test_fig3_distance_verdict():
    ok = _doc(
        "fig3-obstacles-v1",
        min_obstacle_distance_m=0.183,
        collisions=0,
        boundary_violations=0,
        obstacle_hits=0,
        qp_infeasible_count=0,
        gamma_final=0.0,
        e_g_final_m=0.01,
        e_s_final=0.0,
        e_theta_final_rad=0.0,
    )
    ok["config"]["obstacles"] = [{"radius_m": 0.16}, {"radius_m": 0.2}]

    def row():
        return next(r for r in claims({"fig3-obstacles-v1": ok}) if r["id"] == "C3.2")

    assert row()["measured"] == "0.183 m" and row()["ok"] is True
    ok["metrics"]["min_obstacle_distance_m"] = 0.15
    assert row()["ok"] is False
    # the threshold is the run's smallest radius, not a literal 0.16
    ok["metrics"]["min_obstacle_distance_m"] = 0.183
    ok["config"]["obstacles"] = [{"radius_m": 0.19}, {"radius_m": 0.2}]
    assert row()["ok"] is False and "0.19" in row()["tolerance"]


def test_coupled_table_has_both_columns():
    res = {
        "fig1-rotation-v1": _doc(
            "fig1-rotation-v1",
            "rotation",
            max_drift_gamma=0.0,
            max_drift_e_g_m=0.0,
            max_drift_e_s=2.3e-3,
        )
    }
    cpl = {
        "fig1-rotation-v1": _doc(
            "fig1-rotation-v1",
            "rotation",
            max_drift_gamma=0.0,
            max_drift_e_g_m=0.0,
            max_drift_e_s=0.021,
        )
    }
    text = build_report(res, cpl, wall_s=12.34, jobs=2)
    assert "Wall time of this reproduction: 12.3 s (2 process(es))" in text
    assert "| fig1-rotation-v1 | e_θ | e_s | 2.30e-03 | 0.021 |" in text


def test_registered_configs_use_the_papers_setup():
    from analysis.report import setup_rows
    from experiments.config import load_config
    from experiments.registry import EXPERIMENTS

    res = {eid: {"config": load_config(e.config).data} for eid, e in EXPERIMENTS.items()}
    rows = setup_rows(res)
    assert len(rows) >= 6 * 7
    assert [r for r in rows if r[3] != "same"] == []


def test_setup_row_flags_a_changed_gain():
    from analysis.report import PAPER_SETUP, setup_rows

    cfg = {
        "n_robots": 6,
        "dt_s": 0.033,
        "duration_s": 165.0,
        "gains": {**PAPER_SETUP["fig2-transport-v1"]["gains"], "k1g": 0.03},
        "target": {"g_d": [-0.75, 0.15], "s_d": 1.0, "theta_d": 0.0},
        "sheet": {"model": "arap", "width_m": 0.6, "height_m": 0.75, "options": {}},
        "safety": {"enabled": False},
    }
    rows = setup_rows({"fig2-transport-v1": {"config": cfg}})
    assert [r[0] for r in rows if r[3] != "same"] == ["fig2-transport-v1: gains"]


_CONVERGED = {
    "gamma_final": 1e-12,
    "e_g_final_m": 0.005,
    "e_s_final": 1e-7,
    "e_theta_final_rad": 1e-7,
    "collisions": 0,
    "boundary_violations": 0,
    "actuator_violations": 0,
}


@pytest.mark.parametrize(
    ("eid", "claim"),
    [("fig2-transport-v1", "P_T reached"), ("fig3-obstacles-v1", "errors settle")],
)
@pytest.mark.parametrize(
    ("key", "value"),
    [("gamma_final", 0.02), ("e_g_final_m", 0.3), ("e_s_final", -0.1), ("e_theta_final_rad", 0.4)],
)
def test_near_zero_verdict_checks_every_error(eid, claim, key, value):
    def verdict(metrics):
        doc = _doc(eid, **metrics)
        return next(r for r in claims({eid: doc}) if claim in r["claim"])

    assert verdict(_CONVERGED)["ok"] is True
    bad = verdict({**_CONVERGED, key: value})
    assert bad["ok"] is False and f"{_fmt(value)} (bound" in bad["note"]


def _full_results():
    """Metrics documents of every registered experiment (+ the coupled rotation run)."""
    fig1 = {
        "fig1-shape-v1": ("shape", {"max_drift_e_s": 5e-16, "max_drift_e_g_m": 1e-17,
                                    "max_drift_e_theta_rad": 0.0}),
        "fig1-translation-v1": ("translation", {"max_drift_e_s": 1e-15, "max_drift_gamma": 0.0,
                                                "max_drift_e_theta_rad": 0.0}),
        "fig1-rotation-v1": ("rotation", {"max_drift_e_s": 2.27e-3, "max_drift_gamma": 0.0,
                                          "max_drift_e_g_m": 0.0, "e_s_at_10s": -9e-4,
                                          "e_s_min": -2.27e-3}),
        "fig1-scale-v1": ("scale", {"max_drift_e_g_m": 2e-17, "max_drift_gamma": 0.0,
                                    "max_drift_e_theta_rad": 0.0}),
    }  # fmt: skip
    res = {e: _doc(e, scen, max_stretch_ratio=1.1, **m) for e, (scen, m) in fig1.items()}
    res["fig2-transport-v1"] = _doc("fig2-transport-v1", **_CONVERGED)
    fig3 = _doc("fig3-obstacles-v1", **_CONVERGED, obstacle_hits=0, qp_infeasible_count=0,
                min_obstacle_distance_m=0.183)  # fmt: skip
    fig3["config"]["obstacles"] = [{"radius_m": 0.16}, {"radius_m": 0.16}]
    fig3["timing"] = {"control_cycle_ms": {"median": 0.3, "p95": 4.5}}
    res["fig3-obstacles-v1"] = fig3
    cpl = {"fig1-rotation-v1": _doc("fig1-rotation-v1", "rotation", max_drift_e_s=0.0495)}
    return res, cpl


def _docs_claim_ids():
    text = DOCS.read_text(encoding="utf-8")
    section = text.split("## Claims of the paper", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^\| (C\d\.\d) \|", section, flags=re.M)


def test_docs_list_exactly_the_claims_the_report_checks():
    ids = _docs_claim_ids()
    assert ids and len(ids) == len(set(ids))
    assert sorted(ids) == sorted(CLAIM_IDS)


def test_report_has_a_flagged_row_for_every_claim_in_the_docs():
    res, cpl = _full_results()
    text = build_report(res, cpl)
    for cid in _docs_claim_ids():
        rows = [ln for ln in text.splitlines() if ln.startswith(f"| {cid} |")]
        assert len(rows) == 1, cid
        cells = re.split(r"(?<!\\)\|", rows[0])[1:-1]
        assert cells[5].strip() in ("✓", "✗"), (cid, cells)
    assert "| C1.7 |" in text and "22×" in text


def test_report_tables_render_one_per_figure_with_even_rows():
    res, cpl = _full_results()
    text = build_report(res, cpl)
    sections = text.split("\n## ")
    for fig in ("Fig. 1", "Fig. 2", "Fig. 3"):
        sec = next(s for s in sections if s.startswith(fig))
        table = [ln for ln in sec.splitlines() if ln.startswith("|")]
        header = table[0]
        assert sum(1 for ln in table if ln.startswith("|---")) == 1  # one table
        n = len(re.split(r"(?<!\\)\|", header))
        for ln in table:
            assert len(re.split(r"(?<!\\)\|", ln)) == n, ln  # escaped pipes stay in their cell


def test_a_failing_claim_is_flagged_with_a_cross():
    res, cpl = _full_results()
    res["fig3-obstacles-v1"]["metrics"]["collisions"] = 2
    row = next(ln for ln in build_report(res, cpl).splitlines() if ln.startswith("| C3.3 |"))
    assert "| ✗ |" in row and "collisions 2" in row


def test_stretch_claim_allows_the_start_but_not_more():
    res, cpl = _full_results()
    res["fig1-shape-v1"]["metrics"]["max_stretch_ratio"] = 1.41

    def ok(start):
        return next(r for r in claims(res, cpl, start) if r["id"] == "C1.6")["ok"]

    assert ok(None) is False  # 1.41 > 1.3 and nothing known about t = 0
    assert ok({"fig1-shape-v1": 1.41}) is True  # the maximum is the start's
    assert ok({"fig1-shape-v1": 1.2}) is False  # the controller stretched it further


@pytest.mark.slow
def test_report_links_existing_figures_and_renders_the_overlay(tmp_path):
    import numpy as np

    from analysis.runlog import RunLog

    def log(coupled, amp):
        lg = RunLog(
            "fig1-rotation-v1", {"coupled": coupled, "initial": {"scenario": "rotation"}}, 0
        )
        t = np.linspace(0, 1, 11)
        lg.add("t", t, time="t")
        lg.add("e_s", amp * np.sin(t))
        lg.add("e_theta", 1 - t)
        return lg

    log(False, 1e-3).save(tmp_path / "fig1-rotation-v1")
    log(True, 2e-2).save(tmp_path / "coupled" / "fig1-rotation-v1")
    res, cpl = _full_results()
    text = build_report(res, cpl, out=tmp_path)
    assert (tmp_path / "fig1-rotation-v1" / "coupled_vs_uncoupled.png").is_file()
    assert "(fig1-rotation-v1/coupled_vs_uncoupled.png)" in text
    assert "(fig1-shape-v1/top_view.png)" not in text  # not in the folder: not linked
