"""Batched mode: many CoM goals advanced together, one vectorised numpy step for all.

:func:`solve_batch` runs the step driver :func:`qpcom.solve` for ``K`` CoM goals at
once on one model (a chain or a tree): every quantity carries a leading goal axis
``(K, ...)``, and the per-goal logic of the driver becomes masks. The same algorithm is
applied goal by goal, so each goal ends at the point :func:`qpcom.solve` reaches from the
same start (to rounding; tested to 1e-9):

* the convergence test on the stationarity of SPEC section 5 and, once stationary, the
  escape from first-order maxima and saddles (rare, done goal by goal);
* the second-order finish (``finish="newton"``): the projected Newton direction on the
  free joints with the exact Hessian ``JᵀJ - T·r`` (held joints are replaced by identity
  rows, which leaves the Cholesky pivots of the free block unchanged), its positive
  definiteness test, and the projected Armijo search;
* otherwise the CIC step: the error clamp, then the CIC loop with per-goal "over range"
  flags and, for ``cic-active``, the release phase, as a lock-step state machine in
  which every goal makes its own passes; the closed-form 2x2 damped pseudo-inverse of
  :func:`qpcom.methods.pseudoinverse.dls_solve_2row`, vectorised; the commit with the snap to the
  limits and the backtracking safeguard.

Scope: one :class:`~qpcom.tasks.CoMTask` level, no posture level, the four CIC variants
(``method="qp"`` is goal by goal only). :func:`trace_radial_batched` is the radial
protocol of SPEC section 5 on top of it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from qpcom.errors import InvalidInputError, UnknownNameError
from qpcom.methods.cic import _MULTIPLIER_RTOL, CIC_VARIANTS
from qpcom.methods.newton import ARMIJO, MAX_HALVINGS, PD_RTOL, ROUNDING
from qpcom.model import PlanarTree
from qpcom.optimality import LIMIT_ATOL
from qpcom.problem import AT_LOWER, AT_UPPER, FROZEN
from qpcom.result import SolveResult, Status
from qpcom.tasks import CoMTask
from qpcom.validation import check_int, check_positive

__all__ = ["BatchResult", "solve_batch", "trace_radial_batched", "radial_goals"]

_BACKTRACK_HALVINGS = 30  # as the driver of qpcom.driver


@dataclass
class BatchResult:
    """The outcome of :func:`solve_batch` for ``K`` goals.

    Attributes
    ----------
    goals : (K, 2) CoM goals [length].
    q : (K, n) final postures [rad].
    com : (K, 2) final centres of mass [length].
    status : list of K :class:`~qpcom.result.Status`.
    iterations, newton_steps : (K,) int, steps taken and how many were Newton steps.
    stationarity : (K,) the measure of SPEC section 5 at ``q`` [length²/rad].
    passes : list of K int arrays, inner solves per step of each goal.
    seconds : wall time of the whole batch [s].
    step_seconds : (steps,) wall time of each batched step [s].
    settings : the driver settings.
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
    limits: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=int))

    @property
    def converged(self) -> np.ndarray:
        """(K,) bool: which goals converged."""
        return np.array([s is Status.CONVERGED for s in self.status], dtype=bool)

    def __len__(self) -> int:
        return self.q.shape[0]

    def result(self, k: int, joint_names: tuple = ()) -> SolveResult:
        """Goal ``k`` as a :class:`~qpcom.result.SolveResult` (timings are the batch's,
        shared equally between its goals)."""
        e = self.goals[k] - self.com[k]
        K = len(self)
        return SolveResult(
            q=self.q[k].copy(),
            status=self.status[k],
            iterations=int(self.iterations[k]),
            method=self.method,
            passes=self.passes[k],
            newton_steps=int(self.newton_steps[k]),
            finish=self.settings["finish"],
            limits=self.limits[k].copy(),
            errors=[e],
            stationarity=[float(self.stationarity[k])],
            seconds=self.seconds / K,
            step_seconds=self.step_seconds / K,
            settings={**self.settings, "batched": True},
            joint_names=joint_names,
        )


class _Kin:
    """Batched forward kinematics of one model (CoM and kinetic Jacobian only)."""

    def __init__(self, model: PlanarTree):
        self.model = model
        self.chain = model.is_chain
        self.a_c = model._a_c
        self.base_c = model._base_c
        self.anc = model.ancestors

    def com_only(self, Q: np.ndarray) -> np.ndarray:
        """(K,) complex CoM of postures ``Q`` (K, n)."""
        phi = np.cumsum(Q, axis=1) if self.chain else Q @ self.anc.T
        return self.base_c + (self.a_c * np.exp(1j * phi)).sum(axis=1)

    def full(self, Q: np.ndarray):
        """(K,) complex CoM and (K, n) complex subtree sums ``T`` (``J = z x T``)."""
        phi = np.cumsum(Q, axis=1) if self.chain else Q @ self.anc.T
        u = self.a_c * np.exp(1j * phi)
        if self.chain:
            T = np.cumsum(u[:, ::-1], axis=1)[:, ::-1]
        else:
            T = u @ self.anc
        return self.base_c + u.sum(axis=1), T


def _dls2(J0, J1, d0, d1, lam2, rank_tol):
    """Row-wise :func:`~qpcom.methods.pseudoinverse.dls_solve_2row`: rows ``(J0[k]; J1[k])`` (K, n)
    and targets ``(d0[k], d1[k])``; returns (K, n)."""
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
        p2 = np.where(full, (-st * d0 + ct * d1) / (s2sq + lam2), 0.0)
    y0 = np.where(ok, p1 * ct - p2 * st, 0.0)
    y1 = np.where(ok, p1 * st + p2 * ct, 0.0)
    return y0[:, None] * J0 + y1[:, None] * J1


def _cic_batch(J0, J1, dx, lb, ub, lam, rank_tol, variant, warm):
    """The single-level CIC kernel of :mod:`qpcom.methods.cic`, goal-wise, all goals in lock step.

    Returns ``dq`` (M, n), ``passes`` (M,) and ``clamped`` (M, n).
    """
    M, n = J0.shape
    lam2 = lam * lam
    d0, d1 = dx[:, 0], dx[:, 1]
    clamped = np.zeros((M, n), dtype=int)
    fixed = np.zeros((M, n))
    free = np.ones((M, n), dtype=bool)
    if warm is not None:
        lo = (warm == AT_LOWER) & (lb == 0.0)
        hi = (warm == AT_UPPER) & (ub == 0.0)
        clamped[lo] = AT_LOWER
        clamped[hi] = AT_UPPER
        fixed[lo] = lb[lo]
        fixed[hi] = ub[hi]
        free = ~(lo | hi)

    def solve_free(rows):
        fr = free[rows]
        fx = fixed[rows]
        j0, j1 = J0[rows], J1[rows]
        r0 = d0[rows] - np.einsum("ij,ij->i", j0, fx)
        r1 = d1[rows] - np.einsum("ij,ij->i", j1, fx)
        return _dls2(j0 * fr, j1 * fr, r0, r1, lam2, rank_tol) + fx

    passes = np.zeros(M, dtype=int)
    dq = np.zeros((M, n))
    rows = np.arange(M)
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
    absJ = np.maximum(np.abs(J0).max(axis=1, initial=0.0), np.abs(J1).max(axis=1, initial=0.0))
    scale = _MULTIPLIER_RTOL * np.maximum(1.0, absJ * np.abs(dx).max(axis=1))
    max_passes = passes + 6 * n + 10
    tabu = np.zeros((M, n), dtype=bool)
    released = np.full(M, -1)
    selecting = np.ones(M, dtype=bool)
    done = np.zeros(M, dtype=bool)
    limit_hit = np.zeros(M, dtype=bool)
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


def _cholesky_lo_nan(H: np.ndarray) -> np.ndarray:
    """Lower Cholesky factors of a stack ``H`` (K, n, n); a factor is NaN where that
    matrix is not positive definite (instead of one error for the whole stack)."""
    try:
        from numpy.linalg import _umath_linalg

        with np.errstate(all="ignore"):
            return _umath_linalg.cholesky_lo(H, signature="d->d")
    except (ImportError, AttributeError, TypeError):  # pragma: no cover - other numpy
        pass
    K, n, _ = H.shape  # pragma: no cover - the same, vectorised over the goals
    L = np.zeros_like(H)
    for j in range(n):
        dj = H[:, j, j] - np.einsum("ki,ki->k", L[:, j, :j], L[:, j, :j])
        ljj = np.sqrt(np.where(dj > 0.0, dj, np.nan))
        L[:, j, j] = ljj
        if j + 1 < n:
            col = H[:, j + 1 :, j] - np.einsum("kij,kj->ki", L[:, j + 1 :, :j], L[:, j, :j])
            L[:, j + 1 :, j] = col / ljj[:, None]
    return L


def _cholesky_pd(H: np.ndarray, free: np.ndarray):
    """Which ``H[k]`` pass :func:`qpcom.methods.newton.newton_direction_from`'s test, and the factors.

    The free block is Cholesky-factorised (held rows are identity, which leaves the free
    pivots unchanged) and must have every pivot positive and the smallest squared pivot
    above ``PD_RTOL`` times the largest free diagonal entry. Returns ``(pd, L)``.
    """
    L = _cholesky_lo_nan(H)
    piv = np.einsum("kii->ki", L) ** 2
    diag = np.einsum("kii->ki", H)
    fails = np.isnan(piv).any(axis=1)
    pmin = np.where(free, piv, np.inf).min(axis=1)
    dmax = np.maximum(np.where(free, diag, -np.inf).max(axis=1), 1e-300)
    return ~fails & ~(pmin <= PD_RTOL * dmax), L


def _solve_stack(H: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x[k] = solve(H[k], b[k])`` for stacks ``H`` (K, n, n) of non-singular matrices and
    ``b`` (K, n): the LAPACK gufunc of :func:`numpy.linalg.solve`, one call for all."""
    try:
        from numpy.linalg._umath_linalg import solve1

        return solve1(H, b, signature="dd->d")
    except (ImportError, AttributeError, TypeError):  # pragma: no cover - other numpy
        return np.linalg.solve(H, b[..., None])[..., 0]


def solve_batch(
    model: PlanarTree,
    goals,
    q0,
    method: str = "cic-active",
    *,
    max_step: float | None = None,
    damping: float | None = None,
    tol: float | None = None,
    max_iters: int | None = None,
    finish: str | None = "newton",
    safeguard: str | None = "backtrack",
    max_joint_step: float = math.inf,
    rank_tol: float | None = None,
) -> BatchResult:
    """Drive the CoM of ``model`` to each of ``goals``, all goals advanced together.

    Parameters
    ----------
    model : a planar chain or tree.
    goals : (K, 2) CoM goals [length].
    q0 : (n,) start posture shared by every goal, or (K, n) one per goal [rad].
    method : a CIC variant (``"naive"``, ``"cic"``, ``"cic-clamp"``, ``"cic-active"``).
    max_step, damping, tol, max_iters, finish, safeguard, max_joint_step, rank_tol : as
        :func:`qpcom.solve` (same defaults).

    Returns
    -------
    BatchResult
        Goal ``k`` ends where ``qpcom.solve(model, [CoMTask(goals[k])], q0[k], method,
        ...)`` ends, to rounding.
    """
    from qpcom.driver import DEFAULTS, FINISHES, SAFEGUARDS, _escape_saddle, snap_thresholds

    t_start = time.perf_counter()
    if method not in CIC_VARIANTS:
        raise UnknownNameError("method (batched mode)", method, CIC_VARIANTS)
    if finish not in FINISHES:
        raise UnknownNameError("finish", finish, [str(f) for f in FINISHES])
    if safeguard not in SAFEGUARDS:
        raise UnknownNameError("safeguard", safeguard, [str(s) for s in SAFEGUARDS])
    max_step = check_positive("max_step", DEFAULTS["max_step"] if max_step is None else max_step)
    damping = check_positive(
        "damping", DEFAULTS["damping"] if damping is None else damping, allow_zero=True
    )
    tol = check_positive("tol", DEFAULTS["tol"] if tol is None else tol, allow_zero=True)
    max_iters = check_int(
        "max_iters", DEFAULTS["max_iters"] if max_iters is None else max_iters, minimum=1
    )
    rank_tol = check_positive("rank_tol", DEFAULTS["rank_tol"] if rank_tol is None else rank_tol)
    mjs = float(max_joint_step)
    if not mjs > 0:
        raise InvalidInputError(
            f"max_joint_step: expected a number > 0 or inf, got {max_joint_step!r}"
        )
    G = np.asarray(goals, dtype=float)
    if G.ndim != 2 or G.shape[1] != 2 or G.shape[0] == 0:
        raise InvalidInputError(f"goals: expected shape (K, 2) with K >= 1, got {G.shape}")
    if not np.all(np.isfinite(G)):
        raise InvalidInputError("goals: expected finite values, got NaN or inf")
    K, n = G.shape[0], model.n
    Q0 = np.asarray(q0, dtype=float)
    if Q0.shape == (n,):
        Q0 = np.broadcast_to(Q0, (K, n))
    if Q0.shape != (K, n):
        raise InvalidInputError(f"q0: expected shape ({n},) or ({K}, {n}), got {Q0.shape}")
    for k in range(K) if Q0.strides[0] else range(1):
        model.check_posture(Q0[k], f"q0[{k}]", within_limits=True)
    Q = np.array(Q0, dtype=float)

    lower, upper = model.lower, model.upper
    lo_a, hi_a = lower + LIMIT_ATOL, upper - LIMIT_ATOL
    snap_lo, snap_hi = snap_thresholds(lower, upper)
    kin = _Kin(model)
    gx, gy = G[:, 0], G[:, 1]
    gc = gx + 1j * gy
    newton_ok = finish == "newton"
    warm_ok = method == "cic-active" and damping > 0.0
    deeper, related = model.deeper, model.related

    iterations = np.zeros(K, dtype=int)
    newton_steps = np.zeros(K, dtype=int)
    status = [Status.MAX_ITERS] * K
    passes: list[list[int]] = [[] for _ in range(K)]
    active = np.ones(K, dtype=bool)
    step_times: list[float] = []

    def merit_rows(rows, Qr):
        e = gc[rows] - kin.com_only(Qr)
        return 0.5 * (e.real**2 + e.imag**2)

    while active.any():
        t0 = time.perf_counter()
        rows = np.flatnonzero(active)
        q = Q[rows]
        com, T = kin.full(q)
        e = gc[rows] - com
        ex, ey = e.real, e.imag
        J0, J1 = -T.imag, T.real
        g = -(ex[:, None] * J0 + ey[:, None] * J1)
        at_lo, at_hi = q <= lo_a, q >= hi_a
        viol = np.clip(g, np.where(at_hi, 0.0, -np.inf), np.where(at_lo, 0.0, np.inf))
        stat = np.sqrt(np.einsum("ij,ij->i", viol, viol))
        # Converged goals: escape a maximum or saddle (goal by goal, rare), else stop.
        conv = (stat <= tol) if tol > 0 else np.zeros(rows.size, dtype=bool)
        check = conv & (iterations[rows] < max_iters) if newton_ok else conv & False
        if check.any():
            # A positive-definite free Hessian has no negative curvature: only the
            # others need the goal-by-goal eigen-decomposition of the escape.
            ic = np.flatnonzero(check)
            inside = ~(at_lo[ic] | at_hi[ic])
            s = T[ic].real * ex[ic][:, None] + T[ic].imag * ey[ic][:, None]
            H = _hessian(J0[ic], J1[ic], s, inside, deeper, related, model.is_chain)
            pd = ~np.isnan(np.einsum("kii->k", _cholesky_lo_nan(H)))
            check[ic[pd | ~inside.any(axis=1)]] = False
        for j in np.flatnonzero(conv):
            k = rows[j]
            escaped = None
            if check[j]:
                task = CoMTask(G[k])
                fr = model.frames(Q[k])
                escaped = _escape_saddle(
                    task, model, fr, task.evaluate(model, fr), Q[k], _scalar_merit(model, task)
                )
            if escaped is None:
                status[k] = Status.CONVERGED
                active[k] = False
            else:
                iterations[k] += 1
                newton_steps[k] += 1
                passes[k].append(1)
                Q[k] = escaped
        out_of_budget = ~conv & (iterations[rows] >= max_iters)
        active[rows[out_of_budget]] = False
        go = ~conv & ~out_of_budget
        if not go.any():
            continue
        rows, q, ex, ey, J0, J1, g, T = (
            rows[go],
            q[go],
            ex[go],
            ey[go],
            J0[go],
            J1[go],
            g[go],
            T[go],
        )
        at_lo, at_hi = at_lo[go], at_hi[go]
        iterations[rows] += 1
        f0 = 0.5 * (ex * ex + ey * ey)
        accepted = np.zeros(rows.size, dtype=bool)
        q_new = q.copy()

        if newton_ok:
            tried = np.flatnonzero(iterations[rows] > 1)
            if tried.size:
                acc, qn_t = _newton_batch(
                    tried, q, g, ex, ey, J0, J1, T, at_lo, at_hi, deeper, related,
                    model.is_chain, f0, lower, upper, lambda tr, Qr, rows=rows: merit_rows(rows[tr], Qr),
                )  # fmt: skip
                hit = tried[acc]
                accepted[hit] = True
                q_new[hit] = qn_t[acc]
                newton_steps[rows[hit]] += 1
                for k in rows[hit]:
                    passes[k].append(1)

        cic = np.flatnonzero(~accepted)
        if cic.size:
            qc = q[cic]
            nrm = np.hypot(ex[cic], ey[cic])
            with np.errstate(divide="ignore", invalid="ignore"):
                sc = np.where(nrm > max_step, max_step / nrm, 1.0)
            dx = np.column_stack((ex[cic] * sc, ey[cic] * sc))
            lb = np.maximum(lower - qc, -mjs)
            ub = np.minimum(upper - qc, mjs)
            warm = np.where(lb == 0.0, AT_LOWER, np.where(ub == 0.0, AT_UPPER, 0))
            warm = warm if warm_ok else None
            dq, npass, clamped = _cic_batch(
                J0[cic], J1[cic], dx, lb, ub, damping, rank_tol, method, warm
            )
            for k, p in zip(rows[cic], npass.tolist()):
                passes[k].append(p)
            qn = np.clip(qc + dq, lower, upper)
            slo = (clamped == AT_LOWER) & (qn <= snap_lo)
            shi = (clamped == AT_UPPER) & (qn >= snap_hi)
            qn = np.where(slo, lower, np.where(shi, upper, qn))
            if safeguard == "backtrack":
                f0c = f0[cic]
                slack = 1e-15 * np.maximum(f0c, 1e-300)
                step = qn - qc
                fn = merit_rows(rows[cic], qn)
                worse = np.flatnonzero(fn > f0c + slack)
                halvings = 0
                while worse.size and halvings < _BACKTRACK_HALVINGS:
                    step[worse] *= 0.5
                    qn[worse] = np.clip(qc[worse] + step[worse], lower, upper)
                    fn[worse] = merit_rows(rows[cic][worse], qn[worse])
                    worse = worse[fn[worse] > f0c[worse] + slack[worse]]
                    halvings += 1
                qn[worse] = qc[worse]
            q_new[cic] = qn

        same = np.all(q_new == q, axis=1)
        if tol > 0 and same.any():
            for k in rows[same]:
                status[k] = Status.STALLED
                active[k] = False
        Q[rows] = q_new
        step_times.append(time.perf_counter() - t0)

    com, T = kin.full(Q)
    e = gc - com
    g = -(e.real[:, None] * -T.imag + e.imag[:, None] * T.real)
    at_lo, at_hi = Q <= lo_a, Q >= hi_a
    viol = np.clip(g, np.where(at_hi, 0.0, -np.inf), np.where(at_lo, 0.0, np.inf))
    stat = np.sqrt(np.einsum("ij,ij->i", viol, viol))
    limits = np.where(at_lo, -1, np.where(at_hi, 1, 0))
    return BatchResult(
        goals=G,
        q=Q,
        com=np.column_stack((com.real, com.imag)),
        status=status,
        iterations=iterations,
        newton_steps=newton_steps,
        stationarity=stat,
        passes=[np.asarray(p, dtype=int) for p in passes],
        seconds=time.perf_counter() - t_start,
        step_seconds=np.asarray(step_times),
        settings={
            "max_step": max_step,
            "damping": damping,
            "tol": tol,
            "max_iters": max_iters,
            "finish": finish,
            "safeguard": safeguard,
            "max_joint_step": mjs,
            "rank_tol": rank_tol,
        },
        method=method,
        limits=limits,
    )


def _scalar_merit(model: PlanarTree, task: CoMTask):
    def merit(qq):
        e = task.goal - model.frames(qq).com
        return 0.5 * float(e @ e)

    return merit


def _hessian(j0, j1, s, free, deeper, related, chain):
    """Stack of ``JᵀJ + Σ_d r_d ∂²G_d`` (K, n, n), identity on the rows and columns of
    joints not in ``free``. ``s`` (K, n) is ``T_j · e`` (``e = g - G``), so the curvature
    term ``-T_d · r`` with ``r = -e`` is ``s`` at the deeper index of each pair."""
    C = s[:, deeper]
    if not chain:
        C = np.where(related, C, 0.0)
    H = np.einsum("ki,kj->kij", j0, j0) + np.einsum("ki,kj->kij", j1, j1) + C
    fm = free[:, :, None] & free[:, None, :]
    return np.where(fm, H, np.eye(H.shape[1]))


def _newton_batch(
    tried, q, g, ex, ey, J0, J1, T, at_lo, at_hi, deeper, related, chain, f0, lower, upper, merit
):
    """:func:`qpcom.methods.newton.newton_direction_from` then :func:`~qpcom.methods.newton.projected_search`
    for the goals ``tried``; returns (accepted mask over ``tried``, new postures)."""
    qt, gt = q[tried], g[tried]
    lo, hi = at_lo[tried], at_hi[tried]
    held = (lo & (gt > 0)) | (hi & (gt < 0)) | (lo & hi)
    free = ~held
    m = tried.size
    n = q.shape[1]
    acc = np.zeros(m, dtype=bool)
    qn_out = qt.copy()
    cand = free.any(axis=1)
    if not cand.any():
        return acc, qn_out
    Tt = T[tried]
    s = Tt.real * ex[tried][:, None] + Tt.imag * ey[tried][:, None]
    H = _hessian(J0[tried], J1[tried], s, free, deeper, related, chain)
    pd, L = _cholesky_pd(H, free)
    pd &= cand
    ip = np.flatnonzero(pd)
    if not ip.size:
        return acc, qn_out
    gf = np.where(free[ip], gt[ip], 0.0)
    d = np.zeros((m, n))
    # The same LU solve as the goal-by-goal driver (numpy.linalg.solve), stacked; the
    # identity rows of the held joints leave the free block's elimination unchanged.
    d[ip] = np.where(free[ip], _solve_stack(H[ip], -gf), 0.0)
    ok = pd & ((gt * d).sum(axis=1) < 0.0)
    idx = np.flatnonzero(ok)
    if not idx.size:
        return acc, qn_out
    q0, g0, d0, f00 = qt[idx], gt[idx], d[idx], f0[tried][idx]
    # Projected search: the rounding-level branch first, then Armijo halvings.
    qn = np.clip(q0 + d0, lower, upper)
    predicted = -(g0 * (qn - q0)).sum(axis=1)
    br = np.flatnonzero((predicted >= 0.0) & (predicted <= ROUNDING * np.abs(f00)))
    done = np.zeros(idx.size, dtype=bool)
    if br.size:
        fn = merit(tried[idx[br]], qn[br])
        good = fn <= f00[br] + ROUNDING * np.abs(f00[br])
        done[br[good]] = True
        qn_out[idx[br[good]]] = qn[br[good]]
    left = np.flatnonzero(~done)
    alpha = 1.0
    for _ in range(MAX_HALVINGS):
        if not left.size:
            break
        qa = np.clip(q0[left] + alpha * d0[left], lower, upper)
        fn = merit(tried[idx[left]], qa)
        good = fn <= f00[left] + ARMIJO * (g0[left] * (qa - q0[left])).sum(axis=1)
        done[left[good]] = True
        qn_out[idx[left[good]]] = qa[good]
        left = left[~good]
        alpha *= 0.5
    acc[idx[done]] = True
    return acc, qn_out


def radial_goals(scenario, goals: int = 360, radius: float | None = None, centre=None):
    """``goals`` CoM goals evenly spread on a circle well outside the reachable region.

    Default centre: the CoM at the start posture; default radius: twice the figure's
    reach (the CoM never gets farther than the reach from the base).
    """
    model = scenario.model
    K = check_int("goals", goals, minimum=1)
    c = model.com(scenario.q0) if centre is None else np.asarray(centre, dtype=float)
    r = 2.0 * model.reach if radius is None else check_positive("radius", radius)
    angles = np.linspace(0.0, 2.0 * np.pi, K, endpoint=False)
    return c + r * np.column_stack((np.cos(angles), np.sin(angles)))


def trace_radial_batched(
    scenario,
    goals: int = 360,
    radius: float | None = None,
    centre=None,
    method: str = "cic-active",
    **options,
) -> BatchResult:
    """Radial protocol (SPEC section 5), batched: every goal of :func:`radial_goals`
    solved from the scenario's start posture in one :func:`solve_batch`.

    ``options`` are :func:`solve_batch` keywords; the scenario's own ``solve_options``
    are the defaults. The scenario's task stack must be a single CoM task.
    """
    levels = [t for t in scenario.tasks if not getattr(t, "kind", "") == "posture"]
    if len(levels) != 1 or not isinstance(levels[0], CoMTask):
        raise InvalidInputError(
            f"scenario: the batched mode needs a single CoM task, got "
            f"{[t.kind for t in scenario.tasks]} for {scenario.name!r}"
        )
    opts = {**scenario.solve_options, **options}
    G = radial_goals(scenario, goals, radius, centre)
    return solve_batch(scenario.model, G, scenario.q0, method, **opts)
