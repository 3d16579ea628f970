"""The comparison harness: every method on every scenario, measured against a reference.

A comparison runs each method (the CIC variants of :mod:`qpcom.methods.cic` and the QP of
:mod:`qpcom.methods.qp`, one run per QP back end) on each scenario, both raw
(``finish=None``) and with the shared second-order finish (``finish="newton"``), and
measures what it returns (SPEC section 5). Three kinds of scenario are handled:

border scenarios (a CoM task, no successive goals: ``arm3``, ``arm20``, ``arm20-fixed-end``)
    border points traced by :func:`qpcom.region.border.trace` with each protocol and
    measured by :func:`qpcom.region.metrics.measure_points` against
    :func:`qpcom.region.reference.reference_region`; one
    :class:`~qpcom.harness.records.PointRecord` per point and one
    :class:`~qpcom.harness.records.OutlineSummary` per outline.
effector scenarios (no CoM task: ``two-link``, paper Fig. 5)
    one solve of the scenario's own task from its start posture, measured against the
    best reachable task value found by an independent multi-start bounded optimiser.
path scenarios (a CoM task and ``Scenario.goals``: ``chain16``, paper Fig. 2)
    the CoM driven through the successive goals, each solve warm-started from the last;
    steps per goal and the CoM path length over the straight distance.

Everything measured is recomputed from the returned posture ``θ``, never taken from the
solver's own report.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import IO, Any

import numpy as np
from scipy.optimize import minimize

from qpcom.driver import METHODS, solve
from qpcom.errors import InvalidInputError, UnknownNameError
from qpcom.harness.claims import claims
from qpcom.harness.records import (
    Comparison,
    EffectorRecord,
    OutlineSummary,
    PathRecord,
    PointRecord,
    run_name,
)
from qpcom.harness.references import reference_regions
from qpcom.harness.tables import environment
from qpcom.methods.qp import backends as qp_backends
from qpcom.model import KinematicModel
from qpcom.optimality import LIMIT_ATOL, stationarity
from qpcom.region.border import PROTOCOLS, limit_state_label, trace
from qpcom.region.metrics import (
    REACH_RTOL,
    STATIONARY_TOL,
    SUCCESS_RTOL,
    limit_violation,
    measure_points,
    planar_model,
    success_tolerance,
)
from qpcom.region.raster import ReferenceRegion
from qpcom.scenarios import PLANAR_SCENARIOS, SCENARIOS, Scenario, scenario
from qpcom.settings import DriverSettings
from qpcom.tasks import Task
from qpcom.validation import check_int

__all__ = [
    "compare",
    "scenario_kind",
    "Progress",
    "DEFAULT_GOALS",
    "DEFAULT_SCENARIOS",
    "DEFAULT_PROTOCOLS",
    "FINISH_LABELS",
    "INNER_BORDER_SCENARIOS",
    "EFFECTOR_STARTS",
]

DEFAULT_SCENARIOS = tuple(PLANAR_SCENARIOS)
DEFAULT_PROTOCOLS = ("radial",)
DEFAULT_GOALS = 16
FINISH_LABELS: dict[str, str | None] = {"raw": None, "newton": "newton"}
EFFECTOR_STARTS = 64
"""Seeded starts of the independent effector-reference optimiser (plus the start posture)."""
INNER_BORDER_SCENARIOS = ("arm20",)
"""Border scenarios whose inner border (Fig. 7b) is traced for the figures: the concave
protocol with ``2 K`` goals, finished, by the preferred method, unless the comparison
already runs that protocol."""
PREFERRED_METHODS = ("cic-active", "qp", "cic-clamp", "cic", "naive")
"""The method whose points the single-method figures show, first available first."""


class Progress:
    """A plain-text progress bar on a stream (stderr); silent when ``stream`` is None.

    On a terminal one line is redrawn, with the time left (elapsed time per job done times
    the jobs left); elsewhere one line per job.
    """

    def __init__(self, total: int, stream: IO[str] | None = None, width: int = 28):
        self.total = max(int(total), 1)
        self.done = 0
        self.stream = stream
        self.width = width
        self.t0 = time.perf_counter()
        self.tty = bool(stream is not None and stream.isatty())

    def advance(self, what: str, n: int = 1) -> None:
        """Count ``n`` jobs done, the last one ``what``, and redraw."""
        self.done = min(self.done + n, self.total)
        if self.stream is None:
            return
        frac = self.done / self.total
        bar = "#" * int(round(frac * self.width))
        elapsed = time.perf_counter() - self.t0
        left = elapsed / self.done * (self.total - self.done) if self.done else math.nan
        eta = f" ~{left:.0f}s left" if self.tty and self.done < self.total else ""
        line = f"[{bar:<{self.width}}] {self.done}/{self.total} {elapsed:6.1f}s{eta} {what}"[:118]
        if self.tty:
            self.stream.write("\r" + line.ljust(118))
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


# --------------------------------------------------------------------------- arguments
def _check_backends(names: Sequence[str]) -> list[str]:
    """Validate back-end names by building each (the registry's errors and install hints).

    Raises
    ------
    UnknownNameError
        A name the registry does not know.
    SolverNotInstalledError
        A known back end that is not installed (the message says what to pip install).
    """
    for b in names:
        qp_backends.make_backend(b)
    return list(names)


def _runs(methods: Sequence[str], backends: Sequence[str]) -> list[tuple[str, str | None]]:
    runs: list[tuple[str, str | None]] = []
    for m in methods:
        if m == "qp":
            runs += [("qp", b) for b in backends]
        else:
            runs.append((m, None))
    return runs


def scenario_kind(sc: Scenario) -> str:
    """Return which records a planar scenario fills: ``"effector"``, ``"path"`` or ``"border"``.

    ``"effector"`` with no CoM level (two-link), ``"path"`` with goals of its own (chain16),
    ``"border"`` otherwise (the border outlines and points).
    """
    if sc.com_level < 0:
        return "effector"
    return "path" if len(sc.goals) else "border"


def _as_list(value, default: Sequence, kind: str, valid: Sequence | None) -> list:
    if value is None:
        return list(default)
    if isinstance(value, str):
        value = [value]
    out: list = []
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


# --------------------------------------------------------------------------- border
def _border_records(
    sc: Scenario,
    ref: ReferenceRegion | None,
    *,
    method: str,
    backend: str | None,
    finish: str,
    protocol: str,
    goals: int,
    seed: int,
    solve_options: dict,
    tol: float,
    local: bool = True,
    starts: int | None = None,
) -> tuple[list[PointRecord], float]:
    """Trace one outline and measure it; the records and the trace's wall time [s]."""
    t0 = time.perf_counter()
    outline = trace(
        sc,
        method=method,
        protocol=protocol,
        goals=goals,
        finish=FINISH_LABELS[finish],
        backend=backend,
        seed=seed,
        reference=ref,
        starts=starts,
        **solve_options,
    )
    wall = time.perf_counter() - t0
    measures = measure_points(outline.points, ref, sc, tol=tol, local=local)
    recs = [
        PointRecord.from_measures(sc.name, finish, bp, m) for bp, m in zip(outline.points, measures)
    ]
    return recs, wall


# --------------------------------------------------------------------------- effector / path
def _bounds(model: KinematicModel) -> list[tuple[float | None, float | None]]:
    return [
        (None if not np.isfinite(a) else float(a), None if not np.isfinite(b) else float(b))
        for a, b in zip(model.lower, model.upper)
    ]


def _task_reference(
    model: KinematicModel, task: Task, q0: np.ndarray, seed: int
) -> tuple[float, np.ndarray]:
    """Smallest task error over the box and a posture reaching it [task units], (n,) [rad].

    Seeded multi-start L-BFGS-B on ``½|e(θ)|²`` (``e`` the task error) with its exact
    gradient ``−Jᵀe``, from ``q0`` and :data:`EFFECTOR_STARTS` uniform starts (unlimited
    joints drawn in ``[−π, π]``); independent of qpcom's solvers.
    """
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    starts = [np.asarray(q0, float)] + [rng.uniform(lo, hi) for _ in range(EFFECTOR_STARTS)]
    bounds = _bounds(model)

    def fg(x: np.ndarray) -> tuple[float, np.ndarray]:
        e, J = task.evaluate(model, model.frames(x))
        return 0.5 * float(e @ e), -(J.T @ e)

    best, best_q = math.inf, starts[0]
    for x0 in starts:
        r = minimize(
            fg,
            x0,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 0.0, "gtol": 1e-15, "maxiter": 2000},
        )
        d = math.sqrt(2.0 * max(float(r.fun), 0.0))
        if d < best:
            best, best_q = d, np.asarray(r.x, dtype=float)
    return best, best_q


def _effector_records(
    sc: Scenario,
    runs: Sequence[tuple[str, str | None]],
    finishes: Sequence[str],
    seed: int,
    solve_options: dict,
    progress: Progress,
) -> list[EffectorRecord]:
    model = sc.model
    task = sc.tasks[0]
    dstar, q_best = _task_reference(model, task, sc.q0, seed)
    p_best = np.asarray(task.value(model, model.frames(q_best)), dtype=float)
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
            dist = float(np.linalg.norm(task.evaluate(model, fr)[0]))
            recs.append(
                EffectorRecord(
                    scenario=sc.name,
                    method=method,
                    backend=backend,
                    finish=flabel,
                    q=res.q,
                    point=np.asarray(task.value(model, fr), dtype=float),
                    target=np.asarray(task.target, dtype=float),
                    status=res.status.value,
                    steps=res.iterations,
                    seconds=res.seconds,
                    stationarity=stationarity(model, sc.tasks, res.q),
                    distance=dist,
                    reference_distance=dstar,
                    global_error=dist - dstar,
                    limits=limit_state_label(model.limit_state(res.q, LIMIT_ATOL), free=""),
                    limit_violation=limit_violation(model, res.q),
                    reference_q=q_best,
                    reference_point=p_best,
                )
            )
            progress.advance(f"{sc.name} {run_name(method, backend)} {flabel}")
    return recs


def _drive_raw(
    model: KinematicModel,
    tasks: list[Task],
    q: np.ndarray,
    goal: np.ndarray,
    method: str,
    backend: str | None,
    max_iters: int,
    reach_tol: float,
    opts: dict,
) -> tuple[np.ndarray, list[np.ndarray], int, int | None, float, str, list[int]]:
    """One-step raw solves from ``q`` (the raw driver is memoryless): the step-by-step path."""
    path = [model.com(q)]
    steps, reached, secs, status = 0, None, 0.0, "max_iters"
    passes: list[int] = []
    while steps < max_iters:
        r = solve(model, tasks, q, method=method, backend=backend, finish=None, max_iters=1, **opts)
        secs += r.seconds
        if r.iterations == 0:
            status = r.status.value
            break
        steps += 1
        passes += r.passes.tolist()
        moved = not np.array_equal(r.q, q)
        q = r.q
        path.append(model.com(q))
        if reached is None and np.linalg.norm(path[-1] - goal) <= reach_tol:
            reached = steps
        if not moved:
            status = "stalled"
            break
    return q, path, steps, reached, secs, status, passes


def _path_records(
    sc: Scenario,
    runs: Sequence[tuple[str, str | None]],
    finishes: Sequence[str],
    solve_options: dict,
    progress: Progress,
) -> list[PathRecord]:
    """Drive the CoM through ``sc.goals``; raw runs step one at a time to record the path."""
    model = sc.model
    reach_tol = REACH_RTOL * model.reach
    max_iters = int(solve_options.get("max_iters", DriverSettings().max_iters))
    opts = {k: v for k, v in solve_options.items() if k != "max_iters"}
    recs = []
    for method, backend in runs:
        for flabel in finishes:
            q = sc.q0.copy()
            for gi, g in enumerate(sc.goals):
                tasks = sc.with_com_goal(g)
                start = model.com(q)
                if FINISH_LABELS[flabel] is None:
                    q, path, steps, reached, secs, status, passes = _drive_raw(
                        model, tasks, q, g, method, backend, max_iters, reach_tol, opts
                    )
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
                    path = [start, model.com(q)]
                    reached = steps if np.linalg.norm(path[-1] - g) <= reach_tol else None
                P = np.array(path)
                straight = float(np.linalg.norm(P[-1] - P[0]))
                length = float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())
                recs.append(
                    PathRecord(
                        scenario=sc.name,
                        method=method,
                        backend=backend,
                        finish=flabel,
                        goal_index=gi,
                        goal=np.asarray(g, dtype=float),
                        start=start,
                        point=P[-1],
                        q=q.copy(),
                        status=status,
                        steps=steps,
                        steps_to_reach=reached,
                        error=float(np.linalg.norm(P[-1] - g)),
                        stationarity=stationarity(model, tasks, q),
                        passes_mean=float(np.mean(passes)) if passes else math.nan,
                        seconds=secs,
                        path_ratio=length / straight if flabel == "raw" and straight > 0 else None,
                        path=P,
                    )
                )
            progress.advance(f"{sc.name} {run_name(method, backend)} {flabel}")
    return recs


# --------------------------------------------------------------------------- entry
def compare(
    scenarios=None,
    methods=None,
    backends=None,
    protocols=None,
    goals: int = DEFAULT_GOALS,
    *,
    finishes: Sequence[str] = ("raw", "newton"),
    seed: int = 0,
    resolution: int | None = None,
    cache_dir=None,
    reference_options: dict | None = None,
    progress: IO[str] | None = None,
    solve_options: dict | None = None,
    jobs: int | None = None,
    starts: int | None = None,
) -> Comparison:
    """Run every method on every scenario and measure it (module docstring).

    Parameters
    ----------
    scenarios : sequence of str or Scenario, optional
        Default all of :data:`qpcom.scenarios.PLANAR_SCENARIOS`.
    methods : sequence of str, optional
        Names of :data:`qpcom.driver.METHODS`; default all.
    backends : sequence of str, optional
        QP back ends for ``method="qp"`` (one run each); default every installed fast path.
    protocols : sequence of str, optional
        Border protocols (``radial``, ``continuation``, ``concave``); default radial.
    goals : int
        K, border goals per outline (>= 3).
    finishes : sequence of str
        Subset of ``("raw", "newton")``.
    seed : int
        Seed of every random choice (goal placement, reference sampling).
    resolution, cache_dir, reference_options
        Passed to :func:`qpcom.region.reference.reference_region`
        (e.g. ``{"samples": 5000}``).
    progress : text stream, optional
        Where the progress bar goes (e.g. ``sys.stderr``).
    solve_options : dict, optional
        Extra keywords of :func:`qpcom.driver.solve` for every solve.
    jobs : int, optional
        Worker processes for the reference regions to build
        (:func:`qpcom.harness.references.reference_regions`; default one per free core).
    starts : int, optional
        Starts per border goal (:func:`qpcom.region.border.trace`'s ``starts``): the
        protocol's start and ``starts - 1`` seeded postures on the held manifold;
        default the trace's (2 for a held stack, else 1).

    Returns
    -------
    Comparison
    """
    t_start = time.perf_counter()
    scs = [
        s if isinstance(s, Scenario) else scenario(s)
        for s in _as_list(scenarios, DEFAULT_SCENARIOS, "scenario", list(SCENARIOS))
    ]
    for sc in scs:
        planar_model(sc, "compare")  # standing figures: qpcom.harness.spatial.compare_spatial
    meths = _as_list(methods, METHODS, "method", METHODS)
    fins = _as_list(finishes, tuple(FINISH_LABELS), "finish", list(FINISH_LABELS))
    protos = _as_list(protocols, DEFAULT_PROTOCOLS, "protocol", PROTOCOLS)
    goals = check_int("goals", goals, minimum=3)
    seed = check_int("seed", seed, minimum=0)
    if starts is not None:
        starts = check_int("starts", starts, minimum=1)
    if backends is None:
        bks = [b for b in qp_backends.installed_backends() if ":" not in b] if "qp" in meths else []
    else:
        bks = _check_backends(_as_list(backends, (), "backend", None))
        if "qp" not in meths:
            raise InvalidInputError(
                f"backend: only used with method 'qp', got backends {bks} with methods {meths}"
            )
    runs = _runs(meths, bks)
    opts = dict(solve_options or {})
    driver = {k: v for k, v in DriverSettings().as_dict().items() if k != "finish"} | opts

    kinds = [scenario_kind(sc) for sc in scs]
    total = sum(len(runs) * len(fins) * (len(protos) if k == "border" else 1) for k in kinds)
    cmp = Comparison(
        settings={
            "scenarios": [sc.name for sc in scs],
            "methods": meths,
            "backends": bks,
            "protocols": protos,
            "goals": goals,
            "finishes": fins,
            "seed": seed,
            "starts": starts,
            "resolution": resolution,
            "solve": driver,
        }
    )
    tolerances: dict[str, Any] = {
        "driver (qpcom.settings.DriverSettings)": driver,
        "stationary": STATIONARY_TOL,
        "success": f"global error <= max({SUCCESS_RTOL:g} x reach, reference accuracy)",
        "path goal reached": f"|G - g| <= {REACH_RTOL:g} x reach",
    }
    if bks:
        tolerances["QP presets"] = qp_backends.PRESETS
    regions = reference_regions(
        [sc for sc, kind in zip(scs, kinds) if kind == "border"],
        resolution=resolution,
        cache_dir=cache_dir,
        options=reference_options,
        stream=progress,
        jobs=jobs,
    )
    prog = Progress(total, progress)
    for sc, kind in zip(scs, kinds):
        cmp.scenarios[sc.name] = sc
        if kind == "effector":
            cmp.effector += _effector_records(sc, runs, fins, seed, opts, prog)
            continue
        if kind == "path":
            cmp.paths += _path_records(sc, runs, fins, opts, prog)
            continue
        built = regions[sc.name]
        ref: ReferenceRegion | None = None
        if isinstance(built, str):
            # No reference, no reference measures: the records say no-reference.
            cmp.notes.append(f"reference region of {sc.name} failed: {built}")
            if progress is not None:
                progress.write(f"qpcom compare: {cmp.notes[-1]}\n")
        else:
            ref = built
        cmp.references[sc.name] = ref
        tol = success_tolerance(sc.model, ref)
        tolerances[f"success tolerance {sc.name}"] = tol
        for method, backend in runs:
            for flabel in fins:
                for proto in protos:
                    recs, wall = _border_records(
                        sc,
                        ref,
                        method=method,
                        backend=backend,
                        finish=flabel,
                        protocol=proto,
                        goals=goals,
                        seed=seed,
                        solve_options=opts,
                        tol=tol,
                        starts=starts,
                    )
                    if recs:
                        cmp.outlines.append(OutlineSummary.from_records(recs, ref, wall, tol))
                    cmp.points += recs
                    prog.advance(f"{sc.name} {run_name(method, backend)} {flabel} {proto}")
        if sc.name in INNER_BORDER_SCENARIOS and "concave" not in protos and ref is not None:
            cmp.figure_points += _inner_border(sc, ref, runs, goals, seed, opts, tol)
    cmp.claims = claims(cmp)
    cmp.environment = environment(tolerances)
    cmp.seconds = time.perf_counter() - t_start
    return cmp


def _inner_border(
    sc: Scenario,
    ref: ReferenceRegion,
    runs: Sequence[tuple[str, str | None]],
    goals: int,
    seed: int,
    opts: dict,
    tol: float,
) -> list[PointRecord]:
    """Trace the concave protocol's doubly-curved half, finished, by the preferred method."""
    method, backend = _preferred(runs)
    recs, _ = _border_records(
        sc,
        ref,
        method=method,
        backend=backend,
        finish="newton",
        protocol="concave",
        goals=2 * goals,
        seed=seed,
        solve_options=opts,
        tol=tol,
        local=False,
    )
    return [r for r in recs if r.start == "doubly-curved"]


def _preferred(runs: Sequence[tuple[str, str | None]]) -> tuple[str, str | None]:
    for m in PREFERRED_METHODS:
        for run in runs:
            if run[0] == m:
                return run
    return runs[0]
