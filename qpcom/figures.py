"""The paper's figures, regenerated from a comparison, and each method's outline.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot (safe
headless, Agg); :func:`save_figures` writes them as PNG.

=====================  ==================================================================
function               figure
=====================  ==================================================================
:func:`fig5`           two-link (paper Fig. 5): each method's final posture, raw
:func:`fig6`           arm3 (Fig. 6): region, border arcs by limit state, the postures
                       at the named states (Max1; entering Min1; Min1 entering Min2;
                       Min1 Min2 Min3; Max1 Max2 Max3)
:func:`fig7`           arm20 (Fig. 7): doubly curved posture, inner border traced from
                       it, the all-Min posture, outer border
:func:`fig8`           arm20-fixed-end (Fig. 8): region under the effector constraint
                       with successive border postures
:func:`fig2`           chain16 (Fig. 2): CoM paths through the successive goals
:func:`outline_figure` any border scenario: each method's points over the reference region
=====================  ==================================================================

Border arcs are labelled by their limit state in the paper's names (``"Max1 Min2"``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .compare import FINISH_LABELS, Comparison, _run_name, _trace, limit_label
from .drawing import draw_posture
from .errors import QpcomError

__all__ = [
    "fig2",
    "fig5",
    "fig6",
    "fig7",
    "fig8",
    "outline_figure",
    "save_figures",
    "LABEL_COLORS",
]

LABEL_COLORS = {"ok": "#1a9850", "local": "#fdae61", "fold": "#7b3294", "not-stationary": "#d73027"}
_PREFERRED = ("cic-active", "qp", "cic-clamp", "cic", "naive")


def _figure(nrows: int, ncols: int, *, size=(4.2, 3.8), dpi: int = 110):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(size[0] * ncols, size[1] * nrows), dpi=dpi, layout="constrained")
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).reshape(nrows, ncols)
    for ax in axes.flat:
        ax.set_aspect("equal")
        ax.set_xlabel("x [length]")
        ax.set_ylabel("y [length]")
    return fig, axes


def _draw_region(ax, ref, *, outline: bool = True) -> None:
    """The reference raster (light) and its outline (thin black)."""
    if ref is None:
        return
    raster = np.asarray(ref.raster, dtype=float)
    ext = list(np.asarray(ref.extent, dtype=float).reshape(-1))
    ax.imshow(
        np.ma.masked_where(raster == 0, raster),
        origin="lower",
        extent=ext,
        cmap="Greys",
        vmin=0,
        vmax=4,
        interpolation="nearest",
        zorder=0,
    )
    if outline:
        pts = np.asarray(ref.outline_points(), dtype=float).reshape(-1, 2)
        ax.plot(
            pts[:, 0],
            pts[:, 1],
            ".",
            ms=0.8,
            color="k",
            zorder=0.5,
            label=f"reference outline (pixel {float(ref.pixel):.2g})",
        )
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])


def _pick(cmp: Comparison, scenario: str, *, finish="newton", protocol="radial"):
    """Border records of one run of ``scenario``: the preferred method available."""
    recs = [
        r
        for r in cmp.points
        if r["scenario"] == scenario and r["finish"] == finish and r["protocol"] == protocol
    ]
    for m in _PREFERRED:
        sel = [r for r in recs if r["method"] == m]
        if sel:
            b = sel[0]["backend"]
            return [r for r in sel if r["backend"] == b]
    return recs


def _label_arcs(ax, recs, *, fontsize: float = 7.0) -> None:
    """Colour border points by limit state and write each arc's state beside it.

    Points are taken in goal order (around the outline); consecutive points with the same
    limit state form an arc, labelled at its middle point.
    """
    if not recs:
        return
    labels = [r["limits"] or "free" for r in recs]
    names = sorted(set(labels))
    from matplotlib import colormaps

    cmap = colormaps["tab10" if len(names) <= 10 else "tab20"]
    color = {nm: cmap(i % cmap.N) for i, nm in enumerate(names)}
    pts = np.array([r["point"] for r in recs])
    for nm in names:
        sel = np.array([lab == nm for lab in labels])
        ax.plot(pts[sel, 0], pts[sel, 1], "o", ms=3.5, color=color[nm], zorder=3, label=nm)
    start = 0
    centre = pts.mean(axis=0)
    for i in range(1, len(recs) + 1):
        if i == len(recs) or labels[i] != labels[start]:
            mid = pts[(start + i - 1) // 2]
            d = mid - centre
            d = d / (np.linalg.norm(d) or 1.0)
            ax.annotate(
                labels[start],
                mid,
                xytext=(12 * d[0], 12 * d[1]),
                textcoords="offset points",
                fontsize=fontsize,
                ha="center",
                va="center",
                color=color[labels[start]],
                zorder=4,
            )
            start = i


def outline_figure(cmp: Comparison, scenario: str, *, protocol: str = "radial"):
    """Each run's border points over the reference region; rows raw / newton.

    The first column shows the reference with the border arcs labelled by limit state
    (from the preferred method's finished points); the others colour each method's points
    by their label (ok, local, fold, not-stationary).
    """
    ref = cmp.references.get(scenario)
    recs = [r for r in cmp.points if r["scenario"] == scenario and r["protocol"] == protocol]
    runs = []
    for r in recs:
        key = (r["method"], r["backend"])
        if key not in runs:
            runs.append(key)
    finishes = [f for f in FINISH_LABELS if any(r["finish"] == f for r in recs)]
    fig, axes = _figure(max(len(finishes), 1), len(runs) + 1, size=(3.4, 3.2))
    ax0 = axes[0, 0]
    _draw_region(ax0, ref)
    _label_arcs(ax0, _pick(cmp, scenario, protocol=protocol))
    ax0.set_title(f"{scenario}: reference, arcs by limit state", fontsize=9)
    ax0.legend(fontsize=6, loc="best", markerscale=1.5)
    for ax in axes[1:, 0]:
        ax.set_visible(False)
    for i, f in enumerate(finishes):
        for j, (m, b) in enumerate(runs):
            ax = axes[i, j + 1]
            _draw_region(ax, ref)
            sel = [r for r in recs if r["method"] == m and r["backend"] == b and r["finish"] == f]
            for lab, col in LABEL_COLORS.items():
                pts = np.array([r["point"] for r in sel if r["label"] == lab]).reshape(-1, 2)
                if len(pts):
                    ax.plot(
                        pts[:, 0],
                        pts[:, 1],
                        "o",
                        ms=3.5,
                        color=col,
                        zorder=3,
                        label=f"{lab} ({len(pts)})",
                    )
            ok = sum(r["label"] == "ok" for r in sel)
            ax.set_title(f"{_run_name(m, b)}, {f}: {ok}/{len(sel)} ok", fontsize=9)
            ax.legend(fontsize=6, loc="best")
    fig.suptitle(
        f"{scenario}: border points of every method ({protocol} protocol) over the reference "
        "region",
        fontsize=10,
    )
    return fig


def fig5(cmp: Comparison):
    """Two-link (paper Fig. 5): start posture, target, each method's raw final posture."""
    recs = [r for r in cmp.effector if r["finish"] == "raw"]
    if not recs:
        return None
    sc = cmp.scenarios[recs[0]["scenario"]]
    fig, axes = _figure(1, len(recs), size=(3.3, 3.3))
    for ax, r in zip(axes[0], recs):
        target = np.asarray(r["target"])
        draw_posture(ax, sc.model, sc.q0, color="0.8", alpha=0.6, show_com=False)
        draw_posture(ax, sc.model, r["q"], show_com=False)
        ax.plot(*target, "s", ms=7, color="k", label="target")
        ax.plot(*r["point"], "o", ms=5, color="C3", label="end effector")
        ax.plot(
            [r["point"][0], target[0]],
            [r["point"][1], target[1]],
            "--",
            color="C3",
            lw=1,
            label=f"task error {r['distance']:.4f}",
        )
        circle = np.linspace(0, 2 * np.pi, 200)
        d = r["reference_distance"]
        ax.plot(
            target[0] + d * np.cos(circle),
            target[1] + d * np.sin(circle),
            ":",
            color="C0",
            lw=1,
            label=f"best reachable d* = {d:.4f}",
        )
        ax.set_title(
            f"{_run_name(r['method'], r['backend'])} (raw): {r['status']}\n"
            f"error - d* = {r['global_error']:.2e}; {r['limits'] or 'no limit'}",
            fontsize=9,
        )
        ax.legend(fontsize=6, loc="lower left")
        ax.set_xlim(-1.2, 2.2)
        ax.set_ylim(-0.9, 2.2)
    fig.suptitle(f"Fig. 5, {sc.name}: {sc.description}", fontsize=10)
    return fig


def fig2(cmp: Comparison):
    """Chain16 (paper Fig. 2): CoM paths through the goals, postures at each goal."""
    recs = [r for r in cmp.paths if r["finish"] == "raw"]
    if not recs:
        return None
    sc = cmp.scenarios[recs[0]["scenario"]]
    runs = []
    for r in recs:
        if (r["method"], r["backend"]) not in runs:
            runs.append((r["method"], r["backend"]))
    fig, axes = _figure(1, 2, size=(5.0, 4.6))
    ax, axp = axes[0]
    for j, (m, b) in enumerate(runs):
        sel = [r for r in recs if (r["method"], r["backend"]) == (m, b)]
        path = np.vstack([r["path"] for r in sel])
        axp.plot(
            path[:, 0],
            path[:, 1],
            "-",
            marker=".",
            ms=3,
            lw=1,
            color=f"C{j}",
            label=_run_name(m, b),
        )
    best = next((k for k in _PREFERRED for (m, _b) in runs if m == k), runs[0][0])
    sel = [r for r in recs if r["method"] == best]
    letters = "abcdefghijklmnopqrstuvwxyz"
    draw_posture(ax, sc.model, sc.q0, color="0.75", label="(a) start")
    ax.annotate("(a)", sc.model.com(sc.q0), xytext=(4, -12), textcoords="offset points")
    for k, r in enumerate(sel):
        draw_posture(ax, sc.model, r["q"], goal=r["goal"], color=f"C{k + 1}", alpha=0.8)
        ax.annotate(f"({letters[k + 1]})", r["point"], xytext=(6, 6), textcoords="offset points")
        ax.plot(r["path"][:, 0], r["path"][:, 1], "-", color="k", lw=0.8)
    ax.set_title(f"{best} (raw): postures at the goals", fontsize=9)
    for axx in (ax, axp):
        axx.plot(sc.goals[:, 0], sc.goals[:, 1], "s", ms=6, color="0.6", label="goals")
    axp.set_title("CoM paths, every method (raw): steps as dots", fontsize=9)
    axp.legend(fontsize=7)
    ratio = max((r["path_ratio"] or 0) for r in sel)
    fig.suptitle(
        f"Fig. 2, {sc.name}: {sc.description}; {best} path/straight <= {ratio:.3f}", fontsize=10
    )
    return fig


def _named_states(n: int) -> list[tuple[str, str]]:
    return [
        ("Max1", "Max1 and a singular rest (6a)"),
        ("Min1", "entering Min1 (6b)"),
        ("Min1 Min2", "Min1, entering Min2 (6c)"),
        (" ".join(f"Min{i + 1}" for i in range(n)), "all at Min (6d)"),
        (" ".join(f"Max{i + 1}" for i in range(n)), "all at Max (6e)"),
    ]


def fig6(cmp: Comparison, scenario: str = "arm3"):
    """Arm3 (paper Fig. 6): the region, arcs by limit state and the named postures."""
    if scenario not in cmp.scenarios or cmp.references.get(scenario) is None:
        return None
    sc, ref = cmp.scenarios[scenario], cmp.references[scenario]
    recs = _pick(cmp, scenario)
    fig, axes = _figure(2, 3, size=(4.0, 3.6))
    ax0 = axes[0, 0]
    _draw_region(ax0, ref)
    _label_arcs(ax0, recs)
    ax0.set_title("border points by limit state", fontsize=9)
    ax0.legend(fontsize=6)
    m = sc.model
    for ax, (state, what) in zip(axes.flat[1:], _named_states(m.n)):
        _draw_region(ax, ref)
        if state == " ".join(f"Min{i + 1}" for i in range(m.n)):
            q, goal = m.lower.copy(), None
        elif state == " ".join(f"Max{i + 1}" for i in range(m.n)):
            q, goal = m.upper.copy(), None
        else:
            cand = [r for r in recs if r["limits"] == state]
            if not cand:
                ax.set_title(f"{what}: no border point in state {state}", fontsize=8)
                continue
            r = cand[len(cand) // 2]
            q, goal = r["q"], r["goal"]
        if not (np.all(np.isfinite(q))):
            ax.set_title(f"{what}: unlimited joints", fontsize=8)
            continue
        draw_posture(ax, m, q)
        if goal is not None:
            g = np.asarray(goal)
            p = m.com(q)
            ax.annotate(
                "",
                xy=p,
                xytext=p + 0.25 * (g - p) / np.linalg.norm(g - p),
                arrowprops={"arrowstyle": "<-", "color": "0.4"},
            )
        lab = limit_label(m.limit_state(q), m.names) or "free"
        ax.set_title(f"{what}: {lab}", fontsize=9)
        ext = np.asarray(ref.extent, dtype=float)
        ax.set_xlim(min(ext[0], -0.2), max(ext[1], m.reach))
        ax.set_ylim(min(ext[2], -m.reach * 0.6), max(ext[3], m.reach * 0.6))
    fig.suptitle(f"Fig. 6, {sc.name}: {sc.description}", fontsize=10)
    return fig


def fig7(cmp: Comparison, scenario: str = "arm20", *, goals: int | None = None):
    """Arm20 (paper Fig. 7): doubly curved posture (a), inner border traced from it (b),
    the all-Min posture (c), outer border (d)."""
    if scenario not in cmp.scenarios or cmp.references.get(scenario) is None:
        return None
    sc, ref = cmp.scenarios[scenario], cmp.references[scenario]
    m = sc.model
    half = m.n // 2
    q_dc = np.r_[m.upper[:half], m.lower[half:]]
    if not np.all(np.isfinite(q_dc)):
        return None
    k = goals or int(cmp.settings.get("goals", 24))
    method = next((r["method"] for r in _pick(cmp, scenario)), "cic-active")
    backend = next((r["backend"] for r in _pick(cmp, scenario)), None)
    inner = [
        r
        for r in cmp.points
        if r["scenario"] == scenario
        and r["protocol"] == "concave"
        and r["finish"] == "newton"
        and r["start"] == "doubly-curved"
        and (r["method"], r["backend"]) == (method, backend)
    ]
    if inner:
        inner_q = [r["q"] for r in inner]
    else:  # the comparison did not run the concave protocol: trace it for the figure
        try:
            pts = _trace(sc, method, backend, "concave", 2 * k, "newton", 0, {}, reference=ref)
        except (ImportError, QpcomError):
            pts = []
        inner_q = [p.q for p in pts if p.start == "doubly-curved"]
    fig, axes = _figure(2, 2, size=(4.6, 3.6))
    (a, b), (c, d) = axes
    for ax in axes.flat:
        _draw_region(ax, ref)
    draw_posture(a, m, q_dc)
    a.set_title(
        "(a) doubly curved: " + limit_label(m.limit_state(q_dc), m.names)[:40] + " ...", fontsize=8
    )
    if inner_q:
        pts = np.array([m.com(q) for q in inner_q])
        b.plot(pts[:, 0], pts[:, 1], "o", ms=3, color="C1", label="inner border points", zorder=3)
        draw_posture(b, m, inner_q[len(inner_q) // 2], alpha=0.8)
        b.legend(fontsize=6)
    b.set_title(
        f"(b) inner border, warm-started from (a): {_run_name(method, backend)}", fontsize=8
    )
    draw_posture(c, m, m.lower.copy())
    c.set_title("(c) all Min: singly curved", fontsize=8)
    outer = _pick(cmp, scenario)
    _label_arcs(d, outer, fontsize=5)
    if outer:
        draw_posture(d, m, outer[0]["q"], alpha=0.8)
    d.set_title("(d) outer border: limits with a singular rest", fontsize=8)
    fig.suptitle(f"Fig. 7, {sc.name}: {sc.description}", fontsize=10)
    return fig


def fig8(cmp: Comparison, scenario: str = "arm20-fixed-end"):
    """Arm20-fixed-end (paper Fig. 8): region under the effector constraint, postures."""
    if scenario not in cmp.scenarios or cmp.references.get(scenario) is None:
        return None
    sc, ref = cmp.scenarios[scenario], cmp.references[scenario]
    m = sc.model
    recs = _pick(cmp, scenario)
    fig, axes = _figure(1, 2, size=(4.8, 4.2))
    a, b = axes[0]
    for ax in (a, b):
        _draw_region(ax, ref)
    _label_arcs(a, recs, fontsize=5)
    a.set_title("border points by limit state", fontsize=9)
    draw_posture(b, m, sc.q0, color="0.75")
    for j, r in enumerate(recs[:: max(len(recs) // 4, 1)][:4]):
        draw_posture(
            b,
            m,
            r["q"],
            goal=r["goal"] if np.linalg.norm(r["goal"]) < 2 else None,
            color=f"C{j}",
            alpha=0.7,
        )
    for ax in (a, b):
        eff = sc.tasks[0].target if sc.com_level > 0 else None
        if eff is not None:
            ax.plot(*eff, "x", color="k", ms=8, mew=2, label="fixed end effector")
            ax.legend(fontsize=6)
    b.set_title("start posture (grey) and border postures", fontsize=9)
    fig.suptitle(f"Fig. 8, {sc.name}: {sc.description}", fontsize=10)
    return fig


def save_figures(cmp: Comparison, out_dir) -> list[Path]:
    """Draw every figure the comparison supports and write them as PNG into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {
        "fig5_two_link.png": fig5(cmp),
        "fig2_chain16.png": fig2(cmp),
        "fig6_arm3.png": fig6(cmp),
        "fig7_arm20.png": fig7(cmp),
        "fig8_arm20_fixed_end.png": fig8(cmp),
    }
    protocols = sorted({r["protocol"] for r in cmp.points})
    for name in cmp.references:
        for proto in protocols:
            if any(r["scenario"] == name and r["protocol"] == proto for r in cmp.points):
                figs[f"outline_{name}_{proto}.png"] = outline_figure(cmp, name, protocol=proto)
    written = []
    for fname, fig in figs.items():
        if fig is None:
            continue
        path = out / fname
        fig.savefig(path)
        written.append(path)
    return written
