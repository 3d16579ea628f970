"""ProxSuite's dense API (``proxsuite.proxqp.dense.QP``), loaded when first requested.

The box of a box level is passed as a box (``box_constraints=True``, ProxSuite's
``l_box``/``u_box``); one workspace per warm-start slot and problem shape is kept and
reused with ``update``, each solve starting from the previous result of its workspace; a
failed warm solve is retried once in a fresh workspace (a stale workspace never ends a
feasible level as "infeasible"). The
objective is divided by :func:`objective_scale` before the call, so that ProxSuite's
absolute ``eps_abs`` is relative to the level's size; the multipliers are scaled back.
Bounds beyond ``1e20`` (ProxSuite's infinity) are clipped to it.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from proxsuite import proxqp

from qpcom.methods.qp.backends.base import Backend, LevelQP, QPAnswer

__all__ = ["BACKEND", "ProxSuiteBackend", "objective_scale"]


def objective_scale(level: LevelQP) -> float:
    """``s = max(|H|_max, |g|_max)``, 1 if that is 0 or not finite.

    ProxSuite gets ``H / s``, ``g / s``: the same minimiser, multipliers ``z / s``, and an
    answer that does not depend on the size of the objective (docs/qp.md measures it).
    """
    s = max(level.absmax)
    return s if 0.0 < s < np.inf else 1.0


class ProxSuiteBackend(Backend):
    """ProxSuite dense API, a workspace per slot and shape, the box as a box, warm-started.

    A new workspace solves cold (ProxSuite's equality-constrained initial guess); every
    later call of its slot starts from the workspace's previous result
    (``WARM_START_WITH_PREVIOUS_RESULT``: primal, multipliers and proximal parameters),
    so that a border step whose answer is that of the step before ends after zero or one
    iteration. Unchanged data is not passed again (``update`` with ``None``): the
    Hessian when it is the same array with the same objective scale as the last call.
    """

    name = "proxsuite"
    solver = "proxsuite"
    exact_answers = False  # proximal augmented Lagrangian: stops at eps_abs
    warm_starts = True
    infinity = 1e20

    def __init__(self, settings: dict[str, Any]):
        super().__init__(settings)
        self._solved = proxqp.QPSolverOutput.PROXQP_SOLVED
        self._warm_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        # (slot, shape) -> [workspace, the H of its last call, that call's scale]
        self._work: dict[tuple[int, tuple[int, int | None]], list[Any]] = {}
        self._status_names: dict[Any, str] = {}

    def _new(self, level: LevelQP) -> list[Any]:
        p = level.p
        if level.C is None:
            qp = proxqp.dense.QP(p, 0, 0, True)
        else:
            qp = proxqp.dense.QP(p, 0, level.C.shape[0], False)
        for k, v in self.settings.items():
            setattr(qp.settings, k, v)
        qp.settings.verbose = False
        return [qp, None, 0.0]

    def _run(self, work: list[Any], level: LevelQP, fresh: bool, s: float) -> Any:
        qp, last_H, last_s = work
        lo, hi = self.finite(level.lo), self.finite(level.hi)
        unchanged = not fresh and level.H is last_H and s == last_s
        H: np.ndarray | None = None if unchanged else level.H / s
        g = level.g / s
        call = qp.init if fresh else qp.update
        if level.C is None:
            call(H, g, None, None, None, None, None, lo, hi)
        else:
            call(H, g, None, None, level.C, lo, hi)
        qp.solve()
        if fresh:  # from now on, from the previous result
            qp.settings.initial_guess = self._warm_guess
        work[1], work[2] = level.H, s
        return qp.results

    def solve(self, level: LevelQP, slot: int = 0) -> QPAnswer:
        """Solve ``level`` in the workspace of its slot and shape (retried cold on failure).

        A call that raises drops the workspace (the exception goes to the caller).
        """
        t0 = time.perf_counter()
        key = (slot, level.shape_key)
        found = self._work.get(key)
        fresh = found is None
        work = self._new(level) if found is None else found
        self._work[key] = work
        s = objective_scale(level)
        try:
            res = self._run(work, level, fresh, s)
            retried = False
            if res.info.status != self._solved and not fresh:
                retried = True
                work = self._work[key] = self._new(level)
                res = self._run(work, level, True, s)
        except Exception:
            del self._work[key]  # a workspace left in the middle of a call is not reused
            raise
        status = res.info.status
        name = self._status_names.get(status)
        if name is None:
            name = self._status_names[status] = str(status).split(".")[-1]
        return QPAnswer(
            np.array(res.x, dtype=float),
            res.z[: level.rows] * s,  # a new array (the workspace's is reused)
            status == self._solved,
            name,
            int(res.info.iter),
            time.perf_counter() - t0,
            extra={"retried_cold": retried, "objective_scale": s},
        )


BACKEND = ProxSuiteBackend
