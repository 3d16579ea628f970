"""The problem a back end solves, its raw answer, and the interface every back end has.

A level of :mod:`qpcom.methods.qp` is the small dense QP::

    minimise   ½ yᵀ H y + gᵀ y            y ∈ R^p
    subject to lo <= C y <= hi            (C = I when ``C is None``: a box on y)

(:class:`LevelQP`, the problem data). A back end returns the primal ``y`` and the
multipliers ``z`` of the rows in the convention ``H y + g + Cᵀ z = 0``, ``z_i < 0`` where
row ``i`` is at ``lo_i`` and ``z_i > 0`` where it is at ``hi_i`` (the convention of
ProxSuite, OSQP and DAQP alike) as a :class:`QPAnswer`, which nothing trusts as it is:
:mod:`qpcom.methods.qp.levels` certifies it against the :class:`LevelQP`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Backend", "LevelQP", "QPAnswer"]


@dataclass(slots=True)
class LevelQP:
    """One level's QP: ``min ½yᵀHy + gᵀy`` s.t. ``lo <= C y <= hi`` (``C=None``: box).

    Problem data, not modified once built (``absmax`` and ``scale`` are computed from it
    at construction).

    Attributes
    ----------
    H : (p, p) symmetric positive semidefinite Hessian.
    g : (p,) linear term.
    C : (r, p) constraint rows, or ``None`` for the box ``lo <= y <= hi`` (then r = p).
    lo, hi : (r,) row bounds, ``±inf`` allowed.
    lsq : ``(J, r, λ, rank_tol)`` when the level is the damped least squares
        ``½|J y - r|² + ½λ²|y|²``, ``H = JᵀJ + λ²I``, ``g = -Jᵀr`` (J: (m, p)), or
        ``None``. Only the exact solves of a box level read it: with two task rows and
        more free unknowns they solve in the task space, with the damped pseudo-inverse.
    absmax : ``(|H|_max, |g|_max)`` (0 for empty arrays).
    scale : ``max(1, |H|_max, |g|_max)``: the size the acceptance thresholds are relative to
        (NaN where ``H`` or ``g`` has a non-finite entry: no answer is then accepted).
    """

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray | None
    lo: np.ndarray
    hi: np.ndarray
    lsq: tuple[np.ndarray, np.ndarray, float, float] | None = None
    absmax: tuple[float, float] = field(init=False, repr=False)
    scale: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Compute ``absmax`` and ``scale``."""
        # (a ufunc reduction: the ndarray method costs a Python wrapper call; the largest
        # entry of a positive semidefinite H is on its diagonal, |H_ij|² <= H_ii H_jj)
        h = float(np.maximum.reduce(self.H.diagonal())) if self.H.size else 0.0
        g = float(np.maximum.reduce(np.abs(self.g))) if self.g.size else 0.0
        self.absmax = (h, g)
        # (NaN where H or g holds a NaN or an inf: the reductions propagate it, and
        # x - x is 0 only for finite x; Python's max would drop a NaN)
        self.scale = max(1.0, h, g) if h - h == 0.0 and g - g == 0.0 else math.nan

    @property
    def p(self) -> int:
        """Number of unknowns."""
        return self.g.shape[0]

    @property
    def rows(self) -> int:
        """Number of constraint rows (``p`` on a box level)."""
        return self.p if self.C is None else self.C.shape[0]

    @property
    def shape_key(self) -> tuple[int, int | None]:
        """``(p, r)``, ``r = None`` on a box level: what a solver workspace depends on."""
        return self.p, None if self.C is None else self.C.shape[0]

    def row_values(self, y: np.ndarray) -> np.ndarray:
        """``C y`` (``y`` itself on a box level), shape (r,)."""
        return y if self.C is None else self.C.dot(y)

    def slacks(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(C y, C y - lo, hi - C y)``, each (r,); a negative slack is a violation."""
        cy = y if self.C is None else self.C.dot(y)
        return cy, cy - self.lo, self.hi - cy


@dataclass(slots=True)
class QPAnswer:
    """A back end's raw answer to a :class:`LevelQP` (or to a whole hierarchy).

    Attributes
    ----------
    y : (p,) primal answer (may hold NaN when the solver returned nothing usable).
    z : (r,) row multipliers in the convention of the module docstring, or ``None``.
    solved : the solver's own verdict.
    status : the solver's status, as text.
    iterations : the solver's iteration count (0 where it reports none).
    seconds : wall time of the call [s].
    code : the solver's numeric exit code, where it has one.
    extra : solver-specific details, for reports.
    """

    y: np.ndarray
    z: np.ndarray | None
    solved: bool
    status: str
    iterations: int = 0
    seconds: float = 0.0
    code: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)


class Backend:
    """A QP solver behind one call shape: ``solve(level) -> QPAnswer``.

    Parameters
    ----------
    settings : the solver's own settings (:func:`qpcom.methods.qp.backends.native_settings`).

    Attributes
    ----------
    name : the registry name (``"proxsuite"``, ``"qpsolvers:quadprog"``, ...).
    solver : the solver's name in the preset tables.
    exact_answers : whether the solver's answers can sit at round-off (an active-set
        solver's): the level's certification then keeps such an answer as it is instead
        of polishing it. First-order solvers (ProxSuite, OSQP) stop at their tolerance.
    warm_starts : whether :meth:`solve` starts from the slot's previous answer (a step
        solver holds one back end for a whole solve, so the previous answer is the same
        level's at the previous step).
    infinity : the solver's stand-in for an infinite bound (bounds beyond it are clipped).
    """

    name = "backend"
    solver = "backend"
    exact_answers = True
    warm_starts = False
    infinity = np.inf

    def __init__(self, settings: dict[str, Any]):
        self.settings = dict(settings)

    def solve(self, level: LevelQP, slot: int = 0) -> QPAnswer:
        """Solve one level QP.

        Parameters
        ----------
        level : the level QP.
        slot : the warm-start slot: the level's index in the step. A back end that warm
            starts keeps its workspace and last answer per slot (and shape), so that the
            calls of one slot are one level of consecutive steps of a solve; the answer
            must not depend on the slot beyond the solver's tolerance.

        Whatever this raises, and an answer of the wrong type or shape, is a failed level
        of :func:`qpcom.methods.qp.levels.solve_level` (never an exception of the step).
        """
        raise NotImplementedError

    @property
    def has_hierarchy(self) -> bool:
        """Whether :meth:`solve_hierarchy` is available (DAQP's hierarchical mode only)."""
        return False

    def solve_hierarchy(
        self,
        A: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        break_points: np.ndarray,
        rho: np.ndarray,
    ) -> QPAnswer:
        """Solve a hierarchical least-distance problem in one call (DAQP's mode only)."""
        raise NotImplementedError(f"backend {self.name!r} has no hierarchical mode")

    def finite(self, v: np.ndarray) -> np.ndarray:
        """``v`` clipped to ``[-infinity, infinity]`` (a new array; NaN kept)."""
        # np.clip's Python wrapper costs twice the two ufuncs (same numbers)
        out = np.maximum(v, -self.infinity)
        return np.minimum(out, self.infinity, out=out)
