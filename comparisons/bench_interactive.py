"""Frames per second of the interactive session on arm20, for every method (issue 5).

A drag path is replayed through the session's own event handlers: each point becomes a
``motion_notify_event`` on an Agg canvas, and the session does what it does in a window,
i.e. up to ``steps_per_frame`` solver steps from the current posture, the trail, the
in-place artist update and the render (blitting the moving artists over the saved
background, as on TkAgg). The frames are replayed back to back, so
``fps = frames / wall time`` is the throughput of the update code; the median over
``--repeats`` replays is reported, with the solver's share of a frame.

The default path is synthetic and seeded (not a human recording): from the start CoM it
sweeps twice round arm20's region, partly just outside its border and partly far out,
with a little jitter, as a designer tracing the border does. ``--path FILE`` replays a
drag recorded in the window instead (the ``*-drag.csv`` the ``s`` key writes).

Also measured for cic-active: the same replay with full redraws (no blitting), which is
what the WebAgg back end does.

Run::

    python comparisons/bench_interactive.py            # writes comparisons/results/bench_interactive.md
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")

import scipy  # noqa: E402
from matplotlib.backend_bases import MouseEvent  # noqa: E402

import qpcom  # noqa: E402
from qpcom.driver import METHODS  # noqa: E402
from qpcom.errors import QpcomError  # noqa: E402
from qpcom.methods.qp.backends import installed_backends  # noqa: E402
from qpcom.scenarios import scenario  # noqa: E402
from qpcom.viz.interactive.session import InteractiveSession  # noqa: E402
from qpcom.viz.interactive.view import make_figure  # noqa: E402

RESULTS = Path(__file__).with_name("results") / "bench_interactive.md"


def synthetic_path(n: int, seed: int = 0) -> np.ndarray:
    """Make a seeded drag path (n, 2): two loops round arm20's region, near and far."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 4.0 * np.pi, n)
    radius = 0.55 + 0.25 * np.sin(0.5 * t) ** 2  # 0.55 (just outside) .. 0.80 (far)
    path = np.column_stack((0.3 + radius * np.cos(t), radius * np.sin(t)))
    path += rng.normal(0.0, 0.004, path.shape)
    lead = np.linspace([0.5, 0.0], path[0], 10)  # press at the CoM, then move out
    return np.vstack((lead, path))


def recorded_path(file: Path) -> np.ndarray:
    """Read the press and move points of a drag CSV written by the session's ``s`` key."""
    rows = [r.split(",") for r in file.read_text().splitlines()[1:] if r]
    pts = [(float(r[2]), float(r[3])) for r in rows if r[1] in ("press", "move")]
    if len(pts) < 2:
        raise SystemExit(f"--path {file}: expected at least 2 press/move rows, got {len(pts)}")
    return np.array(pts)


def replay(method: str, path: np.ndarray, *, blit: bool, steps: int, backend=None, tk=None) -> dict:
    """One replay; returns frames, wall seconds and the solver's seconds.

    With ``tk`` (a ``tkinter.Tk`` root) the figure lives in a real TkAgg canvas and each
    frame also lets Tk process its events and paint (``root.update()``).
    """
    sc = scenario("arm20")
    fig, ax = make_figure(sc)
    if tk is not None:
        from matplotlib.backends.backend_tkagg import FigureCanvasTkAgg

        for child in tk.winfo_children():
            child.destroy()
        tkcanvas = FigureCanvasTkAgg(fig, master=tk)
        tkcanvas.get_tk_widget().pack()
    s = InteractiveSession(
        sc, method=method, backend=backend, steps_per_frame=steps, fig=fig, ax=ax
    )
    s.connect()
    if not blit:
        s.view.use_blit = False
    canvas = s.view.fig.canvas
    canvas.draw()  # the window's first full draw (saves the background)
    if tk is not None:
        tk.update()
    pix = s.view.ax.transData.transform(path)
    solver = 0.0
    frames = 0
    t0 = time.perf_counter()
    MouseEvent("button_press_event", canvas, *pix[0], button=1)._process()
    for x, y in pix[1:]:
        MouseEvent("motion_notify_event", canvas, x, y)._process()
        if tk is not None:
            tk.update()
        if s.last is not None:
            solver += s.last.seconds
        frames += 1
    wall = time.perf_counter() - t0
    MouseEvent("button_release_event", canvas, *pix[-1], button=1)._process()
    return {
        "frames": frames + 1,
        "wall": wall,
        "solver": solver,
        "trail": len(s.trail),
        "message": s.message,
    }


def machine() -> str:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.system()} {platform.machine()}, {cpu}, {os.cpu_count()} logical CPUs"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--frames", type=int, default=300, help="synthetic path length")
    ap.add_argument("--steps-per-frame", type=int, default=3)
    ap.add_argument("--path", type=Path, default=None, help="a recorded *-drag.csv to replay")
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument(
        "--tk",
        action="store_true",
        help="also replay cic-active in a real TkAgg canvas (needs a display, e.g. Xvfb)",
    )
    args = ap.parse_args(argv)

    path = recorded_path(args.path) if args.path else synthetic_path(args.frames)
    source = (
        f"recorded drag {args.path}" if args.path else f"synthetic seeded path, {len(path)} points"
    )
    runs: list[tuple[str, str | None, bool | str]] = [(m, None, True) for m in METHODS if m != "qp"]
    runs += [("qp", b, True) for b in installed_backends() if ":" not in b]
    runs.append(("cic-active", None, False))
    tk_root = None
    if args.tk:
        import tkinter

        try:
            tk_root = tkinter.Tk()
        except tkinter.TclError as e:
            raise SystemExit(
                f"--tk: no display ({e}); run under Xvfb: xvfb-run -a python ..."
            ) from e
        runs.append(("cic-active", None, "tk"))

    replay("cic-active", path[:20], blit=True, steps=args.steps_per_frame)  # warm-up
    rows = []
    for method, backend, blit in runs:
        reps = args.repeats if blit else max(1, min(3, args.repeats))
        results = []
        for _ in range(reps):
            try:
                results.append(
                    replay(
                        method,
                        path,
                        blit=bool(blit),
                        steps=args.steps_per_frame,
                        backend=backend,
                        tk=tk_root if blit == "tk" else None,
                    )
                )
            except QpcomError as e:
                results = []
                print(f"{method} {backend}: {e}", file=sys.stderr)
                break
        label = method + (f" ({backend})" if backend else "")
        label += {True: "", False: ", full redraw", "tk": ", TkAgg window"}[blit]
        if not results:
            rows.append((label, None))
            continue
        fps = [r["frames"] / r["wall"] for r in results]
        ms = [1e3 * r["wall"] / r["frames"] for r in results]
        solver = [1e3 * r["solver"] / r["frames"] for r in results]
        rows.append(
            (
                label,
                {
                    "fps": statistics.median(fps),
                    "fps_min": min(fps),
                    "fps_max": max(fps),
                    "ms": statistics.median(ms),
                    "solver_ms": statistics.median(solver),
                    "trail": results[0]["trail"],
                    "note": results[0]["message"],
                },
            )
        )
        r = rows[-1][1]
        print(
            f"{label:32s} {r['fps']:7.1f} fps (min {r['fps_min']:.1f}, max {r['fps_max']:.1f})  "
            f"{r['ms']:6.2f} ms/frame, solver {r['solver_ms']:5.2f} ms/frame"
        )

    lines = [
        "# Interactive session: frames per second on arm20 (issue 5)",
        "",
        "Command: `python comparisons/bench_interactive.py"
        + (f" --path {args.path}" if args.path else "")
        + f" --repeats {args.repeats} --steps-per-frame {args.steps_per_frame}"
        + (" --tk` (under Xvfb: `xvfb-run -a ...`)" if args.tk else "`"),
        "",
        f"- path: {source}; each point is one `motion_notify_event` → one frame "
        f"(up to {args.steps_per_frame} solver steps, trail, in-place artists, render); "
        "frames replayed back to back on an Agg canvas (800 × 650 px)",
        f"- {args.repeats} replays per method (3 for the full-redraw row), median; "
        "min and max across the replays",
        "- render: blitting the moving artists over the saved background (what TkAgg does), "
        "except the 'full redraw' row (what WebAgg does: it cannot blit); the 'TkAgg window' "
        "row (with `--tk`, under a display) replays into a real Tk canvas and lets Tk paint "
        "after every frame (`root.update()`)",
        f"- display: {os.environ.get('DISPLAY') or 'none'}",
        f"- machine: {machine()} (shared with other jobs while measured)",
        f"- versions: Python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, matplotlib {matplotlib.__version__}, qpcom {qpcom.__version__}",
        "",
        "| method | fps (median) | fps min–max | ms per frame | solver ms per frame | trail points |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for label, r in rows:
        if r is None:
            lines.append(f"| {label} | not available | | | | |")
        else:
            lines.append(
                f"| {label} | {r['fps']:.1f} | {r['fps_min']:.1f}–{r['fps_max']:.1f} | "
                f"{r['ms']:.2f} | {r['solver_ms']:.2f} | {r['trail']} |"
            )
    target = [r for label, r in rows if r is not None and "," not in label]
    n_methods = sum(1 for label, _ in rows if "," not in label)
    ok = all(r["fps"] >= 30.0 for r in target) and len(target) == n_methods
    lines += [
        "",
        f"Target (issue 5): >= 30 fps with every method — {'met' if ok else 'NOT met'} "
        f"(lowest median {min(r['fps'] for r in target):.1f} fps).",
        "",
    ]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
