"""Your own figure: a planar tree (a trunk with two legs), its CoM under joint limits.

Builds a tree from user parameters, holds one foot in place (first priority) and moves
the CoM (second), then solves the same stack as a prioritized QP. Headless.
"""

from __future__ import annotations

import numpy as np

import qpcom


def main() -> dict:
    deg = np.radians
    # body 0: trunk on the base; bodies 1 and 2: thighs on the trunk's tip; 3, 4: shanks.
    model = qpcom.PlanarTree(
        parents=[-1, 0, 0, 1, 2],
        lengths=[0.6, 0.45, 0.45, 0.45, 0.45],
        masses=[30.0, 8.0, 8.0, 4.0, 4.0],
        lower=deg([-30, -120, -120, -150, -150]),
        upper=deg([30, 30, 30, 0, 0]),
        point_masses=[(0, (0.6, 0.0), 5.0)],  # a head at the trunk's tip
        names=["trunk", "hip_l", "hip_r", "knee_l", "knee_r"],
    )
    q0 = deg([0.0, -100.0, -80.0, -20.0, -20.0])
    foot = qpcom.EffectorTask(model.effector(q0, body=3), body=3)
    goal = model.com(q0) + np.array([0.15, -0.05])
    tasks = [foot, qpcom.CoMTask(goal)]
    out = {}
    for method, kw in (("cic-active", {}), ("qp", {"backend": "proxsuite"})):
        # Two task levels: the Newton finish does not apply (the result says so), and the
        # first-order steps converge linearly, so ask for stationarity 1e-8.
        res = qpcom.solve(
            model, tasks, q0, method=method, max_step=0.01, max_iters=600, tol=1e-8, **kw
        )
        out[method] = res
        print(
            f"{method:10s} {res.status.value:9s} foot error={res.error_norms[0]:.2e} "
            f"CoM error={res.error_norms[1]:.4f} at limits: {res.at_limits or 'none'}"
        )
    return out


if __name__ == "__main__":
    main()
