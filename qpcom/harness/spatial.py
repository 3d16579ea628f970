"""Method comparison on standing spatial figures: ground-border rows, printed and as JSON.

For each standing scenario (a :class:`~qpcom.robot.RobotModel`: ``talos-standing``,
``human-standing``) and each goal set (``outside``: ``K`` goals on a circle of ``radius``
around the start CoM's ground projection; ``inside``: goals on a small circle that the
figure reaches), every run (``cic-active``, ``qp`` with each installed fast-path back end)
traces the goals with :func:`qpcom.region.spatial.trace_ground`; the independent
reference (:func:`qpcom.region.spatial.ground_reference`) gives each goal's border point,
and :func:`qpcom.region.spatial.measure_ground` measures every traced point.

A row (:class:`SpatialRow`) summarises one run on one goal set: success rate (the global
error within tolerance, held frames within :data:`~qpcom.region.spatial.HELD_ATOL`,
limits kept), the share of points whose LP stationarity is at most
:data:`~qpcom.region.spatial.LP_STATIONARY_TOL`, median steps, time per point and per
step, the whole trace's time, and the worst held drift, LP stationarity, global error,
limit violation, and the Hausdorff distance of the traced outline to the reference's.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.harness.tables import environment, environment_markdown, json_text
from qpcom.methods.qp.backends import FAST_PATHS, installed_backends
from qpcom.region.spatial import (
    GROUND_STARTS,
    HELD_ATOL,
    LP_STATIONARY_TOL,
    GroundMeasures,
    GroundPoint,
    GroundReference,
    ground_goals,
    ground_reference,
    measure_ground,
    outline_hausdorff,
    trace_ground,
)
from qpcom.robot import RobotModel
from qpcom.scenarios import Scenario, scenario
from qpcom.settings import DriverSettings

__all__ = [
    "SPATIAL_METHODS",
    "SpatialRow",
    "SpatialComparison",
    "default_runs",
    "is_spatial",
    "compare_spatial",
    "spatial_markdown",
    "spatial_doc",
    "spatial_json",
    "ROW_COLUMNS",
]

SPATIAL_METHODS = ("cic-active", "qp")
"""Methods of the spatial rows (the issue's: the active-set CIC and the QP)."""
FINISH_NAMES: dict[str | None, str] = {"newton": "newton", None: "raw"}
"""Row label of the driver's ``finish`` setting."""
INSIDE_RADIUS = 0.05
"""Radius of the inside goal circle around the start CoM [m]: well inside both regions."""


def is_spatial(sc: Scenario) -> bool:
    """Whether the scenario's figure is spatial (a :class:`~qpcom.robot.RobotModel`)."""
    return isinstance(sc.model, RobotModel)


def default_runs(
    methods: Sequence[str] | None = None, backends: Sequence[str] | None = None
) -> list[tuple[str, str | None]]:
    """Return the runs ``(method, backend)``: each method, ``qp`` once per back end.

    Default methods :data:`SPATIAL_METHODS`; default back ends the installed fast paths.
    """
    meths = list(methods) if methods else list(SPATIAL_METHODS)
    if backends:
        bks = list(backends)
    else:
        have = installed_backends()
        bks = [b for b in FAST_PATHS if b in have]
    runs: list[tuple[str, str | None]] = []
    for m in meths:
        if m == "qp":
            runs += [("qp", b) for b in bks]
        else:
            runs.append((m, None))
    return runs


@dataclass
class SpatialRow:
    """One run on one goal set of one scenario (module docstring); times in seconds."""

    scenario: str
    goal_set: str
    method: str
    backend: str | None
    protocol: str
    finish: str
    points: int
    converged: int
    success_rate: float
    stationary_rate: float
    median_steps: float
    median_point_seconds: float
    median_step_seconds: float
    outline_seconds: float
    max_held_drift: float
    max_lp_stationarity: float
    median_lp_stationarity: float
    max_global_error: float
    median_global_error: float
    max_limit_violation: float
    hausdorff: float
    labels: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """Return the row as a dict of plain values."""
        return asdict(self)


ROW_COLUMNS = [
    ("scenario", "scenario"),
    ("goal_set", "goals"),
    ("protocol", "protocol"),
    ("finish", "finish"),
    ("method", "method"),
    ("backend", "backend"),
    ("points", "n"),
    ("converged", "conv"),
    ("success_rate", "success"),
    ("stationary_rate", f"LP<={LP_STATIONARY_TOL:g}"),
    ("median_steps", "steps"),
    ("median_point_seconds", "s/point"),
    ("median_step_seconds", "ms/step"),
    ("outline_seconds", "outline s"),
    ("max_held_drift", "held max"),
    ("max_lp_stationarity", "LP max"),
    ("max_global_error", "global max [m]"),
    ("median_global_error", "global med [m]"),
    ("max_limit_violation", "limit viol"),
    ("hausdorff", "Hausdorff [m]"),
]
"""Row field -> column heading of :func:`spatial_markdown`."""


@dataclass
class SpatialComparison:
    """Everything a spatial comparison produced.

    Attributes
    ----------
    rows : the :class:`SpatialRow` of every run and goal set.
    points : one dict per traced point (goal, CoM reached, status, steps, time, limits
        with joint names, and its :class:`~qpcom.region.spatial.GroundMeasures`).
    references : scenario -> goal set -> :meth:`GroundReference.as_dict` (without the
        configurations).
    settings : the comparison's parameters; environment : versions and machine.
    """

    rows: list[SpatialRow] = field(default_factory=list)
    points: list[dict] = field(default_factory=list)
    references: dict[str, dict[str, dict]] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    environment: dict = field(default_factory=dict)


def _med(values: Sequence[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return float(np.median(v)) if v else math.nan


def _max(values: Sequence[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return float(max(v)) if v else math.nan


def _row(
    sc: Scenario,
    goal_set: str,
    method: str,
    backend: str | None,
    protocol: str,
    finish: str,
    pts: list[GroundPoint],
    ms: list[GroundMeasures],
    ref: GroundReference,
) -> SpatialRow:
    n = len(pts)
    labels: dict[str, int] = {}
    for m in ms:
        labels[m.label] = labels.get(m.label, 0) + 1
    steps_s = np.concatenate([p.step_seconds for p in pts]) if pts else np.zeros(0)
    return SpatialRow(
        scenario=sc.name,
        goal_set=goal_set,
        method=method,
        backend=backend,
        protocol=protocol,
        finish=finish,
        points=n,
        converged=sum(p.status == "converged" for p in pts),
        success_rate=sum(m.success for m in ms) / n if n else math.nan,
        stationary_rate=sum(m.stationary for m in ms) / n if n else math.nan,
        median_steps=_med([float(p.steps) for p in pts]),
        median_point_seconds=_med([p.seconds for p in pts]),
        median_step_seconds=float(np.median(steps_s)) if steps_s.size else math.nan,
        outline_seconds=float(sum(p.seconds for p in pts)),
        max_held_drift=_max([m.held_drift for m in ms]),
        max_lp_stationarity=_max([m.lp_stationarity for m in ms]),
        median_lp_stationarity=_med([m.lp_stationarity for m in ms]),
        max_global_error=_max([m.global_error for m in ms]),
        median_global_error=_med([m.global_error for m in ms]),
        max_limit_violation=_max([m.limit_violation for m in ms]),
        hausdorff=(
            outline_hausdorff([p.com for p in pts], ref.points)
            if goal_set == "outside"
            else math.nan
        ),
        labels=labels,
    )


def compare_spatial(
    scenarios: Sequence[str | Scenario] = ("talos-standing",),
    runs: Sequence[tuple[str, str | None]] | None = None,
    *,
    goals: int = 16,
    radius: float = 1.0,
    inside: int = 0,
    inside_radius: float = INSIDE_RADIUS,
    protocol: str = "radial",
    starts: int = GROUND_STARTS,
    reference_starts: int = 4,
    seed: int = 0,
    reference_cache: str | Path | None = None,
    progress: TextIO | None = None,
    **options: Any,
) -> SpatialComparison:
    """Trace and measure every run on every standing scenario (module docstring).

    Parameters
    ----------
    scenarios : names or :class:`~qpcom.scenarios.Scenario` objects, all spatial.
    runs : ``(method, backend)`` pairs; default :func:`default_runs`.
    goals : goals on the outside circle (0: none).
    radius : radius of the outside circle [m].
    inside : goals on the inside circle (0: none); inside_radius [m].
    protocol : ``"radial"`` or ``"continuation"`` (:func:`~qpcom.region.spatial.trace_ground`).
    starts : starts per goal of :func:`~qpcom.region.spatial.trace_ground` (neighbours'
        postures as seeds; default :data:`~qpcom.region.spatial.GROUND_STARTS`); raw runs
        (``finish=None``) take one: only a converged seeded solve can replace a point.
    reference_starts, seed : the reference's starts per goal and their seed.
    reference_cache : a JSON file keeping the references between runs (read if it holds
        this scenario, goal set, starts and seed with the same goals and start
        configuration; written after each new reference).
    progress : a stream for one line per run (default silent).
    **options : driver settings over each scenario's ``solve_options``.

    Raises
    ------
    InvalidInputError
        A scenario that is not spatial.
    """
    scs = [scenario(s) if isinstance(s, str) else s for s in scenarios]
    for sc in scs:
        if not is_spatial(sc):
            raise InvalidInputError(
                f"scenario: expected a standing spatial scenario, got {sc.name!r} "
                f"(a {type(sc.model).__name__}; use qpcom.harness.compare for planar ones)"
            )
    run_list = list(runs) if runs is not None else default_runs()
    chosen = options.get("finish", DriverSettings().finish)
    finish = FINISH_NAMES.get(chosen, str(chosen))
    # Raw solves (no finish) do not converge on far goals, and only a converged seeded
    # solve replaces a point: their extra starts would cost without changing a point.
    runs_starts = starts if chosen is not None else 1
    cmp = SpatialComparison(
        settings={
            "goals": goals,
            "radius": radius,
            "inside": inside,
            "inside_radius": inside_radius,
            "protocol": protocol,
            "starts": starts,
            "reference_starts": reference_starts,
            "seed": seed,
            "runs": [list(r) for r in run_list],
            "options": dict(options),
            "held_atol": HELD_ATOL,
            "lp_stationary_tol": LP_STATIONARY_TOL,
        },
        environment=_environment(),
    )
    for sc in scs:
        sets = []
        if goals:
            sets.append(("outside", ground_goals(sc, goals, radius=radius)))
        if inside:
            sets.append(("inside", ground_goals(sc, inside, radius=inside_radius)))
        cmp.references[sc.name] = {}
        for name, G in sets:
            ref = _cached_reference(reference_cache, sc, name, G, reference_starts, seed)
            doc = ref.as_dict()
            doc.pop("configurations")
            cmp.references[sc.name][name] = doc
            if progress is not None:
                print(
                    f"spatial: {sc.name} {name}: reference of {len(G)} goals in "
                    f"{ref.seconds:.1f} s",
                    file=progress,
                )
            for method, backend in run_list:
                kw = dict(options)
                if backend is not None:
                    kw["backend"] = backend
                pts = trace_ground(
                    sc, G, method=method, protocol=protocol, starts=runs_starts, **kw
                )
                ms = measure_ground(pts, sc, ref)
                row = _row(sc, name, method, backend, protocol, finish, pts, ms, ref)
                cmp.rows.append(row)
                for p, m in zip(pts, ms):
                    cmp.points.append(
                        {
                            "scenario": sc.name,
                            "goal_set": name,
                            "method": method,
                            "backend": backend,
                            "protocol": protocol,
                            "finish": finish,
                            "index": p.index,
                            "goal": p.goal.tolist(),
                            "com": p.com.tolist(),
                            "status": p.status,
                            "steps": p.steps,
                            "newton_steps": p.newton_steps,
                            "seconds": p.seconds,
                            "driver_stationarity": p.stationarity,
                            "limits": p.limits,
                            **m.as_dict(),
                        }
                    )
                if progress is not None:
                    label = method + (f"/{backend}" if backend else "")
                    print(
                        f"spatial: {sc.name} {name} {label}: {row.converged}/{row.points} "
                        f"converged, success {row.success_rate:.0%}, "
                        f"{row.outline_seconds:.2f} s",
                        file=progress,
                    )
    return cmp


def _cached_reference(
    path: str | Path | None, sc: Scenario, goal_set: str, G: np.ndarray, starts: int, seed: int
) -> GroundReference:
    """:func:`ground_reference`, read from or added to the JSON file ``path`` if given."""
    if path is None:
        return ground_reference(sc, G, starts=starts, seed=seed)
    path = Path(path)
    store = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
    key = f"{sc.name}|{goal_set}|{len(G)}|starts={starts}|seed={seed}"
    doc = store.get(key)
    if (
        doc is not None
        and np.allclose(doc["goals"], G, rtol=0.0, atol=1e-12)
        and np.allclose(doc["q0"], sc.q0, rtol=0.0, atol=1e-12)
    ):
        return GroundReference.from_dict(doc)
    ref = ground_reference(sc, G, starts=starts, seed=seed)
    store[key] = {**ref.as_dict(), "q0": np.asarray(sc.q0, dtype=float).tolist()}
    path.write_text(json.dumps(store, indent=0) + "\n", encoding="utf-8")
    return ref


def _environment() -> dict:
    env = environment()
    for dist in ("pin", "example-robot-data"):
        try:
            env["packages"][dist] = version(dist)
        except PackageNotFoundError:
            env["packages"][dist] = None
    return env


def _fmt(key: str, v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if math.isnan(v):
            return "-"
        if key.endswith("_rate"):
            return f"{v:.0%}"
        if key == "median_step_seconds":
            return f"{v * 1e3:.2f}"
        if key in ("median_steps", "median_point_seconds", "outline_seconds"):
            return f"{v:.3g}"
        return f"{v:.1e}"
    return str(v)


def spatial_markdown(cmp: SpatialComparison) -> str:
    """Return the rows as a Markdown table, the labels, the settings and the environment."""
    head = "| " + " | ".join(h for _, h in ROW_COLUMNS) + " | labels |"
    sep = "|" + "---|" * (len(ROW_COLUMNS) + 1)
    lines = ["## Standing figures: ground border per method", "", head, sep]
    for r in cmp.rows:
        d = r.as_dict()
        cells = [_fmt(k, d[k]) for k, _ in ROW_COLUMNS]
        labels = ", ".join(f"{k} {v}" for k, v in sorted(r.labels.items()))
        lines.append("| " + " | ".join(cells) + f" | {labels} |")
    s = cmp.settings
    lines += [
        "",
        f"success: global error <= 1e-6 x reach against the reference, held frames <= "
        f"{s.get('held_atol', HELD_ATOL):g} m/rad, limits kept to 1e-12; "
        f"LP: SPEC 8's stationarity LP <= {s.get('lp_stationary_tol', LP_STATIONARY_TOL):g} "
        "m^2/rad.",
        f"settings: {s}",
        "",
        environment_markdown(cmp.environment) if cmp.environment else "",
        "",
    ]
    return "\n".join(lines)


def spatial_doc(cmp: SpatialComparison) -> dict:
    """Return one JSON-ready document: rows, points, references, settings, environment."""
    return {
        "rows": [r.as_dict() for r in cmp.rows],
        "points": cmp.points,
        "references": cmp.references,
        "settings": cmp.settings,
        "environment": cmp.environment,
    }


def spatial_json(cmp: SpatialComparison) -> str:
    """Return :func:`spatial_doc` as strict JSON text (NaN and inf as null)."""
    return json_text(spatial_doc(cmp))
