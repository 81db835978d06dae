"""V1 ``rps.utilities.misc`` helpers that the V2 API does not have, for V2 exports.

Copied into a V2 export (as ``v1_helpers.py``) when the script imports one of these names; the
export then imports them from here instead of ``rps.utilities.misc``.  Each behaves as the
harness's V1 function of the same name (the rules of PyPI rps 0.0.0), so the exported script
gets the same values on the V2 testbed as in the harness run it was tested with.  Only numpy is
needed; random draws come from numpy's global generator, as in rps (seed it with
``np.random.seed``).

Poses are (3, N) ``[x; y; θ]`` [m, m, rad]; points (2, N) [m].
"""

from __future__ import annotations

import numpy as np

__all__ = ["at_pose", "at_position", "generate_initial_conditions"]


def generate_initial_conditions(N, spacing=0.3, width=3, height=1.8):
    """N random poses on a grid of pitch ``spacing`` [m] centred on the arena's origin.

    The 0.0.0 rule: N distinct cells ``c`` drawn without replacement from ``1 .. nx·ny``
    (``nx = ⌊width/spacing⌋``, ``ny = ⌊height/spacing⌋``; cell 0 is never used), the cell's
    column and row ``(i, j) = divmod(c, ny)``, position ``(i·spacing − width/2,
    j·spacing − height/2)``, heading uniform in [−π, π).

    Raises
    ------
    ValueError
        If ``N`` is not a positive integer or the grid has no more than N cells.
    """
    n = int(N)
    if n != N or n < 1:
        raise ValueError(f"generate_initial_conditions: N must be a positive integer, got {N!r}")
    cols = int(np.floor(width / spacing))
    rows = int(np.floor(height / spacing))
    if cols * rows <= n:
        raise ValueError(
            f"generate_initial_conditions: {cols} x {rows} grid cells of {spacing} m in "
            f"{width} x {height} m cannot hold N = {n} robots (more than N cells needed)"
        )
    cell = np.random.choice(cols * rows, n, replace=False) + 1  # noqa: NPY002 - rps's generator
    column, row = np.divmod(cell, rows)
    out = np.empty((3, n))
    out[0] = column * spacing - width / 2
    out[1] = row * spacing - height / 2
    out[2] = np.random.random_sample(n) * 2 * np.pi - np.pi  # noqa: NPY002
    return out


def _heading_error(a, b):
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    return np.abs(np.arctan2(np.sin(d), np.cos(d)))


def at_pose(states, poses, position_error=0.05, rotation_error=0.2):
    """Indices of the robots within ``position_error`` [m] and ``rotation_error`` [rad].

    Returns ``np.nonzero`` of the mask (a tuple of one index array), as V1 rps.
    """
    states = np.asarray(states, dtype=float)
    poses = np.asarray(poses, dtype=float)
    dist = np.linalg.norm(states[:2] - poses[:2], axis=0)
    rot = _heading_error(states[2], poses[2])
    return np.nonzero((dist <= position_error) & (rot <= rotation_error))


def at_position(states, points, position_error=0.02):
    """Indices of the robots within ``position_error`` [m] of ``points`` (a 1-tuple)."""
    states = np.asarray(states, dtype=float)
    points = np.asarray(points, dtype=float)
    return np.nonzero(np.linalg.norm(states[:2] - points[:2], axis=0) <= position_error)
