"""One simulation step's problem, built apart from the method that solves it.

The step driver (:mod:`qpcom.driver`) evaluates the task stack at the current posture,
clamps each task error to the step size and hands every method the same
:class:`StepProblem`; a method returns a :class:`StepSolution`. A comparison of methods
therefore compares methods, not plumbing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["StepProblem", "StepSolution", "FROZEN", "AT_LOWER", "AT_UPPER"]

AT_LOWER = -1
AT_UPPER = 1
FROZEN = 2  # the paper's CIC: frozen where it stands, short of its limit


@dataclass
class StepProblem:
    """The linearised task stack at posture ``q``.

    Attributes
    ----------
    q : (n,) current posture [rad].
    lower, upper : (n,) joint limits [rad], ``+-inf`` allowed.
    jacobians : list of (m_k, n) task Jacobians, first = highest priority.
    targets : list of (m_k,) desired task displacements ``Δx_k`` (already clamped).
    weights : list of float, task weights for the weighted formulation.
    posture : (n,) joint-space task ``Δz``, or ``None``.
    damping : λ >= 0 of the damped least-squares pseudo-inverse / Tikhonov term.
    rank_tol : relative rank threshold of the SVDs.
    max_joint_step : bound on ``|Δθ_i|`` [rad] (``inf`` for none).
    cascade : ``"optimal"`` or ``"printed"``.
    """

    q: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    jacobians: list
    targets: list
    weights: list
    posture: np.ndarray | None
    damping: float
    rank_tol: float
    max_joint_step: float = np.inf
    cascade: str = "optimal"

    @property
    def n(self) -> int:
        return self.q.shape[0]

    @property
    def lb(self) -> np.ndarray:
        """Lower bound on the step: ``max(lower - q, -max_joint_step)``."""
        return np.maximum(self.lower - self.q, -self.max_joint_step)

    @property
    def ub(self) -> np.ndarray:
        """Upper bound on the step: ``min(upper - q, max_joint_step)``."""
        return np.minimum(self.upper - self.q, self.max_joint_step)


@dataclass
class StepSolution:
    """A method's answer to a :class:`StepProblem`.

    Attributes
    ----------
    dq : (n,) joint step [rad]; ``q + dq`` is inside the limits.
    passes : number of inner solves (CIC passes, or QP solves).
    clamped : (n,) int, per joint ``-1`` ended at its lower limit, ``+1`` at its upper,
        ``2`` frozen short of it (paper CIC), ``0`` free.
    ok : False when the method could not solve the step (then ``info`` says why).
    info : method-specific details (solver status, residuals, times).
    """

    dq: np.ndarray
    passes: int = 1
    clamped: np.ndarray | None = None
    ok: bool = True
    info: dict = field(default_factory=dict)
