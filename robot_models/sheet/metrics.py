"""Sheet metrics: edge stretch, sag, node-to-obstacle distances, the formation polygon.

All functions take node positions ``(3, M)`` as returned by ``sheet.update`` and are vectorized
over nodes, edges and obstacles.
"""

from __future__ import annotations

import numpy as np

from formation.errors import RangeError, ShapeError
from formation.validation import as_array, check_scalar

from .mesh import SheetMesh

__all__ = [
    "formation_polygon",
    "max_stretch_ratio",
    "min_distance_to_centers",
    "min_distance_to_circles",
    "sag",
]


def _nodes(mesh: SheetMesh, nodes) -> np.ndarray:
    if not isinstance(mesh, SheetMesh):
        raise ShapeError(f"mesh must be a SheetMesh, got {type(mesh).__name__}")
    return as_array("nodes", nodes, (3, mesh.n_nodes))


def max_stretch_ratio(mesh: SheetMesh, nodes) -> float:
    """Largest edge length ratio ``max_e ‖x_j − x_i‖ / ‖x̄_j − x̄_i‖`` over the mesh edges.

    Parameters
    ----------
    mesh : SheetMesh
        Rest mesh (M nodes, E edges).
    nodes : array_like (3, M)
        Deformed node positions [m].

    Returns
    -------
    float
        Dimensionless; 1 for an undeformed (or rigidly moved) sheet, > 1 when stretched.
    """
    x = _nodes(mesh, nodes)
    i, j = mesh.edges[:, 0], mesh.edges[:, 1]
    length = np.linalg.norm(x[:, j] - x[:, i], axis=0)
    return float(np.max(length / mesh.edge_lengths()))


def sag(mesh: SheetMesh, nodes, reference_z: float | None = None) -> tuple[float, float]:
    """Mean and maximum sag [m]: depth of the nodes below a reference height.

    Parameters
    ----------
    mesh : SheetMesh
        Rest mesh (M nodes).
    nodes : array_like (3, M)
        Node positions [m].
    reference_z : float, optional
        Reference height [m], e.g. the grasp height. Default: the highest node (for a sheet
        hanging from its grasp points, the grasp height).

    Returns
    -------
    (mean, max) : tuple of float
        ``mean_k(z_ref − z_k)`` and ``max_k(z_ref − z_k)`` [m].
    """
    x = _nodes(mesh, nodes)
    z_ref = float(np.max(x[2])) if reference_z is None else check_scalar("reference_z", reference_z)
    depth = z_ref - x[2]
    return float(np.mean(depth)), float(np.max(depth))


def _centers(centers, radii=None):
    c = as_array("centers", centers, (2, None))
    if radii is None:
        return c, None
    r = as_array("radii", radii)
    if r.ndim == 0:
        r = np.full(c.shape[1], float(r))
    if r.shape != (c.shape[1],):
        raise ShapeError(
            f"radii must be a scalar or have shape ({c.shape[1]},) like centers' columns, "
            f"got shape {r.shape}"
        )
    if np.any(r < 0):
        raise RangeError(f"radii must be >= 0, got {r}")
    return c, r


def _center_distances(nodes, c: np.ndarray) -> np.ndarray:
    x = as_array("nodes", nodes, (3, None))
    d = x[:2, :, None] - c[:, None, :]  # (2, M, K)
    return np.sqrt(np.sum(d * d, axis=0))  # (M, K)


def min_distance_to_centers(nodes, centers) -> float:
    """Paper's Fig. 3 metric: ``min_k min_j ‖x_k,xy − q_j‖`` [m], node to obstacle *centre*.

    The paper compares this value with the obstacle radius (0.16 m): the sheet is clear of the
    obstacles while it stays above the radius.

    Parameters
    ----------
    nodes : array_like (3, M)
        Node positions [m]; only x and y are used (planar distance).
    centers : array_like (2, K)
        Obstacle centres [m].

    Returns
    -------
    float
        The minimum planar distance [m]; ``inf`` if there are no obstacles (K = 0).
    """
    c, _ = _centers(centers)
    if c.shape[1] == 0:
        return float("inf")
    return float(np.min(_center_distances(nodes, c)))


def min_distance_to_circles(nodes, centers, radii) -> float:
    """``min_k min_j (‖x_k,xy − q_j‖ − r_j)`` [m], node to obstacle circle *boundary*.

    Negative when a node lies inside a circle. Equals :func:`min_distance_to_centers` minus the
    radius when all radii are equal.

    Parameters
    ----------
    nodes : array_like (3, M)
        Node positions [m]; only x and y are used.
    centers : array_like (2, K)
        Circle centres [m].
    radii : float or array_like (K,)
        Circle radii [m], >= 0.

    Returns
    -------
    float
        The signed clearance [m]; ``inf`` if K = 0.
    """
    c, r = _centers(centers, radii)
    if c.shape[1] == 0:
        return float("inf")
    return float(np.min(_center_distances(nodes, c) - r[None, :]))


def formation_polygon(grasp_xy) -> np.ndarray:
    """The closed formation polygon through the grasp points in robot (contour) order.

    Parameters
    ----------
    grasp_xy : array_like (2, N)
        Grasp / robot positions [m], N >= 2, counter-clockwise around the sheet's contour.

    Returns
    -------
    ndarray (2, N + 1)
        Vertices with the first repeated at the end, so column ``i → i + 1`` is the edge from
        robot ``i`` to robot ``(i + 1) mod N`` (where the virtual agents of the safety layer sit).
    """
    p = as_array("grasp_xy", grasp_xy, (2, None))
    if p.shape[1] < 2:
        raise ShapeError(f"grasp_xy must have at least 2 columns (robots), got {p.shape[1]}")
    return np.concatenate([p, p[:, :1]], axis=1)
