"""Global success of ``trace(..., starts=K)`` on a stack scenario (issue 10 item 4).

Run ``python comparisons/bench_starts.py`` (default: arm20-fixed-end, 16 radial goals and
the concave protocol's goals, ``cic-active`` with the scenario's default options, starts
1 and 8). Prints, per protocol and ``starts``, the share of points labelled ``ok`` by
:func:`qpcom.region.metrics.measure_point` against the shipped reference region, and the
wall time per point.
"""

from __future__ import annotations

import argparse
import time

from qpcom.region.border import trace
from qpcom.region.metrics import measure_point
from qpcom.region.reference import reference_region
from qpcom.scenarios import scenario


def main() -> None:
    """Trace, measure and print one markdown row per protocol and ``starts``."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="arm20-fixed-end")
    ap.add_argument("--method", default="cic-active")
    ap.add_argument("--goals", type=int, default=16)
    ap.add_argument("--starts", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sc = scenario(args.scenario)
    ref = reference_region(sc)
    print("| protocol | starts | points | ok | share ok | s / point | seeded start won |")
    print("|---|---|---|---|---|---|---|")
    for protocol in ("radial", "concave"):
        for k in args.starts:
            t0 = time.perf_counter()
            out = trace(
                sc,
                method=args.method,
                protocol=protocol,
                goals=args.goals,
                reference=ref,
                seed=args.seed,
                starts=k,
            )
            wall = time.perf_counter() - t0
            labels = [measure_point(p, ref, sc).label for p in out.points]
            ok = labels.count("ok")
            won = sum(1 for p in out.points if p.info.get("start_won", 0) > 0)
            n = len(out.points)
            print(
                f"| {protocol} | {k} | {n} | {ok} | {ok / n:.0%} | {wall / n:.3f} | {won} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
