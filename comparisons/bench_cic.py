"""CIC passes benchmark (issue 11): cic-active's step kernels against a bare numpy DLS step.

Times, in one run and interleaved repeat by repeat, on ``arm20`` with the goal (0.3, 0.9):

* the bare numpy damped-least-squares step of ``comparisons/bench.py`` (no limits);
* a raw ``cic-active`` driver step (``finish=None``, ``tol=0``) on the approach (200 steps
  from the zero posture) and at the converged border posture (300 steps), with each
  kernel: ``loop`` (the CIC loop and its release phase, ``cic_step(..., dual=False)``),
  ``dual`` (the loop, then Newton passes on the task-space dual where it shows a
  cascade, warm-started from the joints on a bound of the step box, stateless) and
  ``dual+previous`` (warm-started from the previous step's clamped set, the dual kernel
  first where that set is held off its bound: :class:`qpcom.methods.cic.CICStepSolver`,
  what ``qpcom.solve`` takes);
* the kernel's own share of each step, its passes, and the driver's merit evaluations
  per step (one, plus one per backtracking halving).

The kernels are swapped by replacing the step solver the driver builds
(``qpcom.driver.step_solver``) for the timed solves only. Times are CPU times
(``time.process_time``), minima over the repeats, so the load of other processes on a
shared machine inflates them least. Every kernel takes the same steps to rounding; the
largest difference of the final postures is printed.

``--outline`` also times the 360-goal radial outline of ``arm20`` (``cic-active`` with the
Newton finish) goal by goal and batched, with the dual kernel switched off (the loop
alone, in ``qpcom.solve`` and in ``solve_batch``) and on, alternated in one process.

Usage::

    python comparisons/bench_cic.py [--repeat 7] [--outline]
"""

from __future__ import annotations

import os

# One BLAS thread, as comparisons/bench.py (a threaded OpenBLAS is slower on small calls).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import make_bare_step  # noqa: E402

import qpcom  # noqa: E402
import qpcom.batch  # noqa: E402
import qpcom.driver  # noqa: E402
from qpcom.methods.cic import CICStepSolver, cic_step  # noqa: E402
from qpcom.region.border import radial_goals  # noqa: E402
from qpcom.settings import DriverSettings  # noqa: E402

GOAL = np.array([0.3, 0.9])
KERNELS = ("loop", "dual", "dual+previous")


class Timed:
    """A step solver that adds up its own CPU time [s] and counts its calls."""

    def __init__(self, kernel: str):
        self.kernel = kernel
        self.seconds = 0.0
        self.calls = 0
        self.step = CICStepSolver("cic-active") if kernel == "dual+previous" else None

    def __call__(self, problem):
        """Solve one step with the kernel, timed."""
        t0 = time.process_time()
        if self.step is not None:
            sol = self.step(problem)
        else:
            sol = cic_step(problem, "cic-active", True, "bounds", dual=self.kernel == "dual")
        self.seconds += time.process_time() - t0
        self.calls += 1
        return sol


def timed_solve(kernel: str, model, tasks, q0, steps: int) -> tuple[float, float, object]:
    """Return the CPU time per step, the kernel's time per step [s] and the result."""
    step = Timed(kernel)
    original = qpcom.driver.step_solver
    qpcom.driver.step_solver = lambda method, qp=None: (step, None)
    try:
        t0 = time.process_time()
        res = qpcom.solve(model, tasks, q0, finish=None, tol=0.0, max_iters=steps)
        wall = time.process_time() - t0
    finally:
        qpcom.driver.step_solver = original
    return wall / steps, step.seconds / max(step.calls, 1), res


def merit_evaluations(model, tasks, q0, steps: int) -> float:
    """Merit evaluations per step of the raw solve (the backtracking safeguard's work)."""
    evaluator = qpcom.driver._Evaluator
    count = [0]
    original = evaluator.merit

    def counting(self, q):
        count[0] += 1
        return original(self, q)

    evaluator.merit = counting
    try:
        qpcom.solve(model, tasks, q0, finish=None, tol=0.0, max_iters=steps)
    finally:
        evaluator.merit = original
    return count[0] / steps


def outline(repeat: int) -> None:
    """Time the 360-goal outline with the dual kernel off and on (CPU-time minima)."""
    sc = qpcom.scenario("arm20")
    m = sc.model
    goals = radial_goals(sc, 360)
    takes_over = qpcom.batch._dual_takes_over
    original = qpcom.driver.step_solver

    def never(J0, J1, d0, d1, lb, ub, lam2, rank_tol, warm, guess, rows, *rest):  # noqa: ARG001
        return np.zeros(rows.size, dtype=bool)  # no goal handed to the dual kernel

    def loop_only(method, qp=None):
        return (lambda problem: cic_step(problem, method, True, "bounds", dual=False)), None

    times: dict[str, list] = {"off": [], "on": []}
    for _ in range(repeat):
        for mode in ("off", "on"):
            if mode == "off":
                qpcom.driver.step_solver = loop_only
                qpcom.batch._dual_takes_over = never
            try:
                t0 = time.process_time()
                qpcom.solve_batch(m, goals, sc.q0)
                t1 = time.process_time()
                for g in goals:
                    qpcom.solve(m, [qpcom.CoMTask(g)], sc.q0)
                t2 = time.process_time()
            finally:
                qpcom.driver.step_solver = original
                qpcom.batch._dual_takes_over = takes_over
            times[mode].append((t2 - t1, t1 - t0))
    for mode, label in (("off", "loop alone"), ("on", "loop, then the dual kernel")):
        seq, batch = np.min(np.array(times[mode]), axis=0)
        print(f"360-goal outline, {label}: goal by goal {seq:.3f} s, batched {batch:.3f} s")


def main(argv=None) -> int:
    """Run the benchmark and print its table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="interleaved repeats (minima)")
    ap.add_argument("--outline", action="store_true", help="also time the 360-goal outline")
    args = ap.parse_args(argv)
    s = DriverSettings()
    sc = qpcom.scenario("arm20")
    m = sc.model
    tasks = [qpcom.CoMTask(GOAL)]
    zero = np.zeros(m.n)
    border = qpcom.solve(m, tasks, zero).q
    bare = make_bare_step(m, GOAL, s.damping, s.max_step)
    calls = 1000
    rows: dict[str, list] = {}
    last = {}
    for _ in range(args.repeat):
        t0 = time.process_time()
        for _ in range(calls):
            bare(border)
        rows.setdefault("bare", []).append((time.process_time() - t0) / calls)
        for kernel in KERNELS:
            wall, own, res = timed_solve(kernel, m, tasks, zero, 200)
            rows.setdefault((kernel, "approach"), []).append((wall, own, res.passes.mean()))
            last[kernel] = res.q
            wall, own, res = timed_solve(kernel, m, tasks, border, 300)
            rows.setdefault((kernel, "border"), []).append((wall, own, res.passes.mean()))
    bare_t = float(np.min(rows["bare"]))
    print(f"qpcom {qpcom.__version__}, numpy {np.__version__}, Python {platform.python_version()}")
    print(
        f"load average {os.getloadavg()[0]:.2f}; {args.repeat} interleaved repeats, CPU-time minima"
    )
    print(f"bare numpy DLS step: {bare_t * 1e6:.1f} µs")
    print("| kernel | where | step µs (× bare) | kernel µs/step | passes/step |")
    print("|---|---|---|---|---|")
    for kernel in KERNELS:
        for where in ("approach", "border"):
            wall, own, passes = np.min(np.array(rows[(kernel, where)]), axis=0)
            print(
                f"| {kernel} | {where} | {wall * 1e6:.1f} ({wall / bare_t:.2f}) "
                f"| {own * 1e6:.1f} | {passes:.2f} |"
            )
    merits = merit_evaluations(m, tasks, zero, 200)
    print(f"merit evaluations per approach step (1 + backtracking halvings): {merits:.2f}")
    gap = max(float(np.abs(last[k] - last["loop"]).max()) for k in KERNELS)
    print(f"largest difference of the final approach postures between kernels: {gap:.1e} rad")
    if args.outline:
        outline(args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
