"""One level QP's certified answer: a back end's answer is never trusted as returned.

Given a :class:`~qpcom.methods.qp.backends.base.LevelQP` and an answer ``(y, z)``
(``H y + g + Cᵀz = 0``, ``z < 0`` at a lower bound, ``z > 0`` at an upper one),
:func:`certify` recomputes

* ``primal``: the largest bound violation ``max(lo - C y, C y - hi, 0)``;
* ``dual``: ``|H y + g + Cᵀz|_inf``, with ``z`` zeroed where its sign is wrong or its row is
  off its bound by more than :data:`~qpcom.methods.qp.thresholds.ACTIVE_ATOL`, so that
  sign errors count;
* ``complementarity``: ``Σ |z_i| · min(slack_i, ACTIVE_ATOL)`` over the kept multipliers,
  ``slack_i`` the row's slack on its multiplier's side.

:func:`accept` turns an answer into a :class:`LevelResult`. With ``polish`` in the preset,
the active set the solver found is solved exactly (equality-constrained least squares)
and kept only when its certificate holds; failing that, a primal active-set method
started at the solver's answer (:func:`refine_active_set`) finishes the job; otherwise
the solver's own answer is kept. The level is ``ok`` when the kept answer's residuals are
within the preset's ``accept_primal`` / ``accept_dual`` (relative to the level's scale)
and either the solver said solved or a polished candidate was accepted.

Nothing a back end does escapes as an exception: :func:`solve_level` turns whatever the
call raises, and :func:`accept` an answer of the wrong type or shape, into a
:func:`failed_level` whose status says why; an answer with a non-finite entry counts as
not solved. Residual maxima propagate NaN (:func:`worst`), so a NaN residual is never
exact nor within a threshold.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, cast

import numpy as np
from scipy.linalg.lapack import dposv, dpotrf, dpotrs
from scipy.optimize import nnls

from qpcom.methods.pseudoinverse import dls_solve_2row
from qpcom.methods.qp.backends.base import Backend, LevelQP, QPAnswer
from qpcom.methods.qp.thresholds import (
    ACTIVE_ATOL,
    EXACT,
    OUTWARD_MULTIPLIER,
    RANGE_SPACE_PIVOT,
    REFINE_ITERS_PER_ROW,
    REFINE_ZERO,
)

__all__ = [
    "ACCEPTED",
    "WARM_STATUS",
    "Certificate",
    "LevelResult",
    "accept",
    "certify",
    "failed_level",
    "refine_active_set",
    "sign_multipliers",
    "solve_level",
    "warm_level",
    "WarmSets",
    "worst",
]

_max, _min = np.maximum.reduce, np.minimum.reduce

ACCEPTED = ("solver", "active set", "refined active set", "warm active set")
"""Which candidate a level kept: the solver's answer, the exact solve on the solver's
active set, the active-set refinement's KKT point, or the exact solve on the previous
step's active set (:func:`warm_level`, the solver not called)."""


def worst(*values: float) -> float:
    """Return the largest of ``values``, NaN when any of them is NaN.

    Python's ``max`` drops a NaN unless it comes first (``max(0.0, nan) == 0.0``); a
    residual that is NaN must never pass for a small one.
    """
    out = max(values)
    for v in values:
        if v != v:
            return v
    return out


@dataclass(slots=True)
class Certificate:
    """Residuals of an answer to a level QP, recomputed from the problem data (read-only).

    Attributes
    ----------
    primal : largest bound violation of ``C y`` (row units).
    dual : stationarity residual ``|H y + g + Cᵀz|_inf`` (objective units).
    complementarity : ``Σ |z_i| min(slack_i, ACTIVE_ATOL)`` (objective units).
    scale : the level's scale ``max(1, |H|_max, |g|_max)``.
    """

    primal: float
    dual: float
    complementarity: float
    scale: float

    def within(self, preset: dict[str, Any]) -> bool:
        """Whether the residuals are within the preset's acceptance thresholds."""
        s = self.scale
        return (
            self.primal <= preset["accept_primal"] * s
            and self.dual <= preset["accept_dual"] * s
            and self.complementarity <= preset["accept_dual"] * s
        )

    @property
    def exact(self) -> bool:
        """Whether every residual is at round-off (:data:`~qpcom.methods.qp.thresholds.EXACT`).

        Never for a NaN residual.
        """
        return worst(self.primal, self.dual, self.complementarity) <= EXACT * self.scale


@dataclass(slots=True)
class LevelResult:
    """One level's certified answer (read-only).

    Attributes
    ----------
    y : (p,) the kept answer.
    z : (r,) its row multipliers, or ``None``.
    certificate : the kept answer's residuals (:func:`certify`).
    ok : whether the level is accepted (see the module docstring).
    accepted : which candidate was kept, one of :data:`ACCEPTED`.
    status : the solver's status.
    solver_solved : the solver's own verdict.
    iterations : the solver's iterations.
    seconds : the solver's wall time [s].
    extra : solver-specific details.
    """

    y: np.ndarray
    z: np.ndarray | None
    certificate: Certificate
    ok: bool
    accepted: str
    status: str
    solver_solved: bool
    iterations: int
    seconds: float
    extra: dict[str, Any]

    @property
    def polished(self) -> bool:
        """Whether a polished candidate replaced the solver's answer."""
        return self.accepted != "solver"

    def as_dict(self) -> dict[str, Any]:
        """Return everything but ``y`` and ``z`` as a plain dictionary (for ``info``)."""
        c = self.certificate
        out = {
            "ok": self.ok,
            "accepted": self.accepted,
            "status": self.status,
            "solver_solved": self.solver_solved,
            "iterations": self.iterations,
            "seconds": self.seconds,
            "primal": c.primal,
            "dual": c.dual,
            "complementarity": c.complementarity,
            "scale": c.scale,
        }
        if self.extra:
            out["extra"] = dict(self.extra)
        return out


def sign_multipliers(
    level: LevelQP, grad: np.ndarray, act_lo: np.ndarray, act_hi: np.ndarray
) -> np.ndarray:
    """Multipliers (r,) of the rows ``act_lo`` (at ``lo``) and ``act_hi`` (at ``hi``).

    ``grad = H y + g``. On a box level ``z_A = -grad_A``; on general rows the multipliers
    of the right signs closest to stationarity, ``z_lo = -s``, ``z_hi = s``, ``s >= 0`` by
    nonnegative least squares (degenerate active sets, more active rows than freedom, are
    the rule below the first level). Zero on the other rows.
    """
    act = act_lo | act_hi
    z = np.zeros(level.rows)
    if not np.count_nonzero(act):
        return z
    if level.C is None:
        z[act] = -grad[act]
        return z
    sign = np.where(act_lo[act], -1.0, 1.0)
    s, _ = nnls((level.C[act] * sign[:, None]).T, -grad)
    z[act] = sign * s
    return z


def certify(
    level: LevelQP,
    y: np.ndarray,
    z: np.ndarray | None,
    slacks: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    grad: np.ndarray | None = None,
) -> Certificate:
    """Recompute the residuals of ``(y, z)`` for ``level`` (see the module docstring).

    Parameters
    ----------
    level : the level QP.
    y : (p,) answer.
    z : (r,) multipliers, or ``None``: then those of :func:`sign_multipliers` on the rows
        within ``ACTIVE_ATOL`` of a bound.
    slacks : ``level.slacks(y)`` when already computed.
    grad : ``H y + g`` (p,) when already computed (a new array: it is updated in place).
    """
    _, slack_lo, slack_hi = level.slacks(y) if slacks is None else slacks
    # (ufunc reductions: the ndarray methods cost a Python wrapper call each)
    primal = worst(-float(_min(slack_lo)), -float(_min(slack_hi)), 0.0) if slack_lo.size else 0.0
    if grad is None:
        grad = level.H.dot(y)
        grad += level.g
    if z is None:
        act_lo = slack_lo <= ACTIVE_ATOL
        z = sign_multipliers(level, grad, act_lo, (slack_hi <= ACTIVE_ATOL) & ~act_lo)
    if not np.count_nonzero(z):
        # no multiplier: stationarity is the gradient itself and the complementarity is
        # zero, what the general formulas below give for z = 0, for less work
        stat = grad
        comp = 0.0
    else:
        # a multiplier of the wrong sign (or on a row off its bound) certifies nothing:
        # drop it, so that it shows in `dual`
        # (a product, not a selection: a NaN multiplier stays NaN)
        off = np.where(z < 0, slack_lo, slack_hi)  # each row's slack on its multiplier's side
        zc = z * ~(off > ACTIVE_ATOL)
        if level.C is None:
            grad += zc
        else:
            grad += level.C.T.dot(zc)
        stat = grad
        # zc != 0 only where that slack is <= the active tolerance (finite); the slack on
        # the multiplier's side, not the nearer one: a row narrower than the tolerance held
        # on one bound with the other bound's multiplier must not pass
        np.minimum(off, ACTIVE_ATOL, out=off)
        comp = float(np.abs(zc).dot(np.maximum(off, 0.0, out=off)))
    return Certificate(primal, float(_max(np.abs(stat))) if stat.size else 0.0, comp, level.scale)


def _spd_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return ``A⁺ b`` for a symmetric positive semidefinite ``A``.

    One Cholesky solve (LAPACK ``dposv``, the upper triangle) when ``A`` is positive
    definite, as every box level's ``H = JᵀJ + λ²I`` (and its principal submatrices) is
    for ``λ > 0``; otherwise (``λ = 0``: ``A`` singular) the minimum-norm least-squares
    solution. (An LU solve of a singular ``A`` returns a huge, meaningless answer
    rather than failing.)
    """
    _, x, info = dposv(A, b)
    if info == 0:
        return x
    return np.linalg.lstsq(A, b, rcond=None)[0]


_LSQ = tuple[np.ndarray, np.ndarray, float, float]
"""``LevelQP.lsq``'s type (made once: a subscripted generic costs a call to build)."""


def _two_row_lsq(level: LevelQP) -> bool:
    """Whether ``level`` is a box level in two-row damped least-squares form (``level.lsq``)."""
    return level.lsq is not None and level.lsq[0].shape[0] == 2


def _lsq_box_solve(
    level: LevelQP, act_lo: np.ndarray, act: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """:func:`_box_polish` of a two-row damped least-squares level in the task space, or ``None``.

    ``y_A = b`` and ``y_F = J_F⁺(r - J_A b)`` with the damped pseudo-inverse of the free
    columns (rank threshold ``rank_tol``) in the closed form a CIC pass uses
    (:func:`~qpcom.methods.pseudoinverse.dls_solve_2row` on the Jacobian with the fixed
    columns zeroed), so that a QP step and a CIC step on the same active set agree to
    rounding, with the same rank decision. At a singular border, where ``Jᵀr`` vanishes, a
    primal solve of ``H_FF y_F = …`` leaves a rounding error that the next steps amplify.
    ``None`` where the level has no two-row least-squares form or has no
    more free unknowns than task rows. (More rows go to the primal solve: an SVD of the
    free columns costs more and is not more accurate there.) Undamped (``λ = 0``), the
    level's minimisers are not unique: this one is the pseudo-inverse's, of minimum norm.
    Also returns ``H y + g``, which the multipliers are read from, for the certificate.
    """
    if not _two_row_lsq(level):
        return None
    J, r, damping, rank_tol = cast(_LSQ, level.lsq)
    n_act = np.count_nonzero(act)
    if 2 >= J.shape[1] - n_act:
        return None
    if n_act:
        y = np.where(act_lo, level.lo, np.where(act, level.hi, 0.0))  # zero on the free rows
        r = r - J.dot(y)
        Jf = J * ~act
    else:
        y, Jf = np.zeros(level.p), J
    y += dls_solve_2row(Jf, r, damping, rank_tol)  # exactly zero on the zeroed columns
    grad = level.H.dot(y)
    grad += level.g
    z = grad * act
    return y, np.negative(z, out=z), grad


def _box_polish(
    level: LevelQP, act_lo: np.ndarray, act: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Solve a box level exactly with the rows ``act`` on their bounds.

    Rows ``act`` sit on ``lo`` where ``act_lo``, else on ``hi``: ``y_A = b``,
    ``H_FF y_F = -(g_F + H_FA b)``, multipliers ``z_A = -(H y + g)_A`` (zero on the free
    rows). An empty active set is one solve ``H y = -g``. A two-row damped least-squares
    level (``level.lsq``) with more free rows than task rows solves in the task space
    instead (:func:`_lsq_box_solve`).
    """
    out = _lsq_box_solve(level, act_lo, act)
    if out is not None:
        return out[0], out[1]
    return _primal_box_polish(level, act_lo, act)


def _primal_box_polish(
    level: LevelQP, act_lo: np.ndarray, act: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_box_polish`'s solve in the joint space: ``H_FF y_F = -(g_F + H_FA b)``."""
    H, g = level.H, level.g
    z = np.zeros(level.p)
    ai = act.nonzero()[0]
    if not ai.size:
        return _spd_solve(H, -g), z
    y = np.where(act_lo, level.lo, level.hi)  # the free rows' entries are replaced below
    b = y[ai]
    fi = (~act).nonzero()[0]
    if fi.size:
        H_F = H[fi]  # the free rows; H_F[:, fi] = H_FF, H_F[:, ai] = H_FA
        rhs = H_F[:, ai].dot(b)
        rhs += g[fi]
        y[fi] = _spd_solve(H_F[:, fi], np.negative(rhs, out=rhs))
    grad_A = H[ai].dot(y)
    grad_A += g[ai]
    z[ai] = np.negative(grad_A, out=grad_A)
    return y, z


def _cholesky(A: np.ndarray) -> np.ndarray | None:
    """Upper Cholesky factor ``R`` (``A = RᵀR``), or None where it is not safe.

    None unless every pivot is at least
    :data:`~qpcom.methods.qp.thresholds.RANGE_SPACE_PIVOT` times the largest (a pivot
    ratio that small says ``A`` is nearly singular; a NaN fails the test too).
    """
    R, info = dpotrf(A, lower=0, clean=1)
    if info != 0:
        return None
    d = np.abs(R.diagonal())
    if not d.size or not float(_min(d)) >= RANGE_SPACE_PIVOT * float(_max(d)):
        return None
    return cast(np.ndarray, R)


def _range_space(
    level: LevelQP, ai: np.ndarray, b: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(y, z_A)`` of ``min ½yᵀHy + gᵀy`` s.t. ``C_A y = b`` (rows ``ai``), or None.

    The range-space method: ``X = H⁻¹[g, C_Aᵀ]``, the Schur complement
    ``S = C_A H⁻¹ C_Aᵀ``, ``S μ = -(b + C_A H⁻¹ g)``, ``y = -H⁻¹(g + C_Aᵀμ)``, ``z_A = μ``
    (``H y + g + C_Aᵀ z_A = 0``); with no active row ``y = -H⁻¹ g``. None where ``H`` or
    ``S`` is not safely positive definite (:func:`_cholesky`: no damping, or dependent
    active rows). Not backward stable (its error grows with ``cond(H) cond(S)``): only
    :func:`warm_level` uses it, which keeps an answer only if it certifies at round-off.
    """
    R = _cholesky(level.H)
    if R is None:
        return None
    if not ai.size:
        y, info = dpotrs(R, level.g)
        return (np.negative(y, out=y), np.zeros(0)) if info == 0 else None
    Ca = cast(np.ndarray, level.C)[ai]
    X, info = dpotrs(R, np.column_stack((level.g, Ca.T)))
    if info != 0:
        return None
    Rs = _cholesky(Ca.dot(X[:, 1:]))
    if Rs is None:
        return None
    mu, info = dpotrs(Rs, -(b + Ca.dot(X[:, 0])))
    if info != 0:
        return None
    y = X[:, 1:].dot(mu)
    y += X[:, 0]
    return np.negative(y, out=y), mu


def _rows_polish(
    level: LevelQP, act_lo: np.ndarray, act: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Solve a general-rows level (rows ``C = level.C``) exactly with ``act`` on their bounds.

    The KKT system ``[H Caᵀ; Ca 0] (y, ·) = (-g, b)`` in least squares (the active rows
    may be dependent), multipliers by :func:`sign_multipliers`.
    """
    C = cast(np.ndarray, level.C)  # only general-rows levels come here
    b = np.where(act_lo, level.lo, level.hi)[act]
    Ca = C[act]
    m = Ca.shape[0]
    K = np.block([[level.H, Ca.T], [Ca, np.zeros((m, m))]])
    y = np.linalg.lstsq(K, np.concatenate((-level.g, b)), rcond=None)[0][: level.p]
    if not m:
        return y, np.zeros(level.rows)
    return y, sign_multipliers(level, level.H @ y + level.g, act_lo & act, act & ~act_lo)


def _polish_candidates(
    level: LevelQP, z: np.ndarray | None, slacks: tuple[np.ndarray, np.ndarray, np.ndarray]
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Exact solves on the active set the solver found: yields ``(y, z)`` candidates.

    First every row within ``ACTIVE_ATOL`` of a bound whose multiplier does not point
    inward, then only those with a strictly outward multiplier, then the rows whose
    multiplier points outward by more than ``OUTWARD_MULTIPLIER`` times the level's scale,
    at any distance from their bound (a first-order solver can stop a few 1e-6 short of a
    bound whose multiplier is clearly outward), provided that bound is finite. No set
    takes an infinite bound as active (the first two sets cannot: the slack to an
    infinite bound is infinite). A set equal to the one before it is not solved twice.
    ``z`` is the solver's multipliers (``None``: none, all taken as zero).
    """
    _, slack_lo, slack_hi = slacks
    if z is None:
        z = np.zeros(level.rows)
    near_lo = slack_lo <= ACTIVE_ATOL
    near_hi = slack_hi <= ACTIVE_ATOL
    polish = _box_polish if level.C is None else _rows_polish
    if np.count_nonzero(near_lo) or np.count_nonzero(near_hi):
        first = (near_lo & (z <= 0), near_hi & (z >= 0))
        yield polish(level, first[0] & ~first[1], first[0] | first[1])
        second = (near_lo & (z < 0), near_hi & (z > 0))
        if np.count_nonzero(second[0] ^ first[0]) or np.count_nonzero(second[1] ^ first[1]):
            yield polish(level, second[0] & ~second[1], second[0] | second[1])
    else:  # no row near a bound: the first two sets are both empty
        first = second = (near_lo, near_hi)
        yield polish(level, near_lo, near_lo)
    zt = OUTWARD_MULTIPLIER * level.scale
    third = ((z < -zt) & (level.lo > -np.inf), (z > zt) & (level.hi < np.inf))
    if np.count_nonzero(third[0] ^ second[0]) or np.count_nonzero(third[1] ^ second[1]):
        yield polish(level, third[0] & ~third[1], third[0] | third[1])


def refine_active_set(level: LevelQP, y0: np.ndarray) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Run a primal active-set method from ``y0``; yield one ``(y, z)`` KKT point.

    The start is ``y0`` (non-finite entries zeroed) shrunk towards the zero step,
    ``y = t y0`` with the largest ``t <= 1`` that is feasible (``lo <= 0 <= hi``, so
    ``t = 0`` always is). Then the textbook iteration (Nocedal & Wright, Alg. 16.3) with
    an empty working set ``W``: the equality-constrained step ``p`` of
    ``min ½(y+p)ᵀH(y+p) + gᵀ(y+p)`` s.t. ``C_W p = 0`` (KKT system, least squares); if
    ``p ≠ 0``, move ``y += α p`` with the largest feasible ``α <= 1`` and add the blocking
    row; if ``p = 0``, the multipliers ``λ`` of ``H y + g + C_Wᵀλ = 0`` either all point
    outward (``λ <= 0`` at ``lo``, ``>= 0`` at ``hi``: optimal, yielded) or the most
    inward one leaves ``W`` (while steps have zero length, the first one: Bland's rule,
    no cycling on degenerate vertices). Iterates stay feasible, and ``W`` stays linearly
    independent even where the rows are not (below the first level ``C = Z`` has ``n``
    dependent rows for ``n - r`` unknowns). At most
    :data:`~qpcom.methods.qp.thresholds.REFINE_ITERS_PER_ROW` × rows iterations; nothing
    is yielded if they run out. Like every candidate, the pair is certified by the caller.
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
    # H ≻ 0 and independent working rows: a nonsingular KKT matrix. Without damping H is
    # singular, and so may K be, which an LU solve does not detect: least squares then
    definite = dpotrf(H, lower=0, clean=0)[1] == 0
    for _ in range(REFINE_ITERS_PER_ROW * rows + 2):
        act = side != 0
        Ca = C[act]
        m = Ca.shape[0]
        K = np.block([[H, Ca.T], [Ca, np.zeros((m, m))]])
        rhs = np.concatenate((-(H @ y + g), np.zeros(m)))
        try:
            sol = np.linalg.solve(K, rhs) if definite else None
        except np.linalg.LinAlgError:  # (independent working rows: not expected)
            sol = None
        if sol is None:
            sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
        step, lam = sol[: level.p], sol[level.p :]  # λ: multipliers at y + step
        size = float(np.abs(step).max(initial=0.0))
        if size > REFINE_ZERO * max(1.0, float(np.abs(y).max(initial=0.0))):
            cp = C @ step
            moving = ~act & (np.abs(cp) > REFINE_ZERO * size)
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
        wrong = np.flatnonzero(act)[lam * sign < 0]
        side[wrong[0] if stalled else np.flatnonzero(act)[int(np.argmin(lam * sign))]] = 0


def failed_level(level: LevelQP, status: str, answer: QPAnswer | None = None) -> LevelResult:
    """Return a failed level: no usable answer (the back end raised or answered garbage).

    ``y`` is the zero step, the residuals are infinite, ``ok`` is false and ``status``
    says why; the solver's iterations, time and details come from ``answer`` when there is
    one.
    """
    inf = np.inf
    return LevelResult(
        np.zeros(level.p),
        None,
        Certificate(inf, inf, inf, level.scale),
        False,
        "solver",
        status,
        False,
        answer.iterations if answer is not None else 0,
        answer.seconds if answer is not None else 0.0,
        answer.extra if answer is not None else {},
    )


def _malformed(level: LevelQP, answer: Any) -> str | None:
    """Why ``answer`` is not a :class:`QPAnswer` to ``level`` (wrong type or shape), or ``None``."""
    if isinstance(answer, QPAnswer):
        y, z = answer.y, answer.z
        if (
            type(y) is np.ndarray
            and y.dtype.kind == "f"
            and y.shape == level.g.shape
            and (z is None or (type(z) is np.ndarray and z.dtype.kind == "f" and z.ndim == 1))
            and (z is None or z.shape[0] == level.rows)
        ):
            return None  # (the common case, checked in one expression)
    else:
        return f"back end answer is a {type(answer).__name__}, not a QPAnswer"
    for label, v, size in (("y", answer.y, level.p), ("z", answer.z, level.rows)):
        if v is None and label == "z":
            continue
        if not isinstance(v, np.ndarray) or v.dtype.kind != "f":
            return f"back end answer {label} is a {type(v).__name__}, not a float array"
        if v.shape != (size,):
            return f"back end answer {label} has shape {v.shape}, expected ({size},)"
    return None  # an ndarray subclass of the right shape


def accept(
    level: LevelQP, answer: QPAnswer, preset: dict[str, Any], exact_answers: bool = True
) -> LevelResult:
    """Certify ``answer`` to ``level``, polished where the preset says so.

    With ``polish`` on, a polished candidate replaces the solver's answer whenever its
    own certificate holds: a first-order solver's residual ``ε`` can leave an error
    ``ε/λ²`` in the step along the nearly singular directions of ``H = JᵀJ + λ²I``, the
    polish removes it. A solved answer whose residuals are already at round-off (an
    active-set solver's can be, ``exact_answers``) is kept as it is; the answer of a
    first-order solver (``exact_answers=False``), and a solved answer off a bound by more
    than round-off, goes to the polish directly and is certified only if no polished
    candidate is accepted. The polish tries the cheap candidates first and stops at the
    first whose certificate holds, so a level is usually certified once: the exact solve
    on the active set of the solver's own multipliers. A two-row box level in
    least-squares form (``level.lsq``, a CoM or point task) is always polished when the
    polish is on, even after an exact answer: its exact solve is the damped
    pseudo-inverse's (:func:`_lsq_box_solve`), so its step is the CIC kernel's to
    rounding whatever the back end.

    An answer of the wrong type or shape is a :func:`failed_level`. An answer with a
    non-finite entry in ``y`` or ``z`` is not solved, whatever the solver said (its
    status says ``non-finite answer``; a non-finite ``z`` is dropped): only a polished
    candidate can then be accepted.
    """
    bad = _malformed(level, answer)
    if bad is not None:
        return failed_level(level, bad, answer if isinstance(answer, QPAnswer) else None)
    y, z = answer.y, answer.z
    solved, status = bool(answer.solved), answer.status
    finite = np.count_nonzero(np.isfinite(y)) == y.shape[0]
    finite_z = z is None or np.count_nonzero(np.isfinite(z)) == z.shape[0]
    if not (finite and finite_z):
        z = z if finite_z else None
        solved = False
        status = f"{status} (non-finite answer)"
    polish = bool(preset["polish"])
    cert = None
    slacks = None
    if finite:
        slacks = level.slacks(y)
        if not polish:
            cert = certify(level, y, z, slacks)
        elif exact_answers and solved and not _two_row_lsq(level):
            # an answer off its bounds by more than round-off cannot be exact: the polish
            # (or, failing it, the certificate at the end) without a certificate first.
            # (A two-row least-squares box level is always polished: its task-space solve
            # is the CIC kernel's, more accurate at a singular border than a primal solve.)
            _, slack_lo, slack_hi = slacks
            off = -min(float(_min(slack_lo)), float(_min(slack_hi)), 0.0) if level.rows else 0.0
            if off <= EXACT * level.scale:
                cert = certify(level, y, z, slacks)
    else:
        cert = Certificate(np.inf, np.inf, np.inf, level.scale)
    accepted = "solver"
    ok = None
    if polish and not (solved and cert is not None and cert.exact):
        routes: list[tuple[str, Iterator[tuple[np.ndarray, np.ndarray]]]] = []
        if slacks is not None:
            routes.append(("active set", _polish_candidates(level, z, slacks)))
        start = y if finite else np.zeros(level.p)
        routes.append(("refined active set", refine_active_set(level, start)))
        for route, candidates in routes:
            for cy, cz in candidates:
                ccert = certify(level, cy, cz)
                if ccert.within(preset):
                    y, z, cert, accepted, ok = cy, cz, ccert, route, True
                    break
            if accepted != "solver":
                break
    if cert is None:  # a first-order answer that no polished candidate replaced
        cert = certify(level, y, z, slacks)
    if ok is None:  # the solver's answer kept
        ok = solved and cert.within(preset)
    return LevelResult(
        y,
        z,
        cert,
        ok,
        accepted,
        status,
        solved,
        answer.iterations,
        answer.seconds,
        answer.extra,
    )


WarmSets = dict[tuple[int, tuple[int, int | None]], tuple[np.ndarray, np.ndarray]]
"""A step solver's memory of each level's last active set: ``(slot, shape) -> (at lo, at hi)``."""

WARM_STATUS = "not called: the previous step's active set is optimal"
"""Status of a level kept from the previous step's active set (:func:`warm_level`)."""


def warm_level(level: LevelQP, at_lo: np.ndarray, at_hi: np.ndarray) -> LevelResult | None:
    """Solve a level exactly on a known active set; keep it only if its certificate is exact.

    ``at_lo``, ``at_hi`` (r,) mark the rows held on ``lo`` and on ``hi`` (the previous
    step's active set of this level). The candidate is the polish's exact solve on that
    set on a box level, the range-space solve (:func:`_range_space`) on general rows; with
    residuals at round-off (:attr:`Certificate.exact`: every row within its bounds, every
    multiplier of its row's sign, stationarity at round-off) it is the level's minimiser
    (the KKT point of a convex QP; the unique one for ``H ≻ 0``), the very candidate the
    polish would keep after a solver found that set. ``None`` when it is not exact or
    cannot be computed: the solver then solves the level.
    """
    act = at_lo | at_hi
    grad = None  # H y + g where the solve has it (a two-row level's task-space solve)
    if level.C is None:
        task_space = _lsq_box_solve(level, at_lo, act)
        if task_space is not None:
            y, z, grad = task_space
        else:
            y, z = _primal_box_polish(level, at_lo, act)
    else:
        # the range-space solve (cheap, but exact only when H and the active rows are well
        # conditioned: then the certificate below keeps it; otherwise the solver)
        ai = act.nonzero()[0]
        ranged = _range_space(level, ai, np.where(at_lo, level.lo, level.hi)[ai])
        if ranged is None:
            return None
        y, z = ranged[0], np.zeros(level.rows)
        z[ai] = ranged[1]
    cert = certify(level, y, z, grad=grad)
    if not cert.exact:
        return None
    return LevelResult(y, z, cert, True, "warm active set", WARM_STATUS, False, 0, 0.0, {})


def _remember(warm: WarmSets, key: tuple[int, tuple[int, int | None]], level: LevelQP,
              res: LevelResult) -> None:  # fmt: skip
    """Keep the active set of an accepted level whose multipliers are exact.

    The rows with a multiplier on a finite bound: ``z < 0`` at ``lo``, ``z > 0`` at ``hi``
    (a polished candidate's, or an exact answer's); nothing for any other level.
    """
    z = res.z
    if not res.ok or z is None or not (res.polished or res.certificate.exact):
        warm.pop(key, None)
        return
    warm[key] = ((z < 0) & (level.lo > -np.inf), (z > 0) & (level.hi < np.inf))


def solve_level(
    backend: Backend,
    level: LevelQP,
    preset: dict[str, Any],
    slot: int = 0,
    warm: WarmSets | None = None,
) -> LevelResult:
    """Solve ``level`` with ``backend`` and certify the answer (:func:`accept`).

    ``slot`` is the back end's warm-start slot (the level's index in the step,
    :meth:`~qpcom.methods.qp.backends.base.Backend.solve`). With ``warm`` (a step
    solver's memory, updated here) and the polish on, the level's active set at the
    previous step is tried first (:func:`warm_level`): at a border, where one step's
    active set is the next one's, the level is then kept without calling the solver. On
    general rows (a level below the first) that exact solve is the range-space method
    (:func:`_range_space`), kept only at round-off; where it cannot be trusted (no
    damping, dependent active rows, ill conditioning) the solver solves the level. The
    back end's call is contained: whatever it raises is a :func:`failed_level` whose
    status is the exception (``"RuntimeError: ..."``), never an exception of the step
    (nor is whatever the exact solve of the previous set raises: the solver then runs).
    """
    if not level.scale < math.inf:  # NaN: non-finite H or g (a hand-built bad problem)
        return failed_level(level, "non-finite level data (NaN or inf in H or g)")
    key = (slot, level.shape_key)
    if warm is not None and preset["polish"]:
        prev = warm.get(key)
        if prev is not None:
            try:
                res = warm_level(level, *prev)
            except Exception:  # noqa: BLE001 - garbage in the level: the solver's to report
                res = None
            if res is not None:
                return res
    try:
        answer = backend.solve(level, slot)
    except Exception as e:  # noqa: BLE001 - any back-end failure is a failed level
        if warm is not None:
            warm.pop(key, None)
        return failed_level(level, f"{type(e).__name__}: {e}")
    res = accept(level, answer, preset, backend.exact_answers)
    if warm is not None:
        _remember(warm, key, level, res)
    return res
