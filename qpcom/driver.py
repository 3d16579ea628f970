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
projected Newton step of :mod:`qpcom.methods.newton` applies (one task level, positive-definite
Hessian on the free joints, Armijo decrease along the box projection) it replaces the
method's step, from the second step on; elsewhere the method's step is taken. With
``finish=None`` the result is the raw method's.

The common case (one :class:`~qpcom.tasks.CoMTask`, no posture level, a CIC method) runs
this same loop through :func:`_drive_com`, which does the same floating-point operations
with less per-step overhead (equal to the general loop to the bit; ``fast_path=False``
forces the general loop, the reference).
"""

from __future__ import annotations

import math
import time

import numpy as np

from qpcom.errors import InvalidInputError, UnknownNameError
from qpcom.methods.cic import CIC_VARIANTS, cic_2row, cic_step
from qpcom.methods.newton import (
    negative_curvature_direction,
    newton_direction_from,
    projected_search,
)
from qpcom.methods.pseudoinverse import CASCADES, DEFAULT_RANK_TOL
from qpcom.model import PlanarTree
from qpcom.optimality import LIMIT_ATOL, stationarity_levels
from qpcom.problem import AT_LOWER, AT_UPPER, StepProblem, StepSolution
from qpcom.result import SolveResult, Status
from qpcom.tasks import CoMTask, check_tasks
from qpcom.validation import check_int, check_positive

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
    from qpcom.methods.qp import make_qp_solver  # the QP formulation

    return make_qp_solver(**qp_options)


def _commit(q: np.ndarray, sol: StepSolution, lower, upper, snap=None) -> np.ndarray:
    """``q + dq`` inside the box; joints the method clamped land on their limit exactly.

    ``snap`` is :func:`snap_thresholds` ``(lower, upper)`` (computed here when not given).
    """
    if snap is None:
        snap = snap_thresholds(lower, upper)
    return _commit_step(q, sol.dq, sol.clamped, lower, upper, snap)


def snap_thresholds(lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lower + s, upper - s)`` with ``s = 1e-12 (1 + |limit|)``: a joint clamped at its
    lower (upper) limit that lands at or below (above) the threshold is put on the limit.

    An infinite limit gets an infinite threshold that no finite angle passes: a joint
    without that limit can only have been clamped by the joint step bound.
    """
    with np.errstate(invalid="ignore"):
        return (
            np.where(np.isfinite(lower), lower + 1e-12 * (1.0 + np.abs(lower)), -np.inf),
            np.where(np.isfinite(upper), upper - 1e-12 * (1.0 + np.abs(upper)), np.inf),
        )


def _commit_step(q, dq, clamped, lower, upper, snap) -> np.ndarray:
    """:func:`_commit` on arrays: ``clip(q + dq)`` (``np.clip`` is ``minimum(maximum(·))``),
    then the clamped joints within :func:`snap_thresholds` ``snap`` put on their limit."""
    qn = np.minimum(np.maximum(q + dq, lower), upper)
    c = clamped
    if c is not None and np.count_nonzero(c):
        np.copyto(qn, lower, where=(c == AT_LOWER) & (qn <= snap[0]))
        np.copyto(qn, upper, where=(c == AT_UPPER) & (qn >= snap[1]))
    return qn


def _stationarity_one(J, e, q, lo_atol, hi_atol) -> float:
    """:func:`~qpcom.region.metrics.stationarity_levels` for one level, in fewer operations.

    With ``g = -Jᵀe``, the violation is ``g`` on a free joint, ``min(g, 0)`` at a lower
    limit, ``max(g, 0)`` at an upper limit and 0 on a locked joint (see
    :func:`_stationarity_from`).
    """
    return _stationarity_from(-(e @ J), q <= lo_atol, q >= hi_atol)


def _stationarity_from(g: np.ndarray, at_lo: np.ndarray, at_hi: np.ndarray) -> float:
    """Norm of the projected-gradient violation of ``g`` (n,) given the limit masks:
    ``clip(g, A, B)`` with ``A = 0`` at an upper and ``B = 0`` at a lower limit (else
    ``∓inf``), computed as ``min(g, 0)`` where at a lower and ``max(·, 0)`` where at an
    upper limit (the same values)."""
    if np.count_nonzero(at_lo) or np.count_nonzero(at_hi):
        g = g.copy()
        np.minimum(g, 0.0, out=g, where=at_lo)
        np.maximum(g, 0.0, out=g, where=at_hi)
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


def _drive_com(model, task, q, method, max_step, damping, tol, max_iters, newton_ok,
               safeguard, mjs, rank_tol):  # fmt: skip
    """The driver loop of :func:`solve` for its common case, in fewer operations.

    Scope: one :class:`~qpcom.tasks.CoMTask` level, no posture level, a CIC method. It is
    the general loop of :func:`solve` step for step (the convergence test, the saddle
    escape, the Newton finish and its search, the error clamp, the CIC step of
    :func:`~qpcom.methods.cic.cic_2row`, the commit, the backtracking safeguard), with the same
    floating-point operations on the same numbers, so it returns the same iterates to the
    bit. What it leaves out is plumbing: the :class:`~qpcom.model.Frames`,
    :class:`~qpcom.problem.StepProblem` and :class:`~qpcom.problem.StepSolution` objects,
    the list-of-levels bookkeeping, numpy's Python-level wrappers (``ndarray.dot`` and
    ``ndarray.cumsum`` make the same calls as ``@`` and ``np.cumsum``), the subtree sums
    and Jacobian of rejected trial postures (only their CoM is needed), and the curvature
    outside the free block of the Newton step. ``solve(..., fast_path=False)`` runs the
    general loop (the reference; tested equal).

    Returns ``(q, status, iterations, passes, step_times, newton_steps, info, e, J)``.
    """
    n = model.n
    lower, upper = model.lower, model.upper
    lo_atol, hi_atol = lower + LIMIT_ATOL, upper - LIMIT_ATOL
    snap_lo, snap_hi = snap_thresholds(lower, upper)
    chain = model.is_chain
    anc = model.ancestors
    ancT = anc.T
    a_c = model._a_c
    b0, b1 = float(model.base[0]), float(model.base[1])
    goal = task.goal
    gx, gy = float(goal[0]), float(goal[1])
    deeper, related = model.deeper, model.related
    warm = "bounds" if (method == "cic-active" and damping > 0.0) else None
    box = math.isfinite(mjs)
    backtrack = safeguard == "backtrack"
    count = np.count_nonzero
    exp, minimum, maximum, copyto = np.exp, np.minimum, np.maximum, np.copyto
    perf = time.perf_counter

    # The last posture whose CoM was evaluated: (posture, u, e) (see merit).
    last = [None, None, None]

    def merit(qq) -> float:
        """½|e|² at ``qq`` (the CoM only); keeps ``u`` and ``e`` for the posture accepted."""
        u = a_c * exp(1j * (qq.cumsum() if chain else anc.dot(qq)))
        c = complex(u.sum())
        e = np.array((gx - (b0 + c.real), gy - (b1 + c.imag)))
        last[0], last[1], last[2] = qq, u, e
        return 0.5 * float(e.dot(e))

    def curvature_block(sub, e):
        s = sub.dot(-e)  # T_j · r with r = -e: the curvature is -s at the deeper index

        def block(free):
            if free is None:
                return -s[deeper] if chain else np.where(related, -s[deeper], 0.0)
            idx = deeper[free][:, free]
            if chain:
                return -s[idx]
            return np.where(related[free][:, free], -s[idx], 0.0)

        return block

    merit(q)
    passes: list[int] = []
    step_times: list[float] = []
    newton_steps = 0
    status = Status.MAX_ITERS
    info: dict = {}
    iterations = 0
    with np.errstate(invalid="ignore", divide="ignore"):
        while True:
            # The accepted posture's kinematics: subtree sums and the kinetic Jacobian.
            u, e = last[1], last[2]
            sub = u[::-1].cumsum()[::-1].copy() if chain else ancT @ u  # (complex: not .dot)
            J = np.empty((2, n))
            np.negative(sub.imag, out=J[0])
            J[1] = sub.real
            # The convergence test (_stationarity_one).
            grad = -(e.dot(J))
            at_lo, at_hi = q <= lo_atol, q >= hi_atol
            if tol > 0:
                v = grad
                if count(at_lo) or count(at_hi):
                    v = grad.copy()
                    minimum(v, 0.0, out=v, where=at_lo)
                    maximum(v, 0.0, out=v, where=at_hi)
                if math.sqrt(float(v.dot(v))) <= tol:
                    t0 = perf()
                    escaped = None
                    if newton_ok and iterations < max_iters:
                        escaped = _escape_saddle(task, model, model.frames(q), (e, J), q, merit)
                    if escaped is None:
                        status = Status.CONVERGED
                        break
                    iterations += 1
                    newton_steps += 1
                    passes.append(1)
                    step_times.append(perf() - t0)
                    q = escaped
                    merit(q)
                    continue
            if iterations >= max_iters:
                break
            t0 = perf()
            iterations += 1
            ee = float(e.dot(e))
            f0 = 0.5 * ee
            accepted = None
            if newton_ok and iterations > 1:
                d = newton_direction_from(
                    J, grad, at_lo, at_hi, curvature_block(sub.view(float).reshape(-1, 2), e)
                )
                if d is not None:
                    found = projected_search(merit, q, f0, grad, d, lower, upper)
                    if found is not None:
                        accepted = found[0]
                        newton_steps += 1
                        passes.append(1)
            if accepted is None:
                nrm = math.sqrt(ee)  # np.linalg.norm(e) is sqrt(e.dot(e))
                dx = e * (max_step / nrm) if nrm > max_step else e
                lb = lower - q
                ub = upper - q
                if box:
                    lb = maximum(lb, -mjs)
                    ub = minimum(ub, mjs)
                dq, npass, clamped, limit = cic_2row(J, dx, lb, ub, damping, rank_tol, method, warm)
                passes.append(npass)
                info = {"pass_limit": True} if limit else {}
                # The commit (_commit_step).
                qn = minimum(maximum(q + dq, lower), upper)
                if count(clamped):
                    at = clamped == AT_LOWER
                    if count(at):
                        copyto(qn, lower, where=at & (qn <= snap_lo))
                    at = clamped == AT_UPPER
                    if count(at):
                        copyto(qn, upper, where=at & (qn >= snap_hi))
                if backtrack:
                    fn = merit(qn)
                    halvings = 0
                    slack = 1e-15 * max(f0, 1e-300)
                    if fn > f0 + slack:
                        dq = qn - q  # the committed step, halved from here
                    while fn > f0 + slack and halvings < _MAX_HALVINGS:
                        dq = 0.5 * dq
                        qn = minimum(maximum(q + dq, lower), upper)
                        fn = merit(qn)
                        halvings += 1
                    if fn > f0 + slack:
                        qn = q
                accepted = qn
            step_times.append(perf() - t0)
            if not count(accepted != q):
                if tol > 0:
                    status = Status.STALLED
                    break
            q = accepted
            if last[0] is not q:
                merit(q)
    return q, status, iterations, passes, step_times, newton_steps, info, e, J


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
    fast_path: bool = True,
) -> SolveResult:
    """Drive a task stack to a stationary posture under joint limits.

    Parameters
    ----------
    model : the articulated figure.
    tasks : Task or list of Task, first = highest priority; an optional
        :class:`~qpcom.tasks.PostureTask` last.
    q0 : (n,) start posture [rad], inside the limits.
    method : ``"naive"``, ``"cic"``, ``"cic-clamp"``, ``"cic-active"`` (pseudo-inverse
        methods, :mod:`qpcom.methods.cic`) or ``"qp"`` (:mod:`qpcom.methods.qp`).
    max_step : maximum norm of each task's error per step [task units], > 0.
    damping : λ >= 0 of the damped least-squares pseudo-inverse (0: undamped).
    tol : stationarity at which the solve has converged [length²/rad]; 0 runs all steps.
    max_iters : step budget; 1 performs exactly one step.
    finish : ``"newton"`` (second-order finish, :mod:`qpcom.methods.newton`) or ``None`` (raw).
    safeguard : ``"backtrack"`` or ``None`` (always accept the step, as in the paper).
    cascade : ``"optimal"`` or ``"printed"`` (paper eqs. 9/10) for stacks.
    max_joint_step : bound on each joint's step [rad] (``inf``: none).
    rank_tol : relative rank threshold of the SVDs.
    backend, formulation, tolerance : QP options (``method="qp"`` only): the qpsolvers
        back end, ``"prioritized"`` or ``"weighted"``, and the tolerance preset.
    fast_path : for the common case (one :class:`~qpcom.tasks.CoMTask`, no posture
        level, a CIC method) run the same loop with less per-step overhead
        (:func:`_drive_com`, the same iterates to the bit); ``False`` forces the general
        loop, the reference.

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

    if (
        fast_path
        and method in CIC_VARIANTS
        and posture is None
        and len(levels) == 1
        and type(levels[0]) is CoMTask
    ):
        q, status, iterations, passes, step_times, newton_steps, last_info, e, J = _drive_com(
            model, levels[0], q, method, max_step, damping, tol, max_iters, newton_ok,
            safeguard, mjs, rank_tol,
        )  # fmt: skip
        return _result(
            model, q, status, iterations, method, passes, newton_steps, finish_note,
            [(e, J)], t_start, step_times, last_info, max_step, damping, tol, max_iters,
            finish, safeguard, cascade, mjs, rank_tol, qp_options, backend, formulation,
        )  # fmt: skip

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
    snap = snap_thresholds(lower, upper)
    while True:
        if len(evals) == 1:
            # One level: the gradient g = -Jᵀe and the limit masks serve the convergence
            # test, the Newton direction and its search.
            grad = -(evals[0][0] @ evals[0][1])
            at_lo, at_hi = q <= lo_atol, q >= hi_atol
            stat = [_stationarity_from(grad, at_lo, at_hi)]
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
            curvature = levels[0].curvature(model, frames, -e)
            d = newton_direction_from(
                J,
                grad,
                at_lo,
                at_hi,
                lambda free, C=curvature: C if free is None else C[free][:, free],
            )
            if d is not None:
                found = projected_search(merit, q, f0, grad, d, lower, upper)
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

    return _result(
        model, q, status, iterations, method, passes, newton_steps, finish_note, evals,
        t_start, step_times, last_info, max_step, damping, tol, max_iters, finish,
        safeguard, cascade, mjs, rank_tol, qp_options, backend, formulation,
    )  # fmt: skip


def _result(
    model, q, status, iterations, method, passes, newton_steps, finish_note, evals,
    t_start, step_times, last_info, max_step, damping, tol, max_iters, finish,
    safeguard, cascade, mjs, rank_tol, qp_options, backend, formulation,
) -> SolveResult:  # fmt: skip
    """The :class:`SolveResult` of a finished solve (``evals``: final ``(e, J)`` per level)."""
    lower, upper = model.lower, model.upper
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
