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
* otherwise the method's first-order step, by the one CIC kernel
  (:func:`~qpcom.methods.cic.cic_step`) goal by goal, then the commit with the snap to
  the limits and the backtracking safeguard, vectorised;
* the escape from first-order maxima and saddles, goal by goal (rare).

Each goal therefore takes the driver's steps: the CIC steps are the same computation,
the vectorised Newton steps agree with the driver's to rounding. On converged runs the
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
from qpcom.kinematics import Frames, com_terms, subtree_sums
from qpcom.methods.cic import CIC_VARIANTS, cic_step
from qpcom.methods.newton import (
    ARMIJO,
    MAX_HALVINGS,
    PD_RTOL,
    ROUNDING,
    escape_saddle,
)
from qpcom.model import PlanarTree, check_model
from qpcom.optimality import LIMIT_ATOL, projected_gradient_violation
from qpcom.problem import AT_LOWER, AT_UPPER, StepProblem
from qpcom.result import SolveResult, Status
from qpcom.settings import DriverSettings, check_option_names
from qpcom.tasks import CoMTask
from qpcom.validation import as_float_array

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


def _positive_definite(H: np.ndarray, free: np.ndarray) -> np.ndarray:
    """(K,) bool: which ``H[k]`` pass the driver's test (:mod:`qpcom.methods.newton`).

    A Cholesky factorisation succeeds and its smallest squared pivot is above
    ``PD_RTOL`` times the largest free diagonal entry (the held rows are identity).
    """
    K = H.shape[0]
    pd = np.zeros(K, dtype=bool)
    piv = np.zeros(H.shape[:2])
    try:
        L = np.linalg.cholesky(H)
        piv = np.einsum("kii->ki", L) ** 2
        pd[:] = True
    except np.linalg.LinAlgError:  # one at least is not: factor them one by one
        for k in range(K):
            try:
                piv[k] = np.diagonal(np.linalg.cholesky(H[k])) ** 2
                pd[k] = True
            except np.linalg.LinAlgError:
                pass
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

    def merit(self, rows: np.ndarray, Qr: np.ndarray) -> np.ndarray:
        """(len(rows),) ``½|g - G(q)|²`` of the postures ``Qr`` of goals ``rows``."""
        e = self.gc[rows] - (self.model.com_origin + com_terms(self.model, Qr).sum(axis=-1))
        return 0.5 * (e.real**2 + e.imag**2)

    def escape(self, k: int) -> np.ndarray | None:
        """Escape a maximum or saddle for goal ``k``, as the driver does."""
        model, q = self.model, self.Q[k]
        task = CoMTask(self.G[k])
        fr = Frames(model, q)
        e, J = task.error(model, fr), task.jacobian(model, fr)

        def merit(qq: np.ndarray) -> float:
            r = task.error(model, Frames(model, qq))
            return 0.5 * float(r.dot(r))

        curvature = task.curvature(model, fr, -e)
        return escape_saddle(merit, q, J, curvature, -e.dot(J), model.lower, model.upper,
                             LIMIT_ATOL)  # fmt: skip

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

        The CIC kernel goal by goal, then the commit and the backtracking safeguard,
        vectorised.
        """
        model, s = self.model, self.s
        lower, upper = model.lower, model.upper
        nrm = np.abs(e)
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(nrm > s.max_step, s.max_step / nrm, 1.0)
        dx = np.column_stack((e.real * scale, e.imag * scale))
        dq = np.empty_like(q)
        clamped = np.empty(q.shape, dtype=int)
        for j, k in enumerate(rows):
            problem = StepProblem(q[j], lower, upper, [J[j]], [dx[j]], [1.0], None,
                                  s.damping, s.rank_tol, s.max_joint_step)  # fmt: skip
            sol = cic_step(problem, self.method, warm_start="bounds")
            dq[j], clamped[j] = sol.dq, sol.clamped
            self.passes[k].append(sol.passes)
        qn = np.minimum(np.maximum(q + dq, lower), upper)
        slo = (clamped == AT_LOWER) & (qn <= self.snap[0])
        shi = (clamped == AT_UPPER) & (qn >= self.snap[1])
        qn = np.where(slo, lower, np.where(shi, upper, qn))
        if s.safeguard == "backtrack":
            slack = BACKTRACK_SLACK * np.maximum(f0, 1e-300)
            step = qn - q
            fn = self.merit(rows, qn)
            worse = np.flatnonzero(fn > f0 + slack)
            for _ in range(BACKTRACK_HALVINGS):
                if not worse.size:
                    break
                step[worse] *= 0.5
                qn[worse] = np.minimum(np.maximum(q[worse] + step[worse], lower), upper)
                fn[worse] = self.merit(rows[worse], qn[worse])
                worse = worse[fn[worse] > f0[worse] + slack[worse]]
            qn[worse] = q[worse]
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
        conv = _stationarity(g, at_lo, at_hi) <= s.tol if s.tol > 0 else np.zeros(rows.size, bool)
        for j in np.flatnonzero(conv):
            k = rows[j]
            escaped = None
            if newton_ok and self.iterations[k] < s.max_iters:
                escaped = self.escape(k)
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
    check_model(model)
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
