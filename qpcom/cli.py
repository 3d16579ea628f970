"""The ``qpcom`` command line: argparse subcommands, no prompts, meaningful exit codes.

Subcommands: ``compare`` (:func:`qpcom.harness.compare.compare` and its tables and
figures), ``figures`` (redraw the figures of a saved run), ``interactive``
(:func:`qpcom.viz.interactive.launch_interactive`), ``solve`` (one solve of a scenario)
and ``scenarios`` (list them). Every argument is parsed here; the subcommands call
library functions. Nothing in the package imports this module.

Exit codes: :data:`EXIT_OK` (0) success; :data:`EXIT_CHECK_FAILED` (1) the job ran but a
result failed its check; :data:`EXIT_USAGE` (2) bad arguments or input (a
:class:`~qpcom.errors.QpcomError`, an output folder that cannot be written);
:data:`EXIT_MISSING_SOLVER` (3) a required solver is not installed; :data:`EXIT_INTERRUPTED`
(130) stopped by Ctrl-C (one line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import warnings
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from qpcom.driver import METHODS, solve
from qpcom.errors import InvalidInputError, OptionalDependencyError, QpcomError, UnknownNameError
from qpcom.harness.compare import DEFAULT_GOALS, compare, scenario_kind
from qpcom.harness.records import load_comparison
from qpcom.harness.spatial import (
    ROW_COLUMNS,
    compare_spatial,
    default_runs,
    spatial_json,
    spatial_markdown,
)
from qpcom.harness.tables import (
    COLUMN_HELP,
    EFFECTOR_COLUMNS,
    OUTLINE_COLUMNS,
    PATH_COLUMNS,
    POINT_COLUMNS,
    csv_text,
    json_doc,
    json_text,
    tables_markdown,
    write_tables,
)
from qpcom.methods.qp.backends import DEFAULT_BACKEND, make_backend
from qpcom.region.border import PROTOCOLS, moved_level
from qpcom.region.spatial import GROUND_PROTOCOLS, GROUND_STARTS
from qpcom.robot import RobotModel, load_pinocchio
from qpcom.scenarios import SCENARIOS, STANDING_SCENARIOS, scenario
from qpcom.viz.figures import save_figures
from qpcom.viz.interactive import launch_interactive

__all__ = [
    "main",
    "build_parser",
    "EXIT_OK",
    "EXIT_CHECK_FAILED",
    "EXIT_USAGE",
    "EXIT_MISSING_SOLVER",
    "EXIT_INTERRUPTED",
    "REFERENCE_OPTIONS",
]

EXIT_OK = 0
"""The job ran and every check passed."""
EXIT_CHECK_FAILED = 1
"""The job ran but some result failed its check (a limit violated, a solve failed)."""
EXIT_USAGE = 2
"""Bad arguments or input."""
EXIT_MISSING_SOLVER = 3
"""A required solver, or an optional extra (``robots``: Pinocchio), is not installed."""
EXIT_INTERRUPTED = 130
"""Stopped by Ctrl-C (128 + SIGINT, the shell's convention)."""

REFERENCE_OPTIONS: dict = {}
"""Extra keywords of :func:`qpcom.region.reference.reference_region` for ``qpcom compare``."""

_COMMON_FLAGS = {"scenario": "--scenario", "method": "--method", "backend": "--backend"}
_FLAGS: dict[str, dict[str, str]] = {
    "compare": {
        **_COMMON_FLAGS,
        "protocol": "--protocol",
        "finish": "--finish",
        "goals": "--goals",
        "radius": "--radius",
        "inside": "--inside",
        "seed": "--seed",
        "starts": "--starts",
        "resolution": "--resolution",
        "cache_dir": "--cache",
        "jobs": "--jobs",
        "out": "--out",
    },
    "figures": {"out": "--out", "out_dir": "--out", "cache_dir": "--cache"},
    "interactive": {
        **_COMMON_FLAGS,
        "sc": "--scenario",
        "gui": "--gui",
        "steps_per_frame": "--steps-per-frame",
        "out_dir": "--out-dir",
        "port": "--port",
        "address": "--address",
    },
    "solve": {**_COMMON_FLAGS, "goal": "--goal", "max_iters": "--max-iters"},
}
"""Per subcommand: the name a library error gives a parameter -> the subcommand's flag.

Only flags the subcommand has: an error about anything else (``figures``: a field of the
saved compare.json, whose message names the file and the field) is printed as it is.
"""


def _flag_message(e: QpcomError, command: str | None) -> tuple[str, str] | None:
    """Return the flag of subcommand ``command`` a qpcom error is about and its message.

    ``InvalidInputError("resolution: expected ...")`` in ``compare`` gives
    ``("--resolution", "expected ...")``; None when the error names no flag of the
    subcommand (:data:`_FLAGS`).
    """
    if isinstance(e, UnknownNameError):
        what, text = e.kind, str(e)
    else:
        what, sep, rest = str(e).partition(":")
        if not sep:
            return None
        text = rest.strip()
    flags = _FLAGS.get(command or "", {})
    flag = flags.get(what.strip().split(" ")[0]) if what.strip() else None
    return None if flag is None else (flag, text)


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    """Format a warning as the command line prints it: ``qpcom: warning: ...``, one line.

    Replaces :func:`warnings.formatwarning` while :func:`main` runs (no source file, line
    or code: the user ran a command, not the library).
    """
    return f"qpcom: warning: {' '.join(str(message).split())}\n"


def _probe_writable(parser: argparse.ArgumentParser, flag: str, path: str | os.PathLike) -> None:
    """Exit 2 naming ``flag`` unless ``path`` is (or can be made) a writable folder.

    The nearest existing folder on the path must be a folder in which a file can be
    created (a file is created and removed there: mode bits say nothing to root).
    """
    target = Path(path)
    probe = target
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        parser.error(
            f"argument {flag}: expected a writable folder, got {str(target)!r} "
            f"({str(probe)!r} is not a folder)"
        )
    try:
        fd, name = tempfile.mkstemp(dir=probe, prefix=".qpcom-probe-")
    except OSError as e:
        parser.error(
            f"argument {flag}: expected a writable folder, got {str(target)!r} ({e.strerror or e})"
        )
    os.close(fd)
    os.unlink(name)


def _split(values: list[str] | None) -> list[str] | None:
    """Repeatable, comma-separated list arguments as one list (``None`` if not given)."""
    if not values:
        return None
    out: list[str] = []
    for v in values:
        out += [x.strip() for x in v.split(",") if x.strip()]
    return out


# --------------------------------------------------------------------------- compare
_CSV_TABLES = {
    "outlines": ("outlines", OUTLINE_COLUMNS),
    "points": ("points", POINT_COLUMNS),
    "effector": ("effector", EFFECTOR_COLUMNS),
    "paths": ("paths", PATH_COLUMNS),
}
"""``--table`` name -> (the :class:`~qpcom.harness.records.Comparison` field, columns)."""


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
        help="scenarios (default every planar one); a standing figure (talos-standing, "
        "human-standing) gets the ground-border rows of qpcom.harness.spatial: --goals goals "
        "--radius m around the start CoM, --inside goals near it, cic-active and qp per "
        f"back end. Known: {', '.join(SCENARIOS)}",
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
        help=f"border protocols: {', '.join(PROTOCOLS)} (default radial); concave traces "
        "2 x floor(K/2) points: floor(K/2) goals in the region's concavities (fewer if they "
        "hold fewer pixels), each from the start and from the doubly curved posture",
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
        "--radius",
        type=float,
        default=None,
        metavar="M",
        help="standing figures only: radius of the ground goal circle around the start CoM "
        "(default 1 m: outside the region)",
    )
    p.add_argument(
        "--inside",
        type=int,
        default=None,
        metavar="K",
        help="standing figures only: also K goals 5 cm around the start CoM (reachable; default 0)",
    )
    p.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help="also write report.md, CSV, JSON and PNG figures to DIR (standing figures: "
        "spatial.md and spatial.json)",
    )
    p.add_argument(
        "--format",
        default="md",
        choices=("md", "csv", "json"),
        help="stdout format (default md). md: the report (every table, the claims, the "
        "environment); json: one document with every record, the claims and the "
        "environment; csv: one table, the one --table names",
    )
    p.add_argument(
        "--table",
        default=None,
        choices=tuple(_CSV_TABLES),
        help="the table --format csv prints, one the run's scenarios have: outlines and "
        "points (border scenarios), effector (two-link), paths (chain16); default outlines "
        "when the run traced border outlines, else effector, else paths. Standing figures "
        "have one table, their ground-border rows, and take no --table; --out writes them all",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed (default 0)")
    p.add_argument(
        "--starts",
        type=int,
        default=None,
        metavar="K",
        help="starts per border goal: the protocol's and K-1 seeded postures on the held "
        "manifold, the best stationary point kept (default 2 for a held stack, 3 for a "
        "standing figure, else 1)",
    )
    p.add_argument(
        "--resolution",
        type=int,
        default=None,
        metavar="N",
        help="planar scenarios only: reference raster pixels along its longer side (default "
        "the reference's)",
    )
    p.add_argument(
        "--cache",
        default=None,
        metavar="DIR",
        help="planar scenarios only: reference cache directory (default the reference module's)",
    )
    p.add_argument(
        "--no-figures",
        action="store_true",
        help="do not draw the figures (standing figures' rows come without figures: "
        "examples/standing_region.py draws them)",
    )
    p.add_argument(
        "--jobs",
        type=int,
        default=None,
        metavar="N",
        help="planar scenarios only: processes building reference regions not in the cache "
        "(default one per core)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=_run_compare, parser=p)


def _run_compare(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args.parser
    if args.goals < 3:
        parser.error(f"argument --goals: expected an integer >= 3, got {args.goals}")  # exits 2
    if args.seed < 0:
        parser.error(f"argument --seed: expected an integer >= 0, got {args.seed}")
    if args.starts is not None and args.starts < 1:
        parser.error(f"argument --starts: expected an integer >= 1, got {args.starts}")
    if args.jobs is not None and args.jobs < 1:
        parser.error(f"argument --jobs: expected an integer >= 1, got {args.jobs}")
    if args.out:
        _probe_writable(parser, "--out", args.out)
    planar, standing = _partition(_split(args.scenario))
    if planar and standing and args.format != "md":
        parser.error(
            "argument --scenario: planar and standing scenarios print different tables; "
            f"run them separately for --format {args.format}"
        )
    _check_scenario_options(args, planar, standing)
    code = EXIT_OK
    if standing:
        code = _run_compare_spatial(args, standing)
        if not planar:
            return code
    try:
        cmp = compare(
            scenarios=planar,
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
            jobs=args.jobs,
            starts=args.starts,
        )
    except (UnknownNameError, InvalidInputError) as e:
        named = _flag_message(e, "compare")
        if named is None:
            raise
        parser.error(f"argument {named[0]}: {named[1]}")  # exits 2
    if args.out:
        write_tables(cmp, args.out)
        if not args.no_figures:
            save_figures(cmp, args.out)
    if args.format == "json":
        sys.stdout.write(json_text(json_doc(cmp)))
    elif args.format == "csv":
        table = args.table or next(
            (t for t in ("outlines", "effector", "paths") if getattr(cmp, t)), "outlines"
        )
        field, columns = _CSV_TABLES[table]
        sys.stdout.write(csv_text([r.as_dict() for r in getattr(cmp, field)], columns))
    else:
        sys.stdout.write(tables_markdown(cmp))
    _explain_concave(cmp, args.goals)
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
    return code


_TABLE_KINDS = {"outlines": "border", "points": "border", "effector": "effector", "paths": "path"}
"""``--table`` name -> the kind of scenario whose records fill it."""


def _check_scenario_options(
    args: argparse.Namespace, planar: list[str] | None, standing: list[str]
) -> None:
    """Exit 2 naming the flag when a compare option has no effect on the scenarios run.

    The reference raster (``--resolution``, ``--cache``, ``--jobs``) is built for planar
    scenarios only: a standing figure's points are measured against a per-goal optimiser
    (:mod:`qpcom.harness.spatial`), so with standing figures alone these flags would be
    ignored. ``--radius`` and ``--inside`` place standing figures' ground goals only.
    ``--table`` picks the ``--format csv`` table: a table the run's scenarios have.
    """
    parser: argparse.ArgumentParser = args.parser
    standing_names = ", ".join(STANDING_SCENARIOS)
    if planar == []:  # standing figures only (None: every planar scenario)
        given = [
            flag
            for flag, value in (
                ("--resolution", args.resolution),
                ("--cache", args.cache),
                ("--jobs", args.jobs),
            )
            if value is not None
        ]
        if given:
            parser.error(
                f"argument {given[0]}: sets the reference regions of planar scenarios; "
                f"standing figures ({', '.join(standing)}) are measured against an "
                "optimiser per goal and have none"
            )
    if not standing:
        for flag, value in (("--radius", args.radius), ("--inside", args.inside)):
            if value is not None:
                parser.error(
                    f"argument {flag}: places the ground goals of standing figures "
                    f"({standing_names}); no --scenario names one"
                )
    if args.table is None:
        return
    if args.format != "csv":
        parser.error(
            f"argument --table: picks the table of --format csv, got --format {args.format} "
            "(md and json hold every table; --out writes them all)"
        )
    if standing:
        parser.error(
            f"argument --table: standing figures ({', '.join(standing)}) print one table, "
            f"their ground-border rows; --table {args.table} is a table of planar scenarios"
        )
    if planar is not None:
        kinds = {scenario_kind(scenario(name)) for name in planar}
        if _TABLE_KINDS[args.table] not in kinds:
            have = [t for t, k in _TABLE_KINDS.items() if k in kinds]
            parser.error(
                f"argument --table: the scenarios run ({', '.join(planar)}) have no "
                f"{args.table} table; expected one of: {', '.join(have)}"
            )


def _partition(names: list[str] | None) -> tuple[list[str] | None, list[str]]:
    """Split scenario names into planar ones (``None``: compare's default) and standing ones.

    The standing ones are those of :data:`qpcom.scenarios.STANDING_SCENARIOS`; they run
    only when named.
    """
    if names is None:
        return None, []
    planar = [n for n in names if n not in STANDING_SCENARIOS]
    standing = [n for n in names if n in STANDING_SCENARIOS]
    return planar, standing


def _run_compare_spatial(args: argparse.Namespace, names: list[str]) -> int:
    """``qpcom compare`` on standing scenarios: the rows of :mod:`qpcom.harness.spatial`."""
    parser: argparse.ArgumentParser = args.parser
    protocols = _split(args.protocol) or ["radial"]
    bad = [p for p in protocols if p not in GROUND_PROTOCOLS]
    if bad or len(protocols) != 1:
        parser.error(
            f"argument --protocol: standing figures take one of {', '.join(GROUND_PROTOCOLS)}, "
            f"got {', '.join(protocols)}"
        )
    finishes = _split(args.finish)
    if finishes is not None and (len(finishes) != 1 or finishes[0] not in ("raw", "newton")):
        parser.error(f"argument --finish: standing figures take one of raw, newton, got {finishes}")
    inside = 0 if args.inside is None else args.inside
    radius = 1.0 if args.radius is None else args.radius
    if inside < 0:
        parser.error(f"argument --inside: expected an integer >= 0, got {inside}")
    if not radius > 0:
        parser.error(f"argument --radius: expected a positive length, got {radius}")
    options: dict[str, Any] = (
        {} if finishes is None else {"finish": None if finishes[0] == "raw" else "newton"}
    )
    runs = default_runs(_split(args.method), _split(args.backend))
    for method, backend in runs:
        if method not in METHODS:
            parser.error(f"argument --method: expected one of {', '.join(METHODS)}, got {method!r}")
        if backend is not None:
            make_backend(backend)  # not installed: exit 3
    try:
        cmp = compare_spatial(
            names,
            runs,
            goals=args.goals,
            radius=radius,
            inside=inside,
            protocol=protocols[0],
            starts=GROUND_STARTS if args.starts is None else args.starts,
            seed=args.seed,
            progress=None if args.quiet else sys.stderr,
            **options,
        )
    except (UnknownNameError, InvalidInputError) as e:
        named = _flag_message(e, "compare")
        if named is None:
            raise
        parser.error(f"argument {named[0]}: {named[1]}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "spatial.md").write_text(spatial_markdown(cmp), encoding="utf-8")
        (out / "spatial.json").write_text(spatial_json(cmp), encoding="utf-8")
    if args.format == "json":
        sys.stdout.write(spatial_json(cmp))
    elif args.format == "csv":
        sys.stdout.write(csv_text([r.as_dict() for r in cmp.rows], [k for k, _ in ROW_COLUMNS]))
    else:
        sys.stdout.write(spatial_markdown(cmp))
    violated = [p for p in cmp.points if p["limit_violation"] > 0]
    failed = [p for p in cmp.points if p["status"] == "failed"]
    if violated or failed:
        print(
            f"qpcom compare: {len(violated)} standing results violate a joint limit, "
            f"{len(failed)} solves failed",
            file=sys.stderr,
        )
        return EXIT_CHECK_FAILED
    return EXIT_OK


def _explain_concave(cmp, goals: int) -> None:
    """Say on stderr why a concave outline has fewer points than ``--goals``."""
    short = sorted(
        {
            (o.scenario, o.points)
            for o in cmp.outlines
            if o.protocol == "concave" and o.points < goals
        }
    )
    if short:
        got = ", ".join(f"{name}: {n}" for name, n in short)
        print(
            f"qpcom compare: the concave protocol traced fewer points than --goals {goals} "
            f"({got}): it places floor(K/2) = {goals // 2} goals in the region's concavities "
            "(fewer when they hold fewer pixel centres) and solves each twice, from the start "
            "posture and warm-started from the doubly curved posture",
            file=sys.stderr,
        )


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
    p.set_defaults(func=_run_figures, parser=p)


def _run_figures(args: argparse.Namespace) -> int:
    src = Path(args.source)
    out = Path(args.out) if args.out else (src if src.is_dir() else src.parent)
    _probe_writable(args.parser, "--out", out)
    cmp = load_comparison(args.source, cache_dir=args.cache)
    written = save_figures(cmp, out)
    for note in cmp.notes:
        print(f"note: {note}", file=sys.stderr)
    if not written:
        print(
            f"qpcom: source: {str(src)!r}: nothing to draw (its points, effector and paths "
            "records are empty)",
            file=sys.stderr,
        )
        return EXIT_USAGE
    for path in written:
        print(path)
    return EXIT_OK


# --------------------------------------------------------------------------- interactive
def _port(text: str) -> int:
    """``--port``: an integer in [0, 65535] (0: any free port)."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer in [0, 65535], got {text!r}"
        ) from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"expected an integer in [0, 65535], got {port}")
    return port


def _check_address(parser: argparse.ArgumentParser, address: str) -> None:
    """Exit 2 naming ``--address`` unless this machine can listen on ``address``.

    The address must resolve, and one of the addresses it resolves to must be bindable
    (a socket is bound to a free port of it and closed).
    """
    try:
        infos = socket.getaddrinfo(address, None, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE)
    except (OSError, UnicodeError) as e:
        parser.error(f"argument --address: cannot resolve {address!r} ({e})")
    failure = ""
    for family, _, _, _, sockaddr in infos:
        try:
            with socket.socket(family, socket.SOCK_STREAM) as sock:
                sock.bind((sockaddr[0], 0))
            return
        except OSError as e:
            failure = str(e.strerror or e)
    parser.error(
        f"argument --address: cannot listen on {address!r} ({failure}); "
        "give an address of this machine, e.g. 127.0.0.1 or 0.0.0.0"
    )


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
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("--scenario", default="arm20", choices=list(SCENARIOS), help="scenario")
    p.add_argument("--method", default="cic-active", choices=list(METHODS), help="method")
    p.add_argument(
        "--backend",
        default=None,
        help=f"QP back end for --method qp; None means the registry's default, {DEFAULT_BACKEND}",
    )
    p.add_argument("--gui", default="auto", choices=("auto", "tk", "webagg"), help="window")
    p.add_argument("--steps-per-frame", type=int, default=3, help="solver steps per frame")
    p.add_argument("--out-dir", default=".", help="where the s key saves")
    p.add_argument("--port", type=_port, default=8988, help="WebAgg port (0: any free port)")
    p.add_argument("--address", default="127.0.0.1", help="WebAgg address to listen on")
    p.add_argument("--no-browser", action="store_true", help="WebAgg: do not open a browser")
    p.set_defaults(func=_run_interactive, parser=p)


def _run_interactive(args: argparse.Namespace) -> int:
    parser: argparse.ArgumentParser = args.parser
    if args.backend is not None or args.method == "qp":
        make_backend(args.backend)  # not installed: exit 3 before any window opens
    if args.gui != "tk":
        _check_address(parser, args.address)
    _probe_writable(parser, "--out-dir", args.out_dir)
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
_SOLVE_EPILOG = """\
exit status: 0 converged (stationarity <= tol: the goal reached, or the nearest reachable
point found); 1 did not converge: stalled (the step vanished at a non-stationary point),
max_iters (the budget ran out) or failed; 2 bad arguments; 3 solver not installed.
Postures are printed in degrees, unlimited joints wrapped to (-180, 180] (a 3-D figure's
joint by joint, a free-flyer base's position in metres); --json gives the
radians as solved.
"""


def _register_solve(sub) -> None:
    p = sub.add_parser(
        "solve",
        help="drive one scenario's moved task (its CoM, else its effector) to a goal",
        description="Drive the moved task of a named scenario (its CoM task, else its last "
        "effector task) to GOAL (x y) from its start posture, and print the result.",
        epilog=_SOLVE_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default="arm20", choices=list(SCENARIOS))
    p.add_argument("--method", default="cic-active", choices=list(METHODS))
    p.add_argument("--backend", default=None, help=f"QP back end (default {DEFAULT_BACKEND})")
    p.add_argument(
        "--goal",
        nargs=2,
        type=float,
        metavar=("X", "Y"),
        default=None,
        help="goal of the moved task; default: for a CoM task 10 units along +y (far "
        "outside every scenario's region), else the scenario's own target",
    )
    p.add_argument("--no-finish", action="store_true", help="raw method, no second-order finish")
    p.add_argument("--max-iters", type=int, default=500, help="step budget (default 500)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=_run_solve, parser=p)


def _wrapped_degrees(model, q: np.ndarray) -> list[float]:
    """``q`` in degrees, joints without limits wrapped to (-180, 180]."""
    deg = np.degrees(q)
    free = ~(np.isfinite(model.lower) & np.isfinite(model.upper))
    deg[free] = 180.0 - np.mod(180.0 - deg[free], 360.0)
    return (deg.round(4) + 0.0).tolist()  # + 0.0: no "-0.0"


def _robot_posture(model: RobotModel, q: np.ndarray) -> list[str]:
    """Lines of a 3-D figure's configuration ``q`` (nq,), joint by joint, in its units.

    A free-flyer base: its position [m] and roll, pitch, yaw [deg]; a revolute or
    continuous joint: its angle [deg]; a prismatic one: its position [m]; any other joint
    (spherical, planar, ...): its configuration entries as Pinocchio stores them.
    """
    pin = load_pinocchio()
    m = model.model
    angles: list[str] = []
    lines: list[str] = []
    for j in range(1, m.njoints):
        jm, name = m.joints[j], m.names[j]
        kind = jm.shortname()
        qj = np.asarray(q[jm.idx_q : jm.idx_q + jm.nq], dtype=float)
        if kind == "JointModelFreeFlyer":
            R = pin.Quaternion(float(qj[6]), *map(float, qj[3:6])).toRotationMatrix()
            rpy = np.degrees(pin.rpy.matrixToRpy(R))
            lines.append(
                f"base       {name}: position ({qj[0]:.6f}, {qj[1]:.6f}, {qj[2]:.6f}) m, "
                f"roll/pitch/yaw ({rpy[0]:.4f}, {rpy[1]:.4f}, {rpy[2]:.4f}) deg"
            )
        elif jm.nv == 1 and ("JointModelR" in kind or kind.startswith("JointModelRevolute")):
            a = float(np.arctan2(qj[1], qj[0])) if jm.nq == 2 else float(qj[0])
            angles.append(f"{name} {np.degrees(a):.4f}")
        elif jm.nv == 1 and ("JointModelP" in kind or kind.startswith("JointModelPrismatic")):
            angles.append(f"{name} {qj[0]:.6f} m")
        else:
            angles.append(f"{name} {np.round(qj, 6).tolist()}")
    return lines + ["joints     " + ", ".join(angles) + " (deg unless said)"]


def _run_solve(args: argparse.Namespace) -> int:
    sc = scenario(args.scenario)
    level = moved_level(sc.tasks)
    task = sc.tasks[level]
    goal = args.goal
    if goal is None and task.kind == "com":
        goal = [0.0, 10.0]
    tasks = list(sc.tasks)
    if goal is not None:
        tasks[level] = task.retarget(goal)
    options = {**sc.solve_options, "max_iters": args.max_iters}  # the scenario's, then flags
    options["finish"] = None if args.no_finish else "newton"
    res = solve(sc.model, tasks, sc.q0, method=args.method, backend=args.backend, **options)
    backend = res.backend if res.backend or res.method != "qp" else DEFAULT_BACKEND
    frames = sc.model.frames(sc.model.check_posture(res.q))
    point = np.asarray(tasks[level].value(sc.model, frames), dtype=float)
    com = sc.model.com(res.q)
    if args.json:
        doc = {
            "scenario": sc.name,
            "method": res.method,
            "backend": backend,
            "task": tasks[level].kind,
            "goal": np.asarray(
                getattr(tasks[level], "goal", getattr(tasks[level], "target", None)), dtype=float
            ).tolist(),
            "status": res.status.value,
            "iterations": res.iterations,
            "q": res.q.tolist(),
            "point": point.tolist(),
            "com": com.tolist(),
            "stationarity": res.stationarity,
            "errors": [e.tolist() for e in res.errors],
            "at_limits": res.at_limits,
            "seconds": res.seconds,
        }
        json.dump(doc, sys.stdout, indent=2)
        sys.stdout.write("\n")
    else:
        print(f"scenario   {sc.name}: {sc.description}")
        print(f"method     {res.method}" + (f" ({backend})" if backend else ""))
        print(
            f"status     {res.status.value} after {res.iterations} steps "
            f"({res.newton_steps} Newton), {res.seconds * 1e3:.2f} ms"
        )
        if tasks[level].kind != "com":
            print(f"{tasks[level].kind:10s} ({point[0]:.9f}, {point[1]:.9f})")
        print(f"CoM        ({com[0]:.9f}, {com[1]:.9f})")
        print("errors     " + ", ".join(f"{x:.9f}" for x in res.error_norms))
        print(f"stationarity {res.max_stationarity:.2e} (length^2/rad)")
        if isinstance(sc.model, RobotModel):
            for line in _robot_posture(sc.model, res.q):
                print(line)
        else:
            print(f"posture    {_wrapped_degrees(sc.model, res.q)} deg")
        print(f"at limits  {res.at_limits or 'none'}")
    return EXIT_OK if res.status.value == "converged" else EXIT_CHECK_FAILED


# --------------------------------------------------------------------------- scenarios
def _register_scenarios(sub) -> None:
    p = sub.add_parser("scenarios", help="list the named scenarios")
    p.set_defaults(func=_run_scenarios, parser=p)


def _run_scenarios(args: argparse.Namespace) -> int:
    for name, make in SCENARIOS.items():
        try:
            sc = make()
        except OptionalDependencyError:
            print(f"{name:18s} (a standing figure in 3-D: needs pip install 'qpcom[robots]')")
            continue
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
    command: str | None = None
    saved_format = warnings.formatwarning
    warnings.formatwarning = _one_line_warning  # restored below: library users keep theirs
    try:
        args, extra = parser.parse_known_args(argv)
        command = getattr(args, "command", None)
        if extra:  # the subcommand's usage, not the top-level one, says what is wrong
            getattr(args, "parser", parser).error(f"unrecognized arguments: {' '.join(extra)}")
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return EXIT_USAGE
        return int(args.func(args))
    except KeyboardInterrupt:
        print("qpcom: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except QpcomError as e:
        named = _flag_message(e, command)
        text = str(e) if named is None else f"argument {named[0]}: {named[1]}"
        print(f"qpcom: {text}", file=sys.stderr)
        return EXIT_MISSING_SOLVER if isinstance(e, OptionalDependencyError) else EXIT_USAGE
    finally:
        warnings.formatwarning = saved_format


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
