"""Tables of a comparison (Markdown, CSV, JSON), their columns, and the environment block.

A comparison (:func:`qpcom.harness.compare.compare`) produces typed records
(:mod:`qpcom.harness.records`): one per border point, one per outline (a method, back
end, finish and protocol on one scenario), one per effector solve and per path goal.
This module turns them into text without touching the numbers: every value printed is a
field of a record, formatted, never recomputed.

The columns are the fields of the records (their docstrings say what each is, with its
unit): :data:`POINT_COLUMNS` of :class:`~qpcom.harness.records.PointRecord`,
:data:`OUTLINE_COLUMNS` of :class:`~qpcom.harness.records.OutlineSummary`,
:data:`EFFECTOR_COLUMNS` and :data:`PATH_COLUMNS`; :data:`COLUMN_HELP` explains the
headline table on ``qpcom compare --help``.

The environment block states what the numbers depend on: the qpcom, numpy, scipy and
solver versions, the driver and solver tolerances, the machine and the date.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import sys
from collections.abc import Iterable, Mapping, Sequence
from datetime import datetime, timezone
from importlib import metadata
from pathlib import Path

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.harness.records import Comparison, run_name, worst
from qpcom.region.border import moved_level
from qpcom.tasks import PostureTask

__all__ = [
    "environment",
    "environment_markdown",
    "format_value",
    "markdown_table",
    "csv_text",
    "json_text",
    "to_jsonable",
    "tables_markdown",
    "write_tables",
    "POINT_COLUMNS",
    "OUTLINE_COLUMNS",
    "HEADLINE",
    "EFFECTOR_COLUMNS",
    "PATH_COLUMNS",
    "COLUMN_HELP",
]

# Packages whose versions change the numbers of a comparison.
VERSIONED = (
    "numpy",
    "scipy",
    "qpsolvers",
    "osqp",
    "proxsuite",
    "daqp",
    "quadprog",
    "clarabel",
    "piqp",
    "matplotlib",
)


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment(tolerances: Mapping | None = None) -> dict:
    """Describe what a report's numbers depend on.

    Parameters
    ----------
    tolerances : optional mapping of named tolerances and settings to record.

    Returns
    -------
    dict with ``qpcom``, ``python``, ``packages`` (name -> version, ``None`` if absent),
    ``machine`` (CPU model, cores, platform), ``date`` (UTC, ISO 8601) and ``tolerances``.
    """
    return {
        "qpcom": _version("qpcom"),
        "python": sys.version.split()[0],
        "packages": {name: _version(name) for name in VERSIONED},
        "machine": {
            "cpu": _cpu_model(),
            "cores": os.cpu_count(),
            "platform": platform.platform(),
        },
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "tolerances": dict(tolerances or {}),
    }


def environment_markdown(env: Mapping) -> str:
    """Format the environment block as Markdown lines."""
    pk = ", ".join(f"{k} {v}" for k, v in env["packages"].items() if v is not None)
    missing = ", ".join(k for k, v in env["packages"].items() if v is None)
    m = env["machine"]
    lines = [
        f"- qpcom {env['qpcom']}, Python {env['python']}; {pk}"
        + (f" (not installed: {missing})" if missing else ""),
        f"- machine: {m['cpu']}, {m['cores']} cores, {m['platform']}",
        f"- date: {env['date']}",
    ]
    for k, v in env.get("tolerances", {}).items():
        lines.append(f"- {k}: {format_value(v)}")
    return "\n".join(lines)


def format_value(v, digits: int = 3) -> str:
    """Format a cell: floats in ``digits`` significant digits (scientific when small).

    ``None`` prints empty.
    """
    if v is None:
        return ""
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        x = float(v)
        if math.isnan(x):
            return "nan"
        if math.isinf(x):
            return "inf" if x > 0 else "-inf"
        if x == 0.0:
            return "0"
        if 1e-3 <= abs(x) < 1e5:
            return f"{x:.{digits}g}"
        return f"{x:.{max(digits - 1, 0)}e}"
    if isinstance(v, Mapping):
        return ", ".join(f"{k}={format_value(x, digits)}" for k, x in v.items())
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(format_value(x, digits) for x in v) + "]"
    return str(v)


def markdown_table(
    rows: Sequence[Mapping], columns: Sequence[str], headers: Sequence[str] | None = None
) -> str:
    """Format a GitHub Markdown table of ``columns`` of ``rows`` (missing keys empty)."""
    headers = list(headers) if headers is not None else list(columns)
    cells = [[format_value(r.get(c)) for c in columns] for r in rows]
    numeric = [
        all(
            isinstance(r.get(c), (int, float, np.integer, np.floating))
            and not isinstance(r.get(c), bool)
            for r in rows
            if r.get(c) is not None
        )
        for c in columns
    ]
    out = ["| " + " | ".join(headers) + " |"]
    out.append("|" + "|".join("---:" if num else "---" for num in numeric) + "|")
    out += ["| " + " | ".join(row) + " |" for row in cells]
    return "\n".join(out)


def _flat(v):
    if isinstance(v, (list, tuple, np.ndarray)):
        return " ".join(
            repr(float(x)) if isinstance(x, (float, np.floating)) else str(x) for x in v
        )
    if isinstance(v, Mapping):
        return json.dumps(to_jsonable(v), sort_keys=True)
    if isinstance(v, (float, np.floating)):
        return repr(float(v))
    return v


def csv_text(rows: Iterable[Mapping], columns: Sequence[str]) -> str:
    """CSV with a header row; vectors as space-separated numbers at full precision."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in rows:
        w.writerow(["" if r.get(c) is None else _flat(r.get(c)) for c in columns])
    return buf.getvalue()


def to_jsonable(obj):
    """Numpy arrays and scalars to lists and Python numbers; non-finite floats to None."""
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if hasattr(obj, "value") and isinstance(obj.value, str):  # enums
        return obj.value
    return obj


def json_text(doc) -> str:
    """One JSON document (strict: NaN and inf become null)."""
    return json.dumps(to_jsonable(doc), indent=1, allow_nan=False) + "\n"


# --------------------------------------------------------------------------- tables
POINT_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "protocol",
    "index",
    "goal",
    "q",
    "point",
    "status",
    "steps",
    "newton_steps",
    "passes_mean",
    "passes_max",
    "seconds",
    "step_seconds",
    "stationarity",
    "local_error",
    "reference_distance",
    "reference_point",
    "distance",
    "global_error",
    "limits",
    "limit_violation",
    "level_errors",
    "held_error",
    "label",
    "on_axis",
    "goal_inside",
    "start",
    "start_won",
    "starts_tried",
]
OUTLINE_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "protocol",
    "points",
    "success_rate",
    "global_error_median",
    "global_error_worst",
    "local_error_median",
    "stationarity_worst",
    "hausdorff",
    "to_outline",
    "pixel",
    "steps_median",
    "passes_mean",
    "step_seconds_median",
    "point_seconds_median",
    "outline_seconds",
    "points_per_second",
    "converged",
    "limit_violation_worst",
    "labels",
    "on_axis",
    "success_tol",
    "held_error_worst",
    "starts_tried",
    "seeded_won",
]
HEADLINE = [
    ("scenario", "scenario"),
    ("method", "method"),
    ("backend", "backend"),
    ("finish", "finish"),
    ("protocol", "protocol"),
    ("points", "pts"),
    ("success_rate", "success"),
    ("global_error_median", "glob.err med"),
    ("global_error_worst", "glob.err max"),
    ("hausdorff", "Hausdorff"),
    ("stationarity_worst", "stat. max"),
    ("steps_median", "steps med"),
    ("passes_mean", "passes/step"),
    ("step_seconds_median", "s/step"),
    ("outline_seconds", "s/outline"),
]
EFFECTOR_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "status",
    "steps",
    "distance",
    "reference_distance",
    "global_error",
    "stationarity",
    "limits",
    "limit_violation",
    "seconds",
    "point",
    "q",
]
PATH_COLUMNS = [
    "scenario",
    "method",
    "backend",
    "finish",
    "goal_index",
    "goal",
    "status",
    "steps",
    "steps_to_reach",
    "path_ratio",
    "error",
    "stationarity",
    "passes_mean",
    "seconds",
]
EFFECTOR_MARKDOWN = [
    c
    for c in EFFECTOR_COLUMNS
    if c not in ("stationarity", "limit_violation", "seconds", "point", "q")
]
"""The columns of the Fig. 5 table of ``report.md``."""
PATH_MARKDOWN = [
    c for c in PATH_COLUMNS if c not in ("goal", "stationarity", "passes_mean", "seconds")
]
"""The columns of the Fig. 2 table of ``report.md``."""

COLUMN_HELP = """\
columns of the outline table (one row per scenario, method, back end, finish, protocol):
  pts            border points traced (K goals)
  success        share of points (off a symmetry axis) whose global error is within the
                 success tolerance: max(1e-6 x reach, the reference's stated accuracy)
  glob.err       global error |p - g| - d*(g) [length]: median and worst; d*(g) is the
                 distance from the goal to the independent reference region
  Hausdorff      Hausdorff distance between the traced outline (the points p) and the
                 reference outline of the same goals (their nearest points p*) [length];
                 the CSV/JSON add to_outline, the largest distance from a traced point to
                 the whole reference outline (inner borders included), and the pixel
  stat. max      worst stationarity (projected gradient of 1/2|G - g|^2) [length^2/rad]
  steps med      median steps (simulation steps of the driver) per border point
  passes/step    mean inner solves per step (CIC passes; QP solver calls: a level kept
                 from the previous step's active set calls none, so below 1 at a border)
  s/step         median wall time of one step [s]
  s/outline      summed solve time of the whole outline [s]
  finish         raw: the method alone (finish=None); newton: with the second-order finish
Fig. 5 table (effector scenarios): distance |x - t| of the task point to its target, the
  best reachable distance d* (multi-start L-BFGS-B, independent), global error = difference.
Fig. 2 table (path scenarios): steps per goal, steps until |G - g| <= 1e-4 x reach, CoM path
  length over the straight distance (raw runs).
JSON (--format json): one document with environment, settings, claims, outlines, effector,
  paths and points (a record per border point: scenario, method, backend, protocol, goal,
  q, point, status, steps, seconds, stationarity, reference_distance, global_error, ...;
  with --starts K: start_won, which start gave the kept point, 0 = the protocol's, and
  starts_tried).
"""


def _outline_name(outline: Mapping) -> str:
    """``"arm3 qp/osqp newton radial"``: scenario, run, finish and protocol of an outline."""
    o = outline
    return f"{o['scenario']} {run_name(o['method'], o['backend'])} {o['finish']} {o['protocol']}"


def _holds_levels(cmp: Comparison, outline: Mapping) -> bool:
    """Whether the outline's scenario holds levels above its moved task."""
    sc = cmp.scenarios.get(outline["scenario"])
    if sc is None:
        return bool(outline["held_error_worst"] > 0)
    tasks = list(sc.tasks)
    return any(not isinstance(t, PostureTask) for t in tasks[: moved_level(tasks)])


def tables_markdown(cmp: Comparison) -> str:
    """Write the human report: headline table, Fig. 5 and Fig. 2 checks, claims, environment."""
    outlines = [o.as_dict() for o in cmp.outlines]
    out = ["# qpcom compare", ""]
    if outlines:
        out += ["## Border outlines", ""]
        out.append(markdown_table(outlines, [c for c, _ in HEADLINE], [h for _, h in HEADLINE]))
        out.append("")
        folds = [o for o in outlines if o["labels"]["fold"] or o["labels"]["local"]]
        if folds:
            out.append(
                "Points labelled fold (stationary, goal inside the region) or local (stationary "
                "on another arc): "
                + "; ".join(
                    f"{_outline_name(o)}: {o['labels']['fold']} fold, {o['labels']['local']} local"
                    for o in folds
                )
            )
            out.append("")
        held = [o for o in outlines if _holds_levels(cmp, o)]
        if held:
            out.append(
                "Held levels (the non-posture levels above the moved task), worst error over "
                "the outline's points [length]: "
                + "; ".join(
                    f"{_outline_name(o)}: {format_value(o['held_error_worst'])}" for o in held
                )
            )
            out.append("")
        multi = [o for o in outlines if o["starts_tried"] > 1]
        if multi:
            out.append(
                "Multi-start (the protocol's start and seeded starts on the held manifold; "
                "the stationary point with the least task error kept): "
                + "; ".join(
                    f"{_outline_name(o)}: {o['starts_tried']} starts, a seeded start kept on "
                    f"{o['seeded_won']} of {o['points']}"
                    for o in multi
                )
            )
            out.append("")
    if cmp.effector:
        out += ["## Fig. 5: effector to an unreachable target", ""]
        out += [markdown_table([r.as_dict() for r in cmp.effector], EFFECTOR_MARKDOWN), ""]
    if cmp.paths:
        out += ["## Fig. 2: CoM through successive goals", ""]
        out += [markdown_table([r.as_dict() for r in cmp.paths], PATH_MARKDOWN), ""]
    if cmp.notes:
        out += ["## Not measured", ""] + [f"- {n}" for n in cmp.notes] + [""]
    out += ["## The paper's claims", ""]
    c = cmp.claims.get("cic_passes")
    if c and c["measured"]:
        out += [f'CIC inner passes. Paper: "{c["paper"]}". Measured ({c["how"]}):', ""]
        out += [
            markdown_table(
                c["measured"],
                [
                    "method",
                    "steps",
                    "steps_at_limits",
                    "one_resolve_share",
                    "passes_hist",
                    "passes_max",
                ],
            ),
            "",
        ]
    c = cmp.claims.get("fig2_paths")
    if c and c["measured"]:
        rows = c["measured"]
        by: dict[str, list[dict]] = {}
        for r in rows:
            by.setdefault(run_name(r["method"], r["backend"]), []).append(r)
        summary = [
            {
                "method": k,
                "goals": len(v),
                "steps_to_reach_max": max(
                    (x["steps_to_reach"] for x in v if x["steps_to_reach"] is not None),
                    default=None,
                ),
                "unreached": sum(x["steps_to_reach"] is None for x in v),
                "path_ratio_max": worst([x["path_ratio"] for x in v]),
            }
            for k, v in by.items()
        ]
        out += [f'Fig. 2. Paper: "{c["paper"]}". Measured ({c["how"]}):', ""]
        out += [
            markdown_table(
                summary, ["method", "goals", "steps_to_reach_max", "unreached", "path_ratio_max"]
            ),
            "",
        ]
    c = cmp.claims.get("arm20_speed")
    if c and c["measured"]:
        out += [f'Speed. Paper: "{c["paper"]}". Measured ({c["how"]}):', ""]
        out += [
            markdown_table(
                c["measured"],
                [
                    "method",
                    "backend",
                    "finish",
                    "protocol",
                    "points",
                    "outline_seconds",
                    "points_per_second",
                    "steps_per_second",
                ],
            ),
            "",
        ]
    out += [
        "## Environment",
        "",
        environment_markdown(cmp.environment),
        f"- comparison wall time: {format_value(cmp.seconds)} s",
        "",
    ]
    return "\n".join(out)


def json_doc(cmp: Comparison) -> dict:
    """Return the ``compare.json`` document of a comparison (:meth:`Comparison.as_dict`)."""
    return cmp.as_dict()


def write_tables(cmp: Comparison, out_dir) -> list[Path]:
    """Write the tables of ``cmp`` into ``out_dir``; return the paths written.

    ``report.md``, ``outlines.csv``, ``points.csv``, ``effector.csv``, ``paths.csv`` and
    ``compare.json``.

    Raises
    ------
    InvalidInputError
        ``out_dir`` is not a writable directory.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InvalidInputError(
            f"--out: expected a writable directory, got {str(out)!r}: {e}"
        ) from e
    files = {
        "report.md": tables_markdown(cmp),
        "outlines.csv": csv_text([o.as_dict() for o in cmp.outlines], OUTLINE_COLUMNS),
        "points.csv": csv_text([r.as_dict() for r in cmp.points], POINT_COLUMNS),
        "effector.csv": csv_text([r.as_dict() for r in cmp.effector], EFFECTOR_COLUMNS),
        "paths.csv": csv_text([r.as_dict() for r in cmp.paths], PATH_COLUMNS),
        "compare.json": json_text(json_doc(cmp)),
    }
    written = []
    for name, text in files.items():
        p = out / name
        p.write_text(text, encoding="utf-8")
        written.append(p)
    return written
