"""Time the spatial tasks' second derivatives and a stack-SQP step on the standing figures.

For each standing scenario: the curvature of every task of the stack at one posture
(``task.curvature`` on fresh :class:`~qpcom.robot.RobotFrames`, the held frames with
random multipliers and the CoM with its residual: what one SQP iteration asks for), the
median over ``--repeat`` postures; then the median per-step time of
``qpcom.solve(sc.model, sc.with_com_goal(g), sc.q0)`` (the default finish, the stack SQP)
over the goals 1 m forward, backward and to the left of the start CoM.

With ``--outline``, also the wall time of the 16-goal ground outline of each scenario
(:func:`qpcom.region.spatial.trace_ground`: goals 1 m around the start CoM, cic-active,
its default starts per goal, the default finish) and how many points converged.

Run: ``python comparisons/bench_curvature.py [--repeat 30] [--outline]``. To compare two versions of
qpcom, run it alternately with ``PYTHONPATH`` pointing at each tree (interleaved: the
machine's load drifts), and note ``uptime`` next to the numbers. BLAS runs on one thread.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from qpcom.driver import solve
from qpcom.region.spatial import trace_ground
from qpcom.robot import RobotModel
from qpcom.scenarios import scenario


def curvature_seconds(name: str, repeat: int) -> float:
    """Return the median time [s] of every task's curvature at one posture of ``name``."""
    sc = scenario(name)
    model = sc.model
    if not isinstance(model, RobotModel):
        raise SystemExit(f"{name}: expected a standing (spatial) scenario")
    rng = np.random.default_rng(0)
    x0 = model.check_posture(sc.q0)
    times = []
    for _ in range(repeat):
        x = np.clip(x0 + rng.normal(0.0, 0.05, model.nv), model.lower, model.upper)
        fr = model.frames(x)
        rs = [rng.normal(size=t.error(model, fr).shape[0]) for t in sc.tasks]
        fr = model.frames(x)
        t0 = time.perf_counter()
        for task, r in zip(sc.tasks, rs):
            task.curvature(model, fr, r)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def step_seconds(name: str) -> tuple[float, int]:
    """Return the median per-step time [s] and the steps of the far goals' solves."""
    sc = scenario(name)
    c0 = np.asarray(sc.tasks[-1].goal)
    steps: list[float] = []
    for d in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0)):
        res = solve(sc.model, sc.with_com_goal(c0 + np.array(d)), sc.q0, **sc.solve_options)
        steps.extend(res.step_seconds)
    return float(np.median(steps)), len(steps)


def outline(name: str) -> tuple[float, int, int]:
    """Return the wall time [s] of the 16-goal outline, its points and the converged ones."""
    sc = scenario(name)
    t0 = time.perf_counter()
    points = trace_ground(sc, K=16)
    seconds = time.perf_counter() - t0
    converged = sum(1 for p in points if getattr(p.status, "value", p.status) == "converged")
    return seconds, len(points), converged


def main() -> None:
    """Print one line per scenario: curvature time per posture and the SQP step time."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=30)
    parser.add_argument("--scenarios", nargs="+", default=["talos-standing", "human-standing"])
    parser.add_argument("--outline", action="store_true", help="also time the 16-goal outline")
    args = parser.parse_args()
    with threadpool_limits(1):  # small matrices; other processes share the cores
        run(args.scenarios, args.repeat, args.outline)


def run(names: list[str], repeat: int, with_outline: bool) -> None:
    """Measure and print each scenario's line."""
    for name in names:
        if with_outline:
            seconds, n, converged = outline(name)
            print(f"{name}: outline {seconds:.2f} s, {converged}/{n} converged")
        curv = curvature_seconds(name, repeat)
        step, n = step_seconds(name)
        print(
            f"{name}: curvature {curv * 1e3:.3f} ms/posture, step {step * 1e3:.3f} ms ({n} steps)"
        )


if __name__ == "__main__":
    main()
