"""The previous ARAP implementation, kept only as the benchmark's baseline (not library code).

This is ``robot_models.sheet.arap.ArapSheet`` (with ``_SheetBase._check_update`` and
``_rigid_fit_2d`` of ``robot_models.sheet._base``) as it was before the batched local step with
the Gram-determinant closed form, the cheaper update loop and the spectral global step for
separable grids: the closed-form polar local step with ~25 numpy calls per iteration
(``_planar_rotations``) and a banded Cholesky (LAPACK ``dpbtrs``) global step. ``bench_sheet``
times it beside the current default on the same robot path, in alternating rounds, so that one
``harness bench`` run shows both. The code is unchanged apart from the class name, this
docstring, the helpers copied in so that later library changes do not reach it, and
``energy``/``best_rotations`` left out (they are not timed).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack
from scipy.sparse.csgraph import reverse_cuthill_mckee
from scipy.sparse.linalg import splu

try:  # the kernel behind ``csr_matrix @ vector``, without its ~10 µs of Python dispatch
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:  # pragma: no cover - a scipy without it: the public product is used
    _csr_matvec = None

from formation.errors import DivergenceError, ShapeError
from formation.validation import as_array, check_choice, check_int, check_scalar
from robot_models.sheet._base import _incidence, _SheetBase
from robot_models.sheet.arap import arap_weights
from robot_models.sheet.mesh import SheetMesh

__all__ = ["BaselineArapSheet"]

_WEIGHTS = ("cotangent", "uniform")
_EYE3 = np.eye(3)[:, :, None]
_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_MINUS_LEVI_CIVITA = -_LEVI_CIVITA  # [u]x_ij = −ε_ijk u_k
_ROTATIONS = ("polar", "newton", "svd")
_CROSS1, _CROSS2 = [1, 2, 0], [2, 0, 1]  # (a × b)_i = a_{i+1} b_{i+2} − a_{i+2} b_{i+1}
_CROSS = _CROSS1 + _CROSS2
_add = np.add.reduce
#: Closed-form local step only where ``σ₁σ₂ > _PLANAR_RCOND (σ₁² + σ₂²)`` (≈ σ₂/σ₁ > 1e-6; its
#: error grows like eps σ₁/σ₂, ≤ 3e-10 there); the SVD solves the rest.
_PLANAR_RCOND = 1e-6
#: Components (i, j) of A_k = S_kᵀ carried by the local step: all nine, row-major (component
#: 3 i + j), or, for a flat rest sheet, the first two columns, column-major (component 3 j + i).
_COMPONENTS_9 = np.array([(i, j) for i in range(3) for j in range(3)])
_COMPONENTS_PLANAR = np.array([(i, j) for j in range(2) for i in range(3)])
_WARM = ("rigid", "previous")


def _rigid_fit_2d(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares planar rotation ``Q (2, 2)`` and shift ``t (2,)``: ``dst ≈ Q src + t``."""
    n = src.shape[1]
    cs = src.sum(axis=1) / n
    cd = dst.sum(axis=1) / n
    a = src - cs[:, None]
    b = dst - cd[:, None]
    dot = float(a[0] @ b[0] + a[1] @ b[1])
    cross = float(a[0] @ b[1] - a[1] @ b[0])
    norm = math.hypot(dot, cross)
    if norm == 0.0:
        q = np.eye(2)
    else:
        c, s = dot / norm, cross / norm
        q = np.array([[c, -s], [s, c]])
    return q, cd - q @ cs


def _newton_rotations(
    a: np.ndarray, r: np.ndarray, max_iter: int, tol: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Maximize ``tr(Rᵀ A_k)`` over SO(3) by Newton steps ``R ← R cay([ω]×)``, batched.

    Works on row-major components: ``a``, ``r`` are ``(9, K)`` (``a[3 i + j] = A_ij``). With
    ``M = Rᵀ A``, ``P = sym(M)`` and ``v = vee(M − Mᵀ)`` the second-order expansion is
    ``tr(M) + ω·v − ½ ωᵀ (tr(P) I − P) ω``, so the step is ``ω = (tr(P) I − P)⁻¹ v``. Where that
    Hessian is not positive definite (far from the optimum) the gradient step
    ``v / (|tr M| + |v|)`` is taken instead; steps are capped at 1 rad. It converges
    quadratically near the optimum, also for the rank-2 covariances of a flat sheet. A linear
    function ``tr(Rᵀ A)`` has no spurious local maxima on SO(3), so a fixed point with a
    positive definite Hessian is the global maximizer.

    Returns the rotations ``(9, K)``, a mask of the entries whose Hessian was not positive
    definite at the last step, and the size of the last step [rad] (both shape (K,)).
    """
    r = r.copy()
    k = a.shape[1]
    pd = np.zeros(k, bool)
    norm = np.full(k, np.inf)
    a3 = a.reshape(3, 3, k)
    i1, i2 = [1, 2, 0], [2, 0, 1]
    for _ in range(max_iter):
        r3 = r.reshape(3, 3, k)
        m = np.einsum("piK,pjK->ijK", r3, a3)  # M = Rᵀ A, (3, 3, K)
        mt = m.transpose(1, 0, 2)
        v = np.einsum("ijk,jkK->iK", _MINUS_LEVI_CIVITA, m)  # vee(M − Mᵀ)
        tr = np.einsum("iiK->K", m)
        h = _EYE3 * tr - 0.5 * (m + mt)  # Hessian tr(P) I − P (symmetric)
        # cofactors C_ij = h[i+1, j+1] h[i+2, j+2] − h[i+1, j+2] h[i+2, j+1] (indices mod 3)
        ha, hb = h[i1], h[i2]
        cof = ha[:, i1] * hb[:, i2] - ha[:, i2] * hb[:, i1]
        det = np.einsum("jK,jK->K", h[0], cof[0])
        scale = np.abs(tr) + 1e-300
        pd = (h[0, 0] > 0) & (cof[2, 2] > 0) & (det > 1e-12 * scale**3)
        vnorm = np.sqrt(np.einsum("iK,iK->K", v, v))
        # Newton step where the Hessian is positive definite, else a gradient step (<= 1 rad)
        inv = np.where(pd, 1.0 / np.where(pd, det, 1.0), 0.0)
        g = np.where(pd, 0.0, 1.0 / (scale + vnorm))
        w = np.einsum("ijK,jK->iK", cof, v) * inv + g * v  # (3, K)
        th2 = np.einsum("iK,iK->K", w, w)
        norm = np.sqrt(th2)
        if np.all(pd) and float(np.max(norm)) <= tol:
            break
        w *= np.minimum(1.0, 1.0 / np.maximum(norm, 1e-300))
        # Cayley retraction (agrees with exp([w]x) to second order, keeps the convergence):
        # E = I + 2 / (1 + |u|²) ([u]x + [u]x²), u = w / 2, [u]x² = u uᵀ − |u|² I
        u = 0.5 * w
        uu = np.einsum("iK,iK->K", u, u)
        ux = np.einsum("ijk,kK->ijK", _MINUS_LEVI_CIVITA, u)
        e = _EYE3 + (2.0 / (1.0 + uu)) * (ux + u[:, None, :] * u[None, :, :] - _EYE3 * uu)
        r = np.einsum("ipK,pjK->ijK", r3, e).reshape(9, k)  # R ← R E
    return r, ~pd, norm


def _planar_rotations(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-form ``argmax_{R ∈ SO(3)} tr(Rᵀ A_k)`` for ``A_k = [a₀ a₁ 0]``, batched.

    ``a (2, 3, K)``: ``a[j, :, k]`` is column j of ``A_k = S_kᵀ`` (the third column is zero when
    the rest edges ``x̄_k − x̄_l`` lie in the plane z = const: a flat rest sheet). Then
    ``tr(Rᵀ A) = r₀·a₀ + r₁·a₁`` involves only the first two columns of R, and the optimal pair is
    the polar factor of the 3 × 2 matrix ``B = [a₀ a₁]`` (Kabsch/Horn in closed form):
    ``[r₀ r₁] = B G^{-1/2}`` with ``G = BᵀB``. For a 2 × 2 SPD ``G`` with ``s = √det G`` and
    ``t = √(tr G + 2 s)``, ``√G = (G + s I)/t``, so ``G^{-1/2} = adj(G + s I)/(s t)``, i.e.

        r₀ = ((g₁₁ + s) a₀ − g₀₁ a₁)/(s t),   r₁ = ((g₀₀ + s) a₁ − g₀₁ a₀)/(s t),

    and ``r₂ = r₀ × r₁ = (a₀ × a₁)/s`` completes a proper rotation, which reaches the upper bound
    ``σ₁ + σ₂`` of ``tr(Rᵀ A)`` over SO(3): it is the maximizer, unique when ``σ₂ > 0``. ``s`` is
    computed as ``|a₀ × a₁|`` (Lagrange's identity), which keeps the relative error at
    ~eps σ₁/σ₂ instead of eps (σ₁/σ₂)² for ``g₀₀ g₁₁ − g₀₁²``.

    Returns ``r (2, 3, K)`` (``r[j]`` = column j of ``R_k``) and a mask (K,) of the entries with
    ``s ≤ _PLANAR_RCOND · tr G`` (nearly rank 1, or not finite), which the caller must solve
    otherwise (SVD). About 25 numpy calls on ``(K,)``–``(2, 3, K)`` arrays, no Python loop.
    """
    rolled = a[:, _CROSS]  # (2, 6, K): a_j[i + 1] for i = 0, 1, 2, then a_j[i + 2]
    c = rolled[0, :3] * rolled[1, 3:]
    c -= rolled[0, 3:] * rolled[1, :3]  # a₀ × a₁
    s = np.sqrt(_add(c * c, axis=0))
    g = _add(a * a, axis=1)  # (2, K): g00, g11
    g01 = _add(a[0] * a[1], axis=0)
    tr = g[0] + g[1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # s = 0: flagged below
        d = 1.0 / (s * np.sqrt(tr + 2.0 * s))
        coef = g[::-1] + s  # (g11 + s, g00 + s)
        coef *= d
        r = a * coef[:, None, :]
        g01 *= d
        r -= a[::-1] * g01
    bad = ~(s > _PLANAR_RCOND * tr)
    return r, bad


def _complete(r2: np.ndarray) -> np.ndarray:
    """Full rotations ``(K, 3, 3)`` from their first two columns ``r2 (2, 3, K)`` (r₂ = r₀ × r₁)."""
    r0, r1 = r2[0], r2[1]
    out = np.empty((r2.shape[2], 3, 3))
    out[:, :, 0] = r0.T
    out[:, :, 1] = r1.T
    out[:, :, 2] = (r0[_CROSS1] * r1[_CROSS2] - r0[_CROSS2] * r1[_CROSS1]).T
    return out


def _svd_rotations(s: np.ndarray) -> np.ndarray:
    """``argmax_{R ∈ SO(3)} tr(R S_k)`` by SVD for ``s (K, 3, 3)``; returns ``(K, 3, 3)``."""
    u, _, vt = np.linalg.svd(s)
    r = np.swapaxes(vt, 1, 2) @ np.swapaxes(u, 1, 2)
    neg = np.linalg.det(r) < 0
    if np.any(neg):
        u = u.copy()
        u[neg, :, 2] *= -1.0
        r[neg] = np.swapaxes(vt[neg], 1, 2) @ np.swapaxes(u[neg], 1, 2)
    return r


class _SparseMap:
    """A constant CSR matrix applied as ``out += A x`` inside the iterations.

    The iterations multiply two constant sparse matrices per local/global iteration; the public
    ``A @ x`` spends about as long in scipy's Python dispatch as in the product at these sizes
    (a few thousand non-zeros). This calls scipy's CSR kernel directly when it is available and
    gives the same result as ``A @ x`` (checked once at construction on a random vector),
    and falls back to ``A @ x`` otherwise.
    """

    def __init__(self, mat: sp.csr_matrix) -> None:
        mat = sp.csr_matrix(mat)
        mat.eliminate_zeros()  # zero-weight edges (grid diagonals) and ē_j = 0: ~2/3 of them
        mat.sort_indices()
        self.mat = mat
        self.shape = mat.shape
        self._args = (mat.shape[0], mat.shape[1], mat.indptr, mat.indices, mat.data)
        self._direct = False
        if _csr_matvec is not None:
            x = np.random.default_rng(0).standard_normal(mat.shape[1])
            try:
                out = np.zeros(mat.shape[0])
                _csr_matvec(*self._args, x, out)
                self._direct = bool(np.allclose(out, mat @ x, rtol=1e-12, atol=1e-300))
            except (TypeError, ValueError, RuntimeError):  # pragma: no cover - other scipy
                self._direct = False

    def add_to(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``out += A x`` for C-contiguous float vectors ``x (n,)``, ``out (m,)``; returns out."""
        if self._direct:
            _csr_matvec(*self._args, x, out)
        else:
            out += self.mat @ x
        return out


class BaselineArapSheet(_SheetBase):
    """A 3D ARAP virtual sheet whose grasp nodes are the handles.

    Parameters
    ----------
    mesh : SheetMesh
        Rest mesh with M nodes.
    n_robots : int
        Number of robots N grasping the contour.
    grasp : str or array_like of int, default "auto"
        A layout of :meth:`SheetMesh.grasp_nodes` or N contour node indices in robot order.
    sag : float, default 1e-3
        Sag load per unit area [1/m], >= 0 (0: pure ARAP, the sheet stays in the handles'
        plane). See the module docstring.
    weights : {"cotangent", "uniform"}, default "cotangent"
        Edge weights, see :func:`arap_weights`.
    iterations : int, default 5
        Maximum local/global iterations per update, >= 1.
    tol : float, default 1e-6
        Stop when no node moved more than ``tol`` [m] in an iteration, >= 0.
    rotation : {"polar", "newton", "svd"}, default "polar"
        Local-step rotation solver, see :func:`best_rotations`. ``"polar"`` is the closed form
        for the flat rest meshes that :func:`rectangle_mesh` and :func:`polygon_mesh` make (the
        exact local step, as ``"svd"``, at a fraction of its cost); on a rest mesh that is not
        flat it uses the SVD.
    rotation_steps : int, default 1
        Newton steps of the local step per iteration for ``rotation="newton"`` (warm-started,
        so the local step is solved to ~1e-12 once the iterations settle; entries whose Newton
        Hessian is not positive definite are solved by SVD).
    warm_start : {"rigid", "previous"}, default "rigid"
        Start each update from the previous frame (``"previous"``) or from the previous frame
        moved by the planar rigid motion that best fits the old to the new grasp points
        (``"rigid"``: a rigid motion of the robots then moves the sheet rigidly in one iteration).
    grasp_height : float, default 0.0
        Height z of the handles [m].

    Notes
    -----
    ARAP is quasi-static: ``dt`` is validated and accumulated in :attr:`time` but does not
    change the result. The first update places the rest sheet by the best-fit rigid motion.
    """

    #: The banded Cholesky is used when its band storage is at most this many times the
    #: non-zeros of the sparse LU factors (see :meth:`_factorize`).
    _BAND_FILL = 4.0

    def _setup(
        self,
        mesh: SheetMesh,
        n_robots: int,
        *,
        grasp="auto",
        sag: float = 1.0e-3,
        weights: str = "cotangent",
        iterations: int = 5,
        tol: float = 1e-6,
        rotation: str = "polar",
        rotation_steps: int = 1,
        warm_start: str = "rigid",
        grasp_height: float = 0.0,
    ) -> None:
        self._init_grasp(mesh, n_robots, grasp, grasp_height)
        self.sag = check_scalar("sag", sag, low=0.0)
        self.weights = check_choice("weights", weights, _WEIGHTS)
        self.iterations = check_int("iterations", iterations, low=1)
        self.tol = check_scalar("tol", tol, low=0.0)
        self.rotation = check_choice("rotation", rotation, _ROTATIONS)
        self.rotation_steps = check_int("rotation_steps", rotation_steps, low=1)
        self.warm_start = check_choice("warm_start", warm_start, _WARM)
        m = mesh.n_nodes
        edges = mesh.edges
        self._w = arap_weights(mesh, self.weights)
        self._ei, self._ej = edges[:, 0], edges[:, 1]
        b = _incidence(edges, m)  # (E, M): −1 at i, +1 at j
        rest = self._rest.T  # (M, 3)
        self._ebar = rest[self._ei] - rest[self._ej]  # (E, 3), x̄_i − x̄_j
        self._eye9 = np.eye(3).reshape(9, 1)
        lap = (b.T @ sp.diags(self._w) @ b).tocsc()
        g = self._grasp
        # Free nodes in the order of the factorization (reverse Cuthill–McKee for the band).
        self._fo = self._factorize(lap)
        f = self._fo
        # The closed-form local step needs the rest edges in the plane z = const.
        self._planar = self.rotation == "polar" and not np.any(self._ebar[:, 2])
        self._cov9 = self._cov_map(_COMPONENTS_9)  # for energy() and the 3 × 3 solvers
        comps = _COMPONENTS_PLANAR if self._planar else _COMPONENTS_9
        cov = self._cov9 if not self._planar else self._cov_map(comps)
        cov = cov.tocsc()
        cols_f = (np.arange(3)[:, None] * m + f[None, :]).ravel()
        cols_g = (np.arange(3)[:, None] * m + g[None, :]).ravel()
        self._cov_f = _SparseMap(cov[:, cols_f])  # (C M, 3 F): x_f (3, F) ↦ A
        self._cov_g = cov[:, cols_g].tocsr()  # (C M, 3 N): x_h (3, N) ↦ A
        self._rhs_map = _SparseMap(self._rhs_map_for(comps))  # (3 F, C M): R ↦ b_f (3, F)
        self._cov9.eliminate_zeros()
        self._l_fh = lap[f][:, g].tocsr()
        self._load = np.zeros((3, len(f)))
        self._load[2] = self.sag * mesh.node_areas()[f]
        self._set_nodes(self._rest)
        self._r = np.repeat(self._eye9, m, axis=1)  # (9, M) row-major components of R_k
        self._r2 = None  # (2, 3, M) first two columns of R_k (closed-form path), or None
        self.time = 0.0
        self.iterations_used = 0
        self.last_change = 0.0

    # ------------------------------------------------------------------ state
    def _set_nodes(self, nodes: np.ndarray) -> None:
        """State from node positions ``(3, M)``: free nodes ``(3, F)`` in factor order, handles."""
        self._xf = np.ascontiguousarray(nodes[:, self._fo], dtype=float)
        self._xg = np.ascontiguousarray(nodes[:, self._grasp], dtype=float)

    @property
    def _x(self) -> np.ndarray:
        """Current node positions as ``(M, 3)`` (assembled from the state; a new array)."""
        x = np.empty((self.mesh.n_nodes, 3))
        x[self._fo] = self._xf.T
        x[self._grasp] = self._xg.T
        return x

    @property
    def rotations(self) -> np.ndarray:
        """Current per-node rotations ``(M, 3, 3)`` of the last local step (a copy)."""
        if self._r2 is not None:
            return _complete(self._r2)
        return np.ascontiguousarray(self._r.T).reshape(-1, 3, 3)

    def reset(self, grasp_xy=None) -> np.ndarray:
        """Back to the undeformed rest sheet; placed rigidly at ``grasp_xy (2, N)`` if given."""
        self._set_nodes(self._rest)
        self._r = np.repeat(self._eye9, self.mesh.n_nodes, axis=1)
        self._r2 = None
        self._placed = False
        self._last_grasp = self._rest[:2, self._grasp].copy()
        self.time = 0.0
        if grasp_xy is not None:
            p, _ = self._check_update(grasp_xy, 1.0)
            self._place(p)
        return self.nodes

    def settle(self, grasp_xy, *, iterations: int = 5000, tol: float = 1e-9) -> np.ndarray:
        """Solve the shape for handles at ``grasp_xy (2, N)`` to convergence.

        Runs up to ``iterations`` local/global iterations until no node moves more than ``tol``
        [m] (the per-update budget is unchanged afterwards). Use it to start from the converged
        drooping sheet. Returns the node positions ``(3, M)`` [m].
        """
        budget, stop = self.iterations, self.tol
        self.iterations = check_int("iterations", iterations, low=1)
        self.tol = check_scalar("tol", tol, low=0.0)
        try:
            time_before = self.time
            x = self.update(grasp_xy, 1.0)
            self.time = time_before
        finally:
            self.iterations, self.tol = budget, stop
        return x

    # ------------------------------------------------------------------ setup
    def _factorize(self, lap: sp.csc_matrix) -> np.ndarray:
        """Factorize ``L_ff`` once; return the free nodes in the factor's order (F,).

        ``L_ff`` (the weighted Laplacian restricted to the free nodes) is symmetric positive
        definite when every free node is tied to a handle by edges of non-zero weight. Its
        reverse Cuthill–McKee order makes it banded (half-bandwidth ≈ the shorter grid side: 21
        on 20 × 20, 41 on 40 × 40), and LAPACK's banded Cholesky ``dpbtrs`` then solves the
        three coordinates in place, about twice as fast as SuperLU's ``solve`` at these sizes
        although it does more flops (SuperLU's per-call overhead dominates). When the band
        storage ``(bandwidth + 1) F`` exceeds 4× the non-zeros of the sparse LU factors (a mesh
        that RCM does not band well) the sparse LU (scipy ``splu``) is used instead.
        """
        free = self._free
        l_ff = lap[free][:, free].tocsc()
        l_ff.eliminate_zeros()
        n_free = l_ff.shape[0]
        self._band = None
        self._lu = None
        if n_free == 0:
            return free
        try:
            lu = splu(l_ff)
        except RuntimeError as exc:  # singular: a free part of the mesh not tied to a handle
            raise DivergenceError(
                f"ArapSheet: the global system is singular ({exc}); every part of the mesh must "
                "be connected to a grasp node by edges of non-zero weight"
            ) from None
        order = reverse_cuthill_mckee(l_ff.tocsr(), symmetric_mode=True).astype(np.intp)
        lp = l_ff[order][:, order].tocoo()
        upper = lp.row <= lp.col
        bw = int(np.max(lp.col[upper] - lp.row[upper]))
        if (bw + 1) * n_free <= self._BAND_FILL * (lu.L.nnz + lu.U.nnz):
            ab = np.zeros((bw + 1, n_free))  # LAPACK upper band storage: ab[bw + i − j, j]
            ab[bw + lp.row[upper] - lp.col[upper], lp.col[upper]] = lp.data[upper]
            band, info = lapack.dpbtrf(ab, lower=0)
            if info == 0:
                self._band = band
                return free[order]
        self._lu = lu  # the band is too wide (or not positive definite): sparse LU
        return free

    def _solve(self, rhs: np.ndarray) -> np.ndarray:
        """``L_ff⁻¹ rhs`` for ``rhs (3, F)`` (C order, overwritten when banded); returns (3, F)."""
        if self._band is not None:
            x, _ = lapack.dpbtrs(self._band, rhs.T, lower=0, overwrite_b=1)
            return x.T
        return np.ascontiguousarray(self._lu.solve(rhs.T).T)

    def _cov_map(self, comps: np.ndarray) -> sp.csr_matrix:
        """Constant sparse map of the local step's covariances, ``(C M, 3 M)``.

        Maps ``x`` coordinate-major (``x[d M + l]`` = coordinate d of node l) to the components
        ``A_k[i, j]`` of ``A_k = S_kᵀ = Σ_l w_kl (x_k − x_l)(x̄_k − x̄_l)ᵀ`` listed in ``comps``
        (rows of ``(i, j)``; output row ``c M + k``).
        """
        m = self.mesh.n_nodes
        ea, eb, w, ebar = self._ei, self._ej, self._w, self._ebar
        ii, jj = comps[:, 0], comps[:, 1]
        comp = np.arange(len(comps))
        val = w[:, None] * ebar[:, jj]  # (E, C): w ē_j for component (i, j)
        rows, cols, vals = [], [], []
        for k in (ea, eb):  # both end nodes get the same (x_a − x_b) ēᵀ term
            r = comp[None, :] * m + k[:, None]
            rows += [r, r]
            cols += [ii[None, :] * m + ea[:, None], ii[None, :] * m + eb[:, None]]
            vals += [val, -val]
        return sp.csr_matrix(
            (
                np.concatenate(vals).ravel(),
                (np.concatenate(rows).ravel(), np.concatenate(cols).ravel()),
            ),
            shape=(len(comps) * m, 3 * m),
        )

    def _rhs_map_for(self, comps: np.ndarray) -> sp.csr_matrix:
        """Constant sparse map ``R ↦ b_f``, ``(3 F, C M)``, of the global step.

        ``b_k = Σ_l ½ w_kl (R_k + R_l)(x̄_k − x̄_l)`` for the free nodes in factor order (row
        ``d F + position of k``), from the components ``R_k[i, j]`` listed in ``comps`` (column
        ``c M + k``). Only the columns j of R that meet a non-zero ē_j are needed: the first two
        on a flat rest sheet.
        """
        m = self.mesh.n_nodes
        ea, eb, w, ebar = self._ei, self._ej, self._w, self._ebar
        ii, jj = comps[:, 0], comps[:, 1]
        comp = np.arange(len(comps))
        val = w[:, None] * ebar[:, jj]  # (E, C)
        pos = -np.ones(m, dtype=np.intp)
        pos[self._fo] = np.arange(len(self._fo))
        n_free = len(self._fo)
        rows, cols, vals = [], [], []
        for k, sign in ((ea, 0.5), (eb, -0.5)):
            keep = pos[k] >= 0
            r = ii[None, :] * n_free + pos[k][keep][:, None]
            half = sign * val[keep]
            for end in (ea, eb):
                rows.append(r)
                cols.append(comp[None, :] * m + end[keep][:, None])
                vals.append(half)
        return sp.csr_matrix(
            (
                np.concatenate(vals).ravel(),
                (np.concatenate(rows).ravel(), np.concatenate(cols).ravel()),
            ),
            shape=(3 * n_free, len(comps) * m),
        )

    @staticmethod
    def _svd9(a9: np.ndarray, mask: np.ndarray, r9: np.ndarray) -> np.ndarray:
        """Replace the rotations ``r9 (9, M)`` at ``mask`` by the SVD solution for ``A = Sᵀ``."""
        a = a9[:, mask].T.reshape(-1, 3, 3)  # A_k
        r = _svd_rotations(np.swapaxes(a, 1, 2))
        out = r9.copy()
        out[:, mask] = r.reshape(-1, 9).T
        return out

    @staticmethod
    def _svd_planar(a2: np.ndarray, mask: np.ndarray, r2: np.ndarray) -> None:
        """Set the closed-form rotations ``r2 (2, 3, M)`` at ``mask`` to the SVD solution."""
        s = np.zeros((int(np.count_nonzero(mask)), 3, 3))
        s[:, :2, :] = np.transpose(a2[:, :, mask], (2, 0, 1))  # S_k[j, i] = a[j, i, k]
        r = _svd_rotations(s)
        r2[:, :, mask] = np.transpose(r[:, :, :2], (2, 1, 0))

    def _check_update(self, grasp_xy, dt) -> tuple[np.ndarray, float]:
        p = as_array("grasp_xy", grasp_xy, (2, None))
        if p.shape[1] != self._n:
            raise ShapeError(
                f"grasp_xy must have shape (2, {self._n}) (one column per robot of this sheet), "
                f"got shape {p.shape}"
            )
        h = check_scalar("dt", dt, low=0.0, low_open=True)
        return p, h

    def _place(self, p: np.ndarray) -> None:
        self._set_nodes(self._placed_rest(p))
        q, _ = _rigid_fit_2d(self._rest[:2, self._grasp], p)
        q3 = np.eye(3)
        q3[:2, :2] = q
        self._r = np.repeat(q3.reshape(9, 1), self.mesh.n_nodes, axis=1)
        self._r2 = None
        self._last_grasp = p.copy()
        self._placed = True

    # ------------------------------------------------------------------ iterations
    def update(self, grasp_xy, dt: float) -> np.ndarray:
        """Solve the sheet shape for handles at ``(grasp_xy, z_g)``.

        Parameters
        ----------
        grasp_xy : array_like (2, N)
            Robot (grasp) positions [m], in robot order.
        dt : float
            Control step [s], > 0 (quasi-static model: only accumulated in :attr:`time`).

        Returns
        -------
        ndarray (3, M)
            Node positions [m].
        """
        p, dt = self._check_update(grasp_xy, dt)
        if not self._placed:
            self._place(p)
        xf, r = self._xf, self._r
        planar = self._planar
        if self.warm_start == "rigid":
            q, t = _rigid_fit_2d(self._last_grasp, p)
            xf[:2] = q @ xf[:2] + t[:, None]
            if not planar:  # the closed form needs no initial rotations
                q3 = np.eye(3)
                q3[:2, :2] = q
                r = (q3 @ r.reshape(3, 3, -1).transpose(2, 0, 1)).transpose(1, 2, 0).reshape(9, -1)
        xg = self._xg
        xg[:2] = p
        xg[2] = self._zg
        change = 0.0
        k = 0
        if xf.shape[1]:
            a_h = self._cov_g @ xg.ravel()  # the handles' constant part of A, once per update
            neg_rhs_h = -((self._l_fh @ xg.T).T + self._load).ravel()  # −L_fh x_h − sag A_f e_z
            for k in range(1, self.iterations + 1):  # noqa: B007 (k is reported after the loop)
                a = self._cov_f.add_to(xf.ravel(), a_h.copy())
                if planar:
                    a2 = a.reshape(2, 3, -1)
                    r2, bad = _planar_rotations(a2)
                    if bad.any():
                        self._svd_planar(a2, bad, r2)
                    r_vec = r2.ravel()
                else:
                    a9 = a.reshape(9, -1)
                    if self.rotation == "newton":
                        r, not_pd, _ = _newton_rotations(a9, r, self.rotation_steps, 1e-12)
                        if np.any(not_pd):
                            r = self._svd9(a9, not_pd, r)
                    else:
                        r = self._svd9(a9, np.ones(a9.shape[1], bool), r)
                    r_vec = r.ravel()
                # ½ Σ w (R_k + R_l) ē − L_fh x_h − sag A_f e_z on the free rows
                b = self._rhs_map.add_to(r_vec, neg_rhs_h.copy()).reshape(3, -1)
                xn = self._solve(b)
                xf -= xn
                change = float(np.abs(xf, out=xf).max())
                xf = xn
                if change <= self.tol:
                    break
            if planar:
                self._r2 = r2
        # one reduction: a NaN or inf anywhere (or an overflow) makes the sum non-finite
        if not math.isfinite(float(xf.sum())):
            raise DivergenceError(f"ArapSheet produced non-finite nodes at t={self.time:.4g} s")
        self._xf = xf
        self._r = r
        self._last_grasp = p.copy()  # p may be the caller's array
        self.iterations_used = k
        self.last_change = change
        self.time += dt
        out = np.empty((3, self.mesh.n_nodes))
        out[:, self._fo] = xf
        out[:, self._grasp] = xg
        return out
