"""Border tracing: where the solvers settle when the CoM goal is outside the region.

Protocols (SPEC section 5):

``radial``
    ``K`` goals on a circle well outside the region, each solved from the start posture:
    the outer outline. The angles are ``2π (k + ½ + phase) / K`` with a default phase
    that keeps every goal off the symmetry axes through the centre (a goal on the axis of
    a symmetric region has two mirror nearest points).
``continuation``
    The paper's interactive dragging: the goal moves in ``K`` steps around a closed path
    at distance ``offset`` outside the reference region (a level curve of the distance
    to the raster, counter-clockwise), and each solve starts from the previous final
    posture. Warm starts follow one branch of postures, which reveals inner borders,
    folds and separate lobes.
``concave``
    Goals in the concavities and holes of the region (outside pixels inside its convex
    hull, at least ``offset / 2`` away from it, spread by farthest-point sampling), half
    of them solved from the start posture and half warm-started in sequence from a
    doubly curved posture (first half of the joints at Max, second half at Min, the
    paper's Fig. 7a), which outlines the paper's Fig. 7b-c inner border. Points where a
    solver stops on a fold are labelled later by :func:`qpcom.region.metrics.measure_point`.

Every :class:`BorderPoint` records the solver's status honestly, and its point, errors,
stationarity and limit state are recomputed here from the returned posture.
"""

from __future__ import annotations

import math
import numbers
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from matplotlib.path import Path as MplPath
from scipy import ndimage
from scipy.spatial import ConvexHull

from qpcom.batch import solve_batch
from qpcom.driver import solve
from qpcom.errors import InvalidInputError, UnknownNameError
from qpcom.model import PlanarTree
from qpcom.optimality import LIMIT_ATOL, stationarity
from qpcom.region.contours import level_curves
from qpcom.region.raster import ReferenceRegion
from qpcom.region.reference import reference_region
from qpcom.result import SolveResult
from qpcom.scenarios import Scenario
from qpcom.settings import DriverSettings
from qpcom.tasks import CoMTask, EffectorTask, PostureTask, Task
from qpcom.validation import (
    as_float_array,
    check_coordinates,
    check_int,
    check_positive,
)

__all__ = [
    "PROTOCOLS",
    "BorderPoint",
    "Outline",
    "trace",
    "limit_state_label",
    "radial_goals",
    "continuation_goals",
    "concave_goals",
    "doubly_curved_posture",
    "moved_level",
    "seeded_starts",
    "sample_centre",
    "START_HOLD_RTOL",
    "START_TIE_RTOL",
    "HELD_STACK_STARTS",
]

PROTOCOLS = ("radial", "continuation", "concave")
DEFAULT_PHASE = 0.1234
"""Fraction of the angular step added to the radial angles (keeps goals off the axes)."""
START_HOLD_RTOL = 1e-10
"""A seeded start is kept when every held level's error is at most this × reach."""
HELD_STACK_STARTS = 2
"""Default starts per goal of :func:`trace` where a level is held above the moved task.

The protocol's start and the first seeded start (the joint box's centre on the held
manifold, :func:`seeded_starts`): on arm20-fixed-end's 80 far, near and concave goals
the global optimum goes from 80 % to 96 % (``comparisons/bench_starts.py``, docs/stacks.md).
"""
START_TIE_RTOL = 1e-8
"""A later start replaces the kept one only when its moved-task error is smaller by more
than this × reach. A converged solve resolves that error only to about ``tol / σ_min``
(``σ_min`` the smallest singular value of the moved task's Jacobian on the held
manifold), so smaller differences are the solves' tolerance, not another minimum."""


_LIMIT_TOKEN = re.compile(r"^(Min|Max)(\d+)$")


def _limit_vector(label: str) -> np.ndarray:
    """Read a label in the paper's names (``"Max1 Max2 Min5"``) back into a limit state."""
    toks = label.split()
    if not toks or toks == ["free"]:
        return np.zeros(0, dtype=int)
    state: dict[int, int] = {}
    for t in toks:
        m = _LIMIT_TOKEN.match(t)
        if m is None or int(m.group(2)) < 1:
            raise InvalidInputError(
                f"limits: expected tokens like 'Max3' or 'Min12', got {t!r} in {label!r}"
            )
        state[int(m.group(2)) - 1] = -1 if m.group(1) == "Min" else 1
    vec = np.zeros(max(state) + 1, dtype=int)
    for i, v in state.items():
        vec[i] = v
    return vec


def limit_state_label(
    limits: Sequence[float] | np.ndarray | str,
    names: Sequence[str] | None = None,
    *,
    compact: bool = False,
    free: str = "free",
) -> str:
    """Return the paper's name of a limit state, e.g. ``"Max1 Min2"`` (joints 1-based).

    Parameters
    ----------
    limits : (n,) int, or str
        -1 at the lower limit, +1 at the upper, 0 free; or a label in the paper's names
        (``"Max1 Max2 Min5"``, ``""`` or ``"free"`` for none), read back, e.g. to
        compact the labels of saved records.
    names : sequence of str, optional
        Joint names used instead of the 1-based index.
    compact : bool
        Write a run of three or more consecutive joints at the same limit as a range:
        ``[+1] * 18 + [0, 0]`` -> ``"Max1–18"``, ``[-1] * 9 + [0, 0, +1]`` ->
        ``"Min1–9 Max12"`` (en dash); runs of one or two joints keep the paper's names
        (``"Min1 Min2"``).
    free : str
        The label when no joint is at a limit (records use ``""``).

    Returns
    -------
    str

    Raises
    ------
    InvalidInputError
        A label string with a token other than ``Min<k>``/``Max<k>`` (k >= 1).
    """
    if isinstance(limits, str):
        lim = _limit_vector(limits)
    else:
        lim = np.sign(np.asarray(limits, dtype=float).reshape(-1)).astype(int)

    def tag(i: int) -> str:
        return names[i] if names is not None else str(i + 1)

    parts = []
    i = 0
    while i < len(lim):
        s = lim[i]
        j = i
        while j + 1 < len(lim) and lim[j + 1] == s:
            j += 1
        if s != 0:
            word = "Min" if s < 0 else "Max"
            if compact and j - i >= 2:
                parts.append(f"{word}{tag(i)}\u2013{tag(j)}")
            else:
                parts.extend(f"{word}{tag(k)}" for k in range(i, j + 1))
        i = j + 1
    return " ".join(parts) if parts else free


@dataclass
class BorderPoint:
    """One solve of a border trace.

    Attributes
    ----------
    goal : (2,) the goal of the moved task [length].
    q : (n,) final posture [rad].
    point : (2,) task point ``x(q)`` (the CoM), recomputed from ``q``.
    status : the solver's status (``"converged"``, ``"max_iters"``, ``"stalled"``,
        ``"failed"``).
    steps : steps taken; newton_steps : how many were second-order finish steps.
    seconds : wall time of the solve [s]; step_seconds : (steps,) per step.
    passes : (steps,) inner passes per step (CIC passes, QP solves).
    limits : (n,) -1 / 0 / +1 limit state of ``q``.
    stationarity : SPEC-5 stationarity at ``q`` [length²/rad], recomputed.
    errors : per task level, ``|x* - x(q)|`` recomputed.
    method, backend, protocol, start : what produced it; ``start`` is ``"q0"``,
        ``"warm"`` (previous posture) or ``"doubly-curved"``.
    index : position in the outline.
    label : filled by :func:`qpcom.region.metrics.measure_point` (e.g. ``"border"``, ``"fold"``).
    info : ``{"finish": ...}`` of the solve; with ``starts > 1`` also ``"start_won"``
        (0 for the protocol's start, ``j >= 1`` for the ``j``-th seeded start) and
        ``"starts_tried"`` (solves run for this goal).
    """

    goal: np.ndarray
    q: np.ndarray
    point: np.ndarray
    status: str
    steps: int
    seconds: float
    passes: np.ndarray
    limits: np.ndarray
    stationarity: float
    newton_steps: int
    method: str
    backend: str | None
    protocol: str = "radial"
    start: str = "q0"
    index: int = 0
    errors: list = field(default_factory=list)
    step_seconds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    label: str | None = None
    info: dict = field(default_factory=dict)

    @property
    def limit_label(self) -> str:
        """The paper's name of the limit state (:func:`limit_state_label`)."""
        return limit_state_label(self.limits)

    @property
    def distance_to_goal(self) -> float:
        """``|point - goal|`` [length]."""
        return float(np.linalg.norm(self.point - self.goal))


@dataclass
class Outline:
    """A traced outline: the border points of one method on one scenario.

    Attributes
    ----------
    scenario, method, backend, protocol, finish : what was traced.
    points : list of :class:`BorderPoint` in goal order.
    seconds : wall time of the whole trace [s] (solves only, goal placement excluded).
    settings : the solve options and protocol parameters.
    """

    scenario: str
    method: str
    backend: str | None
    protocol: str
    finish: str | None
    points: list[BorderPoint]
    seconds: float
    settings: dict = field(default_factory=dict)

    def points_xy(self) -> np.ndarray:
        """(k, 2) border points."""
        return np.array([p.point for p in self.points]).reshape(-1, 2)

    def goals(self) -> np.ndarray:
        """(k, 2) goals."""
        return np.array([p.goal for p in self.points]).reshape(-1, 2)

    def statuses(self) -> list[str]:
        """Return the solver status of each point."""
        return [p.status for p in self.points]

    def __len__(self) -> int:
        """Return the number of points."""
        return len(self.points)


# --------------------------------------------------------------------------- goals
def _check_phase(phase) -> float:
    """Return ``phase`` as a float, or raise :class:`InvalidInputError` naming it."""
    if isinstance(phase, bool) or not isinstance(phase, numbers.Real) or not math.isfinite(phase):
        raise InvalidInputError(
            f"phase: expected a finite number (a fraction of the angular step), got {phase!r}"
        )
    return float(phase)


def moved_level(tasks: Sequence[Task]) -> int:
    """Index of the moved task: the CoM task, else the last non-posture effector task.

    Raises
    ------
    InvalidInputError
        Neither is in ``tasks``.
    """
    for i, t in enumerate(tasks):
        if isinstance(t, CoMTask):
            return i
    for i in range(len(tasks) - 1, -1, -1):
        if isinstance(tasks[i], PostureTask):
            continue
        if isinstance(tasks[i], EffectorTask):
            return i
        break
    raise InvalidInputError(
        "scenario.tasks: border tracing needs a CoMTask, or a last EffectorTask, to move; "
        f"got {[type(t).__name__ for t in tasks]}"
    )


def sample_centre(scenario: Scenario, seed: int) -> tuple[np.ndarray, float]:
    """Return the centre (2,) and radius [length] of a seeded sample of reachable points.

    The moved task's point at 400 uniform postures inside the limits (``±π`` where a
    joint is unlimited) and at the two extreme postures ``lower`` and ``upper``; the
    centre is their mean, the radius the largest distance from it. No reference needed.
    """
    model = scenario.model
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    task = scenario.tasks[moved_level(scenario.tasks)]
    pts = [task.value(model, model.frames(q)) for q in rng.uniform(lo, hi, (400, model.n))]
    pts += [task.value(model, model.frames(s)) for s in (lo, hi)]  # the stretched extremes
    P = np.array(pts)
    c = P.mean(axis=0)
    return c, float(np.linalg.norm(P - c, axis=1).max())


def radial_goals(
    scenario: Scenario,
    k: int,
    *,
    radius: float | None = None,
    centre=None,
    phase: float = DEFAULT_PHASE,
    reference: ReferenceRegion | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Return ``k`` goals (k, 2) on a circle well outside the region (the radial protocol).

    The angles are ``2π (i + ½ + phase) / k``. Default centre: the reference's centroid
    if given, else the mean of a seeded sample of reachable points; default radius: the
    larger of twice the region's radius around the centre and its radius plus a quarter
    of the model's reach.

    Raises
    ------
    InvalidInputError
        ``k < 1`` or a radius that is not positive.
    """
    k = check_int("goals", k, minimum=1)
    phase = _check_phase(phase)
    if reference is not None:
        c = reference.centroid
        pts = reference.outline_points()
        rr = float(np.linalg.norm(pts - c, axis=1).max()) if len(pts) else 0.0
    else:
        c, rr = sample_centre(scenario, seed)
    if centre is not None:
        c = check_coordinates("centre", centre, 2)
    if radius is None:
        radius = max(2.0 * rr, rr + 0.25 * float(scenario.model.reach))
    radius = float(check_coordinates("radius", [check_positive("radius", radius)], 1)[0])
    a = 2 * np.pi * (np.arange(k) + 0.5 + phase) / k
    return c + radius * np.column_stack((np.cos(a), np.sin(a)))


def _outside_distance(reference: ReferenceRegion, pad: int):
    """Pad the raster; return it, each centre's distance to the nearest inside centre, corner."""
    R = np.pad(reference.raster, pad, constant_values=False)
    D = ndimage.distance_transform_edt(~R) * reference.pixel
    x0 = reference.extent[0] - pad * reference.pixel
    y0 = reference.extent[2] - pad * reference.pixel
    return R, D, x0, y0


def _resample_closed(curve: np.ndarray, k: int, start_angle: float, centre) -> np.ndarray:
    """``k`` points equally spaced by arc length on a closed curve, counter-clockwise."""
    P = curve
    if np.linalg.norm(P[0] - P[-1]) > 0:
        P = np.vstack((P, P[:1]))
    area = 0.5 * np.sum(P[:-1, 0] * P[1:, 1] - P[1:, 0] * P[:-1, 1])
    if area < 0:
        P = P[::-1]
    ang = np.arctan2(P[:, 1] - centre[1], P[:, 0] - centre[0])
    i0 = int(np.argmin(np.abs(np.angle(np.exp(1j * (ang - start_angle))))))
    P = np.vstack((P[i0:-1], P[:i0], P[i0 : i0 + 1]))
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    t = (np.arange(k) + 0.5) / k * s[-1]
    return np.column_stack((np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])))


def _default_offset(reference: ReferenceRegion) -> float:
    ext = reference.extent
    size = max(ext[1] - ext[0], ext[3] - ext[2])
    return max(0.03 * size, 3.0 * reference.pixel)


def continuation_goals(
    reference: ReferenceRegion, k: int, *, offset: float | None = None, phase: float = DEFAULT_PHASE
) -> np.ndarray:
    """Return ``k`` goals (k, 2) along the outer closed curve at distance ``offset`` outside the region.

    The curve is the outermost level curve of the distance to the inside pixel centres;
    the goals are equally spaced by arc length, counter-clockwise.

    Raises
    ------
    InvalidInputError
        ``k < 1``, a non-positive ``offset``, or no closed curve at that distance.
    """
    k = check_int("goals", k, minimum=1)
    phase = _check_phase(phase)
    offset = _default_offset(reference) if offset is None else check_positive("offset", offset)
    pad = int(math.ceil(offset / reference.pixel)) + 3
    _, D, x0, y0 = _outside_distance(reference, pad)
    curves = level_curves(D, offset, x0, y0, reference.pixel)
    if not curves:
        raise InvalidInputError(f"offset: no closed curve at distance {offset} outside the region")
    curve = max(curves, key=lambda c: float(np.ptp(c, axis=0).prod()))
    c = reference.centroid
    return _resample_closed(curve, k, 2 * np.pi * (0.5 + phase) / k, c)


def concave_goals(
    reference: ReferenceRegion, k: int, *, offset: float | None = None, seed: int = 0
) -> np.ndarray:
    """Return up to ``k`` goals (m, 2) in the concavities and holes of the region.

    Outside pixel centres inside the convex hull of the region, at least ``offset / 2``
    from it, spread by farthest-point sampling, in angular order around the centroid.

    Raises
    ------
    InvalidInputError
        ``k < 1`` or a non-positive ``offset``.
    """
    k = check_int("goals", k, minimum=1)
    offset = _default_offset(reference) if offset is None else check_positive("offset", offset)
    R, D, x0, y0 = _outside_distance(reference, 1)
    ny, nx = R.shape
    xs = x0 + (np.arange(nx) + 0.5) * reference.pixel
    ys = y0 + (np.arange(ny) + 0.5) * reference.pixel
    iy, ix = np.nonzero(R)
    inside_pts = np.column_stack((xs[ix], ys[iy]))
    if len(inside_pts) < 3:
        return np.zeros((0, 2))
    hull = MplPath(inside_pts[ConvexHull(inside_pts).vertices])
    oy, ox = np.nonzero(~R & (D >= 0.5 * offset))
    cand = np.column_stack((xs[ox], ys[oy]))
    cand = cand[hull.contains_points(cand)]
    if len(cand) == 0:
        return cand
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(len(cand)))]
    dmin = np.linalg.norm(cand - cand[chosen[0]], axis=1)
    while len(chosen) < min(k, len(cand)):
        j = int(np.argmax(dmin))
        if dmin[j] <= 0:
            break
        chosen.append(j)
        dmin = np.minimum(dmin, np.linalg.norm(cand - cand[j], axis=1))
    goals = cand[chosen]
    c = reference.centroid
    order = np.argsort(np.arctan2(goals[:, 1] - c[1], goals[:, 0] - c[0]))
    return goals[order]


def doubly_curved_posture(model) -> np.ndarray:
    """Return the posture with the first half of the joints at Max, the second half at Min.

    The paper's Fig. 7a; unlimited joints at ``±π/4``.
    """
    n = model.n
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi / 4)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi / 4)
    h = (n + 1) // 2
    return np.r_[hi[:h], lo[h:]]


# --------------------------------------------------------------------------- tracing
def _border_point(
    scenario: Scenario,
    tasks: Sequence[Task],
    level: int,
    res: SolveResult,
    goal: np.ndarray,
    method: str,
    backend: str | None,
    protocol: str,
    start: str,
    idx: int,
) -> BorderPoint:
    """Record one solve, its point, errors, limits and stationarity recomputed."""
    model = scenario.model
    q = np.asarray(res.q, float)
    fr = model.frames(q)
    point = np.asarray(tasks[level].value(model, fr), float)
    errs = [
        float(np.linalg.norm(t.evaluate(model, fr)[0]))
        for t in tasks
        if not isinstance(t, PostureTask)
    ]
    return BorderPoint(
        goal=np.asarray(goal, float).copy(),
        q=q.copy(),
        point=point,
        status=res.status.value,
        steps=int(res.iterations),
        seconds=float(res.seconds),
        passes=np.asarray(res.passes, dtype=int),
        limits=model.limit_state(q, LIMIT_ATOL),
        stationarity=float(stationarity(model, tasks, q)),
        newton_steps=int(res.newton_steps),
        method=method,
        backend=backend,
        protocol=protocol,
        start=start,
        index=idx,
        errors=errs,
        step_seconds=np.asarray(res.step_seconds, float),
        info={"finish": res.finish},
    )


# --------------------------------------------------------------------------- multi-start
def seeded_starts(
    scenario: Scenario,
    count: int,
    *,
    seed: int = 0,
    method: str = "cic-active",
    backend: str | None = None,
    **solve_options,
) -> list[np.ndarray]:
    """Return up to ``count`` seeded postures (n,) on the held manifold, inside the limits.

    The first is the centre of the joint box, ``(lower + upper) / 2`` (0 where a joint is
    unlimited): the posture farthest from every limit, independent of the start and of
    the goals. The others are uniform random postures inside the limits (``±π`` where a
    joint is unlimited). When the scenario holds levels above its moved task, each is
    then projected on the manifold where they hold: :func:`qpcom.driver.solve` with those
    levels as the stack and ``finish="newton"``. A projection is kept when every held
    level's error ``|x* - x(q)|`` is at most :data:`START_HOLD_RTOL` ``× reach``; the
    others are dropped, so fewer than ``count`` postures may come back. Deterministic in
    ``seed``.

    Raises
    ------
    InvalidInputError
        ``count < 0`` or a negative ``seed``.
    """
    count = check_int("count", count, minimum=0)
    seed = check_int("seed", seed, minimum=0)
    model = scenario.model
    tasks = list(scenario.tasks)
    held = [t for t in tasks[: moved_level(tasks)] if not isinstance(t, PostureTask)]
    rng = np.random.default_rng([seed, 0x57A125])
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    bound = START_HOLD_RTOL * float(model.reach)
    centre = np.where(np.isfinite(model.lower) & np.isfinite(model.upper), 0.5 * (lo + hi), 0.0)
    draws = [centre] if count else []
    draws += list(rng.uniform(lo, hi, (max(count - 1, 0), model.n)))
    out = []
    for q in draws:
        if held:
            res = solve(
                model, held, q, method=method, finish="newton", backend=backend, **solve_options
            )
            q = np.asarray(res.q, float)
            fr = model.frames(q)
            if any(float(np.linalg.norm(t.error(model, fr))) > bound for t in held):
                continue
        out.append(np.asarray(q, float).copy())
    return out


def _best_of(
    candidates: list[tuple[SolveResult, BorderPoint]], level_error: int, tol: float, reach: float
) -> int:
    """Index of the kept start: stationary (≤ ``tol``), least moved-task error, first on ties.

    A later start replaces the kept one only when its moved-task error is smaller by more
    than :data:`START_TIE_RTOL` ``× reach``; with no stationary candidate the protocol's
    start (0) is kept.
    """
    best = -1
    best_err = math.inf
    for j, (_, bp) in enumerate(candidates):
        if not bp.stationarity <= tol:
            continue
        err = bp.errors[level_error]
        if best < 0 or err < best_err - START_TIE_RTOL * reach:
            best, best_err = j, err
    return max(best, 0)


def _trace_batched(
    scenario: Scenario,
    plan: list[tuple[np.ndarray, str]],
    tasks0: list[Task],
    level: int,
    method: str,
    backend: str | None,
    finish: str | None,
    protocol: str,
    options: dict,
    progress: Callable[[int, int], None] | None,
) -> list[BorderPoint]:
    """Solve the goals of ``plan`` together with :func:`qpcom.batch.solve_batch`."""
    if any(start != "q0" for _, start in plan):
        raise InvalidInputError(
            f"batched: expected goals solved from the start posture (radial), got protocol "
            f"{protocol!r} with warm starts"
        )
    if len(tasks0) != 1 or not isinstance(tasks0[0], CoMTask) or backend is not None:
        raise InvalidInputError(
            "batched: expected a single CoM task and a CIC method, got tasks "
            f"{[t.kind for t in tasks0]} with backend {backend!r}"
        )
    model = scenario.model
    if not isinstance(model, PlanarTree):
        raise InvalidInputError(
            f"batched: expected a planar model (PlanarTree), got {type(model).__name__}"
        )
    G = np.array([g for g, _ in plan], float).reshape(-1, 2)
    out = solve_batch(model, G, scenario.q0, method, finish=finish, **options)
    points = []
    for i in range(len(G)):
        res = out.result(i, scenario.model.names)
        tasks = [tasks0[0].retarget(G[i])]
        points.append(
            _border_point(scenario, tasks, level, res, G[i], method, None, protocol, "q0", i)
        )
    if progress is not None:
        progress(len(G), len(G))
    return points


def _plan(
    scenario: Scenario,
    protocol: str,
    k: int,
    *,
    radius: float | None,
    seed: int,
    reference: ReferenceRegion | None,
    offset: float | None,
    phase: float,
    goal_points,
) -> list[tuple[np.ndarray, str]]:
    """Place the goals of a trace, each with its start (``"q0"``, ``"warm"``, ``"doubly-curved"``)."""
    if goal_points is not None:
        G = as_float_array("goal_points", goal_points, "(K, 2) goals")
        if G.ndim != 2 or G.shape[1] != 2 or not np.all(np.isfinite(G)):
            raise InvalidInputError(f"goal_points: expected finite (K, 2), got shape {G.shape}")
        check_coordinates("goal_points", G.ravel())
        start = "warm" if protocol == "continuation" else "q0"
        return [(g, start) for g in G]
    if protocol == "radial":
        G = radial_goals(scenario, k, radius=radius, phase=phase, reference=reference, seed=seed)
        return [(g, "q0") for g in G]
    if reference is None:
        reference = reference_region(scenario)
    if protocol == "continuation":
        G = continuation_goals(reference, k, offset=offset, phase=phase)
        return [(g, "warm") for g in G]
    G = concave_goals(reference, max(1, k // 2), offset=offset, seed=seed)
    if len(G) == 0:  # convex region: the inner part uses the continuation path
        G = continuation_goals(reference, max(1, k // 2), offset=offset, phase=phase)
    return [(g, "q0") for g in G] + [(g, "doubly-curved") for g in G]


def trace(
    scenario: Scenario,
    *,
    method: str = "cic-active",
    protocol: str = "radial",
    goals: int = 32,
    radius: float | None = None,
    finish: str | None = "newton",
    backend: str | None = None,
    seed: int = 0,
    reference: ReferenceRegion | None = None,
    offset: float | None = None,
    phase: float = DEFAULT_PHASE,
    goal_points=None,
    progress: Callable[[int, int], None] | None = None,
    batched: bool = False,
    starts: int | None = None,
    **solve_options,
) -> Outline:
    """Trace a border of ``scenario`` with one method.

    Parameters
    ----------
    scenario : :class:`qpcom.scenarios.Scenario`
        Its CoM task (or last effector task) is moved, the other levels keep their
        targets.
    method, finish, backend, **solve_options
        Passed to :func:`qpcom.driver.solve` (after the scenario's ``solve_options``).
    protocol : str
        ``"radial"``, ``"continuation"`` or ``"concave"`` (module docstring).
    goals : int
        ``K``, the number of goals (``concave``: at most ``K``).
    radius : float, optional
        Radial circle radius [length]; default well outside (see :func:`radial_goals`).
    seed : int
        Seeds the goal placement where it is random, and the seeded starts.
    reference : ReferenceRegion, optional
        Required by ``continuation`` and ``concave`` (built with default settings when
        None), used by ``radial`` for the centre if given.
    offset : float, optional
        Distance outside the region of the continuation path / least depth of the
        concave goals [length]; default 3 % of the raster's size (at least 3 pixels).
    phase : float
        Radial/continuation angle offset as a fraction of the angular step.
    goal_points : (K, 2) array, optional
        Explicit goals instead of the protocol's placement.
    progress : callable, optional
        ``callback(done, total)``.
    batched : bool
        Solve all goals together with :func:`qpcom.batch.solve_batch` (vectorised, the
        same points to rounding): goals solved from the start posture (``radial``, or
        ``goal_points`` outside ``continuation``), a single CoM task, a CIC method.
    starts : int, optional
        ``K >= 1``, the starts per goal; default :data:`HELD_STACK_STARTS` where a level
        is held above the moved task (a stack has many local minima on the held
        manifold), else 1. With ``K > 1`` each goal is also solved from the
        ``K - 1`` postures of :func:`seeded_starts` (the same for every goal), and the
        point kept is the stationary one (stationarity ≤ the solve's ``tol``) with the
        least moved-task error, the earlier start on ties (within
        :data:`START_TIE_RTOL` ``× reach``);
        the protocol's start when none is stationary. Not with ``batched``.

    Returns
    -------
    Outline

    Raises
    ------
    UnknownNameError
        An unknown protocol.
    InvalidInputError
        Bad ``goals``, ``seed``, ``starts``, ``goal_points``, ``radius``, ``offset``, a
        batched trace of something other than the start-posture goals of a single CoM
        task, or ``starts > 1`` with ``batched``.
    """
    model = getattr(scenario, "model", None)
    if not isinstance(model, PlanarTree):
        if model is None:  # not a scenario at all (a model, a task list, ...)
            hint = (
                "a Scenario (qpcom.scenario(name), or qpcom.scenarios.custom_scenario for "
                "your own figure)"
            )
            got = type(scenario).__name__
        else:
            hint = (
                "a planar figure's scenario (a standing figure's ground border: "
                "qpcom.region.spatial.trace_ground)"
            )
            got = f"a scenario of a {type(model).__name__}"
        raise InvalidInputError(f"scenario: expected {hint}, got {got}")
    if protocol not in PROTOCOLS:
        raise UnknownNameError("protocol", protocol, PROTOCOLS)
    k = check_int("goals", goals, minimum=1)
    seed = check_int("seed", seed, minimum=0)
    phase = _check_phase(phase)
    tasks0 = list(scenario.tasks)
    level = moved_level(tasks0)
    if starts is None:
        held = any(not isinstance(t, PostureTask) for t in tasks0[:level])
        starts = HELD_STACK_STARTS if held and not batched else 1
    starts = check_int("starts", starts, minimum=1)
    if batched and starts > 1:
        raise InvalidInputError(f"starts: expected 1 with batched=True, got {starts}")
    model = scenario.model
    plan = _plan(
        scenario,
        protocol,
        k,
        radius=radius,
        seed=seed,
        reference=reference,
        offset=offset,
        phase=phase,
        goal_points=goal_points,
    )
    q_dc = model.clip(doubly_curved_posture(model))
    options = dict(scenario.solve_options)
    options.update(solve_options)
    t0 = time.perf_counter()
    extra = (
        seeded_starts(scenario, starts - 1, seed=seed, method=method, backend=backend, **options)
        if starts > 1
        else []
    )
    tol = float(options.get("tol", DriverSettings().tol))
    level_error = sum(1 for t in tasks0[:level] if not isinstance(t, PostureTask))
    if batched:
        points = _trace_batched(
            scenario, plan, tasks0, level, method, backend, finish, protocol, options, progress
        )
    else:
        points = []
        previous = {
            "q0": scenario.q0,
            "warm": np.asarray(scenario.q0, float),
            "doubly-curved": q_dc,
        }
        for i, (g, start) in enumerate(plan):
            tasks = list(tasks0)
            tasks[level] = tasks[level].retarget(g)
            candidates = []
            for q_start in [previous[start], *extra]:
                res = solve(
                    model, tasks, q_start, method=method, finish=finish, backend=backend, **options
                )
                bp = _border_point(
                    scenario, tasks, level, res, g, method, backend, protocol, start, i
                )
                candidates.append((res, bp))
            won = _best_of(candidates, level_error, tol, float(model.reach))
            bp = candidates[won][1]
            if starts > 1:
                bp.info.update(start_won=won, starts_tried=len(candidates))
            points.append(bp)
            if start != "q0":  # warm starts continue from the last posture of their kind
                previous[start] = bp.q
            if progress is not None:
                progress(i + 1, len(plan))
    seconds = time.perf_counter() - t0
    return Outline(
        scenario=scenario.name,
        method=method,
        backend=backend,
        protocol=protocol,
        finish=finish,
        points=points,
        seconds=seconds,
        settings={
            "goals": k,
            "radius": radius,
            "seed": seed,
            "starts": starts,
            "starts_kept": 1 + len(extra),
            "offset": offset,
            "phase": phase,
            "solve_options": options,
            "doubly_curved": q_dc.tolist() if protocol == "concave" else None,
        },
    )
