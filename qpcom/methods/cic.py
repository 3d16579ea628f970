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

Zeroing a column and solving on the remaining joints are the same thing for the task
levels; the reduced solve also keeps the null-space term ``P Δz`` off flagged joints,
which the printed algorithm guarantees by never writing their ``new_θ``. For the common
case of one two-row level (a CoM or effector position task) without a posture level,
each pass is the closed-form 2x2 damped pseudo-inverse
(:func:`~qpcom.methods.pseudoinverse.dls_solve_2row`) of the column-masked Jacobian;
elsewhere it is the SVD cascade on the extracted free columns.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from qpcom.methods.pseudoinverse import cascade, dls_solve_2row
from qpcom.problem import AT_LOWER, AT_UPPER, FROZEN, StepProblem, StepSolution

__all__ = ["CIC_VARIANTS", "MULTIPLIER_RTOL", "SATISFIED_RTOL", "cic_step"]

CIC_VARIANTS = ("naive", "cic", "cic-clamp", "cic-active")

MULTIPLIER_RTOL = 1e-12
"""Relative size (of ``max|J| · max|Δx|``, at least 1) under which a multiplier is zero."""
SATISFIED_RTOL = 1e-3
"""A higher level whose residual is below this fraction of its target counts as met, so a
lower level decides the release (the residual left by damping is not a multiplier)."""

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


def cic_step(
    problem: StepProblem,
    variant: str = "cic-active",
    closed_form: bool = True,
    warm_start: np.ndarray | str | None = None,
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
        Only joints still on the guessed bound start clamped there. Used only by
        ``cic-active`` on one level without posture and with damping ``λ > 0``, where the
        step is the unique minimiser of the strictly convex box-constrained problem
        ``½|J Δθ - Δx|² + ½λ²|Δθ|²`` and the active-set loop corrects any guess, so only
        the pass count changes. Ignored elsewhere (there the answer depends on the path).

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
    solve_free: PassSolver = _cascade_pass
    if closed_form and single and problem.jacobians[0].shape[0] == 2:
        solve_free = _two_row_pass
    count = np.count_nonzero  # cheaper than ndarray.any() on small arrays
    fixed_dq = np.zeros(n)  # a joint on its bound (lb or ub == 0) has a zero step
    if warm_start is not None and variant == "cic-active" and single and problem.damping > 0:
        lo, hi = lb == 0.0, ub == 0.0
        if not isinstance(warm_start, str):
            lo &= warm_start == AT_LOWER
            hi &= warm_start == AT_UPPER
        clamped = hi.astype(int)
        clamped[lo] = AT_LOWER
    else:
        clamped = np.zeros(n, dtype=int)
    free = clamped == 0
    moved = False  # whether a fixed joint has a non-zero step (else no target shift)

    # The CIC loop proper: solve, flag every violating joint, re-solve until none.
    passes = 0
    while True:
        passes += 1
        dq = solve_free(problem, free, fixed_dq, moved)
        # A fixed joint's step is its fixed value, inside the box: only free joints violate.
        violating = (dq < lb) | (dq > ub)
        if not count(violating):
            break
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
    while passes < max_passes:
        i = _release_candidate(problem, dq, clamped, tabu, scales)
        if i < 0:
            return StepSolution(dq, passes, clamped)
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
