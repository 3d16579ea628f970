"""The figures: compressed limit-state names, arcs, wedge widths, label placement without
overlaps, redrawing from a saved compare.json, and Fig. 8 with and without a region."""

from __future__ import annotations

import io
import json
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.patches import Rectangle
from tolerances import EXACT_ATOL, REFERENCE_TEST_OPTIONS, REFERENCE_TEST_RESOLUTION

import qpcom
from qpcom.errors import InvalidInputError
from qpcom.harness import compare as cmpmod
from qpcom.harness import tables
from qpcom.harness.records import Comparison, load_comparison
from qpcom.region import metrics
from qpcom.region.border import limit_state_label
from qpcom.viz import figures
from qpcom.viz.drawing import WEDGE_RATIO, draw_posture, new_figure, wedge_vertices


def test_compact_limit_state_label_names_runs_as_ranges():
    assert limit_state_label([1] * 18 + [0, 0], compact=True) == "Max1\u201318"
    assert limit_state_label([-1] * 9 + [0, 0, 1], compact=True) == "Min1\u20139 Max12"
    assert limit_state_label([1, 1, 0, -1], compact=True) == "Max1 Max2 Min4"
    assert limit_state_label([1, 1, 1, -1, -1, -1], compact=True) == "Max1\u20133 Min4\u20136"
    assert limit_state_label([0, 0, 0], compact=True) == "free"
    # the default keeps the paper's spelled-out names
    assert limit_state_label([1, 1, 1]) == "Max1 Max2 Max3"


def test_arc_labels_compact_the_saved_record_strings():
    # the figures read the records' limit strings back (qpcom.region.border)
    assert limit_state_label("Max1 Max2 Max3 Max4 Min7", compact=True) == "Max1\u20134 Min7"
    assert limit_state_label("", compact=True) == "free"
    with pytest.raises(InvalidInputError, match="Max3"):
        limit_state_label("Max3 sideways", compact=True)


def test_arcs_group_consecutive_states_and_wrap_a_closed_outline():
    labs = ["a", "a", "b", "b", "c", "a"]
    assert figures.arcs(labs) == [("a", [5, 0, 1]), ("b", [2, 3]), ("c", [4])]
    assert figures.arcs(labs, closed=False) == [
        ("a", [0, 1]),
        ("b", [2, 3]),
        ("c", [4]),
        ("a", [5]),
    ]
    assert figures.arcs(["x", "x"]) == [("x", [0, 1])]


def test_wedge_width_is_proportional_to_mass_over_length_at_the_effector_side():
    model = qpcom.PlanarChain([1.0, 0.5, 0.25], [1.0, 2.0, 0.5], [-1, -1, -1], [1, 1, 1])
    q = np.array([0.3, -0.2, 0.5])
    v = wedge_vertices(model, q)
    fr = model.frames(q)
    tips = model.tips(q)
    np.testing.assert_allclose(v[:, 0], fr.origins, atol=EXACT_ATOL)  # apex at the joint
    np.testing.assert_allclose(0.5 * (v[:, 1] + v[:, 2]), tips, atol=EXACT_ATOL)
    w = np.linalg.norm(v[:, 1] - v[:, 2], axis=1)
    rho = np.array([1.0, 4.0, 2.0])  # m / L
    np.testing.assert_allclose(w / rho, w[0] / rho[0], rtol=1e-12)
    # the default scale makes the widest wedge relative to its length exactly WEDGE_RATIO
    np.testing.assert_allclose(np.max(w / model.lengths), WEDGE_RATIO, rtol=1e-12)
    wide = np.linalg.norm(np.diff(wedge_vertices(model, q, width=0.8)[:, 1:], axis=1), axis=-1)
    np.testing.assert_allclose(wide.max(), 0.8, rtol=1e-12)


def test_arm20_wedges_stay_thinner_than_their_segments():
    sc = qpcom.scenario("arm20")
    v = wedge_vertices(sc.model, sc.q0)
    w = np.linalg.norm(v[:, 1] - v[:, 2], axis=1)
    np.testing.assert_allclose(w, WEDGE_RATIO * sc.model.lengths, rtol=1e-12)
    fig, ax = new_figure()
    arts = draw_posture(ax, sc.model, sc.q0)
    np.testing.assert_allclose(arts[3].get_xy()[:3], v[3], atol=EXACT_ATOL)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A small comparison with every kind of scenario, saved as the CLI saves it."""
    cache = tmp_path_factory.mktemp("figref")
    out = tmp_path_factory.mktemp("figout")
    cmp = cmpmod.compare(
        ["two-link", "arm3", "chain16"],
        methods=["cic-active"],
        goals=8,
        cache_dir=cache,
        resolution=REFERENCE_TEST_RESOLUTION,
        reference_options=REFERENCE_TEST_OPTIONS,
    )
    tables.write_tables(cmp, out)
    return cmp, cache, out


def _arc_texts(ax):
    return [t for t in ax.texts if t.get_text()]


def test_fig6_labels_each_arc_once_inside_the_axes_without_overlaps(run):
    cmp = run[0]
    fig = figures.fig6(cmp)
    ax0 = fig.axes[0]
    recs = figures._pick(cmp, "arm3")
    want = sorted(
        lab for lab, _ in figures.arcs([limit_state_label(r.limits, compact=True) for r in recs])
    )
    texts = _arc_texts(ax0)
    assert sorted(t.get_text() for t in texts) == want
    renderer = fig.canvas.get_renderer()
    boxes = [t.get_window_extent(renderer) for t in texts]
    frame = ax0.get_window_extent(renderer)
    for i, b in enumerate(boxes):
        assert frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1
        for o in boxes[i + 1 :]:
            assert not b.overlaps(o)
    # the figure is saved with the layout the labels were placed in
    before = [b.bounds for b in boxes]
    fig.savefig(run[2] / "fig6_check.png")
    np.testing.assert_allclose(
        [t.get_window_extent(renderer).bounds for t in texts], before, atol=1e-6
    )


def test_label_styles_follow_the_one_labelling_scheme():
    assert set(figures.LABEL_STYLES) == set(metrics.LABELS)
    assert len(figures.LABEL_STYLES) == len(metrics.LABELS)


def test_redraw_from_the_saved_json(run, tmp_path):
    cmp, cache, out = run
    loaded = load_comparison(out, cache_dir=cache)
    assert not loaded.notes
    assert loaded.references["arm3"] is not None
    assert loaded.references["arm3"].key == cmp.references["arm3"].key
    assert len(loaded.points) == len(cmp.points)
    for a, b in zip(loaded.paths, cmp.paths):
        np.testing.assert_allclose(a.path, b.path, atol=EXACT_ATOL)
    # the best reachable point of Fig. 5 is saved with the effector records
    for a, b in zip(loaded.effector, cmp.effector):
        np.testing.assert_array_equal(a.reference_q, b.reference_q)
    written = {p.name for p in figures.save_figures(loaded, tmp_path / "png")}
    assert {
        "fig5_two_link.png",
        "fig2_chain16.png",
        "fig6_arm3.png",
        "outline_arm3_radial.png",
    } <= written
    for name in written:
        assert (tmp_path / "png" / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the figures drawn from the loaded run say what the fresh ones say
    for fig in ("fig5", "fig6", "fig2"):
        a, b = getattr(figures, fig)(loaded), getattr(figures, fig)(cmp)
        assert [ax.get_title() for ax in a.axes] == [ax.get_title() for ax in b.axes], fig


def test_a_saved_file_missing_a_field_is_refused(run, tmp_path):
    _, cache, out = run
    doc = json.loads((out / "compare.json").read_text())
    for r in doc["paths"]:
        del r["path"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    with pytest.raises(InvalidInputError, match="path"):
        load_comparison(old, cache_dir=cache)


def test_a_missing_cached_reference_is_a_note(run, tmp_path):
    _, _, out = run
    loaded = load_comparison(out, cache_dir=tmp_path / "empty")
    assert loaded.references["arm3"] is None
    assert any("arm3" in n for n in loaded.notes)
    assert figures.fig6(loaded) is None
    assert "not measured" in figures.outline_figure(loaded, "arm3").get_suptitle()


def _fake_fixed_end(goals: int = 6):
    """Border records of arm20-fixed-end from a real trace; a disc as stand-in region."""
    sc = qpcom.scenario("arm20-fixed-end")
    recs, _ = cmpmod._border_records(
        sc,
        None,
        method="cic-active",
        backend=None,
        finish="newton",
        protocol="radial",
        goals=goals,
        seed=0,
        solve_options={},
        tol=1e-6,
        local=False,
    )
    assert {r.label for r in recs} == {"no-reference"}
    P = np.array([r.point for r in recs])
    c, rad = P.mean(axis=0), np.linalg.norm(P - P.mean(axis=0), axis=1).max()
    nx = 40
    pix = 2.4 * rad / nx
    x0, y0 = c - 1.2 * rad
    xs = x0 + (np.arange(nx) + 0.5) * pix
    X, Y = np.meshgrid(xs, y0 + (np.arange(nx) + 0.5) * pix)
    t = np.linspace(0, 2 * np.pi, 60)
    disc = SimpleNamespace(
        raster=(X - c[0]) ** 2 + (Y - c[1]) ** 2 <= rad**2,
        extent=(x0, x0 + nx * pix, y0, y0 + nx * pix),
        pixel=pix,
        centroid=c,
        outline=lambda: [np.column_stack((c[0] + rad * np.cos(t), c[1] + rad * np.sin(t)))],
        outline_points=lambda: np.column_stack((c[0] + rad * np.cos(t), c[1] + rad * np.sin(t))),
    )
    return sc, recs, disc


def test_fig8_draws_with_a_region_and_says_so_without_one():
    sc, recs, disc = _fake_fixed_end()
    for ref in (disc, None):
        cmp = Comparison(points=recs, scenarios={sc.name: sc}, references={sc.name: ref})
        fig = figures.fig8(cmp)
        left, right = fig.axes[:2]
        assert len(left.patches) >= 2 * sc.model.n  # the start and at least one border posture
        assert ("not available" in right.get_title()) == (ref is None)
        want = sorted(
            lab
            for lab, _ in figures.arcs([limit_state_label(r.limits, compact=True) for r in recs])
        )
        assert sorted(t.get_text() for t in _arc_texts(right)) == want
        out = figures.outline_figure(cmp, sc.name)
        assert len(out.axes) == 1  # one method, one finish


# --------------------------------------------------------------------------- geometry (issue 12 item 14)
@pytest.fixture(scope="module")
def run4(run):
    """Four methods on arm3 and chain16 (the reference cache of ``run``)."""
    return cmpmod.compare(
        ["arm3", "chain16"],
        methods=["naive", "cic", "cic-clamp", "cic-active"],
        goals=4,
        cache_dir=run[1],
        resolution=REFERENCE_TEST_RESOLUTION,
        reference_options=REFERENCE_TEST_OPTIONS,
    )


def _drawn(fig):
    """Draw ``fig`` as it is saved; return its renderer."""
    fig.savefig(io.BytesIO(), format="png")
    return fig.canvas.get_renderer()


def _visible(t) -> bool:
    return bool(
        t.get_visible() and t.get_text().strip() and (t.axes is None or t.axes.get_visible())
    )


def _texts(fig) -> list:
    """Titles, panel texts, axis labels and legend entries (tick labels aside)."""
    out = list(fig.texts)
    for ax in fig.axes:
        out += [ax.title, ax.xaxis.label, ax.yaxis.label, *ax.texts]
        if ax.get_legend() is not None:
            out += ax.get_legend().get_texts()
    for leg in fig.legends:
        out += leg.get_texts()
    return [t for t in out if _visible(t)]


def _check_geometry(fig, what: str) -> None:
    """Every text inside the figure; figure legends and titles clear of the panels."""
    renderer = _drawn(fig)
    frame = fig.bbox
    for t in _texts(fig):
        b = t.get_window_extent(renderer)
        inside = (
            b.x0 >= frame.x0 - 1
            and b.x1 <= frame.x1 + 1
            and b.y0 >= frame.y0 - 1
            and b.y1 <= frame.y1 + 1
        )
        assert inside, (what, t.get_text(), b.bounds, frame.bounds)
    panels = [ax.get_window_extent(renderer) for ax in fig.axes if ax.get_visible() and ax.axison]
    titles = [ax.title.get_window_extent(renderer) for ax in fig.axes if _visible(ax.title)]
    for leg in fig.legends:
        lb = leg.get_window_extent(renderer)
        assert not any(lb.overlaps(p) for p in panels), (what, "legend over a panel")
    for t in fig.texts:  # the suptitle
        if _visible(t):
            tb = t.get_window_extent(renderer)
            assert not any(tb.overlaps(p) for p in panels + titles), (what, t.get_text())
    for i, a in enumerate(titles):
        assert not any(a.overlaps(b) for b in titles[i + 1 :]), (what, "titles overlap")


def test_outline_figures_with_few_methods_are_not_clipped(run, run4):
    one = figures.outline_figure(run[0], "arm3")
    _check_geometry(one, "outline, one method")
    assert one.bbox.width >= 7.0 * one.dpi - 1  # a minimum width
    _check_geometry(figures.outline_figure(run4, "arm3"), "outline, four methods")


def test_every_figure_keeps_its_texts_inside(run, run4):
    for name in ("fig5", "fig6", "fig2"):
        fig = getattr(figures, name)(run[0])
        _check_geometry(fig, name)
    _check_geometry(figures.fig2(run4), "fig2, four methods")


def test_fig2_small_panels_read_row_by_row(run4):
    fig = figures.fig2(run4)
    renderer = _drawn(fig)
    small = fig.axes[1:]
    names = [ax.get_title().split(":")[0] for ax in small]
    assert names == ["naive", "cic", "cic-clamp", "cic-active"]
    boxes = [ax.get_window_extent(renderer) for ax in small]
    assert boxes[0].y0 == pytest.approx(boxes[1].y0) and boxes[0].x0 < boxes[1].x0
    assert boxes[2].y1 < boxes[0].y0 and boxes[2].x0 == pytest.approx(boxes[0].x0)


def test_fig8_numbers_beside_the_com_squares_and_titles_inside():
    sc, recs, disc = _fake_fixed_end(16)
    for ref in (disc, None):
        cmp = Comparison(points=recs, scenarios={sc.name: sc}, references={sc.name: ref})
        fig = figures.fig8(cmp)
        _check_geometry(fig, "fig8")
        renderer = _drawn(fig)
        left = fig.axes[0]
        numbers = [t for t in left.texts if t.get_text() in {"1", "2", "3"}]
        assert len(numbers) >= 2
        squares = [
            p.get_window_extent(renderer)
            for p in left.patches
            if isinstance(p, Rectangle) and tuple(p.get_facecolor()[:3]) == (0.0, 0.0, 0.0)
        ]
        assert len(squares) == len(numbers) + 1  # the start posture's CoM and the numbered
        for t in numbers:
            b = t.get_window_extent(renderer)
            assert not any(b.overlaps(s) for s in squares), t.get_text()
