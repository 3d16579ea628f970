"""Measures of a border point (SPEC section 5): local and global error, Hausdorff distance,
limit violation, and the label of each point. Stationarity is :mod:`qpcom.optimality`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpcom.model import PlanarTree
from qpcom.optimality import stationarity

__all__ = [
    "SUCCESS_RTOL",
    "STATIONARY_TOL",
    "LABELS",
    "local_error",
    "global_error",
    "hausdorff",
    "directed_hausdorff",
    "limit_violation",
    "PointMeasures",
    "measure_point",
]

# --------------------------------------------------------------------------- border measures
SUCCESS_RTOL = 1e-6
"""A border point succeeds when its global error is at most ``SUCCESS_RTOL × reach``
(or the reference's own measured accuracy, if that is larger)."""
STATIONARY_TOL = 1e-9
"""Stationarity [length²/rad] under which a point counts as stationary (the issues' goal)."""
LABELS = ("border", "reached", "fold", "local", "not-stationary")
"""Labels of :func:`measure_point`:

- ``border``: stationary, goal outside (``d* > 0``), global error within tolerance;
- ``reached``: goal inside (``d* = 0``) and reached within tolerance;
- ``fold``: stationary, goal reachable (``d* = 0``) but not reached: the solver stopped on
  a fold (a curve of singular postures inside the region), not a failure of the method;
- ``local``: stationary, goal outside, global error above tolerance: a local minimum on
  another arc of the border;
- ``not-stationary``: stationarity above ``STATIONARY_TOL``.
"""


def local_error(model: PlanarTree, tasks, q) -> tuple[float, np.ndarray]:
    """``|p - p_loc|`` and ``p_loc`` (2,): ``p = x(θ)`` of the moved task (the CoM task,
    else the last effector task), ``p_loc`` from polishing ``θ`` with an independent
    tight bound-constrained optimiser (scipy L-BFGS-B, or SLSQP holding the levels above
    the moved task at their targets; see :mod:`qpcom.region.reference`).

    Parameters
    ----------
    model : the figure; tasks : the task stack with the goal; q : (n,) posture [rad].

    Returns
    -------
    (float [length], (2,) point [length])

    Raises
    ------
    SolverError
        The optimiser could not keep the constraint levels satisfied.
    """
    from qpcom.errors import SolverError
    from qpcom.region.reference import RegionProblem, blas_single_thread

    prob = RegionProblem(model, tasks)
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
    """``|p - g| - d*(g)`` [length] (scalar or (k,) for (k, 2) inputs).

    Zero for a point that is as close to the goal as any reachable point; negative values
    down to the reference's own accuracy are rounding.
    """
    p = np.asarray(point, dtype=float)
    g = np.asarray(goal, dtype=float)
    out = np.linalg.norm(p - g, axis=-1) - np.asarray(d_star, dtype=float)
    return float(out) if np.ndim(out) == 0 else out


def _as_sets(x, polyline: bool, spacing: float | None):
    if isinstance(x, np.ndarray) and x.ndim == 2:
        parts = [x]
    else:
        parts = [np.asarray(p, dtype=float).reshape(-1, 2) for p in x]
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
        dense = [pts]
        for a, b in segs:
            m = int(np.ceil(np.linalg.norm(b - a) / spacing))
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
    """``max_{x in a} min_{y in b} |x - y|`` [length].

    Parameters
    ----------
    a, b : (m, 2) point sets, or lists of (m, 2) polylines.
    polyline : treat ``b`` as the union of its segments (and ``a``'s segments as curves,
        sampled every ``spacing``), instead of as vertices only.
    spacing : sampling step of ``a``'s segments when ``polyline`` (default: vertices only).
    """
    pa, _ = _as_sets(a, polyline, spacing)
    pb, sb = _as_sets(b, polyline, None)
    if len(pa) == 0 or len(pb) == 0:
        return float("nan")
    if polyline and len(sb):
        return float(_to_segments(pa, sb).max())
    from scipy.spatial import cKDTree

    return float(cKDTree(pb).query(pa)[0].max())


def hausdorff(a, b, *, polyline: bool = False, spacing: float | None = None) -> float:
    """Symmetric Hausdorff distance ``max(h(a, b), h(b, a))`` [length] between two point
    sets or two sets of polylines (see :func:`directed_hausdorff`). NaN if one is empty."""
    return max(
        directed_hausdorff(a, b, polyline=polyline, spacing=spacing),
        directed_hausdorff(b, a, polyline=polyline, spacing=spacing),
    )


def limit_violation(model: PlanarTree, q) -> float:
    """Largest joint-limit violation ``max_i max(lower_i - θ_i, θ_i - upper_i, 0)`` [rad]."""
    q = np.asarray(q, dtype=float)
    v = np.maximum(model.lower - q, q - model.upper)
    return float(max(0.0, np.max(v))) if v.size else 0.0


@dataclass
class PointMeasures:
    """Every SPEC-5 measure of one border point.

    Attributes
    ----------
    stationarity : [length²/rad] at the final posture (recomputed).
    local_error : ``|p - p_loc|`` [length]; p_loc : (2,) the polished point (NaN if the
        polish failed, then ``note`` says why).
    d_star : ``d*(g)`` [length] from the reference; nearest : (2,) reference nearest point.
    distance : ``|p - g|`` [length]; global_error : ``|p - g| - d*(g)`` [length].
    ambiguous : the goal has two mirror nearest points (keep out of accuracy tables).
    limit_violation : [rad]; constraint_error : largest error of the levels above the
        moved task [task units] (0 without such levels).
    label : one of :data:`LABELS`; success : ``label`` is ``border`` or ``reached`` and the
        limits and constraints hold; tol : the success tolerance used [length].
    """

    stationarity: float
    local_error: float
    p_loc: np.ndarray
    d_star: float
    nearest: np.ndarray
    distance: float
    global_error: float
    ambiguous: bool
    limit_violation: float
    constraint_error: float
    label: str
    success: bool
    tol: float
    stationary_tol: float
    note: str = ""

    def as_dict(self) -> dict:
        out = {}
        for k, v in self.__dict__.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


def measure_point(
    point,
    reference,
    scenario,
    *,
    tol: float | None = None,
    stationary_tol: float = STATIONARY_TOL,
    local: bool = True,
) -> PointMeasures:
    """All SPEC-5 measures of a :class:`qpcom.region.border.BorderPoint` against a reference.

    Everything is recomputed from the point's final posture ``q`` and goal (the solver's
    own flags are not trusted); sets ``point.label``.

    Parameters
    ----------
    point : a BorderPoint (``goal``, ``q``).
    reference : :class:`qpcom.region.reference.ReferenceRegion` of the same scenario.
    scenario : the scenario traced (its task stack, with the goal moved to ``point.goal``).
    tol : success tolerance on the global error [length]; default
        ``max(SUCCESS_RTOL × reach, reference accuracy)``.
    stationary_tol : stationarity under which a point is stationary [length²/rad].
    local : compute the local error (one scipy polish; ``False`` gives NaN).
    """
    from qpcom.errors import SolverError
    from qpcom.region.border import moved_level
    from qpcom.tasks import PostureTask

    model = scenario.model
    tasks = list(scenario.tasks)
    level = moved_level(tasks)
    goal = np.asarray(point.goal, dtype=float)
    tasks[level] = tasks[level].retarget(goal)
    q = model.check_posture(point.q, "point.q")
    fr = model.frames(q)
    p = np.asarray(tasks[level].value(model, fr), dtype=float)
    stat = stationarity(model, tasks, q)
    cons = [
        float(np.linalg.norm(t.evaluate(model, fr)[0]))
        for t in tasks[:level]
        if not isinstance(t, PostureTask)
    ]
    cerr = max(cons) if cons else 0.0
    acc = getattr(reference, "accuracy", {}) or {}
    ref_acc = float(acc.get("check_max_abs_difference", 0.0) or 0.0)
    if tol is None:
        tol = max(SUCCESS_RTOL * float(model.reach), ref_acc)
    res = reference.query(goal[None])
    d_star = float(res.distance[0])
    nearest = res.nearest[0]
    dist = float(np.linalg.norm(p - goal))
    gerr = dist - d_star
    note = ""
    le, p_loc = float("nan"), np.full(2, np.nan)
    if local:
        try:
            le, p_loc = local_error(model, tasks, q)
        except SolverError as e:
            note = str(e)
    lv = limit_violation(model, q)
    if stat > stationary_tol:
        label = "not-stationary"
    elif d_star == 0.0:
        label = "reached" if dist <= tol else "fold"
    else:
        label = "border" if gerr <= tol else "local"
    success = label in ("border", "reached") and lv == 0.0 and cerr <= tol
    try:
        point.label = label
    except AttributeError:  # a frozen or foreign record
        pass
    return PointMeasures(
        stationarity=stat,
        local_error=le,
        p_loc=p_loc,
        d_star=d_star,
        nearest=nearest,
        distance=dist,
        global_error=gerr,
        ambiguous=bool(res.ambiguous[0]),
        limit_violation=lv,
        constraint_error=cerr,
        label=label,
        success=bool(success),
        tol=float(tol),
        stationary_tol=float(stationary_tol),
        note=note,
    )
