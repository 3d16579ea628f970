"""Drawing postures in the paper's style on a given matplotlib Axes (no pyplot state).

Paper section 5: segment ``i`` is drawn from joint ``i`` to its tip with a width
proportional to ``m_i / L_i``, displayed at the effector side of the segment (a wedge);
the CoM is the largest black square and the goal a small light grey square.
"""

from __future__ import annotations

import numpy as np

from .model import PlanarTree

__all__ = ["draw_posture", "new_figure", "LIMIT_COLOR"]

LIMIT_COLOR = "#c0392b"


def new_figure(*, figsize=(6.0, 5.0), dpi: int = 100):
    """A figure and an Axes made without pyplot (safe in scripts, tests and servers)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    return fig, ax


def draw_posture(
    ax,
    model: PlanarTree,
    q,
    *,
    goal=None,
    width: float | None = None,
    color: str = "0.35",
    alpha: float = 1.0,
    highlight_limits: bool = True,
    show_com: bool = True,
    zorder: float = 2.0,
    label: str | None = None,
):
    """Draw posture ``q`` of ``model`` on ``ax`` and return the artists.

    Parameters
    ----------
    ax : matplotlib Axes.
    model : the figure; q : (n,) posture [rad].
    goal : (2,), optional, the CoM goal, drawn as a light grey square.
    width : width [data units] of the widest segment; default 6% of the figure's reach.
    color, alpha : segment colour; segments of joints at a limit are drawn in
        :data:`LIMIT_COLOR` when ``highlight_limits``.
    show_com : draw the CoM as a black square.
    """
    from matplotlib.patches import Polygon, Rectangle

    q = model.check_posture(q)
    fr = model.frames(q)
    tips = model.tips(q)
    density = np.divide(model.masses, model.lengths, out=np.zeros(model.n), where=model.lengths > 0)
    wmax = width if width is not None else 0.06 * model.reach
    scale = wmax / density.max() if density.max() > 0 else 0.0
    state = model.limit_state(q)
    artists = []
    for i in range(model.n):
        o, t = fr.origins[i], tips[i]
        normal = np.array([-fr.sin[i], fr.cos[i]]) * 0.5 * max(density[i] * scale, 0.15 * wmax)
        c = LIMIT_COLOR if (highlight_limits and state[i] != 0) else color
        poly = Polygon(
            [o, t + normal, t - normal],
            closed=True,
            fc=c,
            ec="k",
            lw=0.5,
            alpha=alpha,
            zorder=zorder,
        )
        ax.add_patch(poly)
        artists.append(poly)
    joints = ax.plot(
        fr.origins[:, 0], fr.origins[:, 1], "o", ms=2.5, color="k", zorder=zorder + 0.1
    )
    artists += joints
    side = 0.05 * model.reach
    if goal is not None:
        g = np.asarray(goal, dtype=float)
        sq = Rectangle(
            g - 0.35 * side, 0.7 * side, 0.7 * side, fc="0.78", ec="0.5", zorder=zorder + 0.2
        )
        ax.add_patch(sq)
        artists.append(sq)
    if show_com:
        com = fr.com
        sq = Rectangle(
            com - 0.5 * side, side, side, fc="k", ec="k", zorder=zorder + 0.3, label=label
        )
        ax.add_patch(sq)
        artists.append(sq)
    ax.update_datalim(np.vstack((fr.origins, tips)))
    ax.autoscale_view()
    return artists
