"""Validation of user input: each check names the parameter, what was expected and what came."""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from qpcom.errors import InvalidInputError

__all__ = [
    "MAX_COORDINATE",
    "as_float_array",
    "check_coordinates",
    "check_finite_vector",
    "check_positive",
    "check_int",
]

MAX_COORDINATE = 1e100
"""Largest magnitude of a goal's or target's coordinate [task units]. The merit, the error
clamp and the stationarity square distances between such points, and the stationarity
the product of a distance and a Jacobian (a figure's size): at 1e100 these squares stay
finite for any figure up to 1e50 in size (at 1e154 a distance alone overflows)."""


def as_float_array(name: str, value: Any, expected: str = "numbers") -> np.ndarray:
    """Return a float copy of ``value`` (later edits of the caller's array do not reach it).

    Raises
    ------
    InvalidInputError
        For ragged, non-numeric, boolean or complex input, naming ``name`` and ``expected``.
    """
    try:
        raw = np.asarray(value)
        if raw.dtype.kind == "c":
            raise InvalidInputError(f"{name}: expected real numbers, got complex values {value!r}")
        if raw.dtype.kind == "b":  # (True is not a coordinate: a mask passed by mistake)
            raise InvalidInputError(f"{name}: expected {expected}, got booleans {value!r}")
        if raw.dtype.kind not in "iuf":
            raw = raw.astype(float)  # strings of numbers, objects: as numpy reads them
        return np.array(raw, dtype=float)
    except (TypeError, ValueError) as e:
        if isinstance(e, InvalidInputError):
            raise
        raise InvalidInputError(
            f"{name}: expected {expected}, got {type(value).__name__} {value!r}"
        ) from e


def check_finite_vector(name: str, value, size: int | None = None):
    """Return ``value`` as a finite 1-D float array, or raise :class:`InvalidInputError`.

    Parameters
    ----------
    name
        Parameter name used in the message.
    value
        Array-like input.
    size
        Expected length, or ``None`` for any length.
    """
    arr = as_float_array(name, value, "a vector of numbers")
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"shape ({size},)" if size is not None else "a 1-D vector"
        raise InvalidInputError(f"{name}: expected {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise InvalidInputError(f"{name}: expected finite values, got NaN or inf at index {bad}")
    return arr


def check_coordinates(name: str, value, size: int | None = None) -> np.ndarray:
    """:func:`check_finite_vector`, every entry of magnitude at most :data:`MAX_COORDINATE`.

    For goals, targets and radii [task units] (a goal array: its entries, raveled).
    """
    arr = check_finite_vector(name, value, size)
    big = float(np.abs(arr).max(initial=0.0))
    if big > MAX_COORDINATE:
        raise InvalidInputError(
            f"{name}: expected values of magnitude at most {MAX_COORDINATE:g} (the squared "
            f"distances between points must stay finite), got {big:g}"
        )
    return arr


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float after checking it is finite and positive."""
    if isinstance(value, (str, bytes, bool, np.bool_)):
        raise InvalidInputError(f"{name}: expected a number, got {value!r}")
    try:
        v = float(value)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(f"{name}: expected a number, got {value!r}") from e
    ok = math.isfinite(v) and (v >= 0.0 if allow_zero else v > 0.0)
    if not ok:
        want = "a finite number >= 0" if allow_zero else "a finite number > 0"
        raise InvalidInputError(f"{name}: expected {want}, got {value!r}")
    return v


def check_int(name: str, value: int, *, minimum: int = 0) -> int:
    """Return ``value`` as an int after checking it is an integer >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise InvalidInputError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)


def check_real(name: str, value: Any) -> float:
    """Return ``value`` as a float after checking it is one real number (NaN and inf pass).

    Python and numpy numbers and 0-d numeric arrays pass.

    Raises
    ------
    InvalidInputError
        A bool, a string, an array, a complex or anything else that is not one real number.
    """
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value.item()  # a 0-d array of a number
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise InvalidInputError(f"{name}: expected a real number, got {value!r}")
    try:
        return float(value)
    except OverflowError as e:  # an int too large for a float
        raise InvalidInputError(
            f"{name}: expected a number, got an int too large for a float"
        ) from e
