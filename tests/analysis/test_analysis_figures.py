import numpy as np
import pytest
from matplotlib.figure import Figure

from analysis.figures import make_figures, save
from analysis.runlog import RunLog


def _log(kind: str) -> RunLog:
    T, N = 12, 4
    log = RunLog("demo-v1", {"kind": kind, "snapshots_s": [0.0, 1.1]}, 0)
    t = np.arange(T) * 0.1
    log.add("t", t, time="t")
    ang = np.linspace(0, 2 * np.pi, N, endpoint=False)
    P = np.stack([np.stack([np.cos(ang) + 0.05 * k, np.sin(ang)]) for k in range(T)])
    log.add("P", P)
    log.add("V", np.zeros_like(P))
    for name in ("gamma", "e_s", "e_theta"):
        log.add(name, np.linspace(1, 0, T))
    log.add("e_g", np.zeros((T, 2)))
    log.add("t_sheet", t[::3], time="t_sheet")
    nodes = np.zeros((4, 3, 4))
    nodes[:, :2, :] = P[::3]
    log.add("sheet_nodes", nodes, time="t_sheet")
    log.add("mesh_triangles", np.array([[0, 1, 2], [0, 2, 3]]), time=None)
    log.add("mesh_edges", np.array([[0, 1], [1, 2], [2, 3], [0, 3], [0, 2]]), time=None)
    if kind == "robotarium":
        x = np.concatenate([P, np.zeros((T, 1, N))], axis=1)
        log.add("x", x)
        log.add("dxu", np.ones((T, 2, N)))
        log.add("obstacle_centers", np.tile([[[0.0], [3.0]]], (T, 1, 1)))
        log.add("obstacle_radii", np.array([0.16]), time=None)
        log.add("t_sheet_metric", t, time="t_sheet_metric")
        log.add("sheet_obstacle_distance", np.linspace(0.5, 0.2, T), time="t_sheet_metric")
    return log


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["double_integrator", "robotarium"])
def test_panels_written_as_png_and_pdf(tmp_path, kind):
    paths = make_figures(_log(kind), tmp_path, gif=True)
    names = sorted(p.name for p in paths)
    expected = {"top_view", "errors"}
    if kind == "robotarium":
        expected |= {"velocities", "obstacle_distance"}
    assert names == sorted(
        [f"{n}.{ext}" for n in expected for ext in ("png", "pdf")]
        + (["animation.gif"] if kind == "robotarium" else [])
    )
    for p in paths:
        head = p.read_bytes()[:8]
        assert head.startswith({".png": b"\x89PNG", ".pdf": b"%PDF", ".gif": b"GIF8"}[p.suffix])


@pytest.mark.slow
def test_figures_need_only_the_saved_log(tmp_path):
    _log("robotarium").save(tmp_path / "run")
    paths = make_figures(RunLog.load(tmp_path / "run"), tmp_path / "figs")
    assert len(paths) == 8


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
