"""Held-frame solves on robots of example-robot-data that the scenarios do not use.

For each figure: the frames it stands on (or an arm's end effector) held at their start,
the CoM asked to ground goals near the start and 1 m out, ``cic-active`` and ``qp``
(DAQP) with the default finish; and for the standing figures the 16-goal ground outline
(``trace_ground``, its default three starts). Prints and writes
``comparisons/results/robots.md``: status, steps, the largest held error [m, rad] and
the time of each solve, and the outline's time and points converged.

Run: ``python comparisons/bench_robots.py [--robots icub bolt ...]`` (needs the
``robots`` extra; figures missing from the installed example-robot-data are skipped).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

import qpcom  # noqa: E402
from qpcom.region.spatial import trace_ground  # noqa: E402
from qpcom.robot import RobotModel, load_pinocchio  # noqa: E402
from qpcom.scenarios import STANDING_SOLVE_OPTIONS, robot_data_dir, scenario_from_urdf  # noqa: E402
from qpcom.tasks import CoMTask, FrameTask  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results" / "robots.md"

FIGURES = {
    # name: (URDF, SRDF and its reference posture or None, held frames, hold, standing)
    "icub": ("icub_description/robots/icub_reduced.urdf",
             ("icub_description/srdf/icub.srdf", "half_sitting"), ["l_sole", "r_sole"], "pose", True),
    "romeo": ("romeo_description/urdf/romeo_small.urdf",
              ("romeo_description/srdf/romeo_small.srdf", "half_sitting"),
              ["LAnkleRoll", "RAnkleRoll"], "pose", True),
    "bolt": ("bolt_description/robots/bolt.urdf", ("bolt_description/srdf/bolt.srdf", "standing"),
             ["FL_FOOT", "FR_FOOT"], "position", True),
    "solo12": ("solo_description/robots/solo12.urdf",
               ("solo_description/srdf/solo.srdf", "standing"),
               ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"], "position", True),
    "tiago": ("tiago_description/robots/tiago_no_hand.urdf", None, ["arm_7_link"], "position", False),
}  # fmt: skip
"""The figures of the bench."""
GOALS = {"near": (0.02, 0.01), "forward": (1.0, 0.0), "right": (0.0, -1.0)}
"""Ground goals relative to the start CoM [m]."""
ROUTES = (("cic-active", {}), ("qp", {"backend": "daqp"}))


def start_of(name: str) -> tuple[Path, np.ndarray, bool] | None:
    """Return the URDF, the start configuration and whether the base floats (None: absent)."""
    pin = load_pinocchio()
    urdf_rel, srdf, _, _, standing = FIGURES[name]
    urdf = robot_data_dir() / urdf_rel
    if not urdf.is_file():
        return None
    model = (
        pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
        if standing
        else pin.buildModelFromUrdf(str(urdf))
    )
    if srdf is not None and (robot_data_dir() / srdf[0]).is_file():
        pin.loadReferenceConfigurations(model, str(robot_data_dir() / srdf[0]), False)
        return urdf, np.array(model.referenceConfigurations[srdf[1]], dtype=float), standing
    robot = RobotModel(model)
    return urdf, robot.configuration(np.clip(np.zeros(robot.nv), robot.lower, robot.upper)), False


def scenario_of(name: str) -> qpcom.Scenario | None:
    """Return the figure's scenario: its frames held at the start, the CoM on the ground."""
    found = start_of(name)
    if found is None:
        return None
    urdf, q0, standing = found
    _, _, frames, hold, _ = FIGURES[name]
    if standing:
        return scenario_from_urdf(urdf, frames, q0, hold=hold, name=name)
    robot = RobotModel.from_urdf(urdf)
    held = [FrameTask(f, robot.frame_pose(q0, f)[:3, 3]) for f in frames]
    tasks = [*held, CoMTask(robot.com(q0)[:2], axes="xy")]
    return qpcom.Scenario(name, robot, q0, tasks, solve_options=dict(STANDING_SOLVE_OPTIONS))


def main() -> None:
    """Solve, trace, print and write the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", nargs="+", default=list(FIGURES), choices=list(FIGURES))
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args()
    load0 = os.getloadavg()[0]
    lines = [
        "# Held-frame solves on other robots of example-robot-data",
        "",
        f"`python comparisons/bench_robots.py --robots {' '.join(args.robots)}`; qpcom "
        f"{qpcom.__version__}, Python {platform.python_version()}, load average "
        f"{load0:.1f} at the start on {os.cpu_count()} cores; default settings and the "
        "scenario options (`max_step` 0.02, `max_iters` 500).",
        "",
        "| figure | held | goal | route | status | steps | held error [m, rad] | s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    outlines = ["", "| figure | 16-goal outline (3 starts) [s] | converged |", "|---|---|---|"]
    for name in args.robots:
        sc = scenario_of(name)
        if sc is None:
            print(f"{name}: not in the installed example-robot-data, skipped")
            continue
        held = [t for t in sc.tasks if isinstance(t, FrameTask)]
        c0 = sc.model.com(sc.q0)[:2]
        for label, offset in GOALS.items():
            for method, kw in ROUTES:
                t0 = time.perf_counter()
                res = qpcom.solve(sc.model, sc.with_com_goal(c0 + offset), sc.q0, method,
                                  **{**sc.solve_options, **kw})  # fmt: skip
                seconds = time.perf_counter() - t0
                held_error = max(float(np.linalg.norm(e)) for e in res.errors[: len(held)])
                row = (
                    f"| {name} | {FIGURES[name][3]} of {', '.join(t.frame for t in held)} | "
                    f"{label} | {method} | {res.status.value} | {res.iterations} | "
                    f"{held_error:.1e} | {seconds:.2f} |"
                )
                print(row)
                lines.append(row)
        if FIGURES[name][4]:
            t0 = time.perf_counter()
            points = trace_ground(sc)
            seconds = time.perf_counter() - t0
            done = sum(p.status == "converged" for p in points)
            row = f"| {name} | {seconds:.2f} | {done}/{len(points)} |"
            print(row)
            outlines.append(row)
    Path(args.out).write_text("\n".join(lines + outlines) + "\n", encoding="utf-8")
    print(f"written: {args.out}")


if __name__ == "__main__":
    main()
