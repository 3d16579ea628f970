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
    orthonormal basis of the null space of the levels above, ``[J_1; …; J_{k-1}]``
    (rank-revealing SVDs level by level, relative threshold ``rank_tol`` of the chain's
    scale, :func:`~qpcom.methods.pseudoinverse.chain_level`), so no equality constraint,
    rank-deficient or not, ever reaches a solver. The posture level solves
    ``min ½|Δθ_K + Z y - Δz|²`` in the last null space. Level 1 is a box QP (``Z = I``); the others have ``n`` general rows. With
    no bound active this is :func:`qpcom.methods.pseudoinverse.cascade_optimal` exactly (same
    ``λ``): ``y = (J_k Z)⁺_λ (Δx_k - J_k Δθ_{k-1})``.
``"weighted"``
    one box QP ``min ½Σ_k w_k|J_k Δθ - Δx_k|² + ½λ²|Δθ|² + ½w_z|Δθ - Δz|²``, the soft
    priorities of Pink and mink, ``w_z`` the posture task's weight
    (:attr:`~qpcom.problem.StepProblem.posture_weight`).
``"hierarchical"`` (DAQP only)
    the prioritized step through DAQP's native hierarchy in one call. DAQP solves a
    hierarchical least-distance problem: level 0 hard; each later level's rows soft,
    their violations minimised in least squares (per-row weights ``1 / rho``, in the rows'
    own units) without increasing those of the levels above, then frozen; the remaining
    freedom by ``min ½|u|²``. Over stacked increments ``u = (y_1, …, y_L)``, ``Δθ = M u``
    with ``M = [Z_0 Z_1 …]`` (``Z_0 = I``) and ``P_k u = Δθ_k`` the partial sum of the
    first ``k`` blocks, the DAQP levels are::

        hard:  lb <= P_1 u <= ub
        for k = 1..L:   [k > 1: lb <= P_k u <= ub  (soft, zero violation: then hard)]
                        J_k P_k u = Δx_k,  λ V_kᵀ y_k = 0      (task k)
                        or  Z_Kᵀ M u = Z_Kᵀ Δz                  (posture, last)

    with ``V_k`` the right singular vectors of ``J_k Z_{k-1}``, so that level ``k`` is
    exactly the prioritized level ``min |J_k Z_{k-1} y - r|² + λ²|y|²`` over
    ``Δθ_{k-1} + Z_{k-1} y`` in the box, damping included. DAQP's increments are then the
    answers each prioritized level is certified from.

Every level's answer is certified by :mod:`qpcom.methods.qp.levels` (and polished there
where the preset says so). A :class:`QPStepSolver` serves one solve: it keeps each box
level's last active set (tried first at the next step: at a border the level is then
solved without a solver call) and its back end keeps its own warm start per level. After each level the step is projected on the box
(``np.clip``, then joints within :data:`~qpcom.methods.qp.thresholds.SNAP_ATOL` of a
bound whose multiplier points outward are set exactly on it), so it is inside
``[lb, ub]`` to the last bit; the violation it removed is recorded. A failed task level
fails the step (``StepSolution.ok`` false, ``info["reason"]``); a failed posture level,
a regulariser, does not: the step is then the task levels' step and
``info["posture_fallback"]`` says why.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from qpcom.errors import InvalidInputError, SolverNotInstalledError, UnknownNameError
from qpcom.methods.pseudoinverse import chain_scale, null_step
from qpcom.methods.qp.backends import check_preset, make_backend, versions
from qpcom.methods.qp.backends.base import Backend, LevelQP, QPAnswer
from qpcom.methods.qp.levels import (
    WARM_STATUS,
    LevelResult,
    WarmSets,
    accept,
    failed_level,
    sign_multipliers,
    solve_level,
    worst,
)
from qpcom.methods.qp.thresholds import (
    ACTIVE_ATOL,
    HIERARCHY_BOX_RHO,
    HIERARCHY_FLAGS,
    HIERARCHY_POSTURE_RHO,
    HIERARCHY_TASK_RHO,
    HIERARCHY_TASK_RHO_FLOOR,
    SNAP_ATOL,
)
from qpcom.problem import AT_LOWER, AT_UPPER, StepProblem, StepSolution
from qpcom.settings import FORMULATIONS

__all__ = ["FORMULATIONS", "QPStepSolver", "RouteOutcome", "make_qp_solver", "qp_step"]


@dataclass(slots=True)
class RouteOutcome:
    """What a formulation's route returns: the step and every level's certified result.

    Read-only (not frozen: a frozen dataclass costs microseconds to build, per level).

    Attributes
    ----------
    dq : (n,) the step so far (inside the box); meaningless when not ``ok``.
    levels : the certified result of each level solved, in order (the last one is the
        failed one when not ``ok``).
    projected_away : per projected level, the bound violation its projection removed.
    ok : whether every level was accepted.
    passes : QP solves: one per level the back end solved (a level kept from the previous
        step's active set costs none), or one for a single-call route.
    solver_seconds : the solver's wall time over the route [s].
    posture_fallback : why the posture level failed, when it did: the step is then the
        task levels' step (the posture level is a regulariser), the failed posture level
        is the last of ``levels`` and counts in no residual; ``None`` otherwise.
    """

    dq: np.ndarray
    levels: tuple[LevelResult, ...]
    projected_away: tuple[float, ...]
    ok: bool
    passes: int
    solver_seconds: float
    posture_fallback: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Status, per-level results and the largest residuals, as a plain dictionary.

        The residuals are NaN-propagating maxima (:func:`~qpcom.methods.qp.levels.worst`)
        over the levels the step is made of (not a failed posture level that was fallen
        back from); ``posture_fallback`` is there when set.
        """
        levels = []
        primal = dual = comp = 0.0
        counted = len(self.levels) - (self.posture_fallback is not None)
        for i, lv in enumerate(self.levels):
            d = lv.as_dict()
            if i < len(self.projected_away):
                d["projected_away"] = self.projected_away[i]
            levels.append(d)
            if i >= counted:
                continue
            c = lv.certificate
            if i == 0:
                primal, dual, comp = c.primal, c.dual, c.complementarity
            else:
                primal, dual = worst(primal, c.primal), worst(dual, c.dual)
                comp = worst(comp, c.complementarity)
        extra = {} if self.posture_fallback is None else {"posture_fallback": self.posture_fallback}
        return {
            "status": "solved" if self.ok else "failed",
            "levels": levels,
            "primal_residual": primal,
            "dual_residual": dual,
            "complementarity": comp,
            "bound_violation_before_projection": worst(0.0, *self.projected_away),
            "solve_seconds": self.solver_seconds,
            **extra,
        }

    def reason(self, preset: dict[str, Any]) -> str:
        """Why the route failed: the first level not accepted, its status and residuals."""
        bad = next((i for i, lv in enumerate(self.levels) if not lv.ok), len(self.levels) - 1)
        return _level_reason(bad, self.levels[bad], preset)


def _level_reason(bad: int, lv: LevelResult, preset: dict[str, Any]) -> str:
    """``"level k: solver status ..., residuals (accepted: ...)"`` for level ``bad`` (0-based)."""
    c = lv.certificate
    return (
        f"level {bad + 1}: solver status {lv.status!r}, primal residual {c.primal:.3g}, "
        f"dual residual {c.dual:.3g} (accepted: {preset['accept_primal']:.0e} / "
        f"{preset['accept_dual']:.0e} x scale {c.scale:.3g})"
    )


def _null_bases(problem: StepProblem) -> list[np.ndarray | None]:
    """``[None, Z_1, Z_2, …]``: one entry per level to solve, ``None`` for the identity.

    ``Z_k`` (n, n - rank) is an orthonormal basis of the null space of ``[J_1; …; J_k]``,
    built level by level, ``Z_k = Z_{k-1} N_k`` with ``N_k`` the null basis of
    ``J_k Z_{k-1}`` (:func:`~qpcom.methods.pseudoinverse.chain_level`: one SVD of the
    smaller matrix a level); the list ends before the first empty null space (no freedom
    left below it), and is empty for a problem with no level at all.
    """
    jacobians = problem.jacobians
    if not jacobians and problem.posture is None:
        return []  # nothing to solve: the zero step
    bases: list[np.ndarray | None] = [None]
    Z: np.ndarray | None = None
    scale = 0.0
    for k in range(1, len(jacobians) + (problem.posture is not None)):
        J = np.asarray(jacobians[k - 1], float)
        scale = chain_scale(scale, J)
        N, scale = null_step(J if Z is None else J.dot(Z), scale, problem.rank_tol)
        Z = N if Z is None else Z.dot(N)
        if Z.shape[1] == 0:
            break
        bases.append(Z)
    return bases


def _task_level(
    J: np.ndarray,
    r: np.ndarray,
    Z: np.ndarray | None,
    damping: float,
    rank_tol: float,
    lo: np.ndarray,
    hi: np.ndarray,
) -> LevelQP:
    """``H = (JZ)ᵀ(JZ) + λ²I``, ``g = -(JZ)ᵀ r``, rows ``lo <= Z y <= hi`` (``Z=None``: box).

    A box level carries its least-squares form ``(J, r, λ, rank_tol)`` (``LevelQP.lsq``).
    """
    JZ = J if Z is None else J.dot(Z)
    JZt = JZ.T
    H = JZt.dot(JZ)
    diag = H.reshape(-1)[:: H.shape[0] + 1]  # a view (H is new and contiguous)
    diag += damping * damping
    g = JZt.dot(r)
    np.negative(g, out=g)
    return LevelQP(H, g, Z, lo, hi, (J, r, damping, rank_tol) if Z is None else None)


def _posture_level(r: np.ndarray, Z: np.ndarray | None, lo: np.ndarray, hi: np.ndarray) -> LevelQP:
    """``min ½|Z y - r|²``: ``H = I``, ``g = -Zᵀ r``, rows ``lo <= Z y <= hi``."""
    if Z is None:
        return LevelQP(np.eye(r.shape[0]), -r, None, lo, hi)
    return LevelQP(np.eye(Z.shape[1]), -(Z.T @ r), Z, lo, hi)


def _cascade(
    problem: StepProblem,
    bases: list[np.ndarray | None],
    level_result: Callable[[int, LevelQP], LevelResult],
    preset: dict[str, Any],
    solver_seconds: float | None = None,
) -> RouteOutcome:
    """Solve the prioritized levels in order (bases of :func:`_null_bases`), projecting each.

    ``level_result(k, level)`` certifies level ``k``; ``solver_seconds`` (``None``: the
    sum of the levels') is the route's solver time. A failed task level fails the route;
    a failed posture level (the last, a regulariser) does not: the step is then that of
    the task levels, and ``posture_fallback`` says why (``preset``: for the message).
    """
    lb, ub = problem.lb, problem.ub
    damping = problem.damping
    dq = np.zeros(problem.n)
    levels: list[LevelResult] = []
    away: list[float] = []
    ok = True
    fallback = None
    tasks = len(problem.jacobians)
    for k, Z in enumerate(bases):
        # level 1 starts from the zero step: its bounds are the step box itself
        lo, hi = (lb - dq, ub - dq) if k else (lb, ub)
        if k < tasks:
            J = np.asarray(problem.jacobians[k], float)
            dx = np.asarray(problem.targets[k], float)
            level = _task_level(
                J, dx - J.dot(dq) if k else dx, Z, damping, problem.rank_tol, lo, hi
            )
        else:
            level = _posture_level(np.asarray(problem.posture, float) - dq, Z, lo, hi)
        res = level_result(k, level)
        levels.append(res)
        if not res.ok:
            if k >= tasks:  # the posture level: keep the task levels' step
                fallback = f"{_level_reason(k, res, preset)}; the step is the task levels' step"
            else:
                ok = False
            break
        step = res.y if Z is None else Z.dot(res.y)
        # (level 1 starts from the zero step: its answer is the step; _project copies
        # where it changes anything, and nothing writes into a step)
        dq, viol = _project(dq + step if k else step, lb, ub, res.z)
        away.append(viol)
    solves, seconds = 0, 0.0
    for lv in levels:
        solves += lv.status != WARM_STATUS
        seconds += lv.seconds
    if solver_seconds is None:
        solver_seconds = seconds
    return RouteOutcome(dq, tuple(levels), tuple(away), ok, solves, solver_seconds, fallback)


def _prioritized(
    problem: StepProblem, backend: Backend, preset: dict[str, Any], warm: WarmSets | None
) -> RouteOutcome:
    return _cascade(
        problem,
        _null_bases(problem),
        lambda k, lv: solve_level(backend, lv, preset, k, warm),
        preset,
    )


def _weighted(
    problem: StepProblem, backend: Backend, preset: dict[str, Any], warm: WarmSets | None
) -> RouteOutcome:
    n = problem.n
    lb, ub = problem.lb, problem.ub
    H = np.zeros((n, n))
    g = np.zeros(n)
    for J, dx, w in zip(problem.jacobians, problem.targets, problem.weights):
        J = np.asarray(J, float)
        H += w * (J.T @ J)
        g -= w * (J.T @ np.asarray(dx, float))
    H.flat[:: n + 1] += problem.damping**2
    if problem.posture is not None:
        H.flat[:: n + 1] += problem.posture_weight
        g -= problem.posture_weight * np.asarray(problem.posture, float)
    res = solve_level(backend, LevelQP(H, g, None, lb, ub), preset, 0, warm)
    solves = int(res.status != WARM_STATUS)
    if not res.ok:
        return RouteOutcome(np.zeros(n), (res,), (), False, solves, res.seconds)
    dq, viol = _project(res.y, lb, ub, res.z)
    return RouteOutcome(dq, (res,), (viol,), True, solves, res.seconds)


def _hierarchy_rho(lam: float, kind: str) -> float:
    """DAQP's reciprocal soft weight of a level's rows (see :mod:`~qpcom.methods.qp.thresholds`)."""
    if kind == "posture":
        return HIERARCHY_POSTURE_RHO
    if kind == "box":
        return HIERARCHY_BOX_RHO
    return HIERARCHY_TASK_RHO * max(lam * lam, HIERARCHY_TASK_RHO_FLOOR)


def _hierarchical(
    problem: StepProblem, backend: Backend, preset: dict[str, Any], warm: WarmSets | None
) -> RouteOutcome:
    """Solve the prioritized step through DAQP's hierarchy (module docstring), certified.

    Each level's QP of the prioritized route, re-derived at the steps kept so far, is
    certified with DAQP's increment as the solver's answer (its multipliers of the right
    signs on the rows within ``ACTIVE_ATOL`` of a bound), and projected as there.
    """
    n = problem.n
    if not problem.jacobians and problem.posture is None:
        return RouteOutcome(np.zeros(n), (), (), True, 0, 0.0)  # nothing to solve
    lb, ub = problem.lb, problem.ub
    lam = float(problem.damping)
    tasks = [
        (np.asarray(J, float), np.asarray(dx, float))
        for J, dx in zip(problem.jacobians, problem.targets)
    ]
    for J, _ in tasks:
        chain_scale(0.0, J)  # (raises for a non-finite J: the SVDs below would not return)
    bases = _null_bases(problem)
    mats = [np.eye(n)] + [Z for Z in bases[1:] if Z is not None]
    sizes = [B.shape[1] for B in mats]
    offs = np.concatenate(([0], np.cumsum(sizes))).astype(int)
    M = np.hstack(mats)  # Δθ = M u
    nu = M.shape[1]
    limited = np.isfinite(lb) | np.isfinite(ub)
    rows: list[np.ndarray] = []
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []
    rho: list[np.ndarray] = []
    breaks: list[int] = []

    def add(A_k: np.ndarray, lo_k: np.ndarray, hi_k: np.ndarray, rho_k: float) -> None:
        rows.append(A_k)
        lo.append(lo_k)
        hi.append(hi_k)
        rho.append(np.full(A_k.shape[0], rho_k))
        breaks.append((breaks[-1] if breaks else 0) + A_k.shape[0])

    for k in range(len(mats)):
        if limited.any():
            P = np.zeros((n, nu))
            P[:, : offs[k + 1]] = M[:, : offs[k + 1]]
            add(P[limited], lb[limited], ub[limited], 0.0 if k == 0 else _hierarchy_rho(lam, "box"))
        elif k == 0:
            add(np.zeros((0, nu)), np.zeros(0), np.zeros(0), 0.0)
        if k >= len(tasks):  # the posture level
            B = mats[k]
            A_k = np.zeros((sizes[k], nu))
            A_k[:, : offs[k + 1]] = B.T @ M[:, : offs[k + 1]]
            t_k = B.T @ np.asarray(problem.posture, float)
            add(A_k, t_k, t_k, _hierarchy_rho(lam, "posture"))
            continue
        J, dx = tasks[k]
        A_k = np.zeros((J.shape[0], nu))
        A_k[:, : offs[k + 1]] = J @ M[:, : offs[k + 1]]
        t_k = dx
        if lam > 0:
            # damping rows along the singular directions of J_k Z_{k-1} (rows along
            # coordinate axes would be parallel to box rows: a degenerate working set)
            Vt = np.linalg.svd(J @ mats[k])[2]
            D = np.zeros((sizes[k], nu))
            D[:, offs[k] : offs[k + 1]] = lam * Vt
            A_k = np.vstack((A_k, D))
            t_k = np.concatenate((dx, np.zeros(sizes[k])))
        add(A_k, t_k, t_k, _hierarchy_rho(lam, "task"))
    broken = None  # why DAQP gave no answer at all (it raised, or answered garbage)
    try:
        ans = backend.solve_hierarchy(
            np.vstack(rows),
            np.concatenate(lo),
            np.concatenate(hi),
            np.asarray(breaks),
            np.concatenate(rho),
        )
    except Exception as e:  # noqa: BLE001 - any back-end failure is a failed level
        broken = f"{type(e).__name__}: {e}"
        ans = QPAnswer(np.zeros(nu), None, False, broken)
    else:
        if not isinstance(ans, QPAnswer) or not (
            isinstance(ans.y, np.ndarray) and ans.y.shape == (nu,)
        ):
            broken = f"back end answer is not a QPAnswer with y of shape ({nu},)"
            ans = QPAnswer(np.zeros(nu), None, False, broken)
    solved = ans.code in HIERARCHY_FLAGS and bool(np.all(np.isfinite(ans.y)))

    def certified(k: int, level: LevelQP) -> LevelResult:
        if broken is not None:
            return failed_level(level, broken)
        yk = ans.y[offs[k] : offs[k + 1]] if solved else np.zeros(sizes[k])
        _, slack_lo, slack_hi = level.slacks(yk)
        act_lo = slack_lo <= ACTIVE_ATOL
        act_hi = (slack_hi <= ACTIVE_ATOL) & ~act_lo
        z = sign_multipliers(level, level.H @ yk + level.g, act_lo, act_hi)
        return accept(level, QPAnswer(yk, z, solved, ans.status, code=ans.code), preset)

    outcome = _cascade(problem, bases, certified, preset, ans.seconds)
    outcome.passes = 1
    return outcome


_ROUTES: dict[
    str, Callable[[StepProblem, Backend, dict[str, Any], WarmSets | None], RouteOutcome]
] = {
    "prioritized": _prioritized,
    "weighted": _weighted,
    "hierarchical": _hierarchical,
}


def _project(
    dq: np.ndarray, lb: np.ndarray, ub: np.ndarray, z_dq: np.ndarray | None
) -> tuple[np.ndarray, float]:
    """``(dq clipped into [lb, ub], the violation removed)``; joints on a bound snapped.

    A joint within :data:`~qpcom.methods.qp.thresholds.SNAP_ATOL` of a bound whose
    multiplier ``z_dq`` does not point inward is set exactly on it.
    """
    below = lb - dq
    above = dq - ub
    b_max, a_max = float(np.maximum.reduce(below)), float(np.maximum.reduce(above))
    violation = max(b_max, a_max, 0.0)
    if b_max < -SNAP_ATOL and a_max < -SNAP_ATOL:
        # every joint strictly inside, none within the snapping distance: the clip and
        # the snap below leave dq as it is (``dq`` is the caller's new array)
        return dq, violation
    near_lo = below >= -SNAP_ATOL
    near_hi = above >= -SNAP_ATOL
    if z_dq is not None:
        near_lo &= z_dq <= 0
        near_hi &= z_dq >= 0
    # snapped on lb where near_lo, else on ub where near_hi, else clipped (where no bound
    # is crossed the clip is the identity)
    inside = dq if violation == 0.0 else np.minimum(np.maximum(dq, lb), ub)
    return np.where(near_lo, lb, np.where(near_hi, ub, inside)), violation


def _clamped(dq: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """Per joint ``AT_LOWER`` / ``AT_UPPER`` where ``dq`` sits on a finite bound, else 0.

    (A finite ``dq`` never sits on an infinite bound: ``dq <= -inf`` is false.) Where the
    two bounds meet, ``AT_UPPER``.
    """
    return np.where(dq >= ub, AT_UPPER, np.where(dq <= lb, AT_LOWER, 0))


class QPStepSolver:
    """A step solver ``step(problem: StepProblem) -> StepSolution`` over one back end.

    Parameters
    ----------
    backend : a built back end (:func:`qpcom.methods.qp.backends.make_backend`).
    formulation : one of :data:`FORMULATIONS`.
    tolerance : a preset of :data:`qpcom.methods.qp.backends.PRESETS`.
    warm : keep each level's active set from one call to the next and try it first
        (:func:`~qpcom.methods.qp.levels.solve_level`): a solve hands one step solver its
        steps in order, and at a border the active set of one step is the next one's.
        ``False``: the back end solves every level (itself warm-started where it can).

    Raises
    ------
    UnknownNameError
        unknown formulation or preset.
    InvalidInputError
        ``"hierarchical"`` with a back end other than DAQP.
    SolverNotInstalledError
        ``"hierarchical"`` with a daqp that has no per-row soft weights.
    """

    def __init__(
        self,
        backend: Backend,
        formulation: str = "prioritized",
        tolerance: str = "default",
        warm: bool = True,
    ):
        if not isinstance(formulation, str) or formulation not in _ROUTES:
            raise UnknownNameError("formulation", formulation, FORMULATIONS)
        preset = check_preset(tolerance)
        if formulation == "hierarchical":
            if backend.name != "daqp":
                raise InvalidInputError(
                    "formulation: 'hierarchical' is DAQP's native mode and needs "
                    f"backend='daqp', got backend={backend.name!r}"
                )
            if not backend.has_hierarchy:
                raise SolverNotInstalledError(
                    "formulation: 'hierarchical' needs per-constraint soft weights "
                    "(daqp.Model.soft_weights), which the installed daqp "
                    f"{versions().get('daqp', '?')} lacks; install a newer one with "
                    "`pip install -U daqp`"
                )
        self.backend = backend
        self.formulation = formulation
        self.tolerance = tolerance
        self._route = _ROUTES[formulation]
        self._preset = preset
        self._warm: WarmSets | None = {} if warm else None
        # the figure the warm memory is of: (lower, upper, max_joint_step) as last seen,
        # and which bounds of the step box were finite (see __call__)
        self._figure: tuple[Any, Any, float] | None = None
        self._finite: tuple[np.ndarray, np.ndarray] | None = None
        self.tolerance_values = {
            "accept_primal": preset["accept_primal"],
            "accept_dual": preset["accept_dual"],
            "polish": preset["polish"],
            **{f"{backend.solver}.{k}": v for k, v in backend.settings.items()},
        }

    def _check_figure(self, problem: StepProblem) -> None:
        """Forget the warm active sets when ``problem`` is of another figure.

        A solve's steps share their limit arrays and joint step bound (one identity test
        a step); a problem with other ones whose step box is finite elsewhere (another
        figure: a row on its bound before may have none now) starts from no warm set.
        """
        last = self._figure
        if (
            last is not None
            and problem.lower is last[0]
            and problem.upper is last[1]
            and problem.max_joint_step == last[2]
        ):
            return
        finite = (np.isfinite(problem.lb), np.isfinite(problem.ub))
        old = self._finite
        if old is None or not (
            old[0].shape == finite[0].shape
            and np.array_equal(old[0], finite[0])
            and np.array_equal(old[1], finite[1])
        ):
            cast(WarmSets, self._warm).clear()
        self._figure = (problem.lower, problem.upper, problem.max_joint_step)
        self._finite = finite

    def __call__(self, problem: StepProblem) -> StepSolution:
        """Solve one step; ``info`` holds the route's :meth:`RouteOutcome.as_dict`.

        Returns
        -------
        StepSolution
            ``dq`` inside ``[problem.lb, problem.ub]`` (zero when not ``ok``), ``passes`` =
            QP solves, ``clamped`` from the bounds the step sits on, ``ok``, and ``info``
            with the back end, formulation, preset, thresholds, per-level results, the
            largest residuals, solver and step times, ``reason`` when not ``ok`` and
            ``posture_fallback`` when the posture level failed.
        """
        t0 = time.perf_counter()
        if self._warm is not None:
            self._check_figure(problem)
        outcome = self._route(problem, self.backend, self._preset, self._warm)
        seconds = time.perf_counter() - t0

        def info() -> dict[str, Any]:
            out = {
                "backend": self.backend.name,
                "formulation": self.formulation,
                "tolerance": self.tolerance,
                "tolerance_values": dict(self.tolerance_values),
                **outcome.as_dict(),
                "step_seconds": seconds,
            }
            if not outcome.ok:
                out["reason"] = outcome.reason(self._preset)
            return out

        n = problem.n
        if not outcome.ok:
            return StepSolution(np.zeros(n), outcome.passes, np.zeros(n, dtype=int), False, info())
        dq = outcome.dq
        # (the details are built only when read: a solve reads its last step's)
        return StepSolution(dq, outcome.passes, _clamped(dq, problem.lb, problem.ub), True, info)


def qp_step(
    problem: StepProblem,
    backend: Backend,
    formulation: str = "prioritized",
    tolerance: str = "default",
) -> StepSolution:
    """Solve one step as QP(s) over a built back end (:class:`QPStepSolver`, once)."""
    return QPStepSolver(backend, formulation, tolerance)(problem)


def make_qp_solver(
    backend: str | None = None, formulation: str = "prioritized", tolerance: str = "default"
) -> QPStepSolver:
    """Build a step solver ``step(problem: StepProblem) -> StepSolution`` for :func:`qpcom.solve`.

    Parameters
    ----------
    backend : ``None`` (ProxSuite's dense API), ``"proxsuite"``, ``"osqp"``, ``"daqp"`` (fast
        paths), ``"qpsolvers:<name>"`` or any other qpsolvers solver name (generic path).
    formulation : ``"prioritized"``, ``"weighted"`` or ``"hierarchical"`` (DAQP only).
    tolerance : a preset of :data:`qpcom.methods.qp.backends.PRESETS` (``"default"``,
        ``"high"``, ``"raw"``).

    Raises
    ------
    UnknownNameError
        unknown formulation, preset or back end (the message lists the valid names).
    SolverNotInstalledError
        the back end is not installed (the message lists the installed ones).
    InvalidInputError
        ``"hierarchical"`` with a back end other than DAQP.
    """
    return QPStepSolver(make_backend(backend, tolerance), formulation, tolerance)
