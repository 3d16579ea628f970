"""Conditional Inverse Control (paper section 4.2) and its variants.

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
    ``∂/∂Δθ_i (½|J Δθ - Δx|² + ½λ²|Δθ|²) = -J[:, i]·r + λ²Δθ_i``; a lower level decides only
    where the higher ones are indifferent. With one level this is a primal active-set
    method for the box-constrained damped least-squares step.

Zeroing a column and solving on the remaining joints are the same thing for the task
levels; the reduced solve also keeps the null-space term ``P Δz`` off flagged joints,
which the printed algorithm guarantees by never writing their ``new_θ``.
"""

from __future__ import annotations

import numpy as np

from qpcom.methods.pseudoinverse import cascade, dls_solve_2row
from qpcom.problem import AT_LOWER, AT_UPPER, FROZEN, StepProblem, StepSolution

__all__ = ["CIC_VARIANTS", "cic_step", "cic_2row"]

CIC_VARIANTS = ("naive", "cic", "cic-clamp", "cic-active")

# Relative size under which a multiplier counts as zero (indifferent).
_MULTIPLIER_RTOL = 1e-12
# A higher level whose residual is below this fraction of its target counts as met, so a
# lower level decides the release (the residual left by damping is not a multiplier).
_SATISFIED_RTOL = 1e-3


def _solve_free(problem: StepProblem, free: np.ndarray, dq_fixed: np.ndarray) -> np.ndarray:
    """Cascade on the free joints, the fixed joints' steps moved into the targets."""
    fixed = ~free
    Js = [J[:, free] for J in problem.jacobians]
    if fixed.any():
        targets = [
            dx - J[:, fixed] @ dq_fixed[fixed] for J, dx in zip(problem.jacobians, problem.targets)
        ]
    else:
        targets = problem.targets
    dz = None if problem.posture is None else problem.posture[free]
    dq = dq_fixed.copy()
    if free.any():
        dq[free] = cascade(problem.cascade, Js, targets, dz, problem.damping, problem.rank_tol)
    return dq


def _release_candidate(
    problem: StepProblem, dq: np.ndarray, clamped: np.ndarray, tabu: np.ndarray
) -> int:
    """Index of the clamped joint to release, or -1 when the clamped set is consistent.

    Joints in ``tabu`` (released once already in this step and straight away pushed back
    out by the re-solve) are not candidates.
    """
    idx = np.flatnonzero(((clamped == AT_LOWER) | (clamped == AT_UPPER)) & ~tabu)
    if idx.size == 0:
        return -1
    undecided = np.ones(idx.size, dtype=bool)
    grad = np.zeros(idx.size)
    free = clamped == 0
    for k, (J, dx) in enumerate(zip(problem.jacobians, problem.targets)):
        r = dx - J @ dq
        g_all = -(J.T @ r)
        if k == 0:
            g_all = g_all + problem.damping**2 * dq
        elif free.any():
            # Level k moves only along what keeps the higher levels: correct its gradient
            # by their least-squares multipliers on the free joints.
            Jh = np.vstack(problem.jacobians[:k])
            mu, *_ = np.linalg.lstsq(Jh[:, free].T, -g_all[free], rcond=None)
            g_all = g_all + Jh.T @ mu
        g = g_all[idx]
        last = k == len(problem.jacobians) - 1
        if not last and np.linalg.norm(r) <= _SATISFIED_RTOL * np.linalg.norm(dx):
            continue  # this level is met up to its damping: let the next level decide
        scale = _MULTIPLIER_RTOL * max(
            1.0, float(np.abs(J).max(initial=0.0)) * float(np.abs(dx).max(initial=0.0))
        )
        decided_here = undecided & (np.abs(g) > scale)
        grad[decided_here] = g[decided_here]
        undecided &= ~decided_here
        if not undecided.any():
            break
    # Releasing helps where moving inside lowers the objective: at a lower bound the
    # step would grow (needs grad < 0), at an upper bound it would shrink (grad > 0).
    helps = np.where(clamped[idx] == AT_LOWER, -grad, grad)
    best = int(np.argmax(helps))
    return int(idx[best]) if helps[best] > 0 else -1


def cic_step(
    problem: StepProblem,
    variant: str = "cic-active",
    *,
    closed_form: bool = True,
    warm_start: np.ndarray | None = None,
) -> StepSolution:
    """Solve one step with a CIC variant (see the module docstring).

    Parameters
    ----------
    problem : the linearised step.
    variant : one of :data:`CIC_VARIANTS`.
    closed_form : for the common case of one two-row level (a CoM or effector position
        task) without a posture level, solve each pass with the closed-form 2x2
        pseudo-inverse :func:`~qpcom.methods.pseudoinverse.dls_solve_2row` on column-masked
        Jacobians instead of an SVD of the extracted columns (the same numbers to
        rounding; ``False`` forces the SVD path, the reference).
    warm_start : (n,) int or ``"bounds"``, optional: a guess of the clamped set (``-1`` /
        ``+1`` per joint, e.g. the previous step's ``clamped``); ``"bounds"`` guesses the
        joints that sit on a bound of the step box (at a joint limit). Only joints still
        on the guessed bound start clamped there. Used only by ``cic-active`` on one
        level without posture and with damping ``λ > 0``, where the step is the unique
        minimiser of the strictly convex box-constrained problem
        ``½|J Δθ - Δx|² + ½λ²|Δθ|²`` and the active-set loop corrects any guess, so only
        the pass count changes. Ignored elsewhere (there the answer depends on the path).
    """
    single = len(problem.jacobians) == 1 and problem.posture is None
    if closed_form and single and problem.jacobians[0].shape[0] == 2:
        warm = warm_start if (variant == "cic-active" and problem.damping > 0.0) else None
        return _cic_single_2row(problem, variant, warm)
    n = problem.n
    lb, ub = problem.lb, problem.ub
    free = np.ones(n, dtype=bool)
    clamped = np.zeros(n, dtype=int)
    fixed_dq = np.zeros(n)
    passes = 0
    # The CIC loop proper: solve, flag every violating joint, re-solve until none.
    while True:
        passes += 1
        dq = _solve_free(problem, free, fixed_dq)
        below = free & (dq < lb)
        above = free & (dq > ub)
        if variant == "naive":
            dq = np.clip(dq, lb, ub)
            clamped[below] = AT_LOWER
            clamped[above] = AT_UPPER
            return StepSolution(dq, passes, clamped)
        violating = below | above
        if not violating.any():
            break
        free &= ~violating
        if variant == "cic":
            fixed_dq[violating] = 0.0
            clamped[violating] = FROZEN
        else:
            fixed_dq[below] = lb[below]
            fixed_dq[above] = ub[above]
            clamped[below] = AT_LOWER
            clamped[above] = AT_UPPER
    if variant != "cic-active":
        return StepSolution(dq, passes, clamped)
    return _release(problem, dq, free, clamped, fixed_dq, passes)


def _advance_to_bound(dq, z, lb, ub, below, above, released, free, fixed_dq, clamped):
    """The release phase's feasible move: from the feasible step ``dq`` towards the
    re-solve ``z`` (which leaves the box where ``below`` / ``above``), up to the first
    bound met; the joints meeting it are clamped there (``free``, ``fixed_dq`` and
    ``clamped`` are updated in place).

    Returns the new step and whether the joint just ``released`` was pushed straight back
    out (a zero-length move blocked by it).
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


def _release(problem, dq, free, clamped, fixed_dq, passes) -> StepSolution:
    """cic-active's release phase, from the feasible CIC answer ``dq``.

    Release the clamped joint with the most favourable multiplier and re-solve; if the
    new solution leaves the box, move from the current feasible step towards it up to
    the first bound it meets and clamp that joint instead (so every iterate stays
    feasible and, for one level, the objective strictly decreases: a primal active-set
    method, which terminates).
    """
    lb, ub = problem.lb, problem.ub
    max_passes = passes + 6 * problem.n + 10
    tabu = np.zeros(problem.n, dtype=bool)
    while passes < max_passes:
        i = _release_candidate(problem, dq, clamped, tabu)
        if i < 0:
            return StepSolution(dq, passes, clamped)
        free[i] = True
        clamped[i] = 0
        fixed_dq[i] = 0.0
        while passes < max_passes:
            passes += 1
            z = _solve_free(problem, free, fixed_dq)
            below = free & (z < lb)
            above = free & (z > ub)
            if not (below.any() or above.any()):
                dq = z
                break
            dq, pushed_back = _advance_to_bound(
                dq, z, lb, ub, below, above, i, free, fixed_dq, clamped
            )
            if pushed_back:
                # With several levels the multiplier test is a first-order guess; a
                # joint that the re-solve pushes straight back out stays clamped.
                tabu[i] = True
    return StepSolution(np.clip(dq, lb, ub), passes, clamped, True, {"pass_limit": True})


def _cic_single_2row(problem: StepProblem, variant: str, warm) -> StepSolution:
    """:func:`cic_step` for one two-row level without posture: :func:`cic_2row` on the
    problem's arrays."""
    dq, passes, clamped, limit = cic_2row(
        problem.jacobians[0],
        problem.targets[0],
        problem.lb,
        problem.ub,
        problem.damping,
        problem.rank_tol,
        variant,
        warm,
    )
    return StepSolution(dq, passes, clamped, True, {"pass_limit": True} if limit else {})


def cic_2row(
    J: np.ndarray,
    dx: np.ndarray,
    lb: np.ndarray,
    ub: np.ndarray,
    lam: float,
    rank_tol: float,
    variant: str,
    warm=None,
) -> tuple[np.ndarray, int, np.ndarray, bool]:
    """The CIC loop of :func:`cic_step` for one two-row level without posture.

    Each pass solves ``dls_solve_2row(J * free, Δx - J Δθ_fixed) + Δθ_fixed``: masking the
    columns of the fixed joints is the reduced solve of :func:`_solve_free`. The release
    rule is :func:`_release_candidate` for one level: with the multiplier
    ``g_i = -J[:, i]·r + λ²Δθ_i``, releasing a joint clamped at ``s_i = ∓1`` helps by
    ``s_i g_i``, and counts only above ``_MULTIPLIER_RTOL`` of the problem scale.

    Parameters
    ----------
    J : (2, n) Jacobian; dx : (2,) clamped target; lb, ub : (n,) step box [rad].
    lam, rank_tol : damping λ and relative rank threshold.
    variant : one of :data:`CIC_VARIANTS`.
    warm : ``None``, ``"bounds"`` or (n,) int guess of the clamped set (see
        :func:`cic_step`; the caller decides where a guess is allowed).

    Returns
    -------
    dq : (n,) step [rad]; passes : inner solves; clamped : (n,) int (-1, +1, 2 or 0);
    pass_limit : whether the release phase hit its pass limit.
    """
    n = J.shape[1]
    # Per-call overheads matter at this size: np.count_nonzero instead of ndarray.any(),
    # ndarray.dot instead of the @ operator (the same BLAS call), a float mask.
    count = np.count_nonzero
    fixed_dq = np.zeros(n)  # a joint on its bound (lb or ub == 0) has a zero step
    if warm is None:
        free = np.ones(n, dtype=bool)
        clamped = np.zeros(n, dtype=int)
    else:
        lo = lb == 0.0
        if isinstance(warm, str) and warm == "bounds":
            clamped = (ub == 0.0).astype(int)
        else:
            lo &= warm == AT_LOWER
            clamped = ((ub == 0.0) & (warm == AT_UPPER)).astype(int)
        if count(lo):
            clamped[lo] = AT_LOWER
        free = clamped == 0
    moved = False  # whether a fixed joint has a non-zero step (else no target shift)

    def solve_free():
        Jf = J * free.astype(float)  # J * free, the columns of the fixed joints zeroed
        if moved:
            return dls_solve_2row(Jf, dx - J.dot(fixed_dq), lam, rank_tol) + fixed_dq
        return dls_solve_2row(Jf, dx, lam, rank_tol)

    passes = 0
    while True:
        passes += 1
        dq = solve_free()
        below = dq < lb
        above = dq > ub
        violating = (below | above) & free
        if variant == "naive":
            below &= violating
            above = violating & ~below
            dq = np.clip(dq, lb, ub)
            clamped[below] = AT_LOWER
            clamped[above] = AT_UPPER
            return dq, passes, clamped, False
        if not count(violating):
            break
        below &= violating
        above = violating & ~below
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
    if variant != "cic-active" or count(free) == n:
        return dq, passes, clamped, False

    # Release phase (see _release), one level; clamped is -1 / +1 / 0 here.
    d0, d1 = dx.tolist()
    scale = _MULTIPLIER_RTOL * max(1.0, float(abs(J).max()) * max(abs(d0), abs(d1)))
    lam2 = lam * lam
    max_passes = passes + 6 * n + 10
    tabu = None
    while passes < max_passes:
        helps = (lam2 * dq - (dx - J.dot(dq)).dot(J)) * clamped
        if tabu is not None:
            helps[tabu] = 0.0
        i = int(helps.argmax())
        if not helps[i] > scale:
            return dq, passes, clamped, False
        free[i] = True
        clamped[i] = 0
        fixed_dq[i] = 0.0
        while passes < max_passes:
            passes += 1
            z = solve_free()
            below = (z < lb) & free
            above = (z > ub) & free
            if not (count(below) or count(above)):
                dq = z
                break
            dq, pushed_back = _advance_to_bound(
                dq, z, lb, ub, below, above, i, free, fixed_dq, clamped
            )
            if pushed_back:
                if tabu is None:
                    tabu = np.zeros(n, dtype=bool)
                tabu[i] = True
            moved = True
    return np.clip(dq, lb, ub), passes, clamped, True
