"""The independent reference: the region a task point (the CoM) can reach, and ``d*(g)``.

Computed without the solvers under test: no :func:`qpcom.solve`, no CIC, no QP code, and
not even the model's own forward kinematics. Positions come from a batch forward
kinematics written here from the body data (world CoM of each body
``g_k = O_k + R(φ_k) c_k``, ``G = Σ M_k g_k / m``); the optimiser is scipy's.

The region
----------
For a scenario whose task stack is ``[h_1, ..., h_r, x, (posture)]`` with ``x`` the CoM
task (or, without one, the last position task), the region is

    R = { x(θ) : lower <= θ <= upper,  h_i(θ) = h_i*  for the levels above x }

(``arm20-fixed-end``: the CoM over the postures whose tip stays at its start position),
and ``d*(g) = min_{θ feasible} |x(θ) - g|`` is 0 inside.

How it is computed (also stored in :attr:`ReferenceRegion.method`)
------------------------------------------------------------------
1. **A cloud of postures**: every limit corner where ``2^n <= 2^14``, else structured
   families: sign patterns over ``{Min, 0, Max}`` with at most three switches (corners,
   edges, prefixes at a limit with a straight or free tail), random corners, uniform
   samples and samples concentrated near the limits; for ``n <= 4`` a full grid over the
   box (faces, edges and corners included). With constraints, every posture is projected
   on the constraint manifold by a damped Gauss-Newton iteration clipped to the box, and
   kept only if the constraint residual is below ``1e-11``.
2. **Raster** of pixel centres, ``raster[iy, ix]`` true iff the centre is in ``R``
   (``d* = 0``). A centre is proven inside by solving ``[h(θ) - h*; x(θ) - c] = 0`` (a
   batch damped Gauss-Newton iteration clipped to the box, then scipy ``least_squares``)
   to a residual below ``INSIDE_TOL × scale``. The set is grown by flood fill from the
   pixels the cloud hits: every pixel next to an inside pixel is tested; an outside one
   gets its exact ``d*`` and nearest point by polishing; a nearest point that falls in an
   untested place re-opens the fill there. Then enclosed outside pixels (holes) are
   re-checked: Gauss-Newton from many perturbed inside postures around them, by
   continuation from the rim (a sliver covered only by another branch of postures), then
   the full multi-start polish; and since ``d*`` is 1-Lipschitz an outside centre
   whose ``d*`` exceeds a neighbour's plus their spacing is re-polished from the
   neighbour's nearest posture.
3. **Polishing** ``min ½|x(θ) - g|²`` over the box: scipy L-BFGS-B (``ftol=1e-30``,
   ``gtol=1e-11`` on ``f / scale²``, ``maxcor=30``: ``d*`` is second order in the posture
   error), then ``least_squares`` when the residual is small; with constraints,
   SLSQP (``ftol=1e-16``). Starts: the nearest postures of the cloud and of the boundary
   points found so far, chosen diverse (different point or posture), pruned to those
   within a few pixels of the best.
4. **Outline**: the nearest points of the outside pixels next to the region are exact
   boundary points (:meth:`ReferenceRegion.outline_points`); the polylines of
   :meth:`ReferenceRegion.outline` are marching squares on the raster with each crossing
   moved onto the tangent line of the exact nearest point (sub-pixel).
5. **Own accuracy** (:attr:`ReferenceRegion.accuracy`): a second, independent estimate of
   ``d*`` on test goals (another seed's cloud, no growth, SLSQP instead of L-BFGS-B) and
   the largest disagreement; the stationarity of the polished boundary postures; the
   pixel size.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qpcom.errors import InvalidInputError, SolverError
from qpcom.model import PlanarTree
from qpcom.tasks import CoMTask, EffectorTask, OrientationTask, PostureTask, Task
from qpcom.validation import check_int

__all__ = [
    "REFERENCE_VERSION",
    "INSIDE_TOL",
    "ReferenceRegion",
    "Query",
    "RegionProblem",
    "reference_region",
    "default_cache_dir",
    "blas_single_thread",
]

REFERENCE_VERSION = 3
"""Bumped when the algorithm changes: part of the cache key."""

INSIDE_TOL = 1e-11
"""A point is inside when some feasible posture puts the task point within
``INSIDE_TOL × scale`` of it (``scale`` = the model's reach)."""

_CONSTRAINT_TOL = 1e-11  # feasible: |h(θ) - h*| below this × scale
_SAMPLE_SPAN = math.pi  # sampling range of an unlimited joint: [-π, π]


# --------------------------------------------------------------------------- threads
_BLAS_SET = (
    "openblas_set_num_threads",
    "scipy_openblas_set_num_threads",
    "scipy_openblas_set_num_threads64_",
    "openblas_set_num_threads64_",
)


def _blas_libs():
    """(get, set) function pairs of the OpenBLAS libraries loaded in this process."""
    import ctypes

    pairs = []
    try:
        with open("/proc/self/maps") as fh:
            paths = {line.split()[-1] for line in fh if "openblas" in line.lower()}
    except OSError:
        return pairs
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for name in _BLAS_SET:
            setter = getattr(lib, name, None)
            getter = getattr(lib, name.replace("_set_", "_get_"), None)
            if setter is not None and getter is not None:
                getter.restype = ctypes.c_int
                pairs.append((getter, setter))
                break
    return pairs


class blas_single_thread:
    """Context manager: run OpenBLAS single-threaded, then restore its thread count.

    scipy's L-BFGS-B calls BLAS on vectors of length n; with OpenBLAS threads on a busy
    two-core machine each call can cost milliseconds (measured: 70× slower polishing).
    Without OpenBLAS (or on a platform without ``/proc``) it does nothing.
    """

    def __enter__(self):
        self._saved = []
        for getter, setter in _blas_libs():
            try:
                self._saved.append((setter, int(getter())))
                setter(1)
            except (OSError, ValueError):  # pragma: no cover - foreign library quirks
                continue
        return self

    def __exit__(self, *exc):
        for setter, n in self._saved:
            setter(n)
        return False


# --------------------------------------------------------------------------- kinematics
def _rot(c: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate ``v`` (..., 2) by the angles whose cosines/sines ``c``, ``s`` (...) are given."""
    return np.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), axis=-1)


class _Kinematics:
    """Batch forward kinematics of a planar tree for postures ``Q`` (N, n).

    Independent of :meth:`PlanarTree.frames`: built from the body data only.
    """

    def __init__(self, model: PlanarTree):
        self.n = model.n
        self.anc = np.asarray(model.ancestors, dtype=float)  # anc[k, j] = 1: j carries k
        self.parents = np.asarray(model.parents)
        self.offsets = np.asarray(model.offsets, dtype=float)
        self.body_com = np.asarray(model.body_com, dtype=float)
        self.mass = np.asarray(model.body_mass, dtype=float)
        self.total = float(self.mass.sum())
        self.base = np.asarray(model.base, dtype=float)
        self.chain = bool(np.array_equal(self.parents, np.arange(self.n) - 1))
        self.aug = self.anc.T @ self.mass  # mass carried by each joint
        self.anc_m = self.anc * self.mass[:, None]

    def com_single(self, q: np.ndarray):
        """CoM (2,) and the moments ``T`` (n, 2) of one posture (``J[:, j] = z × T_j``)."""
        phi = np.cumsum(q) if self.chain else self.anc @ q
        c, s = np.cos(phi), np.sin(phi)
        root = self.parents < 0
        par = np.where(root, 0, self.parents)
        pc = np.where(root, 1.0, c[par])
        ps = np.where(root, 0.0, s[par])
        ox, oy = self.offsets[:, 0], self.offsets[:, 1]
        v = np.column_stack((pc * ox - ps * oy, ps * ox + pc * oy))
        org = self.base + (np.cumsum(v, axis=0) if self.chain else self.anc @ v)
        bx, by = self.body_com[:, 0], self.body_com[:, 1]
        g = org + np.column_stack((c * bx - s * by, s * bx + c * by))
        G = self.mass @ g / self.total
        T = (self.anc_m.T @ g - self.aug[:, None] * org) / self.total
        return G, T

    def frames(self, Q: np.ndarray):
        """Absolute angles (N, n), cos, sin, joint origins (N, n, 2)."""
        phi = Q @ self.anc.T
        c, s = np.cos(phi), np.sin(phi)
        root = self.parents < 0
        par = np.where(root, 0, self.parents)
        pc = np.where(root, 1.0, c[:, par])
        ps = np.where(root, 0.0, s[:, par])
        v = _rot(pc, ps, self.offsets)
        if self.chain:
            org = self.base + np.cumsum(v, axis=1)
        else:
            org = self.base + np.einsum("kj,njd->nkd", self.anc, v)
        return phi, c, s, org

    def com(self, Q: np.ndarray, fr=None) -> np.ndarray:
        """Total centre of mass (N, 2)."""
        phi, c, s, org = self.frames(Q) if fr is None else fr
        g = org + _rot(c, s, self.body_com)
        return np.einsum("k,nkd->nd", self.mass, g) / self.total

    def com_jacobian(self, Q: np.ndarray, fr=None) -> np.ndarray:
        """(N, 2, n): column ``j`` is ``z × Σ_{k carried by j} M_k (g_k - O_j) / m``."""
        phi, c, s, org = self.frames(Q) if fr is None else fr
        g = org + _rot(c, s, self.body_com)
        S = np.einsum("kj,nkd->njd", self.anc_m, g)
        T = (S - self.aug[None, :, None] * org) / self.total
        return np.stack((-T[..., 1], T[..., 0]), axis=1)

    def point(self, Q: np.ndarray, body: int, local: np.ndarray, fr=None) -> np.ndarray:
        phi, c, s, org = self.frames(Q) if fr is None else fr
        return org[:, body] + _rot(c[:, body], s[:, body], local)

    def point_jacobian(self, Q, body: int, local, fr=None) -> np.ndarray:
        phi, c, s, org = self.frames(Q) if fr is None else fr
        E = org[:, body] + _rot(c[:, body], s[:, body], local)
        arm = (E[:, None, :] - org) * self.anc[body][None, :, None]
        return np.stack((-arm[..., 1], arm[..., 0]), axis=1)


@dataclass(frozen=True)
class _Spec:
    """One task as a batch function: ``kind`` in com/effector/orientation."""

    kind: str
    body: int = -1
    local: tuple = (0.0, 0.0)
    target: tuple = ()

    @property
    def dim(self) -> int:
        return 1 if self.kind == "orientation" else 2


def _spec_of(model: PlanarTree, task: Task, name: str) -> _Spec:
    if isinstance(task, CoMTask):
        return _Spec("com", target=tuple(np.asarray(task.goal, float)))
    if isinstance(task, EffectorTask):
        b = model.body_index(task.body, f"{name}.body")
        loc = model.effector_local(b, task.point)
        return _Spec("effector", b, tuple(map(float, loc)), tuple(np.asarray(task.target, float)))
    if isinstance(task, OrientationTask):
        b = model.body_index(task.body, f"{name}.body")
        return _Spec("orientation", b, target=(float(task.angle),))
    raise InvalidInputError(
        f"{name}: the reference region supports CoMTask, EffectorTask and OrientationTask "
        f"levels, got {type(task).__name__}"
    )


class RegionProblem:
    """The reachable-region problem of a task stack (see the module docstring).

    Parameters
    ----------
    model : the figure.
    tasks : priority stack. The moved level is the :class:`CoMTask` if any, else the last
        non-posture level, which must then be an :class:`EffectorTask`. Levels above it are
        equality constraints at their targets; levels below it and the posture level do
        not restrict the region and are ignored.
    """

    def __init__(self, model: PlanarTree, tasks):
        if isinstance(tasks, Task):
            tasks = [tasks]
        tasks = [t for t in tasks if not isinstance(t, PostureTask)]
        if not tasks:
            raise InvalidInputError("tasks: expected at least one CoM or effector task, got none")
        k = next((i for i, t in enumerate(tasks) if isinstance(t, CoMTask)), None)
        if k is None:
            k = len(tasks) - 1
            if not isinstance(tasks[k], EffectorTask):
                raise InvalidInputError(
                    "tasks: the region needs a CoMTask or a last EffectorTask (a 2-D point), "
                    f"got {type(tasks[k]).__name__} last"
                )
        self.model = model
        self.kin = _Kinematics(model)
        self.n = model.n
        self.level = k
        self.target = _spec_of(model, tasks[k], f"tasks[{k}]")
        self.constraints = [_spec_of(model, t, f"tasks[{i}]") for i, t in enumerate(tasks[:k])]
        self.goal = np.asarray(self.target.target, float)
        self.ctarget = (
            np.concatenate([np.asarray(c.target, float) for c in self.constraints])
            if self.constraints
            else np.zeros(0)
        )
        self.mc = int(self.ctarget.size)
        self.lower = np.asarray(model.lower, float)
        self.upper = np.asarray(model.upper, float)
        self.slo = np.where(np.isfinite(self.lower), self.lower, -_SAMPLE_SPAN)
        self.shi = np.where(np.isfinite(self.upper), self.upper, _SAMPLE_SPAN)
        self.scale = float(model.reach)

    # -- batch values and Jacobians ------------------------------------------------
    def _eval(self, spec: _Spec, Q, fr, jac: bool):
        if spec.kind == "com":
            v = self.kin.com(Q, fr)
            return (v, self.kin.com_jacobian(Q, fr)) if jac else (v, None)
        if spec.kind == "effector":
            loc = np.asarray(spec.local)
            v = self.kin.point(Q, spec.body, loc, fr)
            return (v, self.kin.point_jacobian(Q, spec.body, loc, fr)) if jac else (v, None)
        phi = fr[0]
        v = phi[:, spec.body : spec.body + 1]
        if not jac:
            return v, None
        J = np.broadcast_to(self.kin.anc[spec.body], (Q.shape[0], 1, self.n)).copy()
        return v, J

    def values(self, Q: np.ndarray) -> np.ndarray:
        """Task point ``x(θ)`` (N, 2) of postures ``Q`` (N, n)."""
        Q = np.atleast_2d(Q)
        return self._eval(self.target, Q, self.kin.frames(Q), False)[0]

    def evaluate(self, Q: np.ndarray, jac: bool = True):
        """``x`` (N, 2), ``J_x`` (N, 2, n), constraint residual ``h - h*`` (N, mc), ``J_h``."""
        Q = np.atleast_2d(Q)
        fr = self.kin.frames(Q)
        x, Jx = self._eval(self.target, Q, fr, jac)
        if not self.constraints:
            N = Q.shape[0]
            return x, Jx, np.zeros((N, 0)), (np.zeros((N, 0, self.n)) if jac else None)
        vals, jacs = [], []
        for c in self.constraints:
            v, J = self._eval(c, Q, fr, jac)
            vals.append(v)
            jacs.append(J)
        h = np.concatenate(vals, axis=1) - self.ctarget
        Jh = np.concatenate(jacs, axis=1) if jac else None
        return x, Jx, h, Jh

    def clip(self, Q):
        return np.clip(Q, self.lower, self.upper)

    # -- batch damped Gauss-Newton on the box --------------------------------------
    def gauss_newton(self, Q: np.ndarray, goals: np.ndarray | None, iters: int = 40):
        """Solve ``[h(θ) - h*; x(θ) - goal] = 0`` (or only ``h`` when ``goals`` is None)
        for each row, by damped Gauss-Newton steps clipped to the box.

        Returns the postures (N, n) and the residual norms (N,).
        """
        Q = self.clip(np.array(Q, dtype=float))
        N = Q.shape[0]
        res = np.full(N, np.inf)
        if N == 0:
            return Q, res
        active = np.arange(N)
        lam = 1e-9 * self.scale**2
        for _ in range(iters + 1):
            x, Jx, h, Jh = self.evaluate(Q[active])
            if goals is None:
                r, J = h, Jh
            else:
                r = np.concatenate((h, x - goals[active]), axis=1)
                J = np.concatenate((Jh, Jx), axis=1)
            rn = np.linalg.norm(r, axis=1)
            res[active] = rn
            keep = rn > 1e-15 * self.scale
            active, r, J = active[keep], r[keep], J[keep]
            if active.size == 0:
                break
            m = r.shape[1]
            JJt = J @ np.swapaxes(J, 1, 2) + lam * np.eye(m)
            try:
                y = np.linalg.solve(JJt, r[..., None])[..., 0]
            except np.linalg.LinAlgError:
                y = np.linalg.lstsq(JJt[0], r[0], rcond=None)[0][None]
            dq = -np.einsum("nmj,nm->nj", J, y)
            big = np.abs(dq).max(axis=1, keepdims=True)
            dq *= np.minimum(1.0, 0.3 / np.maximum(big, 1e-300))
            Q[active] = self.clip(Q[active] + dq)
        return Q, res

    # -- scipy polishing ---------------------------------------------------------------
    def _bounds(self):
        return [
            (None if not math.isfinite(lo) else lo, None if not math.isfinite(hi) else hi)
            for lo, hi in zip(self.lower, self.upper)
        ]

    def polish(self, q: np.ndarray, goal: np.ndarray, method: str = "auto"):
        """Polish posture ``q`` towards the nearest feasible point to ``goal``.

        ``method``: ``"auto"`` (L-BFGS-B, or SLSQP with constraints), ``"slsqp"``.
        Returns ``(distance, point, posture, ok)``; ``ok`` false when the optimiser left
        the constraints unsatisfied (the numbers are then not to be trusted).
        """
        from scipy.optimize import least_squares, minimize

        goal = np.asarray(goal, float)
        q = self.clip(np.asarray(q, float))
        s2 = 1.0 / self.scale**2

        if self.target.kind == "com":

            def fg(t):
                x, T = self.kin.com_single(t)
                r = x - goal
                return 0.5 * s2 * float(r @ r), s2 * (T[:, 0] * r[1] - T[:, 1] * r[0])

        else:

            def fg(t):
                x, Jx, _, _ = self.evaluate(t[None])
                r = x[0] - goal
                return 0.5 * s2 * float(r @ r), s2 * (Jx[0].T @ r)

        bounds = self._bounds()
        if self.mc == 0 and method == "auto":
            out = minimize(
                fg,
                q,
                jac=True,
                method="L-BFGS-B",
                bounds=bounds,
                options={
                    "ftol": 1e-30,
                    "gtol": 1e-11,
                    "maxiter": 5000,
                    "maxls": 60,
                    "maxcor": 30,
                },
            )
            qb = self.clip(out.x)
        else:
            cons = []
            if self.mc:

                def cf(t):
                    return self.evaluate(t[None])[2][0] / self.scale

                def cj(t):
                    return self.evaluate(t[None])[3][0] / self.scale

                cons = [{"type": "eq", "fun": cf, "jac": cj}]
            out = minimize(
                fg,
                q,
                jac=True,
                method="SLSQP",
                bounds=bounds,
                constraints=cons,
                options={"ftol": 1e-16, "maxiter": 1000},
            )
            qb = self.clip(out.x)
        x, _, h, _ = self.evaluate(qb[None], jac=False)
        d = float(np.linalg.norm(x[0] - goal))
        hn = float(np.linalg.norm(h[0])) if self.mc else 0.0
        if self.mc and hn > _CONSTRAINT_TOL * self.scale:
            # SLSQP may stop slightly off the manifold: restore it (Gauss-Newton on h).
            qb2, hr = self.gauss_newton(qb[None], None)
            if hr[0] <= _CONSTRAINT_TOL * self.scale:
                qb = qb2[0]
                x = self.values(qb[None])
                d = float(np.linalg.norm(x[0] - goal))
                hn = float(hr[0])
        if d < 1e-5 * self.scale:
            # Near zero residual: Gauss-Newton converges quadratically where the others crawl.
            def fun(t):
                xx, _, hh, _ = self.evaluate(t[None], jac=False)
                return np.concatenate((hh[0], xx[0] - goal))

            def jac(t):
                _, Jx, _, Jh = self.evaluate(t[None])
                return np.concatenate((Jh[0], Jx[0]))

            lo = np.where(np.isfinite(self.lower), self.lower, -np.inf)
            hi = np.where(np.isfinite(self.upper), self.upper, np.inf)
            try:
                ls = least_squares(
                    fun, qb, jac=jac, bounds=(lo, hi), xtol=1e-15, ftol=1e-15, gtol=1e-15
                )
                qn = self.clip(ls.x)
                xn, _, hh, _ = self.evaluate(qn[None], jac=False)
                dn = float(np.linalg.norm(xn[0] - goal))
                hnn = float(np.linalg.norm(hh[0])) if self.mc else 0.0
                # only a point that still satisfies the constraints may replace the result
                if dn < d and hnn <= max(hn, _CONSTRAINT_TOL * self.scale):
                    qb, x, d, hn = qn, xn, dn, hnn
            except ValueError:
                pass
        ok = hn <= 1e3 * _CONSTRAINT_TOL * self.scale
        return d, x[0].copy(), qb, ok

    def stationarity(self, q: np.ndarray, goal: np.ndarray) -> float:
        """Projected gradient of ``½|x - g|²`` (constraints: least-squares multipliers)."""
        x, Jx, _, Jh = self.evaluate(np.asarray(q, float)[None])
        g = Jx[0].T @ (x[0] - goal)
        atlo = q <= self.lower + 1e-12
        athi = q >= self.upper - 1e-12
        free = ~(atlo | athi)
        if self.mc and free.any():
            mu, *_ = np.linalg.lstsq(Jh[0][:, free].T, -g[free], rcond=None)
            g = g + Jh[0].T @ mu
        v = g.copy()
        v[(atlo & (g > 0)) | (athi & (g < 0)) | (atlo & athi)] = 0.0
        return float(np.linalg.norm(v))

    # -- key for the cache ------------------------------------------------------------
    def describe(self) -> dict:
        m = self.model
        return {
            "parents": np.asarray(m.parents).tolist(),
            "offsets": np.asarray(m.offsets).tolist(),
            "body_com": np.asarray(m.body_com).tolist(),
            "body_mass": np.asarray(m.body_mass).tolist(),
            "lower": [float(v) for v in m.lower],
            "upper": [float(v) for v in m.upper],
            "base": np.asarray(m.base).tolist(),
            "target": [self.target.kind, self.target.body, list(self.target.local)],
            "constraints": [
                [c.kind, c.body, list(c.local), list(c.target)] for c in self.constraints
            ],
        }


# --------------------------------------------------------------------------- sampling
def _run_patterns(n: int, max_switches: int, values: int) -> np.ndarray:
    """Patterns over ``values`` levels (indices) made of at most ``max_switches + 1`` runs."""
    from itertools import combinations, product

    out = []
    for s in range(min(max_switches, n - 1) + 1):
        for cuts in combinations(range(1, n), s):
            bounds = (0, *cuts, n)
            for labels in product(range(values), repeat=s + 1):
                if any(labels[i] == labels[i + 1] for i in range(s)):
                    continue
                row = np.empty(n, dtype=np.int8)
                for r in range(s + 1):
                    row[bounds[r] : bounds[r + 1]] = labels[r]
                out.append(row)
    return np.array(out, dtype=np.int8)


def _cloud(problem: RegionProblem, samples: int, rng: np.random.Generator) -> np.ndarray:
    """The candidate postures (see step 1 of the module docstring)."""
    n, lo, hi = problem.n, problem.slo, problem.shi
    parts = []
    if n <= 4:
        m = max(3, int(round(samples ** (1.0 / n))))
        axes = [np.linspace(lo[i], hi[i], m) for i in range(n)]
        parts.append(np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n))
    else:
        if n <= 14:
            bits = (np.arange(2**n)[:, None] >> np.arange(n)) & 1
            parts.append(np.where(bits == 1, hi, lo))
        else:
            c = rng.integers(0, 2, (samples // 4, n))
            parts.append(np.where(c == 1, hi, lo))
        mid = np.clip(0.0, lo, hi)
        levels = np.stack((lo, mid, hi))  # (3, n)
        pat = _run_patterns(n, 3 if n <= 24 else 2, 3)
        parts.append(levels[pat, np.arange(n)])
        # prefix at a limit, tail at a constant value (curled or straight tail)
        fr = np.linspace(0.0, 1.0, 9)
        rows = []
        for k in range(n + 1):
            for lim in (lo, hi):
                for f in fr:
                    r = lo + f * (hi - lo)
                    r[:k] = lim[:k]
                    rows.append(r)
        parts.append(np.array(rows))
        parts.append(rng.uniform(lo, hi, (samples, n)))
        b = rng.beta(0.25, 0.25, (samples, n))
        parts.append(lo + b * (hi - lo))
    Q = np.concatenate(parts)
    return Q


# --------------------------------------------------------------------------- the region
@dataclass
class Query:
    """The reference answer for some goals.

    Attributes
    ----------
    distance : (k,) ``d*(g)`` [length], 0 inside.
    nearest : (k, 2) nearest reachable point (the goal itself inside).
    posture : (k, n) a feasible posture reaching ``nearest``.
    ambiguous : (k,) bool, two distinct nearest points within ``1e-6 × scale`` of the
        same distance (e.g. a goal on a symmetry axis): keep out of accuracy tables.
    second : (k,) distance of the best distinct second local optimum found (inf: none).
    """

    distance: np.ndarray
    nearest: np.ndarray
    posture: np.ndarray
    ambiguous: np.ndarray
    second: np.ndarray


@dataclass
class ReferenceRegion:
    """The reachable region of a scenario and the distance to it (module docstring).

    Attributes
    ----------
    name : the scenario's name.
    key : the cache key (hash of the model, the tasks, the start posture, the settings).
    raster : (ny, nx) bool, pixel centre inside the region.
    extent : (xmin, xmax, ymin, ymax) of the raster [length] (as for ``imshow``).
    pixel : pixel size [length].
    dist : (ny, nx) ``d*`` of each centre where computed (0 inside), NaN elsewhere.
    near : (ny, nx, 2) nearest region point of the outside centres next to the region.
    boundary : (N, 2) exact boundary points; boundary_q : (N, n) their postures.
    cloud_x, cloud_q : points and postures of the candidate starts.
    method : text saying how the region was computed.
    accuracy : its own measured accuracy (see :func:`reference_region`).
    settings : the settings; seconds : build time [s].
    """

    name: str
    key: str
    raster: np.ndarray
    extent: tuple
    pixel: float
    dist: np.ndarray
    near: np.ndarray
    boundary: np.ndarray
    boundary_q: np.ndarray
    cloud_x: np.ndarray
    cloud_q: np.ndarray
    method: str
    accuracy: dict
    settings: dict
    seconds: float
    problem: RegionProblem | None = field(default=None, repr=False)
    _tree: object = field(default=None, repr=False)
    _memo: dict = field(default_factory=dict, repr=False)

    # -- geometry --------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        return self.raster.shape

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre coordinates: ``xs`` (nx,), ``ys`` (ny,)."""
        ny, nx = self.raster.shape
        x0, _, y0, _ = self.extent
        return x0 + (np.arange(nx) + 0.5) * self.pixel, y0 + (np.arange(ny) + 0.5) * self.pixel

    def pixel_of(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel indices ``(iy, ix)`` of points (k, 2) and whether they are in the raster."""
        P = np.atleast_2d(np.asarray(points, float))
        x0, _, y0, _ = self.extent
        ix = np.floor((P[:, 0] - x0) / self.pixel).astype(int)
        iy = np.floor((P[:, 1] - y0) / self.pixel).astype(int)
        ny, nx = self.raster.shape
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        return np.clip(iy, 0, ny - 1), np.clip(ix, 0, nx - 1), ok

    def contains(self, points, exact: bool = False) -> np.ndarray:
        """Whether points (k, 2) are in the region.

        Default: the raster's answer for the pixel holding each point (resolution
        :attr:`pixel`). ``exact=True``: ``d*(p) == 0`` from :meth:`distance`.
        """
        P = _points("points", points)
        if exact:
            return self.distance(P) == 0.0
        iy, ix, ok = self.pixel_of(P)
        return ok & self.raster[iy, ix]

    @property
    def area(self) -> float:
        """Area of the inside pixels [length²]."""
        return float(self.raster.sum()) * self.pixel**2

    @property
    def centroid(self) -> np.ndarray:
        xs, ys = self.centres()
        iy, ix = np.nonzero(self.raster)
        return np.array([xs[ix].mean(), ys[iy].mean()])

    # -- distance ---------------------------------------------------------------------
    def _kdtree(self):
        if self._tree is None:
            from scipy.spatial import cKDTree

            pts = np.concatenate((self.boundary, self.cloud_x))
            qs = np.concatenate((self.boundary_q, self.cloud_q))
            self._tree = (cKDTree(pts), pts, qs)
        return self._tree

    def query(self, goals) -> Query:
        """``d*``, nearest point, posture and ambiguity for goals (k, 2)."""
        G = _points("goals", goals)
        with blas_single_thread():
            out = [self._query_one(g) for g in G]
        return Query(
            distance=np.array([o[0] for o in out]),
            nearest=np.array([o[1] for o in out]).reshape(-1, 2),
            posture=np.array([o[2] for o in out]).reshape(-1, self.problem.n),
            ambiguous=np.array([o[3] for o in out], dtype=bool),
            second=np.array([o[4] for o in out]),
        )

    def distance(self, goals) -> np.ndarray:
        """``d*(g)`` (k,) [length]: distance from each goal to the region, 0 inside."""
        return self.query(goals).distance

    def nearest(self, goals) -> np.ndarray:
        """(k, 2) nearest reachable point of each goal (the goal itself inside)."""
        return self.query(goals).nearest

    def _query_one(self, g: np.ndarray):
        key = (float(g[0]), float(g[1]))
        hit = self._memo.get(key)
        if hit is None:
            hit = _nearest_point(self.problem, self._kdtree(), g, self.pixel)
            self._memo[key] = hit
        return hit

    # -- outline ----------------------------------------------------------------------
    def outline_points(self) -> np.ndarray:
        """(N, 2) exact points of the region's boundary (outer and inner borders)."""
        return self.boundary.copy()

    def outline(self) -> list[np.ndarray]:
        """Boundary polylines of the raster, each (m, 2), closed ones repeat their start.

        Marching squares over the pixel centres; a crossing between an inside centre
        ``a`` and an outside centre ``b`` is put where the edge meets the tangent line
        of the region at the exact nearest point of ``b`` (sub-pixel).
        """
        return _marching_squares(self)

    # -- persistence --------------------------------------------------------------------
    def save(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(
            tmp,
            raster=self.raster,
            dist=self.dist,
            near=self.near,
            boundary=self.boundary,
            boundary_q=self.boundary_q,
            cloud_x=self.cloud_x,
            cloud_q=self.cloud_q,
        )
        os.replace(tmp, path)
        meta = {
            "name": self.name,
            "key": self.key,
            "extent": list(self.extent),
            "pixel": self.pixel,
            "method": self.method,
            "accuracy": self.accuracy,
            "settings": self.settings,
            "seconds": self.seconds,
            "version": REFERENCE_VERSION,
        }
        jtmp = path.with_suffix(".tmp.json")
        jtmp.write_text(json.dumps(meta, indent=2, default=float))
        os.replace(jtmp, path.with_suffix(".json"))

    @classmethod
    def load(cls, path: Path, problem: RegionProblem) -> ReferenceRegion:
        path = Path(path)
        meta = json.loads(path.with_suffix(".json").read_text())
        with np.load(path) as z:
            arrays = {k: z[k] for k in z.files}
        return cls(
            name=meta["name"],
            key=meta["key"],
            raster=arrays["raster"],
            extent=tuple(meta["extent"]),
            pixel=float(meta["pixel"]),
            dist=arrays["dist"],
            near=arrays["near"],
            boundary=arrays["boundary"],
            boundary_q=arrays["boundary_q"],
            cloud_x=arrays["cloud_x"],
            cloud_q=arrays["cloud_q"],
            method=meta["method"],
            accuracy=meta["accuracy"],
            settings=meta["settings"],
            seconds=float(meta["seconds"]),
            problem=problem,
        )


def _points(name: str, value) -> np.ndarray:
    try:
        P = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(f"{name}: expected an array of (x, y) points, got {value!r}") from e
    if P.ndim == 1 and P.shape == (2,):
        P = P[None]
    if P.ndim != 2 or P.shape[1] != 2:
        raise InvalidInputError(f"{name}: expected shape (k, 2), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InvalidInputError(f"{name}: expected finite coordinates, got NaN or inf")
    return P


def _select_starts(tree, pts, qs, g, pixel, scale, k=48, m=6, prune=6.0):
    """Diverse nearest candidates: indices into ``pts``."""
    kk = min(k, len(pts))
    dd, ii = tree.query(g, k=kk)
    dd, ii = np.atleast_1d(dd), np.atleast_1d(ii)
    chosen: list[int] = []
    best = dd[0]
    for d, i in zip(dd, ii):
        if d > best + prune * pixel and len(chosen) >= 1:
            break
        ok = True
        for j in chosen:
            if np.linalg.norm(pts[i] - pts[j]) < 1.5 * pixel and np.abs(qs[i] - qs[j]).max() < 0.05:
                ok = False
                break
        if ok:
            chosen.append(int(i))
        if len(chosen) >= m:
            break
    return chosen


def _nearest_point(problem: RegionProblem, tree_pack, g, pixel, starts: int = 6, prune=6.0):
    """``(d*, nearest, posture, ambiguous, second)`` for one goal by multi-start polish."""
    tree, pts, qs = tree_pack
    tol_in = INSIDE_TOL * problem.scale
    starts = _select_starts(tree, pts, qs, g, pixel, problem.scale, m=starts, prune=prune)
    results = []
    for i in starts:
        d, p, q, ok = problem.polish(qs[i], g)
        if not ok:
            continue
        results.append((d, p, q))
        if d <= tol_in:
            break
    if not results:
        raise SolverError(
            f"reference: no polished start satisfied the constraints for goal {g.tolist()}"
        )
    results.sort(key=lambda r: r[0])
    d, p, q = results[0]
    second = math.inf
    for d2, p2, _ in results[1:]:
        if np.linalg.norm(p2 - p) > 2.0 * pixel:
            second = d2
            break
    if d <= tol_in:
        return 0.0, g.copy(), q, False, second
    amb = bool(second - d <= 1e-6 * problem.scale)
    return d, p, q, amb, second


# --------------------------------------------------------------------------- building
def _cache_key(problem: RegionProblem, q0: np.ndarray, settings: dict) -> str:
    doc = {
        "problem": problem.describe(),
        "q0": [float(v) for v in q0],
        "settings": settings,
        "version": REFERENCE_VERSION,
    }
    blob = json.dumps(doc, sort_keys=True, default=float).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def default_cache_dir() -> Path:
    """``$QPCOM_CACHE`` or ``~/.cache/qpcom``."""
    env = os.environ.get("QPCOM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "qpcom"


def _stderr_progress(stage: str, done: int, total: int) -> None:
    sys.stderr.write(f"\rreference: {stage} {done}/{total}   ")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def reference_region(
    scenario,
    *,
    resolution: int = 200,
    samples: int | None = None,
    seed: int = 0,
    cache_dir: str | os.PathLike | None = None,
    refresh: bool = False,
    progress: Callable[[str, int, int], None] | None = None,
    check_goals: int = 24,
) -> ReferenceRegion:
    """The reference region of ``scenario`` (built, or loaded from the cache).

    Parameters
    ----------
    scenario : :class:`qpcom.scenarios.Scenario` (``model``, ``q0``, ``tasks``).
    resolution : pixels along the longer side of the raster (>= 16).
    samples : size of the random parts of the posture cloud; default ``60000`` (grid of
        about that many for ``n <= 4``).
    seed : seed of the random parts.
    cache_dir : where the ``.npz`` + ``.json`` pair is kept; default
        :func:`default_cache_dir`. The file name is a hash of the model, the tasks, the
        start posture and these settings, so a changed scenario is rebuilt.
    refresh : rebuild even if cached.
    progress : ``callback(stage, done, total)`` called while building; ``True``-like
        default is none (pass :func:`qpcom.region.reference._stderr_progress` for a stderr bar).
    check_goals : number of test goals of the independent accuracy check (0: skip).

    Returns
    -------
    ReferenceRegion
    """
    resolution = check_int("resolution", resolution, minimum=16)
    samples = 60000 if samples is None else check_int("samples", samples, minimum=100)
    seed = check_int("seed", seed, minimum=0)
    check_goals = check_int("check_goals", check_goals, minimum=0)
    for attr in ("model", "q0", "tasks"):
        if not hasattr(scenario, attr):
            raise InvalidInputError(
                f"scenario: expected a Scenario (with model, q0, tasks), got "
                f"{type(scenario).__name__} without {attr!r}"
            )
    problem = RegionProblem(scenario.model, scenario.tasks)
    q0 = scenario.model.check_posture(scenario.q0, "scenario.q0")
    settings = {
        "resolution": resolution,
        "samples": samples,
        "seed": seed,
        "check_goals": check_goals,
    }
    key = _cache_key(problem, q0, settings)
    name = getattr(scenario, "name", "custom")
    cdir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cdir / f"reference-{_safe(name)}-{key}.npz"
    if not refresh and path.exists() and path.with_suffix(".json").exists():
        try:
            return ReferenceRegion.load(path, problem)
        except (OSError, ValueError, KeyError, json.JSONDecodeError):
            pass  # a broken cache file is rebuilt
    with blas_single_thread():
        region = _build(problem, q0, name, key, settings, progress)
    try:
        region.save(path)
    except OSError as e:
        sys.stderr.write(f"reference: could not write the cache {path}: {e}\n")
    return region


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(name))


def _build(problem, q0, name, key, settings, progress) -> ReferenceRegion:
    from scipy import ndimage
    from scipy.spatial import cKDTree

    t0 = time.perf_counter()
    report = progress or (lambda stage, done, total: None)
    rng = np.random.default_rng(settings["seed"])
    scale = problem.scale
    tol_in = INSIDE_TOL * scale

    # 1. cloud --------------------------------------------------------------------------
    report("cloud", 0, 1)
    Q = np.concatenate((q0[None], _cloud(problem, settings["samples"], rng)))
    if problem.mc:
        Q, hres = problem.gauss_newton(Q, None, iters=60)
        Q = Q[hres <= _CONSTRAINT_TOL * scale]
        if Q.shape[0] == 0:
            raise InvalidInputError(
                "scenario.tasks: no sampled posture satisfies the levels above the CoM task "
                "(their targets look unreachable inside the joint limits)"
            )
    X = problem.values(Q)
    report("cloud", 1, 1)

    # 2. extent from support points ------------------------------------------------------
    centre = X.mean(axis=0)
    tree = cKDTree(X)
    pack = (tree, X, Q)
    rough = np.ptp(X, axis=0).max() + 1e-9 * scale
    sup_pts = []
    nd = 32
    for a in np.linspace(0, 2 * np.pi, nd, endpoint=False):
        u = np.array([np.cos(a), np.sin(a)])
        far = centre + 10.0 * scale * u
        i = int(np.argmax(X @ u))
        d, p, q, ok = problem.polish(Q[i], far)
        if ok:
            sup_pts.append(p)
    allp = np.concatenate((X, np.array(sup_pts).reshape(-1, 2)))
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = max(float((hi - lo).max()), 1e-6 * scale)
    res = settings["resolution"]
    pixel = span / (res - 8)
    lo = lo - 4 * pixel
    nx = int(math.ceil((hi[0] + 4 * pixel - lo[0]) / pixel))
    ny = int(math.ceil((hi[1] + 4 * pixel - lo[1]) / pixel))
    extent = (float(lo[0]), float(lo[0] + nx * pixel), float(lo[1]), float(lo[1] + ny * pixel))
    xs = lo[0] + (np.arange(nx) + 0.5) * pixel
    ys = lo[1] + (np.arange(ny) + 0.5) * pixel
    del rough

    def centre_of(iy, ix):
        return np.column_stack((xs[ix], ys[iy]))

    # 3. raster: hits, then flood fill ---------------------------------------------------
    state = np.zeros((ny, nx), dtype=np.int8)  # 0 untested, 1 inside, -1 outside
    dist = np.full((ny, nx), np.nan)
    near = np.full((ny, nx, 2), np.nan)
    inside_q: dict[tuple[int, int], np.ndarray] = {}
    bq: dict[tuple[int, int], np.ndarray] = {}
    ix = np.floor((X[:, 0] - lo[0]) / pixel).astype(int)
    iy = np.floor((X[:, 1] - lo[1]) / pixel).astype(int)
    cx = xs[ix] - X[:, 0]
    cy = ys[iy] - X[:, 1]
    order = np.lexsort((cx**2 + cy**2, iy * nx + ix))
    flat = (iy * nx + ix)[order]
    first = np.r_[True, flat[1:] != flat[:-1]]
    hit_idx = order[first]
    hy, hx = iy[hit_idx], ix[hit_idx]

    def test_inside(py, px, starts):
        """Gauss-Newton from starts to pixel centres; returns converged mask, postures."""
        C = centre_of(py, px)
        out_q = np.empty((len(py), problem.n))
        conv = np.zeros(len(py), dtype=bool)
        chunk = 4000
        for s in range(0, len(py), chunk):
            sl = slice(s, s + chunk)
            qq, rr = problem.gauss_newton(starts[sl], C[sl], iters=30)
            out_q[sl] = qq
            conv[sl] = rr <= tol_in
        return conv, out_q

    report("raster", 0, 1)
    conv, qq = test_inside(hy, hx, Q[hit_idx])
    for y, x_, c, q in zip(hy, hx, conv, qq):
        if c:
            state[y, x_] = 1
            dist[y, x_] = 0.0
            inside_q[(y, x_)] = q
    # candidate starts grow with the boundary postures found
    extra_x: list[np.ndarray] = []
    extra_q: list[np.ndarray] = []
    kernel = np.ones((3, 3), dtype=bool)
    rounds = 0
    total_polish = 0
    while True:
        rounds += 1
        inside = state == 1
        band = ndimage.binary_dilation(inside, structure=kernel) & (state == 0)
        # also untested pixels that a nearest point fell in
        py, px = np.nonzero(band)
        if py.size == 0 or rounds > 200:
            break
        C = centre_of(py, px)
        if extra_x:
            pts = np.concatenate((X, np.array(extra_x)))
            qs = np.concatenate((Q, np.array(extra_q)))
            tr = cKDTree(pts)
        else:
            pts, qs, tr = X, Q, tree
        # nearest inside neighbour posture is the best start; else the nearest cloud point
        starts = np.empty((len(py), problem.n))
        for k, (y, x_) in enumerate(zip(py, px)):
            best = None
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    qn = inside_q.get((y + dy, x_ + dx))
                    if qn is not None:
                        best = qn
                        break
                if best is not None:
                    break
            if best is None:
                best = qs[int(tr.query(C[k])[1])]
            starts[k] = best
        conv, qq = test_inside(py, px, starts)
        pack = (tr, pts, qs)
        for k, (y, x_) in enumerate(zip(py, px)):
            if conv[k]:
                state[y, x_] = 1
                dist[y, x_] = 0.0
                inside_q[(y, x_)] = qq[k]
                continue
            d, p, q, amb, _ = _nearest_point(problem, pack, C[k], pixel, starts=2, prune=2.0)
            total_polish += 1
            if d <= tol_in:
                state[y, x_] = 1
                dist[y, x_] = 0.0
                inside_q[(y, x_)] = q
                continue
            state[y, x_] = -1
            dist[y, x_] = d
            near[y, x_] = p
            bq[(y, x_)] = q
            extra_x.append(p)
            extra_q.append(q)
            # a nearest point in an untested pixel away from the region: open it
            (ny_, nx_, ok) = _pix(p, lo, pixel, ny, nx)
            if ok and state[ny_, nx_] == 0:
                state_near = state[max(ny_ - 1, 0) : ny_ + 2, max(nx_ - 1, 0) : nx_ + 2]
                if not (state_near == 1).any():
                    conv1, q1 = test_inside(np.array([ny_]), np.array([nx_]), q[None])
                    if conv1[0]:
                        state[ny_, nx_] = 1
                        dist[ny_, nx_] = 0.0
                        inside_q[(ny_, nx_)] = q1[0]
        report("raster", int((state != 0).sum()), int((state != 0).sum() + band.sum()))
    report("raster", 1, 1)
    # 3b. consistency: holes are re-checked, first by Gauss-Newton from many perturbed
    # inside postures around them (continuation), then with the full multi-start; d* is
    # 1-Lipschitz, so an outside centre farther than a neighbour's d* plus their spacing is
    # re-polished from the neighbour's nearest posture.
    hole_reached, hole_tried, near_q = _reopen_holes(
        problem, state, dist, near, inside_q, bq, centre_of, rng
    )
    if len(near_q):  # the closest attempts start the multi-start polish of what is left
        extra_x.extend(problem.values(near_q))
        extra_q.extend(near_q)
    keys_in = list(inside_q)
    pts = np.concatenate(
        (
            centre_of(np.array([k[0] for k in keys_in]), np.array([k[1] for k in keys_in])),
            np.array(extra_x).reshape(-1, 2),
        )
    )
    qs = np.concatenate(
        (np.array([inside_q[k] for k in keys_in]), np.array(extra_q).reshape(-1, problem.n))
    )
    pack = (cKDTree(pts), pts, qs)
    holes = ndimage.binary_fill_holes(state == 1) & (state != 1)
    for y, x_ in zip(*np.nonzero(holes)):
        c = centre_of(np.array([y]), np.array([x_]))[0]
        d, p, q, _, _ = _nearest_point(problem, pack, c, pixel)
        total_polish += 1
        if d <= tol_in:
            state[y, x_] = 1
            dist[y, x_] = 0.0
            near[y, x_] = np.nan
            inside_q[(y, x_)] = q
            bq.pop((y, x_), None)
        elif d < dist[y, x_]:
            dist[y, x_], near[y, x_], bq[(y, x_)] = d, p, q
    for _ in range(3):
        changed = 0
        for (y, x_), _q in list(bq.items()):
            if state[y, x_] != -1:
                continue
            c = centre_of(np.array([y]), np.array([x_]))[0]
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    k2 = (y + dy, x_ + dx)
                    if (dy or dx) and k2 in bq and state[k2] == -1:
                        lim = dist[k2] + pixel * math.hypot(dy, dx)
                        if dist[y, x_] > lim + 1e-12 * scale:
                            d, p, q, ok = problem.polish(bq[k2], c)
                            total_polish += 1
                            if ok and d < dist[y, x_]:
                                dist[y, x_], near[y, x_], bq[(y, x_)] = d, p, q
                                changed += 1
        if not changed:
            break
    raster = state == 1
    if not raster.any():
        raise SolverError("reference: no pixel centre could be shown inside the region")
    edge = ~raster & ndimage.binary_dilation(raster, structure=kernel)
    by, bx = np.nonzero(edge & np.isfinite(dist))
    boundary = near[by, bx]
    boundary_q = np.array([bq[(y, x_)] for y, x_ in zip(by, bx)]).reshape(-1, problem.n)
    # de-duplicate
    if len(boundary):
        keyb = np.round(boundary / (1e-9 * scale)).astype(np.int64)
        _, uniq = np.unique(keyb, axis=0, return_index=True)
        uniq.sort()
        boundary, boundary_q = boundary[uniq], boundary_q[uniq]
    # stored starts: one posture per inside pixel, plus the structured part of the cloud
    iy_in, ix_in = np.nonzero(raster)
    cloud_q = np.array([inside_q[(y, x_)] for y, x_ in zip(iy_in, ix_in)])
    cloud_x = centre_of(iy_in, ix_in)
    t_build = time.perf_counter() - t0

    region = ReferenceRegion(
        name=name,
        key=key,
        raster=raster,
        extent=extent,
        pixel=float(pixel),
        dist=dist,
        near=near,
        boundary=boundary,
        boundary_q=boundary_q,
        cloud_x=cloud_x,
        cloud_q=cloud_q,
        method="",
        accuracy={},
        settings=dict(settings),
        seconds=0.0,
        problem=problem,
    )
    # 4. own accuracy ---------------------------------------------------------------------
    report("accuracy", 0, 1)
    acc = _accuracy(region, problem, settings, rng, hit=(hy, hx))
    acc["polishes"] = total_polish
    acc["hole_pixels_reopened"] = hole_reached
    acc["hole_pixels_tried"] = hole_tried
    acc["flood_rounds"] = rounds
    region.accuracy = acc
    region.seconds = time.perf_counter() - t0
    acc["build_seconds_without_check"] = t_build
    region.method = _method_text(problem, Q.shape[0], region)
    report("accuracy", 1, 1)
    return region


# Re-opening holes: starts per rim pixel (nearest inside postures), their perturbations
# (fractions of each joint's range; 0 = as they are), Gauss-Newton iterations, rounds.
_HOLE_STARTS = 128
_HOLE_PERTURB = (0.0, 0.04, 0.1)
_HOLE_ITERS = 60
_HOLE_ROUNDS = 12


def _reopen_holes(problem, state, dist, near, inside_q, bq, centre_of, rng):
    """Try the enclosed outside pixels (holes) again; returns (reached, tried, postures).

    A hole pixel next to the region is tested inside by Gauss-Newton from the
    :data:`_HOLE_STARTS` nearest inside postures, as they are and perturbed by
    :data:`_HOLE_PERTURB` of each joint's range; a pixel shown inside lends its posture to
    the next round (continuation), until a round shows nothing. Needed where a sliver of
    the region is covered only by another branch of postures than the one of the inside
    pixels around it: on ``arm20-fixed-end`` at resolution 200 a 22-pixel slit at the
    concave corner of the waist (d* up to 1.1e-3 by the nearest-point polish) is reachable
    to residual 1e-16. Pixels not reached are left to the multi-start polish, which also
    starts from the returned postures (k, n): the closest attempt at each of them.
    """
    from scipy import ndimage
    from scipy.spatial import cKDTree

    width = problem.shi - problem.slo
    kernel = np.ones((3, 3), dtype=bool)
    reached = tried = 0
    closest: dict = {}
    for _ in range(_HOLE_ROUNDS):
        inside = state == 1
        holes = ndimage.binary_fill_holes(inside) & ~inside
        rim = holes & ndimage.binary_dilation(inside, structure=kernel)
        if not rim.any() or not inside_q:
            break
        keys = list(inside_q)
        kq = np.array([inside_q[k] for k in keys])
        tree = cKDTree(centre_of(np.array([k[0] for k in keys]), np.array([k[1] for k in keys])))
        kk = min(_HOLE_STARTS, len(keys))
        found = []
        ry, rx = np.nonzero(rim)
        for y, x_ in zip(ry, rx):
            if (y, x_) in inside_q:
                continue
            c = centre_of(np.array([y]), np.array([x_]))
            idx = np.atleast_1d(tree.query(c[0], k=kk)[1])
            S0 = kq[idx]
            S = np.concatenate(
                [problem.clip(S0 + rng.normal(size=S0.shape) * f * width) for f in _HOLE_PERTURB]
            )
            Q, res = problem.gauss_newton(S, np.repeat(c, len(S), axis=0), iters=_HOLE_ITERS)
            tried += 1
            j = int(np.argmin(res))
            if res[j] <= INSIDE_TOL * problem.scale:
                found.append(((y, x_), Q[j]))
            else:
                closest[(y, x_)] = Q[j]
        if not found:
            break
        for key, q in found:
            state[key] = 1
            dist[key] = 0.0
            near[key] = np.nan
            inside_q[key] = q
            bq.pop(key, None)
        reached += len(found)
    left = [q for key, q in closest.items() if state[key] != 1]
    return reached, tried, np.array(left).reshape(-1, problem.n)


def _pix(p, lo, pixel, ny, nx):
    ix = int(math.floor((p[0] - lo[0]) / pixel))
    iy = int(math.floor((p[1] - lo[1]) / pixel))
    return iy, ix, (0 <= ix < nx and 0 <= iy < ny)


def _accuracy(region: ReferenceRegion, problem: RegionProblem, settings, rng, hit) -> dict:
    """Independent second estimate of ``d*`` on test goals, and self-consistency checks."""
    from scipy.spatial import cKDTree

    acc: dict = {"pixel": region.pixel}
    scale = problem.scale
    ys_, xs_ = np.nonzero(np.isfinite(region.dist) & ~region.raster)
    xsc, ysc = region.centres()
    # direct: polish postures of boundary points against their centres
    stat = []
    for y, x_ in list(zip(ys_, xs_))[:: max(1, len(ys_) // 200)]:
        c = np.array([xsc[x_], ysc[y]])
        p = region.near[y, x_]
        j = np.flatnonzero(np.all(region.boundary == p, axis=1))
        if j.size:
            stat.append(problem.stationarity(region.boundary_q[j[0]], c))
    acc["boundary_stationarity_max"] = float(max(stat)) if stat else 0.0
    # hit pixels: a sample fell in the pixel, so d*(centre) <= pixel / sqrt(2)
    hy, hx = hit
    dd = region.dist[hy, hx]
    dd = dd[np.isfinite(dd)]
    acc["hit_pixel_max_distance_over_pixel"] = float(dd.max() / region.pixel) if dd.size else 0.0
    if settings["check_goals"] == 0:
        return acc
    k = settings["check_goals"]
    c0 = region.centroid
    ext = region.extent
    rad = 0.5 * math.hypot(ext[1] - ext[0], ext[3] - ext[2])
    ang = 2 * np.pi * (np.arange(k // 2) + 0.5 + 0.1234) / max(k // 2, 1)
    far = c0 + 1.2 * rad * np.column_stack((np.cos(ang), np.sin(ang)))
    near_out = np.column_stack((xsc[xs_], ysc[ys_]))
    pick = rng.choice(len(near_out), size=min(k - len(far), len(near_out)), replace=False)
    goals = np.concatenate((far, near_out[pick]))
    dA = region.query(goals).distance
    # method B: another seed's cloud, no growth, SLSQP
    rngB = np.random.default_rng(settings["seed"] + 7919)
    QB = _cloud(problem, max(settings["samples"] // 2, 100), rngB)
    if problem.mc:
        QB, hr = problem.gauss_newton(QB, None, iters=60)
        QB = QB[hr <= _CONSTRAINT_TOL * scale]
    XB = problem.values(QB)
    trB = cKDTree(XB)
    dB = np.empty(len(goals))
    for i, g in enumerate(goals):
        _, idx = trB.query(g, k=min(64, len(XB)))
        idx = np.atleast_1d(idx)
        best = math.inf
        used: list[int] = []
        for j in idx:
            if any(np.abs(QB[j] - QB[u]).max() < 0.05 for u in used):
                continue
            used.append(int(j))
            d, _, _, ok = problem.polish(QB[j], g, method="slsqp")
            if ok:
                best = min(best, d)
            if len(used) >= 8:
                break
        dB[i] = best if best > INSIDE_TOL * scale else 0.0
    diff = dA - dB
    acc["check_goals"] = int(len(goals))
    acc["check_max_abs_difference"] = float(np.max(np.abs(diff)))
    acc["check_B_better_max"] = float(max(0.0, np.max(diff)))  # B found a closer point
    acc["check_far_goals"] = int(len(far))
    acc["check_method_B"] = (
        "independent cloud (seed + 7919, half size, no growth), SLSQP multi-start from 8 "
        "diverse nearest postures"
    )
    return acc


def _method_text(problem: RegionProblem, ncloud: int, region: ReferenceRegion) -> str:
    acc = region.accuracy
    cons = (
        f"; constraints: {', '.join(c.kind for c in problem.constraints)} held at their "
        "targets (cloud projected on the manifold, SLSQP polish)"
        if problem.mc
        else ""
    )
    return (
        f"cloud of {ncloud} postures (n={problem.n}: "
        + ("full grid over the box" if problem.n <= 4 else "corners/structured runs/random")
        + f"){cons}; raster {region.raster.shape[1]}x{region.raster.shape[0]} of pixel "
        f"{region.pixel:.3g}, centres proven inside by Gauss-Newton to "
        f"{INSIDE_TOL:g}×scale, flood-filled; outside border centres polished "
        f"({'SLSQP' if problem.mc else 'L-BFGS-B'} + least_squares, multi-start); "
        f"independent check on {acc.get('check_goals', 0)} goals: max |d*_A - d*_B| = "
        f"{acc.get('check_max_abs_difference', float('nan')):.2e}; built in "
        f"{region.seconds:.1f} s"
    )


# --------------------------------------------------------------------------- contours
def _marching_squares(region: ReferenceRegion) -> list[np.ndarray]:
    """Closed boundary polylines of ``region.raster`` (see :meth:`ReferenceRegion.outline`)."""
    R = np.pad(region.raster, 1, constant_values=False)
    D = np.pad(region.dist, 1, constant_values=np.nan)
    N = np.pad(region.near, ((1, 1), (1, 1), (0, 0)), constant_values=np.nan)
    ny, nx = R.shape
    x0, _, y0, _ = region.extent
    px = region.pixel

    def centre(iy, ix):
        return np.array([x0 + (ix - 1 + 0.5) * px, y0 + (iy - 1 + 0.5) * px])

    def crossing(a, b):
        """Point on the edge between grid nodes a (inside) and b (outside)."""
        ca, cb = centre(*a), centre(*b)
        e = (ca - cb) / px
        d = D[b]
        p = N[b]
        t = 0.5
        if np.isfinite(d) and np.all(np.isfinite(p)) and d > 0:
            nrm = (cb - p) / d
            den = -float(e @ nrm)
            t = d / px / den if den > 1e-12 else 0.5
            t = min(max(t, 0.0), 1.0)
        return cb + t * px * e

    # edges keyed by their node pair; segments join edge keys
    segs: dict = {}

    def edge_key(a, b):
        return (a, b) if a <= b else (b, a)

    def add(k1, k2):
        segs.setdefault(k1, []).append(k2)
        segs.setdefault(k2, []).append(k1)

    for iy in range(ny - 1):
        row0, row1 = R[iy], R[iy + 1]
        for ix in range(nx - 1):
            v = (
                int(row0[ix])
                | (int(row0[ix + 1]) << 1)
                | (int(row1[ix + 1]) << 2)
                | (int(row1[ix]) << 3)
            )
            if v == 0 or v == 15:
                continue
            n00, n01, n11, n10 = (iy, ix), (iy, ix + 1), (iy + 1, ix + 1), (iy + 1, ix)
            eb = edge_key(n00, n01)  # bottom
            er = edge_key(n01, n11)  # right
            et = edge_key(n10, n11)  # top
            el = edge_key(n00, n10)  # left
            table = {
                1: [(el, eb)],
                2: [(eb, er)],
                3: [(el, er)],
                4: [(er, et)],
                5: [(el, et), (eb, er)],  # saddle: inside corners joined
                6: [(eb, et)],
                7: [(el, et)],
                8: [(et, el)],
                9: [(et, eb)],
                10: [(et, er), (el, eb)],  # saddle: inside corners joined
                11: [(et, er)],
                12: [(er, el)],
                13: [(er, eb)],
                14: [(eb, el)],
            }
            for k1, k2 in table[v]:
                add(k1, k2)

    def point_of(k):
        a, b = k
        return crossing(a, b) if R[a] else crossing(b, a)

    lines = []
    seen = set()
    for start in list(segs):
        if start in seen:
            continue
        path = [start]
        seen.add(start)
        prev, cur = None, start
        while True:
            nxt = [k for k in segs[cur] if k != prev and k not in seen]
            if not nxt:
                # closed if start is a neighbour of cur
                if prev is not None and start in segs[cur]:
                    path.append(start)
                break
            prev, cur = cur, nxt[0]
            seen.add(cur)
            path.append(cur)
        lines.append(np.array([point_of(k) for k in path]))
    lines.sort(key=len, reverse=True)
    return lines
