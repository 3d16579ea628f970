"""Quick start: drive the CoM of the paper's 20-dof arm to goals outside its reach.

Runs headless; writes ``quickstart.png`` into the folder given as the first argument
(default: the current folder).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import qpcom
from qpcom.region.border import limit_state_label
from qpcom.viz.drawing import draw_posture, new_figure


def main(out_dir: str = ".") -> dict:
    sc = qpcom.scenario("arm20")  # 20 links of 0.05, +-10 deg each (paper Fig. 7)
    results = {}
    # The paper's CIC ("cic") freezes a joint where a step would cross its limit, short of
    # it: here it stalls after two steps with no joint on a limit. "cic-active" clamps
    # joints on their limits, releases them by their multipliers, and reaches the border.
    for method in ("cic", "cic-active"):
        goal = np.array([0.1, 0.6])  # above the arm, outside the reachable crescent
        res = qpcom.solve(sc.model, sc.with_com_goal(goal), sc.q0, method=method)
        results[method] = res
        print(
            f"{method:10s} {res.status.value:9s} steps={res.iterations:3d} "
            f"CoM={sc.model.com(res.q).round(6)} stationarity={res.max_stationarity:.1e} "
            f"at limits: {limit_state_label(res.limits)}"
        )

    # A radial outline of the border: 72 goals on a circle well outside the region.
    outline = qpcom.trace(sc, goals=72, batched=True)
    pts = outline.points_xy()
    print(
        f"outline: {len(pts)} border points, "
        f"{sum(p.status == 'converged' for p in outline.points)} converged, "
        f"{outline.seconds:.3f} s"
    )

    fig, ax = new_figure(figsize=(6, 5))
    ax.plot(pts[:, 0], pts[:, 1], ".", ms=3, color="tab:blue", label="border points (cic-active)")
    draw_posture(ax, sc.model, results["cic-active"].q, goal=[0.1, 0.6])
    ax.set_xlabel("x [length]")
    ax.set_ylabel("y [length]")
    ax.set_title("arm20: CoM driven to an unreachable goal, and the outer border")
    ax.legend(loc="lower left")
    path = Path(out_dir) / "quickstart.png"
    fig.savefig(path, dpi=100)
    print(f"wrote {path}")
    return {"results": results, "outline": outline, "figure": path}


if __name__ == "__main__":
    main(*sys.argv[1:2])
