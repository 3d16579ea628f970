"""arm20-fixed-end: the SQP finish for stacks (qpcom.methods.sqp) against the raw methods.

From the scenario's start and from SPEC section 4's start, seeded CoM goals far (radial),
near (within 0.03 of the start's CoM) and in the region's concavities. Each goal is
solved by every route raw (``qpcom.solve(..., finish=None)``, the scenario's options) and
by the finish loop (:func:`qpcom.methods.sqp.finish_loop`, one raw step of the same
method where the SQP step returns None). Measured on the final posture: the stack
stationarity of SPEC section 7 (``qpcom.optimality.stationarity_levels``), the held
tip's drift ``|e_1|``, steps, wall time, and the global error against the independent
reference region (``|G - g| - d*(g)`` within ``qpcom.region.metrics.success_tolerance``).

Run: ``python comparisons/bench_stacks.py [--far 16 --near 12 --concave 12]``; prints a
markdown table and writes comparisons/results/bench_stacks.md.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import platform
import pstats
import time
import warnings
from pathlib import Path

import numpy as np

import qpcom
from qpcom.batch import solve_batch
from qpcom.methods import sqp
from qpcom.methods.qp.backends import versions
from qpcom.optimality import stationarity_levels
from qpcom.region.border import concave_goals, radial_goals
from qpcom.region.metrics import success_tolerance
from qpcom.region.reference import reference_region
from qpcom.scenarios import SPEC_FIXED_END_Q0_DEG, arm20_fixed_end
from qpcom.settings import DriverSettings

warnings.simplefilter("ignore")

ROUTES: tuple[tuple[str, dict[str, str]], ...] = (
    ("cic-active", {}),
    ("qp", {"backend": "proxsuite"}),
    ("qp", {"backend": "daqp"}),
)
STATIONARY = 1e-9


def goal_sets(sc, reference, far: int, near: int, concave: int, seed: int):
    """Far, near and concave goals (kind, goal) of one start."""
    rng = np.random.default_rng(seed)
    c0 = sc.model.com(sc.q0)
    ang = rng.uniform(0, 2 * np.pi, near)
    rad = 0.03 * np.sqrt(rng.uniform(0, 1, near))
    out = [("far", g) for g in radial_goals(sc, far, seed=seed)]
    out += [("near", c0 + r * np.array([np.cos(a), np.sin(a)])) for a, r in zip(ang, rad)]
    if reference is not None:
        out += [("concave", g) for g in concave_goals(reference, concave, seed=seed)]
    return out


def measure(sc, tasks, q, steps, seconds, reference, tol_global):
    m = sc.model
    fr = m.frames(q)
    errors = [t.error(m, fr) for t in tasks]
    jacobians = [t.jacobian(m, fr) for t in tasks]
    stat = max(stationarity_levels(jacobians, errors, q, m.lower, m.upper))
    goal = tasks[1].target
    glob = math.nan
    if reference is not None:
        glob = float(np.linalg.norm(errors[1])) - float(reference.distance(goal[None])[0])
    return {
        "stationarity": stat,
        "drift": float(np.linalg.norm(errors[0])),
        "steps": steps,
        "seconds": seconds,
        "global": glob <= tol_global if reference is not None else math.nan,
        "inside": bool(np.all(m.lower <= q) and np.all(q <= m.upper)),
    }


def run_route(sc, tasks, method, qp, finish, max_iters):
    m = sc.model
    t0 = time.perf_counter()
    if finish is None:
        res = qpcom.solve(m, tasks, sc.q0, method, finish=None, max_iters=max_iters,
                          **sc.solve_options, **qp)  # fmt: skip
        return res.q, res.iterations, time.perf_counter() - t0

    def fallback(q):
        return qpcom.solve(m, tasks, q, method, finish=None, max_iters=1, **sc.solve_options,
                           **qp).q  # fmt: skip

    q, info = sqp.finish_loop(m, tasks, sc.q0, fallback, tol=DriverSettings().tol,
                              max_iters=max_iters)  # fmt: skip
    return q, info["steps"], time.perf_counter() - t0


def pct(x: float) -> str:
    """Return a share as a percentage, or a dash where it was not measured."""
    return "–" if math.isnan(x) else f"{100 * x:.0f} %"


def summary(rows):
    st = np.array([r["stationarity"] for r in rows])
    return {
        "stationary": float(np.mean(st <= STATIONARY)),
        "drift": max(r["drift"] for r in rows),
        "steps": float(np.median([r["steps"] for r in rows])),
        "seconds": float(np.mean([r["seconds"] for r in rows])),
        "global": float(np.mean([r["global"] for r in rows])),
        "inside": all(r["inside"] for r in rows),
    }


def step_cost(goals: int, repeats: int = 3) -> list[str]:
    """Time per step and per point of stack solves against one-level and batched ones.

    ``arm20-fixed-end`` (tip held, CoM moved: every step is a stack SQP step) and ``arm20``
    (one CoM level: first-order steps and the one-level Newton finish) goal by goal with
    :func:`qpcom.solve`, and ``arm20`` with :func:`qpcom.batch.solve_batch` (lock-step:
    every goal advances until the slowest converges). ``goals`` radial goals, the best of
    ``repeats`` runs.
    """

    def best(run, *args):
        times, out = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = run(*args)
            times.append(time.perf_counter() - t0)
        return min(times), out

    def each(sc, G):
        return [qpcom.solve(sc.model, sc.with_com_goal(g), sc.q0, **sc.solve_options) for g in G]

    def batch(sc, G):
        return solve_batch(sc.model, G, sc.q0, "cic-active", **sc.solve_options)

    lines = [
        "| scenario | route | ms / point | steps / point | finish steps | ms / step |",
        "|---|---|---|---|---|---|",
    ]
    for name in ("arm20-fixed-end", "arm20"):
        sc = qpcom.scenario(name)
        G = radial_goals(sc, goals)
        t, res = best(each, sc, G)
        steps = sum(r.iterations for r in res)
        newton = sum(r.newton_steps for r in res)
        lines.append(
            f"| {name} | solve, goal by goal | {1e3 * t / len(G):.2f} | {steps / len(G):.1f} | "
            f"{100 * newton / steps:.0f} % | {1e3 * t / steps:.3f} |"
        )
        if name == "arm20-fixed-end":
            calls = call_counts(each, sc, G)
            per = {k: v / steps for k, v in calls.items()}
        if name == "arm20":
            tb, out = best(batch, sc, G)
            its = np.asarray(out.iterations)
            lines.append(
                f"| arm20 | solve_batch | {1e3 * tb / len(G):.2f} | {its.mean():.1f} | – | "
                f"{1e3 * tb / (its.max() * len(G)):.3f} per goal |"
            )
    lines += [
        "",
        "Calls per arm20-fixed-end step: "
        + ", ".join(f"{k} {v:.1f}" for k, v in per.items())
        + " (cProfile of one goal-by-goal run).",
    ]
    return lines


def call_counts(run, *args) -> dict[str, int]:
    """Count the SVD, multiplier and kinematics calls while ``run(*args)`` executes."""
    prof = cProfile.Profile()
    prof.runcall(run, *args)
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    want = {
        ("_linalg.py", "svd"): "SVD",
        ("optimality.py", "held_multipliers"): "multiplier solves",
        ("kinematics.py", "__init__"): "kinematics (Frames)",
    }
    out = dict.fromkeys(want.values(), 0)
    for (path, _, func), (_, ncalls, *_) in stats.items():
        key = (Path(path).name, func)
        if key in want:
            out[want[key]] += ncalls
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--far", type=int, default=16)
    ap.add_argument("--near", type=int, default=12)
    ap.add_argument("--concave", type=int, default=12)
    ap.add_argument(
        "--no-reference",
        action="store_true",
        help="skip the reference region: no concave goals, no global-optimum column",
    )
    ap.add_argument(
        "--starts",
        nargs="+",
        choices=("scenario", "spec"),
        default=["scenario", "spec"],
        help="which starts (default both)",
    )
    ap.add_argument("--max-iters", type=int, default=DriverSettings().max_iters)
    ap.add_argument(
        "--step-cost",
        type=int,
        default=0,
        metavar="GOALS",
        help="instead: time per step of stack solves against one-level and batched ones",
    )
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_stacks.md"))
    args = ap.parse_args()
    if args.step_cost:
        print("\n".join(step_cost(args.step_cost)))
        return

    every = {
        "scenario": ("scenario start", qpcom.scenario("arm20-fixed-end")),
        "spec": ("SPEC start", arm20_fixed_end(SPEC_FIXED_END_Q0_DEG)),
    }
    starts = dict(every[k] for k in args.starts)
    results: dict[tuple[str, str], list[dict]] = {}
    kinds: dict[tuple[str, str, str], list[dict]] = {}
    by_start: dict[tuple[str, str, str], list[dict]] = {}
    n_goals = 0
    for si, (start, sc) in enumerate(starts.items()):
        ref = None if args.no_reference else reference_region(sc)
        tol_global = success_tolerance(sc.model, ref)
        goals = goal_sets(sc, ref, args.far, args.near, args.concave, seed=si)
        n_goals += len(goals)
        for kind, goal in goals:
            tasks = sc.with_com_goal(goal)
            for method, qp in ROUTES:
                label = method if not qp else f"{method} ({qp['backend']})"
                for finish in (None, "sqp"):
                    q, steps, secs = run_route(sc, tasks, method, qp, finish, args.max_iters)
                    r = measure(sc, tasks, q, steps, secs, ref, tol_global)
                    key = (label, "raw" if finish is None else "+ SQP finish")
                    results.setdefault(key, []).append(r)
                    kinds.setdefault((*key, kind), []).append(r)
                    by_start.setdefault((*key, start), []).append(r)

    lines = [
        f"arm20-fixed-end, {n_goals} goals ({args.far} far, {args.near} near, up to "
        f"{args.concave} concave per start; {', '.join(starts)}), max_iters={args.max_iters}, "
        "scenario options (max_step=0.01), default driver settings otherwise; finish loop "
        f"tol {DriverSettings().tol:g}.",
        "",
        "| route | finish | stationary ≤ 1e-9 | tip drift, worst | median steps | "
        "time per point [s] | at the global optimum | limits kept |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (label, fin), rows in results.items():
        s = summary(rows)
        lines.append(
            f"| {label} | {fin} | {100 * s['stationary']:.0f} % | {s['drift']:.1e} | "
            f"{s['steps']:.0f} | {s['seconds']:.3f} | {pct(s['global'])} | "
            f"{'yes' if s['inside'] else 'NO'} |"
        )
    lines += ["", "Per goal kind (stationary ≤ 1e-9 / at the global optimum):", ""]
    lines += ["| route | finish | far | near | concave |", "|---|---|---|---|---|"]
    for label, fin in results:
        cells = []
        for kind in ("far", "near", "concave"):
            rows = kinds.get((label, fin, kind), [])
            if rows:
                s = summary(rows)
                cells.append(f"{pct(s['stationary'])} / {pct(s['global'])} ({len(rows)})")
            else:
                cells.append("–")
        lines.append(f"| {label} | {fin} | " + " | ".join(cells) + " |")
    lines += ["", "Per start (stationary ≤ 1e-9 / tip drift, worst):", ""]
    lines += ["| route | finish | " + " | ".join(starts) + " |", "|---|---|" + "---|" * len(starts)]
    for label, fin in results:
        cells = []
        for start in starts:
            s = summary(by_start[(label, fin, start)])
            cells.append(f"{100 * s['stationary']:.0f} % / {s['drift']:.1e}")
        lines.append(f"| {label} | {fin} | " + " | ".join(cells) + " |")
    v = versions()
    lines += [
        "",
        f"Python {platform.python_version()}, numpy {np.__version__}, qpcom "
        f"{qpcom.__version__}, " + ", ".join(f"{k} {v[k]}" for k in sorted(v)) + f"; "
        f"{platform.machine()}.",
    ]
    text = "\n".join(lines)
    print(text)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
