"""Batched mode: many CoM goals advanced together by one vectorised step.

:func:`solve_batch` runs the algorithm of the step driver (:func:`qpcom.solve`) for
``K`` CoM goals at once on one model (a chain or a tree). Every quantity carries a
leading goal axis ``(K, ...)`` and the driver's per-goal decisions become masks:

* the forward kinematics and the kinetic Jacobian of every goal's posture in one call of
  the library's kernels (:mod:`qpcom.kinematics`), and the stationarity test of
  :mod:`qpcom.optimality`;
* the second-order finish (``finish="newton"``): the projected Newton direction on the
  free joints with the exact Hessian ``JᵀJ - T·r`` stacked over the goals (held joints
  become identity rows, which leaves the free block's factorisation unchanged), its
  positive-definiteness test and the projected Armijo search;
* otherwise the method's first-order step, the two-row case of
  :func:`~qpcom.methods.cic.cic_step` in lock step, every goal making its own passes
  (the closed-form 2x2 damped pseudo-inverse vectorised): the CIC loop with per-goal
  "over range" flags and, for ``cic-active``, the release phase; for ``cic-active`` with
  damping, the goals whose previous step's set holds joints off their bound, and those
  whose second pass or release phase shows a cascade, go to the Newton passes on the
  task-space dual and their exact line searches, row by row (``cic_step``'s rule); then
  the commit with the snap to the limits and the backtracking safeguard;
* the escape from first-order maxima and saddles, goal by goal (rare).

Each goal therefore takes the driver's steps, to rounding. On converged runs the
final points agree to rounding (tested); on a run that does not converge within the
budget, rounding differences can grow along the path and the final postures differ.

Scope: one :class:`~qpcom.tasks.CoMTask` level, no posture level, the four CIC variants
(``method="qp"`` is goal by goal only). :func:`qpcom.region.border.trace` with
``batched=True`` is the radial protocol on top of it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpcom.driver import BACKTRACK_HALVINGS, BACKTRACK_SLACK, finish_scope, snap_thresholds
from qpcom.errors import InvalidInputError, UnknownNameError
from qpcom.kinematics import Frames, com_hessian_contracted, com_terms, subtree_sums
from qpcom.methods.cic import (
    CIC_VARIANTS,
    LOOP_CROSSINGS,
    MULTIPLIER_RTOL,
    TIE_RTOL,
)
from qpcom.methods.newton import (
    ARMIJO,
    MAX_HALVINGS,
    MAX_JOINT_TURN,
    PD_RTOL,
    ROUNDING,
    escape_saddle,
)
from qpcom.model import PlanarTree, check_model
from qpcom.optimality import LIMIT_ATOL, STATIONARITY_ROUNDING, projected_gradient_violation
from qpcom.problem import AT_LOWER, AT_UPPER, FROZEN
from qpcom.result import SolveResult, Status
from qpcom.settings import DriverSettings, check_option_names
from qpcom.validation import as_float_array, check_coordinates

__all__ = ["BatchResult", "solve_batch"]


@dataclass
class BatchResult:
    """The outcome of :func:`solve_batch` for ``K`` goals.

    Attributes
    ----------
    goals : (K, 2) array
        CoM goals [length].
    q : (K, n) array
        Final postures [rad].
    com : (K, 2) array
        Final centres of mass [length].
    status : list of K Status
        How each goal's solve ended.
    iterations, newton_steps : (K,) int arrays
        Steps taken, and how many were Newton steps.
    stationarity : (K,) array
        The measure of :mod:`qpcom.optimality` at ``q`` [length²/rad].
    passes : list of K int arrays
        Inner solves per step of each goal.
    seconds : float
        Wall time of the whole batch [s].
    step_seconds : (steps,) array
        Wall time of each batched step [s].
    settings : dict
        The driver settings (:meth:`DriverSettings.as_dict`).
    method : str
        The CIC variant.
    finish : str or None
        As :attr:`SolveResult.finish`: ``"newton"``, ``None``, or why it did not apply.
    limits : (K, n) int array
        -1 / +1 for a joint ending at its lower / upper limit, else 0.
    """

    goals: np.ndarray
    q: np.ndarray
    com: np.ndarray
    status: list
    iterations: np.ndarray
    newton_steps: np.ndarray
    stationarity: np.ndarray
    passes: list
    seconds: float
    step_seconds: np.ndarray
    settings: dict
    method: str = "cic-active"
    finish: str | None = "newton"
    limits: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))

    @property
    def converged(self) -> np.ndarray:
        """(K,) bool: which goals converged."""
        return np.array([s is Status.CONVERGED for s in self.status], dtype=bool)

    def __len__(self) -> int:
        """Return the number of goals."""
        return self.q.shape[0]

    def result(self, k: int, joint_names: tuple = ()) -> SolveResult:
        """Goal ``k`` as a :class:`~qpcom.result.SolveResult`.

        Timings are the batch's, shared equally between its goals.
        """
        e = self.goals[k] - self.com[k]
        K = len(self)
        return SolveResult(
            q=self.q[k].copy(),
            status=self.status[k],
            iterations=int(self.iterations[k]),
            method=self.method,
            passes=self.passes[k],
            newton_steps=int(self.newton_steps[k]),
            finish=self.finish,
            limits=self.limits[k].copy(),
            errors=[e],
            stationarity=[float(self.stationarity[k])],
            seconds=self.seconds / K,
            step_seconds=self.step_seconds / K,
            settings={**self.settings, "batched": True},
            joint_names=joint_names,
        )


def _dual2(J0, J1, d0, d1, lam2, rank_tol):
    """Row-wise :func:`~qpcom.methods.pseudoinverse.dls_dual_2row`, the same formula.

    Rows ``(J0[k]; J1[k])`` (K, n) and targets ``(d0[k], d1[k])``; returns the kept dual
    coefficients ``y0, y1`` and the dropped ``z0, z1`` (each (K,)).
    """
    a = np.einsum("ij,ij->i", J0, J0)
    b = np.einsum("ij,ij->i", J0, J1)
    c = np.einsum("ij,ij->i", J1, J1)
    tr = a + c
    ok = tr > 0.0
    half = 0.5 * (a - c)
    rad = np.hypot(half, b)
    s1sq = 0.5 * tr + rad
    det = a * c - b * b
    need = ok & (det <= 1e-3 * a * c)
    if need.any():
        idx = np.flatnonzero(need)
        first = a[idx] >= c[idx]
        with np.errstate(divide="ignore", invalid="ignore"):
            w = np.where(
                first[:, None],
                J1[idx] - (b[idx] / a[idx])[:, None] * J0[idx],
                J0[idx] - (b[idx] / c[idx])[:, None] * J1[idx],
            )
        det[idx] = np.where(first, a[idx], c[idx]) * np.einsum("ij,ij->i", w, w)
    with np.errstate(divide="ignore", invalid="ignore"):
        s2sq = np.maximum(det, 0.0) / s1sq
        t = 0.5 * np.arctan2(b, half)
        ct, st = np.cos(t), np.sin(t)
        p1 = (ct * d0 + st * d1) / (s1sq + lam2)
        full = np.sqrt(s2sq) > rank_tol * np.sqrt(s1sq)
        p2 = (-st * d0 + ct * d1) / (s2sq + lam2)
        kept = np.where(full, p2, 0.0)
        y0 = np.where(ok, p1 * ct - kept * st, 0.0)  # rows with a zero J: no step
        y1 = np.where(ok, p1 * st + kept * ct, 0.0)
        if lam2 > 0.0:
            dropped = np.where(full, 0.0, p2)
            z0 = np.where(ok, -dropped * st, d0 / lam2)
            z1 = np.where(ok, dropped * ct, d1 / lam2)
        else:
            z0 = z1 = np.zeros_like(y0)
    return y0, y1, z0, z1


def _dls2(J0, J1, d0, d1, lam2, rank_tol):
    """Row-wise :func:`~qpcom.methods.pseudoinverse.dls_solve_2row` (K, n), via :func:`_dual2`."""
    y0, y1, _, _ = _dual2(J0, J1, d0, d1, lam2, rank_tol)
    return y0[:, None] * J0 + y1[:, None] * J1


def _line_minimum_rows(t, dt, s0, a1, lb, ub):
    """Row-wise exact minimiser of the dual along a line: (m,) step lengths ``α``.

    The root of the slope of :func:`~qpcom.methods.cic._segment_minimum`, over every
    breakpoint in ``(0, inf)``; where the root lies in ``(0, 1)`` it is that function's.

    ``t``, ``dt``, ``lb``, ``ub`` (m, n); ``s0``, ``a1`` (m,). Invalid breakpoints (not in
    ``(0, inf)``) are sorted last as ``inf`` with no curvature change and masked out; the
    running sums over the valid ones are the kernel's, in the same order.
    """
    br = np.concatenate(((lb - t) / dt, (ub - t) / dt), axis=1)
    w = dt * np.abs(dt)
    w = np.concatenate((w, -w), axis=1)
    free = ((t > lb) | ((t == lb) & (dt > 0.0))) & ((t < ub) | ((t == ub) & (dt < 0.0)))
    curvature = a1 + np.sum(np.where(free, dt * dt, 0.0), axis=1)
    valid = (br > 0.0) & (br < np.inf)
    br = np.where(valid, br, np.inf)
    order = np.argsort(br, axis=1, kind="stable")
    br = np.take_along_axis(br, order, axis=1)
    w = np.take_along_axis(np.where(valid, w, 0.0), order, axis=1)
    K = np.count_nonzero(valid, axis=1)
    valid = np.arange(br.shape[1]) < K[:, None]
    curv = curvature[:, None] + np.cumsum(w, axis=1)
    before = np.concatenate((curvature[:, None], curv[:, :-1]), axis=1)
    gaps = np.where(valid, np.diff(np.where(valid, br, 0.0), axis=1, prepend=0.0), 0.0)
    slopes = s0[:, None] + np.cumsum(before * gaps, axis=1)
    k = np.count_nonzero((slopes < 0.0) & valid, axis=1)
    alpha = -s0 / curvature  # the root on the first piece (or no breakpoint)
    r = np.flatnonzero(k > 0)
    if r.size:
        i = k[r] - 1
        a, sl, c = br[r, i], slopes[r, i], curv[r, i]
        nxt = np.where(k[r] < K[r], br[r, np.minimum(k[r], br.shape[1] - 1)], a)
        safe = np.where(c > 0.0, c, 1.0)
        alpha[r] = np.where(c > 0.0, a - sl / safe, nxt)
    return alpha


def _dual_batch(J0, J1, d0, d1, lb, ub, lam2, rank_tol, lo, hi):
    """Row-wise :func:`~qpcom.methods.cic._dual_active_set` for M goals in lock step.

    The same passes goal by goal: the first pass on the pattern ``lo`` / ``hi`` (M, n)
    (its joints held at their bounds), then from that pass's Newton point Newton passes
    on the dual with the exact line search between them. Returns ``dq`` (M, n), ``passes`` (M,),
    ``clamped`` (M, n) and ``failed`` (M,): the goals for which the kernel returned None
    (their ``dq`` and ``clamped`` unset; ``passes`` the passes it made).
    """
    M, n = J0.shape
    dq = np.zeros((M, n))
    clamped = np.zeros((M, n), dtype=int)
    passes = np.zeros(M, dtype=int)
    failed = np.zeros(M, dtype=bool)

    def newton(rows, held, held_bounds):
        j0, j1 = J0[rows], J1[rows]
        r0, r1 = d0[rows], d1[rows]
        if held_bounds is not None:
            r0 = r0 - np.einsum("ij,ij->i", j0, held_bounds)
            r1 = r1 - np.einsum("ij,ij->i", j1, held_bounds)
        free = ~held
        y0, y1, z0, z1 = _dual2(j0 * free, j1 * free, r0, r1, lam2, rank_tol)
        t = y0[:, None] * j0 + y1[:, None] * j1
        drop = (z0 != 0.0) | (z1 != 0.0)
        f0, f1 = y0 + z0, y1 + z1
        if not drop.any():
            return f0, f1, t, t
        t_full = t.copy()
        t_full[drop] = f0[drop, None] * j0[drop] + f1[drop, None] * j1[drop]
        return f0, f1, t_full, np.where(held & drop[:, None], t_full, t)

    def settled(rows, t, lo, hi):
        """Mask over ``rows`` of the goals whose pattern reproduced itself; their step."""
        lbr, ubr = lb[rows], ub[rows]
        lo2, hi2 = t < lbr, t > ubr
        changed = (lo2 != lo) | (hi2 != hi)
        tie = TIE_RTOL * (1.0 + np.abs(t).max(axis=1))
        gap = np.where(lo, t - lbr, np.where(hi, ubr - t, np.maximum(lbr - t, t - ubr)))
        ok = ~(changed & (gap > tie[:, None])).any(axis=1)
        if ok.any():
            r = rows[ok]
            clip = np.minimum(np.maximum(t[ok], lbr[ok]), ubr[ok])
            dq[r] = np.where(lo[ok], lbr[ok], np.where(hi[ok], ubr[ok], clip))
            clamped[r] = hi[ok].astype(int) - lo[ok]
        return ok

    # The first pass: the guessed pattern solved (with no guess, the unconstrained step).
    rows = np.arange(M)
    passes[:] = 1
    bounds = np.where(lo, lb, np.where(hi, ub, 0.0))
    w0, w1, wt, t = newton(rows, lo | hi, bounds)
    rows = rows[~settled(rows, t, lo, hi)]
    if not rows.size:
        return dq, passes, clamped, failed
    # The search starts from the first pass's Newton point.
    y0, y1, t = w0[rows], w1[rows], wt[rows]
    with np.errstate(divide="ignore", invalid="ignore"):
        limit = passes[rows] + 2 * n + 10
        while rows.size:
            over = passes[rows] >= limit
            if over.any():
                failed[rows[over]] = True
                keep = ~over
                rows, limit, t, y0, y1 = rows[keep], limit[keep], t[keep], y0[keep], y1[keep]
                if not rows.size:
                    break
            lbr, ubr = lb[rows], ub[rows]
            lo_r, hi_r = t < lbr, t > ubr
            held = lo_r | hi_r
            c = np.minimum(np.maximum(t, lbr), ubr)
            passes[rows] += 1
            n0, n1, t_new, t_pass = newton(rows, held, c * held)
            ok = settled(rows, t_pass, lo_r, hi_r)
            go = ~ok
            rows, limit, t, y0, y1 = rows[go], limit[go], t[go], y0[go], y1[go]
            if not rows.size:
                break
            n0, n1, t_new, c = n0[go], n1[go], t_new[go], c[go]
            e0, e1 = n0 - y0, n1 - y1
            dt = t_new - t
            a0 = lam2 * (e0 * y0 + e1 * y1) - (d0[rows] * e0 + d1[rows] * e1)
            s0 = a0 + np.einsum("ij,ij->i", c, dt)
            stuck = ~(s0 < 0.0)  # no descent left: rounding
            if stuck.any():
                failed[rows[stuck]] = True
                go = ~stuck
                rows, limit, t, y0, y1 = rows[go], limit[go], t[go], y0[go], y1[go]
                e0, e1, dt, a0, s0 = e0[go], e1[go], dt[go], a0[go], s0[go]
                t_new = t_new[go]
                if not rows.size:
                    break
            a1 = lam2 * (e0 * e0 + e1 * e1)
            # The Newton point where φ still decreases there (φ'(1) <= 0), else the root
            # of φ' in (0, 1).
            lbr, ubr = lb[rows], ub[rows]
            c_new = np.minimum(np.maximum(t_new, lbr), ubr)
            inner = np.flatnonzero(a0 + a1 + np.einsum("ij,ij->i", c_new, dt) > 0.0)
            alpha = np.ones(rows.size)
            if inner.size:
                alpha[inner] = _line_minimum_rows(t[inner], dt[inner], s0[inner], a1[inner],
                                                  lbr[inner], ubr[inner])  # fmt: skip
            y0, y1 = y0 + alpha * e0, y1 + alpha * e1
            t = t + alpha[:, None] * dt
    return dq, passes, clamped, failed


def _dual_takes_over(J0, J1, d0, d1, lb, ub, lam2, rank_tol, warm, guess, rows, viol, has,
                     clamped, dq, passes, finished, spare):  # fmt: skip
    """After the loop's second pass, hand the goals with many crossings to the dual kernel.

    ``rows`` are the goals of the second pass (``viol``, ``has`` over them). A goal with
    more than ``LOOP_CROSSINGS`` violating joints is solved by :func:`_dual_batch` from the guess
    (the warm start, or the previous step's set where ``guess``); where that succeeds its
    ``dq``, ``clamped`` and ``passes`` are written and it is ``finished``, where it gives up
    its passes are added and the loop goes on (``spare`` cleared: the kernel was tried).
    Returns the mask over ``rows`` of the finished goals.
    """
    n = J0.shape[1]
    pick = np.flatnonzero(has & (np.count_nonzero(viol, axis=1) > LOOP_CROSSINGS))
    out = np.zeros(rows.size, dtype=bool)
    if not pick.size:
        return out
    r = rows[pick]
    spare[r] = False
    if warm is None:
        lo = hi = np.zeros((r.size, n), dtype=bool)
    else:
        w, lbr, ubr = warm[r], lb[r], ub[r]
        lo = (w == AT_LOWER) & (lbr == 0.0)
        hi = (w == AT_UPPER) & (ubr == 0.0)
        if guess is not None:  # the whole guess where it is a previous step's set
            g = guess[r][:, None]
            lo = np.where(g, (w == AT_LOWER) & (lbr > -np.inf), lo)
            hi = np.where(g, (w == AT_UPPER) & (ubr < np.inf), hi)
        hi &= ~lo
    sdq, sp, sc, failed = _dual_batch(J0[r], J1[r], d0[r], d1[r], lb[r], ub[r], lam2, rank_tol,
                                      lo, hi)  # fmt: skip
    passes[r] += sp
    ok = r[~failed]
    dq[ok], clamped[ok] = sdq[~failed], sc[~failed]
    finished[ok] = True
    out[pick[~failed]] = True
    return out


def _cic_batch(J0, J1, dx, lb, ub, lam, rank_tol, variant, warm, dual=True, guess=None):
    """Take the CIC step of :func:`~qpcom.methods.cic.cic_step` for M goals in lock step.

    One two-row level per goal (rows ``J0``, ``J1`` (M, n), clamped targets ``dx`` (M, 2)),
    step boxes ``lb``, ``ub`` (M, n), the warm start ``warm`` ((M, n) int, or None): the
    joints on a bound of their box, or where ``guess`` (M,) is set the previous step's
    clamped set (``cic_step``'s array ``warm_start``). Every goal makes its own passes:
    the CIC loop, then for ``cic-active`` the release phase as a per-goal state machine
    (select the joint with the most favourable multiplier, re-solve, cut at the first
    bound); for ``cic-active`` with damping, a goal whose previous step's set holds joints
    off their bound starts with the dual kernel (:func:`_dual_batch`, the loop only where
    it gives up), and a goal with more than ``LOOP_CROSSINGS`` joints to change side after
    the loop's second pass goes to it (:func:`_dual_takes_over`), as does one whose release
    phase is to release more than ``LOOP_CROSSINGS`` joints (from its clamped set).
    Returns ``dq`` (M, n), ``passes`` (M,) and ``clamped`` (M, n): the kernel's answer
    goal by goal, to rounding.
    """
    M, n = J0.shape
    lam2 = lam * lam
    d0, d1 = dx[:, 0], dx[:, 1]
    clamped = np.zeros((M, n), dtype=int)
    fixed = np.zeros((M, n))
    free = np.ones((M, n), dtype=bool)
    if warm is not None:
        lo = (warm == AT_LOWER) & (lb == 0.0)
        hi = (warm == AT_UPPER) & (ub == 0.0) & ~lo
        clamped[lo] = AT_LOWER
        clamped[hi] = AT_UPPER
        fixed[lo] = lb[lo]
        fixed[hi] = ub[hi]
        free = ~(lo | hi)
    # With more joints than LOOP_CROSSINGS, the dual kernel may take a goal's step over
    # after the second pass (cic_step's rule); those goals are ``finished``.
    switch = dual and variant == "cic-active" and lam > 0.0 and n > LOOP_CROSSINGS
    finished = np.zeros(M, dtype=bool)
    absJ = np.maximum(np.abs(J0).max(axis=1, initial=0.0), np.abs(J1).max(axis=1, initial=0.0))
    scale = MULTIPLIER_RTOL * np.maximum(1.0, absJ * np.abs(dx).max(axis=1))

    def solve_free(rows):
        fr = free[rows]
        fx = fixed[rows]
        j0, j1 = J0[rows], J1[rows]
        r0 = d0[rows] - np.einsum("ij,ij->i", j0, fx)
        r1 = d1[rows] - np.einsum("ij,ij->i", j1, fx)
        return _dls2(j0 * fr, j1 * fr, r0, r1, lam2, rank_tol) + fx

    passes = np.zeros(M, dtype=int)
    dq = np.zeros((M, n))
    eligible = np.ones(M, dtype=bool)  # for the switch at the second pass
    spare = np.full(M, switch)  # the kernel still untried (it may take a long release phase)
    if switch and guess is not None and warm is not None:
        # A previous step's set with joints held off their bound: the dual kernel first.
        glo = (warm == AT_LOWER) & (lb > -np.inf)
        ghi = (warm == AT_UPPER) & (ub < np.inf)
        b = np.where(glo, lb, np.where(ghi, ub, 0.0))
        r = np.flatnonzero(guess & (np.count_nonzero(b, axis=1) > 0))
        if r.size:
            sdq, sp, sc, failed = _dual_batch(J0[r], J1[r], d0[r], d1[r], lb[r], ub[r], lam2,
                                              rank_tol, glo[r], ghi[r])  # fmt: skip
            passes[r] = sp
            ok = r[~failed]
            dq[ok], clamped[ok] = sdq[~failed], sc[~failed]
            finished[ok] = True
            eligible[r] = False
            spare[r] = False
    rows = np.flatnonzero(~finished)
    first_rows = None  # set after the first pass: the switch is tested at the second
    # The CIC loop proper, each goal until a pass flags nothing.
    while rows.size:
        passes[rows] += 1
        z = solve_free(rows)
        lbr, ubr, fr = lb[rows], ub[rows], free[rows]
        below = fr & (z < lbr)
        above = fr & (z > ubr)
        if variant == "naive":
            dq[rows] = np.clip(z, lbr, ubr)
            clamped[rows] = np.where(below, AT_LOWER, np.where(above, AT_UPPER, 0))
            return dq, passes, clamped
        dq[rows] = z
        viol = below | above
        has = viol.any(axis=1)
        if switch and first_rows is not None:
            switch = False
            has &= ~_dual_takes_over(J0, J1, d0, d1, lb, ub, lam2, rank_tol, warm, guess, rows,
                                     viol, has & eligible[rows], clamped, dq, passes,
                                     finished, spare)  # fmt: skip
        first_rows = rows
        if not has.any():
            break
        rows, below, above, viol = rows[has], below[has], above[has], viol[has]
        free[rows] &= ~viol
        if variant == "cic":
            fixed[rows] = np.where(viol, 0.0, fixed[rows])
            clamped[rows] = np.where(viol, FROZEN, clamped[rows])
        else:
            fixed[rows] = np.where(below, lb[rows], np.where(above, ub[rows], fixed[rows]))
            clamped[rows] = np.where(below, AT_LOWER, np.where(above, AT_UPPER, clamped[rows]))
    if variant != "cic-active":
        return dq, passes, clamped

    # Release phase: per goal "select" (pick the clamped joint with the most favourable
    # multiplier, or stop) then "resolve" passes until the step is feasible again.
    max_passes = passes + 6 * n + 10
    tabu = np.zeros((M, n), dtype=bool)
    released = np.full(M, -1)
    selecting = np.ones(M, dtype=bool)
    done = finished.copy()
    limit_hit = np.zeros(M, dtype=bool)
    releases = np.zeros(M, dtype=int)
    while not done.all():
        sel = np.flatnonzero(selecting & ~done)
        if sel.size:
            over = passes[sel] >= max_passes[sel]
            limit_hit[sel[over]] = True
            done[sel[over]] = True
            sel = sel[~over]
        if sel.size:
            cl = clamped[sel]
            cand = ((cl == AT_LOWER) | (cl == AT_UPPER)) & ~tabu[sel]
            x = dq[sel]
            r0 = d0[sel] - np.einsum("ij,ij->i", J0[sel], x)
            r1 = d1[sel] - np.einsum("ij,ij->i", J1[sel], x)
            g = lam2 * x - (r0[:, None] * J0[sel] + r1[:, None] * J1[sel])
            helps = np.where(cl == AT_LOWER, -g, g)
            helps[~cand | (np.abs(g) <= scale[sel][:, None])] = 0.0
            i = np.argmax(helps, axis=1)
            go = helps[np.arange(sel.size), i] > 0.0
            done[sel[~go]] = True
            sel, i = sel[go], i[go]
            releases[sel] += 1
            hand = spare[sel] & (releases[sel] > LOOP_CROSSINGS)
            if hand.any():
                # A cascade of releases: the dual kernel takes the step from the clamped set.
                h = sel[hand]
                spare[h] = False
                ch = clamped[h]
                sdq, sp, sc, failed = _dual_batch(J0[h], J1[h], d0[h], d1[h], lb[h], ub[h],
                                                  lam2, rank_tol, ch == AT_LOWER,
                                                  ch == AT_UPPER)  # fmt: skip
                passes[h] += sp
                ok = h[~failed]
                dq[ok], clamped[ok] = sdq[~failed], sc[~failed]
                done[ok] = True
                keep = ~np.isin(sel, ok)
                sel, i = sel[keep], i[keep]
            free[sel, i] = True
            clamped[sel, i] = 0
            fixed[sel, i] = 0.0
            released[sel] = i
            selecting[sel] = False
        res = np.flatnonzero(~selecting & ~done)
        if res.size:
            over = passes[res] >= max_passes[res]
            limit_hit[res[over]] = True
            done[res[over]] = True
            res = res[~over]
        if not res.size:
            continue
        passes[res] += 1
        z = solve_free(res)
        lbr, ubr, fr = lb[res], ub[res], free[res]
        below = fr & (z < lbr)
        above = fr & (z > ubr)
        viol = below | above
        feasible = ~viol.any(axis=1)
        ok_rows = res[feasible]
        dq[ok_rows] = z[feasible]
        selecting[ok_rows] = True
        bad = ~feasible
        if not bad.any():
            continue
        rb = res[bad]
        z, below, above, lbr, ubr = z[bad], below[bad], above[bad], lbr[bad], ubr[bad]
        x = dq[rb]
        d = z - x
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(below, (lbr - x) / d, np.where(above, (ubr - x) / d, np.inf))
        alpha = np.clip(ratio.min(axis=1), 0.0, 1.0)
        x = x + alpha[:, None] * d
        block = (below | above) & (ratio <= alpha[:, None] + 1e-15)
        ri = released[rb]
        stuck = (alpha == 0.0) & block[np.arange(rb.size), ri]
        tabu[rb[stuck], ri[stuck]] = True
        blo, bhi = block & below, block & above
        x = np.where(blo, lbr, np.where(bhi, ubr, x))
        dq[rb] = x
        fixed[rb] = np.where(blo, lbr, np.where(bhi, ubr, fixed[rb]))
        clamped[rb] = np.where(blo, AT_LOWER, np.where(bhi, AT_UPPER, clamped[rb]))
        free[rb] &= ~block
    if limit_hit.any():
        dq[limit_hit] = np.clip(dq[limit_hit], lb[limit_hit], ub[limit_hit])
    return dq, passes, clamped


def _stationarity(g: np.ndarray, at_lo: np.ndarray, at_hi: np.ndarray) -> np.ndarray:
    """(K,) norms of the projected-gradient violation of the rows of ``g``."""
    v = projected_gradient_violation(g, at_lo, at_hi)
    return np.sqrt(np.einsum("ij,ij->i", v, v))


def _hessian(
    j0: np.ndarray, j1: np.ndarray, s: np.ndarray, free: np.ndarray, model: PlanarTree
) -> np.ndarray:
    """Stack (K, n, n) of ``JᵀJ + Σ_d r_d ∂²G_d``, identity off the ``free`` joints.

    ``s`` (K, n) is ``T_j · e`` (``e = g - G``), so the curvature term ``-T_d · r`` with
    ``r = -e`` is ``s`` at the deeper index of each pair (:mod:`qpcom.kinematics`).
    """
    C = s[:, model.deeper]
    if not model.is_chain:
        C = np.where(model.related, C, 0.0)
    H = np.einsum("ki,kj->kij", j0, j0) + np.einsum("ki,kj->kij", j1, j1) + C
    fm = free[:, :, None] & free[:, None, :]
    return np.where(fm, H, np.eye(H.shape[1]))


def _cholesky_pivots(H: np.ndarray) -> np.ndarray:
    """Return the squared Cholesky pivots (K, n) of every matrix of ``H`` (K, n, n).

    The column algorithm over the whole stack; NaN from a matrix's first pivot that is
    not positive on.
    """
    K, n = H.shape[0], H.shape[1]
    L = np.zeros_like(H)
    piv = np.empty((K, n))
    with np.errstate(invalid="ignore"):
        for j in range(n):
            row = L[:, j, :j]
            d = H[:, j, j] - (row * row).sum(axis=1)
            d[~(d > 0.0)] = np.nan
            piv[:, j] = d
            ljj = np.sqrt(d)
            L[:, j, j] = ljj
            if j + 1 < n:
                col = H[:, j + 1 :, j] - np.matmul(L[:, j + 1 :, :j], row[:, :, None])[:, :, 0]
                L[:, j + 1 :, j] = col / ljj[:, None]
    return piv


def _cholesky_stack(H: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return which matrices of ``H`` (K, n, n) have a Cholesky factor, and their pivots².

    The squared pivots are (K, n), zero where there is no factor. One stacked LAPACK
    Cholesky call (the driver's factorisation, matrix by matrix) for the whole stack;
    where it fails (far from a solution many Hessians are indefinite), the column
    algorithm over the whole stack, which marks each matrix that has no factor instead
    of stopping at the first (its pivots equal LAPACK's to rounding).
    """
    K, n = H.shape[0], H.shape[1]
    try:
        L = np.linalg.cholesky(H)
    except np.linalg.LinAlgError:
        ok = np.zeros(K, dtype=bool)
        piv = np.zeros((K, n))
        # A matrix with a diagonal entry that is not positive has no factor.
        maybe = np.flatnonzero((np.einsum("kii->ki", H) > 0.0).all(axis=1))
        if maybe.size:
            p = _cholesky_pivots(H[maybe])
            good = ~np.isnan(p).any(axis=1)
            ok[maybe[good]] = True
            piv[maybe[good]] = p[good]
        return ok, piv
    return np.ones(K, dtype=bool), np.einsum("kii->ki", L) ** 2


def _positive_definite(H: np.ndarray, free: np.ndarray) -> np.ndarray:
    """(K,) bool: which ``H[k]`` pass the driver's test (:mod:`qpcom.methods.newton`).

    A Cholesky factorisation succeeds and its smallest squared pivot is above
    ``PD_RTOL`` times the largest free diagonal entry (the held rows are identity).
    """
    pd, piv = _cholesky_stack(H)
    diag = np.einsum("kii->ki", H)
    pmin = np.where(free, piv, np.inf).min(axis=1)
    dmax = np.maximum(np.where(free, diag, -np.inf).max(axis=1), 1e-300)
    return pd & ~(pmin <= PD_RTOL * dmax)


class _Batch:
    """The state of the goals of one :func:`solve_batch` call."""

    def __init__(self, model: PlanarTree, goals: np.ndarray, Q: np.ndarray, method: str,
                 s: DriverSettings):  # fmt: skip
        self.model = model
        self.G = goals
        self.gc = goals[:, 0] + 1j * goals[:, 1]
        self.Q = Q
        self.method = method
        self.s = s
        K = goals.shape[0]
        self.iterations = np.zeros(K, dtype=int)
        self.newton_steps = np.zeros(K, dtype=int)
        self.status = [Status.MAX_ITERS] * K
        self.passes: list[list[int]] = [[] for _ in range(K)]
        self.active = np.ones(K, dtype=bool)
        self.lo_a = model.lower + LIMIT_ATOL
        self.hi_a = model.upper - LIMIT_ATOL
        self.snap = snap_thresholds(model.lower, model.upper)
        self.finish_note, self.newton_ok = finish_scope(s.finish, 1, model.n)
        # The warm start the driver's step solver takes, so that every goal makes the
        # driver's passes: the previous step's clamped set where it keeps one.
        self.previous = np.zeros((K, model.n), dtype=int)
        self.has_previous = np.zeros(K, dtype=bool)
        self.alpha = np.ones(K)  # per goal, the fraction the safeguard last accepted
        self.finish_step = min(s.max_joint_step, MAX_JOINT_TURN)  # as the driver's

    def merit(self, rows: np.ndarray, Qr: np.ndarray) -> np.ndarray:
        """(len(rows),) ``½|g - G(q)|²`` of the postures ``Qr`` of goals ``rows``."""
        e = self.gc[rows] - (self.model.com_origin + com_terms(self.model, Qr).sum(axis=-1))
        return 0.5 * (e.real**2 + e.imag**2)

    def saddle_candidates(self, rows, J, e, T, at_lo, at_hi) -> np.ndarray:
        """Which converged goals ``rows`` may sit on a maximum or saddle.

        The driver's escape (:func:`~qpcom.methods.newton.negative_curvature_direction`)
        returns at once where the Hessian on the joints inside their limits has a
        Cholesky factor, or where no joint is inside; that test, stacked, leaves the
        goals that need its eigen-decomposition. Returns a mask over ``rows``.
        """
        inside = ~(at_lo | at_hi)
        s = T.real * e.real[:, None] + T.imag * e.imag[:, None]
        H = _hessian(J[:, 0], J[:, 1], s, inside, self.model)
        factored, _ = _cholesky_stack(H)
        return inside.any(axis=1) & ~factored

    def escape(self, k: int) -> np.ndarray | None:
        """Escape a maximum or saddle for goal ``k``, as the driver does."""
        model, q = self.model, self.Q[k]
        gk = self.gc[k]

        def merit(qq: np.ndarray) -> float:
            r = gk - (model.com_origin + com_terms(model, qq).sum())
            return 0.5 * (r.real**2 + r.imag**2)

        fr = Frames(model, q)
        r = fr.com_complex - gk  # G - g
        J = fr.com_jacobian
        curvature = com_hessian_contracted(model, fr, np.array((r.real, r.imag)))
        grad = np.array((r.real, r.imag)).dot(J)
        return escape_saddle(merit, q, J, curvature, grad, model.lower, model.upper, LIMIT_ATOL,
                             self.finish_step)  # fmt: skip

    def newton(self, rows, q, g, e, T, at_lo, at_hi, f0):
        """Projected Newton steps with Armijo search for the goals ``rows``.

        Returns the accepted mask (len(rows),) and the new postures.
        """
        model = self.model
        lower, upper = model.lower, model.upper
        held = (at_lo & (g > 0)) | (at_hi & (g < 0)) | (at_lo & at_hi)
        free = ~held
        m, n = q.shape
        acc = np.zeros(m, dtype=bool)
        qn_out = q.copy()
        cand = free.any(axis=1)
        if not cand.any():
            return acc, qn_out
        s = T.real * e.real[:, None] + T.imag * e.imag[:, None]
        H = _hessian(-T.imag, T.real, s, free, model)
        ip = np.flatnonzero(_positive_definite(H, free) & cand)
        if not ip.size:
            return acc, qn_out
        gf = np.where(free[ip], g[ip], 0.0)
        d = np.zeros((m, n))
        d[ip] = np.where(free[ip], np.linalg.solve(H[ip], -gf[..., None])[..., 0], 0.0)
        idx = np.flatnonzero((g * d).sum(axis=1) < 0.0)
        if not idx.size:
            return acc, qn_out
        # (the driver's joint step bound, qpcom.methods.newton.bounded, row by row: the
        # joints with more room than the bound in the direction of d bound its fraction)
        bound = self.finish_step
        if bound < np.inf:
            di, qi = d[idx], q[idx]
            room = np.where(di > 0, upper - qi, qi - lower)
            a = np.abs(di)
            big = np.where((room > bound) & (a > bound), a, 0.0).max(axis=1)
            over = big > 0.0
            if over.any():
                rows_over = idx[over]
                d[rows_over] = d[rows_over] * (bound / big[over])[:, None]
        q0, g0, d0, f00 = q[idx], g[idx], d[idx], f0[idx]
        # The projected search: the rounding-level branch first, then Armijo halvings.
        qn = np.clip(q0 + d0, lower, upper)
        predicted = -(g0 * (qn - q0)).sum(axis=1)
        br = np.flatnonzero((predicted >= 0.0) & (predicted <= ROUNDING * np.abs(f00)))
        done = np.zeros(idx.size, dtype=bool)
        if br.size:
            fn = self.merit(rows[idx[br]], qn[br])
            good = fn <= f00[br] + ROUNDING * np.abs(f00[br])
            done[br[good]] = True
            qn_out[idx[br[good]]] = qn[br[good]]
        left = np.flatnonzero(~done)
        alpha = 1.0
        for _ in range(MAX_HALVINGS):
            if not left.size:
                break
            qa = np.clip(q0[left] + alpha * d0[left], lower, upper)
            fn = self.merit(rows[idx[left]], qa)
            good = fn <= f00[left] + ARMIJO * (g0[left] * (qa - q0[left])).sum(axis=1)
            done[left[good]] = True
            qn_out[idx[left[good]]] = qa[good]
            left = left[~good]
            alpha *= 0.5
        acc[idx[done]] = True
        return acc, qn_out

    def first_order(self, rows, q, e, J, f0):
        """Take the method's step for the goals ``rows``; return their new postures.

        The vectorised CIC step (:func:`_cic_batch`), the commit and the backtracking
        safeguard.
        """
        model, s = self.model, self.s
        lower, upper = model.lower, model.upper
        nrm = np.abs(e)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(nrm > s.max_step, s.max_step / nrm, 1.0)
        dx = np.column_stack((e.real * scale, e.imag * scale))
        lb = np.maximum(lower - q, -s.max_joint_step)
        ub = np.minimum(upper - q, s.max_joint_step)
        warm = guess = None
        if self.method == "cic-active" and s.damping > 0.0:
            warm = np.where(lb == 0.0, AT_LOWER, np.where(ub == 0.0, AT_UPPER, 0))
            # (as CICStepSolver, the driver's step solver of cic-active)
            guess = self.has_previous[rows]
            warm = np.where(guess[:, None], self.previous[rows], warm)
        dq, npass, clamped = _cic_batch(J[:, 0], J[:, 1], dx, lb, ub, s.damping, s.rank_tol,
                                        self.method, warm, guess=guess)  # fmt: skip
        if guess is not None:
            self.previous[rows] = clamped
            self.has_previous[rows] = True
        for k, p in zip(rows, npass.tolist()):
            self.passes[k].append(p)
        qn = np.minimum(np.maximum(q + dq, lower), upper)
        slo = (clamped == AT_LOWER) & (qn <= self.snap[0])
        shi = (clamped == AT_UPPER) & (qn >= self.snap[1])
        qn = np.where(slo, lower, np.where(shi, upper, qn))
        if s.safeguard == "backtrack":
            # the driver's: from twice the fraction last accepted (at most 1), halved
            alpha = np.minimum(1.0, 2.0 * self.alpha[rows])
            slack = BACKTRACK_SLACK * np.maximum(f0, 1e-300)
            step = qn - q
            part = np.flatnonzero(alpha < 1.0)
            if part.size:
                step[part] *= alpha[part, None]
                qn[part] = np.minimum(np.maximum(q[part] + step[part], lower), upper)
            fn = self.merit(rows, qn)
            worse = np.flatnonzero(fn > f0 + slack)
            for _ in range(BACKTRACK_HALVINGS):
                if not worse.size:
                    break
                step[worse] *= 0.5
                alpha[worse] *= 0.5
                qn[worse] = np.minimum(np.maximum(q[worse] + step[worse], lower), upper)
                fn[worse] = self.merit(rows[worse], qn[worse])
                worse = worse[fn[worse] > f0[worse] + slack[worse]]
            qn[worse] = q[worse]
            self.alpha[rows] = alpha
        return qn

    def step(self) -> None:
        """One batched step of every active goal."""
        model, s = self.model, self.s
        rows = np.flatnonzero(self.active)
        q = self.Q[rows]
        u = com_terms(model, q)
        T = subtree_sums(model, u)
        e = self.gc[rows] - (model.com_origin + u.sum(axis=-1))
        J = np.stack((-T.imag, T.real), axis=1)  # (k, 2, n)
        g = -(e.real[:, None] * J[:, 0] + e.imag[:, None] * J[:, 1])
        at_lo, at_hi = q <= self.lo_a, q >= self.hi_a
        newton_ok = self.newton_ok
        # Converged goals: escape a maximum or saddle (goal by goal), else stop.
        if s.tol > 0:
            # (the driver's test: tol, or qpcom.optimality.stationarity_floor if larger)
            stat = _stationarity(g, at_lo, at_hi)
            floor = STATIONARITY_ROUNDING * (
                np.sqrt((J * J).sum(axis=(1, 2))) * np.sqrt(e.real * e.real + e.imag * e.imag)
            )
            conv = stat <= np.maximum(s.tol, floor)
        else:
            conv = np.zeros(rows.size, bool)
        check = conv & (self.iterations[rows] < s.max_iters) if newton_ok else conv & False
        if check.any():
            ic = np.flatnonzero(check)
            check[ic] = self.saddle_candidates(rows[ic], J[ic], e[ic], T[ic], at_lo[ic], at_hi[ic])
        for j in np.flatnonzero(conv):
            k = rows[j]
            escaped = self.escape(k) if check[j] else None
            if escaped is None:
                self.status[k] = Status.CONVERGED
                self.active[k] = False
            else:
                self.iterations[k] += 1
                self.newton_steps[k] += 1
                self.passes[k].append(1)
                self.Q[k] = escaped
        out_of_budget = ~conv & (self.iterations[rows] >= s.max_iters)
        self.active[rows[out_of_budget]] = False
        go = ~conv & ~out_of_budget
        if not go.any():
            return
        rows, q, e, J, g, T = rows[go], q[go], e[go], J[go], g[go], T[go]
        at_lo, at_hi = at_lo[go], at_hi[go]
        self.iterations[rows] += 1
        f0 = 0.5 * (e.real**2 + e.imag**2)
        accepted = np.zeros(rows.size, dtype=bool)
        q_new = q.copy()
        if newton_ok:
            tried = np.flatnonzero(self.iterations[rows] > 1)
            if tried.size:
                acc, qn_t = self.newton(rows[tried], q[tried], g[tried], e[tried], T[tried],
                                        at_lo[tried], at_hi[tried], f0[tried])  # fmt: skip
                hit = tried[acc]
                accepted[hit] = True
                q_new[hit] = qn_t[acc]
                self.newton_steps[rows[hit]] += 1
                for k in rows[hit]:
                    self.passes[k].append(1)
        cic = np.flatnonzero(~accepted)
        if cic.size:
            q_new[cic] = self.first_order(rows[cic], q[cic], e[cic], J[cic], f0[cic])
        same = np.all(q_new == q, axis=1)
        if s.tol > 0 and same.any():
            for k in rows[same]:
                self.status[k] = Status.STALLED
                self.active[k] = False
        self.Q[rows] = q_new


def _goals_and_starts(model: PlanarTree, goals: Any, q0: Any) -> tuple[np.ndarray, np.ndarray]:
    """Validate and copy the goals (K, 2) and the start postures (K, n)."""
    G = as_float_array("goals", goals, "(K, 2) numbers")
    if G.ndim != 2 or G.shape[1] != 2 or G.shape[0] == 0:
        raise InvalidInputError(f"goals: expected shape (K, 2) with K >= 1, got {G.shape}")
    if not np.all(np.isfinite(G)):
        raise InvalidInputError("goals: expected finite values, got NaN or inf")
    check_coordinates("goals", G.ravel())
    K, n = G.shape[0], model.n
    Q0 = as_float_array("q0", q0, f"({n},) or ({K}, {n}) angles")
    if Q0.shape == (n,):
        model.check_posture(Q0, "q0", within_limits=True)
        return G, np.tile(Q0, (K, 1))
    if Q0.shape != (K, n):
        raise InvalidInputError(f"q0: expected shape ({n},) or ({K}, {n}), got {Q0.shape}")
    for k in range(K):
        model.check_posture(Q0[k], f"q0[{k}]", within_limits=True)
    return G, Q0


def solve_batch(
    model: PlanarTree,
    goals: Any,
    q0: Any,
    method: str = "cic-active",
    *,
    settings: DriverSettings | None = None,
    **options: Any,
) -> BatchResult:
    """Drive the CoM of ``model`` to each of ``goals``, all goals advanced together.

    Parameters
    ----------
    model : PlanarTree
        A planar chain or tree.
    goals : (K, 2) array-like
        CoM goals [length].
    q0 : (n,) or (K, n) array-like
        Start posture shared by every goal, or one per goal [rad].
    method : str
        A CIC variant (``"naive"``, ``"cic"``, ``"cic-clamp"``, ``"cic-active"``).
    settings : DriverSettings, optional
        The driver settings; ``options`` (its field names) override them, as in
        :func:`qpcom.solve`.
    **options
        :class:`~qpcom.settings.DriverSettings` fields.

    Returns
    -------
    BatchResult
        Goal ``k`` ends where ``qpcom.solve(model, [CoMTask(goals[k])], q0[k], method,
        ...)`` ends, to rounding, on converged runs.
    """
    t_start = time.perf_counter()
    if method not in CIC_VARIANTS:
        raise UnknownNameError("method (batched mode)", method, CIC_VARIANTS)
    check_option_names(options, DriverSettings.names(), "solve_batch")
    s = DriverSettings.merged(settings, options)
    if not isinstance(check_model(model), PlanarTree):
        raise InvalidInputError(
            f"model: solve_batch advances planar figures, got {type(model).__name__} "
            "(solve a spatial figure goal by goal with qpcom.solve)"
        )
    G, Q = _goals_and_starts(model, goals, q0)
    batch = _Batch(model, G, Q, method, s)
    step_times: list[float] = []
    while batch.active.any():
        t0 = time.perf_counter()
        batch.step()
        step_times.append(time.perf_counter() - t0)

    Q = batch.Q
    u = com_terms(model, Q)
    T = subtree_sums(model, u)
    com = model.com_origin + u.sum(axis=-1)
    e = batch.gc - com
    g = -(e.real[:, None] * -T.imag + e.imag[:, None] * T.real)
    at_lo, at_hi = Q <= batch.lo_a, Q >= batch.hi_a
    return BatchResult(
        goals=G,
        q=Q,
        com=np.column_stack((com.real, com.imag)),
        status=batch.status,
        iterations=batch.iterations,
        newton_steps=batch.newton_steps,
        stationarity=_stationarity(g, at_lo, at_hi),
        passes=[np.asarray(p, dtype=int) for p in batch.passes],
        seconds=time.perf_counter() - t_start,
        step_seconds=np.asarray(step_times),
        settings=s.as_dict(),
        method=method,
        finish=batch.finish_note,
        limits=np.where(at_lo, -1, np.where(at_hi, 1, 0)),
    )
