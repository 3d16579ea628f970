"""The paper's figures, drawn from a saved comparison, and each method's outline.

Every function is a pure function of a :class:`~qpcom.harness.records.Comparison` (run
now, or loaded from ``compare.json`` by :func:`qpcom.harness.records.load_comparison`)
and of the :class:`~qpcom.region.reference.ReferenceRegion` objects it holds, and returns
a :class:`matplotlib.figure.Figure` built without pyplot (safe headless, Agg);
:func:`save_figures` writes them as PNG (``qpcom figures RESULTS`` redraws a saved run).

=====================  ==================================================================
function               figure
=====================  ==================================================================
:func:`fig5`           two-link (paper Fig. 5): each method's final posture (raw) against
                       the best reachable point of the effector records (Fig. 5c)
:func:`fig6`           arm3 (Fig. 6): region, border arcs by limit state, the postures
                       at the named states (Max1; entering Min1; Min1 entering Min2;
                       Min1 Min2 Min3; Max1 Max2 Max3)
:func:`fig7`           arm20 (Fig. 7): doubly curved posture, inner border traced from
                       it, the all-Min posture, outer border arcs by limit state
:func:`fig8`           arm20-fixed-end (Fig. 8): region under the effector constraint,
                       border arcs, successive postures towards the lower part
:func:`fig2`           chain16 (Fig. 2): postures at the successive goals, each method's
                       CoM path
:func:`outline_figure` any border scenario: each method's points over the reference
                       region, raw and finished (small multiples)
=====================  ==================================================================

Border arcs (consecutive border points with the same limit state) are labelled once, at
the arc's middle, by the paper's names compressed the way a reader says them
(``"Max1–18"``, ``"Min1–9 Max12"``; :func:`qpcom.region.border.limit_state_label` with
``compact=True``). Labels are placed after the layout is fixed: outward from the region
(towards the border point's goal), at the first candidate position that overlaps no other
label, no border point and stays in the axes, with a leader line when pushed away.
"""

from __future__ import annotations

import functools
import math
import textwrap
import weakref
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.artist import Artist
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.text import Text
from matplotlib.transforms import Bbox

from qpcom.errors import InvalidInputError
from qpcom.harness.compare import FINISH_LABELS, PREFERRED_METHODS
from qpcom.harness.records import Comparison, run_name
from qpcom.model import PlanarTree
from qpcom.region.border import doubly_curved_posture, limit_state_label
from qpcom.region.problem import RegionProblem
from qpcom.viz.drawing import LIMIT_COLOR, draw_posture

__all__ = [
    "fig2",
    "fig5",
    "fig6",
    "fig7",
    "fig8",
    "outline_figure",
    "save_figures",
    "arcs",
    "LABEL_STYLES",
    "LABEL_COLORS",
]

LABEL_STYLES = {
    "ok": ("#1a9850", "o", "ok (global error within tolerance)"),
    "local": ("#e08214", "s", "local (stationary, not the nearest)"),
    "fold": ("#7b3294", "D", "fold (stationary on a fold)"),
    "not-stationary": ("#d73027", "X", "not stationary"),
    "no-reference": ("#2166ac", "o", "no reference (not measured)"),
}
"""Colour, marker and legend text of each label of :data:`qpcom.region.metrics.LABELS`.

The scheme of :func:`qpcom.region.metrics.point_label`, in its order of precedence:
``no-reference`` (no ``d*``), ``ok`` (global error within the success tolerance, whatever
the stationarity), ``fold`` (stationary, goal inside the region), ``local`` (stationary,
goal outside: another arc of the border), ``not-stationary``; one entry per label."""
LABEL_COLORS = {k: v[0] for k, v in LABEL_STYLES.items()}
_ARC_COLORS = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#8c564b",
    "#e377c2",
    "#17becf",
    "#bcbd22",
    "#393b79",
    "#ad494a",
    "#637939",
)
_FREE_COLOR = "0.45"
_GOAL_ARROW = "#1f6fb4"
_REACH_SHADE = "#dfe8f3"
_REGION_CMAP = "Greys"
_DPI = 110
_MAX_WIDTH = 16.0  # inches
_MIN_WIDTH = 7.0  # inches: the legend and the title of an outline figure fit in one line or two
_PENDING: weakref.WeakKeyDictionary[Figure, list] = weakref.WeakKeyDictionary()
"""Arc labels of each figure, ``(ax, specs, points)``, placed by :func:`_finish` once the
layout is fixed."""


# --------------------------------------------------------------------------- labels
def arcs(labels, *, closed: bool = True) -> list[tuple[str, list[int]]]:
    """Group consecutive equal labels into runs: ``[(label, [indices]), ...]`` in order.

    With ``closed`` (an outline traced all around) a run at the end that continues the
    first run is merged into it (its indices wrap: ``[k-2, k-1, 0, 1]``).
    """
    labels = list(labels)
    out: list[tuple[str, list[int]]] = []
    for i, lab in enumerate(labels):
        if out and out[-1][0] == lab:
            out[-1][1].append(i)
        else:
            out.append((lab, [i]))
    if closed and len(out) > 1 and out[0][0] == out[-1][0]:
        last = out.pop()
        out[0] = (last[0], last[1] + out[0][1])
    return out


def _planar(sc) -> PlanarTree:
    """Return the scenario's planar model; a spatial one is refused (these are planar figures).

    Raises
    ------
    InvalidInputError
        The model is a :class:`~qpcom.robot.RobotModel` (draw it with
        :mod:`qpcom.viz.spatial`).
    """
    model = sc.model
    if not isinstance(model, PlanarTree):
        raise InvalidInputError(
            f"scenario {sc.name!r}: the paper's figures draw planar figures, got a "
            f"{type(model).__name__}; draw a spatial figure with qpcom.viz.spatial"
        )
    return model


# --------------------------------------------------------------------------- figure plumbing
def _figure(size) -> Figure:
    fig = Figure(figsize=size, dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    _PENDING[fig] = []
    return fig


def _style(ax, title: str | None = None, *, fontsize: float = 9.0) -> None:
    ax.set_aspect("equal")
    ax.set_xlabel("x [length]", fontsize=8)
    ax.set_ylabel("y [length]", fontsize=8)
    ax.tick_params(labelsize=7)
    if title:
        ax.set_title(title, fontsize=fontsize)


def _shade(ax, mask: np.ndarray, extent, colour: str) -> None:
    """Paint the ``True`` pixels of ``mask`` (ny, nx) over ``extent`` in one colour."""
    ax.imshow(
        np.ma.masked_where(~mask, mask.astype(float)),
        origin="lower",
        extent=[float(v) for v in np.asarray(extent, dtype=float).reshape(-1)],
        cmap=ListedColormap([colour]),
        interpolation="nearest",
        zorder=0,
        aspect="equal",
    )


def _draw_region(ax, ref, *, shade: str = "0.86") -> None:
    """Draw the reference raster (light grey) and its outline (thin black lines)."""
    if ref is None:
        return
    _shade(ax, np.asarray(ref.raster, dtype=bool), ref.extent, shade)
    for line in ref.outline():
        line = np.asarray(line, dtype=float).reshape(-1, 2)
        ax.plot(line[:, 0], line[:, 1], "-", lw=0.7, color="k", zorder=0.5)


def _region_box(ref, pts=None, *, pad: float = 0.08):
    """(xmin, xmax, ymin, ymax) around the reference (or the points), padded."""
    boxes = []
    if ref is not None:
        boxes.append(np.asarray(ref.extent, dtype=float).reshape(-1))
    if pts is not None and len(pts):
        p = np.asarray(pts, dtype=float).reshape(-1, 2)
        boxes.append(np.array([p[:, 0].min(), p[:, 0].max(), p[:, 1].min(), p[:, 1].max()]))
    if not boxes:
        return (-1.0, 1.0, -1.0, 1.0)
    b = np.array(boxes)
    x0, x1, y0, y1 = b[:, 0].min(), b[:, 1].max(), b[:, 2].min(), b[:, 3].max()
    s = max(x1 - x0, y1 - y0, 1e-9)
    return (x0 - pad * s, x1 + pad * s, y0 - pad * s, y1 + pad * s)


def _set_box(ax, box) -> None:
    ax.set_xlim(box[0], box[1])
    ax.set_ylim(box[2], box[3])
    ax.set_autoscale_on(False)


def _full_box(model, ref, qs=(), *, pad: float = 0.06):
    """Return a box holding the whole figure at the postures ``qs`` and the region."""
    pts = [np.zeros((1, 2))]
    for q in qs:
        if q is not None and np.all(np.isfinite(q)):
            fr = model.frames(q)
            pts.append(fr.origins)
            pts.append(model.tips(q))
    if ref is not None:
        e = np.asarray(ref.extent, dtype=float)
        pts.append(np.array([[e[0], e[2]], [e[1], e[3]]]))
    return _region_box(None, np.vstack(pts), pad=pad)


def _sorted(recs):
    return sorted(recs, key=lambda r: r.index)


def _records(
    cmp: Comparison, scenario, *, method=None, backend=None, finish="newton", protocol="radial"
):
    return _sorted(
        r
        for r in cmp.points
        if r.scenario == scenario
        and r.finish == finish
        and r.protocol == protocol
        and (method is None or (r.method, r.backend) == (method, backend))
    )


def _pick(cmp: Comparison, scenario: str, *, finish="newton", protocol="radial"):
    """Border records of one run of ``scenario``: the preferred method available."""
    recs = _records(cmp, scenario, finish=finish, protocol=protocol)
    for m in PREFERRED_METHODS:
        sel = [r for r in recs if r.method == m]
        if sel:
            b = sel[0].backend
            return [r for r in sel if r.backend == b]
    return recs


def _compact(limits: np.ndarray | str) -> str:
    return limit_state_label(limits, compact=True)


def _draw_arcs(
    fig,
    ax,
    recs,
    n: int,
    *,
    closed: bool = True,
    fontsize: float = 7.5,
    ms: float = 4.0,
    centre=None,
) -> None:
    """Draw border points coloured by limit state, each arc joined by a line.

    Each arc is queued for one label at its middle (placed by :func:`_finish`).
    """
    if not recs:
        return
    pts = np.array([r.point for r in recs], dtype=float)
    goals = np.array([r.goal for r in recs], dtype=float)
    labels = [_compact(r.limits) for r in recs]
    colour: dict[str, str] = {}
    for lab in labels:
        if lab not in colour:
            colour[lab] = (
                _FREE_COLOR if lab == "free" else _ARC_COLORS[len(colour) % len(_ARC_COLORS)]
            )
    centre = pts.mean(axis=0) if centre is None else np.asarray(centre, dtype=float)
    specs = []
    for lab, idx in arcs(labels, closed=closed):
        c = colour[lab]
        seg = pts[idx]
        if len(idx) > 1:
            ax.plot(seg[:, 0], seg[:, 1], "-", lw=2.2, color=c, alpha=0.8, zorder=3)
        ax.plot(seg[:, 0], seg[:, 1], "o", ms=ms, color=c, mec="k", mew=0.4, zorder=3.5)
        mid = idx[len(idx) // 2]
        anchor = pts[mid] if len(idx) % 2 else 0.5 * (pts[idx[len(idx) // 2 - 1]] + pts[mid])
        d = goals[mid] - pts[mid]
        if not np.linalg.norm(d) > 1e-12 or recs[mid].goal_inside:  # direction says nothing
            d = anchor - centre
        d = d / (np.linalg.norm(d) or 1.0)
        specs.append(
            {"text": lab, "xy": anchor, "dir": d, "color": c, "size": fontsize, "n": len(idx)}
        )
    _PENDING.setdefault(fig, []).append((ax, specs, pts))


def _wrap(text: Text, width_px: float, renderer) -> None:
    """Re-wrap ``text`` (at spaces, each of its lines) until it is at most ``width_px`` wide."""
    lines = text.get_text().split("\n")
    for _ in range(8):
        width = text.get_window_extent(renderer).width
        if width <= width_px:
            return
        longest = max(len(line) for line in text.get_text().split("\n"))
        chars = max(int(longest * width_px / width * 0.95), 8)
        text.set_text("\n".join(textwrap.fill(line, chars) for line in lines))


def _fit_texts(fig) -> None:
    """Wrap the figure's titles to the figure's width and each panel's title to its cell.

    A panel's room is its grid cell (the axes box itself can be narrower, at equal aspect).
    """
    renderer = fig.canvas.get_renderer()
    for t in fig.texts:  # the suptitle among them
        _wrap(t, 0.97 * fig.bbox.width, renderer)
    for ax in fig.axes:
        spec = ax.get_subplotspec()
        if spec is None or not ax.get_title():
            continue
        _wrap(ax.title, 0.95 * spec.get_position(fig).width * fig.bbox.width, renderer)


def _fig_legend(fig, handles, *, ncol: int, fontsize: float = 8.0):
    """Draw a legend below the panels, in as many columns (at most ``ncol``) as fit."""
    renderer = fig.canvas.get_renderer()
    ncol = max(min(ncol, len(handles)), 1)
    while True:
        leg = fig.legend(
            handles=handles,
            loc="outside lower center",
            ncol=ncol,
            fontsize=fontsize,
            frameon=False,
        )
        if ncol == 1 or leg.get_window_extent(renderer).width <= 0.97 * fig.bbox.width:
            return leg
        leg.remove()
        ncol -= 1


def _finish(fig):
    """Fit the titles, fix the layout, then place the queued labels without overlaps."""
    _fit_texts(fig)
    pending = _PENDING.pop(fig, [])
    if not pending:
        return fig
    fig.canvas.draw()
    fig.set_layout_engine("none")
    renderer = fig.canvas.get_renderer()
    for ax, specs, pts in pending:
        _place(ax, specs, pts, renderer)
    return fig


def _overlaps(b, boxes) -> bool:
    return any(b.overlaps(o) for o in boxes)


def _place(ax, specs, pts, renderer) -> None:
    to_disp = ax.transData.transform
    to_data = ax.transData.inverted().transform
    abox = ax.get_window_extent(renderer)
    scale = ax.figure.dpi / 72.0
    r_pt = 3.5 * scale
    point_boxes = [
        Bbox.from_extents(x - r_pt, y - r_pt, x + r_pt, y + r_pt) for x, y in to_disp(pts)
    ]
    placed: list = []
    # longest arcs first: they name most of the outline
    for spec in sorted(specs, key=lambda s: -s["n"]):
        a = to_disp(spec["xy"])
        d = np.array(spec["dir"], dtype=float)
        d = d * np.array([1.0, 1.0])
        chosen = None
        fallback = None
        for rad in (7, 12, 18, 26, 36, 48, 62, 80, 100):
            for turn in (0, 20, -20, 40, -40, 65, -65, 90, -90):
                c, s = math.cos(math.radians(turn)), math.sin(math.radians(turn))
                u = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
                pos = a + rad * scale * u
                ha = "left" if u[0] > 0.35 else ("right" if u[0] < -0.35 else "center")
                va = "bottom" if u[1] > 0.35 else ("top" if u[1] < -0.35 else "center")
                t = ax.text(
                    *to_data(pos),
                    spec["text"],
                    fontsize=spec["size"],
                    fontweight=spec.get("weight", "normal"),
                    color=spec["color"],
                    ha=ha,
                    va=va,
                    zorder=6,
                    bbox={"boxstyle": "round,pad=0.12", "fc": "white", "ec": "none", "alpha": 0.75},
                )
                b = t.get_window_extent(renderer).expanded(1.04, 1.1)
                inside = b.x0 >= abox.x0 and b.x1 <= abox.x1 and b.y0 >= abox.y0 and b.y1 <= abox.y1
                free = inside and not _overlaps(b, placed) and not _overlaps(b, point_boxes)
                if free:
                    chosen = (t, b, pos, rad)
                    break
                if fallback is None and inside and not _overlaps(b, placed):
                    fallback = (t, b, pos, rad)
                else:
                    t.remove()
            if chosen:
                break
        if chosen is None:
            chosen = fallback
        if chosen is None:  # nowhere free in the axes: the nearest candidate, clipped
            continue
        if fallback is not None and fallback is not chosen:
            fallback[0].remove()
        t, b, pos, rad = chosen
        placed.append(b)
        if rad > 12:
            end = to_data(pos)
            ax.plot(
                [spec["xy"][0], end[0]],
                [spec["xy"][1], end[1]],
                "-",
                lw=0.6,
                color=spec["color"],
                zorder=5,
            )


def _method_runs(recs) -> list[tuple[str, str | None]]:
    runs: list[tuple[str, str | None]] = []
    for r in recs:
        key = (r.method, r.backend)
        if key not in runs:
            runs.append(key)
    return runs


def _fmt(v, spec: str = ".1e") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return format(float(v), spec)


# --------------------------------------------------------------------------- outlines
def outline_figure(cmp: Comparison, scenario: str, *, protocol: str = "radial"):
    """Draw each run's border points over the reference region.

    One panel per method and back end (columns), raw and finished (rows); points coloured
    and shaped by their label (see :data:`LABEL_STYLES`), joined to their reference
    nearest point by a thin segment.
    """
    ref = cmp.references.get(scenario)
    recs = [r for r in cmp.points if r.scenario == scenario and r.protocol == protocol]
    if not recs:
        return None
    runs = _method_runs(recs)
    finishes = [f for f in FINISH_LABELS if any(r.finish == f for r in recs)]
    box = _region_box(ref, [r.point for r in recs], pad=0.06)
    aspect = (box[1] - box[0]) / (box[3] - box[2])
    ph = 3.1
    pw = max(1.7, min(4.0, ph * aspect + 0.55))
    if pw * len(runs) > _MAX_WIDTH:  # keep the figure readable at its printed size
        ph *= _MAX_WIDTH / (pw * len(runs))
        pw = _MAX_WIDTH / len(runs)
    width = max(pw * len(runs), _MIN_WIDTH)  # room for the title and the legend
    fig = _figure((width, ph * len(finishes) + 1.4))
    axes = np.atleast_2d(fig.subplots(len(finishes), len(runs), squeeze=False))
    summaries = {
        (o.method, o.backend, o.finish): o
        for o in cmp.outlines
        if o.scenario == scenario and o.protocol == protocol
    }
    used = set()
    for i, f in enumerate(finishes):
        for j, (m, b) in enumerate(runs):
            ax = axes[i, j]
            _draw_region(ax, ref)
            sel = _sorted(r for r in recs if (r.method, r.backend, r.finish) == (m, b, f))
            if ref is None and len(sel) > 1:  # no region to show: sketch the outline
                P = np.array([r.point for r in sel] + [sel[0].point], dtype=float)
                ax.plot(P[:, 0], P[:, 1], "-", lw=0.7, color="0.6", zorder=2)
            for r in sel:
                rp = r.reference_point
                if rp is not None and np.all(np.isfinite(np.asarray(rp, dtype=float))):
                    col = LABEL_STYLES.get(r.label, ("k",))[0]
                    ax.plot(
                        [r.point[0], rp[0]],
                        [r.point[1], rp[1]],
                        "-",
                        lw=0.8,
                        color=col,
                        zorder=2.5,
                    )
            for lab, (col, mk, _text) in LABEL_STYLES.items():
                pts = np.array([r.point for r in sel if r.label == lab]).reshape(-1, 2)
                if len(pts):
                    used.add(lab)
                    ax.plot(pts[:, 0], pts[:, 1], mk, ms=4.2, color=col, mec="k", mew=0.3, zorder=3)
            s = summaries.get((m, b, f))
            ok = sum(r.label == "ok" for r in sel)
            _style(ax, None)
            measured = (
                f"{ok}/{len(sel)} ok, Hausdorff {_fmt(s.hausdorff if s is not None else None, '.1e')}"
                if ref is not None
                else f"{len(sel)} points, not measured"
            )
            ax.set_title(f"{run_name(m, b)}, {f}\n{measured}", fontsize=8)
            _set_box(ax, box)
            if j:
                ax.set_ylabel("")
            if i + 1 < len(finishes):
                ax.set_xlabel("")
    handles: list[Artist] = [
        Line2D(
            [],
            [],
            ls="",
            marker=LABEL_STYLES[k][1],
            color=LABEL_STYLES[k][0],
            mec="k",
            mew=0.3,
            ms=6,
            label=LABEL_STYLES[k][2],
        )
        for k in LABEL_STYLES
        if k in used
    ]
    if ref is not None:
        handles.append(
            Patch(
                fc="0.86", ec="k", lw=0.7, label=f"reference region (pixel {float(ref.pixel):.2g})"
            )
        )
        handles.append(
            Line2D(
                [],
                [],
                color="0.3",
                lw=0.8,
                label="segment to the best reachable point of the same goal",
            )
        )
    else:
        handles.append(Line2D([], [], color="0.6", lw=0.7, label="points joined in goal order"))
    _fig_legend(fig, handles, ncol=4)
    note = "" if ref is not None else " (no reference region: points only, not measured)"
    fig.suptitle(
        f"{scenario}: border points of every method, {protocol} protocol, K = "
        f"{len(sel)} goals; rows raw / with the second-order finish{note}",
        fontsize=10,
    )
    return _finish(fig)


# --------------------------------------------------------------------------- Fig. 5
def _reachable_cloud(sc, box):
    """Where the task point can be: ``(mask, box)`` on a 220-pixel grid over ``box``.

    The task points of a dense grid over the joint box (unlimited joints over
    ``[-π, π]``), by the batched kinematics of
    :class:`~qpcom.region.reference.RegionProblem`, binned; ``None`` for ``n > 3`` or a
    stack of several tasks (the grid would not be dense enough, or not feasible).
    """
    model = _planar(sc)
    n = model.n
    if n > 3 or len(sc.tasks) != 1:
        return None
    problem = RegionProblem(model, sc.tasks)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    per = {1: 4001, 2: 700, 3: 80}[n]
    grids = np.meshgrid(*[np.linspace(lo[i], hi[i], per) for i in range(n)], indexing="ij")
    P = problem.values(np.column_stack([g.ravel() for g in grids]))
    bins = 220
    H, _, _ = np.histogram2d(
        P[:, 0], P[:, 1], bins=bins, range=[[box[0], box[1]], [box[2], box[3]]]
    )
    return H.T > 0, box


def fig5(cmp: Comparison):
    """Draw two-link (paper Fig. 5): each method's raw final posture and the best point.

    Start posture, target, each method's raw final posture, and the best reachable point
    (Fig. 5c) of the records (found independently of the solvers,
    :attr:`~qpcom.harness.records.EffectorRecord.reference_q`).
    """
    recs = [r for r in cmp.effector if r.finish == "raw"]
    if not recs:
        return None
    sc = cmp.scenarios[recs[0].scenario]
    model = _planar(sc)
    target = np.asarray(recs[0].target, dtype=float)
    panels = len(recs) + 1
    ncol = min(4, panels)
    nrow = math.ceil(panels / ncol)
    qs = [sc.q0] + [np.asarray(r.q) for r in recs]
    box = _full_box(model, None, qs, pad=0.05)
    box = _region_box(None, np.array([[box[0], box[2]], [box[1], box[3]], target]), pad=0.05)
    cloud = _reachable_cloud(sc, box)
    best_q = np.asarray(recs[0].reference_q, dtype=float)
    best_p = np.asarray(recs[0].reference_point, dtype=float)
    aspect = (box[1] - box[0]) / (box[3] - box[2])
    pw = min(2.7 * aspect + 0.45, _MAX_WIDTH / ncol)
    ph = (pw - 0.45) / aspect + 0.75  # room for the two-line titles
    fig = _figure((pw * ncol, nrow * ph + 1.0))
    axes = np.atleast_2d(fig.subplots(nrow, ncol, squeeze=False))
    circle = np.linspace(0, 2 * np.pi, 300)
    d_star = recs[0].reference_distance

    def common(ax):
        if cloud is not None:
            _shade(ax, cloud[0], cloud[1], _REACH_SHADE)
        ax.plot(*target, "s", ms=8, color="k", zorder=5)
        if d_star is not None:
            ax.plot(
                target[0] + d_star * np.cos(circle),
                target[1] + d_star * np.sin(circle),
                ":",
                color="C0",
                lw=1.0,
                zorder=1,
            )
        ax.plot(*best_p, "*", ms=13, color="gold", mec="k", mew=0.6, zorder=5.5)

    for ax, r in zip(axes.flat, recs):
        common(ax)
        draw_posture(
            ax,
            model,
            sc.q0,
            color="0.8",
            alpha=0.5,
            show_com=False,
            highlight_limits=False,
            zorder=1.5,
        )
        draw_posture(ax, model, r.q, show_com=False)
        p = np.asarray(r.point, dtype=float)
        ax.plot(*p, "o", ms=4, color="C3", mec="k", mew=0.4, zorder=6)
        ax.plot([p[0], target[0]], [p[1], target[1]], "--", color="C3", lw=1)
        _style(ax)
        ax.set_title(
            f"{run_name(r.method, r.backend)} (raw): {r.status}, "
            f"{r.limits or 'no limit'}\nerror {r.distance:.4f}, error − d* = "
            f"{_fmt(r.global_error, '.1e')}",
            fontsize=8,
        )
        _set_box(ax, box)
    k = len(recs)
    ax = axes.flat[k]
    common(ax)
    draw_posture(ax, model, best_q, show_com=False)
    ax.plot([best_p[0], target[0]], [best_p[1], target[1]], "--", color="C3", lw=1)
    _style(ax)
    ax.set_title(
        f"best reachable point (Fig. 5c): {_compact(model.limit_state(best_q))}\n"
        f"error d* = {_fmt(d_star, '.4f')} (multi-start L-BFGS-B)",
        fontsize=8,
    )
    _set_box(ax, box)
    k += 1
    for ax in axes.flat[k:]:
        ax.set_visible(False)
    handles = [
        Line2D([], [], ls="", marker="s", color="k", ms=7, label="target (unreachable)"),
        Line2D([], [], ls="", marker="o", color="C3", ms=5, label="end effector"),
        Line2D([], [], ls="--", color="C3", label="task error"),
        Line2D([], [], ls=":", color="C0", label="circle of radius d* (reference distance)"),
        Line2D(
            [], [], ls="", marker="*", color="gold", mec="k", ms=10, label="best reachable point"
        ),
        Patch(fc="0.8", alpha=0.5, ec="k", label="start posture"),
        Patch(fc=LIMIT_COLOR, ec="k", label="segment of a joint at its limit"),
        Patch(fc=_REACH_SHADE, ec="none", label="reachable effector positions (joint grid)"),
    ]
    _fig_legend(fig, handles, ncol=4)
    fig.suptitle(f"{sc.name}: {sc.description}", fontsize=10)
    return _finish(fig)


# --------------------------------------------------------------------------- Fig. 2
def fig2(cmp: Comparison):
    """Draw chain16 (paper Fig. 2): postures at the goals and each method's CoM path.

    The postures of the preferred method; one small panel per method with steps per goal
    and path/straight ratios.
    """
    recs = [r for r in cmp.paths if r.finish == "raw"]
    if not recs or any(r.path is None for r in recs):
        return None
    sc = cmp.scenarios[recs[0].scenario]
    model = _planar(sc)
    runs = _method_runs(recs)
    best = next((k for k in PREFERRED_METHODS for (m, _b) in runs if m == k), runs[0][0])
    bsel = [r for r in recs if r.method == best]
    bsel = [r for r in bsel if r.backend == bsel[0].backend]
    qs = [sc.q0] + [np.asarray(r.q) for r in bsel]
    box = _full_box(model, None, qs, pad=0.05)
    goals = np.asarray(sc.goals, dtype=float)
    allpath = np.vstack([np.asarray(r.path).reshape(-1, 2) for r in recs] + [goals])
    pbox = _region_box(None, allpath, pad=0.08)
    ncol = math.ceil(len(runs) / 2)
    fig = _figure((5.6 + 2.6 * ncol, 4.9))
    gs = fig.add_gridspec(2, 2 + ncol, width_ratios=[1.1, 1.1] + [1.0] * ncol)
    ax = fig.add_subplot(gs[:, :2])
    letters = "abcdefghijklmnopqrstuvwxyz"
    draw_posture(ax, model, sc.q0, color="0.75", goal=None)
    ax.annotate(
        "(a)", tuple(model.com(sc.q0)), xytext=(5, -13), textcoords="offset points", fontsize=9
    )
    for k, r in enumerate(bsel):
        draw_posture(ax, model, r.q, goal=r.goal, color=f"C{k}", alpha=0.85)
        ax.annotate(
            f"({letters[k + 1]})",
            tuple(r.point),
            xytext=(7, 7),
            textcoords="offset points",
            fontsize=9,
        )
        path = np.asarray(r.path).reshape(-1, 2)
        ax.plot(path[:, 0], path[:, 1], "-", marker=".", ms=3, color="k", lw=0.8, zorder=4)
    _style(
        ax,
        f"{run_name(best, bsel[0].backend)} (raw): start (a), postures at the goals "
        f"(b)–({letters[len(bsel)]})\nblack: the CoM path, one dot per step",
        fontsize=8.5,
    )
    _set_box(ax, box)
    for j, (m, b) in enumerate(runs):  # row by row
        axp = fig.add_subplot(gs[j // ncol, 2 + j % ncol])
        sel = [r for r in recs if (r.method, r.backend) == (m, b)]
        for gi, r in enumerate(sel):
            path = np.asarray(r.path).reshape(-1, 2)
            axp.plot(path[:, 0], path[:, 1], "-", marker=".", ms=3.5, lw=1.0, color=f"C{gi}")
            axp.plot(*np.asarray(r.start), "o", ms=3, color="k")
        axp.plot(goals[:, 0], goals[:, 1], "s", ms=6, mfc="0.8", mec="0.4", zorder=0.5)
        steps = "/".join(
            str(r.steps_to_reach if r.steps_to_reach is not None else "–") for r in sel
        )
        ratio = max((r.path_ratio or 0.0) for r in sel)
        _style(axp, f"{run_name(m, b)}: steps {steps}\npath/straight ≤ {ratio:.3f}", fontsize=8)
        _set_box(axp, pbox)
    fig.suptitle(
        f"{sc.name}: {sc.description}; right: every method's CoM path (raw), one colour per "
        "goal, grey squares the goals, steps to reach each goal",
        fontsize=10,
    )
    return _finish(fig)


# --------------------------------------------------------------------------- Fig. 6
def _named_states(n: int) -> list[tuple[str, str]]:
    return [
        ("Max1", "(6a) Max1 and a singular rest"),
        ("Min1", "(6b) entering Min1"),
        ("Min1 Min2", "(6c) Min1, entering Min2"),
        (" ".join(f"Min{i + 1}" for i in range(n)), "(6d) all at Min"),
        (" ".join(f"Max{i + 1}" for i in range(n)), "(6e) all at Max"),
    ]


def _conventions(ax) -> None:
    """Draw a panel explaining the drawing convention (paper section 5)."""
    ax.set_axis_off()
    handles = [
        Patch(fc="0.86", ec="k", lw=0.7, label="reference region (independent)"),
        Patch(fc="0.35", ec="k", label="segment, width ∝ m/L at its effector side"),
        Patch(fc=LIMIT_COLOR, ec="k", label="segment whose joint is at a limit"),
        Line2D([], [], ls="", marker="s", color="k", ms=8, label="centre of mass"),
        Line2D(
            [],
            [],
            color=_GOAL_ARROW,
            marker=">",
            ms=5,
            lw=1.6,
            label="direction to the border point's goal",
        ),
    ]
    ax.legend(handles=handles, loc="center", fontsize=8, frameon=False)


def fig6(cmp: Comparison, scenario: str = "arm3"):
    """Draw arm3 (paper Fig. 6): the border arcs by limit state and the named postures."""
    ref = cmp.references.get(scenario)
    if scenario not in cmp.scenarios or ref is None:
        return None
    sc = cmp.scenarios[scenario]
    m = _planar(sc)
    recs = _pick(cmp, scenario)
    fig = _figure((13.0, 7.0))
    gs = fig.add_gridspec(2, 4, width_ratios=[1.9, 1, 1, 1])
    ax0 = fig.add_subplot(gs[:, 0])
    _draw_region(ax0, ref)
    _draw_arcs(fig, ax0, recs, m.n, centre=ref.centroid, fontsize=8.5, ms=5)
    run = run_name(recs[0].method, recs[0].backend) if recs else "none"
    _style(ax0, f"border points by limit state\n({run}, finished, {len(recs)} radial goals)")
    box = _region_box(ref, [r.point for r in recs], pad=0.06)
    cx, w = 0.5 * (box[0] + box[1]), box[1] - box[0]
    _set_box(ax0, (cx - 0.8 * w, cx + 0.8 * w, box[2], box[3]))
    names = _named_states(m.n)
    spots = [(0, 1), (0, 2), (0, 3), (1, 1), (1, 2)]
    shown = []
    for state, what in names:
        goal = None
        if state == names[3][0]:
            q = m.lower.copy()
        elif state == names[4][0]:
            q = m.upper.copy()
        else:
            cand = [r for r in recs if (r.limits or "free") == state]
            q = None
            if cand:
                r = cand[len(cand) // 2]
                q, goal = np.asarray(r.q), np.asarray(r.goal)
        shown.append((what, state, q, goal))
    full = _full_box(
        m, ref, [q for _w, _s, q, _g in shown if q is not None] + [np.zeros(m.n)], pad=0.04
    )
    for (row, col), (what, state, q, goal) in zip(spots, shown):
        ax = fig.add_subplot(gs[row, col])
        _draw_region(ax, ref)
        if q is None:
            _style(ax, f"{what}:\nno border point in state {state}", fontsize=8)
            continue
        if not np.all(np.isfinite(q)):
            _style(ax, f"{what}: unlimited joints", fontsize=8)
            continue
        draw_posture(ax, m, q)
        if goal is not None:
            p = m.com(q)
            u = (goal - p) / np.linalg.norm(goal - p)
            ax.annotate(
                "",
                xy=tuple(p + 0.3 * m.reach * u),
                xytext=tuple(p),
                arrowprops={"arrowstyle": "-|>", "color": _GOAL_ARROW, "lw": 1.6},
                zorder=7,
            )
        lab = _compact(m.limit_state(q))
        _style(ax, f"{what}:\n{lab}", fontsize=8.5)
        _set_box(ax, full)
    _conventions(fig.add_subplot(gs[1, 3]))
    fig.suptitle(f"{sc.name}: {sc.description}", fontsize=11)
    return _finish(fig)


# --------------------------------------------------------------------------- Fig. 7
def fig7(cmp: Comparison, scenario: str = "arm20"):
    """Draw arm20 (paper Fig. 7): the doubly curved posture and the two borders.

    Doubly curved posture (a), inner border traced from it (b), the all-Min posture (c),
    outer border arcs by limit state (d).

    The inner border comes from the comparison's concave protocol, else from its
    :attr:`~qpcom.harness.records.Comparison.figure_points`.
    """
    ref = cmp.references.get(scenario)
    if scenario not in cmp.scenarios or ref is None:
        return None
    sc = cmp.scenarios[scenario]
    m = _planar(sc)
    q_dc = doubly_curved_posture(m)
    if not (np.all(np.isfinite(m.lower)) and np.all(np.isfinite(m.upper))):
        return None
    outer = _pick(cmp, scenario)
    method = outer[0].method if outer else "cic-active"
    backend = outer[0].backend if outer else None
    inner = [
        r
        for r in cmp.points
        if r.scenario == scenario
        and r.protocol == "concave"
        and r.finish == "newton"
        and r.start == "doubly-curved"
        and (r.method, r.backend) == (method, backend)
    ]
    if inner:
        inner_q = [np.asarray(r.q) for r in inner]
        inner_goals = [np.asarray(r.goal) for r in inner]
        traced = "from the comparison's concave protocol"
    else:  # the comparison did not run the concave protocol: the harness traced it apart
        pts = [r for r in cmp.figure_points if r.scenario == scenario]
        inner_q = [np.asarray(r.q) for r in pts]
        inner_goals = [np.asarray(r.goal) for r in pts]
        if pts:
            method, backend = pts[0].method, pts[0].backend
        traced = f"traced for the figure ({len(pts)} concave goals)"
    full = _full_box(m, ref, [q_dc, m.lower, m.upper], pad=0.03)
    zoom = _region_box(ref, [r.point for r in outer], pad=0.05)
    zw = zoom[1] - zoom[0]
    dbox = (zoom[0] - 0.35 * zw, zoom[1] + 0.35 * zw, zoom[2], zoom[3])

    def ratio(bx):
        return (bx[1] - bx[0]) / (bx[3] - bx[2])

    widths = [ratio(full), ratio(zoom), ratio(full), ratio(dbox)]
    height = 6.2
    fig = _figure((min(sum(widths) * (height - 1.3) + 2.4, _MAX_WIDTH), height))
    gs = fig.add_gridspec(1, 4, width_ratios=widths)
    a, b, c, d = (fig.add_subplot(gs[0, i]) for i in range(4))
    for ax in (a, b, c, d):
        _draw_region(ax, ref)
    draw_posture(a, m, q_dc)
    _style(a, f"(a) doubly curved:\n{_compact(m.limit_state(q_dc))}", fontsize=9)
    _set_box(a, full)
    draw_posture(c, m, m.lower.copy())
    _style(c, f"(c) all Min, singly curved:\n{_compact(m.limit_state(m.lower))}", fontsize=9)
    _set_box(c, full)
    b.plot(*m.com(q_dc), "s", ms=7, color="k", zorder=4, label="CoM of (a), the start")
    if inner_q:
        P = np.array([m.com(q) for q in inner_q])
        G = np.array(inner_goals, dtype=float).reshape(-1, 2)
        # on the region's outline (within 1.5 pixels of an exact boundary point) or inside
        bnd = np.asarray(ref.outline_points(), dtype=float).reshape(-1, 2)
        near = np.array([np.min(np.linalg.norm(bnd - x, axis=1)) for x in P])
        on = near <= 1.5 * float(ref.pixel)
        for x, g in zip(P, G):
            b.plot([x[0], g[0]], [x[1], g[1]], "-", lw=0.5, color="0.55", zorder=2)
        b.plot(
            G[:, 0],
            G[:, 1],
            "s",
            ms=3.5,
            mfc="0.8",
            mec="0.4",
            zorder=2.5,
            label=f"concave goals ({len(G)})",
        )
        if on.any():
            b.plot(
                P[on, 0],
                P[on, 1],
                "o",
                ms=5,
                color="C1",
                mec="k",
                mew=0.4,
                zorder=3,
                label=f"end on the region's border ({int(on.sum())})",
            )
        if (~on).any():
            b.plot(
                P[~on, 0],
                P[~on, 1],
                "D",
                ms=5,
                color="C4",
                mec="k",
                mew=0.4,
                zorder=3,
                label=f"end inside the region ({int((~on).sum())})",
            )
    b.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, frameon=False)
    _style(
        b,
        f"(b) inner border, warm-started from (a)\n{run_name(method, backend)}, {traced}",
        fontsize=8.5,
    )
    _set_box(
        b,
        _region_box(
            ref,
            np.vstack([[zoom[0], zoom[2]], [zoom[1], zoom[3]]] + ([G] if inner_q else [])),
            pad=0.03,
        ),
    )
    _draw_arcs(fig, d, outer, m.n, centre=ref.centroid, fontsize=8, ms=4.5)
    _style(
        d,
        f"(d) outer border: limits with a singular rest\n"
        f"{run_name(method, backend)}, finished, {len(outer)} radial goals",
        fontsize=8.5,
    )
    _set_box(d, dbox)
    fig.suptitle(f"{sc.name}: {sc.description}", fontsize=11)
    return _finish(fig)


# --------------------------------------------------------------------------- Fig. 8
def fig8(cmp: Comparison, scenario: str = "arm20-fixed-end"):
    """Draw arm20-fixed-end (paper Fig. 8): border arcs and successive postures.

    Border arcs by limit state over the region under the effector constraint, and
    successive postures taking the CoM to the lower part.

    Drawn from the border points alone (and said so) when the reference is missing.
    """
    if scenario not in cmp.scenarios:
        return None
    recs = _pick(cmp, scenario)
    if not recs:
        return None
    sc, ref = cmp.scenarios[scenario], cmp.references.get(scenario)
    m = _planar(sc)
    pts = np.array([r.point for r in recs], dtype=float)
    fig = _figure((13.0, 6.4))
    gs = fig.add_gridspec(1, 2, width_ratios=[1.0, 1.15])
    a = fig.add_subplot(gs[0, 0])
    b = fig.add_subplot(gs[0, 1])
    _draw_region(a, ref)
    _draw_region(b, ref)
    eff = None
    if sc.com_level > 0:
        t0 = sc.tasks[0]
        eff = np.asarray(getattr(t0, "target", None), dtype=float)
    # successive postures: the CoM from its start down to the lowest border points
    c0 = m.com(sc.q0)
    lower = sorted((r for r in recs if r.point[1] < c0[1]), key=lambda r: -r.point[1])
    # CoM squares small against this narrow region, each posture's CoM apart from the last
    com_size = 0.012 * m.reach
    gap = 1.5 * com_size
    picks: list = []
    last = c0
    for r in lower:  # going down, each posture's CoM clearly apart from the previous one
        if np.linalg.norm(np.asarray(r.point) - last) >= gap:
            picks.append(r)
            last = np.asarray(r.point)
    if lower and (not picks or picks[-1] is not lower[-1]):
        if picks and np.linalg.norm(np.asarray(picks[-1].point) - lower[-1].point) < gap:
            picks[-1] = lower[-1]
        else:
            picks.append(lower[-1])
    picks = picks[-3:]
    draw_posture(a, m, sc.q0, color="0.75", highlight_limits=False, com_size=com_size)
    for j, r in enumerate(picks):
        draw_posture(
            a,
            m,
            np.asarray(r.q),
            color=f"C{j}",
            alpha=0.75,
            highlight_limits=False,
            zorder=2.0 + 0.5 * j,
            com_size=com_size,
        )
    _number_postures(fig, a, c0, [np.asarray(r.point, dtype=float) for r in picks], com_size)
    if eff is not None:
        for ax in (a, b):
            ax.plot(*eff, "x", color="k", ms=9, mew=2, zorder=8, label="fixed end effector")
        a.legend(fontsize=8, loc="upper left")
    full = _full_box(m, ref, [sc.q0] + [np.asarray(r.q) for r in picks], pad=0.04)
    _style(
        a,
        "start posture (grey) and successive border postures 1–"
        f"{len(picks)} towards the lower part",
        fontsize=9,
    )
    _set_box(a, full)
    if ref is None and len(pts) > 1:
        P = np.vstack([pts, pts[:1]])
        b.plot(
            P[:, 0],
            P[:, 1],
            "--",
            lw=0.7,
            color="0.6",
            zorder=2,
            label="border points joined in goal order",
        )
        b.legend(  # below the panel, clear of the points and their labels
            fontsize=7.5, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, frameon=False
        )
    _draw_arcs(
        fig, b, recs, m.n, centre=ref.centroid if ref is not None else None, fontsize=8, ms=4.5
    )
    zoom = _region_box(ref, pts, pad=0.05)
    w = zoom[1] - zoom[0]
    _set_box(b, (zoom[0] - 0.45 * w, zoom[1] + 0.45 * w, zoom[2], zoom[3]))
    run = run_name(recs[0].method, recs[0].backend)
    note = "" if ref is not None else "\nreference region not available: border points only"
    _style(
        b,
        f"border points by limit state ({run}, finished, {len(recs)} radial goals){note}",
        fontsize=9,
    )
    fig.suptitle(f"{sc.name}: {sc.description}", fontsize=11)
    return _finish(fig)


def _number_postures(fig, ax, start: np.ndarray, coms: list[np.ndarray], side: float) -> None:
    """Queue the numbers 1, 2, ... of the successive postures beside their CoM squares.

    Placed by :func:`_finish` like the arc labels: pushed outward from the squares' middle,
    clear of every CoM square (its corners and centre are the points to avoid), with a
    leader line when pushed away.
    """
    if not coms:
        return
    centres = np.vstack([start] + coms)
    middle = centres.mean(axis=0)
    corners = np.array([[-1, -1], [-1, 1], [1, -1], [1, 1], [0, 0]], dtype=float) * 0.5 * side
    avoid = (centres[:, None, :] + corners[None]).reshape(-1, 2)
    specs = []
    for j, p in enumerate(coms):
        d = p - middle
        d = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-12 else np.array([1.0, 0.0])
        specs.append(
            {
                "text": f"{j + 1}",
                "xy": p,
                "dir": d,
                "color": f"C{j}",
                "size": 9,
                "weight": "bold",
                "n": len(coms) - j,
            }
        )
    _PENDING.setdefault(fig, []).append((ax, specs, avoid))


# --------------------------------------------------------------------------- output
def save_figures(cmp: Comparison, out_dir) -> list[Path]:
    """Draw every figure the comparison supports and write them as PNG into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    makers: dict[str, Callable[[], Figure | None]] = {
        "fig5_two_link.png": lambda: fig5(cmp),
        "fig2_chain16.png": lambda: fig2(cmp),
        "fig6_arm3.png": lambda: fig6(cmp),
        "fig7_arm20.png": lambda: fig7(cmp),
        "fig8_arm20_fixed_end.png": lambda: fig8(cmp),
    }
    protocols = sorted({r.protocol for r in cmp.points})
    names = sorted({r.scenario for r in cmp.points})
    for name in names:
        for proto in protocols:
            if any(r.scenario == name and r.protocol == proto for r in cmp.points):
                makers[f"outline_{name}_{proto}.png"] = functools.partial(
                    outline_figure, cmp, name, protocol=proto
                )
    written = []
    for fname, make in makers.items():
        fig = make()
        if fig is None:
            continue
        path = out / fname
        fig.savefig(path)
        written.append(path)
    return written
