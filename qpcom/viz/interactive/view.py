"""The interactive session's view: its figure, artists, blitting and status line.

The posture is drawn once with :func:`qpcom.viz.drawing.draw_posture` (segment width ∝
``m_i / L_i``, CoM the large black square, goal the light grey square); every frame then
moves those artists in place (:meth:`SessionView.update`) and shows them
(:meth:`SessionView.render`). The moving artists are *animated*: a full draw paints the
static layer (grid, title, help box, reference overlay), which is kept as the background,
and a frame restores that background and paints the moving artists over it (blitting).

Canvases
    Agg and TkAgg blit the Axes and, when the status text changed, the strip under it.
    WebAgg cannot blit to a screen, but it sends the browser the pixels that changed in
    its Agg buffer: the frame is painted in that buffer the same way and pushed with one
    ``canvas.blit()`` (a difference image, no full redraw). Other canvases redraw in full
    (``draw_idle``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import cast

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.backend_bases import DrawEvent, FigureCanvasBase, ResizeEvent
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.backends.backend_webagg_core import FigureCanvasWebAggCore
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon, Rectangle
from matplotlib.transforms import Bbox

from qpcom.errors import InvalidInputError
from qpcom.model import PlanarTree
from qpcom.scenarios import Scenario
from qpcom.viz.drawing import LIMIT_COLOR, draw_posture, new_figure, wedge_vertices

__all__ = ["SessionView", "make_figure", "TEXT_INTERVAL"]

TEXT_INTERVAL = 0.25
"""Shortest time [s] between two rewrites of the status line (its glyphs cost more to
render than the posture); a new message or ``force_text`` rewrites it at once."""

MESSAGE_CHARS = 140
"""Longest message shown under the status line (longer ones end with an ellipsis)."""

TRAIL_COLOR = "#1f6fb4"
REFERENCE_COLOR = "#2a9d55"
EFFECTOR_COLOR = "#7b3fa0"


def make_figure(
    sc: Scenario, *, figsize: tuple[float, float] = (8.0, 6.5), dpi: int = 100
) -> tuple[Figure, Axes]:
    """Make the session's figure without pyplot: one equal-aspect Axes around the reach.

    The Axes spans the base ± 1.1 · reach and leaves room at the bottom for the status
    line. The default width (800 px) is wider than the Tk toolbar, so the window's canvas
    keeps the figure's size.

    Parameters
    ----------
    sc : the scenario (its model and start posture place the Axes).
    figsize : (width, height) [inch].
    dpi : pixels per inch.

    Returns
    -------
    ``(fig, ax)``.

    Raises
    ------
    InvalidInputError
        The scenario's model is not planar (a :class:`~qpcom.robot.RobotModel`).
    """
    model = sc.model
    if not isinstance(model, PlanarTree):
        raise InvalidInputError(
            f"sc: the interactive window draws planar figures; scenario {sc.name!r} has a "
            f"{type(model).__name__}"
        )
    fig, ax = new_figure(figsize=figsize, dpi=dpi)
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.13)
    base = model.frames(sc.q0).origins[model.parents < 0].mean(axis=0)
    r = 1.1 * model.reach
    ax.set_xlim(base[0] - r, base[0] + r)
    ax.set_ylim(base[1] - r, base[1] + r)
    ax.set_autoscale_on(False)
    ax.grid(True, lw=0.3, color="0.85")
    ax.apply_aspect()  # final Axes box now, so data <-> pixel transforms hold before a draw
    return fig, ax


class SessionView:
    """The drawing of an interactive session: posture, goal, trail, texts, overlay.

    Parameters
    ----------
    model : the figure drawn.
    q : (n,) start posture [rad].
    goal : (2,) CoM goal [length], or None (no goal square).
    title : the Axes' title.
    key_help : ``(key, what it does)`` rows of the help box (hidden at first).
    fig : the figure to draw in (see :func:`make_figure`); one without a canvas gets an
        Agg canvas.
    ax : its Axes; default the figure's first one.

    Attributes
    ----------
    fig, ax : the figure and its Axes.
    polys : the ``n`` segment wedges; joints : the joints' line; goal_square, com_square :
    the goal (or None) and CoM squares; effector_mark : the effector target's cross;
    trail_line : the CoM trail; status_text, message_text : the two text lines under the
    Axes; help_text : the key help box; reference_lines : the reference overlay's lines
    (None before it is added).
    use_blit : whether frames are blitted (set by :meth:`connect`; clear it to force full
    redraws); pushes_diffs : whether the canvas is WebAgg's (frames pushed as a
    difference image); background : the saved static layer, the Axes' and the text
    strip's regions (None before a full draw and after a resize).
    """

    def __init__(
        self,
        model: PlanarTree,
        q: np.ndarray,
        goal: np.ndarray | None,
        *,
        title: str,
        key_help: Sequence[tuple[str, str]],
        fig: Figure,
        ax: Axes | None = None,
    ) -> None:
        if ax is None:
            ax = fig.axes[0] if fig.axes else fig.add_subplot(1, 1, 1)
        if fig.canvas is None or type(fig.canvas) is FigureCanvasBase:
            FigureCanvasAgg(fig)
        self.fig, self.ax = fig, ax
        self.model = model
        self.use_blit = False
        self.pushes_diffs = False
        self.background: tuple[object, object] | None = None
        self._background_size = (0, 0)
        self.reference_lines: list[Line2D] | None = None
        self._canvas: FigureCanvasBase | None = None
        self._draw_cid: int | None = None
        self._resize_cid: int | None = None
        self._saving = False
        self._text_dirty = True
        self._text_time = -np.inf
        self._shown_message = ""

        n = model.n
        arts = draw_posture(ax, model, q, goal=goal)
        self.polys = [cast(Polygon, a) for a in arts[:n]]
        self.joints = cast(Line2D, arts[n])
        rects = [cast(Rectangle, a) for a in arts[n + 1 :]]
        self.goal_square = rects[0] if goal is not None else None
        self.com_square = rects[-1]
        self._base_color = self.polys[0].get_facecolor()
        side = 0.05 * model.reach  # the squares' sides of draw_posture
        self._goal_half = 0.35 * side
        self._com_half = 0.5 * side
        (self.trail_line,) = ax.plot(
            [], [], "-", lw=0.9, color=TRAIL_COLOR, marker=".", ms=2.0, zorder=1.8
        )
        (self.effector_mark,) = ax.plot([], [], "x", ms=9, mew=2.0, color=EFFECTOR_COLOR, zorder=5)
        self.status_text = fig.text(0.01, 0.045, "", family="monospace", fontsize=8, va="bottom")
        self.message_text = fig.text(
            0.01, 0.01, "", family="monospace", fontsize=8, va="bottom", color="#9a3412"
        )
        help_lines = [f"{k:>15s}  {v}" for k, v in key_help]
        self.help_text = ax.text(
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
        ax.set_title(title, fontsize=9)
        self._dynamic: list[Artist] = [
            self.trail_line,
            *self.polys,
            self.joints,
            *([self.goal_square] if self.goal_square is not None else []),
            self.com_square,
            self.effector_mark,
        ]
        self._texts: list[Artist] = [self.status_text, self.message_text]
        for a in self._dynamic + self._texts:
            a.set_animated(True)

    # ------------------------------------------------------------------ canvas
    @property
    def connected(self) -> bool:
        """Whether :meth:`connect` attached the view to a canvas."""
        return self._draw_cid is not None

    def connect(self, canvas: FigureCanvasBase) -> None:
        """Show the view on ``canvas`` (the figure's): pick the render mode, watch draws."""
        self.disconnect()
        self._canvas = canvas
        self.pushes_diffs = isinstance(canvas, FigureCanvasWebAggCore)
        self.use_blit = bool(canvas.supports_blit) or self.pushes_diffs
        self.background = None
        self._draw_cid = canvas.mpl_connect("draw_event", self._on_draw)
        self._resize_cid = canvas.mpl_connect("resize_event", self._on_resize)

    def disconnect(self) -> None:
        """Stop watching the canvas's draws."""
        if self._canvas is not None:
            for cid in (self._draw_cid, self._resize_cid):
                if cid is not None:
                    self._canvas.mpl_disconnect(cid)
        self._draw_cid = self._resize_cid = None

    def _on_draw(self, event: DrawEvent) -> None:
        """After a full redraw: keep the static background, paint the moving artists."""
        canvas = self.fig.canvas
        if self._saving or not self.use_blit or event.canvas is not canvas:
            return
        agg = cast(FigureCanvasAgg, canvas)
        axes, strip = self._regions()
        self.background = (agg.copy_from_bbox(axes), agg.copy_from_bbox(strip))
        self._background_size = agg.get_width_height(physical=True)
        for a in self._dynamic + self._texts:
            self.fig.draw_artist(a)
        self._text_dirty = False

    def _on_resize(self, event: ResizeEvent) -> None:
        """Drop the saved background: the figure changed size, it no longer fits."""
        self.background = None

    def _regions(self) -> tuple[Bbox, Bbox]:
        """Return the two pixel boxes a frame repaints: the Axes, the text strip below it.

        The Axes box is widened to whole pixels plus one on each side (the moving artists
        are clipped to the Axes, but their antialiased edges touch its border pixels); the
        strip spans the figure's width from the bottom up to the Axes box, so the two do
        not overlap.
        """
        width, height = cast(FigureCanvasAgg, self.fig.canvas).get_width_height(physical=True)
        b = self.ax.bbox
        x0, y0 = max(0, math.floor(b.x0) - 1), max(0, math.floor(b.y0) - 1)
        x1, y1 = min(width, math.ceil(b.x1) + 1), min(height, math.ceil(b.y1) + 1)
        return Bbox([[x0, y0], [x1, y1]]), Bbox([[0, 0], [width, y0]])

    # ------------------------------------------------------------------ frames
    def update(
        self,
        q: np.ndarray,
        goal: np.ndarray | None,
        effector_target: np.ndarray | None,
        trail: np.ndarray,
        message: str,
        status: Callable[[], str],
        *,
        force_text: bool = False,
    ) -> None:
        """Move the existing artists to a state (no patch is added or removed).

        Parameters
        ----------
        q : (n,) posture [rad]; segments at a limit turn :data:`~qpcom.viz.drawing.LIMIT_COLOR`.
        goal : (2,) CoM goal, or None; effector_target : (2,) or None (no cross).
        trail : (k, 2) CoM positions [length].
        message : the line under the status line.
        status : called for the status line's text, at most every :data:`TEXT_INTERVAL`
            seconds, at once with ``force_text`` or a new ``message``.
        force_text : rewrite both text lines now.
        """
        model = self.model
        verts = wedge_vertices(model, q)
        state = model.limit_state(q)
        for poly, v, s in zip(self.polys, verts, state):
            poly.set_xy(v)
            poly.set_facecolor(LIMIT_COLOR if s != 0 else self._base_color)
        fr = model.frames(q)
        self.joints.set_data(fr.origins[:, 0], fr.origins[:, 1])
        self.com_square.set_xy(tuple(fr.com - self._com_half))
        if self.goal_square is not None and goal is not None:
            self.goal_square.set_xy(tuple(goal - self._goal_half))
        eff = effector_target
        self.effector_mark.set_data(
            [] if eff is None else [eff[0]], [] if eff is None else [eff[1]]
        )
        self.trail_line.set_data(trail[:, 0], trail[:, 1])
        now = time.perf_counter()
        if force_text or message != self._shown_message or now - self._text_time >= TEXT_INTERVAL:
            self.status_text.set_text(status())
            self._shown_message = message
            shown = message if len(message) <= MESSAGE_CHARS else message[: MESSAGE_CHARS - 1] + "…"
            self.message_text.set_text(shown)
            self._text_time = now
            self._text_dirty = True

    def render(self) -> None:
        """Show the current state.

        Blitting (Agg, TkAgg, WebAgg): restore the Axes from its saved background, paint
        the moving artists and blit the Axes; the text strip below is restored and
        repainted only when its text changed; WebAgg then pushes the changed pixels once.
        Each background is a region copied from its own box and restored in place
        (``restore_region(region)``, no ``bbox``: given one, Agg reads it as an offset into
        the region and moves the pixels). Without a background yet, after a resize, or on
        a canvas that cannot blit: a full redraw (``draw_idle``).
        """
        canvas = self.fig.canvas
        agg = cast(FigureCanvasAgg, canvas)
        if (
            self.use_blit
            and self.background is not None
            and agg.get_width_height(physical=True) != self._background_size
        ):
            self.background = None  # a resize the canvas did not announce
        if not (self.use_blit and self.background is not None):
            canvas.draw_idle()
            return
        axes_region, strip_region = self.background
        axes, strip = self._regions()
        agg.restore_region(axes_region)
        for a in self._dynamic:
            self.fig.draw_artist(a)
        if not self.pushes_diffs:
            agg.blit(axes)
        if self._text_dirty:
            agg.restore_region(strip_region)
            for a in self._texts:
                self.fig.draw_artist(a)
            if not self.pushes_diffs:
                agg.blit(strip)
            self._text_dirty = False
        if self.pushes_diffs:
            agg.blit()

    def redraw(self) -> None:
        """Full redraw (after a change of the static layer: help, reference overlay)."""
        self.background = None
        self.fig.canvas.draw_idle()

    # ------------------------------------------------------------------ static layer
    def set_help_visible(self, visible: bool) -> None:
        """Show or hide the key help (static layer: a full redraw when connected)."""
        self.help_text.set_visible(visible)
        if self.connected:
            self.redraw()

    def add_reference(self, outlines: Sequence[np.ndarray]) -> None:
        """Add the reference region's outline, polylines (m, 2) [length], hidden at first."""
        self.reference_lines = [
            self.ax.plot(
                p[:, 0], p[:, 1], "-", lw=1.2, color=REFERENCE_COLOR, zorder=1.5, visible=False
            )[0]
            for p in outlines
        ]

    def set_reference_visible(self, visible: bool) -> None:
        """Show or hide the reference overlay (static layer: a full redraw when connected)."""
        for line in self.reference_lines or ():
            line.set_visible(visible)
        if self.connected:
            self.redraw()

    def save_png(self, path: Path) -> None:
        """Write the whole figure, moving artists included, as a PNG at the figure's dpi.

        Saving paints the figure into the canvas's buffer; when blitting, a full redraw
        follows (also when writing the file failed), so the window shows the session's
        state again. Raises the ``OSError`` of a file that cannot be written.
        """
        self._saving = True
        try:
            for a in self._dynamic + self._texts:
                a.set_animated(False)
            self.fig.savefig(path, dpi=self.fig.dpi)
        finally:
            for a in self._dynamic + self._texts:
                a.set_animated(True)
            self._saving = False
            if self.use_blit:
                self.redraw()
