"""qpcom: centre-of-mass position control of articulated figures under joint limits.

The method of Boulic, Mas and Thalmann (ICAR'97): the kinetic Jacobian of augmented
bodies, Inverse Kinetics, cascaded priorities, the damped least-squares pseudo-inverse
and Conditional Inverse Control; the same task stacks as prioritized QPs; and the tools
to find the region the CoM can reach.

``import qpcom`` loads the model, the tasks and the step driver (numpy only); spatial
figures (:class:`RobotModel`) load Pinocchio when first built (the ``robots`` extra). The border
tracer and the reference region load scipy, and are imported when first used
(``qpcom.trace``, ``qpcom.reference_region``); everything else lives in its submodule
(:mod:`qpcom.methods`, :mod:`qpcom.region`, :mod:`qpcom.harness`, :mod:`qpcom.viz`).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from qpcom.batch import BatchResult, solve_batch
from qpcom.driver import solve
from qpcom.errors import (
    InvalidInputError,
    QpcomError,
    SolverError,
    SolverNotInstalledError,
    UnknownNameError,
)
from qpcom.model import PlanarChain, PlanarTree
from qpcom.result import SolveResult, Status
from qpcom.robot import RobotModel
from qpcom.scenarios import Scenario, scenario, scenario_from_urdf
from qpcom.settings import DriverSettings, QPOptions
from qpcom.tasks import (
    CoMTask,
    EffectorTask,
    FrameTask,
    OrientationTask,
    PostureTask,
    Task,
    TaskGroup,
)

if TYPE_CHECKING:
    from qpcom.region.border import trace
    from qpcom.region.reference import reference_region

__version__ = "0.3.3"

__all__ = [
    "BatchResult",
    "CoMTask",
    "DriverSettings",
    "EffectorTask",
    "FrameTask",
    "InvalidInputError",
    "OrientationTask",
    "PlanarChain",
    "PlanarTree",
    "PostureTask",
    "QPOptions",
    "QpcomError",
    "RobotModel",
    "Scenario",
    "SolveResult",
    "SolverError",
    "SolverNotInstalledError",
    "Status",
    "Task",
    "TaskGroup",
    "UnknownNameError",
    "reference_region",
    "scenario",
    "scenario_from_urdf",
    "solve",
    "solve_batch",
    "trace",
]

_LAZY = {"trace": "qpcom.region.border", "reference_region": "qpcom.region.reference"}


def __getattr__(name: str) -> Any:
    """Import the scipy-backed entry points on first use (PEP 562)."""
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'qpcom' has no attribute {name!r}")


def __dir__() -> list[str]:
    """List the public names, the lazy ones included."""
    return sorted(set(globals()) | set(__all__))
