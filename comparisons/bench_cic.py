"""CIC passes benchmark (issue 11): cic-active's step kernels against a bare numpy DLS step.

Times, in one run and interleaved repeat by repeat, on ``arm20`` with the goal (0.3, 0.9):

* the bare numpy damped-least-squares step of ``comparisons/bench.py`` (no limits);
* a raw ``cic-active`` driver step (``finish=None``, ``tol=0``) on the approach (200 steps
  from the zero posture) and at the converged border posture (300 steps), with each
  kernel: ``loop`` (the CIC loop and its release phase, ``cic_step(..., dual=False)``),
  ``dual`` (Newton passes on the task-space dual, warm-started from the joints on a bound:
  what ``qpcom.solve`` takes) and ``dual+previous`` (warm-started from the previous
  step's clamped set, :class:`qpcom.methods.cic.CICStepSolver`);
* the kernel's own share of each step, its passes, and the driver's merit evaluations
  per step (one, plus one per backtracking halving).

The kernels are swapped by replacing the step solver the driver builds
(``qpcom.driver.step_solver``) for the timed solves only. Times are CPU times
(``time.process_time``), minima over the repeats, so the load of other processes on a
shared machine inflates them least. Every kernel takes the same steps to rounding; the
largest difference of the final postures is printed.

Usage::

    python comparisons/bench_cic.py [--repeat 7]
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
import qpcom.driver  # noqa: E402
from qpcom.methods.cic import CICStepSolver, cic_step  # noqa: E402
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


def main(argv=None) -> int:
    """Run the benchmark and print its table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=7, help="interleaved repeats (minima)")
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
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
