"""Input checks shared by the utility modules (clear named errors, never ``assert``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from formation.errors import RangeError, ShapeError
from formation.validation import as_array, check_int, check_scalar


def _gain(where: str, name: str, value: Any, *, positive: bool = True) -> float:
    """A finite real number, > 0 (``positive``) or >= 0."""
    return check_scalar(f"{where}: {name}", value, low=0.0, low_open=positive)


def _real(where: str, name: str, value: Any, **bounds) -> float:
    return check_scalar(f"{where}: {name}", value, **bounds)


def _count(where: str, name: str, value: Any, low: int = 0, high: int | None = None) -> int:
    return check_int(f"{where}: {name}", value, low=low, high=high)


_F64 = np.dtype(float)


def _rows(where: str, name: str, value: Any, rows: int) -> np.ndarray:
    """A finite ``(rows, N)`` float array (a copy is never made unless needed).

    A finite float64 ndarray of that shape is returned as it is (what ``as_array`` returns
    for it) without ``as_array``'s general path; anything else goes through ``as_array``,
    which converts it or raises the named error.
    """
    if (
        type(value) is np.ndarray
        and value.dtype is _F64
        and value.ndim == 2
        and value.shape[0] == rows
        and np.isfinite(value).all()
    ):
        return value
    return as_array(f"{where}: {name}", value, (rows, None))


def _same_columns(where: str, a_name: str, a: np.ndarray, b_name: str, b: np.ndarray) -> None:
    if a.shape[1] != b.shape[1]:
        raise ShapeError(
            f"{where}: {a_name} and {b_name} must have the same number of columns (robots), got "
            f"{a_name} of shape {a.shape} and {b_name} of shape {b.shape}"
        )


def _boundary(where: str, value: Any) -> np.ndarray:
    """``boundary_points`` = [x_min, x_max, y_min, y_max] with x_min < x_max, y_min < y_max."""
    b = as_array(f"{where}: boundary_points", value, (4,))
    if not (b[0] < b[1] and b[2] < b[3]):
        raise ShapeError(
            f"{where}: boundary_points must be [x_min, x_max, y_min, y_max] with x_min < x_max "
            f"and y_min < y_max, got {b.tolist()}"
        )
    return b.copy()


def _resolve_rng(where: str, rng: Any):
    """The generator to draw from: ``rng`` if given, else NumPy's legacy global state.

    Falling back to the global ``RandomState`` (as rps does) keeps scripts written for rps
    reproducible under ``np.random.seed`` (``harness run --seed``); new code should pass ``rng``.
    """
    if rng is None:
        return np.random.random_sample.__self__
    if isinstance(rng, (np.random.Generator, np.random.RandomState)):
        return rng
    raise RangeError(
        f"{where}: rng must be a numpy.random.Generator or RandomState, got {type(rng).__name__}"
    )
