"""Regenerate every committed comparison result with one command.

    python comparisons/run_all.py            # default run + protocols run, into results/
    python comparisons/run_all.py --cold     # also time a first run (references rebuilt)
    python comparisons/run_all.py --figures-only  # redraw the PNGs from the saved results

What it does:

1. ``qpcom compare --out comparisons/results`` — the default comparison (every method and
   installed QP back end, raw and finished, on every scenario; the headline tables, the
   paper's claims and figures), timed ``--repeat`` times (median reported).
2. ``qpcom compare --protocol radial,continuation,concave`` on the border scenarios with
   the pseudo-inverse method of the project and the fastest QP route, into
   ``comparisons/results/protocols`` — inner borders, folds and lobes.
3. ``timing.json`` in the results: wall times of each run (and of a first run with
   ``--cold``: an empty temporary cache, so the regions shipped with the package are
   loaded and only the others are built, in parallel when cores are free), the command
   lines, the cores used, the versions and the machine.

The reference regions of the default scenarios ship with the package
(``qpcom/region/data``); others are cached (``$QPCOM_CACHE`` or ``~/.cache/qpcom``), so
only the first run that needs them builds them.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MPLBACKEND", "Agg")

from qpcom.cli import main as qpcom_main  # noqa: E402 (after the matplotlib back end)
from qpcom.harness.references import free_cores  # noqa: E402
from qpcom.harness.tables import environment  # noqa: E402
from qpcom.methods.qp import backends  # noqa: E402

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"


def _run(argv: list[str]) -> tuple[int, float, str]:
    """Run ``qpcom`` in-process; return (exit code, wall seconds, stdout)."""
    buf = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(buf):
        code = qpcom_main(argv)
    return code, time.perf_counter() - t0, buf.getvalue()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(RESULTS), help="results directory")
    ap.add_argument("--repeat", type=int, default=1, help="timed repeats of the default run")
    ap.add_argument(
        "--cold",
        action="store_true",
        help="also time a first run with the references rebuilt (slow)",
    )
    ap.add_argument("--skip-protocols", action="store_true", help="only the default run")
    ap.add_argument(
        "--figures-only",
        action="store_true",
        help="only redraw the figures from the saved compare.json (references from the cache)",
    )
    args = ap.parse_args()
    if args.figures_only:
        code = qpcom_main(["figures", args.out])
        if code == 0 and (Path(args.out) / "protocols" / "compare.json").exists():
            code = qpcom_main(["figures", str(Path(args.out) / "protocols")])
        return code

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    timing: dict = {"environment": environment(), "cores_used": free_cores(), "runs": []}

    if args.cold:
        with tempfile.TemporaryDirectory() as cache:
            argv = ["compare", "--quiet", "--no-figures", "--cache", cache]
            code, secs, _ = _run(argv)
            timing["runs"].append(
                {
                    "what": "first run, empty cache (shipped references loaded, others built)",
                    "argv": argv,
                    "exit": code,
                    "seconds": [secs],
                }
            )
            print(f"cold first run: {secs:.1f} s (exit {code})", file=sys.stderr)

    argv = ["compare", "--out", str(out)]
    times = []
    for _ in range(max(args.repeat, 1)):
        code, secs, stdout = _run(argv)
        times.append(secs)
    timing["runs"].append(
        {
            "what": "default run (warm reference cache), with figures",
            "argv": argv,
            "exit": code,
            "seconds": times,
            "median_seconds": statistics.median(times),
        }
    )
    print(stdout)
    print(
        f"default run: median {statistics.median(times):.1f} s over {len(times)} (exit {code})",
        file=sys.stderr,
    )

    if not args.skip_protocols:
        fast = [b for b in ("daqp", "proxsuite", "osqp") if b in backends.installed_backends()]
        argv = [
            "compare",
            "--scenario",
            "arm3,arm20,arm20-fixed-end",
            "--method",
            "cic-active" + (",qp" if fast else ""),
            *(["--backend", fast[0]] if fast else []),
            "--protocol",
            "radial,continuation,concave",
            "--goals",
            "32",
            "--out",
            str(out / "protocols"),
        ]
        code2, secs, _ = _run(argv)
        timing["runs"].append(
            {"what": "protocols run", "argv": argv, "exit": code2, "seconds": [secs]}
        )
        print(f"protocols run: {secs:.1f} s (exit {code2})", file=sys.stderr)

    (out / "timing.json").write_text(json.dumps(timing, indent=1) + "\n", encoding="utf-8")
    return code


if __name__ == "__main__":
    sys.exit(main())
