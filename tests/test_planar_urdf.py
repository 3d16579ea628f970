"""The planar case as a check of the spatial path (issue 13 item 7): planar trees written
as URDF (qpcom.urdf) give the PlanarTree's CoM, kinetic Jacobian and border points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("pinocchio")

import qpcom  # noqa: E402
from qpcom.errors import InvalidInputError  # noqa: E402
from qpcom.region.border import radial_goals  # noqa: E402
from qpcom.robot import RobotModel  # noqa: E402
from qpcom.tasks import CoMTask, FrameTask  # noqa: E402
from qpcom.urdf import link_name, planar_urdf, tip_frame  # noqa: E402
from tests.conftest import random_posture, random_tree  # noqa: E402
from tests.tolerances import EXACT_ATOL, QP_BORDER_ATOL  # noqa: E402

ARMS = ("two-link", "arm3", "arm20", "arm20-fixed-end", "chain16")
BORDER_ARMS = ("arm3", "arm20", "arm20-fixed-end")  # the shipped reference regions
BORDER_GOALS = 16
BORDER_SHARE = 0.9  # the target: global error <= 1e-6 on >= 90 % of border goals


def robot_of(tree: qpcom.PlanarTree, folder: Path) -> tuple[RobotModel, np.ndarray]:
    """The URDF model of ``tree`` (fixed base) and, per tree joint, its chart coordinate."""
    path = folder / "planar.urdf"
    path.write_text(planar_urdf(tree))
    robot = RobotModel.from_urdf(str(path))
    return robot, np.array([robot.names.index(n) for n in tree.names])


def chart_of(tree: qpcom.PlanarTree, perm: np.ndarray, n: int, q: np.ndarray) -> np.ndarray:
    """Chart coordinates of the tree's angles: the angle, wrapped for continuous joints."""
    free = np.isinf(tree.lower) & np.isinf(tree.upper)
    angles = np.where(free, (q + np.pi) % (2 * np.pi) - np.pi, q)
    x = np.zeros(n)
    x[perm] = angles
    return x


def check_same_kinematics(tree: qpcom.PlanarTree, robot, perm, q) -> None:
    x = chart_of(tree, perm, robot.nv, q)
    G = robot.com(x)
    np.testing.assert_allclose(G[:2], tree.com(q), rtol=0, atol=EXACT_ATOL)
    assert abs(G[2]) <= EXACT_ATOL
    J = robot.com_jacobian(x)
    np.testing.assert_allclose(J[:2][:, perm], tree.com_jacobian(q), rtol=0, atol=EXACT_ATOL)
    np.testing.assert_allclose(J[2], 0.0, atol=EXACT_ATOL)
    tip = robot.frame_pose(x, tip_frame(tree))[:3, 3]
    np.testing.assert_allclose(tip[:2], tree.effector(q), rtol=0, atol=EXACT_ATOL)
    np.testing.assert_allclose(robot.total_mass, tree.total_mass, rtol=1e-15)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 9))
def test_random_trees_same_com_and_jacobian(tmp_path_factory, seed, n):
    rng = np.random.default_rng(seed)
    tree = random_tree(rng, n)
    robot, perm = robot_of(tree, tmp_path_factory.mktemp("urdf"))
    assert robot.nv == tree.n
    lo, hi = robot.lower[perm], robot.upper[perm]
    np.testing.assert_array_equal(lo, tree.lower)
    np.testing.assert_array_equal(hi, tree.upper)
    for _ in range(3):
        check_same_kinematics(tree, robot, perm, random_posture(rng, tree))


def test_one_sided_limits(tmp_path):
    tree = qpcom.PlanarTree([-1, 0], [1.0, 0.5], [1.0, 2.0], [-np.inf, -1.0], [0.5, np.inf])
    robot, perm = robot_of(tree, tmp_path)
    np.testing.assert_array_equal(robot.lower[perm], tree.lower)
    np.testing.assert_array_equal(robot.upper[perm], tree.upper)
    check_same_kinematics(tree, robot, perm, np.array([-2.0, 3.0]))


@pytest.mark.parametrize("name", ARMS)
def test_paper_arms_same_com_and_jacobian(tmp_path, name):
    sc = qpcom.scenario(name)
    robot, perm = robot_of(sc.model, tmp_path)
    rng = np.random.default_rng(0)
    for q in (sc.q0, sc.model.lower, sc.model.upper, random_posture(rng, sc.model)):
        check_same_kinematics(sc.model, robot, perm, np.where(np.isfinite(q), q, 0.3))


def test_names_and_bad_input(tmp_path):
    sc = qpcom.scenario("arm3")
    robot, _ = robot_of(sc.model, tmp_path)
    assert set(robot.names) == set(sc.model.names)
    assert robot.model.existFrame(link_name(sc.model, 0))
    assert robot.model.existFrame(tip_frame(sc.model, -1))
    with pytest.raises(InvalidInputError, match="PlanarTree"):
        planar_urdf(robot)  # type: ignore[arg-type]
    with pytest.raises(InvalidInputError, match="distinct"):  # (the model refuses them)
        qpcom.PlanarTree([-1, 0], [1, 1], [1, 1], [-1, -1], [1, 1], names=["a", "a"])


def urdf_tasks(sc: qpcom.Scenario, goal: np.ndarray) -> list:
    """The scenario's stack on the URDF model: a tip held by a position FrameTask."""
    tasks: list = []
    if sc.name == "arm20-fixed-end":
        tip = sc.model.effector(sc.q0)
        tasks.append(FrameTask(tip_frame(sc.model), np.array([tip[0], tip[1], 0.0])))
    tasks.append(CoMTask(goal, axes="xy"))
    return tasks


@pytest.fixture(scope="module", params=BORDER_ARMS)
def border(request, tmp_path_factory):
    """A border scenario, its URDF model, radial goals and their reference distances d*."""
    sc = qpcom.scenario(request.param)
    robot, perm = robot_of(sc.model, tmp_path_factory.mktemp("urdf"))
    ref = qpcom.reference_region(sc)
    goals = radial_goals(sc, BORDER_GOALS, reference=ref)
    return sc, robot, perm, goals, ref.distance(goals)


@pytest.mark.parametrize("method", ["cic-active", "qp"])
def test_same_border_points(border, method):
    """Radial border goals: the URDF solve lands on the planar solve's point, and its global
    error against the independent reference is <= 1e-6 on >= 90 % of the goals."""
    sc, robot, perm, goals, d_star = border
    tree = sc.model
    x0 = chart_of(tree, perm, robot.nv, sc.q0)
    good = same = 0
    for g, d in zip(goals, d_star):
        res = qpcom.solve(robot, urdf_tasks(sc, g), x0, method=method, **sc.solve_options)
        planar = qpcom.solve(tree, sc.with_com_goal(g), sc.q0, method=method, **sc.solve_options)
        G = robot.com(res.q)
        assert abs(G[2]) <= EXACT_ATOL
        x = robot.check_posture(res.q)
        assert np.all(x >= robot.lower) and np.all(x <= robot.upper)
        good += np.linalg.norm(G[:2] - g) - d <= QP_BORDER_ATOL
        same += np.linalg.norm(G[:2] - tree.com(planar.q)) <= QP_BORDER_ATOL
    assert good >= BORDER_SHARE * len(goals), f"{good}/{len(goals)} within 1e-6 of d*"
    assert same >= BORDER_SHARE * len(goals), f"{same}/{len(goals)} on the planar point"
