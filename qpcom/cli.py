"""The ``qpcom`` command line: argparse subcommands, no prompts, meaningful exit codes.

Subcommands: ``compare`` (:func:`qpcom.harness.compare.compare` and its tables and
figures), ``figures`` (redraw the figures of a saved run), ``interactive``
(:func:`qpcom.viz.interactive.launch_interactive`), ``solve`` (one solve of a scenario)
and ``scenarios`` (list them). Every argument is parsed here; the subcommands call
library functions. Nothing in the package imports this module.

Exit codes: :data:`EXIT_OK` (0) success; :data:`EXIT_CHECK_FAILED` (1) the job ran but a
result failed its check; :data:`EXIT_USAGE` (2) bad arguments or input (a
:class:`~qpcom.errors.QpcomError`); :data:`EXIT_MISSING_SOLVER` (3) a required solver is
not installed.
"""

from __future__ import annotations

import argparse
import json
import sys
from importlib import metadata
from pathlib import Path

import numpy as np

from qpcom.driver import METHODS, solve
from qpcom.errors import InvalidInputError, QpcomError, SolverNotInstalledError, UnknownNameError
from qpcom.harness.compare import DEFAULT_GOALS, compare
from qpcom.harness.records import load_comparison
from qpcom.harness.tables import (
    COLUMN_HELP,
    OUTLINE_COLUMNS,
    csv_text,
    json_doc,
    json_text,
    tables_markdown,
    write_tables,
)
from qpcom.region.border import PROTOCOLS
from qpcom.scenarios import SCENARIOS, scenario
from qpcom.viz.figures import save_figures
from qpcom.viz.interactive import launch_interactive

__all__ = [
    "main",
    "build_parser",
    "EXIT_OK",
    "EXIT_CHECK_FAILED",
    "EXIT_USAGE",
    "EXIT_MISSING_SOLVER",
    "REFERENCE_OPTIONS",
]

EXIT_OK = 0
"""The job ran and every check passed."""
EXIT_CHECK_FAILED = 1
"""The job ran but some result failed its check (a limit violated, a solve failed)."""
EXIT_USAGE = 2
"""Bad arguments or input."""
EXIT_MISSING_SOLVER = 3
"""A required solver is not installed."""

REFERENCE_OPTIONS: dict = {}
"""Extra keywords of :func:`qpcom.region.reference.reference_region` for ``qpcom compare``."""

_FLAGS = {
    "scenario": "--scenario",
    "method": "--method",
    "backend": "--backend",
    "protocol": "--protocol",
    "finish": "--finish",
    "goals": "--goals",
    "seed": "--seed",
    "resolution": "--resolution",
}


def _split(values: list[str] | None) -> list[str] | None:
    """Repeatable, comma-separated list arguments as one list (``None`` if not given)."""
    if not values:
        return None
    out: list[str] = []
    for v in values:
        out += [x.strip() for x in v.split(",") if x.strip()]
    return out


# --------------------------------------------------------------------------- compare
def _register_compare(sub) -> None:
    p = sub.add_parser(
        "compare",
        help="every method on every scenario: border accuracy, steps and speed",
        description=(
            "Run every method (CIC variants and the QP, one run per back end), raw and with "
            "the second-order finish, on every scenario; trace the border points, measure "
            "them against an independent reference region, check the paper's claims and "
            "print the tables. Lists are repeatable or comma separated."
        ),
        epilog=COLUMN_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--scenario",
        action="append",
        metavar="NAME",
        help=f"scenarios (default all: {', '.join(SCENARIOS)})",
    )
    p.add_argument(
        "--method",
        action="append",
        metavar="NAME",
        help=f"methods (default all: {', '.join(METHODS)})",
    )
    p.add_argument(
        "--backend",
        action="append",
        metavar="NAME",
        help="QP back ends for --method qp (default every installed one)",
    )
    p.add_argument(
        "--protocol",
        action="append",
        metavar="NAME",
        help=f"border protocols: {', '.join(PROTOCOLS)} (default radial)",
    )
    p.add_argument("--finish", action="append", metavar="NAME", help="raw, newton (default both)")
    p.add_argument(
        "--goals",
        type=int,
        default=DEFAULT_GOALS,
        metavar="K",
        help=f"border goals per outline (default {DEFAULT_GOALS})",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="also write report.md, CSV, JSON and PNG figures to DIR",
    )
    p.add_argument(
        "--format",
        default="md",
        choices=("md", "csv", "json"),
        help="stdout format (default md); json: one document",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed (default 0)")
    p.add_argument(
        "--resolution",
        type=int,
        default=None,
        metavar="N",
        help="reference raster pixels along its longer side (default the reference's)",
    )
    p.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="reference cache directory (default the reference module's)",
    )
    p.add_argument("--no-figures", action="store_true", help="do not draw the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=_run_compare, parser=p)


def _run_compare(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args.parser
    if args.goals < 3:
        parser.error(f"argument --goals: expected an integer >= 3, got {args.goals}")  # exits 2
    if args.seed < 0:
        parser.error(f"argument --seed: expected an integer >= 0, got {args.seed}")
    try:
        cmp = compare(
            scenarios=_split(args.scenario),
            methods=_split(args.method),
            backends=_split(args.backend),
            protocols=_split(args.protocol),
            goals=args.goals,
            finishes=_split(args.finish) or ("raw", "newton"),
            seed=args.seed,
            cache_dir=args.cache,
            resolution=args.resolution,
            reference_options=REFERENCE_OPTIONS,
            progress=None if args.quiet else sys.stderr,
        )
    except (UnknownNameError, InvalidInputError) as e:
        what = e.kind if isinstance(e, UnknownNameError) else str(e).split(":", 1)[0]
        flag = _FLAGS.get(what.split()[0])
        if flag is None:
            raise
        parser.error(f"argument {flag}: {e}")  # exits 2
    if args.out:
        write_tables(cmp, args.out)
        if not args.no_figures:
            save_figures(cmp, args.out)
    if args.format == "json":
        sys.stdout.write(json_text(json_doc(cmp)))
    elif args.format == "csv":
        sys.stdout.write(csv_text([o.as_dict() for o in cmp.outlines], OUTLINE_COLUMNS))
    else:
        sys.stdout.write(tables_markdown(cmp))
    records = [(r.limit_violation, r.status) for r in cmp.points]
    records += [(r.limit_violation, r.status) for r in cmp.effector]
    bad = [v for v, _ in records if v > 0]
    failed = [s for _, s in records if s == "failed"]
    for n in cmp.notes:
        print(f"qpcom compare: {n}", file=sys.stderr)
    if bad or failed or cmp.notes:
        print(
            f"qpcom compare: {len(bad)} results violate a joint limit, {len(failed)} solves failed",
            file=sys.stderr,
        )
        return EXIT_CHECK_FAILED
    return EXIT_OK


# --------------------------------------------------------------------------- figures
def _register_figures(sub) -> None:
    p = sub.add_parser(
        "figures",
        help="redraw the figures of a saved compare run",
        description="Redraw the PNG figures of a saved qpcom compare run (compare.json) "
        "without re-running it; the reference regions are read from the cache.",
    )
    p.add_argument("source", help="compare.json or the directory holding it")
    p.add_argument("--out", help="where to write the PNGs (default: next to compare.json)")
    p.add_argument("--cache", help="reference cache directory (default ~/.cache/qpcom)")
    p.set_defaults(func=_run_figures)


def _run_figures(args: argparse.Namespace) -> int:
    cmp = load_comparison(args.source, cache_dir=args.cache)
    src = Path(args.source)
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent)
    written = save_figures(cmp, out)
    for note in cmp.notes:
        print(f"note: {note}", file=sys.stderr)
    for path in written:
        print(path)
    return EXIT_OK


# --------------------------------------------------------------------------- interactive
def _register_interactive(sub) -> None:
    p = sub.add_parser(
        "interactive",
        help="drag the CoM goal in a window and watch the reachable border appear",
        description=(
            "Open a window where dragging moves the CoM goal (shift/ctrl+drag: the effector "
            "target, in arm20-fixed-end); each frame runs solver steps from the current "
            "posture, and the CoM trail outlines the reachable region. Press h in the "
            "window for the keys. --gui tk needs a display; --gui webagg serves the window "
            "to a browser (for headless servers, needs tornado)."
        ),
    )
    p.add_argument("--scenario", default="arm20", choices=list(SCENARIOS))
    p.add_argument("--method", default="cic-active", choices=list(METHODS))
    p.add_argument("--backend", default=None, help="QP back end (used with --method qp)")
    p.add_argument("--gui", default="auto", help="auto, tk or webagg (default auto)")
    p.add_argument("--steps-per-frame", type=int, default=3, help="solver steps per frame")
    p.add_argument("--out-dir", default=".", help="where the s key saves (default: here)")
    p.add_argument("--port", type=int, default=8988, help="WebAgg port (0: any free port)")
    p.add_argument("--address", default="127.0.0.1", help="WebAgg address to listen on")
    p.add_argument("--no-browser", action="store_true", help="WebAgg: do not open a browser")
    p.set_defaults(func=_run_interactive)


def _run_interactive(args: argparse.Namespace) -> int:
    session = launch_interactive(
        args.scenario,
        method=args.method,
        backend=args.backend,
        gui=args.gui,
        steps_per_frame=args.steps_per_frame,
        out_dir=args.out_dir,
        port=args.port,
        address=args.address,
        open_browser=not args.no_browser,
    )
    print(
        f"qpcom interactive: {len(session.trail)} trail points, final CoM "
        f"({session.com[0]:.6f}, {session.com[1]:.6f})"
    )
    return EXIT_OK


# --------------------------------------------------------------------------- solve
def _register_solve(sub) -> None:
    p = sub.add_parser(
        "solve",
        help="drive one scenario's CoM to a goal and print the result",
        description="Drive the CoM of a named scenario to GOAL (x y) from its start posture.",
    )
    p.add_argument("--scenario", default="arm20", choices=list(SCENARIOS))
    p.add_argument("--method", default="cic-active", choices=list(METHODS))
    p.add_argument("--backend", default=None, help="QP back end (with --method qp)")
    p.add_argument(
        "--goal",
        nargs=2,
        type=float,
        metavar=("X", "Y"),
        default=None,
        help="CoM goal; default 10 units along +y, far outside every scenario's region",
    )
    p.add_argument("--no-finish", action="store_true", help="raw method, no second-order finish")
    p.add_argument("--max-iters", type=int, default=500)
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_run_solve)


def _run_solve(args: argparse.Namespace) -> int:
    sc = scenario(args.scenario)
    if sc.com_level < 0:
        tasks = sc.tasks
    else:
        tasks = sc.with_com_goal(args.goal if args.goal is not None else [0.0, 10.0])
    res = solve(
        sc.model,
        tasks,
        sc.q0,
        method=args.method,
        backend=args.backend,
        finish=None if args.no_finish else "newton",
        max_iters=args.max_iters,
    )
    point = sc.model.com(res.q)
    if args.json:
        doc = {
            "scenario": sc.name,
            "method": res.method,
            "backend": res.backend,
            "status": res.status.value,
            "iterations": res.iterations,
            "q": res.q.tolist(),
            "com": point.tolist(),
            "stationarity": res.stationarity,
            "errors": [e.tolist() for e in res.errors],
            "at_limits": res.at_limits,
            "seconds": res.seconds,
        }
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"scenario   {sc.name}: {sc.description}")
        print(f"method     {res.method}" + (f" ({res.backend})" if res.backend else ""))
        print(
            f"status     {res.status.value} after {res.iterations} steps "
            f"({res.newton_steps} Newton), {res.seconds * 1e3:.2f} ms"
        )
        print(f"CoM        ({point[0]:.9f}, {point[1]:.9f})")
        print("errors     " + ", ".join(f"{x:.9f}" for x in res.error_norms))
        print(f"stationarity {res.max_stationarity:.2e} (length^2/rad)")
        print(f"posture    {np.degrees(res.q).round(4).tolist()} deg")
        print(f"at limits  {res.at_limits or 'none'}")
    return EXIT_OK if res.status.value in ("converged", "stalled") else EXIT_CHECK_FAILED


# --------------------------------------------------------------------------- scenarios
def _register_scenarios(sub) -> None:
    p = sub.add_parser("scenarios", help="list the named scenarios")
    p.set_defaults(func=_run_scenarios)


def _run_scenarios(args: argparse.Namespace) -> int:
    for name, make in SCENARIOS.items():
        sc = make()
        print(f"{name:18s} n={sc.model.n:<3d} {sc.description}")
    return EXIT_OK


# --------------------------------------------------------------------------- entry
def build_parser() -> argparse.ArgumentParser:
    """Build the ``qpcom`` parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="qpcom",
        description="Centre-of-mass control under joint limits and reachable-region identification.",
    )
    parser.add_argument("--version", action="version", version=f"qpcom {metadata.version('qpcom')}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    _register_compare(sub)
    _register_figures(sub)
    _register_interactive(sub)
    _register_solve(sub)
    _register_scenarios(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``qpcom`` with ``argv`` (default ``sys.argv[1:]``); the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return int(args.func(args))
    except SolverNotInstalledError as e:
        print(f"qpcom: {e}", file=sys.stderr)
        return EXIT_MISSING_SOLVER
    except QpcomError as e:
        print(f"qpcom: {e}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
