"""Exact second derivatives of the spatial tasks (issue 13 item 3): the analytic
curvature of CoMTask and FrameTask on a RobotModel, against central differences of the
exact chart Jacobians (the stencil the library used before, kept here as the oracle),
a Richardson extrapolation of them, and the planar closed form on planar URDFs."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

pytest.importorskip("pinocchio")

import qpcom  # noqa: E402
from qpcom.kinematics import com_hessian_contracted  # noqa: E402
from qpcom.robot import RobotModel  # noqa: E402
from qpcom.tasks import CoMTask, FrameTask, Task, TaskGroup  # noqa: E402
from qpcom.urdf import planar_urdf, tip_frame  # noqa: E402
from tests.conftest import random_posture, random_tree  # noqa: E402
from tests.tolerances import (  # noqa: E402
    EXACT_ATOL,
    HESSIAN_FD_ATOL,
    HESSIAN_FD_STEP,
    HESSIAN_RICHARDSON_ATOL,
    HESSIAN_RICHARDSON_STEP,
    HESSIAN_ROUGH_ATOL,
    HESSIAN_STENCIL_ATOL,
    HESSIAN_STENCIL_STEP,
)

SEEDS = st.integers(0, 2**32 - 1)


@pytest.fixture(scope="module")
def talos() -> qpcom.Scenario:
    return qpcom.scenario("talos-standing")


@pytest.fixture(scope="module")
def human() -> qpcom.Scenario:
    return qpcom.scenario("human-standing")


# ---------------------------------------------------------------- the oracles


def stencil(task: Task, robot: RobotModel, x: np.ndarray, r: np.ndarray, h) -> np.ndarray:
    """``∂(Jᵀ r)/∂x`` (n, n) by central differences of the exact chart Jacobian, steps ``h``."""
    steps = np.broadcast_to(h, x.shape)
    cols = []
    for i in range(x.shape[0]):
        xp, xm = x.copy(), x.copy()
        xp[i] += steps[i]
        xm[i] -= steps[i]
        dJ = task.jacobian(robot, robot.frames(xp)) - task.jacobian(robot, robot.frames(xm))
        cols.append(dJ.T @ r / (2.0 * steps[i]))
    return np.column_stack(cols)


def old_stencil(task: Task, robot: RobotModel, x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The library's former curvature: symmetrised central differences, ``1e-4 max(1, |x_i|)``."""
    G = stencil(task, robot, x, r, HESSIAN_STENCIL_STEP * np.maximum(1.0, np.abs(x)))
    return 0.5 * (G + G.T)


def richardson(task: Task, robot: RobotModel, x: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Sixth-order Richardson extrapolation of :func:`stencil`, symmetrised.

    Steps ``h, 2h, 4h`` with ``h = HESSIAN_RICHARDSON_STEP``: wide enough that the
    perturbed base and frame rotations stay clear of the angles (1e-4 to 3e-3 rad) where
    Pinocchio's ``Jexp6`` and ``Jlog6`` lose up to 2e-8 and 1e-5 (steps of 1e-3 and 5e-4 from the
    anchor's base land there: their extrapolation is off by up to 6e-10 at the start).
    """
    h = HESSIAN_RICHARDSON_STEP
    G1, G2, G4 = (stencil(task, robot, x, r, s * h) for s in (1.0, 2.0, 4.0))
    G = (64.0 * G1 - 20.0 * G2 + G4) / 45.0
    return 0.5 * (G + G.T)


def check_against_oracles(
    task: Task,
    robot: RobotModel,
    x: np.ndarray,
    r: Any,
    *,
    former: bool = True,
    atol: float = HESSIAN_RICHARDSON_ATOL,
) -> None:
    """Symmetric, within ``atol`` of :func:`richardson` and (``former``) as before."""
    H = np.asarray(task.curvature(robot, robot.frames(x), r))
    assert H.shape == (robot.nv, robot.nv)
    np.testing.assert_array_equal(H, H.T)
    ref = richardson(task, robot, x, r)
    scale = max(1.0, float(np.abs(ref).max()))
    np.testing.assert_allclose(H, ref, rtol=0, atol=atol * scale)
    if former:
        old = old_stencil(task, robot, x, r)
        np.testing.assert_allclose(H, old, rtol=0, atol=HESSIAN_STENCIL_ATOL * scale)


def turned_posture(rng: np.random.Generator, sc: qpcom.Scenario) -> np.ndarray:
    """Chart coordinates in the box, near the start, the free-flyer base moved and turned."""
    robot: Any = sc.model
    x = robot.check_posture(sc.q0) + rng.normal(0.0, 0.1, robot.nv)
    x[:3] += rng.uniform(-0.3, 0.3, 3)
    x[3:6] = rng.uniform(-0.8, 0.8, 3)  # the base's rotation from the anchor [rad]
    return np.clip(x, robot.lower, robot.upper)


def spatial_tasks(sc: qpcom.Scenario, rng: np.random.Generator, x: np.ndarray) -> list[Task]:
    """CoM on several axes, the first held frame's pose (target apart) and position."""
    robot: Any = sc.model
    frame = sc.tasks[0].frame
    away = np.clip(x + rng.normal(0.0, 0.2, robot.nv), robot.lower, robot.upper)
    target = robot.frame_pose(away, frame)
    return [
        CoMTask(np.zeros(2), axes="xy"),
        CoMTask(np.zeros(3)),
        CoMTask(np.zeros(1), axes="z"),
        FrameTask(frame, target),
        FrameTask(frame, sc.tasks[0].target),  # the scenario's own target
        FrameTask(frame, target[:3, 3]),
    ]


# ---------------------------------------------------------------- standing figures


@pytest.mark.parametrize("name", ["talos", "human"])
@pytest.mark.parametrize("seed", [None, 1, 2, 3])
def test_curvatures_match_the_jacobians_differences(request, name, seed):
    """Every spatial task, at the start (seed None) and turned postures, r random."""
    sc = request.getfixturevalue(name)
    robot = sc.model
    rng = np.random.default_rng(seed if seed is not None else 0)
    x = robot.check_posture(sc.q0) if seed is None else turned_posture(rng, sc)
    for task in spatial_tasks(sc, rng, x):
        m = task.jacobian(robot, robot.frames(x)).shape[0]
        check_against_oracles(task, robot, x, rng.normal(size=m))


@settings(max_examples=6, deadline=None)
@given(SEEDS)
def test_hand_pose_curvature_human(human, seed):
    """A frame far down a branch (the right hand), its target turned up to 2.5 rad."""
    robot = human.model
    rng = np.random.default_rng(seed)
    x = turned_posture(rng, human)
    away = np.clip(x + rng.normal(0.0, 0.4, robot.nv), robot.lower, robot.upper)
    task = FrameTask("right_hand", robot.frame_pose(away, "right_hand"))
    # below 2.5 rad: near log6's cut at π, Jlog6's rounding grows (both the oracle's and
    # the curvature's differences: 2e-11 at 3.1 rad)
    assume(np.linalg.norm(task.error(robot, robot.frames(x))[3:]) < 2.5)
    check_against_oracles(task, robot, x, rng.normal(size=6))


def test_group_curvature_is_the_members_sum(talos):
    """The soles as one level: the members' curvatures with r split by rows."""
    robot = talos.model
    rng = np.random.default_rng(4)
    x = turned_posture(rng, talos)
    group = TaskGroup(tuple(talos.tasks[:2]))
    r = rng.normal(size=12)
    fr = robot.frames(x)
    H = np.asarray(group.curvature(robot, fr, r))
    parts = [
        np.asarray(t.curvature(robot, fr, r[6 * i : 6 * i + 6])) for i, t in enumerate(group.tasks)
    ]
    np.testing.assert_allclose(H, parts[0] + parts[1], rtol=0, atol=EXACT_ATOL)
    check_against_oracles(group, robot, x, r)


def test_held_frame_curvature_from_values(human):
    """A frame exactly at its target (X = 1, every held level at convergence): the
    curvature equals the Hessian of -r·log6(M⁻¹M*) from its values alone."""
    robot = human.model
    rng = np.random.default_rng(9)
    x = turned_posture(rng, human)
    task = FrameTask("left_foot", robot.frame_pose(x, "left_foot"))
    assert np.abs(task.error(robot, robot.frames(x))).max() <= EXACT_ATOL
    r = rng.normal(size=6)
    H = np.asarray(task.curvature(robot, robot.frames(x), r))
    leg = [robot.names.index(f"left_{j}") for j in ("hip_Z", "hip_X", "hip_Y", "knee_Z")]
    idx = np.array(list(range(6)) + leg)

    def value(z_sub: np.ndarray) -> float:
        z = x.copy()
        z[idx] = z_sub
        return float(-r @ task.error(robot, robot.frames(z)))

    n, h = idx.shape[0], HESSIAN_FD_STEP
    E = np.eye(n) * h
    ref = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            ref[i, j] = (
                value(x[idx] + E[i] + E[j])
                - value(x[idx] + E[i] - E[j])
                - value(x[idx] - E[i] + E[j])
                + value(x[idx] - E[i] - E[j])
            ) / (4 * h * h)
    np.testing.assert_allclose(H[np.ix_(idx, idx)], ref, rtol=0, atol=HESSIAN_FD_ATOL)


def test_curvature_does_not_disturb_the_frames(talos):
    """Curvatures read the shared data; the frames' values and Jacobians stay as they were."""
    robot = talos.model
    x = turned_posture(np.random.default_rng(5), talos)
    fr = robot.frames(x)
    before = [t.jacobian(robot, fr).copy() for t in talos.tasks]
    other = robot.frames(np.zeros(robot.nv))
    assert other.com_jacobian.shape == (3, robot.nv)  # another posture takes the data
    for t in talos.tasks:
        t.curvature(robot, fr, np.ones(t.error(robot, fr).shape[0]))
    fresh = robot.frames(x)
    for t, J in zip(talos.tasks, before):
        np.testing.assert_array_equal(t.jacobian(robot, fr), J)
        np.testing.assert_array_equal(t.jacobian(robot, fresh), J)
    H1 = talos.tasks[2].curvature(robot, fr, np.ones(2))
    H2 = talos.tasks[2].curvature(robot, fresh, np.ones(2))
    np.testing.assert_array_equal(H1, H2)


# ---------------------------------------------------------------- planar URDFs (fixed base)


def planar_robot(tree: qpcom.PlanarTree, folder) -> tuple[RobotModel, np.ndarray]:
    path = folder / "planar.urdf"
    path.write_text(planar_urdf(tree))
    robot = RobotModel.from_urdf(str(path))
    return robot, np.array([robot.names.index(n) for n in tree.names])


@settings(max_examples=20, deadline=None)
@given(SEEDS, st.integers(1, 9))
def test_planar_urdf_com_hessian_is_the_planar_closed_form(tmp_path_factory, seed, n):
    """Fixed base, revolute and continuous joints about z: the CoM's curvature equals
    the planar model's ``com_hessian_contracted`` (no differences anywhere)."""
    rng = np.random.default_rng(seed)
    tree = random_tree(rng, n)
    robot, perm = planar_robot(tree, tmp_path_factory.mktemp("urdf"))
    q = random_posture(rng, tree)
    free = np.isinf(tree.lower) & np.isinf(tree.upper)
    x = np.zeros(robot.nv)
    x[perm] = np.where(free, (q + np.pi) % (2 * np.pi) - np.pi, q)
    r = rng.normal(size=2)
    H = np.asarray(CoMTask(np.zeros(2), axes="xy").curvature(robot, robot.frames(x), r))
    planar = com_hessian_contracted(tree, tree.frames(q), r)
    np.testing.assert_allclose(H[np.ix_(perm, perm)], planar, rtol=0, atol=EXACT_ATOL)
    # the tip: pose and position forms against the oracles
    tip = tip_frame(tree)
    # the target tilted 0.5 rad out of the plane: the pose error's rotation stays at 0.5
    # rad or more, and the oracle's steps clear of the angles where Pinocchio's Jlog6 is
    # rough (1e-4 to 3e-3 rad: up to 9e-6 off there)
    away = robot.frame_pose(x + rng.normal(0.0, 0.3, robot.nv), tip)
    c, s = np.cos(0.5), np.sin(0.5)
    away[:3, :3] = away[:3, :3] @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    for task in (FrameTask(tip, away), FrameTask(tip, away[:3, 3])):
        m = task.jacobian(robot, robot.frames(x)).shape[0]
        # the former stencil's truncation grows with these chains' angles (steps up to
        # 3e-4): 2e-8 off, so only the extrapolation judges here
        check_against_oracles(task, robot, x, rng.normal(size=m), former=False)


def test_pose_terms_kept_per_target(human):
    """The relative pose a RobotFrames keeps is per frame and target: two targets at one
    posture give each its own error, Jacobian and curvature (as on fresh frames)."""
    robot = human.model
    rng = np.random.default_rng(10)
    x = turned_posture(rng, human)
    targets = [robot.frame_pose(turned_posture(rng, human), "left_foot") for _ in range(2)]
    tasks = [FrameTask("left_foot", t) for t in targets] + [FrameTask("right_foot", targets[0])]
    fr = robot.frames(x)
    r = rng.normal(size=6)
    shared = [(t.error(robot, fr), t.jacobian(robot, fr), t.curvature(robot, fr, r)) for t in tasks]
    for t, values in zip(tasks, shared):
        fresh = robot.frames(x)
        alone = (t.error(robot, fresh), t.jacobian(robot, fresh), t.curvature(robot, fresh, r))
        for a, b in zip(values, alone):
            np.testing.assert_array_equal(a, b)
    assert np.abs(shared[0][0] - shared[1][0]).max() > 1e-3


# ---------------------------------------------------------------- other joint types


def joint_chain(kinds: list, seed: int) -> RobotModel:
    """A chain of the given Pinocchio joints, random placements and inertias, a tip frame."""
    pin = pytest.importorskip("pinocchio")
    rng = np.random.default_rng(seed)
    m = pin.Model()
    parent = 0
    for i, joint in enumerate(kinds):
        place = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.3)
        parent = m.addJoint(parent, joint, place, f"j{i}")
        inertia = pin.Inertia(
            rng.uniform(0.5, 2.0), rng.normal(size=3) * 0.1, np.diag(rng.uniform(0.01, 0.1, 3))
        )
        m.appendBodyToJoint(parent, inertia, pin.SE3.Identity())
    tip = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.3)
    m.addFrame(pin.Frame("tip", parent, tip, pin.FrameType.OP_FRAME))
    return RobotModel(m)


JOINT_CHAINS = {
    "planar": ("Planar", "RX"),
    "spherical": ("RY", "Spherical", "RZ"),
    "free-flyer-translation": ("FreeFlyer", "Translation", "RX"),
    "helical-continuous": ("HX", "HelicalUnaligned", "RUBZ"),
    "prismatic": ("PX", "PrismaticUnaligned", "RevoluteUnaligned"),
}


def make_joint(pin: Any, kind: str) -> Any:
    axis = np.array([0.0, 0.6, 0.8])
    if kind in ("HX",):
        return pin.JointModelHX(0.3)
    if kind == "HelicalUnaligned":
        return pin.JointModelHelicalUnaligned(axis, 0.2)
    if kind in ("PrismaticUnaligned", "RevoluteUnaligned"):
        return getattr(pin, f"JointModel{kind}")(axis)
    return getattr(pin, f"JointModel{kind}")()


@pytest.mark.parametrize("chain", sorted(JOINT_CHAINS))
def test_other_joints_curvatures(chain):
    """Planar, spherical, translation, helical, prismatic and continuous joints: the same
    analytic curvatures (their integrate is their subgroup's exponential)."""
    pin = pytest.importorskip("pinocchio")
    robot = joint_chain([make_joint(pin, k) for k in JOINT_CHAINS[chain]], seed=len(chain))
    assert robot.analytic_curvature
    rng = np.random.default_rng(7)
    x = np.clip(rng.uniform(-0.7, 0.7, robot.nv), robot.lower, robot.upper)
    away = robot.frame_pose(x + rng.normal(0.0, 0.4, robot.nv), "tip")
    for task in (CoMTask(np.zeros(3)), FrameTask("tip", away), FrameTask("tip", away[:3, 3])):
        m = task.jacobian(robot, robot.frames(x)).shape[0]
        check_against_oracles(task, robot, x, rng.normal(size=m), former=False)


@pytest.mark.parametrize("kind", ["SphericalZYX", "Universal"])
def test_joints_without_analytic_curvature(kind):
    """A joint whose motion subspace turns with its own coordinates: no curvature (None),
    and a solve still runs (the finish without its second-order step)."""
    pin = pytest.importorskip("pinocchio")
    joint = (
        pin.JointModelUniversal(np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
        if kind == "Universal"
        else pin.JointModelSphericalZYX()
    )
    robot = joint_chain([pin.JointModelRX(), joint, pin.JointModelRY()], seed=3)
    assert not robot.analytic_curvature
    fr = robot.frames(np.full(robot.nv, 0.2))
    tasks = [CoMTask(np.zeros(3)), FrameTask("tip", robot.frame_pose(fr.q, "tip"))]
    for task in tasks:
        assert task.curvature(robot, fr, np.ones(task.error(robot, fr).shape[0])) is None
    goal = robot.com(fr.q) + 0.05
    result = qpcom.solve(robot, [CoMTask(goal)], fr.q, max_iters=20)
    assert np.all(np.isfinite(result.q))


# ---------------------------------------------------------------- Pinocchio's own Hessians


def kinematic_hessian(pin: Any, robot: RobotModel, joint: int) -> np.ndarray:
    """``H[:, k, l] = ∂J_k/∂q_l`` (6, nv, nv), Pinocchio's WORLD kinematic Hessian of ``joint``.

    Pinocchio 4.1's binding returns the tensor with C strides over column-major memory
    (indexed as returned, the entries are scrambled): the values are read in memory
    order, column-major.
    """
    raw = np.asarray(pin.getJointKinematicHessian(robot.model, robot.data, joint, pin.WORLD))
    return raw.ravel(order="K").reshape(raw.shape, order="F")


def test_com_curvature_is_pinocchios_kinematic_hessians():
    """Fixed-base Talos (chart = joint angles): the CoM's curvature equals the product
    rule over Pinocchio's joint kinematic Hessians, body by body (the independent route:
    Σ_i m_i r·(H_v + H_ω × p_i + ω_k × J_p,l) / M)."""
    pin = pytest.importorskip("pinocchio")
    from qpcom.scenarios import robot_data_dir

    urdf = robot_data_dir() / "talos_data" / "robots" / "talos_reduced.urdf"
    robot = RobotModel.from_urdf(str(urdf))
    rng = np.random.default_rng(11)
    x = np.clip(rng.uniform(-0.5, 0.5, robot.nv), robot.lower, robot.upper)
    r = rng.normal(size=3)
    H = np.asarray(CoMTask(np.zeros(3)).curvature(robot, robot.frames(x), r))
    m, data = robot.model, robot.data
    pin.computeJointJacobians(m, data, x)
    pin.computeJointKinematicHessians(m, data, x)
    robot._holder = None  # the test used the model's data
    ref = np.zeros((robot.nv, robot.nv))
    for j in range(1, m.njoints):
        mass = m.inertias[j].mass
        p = data.oMi[j].act(m.inertias[j].lever)  # the body's CoM [m], world
        Jw = np.asarray(pin.getJointJacobian(m, data, j, pin.WORLD))
        Jp = Jw[:3] + np.cross(Jw[3:].T, p).T  # J_p,k = v_k + ω_k × p
        Hk = kinematic_hessian(pin, robot, j)
        # r·(H_v[:, k, l] + H_ω[:, k, l] × p + ω_k × J_p,l)
        term = np.einsum("d,dkl->kl", r, Hk[:3]) + np.einsum("d,dkl->kl", np.cross(p, r), Hk[3:])
        term += Jw[3:].T @ (np.cross(Jp.T, r).T)
        ref += mass * term
    ref /= robot.total_mass
    np.testing.assert_allclose(H, 0.5 * (ref + ref.T), rtol=0, atol=EXACT_ATOL)


# ---------------------------------------------------------------- Pinocchio's rough angles


def wide_derivative(f, x: np.ndarray) -> np.ndarray:
    """Jacobian (m, n) of ``f`` by :func:`richardson`'s sixth-order extrapolation."""
    h = HESSIAN_RICHARDSON_STEP
    cols = []
    for e in np.eye(x.shape[0]):

        def D(s: float, e: np.ndarray = e) -> np.ndarray:
            return np.asarray(f(x + s * e)) - np.asarray(f(x - s * e))

        cols.append((32.0 * D(h) - 5.0 * D(2 * h) + D(4 * h) / 8.0) / (45.0 * h))
    return np.column_stack(cols)


@pytest.mark.parametrize("angle", [2e-4, 1e-3, 3e-3])
def test_jacobians_and_curvatures_at_rough_angles(talos, angle):
    """The base turned ``angle`` from the anchor and a sole's target turned ``angle``
    from it, 0.6 m away: where Pinocchio 4.1's Jexp6 and Jlog6 lose up to 6e-6, the
    chart's and the pose error's Jacobians and their curvatures stay exact."""
    pin = pytest.importorskip("pinocchio")
    robot = talos.model
    rng = np.random.default_rng(12)
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    x = robot.check_posture(talos.q0).copy()
    x[:3] += (0.3, -0.2, 0.1)
    x[3:6] = angle * axis
    frame = talos.tasks[0].frame
    target = robot.frame_pose(x, frame)
    target[:3, :3] = target[:3, :3] @ pin.exp3(angle * axis)
    target[:3, 3] += (0.5, 0.3, -0.2)
    pose = FrameTask(frame, target)
    com = CoMTask(np.zeros(3))
    J = robot.com_jacobian(x)
    np.testing.assert_allclose(
        J, wide_derivative(robot.com, x), rtol=0, atol=HESSIAN_RICHARDSON_ATOL
    )
    Jp = pose.jacobian(robot, robot.frames(x))
    ref = -wide_derivative(lambda z: pose.error(robot, robot.frames(z)), x)
    np.testing.assert_allclose(Jp, ref, rtol=0, atol=HESSIAN_RICHARDSON_ATOL)
    for task in (com, pose):
        m = task.jacobian(robot, robot.frames(x)).shape[0]
        r = rng.normal(size=m)
        check_against_oracles(task, robot, x, r, former=False, atol=HESSIAN_ROUGH_ATOL)
