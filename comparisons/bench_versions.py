"""Time this checkout against another one in the same process (old against new).

    git worktree add /tmp/qpcom-old 0834bc0
    python comparisons/bench_versions.py --old /tmp/qpcom-old

The other checkout's ``qpcom`` package is copied under the name ``qpcom_old`` with its
absolute imports (``from qpcom.x import``, ``import qpcom``, module paths in strings)
rewritten to ``qpcom_old``, so the copy imports only itself, and both are timed in
alternation on the same goals: the raw ``cic-active`` step and the Newton step at a
converged ``arm20`` border posture (300-step solves with ``tol=0``), and the 360-goal
radial outline goal by goal and batched. With ``--spatial`` (the ``robots`` extra), also on
``talos-standing``: the raw ``cic-active`` and ``qp`` (DAQP) steps of 100-step solves
(``finish=None``) from the start to a ground goal 1 m out, and the finished 16-goal
ground outline (:func:`qpcom.region.spatial.trace_ground`, its default three starts a
goal). Steps are whole solves divided by their iterations (the versions' own step timers
may time different parts). Times are minima of ``process_time`` over the repeats, so
another process's load inflates them least.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import qpcom  # noqa: E402
from qpcom.region.border import radial_goals  # noqa: E402
from qpcom.region.spatial import trace_ground  # noqa: E402

IMPORTS = (
    (re.compile(r"\bfrom qpcom([. ])"), r"from qpcom_old\1"),
    (re.compile(r"\bimport qpcom\b"), "import qpcom_old"),
    (re.compile(r"([\"'])qpcom\."), r"\1qpcom_old."),
)
"""Rewrites that make a copy of the package import itself instead of ``qpcom``."""


def load_old(checkout: Path):
    """Import the other checkout's package as ``qpcom_old`` (its imports rewritten)."""
    folder = Path(tempfile.mkdtemp())
    target = folder / "qpcom_old"
    shutil.copytree(checkout / "qpcom", target)
    for path in target.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        for pattern, repl in IMPORTS:
            text = pattern.sub(repl, text)
        path.write_text(text, encoding="utf-8")
    sys.path.insert(0, str(folder))
    import qpcom_old  # noqa: PLC0415 - a copy made at run time

    old_modules = [m for m in sys.modules if m == "qpcom_old" or m.startswith("qpcom_old.")]
    if any(
        getattr(sys.modules[m], "__file__", "") and str(folder) not in str(sys.modules[m].__file__)
        for m in old_modules
    ):
        raise SystemExit("qpcom_old resolved outside its copy")
    return qpcom_old


def best(fn, repeats: int, per: int = 1) -> float:
    """Smallest process time of ``fn`` over ``repeats`` calls, divided by ``per`` [s]."""
    out = np.inf
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        out = min(out, (time.process_time() - t0) / per)
    return out


def spatial_runs(old) -> dict:
    """Return the ``--spatial`` rows: Talos raw steps and its 16-goal ground outline."""
    old_trace = importlib.import_module("qpcom_old.region.spatial").trace_ground
    sc, osc = qpcom.scenario("talos-standing"), old.scenario("talos-standing")
    goal = sc.model.com(sc.q0)[:2] + np.array([0.6, 0.8])
    raw = dict(sc.solve_options, finish=None, max_iters=100)
    runs = {}
    for method, kw in (("cic-active", {}), ("qp", {"backend": "daqp"})):
        name = f"Talos raw {method}{' (daqp)' if kw else ''} step [µs]"

        def fo(method=method, kw=kw):
            return old.solve(osc.model, osc.with_com_goal(goal), osc.q0, method, **raw, **kw)

        def fn(method=method, kw=kw):
            return qpcom.solve(sc.model, sc.with_com_goal(goal), sc.q0, method, **raw, **kw)

        runs[name] = (fo, fn, fn().iterations, 1e6)
    runs["Talos 16-goal outline [s]"] = (lambda: old_trace(osc), lambda: trace_ground(sc), 1, 1.0)
    return runs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", type=Path, required=True, help="the other checkout's folder")
    ap.add_argument("--repeat", type=int, default=7, help="repeats per minimum")
    ap.add_argument("--spatial", action="store_true", help="also time talos-standing")
    args = ap.parse_args(argv)
    old = load_old(args.old)
    sc, osc = qpcom.scenario("arm20"), old.scenario("arm20")
    m, om = sc.model, osc.model
    goals = radial_goals(sc, 360)
    goal = goals[5]
    q = qpcom.solve(m, [qpcom.CoMTask(goal)], sc.q0).q
    tasks, otasks = [qpcom.CoMTask(goal)], [old.CoMTask(goal)]
    steps = 300
    runs = {
        "raw step [µs]": (
            lambda: old.solve(om, otasks, q, tol=0.0, max_iters=steps, finish=None),
            lambda: qpcom.solve(m, tasks, q, tol=0.0, max_iters=steps, finish=None),
            steps,
            1e6,
        ),
        "Newton step [µs]": (
            lambda: old.solve(om, otasks, q, tol=0.0, max_iters=steps),
            lambda: qpcom.solve(m, tasks, q, tol=0.0, max_iters=steps),
            steps,
            1e6,
        ),
        "outline, goal by goal [s]": (
            lambda: [old.solve(om, [old.CoMTask(g)], sc.q0) for g in goals],
            lambda: [qpcom.solve(m, [qpcom.CoMTask(g)], sc.q0) for g in goals],
            1,
            1.0,
        ),
        "outline, batched [s]": (
            lambda: old.solve_batch(om, goals, sc.q0),
            lambda: qpcom.solve_batch(m, goals, sc.q0),
            1,
            1.0,
        ),
    }
    if args.spatial:
        runs.update(spatial_runs(old))
    print(f"old: {args.old} (qpcom {old.__version__}); new: qpcom {qpcom.__version__}")
    print("| figure | old | new | new / old |\n|---|---|---|---|")
    for name, (fo, fn, per, unit) in runs.items():
        to, tn = np.inf, np.inf
        for _ in range(args.repeat):  # alternated, so a change of load hits both alike
            to = min(to, best(fo, 1, per))
            tn = min(tn, best(fn, 1, per))
        print(f"| {name} | {to * unit:.3g} | {tn * unit:.3g} | {tn / to:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
