"""The generic route: any solver qpsolvers knows, through ``qpsolvers.solve_problem``.

A box level uses qpsolvers' ``lb``/``ub``; general rows are written as ``G = [C; -C]``,
``h = [hi; -lo]`` (qpsolvers has no two-sided rows), infinite rows dropped; infinite box
bounds become ``±1e30``. Solvers that take only sparse matrices get ``P`` and ``G`` as
CSC (qpsolvers would convert them itself, with a warning per call), and OSQP 1.x gets
``raise_error=False`` (a failed solve is reported by the status, as on the OSQP route).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp

from qpcom.methods.qp.backends.base import Backend, LevelQP, QPAnswer
from qpcom.methods.qp.backends.osqp import OSQP_MAJOR, osqp_settings

__all__ = ["QpsolversBackend"]


class QpsolversBackend(Backend):
    """``qpsolvers.solve_problem`` with the solver named.

    Parameters
    ----------
    solver : a name in ``qpsolvers.available_solvers``.
    settings : the solver's own settings.
    """

    infinity = 1e30

    def __init__(self, solver: str, settings: dict[str, Any]):
        super().__init__(settings)
        self.name = f"qpsolvers:{solver}"
        self.solver = solver
        self._sparse = solver in qpsolvers.sparse_solvers and solver not in (
            qpsolvers.dense_solvers
        )
        self._call_settings = dict(self.settings)
        if solver == "osqp":
            self._call_settings = osqp_settings(self.settings)
            if OSQP_MAJOR >= 1:
                self._call_settings["raise_error"] = False

    def _matrix(self, M: np.ndarray) -> Any:
        return sp.csc_matrix(M) if self._sparse else M

    def solve(self, level: LevelQP, slot: int = 0) -> QPAnswer:
        """Solve ``level`` through qpsolvers (a crash is contained by the caller).

        Each call is cold (``slot`` is not used): qpsolvers builds the solver's problem
        anew per call.
        """
        t0 = time.perf_counter()
        P, q = self._matrix(level.H), level.g
        if level.C is None:
            big = self.infinity
            lb = np.where(np.isfinite(level.lo), level.lo, -big)
            ub = np.where(np.isfinite(level.hi), level.hi, big)
            prob = qpsolvers.Problem(P, q, lb=lb, ub=ub)
        else:
            up, dn = np.isfinite(level.hi), np.isfinite(level.lo)
            G = self._matrix(np.vstack((level.C[up], -level.C[dn])))
            h = np.concatenate((level.hi[up], -level.lo[dn]))
            prob = qpsolvers.Problem(P, q, G=G, h=h)
        sol = qpsolvers.solve_problem(prob, solver=self.solver, **self._call_settings)
        x = sol.x
        solved = bool(sol.found) and x is not None and bool(np.all(np.isfinite(x)))
        z = None
        if solved:
            if level.C is None and sol.z_box is not None:
                z = np.asarray(sol.z_box, dtype=float)
            elif level.C is not None and sol.z is not None:
                zg = np.asarray(sol.z, dtype=float)
                z = np.zeros(level.rows)
                k = int(up.sum())
                z[up] += zg[:k]
                z[dn] -= zg[k:]
        y = np.asarray(x, dtype=float) if solved else np.zeros(level.p)
        return QPAnswer(
            y, z, solved, "found" if solved else "not found", 0, time.perf_counter() - t0
        )
