"""Measures of a border point (SPEC section 5) and the one labelling scheme.

Local and global error, Hausdorff distance, joint-limit violation, the success tolerance
and the label of each point. Stationarity is :mod:`qpcom.optimality`'s.

Labelling (:func:`point_label`), in this order of precedence:

1. ``no-reference``: no reference region, so no ``d*(g)`` and no global error;
2. ``ok``: global error ``|p − g| − d*(g) <= tol`` (the point is as close to the goal as
   any reachable point, whatever the solver's stationarity);
3. ``fold``: stationary (``<= stationary_tol``), goal reachable (``d*(g) = 0``) but not
   reached: the solver stopped on a fold, a curve of singular postures inside the region;
4. ``local``: stationary, goal outside, global error above ``tol``: a local minimum on
   another arc of the border;
5. ``not-stationary``: neither within ``tol`` nor stationary.

The global error decides success because it is what SPEC section 5 measures a border
point by (the nearest reachable point); stationarity only says *why* a point that missed
failed (a fold or a local minimum are stationary, a stopped solve is not).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from qpcom.errors import InvalidInputError, SolverError
from qpcom.model import KinematicModel, PlanarTree
from qpcom.optimality import LIMIT_ATOL, stationarity
from qpcom.region.border import BorderPoint, moved_level
from qpcom.region.problem import RegionProblem, blas_single_thread
from qpcom.region.raster import ReferenceRegion, check_points
from qpcom.robot import RobotModel
from qpcom.scenarios import Scenario
from qpcom.tasks import PostureTask, Task
from qpcom.validation import as_float_array, check_finite_vector, check_positive, check_real

__all__ = [
    "SUCCESS_RTOL",
    "STATIONARY_TOL",
    "REACH_RTOL",
    "AXIS_RTOL",
    "LABELS",
    "local_error",
    "global_error",
    "hausdorff",
    "directed_hausdorff",
    "limit_violation",
    "mirror_symmetric",
    "reference_accuracy",
    "success_tolerance",
    "point_label",
    "PointMeasures",
    "measure_points",
    "measure_point",
    "stationarity",
    "planar_model",
]

_MAX_SAMPLES = 10_000_000
"""Most points :func:`directed_hausdorff` samples along segments (``spacing``)."""

SUCCESS_RTOL = 1e-6
"""A border point succeeds when its global error is at most ``SUCCESS_RTOL × reach``
(or the reference's own measured accuracy, if that is larger)."""
STATIONARY_TOL = 1e-9
"""Stationarity [length²/rad] under which a point counts as stationary."""
REACH_RTOL = 1e-4
"""A path goal is reached when ``|G − g| <= REACH_RTOL × reach``."""
AXIS_RTOL = 1e-9
"""A goal within ``AXIS_RTOL × reach`` of a symmetric region's mirror axis is on the axis."""
LABELS = ("ok", "fold", "local", "not-stationary", "no-reference")
"""Labels of :func:`point_label`, in order of precedence (see the module docstring)."""


def planar_model(scenario: Scenario, what: str) -> PlanarTree:
    """Return the scenario's planar model, or raise for a spatial one.

    Raises
    ------
    InvalidInputError
        Not a scenario (no ``model``), or its model is a :class:`~qpcom.robot.RobotModel`
        (its ground regions are measured by :mod:`qpcom.region.spatial`).
    """
    model = getattr(scenario, "model", None)
    if model is None or not all(hasattr(scenario, a) for a in ("tasks", "q0", "name")):
        raise InvalidInputError(
            f"scenario: {what} expected a Scenario (with model, tasks, q0, name), got "
            f"{type(scenario).__name__}"
        )
    if not isinstance(model, PlanarTree):
        raise InvalidInputError(
            f"scenario: {what} measures planar figures, got {scenario.name!r} with a "
            f"{type(model).__name__} (standing figures: qpcom.region.spatial, "
            "qpcom.harness.spatial.compare_spatial, or qpcom compare --scenario NAME)"
        )
    return model


def local_error(model: PlanarTree, tasks: Sequence[Task], q) -> tuple[float, np.ndarray]:
    """``|p − p_loc|`` [length] and ``p_loc`` (2,) [length].

    ``p = x(θ)`` is the moved task's point (the CoM task, else the last effector task) and
    ``p_loc`` comes from polishing ``θ`` with an independent tight bound-constrained
    optimiser (L-BFGS-B, or SLSQP holding the levels above the moved task at their
    targets; :meth:`qpcom.region.reference.RegionProblem.polish`).

    Parameters
    ----------
    model : PlanarTree
        The figure.
    tasks : sequence of Task
        The task stack with the goal.
    q : (n,) array_like
        Posture [rad].

    Returns
    -------
    tuple of float and (2,) ndarray

    Raises
    ------
    InvalidInputError
        ``model`` not a PlanarTree, ``tasks`` not a sequence of tasks the reference can
        hold, ``q`` not a finite (n,) posture.
    SolverError
        The optimiser could not keep the constraint levels satisfied.
    """
    prob = RegionProblem(model, tasks)  # (it checks the model and the stack)
    q = model.check_posture(q)
    p = prob.values(q[None])[0]
    with blas_single_thread():
        _, p_loc, _, ok = prob.polish(q, prob.goal)
    if not ok:
        raise SolverError(
            "local_error: the polishing optimiser left the constraint levels unsatisfied "
            f"at q={np.round(q, 6).tolist()}"
        )
    return float(np.linalg.norm(p - p_loc)), p_loc


def global_error(point, goal, d_star):
    """``|p − g| − d*(g)`` [length], a float for (2,) inputs or (k,) for (k, 2) inputs.

    Zero for a point that is as close to the goal as any reachable point; negative values
    down to the reference's own accuracy are rounding.

    Parameters
    ----------
    point, goal : (2,) or (k, 2) array_like, of one shape
        Finite points [length].
    d_star : float or (k,) array_like
        ``d*(g)`` [length], >= 0; NaN (no reference) gives NaN.

    Raises
    ------
    InvalidInputError
        Not numeric, of other shapes, non-finite points, or a negative or infinite ``d_star``.
    """
    p = _point_or_points("point", point)
    g = _point_or_points("goal", goal)
    if g.shape != p.shape:
        raise InvalidInputError(f"goal: expected the shape of point {p.shape}, got {g.shape}")
    d = as_float_array("d_star", d_star, "a distance or (k,) distances")
    if d.shape not in ((), p.shape[:-1]):
        raise InvalidInputError(f"d_star: expected shape {p.shape[:-1]} or (), got {d.shape}")
    if np.any(np.isinf(d) | (d < 0)):
        raise InvalidInputError(
            f"d_star: expected distances >= 0 (NaN: no reference), got {d_star!r}"
        )
    out = np.linalg.norm(p - g, axis=-1) - d
    return float(out) if np.ndim(out) == 0 else out


def _point_or_points(name: str, value) -> np.ndarray:
    """``value`` as finite (2,) or (k, 2) floats, or :class:`InvalidInputError` naming ``name``."""
    a = as_float_array(name, value, "a (2,) point or (k, 2) points")
    if a.ndim not in (1, 2) or a.shape[-1] != 2:
        raise InvalidInputError(f"{name}: expected shape (2,) or (k, 2), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name}: expected finite coordinates, got NaN or inf")
    return a


def _part(name: str, value) -> np.ndarray:
    """One point set or polyline: finite (m, 2) floats ((2,): one point; empty: (0, 2))."""
    P = as_float_array(name, value, "(m, 2) points")
    return np.zeros((0, 2)) if P.size == 0 else check_points(name, P)


def _as_sets(name: str, x, polyline: bool, spacing: float | None) -> tuple[np.ndarray, np.ndarray]:
    """Points (k, 2) of a set (sampled every ``spacing`` along segments) and its segments."""
    if isinstance(x, np.ndarray) and x.ndim <= 2:
        parts = [_part(name, x)]
    else:
        if isinstance(x, (str, bytes)) or not hasattr(x, "__iter__"):
            raise InvalidInputError(
                f"{name}: expected (m, 2) points or a list of (m, 2) polylines, got "
                f"{type(x).__name__} {x!r}"
            )
        parts = [_part(f"{name}[{i}]", p) for i, p in enumerate(x)]
    parts = [p for p in parts if len(p)]
    if not parts:
        return np.zeros((0, 2)), np.zeros((0, 2, 2))
    pts = np.concatenate(parts).astype(float)
    if not polyline:
        return pts, np.zeros((0, 2, 2))
    segs = np.concatenate(
        [np.stack((p[:-1], p[1:]), axis=1) for p in parts if len(p) > 1] or [np.zeros((0, 2, 2))]
    )
    if spacing is not None and len(segs):
        counts = np.ceil(np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1) / spacing)
        total = float(counts.sum())
        if not total <= _MAX_SAMPLES:  # also NaN or inf
            raise InvalidInputError(
                f"spacing: expected at most {_MAX_SAMPLES} samples along {name}'s segments, "
                f"got {total:.3g} for spacing {spacing!r}"
            )
        dense = [pts]
        for (a, b), m in zip(segs, counts.astype(int).tolist()):
            if m > 1:
                t = np.arange(1, m)[:, None] / m
                dense.append(a + t * (b - a))
        pts = np.concatenate(dense)
    return pts, segs


def _to_segments(p: np.ndarray, segs: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance of each point of ``p`` (k, 2) to the nearest segment of ``segs`` (s, 2, 2)."""
    out = np.empty(len(p))
    a, b = segs[:, 0], segs[:, 1]
    ab = b - a
    L2 = np.maximum((ab * ab).sum(axis=1), 1e-300)
    for i in range(0, len(p), chunk):
        q = p[i : i + chunk, None, :]
        t = np.clip(((q - a) * ab).sum(axis=2) / L2, 0.0, 1.0)
        d = np.linalg.norm(q - (a + t[..., None] * ab), axis=2)
        out[i : i + chunk] = d.min(axis=1)
    return out


def directed_hausdorff(a, b, *, polyline: bool = False, spacing: float | None = None) -> float:
    """``max_{x in a} min_{y in b} |x − y|`` [length]; NaN if a set is empty.

    Parameters
    ----------
    a, b : (m, 2) array_like or list of (m, 2) polylines
        The two sets.
    polyline : bool
        Treat ``b`` as the union of its segments (and ``a``'s segments as curves, sampled
        every ``spacing``), instead of as vertices only.
    spacing : float, optional
        Sampling step of ``a``'s segments when ``polyline`` [length] (default: vertices),
        > 0, at most :data:`_MAX_SAMPLES` samples in all.

    Raises
    ------
    InvalidInputError
        A set not of finite (m, 2) points (or not a list of such polylines), or a
        ``spacing`` not a finite number > 0 or too small for the set.
    """
    if spacing is not None:
        spacing = check_positive("spacing", spacing)
    pa, _ = _as_sets("a", a, polyline, spacing)
    pb, sb = _as_sets("b", b, polyline, None)
    if len(pa) == 0 or len(pb) == 0:
        return math.nan
    if polyline and len(sb):
        return float(_to_segments(pa, sb).max())
    return float(cKDTree(pb).query(pa)[0].max())


def hausdorff(a, b, *, polyline: bool = False, spacing: float | None = None) -> float:
    """Symmetric Hausdorff distance ``max(h(a, b), h(b, a))`` [length].

    Between two point sets or two sets of polylines (see :func:`directed_hausdorff`, which
    raises the same :class:`InvalidInputError`); NaN if one is empty.
    """
    return max(
        directed_hausdorff(a, b, polyline=polyline, spacing=spacing),
        directed_hausdorff(b, a, polyline=polyline, spacing=spacing),
    )


def limit_violation(model: PlanarTree | RobotModel, q) -> float:
    """Largest joint-limit violation ``max_i max(lower_i − θ_i, θ_i − upper_i, 0)`` [rad].

    ``q`` (n,): a planar posture, or the chart coordinates of a spatial model.

    Raises
    ------
    InvalidInputError
        ``model`` not a PlanarTree or RobotModel, ``q`` not a finite vector of its length.
    """
    if not isinstance(model, (PlanarTree, RobotModel)):
        raise InvalidInputError(
            f"model: expected a PlanarTree or a RobotModel, got {type(model).__name__}"
        )
    q = check_finite_vector("q", q, int(np.size(model.lower)))
    v = np.maximum(model.lower - q, q - model.upper)
    return float(max(0.0, np.max(v))) if v.size else 0.0


def mirror_symmetric(scenario: Scenario) -> bool:
    """Whether the region of ``scenario`` is symmetric about the base's x axis.

    True for CoM-only stacks whose base lies on ``y = 0``, whose limits, start posture,
    body centres of mass and joint offsets are all mirror images of themselves.
    """
    m = planar_model(scenario, "mirror_symmetric")
    if not all(t.kind == "com" for t in scenario.tasks):
        return False
    return bool(
        float(m.base[1]) == 0.0
        and np.array_equal(m.lower, -m.upper)
        and np.array_equal(scenario.q0, -scenario.q0)
        and not np.any(m.body_com[:, 1])
        and not np.any(m.offsets[:, 1])
    )


def reference_accuracy(reference: ReferenceRegion | None) -> float:
    """Return the reference's own accuracy [length] (0 without a reference or a measure).

    The largest disagreement of its two independent estimates of ``d*``.

    Raises
    ------
    InvalidInputError
        ``reference`` not a ReferenceRegion, or its accuracy not a number >= 0.
    """
    if reference is None:
        return 0.0
    if not isinstance(reference, ReferenceRegion):
        raise InvalidInputError(
            f"reference: expected a ReferenceRegion or None, got {type(reference).__name__}"
        )
    acc = reference.accuracy or {}
    value = acc.get("check_max_abs_difference", 0.0) if isinstance(acc, dict) else acc
    name = "reference.accuracy['check_max_abs_difference']"
    return 0.0 if value is None else _tolerance(name, value)


def success_tolerance(model: KinematicModel, reference: ReferenceRegion | None) -> float:
    """``max(SUCCESS_RTOL × reach, reference accuracy)`` [length].

    Raises
    ------
    InvalidInputError
        ``model`` not a PlanarTree or RobotModel; ``reference`` as for
        :func:`reference_accuracy`.
    """
    if not isinstance(model, (PlanarTree, RobotModel)):
        raise InvalidInputError(
            f"model: expected a PlanarTree or a RobotModel, got {type(model).__name__}"
        )
    return max(SUCCESS_RTOL * float(model.reach), reference_accuracy(reference))


def _tolerance(name: str, value) -> float:
    """Return a tolerance after checking it is a real number >= 0 (NaN is refused).

    ``inf`` passes: a reference whose own check left a goal unsolved records it, and every
    point then passes (as before this check).
    """
    v = check_real(name, value)
    if not v >= 0.0:
        raise InvalidInputError(f"{name}: expected a number >= 0, got {value!r}")
    return v


def point_label(
    global_err: float,
    stat: float,
    goal_inside: bool,
    tol: float,
    stationary_tol: float = STATIONARY_TOL,
) -> str:
    """Label a border point with one of :data:`LABELS` (module docstring).

    Parameters
    ----------
    global_err : float
        ``|p − g| − d*(g)`` [length]; NaN without a reference.
    stat : float
        Stationarity at the final posture [length²/rad].
    goal_inside : bool
        ``d*(g) = 0``.
    tol : float
        Success tolerance on the global error [length].
    stationary_tol : float
        Stationarity under which a point is stationary [length²/rad].

    Raises
    ------
    InvalidInputError
        ``global_err`` or ``stat`` not a real number, ``goal_inside`` not a bool, a
        tolerance not a number >= 0.
    """
    global_err = check_real("global_err", global_err)
    stat = check_real("stat", stat)
    if not isinstance(goal_inside, (bool, np.bool_)):
        raise InvalidInputError(f"goal_inside: expected a bool, got {goal_inside!r}")
    tol = _tolerance("tol", tol)
    stationary_tol = _tolerance("stationary_tol", stationary_tol)
    if not math.isfinite(global_err):
        return "no-reference"
    if global_err <= tol:
        return "ok"
    if stat <= stationary_tol:
        return "fold" if goal_inside else "local"
    return "not-stationary"


@dataclass(frozen=True)
class PointMeasures:
    """Every SPEC-5 measure of one border point, recomputed from its posture.

    Attributes
    ----------
    point : (2,) ndarray
        ``p = x(θ)``, the moved task's point [length].
    stationarity : float
        At the final posture [length²/rad].
    local_error : float
        ``|p − p_loc|`` [length] (NaN if not computed or the polish failed, then ``note``
        says why).
    p_loc : (2,) ndarray
        The polished point [length] (NaN when ``local_error`` is).
    d_star : float
        ``d*(g)`` [length] from the reference (NaN without one).
    nearest : (2,) ndarray
        The reference's nearest point of the goal [length].
    distance : float
        ``|p − g|`` [length].
    global_error : float
        ``|p − g| − d*(g)`` [length].
    goal_inside : bool
        ``d*(g) = 0``.
    ambiguous : bool
        The goal has two mirror nearest points (the reference says so, or the goal lies on
        a mirror-symmetric region's axis): keep out of accuracy tables.
    limits : (n,) ndarray of int
        Limit state: -1 at Min, +1 at Max, 0 free (within ``LIMIT_ATOL``).
    limit_violation : float
        [rad].
    level_errors : tuple of float
        Norm of every task level's error (first = highest priority) [task units].
    constraint_error : float
        Largest error of the non-posture levels above the moved task (0 without).
    label : str
        One of :data:`LABELS` (:func:`point_label`).
    tol, stationary_tol : float
        The tolerances used [length], [length²/rad].
    note : str
        Why a measure is missing.
    """

    point: np.ndarray
    stationarity: float
    local_error: float
    p_loc: np.ndarray
    d_star: float
    nearest: np.ndarray
    distance: float
    global_error: float
    goal_inside: bool
    ambiguous: bool
    limits: np.ndarray
    limit_violation: float
    level_errors: tuple[float, ...]
    constraint_error: float
    label: str
    tol: float
    stationary_tol: float
    note: str = ""

    @property
    def success(self) -> bool:
        """``label == "ok"`` with the limits and the constraint levels holding."""
        return (
            self.label == "ok" and self.limit_violation == 0.0 and self.constraint_error <= self.tol
        )

    def as_dict(self) -> dict:
        """Return the measures as a dict of plain values (arrays as lists)."""
        return {
            k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in self.__dict__.items()
        }


def measure_points(
    points: Sequence[BorderPoint],
    reference: ReferenceRegion | None,
    scenario: Scenario,
    *,
    tol: float | None = None,
    stationary_tol: float = STATIONARY_TOL,
    local: bool = True,
) -> list[PointMeasures]:
    """:func:`measure_point` for several points, with one reference query for all goals.

    Raises
    ------
    InvalidInputError
        ``points`` not a sequence of BorderPoint-like objects (``goal``, ``q``) with finite
        (2,) goals, ``reference`` not a ReferenceRegion or None, a tolerance not a number
        >= 0, or a scenario as for :func:`planar_model`.
    """
    model = planar_model(scenario, "measure_points")
    if reference is not None and not isinstance(reference, ReferenceRegion):
        raise InvalidInputError(
            f"reference: expected a ReferenceRegion or None, got {type(reference).__name__}"
        )
    if isinstance(points, (str, bytes)) or not hasattr(points, "__iter__"):
        raise InvalidInputError(
            f"points: expected a sequence of BorderPoint, got {type(points).__name__}"
        )
    points = list(points)
    for i, bp in enumerate(points):
        if not (hasattr(bp, "goal") and hasattr(bp, "q")):
            raise InvalidInputError(
                f"points[{i}]: expected a BorderPoint (with goal and q), got {type(bp).__name__}"
            )
    stationary_tol = _tolerance("stationary_tol", stationary_tol)
    tasks0 = list(scenario.tasks)
    level = moved_level(tasks0)
    if tol is None:
        tol = success_tolerance(model, reference)
    tol = _tolerance("tol", tol)
    goals = np.array(
        [check_finite_vector(f"points[{i}].goal", p.goal, 2) for i, p in enumerate(points)]
    ).reshape(-1, 2)
    k = len(goals)
    if reference is not None and k:
        res = reference.query(goals)
        d_stars, nearests, ambiguous = res.distance, res.nearest, res.ambiguous
    else:
        d_stars, nearests = np.full(k, math.nan), np.full((k, 2), math.nan)
        ambiguous = np.zeros(k, dtype=bool)
    axis = mirror_symmetric(scenario)
    out = []
    for i, bp in enumerate(points):
        goal = goals[i]
        tasks = list(tasks0)
        tasks[level] = tasks[level].retarget(goal)
        q = model.check_posture(bp.q, "point.q")
        fr = model.frames(q)
        p = np.asarray(tasks[level].value(model, fr), dtype=float)
        stat = float(stationarity(model, tasks, q))
        errs = tuple(float(np.linalg.norm(t.evaluate(model, fr)[0])) for t in tasks)
        cons = [e for t, e in zip(tasks[:level], errs) if not isinstance(t, PostureTask)]
        d_star = float(d_stars[i])
        dist = float(np.linalg.norm(p - goal))
        gerr = dist - d_star
        note = ""
        le, p_loc = math.nan, np.full(2, math.nan)
        if local:
            try:
                le, p_loc = local_error(model, tasks, q)
            except SolverError as e:
                note = str(e)
        on_axis = axis and abs(float(goal[1] - model.base[1])) <= AXIS_RTOL * model.reach
        label = point_label(gerr, stat, d_star == 0.0, tol, stationary_tol)
        bp.label = label
        out.append(
            PointMeasures(
                point=p,
                stationarity=stat,
                local_error=float(le),
                p_loc=p_loc,
                d_star=d_star,
                nearest=np.asarray(nearests[i], dtype=float),
                distance=dist,
                global_error=gerr,
                goal_inside=d_star == 0.0,
                ambiguous=bool(ambiguous[i]) or bool(on_axis),
                limits=model.limit_state(q, LIMIT_ATOL),
                limit_violation=limit_violation(model, q),
                level_errors=errs,
                constraint_error=max(cons) if cons else 0.0,
                label=label,
                tol=float(tol),
                stationary_tol=float(stationary_tol),
                note=note,
            )
        )
    return out


def measure_point(
    point: BorderPoint,
    reference: ReferenceRegion | None,
    scenario: Scenario,
    *,
    tol: float | None = None,
    stationary_tol: float = STATIONARY_TOL,
    local: bool = True,
) -> PointMeasures:
    """All SPEC-5 measures of a border point against a reference; sets ``point.label``.

    Everything is recomputed from the point's final posture ``q`` and goal (the solver's
    own flags are not trusted).

    Parameters
    ----------
    point : BorderPoint
        Its ``goal`` (2,) [length] and ``q`` (n,) [rad] are read.
    reference : ReferenceRegion or None
        Of the same scenario; ``None`` labels the point ``no-reference``.
    scenario : Scenario
        The scenario traced (its task stack, with the goal moved to ``point.goal``).
    tol : float, optional
        Success tolerance on the global error [length]; default
        :func:`success_tolerance`.
    stationary_tol : float
        Stationarity under which a point is stationary [length²/rad].
    local : bool
        Compute the local error (one scipy polish; ``False`` gives NaN).

    Returns
    -------
    PointMeasures
    """
    return measure_points(
        [point], reference, scenario, tol=tol, stationary_tol=stationary_tol, local=local
    )[0]
