"""Tables of a comparison (Markdown, CSV, JSON) and the environment block of every report.

A comparison (:func:`qpcom.harness.compare.compare`) produces flat records: one per border point
and one per outline (a method, back end, finish and protocol on one scenario). This
module turns them into text without touching the numbers: every value printed is a
value of a record, formatted, never recomputed.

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

import numpy as np

__all__ = [
    "environment",
    "format_value",
    "markdown_table",
    "csv_text",
    "json_text",
    "to_jsonable",
    "environment_markdown",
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
    from importlib import metadata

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
    """What a report's numbers depend on.

    Parameters
    ----------
    tolerances : optional mapping of named tolerances and settings to record.

    Returns
    -------
    dict with ``qpcom``, ``python``, ``packages`` (name -> version, ``None`` if absent),
    ``machine`` (CPU model, cores, platform), ``date`` (UTC, ISO 8601) and ``tolerances``.
    """
    from qpcom import __version__

    return {
        "qpcom": __version__,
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
    """The environment block as Markdown lines."""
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
    """A cell: floats in ``digits`` significant digits (scientific when small), None empty."""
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
    """A GitHub Markdown table of ``columns`` of ``rows`` (missing keys print empty)."""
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
