"""What both sheet models share: mesh and grasp validation, rest pose, rigid placement."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack
from scipy.sparse.csgraph import reverse_cuthill_mckee

try:  # BLAS thread limits (the band factorization below runs single-threaded)
    from threadpoolctl import threadpool_limits as _threadpool_limits
except ImportError:  # pragma: no cover - without it the factorization runs as BLAS is set up
    _threadpool_limits = None

try:  # the kernel behind ``csr_matrix @ dense``, without its ~10 µs of Python dispatch
    from scipy.sparse._sparsetools import csr_matvecs as _csr_matvecs
except ImportError:  # pragma: no cover - a scipy without it: the public product is used
    _csr_matvecs = None

from formation.errors import RangeError, ShapeError
from formation.validation import as_array, check_choice, check_int, check_scalar, reject_unknown

from .mesh import GRASP_LAYOUTS, SheetMesh


def _rigid_fit_2d(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares planar rotation ``Q (2, 2)`` and shift ``t (2,)``: ``dst ≈ Q src + t``.

    ``src``, ``dst`` are ``(2, N)`` point sets [m] (2D Procrustes without scaling): with the
    centred sets a, b, ``Q = R(θ)`` with ``(cos θ, sin θ) ∝ (Σ a·b, Σ a × b)``. Called once per
    sheet update, so it takes three numpy calls (the two centroids and the moments
    ``src dstᵀ``) and does the rest in Python floats: ``Σ a·b = tr(src dstᵀ) − n c_s·c_d`` and
    ``Σ a × b = (src dstᵀ)₀₁ − (src dstᵀ)₁₀ − n c_s × c_d``.
    """
    n = src.shape[1]
    (sx, sy), (dx, dy) = src.sum(axis=1).tolist(), dst.sum(axis=1).tolist()
    (m00, m01), (m10, m11) = (src @ dst.T).tolist()
    csx, csy, cdx, cdy = sx / n, sy / n, dx / n, dy / n
    dot = (m00 - sx * cdx) + (m11 - sy * cdy)
    cross = (m01 - sx * cdy) - (m10 - sy * cdx)
    norm = math.hypot(dot, cross)
    if norm == 0.0:
        c, s = 1.0, 0.0
    else:
        c, s = dot / norm, cross / norm
    q = np.array([[c, -s], [s, c]])
    return q, np.array([cdx - (c * csx - s * csy), cdy - (s * csx + c * csy)])


def _option_names(setup) -> list[str]:
    """Keyword-only parameter names of a ``_setup`` method (the accepted options)."""
    import inspect

    return [n for n, q in inspect.signature(setup).parameters.items() if q.kind is q.KEYWORD_ONLY]


def _incidence(pairs: np.ndarray, n_nodes: int) -> sp.csr_matrix:
    """Signed incidence ``B (S, M)``: row s has −1 at ``pairs[s, 0]`` and +1 at ``pairs[s, 1]``."""
    s = len(pairs)
    rows = np.repeat(np.arange(s), 2)
    cols = pairs.ravel()
    vals = np.tile([-1.0, 1.0], s)
    return sp.csr_matrix((vals, (rows, cols)), shape=(s, n_nodes))


class _DenseProduct:
    """A constant CSR matrix ``A (m, n)`` applied to dense ``(n, k)`` arrays: ``A @ x``.

    Calls scipy's CSR kernel (``csr_matvecs``) directly when it is available and gives the
    same result as ``A @ x`` (checked once at construction on a random array); the public
    product otherwise. The kernel is the one ``A @ x`` runs, so the results are identical; only
    the per-call dispatch (~10 µs) is saved.
    """

    def __init__(self, mat: sp.spmatrix) -> None:
        mat = sp.csr_matrix(mat)
        mat.sort_indices()
        self.mat = mat
        self._args = (mat.shape[0], mat.shape[1])
        self._csr = (mat.indptr, mat.indices, mat.data)
        self._direct = False
        if _csr_matvecs is not None:
            x = np.random.default_rng(0).standard_normal((mat.shape[1], 3))
            try:
                self._direct = bool(np.array_equal(self._kernel(x), mat @ x))
            except (TypeError, ValueError, RuntimeError):  # pragma: no cover - other scipy
                self._direct = False

    def _kernel(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=float)
        out = np.zeros((self._args[0], x.shape[1]))
        _csr_matvecs(*self._args, x.shape[1], *self._csr, x.ravel(), out.ravel())
        return out

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        """``A @ x`` for a float array ``x (n, k)``; a new C-ordered ``(m, k)`` array."""
        if self._direct:
            return self._kernel(x)
        return np.asarray(self.mat @ x)


def _band_cholesky(mat: sp.spmatrix, fill_limit: float, *, natural_order: bool = True):
    """Banded Cholesky factor of the SPD ``mat``, or its sparse LU when the band is too wide.

    The one factorization helper of both sheet models. The band is taken in reverse
    Cuthill–McKee order, or (``natural_order``, the mass–spring default) in the matrix's own
    order when that is at most 1.25 times as wide as RCM's (then no permutation is needed: the
    row-major node order of a grid). Returns ``(order, band, lu)``: ``order`` the permutation
    (None for the identity), and either ``band``, the LAPACK upper band factor (``dpbtrf``), with
    ``lu`` None, or, when the band storage ``(bandwidth + 1) n`` exceeds ``fill_limit`` times the
    non-zeros of scipy's sparse LU of ``mat`` or the matrix is not positive definite, ``band``
    None and ``lu`` that ``splu`` factor (of ``mat`` in its own order; ``order`` is then None).

    Raises
    ------
    RuntimeError
        From ``splu`` when ``mat`` is singular.
    """
    from scipy.sparse.linalg import splu

    a = sp.csr_matrix(mat)
    a.eliminate_zeros()
    n = a.shape[0]

    def bandwidth(m):
        c = m.tocoo()
        return int(np.max(np.abs(c.col - c.row))) if c.nnz else 0

    lu = splu(a.tocsc())
    order = reverse_cuthill_mckee(a, symmetric_mode=True).astype(np.intp)
    if natural_order and bandwidth(a) <= 1.25 * bandwidth(a[order][:, order]):
        order = None  # not worth a gather and a scatter per solve (a grid: 2 nx against 2 nx − 1)
    ap = (a if order is None else a[order][:, order]).tocoo()
    bw = bandwidth(ap)
    if (bw + 1) * n > fill_limit * (lu.L.nnz + lu.U.nnz):
        return None, None, lu
    upper = ap.row <= ap.col
    ab = np.zeros((bw + 1, n))  # LAPACK upper band storage: ab[bw + i − j, j]
    ab[bw + ap.row[upper] - ap.col[upper], ap.col[upper]] = ap.data[upper]
    with _one_blas_thread():
        band, info = lapack.dpbtrf(ab, lower=0)
    if info != 0:
        return None, None, lu
    return order, band, None


def _one_blas_thread():
    """A context in which BLAS/LAPACK run on one thread (threadpoolctl), if available.

    ``dpbtrf`` of a narrow band (half-bandwidth below LAPACK's block size 32, every sheet mesh
    here) is the unblocked ``dpbtf2``: one level-2 ``dsyr`` per column, which OpenBLAS hands
    to its threads. On a 2-core machine the hand-offs cost about a thousand times the
    arithmetic: the Fig. 1 mass–spring factor (121 columns, band 22) took 0.85 s CPU (1.8 s
    wall at load 3) with OpenBLAS's 2 threads and 2 ms with one; the factor is the same bit
    for bit (it only splits each rank-1 update by columns).
    """
    if _threadpool_limits is None:  # pragma: no cover
        return contextlib.nullcontext()
    return _threadpool_limits(1, user_api="blas")


class _SheetBase:
    """Validation of ``(mesh, n_robots, grasp)``, the rest pose and the ``update`` input.

    A model defines its options as the keyword-only parameters of ``_setup``; unknown options
    are rejected with a hint before ``_setup`` runs.
    """

    def __init__(self, mesh, n_robots: int, **options) -> None:
        reject_unknown(type(self).__name__, options, _option_names(self._setup))
        self._setup(mesh, n_robots, **options)

    @property
    def nodes(self) -> np.ndarray:
        """Current node positions ``(3, M)`` [m] (a copy; models keep them as ``_x (M, 3)``)."""
        return self._x.T.copy()

    def _init_grasp(self, mesh, n_robots, grasp, grasp_height) -> None:
        if not isinstance(mesh, SheetMesh):
            raise ShapeError(
                f"mesh must be a SheetMesh (from rectangle_mesh or polygon_mesh), "
                f"got {type(mesh).__name__}"
            )
        self._mesh = mesh
        n = check_int("n_robots", n_robots, low=2, high=len(mesh.contour))
        if isinstance(grasp, str):
            check_choice("grasp", grasp, GRASP_LAYOUTS)
            nodes = mesh.grasp_nodes(n, grasp)
        else:
            arr = np.asarray(grasp)
            if arr.shape != (n,) or not np.issubdtype(arr.dtype, np.integer):
                raise ShapeError(
                    f"grasp must be a layout name or {n} integer node indices (one per robot), "
                    f"got {arr.dtype} array of shape {arr.shape}"
                )
            bad = ~np.isin(arr, mesh.contour)
            if np.any(bad):
                raise RangeError(
                    f"grasp nodes must lie on the contour, got node {int(arr[bad][0])}"
                )
            if len(np.unique(arr)) != n:
                raise RangeError(f"grasp nodes must be distinct, got {arr.tolist()}")
            nodes = arr.astype(np.intp)
        self._n = n
        self._grasp = nodes
        self._grasp.setflags(write=False)
        self._zg = check_scalar("grasp_height", grasp_height)
        rest = mesh.nodes.copy()
        rest[:2] -= rest[:2, nodes].mean(axis=1, keepdims=True)
        rest[2] += self._zg
        rest.setflags(write=False)
        self._rest = rest
        free = np.ones(mesh.n_nodes, bool)
        free[nodes] = False
        self._free = np.flatnonzero(free)
        self._placed = False
        self._last_grasp = rest[:2, nodes].copy()

    # public read-only views -------------------------------------------------------------
    @property
    def mesh(self) -> SheetMesh:
        """The rest mesh."""
        return self._mesh

    @property
    def n_robots(self) -> int:
        """Number of robots N."""
        return self._n

    @property
    def grasp_nodes(self) -> np.ndarray:
        """Node index grasped by each robot, shape (N,), counter-clockwise around the contour."""
        return self._grasp

    @property
    def rest_nodes(self) -> np.ndarray:
        """Undeformed nodes ``(3, M)`` [m]: grasp centroid at the origin, z = grasp height."""
        return self._rest

    @property
    def rest_grasp_xy(self) -> np.ndarray:
        """Grasp points of the undeformed sheet ``(2, N)`` [m], centred at the origin."""
        return self._rest[:2, self._grasp].copy()

    # helpers ------------------------------------------------------------------------------
    def _check_update(self, grasp_xy, dt) -> tuple[np.ndarray, float]:
        # the common case first (a float (2, N) array and a float dt, both finite) in three
        # cheap checks; anything else goes through the full validation and its messages
        if (
            type(grasp_xy) is np.ndarray
            and grasp_xy.dtype == np.float64
            and grasp_xy.shape == (2, self._n)
            and type(dt) is float
            and 0.0 < dt < math.inf
            and math.isfinite(grasp_xy.sum())
        ):
            return grasp_xy, dt
        p = as_array("grasp_xy", grasp_xy, (2, None))
        if p.shape[1] != self._n:
            raise ShapeError(
                f"grasp_xy must have shape (2, {self._n}) (one column per robot of this sheet), "
                f"got shape {p.shape}"
            )
        h = check_scalar("dt", dt, low=0.0, low_open=True)
        return p, h

    def _placed_rest(self, grasp_xy: np.ndarray) -> np.ndarray:
        """Rest nodes ``(3, M)`` moved by the planar rigid motion best fitting ``grasp_xy``."""
        q, t = _rigid_fit_2d(self._rest[:2, self._grasp], grasp_xy)
        x = self._rest.copy()
        x[:2] = q @ x[:2] + t[:, None]
        return x
