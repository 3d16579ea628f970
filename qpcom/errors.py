"""The exceptions qpcom raises, all under one root, :class:`QpcomError`.

Every message names the offending parameter, what was expected and what came, so a
caller can fix the input without reading the source.
"""

from __future__ import annotations

__all__ = [
    "QpcomError",
    "InvalidInputError",
    "UnknownNameError",
    "SolverNotInstalledError",
    "SolverError",
]


class QpcomError(Exception):
    """Root of every exception raised by qpcom."""


class InvalidInputError(QpcomError, ValueError):
    """A parameter has the wrong shape, type or value.

    Also a :class:`ValueError`, so generic callers that catch ``ValueError`` keep working.
    """


class UnknownNameError(QpcomError, KeyError):
    """A name (method, scenario, back end, preset) is not one of the valid ones."""

    def __init__(self, kind: str, name: object, valid: list[str] | tuple[str, ...]):
        self.kind = kind
        self.name = name
        self.valid = tuple(valid)
        super().__init__(f"unknown {kind} {name!r}; expected one of: {', '.join(self.valid)}")

    def __str__(self) -> str:  # KeyError would otherwise print the repr of the message
        return str(self.args[0])


class SolverNotInstalledError(QpcomError, ImportError):
    """A QP back end was requested that is not importable on this machine."""


class SolverError(QpcomError, RuntimeError):
    """A numerical solver failed in a way that cannot be reported as a result status."""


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
    import numpy as np

    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(
            f"{name}: expected a vector of numbers, got {type(value).__name__} {value!r}"
        ) from e
    if arr.ndim != 1 or (size is not None and arr.shape[0] != size):
        want = f"shape ({size},)" if size is not None else "a 1-D vector"
        raise InvalidInputError(f"{name}: expected {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise InvalidInputError(f"{name}: expected finite values, got NaN or inf at index {bad}")
    return arr


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float after checking it is finite and positive."""
    import math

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
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise InvalidInputError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    return int(value)
