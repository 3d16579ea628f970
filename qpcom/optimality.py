"""First-order optimality on the joint-limit box: the stationarity of SPEC sections 5 and 7.

With ``f(θ) = ½|x(θ) - x*|²`` for a task level, a free joint must have ``∂f/∂θ_j = 0`` and
a joint at a limit only the sign that pushes it outward (``∂f/∂θ_j >= 0`` at its lower
limit, ``<= 0`` at its upper limit). The measure is the Euclidean norm of what violates
this, in task units² per radian (length²/rad for a position).

For a stack, level ``k > 1`` is measured on the manifold that keeps the higher levels:
its gradient is corrected by the least-squares multipliers of the higher levels' free
columns, ``g + J_hᵀμ`` with ``μ = argmin |g_F + J_{h,F}ᵀ μ|``, and then measured as above.
Where the held rows are dependent on the free joints (``J_{h,F}`` rank deficient: a closed
loop such as two held feet with joints of both legs on limits) the multipliers are not
unique: :func:`held_multipliers` picks, among the least-squares ones, those that violate
the limit signs least, so the measure is zero exactly at a first-order stationary point.
The posture level is a regulariser and is not measured.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from qpcom.model import KinematicModel
from qpcom.tasks import check_tasks

__all__ = [
    "LIMIT_ATOL",
    "limit_masks",
    "projected_gradient_violation",
    "gradient_stationarity",
    "held_multipliers",
    "stationarity_levels",
    "stationarity",
    "STATIONARITY_ROUNDING",
    "stationarity_floor",
]

LIMIT_ATOL = 1e-12
"""A joint within this many radians of a limit counts as at that limit."""


STATIONARITY_ROUNDING = 64 * np.finfo(float).eps
"""Relative rounding of a stationarity: ``Jᵀe`` computed in floating point carries an
error of a few ``ε |J| |e|`` (and ``e = x* - x`` one of ``ε |x*|``), so below
:func:`stationarity_floor` a stationarity is rounding."""


def stationarity_floor(jacobians: Sequence[np.ndarray], errors: Sequence[np.ndarray]) -> float:
    """``STATIONARITY_ROUNDING · max_k |J_k|_F |e_k|``: the stationarity rounding leaves.

    [task units²/rad]. About 1e-14 for unit-scale figures and goals, far below any
    tolerance; it passes ``tol = 1e-10`` only for goals some 7 km from a 1 m figure,
    whose steps are then already at the border (the driver counts a stationarity under
    it as converged).
    """
    worst = 0.0
    for J, e in zip(jacobians, errors):
        # (norms multiplied, not their squares: the product of the squares of a far goal's
        # |e| and a large figure's |J| overflows)
        worst = max(worst, math.sqrt(float(np.vdot(J, J))) * math.sqrt(float(e.dot(e))))
    return STATIONARITY_ROUNDING * worst


def limit_masks(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, atol: float = LIMIT_ATOL):
    """Boolean masks (at_lower, at_upper) of the joints at a limit."""
    return q <= lower + atol, q >= upper - atol


def projected_gradient_violation(
    grad: np.ndarray, at_lower: np.ndarray, at_upper: np.ndarray
) -> np.ndarray:
    """Return the part of ``grad`` that violates first-order optimality on the box.

    ``min(g, 0)`` at a lower limit, ``max(g, 0)`` at an upper limit (so 0 on a locked
    joint, at both), ``g`` on a free joint. Any shape: (n,) or a stack (K, n).
    """
    v = grad.copy()
    np.minimum(v, 0.0, out=v, where=at_lower)
    np.maximum(v, 0.0, out=v, where=at_upper)
    return v


def _violation_sq(grad: np.ndarray, at_lower: np.ndarray, at_upper: np.ndarray) -> float:
    """Return ``|projected_gradient_violation|²`` of one (n,) gradient.

    A masked pass runs for a side only where that side has a joint (the same numbers).
    """
    lo, hi = np.count_nonzero(at_lower), np.count_nonzero(at_upper)
    if lo or hi:
        grad = grad.copy()
        if lo:
            np.minimum(grad, 0.0, out=grad, where=at_lower)
        if hi:
            np.maximum(grad, 0.0, out=grad, where=at_upper)
    return float(grad.dot(grad))


def gradient_stationarity(grad: np.ndarray, at_lower: np.ndarray, at_upper: np.ndarray) -> float:
    """Norm of :func:`projected_gradient_violation` for one level's gradient (n,)."""
    return math.sqrt(_violation_sq(grad, at_lower, at_upper))


SIGN_ITERS = 50
"""Active-set passes of :func:`held_multipliers` over the sign-violating bound joints."""


def held_multipliers(
    A: np.ndarray,
    g: np.ndarray,
    free: np.ndarray,
    at_lower: np.ndarray,
    at_upper: np.ndarray,
) -> np.ndarray:
    """Multipliers ``μ`` (m,) of held rows ``A`` (m, n) for a gradient ``g`` (n,).

    ``μ`` minimises ``|g_F + A_Fᵀ μ|`` over the free joints ``F``; where ``A_F`` has a
    left null space ``N`` (dependent rows), ``μ = μ_ls + N t`` leaves the free part
    unchanged, and ``t`` minimises the squared sign violations of ``g + Aᵀμ`` at the
    joints on a limit (``< 0`` at a lower one, ``> 0`` at an upper one), by an active set
    on the violated joints. With independent rows this is the least-squares ``μ``.
    """
    Af = A[:, free]
    if A.shape[0] == 0:
        return np.zeros(0)
    # One SVD gives the least-squares multipliers and the left null space of A_F.
    if Af.shape[1] == 0:
        U, sv, Vt = np.eye(A.shape[0]), np.zeros(0), np.zeros((0, 0))
    else:
        U, sv, Vt = np.linalg.svd(Af, full_matrices=Af.shape[0] > Af.shape[1])
    tol = (sv[0] if sv.size else 0.0) * max(Af.shape) * np.finfo(float).eps
    rank = int(np.count_nonzero(sv > tol))
    mu = -(U[:, :rank] / sv[:rank]) @ (Vt[:rank] @ g[free])
    bound = (at_lower | at_upper) & ~(at_lower & at_upper) & ~free
    if rank == A.shape[0] or not bound.any():
        return mu
    lo = at_lower[bound]
    b = (g + A.T @ mu)[bound]
    if not np.any(np.where(lo, b < 0.0, b > 0.0)):
        return mu  # no sign to repair: the least-squares multipliers serve
    N = U[:, rank:]
    C = (A.T @ N)[bound]
    t = np.zeros(N.shape[1])

    def violated(v: np.ndarray) -> np.ndarray:
        return np.where(lo, v < 0.0, v > 0.0)

    def cost(v: np.ndarray) -> float:
        w = np.where(violated(v), v, 0.0)
        return float(w.dot(w))

    v = b.copy()
    f = cost(v)
    for _ in range(SIGN_ITERS):
        act = violated(v)
        if not act.any():
            break
        dt = np.linalg.lstsq(C[act], -v[act], rcond=None)[0]
        step = 1.0
        while step > 1e-12:
            vt = b + C @ (t + step * dt)
            ft = cost(vt)
            if ft < f:
                break
            step *= 0.5
        else:
            break
        t = t + step * dt
        v, f = vt, ft
    return mu + N @ t


def stationarity_levels(
    jacobians: Sequence[np.ndarray],
    errors: Sequence[np.ndarray],
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    atol: float = LIMIT_ATOL,
    stop_above: float | None = None,
) -> list[float]:
    """Stationarity of each task level (see the module docstring).

    Parameters
    ----------
    jacobians, errors : per level, ``J_k`` (m_k, n) and ``e_k = x* - x`` (m_k,).
    q, lower, upper : (n,) posture and limits [rad].
    atol : distance [rad] within which a joint is at a limit.
    stop_above : when given, the list ends at the first level whose stationarity is
        above it (a convergence test needs no more; the lower levels' multipliers cost
        an SVD each).
    """
    at_lo, at_hi = limit_masks(q, lower, upper, atol)
    free = ~(at_lo | at_hi)
    out = []
    for k, (J, e) in enumerate(zip(jacobians, errors)):
        g = -(J.T @ e)
        if k > 0:
            Jh = np.vstack(jacobians[:k])
            if free.any():
                g = g + Jh.T @ held_multipliers(Jh, g, free, at_lo, at_hi)
        out.append(gradient_stationarity(g, at_lo, at_hi))
        if stop_above is not None and out[-1] > stop_above:
            break
    return out


def stationarity(model: KinematicModel, tasks, q, atol: float = LIMIT_ATOL) -> float:
    """Largest stationarity over the task levels of ``tasks`` at posture ``q``."""
    levels, _ = check_tasks(model, tasks)
    q = model.check_posture(q)
    fr = model.frames(q)
    evals = [t.evaluate(model, fr) for t in levels]
    return max(
        stationarity_levels(
            [J for _, J in evals], [e for e, _ in evals], q, model.lower, model.upper, atol
        )
    )
