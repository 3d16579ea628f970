"""The targets of a stack scenario: arm20-fixed-end, one start and ``starts=K`` (issue 10).

From the scenario's start and from SPEC section 4's start (+10° × 10, −10° × 10), seeded
CoM goals far (radial), near (within 0.03 of the start's CoM) and in the concavities of
the reference region (``bench_stacks.goal_sets``: 16 + 12 + 12 per start by default). Each
route (``cic-active``, and ``qp`` with every installed back end, or those named by
``--backend``) traces them with :func:`qpcom.region.border.trace` (``goal_points``, every
goal solved from the start; the scenario's options and the driver's defaults otherwise, so
the stack SQP finish) once per ``--starts`` value. Measured on each kept point: the stack
stationarity of SPEC section 7 (``BorderPoint.stationarity``), the held effector's error
``|e_1|``, the status, the steps (and, summed over the goals, those taken by the method's
own first-order step rather than the stack SQP), and the label of
:func:`qpcom.region.metrics.measure_point` against the independent reference (``ok`` =
at the global optimum). Time per point: the trace's wall time over its points (the
seeded starts' projections included).

Run: ``python comparisons/bench_starts.py [--backend proxsuite daqp] [--starts 1 8]``;
prints markdown tables and writes comparisons/results/bench_starts.md. ``--basins``: why one
start misses (the same goals under other trust radii of the stack SQP, under continuation
in the goal, and with one more start: the box centre or a uniform draw;
results/bench_starts_basins.md). ``--generality COUNT``: the box-centre start against a
uniform one on random chains and trees (results/bench_starts_generality.md).
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
from bench_stacks import goal_sets

import qpcom
from qpcom.driver import solve
from qpcom.methods import sqp
from qpcom.methods.qp.backends import installed_backends, versions
from qpcom.model import PlanarTree
from qpcom.region.border import (
    START_TIE_RTOL,
    radial_goals,
    sample_centre,
    seeded_starts,
    trace,
)
from qpcom.region.metrics import measure_point
from qpcom.region.reference import reference_region
from qpcom.scenarios import SPEC_FIXED_END_Q0_DEG, arm20_fixed_end, custom_scenario
from qpcom.settings import DriverSettings
from qpcom.tasks import CoMTask, EffectorTask

warnings.simplefilter("ignore")

STATIONARY = 1e-9
"""The issue's stationarity target [length²/rad]."""
HELD_RTOL = 1e-12
"""The issue's bound on the held effector's error, × reach."""
DIRECT = ("proxsuite", "osqp", "daqp")
"""The back ends driven directly (the ``qpsolvers:`` ones wrap the same solvers)."""


def routes(backends: list[str] | None) -> list[tuple[str, str | None]]:
    """Return the routes ``(method, backend)``: ``cic-active``, then ``qp`` per back end."""
    names = backends if backends is not None else [b for b in DIRECT if b in installed_backends()]
    return [("cic-active", None)] + [("qp", b) for b in names]


def run(sc, ref, goals, method, backend, starts, seed):
    """Trace ``goals`` with one route; return one row dict per goal and the time per point."""
    t0 = time.perf_counter()
    out = trace(
        sc,
        method=method,
        backend=backend,
        goal_points=goals,
        reference=ref,
        seed=seed,
        starts=starts,
    )
    per_point = (time.perf_counter() - t0) / len(out.points)
    rows = []
    for p in out.points:
        rows.append(
            {
                "stationarity": p.stationarity,
                "drift": p.errors[0],
                "converged": p.status == "converged",
                "steps": p.steps,
                "first_order": p.steps - p.newton_steps,
                "ok": measure_point(p, ref, sc).label == "ok",
                "inside": bool(np.all(sc.model.lower <= p.q) and np.all(p.q <= sc.model.upper)),
                "won": p.info.get("start_won", 0) > 0,
            }
        )
    return rows, per_point


def random_stack(kind: str, seed: int):
    """Build a stack scenario without a reference: ``"chain"`` (tip held) or ``"tree"``.

    ``chain``: 12 links, its tip held; ``tree``: 10 bodies with random parents, two leaves
    held. Random limits of 10° to 40° each side (a quarter of the tree's joints
    unlimited), start at half a random posture; the held levels at their start values,
    the CoM moved.
    """
    rng = np.random.default_rng(seed)
    n = 12 if kind == "chain" else 10
    parents = (
        np.arange(n) - 1
        if kind == "chain"
        else np.array([-1] + [int(rng.integers(-1, i)) for i in range(1, n)])
    )
    lower = -np.radians(rng.uniform(10.0, 40.0, n))
    upper = np.radians(rng.uniform(10.0, 40.0, n))
    if kind == "tree":
        free = rng.random(n) < 0.25
        lower[free], upper[free] = -np.inf, np.inf
    model = PlanarTree(
        parents, rng.uniform(0.3, 1.0, n) / n, rng.uniform(0.5, 2.0, n), lower, upper
    )
    lo = np.where(np.isfinite(lower), lower, -np.pi)
    hi = np.where(np.isfinite(upper), upper, np.pi)
    q0 = 0.5 * rng.uniform(lo, hi)
    children = {int(p) for p in parents if p >= 0}
    leaves = [i for i in range(n) if i not in children]
    bodies = (
        [leaves[-1]] if kind == "chain" else [leaves[-1], leaves[0] if len(leaves) > 1 else n // 2]
    )
    held = [EffectorTask(model.effector(q0, b), body=b) for b in bodies]
    sc = custom_scenario(model, q0, [*held, CoMTask(model.com(q0))], name=f"random-{kind}")
    sc.solve_options = {"max_step": 0.01}
    return sc


def generality(count: int, goals: int, seed: int) -> list[str]:
    """Share of goals at the best of 16 starts: one start, + the box centre, + a random start.

    On ``count`` random chains and trees (:func:`random_stack`), ``goals`` CoM goals each
    (a third far radial, the others uniform in a disc of 0.8 times the radius of the
    reachable sample around its centre). "At the best" is within ``1e-6 × reach`` of the
    least converged CoM error over the protocol's start, the box centre and 15 uniform
    starts (all projected on the held manifold by :func:`seeded_starts`).
    """
    lines = [
        "| stacks | goals | one start | + box centre | + one uniform start (mean of 15) |",
        "|---|---|---|---|---|",
    ]
    for kind in ("chain", "tree"):
        tally = np.zeros(3)
        n_goals = 0
        for k in range(count):
            sc = random_stack(kind, seed + k)
            m = sc.model
            starts = seeded_starts(sc, 16, seed=seed + k, **sc.solve_options)
            if len(starts) < 2:
                continue
            rng = np.random.default_rng(seed + k)
            far = radial_goals(sc, max(1, goals // 3), seed=seed + k)
            c, r = sample_centre(sc, seed + k)
            ang = rng.uniform(0, 2 * np.pi, goals - len(far))
            rad = 0.8 * r * np.sqrt(rng.uniform(0, 1, goals - len(far)))
            near = c + rad[:, None] * np.column_stack((np.cos(ang), np.sin(ang)))
            for g in np.vstack((far, near)):
                tasks = [*sc.tasks[:-1], CoMTask(g)]
                errs = []
                for q in [sc.q0, *starts]:
                    res = solve(m, tasks, q, **sc.solve_options)
                    errs.append(float(np.linalg.norm(res.errors[-1])) if res.converged else np.inf)
                best = min(errs) + 1e-6 * float(m.reach)
                one = errs[0] <= best
                tally += (
                    one,
                    min(errs[0], errs[1]) <= best,
                    np.mean([min(errs[0], e) <= best for e in errs[2:]]),
                )
                n_goals += 1
        share = 100 * tally / max(n_goals, 1)
        lines.append(
            f"| {count} random {kind}s | {n_goals} | {share[0]:.0f} % | {share[1]:.0f} % | "
            f"{share[2]:.0f} % |"
        )
        print(lines[-1], flush=True)
    return lines


def basins(origins: list[tuple[str, object]], far: int, near: int, concave: int) -> list[str]:
    """Global-optimum share at one start under changes of the path, not of the start.

    ``cic-active`` on the target goals (:func:`bench_stacks.goal_sets`) with the stack
    SQP's trust radius (:data:`qpcom.methods.sqp.TRUST_RADIUS`, set for the run) at 1,
    0.3, 0.1 and 0.03 rad, and with continuation in the goal: the goal moved from the
    start's CoM to its target in 4 and 16 stages, each solve warm-started from the last.
    Then the start with one more: the box centre, or one of three uniform draws (both
    projected on the held manifold by :func:`seeded_starts`), whose point replaces the
    start's when it is stationary and better by ``START_TIE_RTOL × reach``.
    """
    data = []
    for si, (_, sc) in enumerate(origins):
        ref = reference_region(sc)
        goals = np.array([g for _, g in goal_sets(sc, ref, far, near, concave, seed=si)])
        data.append((sc, ref, goals))
    n = sum(len(g) for _, _, g in data)
    lines = ["| path | at the global optimum | median steps |", "|---|---|---|"]
    kept = sqp.TRUST_RADIUS
    try:
        for radius in (1.0, 0.3, 0.1, 0.03):
            sqp.TRUST_RADIUS = radius
            ok, steps = 0, []
            for sc, ref, goals in data:
                out = trace(sc, goal_points=goals, reference=ref, max_iters=2000)
                ok += sum(measure_point(p, ref, sc).label == "ok" for p in out.points)
                steps += [p.steps for p in out.points]
            lines.append(f"| trust radius {radius:g} rad | {ok} / {n} | {np.median(steps):.0f} |")
            print(lines[-1], flush=True)
    finally:
        sqp.TRUST_RADIUS = kept
    for stages in (4, 16):
        ok, steps = 0, []
        for sc, ref, goals in data:
            c0 = sc.model.com(sc.q0)
            for g in goals:
                q, total = sc.q0, 0
                for t in np.linspace(1.0 / stages, 1.0, stages):
                    res = solve(
                        sc.model, sc.with_com_goal(c0 + t * (g - c0)), q, **sc.solve_options
                    )
                    q, total = res.q, total + res.iterations
                point = trace(sc, goal_points=[g], reference=ref, max_iters=1).points[0]
                point.q = q  # measure_point recomputes everything from the posture
                ok += measure_point(point, ref, sc).label == "ok"
                steps.append(total)
        lines.append(
            f"| goal continuation, {stages} stages | {ok} / {n} | {np.median(steps):.0f} |"
        )
        print(lines[-1], flush=True)
    # A second start: the box centre (seeded_starts' first) or one of its uniform draws.
    names = ["box centre", "uniform draw 1", "uniform draw 2", "uniform draw 3"]
    tally = dict.fromkeys(names, 0)
    for sc, ref, goals in data:
        base = trace(sc, goal_points=goals, reference=ref).points
        for name, q in zip(names, seeded_starts(sc, len(names), **sc.solve_options)):
            other = trace(replace(sc, q0=q), goal_points=goals, reference=ref).points
            for p0, p1 in zip(base, other):
                better = p1.stationarity <= DriverSettings().tol and (
                    p1.errors[-1] < p0.errors[-1] - START_TIE_RTOL * float(sc.model.reach)
                )
                tally[name] += measure_point(p1 if better else p0, ref, sc).label == "ok"
    for name in names:
        lines.append(f"| the start and the {name} | {tally[name]} / {n} | – |")
        print(lines[-1], flush=True)
    return lines


def summary(rows: list[dict], reach: float) -> dict:
    """Shares, worst drift [× reach], median steps over ``rows``."""
    return {
        "n": len(rows),
        "stationary": float(np.mean([r["stationarity"] <= STATIONARY for r in rows])),
        "drift": max(r["drift"] for r in rows) / reach,
        "held": all(r["drift"] <= HELD_RTOL * reach for r in rows),
        "converged": float(np.mean([r["converged"] for r in rows])),
        "steps": float(np.median([r["steps"] for r in rows])),
        "first_order": sum(r["first_order"] for r in rows),
        "ok": float(np.mean([r["ok"] for r in rows])),
        "inside": all(r["inside"] for r in rows),
        "won": sum(r["won"] for r in rows),
    }


def row_text(label: str, start: str, k: int, s: dict, secs: str) -> str:
    """One markdown row of the target table."""
    return (
        f"| {label} | {start} | {k} | {s['n']} | {100 * s['stationary']:.0f} % | "
        f"{s['drift']:.1e} | {100 * s['converged']:.0f} % | {s['steps']:.0f} | "
        f"{s['first_order']} | "
        f"{100 * s['ok']:.0f} % | {secs} | {s['won']} | {'yes' if s['inside'] else 'NO'} |"
    )


def main() -> None:
    """Trace, measure and print the target table; write it to ``--out``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--backend",
        nargs="*",
        default=None,
        help="qp back ends (default: the installed ones of "
        + ", ".join(DIRECT)
        + "; none after the flag: cic-active alone)",
    )
    ap.add_argument("--no-cic", action="store_true", help="only the qp routes")
    ap.add_argument("--starts", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--far", type=int, default=16)
    ap.add_argument("--near", type=int, default=12)
    ap.add_argument("--concave", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0, help="seed of the seeded starts")
    ap.add_argument(
        "--from",
        dest="origins",
        nargs="+",
        choices=("scenario", "spec"),
        default=["scenario", "spec"],
        help="which starts of arm20-fixed-end (default both)",
    )
    ap.add_argument(
        "--generality",
        type=int,
        default=0,
        metavar="COUNT",
        help="instead: the box-centre start against a uniform one on COUNT random chains "
        "and trees (no reference; against the best of 16 starts)",
    )
    ap.add_argument(
        "--basins",
        action="store_true",
        help="instead: one start under other SQP trust radii and under goal continuation",
    )
    ap.add_argument("--out", default=str(Path(__file__).parent / "results" / "bench_starts.md"))
    args = ap.parse_args()
    if args.generality:
        lines = generality(args.generality, 24, args.seed)
        lines[:0] = [
            f"`python comparisons/bench_starts.py --generality {args.generality} --seed "
            f"{args.seed}`: per stack 24 CoM goals; share at the best of 16 starts "
            "(1e-6 x reach).",
            "",
        ]
        out = Path(args.out).with_name("bench_starts_generality.md")
        out.write_text("\n".join(lines) + "\n")
        return

    every = {
        "scenario": ("scenario start", qpcom.scenario("arm20-fixed-end")),
        "spec": ("SPEC start", arm20_fixed_end(SPEC_FIXED_END_Q0_DEG)),
    }
    if args.basins:
        lines = basins([every[o] for o in args.origins], args.far, args.near, args.concave)
        lines[:0] = [
            "`python comparisons/bench_starts.py --basins`: arm20-fixed-end, cic-active, the "
            "target goals of both starts, one start unless said.",
            "",
        ]
        Path(args.out).with_name("bench_starts_basins.md").write_text("\n".join(lines) + "\n")
        return
    todo = routes(args.backend)
    if args.no_cic:
        todo = todo[1:]
    header = [
        "| route | start | starts | goals | stationary ≤ 1e-9 | effector error, worst "
        "[× reach] | converged | median steps | method's own steps | at the global optimum | "
        "s / point | seeded start won | limits kept |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    print("\n".join(header), flush=True)
    table: list[str] = []
    kinds: list[str] = []
    for method, backend in todo:
        label = method if backend is None else f"{method} ({backend})"
        for k in args.starts:
            every_row: list[dict] = []
            by_kind: dict[str, list[dict]] = {}
            secs = []
            for si, key in enumerate(args.origins):
                start, sc = every[key]
                ref = reference_region(sc)
                goals = goal_sets(sc, ref, args.far, args.near, args.concave, seed=si)
                rows, per_point = run(
                    sc, ref, np.array([g for _, g in goals]), method, backend, k, args.seed
                )
                secs.append(per_point)
                every_row += rows
                for (kind, _), r in zip(goals, rows):
                    by_kind.setdefault(kind, []).append(r)
                line = row_text(label, start, k, summary(rows, sc.model.reach), f"{per_point:.3f}")
                print(line, flush=True)
                table.append(line)
            reach = float(every[args.origins[0]][1].model.reach)
            line = row_text(
                f"**{label}**",
                "**all**",
                k,
                summary(every_row, reach),
                f"{min(secs):.3f}–{max(secs):.3f}",
            )
            print(line, flush=True)
            table.append(line)
            cells = []
            for kind in ("far", "near", "concave"):
                s = summary(by_kind[kind], reach) if kind in by_kind else None
                cells.append(
                    "–"
                    if s is None
                    else f"{100 * s['stationary']:.0f} % / {100 * s['ok']:.0f} % ({s['n']})"
                )
            kinds.append(f"| {label} | {k} | " + " | ".join(cells) + " |")

    v = versions()
    lines = [
        f"arm20-fixed-end from {', '.join(every[o][0] for o in args.origins)}; per start "
        f"{args.far} far, {args.near} near, up to {args.concave} concave goals; scenario "
        f"options (max_step=0.01), driver defaults otherwise (finish "
        f"{DriverSettings().finish!r}, tol {DriverSettings().tol:g}, max_iters "
        f"{DriverSettings().max_iters}); seeded starts at seed {args.seed}.",
        "",
        *header,
        *table,
        "",
        "Per goal kind, both starts (stationary ≤ 1e-9 / at the global optimum (goals)):",
        "",
        "| route | starts | far | near | concave |",
        "|---|---|---|---|---|",
        *kinds,
        "",
        f"Python {platform.python_version()}, numpy {np.__version__}, qpcom "
        f"{qpcom.__version__}, " + ", ".join(f"{k} {v[k]}" for k in sorted(v)) + f"; "
        f"{platform.machine()}.",
    ]
    text = "\n".join(lines)
    print("\n".join(lines[lines.index("| route | starts | far | near | concave |") - 2 :]))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
