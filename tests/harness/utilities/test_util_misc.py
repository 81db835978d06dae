"""harness.utilities.misc: parity with rps (seeded legacy draws), known answers, V2 names."""

import contextlib

import matplotlib.pyplot as plt
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation.errors import ConfigError, RangeError
from harness.utilities import misc as hm

rm = pytest.importorskip("rps.utilities.misc")


@contextlib.contextmanager
def legacy_seed(seed):
    """rps draws from NumPy's global state: seed it for the reference, then restore it."""
    saved = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(saved)  # noqa: NPY002


@given(st.integers(1, 20), st.integers(0, 2**31 - 1))
def test_generate_initial_conditions_reproduces_rps_draws(n, seed):
    with legacy_seed(seed):
        ref = rm.generate_initial_conditions(n)
    ours = hm.generate_initial_conditions(n, rng=np.random.RandomState(seed))
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)
    with legacy_seed(seed):
        ref = rm.generate_initial_conditions(n, spacing=0.2, width=2.5, height=1.5)
    ours = hm.generate_initial_conditions(
        n, spacing=0.2, width=2.5, height=1.5, rng=np.random.RandomState(seed)
    )
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-12)


def test_generate_initial_conditions_grid_properties():
    poses = hm.generate_initial_conditions(20, rng=np.random.default_rng(1))
    cells = np.round((poses[:2] + np.array([[1.5], [0.9]])) / 0.3, 9)
    np.testing.assert_array_equal(cells, np.round(cells))  # on the grid
    assert len({tuple(c) for c in cells.T}) == 20  # distinct cells
    assert np.all((poses[2] >= -np.pi) & (poses[2] < np.pi))
    with pytest.raises(RangeError, match=r"cannot place N=60 robots 0.3 m apart"):
        hm.generate_initial_conditions(60)


@st.composite
def states_and_goals(draw):
    n = draw(st.integers(1, 12))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    states = np.vstack((rng.uniform(-1, 1, (2, n)), rng.uniform(-np.pi, np.pi, n)))
    goals = states + rng.normal(0, [[0.05], [0.05], [0.3]], (3, n))
    goals[2] = np.arctan2(np.sin(goals[2] + 2 * np.pi), np.cos(goals[2]))  # wrap-around
    return states, goals


@given(states_and_goals())
def test_at_pose_matches_rps(data):
    states, goals = data
    ours = hm.at_pose(states, goals)
    ref = rm.at_pose(states.copy(), goals.copy())
    assert isinstance(ours, tuple) and len(ours) == 1
    np.testing.assert_array_equal(ours[0], ref[0])


def test_at_position_known_answer():
    states = np.array([[0.0, 1.0, 2.0], [0.0, 0.0, 0.0], [0.0, 3.0, -3.0]])
    points = np.array([[0.01, 1.03, 2.0], [0.0, 0.0, 0.019]])
    (idx,) = hm.at_position(states, points)
    np.testing.assert_array_equal(idx, [0, 2])
    done, mask = hm.create_at_position(0.05)(states, points)
    assert done and mask.tolist() == [True, True, True]


def test_v2_create_at_pose():
    states = np.zeros((3, 2))
    goals = np.array([[0.0, 0.0], [0.0, 0.0], [0.1, 0.3]])
    done, mask = hm.create_at_pose()(states, goals)
    assert done is False
    np.testing.assert_array_equal(mask, [True, False])


@given(st.integers(1, 10), st.integers(0, 2**32 - 1))
def test_v2_random_poses_keep_the_spacing(n, seed):
    poses = hm.generate_random_poses(n, rng=np.random.default_rng(seed))
    assert poses.shape == (3, n)
    assert np.all(np.abs(poses[0]) <= 1.5) and np.all(np.abs(poses[1]) <= 0.9)
    i, j = np.triu_indices(n, 1)
    assert np.all(np.linalg.norm(poses[:2, i] - poses[:2, j], axis=0) >= 0.5)


def test_v2_random_positions_reject_impossible_counts():
    with pytest.raises(RangeError, match="cannot place N=30 robots 0.5 m apart"):
        hm.generate_random_positions(30)


def test_v2_initial_poses_are_the_charger_slots():
    poses = hm.generate_initial_poses(22)
    np.testing.assert_allclose(poses[0, :11], np.linspace(-1.545, 1.545, 11))
    np.testing.assert_allclose(poses[1], np.repeat([-0.945, 0.945], 11))
    np.testing.assert_allclose(poses[2], np.repeat([np.pi / 2, -np.pi / 2], 11))
    with pytest.raises(RangeError, match=r"N must be an integer in \[1, 22\], got 23"):
        hm.generate_initial_poses(23)


def test_v2_rotation_matrix():
    R = hm.rotation_matrix(np.array([0.0, np.pi / 2]))
    assert R.shape == (3, 3, 2)
    np.testing.assert_allclose(R[:, :, 1] @ [1.0, 0.0, 1.0], [0.0, 1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(R[:, :, 0], np.eye(3))


def test_v2_unique_filename():
    a = hm.unique_filename("run")
    assert a.startswith("run_") and a.endswith(".npy")
    with pytest.raises(ConfigError, match="file_name must be a non-empty path"):
        hm.unique_filename("")


class _Arena:
    def __init__(self):
        self.boundaries = [-1.6, -1, 3.2, 2]
        self.figure, self.axes = plt.subplots(figsize=(6.4, 4.0), dpi=100)
        self.axes.set_xlim(-1.6, 1.6)
        self.axes.set_ylim(-1, 1)


def test_marker_and_font_size_from_the_axes_scale():
    arena = _Arena()
    try:
        box = arena.axes.get_window_extent()
        px_per_m_x = box.width / 3.2
        px_per_m_y = box.height / 2.0
        # a 0.1 m marker: 0.1·px/m pixels = that·72/dpi points; scatter wants points²
        assert hm.determine_marker_size(arena, 0.1) == pytest.approx(
            (0.1 * px_per_m_x * 72 / 100) ** 2
        )
        assert hm.determine_font_size(arena, 0.1) == pytest.approx(0.1 * px_per_m_y * 72 / 100)
    finally:
        plt.close(arena.figure)
    headless = type("R", (), {"axes": None, "boundaries": [-1.6, -1, 3.2, 2]})()
    with pytest.raises(ConfigError, match="show_figure=True"):
        hm.determine_marker_size(headless, 0.1)


def test_draws_without_rng_follow_numpy_global_seed_like_rps():
    """Scripts written for rps seed np.random; without ``rng`` the draws must follow it."""
    from harness.utilities.misc import generate_initial_conditions

    np.random.seed(7)  # noqa: NPY002
    a = generate_initial_conditions(5)
    np.random.seed(7)  # noqa: NPY002
    b = generate_initial_conditions(5)
    np.random.seed(8)  # noqa: NPY002
    c = generate_initial_conditions(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
