"""Ground regions of standing spatial figures: border tracing, an independent reference, measures.

A standing scenario (SPEC section 8) holds frames (the soles) first and moves the CoM's
ground projection ``c(q) = G(q)[x, y]`` second. For a goal ``g`` on the ground the
problem its solvers settle on is

    min_q  f(q) = ½ |c(q) − g|²   s.t.  h(q) = (log6(M_k*⁻¹ M_k(q)))_k = 0,  lo ≤ q ≤ hi,

on the configuration manifold (only one-dimensional joints with finite limits are boxed).

:func:`trace_ground` solves it with qpcom's driver for ``K`` goals on a circle around the
start CoM (protocols ``radial``: every goal from the start configuration;
``continuation``: each goal from the previous border configuration).

The reference (:func:`ground_reference`) solves the same problem without qpcom's solvers
nor its kinematics wrapper: Pinocchio's forward kinematics, CoM and frame Jacobians,
SLSQP (scipy) in the tangent coordinates ``x`` of ``q(x) = integrate(q_0, x)`` around the
start ``q_0``, from ``x = 0``, from its own solution of the previous goal and from seeded
starts in the joint box; the best feasible point per goal is its border point ``p*(g)``
and ``d*(g) = |p*(g) − g|``.

:func:`lp_stationarity` is SPEC section 8's independent first-order check: the optimal
value of the linear program

    min_d ∇f·d   s.t.  J_h d = 0,  |d|∞ ≤ 1,  d_i ≥ 0 at a lower limit, d_i ≤ 0 at an upper,

over tangent directions ``d`` at ``q`` (``J_h`` the held frames' Jacobians, 6 rows each),
solved on the null space of ``J_h`` with HiGHS; its negated value (≥ 0, zero at a
first-order stationary point) is reported [m²/rad].

:func:`measure_ground` gives every measure of a traced point: the LP stationarity, the
held frames' drift ``max_k |h_k(q)|`` [m, rad], the joint-limit violation of the chart
coordinates [rad], the global error ``|c(q) − g| − d*(g)`` and the distance to the
reference's point [m], and the label of :func:`qpcom.region.metrics.point_label`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import linprog, minimize
from scipy.spatial import ConvexHull

from qpcom.driver import solve
from qpcom.errors import InvalidInputError, SolverError
from qpcom.optimality import LIMIT_ATOL
from qpcom.region.border import DEFAULT_PHASE, START_HOLD_RTOL, START_TIE_RTOL
from qpcom.region.metrics import SUCCESS_RTOL, hausdorff, limit_violation, point_label
from qpcom.robot import RobotModel, load_pinocchio
from qpcom.scenarios import Scenario
from qpcom.tasks import CoMTask, FrameTask, Task, TaskGroup
from qpcom.validation import (
    as_float_array,
    check_coordinates,
    check_finite_vector,
    check_int,
    check_positive,
)

__all__ = [
    "GROUND_PROTOCOLS",
    "GROUND_STARTS",
    "HELD_ATOL",
    "LP_STATIONARY_TOL",
    "GroundPoint",
    "GroundMeasures",
    "GroundReference",
    "HeldKinematics",
    "ground_goals",
    "trace_ground",
    "lp_stationarity",
    "ground_reference",
    "measure_ground",
    "outline_hausdorff",
    "polygon_area",
    "region_extent",
    "convex_hull",
]

GROUND_PROTOCOLS = ("radial", "continuation")
"""Protocols of :func:`trace_ground`."""
GROUND_STARTS = 3
"""Starts per goal of :func:`trace_ground` by default: the protocol's and the final postures
of the two neighbouring goals. A standing stack has many stationary points (different
joints on their limits); the neighbours' postures lead out of the poorer ones
(docs/spatial.md, "Local optima", measures how many)."""
HELD_ATOL = 1e-9
"""A held frame holds when its pose error ``|log6|`` is at most this [m, rad] (issue 13)."""
LP_STATIONARY_TOL = 1e-7
"""A point is stationary when :func:`lp_stationarity` is at most this [m²/rad] (issue 13)."""
LP_TOL = 1e-10
"""HiGHS's primal and dual feasibility tolerances in :func:`lp_stationarity`."""
LP_METHODS = ("highs", "highs-ipm")
""":func:`lp_stationarity`'s solvers in order: HiGHS's own choice (a simplex), then, where
it fails, its interior point method (on a Panda posture with both fingers on a limit the
simplex stops with numerical trouble; the interior point method solves it)."""
RANK_RTOL = 1e-10
"""Singular values of ``J_h`` below this × the largest count as zero (its null space)."""
REFERENCE_FTOL = 1e-15
"""SLSQP's ``ftol`` in the reference (absolute, on its objective: ``½|c − g|²`` [m²], or
its far form [m] beyond :data:`REFERENCE_FAR`)."""
REFERENCE_FAR = math.sqrt(2.0 * REFERENCE_FTOL / np.finfo(float).eps)
"""Distance of a goal from the start CoM [m] (about 3 m) beyond which the rounding of
``½|c − g|²``, ``ε |c − g|² / 2``, exceeds :data:`REFERENCE_FTOL`: the reference then
minimises the distance in a form without ``|c − g|²`` (:func:`_reference_one`)."""
REFERENCE_MAXITER = 500
"""SLSQP's iteration budget per start of the reference."""
REFERENCE_FEASIBLE_ATOL = 1e-9
"""A reference start counts when its held error is at most this [m, rad]."""
START_SPREAD = 0.3
"""Seeded reference starts: ``x = START_SPREAD · u`` with ``u`` uniform in the box
around the start (as a fraction of each joint's room to its limits)."""


@dataclass
class GroundPoint:
    """One solve of a ground-border trace.

    Attributes
    ----------
    goal : (2,) ground goal of the CoM [m].
    com : (2,) CoM ground projection reached [m].
    configuration : (nq,) final configuration.
    status : the solver's status (``"converged"``, ``"max_iters"``, ``"stalled"``, ``"failed"``).
    stationarity : the driver's own stack stationarity at the end [m²/rad].
    held_drift : largest error norm of the held frame tasks [m, rad] (qpcom's tasks).
    limits : ``{joint name: "Min" | "Max"}`` of the chart coordinates on a limit.
    seconds : wall time of the solve [s]; steps, newton_steps : steps taken, of them finish steps.
    step_seconds : (steps,) per step [s].
    method, backend, protocol : what produced it; start : ``"q0"`` or ``"warm"``.
    index : position in the trace.
    """

    goal: np.ndarray
    com: np.ndarray
    configuration: np.ndarray
    status: str
    stationarity: float
    held_drift: float
    limits: dict[str, str]
    seconds: float
    steps: int
    newton_steps: int
    method: str
    backend: str | None
    protocol: str = "radial"
    start: str = "q0"
    index: int = 0
    step_seconds: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def distance_to_goal(self) -> float:
        """``|com − goal|`` [m]."""
        return float(np.linalg.norm(self.com - self.goal))


def check_ground_goals(goals: Any) -> np.ndarray:
    """Return ``goals`` as a finite (k, 2) float array [m], or raise naming what came."""
    G = as_float_array("goals", goals, "ground goals (k, 2)")
    if G.ndim != 2 or G.shape[1] != 2 or G.shape[0] == 0:
        raise InvalidInputError(f"goals: expected ground goals of shape (k, 2), got {G.shape}")
    if not np.all(np.isfinite(G)):
        raise InvalidInputError("goals: expected finite ground goals, got NaN or inf")
    check_coordinates("goals", G.ravel())
    return G


def _standing(scenario: Scenario) -> tuple[RobotModel, list[FrameTask], CoMTask, int]:
    """Check a standing scenario: its model, held frame tasks, ground CoM task and its level."""
    if not isinstance(scenario, Scenario):
        raise InvalidInputError(
            f"scenario: expected a standing Scenario (e.g. qpcom.scenario('talos-standing')), "
            f"got {type(scenario).__name__}"
        )
    model = scenario.model
    if not isinstance(model, RobotModel):
        raise InvalidInputError(
            f"scenario: expected a spatial scenario (a RobotModel, e.g. 'talos-standing'), "
            f"got {scenario.name!r} with a {type(model).__name__}"
        )
    k = scenario.com_level
    if k < 0:
        raise InvalidInputError(f"scenario: expected a CoM task in {scenario.name!r}, got none")
    com = scenario.tasks[k]
    if com.axes != "xy":
        raise InvalidInputError(
            f"scenario: expected the CoM task on the ground axes 'xy', got axes {com.axes!r}"
        )
    held = [t for t in _members(scenario.tasks[:k]) if isinstance(t, FrameTask)]
    return model, held, com, k


def _members(tasks: Sequence[Task]) -> list[Task]:
    """Return the tasks of a stack, each :class:`~qpcom.tasks.TaskGroup` replaced by its members."""
    out: list[Task] = []
    for t in tasks:
        out.extend(t.tasks if isinstance(t, TaskGroup) else (t,))
    return out


def ground_goals(
    scenario: Scenario, k: int, *, radius: float = 1.0, phase: float = DEFAULT_PHASE
) -> np.ndarray:
    """Return ``k`` goals (k, 2) [m] on a circle around the start CoM's ground projection.

    The angles are ``2π (i + ½ + phase) / k`` counter-clockwise from +x (as
    :func:`qpcom.region.border.radial_goals`).
    """
    k = check_int("K", k, minimum=1)
    radius = float(check_coordinates("radius", [check_positive("radius", radius)], 1)[0])
    model, _, com, _ = _standing(scenario)
    c0 = model.com(scenario.q0)[:2]
    a = 2 * np.pi * (np.arange(k) + 0.5 + float(phase)) / k
    return c0 + radius * np.column_stack((np.cos(a), np.sin(a)))


def trace_ground(
    scenario: Scenario,
    goals: Any = None,
    *,
    method: str = "cic-active",
    K: int = 16,
    radius: float = 1.0,
    protocol: str = "radial",
    starts: int = GROUND_STARTS,
    **options: Any,
) -> list[GroundPoint]:
    """Solve the scenario's stack for ground goals of the CoM, one :class:`GroundPoint` each.

    Parameters
    ----------
    scenario : Scenario
        A standing scenario (a :class:`~qpcom.robot.RobotModel`, held frames, then
        ``CoMTask(axes="xy")``).
    goals : (k, 2) array-like, optional
        Ground goals [m]; default :func:`ground_goals` with ``K`` and ``radius``.
    method : str
        A method of :func:`qpcom.driver.solve`.
    K : int
        Number of goals when ``goals`` is not given.
    radius : float
        Radius of the default goal circle around the start CoM [m].
    protocol : str
        ``"radial"`` (every goal from ``scenario.q0``) or ``"continuation"`` (each from
        the previous final configuration).
    starts : int
        Starts per goal (default :data:`GROUND_STARTS`; 1: the protocol's start only).
        With ``starts > 1``, every goal is solved again from
        the final configurations of the ``starts - 1`` goals nearest to it in the list (``i ± 1``,
        ``i ± 2``, ...: neighbours on the goal circle), taken as they stand after the
        goals before it were improved; a converged solve whose soles stay held and whose
        CoM ends nearer its goal (by more than ``START_TIE_RTOL`` of the figure's reach)
        replaces the kept point. The stationary points of a standing stack are many
        (different joints on their limits); neighbours' postures lead out of the poorer.
    **options
        Driver settings and QP options, over ``scenario.solve_options``.

    Returns
    -------
    list of GroundPoint
        ``start`` says where the kept solve began: ``"q0"``, ``"warm"`` (the previous
        goal's configuration) or ``"goal j"`` (goal ``j``'s configuration, a seed);
        ``seconds`` is the time of every start tried for the goal.
    """
    model, held, com_task, level = _standing(scenario)
    if protocol not in GROUND_PROTOCOLS:
        raise InvalidInputError(
            f"protocol: expected one of {', '.join(GROUND_PROTOCOLS)}, got {protocol!r}"
        )
    if goals is None:
        G = ground_goals(scenario, K, radius=radius)
    else:
        G = check_ground_goals(goals)
    starts = check_int("starts", starts, minimum=1)
    opts = {**scenario.solve_options, **options}
    hold = START_HOLD_RTOL * model.reach
    tie = START_TIE_RTOL * model.reach

    def run(i: int, goal: np.ndarray, start: Any, label: str) -> GroundPoint:
        res = solve(model, scenario.with_com_goal(goal), start, method=method, **opts)
        q = np.asarray(res.q, dtype=float)
        fr = model.frames(model.check_posture(q))
        drift = max((float(np.linalg.norm(t.error(model, fr))) for t in held), default=0.0)
        return GroundPoint(
            goal=np.array(goal, dtype=float),
            com=np.array(fr.com[:2], dtype=float),
            configuration=q.copy(),
            status=res.status.value,
            stationarity=res.max_stationarity,
            held_drift=drift,
            limits=res.at_limits,
            seconds=float(res.seconds),
            steps=int(res.iterations),
            newton_steps=int(res.newton_steps),
            method=res.method,
            backend=res.backend,
            protocol=protocol,
            start=label,
            index=i,
            step_seconds=np.asarray(res.step_seconds, dtype=float),
        )

    out: list[GroundPoint] = []
    q = np.asarray(scenario.q0, dtype=float)
    for i, goal in enumerate(G):
        warm = protocol == "continuation" and i > 0
        out.append(run(i, goal, q if warm else scenario.q0, "warm" if warm else "q0"))
        q = out[-1].configuration
    k = len(out)
    for i in range(k if starts > 1 else 0):
        seeds = sorted((j for j in range(k) if j != i), key=lambda j: (_ring(i, j, k), j))
        for j in seeds[: starts - 1]:
            trial = run(i, G[i], out[j].configuration, f"goal {j}")
            best = out[i]
            gain = np.linalg.norm(best.com - best.goal) - np.linalg.norm(trial.com - trial.goal)
            if trial.status == "converged" and trial.held_drift <= hold and gain > tie:
                trial.seconds += best.seconds  # the point's time counts every start tried
                out[i] = trial
            else:
                best.seconds += trial.seconds
    return out


def _ring(i: int, j: int, k: int) -> int:
    """Distance of index ``j`` from ``i`` on a ring of ``k`` goals."""
    d = abs(i - j) % k
    return min(d, k - d)


class HeldKinematics:
    """Pinocchio's kinematics of a standing problem, independent of qpcom's model wrapper.

    Everything is on the tangent space at the configuration given (directions ``d`` of
    ``integrate(q, d)``), or, for the ``*_x`` methods, in the coordinates ``x`` of
    ``q(x) = integrate(q_0, x)`` around the start ``q_0``.

    Parameters
    ----------
    scenario : Scenario
        A standing scenario; its ``model.model`` (the ``pinocchio.Model``), held frame
        tasks (pose or position form) and start are read.
    """

    def __init__(self, scenario: Scenario):
        pin = load_pinocchio()
        model, held, _, _ = _standing(scenario)
        self.pin = pin
        self.model = pin.Model(model.model)
        self.data = self.model.createData()
        self.q0 = np.asarray(scenario.q0, dtype=float).copy()
        if self.q0.shape != (self.model.nq,):
            raise InvalidInputError(
                f"scenario.q0: expected a configuration ({self.model.nq},), got {self.q0.shape}"
            )
        self.frame_ids = [int(self.model.getFrameId(t.frame)) for t in held]
        # a pose target as an SE3, a position target as its (3,) point
        self.targets = [
            np.asarray(t.target, dtype=float).copy()
            if t.position_only
            else pin.SE3(np.asarray(t.target, dtype=float))
            for t in held
        ]
        self.rows = [3 if t.position_only else 6 for t in held]
        nv = int(self.model.nv)
        lo = np.full(nv, -np.inf)
        hi = np.full(nv, np.inf)
        iq = np.zeros(nv, dtype=int) - 1
        names = [""] * nv
        m = self.model
        for j in range(1, m.njoints):
            jm = m.joints[j]
            for k in range(jm.nv):
                names[jm.idx_v + k] = m.names[j] if jm.nv == 1 else f"{m.names[j]}:{k}"
            if jm.nq == 1 and jm.nv == 1:
                a, b = float(m.lowerPositionLimit[jm.idx_q]), float(m.upperPositionLimit[jm.idx_q])
                if abs(a) < 1e300 and abs(b) < 1e300:
                    lo[jm.idx_v], hi[jm.idx_v], iq[jm.idx_v] = a, b, jm.idx_q
        self.lower, self.upper, self.q_index = lo, hi, iq
        self.bounded = np.flatnonzero(iq >= 0)
        self.names = tuple(names)
        self.nv = nv

    # ------------------------------------------------------------------ tangent at q
    def _compute(self, q: np.ndarray) -> None:
        pin = self.pin
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)

    def com_xy(self, q: np.ndarray) -> np.ndarray:
        """CoM ground projection (2,) [m] at configuration ``q`` (nq,)."""
        return np.array(self.pin.centerOfMass(self.model, self.data, q)[:2], dtype=float)

    def evaluate(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return ``c`` (2,), ``J_c`` (2, nv), ``h`` (r,), ``J_h`` (r, nv) at ``q`` (nq,).

        ``h`` stacks, per held frame, ``log6(M_k*⁻¹ M_k(q))`` (6 rows; ``J_h = Jlog6 ·
        J_local``) for a pose target, or ``p_k(q) - p_k*`` (3 rows, world axes; the linear
        rows of the ``LOCAL_WORLD_ALIGNED`` Jacobian) for a position target: exact on the
        tangent space at ``q``.
        """
        pin = self.pin
        self._compute(q)
        Jc = np.array(pin.jacobianCenterOfMass(self.model, self.data, q, False), dtype=float)
        c = np.array(self.data.com[0][:2], dtype=float)
        hs, Js = [], []
        for fid, T in zip(self.frame_ids, self.targets):
            if isinstance(T, np.ndarray):
                hs.append(np.array(self.data.oMf[fid].translation, dtype=float) - T)
                J = pin.getFrameJacobian(
                    self.model, self.data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
                )
                Js.append(np.array(J, dtype=float)[:3])
                continue
            X = T.actInv(self.data.oMf[fid])
            hs.append(np.array(pin.log6(X).vector, dtype=float))
            J = pin.getFrameJacobian(self.model, self.data, fid, pin.ReferenceFrame.LOCAL)
            Js.append(np.asarray(pin.Jlog6(X), dtype=float) @ np.asarray(J, dtype=float))
        h = np.concatenate(hs) if hs else np.zeros(0)
        Jh = np.vstack(Js) if Js else np.zeros((0, self.nv))
        return c, Jc[:2], h, Jh

    def held_drift(self, q: np.ndarray) -> float:
        """Largest held error over the held frames, ``|log6(M_k*⁻¹ M_k(q))|`` or ``|p_k - p_k*|`` [m, rad]."""
        _, _, h, _ = self.evaluate(q)
        ends = np.cumsum(self.rows)
        return max(
            (float(np.linalg.norm(h[e - r : e])) for r, e in zip(self.rows, ends)), default=0.0
        )

    def limit_masks(self, q: np.ndarray, atol: float = LIMIT_ATOL) -> tuple[np.ndarray, np.ndarray]:
        """Tangent coordinates (nv,) at their lower / upper limit (within ``atol``) at ``q``."""
        at_lo = np.zeros(self.nv, dtype=bool)
        at_hi = np.zeros(self.nv, dtype=bool)
        b = self.bounded
        v = q[self.q_index[b]]
        at_lo[b] = v <= self.lower[b] + atol
        at_hi[b] = v >= self.upper[b] - atol
        return at_lo, at_hi

    # ------------------------------------------------------------------ coordinates x
    def configuration(self, x: np.ndarray) -> np.ndarray:
        """``q(x) = integrate(q_0, x)`` (nq,)."""
        return np.asarray(self.pin.integrate(self.model, self.q0, x), dtype=float)

    def box_x(self) -> list[tuple[float | None, float | None]]:
        """Bounds of ``x`` (scipy's form): the joint box shifted by the start."""
        out: list[tuple[float | None, float | None]] = [(None, None)] * self.nv
        for i in self.bounded:
            v0 = float(self.q0[self.q_index[i]])
            out[i] = (float(self.lower[i]) - v0, float(self.upper[i]) - v0)
        return out

    def chain_x(self, x: np.ndarray) -> np.ndarray:
        """``dIntegrate(q_0, x)`` (nv, nv): tangent Jacobians at ``q(x)`` times it are ∂/∂x."""
        pin = self.pin
        return np.asarray(
            pin.dIntegrate(self.model, self.q0, x, pin.ArgumentPosition.ARG1), dtype=float
        )


def lp_stationarity(kin: HeldKinematics, q: Any, goal: Any, atol: float = LIMIT_ATOL) -> float:
    """SPEC section 8's first-order check at configuration ``q`` for ground goal ``goal``.

    ``−min ∇f·d`` over ``J_h d = 0, |d|∞ ≤ 1`` and the sign constraints of the joints
    within ``atol`` of a limit, with ``f = ½|c(q) − g|²`` and ``∇f = J_cᵀ (c − g)``
    (nv,), on the tangent space at ``q`` [m²/rad]. Zero at a first-order stationary
    point, positive along a feasible descent direction.

    The LP is bounded and feasible (``d = 0``); HiGHS's own choice first (a simplex), its
    interior point method where that fails (:data:`LP_METHODS`).

    Raises
    ------
    SolverError
        Neither method solved the linear program.
    """
    q = np.asarray(q, dtype=float)
    g = check_finite_vector("goal", goal, 2)
    c, Jc, _, Jh = kin.evaluate(q)
    grad = Jc.T @ (c - g)
    if Jh.shape[0]:
        _, s, Vt = np.linalg.svd(Jh)
        rank = int(np.count_nonzero(s > RANK_RTOL * (s[0] if s.size else 0.0)))
        N = Vt[rank:].T
    else:
        N = np.eye(kin.nv)
    if N.shape[1] == 0:
        return 0.0
    at_lo, at_hi = kin.limit_masks(q, atol)
    rows = [N, -N, -N[at_lo], N[at_hi]]
    A = np.vstack(rows)
    b = np.concatenate([np.ones(2 * kin.nv), np.zeros(int(at_lo.sum()) + int(at_hi.sum()))])
    cost = N.T @ grad
    scale = float(np.abs(cost).max())
    if scale == 0.0:
        return 0.0
    failures = []
    for method in LP_METHODS:
        res = linprog(
            cost / scale,
            A_ub=A,
            b_ub=b,
            bounds=[(None, None)] * N.shape[1],
            method=method,
            options={"primal_feasibility_tolerance": LP_TOL, "dual_feasibility_tolerance": LP_TOL},
        )
        if res.status == 0:
            return max(0.0, -float(res.fun) * scale)
        failures.append(f"{method}: {res.message}")
    raise SolverError(f"lp_stationarity: HiGHS did not solve the LP ({'; '.join(failures)})")


@dataclass
class GroundReference:
    """The independent reference border points of ground goals.

    Attributes
    ----------
    goals : (k, 2) [m].
    points : (k, 2) reference CoM ground points ``p*(g)`` [m] (NaN where no start was feasible).
    distance : (k,) ``d*(g) = |p*(g) − g|`` [m].
    configurations : (k, nq) the configurations reached.
    held_error : (k,) their held-frame error [m, rad].
    spread : (k,) ``d*`` of the second-best distinct feasible start minus the best [m]
        (how much the starts disagree; NaN with one feasible start).
    starts : starts per goal; seconds : wall time of the whole reference [s].
    """

    goals: np.ndarray
    points: np.ndarray
    distance: np.ndarray
    configurations: np.ndarray
    held_error: np.ndarray
    spread: np.ndarray
    starts: int
    seconds: float

    def as_dict(self) -> dict:
        """Return the reference as a dict of plain values (arrays as lists, NaN kept)."""
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()
        }

    @classmethod
    def from_dict(cls, doc: dict) -> GroundReference:
        """Rebuild a reference from :meth:`as_dict` (``None`` read as NaN)."""

        def arr(key: str) -> np.ndarray:
            return np.array(doc[key], dtype=float)

        return cls(
            goals=arr("goals").reshape(-1, 2),
            points=arr("points").reshape(-1, 2),
            distance=arr("distance"),
            configurations=arr("configurations"),
            held_error=arr("held_error"),
            spread=arr("spread"),
            starts=int(doc["starts"]),
            seconds=float(doc["seconds"]),
        )


def _reference_one(
    kin: HeldKinematics, goal: np.ndarray, x0: np.ndarray, bounds: list
) -> tuple[np.ndarray, float, float, np.ndarray]:
    """SLSQP from ``x0``: (configuration, ``|c − g|``, held error, ``x``) of one start.

    The objective is ``½|c − g|²`` [m²], for a goal within :data:`REFERENCE_FAR` of the
    start CoM ``c₀``; beyond, with ``g − c₀ = D u`` (``|u| = 1``), the same minimiser's
    ``(½|c − g|² − ½D²) / D = |c − c₀|² / (2D) − (c − c₀)·u`` [m]: SLSQP's ``ftol`` is
    absolute, and ``½|c − g|²`` carries a rounding of ``ε D² / 2``, above it beyond
    :data:`REFERENCE_FAR` (at 1e6 m SLSQP stopped 0.8 m short of the border point).
    """
    memo: dict[bytes, tuple] = {}

    def at(x: np.ndarray) -> tuple:
        key = x.tobytes()
        if key not in memo:
            memo.clear()
            c, Jc, h, Jh = kin.evaluate(kin.configuration(x))
            T = kin.chain_x(x)
            memo[key] = (c, Jc @ T, h, Jh @ T)
        return memo[key]

    c0 = kin.com_xy(kin.q0)
    D = float(np.linalg.norm(goal - c0))
    if D <= REFERENCE_FAR:

        def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
            c, Jc, _, _ = at(x)
            r = c - goal
            return 0.5 * float(r @ r), Jc.T @ r

    else:
        u = (goal - c0) / D

        def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
            c, Jc, _, _ = at(x)
            w = c - c0
            return float(w @ w) / (2.0 * D) - float(w @ u), Jc.T @ (w / D - u)

    def cons(x: np.ndarray) -> np.ndarray:
        return at(x)[2]

    def cons_jac(x: np.ndarray) -> np.ndarray:
        return at(x)[3]

    res = minimize(
        fun,
        x0,
        jac=True,
        method="SLSQP",
        bounds=bounds,
        constraints=[{"type": "eq", "fun": cons, "jac": cons_jac}],
        options={"ftol": REFERENCE_FTOL, "maxiter": REFERENCE_MAXITER},
    )
    x = np.asarray(res.x, dtype=float)
    for i, (a, b) in enumerate(bounds):
        if a is not None:
            x[i] = min(max(x[i], a), b)
    q = kin.configuration(x)
    c = kin.com_xy(q)
    return q, float(np.linalg.norm(c - goal)), kin.held_drift(q), x


def ground_reference(
    scenario: Scenario, goals: Any, *, starts: int = 4, seed: int = 0
) -> GroundReference:
    """Solve for the reference border point of each ground goal, without qpcom's solvers.

    See the module docstring.

    Parameters
    ----------
    scenario : Scenario
        A standing scenario.
    goals : (k, 2) array-like
        Ground goals [m].
    starts : int
        SLSQP starts per goal: ``x = 0`` (the scenario's start), the reference's own
        solution of the previous goal (from the second goal on), and seeded ones
        (:data:`START_SPREAD`) up to ``starts``.
    seed : int
        Seed of the starts.
    """
    t0 = time.perf_counter()
    starts = check_int("starts", starts, minimum=1)
    G = check_ground_goals(goals)
    kin = HeldKinematics(scenario)
    bounds = kin.box_x()
    rng = np.random.default_rng(seed)
    lo = np.array([b[0] if b[0] is not None else 0.0 for b in bounds])
    hi = np.array([b[1] if b[1] is not None else 0.0 for b in bounds])
    k = len(G)
    pts = np.full((k, 2), math.nan)
    dist = np.full(k, math.nan)
    confs = np.tile(kin.q0, (k, 1))
    herr = np.full(k, math.nan)
    spread = np.full(k, math.nan)
    prev: np.ndarray | None = None
    for i, g in enumerate(G):
        found: list[tuple[float, np.ndarray, float, np.ndarray]] = []
        x0s = [np.zeros(kin.nv)] + ([prev] if prev is not None and starts > 1 else [])
        x0s += [START_SPREAD * rng.uniform(lo, hi) for _ in range(starts - len(x0s))]
        for x0 in x0s:
            q, d, e, x = _reference_one(kin, g, x0, bounds)
            if e <= REFERENCE_FEASIBLE_ATOL:
                found.append((d, q, e, x))
        if not found:
            continue
        found.sort(key=lambda t: t[0])
        d, q, e, prev = found[0]
        pts[i], dist[i], confs[i], herr[i] = kin.com_xy(q), d, q, e
        others = [f[0] - d for f in found[1:] if f[0] - d > 1e-9]
        spread[i] = min(others) if others else (0.0 if len(found) > 1 else math.nan)
    return GroundReference(
        goals=G.copy(),
        points=pts,
        distance=dist,
        configurations=confs,
        held_error=herr,
        spread=spread,
        starts=starts,
        seconds=time.perf_counter() - t0,
    )


@dataclass(frozen=True)
class GroundMeasures:
    """Every measure of one traced ground point (module docstring).

    Attributes
    ----------
    lp_stationarity : [m²/rad] (:func:`lp_stationarity`).
    held_drift : largest held-frame pose error [m, rad] (Pinocchio, recomputed).
    limit_violation : largest violation of the joint box by the chart coordinates [rad].
    d_star : reference ``d*(g)`` [m] (NaN without a reference).
    global_error : ``|c − g| − d*(g)`` [m].
    reference_gap : ``|c − p*(g)|`` [m].
    goal_inside : ``d*(g)`` is at most the success tolerance (a reachable goal).
    label : :func:`qpcom.region.metrics.point_label` on the global error and the LP
        stationarity (``tol``, :data:`LP_STATIONARY_TOL`).
    tol : the success tolerance on the global error [m].
    """

    lp_stationarity: float
    held_drift: float
    limit_violation: float
    d_star: float
    global_error: float
    reference_gap: float
    goal_inside: bool
    label: str
    tol: float

    @property
    def stationary(self) -> bool:
        """The LP stationarity is at most :data:`LP_STATIONARY_TOL`."""
        return self.lp_stationarity <= LP_STATIONARY_TOL

    @property
    def success(self) -> bool:
        """``label == "ok"``, the held frames within :data:`HELD_ATOL`, the limits kept."""
        return (
            self.label == "ok"
            and self.held_drift <= HELD_ATOL
            and self.limit_violation <= LIMIT_ATOL
        )

    def as_dict(self) -> dict:
        """Return the measures (and ``stationary``, ``success``) as a dict of plain values."""
        return {**self.__dict__, "stationary": self.stationary, "success": self.success}


def measure_ground(
    points: Sequence[GroundPoint],
    scenario: Scenario,
    reference: GroundReference | None = None,
    *,
    tol: float | None = None,
) -> list[GroundMeasures]:
    """Measure traced points; ``reference`` must hold the same goals in the same order.

    ``tol`` defaults to ``SUCCESS_RTOL × reach`` of the model [m].
    """
    model, _, _, _ = _standing(scenario)
    bad = (
        next((p for p in points if not isinstance(p, GroundPoint)), None)
        if not isinstance(points, (str, bytes))
        else points
    )
    if bad is not None:
        raise InvalidInputError(
            f"points: expected the GroundPoints of trace_ground, got {type(bad).__name__}"
        )
    kin = HeldKinematics(scenario)
    if tol is None:
        tol = SUCCESS_RTOL * float(model.reach)
    if reference is not None:
        if reference.goals.shape != (len(points), 2) or not np.allclose(
            reference.goals, [p.goal for p in points], rtol=0.0, atol=1e-12
        ):
            raise InvalidInputError(
                "reference: expected the goals of the points, in their order, "
                f"got {reference.goals.shape[0]} goals for {len(points)} points"
            )
    out = []
    for i, p in enumerate(points):
        q = np.asarray(p.configuration, dtype=float)
        lp = lp_stationarity(kin, q, p.goal)
        c = kin.com_xy(q)
        if reference is not None:
            d_star = float(reference.distance[i])
            gap = float(np.linalg.norm(c - reference.points[i]))
        else:
            d_star, gap = math.nan, math.nan
        gerr = float(np.linalg.norm(c - p.goal)) - d_star
        inside = bool(d_star <= tol)
        out.append(
            GroundMeasures(
                lp_stationarity=lp,
                held_drift=kin.held_drift(q),
                limit_violation=limit_violation(model, model.check_posture(q)),
                d_star=d_star,
                global_error=gerr,
                reference_gap=gap,
                goal_inside=inside,
                label=point_label(gerr, lp, inside, float(tol), LP_STATIONARY_TOL),
                tol=float(tol),
            )
        )
    return out


def outline_hausdorff(traced: Any, reference: Any) -> float:
    """Hausdorff distance [m] between two closed ground outlines (k, 2), as polylines."""
    a = np.asarray(traced, dtype=float).reshape(-1, 2)
    b = np.asarray(reference, dtype=float).reshape(-1, 2)
    a = a[np.all(np.isfinite(a), axis=1)]
    b = b[np.all(np.isfinite(b), axis=1)]
    if len(a) == 0 or len(b) == 0:
        return math.nan
    return hausdorff(np.vstack([a, a[:1]]), np.vstack([b, b[:1]]), polyline=True)


def polygon_area(points: Any) -> float:
    """Area [m²] of the polygon through ``points`` (k, 2) in order (shoelace formula)."""
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    x, y = P[:, 0], P[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def region_extent(points: Any, centre: Any) -> dict[str, float]:
    """Extent of a ground outline around ``centre`` [m]: forward (+x), back, left (+y), right."""
    P = np.asarray(points, dtype=float).reshape(-1, 2) - np.asarray(centre, dtype=float)
    return {
        "forward": float(P[:, 0].max()),
        "back": float(-P[:, 0].min()),
        "left": float(P[:, 1].max()),
        "right": float(-P[:, 1].min()),
    }


def convex_hull(points: Any) -> np.ndarray:
    """Vertices (h, 2) of the convex hull of ground points (k, 2), counter-clockwise."""
    P = np.asarray(points, dtype=float).reshape(-1, 2)
    return P[ConvexHull(P).vertices]
