"""The second-order finish for prioritized stacks: an SQP (Newton–KKT) step (SPEC section 7).

A stack ``T_1 > … > T_K`` with errors ``e_k = x_k* - x_k(θ)`` and Jacobians ``J_k``.
When the levels above the last are satisfiable, the last level is minimised on the
manifold where they hold::

    min_θ  f(θ) = ½|e_K|²   s.t.  c(θ) = x_h(θ) - x_h* = 0 (h < K),   lo <= θ <= hi.

With ``r = -e_K``, ``A = ∂c/∂θ`` (the stacked ``J_h``) and multipliers ``λ``, the
Lagrangian ``L = f + λᵀc`` has the gradient ``∇L = J_Kᵀ r + Aᵀλ`` and the Hessian

    W = J_Kᵀ J_K + Σ_d r_d ∂²x_{K,d} + Σ_i λ_i ∂²c_i

(``Task.curvature`` gives each sum in closed form; a posture level is linear). On the
free joints ``F`` one step solves the KKT system

    [ W_FF  A_Fᵀ ] [d_F]   [ -∇f_F ]
    [ A_F    0   ] [ λ ] = [  -c   ]

by the null-space method: ``A_F = U S Vᵀ`` (rank-revealing: singular values below
``RANK_RTOL · σ_max`` are dropped, a singular held posture gets the least-squares
multipliers), ``d_F = d_R + Z y`` with the minimum-norm range step ``d_R = -A_F⁺ c`` and
``(Zᵀ W_FF Z + τ I) y = -Zᵀ(∇f_F + W_FF d_R)``, where ``τ >= 0`` lifts the reduced
Hessian's smallest eigenvalue to ``max(PD_RTOL ‖H_Z‖, ‖Zᵀ∇f‖ / TRUST_RADIUS)`` (a
Levenberg shift that vanishes near a nondegenerate minimum, so the step is Newton's
there, and that keeps ``|y| <= TRUST_RADIUS`` where ``H_Z`` is indefinite or singular).
At a stationary point with negative curvature on the null space (``escape``), the step
follows its eigenvector instead.

Active set: joints at a limit whose Lagrangian gradient (least-squares ``λ``) points
inward are released; joints on a bound that the step would push across it are held and
the step solved again; the step is then cut at the first bound it reaches (that joint
stops on it, and is held from the next step on), else searched along its projection on
the box, else replaced by projected steepest descent on the linearised manifold.
Acceptance: the exact penalty ``φ = f + μ|c|₁`` with ``μ = PENALTY_FACTOR · |λ|∞``
(above the multipliers, so the last level can never buy progress with a higher level's
error), Armijo on halvings of ``α``; every trial point gets a second-order correction
(Gauss–Newton restoration of ``c`` with the Jacobian at the trial point), which also
avoids the Maratos effect; and no trial is accepted that raises a higher level's
``|c_h|`` above ``max(|c_h(θ)|, HOLD_RTOL · reach)``.

Higher levels that are not satisfiable (an effector target out of reach) are finished
lexicographically by :func:`stack_finish_step`: going down the stack, the first level
that is neither satisfiable nor stationary is minimised with the levels above held;
a satisfiable level is held by its target, an unsatisfiable stationary one by its
first-order optimality (its gradient on the free joints stays zero: the constraint's
Jacobian is the rows of its Hessian), with the bounds it presses on locked for the
levels below (Escande, Mansard & Wieber 2014; Pfeiffer, Escande & Kheddar, nonlinear
hierarchical least squares). The coverage is in ``docs/stacks.md``.

Functions over arrays and tasks only: no driver state.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.methods.newton import (
    ARMIJO,
    ESCAPE_RTOL,
    MAX_HALVINGS,
    NEG_CURVATURE_RTOL,
    ROUNDING,
    step_fraction,
)
from qpcom.model import KinematicFrames, KinematicModel
from qpcom.optimality import LIMIT_ATOL, gradient_stationarity, held_multipliers, limit_masks
from qpcom.tasks import PostureTask, Task

__all__ = [
    "HOLD_RTOL",
    "RANK_RTOL",
    "PD_RTOL",
    "PENALTY_FACTOR",
    "DRIVE_RADIUS",
    "RESTORE_ITERS",
    "TRUST_RADIUS",
    "lagrangian_hessian",
    "level_satisfiable",
    "higher_levels_satisfiable",
    "stack_sqp_step",
    "stack_finish_step",
    "StackClassification",
    "classify_stack",
    "stack_stationarity",
    "finish_loop",
]

HOLD_RTOL = 5e-13
"""A higher level is held when ``|c_h| <= HOLD_RTOL · reach`` [length / length]: half the
held levels' target of 1e-12 × reach, and above where a restoration at a nearly singular
held level stops (Tiago's stretched arm: 1.7e-13 m; a band of 1e-13 × reach there let only
tiny trials pass)."""
RANK_RTOL = 1e-9
"""Singular values of ``A_F`` below ``RANK_RTOL · σ_max`` count as zero."""
PD_RTOL = 1e-12
"""Smallest eigenvalue kept in the reduced Hessian, relative to its norm."""
PENALTY_FACTOR = 2.0
"""The penalty weight ``μ`` of the merit is this multiple of ``|λ|∞``."""
DRIVE_RADIUS = 0.1
"""Largest Gauss–Newton correction [rad] for which a higher level counts as satisfiable."""
TRUST_RADIUS = 1.0
"""The Levenberg shift keeps the null-space step ``|y|`` below this [rad] (far from a
solution; near a nondegenerate one the shift is zero)."""
RESTORE_ITERS = 8
"""Gauss–Newton restorations of ``c`` at each trial point (the second-order correction)."""


@dataclass
class _Held:
    """The held levels of one step, each by its target or by its first-order optimality.

    A level held by its target contributes ``c_h = x_h - x_h*`` (m_h,) with Jacobian
    ``J_h``; an unsatisfiable level held by its optimality contributes its gradient on
    the joints ``rows``, ``c_h = (J_hᵀ(x_h - x_h*))_rows``, with Jacobian the rows of its
    Hessian ``(J_hᵀJ_h + Σ_d (x_h - x_h*)_d ∂²x_{h,d})_rows``.
    """

    tasks: list[Task]
    optimal: list[bool]
    rows: np.ndarray

    def evaluate(
        self, model: KinematicModel, frames: KinematicFrames
    ) -> tuple[np.ndarray, np.ndarray, list[slice], list[float]]:
        """Return ``(c, A, slices, objective norms |e_h|)`` at the posture of ``frames``."""
        n = model.n
        cs, As, slices, norms = [], [], [], []
        i = 0
        for t, opt in zip(self.tasks, self.optimal):
            e = _error(t, model, frames)
            norms.append(math.sqrt(float(e.dot(e))))
            if opt:
                J = t.jacobian(model, frames)
                cs.append(-(J.T @ e)[self.rows])
                C = _curvature(t, model, frames, -e)
                H = J.T @ J + (0.0 if C is None else C)
                As.append(H[self.rows])
            else:
                cs.append(-e)
                As.append(t.jacobian(model, frames))
            slices.append(slice(i, i + cs[-1].shape[0]))
            i += cs[-1].shape[0]
        c = np.concatenate(cs) if cs else np.zeros(0)
        A = np.vstack(As) if As else np.zeros((0, n))
        return c, A, slices, norms

    def within(
        self,
        c: np.ndarray,
        slices: list[slice],
        norms: list[float],
        caps: list[float],
    ) -> bool:
        """Whether no held level is degraded: ``|c_h| <= cap_h`` (target) or ``|e_h| <= cap_h``."""
        for opt, sl, nrm, cap in zip(self.optimal, slices, norms, caps):
            v = nrm if opt else math.sqrt(float(c[sl].dot(c[sl])))
            if v > cap:
                return False
        return True

    def caps(
        self, c: np.ndarray, slices: list[slice], norms: list[float], hold: float
    ) -> list[float]:
        """Return the bounds of :meth:`within` at the current posture."""
        out = []
        for opt, sl, nrm in zip(self.optimal, slices, norms):
            out.append(nrm + hold if opt else max(math.sqrt(float(c[sl].dot(c[sl]))), hold))
        return out


def _error(task: Task, model: KinematicModel, frames: KinematicFrames) -> np.ndarray:
    """``x* - x(θ)`` (m,): a posture level's unscaled ``rest - q`` (its Jacobian is I)."""
    if isinstance(task, PostureTask):
        return task.rest - frames.q
    return task.error(model, frames)


def _unscaled(levels: Sequence[Task], errors: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Return the errors with a posture level's gain divided out (see :func:`_error`)."""
    return [e / t.gain if isinstance(t, PostureTask) else e for t, e in zip(levels, errors)]


def _curvature(
    task: Task, model: KinematicModel, frames: KinematicFrames, r: np.ndarray
) -> np.ndarray | None:
    """``Σ_d r_d ∂²x_d/∂θ∂θ`` (n, n); zeros for a posture level (linear), ``None`` if unknown."""
    if isinstance(task, PostureTask):
        return np.zeros((model.n, model.n))
    return task.curvature(model, frames, r)


def lagrangian_hessian(
    model: KinematicModel,
    levels: Sequence[Task],
    frames: KinematicFrames,
    errors: Sequence[np.ndarray],
    jacobians: Sequence[np.ndarray],
    multipliers: np.ndarray,
) -> np.ndarray | None:
    """Hessian ``W`` (n, n) of ``L = ½|e_K|² + λᵀ(x_h - x_h*)`` over the levels ``h < K``.

    ``W = J_KᵀJ_K + Σ_d (-e_K)_d ∂²x_{K,d} + Σ_i λ_i ∂²x_{h,i}`` [task units²/rad²].
    ``multipliers`` (Σ_{h<K} m_h,) are stacked in level order. ``None`` when a task has
    no closed-form curvature.
    """
    J = jacobians[-1]
    W = J.T @ J
    C = _curvature(levels[-1], model, frames, -errors[-1])
    if C is None:
        return None
    W = W + C
    i = 0
    for t, e in zip(levels[:-1], errors[:-1]):
        m = e.shape[0]
        C = _curvature(t, model, frames, multipliers[i : i + m])
        if C is None:
            return None
        W = W + C
        i += m
    return W


def _range_split(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rank-revealing SVD of ``A`` (m, p): ``(U_r, s_r, V_r, Z)``, ``Z`` spans its null space."""
    m, p = A.shape
    if m == 0 or p == 0:
        return np.zeros((m, 0)), np.zeros(0), np.zeros((p, 0)), np.eye(p)
    U, s, Vt = np.linalg.svd(A, full_matrices=True)
    r = int(np.count_nonzero(s > RANK_RTOL * s[0])) if s[0] > 0 else 0
    return U[:, :r], s[:r], Vt[:r].T, Vt[r:].T


def level_satisfiable(c: np.ndarray, A_free: np.ndarray, hold: float) -> bool:
    """Whether ``c = 0`` holds, or one Gauss–Newton correction nearly reaches it.

    True when ``|c| <= hold``, or when the part of ``c`` outside the range of ``A_free``
    (m, p) is at most ``hold`` and the minimum-norm correction ``A_free⁺ c`` is at most
    :data:`DRIVE_RADIUS` [rad].
    """
    if math.sqrt(float(c.dot(c))) <= hold:
        return True
    Ur, s, _, _ = _range_split(A_free)
    coef = Ur.T @ c
    outside = c - Ur @ coef
    if math.sqrt(float(outside.dot(outside))) > hold:
        return False
    return bool(np.linalg.norm(coef / s) <= DRIVE_RADIUS) if s.size else False


def higher_levels_satisfiable(
    errors: Sequence[np.ndarray],
    jacobians: Sequence[np.ndarray],
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    scale: float,
    atol: float = LIMIT_ATOL,
) -> bool:
    """Whether every level above the last is satisfiable (see :func:`level_satisfiable`).

    Level ``k`` is tested with the Jacobian of levels ``1..k`` stacked, on the joints off
    their limits; ``hold = HOLD_RTOL · scale`` (``scale`` the figure's reach [length]).
    """
    at_lo, at_hi = limit_masks(q, lower, upper, atol)
    free = ~(at_lo | at_hi)
    hold = HOLD_RTOL * scale
    for k in range(len(errors) - 1):
        c = -np.concatenate(errors[: k + 1])
        A = np.vstack(jacobians[: k + 1])[:, free]
        if not level_satisfiable(c, A, hold):
            return False
    return True


def _kkt_direction(
    W: np.ndarray,
    g: np.ndarray,
    A: np.ndarray,
    c: np.ndarray,
    free: np.ndarray,
    d: np.ndarray,
    escape: bool,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Solve the KKT system on ``free`` with ``d`` fixed elsewhere (null-space method).

    Returns ``(d_F, λ, λ_min)`` with ``λ_min`` the reduced Hessian's smallest eigenvalue,
    or ``None`` (for ``escape``: when there is no negative curvature to follow).
    """
    fixed = ~free
    WF = W[np.ix_(free, free)]
    gF = g[free] + W[np.ix_(free, fixed)] @ d[fixed]
    cF = c + A[:, fixed] @ d[fixed]
    Ur, s, Vr, Z = _range_split(A[:, free])
    dR = -Vr @ ((Ur.T @ cF) / s)
    gZ = Z.T @ (gF + WF @ dR)
    if Z.shape[1]:
        HZ = Z.T @ WF @ Z
        w, V = np.linalg.eigh(0.5 * (HZ + HZ.T))
        norm = max(float(np.abs(w).max()), 1e-300)
        w_min = float(w[0])
        if escape:
            if w_min >= -NEG_CURVATURE_RTOL * max(1.0, norm):
                return None
            y = V[:, 0] if gZ @ V[:, 0] <= 0 else -V[:, 0]
            dF = Z @ y
        else:
            floor = max(PD_RTOL * norm, math.sqrt(float(gZ.dot(gZ))) / TRUST_RADIUS)
            shift = max(floor - w_min, 0.0)
            y = -V @ ((V.T @ gZ) / (w + shift))
            dF = dR + Z @ y
    else:
        if escape:
            return None
        w_min = math.inf
        dF = dR
    lam = -Ur @ ((Vr.T @ (gF + WF @ dF)) / s)
    return dF, lam, w_min


def _held_step(
    model: KinematicModel,
    levels: Sequence[Task],
    q: np.ndarray,
    frames: KinematicFrames,
    errors: Sequence[np.ndarray],
    jacobians: Sequence[np.ndarray],
    optimal: Sequence[bool],
    lower: np.ndarray,
    upper: np.ndarray,
    hold: float,
    atol: float,
    escape: bool,
    locked: np.ndarray | None = None,
    max_joint_step: float = math.inf,
) -> tuple[np.ndarray, dict[str, Any]] | None:
    """One SQP step of ``½|e_K|²`` with the levels above held (see the module docstring).

    ``errors`` are unscaled (:func:`_unscaled`); ``optimal[h]`` says whether level ``h``
    is held by its first-order optimality instead of its target; ``locked`` joints (at a
    limit) are never released; no joint moves by more than ``max_joint_step`` [rad]
    (:func:`_search`).
    """
    n = q.shape[0]
    J = jacobians[-1]
    g = -(J.T @ errors[-1])  # ∇f
    at_lo, at_hi = limit_masks(q, lower, upper, atol)
    free = ~(at_lo | at_hi)
    held = _Held(list(levels[:-1]), list(optimal), free.copy())
    c, A, slices, norms = held.evaluate(model, frames)
    lam0 = np.zeros(c.shape[0])
    if c.shape[0] and free.any():
        lam0 = held_multipliers(A, g, free, at_lo, at_hi)
    gL = g + A.T @ lam0
    release = (at_lo & ~at_hi & (gL < 0)) | (at_hi & ~at_lo & (gL > 0))
    if locked is not None:
        release &= ~locked
    free |= release
    free0 = free.copy()
    C = _curvature(levels[-1], model, frames, -errors[-1])
    if C is None or not free.any():
        return None
    W = J.T @ J + C
    for t, opt, sl in zip(levels[:-1], optimal, slices):
        if not opt:  # an optimality level's curvature term needs third derivatives
            Ct = _curvature(t, model, frames, lam0[sl])
            if Ct is None:
                return None
            W += Ct
    d = np.zeros(n)
    lam, w_min = lam0, math.inf
    out = None
    for _ in range(n):
        # Joints on a bound that the step would push across it are held, and the step is
        # solved again on the others.
        d[:] = 0.0
        out = _kkt_direction(W, g, A, c, free, d, escape)
        if out is None:
            break
        d[free] = out[0]
        outward = free & ((at_lo & (d < 0)) | (at_hi & (d > 0)))
        if not outward.any():
            break
        free &= ~outward
        out = None
        if not free.any():
            break
    # (the gradient direction, the last resort, is built only when it is tried)
    directions: list[tuple[str, np.ndarray | None, float]] = []
    if out is not None:
        lam, w_min = out[1], out[2]
        # The largest α <= 1 inside the box: the joint that blocks stops on its bound
        # (and is held from the next step on); the projection arc from α = 1 next.
        with np.errstate(divide="ignore", invalid="ignore"):
            room = np.where(d > 0, (upper - q) / d, np.where(d < 0, (lower - q) / d, np.inf))
        alpha_max = float(min(1.0, room.min()))
        if alpha_max > 0.0:
            directions.append(("newton", d, alpha_max))
        if alpha_max < 1.0:
            directions.append(("arc", d, 1.0))
    if not escape:
        directions.append(("gradient", None, 1.0))
    mu = PENALTY_FACTOR * max(
        float(np.abs(lam).max(initial=0.0)), float(np.abs(lam0).max(initial=0.0))
    )
    f0 = 0.5 * float(errors[-1].dot(errors[-1]))
    caps = held.caps(c, slices, norms, hold)
    for name, direction, alpha0 in directions:
        d = _gradient_direction(g, A, c, free0) if direction is None else direction
        if not np.count_nonzero(d):
            continue
        found = _search(model, levels[-1], held, q, g, c, d, alpha0, f0, mu, caps, lower,
                        upper, hold, atol, escape, max_joint_step)  # fmt: skip
        if found is not None:
            qt, halvings, merits = found
            info = {
                "multipliers": lam,
                "free": int(np.count_nonzero(free)),
                "halvings": halvings,
                "direction": name,
                "min_curvature": w_min,
                "penalty": mu,
                "merit": merits,
                "escape": escape,
            }
            return qt, info
    return None


def _gradient_direction(
    g: np.ndarray, A: np.ndarray, c: np.ndarray, free: np.ndarray
) -> np.ndarray:
    """Steepest descent on the linearised manifold: ``d_F = -A_F⁺c - TRUST_RADIUS Z ĝ``.

    ``ĝ`` is the unit null-space gradient ``ZZᵀ∇f_F / |ZZᵀ∇f_F|``; ``d`` is zero off
    ``free``. The last direction tried, where the Newton directions find no decrease.
    """
    Ur, s, Vr, Z = _range_split(A[:, free])
    gZ = Z @ (Z.T @ g[free])
    nrm = math.sqrt(float(gZ.dot(gZ)))
    d = np.zeros(g.shape[0])
    d[free] = -Vr @ ((Ur.T @ c) / s) - (TRUST_RADIUS / nrm if nrm > 0 else 0.0) * gZ
    return d


def _search(
    model: KinematicModel,
    objective: Task,
    held: _Held,
    q: np.ndarray,
    g: np.ndarray,
    c: np.ndarray,
    d: np.ndarray,
    alpha0: float,
    f0: float,
    mu: float,
    caps: list[float],
    lower: np.ndarray,
    upper: np.ndarray,
    hold: float,
    atol: float,
    escape: bool,
    max_joint_step: float = math.inf,
) -> tuple[np.ndarray, int, tuple[float, float]] | None:
    """Armijo search on ``φ = f + μ [|c|₁ - m·hold]₊`` along ``P(q + α d)`` with restoration.

    ``α = α0, α0/2, …`` (from ``α0/2`` for ``escape``, which asks a decrease of
    ``ESCAPE_RTOL φ``), the first at most :func:`~qpcom.methods.newton.step_fraction`'s
    for ``max_joint_step``; a trial whose restored step moves a joint by more than
    ``max_joint_step`` is refused. The slope of a trial is ``gᵀs - μ [|c|₁ - m·hold]₊``
    with ``s`` its displacement projected on the box, before the restoration (the
    second-order correction, which aims at ``c = 0``, is judged by the merit, not by the
    slope); negative to qualify. The penalty counts only what exceeds the band ``m·hold``
    (``m`` held rows) within which the levels count as held: near a singular held level
    the multipliers, and with them ``μ``, grow without bound, and ``μ`` times a round-off
    ``c`` would swamp the objective's decrease. A trial that degrades a held level
    (:meth:`_Held.within`) is refused. Returns ``(q_new, halvings, (φ0, φ))`` or ``None``.
    """
    band = hold * c.shape[0]

    def excess(v: np.ndarray) -> float:
        return max(float(np.abs(v).sum()) - band, 0.0)

    c_norm1 = excess(c)
    phi0 = f0 + mu * c_norm1
    alpha = 0.5 * alpha0 if escape else alpha0
    bounded = math.isfinite(max_joint_step)
    if bounded:
        alpha = min(alpha, step_fraction(d, q, lower, upper, max_joint_step))
    for halvings in range(MAX_HALVINGS):
        qp = np.clip(q + alpha * d, lower, upper)
        if halvings == 0 and alpha0 < 1.0:
            # The blocking joints land on their bounds up to rounding: put them on them.
            moved = d != 0
            np.copyto(qp, lower, where=moved & (qp - lower <= atol))
            np.copyto(qp, upper, where=moved & (upper - qp <= atol))
        qt, et, ct, slices, norms = _restored(model, objective, held, qp, lower, upper, hold,
                                              atol)  # fmt: skip
        s = qt - q
        # the slope along the projected step, before the restoration: a second-order
        # correction that moves back onto the held manifold moves along the gradient's
        # normal part, which the multipliers balance, and is not part of the model
        slope = float(g @ (qp - q)) - mu * c_norm1
        phi = 0.5 * float(et.dot(et)) + mu * excess(ct)
        within = not bounded or float(np.abs(s).max()) <= max_joint_step
        if within and np.count_nonzero(s) and held.within(ct, slices, norms, caps):
            if escape:
                ok = bool(phi < phi0 - ESCAPE_RTOL * max(phi0, 1e-300))
            else:
                rounding = ROUNDING * abs(phi0)
                ok = bool(
                    (slope < 0.0 and phi <= phi0 + ARMIJO * slope)
                    or (-rounding <= slope <= rounding and phi <= phi0 + rounding)
                )
            if ok:
                return qt, halvings, (phi0, phi)
        alpha *= 0.5
    return None


def _restored(
    model: KinematicModel,
    objective: Task,
    held: _Held,
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    hold: float,
    atol: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[slice], list[float]]:
    """Second-order correction: Gauss–Newton on ``c`` at a trial posture, inside the box.

    Up to :data:`RESTORE_ITERS` minimum-norm corrections ``-A_F⁺ c`` on the joints off
    their limits, each kept only if it lowers ``|c|``. Returns ``(q, e_K, c, slices,
    objective norms)`` there.
    """
    fr = model.frames(q)
    c, A, slices, norms = held.evaluate(model, fr)
    for _ in range(RESTORE_ITERS if c.shape[0] else 0):
        cn = math.sqrt(float(c.dot(c)))
        if cn <= 0.1 * hold:
            break
        at_lo, at_hi = limit_masks(q, lower, upper, atol)
        free = ~(at_lo | at_hi)
        if not free.any():
            break
        Ur, s, Vr, _ = _range_split(A[:, free])
        qt = q.copy()
        qt[free] -= Vr @ ((Ur.T @ c) / s)
        qt = np.clip(qt, lower, upper)
        frt = model.frames(qt)
        ct, At, slt, nt = held.evaluate(model, frt)
        if math.sqrt(float(ct.dot(ct))) >= cn:
            break
        q, fr, c, A, slices, norms = qt, frt, ct, At, slt, nt
    return q, _error(objective, model, fr), c, slices, norms


def _check_lengths(levels: Sequence[Task], errors: Sequence, jacobians: Sequence) -> int:
    """Return ``K``; raise :class:`InvalidInputError` unless the three lengths agree."""
    K = len(levels)
    if K == 0 or len(errors) != K or len(jacobians) != K:
        raise InvalidInputError(
            f"levels, errors, jacobians: expected equal non-zero lengths, got "
            f"{K}, {len(errors)}, {len(jacobians)}"
        )
    return K


def stack_sqp_step(
    model: KinematicModel,
    levels: Sequence[Task],
    q: np.ndarray,
    frames: KinematicFrames,
    errors: Sequence[np.ndarray],
    jacobians: Sequence[np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    atol: float = LIMIT_ATOL,
    hold: float | None = None,
    escape: bool = False,
) -> tuple[np.ndarray, dict[str, Any]] | None:
    """One SQP step for a stack whose levels above the last are satisfiable.

    Minimises ``½|e_K|²`` subject to ``e_h = 0`` for ``h < K`` and the box (the module
    docstring gives the step, the active set and the merit).

    Parameters
    ----------
    model : PlanarTree
        The figure.
    levels : sequence of Task
        The stack's task levels, first = highest (a posture level may be last).
    q : (n,) array
        Posture inside the limits [rad].
    frames : Frames
        ``model.frames(q)``.
    errors, jacobians : sequences of arrays
        Per level ``e_k = x_k* - x_k(q)`` (m_k,) and ``J_k`` (m_k, n), at ``q``, as
        :meth:`Task.error` and :meth:`Task.jacobian` give them.
    lower, upper : (n,) arrays
        Joint limits [rad].
    atol : float
        Distance to a limit under which a joint counts as at it [rad].
    hold : float, optional
        A held level is never raised above ``max(|e_h(q)|, hold)`` [task units]
        (default ``HOLD_RTOL · model.reach``).
    escape : bool
        Only follow negative curvature of the reduced Hessian (for a first-order
        stationary posture: ``None`` then means a local minimum).

    Returns
    -------
    (q_new, info) or None
        The accepted posture (n,) and a dict (``multipliers``, ``free``, ``halvings``,
        ``direction``, ``min_curvature``, ``penalty``, ``merit``, ``escape``); ``None``
        when no step is acceptable (the caller then takes its first-order step).
    """
    K = _check_lengths(levels, errors, jacobians)
    if hold is None:
        hold = HOLD_RTOL * model.reach
    return _held_step(model, levels, q, frames, _unscaled(levels, errors), jacobians,
                      [False] * (K - 1), lower, upper, hold, atol, escape)  # fmt: skip


@dataclass(frozen=True, slots=True)
class StackClassification:
    """How each level of a stack stands at a posture (:func:`classify_stack`).

    Attributes
    ----------
    stationarity : per level, its lexicographic stationarity [task units²/rad]
        (``inf`` below a level still moving).
    optimal : per held level, whether it is held by its first-order optimality (not
        satisfiable but stationary) instead of its target.
    objective : the level a step minimises (the first neither satisfiable nor
        stationary, else the last).
    locked : (n,) joints at a limit that an unsatisfiable held level presses on.
    """

    stationarity: list[float]
    optimal: list[bool]
    objective: int
    locked: np.ndarray


def classify_stack(
    model: KinematicModel,
    levels: Sequence[Task],
    q: np.ndarray,
    frames: KinematicFrames,
    errors: Sequence[np.ndarray],
    jacobians: Sequence[np.ndarray],
    tol: float,
    atol: float = LIMIT_ATOL,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> StackClassification:
    """Classify the levels at ``q`` (SPEC section 7's lexicographic form; :func:`_classify`).

    ``errors`` and ``jacobians`` are the tasks' at ``frames`` (a posture level's error as
    the task gives it); ``lower``, ``upper`` the limits (default the model's). The driver
    computes this once per step: the convergence test reads
    :attr:`StackClassification.stationarity` and :func:`stack_finish_step` the rest.
    """
    _check_lengths(levels, errors, jacobians)
    stats, optimal, objective, locked = _classify(
        model, levels, q, frames, _unscaled(levels, errors), jacobians,
        model.lower if lower is None else lower, model.upper if upper is None else upper,
        tol, atol,
    )  # fmt: skip
    return StackClassification(stats, optimal, objective, locked)


def _classify(
    model: KinematicModel,
    levels: Sequence[Task],
    q: np.ndarray,
    frames: KinematicFrames,
    errors: Sequence[np.ndarray],
    jacobians: Sequence[np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    tol: float,
    atol: float,
) -> tuple[list[float], list[bool], int, np.ndarray]:
    """Lexicographic stationarity of each level, and how each held level is held.

    Going down the stack, level ``h`` is measured with the levels above held (target
    rows ``J``, optimality rows of the Hessian), exactly like SPEC section 7 when all
    are held by target. Returns ``(stationarity per level, optimal per held
    level, objective)``: ``optimal[h]`` is True when level ``h`` is not satisfiable but
    stationary (``<= tol``), so the levels below keep its first-order optimality;
    ``objective`` is the first level neither satisfiable nor stationary (else the last),
    the one a step minimises; ``locked`` (n,) marks the joints at a limit that an
    unsatisfiable held level presses on (they are not measured, nor moved, below it).
    """
    hold = HOLD_RTOL * model.reach
    at_lo, at_hi = limit_masks(q, lower, upper, atol)
    free = ~(at_lo | at_hi)
    K = len(levels)
    stats: list[float] = []
    optimal: list[bool] = []
    locked = np.zeros(q.shape[0], dtype=bool)
    for h in range(K):
        held = _Held(list(levels[:h]), optimal[:h], free)
        c, A, _, _ = held.evaluate(model, frames)
        grad = -(jacobians[h].T @ errors[h])
        if h and free.any():
            mu = held_multipliers(A, grad, free, at_lo, at_hi)
            grad = grad + A.T @ mu
        stats.append(gradient_stationarity(np.where(locked, 0.0, grad), at_lo, at_hi))
        if h == K - 1:
            break
        e_h = -errors[h]
        sat = level_satisfiable(np.concatenate([c, e_h]), np.vstack([A, jacobians[h]])[:, free],
                                hold)  # fmt: skip
        if not sat and stats[-1] > tol:
            stats.extend([math.inf] * (K - 1 - h))  # below a level still moving: unmeasured
            return stats, optimal, h, locked
        optimal.append(not sat)
        if not sat:
            # A bound this level presses on (its multiplier above tol) is kept by the
            # levels below: leaving it would raise this level to first order.
            locked |= (at_lo & (grad > tol)) | (at_hi & (grad < -tol))
    return stats, optimal, K - 1, locked


def stack_stationarity(
    model: KinematicModel,
    levels: Sequence[Task],
    q: np.ndarray,
    tol: float,
    atol: float = LIMIT_ATOL,
) -> list[float]:
    """Lexicographic stationarity of each level at ``q`` [task units²/rad].

    Equal to :func:`~qpcom.optimality.stationarity_levels` while the higher levels are
    satisfiable. Below an unsatisfiable level that is stationary (``<= tol``), the
    multipliers act on that level's Hessian rows (its first-order optimality is the
    constraint), not on its Jacobian; below one that is not stationary the value is
    ``inf``. A posture level is measured on its unscaled error ``rest - q``.
    """
    fr = model.frames(q)
    errors = [t.error(model, fr) for t in levels]
    jacobians = [t.jacobian(model, fr) for t in levels]
    return classify_stack(model, levels, q, fr, errors, jacobians, tol, atol).stationarity


def stack_finish_step(
    model: KinematicModel,
    levels: Sequence[Task],
    q: np.ndarray,
    frames: KinematicFrames,
    errors: Sequence[np.ndarray],
    jacobians: Sequence[np.ndarray],
    lower: np.ndarray,
    upper: np.ndarray,
    tol: float,
    *,
    atol: float = LIMIT_ATOL,
    escape: bool = False,
    classified: StackClassification | None = None,
    max_joint_step: float = math.inf,
) -> tuple[np.ndarray, dict[str, Any]] | None:
    """One step of the lexicographic finish, for satisfiable or unsatisfiable levels.

    Going down the stack (:func:`_classify`), a higher level is held by its target when
    it is satisfiable (:func:`level_satisfiable`), by its first-order optimality when it
    is not but is stationary (at most ``tol``), and otherwise becomes the objective of
    this step, with the levels above it held. With every higher level satisfiable this
    is :func:`stack_sqp_step`.

    Parameters are those of :func:`stack_sqp_step`, plus ``tol``, the stationarity below
    which an unsatisfiable level counts as minimised [task units²/rad],
    ``classified``, the levels' :func:`classify_stack` at ``q`` when already computed
    (with the same ``lower``, ``upper``, ``tol`` and ``atol``), and ``max_joint_step``,
    the bound on each joint's step [rad] (``inf``: none). The
    ``info`` of the result also has ``objective`` (the index of the level minimised) and
    ``optimal`` (per held level, whether it is held by its optimality).
    """
    _check_lengths(levels, errors, jacobians)
    errors = _unscaled(levels, errors)
    if classified is None:
        _, optimal, objective, locked = _classify(model, levels, q, frames, errors, jacobians,
                                                  lower, upper, tol, atol)  # fmt: skip
    else:
        optimal, objective, locked = classified.optimal, classified.objective, classified.locked
    k = objective + 1
    out = _held_step(model, levels[:k], q, frames, errors[:k], jacobians[:k], optimal, lower,
                     upper, HOLD_RTOL * model.reach, atol, escape, locked,
                     max_joint_step)  # fmt: skip
    if out is None:
        return None
    out[1]["objective"] = objective
    out[1]["optimal"] = optimal
    return out


def finish_loop(
    model: KinematicModel,
    levels: Sequence[Task],
    q0: np.ndarray,
    fallback: Callable[[np.ndarray], np.ndarray],
    *,
    tol: float,
    max_iters: int,
    atol: float = LIMIT_ATOL,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Iterate :func:`stack_finish_step`, with ``fallback(q) -> q`` where it returns ``None``.

    The loop the driver runs with the finish on, stripped to the finish: stop when every
    level's :func:`stack_stationarity` is at most ``tol`` and no negative curvature is
    left to follow (``escape``), or after ``max_iters`` steps, or when the fallback does
    not move.

    Returns
    -------
    (q, info)
        The final posture and ``{"steps", "sqp_steps", "fallback_steps", "stationarity",
        "converged", "history"}`` (``history``: the largest stationarity before each step).
    """
    lower, upper = model.lower, model.upper
    q = np.array(q0, dtype=float)
    sqp = fb = 0
    history: list[float] = []
    converged = False
    for _ in range(max_iters + 1):
        fr = model.frames(q)
        errors = [t.error(model, fr) for t in levels]
        jacobians = [t.jacobian(model, fr) for t in levels]
        stats, _, _, _ = _classify(model, levels, q, fr, _unscaled(levels, errors), jacobians, lower,
                             upper, tol, atol)  # fmt: skip
        history.append(max(stats))
        if len(history) > max_iters:
            break
        escape = history[-1] <= tol
        out = stack_finish_step(model, levels, q, fr, errors, jacobians, lower, upper, tol,
                                atol=atol, escape=escape)  # fmt: skip
        if out is not None:
            q = out[0]
            sqp += 1
            continue
        if escape:
            converged = True
            break
        qn = fallback(q)
        fb += 1
        if not np.count_nonzero(qn != q):
            break
        q = qn
    return q, {
        "steps": sqp + fb,
        "sqp_steps": sqp,
        "fallback_steps": fb,
        "stationarity": history[-1],
        "converged": converged,
        "history": history,
    }
