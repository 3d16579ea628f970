"""Where a raw step's time goes on a standing figure (issue 13's per-step comparison).

At the posture a raw ``qp`` (DAQP) solve reaches after ``--steps`` steps towards a ground
goal 1 m out (angle 0.3 rad), on ``--scenario`` (``talos-standing``): the median time
[µs] of the kinematics (frames and the task errors; with the task Jacobians), of a
stack's convergence test (every level, and stopped at the first level above ``tol`` as
the driver runs it), and of one step of the prioritized QP (DAQP, a warm step solver
called again on the same problem) and of ``cic-active`` alone. Then, over raw solves
(``finish=None``) from the start to four goals 1 m out, ``--steps`` steps each: per QP
level, the share of steps kept from the previous step's active set without a solver
call, and ``cic-active``'s cascade passes and release tests per step.

Run: ``python comparisons/bench_step_parts.py [--out comparisons/results/step_parts.md]``
(needs the ``robots`` extra).
"""

from __future__ import annotations

import argparse
import os
import platform
import timeit
from collections import Counter
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import qpcom  # noqa: E402
import qpcom.driver as driver  # noqa: E402
from qpcom.methods import cic, step_solver  # noqa: E402
from qpcom.optimality import stationarity_levels  # noqa: E402
from qpcom.problem import StepProblem  # noqa: E402
from qpcom.settings import QPOptions  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "step_parts.md"


def median_us(fn, repeat: int, number: int) -> float:
    """Median over ``repeat`` blocks of ``number`` calls of ``fn``, per call [µs]."""
    return float(np.median(timeit.repeat(fn, number=number, repeat=repeat)) / number * 1e6)


def step_problem(model, tasks, q, settings: dict) -> StepProblem:
    """Return the raw step's problem at ``q`` as the driver builds it (errors clamped)."""
    frames = model.frames(q)
    errors = [t.error(model, frames) for t in tasks]
    cap = settings["max_step"]
    return StepProblem(
        q, model.lower, model.upper, [t.jacobian(model, frames) for t in tasks],
        [e * min(1.0, cap / max(float(np.linalg.norm(e)), 1e-300)) for e in errors],
        [t.weight for t in tasks], None, settings["damping"], settings["rank_tol"],
        settings["max_joint_step"], settings["cascade"],
    )  # fmt: skip


def counted_solves(sc, goals, steps: int) -> tuple[Counter, list[int], list[int]]:
    """Count accepted candidates per QP level, cic-active's passes and release tests."""
    accepted: Counter = Counter()
    passes: list[int] = []
    releases: list[int] = []
    real, release = driver.step_solver, cic._release_candidate
    calls = [0]

    def counting_release(*args):
        calls[0] += 1
        return release(*args)

    def recording(method, qp=None):
        step, used = real(method, qp)

        def record(problem):
            calls[0] = 0
            sol = step(problem)
            if method == "qp":
                for k, lv in enumerate(sol.info["levels"]):
                    accepted[k, lv["accepted"] == "warm active set"] += 1
            else:
                passes.append(sol.passes)
                releases.append(calls[0])
            return sol

        return record, used

    options = dict(sc.solve_options, finish=None, max_iters=steps)
    driver.step_solver, cic._release_candidate = recording, counting_release
    try:
        for g in goals:
            tasks = sc.with_com_goal(g)
            qpcom.solve(sc.model, tasks, sc.q0, "qp", backend="daqp", **options)
            qpcom.solve(sc.model, tasks, sc.q0, "cic-active", **options)
    finally:
        driver.step_solver, cic._release_candidate = real, release
    return accepted, passes, releases


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="talos-standing")
    ap.add_argument("--steps", type=int, default=300, help="raw steps of each solve")
    ap.add_argument("--repeat", type=int, default=7, help="timed blocks per median")
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    sc = qpcom.scenario(args.scenario)
    model = sc.model
    c0 = model.com(sc.q0)[:2]
    goal = c0 + np.array([np.cos(0.3), np.sin(0.3)])
    tasks = sc.with_com_goal(goal)
    raw = dict(sc.solve_options, finish=None, max_iters=args.steps)
    res = qpcom.solve(model, tasks, sc.q0, "qp", backend="daqp", **raw)
    q = model.check_posture(res.q, "q")
    settings = res.settings
    problem = step_problem(model, tasks, q, settings)
    frames = model.frames(q)
    errors = [t.error(model, frames) for t in tasks]
    jacobians = [t.jacobian(model, frames) for t in tasks]
    tol = settings["tol"]
    qp_step = step_solver("qp", QPOptions(backend="daqp"))[0]
    cic_step = step_solver("cic-active")[0]
    r, n = args.repeat, 200

    def kinematics(with_jacobians: bool):
        fr = model.frames(q)
        out = [t.error(model, fr) for t in tasks]
        if with_jacobians:
            out += [t.jacobian(model, fr) for t in tasks]
        return out

    def test(stop):
        return stationarity_levels(jacobians, errors, q, model.lower, model.upper, stop_above=stop)

    qp_step(problem)  # (its warm memory filled)
    parts = [
        ("frames and the task errors", median_us(lambda: kinematics(False), r, n)),
        ("frames, errors and Jacobians", median_us(lambda: kinematics(True), r, n)),
        ("convergence test, every level", median_us(lambda: test(None), r, n)),
        ("convergence test, stopped above tol", median_us(lambda: test(tol), r, n)),
        ("prioritized QP step (DAQP, warm)", median_us(lambda: qp_step(problem), r, n)),
        ("cic-active step", median_us(lambda: cic_step(problem), r, n // 10)),
    ]
    goals = [c0 + np.array([np.cos(a), np.sin(a)]) for a in (0.3, 1.87, 3.44, 5.01)]
    accepted, passes, releases = counted_solves(sc, goals, args.steps)
    load = os.getloadavg()[0]
    lines = [
        f"# Where a raw step's time goes: {args.scenario}",
        "",
        f"`python comparisons/bench_step_parts.py --scenario {args.scenario} --steps "
        f"{args.steps} --repeat {args.repeat}`; qpcom {qpcom.__version__}, Python "
        f"{platform.python_version()}, numpy {np.__version__}, load {load:.1f} at the end on "
        f"{os.cpu_count()} cores, one BLAS thread. Posture: {res.iterations} raw qp (DAQP) "
        f"steps towards a goal 1 m out; medians over {args.repeat} blocks.",
        "",
        "| part | µs |",
        "|---|---:|",
        *[f"| {name} | {t:.1f} |" for name, t in parts],
        "",
        f"Raw solves to 4 goals 1 m out, {args.steps} steps each:",
        "",
        "| QP level | steps kept from the previous active set |",
        "|---|---:|",
    ]
    for k in sorted({k for k, _ in accepted}):
        kept, total = accepted[k, True], accepted[k, True] + accepted[k, False]
        lines.append(f"| {k + 1} | {kept / total:.0%} ({kept}/{total}) |")
    lines += [
        "",
        f"cic-active: cascade passes per step median {np.median(passes):.0f} (mean "
        f"{np.mean(passes):.1f}), release tests per step median {np.median(releases):.0f} "
        f"(mean {np.mean(releases):.1f}), over {len(passes)} steps.",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    Path(args.out).write_text(text, encoding="utf-8")
    print(f"written: {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
