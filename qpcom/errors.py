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
    "QpcomWarning",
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

    def __str__(self) -> str:
        """Return the message itself (``KeyError`` would print its repr)."""
        return str(self.args[0])


class OptionalDependencyError(QpcomError, ImportError):
    """An optional dependency (an extra such as ``robots``) is needed and not installed."""


class SolverNotInstalledError(OptionalDependencyError):
    """A QP back end was requested that is not importable on this machine."""


class QpcomWarning(UserWarning):
    """Root of every warning qpcom issues (something done differently than asked)."""


class SolverError(QpcomError, RuntimeError):
    """A numerical solver failed in a way that cannot be reported as a result status."""
