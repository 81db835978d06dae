"""3D mass–spring–damper sheet (the paper's Fig. 1 simulations; method-notes §C.1).

Nodes of mass ``m`` (0.025 kg, as in the paper) are joined by structural, shear and bend springs,
each with a damper along it (0.5 N·s/m, as in the paper). The grasped nodes follow the robots at
a fixed grasp height; the robots are not pushed back (the paper's assumption), but the force the
sheet exerts on each grasp point is reported in :attr:`MassSpringSheet.grasp_forces`.

Integration (default ``integrator="implicit"``): one linearly-implicit Euler step per control
step with a *constant* system matrix ``A = m I + h (c L₁ + c₀ I) + h² L_k`` on the free nodes,
where ``L_k`` is the stiffness-weighted and ``L₁`` the unit spring graph Laplacian (the isotropic
upper bound of the spring Jacobians). ``A`` is factorized once per step size (a banded Cholesky,
or scipy ``splu`` when the band would be wide; see ``MassSpringSheet._factor``) and reused, so a
step costs one force evaluation and one triangular solve with three right-hand sides. Steady
states are exact (the step is a fixed point exactly where the forces vanish) and the scheme is
dissipative; ``integrator="symplectic"`` (semi-implicit Euler with substeps chosen
from a Gershgorin bound of the stability limit) is available as a cross-check.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
from scipy.linalg import lapack

from formation.errors import DivergenceError, HarnessWarning
from formation.validation import check_choice, check_int, check_scalar

from ._base import _band_cholesky, _DenseProduct, _incidence, _SheetBase
from .mesh import SheetMesh

__all__ = ["MAX_STIFFNESS", "SPRING_TYPES", "MassSpringSheet", "sheet_springs"]

#: Largest spring stiffness [N/m] accepted (the stability tests run at this value, dt = 0.033 s).
MAX_STIFFNESS = 1.0e4
#: Spring families, in the order of the ``kind`` codes returned by :func:`sheet_springs`.
SPRING_TYPES = ("structural", "shear", "bend")
_INTEGRATORS = ("implicit", "symplectic")
_DIVERGED_M = 1.0e3  # a node farther than this from the origin [m] means the step blew up
_ZERO_LENGTH = 1.0e-9  # a spring shorter than this fraction of ℓ₀ has no direction


def sheet_springs(mesh: SheetMesh) -> tuple[np.ndarray, np.ndarray]:
    """Spring node pairs and their family of a sheet mesh.

    For a grid (:func:`rectangle_mesh`): structural springs join 4-neighbours, shear springs both
    cell diagonals and bend springs nodes two steps apart along x or y (method-notes §C.1). For
    other meshes: structural springs are the triangle edges and bend springs join the two
    opposite vertices of every pair of triangles sharing an edge; there are no shear springs (the
    triangles already resist in-plane shear).

    Returns
    -------
    pairs : ndarray (S, 2)
        Node indices ``(i, j)`` of each spring.
    kind : ndarray (S,)
        0 structural, 1 shear, 2 bend (see :data:`SPRING_TYPES`).
    """
    if mesh.grid_shape is not None:
        ny, nx = mesh.grid_shape
        idx = np.arange(nx * ny).reshape(ny, nx)
        groups = [
            [(idx[:, :-1], idx[:, 1:]), (idx[:-1, :], idx[1:, :])],
            [(idx[:-1, :-1], idx[1:, 1:]), (idx[:-1, 1:], idx[1:, :-1])],
            [(idx[:, :-2], idx[:, 2:]), (idx[:-2, :], idx[2:, :])],
        ]
        pairs, kind = [], []
        for code, group in enumerate(groups):
            for a, b in group:
                pairs.append(np.stack([a.ravel(), b.ravel()], axis=1))
                kind.append(np.full(a.size, code))
        return np.concatenate(pairs).astype(np.intp), np.concatenate(kind).astype(np.intp)
    tri = mesh.triangles
    e = np.concatenate([tri[:, [1, 2]], tri[:, [2, 0]], tri[:, [0, 1]]])
    opp = np.concatenate([tri[:, 0], tri[:, 1], tri[:, 2]])
    e.sort(axis=1)
    order = np.lexsort((e[:, 1], e[:, 0]))
    e, opp = e[order], opp[order]
    same = np.all(e[1:] == e[:-1], axis=1)
    bend = np.stack([opp[:-1][same], opp[1:][same]], axis=1)
    bend.sort(axis=1)
    pairs = np.concatenate([mesh.edges, bend])
    kind = np.concatenate([np.zeros(len(mesh.edges)), np.full(len(bend), 2)])
    return pairs.astype(np.intp), kind.astype(np.intp)


class MassSpringSheet(_SheetBase):
    """A 3D mass–spring–damper sheet whose grasp nodes follow the robots.

    Parameters
    ----------
    mesh : SheetMesh
        Rest mesh with M nodes.
    n_robots : int
        Number of robots N grasping the contour.
    grasp : str or array_like of int, default "auto"
        A layout of :meth:`SheetMesh.grasp_nodes` or N contour node indices in robot order.
    stiffness : float, default 100.0
        Structural spring stiffness [N/m], in ``(0, MAX_STIFFNESS]``.
    shear_stiffness, bend_stiffness : float, optional
        Shear and bend stiffness [N/m]; default equal to ``stiffness``.
    mass : float, default 0.025
        Nodal mass [kg] (the paper's value).
    damping : float, default 0.5
        Damping of the damper along each spring [N·s/m] (the paper's value), >= 0.
    air_damping : float, default 0.0
        Absolute damping ``−c₀ v`` on every node [N·s/m], >= 0 (off, as method-notes §C.1).
    gravity : float, default 9.81
        Gravitational acceleration [m/s²] along −z, >= 0 (0 switches gravity off).
    grasp_height : float, default 0.0
        Height z of the grasp points [m].
    integrator : {"implicit", "symplectic"}, default "implicit"
        See the module docstring.
    substeps : int, optional
        Substeps per ``update``; default 1 for "implicit" and the smallest stable number
        (from a Gershgorin bound) for "symplectic".

    Notes
    -----
    The first :meth:`update` places the undeformed sheet by the planar rigid motion that best
    fits the given grasp points (at rest); later updates move the grasp nodes linearly from the
    previous to the new grasp points within the step.
    """

    def _setup(
        self,
        mesh: SheetMesh,
        n_robots: int,
        *,
        grasp="auto",
        stiffness: float = 100.0,
        shear_stiffness: float | None = None,
        bend_stiffness: float | None = None,
        mass: float = 0.025,
        damping: float = 0.5,
        air_damping: float = 0.0,
        gravity: float = 9.81,
        grasp_height: float = 0.0,
        integrator: str = "implicit",
        substeps: int | None = None,
    ) -> None:
        self._init_grasp(mesh, n_robots, grasp, grasp_height)
        k = check_scalar("stiffness", stiffness, low=0.0, high=MAX_STIFFNESS, low_open=True)
        ks = (
            k
            if shear_stiffness is None
            else check_scalar(
                "shear_stiffness", shear_stiffness, low=0.0, high=MAX_STIFFNESS, low_open=True
            )
        )
        kb = (
            k
            if bend_stiffness is None
            else check_scalar(
                "bend_stiffness", bend_stiffness, low=0.0, high=MAX_STIFFNESS, low_open=True
            )
        )
        self.mass = check_scalar("mass", mass, low=0.0, low_open=True)
        self.damping = check_scalar("damping", damping, low=0.0)
        self.air_damping = check_scalar("air_damping", air_damping, low=0.0)
        self.gravity = check_scalar("gravity", gravity, low=0.0)
        self.integrator = check_choice("integrator", integrator, _INTEGRATORS)
        self.substeps = None if substeps is None else check_int("substeps", substeps, low=1)
        self.stiffness = {"structural": k, "shear": ks, "bend": kb}

        m = mesh.n_nodes
        pairs, kind = sheet_springs(mesh)
        self._pairs = pairs
        self._kind = kind
        self._k = np.array([k, ks, kb])[kind]
        self._B = _incidence(pairs, m)  # (S, M)
        self._Bt = self._B.T.tocsr()  # (M, S)
        rest = self._rest.T
        rest_d = self._B @ rest
        self._l0 = np.linalg.norm(rest_d, axis=1)  # (S,)
        self._e0 = rest_d / self._l0[:, None]  # rest directions, used for zero-length springs
        self._Bx = _DenseProduct(self._B)  # x (M, 3) ↦ x_b − x_a per spring, (S, 3)
        self._Btx = _DenseProduct(self._Bt)
        lap_k = (self._Bt @ sp.diags(self._k) @ self._B).tocsc()
        lap_1 = (self._Bt @ self._B).tocsc()
        # The implicit step is solved on all M nodes with the grasp rows and columns of the
        # Laplacians zeroed: its matrix is block diagonal, the free block is the one of the
        # docstring, and the grasp rows (right-hand side 0) give Δv = 0 there exactly. So the
        # state needs no gather or scatter of the free nodes.
        keep = sp.diags(np.isin(np.arange(m), self._free).astype(float))
        self._free_col = np.zeros((m, 1))
        self._free_col[self._free] = 1.0
        self._lap_k0 = (keep @ lap_k @ keep).tocsr()
        self._lap_k0.eliminate_zeros()
        self._lap_1_0 = (keep @ lap_1 @ keep).tocsc()
        self._lap_1_0.eliminate_zeros()
        self._lap_k0_dense = _DenseProduct(self._lap_k0)
        self._factors: dict[float, tuple] = {}
        # Gershgorin bounds of the largest eigenvalues of L_k and L_1 (stability of "symplectic")
        self._lam_k = 2.0 * float(np.max(np.bincount(pairs.ravel(), np.repeat(self._k, 2), m)))
        self._lam_1 = 2.0 * float(np.max(np.bincount(pairs.ravel(), minlength=m)))
        self._gvec = np.array([0.0, 0.0, -self.gravity])
        self._weight = self.mass * self._gvec  # (3,) nodal weight [N]
        self._short_bound = _ZERO_LENGTH * float(np.max(self._l0))
        self._x = rest.copy()  # (M, 3) internal layout
        self._v = np.zeros_like(self._x)
        self.time = 0.0

    # ------------------------------------------------------------------ public state
    @property
    def velocities(self) -> np.ndarray:
        """Current node velocities ``(3, M)`` [m/s] (a copy)."""
        return self._v.T.copy()

    @property
    def grasp_forces(self) -> np.ndarray:
        """Force ``(3, N)`` [N] the sheet exerts on each robot's grasp point, current state.

        The spring and damper forces on the grasped node plus its weight (quasi-static: the
        node's inertia is not included). At equilibrium the columns sum to the sheet's weight,
        ``(0, 0, −M m g)``. Computed on demand (one force evaluation).
        """
        return self._forces(self._x, self._v)[self._grasp].T.copy()

    def reset(self, grasp_xy=None) -> np.ndarray:
        """Put the sheet back at rest, undeformed; placed at ``grasp_xy (2, N)`` if given.

        Returns the node positions ``(3, M)`` [m].
        """
        self._x = self._rest.T.copy()
        self._v[:] = 0.0
        self._placed = False
        self.time = 0.0
        if grasp_xy is not None:
            p, _ = self._check_update(grasp_xy, 1.0)
            self._place(p)
        return self.nodes

    def settle(
        self, grasp_xy, dt: float = 0.01, *, max_time: float = 30.0, speed_tol: float = 1e-6
    ) -> np.ndarray:
        """Hold the grasp points at ``grasp_xy (2, N)`` until the sheet is at rest.

        Steps with ``dt`` [s] until every node is slower than ``speed_tol`` [m/s] or
        ``max_time`` [s] has passed (then a :class:`HarnessWarning` is emitted). Use it to start
        an experiment from the hanging sheet. Returns the node positions ``(3, M)`` [m].
        """
        p, dt = self._check_update(grasp_xy, dt)
        t_max = check_scalar("max_time", max_time, low=0.0, low_open=True)
        tol = check_scalar("speed_tol", speed_tol, low=0.0, low_open=True)
        t = 0.0
        x = self.update(p, dt)
        while np.max(np.abs(self._v)) > tol:
            if t >= t_max:
                warnings.warn(
                    f"MassSpringSheet.settle: still moving at {np.max(np.abs(self._v)):.3g} m/s "
                    f"after max_time={t_max} s",
                    HarnessWarning,
                    stacklevel=2,
                )
                break
            x = self.update(p, dt)
            t += dt
        return x

    def energy(self) -> dict[str, float]:
        """Kinetic, elastic and gravitational (``m g z``) energy [J] of the current state."""
        ell = np.linalg.norm(self._B @ self._x, axis=1)
        kin = 0.5 * self.mass * float(np.sum(self._v**2))
        ela = 0.5 * float(np.sum(self._k * (ell - self._l0) ** 2))
        grav = self.mass * self.gravity * float(np.sum(self._x[:, 2]))
        return {"kinetic": kin, "elastic": ela, "gravity": grav, "total": kin + ela + grav}

    def stable_substep(self) -> float:
        """Largest semi-implicit Euler step [s] allowed by the Gershgorin stability bound.

        For ``x″ = −ω² x − γ x′`` semi-implicit Euler is stable iff ``h² ω² + 2 h γ < 4``; with
        ``ω² ≤ λ_max(L_k)/m`` and ``γ ≤ (c λ_max(L₁) + c₀)/m`` and a 0.8 safety factor on the 4.
        """
        w2 = self._lam_k / self.mass
        g = (self.damping * self._lam_1 + self.air_damping) / self.mass
        return float((-g + np.sqrt(g * g + 4.0 * 0.8 * w2)) / w2)

    # ------------------------------------------------------------------ stepping
    def _place(self, p: np.ndarray) -> None:
        self._x = self._placed_rest(p).T.copy()
        self._v[:] = 0.0
        self._last_grasp = p.copy()
        self._placed = True

    def _forces(self, x: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Nodal forces ``(M, 3)`` [N]: element springs and dampers (§C.1), gravity, air damping.

        ``f_a = [k (ℓ − ℓ₀) + c (v_b − v_a)·ê] ê`` on node a of spring (a, b), ``f_b = −f_a``,
        with ``ê = (x_b − x_a)/ℓ``.

        A spring of zero length (``ℓ ≤ 10⁻⁹ ℓ₀``, e.g. a grasp point dragged onto a free
        node) has no direction: every unit vector is a limit of ``ê`` as ``ℓ → 0``. Its ``ê`` is
        then taken as the spring's rest direction ``ê₀ = (x̄_b − x̄_a)/ℓ₀`` (the mesh frame), so
        the fully compressed spring pushes its two nodes apart with ``k ℓ₀`` along ``ê₀`` and its
        damper acts along ``ê₀``: the force stays finite and bounded, equals the one-sided limit
        ``ℓ → 0`` along ``ê₀``, and separates the nodes, so the next evaluation is regular again.
        """
        d = self._Bx @ x  # (S, 3) = x_b − x_a
        ell = np.sqrt(np.einsum("ij,ij->i", d, d))
        # one reduction decides that no spring is (nearly) of zero length; else the mask does
        short = None if float(ell.min()) > self._short_bound else ell <= _ZERO_LENGTH * self._l0
        if short is not None and short.any():
            e = self._e0.copy()
            ok = ~short
            e[ok] = d[ok] / ell[ok, None]
        else:
            e = d / ell[:, None]
        dv = self._Bx @ v
        mag = self._k * (ell - self._l0) + self.damping * np.einsum("ij,ij->i", dv, e)
        f = self._Btx @ (mag[:, None] * e)  # B has −1 at a: minus sign folded into the sign below
        np.subtract(self._weight, f, out=f)  # m g − f, bitwise the same as (−f) + m g
        if self.air_damping:
            f -= self.air_damping * v
        return f

    #: The banded Cholesky is used when its band storage is at most this many times the
    #: non-zeros of the sparse LU factors (see ``_band_cholesky``).
    _BAND_FILL = 4.0

    def _factor(self, h: float) -> tuple:
        """Factor of ``A = (m + h c₀) I + h c L₁ + h² L_k`` (grasp rows/columns of L zeroed).

        A banded Cholesky (LAPACK ``dpbtrf``; about twice as fast per solve as SuperLU's at
        these sizes) in the node order when that is banded (grids: half-bandwidth 2 nx), in
        reverse Cuthill–McKee order otherwise, or scipy's ``splu`` when the band would be wide.
        Cached per step size. Returns ``(band, order, lu)`` with one of band/lu None.
        """
        cached = self._factors.get(h)
        if cached is None:
            m = self.mesh.n_nodes
            a = (
                sp.identity(m, format="csc") * (self.mass + h * self.air_damping)
                + (h * self.damping) * self._lap_1_0
                + (h * h) * self._lap_k0.tocsc()
            ).tocsc()
            order, band, lu = _band_cholesky(a, self._BAND_FILL)
            cached = (band, order, lu)
            if len(self._factors) > 8:
                self._factors.clear()
            self._factors[h] = cached
        return cached

    @staticmethod
    def _solve(factor: tuple, rhs: np.ndarray) -> np.ndarray:
        """``A⁻¹ rhs`` for ``rhs (M, 3)`` with a factor from :meth:`_factor`."""
        band, order, lu = factor
        if band is None:
            return lu.solve(rhs)
        if order is None:
            return lapack.dpbtrs(band, rhs, lower=0)[0]
        out = np.empty_like(rhs)
        out[order] = lapack.dpbtrs(band, rhs[order], lower=0)[0]
        return out

    def update(self, grasp_xy, dt: float) -> np.ndarray:
        """Advance the sheet by ``dt`` with the grasp points moving to ``grasp_xy``.

        Parameters
        ----------
        grasp_xy : array_like (2, N)
            Robot (grasp) positions [m] at the end of the step, in robot order.
        dt : float
            Control step [s], > 0.

        Returns
        -------
        ndarray (3, M)
            Node positions [m].

        Raises
        ------
        DivergenceError
            If the state becomes non-finite or leaves a 1 km box.
        """
        p, dt = self._check_update(grasp_xy, dt)
        if not self._placed:
            self._place(p)
        if self.substeps is not None:
            n_sub = self.substeps
        elif self.integrator == "implicit":
            n_sub = 1
        else:
            n_sub = int(np.ceil(dt / self.stable_substep()))
        h = dt / n_sub
        g = self._grasp
        p0 = self._last_grasp
        vel_g = (p - p0) / dt  # (2, N)
        x, v = self._x, self._v
        factor = self._factor(h) if self.integrator == "implicit" else None
        free_col = self._free_col
        for s in range(1, n_sub + 1):
            xg = (p0 + (s / n_sub) * (p - p0)).T
            x[g, :2] = xg
            x[g, 2] = self._zg
            v[g, :2] = vel_g.T
            v[g, 2] = 0.0
            f = self._forces(x, v)
            f *= free_col  # the grasp nodes follow the robots: no force moves them
            if factor is None:
                v += (h / self.mass) * f
            else:
                rhs = self._lap_k0_dense @ v  # h (f − h L_k v) on the free rows, 0 on the grasp
                rhs *= h
                np.subtract(f, rhs, out=rhs)
                rhs *= h
                v += self._solve(factor, rhs)
            x += h * v
        x[g, :2] = xg  # x += h v moved the grasp rows too
        x[g, 2] = self._zg
        self._last_grasp = p.copy()
        self.time += dt
        if not np.all(np.isfinite(x)) or np.max(np.abs(x)) > _DIVERGED_M:
            hint = "a smaller step" + (
                "" if self.integrator == "implicit" else " or integrator='implicit'"
            )
            raise DivergenceError(
                f"MassSpringSheet diverged at t={self.time:.4g} s (dt={dt}, substeps={n_sub}, "
                f"integrator={self.integrator!r}); use {hint}"
            )
        return x.T.copy()
