"""Interactive identification of the CoM reachable region (the paper's title, section 5).

A designer drags the centre-of-mass goal with the mouse; every frame runs a few solver
steps from the current posture (the paper's "simulation steps") and redraws the posture
in the paper's style (:mod:`qpcom.viz.drawing`: segment width ∝ ``m_i / L_i``, CoM the large
black square, goal the light grey square). The CoM positions of successive frames
accumulate into a trail; swept outside the region, the CoM stays on the border and the
trail outlines it (the paper's Figs. 6-8).

The logic is :class:`InteractiveSession`, driven by matplotlib events
(``button_press_event``, ``motion_notify_event``, ``button_release_event``,
``key_press_event``) on any canvas, so the same code runs in a window (TkAgg), in a
browser (WebAgg, for headless servers) and headless (Agg, with synthetic events, in the
tests and in ``comparisons/bench_interactive.py``). :func:`launch_interactive` opens the
window; ``qpcom interactive`` is its command line.

One frame (:meth:`InteractiveSession.frame`)::

    res = qpcom.solve(model, tasks(goal), q, method, max_iters=steps_per_frame, ...)
    q = res.q;  trail.append(G(q))  (if the CoM moved);  update the artists in place

Between mouse events a timer keeps calling :meth:`~InteractiveSession.frame` until the
solve has settled (converged, stalled or failed), so a goal left outside ends on the
border, stationary to the solver's ``tol``.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import sys
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np

from qpcom.driver import METHODS, solve
from qpcom.errors import InvalidInputError, QpcomError, SolverNotInstalledError, UnknownNameError
from qpcom.model import PlanarTree
from qpcom.result import SolveResult, Status
from qpcom.scenarios import SCENARIOS, Scenario, custom_scenario, scenario
from qpcom.tasks import CoMTask, EffectorTask
from qpcom.validation import check_int

__all__ = [
    "InteractiveSession",
    "launch_interactive",
    "register",
    "run",
    "GUIS",
    "KEY_HELP",
    "make_figure",
    "wedge_vertices",
]

GUIS = ("auto", "tk", "webagg")
"""Window kinds of :func:`launch_interactive`: ``auto`` picks ``tk`` where a display
exists and ``webagg`` (a page served to a browser) where none does."""

KEY_HELP: tuple[tuple[str, str], ...] = (
    ("drag", "move the CoM goal (left button)"),
    ("shift/ctrl+drag", "move the effector target (stacks with an effector task)"),
    ("e", "toggle what a plain drag moves: CoM goal / effector target"),
    ("m / M", "next / previous method"),
    ("1..5", "method naive, cic, cic-clamp, cic-active, qp"),
    ("b", "next QP back end (used with method qp)"),
    ("r", "toggle the reference region overlay"),
    ("c", "clear the trail"),
    ("z", "reset posture and goals to the start"),
    ("s", "save trail (CSV), figure (PNG) and recorded drag (CSV)"),
    ("h", "show / hide this help"),
    ("q", "quit"),
)

_MODIFIERS = frozenset({"shift", "control", "ctrl", "cmd", "super"})
_IDLE_STEP_LIMIT = 5000  # steps spent settling one goal before the timer gives up
_FPS_GAP = 0.5  # s: a pause longer than this between two draws is not a frame interval
_TRAIL_COLOR = "#1f6fb4"
_REF_COLOR = "#2a9d55"
_EFFECTOR_COLOR = "#7b3fa0"


# ----------------------------------------------------------------------------- geometry
def wedge_vertices(model: PlanarTree, q, width: float | None = None) -> np.ndarray:
    """Vertices of every segment's wedge: :func:`qpcom.viz.drawing.wedge_vertices` (one
    geometry for the static and the interactive drawing).

    Returns
    -------
    (n, 3, 2) array [length].
    """
    from qpcom.viz.drawing import wedge_vertices as _wedges

    return _wedges(model, q, width)


def make_figure(sc: Scenario, *, figsize=(8.0, 6.5), dpi: int = 100):
    """The session's figure without pyplot: one equal-aspect Axes around the figure's reach.

    Returns ``(fig, ax)``; the Axes spans the base ± 1.1 · reach and leaves room at the
    bottom for the status line. The default width (800 px) is wider than the Tk toolbar, so
    the window's canvas keeps the figure's size.
    """
    from qpcom.viz.drawing import new_figure

    fig, ax = new_figure(figsize=figsize, dpi=dpi)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.13)
    base = sc.model.frames(sc.q0).origins[sc.model.parents < 0].mean(axis=0)
    r = 1.1 * sc.model.reach
    ax.set_xlim(base[0] - r, base[0] + r)
    ax.set_ylim(base[1] - r, base[1] + r)
    ax.set_autoscale_on(False)
    ax.grid(True, lw=0.3, color="0.85")
    ax.apply_aspect()  # final Axes box now, so data <-> pixel transforms hold before a draw
    return fig, ax


# ----------------------------------------------------------------------------- adapters
def _qp_available() -> bool:
    """Whether the QP formulation (:mod:`qpcom.methods.qp`) is part of this installation."""
    return importlib.util.find_spec("qpcom.methods.qp") is not None


def _backend_names() -> list[str]:
    """Installed QP back ends, from :mod:`qpcom.methods.qp.backends` when it exists, else qpsolvers."""
    try:
        mod = importlib.import_module("qpcom.methods.qp.backends")
    except ImportError:
        mod = None
    if mod is not None:
        for attr in ("installed_backends", "available_backends", "installed", "BACKENDS"):
            obj = getattr(mod, attr, None)
            if obj is None:
                continue
            with contextlib.suppress(Exception):
                names = obj() if callable(obj) else obj
                names = [str(n) for n in names]
                if names:
                    return names
    try:
        import qpsolvers
    except ImportError:
        return []
    rename = {"proxqp": "proxsuite"}
    return [rename.get(s, s) for s in qpsolvers.available_solvers]


def _reference_outlines(mod, sc: Scenario) -> list[np.ndarray]:
    """Polylines (m, 2) of the reference region's border.

    Uses ``mod.reference_region(scenario).outline()`` (:mod:`qpcom.region.reference`, computed
    without the solvers under test and cached on disk); a plain (m, 2) array or a list of
    them is accepted as well. Raises :class:`InvalidInputError` for anything else.
    """
    region = mod.reference_region(sc)
    out = region.outline() if hasattr(region, "outline") else region
    if isinstance(out, np.ndarray) and out.ndim == 2:
        out = [out]
    lines = [np.asarray(p, dtype=float) for p in out]
    for p in lines:
        if p.ndim != 2 or p.shape[1] != 2:
            raise InvalidInputError(
                f"reference outline: expected polylines of shape (m, 2), got {p.shape}"
            )
    return lines


def _event_modifiers(event) -> set[str]:
    mods = set(getattr(event, "modifiers", None) or ())
    key = getattr(event, "key", None) or ""
    mods.update(k for k in key.split("+") if k)
    return mods


# ----------------------------------------------------------------------------- session
class InteractiveSession:
    """Drag-the-goal identification of the reachable region, driven by matplotlib events.

    Parameters
    ----------
    sc : the scenario (a :class:`~qpcom.scenarios.Scenario`; a model is wrapped with
        :func:`~qpcom.scenarios.custom_scenario`). Its stack must contain a CoM task, or
        an effector task (then the mouse drags the effector target).
    method : a :data:`qpcom.driver.METHODS` name.
    backend : QP back end for ``method="qp"`` (``None``: the QP module's default).
    steps_per_frame : solver steps per frame at most (``max_iters`` of each
        :func:`qpcom.solve` call), >= 1.
    fig, ax : a figure to draw in; default :func:`make_figure`.
    out_dir : where ``s`` saves the trail, the figure and the recorded drag.
    autodraw : call ``canvas.draw_idle()`` at the end of each frame (off in tests that
        only check the logic; an Agg canvas then renders synchronously).
    solve_options : further keywords of :func:`qpcom.solve` (``max_step``, ``damping``,
        ``tol``, ``finish``, ``safeguard``, ...); the scenario's own defaults first.

    Attributes
    ----------
    q : (n,) current posture [rad]; tasks : current stack; trail : (k, 2) CoM positions;
    method, backend : current solver; last : the last :class:`~qpcom.result.SolveResult`;
    settled : True when the last solve converged, stalled or failed (no more idle frames);
    frame_seconds : wall time of the last frame [s] (solve, artists, render);
    message : the last message shown under the status line; recording : mouse events
    ``(t [s], kind, x, y, target)`` since the start (saved with ``s``).
    """

    def __init__(
        self,
        sc: Scenario | PlanarTree,
        *,
        method: str = "cic-active",
        backend: str | None = None,
        steps_per_frame: int = 3,
        fig=None,
        ax=None,
        out_dir: str | os.PathLike = ".",
        autodraw: bool = True,
        solve_options: dict | None = None,
    ):
        if isinstance(sc, PlanarTree):
            sc = custom_scenario(sc)
        if not isinstance(sc, Scenario):
            raise InvalidInputError(
                f"sc: expected a Scenario or a PlanarTree, got {type(sc).__name__}"
            )
        if method not in METHODS:
            raise UnknownNameError("method", method, METHODS)
        if backend is not None and not isinstance(backend, str):
            raise InvalidInputError(f"backend: expected a name or None, got {backend!r}")
        self.steps_per_frame = check_int("steps_per_frame", steps_per_frame, minimum=1)
        self.scenario = sc
        self.model = sc.model
        self.com_level = next((i for i, t in enumerate(sc.tasks) if isinstance(t, CoMTask)), -1)
        self.effector_level = next(
            (i for i, t in enumerate(sc.tasks) if isinstance(t, EffectorTask)), -1
        )
        if self.com_level < 0 and self.effector_level < 0:
            raise InvalidInputError(
                "sc.tasks: expected a CoMTask or an EffectorTask to drag, got "
                + ", ".join(t.kind for t in sc.tasks)
            )
        opts = {k: v for k, v in sc.solve_options.items() if k != "max_iters"}
        opts.update(solve_options or {})
        for bad in ("method", "backend", "max_iters"):
            if bad in opts:
                raise InvalidInputError(
                    f"solve_options: {bad!r} is set by the session, got {bad}={opts[bad]!r}"
                )
        self.solve_options = opts
        self.method = method
        self.backend = backend
        self.out_dir = Path(out_dir)
        self.autodraw = bool(autodraw)
        self.drag_effector_default = self.com_level < 0
        self.dragging: str | None = None
        self.show_help = False
        self.show_reference = False
        self.message = ""
        self.last: SolveResult | None = None
        self.settled = True
        self.idle_steps = 0
        self.recording: list[tuple[float, str, float, float, str]] = []
        self.on_quit: Callable[[], None] | None = None
        self._t0 = time.perf_counter()
        self._trail: list[np.ndarray] = []
        self._background = None
        self._text_dirty = True
        self._text_time = -np.inf
        self._shown_message = ""
        self._saving = False
        self.use_blit = False
        self._frame_times: deque[float] = deque(maxlen=40)
        self._step_ms = float("nan")
        self.frame_seconds = float("nan")
        self._ref_lines = None
        self._ref_future = None
        self._push = None
        self._cids: list[int] = []
        self._timer = None
        self.reset()
        if fig is None:
            fig, ax = make_figure(sc)
        elif ax is None:
            ax = fig.axes[0] if fig.axes else fig.add_subplot(1, 1, 1)
        self.fig, self.ax = fig, ax
        if fig.canvas is None or type(fig.canvas).__name__ == "FigureCanvasBase":
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            FigureCanvasAgg(fig)
        self._build_artists()

    # ------------------------------------------------------------------ state
    @property
    def goal(self) -> np.ndarray | None:
        """The CoM goal (2,) [length], or None without a CoM task."""
        return None if self.com_level < 0 else self.tasks[self.com_level].goal.copy()

    @property
    def effector_target(self) -> np.ndarray | None:
        """The effector target (2,) [length], or None without an effector task."""
        if self.effector_level < 0:
            return None
        return self.tasks[self.effector_level].target.copy()

    @property
    def trail(self) -> np.ndarray:
        """CoM positions of the frames so far, (k, 2) [length]."""
        return np.array(self._trail).reshape(-1, 2)

    @property
    def com(self) -> np.ndarray:
        return self.model.frames(self.q).com

    def move_goal(self, xy) -> None:
        """Put the CoM goal at ``xy`` (2,); the next frames follow it."""
        if self.com_level < 0:
            raise InvalidInputError("move_goal: this scenario has no CoM task")
        self.tasks[self.com_level] = self.tasks[self.com_level].retarget(xy)
        self._unsettle()

    def move_effector(self, xy) -> None:
        """Put the effector target at ``xy`` (2,)."""
        if self.effector_level < 0:
            raise InvalidInputError("move_effector: this scenario has no effector task")
        self.tasks[self.effector_level] = self.tasks[self.effector_level].retarget(xy)
        self._unsettle()

    def reset(self) -> None:
        """Posture and goals back to the scenario's start (the trail is kept)."""
        self.q = np.array(self.scenario.q0, dtype=float)
        self.tasks = list(self.scenario.tasks)
        self._unsettle()

    def clear_trail(self) -> None:
        self._trail.clear()

    def _unsettle(self) -> None:
        self.settled = False
        self.idle_steps = 0

    def _say(self, text: str) -> None:
        self.message = text

    # ------------------------------------------------------------------ solving
    def frame(self) -> SolveResult | None:
        """Run one frame: up to ``steps_per_frame`` solver steps, trail, artists, draw.

        Returns the frame's :class:`~qpcom.result.SolveResult`, or ``None`` when the
        frame did not solve (already settled, or the method could not run: the message
        says why and the session falls back to a working method or back end).
        """
        t0 = time.perf_counter()
        res = None
        if not self.settled:
            res = self._solve()
        if res is not None:
            self.last = res
            self.q = res.q
            self.idle_steps += res.iterations
            if res.iterations:
                self._step_ms = 1e3 * float(np.median(res.step_seconds))
            if res.status is not Status.MAX_ITERS:
                self.settled = True
            if res.status is Status.FAILED:
                self._say(f"{self._solver_name()}: step failed ({res.info or 'no details'})")
            elif self.idle_steps >= _IDLE_STEP_LIMIT:
                self.settled = True
                self._say(f"not settled after {self.idle_steps} steps; drag again to go on")
            com = self.model.frames(self.q).com
            if not self._trail or not np.array_equal(self._trail[-1], com):
                self._trail.append(com.copy())
        self.update_artists()
        if self.autodraw:
            self.render()
        self._frame_times.append(time.perf_counter())
        self.frame_seconds = time.perf_counter() - t0
        return res

    def _solve(self) -> SolveResult | None:
        backend = self.backend if self.method == "qp" else None
        try:
            return solve(
                self.model,
                self.tasks,
                self.q,
                self.method,
                max_iters=self.steps_per_frame,
                backend=backend,
                **self.solve_options,
            )
        except SolverNotInstalledError as e:
            self._say(f"back end {self.backend!r}: {e}; back to the default back end")
            self.backend = None
        except ImportError as e:
            self._say(f"method {self.method!r} is not available here ({e}); back to cic-active")
            self.method = "cic-active"
        except QpcomError as e:
            self._say(f"{self._solver_name()}: {e}")
            self.settled = True
        return None

    def _solver_name(self) -> str:
        if self.method == "qp":
            return f"qp ({self.backend or 'default back end'})"
        return self.method

    # ------------------------------------------------------------------ controls
    def set_method(self, method: str) -> bool:
        """Switch the method; ``qp`` without :mod:`qpcom.methods.qp` leaves a message instead."""
        if method not in METHODS:
            raise UnknownNameError("method", method, METHODS)
        if method == "qp" and not _qp_available():
            self._say(
                "method qp: the QP formulation (qpcom.methods.qp) is not in this installation; "
                f"staying with {self.method}"
            )
            return False
        self.method = method
        self._say(f"method {self._solver_name()}")
        self._unsettle()
        return True

    def cycle_method(self, step: int = 1) -> bool:
        i = METHODS.index(self.method)
        for k in range(1, len(METHODS)):
            cand = METHODS[(i + step * k) % len(METHODS)]
            if cand != "qp" or _qp_available():
                return self.set_method(cand)
            self._say("method qp skipped: the QP formulation (qpcom.methods.qp) is not installed")
        return False

    def cycle_backend(self) -> bool:
        """Next installed QP back end; with no back end installed leave a message."""
        names = _backend_names()
        if not names:
            self._say("no QP back end installed (pip install proxsuite osqp)")
            return False
        i = names.index(self.backend) if self.backend in names else -1
        self.backend = names[(i + 1) % len(names)]
        note = "" if self.method == "qp" else " (used when the method is qp: press 5)"
        if not _qp_available():
            note = " (the QP formulation, qpcom.methods.qp, is not installed yet)"
        self._say(f"back end {self.backend}{note}")
        self._unsettle()
        return True

    def toggle_reference(self) -> bool:
        """Show or hide the reference region's outline (:mod:`qpcom.region.reference`).

        The first time, the region is computed in a background thread (it can take a
        while before it is cached); the overlay appears at the first frame after it is
        ready (:meth:`poll_reference`), and the window stays responsive meanwhile.
        """
        if self.show_reference:
            self.show_reference = False
            self._say("reference region hidden")
            self._set_reference_visible()
            return True
        if self._ref_lines is None and self._ref_future is None:
            try:
                mod = importlib.import_module("qpcom.region.reference")
            except ImportError:
                self._say("reference region unavailable: qpcom.region.reference is not installed")
                return False
            from concurrent.futures import ThreadPoolExecutor

            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="qpcom-reference")
            self._ref_future = pool.submit(_reference_outlines, mod, self.scenario)
            pool.shutdown(wait=False)
            self.show_reference = True
            self._say("computing the reference region (cached after the first time)...")
            self.poll_reference()
            return True
        self.show_reference = True
        if self._ref_lines is not None:
            self._say("reference region shown (green)")
            self._set_reference_visible()
        return True

    def poll_reference(self, timeout: float = 0.0) -> bool:
        """Add the reference overlay once its computation has finished.

        Returns True when the overlay exists. ``timeout`` [s] waits for it (0: just look).
        """
        fut = self._ref_future
        if self._ref_lines is not None or fut is None:
            return self._ref_lines is not None
        from concurrent.futures import TimeoutError as FutureTimeout

        try:
            outlines = fut.result(timeout=timeout)
        except FutureTimeout:
            return False
        except Exception as e:  # noqa: BLE001  (any failure of the other module becomes a message)
            self._ref_future = None
            self.show_reference = False
            self._say(f"reference region unavailable: {type(e).__name__}: {e}")
            return False
        self._ref_future = None
        self._ref_lines = [
            self.ax.plot(p[:, 0], p[:, 1], "-", lw=1.2, color=_REF_COLOR, zorder=1.5)[0]
            for p in outlines
        ]
        self._say("reference region shown (green)" if self.show_reference else self.message)
        self._set_reference_visible()
        return True

    def _set_reference_visible(self) -> None:
        for line in self._ref_lines or ():
            line.set_visible(self.show_reference)
        if self._cids:
            self.redraw()

    def toggle_help(self) -> None:
        """Show or hide the key help (drawn in the static layer: a full redraw)."""
        self.show_help = not self.show_help
        self._help.set_visible(self.show_help)
        if self._cids:
            self.redraw()

    def toggle_drag_target(self) -> None:
        if self.effector_level < 0 or self.com_level < 0:
            self._say("only one target to drag in this scenario")
            return
        self.drag_effector_default = not self.drag_effector_default
        self._say(
            "a drag moves the " + ("effector target" if self.drag_effector_default else "CoM goal")
        )

    def save(self, prefix: str | None = None) -> tuple[Path, Path, Path]:
        """Write the trail (CSV ``x,y``), the figure (PNG) and the recorded drag (CSV).

        Files go to :attr:`out_dir` as ``<prefix>-trail.csv``, ``<prefix>.png`` and
        ``<prefix>-drag.csv``; the default prefix is ``<scenario>-<k>`` with the first
        unused ``k``. Returns the three paths.
        """
        self.out_dir.mkdir(parents=True, exist_ok=True)
        if prefix is None:
            k = 1
            while (self.out_dir / f"{self.scenario.name}-{k}-trail.csv").exists():
                k += 1
            prefix = f"{self.scenario.name}-{k}"
        trail_path = self.out_dir / f"{prefix}-trail.csv"
        png_path = self.out_dir / f"{prefix}.png"
        drag_path = self.out_dir / f"{prefix}-drag.csv"
        np.savetxt(trail_path, self.trail, delimiter=",", header="x,y", comments="", fmt="%.12g")
        with drag_path.open("w") as f:
            f.write("t,kind,x,y,target\n")
            for t, kind, x, y, target in self.recording:
                f.write(f"{t:.6f},{kind},{x:.12g},{y:.12g},{target}\n")
        self._saving = True
        try:
            for a in self._dynamic + self._texts:
                a.set_animated(False)
            self.fig.savefig(png_path, dpi=self.fig.dpi)
        finally:
            for a in self._dynamic + self._texts:
                a.set_animated(True)
            self._saving = False
        if self.use_blit:
            self.redraw()
        self._say(f"saved {trail_path}, {png_path} and {drag_path}")
        return trail_path, png_path, drag_path

    # ------------------------------------------------------------------ events
    def connect(self, canvas=None) -> None:
        """Listen to mouse and key events of ``canvas`` (default the figure's)."""
        canvas = canvas or self.fig.canvas
        self.disconnect()
        self._canvas = canvas
        self.use_blit = bool(canvas.supports_blit)
        self._push = None
        if (
            not self.use_blit
            and hasattr(canvas, "get_diff_image")
            and hasattr(canvas, "_png_is_old")
        ):
            # WebAgg cannot blit to a screen, but it sends the browser the pixels that
            # changed in its Agg buffer: paint the moving artists there and push the diff
            self.use_blit = True
            self._push = lambda: (
                setattr(canvas, "_png_is_old", True),
                canvas.manager.refresh_all(),
            )
        self._background = None
        self._cids = [
            canvas.mpl_connect("button_press_event", self.on_press),
            canvas.mpl_connect("motion_notify_event", self.on_motion),
            canvas.mpl_connect("button_release_event", self.on_release),
            canvas.mpl_connect("key_press_event", self.on_key),
            canvas.mpl_connect("draw_event", self._on_draw),
        ]

    def disconnect(self) -> None:
        canvas = getattr(self, "_canvas", None)
        for cid in self._cids:
            canvas.mpl_disconnect(cid)
        self._cids = []

    def start_timer(self, interval_ms: int = 15) -> None:
        """Keep solving between mouse events until the posture has settled."""
        self._timer = self.fig.canvas.new_timer(interval=interval_ms)
        self._timer.add_callback(self.idle)
        self._timer.start()

    def idle(self) -> None:
        """Timer callback: one more frame while the solve has not settled; pick up the
        reference overlay when its computation finishes."""
        if self._ref_future is not None and self._ref_future.done():
            self.poll_reference()
            self.refresh()
        if not self.settled:
            self.frame()

    def _toolbar_busy(self) -> bool:
        tb = getattr(self.fig.canvas, "toolbar", None)
        return bool(str(getattr(tb, "mode", "") or ""))

    def _record(self, kind: str, event) -> None:
        self.recording.append(
            (
                time.perf_counter() - self._t0,
                kind,
                float(event.xdata),
                float(event.ydata),
                self.dragging or "",
            )
        )

    def _move_dragged(self, event) -> None:
        xy = (float(event.xdata), float(event.ydata))
        if self.dragging == "effector":
            self.move_effector(xy)
        else:
            self.move_goal(xy)

    def on_press(self, event) -> None:
        """Left button in the Axes: the goal (or, with a modifier, the effector target)
        jumps to the pointer and follows it until release."""
        if event.inaxes is not self.ax or event.xdata is None or self._toolbar_busy():
            return
        if event.button is not None and event.button != 1:
            return
        modified = bool(_event_modifiers(event) & _MODIFIERS)
        effector = self.drag_effector_default != modified
        if effector and self.effector_level < 0:
            effector = False
        if not effector and self.com_level < 0:
            effector = True
        self.dragging = "effector" if effector else "com"
        self._record("press", event)
        self._move_dragged(event)
        self.frame()

    def on_motion(self, event) -> None:
        if self.dragging is None or event.inaxes is not self.ax or event.xdata is None:
            return
        self._record("move", event)
        self._move_dragged(event)
        self.frame()

    def on_release(self, event) -> None:
        if self.dragging is not None and event.xdata is not None:
            self._record("release", event)
        self.dragging = None

    def on_key(self, event) -> bool:
        """Handle one key (see :data:`KEY_HELP`); returns whether it was one of ours."""
        key = event.key or ""
        digits = {str(i + 1): m for i, m in enumerate(METHODS)}
        if key == "h":
            self.toggle_help()
        elif key == "m":
            self.cycle_method(+1)
        elif key == "M":
            self.cycle_method(-1)
        elif key in digits:
            self.set_method(digits[key])
        elif key == "b":
            self.cycle_backend()
        elif key == "r":
            self.toggle_reference()
        elif key == "c":
            self.clear_trail()
            self._say("trail cleared")
        elif key == "z":
            self.reset()
            self._say("posture and goals reset")
        elif key == "s":
            self.save()
        elif key == "e":
            self.toggle_drag_target()
        elif key == "q":
            if self.on_quit is not None:
                self.on_quit()
            return True
        else:
            return False
        self.refresh()
        return True

    def refresh(self) -> None:
        """Redraw the current state without solving (the timer resumes the solving)."""
        self.update_artists(force_text=True)
        if self.autodraw:
            self.render()

    def _on_draw(self, event) -> None:
        """After a full redraw: keep the static background, paint the moving artists."""
        canvas = self.fig.canvas
        if self._saving or not self.use_blit or event.canvas is not canvas:
            return
        self._background = canvas.copy_from_bbox(self.fig.bbox)
        for a in self._dynamic + self._texts:
            self.fig.draw_artist(a)
        self._text_dirty = False

    def render(self) -> None:
        """Show the current state.

        Where the canvas can blit (Agg, TkAgg): restore the Axes from the saved background,
        paint the moving artists and blit the Axes; the status strip below is repainted
        only when its text changed. Elsewhere (WebAgg): a full redraw (``draw_idle``).
        """
        canvas = self.fig.canvas
        if not (self.use_blit and self._background is not None):
            canvas.draw_idle()
            return
        box = self.ax.bbox
        canvas.restore_region(self._background, bbox=box.extents)
        for a in self._dynamic:
            self.fig.draw_artist(a)
        if self._push is None:
            canvas.blit(box)
        if self._text_dirty:
            from matplotlib.transforms import Bbox

            strip = Bbox([[0.0, 0.0], [self.fig.bbox.x1, box.y0]])
            canvas.restore_region(self._background, bbox=strip.extents)
            for a in self._texts:
                self.fig.draw_artist(a)
            if self._push is None:
                canvas.blit(strip)
            self._text_dirty = False
        if self._push is not None:
            self._push()

    def redraw(self) -> None:
        """Full redraw (after a change of the static layer: help, reference overlay)."""
        self._background = None
        self.fig.canvas.draw_idle()

    # ------------------------------------------------------------------ drawing
    def _build_artists(self) -> None:
        from qpcom.viz.drawing import draw_posture

        ax = self.ax
        n = self.model.n
        arts = draw_posture(
            ax, self.model, self.q, goal=self.goal if self.goal is not None else None
        )
        self._polys = arts[:n]
        self._joints = arts[n]
        rects = arts[n + 1 :]
        self._goal_sq = rects[0] if self.goal is not None else None
        self._com_sq = rects[-1]
        self._base_color = self._polys[0].get_facecolor()
        side = 0.05 * self.model.reach
        self._goal_half = 0.35 * side
        self._com_half = 0.5 * side
        (self._trail_line,) = ax.plot(
            [], [], "-", lw=0.9, color=_TRAIL_COLOR, marker=".", ms=2.0, zorder=1.8
        )
        (self._eff_mark,) = ax.plot([], [], "x", ms=9, mew=2.0, color=_EFFECTOR_COLOR, zorder=5)
        self._status = self.fig.text(0.01, 0.045, "", family="monospace", fontsize=8, va="bottom")
        self._msg = self.fig.text(
            0.01, 0.01, "", family="monospace", fontsize=8, va="bottom", color="#9a3412"
        )
        help_lines = [f"{k:>15s}  {v}" for k, v in KEY_HELP]
        self._help = ax.text(
            0.02,
            0.98,
            "keys\n" + "\n".join(help_lines),
            transform=ax.transAxes,
            va="top",
            ha="left",
            family="monospace",
            fontsize=7.5,
            zorder=10,
            visible=False,
            bbox={"boxstyle": "round", "fc": "white", "ec": "0.5", "alpha": 0.92},
        )
        ax.set_title(f"{self.scenario.name}: {self.scenario.description}", fontsize=9)
        self._dynamic = [
            self._trail_line,
            *self._polys,
            self._joints,
            *([self._goal_sq] if self._goal_sq is not None else []),
            self._com_sq,
            self._eff_mark,
        ]
        self._texts = [self._status, self._msg]
        for a in self._dynamic + self._texts:
            a.set_animated(True)
        self.update_artists(force_text=True)

    def update_artists(self, force_text: bool = False) -> None:
        """Move the existing artists to the current state (no patch is added or removed).

        The status line is rewritten at most every 0.25 s (its glyphs cost more to render
        than the posture), or at once with ``force_text`` or a new message.
        """
        from qpcom.viz.drawing import LIMIT_COLOR

        verts = wedge_vertices(self.model, self.q)
        state = self.model.limit_state(self.q)
        for poly, v, s in zip(self._polys, verts, state):
            poly.set_xy(v)
            poly.set_facecolor(LIMIT_COLOR if s != 0 else self._base_color)
        fr = self.model.frames(self.q)
        self._joints.set_data(fr.origins[:, 0], fr.origins[:, 1])
        self._com_sq.set_xy(fr.com - self._com_half)
        if self._goal_sq is not None:
            self._goal_sq.set_xy(self.goal - self._goal_half)
        eff = self.effector_target
        self._eff_mark.set_data([] if eff is None else [eff[0]], [] if eff is None else [eff[1]])
        tr = self.trail
        self._trail_line.set_data(tr[:, 0], tr[:, 1])
        now = time.perf_counter()
        if force_text or self.message != self._shown_message or now - self._text_time >= 0.25:
            self._status.set_text(self.status_line())
            self._shown_message = self.message
            msg = self.message
            self._msg.set_text(msg if len(msg) <= 140 else msg[:139] + "…")
            self._text_time = now
            self._text_dirty = True

    def fps(self) -> float:
        """Frames per second over the recent frames (pauses longer than 0.5 s left out)."""
        t = np.asarray(self._frame_times)
        if t.size < 2:
            return float("nan")
        dt = np.diff(t)
        dt = dt[dt < _FPS_GAP]
        return float(1.0 / dt.mean()) if dt.size else float("nan")

    def status_line(self) -> str:
        """Method, back end, time per step, frames per second, joints at limits, state."""
        state = self.model.limit_state(self.q)
        names = self.model.names
        lim = [f"{names[i]}{'+' if s > 0 else '-'}" for i, s in enumerate(state) if s != 0]
        shown = " ".join(lim[:8]) + (" …" if len(lim) > 8 else "")
        backend = self.backend or "default"
        if self.method != "qp":
            backend += " (qp only)"
        res = self.last
        how = "—" if res is None else res.status.value
        if res is not None and res.status is Status.CONVERGED:
            how += f" {res.max_stationarity:.1e}"
        fps = self.fps()
        fps_txt = "  —" if not np.isfinite(fps) else f"{fps:4.0f}"
        step = "  —" if not np.isfinite(self._step_ms) else f"{self._step_ms:5.2f}"
        return (
            f"method {self.method:10s} back end {backend:18s} {step} ms/step {fps_txt} fps"
            f"  {how}\nat limits {int(np.count_nonzero(state))}/{self.model.n}: "
            f"{shown or 'none'}   trail {len(self._trail)}   h: help"
        )


# ----------------------------------------------------------------------------- windows
def _has_display() -> bool:
    if os.name == "nt" or sys.platform == "darwin":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def launch_interactive(
    target: Scenario | PlanarTree | str = "arm20",
    *,
    q0=None,
    tasks=None,
    method: str = "cic-active",
    backend: str | None = None,
    gui: str = "auto",
    steps_per_frame: int = 3,
    out_dir: str | os.PathLike = ".",
    port: int = 8988,
    address: str = "127.0.0.1",
    open_browser: bool = True,
    solve_options: dict | None = None,
) -> InteractiveSession:
    """Open the interactive window and run its event loop until it is closed.

    Parameters
    ----------
    target : a scenario name, a :class:`~qpcom.scenarios.Scenario`, or a user's
        :class:`~qpcom.model.PlanarTree` (with optional ``q0`` (n,) [rad] and ``tasks``;
        default a CoM task at the start CoM).
    method, backend, steps_per_frame, out_dir, solve_options : see :class:`InteractiveSession`.
    gui : ``"tk"`` (TkAgg window), ``"webagg"`` (page served at ``http://address:port``,
        for a machine without a display; needs ``tornado``, ``pip install qpcom[interactive]``)
        or ``"auto"`` (tk where a display and tkinter exist, else webagg).
    port, address, open_browser : WebAgg server settings.

    Returns
    -------
    The session, after the window was closed (its trail and posture are kept).
    """
    if gui not in GUIS:
        raise UnknownNameError("gui", gui, GUIS)
    if isinstance(target, str):
        sc = scenario(target)
    elif isinstance(target, PlanarTree):
        sc = custom_scenario(target, q0, tasks)
    elif isinstance(target, Scenario):
        sc = target
    else:
        raise InvalidInputError(
            f"target: expected a scenario name, a Scenario or a PlanarTree, got "
            f"{type(target).__name__}"
        )
    if gui == "auto":
        gui = "tk" if _has_display() and importlib.util.find_spec("tkinter") else "webagg"
    if gui == "tk":
        return _run_tk(sc, method, backend, steps_per_frame, out_dir, solve_options)
    port = check_int("port", port, minimum=0)
    return _run_webagg(
        sc, method, backend, steps_per_frame, out_dir, solve_options, port, address, open_browser
    )


def _run_tk(sc, method, backend, steps_per_frame, out_dir, solve_options) -> InteractiveSession:
    try:
        import tkinter

        from matplotlib.backends.backend_tkagg import FigureCanvasTkAgg, NavigationToolbar2Tk
    except ImportError as e:
        raise QpcomError(
            f"gui='tk': tkinter is not available ({e}); use gui='webagg' on this machine"
        ) from e
    fig, ax = make_figure(sc)
    try:
        root = tkinter.Tk()
    except tkinter.TclError as e:
        raise QpcomError(
            f"gui='tk': no display could be opened ({e}); use gui='webagg' "
            "(qpcom interactive --gui webagg) on a machine without a display"
        ) from e
    root.wm_title(f"qpcom interactive: {sc.name}")
    canvas = FigureCanvasTkAgg(fig, master=root)
    toolbar = NavigationToolbar2Tk(canvas, root, pack_toolbar=False)
    toolbar.update()
    toolbar.pack(side=tkinter.BOTTOM, fill=tkinter.X)
    canvas.get_tk_widget().pack(side=tkinter.TOP, fill=tkinter.BOTH, expand=True)
    session = InteractiveSession(
        sc,
        method=method,
        backend=backend,
        steps_per_frame=steps_per_frame,
        fig=fig,
        ax=ax,
        out_dir=out_dir,
        solve_options=solve_options,
    )
    session.connect(canvas)

    def quit_():
        root.quit()

    session.on_quit = quit_
    root.protocol("WM_DELETE_WINDOW", quit_)
    session.start_timer()
    canvas.draw()
    canvas.get_tk_widget().focus_set()
    root.mainloop()
    with contextlib.suppress(tkinter.TclError):
        root.destroy()
    return session


_PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<link rel="stylesheet" href="_static/css/page.css" type="text/css">
<link rel="stylesheet" href="_static/css/boilerplate.css" type="text/css">
<link rel="stylesheet" href="_static/css/fbm.css" type="text/css">
<link rel="stylesheet" href="_static/css/mpl.css" type="text/css">
<script src="_static/js/mpl_tornado.js"></script>
<script src="mpl.js"></script>
<script>
document.addEventListener("DOMContentLoaded", function () {
  var ws = new (mpl.get_websocket_type())(
    (window.location.protocol === "https:" ? "wss://" : "ws://") + window.location.host + "/ws");
  var fig = new mpl.figure(1, ws, function (f, fmt) {}, document.getElementById("figure"));
});
</script>
<title>qpcom interactive: TITLE</title></head>
<body><p style="font-family: sans-serif">qpcom interactive: TITLE. Click the figure once so
it receives keys; press h for help.</p><div id="figure" style="margin: 10px"></div></body></html>
"""


def make_webagg_app(session: InteractiveSession):
    """A tornado application serving ``session``'s figure (page ``/``, socket ``/ws``).

    The figure is embedded with matplotlib's ``backend_webagg_core`` (no pyplot); the
    default key and mouse handlers of the manager are disconnected so the session's keys
    are not shadowed by the navigation shortcuts.
    """
    try:
        import tornado.web
        import tornado.websocket
    except ImportError as e:
        raise QpcomError(
            "gui='webagg' needs tornado: pip install 'qpcom[interactive]' (or tornado)"
        ) from e
    import json

    from matplotlib.backends.backend_webagg_core import (
        FigureCanvasWebAggCore,
        FigureManagerWebAgg,
    )

    canvas = FigureCanvasWebAggCore(session.fig)
    manager = FigureManagerWebAgg(canvas, 1)
    for cid in (manager.key_press_handler_id, manager.button_press_handler_id):
        if cid is not None:
            canvas.mpl_disconnect(cid)
    session.connect(canvas)
    page = _PAGE.replace("TITLE", session.scenario.name)

    class Page(tornado.web.RequestHandler):
        def get(self):
            self.write(page)

    class MplJs(tornado.web.RequestHandler):
        def get(self):
            self.set_header("Content-Type", "application/javascript")
            self.write(FigureManagerWebAgg.get_javascript())

    class Socket(tornado.websocket.WebSocketHandler):
        supports_binary = True

        def open(self):
            manager.add_web_socket(self)

        def on_close(self):
            manager.remove_web_socket(self)

        def on_message(self, message):
            msg = json.loads(message)
            if msg.get("type") == "supports_binary":
                self.supports_binary = msg["value"]
            else:
                manager.handle_json(msg)

        def send_json(self, content):
            self.write_message(json.dumps(content))

        def send_binary(self, blob):
            if self.supports_binary:
                self.write_message(blob, binary=True)
            else:
                import base64

                self.write_message("data:image/png;base64," + base64.b64encode(blob).decode())

    app = tornado.web.Application(
        [
            (r"/", Page),
            (r"/mpl.js", MplJs),
            (r"/ws", Socket),
            (
                r"/_static/(.*)",
                tornado.web.StaticFileHandler,
                {"path": FigureManagerWebAgg.get_static_file_path()},
            ),
            (
                r"/_images/(.*)",
                tornado.web.StaticFileHandler,
                {
                    "path": str(
                        Path(importlib.import_module("matplotlib").get_data_path(), "images")
                    )
                },
            ),
        ]
    )
    return app, manager


def _run_webagg(
    sc, method, backend, steps_per_frame, out_dir, solve_options, port, address, open_browser
) -> InteractiveSession:
    fig, ax = make_figure(sc)
    session = InteractiveSession(
        sc,
        method=method,
        backend=backend,
        steps_per_frame=steps_per_frame,
        fig=fig,
        ax=ax,
        out_dir=out_dir,
        solve_options=solve_options,
    )
    app, _manager = make_webagg_app(session)
    import asyncio

    import tornado.ioloop

    async def main() -> None:
        from tornado.httpserver import HTTPServer
        from tornado.netutil import bind_sockets

        try:
            sockets = bind_sockets(port, address)
        except OSError as e:
            raise QpcomError(
                f"port: could not listen on {address}:{port} ({e}); try another --port"
            ) from e
        HTTPServer(app).add_sockets(sockets)
        url = f"http://{address}:{sockets[0].getsockname()[1]}/"
        print(f"qpcom interactive ({sc.name}): open {url}  (Ctrl+C stops the server)", flush=True)
        if open_browser:
            import webbrowser

            with contextlib.suppress(Exception):
                webbrowser.open(url)
        stop = asyncio.Event()
        session.on_quit = stop.set
        session.start_timer()
        await stop.wait()

    with contextlib.suppress(KeyboardInterrupt):
        tornado.ioloop.IOLoop.current()  # make sure tornado's loop policy is in place
        asyncio.run(main())
    return session


# ----------------------------------------------------------------------------- command line
def register(subparsers) -> None:
    """Add the ``interactive`` subcommand."""
    p = subparsers.add_parser(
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
    p.add_argument("--gui", default="auto", choices=list(GUIS))
    p.add_argument("--steps-per-frame", type=int, default=3, help="solver steps per frame")
    p.add_argument("--out-dir", default=".", help="where the s key saves (default: here)")
    p.add_argument("--port", type=int, default=8988, help="WebAgg port (0: any free port)")
    p.add_argument("--address", default="127.0.0.1", help="WebAgg address to listen on")
    p.add_argument("--no-browser", action="store_true", help="WebAgg: do not open a browser")
    p.set_defaults(func=run)


def run(args) -> int:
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
    return 0
