"""DAQP (``daqp.solve``, and its hierarchical mode ``daqp.Model``), loaded when first requested.

A box level's box is passed as DAQP's simple bounds; ``±inf`` bounds are passed as they
are. :meth:`DAQPBackend.solve_hierarchy` poses a whole priority hierarchy in one call,
for the ``"hierarchical"`` formulation of :mod:`qpcom.methods.qp.formulations`.
"""

from __future__ import annotations

import time
from typing import Any

import daqp
import numpy as np

from qpcom.methods.qp.backends.base import Backend, LevelQP, QPAnswer

__all__ = ["BACKEND", "DAQPBackend"]

# DAQP's constraint sense flag of a soft row.
_SOFT = 8
# DAQP's exit flags of an optimal answer (2: optimal with soft rows violated).
_OPTIMAL = (1, 2)


class DAQPBackend(Backend):
    """DAQP's ``daqp.solve``, the box as simple bounds, warm-started per slot.

    Each slot keeps the multipliers of its last optimal answer; the next call of that
    slot, for a level of the same shape, passes them as DAQP's ``dual_start`` (its
    initial working set: the rows whose multiplier is nonzero, on the side of its sign).
    At a border the working set of one step is that of the next, and DAQP then stops
    after its first iteration.
    """

    name = "daqp"
    solver = "daqp"
    warm_starts = True
    infinity = 1e30  # only the hierarchy's setup needs finite bounds

    def __init__(self, settings: dict[str, Any]):
        super().__init__(settings)
        self._empty: dict[int, np.ndarray] = {}
        self._warm: dict[tuple[int, tuple[int, int | None]], np.ndarray] = {}

    def solve(self, level: LevelQP, slot: int = 0) -> QPAnswer:
        """Solve ``level`` with ``daqp.solve``, from the slot's last working set."""
        t0 = time.perf_counter()
        if level.C is None:
            A = self._empty.get(level.p)
            if A is None:
                A = self._empty[level.p] = np.zeros((0, level.p))
        else:
            A = np.ascontiguousarray(level.C)
        key = (slot, level.shape_key)
        start = self._warm.pop(key, None)
        if start is None:
            x, _, flag, info = daqp.solve(level.H, level.g, A, level.hi, level.lo, **self.settings)
        else:
            x, _, flag, info = daqp.solve(
                level.H, level.g, A, level.hi, level.lo, dual_start=start, **self.settings
            )
        lam = np.array(info["lam"], dtype=float)[: level.rows]
        solved = int(flag) in _OPTIMAL
        if solved:
            self._warm[key] = lam
        return QPAnswer(
            np.array(x, dtype=float),
            lam,
            solved,
            f"exitflag {int(flag)}",
            int(info["iterations"]),
            time.perf_counter() - t0,
            code=int(flag),
        )

    @property
    def has_hierarchy(self) -> bool:
        """Whether this daqp has per-constraint soft weights (``daqp.Model.soft_weights``).

        The hierarchical formulation needs them to pose its levels in the rows' own units.
        """
        return hasattr(daqp.Model, "soft_weights")

    def solve_hierarchy(
        self,
        A: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        break_points: np.ndarray,
        rho: np.ndarray,
    ) -> QPAnswer:
        """DAQP's hierarchical least-distance mode in one call.

        Rows ``lo <= A u <= hi`` (A: (m, p)); ``break_points`` (increasing, last = m) end
        the levels. Level 0 is hard; every later level is solved as soft rows whose
        violations ``s_i`` (in the rows' own units) minimise ``Σ s_i² / rho_i`` (rho: (m,),
        one value per row, entries of level 0 unused) without increasing those of the
        levels above; the remaining freedom is taken by ``min ½|u|²``. ``H = I``, ``f = 0``
        is passed explicitly (the same least-distance objective as ``H = None``, which
        ``daqp.Model.setup`` 0.11 rejects).

        Returns
        -------
        QPAnswer
            ``y = u`` (p,) (NaN when the setup failed), no multipliers, ``code`` DAQP's
            exit flag (the setup's when negative).
        """
        p = A.shape[1]
        # The rows below level 0 are marked soft from the start (the hierarchy softens
        # them anyway): a zero row with a nonzero target (a task Jacobian row at a
        # singular posture) is otherwise "infeasible" to DAQP's setup.
        sense = np.zeros(A.shape[0], dtype=np.intc)
        sense[int(break_points[0]) :] = _SOFT
        t0 = time.perf_counter()
        model = daqp.Model()
        model.settings = dict(self.settings)
        setup_flag, _ = model.setup(
            np.eye(p),
            np.zeros(p),
            np.ascontiguousarray(A, dtype=float),
            self.finite(hi).astype(float),
            self.finite(lo).astype(float),
            sense,
            np.ascontiguousarray(break_points, dtype=np.intc),
        )
        if int(setup_flag) < 0:
            flag = int(setup_flag)
            return QPAnswer(
                np.full(p, np.nan),
                None,
                False,
                f"setup exitflag {flag}",
                0,
                time.perf_counter() - t0,
                code=flag,
            )
        model.settings = dict(self.settings)
        r = np.ascontiguousarray(rho, dtype=float)
        model.soft_weights(rho_l=r, rho_u=r)
        x, _, flag, info = model.solve()
        return QPAnswer(
            np.array(x, dtype=float),
            None,
            int(flag) in _OPTIMAL,
            f"exitflag {int(flag)}",
            int(info["iterations"]),
            time.perf_counter() - t0,
            code=int(flag),
        )


BACKEND = DAQPBackend
