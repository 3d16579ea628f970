"""Settings as data: the step driver's and the QP layer's, frozen and validated.

:class:`DriverSettings` holds everything the shared step driver (:func:`qpcom.solve`) and
the batched kernel (:func:`qpcom.solve_batch`) do the same way for every method: the
error clamp, damping, convergence tolerance, step budget, second-order finish,
safeguard, cascade form, joint step bound and rank threshold. :class:`QPOptions` holds
what only ``method="qp"`` reads. Both are recorded in every result.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from qpcom.errors import InvalidInputError, UnknownNameError
from qpcom.validation import check_int, check_positive

__all__ = [
    "CASCADES",
    "FINISHES",
    "FORMULATIONS",
    "SAFEGUARDS",
    "TOLERANCE_PRESETS",
    "DriverSettings",
    "QPOptions",
    "check_option_names",
]

FINISHES = ("newton", None)
SAFEGUARDS = ("backtrack", None)
CASCADES = ("optimal", "printed")
FORMULATIONS = ("prioritized", "weighted", "hierarchical")
TOLERANCE_PRESETS = ("default", "high", "raw")


def _choice(name: str, value: object, valid: tuple) -> None:
    if value not in valid:
        raise UnknownNameError(name, value, [str(v) for v in valid])


@dataclass(frozen=True)
class DriverSettings:
    """What the step driver does the same way for every method.

    Parameters
    ----------
    max_step : float
        Largest norm of each task's error per step [task units], > 0: the paper's
        small-movement hypothesis (the error clamp). It shapes the method's steps; the
        second-order finish steps on the error itself (``finish=None``: every step is
        the method's).
    damping : float
        λ >= 0 of the damped least-squares pseudo-inverse and of the QPs' Tikhonov term
        [task units]; 0 is undamped.
    tol : float
        Stationarity (:mod:`qpcom.optimality`) at which a solve has converged
        [task units²/rad], >= 0; 0 runs every step of the budget.
    max_iters : int
        Step budget, >= 1.
    finish : {"newton", None}
        The second-order finish (:mod:`qpcom.methods.newton`), or ``None`` for the raw
        method.
    safeguard : {"backtrack", None}
        ``"backtrack"`` halves a step until the merit does not increase; ``None``
        accepts every step, as the paper does.
    cascade : {"optimal", "printed"}
        Form of the priority cascade of the pseudo-inverse methods (SPEC section 2).
    max_joint_step : float
        Bound on each joint's step [rad], > 0; ``inf`` for none. Every step keeps it, the
        finish's too.
    rank_tol : float
        Relative threshold under which singular values count as zero, in (0, 1).
    """

    max_step: float = 0.05
    damping: float = 1e-2
    tol: float = 1e-10
    max_iters: int = 500
    finish: str | None = "newton"
    safeguard: str | None = "backtrack"
    cascade: str = "optimal"
    max_joint_step: float = math.inf
    rank_tol: float = 1e-12

    def __post_init__(self) -> None:
        """Validate every field; raise a :class:`~qpcom.errors.QpcomError` naming it."""
        set_ = object.__setattr__
        set_(self, "max_step", check_positive("max_step", self.max_step))
        set_(self, "damping", check_positive("damping", self.damping, allow_zero=True))
        set_(self, "tol", check_positive("tol", self.tol, allow_zero=True))
        set_(self, "max_iters", check_int("max_iters", self.max_iters, minimum=1))
        set_(self, "rank_tol", check_positive("rank_tol", self.rank_tol))
        if not self.rank_tol < 1.0:  # (relative to the largest singular value: 1 drops all)
            raise InvalidInputError(f"rank_tol: expected a number in (0, 1), got {self.rank_tol!r}")
        _choice("finish", self.finish, FINISHES)
        _choice("safeguard", self.safeguard, SAFEGUARDS)
        _choice("cascade", self.cascade, CASCADES)
        try:
            if isinstance(self.max_joint_step, (str, bytes, bool)):
                raise TypeError  # (as every other number of the settings)
            mjs = float(self.max_joint_step)
        except (TypeError, ValueError) as e:
            raise InvalidInputError(
                f"max_joint_step: expected a number > 0 or inf, got {self.max_joint_step!r}"
            ) from e
        if not mjs > 0:
            raise InvalidInputError(
                f"max_joint_step: expected a number > 0 or inf, got {self.max_joint_step!r}"
            )
        set_(self, "max_joint_step", mjs)

    @classmethod
    def merged(cls, settings: DriverSettings | None, options: dict[str, Any]) -> DriverSettings:
        """Return ``settings`` (defaults where ``None``) with its fields in ``options`` set.

        Raises
        ------
        InvalidInputError
            ``settings`` is not a :class:`DriverSettings`, or a field value is invalid.
        """
        base = cls() if settings is None else settings
        if not isinstance(base, cls):
            raise InvalidInputError(f"settings: expected a DriverSettings, got {base!r}")
        return base.replace(**options) if options else base

    def replace(self, **changes: Any) -> DriverSettings:
        """Return a copy with ``changes`` applied (and validated)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """Return the settings as a plain dictionary (for reports and JSON)."""
        return asdict(self)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Return the field names: the keywords :func:`qpcom.solve` accepts for them."""
        return tuple(f.name for f in fields(cls))


def check_option_names(options: dict[str, Any], valid: tuple[str, ...], caller: str) -> None:
    """Raise :class:`InvalidInputError` naming the first keyword of ``options`` not in ``valid``."""
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise InvalidInputError(
            f"{unknown[0]}: not a setting of {caller}; expected one of {', '.join(valid)}"
        )


@dataclass(frozen=True)
class QPOptions:
    """What only ``method="qp"`` reads.

    Parameters
    ----------
    backend : str or None
        A QP back end (``"proxsuite"``, ``"osqp"``, ``"daqp"``, or ``"qpsolvers:NAME"``
        for any solver qpsolvers knows); ``None`` picks the default.
    formulation : {"prioritized", "weighted", "hierarchical"}
        Lexicographic levels in null-space bases, one weighted QP, or DAQP's
        hierarchical mode (SPEC section 3).
    tolerance : {"default", "high", "raw"}
        The back end's tolerance preset.
    """

    backend: str | None = None
    formulation: str = "prioritized"
    tolerance: str = "default"

    def __post_init__(self) -> None:
        """Validate the names (whether the back end is installed is checked on use)."""
        if self.backend is not None and not isinstance(self.backend, str):
            raise InvalidInputError(
                f"backend: expected a back-end name or None, got {self.backend!r}"
            )
        _choice("formulation", self.formulation, FORMULATIONS)
        _choice("tolerance", self.tolerance, TOLERANCE_PRESETS)

    def as_dict(self) -> dict[str, Any]:
        """Return the options as a plain dictionary (for reports and JSON)."""
        return asdict(self)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """Return the field names: the keywords :func:`qpcom.solve` accepts for them."""
        return tuple(f.name for f in fields(cls))
