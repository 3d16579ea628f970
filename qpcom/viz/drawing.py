"""Drawing postures in the paper's style on a given matplotlib Axes (no pyplot state).

Paper section 5: segment ``i`` is drawn from joint ``i`` to its tip with a width
proportional to ``m_i / L_i``, displayed at the effector side of the segment (a wedge);
the CoM is the largest black square and the goal a small light grey square.
"""

from __future__ import annotations

import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle

from qpcom.model import PlanarTree

__all__ = ["draw_posture", "new_figure", "wedge_vertices", "LIMIT_COLOR", "WEDGE_RATIO"]

LIMIT_COLOR = "#c0392b"
WEDGE_RATIO = 0.3
"""Default largest wedge width over segment length (see :func:`draw_posture`)."""


def new_figure(*, figsize: tuple[float, float] = (6.0, 5.0), dpi: int = 100) -> tuple[Figure, Axes]:
    """Make a figure and one equal-aspect Axes without pyplot (safe in scripts and servers).

    Parameters
    ----------
    figsize : (width, height) [inch].
    dpi : pixels per inch.

    Returns
    -------
    ``(fig, ax)``.
    """
    fig = Figure(figsize=figsize, dpi=dpi)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_aspect("equal")
    return fig, ax


def wedge_vertices(model: PlanarTree, q: np.ndarray, width: float | None = None) -> np.ndarray:
    """Compute the vertices of every segment's wedge (paper section 5 drawing convention).

    Segment ``i`` is the triangle ``(O_i, T_i + h_i ν_i, T_i − h_i ν_i)`` with ``O_i`` its
    joint, ``T_i`` its tip, ``ν_i = (−sin φ_i, cos φ_i)`` its normal and half-width
    ``h_i = ½ max(s ρ_i, 0.15 W)``, ``ρ_i = m_i / L_i`` [mass/length]. The scale ``s``
    [length²/mass] is ``W / max ρ`` when ``width = W`` is given, otherwise the largest with
    ``s ρ_i <= WEDGE_RATIO · L_i`` for every segment (``W = s max ρ``).

    Parameters
    ----------
    model : the figure.
    q : (n,) posture [rad].
    width : ``W`` [length], optional.

    Returns
    -------
    (n, 3, 2) array [length].
    """
    q = model.check_posture(q)
    fr = model.frames(q)
    lengths = np.asarray(model.lengths, dtype=float)
    tips = fr.origins + np.column_stack((lengths * fr.cos, lengths * fr.sin))
    density = np.divide(model.masses, lengths, out=np.zeros(model.n), where=lengths > 0)
    ok = (density > 0) & (lengths > 0)
    if width is not None:
        wmax = float(width)
        scale = wmax / density.max() if ok.any() else 0.0
    elif ok.any():
        scale = WEDGE_RATIO * float(np.min(lengths[ok] / density[ok]))
        wmax = scale * float(density.max())
    else:
        wmax, scale = WEDGE_RATIO * float(np.max(lengths, initial=0.0)), 0.0
    half = 0.5 * np.maximum(density * scale, 0.15 * wmax)
    normal = np.column_stack((-fr.sin, fr.cos)) * half[:, None]
    return np.stack((fr.origins, tips + normal, tips - normal), axis=1)


def draw_posture(
    ax: Axes,
    model: PlanarTree,
    q: np.ndarray,
    *,
    goal: np.ndarray | None = None,
    width: float | None = None,
    color: str = "0.35",
    alpha: float = 1.0,
    highlight_limits: bool = True,
    show_com: bool = True,
    zorder: float = 2.0,
    label: str | None = None,
    com_size: float | None = None,
) -> list[Artist]:
    """Draw posture ``q`` of ``model`` on ``ax`` and return the artists.

    Parameters
    ----------
    ax : matplotlib Axes.
    model : the figure.
    q : (n,) posture [rad].
    goal : (2,), optional, the CoM goal, drawn as a light grey square.
    width : width [length] of the segment of largest ``m_i / L_i``; by default the wedge
        widths ``s m_i / L_i`` use the largest scale ``s`` keeping every wedge at most
        :data:`WEDGE_RATIO` times its length, so 20 short segments stay wedges and 3 long
        ones stay visible (see :func:`wedge_vertices`).
    color, alpha : segment colour; segments of joints at a limit are drawn in
        :data:`LIMIT_COLOR` when ``highlight_limits``.
    show_com : draw the CoM as a black square.
    com_size : side of the CoM square [data units]; default 5% of the figure's reach (the
        goal square is 0.7 of it).
    zorder : drawing order of the segments (joints, goal and CoM just above).
    label : legend label of the CoM square.

    Returns
    -------
    The artists: ``n`` segment polygons, the joints' line, then the goal square (when
    ``goal`` is given) and the CoM square (when ``show_com``).
    """
    q = model.check_posture(q)
    fr = model.frames(q)
    verts = wedge_vertices(model, q, width)
    state = model.limit_state(q)
    artists: list[Artist] = []
    for i in range(model.n):
        c = LIMIT_COLOR if (highlight_limits and state[i] != 0) else color
        poly = Polygon(
            verts[i],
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
        fr.origins[:, 0],
        fr.origins[:, 1],
        "o",
        ms=2.5 if model.n <= 8 else 1.5,
        color="k",
        zorder=zorder + 0.1,
    )
    artists += joints
    side = com_size if com_size is not None else 0.05 * model.reach
    if goal is not None:
        g = np.asarray(goal, dtype=float) - 0.35 * side
        sq = Rectangle(
            (float(g[0]), float(g[1])),
            0.7 * side,
            0.7 * side,
            fc="0.78",
            ec="0.5",
            zorder=zorder + 0.2,
        )
        ax.add_patch(sq)
        artists.append(sq)
    if show_com:
        corner = fr.com - 0.5 * side
        sq = Rectangle(
            (float(corner[0]), float(corner[1])),
            side,
            side,
            fc="k",
            ec="k",
            zorder=zorder + 0.3,
            label=label,
        )
        ax.add_patch(sq)
        artists.append(sq)
    ax.update_datalim(verts.reshape(-1, 2))
    ax.autoscale_view()
    return artists
