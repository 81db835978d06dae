import pytest

from analysis.report import _fmt, build_report, claims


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
    rows = claims(res)
    texts = [" | ".join(r) for r in rows]
    assert any("only e_θ changes" in t and "matches" in t for t in texts)
    e_s_row = next(r for r in rows if "e_s drift" in r[0])
    assert e_s_row[1] == "e_s = −2.3e-3 at t = 10 s"
    assert "-9.03e-04" in e_s_row[2] and "-2.27e-03" in e_s_row[2]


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
    assert row[3].startswith("differs")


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
    row = next(r for r in claims({"fig3-obstacles-v1": ok}) if "distance" in r[0])
    assert row[2] == "0.183 m" and row[3] == "matches"
    ok["metrics"]["min_obstacle_distance_m"] = 0.15
    row = next(r for r in claims({"fig3-obstacles-v1": ok}) if "distance" in r[0])
    assert row[3] == "differs"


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
        return next(r for r in claims({eid: doc}) if claim in r[0])[3]

    assert verdict(_CONVERGED).startswith("matches")
    bad = verdict({**_CONVERGED, key: value})
    assert bad.startswith("differs: ") and f"{_fmt(value)} (bound" in bad
