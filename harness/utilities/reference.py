"""The reference Robotarium's own formulations, where the harness's defaults deliberately differ.

The rule sets of ``harness run --as-rps --rps-version …`` (:mod:`harness.utilities.versions`)
use these so that a script gives the same poses as the real package.  Each function below is
written from the published behaviour (API, equations, constants) of the given reference:

``0.0.0``      PyPI ``robotarium-python-simulator`` 0.0.0 (2020, = GitHub 019e21a)
``v1-master``  GitHub master 5ec16db (2025-04-25), the last V1
``v2``         GitHub master b23069e (2026-04-23), what the live testbed runs

Barrier QPs: minimise ‖u − û‖² (P = 2I, q = −2û, variables ordered robot by robot, [u_x, u_y])
subject to G u ≤ h with the rows in the reference's order:

* pairs i < j (row-major): −2eᵀu_i + 2eᵀu_j ≤ γ h_ij³, e = x_i − x_j, h_ij = ‖e‖² − D_s²;
* boundary (per robot k: +y, −y, +x, −x): ±u ≤ 0.4γ(b − D_s/2 ∓ x_k)³;
* V2 speed octagon (per robot, normals at k·45°, k = 0…7): n_kᵀu ≤ m·cos(π/8), except the
  first (+x) row of V2's ``create_si_barrier_certificate``, whose bound is m.

They are solved by ``cvxopt.solvers.qp`` with rps's settings passed per call
(:data:`RPS_CVXOPT_OPTIONS`: ``reltol = feastol = 1e-2``, ``maxiters = 50``), so the inexact
iterate rps uses is reproduced; cvxopt's global options are never touched.  As in rps, V1 uses
the last iterate whatever the status; V2 commands zero velocity (with a warning) unless the
status is ``optimal``; V2 passes the nominal input through unchanged when N < 2.
"""

from __future__ import annotations

import random as _random
import warnings

import numpy as np

from formation.errors import ConfigError, RangeError, ShapeError
from harness.utilities.transformations import (
    _si_to_uni_dyn,
    _si_to_uni_projection,
    _uni_to_si_dyn,
    _uni_to_si_points,
)

__all__ = [
    "RPS_CVXOPT_OPTIONS",
    "cvxopt_qp",
    "v1_dd_barrier_with_boundary",
    "v1_generate_initial_conditions_rejection",
    "v1_hybrid_pose_controller",
    "v1_si_barrier",
    "v1_si_barrier2",
    "v1_si_barrier_with_boundary",
    "v1_uni_barrier",
    "v1_uni_barrier2",
    "v1_uni_barrier_with_boundary",
    "v2_generate_initial_poses",
    "v2_si_barrier",
    "v2_si_barrier_with_boundary",
    "v2_si_to_uni_dynamics",
    "v2_solve_qp",
    "v2_uni_barrier",
    "v2_uni_barrier_with_boundary",
]

#: The settings rps sets globally at import of its barrier module (V1 and V2 alike).
RPS_CVXOPT_OPTIONS = {"show_progress": False, "reltol": 1e-2, "feastol": 1e-2, "maxiters": 50}

_V1_ARENA = np.array([-1.6, 1.6, -1.0, 1.0])
_V2_SI_BOX = np.array([-1.7, 1.7, -1.1, 1.1])
_S2 = 1.0 / np.sqrt(2.0)
#: V2 octagon normals in V2's row order: +x, (+x+y), +y, (−x+y), −x, (−x−y), −y, (+x−y).
_OCTAGON = np.array(
    [[1, 0], [_S2, _S2], [0, 1], [-_S2, _S2], [-1, 0], [-_S2, -_S2], [0, -1], [_S2, -_S2]]
)


def cvxopt_qp(P, q, G, h, *, sparse_p: bool = True):
    """``cvxopt.solvers.qp(P, q, G, h)`` with :data:`RPS_CVXOPT_OPTIONS` passed per call.

    Parameters
    ----------
    P : (n, n) array; q : (n,) array; G : (m, n) array; h : (m,) array
    sparse_p : bool
        Hand P to cvxopt as a sparse matrix (rps does for most certificates).

    Returns
    -------
    (x (n,) array, status str) — cvxopt's last iterate and its status.
    """
    from cvxopt import matrix, solvers, sparse

    Pm = sparse(matrix(P)) if sparse_p else matrix(P)
    sol = solvers.qp(
        Pm,
        matrix(np.asarray(q, dtype=float).reshape(-1, 1)),
        matrix(np.asarray(G, dtype=float)),
        matrix(np.asarray(h, dtype=float).reshape(-1, 1)),
        options=dict(RPS_CVXOPT_OPTIONS),
    )
    return np.array(sol["x"]).reshape(-1), sol["status"]


def _pair_rows(x: np.ndarray, radius: float, gain: float) -> tuple[np.ndarray, np.ndarray]:
    """Pair rows (i < j, row-major) for positions x (2, N): G (P, 2N), h (P,)."""
    n = x.shape[1]
    i, j = np.triu_indices(n, k=1)
    e = x[:, i] - x[:, j]  # (2, P)
    hij = e[0] * e[0] + e[1] * e[1] - radius * radius
    G = np.zeros((i.size, 2 * n))
    r = np.arange(i.size)
    G[r, 2 * i] = -2 * e[0]
    G[r, 2 * i + 1] = -2 * e[1]
    G[r, 2 * j] = 2 * e[0]
    G[r, 2 * j + 1] = 2 * e[1]
    return G, gain * hij**3


def _boundary_rows(x: np.ndarray, radius: float, gain: float, box) -> tuple[np.ndarray, np.ndarray]:
    """Boundary rows, per robot +y, −y, +x, −x: G (4N, 2N), h (4N,)."""
    n = x.shape[1]
    G = np.zeros((4 * n, 2 * n))
    k = np.arange(n)
    G[4 * k, 2 * k + 1] = 1.0
    G[4 * k + 1, 2 * k + 1] = -1.0
    G[4 * k + 2, 2 * k] = 1.0
    G[4 * k + 3, 2 * k] = -1.0
    half = radius / 2
    h = np.empty(4 * n)
    h[0::4] = 0.4 * gain * (box[3] - half - x[1]) ** 3
    h[1::4] = 0.4 * gain * (x[1] - box[2] - half) ** 3
    h[2::4] = 0.4 * gain * (box[1] - half - x[0]) ** 3
    h[3::4] = 0.4 * gain * (x[0] - box[0] - half) ** 3
    return G, h


def _octagon_rows(n: int, limit: float, first_row_bug: bool) -> tuple[np.ndarray, np.ndarray]:
    G = np.zeros((8 * n, 2 * n))
    for k in range(n):
        G[8 * k : 8 * k + 8, 2 * k : 2 * k + 2] = _OCTAGON
    h = np.full(8 * n, limit * np.cos(np.pi / 8))
    if first_row_bug:
        h[0::8] = limit
    return G, h


def _check_si(where: str, dxi, x, rows_x=(2,)):
    dxi = np.asarray(dxi, dtype=float)
    x = np.asarray(x, dtype=float)
    if dxi.ndim != 2 or dxi.shape[0] != 2:
        raise ShapeError(f"{where}: dxi must have shape (2, N), got {dxi.shape}")
    if x.ndim != 2 or x.shape[0] not in rows_x or x.shape[1] != dxi.shape[1]:
        raise ShapeError(
            f"{where}: x must have shape ({' or '.join(map(str, rows_x))}, {dxi.shape[1]}), "
            f"got {x.shape}"
        )
    return dxi, x


def _clip_norms(dxi: np.ndarray, limit: float) -> np.ndarray:
    out = dxi.copy()
    norms = np.linalg.norm(out, 2, 0)
    big = norms > limit
    out[:, big] *= limit / norms[big]
    return out


# -- V1 (0.0.0 and 5ec16db share these) -----------------------------------------------------------
def _v1_si(where, barrier_gain, safety_radius, magnitude_limit, boundary_points, unsafe_gain=None):
    for name, value in (
        ("barrier_gain", barrier_gain),
        ("safety_radius", safety_radius),
        ("magnitude_limit", magnitude_limit),
    ):
        if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(value, bool):
            raise RangeError(f"{where}: {name} must be a number, got {value!r}")
    if barrier_gain <= 0 or safety_radius < 0.12 or not 0 < magnitude_limit <= 0.2:
        raise RangeError(
            f"{where}: need barrier_gain > 0, safety_radius >= 0.12, 0 < magnitude_limit <= 0.2; "
            f"got {barrier_gain}, {safety_radius}, {magnitude_limit}"
        )
    box = None if boundary_points is None else np.asarray(boundary_points, dtype=float)

    def f(dxi, x):
        dxi, x = _check_si(where, dxi, x)
        n = dxi.shape[1]
        G, h = _pair_rows(x, safety_radius, barrier_gain)
        if unsafe_gain is not None:
            i, j = np.triu_indices(n, k=1)
            e = x[:, i] - x[:, j]
            hij = e[0] * e[0] + e[1] * e[1] - safety_radius**2
            h = np.where(hij >= 0, barrier_gain, unsafe_gain) * hij**3
        if box is not None:
            Gb, hb = _boundary_rows(x, safety_radius, barrier_gain, box)
            G, h = np.vstack((G, Gb)), np.concatenate((h, hb))
        u = _clip_norms(dxi, magnitude_limit)
        sol, _ = cvxopt_qp(
            2 * np.identity(2 * n), -2 * u.reshape(-1, order="F"), G, h, sparse_p=box is None
        )
        return sol.reshape((2, n), order="F")

    return f


def v1_si_barrier(barrier_gain=100, safety_radius=0.17, magnitude_limit=0.2):
    """V1 ``create_single_integrator_barrier_certificate`` (pair rows; û clipped to the limit)."""
    return _v1_si(
        "create_single_integrator_barrier_certificate",
        barrier_gain,
        safety_radius,
        magnitude_limit,
        None,
    )


def v1_si_barrier_with_boundary(
    barrier_gain=100, safety_radius=0.17, magnitude_limit=0.2, boundary_points=_V1_ARENA
):
    """V1 ``create_single_integrator_barrier_certificate_with_boundary`` (pair + boundary rows)."""
    return _v1_si(
        "create_single_integrator_barrier_certificate_with_boundary",
        barrier_gain,
        safety_radius,
        magnitude_limit,
        boundary_points,
    )


def v1_si_barrier2(
    barrier_gain=100, unsafe_barrier_gain=1e6, safety_radius=0.17, magnitude_limit=0.2
):
    """V1 ``create_single_integrator_barrier_certificate2`` (gain switched to the unsafe gain
    for pairs with h < 0)."""
    return _v1_si(
        "create_single_integrator_barrier_certificate2",
        barrier_gain,
        safety_radius,
        magnitude_limit,
        None,
        unsafe_gain=unsafe_barrier_gain,
    )


def _v1_uni(si_cert, projection_distance):
    l = float(projection_distance)

    def f(dxu, x):
        dxu = np.asarray(dxu, dtype=float)
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[0] != 3 or dxu.shape != (2, x.shape[1]):
            raise ShapeError(
                f"unicycle barrier: need dxu (2, N) and x (3, N), got {dxu.shape}, {x.shape}"
            )
        dxi = si_cert(_uni_to_si_dyn(dxu, x[2], l), _uni_to_si_points(x, l))
        return _si_to_uni_projection(dxi, x[2], l, np.pi)

    return f


def v1_uni_barrier(
    barrier_gain=100, safety_radius=0.12, projection_distance=0.05, magnitude_limit=0.2
):
    """V1 ``create_unicycle_barrier_certificate``: the SI certificate (radius D_s + l) on the
    projected points; ``magnitude_limit`` is not forwarded (0.2 is used), as in rps."""
    cert = v1_si_barrier(
        barrier_gain=barrier_gain, safety_radius=safety_radius + projection_distance
    )
    return _v1_uni(cert, projection_distance)


def v1_uni_barrier_with_boundary(
    barrier_gain=100,
    safety_radius=0.12,
    projection_distance=0.05,
    magnitude_limit=0.2,
    boundary_points=_V1_ARENA,
):
    """V1 ``create_unicycle_barrier_certificate_with_boundary``."""
    cert = v1_si_barrier_with_boundary(
        barrier_gain=barrier_gain,
        safety_radius=safety_radius + projection_distance,
        boundary_points=boundary_points,
    )
    return _v1_uni(cert, projection_distance)


def v1_uni_barrier2(
    barrier_gain=500,
    unsafe_barrier_gain=1e6,
    safety_radius=0.12,
    projection_distance=0.05,
    magnitude_limit=0.2,
):
    """V1 ``create_unicycle_barrier_certificate2``."""
    cert = v1_si_barrier2(
        barrier_gain=barrier_gain,
        unsafe_barrier_gain=unsafe_barrier_gain,
        safety_radius=safety_radius + projection_distance,
    )
    return _v1_uni(cert, projection_distance)


def v1_hybrid_pose_controller(keyword: str, position_epsilon: float):
    """The V1 ``create_hybrid_unicycle_pose_controller`` factory of one reference.

    ``keyword`` names the closure's third parameter (0.0.0: ``input_approach_state``; 5ec16db:
    ``approach_state``); ``position_epsilon`` is its default (0.02 / 0.03).  As in rps, every
    call starts with all robots approaching (a given state is used, see docs/utilities.md).
    """
    from harness.utilities import controllers as _c

    def create_hybrid_unicycle_pose_controller(
        linear_velocity_gain=1,
        angular_velocity_gain=2,
        velocity_magnitude_limit=0.15,
        angular_velocity_limit=np.pi,
        position_error=0.05,
        position_epsilon=position_epsilon,
        rotation_error=0.05,
    ):
        inner = _c.create_hybrid_unicycle_pose_controller(
            linear_velocity_gain,
            angular_velocity_gain,
            velocity_magnitude_limit,
            angular_velocity_limit,
            position_error,
            position_epsilon,
            rotation_error,
        )

        def pose_uni_hybrid_controller(states, poses, *args, **kwargs):
            if kwargs and set(kwargs) != {keyword}:
                raise TypeError(
                    f"pose_uni_hybrid_controller() got an unexpected keyword argument "
                    f"{next(iter(set(kwargs) - {keyword}))!r} (this version names it {keyword!r})"
                )
            state = args[0] if args else kwargs.get(keyword, np.empty([0, 0]))
            return inner(states, poses, state)

        return pose_uni_hybrid_controller

    return create_hybrid_unicycle_pose_controller


def v1_generate_initial_conditions_rejection(N, spacing=0.3, width=3, height=1.8):
    """5ec16db ``generate_initial_conditions``: rejection sampling, at most 200 candidates.

    Candidates (u₁ − ½)·w, (u₂ − ½)·h from NumPy's global generator (two ``rand()`` calls),
    accepted when ≥ ``spacing`` from every accepted point; then headings
    ``uniform(−π, π, N)``.  Raises ``RangeError`` (a ``ValueError``) when N cannot fit
    (N > w·h/s²) and ``RangeError`` when 200 candidates were not enough (rps: RuntimeError).
    """
    if not isinstance(N, int) or N <= 0:
        raise RangeError(f"generate_initial_conditions: N must be a positive int, got {N!r}")
    if N > int((width * height) / spacing**2):
        raise RangeError(
            f"generate_initial_conditions: cannot fit N={N} points {spacing} m apart in a "
            f"{width} x {height} m area (at most {int(width * height / spacing**2)})"
        )
    pts: list[tuple[float, float]] = []
    for _ in range(200):
        if len(pts) >= N:
            break
        c = ((np.random.rand() - 0.5) * width, (np.random.rand() - 0.5) * height)  # noqa: NPY002
        if not pts or np.all(np.linalg.norm(np.array(pts) - c, axis=1) >= spacing):
            pts.append(c)
    if len(pts) < N:
        raise RangeError(
            f"generate_initial_conditions: could not place N={N} points with the given spacing "
            "in 200 candidates; reduce N or spacing"
        )
    poses = np.zeros((3, N))
    poses[:2] = np.array(pts).T
    poses[2] = np.random.uniform(-np.pi, np.pi, N)  # noqa: NPY002
    return poses


# -- V2 (b23069e) ---------------------------------------------------------------------------------
def v2_si_to_uni_dynamics(linear_velocity_gain=1, angular_velocity_limit=np.pi):
    """V2 ``create_si_to_uni_dynamics``: v = k·(e_fwd·u), ω = ω_lim·atan2(e⊥·u, e_fwd·u)/(π/2).

    Unlike V1 (whose atan2 takes v, i.e. includes the gain k), the angle ignores k; the two agree
    at k = 1.
    """
    from harness.utilities.transformations import create_si_to_uni_dynamics as _v1

    _v1(linear_velocity_gain, angular_velocity_limit)  # the same argument checks
    k = float(linear_velocity_gain)
    lim = float(angular_velocity_limit)

    def si_to_uni(dxi, states):
        dxi = np.asarray(dxi, dtype=float)
        states = np.asarray(states, dtype=float)
        if dxi.ndim != 2 or dxi.shape[0] != 2 or states.shape != (3, dxi.shape[1]):
            raise ShapeError(
                f"si_to_uni: need dxi (2, N) and states (3, N), got {dxi.shape}, {states.shape}"
            )
        out = _si_to_uni_dyn(dxi, states[2], 1.0, lim)
        out[0] *= k
        return out

    return si_to_uni


def v2_solve_qp(N, vhat, A, b):
    """V2 ``_solve_qp``: min ‖v − v̂‖² s.t. A v ≤ b with cvxopt; (2, N) or None unless optimal."""
    n = int(N)
    vhat = np.asarray(vhat, dtype=float)
    try:
        sol, status = cvxopt_qp(2.0 * np.eye(2 * n), -2.0 * vhat.reshape(-1, order="F"), A, b)
    except Exception:
        return None
    if status != "optimal":
        return None
    return sol.reshape((2, n), order="F")


def _v2_si(where: str, safety_radius, barrier_gain, magnitude_limit, boundary: bool, box):
    def barrier_certificate(dxi, x):
        dxi, x = _check_si(where, dxi, x, rows_x=(2, 3))
        n = dxi.shape[1]
        if n < 2:
            return dxi
        pos = x[:2]
        G, h = _pair_rows(pos, safety_radius, barrier_gain)
        if boundary:
            bp = _V2_SI_BOX if box is None else np.asarray(box, dtype=float)
            Gb, hb = _boundary_rows(pos, safety_radius, barrier_gain, bp)
            G, h = np.vstack((G, Gb)), np.concatenate((h, hb))
        Go, ho = _octagon_rows(n, magnitude_limit, first_row_bug=not boundary)
        G, h = np.vstack((G, Go)), np.concatenate((h, ho))
        v = v2_solve_qp(n, dxi, G, h)
        if v is None:
            warnings.warn(f"{where}: QP failed. Commanding zero velocities.", stacklevel=2)
            return np.zeros((2, n))
        return v

    return barrier_certificate


def v2_si_barrier(safety_radius=0.15, barrier_gain=100.0, magnitude_limit=0.2):
    """V2 ``create_si_barrier_certificate`` (pair + octagon rows; x may be (2, N) or (3, N))."""
    return _v2_si(
        "create_si_barrier_certificate", safety_radius, barrier_gain, magnitude_limit, False, None
    )


def v2_si_barrier_with_boundary(
    safety_radius=0.15, barrier_gain=100.0, magnitude_limit=0.2, boundary_points=None
):
    """V2 ``create_si_barrier_certificate_with_boundary`` (box default [−1.7, 1.7, −1.1, 1.1])."""
    return _v2_si(
        "create_si_barrier_certificate_with_boundary",
        safety_radius,
        barrier_gain,
        magnitude_limit,
        True,
        boundary_points,
    )


def _v2_uni(where, si_cert, l, with_obstacles):
    def barrier_unicycle(dxu, x, obstacles=None):
        dxu = np.asarray(dxu, dtype=float)
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[0] != 3 or dxu.shape != (2, x.shape[1]):
            raise ShapeError(f"{where}: need dxu (2, N) and x (3, N), got {dxu.shape}, {x.shape}")
        n = dxu.shape[1]
        if n < 2:
            return dxu
        xi = _uni_to_si_points(x, l)
        dxi = _uni_to_si_dyn(dxu, x[2], l)
        if with_obstacles and obstacles is not None and np.asarray(obstacles).size > 0:
            ob = np.asarray(obstacles, dtype=float)
            xi = np.hstack((xi, ob))
            dxi = np.hstack((dxi, np.zeros((2, ob.shape[1]))))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            safe = si_cert(dxi, xi)
        if any("QP failed" in str(w.message) for w in caught):
            warnings.warn(f"{where}: Safety QP failed. Commanding zero velocities.", stacklevel=2)
            return np.zeros((2, n))
        return _si_to_uni_projection(safe[:, :n], x[2], l, np.inf)

    return barrier_unicycle


def v2_uni_barrier(
    barrier_gain=100.0, safety_radius=0.15, projection_distance=0.05, velocity_magnitude_limit=0.2
):
    """V2 ``create_uni_barrier_certificate``: SI certificate of radius D_s + 2l on the projected
    points, mapped back without an ω clip."""
    cert = v2_si_barrier(
        safety_radius=safety_radius + 2 * projection_distance,
        barrier_gain=barrier_gain,
        magnitude_limit=velocity_magnitude_limit,
    )
    return _v2_uni("create_uni_barrier_certificate", cert, float(projection_distance), False)


def v2_uni_barrier_with_boundary(
    safety_radius=0.12,
    barrier_gain=150.0,
    projection_distance=0.03,
    velocity_magnitude_limit=0.2,
    boundary_points=None,
):
    """V2 ``create_uni_barrier_certificate_with_boundary``; ``obstacles`` (2, M) points join the
    QP as extra agents with nominal velocity 0 (V2's formulation)."""
    bp = _V1_ARENA if boundary_points is None else boundary_points
    cert = v2_si_barrier_with_boundary(
        safety_radius=safety_radius + 2 * projection_distance,
        barrier_gain=barrier_gain,
        magnitude_limit=velocity_magnitude_limit,
        boundary_points=bp,
    )
    return _v2_uni(
        "create_uni_barrier_certificate_with_boundary", cert, float(projection_distance), True
    )


def v2_generate_initial_poses(N, width=3.0, height=1.0, *, rng=None):
    """V2 ``generate_initial_poses``: N of the 22 charger slots, drawn with ``random.sample``.

    Slots: x in ``linspace(−w/2, w/2, 11)``, for each x the rows y = −h/2 (heading +π/2) then
    y = +h/2 (heading −π/2); ``random.sample(slots, N)`` picks them (``rng``: a
    :class:`random.Random`; default Python's global generator, as V2).
    """
    xs = np.linspace(-width / 2, width / 2, 11, endpoint=True)
    slots = [
        [x, y, np.pi / 2 if y < 0 else -np.pi / 2] for x in xs for y in (-height / 2, height / 2)
    ]
    if not isinstance(N, (int, np.integer)) or not 0 <= N <= len(slots):
        raise RangeError(f"generate_initial_poses: N must be an int in 0..22, got {N!r}")
    picked = (_random if rng is None else rng).sample(slots, int(N))
    return np.array(picked, dtype=float).reshape(-1, 3).T.copy()


def v1_dd_barrier_with_boundary(
    max_num_obstacle_points=100,
    max_num_robots=30,
    disturbance=5,
    wheel_vel_limit=12.5,
    base_length=0.105,
    wheel_radius=0.016,
    projection_distance=0.05,
    barrier_gain=150,
    safety_radius=0.17,
    boundary_points=_V1_ARENA,
):
    """V1 ``create_unicycle_differential_drive_barrier_certificate_with_boundary`` (rps's QP).

    Variables: wheel speeds φ̇ (2N), D = [[r/2, r/2], [−r/L, r/L]] (v, ω) = D φ̇; projected
    points p_i = x_i + l(cos θ_i, sin θ_i) with ṗ_i = M_i D φ̇_i, M_i = [[c, −l s], [s, l c]].
    Minimise ‖L(φ̇ − φ̂)‖² (L = blkdiag([[1, 0], [0, l]]·D)) subject to, as rps orders them:

    * pairs i < j: 2eᵀM_iD φ̇_i − 2eᵀM_jD φ̇_j ≥ −γh³ − min_k(2eᵀM_iD d_k) − min_k(−2eᵀM_jD d_k),
      e = p_i − p_j, h = ‖e‖² − D_s², d_k the four disturbance corners (±δ, ±δ);
    * boundary per robot (+y, −y, +x, −x): ∓(row of M_iD) φ̇_i ≥ −0.4γ(b − D_s/2 ∓ p_i)³;
    * wheel limits: −φ̇ ≥ −φ̇_max and φ̇ ≥ −φ̇_max (the second is rps's row as written: a lower
      bound of −φ̇_max, i.e. |φ̇| ≤ φ̇_max only together with the first);

    solved by cvxopt at rps's settings (:data:`RPS_CVXOPT_OPTIONS`).  Obstacles are refused
    (rps's obstacle rows use the last robot pair's difference and fail to broadcast).
    """
    r, L, l = float(wheel_radius), float(base_length), float(projection_distance)
    D = np.array([[r / 2, r / 2], [-r / L, r / L]])
    Lm = np.array([[1.0, 0.0], [0.0, l]]) @ D
    dist = float(disturbance)
    corners = np.array([[-dist, -dist, dist, dist], [-dist, dist, dist, -dist]])
    box = np.asarray(boundary_points, dtype=float)
    gain, ds = float(barrier_gain), float(safety_radius)

    def robust_barriers(dxu, x, obstacles=None):
        if obstacles is not None and np.asarray(obstacles).size:
            raise ConfigError(
                "create_unicycle_differential_drive_barrier_certificate_with_boundary: the "
                "reference formulation does not handle obstacles (rps's rows are broken); run "
                "with the harness solver"
            )
        dxu = np.asarray(dxu, dtype=float)
        x = np.asarray(x, dtype=float)
        n = dxu.shape[1]
        c, s = np.cos(x[2]), np.sin(x[2])
        p = x[:2] + l * np.vstack((c, s))
        MD = np.empty((n, 2, 2))  # M_i D
        for k in range(n):
            M = np.array([[c[k], -l * s[k]], [s[k], l * c[k]]])
            MD[k] = M @ D
        rows, rhs = [], []
        for i in range(n - 1):
            for j in range(i + 1, n):
                e = p[:, i] - p[:, j]
                h = e @ e - ds**2
                hi = 2 * e @ MD[i]
                hj = -2 * e @ MD[j]
                row = np.zeros(2 * n)
                row[2 * i : 2 * i + 2] = hi
                row[2 * j : 2 * j + 2] = hj
                rows.append(row)
                rhs.append(-gain * h**3 - np.min(hi @ corners) - np.min(hj @ corners))
        for k in range(n):
            for sign, axis, bound in (
                (-1, 1, box[3]),
                (1, 1, -box[2]),
                (-1, 0, box[1]),
                (1, 0, -box[0]),
            ):
                row = np.zeros(2 * n)
                row[2 * k : 2 * k + 2] = sign * MD[k][axis]
                rows.append(row)
                rhs.append(-0.4 * gain * (bound - ds / 2 + sign * p[axis, k]) ** 3)
        A = np.vstack([*rows, -np.eye(2 * n), np.eye(2 * n)])
        b = np.concatenate((rhs, np.full(4 * n, -float(wheel_vel_limit))))
        L_all = np.kron(np.eye(n), Lm)
        vhat = (np.linalg.inv(D) @ dxu).reshape(-1, order="F")
        H = 2 * L_all.T @ L_all
        f = -2 * vhat @ (L_all.T @ L_all)
        sol, _ = cvxopt_qp(H, f, -A, -b, sparse_p=False)
        return D @ sol.reshape((2, n), order="F")

    return robust_barriers
