"""Multi-start border tracing, ``trace(..., starts=K)`` (issue 10 item 4)."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
from tolerances import HELD_RTOL, POSITION_ATOL

from qpcom.cli import EXIT_OK, EXIT_USAGE, main
from qpcom.driver import solve
from qpcom.errors import InvalidInputError
from qpcom.harness import tables
from qpcom.harness.compare import compare
from qpcom.harness.records import Comparison, OutlineSummary, PointRecord
from qpcom.region.border import (
    HELD_STACK_STARTS,
    START_HOLD_RTOL,
    concave_goals,
    seeded_starts,
    trace,
)
from qpcom.region.metrics import measure_point
from qpcom.region.reference import reference_region
from qpcom.scenarios import scenario

# A concavity of arm20-fixed-end where the protocol's start ends at a stationary local
# minimum (the concave protocol's fourth goal at seed 0, K = 16).
CONCAVE_GOAL = (0.4646655318808698, -0.004738236686582853)


@pytest.fixture(scope="module")
def fixed_end():
    sc = scenario("arm20-fixed-end")
    return sc, reference_region(sc)


def test_starts_lift_a_local_minimum_to_the_global_optimum(fixed_end):
    sc, ref = fixed_end
    one = trace(sc, goal_points=[CONCAVE_GOAL], reference=ref, starts=1).points[0]
    m1 = measure_point(one, ref, sc)
    assert m1.label == "local"
    # The default for a held stack (HELD_STACK_STARTS: the box centre on the held
    # manifold as a second start) already leaves this local minimum.
    two = trace(sc, goal_points=[CONCAVE_GOAL], reference=ref).points[0]
    assert two.info["starts_tried"] == HELD_STACK_STARTS == 2
    assert measure_point(two, ref, sc).label == "ok"
    eight = trace(sc, goal_points=[CONCAVE_GOAL], reference=ref, starts=8).points[0]
    m8 = measure_point(eight, ref, sc)
    assert m8.label == "ok"
    assert eight.info["starts_tried"] == 8
    assert eight.info["start_won"] >= 1
    # the kept point still holds the effector and the limits
    assert eight.errors[0] <= HELD_RTOL * float(sc.model.reach)
    assert np.all(eight.q >= sc.model.lower) and np.all(eight.q <= sc.model.upper)


def test_seeded_starts_hold_the_higher_levels_inside_the_limits(fixed_end):
    sc, _ = fixed_end
    model = sc.model
    qs = seeded_starts(sc, 7, seed=3, **sc.solve_options)
    assert 0 < len(qs) <= 7
    for q in qs:
        assert np.all(q >= model.lower) and np.all(q <= model.upper)
        err = np.linalg.norm(sc.tasks[0].error(model, model.frames(q)))
        assert err <= START_HOLD_RTOL * float(model.reach)


def test_first_seeded_start_is_the_box_centre(fixed_end, arm3_reference):
    sc, _ = arm3_reference
    m = sc.model
    first = seeded_starts(sc, 3, seed=2)[0]
    centre = np.where(np.isfinite(m.lower) & np.isfinite(m.upper), 0.5 * (m.lower + m.upper), 0.0)
    np.testing.assert_array_equal(first, centre)  # a single task: used as drawn
    # with a held level: the centre projected, the same for every seed
    fe, _ = fixed_end
    a = seeded_starts(fe, 1, seed=0, **fe.solve_options)
    b = seeded_starts(fe, 1, seed=9, **fe.solve_options)
    assert len(a) == len(b) == 1
    np.testing.assert_array_equal(a[0], b[0])
    tip = np.linalg.norm(fe.tasks[0].error(fe.model, fe.model.frames(a[0])))
    assert tip <= START_HOLD_RTOL * float(fe.model.reach)


def test_reachable_goals_keep_the_protocols_start(fixed_end):
    """Goals the CoM reaches from the start: every start ends at the goal, within the
    solves' tolerance, so a seeded start never replaces the protocol's start."""
    sc, _ = fixed_end
    rng = np.random.default_rng(1)
    goals = sc.model.com(sc.q0) + 0.02 * rng.normal(size=(6, 2))
    single = trace(sc, goal_points=goals)
    out = trace(sc, goal_points=goals, starts=4)
    for p, s in zip(out.points, single.points):
        assert p.status == "converged" and p.errors[1] <= POSITION_ATOL
        assert p.info["start_won"] == 0 and p.info["starts_tried"] == 4
        np.testing.assert_array_equal(p.q, s.q)


def test_starts_are_deterministic(fixed_end):
    sc, ref = fixed_end
    a = trace(sc, goal_points=[CONCAVE_GOAL], reference=ref, starts=4, seed=5).points[0]
    b = trace(sc, goal_points=[CONCAVE_GOAL], reference=ref, starts=4, seed=5).points[0]
    np.testing.assert_array_equal(a.q, b.q)
    assert a.info == b.info


def test_starts_one_is_the_single_start_trace(arm3_reference):
    sc, ref = arm3_reference
    out = trace(sc, protocol="concave", goals=6, reference=ref, starts=1)
    for p in out.points:
        assert "start_won" not in p.info
        if p.start == "q0":
            res = solve(sc.model, [sc.tasks[0].retarget(p.goal)], sc.q0, finish="newton")
            np.testing.assert_array_equal(p.q, res.q)
    default = trace(sc, protocol="concave", goals=6, reference=ref)
    for p, d in zip(out.points, default.points):
        np.testing.assert_array_equal(p.q, d.q)


def test_starts_on_a_single_task_scenario(arm3_reference):
    sc, ref = arm3_reference
    goals = concave_goals(ref, 3)
    out = trace(sc, goal_points=goals, reference=ref, starts=3, seed=1)
    for p in out.points:
        assert p.info["starts_tried"] == 3
        assert 0 <= p.info["start_won"] < 3
        assert np.all(p.q >= sc.model.lower) and np.all(p.q <= sc.model.upper)
    assert out.settings["starts"] == 3


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, "8"])
def test_bad_starts_named(arm3_reference, bad):
    sc, ref = arm3_reference
    with pytest.raises(InvalidInputError, match="starts"):
        trace(sc, goals=3, reference=ref, starts=bad)


def test_starts_not_with_batched(arm3_reference):
    sc, ref = arm3_reference
    with pytest.raises(InvalidInputError, match="starts"):
        trace(sc, goals=3, reference=ref, starts=2, batched=True)


def test_compare_passes_starts_through_and_records_it():
    cmp = compare(scenarios=["arm3"], methods=["cic-active"], goals=4, finishes=["newton"])
    assert cmp.settings["starts"] is None  # the trace's default: 1 for a single task
    cmp = compare(
        scenarios=["arm3"], methods=["cic-active"], goals=4, finishes=["newton"], starts=3
    )
    assert cmp.settings["starts"] == 3
    with pytest.raises(InvalidInputError, match="starts"):
        compare(scenarios=["arm3"], methods=["cic-active"], goals=4, starts=0)


def test_records_carry_the_start_that_won(tmp_path):
    cmp = compare(
        scenarios=["arm3"], methods=["cic-active"], goals=4, finishes=["newton"], starts=3
    )
    assert cmp.points
    for r in cmp.points:
        assert r.starts_tried == 3
        assert 0 <= r.start_won < 3
    (o,) = cmp.outlines
    assert o.starts_tried == 3
    assert o.seeded_won == sum(r.start_won >= 1 for r in cmp.points)
    # JSON: saved and loaded back
    doc = json.loads(tables.json_text(tables.json_doc(cmp)))
    for saved, r in zip(doc["points"], cmp.points):
        assert (saved["start_won"], saved["starts_tried"]) == (r.start_won, r.starts_tried)
    loaded = Comparison.from_dict(doc)
    assert [r.start_won for r in loaded.points] == [r.start_won for r in cmp.points]
    assert loaded.outlines[0].seeded_won == o.seeded_won
    # CSV columns and the report's multi-start line
    tables.write_tables(cmp, tmp_path)
    rows = list(csv.DictReader(io.StringIO((tmp_path / "points.csv").read_text())))
    assert [int(row["start_won"]) for row in rows] == [r.start_won for r in cmp.points]
    assert {int(row["starts_tried"]) for row in rows} == {3}
    report = (tmp_path / "report.md").read_text()
    assert f"3 starts, a seeded start kept on {o.seeded_won} of {o.points}" in report


def test_single_start_records_and_old_files_load():
    cmp = compare(scenarios=["arm3"], methods=["cic-active"], goals=3, finishes=["newton"])
    assert all((r.start_won, r.starts_tried) == (0, 1) for r in cmp.points)
    assert "Multi-start" not in tables.tables_markdown(cmp)
    # a record saved before the fields existed loads with the single-start values
    old = cmp.points[0].as_dict()
    del old["start_won"], old["starts_tried"]
    assert (PointRecord.from_dict(old).start_won, PointRecord.from_dict(old).starts_tried) == (
        0,
        1,
    )
    old = cmp.outlines[0].as_dict()
    del old["starts_tried"], old["seeded_won"]
    assert OutlineSummary.from_dict(old).seeded_won == 0


def test_cli_starts_flag(capsys):
    with pytest.raises(SystemExit) as e:
        main(["compare", "--scenario", "arm3", "--starts", "0"])
    assert e.value.code == EXIT_USAGE
    assert "--starts" in capsys.readouterr().err
    code = main(
        ["compare", "--scenario", "arm3", "--method", "cic-active", "--finish", "newton"]
        + ["--goals", "4", "--starts", "2", "--format", "json", "--quiet"]
    )
    assert code == EXIT_OK
    assert '"starts": 2' in capsys.readouterr().out
