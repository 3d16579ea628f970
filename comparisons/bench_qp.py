"""The raw QP step alone on arm20, per back end, beside the raw cic-active step (issue 11).

Measures the step solver only (prebuilt :class:`~qpcom.problem.StepProblem` sequences
handed to the method, not the driver), on the same problems for every route:

* the border: the 100 problems a raw ``qp`` solve (DAQP) from the converged border
  posture of goal (0.3, 0.9) meets (8 joints on a limit; the raw steps wander along
  the singular border, so the postures differ a little step to step);
* the approach: the 200 problems of a raw ``qp`` solve from the zero posture;
* the first step from the zero posture, each in a new step solver (the first step of a
  solve: nothing to warm-start from).

Each route runs a sequence through one step solver, as a solve does (warm starts
across steps); ``qp X (solver every step)`` is the same route with the previous active
set not tried first (``QPStepSolver(..., warm=False)``: the back end, itself warm-started,
solves every level). Routes are timed round-robin in one run (machine load hits all
alike); the figures are medians of process time per step over the repeats.

Run: ``python comparisons/bench_qp.py [--repeats N]``; writes comparisons/results/bench_qp.md.
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import qpcom  # noqa: E402
import qpcom.driver as driver  # noqa: E402
from qpcom.methods.cic import CICStepSolver  # noqa: E402
from qpcom.methods.qp.backends import (  # noqa: E402
    PRESETS,
    installed_backends,
    make_backend,
    native_settings,
    versions,
)
from qpcom.methods.qp.formulations import QPStepSolver  # noqa: E402
from qpcom.problem import StepProblem  # noqa: E402
from qpcom.settings import DriverSettings  # noqa: E402

warnings.simplefilter("ignore")

DEFAULTS = DriverSettings()
GOAL = np.array([0.3, 0.9])
ROUTES = ["daqp", "proxsuite", "osqp", "qpsolvers:daqp", "qpsolvers:proxqp", "qpsolvers:osqp"]
TARGETS = {"daqp": 2.0, "proxsuite": 4.0}
"""Issue 11's bounds on the QP border step, as multiples of the cic-active border step."""


def captured(model, tasks, q0, steps: int) -> list[StepProblem]:
    """Return the step problems a raw ``qp`` solve (DAQP) hands its step solver, in order."""
    real = driver.step_solver
    seen: list[StepProblem] = []

    def recording(method, qp=None):
        step, used = real(method, qp)

        def record(problem):
            seen.append(problem)
            return step(problem)

        return record, used

    driver.step_solver = recording
    try:
        qpcom.solve(model, tasks, q0, "qp", backend="daqp", finish=None, tol=0.0,
                    max_iters=steps)  # fmt: skip
    finally:
        driver.step_solver = real
    return seen


def step_solvers(tolerance: str) -> dict:
    """Route name -> a function making a fresh step solver (one per sequence run)."""
    makers = {"cic-active": lambda: CICStepSolver("cic-active")}  # what qpcom.solve takes
    for r in [r for r in ROUTES if r in installed_backends()]:
        makers[f"qp {r}"] = lambda r=r: QPStepSolver(make_backend(r, tolerance), "prioritized",
                                                     tolerance)  # fmt: skip
        if r in TARGETS:
            makers[f"qp {r} (solver every step)"] = lambda r=r: QPStepSolver(
                make_backend(r, tolerance), "prioritized", tolerance, warm=False
            )
    return makers


def time_sequences(makers: dict, problems: list[StepProblem], repeats: int, cold: bool) -> dict:
    """Median process time per step of each route over ``problems`` (round-robin).

    One step solver per run of the sequence, or a new one per problem when ``cold``
    (its making timed too: a solve makes one).
    """
    times: dict = {k: [] for k in makers}
    last: dict = {}

    def run(make):
        s = make()
        return [(make() if cold else s)(p) for p in problems]

    for k, make in makers.items():  # warm up imports and workspaces
        last[k] = run(make)
    for _ in range(repeats):
        for k, make in makers.items():
            t0 = time.process_time()
            run(make)
            times[k].append((time.process_time() - t0) / len(problems))
    return {k: (float(np.median(v)), last[k]) for k, v in times.items()}


def table(name: str, res: dict, problems: list[StepProblem]) -> list[str]:
    """Markdown rows of one state: time, ratio, solves, largest step difference."""
    cic_t, cic_sols = res["cic-active"]
    lines = [
        f"## {name} ({len(problems)} steps)",
        "",
        "| route | median step [µs] | × cic-active (target) | QP solves or CIC passes per "
        "step (mean) | max abs diff to cic-active step | all ok |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for k, (t, sols) in res.items():
        base = k.removeprefix("qp ").split(" ")[0]
        at_border = name.startswith("at the border")
        target = (
            f" (≤ {TARGETS[base]:g})" if at_border and k == f"qp {base}" and base in TARGETS else ""
        )
        diff = max(float(np.abs(s.dq - c.dq).max()) for s, c in zip(sols, cic_sols))
        lines.append(
            f"| {k} | {t * 1e6:.1f} | {t / cic_t:.2f}{target} | "
            f"{np.mean([s.passes for s in sols]):.2f} | {diff:.1e} | "
            f"{all(s.ok for s in sols)} |"
        )
    return lines + [""]


def main() -> None:
    """Time the routes and write comparisons/results/bench_qp.md."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--tolerance", default="default")
    args = ap.parse_args()

    sc = qpcom.scenario("arm20")
    tasks = [qpcom.CoMTask(GOAL)]
    border = qpcom.solve(sc.model, tasks, sc.q0, "cic-active")
    states = {
        f"at the border ({len(border.at_limits)} joints on a limit)": captured(
            sc.model, tasks, border.q, 100
        ),
        "approach from the zero posture": captured(sc.model, tasks, sc.q0, 200),
    }
    first = "first step from the zero posture, a new step solver each"
    states[first] = states["approach from the zero posture"][:1] * 50
    makers = step_solvers(args.tolerance)
    preset = PRESETS[args.tolerance]
    lines = [
        "# The raw QP step alone on arm20, per back end, vs the raw cic-active step",
        "",
        f"Command: `python comparisons/bench_qp.py --repeats {args.repeats} "
        f"--tolerance {args.tolerance}`",
        "",
        f"Machine: {platform.machine()}, {os.cpu_count()} cores, load average "
        f"{', '.join(f'{x:.2f}' for x in os.getloadavg())} at start, Python "
        f"{platform.python_version()}, numpy {np.__version__}; "
        + ", ".join(f"{k} {v}" for k, v in versions().items()),
        "",
        f"Tolerance preset `{args.tolerance}`: accept_primal {preset['accept_primal']:g}, "
        f"accept_dual {preset['accept_dual']:g}, polish {preset['polish']}; "
        + "; ".join(
            f"{s}: {native_settings(s, args.tolerance)}" for s in ("proxsuite", "osqp", "daqp")
        ),
        "",
        f"Settings: damping {DEFAULTS.damping:g}, step clamp {DEFAULTS.max_step:g} (the driver "
        f"defaults), CoM goal ({GOAL[0]:g}, {GOAL[1]:g}) (outside the region), prioritized "
        f"formulation; medians over {args.repeats} runs of each sequence, routes timed "
        "round-robin, process time. The step includes building the level QP, the previous "
        "active set's exact solve and certificate, the solve where that fails, the polish "
        "where needed, the projection and the clamped flags.",
        "",
    ]
    for name, problems in states.items():
        res = time_sequences(makers, problems, args.repeats, cold=name == first)
        lines += table(name, res, problems)
    text = "\n".join(lines) + "\n"
    print(text)
    out = Path(__file__).parent / "results" / "bench_qp.md"
    out.write_text(text)


if __name__ == "__main__":
    main()
