"""qpcom: centre-of-mass position control of articulated figures under joint limits.

The method of Boulic, Mas and Thalmann (ICAR'97): the kinetic Jacobian of augmented
bodies, Inverse Kinetics, cascaded priorities, the damped least-squares pseudo-inverse
and Conditional Inverse Control; the same task stacks as prioritized QPs; and the tools
to find the region the CoM can reach.
"""

from .backends import PRESETS as QP_PRESETS
from .backends import installed_backends
from .batch import BatchResult, solve_batch, trace_radial_batched
from .border import BorderPoint, Outline, limit_state_label, trace
from .cic import CIC_VARIANTS, cic_step
from .compare import Comparison
from .compare import compare as run_comparison
from .errors import (
    InvalidInputError,
    QpcomError,
    SolverError,
    SolverNotInstalledError,
    UnknownNameError,
)
from .interactive import InteractiveSession, launch_interactive
from .metrics import global_error, hausdorff, local_error, measure_point, stationarity
from .model import Frames, PlanarChain, PlanarTree, PointMass
from .problem import StepProblem, StepSolution
from .pseudoinverse import (
    cascade_optimal,
    cascade_printed,
    dls_pinv,
    inverse_kinetics,
    null_basis,
    nullspace_projector,
)
from .qp import FORMULATIONS, make_qp_solver
from .reference import ReferenceRegion, reference_region
from .result import SolveResult, Status
from .scenarios import SCENARIOS, Scenario, chain_scenario, custom_scenario, scenario
from .solve import METHODS, solve
from .tasks import CoMTask, EffectorTask, OrientationTask, PostureTask, Task

__version__ = "0.1.0"

__all__ = [
    "BatchResult",
    "Comparison",
    "run_comparison",
    "CIC_VARIANTS",
    "FORMULATIONS",
    "QP_PRESETS",
    "installed_backends",
    "make_qp_solver",
    "METHODS",
    "SCENARIOS",
    "CoMTask",
    "EffectorTask",
    "Frames",
    "InteractiveSession",
    "InvalidInputError",
    "OrientationTask",
    "PlanarChain",
    "PlanarTree",
    "PointMass",
    "PostureTask",
    "QpcomError",
    "Scenario",
    "SolveResult",
    "SolverError",
    "SolverNotInstalledError",
    "Status",
    "StepProblem",
    "StepSolution",
    "Task",
    "UnknownNameError",
    "cascade_optimal",
    "cascade_printed",
    "chain_scenario",
    "cic_step",
    "custom_scenario",
    "dls_pinv",
    "inverse_kinetics",
    "launch_interactive",
    "null_basis",
    "nullspace_projector",
    "scenario",
    "solve",
    "solve_batch",
    "stationarity",
    "trace_radial_batched",
    "BorderPoint",
    "Outline",
    "ReferenceRegion",
    "global_error",
    "hausdorff",
    "limit_state_label",
    "local_error",
    "measure_point",
    "reference_region",
    "trace",
]
