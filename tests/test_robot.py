"""Spatial models (issue 13 items 1, 2): RobotModel's chart, CoM and frame Jacobians,
FrameTask, second derivatives, copies and errors, checked against finite differences."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pin = pytest.importorskip("pinocchio")

import qpcom  # noqa: E402
from qpcom.errors import InvalidInputError, QpcomWarning, UnknownNameError  # noqa: E402
from qpcom.robot import RobotModel  # noqa: E402
from qpcom.scenarios import robot_data_dir  # noqa: E402
from qpcom.tasks import CoMTask, FrameTask  # noqa: E402
from tests.tolerances import (  # noqa: E402
    EXACT_ATOL,
    FD_ATOL,
    FD_STEP,
    HESSIAN_FD_ATOL,
    HESSIAN_FD_STEP,
)

HUMAN_URDF = robot_data_dir() / "human_description" / "robots" / "human.urdf"
ARM_JOINTS = tuple(
    f"{side}_{j}"
    for side in ("left", "right")
    for j in ("elbow_Z", "elbow_Y", "wrist_Z", "wrist_X")
)
SEEDS = st.integers(0, 2**32 - 1)


@pytest.fixture(scope="module")
def human() -> qpcom.Scenario:
    """The human standing: a free-flyer base turned 90° about x (the anchor's rotation)."""
    return qpcom.scenario("human-standing")


@pytest.fixture(scope="module")
def talos() -> qpcom.Scenario:
    return qpcom.scenario("talos-standing")


def random_chart(rng: np.random.Generator, robot: RobotModel) -> np.ndarray:
    """Chart coordinates inside the box; unbounded ones (the base) of size < 1 (rad, m)."""
    x = rng.uniform(-0.6, 0.6, robot.nv)
    box = np.isfinite(robot.lower) & np.isfinite(robot.upper)
    x[box] = rng.uniform(robot.lower[box], robot.upper[box])
    return x


def near(rng: np.random.Generator, robot: RobotModel, x: np.ndarray) -> np.ndarray:
    """Chart coordinates about 0.2 from x (a target away from x, well inside log6's chart)."""
    return np.clip(x + rng.normal(0.0, 0.2, robot.nv), robot.lower, robot.upper)


def central(f, x: np.ndarray, h: float = FD_STEP) -> np.ndarray:
    """Central differences of f (m,) at x: (m, n)."""
    cols = []
    for i in range(x.shape[0]):
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        cols.append((np.asarray(f(xp)) - np.asarray(f(xm))) / (2 * h))
    return np.column_stack(cols)


def second_differences(f, x: np.ndarray, h: float = HESSIAN_FD_STEP) -> np.ndarray:
    """Hessian (n, n) of a scalar f from its values only (four-point central differences)."""
    n = x.shape[0]
    E = np.eye(n) * h
    H = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            v = f(x + E[i] + E[j]) - f(x + E[i] - E[j]) - f(x - E[i] + E[j]) + f(x - E[i] - E[j])
            H[i, j] = H[j, i] = v / (4 * h * h)
    return H


# ---------------------------------------------------------------- chart


@settings(max_examples=25, deadline=None)
@given(SEEDS)
def test_chart_round_trip(human, seed):
    robot = human.model
    x = random_chart(np.random.default_rng(seed), robot)
    q = robot.configuration(x)
    assert q.shape == (robot.nq,)
    assert pin.isNormalized(robot.model, q, 1e-14)
    np.testing.assert_allclose(robot.check_posture(q), x, rtol=0, atol=EXACT_ATOL)
    np.testing.assert_allclose(robot.configuration(robot.check_posture(q)), q, atol=EXACT_ATOL)
    # chart coordinates pass through unchanged
    np.testing.assert_array_equal(robot.check_posture(x), x)


def test_chart_anchor_is_the_start_base(human):
    """The anchor is the start's base pose: its chart coordinates are 0 there, q_j elsewhere."""
    robot = human.model
    x = robot.check_posture(human.q0)
    np.testing.assert_array_equal(x[:6], np.zeros(6))
    np.testing.assert_array_equal(x[6:], human.q0[7:])
    np.testing.assert_array_equal(robot.configuration(x), human.q0)


def test_revolute_coordinates_are_the_joint_angles(human):
    """For revolute joints x_j = q_j, so the chart's box is the URDF's."""
    robot = human.model
    x = robot.check_posture(human.q0)
    q = robot.configuration(x + 0.01)
    np.testing.assert_allclose(robot.check_posture(q)[6:], q[7:], atol=EXACT_ATOL)
    m = robot.model
    np.testing.assert_array_equal(robot.lower[6:], m.lowerPositionLimit[7:])
    np.testing.assert_array_equal(robot.upper[6:], m.upperPositionLimit[7:])
    assert np.all(np.isinf(robot.lower[:6])) and np.all(np.isinf(robot.upper[:6]))
    assert robot.names[6] == "left_hip_Z" and robot.names[0] == "root_joint:0"


# ---------------------------------------------------------------- Jacobians by FD


@settings(max_examples=8, deadline=None)
@given(SEEDS)
def test_com_jacobian_fd_rotated_base(human, seed):
    """CoM Jacobian = central FD in chart coordinates, base turned and moved off the anchor."""
    robot = human.model
    x = random_chart(np.random.default_rng(seed), robot)
    J = robot.com_jacobian(x)
    assert J.shape == (3, robot.nv)
    np.testing.assert_allclose(J, central(robot.com, x), rtol=0, atol=FD_ATOL)
    np.testing.assert_array_equal(robot.com(x), robot.frames(x).com)


def test_com_jacobian_fd_talos(talos):
    robot = talos.model
    x = random_chart(np.random.default_rng(7), robot)
    np.testing.assert_allclose(robot.com_jacobian(x), central(robot.com, x), rtol=0, atol=FD_ATOL)


def world_aligned_fd(robot: RobotModel, x: np.ndarray, frame: str) -> np.ndarray:
    """(6, n): d(origin)/dx and the world angular velocity log3(R+ R-ᵀ)/2h by columns."""
    cols = []
    for i in range(robot.nv):
        xp, xm = x.copy(), x.copy()
        xp[i] += FD_STEP
        xm[i] -= FD_STEP
        Mp, Mm = robot.frame_pose(xp, frame), robot.frame_pose(xm, frame)
        lin = (Mp[:3, 3] - Mm[:3, 3]) / (2 * FD_STEP)
        ang = pin.log3(Mp[:3, :3] @ Mm[:3, :3].T) / (2 * FD_STEP)
        cols.append(np.concatenate([lin, ang]))
    return np.column_stack(cols)


def local_fd(robot: RobotModel, x: np.ndarray, frame: str) -> np.ndarray:
    """(6, n): log6(M(x - h)⁻¹ M(x + h)) / 2h by columns (second order in h)."""
    cols = []
    for i in range(robot.nv):
        xp, xm = x.copy(), x.copy()
        xp[i] += FD_STEP
        xm[i] -= FD_STEP
        Mp, Mm = pin.SE3(robot.frame_pose(xp, frame)), pin.SE3(robot.frame_pose(xm, frame))
        cols.append(pin.log6(Mm.actInv(Mp)).vector / (2 * FD_STEP))
    return np.column_stack(cols)


@settings(max_examples=5, deadline=None)
@given(SEEDS, st.sampled_from(["left_foot", "right_hand", "middle_head"]))
def test_frame_jacobians_fd(human, seed, frame):
    robot = human.model
    x = random_chart(np.random.default_rng(seed), robot)
    np.testing.assert_allclose(
        robot.frame_jacobian(x, frame, "local"), local_fd(robot, x, frame), atol=FD_ATOL
    )
    np.testing.assert_allclose(
        robot.frame_jacobian(x, frame, "world-aligned"),
        world_aligned_fd(robot, x, frame),
        atol=FD_ATOL,
    )


def test_frame_pose_is_pinocchios(human):
    robot = human.model
    x = random_chart(np.random.default_rng(3), robot)
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.configuration(x))
    M = robot.frame_pose(x, "left_foot")
    np.testing.assert_array_equal(M, data.oMf[robot.model.getFrameId("left_foot")].homogeneous)
    assert M.shape == (4, 4)


@settings(max_examples=6, deadline=None)
@given(SEEDS)
def test_frame_task_jacobian_is_minus_error_derivative(human, seed):
    """FrameTask.jacobian = -de/dx away from the target, pose (6 rows) and position forms."""
    robot = human.model
    rng = np.random.default_rng(seed)
    x = random_chart(rng, robot)
    y = near(rng, robot, x)
    for frame in ("left_foot", "right_hand"):
        target = robot.frame_pose(y, frame)
        # log6 is ill-conditioned near a half turn: keep the rotation error below 2 rad
        assert np.linalg.norm(pin.log3(robot.frame_pose(x, frame)[:3, :3].T @ target[:3, :3])) < 2
        for task in (FrameTask(frame, target), FrameTask(frame, target[:3, 3])):

            def err(z, task=task):
                return task.error(robot, robot.frames(z))

            e = err(x)
            assert np.linalg.norm(e) > 1e-2  # away from the target
            J = task.jacobian(robot, robot.frames(x))
            assert J.shape == (e.shape[0], robot.nv)
            np.testing.assert_allclose(J, -central(err, x), rtol=0, atol=FD_ATOL)


def test_frame_task_at_target_has_zero_error(human):
    robot = human.model
    fr = robot.frames(robot.check_posture(human.q0))
    feet = human.tasks[:2]  # the held levels: the two feet
    assert [t.frame for t in feet] == ["left_foot", "right_foot"]
    for task in feet:
        assert np.abs(task.error(robot, fr)).max() <= EXACT_ATOL
        # at the target the pose Jacobian is the local one
        np.testing.assert_allclose(
            task.jacobian(robot, fr),
            robot.frame_jacobian(human.q0, task.frame, "local"),
            atol=EXACT_ATOL,
        )


# ---------------------------------------------------------------- locked joints


def test_locked_joints_fd_and_same_com(human):
    full = human.model
    q_full = full.configuration(random_chart(np.random.default_rng(11), full))
    robot = RobotModel.from_urdf(
        str(HUMAN_URDF), True, locked_joints=ARM_JOINTS, reference=q_full, anchor=None
    )
    assert robot.nv == full.nv - len(ARM_JOINTS)
    assert not set(ARM_JOINTS) & set(robot.names)
    kept = [full.names.index(n) for n in robot.names]
    q = np.concatenate([q_full[:7], q_full[7:][np.array(kept[6:]) - 6]])
    x = robot.check_posture(q)
    np.testing.assert_allclose(robot.com(q), full.com(q_full), atol=EXACT_ATOL)
    np.testing.assert_allclose(
        robot.com_jacobian(q)[:, 6:], full.com_jacobian(q_full)[:, kept[6:]], atol=EXACT_ATOL
    )
    np.testing.assert_allclose(robot.com_jacobian(x), central(robot.com, x), atol=FD_ATOL)
    J = robot.frame_jacobian(x, "left_hand", "world-aligned")
    np.testing.assert_allclose(J, world_aligned_fd(robot, x, "left_hand"), atol=FD_ATOL)


# ---------------------------------------------------------------- second derivatives


def test_curvature_com_against_value_second_differences(human):
    """CoMTask.curvature = Hessian of r·G(x) from CoM values alone (independent of J)."""
    robot = human.model
    rng = np.random.default_rng(5)
    x = random_chart(rng, robot)
    r = rng.normal(size=2)
    task = CoMTask(np.zeros(2), axes="xy")
    H = task.curvature(robot, robot.frames(x), r)
    assert H.shape == (robot.nv, robot.nv)
    np.testing.assert_array_equal(H, H.T)
    ref = second_differences(lambda z: float(r @ robot.com(z)[:2]), x)
    np.testing.assert_allclose(H, ref, rtol=0, atol=HESSIAN_FD_ATOL)


def test_curvature_against_fd_of_the_gradient(human):
    """RobotFrames.curvature = symmetric part of d(Jᵀr)/dx, for CoM and frame tasks."""
    robot = human.model
    rng = np.random.default_rng(6)
    x = random_chart(rng, robot)
    target = robot.frame_pose(near(rng, robot, x), "right_foot")
    tasks = [
        CoMTask(np.zeros(3)),
        FrameTask("right_foot", target),
        FrameTask("right_foot", target[:3, 3]),
    ]
    for task in tasks:
        fr = robot.frames(x)
        m = task.jacobian(robot, fr).shape[0]
        r = rng.normal(size=m)
        H = task.curvature(robot, fr, r)

        def grad(z, task=task, r=r):
            return task.jacobian(robot, robot.frames(z)).T @ r

        G = central(grad, x, HESSIAN_FD_STEP)
        np.testing.assert_allclose(H, 0.5 * (G + G.T), rtol=0, atol=HESSIAN_FD_ATOL)


def test_curvature_pose_task_against_value_second_differences(human):
    """FrameTask (pose) curvature = Hessian of -r·log6(M⁻¹M*) from its values."""
    robot = human.model
    rng = np.random.default_rng(8)
    x = random_chart(rng, robot)
    task = FrameTask("left_foot", robot.frame_pose(near(rng, robot, x), "left_foot"))
    r = rng.normal(size=6)
    H = task.curvature(robot, robot.frames(x), r)
    # the base and the left leg's hip and knee: a block keeps the n² evaluations short
    leg = [robot.names.index(f"left_{j}") for j in ("hip_Z", "hip_X", "hip_Y", "knee_Z")]
    idx = np.array(list(range(6)) + leg)

    def f(z_sub):
        z = x.copy()
        z[idx] = z_sub
        return float(-r @ task.error(robot, robot.frames(z)))

    ref = second_differences(f, x[idx])
    np.testing.assert_allclose(H[np.ix_(idx, idx)], ref, rtol=0, atol=HESSIAN_FD_ATOL)


# ---------------------------------------------------------------- copies


def test_copy_semantics(human):
    pm = pin.buildModelFromUrdf(str(HUMAN_URDF), pin.JointModelFreeFlyer())
    q = human.q0.copy()
    robot = RobotModel.from_pinocchio(pm, anchor=q)
    com0, upper0 = robot.com(q), robot.upper.copy()
    anchor0 = robot.anchor_configuration()
    pm.upperPositionLimit[:] = 0.0
    pm.inertias[1].mass = 1000.0
    pm.jointPlacements[2].translation[:] = 5.0
    q_saved = q.copy()
    q[:] = 0.0
    np.testing.assert_array_equal(robot.upper, upper0)
    np.testing.assert_array_equal(robot.anchor_configuration(), anchor0)
    np.testing.assert_array_equal(robot.com(q_saved), com0)
    # returned arrays are copies, not the cached ones
    robot.com(q_saved)[:] = 7.0
    robot.com_jacobian(q_saved)[:] = 7.0
    np.testing.assert_array_equal(robot.com(q_saved), com0)
    assert not np.any(robot.com_jacobian(q_saved) == 7.0)
    # frames keep their own posture
    x = robot.check_posture(q_saved)
    fr = robot.frames(x)
    x0 = x.copy()
    x[:] = 0.3
    np.testing.assert_array_equal(fr.q, x0)
    np.testing.assert_array_equal(fr.com, com0)
    # a FrameTask keeps its own target
    T = robot.frame_pose(q_saved, "left_foot")
    task = FrameTask("left_foot", T)
    T[:3, 3] = 9.0
    assert np.all(task.target[:3, 3] != 9.0)


def test_frames_of_two_postures_do_not_mix(human):
    """RobotFrames share the model's data: interleaved reads stay each posture's own."""
    robot = human.model
    rng = np.random.default_rng(2)
    x, y = random_chart(rng, robot), random_chart(rng, robot)
    a, b = robot.frames(x), robot.frames(y)
    ja = a.com_jacobian.copy()
    jb = b.com_jacobian.copy()
    pa = a.placement(robot.frame_id("left_hand")).homogeneous
    pb = b.placement(robot.frame_id("left_hand")).homogeneous
    np.testing.assert_array_equal(ja, robot.com_jacobian(x))
    np.testing.assert_array_equal(jb, robot.com_jacobian(y))
    np.testing.assert_array_equal(pa, robot.frame_pose(x, "left_hand"))
    np.testing.assert_array_equal(pb, robot.frame_pose(y, "left_hand"))


# ---------------------------------------------------------------- errors


def test_bad_urdf_path(tmp_path, capfd):
    with pytest.raises(InvalidInputError, match="no such file"):
        RobotModel.from_urdf("/nonexistent/robot.urdf")
    text = tmp_path / "notes.urdf"
    text.write_text("not a robot", encoding="utf-8")
    with pytest.raises(InvalidInputError, match="a <robot> element"):
        RobotModel.from_urdf(text)
    with pytest.raises(InvalidInputError, match="path: expected a URDF file path"):
        RobotModel.from_urdf(5)  # type: ignore[arg-type]
    assert capfd.readouterr().err == ""  # refused before the C++ parser prints anything


def test_not_a_pinocchio_model():
    with pytest.raises(InvalidInputError, match="pinocchio.Model"):
        RobotModel("human.urdf")  # type: ignore[arg-type]


def test_unknown_frame_lists_names(human):
    with pytest.raises(UnknownNameError, match="left_foot") as info:
        human.model.frame_pose(human.q0, "left_sole_link")
    assert "left_sole_link" in str(info.value)
    with pytest.raises(UnknownNameError, match="right_hand"):
        FrameTask("no_such_frame", np.zeros(3)).validate(human.model)


def test_unknown_locked_joint():
    with pytest.raises(UnknownNameError, match="left_knee_Z"):
        RobotModel.from_urdf(str(HUMAN_URDF), locked_joints=["left_knee"])


def test_unknown_reference_frame(human):
    with pytest.raises(UnknownNameError, match="world-aligned"):
        human.model.frame_jacobian(human.q0, "left_foot", "world")


def test_non_unit_quaternion(human):
    q = human.q0.copy()
    q[3:7] *= 1.01
    with pytest.raises(InvalidInputError, match="quaternion"):
        human.model.com(q)
    with pytest.raises(InvalidInputError, match="anchor.*quaternion"):
        RobotModel(human.model.model, anchor=q)


def test_posture_outside_limits_names_the_joint(human):
    robot = human.model
    x = robot.check_posture(human.q0)
    x[robot.names.index("right_knee_Z")] = -0.2
    with pytest.raises(InvalidInputError, match="right_knee_Z"):
        robot.check_posture(x, "q0", within_limits=True)
    with pytest.raises(InvalidInputError, match="right_knee_Z"):
        qpcom.solve(robot, human.tasks, robot.configuration(x))


@pytest.mark.parametrize("size", [0, 5, 41, 44])
def test_wrong_sizes(human, size):
    robot = human.model
    with pytest.raises(InvalidInputError, match=r"shape \(43,\) or chart coordinates .*\(42,\)"):
        robot.check_posture(np.zeros(size))
    with pytest.raises(InvalidInputError, match="anchor"):
        RobotModel(robot.model, anchor=np.zeros(size))


def test_non_finite_and_bad_targets(human):
    robot = human.model
    x = np.zeros(robot.nv)
    x[3] = np.nan
    with pytest.raises(InvalidInputError, match="finite"):
        robot.check_posture(x)
    with pytest.raises(InvalidInputError, match="4x4"):
        FrameTask("left_foot", np.eye(3))
    bad = np.eye(4)
    bad[0, 1] = 0.1
    with pytest.raises(InvalidInputError, match="rotation"):
        FrameTask("left_foot", bad)
    with pytest.raises(InvalidInputError, match="goal"):
        CoMTask(np.zeros(3), axes="xy")
    with pytest.raises(InvalidInputError, match="axes='xy'"):
        qpcom.solve(robot, [*human.tasks[:2], CoMTask(np.zeros(2))], human.q0)


@pytest.mark.parametrize("seed", range(3))
def test_configuration_jacobians_are_pinocchios_tangent_ones(human, seed):
    """Given a configuration (nq,), the Jacobians are Pinocchio's, on the tangent space."""
    import pinocchio as pin

    robot = human.model
    q = robot.configuration(random_chart(np.random.default_rng(seed), robot))
    data = robot.model.createData()
    np.testing.assert_allclose(
        robot.com_jacobian(q), pin.jacobianCenterOfMass(robot.model, data, q), atol=EXACT_ATOL
    )
    fid = robot.model.getFrameId("left_foot")
    for name, rf in (("local", pin.LOCAL), ("world-aligned", pin.LOCAL_WORLD_ALIGNED)):
        np.testing.assert_allclose(
            robot.frame_jacobian(q, "left_foot", name),
            pin.computeFrameJacobian(robot.model, data, q, fid, rf),
            atol=EXACT_ATOL,
        )


def test_a_solve_from_a_turned_base_reanchors_its_chart(talos):
    robot = talos.model
    x = robot.check_posture(talos.q0)
    x[5] = 2.6  # yaw of the free flyer, 0.83 pi from the anchor's: near the chart's edge
    q = robot.configuration(x)
    assert robot.turn_from_anchor(q) == pytest.approx(2.6, abs=1e-12)
    turned = robot.reanchored(q)
    assert turned.turn_from_anchor(q) <= 1e-12 and turned.model is robot.model
    np.testing.assert_allclose(turned.com(q), robot.com(q), atol=EXACT_ATOL)
    np.testing.assert_array_equal(turned.lower, robot.lower)
    assert turned.names == robot.names
    tasks = [
        qpcom.TaskGroup(
            [FrameTask(f, robot.frame_pose(q, f)) for f in ("left_sole_link", "right_sole_link")]
        ),
        CoMTask(robot.com(q)[:2] + [0.1, 0.0], axes="xy"),
    ]
    a = qpcom.solve(robot, tasks, q)  # re-anchors at q
    b = qpcom.solve(turned, tasks, q)
    assert a.converged and b.converged and a.iterations == b.iterations
    np.testing.assert_allclose(a.q, b.q, atol=EXACT_ATOL)
    assert float(np.abs(a.errors[0]).max()) <= 1e-9


def test_a_turned_start_and_rest_mean_the_same_in_either_form(talos):
    """Chart coordinates given for the start or a rest posture survive re-anchoring."""
    robot = talos.model
    x = robot.check_posture(talos.q0)
    x[5] = 2.9  # the base turned 166° from the anchor: solve re-anchors
    q = robot.configuration(x)
    rest_x = x.copy()
    rest_x[5] += 0.05
    rest_q = robot.configuration(rest_x)
    held = [FrameTask(f, robot.frame_pose(q, f)) for f in ("left_sole_link", "right_sole_link")]
    com = CoMTask(robot.com(q)[:2] + [0.05, 0.0], axes="xy")
    runs = [
        qpcom.solve(robot, [*held, com, qpcom.PostureTask(rest, gain=0.5)], start, finish=None)
        for start, rest in ((q, rest_q), (x, rest_x), (x, rest_q), (q, rest_x))
    ]
    for r in runs[1:]:
        assert r.iterations == runs[0].iterations
        np.testing.assert_allclose(r.q, runs[0].q, atol=EXACT_ATOL)
    assert float(np.abs(runs[0].errors[0]).max()) <= 1e-9


def test_adversarial_inputs_get_typed_errors(talos):
    """Inputs an adversarial probe found untyped or silently accepted."""
    import copy
    import pickle

    import pinocchio as pin

    from qpcom.region.spatial import ground_reference, measure_ground, trace_ground

    urdf = robot_data_dir() / "talos_data" / "robots" / "talos_reduced.urdf"
    cases = [
        (lambda: trace_ground("talos"), "scenario: expected a standing Scenario"),
        (lambda: measure_ground([1, 2], talos), "points: expected the GroundPoints"),
        (lambda: ground_reference(talos, [[np.nan, 0.0]]), "goals: expected finite"),
        (lambda: ground_reference(talos, np.zeros((2, 3))), r"goals: expected .* \(k, 2\)"),
        (lambda: qpcom.scenario_from_urdf(urdf, 5), "held_frames: expected a list"),
        (lambda: RobotModel.from_urdf(urdf, True, locked_joints="head_1_joint"), "locked_joints"),
        (lambda: RobotModel.from_urdf(urdf, True, locked_joints=[3]), "locked_joints"),
        (
            lambda: RobotModel.from_urdf(urdf, True, locked_joints=["head_1_joint"] * 2),
            "locked_joints: expected distinct",
        ),
        (lambda: RobotModel.from_urdf(urdf, True, reference=np.zeros(39)), "reference: only used"),
        (
            lambda: RobotModel.from_urdf(
                urdf, True, locked_joints=["head_1_joint"], reference=np.full(39, np.nan)
            ),
            "reference: expected a finite configuration",
        ),
    ]
    for make, pattern in cases:
        with pytest.raises(InvalidInputError, match=pattern):
            make()
    m = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    m.lowerPositionLimit[7] = np.nan
    with pytest.raises(InvalidInputError, match="NaN position limit"):
        RobotModel(m)
    # a model pickles and deep-copies (multiprocessing, copies of a Scenario)
    robot = pickle.loads(pickle.dumps(talos.model))
    np.testing.assert_array_equal(robot.com(talos.q0), talos.model.com(talos.q0))
    assert copy.deepcopy(talos).model.nv == talos.model.nv


def test_mimic_joints_are_named(tmp_path):
    """A URDF mimic joint is read as an independent joint and says so (or is locked); a
    Pinocchio model with mimic joints is refused by name; a directory is not a file."""
    pin = pytest.importorskip("pinocchio")
    link = '<link name="{0}"><inertial><mass value="1"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    joint = (
        '<joint name="{0}" type="revolute"><parent link="{1}"/><child link="{2}"/>'
        '<origin xyz="0 0 0.5"/><axis xyz="0 1 0"/>'
        '<limit lower="-1" upper="1" effort="1" velocity="1"/>{3}</joint>'
    )
    urdf = tmp_path / "mimic.urdf"
    urdf.write_text(
        '<robot name="mimic">'
        + "".join(link.format(n) for n in ("base", "a", "b"))
        + joint.format("j1", "base", "a", "")
        + joint.format("j2", "a", "b", '<mimic joint="j1" multiplier="2.0"/>')
        + "</robot>"
    )
    with pytest.warns(QpcomWarning, match="mimic joints j2"):
        robot = RobotModel.from_urdf(urdf)
    assert robot.names == ("j1", "j2")
    with warnings.catch_warnings():
        warnings.simplefilter("error", QpcomWarning)
        assert RobotModel.from_urdf(urdf, locked_joints=["j2"]).names == ("j1",)
    with pytest.raises(InvalidInputError, match="mimic joints j2"):
        RobotModel.from_pinocchio(pin.buildModelFromUrdf(str(urdf), mimic=True))
    with pytest.raises(InvalidInputError, match="directory"):
        RobotModel.from_urdf(tmp_path)
