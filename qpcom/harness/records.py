"""Typed records of a comparison and the :class:`Comparison` that holds them.

A :class:`PointRecord` is built only from :func:`qpcom.region.metrics.measure_point`'s
:class:`~qpcom.region.metrics.PointMeasures` and the solver facts of the
:class:`~qpcom.region.border.BorderPoint` (status, steps, timings, passes). Every record
saves as a dict of JSON values (:meth:`as_dict`) and loads back (:meth:`from_dict`); the
tables, the figures and ``compare.json`` read these records and nothing else.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.region.border import BorderPoint, limit_state_label
from qpcom.region.metrics import LABELS, PointMeasures, directed_hausdorff, hausdorff
from qpcom.region.raster import ReferenceRegion
from qpcom.region.reference import load_cached
from qpcom.scenarios import PLANAR_SCENARIOS, STANDING_SCENARIOS, Scenario, scenario

__all__ = [
    "PointRecord",
    "OutlineSummary",
    "EffectorRecord",
    "PathRecord",
    "Comparison",
    "load_comparison",
    "run_name",
    "passes_hist",
    "median",
    "worst",
]

_R = TypeVar("_R", bound="_Record")


def run_name(method: str, backend: str | None) -> str:
    """``"qp/osqp"`` for a QP run, the method's name otherwise."""
    return f"{method}/{backend}" if backend else method


def median(xs: Iterable[float | None]) -> float:
    """Median of the finite values (NaN if none)."""
    v = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else math.nan


def worst(xs: Iterable[float | None]) -> float:
    """Largest finite value (NaN if none)."""
    v = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.max(v)) if v else math.nan


def passes_hist(passes: np.ndarray) -> dict[str, int]:
    """Count the steps with 1, 2, 3 and 4 or more inner passes."""
    p = np.asarray(passes, dtype=int)
    return {
        "1": int((p == 1).sum()),
        "2": int((p == 2).sum()),
        "3": int((p == 3).sum()),
        "4+": int((p >= 4).sum()),
    }


def _plain(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, tuple):
        return list(v)
    return v


@dataclass
class _Record:
    """Common saving and loading: array fields listed in ``_ARRAYS``."""

    _ARRAYS: ClassVar[tuple[str, ...]] = ()
    _UNSAVED: ClassVar[tuple[str, ...]] = ()

    def as_dict(self) -> dict:
        """Return the record as a dict of plain values (the JSON record)."""
        return {
            f.name: _plain(getattr(self, f.name))
            for f in fields(self)
            if f.name not in self._UNSAVED
        }

    @classmethod
    def from_dict(cls: type[_R], doc: Mapping) -> _R:
        """Load a record saved by :meth:`as_dict` (JSON ``null`` floats become NaN)."""
        names = {f.name for f in fields(cls) if f.init}
        kw = {k: v for k, v in doc.items() if k in names}
        required = {
            f.name
            for f in fields(cls)
            if f.init and f.default is MISSING and f.default_factory is MISSING
        }
        missing = sorted(required - set(kw))
        if missing:
            raise InvalidInputError(
                f"{cls.__name__}: expected a saved record with {', '.join(missing)}, got "
                f"fields {sorted(doc)}"
            )
        for f in fields(cls):
            if f.name not in kw:
                continue
            if f.name in cls._ARRAYS and kw[f.name] is not None:
                kw[f.name] = np.array(kw[f.name], dtype=float)  # JSON null -> NaN
            elif f.type == "float" and kw[f.name] is None:
                kw[f.name] = math.nan
        return cls(**kw)


@dataclass
class PointRecord(_Record):
    """One measured border point (one goal of one outline).

    Attributes
    ----------
    scenario, method, backend, finish, protocol : str
        What was run (``backend`` only for ``qp``; ``finish`` ``raw`` or ``newton``).
    index : int
        Position in the outline.
    goal, q, point : ndarray
        CoM goal (2,) [length], final posture (n,) [rad], final CoM ``G(θ)`` (2,) [length].
    status : str
        The solver's :class:`~qpcom.result.Status` value.
    steps, newton_steps : int
        Steps taken, of which second-order finish steps.
    passes_mean, passes_max, passes : float, int, ndarray
        Inner solves per step (CIC passes, QP solves): mean, largest, each step's.
    seconds, step_seconds : float
        Wall time of the solve, median per step [s].
    stationarity, local_error, reference_distance, distance, global_error : float
        SPEC-5 measures (:class:`~qpcom.region.metrics.PointMeasures`): [length²/rad],
        ``|p − p_loc|``, ``d*(g)``, ``|p − g|``, ``|p − g| − d*(g)`` [length].
    reference_point : ndarray
        (2,) the reference's nearest point of the goal [length].
    limits : str
        Limit state in the paper's names (``"Max1 Min2"``; ``""`` for none).
    limit_violation : float
        Largest joint-limit violation [rad].
    level_errors : list of float
        Every task level's error at θ (first = highest priority).
    held_error : float
        Largest error of the held levels, the non-posture levels above the moved task
        (:attr:`~qpcom.region.metrics.PointMeasures.constraint_error`; 0 without) [length].
    label : str
        One of :data:`qpcom.region.metrics.LABELS`.
    on_axis, goal_inside : bool
        Two mirror nearest points (out of accuracy summaries); ``d*(g) = 0``.
    start : str
        ``q0``, ``warm`` or ``doubly-curved``.
    start_won : int
        Which start gave the kept point: 0 for the protocol's start (``start``), ``j >= 1``
        for the ``j``-th seeded start of :func:`qpcom.region.border.trace`'s ``starts``.
    starts_tried : int
        Solves run for this goal (1 for a single-start trace).
    step_times : ndarray
        (steps,) wall time of each step [s] (not saved: the summaries use it).
    """

    scenario: str
    method: str
    backend: str | None
    finish: str
    protocol: str
    index: int
    goal: np.ndarray
    q: np.ndarray
    point: np.ndarray
    status: str
    steps: int
    newton_steps: int
    passes_mean: float
    passes_max: int
    passes: np.ndarray
    seconds: float
    step_seconds: float
    stationarity: float
    local_error: float
    reference_distance: float
    reference_point: np.ndarray
    distance: float
    global_error: float
    limits: str
    limit_violation: float
    level_errors: list
    label: str
    on_axis: bool
    goal_inside: bool
    start: str = "q0"
    held_error: float = 0.0
    start_won: int = 0
    starts_tried: int = 1
    step_times: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    _ARRAYS: ClassVar[tuple[str, ...]] = ("goal", "q", "point", "reference_point")
    _UNSAVED: ClassVar[tuple[str, ...]] = ("step_times",)

    def __post_init__(self) -> None:
        """Hold the passes as an int array."""
        self.passes = np.asarray(self.passes, dtype=int)

    @classmethod
    def from_measures(
        cls, scenario: str, finish: str, bp: BorderPoint, m: PointMeasures
    ) -> PointRecord:
        """Build the record of border point ``bp`` measured as ``m`` (run in ``finish`` mode)."""
        passes = np.asarray(bp.passes, dtype=int)
        steps = np.asarray(bp.step_seconds, dtype=float)
        return cls(
            scenario=scenario,
            method=bp.method,
            backend=bp.backend,
            finish=finish,
            protocol=bp.protocol,
            index=int(bp.index),
            goal=np.asarray(bp.goal, dtype=float),
            q=np.asarray(bp.q, dtype=float),
            point=m.point,
            status=str(bp.status),
            steps=int(bp.steps),
            newton_steps=int(bp.newton_steps),
            passes_mean=float(passes.mean()) if passes.size else math.nan,
            passes_max=int(passes.max()) if passes.size else 0,
            passes=passes,
            seconds=float(bp.seconds),
            step_seconds=float(np.median(steps)) if steps.size else math.nan,
            stationarity=m.stationarity,
            local_error=m.local_error,
            reference_distance=m.d_star,
            reference_point=m.nearest,
            distance=m.distance,
            global_error=m.global_error,
            limits=limit_state_label(m.limits, free=""),
            limit_violation=m.limit_violation,
            level_errors=list(m.level_errors),
            label=m.label,
            on_axis=m.ambiguous,
            goal_inside=m.goal_inside,
            start=bp.start,
            held_error=float(m.constraint_error),
            start_won=int(bp.info.get("start_won", 0)),
            starts_tried=int(bp.info.get("starts_tried", 1)),
            step_times=steps,
        )


@dataclass
class OutlineSummary(_Record):
    """The summary of one outline (a scenario, method, back end, finish and protocol).

    Attributes
    ----------
    scenario, method, backend, finish, protocol : str
        What was run.
    points, on_axis : int
        Border points, of which on a symmetry axis (kept out of the accuracy measures).
    success_rate : float
        Share of the points off the axis labelled ``ok``.
    success_tol : float
        The success tolerance [length].
    labels : dict
        Points per label of :data:`qpcom.region.metrics.LABELS`.
    converged : float
        Share of the solves reporting ``converged``.
    global_error_median, global_error_worst, local_error_median, local_error_worst : float
        Over the points off the axis [length].
    stationarity_median, stationarity_worst : float
        [length²/rad].
    limit_violation_worst : float
        [rad].
    hausdorff : float
        Between the traced points and the reference's nearest points of the same goals.
    to_outline : float
        Largest distance from a traced point to the whole reference outline [length].
    pixel : float or None
        The reference pixel [length].
    steps_median, steps_worst : float, int
        Steps per point.
    passes_mean : float
        Inner passes per step; passes_hist : steps with 1, 2, 3, 4+ passes.
    step_seconds_median, point_seconds_median : float
        Median time per step and per point [s].
    outline_seconds : float
        Summed solve time of the outline [s]; wall_seconds : its wall time [s].
    points_per_second : float
        Border points over ``outline_seconds``.
    held_error_worst : float
        Largest :attr:`PointRecord.held_error` over the points (0 without held levels)
        [length].
    starts_tried : int
        Most solves run for one goal (``trace``'s ``starts``; 1 for a single start).
    seeded_won : int
        Points whose kept solve came from a seeded start (``start_won >= 1``).
    """

    scenario: str
    method: str
    backend: str | None
    finish: str
    protocol: str
    points: int
    on_axis: int
    success_rate: float
    success_tol: float
    labels: dict
    converged: float
    global_error_median: float
    global_error_worst: float
    local_error_median: float
    local_error_worst: float
    stationarity_median: float
    stationarity_worst: float
    limit_violation_worst: float
    hausdorff: float
    to_outline: float
    pixel: float | None
    steps_median: float
    steps_worst: int
    passes_mean: float
    passes_hist: dict
    step_seconds_median: float
    point_seconds_median: float
    outline_seconds: float
    wall_seconds: float
    points_per_second: float
    held_error_worst: float = 0.0
    starts_tried: int = 1
    seeded_won: int = 0

    @classmethod
    def from_records(
        cls,
        recs: Sequence[PointRecord],
        reference: ReferenceRegion | None,
        wall: float,
        success_tol: float,
    ) -> OutlineSummary:
        """Summarise the records of one outline (``wall``: its wall time [s])."""
        r0 = recs[0]
        acc = [r for r in recs if not r.on_axis]
        pts = np.array([r.point for r in recs]).reshape(-1, 2)
        haus, directed = math.nan, math.nan
        if reference is not None:
            mine = np.array([r.point for r in acc]).reshape(-1, 2)
            theirs = np.array([r.reference_point for r in acc]).reshape(-1, 2)
            haus = hausdorff(mine, theirs)
            directed = directed_hausdorff(pts, reference.outline_points())
        step_times = np.concatenate([r.step_times for r in recs])
        passes = np.concatenate([r.passes for r in recs])
        seconds = float(sum(r.seconds for r in recs))
        labels = [r.label for r in recs]
        return cls(
            scenario=r0.scenario,
            method=r0.method,
            backend=r0.backend,
            finish=r0.finish,
            protocol=r0.protocol,
            points=len(recs),
            on_axis=len(recs) - len(acc),
            success_rate=(sum(r.label == "ok" for r in acc) / len(acc)) if acc else math.nan,
            success_tol=success_tol,
            labels={k: labels.count(k) for k in LABELS},
            converged=sum(r.status == "converged" for r in recs) / len(recs),
            global_error_median=median(r.global_error for r in acc),
            global_error_worst=worst(r.global_error for r in acc),
            local_error_median=median(r.local_error for r in acc),
            local_error_worst=worst(r.local_error for r in acc),
            stationarity_median=median(r.stationarity for r in recs),
            stationarity_worst=worst(r.stationarity for r in recs),
            limit_violation_worst=worst(r.limit_violation for r in recs),
            hausdorff=haus,
            to_outline=directed,
            pixel=reference.pixel if reference is not None else None,
            steps_median=median(r.steps for r in recs),
            steps_worst=int(max(r.steps for r in recs)),
            passes_mean=float(passes.mean()) if passes.size else math.nan,
            passes_hist=passes_hist(passes),
            step_seconds_median=float(np.median(step_times)) if step_times.size else math.nan,
            point_seconds_median=median(r.seconds for r in recs),
            outline_seconds=seconds,
            wall_seconds=wall,
            points_per_second=len(recs) / seconds if seconds > 0 else math.nan,
            held_error_worst=worst(r.held_error for r in recs),
            starts_tried=max(r.starts_tried for r in recs),
            seeded_won=sum(r.start_won >= 1 for r in recs),
        )


@dataclass
class EffectorRecord(_Record):
    """One solve of an effector scenario (paper Fig. 5).

    Attributes
    ----------
    scenario, method, backend, finish : str
        What was run.
    q, point, target : ndarray
        Final posture (n,) [rad], final task point (2,) and its target (2,) [length].
    status : str
        The solver's status; steps : int, its steps; seconds : float, its time [s].
    stationarity : float
        [length²/rad].
    distance : float
        ``|x − t|`` [length]; reference_distance : ``d*``, the best reachable distance
        (:attr:`reference_q` reaches it); global_error : their difference [length].
    limits : str
        Limit state in the paper's names; limit_violation : float [rad].
    reference_q, reference_point : ndarray
        The independent optimiser's best posture (n,) [rad] and its task point (2,).
    """

    scenario: str
    method: str
    backend: str | None
    finish: str
    q: np.ndarray
    point: np.ndarray
    target: np.ndarray
    status: str
    steps: int
    seconds: float
    stationarity: float
    distance: float
    reference_distance: float
    global_error: float
    limits: str
    limit_violation: float
    reference_q: np.ndarray
    reference_point: np.ndarray
    _ARRAYS: ClassVar[tuple[str, ...]] = ("q", "point", "target", "reference_q", "reference_point")


@dataclass
class PathRecord(_Record):
    """The CoM driven to one goal of a path scenario (paper Fig. 2).

    Attributes
    ----------
    scenario, method, backend, finish : str
        What was run.
    goal_index : int
        Which goal of ``Scenario.goals``; goal, start, point : (2,) the goal, the CoM at
        the start and at the end [length]; q : (n,) final posture [rad].
    status : str
        The solve's status; steps : int, steps taken; steps_to_reach : int or None,
        steps until ``|G − g| <= REACH_RTOL × reach``.
    error : float
        ``|G − g|`` at the end [length]; stationarity : [length²/rad].
    passes_mean, seconds : float
        Mean inner passes per step; solve time [s].
    path_ratio : float or None
        CoM path length over the straight distance (raw runs).
    path : ndarray
        (steps + 1, 2) the CoM after each step [length].
    """

    scenario: str
    method: str
    backend: str | None
    finish: str
    goal_index: int
    goal: np.ndarray
    start: np.ndarray
    point: np.ndarray
    q: np.ndarray
    status: str
    steps: int
    steps_to_reach: int | None
    error: float
    stationarity: float
    passes_mean: float
    seconds: float
    path_ratio: float | None
    path: np.ndarray
    _ARRAYS: ClassVar[tuple[str, ...]] = ("goal", "start", "point", "q", "path")


@dataclass
class Comparison:
    """Everything a comparison measured.

    Attributes
    ----------
    points : list of PointRecord
        Border points of the outlines.
    outlines : list of OutlineSummary
        Per-outline summaries.
    effector : list of EffectorRecord
        Effector-scenario solves (paper Fig. 5).
    paths : list of PathRecord
        Path-scenario solves, one per method, finish and goal (paper Fig. 2).
    figure_points : list of PointRecord
        Points traced for the figures only, not in the tables (Fig. 7's inner border: the
        concave protocol warm-started from the doubly curved posture).
    claims : dict
        The paper's claims (SPEC section 6) and what was measured.
    environment : dict
        :func:`qpcom.harness.tables.environment` of the run.
    settings : dict
        The arguments of the run.
    references : dict
        Scenario name -> :class:`~qpcom.region.reference.ReferenceRegion` (not saved).
    scenarios : dict
        Scenario name -> :class:`~qpcom.scenarios.Scenario` (not saved).
    seconds : float
        Wall time of the comparison [s].
    notes : list of str
        What could not be measured and why.
    """

    points: list[PointRecord] = field(default_factory=list)
    outlines: list[OutlineSummary] = field(default_factory=list)
    effector: list[EffectorRecord] = field(default_factory=list)
    paths: list[PathRecord] = field(default_factory=list)
    figure_points: list[PointRecord] = field(default_factory=list)
    claims: dict = field(default_factory=dict)
    environment: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    references: dict[str, ReferenceRegion | None] = field(default_factory=dict)
    scenarios: dict[str, Scenario] = field(default_factory=dict)
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        """Return the ``compare.json`` document (records as dicts, references described)."""
        refs = {
            name: {
                "method": r.method,
                "accuracy": r.accuracy,
                "pixel": r.pixel,
                "extent": r.extent,
                "key": r.key,
                "settings": r.settings,
            }
            for name, r in self.references.items()
            if r is not None
        }
        return {
            "environment": self.environment,
            "settings": self.settings,
            "seconds": self.seconds,
            "references": refs,
            "claims": self.claims,
            "notes": self.notes,
            "outlines": [o.as_dict() for o in self.outlines],
            "effector": [r.as_dict() for r in self.effector],
            "paths": [r.as_dict() for r in self.paths],
            "points": [r.as_dict() for r in self.points],
            "figure_points": [r.as_dict() for r in self.figure_points],
        }

    @classmethod
    def from_dict(cls, doc: Mapping) -> Comparison:
        """Load a comparison saved by :meth:`as_dict` (no scenarios, no references)."""
        return cls(
            points=[PointRecord.from_dict(r) for r in doc.get("points", [])],
            outlines=[OutlineSummary.from_dict(r) for r in doc.get("outlines", [])],
            effector=[EffectorRecord.from_dict(r) for r in doc.get("effector", [])],
            paths=[PathRecord.from_dict(r) for r in doc.get("paths", [])],
            figure_points=[PointRecord.from_dict(r) for r in doc.get("figure_points", [])],
            claims=dict(doc.get("claims", {})),
            environment=dict(doc.get("environment", {})),
            settings=dict(doc.get("settings", {})),
            seconds=float(doc.get("seconds") or 0.0),
            notes=list(doc.get("notes", [])),
        )


# --------------------------------------------------------------------------- compare.json
_RECORD_LISTS: dict[str, type[_Record]] = {
    "points": PointRecord,
    "outlines": OutlineSummary,
    "effector": EffectorRecord,
    "paths": PathRecord,
    "figure_points": PointRecord,
}
"""The record lists of ``compare.json`` (:meth:`Comparison.as_dict`) and their records."""
_OBJECTS = ("environment", "settings", "references", "claims")
"""The fields of ``compare.json`` that are JSON objects."""
_REFERENCE_SETTINGS = ("resolution", "samples", "seed", "check_goals")
"""The keywords of :func:`qpcom.region.reference.load_cached` a saved reference names."""
_POSTURES = ("q", "reference_q")
"""Array fields holding a posture (one angle per joint of the record's scenario)."""


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _numbers(v: Any, depth: int = 2) -> bool:
    """Say whether ``v`` is a number, ``null`` (a saved NaN) or lists of them, ``depth`` deep.

    The saved arrays are at most 2-D (a CoM path); the bound also keeps a maliciously
    nested list from exhausting the stack.
    """
    if isinstance(v, list):
        return depth > 0 and all(_numbers(x, depth - 1) for x in v)
    return v is None or _is_number(v)


_FIELD_TYPES: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "str": ("a string", lambda v: isinstance(v, str)),
    "str | None": ("a string or null", lambda v: v is None or isinstance(v, str)),
    "int": ("an integer", _is_int),
    "int | None": ("an integer or null", lambda v: v is None or _is_int(v)),
    "float": ("a number or null", lambda v: v is None or _is_number(v)),
    "float | None": ("a number or null", lambda v: v is None or _is_number(v)),
    "bool": ("true or false", lambda v: isinstance(v, bool)),
    "dict": ("an object", lambda v: isinstance(v, dict)),
    "list": ("a list of numbers", lambda v: isinstance(v, list) and _numbers(v)),
}
"""A record field's annotation -> (what its saved value must be, the test of it)."""


def _got(value: Any) -> str:
    """Describe a JSON value in a message: an object by its keys, anything else as JSON."""
    if isinstance(value, dict):
        keys = sorted(value)
        return f"an object with keys {keys[:8]}" + (" ..." if len(keys) > 8 else "")
    try:
        text = json.dumps(value)
    except (RecursionError, ValueError):  # nested too deep to print
        return f"a {type(value).__name__} nested too deep"
    return text if len(text) <= 60 else text[:57] + "..."


def _bad_field(path: Path, where: str, expected: str, value: Any) -> InvalidInputError:
    """Return the error of a ``compare.json`` whose field ``where`` ("": the whole) is wrong."""
    at = repr(str(path)) + (f", field {where}" if where else "")
    return InvalidInputError(f"source: {at}: expected {expected}, got {_got(value)}")


def _check_array(path: Path, where: str, name: str, value: Any) -> None:
    """Check a saved array: the passes (ints), a posture, a CoM path (k, 2) or a point (2,)."""
    if name == "passes":
        if not (isinstance(value, list) and all(_is_int(x) for x in value)):
            raise _bad_field(path, where, "a list of integers", value)
        return
    if name == "path" and value is None:
        return  # a run that recorded no path: the figures leave it out
    if name == "path":
        expected = "a list of [x, y] points"
    elif name in _POSTURES:
        expected = "a list of joint angles"
    else:
        expected = "a point [x, y]"
    if not (isinstance(value, list) and _numbers(value)):
        raise _bad_field(path, where, expected, value)
    try:
        a = np.array(value, dtype=float)
    except ValueError:  # a ragged list
        raise _bad_field(path, where, expected, value) from None
    if name == "path":
        ok = a.size == 0 or (a.ndim == 2 and a.shape[1] == 2)
    else:
        ok = a.ndim == 1 if name in _POSTURES else a.shape == (2,)
    if not ok:
        raise _bad_field(path, where, expected, value)


def _check_record(path: Path, where: str, cls: type[_Record], rec: Any) -> None:
    """Check one saved record: an object with every required field, each of its type."""
    if not isinstance(rec, dict):
        raise _bad_field(path, where, f"an object (a saved {cls.__name__})", rec)
    for f in fields(cls):
        if not f.init or f.name in cls._UNSAVED:
            continue
        if f.name not in rec:
            if f.default is MISSING and f.default_factory is MISSING:
                raise _bad_field(
                    path, where, f"a saved {cls.__name__} with the field {f.name!r}", rec
                )
            continue
        value = rec[f.name]
        if f.type == "np.ndarray":
            _check_array(path, f"{where}.{f.name}", f.name, value)
        elif isinstance(f.type, str) and f.type in _FIELD_TYPES:
            expected, test = _FIELD_TYPES[f.type]
            if not test(value):
                raise _bad_field(path, f"{where}.{f.name}", expected, value)


def _check_document(path: Path, doc: Any) -> None:
    """Refuse a ``compare.json`` whose structure is not :meth:`Comparison.as_dict`'s.

    Checks the document's fields and every record's (types, shapes, required fields), so
    that what loads can be drawn; the scenario names and the saved reference settings are
    checked where they are used, in :func:`load_comparison`.
    """
    if not isinstance(doc, dict) or not any(k in doc for k in _RECORD_LISTS):
        raise _bad_field(
            path,
            "",
            "a compare.json object (what qpcom compare --out writes: points, outlines, "
            "effector, paths, settings, ...)",
            doc,
        )
    for key in _OBJECTS:
        if key in doc and not isinstance(doc[key], dict):
            raise _bad_field(path, key, "an object", doc[key])
    for key, cls in _RECORD_LISTS.items():
        recs = doc.get(key, [])
        if not isinstance(recs, list):
            raise _bad_field(path, key, f"a list of saved {cls.__name__} records", recs)
        for i, rec in enumerate(recs):
            _check_record(path, f"{key}[{i}]", cls, rec)
    notes = doc.get("notes", [])
    if not (isinstance(notes, list) and all(isinstance(n, str) for n in notes)):
        raise _bad_field(path, "notes", "a list of strings", notes)
    seconds = doc.get("seconds")
    if not (seconds is None or _is_number(seconds)):
        raise _bad_field(path, "seconds", "a number", seconds)
    settings = doc.get("settings", {})
    names = settings.get("scenarios", [])
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        raise _bad_field(path, "settings.scenarios", "a list of scenario names", names)
    if "goals" in settings and not _is_int(settings["goals"]):
        raise _bad_field(path, "settings.goals", "an integer", settings["goals"])
    for name, info in doc.get("references", {}).items():
        at = f"references.{name}"
        if not isinstance(info, dict):
            raise _bad_field(path, at, "an object describing a reference region", info)
        if "key" in info and not isinstance(info["key"], str):
            raise _bad_field(path, f"{at}.key", "a string", info["key"])
        saved = info.get("settings")
        if saved is None:
            continue
        if not isinstance(saved, dict) or not set(saved) <= set(_REFERENCE_SETTINGS):
            raise _bad_field(
                path,
                f"{at}.settings",
                f"an object with some of {', '.join(_REFERENCE_SETTINGS)}",
                saved,
            )


def _scenario_origins(doc: dict) -> dict[str, str]:
    """Every scenario name of a checked document -> the first field that names it."""
    origins: dict[str, str] = {}
    for i, name in enumerate(doc.get("settings", {}).get("scenarios", [])):
        origins.setdefault(name, f"settings.scenarios[{i}]")
    for key in ("points", "effector", "paths", "outlines", "figure_points"):
        for i, rec in enumerate(doc.get(key, [])):
            origins.setdefault(rec["scenario"], f"{key}[{i}].scenario")
    return origins


def load_comparison(source, *, cache_dir=None) -> Comparison:
    """Load a :class:`Comparison` from a saved ``compare.json``, with its references.

    The scenarios are rebuilt by name; each border scenario's reference region is read
    from the cache by :func:`qpcom.region.reference.load_cached` with the settings the run
    saved (never rebuilt here). A missing one, or one whose key is not the run's, is
    ``None`` with a note, and the figures say so.

    Parameters
    ----------
    source : str or path
        The ``compare.json`` file or the directory holding it.
    cache_dir : str or path, optional
        The reference cache (default :func:`qpcom.region.reference.default_cache_dir`).

    Raises
    ------
    InvalidInputError
        No readable ``compare.json`` at ``source``, or one that is not what ``qpcom
        compare --out`` writes: a field of the wrong type or shape, a record without a
        required field, a scenario that is not a planar one, a posture of the wrong length,
        saved reference settings out of range. The message names the file and the field.
    """
    p = Path(source)
    if p.is_dir():
        p = p / "compare.json"
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError) as e:  # ValueError: not UTF-8, not JSON
        raise InvalidInputError(
            f"source: expected a readable compare.json (or its directory), got {str(p)!r}: {e}"
        ) from e
    _check_document(p, doc)
    cmp = Comparison.from_dict(doc)
    origins = _scenario_origins(doc)
    for name, where in origins.items():
        if name not in PLANAR_SCENARIOS:
            standing = " (a standing figure's run saves spatial.json)"
            raise _bad_field(
                p,
                where,
                f"a planar scenario, one of {', '.join(PLANAR_SCENARIOS)}"
                + (standing if name in STANDING_SCENARIOS else ""),
                name,
            )
        cmp.scenarios[name] = scenario(name)
    for key in _RECORD_LISTS:
        for i, rec in enumerate(doc.get(key, [])):
            n = np.asarray(cmp.scenarios[rec["scenario"]].q0).size
            for attr in _POSTURES:
                q = rec.get(attr)
                if q is not None and len(q) != n:
                    raise _bad_field(
                        p, f"{key}[{i}].{attr}", f"{n} joint angles of {rec['scenario']}", q
                    )
    saved = doc.get("references", {})
    for name in sorted({r.scenario for r in cmp.points}):
        info = saved.get(name, {})
        settings = info.get("settings")
        where = f"references.{name}.settings"
        if settings is None:  # a file written before the settings were saved
            res = cmp.settings.get("resolution")
            settings = {} if res is None else {"resolution": res}
            where = "settings.resolution"
        try:
            ref = load_cached(cmp.scenarios[name], cache_dir=cache_dir, **settings)
        except InvalidInputError as e:
            if str(e).partition(":")[0] not in _REFERENCE_SETTINGS:
                raise  # not the saved settings (the cache directory, say)
            raise InvalidInputError(f"source: {str(p)!r}, field {where}: {e}") from None
        if ref is None:
            cmp.notes.append(f"figures: no cached reference region of {name}")
        elif "key" in info and info["key"] != ref.key:
            cmp.notes.append(f"figures: the cached reference of {name} is not the run's")
            ref = None
        cmp.references[name] = ref
    return cmp
