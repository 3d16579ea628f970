"""The paper's scenarios as named constructors, and the same from user parameters.

All are planar chains with the base joint at the origin, the zero posture stretched along
+x, uniform rods (SPEC section 4). Angles below are in degrees where noted; the models
themselves use radians.

========================  =======  ==========================================================
name                      paper    figure
========================  =======  ==========================================================
``two-link``              Fig. 5   L=(1,1), m=(1,1), θ1 ∈ [90°,180°], θ2 free; tip to (1.8, 0.3)
``arm3``                  Fig. 6   L=(1,1,1), m=(1,1,1) + 3 at the tip; ±20°, ±40°, ±80°
``arm20``                 Fig. 7   20 × L=0.05, m=0.05, ±10° each
``arm20-fixed-end``       Fig. 8   as arm20 with ±15°; tip held (first), CoM (second),
                                   start (-10°x5, +10°x10, -10°x5): see FIXED_END_Q0_DEG
``chain16``               Fig. 2   16 × L=1/16, m=1/16, ±30° each; CoM through goals
========================  =======  ==========================================================

Standing figures in 3-D (SPEC section 8; need the ``robots`` extra): the support frames
are held first (a 6-D :class:`~qpcom.tasks.FrameTask` each at its start pose; with
``one_level=True`` a :class:`~qpcom.tasks.TaskGroup`, SPEC 8's 12-row level), the CoM's
ground projection (``CoMTask(goal, axes="xy")``) second, on a free-flyer
base. The world's z axis is up.

========================  ===================================================================
name                      figure
========================  ===================================================================
``talos-standing``        PAL Robotics' Talos (``example-robot-data``'s ``talos_reduced``,
                          32 joints), ``half_sitting`` posture of its SRDF, soles held
``human-standing``        Gepetto's human model (``human_description/robots/human.urdf``,
                          36 joints, 74.7 kg), knees bent 20°, feet flat on z = 0, the
                          ``left_foot`` and ``right_foot`` frames held
========================  ===================================================================

The URDFs come from the ``example-robot-data`` package, read in place, never shipped:

========================  ========================================  ==========================
robot                     licence                                   author
========================  ========================================  ==========================
Talos                     CC BY-NC-ND 3.0 (no modified copies)      PAL Robotics
human                     BSD-2-Clause                              Gepetto team (LAAS-CNRS)
========================  ========================================  ==========================

:func:`scenario_from_urdf` builds the same from a user's file.
"""

from __future__ import annotations

import sys
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpcom.errors import InvalidInputError, OptionalDependencyError, QpcomWarning, UnknownNameError
from qpcom.methods.pseudoinverse import DEFAULT_RANK_TOL, null_basis
from qpcom.model import PlanarChain, PlanarTree
from qpcom.robot import RobotModel, load_pinocchio
from qpcom.tasks import CoMTask, EffectorTask, FrameTask, Task, TaskGroup, check_tasks

__all__ = [
    "Scenario",
    "scenario",
    "SCENARIOS",
    "PLANAR_SCENARIOS",
    "STANDING_SCENARIOS",
    "custom_scenario",
    "chain_scenario",
    "arm20_fixed_end",
    "FIXED_END_Q0_DEG",
    "SPEC_FIXED_END_Q0_DEG",
    "robot_data_dir",
    "scenario_from_urdf",
    "talos_standing",
    "human_standing",
    "STANDING_SOLVE_OPTIONS",
]


@dataclass
class Scenario:
    """A model, its start posture and its task stack.

    Attributes
    ----------
    name : registry name.
    model : the articulated figure.
    q0 : (n,) start posture [rad]; for a :class:`~qpcom.robot.RobotModel`, the start
        configuration (nq,).
    tasks : priority stack; the CoM task (if any) is the one border tracing moves.
    description : one line, with the paper's figure.
    goals : (k, 2) successive goals for scenarios that have them (``chain16``).
    solve_options : keyword defaults for :func:`qpcom.solve` suited to the scenario.
    """

    name: str
    model: PlanarTree | RobotModel
    q0: np.ndarray
    tasks: list
    description: str = ""
    goals: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    solve_options: dict = field(default_factory=dict)

    @property
    def com_level(self) -> int:
        """Index of the CoM task in :attr:`tasks`, or -1."""
        for i, t in enumerate(self.tasks):
            if isinstance(t, CoMTask):
                return i
        return -1

    def with_com_goal(self, goal) -> list[Task]:
        """Return the task stack with the CoM goal moved to ``goal``."""
        k = self.com_level
        if k < 0:
            raise UnknownNameError("task kind", "com", [t.kind for t in self.tasks])
        tasks = list(self.tasks)
        tasks[k] = tasks[k].retarget(goal)
        return tasks


def custom_scenario(
    model: PlanarTree, q0=None, tasks=None, name: str = "custom", description: str = ""
) -> Scenario:
    """Build a scenario from any model.

    The start posture defaults to zero clipped into the limits, the tasks to a CoM task
    at the start CoM.
    """
    q = (
        model.clip(np.zeros(model.n))
        if q0 is None
        else model.check_posture(q0, "q0", within_limits=True)
    )
    if tasks is None:
        tasks = [CoMTask(model.com(q))]
    check_tasks(model, tasks)
    return Scenario(name, model, np.array(q, dtype=float), list(tasks), description)


def chain_scenario(
    lengths,
    masses,
    lower_deg,
    upper_deg,
    *,
    tip_mass: float = 0.0,
    q0_deg=None,
    tasks=None,
    name: str = "chain",
    description: str = "",
) -> Scenario:
    """Build a chain scenario from user parameters, limits and start posture in degrees."""
    model = PlanarChain(
        lengths, masses, np.radians(lower_deg), np.radians(upper_deg), tip_mass=tip_mass
    )
    q0 = None if q0_deg is None else np.radians(np.asarray(q0_deg, dtype=float))
    return custom_scenario(model, q0, tasks, name, description)


def _uniform(n: int, limit_deg: float, total: float = 1.0) -> tuple:
    L = np.full(n, total / n)
    return L, L.copy(), np.full(n, -limit_deg), np.full(n, limit_deg)


def _two_link() -> Scenario:
    sc = chain_scenario(
        [1.0, 1.0],
        [1.0, 1.0],
        [90.0, -np.inf],
        [180.0, np.inf],
        q0_deg=[135.0, -90.0],
        name="two-link",
        description="Fig. 5: 2 dofs, θ1 ∈ [90°, 180°], effector to an unreachable target",
    )
    sc.tasks = [EffectorTask(np.array([1.8, 0.3]))]
    return sc


def _arm3() -> Scenario:
    return chain_scenario(
        [1.0, 1.0, 1.0],
        [1.0, 1.0, 1.0],
        [-20.0, -40.0, -80.0],
        [20.0, 40.0, 80.0],
        tip_mass=3.0,
        name="arm3",
        description="Fig. 6: 3 dofs, ±20°/±40°/±80°, mass 3 at the tip; CoM border",
    )


def _arm20() -> Scenario:
    L, m, lo, hi = _uniform(20, 10.0)
    return chain_scenario(
        L, m, lo, hi, name="arm20", description="Fig. 7: 20 dofs, ±10° each; CoM border"
    )


SPEC_FIXED_END_Q0_DEG = np.r_[np.full(10, 10.0), np.full(10, -10.0)]
"""SPEC section 4's default start of ``arm20-fixed-end`` (first ten +10°, last ten -10°)."""

FIXED_END_Q0_DEG = np.r_[np.full(5, -10.0), np.full(10, 10.0), np.full(5, -10.0)]
"""The documented better start of ``arm20-fixed-end`` (SPEC section 4 allows one).

From the SPEC's doubly curved start the region of CoM positions with the tip held is one
piece shaped like a club (two lobes with a kink, no waist). From (-10° x5, +10° x10,
-10° x5) the tip sits on the x axis at (0.876, 0), the region is mirror-symmetric about
it and is the paper's eight: two lobes 0.060 wide joined by a 0.027 waist at y = 0 (row
widths of the raster of ``reference_region(scenario("arm20-fixed-end"))``, resolution 200). ``arm20_fixed_end(SPEC_FIXED_END_Q0_DEG)``
builds the SPEC's version.
"""


def arm20_fixed_end(q0_deg=FIXED_END_Q0_DEG) -> Scenario:
    """Build the paper's Fig. 8: ``arm20`` with ±15° limits and the tip held.

    The tip is held at its start position (first priority) while the CoM moves
    (second), from the start posture ``q0_deg`` [deg].
    """
    L, m, lo, hi = _uniform(20, 15.0)
    model = PlanarChain(L, m, np.radians(lo), np.radians(hi))
    q0 = model.check_posture(np.radians(np.asarray(q0_deg, dtype=float)), "q0_deg")
    sc = custom_scenario(
        model,
        q0,
        [EffectorTask(model.effector(q0)), CoMTask(model.com(q0))],
        name="arm20-fixed-end",
        description="Fig. 8: 20 dofs, ±15° each; tip held (first priority), CoM border (second)",
    )
    # CoM steps small against the arm: the held tip's second-order drift per step stays
    # small. (A joint step bound as well makes the pseudo-inverse methods clip or freeze
    # joints, which moves the tip, and they then stall after one step.)
    sc.solve_options = {"max_step": 0.01}
    return sc


def _chain16() -> Scenario:
    L, m, lo, hi = _uniform(16, 30.0)
    sc = chain_scenario(
        L,
        m,
        lo,
        hi,
        name="chain16",
        description="Fig. 2: 16 dofs, ±30° each; CoM through successive goals",
    )
    sc.goals = np.array([[0.30, 0.25], [0.05, 0.35], [-0.15, 0.10]])
    return sc


ROBOT_DATA = Path("cmeel.prefix") / "share" / "example-robot-data" / "robots"
"""Where the ``example-robot-data`` wheel puts its robots, under a ``site-packages``."""

STANDING_SOLVE_OPTIONS: dict[str, Any] = {"max_step": 0.02, "max_iters": 500}
"""Solve defaults of a standing scenario: CoM steps of 2 cm (small against a leg)."""


def robot_data_dir() -> Path:
    """Return the folder of ``example-robot-data``'s robots.

    Raises
    ------
    OptionalDependencyError
        The package is not installed (``pip install "qpcom[robots]"``).
    """
    for entry in sys.path:
        candidate = Path(entry) / ROBOT_DATA
        if candidate.is_dir():
            return candidate
    raise OptionalDependencyError(
        "example-robot-data is needed for the standing scenarios: pip install 'qpcom[robots]'"
    )


def scenario_from_urdf(
    path: str | Path,
    held_frames: Sequence[str],
    q0: Any = None,
    *,
    floating_base: bool = True,
    locked_joints: Sequence[str] = (),
    name: str = "urdf",
    description: str = "",
    solve_options: dict | None = None,
    one_level: bool = False,
    hold: str = "pose",
) -> Scenario:
    """Build a standing scenario from a URDF file and the frames it stands on.

    Parameters
    ----------
    path : str or Path
        The URDF file.
    held_frames : sequence of str
        Frames held at their start pose, first (feet, hands).
    q0 : (nq,) array-like, optional
        Start configuration (default neutral), inside the joint limits.
    floating_base : bool
        Give the figure a free-flyer base (a standing figure; default).
    locked_joints : sequence of str
        Joints locked at their value in ``q0`` (a reduced model).
    name, description : str
        For reports.
    solve_options : dict, optional
        Solve defaults (default :data:`STANDING_SOLVE_OPTIONS`).

    one_level : bool
        Hold the frames as one priority level (a :class:`~qpcom.tasks.TaskGroup`, 6 rows
        a frame: SPEC 8's 12-row first level for two feet) instead of one level each. At a
        start where every frame is held both give the same points.
    hold : {"pose", "position"}
        Hold each frame's whole pose (6 rows: a sole, a hand), or only its origin
        (3 rows: a point foot, as on quadrupeds with three-joint legs).

    Returns
    -------
    Scenario
        Tasks: one :class:`FrameTask` per held frame (its start pose or position), then
        the CoM on ``x, y`` (``CoMTask(goal, axes="xy")``).

    Raises
    ------
    InvalidInputError
        ``held_frames`` not a list of distinct names or naming a frame fixed to the world,
        a bad ``q0``, a start outside the limits.
    UnknownNameError
        an unknown frame, locked joint or ``hold``.

    Warns
    -----
    QpcomWarning
        The held frames leave the CoM no freedom: at least as many held rows as
        coordinates, or a CoM ground Jacobian that vanishes on the null space of the held
        rows at the start. Holding positions instead of poses (``hold="position"``) may
        free it.
    """
    if hold not in HOLDS:
        raise UnknownNameError("hold", hold, HOLDS)
    pin = load_pinocchio()
    if (
        isinstance(held_frames, str)
        or not isinstance(held_frames, Sequence)
        or not held_frames
        or not all(isinstance(f, str) for f in held_frames)
    ):
        raise InvalidInputError(f"held_frames: expected a list of frame names, got {held_frames!r}")
    full = RobotModel.from_urdf(str(path), floating_base)
    start = full.configuration(
        full.check_posture(pin.neutral(full.model) if q0 is None else q0, "q0")
    )
    if locked_joints:
        reduced = RobotModel.from_urdf(
            str(path), floating_base, locked_joints=locked_joints, reference=start
        )
        keep = _kept_configuration(pin, full.model, reduced.model, start)
        robot = RobotModel(reduced.model, anchor=keep, name=name)
        start = keep
    else:
        robot = RobotModel(full.model, anchor=start, name=name)
    robot.check_posture(start, "q0", within_limits=True)
    twice = sorted({f for f in held_frames if list(held_frames).count(f) > 1})
    if twice:
        raise InvalidInputError(
            f"held_frames: expected distinct frames, got {twice} more than once"
        )
    for f in held_frames:
        if robot.model.frames[robot.frame_id(f)].parentJoint == 0:
            raise InvalidInputError(
                f"held_frames: {f!r} is fixed to the world (no joint moves it): holding it "
                "holds nothing"
            )
    held: list[Task] = [
        FrameTask(
            f, robot.frame_pose(start, f) if hold == "pose" else robot.frame_pose(start, f)[:3, 3]
        )
        for f in held_frames
    ]
    com = CoMTask(robot.com(start)[:2], axes="xy")
    tasks: list[Task] = [TaskGroup(tuple(held)), com] if one_level else [*held, com]
    check_tasks(robot, tasks)
    _warn_if_frozen(robot, start, held, com, held_frames, hold)
    return Scenario(
        name,
        robot,
        start,
        tasks,
        description or f"{Path(path).name}: {', '.join(held_frames)} held, CoM on the ground",
        solve_options=dict(STANDING_SOLVE_OPTIONS if solve_options is None else solve_options),
    )


HOLDS = ("pose", "position")
"""What :func:`scenario_from_urdf` holds of each held frame."""
FROZEN_RTOL = 1e-9
"""The CoM counts as frozen by the held frames where its ground Jacobian on their null space
is at most this fraction of its norm."""


def _warn_if_frozen(
    robot: RobotModel,
    start: np.ndarray,
    held: list[Task],
    com: CoMTask,
    frames: Sequence[str],
    hold: str,
) -> None:
    """Warn (:class:`QpcomWarning`) where the held frames leave the CoM no freedom.

    That is: at least as many held rows as coordinates (the held frames fix the figure,
    but at degenerate postures), or a CoM ground Jacobian that vanishes on the null space
    of the held rows at ``start``.
    """
    fr = robot.frames(robot.check_posture(start))
    A = np.vstack([t.jacobian(robot, fr) for t in held])
    Jc = com.jacobian(robot, fr)
    Z = null_basis(A, DEFAULT_RANK_TOL)
    free = float(np.abs(Jc @ Z).max(initial=0.0))
    if A.shape[0] >= robot.nv or free <= FROZEN_RTOL * max(float(np.abs(Jc).max()), 1e-300):
        warnings.warn(
            f"held_frames: holding the {hold} of {', '.join(frames)} ({A.shape[0]} rows on "
            f"{robot.nv} coordinates) leaves the CoM no freedom: the goals end where they "
            "start"
            + ("; hold='position' holds only the frames' origins" if hold == "pose" else ""),
            QpcomWarning,
            stacklevel=3,
        )


def _kept_configuration(pin: Any, full: Any, reduced: Any, q: np.ndarray) -> np.ndarray:
    """Return the entries of the full configuration ``q`` for the joints ``reduced`` keeps."""
    out = np.asarray(pin.neutral(reduced), dtype=float)
    for j in range(1, reduced.njoints):
        jr = reduced.joints[j]
        jf = full.joints[full.getJointId(reduced.names[j])]
        out[jr.idx_q : jr.idx_q + jr.nq] = q[jf.idx_q : jf.idx_q + jf.nq]
    return out


def talos_standing() -> Scenario:
    """Build ``talos-standing``: Talos in ``half_sitting``, both soles held, CoM on x, y."""
    pin = load_pinocchio()
    root = robot_data_dir() / "talos_data"
    urdf = root / "robots" / "talos_reduced.urdf"
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    pin.loadReferenceConfigurations(model, str(root / "srdf" / "talos.srdf"), False)
    q0 = np.array(model.referenceConfigurations["half_sitting"], dtype=float)
    return scenario_from_urdf(
        urdf,
        ["left_sole_link", "right_sole_link"],
        q0,
        name="talos-standing",
        description="Talos (32 joints) in half_sitting: both soles held, CoM on the ground",
    )


HUMAN_FEET = ("left_foot", "right_foot")
"""The human's held frames: the URDF's foot links (origin at the ankle joints)."""


HUMAN_SOLE_DEPTH = 0.0765
"""Height of the human model's ankle frames above its soles [m].

The lowest vertex of ``foot_mesh.STL`` at the URDF's scale (0.0067) lies 0.0765 m below
the ``left_foot``/``right_foot`` frame origin; the sole is flat there (heel to toe).
"""

HUMAN_STANDING_DEG: dict[str, float] = {
    "hip_Z": 10.0,
    "knee_Z": 20.0,
    "ankle_Z": 10.0,
    "elbow_Z": 15.0,
}
"""The human's standing posture: flexions [deg] of both sides, every other joint 0.

Hip, knee and ankle flex about the model's lateral axis; ``ankle = knee - hip`` keeps the
feet flat (the pelvis upright), and the knees and elbows are bent off their zero limits.
"""

HUMAN_BASE_ROTATION = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rotation of the human's base (90° about x): the model's axes are ISB's (x forward,
y up, z right); the world's are x forward, y left, z up."""


def human_standing_configuration(model: Any) -> np.ndarray:
    """Return the standing configuration (nq,) of the human model with a free-flyer base.

    The joints of :data:`HUMAN_STANDING_DEG` flexed on both sides, the base turned by
    :data:`HUMAN_BASE_ROTATION` and raised so that both soles rest on ``z = 0``
    (:data:`HUMAN_SOLE_DEPTH` below the ankle frames).
    """
    pin = load_pinocchio()
    q = np.asarray(pin.neutral(model), dtype=float)
    for side in ("left", "right"):
        for joint, deg in HUMAN_STANDING_DEG.items():
            jm = model.joints[model.getJointId(f"{side}_{joint}")]
            q[jm.idx_q] = np.radians(deg)
    q[3:7] = pin.Quaternion(HUMAN_BASE_ROTATION).coeffs()
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    ankle = min(float(data.oMf[model.getFrameId(f)].translation[2]) for f in HUMAN_FEET)
    q[2] = HUMAN_SOLE_DEPTH - ankle
    return q


def human_standing() -> Scenario:
    """Build ``human-standing``: the human model standing, both feet held, CoM on x, y."""
    pin = load_pinocchio()
    urdf = robot_data_dir() / "human_description" / "robots" / "human.urdf"
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    return scenario_from_urdf(
        urdf,
        list(HUMAN_FEET),
        human_standing_configuration(model),
        name="human-standing",
        description="human model (36 joints), knees bent 20°: both feet held, CoM on the ground",
    )


PLANAR_SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "two-link": _two_link,
    "arm3": _arm3,
    "arm20": _arm20,
    "arm20-fixed-end": arm20_fixed_end,
    "chain16": _chain16,
}
"""The paper's planar scenarios (what ``qpcom compare`` runs by default)."""

STANDING_SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "talos-standing": talos_standing,
    "human-standing": human_standing,
}
"""The standing figures in 3-D (need the ``robots`` extra)."""

SCENARIOS: dict[str, Callable[[], Scenario]] = {**PLANAR_SCENARIOS, **STANDING_SCENARIOS}
"""Every named scenario, planar then standing."""


def scenario(name: str) -> Scenario:
    """Build a named scenario (a fresh copy every call)."""
    if not isinstance(name, str):
        raise UnknownNameError("scenario", name, list(SCENARIOS))
    try:
        return SCENARIOS[name]()
    except KeyError:
        raise UnknownNameError("scenario", name, list(SCENARIOS)) from None
