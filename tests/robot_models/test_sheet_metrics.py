"""Sheet metrics: known answers, invariances and bad input."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation.errors import NonFiniteError, RangeError, ShapeError
from robot_models.sheet import (
    formation_polygon,
    max_stretch_ratio,
    min_distance_to_centers,
    min_distance_to_circles,
    rectangle_mesh,
    sag,
)


def test_max_stretch_ratio_known_answers():
    m = rectangle_mesh(1.0, 0.5, 5, 3)
    assert max_stretch_ratio(m, m.nodes) == pytest.approx(1.0)
    assert max_stretch_ratio(m, 1.3 * m.nodes) == pytest.approx(1.3)
    x = m.nodes.copy()
    x[0] *= 2.0  # stretch along x: horizontal edges double, diagonals grow by less
    assert max_stretch_ratio(m, x) == pytest.approx(2.0)


@given(th=st.floats(-np.pi, np.pi), tx=st.floats(-5, 5), tz=st.floats(-1, 1))
def test_max_stretch_ratio_is_one_for_rigid_motions(th, tx, tz):
    m = rectangle_mesh(0.6, 0.75, 4, 5)
    c, s = np.cos(th), np.sin(th)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    x = rx @ rz @ m.nodes + np.array([[tx], [0.3], [tz]])
    assert max_stretch_ratio(m, x) == pytest.approx(1.0, abs=1e-12)


def test_sag_known_answer():
    m = rectangle_mesh(1.0, 1.0, 2, 2)
    x = m.nodes.copy()
    x[2] = [0.0, -0.1, -0.3, 0.0]
    assert sag(m, x) == pytest.approx((0.1, 0.3))
    assert sag(m, x, reference_z=0.1) == pytest.approx((0.2, 0.4))
    x[2] += 5.0  # the default reference is the highest node: invariant under a lift
    assert sag(m, x) == pytest.approx((0.1, 0.3))


def test_distances_to_obstacles_known_answer():
    nodes = np.array([[0.0, 1.0, 3.0], [0.0, 0.0, 4.0], [-0.2, 0.0, 0.0]])
    centers = np.array([[3.0, -1.0], [0.0, 0.0]])
    # node-centre distances: to (3,0): 3, 2, 4; to (-1,0): 1, 2, sqrt(32)
    assert min_distance_to_centers(nodes, centers) == pytest.approx(1.0)
    assert min_distance_to_circles(nodes, centers, [0.5, 0.16]) == pytest.approx(0.84)
    assert min_distance_to_circles(nodes, centers, [2.5, 0.16]) == pytest.approx(-0.5)
    assert min_distance_to_circles(nodes, centers, 0.16) == pytest.approx(1.0 - 0.16)
    assert min_distance_to_centers(nodes, np.zeros((2, 0))) == np.inf
    assert min_distance_to_circles(nodes, np.zeros((2, 0)), np.zeros(0)) == np.inf


def test_distance_ignores_height():
    nodes = np.array([[1.0], [0.0], [7.0]])
    assert min_distance_to_centers(nodes, [[0.0], [0.0]]) == pytest.approx(1.0)


def test_formation_polygon_closes_in_robot_order():
    p = np.array([[0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, 1.0]])
    poly = formation_polygon(p)
    assert poly.shape == (2, 5)
    np.testing.assert_array_equal(poly[:, :4], p)
    np.testing.assert_array_equal(poly[:, 4], p[:, 0])


def test_bad_input():
    m = rectangle_mesh(1.0, 1.0, 3, 3)
    with pytest.raises(ShapeError, match=r"nodes must have shape \(3, 9\), got shape \(2, 9\)"):
        max_stretch_ratio(m, m.nodes[:2])
    with pytest.raises(ShapeError, match="mesh must be a SheetMesh"):
        sag(m.nodes, m.nodes)
    bad = m.nodes.copy()
    bad[2, 4] = np.nan
    with pytest.raises(NonFiniteError, match="nodes must be finite"):
        sag(m, bad)
    with pytest.raises(ShapeError, match=r"centers must have shape \(2, any\)"):
        min_distance_to_centers(m.nodes, [1.0, 2.0])
    with pytest.raises(ShapeError, match=r"radii must be a scalar or have shape \(2,\)"):
        min_distance_to_circles(m.nodes, np.zeros((2, 2)), [0.1, 0.2, 0.3])
    with pytest.raises(RangeError, match="radii must be >= 0"):
        min_distance_to_circles(m.nodes, np.zeros((2, 1)), -0.1)
    with pytest.raises(ShapeError, match="at least 2 columns"):
        formation_polygon(np.zeros((2, 1)))
    with pytest.raises(NonFiniteError, match="reference_z must be finite, got nan"):
        sag(m, m.nodes, reference_z=float("nan"))
    with pytest.raises(RangeError, match="reference_z must be a real number, got 'top'"):
        sag(m, m.nodes, reference_z="top")
