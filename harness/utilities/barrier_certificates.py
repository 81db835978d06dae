"""Barrier certificates: names, parameters and defaults of ``rps.utilities.barrier_certificates``.

Each factory returns a closure that minimally modifies a nominal command so that, for every pair
of robots i < j with e = x_i − x_j and h_ij = ‖e‖² − D_s², the control barrier condition

    −2 eᵀ (u_i − u_j) ≤ γ h_ij³                                       (ḣ_ij ≥ −γ h_ij³)

holds, optionally with rectangular boundary rows u_{k,y} ≤ 0.4γ(y_max − D_s/2 − y_k)³ (and the
three mirror rows).  The QP minimise Σ‖u_i − û_i‖² is solved by a named solver (``solver="piqp"``
by default, any qpsolvers name, or a callable) with per-call settings; the sparsity pattern is
built once per robot count with ``np.triu_indices`` and only its values are refilled per call.
A QP without solution raises :class:`formation.errors.InfeasibleSafetyQP` (rps returns whatever
the solver produced; V2 silently commands zero).  Inputs are never modified (rps clips the
caller's ``dxi`` in place).  Differences from rps are listed in docs/utilities.md.

Units: positions [m], SI velocities [m/s], unicycle commands [v; ω] in [m/s, rad/s], wheel speeds
[rad/s]; arrays are ``(2, N)`` (SI / commands) and ``(3, N)`` (poses).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import scipy.sparse as sp

from formation.errors import RangeError, ShapeError
from harness.utilities._checks import _boundary, _count, _gain, _real, _rows, _same_columns
from harness.utilities._qp import _QP, _Pattern
from harness.utilities.transformations import (
    _si_to_uni_projection,
    _uni_to_si_dyn,
    _uni_to_si_points,
)

__all__ = [
    "create_si_barrier_certificate",
    "create_si_barrier_certificate_with_boundary",
    "create_single_integrator_barrier_certificate",
    "create_single_integrator_barrier_certificate2",
    "create_single_integrator_barrier_certificate_with_boundary",
    "create_uni_barrier_certificate",
    "create_uni_barrier_certificate_with_boundary",
    "create_unicycle_barrier_certificate",
    "create_unicycle_barrier_certificate2",
    "create_unicycle_barrier_certificate_with_boundary",
    "create_unicycle_differential_drive_barrier_certificate",
    "create_unicycle_differential_drive_barrier_certificate_with_boundary",
]

_ARENA = np.array([-1.6, 1.6, -1.0, 1.0])
_V2_SI_BOX = np.array([-1.7, 1.7, -1.1, 1.1])
_OCTAGON = np.arange(8) * (np.pi / 4)  # outward normals of the V2 speed octagon


# ------------------------------------------------------------------------------------------------
# Single-integrator certificate: one class, four rps variants.
# ------------------------------------------------------------------------------------------------
class _Layout:
    """Row layout, sparsity pattern and buffers of one SI QP size (N robots, M obstacle points).

    Rows, in order: C(N, 2) pair rows (4 non-zeros), N·M obstacle rows (2), 4N boundary rows
    [+y, −y, +x, −x] (1 each) if ``boundary``, 8N octagon rows (2 each) if ``octagon``.
    """

    def __init__(self, n: int, m: int, boundary: bool, octagon: bool) -> None:
        I, J = np.triu_indices(n, 1)
        self.I, self.J = I, J
        n_pairs = I.size
        k = np.arange(n)
        rows, cols = [], []
        r = np.arange(n_pairs)
        rows += [r, r, r, r]
        cols += [2 * I, 2 * I + 1, 2 * J, 2 * J + 1]
        start = n_pairs
        # obstacle rows: robot k, point o  -> row start + k*m + o
        ko = np.repeat(k, m)
        ro = start + np.arange(n * m)
        rows += [ro, ro]
        cols += [2 * ko, 2 * ko + 1]
        self.obs = slice(start, start + n * m)
        start += n * m
        fixed_rows, fixed_cols, fixed_data = [], [], []
        if boundary:
            rb = start + 4 * k
            fixed_rows += [rb, rb + 1, rb + 2, rb + 3]
            fixed_cols += [2 * k + 1, 2 * k + 1, 2 * k, 2 * k]
            fixed_data += [np.ones(n), -np.ones(n), np.ones(n), -np.ones(n)]
            self.bnd = slice(start, start + 4 * n)
            start += 4 * n
        if octagon:
            ro8 = start + np.arange(8 * n)
            k8 = np.repeat(k, 8)
            fixed_rows += [ro8, ro8]
            fixed_cols += [2 * k8, 2 * k8 + 1]
            fixed_data += [np.tile(np.cos(_OCTAGON), n), np.tile(np.sin(_OCTAGON), n)]
            self.octo = slice(start, start + 8 * n)
            start += 8 * n
        self.n_rows = start
        self.n_var = 2 * n
        self.n_vary = 4 * n_pairs + 2 * n * m  # data entries that change per call
        all_rows = np.concatenate(rows + fixed_rows)
        all_cols = np.concatenate(cols + fixed_cols)
        self.pattern = _Pattern(all_rows, all_cols, (self.n_rows, self.n_var))
        self.data = np.zeros(all_rows.size)
        if fixed_data:
            self.data[self.n_vary :] = np.concatenate(fixed_data)
        self.h = np.zeros(self.n_rows)
        self.P = sp.identity(self.n_var, format="csc") * 2.0


class _SICertificate:
    """The SI barrier QP; see the module docstring for the rows (rps eq. ḣ ≥ −γh³)."""

    def __init__(
        self,
        where: str,
        *,
        barrier_gain: float,
        safety_radius: float,
        magnitude_limit: float,
        unsafe_barrier_gain: float | None = None,
        boundary_points: np.ndarray | None = None,
        magnitude: str = "clip",
        solver: str | Callable = "piqp",
        solver_options: Mapping[str, Any] | None = None,
    ) -> None:
        self.where = where
        self.gamma = barrier_gain
        self.gamma_unsafe = unsafe_barrier_gain
        self.ds2 = safety_radius**2
        self.half = safety_radius / 2
        self.limit = magnitude_limit
        self.bp = boundary_points
        self.octagon = magnitude == "octagon"
        self.qp = _QP(solver, solver_options, where)
        self._layouts: dict[tuple[int, int], _Layout] = {}

    def layout(self, n: int, m: int) -> _Layout:
        lay = self._layouts.get((n, m))
        if lay is None:
            lay = _Layout(n, m, self.bp is not None, self.octagon)
            self._layouts[(n, m)] = lay
        return lay

    def solve(self, dxi: np.ndarray, x: np.ndarray, obstacles: np.ndarray | None = None):
        """Safe SI velocities (2, N) for nominal ``dxi`` (2, N) at positions ``x`` (2, N)."""
        n = dxi.shape[1]
        m = 0 if obstacles is None else obstacles.shape[1]
        if n == 0:
            return np.zeros((2, 0))
        lay = self.layout(n, m)
        data, h = lay.data, lay.h
        n_pairs = lay.I.size
        # pair rows: −2eᵀu_i + 2eᵀu_j ≤ γ h³
        e = x[:, lay.I] - x[:, lay.J]
        data[0:n_pairs] = -2 * e[0]
        data[n_pairs : 2 * n_pairs] = -2 * e[1]
        data[2 * n_pairs : 3 * n_pairs] = 2 * e[0]
        data[3 * n_pairs : 4 * n_pairs] = 2 * e[1]
        hp = e[0] * e[0] + e[1] * e[1] - self.ds2
        if self.gamma_unsafe is None:
            h[:n_pairs] = self.gamma * hp**3
        else:
            h[:n_pairs] = np.where(hp >= 0, self.gamma, self.gamma_unsafe) * hp**3
        if m:
            # obstacle rows: −2(x_k − o)ᵀ u_k ≤ γ (‖x_k − o‖² − D_s²)³, obstacles fixed
            d = np.repeat(x, m, axis=1) - np.tile(obstacles, (1, n))
            base = 4 * n_pairs
            data[base : base + n * m] = -2 * d[0]
            data[base + n * m : base + 2 * n * m] = -2 * d[1]
            h[lay.obs] = self.gamma * (d[0] * d[0] + d[1] * d[1] - self.ds2) ** 3
        if self.bp is not None:
            hb = h[lay.bnd].reshape(n, 4)  # a view: rows [+y, −y, +x, −x] of each robot
            g = 0.4 * self.gamma
            hb[:, 0] = g * (self.bp[3] - self.half - x[1]) ** 3
            hb[:, 1] = g * (x[1] - self.bp[2] - self.half) ** 3
            hb[:, 2] = g * (self.bp[1] - self.half - x[0]) ** 3
            hb[:, 3] = g * (x[0] - self.bp[0] - self.half) ** 3
        if self.octagon:
            h[lay.octo] = self.limit * np.cos(np.pi / 8)
            nominal = dxi
        else:
            norms = np.sqrt(dxi[0] * dxi[0] + dxi[1] * dxi[1])
            scale = np.where(norms > self.limit, self.limit / np.where(norms > 0, norms, 1), 1.0)
            nominal = dxi * scale
        q = -2.0 * nominal.T.reshape(-1)
        G = lay.pattern.fill(data)
        sol = self.qp.solve((n, m), lay.P, q, G, h.copy())
        return sol.reshape(n, 2).T.copy()


def _si_inputs(where: str, dxi, x):
    dxi = _rows(where, "dxi", dxi, 2)
    x = _rows(where, "x", x, 2)
    _same_columns(where, "dxi", dxi, "x", x)
    return dxi, x


def _v1_si_params(where, barrier_gain, safety_radius, magnitude_limit):
    return dict(
        barrier_gain=_gain(where, "barrier_gain", barrier_gain),
        safety_radius=_real(where, "safety_radius", safety_radius, low=0.12),
        magnitude_limit=_real(
            where, "magnitude_limit", magnitude_limit, low=0, low_open=True, high=0.2
        ),
    )


def _solver_kw(solver, solver_options):
    return {"solver": solver, "solver_options": solver_options}


def _wrap_si(cert: _SICertificate, poses_ok: bool = False):
    def f(dxi, x):
        if poses_ok:  # V2 reads x[:2], so (3, N) poses are accepted too
            arr = np.asarray(x)
            if arr.ndim == 2 and arr.shape[0] == 3:
                x = arr[:2]
        dxi, x = _si_inputs(cert.where, dxi, x)
        return cert.solve(dxi, x)

    f.__doc__ = (
        "Safe single-integrator velocities.\n\nParameters\n----------\ndxi : (2, N) nominal "
        "velocities [m/s]\nx : (2, N) positions [m]\n\nReturns\n-------\n(2, N) [m/s]\n"
    )
    return f


def create_single_integrator_barrier_certificate(
    barrier_gain=100,
    safety_radius=0.17,
    magnitude_limit=0.2,
    *,
    solver="piqp",
    solver_options=None,
):
    """SI certificate, pair rows only; nominal columns first clipped to ``magnitude_limit``.

    Parameters
    ----------
    barrier_gain : float > 0 (γ)
    safety_radius : float >= 0.12 [m] (D_s)
    magnitude_limit : float in (0, 0.2] [m/s]
    solver : qpsolvers name (default ``"piqp"``, native API) or callable
    solver_options : mapping, per-call solver settings

    Returns
    -------
    f(dxi (2, N), x (2, N)) -> (2, N)
    """
    where = "create_single_integrator_barrier_certificate"
    p = _v1_si_params(where, barrier_gain, safety_radius, magnitude_limit)
    return _wrap_si(_SICertificate(where, **p, **_solver_kw(solver, solver_options)))


def create_single_integrator_barrier_certificate_with_boundary(
    barrier_gain=100,
    safety_radius=0.17,
    magnitude_limit=0.2,
    boundary_points=_ARENA,
    *,
    solver="piqp",
    solver_options=None,
):
    """SI certificate with the four boundary rows per robot (``[x_min, x_max, y_min, y_max]``).

    Returns
    -------
    f(dxi (2, N), x (2, N)) -> (2, N)
    """
    where = "create_single_integrator_barrier_certificate_with_boundary"
    p = _v1_si_params(where, barrier_gain, safety_radius, magnitude_limit)
    bp = _boundary(where, boundary_points)
    return _wrap_si(
        _SICertificate(where, **p, boundary_points=bp, **_solver_kw(solver, solver_options))
    )


def create_single_integrator_barrier_certificate2(
    barrier_gain=100,
    unsafe_barrier_gain=1e6,
    safety_radius=0.17,
    magnitude_limit=0.2,
    *,
    solver="piqp",
    solver_options=None,
):
    """SI certificate whose pairs already inside the unsafe set (h < 0) use ``unsafe_barrier_gain``.

    Returns
    -------
    f(dxi (2, N), x (2, N)) -> (2, N)
    """
    where = "create_single_integrator_barrier_certificate2"
    p = _v1_si_params(where, barrier_gain, safety_radius, magnitude_limit)
    gu = _gain(where, "unsafe_barrier_gain", unsafe_barrier_gain)
    return _wrap_si(
        _SICertificate(where, **p, unsafe_barrier_gain=gu, **_solver_kw(solver, solver_options))
    )


# ------------------------------------------------------------------------------------------------
# Unicycle certificates through the projection point (diffeomorphism).
# ------------------------------------------------------------------------------------------------
def _wrap_uni(cert: _SICertificate, l: float, omega_limit: float, with_obstacles: bool = False):
    where = cert.where

    def f(dxu, x, obstacles=None):
        dxu = _rows(where, "dxu", dxu, 2)
        x = _rows(where, "x", x, 3)
        _same_columns(where, "dxu", dxu, "x", x)
        obs = None
        if obstacles is not None:
            obs = _rows(where, "obstacles", obstacles, 2)
            if obs.shape[1] == 0:
                obs = None
        theta = x[2]
        p = _uni_to_si_points(x, l)
        dxi = _uni_to_si_dyn(dxu, theta, l)
        safe = cert.solve(dxi, p, obs)
        return _si_to_uni_projection(safe, theta, l, omega_limit)

    if not with_obstacles:

        def g(dxu, x):
            return f(dxu, x)

        g.__doc__ = (
            "Safe unicycle commands (2, N) [v; ω] for nominal ``dxu`` at poses ``x`` (3, N)."
        )
        return g
    f.__doc__ = (
        "Safe unicycle commands (2, N) for nominal ``dxu`` (2, N) at poses ``x`` (3, N); "
        "``obstacles`` (2, M) are fixed points kept outside the safety radius."
    )
    return f


def _v1_uni_params(where, barrier_gain, safety_radius, projection_distance, magnitude_limit):
    p = _v1_si_params(where, barrier_gain, safety_radius, magnitude_limit)
    l = _gain(where, "projection_distance", projection_distance)
    p["safety_radius"] = p["safety_radius"] + l  # the projected points keep D_s = r_s + l apart
    return p, l


def create_unicycle_barrier_certificate(
    barrier_gain=100,
    safety_radius=0.12,
    projection_distance=0.05,
    magnitude_limit=0.2,
    *,
    solver="piqp",
    solver_options=None,
):
    """Unicycle certificate: the SI certificate (D_s = r_s + l) on the projected points.

    ``magnitude_limit`` is forwarded to the SI certificate (rps validates it but always uses 0.2;
    equal at the default).  The result is mapped back with ω clipped at ±π rad/s (as rps).

    Returns
    -------
    f(dxu (2, N), x (3, N)) -> (2, N) [v; ω]
    """
    where = "create_unicycle_barrier_certificate"
    p, l = _v1_uni_params(where, barrier_gain, safety_radius, projection_distance, magnitude_limit)
    cert = _SICertificate(where, **p, **_solver_kw(solver, solver_options))
    return _wrap_uni(cert, l, np.pi)


def create_unicycle_barrier_certificate_with_boundary(
    barrier_gain=100,
    safety_radius=0.12,
    projection_distance=0.05,
    magnitude_limit=0.2,
    boundary_points=_ARENA,
    *,
    solver="piqp",
    solver_options=None,
):
    """Unicycle certificate with boundary (margin (r_s + l)/2 = 0.085 m on the projected point).

    Returns
    -------
    f(dxu (2, N), x (3, N)) -> (2, N) [v; ω]
    """
    where = "create_unicycle_barrier_certificate_with_boundary"
    p, l = _v1_uni_params(where, barrier_gain, safety_radius, projection_distance, magnitude_limit)
    bp = _boundary(where, boundary_points)
    cert = _SICertificate(where, **p, boundary_points=bp, **_solver_kw(solver, solver_options))
    return _wrap_uni(cert, l, np.pi)


def create_unicycle_barrier_certificate2(
    barrier_gain=500,
    unsafe_barrier_gain=1e6,
    safety_radius=0.12,
    projection_distance=0.05,
    magnitude_limit=0.2,
    *,
    solver="piqp",
    solver_options=None,
):
    """Unicycle certificate over :func:`create_single_integrator_barrier_certificate2`.

    Returns
    -------
    f(dxu (2, N), x (3, N)) -> (2, N) [v; ω]
    """
    where = "create_unicycle_barrier_certificate2"
    p, l = _v1_uni_params(where, barrier_gain, safety_radius, projection_distance, magnitude_limit)
    gu = _gain(where, "unsafe_barrier_gain", unsafe_barrier_gain)
    cert = _SICertificate(where, **p, unsafe_barrier_gain=gu, **_solver_kw(solver, solver_options))
    return _wrap_uni(cert, l, np.pi)


# ------------------------------------------------------------------------------------------------
# V2 names (rps master 2026): V2 signatures and defaults, speed octagon instead of pre-clipping.
# ------------------------------------------------------------------------------------------------
def _v2_params(where, safety_radius, barrier_gain, magnitude_limit, name="magnitude_limit"):
    return dict(
        barrier_gain=_gain(where, "barrier_gain", barrier_gain),
        safety_radius=_gain(where, "safety_radius", safety_radius),
        magnitude_limit=_real(where, name, magnitude_limit, low=0, low_open=True),
    )


def create_si_barrier_certificate(
    safety_radius=0.15,
    barrier_gain=100.0,
    magnitude_limit=0.2,
    *,
    solver="piqp",
    solver_options=None,
):
    """V2 SI certificate: pair rows plus the 8 speed half-planes n_k·u_i ≤ m·cos(π/8).

    Returns
    -------
    f(dxi (2, N), x (2, N) positions or (3, N) poses) -> (2, N)
    """
    where = "create_si_barrier_certificate"
    p = _v2_params(where, safety_radius, barrier_gain, magnitude_limit)
    return _wrap_si(
        _SICertificate(where, **p, magnitude="octagon", **_solver_kw(solver, solver_options)),
        poses_ok=True,
    )


def create_si_barrier_certificate_with_boundary(
    safety_radius=0.15,
    barrier_gain=100.0,
    magnitude_limit=0.2,
    boundary_points=None,
    *,
    solver="piqp",
    solver_options=None,
):
    """V2 SI certificate with boundary; ``None`` means V2's box [−1.7, 1.7, −1.1, 1.1].

    Returns
    -------
    f(dxi (2, N), x (2, N) positions or (3, N) poses) -> (2, N)
    """
    where = "create_si_barrier_certificate_with_boundary"
    p = _v2_params(where, safety_radius, barrier_gain, magnitude_limit)
    bp = _boundary(where, _V2_SI_BOX if boundary_points is None else boundary_points)
    return _wrap_si(
        _SICertificate(
            where,
            **p,
            boundary_points=bp,
            magnitude="octagon",
            **_solver_kw(solver, solver_options),
        ),
        poses_ok=True,
    )


def create_uni_barrier_certificate(
    barrier_gain=100.0,
    safety_radius=0.15,
    projection_distance=0.05,
    velocity_magnitude_limit=0.2,
    *,
    solver="piqp",
    solver_options=None,
):
    """V2 unicycle certificate: SI octagon certificate with D_s = r_s + 2l, unclipped ω.

    Returns
    -------
    f(dxu (2, N), x (3, N)) -> (2, N) [v; ω]
    """
    where = "create_uni_barrier_certificate"
    p = _v2_params(
        where, safety_radius, barrier_gain, velocity_magnitude_limit, "velocity_magnitude_limit"
    )
    l = _gain(where, "projection_distance", projection_distance)
    p["safety_radius"] += 2 * l
    cert = _SICertificate(where, **p, magnitude="octagon", **_solver_kw(solver, solver_options))
    return _wrap_uni(cert, l, np.inf)


def create_uni_barrier_certificate_with_boundary(
    safety_radius=0.12,
    barrier_gain=150.0,
    projection_distance=0.03,
    velocity_magnitude_limit=0.2,
    boundary_points=None,
    *,
    solver="piqp",
    solver_options=None,
):
    """V2 unicycle certificate with boundary (``None`` → the arena) and optional obstacles.

    Returns
    -------
    f(dxu (2, N), x (3, N), obstacles=None (2, M)) -> (2, N) [v; ω]; obstacle points are fixed
    (rps V2 lets the QP move them, sharing the avoidance effort).
    """
    where = "create_uni_barrier_certificate_with_boundary"
    p = _v2_params(
        where, safety_radius, barrier_gain, velocity_magnitude_limit, "velocity_magnitude_limit"
    )
    l = _gain(where, "projection_distance", projection_distance)
    p["safety_radius"] += 2 * l
    bp = _boundary(where, _ARENA if boundary_points is None else boundary_points)
    cert = _SICertificate(
        where, **p, boundary_points=bp, magnitude="octagon", **_solver_kw(solver, solver_options)
    )
    return _wrap_uni(cert, l, np.inf, with_obstacles=True)


# ------------------------------------------------------------------------------------------------
# Differential-drive robust certificates (decision variable: wheel speeds).
# ------------------------------------------------------------------------------------------------
class _DDCertificate:
    """Robust wheel-speed QP of rps's differential-drive certificates.

    With D = [[r/2, r/2], [−r/L, r/L]] (wheels → [v; ω]) and M_i = [[cos θ, −l sin θ],
    [sin θ, l cos θ]], ṗ_i = M_i D φ_i.  Minimise ‖L_all(φ − φ̂)‖² (L = diag(1, l) D,
    φ̂ = D⁻¹ dxu) subject to, per pair, a_i φ_i + a_j φ_j ≥ −γh³ + d(‖a_i‖₁ + ‖a_j‖₁)
    (worst case of the wheel disturbance box [−d, d]², a_i = 2(p_i − p_j)ᵀM_iD,
    a_j = −2(p_i − p_j)ᵀM_jD), the same per obstacle point, the boundary rows expressed
    through M_iD (not robustified, as rps), and |φ| ≤ wheel_vel_limit.
    """

    def __init__(
        self,
        where,
        *,
        max_num_obstacle_points,
        max_num_robots,
        disturbance,
        wheel_vel_limit,
        base_length,
        wheel_radius,
        projection_distance,
        barrier_gain,
        safety_radius,
        boundary_points,
        solver,
        solver_options,
    ):
        self.where = where
        self.max_obs = _count(where, "max_num_obstacle_points", max_num_obstacle_points)
        self.max_robots = _count(where, "max_num_robots", max_num_robots, low=1)
        self.d = _gain(where, "disturbance", disturbance, positive=False)
        self.wheel = _gain(where, "wheel_vel_limit", wheel_vel_limit)
        L = _gain(where, "base_length", base_length)
        r = _gain(where, "wheel_radius", wheel_radius)
        self.l = _gain(where, "projection_distance", projection_distance)
        self.gamma = _gain(where, "barrier_gain", barrier_gain)
        rs = _gain(where, "safety_radius", safety_radius)
        self.ds2, self.half = rs**2, rs / 2
        self.bp = boundary_points
        self.D = np.array([[r / 2, r / 2], [-r / L, r / L]])
        self.Dinv = np.linalg.inv(self.D)
        Lm = np.diag([1.0, self.l]) @ self.D
        self.LtL = Lm.T @ Lm
        self.qp = _QP(solver, solver_options, where)
        self._layouts: dict[tuple[int, int], tuple] = {}

    def _layout(self, n: int, m: int):
        lay = self._layouts.get((n, m))
        if lay is not None:
            return lay
        I, J = np.triu_indices(n, 1)
        k = np.arange(n)
        n_pairs = I.size
        r = np.arange(n_pairs)
        rows = [r, r, r, r]
        cols = [2 * I, 2 * I + 1, 2 * J, 2 * J + 1]
        ro = n_pairs + np.arange(n * m)
        ko = np.repeat(k, m)
        rows += [ro, ro]
        cols += [2 * ko, 2 * ko + 1]
        n_rows = n_pairs + n * m
        if self.bp is not None:
            rb = n_rows + np.repeat(4 * k, 4) + np.tile(np.arange(4), n)
            kb = np.repeat(k, 4)
            rows += [rb, rb]
            cols += [2 * kb, 2 * kb + 1]
            n_rows += 4 * n
        pattern = _Pattern(np.concatenate(rows), np.concatenate(cols), (n_rows, 2 * n))
        P = sp.block_diag([2.0 * self.LtL] * n, format="csc")
        bound = np.full(2 * n, self.wheel)
        lay = (I, J, pattern, P, n_rows, -bound, bound)
        self._layouts[(n, m)] = lay
        return lay

    def __call__(self, dxu, x, obstacles=None):
        where = self.where
        dxu = _rows(where, "dxu", dxu, 2)
        x = _rows(where, "x", x, 3)
        _same_columns(where, "dxu", dxu, "x", x)
        n = dxu.shape[1]
        if n > self.max_robots:
            raise RangeError(
                f"{where}: at most max_num_robots={self.max_robots} robots, got {n} columns"
            )
        obs = None
        if obstacles is not None:
            obs = _rows(where, "obstacles", obstacles, 2)
            if obs.shape[1] > self.max_obs:
                raise RangeError(
                    f"{where}: at most max_num_obstacle_points={self.max_obs} obstacle points, "
                    f"got {obs.shape[1]}"
                )
            if obs.shape[1] == 0:
                obs = None
        m = 0 if obs is None else obs.shape[1]
        if n == 0:
            return np.zeros((2, 0))
        I, J, pattern, P, _, lb, ub = self._layout(n, m)
        c, s = np.cos(x[2]), np.sin(x[2])
        p = np.vstack((x[0] + self.l * c, x[1] + self.l * s))
        # MD[k] = M_k D, shape (N, 2, 2)
        M = np.empty((n, 2, 2))
        M[:, 0, 0], M[:, 0, 1], M[:, 1, 0], M[:, 1, 1] = c, -self.l * s, s, self.l * c
        MD = M @ self.D
        e = (p[:, I] - p[:, J]).T  # (P, 2)
        ai = 2 * np.einsum("pa,pab->pb", e, MD[I])
        aj = -2 * np.einsum("pa,pab->pb", e, MD[J])
        hp = (e * e).sum(1) - self.ds2
        # ≤ form: −a_i φ_i − a_j φ_j ≤ γh³ − d(‖a_i‖₁ + ‖a_j‖₁)
        data = [-ai[:, 0], -ai[:, 1], -aj[:, 0], -aj[:, 1]]
        h = [self.gamma * hp**3 - self.d * (np.abs(ai).sum(1) + np.abs(aj).sum(1))]
        if m:
            eo = (np.repeat(p, m, axis=1) - np.tile(obs, (1, n))).T  # (N·M, 2)
            ao = 2 * np.einsum("pa,pab->pb", eo, np.repeat(MD, m, axis=0))
            ho = (eo * eo).sum(1) - self.ds2
            data += [-ao[:, 0], -ao[:, 1]]
            h.append(self.gamma * ho**3 - self.d * np.abs(ao).sum(1))
        if self.bp is not None:
            g = 0.4 * self.gamma
            # rows per robot: (M D)[1] φ ≤ g(y_max−·)³, −(M D)[1] φ ≤ g(·−y_min)³, same for x
            rows = np.stack((MD[:, 1], -MD[:, 1], MD[:, 0], -MD[:, 0]), axis=1)  # (N, 4, 2)
            data += [rows[:, :, 0].ravel(), rows[:, :, 1].ravel()]
            hb = np.stack(
                (
                    g * (self.bp[3] - self.half - p[1]) ** 3,
                    g * (p[1] - self.bp[2] - self.half) ** 3,
                    g * (self.bp[1] - self.half - p[0]) ** 3,
                    g * (p[0] - self.bp[0] - self.half) ** 3,
                ),
                axis=1,
            )
            h.append(hb.ravel())
        G = pattern.fill(np.concatenate(data))
        phi_hat = (self.Dinv @ dxu).T  # (N, 2)
        q = (-2.0 * phi_hat @ self.LtL).reshape(-1)  # LtL symmetric
        phi = self.qp.solve((n, m), P, q, G, np.concatenate(h), lb, ub)
        return self.D @ phi.reshape(n, 2).T


def _dd_docstring(f, boundary: bool):
    f.__doc__ = (
        "Robust differential-drive certificate.\n\nParameters\n----------\ndxu : (2, N) nominal "
        "[v; ω]\nx : (3, N) poses\nobstacles : (2, M) obstacle points [m], optional\n\nReturns\n"
        "-------\n(2, N) [v; ω] whose wheel speeds respect ``wheel_vel_limit``"
        + (" and the boundary" if boundary else "")
        + ".\n"
    )
    return f


def create_unicycle_differential_drive_barrier_certificate(
    max_num_obstacle_points=100,
    max_num_robots=30,
    disturbance=5,
    wheel_vel_limit=12.5,
    base_length=0.105,
    wheel_radius=0.016,
    projection_distance=0.05,
    barrier_gain=150,
    safety_radius=0.17,
    *,
    solver="piqp",
    solver_options=None,
):
    """Robust wheel-speed certificate (rps raises ``NameError`` here: ``solver2`` never imported).

    Returns
    -------
    robust_barriers(dxu (2, N), x (3, N), obstacles=np.empty(0)) -> (2, N) [v; ω]
    """
    cert = _DDCertificate(
        "create_unicycle_differential_drive_barrier_certificate",
        max_num_obstacle_points=max_num_obstacle_points,
        max_num_robots=max_num_robots,
        disturbance=disturbance,
        wheel_vel_limit=wheel_vel_limit,
        base_length=base_length,
        wheel_radius=wheel_radius,
        projection_distance=projection_distance,
        barrier_gain=barrier_gain,
        safety_radius=safety_radius,
        boundary_points=None,
        solver=solver,
        solver_options=solver_options,
    )

    def robust_barriers(dxu, x, obstacles=None):
        return cert(dxu, x, _obstacle_arg(obstacles))

    return _dd_docstring(robust_barriers, False)


def create_unicycle_differential_drive_barrier_certificate_with_boundary(
    max_num_obstacle_points=100,
    max_num_robots=30,
    disturbance=5,
    wheel_vel_limit=12.5,
    base_length=0.105,
    wheel_radius=0.016,
    projection_distance=0.05,
    barrier_gain=150,
    safety_radius=0.17,
    boundary_points=_ARENA,
    *,
    solver="piqp",
    solver_options=None,
):
    """Robust wheel-speed certificate with the rectangular boundary on the projected point.

    Returns
    -------
    robust_barriers(dxu (2, N), x (3, N), obstacles=np.empty(0)) -> (2, N) [v; ω]
    """
    where = "create_unicycle_differential_drive_barrier_certificate_with_boundary"
    cert = _DDCertificate(
        where,
        max_num_obstacle_points=max_num_obstacle_points,
        max_num_robots=max_num_robots,
        disturbance=disturbance,
        wheel_vel_limit=wheel_vel_limit,
        base_length=base_length,
        wheel_radius=wheel_radius,
        projection_distance=projection_distance,
        barrier_gain=barrier_gain,
        safety_radius=safety_radius,
        boundary_points=_boundary(where, boundary_points),
        solver=solver,
        solver_options=solver_options,
    )

    def robust_barriers(dxu, x, obstacles=None):
        return cert(dxu, x, _obstacle_arg(obstacles))

    return _dd_docstring(robust_barriers, True)


def _obstacle_arg(obstacles):
    """rps passes ``np.empty(0)`` for "no obstacles"; accept it and ``None``."""
    if obstacles is None:
        return None
    arr = np.asarray(obstacles, dtype=float) if not isinstance(obstacles, np.ndarray) else obstacles
    if arr.size == 0:
        return None
    if arr.ndim != 2 or arr.shape[0] != 2:
        raise ShapeError(f"obstacles must have shape (2, M), got shape {arr.shape}")
    return arr
