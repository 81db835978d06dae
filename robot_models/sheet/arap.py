"""3D as-rigid-as-possible (ARAP) virtual sheet (the paper's Figs. 2–3; method-notes §C.2).

The grasp nodes are the ARAP handles, held at ``(p_i, z_g)``. Each :meth:`ArapSheet.update` runs
local/global iterations (Sorkine & Alexa 2007) warm-started from the previous frame:

- local step: per-node rotation ``R_k = argmax_{R ∈ SO(3)} tr(R S_k)`` with
  ``S_k = Σ_l w_kl (x̄_k − x̄_l)(x_k − x_l)ᵀ``, batched over nodes. ``rotation="polar"``, the
  default: the rest sheet is flat (``x̄`` at z = const), so ``S_k`` has a zero third row and the
  rotation has a closed form, the polar factor of the 3 × 2 matrix of the first two columns of
  ``S_kᵀ`` completed by their cross product (:func:`_planar_rotations`), with an SVD fallback for
  nearly rank-1 covariances; ``rotation="svd"``: numpy's batched SVD with the reflection fix;
  ``rotation="newton"``: Newton steps on SO(3) warm-started from the previous rotations. See
  :func:`best_rotations`.
- global step: ``L_ff x_f = b_f − L_fh x_h − sag · A_f e_z`` with
  ``b_k = Σ_l (w_kl / 2)(R_k + R_l)(x̄_k − x̄_l)``, ``L`` the weighted graph Laplacian, factorized
  once and reused for all three coordinates and all frames: a banded Cholesky factor (LAPACK
  ``dpbtrf``) in reverse Cuthill–McKee order, or scipy ``splu`` when the band would be wide
  (see :meth:`ArapSheet._factorize`); on grids of at least ``ArapSheet._GRID_MIN_NODES`` nodes
  with a separable Laplacian (the cotangent weights of :func:`rectangle_mesh`), a spectral
  solve with a capacitance system for the handles (:class:`_GridSolver`).

The sag term is method-notes §C.2 option (a), gravity-augmented ARAP: the objective
``E(x, R) + 4 · sag · Σ_k A_k z_k`` adds a uniform load per unit area (``A_k`` the lumped node
areas, so ``sag`` [1/m] means the same on any mesh resolution), which turns the global step into
the one above. Pure ARAP keeps coplanar handles flat; with the sag term the sheet droops between
robots that come closer than its rest size. How deep is set mostly by geometry (the excess length
has to go somewhere): e.g. the 0.6 × 0.75 m sheet with N = 6 and the grasp points at 80 % of their
rest distances droops by ~0.1 m on average for any sag in [1e-4, 1e-2]. At rest the sheet sags
only as far as the small bending resistance of the discrete ARAP energy lets it, linearly in
``sag`` (~3 mm at most at the default 1e-3 on a 13 × 16 grid).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.linalg import eigh, lapack

try:  # the kernel behind ``csr_matrix @ vector``, without its ~10 µs of Python dispatch
    from scipy.sparse._sparsetools import csr_matvec as _csr_matvec
except ImportError:  # pragma: no cover - a scipy without it: the public product is used
    _csr_matvec = None

from formation.errors import DivergenceError
from formation.validation import as_array, check_choice, check_int, check_scalar

from . import _kernels
from ._base import _band_cholesky, _DenseProduct, _incidence, _rigid_fit_2d, _SheetBase
from .mesh import SheetMesh

__all__ = ["ArapSheet", "arap_weights", "best_rotations"]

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
#: The Gram-determinant form of the closed form only where ``det G > _GRAM_RCOND (tr G)²``
#: (≈ σ₂/σ₁ > 1e-2; its error grows like eps (σ₁/σ₂)², ≤ 1e-11 there); the cross-product form
#: (``_planar_rotations_cross``) and then the SVD do the rest.
_GRAM_RCOND = 1e-4
_GRAM_SQRT_RCOND = math.sqrt(_GRAM_RCOND)  # the same test as s > √_GRAM_RCOND tr G
#: Components (i, j) of A_k = S_kᵀ carried by the local step: all nine, row-major (component
#: 3 i + j), or, for a flat rest sheet, the first two columns, column-major (component 3 j + i).
_COMPONENTS_9 = np.array([(i, j) for i in range(3) for j in range(3)])
_COMPONENTS_PLANAR = np.array([(i, j) for j in range(2) for i in range(3)])
_WARM = ("rigid", "previous")


def arap_weights(mesh: SheetMesh, kind: str = "cotangent") -> np.ndarray:
    """ARAP edge weights ``w_kl`` (E,) for ``mesh.edges`` (method-notes §C.2).

    ``"cotangent"``: ``½(cot α_kl + cot β_kl)`` from the angles opposite each edge (one angle on
    the boundary); negative values (obtuse boundary triangles) are clipped to 0 so that ``L``
    stays positive semi-definite. ``"uniform"``: all 1.
    """
    check_choice("weights", kind, _WEIGHTS)
    e = len(mesh.edges)
    if kind == "uniform":
        return np.ones(e)
    p = mesh.nodes
    tri = mesh.triangles
    w = np.zeros(e)
    key = mesh.edges[:, 0] * mesh.n_nodes + mesh.edges[:, 1]
    order = np.argsort(key)
    for a, b, c in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        u = p[:, tri[:, b]] - p[:, tri[:, a]]
        v = p[:, tri[:, c]] - p[:, tri[:, a]]
        cot = np.sum(u * v, axis=0) / np.linalg.norm(np.cross(u.T, v.T), axis=1)
        lo = np.minimum(tri[:, b], tri[:, c])
        hi = np.maximum(tri[:, b], tri[:, c])
        pos = order[np.searchsorted(key[order], lo * mesh.n_nodes + hi)]
        np.add.at(w, pos, 0.5 * cot)
    w[np.abs(w) < 1e-12 * np.max(np.abs(w))] = 0.0
    return np.maximum(w, 0.0)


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
    ``σ₁ + σ₂`` of ``tr(Rᵀ A)`` over SO(3): it is the maximizer, unique when ``σ₂ > 0``.

    ``s² = det G = g₀₀ g₁₁ − g₀₁²`` is computed from the Gram entries, whose rounding error is
    ~eps (σ₁/σ₂)² relative. That is below 1e-11 where ``det G > _GRAM_RCOND · (tr G)²``
    (≈ σ₂/σ₁ > 1e-2), which holds for all cells of a sheet that is not folded. The other cells
    are redone by :func:`_planar_rotations_cross`, which computes ``s = |a₀ × a₁|`` (Lagrange's
    identity; relative error ~eps σ₁/σ₂) at the cost of a few more numpy calls. About 20 numpy
    calls on ``(K,)``–``(2, 3, K)`` arrays for the common case, no Python loop.

    Returns ``r (2, 3, K)`` (``r[j]`` = column j of ``R_k``) and a mask (K,) of the entries with
    ``s ≤ _PLANAR_RCOND · tr G`` (nearly rank 1, or not finite), which the caller must solve
    otherwise (SVD).
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # s = 0: flagged
        r, bad = _planar_core(a)
    return r, np.zeros(a.shape[2], bool) if bad is None else bad


def _planar_core(a: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`_planar_rotations` without its ``np.errstate`` (the caller sets one: cells with
    ``s = 0`` divide by zero, and they are flagged); the mask is None when no cell is flagged."""
    k = a.shape[2]
    gram = np.empty((3, 3, k))  # a₀², a₁², a₀ ⊙ a₁ (component-wise), summed below
    np.multiply(a, a, out=gram[:2])
    np.multiply(a[0], a[1], out=gram[2])
    g = _add(gram, axis=1)  # (3, K): g00, g11, g01
    s = g[0] * g[1]
    g01 = g[2]
    s -= g01 * g01  # det G
    np.sqrt(s, out=s)
    tr = g[0] + g[1]
    d = s + s
    d += tr
    np.sqrt(d, out=d)
    d *= s
    np.divide(1.0, d, out=d)  # 1 / (s t)
    coef = g[1::-1] + s  # (g11 + s, g00 + s)
    coef *= d
    g01 *= d
    r = a * coef[:, None, :]
    r -= a[::-1] * g01
    # min s > c max tr bounds every cell's s/tr at once (two reductions instead of a mask);
    # false for a NaN, and for sheets whose cells differ a lot in size: then the mask decides
    if float(s.min()) > _GRAM_SQRT_RCOND * float(tr.max()):
        return r, None
    weak = ~(s > _GRAM_SQRT_RCOND * tr)
    if weak.any():  # nearly rank 1, or not finite: s from the cross product
        r_w, bad_w = _planar_rotations_cross(a[:, :, weak])
        r[:, :, weak] = r_w
        weak[weak] = bad_w
        if weak.any():
            return r, weak
    return r, None


def _planar_rotations_cross(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_planar_rotations` with ``s = |a₀ × a₁|``, for the ill-conditioned cells.

    Same input and output. Its error is ~eps σ₁/σ₂ (2e-13 at σ₁/σ₂ = 1e3, 2.3e-10 at 1e5,
    measured against the SVD); the mask flags ``s ≤ _PLANAR_RCOND · tr G`` (σ₂/σ₁ ≲ 1e-6, or
    not finite), which the caller solves by SVD.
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


def best_rotations(
    s: np.ndarray,
    r0: np.ndarray | None = None,
    *,
    method: str = "svd",
    max_iter: int = 50,
    tol: float = 1e-12,
) -> np.ndarray:
    """ARAP local step: ``R_k = argmax_{R ∈ SO(3)} tr(R S_k)`` for a batch ``s (K, 3, 3)``.

    ``method="svd"``: ``S_k = U Σ Vᵀ``, ``R_k = V Uᵀ``, and if ``det R_k < 0`` the column of
    ``U`` of the smallest singular value is negated (method-notes §C.2). ``method="polar"``: the
    closed form of :func:`_planar_rotations` for the entries whose third row ``S_k[2]`` is zero
    (the covariances of a flat rest sheet) and whose rank is clearly 2; the SVD for the others
    (general or nearly rank-1 ``S_k``). ``method="newton"``:
    Newton iterations on SO(3) (see :func:`_newton_rotations`) from ``r0 (K, 3, 3)`` (identity if
    None) until the step is below ``tol`` [rad] or after ``max_iter`` steps; warm-started from
    the previous frame it needs 1–3 steps and reaches the same rotation as the SVD.

    Returns
    -------
    ndarray (K, 3, 3)
        Proper rotations.
    """
    check_choice("method", method, _ROTATIONS)
    s = as_array("s", s, (None, 3, 3))
    if method == "svd":
        return _svd_rotations(s)
    if method == "polar":
        a2 = np.ascontiguousarray(np.transpose(s[:, :2, :], (1, 2, 0)))  # a[j, i, k] = S_k[j, i]
        r2, bad = _planar_rotations(a2)
        r = _complete(r2)
        bad |= np.any(s[:, 2, :] != 0.0, axis=1)
        if np.any(bad):
            r[bad] = _svd_rotations(s[bad])
        return r
    k = len(s)
    r = np.tile(np.eye(3), (k, 1, 1)) if r0 is None else as_array("r0", r0, (k, 3, 3)).copy()
    a9 = np.ascontiguousarray(np.swapaxes(s, 1, 2).reshape(k, 9).T)
    r9, not_pd, step = _newton_rotations(a9, np.ascontiguousarray(r.reshape(k, 9).T), max_iter, tol)
    r = np.ascontiguousarray(r9.T).reshape(k, 3, 3)
    bad = not_pd | (step > tol)
    if np.any(bad):  # not certified by the Newton test: exact SVD for those entries
        r[bad] = _svd_rotations(s[bad])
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


class _GridSolver:
    """The global step on a separable grid: ``L x = b + E μ`` with ``x_h`` fixed, spectrally.

    On a rectangle grid (node ``k = iy nx + ix``) whose only weighted edges are the grid's
    horizontal and vertical ones, with weights ``α_ix β_iy`` (horizontal edge ix–ix+1 of row
    iy) and ``γ_iy δ_ix`` (vertical edge iy–iy+1 of column ix), the full Laplacian is
    ``L = diag(β) ⊗ P_α + P_γ ⊗ diag(δ)`` (``P_c`` the path Laplacian with edge weights c).
    This is the cotangent Laplacian of :func:`rectangle_mesh` (its cell diagonals get weight 0,
    ``α = h_y/h_x``, ``γ = h_x/h_y``, ``β, δ = (½, 1, …, 1, ½)``). With the generalized
    eigenpairs ``P_α V_x = diag(δ) V_x Λ_x`` and ``P_γ V_y = diag(β) V_y Λ_y`` (``Vᵀ D V = I``),
    ``V = V_y ⊗ V_x`` satisfies ``L V = W V Λ`` with ``W = diag(β) ⊗ diag(δ)`` and
    ``Λ = Λ_y ⊕ Λ_x``, and ``G = V Λ⁺ Vᵀ`` solves ``L x = r`` for every ``r ⊥ 1`` (the one null
    vector of a connected graph's Laplacian is the constant). ``G r`` is four small matrix
    products on ``(3, ny, nx)`` (a fast Poisson solver with dense 1-D transforms).

    The handles are imposed by a capacitance (Schur complement) system of size N + 1: with
    ``x = G (b + E μ) + c 1`` (E the handle columns of the identity, μ the reactions),
    ``x_h = E_hᵀ x`` and the solvability condition ``1ᵀ (b + E μ) = 0`` give
    ``[G_hh 1; 1ᵀ 0] [μ; c] = [x_h − (G b)_h; −1ᵀ b]``. Its matrix is constant and inverted
    once. The free part of ``x`` then solves ``L_ff x_f = b_f − L_fh x_h`` exactly: the
    handles' rows of ``b`` do not matter (μ absorbs them).

    The result equals the banded Cholesky solve to rounding (~1e-14 relative on 20 × 20 and
    40 × 40, tested). It does about twice the flops of the band solve but in BLAS-3 products,
    which run several times faster than ``dpbtrs``'s band triangular solves here: measured
    2.3× faster at 40 × 40, no faster at 20 × 20 (call overhead), hence
    :attr:`ArapSheet._GRID_MIN_NODES`.
    """

    def __init__(self, vx, vy, inv_lam, grasp, kinv_t, ge_t) -> None:
        self._vx, self._vxt = vx, np.ascontiguousarray(vx.T)
        self._vy, self._vyt = vy, np.ascontiguousarray(vy.T)
        self._inv = inv_lam  # (ny, nx): 1/λ, 0 for the constant mode
        self._g = grasp
        self._n = len(grasp)
        self._kinv_t = kinv_t  # (N + 1, N + 1): inverse of the capacitance matrix, transposed
        self._ge_t = ge_t  # (N, M): G E, transposed

    @classmethod
    def build(cls, mesh: SheetMesh, w: np.ndarray, lap: sp.spmatrix, grasp: np.ndarray):
        """The solver for ``mesh`` with edge weights ``w``, or None if ``L`` is not separable."""
        if mesh.grid_shape is None or len(grasp) == 0:
            return None
        ny, nx = mesh.grid_shape
        if nx < 2 or ny < 2 or mesh.n_nodes != nx * ny:
            return None
        e = np.sort(mesh.edges, axis=1)
        iy, ix, jy, jx = e[:, 0] // nx, e[:, 0] % nx, e[:, 1] // nx, e[:, 1] % nx
        hor = (iy == jy) & (jx == ix + 1)
        ver = (ix == jx) & (jy == iy + 1)
        if np.any(w[~(hor | ver)] != 0.0):
            return None
        wh = np.zeros((ny, nx - 1))
        wv = np.zeros((ny - 1, nx))
        wh[iy[hor], ix[hor]] = w[hor]
        wv[iy[ver], ix[ver]] = w[ver]
        if not (np.all(wh > 0.0) and np.all(wv > 0.0)):
            return None
        beta, alpha = wh[:, 0] / wh[0, 0], wh[0]
        delta, gamma = wv[0] / wv[0, 0], wv[:, 0]

        def path(c: np.ndarray) -> np.ndarray:
            k = np.arange(len(c))
            out = np.zeros((len(c) + 1,) * 2)
            np.add.at(out, (k, k), c)
            np.add.at(out, (k + 1, k + 1), c)
            out[k, k + 1] = out[k + 1, k] = -c
            return out

        p_a, p_g = path(alpha), path(gamma)
        sep = sp.kron(sp.diags(beta), p_a) + sp.kron(p_g, sp.diags(delta))
        if abs(sep - lap).max() > 1e-12 * abs(lap).max():  # not the separable form
            return None
        lx, vx = eigh(p_a, np.diag(delta))
        ly, vy = eigh(p_g, np.diag(beta))
        lam = ly[:, None] + lx[None, :]
        if not lam[0, 0] <= 1e-9 * lam.max() < np.min(lam.ravel()[1:]):
            return None  # pragma: no cover - a connected grid has exactly one zero mode
        inv = np.zeros_like(lam)
        inv.ravel()[1:] = 1.0 / lam.ravel()[1:]
        n = len(grasp)
        solver = cls(vx, vy, inv, grasp, None, None)
        unit = np.zeros((n, mesh.n_nodes))
        unit[np.arange(n), grasp] = 1.0
        ge_t = solver._apply(unit)  # (N, M): rows G e_h (G is symmetric)
        cap = np.zeros((n + 1, n + 1))
        cap[:n, :n] = ge_t[:, grasp]
        cap[:n, n] = cap[n, :n] = 1.0
        if np.linalg.cond(cap) > 1e12:
            return None  # pragma: no cover - distinct handles give a regular system
        kinv_t = np.linalg.inv(cap).T
        kinv_t[n] *= -1.0  # solve() passes +1ᵀb for the condition's −1ᵀb
        solver._kinv_t = np.ascontiguousarray(kinv_t)
        solver._ge_t = ge_t
        return solver

    def _apply(self, b: np.ndarray) -> np.ndarray:
        """``G b`` for ``b (K, M)``; returns a new ``(K, M)`` array."""
        k = b.shape[0]
        ny, nx = self._inv.shape
        z = np.matmul(self._vyt, b.reshape(k, ny, nx) @ self._vx)  # Vᵀ b
        z *= self._inv
        return np.matmul(self._vy, z @ self._vxt).reshape(k, ny * nx)

    def solve(self, b: np.ndarray, xg: np.ndarray) -> np.ndarray:
        """``x (3, M)`` with ``(L x)_f = b_f`` and ``x_h = xg (3, N)``, for ``b (3, M)``."""
        n = self._n
        y = self._apply(b)
        # [x_h − (G b)_h, 1ᵀ b]; the sign of 1ᵀ b is folded into the last row of _kinv_t
        # (numpy 2.4.6 gets an in-place np.negative wrong on a view with a 64-byte stride,
        # e.g. rhs[:, 7] with N = 7, so no in-place work on strided views here)
        rhs = np.concatenate((xg - y[:, self._g], b.sum(axis=1)[:, None]), axis=1)
        mc = rhs @ self._kinv_t  # [μ; c] for each coordinate, (3, N + 1)
        y += mc[:, :n] @ self._ge_t
        y += mc[:, n:]
        return y


class ArapSheet(_SheetBase):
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
    kernels : {"auto", "numba", "numpy"}, default "auto"
        The closed-form local step compiled by numba (:mod:`robot_models.sheet._kernels`;
        the same rotations as the numpy code, bit for bit) or numpy. ``"auto"``: numba when the
        process has already imported it (the safety filter's kernels do), so the sheet never
        pays numba's import itself; ``"numba"`` imports it (an error if it is not installed).

    Notes
    -----
    ARAP is quasi-static: ``dt`` is validated and accumulated in :attr:`time` but does not
    change the result. The first update places the rest sheet by the best-fit rigid motion.
    """

    #: The banded Cholesky is used when its band storage is at most this many times the
    #: non-zeros of the sparse LU factors (see :meth:`_factorize`).
    _BAND_FILL = 4.0
    #: Meshes with at least this many nodes use the spectral grid solver when their Laplacian
    #: is separable (:class:`_GridSolver`). Per update it is 1.0× the band solve's time at
    #: 20 × 20, 1.26× faster at 25 × 25 and 1.76× at 30 × 30 (measured, loaded machine).
    _GRID_MIN_NODES = 500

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
        kernels: str = "auto",
    ) -> None:
        self._init_grasp(mesh, n_robots, grasp, grasp_height)
        self.kernels = check_choice("kernels", kernels, _kernels.KERNEL_CHOICES)
        _kernels.resolve("numpy" if self.kernels == "auto" else self.kernels)  # the error now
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
        # The nodes of the state (3, F): the free nodes in the order of the factorization
        # (reverse Cuthill–McKee for the band), or all nodes in mesh order for the grid solver
        self._grid = None
        if mesh.n_nodes >= self._GRID_MIN_NODES:
            self._grid = _GridSolver.build(mesh, self._w, lap, g)
        if self._grid is None:
            self._fo = self._factorize(lap)
        else:
            self._fo = np.arange(m)
            self._band = self._lu = None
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
        self._cov_g = _DenseProduct(cov[:, cols_g])  # (C M, 3 N): x_h (3, N) ↦ A
        self._rhs_map = _SparseMap(self._rhs_map_for(comps))  # (3 F, C M): R ↦ b_f (3, F)
        self._cov9.eliminate_zeros()
        self._l_fh = _DenseProduct(lap[f][:, g])  # (F, N)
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

    def energy(self, nodes=None) -> float:
        """Objective ``min_R E(x, R) + 4 sag Σ_k A_k z_k`` (the value the iterations decrease).

        ``E = Σ_k Σ_{l∈N(k)} w_kl ‖(x_k − x_l) − R_k (x̄_k − x̄_l)‖²`` [m²] with the optimal
        rotations (exact SVD); ``nodes (3, M)`` default the current ones. The factor 4 makes the
        gradient of this objective ``4 (L x − b + sag A e_z)``, i.e. zero at the global step.
        """
        x = self._x if nodes is None else as_array("nodes", nodes, (3, self.mesh.n_nodes)).T
        r = best_rotations(self._covariances(x), method="svd")
        e = x[self._ei] - x[self._ej]
        ri = np.einsum("kab,kb->ka", r[self._ei], self._ebar)
        rj = np.einsum("kab,kb->ka", r[self._ej], self._ebar)
        elastic = float(np.sum(self._w * (np.sum((e - ri) ** 2, 1) + np.sum((e - rj) ** 2, 1))))
        areas = self.mesh.node_areas()
        return elastic + 4.0 * self.sag * float(np.sum(areas * x[:, 2]))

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
        self._band = None
        self._lu = None
        if l_ff.shape[0] == 0:
            return free
        try:
            order, band, lu = _band_cholesky(l_ff, self._BAND_FILL, natural_order=False)
        except RuntimeError as exc:  # singular: a free part of the mesh not tied to a handle
            raise DivergenceError(
                f"ArapSheet: the global system is singular ({exc}); every part of the mesh must "
                "be connected to a grasp node by edges of non-zero weight"
            ) from None
        if band is None:  # the band is too wide (or not positive definite): sparse LU
            self._lu = lu
            return free
        self._band = band
        return free[order]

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

    def _covariances(self, x: np.ndarray) -> np.ndarray:
        """``S_k = Σ_l w_kl (x̄_k − x̄_l)(x_k − x_l)ᵀ`` for ``x (M, 3)``, shape (M, 3, 3)."""
        a9 = (self._cov9 @ x.T.ravel()).reshape(9, -1)  # A_k = S_kᵀ, row-major components
        return np.swapaxes(a9.T.reshape(-1, 3, 3), 1, 2)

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
            grid = self._grid
            if grid is None:
                a_h = (self._cov_g @ xg.reshape(-1, 1)).ravel()  # the handles' part of A
                neg_rhs_h = -((self._l_fh @ xg.T).T + self._load).ravel()  # −L_fh x_h − sag A e_z
            else:  # the state holds the handles too; the grid solver imposes them
                xf[:, self._grasp] = xg
                a_h = np.zeros(self._cov_f.shape[0])
                neg_rhs_h = -self._load.ravel()
            band, dpbtrs = self._band, lapack.dpbtrs
            kern = _kernels.resolve(self.kernels) if planar else None
            # _planar_core's flagged cells (s = 0) divide by zero; one errstate per update
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                for k in range(1, self.iterations + 1):  # noqa: B007 (k is reported after the loop)
                    a = self._cov_f.add_to(xf.ravel(), a_h.copy())
                    if planar:
                        a2 = a.reshape(2, 3, -1)
                        r2 = None
                        if kern is not None:  # compiled; a weak cell: the numpy path below
                            r2 = np.empty_like(a2)
                            if not kern.planar_core(a2, r2, _GRAM_SQRT_RCOND):
                                r2 = None
                        if r2 is None:
                            r2, bad = _planar_core(a2)
                            if bad is not None:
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
                    if band is not None:  # _solve, inlined: dpbtrs in place on b (3, F)
                        xn = dpbtrs(band, b.T, lower=0, overwrite_b=1)[0].T
                    elif grid is not None:
                        xn = grid.solve(b, xg)
                    else:
                        xn = self._solve(b)
                    if kern is not None:
                        change = kern.max_abs_diff(xf, xn)
                    else:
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
