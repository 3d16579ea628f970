"""The comparison harness: an end-to-end run that writes every table and figure, the
records recomputed from the returned postures, the JSON schema, and the helpers."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest
from conftest import ISSUE_POINT_FIELDS
from tolerances import (
    EXACT_ATOL,
    FIG5_NAIVE_GAP,
    LIMIT_SLACK,
    POSITION_ATOL,
    REFERENCE_TEST_OPTIONS,
    REFERENCE_TEST_RESOLUTION,
)

import qpcom
from qpcom.harness import compare as cmpmod
from qpcom.harness import references, tables
from qpcom.harness.records import Comparison, PointRecord
from qpcom.harness.tables import csv_text, format_value, json_text, markdown_table
from qpcom.optimality import stationarity
from qpcom.region import metrics
from qpcom.region.border import BorderPoint, limit_state_label
from qpcom.viz.figures import save_figures

POINT_KEYS = ISSUE_POINT_FIELDS
OUTLINE_KEYS = {
    "scenario",
    "method",
    "backend",
    "finish",
    "protocol",
    "points",
    "success_rate",
    "global_error_median",
    "global_error_worst",
    "hausdorff",
    "step_seconds_median",
    "outline_seconds",
    "passes_hist",
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One small comparison: all three kinds of scenario, two methods, K = 4."""
    cache = tmp_path_factory.mktemp("refcache")
    out = tmp_path_factory.mktemp("out")
    cmp = cmpmod.compare(
        ["two-link", "arm3", "chain16"],
        methods=["naive", "cic-active"],
        goals=4,
        cache_dir=cache,
        resolution=REFERENCE_TEST_RESOLUTION,
        reference_options=REFERENCE_TEST_OPTIONS,
    )
    written = tables.write_tables(cmp, out) + save_figures(cmp, out)
    return cmp, out, written


def test_end_to_end_writes_every_table_and_figure(run):
    cmp, out, written = run
    names = {p.name for p in written}
    tables = {
        "report.md",
        "outlines.csv",
        "points.csv",
        "effector.csv",
        "paths.csv",
        "compare.json",
    }
    figures = {"fig5_two_link.png", "fig2_chain16.png", "fig6_arm3.png", "outline_arm3_radial.png"}
    assert tables | figures <= names
    for name in figures:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 10_000  # a drawn figure, not an empty canvas
    report = (out / "report.md").read_text()
    for needle in (
        "Border outlines",
        "Fig. 5",
        "Fig. 2",
        "CIC inner passes",
        "Environment",
        f"numpy {np.__version__}",
        "cores",
    ):
        assert needle in report
    # 2 methods x 2 finishes x 1 protocol x K=4 goals on the one border scenario
    assert len(cmp.points) == 16
    assert len(cmp.outlines) == 4
    assert len(cmp.effector) == 4
    assert len(cmp.paths) == 4 * len(qpcom.scenario("chain16").goals)


def test_points_are_recomputed_from_the_returned_posture(run):
    cmp, _, _ = run
    sc = cmp.scenarios["arm3"]
    for r in cmp.points:
        tasks = sc.with_com_goal(r.goal)
        np.testing.assert_allclose(r.point, sc.model.com(r.q), atol=EXACT_ATOL, rtol=0)
        np.testing.assert_allclose(
            r.distance, np.linalg.norm(r.point - r.goal), atol=EXACT_ATOL, rtol=0
        )
        np.testing.assert_allclose(
            r.global_error, r.distance - r.reference_distance, atol=EXACT_ATOL, rtol=0
        )
        np.testing.assert_allclose(
            r.stationarity,
            stationarity(sc.model, tasks, r.q),
            atol=EXACT_ATOL,
            rtol=0,
        )
        assert r.limit_violation <= LIMIT_SLACK
        assert r.limits == limit_state_label(sc.model.limit_state(r.q), free="")


def test_outline_summaries_match_their_points(run):
    cmp, _, _ = run
    for o in cmp.outlines:
        pts = [
            r
            for r in cmp.points
            if (r.scenario, r.method, r.backend, r.finish, r.protocol)
            == (o.scenario, o.method, o.backend, o.finish, o.protocol)
        ]
        assert o.points == len(pts)
        acc = [r for r in pts if not r.on_axis]
        np.testing.assert_allclose(
            o.success_rate, np.mean([r.label == "ok" for r in acc]), atol=0, rtol=0
        )
        np.testing.assert_allclose(
            o.global_error_worst, max(r.global_error for r in acc), atol=0, rtol=0
        )
        np.testing.assert_allclose(
            o.outline_seconds, sum(r.seconds for r in pts), atol=0, rtol=1e-12
        )
        assert sum(o.passes_hist.values()) == sum(r.passes.size for r in pts)


def test_finished_cic_active_reaches_the_reference_on_arm3(run):
    cmp, _, _ = run
    fin = [r for r in cmp.points if r.method == "cic-active" and r.finish == "newton"]
    for r in fin:
        if not r.on_axis:
            assert r.label == "ok", r


def test_two_link_reference_is_the_analytic_best_point():
    """With θ1 at 90° the best tip is (0,1) + (t-(0,1))/|t-(0,1)|: d* = |t-(0,1)| - 1."""
    sc = qpcom.scenario("two-link")
    t = sc.tasks[0].target
    dstar, q = cmpmod._task_reference(sc.model, sc.tasks[0], sc.q0, seed=0)
    np.testing.assert_allclose(dstar, np.linalg.norm(t - [0.0, 1.0]) - 1.0, atol=POSITION_ATOL)
    # the posture returned reaches that distance
    np.testing.assert_allclose(
        np.linalg.norm(sc.model.effector(q) - t), dstar, atol=EXACT_ATOL, rtol=0
    )


def test_fig5_naive_ends_visibly_worse(run):
    cmp, _, _ = run
    by = {(r.method, r.finish): r for r in cmp.effector}
    assert by[("naive", "raw")].global_error > FIG5_NAIVE_GAP
    assert by[("cic-active", "newton")].global_error <= POSITION_ATOL


def test_json_document_schema_and_strictness(run):
    _, out, _ = run

    def no_constants(name):
        raise AssertionError(f"non-strict JSON constant {name}")

    doc = json.loads((out / "compare.json").read_text(), parse_constant=no_constants)
    assert {
        "environment",
        "settings",
        "claims",
        "outlines",
        "points",
        "effector",
        "paths",
        "references",
    } <= set(doc)
    env = doc["environment"]
    assert env["qpcom"] == qpcom.__version__
    assert env["packages"]["numpy"] == np.__version__
    assert env["packages"]["qpsolvers"] is not None
    assert {"cpu", "cores", "platform"} <= set(env["machine"])
    assert env["date"] and env["tolerances"]
    for p in doc["points"]:
        assert POINT_KEYS <= set(p)
        assert len(p["goal"]) == 2 and len(p["point"]) == 2 and len(p["q"]) == 3
    for o in doc["outlines"]:
        assert OUTLINE_KEYS <= set(o)
    assert {"cic_passes", "fig2_paths", "arm20_speed"} <= set(doc["claims"])


def test_csv_round_trips_full_precision(run):
    cmp, out, _ = run
    rows = list(csv.DictReader(io.StringIO((out / "points.csv").read_text())))
    assert list(rows[0]) == tables.POINT_COLUMNS
    assert len(rows) == len(cmp.points)
    for row, rec in zip(rows, cmp.points):
        assert float(row["seconds"]) == rec.seconds
        assert float(row["global_error"]) == rec.global_error
        np.testing.assert_array_equal([float(x) for x in row["q"].split()], rec.q)


def test_cic_pass_claim_counts_every_raw_step(run):
    cmp, _, _ = run
    rows = {r["method"]: r for r in cmp.claims["cic_passes"]["measured"]}
    steps = sum(r.passes.size for r in cmp.points if r.method == "cic-active" and r.finish == "raw")
    assert rows["cic-active"]["steps"] == steps
    assert sum(rows["cic-active"]["passes_hist"].values()) == steps


def test_path_ratio_is_length_over_straight_distance(run):
    cmp, _, _ = run
    for r in cmp.paths:
        if r.finish != "raw":
            continue
        p = r.path
        length = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        np.testing.assert_allclose(r.path_ratio, length / np.linalg.norm(p[-1] - p[0]), rtol=1e-12)
        assert r.path_ratio >= 1.0


def test_measure_point_and_the_harness_agree_on_every_point(run):
    """One labelling scheme: re-measuring each saved point gives the record's label and
    every measure, exactly."""
    cmp, _, _ = run
    sc, ref = cmp.scenarios["arm3"], cmp.references["arm3"]
    tol = metrics.success_tolerance(sc.model, ref)
    assert cmp.points
    for r in cmp.points:
        bp = BorderPoint(
            goal=r.goal, q=r.q, point=r.point, status=r.status, steps=r.steps,
            seconds=r.seconds, passes=r.passes, limits=sc.model.limit_state(r.q),
            stationarity=r.stationarity, newton_steps=r.newton_steps, method=r.method,
            backend=r.backend,
        )  # fmt: skip
        m = metrics.measure_point(bp, ref, sc, tol=tol)
        assert m.label == r.label == bp.label
        assert m.label in metrics.LABELS
        assert (m.global_error, m.stationarity, m.d_star) == (
            r.global_error,
            r.stationarity,
            r.reference_distance,
        )
        np.testing.assert_array_equal(m.nearest, r.reference_point)
        assert (m.ambiguous, m.goal_inside) == (r.on_axis, r.goal_inside)
        assert m.limit_violation == r.limit_violation
        assert list(m.level_errors) == r.level_errors
        np.testing.assert_allclose(m.local_error, r.local_error, atol=0, rtol=0)
        # the scheme's precedence: the global error first, then stationarity
        want = metrics.point_label(r.global_error, r.stationarity, r.reference_distance == 0.0, tol)
        assert r.label == want


def test_records_round_trip_through_the_json(run):
    cmp, out, _ = run
    loaded = Comparison.from_dict(json.loads((out / "compare.json").read_text()))
    assert len(loaded.points) == len(cmp.points)
    for a, b in zip(loaded.points, cmp.points):
        assert isinstance(a, PointRecord)
        assert repr(a.as_dict()) == repr(b.as_dict())  # exactly, NaN included
    for a, b in zip(loaded.paths, cmp.paths):
        np.testing.assert_array_equal(a.path, b.path)
    # the tables read the loaded records exactly as the fresh ones
    loaded.environment, loaded.seconds = cmp.environment, cmp.seconds
    assert tables.tables_markdown(loaded) == tables.tables_markdown(cmp)
    assert csv_text([o.as_dict() for o in loaded.outlines], tables.OUTLINE_COLUMNS) == csv_text(
        [o.as_dict() for o in cmp.outlines], tables.OUTLINE_COLUMNS
    )


def test_hausdorff_of_a_shifted_square():
    sq = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(metrics.hausdorff(sq + [0.3, 0.0], sq), 0.3, atol=EXACT_ATOL)
    np.testing.assert_allclose(
        metrics.directed_hausdorff(sq + [0.3, 0.0], sq), 0.3, atol=EXACT_ATOL
    )
    np.testing.assert_allclose(metrics.hausdorff(sq[:1], sq), math.sqrt(2.0), atol=EXACT_ATOL)
    np.testing.assert_allclose(metrics.directed_hausdorff(sq[:1], sq), 0.0, atol=EXACT_ATOL)


def test_report_helpers():
    assert format_value(None) == ""
    assert format_value(0.0) == "0"
    assert format_value(1.23456) == "1.23"
    assert format_value(1.5e-9) == "1.50e-09"
    assert format_value(float("nan")) == "nan"
    assert format_value(True) == "yes"
    table = markdown_table([{"a": 1, "b": "x"}, {"a": 2.5}], ["a", "b"])
    assert table.splitlines() == ["| a | b |", "|---:|---|", "| 1 | x |", "| 2.5 |  |"]
    assert csv_text([{"v": [0.1, 2.0]}], ["v"]) == "v\n0.1 2.0\n"
    assert json.loads(json_text({"x": float("nan"), "y": np.arange(2)})) == {"x": None, "y": [0, 1]}


def test_progress_bar_plain_text():
    buf = io.StringIO()
    bar = cmpmod.Progress(4, buf, width=8)
    for i in range(4):
        bar.advance(f"job{i}")
    lines = buf.getvalue().splitlines()
    assert len(lines) == 4
    assert lines[-1].startswith("[########] 4/4") and lines[-1].endswith("job3")


def test_bad_arguments_raise_typed_errors():
    with pytest.raises(qpcom.UnknownNameError, match="scenario 'nope'"):
        cmpmod.compare(["nope"])
    with pytest.raises(qpcom.UnknownNameError, match="protocol 'spiral'"):
        cmpmod.compare(["two-link"], protocols=["spiral"])
    with pytest.raises(qpcom.InvalidInputError, match="goals"):
        cmpmod.compare(["two-link"], goals=2)
    with pytest.raises(qpcom.InvalidInputError, match="backend"):
        cmpmod.compare(["two-link"], methods=["cic"], backends=["osqp"])


def test_a_failed_reference_is_reported_not_hidden(monkeypatch):
    def fail(*args, **kwargs):
        raise qpcom.SolverError("reference: no polished start satisfied the constraints")

    monkeypatch.setattr(references, "load_cached", lambda *a, **k: None)
    monkeypatch.setattr(references, "reference_region", fail)
    cmp = cmpmod.compare(["arm3"], methods=["cic-active"], goals=3, finishes=["newton"])
    assert cmp.notes and "arm3" in cmp.notes[0]
    assert {r.label for r in cmp.points} == {"no-reference"}
    assert all(math.isnan(r.global_error) for r in cmp.points)
    assert "Not measured" in tables.tables_markdown(cmp)


def test_speed_claim_has_no_constant_column():
    """The paper's 10 images/s is quoted in the claim's text, not printed as a measurement."""
    from types import SimpleNamespace

    from qpcom.harness.claims import claims

    outline = SimpleNamespace(
        scenario="arm20",
        method="cic-active",
        backend=None,
        finish="raw",
        protocol="radial",
        points=4,
        outline_seconds=0.1,
        points_per_second=40.0,
        step_seconds_median=1e-4,
    )
    speed = claims(Comparison(outlines=[outline]))["arm20_speed"]  # type: ignore[list-item]
    cmp = Comparison(claims={"arm20_speed": speed}, environment=tables.environment())
    row = speed["measured"][0]
    assert set(row) == {
        "method",
        "backend",
        "finish",
        "protocol",
        "points",
        "outline_seconds",
        "points_per_second",
        "steps_per_second",
    }
    text = tables.tables_markdown(cmp)
    assert "images_per_second" not in text
    assert "10 images/s" in text  # the quotation stays
