"""Plots of a sweep's table (``harness sweep``): success rates, final errors, distances, heat map.

Reads the rows only (the table of :mod:`experiments.sweep`), never a live simulation. Every plot
is written as PNG + PDF with :func:`analysis.figures.save` (atomically).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from analysis.figures import save

__all__ = [
    "distance_histogram",
    "final_errors_boxplot",
    "success_heatmap",
    "success_rate_figure",
    "sweep_figures",
]

_LABELS = {
    "gamma_final": "|γ| [m²]",
    "e_g_final_m": "‖e_g‖ [m]",
    "e_s_final": "|e_s|",
    "e_theta_final_rad": "|e_θ| [rad]",
}


def _figure(w: float, h: float) -> Figure:
    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _ok(row: Mapping[str, Any]) -> bool:
    return row.get("verdict") != "failed"


def _grouped(rows: Sequence[Mapping[str, Any]], key: str) -> tuple[list[Any], list[float], list]:
    """Distinct values of ``key`` (sorted where they sort), success rates, run counts."""
    groups: dict[str, tuple[Any, list]] = {}
    for r in rows:
        groups.setdefault(json.dumps(r.get(key), sort_keys=True), (r.get(key), []))[1].append(r)
    items = list(groups.values())
    try:
        items.sort(key=lambda it: it[0])
    except TypeError:
        pass
    values = [v for v, _ in items]
    rates = [sum(map(_ok, g)) / len(g) for _, g in items]
    return values, rates, [len(g) for _, g in items]


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def success_rate_figure(rows: Sequence[Mapping[str, Any]], key: str, title: str = "") -> Figure:
    """Success rate [%] against the values of one varied key (a line for numbers, else bars).

    With random (continuous) values the runs are binned into up to 8 equal-count bins.
    """
    fig = _figure(4.2, 3.0)
    ax = fig.add_subplot()
    values, rates, counts = _grouped(rows, key)
    if _numeric(values) and len(values) > 12:  # random draws: equal-count bins
        x = np.array([r[key] for r in rows], dtype=float)
        ok = np.array([_ok(r) for r in rows], dtype=float)
        order = np.argsort(x)
        bins = np.array_split(order, min(8, len(order)))
        values = [float(np.mean(x[b])) for b in bins]
        rates = [float(np.mean(ok[b])) for b in bins]
        counts = [len(b) for b in bins]
    if _numeric(values):
        ax.plot(values, np.asarray(rates) * 100, "o-", color="#0072B2")
        if all(v > 0 for v in values) and max(values) / min(values) > 20:
            ax.set_xscale("log")
    else:
        pos = np.arange(len(values))
        ax.bar(pos, np.asarray(rates) * 100, color="#0072B2")
        ax.set_xticks(pos, [str(v) for v in values])
    for v, r, n in zip(values if _numeric(values) else range(len(values)), rates, counts):
        ax.annotate(
            f"n={n}",
            (v, r * 100),
            textcoords="offset points",
            xytext=(0, 5),
            ha="center",
            fontsize=7,
        )
    ax.set_ylim(-5, 110)
    ax.set_xlabel(key)
    ax.set_ylabel("success rate [%]")
    ax.grid(alpha=0.3)
    ax.set_title(title or f"success rate vs {key}", fontsize=9)
    return fig


def final_errors_boxplot(rows: Sequence[Mapping[str, Any]], title: str = "") -> Figure:
    """Box plot of the absolute final formation errors over all runs (log axis)."""
    fig = _figure(4.8, 3.0)
    ax = fig.add_subplot()
    data, labels = [], []
    for name, label in _LABELS.items():
        vals = np.abs(np.array([r[name] for r in rows if _finite(r.get(name))], dtype=float))
        if vals.size:
            data.append(np.maximum(vals, 1e-16))
            labels.append(label)
    if data:
        ax.boxplot(data, tick_labels=labels, whis=(5, 95), showfliers=True)
        ax.set_yscale("log")
    ax.set_ylabel("final error (whiskers p5–p95)")
    ax.grid(alpha=0.3, axis="y")
    ax.set_title(title or "final errors", fontsize=9)
    return fig


def distance_histogram(
    rows: Sequence[Mapping[str, Any]], d_min: float | None = None, title: str = ""
) -> Figure:
    """Histogram of each run's minimum robot-robot distance, with the D_min line."""
    fig = _figure(4.2, 3.0)
    ax = fig.add_subplot()
    vals = np.array(
        [r["min_robot_distance_m"] for r in rows if _finite(r.get("min_robot_distance_m"))],
        dtype=float,
    )
    if vals.size:
        ax.hist(vals, bins=min(30, max(5, vals.size // 3)), color="#009E73", alpha=0.8)
    if d_min is not None:
        ax.axvline(d_min, color="#D55E00", ls="--", label=f"D_min = {d_min:g} m")
        ax.legend(fontsize=8)
    ax.set_xlabel("minimum robot–robot distance [m]")
    ax.set_ylabel("runs")
    ax.grid(alpha=0.3)
    ax.set_title(title or "minimum pair distance", fontsize=9)
    return fig


def success_heatmap(
    rows: Sequence[Mapping[str, Any]], x_key: str, y_key: str, title: str = ""
) -> Figure:
    """Success rate over a 2-D grid of ``x_key`` x ``y_key`` (cells annotated)."""
    xs, _, _ = _grouped(rows, x_key)
    ys, _, _ = _grouped(rows, y_key)
    rate = np.full((len(ys), len(xs)), np.nan)
    for j, y in enumerate(ys):
        for i, x in enumerate(xs):
            cell = [r for r in rows if r.get(x_key) == x and r.get(y_key) == y]
            if cell:
                rate[j, i] = sum(map(_ok, cell)) / len(cell)
    fig = _figure(4.4, 3.4)
    ax = fig.add_subplot()
    im = ax.imshow(rate * 100, origin="lower", cmap="viridis", vmin=0, vmax=100, aspect="auto")
    for j in range(len(ys)):
        for i in range(len(xs)):
            if np.isfinite(rate[j, i]):
                ax.text(
                    i,
                    j,
                    f"{rate[j, i]:.0%}",
                    ha="center",
                    va="center",
                    color="w" if rate[j, i] < 0.6 else "k",
                    fontsize=8,
                )
    ax.set_xticks(range(len(xs)), [f"{x:g}" if _numeric([x]) else str(x) for x in xs])
    ax.set_yticks(range(len(ys)), [f"{y:g}" if _numeric([y]) else str(y) for y in ys])
    ax.set_xlabel(x_key)
    ax.set_ylabel(y_key)
    fig.colorbar(im, ax=ax, label="success rate [%]")
    ax.set_title(title or "success rate", fontsize=9)
    return fig


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _slug(key: str) -> str:
    return key.replace(".", "_")


def sweep_figures(
    spec, rows: Sequence[Mapping[str, Any]], out: str | Path, *, d_min: float | None = None
) -> list[str]:
    """Every plot of a sweep into ``out``; returns the written file names."""
    out = Path(out)
    written: list[str] = []
    label = f"{spec.name}: {len(rows)} runs"

    def put(fig: Figure, name: str) -> None:
        written.extend(p.name for p in save(fig, out, name))

    if not rows:
        return written
    for key in spec.varied:
        put(success_rate_figure(rows, key, f"{label} — success vs {key}"), f"success_{_slug(key)}")
    put(final_errors_boxplot(rows, f"{label} — final errors"), "final_errors")
    put(distance_histogram(rows, d_min, f"{label} — min pair distance"), "min_pair_distance")
    if len(spec.grid) == 2 and not spec.zip and not spec.random:
        x_key, y_key = list(spec.grid)
        put(success_heatmap(rows, x_key, y_key, f"{label} — success rate"), "success_heatmap")
    return written
