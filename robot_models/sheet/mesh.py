"""Triangle meshes of flat sheets, their contour and the choice of grasp nodes.

A :class:`SheetMesh` is the undeformed sheet lying flat at ``z = 0`` and centred at the origin.
Both sheet models (:mod:`~robot_models.sheet.mass_spring`, :mod:`~robot_models.sheet.arap`) take
one, together with the number of robots that grasp it around its contour.

Robot order convention: grasp nodes are listed counter-clockwise around the contour, starting at
the contour's first vertex (the bottom-left corner of a rectangle), so that consecutive robots
are the consecutive vertices of the formation polygon.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from formation.errors import RangeError, ShapeError
from formation.validation import as_array, check_choice, check_int, check_scalar

__all__ = ["GRASP_LAYOUTS", "SheetMesh", "polygon_mesh", "rectangle_mesh"]

#: Grasp layouts accepted by :meth:`SheetMesh.grasp_nodes`.
GRASP_LAYOUTS = ("auto", "arc_length", "corners", "corners_and_midpoints")


def _unique_edges(triangles: np.ndarray) -> np.ndarray:
    """Undirected edges ``(E, 2)`` (``i < j``, sorted) of triangles ``(T, 3)``."""
    e = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def _signed_area(xy: np.ndarray) -> float:
    """Shoelace signed area [m²] of a closed polygon ``xy (2, V)`` (positive if CCW)."""
    x, y = xy
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


@dataclass(frozen=True, eq=False)
class SheetMesh:
    """A flat triangulated sheet at rest.

    Attributes
    ----------
    nodes : ndarray (3, M)
        Rest positions [m], ``z = 0``, centroid of the contour polygon at the origin.
    triangles : ndarray (T, 3)
        Node indices, counter-clockwise seen from ``+z``.
    edges : ndarray (E, 2)
        Unique undirected triangle edges, ``i < j``.
    contour : ndarray (C,)
        Boundary node indices, counter-clockwise, starting at the first corner.
    corners : ndarray (K,)
        Node indices of the polygon's corners, in contour order (a subset of ``contour``).
    grid_shape : tuple (ny, nx) or None
        For :func:`rectangle_mesh`: node ``k = iy * nx + ix``; ``None`` for other meshes.
    """

    nodes: np.ndarray
    triangles: np.ndarray
    edges: np.ndarray
    contour: np.ndarray
    corners: np.ndarray
    grid_shape: tuple[int, int] | None = None
    _arc: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("nodes", "triangles", "edges", "contour", "corners"):
            getattr(self, name).setflags(write=False)
        xy = self.nodes[:2, self.contour]
        seg = np.linalg.norm(np.roll(xy, -1, axis=1) - xy, axis=0)
        arc = np.concatenate([[0.0], np.cumsum(seg)])  # (C + 1,), last = perimeter
        arc.setflags(write=False)
        object.__setattr__(self, "_arc", arc)

    @property
    def n_nodes(self) -> int:
        """Number of nodes M."""
        return int(self.nodes.shape[1])

    @property
    def perimeter(self) -> float:
        """Contour length [m]."""
        return float(self._arc[-1])

    def edge_lengths(self) -> np.ndarray:
        """Rest lengths [m] of :attr:`edges`, shape (E,)."""
        d = self.nodes[:, self.edges[:, 1]] - self.nodes[:, self.edges[:, 0]]
        return np.linalg.norm(d, axis=0)

    def node_areas(self) -> np.ndarray:
        """Lumped (barycentric) node areas [m²], shape (M,): a third of each incident triangle."""
        p = self.nodes[:2]
        a, b, c = (p[:, self.triangles[:, k]] for k in range(3))
        tri_area = 0.5 * np.abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
        return np.bincount(
            self.triangles.ravel(), weights=np.repeat(tri_area / 3.0, 3), minlength=self.n_nodes
        )

    def grasp_nodes(self, n_robots: int, layout: str = "auto") -> np.ndarray:
        """Contour node grasped by each robot, counter-clockwise around the contour.

        Parameters
        ----------
        n_robots : int
            Number of robots N (>= 2, at most the number of contour nodes).
        layout : {"auto", "arc_length", "corners", "corners_and_midpoints"}
            ``"arc_length"``: N points evenly spaced by arc length from the first corner, each
            snapped to the nearest contour node. ``"corners"``: the polygon corners (needs N equal
            to their number). ``"corners_and_midpoints"``: the four corners of a rectangle plus
            the midpoints of its two longest sides (N = 6; for a square, the sides ``x = ±w/2``).
            ``"auto"``: corners if N equals the number of corners, arc length otherwise.

        Returns
        -------
        ndarray (N,)
            Node indices; robot ``i`` grasps node ``out[i]``.
        """
        n = check_int("n_robots", n_robots, low=2, high=len(self.contour))
        check_choice("layout", layout, GRASP_LAYOUTS)
        n_corners = len(self.corners)
        if layout == "auto":
            layout = "corners" if n == n_corners else "arc_length"
        if layout == "corners":
            if n != n_corners:
                raise RangeError(
                    f"layout='corners' needs n_robots equal to the number of corners "
                    f"({n_corners}), got n_robots={n}"
                )
            return self.corners.copy()
        if layout == "corners_and_midpoints":
            return self._corners_and_midpoints(n)
        return self._arc_length(n)

    def _arc_length(self, n: int) -> np.ndarray:
        c = len(self.contour)
        targets = np.arange(n) * (self.perimeter / n)
        # nearest contour position by arc length (contour is closed: index C wraps to 0)
        pos = np.searchsorted(self._arc, targets)
        pos = np.clip(pos, 1, c)
        left = pos - 1
        pick = np.where(targets - self._arc[left] <= self._arc[pos] - targets, left, pos) % c
        if len(np.unique(pick)) != n:
            raise RangeError(
                f"n_robots={n} is too many for a contour of {c} nodes spaced by arc length: "
                "two robots would grasp the same node; refine the mesh"
            )
        return self.contour[pick]

    def _corners_and_midpoints(self, n: int) -> np.ndarray:
        if len(self.corners) != 4 or n != 6:
            raise RangeError(
                "layout='corners_and_midpoints' needs a 4-corner sheet and n_robots=6, got "
                f"{len(self.corners)} corners and n_robots={n}"
            )
        index_in_contour = {int(node): k for k, node in enumerate(self.contour)}
        cpos = np.array([index_in_contour[int(k)] for k in self.corners])
        arc_c = self._arc[cpos]
        arc_next = np.append(arc_c[1:], self.perimeter)
        side = arc_next - arc_c
        longest = side.max()
        is_long = np.isclose(side, longest, rtol=1e-9, atol=0.0)
        chosen = np.flatnonzero(is_long)
        if len(chosen) == 4:  # square: take the sides parallel to y (the 2nd and 4th sides)
            chosen = np.array([1, 3])
        elif len(chosen) != 2:
            raise RangeError("layout='corners_and_midpoints' needs two longest sides")
        picks = [int(cpos[k]) for k in range(4)]
        for k in chosen:
            mid = arc_c[k] + 0.5 * side[k]
            idx = int(np.argmin(np.abs(self._arc[:-1] - mid)))
            picks.append(idx)
        picks = np.array(sorted(set(picks)))
        if len(picks) != 6:
            raise RangeError("layout='corners_and_midpoints': mesh too coarse, refine it")
        return self.contour[picks]


def rectangle_mesh(width: float, height: float, nx: int, ny: int) -> SheetMesh:
    """A ``width × height`` rectangular sheet with an ``nx × ny`` grid of nodes.

    Parameters
    ----------
    width, height : float
        Side lengths along x and y [m], > 0.
    nx, ny : int
        Nodes along x and along y (>= 2). Each grid cell is split into two triangles by its
        diagonal from the lower-left to the upper-right node.

    Returns
    -------
    SheetMesh
        ``M = nx * ny`` nodes (node ``iy * nx + ix``), centred at the origin; corners in the order
        bottom-left, bottom-right, top-right, top-left.
    """
    w = check_scalar("width", width, low=0.0, low_open=True)
    h = check_scalar("height", height, low=0.0, low_open=True)
    nx = check_int("nx", nx, low=2)
    ny = check_int("ny", ny, low=2)
    xs = np.linspace(-w / 2, w / 2, nx)
    ys = np.linspace(-h / 2, h / 2, ny)
    gx, gy = np.meshgrid(xs, ys)  # (ny, nx)
    nodes = np.vstack([gx.ravel(), gy.ravel(), np.zeros(nx * ny)])
    idx = np.arange(nx * ny).reshape(ny, nx)
    a = idx[:-1, :-1].ravel()  # lower-left of each cell
    b = idx[:-1, 1:].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[1:, :-1].ravel()
    triangles = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    contour = np.concatenate(
        [idx[0, :-1], idx[:-1, -1], idx[-1, :0:-1], idx[:0:-1, 0]]
    )  # bottom →, right ↑, top ←, left ↓
    corners = np.array([idx[0, 0], idx[0, -1], idx[-1, -1], idx[-1, 0]])
    return SheetMesh(
        nodes=nodes,
        triangles=triangles.astype(np.intp),
        edges=_unique_edges(triangles).astype(np.intp),
        contour=contour.astype(np.intp),
        corners=corners.astype(np.intp),
        grid_shape=(ny, nx),
    )


def _segments_intersect(xy: np.ndarray) -> bool:
    """True if two non-adjacent edges of the closed polygon ``xy (2, V)`` intersect."""
    p = xy.T
    q = np.roll(p, -1, axis=0)
    v = len(p)

    def orient(a, b, c):
        return np.sign(
            (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
            - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
        )

    i, j = np.triu_indices(v, k=2)
    keep = ~((i == 0) & (j == v - 1))  # first and last edges share a vertex
    i, j = i[keep], j[keep]
    a, b, c, d = p[i], q[i], p[j], q[j]
    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    return bool(np.any((o1 * o2 < 0) & (o3 * o4 < 0)))


def _points_in_polygon(pts: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Even-odd rule: which of ``pts (2, P)`` lie inside the polygon ``xy (2, V)``."""
    x, y = pts[0][:, None], pts[1][:, None]
    x0, y0 = xy[0][None, :], xy[1][None, :]
    x1, y1 = np.roll(xy[0], -1)[None, :], np.roll(xy[1], -1)[None, :]
    crosses = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xint = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return np.count_nonzero(crosses & (x < xint), axis=1) % 2 == 1


def _distance_to_polygon(pts: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Distance [m] from ``pts (2, P)`` to the boundary of polygon ``xy (2, V)``."""
    a = xy.T[None, :, :]
    b = np.roll(xy, -1, axis=1).T[None, :, :]
    p = pts.T[:, None, :]
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=2) / np.sum(ab * ab, axis=2), 0.0, 1.0)
    closest = a + t[..., None] * ab
    return np.min(np.linalg.norm(p - closest, axis=2), axis=1)


def polygon_mesh(vertices, spacing: float) -> SheetMesh:
    """A flat sheet whose contour is a simple polygon, meshed at a target node spacing.

    The boundary is sampled at most ``spacing`` apart (every polygon vertex is a node), the
    interior gets a triangular lattice of pitch ``spacing`` (points closer than ``spacing / 2``
    to the boundary dropped), and the points are Delaunay-triangulated (scipy), keeping the
    triangles whose centroid lies inside the polygon.

    Parameters
    ----------
    vertices : array_like (2, V)
        Polygon corners [m], V >= 3, either orientation (stored counter-clockwise), not
        self-intersecting. The mesh is translated so the polygon's area centroid is the origin.
    spacing : float
        Target node spacing [m], > 0 and smaller than the shortest side.

    Returns
    -------
    SheetMesh
        ``corners`` are the polygon vertices; ``contour`` starts at the first vertex.
    """
    from scipy.spatial import Delaunay

    xy = as_array("vertices", vertices, (2, None))
    if xy.shape[1] < 3:
        raise ShapeError(f"vertices must have at least 3 columns (corners), got {xy.shape[1]}")
    h = check_scalar("spacing", spacing, low=0.0, low_open=True)
    side = np.linalg.norm(np.roll(xy, -1, axis=1) - xy, axis=0)
    if np.any(side <= 0):
        raise ShapeError("vertices must not repeat consecutive points (a side has length 0)")
    if _segments_intersect(xy):
        raise ShapeError("vertices must form a simple polygon (two sides cross)")
    area = _signed_area(xy)
    if abs(area) <= 1e-12 * max(1.0, float(np.max(side)) ** 2):
        raise ShapeError(f"vertices must enclose a non-zero area, got area {area}")
    if h >= side.min():
        raise RangeError(f"spacing must be < the shortest side ({side.min():.6g} m), got {h}")
    if area < 0:  # store counter-clockwise, keeping the first vertex first
        xy = np.concatenate([xy[:, :1], xy[:, :0:-1]], axis=1)
        side = np.linalg.norm(np.roll(xy, -1, axis=1) - xy, axis=0)
    # area centroid
    x, y = xy
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    a2 = np.sum(cross)
    cx = np.sum((x + np.roll(x, -1)) * cross) / (3 * a2)
    cy = np.sum((y + np.roll(y, -1)) * cross) / (3 * a2)
    xy = xy - np.array([[cx], [cy]])

    boundary = []
    for k in range(xy.shape[1]):
        nseg = int(np.ceil(side[k] / h))
        t = np.arange(nseg) / nseg
        a, b = xy[:, k], xy[:, (k + 1) % xy.shape[1]]
        boundary.append(a[:, None] + t[None, :] * (b - a)[:, None])
    sizes = [seg.shape[1] for seg in boundary]
    corner_pos = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    bnd = np.concatenate(boundary, axis=1)

    lo, hi = xy.min(axis=1), xy.max(axis=1)
    dy = h * np.sqrt(3) / 2
    rows = np.arange(lo[1], hi[1] + dy, dy)
    cols = np.arange(lo[0], hi[0] + h, h)
    gx, gy = np.meshgrid(cols, rows)
    gx = gx + (np.arange(len(rows))[:, None] % 2) * (h / 2)
    grid = np.vstack([gx.ravel(), gy.ravel()])
    inside = _points_in_polygon(grid, xy)
    grid = grid[:, inside]
    grid = grid[:, _distance_to_polygon(grid, xy) > 0.5 * h]
    pts = np.concatenate([bnd, grid], axis=1)

    tri = Delaunay(pts.T).simplices
    cen = pts[:, tri].mean(axis=2)  # (2, T)
    tri = tri[_points_in_polygon(cen, xy)]
    # counter-clockwise orientation seen from +z
    p0, p1, p2 = (pts[:, tri[:, k]] for k in range(3))
    cw = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0]) < 0
    tri[cw] = tri[cw][:, [0, 2, 1]]
    used = np.zeros(pts.shape[1], bool)
    used[tri.ravel()] = True
    if not np.all(used[: bnd.shape[1]]):
        raise RangeError(f"spacing={h} is too coarse to mesh this polygon; use a smaller one")
    remap = np.cumsum(used) - 1
    pts = pts[:, used]
    tri = remap[tri]
    nb = bnd.shape[1]
    nodes = np.vstack([pts, np.zeros(pts.shape[1])])
    return SheetMesh(
        nodes=nodes,
        triangles=tri.astype(np.intp),
        edges=_unique_edges(tri).astype(np.intp),
        contour=np.arange(nb, dtype=np.intp),
        corners=corner_pos.astype(np.intp),
    )
