"""OSQP's own API, loaded when first requested.

One workspace per warm-start slot and problem shape with a fixed dense sparsity pattern
(the upper triangle of ``H``, every entry of ``C``), updated in place
(``update(Px=, q=, l=, u=, Ax=)``), so nothing is rebuilt per call; each solve starts
from the workspace's previous solution (OSQP's warm start). Bounds beyond ``1e30`` (OSQP's infinity) are clipped to it.
The preset tables use the setting names of OSQP 1.x; :func:`osqp_settings` renames them
for OSQP 0.6.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from qpcom.methods.qp.backends.base import Backend, LevelQP, QPAnswer

__all__ = ["BACKEND", "OSQP_MAJOR", "OSQPBackend", "osqp_settings"]

OSQP_MAJOR = int(str(osqp.__version__).split(".")[0])
"""Major version of the installed OSQP (1.x renamed ``polish`` and added ``raise_error``)."""

# Setting names of OSQP 1.x -> their names in OSQP 0.6.
_NAMES_0 = {"polishing": "polish"}


def osqp_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """Rename ``settings`` (OSQP 1.x names) for the installed OSQP."""
    if OSQP_MAJOR >= 1:
        return dict(settings)
    return {_NAMES_0.get(k, k): v for k, v in settings.items()}


def _pattern(
    level: LevelQP,
) -> tuple[sp.csc_matrix, sp.csc_matrix, tuple[np.ndarray, np.ndarray]]:
    """Dense CSC patterns of ``P`` (upper triangle) and ``A``, and ``P``'s index order."""
    p = level.p
    iu = np.triu_indices(p)
    # column-major order of the upper triangle (CSC): sort by column then row
    order = np.lexsort((iu[0], iu[1]))
    rows, cols = iu[0][order], iu[1][order]
    P = sp.csc_matrix((np.ones(rows.size), (rows, cols)), shape=(p, p))
    if level.C is None:
        A = sp.identity(p, format="csc")
    else:
        r = level.C.shape[0]
        ii, jj = np.meshgrid(np.arange(r), np.arange(p), indexing="ij")
        A = sp.csc_matrix((np.ones(r * p), (ii.ravel(), jj.ravel())), shape=(r, p))
    return P, A, (rows, cols)


class OSQPBackend(Backend):
    """OSQP's own API, one workspace per slot and shape, updated in place, warm-started.

    OSQP starts each solve of a workspace from its previous solution (its
    ``warm_starting``, on by default), so each slot's workspace starts a level from that
    level's answer at the previous step. The Hessian's values are not passed again when
    the level's ``H`` is the array of the workspace's last call.
    """

    name = "osqp"
    solver = "osqp"
    exact_answers = False  # ADMM: stops at eps_abs / eps_rel
    warm_starts = True
    infinity = 1e30

    def __init__(self, settings: dict[str, Any]):
        super().__init__(settings)
        self._setup = osqp_settings(self.settings)
        self._solve_kw = {"raise_error": False} if OSQP_MAJOR >= 1 else {}
        # (slot, shape) -> [solver, P's rows, P's columns, the H of its last call]
        self._work: dict[tuple[int, tuple[int, int | None]], list[Any]] = {}

    def solve(self, level: LevelQP, slot: int = 0) -> QPAnswer:
        """Solve ``level`` in the workspace of its slot and shape.

        A call that raises drops the workspace (the exception goes to the caller).
        """
        t0 = time.perf_counter()
        key = (slot, level.shape_key)
        lo, hi = self.finite(level.lo), self.finite(level.hi)
        w = self._work.get(key)
        fresh = w is None
        if w is None:
            P, A, (rows, cols) = _pattern(level)
            P.data = level.H[rows, cols].astype(float)
            if level.C is not None:
                A.data = level.C.T.ravel().astype(float)  # CSC: column by column
            solver = osqp.OSQP()
            solver.setup(P, level.g, A, lo, hi, verbose=False, **self._setup)
            w = self._work[key] = [solver, rows, cols, level.H]
        solver, rows, cols, last_H = w
        try:
            if not fresh:
                kw = {"q": level.g, "l": lo, "u": hi}
                if level.H is not last_H:
                    kw["Px"] = level.H[rows, cols]
                if level.C is not None:
                    kw["Ax"] = level.C.T.ravel()
                solver.update(**kw)
                w[3] = level.H
            res = solver.solve(**self._solve_kw)
        except Exception:
            del self._work[key]  # a workspace left in the middle of a call is not reused
            raise
        solved = int(res.info.status_val) == 1
        x = np.array(res.x, dtype=float) if res.x is not None else np.zeros(level.p)
        z = np.array(res.y, dtype=float) if res.y is not None else None
        return QPAnswer(
            x,
            z,
            solved,
            str(res.info.status),
            int(res.info.iter),
            time.perf_counter() - t0,
            code=int(res.info.status_val),
            extra={"polish_status": int(res.info.status_polish)},
        )


BACKEND = OSQPBackend
