"""The QP formulation of one step (SPEC section 3): the task stack with box joint limits.

Step box: ``lb = max(min - θ, -Δθ_max)``, ``ub = min(max - θ, Δθ_max)`` (``±inf`` allowed),
hard at every level. Since ``θ`` is inside its limits, ``lb <= 0 <= ub``: the zero step is
always feasible, at every level.

Formulations
------------
``"prioritized"`` (lexicographic, null-space parametrisation)
    ``Δθ₀ = 0``, ``Z₀ = I``. Level ``k`` (``J_k``, ``Δx_k``) solves, with ``Δθ = Δθ_{k-1} + Z y``::

        min_y ½|J_k Z y - (Δx_k - J_k Δθ_{k-1})|² + ½λ²|y|²
        s.t.  lb - Δθ_{k-1} <= Z y <= ub - Δθ_{k-1}

    i.e. ``H = (J_k Z)ᵀ(J_k Z) + λ² I``, ``g = -(J_k Z)ᵀ(Δx_k - J_k Δθ_{k-1})``; ``Z`` is an
    orthonormal basis (rank-revealing SVD, relative threshold ``rank_tol``) of the null
    space of ``[J_1; …; J_k]``, so no equality constraint, rank-deficient or not, ever
    reaches a solver. The posture level solves ``min ½|Δθ_K + Z y - Δz|²`` in the last
    null space. Level 1 is a box QP (``Z = I``); the others have ``n`` general rows. With
    no bound active this is :func:`qpcom.methods.pseudoinverse.cascade_optimal` exactly (same
    ``λ``): ``y = (J_k Z)⁺_λ (Δx_k - J_k Δθ_{k-1})``.
``"weighted"``
    one box QP ``min ½Σ_k w_k|J_k Δθ - Δx_k|² + ½λ²|Δθ|² + ½w_z|Δθ - Δz|²``, the soft
    priorities of Pink and mink (``w_z = problem.posture_weight`` if the problem carries
    one, else 1).
``"hierarchical"`` (DAQP only)
    the prioritized step through DAQP's native hierarchy (``break_points``) in one call.
    DAQP solves a hierarchical least-distance problem: level 0 hard; each later level's
    rows soft, their violations minimised in least squares without increasing those of
    the levels above, then frozen; the remaining freedom by ``min ½|u|²``. Over stacked
    increments ``u = (y_1, …, y_L)``, ``Δθ = [Z_0 Z_1 …] u`` (``Z_0 = I``), with ``P_k u =
    Δθ_k`` the partial sum of the first ``k`` blocks, the DAQP levels are: the box on
    ``P_1 u`` (hard), then per level ``k`` the box on ``P_k u`` (``k > 1``; soft with zero
    optimal violation, hence hard from then on) and the rows ``J_k P_k u = Δx_k`` with the
    damping rows ``λ V_kᵀ y_k = 0`` (``V_k``: right singular vectors of ``J_k Z_{k-1}``),
    the posture level as ``Z_Kᵀ M u = Z_Kᵀ Δz``. Level ``k`` is then exactly the
    prioritized level ``min |J_k Z_{k-1} y - r|² + λ²|y|²`` over ``Δθ_{k-1} + Z_{k-1} y``
    in the box, damping included, provided three things, all measured with daqp 0.11.0:

    * per-row soft weights in the rows' own units (``daqp.Model.soft_weights``). With the
      uniform ``rho_soft`` DAQP weighs the violations of the *normalised* rows, so a
      damping row ``λ v`` counts with weight 1 instead of ``λ²`` and each task row with
      ``1/|row|²``: the level-1 stationarity residual of the prioritized QP is then
      2e-4 to 8e-4 with no bound active (the earlier version of this route; it failed
      visibly on every problem). ``rho`` is ``1e-4·max(λ², 1e-6)`` for task levels,
      ``1e-4`` for the (orthonormal) posture rows, ``1e-6`` for the box levels: DAQP
      re-centres each level until its slacks settle, contracting the error by ``rho /
      (rho + σ²)`` per pass (``σ² >= λ²``); ``rho <= 1e-12`` makes DAQP's dual cycle.
    * the box on every partial sum, each in its own level just above the level it
      constrains. With the box only on the full sum a level may leave the box for a lower
      level to come back (a different problem: 4e-8 to 2e-7 from the prioritized step on
      limited problems); with all partial-sum boxes hard at level 0 they are degenerate
      (they coincide while the lower increments are zero) and DAQP cycles (exit -2).
    * damping rows and posture rows not parallel to box rows (hence ``V_k`` and ``Z_Kᵀ``):
      a soft row parallel to an active box row is a near-singular working set.

    DAQP's exit flags 1 and 2 are accepted, and 3 ("constrained point": a level cycled on
    a degenerate active set, the box leaving it no freedom, and DAQP returned the point of
    the levels above), each only if every level certifies as below; DAQP's increments are
    the answers that each level's certificate (and polish) starts from. Measured against
    ProxSuite's prioritized step on 146 random trees (1 to 3 levels, with and without
    posture, λ in {1e-3, 1e-2, 0.1}, steps up to 0.8, joint steps bounded or not): 145
    certified, max difference 1.6e-12 polished, 5.6e-7 with the ``"raw"`` preset (DAQP's
    numbers alone); 1 visible failure (exit 3 on a level that did have freedom).

Answers are never trusted as returned
-------------------------------------
Per level: the back end's ``y`` and multipliers ``z`` (``H y + g + Cᵀz = 0``, ``z < 0`` at a
lower bound, ``z > 0`` at an upper one). With ``polish`` in the preset, the active set the
solver found is solved exactly (equality-constrained least squares, ``numpy``) and kept
only when it is primal feasible and its multipliers have the right signs; failing that, a
primal active-set method started at the solver's answer (or at the zero step when the
solver returned nothing usable) finishes the job (``polish_route`` in the level's info);
otherwise the solver's own answer is kept. Then, from the kept answer, :mod:`qpcom.methods.qp` recomputes:
``primal`` = largest bound violation before projection, ``dual`` = ``|H y + g + Cᵀz|_inf``
(with ``z`` zeroed where its sign is wrong, so sign errors count), ``complementarity`` =
``max |z_i| · slack_i``. The step is projected on the box (``np.clip``, then rows within
``1e-9`` of a bound and with a multiplier pointing outward are set exactly on it), so it is
inside ``[lb, ub]`` to the last bit; the violation it removed is recorded. ``ok=False``
when a level's residuals exceed the preset's ``accept_primal`` / ``accept_dual`` (relative
to ``max(1, |H|_inf, |g|_inf)``) or the solver failed and no certificate holds.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.linalg.lapack import dposv as _dposv
from scipy.optimize import nnls

from qpcom.errors import InvalidInputError, SolverNotInstalledError, UnknownNameError
from qpcom.methods.pseudoinverse import null_basis
from qpcom.methods.qp.backends import (
    PRESETS,
    Backend,
    DAQPBackend,
    LevelQP,
    QPAnswer,
    check_preset,
    make_backend,
    versions,
)
from qpcom.problem import AT_LOWER, AT_UPPER, StepProblem, StepSolution

__all__ = ["FORMULATIONS", "make_qp_solver", "qp_step", "certify_level"]

FORMULATIONS = ("prioritized", "weighted", "hierarchical")

# A row within this distance of a bound (after the solve) counts as on it when its
# multiplier points outward; also the primal slack below which polish treats a row as active.
_ACTIVE_ATOL = 1e-9
_POLISH_ACTIVE_ATOL = 1e-7
# Residuals (relative to the level's scale) at round-off: such an answer needs no polish.
_EXACT = 1e-15


def _scale(level: LevelQP) -> float:
    return level.scale


def _rows(level: LevelQP, y: np.ndarray) -> np.ndarray:
    return y if level.C is None else level.C @ y


def _spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``A⁻¹ b`` for a symmetric ``A``: one Cholesky solve (LAPACK ``dposv``, the upper
    triangle) when ``A`` is positive definite, as every box level's ``H = JᵀJ + λ²I``
    (or a principal submatrix of it) is for ``λ > 0``; otherwise LU (``numpy.linalg.solve``),
    and least squares for a singular ``A``."""
    _, x, info = _dposv(A, b)
    if info == 0:
        return x
    try:
        return np.linalg.solve(A, b)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0]


def _box_polish(level: LevelQP, act_lo: np.ndarray, act: np.ndarray):
    """The exact solve of a box level with the rows ``act`` on their bounds (``lo`` where
    ``act_lo``, else ``hi``): ``y_A = b``, ``H_FF y_F = -(g_F + H_FA b)``, multipliers
    ``z_A = -(H y + g)_A`` (zero on the free rows). An empty active set is one solve
    ``H y = -g``."""
    H, g = level.H, level.g
    z = np.zeros(level.p)
    if not np.count_nonzero(act):
        return _spd_solve(H, -g), z
    ai = np.flatnonzero(act)
    b = np.where(act_lo, level.lo, level.hi)[ai]
    y = np.zeros(level.p)
    y[ai] = b
    fi = np.flatnonzero(~act)
    if fi.size:
        rhs = -(g[fi] + H[np.ix_(fi, ai)].dot(b))
        y[fi] = _spd_solve(H[np.ix_(fi, fi)], rhs)
    z[ai] = -(H[ai].dot(y) + g[ai])
    return y, z


def _polish_candidates(level: LevelQP, ans: QPAnswer, slacks=None):
    """Exact solves on the active set the solver found: yields ``(y, z)`` candidates.

    First every row within :data:`_POLISH_ACTIVE_ATOL` of a bound whose multiplier does
    not point inward, then only those with a strictly outward multiplier, then the rows
    whose multiplier points outward by more than ``1e-6`` times the level's scale, at any
    distance from their bound.
    """
    _, slack_lo, slack_hi = _slacks(level, ans.y) if slacks is None else slacks
    z = ans.z if ans.z is not None else np.zeros(level.rows)
    near_lo = slack_lo <= _POLISH_ACTIVE_ATOL
    near_hi = slack_hi <= _POLISH_ACTIVE_ATOL
    # last: only clearly outward multipliers (a first-order solver's inactive rows
    # carry multipliers of either sign at the size of its tolerance)
    zt = 1e-6 * level.scale
    # (ProxSuite can stop a few 1e-6 short of a bound whose multiplier is clearly
    # outward: such rows count as active whatever their distance)
    third = (z < -zt, z > zt)
    if np.count_nonzero(near_lo) or np.count_nonzero(near_hi):
        first = (near_lo & (z <= 0), near_hi & (z >= 0))
        second = (near_lo & (z < 0), near_hi & (z > 0))
    else:  # no row near a bound: the first two sets are both empty
        first = second = (near_lo, near_hi)
    tries = [first]
    for cand in (second, third):
        # a set equal to the one before it is not solved (nor certified) twice
        prev = tries[-1]
        if cand is not prev and (
            np.count_nonzero(cand[0] ^ prev[0]) or np.count_nonzero(cand[1] ^ prev[1])
        ):
            tries.append(cand)
    for act_lo, act_hi in tries:
        act_lo = act_lo & ~act_hi
        act = act_lo | act_hi
        if level.C is None:
            yield _box_polish(level, act_lo, act)
            continue
        b = np.where(act_lo, level.lo, level.hi)[act]
        Ca = level.C[act]
        m = Ca.shape[0]
        K = np.block([[level.H, Ca.T], [Ca, np.zeros((m, m))]])
        sol = np.linalg.lstsq(K, np.concatenate((-level.g, b)), rcond=None)[0]
        y = sol[: level.p]
        zz = np.zeros(level.rows)
        if m:
            # Degenerate active sets (more active rows than freedom, dependent rows)
            # are the rule below the first level: take the multipliers of the right
            # signs by nonnegative least squares, ``z_lo = -s``, ``z_hi = s``, s >= 0.
            grad = level.H @ y + level.g
            sign = np.where(act_lo[act], -1.0, 1.0)
            s, _ = nnls((Ca * sign[:, None]).T, -grad)
            zz[act] = sign * s
        yield y, zz


# Active-set refinement: at most this many iterations per row; a step or a row's change
# along it below this (relative) size counts as zero.
_REFINE_ITERS_PER_ROW = 5
_REFINE_ZERO = 1e-14


def _refine_active_set(level: LevelQP, y0: np.ndarray):
    """A primal active-set method started at the solver's answer: yields one ``(y, z)``.

    The start is ``y0`` (non-finite entries zeroed) shrunk towards the zero step,
    ``y = t y0`` with the largest ``t <= 1`` that is feasible (``lo <= 0 <= hi``, so
    ``t = 0`` always is). Then the textbook iteration (Nocedal & Wright, Alg. 16.3) with
    an empty working set ``W``: the equality-constrained step ``p`` of
    ``min ½(y+p)ᵀH(y+p) + gᵀ(y+p)`` s.t. ``C_W p = 0`` (KKT system, least squares); if
    ``p ≠ 0``, move ``y += α p`` with the largest feasible ``α <= 1`` and add the blocking
    row; if ``p = 0``, the multipliers ``λ`` of ``H y + g + C_Wᵀλ = 0`` either all point
    outward (``λ <= 0`` at ``lo``, ``>= 0`` at ``hi``: optimal, yielded) or the most
    inward one leaves ``W``. Iterates stay feasible, and ``W`` stays linearly independent
    (a blocking row has ``C_i p ≠ 0`` while ``C_W p = 0``) even where the rows are not:
    below the first level ``C = Z`` has ``n`` dependent rows for ``n - r`` unknowns. At
    most :data:`_REFINE_ITERS_PER_ROW` × rows iterations. Near the solver's answer only
    the few rows it left slightly off their bounds enter. Needed where a first-order
    solver stops at a small residual on the wrong face (measured on ``arm20-fixed-end``:
    ProxSuite "solved" with slacks 1e-7..5e-6 on rows that are active, OSQP 3e-6 inside an
    active bound). Like every candidate, the pair is certified by the caller.
    """
    lo, hi = level.lo, level.hi
    rows = level.rows
    C = np.eye(level.p) if level.C is None else level.C
    H, g = level.H, level.g
    y = np.where(np.isfinite(y0), y0, 0.0)
    cy = C @ y
    t = 1.0
    over, under = cy > hi, cy < lo
    if over.any():
        t = min(t, float((hi[over] / cy[over]).min()))
    if under.any():
        t = min(t, float((lo[under] / cy[under]).min()))
    y = max(t, 0.0) * y
    cy = C @ y
    side = np.zeros(rows, dtype=np.int8)  # working set: -1 at lo, +1 at hi
    stalled = False
    for _ in range(_REFINE_ITERS_PER_ROW * rows + 2):
        act = side != 0
        Ca = C[act]
        m = Ca.shape[0]
        K = np.block([[H, Ca.T], [Ca, np.zeros((m, m))]])
        rhs = np.concatenate((-(H @ y + g), np.zeros(m)))
        try:
            sol = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:  # singular H (no damping) on the working set
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        step, lam = sol[: level.p], sol[level.p :]  # λ: multipliers at y + step
        size = float(np.abs(step).max(initial=0.0))
        if size > _REFINE_ZERO * max(1.0, float(np.abs(y).max(initial=0.0))):
            cp = C @ step
            moving = ~act & (np.abs(cp) > _REFINE_ZERO * size)
            room = np.full(rows, np.inf)
            up = moving & (cp > 0)
            dn = moving & (cp < 0)
            room[up] = (hi[up] - cy[up]) / cp[up]
            room[dn] = (lo[dn] - cy[dn]) / cp[dn]
            k = int(np.argmin(room)) if rows else 0
            if rows and room[k] < 1.0:  # blocked: the row enters the working set
                alpha = max(float(room[k]), 0.0)
                y = y + alpha * step
                cy = C @ y
                side[k] = 1 if cp[k] > 0 else -1
                stalled = alpha == 0.0
                continue
            y = y + step  # the working set's minimiser, where λ holds
            cy = C @ y
        stalled = False
        sign = side[act].astype(float)
        if m == 0 or bool(np.all(lam * sign >= 0)):
            z = np.zeros(rows)
            z[act] = lam
            yield y, z
            return
        # the most inward multiplier leaves; while steps have zero length, the first one
        # (Bland's rule: no cycling on degenerate vertices, e.g. rows whose bound is 0)
        wrong = np.flatnonzero(act)[lam * sign < 0]
        side[wrong[0] if stalled else np.flatnonzero(act)[int(np.argmin(lam * sign))]] = 0
    return


def certify_level(level: LevelQP, y: np.ndarray, z: np.ndarray | None) -> dict:
    """Residuals of ``(y, z)`` for ``level``, recomputed here (see the module docstring).

    Returns ``{"primal", "dual", "complementarity", "scale"}``; without multipliers the
    dual residual is the projected-gradient violation of a box level (exact) or the
    least-squares multiplier residual of the active rows (general rows).
    """
    _, slack_lo, slack_hi = _slacks(level, y)
    return _certify(level, y, z, slack_lo, slack_hi)


def _slacks(level: LevelQP, y: np.ndarray):
    """``(C y, C y - lo, hi - C y)`` (``C y = y`` on a box level)."""
    cy = y if level.C is None else level.C.dot(y)
    return cy, cy - level.lo, level.hi - cy


def _certify(
    level: LevelQP, y: np.ndarray, z: np.ndarray | None, slack_lo: np.ndarray, slack_hi: np.ndarray
) -> dict:
    """:func:`certify_level` with the slacks of :func:`_slacks` already computed."""
    box = level.C is None
    primal = -min(float(slack_lo.min()), float(slack_hi.min()), 0.0)
    grad = level.H.dot(y)
    grad += level.g
    if z is None:
        off_lo = slack_lo > _POLISH_ACTIVE_ATOL
        off_hi = slack_hi > _POLISH_ACTIVE_ATOL
        act = ~(off_lo & off_hi)
        z = np.zeros(level.rows)
        if act.any():
            if box:
                z[act] = -grad[act]
            else:
                z[act] = np.linalg.lstsq(level.C[act].T, -grad, rcond=None)[0]
    if not np.count_nonzero(z):
        # no multiplier (an exact solve on an empty active set): stationarity is the
        # gradient itself and the complementarity is zero, exactly what the general
        # formulas below give for z = 0, for less work
        stat = grad
        comp = 0.0
    else:
        # A multiplier of the wrong sign (or on a row off its bound) certifies nothing:
        # drop it, so that it shows in `dual`.
        off = np.where(z < 0, slack_lo, slack_hi) > _POLISH_ACTIVE_ATOL
        zc = z * ~off
        stat = grad + zc if box else grad + level.C.T.dot(zc)
        # zc != 0 only where the slack on its side is <= the active tolerance (finite)
        comp = np.abs(zc).dot(
            np.maximum(np.minimum(np.minimum(slack_lo, slack_hi), _POLISH_ACTIVE_ATOL), 0.0)
        )
    return {
        "primal": primal,
        "dual": float(np.abs(stat).max()) if stat.size else 0.0,
        "complementarity": float(comp),
        "scale": level.scale,
    }


def _within(res: dict, preset: dict, factor: float = 1.0) -> bool:
    s = res["scale"] * factor
    return (
        res["primal"] <= preset["accept_primal"] * s
        and res["dual"] <= preset["accept_dual"] * s
        and res["complementarity"] <= preset["accept_dual"] * s
    )


def _solve_level(backend: Backend, level: LevelQP, preset: dict) -> dict:
    """Solve one level; returns y, z, the residuals and the verdict.

    With ``polish`` on, the exact solve on the solver's active set replaces the solver's
    answer whenever its own certificate holds: a first-order solver's residual ``ε`` can
    leave an error ``ε/λ²`` in the step along the nearly singular directions of
    ``H = JᵀJ + λ²I``, the polish removes it. An answer whose residuals are already at
    round-off (:data:`_EXACT` times the level's scale; an active-set solver's usually
    are) is kept as it is. A first-order back end (``exact_answers = False``: ProxSuite,
    OSQP) never stops at round-off, so its answer goes to the polish directly and is
    certified only if no polished candidate is accepted (then, as always, the verdict is
    that certificate's).
    """
    ans = backend.solve(level)
    y, z = ans.y, ans.z
    polished = False
    polish_route = None
    finite = np.count_nonzero(np.isfinite(y)) == y.shape[0]
    res = None
    if finite:
        slacks = _slacks(level, y)
        exact = False
        if not preset["polish"] or getattr(backend, "exact_answers", True):
            res = _certify(level, y, z, slacks[1], slacks[2])
            exact = max(res["primal"], res["dual"], res["complementarity"]) <= _EXACT * res["scale"]
    else:
        res = {"primal": np.inf, "dual": np.inf, "complementarity": np.inf}
        res["scale"] = level.scale
        exact = False
    if preset["polish"] and not exact:
        routes = []
        if finite:
            routes.append(("active set", _polish_candidates(level, ans, slacks)))
        routes.append(("refined active set", _refine_active_set(level, y if finite else 0 * y)))
        for route, candidates in routes:
            for cy, cz in candidates:
                cres = certify_level(level, cy, cz)
                if _within(cres, preset):
                    y, z, res, polished, polish_route = cy, cz, cres, True, route
                    break
            if polished:
                break
    if res is None:  # a first-order answer that no polished candidate replaced
        res = _certify(level, y, z, slacks[1], slacks[2])
    ok = _within(res, preset) and (ans.solved or polished)
    out = {
        "y": y,
        "z": z,
        "ok": ok,
        "status": ans.status,
        "solver_solved": ans.solved,
        "polished": polished,
        "polish_route": polish_route,
        "iterations": ans.iterations,
        "seconds": ans.seconds,
        **res,
    }
    if ans.extra:
        out["extra"] = ans.extra
    return out


def _project(dq: np.ndarray, lb: np.ndarray, ub: np.ndarray, z_dq: np.ndarray | None):
    """Clip ``dq`` into ``[lb, ub]``; snap joints on a bound (multiplier outward)."""
    below = lb - dq
    above = dq - ub
    b_max, a_max = float(below.max()), float(above.max())
    violation = max(b_max, a_max, 0.0)
    if b_max < -_ACTIVE_ATOL and a_max < -_ACTIVE_ATOL:
        # every joint strictly inside, none within the snapping distance: the clip and
        # the snap below leave dq as it is (``dq`` is the caller's new array)
        return dq, violation
    out = np.minimum(np.maximum(dq, lb), ub)
    near_lo = below >= -_ACTIVE_ATOL
    near_hi = above >= -_ACTIVE_ATOL
    if z_dq is not None:
        near_lo &= z_dq <= 0
        near_hi &= z_dq >= 0
    near_hi &= ~near_lo
    out[near_lo] = lb[near_lo]
    out[near_hi] = ub[near_hi]
    return out, violation


def _clamped(dq: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    c = np.zeros(dq.shape[0], dtype=int)
    at_lo = dq <= lb
    if np.count_nonzero(at_lo):  # (mostly none: the finiteness test only then)
        c[np.isfinite(lb) & at_lo] = AT_LOWER
    at_hi = dq >= ub
    if np.count_nonzero(at_hi):
        c[np.isfinite(ub) & at_hi] = AT_UPPER
    return c


def _levels_of(problem: StepProblem):
    levels = [
        (np.asarray(J, float), np.asarray(dx, float))
        for J, dx in zip(problem.jacobians, problem.targets)
    ]
    if problem.posture is not None:
        n = problem.n
        levels.append((np.eye(n), np.asarray(problem.posture, float)))
    return levels


def _prioritized(
    problem: StepProblem, backend: Backend, preset: dict, lb: np.ndarray, ub: np.ndarray
):
    n = problem.n
    lam2 = problem.damping**2
    dq = np.zeros(n)
    Z = None  # None: the identity (level 1, a box)
    stacked = []
    details = []
    z_dq = None
    task_levels = list(zip(problem.jacobians, problem.targets))
    k_total = len(task_levels) + (problem.posture is not None)
    for k in range(k_total):
        posture = k == len(task_levels)
        if posture:
            r = np.asarray(problem.posture, float) - dq
            if Z is None:
                H, g = np.eye(n), -r
            else:
                H, g = np.eye(Z.shape[1]), -(Z.T @ r)
        else:
            J = np.asarray(task_levels[k][0], float)
            dx = np.asarray(task_levels[k][1], float)
            r = dx - J.dot(dq) if k else dx  # Δθ_0 = 0
            JZ = J if Z is None else J.dot(Z)
            JZt = JZ.T
            H = JZt.dot(JZ)
            diag = H.reshape(-1)[:: H.shape[0] + 1]  # a view (H is new and contiguous)
            diag += lam2
            g = JZt.dot(r)
            np.negative(g, out=g)
        # level 1 starts from the zero step: its bounds are the step box itself
        level = LevelQP(H, g, Z, lb - dq, ub - dq) if k else LevelQP(H, g, Z, lb, ub)
        d = _solve_level(backend, level, preset)
        details.append(d)
        if not d["ok"]:
            return dq, details, z_dq, False
        step = d["y"] if Z is None else Z.dot(d["y"])
        z_dq = d["z"]
        dq, viol = _project(dq + step, lb, ub, z_dq)
        d["projected_away"] = viol
        if k + 1 < k_total:
            if not posture:
                stacked.append(np.asarray(task_levels[k][0], float))
            Z = null_basis(np.vstack(stacked), problem.rank_tol)
            if Z.shape[1] == 0:
                break
    return dq, details, z_dq, True


def _weighted(problem: StepProblem, backend: Backend, preset: dict):
    n = problem.n
    H = np.zeros((n, n))
    g = np.zeros(n)
    for J, dx, w in zip(problem.jacobians, problem.targets, problem.weights):
        J = np.asarray(J, float)
        H += w * (J.T @ J)
        g -= w * (J.T @ np.asarray(dx, float))
    H.flat[:: n + 1] += problem.damping**2
    if problem.posture is not None:
        wz = float(getattr(problem, "posture_weight", 1.0))
        H.flat[:: n + 1] += wz
        g -= wz * np.asarray(problem.posture, float)
    level = LevelQP(H, g, None, problem.lb, problem.ub)
    d = _solve_level(backend, level, preset)
    if not d["ok"]:
        return np.zeros(n), [d], None, False
    dq, viol = _project(d["y"], problem.lb, problem.ub, d["z"])
    d["projected_away"] = viol
    return dq, [d], d["z"], True


# Soft weights of the hierarchy (DAQP's reciprocal weights ``rho``, in the rows' own units).
# A level is the exact least-squares problem whatever ``rho`` (DAQP re-centres it until the
# slacks settle); a re-centring contracts the error by ``rho / (rho + σ²)`` along a
# direction of curvature ``σ²`` of the level, ``σ² >= λ²`` with the damping rows, so
# ``rho = 1e-4 λ²`` gains 4 digits per pass, while a larger ``rho`` keeps DAQP's dual
# well conditioned (1e-12 and below: cycling, measured). Orthonormal posture rows: σ = 1.
_HQ_TASK_RHO = 1e-4
_HQ_TASK_RHO_FLOOR = 1e-6  # stands in for λ² when λ = 0
_HQ_POSTURE_RHO = 1e-4
_HQ_BOX_RHO = 1e-6
# DAQP exit flags kept (then only if every level certifies): 1 optimal, 2 optimal with
# soft rows violated (always, here), 3 "constrained point" (a level's least-distance
# problem cycled on a degenerate active set and DAQP returned the point of the levels
# above, which is that level's optimum when the box leaves it no freedom).
_HQ_FLAGS = (1, 2, 3)


def _hq_rho(lam: float, kind: str) -> float:
    if kind == "posture":
        return _HQ_POSTURE_RHO
    if kind == "box":
        return _HQ_BOX_RHO
    return _HQ_TASK_RHO * max(lam * lam, _HQ_TASK_RHO_FLOOR)


def _hq_multipliers(level: LevelQP, y: np.ndarray) -> np.ndarray:
    """Multipliers of ``y`` with the right signs on the rows within
    :data:`_POLISH_ACTIVE_ATOL` of a bound: ``-∇`` on a box, nonnegative least squares on
    general rows (degenerate active sets, more active rows than freedom, are the rule at
    the lower levels of a limited step)."""
    cy = _rows(level, y)
    act_lo = cy - level.lo <= _POLISH_ACTIVE_ATOL
    act_hi = (level.hi - cy <= _POLISH_ACTIVE_ATOL) & ~act_lo
    act = act_lo | act_hi
    grad = level.H @ y + level.g
    z = np.zeros(level.rows)
    if not act.any():
        return z
    if level.C is None:
        z[act] = -grad[act]
        return z
    sign = np.where(act_lo[act], -1.0, 1.0)
    s, _ = nnls((level.C[act] * sign[:, None]).T, -grad)
    z[act] = sign * s
    return z


def _hierarchical(problem: StepProblem, backend: DAQPBackend, preset: dict):
    """The prioritized step through DAQP's native hierarchy, in one call.

    Variables ``u = (y_1, …, y_L)`` (the levels' null-space increments), ``Δθ = M u`` with
    ``M = [Z_0 Z_1 … Z_{L-1}]``; ``P_k`` keeps the first ``k`` blocks (``P_k u = Δθ_k``).
    DAQP levels, in order::

        hard:  lb <= P_1 u <= ub
        for k = 1..L:   [k > 1: lb <= P_k u <= ub  (soft, zero violation: then hard)]
                        J_k P_k u = Δx_k,  λ V_kᵀ y_k = 0      (task k)
                        or  Z_Kᵀ M u = Z_Kᵀ Δz                  (posture, last)

    with ``V_k`` the right singular vectors of ``J_k Z_{k-1}`` and per-row soft weights in
    the rows' own units, so level ``k`` is ``min |J_k Z_{k-1} y_k - r_k|² + λ²|y_k|²``
    over ``Δθ_{k-1} + Z_{k-1} y_k`` in the box: the prioritized level exactly.
    """
    n = problem.n
    lb, ub = problem.lb, problem.ub
    lam = float(problem.damping)
    task_levels = [
        (np.asarray(J, float), np.asarray(dx, float))
        for J, dx in zip(problem.jacobians, problem.targets)
    ]
    bases = [np.eye(n)]
    stacked = []
    for J, _ in task_levels[:-1] if problem.posture is None else task_levels:
        stacked.append(J)
        Zk = null_basis(np.vstack(stacked), problem.rank_tol)
        if Zk.shape[1] == 0:
            break
        bases.append(Zk)
    nlev = len(bases)
    sizes = [B.shape[1] for B in bases]
    offs = np.concatenate(([0], np.cumsum(sizes)))
    M = np.hstack(bases)  # Δθ = M u
    nu = M.shape[1]
    limited = np.isfinite(lb) | np.isfinite(ub)
    rows, lo, hi, rho, breaks = [], [], [], [], []

    def level(A_k, lo_k, hi_k, rho_k):
        rows.append(A_k)
        lo.append(lo_k)
        hi.append(hi_k)
        rho.append(np.full(A_k.shape[0], rho_k))
        breaks.append((breaks[-1] if breaks else 0) + A_k.shape[0])

    for k in range(nlev):
        is_posture = k >= len(task_levels)
        if limited.any():
            P = np.zeros((n, nu))
            P[:, : offs[k + 1]] = M[:, : offs[k + 1]]
            level(P[limited], lb[limited], ub[limited], 0.0 if k == 0 else _hq_rho(lam, "box"))
        elif k == 0:
            level(np.zeros((0, nu)), np.zeros(0), np.zeros(0), 0.0)
        if is_posture:
            B = bases[k]
            A_k = np.zeros((sizes[k], nu))
            A_k[:, : offs[k + 1]] = B.T @ M[:, : offs[k + 1]]
            t_k = B.T @ np.asarray(problem.posture, float)
            level(A_k, t_k, t_k, _hq_rho(lam, "posture"))
            continue
        J, dx = task_levels[k]
        A_k = np.zeros((J.shape[0], nu))
        A_k[:, : offs[k + 1]] = J @ M[:, : offs[k + 1]]
        t_k = dx
        if lam > 0:
            # damping rows along the singular directions of J_k Z_{k-1} (rows along
            # coordinate axes would be parallel to box rows: a degenerate working set)
            Vt = np.linalg.svd(J @ bases[k])[2]
            D = np.zeros((sizes[k], nu))
            D[:, offs[k] : offs[k + 1]] = lam * Vt
            A_k = np.vstack((A_k, D))
            t_k = np.concatenate((dx, np.zeros(sizes[k])))
        level(A_k, t_k, t_k, _hq_rho(lam, "task"))
    x, flag, _, seconds = backend.solve_hierarchy(
        np.vstack(rows),
        np.concatenate(lo),
        np.concatenate(hi),
        np.asarray(breaks),
        np.concatenate(rho),
    )
    # Certify: each level's QP of the prioritized route, re-derived at the steps kept so
    # far, with DAQP's increment as the solver's answer (polished on its active set like
    # every back end's, see _solve_level), then projected like the prioritized route.
    details = []
    dq = np.zeros(n)
    solved = flag in _HQ_FLAGS and bool(np.all(np.isfinite(x)))
    for k in range(nlev):
        B = bases[k]
        yk = x[offs[k] : offs[k + 1]] if solved else np.zeros(sizes[k])
        if k >= len(task_levels):
            H, g = np.eye(sizes[k]), -(B.T @ (np.asarray(problem.posture, float) - dq))
        else:
            J, dx = task_levels[k]
            JB = J @ B
            H = JB.T @ JB + lam**2 * np.eye(sizes[k])
            g = -(JB.T @ (dx - J @ dq))
        lev = LevelQP(H, g, None if k == 0 else B, lb - dq, ub - dq)
        ans = QPAnswer(yk, _hq_multipliers(lev, yk), solved, f"exitflag {flag}")
        d = _solve_level(_Answered(ans), lev, preset)
        details.append(d)
        if not d["ok"]:
            return np.zeros(n), details, None, False, seconds
        dq, viol = _project(dq + (d["y"] if k == 0 else B @ d["y"]), lb, ub, d["z"])
        d["projected_away"] = viol
    return dq, details, None, True, seconds


class _Answered:
    """A stand-in back end whose ``solve`` hands back an answer already computed."""

    def __init__(self, ans: QPAnswer):
        self._ans = ans

    def solve(self, level: LevelQP) -> QPAnswer:
        return self._ans


def _tolerance_values(backend: Backend, preset: dict) -> dict:
    """The acceptance thresholds and the solver's own settings, for the step's info
    (built once per back end and preset; the caller copies it)."""
    cache = backend.__dict__.setdefault("_tolerance_values", {})
    key = id(preset)
    out = cache.get(key)
    if out is None:
        out = cache[key] = {
            "accept_primal": preset["accept_primal"],
            "accept_dual": preset["accept_dual"],
            "polish": preset["polish"],
            **{f"{backend.solver}.{k}": v for k, v in backend.settings.items()},
        }
    return out


def qp_step(
    problem: StepProblem,
    backend: Backend,
    formulation: str = "prioritized",
    tolerance: str = "default",
) -> StepSolution:
    """Solve one step as QP(s); see the module docstring for the formulations and checks.

    Returns
    -------
    StepSolution
        ``dq`` inside ``[problem.lb, problem.ub]``, ``passes`` = QP solves, ``clamped`` from
        the bounds the final step sits on, ``ok`` and ``info`` as described above.
    """
    preset = check_preset(tolerance)
    t0 = time.perf_counter()
    solver_seconds = None
    lb, ub = problem.lb, problem.ub
    if formulation == "prioritized":
        dq, details, _, ok = _prioritized(problem, backend, preset, lb, ub)
        passes = len(details)
    elif formulation == "weighted":
        dq, details, _, ok = _weighted(problem, backend, preset)
        passes = 1
    else:
        dq, details, _, ok, solver_seconds = _hierarchical(problem, backend, preset)
        passes = 1
    # the largest residuals over the levels, in one pass (``max(..., default=0.0)`` each)
    primal = dual = comp = away = 0.0
    seconds = 0.0
    levels = []
    for i, d in enumerate(details):
        if i == 0:
            primal, dual = d["primal"], d["dual"]
            comp, away = d.get("complementarity", 0.0), d.get("projected_away", 0.0)
        else:
            primal, dual = max(primal, d["primal"]), max(dual, d["dual"])
            comp = max(comp, d.get("complementarity", 0.0))
            away = max(away, d.get("projected_away", 0.0))
        seconds += d.get("seconds", 0.0)
        level = dict(d)
        level.pop("y", None)
        level.pop("z", None)
        levels.append(level)
    info = {
        "backend": backend.name,
        "formulation": formulation,
        "tolerance": tolerance,
        "tolerance_values": dict(_tolerance_values(backend, preset)),
        "status": "solved" if ok else "failed",
        "levels": levels,
        "primal_residual": primal,
        "dual_residual": dual,
        "complementarity": comp,
        "bound_violation_before_projection": away,
        "solve_seconds": solver_seconds if solver_seconds is not None else float(seconds),
        "step_seconds": time.perf_counter() - t0,
    }
    if not ok:
        bad = next((i for i, d in enumerate(details) if not d["ok"]), len(details) - 1)
        d = details[bad] if details else {}
        info["reason"] = (
            f"level {bad + 1}: solver status {d.get('status')!r}, primal residual "
            f"{d.get('primal', float('nan')):.3g}, dual residual {d.get('dual', float('nan')):.3g} "
            f"(accepted: {preset['accept_primal']:.0e} / {preset['accept_dual']:.0e} x scale "
            f"{d.get('scale', float('nan')):.3g})"
        )
        return StepSolution(
            np.zeros(problem.n), passes, np.zeros(problem.n, dtype=int), False, info
        )
    return StepSolution(dq, passes, _clamped(dq, lb, ub), True, info)


def make_qp_solver(
    backend: str | None = None, formulation: str = "prioritized", tolerance: str = "default"
):
    """A step solver ``step(problem: StepProblem) -> StepSolution`` for :func:`qpcom.solve`.

    Parameters
    ----------
    backend : ``None`` (ProxSuite's dense API), ``"proxsuite"``, ``"osqp"``, ``"daqp"`` (fast
        paths), ``"qpsolvers:<name>"`` or any other qpsolvers solver name (generic path).
    formulation : ``"prioritized"``, ``"weighted"`` or ``"hierarchical"`` (DAQP only).
    tolerance : a preset of :data:`qpcom.methods.qp.backends.PRESETS` (``"default"``, ``"high"``,
        ``"raw"``).

    Raises
    ------
    UnknownNameError
        unknown formulation, preset or back end (the message lists the valid names).
    SolverNotInstalledError
        the back end is not installed (the message lists the installed ones).
    InvalidInputError
        ``"hierarchical"`` with a back end other than DAQP.
    """
    if not isinstance(formulation, str) or formulation not in FORMULATIONS:
        raise UnknownNameError("formulation", formulation, FORMULATIONS)
    check_preset(tolerance)
    be = make_backend(backend, tolerance)
    if formulation == "hierarchical" and not isinstance(be, DAQPBackend):
        raise InvalidInputError(
            f"formulation: 'hierarchical' is DAQP's native mode and needs backend='daqp', "
            f"got backend={backend!r}"
        )
    if formulation == "hierarchical" and not be.has_hierarchy:
        raise SolverNotInstalledError(
            "formulation: 'hierarchical' needs per-constraint soft weights "
            "(daqp.Model.soft_weights), which the installed daqp "
            f"{versions().get('daqp', '?')} lacks; install a newer one with "
            "`pip install -U daqp`"
        )

    def step(problem: StepProblem) -> StepSolution:
        return qp_step(problem, be, formulation, tolerance)

    step.backend = be  # type: ignore[attr-defined]
    step.formulation = formulation  # type: ignore[attr-defined]
    step.tolerance = tolerance  # type: ignore[attr-defined]
    return step


_ = PRESETS  # re-exported through qpcom.methods.qp.backends
