"""The result of a solve: posture, status, iteration counts, limits, errors, timings."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

__all__ = ["Status", "SolveResult"]


class Status(str, Enum):
    """How a solve ended."""

    CONVERGED = "converged"  # stationarity <= tol (or <= its rounding floor, if larger)
    MAX_ITERS = "max_iters"  # the iteration budget ran out first
    STALLED = "stalled"  # the step vanished (or no step was accepted) at a non-stationary point
    FAILED = "failed"  # a method could not solve a step (e.g. a QP solver failure)

    def __str__(self) -> str:
        """Return the status's name."""
        return self.value


@dataclass
class SolveResult:
    """Everything a solve produced.

    Attributes
    ----------
    q : (n,) final posture [rad].
    status : :class:`Status`.
    iterations : steps taken (each one simulation step of the driver).
    method, backend, formulation : what solved the steps (backend/formulation for QPs).
    passes : (iterations,) int, inner solves per step: CIC passes; for ``qp``, back-end
        solves (0 where the previous step's active set gave a certified step).
    newton_steps : how many of the steps were second-order finish steps.
    finish : ``"newton"``, ``None``, or a sentence saying why the finish did not apply.
    limits : (n,) int, -1 / +1 for a joint ending at its lower / upper limit, else 0.
    errors : per task level, the final error ``x* - x`` (unclamped).
    stationarity : per task level, the measure of :mod:`qpcom.region.metrics` at ``q``.
    seconds : wall time of the whole solve; step_seconds : (iterations,) wall time of
        each step's whole iteration: its Jacobians, the convergence test, the step, the
        safeguard's merit evaluations and the next posture's errors [s].
    settings : the driver settings used (step size, damping, tolerances, ...).
    info : method-specific details (e.g. QP residuals, solver status) of the last step.
    level_errors : (steps + 1, K) for a stack of K task levels: each level's error norm
        at the start and after every committed step (a stalled last attempt commits
        nothing); empty for one level. :attr:`drift` reads it.
    """

    q: np.ndarray
    status: Status
    iterations: int
    method: str
    passes: np.ndarray
    newton_steps: int
    finish: str | None
    limits: np.ndarray
    errors: list
    stationarity: list
    seconds: float
    step_seconds: np.ndarray
    settings: dict
    joint_names: tuple = ()
    backend: str | None = None
    formulation: str | None = None
    info: dict = field(default_factory=dict)
    level_errors: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def drift(self) -> list[float]:
        """Per task level above the last: how far its error norm rose above its start value.

        ``max_t |e_h(t)| - |e_h(0)|`` over the steps (0 when it never rose); empty for a
        single level. A satisfiable higher level that the method let go shows here.
        """
        h = self.level_errors
        if h.shape[0] == 0 or h.shape[1] < 2:
            return []
        return [float(max(0.0, v)) for v in (h[:, :-1].max(axis=0) - h[0, :-1])]

    @property
    def converged(self) -> bool:
        """Whether the solve converged.

        Its stationarity is at most ``tol``, or at most the rounding it carries where that
        is larger (:func:`~qpcom.optimality.stationarity_floor`: far goals).
        """
        return self.status is Status.CONVERGED

    @property
    def error_norms(self) -> list[float]:
        """Euclidean norm of each level's final error."""
        return [float(np.linalg.norm(e)) for e in self.errors]

    @property
    def max_stationarity(self) -> float:
        """The largest stationarity over the task levels."""
        return max(self.stationarity) if self.stationarity else 0.0

    @property
    def at_limits(self) -> dict[str, str]:
        """Joints that ended at a limit, by name: ``{"q1": "Max", ...}`` (the paper's names)."""
        return {
            self.joint_names[i] if self.joint_names else f"q{i + 1}": ("Min" if s < 0 else "Max")
            for i, s in enumerate(self.limits)
            if s != 0
        }

    def __repr__(self) -> str:
        """Status, method, iterations, stationarity, errors, drift of held levels, limits."""
        drift = self.drift
        shown = f" drift={[f'{x:.3g}' for x in drift]}" if drift and max(drift) > 1e-12 else ""
        return (
            f"<SolveResult {self.status.value} method={self.method} iterations={self.iterations} "
            f"stationarity={self.max_stationarity:.2e} errors={[f'{x:.3g}' for x in self.error_norms]}"
            f"{shown} limits={self.at_limits}>"
        )
