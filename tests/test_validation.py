import numpy as np
import pytest

from formation.errors import (
    HarnessError,
    NonFiniteError,
    RangeError,
    ShapeError,
    UnknownOptionError,
)
from formation.validation import as_array, check_choice, check_int, check_scalar, reject_unknown


def test_as_array_accepts_and_copies_shape():
    arr = as_array("P", [[0, 1, 2], [3, 4, 5]], (2, None))
    assert arr.shape == (2, 3) and arr.dtype == float


def test_as_array_wrong_shape_names_argument():
    with pytest.raises(ShapeError, match=r"P must have shape \(2, any\), got shape \(3, 3\)"):
        as_array("P", np.zeros((3, 3)), (2, None))


def test_as_array_nan_is_named():
    with pytest.raises(NonFiniteError, match=r"V must be finite, got nan at index \(1, 0\)"):
        as_array("V", [[0.0], [np.nan]], (2, None))


def test_errors_are_builtin_subclasses():
    assert issubclass(ShapeError, ValueError) and issubclass(ShapeError, HarnessError)
    assert issubclass(UnknownOptionError, TypeError)


def test_scalar_and_int_ranges():
    assert check_scalar("k", 2, low=0, low_open=True) == 2.0
    with pytest.raises(RangeError, match="k must be > 0, got 0.0"):
        check_scalar("k", 0.0, low=0, low_open=True)
    with pytest.raises(RangeError, match="must be a real number"):
        check_scalar("k", "1")
    with pytest.raises(RangeError, match=r"N must be an integer in \[0, 50\], got 51"):
        check_int("N", 51, low=0, high=50)
    with pytest.raises(RangeError, match="must be an integer"):
        check_int("N", True)


def test_choice_and_unknown_keys_suggest_closest():
    with pytest.raises(RangeError, match="did you mean 'piqp'"):
        check_choice("solver", "piqq", ["piqp", "daqp"])
    with pytest.raises(UnknownOptionError, match="option 'phisics'.*did you mean 'physics'"):
        reject_unknown("Robotarium", {"phisics": True}, ["physics", "noise"])
