"""Tasks: each knows its error and its Jacobian, read the same way by every method.

A list of tasks is a priority stack, first = highest. For a task with current value
``x(q)`` and target ``x*``, :meth:`Task.evaluate` returns the *error* ``e = x* - x(q)``
(the desired displacement ``Δx`` of paper eq. 8, before the step clamp) and the Jacobian
``J = dx/dq``. Every method minimises ``½|e|²`` level by level; the gradient of that is
``-Jᵀ e``.

The same task objects serve planar figures (:class:`~qpcom.model.PlanarTree`) and spatial
ones (:class:`~qpcom.robot.RobotModel`, in chart coordinates): :class:`CoMTask`,
:class:`PostureTask` on both, :class:`FrameTask` on spatial figures,
:class:`EffectorTask` and :class:`OrientationTask` on planar ones.

:class:`PostureTask` is the joint-space secondary task ``Δz`` of eq. (8): its Jacobian is
the identity and it is always solved last, in the null space of all other levels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.kinematics import (
    Frames,
    com_hessian_contracted,
    effector_hessian_contracted,
    effector_jacobian,
    effector_point,
)
from qpcom.model import PlanarTree
from qpcom.robot import RobotFrames, RobotModel
from qpcom.validation import (
    as_float_array,
    check_coordinates,
    check_finite_vector,
    check_positive,
)

__all__ = [
    "Task",
    "CoMTask",
    "EffectorTask",
    "FrameTask",
    "OrientationTask",
    "TaskGroup",
    "PostureTask",
    "check_tasks",
]

AXES = "xyz"
"""The axes a CoM goal may name; a planar figure has the first two."""
ROTATION_ATOL = 1e-9
"""How far from a rotation (``RᵀR = I``, ``det R = 1``) a target pose's block may be."""


def _planar_only(task: Task, model: Any) -> None:
    """Refuse a spatial model for a planar task, naming the spatial one to use."""
    if isinstance(model, RobotModel):
        raise InvalidInputError(
            f"{type(task).__name__}: planar task given a spatial model {model.name!r}; "
            "use FrameTask (a frame's pose or position) on a RobotModel"
        )


class Task:
    """Base class of every task: an error and a Jacobian at a posture.

    Attributes
    ----------
    kind : str
        ``"com"``, ``"effector"``, ``"orientation"`` or ``"posture"``.
    target : array
        The target ``x*`` [task units] (every task defines it).
    weight : float
        Weight of the task in the weighted (soft-priority) QP formulation.
    """

    kind: str = "task"
    weight: float = 1.0

    def value(self, model: Any, frames: Any) -> np.ndarray:
        """Return the current task value ``x(q)``, shape ``(m,)`` [task units]."""
        raise NotImplementedError

    def error(self, model: Any, frames: Any) -> np.ndarray:
        """Return the error ``e = x* - x(q)``, shape ``(m,)`` [task units]."""
        raise NotImplementedError

    def jacobian(self, model: Any, frames: Any) -> np.ndarray:
        """Return the task Jacobian ``J = dx/dq``, shape ``(m, n)`` [task units/rad]."""
        raise NotImplementedError

    def evaluate(self, model: Any, frames: Any) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(error, jacobian)``: shapes ``(m,)`` and ``(m, n)``."""
        return self.error(model, frames), self.jacobian(model, frames)

    def curvature(self, model: Any, frames: Any, r: np.ndarray) -> np.ndarray | None:
        """Return ``sum_d r_d d2x_d/dq dq`` (n, n), or ``None`` where it is not available."""
        return None

    def validate(self, model: Any) -> None:
        """Raise :class:`InvalidInputError` if the task does not fit ``model``."""

    def retarget(self, target: Any) -> Task:
        """Return a copy of this task with another target."""
        raise NotImplementedError


@dataclass(frozen=True)
class CoMTask(Task):
    """Place the total centre of mass at ``goal`` on the chosen axes [length].

    Error ``e = goal - G(q)[axes]``, Jacobian the rows ``axes`` of the kinetic Jacobian of
    paper eq. (7).

    Parameters
    ----------
    goal : (k,) array-like
        The goal of the CoM on ``axes`` [length].
    weight : float
        Weight in the weighted formulation.
    axes : str, optional
        Distinct letters of ``"xyz"`` (``"xy"``: the ground projection of a standing
        figure). Default: every axis of the model (``"xy"`` planar, ``"xyz"`` spatial).
    """

    goal: np.ndarray
    weight: float = 1.0
    axes: str | None = None
    _goal_c: complex = field(init=False, repr=False, compare=False, default=0j)
    _rows: tuple = field(init=False, repr=False, compare=False, default=())
    kind = "com"

    def __post_init__(self) -> None:
        """Validate (and copy) the goal, the axes and the weight."""
        if self.axes is not None:
            axes = self.axes
            if (
                not isinstance(axes, str)
                or not axes
                or len(set(axes)) != len(axes)
                or any(a not in AXES for a in axes)
            ):
                raise InvalidInputError(
                    f"axes: expected distinct letters of 'xyz' such as 'xy', got {axes!r}"
                )
            goal = check_coordinates("goal", self.goal, len(axes))
        else:
            goal = check_coordinates("goal", self.goal)
            if not 2 <= goal.shape[0] <= 3:
                raise InvalidInputError(f"goal: expected 2 or 3 values, got {goal.shape[0]}")
        object.__setattr__(self, "goal", goal)
        if goal.shape[0] == 2:
            object.__setattr__(self, "_goal_c", complex(goal[0], goal[1]))
        object.__setattr__(self, "_rows", tuple(AXES.index(a) for a in (self.axes or "")))
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    @property
    def target(self) -> np.ndarray:
        """The CoM goal (k,) [length]."""
        return self.goal

    def _indices(self, model: Any) -> list[int] | None:
        """Return the rows of ``G`` the task reads; ``None``: a planar figure's x and y."""
        if isinstance(model, RobotModel):
            return list(self._rows or (0, 1, 2))
        return None if self._rows in ((), (0, 1)) else list(self._rows)

    def validate(self, model: Any) -> None:
        """Check the axes and the goal's size against ``model``."""
        spatial = isinstance(model, RobotModel)
        axes = self.axes or ("xyz" if spatial else "xy")
        if not spatial and "z" in axes:
            raise InvalidInputError(f"axes: a planar figure has axes 'xy', got {self.axes!r}")
        if self.goal.shape[0] != len(axes):
            hint = " (pass axes='xy' for a goal on the ground)" if spatial else ""
            raise InvalidInputError(
                f"goal: expected {len(axes)} values for axes {axes!r}{hint}, "
                f"got {self.goal.shape[0]}"
            )

    def value(self, model: Any, frames: Any) -> np.ndarray:
        """Return the centre of mass on the task's axes ``G(q)[axes]`` (k,) [length]."""
        rows = self._indices(model)
        return frames.com if rows is None else frames.com[rows]

    def error(self, model: Any, frames: Any) -> np.ndarray:
        """Return ``goal - G(q)[axes]`` (k,) [length]."""
        rows = self._indices(model)
        if rows is not None:
            return self.goal - frames.com[rows]
        d = self._goal_c - frames.com_complex
        return np.array((d.real, d.imag))

    def jacobian(self, model: Any, frames: Any) -> np.ndarray:
        """Return the kinetic Jacobian's rows ``J_G[axes]`` (k, n) [length/rad]."""
        rows = self._indices(model)
        return frames.com_jacobian if rows is None else frames.com_jacobian[rows]

    def curvature(self, model: Any, frames: Any, r: np.ndarray) -> np.ndarray | None:
        """Return ``sum_d r_d ∂²G_d/∂q∂q`` over the task's axes (n, n) [length/rad²].

        Spatial: :meth:`~qpcom.robot.RobotFrames.com_curvature` (``None`` on a model
        without :attr:`~qpcom.robot.RobotModel.analytic_curvature`).
        """
        rows = self._indices(model)
        if isinstance(frames, RobotFrames):
            weights = np.zeros(3)
            weights[rows] = r
            return frames.com_curvature(weights)
        if rows is not None:
            full = np.zeros(2)
            full[rows] = r
            r = full
        return com_hessian_contracted(model, frames, r)

    def retarget(self, target: Any) -> CoMTask:
        """Return the same task with the goal ``target``."""
        return CoMTask(target, self.weight, self.axes)


@dataclass(frozen=True)
class EffectorTask(Task):
    """Place a point of a body at ``target`` (2,) [length].

    Parameters
    ----------
    target : (2,) array-like
        Goal position [length].
    body : int
        The body carrying the point (default the last one; negative counts from the end).
    point : (2,) array-like, optional
        The point in the body frame [length] (default the body's tip).
    weight : float
        Weight in the weighted formulation.
    """

    target: np.ndarray
    body: int = -1
    point: tuple | None = None
    weight: float = 1.0
    kind = "effector"

    def __post_init__(self) -> None:
        """Validate (and copy) the target, the point and the weight."""
        object.__setattr__(self, "target", check_coordinates("target", self.target, 2))
        if self.point is not None:
            p = check_finite_vector("point", self.point, 2)
            object.__setattr__(self, "point", (float(p[0]), float(p[1])))
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    def _resolve(self, model: PlanarTree) -> tuple[int, np.ndarray]:
        b = model.body_index(self.body, "EffectorTask.body")
        return b, model.effector_local(b, self.point)

    def validate(self, model: Any) -> None:
        """Check the body index against ``model`` (a planar figure)."""
        _planar_only(self, model)
        self._resolve(model)

    def value(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the effector position ``E(q)`` (2,) [length]."""
        b, p = self._resolve(model)
        return effector_point(model, frames, b, p)

    def error(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return ``target - E(q)`` (2,) [length]."""
        b, p = self._resolve(model)
        return self.target - effector_point(model, frames, b, p)

    def jacobian(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the effector position Jacobian (2, n) [length/rad]."""
        b, p = self._resolve(model)
        return effector_jacobian(model, frames, b, p)

    def curvature(self, model: PlanarTree, frames: Frames, r: np.ndarray) -> np.ndarray:
        """Return ``sum_d r_d ∂²E_d/∂q∂q`` (n, n) [length/rad²]."""
        b, p = self._resolve(model)
        return effector_hessian_contracted(model, frames, b, p, r)

    def retarget(self, target: Any) -> EffectorTask:
        """Return the same task with another target."""
        return EffectorTask(target, self.body, self.point, self.weight)


@dataclass(frozen=True)
class OrientationTask(Task):
    """Give ``body`` the absolute angle ``angle`` [rad] (the error is not wrapped)."""

    angle: float
    body: int = -1
    weight: float = 1.0
    kind = "orientation"

    def __post_init__(self) -> None:
        """Validate the angle and the weight."""
        a = check_finite_vector("angle", [self.angle], 1)[0]
        object.__setattr__(self, "angle", float(a))
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    @property
    def target(self) -> np.ndarray:
        """The angle as a (1,) array [rad]."""
        return np.array([self.angle])

    def validate(self, model: Any) -> None:
        """Check the body index against ``model`` (a planar figure)."""
        _planar_only(self, model)
        model.body_index(self.body, "OrientationTask.body")

    def value(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the absolute angle ``phi_body`` (1,) [rad]."""
        return frames.phi[model.body_index(self.body)][None]

    def error(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return ``angle - phi_body`` (1,) [rad]."""
        return np.array([self.angle - frames.phi[model.body_index(self.body)]])

    def jacobian(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return ones on the body's ancestors and itself, (1, n)."""
        return model.ancestors[model.body_index(self.body)][None, :]

    def curvature(self, model: PlanarTree, frames: Frames, r: np.ndarray) -> np.ndarray:
        """Return zeros (n, n): the angle is linear in ``q``."""
        return np.zeros((model.n, model.n))

    def retarget(self, target: Any) -> OrientationTask:
        """Return the same task with another angle."""
        return OrientationTask(float(np.asarray(target).reshape(-1)[0]), self.body, self.weight)


@dataclass(frozen=True)
class FrameTask(Task):
    """Hold a frame of a spatial figure at a target pose, or its origin at a position.

    Pose form (``target`` 4×4): the error is the twist ``e = log6(M(q)⁻¹ M*)`` (6,)
    [m, rad], linear part first, in the frame's own axes (Pinocchio's ``LOCAL``); its
    Jacobian ``J = Jlog6(X) Ad(X⁻¹) J_local``, ``X = M⁻¹ M*``, is the exact ``-∂e/∂q``
    (``J_local`` near the target). Position form (``target`` (3,)): ``e = p* - p(q)`` [m]
    in world axes, ``J`` the linear rows of the ``LOCAL_WORLD_ALIGNED`` Jacobian.

    Parameters
    ----------
    frame : str
        A frame of the model (a URDF link or joint name).
    target : (4, 4) or (3,) array-like, or pinocchio.SE3
        Target pose (homogeneous matrix) or target position of the frame's origin [m].
    weight : float
        Weight in the weighted formulation.
    """

    frame: str
    target: np.ndarray
    weight: float = 1.0
    kind = "frame"

    def __post_init__(self) -> None:
        """Validate (and copy) the frame name, the target and the weight."""
        if not isinstance(self.frame, str) or not self.frame:
            raise InvalidInputError(f"frame: expected a frame name, got {self.frame!r}")
        raw = getattr(self.target, "homogeneous", self.target)
        arr = as_float_array("target", raw, "a 4x4 pose or a (3,) position")
        if arr.shape == (3,):
            target = check_coordinates("target", arr, 3)
        elif arr.shape == (4, 4):
            if not np.all(np.isfinite(arr)):
                raise InvalidInputError("target: expected finite values in the pose")
            R = arr[:3, :3]
            off = max(
                float(np.abs(R.T @ R - np.eye(3)).max()),
                abs(float(np.linalg.det(R)) - 1.0),
                float(np.abs(arr[3] - (0.0, 0.0, 0.0, 1.0)).max()),
            )
            if off > ROTATION_ATOL:
                raise InvalidInputError(
                    "target: expected a homogeneous pose (rotation block and last row "
                    f"0 0 0 1 within {ROTATION_ATOL:g}), got {arr.tolist()}"
                )
            check_coordinates("target", arr[:3, 3], 3)
            arr[3] = (0.0, 0.0, 0.0, 1.0)  # (arr is a copy)
            target = arr
        else:
            raise InvalidInputError(
                f"target: expected a 4x4 pose or a (3,) position, got shape {arr.shape}"
            )
        object.__setattr__(self, "target", target)
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    @property
    def position_only(self) -> bool:
        """Whether the task holds only the frame's origin (a (3,) target)."""
        return self.target.shape == (3,)

    def validate(self, model: Any) -> None:
        """Check that ``model`` is spatial and has the frame."""
        if not isinstance(model, RobotModel):
            raise InvalidInputError(
                f"FrameTask: expected a spatial model (RobotModel), got {type(model).__name__}"
            )
        model.frame_id(self.frame)

    def value(self, model: Any, frames: Any) -> np.ndarray:
        """Return the frame's pose (4, 4) or, in position form, its origin (3,) [m]."""
        M = frames.placement(model.frame_id(self.frame))
        if self.position_only:
            return np.array(M.translation, dtype=float)
        return np.array(M.homogeneous, dtype=float)

    def error(self, model: Any, frames: Any) -> np.ndarray:
        """Return ``log6(M⁻¹ M*)`` (6,) or ``p* - p`` (3,) [m, rad]."""
        if self.position_only:
            M = frames.placement(model.frame_id(self.frame))
            return self.target - np.asarray(M.translation, dtype=float)
        return frames.pose_error(model.frame_id(self.frame), self.target)

    def jacobian(self, model: Any, frames: Any) -> np.ndarray:
        """Return ``-∂e/∂q``: (6, n) pose form, (3, n) position form."""
        fid = model.frame_id(self.frame)
        if self.position_only:
            return frames.frame_jacobian(fid, "world-aligned")[:3]
        return frames.pose_jacobian(fid, self.target)

    def curvature(self, model: Any, frames: Any, r: np.ndarray) -> np.ndarray | None:
        """Return ``Σ_d r_d ∂J_d/∂q`` (n, n), symmetric, of :meth:`jacobian`'s rows.

        Pose form: :meth:`~qpcom.robot.RobotFrames.pose_curvature`; position form:
        :meth:`~qpcom.robot.RobotFrames.point_curvature` (the origin's Hessian). ``None``
        on a model without :attr:`~qpcom.robot.RobotModel.analytic_curvature`.
        """
        fid = model.frame_id(self.frame)
        if self.position_only:
            return frames.point_curvature(fid, r)
        return frames.pose_curvature(fid, self.target, r)

    def retarget(self, target: Any) -> FrameTask:
        """Return the same task with another target pose or position."""
        return FrameTask(self.frame, target, self.weight)


@dataclass(frozen=True)
class PostureTask(Task):
    """Joint-space secondary task: ``Δz = gain * (rest - q)``, solved last (eq. 8).

    Parameters
    ----------
    rest : (n,) array-like
        Rest posture [rad].
    gain : float
        In (0, 1]: the fraction of the posture error asked for per step.
    weight : float
        Weight in the weighted formulation.
    """

    rest: np.ndarray
    gain: float = 0.1
    weight: float = 1.0
    kind = "posture"

    def __post_init__(self) -> None:
        """Validate (and copy) the rest posture, the gain and the weight."""
        object.__setattr__(self, "rest", check_finite_vector("rest", self.rest))
        g = check_positive("gain", self.gain)
        if g > 1.0:
            raise InvalidInputError(f"gain: expected a value in (0, 1], got {self.gain!r}")
        object.__setattr__(self, "gain", g)
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    @property
    def target(self) -> np.ndarray:
        """The rest posture (n,) [rad]."""
        return self.rest

    def validate(self, model: Any) -> None:
        """Check the rest posture's size against ``model``.

        A spatial model takes a configuration (nq,) or chart coordinates (nv,)
        (:meth:`~qpcom.robot.RobotModel.check_posture`).
        """
        if isinstance(model, RobotModel):
            model.check_posture(self.rest, "PostureTask.rest")
        elif self.rest.shape[0] != model.n:
            raise InvalidInputError(
                f"PostureTask.rest: expected {model.n} angles, got {self.rest.shape[0]}"
            )

    def in_configuration(self, model: Any) -> PostureTask:
        """Return the task with its rest posture as a configuration of ``model`` (nq,)."""
        if isinstance(model, RobotModel) and self.rest.shape[0] != model.nq:
            rest = model.configuration(model.check_posture(self.rest, "PostureTask.rest"))
            return PostureTask(rest, self.gain, self.weight)
        return self

    def in_chart(self, model: Any) -> PostureTask:
        """Return the task with its rest posture in ``model``'s chart coordinates (n,)."""
        if isinstance(model, RobotModel) and self.rest.shape[0] != model.n:
            return PostureTask(model.check_posture(self.rest), self.gain, self.weight)
        return self

    def value(self, model: Any, frames: Any) -> np.ndarray:
        """Return the posture ``q`` (n,) [rad]."""
        return frames.q

    def error(self, model: Any, frames: Any) -> np.ndarray:
        """Return ``gain (rest - q)`` (n,) [rad]."""
        return self.gain * (self.rest - frames.q)

    def jacobian(self, model: Any, frames: Any) -> np.ndarray:
        """Return the identity (n, n)."""
        return np.eye(model.n)

    def retarget(self, target: Any) -> PostureTask:
        """Return the same task with another rest posture."""
        return PostureTask(target, self.gain, self.weight)


@dataclass(frozen=True)
class TaskGroup(Task):
    """Several tasks at one priority level: their errors and Jacobians stacked.

    ``e = (e_1, ..., e_p)`` and ``J = (J_1; ...; J_p)``, in the order given; the level's
    curvature is the sum of the members' with ``r`` split by rows. Both feet of a
    standing figure are one such level (12 rows, SPEC section 8). In a stack, a plain
    list of tasks is read as a group.

    Parameters
    ----------
    tasks : sequence of Task
        At least one; no :class:`PostureTask` (it is the last level on its own) and no
        nested group.
    weight : float
        Weight of the level in the weighted formulation (the members' own are not used).
    """

    tasks: tuple
    weight: float = 1.0
    kind = "group"

    def __post_init__(self) -> None:
        """Validate the members and the weight."""
        if isinstance(self.tasks, Task):
            raise InvalidInputError("tasks: expected a sequence of tasks, got one Task")
        try:
            members = tuple(self.tasks)
        except TypeError as e:
            raise InvalidInputError(
                f"tasks: expected a sequence of tasks, got {type(self.tasks).__name__}"
            ) from e
        if not members:
            raise InvalidInputError("tasks: expected at least one task in a group, got none")
        for i, t in enumerate(members):
            if not isinstance(t, Task) or isinstance(t, (PostureTask, TaskGroup)):
                raise InvalidInputError(
                    f"tasks[{i}]: expected a task other than a PostureTask or a TaskGroup, "
                    f"got {type(t).__name__}"
                )
        object.__setattr__(self, "tasks", members)
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    @property
    def target(self) -> list:
        """The members' targets, in order."""
        return [t.target for t in self.tasks]

    def validate(self, model: Any) -> None:
        """Validate every member against ``model``."""
        for t in self.tasks:
            t.validate(model)

    def value(self, model: Any, frames: Any) -> np.ndarray:
        """Return the members' values, each flattened, concatenated."""
        return np.concatenate([np.ravel(t.value(model, frames)) for t in self.tasks])

    def error(self, model: Any, frames: Any) -> np.ndarray:
        """Return the stacked errors ``(e_1, ..., e_p)``."""
        return np.concatenate([t.error(model, frames) for t in self.tasks])

    def jacobian(self, model: Any, frames: Any) -> np.ndarray:
        """Return the stacked Jacobians ``(J_1; ...; J_p)``."""
        return np.vstack([t.jacobian(model, frames) for t in self.tasks])

    def curvature(self, model: Any, frames: Any, r: np.ndarray) -> np.ndarray | None:
        """Return ``Σ_i Σ_d r_{i,d} ∂²x_{i,d}``: the members' curvatures, ``r`` split by rows."""
        total = None
        i = 0
        for t in self.tasks:
            m = t.error(model, frames).shape[0]
            c = t.curvature(model, frames, r[i : i + m])
            if c is None:
                return None
            total = c if total is None else total + c
            i += m
        return total

    def retarget(self, target: Any) -> TaskGroup:
        """Return the group with each member retargeted to the matching ``target[i]``."""
        targets = list(target)
        if len(targets) != len(self.tasks):
            raise InvalidInputError(
                f"target: expected {len(self.tasks)} targets, one per member, got {len(targets)}"
            )
        return TaskGroup(tuple(t.retarget(x) for t, x in zip(self.tasks, targets)), self.weight)


def check_tasks(
    model: PlanarTree | RobotModel, tasks: Any
) -> tuple[list[Task], PostureTask | None]:
    """Split a priority stack into its task levels and its optional posture level.

    A list or tuple inside the stack is one level of several tasks (a :class:`TaskGroup`).
    Raises :class:`InvalidInputError` for an empty stack, a non-task entry, a posture
    task that is not last, or a task that does not fit ``model``.
    """
    if isinstance(tasks, Task):
        tasks = [tasks]
    try:
        tasks = list(tasks)
    except TypeError as e:
        raise InvalidInputError(
            f"tasks: expected a list of Task, got {type(tasks).__name__}"
        ) from e
    if not tasks:
        raise InvalidInputError("tasks: expected at least one task, got an empty list")
    for i, t in enumerate(tasks):
        if isinstance(t, (list, tuple)):
            tasks[i] = t = TaskGroup(tuple(t))  # a list in the stack is one level
        if not isinstance(t, Task):
            raise InvalidInputError(f"tasks[{i}]: expected a Task, got {type(t).__name__}")
        t.validate(model)
    posture = None
    if isinstance(tasks[-1], PostureTask):
        posture = tasks.pop().in_chart(model)
    for i, t in enumerate(tasks):
        if isinstance(t, PostureTask):
            raise InvalidInputError(
                f"tasks[{i}]: a PostureTask must be the last (lowest-priority) level"
            )
    if not tasks:
        raise InvalidInputError("tasks: expected at least one task besides the posture task")
    return tasks, posture
