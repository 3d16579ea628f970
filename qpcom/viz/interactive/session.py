"""Interactive identification of the CoM reachable region (the paper's title, section 5).

A designer drags the centre-of-mass goal with the mouse; every frame runs a few solver
steps from the current posture (the paper's "simulation steps") and redraws the posture.
The CoM positions of successive frames accumulate into a trail; swept outside the region,
the CoM stays on the border and the trail outlines it (the paper's Figs. 6-8).

:class:`InteractiveSession` is the interaction logic, driven only by matplotlib events
(``button_press_event``, ``motion_notify_event``, ``button_release_event``,
``key_press_event``) on any canvas, so the same code runs in a window (TkAgg,
:mod:`qpcom.viz.interactive.window`), in a browser (WebAgg,
:mod:`qpcom.viz.interactive.webagg`) and headless (Agg, with synthetic events). The
drawing is its :class:`~qpcom.viz.interactive.view.SessionView`.

One frame (:meth:`InteractiveSession.frame`)::

    res = solve(model, tasks(goal), q, method, max_iters=steps_per_frame, **solve_options)
    q = res.q;  trail.append(G(q))  (if the CoM moved);  update the artists in place

Between mouse events a timer keeps calling :meth:`~InteractiveSession.frame` until the
solve has settled (converged, stalled or failed), so a goal left outside ends on the
border, stationary to the solver's ``tol``.
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from pathlib import Path
from typing import Any, cast

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backend_bases import (
    FigureCanvasBase,
    KeyEvent,
    LocationEvent,
    MouseEvent,
    TimerBase,
)
from matplotlib.figure import Figure

from qpcom.driver import METHODS, solve
from qpcom.errors import InvalidInputError, QpcomError, SolverNotInstalledError, UnknownNameError
from qpcom.methods.qp.backends import installed_backends
from qpcom.model import PlanarTree
from qpcom.region.reference import reference_region
from qpcom.result import SolveResult, Status
from qpcom.scenarios import Scenario, custom_scenario
from qpcom.settings import DriverSettings, QPOptions
from qpcom.tasks import CoMTask, EffectorTask
from qpcom.validation import check_int
from qpcom.viz.interactive.view import SessionView, make_figure

__all__ = ["InteractiveSession", "KEY_HELP", "IDLE_STEP_LIMIT"]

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

IDLE_STEP_LIMIT = 5000
"""Solver steps spent settling one goal before the timer gives up."""

_MODIFIERS = frozenset({"shift", "control", "ctrl", "cmd", "super"})
_FPS_GAP = 0.5  # s: a pause longer than this between two draws is not a frame interval
_SET_BY_SESSION = ("max_iters", "backend")
_SOLVE_KEYWORDS = tuple(
    k for k in (*DriverSettings.names(), *QPOptions.names()) if k not in _SET_BY_SESSION
)


def _reference_outlines(sc: Scenario) -> list[np.ndarray]:
    """Polylines (m, 2) [length] of the border of ``sc``'s reference region.

    :func:`qpcom.region.reference.reference_region` computes the region without the
    solvers under test and caches it on disk.
    """
    return [np.asarray(p, dtype=float) for p in reference_region(sc).outline()]


def _event_modifiers(event: MouseEvent) -> set[str]:
    """Return the modifier keys held during ``event`` (its ``modifiers`` and ``key``)."""
    mods = set(getattr(event, "modifiers", None) or ())
    key = event.key or ""
    mods.update(k for k in key.split("+") if k)
    return mods


class InteractiveSession:
    """Drag-the-goal identification of the reachable region, driven by matplotlib events.

    Parameters
    ----------
    sc : the scenario (a :class:`~qpcom.scenarios.Scenario`; a model is wrapped with
        :func:`~qpcom.scenarios.custom_scenario`) of a planar figure (a spatial
        :class:`~qpcom.robot.RobotModel` is refused). Its stack must contain a CoM task,
        or an effector task (then the mouse drags the effector target).
    method : a :data:`qpcom.driver.METHODS` name.
    backend : QP back end for ``method="qp"`` (``None``: the QP module's default).
    steps_per_frame : solver steps per frame at most (``max_iters`` of each
        :func:`qpcom.driver.solve` call), >= 1.
    fig, ax : a figure to draw in; default
        :func:`~qpcom.viz.interactive.view.make_figure`.
    out_dir : where ``s`` saves the trail, the figure and the recorded drag.
    autodraw : show each frame on the canvas (off in tests that only check the logic; an
        Agg canvas then renders synchronously).
    solve_options : further keywords of :func:`qpcom.driver.solve`, fields of
        :class:`~qpcom.settings.DriverSettings` and :class:`~qpcom.settings.QPOptions`
        (``max_step``, ``damping``, ``tol``, ``finish``, ``safeguard``, ...) except
        ``max_iters`` and ``backend``; the scenario's own defaults first. The QP options
        (``formulation``, ``tolerance``) are passed only while the method is ``qp``.

    Attributes
    ----------
    q : (n,) current posture [rad]; tasks : current stack; trail : (k, 2) CoM positions;
    method, backend : current solver; last : the last :class:`~qpcom.result.SolveResult`;
    settled : True when the last solve converged, stalled or failed (no more idle frames);
    frame_seconds : wall time of the last frame [s] (solve, artists, render);
    message : the last message shown under the status line; recording : mouse events
    ``(t [s], kind, x, y, target)`` since the start (saved with ``s``); view : the
    :class:`~qpcom.viz.interactive.view.SessionView` drawing the session; on_quit :
    called by the ``q`` key (set by the window that runs the session).
    """

    def __init__(
        self,
        sc: Scenario | PlanarTree,
        *,
        method: str = "cic-active",
        backend: str | None = None,
        steps_per_frame: int = 3,
        fig: Figure | None = None,
        ax: Axes | None = None,
        out_dir: str | os.PathLike[str] = ".",
        autodraw: bool = True,
        solve_options: dict[str, Any] | None = None,
    ) -> None:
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
        if not isinstance(sc.model, PlanarTree):
            raise InvalidInputError(
                f"sc: the interactive session draws planar figures; scenario {sc.name!r} has "
                f"a {type(sc.model).__name__} (draw a spatial one with qpcom.viz.spatial)"
            )
        self.scenario = sc
        self.model: PlanarTree = sc.model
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
        for key, value in opts.items():
            if key in _SET_BY_SESSION or key == "method":
                raise InvalidInputError(
                    f"solve_options: {key!r} is set by the session, got {key}={value!r}"
                )
            if key not in _SOLVE_KEYWORDS:
                raise UnknownNameError("solve_options", key, _SOLVE_KEYWORDS)
        self.solve_options = opts
        self._driver_options = {k: v for k, v in opts.items() if k not in QPOptions.names()}
        self._qp_options = {k: v for k, v in opts.items() if k in QPOptions.names()}
        DriverSettings(**self._driver_options)  # validate the values now, not at a drag
        QPOptions(**self._qp_options)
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
        self.frame_seconds = float("nan")
        self._t0 = time.perf_counter()
        self._trail: list[np.ndarray] = []
        self._frame_times: deque[float] = deque(maxlen=40)
        self._step_ms = float("nan")
        self._ref_future: Future[list[np.ndarray]] | None = None
        self._canvas: FigureCanvasBase | None = None
        self._cids: list[int] = []
        self._timer: TimerBase | None = None
        self.reset()
        if fig is None:
            fig, ax = make_figure(sc)
        self.view = SessionView(
            self.model,
            self.q,
            self.goal,
            title=f"{sc.name}: {sc.description}",
            key_help=KEY_HELP,
            fig=fig,
            ax=ax,
        )
        self._update_view(force_text=True)

    # ------------------------------------------------------------------ state
    @property
    def goal(self) -> np.ndarray | None:
        """The CoM goal (2,) [length], or None without a CoM task."""
        if self.com_level < 0:
            return None
        return cast(CoMTask, self.tasks[self.com_level]).goal.copy()

    @property
    def effector_target(self) -> np.ndarray | None:
        """The effector target (2,) [length], or None without an effector task."""
        if self.effector_level < 0:
            return None
        return cast(EffectorTask, self.tasks[self.effector_level]).target.copy()

    @property
    def trail(self) -> np.ndarray:
        """CoM positions of the frames so far, (k, 2) [length]."""
        return np.array(self._trail).reshape(-1, 2)

    @property
    def com(self) -> np.ndarray:
        """The current CoM (2,) [length]."""
        return self.model.frames(self.q).com

    def move_goal(self, xy: np.ndarray | tuple[float, float]) -> None:
        """Put the CoM goal at ``xy`` (2,); the next frames follow it."""
        if self.com_level < 0:
            raise InvalidInputError("move_goal: this scenario has no CoM task")
        self.tasks[self.com_level] = self.tasks[self.com_level].retarget(xy)
        self._unsettle()

    def move_effector(self, xy: np.ndarray | tuple[float, float]) -> None:
        """Put the effector target at ``xy`` (2,)."""
        if self.effector_level < 0:
            raise InvalidInputError("move_effector: this scenario has no effector task")
        self.tasks[self.effector_level] = self.tasks[self.effector_level].retarget(xy)
        self._unsettle()

    def reset(self) -> None:
        """Put posture and goals back to the scenario's start (the trail is kept)."""
        self.q = np.array(self.scenario.q0, dtype=float)
        self.tasks = list(self.scenario.tasks)
        self._unsettle()

    def clear_trail(self) -> None:
        """Forget the trail."""
        self._trail.clear()

    def _unsettle(self) -> None:
        self.settled = False
        self.idle_steps = 0

    def _say(self, text: str) -> None:
        self.message = text

    # ------------------------------------------------------------------ solving
    def frame(self) -> SolveResult | None:
        """Run one frame: up to ``steps_per_frame`` solver steps, trail, artists, draw.

        Returns
        -------
        The frame's :class:`~qpcom.result.SolveResult`, or ``None`` when the frame did not
        solve (already settled, or the method could not run: the message says why and the
        session falls back to a working back end).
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
            elif self.idle_steps >= IDLE_STEP_LIMIT:
                self.settled = True
                self._say(f"not settled after {self.idle_steps} steps; drag again to go on")
            com = self.model.frames(self.q).com
            if not self._trail or not np.array_equal(self._trail[-1], com):
                self._trail.append(com.copy())
        # The status text is rewritten at most every 0.25 s, and once at the frame that
        # settles, so the last word on a goal is the solve's final status.
        self._update_view(force_text=res is not None and self.settled)
        if self.autodraw:
            self.view.render()
        self._frame_times.append(time.perf_counter())
        self.frame_seconds = time.perf_counter() - t0
        return res

    def _solve(self) -> SolveResult | None:
        qp: dict[str, Any] = {}
        if self.method == "qp":
            qp = {"backend": self.backend, **self._qp_options}
        try:
            return solve(
                self.model,
                self.tasks,
                self.q,
                self.method,
                max_iters=self.steps_per_frame,
                **qp,
                **self._driver_options,
            )
        except SolverNotInstalledError as e:
            self._say(f"back end {self.backend!r}: {e}; back to the default back end")
            self.backend = None
        except QpcomError as e:
            self._say(f"{self._solver_name()}: {e}")
            self.settled = True
        return None

    def _solver_name(self) -> str:
        if self.method == "qp":
            return f"qp ({self.backend or 'default back end'})"
        return self.method

    # ------------------------------------------------------------------ controls
    def set_method(self, method: str) -> None:
        """Switch the method (a :data:`qpcom.driver.METHODS` name)."""
        if method not in METHODS:
            raise UnknownNameError("method", method, METHODS)
        self.method = method
        self._say(f"method {self._solver_name()}")
        self._unsettle()

    def cycle_method(self, step: int = 1) -> None:
        """Switch to the next (``step=1``) or previous (``-1``) method of the list."""
        self.set_method(METHODS[(METHODS.index(self.method) + step) % len(METHODS)])

    def cycle_backend(self) -> bool:
        """Switch to the next installed QP back end; with none installed leave a message."""
        names = installed_backends()
        if not names:
            self._say("no QP back end installed (pip install proxsuite osqp)")
            return False
        i = names.index(self.backend) if self.backend in names else -1
        self.backend = names[(i + 1) % len(names)]
        note = "" if self.method == "qp" else " (used when the method is qp: press 5)"
        self._say(f"back end {self.backend}{note}")
        self._unsettle()
        return True

    def toggle_reference(self) -> None:
        """Show or hide the reference region's outline (:mod:`qpcom.region.reference`).

        The first time, the region is computed in a background thread (it can take a
        while before it is cached); the overlay appears at the first frame after it is
        ready (:meth:`poll_reference`), and the window stays responsive meanwhile.
        """
        if self.show_reference:
            self.show_reference = False
            self._say("reference region hidden")
            self.view.set_reference_visible(False)
            return
        self.show_reference = True
        if self.view.reference_lines is None and self._ref_future is None:
            pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="qpcom-reference")
            self._ref_future = pool.submit(_reference_outlines, self.scenario)
            pool.shutdown(wait=False)
            self._say("computing the reference region (cached after the first time)...")
            self.poll_reference()
        elif self.view.reference_lines is not None:
            self._say("reference region shown (green)")
            self.view.set_reference_visible(True)

    def poll_reference(self, timeout: float = 0.0) -> bool:
        """Add the reference overlay once its computation has finished.

        Parameters
        ----------
        timeout : how long to wait for the computation [s] (0: just look).

        Returns
        -------
        Whether the overlay exists. A failed computation leaves a message and hides it.
        """
        fut = self._ref_future
        if self.view.reference_lines is not None or fut is None:
            return self.view.reference_lines is not None
        try:
            outlines = fut.result(timeout=timeout)
        except FutureTimeout:
            return False
        except Exception as e:  # noqa: BLE001  (any failure of the computation becomes a message)
            self._ref_future = None
            self.show_reference = False
            self._say(f"reference region unavailable: {type(e).__name__}: {e}")
            return False
        self._ref_future = None
        self.view.add_reference(outlines)
        if self.show_reference:
            self._say("reference region shown (green)")
        self.view.set_reference_visible(self.show_reference)
        return True

    def toggle_help(self) -> None:
        """Show or hide the key help."""
        self.show_help = not self.show_help
        self.view.set_help_visible(self.show_help)

    def toggle_drag_target(self) -> None:
        """Switch what a plain drag moves: the CoM goal or the effector target."""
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
        unused ``k``.

        Returns
        -------
        The three paths.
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
        self.view.save_png(png_path)
        self._say(f"saved {trail_path}, {png_path} and {drag_path}")
        return trail_path, png_path, drag_path

    def _save_from_key(self) -> None:
        """Save (the ``s`` key); a folder or file that cannot be written becomes a message."""
        try:
            self.save()
        except OSError as e:
            self._say(f"could not save in {self.out_dir}: {type(e).__name__}: {e}")

    # ------------------------------------------------------------------ events
    def connect(self, canvas: FigureCanvasBase | None = None) -> None:
        """Listen to mouse and key events of ``canvas`` (default the figure's)."""
        canvas = canvas or self.view.fig.canvas
        self.disconnect()
        self._canvas = canvas
        self.view.connect(canvas)
        self._cids = [
            canvas.mpl_connect("button_press_event", self.on_press),
            canvas.mpl_connect("motion_notify_event", self.on_motion),
            canvas.mpl_connect("button_release_event", self.on_release),
            canvas.mpl_connect("key_press_event", self.on_key),
        ]

    def disconnect(self) -> None:
        """Stop listening to the canvas."""
        if self._canvas is not None:
            for cid in self._cids:
                self._canvas.mpl_disconnect(cid)
        self._cids = []
        self.view.disconnect()

    def start_timer(self, interval_ms: int = 15) -> None:
        """Keep solving between mouse events until the posture has settled."""
        self._timer = self.view.fig.canvas.new_timer(interval=interval_ms)
        self._timer.add_callback(self.idle)
        self._timer.start()

    def idle(self) -> None:
        """Run one more frame while the solve has not settled (the timer's callback).

        Also picks up the reference overlay when its computation has finished.
        """
        if self._ref_future is not None and self._ref_future.done():
            self.poll_reference()
            self.refresh()
        if not self.settled:
            self.frame()

    def _toolbar_busy(self) -> bool:
        tb = self.view.fig.canvas.toolbar
        return bool(str(getattr(tb, "mode", "") or ""))

    def _record(self, kind: str, x: float, y: float) -> None:
        self.recording.append((time.perf_counter() - self._t0, kind, x, y, self.dragging or ""))

    def _move_dragged(self, x: float, y: float) -> None:
        if self.dragging == "effector":
            self.move_effector((x, y))
        else:
            self.move_goal((x, y))

    def _data_point(self, event: LocationEvent) -> tuple[float, float] | None:
        """Return the event's data coordinates in the session's Axes, or None outside."""
        if event.inaxes is not self.view.ax or event.xdata is None or event.ydata is None:
            return None
        return float(event.xdata), float(event.ydata)

    def on_press(self, event: MouseEvent) -> None:
        """Start a drag: the goal (with a modifier, the effector target) jumps to the pointer.

        Only the left button in the Axes starts a drag (not while a toolbar mode such as
        zoom is on); the dragged point follows the pointer until release.
        """
        xy = self._data_point(event)
        if xy is None or self._toolbar_busy():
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
        self._record("press", *xy)
        self._move_dragged(*xy)
        self.frame()

    def on_motion(self, event: MouseEvent) -> None:
        """Move the dragged point to the pointer and run a frame."""
        xy = self._data_point(event)
        if self.dragging is None or xy is None:
            return
        self._record("move", *xy)
        self._move_dragged(*xy)
        self.frame()

    def on_release(self, event: MouseEvent) -> None:
        """End the drag."""
        if self.dragging is not None and event.xdata is not None and event.ydata is not None:
            self._record("release", float(event.xdata), float(event.ydata))
        self.dragging = None

    def on_key(self, event: KeyEvent) -> bool:
        """Handle one key (see :data:`KEY_HELP`); return whether it was one of ours."""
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
            self._save_from_key()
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

    # ------------------------------------------------------------------ display
    def refresh(self) -> None:
        """Redraw the current state without solving (the timer resumes the solving)."""
        self._update_view(force_text=True)
        if self.autodraw:
            self.view.render()

    def _update_view(self, force_text: bool = False) -> None:
        self.view.update(
            self.q,
            self.goal,
            self.effector_target,
            self.trail,
            self.message,
            self.status_line,
            force_text=force_text,
        )

    def fps(self) -> float:
        """Frames per second over the recent frames (pauses longer than 0.5 s left out)."""
        t = np.asarray(self._frame_times)
        if t.size < 2:
            return float("nan")
        dt = np.diff(t)
        dt = dt[dt < _FPS_GAP]
        return float(1.0 / dt.mean()) if dt.size else float("nan")

    def status_line(self) -> str:
        """Compose the status text: method, back end, ms per step, fps, joints at limits, state."""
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
