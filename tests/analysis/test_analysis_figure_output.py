"""Figure output: ``save`` lays a figure out once for both files and writes the same PNG as a
plain ``savefig``; the MP4 temporary gets the usual mode under the umask."""

import importlib.util
import io
import os
import stat

import numpy as np
import pytest
from PIL import Image

from analysis import style
from analysis.figures import (
    animation,
    errors_figure,
    obstacle_distance_figure,
    save,
    top_view_figure,
    velocities_figure,
)
from analysis.runlog import RunLog


def _log(T: int = 40) -> RunLog:
    """A small Robotarium-kind log: 4 robots, a 4-node sheet, a static and a moving obstacle."""
    N = 4
    config = {
        "kind": "robotarium",
        "seed": 0,
        "snapshots_s": [0.0, 1.1, 2.0, 3.9],
        "target": {"points": [[-0.5, 0.5, 0.5, -0.5], [-0.5, -0.5, 0.5, 0.5]], "g_d": [0.2, 0.1]},
        "robotarium": {"noise": False, "physics": False},
    }
    log = RunLog("demo-v1", config, 3)
    t = np.arange(T) * 0.1
    log.add("t", t, time="t")
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False)
    P = np.stack([np.stack([0.5 * np.cos(ang) + 0.01 * k, 0.5 * np.sin(ang)]) for k in range(T)])
    log.add("P", P)
    log.add("V", np.full_like(P, 0.05) * np.exp(-t)[:, None, None])
    for name in ("gamma", "e_s", "e_theta"):
        log.add(name, np.exp(-t))
    log.add("e_g", np.stack([np.exp(-t), 0.5 * np.exp(-t)], axis=1))
    log.add("t_sheet", t[::3], time="t_sheet")
    nodes = np.zeros((len(t[::3]), 3, 4))
    nodes[:, :2, :] = P[::3] * 1.05
    log.add("sheet_nodes", nodes, time="t_sheet")
    log.add("mesh_triangles", np.array([[0, 1, 2], [0, 2, 3]]), time=None)
    log.add("mesh_edges", np.array([[0, 1], [1, 2], [2, 3], [0, 3], [0, 2]]), time=None)
    log.add("mesh_rest_nodes", nodes[0] / 1.05, time=None)
    log.add("x", np.concatenate([P, np.zeros((T, 1, N))], axis=1))
    log.add("dxu", np.stack([np.sin(t), np.cos(t)], axis=1)[:, :, None].repeat(N, axis=2))
    centres = np.zeros((T, 2, 2))
    centres[:, :, 0] = [0.9, 0.8]
    centres[:, 0, 1] = np.linspace(-1.0, 1.0, T)
    log.add("obstacle_centers", centres)
    log.add("obstacle_radii", np.array([0.16, 0.16]), time=None)
    log.add("t_sheet_metric", t, time="t_sheet_metric")
    log.add("sheet_obstacle_distance", 0.5 - 0.3 * np.sin(t / 4), time="t_sheet_metric")
    return log


def _pixels(data) -> np.ndarray:
    with Image.open(data) as im:
        return np.asarray(im.convert("RGBA"))


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(top_view_figure, marks=pytest.mark.slow),
        pytest.param(errors_figure, marks=pytest.mark.slow),
        pytest.param(velocities_figure, marks=pytest.mark.slow),
        obstacle_distance_figure,
    ],
)
def test_save_writes_the_png_of_a_plain_savefig(tmp_path, make):
    log = _log()
    plain = io.BytesIO()
    with style.rc():
        make(log).savefig(plain, format="png", dpi=style.DPI)
    fig = make(log)
    engine = fig.get_layout_engine()
    png, pdf = save(fig, tmp_path, "panel")
    assert np.array_equal(_pixels(png), _pixels(plain))  # constrained layout run once: same PNG
    assert pdf.read_bytes().startswith(b"%PDF") and b"/FontFile2" in pdf.read_bytes()
    # the caller's figure is left as it was: its layout engine and its DPI
    assert fig.get_layout_engine() is engine and fig.get_dpi() == pytest.approx(100.0)


def test_save_runs_the_layout_once(tmp_path, monkeypatch):
    from matplotlib.figure import Figure
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    calls = []
    execute = ConstrainedLayoutEngine.execute

    def counted(self, fig):
        calls.append(fig)
        return execute(self, fig)

    monkeypatch.setattr(ConstrainedLayoutEngine, "execute", counted)
    fig = Figure(figsize=(3, 2), layout="constrained")  # e.g. a sweep plot
    fig.subplots(1, 2)[0].plot([0, 1], [1, 0])
    save(fig, tmp_path, "errors")
    assert len(calls) == 1  # a plain savefig of PNG + PDF runs it 4 times
    calls.clear()
    save(errors_figure(_log()), tmp_path, "errors")
    assert calls == []  # the panels have fixed layouts: no engine at all


@pytest.mark.parametrize(
    "make",
    [
        pytest.param(top_view_figure, marks=pytest.mark.slow),
        pytest.param(errors_figure, marks=pytest.mark.slow),
        velocities_figure,
        obstacle_distance_figure,
    ],
)
def test_fixed_layouts_keep_every_text_inside_the_figure_and_off_other_axes(make):
    """Every visible text (titles, labels, tick labels, legend entries, the annotation) lies
    inside the figure, and no tick label or axis label overlaps the data area of another
    axes: what the constrained layout used to guarantee, checked on the drawn figure."""
    log = _log()
    fig = make(log)
    with style.rc():
        fig.set_dpi(style.DPI)
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox

    def inside(e, what):
        assert e.x0 >= box.x0 - 1 and e.x1 <= box.x1 + 1, what
        assert e.y0 >= box.y0 - 1 and e.y1 <= box.y1 + 1, what

    axes = [ax for ax in fig.axes if ax.get_visible()]
    for ax in axes:  # the axes with every tick label, label and title it draws
        inside(ax.get_tightbbox(renderer), ax)
    for t in [*fig.texts, *fig.legends, fig._suptitle]:
        if t is not None and t.get_visible():
            inside(t.get_window_extent(renderer), t)

    def drawn_ticklabels(ax):
        out = []
        for axis, lim in ((ax.xaxis, ax.get_xlim()), (ax.yaxis, ax.get_ylim())):
            lo, hi = sorted(lim)
            eps = 1e-9 * (hi - lo)
            for loc, lab in zip(axis.get_ticklocs(), axis.get_ticklabels()):
                if lo - eps <= loc <= hi + eps and lab.get_visible() and axis.get_visible():
                    out.append(lab)
        return out

    for ax in axes:
        labels = [ax.xaxis.label, ax.yaxis.label, ax.title, *drawn_ticklabels(ax)]
        for t in labels:
            if not t.get_text().strip() or not t.get_visible():
                continue
            e = t.get_window_extent(renderer)
            for other in axes:
                if other is ax:
                    continue
                o = other.get_window_extent(renderer)
                overlap_w = min(e.x1, o.x1) - max(e.x0, o.x0)
                overlap_h = min(e.y1, o.y1) - max(e.y0, o.y0)
                assert overlap_w <= 1 or overlap_h <= 1, (t.get_text(), ax, other)


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None, reason="no ffmpeg")
def test_mp4_gets_the_usual_mode_under_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        paths = animation(_log(), tmp_path / "a.gif", max_frames=3, size_px=(320, 192))
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in paths}
    assert modes == {"a.gif": 0o640, "a.mp4": 0o640}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.gif", "a.mp4"]  # no temporaries


def test_paletted_frames_map_every_pixel_through_the_5_bit_lookup_table():
    """Each pixel's palette index is the 32³ table's entry at (r >> 3, g >> 3, b >> 3), for RGB
    and RGBA frames alike (alpha ignored), with one palette shared by every frame."""
    from PIL import Image

    from analysis.figures import _paletted

    rng = np.random.default_rng(1)
    rgba = [rng.integers(0, 256, (24, 40, 4), dtype=np.uint8) for _ in range(5)]
    rgb = [np.ascontiguousarray(im[..., :3]) for im in rgba]
    sample = Image.fromarray(np.concatenate([rgb[0], rgb[2], rgb[-1]]))
    palette = sample.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    c = (np.arange(32, dtype=np.uint8) << 3) + 4
    grid = np.stack(np.meshgrid(c, c, c, indexing="ij"), axis=-1).reshape(128, 256, 3)
    table = Image.fromarray(grid).quantize(palette=palette, dither=Image.Dither.NONE)
    lut = np.asarray(table, dtype=np.uint8).reshape(32, 32, 32)
    for frames in (rgba, rgb):
        out = _paletted(frames)
        assert len(out) == 5
        for im, frame in zip(rgb, out):
            want = lut[im[..., 0] >> 3, im[..., 1] >> 3, im[..., 2] >> 3]
            assert frame.mode == "P" and np.array_equal(np.asarray(frame), want)
            assert frame.getpalette() == palette.getpalette()
    # a pure colour of the palette maps to itself
    red = np.zeros((4, 4, 3), dtype=np.uint8)
    red[..., 0] = 255
    (frame,) = _paletted([red])
    r, g, b = frame.getpalette()[3 * int(np.asarray(frame)[0, 0]) :][:3]
    assert (r, g, b) == (255, 0, 0)


@pytest.mark.parametrize(("t_min", "part"), [(2.0, 0), (9.5, 0), (18.0, 1)])
def test_distance_minimum_is_labelled_where_it_lies_on_a_broken_axis(t_min, part):
    """The minimum's marker and label are on the part of the broken time axis that holds it,
    the label inside the figure (a minimum after the break, or at the right edge of a part,
    used to be labelled outside, or not at all)."""
    log = _log(T=200)  # 19.9 s: errors ~exp(-t), so the axis breaks at 10 s
    t = log["t_sheet_metric"]
    d = 0.3 + 0.2 * np.abs(t - t_min) / t[-1]
    log.signals["sheet_obstacle_distance"] = d
    fig = obstacle_distance_figure(log)
    with style.rc():
        fig.set_dpi(style.DPI)
        fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    parts = [ax for ax in fig.axes if ax.get_visible()]
    assert len(parts) == 2
    notes = [
        (i, a) for i, ax in enumerate(parts) for a in ax.texts if a.get_text().startswith("min")
    ]
    assert len(notes) == 1
    i, note = notes[0]
    k = int(np.argmin(d))
    assert i == part and note.get_text() == f"min {d[k]:.3f} m at t = {t[k]:.1f} s"
    e = note.get_window_extent(renderer)
    assert 0 <= e.x0 and e.x1 <= fig.bbox.x1 and 0 <= e.y0 and e.y1 <= fig.bbox.y1
    lo, hi = parts[i].get_xlim()
    assert lo <= t[k] <= hi
