"""The reference problem: the region of a task stack, with its own batch kinematics.

For a stack ``[h_1, ..., h_r, x, (posture)]`` with ``x`` the moved task point (the CoM
task, or without one the last effector task), the region is

    R = { x(θ) : lower <= θ <= upper,  h_i(θ) = h_i*  for the levels above x }

and ``d*(g) = min_{θ feasible} |x(θ) - g|`` is 0 inside.

Everything here is independent of the solvers under test and of the model's own forward
kinematics: positions come from a batch forward kinematics written from the body data
(world CoM of body ``k``: ``g_k = O_k + R(φ_k) c_k``; ``G = Σ_k M_k g_k / m``), and the
optimisers are scipy's. :class:`RegionProblem` evaluates ``x``, ``h`` and their
Jacobians for a batch of postures, proves points inside by damped Gauss-Newton and
polishes nearest points; :func:`nearest_point` is the multi-start search for ``d*``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, minimize
from scipy.spatial import cKDTree
from threadpoolctl import ThreadpoolController

from qpcom.errors import InvalidInputError, SolverError
from qpcom.model import PlanarTree
from qpcom.tasks import CoMTask, EffectorTask, OrientationTask, Task, check_tasks

__all__ = [
    "INSIDE_TOL",
    "CONSTRAINT_TOL",
    "RegionProblem",
    "Starts",
    "nearest_point",
    "blas_single_thread",
]

INSIDE_TOL = 1e-11
"""A point is inside when some feasible posture puts the task point within
``INSIDE_TOL × scale`` of it (``scale`` = the model's reach)."""

POLISH_FAR = 16.0
"""Distance of a goal from the polish's start point, in scales, beyond which
:meth:`RegionProblem.polish` minimises the distance in a form free of ``|x - g|²``
(closer, nothing changes: the reference regions, their queries of far goals through
proxy goals :data:`~qpcom.region.raster.FAR` region sizes away included)."""
CONSTRAINT_TOL = 1e-11
"""A posture is feasible when ``|h(θ) - h*| <= CONSTRAINT_TOL × scale``."""

SAMPLE_SPAN = math.pi
"""Sampling range ``[-SAMPLE_SPAN, SAMPLE_SPAN]`` of an unlimited joint [rad]."""

_THREADPOOLS = ThreadpoolController()  # numpy's and scipy's BLAS are loaded by now


def blas_single_thread():
    """Return a context manager that runs BLAS single-threaded, then restores it.

    scipy's L-BFGS-B calls BLAS on vectors of length ``n``; with several BLAS threads on
    a busy machine each call can cost milliseconds, so every polish runs inside this.
    """
    return _THREADPOOLS.limit(limits=1, user_api="blas")


# --------------------------------------------------------------------------- kinematics
def _rot(c: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate ``v`` (..., 2) by the angles whose cosines ``c`` and sines ``s`` are given."""
    return np.stack((c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]), axis=-1)


_Frames = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


class _Kinematics:
    """Batch forward kinematics of a planar tree for postures ``Q`` (N, n).

    Independent of :meth:`qpcom.model.PlanarTree.frames`: built from the body data only.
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

    def com_single(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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

    def frames(self, Q: np.ndarray) -> _Frames:
        """Absolute angles (N, n), their cosines and sines, joint origins (N, n, 2)."""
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

    def com(self, fr: _Frames) -> np.ndarray:
        """Total centre of mass (N, 2) from the frames of :meth:`frames`."""
        _, c, s, org = fr
        g = org + _rot(c, s, self.body_com)
        return np.einsum("k,nkd->nd", self.mass, g) / self.total

    def com_jacobian(self, fr: _Frames) -> np.ndarray:
        """CoM Jacobian (N, 2, n): column ``j`` is ``z × Σ_{k carried by j} M_k (g_k - O_j) / m``."""
        _, c, s, org = fr
        g = org + _rot(c, s, self.body_com)
        S = np.einsum("kj,nkd->njd", self.anc_m, g)
        T = (S - self.aug[None, :, None] * org) / self.total
        return np.stack((-T[..., 1], T[..., 0]), axis=1)

    def point(self, fr: _Frames, body: int, local: np.ndarray) -> np.ndarray:
        """World position (N, 2) of the point ``local`` of ``body``."""
        _, c, s, org = fr
        return org[:, body] + _rot(c[:, body], s[:, body], local)

    def point_jacobian(self, fr: _Frames, body: int, local: np.ndarray) -> np.ndarray:
        """Jacobian (N, 2, n) of :meth:`point`."""
        _, c, s, org = fr
        E = org[:, body] + _rot(c[:, body], s[:, body], local)
        arm = (E[:, None, :] - org) * self.anc[body][None, :, None]
        return np.stack((-arm[..., 1], arm[..., 0]), axis=1)


@dataclass(frozen=True)
class _Spec:
    """One task as a batch function: ``kind`` is com, effector or orientation."""

    kind: str
    body: int = -1
    local: tuple = (0.0, 0.0)
    target: tuple = ()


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


# --------------------------------------------------------------------------- the problem
class RegionProblem:
    """The reachable-region problem of a task stack (see the module docstring).

    Parameters
    ----------
    model : PlanarTree
        The figure.
    tasks : Task or sequence of Task
        Priority stack. The moved level is the :class:`~qpcom.tasks.CoMTask` if any, else
        the last non-posture level, which must then be an
        :class:`~qpcom.tasks.EffectorTask`. Levels above it are equality constraints at
        their targets; levels below it and the posture level do not restrict the region
        and are ignored.

    Raises
    ------
    InvalidInputError
        ``model`` not a planar tree, ``tasks`` not a stack of tasks that fit it
        (:func:`~qpcom.tasks.check_tasks`), no CoM or effector task to move, or a level
        of a kind the reference cannot hold.
    """

    def __init__(self, model: PlanarTree, tasks: Task | Sequence[Task]):
        if not isinstance(model, PlanarTree):
            raise InvalidInputError(f"model: expected a PlanarTree, got {type(model).__name__}")
        stack, _ = check_tasks(model, tasks)  # (the posture level does not restrict it)
        k = next((i for i, t in enumerate(stack) if isinstance(t, CoMTask)), None)
        if k is None:
            k = len(stack) - 1
            if not isinstance(stack[k], EffectorTask):
                raise InvalidInputError(
                    "tasks: the region needs a CoMTask or a last EffectorTask (a 2-D point), "
                    f"got {type(stack[k]).__name__} last"
                )
        self.model = model
        self.kin = _Kinematics(model)
        self.n = model.n
        self.level = k
        self.target = _spec_of(model, stack[k], f"tasks[{k}]")
        self.constraints = [_spec_of(model, t, f"tasks[{i}]") for i, t in enumerate(stack[:k])]
        self.goal = np.asarray(self.target.target, float)
        self.ctarget = (
            np.concatenate([np.asarray(c.target, float) for c in self.constraints])
            if self.constraints
            else np.zeros(0)
        )
        self.mc = int(self.ctarget.size)
        self.lower = np.asarray(model.lower, float)
        self.upper = np.asarray(model.upper, float)
        self.slo = np.where(np.isfinite(self.lower), self.lower, -SAMPLE_SPAN)
        self.shi = np.where(np.isfinite(self.upper), self.upper, SAMPLE_SPAN)
        self.scale = float(model.reach)

    # -- batch values and Jacobians ----------------------------------------------------
    def _eval(
        self, spec: _Spec, Q: np.ndarray, fr: _Frames, jac: bool
    ) -> tuple[np.ndarray, np.ndarray | None]:
        if spec.kind == "com":
            return self.kin.com(fr), (self.kin.com_jacobian(fr) if jac else None)
        if spec.kind == "effector":
            loc = np.asarray(spec.local)
            v = self.kin.point(fr, spec.body, loc)
            return v, (self.kin.point_jacobian(fr, spec.body, loc) if jac else None)
        v = fr[0][:, spec.body : spec.body + 1]
        if not jac:
            return v, None
        return v, np.broadcast_to(self.kin.anc[spec.body], (Q.shape[0], 1, self.n)).copy()

    def values(self, Q: np.ndarray) -> np.ndarray:
        """Task point ``x(θ)`` (N, 2) of postures ``Q`` (N, n)."""
        Q = np.atleast_2d(Q)
        return self._eval(self.target, Q, self.kin.frames(Q), False)[0]

    def evaluate(self, Q: np.ndarray, jac: bool = True) -> tuple:
        """Evaluate the moved point and the constraints on postures ``Q`` (N, n).

        Returns
        -------
        x : (N, 2) task point; Jx : (N, 2, n) its Jacobian (None unless ``jac``);
        h : (N, mc) constraint residual ``h(θ) - h*``; Jh : (N, mc, n) (None unless ``jac``).
        """
        Q = np.atleast_2d(Q)
        fr = self.kin.frames(Q)
        x, Jx = self._eval(self.target, Q, fr, jac)
        if not self.constraints:
            N = Q.shape[0]
            return x, Jx, np.zeros((N, 0)), (np.zeros((N, 0, self.n)) if jac else None)
        parts = [self._eval(c, Q, fr, jac) for c in self.constraints]
        h = np.concatenate([v for v, _ in parts], axis=1) - self.ctarget
        Jh = np.concatenate([J for _, J in parts if J is not None], axis=1) if jac else None
        return x, Jx, h, Jh

    def clip(self, Q: np.ndarray) -> np.ndarray:
        """Postures clipped to the joint box."""
        return np.clip(Q, self.lower, self.upper)

    # -- batch damped Gauss-Newton on the box ----------------------------------------
    def gauss_newton(
        self, Q: np.ndarray, goals: np.ndarray | None, iters: int = 40
    ) -> tuple[np.ndarray, np.ndarray]:
        """Solve ``[h(θ) - h*; x(θ) - goal] = 0`` for each row of ``Q`` (N, n).

        Damped Gauss-Newton steps (damping ``1e-9 × scale²``, each step scaled to at most
        0.3 rad per joint) clipped to the box; with ``goals`` None only ``h = h*`` is
        solved (projection on the constraint manifold).

        Returns
        -------
        postures (N, n) and residual norms (N,) [length].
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

    # -- scipy polishing -----------------------------------------------------------------
    def _bounds(self) -> list[tuple[float | None, float | None]]:
        return [
            (None if not math.isfinite(lo) else lo, None if not math.isfinite(hi) else hi)
            for lo, hi in zip(self.lower, self.upper)
        ]

    def polish(
        self, q: np.ndarray, goal: np.ndarray, method: str = "auto"
    ) -> tuple[float, np.ndarray, np.ndarray, bool]:
        """Polish posture ``q`` towards the nearest feasible point to ``goal``.

        Minimises ``½|x(θ) - g|² / scale²`` over the box: L-BFGS-B (``ftol=1e-30``,
        ``gtol=1e-11``, ``maxcor=30``) without constraints, SLSQP (``ftol=1e-16``) with
        them or when ``method="slsqp"``; then, once the distance is below
        ``1e-5 × scale``, ``least_squares`` on ``[h - h*; x - g]``. For a goal farther
        than :data:`POLISH_FAR` scales from the start point ``x₀``, with ``g - x₀ = D u``,
        the same minimiser's ``(|x - x₀|² / (2D) - (x - x₀)·u) / scale``, free of the
        rounding of ``|x - g|²`` (at 1e6 scales SLSQP stopped 0.18 scale short).

        Returns
        -------
        distance [length], point (2,), posture (n,), and ``ok``: false when the optimiser
        left the constraints unsatisfied (the numbers are then not to be trusted).
        """
        goal = np.asarray(goal, float)
        q = self.clip(np.asarray(q, float))
        s2 = 1.0 / self.scale**2

        if self.target.kind == "com":

            def point(t):
                """``(x, Jᵀ·)``: the CoM and its Jacobian's transpose product."""
                x, T = self.kin.com_single(t)
                return x, lambda r: T[:, 0] * r[1] - T[:, 1] * r[0]

        else:

            def point(t):
                x, Jx, _, _ = self.evaluate(t[None])
                return x[0], Jx[0].T.dot

        x0 = point(q)[0]
        D = float(np.linalg.norm(goal - x0))
        if D <= POLISH_FAR * self.scale:

            def fg(t):
                x, Jt = point(t)
                r = x - goal
                return 0.5 * s2 * float(r @ r), s2 * Jt(r)

        else:
            u, s1 = (goal - x0) / D, 1.0 / self.scale

            def fg(t):
                x, Jt = point(t)
                w = x - x0
                return s1 * (float(w @ w) / (2.0 * D) - float(w @ u)), s1 * Jt(w / D - u)

        bounds = self._bounds()
        if self.mc == 0 and method == "auto":
            options = {"ftol": 1e-30, "gtol": 1e-11, "maxiter": 5000, "maxls": 60, "maxcor": 30}
            out = minimize(fg, q, jac=True, method="L-BFGS-B", bounds=bounds, options=options)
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
        if self.mc and hn > CONSTRAINT_TOL * self.scale:
            # SLSQP may stop slightly off the manifold: restore it (Gauss-Newton on h).
            qb2, hr = self.gauss_newton(qb[None], None)
            if hr[0] <= CONSTRAINT_TOL * self.scale:
                qb = qb2[0]
                x = self.values(qb[None])
                d = float(np.linalg.norm(x[0] - goal))
                hn = float(hr[0])
        if d < 1e-5 * self.scale:
            qb, x, d, hn = self._least_squares(qb, x, d, hn, goal)
        ok = hn <= 1e3 * CONSTRAINT_TOL * self.scale
        return d, x[0].copy(), qb, ok

    def _least_squares(self, qb, x, d, hn, goal):
        """Near zero residual, Gauss-Newton converges quadratically where the others crawl."""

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
        except ValueError:  # a joint with lower == upper: least_squares needs lower < upper
            return qb, x, d, hn
        qn = self.clip(ls.x)
        xn, _, hh, _ = self.evaluate(qn[None], jac=False)
        dn = float(np.linalg.norm(xn[0] - goal))
        hnn = float(np.linalg.norm(hh[0])) if self.mc else 0.0
        # only a point that still satisfies the constraints may replace the result
        if dn < d and hnn <= max(hn, CONSTRAINT_TOL * self.scale):
            return qn, xn, dn, hnn
        return qb, x, d, hn

    def stationarity(self, q: np.ndarray, goal: np.ndarray) -> float:
        """Projected gradient norm of ``½|x - g|²`` (constraints: least-squares multipliers)."""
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

    def describe(self) -> dict:
        """Return the data the region depends on (model, moved point, constraints), for the cache key."""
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


# --------------------------------------------------------------------------- d* search
@dataclass
class Starts:
    """Candidate starts of the nearest-point search: points (k, 2), postures (k, n)."""

    points: np.ndarray
    postures: np.ndarray
    tree: cKDTree = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Build the k-d tree of the points."""
        self.tree = cKDTree(self.points)

    def select(
        self, g: np.ndarray, pixel: float, k: int = 48, m: int = 6, prune: float = 6.0
    ) -> list[int]:
        """Return the indices of up to ``m`` diverse starts among the ``k`` nearest to ``g``.

        Two starts are alike when their points are within ``1.5 pixel`` and their
        postures within 0.05 rad; starts farther than ``prune`` pixels beyond the nearest
        are dropped.
        """
        pts, qs = self.points, self.postures
        dd, ii = self.tree.query(g, k=min(k, len(pts)))
        dd, ii = np.atleast_1d(dd), np.atleast_1d(ii)
        chosen: list[int] = []
        best = dd[0]
        for d, i in zip(dd, ii):
            if d > best + prune * pixel and len(chosen) >= 1:
                break
            ok = True
            for j in chosen:
                if (
                    np.linalg.norm(pts[i] - pts[j]) < 1.5 * pixel
                    and np.abs(qs[i] - qs[j]).max() < 0.05
                ):
                    ok = False
                    break
            if ok:
                chosen.append(int(i))
            if len(chosen) >= m:
                break
        return chosen


def nearest_point(
    problem: RegionProblem,
    starts: Starts,
    g: np.ndarray,
    pixel: float,
    count: int = 6,
    prune: float = 6.0,
) -> tuple[float, np.ndarray, np.ndarray, bool, float]:
    """Find ``d*(g)`` for one goal by a multi-start polish.

    Parameters
    ----------
    problem : RegionProblem
    starts : Starts
        Candidate points and postures; up to ``count`` diverse ones near ``g`` are
        polished (:meth:`Starts.select` with ``prune``).
    g : (2,) goal [length].
    pixel : the raster's pixel size [length] (the scale of "diverse").

    Returns
    -------
    d* [length], nearest point (2,) (``g`` itself inside), posture (n,), ``ambiguous``
    (a distinct second optimum within ``1e-6 × scale`` of the distance) and the distance
    of that second optimum (inf when none).

    Raises
    ------
    SolverError
        No polished start satisfied the constraints.
    """
    tol_in = INSIDE_TOL * problem.scale
    results = []
    for i in starts.select(g, pixel, m=count, prune=prune):
        d, p, q, ok = problem.polish(starts.postures[i], g)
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
    return d, p, q, bool(second - d <= 1e-6 * problem.scale), second
