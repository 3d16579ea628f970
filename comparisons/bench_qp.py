"""One raw prioritized-QP step on arm20 per back end, beside the raw cic-active step.

Measures the step only (a prebuilt StepProblem handed to the method), not the driver.
States: the first step from the zero posture towards a far CoM goal, and a step at the
border point the solve settles on (nine joints on their limit). Every route is timed
round-robin in the same run (so machine load hits all alike); the figure is the median
over repeats. Targets: fastest back end <= 3x cic-active, ProxSuite <= 5x.

Run: ``python comparisons/bench_qp.py [--repeats N]``; writes comparisons/results/bench_qp.md.
"""

from __future__ import annotations

import argparse
import os
import platform
import time
import warnings
from pathlib import Path

import numpy as np

import qpcom
from qpcom.methods.cic import cic_step
from qpcom.methods.qp import make_qp_solver
from qpcom.methods.qp.backends import PRESETS, installed_backends, native_settings, versions
from qpcom.problem import StepProblem
from qpcom.settings import DriverSettings

warnings.simplefilter("ignore")


DEFAULTS = DriverSettings()


def problem_at(model, q, goal, max_step=DEFAULTS.max_step, damping=DEFAULTS.damping):
    fr = model.frames(q)
    e, J = qpcom.CoMTask(goal).evaluate(model, fr)
    nrm = np.linalg.norm(e)
    e = e * min(1.0, max_step / nrm)
    return StepProblem(
        q=q,
        lower=model.lower,
        upper=model.upper,
        jacobians=[J],
        targets=[e],
        weights=[1.0],
        posture=None,
        damping=damping,
        rank_tol=1e-12,
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=400)
    ap.add_argument("--tolerance", default="default")
    args = ap.parse_args()

    sc = qpcom.scenario("arm20")
    goal = np.array([0.2, 0.9])
    border = qpcom.solve(sc.model, qpcom.CoMTask(goal), sc.q0, "cic-active")
    states = {
        "first step (zero posture)": problem_at(sc.model, sc.q0, goal),
        f"at the border ({len(border.at_limits)} joints on a limit)": problem_at(
            sc.model, border.q, goal
        ),
    }
    routes = ["proxsuite", "osqp", "daqp", "qpsolvers:proxqp", "qpsolvers:osqp", "qpsolvers:daqp"]
    routes = [r for r in routes if r in installed_backends()]
    solvers = {r: make_qp_solver(r, "prioritized", args.tolerance) for r in routes}
    lines = [
        "# One raw prioritized-QP step on arm20 vs the raw cic-active step",
        "",
        f"Command: `python comparisons/bench_qp.py --repeats {args.repeats} "
        f"--tolerance {args.tolerance}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.processor() or '?'}, "
        f"Python {platform.python_version()}, numpy {np.__version__}; "
        + ", ".join(f"{k} {v}" for k, v in versions().items()),
        "",
        f"Tolerance preset `{args.tolerance}`: accept_primal "
        f"{PRESETS[args.tolerance]['accept_primal']:g}, accept_dual "
        f"{PRESETS[args.tolerance]['accept_dual']:g}, polish {PRESETS[args.tolerance]['polish']}; "
        + "; ".join(
            f"{s}: {native_settings(s, args.tolerance)}" for s in ("proxsuite", "osqp", "daqp")
        ),
        "",
        f"Settings: damping {DEFAULTS.damping:g}, step clamp {DEFAULTS.max_step:g} (the driver "
        "defaults), CoM goal (0.2, 0.9) (outside the region), "
        f"median over {args.repeats} repeats, routes timed round-robin in the same run. "
        "The step includes building the level QP, the solve, the recomputed certificate, "
        "the polish where needed, the projection and the clamped flags.",
        "",
    ]
    for name, p in states.items():
        ref = cic_step(p, "cic-active")
        fns = {"cic-active": lambda p=p: cic_step(p, "cic-active")}
        for r in routes:
            fns[r] = lambda p=p, s=solvers[r]: s(p)
        for f in fns.values():  # warm up workspaces
            f()
        times = {k: [] for k in fns}
        for _ in range(args.repeats):
            for k, f in fns.items():
                t0 = time.perf_counter()
                f()
                times[k].append(time.perf_counter() - t0)
        med = {k: float(np.median(v)) for k, v in times.items()}
        lines += [
            f"## {name}",
            "",
            "| route | median step [µs] | ratio to cic-active | QP solves / CIC passes "
            "| max abs diff to cic-active step | ok |",
            "|---|---:|---:|---:|---:|---|",
            f"| cic-active | {med['cic-active'] * 1e6:.1f} | 1.00 | {ref.passes} | 0 | True |",
        ]
        for r in routes:
            s = solvers[r](p)
            lines.append(
                f"| {r} | {med[r] * 1e6:.1f} | {med[r] / med['cic-active']:.2f} | {s.passes} "
                f"| {np.abs(s.dq - ref.dq).max():.1e} | {s.ok} |"
            )
        fast = min(routes, key=lambda r: med[r])
        lines += [
            "",
            f"Fastest: {fast}, {med[fast] / med['cic-active']:.2f}x cic-active (target <= 3); "
            f"ProxSuite fast path {med['proxsuite'] / med['cic-active']:.2f}x (target <= 5).",
            "",
        ]
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(__file__).parent / "results" / "bench_qp.md"
    out.write_text(text)


if __name__ == "__main__":
    main()
