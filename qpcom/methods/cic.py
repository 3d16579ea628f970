"""Conditional Inverse Control (paper section 4.2) and its variants: one kernel.

Every variant solves the cascade of :mod:`qpcom.methods.pseudoinverse` on the joints still
free, then looks at the joints whose new value ``θ_i + Δθ_i`` leaves the step box
``[lb_i, ub_i]`` (the joint limits, and the optional joint step bound):

``naive``
    clip those joints to the box, keep the others' solution, no re-solve (paper Fig. 5c).
``cic``
    as printed: freeze each at its current value (``Δθ_i = 0``), zero its column in every
    Jacobian, re-solve; repeat until a pass flags nothing.
``cic-clamp``
    move each exactly to its bound, subtract its contribution ``J[:, i]·Δθ_i`` from every
    level's target, zero its column, re-solve.
``cic-active``
    ``cic-clamp`` plus release: once nothing is violated, a clamped joint whose move back
    inside would lower the remaining residual is released and the step re-solved. For the
    highest level the test is the sign of its multiplier
    ``g_i = ∂/∂Δθ_i (½|J Δθ - Δx|² + ½λ²|Δθ|²) = -J[:, i]·r + λ²Δθ_i``; a lower level
    decides only where the higher ones are indifferent (its gradient corrected by the
    higher levels' least-squares multipliers on the free joints). With one level this is
    a primal active-set method for the box-constrained damped least-squares step: every
    iterate is feasible and the objective decreases, so it terminates.

Where that step is the unique minimiser of a strictly convex problem (``cic-active``, one
task level, no posture level, damping ``λ > 0``), :func:`cic_step` can compute it without
one pass per joint that changes side: Newton passes on the task-space dual (``m``
unknowns for ``m`` task rows) with an exact line search between them
(:func:`_dual_active_set`), each pass the same damped pseudo-inverse of the
column-masked Jacobian as a pass of the loop, so the step is the release phase's to
rounding. Who takes the step depends on the guess of the clamped set (``warm_start``):

* a guess that holds joints off their bound (the previous step's set where the driver
  shortened that step, so its clamped joints stopped short of their limits): the dual
  kernel, from that guess; the loop can only start from joints on their bound;
* otherwise the loop, and the dual kernel from the guess once more than
  :data:`LOOP_CROSSINGS` joints still violate at the loop's second pass (a cascade of
  clamps and releases), or from the clamped set once the release phase is to release
  more than :data:`LOOP_CROSSINGS` joints; with fewer the loop is cheaper.

The loop also stays as the kernel's fall back, and for every step whose answer depends on
the path (the other variants, stacks, a posture level, ``λ = 0``).

Zeroing a column and solving on the remaining joints are the same thing for the task
levels; the reduced solve also keeps the null-space term ``P Δz`` off flagged joints,
which the printed algorithm guarantees by never writing their ``new_θ``. For the common
case of one two-row level (a CoM or effector position task) without a posture level,
each pass is the closed-form 2x2 damped pseudo-inverse
(:func:`~qpcom.methods.pseudoinverse.dls_solve_2row`) of the column-masked Jacobian;
elsewhere it is the SVD cascade on the extracted free columns.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from qpcom.methods.pseudoinverse import cascade, dls_dual_2row, dls_solve_2row
from qpcom.problem import AT_LOWER, AT_UPPER, FROZEN, StepProblem, StepSolution

__all__ = ["CIC_VARIANTS", "CICStepSolver", "MULTIPLIER_RTOL", "SATISFIED_RTOL", "cic_step"]

CIC_VARIANTS = ("naive", "cic", "cic-clamp", "cic-active")

MULTIPLIER_RTOL = 1e-12
"""Relative size (of ``max|J| · max|Δx|``, at least 1) under which a multiplier is zero."""
SATISFIED_RTOL = 1e-3
"""A higher level whose residual is below this fraction of its target counts as met, so a
lower level decides the release (the residual left by damping is not a multiplier)."""
LOOP_CROSSINGS = 3
"""Joints violating at the loop's second pass, and joints its release phase releases, up
to which ``cic-active`` keeps the loop (one pass per joint to clamp or release); above
it the dual kernel takes the step. With at most this many joints the loop takes every
step."""
TIE_RTOL = 64 * np.finfo(float).eps
"""Relative size (of ``1 + max|Jᵀy|``) within which a joint's ``Jᵀy`` sits on its bound."""

PassSolver = Callable[[StepProblem, np.ndarray, np.ndarray, bool], np.ndarray]


def _two_row_pass(
    problem: StepProblem, free: np.ndarray, fixed_dq: np.ndarray, moved: bool
) -> np.ndarray:
    """One pass for one two-row level: ``dls_solve_2row(J · free, Δx - J Δθ_fixed)``."""
    J, dx = problem.jacobians[0], problem.targets[0]
    Jf = J * free  # the columns of the fixed joints zeroed
    if moved:
        return (
            dls_solve_2row(Jf, dx - J.dot(fixed_dq), problem.damping, problem.rank_tol) + fixed_dq
        )
    return dls_solve_2row(Jf, dx, problem.damping, problem.rank_tol)


def _cascade_pass(
    problem: StepProblem, free: np.ndarray, fixed_dq: np.ndarray, moved: bool
) -> np.ndarray:
    """One pass for any stack: the cascade on the free columns.

    The fixed joints' steps are moved into the targets.
    """
    jacobians, targets = problem.jacobians, problem.targets
    fixed = ~free
    shifted = targets
    if moved:
        shifted = [dx - J[:, fixed] @ fixed_dq[fixed] for J, dx in zip(jacobians, targets)]
    dz = None if problem.posture is None else problem.posture[free]
    dq = fixed_dq.copy()
    if free.any():
        dq[free] = cascade(
            problem.cascade,
            [J[:, free] for J in jacobians],
            shifted,
            dz,
            problem.damping,
            problem.rank_tol,
        )
    return dq


def _release_candidate(
    problem: StepProblem,
    dq: np.ndarray,
    clamped: np.ndarray,
    tabu: np.ndarray | None,
    scales: Callable[[int], float],
) -> int:
    """Index of the clamped joint to release, or -1 when the clamped set is consistent.

    Releasing joint ``i`` clamped at ``s_i = ∓1`` (lower / upper) helps by ``s_i g_i``.
    Each level ``k`` decides the joints where its multiplier is above ``scales(k)`` and
    the levels above are indifferent; the most helpful decided joint is released. Joints
    in ``tabu`` (released once already in this step and straight away pushed back out by
    the re-solve) are not candidates.
    """
    jacobians, targets = problem.jacobians, problem.targets
    if len(jacobians) == 1:  # the rule below for one level, in fewer operations
        J, dx = jacobians[0], targets[0]
        gs = (problem.damping**2 * dq - (dx - J.dot(dq)).dot(J)) * clamped
        if tabu is not None:
            gs[tabu] = 0.0
        i = int(gs.argmax())
        return i if gs[i] > 0.0 and gs[i] > scales(0) else -1
    sign = clamped.astype(float)
    if tabu is not None:
        sign[tabu] = 0.0
    undecided = sign != 0.0
    helps = np.zeros(sign.shape[0])
    free = clamped == 0
    for k, (J, dx) in enumerate(zip(jacobians, targets)):
        r = dx - J.dot(dq)
        g = -r.dot(J)
        if k == 0:
            g += problem.damping**2 * dq
        elif free.any():
            Jh = np.vstack(jacobians[:k])
            mu = np.linalg.lstsq(Jh[:, free].T, -g[free], rcond=None)[0]
            g += mu.dot(Jh)
        if k < len(jacobians) - 1 and np.linalg.norm(r) <= SATISFIED_RTOL * np.linalg.norm(dx):
            continue  # this level is met up to its damping: let the next level decide
        decided = undecided & (np.abs(g) > scales(k))
        helps[decided] = (g * sign)[decided]
        undecided &= ~decided
        if not undecided.any():
            break
    i = int(helps.argmax())
    return i if helps[i] > 0.0 else -1


def _advance_to_bound(dq, z, lb, ub, below, above, released, free, fixed_dq, clamped):
    """Feasible move of the release phase from ``dq`` towards the re-solve ``z``.

    ``z`` leaves the box where ``below`` / ``above``; the move stops at the first bound
    met, and the joints meeting it are clamped there (``free``, ``fixed_dq`` and
    ``clamped`` are updated in place). Returns the new step and whether the joint just
    ``released`` was pushed straight back out (a zero-length move blocked by it).
    """
    d = z - dq
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(below, (lb - dq) / d, np.where(above, (ub - dq) / d, np.inf))
    alpha = float(np.clip(ratio.min(), 0.0, 1.0))
    dq = dq + alpha * d
    block = (below | above) & (ratio <= alpha + 1e-15)
    blo, bhi = block & below, block & above
    fixed_dq[blo], fixed_dq[bhi] = lb[blo], ub[bhi]
    dq[blo], dq[bhi] = lb[blo], ub[bhi]
    clamped[blo], clamped[bhi] = AT_LOWER, AT_UPPER
    free &= ~block
    return dq, bool(alpha == 0.0 and block[released])


def _dual_coefficients(
    J: np.ndarray, r: np.ndarray, damping: float, rank_tol: float, closed_form: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Dual coefficients of ``J⁺ r = Jᵀ y`` for a column-masked ``J`` (m, n), λ > 0.

    Returns ``y = Σ_i u_i (u_iᵀ r) / (σ_i² + λ²)`` over ``σ_i > rank_tol · σ₁`` (the step
    of a CIC pass is ``Jᵀ y``) and, where singular values were dropped, the full
    ``(J Jᵀ + λ² I)⁻¹ r``, the scaled residual of that step (else None): the closed form of
    :func:`~qpcom.methods.pseudoinverse.dls_dual_2row` for two rows, else the SVD.
    """
    if closed_form and J.shape[0] == 2:
        y0, y1, z0, z1 = dls_dual_2row(J, r, damping, rank_tol)
        if z0 == 0.0 and z1 == 0.0:
            return np.array((y0, y1)), None
        return np.array((y0, y1)), np.array((y0 + z0, y1 + z1))
    lam2 = damping * damping
    U, s, _ = np.linalg.svd(J, full_matrices=False)
    k = int(np.count_nonzero(s > rank_tol * s[0])) if s.size and s[0] > 0.0 else 0
    Ur = U.T.dot(r)
    y = U[:, :k].dot(Ur[:k] / (s[:k] * s[:k] + lam2))
    if k == J.shape[0]:
        return y, None
    # The dropped directions, and any of R^m outside the span of U, weighted 1/(σ² + λ²).
    full = y + U[:, k:].dot(Ur[k:] / (s[k:] * s[k:] + lam2)) + (r - U.dot(Ur)) / lam2
    return y, full


def _walk(events: list[tuple[float, float]], slope: float, curvature: float) -> float:
    """Root of a continuous non-decreasing piecewise-linear slope from its breakpoints.

    ``slope`` and ``curvature`` are the slope's value and derivative at ``α = 0``;
    ``events`` the sorted ``(α, change of the derivative)`` at the breakpoints.
    """
    start = 0.0
    for a, w in events:
        at = slope + curvature * (a - start)
        if at >= 0.0:
            break
        slope, start, curvature = at, a, curvature + w
    if not curvature > 0.0:  # rounding
        return start
    return start - slope / curvature


def _segment_minimum(
    t: np.ndarray,
    dt: np.ndarray,
    changed: np.ndarray,
    s0: float,
    curvature: float,
    lb: np.ndarray,
    ub: np.ndarray,
) -> float:
    """Exact minimiser ``α`` in ``(0, 1)`` of the dual on the segment from ``y`` to ``y + d``.

    Along ``y + α d`` (``t = Jᵀy``, ``dt = Jᵀd``) the slope of the dual,
    ``φ'(α) = λ² dᵀ(y + α d) - Δxᵀd + Σ_i dt_i clip(t_i + α dt_i, lb_i, ub_i)``, starts at
    ``s0 = φ'(0) < 0``, is continuous and non-decreasing, and is linear between the
    breakpoints where a ``t_i + α dt_i`` meets a bound, with the curvature
    ``a1 + Σ dt_i²`` over the joints inside their box (``a1 = λ²|d|²``): a joint entering
    the box adds its ``dt_i²`` at its breakpoint, one leaving removes it. Here
    ``φ'(1) > 0``, so the root lies in ``(0, 1)``, and on the segment only the ``changed``
    joints (another side at ``α = 1`` than at 0) meet a bound; ``curvature`` is ``a1``
    plus ``dt_i²`` over the other joints inside their box. Their few breakpoints are
    walked in order (:func:`_walk`) until ``φ'`` reaches 0.
    """
    idx = np.flatnonzero(changed)
    events = []
    for ti, di, li, ui in zip(t[idx].tolist(), dt[idx].tolist(), lb[idx].tolist(),
                              ub[idx].tolist()):  # fmt: skip
        if (li < ti or (ti == li and di > 0.0)) and (ti < ui or (ti == ui and di < 0.0)):
            curvature += di * di  # inside its box just after 0
        if di != 0.0:
            w = di * abs(di)  # + dt² entering at lb (dt > 0), leaving at lb (dt < 0)
            a = (li - ti) / di
            if 0.0 < a < 1.0:
                events.append((a, w))
            a = (ui - ti) / di
            if 0.0 < a < 1.0:
                events.append((a, -w))
    events.sort()
    return min(_walk(events, s0, curvature), 1.0)


def _dual_active_set(
    problem: StepProblem,
    lo: np.ndarray,
    hi: np.ndarray,
    closed_form: bool,
    held_bounds: np.ndarray | None,
) -> tuple[StepSolution | None, int]:
    """Exact box-constrained damped least-squares step by Newton steps on the dual.

    The step minimises ``½|J Δθ - Δx|² + ½λ²|Δθ|²`` on ``lb <= Δθ <= ub`` (λ > 0). With
    the scaled residual ``y = (Δx - J Δθ) / λ²`` (m,) its KKT conditions read
    ``Δθ = clip(Jᵀ y, lb, ub)`` and

        F(y) = λ² y + J clip(Jᵀ y, lb, ub) - Δx = 0,

    an ``m``-dimensional piecewise-linear equation (``m`` task rows): ``F`` is the gradient
    of the strictly convex dual ``φ(y) = ½λ²|y|² - Δxᵀy + Σ_i (t_i c_i - ½c_i²)`` with
    ``t = Jᵀ y`` and ``c = clip(t, lb, ub)``. A pass is one semismooth Newton step: with the
    pattern ``lo`` / ``hi`` of the joints held at their bounds (``C``, the others ``F``)
    read off ``t`` (``t_i < lb_i``: lower, ``t_i > ub_i``: upper), the linear piece of
    ``F`` is solved exactly,

        y⁺ = (J_F J_Fᵀ + λ² I)⁻¹ (Δx - J_C b_C),   i.e. Jᵀ y⁺ = J_F⁺ (Δx - J_C b_C),

    the damped pseudo-inverse of the column-masked Jacobian of a pass of the CIC loop. If
    ``t⁺ = Jᵀ y⁺`` has the pattern it was solved with (up to ties within rounding of a
    bound), ``y⁺`` solves ``F = 0`` and ``Δθ = clip(t⁺)``, the pattern being ``clamped``.
    Otherwise the next point is the exact minimiser of ``φ`` on the segment from ``y`` to
    ``y⁺`` (:func:`_segment_minimum`; full Newton steps alone flip-flop between patterns),
    which is ``y⁺`` itself where ``φ`` still decreases there (``φ'(1) <= 0``). ``y⁺ - y`` is
    a descent direction of ``φ`` at ``y`` (``F(y) = H (y - y⁺)`` with
    ``H = J_F J_Fᵀ + λ² I`` positive definite), so ``φ`` decreases from pass to pass.
    Every joint changes side in the same pass, so the pass count does not grow with the
    number of joints that cross. The first pass solves the given pattern (the warm start;
    with no joint held the unconstrained step), its joints held at ``held_bounds``
    (``b_C`` on them, 0 elsewhere; None: all 0); where it does not reproduce itself the
    search starts from its Newton point.

    Returns ``(step, passes)``; the step is None where no descent is left (rounding) or
    after ``2 n + 11`` passes (the first included), and the caller's loop takes the step.
    """
    J, dx = problem.jacobians[0], problem.targets[0]
    lb, ub = problem.lb, problem.ub
    damping, rank_tol = problem.damping, problem.rank_tol
    lam2 = damping * damping
    minimum, maximum = np.minimum, np.maximum
    passes = 1
    held = lo | hi
    dxl = dx.tolist()
    y: list[float] = dxl  # the point of the search, t = Jᵀy and clip(t): set after the
    t = c = dx  # first pass
    limit = passes + 2 * lb.shape[0] + 10
    while True:
        # The pass: the Newton point y⁺ of the pattern and t⁺ = Jᵀy⁺. The pass's t is the
        # CIC pass's step J_F⁺ r on the free joints and Jᵀy⁺ (the held joints'
        # multipliers over λ²) on the held ones; the two differ only where the pass
        # drops a singular value.
        r = dx if held_bounds is None else dx - J.dot(held_bounds)
        y_new, full = _dual_coefficients(J * ~held, r, damping, rank_tol, closed_form)
        t_pass = t_new = y_new.dot(J)
        if full is not None:
            y_new = full
            t_new = full.dot(J)
            t_pass = np.where(held, t_new, t_pass)
        # Settled where the pattern reproduces itself from t (up to ties).
        lo2, hi2 = t_pass < lb, t_pass > ub
        if lo2.tobytes() == lo.tobytes() and hi2.tobytes() == hi.tobytes():
            dq = minimum(maximum(t_pass, lb), ub)  # lb / ub on the held joints
            return StepSolution(dq, passes, np.subtract(hi, lo, dtype=int)), passes
        # Joints that leave their side only by rounding of the bound are ties: held at lb
        # (ub) with t just above (below) it, free with t just outside the box. The first
        # joint that changed rejects most patterns on its own.
        changed = (lo2 != lo) | (hi2 != hi)
        i = int(changed.argmax())
        ti = float(t_pass[i])
        if lo[i]:
            gap_i = ti - float(lb[i])
        elif hi[i]:
            gap_i = float(ub[i]) - ti
        else:
            gap_i = max(float(lb[i]) - ti, ti - float(ub[i]))
        tie = TIE_RTOL * (1.0 + float(np.abs(t_pass).max()))
        if gap_i <= tie:
            gap = np.where(
                lo, t_pass - lb, np.where(hi, ub - t_pass, maximum(lb - t_pass, t_pass - ub))
            )
            if float(gap[changed].max()) <= tie:
                dq = np.where(lo, lb, np.where(hi, ub, minimum(maximum(t_pass, lb), ub)))
                return StepSolution(dq, passes, np.subtract(hi, lo, dtype=int)), passes
        if passes == 1:
            # The search starts from the first pass's Newton point (y as floats: m is small).
            y, t = y_new.tolist(), t_new
            if full is None:  # t is the pass's: its sides are read
                lo, hi = lo2, hi2
            else:
                lo, hi = t < lb, t > ub
        else:
            # The exact minimiser of φ on the segment from y to y⁺ (y⁺ - y descends).
            d = [a - b for a, b in zip(y_new.tolist(), y)]
            dt = t_new - t
            a0 = lam2 * sum(a * b for a, b in zip(d, y)) - sum(a * b for a, b in zip(dxl, d))
            s0 = a0 + float(c.dot(dt))
            if not s0 < 0.0:
                return None, passes  # no descent left: rounding
            a1 = lam2 * sum(a * a for a in d)
            c_new = minimum(maximum(t_new, lb), ub)
            if a0 + a1 + float(c_new.dot(dt)) > 0.0:  # φ'(1) > 0: the root is in (0, 1)
                if full is not None:  # a dropped singular value: the sides of Jᵀy⁺
                    changed = ((t_new < lb) != lo) | ((t_new > ub) != hi)
                inside = ~(held | changed)
                curvature = a1 + float((dt * dt).dot(inside))
                alpha = _segment_minimum(t, dt, changed, s0, curvature, lb, ub)
            else:  # φ decreases all the way to the Newton point
                alpha = 1.0
            y = [a + alpha * b for a, b in zip(y, d)]
            t = t + alpha * dt
            lo, hi = t < lb, t > ub
        if passes >= limit:
            return None, passes
        # The next pattern, read off t, its held joints at their bounds.
        passes += 1
        held = lo | hi
        c = minimum(maximum(t, lb), ub)
        held_bounds = c * held


def cic_step(
    problem: StepProblem,
    variant: str = "cic-active",
    closed_form: bool = True,
    warm_start: np.ndarray | str | None = None,
    dual: bool = True,
) -> StepSolution:
    """Solve one step with a CIC variant (see the module docstring).

    Parameters
    ----------
    problem : StepProblem
        The linearised step.
    variant : str
        One of :data:`CIC_VARIANTS`.
    closed_form : bool
        For one two-row level without a posture level, solve each pass with the
        closed-form 2x2 pseudo-inverse on column-masked Jacobians (the same numbers to
        rounding as the SVD path, which ``False`` forces).
    warm_start : (n,) int array, ``"bounds"`` or None
        A guess of the clamped set (``-1`` / ``+1`` per joint, e.g. the previous step's
        ``clamped``); ``"bounds"`` guesses the joints sitting on a bound of the step box.
        Used only by ``cic-active`` on one level without posture and with damping
        ``λ > 0``, where the step is the unique minimiser of the strictly convex
        box-constrained problem ``½|J Δθ - Δx|² + ½λ²|Δθ|²`` and both kernels correct any
        guess, so only the pass count changes: the dual kernel starts from the whole
        guess (joints with a finite guessed bound) and takes the step at once where the
        guess holds joints off their bound; the loop starts only from the joints on
        their guessed bound. Ignored elsewhere (there the answer depends on the path).
    dual : bool
        Where the step is that minimiser, solve it by Newton passes on the task-space dual
        (:func:`_dual_active_set`); ``False`` forces the CIC loop and its release phase
        (the same step to rounding, in more passes).

    Returns
    -------
    StepSolution
        ``dq`` (n,) [rad] inside the step box, the passes, and ``clamped`` (n,): ``-1`` /
        ``+1`` at the lower / upper bound, ``2`` frozen short of it (``cic``), 0 free;
        ``info["pass_limit"]`` when the release phase hit its pass limit.
    """
    n = problem.q.shape[0]
    lb, ub = problem.lb, problem.ub
    single = len(problem.jacobians) == 1 and problem.posture is None
    convex = variant == "cic-active" and single and problem.damping > 0
    count = np.count_nonzero  # cheaper than ndarray.any() on small arrays
    bounds = None  # the guessed joints' bounds (0 elsewhere), None where all are 0
    switch = convex and dual and n > LOOP_CROSSINGS  # the dual kernel may take the step
    spare = switch  # the kernel still untried (it may take over a long release phase)
    passes = 0
    if convex and isinstance(warm_start, np.ndarray):
        lo, hi = warm_start == AT_LOWER, warm_start == AT_UPPER
        if count(lb[lo]) or count(ub[hi]):  # guessed joints off their bound, or unbounded
            bounds = np.where(lo, lb, np.where(hi, ub, 0.0))
            if not math.isfinite(float(bounds.dot(bounds))):  # a bound that does not exist
                lo, hi = lo & (lb > -math.inf), hi & (ub < math.inf)
                bounds = np.where(lo, lb, np.where(hi, ub, 0.0))
            if not count(bounds):
                bounds = None
            elif switch:
                # Joints held off their bound (a previous step the driver shortened): the
                # loop cannot start from them, the dual kernel does.
                switch = spare = False
                sol, passes = _dual_active_set(problem, lo, hi, closed_form, bounds)
                if sol is not None:
                    return sol
                bounds = None
            lo, hi = lo & (lb == 0.0), hi & (ub == 0.0)  # the loop's: those on their bound
    elif convex and warm_start is not None:  # "bounds"
        lo = lb == 0.0
        hi = (ub == 0.0) & ~lo
    else:
        lo = hi = np.zeros(n, dtype=bool)
    guess_lo, guess_hi = lo, hi  # the guess: joints held at their bound
    solve_free: PassSolver = _cascade_pass
    if closed_form and single and problem.jacobians[0].shape[0] == 2:
        solve_free = _two_row_pass
    fixed_dq = np.zeros(n)  # a joint on its bound (lb or ub == 0) has a zero step
    clamped = hi.astype(int)
    clamped[lo] = AT_LOWER
    free = clamped == 0
    moved = False  # whether a fixed joint has a non-zero step (else no target shift)

    # The CIC loop proper: solve, flag every violating joint, re-solve until none.
    while True:
        passes += 1
        dq = solve_free(problem, free, fixed_dq, moved)
        # A fixed joint's step is its fixed value, inside the box: only free joints violate.
        violating = (dq < lb) | (dq > ub)
        if not count(violating):
            break
        if switch and passes == 2:
            switch = False
            if count(violating) > LOOP_CROSSINGS:
                spare = False
                sol, made = _dual_active_set(problem, guess_lo, guess_hi, closed_form, bounds)
                if sol is not None:
                    sol.passes += passes
                    return sol
                passes += made  # the loop goes on from its second pass
        below = violating & (dq < lb)
        above = violating & ~below
        if variant == "naive":
            clamped[below] = AT_LOWER
            clamped[above] = AT_UPPER
            return StepSolution(np.minimum(np.maximum(dq, lb), ub), passes, clamped)
        free &= ~violating
        if variant == "cic":
            fixed_dq[violating] = 0.0
            clamped[violating] = FROZEN
        else:
            moved = True
            fixed_dq[below] = lb[below]
            fixed_dq[above] = ub[above]
            clamped[below] = AT_LOWER
            clamped[above] = AT_UPPER
    if variant != "cic-active" or not count(clamped):
        return StepSolution(dq, passes, clamped)

    # The release phase: release the clamped joint with the most favourable multiplier
    # and re-solve; a re-solve that leaves the box is cut at the first bound it meets.
    def scales(k: int) -> float:
        """Level ``k``'s multiplier scale (computed only where a release is considered)."""
        J, dx = problem.jacobians[k], problem.targets[k]
        return MULTIPLIER_RTOL * max(1.0, float(abs(J).max()) * float(abs(dx).max()))

    max_passes = passes + 6 * n + 10
    tabu = None
    releases = 0
    while passes < max_passes:
        i = _release_candidate(problem, dq, clamped, tabu, scales)
        if i < 0:
            return StepSolution(dq, passes, clamped)
        releases += 1
        if spare and releases > LOOP_CROSSINGS:
            # A cascade of releases: the dual kernel takes the step from the clamped set.
            spare = False
            held_bounds = fixed_dq if moved else None
            sol, made = _dual_active_set(
                problem, clamped == AT_LOWER, clamped == AT_UPPER, closed_form, held_bounds
            )
            if sol is not None:
                sol.passes += passes
                return sol
            passes += made  # the release phase goes on
        free[i] = True
        clamped[i] = 0
        fixed_dq[i] = 0.0
        while passes < max_passes:
            passes += 1
            z = solve_free(problem, free, fixed_dq, moved)
            below = (z < lb) & free
            above = (z > ub) & free
            if not (count(below) or count(above)):
                dq = z
                break
            dq, pushed_back = _advance_to_bound(
                dq, z, lb, ub, below, above, i, free, fixed_dq, clamped
            )
            moved = True
            if pushed_back:
                # With several levels the multiplier test is a first-order guess; a
                # joint that the re-solve pushes straight back out stays clamped.
                if tabu is None:
                    tabu = np.zeros(n, dtype=bool)
                tabu[i] = True
    return StepSolution(
        np.minimum(np.maximum(dq, lb), ub), passes, clamped, True, {"pass_limit": True}
    )


class CICStepSolver:
    """The step of a CIC variant, ``cic-active`` warm-started from the previous step.

    ``solver(problem)`` is ``cic_step(problem, variant, True, warm)`` with ``warm`` the
    ``clamped`` set of the previous ``cic-active`` step of the same solver (the joints on a
    bound of the step box, ``"bounds"``, before the first). One solver per solve (what
    :func:`qpcom.methods.step_solver` returns): along a solve the clamped set changes
    little from step to step, also where the driver's backtracking left the clamped
    joints short of their bound, so the dual kernel's first pass is often the answer; only
    the pass count depends on the guess. A previous set of another size (the solver
    handed a problem of another figure) is not used: the step starts from ``"bounds"``.
    """

    __slots__ = ("variant", "previous")

    def __init__(self, variant: str):
        self.variant = variant
        self.previous: np.ndarray | str | None = "bounds" if variant == "cic-active" else None

    def __call__(self, problem: StepProblem) -> StepSolution:
        """Solve one step (see the class docstring)."""
        previous = self.previous
        if isinstance(previous, np.ndarray) and previous.shape != problem.q.shape:
            previous = "bounds"
        sol = cic_step(problem, self.variant, True, previous)
        if self.previous is not None:
            self.previous = sol.clamped
        return sol
