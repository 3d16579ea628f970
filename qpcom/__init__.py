"""qpcom: centre-of-mass position control of articulated figures under joint limits.

The method of Boulic, Mas and Thalmann (ICAR'97): the kinetic Jacobian of augmented
bodies, Inverse Kinetics, cascaded priorities, the damped least-squares pseudo-inverse
and Conditional Inverse Control; the same task stacks as prioritized QPs; and the tools
to find the region the CoM can reach.
"""

from qpcom.batch import BatchResult, solve_batch, trace_radial_batched
from qpcom.driver import METHODS, solve
from qpcom.errors import (
    InvalidInputError,
    QpcomError,
    SolverError,
    SolverNotInstalledError,
    UnknownNameError,
)
from qpcom.harness.compare import Comparison
from qpcom.harness.compare import compare as run_comparison
from qpcom.methods.cic import CIC_VARIANTS, cic_step
from qpcom.methods.pseudoinverse import (
    cascade_optimal,
    cascade_printed,
    dls_pinv,
    inverse_kinetics,
    null_basis,
    nullspace_projector,
)
from qpcom.methods.qp import FORMULATIONS, make_qp_solver
from qpcom.methods.qp.backends import PRESETS as QP_PRESETS
from qpcom.methods.qp.backends import installed_backends
from qpcom.model import Frames, PlanarChain, PlanarTree, PointMass
from qpcom.problem import StepProblem, StepSolution
from qpcom.region.border import BorderPoint, Outline, limit_state_label, trace
from qpcom.region.metrics import global_error, hausdorff, local_error, measure_point, stationarity
from qpcom.region.reference import ReferenceRegion, reference_region
from qpcom.result import SolveResult, Status
from qpcom.scenarios import SCENARIOS, Scenario, chain_scenario, custom_scenario, scenario
from qpcom.tasks import CoMTask, EffectorTask, OrientationTask, PostureTask, Task
from qpcom.viz.interactive import InteractiveSession, launch_interactive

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
