"""Graph Laplacians and neighbour queries (the names of ``rps.utilities.graph``).

Laplacians are ``(N, N)`` float arrays L = D − A of undirected simple graphs.  The random graphs
take an injected ``rng`` (a ``numpy.random.Generator``, or a ``numpy.random.RandomState`` to
reproduce the draws rps makes from NumPy's legacy global state); without one a fresh
``default_rng()`` is used — never the global state.
"""

from __future__ import annotations

import numpy as np

from formation.errors import RobotIdError, ShapeError
from formation.validation import as_array
from harness.utilities._checks import _count, _gain, _resolve_rng

__all__ = [
    "completeGL",
    "cycleGL",
    "cycle_GL",
    "delta_disk_neighbors",
    "lineGL",
    "randomGL",
    "random_connectedGL",
    "topological_neighbors",
]


def _integers(rng, high: np.ndarray) -> np.ndarray:
    """One uniform integer in [0, high_k) per entry, drawn in order."""
    if isinstance(rng, np.random.RandomState):
        return np.array([rng.randint(int(h), size=(1, 1))[0, 0] for h in high], dtype=np.int64)
    return rng.integers(0, high)


def _add_edges(L: np.ndarray, i: np.ndarray, j: np.ndarray) -> None:
    L[i, j] = -1.0
    L[j, i] = -1.0
    np.add.at(L, (i, i), 1.0)
    np.add.at(L, (j, j), 1.0)


def cycle_GL(N):
    """Laplacian of the cycle 0–1–…–(N−1)–0 (N >= 3; rps returns non-Laplacians for N < 3).

    Returns
    -------
    (N, N) float array
    """
    n = _count("cycle_GL", "N", N, low=3)
    L = 2.0 * np.eye(n)
    k = np.arange(n)
    L[k, (k + 1) % n] = -1.0
    L[(k + 1) % n, k] = -1.0
    return L


def cycleGL(n):
    """V2 name of :func:`cycle_GL` (n >= 3)."""
    _count("cycleGL", "n", n, low=3)
    return cycle_GL(n)


def lineGL(N):
    """Laplacian of the path 0–1–…–(N−1) (N >= 2, as V2 asserts; rps V1 gives [[1]] for N = 1).

    Returns
    -------
    (N, N) float array
    """
    n = _count("lineGL", "N", N, low=2)
    k = np.arange(n - 1)
    L = np.zeros((n, n))
    _add_edges(L, k, k + 1)
    return L


def completeGL(N):
    """Laplacian of the complete graph, N·I − 11ᵀ (N >= 1).

    Returns
    -------
    (N, N) float array
    """
    n = _count("completeGL", "N", N, low=1)
    return n * np.eye(n) - np.ones((n, n))


def random_connectedGL(v, e, *, rng=None):
    """Random connected graph: node i (1..v−1) links to a uniform earlier node, then up to ``e``
    extra edges drawn uniformly from the remaining pairs (rps's construction and draw order).

    Returns
    -------
    (v, v) float array
    """
    where = "random_connectedGL"
    v = _count(where, "v", v, low=1)
    e = _count(where, "e", e, low=0)
    gen = _resolve_rng(where, rng)
    L = np.zeros((v, v))
    if v > 1:
        child = np.arange(1, v)
        _add_edges(L, child, _integers(gen, child))
    free = np.triu(L == 0, 1)  # strict upper triangle, not yet an edge (row-major order)
    pi, pj = np.nonzero(free)
    k = min(e, pi.size)
    if k <= 0:
        return L
    pick = gen.permutation(pi.size)[:k]
    _add_edges(L, pi[pick], pj[pick])
    return L


def randomGL(v, e, *, rng=None):
    """Random graph with ``min(e, v(v−1)/2)`` edges drawn uniformly (possibly disconnected).

    Returns
    -------
    (v, v) float array
    """
    where = "randomGL"
    v = _count(where, "v", v, low=1)
    e = _count(where, "e", e, low=0)
    gen = _resolve_rng(where, rng)
    pi, pj = np.triu_indices(v, 1)
    L = np.zeros((v, v))
    k = min(e, pi.size)
    pick = gen.permutation(pi.size)[:k]
    _add_edges(L, pi[pick], pj[pick])
    return L


def _agent(where: str, agent, n: int) -> int:
    if isinstance(agent, bool) or not isinstance(agent, (int, np.integer)):
        raise RobotIdError(f"{where}: agent must be an integer index, got {agent!r}")
    if not 0 <= int(agent) < n:
        raise RobotIdError(f"{where}: agent must be in [0, {n - 1}], got {int(agent)}")
    return int(agent)


def topological_neighbors(L, agent):
    """Indices j ≠ agent with L[agent, j] ≠ 0 (the caller's L is not modified, unlike rps).

    Returns
    -------
    (M,) int array
    """
    where = "topological_neighbors"
    L = as_array(f"{where}: L", L, (None, None))
    if L.shape[0] != L.shape[1]:
        raise ShapeError(f"{where}: L must be square (N, N), got shape {L.shape}")
    a = _agent(where, agent, L.shape[0])
    row = L[a] != 0
    row[a] = False
    return np.flatnonzero(row)


def delta_disk_neighbors(poses, agent, delta):
    """Indices j ≠ agent with ‖p_j − p_agent‖ ≤ ``delta`` [m] (``poses`` (2 or 3, N)).

    Returns
    -------
    (M,) int array
    """
    where = "delta_disk_neighbors"
    poses = as_array(f"{where}: poses", poses, (None, None))
    if poses.shape[0] < 2:
        raise ShapeError(f"{where}: poses must have at least 2 rows (x; y), got {poses.shape}")
    a = _agent(where, agent, poses.shape[1])
    d = _gain(where, "delta", delta, positive=False)
    diff = poses[:2] - poses[:2, a : a + 1]
    near = np.sqrt(diff[0] * diff[0] + diff[1] * diff[1]) <= d
    near[a] = False
    return np.flatnonzero(near)
