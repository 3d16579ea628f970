"""The step driver shared by every method, and :func:`solve`.

One step: evaluate every task at ``θ``; stop if the stationarity of every task level is
at most ``tol``; clamp each task error to norm ``max_step`` (the paper's small-movement
hypothesis); build the :class:`~qpcom.problem.StepProblem`; let the method solve it;
optionally safeguard it; commit ``θ + Δθ``.

Safeguards are options, off when reproducing the paper (``safeguard=None``):
``"backtrack"`` halves a step until the merit does not increase, and declares a stall when
no halving is accepted. The merit is ``½|e|²`` for one task level and, for a stack, the
exact penalty ``½|e_K|² + ρ Σ_{k<K} |e_k|`` with ``ρ = 10 |e_K|`` fixed for the step, so a
lower level never buys its progress with a higher level's error.

The finish (``finish="newton"``, the default) is the same for every method. A first-order
stationary point that is a maximum or saddle of the task error (negative curvature on the
free joints, e.g. the stretched arm pointing away from a goal behind it) is left along its
direction of negative curvature instead of being reported as converged. Wherever the
projected Newton step of :mod:`qpcom.newton` applies (one task level, positive-definite
Hessian on the free joints, Armijo decrease along the box projection) it replaces the
method's step, from the second step on; elsewhere the method's step is taken. With
``finish=None`` the result is the raw method's.
"""

from __future__ import annotations

import math
import time

import numpy as np

from .cic import CIC_VARIANTS, cic_step
from .errors import InvalidInputError, UnknownNameError, check_int, check_positive
from .metrics import LIMIT_ATOL, stationarity_levels
from .model import PlanarTree
from .newton import negative_curvature_direction, newton_direction, projected_search
from .problem import AT_LOWER, AT_UPPER, StepProblem, StepSolution
from .pseudoinverse import CASCADES, DEFAULT_RANK_TOL
from .result import SolveResult, Status
from .tasks import check_tasks

__all__ = ["solve", "METHODS", "FINISHES", "SAFEGUARDS", "DEFAULTS"]

METHODS = CIC_VARIANTS + ("qp",)
FINISHES = ("newton", None)
SAFEGUARDS = ("backtrack", None)

DEFAULTS = {
    "max_step": 0.05,
    "damping": 1e-2,
    "tol": 1e-10,
    "max_iters": 500,
    "max_joint_step": math.inf,
    "rank_tol": DEFAULT_RANK_TOL,
}
_MAX_HALVINGS = 30
_ESCAPE_RTOL = 1e-10  # an escape from a saddle must lower the merit visibly


def _clamp(e: np.ndarray, max_norm: float) -> np.ndarray:
    nrm = float(np.linalg.norm(e))
    return e * (max_norm / nrm) if nrm > max_norm else e


def _method_solver(method: str, qp_options: dict):
    if method in CIC_VARIANTS:
        # Joints on a bound of the step box (at a joint limit) warm-start cic-active's
        # active set clamped there (only the pass count changes; see cic_step).

        def step(problem: StepProblem) -> StepSolution:
            return cic_step(problem, method, warm_start="bounds")

        return step
    from .qp import make_qp_solver  # the QP formulation

    return make_qp_solver(**qp_options)


def _commit(q: np.ndarray, sol: StepSolution, lower, upper, snap=None) -> np.ndarray:
    """``q + dq`` inside the box; joints the method clamped land on their limit exactly.

    ``snap`` is ``(1e-12 (1 + |lower|), 1e-12 (1 + |upper|))``, the distance under which a
    clamped joint is put on its limit (computed here when not given).
    """
    qn = np.clip(q + sol.dq, lower, upper)
    c = sol.clamped
    if c is not None and c.any():
        if snap is None:
            snap = (1e-12 * (1.0 + np.abs(lower)), 1e-12 * (1.0 + np.abs(upper)))
        lo = (c == AT_LOWER) & (np.abs(qn - lower) <= snap[0])
        hi = (c == AT_UPPER) & (np.abs(qn - upper) <= snap[1])
        qn[lo] = lower[lo]
        qn[hi] = upper[hi]
    return qn


def _stationarity_one(J, e, q, lo_atol, hi_atol) -> float:
    """:func:`~qpcom.metrics.stationarity_levels` for one level, in fewer operations.

    With ``g = -Jᵀe``, the violation is ``g`` on a free joint, ``min(g, 0)`` at a lower
    limit, ``max(g, 0)`` at an upper limit and 0 on a locked joint: ``clip(g, A, B)`` with
    ``A = 0`` at an upper and ``B = 0`` at a lower limit (else ``∓inf``).
    """
    g = -(e @ J)
    at_lo = q <= lo_atol
    at_hi = q >= hi_atol
    if at_lo.any() or at_hi.any():
        g = np.clip(g, np.where(at_hi, 0.0, -np.inf), np.where(at_lo, 0.0, np.inf))
    return math.sqrt(float(g @ g))


def _escape_saddle(task, model, frames, evaluated, q, merit):
    """From a first-order stationary point that is not a minimum, a posture with lower
    merit along the direction of most negative curvature (projected on the box), or
    ``None`` at a local minimum."""
    e, J = evaluated
    d = negative_curvature_direction(
        J, task.curvature(model, frames, -e), q, model.lower, model.upper, LIMIT_ATOL, -(J.T @ e)
    )
    if d is None:
        return None
    f0 = merit(q)
    alpha = 0.5
    for _ in range(_MAX_HALVINGS):
        qn = np.clip(q + alpha * d, model.lower, model.upper)
        if merit(qn) < f0 - _ESCAPE_RTOL * max(f0, 1e-300):
            return qn
        alpha *= 0.5
    return None


def solve(
    model: PlanarTree,
    tasks,
    q0,
    method: str = "cic-active",
    *,
    max_step: float = DEFAULTS["max_step"],
    damping: float = DEFAULTS["damping"],
    tol: float = DEFAULTS["tol"],
    max_iters: int = DEFAULTS["max_iters"],
    finish: str | None = "newton",
    safeguard: str | None = "backtrack",
    cascade: str = "optimal",
    max_joint_step: float = DEFAULTS["max_joint_step"],
    rank_tol: float = DEFAULTS["rank_tol"],
    backend: str | None = None,
    formulation: str = "prioritized",
    tolerance: str = "default",
) -> SolveResult:
    """Drive a task stack to a stationary posture under joint limits.

    Parameters
    ----------
    model : the articulated figure.
    tasks : Task or list of Task, first = highest priority; an optional
        :class:`~qpcom.tasks.PostureTask` last.
    q0 : (n,) start posture [rad], inside the limits.
    method : ``"naive"``, ``"cic"``, ``"cic-clamp"``, ``"cic-active"`` (pseudo-inverse
        methods, :mod:`qpcom.cic`) or ``"qp"`` (:mod:`qpcom.qp`).
    max_step : maximum norm of each task's error per step [task units], > 0.
    damping : λ >= 0 of the damped least-squares pseudo-inverse (0: undamped).
    tol : stationarity at which the solve has converged [length²/rad]; 0 runs all steps.
    max_iters : step budget; 1 performs exactly one step.
    finish : ``"newton"`` (second-order finish, :mod:`qpcom.newton`) or ``None`` (raw).
    safeguard : ``"backtrack"`` or ``None`` (always accept the step, as in the paper).
    cascade : ``"optimal"`` or ``"printed"`` (paper eqs. 9/10) for stacks.
    max_joint_step : bound on each joint's step [rad] (``inf``: none).
    rank_tol : relative rank threshold of the SVDs.
    backend, formulation, tolerance : QP options (``method="qp"`` only): the qpsolvers
        back end, ``"prioritized"`` or ``"weighted"``, and the tolerance preset.

    Returns
    -------
    SolveResult
    """
    t_start = time.perf_counter()
    if method not in METHODS:
        raise UnknownNameError("method", method, METHODS)
    if finish not in FINISHES:
        raise UnknownNameError("finish", finish, [str(f) for f in FINISHES])
    if safeguard not in SAFEGUARDS:
        raise UnknownNameError("safeguard", safeguard, [str(s) for s in SAFEGUARDS])
    if cascade not in CASCADES:
        raise UnknownNameError("cascade", cascade, CASCADES)
    if method != "qp" and backend is not None:
        raise InvalidInputError(
            f"backend: only used with method='qp', got backend={backend!r} with method={method!r}"
        )
    max_step = check_positive("max_step", max_step)
    damping = check_positive("damping", damping, allow_zero=True)
    tol = check_positive("tol", tol, allow_zero=True)
    max_iters = check_int("max_iters", max_iters, minimum=1)
    rank_tol = check_positive("rank_tol", rank_tol)
    mjs = float(max_joint_step)
    if not mjs > 0:
        raise InvalidInputError(
            f"max_joint_step: expected a number > 0 or inf, got {max_joint_step!r}"
        )
    levels, posture = check_tasks(model, tasks)
    q = model.check_posture(q0, "q0", within_limits=True).copy()
    qp_options = {"backend": backend, "formulation": formulation, "tolerance": tolerance}
    step_solver = _method_solver(method, qp_options)
    lower, upper = model.lower, model.upper

    finish_note = finish
    newton_ok = finish == "newton" and len(levels) == 1
    if finish == "newton" and not newton_ok:
        finish_note = f"newton not applied: {len(levels)} task levels (scope: one level + posture)"

    cache: list = [None, None]  # the last posture evaluated and its (frames, evals)

    def evaluate(qq):
        if cache[0] is qq:  # the merit of an accepted trial posture was just computed
            return cache[1]
        fr = model.frames(qq)
        out = fr, [t.evaluate(model, fr) for t in levels]
        cache[0], cache[1] = qq, out
        return out

    penalty = [0.0]  # exact-penalty weight of the higher levels, set each step

    def merit_of(evals) -> float:
        """½|e|² for one level; for a stack the exact penalty ½|e_K|² + ρ Σ_{k<K} |e_k|."""
        e_last = evals[-1][0]
        value = 0.5 * float(e_last @ e_last)
        for e, _ in evals[:-1]:
            value += penalty[0] * float(np.linalg.norm(e))
        return value

    def merit(qq) -> float:
        return merit_of(evaluate(qq)[1])

    frames, evals = evaluate(q)
    passes: list[int] = []
    step_times: list[float] = []
    newton_steps = 0
    status = Status.MAX_ITERS
    last_info: dict = {}
    iterations = 0
    lo_atol, hi_atol = lower + LIMIT_ATOL, upper - LIMIT_ATOL
    snap = (1e-12 * (1.0 + np.abs(lower)), 1e-12 * (1.0 + np.abs(upper)))
    while True:
        if len(evals) == 1:
            stat = [_stationarity_one(evals[0][1], evals[0][0], q, lo_atol, hi_atol)]
        else:
            stat = stationarity_levels(
                [J for _, J in evals], [e for e, _ in evals], q, lower, upper
            )
        if tol > 0 and max(stat) <= tol:
            t0 = time.perf_counter()
            escaped = None
            if newton_ok and iterations < max_iters:
                escaped = _escape_saddle(levels[0], model, frames, evals[0], q, merit)
            if escaped is None:
                status = Status.CONVERGED
                break
            iterations += 1
            newton_steps += 1
            passes.append(1)
            step_times.append(time.perf_counter() - t0)
            q = escaped
            frames, evals = evaluate(q)
            continue
        if iterations >= max_iters:
            break
        t0 = time.perf_counter()
        iterations += 1
        if len(evals) > 1:
            # ρ above the higher levels' multipliers (|∂½|e_K|²/∂x| <= |e_K| per unit of
            # lever arm ratio): moving the lower level can never pay for a higher one.
            penalty[0] = 10.0 * max(float(np.linalg.norm(evals[-1][0])), 1e-12)
        f0 = merit_of(evals)
        accepted = None
        if newton_ok and iterations > 1:
            e, J = evals[0]
            d = newton_direction(
                J, e, levels[0].curvature(model, frames, -e), q, lower, upper, LIMIT_ATOL
            )
            if d is not None:
                found = projected_search(merit, q, f0, -(J.T @ e), d, lower, upper)
                if found is not None:
                    accepted = found[0]
                    newton_steps += 1
                    passes.append(1)
        if accepted is None:
            problem = StepProblem(
                q=q,
                lower=lower,
                upper=upper,
                jacobians=[J for _, J in evals],
                targets=[_clamp(e, max_step) for e, _ in evals],
                weights=[t.weight for t in levels],
                posture=None if posture is None else posture.evaluate(model, frames)[0],
                damping=damping,
                rank_tol=rank_tol,
                max_joint_step=mjs,
                cascade=cascade,
            )
            sol = step_solver(problem)
            passes.append(sol.passes)
            last_info = sol.info
            if not sol.ok:
                status = Status.FAILED
                step_times.append(time.perf_counter() - t0)
                break
            qn = _commit(q, sol, lower, upper, snap)
            if safeguard == "backtrack":
                dq = qn - q
                fn = merit(qn)
                halvings = 0
                slack = 1e-15 * max(f0, 1e-300)
                while fn > f0 + slack and halvings < _MAX_HALVINGS:
                    dq = 0.5 * dq
                    qn = np.clip(q + dq, lower, upper)
                    fn = merit(qn)
                    halvings += 1
                if fn > f0 + slack:
                    qn = q
            accepted = qn
        step_times.append(time.perf_counter() - t0)
        if not (accepted != q).any():
            if tol > 0:
                status = Status.STALLED
                break
        q = accepted
        frames, evals = evaluate(q)

    stat = stationarity_levels([J for _, J in evals], [e for e, _ in evals], q, lower, upper)
    return SolveResult(
        q=q,
        status=status,
        iterations=iterations,
        method=method,
        passes=np.asarray(passes, dtype=int),
        newton_steps=newton_steps,
        finish=finish_note,
        limits=model.limit_state(q, LIMIT_ATOL),
        errors=[e for e, _ in evals],
        stationarity=stat,
        seconds=time.perf_counter() - t_start,
        step_seconds=np.asarray(step_times),
        settings={
            "max_step": max_step,
            "damping": damping,
            "tol": tol,
            "max_iters": max_iters,
            "finish": finish,
            "safeguard": safeguard,
            "cascade": cascade,
            "max_joint_step": mjs,
            "rank_tol": rank_tol,
            **({"qp": qp_options} if method == "qp" else {}),
        },
        joint_names=model.names,
        backend=backend if method == "qp" else None,
        formulation=formulation if method == "qp" else None,
        info=last_info,
    )
