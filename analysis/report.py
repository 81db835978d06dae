"""``report.md``: each claim of the paper beside the measured value, flagged ✓ or ✗.

Built from ``metrics.json`` documents (see :mod:`analysis.metrics`): the uncoupled runs by
experiment id, and the coupled comparison runs (Fig. 1 without U_u) by the same id. With the
reproduce folder (``build_report(..., out=...)``) it also reads the saved run logs: the
coupled-vs-uncoupled overlay is rendered from them and C1.6 reads the sheet's stretch at t = 0.
The claim ids (:data:`CLAIM_IDS`) are those listed in docs/experiments.md.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from analysis.metrics import COMMANDED

__all__ = [
    "CLAIM_IDS",
    "FIG1_IDS",
    "FIGURES",
    "NEAR_ZERO",
    "PAPER_SETUP",
    "build_report",
    "claims",
    "coupled_overlays",
    "setup_rows",
]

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


CLAIM_IDS = ("C1.1", "C1.2", "C1.3", "C1.4", "C1.5", "C1.6", "C1.7",
             "C2.1", "C2.2", "C3.1", "C3.2", "C3.3", "C3.4")  # fmt: skip
"""The ids of the paper's claims checked by the report (docs/experiments.md lists them)."""

#: Tolerance of the Fig. 1(c) e_s value: same sign and within 25 % of the paper's −2.3e-3.
E_S_PAPER, E_S_REL_TOL = -2.3e-3, 0.25
#: Largest edge stretch (length / rest length) counted as "no undesired deformation": the
#: upper end of the D_max/rest ratios of method-notes §A.5 (1.1–1.3).
STRETCH_LIMIT = 1.3
#: Fig. 3 control cycle with CBFs, paper: 4 ms on an i7 3.2 GHz [ms].
CYCLE_MS = 4.0
_SCENARIO_IDS = dict(zip(FIG1_IDS, ("C1.1", "C1.2", "C1.3", "C1.4"), strict=True))


def _row(cid, claim, paper, tolerance, measured, ok, note=""):
    return {
        "id": cid,
        "figure": cid[1],
        "claim": claim,
        "paper": paper,
        "tolerance": tolerance,
        "measured": measured,
        "ok": ok,
        "note": note,
    }


def _obstacle_radius(doc: Mapping[str, Any]) -> float | None:
    """The Fig. 3 threshold [m]: the smallest obstacle radius of the run's config."""
    radii = [o.get("radius_m") for o in doc["config"].get("obstacles", []) or []]
    radii = [float(r) for r in radii if r is not None]
    return min(radii) if radii else None


def claims(
    results: Mapping[str, Mapping[str, Any]],
    coupled: Mapping[str, Mapping[str, Any]] | None = None,
    start_stretch: Mapping[str, float] | None = None,
) -> list[dict[str, Any]]:
    """One row per claim of the paper (:data:`CLAIM_IDS`) whose run is in ``results``.

    ``coupled``: the coupled-law runs by id (C1.7); ``start_stretch``: the largest edge stretch
    at t = 0 of each Fig. 1 run by id (C1.6; read from the run logs by :func:`build_report`).

    Each row: ``id``, ``figure`` ("1", "2", "3"), ``claim``, ``paper``, ``tolerance``,
    ``measured``, ``ok`` (True ✓ / False ✗: the measured value against the tolerance) and
    ``note`` (why it differs, or what the tolerance rests on).
    """
    coupled = coupled or {}
    rows: list[dict[str, Any]] = []
    for eid in FIG1_IDS:
        doc = results.get(eid)
        if doc is None:
            continue
        scen = _scenario(doc)
        var, drift = _max_drift(doc)
        rows.append(
            _row(
                _SCENARIO_IDS[eid],
                f"{eid}: only {_LABEL.get(COMMANDED.get(scen, ''), '?')} changes",
                "only the controlled variable changes in each case",
                f"every other variable's max_t |v(t) − v(0)| < {UNCOUPLED_LEVEL:g}",
                f"largest other drift: {_LABEL.get(var, '?')} {_fmt(drift)}",
                drift is not None and drift < UNCOUPLED_LEVEL,
                "see errors.png (log axis)",
            )
        )
    rot = results.get("fig1-rotation-v1")
    if rot is not None:
        at10, emin = _m(rot, "e_s_at_10s"), _m(rot, "e_s_min")
        ok = at10 is not None and abs(at10 - E_S_PAPER) <= E_S_REL_TOL * abs(E_S_PAPER)
        rows.append(
            _row(
                "C1.5",
                "fig1-rotation-v1: e_s drift of the discrete-time rotation control",
                "e_s = −2.3e-3 at t = 10 s",
                f"within {E_S_REL_TOL:.0%} of −2.3e-3 at t = 10 s",
                f"e_s(10 s) = {_fmt(at10)}; min e_s = {_fmt(emin)}",
                ok,
                "sign and order match and the minimum matches; the value at 10 s does not: with "
                "the paper's gains and semi-implicit Euler no initial rotation < π gives −2.3e-3 "
                "at 10 s (initial θ, shape and integrator are not published; method-notes E.1)",
            )
        )
    fig1 = [e for e in FIG1_IDS if e in results]
    if fig1:
        worst, fails, parts = None, [], []
        for eid in fig1:
            peak = _m(results[eid], "max_stretch_ratio")
            start = (start_stretch or {}).get(eid)
            limit = max(STRETCH_LIMIT, start) if start is not None else STRETCH_LIMIT
            if peak is None or peak > limit + 1e-9:
                fails.append(eid)
            worst = peak if worst is None or (peak is not None and peak > worst) else worst
            parts.append(
                f"{eid.split('-')[1]} {_fmt(peak)}"
                + (f" (t = 0: {_fmt(start)})" if start is not None else "")
            )
        rows.append(
            _row(
                "C1.6",
                "Fig. 1: the sheet evolves without undesired deformations",
                "undesired deformations are avoided (qualitative)",
                f"max edge length / rest length ≤ {STRETCH_LIMIT:g}, or ≤ its value at t = 0 "
                "when the start imposes more",
                "max edge stretch: " + ", ".join(parts),
                not fails,
                ("over the limit: " + ", ".join(fails) + "; " if fails else "")
                + f"{STRETCH_LIMIT:g} is the top of the D_max/rest range of method-notes A.5; "
                "the controller must not stretch the sheet beyond it or beyond the start; "
                "see top_view.png",
            )
        )
    crot = coupled.get("fig1-rotation-v1")
    if rot is not None and crot is not None:
        du, dc = _m(rot, "max_drift_e_s"), _m(crot, "max_drift_e_s")
        ratio = dc / du if du and dc is not None else None
        rows.append(
            _row(
                "C1.7",
                "fig1-rotation-v1: U_u is what keeps s constant while θ changes",
                "uncoupling needs U_u (Sect. III; Theorem 1)",
                "coupled law's e_s drift > the uncoupled law's",
                f"max e_s drift {_fmt(du)} (U_u) vs {_fmt(dc)} (no U_u): "
                + (f"{ratio:.0f}×" if ratio is not None else "—"),
                ratio is not None and ratio > 1.0,
                "coupled_vs_uncoupled.png",
            )
        )
    fig2 = results.get("fig2-transport-v1")
    if fig2 is not None:
        bad = _not_near_zero(fig2, e_g_bound=0.01)
        rows.append(
            _row(
                "C2.1",
                "Fig. 2: P_T reached with near-zero errors",
                "near-zero errors at 165 s",
                _bounds(0.01),
                _finals(fig2),
                not bad,
                ("outside: " + ", ".join(bad))
                if bad
                else "noise-free harness run; `--noise` is measured separately (docs)",
            )
        )
        errs = [_m(fig2, k) for k in ("collisions", "boundary_violations", "actuator_violations")]
        rows.append(
            _row(
                "C2.2",
                "Fig. 2: an accepted Robotarium run",
                "runs on the Robotarium",
                "0 collisions, 0 boundary, 0 actuator errors",
                f"collisions {_fmt(errs[0])}, boundary {_fmt(errs[1])}, actuator {_fmt(errs[2])}",
                all(e == 0 for e in errs),
            )
        )
    fig3 = results.get("fig3-obstacles-v1")
    if fig3 is not None:
        bad = _not_near_zero(fig3, e_g_bound=0.05)
        rows.append(
            _row(
                "C3.1",
                "Fig. 3: the errors settle to a stationary near-zero value",
                "stationary near-zero values",
                _bounds(0.05),
                _finals(fig3),
                not bad,
                ("outside: " + ", ".join(bad))
                if bad
                else "‖e_g‖ is the slowest mode (k1g = 0.01: pole −0.038 1/s, τ ≈ 26 s)",
            )
        )
        dmin, r = _m(fig3, "min_obstacle_distance_m"), _obstacle_radius(fig3)
        rows.append(
            _row(
                "C3.2",
                "Fig. 3: min mesh-node-to-obstacle-centre distance",
                "always above 0.16 m, the obstacles' radius",
                f"> {_fmt(r)} m (the run's smallest obstacle radius)",
                f"{_fmt(dmin, 4)} m",
                dmin is not None and r is not None and dmin > r,
                "see obstacle_distance.png",
            )
        )
        keys = ("collisions", "boundary_violations", "obstacle_hits", "qp_infeasible_count")
        errs = [_m(fig3, k) for k in keys]
        rows.append(
            _row(
                "C3.3",
                "Fig. 3: no collisions",
                "no collisions between the object and the obstacles",
                "0 collisions, 0 boundary, 0 robot–obstacle",
                f"collisions {_fmt(errs[0])}, boundary {_fmt(errs[1])}, "
                f"robot–obstacle {_fmt(errs[2])}; infeasible QPs {_fmt(errs[3])}",
                all(e == 0 for e in errs[:3]),
            )
        )
        cyc = fig3.get("timing", {}).get("control_cycle_ms", {}) or {}
        med = cyc.get("median")
        rows.append(
            _row(
                "C3.4",
                "Fig. 3: computation time per control cycle incl. CBFs",
                "4 ms (i7 3.2 GHz)",
                f"median ≤ {CYCLE_MS:g} ms",
                f"median {_fmt(med)} ms, p95 {_fmt(cyc.get('p95'))} ms",
                med is not None and med <= CYCLE_MS,
                "another machine (shared 2-core runner); controller + QP build + solve",
            )
        )
    return rows


def _bounds(e_g_bound: float) -> str:
    parts = [f"|{label}| < {bound:g}" for _key, bound, label in NEAR_ZERO]
    return ", ".join([parts[0].replace("|γ|", "γ"), f"‖e_g‖ < {e_g_bound:g} m", *parts[1:]])


def _finals(doc: Mapping[str, Any]) -> str:
    return (
        f"γ {_fmt(_m(doc, 'gamma_final'))} m², ‖e_g‖ {_fmt(_m(doc, 'e_g_final_m'))} m, "
        f"e_s {_fmt(_m(doc, 'e_s_final'))}, e_θ {_fmt(_m(doc, 'e_theta_final_rad'))} rad"
    )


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


#: Figures of each experiment folder, in report order (name, what it shows).
FIGURES = (
    ("top_view.png", "top view"),
    ("errors.png", "control errors"),
    ("velocities.png", "unicycle velocities"),
    ("obstacle_distance.png", "sheet–obstacle distance"),
    ("coupled_vs_uncoupled.png", "e_s, uncoupled vs coupled law"),
    ("animation.gif", "animation (GIF)"),
    ("animation.mp4", "animation (MP4)"),
)
_FIG_IDS = {
    "1": FIG1_IDS,
    "2": ("fig2-transport-v1",),
    "3": ("fig3-obstacles-v1",),
}
_FIG_TITLES = {
    "1": "Fig. 1: uncoupled control of γ, g, θ and s (simulation)",
    "2": "Fig. 2: transport without obstacles (Robotarium, no CBFs)",
    "3": "Fig. 3: transport around a static and a moving obstacle (Robotarium, CBFs)",
}
MARK = {True: "✓", False: "✗"}


def _cell(x: Any) -> str:
    """Table cell text: ``|`` escaped, newlines folded (GitHub-flavoured Markdown tables)."""
    return str(x).replace("|", "\\|").replace("\n", " ")


def coupled_overlays(out: str | Path, formats: Sequence[str] = ("png",)) -> list[Path]:
    """Render ``<id>/coupled_vs_uncoupled.png`` (and ``.pdf`` when ``formats`` names it; e_s of
    the uncoupled and the coupled law, :func:`analysis.figures.coupled_overlay_figure`) for
    every Fig. 1 id whose two saved run logs exist under ``out/<id>`` and ``out/coupled/<id>``;
    return the files written. Only the rotation case moves e_s; the other scenarios are drawn
    only for it."""
    from analysis.figures import coupled_overlay_figure, save
    from analysis.runlog import RunLog

    out = Path(out)
    paths: list[Path] = []
    eid = "fig1-rotation-v1"
    a, b = out / eid, out / "coupled" / eid
    if (a / "run.json").is_file() and (b / "run.json").is_file():
        fig = coupled_overlay_figure(RunLog.load(a), RunLog.load(b), "e_s")
        paths += save(fig, a, "coupled_vs_uncoupled", formats)
    return paths


def _start_stretch(out: Path, results: Mapping[str, Any]) -> dict[str, float]:
    """Largest edge stretch at the first sheet update of each saved Fig. 1 run log."""
    from analysis.runlog import RunLog

    found = {}
    for eid in FIG1_IDS:
        if eid in results and (out / eid / "run.json").is_file():
            log = RunLog.load(out / eid)
            if "sheet_max_stretch" in log and len(log["sheet_max_stretch"]):
                found[eid] = float(log["sheet_max_stretch"][0])
    return found


def _figure_links(fig: str, results: Mapping[str, Any], out: Path | None) -> list[str]:
    """Markdown links to the figures of figure ``fig`` (only existing files when ``out``)."""
    links = []
    for eid in _FIG_IDS[fig]:
        if eid not in results:
            continue
        items = []
        for name, what in FIGURES:
            rel = f"{eid}/{name}"
            if out is not None:
                if not (out / rel).is_file():
                    continue
            elif name.startswith(("coupled", "animation", "velocities", "obstacle")):
                continue  # without the folder: only the panels every run has
            items.append(f"[{what}]({rel})")
        if items:
            links.append(f"- `{eid}`: " + " · ".join(items))
    return links


def build_report(
    results: Mapping[str, Mapping[str, Any]],
    coupled: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    wall_s: float | None = None,
    jobs: int | None = None,
    out: str | Path | None = None,
    formats: Sequence[str] = ("png",),
) -> str:
    """The Markdown text of ``report.md``.

    One section per paper figure: links to its figures, then one table with a row per claim
    (:func:`claims`): the paper's statement, the tolerance, the measured value and ✓/✗. With
    ``out`` (the reproduce folder) the coupled-vs-uncoupled overlay is rendered first from the
    saved run logs (:func:`coupled_overlays`, in ``formats``) and only existing figures are
    linked.
    """
    coupled = coupled or {}
    out_dir = Path(out) if out is not None else None
    start_stretch: dict[str, float] = {}
    if out_dir is not None:
        coupled_overlays(out_dir, formats)
        start_stretch = _start_stretch(out_dir, results)
    lines = ["# Reproduction report", ""]
    lines.append(
        "Each claim of the paper (Herguedas et al., RA-L 2023) beside the value measured by "
        "`harness reproduce`, flagged ✓ (within the stated tolerance) or ✗ (outside it, with "
        "the reason). Claim ids are those of docs/experiments.md."
    )
    lines.append("")
    if wall_s is not None:
        lines.append(f"Wall time of this reproduction: {wall_s:.1f} s ({jobs or 1} process(es)).")
        lines.append("")
    rows = claims(results, coupled, start_stretch)
    for fig in ("1", "2", "3"):
        fig_rows = [r for r in rows if r["figure"] == fig]
        links = _figure_links(fig, results, out_dir)
        if not fig_rows and not links:
            continue
        lines += [f"## {_FIG_TITLES[fig]}", ""]
        if links:
            lines += ["Figures:", "", *links, ""]
        if fig_rows:
            lines += [
                "| id | claim | paper | tolerance | measured | | note |",
                "|---|---|---|---|---|:-:|---|",
            ]
            for r in fig_rows:
                cells = [r[k] for k in ("id", "claim", "paper", "tolerance", "measured")]
                cells += [MARK[bool(r["ok"])], r["note"]]
                lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
            lines.append("")
    setup = setup_rows(results)
    if setup:
        lines += ["## Setup: the paper's values beside the configs", ""]
        lines += ["| item | paper | config | |", "|---|---|---|---|"]
        lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in setup]
        lines.append("")
    if coupled:
        lines += ["## Coupled vs uncoupled (Fig. 1)", ""]
        lines.append(
            "Largest deviation of each variable the scenario does not command, "
            "max_t \\|v(t) − v(0)\\|, with the full law (U_u) and without U_u (coupled=True)."
        )
        lines.append("")
        lines += _coupled_table(results, coupled)
        lines.append("")
    lines += ["## Metrics", "", "| experiment | metric | value |", "|---|---|---:|"]
    for eid, doc in results.items():
        for key, value in doc["metrics"].items():
            if value is not None and not isinstance(value, (dict, list)):
                lines.append(f"| {eid} | {key} | {_cell(_fmt(value, 4))} |")
    lines.append("")
    return "\n".join(lines)
