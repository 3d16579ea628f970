"""``qpcom compare``: every method on every scenario, measured against an independent reference.

A comparison runs each method (the CIC variants of :mod:`qpcom.methods.cic` and the QP of
:mod:`qpcom.methods.qp`, one run per QP back end) on each scenario, both raw (``finish=None``) and
with the shared second-order finish (``finish="newton"``), and measures what it returns
(SPEC section 5). Three kinds of scenario are handled:

border scenarios (a CoM task, no successive goals: ``arm3``, ``arm20``, ``arm20-fixed-end``)
    border points traced by :func:`qpcom.region.border.trace` with each protocol and measured
    against :func:`qpcom.region.reference.reference_region`.
effector scenarios (no CoM task: ``two-link``, paper Fig. 5)
    one solve of the scenario's own task from its start posture, measured against the
    best reachable task value found by an independent multi-start bounded optimiser.
path scenarios (a CoM task and ``Scenario.goals``: ``chain16``, paper Fig. 2)
    the CoM driven through the successive goals, each solve warm-started from the last;
    steps per goal and the CoM path length over the straight distance.

Everything measured is recomputed from the returned posture ``θ`` (never taken from the
solver's own report): the point ``p = G(θ)``, every task level's error, the stationarity
of :func:`qpcom.region.metrics.stationarity`, the joint-limit violation
``max_i max(min_i − θ_i, θ_i − max_i, 0)`` and the limit state.

Columns of the border-point records (one per goal):

==================  ==========================================================================
scenario, method    the scenario and the method (``qp`` rows also carry ``backend``)
finish              ``raw`` (the method alone) or ``newton`` (with the second-order finish)
protocol            ``radial``, ``continuation`` or ``concave`` (:mod:`qpcom.region.border`)
goal, q, point      CoM goal, final posture [rad], final CoM ``G(θ)`` [length]
status, steps       the solver's :class:`~qpcom.result.Status` and number of steps
passes_mean/max     inner solves per step (CIC passes, QP solves)
seconds             wall time of the point's solve [s]; step_seconds: median per step [s]
stationarity        SPEC section 5 projected-gradient norm [length²/rad]
local_error         ``|p − p_loc|``, ``p_loc`` from polishing θ with an independent
                    bound-constrained optimiser [length]
reference_distance  ``d*(g)``, distance from the goal to the reference region [length]
distance            ``|p − g|`` [length]; global_error: ``|p − g| − d*(g)`` [length]
limits              limit state, the paper's names (``"Max1 Min2"``), ``""`` if none
limit_violation     largest joint-limit violation of θ [rad] (0 when the limits hold)
level_errors        norm of every task level's error at θ (first = highest priority)
label               ``ok`` (global error within the success tolerance), ``fold``
                    (stationary, goal inside the region: a fold of the posture map),
                    ``local`` (stationary on another border arc: a local minimum),
                    ``not-stationary`` (the solve stopped before a stationary point)
on_axis             the goal has two mirror nearest points (the reference says so, or the
                    goal lies on a mirror-symmetric region's axis): kept out of the
                    accuracy summaries
==================  ==========================================================================

The outline summaries add, per (scenario, method, back end, finish, protocol): the success
rate (share of the points off the axis labelled ``ok``), the median and worst global and
local errors, the worst stationarity, the Hausdorff distance between the traced points and
the reference's nearest points of the same goals (and ``to_outline``, the largest distance
from a traced point to the whole reference outline), the reference pixel, median steps per point, mean inner passes per step, median time per step and per
point, the whole outline's time and border points per second.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from qpcom.driver import METHODS, solve
from qpcom.errors import InvalidInputError, SolverError, UnknownNameError
from qpcom.optimality import LIMIT_ATOL, stationarity
from qpcom.scenarios import SCENARIOS, Scenario, scenario
from qpcom.validation import check_int

__all__ = [
    "compare",
    "Comparison",
    "register",
    "run",
    "DEFAULT_GOALS",
    "DEFAULT_SCENARIOS",
    "DEFAULT_PROTOCOLS",
    "FINISH_LABELS",
    "SUCCESS_RTOL",
    "STATIONARY_TOL",
    "REACH_RTOL",
    "limit_label",
]

DEFAULT_SCENARIOS = tuple(SCENARIOS)
DEFAULT_PROTOCOLS = ("radial",)
PROTOCOLS = ("radial", "continuation", "concave")
DEFAULT_GOALS = 16
FINISH_LABELS = {"raw": None, "newton": "newton"}

SUCCESS_RTOL = 1e-6
"""A border point succeeds when its global error is at most ``SUCCESS_RTOL × reach``
(or the reference's own stated accuracy, if larger)."""
STATIONARY_TOL = 1e-9
"""Stationarity [length²/rad] under which a point counts as stationary (the issues' goal)."""
REACH_RTOL = 1e-4
"""A path goal (Fig. 2) is reached when ``|G − g| <= REACH_RTOL × reach``: visibly there."""
AXIS_RTOL = 1e-9
"""A goal within ``AXIS_RTOL × reach`` of a symmetric region's mirror axis is on the axis."""
REFERENCE_OPTIONS: dict = {}
"""Extra keywords of :func:`qpcom.region.reference.reference_region` used by ``qpcom compare``."""
EFFECTOR_STARTS = 64
"""Seeded starts of the independent effector-reference optimiser (plus the start posture)."""


# --------------------------------------------------------------------------- helpers
def limit_label(limits, names=None) -> str:
    """The paper's name of a limit state: ``[1, 0, -1]`` -> ``"Max1 Min3"``."""
    parts = []
    for i, s in enumerate(np.asarray(limits, dtype=int).tolist()):
        if s:
            tag = "Min" if s < 0 else "Max"
            parts.append(f"{tag}{names[i][1:] if names and names[i].startswith('q') else i + 1}")
    return " ".join(parts)


def _limit_violation(model, q) -> float:
    return float(np.maximum(0.0, np.maximum(model.lower - q, q - model.upper)).max(initial=0.0))


def _mirror_symmetric(sc: Scenario) -> bool:
    """The region of ``sc`` is symmetric about the base's x axis (the zero posture's line)."""
    m = sc.model
    if not all(t.kind == "com" for t in sc.tasks):
        return False
    checks = [
        abs(float(m.base[1])) == 0.0,
        np.array_equal(m.lower, -m.upper),
        np.array_equal(sc.q0, -sc.q0),
        not np.any(m.body_com[:, 1]),
        not np.any(m.offsets[:, 1]),
    ]
    return all(checks)


def _installed_backends() -> list[str]:
    """Default QP back ends: every installed fast path (proxsuite, osqp, daqp, ...)."""
    from qpcom.methods.qp import backends as be

    return [b for b in be.installed_backends() if ":" not in b]


def _check_backends(names) -> list[str]:
    """Validate back-end names against the registry of :mod:`qpcom.methods.qp.backends`."""
    from qpcom.errors import SolverNotInstalledError
    from qpcom.methods.qp import backends as be

    known = be.available_backends()
    installed = set(be.installed_backends())
    for b in names:
        if b in installed:
            continue
        if b in known or f"qpsolvers:{b}" in known:
            raise SolverNotInstalledError(
                f"backend: {b!r} is not installed; installed back ends: "
                f"{', '.join(sorted(installed)) or 'none'} (pip install {b.split(':')[-1]})"
            )
        raise UnknownNameError("backend", b, sorted(known))
    return list(names)


def _runs(methods, backends) -> list[tuple[str, str | None]]:
    runs = []
    for m in methods:
        if m == "qp":
            for b in backends:
                runs.append(("qp", b))
        else:
            runs.append((m, None))
    return runs


def _run_name(method: str, backend: str | None) -> str:
    return f"{method}/{backend}" if backend else method


def _scenario_kind(sc: Scenario) -> str:
    if sc.com_level < 0:
        return "effector"
    if len(sc.goals):
        return "path"
    return "border"


class Progress:
    """A plain-text progress bar on a stream (stderr); silent when ``stream`` is None."""

    def __init__(self, total: int, stream=None, width: int = 28):
        self.total = max(int(total), 1)
        self.done = 0
        self.stream = stream
        self.width = width
        self.t0 = time.perf_counter()
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())

    def advance(self, what: str, n: int = 1) -> None:
        self.done = min(self.done + n, self.total)
        if self.stream is None:
            return
        frac = self.done / self.total
        bar = "#" * int(round(frac * self.width))
        elapsed = time.perf_counter() - self.t0
        line = f"[{bar:<{self.width}}] {self.done}/{self.total} {elapsed:6.1f}s {what}"[:118]
        if self.tty:
            self.stream.write("\r" + line.ljust(118))
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


# --------------------------------------------------------------------------- adapters
def _reference(sc: Scenario, resolution, cache_dir, options, progress):
    """The reference region of :mod:`qpcom.region.reference` (``None`` if not available)."""
    try:
        from qpcom.region.reference import reference_region
    except ImportError:
        return None
    kw = {"cache_dir": cache_dir, **options}
    if resolution is not None:
        kw["resolution"] = resolution
    if progress is not None:

        def report(stage: str, done: int, total: int) -> None:
            if progress.isatty() or done >= total:
                end = "\n" if done >= total else ""
                progress.write(f"\rreference {sc.name}: {stage} {done}/{total}   {end}")
                progress.flush()

        kw["progress"] = report
    return reference_region(sc, **kw)


def _reference_accuracy(ref) -> float:
    """The reference's own accuracy [length]: the largest disagreement of its two
    independent estimates of ``d*`` (0 if it did not measure one)."""
    acc = getattr(ref, "accuracy", None)
    if isinstance(acc, dict):
        return float(acc.get("check_max_abs_difference", 0.0) or 0.0)
    return float(acc or 0.0)


def _local_error(model, tasks, q) -> float | None:
    """|p − p_loc| with p_loc from :func:`qpcom.region.metrics.local_error` or a scipy polish."""
    from qpcom.region import metrics

    f = getattr(metrics, "local_error", None)
    if f is None:
        return _polish_error(model, tasks, q)
    try:
        out = f(model, tasks, q)
    except SolverError:
        return math.nan  # the polish could not hold the constraints: no number, not a fake one
    return float(out[0] if isinstance(out, tuple) else out)


def _polish_error(model, tasks, q) -> float | None:
    """Fallback: L-BFGS-B on ½|G − g|² from θ (single CoM level only)."""
    from scipy.optimize import minimize

    if len(tasks) != 1:
        return None
    task = tasks[0]

    def fg(x):
        e, J = task.evaluate(model, model.frames(x))
        return 0.5 * float(e @ e), -(J.T @ e)

    bounds = [
        (None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
        for lo, hi in zip(model.lower, model.upper)
    ]
    r = minimize(
        fg, q, jac=True, method="L-BFGS-B", bounds=bounds, options={"ftol": 0, "gtol": 1e-14}
    )
    fr0, fr1 = model.frames(q), model.frames(r.x)
    return float(np.linalg.norm(task.value(model, fr0) - task.value(model, fr1)))


def _hausdorff(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(symmetric Hausdorff distance, directed distance from ``a`` to ``b``)."""
    from scipy.spatial.distance import directed_hausdorff

    if len(a) == 0 or len(b) == 0:
        return math.nan, math.nan
    ab = directed_hausdorff(a, b)[0]
    ba = directed_hausdorff(b, a)[0]
    return max(ab, ba), ab


@dataclass
class _Point:
    goal: np.ndarray
    q: np.ndarray
    status: str
    steps: int
    seconds: float
    passes: np.ndarray
    step_seconds: np.ndarray
    newton_steps: int
    start: str = "q0"


def _as_point(bp) -> _Point:
    """Read a :class:`qpcom.region.border.BorderPoint` (or a SolveResult with a goal)."""
    res = getattr(bp, "result", None)

    def pick(*names, default=None):
        for src in (bp, res):
            if src is None:
                continue
            for nm in names:
                v = getattr(src, nm, None)
                if v is not None:
                    return v
        return default

    status = pick("status")
    return _Point(
        goal=np.asarray(pick("goal"), dtype=float),
        q=np.asarray(pick("q"), dtype=float),
        status=getattr(status, "value", str(status)),
        steps=int(pick("steps", "iterations", default=0)),
        seconds=float(pick("seconds", default=math.nan)),
        passes=np.asarray(pick("passes", default=np.zeros(0)), dtype=int),
        step_seconds=np.asarray(pick("step_seconds", default=np.zeros(0)), dtype=float),
        newton_steps=int(pick("newton_steps", default=0)),
        start=str(pick("start", default="q0")),
    )


def _trace(sc, method, backend, protocol, goals, finish, seed, solve_options, reference=None):
    """Border points from :func:`qpcom.region.border.trace`, or a radial fallback."""
    try:
        from qpcom.region.border import trace
    except ImportError:
        trace = None
    if trace is not None:
        out = trace(
            sc,
            method=method,
            protocol=protocol,
            goals=goals,
            finish=finish,
            backend=backend,
            seed=seed,
            reference=reference,
            **solve_options,
        )
        pts = getattr(out, "points", out)
        return [_as_point(bp) for bp in pts]
    if protocol != "radial":
        raise UnknownNameError("protocol (qpcom.region.border not installed)", protocol, ["radial"])
    rng = np.random.default_rng(seed)
    ang = np.linspace(0.0, 2 * np.pi, goals, endpoint=False) + rng.uniform(0, 2 * np.pi / goals)
    centre = sc.model.com(sc.q0)
    radius = 2.0 * sc.model.reach
    out = []
    for a in ang:
        g = centre + radius * np.array([np.cos(a), np.sin(a)])
        res = solve(
            sc.model,
            sc.with_com_goal(g),
            sc.q0,
            method=method,
            backend=backend,
            finish=finish,
            **solve_options,
        )
        res.goal = g
        out.append(_as_point(res))
    return out


# --------------------------------------------------------------------------- results
@dataclass
class Comparison:
    """Everything a comparison measured.

    Attributes
    ----------
    points : border-point records (see the module docstring for the columns).
    outlines : per-outline summaries.
    effector : effector-scenario records (paper Fig. 5).
    paths : path-scenario records, one per method, finish and goal (paper Fig. 2).
    claims : the paper's claims (SPEC section 6) and what was measured.
    environment : :func:`qpcom.harness.report.environment` of the run.
    settings : the arguments of the run.
    references : scenario name -> reference region (not serialised).
    scenarios : scenario name -> :class:`~qpcom.scenarios.Scenario` (not serialised).
    seconds : wall time of the comparison [s].
    notes : what could not be measured and why (e.g. a reference that failed).
    """

    points: list = field(default_factory=list)
    outlines: list = field(default_factory=list)
    effector: list = field(default_factory=list)
    paths: list = field(default_factory=list)
    claims: dict = field(default_factory=dict)
    environment: dict = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    references: dict = field(default_factory=dict)
    scenarios: dict = field(default_factory=dict)
    seconds: float = 0.0
    notes: list = field(default_factory=list)

    def to_dict(self) -> dict:
        """The JSON document: environment, settings, claims, outlines, points, ..."""
        refs = {
            name: {
                "method": getattr(r, "method", None),
                "accuracy": getattr(r, "accuracy", None),
                "pixel": getattr(r, "pixel", None),
                "extent": getattr(r, "extent", None),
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
            "outlines": self.outlines,
            "effector": self.effector,
            "paths": self.paths,  # with each goal's step-by-step CoM "path" (figures)
            "points": self.points,
        }


def _border_records(sc, ref, pts, *, method, backend, finish_label, protocol, success_tol):
    model = sc.model
    symmetric = _mirror_symmetric(sc)
    goals = np.array([p.goal for p in pts]).reshape(-1, 2)
    dstar = np.full(len(pts), math.nan)
    inside = np.zeros(len(pts), dtype=bool)
    ambiguous = np.zeros(len(pts), dtype=bool)
    nearest = np.full((len(pts), 2), math.nan)
    if ref is not None and len(pts):
        query = getattr(ref, "query", None)
        if query is not None:
            qr = query(goals)
            dstar = np.asarray(qr.distance, dtype=float).reshape(-1)
            ambiguous = np.asarray(qr.ambiguous, dtype=bool).reshape(-1)
            nearest = np.asarray(qr.nearest, dtype=float).reshape(-1, 2)
        else:
            dstar = np.asarray(ref.distance(goals), dtype=float).reshape(-1)
            nearest = np.asarray(ref.nearest(goals), dtype=float).reshape(-1, 2)
        inside = np.asarray(ref.contains(goals), dtype=bool).reshape(-1)
    recs = []
    for i, p in enumerate(pts):
        tasks = sc.with_com_goal(p.goal)
        fr = model.frames(p.q)
        level_errors = [float(np.linalg.norm(t.evaluate(model, fr)[0])) for t in tasks]
        point = fr.com
        dist = float(np.linalg.norm(point - p.goal))
        stat = stationarity(model, tasks, p.q)
        limits = model.limit_state(p.q, LIMIT_ATOL)
        gerr = dist - dstar[i] if np.isfinite(dstar[i]) else math.nan
        on_axis = bool(ambiguous[i]) or (
            symmetric and abs(float(p.goal[1] - model.base[1])) <= AXIS_RTOL * model.reach
        )
        if not np.isfinite(gerr):
            label = "no-reference"
        elif gerr <= success_tol:
            label = "ok"
        elif stat <= STATIONARY_TOL:
            label = "fold" if inside[i] else "local"
        else:
            label = "not-stationary"
        recs.append(
            {
                "scenario": sc.name,
                "method": method,
                "backend": backend,
                "finish": finish_label,
                "protocol": protocol,
                "index": i,
                "goal": p.goal,
                "q": p.q,
                "point": point,
                "status": p.status,
                "steps": p.steps,
                "newton_steps": p.newton_steps,
                "passes_mean": float(p.passes.mean()) if p.passes.size else math.nan,
                "passes_max": int(p.passes.max()) if p.passes.size else 0,
                "passes": p.passes,
                "seconds": p.seconds,
                "step_seconds": float(np.median(p.step_seconds))
                if p.step_seconds.size
                else math.nan,
                "_step_seconds": p.step_seconds,
                "stationarity": stat,
                "local_error": _local_error(model, tasks, p.q),
                "reference_distance": float(dstar[i]),
                "reference_point": nearest[i],
                "distance": dist,
                "global_error": gerr,
                "limits": limit_label(limits, model.names),
                "limit_violation": _limit_violation(model, p.q),
                "level_errors": level_errors,
                "label": label,
                "on_axis": bool(on_axis),
                "goal_inside": bool(inside[i]),
                "start": p.start,
            }
        )
    return recs


def _median(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.median(xs)) if xs else math.nan


def _worst(xs):
    xs = [x for x in xs if x is not None and np.isfinite(x)]
    return float(np.max(xs)) if xs else math.nan


def _outline_summary(recs, ref, wall, success_tol):
    r0 = recs[0]
    acc = [r for r in recs if not r["on_axis"]]
    pts = np.array([r["point"] for r in recs]).reshape(-1, 2)
    haus, directed = math.nan, math.nan
    if ref is not None:
        mine = np.array([r["point"] for r in acc]).reshape(-1, 2)
        theirs = np.array([r["reference_point"] for r in acc]).reshape(-1, 2)
        haus = _hausdorff(mine, theirs)[0]
        outline = np.asarray(ref.outline_points(), dtype=float).reshape(-1, 2)
        directed = _hausdorff(pts, outline)[1]
    steps_all = np.concatenate([r["_step_seconds"] for r in recs]) if recs else np.zeros(0)
    passes_all = np.concatenate([r["passes"] for r in recs]) if recs else np.zeros(0)
    seconds = float(sum(r["seconds"] for r in recs))
    labels = [r["label"] for r in recs]
    return {
        "scenario": r0["scenario"],
        "method": r0["method"],
        "backend": r0["backend"],
        "finish": r0["finish"],
        "protocol": r0["protocol"],
        "points": len(recs),
        "on_axis": len(recs) - len(acc),
        "success_rate": (sum(r["label"] == "ok" for r in acc) / len(acc)) if acc else math.nan,
        "success_tol": success_tol,
        "labels": {
            k: labels.count(k) for k in ("ok", "fold", "local", "not-stationary", "no-reference")
        },
        "converged": sum(r["status"] == "converged" for r in recs) / len(recs),
        "global_error_median": _median([r["global_error"] for r in acc]),
        "global_error_worst": _worst([r["global_error"] for r in acc]),
        "local_error_median": _median([r["local_error"] for r in acc]),
        "local_error_worst": _worst([r["local_error"] for r in acc]),
        "stationarity_median": _median([r["stationarity"] for r in recs]),
        "stationarity_worst": _worst([r["stationarity"] for r in recs]),
        "limit_violation_worst": _worst([r["limit_violation"] for r in recs]),
        "hausdorff": haus,
        "to_outline": directed,
        "pixel": getattr(ref, "pixel", None) if ref is not None else None,
        "steps_median": _median([r["steps"] for r in recs]),
        "steps_worst": int(max(r["steps"] for r in recs)),
        "passes_mean": float(passes_all.mean()) if passes_all.size else math.nan,
        "passes_hist": _passes_hist(passes_all),
        "step_seconds_median": float(np.median(steps_all)) if steps_all.size else math.nan,
        "point_seconds_median": _median([r["seconds"] for r in recs]),
        "outline_seconds": seconds,
        "wall_seconds": wall,
        "points_per_second": len(recs) / seconds if seconds > 0 else math.nan,
    }


def _passes_hist(passes: np.ndarray) -> dict:
    p = np.asarray(passes, dtype=int)
    return {
        "1": int((p == 1).sum()),
        "2": int((p == 2).sum()),
        "3": int((p == 3).sum()),
        "4+": int((p >= 4).sum()),
    }


# --------------------------------------------------------------------------- effector / path
def _task_reference(model, task, q0, seed: int) -> float:
    """Smallest task error over the box: seeded multi-start L-BFGS-B (independent of qpcom's solvers).

    Minimises ``½|e(θ)|²`` (``e`` the task error) with its exact gradient ``−Jᵀe`` from
    ``q0`` and :data:`EFFECTOR_STARTS` uniform starts (unlimited joints drawn in
    ``[−π, π]``); returns the smallest ``|e|`` found [task units].
    """
    from scipy.optimize import minimize

    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    starts = [np.asarray(q0, float)] + [rng.uniform(lo, hi) for _ in range(EFFECTOR_STARTS)]
    bounds = [
        (None if not np.isfinite(a) else a, None if not np.isfinite(b) else b)
        for a, b in zip(model.lower, model.upper)
    ]

    def fg(x):
        e, J = task.evaluate(model, model.frames(x))
        return 0.5 * float(e @ e), -(J.T @ e)

    best = math.inf
    for x0 in starts:
        r = minimize(
            fg,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 0.0, "gtol": 1e-15, "maxiter": 2000},
        )
        best = min(best, math.sqrt(2.0 * max(float(r.fun), 0.0)))
    return best


def _effector_records(sc, runs, finishes, seed, solve_options, progress):
    model = sc.model
    dstar = _task_reference(model, sc.tasks[0], sc.q0, seed)
    recs = []
    for method, backend in runs:
        for flabel in finishes:
            res = solve(
                model,
                sc.tasks,
                sc.q0,
                method=method,
                backend=backend,
                finish=FINISH_LABELS[flabel],
                **solve_options,
            )
            fr = model.frames(res.q)
            e = [float(np.linalg.norm(t.evaluate(model, fr)[0])) for t in sc.tasks]
            recs.append(
                {
                    "scenario": sc.name,
                    "method": method,
                    "backend": backend,
                    "finish": flabel,
                    "q": res.q,
                    "point": sc.tasks[0].value(model, fr),
                    "target": sc.tasks[0].target,
                    "status": res.status.value,
                    "steps": res.iterations,
                    "seconds": res.seconds,
                    "stationarity": stationarity(model, sc.tasks, res.q),
                    "distance": e[0],
                    "reference_distance": dstar,
                    "global_error": e[0] - dstar,
                    "limits": limit_label(model.limit_state(res.q, LIMIT_ATOL), model.names),
                    "limit_violation": _limit_violation(model, res.q),
                }
            )
            progress.advance(f"{sc.name} {_run_name(method, backend)} {flabel}")
    return recs


def _path_records(sc, runs, finishes, solve_options, progress):
    """Drive the CoM through ``sc.goals``; raw runs step one at a time to record the path."""
    model = sc.model
    reach_tol = REACH_RTOL * model.reach
    max_iters = int(solve_options.get("max_iters", 500))
    opts = {k: v for k, v in solve_options.items() if k != "max_iters"}
    recs = []
    for method, backend in runs:
        for flabel in finishes:
            q = sc.q0.copy()
            for gi, g in enumerate(sc.goals):
                tasks = sc.with_com_goal(g)
                start = model.com(q)
                path = [start]
                if FINISH_LABELS[flabel] is None:
                    # The driver is memoryless without the finish: one-step solves replay it.
                    steps, reached, secs, status = 0, None, 0.0, "max_iters"
                    passes = []
                    while steps < max_iters:
                        r = solve(
                            model,
                            tasks,
                            q,
                            method=method,
                            backend=backend,
                            finish=None,
                            max_iters=1,
                            **opts,
                        )
                        secs += r.seconds
                        if r.iterations == 0:
                            status = r.status.value
                            break
                        steps += 1
                        passes += r.passes.tolist()
                        moved = not np.array_equal(r.q, q)
                        q = r.q
                        path.append(model.com(q))
                        if reached is None and np.linalg.norm(path[-1] - g) <= reach_tol:
                            reached = steps
                        if not moved:
                            status = "stalled"
                            break
                else:
                    r = solve(
                        model,
                        tasks,
                        q,
                        method=method,
                        backend=backend,
                        finish="newton",
                        max_iters=max_iters,
                        **opts,
                    )
                    q, steps, secs, status = r.q, r.iterations, r.seconds, r.status.value
                    passes = r.passes.tolist()
                    path.append(model.com(q))
                    reached = steps if np.linalg.norm(path[-1] - g) <= reach_tol else None
                path = np.array(path)
                straight = float(np.linalg.norm(path[-1] - path[0]))
                length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
                recs.append(
                    {
                        "scenario": sc.name,
                        "method": method,
                        "backend": backend,
                        "finish": flabel,
                        "goal_index": gi,
                        "goal": g,
                        "start": start,
                        "point": path[-1],
                        "q": q.copy(),
                        "status": status,
                        "steps": steps,
                        "steps_to_reach": reached,
                        "error": float(np.linalg.norm(path[-1] - g)),
                        "stationarity": stationarity(model, tasks, q),
                        "passes_mean": float(np.mean(passes)) if passes else math.nan,
                        "seconds": secs,
                        "path_ratio": length / straight
                        if flabel == "raw" and straight > 0
                        else None,
                        "path": path,
                    }
                )
            progress.advance(f"{sc.name} {_run_name(method, backend)} {flabel}")
    return recs


# --------------------------------------------------------------------------- claims
def _claims(cmp: Comparison) -> dict:
    claims: dict = {}
    # 1. CIC: "generally one iteration per simulation step" when joints hit limits.
    cic = {}
    for r in cmp.points:
        if r["finish"] != "raw" or r["method"] not in ("cic", "cic-clamp", "cic-active"):
            continue
        cic.setdefault(r["method"], []).append(r["passes"])
    rows = []
    for m, arrs in cic.items():
        p = np.concatenate(arrs) if arrs else np.zeros(0, int)
        at = p[p >= 2]
        rows.append(
            {
                "method": m,
                "steps": int(p.size),
                "steps_at_limits": int(at.size),
                "one_resolve_share": float((at == 2).mean()) if at.size else math.nan,
                "passes_hist": _passes_hist(p),
                "passes_max": int(p.max()) if p.size else 0,
            }
        )
    claims["cic_passes"] = {
        "paper": "CIC provides the solution generally in one iteration per simulation step "
        "when joints reach limits",
        "measured": rows,
        "how": "raw runs (finish=None) over every border point; a step 'at limits' is one "
        "whose first pass flagged a joint (passes >= 2); one_resolve_share is the share of "
        "those steps that needed exactly one re-solve (passes == 2)",
    }
    # 2. Fig. 2: goals reached "in a few iterations" along a "nearly straight" path.
    rows = []
    for r in cmp.paths:
        if r["finish"] != "raw":
            continue
        rows.append(
            {
                k: r[k]
                for k in (
                    "scenario",
                    "method",
                    "backend",
                    "goal_index",
                    "steps",
                    "steps_to_reach",
                    "path_ratio",
                    "error",
                    "status",
                )
            }
        )
    claims["fig2_paths"] = {
        "paper": "each goal is achieved in a few iterations, along a nearly straight trajectory",
        "measured": rows,
        "how": f"raw runs; steps_to_reach: steps until |G - g| <= {REACH_RTOL:g} x reach; "
        "path_ratio: CoM path length over the straight distance between start and end",
    }
    # 3. Speed: 20-dof outline at 10 images/s on a 100 MHz R4000, and now.
    rows = []
    for o in cmp.outlines:
        if o["scenario"] != "arm20":
            continue
        sps = 1.0 / o["step_seconds_median"] if o["step_seconds_median"] > 0 else math.nan
        rows.append(
            {
                k: o[k]
                for k in (
                    "method",
                    "backend",
                    "finish",
                    "protocol",
                    "points",
                    "outline_seconds",
                    "points_per_second",
                )
            }
            | {"steps_per_second": sps, "images_per_second_1997": 10.0}
        )
    claims["arm20_speed"] = {
        "paper": "20-dof reachable-space outline at interactive rates, 10 images/s (SGI Indigo II, "
        "100 MHz R4000)",
        "measured": rows,
        "how": "one image of the paper is one simulation step; steps_per_second = 1 / median "
        "step time; points_per_second = border points / summed solve time of the outline",
    }
    return claims


# --------------------------------------------------------------------------- library entry
def _as_list(value, default, kind: str, valid) -> list:
    if value is None:
        return list(default)
    if isinstance(value, str):
        value = [value]
    out = []
    for v in value:
        if isinstance(v, Scenario):
            out.append(v)
            continue
        if valid is not None and v not in valid:
            raise UnknownNameError(kind, v, list(valid))
        if v not in out:
            out.append(v)
    if not out:
        raise InvalidInputError(f"{kind}: expected at least one, got none")
    return out


def compare(
    scenarios=None,
    methods=None,
    backends=None,
    protocols=None,
    goals: int = DEFAULT_GOALS,
    *,
    finishes=("raw", "newton"),
    seed: int = 0,
    resolution=None,
    cache_dir=None,
    reference_options: dict | None = None,
    progress=None,
    solve_options: dict | None = None,
) -> Comparison:
    """Run every method on every scenario and measure it (see the module docstring).

    Parameters
    ----------
    scenarios : names or :class:`~qpcom.scenarios.Scenario` objects; default all five.
    methods : names of :data:`qpcom.driver.METHODS`; default all.
    backends : QP back ends for ``method="qp"`` (one run each); default every installed one.
    protocols : border protocols (``radial``, ``continuation``, ``concave``); default radial.
    goals : K, border goals per outline (>= 3).
    finishes : subset of ``("raw", "newton")``.
    seed : seed of every random choice (goal placement, reference sampling).
    resolution, cache_dir, reference_options : passed to
        :func:`qpcom.region.reference.reference_region` (e.g. ``{"samples": 5000}``).
    progress : a stream (e.g. ``sys.stderr``) for the progress bar, or ``None``.
    solve_options : extra keywords of :func:`qpcom.solve` for every solve.

    Returns
    -------
    Comparison
    """
    from qpcom.driver import DEFAULTS
    from qpcom.harness.report import environment

    t_start = time.perf_counter()
    scs = _as_list(scenarios, DEFAULT_SCENARIOS, "scenario", list(SCENARIOS))
    scs = [s if isinstance(s, Scenario) else scenario(s) for s in scs]
    meths = _as_list(methods, METHODS, "method", METHODS)
    fins = _as_list(finishes, FINISH_LABELS, "finish", list(FINISH_LABELS))
    protos = _as_list(protocols, DEFAULT_PROTOCOLS, "protocol", PROTOCOLS)
    goals = check_int("goals", goals, minimum=3)
    seed = check_int("seed", seed, minimum=0)
    if backends is None:
        bks = _installed_backends() if "qp" in meths else []
    else:
        bks = _check_backends(_as_list(backends, (), "backend", None))
        if "qp" not in meths:
            raise InvalidInputError(
                f"backend: only used with method 'qp', got backends {bks} with methods {meths}"
            )
    runs = _runs(meths, bks)
    opts = dict(solve_options or {})

    kinds = [_scenario_kind(sc) for sc in scs]
    total = sum(len(runs) * len(fins) * (len(protos) if k == "border" else 1) for k in kinds)
    prog = Progress(total, progress)
    cmp = Comparison(
        settings={
            "scenarios": [sc.name for sc in scs],
            "methods": meths,
            "backends": bks,
            "protocols": protos,
            "goals": goals,
            "finishes": fins,
            "seed": seed,
            "resolution": resolution,
            "solve": {**DEFAULTS, **opts},
        }
    )
    tolerances = {
        "driver (qpcom.driver defaults)": {**DEFAULTS, **opts},
        "stationary": STATIONARY_TOL,
        "success": f"global error <= max({SUCCESS_RTOL:g} x reach, reference accuracy)",
        "path goal reached": f"|G - g| <= {REACH_RTOL:g} x reach",
    }
    qp_presets = _qp_presets(bks)
    if qp_presets:
        tolerances["QP presets"] = qp_presets
    for sc, kind in zip(scs, kinds):
        cmp.scenarios[sc.name] = sc
        if kind == "effector":
            cmp.effector += _effector_records(sc, runs, fins, seed, opts, prog)
            continue
        if kind == "path":
            cmp.paths += _path_records(sc, runs, fins, opts, prog)
            continue
        try:
            ref = _reference(sc, resolution, cache_dir, dict(reference_options or {}), progress)
        except SolverError as e:
            # No reference, no reference measures: the records carry NaN, the report says so.
            ref = None
            cmp.notes.append(f"reference region of {sc.name} failed: {e}")
            if progress is not None:
                progress.write(f"\nqpcom compare: {cmp.notes[-1]}\n")
        cmp.references[sc.name] = ref
        acc = _reference_accuracy(ref) if ref is not None else 0.0
        success_tol = max(SUCCESS_RTOL * sc.model.reach, acc)
        tolerances[f"success tolerance {sc.name}"] = success_tol
        for method, backend in runs:
            for flabel in fins:
                for proto in protos:
                    t0 = time.perf_counter()
                    pts = _trace(
                        sc,
                        method,
                        backend,
                        proto,
                        goals,
                        FINISH_LABELS[flabel],
                        seed,
                        opts,
                        reference=ref,
                    )
                    wall = time.perf_counter() - t0
                    recs = _border_records(
                        sc,
                        ref,
                        pts,
                        method=method,
                        backend=backend,
                        finish_label=flabel,
                        protocol=proto,
                        success_tol=success_tol,
                    )
                    if recs:
                        cmp.outlines.append(_outline_summary(recs, ref, wall, success_tol))
                    cmp.points += recs
                    prog.advance(f"{sc.name} {_run_name(method, backend)} {flabel} {proto}")
    cmp.claims = _claims(cmp)
    cmp.environment = environment(tolerances)
    cmp.seconds = time.perf_counter() - t_start
    return cmp


def _qp_presets(backends) -> dict:
    if not backends:
        return {}
    try:
        from qpcom.methods.qp import backends as be
    except ImportError:
        return {}
    for name in ("PRESETS", "TOLERANCES", "TOLERANCE_PRESETS"):
        presets = getattr(be, name, None)
        if isinstance(presets, dict):
            return presets
    return {}


# --------------------------------------------------------------------------- tables
POINT_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "protocol",
    "index",
    "goal",
    "q",
    "point",
    "status",
    "steps",
    "newton_steps",
    "passes_mean",
    "passes_max",
    "seconds",
    "step_seconds",
    "stationarity",
    "local_error",
    "reference_distance",
    "reference_point",
    "distance",
    "global_error",
    "limits",
    "limit_violation",
    "level_errors",
    "label",
    "on_axis",
    "goal_inside",
]
OUTLINE_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "protocol",
    "points",
    "success_rate",
    "global_error_median",
    "global_error_worst",
    "local_error_median",
    "stationarity_worst",
    "hausdorff",
    "to_outline",
    "pixel",
    "steps_median",
    "passes_mean",
    "step_seconds_median",
    "point_seconds_median",
    "outline_seconds",
    "points_per_second",
    "converged",
    "limit_violation_worst",
    "labels",
    "on_axis",
    "success_tol",
]
HEADLINE = [
    ("scenario", "scenario"),
    ("method", "method"),
    ("backend", "backend"),
    ("finish", "finish"),
    ("protocol", "protocol"),
    ("points", "pts"),
    ("success_rate", "success"),
    ("global_error_median", "glob.err med"),
    ("global_error_worst", "glob.err max"),
    ("hausdorff", "Hausdorff"),
    ("stationarity_worst", "stat. max"),
    ("steps_median", "steps med"),
    ("passes_mean", "passes/step"),
    ("step_seconds_median", "s/step"),
    ("outline_seconds", "s/outline"),
]
EFFECTOR_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "status",
    "steps",
    "distance",
    "reference_distance",
    "global_error",
    "stationarity",
    "limits",
    "limit_violation",
    "seconds",
    "point",
    "q",
]
PATH_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "goal_index",
    "goal",
    "status",
    "steps",
    "steps_to_reach",
    "path_ratio",
    "error",
    "stationarity",
    "passes_mean",
    "seconds",
]

COLUMN_HELP = """\
columns of the outline table (one row per scenario, method, back end, finish, protocol):
  pts            border points traced (K goals)
  success        share of points (off a symmetry axis) whose global error is within the
                 success tolerance: max(1e-6 x reach, the reference's stated accuracy)
  glob.err       global error |p - g| - d*(g) [length]: median and worst; d*(g) is the
                 distance from the goal to the independent reference region
  Hausdorff      Hausdorff distance between the traced outline (the points p) and the
                 reference outline of the same goals (their nearest points p*) [length];
                 the CSV/JSON add to_outline, the largest distance from a traced point to
                 the whole reference outline (inner borders included), and the pixel
  stat. max      worst stationarity (projected gradient of 1/2|G - g|^2) [length^2/rad]
  steps med      median steps (simulation steps of the driver) per border point
  passes/step    mean inner solves per step (CIC passes; QP solves)
  s/step         median wall time of one step [s]
  s/outline      summed solve time of the whole outline [s]
  finish         raw: the method alone (finish=None); newton: with the second-order finish
Fig. 5 table (effector scenarios): distance |x - t| of the task point to its target, the
  best reachable distance d* (multi-start L-BFGS-B, independent), global error = difference.
Fig. 2 table (path scenarios): steps per goal, steps until |G - g| <= 1e-4 x reach, CoM path
  length over the straight distance (raw runs).
JSON (--format json): one document with environment, settings, claims, outlines, effector,
  paths and points (a record per border point: scenario, method, backend, protocol, goal,
  q, point, status, steps, seconds, stationarity, reference_distance, global_error, ...).
"""


def tables_markdown(cmp: Comparison) -> str:
    """The human report: headline table, Fig. 5 and Fig. 2 checks, claims, environment."""
    from qpcom.harness.report import environment_markdown, format_value, markdown_table

    out = ["# qpcom compare", ""]
    if cmp.outlines:
        out += ["## Border outlines", ""]
        out.append(markdown_table(cmp.outlines, [c for c, _ in HEADLINE], [h for _, h in HEADLINE]))
        out.append("")
        folds = [o for o in cmp.outlines if o["labels"]["fold"] or o["labels"]["local"]]
        if folds:
            out.append(
                "Points labelled fold (stationary, goal inside the region) or local (stationary "
                "on another arc): "
                + "; ".join(
                    f"{o['scenario']} {_run_name(o['method'], o['backend'])} {o['finish']} "
                    f"{o['protocol']}: {o['labels']['fold']} fold, {o['labels']['local']} local"
                    for o in folds
                )
            )
            out.append("")
    if cmp.effector:
        out += ["## Fig. 5: effector to an unreachable target", ""]
        cols = [
            "scenario",
            "method",
            "backend",
            "finish",
            "status",
            "steps",
            "distance",
            "reference_distance",
            "global_error",
            "limits",
        ]
        out += [markdown_table(cmp.effector, cols), ""]
    if cmp.paths:
        out += ["## Fig. 2: CoM through successive goals", ""]
        cols = [
            "scenario",
            "method",
            "backend",
            "finish",
            "goal_index",
            "status",
            "steps",
            "steps_to_reach",
            "path_ratio",
            "error",
        ]
        out += [markdown_table(cmp.paths, cols), ""]
    if cmp.notes:
        out += ["## Not measured", ""] + [f"- {n}" for n in cmp.notes] + [""]
    out += ["## The paper's claims", ""]
    c = cmp.claims.get("cic_passes")
    if c and c["measured"]:
        out += [f'CIC inner passes. Paper: "{c["paper"]}". Measured ({c["how"]}):', ""]
        out += [
            markdown_table(
                c["measured"],
                [
                    "method",
                    "steps",
                    "steps_at_limits",
                    "one_resolve_share",
                    "passes_hist",
                    "passes_max",
                ],
            ),
            "",
        ]
    c = cmp.claims.get("fig2_paths")
    if c and c["measured"]:
        rows = c["measured"]
        by = {}
        for r in rows:
            by.setdefault(_run_name(r["method"], r["backend"]), []).append(r)
        summary = [
            {
                "method": k,
                "goals": len(v),
                "steps_to_reach_max": max(
                    (x["steps_to_reach"] for x in v if x["steps_to_reach"] is not None),
                    default=None,
                ),
                "unreached": sum(x["steps_to_reach"] is None for x in v),
                "path_ratio_max": _worst([x["path_ratio"] for x in v]),
            }
            for k, v in by.items()
        ]
        out += [f'Fig. 2. Paper: "{c["paper"]}". Measured ({c["how"]}):', ""]
        out += [
            markdown_table(
                summary, ["method", "goals", "steps_to_reach_max", "unreached", "path_ratio_max"]
            ),
            "",
        ]
    c = cmp.claims.get("arm20_speed")
    if c and c["measured"]:
        out += [f'Speed. Paper: "{c["paper"]}". Measured ({c["how"]}):', ""]
        out += [
            markdown_table(
                c["measured"],
                [
                    "method",
                    "backend",
                    "finish",
                    "protocol",
                    "points",
                    "outline_seconds",
                    "points_per_second",
                    "steps_per_second",
                    "images_per_second_1997",
                ],
            ),
            "",
        ]
    out += [
        "## Environment",
        "",
        environment_markdown(cmp.environment),
        f"- comparison wall time: {format_value(cmp.seconds)} s",
        "",
    ]
    return "\n".join(out)


def write_outputs(cmp: Comparison, out_dir, *, figures: bool = True) -> list[Path]:
    """Write ``report.md``, ``outlines.csv``, ``points.csv``, ``effector.csv``,
    ``paths.csv``, ``compare.json`` and (unless ``figures=False``) the PNG figures."""
    from qpcom.harness.report import csv_text, json_text

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InvalidInputError(
            f"--out: expected a writable directory, got {str(out)!r}: {e}"
        ) from e
    files = {
        "report.md": tables_markdown(cmp),
        "outlines.csv": csv_text(cmp.outlines, OUTLINE_COLUMNS),
        "points.csv": csv_text(cmp.points, POINT_COLUMNS),
        "effector.csv": csv_text(cmp.effector, EFFECTOR_COLUMNS),
        "paths.csv": csv_text(cmp.paths, PATH_COLUMNS),
        "compare.json": json_text(_json_doc(cmp)),
    }
    written = []
    for name, text in files.items():
        p = out / name
        p.write_text(text, encoding="utf-8")
        written.append(p)
    if figures:
        from qpcom.viz.figures import save_figures

        written += save_figures(cmp, out)
    return written


def _json_doc(cmp: Comparison) -> dict:
    doc = cmp.to_dict()
    doc["points"] = [{k: v for k, v in r.items() if not k.startswith("_")} for r in doc["points"]]
    return doc


# --------------------------------------------------------------------------- CLI
def _split(values) -> list[str] | None:
    if not values:
        return None
    out = []
    for v in values:
        out += [x.strip() for x in v.split(",") if x.strip()]
    return out


_FLAGS = {
    "scenario": "--scenario",
    "method": "--method",
    "backend": "--backend",
    "protocol": "--protocol",
    "finish": "--finish",
    "goals": "--goals",
    "seed": "--seed",
    "resolution": "--resolution",
}


def register(subparsers) -> None:
    """Add the ``compare`` subcommand to the ``qpcom`` parser."""
    p = subparsers.add_parser(
        "compare",
        help="every method on every scenario: border accuracy, steps and speed",
        description=(
            "Run every method (CIC variants and the QP, one run per back end), raw and with "
            "the second-order finish, on every scenario; trace the border points, measure "
            "them against an independent reference region, check the paper's claims and "
            "print the tables. Lists are repeatable or comma separated."
        ),
        epilog=COLUMN_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help=f"scenarios (default all: {', '.join(SCENARIOS)})",
    )
    p.add_argument(
        "--method",
        action="append",
        metavar="NAME",
        help=f"methods (default all: {', '.join(METHODS)})",
    )
    p.add_argument(
        "--backend",
        action="append",
        metavar="NAME",
        help="QP back ends for --method qp (default every installed one)",
    )
    p.add_argument(
        "--protocol",
        action="append",
        metavar="NAME",
        help=f"border protocols: {', '.join(PROTOCOLS)} (default radial)",
    )
    p.add_argument("--finish", action="append", metavar="NAME", help="raw, newton (default both)")
    p.add_argument(
        "--goals",
        type=int,
        default=DEFAULT_GOALS,
        metavar="K",
        help=f"border goals per outline (default {DEFAULT_GOALS})",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="also write report.md, CSV, JSON and PNG figures to DIR",
    )
    p.add_argument(
        "--format",
        default="md",
        choices=("md", "csv", "json"),
        help="stdout format (default md); json: one document",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed (default 0)")
    p.add_argument(
        "--resolution",
        type=int,
        default=None,
        metavar="N",
        help="reference raster pixels along its longer side (default the reference's)",
    )
    p.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="reference cache directory (default the reference module's)",
    )
    p.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run, _parser=p)


def run(args) -> int:
    """Run ``qpcom compare``; exit 0, or 1 when a result failed its check (a limit violated
    or a solve failed)."""
    from qpcom.cli import EXIT_CHECK_FAILED, EXIT_OK, EXIT_USAGE
    from qpcom.harness.report import csv_text, json_text

    parser = getattr(args, "_parser", None)
    if args.goals < 3:
        msg = f"argument --goals: expected an integer >= 3, got {args.goals}"
        if parser is not None:
            parser.error(msg)  # exits 2
        print(f"qpcom compare: {msg}", file=sys.stderr)
        return EXIT_USAGE
    if args.seed < 0:
        msg = f"argument --seed: expected an integer >= 0, got {args.seed}"
        if parser is not None:
            parser.error(msg)
        print(f"qpcom compare: {msg}", file=sys.stderr)
        return EXIT_USAGE
    try:
        cmp = compare(
            scenarios=_split(args.scenario),
            methods=_split(args.method),
            backends=_split(args.backend),
            protocols=_split(args.protocol),
            goals=args.goals,
            finishes=_split(args.finish) or ("raw", "newton"),
            seed=args.seed,
            cache_dir=args.cache,
            resolution=args.resolution,
            reference_options=REFERENCE_OPTIONS,
            progress=None if args.quiet else sys.stderr,
        )
    except (UnknownNameError, InvalidInputError) as e:
        what = e.kind if isinstance(e, UnknownNameError) else str(e).split(":", 1)[0]
        flag = _FLAGS.get(what.split()[0])
        if parser is None or flag is None:
            raise
        parser.error(f"argument {flag}: {e}")  # exits 2
    if args.out:
        write_outputs(cmp, args.out, figures=not args.no_figures)
    if args.format == "json":
        sys.stdout.write(json_text(_json_doc(cmp)))
    elif args.format == "csv":
        sys.stdout.write(csv_text(cmp.outlines, OUTLINE_COLUMNS))
    else:
        sys.stdout.write(tables_markdown(cmp))
    bad = [r for r in cmp.points + cmp.effector if r["limit_violation"] > 0]
    failed = [r for r in cmp.points + cmp.effector if r["status"] == "failed"]
    for n in cmp.notes:
        print(f"qpcom compare: {n}", file=sys.stderr)
    if bad or failed or cmp.notes:
        print(
            f"qpcom compare: {len(bad)} results violate a joint limit, {len(failed)} solves failed",
            file=sys.stderr,
        )
        return EXIT_CHECK_FAILED
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("MPLBACKEND", "Agg")
    from qpcom.cli import main

    sys.exit(main(["compare", *sys.argv[1:]]))
