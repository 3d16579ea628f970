"""The ``qpcom`` command line: argparse subcommands, no prompts, meaningful exit codes.

Exit codes: 0 success; 1 the job ran but some result failed its check; 2 bad arguments
or input (a :class:`~qpcom.errors.QpcomError`); 3 a required solver is not installed.

Subcommands live in the modules listed in :data:`COMMAND_MODULES`; each defines
``register(subparsers)`` adding its parser with ``set_defaults(func=run)``, where
``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from qpcom import __version__
from qpcom.errors import QpcomError, SolverNotInstalledError

__all__ = ["main", "build_parser", "COMMAND_MODULES"]

EXIT_OK, EXIT_CHECK_FAILED, EXIT_USAGE, EXIT_MISSING_SOLVER = 0, 1, 2, 3

# Modules contributing subcommands, in the order they appear in --help.
COMMAND_MODULES: list[str] = ["qpcom.harness.compare", "qpcom.viz.interactive.session"]


def _register_solve(sub) -> None:
    from qpcom.driver import METHODS
    from qpcom.scenarios import SCENARIOS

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


def _run_solve(args) -> int:
    from qpcom.driver import solve
    from qpcom.scenarios import scenario

    sc = scenario(args.scenario)
    if sc.com_level < 0:
        tasks = sc.tasks
    else:
        goal = args.goal if args.goal is not None else [0.0, 10.0]
        tasks = sc.with_com_goal(goal)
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


def _register_scenarios(sub) -> None:
    p = sub.add_parser("scenarios", help="list the named scenarios")
    p.set_defaults(func=_run_scenarios)


def _run_scenarios(args) -> int:
    from qpcom.scenarios import SCENARIOS

    for name, make in SCENARIOS.items():
        sc = make()
        print(f"{name:18s} n={sc.model.n:<3d} {sc.description}")
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    import importlib

    parser = argparse.ArgumentParser(
        prog="qpcom",
        description="Centre-of-mass control under joint limits and reachable-region identification.",
    )
    parser.add_argument("--version", action="version", version=f"qpcom {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_MODULES:
        importlib.import_module(module).register(sub)
    _register_solve(sub)
    _register_scenarios(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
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
