"""The step driver shared by every method and every entry point, and :func:`solve`.

One step, for every method alike: evaluate the task errors and Jacobians at ``θ``; stop
if the stationarity (:mod:`qpcom.optimality`) of every task level is at most ``tol``, or
at most the rounding it carries where that is larger
(:func:`~qpcom.optimality.stationarity_floor`: goals kilometres from a 1 m figure);
clamp each task error to norm ``max_step`` (the paper's small-movement hypothesis);
build the :class:`~qpcom.problem.StepProblem`; let the method solve it; optionally
safeguard it; commit ``θ + Δθ``, joints the method clamped put exactly on their limit.

Safeguards are options, off when reproducing the paper (``safeguard=None``):
``"backtrack"`` halves a step until the merit does not increase, starting from twice
the fraction it accepted at the previous step (at most the whole step), and the solve
stalls when no halving is accepted. The merit is ``½|e|²`` for one task level and, for a stack,
the exact penalty ``½|e_K|² + ρ Σ_{k<K} |e_k|`` with ``ρ = 10 |e_K|`` fixed for the step,
so a lower level never buys its progress with a higher level's error; the weighted QP's
raw steps (soft priorities) are judged by the sum it weighs, ``½ Σ_k w_k |e_k|²``.

The finish (``finish="newton"``, the default) is the same for every method. For one task
level, wherever the projected Newton step of :mod:`qpcom.methods.newton` applies
(positive-definite Hessian on the free joints, Armijo decrease along the box projection)
it replaces the method's step, from the second step on. For a stack, the SQP step of
:mod:`qpcom.methods.sqp` (the last level minimised on the manifold the higher levels
hold, lexicographically below a level out of reach) replaces it from the first step on,
and the stack's convergence test is that module's lexicographic stationarity. A posture
level is the last level of the finish's stack (a single task with a posture level is a
stack there): it is minimised on the manifold the task levels hold, and the convergence
test counts it (not on a spatial figure without second derivatives,
:attr:`~qpcom.robot.RobotModel.analytic_curvature`, where the finish takes no step). Where the
finish finds no acceptable step, the method's own step is taken. A first-order
stationary point that is a maximum or a saddle is left along its direction of negative
curvature instead of being reported as converged. The finish's steps keep the joint step
bound ``max_joint_step`` (its directions are scaled to it before their searches, and a
restored SQP trial beyond it is refused); the error clamp ``max_step`` shapes the
method's steps only (a second-order step is taken on the error itself). With
``finish=None`` the result is the raw method's.
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any

import numpy as np

from qpcom.errors import InvalidInputError, QpcomWarning, UnknownNameError
from qpcom.methods import METHODS, StepSolver, step_solver
from qpcom.methods.newton import (
    MAX_JOINT_TURN,
    bounded,
    escape_saddle,
    newton_direction_from,
    projected_search,
)
from qpcom.methods.newton import MAX_JOINTS as NEWTON_MAX_JOINTS
from qpcom.methods.sqp import classify_stack, stack_finish_step, stack_stationarity
from qpcom.model import KinematicModel, check_model
from qpcom.optimality import (
    LIMIT_ATOL,
    gradient_stationarity,
    stationarity_floor,
    stationarity_levels,
)
from qpcom.problem import AT_LOWER, AT_UPPER, StepProblem, StepSolution
from qpcom.result import SolveResult, Status
from qpcom.robot import REANCHOR_ANGLE, RobotModel
from qpcom.settings import DriverSettings, QPOptions, check_option_names
from qpcom.tasks import PostureTask, Task, check_tasks

__all__ = ["METHODS", "solve", "settings_from", "finish_scope", "snap_thresholds", "commit_step"]

BACKTRACK_HALVINGS = 30
"""Halvings of a step the backtracking safeguard tries before the solve stalls."""
BACKTRACK_SLACK = 1e-15
"""Relative increase of the merit that backtracking treats as rounding."""
SNAP_RTOL = 1e-12
"""A joint clamped at a limit and within ``SNAP_RTOL (1 + |limit|)`` of it is put on it."""


def settings_from(
    method: str,
    settings: DriverSettings | None,
    qp: QPOptions | None,
    options: dict[str, Any],
) -> tuple[DriverSettings, QPOptions | None]:
    """Validate the settings of a solve given by its keywords.

    Parameters
    ----------
    method : str
        One of :data:`METHODS`.
    settings, qp : DriverSettings, QPOptions or None
        Settings objects (defaults where ``None``).
    options : dict
        Keywords: :class:`~qpcom.settings.DriverSettings` fields override ``settings``,
        :class:`~qpcom.settings.QPOptions` fields override ``qp``.

    Returns
    -------
    (DriverSettings, QPOptions or None)
        The QP options are ``None`` for a method other than ``"qp"``.

    Raises
    ------
    InvalidInputError
        An unknown keyword, or QP options given to a pseudo-inverse method.
    """
    if method not in METHODS:
        raise UnknownNameError("method", method, METHODS)
    driver_keys = DriverSettings.names()
    qp_keys = QPOptions.names()
    check_option_names(options, driver_keys + qp_keys, "solve")
    s = DriverSettings.merged(settings, {k: v for k, v in options.items() if k in driver_keys})
    given_qp = {k: v for k, v in options.items() if k in qp_keys}
    if method != "qp":
        # A QP option at its default value (``backend=None``) says nothing: callers that
        # forward every option may pass it. Any other value is a mistake worth naming.
        defaults = QPOptions().as_dict()
        given_qp = {k: v for k, v in given_qp.items() if v != defaults[k]}
        if qp is not None or given_qp:
            name = next(iter(given_qp), "qp")
            raise InvalidInputError(
                f"{name}: only used with method='qp', got {name}="
                f"{given_qp.get(name, qp)!r} with method={method!r}"
            )
        return s, None
    q = QPOptions() if qp is None else qp
    if not isinstance(q, QPOptions):
        raise InvalidInputError(f"qp: expected a QPOptions, got {q!r}")
    if given_qp:
        q = QPOptions(**{**q.as_dict(), **given_qp})
    return s, q


def snap_thresholds(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Snap thresholds ``(lower + s, upper - s)``, ``s = SNAP_RTOL (1 + |limit|)``.

    A joint clamped at its lower (upper) limit that lands at or below (above) its
    threshold is put on the limit. An infinite limit gets an infinite threshold that no
    finite angle passes: a joint without that limit can only have been clamped by the
    joint step bound.
    """
    with np.errstate(invalid="ignore"):
        return (
            np.where(np.isfinite(lower), lower + SNAP_RTOL * (1.0 + np.abs(lower)), -np.inf),
            np.where(np.isfinite(upper), upper - SNAP_RTOL * (1.0 + np.abs(upper)), np.inf),
        )


def commit_step(
    q: np.ndarray,
    dq: np.ndarray,
    clamped: np.ndarray | None,
    lower: np.ndarray,
    upper: np.ndarray,
    snap: tuple[np.ndarray, np.ndarray] | None,
) -> np.ndarray:
    """Commit a step: ``clip(q + dq)``, the clamped joints put on their limit.

    A joint the method clamped that lands within the ``snap`` thresholds of its limit is
    put exactly on it (see :func:`snap_thresholds`). ``snap=None`` says that the step box
    is the joint limits (no joint step bound), so every clamped joint is at its limit
    (within rounding) and is put on it. Returns the new posture (n,) [rad].
    """
    qn = np.minimum(np.maximum(q + dq, lower), upper)
    if clamped is not None and np.count_nonzero(clamped):
        if snap is None:
            np.copyto(qn, lower, where=clamped == AT_LOWER)
            np.copyto(qn, upper, where=clamped == AT_UPPER)
        else:
            np.copyto(qn, lower, where=(clamped == AT_LOWER) & (qn <= snap[0]))
            np.copyto(qn, upper, where=(clamped == AT_UPPER) & (qn >= snap[1]))
    return qn


def finish_scope(finish: str | None, levels: int, n: int) -> tuple[str | None, bool]:
    """Whether the second-order finish applies, and what the result records about it.

    Parameters
    ----------
    finish : {"newton", None}
        The setting.
    levels : int
        Task levels of the stack (the posture level not counted).
    n : int
        Joints of the figure.

    Returns
    -------
    (str or None, bool)
        ``finish`` itself where the finish applies (or is off), else a sentence saying
        why not; and whether it applies. Above :data:`~qpcom.methods.newton.MAX_JOINTS`
        joints a :class:`~qpcom.errors.QpcomWarning` says so too.
    """
    if finish != "newton":
        return finish, False
    if n > NEWTON_MAX_JOINTS:
        note = (
            f"newton not applied: {n} joints > {NEWTON_MAX_JOINTS} (its dense factorisation "
            "costs O(n³) a step); the method's own steps were taken"
        )
        warnings.warn(note, QpcomWarning, stacklevel=4)
        return note, False
    return finish, True


class _Evaluator:
    """The task stack at one posture at a time: errors first, Jacobians on demand.

    The merit of a trial posture needs only its errors; the posture a step accepts then
    reuses its :class:`~qpcom.kinematics.Frames` and errors.
    """

    __slots__ = ("model", "levels", "q", "frames", "errors", "penalty", "weights")

    def __init__(
        self,
        model: KinematicModel,
        levels: list[Task],
        q: np.ndarray,
        weights: list[float] | None = None,
    ):
        self.model = model
        self.levels = levels
        self.q = q
        self.frames = model.frames(q)
        self.errors = [t.error(model, self.frames) for t in levels]
        self.penalty = 0.0  # exact-penalty weight of the higher levels, set each step
        self.weights = weights  # soft priorities: the weighted sum instead of the penalty

    def at(self, q: np.ndarray) -> list[np.ndarray]:
        """Task errors at ``q`` (kept for the next call with the same array)."""
        if q is not self.q:
            fr = self.model.frames(q)
            self.q, self.frames = q, fr
            self.errors = [t.error(self.model, fr) for t in self.levels]
        return self.errors

    def merit(self, q: np.ndarray) -> float:
        """Return the merit at ``q``.

        ``½|e|²`` for one level; for a stack ``½|e_K|² + ρ Σ_{k<K} |e_k|``, or with soft
        priorities (the weighted QP) the objective it weighs, ``½ Σ_k w_k |e_k|²``.
        """
        if q is not self.q:
            fr = self.model.frames(q)
            self.q, self.frames = q, fr
            self.errors = [t.error(self.model, fr) for t in self.levels]
        errors = self.errors
        if self.weights is not None:
            return 0.5 * sum(w * float(e.dot(e)) for w, e in zip(self.weights, errors))
        e = errors[-1]
        value = 0.5 * float(e.dot(e))
        if len(errors) > 1:
            for h in errors[:-1]:
                value += self.penalty * math.sqrt(float(h.dot(h)))
        return value


def solve(
    model: KinematicModel,
    tasks: Task | list[Task],
    q0: Any,
    method: str = "cic-active",
    *,
    settings: DriverSettings | None = None,
    qp: QPOptions | None = None,
    **options: Any,
) -> SolveResult:
    """Drive a task stack to a stationary posture under joint limits.

    Parameters
    ----------
    model : PlanarTree
        The articulated figure.
    tasks : Task or list of Task
        The priority stack, first = highest; an optional
        :class:`~qpcom.tasks.PostureTask` last.
    q0 : (n,) array-like
        Start posture [rad], inside the limits.
    method : str
        ``"naive"``, ``"cic"``, ``"cic-clamp"``, ``"cic-active"`` (pseudo-inverse
        methods, :mod:`qpcom.methods.cic`) or ``"qp"`` (:mod:`qpcom.methods.qp`).
    settings : DriverSettings, optional
        The driver settings (defaults where ``None``).
    qp : QPOptions, optional
        Back end, formulation and tolerance preset for ``method="qp"``.
    **options
        Any :class:`~qpcom.settings.DriverSettings` field (``max_step``, ``damping``,
        ``tol``, ``max_iters``, ``finish``, ``safeguard``, ``cascade``,
        ``max_joint_step``, ``rank_tol``) or :class:`~qpcom.settings.QPOptions` field
        (``backend``, ``formulation``, ``tolerance``), overriding ``settings`` / ``qp``.

    Returns
    -------
    SolveResult
        The final posture, its status, iterations, passes, errors, stationarity,
        timings, and the settings used.
    """
    t_start = time.perf_counter()
    s, qp_options = settings_from(method, settings, qp, options)
    check_model(model)
    if isinstance(model, RobotModel) and model.turn_from_anchor(q0, "q0") > REANCHOR_ANGLE:
        # The chart centred near the start (it ends at π). What the caller gave in the old
        # chart's coordinates (a start, a rest posture of nv numbers) goes over as
        # configurations first.
        q0 = model.configuration(model.check_posture(q0, "q0"))
        if isinstance(tasks, (list, tuple)):
            tasks = [t.in_configuration(model) if isinstance(t, PostureTask) else t for t in tasks]
        model = model.reanchored(q0)
    levels, posture = check_tasks(model, tasks)
    q = model.check_posture(q0, "q0", within_limits=True)
    step, qp_used = step_solver(method, qp_options)
    return _drive(model, levels, posture, q, method, step, s, qp_used, t_start)


def _drive(
    model: KinematicModel,
    levels: list[Task],
    posture: PostureTask | None,
    q: np.ndarray,
    method: str,
    solve_step: StepSolver,
    s: DriverSettings,
    qp: QPOptions | None,
    t_start: float,
) -> SolveResult:
    """Run the step loop of :func:`solve` (see the module docstring)."""
    lower, upper = model.lower, model.upper
    lo_atol, hi_atol = lower + LIMIT_ATOL, upper - LIMIT_ATOL
    # With no joint step bound every clamp is at a joint limit: no thresholds needed.
    snap = snap_thresholds(lower, upper) if math.isfinite(s.max_joint_step) else None
    single = len(levels) == 1
    finish_note, newton_ok = finish_scope(s.finish, len(levels), model.n)
    weights = [t.weight for t in levels]
    # The finish works on the whole stack, a posture level last: it is minimised on the
    # manifold the task levels hold (a single task with a posture level is a stack there).
    # Not on a figure without second derivatives: there the finish takes no step, and the
    # method's steps (judged by the task levels' merit) would leave the posture unmoved.
    curved = not isinstance(model, RobotModel) or model.analytic_curvature
    finish_levels = levels if posture is None or not curved else [*levels, posture]
    stacked = newton_ok and len(finish_levels) > 1

    def finish_terms(errors, jacobians, frames):
        """Return the finish's errors and Jacobians: the task levels', then the posture's."""
        if posture is None:
            return errors, jacobians
        return (
            [*errors, posture.error(model, frames)],
            [*jacobians, posture.jacobian(model, frames)],
        )

    def stack_levels_stationarity(jacobians, errors, q, frames):
        """Return the stationarity per task level.

        SPEC 7's (the higher levels' multipliers); with the finish, its lexicographic
        form, which also covers higher levels out of reach, classified with the test's
        tolerance (``tol``, or the rounding floor where larger).
        """
        if stacked:
            f_errors, f_jacobians = finish_terms(errors, jacobians, frames)
            eff = max(tol, stationarity_floor(f_jacobians, f_errors)) if tol > 0 else tol
            return stack_stationarity(model, finish_levels, q, eff)[: len(levels)]
        return stationarity_levels(jacobians, errors, q, lower, upper)

    tol, max_step, backtrack = s.tol, s.max_step, s.safeguard == "backtrack"
    finish_step = min(s.max_joint_step, MAX_JOINT_TURN)  # the finish's joint step bound
    max_step2 = max_step * max_step
    # The weighted QP trades the levels by their weights: its steps are judged by the sum
    # it weighs, not by the exact penalty that keeps a higher level first.
    soft = not single and qp is not None and qp.formulation == "weighted"
    ev = _Evaluator(model, levels, q, weights if soft else None)
    merit = ev.merit
    count = np.count_nonzero
    perf = time.perf_counter

    passes: list[int] = []
    step_times: list[float] = []
    alpha = 1.0  # the fraction of the method's step the safeguard last accepted
    newton_steps = 0
    status = Status.MAX_ITERS
    last: StepSolution | None = None  # the last method step (its info goes on the record)
    iterations = 0
    errors = ev.at(q)
    # A stack records each level's error norm after every step (``SolveResult.level_errors``):
    # a higher level that drifts is on the record, never silent.
    history: list[list[float]] | None = None if single else [_norms(errors)]
    while True:
        t0 = perf()  # a step's time is its whole iteration, the Jacobians and test included
        frames = ev.frames
        jacobians = [t.jacobian(model, frames) for t in levels]
        if single and (newton_ok or tol > 0):
            # The gradient g = -Jᵀe and the limit masks serve the convergence test, the
            # Newton direction and its search (with tol = 0 and no finish, nothing).
            at_lo, at_hi = q <= lo_atol, q >= hi_atol
            grad = -errors[0].dot(jacobians[0])
        classified = None  # a stack's levels classified at q, for the test and the step
        if stacked:
            f_errors, f_jacobians = finish_terms(errors, jacobians, frames)
        # The test's tolerance: tol, or the stationarity rounding leaves where that is
        # larger (goals kilometres away from a metre-sized figure).
        eff_tol = tol
        if tol > 0:
            if stacked:
                eff_tol = max(tol, stationarity_floor(f_jacobians, f_errors))
                classified = classify_stack(model, finish_levels, q, frames, f_errors,
                                            f_jacobians, eff_tol, LIMIT_ATOL, lower,
                                            upper)  # fmt: skip
                stat = max(classified.stationarity)
            elif single:
                stat = gradient_stationarity(grad, at_lo, at_hi)
                if stat > tol:
                    eff_tol = max(tol, stationarity_floor(jacobians, errors))
            else:  # (up to the first level above the tolerance: the test needs no more)
                eff_tol = max(tol, stationarity_floor(jacobians, errors))
                stat = max(stationarity_levels(jacobians, errors, q, lower, upper,
                                               stop_above=eff_tol))  # fmt: skip
        if tol > 0 and stat <= eff_tol:
            escaped = None
            if newton_ok and iterations < s.max_iters:
                if stacked:
                    out = stack_finish_step(model, finish_levels, q, frames, f_errors,
                                            f_jacobians, lower, upper, eff_tol, escape=True,
                                            classified=classified,
                                            max_joint_step=finish_step)  # fmt: skip
                    escaped = None if out is None else out[0]
                else:
                    curvature = levels[0].curvature(model, frames, -errors[0])
                    if curvature is not None:
                        escaped = escape_saddle(merit, q, jacobians[0], curvature, grad,
                                                lower, upper, LIMIT_ATOL,
                                                finish_step)  # fmt: skip
            if escaped is None:
                status = Status.CONVERGED
                break
            iterations += 1
            newton_steps += 1
            passes.append(1)
            q = escaped
            errors = ev.at(q)  # (the next posture's errors are part of the step)
            step_times.append(perf() - t0)
            if history is not None:
                history.append(_norms(errors))
            continue
        if iterations >= s.max_iters:
            break
        iterations += 1
        sq = [float(e.dot(e)) for e in errors]  # for the merit, the penalty, the clamp
        f0 = 0.5 * sq[-1]
        moved = False  # known to have moved (a strict decrease of the merit)
        if soft:
            f0 = 0.5 * sum(w * x for w, x in zip(weights, sq))
        elif not single:
            # ρ above the higher levels' multipliers: moving the lower level can never pay
            # for a higher one.
            ev.penalty = 10.0 * max(math.sqrt(sq[-1]), 1e-12)
            f0 += ev.penalty * sum(map(math.sqrt, sq[:-1]))
        accepted = None
        if stacked:
            # The stack's finish (SQP on the manifold the higher levels hold), from the
            # first step on; where it finds no acceptable step, the method's own step.
            out = stack_finish_step(model, finish_levels, q, frames, f_errors, f_jacobians,
                                    lower, upper, eff_tol, classified=classified,
                                    max_joint_step=finish_step)  # fmt: skip
            if out is not None:
                accepted = out[0]
                newton_steps += 1
                passes.append(1)
        elif newton_ok and iterations > 1:
            curvature = levels[0].curvature(model, frames, -errors[0])
            if curvature is not None:
                d = newton_direction_from(
                    jacobians[0],
                    grad,
                    at_lo,
                    at_hi,
                    lambda free, C=curvature: C if free is None else C[free][:, free],
                )
                if d is not None:
                    d = bounded(d, q, lower, upper, finish_step)
                    found = projected_search(merit, q, f0, grad, d, lower, upper)
                    if found is not None:
                        accepted = found[0]
                        moved = found[1] < f0
                        newton_steps += 1
                        passes.append(1)
        if accepted is None:
            problem = StepProblem(
                q,
                lower,
                upper,
                jacobians,
                [e * (max_step / math.sqrt(x)) if x > max_step2 else e for e, x in zip(errors, sq)],
                weights,
                None if posture is None else posture.error(model, frames),
                s.damping,
                s.rank_tol,
                s.max_joint_step,
                s.cascade,
                1.0 if posture is None else posture.weight,
            )
            sol = solve_step(problem)
            passes.append(sol.passes)
            last = sol
            if not sol.ok:
                status = Status.FAILED
                step_times.append(perf() - t0)
                break
            qn = commit_step(q, sol.dq, sol.clamped, lower, upper, snap)
            if backtrack:
                # The first fraction tried is twice the last one accepted (at most 1):
                # where the raw steps creep, the halvings are not paid again every step.
                alpha = min(1.0, 2.0 * alpha)
                dq = None  # the committed step, its fractions tried from here
                if alpha < 1.0:
                    dq = alpha * (qn - q)
                    qn = np.minimum(np.maximum(q + dq, lower), upper)
                fn = merit(qn)
                slack = BACKTRACK_SLACK * max(f0, 1e-300)
                if fn > f0 + slack:
                    if dq is None:
                        dq = qn - q
                    for _ in range(BACKTRACK_HALVINGS):
                        dq = 0.5 * dq
                        alpha *= 0.5
                        qn = np.minimum(np.maximum(q + dq, lower), upper)
                        fn = merit(qn)
                        if fn <= f0 + slack:
                            break
                    else:
                        qn = q
                moved = fn < f0
            accepted = qn
        if tol > 0 and not moved and not count(accepted != q):
            step_times.append(perf() - t0)
            status = Status.STALLED
            break
        q = accepted
        errors = ev.at(q)  # (free where the safeguard evaluated it already)
        step_times.append(perf() - t0)
        if history is not None:
            history.append(_norms(errors))

    jacobians = [t.jacobian(model, ev.frames) for t in levels]
    stat_levels = stack_levels_stationarity(jacobians, errors, q, ev.frames)
    settings_record = s.as_dict()
    if qp is not None:
        settings_record["qp"] = qp.as_dict()
    return SolveResult(
        q=model.configuration(q),
        status=status,
        iterations=iterations,
        method=method,
        passes=np.asarray(passes, dtype=int),
        newton_steps=newton_steps,
        finish=finish_note,
        limits=model.limit_state(q, LIMIT_ATOL),
        errors=list(errors),
        stationarity=stat_levels,
        seconds=time.perf_counter() - t_start,
        step_seconds=np.asarray(step_times),
        settings=settings_record,
        joint_names=model.names,
        backend=qp.backend if qp is not None else None,
        formulation=qp.formulation if qp is not None else None,
        info={} if last is None else last.info,
        level_errors=(np.asarray(history) if history is not None else np.zeros((0, len(levels)))),
    )


def _norms(errors: list[np.ndarray]) -> list[float]:
    """Return the Euclidean norm of each level's error."""
    return [math.sqrt(float(e.dot(e))) for e in errors]
