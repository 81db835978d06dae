"""The previous ARAP implementation, kept only as the benchmark's baseline (not library code).

This is ``robot_models.sheet.arap.ArapSheet`` as it was before the planar closed-form local step
and the banded Cholesky global step: one warm-started Newton step on SO(3) per iteration over
``(3, 3, M)`` component arrays (``_newton_rotations``, ~50 small numpy calls), SVD for the
entries it cannot certify, and a scipy ``splu`` solve of the global step. ``bench_sheet`` times
it beside the current default on the same robot path, so that one ``harness bench`` run shows
both. The code is unchanged apart from the class name, this docstring and the
``energy`` method left out (it is not timed).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from formation.errors import DivergenceError
from formation.validation import check_choice, check_int, check_scalar
from robot_models.sheet._base import _incidence, _rigid_fit_2d, _SheetBase
from robot_models.sheet.arap import arap_weights
from robot_models.sheet.mesh import SheetMesh

__all__ = ["BaselineArapSheet"]

_WEIGHTS = ("cotangent", "uniform")
_EYE3 = np.eye(3)[:, :, None]
_LEVI_CIVITA = np.zeros((3, 3, 3))
_LEVI_CIVITA[0, 1, 2] = _LEVI_CIVITA[1, 2, 0] = _LEVI_CIVITA[2, 0, 1] = 1.0
_LEVI_CIVITA[0, 2, 1] = _LEVI_CIVITA[2, 1, 0] = _LEVI_CIVITA[1, 0, 2] = -1.0
_MINUS_LEVI_CIVITA = -_LEVI_CIVITA  # [u]x_ij = −ε_ijk u_k
_ROTATIONS = ("newton", "svd")
_WARM = ("rigid", "previous")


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
    rotation : {"newton", "svd"}, default "newton"
        Local-step rotation solver, see :func:`best_rotations`.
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
        rotation: str = "newton",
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
        f, g = self._free, self._grasp
        self._cov_map, self._rhs_map = self._linear_maps(f)
        l_ff = lap[f][:, f].tocsc()
        try:
            self._lu = splu(l_ff)
        except RuntimeError as exc:  # singular: a free part of the mesh not tied to a handle
            raise DivergenceError(
                f"ArapSheet: the global system is singular ({exc}); every part of the mesh must "
                "be connected to a grasp node by edges of non-zero weight"
            ) from None
        self._l_fh = lap[f][:, g].tocsr()
        self._load = np.zeros((len(f), 3))
        self._load[:, 2] = self.sag * mesh.node_areas()[f]
        self._x = rest.copy()
        self._r = np.repeat(self._eye9, m, axis=1)  # (9, M) row-major components of R_k
        self.time = 0.0
        self.iterations_used = 0
        self.last_change = 0.0

    # ------------------------------------------------------------------ public state
    @property
    def rotations(self) -> np.ndarray:
        """Current per-node rotations ``(M, 3, 3)`` of the last local step (a copy)."""
        return np.ascontiguousarray(self._r.T).reshape(-1, 3, 3)

    def reset(self, grasp_xy=None) -> np.ndarray:
        """Back to the undeformed rest sheet; placed rigidly at ``grasp_xy (2, N)`` if given."""
        self._x = self._rest.T.copy()
        self._r = np.repeat(self._eye9, self.mesh.n_nodes, axis=1)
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

    # ------------------------------------------------------------------ iterations
    def _linear_maps(self, free: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Constant sparse maps of the local and global steps.

        ``C (9M, 3M)``: ``vec(x (M, 3)) ↦ A (9, M)``, ``A_k = S_kᵀ = Σ_l w_kl (x_k − x_l) ēᵀ``;
        ``D (3F, 9M)``: ``vec(R (9, M)) ↦ b_f (F, 3)``, ``b_k = Σ_l ½ w_kl (R_k + R_l) ē``, with
        ``ē = x̄_k − x̄_l``. Both are linear, so each iteration needs one sparse product each.
        """
        m = self.mesh.n_nodes
        ea, eb, w, ebar = self._ei, self._ej, self._w, self._ebar
        ii, jj = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
        ii, jj = ii.ravel(), jj.ravel()  # component c = 3 i + j
        comp = 3 * ii + jj
        val = w[:, None] * ebar[:, jj]  # (E, 9): w ē_j for component (i, j)
        rows, cols, vals = [], [], []
        for k in (ea, eb):  # both end nodes get the same (x_a − x_b) ēᵀ term
            r = comp[None, :] * m + k[:, None]
            rows += [r, r]
            cols += [3 * ea[:, None] + ii[None, :], 3 * eb[:, None] + ii[None, :]]
            vals += [val, -val]
        cov = sp.csr_matrix(
            (
                np.concatenate(vals).ravel(),
                (np.concatenate(rows).ravel(), np.concatenate(cols).ravel()),
            ),
            shape=(9 * m, 3 * m),
        )
        pos = -np.ones(m, dtype=np.intp)
        pos[free] = np.arange(len(free))
        rows, cols, vals = [], [], []
        for k, sign in ((ea, 0.5), (eb, -0.5)):
            keep = pos[k] >= 0
            r = 3 * pos[k][keep][:, None] + ii[None, :]
            half = sign * val[keep]
            for end in (ea, eb):
                rows.append(r)
                cols.append(comp[None, :] * m + end[keep][:, None])
                vals.append(half)
        rhs = sp.csr_matrix(
            (
                np.concatenate(vals).ravel(),
                (np.concatenate(rows).ravel(), np.concatenate(cols).ravel()),
            ),
            shape=(3 * len(free), 9 * m),
        )
        return cov, rhs

    def _cov_t9(self, x: np.ndarray) -> np.ndarray:
        """``A_k = S_kᵀ = Σ_l w_kl (x_k − x_l)(x̄_k − x̄_l)ᵀ`` as row-major components (9, M)."""
        return (self._cov_map @ x.ravel()).reshape(9, -1)

    def _covariances(self, x: np.ndarray) -> np.ndarray:
        """``S_k = Σ_l w_kl (x̄_k − x̄_l)(x_k − x_l)ᵀ``, shape (M, 3, 3)."""
        return np.swapaxes(self._cov_t9(x).T.reshape(-1, 3, 3), 1, 2)

    @staticmethod
    def _svd9(a9: np.ndarray, mask: np.ndarray, r9: np.ndarray) -> np.ndarray:
        """Replace the rotations ``r9 (9, M)`` at ``mask`` by the SVD solution for ``A = Sᵀ``."""
        a = a9[:, mask].T.reshape(-1, 3, 3)  # A_k
        r = _svd_rotations(np.swapaxes(a, 1, 2))
        out = r9.copy()
        out[:, mask] = r.reshape(-1, 9).T
        return out

    def _place(self, p: np.ndarray) -> None:
        self._x = self._placed_rest(p).T.copy()
        q, _ = _rigid_fit_2d(self._rest[:2, self._grasp], p)
        q3 = np.eye(3)
        q3[:2, :2] = q
        self._r = np.repeat(q3.reshape(9, 1), self.mesh.n_nodes, axis=1)
        self._last_grasp = p.copy()
        self._placed = True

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
        x, r = self._x, self._r
        f, g = self._free, self._grasp
        if self.warm_start == "rigid":
            q, t = _rigid_fit_2d(self._last_grasp, p)
            x[:, :2] = x[:, :2] @ q.T + t
            q3 = np.eye(3)
            q3[:2, :2] = q
            r = (q3 @ r.reshape(3, 3, -1).transpose(2, 0, 1)).transpose(1, 2, 0).reshape(9, -1)
        x[g, :2] = p.T
        x[g, 2] = self._zg
        rhs_h = self._l_fh @ x[g]  # (F, 3)
        change = np.inf
        k = 0
        for k in range(1, self.iterations + 1):  # noqa: B007 (k is reported after the loop)
            a = self._cov_t9(x)
            if self.rotation == "svd":
                r = self._svd9(a, np.ones(a.shape[1], bool), r)
            else:
                r, not_pd, _ = _newton_rotations(a, r, self.rotation_steps, 1e-12)
                if np.any(not_pd):
                    r = self._svd9(a, not_pd, r)
            b_f = (self._rhs_map @ r.ravel()).reshape(-1, 3)  # ½ Σ w (R_k + R_l) ē, free rows
            xf = self._lu.solve(b_f - rhs_h - self._load)
            change = float(np.max(np.abs(xf - x[f]))) if len(f) else 0.0
            x[f] = xf
            if change <= self.tol:
                break
        if not np.all(np.isfinite(x)):
            raise DivergenceError(f"ArapSheet produced non-finite nodes at t={self.time:.4g} s")
        self._r = r
        self._last_grasp = p.copy()
        self.iterations_used = k
        self.last_change = change
        self.time += dt
        return x.T.copy()
