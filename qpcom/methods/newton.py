"""The second-order finish: a projected Newton step on ``f(θ) = ½|x(θ) - x*|²``.

With the residual ``r = x(θ) - x*`` the gradient is ``g = Jᵀr`` and the exact Hessian
``H = JᵀJ + sum_d r_d ∂²x_d/∂θ∂θ`` (the curvature term a pseudo-inverse step ignores;
for the CoM it comes from the subtree sums, :mod:`qpcom.kinematics`). Joints at a limit
whose gradient pushes outward are held; on the others the step solves
``H_FF d_F = -g_F`` when ``H_FF`` is positive definite (a Cholesky factorisation that
succeeds with a pivot above ``PD_RTOL · max diag``). The step is then cut back along the
projection on the box until the Armijo condition holds. Where any of this fails the
driver falls back to the method's own step. A joint step bound (the driver's
``max_joint_step``, and at most :data:`MAX_JOINT_TURN`) scales the direction down first
(:func:`bounded`): the box projection only shortens a joint's displacement, so every
trial keeps the bound.

Scope: one task level (CoM, effector position or orientation) and nothing below it. A
stack of task levels, or one task level with a posture level below it (on a figure with
second derivatives), is finished by :mod:`qpcom.methods.sqp`. A level whose Hessian is
only semidefinite at its solution (a 3-D figure that can turn about the line through its
CoM, as on a ball joint at its base) can be slightly indefinite on the way there (on such
a figure the probe measured -1e-5 after 500 steps): it then gets no Newton step, and the
method's first-order steps approach slowly. A :class:`~qpcom.tasks.PostureTask` below it
makes it a stack, finished by the SQP, which modifies such a Hessian (and minimises the
posture level on the solution set).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MAX_JOINT_TURN",
    "bounded",
    "step_fraction",
    "newton_direction_from",
    "negative_curvature_direction",
    "projected_search",
    "PD_RTOL",
    "ARMIJO",
    "MAX_HALVINGS",
    "ROUNDING",
    "NEG_CURVATURE_RTOL",
    "ESCAPE_RTOL",
    "MAX_JOINTS",
    "escape_saddle",
]

PD_RTOL = 1e-10
ARMIJO = 1e-4
MAX_HALVINGS = 30
ROUNDING = 1e3 * np.finfo(float).eps
"""Relative size of ``f`` below which a decrease is rounding noise."""
NEG_CURVATURE_RTOL = 1e-8
"""An eigenvalue below ``-NEG_CURVATURE_RTOL · max(1, ‖H‖)`` is negative curvature."""


MAX_JOINT_TURN = float(np.pi)
"""Largest joint step of a second-order step [rad]: half a turn. The kinematics repeat
every turn, so a quadratic model's step beyond it says nothing of the figure (on the
two-link arm a Newton step turned its unlimited elbow by 44 rad, seven turns, to the
angle a step of -0.08 rad reaches)."""


def step_fraction(
    d: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, bound: float
) -> float:
    """Largest ``t <= 1`` whose projected step ``P(q + t d) - q`` moves no joint beyond ``bound``.

    A joint whose room towards its bound in the direction of ``d_i`` is at most
    ``bound`` never moves further than that (the box projection stops it); any other
    needs ``t |d_i| <= bound``. Where no joint constrains it (``bound = inf``): 1.
    """
    if bound == np.inf:
        return 1.0
    a = np.abs(d)
    if not float(np.maximum.reduce(a, initial=0.0)) > bound:
        return 1.0  # (the common case, a short step: no joint to look at)
    room = np.where(d > 0, upper - q, q - lower)  # towards the bound d points to
    need = (room > bound) & (a > bound)
    if not np.count_nonzero(need):
        return 1.0
    return float(bound / a[need].max())


def bounded(
    d: np.ndarray, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, bound: float
) -> np.ndarray:
    """Return ``d`` scaled by :func:`step_fraction` (``d`` itself where that is 1).

    The direction is kept; every trial ``P(q + α d)``, ``α <= 1``, then moves no joint by
    more than ``bound`` (the projection only shortens a joint's displacement).
    """
    t = step_fraction(d, q, lower, upper, bound)
    return d if t == 1.0 else d * t


def _cholesky_or_none(H: np.ndarray) -> np.ndarray | None:
    """Lower Cholesky factor of ``H``, or ``None`` where ``H`` is not positive definite."""
    try:
        return np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        return None


def newton_direction_from(
    J: np.ndarray, g: np.ndarray, at_lo: np.ndarray, at_hi: np.ndarray, curvature_block
) -> np.ndarray | None:
    """Projected Newton direction (n,), or ``None`` where the free Hessian is not PD.

    From the gradient ``g = Jᵀr`` (n,) and the masks of the joints at their lower and
    upper limits: joints at a limit whose gradient pushes outward are held.

    ``curvature_block(free)`` returns the curvature term on the free joints: the whole
    (n, n) matrix for ``free=None`` (no joint held), else its ``(free, free)`` block, so a
    caller that builds the curvature itself builds only the block it needs.
    """
    held = (at_lo & (g > 0)) | (at_hi & (g < 0)) | (at_lo & at_hi)
    nheld = np.count_nonzero(held)
    if nheld == held.shape[0]:
        return None
    if nheld:
        free = ~held
        Jf = J[:, free]
        H = Jf.T @ Jf + curvature_block(free)
        gf = g[free]
    else:
        free = None
        H = J.T @ J + curvature_block(None)
        gf = g
    L = _cholesky_or_none(H)
    if L is None:
        return None
    if L.diagonal().min() ** 2 <= PD_RTOL * max(float(H.diagonal().max()), 1e-300):
        return None
    df = np.linalg.solve(H, -gf)
    if free is None:
        d = df
    else:
        d = np.zeros(g.shape[0])
        d[free] = df
    if g @ d >= 0.0:
        return None
    return d


def projected_search(f, q: np.ndarray, f0: float, g: np.ndarray, d: np.ndarray, lower, upper):
    """Armijo search along the projection of ``q + α d`` on the box.

    Returns ``(q_new, f_new)`` or ``None`` when no ``α = 2^-k`` gives sufficient decrease.
    ``f`` maps a posture to the merit value.
    """
    alpha = 1.0
    qn = np.minimum(np.maximum(q + d, lower), upper)
    predicted = -float(g @ (qn - q))
    if 0.0 <= predicted <= ROUNDING * abs(f0):
        # The decrease the quadratic model predicts is below what f can resolve: the
        # Armijo test would compare rounding noise. Take the full step unless f visibly
        # grows (the step is tiny there, and the model is exact to that order).
        fn = f(qn)
        if fn <= f0 + ROUNDING * abs(f0):
            return qn, fn
    for _ in range(MAX_HALVINGS):
        qn = np.minimum(np.maximum(q + alpha * d, lower), upper)
        fn = f(qn)
        if fn <= f0 + ARMIJO * float(g @ (qn - q)):
            return qn, fn
        alpha *= 0.5
    return None


def negative_curvature_direction(
    J: np.ndarray,
    curvature: np.ndarray,
    q: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    atol: float,
    grad: np.ndarray | None = None,
) -> np.ndarray | None:
    """Return a unit direction of negative curvature of ``f`` on the free joints.

    At a first-order stationary point that is a maximum or a saddle of ``f`` (the
    stretched arm pointing away from a goal behind it is one), the Hessian on the free
    joints has an eigenvalue below ``-NEG_CURVATURE_RTOL · max(1, ‖H‖)``; moving along its
    eigenvector lowers ``f`` to second order. Returns ``None`` at a local minimum.
    """
    free = (q > lower + atol) & (q < upper - atol)
    if not free.any():
        return None
    Jf = J[:, free]
    H = Jf.T @ Jf + curvature[np.ix_(free, free)]
    if _cholesky_or_none(H) is not None:
        return None  # positive definite: no negative eigenvalue (a cheap test first)
    w, V = np.linalg.eigh(H)
    if w[0] >= -NEG_CURVATURE_RTOL * max(1.0, float(np.abs(w).max())):
        return None
    d = np.zeros_like(q)
    d[free] = V[:, 0]
    if grad is not None and grad @ d > 0:
        d = -d
    return d


MAX_JOINTS = 600
"""Largest figure the finish runs on: its dense factorisation costs O(n³) a step (about
0.1 s at 2000 joints on one core), so above this the driver takes the method's steps and
says so (a :class:`~qpcom.errors.QpcomWarning` and the result's ``finish``)."""

ESCAPE_RTOL = 1e-10
"""An escape from a maximum or saddle must lower the merit by this fraction of it."""


def escape_saddle(
    merit,
    q: np.ndarray,
    J: np.ndarray,
    curvature: np.ndarray,
    grad: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    atol: float,
    max_joint_step: float = np.inf,
) -> np.ndarray | None:
    """Leave a first-order stationary point that is a maximum or a saddle of ``f``.

    Along the direction of most negative curvature (:func:`negative_curvature_direction`,
    oriented downhill, a unit vector scaled to ``½`` and then to the joint step bound,
    :func:`bounded`), projected on the box, the first of its halvings ``2^-k`` that lowers
    the ``merit`` by more than ``ESCAPE_RTOL`` of it gives the new posture.

    Parameters
    ----------
    merit : callable
        Posture (n,) -> merit value.
    q : (n,) array
        The stationary posture [rad].
    J, curvature : (m, n) and (n, n) arrays
        The task Jacobian and the curvature term of the Hessian at ``q``.
    grad : (n,) array
        The gradient of ``f`` at ``q``.
    lower, upper : (n,) arrays
        Joint limits [rad].
    atol : float
        Distance to a limit under which a joint counts as at it [rad].
    max_joint_step : float
        Bound on each joint's step [rad] (``inf``: none).

    Returns
    -------
    (n,) array or None
        The new posture, or ``None`` at a local minimum.
    """
    d = negative_curvature_direction(J, curvature, q, lower, upper, atol, grad)
    if d is None:
        return None
    d = bounded(0.5 * d, q, lower, upper, max_joint_step)
    f0 = merit(q)
    alpha = 1.0
    for _ in range(MAX_HALVINGS):
        qn = np.clip(q + alpha * d, lower, upper)
        if merit(qn) < f0 - ESCAPE_RTOL * max(f0, 1e-300):
            return qn
        alpha *= 0.5
    return None
