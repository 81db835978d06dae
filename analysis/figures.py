"""The paper's figure panels, drawn from a saved :class:`~analysis.runlog.RunLog` only.

Panels (each saved as PNG and PDF): ``top_view`` (sheet mesh and robot paths at the snapshot
times, obstacles where present), ``errors`` (γ, ‖e_g‖, e_s, e_θ), ``velocities`` (unicycle v and
ω, Robotarium runs), ``obstacle_distance`` (min mesh-node-to-obstacle-centre distance with the
obstacle radius line, runs with obstacles); ``animation.gif`` (PillowWriter) for Robotarium runs.
The paper rotates its top views by 90°; these are drawn unrotated, in arena coordinates.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from analysis.atomic import atomic_write
from analysis.runlog import RunLog

__all__ = [
    "ARENA",
    "animation",
    "errors_figure",
    "make_figures",
    "obstacle_distance_figure",
    "save",
    "snapshot_samples",
    "top_view_figure",
    "velocities_figure",
]

#: Robotarium arena (x_min, x_max, y_min, y_max) [m].
ARENA = (-1.6, 1.6, -1.0, 1.0)
_MESH = "#1f5fbf"


def _figure(w: float, h: float, layout: str | None = "constrained") -> Figure:
    fig = Figure(figsize=(w, h), layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, directory: str | Path, name: str) -> list[Path]:
    """Save ``fig`` as ``name.png`` and ``name.pdf`` in ``directory`` atomically; return both.

    Each file is rendered into a temporary beside it and moved into place, so an interrupted
    save leaves the previous file (or none), never a truncated one.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    paths = [directory / f"{name}.png", directory / f"{name}.pdf"]
    atomic_write(paths[0], lambda fh: fig.savefig(fh, format="png", dpi=130))
    atomic_write(paths[1], lambda fh: fig.savefig(fh, format="pdf"))
    return paths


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


def _draw_scene(ax, log: RunLog, t: float, *, paths: bool = True) -> None:
    """Mesh, robots, paths up to ``t`` and obstacles at ``t`` on ``ax`` (top view, xy)."""
    ts = log["t"]
    k, f = snapshot_samples(log, t)
    nodes = log["sheet_nodes"][f]
    ax.triplot(nodes[0], nodes[1], log["mesh_triangles"], color=_MESH, lw=0.4, alpha=0.8)
    P = log["P"]
    if paths:
        for i in range(P.shape[2]):
            ax.plot(P[: k + 1, 0, i], P[: k + 1, 1, i], lw=0.8, color="0.3")
    ax.plot(P[k, 0], P[k, 1], "o", ms=4, color="#d62728")
    if "x" in log:
        x = log["x"][k]
        ax.quiver(x[0], x[1], np.cos(x[2]), np.sin(x[2]), color="k", scale=25, width=0.004)
    if "obstacle_centers" in log:
        for c, r in zip(log["obstacle_centers"][k].T, log["obstacle_radii"]):
            ax.add_patch(Circle(c, r, fc="#f2a0a0", ec="#a00000", alpha=0.7))
    if log.config.get("kind") == "robotarium":
        x0, x1, y0, y1 = ARENA
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="k", lw=1))
        ax.set_xlim(x0 - 0.05, x1 + 0.05)
        ax.set_ylim(y0 - 0.05, y1 + 0.05)
    ax.set_aspect("equal")
    ax.set_title(f"t = {ts[k]:.1f} s")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def top_view_figure(log: RunLog, times: Sequence[float] | None = None) -> Figure:
    """Top views at ``times`` [s] (default: the config's ``snapshots_s``), one panel each."""
    times = list(times) if times is not None else _snapshot_times(log)
    fig = _figure(3.6 * len(times), 3.2)
    axes = fig.subplots(1, len(times), squeeze=False)[0]
    for ax, t in zip(axes, times):
        _draw_scene(ax, log, t)
    fig.suptitle(log.experiment)
    return fig


def errors_figure(log: RunLog) -> Figure:
    """γ [m²], ‖e_g‖ [m], e_s and e_θ [rad] against time."""
    t = log["t"]
    fig = _figure(6.4, 6.0)
    axes = fig.subplots(4, 1, sharex=True)
    series = (
        (log["gamma"], r"$\gamma$ [m$^2$]"),
        (np.linalg.norm(log["e_g"], axis=1), r"$\|e_g\|$ [m]"),
        (log["e_s"], r"$e_s$"),
        (log["e_theta"], r"$e_\theta$ [rad]"),
    )
    for ax, (y, label) in zip(axes, series):
        ax.plot(t, y, lw=1.2)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{log.experiment}: control errors")
    return fig


def velocities_figure(log: RunLog) -> Figure:
    """Unicycle linear v [m/s] and angular ω [rad/s] commands of each robot against time."""
    t, dxu = log["t"], log["dxu"]
    fig = _figure(6.4, 4.4)
    ax_v, ax_w = fig.subplots(2, 1, sharex=True)
    for i in range(dxu.shape[2]):
        ax_v.plot(t, dxu[:, 0, i], lw=0.9, label=f"robot {i}")
        ax_w.plot(t, dxu[:, 1, i], lw=0.9)
    ax_v.set_ylabel("v [m/s]")
    ax_w.set_ylabel(r"$\omega$ [rad/s]")
    ax_w.set_xlabel("t [s]")
    ax_v.legend(fontsize=7, ncol=3)
    for ax in (ax_v, ax_w):
        ax.grid(alpha=0.3)
    fig.suptitle(f"{log.experiment}: unicycle velocities")
    return fig


def obstacle_distance_figure(log: RunLog) -> Figure:
    """Minimum mesh-node-to-obstacle-centre distance [m] with the obstacle radius line."""
    t, d = log["t_sheet_metric"], log["sheet_obstacle_distance"]
    r = float(np.min(log["obstacle_radii"]))
    fig = _figure(6.4, 3.0)
    ax = fig.subplots()
    ax.plot(t, d, lw=1.2, label="min node–obstacle distance")
    ax.axhline(r, color="#a00000", ls="--", label=f"obstacle radius {r:.2f} m")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle(f"{log.experiment}: sheet–obstacle distance")
    return fig


def animation(log: RunLog, path: str | Path, *, max_frames: int = 60, fps: int = 8) -> Path:
    """Write a GIF of the top view over the logged sheet frames (at most ``max_frames``).

    The artists (mesh edges, paths, robots, obstacles) are created once and updated per frame.
    """
    from matplotlib.animation import PillowWriter
    from matplotlib.collections import LineCollection

    tf, ts = log["t_sheet"], log["t"]
    frames = np.unique(np.linspace(0, len(tf) - 1, min(max_frames, len(tf))).astype(int))
    # no layout engine: it would re-measure every text on every frame
    fig = _figure(5.6, 3.8, layout=None)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.13, top=0.92)
    ax = fig.subplots()
    edges = log["mesh_edges"]
    nodes = log["sheet_nodes"]
    P = log["P"]
    mesh = LineCollection([], colors=_MESH, linewidths=0.4)
    ax.add_collection(mesh)
    paths = [ax.plot([], [], lw=0.8, color="0.3")[0] for _ in range(P.shape[2])]
    (robots,) = ax.plot([], [], "o", ms=4, color="#d62728")
    circles = []
    if "obstacle_centers" in log:
        for r in log["obstacle_radii"]:
            circles.append(ax.add_patch(Circle((0, 0), r, fc="#f2a0a0", ec="#a00000", alpha=0.7)))
    if log.config.get("kind") == "robotarium":
        x0, x1, y0, y1 = ARENA
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="k", lw=1))
    else:
        xy = np.concatenate([nodes[:, :2].reshape(-1), P.reshape(-1)])
        lo, hi = float(np.min(xy)), float(np.max(xy))
        x0 = y0 = lo - 0.1
        x1 = y1 = hi + 0.1
    ax.set_xlim(x0 - 0.05, x1 + 0.05)
    ax.set_ylim(y0 - 0.05, y1 + 0.05)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    title = ax.set_title("")

    def draw(f: int):
        n = nodes[f]
        k = _nearest(ts, float(tf[f]))
        mesh.set_segments(np.stack([n[:2, edges[:, 0]].T, n[:2, edges[:, 1]].T], axis=1))
        for i, line in enumerate(paths):
            line.set_data(P[: k + 1, 0, i], P[: k + 1, 1, i])
        robots.set_data(P[k, 0], P[k, 1])
        for circ, c in zip(circles, log["obstacle_centers"][k].T if circles else ()):
            circ.set_center(c)
        title.set_text(f"{log.experiment}  t = {ts[k]:.1f} s")
        return ()

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Pillow writes the file in one go at the end, to a hidden temporary (its ".gif" suffix
    # selects the format) that replaces ``path`` only once complete.
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp.gif")
    os.close(fd)
    try:
        writer = PillowWriter(fps=fps)
        with writer.saving(fig, tmp, dpi=60):  # one draw per frame (grab_frame)
            for f in frames:
                draw(int(f))
                writer.grab_frame()
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def make_figures(log: RunLog, directory: str | Path, *, gif: bool = False) -> list[Path]:
    """Every panel that applies to ``log`` (PNG + PDF), and the GIF for Robotarium runs."""
    out: list[Path] = []
    out += save(top_view_figure(log), directory, "top_view")
    out += save(errors_figure(log), directory, "errors")
    if "dxu" in log:
        out += save(velocities_figure(log), directory, "velocities")
    if "sheet_obstacle_distance" in log:
        out += save(obstacle_distance_figure(log), directory, "obstacle_distance")
    if gif and log.config.get("kind") == "robotarium":
        out.append(animation(log, Path(directory) / "animation.gif"))
    return out
