import importlib.util

import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from analysis import style
from analysis.figures import (
    animation,
    coupled_overlay_figure,
    errors_figure,
    make_figures,
    obstacle_distance_figure,
    save,
    target_points,
    time_break,
    top_view_figure,
    velocities_figure,
)
from analysis.runlog import RunLog
from formation.errors import ConfigError, HarnessError


def _log(kind: str, *, seed: int = 7, T: int = 12, snapshots=(0.0, 1.1), radius=0.16, **cfg):
    N = 4
    config = {
        "kind": kind,
        "seed": 0,
        "snapshots_s": list(snapshots),
        "target": {"points": [[-0.5, 0.5, 0.5, -0.5], [-0.5, -0.5, 0.5, 0.5]], "g_d": [0.2, 0.1]},
        **cfg,
    }
    if kind == "robotarium":
        config["robotarium"] = {"noise": False, "physics": False}
    log = RunLog("demo-v1", config, seed)
    t = np.arange(T) * 0.1
    log.add("t", t, time="t")
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False)
    P = np.stack([np.stack([np.cos(ang) + 0.05 * k, np.sin(ang)]) for k in range(T)])
    log.add("P", P)
    log.add("V", np.full_like(P, 0.05) * np.exp(-t)[:, None, None])
    for name in ("gamma", "e_s", "e_theta"):
        log.add(name, np.linspace(1, 0, T))
    log.add("e_g", np.zeros((T, 2)))
    log.add("t_sheet", t[::3], time="t_sheet")
    nodes = np.zeros((len(t[::3]), 3, 4))
    nodes[:, :2, :] = P[::3]
    log.add("sheet_nodes", nodes, time="t_sheet")
    log.add("mesh_triangles", np.array([[0, 1, 2], [0, 2, 3]]), time=None)
    log.add("mesh_edges", np.array([[0, 1], [1, 2], [2, 3], [0, 3], [0, 2]]), time=None)
    log.add("mesh_rest_nodes", nodes[0], time=None)
    if kind == "robotarium":
        x = np.concatenate([P, np.zeros((T, 1, N))], axis=1)
        log.add("x", x)
        log.add("dxu", np.ones((T, 2, N)))
        centres = np.zeros((T, 2, 2))
        centres[:, :, 0] = [0.0, 3.0]
        centres[:, 0, 1] = np.linspace(-1.0, 1.0, T)  # a moving obstacle
        log.add("obstacle_centers", centres)
        log.add("obstacle_radii", np.array([radius, radius + 0.05]), time=None)
        log.add("t_sheet_metric", t, time="t_sheet_metric")
        log.add("sheet_obstacle_distance", np.linspace(0.5, 0.2, T), time="t_sheet_metric")
    return log


def _png_size(path):
    with Image.open(path) as im:
        return im.size


def _expected_px(fig):
    w, h = fig.get_size_inches() * style.DPI
    return round(w), round(h)


def _labels(fig):
    return [(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes if ax.get_visible()]


def _legend_texts(fig):
    legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    return [t.get_text() for lg in legends for t in lg.get_texts()]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["double_integrator", "robotarium"])
def test_panels_written_as_png_and_pdf(tmp_path, kind):
    paths = make_figures(_log(kind), tmp_path, gif=True, formats=("png", "pdf"))
    names = {p.name for p in paths}
    expected = {"top_view", "errors"}
    if kind == "robotarium":
        expected |= {"velocities", "obstacle_distance"}
    panels = {f"{n}.{ext}" for n in expected for ext in ("png", "pdf")}
    assert panels <= names
    extra = names - panels
    if kind == "robotarium":
        assert "animation.gif" in extra and extra <= {"animation.gif", "animation.mp4"}
    else:
        assert extra == set()
    for p in paths:
        head = p.read_bytes()[:8]
        magic = {".png": b"\x89PNG", ".pdf": b"%PDF", ".gif": b"GIF8"}.get(p.suffix)
        if magic:
            assert head.startswith(magic)


@pytest.mark.slow
def test_figures_need_only_the_saved_log(tmp_path):
    _log("robotarium").save(tmp_path / "run")
    paths = make_figures(RunLog.load(tmp_path / "run"), tmp_path / "figs")
    assert len(paths) == 4  # PNG only by default


def test_figures_are_png_only_unless_pdf_is_asked(tmp_path):
    log = _log("robotarium")
    paths = make_figures(log, tmp_path / "png")
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == sorted(p.name for p in paths)
    assert {p.suffix for p in paths} == {".png"} and len(paths) == 4
    both = make_figures(log, tmp_path / "both", formats=["pdf", "png"])
    assert sorted(p.name for p in both) == sorted(
        f"{n}.{e}"
        for n in ("top_view", "errors", "velocities", "obstacle_distance")
        for e in ("png", "pdf")
    )
    for bad in ((), ("png", "png"), ("svg",), ("PNG",)):
        with pytest.raises(ConfigError, match="figure formats"):
            make_figures(log, tmp_path / "bad", formats=bad)
    assert not (tmp_path / "bad").exists()


@pytest.mark.parametrize(
    ("make", "kind"),
    [
        pytest.param(top_view_figure, "double_integrator", marks=pytest.mark.slow),
        pytest.param(top_view_figure, "robotarium", marks=pytest.mark.slow),
        pytest.param(errors_figure, "robotarium", marks=pytest.mark.slow),
        (velocities_figure, "robotarium"),
        (obstacle_distance_figure, "robotarium"),
    ],
)
def test_each_figure_file_has_its_pixel_size_labels_and_seed(tmp_path, make, kind):
    log = _log(kind, seed=7)
    fig = make(log)
    png, pdf = save(fig, tmp_path, "panel")
    assert _png_size(png) == _expected_px(fig)
    assert _png_size(png)[0] >= 1400  # a double column at 200 dpi
    title = fig._suptitle.get_text()
    assert "demo-v1 (v1)" in title and "seed 7" in title and "noise off" in title
    labels = _labels(fig)
    assert any(x for x, _ in labels), "no x label"
    assert any(y for _, y in labels), "no y label"
    # TrueType (Type 42) fonts embedded, no Type 3 bitmaps
    data = pdf.read_bytes()
    assert b"/FontFile2" in data and b"/Type3" not in data


def test_top_view_legend_and_four_panels_of_at_least_600_px(tmp_path):
    log = _log("robotarium", snapshots=(0.0, 0.4, 0.7, 1.1))
    fig = top_view_figure(log)
    fig.canvas.draw()
    panels = [ax for ax in fig.axes if ax.get_title().startswith("t = ")]
    assert len(panels) == 4
    for ax in panels:
        assert ax.get_window_extent().width * style.DPI / fig.dpi >= 600
        assert ax.get_xlim() == panels[0].get_xlim()  # shared axes
        assert ax.get_ylim() == panels[0].get_ylim()
    texts = _legend_texts(fig)
    for want in ("robots", "start", "paths", "target $P_T$", "obstacles", "obstacle path"):
        assert want in texts
    assert any(t.startswith("sheet") for t in texts)
    assert [ax.get_xlabel() for ax in panels] == ["", "", "x [m]", "x [m]"]
    assert [ax.get_ylabel() for ax in panels] == ["y [m]", "", "y [m]", ""]


def test_top_view_draws_the_target_and_the_moving_obstacle_path():
    log = _log("robotarium")
    fig = top_view_figure(log, times=[1.1])
    lines = fig.axes[0].get_lines()

    def drawn(x, y):
        for ln in lines:
            xd, yd = np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float)
            if xd.shape == x.shape and np.allclose(xd, x) and np.allclose(yd, y):
                return True
        return False

    pt = target_points(log)
    assert drawn(pt[0], pt[1])
    moving = log["obstacle_centers"][:, :, 1]
    assert drawn(moving[:, 0], moving[:, 1])
    static = log["obstacle_centers"][:, :, 0]  # no motion: no path line
    assert not drawn(static[:, 0], static[:, 1])


def test_target_points_apply_scale_rotation_and_centroid():
    log = _log("double_integrator")
    log.config["target"].update({"s_d": 2.0, "theta_d": np.pi / 2, "g_d": [1.0, -1.0]})
    pt = target_points(log)
    # corner (-0.5, -0.5) -> 2 R(90°) (-0.5, -0.5) + g_d = (1 + 1, -1 - 1)
    np.testing.assert_allclose(pt[:, 0], [2.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(pt.mean(axis=1), [1.0, -1.0], atol=1e-12)


def test_fig1_errors_put_the_commanded_variable_linear_and_drifts_on_a_log_axis():
    log = _log("double_integrator", initial={"scenario": "rotation"})
    log.signals["e_s"] = 1e-3 * np.sin(log["t"])  # a drift of the uncommanded e_s
    fig = errors_figure(log)
    ax_c, ax_d = fig.axes[:2]
    assert ax_c.get_yscale() == "linear" and "e_\\theta" in ax_c.get_ylabel()
    assert ax_d.get_yscale() == "log"
    lo, hi = ax_d.get_ylim()
    assert lo < 1e-17 and hi >= 1.0  # fixed range: round-off reads as the floor
    texts = _legend_texts(fig)
    assert any("e_s" in t for t in texts) and any("e_g" in t for t in texts)
    assert not any("theta" in t for t in texts if t.startswith("|Δ"))  # commanded not drawn
    assert "uncoupled law" in fig._suptitle.get_text()


def test_coupled_runs_carry_a_different_title():
    a = _log("double_integrator", initial={"scenario": "scale"}, coupled=False)
    b = _log("double_integrator", initial={"scenario": "scale"}, coupled=True)
    ta, tb = (errors_figure(x)._suptitle.get_text() for x in (a, b))
    assert ta != tb and "coupled law (no $U_u$)" in tb


def test_title_flags_a_modified_run_with_its_overrides_and_noise():
    log = _log("robotarium", seed=3)
    log.meta["run"] = {
        "modified": True,
        "overrides": ["gains.k1g=0.02"],
        "noise": True,
        "physics": False,
        "config_sha256": "x",
    }
    title = velocities_figure(log)._suptitle.get_text()
    assert "modified" in title and "gains.k1g=0.02" in title and "noise on" in title
    assert "seed 3" in title


def test_title_falls_back_to_the_config_without_run_metadata():
    log = _log("robotarium", seed=0)
    log.config["robotarium"]["noise"] = True
    title = style.caption(log)
    assert "noise on" in title and "overrides n/a" in title and "modified" not in title
    log.seed = 5  # a seed other than the config's: the run is not the registered one
    assert "modified" in style.caption(log)


def test_distance_plot_reads_the_threshold_from_the_log_and_shows_it_with_margin():
    log = _log("robotarium", radius=0.25)
    log.signals["sheet_obstacle_distance"] = np.linspace(0.6, 0.26, len(log["t"]))
    fig = obstacle_distance_figure(log)
    ax = fig.axes[0]
    ys = [ln.get_ydata()[0] for ln in ax.get_lines() if len(ln.get_ydata()) == 2]
    assert 0.25 in ys  # the smallest radius of the log, not a literal 0.16
    lo, hi = ax.get_ylim()
    assert lo < 0.25 - 0.02 and hi > 0.6
    assert any("0.25 m" in t for t in _legend_texts(fig))


def test_time_break_cuts_a_long_tail_and_keeps_short_runs_whole():
    log = _log("robotarium", T=400)  # 40 s
    t = log["t"]
    for name in ("gamma", "e_s", "e_theta"):
        log.signals[name] = np.exp(-t)  # settled after a few seconds
    log.signals["V"] = log["V"] * 0 + np.exp(-t)[:, None, None]
    assert time_break(log, step=5.0) == 5.0
    fig = errors_figure(log)
    assert len(fig.axes) == 8  # four rows, each in two parts
    assert fig.axes[0].get_xlim() == (0.0, time_break(log))
    assert fig.axes[1].get_xlim() == (time_break(log), t[-1])
    for name in ("gamma", "e_s", "e_theta"):
        log.signals[name] = 1.0 - t / t[-1]  # linear to the end: no break
    assert time_break(log) is None


def test_overlay_caption_gives_both_drifts_and_the_ratio():
    a = _log("double_integrator", initial={"scenario": "rotation"}, coupled=False)
    b = _log("double_integrator", initial={"scenario": "rotation"}, coupled=True)
    a.signals["e_s"] = -1e-3 * np.sin(a["t"])
    b.signals["e_s"] = 2e-2 * np.sin(b["t"])
    fig = coupled_overlay_figure(a, b)
    title = fig._suptitle.get_text()
    ratio = np.max(np.abs(b["e_s"])) / np.max(np.abs(a["e_s"]))
    assert f"{ratio:.0f}×" in title and "seed 7" in title
    assert {"uncoupled (with $U_u$)", "coupled (no $U_u$)"} <= set(_legend_texts(fig))
    assert fig.axes[1].get_yscale() == "log"


def test_overlay_rejects_swapped_or_mismatched_runs():
    a = _log("double_integrator", coupled=False)
    b = _log("double_integrator", coupled=True)
    with pytest.raises(ConfigError, match="expected \\(uncoupled, coupled\\)"):
        coupled_overlay_figure(b, a)
    other = RunLog("other-v1", dict(b.config), 0)
    with pytest.raises(HarnessError, match="different experiments"):
        coupled_overlay_figure(a, other)
    with pytest.raises(ValueError, match="variable must be one of"):
        coupled_overlay_figure(a, b, "e_x")


def test_gif_frame_size_count_time_stamp_and_file_size(tmp_path):
    log = _log("robotarium", T=30)
    paths = animation(log, tmp_path / "a.gif", max_frames=6, mp4=False, size_px=(832, 480))
    assert paths == [tmp_path / "a.gif"]
    with Image.open(paths[0]) as im:
        assert im.size == (832, 480)
        assert im.n_frames == 6
    assert paths[0].stat().st_size <= 3 * 2**20


def test_gif_frames_of_a_still_scene_differ_by_their_time_stamp(tmp_path):
    log = _log("robotarium", T=30)
    P = log["P"]
    log.signals["P"] = np.repeat(P[:1], len(P), axis=0)
    log.signals["x"] = np.repeat(log["x"][:1], len(P), axis=0)
    log.signals["sheet_nodes"] = np.repeat(log["sheet_nodes"][:1], len(log["t_sheet"]), axis=0)
    log.signals["obstacle_centers"] = np.repeat(log["obstacle_centers"][:1], len(P), axis=0)
    (gif,) = animation(log, tmp_path / "still.gif", max_frames=3, mp4=False, size_px=(800, 480))
    with Image.open(gif) as im:
        a = np.asarray(im.convert("RGB"))
        im.seek(2)
        b = np.asarray(im.convert("RGB"))
    diff = np.argwhere(np.any(a != b, axis=2))
    assert diff.size  # only the stamp changes ...
    assert diff[:, 0].max() < 480 * 0.35 and diff[:, 1].max() < 800 * 0.4  # ... top left


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None, reason="no ffmpeg")
def test_mp4_beside_the_gif_with_the_same_frames(tmp_path):
    import imageio.v2 as iio

    log = _log("robotarium", T=30)
    paths = animation(log, tmp_path / "a.gif", max_frames=5, size_px=(800, 480))
    assert [p.name for p in paths] == ["a.gif", "a.mp4"]
    with iio.get_reader(paths[1]) as reader:
        frames = [f for f in reader]
    assert len(frames) == 5 and frames[0].shape == (480, 800, 3)


def test_animation_rejects_bad_sizes(tmp_path):
    with pytest.raises(ConfigError, match="size_px"):
        animation(_log("robotarium"), tmp_path / "a.gif", size_px=(8, 8))
    with pytest.raises(ConfigError, match="max_frames"):
        animation(_log("robotarium"), tmp_path / "a.gif", max_frames=0)


def test_interrupted_figure_save_keeps_the_previous_file(tmp_path, monkeypatch):
    fig = Figure()
    fig.subplots().plot([0, 1], [0, 1])
    save(fig, tmp_path, "errors")
    before = (tmp_path / "errors.png").read_bytes()
    real = Figure.savefig

    def crash_after_a_few_bytes(self, fname, **kw):
        if kw.get("format") == "png":
            fname.write(b"\x89PNG")  # a truncated file, as a killed render would leave
            raise KeyboardInterrupt
        return real(self, fname, **kw)

    monkeypatch.setattr(Figure, "savefig", crash_after_a_few_bytes)
    with pytest.raises(KeyboardInterrupt):
        save(fig, tmp_path, "errors")
    assert (tmp_path / "errors.png").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["errors.pdf", "errors.png"]


def test_arena_outline_is_in_the_legend_only_when_in_view():
    from analysis.figures import ARENA, _arena_in_view

    x0, y1 = ARENA[0], ARENA[3]
    assert _arena_in_view((x0 - 0.05, 0.0, -0.5, 0.5))
    assert _arena_in_view((-0.5, 0.5, -0.5, y1 + 0.01))
    assert not _arena_in_view((-1.2, 1.3, -0.75, 0.53))  # Fig. 2's view: inside the arena
