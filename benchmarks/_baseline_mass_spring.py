"""The previous mass–spring implementation, kept only as the benchmark baseline (not library code).

This is ``robot_models.sheet.mass_spring.MassSpringSheet`` (with ``_SheetBase._check_update``)
as it was before the implicit step on all nodes with a banded Cholesky factor: the free nodes'
rows gathered and scattered by fancy indexing each step, scipy ``splu`` for the constant
system matrix, and the public sparse products. ``bench_sheet`` times it beside the current
default in alternating rounds. The code is unchanged apart from the class name, this
docstring and the copied input check.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from formation.errors import DivergenceError, HarnessWarning, ShapeError
from formation.validation import as_array, check_choice, check_int, check_scalar
from robot_models.sheet._base import _incidence, _SheetBase
from robot_models.sheet.mass_spring import sheet_springs
from robot_models.sheet.mesh import SheetMesh

__all__ = ["BaselineMassSpringSheet"]

#: Largest spring stiffness [N/m] accepted (the stability tests run at this value, dt = 0.033 s).
MAX_STIFFNESS = 1.0e4
#: Spring families, in the order of the ``kind`` codes returned by :func:`sheet_springs`.
SPRING_TYPES = ("structural", "shear", "bend")
_INTEGRATORS = ("implicit", "symplectic")
_DIVERGED_M = 1.0e3  # a node farther than this from the origin [m] means the step blew up
_ZERO_LENGTH = 1.0e-9  # a spring shorter than this fraction of ℓ₀ has no direction


class BaselineMassSpringSheet(_SheetBase):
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
        lap_k = (self._Bt @ sp.diags(self._k) @ self._B).tocsc()
        lap_1 = (self._Bt @ self._B).tocsc()
        f = self._free
        self._lap_k_ff = lap_k[f][:, f].tocsr()
        self._lap_1_ff = lap_1[f][:, f].tocsc()
        self._lap_k_ffc = lap_k[f][:, f].tocsc()
        self._factors: dict[float, object] = {}
        # Gershgorin bounds of the largest eigenvalues of L_k and L_1 (stability of "symplectic")
        self._lam_k = 2.0 * float(np.max(np.bincount(pairs.ravel(), np.repeat(self._k, 2), m)))
        self._lam_1 = 2.0 * float(np.max(np.bincount(pairs.ravel(), minlength=m)))
        self._gvec = np.array([0.0, 0.0, -self.gravity])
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
        d = self._B @ x  # (S, 3) = x_b − x_a
        ell = np.sqrt(np.einsum("ij,ij->i", d, d))
        short = ell <= _ZERO_LENGTH * self._l0
        if short.any():
            e = self._e0.copy()
            ok = ~short
            e[ok] = d[ok] / ell[ok, None]
        else:
            e = d / ell[:, None]
        dv = self._B @ v
        mag = self._k * (ell - self._l0) + self.damping * np.einsum("ij,ij->i", dv, e)
        f = self._Bt @ (mag[:, None] * e)  # B has −1 at a: minus sign folded into the sign below
        f = -f
        f += self.mass * self._gvec
        if self.air_damping:
            f -= self.air_damping * v
        return f

    def _factor(self, h: float):
        lu = self._factors.get(h)
        if lu is None:
            nf = len(self._free)
            a = (
                sp.identity(nf, format="csc") * (self.mass + h * self.air_damping)
                + (h * self.damping) * self._lap_1_ff
                + (h * h) * self._lap_k_ffc
            )
            lu = splu(a.tocsc())
            if len(self._factors) > 8:
                self._factors.clear()
            self._factors[h] = lu
        return lu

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
        fr = self._free
        p0 = self._last_grasp
        vel_g = (p - p0) / dt  # (2, N)
        x, v = self._x, self._v
        lu = self._factor(h) if self.integrator == "implicit" else None
        for s in range(1, n_sub + 1):
            x[g, :2] = (p0 + (s / n_sub) * (p - p0)).T
            x[g, 2] = self._zg
            v[g, :2] = vel_g.T
            v[g, 2] = 0.0
            f = self._forces(x, v)
            if lu is None:
                v[fr] += (h / self.mass) * f[fr]
            else:
                rhs = h * (f[fr] - h * (self._lap_k_ff @ v[fr]))
                v[fr] += lu.solve(rhs)
            x[fr] += h * v[fr]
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
