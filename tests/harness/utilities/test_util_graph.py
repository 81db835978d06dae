"""harness.utilities.graph: parity with rps, Laplacian properties, no mutation."""

import contextlib

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation.errors import RangeError, RobotIdError
from harness.utilities import graph as hg

rg = pytest.importorskip("rps.utilities.graph")


@contextlib.contextmanager
def legacy_seed(seed):
    """rps draws from NumPy's global state: seed it for the reference, then restore it."""
    saved = np.random.get_state()  # noqa: NPY002
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(saved)  # noqa: NPY002


@given(st.integers(3, 40))
def test_cycle_line_complete_match_rps(n):
    np.testing.assert_array_equal(hg.cycle_GL(n), rg.cycle_GL(n))
    np.testing.assert_array_equal(hg.cycleGL(n), rg.cycle_GL(n))
    np.testing.assert_array_equal(hg.lineGL(n), rg.lineGL(n))
    np.testing.assert_array_equal(hg.completeGL(n), rg.completeGL(n))


def test_small_graphs_known_answers():
    np.testing.assert_array_equal(hg.lineGL(2), [[1, -1], [-1, 1]])
    np.testing.assert_array_equal(hg.cycle_GL(3), [[2, -1, -1], [-1, 2, -1], [-1, -1, 2]])
    np.testing.assert_array_equal(hg.completeGL(1), [[0]])
    with pytest.raises(RangeError, match=r"cycle_GL: N must be an integer in \[3, inf\], got 2"):
        hg.cycle_GL(2)
    with pytest.raises(RangeError, match=r"lineGL: N must be an integer in \[2, inf\], got 1"):
        hg.lineGL(1)


@given(st.integers(1, 25), st.integers(0, 60), st.integers(0, 2**31 - 1))
def test_random_graphs_reproduce_rps_draws(v, e, seed):
    with legacy_seed(seed):
        ref = rg.random_connectedGL(v, e)
    ours = hg.random_connectedGL(v, e, rng=np.random.RandomState(seed))
    np.testing.assert_array_equal(ours, ref)
    with legacy_seed(seed):
        ref = rg.randomGL(v, e)
    np.testing.assert_array_equal(hg.randomGL(v, e, rng=np.random.RandomState(seed)), ref)


@given(st.integers(1, 25), st.integers(0, 60), st.integers(0, 2**31 - 1))
def test_random_graphs_are_laplacians(v, e, seed):
    rng = np.random.default_rng(seed)
    for L, connected in (
        (hg.random_connectedGL(v, e, rng=rng), True),
        (hg.randomGL(v, e, rng=rng), False),
    ):
        np.testing.assert_array_equal(L, L.T)
        np.testing.assert_array_equal(L.sum(1), 0)
        off = L - np.diag(np.diag(L))
        assert set(np.unique(off)) <= {0.0, -1.0}
        edges = int(-off.sum() / 2)
        if connected:
            assert edges == min(v - 1 + e, v * (v - 1) // 2)
            if v > 1:
                assert np.sort(np.linalg.eigvalsh(L))[1] > 1e-9  # λ₂ > 0: connected
        else:
            assert edges == min(e, v * (v - 1) // 2)


@given(st.integers(2, 15), st.integers(0, 2**31 - 1))
def test_neighbors_match_rps_without_mutating(n, seed):
    rng = np.random.default_rng(seed)
    L = hg.randomGL(n, n, rng=rng)
    agent = int(rng.integers(n))
    L0 = L.copy()
    ours = hg.topological_neighbors(L, agent)
    np.testing.assert_array_equal(L, L0)
    ref = rg.topological_neighbors(L.copy(), agent)
    np.testing.assert_array_equal(ours, ref)
    poses = np.vstack((rng.uniform(-1, 1, (2, n)), rng.uniform(-3, 3, n)))
    delta = float(rng.uniform(0, 1.5))
    np.testing.assert_array_equal(
        hg.delta_disk_neighbors(poses, agent, delta), rg.delta_disk_neighbors(poses, agent, delta)
    )


def test_neighbor_queries_reject_out_of_range_agents():
    with pytest.raises(RobotIdError, match=r"agent must be in \[0, 2\], got 3"):
        hg.topological_neighbors(hg.cycle_GL(3), 3)
    with pytest.raises(RobotIdError, match=r"agent must be in \[0, 1\], got -1"):
        hg.delta_disk_neighbors(np.zeros((3, 2)), -1, 0.5)
