"""Figures of standing spatial figures (issue 13 item 6): ground region, postures, refusals."""

from __future__ import annotations

import dataclasses
import runpy
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pinocchio")

from matplotlib.patches import Polygon  # noqa: E402
from matplotlib.path import Path as MplPath  # noqa: E402
from tolerances import SOLE_AREA_RTOL  # noqa: E402

import qpcom  # noqa: E402
from qpcom.errors import InvalidInputError  # noqa: E402
from qpcom.region.spatial import polygon_area, trace_ground  # noqa: E402
from qpcom.viz import figures, spatial  # noqa: E402
from qpcom.viz.interactive.session import InteractiveSession  # noqa: E402
from qpcom.viz.interactive.view import make_figure  # noqa: E402

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TALOS_SOLE = (0.21, 0.13)  # the collision boxes of talos_reduced_box.urdf's ankle links [m]


@pytest.fixture(scope="module")
def talos():
    sc = qpcom.scenario("talos-standing")
    return sc, trace_ground(sc, K=6)


@pytest.fixture(scope="module")
def human():
    sc = qpcom.scenario("human-standing")
    return sc, trace_ground(sc, K=4)


def _labels(fig):
    return [a.get_label() for ax in fig.axes for a in ax.patches + ax.lines]


def _legend_texts(fig):
    return [
        t.get_text()
        for ax in fig.axes
        for lg in [ax.get_legend(), *ax.artists]
        if lg is not None
        for t in getattr(lg, "get_texts", list)()
    ]


def test_talos_soles_are_the_collision_boxes_and_hold_the_start_com(talos):
    sc, _ = talos
    soles = spatial.sole_polygons(sc)
    assert set(soles) == {"left_sole_link", "right_sole_link"}
    for poly in soles.values():
        assert polygon_area(poly) == pytest.approx(np.prod(TALOS_SOLE), rel=SOLE_AREA_RTOL)
    hull = spatial.support_polygon(soles)
    start = sc.model.com(sc.q0)[:2]
    assert MplPath(hull).contains_point(start)
    # the left sole is on the left (+y)
    assert soles["left_sole_link"][:, 1].min() > soles["right_sole_link"][:, 1].max()


def test_talos_ground_region_figure_has_the_expected_artists(talos):
    sc, pts = talos
    assert all(p.status == "converged" for p in pts)
    ref = np.array([sc.model.com(p.configuration)[:2] for p in pts])
    fig = spatial.ground_region_figure(sc, pts, reference=ref)
    labels = _labels(fig)
    for want in (
        "region",
        "support polygon",
        "sole left_sole_link",
        "sole right_sole_link",
        "start CoM",
        "reference",
        "goals",
    ):
        assert want in labels, want
    region = next(a for a in fig.axes[0].patches if a.get_label() == "region")
    assert isinstance(region, Polygon) and len(region.get_xy()) >= len(pts)
    # every border point is in one binding group, each group one legend entry
    groups = [
        spatial.binding_group(spatial.binding_limits(sc, p.goal, p.configuration)) for p in pts
    ]
    assert all(groups), "a point 1 m goal away is held back by some limit"
    texts = _legend_texts(fig)
    for g in set(groups):
        assert any(t.startswith(spatial.group_label(g, sc.name)) for t in texts)
    point_labels = [t.get_text() for t in fig.axes[0].texts]
    assert point_labels == [str(i) for i in range(len(pts))]
    fig.canvas.draw()  # renders headless (Agg)


def test_binding_limits_are_joint_names_with_positive_multipliers(talos):
    sc, pts = talos
    b = spatial.binding_limits(sc, pts[0].goal, pts[0].configuration)
    assert b and all(
        name in sc.model.names and side in ("Min", "Max") and lam > 0 for name, side, lam in b
    )
    assert [lam for *_, lam in b] == sorted((lam for *_, lam in b), reverse=True)
    # inside the region nothing binds (the grippers start on their limits, unloaded)
    start = sc.model.com(sc.q0)[:2]
    assert spatial.binding_limits(sc, start, sc.q0) == []
    assert spatial.group_label(()) == "no limit binds"
    assert spatial.joint_label("leg_left_4_joint") == "L knee"
    assert spatial.joint_label("left_knee_Z") == "left knee Z"
    assert spatial.joint_label("left_ankle_Z", "human-standing") == "L ankle pitch"
    assert spatial.joint_label("middle_lumbar_X", "human-standing") == "lumbar roll"
    assert spatial.joint_label("left_clavicle_joint_X", "human-standing") == "L clavicle roll"


def test_posture_figure_draws_3d_panels(talos):
    sc, pts = talos
    qs = [p.configuration for p in pts[:3]]
    fig = spatial.posture_figure(
        sc.model,
        qs,
        titles=["a", "b", "c"],
        frames=spatial.held_frames(sc),
        soles=spatial.sole_polygons(sc),
    )
    assert len(fig.axes) == 3 and all(ax.name == "3d" for ax in fig.axes)
    ax = fig.axes[0]
    n_joint_segments = sum(
        1 for j in range(2, sc.model.model.njoints) if sc.model.model.parents[j] > 0
    )
    assert len([ln for ln in ax.lines if ln.get_linestyle() == "-"]) == n_joint_segments + 2
    assert any(ln.get_linestyle() == "--" for ln in ax.lines)  # CoM drop line
    assert len(ax.collections) >= 2 + 2  # joints, limits, two soles
    fig.canvas.draw()


def test_posture_figure_refuses_bad_input(talos):
    sc, pts = talos
    planar = qpcom.scenario("arm3")
    with pytest.raises(InvalidInputError, match="RobotModel"):
        spatial.posture_figure(planar.model, [planar.q0])
    with pytest.raises(InvalidInputError, match="1 to"):
        spatial.posture_figure(sc.model, [])
    with pytest.raises(InvalidInputError, match="1 to"):
        spatial.posture_figure(sc.model, [sc.q0] * (spatial.MAX_POSTURES + 1))
    with pytest.raises(InvalidInputError, match="titles"):
        spatial.posture_figure(sc.model, [sc.q0], titles=["a", "b"])
    with pytest.raises(InvalidInputError, match="spatial"):
        spatial.ground_region_figure(planar, pts)
    with pytest.raises(InvalidInputError, match="at least one"):
        spatial.ground_region_figure(sc, [])


def test_soles_of_an_unknown_scenario_need_a_size(talos):
    sc, _ = talos
    other = qpcom.scenarios.Scenario("my-robot", sc.model, sc.q0, sc.tasks)
    with pytest.raises(InvalidInputError, match="FootSize"):
        spatial.sole_polygons(other)
    soles = spatial.sole_polygons(other, foot=spatial.FootSize(0.1, 0.1, 0.05))
    for poly in soles.values():
        assert polygon_area(poly) == pytest.approx(0.2 * 0.1, rel=SOLE_AREA_RTOL)


def test_planar_figures_refuse_a_robot_model(talos):
    sc, _ = talos
    cmp = SimpleNamespace(scenarios={sc.name: sc}, references={sc.name: object()})
    with pytest.raises(InvalidInputError, match="planar"):
        figures.fig6(cmp, sc.name)
    with pytest.raises(InvalidInputError, match="planar"):
        make_figure(sc)
    with pytest.raises(InvalidInputError, match="planar"):
        InteractiveSession(sc, autodraw=False)


def test_human_standing_figures(human, tmp_path):
    sc, pts = human
    soles = spatial.sole_polygons(sc)
    for poly in soles.values():
        foot = spatial.HUMAN_FOOT
        assert polygon_area(poly) == pytest.approx(
            (foot.back + foot.front) * 2 * foot.half_width, rel=SOLE_AREA_RTOL
        )
    paths = spatial.standing_figures(sc, tmp_path, pts, postures=2)
    assert [p.name for p in paths] == ["human-standing-ground.png", "human-standing-postures.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_example_standing_region(tmp_path):
    out = runpy.run_path(str(EXAMPLES / "standing_region.py"))["main"](str(tmp_path), goals=4)
    assert all(p.exists() and p.stat().st_size > 10_000 for p in out["figures"])
    assert all(p.status == "converged" for p in out["points"])


def test_unconverged_points_are_ringed_and_foot_sizes_checked(talos):
    sc, pts = talos
    stopped = [
        dataclasses.replace(p, status="max_iters") if i == 1 else p for i, p in enumerate(pts)
    ]
    fig = spatial.ground_region_figure(sc, stopped)
    ring = [ln for ln in fig.axes[0].lines if ln.get_label() == "not converged"]
    assert len(ring) == 1 and len(ring[0].get_xdata()) == 1
    assert any(t.startswith("not converged (1)") for t in _legend_texts(fig))
    assert not any(
        ln.get_label() == "not converged"
        for ln in spatial.ground_region_figure(sc, pts).axes[0].lines
    )
    for bad in [
        dict(back=0.1, front=float("nan"), half_width=0.05),
        dict(back=-0.2, front=0.1, half_width=0.05),
        dict(back=0.1, front=0.1, half_width=0.0),
    ]:
        with pytest.raises(InvalidInputError):
            spatial.FootSize(**bad)
