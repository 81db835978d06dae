"""Figure (Agg backend in tests), the sheet overlay, real-time pacing and --out."""

import time

import numpy as np

from harness import CircleObstacle, MovingCircleObstacle, Robotarium
from harness.cli import main
from harness.scripts import robotarium_session


def test_show_figure_draws_robots_obstacles_and_sheet():
    moving = MovingCircleObstacle(0.1, waypoints=[[-1, 0.5], [1, 0.5]], speed=0.2)
    ic = np.array([[0.0, 0.5], [0.0, 0.0], [0.0, np.pi / 2]])
    r = Robotarium(2, True, False, ic, obstacles=[CircleObstacle((1, -0.5), 0.16), moving])
    ren = r._renderer
    assert ren is not None and ren.show
    assert r.axes is ren.axes and r._axes_handle is ren.axes and r._fig is ren.figure
    for _ in range(10):
        r.get_poses()
        r.set_velocities(np.arange(2), np.array([[0.1, 0.1], [0.0, 0.0]]))
        r.step()
    np.testing.assert_allclose(ren._robots.get_offsets(), r.poses[:2].T)
    # heading ticks start at the centre and point along θ
    seg = np.asarray(ren._headings.get_segments())
    np.testing.assert_allclose(seg[1, 1] - seg[1, 0], [0.0, 0.055], atol=1e-12)
    np.testing.assert_allclose(ren._obstacles.get_offsets()[1], moving.position(r.time))
    nodes = np.array([[0.0, 0.3, 0.3, 0.0], [0.0, 0.0, 0.3, 0.3], [0.0, 0.0, -0.01, 0.0]])
    tri = np.array([[0, 1, 2], [0, 2, 3]])
    r.draw_sheet(nodes, tri)
    paths = ren._sheet.get_paths()
    assert len(paths) == 2
    np.testing.assert_allclose(paths[0].vertices[:3], nodes[:2, [0, 1, 2]].T)
    r.figure.canvas.draw()


def test_headless_session_ignores_show_figure_and_pacing():
    with robotarium_session(headless=True):
        r = Robotarium(2, True, True)
    assert r._renderer is None and r.sim_in_real_time is False


def test_sim_in_real_time_paces_steps():
    r = Robotarium(1, False, True)
    t0 = time.perf_counter()
    for _ in range(6):
        r.get_poses()
        r.step()
    assert time.perf_counter() - t0 >= 5 * 0.033 - 0.005
    fast = Robotarium(1, False, False)
    t0 = time.perf_counter()
    for _ in range(6):
        fast.get_poses()
        fast.step()
    assert time.perf_counter() - t0 < 0.1


def test_out_runs_the_script_inside_the_folder(tmp_path):
    script = tmp_path / "save.py"
    script.write_text("import numpy as np\nnp.save('data.npy', np.arange(3))\n")
    out = tmp_path / "results" / "run1"
    assert main(["run", "--out", str(out), str(script)]) == 0
    np.testing.assert_array_equal(np.load(out / "data.npy"), [0, 1, 2])


def test_v2_display_flags_hide_artists():
    r = Robotarium(
        2,
        False,
        False,
        obstacles=[CircleObstacle((0.5, 0.5), 0.1)],
        show_robot_patches=False,
        show_obstacles=False,
        show_arena_boundaries=False,
    )
    ren = r.axes and r._renderer
    assert not ren._robots.get_visible() and not ren._obstacles.get_visible()
    assert not hasattr(ren, "boundary_patch")
    shown = Robotarium(2, False, False, obstacles=[CircleObstacle((0.5, 0.5), 0.1)])
    assert shown.axes is shown._renderer.axes
    assert shown._renderer._robots.get_visible() and shown._renderer._obstacles.get_visible()
