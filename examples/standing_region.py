"""The CoM ground region of a standing humanoid, and border postures in 3-D.

Needs the ``robots`` extra (``pip install "qpcom[robots]"``: Pinocchio and
example-robot-data). Traces ``--goals`` radial ground goals ``--radius`` around the start
CoM with the scenario's stack (both soles held, then the CoM on x, y) and writes two
PNGs::

    python examples/standing_region.py --scenario talos-standing --out figures/

``--reference`` also draws the independent reference outline of
:func:`qpcom.region.spatial.ground_reference` (SLSQP on Pinocchio, two starts per goal:
minutes rather than seconds).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import qpcom
from qpcom.region.spatial import ground_reference, trace_ground
from qpcom.viz.spatial import standing_figures


def main(
    out_dir: str = ".",
    scenario: str = "talos-standing",
    goals: int = 16,
    radius: float = 1.0,
    reference: bool = False,
) -> dict:
    """Trace the ground region of ``scenario`` and save its two figures in ``out_dir``."""
    sc = qpcom.scenario(scenario)
    t0 = time.perf_counter()
    points = trace_ground(sc, K=goals, radius=radius)
    seconds = time.perf_counter() - t0
    ref = None
    if reference:
        ref = ground_reference(sc, np.array([p.goal for p in points]), starts=2).points
    paths = standing_figures(sc, out_dir, points, reference=ref)
    converged = sum(p.status == "converged" for p in points)
    print(f"{scenario}: {converged}/{len(points)} goals converged in {seconds:.1f} s")
    for path in paths:
        print(f"wrote {path}")
    return {"points": points, "figures": paths, "seconds": seconds}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="talos-standing")
    parser.add_argument("--out", default=".", type=Path)
    parser.add_argument("--goals", default=16, type=int)
    parser.add_argument("--radius", default=1.0, type=float)
    parser.add_argument("--reference", action="store_true", help="draw the reference outline")
    args = parser.parse_args()
    main(str(args.out), args.scenario, args.goals, args.radius, args.reference)
