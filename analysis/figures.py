"""The paper's figure panels, drawn from a saved :class:`~analysis.runlog.RunLog` only.

Panels (each saved as PNG, and as PDF on request; style of :mod:`analysis.style`; fixed
layouts, no layout engine):

- ``top_view``: the sheet (a blue mesh in Fig. 1; coloured by edge stretch, length over rest
  length, on the Robotarium), the robots' paths, start (○) and current (●) positions, the target
  P_T (×), obstacles and their paths, the arena outline; every snapshot on the same axes, zoomed
  to where the robots, the sheet, P_T and the obstacles are.
- ``errors``: Fig. 1: the commanded variable on a linear axis beside |v(t) − v(0)| of the three
  uncommanded ones on a log axis (round-off drifts of 1e-17 read as such); Robotarium runs:
  γ, ‖e_g‖, e_s, e_θ on a broken time axis (the transient, then the rest of the run compressed).
- ``velocities``: unicycle v and ω of each robot (broken time axis).
- ``obstacle_distance``: min mesh-node-to-obstacle-centre distance, with the obstacle radius
  read from the log (the Fig. 3 threshold) inside the y-range.
- :func:`coupled_overlay_figure`: e_s of the uncoupled and the coupled law (two run logs).
- :func:`animation`: ``animation.gif`` (Pillow) and ``animation.mp4`` (imageio-ffmpeg, when
  installed) of the top view with a time stamp in every frame.

Every title carries the run's provenance (:func:`analysis.style.caption`).
The paper rotates its top views by 90°; these are drawn unrotated, in arena coordinates.
"""

from __future__ import annotations

import functools
import math
import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch, Rectangle

from analysis import style
from analysis.atomic import atomic_write, current_umask
from analysis.metrics import COMMANDED
from analysis.runlog import RunLog
from formation.errors import ConfigError

__all__ = [
    "ARENA",
    "DEFAULT_FORMATS",
    "FORMATS",
    "animation",
    "coupled_overlay_figure",
    "errors_figure",
    "formats_for",
    "make_figures",
    "obstacle_distance_figure",
    "obstacle_threshold",
    "save",
    "snapshot_samples",
    "target_points",
    "time_break",
    "top_view_figure",
    "velocities_figure",
]

#: Robotarium arena (x_min, x_max, y_min, y_max) [m].
ARENA = (-1.6, 1.6, -1.0, 1.0)
_OI = style.OKABE_ITO
_MESH = _OI["blue"]
_PATH = "0.45"
_TARGET = _OI["vermillion"]
_OBST = _OI["orange"]
#: Drifts below this are drawn at it on the log axes (exact zeros have no logarithm).
DRIFT_FLOOR = 1e-18
#: Upper end of the band drawn as "round-off" on the drift axes (double precision on O(1) data).
ROUND_OFF = 1e-12
#: The report's uncoupling tolerance (analysis.report.UNCOUPLED_LEVEL), drawn on the drift axes.
DRIFT_TOL = 1e-2
#: Range of the stretch colour scale (edge length / rest length).
STRETCH_RANGE = (0.8, 1.2)
_LABEL = {
    "gamma": (r"$\gamma$", "m$^2$"),
    "e_g": (r"$\|e_g\|$", "m"),
    "e_s": (r"$e_s$", ""),
    "e_theta": (r"$e_\theta$", "rad"),
}


def _styled(func):
    """Run a figure function under :func:`analysis.style.rc` (artists read rcParams when made)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with style.rc():
            return func(*args, **kwargs)

    return wrapper


def _figure(w: float, h: float, layout: str | None = None) -> Figure:
    # whole pixels at the PNG resolution, so that the file is exactly figsize x DPI
    w, h = (round(v * style.DPI) / style.DPI for v in (w, h))
    fig = Figure(figsize=(w, h), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _margins(
    fig: Figure,
    *,
    left: float,
    right: float,
    top: float,
    bottom: float,
    nrows: int = 1,
    ncols: int = 1,
    wgap: float | None = None,
    hgap: float | None = None,
) -> dict[str, float]:
    """Gridspec keywords of an ``nrows`` × ``ncols`` grid whose margins and gaps are given in
    inches: a fixed layout (the text sizes are fixed, so are the margins they need), instead of
    a layout engine that measures every text of the figure at every save.

    ``wgap``/``hgap`` [in] between cells (None: the gridspec's own ``wspace``/``hspace``).
    """
    W, H = fig.get_size_inches()
    out = {"left": left / W, "right": 1.0 - right / W, "top": 1.0 - top / H, "bottom": bottom / H}
    if wgap is not None:
        cell_w = (W - left - right - (ncols - 1) * wgap) / ncols  # the mean cell width
        out["wspace"] = wgap / cell_w
    if hgap is not None:
        cell_h = (H - top - bottom - (nrows - 1) * hgap) / nrows
        out["hspace"] = hgap / cell_h
    return out


#: Fixed margins [in] of the time-axis panels: y tick labels and label on the left, the
#: two-line caption on top, x tick labels and label at the bottom.
_LEFT, _RIGHT, _TOP, _BOTTOM = 0.64, 0.1, 0.44, 0.42


#: The file formats :func:`save` writes.
FORMATS = ("png", "pdf")
#: What :func:`make_figures` writes unless asked for more (PDF embeds the fonts: slow).
DEFAULT_FORMATS = ("png",)


def formats_for(pdf: bool) -> tuple[str, ...]:
    """The figure formats of a run: :data:`DEFAULT_FORMATS`, or :data:`FORMATS` with ``--pdf``."""
    return FORMATS if pdf else DEFAULT_FORMATS


def save(
    fig: Figure, directory: str | Path, name: str, formats: Sequence[str] = FORMATS
) -> list[Path]:
    """Save ``fig`` as ``name.png`` (:data:`analysis.style.DPI`) and ``name.pdf`` (TrueType
    fonts embedded) in ``directory`` atomically; return the files written.

    Each file is rendered into a temporary beside it and moved into place, so an interrupted
    save leaves the previous file (or none), never a truncated one.

    ``formats``: the files to write, of ``"png"`` and ``"pdf"`` (the panels of a run are PNG
    only unless asked, see :func:`make_figures`). The figures of this module have fixed
    layouts; for a figure with a layout engine (constrained layout), the engine runs once, at
    the PNG's resolution, and is then held for every file: ``savefig`` would otherwise run it
    twice per file (a layout draw, then again in the real draw). The PNG is the same, pixel for
    pixel; the engine is put back after.
    """
    formats = _formats(formats)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / f"{name}.{ext}" for ext in formats]
    with style.rc():
        engine = fig.get_layout_engine()
        dpi = fig.get_dpi()
        try:
            if engine is not None and engine.__class__.__name__ != "PlaceHolderLayoutEngine":
                fig.set_dpi(style.DPI)
                fig.draw_without_rendering()  # the layout, with text measured at the PNG's DPI
                fig.set_layout_engine("none")  # keeps the positions just computed
            for path, ext in zip(paths, formats):
                if ext == "png":  # zlib level 3: the same pixels, ~5 % larger, ~2x faster
                    atomic_write(path, lambda fh: fig.savefig(fh, format="png", **_PNG))
                else:
                    atomic_write(path, lambda fh: fig.savefig(fh, format="pdf"))
        finally:
            fig.set_dpi(dpi)
            if fig.get_layout_engine() is not engine:
                fig.set_layout_engine(engine)
    return paths


#: savefig options of the PNG files (zlib level 3 instead of 6: the encoder was ~15 % of a
#: panel's save; lossless either way).
_PNG = {"dpi": style.DPI, "pil_kwargs": {"compress_level": 3}}


def _formats(formats: Sequence[str]) -> tuple[str, ...]:
    """``formats`` checked: a non-empty sequence of :data:`FORMATS`, each once, in order."""
    if isinstance(formats, str):
        formats = (formats,)
    out = tuple(formats)
    bad = [f for f in out if f not in FORMATS]
    if not out or bad or len(set(out)) != len(out):
        raise ConfigError(
            f"figure formats must be a non-empty list of distinct names out of {list(FORMATS)}, "
            f"got {list(out)!r}"
        )
    return out


def _nearest(times: np.ndarray, t: float) -> int:
    return int(np.argmin(np.abs(times - t)))


def _snapshot_times(log: RunLog) -> list[float]:
    snaps = [float(s) for s in log.config.get("snapshots_s", [])]
    return snaps or [float(log["t"][-1])]


def snapshot_samples(log: RunLog, t: float) -> tuple[int, int]:
    """Indices ``(k, f)`` of the robot sample nearest to ``t`` [s] and of the sheet frame
    nearest to that sample's time (the same time in logs written by the harness, which logs a
    sheet frame at every snapshot step)."""
    ts, tf = log["t"], log["t_sheet"]
    k = _nearest(ts, t)
    return k, _nearest(tf, float(ts[k]))


def target_points(log: RunLog) -> np.ndarray | None:
    """P_T = s_d R(θ_d) P_db + g_d 1ᵀ (2, N) [m] from the resolved config (``None`` if absent)."""
    tgt = log.config.get("target", {}) or {}
    if tgt.get("points") is None:
        return None
    Pd = np.asarray(tgt["points"], dtype=float)
    Pdb = Pd - Pd.mean(axis=1, keepdims=True)
    th = float(tgt.get("theta_d", 0.0))
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    g_d = np.asarray(tgt.get("g_d", [0.0, 0.0]), dtype=float)[:, None]
    return float(tgt.get("s_d", 1.0)) * R @ Pdb + g_d


def _robotarium(log: RunLog) -> bool:
    return log.config.get("kind") == "robotarium"


def _edge_stretch(log: RunLog, nodes: np.ndarray) -> np.ndarray | None:
    """Length over rest length of each mesh edge (E,) for sheet nodes (3, M)."""
    if "mesh_rest_nodes" not in log or "mesh_edges" not in log:
        return None
    e, rest = log["mesh_edges"], log["mesh_rest_nodes"]
    if rest.shape != nodes.shape:
        return None
    length = np.linalg.norm(nodes[:, e[:, 0]] - nodes[:, e[:, 1]], axis=0)
    rest_len = np.linalg.norm(rest[:, e[:, 0]] - rest[:, e[:, 1]], axis=0)
    return length / np.maximum(rest_len, 1e-12)


def _segments(log: RunLog, nodes: np.ndarray) -> np.ndarray:
    e = log["mesh_edges"]
    return np.stack([nodes[:2, e[:, 0]].T, nodes[:2, e[:, 1]].T], axis=1)


def _view_limits(log: RunLog, pad: float = 0.08) -> tuple[float, float, float, float]:
    """(x0, x1, y0, y1) [m] around the robots' paths, the logged sheet, P_T and the obstacles
    (circles included), clipped to the arena (plus a margin) on the Robotarium."""
    xs = [log["P"][:, 0].ravel()]
    ys = [log["P"][:, 1].ravel()]
    if "sheet_nodes" in log:
        xs.append(log["sheet_nodes"][:, 0].ravel())
        ys.append(log["sheet_nodes"][:, 1].ravel())
    pt = target_points(log)
    if pt is not None:
        xs.append(pt[0])
        ys.append(pt[1])
    if "obstacle_centers" in log:
        c, r = log["obstacle_centers"], float(np.max(log["obstacle_radii"]))
        xs += [c[:, 0].ravel() - r, c[:, 0].ravel() + r]
        ys += [c[:, 1].ravel() - r, c[:, 1].ravel() + r]
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    x0, x1, y0, y1 = x.min() - pad, x.max() + pad, y.min() - pad, y.max() + pad
    if _robotarium(log):
        a = ARENA
        x0, x1 = max(x0, a[0] - 0.05), min(x1, a[1] + 0.05)
        y0, y1 = max(y0, a[2] - 0.05), min(y1, a[3] + 0.05)
    return float(x0), float(x1), float(y0), float(y1)


def _draw_scene(ax, log: RunLog, t: float, norm: Normalize | None) -> LineCollection | None:
    """Sheet, robots, paths up to ``t``, P_T, obstacles at ``t`` and their paths on ``ax``.

    Returns the sheet's collection when it is coloured by stretch (for the colour bar).
    """
    k, f = snapshot_samples(log, t)
    nodes = log["sheet_nodes"][f]
    stretch = _edge_stretch(log, nodes) if norm is not None else None
    if stretch is not None:
        mesh = LineCollection(
            _segments(log, nodes), cmap=style.STRETCH_CMAP, norm=norm, linewidths=0.6, zorder=1
        )
        mesh.set_array(stretch)
    else:
        mesh = LineCollection(_segments(log, nodes), colors=_MESH, linewidths=0.4, alpha=0.8)
    ax.add_collection(mesh)
    P = log["P"]
    for i in range(P.shape[2]):
        ax.plot(P[: k + 1, 0, i], P[: k + 1, 1, i], lw=0.8, color=_PATH, zorder=2)
    ax.plot(P[0, 0], P[0, 1], "o", ms=4, mfc="none", mec="k", mew=0.8, zorder=3)
    ax.plot(P[k, 0], P[k, 1], "o", ms=4.5, color="k", zorder=4)
    if "x" in log:
        x = log["x"][k]
        ax.quiver(
            x[0], x[1], np.cos(x[2]), np.sin(x[2]), color="k", scale=30, width=0.004, zorder=4
        )
    pt = target_points(log)
    if pt is not None:
        ax.plot(pt[0], pt[1], "x", ms=6, mew=1.4, color=_TARGET, zorder=5)
    if "obstacle_centers" in log:
        C = log["obstacle_centers"]
        for j, r in enumerate(log["obstacle_radii"]):
            path = C[:, :, j]
            if np.ptp(path, axis=0).max() > 1e-9:
                ax.plot(path[:, 0], path[:, 1], ls=(0, (3, 2)), lw=0.9, color=_OBST, zorder=1)
            ax.add_patch(
                Circle(C[k, :, j], r, fc=_OBST, ec="k", lw=0.6, alpha=0.45, hatch="//", zorder=1)
            )
    if _robotarium(log):
        a = ARENA
        ax.add_patch(Rectangle((a[0], a[2]), a[1] - a[0], a[3] - a[2], fill=False, ec="k", lw=1.2))
    ax.set_aspect("equal")
    ax.set_title(f"t = {log['t'][k]:.1f} s")
    return mesh if stretch is not None else None


def _scene_legend(log: RunLog, stretch: bool, hatch: str = "//") -> tuple[list, list[str]]:
    h = [
        Line2D([], [], ls="", marker="o", ms=4.5, color="k"),
        Line2D([], [], ls="", marker="o", ms=4, mfc="none", mec="k"),
        Line2D([], [], color=_PATH, lw=0.8),
        Line2D([], [], ls="", marker="x", ms=6, mew=1.4, color=_TARGET),
        Line2D([], [], color=_OI["sky_blue"] if stretch else _MESH, lw=0.8),
    ]
    sheet = "sheet (stretch)" if stretch else "sheet"
    labels = ["robots", "start", "paths", "target $P_T$", sheet]
    if "obstacle_centers" in log:
        h += [Patch(fc=_OBST, ec="k", alpha=0.45, hatch=hatch)]
        h += [Line2D([], [], ls="--", color=_OBST)]
        labels += ["obstacles", "obstacle path"]
    if _robotarium(log) and _arena_in_view(_view_limits(log)):
        h.append(Patch(fill=False, ec="k"))
        labels.append("arena")
    return h, labels


def _arena_in_view(limits: tuple[float, float, float, float]) -> bool:
    """Whether an edge of the arena outline lies inside the view ``(x0, x1, y0, y1)`` [m]."""
    x0, x1, y0, y1 = limits
    a = ARENA
    return x0 <= a[0] or x1 >= a[1] or y0 <= a[2] or y1 >= a[3]


@_styled
def top_view_figure(log: RunLog, times: Sequence[float] | None = None) -> Figure:
    """Top views at ``times`` [s] (default: the config's ``snapshots_s``) on shared axes.

    One row of panels (two rows of two for four snapshots, so that each panel is ≥ 600 px wide
    in the PNG), one legend, and a stretch colour bar on the Robotarium.
    """
    times = list(times) if times is not None else _snapshot_times(log)
    if not times:
        raise ConfigError("top_view_figure: times must name at least one snapshot time [s]")
    n = len(times)
    ncols = 2 if n == 4 else min(n, 3)
    nrows = math.ceil(n / ncols)
    x0, x1, y0, y1 = _view_limits(log)
    aspect = (y1 - y0) / (x1 - x0)
    stretch = _robotarium(log) and "mesh_rest_nodes" in log
    # fixed layout [in]: y labels left; caption (2 lines) and panel title on top; a panel
    # title between rows; x labels, the colour bar and the legend below
    width, left, right, wgap, hgap = style.COL2, 0.6, 0.12, 0.12, 0.3
    top, below, bar, legend = 0.68, 0.42, 0.48 * stretch, 0.34
    panel_w = (width - left - right - (ncols - 1) * wgap) / ncols
    panel_h = panel_w * aspect  # the cell has the data's aspect: the equal-aspect box fills it
    bottom = below + bar + legend
    fig = _figure(width, top + nrows * panel_h + (nrows - 1) * hgap + bottom)
    grid = _margins(
        fig, left=left, right=right, top=top, bottom=bottom, nrows=nrows, ncols=ncols,
        wgap=wgap, hgap=hgap,
    )  # fmt: skip
    axes = fig.subplots(
        nrows, ncols, squeeze=False, sharex=True, sharey=True, gridspec_kw=grid
    ).ravel()
    norm = Normalize(*STRETCH_RANGE) if stretch else None
    mesh = None
    for ax, t in zip(axes, times):
        mesh = _draw_scene(ax, log, t, norm) or mesh
    for ax in axes[n:]:
        ax.set_visible(False)
    for ax in axes:
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    for r in range(nrows):
        axes[r * ncols].set_ylabel("y [m]")
    for ax in axes[(nrows - 1) * ncols :]:
        ax.set_xlabel("x [m]")
    H = fig.get_size_inches()[1]
    if mesh is not None:
        span = grid["right"] - grid["left"]
        cax = fig.add_axes(
            (grid["left"] + 0.25 * span, (legend + bar - 0.16) / H, 0.5 * span, 0.09 / H)
        )
        cb = fig.colorbar(mesh, cax=cax, orientation="horizontal", extend="both")
        cb.set_label("sheet edge length / rest length")
    h, labels = _scene_legend(log, mesh is not None)
    fig.legend(
        h, labels, loc="lower center", bbox_to_anchor=(0.5, 0.04 / H), ncol=min(len(h), 8),
        handlelength=1.6, borderaxespad=0.0,
    )  # fmt: skip
    fig.suptitle(style.caption(log, "top view"))
    return fig


def time_break(log: RunLog, fraction: float = 0.1, step: float = 10.0) -> float | None:
    """End [s] of the transient: the last time any of γ, ‖e_g‖, |e_s|, |e_θ| or a robot speed
    exceeds ``fraction`` of its maximum, rounded up to ``step``; ``None`` when that leaves less
    than a quarter of the run after it (a plain time axis then shows the transient)."""
    t = log["t"]
    mags = [_magnitude(log, n) for n in ("gamma", "e_g", "e_s", "e_theta")]
    mags.append(np.linalg.norm(log["V"], axis=1).max(axis=1))
    end = 0.0
    for m in mags:
        out = np.flatnonzero(m > fraction * np.max(m)) if np.max(m) > 0 else np.array([], int)
        if out.size:
            end = max(end, float(t[out[-1]]))
    tb = step * math.ceil(max(end, step) / step)
    return tb if tb <= 0.75 * float(t[-1]) else None


def _magnitude(log: RunLog, name: str) -> np.ndarray:
    x = np.asarray(log[name], dtype=float)
    return np.linalg.norm(x, axis=1) if x.ndim == 2 else np.abs(x)


def _time_margins(
    fig: Figure, t_b: float | None, *, right: float, nrows: int = 1, hgap: float | None = None
) -> dict[str, float]:
    """The fixed margins of a :func:`_time_grid` (``right`` [in]; 0.3 in between the two parts
    of a broken axis, room for both parts' tick labels at the break)."""
    ncols, wgap = (2, 0.3) if t_b is not None else (1, None)
    return _margins(
        fig, left=_LEFT, right=right, top=_TOP, bottom=_BOTTOM, nrows=nrows, ncols=ncols,
        wgap=wgap, hgap=hgap,
    )  # fmt: skip


def _time_grid(fig: Figure, nrows: int, t_b: float | None, **kwargs):
    """A gridspec of ``nrows`` time-axis rows: one column, or two (3 : 1) for a broken axis."""
    if t_b is None:
        return fig.add_gridspec(nrows, 1, **kwargs)
    kwargs.setdefault("wspace", 0.03)
    return fig.add_gridspec(nrows, 2, width_ratios=[3, 1], **kwargs)


class _TimeAxes:
    """Row ``row`` of a :func:`_time_grid`: a time axis in one part, or in two parts
    ``[0, t_b]`` and ``[t_b, T]`` (compressed, after break marks) sharing y; ``plot`` draws
    into both."""

    def __init__(self, fig: Figure, gs, row: int, t: np.ndarray, t_b: float | None, sharex=None):
        self.t_end = float(t[-1])
        self.t_b = t_b
        if t_b is None:
            self.axes = [fig.add_subplot(gs[row, 0], sharex=sharex.axes[0] if sharex else None)]
        else:
            a = fig.add_subplot(gs[row, 0], sharex=sharex.axes[0] if sharex else None)
            b = fig.add_subplot(gs[row, 1], sharey=a, sharex=sharex.axes[1] if sharex else None)
            self.axes = [a, b]
            a.spines["right"].set_visible(False)
            b.spines["left"].set_visible(False)
            b.tick_params(left=False, labelleft=False)
            for ax, xs, w in ((a, 1.0, 0.008), (b, 0.0, 0.024)):  # break marks on both spines
                kw = dict(transform=ax.transAxes, color="k", lw=0.8, clip_on=False)
                ax.plot([xs - w, xs + w], [-0.03, 0.03], **kw)
                ax.plot([xs - w, xs + w], [0.97, 1.03], **kw)

    def plot(self, t, y, *args, **kwargs):
        lines = [ax.plot(t, y, *args, **kwargs)[0] for ax in self.axes]
        return lines[0]

    def finish(self, ylabel: str, xlabel: bool) -> None:
        a = self.axes[0]
        a.set_ylabel(ylabel)
        if self.t_b is None:
            a.set_xlim(0.0, self.t_end)
        else:
            a.set_xlim(0.0, self.t_b)
            self.axes[1].set_xlim(self.t_b, self.t_end)
        for ax in self.axes:
            ax.tick_params(labelbottom=xlabel)
        if xlabel:
            a.set_xlabel("t [s]" if self.t_b is None else f"t [s] (broken at {self.t_b:g} s)")

    def axhline(self, y, **kwargs):
        for ax in self.axes:
            ax.axhline(y, **kwargs)


def _drift(log: RunLog, name: str) -> np.ndarray:
    x = np.asarray(log[name], dtype=float)
    d = x - x[0]
    return np.linalg.norm(d, axis=1) if x.ndim == 2 else np.abs(d)


@_styled
def errors_figure(log: RunLog) -> Figure:
    """Formation errors against time.

    Fig. 1 runs (``initial.scenario``): the commanded variable on a linear axis, and the drift
    ``|v(t) − v(0)|`` of the three others on a log axis (values below :data:`DRIFT_FLOOR` drawn
    at it), so "only the commanded variable changes" reads at a glance. Otherwise γ [m²],
    ‖e_g‖ [m], e_s and e_θ [rad] on a broken time axis (:func:`time_break`).
    """
    t = log["t"]
    scenario = (log.config.get("initial", {}) or {}).get("scenario")
    law = "coupled law (no $U_u$)" if log.config.get("coupled") else "uncoupled law"
    if scenario in COMMANDED:
        cmd = COMMANDED[scenario]
        fig = _figure(style.COL2, 2.7)
        grid = _margins(fig, left=0.62, right=_RIGHT, top=0.64, bottom=_BOTTOM, ncols=2, wgap=0.8)
        ax_c, ax_d = fig.subplots(1, 2, gridspec_kw=grid)
        name, unit = _LABEL[cmd]
        y = _magnitude(log, cmd) if cmd == "e_g" else log[cmd]
        ax_c.plot(t, y, color="k", lw=1.3, label=f"{name} (commanded)")
        ax_c.set_ylabel(f"{name} [{unit}]" if unit else name)
        ax_c.set_title(f"commanded: {name} (linear axis)")
        ax_c.legend(loc="upper right")
        for i, var in enumerate(v for v in ("gamma", "e_g", "e_s", "e_theta") if v != cmd):
            d = np.maximum(_drift(log, var), DRIFT_FLOOR)
            lab, u = _LABEL[var]
            ax_d.semilogy(t, d, color=style.colour(i), label=f"|Δ{lab}|" + (f" [{u}]" if u else ""))
        top = max(1.0, 3.0 * max(float(np.max(_drift(log, v))) for v in _LABEL if v != cmd))
        ax_d.set_ylim(DRIFT_FLOOR / 3, top)
        # a fixed range: round-off (~1e-16) reads as the floor it is, not as a noisy signal
        ax_d.axhspan(DRIFT_FLOOR / 3, ROUND_OFF, color="0.85", alpha=0.6, lw=0)
        note = f"round-off (< {ROUND_OFF:g}); zeros drawn at {DRIFT_FLOOR:g}"
        ax_d.text(0.99, ROUND_OFF / 3, note, transform=ax_d.get_yaxis_transform(), ha="right",
                  va="top", fontsize=6.5, color="0.3")  # fmt: skip
        ax_d.axhline(DRIFT_TOL, color="k", ls=":", lw=0.9, label=f"report tolerance {DRIFT_TOL:g}")
        ax_d.set_ylabel(r"$|v(t) - v(0)|$")
        ax_d.set_title("uncommanded: drift from t = 0 (log axis)")
        ax_d.legend(loc="center left", ncol=2)
        for ax in (ax_c, ax_d):
            ax.set_xlabel("t [s]")
            ax.set_xlim(0.0, float(t[-1]))
        fig.suptitle(style.caption(log, f"control errors, {law}"))
        return fig
    fig = _figure(style.COL2, 5.2)
    t_b = time_break(log)
    m = _time_margins(fig, t_b, right=_RIGHT, nrows=4, hgap=0.2)
    gs = _time_grid(fig, 4, t_b, **m)
    series = (
        (log["gamma"], r"$\gamma$ [m$^2$]"),
        (_magnitude(log, "e_g"), r"$\|e_g\|$ [m]"),
        (log["e_s"], r"$e_s$"),
        (log["e_theta"], r"$e_\theta$ [rad]"),
    )
    prev = None
    for row, (y, label) in enumerate(series):
        ta = _TimeAxes(fig, gs, row, t, t_b, sharex=prev)
        ta.plot(t, y, color=style.colour(row), lw=1.2)
        ta.axhline(0.0, color="k", lw=0.5, alpha=0.5)
        ta.finish(label, xlabel=row == 3)
        prev = ta
    fig.suptitle(style.caption(log, f"control errors, {law}"))
    return fig


@_styled
def velocities_figure(log: RunLog) -> Figure:
    """Unicycle linear v [m/s] and angular ω [rad/s] commands of each robot (broken time axis)."""
    t, dxu = log["t"], log["dxu"]
    fig = _figure(style.COL2, 3.6)
    t_b = time_break(log)
    m = _time_margins(fig, t_b, right=1.0, nrows=2, hgap=0.16)
    gs = _time_grid(fig, 2, t_b, **m)
    tv = _TimeAxes(fig, gs, 0, t, t_b)
    tw = _TimeAxes(fig, gs, 1, t, t_b, sharex=tv)
    lines = []
    for i in range(dxu.shape[2]):
        lines.append(tv.plot(t, dxu[:, 0, i], lw=0.9, color=style.colour(i)))
        tw.plot(t, dxu[:, 1, i], lw=0.9, color=style.colour(i))
    tv.finish("v [m/s]", xlabel=False)
    tw.finish(r"$\omega$ [rad/s]", xlabel=True)
    fig.legend(
        lines, [f"robot {i}" for i in range(len(lines))], loc="center right",
        bbox_to_anchor=(1.0, 0.5), ncol=1, borderaxespad=0.4,
    )  # fmt: skip
    fig.suptitle(style.caption(log, "unicycle velocities"))
    return fig


def obstacle_threshold(log: RunLog) -> float:
    """The Fig. 3 threshold [m]: the smallest obstacle radius of the run (from its log, else its
    config's ``obstacles``)."""
    if "obstacle_radii" in log and np.size(log["obstacle_radii"]):
        return float(np.min(log["obstacle_radii"]))
    radii = [float(o["radius_m"]) for o in log.config.get("obstacles", [])]
    if not radii:
        raise ConfigError(f"run {log.experiment!r} has no obstacles: no distance threshold")
    return min(radii)


@_styled
def obstacle_distance_figure(log: RunLog) -> Figure:
    """Minimum mesh-node-to-obstacle-centre distance [m] with the obstacle radius line."""
    t, d = log["t_sheet_metric"], log["sheet_obstacle_distance"]
    r = obstacle_threshold(log)
    fig = _figure(style.COL2, 2.6)
    t_b = time_break(log)
    m = _time_margins(fig, t_b, right=_RIGHT)
    ta = _TimeAxes(fig, _time_grid(fig, 1, t_b, **m), 0, log["t"], t_b)
    ta.plot(t, d, lw=1.2, color=_OI["blue"], label="min node–obstacle distance")
    ta.axhline(r, color=_OI["vermillion"], ls="--", lw=1.2, label=f"obstacle radius {r:.2f} m")
    k = int(np.argmin(d))
    lo, hi = min(r, float(d[k])), float(np.max(d))
    span = max(hi - lo, 1e-3)
    for ax in ta.axes:
        ax.axhspan(lo - 0.5 * span, r, color=_OI["vermillion"], alpha=0.08, lw=0)
        ax.plot(t[k], d[k], "v", color="k", ms=5, zorder=5)
    ta.axes[0].set_ylim(lo - 0.12 * span, hi + 0.08 * span)
    ta.finish("distance [m]", xlabel=True)
    # the label goes on the part of a broken axis that holds the minimum, on the side of it
    # that stays inside the figure
    ax = ta.axes[1] if t_b is not None and t[k] > t_b else ta.axes[0]
    x0, x1 = ax.get_xlim()
    right = (t[k] - x0) > 0.55 * (x1 - x0)
    ax.annotate(
        f"min {d[k]:.3f} m at t = {t[k]:.1f} s",
        (t[k], d[k]),
        xytext=(-8 if right else 8, 10),
        textcoords="offset points",
        ha="right" if right else "left",
        fontsize=7,
    )
    ta.axes[0].legend(loc="upper left")
    fig.suptitle(style.caption(log, "sheet–obstacle distance"))
    return fig


@_styled
def coupled_overlay_figure(uncoupled: RunLog, coupled: RunLog, variable: str = "e_s") -> Figure:
    """``variable`` against time for the uncoupled law and the coupled law (no U_u), the runs
    of one scenario: linear values on the left, |v(t) − v(0)| on a log axis on the right; the
    caption gives both maximum drifts and their ratio."""
    if variable not in _LABEL:
        raise ConfigError(f"coupled_overlay_figure: variable must be one of {list(_LABEL)}")
    if uncoupled.experiment != coupled.experiment:
        raise ConfigError(
            f"coupled_overlay_figure: runs of different experiments "
            f"({uncoupled.experiment!r}, {coupled.experiment!r})"
        )
    if bool(uncoupled.config.get("coupled")) or not bool(coupled.config.get("coupled")):
        raise ConfigError(
            "coupled_overlay_figure: expected (uncoupled, coupled) runs, got coupled = "
            f"{uncoupled.config.get('coupled')!r}, {coupled.config.get('coupled')!r}"
        )
    name, unit = _LABEL[variable]
    du, dc = _drift(uncoupled, variable), _drift(coupled, variable)
    mu, mc = float(np.max(du)), float(np.max(dc))
    ratio = mc / mu if mu > 0 else math.inf
    fig = _figure(style.COL2, 2.9)
    grid = _margins(fig, left=0.62, right=_RIGHT, top=0.56, bottom=_BOTTOM, ncols=2, wgap=0.8)
    ax_l, ax_r = fig.subplots(1, 2, gridspec_kw=grid)
    specs = (
        (uncoupled, du, "uncoupled (with $U_u$)", style.colour(0), "-"),
        (coupled, dc, "coupled (no $U_u$)", style.colour(3), "--"),
    )
    for log, d, lab, col, ls in specs:
        y = _magnitude(log, variable) if variable == "e_g" else log[variable]
        ax_l.plot(log["t"], y, color=col, ls=ls, lw=1.3, label=lab)
        ax_r.semilogy(log["t"], np.maximum(d, DRIFT_FLOOR), color=col, ls=ls, lw=1.3, label=lab)
    ax_l.set_ylabel(f"{name} [{unit}]" if unit else name)
    ax_r.set_ylabel(f"|{name}(t) − {name}(0)|")
    ax_l.legend(loc="best")
    for ax in (ax_l, ax_r):
        ax.set_xlabel("t [s]")
        ax.set_xlim(0.0, float(uncoupled["t"][-1]))
    fig.suptitle(
        style.caption(uncoupled, f"{name}: uncoupled vs coupled law")
        + f"\nmax drift {mu:.2e} (uncoupled) vs {mc:.2e} (coupled): "
        f"{ratio:.0f}× larger without $U_u$"
    )
    return fig


def animation(
    log: RunLog,
    path: str | Path,
    *,
    max_frames: int = 60,
    fps: int = 8,
    mp4: bool = True,
    size_px: tuple[int, int] = (960, 560),
) -> list[Path]:
    """Write ``path`` (a GIF) and, with ``mp4`` and imageio-ffmpeg installed, the same frames as
    an MP4 beside it; return the files written.

    ``max_frames`` frames (evenly spaced over the logged sheet frames) of ``size_px`` pixels
    (width, height; multiples of 16 suit H.264), each with its time stamp. The artists are made
    once; the static ones are rendered once and each frame blits the moving ones (sheet, paths,
    robots, obstacles, stamp) over them; each frame is given to both encoders (Pillow for the
    GIF, one palette for all frames; imageio-ffmpeg for the MP4).
    """
    w_px, h_px = (int(v) for v in size_px)
    if w_px < 16 or h_px < 16:
        raise ConfigError(f"animation: size_px must be at least 16 x 16 pixels, got {size_px!r}")
    if max_frames < 1:
        raise ConfigError(f"animation: max_frames must be >= 1, got {max_frames!r}")
    tf, ts = log["t_sheet"], log["t"]
    frames = np.unique(np.linspace(0, len(tf) - 1, min(max_frames, len(tf))).astype(int))
    dpi = 100
    with style.rc(**{"font.size": 12, "axes.labelsize": 12, "xtick.labelsize": 11,
                     "ytick.labelsize": 11, "legend.fontsize": 10}):  # fmt: skip
        # no layout engine: it would re-measure every text on every frame
        fig = _figure(w_px / dpi, h_px / dpi, layout=None)
        fig.subplots_adjust(left=0.08, right=0.80, bottom=0.11, top=0.90)
        ax = fig.subplots()
        nodes, P = log["sheet_nodes"], log["P"]
        stretch = _robotarium(log) and "mesh_rest_nodes" in log
        norm = Normalize(*STRETCH_RANGE)
        if stretch:
            mesh = LineCollection([], cmap=style.STRETCH_CMAP, norm=norm, linewidths=0.8)
        else:
            mesh = LineCollection([], colors=_MESH, linewidths=0.6)
        ax.add_collection(mesh)
        paths = [ax.plot([], [], lw=1.0, color=_PATH)[0] for _ in range(P.shape[2])]
        ax.plot(P[0, 0], P[0, 1], "o", ms=6, mfc="none", mec="k")
        (robots,) = ax.plot([], [], "o", ms=7, color="k")
        pt = target_points(log)
        if pt is not None:
            ax.plot(pt[0], pt[1], "x", ms=9, mew=2, color=_TARGET)
        circles = []
        if "obstacle_centers" in log:
            C = log["obstacle_centers"]
            for j, r in enumerate(log["obstacle_radii"]):
                if np.ptp(C[:, :, j], axis=0).max() > 1e-9:
                    ax.plot(C[:, 0, j], C[:, 1, j], ls="--", lw=1.0, color=_OBST)
                # no hatch here: Agg redraws hatching slowly, once per frame
                circles.append(ax.add_patch(Circle((0, 0), r, fc=_OBST, ec="k", alpha=0.55)))
        if _robotarium(log):
            a = ARENA
            ax.add_patch(Rectangle((a[0], a[2]), a[1] - a[0], a[3] - a[2], fill=False, ec="k"))
        x0, x1, y0, y1 = _view_limits(log)
        # widen the shorter side so that the view fills the axes box at equal aspect
        box = ax.get_position()
        box_aspect = (box.height * h_px) / (box.width * w_px)
        if (y1 - y0) / (x1 - x0) < box_aspect:
            grow = 0.5 * ((x1 - x0) * box_aspect - (y1 - y0))
            y0, y1 = y0 - grow, y1 + grow
        else:
            grow = 0.5 * ((y1 - y0) / box_aspect - (x1 - x0))
            x0, x1 = x0 - grow, x1 + grow
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        h, labels = _scene_legend(log, stretch, hatch="")
        fig.legend(h, labels, loc="upper left", bbox_to_anchor=(0.81, 0.90), borderaxespad=0)
        if stretch:
            cax = fig.add_axes((0.83, 0.12, 0.025, 0.30))
            fig.colorbar(mesh, cax=cax, extend="both").set_label("stretch")
        fig.suptitle(style.caption(log), fontsize=11)
        stamp = ax.text(
            0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=14, fontweight="bold",
            bbox=dict(fc="white", ec="0.5", alpha=0.9),
        )  # fmt: skip
        edges = log["mesh_edges"]
        rest = log["mesh_rest_nodes"] if stretch else None
        rest_len = (
            np.linalg.norm(rest[:, edges[:, 0]] - rest[:, edges[:, 1]], axis=0) if stretch else None
        )
        # blitting: the static artists (axes, legend, colour bar, P_T, paths of the obstacles)
        # are rendered once; each frame restores them and draws only the moving artists
        # the mesh's segments live in one buffer: LineCollection keeps each segment's Path on
        # a view of its row (float64 input is not copied), so a frame fills the buffer in place
        # instead of making a Path per edge; checked, else set_segments per frame
        seg = np.empty((len(edges), 2, 2))
        mesh.set_segments(seg)
        in_place = all(np.shares_memory(p.vertices, seg) for p in mesh.get_paths())
        moving = [*circles, mesh, *paths, robots, stamp]
        for artist in moving:
            artist.set_animated(True)
        canvas = fig.canvas
        canvas.draw()
        background = canvas.copy_from_bbox(fig.bbox)
        images = []
        for f in frames:
            n = nodes[int(f)]
            k = _nearest(ts, float(tf[int(f)]))
            if in_place:
                np.copyto(seg[:, 0], n[:2, edges[:, 0]].T)
                np.copyto(seg[:, 1], n[:2, edges[:, 1]].T)
                mesh.stale = True
            else:
                mesh.set_segments(_segments(log, n))
            if stretch:
                mesh.set_array(
                    np.linalg.norm(n[:, edges[:, 0]] - n[:, edges[:, 1]], axis=0) / rest_len
                )
            for i, line in enumerate(paths):
                line.set_data(P[: k + 1, 0, i], P[: k + 1, 1, i])
            robots.set_data(P[k, 0], P[k, 1])
            for j, circ in enumerate(circles):
                circ.set_center(log["obstacle_centers"][k, :, j])
            stamp.set_text(f"t = {ts[k]:6.1f} s")
            canvas.restore_region(background)
            for artist in moving:
                ax.draw_artist(artist)
            images.append(np.array(canvas.buffer_rgba()))  # RGBA: one contiguous copy
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pil = _paletted(images)

    def write_gif(fh):
        pil[0].save(
            fh, format="GIF", save_all=True, append_images=pil[1:], duration=int(1000 / fps),
            loop=0, optimize=False, disposal=1,
        )  # fmt: skip

    atomic_write(path, write_gif)
    out = [path]
    if mp4:
        written = _write_mp4(images, path.with_suffix(".mp4"), fps)
        if written is not None:
            out.append(written)
    return out


def _paletted(images: list[np.ndarray]) -> list:
    """The RGB(A) frames (h, w, 3 or 4; alpha ignored) as palette images sharing one 128-colour
    palette (no flicker between frames), made from the first, middle and last frames. Pixels
    are mapped through a 32³ lookup table of the palette (5 bits per channel, one flat 15-bit
    index per pixel), not quantized one frame at a time."""
    from PIL import Image

    picks = (images[0], images[len(images) // 2], images[-1])
    sample = Image.fromarray(np.concatenate([np.ascontiguousarray(im[..., :3]) for im in picks]))
    palette = sample.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    centres = (np.arange(32, dtype=np.uint8) << 3) + 4
    grid = np.stack(np.meshgrid(centres, centres, centres, indexing="ij"), axis=-1)
    lut_img = Image.fromarray(grid.reshape(128, 256, 3)).quantize(
        palette=palette, dither=Image.Dither.NONE
    )
    lut = np.asarray(lut_img, dtype=np.uint8).reshape(-1)  # index (r >> 3) * 1024 + ...
    colours = palette.getpalette()
    out = []
    index = np.empty(images[0].shape[:2], dtype=np.uint16)
    part = np.empty_like(index)
    for im in images:
        np.right_shift(im[..., 0], 3, out=index, dtype=np.uint16)
        np.left_shift(index, 10, out=index)
        np.right_shift(im[..., 1], 3, out=part, dtype=np.uint16)
        np.left_shift(part, 5, out=part)
        np.bitwise_or(index, part, out=index)
        np.right_shift(im[..., 2], 3, out=part, dtype=np.uint16)
        np.bitwise_or(index, part, out=index)
        frame = Image.fromarray(lut[index], mode="P")
        frame.putpalette(colours)
        out.append(frame)
    return out


def _write_mp4(images: list[np.ndarray], path: Path, fps: int) -> Path | None:
    """H.264 MP4 of ``images`` (RGB or RGBA, equal sizes; alpha dropped) through imageio-ffmpeg;
    ``None`` when the optional ``video`` extra (imageio, imageio-ffmpeg) is not installed."""
    try:
        import imageio.v2 as iio
        import imageio_ffmpeg  # noqa: F401  (the ffmpeg plugin's binary)
    except ImportError:
        return None
    # ffmpeg picks the container from the suffix: the temporary keeps ".mp4"
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp.mp4")
    os.fchmod(fd, 0o666 & ~current_umask())  # the usual mode under the umask, not mkstemp's 0600
    os.close(fd)
    try:
        with iio.get_writer(
            tmp, format="FFMPEG", fps=fps, codec="libx264", quality=7, macro_block_size=1,
            pixelformat="yuv420p", ffmpeg_log_level="error",
            ffmpeg_params=["-preset", "veryfast"],
        ) as writer:  # fmt: skip
            for im in images:  # RGBA as rendered (ffmpeg drops the alpha: no RGB copy here)
                writer.append_data(im)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def make_figures(
    log: RunLog,
    directory: str | Path,
    *,
    gif: bool = False,
    formats: Sequence[str] = DEFAULT_FORMATS,
    panels: bool = True,
) -> list[Path]:
    """Every panel that applies to ``log`` in ``formats`` (default PNG only; ``("png", "pdf")``
    adds the PDFs, with TrueType fonts embedded), and the GIF (+ MP4) for Robotarium runs with
    ``gif``; return the files written. ``panels=False`` draws the animation only (``harness
    reproduce`` draws a run's panels and its animation in two processes)."""
    formats = _formats(formats)
    out: list[Path] = []
    with style.rc():
        if panels:
            out += save(top_view_figure(log), directory, "top_view", formats)
            out += save(errors_figure(log), directory, "errors", formats)
        if panels and "dxu" in log:
            out += save(velocities_figure(log), directory, "velocities", formats)
        if panels and "sheet_obstacle_distance" in log:
            out += save(obstacle_distance_figure(log), directory, "obstacle_distance", formats)
    if gif and _robotarium(log):
        out += animation(log, Path(directory) / "animation.gif")
    return out
