"""Tasks: each knows its error and its Jacobian, read the same way by every method.

A list of tasks is a priority stack, first = highest. For a task with current value
``x(q)`` and target ``x*``, :meth:`Task.evaluate` returns the *error* ``e = x* - x(q)``
(the desired displacement ``Δx`` of paper eq. 8, before the step clamp) and the Jacobian
``J = dx/dq``. Every method minimises ``½|e|²`` level by level; the gradient of that is
``-Jᵀ e``.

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
from qpcom.validation import check_finite_vector, check_positive

__all__ = ["Task", "CoMTask", "EffectorTask", "OrientationTask", "PostureTask", "check_tasks"]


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

    def value(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the current task value ``x(q)``, shape ``(m,)`` [task units]."""
        raise NotImplementedError

    def error(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the error ``e = x* - x(q)``, shape ``(m,)`` [task units]."""
        raise NotImplementedError

    def jacobian(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the task Jacobian ``J = dx/dq``, shape ``(m, n)`` [task units/rad]."""
        raise NotImplementedError

    def evaluate(self, model: PlanarTree, frames: Frames) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(error, jacobian)``: shapes ``(m,)`` and ``(m, n)``."""
        return self.error(model, frames), self.jacobian(model, frames)

    def curvature(self, model: PlanarTree, frames: Frames, r: np.ndarray) -> np.ndarray | None:
        """Return ``sum_d r_d d2x_d/dq dq`` (n, n), or ``None`` where it is not available."""
        return None

    def validate(self, model: PlanarTree) -> None:
        """Raise :class:`InvalidInputError` if the task does not fit ``model``."""

    def retarget(self, target: Any) -> Task:
        """Return a copy of this task with another target."""
        raise NotImplementedError


@dataclass(frozen=True)
class CoMTask(Task):
    """Place the total centre of mass at ``goal`` (2,) [length].

    Error ``e = goal - G(q)``, Jacobian the kinetic Jacobian of paper eq. (7).
    """

    goal: np.ndarray
    weight: float = 1.0
    _goal_c: complex = field(init=False, repr=False, compare=False, default=0j)
    kind = "com"

    def __post_init__(self) -> None:
        """Validate (and copy) the goal and the weight."""
        goal = check_finite_vector("goal", self.goal, 2)
        object.__setattr__(self, "goal", goal)
        object.__setattr__(self, "_goal_c", complex(goal[0], goal[1]))
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    @property
    def target(self) -> np.ndarray:
        """The CoM goal (2,) [length]."""
        return self.goal

    def value(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the centre of mass ``G(q)`` (2,) [length]."""
        return frames.com

    def error(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return ``goal - G(q)`` (2,) [length]."""
        d = self._goal_c - frames.com_complex
        return np.array((d.real, d.imag))

    def jacobian(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the kinetic Jacobian ``J_G`` (2, n) [length/rad]."""
        return frames.com_jacobian

    def curvature(self, model: PlanarTree, frames: Frames, r: np.ndarray) -> np.ndarray:
        """Return ``sum_d r_d ∂²G_d/∂q∂q`` (n, n) [length/rad²]."""
        return com_hessian_contracted(model, frames, r)

    def retarget(self, target: Any) -> CoMTask:
        """Return the same task with the goal ``target``."""
        return CoMTask(target, self.weight)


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
        object.__setattr__(self, "target", check_finite_vector("target", self.target, 2))
        if self.point is not None:
            p = check_finite_vector("point", self.point, 2)
            object.__setattr__(self, "point", (float(p[0]), float(p[1])))
        object.__setattr__(self, "weight", check_positive("weight", self.weight))

    def _resolve(self, model: PlanarTree) -> tuple[int, np.ndarray]:
        b = model.body_index(self.body, "EffectorTask.body")
        return b, model.effector_local(b, self.point)

    def validate(self, model: PlanarTree) -> None:
        """Check the body index against ``model``."""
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

    def validate(self, model: PlanarTree) -> None:
        """Check the body index against ``model``."""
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

    def validate(self, model: PlanarTree) -> None:
        """Check the rest posture's size against ``model``."""
        if self.rest.shape[0] != model.n:
            raise InvalidInputError(
                f"PostureTask.rest: expected {model.n} angles, got {self.rest.shape[0]}"
            )

    def value(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the posture ``q`` (n,) [rad]."""
        return frames.q

    def error(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return ``gain (rest - q)`` (n,) [rad]."""
        return self.gain * (self.rest - frames.q)

    def jacobian(self, model: PlanarTree, frames: Frames) -> np.ndarray:
        """Return the identity (n, n)."""
        return np.eye(model.n)

    def retarget(self, target: Any) -> PostureTask:
        """Return the same task with another rest posture."""
        return PostureTask(target, self.gain, self.weight)


def check_tasks(model: PlanarTree, tasks: Any) -> tuple[list[Task], PostureTask | None]:
    """Split a priority stack into its task levels and its optional posture level.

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
        if not isinstance(t, Task):
            raise InvalidInputError(f"tasks[{i}]: expected a Task, got {type(t).__name__}")
        t.validate(model)
    posture = None
    if isinstance(tasks[-1], PostureTask):
        posture = tasks.pop()
    for i, t in enumerate(tasks):
        if isinstance(t, PostureTask):
            raise InvalidInputError(
                f"tasks[{i}]: a PostureTask must be the last (lowest-priority) level"
            )
    if not tasks:
        raise InvalidInputError("tasks: expected at least one task besides the posture task")
    return tasks, posture
