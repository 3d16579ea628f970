"""One simulation step's problem, built apart from the method that solves it.

The step driver (:mod:`qpcom.driver`) evaluates the task stack at the current posture,
clamps each task error to the step size and hands every method the same
:class:`StepProblem`; a method returns a :class:`StepSolution`. A comparison of methods
therefore compares methods, not plumbing.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["StepProblem", "StepSolution", "FROZEN", "AT_LOWER", "AT_UPPER"]

AT_LOWER = -1
AT_UPPER = 1
FROZEN = 2  # the paper's CIC: frozen where it stands, short of its limit


class StepProblem:
    """The linearised task stack at posture ``q``: what every method solves in one step.

    Parameters
    ----------
    q : (n,) array
        Current posture [rad].
    lower, upper : (n,) arrays
        Joint limits [rad], ``±inf`` allowed.
    jacobians : list of (m_k, n) arrays
        Task Jacobians, first = highest priority [task units/rad].
    targets : list of (m_k,) arrays
        Desired task displacements ``Δx_k`` (already clamped) [task units].
    weights : list of float
        Task weights for the weighted formulation.
    posture : (n,) array or None
        Joint-space task ``Δz`` [rad], solved last.
    damping : float
        λ >= 0 of the damped least-squares pseudo-inverse / Tikhonov term.
    rank_tol : float
        Relative rank threshold of the SVDs.
    max_joint_step : float
        Bound on ``|Δθ_i|`` [rad] (``inf`` for none).
    cascade : {"optimal", "printed"}
        Cascade form of the pseudo-inverse methods.
    posture_weight : float
        Weight ``w_z`` of the posture term in the weighted formulation (the
        :class:`~qpcom.tasks.PostureTask`'s weight).

    Attributes
    ----------
    lb, ub : (n,) arrays
        The step box ``max(lower - q, -max_joint_step)`` and
        ``min(upper - q, max_joint_step)`` [rad], computed once.
    """

    __slots__ = (
        "q",
        "lower",
        "upper",
        "jacobians",
        "targets",
        "weights",
        "posture",
        "damping",
        "rank_tol",
        "max_joint_step",
        "cascade",
        "posture_weight",
        "lb",
        "ub",
    )

    def __init__(
        self,
        q: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        jacobians: list[np.ndarray],
        targets: list[np.ndarray],
        weights: list[float],
        posture: np.ndarray | None,
        damping: float,
        rank_tol: float,
        max_joint_step: float = math.inf,
        cascade: str = "optimal",
        posture_weight: float = 1.0,
    ):
        self.q = q
        self.lower = lower
        self.upper = upper
        self.jacobians = jacobians
        self.targets = targets
        self.weights = weights
        self.posture = posture
        self.damping = damping
        self.rank_tol = rank_tol
        self.max_joint_step = max_joint_step
        self.cascade = cascade
        self.posture_weight = posture_weight
        lb = lower - q
        ub = upper - q
        if max_joint_step < math.inf:
            lb = np.maximum(lb, -max_joint_step)
            ub = np.minimum(ub, max_joint_step)
        self.lb = lb
        self.ub = ub

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.q.shape[0]

    def __repr__(self) -> str:
        """Sizes of the levels."""
        rows = [J.shape[0] for J in self.jacobians]
        return f"<StepProblem n={self.n} levels={rows} posture={self.posture is not None}>"


class StepSolution:
    """A method's answer to a :class:`StepProblem`.

    Parameters
    ----------
    dq : (n,) array
        Joint step [rad]; ``q + dq`` is inside the limits.
    passes : int
        Number of inner solves (CIC passes, or QP solves).
    clamped : (n,) int array or None
        Per joint ``-1`` ended at its lower limit, ``+1`` at its upper, ``2`` frozen short
        of it (paper CIC), ``0`` free.
    ok : bool
        False when the method could not solve the step (then ``info`` says why).
    info : dict or callable, optional
        Method-specific details (solver status, residuals, times), or a function of no
        arguments that returns them: it is called once, when :attr:`info` is first read
        (a solve reads only its last step's).
    """

    __slots__ = ("dq", "passes", "clamped", "ok", "_info")

    def __init__(
        self,
        dq: np.ndarray,
        passes: int = 1,
        clamped: np.ndarray | None = None,
        ok: bool = True,
        info: dict | Callable[[], dict] | None = None,
    ):
        self.dq = dq
        self.passes = passes
        self.clamped = clamped
        self.ok = ok
        self._info = {} if info is None else info

    @property
    def info(self) -> dict:
        """Method-specific details (built on first reading where a function was given)."""
        info = self._info
        if not isinstance(info, dict):
            info = self._info = info()
        return info

    def __repr__(self) -> str:
        """Show the passes, clamped joints and status."""
        nclamped = 0 if self.clamped is None else int(np.count_nonzero(self.clamped))
        return f"<StepSolution ok={self.ok} passes={self.passes} clamped={nclamped}>"
