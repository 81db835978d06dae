"""Sheet meshes: counts, orientation, areas, contour, grasp layouts, polygon meshes, bad input."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation.errors import NonFiniteError, RangeError, ShapeError
from robot_models.sheet import SheetMesh, polygon_mesh, rectangle_mesh


def _shoelace(xy):
    x, y = xy
    return 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)


def _tri_areas(mesh):
    p = mesh.nodes[:2]
    a, b, c = (p[:, mesh.triangles[:, k]] for k in range(3))
    return 0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


@pytest.mark.parametrize("nx, ny", [(2, 2), (3, 5), (13, 16)])
def test_rectangle_counts_and_geometry(nx, ny):
    w, h = 0.6, 0.75
    m = rectangle_mesh(w, h, nx, ny)
    assert isinstance(m, SheetMesh)
    assert m.nodes.shape == (3, nx * ny)
    assert m.triangles.shape == (2 * (nx - 1) * (ny - 1), 3)
    n_edges = nx * (ny - 1) + ny * (nx - 1) + (nx - 1) * (ny - 1)
    assert m.edges.shape == (n_edges, 2)
    assert np.all(m.edges[:, 0] < m.edges[:, 1])
    assert len(m.contour) == 2 * (nx - 1) + 2 * (ny - 1)
    assert len(np.unique(m.contour)) == len(m.contour)
    np.testing.assert_allclose(m.perimeter, 2 * (w + h), rtol=1e-12)
    # flat, centred, the right extent
    np.testing.assert_array_equal(m.nodes[2], 0.0)
    np.testing.assert_allclose(m.nodes[:2].min(axis=1), [-w / 2, -h / 2], atol=1e-15)
    np.testing.assert_allclose(m.nodes[:2].max(axis=1), [w / 2, h / 2], atol=1e-15)
    # every triangle counter-clockwise, total area w h; node areas sum to the same
    areas = _tri_areas(m)
    assert np.all(areas > 0)
    np.testing.assert_allclose(areas.sum(), w * h, rtol=1e-12)
    np.testing.assert_allclose(m.node_areas().sum(), w * h, rtol=1e-12)
    # contour is counter-clockwise and encloses the whole sheet
    np.testing.assert_allclose(_shoelace(m.nodes[:2, m.contour]), w * h, rtol=1e-12)


def test_rectangle_corners_and_edge_lengths():
    m = rectangle_mesh(2.0, 1.0, 5, 3)
    np.testing.assert_allclose(
        m.nodes[:2, m.corners], [[-1, 1, 1, -1], [-0.5, -0.5, 0.5, 0.5]], atol=1e-15
    )
    assert m.contour[0] == m.corners[0]
    lengths = np.sort(np.unique(np.round(m.edge_lengths(), 12)))
    np.testing.assert_allclose(lengths, [0.5, np.hypot(0.5, 0.5)])


def test_grasp_four_robots_are_the_corners_in_ccw_order():
    m = rectangle_mesh(0.45, 0.56, 10, 12)
    g = m.grasp_nodes(4)
    np.testing.assert_allclose(
        m.nodes[:2, g], [[-0.225, 0.225, 0.225, -0.225], [-0.28, -0.28, 0.28, 0.28]], atol=1e-15
    )


def test_grasp_six_robots_arc_length_known_answer():
    # 0.6 x 0.75 m, spacing 0.05 m: perimeter 2.7 m, robots every 0.45 m from the bottom-left
    m = rectangle_mesh(0.6, 0.75, 13, 16)
    xy = m.nodes[:2, m.grasp_nodes(6)]
    expected = [
        [-0.3, 0.15, 0.3, 0.3, -0.15, -0.3],
        [-0.375, -0.375, -0.075, 0.375, 0.375, 0.075],
    ]
    np.testing.assert_allclose(xy, expected, atol=1e-12)


def test_grasp_corners_and_midpoints_of_the_long_sides():
    m = rectangle_mesh(0.6, 0.75, 7, 11)  # long sides are x = ±0.3 (0.75 m)
    xy = m.nodes[:2, m.grasp_nodes(6, "corners_and_midpoints")]
    expected = [
        [-0.3, 0.3, 0.3, 0.3, -0.3, -0.3],
        [-0.375, -0.375, 0.0, 0.375, 0.375, 0.0],
    ]
    np.testing.assert_allclose(xy, expected, atol=1e-12)
    wide = rectangle_mesh(1.0, 0.5, 5, 3)  # long sides are y = ±0.25
    xy = wide.nodes[:2, wide.grasp_nodes(6, "corners_and_midpoints")]
    np.testing.assert_allclose(xy[:, [1, 4]], [[0.0, 0.0], [-0.25, 0.25]], atol=1e-12)


@given(
    w=st.floats(0.2, 2.0),
    h=st.floats(0.2, 2.0),
    nx=st.integers(4, 12),
    ny=st.integers(4, 12),
    n=st.integers(2, 8),
)
def test_grasp_order_is_counter_clockwise(w, h, nx, ny, n):
    m = rectangle_mesh(w, h, nx, ny)
    if n > len(m.contour) // 2:
        return
    try:
        g = m.grasp_nodes(n, "arc_length")
    except RangeError:
        return  # too coarse for n distinct nodes: the error is tested elsewhere
    xy = m.nodes[:2, g]
    # polar angles about the centre increase around the contour (one turn)
    ang = np.unwrap(np.arctan2(xy[1], xy[0]))
    assert np.all(np.diff(ang) > 0)
    assert ang[-1] - ang[0] < 2 * np.pi
    assert set(g) <= set(m.contour)


def test_grasp_errors():
    m = rectangle_mesh(0.6, 0.75, 4, 4)
    with pytest.raises(RangeError, match="layout.*'corners'.*n_robots=5"):
        m.grasp_nodes(5, "corners")
    with pytest.raises(RangeError, match=r"layout must be one of .*did you mean 'arc_length'"):
        m.grasp_nodes(6, "arc_lenght")
    with pytest.raises(RangeError, match=r"n_robots must be an integer in \[2, 12\], got 13"):
        m.grasp_nodes(13)
    with pytest.raises(RangeError, match="same node"):
        rectangle_mesh(1.0, 0.1, 3, 2).grasp_nodes(6)
    with pytest.raises(RangeError, match="needs a 4-corner sheet and n_robots=6"):
        m.grasp_nodes(4, "corners_and_midpoints")


@pytest.mark.parametrize(
    "args, err, match",
    [
        ((0.0, 1.0, 3, 3), RangeError, "width must be > 0.0, got 0.0"),
        ((1.0, -1.0, 3, 3), RangeError, "height must be > 0.0"),
        ((1.0, 1.0, 1, 3), RangeError, r"nx must be an integer in \[2, inf\], got 1"),
        ((1.0, 1.0, 3, 2.5), RangeError, "ny must be an integer, got 2.5"),
        ((float("nan"), 1.0, 3, 3), NonFiniteError, "width must be finite"),
    ],
)
def test_rectangle_bad_input(args, err, match):
    with pytest.raises(err, match=match):
        rectangle_mesh(*args)


L_SHAPE = np.array([[0.0, 1.0, 1.0, 0.5, 0.5, 0.0], [0.0, 0.0, 0.5, 0.5, 1.0, 1.0]])  # area 0.75


@pytest.mark.parametrize("orientation", [1, -1])
def test_polygon_mesh_l_shape(orientation):
    verts = L_SHAPE if orientation == 1 else np.concatenate([L_SHAPE[:, :1], L_SHAPE[:, :0:-1]], 1)
    m = polygon_mesh(verts, 0.05)
    areas = _tri_areas(m)
    assert np.all(areas > 0)
    np.testing.assert_allclose(areas.sum(), 0.75, rtol=1e-9)
    np.testing.assert_allclose(m.node_areas().sum(), 0.75, rtol=1e-9)
    # contour counter-clockwise, same area; corners are the polygon's vertices (shifted)
    np.testing.assert_allclose(_shoelace(m.nodes[:2, m.contour]), 0.75, rtol=1e-9)
    assert len(m.corners) == 6
    corner_xy = m.nodes[:2, m.corners]
    # area centroid of the L: ((0.5*0.25+0.75*0.25... computed from its two rectangles
    c = (0.5 * np.array([0.5, 0.25]) + 0.25 * np.array([0.25, 0.75])) / 0.75
    np.testing.assert_allclose(corner_xy[:, 0], L_SHAPE[:, 0] - c, atol=1e-12)
    # boundary spacing at most the target
    xy = m.nodes[:2, m.contour]
    seg = np.linalg.norm(np.roll(xy, -1, axis=1) - xy, axis=0)
    assert seg.max() <= 0.05 + 1e-12
    assert m.grid_shape is None
    # every edge belongs to one or two triangles (a manifold sheet), one exactly on the contour
    tri_edges = np.sort(
        np.concatenate([m.triangles[:, [0, 1]], m.triangles[:, [1, 2]], m.triangles[:, [2, 0]]]),
        axis=1,
    )
    _, uses = np.unique(tri_edges, axis=0, return_counts=True)
    assert set(uses.tolist()) <= {1, 2}
    assert int(np.sum(uses == 1)) == len(m.contour)
    g = m.grasp_nodes(6)
    assert np.array_equal(g, m.corners)


@pytest.mark.parametrize(
    "verts, spacing, err, match",
    [
        ([[0, 1], [0, 1]], 0.1, ShapeError, "at least 3 columns"),
        ([[0, 1, 0, 1], [0, 1, 1, 0]], 0.1, ShapeError, "simple polygon"),
        ([[0, 1, 2], [0, 0, 0]], 0.1, ShapeError, "non-zero area"),
        ([[0, 1, 1], [0, 0, 1]], 2.0, RangeError, "spacing must be < the shortest side"),
        ([[0, 1, 1], [0, 0, float("nan")]], 0.1, NonFiniteError, "vertices must be finite"),
        ([[0, 1, 1]], 0.1, ShapeError, r"vertices must have shape \(2, any\)"),
        ([[0, 0, 1, 1], [0, 0, 0, 1]], 0.1, ShapeError, "length 0"),
    ],
)
def test_polygon_mesh_bad_input(verts, spacing, err, match):
    with pytest.raises(err, match=match):
        polygon_mesh(verts, spacing)
