"""Initial conditions, goal checks and drawing helpers (the names of ``rps.utilities.misc``).

Poses ``(3, N)`` [x; y; θ] in [m, m, rad], points ``(2, N)`` [m].  Random draws come from an
injected ``rng`` (a ``numpy.random.Generator``, or a ``numpy.random.RandomState`` to reproduce
rps's draws); without one they draw from NumPy's legacy global state, as rps does.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from formation.errors import ConfigError, RangeError
from harness.utilities._checks import _count, _gain, _resolve_rng, _rows, _same_columns

__all__ = [
    "at_pose",
    "at_position",
    "create_at_pose",
    "create_at_position",
    "determine_font_size",
    "determine_marker_size",
    "generate_initial_conditions",
    "generate_initial_poses",
    "generate_random_poses",
    "generate_random_positions",
    "rotation_matrix",
    "unique_filename",
]


def _uniform01(rng, n: int) -> np.ndarray:
    return rng.random_sample(n) if isinstance(rng, np.random.RandomState) else rng.random(n)


def _wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def generate_initial_conditions(N, spacing=0.3, width=3, height=1.8, *, rng=None):
    """Random poses on a grid of pitch ``spacing`` [m] anchored at (−width/2, −height/2).

    rps's rule: N distinct cells c ∈ {1, …, ⌊w/s⌋·⌊h/s⌋} (cell 0 never used), (i, j) =
    divmod(c, ⌊h/s⌋), p = (i·s − w/2, j·s − h/2), θ uniform in [−π, π).  Requires
    ⌊w/s⌋·⌊h/s⌋ > N.

    Returns
    -------
    (3, N) float array
    """
    where = "generate_initial_conditions"
    n = _count(where, "N", N, low=1)
    s = _gain(where, "spacing", spacing)
    w = _gain(where, "width", width)
    h = _gain(where, "height", height)
    gen = _resolve_rng(where, rng)
    nx, ny = int(np.floor(w / s)), int(np.floor(h / s))
    if nx * ny <= n:
        raise RangeError(
            f"{where}: cannot place N={n} robots {s} m apart in a {w} x {h} m area "
            f"({nx} x {ny} grid cells, need more than N)"
        )
    cells = gen.choice(nx * ny, n, replace=False) + 1
    poses = np.empty((3, n))
    i, j = np.divmod(cells, ny)
    poses[0] = i * s - w / 2
    poses[1] = j * s - h / 2
    poses[2] = _uniform01(gen, n) * 2 * np.pi - np.pi
    return poses


def _done_mask(where, states, poses, position_error, rotation_error):
    states = _rows(where, "states", states, 3)
    poses = _rows(where, "poses", poses, 3)
    _same_columns(where, "states", states, "poses", poses)
    rot = np.abs(_wrap(states[2] - poses[2]))
    d = states[:2] - poses[:2]
    pos = np.sqrt(d[0] * d[0] + d[1] * d[1])
    return (rot <= rotation_error) & (pos <= position_error)


def at_pose(states, poses, position_error=0.05, rotation_error=0.2):
    """Robots within ``position_error`` [m] and wrapped heading error ``rotation_error`` [rad].

    Returns
    -------
    tuple of one (M,) int array (``np.nonzero``'s result, as rps)
    """
    where = "at_pose"
    pe = _gain(where, "position_error", position_error, positive=False)
    re = _gain(where, "rotation_error", rotation_error, positive=False)
    return np.nonzero(_done_mask(where, states, poses, pe, re))


def _position_mask(where, states, points, position_error):
    states = _rows(where, "states", states, 3)
    points = _rows(where, "points", points, 2)
    _same_columns(where, "states", states, "points", points)
    d = states[:2] - points
    return np.sqrt(d[0] * d[0] + d[1] * d[1]) <= position_error


def at_position(states, points, position_error=0.02):
    """Robots within ``position_error`` [m] of ``points`` (2, N) (rps raises NameError here).

    Returns
    -------
    tuple of one (M,) int array
    """
    pe = _gain("at_position", "position_error", position_error, positive=False)
    return np.nonzero(_position_mask("at_position", states, points, pe))


def _axes_of(where: str, robotarium):
    axes = getattr(robotarium, "axes", None)
    if axes is None:
        axes = getattr(robotarium, "_axes_handle", None)
    if axes is None:
        raise ConfigError(
            f"{where}: robotarium_instance must have a figure (construct it with "
            "show_figure=True); it has no axes"
        )
    return axes


def _arena_size(robotarium) -> tuple[float, float]:
    b = np.asarray(getattr(robotarium, "boundaries", [-1.6, -1.0, 3.2, 2.0]), dtype=float)
    return float(b[2]), float(b[3])  # V1 layout [x0, y0, width, height]


def determine_marker_size(robotarium_instance, marker_size_meters):
    """``scatter`` size (points²) of a marker ``marker_size_meters`` [m] across on the arena.

    Uses the axes' data → display scale along x and the figure dpi (1 pt = dpi/72 px); rps
    approximates with the display coordinate of the point (width, height) instead.
    """
    where = "determine_marker_size"
    size = _gain(where, "marker_size_meters", marker_size_meters, positive=False)
    axes = _axes_of(where, robotarium_instance)
    width, _ = _arena_size(robotarium_instance)
    x0, x1 = axes.transData.transform(np.array([[0.0, 0.0], [width, 0.0]]))[:, 0]
    px_per_m = (x1 - x0) / width
    pts = size * px_per_m * 72.0 / axes.figure.dpi
    return pts**2


def determine_font_size(robotarium_instance, font_height_meters):
    """Font size [pt] whose height is ``font_height_meters`` [m] on the arena.

    Axes window height [px] / arena height [m] × the height, converted px → pt (rps V1 divides
    by the arena *width* and skips the px → pt conversion).
    """
    where = "determine_font_size"
    size = _gain(where, "font_height_meters", font_height_meters, positive=False)
    axes = _axes_of(where, robotarium_instance)
    _, height = _arena_size(robotarium_instance)
    y0, y1 = axes.get_window_extent().get_points()[:, 1]
    return (y1 - y0) / height * size * 72.0 / axes.figure.dpi


# -- V2 names ------------------------------------------------------------------------------------
def _rejection(where, n, spacing, width, height, rng, attempts=10_000):
    """N uniform points in the centred width × height rectangle, pairwise ≥ ``spacing`` apart."""
    gen = _resolve_rng(where, rng)
    if n > width * height / spacing**2:
        raise RangeError(
            f"{where}: cannot place N={n} robots {spacing} m apart in a {width} x {height} m area "
            f"(at most {int(width * height / spacing**2)})"
        )
    pts = np.empty((2, 0))
    for _ in range(attempts):
        p = (_uniform01(gen, 2) - 0.5) * np.array([width, height])
        if pts.shape[1] == 0 or np.min(np.hypot(*(pts - p[:, None]))) >= spacing:
            pts = np.hstack((pts, p[:, None]))
            if pts.shape[1] == n:
                return pts, gen
    raise RangeError(
        f"{where}: no placement of N={n} robots {spacing} m apart found in {attempts} draws"
    )


def _random_positions(where, N, spacing, width, height, rng):
    """Validated arguments, then :func:`_rejection`: ``((2, N) points, the generator used)``."""
    n = _count(where, "N", N, low=1)
    return _rejection(
        where,
        n,
        _gain(where, "spacing", spacing),
        _gain(where, "width", width),
        _gain(where, "height", height),
        rng,
    )


def generate_random_positions(N, spacing=0.5, width=3.0, height=1.8, *, rng=None):
    """V2: N uniform points (rejection sampling, 10 000 draws) pairwise ≥ ``spacing`` [m] apart.

    Returns
    -------
    (2, N) float array
    """
    return _random_positions("generate_random_positions", N, spacing, width, height, rng)[0]


def generate_random_poses(N, spacing=0.5, width=3.0, height=1.8, *, rng=None):
    """V2: :func:`generate_random_positions` plus headings uniform in [−π, π).

    Returns
    -------
    (3, N) float array
    """
    pts, gen = _random_positions("generate_random_poses", N, spacing, width, height, rng)
    return np.vstack((pts, _uniform01(gen, pts.shape[1]) * 2 * np.pi - np.pi))


_CHARGER_X = np.linspace(-1.545, 1.545, 11)
_CHARGER_Y = 0.945


def generate_initial_poses(N, width=3.0, height=1.0):
    """V2 charger poses: 22 slots, 11 evenly spaced x in [−1.545, 1.545] m on the rows
    y = −0.945 m (heading +π/2) and y = +0.945 m (heading −π/2); bottom row first.

    ``width`` and ``height`` are accepted for V2's signature; the slots are fixed.

    Returns
    -------
    (3, N) float array
    """
    where = "generate_initial_poses"
    n = _count(where, "N", N, low=1, high=2 * _CHARGER_X.size)
    _gain(where, "width", width)
    _gain(where, "height", height)
    x = np.concatenate((_CHARGER_X, _CHARGER_X))
    y = np.repeat([-_CHARGER_Y, _CHARGER_Y], _CHARGER_X.size)
    th = np.repeat([np.pi / 2, -np.pi / 2], _CHARGER_X.size)
    return np.vstack((x, y, th))[:, :n].copy()


def create_at_pose(position_error=0.05, rotation_error=0.2):
    """V2 pose checker factory.

    Returns
    -------
    at_pose(states (3, N), poses (3, N)) -> (all_done: bool, done (N,) bool)
    """
    pe = _gain("create_at_pose", "position_error", position_error, positive=False)
    re = _gain("create_at_pose", "rotation_error", rotation_error, positive=False)

    def at_pose_check(states, poses):
        done = _done_mask("at_pose", states, poses, pe, re)
        return bool(np.all(done)), done

    return at_pose_check


def create_at_position(position_error=0.05):
    """V2 position checker factory.

    Returns
    -------
    at_position(states (2 or 3, N), points (2, N)) -> (all_done: bool, done (N,) bool)
    """
    pe = _gain("create_at_position", "position_error", position_error, positive=False)

    def at_position_check(states, points):
        # V2 accepts any states with at least the two position rows ((2, N) or (3, N)).
        st = np.asarray(states)
        if st.ndim == 2 and st.shape[0] == 2:
            states = np.vstack((st, np.zeros((1, st.shape[1]))))
        done = _position_mask("at_position", states, points, pe)
        return bool(np.all(done)), done

    return at_position_check


def rotation_matrix(theta):
    """V2: homogeneous planar rotations, (3, 3, N) with R[:2, :2, k] = R(θ_k), R[2, 2, k] = 1."""
    th = np.atleast_1d(_rows("rotation_matrix", "theta", np.atleast_1d(theta)[None, :], 1)[0])
    c, s = np.cos(th), np.sin(th)
    R = np.zeros((3, 3, th.size))
    R[0, 0], R[0, 1], R[1, 0], R[1, 1], R[2, 2] = c, -s, s, c, 1.0
    return R


def unique_filename(file_name):
    """V2: ``file_name`` with a timestamp appended and the ``.npy`` suffix (nothing is written)."""
    if not isinstance(file_name, (str, Path)) or not str(file_name):
        raise ConfigError(f"unique_filename: file_name must be a non-empty path, got {file_name!r}")
    stamp = time.strftime("%Y%m%d_%H%M%S") + f"_{time.time_ns() % 1_000_000_000:09d}"
    return f"{file_name}_{stamp}.npy"
