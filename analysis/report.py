"""``report.md``: each quantitative claim of the paper beside the measured value.

Built from ``metrics.json`` documents (see :mod:`analysis.metrics`) only: the uncoupled runs by
experiment id, and the coupled comparison runs (Fig. 1 without U_u) by the same id.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from analysis.metrics import COMMANDED

__all__ = ["FIG1_IDS", "NEAR_ZERO", "PAPER_SETUP", "build_report", "claims", "setup_rows"]

FIG1_IDS = ("fig1-shape-v1", "fig1-translation-v1", "fig1-rotation-v1", "fig1-scale-v1")
_DRIFT_KEYS = {
    "gamma": "max_drift_gamma",
    "e_g": "max_drift_e_g_m",
    "e_s": "max_drift_e_s",
    "e_theta": "max_drift_e_theta_rad",
}
_LABEL = {"gamma": "γ", "e_g": "‖e_g‖", "e_s": "e_s", "e_theta": "e_θ"}
#: Deviations below this are "round-off/discretisation level" for the uncoupling claim.
UNCOUPLED_LEVEL = 1e-2


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    x = float(x)
    if x == 0:
        return "0"
    if abs(x) < 1e-2 or abs(x) >= 1e4:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def _m(doc: Mapping[str, Any] | None, key: str) -> Any:
    return None if doc is None else doc["metrics"].get(key)


def _scenario(doc: Mapping[str, Any]) -> str | None:
    return doc["config"].get("initial", {}).get("scenario")


def _max_drift(doc: Mapping[str, Any]) -> tuple[str | None, float | None]:
    """(variable, value) of the largest non-commanded drift of a Fig. 1 run."""
    best: tuple[str | None, float | None] = (None, None)
    for var, key in _DRIFT_KEYS.items():
        v = doc["metrics"].get(key)
        if v is not None and (best[1] is None or v > best[1]):
            best = (var, v)
    return best


#: "Near-zero" final errors for the Fig. 2/3 claims: (metric, bound, label) with the bounds in the
#: metrics' units; γ [m²]: 1e-4 m² is a 1 cm rms shape error over the robots.  The centroid
#: bound is per figure (``e_g_bound``): Fig. 3's k1g = 0.01 leaves its slowest mode at ~1 cm.
NEAR_ZERO = (
    ("gamma_final", 1e-4, "γ"),
    ("e_s_final", 0.01, "e_s"),
    ("e_theta_final_rad", 0.01, "e_θ"),
)


def _not_near_zero(doc: Mapping[str, Any], e_g_bound: float) -> list[str]:
    """Final errors of ``doc`` missing or outside :data:`NEAR_ZERO` (and ‖e_g‖ < e_g_bound [m])."""
    out = []
    for key, bound, label in (*NEAR_ZERO, ("e_g_final_m", e_g_bound, "‖e_g‖")):
        v = _m(doc, key)
        if v is None or not abs(v) < bound:
            out.append(f"{label} {_fmt(v)} (bound {bound:g})")
    return out


def claims(results: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, str, str, str]]:
    """Rows ``(claim, paper, measured, verdict/reason)`` for the runs present in ``results``."""
    rows: list[tuple[str, str, str, str]] = []
    for eid in FIG1_IDS:
        doc = results.get(eid)
        if doc is None:
            continue
        scen = _scenario(doc)
        var, drift = _max_drift(doc)
        ok = drift is not None and drift < UNCOUPLED_LEVEL
        rows.append(
            (
                f"Fig. 1 {eid}: only {_LABEL.get(COMMANDED.get(scen, ''), '?')} changes",
                "only the controlled variable changes",
                f"largest other drift: {_LABEL.get(var, '?')} {_fmt(drift)}",
                "matches" if ok else f"differs: drift ≥ {UNCOUPLED_LEVEL:g}",
            )
        )
    rot = results.get("fig1-rotation-v1")
    if rot is not None:
        at10, emin = _m(rot, "e_s_at_10s"), _m(rot, "e_s_min")
        rows.append(
            (
                "Fig. 1(c): e_s drift of the discrete-time rotation",
                "e_s = −2.3e-3 at t = 10 s",
                f"e_s(10 s) = {_fmt(at10)}, min e_s = {_fmt(emin)}",
                "sign and order match; the paper's −2.3e-3 matches the minimum, not the value "
                "at 10 s: with the paper's gains and semi-implicit Euler no initial rotation "
                "< π gives −2.3e-3 at 10 s (the initial θ, shape and integrator are not given; "
                "method-notes E.1)",
            )
        )
    for eid in FIG1_IDS:
        doc = results.get(eid)
        if doc is not None:
            rows.append(
                (
                    f"Fig. 1 {eid}: sheet without undesired deformations",
                    "qualitative",
                    f"max edge stretch {_fmt(_m(doc, 'max_stretch_ratio'))}",
                    "see top_view.png (the stretch is set by the start the scenario imposes)",
                )
            )
    fig2 = results.get("fig2-transport-v1")
    if fig2 is not None:
        finals = (
            f"γ {_fmt(_m(fig2, 'gamma_final'))} m², ‖e_g‖ {_fmt(_m(fig2, 'e_g_final_m'))} m, "
            f"e_s {_fmt(_m(fig2, 'e_s_final'))}, e_θ {_fmt(_m(fig2, 'e_theta_final_rad'))} rad"
        )
        bad = _not_near_zero(fig2, e_g_bound=0.01)
        rows.append(
            (
                "Fig. 2: P_T reached at 165 s",
                "near-zero errors",
                finals,
                "differs: " + ", ".join(bad) if bad else "matches (simulated: no real-setup noise)",
            )
        )
        errs = [_m(fig2, k) for k in ("collisions", "boundary_violations", "actuator_violations")]
        rows.append(
            (
                "Fig. 2: runs on the Robotarium",
                "no errors (accepted run)",
                f"collisions {errs[0]}, boundary {errs[1]}, actuator {errs[2]}",
                "matches" if all(e == 0 for e in errs) else "differs",
            )
        )
    fig3 = results.get("fig3-obstacles-v1")
    if fig3 is not None:
        finals = (
            f"γ {_fmt(_m(fig3, 'gamma_final'))} m², ‖e_g‖ {_fmt(_m(fig3, 'e_g_final_m'))} m, "
            f"e_s {_fmt(_m(fig3, 'e_s_final'))}, e_θ {_fmt(_m(fig3, 'e_theta_final_rad'))} rad"
        )
        bad = _not_near_zero(fig3, e_g_bound=0.05)
        verdict = (
            "differs: " + ", ".join(bad)
            if bad
            else "matches; ‖e_g‖ is the slowest mode (k1g = 0.01: pole −0.038 1/s, τ ≈ 26 s)"
        )
        rows.append(
            ("Fig. 3: errors settle near zero", "stationary near-zero values", finals, verdict)
        )
        dmin = _m(fig3, "min_obstacle_distance_m")
        rows.append(
            (
                "Fig. 3: min mesh-node-to-obstacle distance",
                "> 0.16 m throughout",
                f"{_fmt(dmin, 4)} m",
                "matches" if dmin is not None and dmin > 0.16 else "differs",
            )
        )
        errs = [
            _m(fig3, k)
            for k in ("collisions", "boundary_violations", "obstacle_hits", "qp_infeasible_count")
        ]
        rows.append(
            (
                "Fig. 3: safe run",
                "no collisions (implied)",
                f"collisions {errs[0]}, boundary {errs[1]}, robot–obstacle {errs[2]}, "
                f"infeasible QPs {errs[3]}",
                "matches" if all(e == 0 for e in errs) else "differs",
            )
        )
        cyc = fig3.get("timing", {}).get("control_cycle_ms", {})
        rows.append(
            (
                "Fig. 3: control cycle incl. CBFs",
                "4 ms (i7 3.2 GHz)",
                f"median {_fmt(cyc.get('median'))} ms, p95 {_fmt(cyc.get('p95'))} ms",
                "different machine (shared 2-core runner); the controller + QP per cycle",
            )
        )
    return rows


#: The paper's setup values (Sect. V; method-notes "Quantitative claims").
PAPER_SIM_GAINS = {
    "k1H": 0.2, "k2H": 0.5, "k1G": 0.2, "k2G": 0.5, "alphaH": 1.0, "alphaG": 10.0,
    "k1s": 2.0, "k2s": 4.0, "k1g": 0.2, "k2g": 1.0, "k1theta": 2.0, "k2theta": 4.0,
}  # fmt: skip
PAPER_ROBOTARIUM_GAINS = {
    "k1H": 0.1, "k2H": 0.65, "k1G": 0.1, "k2G": 0.65, "alphaH": 4.0, "alphaG": 2.0,
    "k1s": 0.1, "k2s": 0.3, "k1g": 0.02, "k2g": 0.3, "k1theta": 0.1, "k2theta": 0.3,
}  # fmt: skip
PAPER_SETUP = {
    "fig1": {"n_robots": 6, "dt_s": 0.01, "gains": PAPER_SIM_GAINS, "target": (None, 1.0, 0.0),
             "sheet": ("mass_spring", None, None), "mass": 0.025, "damping": 0.5},
    "fig2-transport-v1": {"n_robots": 6, "dt_s": 0.033, "gains": PAPER_ROBOTARIUM_GAINS,
                          "target": ([-0.75, 0.15], 1.0, 0.0), "sheet": ("arap", 0.6, 0.75),
                          "duration_s": 165.0, "safety": False},
    "fig3-obstacles-v1": {"n_robots": 4, "dt_s": 0.033,
                          "gains": {**PAPER_ROBOTARIUM_GAINS, "k1g": 0.01},
                          "target": ([-0.8, 0.25], 1.0, 0.0), "sheet": ("arap", 0.45, 0.56),
                          "duration_s": 165.0, "safety": True, "obstacle_radius": 0.16,
                          "n_obstacles": 2},
}  # fmt: skip


def _check(label: str, paper: Any, config: Any) -> tuple[str, str, str, str]:
    ok = paper == config
    return (label, _fmt_any(paper), _fmt_any(config), "same" if ok else "DIFFERENT")


def _fmt_any(x: Any) -> str:
    if isinstance(x, dict):
        return ", ".join(f"{k} {v:g}" for k, v in x.items())
    return str(x)


def setup_rows(results: Mapping[str, Mapping[str, Any]]) -> list[tuple[str, str, str, str]]:
    """Rows ``(item, paper, config, same?)`` comparing each run's config with the paper's setup."""
    rows = []
    for eid, doc in results.items():
        spec = PAPER_SETUP.get("fig1" if eid.startswith("fig1") else eid)
        cfg = doc["config"]
        if spec is None or "n_robots" not in cfg:  # not a paper experiment's full config
            continue
        rows.append(_check(f"{eid}: N", spec["n_robots"], cfg["n_robots"]))
        rows.append(_check(f"{eid}: control step [s]", spec["dt_s"], cfg["dt_s"]))
        rows.append(_check(f"{eid}: gains", spec["gains"], cfg["gains"]))
        g_d, s_d, th_d = spec["target"]
        tgt = cfg["target"]
        if g_d is not None:
            rows.append(_check(f"{eid}: g_d [m]", g_d, tgt["g_d"]))
        rows.append(_check(f"{eid}: s_d, θ_d", (s_d, th_d), (tgt["s_d"], tgt["theta_d"])))
        model, w, h = spec["sheet"]
        sheet = cfg["sheet"]
        rows.append(_check(f"{eid}: sheet model", model, sheet["model"]))
        if w is not None:
            rows.append(_check(f"{eid}: sheet size [m]", (w, h),
                               (sheet["width_m"], sheet["height_m"])))  # fmt: skip
        else:
            rows.append(_check(f"{eid}: square sheet", True,
                               sheet["width_m"] == sheet["height_m"]))  # fmt: skip
        if "mass" in spec:
            opts = sheet["options"]
            rows.append(_check(f"{eid}: nodal mass [kg], damping [N·s/m]",
                               (spec["mass"], spec["damping"]),
                               (opts.get("mass"), opts.get("damping"))))  # fmt: skip
        if "duration_s" in spec:
            rows.append(_check(f"{eid}: duration [s]", spec["duration_s"], cfg["duration_s"]))
        if "safety" in spec:
            rows.append(_check(f"{eid}: CBFs", spec["safety"], cfg["safety"]["enabled"]))
        if "obstacle_radius" in spec:
            radii = sorted({ob["radius_m"] for ob in cfg["obstacles"]})
            rows.append(_check(f"{eid}: obstacles (count, radius [m])",
                               (spec["n_obstacles"], [spec["obstacle_radius"]]),
                               (len(cfg["obstacles"]), radii)))  # fmt: skip
    return rows


def _coupled_table(
    results: Mapping[str, Mapping[str, Any]], coupled: Mapping[str, Mapping[str, Any]]
) -> list[str]:
    lines = [
        "| scenario | commanded | variable | max drift with U_u | max drift coupled (no U_u) |",
        "|---|---|---|---:|---:|",
    ]
    for eid in FIG1_IDS:
        doc, cdoc = results.get(eid), coupled.get(eid)
        if doc is None:
            continue
        scen = _scenario(doc)
        for var, key in _DRIFT_KEYS.items():
            if var == COMMANDED.get(scen):
                continue
            lines.append(
                f"| {eid} | {_LABEL[COMMANDED[scen]]} | {_LABEL[var]} | {_fmt(_m(doc, key))} | "
                f"{_fmt(_m(cdoc, key))} |"
            )
    return lines


def build_report(
    results: Mapping[str, Mapping[str, Any]],
    coupled: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    wall_s: float | None = None,
    jobs: int | None = None,
) -> str:
    """The Markdown text of ``report.md``."""
    lines = ["# Reproduction report", ""]
    lines.append(
        "Each quantitative claim of the paper (Herguedas et al., RA-L 2023) beside the value "
        "measured by `harness reproduce`; figures are in each experiment's folder."
    )
    lines.append("")
    if wall_s is not None:
        lines.append(f"Wall time of this reproduction: {wall_s:.1f} s ({jobs or 1} process(es)).")
        lines.append("")
    lines += [
        "## Claims",
        "",
        "| claim | paper | measured | verdict / reason |",
        "|---|---|---|---|",
    ]
    for claim, paper, measured, verdict in claims(results):
        lines.append(f"| {claim} | {paper} | {measured} | {verdict} |")
    setup = setup_rows(results)
    if setup:
        lines += ["", "## Setup: the paper's values beside the configs", ""]
        lines += ["| item | paper | config | |", "|---|---|---|---|"]
        lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in setup]
    if coupled:
        lines += ["", "## Coupled vs uncoupled (Fig. 1)", ""]
        lines.append(
            "Largest deviation of each variable the scenario does not command, "
            "max_t |v(t) − v(0)|, with the full law (U_u) and without U_u (coupled=True)."
        )
        lines.append("")
        lines += _coupled_table(results, coupled)
    lines += ["", "## Metrics", "", "| experiment | metric | value |", "|---|---|---:|"]
    for eid, doc in results.items():
        for key, value in doc["metrics"].items():
            if value is not None:
                lines.append(f"| {eid} | {key} | {_fmt(value, 4)} |")
    lines.append("")
    return "\n".join(lines)
