"""Ground border of standing figures: trace_ground, SPEC 8's LP stationarity, the reference."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from qpcom.cli import main  # noqa: E402
from qpcom.driver import solve  # noqa: E402
from qpcom.errors import InvalidInputError  # noqa: E402
from qpcom.harness.compare import compare  # noqa: E402
from qpcom.harness.spatial import compare_spatial, spatial_json, spatial_markdown  # noqa: E402
from qpcom.region.border import START_TIE_RTOL  # noqa: E402
from qpcom.region.metrics import measure_points  # noqa: E402
from qpcom.region.spatial import (  # noqa: E402
    HELD_ATOL,
    HeldKinematics,
    ground_goals,
    ground_reference,
    lp_stationarity,
    measure_ground,
    outline_hausdorff,
    polygon_area,
    trace_ground,
)
from qpcom.scenarios import scenario  # noqa: E402
from tests.tolerances import SPATIAL_LP_CONVERGED_ATOL, SPATIAL_REFERENCE_ATOL  # noqa: E402


@pytest.fixture(scope="module")
def talos():
    return scenario("talos-standing")


@pytest.fixture(scope="module")
def traced(talos):
    """Two far goals, radial (the first: qpcom and the reference settle on one point)."""
    return trace_ground(talos, ground_goals(talos, 4)[[0, 2]])


def test_ground_goals_circle_around_start_com(talos):
    G = ground_goals(talos, 8, radius=1.0)
    c0 = talos.model.com(talos.q0)[:2]
    assert G.shape == (8, 2)
    np.testing.assert_allclose(np.linalg.norm(G - c0, axis=1), 1.0, rtol=0, atol=1e-12)


def test_trace_ground_points_hold_the_soles_and_limits(talos, traced):
    model = talos.model
    for p in traced:
        assert p.status == "converged"
        assert p.held_drift <= HELD_ATOL
        x = model.check_posture(p.configuration)
        assert np.all(x >= model.lower) and np.all(x <= model.upper)
        np.testing.assert_allclose(p.com, model.com(p.configuration)[:2], rtol=0, atol=1e-15)
        assert p.distance_to_goal > 0.3  # 1 m goals are outside the region
        assert p.limits and all(v in ("Min", "Max") for v in p.limits.values())
        assert set(p.limits) <= set(model.names)
        assert p.steps == len(p.step_seconds) and p.seconds > 0


def test_continuation_starts_from_the_previous_posture(talos):
    G = ground_goals(talos, 2, radius=0.05)
    pts = trace_ground(talos, G, protocol="continuation")
    assert [p.start for p in pts] == ["q0", "warm"]
    for p in pts:
        assert p.status == "converged" and p.distance_to_goal < 1e-9


def test_lp_stationarity_zero_at_converged_positive_when_perturbed(talos, traced):
    kin = HeldKinematics(talos)
    for p in traced:
        assert lp_stationarity(kin, p.configuration, p.goal) <= SPATIAL_LP_CONVERGED_ATOL
    # the start posture with a far goal: the CoM can move toward it with the soles held
    p = traced[0]
    assert lp_stationarity(kin, talos.q0, p.goal) > 1e-2
    # a border posture with its bounded joints moved 0.05 rad toward their middle is not
    x = talos.model.check_posture(p.configuration)
    free = np.isfinite(talos.model.lower)
    x[free] = np.clip(
        x[free]
        - 0.05 * np.sign(x[free] - 0.5 * (talos.model.lower[free] + talos.model.upper[free])),
        talos.model.lower[free],
        talos.model.upper[free],
    )
    q = talos.model.configuration(x)
    assert lp_stationarity(kin, q, p.goal) > 1e-4


def test_reference_agrees_with_qpcom(talos, traced):
    p = traced[0]  # a goal where qpcom and the reference settle on one point
    ref = ground_reference(talos, [p.goal], starts=1)
    assert ref.held_error[0] <= HELD_ATOL
    assert np.linalg.norm(ref.points[0] - p.com) <= SPATIAL_REFERENCE_ATOL
    (m,) = measure_ground([p], talos, ref)
    assert m.label == "ok" and m.success
    assert abs(m.global_error) <= SPATIAL_REFERENCE_ATOL
    # qpcom started at the reference's border posture stays on its point
    q = traced[1]
    ref2 = ground_reference(talos, [q.goal], starts=1)
    res = solve(
        talos.model, talos.with_com_goal(q.goal), ref2.configurations[0], **talos.solve_options
    )
    com = talos.model.com(res.q)[:2]
    assert np.linalg.norm(com - ref2.points[0]) <= SPATIAL_REFERENCE_ATOL
    # a reachable goal: both reach it
    g = ground_goals(talos, 1, radius=0.05)
    ref3 = ground_reference(talos, g, starts=1)
    assert ref3.distance[0] <= SPATIAL_REFERENCE_ATOL


def test_outline_helpers():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert polygon_area(sq) == pytest.approx(1.0)
    assert outline_hausdorff(sq, sq + [0.1, 0]) == pytest.approx(0.1)


def test_planar_scenarios_refused():
    arm = scenario("arm20")
    with pytest.raises(InvalidInputError, match="spatial"):
        trace_ground(arm, K=2)
    with pytest.raises(InvalidInputError, match="spatial"):
        compare_spatial(["arm20"])


def test_planar_metrics_refuse_a_robot_model(talos, traced):
    with pytest.raises(InvalidInputError, match="planar"):
        measure_points([], None, talos)
    with pytest.raises(InvalidInputError, match="compare_spatial"):
        compare([talos], methods=["cic-active"], goals=3)


def test_compare_spatial_row_and_json(talos):
    cmp = compare_spatial([talos], [("cic-active", None)], goals=0, inside=2, reference_starts=1)
    (row,) = cmp.rows
    assert row.goal_set == "inside" and row.points == 2 and row.converged == 2
    assert row.success_rate == 1.0 and row.stationary_rate == 1.0
    assert row.max_held_drift <= HELD_ATOL and row.max_limit_violation == 0.0
    doc = json.loads(spatial_json(cmp))
    assert doc["rows"][0]["method"] == "cic-active" and len(doc["points"]) == 2
    assert "talos-standing" in spatial_markdown(cmp)


@pytest.mark.parametrize(
    "argv",
    [
        ["--protocol", "concave"],
        ["--finish", "raw,newton"],
        ["--inside", "-1"],
        ["--scenario", "arm20", "--format", "json"],
    ],
)
def test_cli_compare_standing_usage_errors(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(["compare", "--scenario", "talos-standing", *argv])
    assert e.value.code == 2


def test_human_standing_reaches_an_inside_goal():
    human = scenario("human-standing")
    g = ground_goals(human, 1, radius=0.05)
    (p,) = trace_ground(human, g)
    ref = ground_reference(human, g, starts=1)
    (m,) = measure_ground([p], human, ref)
    assert p.status == "converged" and m.success
    assert m.lp_stationarity <= SPATIAL_LP_CONVERGED_ATOL
    assert np.linalg.norm(p.com - ref.points[0]) <= SPATIAL_REFERENCE_ATOL


def test_starts_seed_each_goal_with_its_neighbours_postures(talos):
    """More starts never keep a worse point, and on Talos's far goals they find better ones."""
    G = ground_goals(talos, 6)
    one = trace_ground(talos, G, starts=1)
    three = trace_ground(talos, G, starts=3)
    tie = START_TIE_RTOL * talos.model.reach
    for a, b in zip(one, three):
        assert b.status == "converged" and b.held_drift <= HELD_ATOL
        assert b.distance_to_goal <= a.distance_to_goal + tie
        assert b.start == "q0" or b.start.startswith("goal ")
    # Measured: three of the six radial points are stationary ~4 cm short of the border.
    assert sum(a.distance_to_goal - b.distance_to_goal > 1e-3 for a, b in zip(one, three)) >= 1


def test_planar_entry_points_refuse_a_standing_figure_by_name(talos):
    import qpcom

    with pytest.raises(InvalidInputError, match="solve_batch advances planar figures"):
        qpcom.solve_batch(talos.model, [[0.1, 0.0]], talos.q0)
    with pytest.raises(InvalidInputError, match="trace_ground"):
        qpcom.trace(talos)
    with pytest.raises(InvalidInputError, match="ground_reference"):
        qpcom.reference_region(talos)


def test_lp_stationarity_where_the_simplex_reports_numerical_trouble():
    """The Panda, its hand's position held, both fingers on a limit at a converged
    posture: HiGHS's simplex stopped with status 4 ("Not Set") and the check raised
    SolverError; its interior point method confirms the point (value ~1e-16)."""
    import pinocchio as pin

    from qpcom.scenarios import robot_data_dir, scenario_from_urdf

    path = robot_data_dir() / "panda_description" / "urdf" / "panda.urdf"
    m = pin.buildModelFromUrdf(str(path))
    q0 = 0.5 * (m.lowerPositionLimit + m.upperPositionLimit)
    with warnings.catch_warnings():  # (the URDF's mimic finger joint)
        warnings.simplefilter("ignore")
        sc = scenario_from_urdf(path, ["panda_hand"], q0, floating_base=False, hold="position")
    goal = sc.tasks[-1].goal + np.array([0.0, -1.0])
    r = solve(sc.model, sc.with_com_goal(goal), sc.q0, "cic-active", **sc.solve_options)
    assert r.status.value == "converged"
    assert lp_stationarity(HeldKinematics(sc), r.q, goal) <= SPATIAL_LP_CONVERGED_ATOL


def test_the_reference_of_a_goal_far_away_is_not_beaten(talos):
    """A ground goal 1e6 m away: SLSQP's absolute ftol was below the rounding of
    ``½|c − g|²`` there, and the reference stopped 0.8 m short of the border point a
    converged solve reached (global errors of -0.8 m)."""
    c0 = talos.model.com(talos.q0)[:2]
    goal = c0 + 1e6 * np.array([np.cos(0.3), np.sin(0.3)])
    ref = ground_reference(talos, [goal], starts=1)
    r = solve(talos.model, talos.with_com_goal(goal), talos.q0, "cic-active", **talos.solve_options)
    assert r.converged
    gap = float(np.linalg.norm(talos.model.com(r.q)[:2] - goal)) - ref.distance[0]
    assert gap >= -SPATIAL_REFERENCE_ATOL
