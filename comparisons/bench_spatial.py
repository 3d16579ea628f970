"""The ground-border targets of issue 13 on the standing figures (Talos, the human model).

For each standing scenario: ``--goals`` ground goals on a circle of 1 m around the start
CoM's ground projection (outside the region in every direction) and ``--inside`` goals
5 cm around it (reachable), traced by every run of
:func:`qpcom.harness.spatial.default_runs` (``cic-active``; ``qp`` with each installed
fast-path back end) with :func:`qpcom.region.spatial.trace_ground` (radial protocol, and
continuation on the outside goals; the scenario's solve options, the driver's defaults
otherwise: the stack SQP finish; and raw, without the finish, on the radial outside
goals), and
measured against the independent reference (Pinocchio + SLSQP, ``--starts`` starts per
goal, cached in ``comparisons/results/spatial_reference.json``).

Targets checked: held frames within 1e-9 m and rad, limits kept to 1e-12, SPEC 8's LP
stationarity <= 1e-7 on >= 90 % of the points for ``qp`` (ProxSuite, DAQP) and
``cic-active``; the whole 16-goal Talos outline in under 5 s. The region (the polygon of
the reference's border points of the outside goals, in order) is compared with the
support polygon: the convex hull of the feet's sole corners at the start. Talos's soles
are the collision boxes of ``leg_*_6_link`` in ``talos_reduced_box.urdf`` (0.21 × 0.13 m,
centred under the ankle); the human model has no collision geometry, so its footprint is
the convex hull of the ``foot_mesh.STL`` vertices (at the URDF's scale) within
``SOLE_BAND`` of the lowest one, placed by the foot frames.

Run: ``python comparisons/bench_spatial.py [--scenario talos-standing] [--goals 16]
[--inside 8] [--starts 4] [--protocol radial continuation]``; prints the tables and writes comparisons/results/spatial.md
and spatial.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from qpcom.harness.spatial import (
    compare_spatial,
    default_runs,
    spatial_json,
    spatial_markdown,
)
from qpcom.region.spatial import (
    GROUND_STARTS,
    HELD_ATOL,
    LP_STATIONARY_TOL,
    convex_hull,
    polygon_area,
    region_extent,
)
from qpcom.scenarios import robot_data_dir, scenario

RESULTS = Path(__file__).resolve().parent / "results"
OUTLINE_SECONDS = 5.0
"""The issue's target for the whole 16-goal Talos outline [s]."""
STATIONARY_SHARE = 0.9
"""The issue's share of points with LP stationarity <= 1e-7."""
LIMIT_ATOL = 1e-12
"""The issue's bound on joint-limit violations [rad]."""
TARGET_RUNS = {("cic-active", None), ("qp", "proxsuite"), ("qp", "daqp")}
"""The runs the stationarity target applies to."""
SOLE_BAND = 0.005
"""Human footprint: mesh vertices within this height of the lowest one [m]."""
HUMAN_MESH_SCALE = 0.0067
"""The human URDF's scale of ``foot_mesh.STL``."""


def talos_soles(sc) -> np.ndarray:
    """World corners (8, 2) of Talos's sole boxes at the start configuration."""
    urdf = robot_data_dir() / "talos_data" / "robots" / "talos_reduced_box.urdf"
    root = ET.parse(urdf).getroot()
    corners = []
    for side in ("left", "right"):
        link = root.find(f"link[@name='leg_{side}_6_link']")
        col = link.find("collision")
        size = np.array(col.find("geometry/box").get("size").split(), dtype=float)
        xyz = np.array(col.find("origin").get("xyz").split(), dtype=float)
        M = sc.model.frame_pose(sc.q0, f"leg_{side}_6_link")
        for sx in (-1, 1):
            for sy in (-1, 1):
                p = xyz + 0.5 * size * [sx, sy, -1]
                corners.append((M[:3, :3] @ p + M[:3, 3])[:2])
    return np.array(corners)


def _stl_vertices(path: Path) -> np.ndarray:
    """Vertices (3k, 3) of a binary STL file."""
    raw = path.read_bytes()
    n = int(np.frombuffer(raw, dtype="<u4", count=1, offset=80)[0])
    rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    tri = np.frombuffer(raw, dtype=rec, count=n, offset=84)
    return tri["v"].reshape(-1, 3).astype(float)


def human_soles(sc) -> np.ndarray:
    """World footprint points (k, 2) of the human's feet at the start configuration."""
    V = _stl_vertices(robot_data_dir() / "human_description" / "meshes" / "foot_mesh.STL")
    V = V * HUMAN_MESH_SCALE
    pts = []
    for frame in ("left_foot", "right_foot"):
        M = sc.model.frame_pose(sc.q0, frame)
        W = V @ M[:3, :3].T + M[:3, 3]
        low = W[:, 2] <= W[:, 2].min() + SOLE_BAND
        pts.append(W[low, :2])
    return np.vstack(pts)


SOLES = {"talos-standing": talos_soles, "human-standing": human_soles}


def region_rows(cmp, names) -> list[str]:
    """Markdown rows: region vs support polygon per scenario (extents from the start CoM)."""
    lines = [
        "| scenario | polygon | area [m²] | forward [m] | back [m] | left [m] | right [m] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in names:
        sc = scenario(name)
        c0 = sc.model.com(sc.q0)[:2]
        ref = cmp.references[name].get("outside")
        polys = []
        if ref is not None:
            P = np.array([[np.nan if v is None else v for v in p] for p in ref["points"]])
            P = P[np.all(np.isfinite(P), axis=1)]
            polys.append(("reachable (reference)", P))
            for run in ("cic-active", "qp"):
                T = np.array(
                    [
                        p["com"]
                        for p in cmp.points
                        if p["scenario"] == name
                        and p["goal_set"] == "outside"
                        and p["method"] == run
                        and p["protocol"] == "radial"
                        and p["finish"] == "newton"
                        and p["backend"] in (None, "daqp")
                    ]
                )
                if len(T):
                    polys.append((f"traced {run}" + ("/daqp" if run == "qp" else ""), T))
        polys.append(("support polygon", convex_hull(SOLES[name](sc))))
        for label, P in polys:
            e = region_extent(P, c0)
            lines.append(
                f"| {name} | {label} | {polygon_area(P):.4f} | {e['forward']:.3f} | "
                f"{e['back']:.3f} | {e['left']:.3f} | {e['right']:.3f} |"
            )
    return lines


def target_rows(cmp) -> list[str]:
    """Markdown rows: the issue's targets per scenario and run."""
    lines = [
        "| scenario | goals | protocol | finish | run | soles <= 1e-9 | limits <= 1e-12 | "
        "LP <= 1e-7 share | target | all converged | ok (global) | outline s (< 5 s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in cmp.rows:
        run = (r.method, r.backend)
        share_ok = r.stationary_rate >= STATIONARY_SHARE
        timed = (
            r.scenario == "talos-standing"
            and r.goal_set == "outside"
            and r.points == 16
            and r.finish == "newton"
        )
        lines.append(
            f"| {r.scenario} | {r.goal_set} | {r.protocol} | {r.finish} "
            f"| {r.method}{'/' + r.backend if r.backend else ''} "
            f"| {'yes' if r.max_held_drift <= HELD_ATOL else 'NO'} ({r.max_held_drift:.1e}) "
            f"| {'yes' if r.max_limit_violation <= LIMIT_ATOL else 'NO'} "
            f"| {r.stationary_rate:.0%} "
            f"| {('met' if share_ok else 'MISSED') if run in TARGET_RUNS else '-'} "
            f"| {r.converged}/{r.points} "
            f"| {r.labels.get('ok', 0)}/{r.points} "
            f"| {r.outline_seconds:.2f}"
            + (f" ({'met' if r.outline_seconds < OUTLINE_SECONDS else 'MISSED'})" if timed else "")
            + " |"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    """Run the bench; print and write the results."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--scenario", nargs="+", default=["talos-standing", "human-standing"], metavar="NAME"
    )
    ap.add_argument("--goals", type=int, default=16)
    ap.add_argument("--inside", type=int, default=8, help="goals 5 cm out (radial only)")
    ap.add_argument("--starts", type=int, default=4, help="reference starts per goal")
    ap.add_argument(
        "--trace-starts",
        type=int,
        default=GROUND_STARTS,
        help="starts per goal of trace_ground (the neighbours' postures as seeds)",
    )
    ap.add_argument("--method", nargs="+", default=None)
    ap.add_argument("--backend", nargs="+", default=None)
    ap.add_argument(
        "--protocol",
        nargs="+",
        default=["radial", "continuation"],
        help="protocols (continuation: the outside goals only, each from the previous point)",
    )
    ap.add_argument(
        "--no-raw",
        dest="raw",
        action="store_false",
        help="skip the raw rows (no second-order finish; outside goals, radial)",
    )
    ap.add_argument("--cache", default=str(RESULTS / "spatial_reference.json"))
    ap.add_argument("--out", default=str(RESULTS))
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    plan = [(protocol, "newton") for protocol in args.protocol]
    plan += [("radial", "raw")] if args.raw else []
    parts = [
        compare_spatial(
            args.scenario,
            default_runs(args.method, args.backend),
            goals=args.goals,
            inside=args.inside if (protocol, finish) == ("radial", "newton") else 0,
            protocol=protocol,
            starts=args.trace_starts,
            reference_starts=args.starts,
            reference_cache=args.cache,
            progress=sys.stderr,
            **({"finish": None} if finish == "raw" else {}),
        )
        for protocol, finish in plan
    ]
    cmp = parts[0]
    for part in parts[1:]:
        cmp.rows += part.rows
        cmp.points += part.points
    total = time.perf_counter() - t0
    load1 = os.getloadavg()[0]
    refs = [
        f"- reference {name}/{gs}: {len(d['goals'])} goals, {d['starts']} SLSQP starts each, "
        f"{d['seconds']:.1f} s when built; worst held error {np.nanmax(np.array(d['held_error'], dtype=float)):.1e}"
        for name, sets in cmp.references.items()
        for gs, d in sets.items()
    ]
    text = "\n".join(
        [
            "# Standing figures: the ground region and its border per method (issue 13)",
            "",
            f"`python comparisons/bench_spatial.py --scenario {' '.join(args.scenario)} "
            f"--goals {args.goals} --inside {args.inside} --starts {args.starts} "
            f"--trace-starts {args.trace_starts} "
            + (f"--method {' '.join(args.method)} " if args.method else "")
            + (f"--backend {' '.join(args.backend)} " if args.backend else "")
            + f"--protocol {' '.join(args.protocol)}{'' if args.raw else ' --no-raw'}` "
            f"({total:.0f} s in all, references from the cache where present; load average "
            f"{load0:.1f} at the start, {load1:.1f} at the end, on "
            f"{os.cpu_count()} cores: times scale with it).",
            "",
            "## Targets",
            "",
            *target_rows(cmp),
            "",
            f"LP: SPEC 8's stationarity LP (HiGHS) <= {LP_STATIONARY_TOL:g} m²/rad; the share "
            f"target ({STATIONARY_SHARE:.0%}) applies to cic-active and qp with ProxSuite "
            "and DAQP.",
            "",
            "## Region against the support polygon",
            "",
            *region_rows(cmp, args.scenario),
            "",
            "Extents are measured from the start CoM's ground projection (x forward, y left).",
            "The reachable polygon joins the reference's border points of the outside goals",
            "in angle order (a lower bound of the region's area and extents).",
            "",
            "## References",
            "",
            *refs,
            "",
            spatial_markdown(cmp),
        ]
    )
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "spatial.md").write_text(text + "\n", encoding="utf-8")
    (out / "spatial.json").write_text(spatial_json(cmp), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
