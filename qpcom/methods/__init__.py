"""The methods that solve one step of the driver: pseudo-inverse CIC variants and QPs.

:func:`step_solver` turns a method name into ``step(problem: StepProblem) ->
StepSolution``. The QP layer (:mod:`qpcom.methods.qp`) is loaded when it is first asked
for, the way qpsolvers loads its back ends: ``import qpcom`` stays free of scipy and of
every QP solver.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import replace

from qpcom.errors import UnknownNameError
from qpcom.methods.cic import CIC_VARIANTS, CICStepSolver
from qpcom.problem import StepProblem, StepSolution
from qpcom.settings import QPOptions

__all__ = ["METHODS", "StepSolver", "step_solver"]

METHODS = (*CIC_VARIANTS, "qp")

StepSolver = Callable[[StepProblem], StepSolution]


def step_solver(method: str, qp: QPOptions | None = None) -> tuple[StepSolver, QPOptions | None]:
    """Return the step solver of ``method``.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    qp : QPOptions, optional
        Back end, formulation and tolerance preset, for ``method="qp"``.

    Returns
    -------
    (callable, QPOptions or None)
        ``step(problem) -> StepSolution``, and for ``"qp"`` the options with the back end
        that was actually built named (the default resolved). A CIC variant's solver is a
        :class:`~qpcom.methods.cic.CICStepSolver`, one per solve: ``cic-active``'s active
        set is warm-started from the previous step's clamped set (the joints on a bound of
        the step box at the first step); only the pass count changes (see
        :func:`~qpcom.methods.cic.cic_step`).
    """
    if method in CIC_VARIANTS:
        return CICStepSolver(method), None
    if method != "qp":
        raise UnknownNameError("method", method, METHODS)
    qp = QPOptions() if qp is None else qp
    module = importlib.import_module("qpcom.methods.qp")
    solver = module.make_qp_solver(qp.backend, qp.formulation, qp.tolerance)
    return solver, replace(qp, backend=solver.backend.name)
