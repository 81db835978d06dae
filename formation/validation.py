"""Input validation helpers shared by every package: clear, named errors instead of deep tracebacks.

Each helper takes the argument's name so the message can say which argument was wrong, what it
was and what was expected.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from formation.errors import NonFiniteError, RangeError, ShapeError, UnknownOptionError

__all__ = [
    "as_array",
    "check_choice",
    "check_int",
    "check_scalar",
    "did_you_mean",
    "reject_unknown",
]


def _describe(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape}"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def as_array(
    name: str,
    value: Any,
    shape: tuple[int | None, ...] | None = None,
    *,
    finite: bool = True,
    dtype: type = float,
) -> np.ndarray:
    """Convert ``value`` to a float array and check its shape (``None`` = any size) and finiteness.

    Raises
    ------
    ShapeError
        If the array does not have ``shape``.
    NonFiniteError
        If ``finite`` and the array contains NaN or infinity.
    """
    if type(value) is np.ndarray and value.dtype == dtype:
        arr = value  # what np.asarray would return, without its call
    else:
        if np.iscomplexobj(value):
            raise ShapeError(f"{name} must be real, got a complex array ({_describe(value)})")
        try:
            arr = np.asarray(value, dtype=dtype)
        except (TypeError, ValueError) as exc:
            raise ShapeError(
                f"{name} must be a numeric array, got {_describe(value)} ({exc})"
            ) from None
    if shape is not None and arr.shape != shape:
        ok = arr.ndim == len(shape) and all(
            want is None or got == want for got, want in zip(arr.shape, shape)
        )
        if not ok:
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ShapeError(f"{name} must have shape {want}, got shape {arr.shape}")
    if finite and arr.size and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteError(
            f"{name} must be finite, got {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}"
        )
    return arr


def check_scalar(
    name: str,
    value: Any,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """Check that ``value`` is a finite real number in the given (closed or open) interval."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise RangeError(f"{name} must be a real number, got {_describe(value)}")
    x = float(value)
    if not np.isfinite(x):
        raise NonFiniteError(f"{name} must be finite, got {x}")
    if low is not None and (x < low or (low_open and x == low)):
        op = ">" if low_open else ">="
        raise RangeError(f"{name} must be {op} {low}, got {x}")
    if high is not None and (x > high or (high_open and x == high)):
        op = "<" if high_open else "<="
        raise RangeError(f"{name} must be {op} {high}, got {x}")
    return x


def check_int(name: str, value: Any, *, low: int | None = None, high: int | None = None) -> int:
    """Check that ``value`` is an integer (not a bool) in ``[low, high]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise RangeError(f"{name} must be an integer, got {_describe(value)}")
    x = int(value)
    if (low is not None and x < low) or (high is not None and x > high):
        lo = "-inf" if low is None else low
        hi = "inf" if high is None else high
        raise RangeError(f"{name} must be an integer in [{lo}, {hi}], got {x}")
    return x


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest choice, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def check_choice(name: str, value: Any, choices: Iterable[str]) -> str:
    """Check that ``value`` is one of ``choices`` (strings)."""
    choices = list(choices)
    if not isinstance(value, str) or value not in choices:
        hint = did_you_mean(value, choices) if isinstance(value, str) else ""
        raise RangeError(
            f"{name} must be one of {', '.join(map(repr, choices))}, got {_describe(value)}{hint}"
        )
    return value


def reject_unknown(where: str, given: Mapping[str, Any] | Iterable[str], allowed: Iterable[str]):
    """Raise :class:`UnknownOptionError` for the first key of ``given`` not in ``allowed``."""
    allowed = list(allowed)
    for key in given:
        if key not in allowed:
            raise UnknownOptionError(
                f"{where}: unknown option {key!r}{did_you_mean(key, allowed)}; "
                f"expected one of {', '.join(sorted(allowed))}"
            )
