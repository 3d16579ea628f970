"""Every threshold and fixed constant of the QP layer, in one place.

The acceptance thresholds of a level's certificate are per tolerance preset
(:data:`qpcom.methods.qp.backends.PRESETS`); the solvers' own stand-ins for infinity are
in their back-end modules. Distances are in the units of the level's rows (radians of
joint step for the step box); "relative" means times the level's scale
``max(1, |H|_max, |g|_max)`` (:attr:`qpcom.methods.qp.backends.base.LevelQP.scale`).
The reasons for the sizes are in docs/qp.md.
"""

from __future__ import annotations

__all__ = [
    "ACTIVE_ATOL",
    "EXACT",
    "HIERARCHY_BOX_RHO",
    "HIERARCHY_FLAGS",
    "HIERARCHY_POSTURE_RHO",
    "HIERARCHY_TASK_RHO",
    "HIERARCHY_TASK_RHO_FLOOR",
    "OUTWARD_MULTIPLIER",
    "REFINE_ITERS_PER_ROW",
    "RANGE_SPACE_PIVOT",
    "REFINE_ZERO",
    "SNAP_ATOL",
]

ACTIVE_ATOL = 1e-7
"""A row whose slack is at most this counts as active: in the polish's active sets, the
multipliers computed for an answer without them, and the certificate's test of a
multiplier's row being on its bound."""

SNAP_ATOL = 1e-9
"""After a level, a joint within this of a step bound whose multiplier points outward is
set exactly on the bound (the projection of the step)."""

EXACT = 1e-15
"""Residuals at most this (relative) are round-off: such an answer needs no polish."""

OUTWARD_MULTIPLIER = 1e-6
"""A multiplier pointing outward by more than this (relative) marks its row active in the
polish's last candidate set, at any distance from its bound."""

REFINE_ITERS_PER_ROW = 5
"""Iteration budget of the active-set refinement, per constraint row."""

REFINE_ZERO = 1e-14
"""A refinement step, or a row's change along it, below this (relative) counts as zero."""

RANGE_SPACE_PIVOT = 1e-6
"""The range-space solve of a general-rows level on its previous active set (Cholesky of
``H`` and of the active rows' Schur complement) is tried only where every Cholesky pivot
is at least this fraction of the largest (a smaller ratio says the matrix is nearly
singular); else, or where its answer does not certify at round-off, the solver."""

HIERARCHY_TASK_RHO = 1e-4
"""DAQP soft weight ``rho`` of a task level's rows, times ``max(λ², HIERARCHY_TASK_RHO_FLOOR)``."""

HIERARCHY_TASK_RHO_FLOOR = 1e-6
"""Stands in for ``λ²`` in a task level's ``rho`` when the damping ``λ`` is 0."""

HIERARCHY_POSTURE_RHO = 1e-4
"""DAQP soft weight of the (orthonormal) posture rows."""

HIERARCHY_BOX_RHO = 1e-6
"""DAQP soft weight of the step box on a partial sum below level 0."""

HIERARCHY_FLAGS = (1, 2, 3)
"""DAQP exit flags whose answer goes on to certification: 1 optimal, 2 optimal with soft
rows violated (always, here), 3 a degenerate "constrained point" (a level that cycled,
the point of the levels above; kept only if every level certifies)."""
