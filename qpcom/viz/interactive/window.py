"""Opening the interactive session: a Tk window, or a page served to a browser.

:func:`launch_interactive` builds the :class:`~qpcom.viz.interactive.session.InteractiveSession`
and runs it in a TkAgg window (tkinter, where a display exists) or with WebAgg
(:mod:`qpcom.viz.interactive.webagg`, where none does), until the window is closed.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import sys
from typing import Any

from qpcom.errors import InvalidInputError, QpcomError, UnknownNameError
from qpcom.model import PlanarTree
from qpcom.scenarios import Scenario, custom_scenario, scenario
from qpcom.tasks import Task
from qpcom.validation import check_int
from qpcom.viz.interactive.session import InteractiveSession
from qpcom.viz.interactive.webagg import serve

__all__ = ["GUIS", "launch_interactive"]

GUIS = ("auto", "tk", "webagg")
"""Window kinds of :func:`launch_interactive`: ``auto`` picks ``tk`` where a display
exists and ``webagg`` (a page served to a browser) where none does."""


def _has_display() -> bool:
    if os.name == "nt" or sys.platform == "darwin":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def launch_interactive(
    target: Scenario | PlanarTree | str = "arm20",
    *,
    q0: Any = None,
    tasks: Task | list[Task] | None = None,
    method: str = "cic-active",
    backend: str | None = None,
    gui: str = "auto",
    steps_per_frame: int = 3,
    out_dir: str | os.PathLike[str] = ".",
    port: int = 8988,
    address: str = "127.0.0.1",
    open_browser: bool = True,
    solve_options: dict[str, Any] | None = None,
) -> InteractiveSession:
    """Open the interactive window and run its event loop until it is closed.

    Parameters
    ----------
    target : a scenario name, a :class:`~qpcom.scenarios.Scenario`, or a user's
        :class:`~qpcom.model.PlanarTree` (with optional ``q0`` (n,) [rad] and ``tasks``;
        default a CoM task at the start CoM).
    q0, tasks : start posture and task stack of a user's model.
    method, backend, steps_per_frame, out_dir, solve_options : see
        :class:`~qpcom.viz.interactive.session.InteractiveSession`.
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
    if gui == "webagg":
        port = check_int("port", port, minimum=0)
    session = InteractiveSession(
        sc,
        method=method,
        backend=backend,
        steps_per_frame=steps_per_frame,
        out_dir=out_dir,
        solve_options=solve_options,
    )
    if gui == "tk":
        return _run_tk(session)
    return serve(session, port=port, address=address, open_browser=open_browser)


def _run_tk(session: InteractiveSession) -> InteractiveSession:
    """Show ``session`` in a TkAgg window with matplotlib's toolbar until it is closed."""
    try:
        import tkinter

        from matplotlib.backends.backend_tkagg import FigureCanvasTkAgg, NavigationToolbar2Tk
    except ImportError as e:
        raise QpcomError(
            f"gui='tk': tkinter is not available ({e}); use gui='webagg' on this machine"
        ) from e
    try:
        root = tkinter.Tk()
    except tkinter.TclError as e:
        raise QpcomError(
            f"gui='tk': no display could be opened ({e}); use gui='webagg' "
            "(qpcom interactive --gui webagg) on a machine without a display"
        ) from e
    root.wm_title(f"qpcom interactive: {session.scenario.name}")
    canvas = FigureCanvasTkAgg(session.view.fig, master=root)
    toolbar = NavigationToolbar2Tk(canvas, root, pack_toolbar=False)
    toolbar.update()
    toolbar.pack(side=tkinter.BOTTOM, fill=tkinter.X)
    canvas.get_tk_widget().pack(side=tkinter.TOP, fill=tkinter.BOTH, expand=True)
    session.connect(canvas)
    session.on_quit = root.quit
    root.protocol("WM_DELETE_WINDOW", root.quit)
    session.start_timer()
    canvas.draw()
    canvas.get_tk_widget().focus_set()
    root.mainloop()
    with contextlib.suppress(tkinter.TclError):
        root.destroy()
    return session
