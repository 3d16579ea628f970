"""Pink beside qpcom on the standing figures: converged ground points and step times.

Issue 13 item 8. For each standing scenario (``talos-standing``, and ``human-standing``
where it exists), the same ground goals for every solver: ``--goals`` (16) on a circle of
``--radius`` (1 m, outside the reachable region) and ``--inside`` (8) on a circle of
``--inside-radius`` (0.1 m, reachable) around the start CoM's ground projection, at the
angles ``2π (i + ½ + φ) / k`` of :func:`qpcom.region.border.radial_goals`
(``φ = DEFAULT_PHASE``).

qpcom: ``qpcom.solve(sc.model, sc.with_com_goal(g), sc.q0, method, **sc.solve_options)``
for ``cic-active`` and ``qp`` with the DAQP and ProxSuite back ends (the default finish: the
converged points), and once more with ``finish=None`` (the raw first-order steps, timed
by ``SolveResult.step_seconds``).

Pink (``pink.solve_ik`` on the same ``pinocchio.Model``): one ``pink.tasks.FrameTask``
per held frame of the scenario, cost ``PINK_SOLE_COST`` on position and orientation, a
``pink.tasks.ComTask`` with the cost vector ``(1, 1, 0)`` (the goal on x, y; z free) and
Levenberg-Marquardt damping ``PINK_LM_DAMPING``, ``pink.limits.ConfigurationLimit``;
``dt = 1`` (``v`` is the displacement of one step), integrated with
``configuration.integrate_inplace(v, dt)`` until ``|v| ≤ PINK_VTOL`` or ``--pink-steps``
steps. Two ways of holding the soles: ``soft`` (the frame tasks in the cost, Pink's usual
use) and ``hard`` (the same tasks passed as ``constraints=``, Pink's equality
constraints). Back ends ``daqp`` and ``proxqp`` (qpsolvers' name of ProxSuite), with
their default settings.

Measured per goal: the reached CoM ``x, y``; the distance between Pink's and qpcom's
(``cic-active``) reached CoM; the held frames' drift ``max |log6(M⁻¹ M*)|`` [m, rad] (the
error of qpcom's :class:`~qpcom.tasks.FrameTask`, the same measure for every solver); the
joints at a limit; the largest excursion out of the joint box; the steps. Per step:
the median time of one Pink step (``solve_ik``, which builds and solves the QP, plus
``integrate_inplace``, which updates the kinematics the next step reads) and of one raw
qpcom step, all measured in the same run, goal after goal, and their ratios.

Run::

    python comparisons/peers_spatial.py --markdown comparisons/results/peers_spatial.md

Needs the optional ``peers`` extra (``pip install -e ".[peers]"``) and
``example-robot-data`` (the ``robots`` extra); without them it prints why and exits 0.
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import logging
import os
import platform
import subprocess
import time
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

import qpcom
from qpcom.errors import InvalidInputError, OptionalDependencyError, QpcomError, UnknownNameError
from qpcom.optimality import LIMIT_ATOL
from qpcom.region.border import DEFAULT_PHASE
from qpcom.robot import RobotModel
from qpcom.tasks import FrameTask, TaskGroup

SCENARIOS = ("talos-standing", "human-standing")
"""The standing scenarios compared (those that exist in this checkout)."""
ROUTES: tuple[tuple[str, str | None, str | None], ...] = (
    ("cic-active", None, None),
    ("qp", "daqp", None),
    ("qp", "proxsuite", None),
    ("qp", "daqp", "weighted"),
)
"""qpcom's routes: (method, QP back end, QP formulation; ``None``: the default, prioritized).
The weighted formulation poses the problem Pink poses (one QP, the levels weighted), so its
raw step is the like-for-like step beside Pink's."""
PINK_SOLVERS = {"daqp": "daqp", "proxsuite": "proxqp"}
"""Pink's back ends, qpcom's name to qpsolvers' name."""
PINK_HOLDS = ("soft", "hard")
"""How Pink holds the soles: frame tasks in the cost, or as equality constraints."""
PINK_SOLE_COST = {"daqp": 1e4, "proxsuite": 1e2}
"""Cost of a held frame's position [cost/m] and orientation [cost/rad] errors in Pink, per
back end: ProxQP with its qpsolvers defaults fails (``NoSolutionFound``) or takes tens of
milliseconds per step on the ill-conditioned Hessian of the larger costs."""
PINK_COM_COST = (1.0, 1.0, 0.0)
"""Cost vector of Pink's CoM task [cost/m]: the goal on x, y, none on z."""
PINK_LM_DAMPING = 1.0
"""Levenberg-Marquardt damping of Pink's CoM task (``mu = lm · |W e|²``, unitless)."""
PINK_DAMPING = 1e-8
"""Pink's Tikhonov damping of the whole step [cost²]."""
PINK_STEPS = 2000
"""Step budget of a Pink run."""
PINK_VTOL = 1e-8
"""Pink has converged when its step ``|v dt|₂`` is at most this [m, rad]."""
PINK_LIMIT_ATOL = 1e-6
"""A joint of a Pink end posture within this of a limit is at it [rad or m]: Pink's
configuration limit (gain ½) approaches a bound geometrically, never exactly."""
GOAL_GAP = 1e-6
"""Two CoM's distances to a goal differ when they differ by more than this [m]."""
NEAR = 1e-4
"""Distance of Pink's CoM to qpcom's converged point at which Pink is "near" it [m]."""
RADIUS = 1.0
"""Radius of the outside goals around the start CoM [m] (SPEC section 8)."""
INSIDE_RADIUS = 0.1
"""Radius of the inside goals around the start CoM [m]."""


def missing_peers() -> str | None:
    """Return why the comparison cannot run (a missing package), or ``None``."""
    for module, dist in (("pink", "pin-pink"), ("pinocchio", "pin")):
        try:
            importlib.import_module(module)
        except ImportError:
            return f"{module} is not installed (pip install -e '.[peers]', package {dist!r})"
    return None


def pink_has_constraints() -> bool:
    """Whether the installed Pink's ``solve_ik`` takes equality ``constraints``."""
    import pink

    return "constraints" in inspect.signature(pink.solve_ik).parameters


def package_version(dist: str) -> str:
    """Installed version of a distribution, or ``"not installed"``."""
    try:
        return version(dist)
    except PackageNotFoundError:
        return "not installed"


def goals_around(c0: np.ndarray, k: int, radius: float) -> np.ndarray:
    """Return ``k`` goals (k, 2) [m] on a circle of ``radius`` around ``c0`` (2,)."""
    a = 2 * np.pi * (np.arange(k) + 0.5 + DEFAULT_PHASE) / k
    return c0 + radius * np.column_stack((np.cos(a), np.sin(a)))


def held_frames(sc: qpcom.Scenario) -> list[FrameTask]:
    """Return the scenario's held frame tasks (the members of its groups too)."""
    out: list[FrameTask] = []
    for t in sc.tasks:
        for m in t.tasks if isinstance(t, TaskGroup) else (t,):
            if isinstance(m, FrameTask):
                out.append(m)
    return out


def robot(sc: qpcom.Scenario) -> RobotModel:
    """Return the scenario's spatial model (raises for a planar one)."""
    if not isinstance(sc.model, RobotModel):
        raise InvalidInputError(
            f"scenario: expected a standing (spatial) scenario, got {sc.name!r} with a "
            f"{type(sc.model).__name__}"
        )
    return sc.model


@dataclass
class Point:
    """The end of one solver's run on one goal.

    Attributes
    ----------
    com : (2,) reached CoM on the ground [m].
    steps : steps taken.
    converged : qpcom: ``SolveResult.converged``; Pink: ``|v dt| ≤ PINK_VTOL``.
    drift : largest held-frame error at the end, ``max |log6(M⁻¹ M*)|`` [m, rad].
    outside : largest excursion of a joint out of its box [rad or m] (0 inside).
    limits : names of the joints at a limit (``LIMIT_ATOL`` for qpcom,
        ``PINK_LIMIT_ATOL`` for Pink).
    seconds : wall time of the run [s].
    steps_seconds : time of each step [s]; ``solve_seconds`` Pink's ``solve_ik`` alone.
    failed : why the run stopped early (an exception), or ``""``.
    last_step : Pink: ``|v dt|₂`` of the last step [m, rad]; NaN for qpcom.
    near_step : Pink: the first step after which the CoM is within :data:`NEAR` of
        ``ref_com`` (qpcom's converged point), 0 if never; ``near_seconds`` the summed step
        times up to it [s].
    """

    com: np.ndarray
    steps: int
    converged: bool
    drift: float
    outside: float
    limits: frozenset
    seconds: float
    step_seconds: list = field(default_factory=list)
    solve_seconds: list = field(default_factory=list)
    failed: str = ""
    last_step: float = float("nan")
    near_step: int = 0
    near_seconds: float = float("nan")


def measure(
    sc: qpcom.Scenario, q: np.ndarray, atol: float
) -> tuple[np.ndarray, float, float, frozenset]:
    """CoM (2,), held drift, box excursion and joints at a limit of a configuration ``q``."""
    m = robot(sc)
    x = m.check_posture(q)
    fr = m.frames(x)
    drift = max(float(np.abs(t.error(m, fr)).max()) for t in held_frames(sc))
    outside = float(max(0.0, np.max(m.lower - x), np.max(x - m.upper)))
    at = np.flatnonzero((x <= m.lower + atol) | (x >= m.upper - atol))
    return m.com(x)[:2].copy(), drift, outside, frozenset(m.names[i] for i in at)


def run_qpcom(
    sc: qpcom.Scenario,
    goal: np.ndarray,
    method: str,
    backend: str | None,
    raw: bool,
    raw_iters: int | None = None,
    formulation: str | None = None,
) -> Point:
    """Solve one goal with one qpcom route (``raw``: ``finish=None``, ``raw_iters`` steps at most)."""
    opts: dict[str, Any] = dict(sc.solve_options)
    if backend is not None:
        opts["backend"] = backend
    if formulation is not None:
        opts["formulation"] = formulation
    if raw:
        opts["finish"] = None
        if raw_iters is not None:
            opts["max_iters"] = raw_iters
    t0 = time.perf_counter()
    try:
        r = qpcom.solve(sc.model, sc.with_com_goal(goal), sc.q0, method, **opts)
    except QpcomError as e:
        nan = np.full(2, np.nan)
        return Point(nan, 0, False, np.nan, np.nan, frozenset(), 0.0, failed=repr(e))
    seconds = time.perf_counter() - t0
    com, drift, outside, limits = measure(sc, r.q, LIMIT_ATOL)
    return Point(
        com, r.iterations, r.converged, drift, outside, limits, seconds, list(r.step_seconds)
    )


class PinkProblem:
    """Pink's view of a standing scenario: its model, held frame tasks and CoM task.

    Parameters
    ----------
    sc : the scenario (a :class:`~qpcom.robot.RobotModel` with held frames).
    sole_cost, lm_damping : as :data:`PINK_SOLE_COST`, :data:`PINK_LM_DAMPING`.
    """

    def __init__(self, sc: qpcom.Scenario, sole_cost: float, lm_damping: float):
        import pinocchio as pin
        from pink.limits import ConfigurationLimit
        from pink.tasks import ComTask
        from pink.tasks import FrameTask as PinkFrameTask

        self.sc = sc
        self.model = pin.Model(robot(sc).model)
        self.data = self.model.createData()
        self.track = self.model.createData()  # the CoM after each step, outside Pink's data
        self.feet = []
        for t in held_frames(sc):
            if t.position_only:
                target = pin.SE3(np.eye(3), np.asarray(t.target, dtype=float))
                task = PinkFrameTask(t.frame, float(sole_cost), 0.0)
            else:
                target = pin.SE3(t.target[:3, :3].copy(), t.target[:3, 3].copy())
                task = PinkFrameTask(t.frame, float(sole_cost), float(sole_cost))
            task.set_target(target)
            self.feet.append(task)
        self.com = ComTask(cost=np.array(PINK_COM_COST), lm_damping=float(lm_damping))
        self.limit = ConfigurationLimit(self.model)
        self.z0 = float(sc.model.com(sc.q0)[2])

    def run(
        self,
        goal: np.ndarray,
        solver: str,
        hold: str,
        steps: int,
        damping: float,
        ref_com: np.ndarray | None = None,
    ) -> Point:
        """Drive Pink toward ``goal`` (2,) from the scenario's start.

        With ``ref_com`` (2,) the CoM is also computed after every step (on separate
        data, outside the timed part) to find when it comes within :data:`NEAR` of it.
        """
        import pink
        import pinocchio as pin
        from pink.exceptions import NoSolutionFound

        self.com.set_target(np.array([goal[0], goal[1], self.z0]))
        conf = pink.Configuration(self.model, self.data, self.sc.q0.copy())
        tasks = [self.com] if hold == "hard" else [*self.feet, self.com]
        constraints = self.feet if hold == "hard" else None
        step_s: list[float] = []
        solve_s: list[float] = []
        converged, failed, k = False, "", 0
        last, near_step, near_seconds = float("nan"), 0, float("nan")
        perf = time.perf_counter
        t_start = perf()
        while k < steps:
            t0 = perf()
            try:
                v = pink.solve_ik(
                    conf,
                    tasks,
                    1.0,
                    solver=solver,
                    damping=damping,
                    limits=[self.limit],
                    constraints=constraints,
                    safety_break=False,
                )
            except NoSolutionFound:
                failed = "NoSolutionFound"
                break
            t1 = perf()
            conf.integrate_inplace(v, 1.0)
            t2 = perf()
            k += 1
            solve_s.append(t1 - t0)
            step_s.append(t2 - t0)
            last = float(np.linalg.norm(v))
            if ref_com is not None and not near_step:
                c = pin.centerOfMass(self.model, self.track, conf.q)
                if float(np.hypot(c[0] - ref_com[0], c[1] - ref_com[1])) <= NEAR:
                    near_step, near_seconds = k, float(np.sum(step_s))
            if last <= PINK_VTOL:
                converged = True
                break
        seconds = perf() - t_start
        com, drift, outside, limits = measure(self.sc, np.array(conf.q), PINK_LIMIT_ATOL)
        return Point(
            com,
            k,
            converged,
            drift,
            outside,
            limits,
            seconds,
            step_s,
            solve_s,
            failed,
            last,
            near_step,
            near_seconds,
        )


def route_name(method: str, backend: str | None, formulation: str | None = None) -> str:
    """``cic-active``, ``qp (daqp)`` or ``qp (daqp, weighted)``."""
    if backend is None:
        return method
    return (
        f"{method} ({backend})" if formulation is None else f"{method} ({backend}, {formulation})"
    )


def pink_name(solver: str, hold: str) -> str:
    """``Pink + daqp (soft)``."""
    return f"Pink + {solver} ({hold})"


def compare_scenario(sc: qpcom.Scenario, args: argparse.Namespace) -> dict:
    """Run every solver on every goal of ``sc``, interleaved goal by goal."""
    c0 = sc.model.com(sc.q0)[:2]
    goals = [("out", g) for g in goals_around(c0, args.goals, args.radius)]
    goals += [("in", g) for g in goals_around(c0, args.inside, args.inside_radius)]
    costs = {"daqp": args.sole_cost_daqp, "proxsuite": args.sole_cost_proxsuite}
    problems = {s: PinkProblem(sc, costs[s], args.lm_damping) for s in args.pink_solvers}
    names = [route_name(*route) for route in ROUTES]
    pinks = [(s, h) for h in args.holds for s in args.pink_solvers]
    converged: dict[str, list[Point]] = {n: [] for n in names}
    raw: dict[str, list[Point]] = {n: [] for n in names}
    pink_pts: dict[str, list[Point]] = {pink_name(s, h): [] for s, h in pinks}
    for kind, g in goals:
        for (method, backend, form), n in zip(ROUTES, names):
            converged[n].append(run_qpcom(sc, g, method, backend, False, None, form))
            raw[n].append(run_qpcom(sc, g, method, backend, True, args.raw_iters, form))
        ref = converged[names[0]][-1].com
        for s, h in pinks:
            pink_pts[pink_name(s, h)].append(
                problems[s].run(g, PINK_SOLVERS[s], h, args.pink_steps, args.damping, ref)
            )
        print(f"  {sc.name}: goal {kind} {np.round(g, 3)} done", flush=True)
    return {
        "scenario": sc,
        "c0": c0,
        "goals": goals,
        "converged": converged,
        "raw": raw,
        "pink": pink_pts,
    }


# ---------------------------------------------------------------- report
def summary(
    pts: list[Point], ref: list[Point], goals: list[np.ndarray], idx: list[int]
) -> list[str]:
    """Cells of one solver over the goals ``idx``.

    Converged, steps, time, distance to ``ref``'s CoM, drift, box excursion, same limits as
    ``ref``, and how often the CoM ends nearer / farther from the goal than ``ref``'s (by
    more than :data:`GOAL_GAP`).
    """
    if not idx:
        return ["–"] * 8
    sel = [pts[i] for i in idx]
    dist = [float(np.linalg.norm(pts[i].com - ref[i].com)) for i in idx]
    goal = goals
    gap = [
        float(np.linalg.norm(pts[i].com - goal[i]) - np.linalg.norm(ref[i].com - goal[i]))
        for i in idx
    ]
    return [
        f"{sum(p.converged for p in sel)}/{len(sel)}",
        f"{np.median([p.steps for p in sel]):.0f}",
        f"{np.median([p.seconds for p in sel]):.3f}",
        fmt(float(np.median(dist))),
        fmt(max(p.drift for p in sel)),
        fmt(max(p.outside for p in sel), ".0e"),
        f"{sum(pts[i].limits == ref[i].limits for i in idx)}/{len(idx)}",
        f"{sum(d < -GOAL_GAP for d in gap)}, {sum(d > GOAL_GAP for d in gap)}",
    ]


def fmt(x: float, spec: str = ".1e") -> str:
    """Format a number, or ``–`` for NaN."""
    return "–" if not np.isfinite(x) else format(x, spec)


def median_us(points: list[Point], attr: str = "step_seconds", q: float = 50) -> float:
    """Return the ``q``-th percentile (default the median) over every step of ``points`` [µs]."""
    t = [s for p in points for s in getattr(p, attr)]
    return float(np.percentile(t, q)) * 1e6 if t else float("nan")


def checkout() -> str:
    """Return the git commit of this checkout, and whether ``qpcom/`` has uncommitted edits."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "qpcom"],
            cwd=root,
            capture_output=True,
            text=True,
        ).stdout.strip()
    except OSError:
        return "not a git checkout"
    if not head:
        return "not a git checkout"
    return f"commit {head}" + (" with uncommitted edits in qpcom/" if dirty else "")


def header(args: argparse.Namespace) -> list[str]:
    """Versions, machine and settings."""
    import pinocchio as pin

    dists = ("pin", "pin-pink", "daqp", "proxsuite", "qpsolvers", "numpy", "example-robot-data")
    cpu = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    return [
        "# Pink beside qpcom on the standing figures (issue 13 item 8)",
        "",
        "Generated by `python comparisons/peers_spatial.py --markdown "
        "comparisons/results/peers_spatial.md` (the options below are the defaults).",
        "",
        f"- versions: qpcom {qpcom.__version__} ({checkout()}), Python {platform.python_version()}, "
        f"pinocchio {pin.__version__}, " + ", ".join(f"{d} {package_version(d)}" for d in dists),
        f"- machine: {platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} cores "
        f"(shared), load average {load} at start; one BLAS thread (threadpoolctl)",
        f"- goals: {args.goals} on a circle of {args.radius} m (outside the region) and "
        f"{args.inside} of {args.inside_radius} m (inside) around the start CoM, angles "
        f"2π(i + ½ + {DEFAULT_PHASE})/k",
        "- qpcom: `qpcom.solve(sc.model, sc.with_com_goal(g), sc.q0, method, "
        "**sc.solve_options)` (the scenario's options, the driver's defaults otherwise: the "
        "stack SQP finish), and once more with `finish=None` for the raw step times",
        f"- Pink: `solve_ik(configuration, tasks, dt=1, solver, damping={args.damping:g}, "
        "limits=[ConfigurationLimit(model)], safety_break=False)`, `integrate_inplace(v, 1)`; "
        f"`FrameTask(frame, c, c)` per held frame, sole cost c = {args.sole_cost_daqp:g} with "
        f"daqp, {args.sole_cost_proxsuite:g} with proxqp (ProxQP with its defaults fails or "
        "takes tens of ms per step at 1e3 and 1e4: an ill-conditioned Hessian), "
        f"`ComTask(cost={list(PINK_COM_COST)}, lm_damping={args.lm_damping:g})` with the "
        "start CoM height as its z target (cost 0); soft: the frame tasks in the cost, hard: "
        "passed as `constraints=`; back ends with their qpsolvers defaults; stop at "
        f"`|v dt| ≤ {PINK_VTOL:g}` or {args.pink_steps} steps",
        f"- at a limit: within {LIMIT_ATOL:g} (qpcom) or {PINK_LIMIT_ATOL:g} (Pink, whose "
        "configuration limit approaches a bound by halves)",
        "- drift: the largest held-frame error `max |log6(M⁻¹ M*)|` [m, rad] at the end, "
        "measured with qpcom's FrameTask on every solver's end posture",
        "",
    ]


def report(res: dict) -> list[str]:
    """Markdown tables of one scenario."""
    sc, goals = res["scenario"], res["goals"]
    ref = res["converged"]["cic-active"]
    lines = [
        f"## {sc.name}",
        "",
        f"{sc.model!r}; start CoM {np.round(res['c0'], 4).tolist()} m.",
        "",
    ]

    # Per step.
    base_name = next((n for n in res["pink"] if "daqp" in n), next(iter(res["pink"])))
    base = median_us(res["pink"][base_name])
    lines += [
        "### Time of one step (over every step of every goal, same run)",
        "",
        f"| solver | steps timed | median step [µs] | 10th percentile [µs] | of which "
        f"solve_ik, median [µs] | median / {base_name}'s |",
        "|---|---|---|---|---|---|",
    ]
    rows = [(n, pts, True) for n, pts in res["pink"].items()]
    rows += [(f"qpcom {n}, raw step (`finish=None`)", pts, False) for n, pts in res["raw"].items()]
    rows += [
        (f"qpcom {n}, default finish (SQP steps)", pts, False)
        for n, pts in res["converged"].items()
    ]
    for n, pts, pink in rows:
        t = median_us(pts)
        solve = f"{median_us(pts, 'solve_seconds'):.0f}" if pink else "–"
        lines.append(
            f"| {n} | {sum(len(p.step_seconds) for p in pts)} | {t:.0f} | "
            f"{median_us(pts, q=10):.0f} | {solve} | {t / base:.2f} |"
        )
    target = {n: median_us(res["raw"][n]) for n in ("cic-active", "qp (daqp)")}
    met = all(t <= base for t in target.values())
    lines += [
        "",
        "Pink's step is `solve_ik` (its QP built and solved) plus `integrate_inplace` (the "
        "kinematics of the next step); qpcom's is one iteration of `qpcom.solve` "
        "(`SolveResult.step_seconds`: its Jacobians, convergence test, step, safeguard and "
        "next errors).",
        "",
        f"Issue target (cic-active and qp/DAQP raw step at most {base_name}'s): "
        + ", ".join(f"{n} {t:.0f} µs" for n, t in target.items())
        + f" against {base:.0f} µs: **{'met' if met else 'not met'}**.",
        "",
    ]
    like = "qp (daqp, weighted)"
    if like in res["raw"]:
        t = median_us(res["raw"][like])
        lines += [
            f"The like-for-like step, qpcom's {like} raw step (one QP weighing the levels, "
            f"the problem Pink poses): {t:.0f} µs, {t / base:.2f} x {base_name}'s. The "
            "prioritized routes solve one QP per level, each in the null space of the "
            "levels above (an SVD per level) and certified.",
            "",
        ]

    # Per solver.
    lines += [
        "### Per solver (outside goals / inside goals)",
        "",
        "| solver | converged | median steps | median s / goal | median distance to "
        "qpcom cic-active [m] | worst drift [m, rad] | worst box excursion | same limits as "
        f"cic-active | nearer, farther from the goal than cic-active (by > {GOAL_GAP:g} m) | "
        "failed |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    solvers = [(f"qpcom {n}", pts) for n, pts in res["converged"].items()]
    solvers += [(f"qpcom {n}, raw", pts) for n, pts in res["raw"].items()]
    solvers += list(res["pink"].items())
    kinds = [k for k, _ in goals]
    for name, pts in solvers:
        per_kind = [
            summary(pts, ref, [g for _, g in goals], [i for i, k in enumerate(kinds) if k == kind])
            for kind in ("out", "in")
        ]
        cells = [" / ".join(col) for col in zip(*per_kind)]
        failed = sum(bool(p.failed) for p in pts)
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {failed} |")
    lines += [
        "",
        "The three qpcom routes end on the same points: on a stack the default finish (the "
        "stack SQP) takes every step from the first one on, so the method only matters for "
        "the raw steps.",
        "",
        f"### Pink's approach to qpcom's point (within {NEAR:g} m of cic-active's CoM)",
        "",
        "| solver | goals where Pink came that near (out / in) | median steps to it (out) | "
        "median step time to it (out) [s] | median last `|v dt|` (out) |",
        "|---|---|---|---|---|",
    ]
    out_idx = [i for i, k in enumerate(kinds) if k == "out"]
    for name, pts in res["pink"].items():
        near = [pts[i] for i in out_idx if pts[i].near_step]
        counts = [
            f"{sum(bool(pts[i].near_step) for i, k in enumerate(kinds) if k == kind)}"
            f"/{kinds.count(kind)}"
            for kind in ("out", "in")
        ]
        steps = fmt(float(np.median([p.near_step for p in near])), ".0f") if near else "–"
        secs = fmt(float(np.median([p.near_seconds for p in near])), ".3f") if near else "–"
        last = [pts[i].last_step for i in out_idx]
        lines.append(
            f"| {name} | {' / '.join(counts)} | {steps} | {secs} | "
            f"{fmt(float(np.median(last)) if last else float('nan'))} |"
        )
    cic = [ref[i].seconds for i in out_idx]
    if cic:
        lines += [
            "",
            f"For scale: qpcom cic-active's whole solve, median over the outside goals: "
            f"{np.median(cic):.3f} s (converged, soles held to rounding).",
        ]
    lines.append("")

    # Per goal.
    pink_names = list(res["pink"])
    lines += [
        "### Per goal: reached CoM (qpcom cic-active) and each Pink run",
        "",
        "Cells of the Pink columns: distance of Pink's reached CoM to cic-active's [m] / held "
        "drift [m, rad] / steps (`*` = converged, `!` = failed) / last `|v dt|` / joints at a "
        "limit (`=` the same set as cic-active's).",
        "",
        "| goal | kind | cic-active CoM xy [m] | steps | limits | |qp daqp − cic|, |qp proxsuite − cic| [m] | "
        + " | ".join(pink_names)
        + " |",
        "|---|---|---|---|---|---|" + "---|" * len(pink_names),
    ]
    for i, (kind, g) in enumerate(goals):
        r = ref[i]
        qp = [
            fmt(float(np.linalg.norm(res["converged"][n][i].com - r.com)))
            for n in ("qp (daqp)", "qp (proxsuite)")
        ]
        cells = []
        for n in pink_names:
            p = res["pink"][n][i]
            mark = "!" if p.failed else ("*" if p.converged else "")
            cells.append(
                f"{fmt(float(np.linalg.norm(p.com - r.com)))} / {fmt(p.drift)} / {p.steps}{mark}"
                f" / {fmt(p.last_step, '.0e')} / {len(p.limits)}{'=' if p.limits == r.limits else ''}"
            )
        lines.append(
            f"| {np.round(g, 3).tolist()} | {kind} | {np.round(r.com, 5).tolist()} | "
            f"{r.steps}{'' if r.converged else ' (not converged)'} | {len(r.limits)} | "
            f"{', '.join(qp)} | " + " | ".join(cells) + " |"
        )
    lines.append("")
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; print it and optionally write it as markdown."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--goals", type=int, default=16, help="outside goals")
    ap.add_argument("--inside", type=int, default=8, help="inside goals")
    ap.add_argument("--radius", type=float, default=RADIUS)
    ap.add_argument("--inside-radius", type=float, default=INSIDE_RADIUS)
    ap.add_argument("--raw-iters", type=int, default=None, help="step budget of the raw qpcom runs")
    ap.add_argument("--pink-steps", type=int, default=PINK_STEPS)
    ap.add_argument(
        "--pink-solvers", nargs="+", default=list(PINK_SOLVERS), choices=list(PINK_SOLVERS)
    )
    ap.add_argument("--holds", nargs="+", default=list(PINK_HOLDS), choices=list(PINK_HOLDS))
    ap.add_argument("--sole-cost-daqp", type=float, default=PINK_SOLE_COST["daqp"])
    ap.add_argument("--sole-cost-proxsuite", type=float, default=PINK_SOLE_COST["proxsuite"])
    ap.add_argument("--lm-damping", type=float, default=PINK_LM_DAMPING)
    ap.add_argument("--damping", type=float, default=PINK_DAMPING, help="Pink's Tikhonov damping")
    ap.add_argument("--markdown", type=Path, default=None, help="also write the report here")
    args = ap.parse_args(argv)

    why = missing_peers()
    if why is not None:
        print(f"peers_spatial: skipped: {why}")
        return 0
    scenarios = []
    for name in args.scenarios:
        try:
            scenarios.append(qpcom.scenario(name))
        except UnknownNameError:
            print(f"peers_spatial: no scenario {name!r} in this checkout: left out")
        except OptionalDependencyError as e:
            print(f"peers_spatial: skipped: {e}")
            return 0
    logging.getLogger().setLevel(logging.ERROR)  # Pink warns at every limit it touches
    if "hard" in args.holds and not pink_has_constraints():
        print("peers_spatial: this Pink's solve_ik takes no constraints: soft soles only")
        args.holds = [h for h in args.holds if h != "hard"] or ["soft"]
    lines = header(args)
    with threadpool_limits(limits=1):
        for sc in scenarios:
            lines += report(compare_scenario(sc, args))
    end = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    lines += [f"Load average at the end of the run: {end} (2 cores, shared).", ""]
    text = "\n".join(lines)
    print(text)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
