"""Standing figures in 3-D (issue 13 item 3): every method on talos-standing and
human-standing, both feet held, the CoM's ground goal 1 m away in four directions and
inside the region; feet held, limits kept, stationary (checked by an independent LP)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from scipy.optimize import linprog

pytest.importorskip("pinocchio")

import qpcom  # noqa: E402
from qpcom.errors import QpcomWarning, UnknownNameError  # noqa: E402
from qpcom.region import spatial  # noqa: E402
from qpcom.scenarios import HUMAN_SOLE_DEPTH, robot_data_dir, scenario_from_urdf  # noqa: E402
from qpcom.tasks import CoMTask, FrameTask, TaskGroup  # noqa: E402
from tests.tolerances import (  # noqa: E402
    EXACT_ATOL,
    SPATIAL_REFERENCE_ATOL,
    STANDING_HELD_ATOL,
    STANDING_LIMIT_ATOL,
    STANDING_STATIONARITY,
)

SCENARIOS = ("talos-standing", "human-standing")
OUTSIDE = ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))  # 1 m from the start CoM
INSIDE = ((0.02, 0.01), (-0.01, 0.015))
GOALS = OUTSIDE + INSIDE

# (method, backend, formulation): every CIC method and every QP back end x formulation
# ("hierarchical" is DAQP's native mode only).
CONFIGS = (
    ("naive", None, None),
    ("cic", None, None),
    ("cic-clamp", None, None),
    ("cic-active", None, None),
    ("qp", "proxsuite", "prioritized"),
    ("qp", "proxsuite", "weighted"),
    ("qp", "osqp", "prioritized"),
    ("qp", "osqp", "weighted"),
    ("qp", "daqp", "prioritized"),
    ("qp", "daqp", "weighted"),
    ("qp", "daqp", "hierarchical"),
)
# The targets: these must report "converged".
TARGETS = tuple(c for c in CONFIGS if c[0] == "cic-active" or c[1] in ("proxsuite", "daqp"))
HEAVY = bool(os.environ.get("QPCOM_HEAVY"))
"""QPCOM_HEAVY=1 runs every configuration on every goal (about a minute on two cores)."""


def goals_of(config: tuple) -> tuple:
    """The goals a configuration is run on.

    Every goal for cic-active (and for all under :data:`HEAVY`); two outside goals and
    one inside for the prioritized ProxSuite and DAQP routes (between them, every
    direction); one outside (a direction per configuration) and one inside for the rest.
    """
    k = CONFIGS.index(config)
    if HEAVY or config[0] == "cic-active":
        return GOALS
    if config in (("qp", "proxsuite", "prioritized"), ("qp", "daqp", "prioritized")):
        return (OUTSIDE[k % 4], OUTSIDE[(k + 2) % 4], INSIDE[k % 2])
    return (OUTSIDE[k % 4], INSIDE[k % 2])


@pytest.fixture(scope="module", params=SCENARIOS)
def standing(request) -> qpcom.Scenario:
    return qpcom.scenario(request.param)


def lp_stationarity(model, tasks, q) -> float:
    """min ∇f·d over J_held d = 0, |d|∞ <= 1, d >= 0 at a lower and <= 0 at an upper limit.

    ``f = ½|e_CoM|²``; zero at a first-order stationary point on the held manifold,
    negative (a descent direction that keeps the feet) elsewhere (SPEC section 8).
    """
    x = model.check_posture(q)
    fr = model.frames(x)
    held, com = TaskGroup(tuple(tasks[:-1])), tasks[-1]  # every level above the CoM, stacked
    grad = -com.jacobian(model, fr).T @ com.error(model, fr)
    at_lo, at_hi = x <= model.lower + STANDING_LIMIT_ATOL, x >= model.upper - STANDING_LIMIT_ATOL
    bounds = [(0.0 if lo else -1.0, 0.0 if hi else 1.0) for lo, hi in zip(at_lo, at_hi)]
    Jh = held.jacobian(model, fr)
    res = linprog(grad, A_eq=Jh, b_eq=np.zeros(Jh.shape[0]), bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return float(res.fun)


def test_scenario_shape(standing):
    """Two 6-D FrameTasks (the feet, at their start pose), then the CoM on x, y."""
    *held, com = standing.tasks
    assert len(held) == 2 and all(isinstance(t, FrameTask) for t in held)
    assert all(t.target.shape == (4, 4) for t in held)
    assert isinstance(com, CoMTask) and com.axes == "xy"
    robot = standing.model
    robot.check_posture(standing.q0, within_limits=True)
    z = [robot.frame_pose(standing.q0, t.frame)[2, 3] for t in held]
    assert abs(z[0] - z[1]) <= STANDING_HELD_ATOL


def test_human_feet_flat_on_the_ground():
    """human-standing: z up, feet flat and parallel, soles on z = 0, CoM between the feet."""
    sc = qpcom.scenario("human-standing")
    robot = sc.model
    left, right = (robot.frame_pose(sc.q0, f) for f in ("left_foot", "right_foot"))
    for M in (left, right):
        # the foot's x axis forward, its (URDF) y axis up: flat
        np.testing.assert_allclose(M[:3, 0], [1.0, 0.0, 0.0], atol=STANDING_HELD_ATOL)
        np.testing.assert_allclose(M[:3, 1], [0.0, 0.0, 1.0], atol=STANDING_HELD_ATOL)
        assert abs(M[2, 3] - HUMAN_SOLE_DEPTH) <= STANDING_HELD_ATOL
    assert left[1, 3] > 0 > right[1, 3]  # left foot on +y
    com = robot.com(sc.q0)
    assert right[1, 3] < com[1] < left[1, 3] and com[2] > 0.8
    # off every limit: no straight (singular, at-limit) knee or elbow
    x = robot.check_posture(sc.q0)
    assert np.all(x > robot.lower) and np.all(x < robot.upper)


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: "-".join(p for p in c if p is not None))
def test_every_method_standing(standing, config):
    method, backend, formulation = config
    qp = {"backend": backend, "formulation": formulation} if backend else {}
    robot = standing.model
    c0 = standing.tasks[-1].goal
    failures = []
    for d in goals_of(config):
        goal = c0 + np.asarray(d)
        tasks = standing.with_com_goal(goal)
        res = qpcom.solve(robot, tasks, standing.q0, method=method, **standing.solve_options, **qp)
        x = robot.check_posture(res.q)
        fr = robot.frames(x)
        held = max(float(np.abs(t.error(robot, fr)).max()) for t in tasks[:-1])
        below = float(np.max(robot.lower - x))
        above = float(np.max(x - robot.upper))
        lp = lp_stationarity(robot, tasks, res.q)
        ok = (
            held <= STANDING_HELD_ATOL
            and max(below, above) <= STANDING_LIMIT_ATOL
            and res.max_stationarity <= STANDING_STATIONARITY
            and lp >= -STANDING_STATIONARITY
            and (config not in TARGETS or res.converged)
        )
        if not ok:
            failures.append(
                f"goal {d}: {res.status.value}, held {held:.2e}, limits {max(below, above):.2e}, "
                f"stationarity {res.max_stationarity:.2e}, LP {lp:.2e}"
            )
    assert not failures, "; ".join(failures)


def _solo12() -> tuple:
    """solo12's URDF and its four point feet, or a skip where example-robot-data lacks it."""
    path = robot_data_dir() / "solo_description" / "robots" / "solo12.urdf"
    if not path.is_file():
        pytest.skip("example-robot-data without solo12")
    return path, ["FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT"]


def test_point_feet_held_by_position():
    """A quadruped with three-joint legs: holding the feet's poses (24 rows on 18
    coordinates) freezes the CoM, which says so; holding their positions frees it, and
    the reference and the trace handle position-held frames."""
    path, feet = _solo12()
    pin = pytest.importorskip("pinocchio")
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    q0 = np.array(pin.neutral(model), dtype=float)
    q0[2] = 0.3
    lo, hi = model.lowerPositionLimit[7:], model.upperPositionLimit[7:]
    q0[7:] = np.clip(np.tile([0.0, 0.8, -1.6], 4), lo, hi)
    with pytest.warns(QpcomWarning, match="leaves the CoM no freedom"):
        scenario_from_urdf(path, feet, q0)
    with pytest.raises(UnknownNameError, match="hold"):
        scenario_from_urdf(path, feet, q0, hold="orientation")
    sc = scenario_from_urdf(path, feet, q0, hold="position", name="solo12")
    assert [t.position_only for t in sc.tasks[:4]] == [True] * 4
    c0 = sc.model.com(sc.q0)[:2]
    goals = c0 + np.array([[0.03, 0.0], [0.6, 0.0]])
    points = spatial.trace_ground(sc, goals, starts=1)
    ref = spatial.ground_reference(sc, goals, starts=2)
    kin = spatial.HeldKinematics(sc)
    for p, r in zip(points, ref.points):
        assert p.status == "converged" and p.held_drift <= STANDING_HELD_ATOL
        assert kin.held_drift(p.configuration) <= STANDING_HELD_ATOL
        assert spatial.lp_stationarity(kin, p.configuration, p.goal) <= STANDING_STATIONARITY
        # the trace reaches the reference's distance or better (both are local)
        assert np.linalg.norm(p.com - p.goal) <= np.linalg.norm(r - p.goal) + SPATIAL_REFERENCE_ATOL
    assert np.linalg.norm(points[0].com - goals[0]) <= STANDING_HELD_ATOL  # reachable
    # the CoM moved towards the far goal (with the poses held it cannot)
    far = np.linalg.norm(points[1].com - goals[1])
    assert far < np.linalg.norm(c0 - goals[1]) - SPATIAL_REFERENCE_ATOL


def test_the_stack_finish_keeps_the_joint_step_bound():
    """Talos, a goal 1 m forward, ``max_joint_step=1e-3``: the first step (an SQP step)
    moved a joint by 0.37 rad; now by at most the bound, and the soles stay held."""
    sc = qpcom.scenario("talos-standing")
    model = sc.model
    tasks = sc.with_com_goal(sc.tasks[-1].goal + np.array([1.0, 0.0]))
    x0 = model.check_posture(sc.q0)
    for k in (1, 3):
        r = qpcom.solve(model, tasks, sc.q0, "cic-active", max_iters=k, max_joint_step=1e-3)
        assert r.newton_steps == k
        assert np.abs(model.check_posture(r.q) - x0).max() <= k * 1e-3 * (1 + EXACT_ATOL)
        assert max(r.level_errors[-1][:2]) <= STANDING_HELD_ATOL


@pytest.mark.parametrize(
    ("held", "pattern"),
    [
        (["universe"], r"held_frames: 'universe' is fixed to the world"),
        (["left_sole_link", "left_sole_link"], r"held_frames: expected distinct frames"),
    ],
)
def test_held_frames_that_hold_nothing_or_twice_are_refused(held, pattern):
    """Holding the world frame held nothing, silently; a frame held twice made a
    rank-deficient level."""
    path = robot_data_dir() / "talos_data" / "robots" / "talos_reduced.urdf"
    with pytest.raises(qpcom.InvalidInputError, match=pattern):
        scenario_from_urdf(path, held)
