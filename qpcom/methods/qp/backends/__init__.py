"""QP back ends: what is installed, tolerance presets, and one call shape for all of them.

Every back end solves the same small dense problem, one priority level of
:mod:`qpcom.methods.qp`::

    minimise   ½ yᵀ H y + gᵀ y            y ∈ R^p
    subject to lo <= C y <= hi            (C = I when ``C is None``: a box on y)

and returns the primal ``y`` and the multipliers ``z`` of the rows in the convention
``H y + g + Cᵀ z = 0`` with ``z_i < 0`` where row ``i`` is at ``lo_i`` and ``z_i > 0``
where it is at ``hi_i`` (the convention of ProxSuite, OSQP and DAQP alike).

Routes (the ``backend`` keyword of :func:`qpcom.solve`):

``"proxsuite"``
    ProxSuite's dense API (``proxsuite.proxqp.dense.QP``), box constraints passed as a
    box (``box_constraints=True``), one workspace per problem shape reused with
    ``update``; a failed solve is retried once in a fresh workspace. The objective is
    divided by ``max(|H|_max, |g|_max)`` before the call (:meth:`ProxSuiteBackend.objective_scale`),
    so ``eps_abs`` is relative to the level's size, and the multipliers are scaled back.
``"osqp"``
    OSQP's own API, one workspace per shape, updated in place (``update(Px=, q=, l=,
    u=, Ax=)``) with a fixed dense sparsity pattern, so nothing is rebuilt per call.
``"daqp"``
    DAQP's ``daqp.solve``, the box passed as simple bounds; also DAQP's hierarchical mode
    (:meth:`DAQPBackend.solve_hierarchy`, ``daqp.Model`` with per-row soft weights) for
    the ``"hierarchical"`` formulation of :mod:`qpcom.methods.qp`.
``"qpsolvers:<name>"`` or any other solver name qpsolvers knows (``"quadprog"``,
``"clarabel"``, ``"piqp"``, ...)
    the generic path through ``qpsolvers.solve_problem``; a box level uses qpsolvers'
    ``lb``/``ub``, general rows are written as ``G = [C; -C]``, ``h = [hi; -lo]``
    (qpsolvers has no two-sided rows), infinite rows dropped. Solvers that take only
    sparse matrices get ``P`` and ``G`` as CSC, and OSQP 1.x gets ``raise_error=False``
    (no foreign warnings).

Infinite bounds (unlimited joints): DAQP takes ``±inf`` as it is; OSQP's infinity is
``1e30`` and ProxSuite's ``1e20``: bounds beyond those are replaced by them
(:data:`INFINITY`), as for the generic qpsolvers path.

Tolerance presets (:data:`PRESETS`) map one name to each solver's own parameter names;
they also carry the acceptance thresholds that :mod:`qpcom.methods.qp` applies to the residuals
it recomputes from the returned step, and whether :mod:`qpcom.methods.qp` polishes the answer
(an exact equality-constrained solve on the active set the solver found, kept only when
its KKT certificate holds). OSQP's and ProxSuite's own defaults (``eps_abs = 1e-3``) are
far too loose for border work and are never used. OSQP's own polish is off in every
preset (OSQP 1.x prints to stdout from it whatever ``verbose`` says, and the polish of
:mod:`qpcom.methods.qp` does the same job for every back end).
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import time
from dataclasses import dataclass, field

import numpy as np

from qpcom.errors import SolverNotInstalledError, UnknownNameError

__all__ = [
    "FAST_PATHS",
    "INFINITY",
    "PRESETS",
    "LevelQP",
    "QPAnswer",
    "available_backends",
    "installed_backends",
    "make_backend",
    "native_settings",
    "check_preset",
    "versions",
]

# Finite stand-ins for infinite bounds, per solver (their own "infinity").
INFINITY = {"proxsuite": 1e20, "osqp": 1e30, "daqp": 1e30, "qpsolvers": 1e30}

# Fast paths: registry name -> importable module.
FAST_PATHS = {"proxsuite": "proxsuite", "osqp": "osqp", "daqp": "daqp"}

# qpsolvers names of the fast-path solvers (qpsolvers calls ProxSuite "proxqp").
_QPSOLVERS_NAME = {"proxsuite": "proxqp", "osqp": "osqp", "daqp": "daqp"}

# pip package per solver, for the install hint.
_PIP = {
    "proxsuite": "proxsuite",
    "proxqp": "proxsuite",
    "osqp": "osqp",
    "daqp": "daqp",
    "quadprog": "quadprog",
    "clarabel": "clarabel",
    "piqp": "piqp",
    "highs": "highspy",
    "cvxopt": "cvxopt",
    "ecos": "ecos",
    "scs": "scs",
    "mosek": "mosek",
    "gurobi": "gurobipy",
    "qpalm": "qpalm",
    "qpax": "qpax",
    "hpipm": "hpipm-python",
    "kvxopt": "kvxopt",
    "qpoases": "qpoases",
}

# Tolerance presets. ``accept_primal`` bounds the bound violation of a level's answer
# before projection, ``accept_dual`` the stationarity residual |H y + g + Cᵀz|_inf, both
# relative to max(1, |H|_inf, |g|_inf); ``polish`` turns on the active-set polish of
# qpcom.methods.qp. Solver entries are in each solver's own parameter names.
#
# ProxSuite's infeasibility detection (``eps_primal_inf = eps_dual_inf = 1e-4`` by
# default, relative: |Cᵀdz| <= ε|dz| plus the bound condition) is switched down to 1e-12:
# every level QP of qpcom.methods.qp is feasible by construction (lo <= 0 <= hi, the zero step)
# and bounded (H ⪰ 0, a least-squares objective), so a certificate can never be genuine.
# Below the first level the rows ``Z y`` are linearly dependent (n rows, n - r columns,
# Cᵀ has an exact null space), and the 1e-4 test fired on feasible arm20-fixed-end steps
# with the zero step strictly inside (13 of 16 radial goals ended "primal infeasible").
# Same iterations otherwise: the check only ends a solve early.
_PROXSUITE_NO_FALSE_INFEASIBLE = {"eps_primal_inf": 1e-12, "eps_dual_inf": 1e-12}
PRESETS: dict[str, dict] = {
    "default": {
        "accept_primal": 1e-9,
        "accept_dual": 1e-8,
        "polish": True,
        "proxsuite": {
            "eps_abs": 1e-9,
            "eps_rel": 0.0,
            "max_iter": 10_000,
            **_PROXSUITE_NO_FALSE_INFEASIBLE,
        },
        "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "polish": False, "max_iter": 40_000},
        "daqp": {"primal_tol": 1e-10, "dual_tol": 1e-12},
        "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": 10_000},
        "piqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
        "clarabel": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
        "highs": {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9},
        "quadprog": {},
    },
    "high": {
        "accept_primal": 1e-11,
        "accept_dual": 1e-10,
        "polish": True,
        "proxsuite": {
            "eps_abs": 1e-12,
            "eps_rel": 0.0,
            "max_iter": 100_000,
            **_PROXSUITE_NO_FALSE_INFEASIBLE,
        },
        "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polish": False, "max_iter": 200_000},
        "daqp": {"primal_tol": 1e-12, "dual_tol": 1e-14},
        "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 100_000},
        "piqp": {"eps_abs": 1e-11, "eps_rel": 0.0},
        "clarabel": {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11},
        "highs": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
        "quadprog": {},
    },
    # The solver's own answer, no polish: what the solver alone achieves.
    "raw": {
        "accept_primal": 1e-7,
        "accept_dual": 1e-6,
        "polish": False,
        "proxsuite": {
            "eps_abs": 1e-12,
            "eps_rel": 0.0,
            "max_iter": 100_000,
            **_PROXSUITE_NO_FALSE_INFEASIBLE,
        },
        "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polish": False, "max_iter": 200_000},
        "daqp": {"primal_tol": 1e-12, "dual_tol": 1e-14},
        "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 100_000},
        "piqp": {"eps_abs": 1e-11, "eps_rel": 0.0},
        "clarabel": {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11},
        "highs": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
        "quadprog": {},
    },
}


def check_preset(tolerance: str) -> dict:
    """The preset named ``tolerance``, or :class:`UnknownNameError`."""
    if not isinstance(tolerance, str) or tolerance not in PRESETS:
        raise UnknownNameError("tolerance preset", tolerance, list(PRESETS))
    return PRESETS[tolerance]


def native_settings(solver: str, tolerance: str) -> dict:
    """The preset ``tolerance`` in solver ``solver``'s own parameter names.

    Solvers without an entry get ``{}`` (their defaults; the acceptance thresholds of
    the preset still apply to the recomputed residuals).
    """
    preset = check_preset(tolerance)
    settings = dict(preset.get(solver, {}))
    if solver == "osqp" and "polish" in settings and _osqp_major() >= 1:
        settings["polishing"] = settings.pop("polish")  # renamed in OSQP 1.0
    return settings


@functools.lru_cache(maxsize=1)
def _osqp_major() -> int:
    try:
        import osqp

        return int(str(osqp.__version__).split(".")[0])
    except Exception:  # noqa: BLE001 - only a version probe
        return 0


def _importable(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _qpsolvers_available() -> list[str]:
    if not _importable("qpsolvers"):
        return []
    import qpsolvers

    return list(qpsolvers.available_solvers)


def installed_backends() -> list[str]:
    """Every back-end name that works on this machine: fast paths first, then
    ``"qpsolvers:<name>"`` for each solver qpsolvers finds."""
    names = [n for n, mod in FAST_PATHS.items() if _importable(mod)]
    names += [f"qpsolvers:{s}" for s in _qpsolvers_available()]
    return names


def available_backends() -> dict[str, bool]:
    """Known back-end names (fast paths and qpsolvers' solvers) -> installed or not."""
    out = {n: _importable(mod) for n, mod in FAST_PATHS.items()}
    try:
        import qpsolvers

        known = sorted(set(qpsolvers.available_solvers) | set(_PIP) - set(FAST_PATHS))
        avail = set(qpsolvers.available_solvers)
    except ImportError:
        known, avail = sorted(set(_PIP) - set(FAST_PATHS)), set()
    for s in known:
        out[f"qpsolvers:{s}"] = s in avail
    return out


def versions() -> dict[str, str]:
    """Versions of the installed solver packages (for reports)."""
    out = {}
    for mod in ("qpsolvers", "proxsuite", "osqp", "daqp", "quadprog", "clarabel", "piqp"):
        if _importable(mod):
            try:
                m = importlib.import_module(mod)
                out[mod] = str(getattr(m, "__version__", "?"))
            except Exception:  # noqa: BLE001 - a broken install is reported, not raised
                out[mod] = "import failed"
    if "daqp" in out and out["daqp"] == "?":
        from importlib.metadata import version

        out["daqp"] = version("daqp")
    return out


def _not_installed(name: str) -> SolverNotInstalledError:
    solver = name.split(":", 1)[-1]
    pkg = _PIP.get(solver, solver)
    return SolverNotInstalledError(
        f"backend: {name!r} is not installed on this machine; installed back ends: "
        f"{', '.join(installed_backends()) or 'none'}; install it with `pip install {pkg}`"
    )


@dataclass
class LevelQP:
    """One level's QP: ``min ½yᵀHy + gᵀy`` s.t. ``lo <= C y <= hi`` (``C=None``: box).

    Shapes: H (p, p), g (p,), C (r, p) or None (then r = p), lo/hi (r,), ±inf allowed.
    """

    H: np.ndarray
    g: np.ndarray
    C: np.ndarray | None
    lo: np.ndarray
    hi: np.ndarray

    @property
    def p(self) -> int:
        return self.g.shape[0]

    @property
    def absmax(self) -> tuple[float, float]:
        """``(|H|_max, |g|_max)`` (0 for empty arrays), computed once per level: both
        :attr:`scale` and :meth:`ProxSuiteBackend.objective_scale` are made of them."""
        a = getattr(self, "_absmax", None)
        if a is None:
            a = self._absmax = (
                float(np.abs(self.H).max(initial=0.0)),
                float(np.abs(self.g).max(initial=0.0)),
            )
        return a

    @property
    def scale(self) -> float:
        """``max(1, |H|_inf, |g|_inf)``: the size the acceptance thresholds are relative to."""
        s = getattr(self, "_scale", None)
        if s is None:
            s = self._scale = max(1.0, *self.absmax)
        return s

    @property
    def rows(self) -> int:
        return self.p if self.C is None else self.C.shape[0]


@dataclass
class QPAnswer:
    """A back end's raw answer: ``y`` (p,), row multipliers ``z`` (r,) or None."""

    y: np.ndarray
    z: np.ndarray | None
    solved: bool
    status: str
    iterations: int = 0
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)


class Backend:
    """Base class: ``solve(level) -> QPAnswer``."""

    name = "backend"
    solver = "backend"
    # Whether the solver's answers can sit at round-off (an active-set solver's): then
    # qpcom.methods.qp keeps such an answer as it is instead of polishing it. First-order solvers
    # (ProxSuite, OSQP) stop at their tolerance: False, their answers go to the polish.
    exact_answers = True

    def __init__(self, tolerance: str):
        self.tolerance = tolerance
        self.settings = native_settings(self.solver, tolerance)

    def solve(self, level: LevelQP) -> QPAnswer:  # pragma: no cover - interface
        raise NotImplementedError

    def _finite(self, v: np.ndarray, key: str) -> np.ndarray:
        # np.clip's Python wrapper costs twice the two ufuncs (same numbers, NaN kept)
        big = INFINITY[key]
        out = np.maximum(v, -big)
        return np.minimum(out, big, out=out)


class ProxSuiteBackend(Backend):
    """ProxSuite dense API, workspace per shape, box as box."""

    name = "proxsuite"
    solver = "proxsuite"
    exact_answers = False  # proximal augmented Lagrangian: stops at eps_abs

    def __init__(self, tolerance: str):
        super().__init__(tolerance)
        import proxsuite

        self._dense = proxsuite.proxqp.dense
        self._solved = proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
        self._work: dict = {}
        self._status_names: dict = {}

    def _new(self, p: int, C):
        qp = self._dense.QP(p, 0, 0, True) if C is None else self._dense.QP(p, 0, C.shape[0], False)
        for k, v in self.settings.items():
            setattr(qp.settings, k, v)
        qp.settings.verbose = False
        return qp

    @staticmethod
    def objective_scale(level: LevelQP) -> float:
        """``s = max(|H|_max, |g|_max)`` (1 if that is 0 or not finite): ProxSuite gets
        ``H / s``, ``g / s`` (same minimiser, multipliers ``z / s``), so that its absolute
        ``eps_abs`` is relative to the level's own size, and the answer does not depend on
        the size of the objective. Measured on the 1054 level QPs of 7 arm20-fixed-end
        solves (lower level ``H`` ~ 1e-2, ``g`` ~ 1e-4), ProxSuite's own answer against the
        exact optimum: unscaled median error 2.7e-9, worst 3.5e-2, 15.3 iterations; scaled
        median 2.1e-10, worst 1.3e-4, 9.2 iterations (the polish of :mod:`qpcom.methods.qp` then
        makes every accepted answer exact).
        """
        s = max(level.absmax)
        return s if 0.0 < s < np.inf else 1.0

    def _run(self, qp, level: LevelQP, fresh: bool, s: float):
        lo = self._finite(level.lo, "proxsuite")
        hi = self._finite(level.hi, "proxsuite")
        call = qp.init if fresh else qp.update
        H, g = level.H / s, level.g / s
        if level.C is None:
            call(H, g, None, None, None, None, None, lo, hi)
        else:
            call(H, g, None, None, level.C, lo, hi)
        qp.solve()
        return qp.results

    def solve(self, level: LevelQP) -> QPAnswer:
        t0 = time.perf_counter()
        key = (level.p, None if level.C is None else level.C.shape[0])
        qp = self._work.get(key)
        fresh = qp is None
        if fresh:
            qp = self._work[key] = self._new(level.p, level.C)
        s = self.objective_scale(level)
        res = self._run(qp, level, fresh, s)
        retried = False
        if res.info.status != self._solved:
            # Never let a stale workspace end a feasible problem as "infeasible": retry cold.
            retried = True
            qp = self._work[key] = self._new(level.p, level.C)
            res = self._run(qp, level, True, s)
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
            {"retried_cold": retried, "objective_scale": s},
        )


class OSQPBackend(Backend):
    """OSQP's own API, one workspace per shape, updated in place."""

    name = "osqp"
    solver = "osqp"
    exact_answers = False  # ADMM: stops at eps_abs / eps_rel

    def __init__(self, tolerance: str):
        super().__init__(tolerance)
        import osqp
        import scipy.sparse as sp

        self._osqp = osqp
        self._sp = sp
        self._work: dict = {}

    def _pattern(self, p: int, C):
        sp = self._sp
        iu = np.triu_indices(p)
        # column-major order of the upper triangle (CSC): sort by column then row
        order = np.lexsort((iu[0], iu[1]))
        rows, cols = iu[0][order], iu[1][order]
        P = sp.csc_matrix((np.ones(rows.size), (rows, cols)), shape=(p, p))
        if C is None:
            A = sp.identity(p, format="csc")
        else:
            r = C.shape[0]
            ii, jj = np.meshgrid(np.arange(r), np.arange(p), indexing="ij")
            A = sp.csc_matrix((np.ones(r * p), (ii.ravel(), jj.ravel())), shape=(r, p))
        return P, A, (rows, cols)

    def solve(self, level: LevelQP) -> QPAnswer:
        t0 = time.perf_counter()
        key = (level.p, None if level.C is None else level.C.shape[0])
        lo = self._finite(level.lo, "osqp")
        hi = self._finite(level.hi, "osqp")
        w = self._work.get(key)
        if w is None:
            P, A, (rows, cols) = self._pattern(level.p, level.C)
            P.data = level.H[rows, cols].astype(float)
            if level.C is not None:
                A.data = level.C.T.ravel().astype(float)  # CSC: column by column
            solver = self._osqp.OSQP()
            solver.setup(P, level.g, A, lo, hi, verbose=False, **self.settings)
            w = self._work[key] = (solver, rows, cols)
        else:
            solver, rows, cols = w
            kw = {"Px": level.H[rows, cols], "q": level.g, "l": lo, "u": hi}
            if level.C is not None:
                kw["Ax"] = level.C.T.ravel()
            solver.update(**kw)
        res = solver.solve(raise_error=False) if _osqp_major() >= 1 else solver.solve()
        status = str(res.info.status)
        solved = int(res.info.status_val) == 1
        x = np.array(res.x, dtype=float) if res.x is not None else np.zeros(level.p)
        z = np.array(res.y, dtype=float) if res.y is not None else None
        if not np.all(np.isfinite(x)):
            solved = False
        return QPAnswer(
            x,
            z,
            solved,
            status,
            int(res.info.iter),
            time.perf_counter() - t0,
            {"polish_status": int(getattr(res.info, "status_polish", 0))},
        )


# DAQP's constraint sense flag of a soft row.
_DAQP_SOFT = 8


class DAQPBackend(Backend):
    """DAQP's ``daqp.solve``, the box as simple bounds."""

    name = "daqp"
    solver = "daqp"

    def __init__(self, tolerance: str):
        super().__init__(tolerance)
        import daqp

        self._daqp = daqp
        self._empty: dict = {}

    def solve(self, level: LevelQP) -> QPAnswer:
        t0 = time.perf_counter()
        lo, hi = level.lo, level.hi  # DAQP takes ±inf bounds as they are
        if level.C is None:
            A = self._empty.get(level.p)
            if A is None:
                A = self._empty[level.p] = np.zeros((0, level.p))
        else:
            A = np.ascontiguousarray(level.C)
        x, _, flag, info = self._daqp.solve(level.H, level.g, A, hi, lo, **self.settings)
        solved = int(flag) in (1, 2)
        return QPAnswer(
            np.array(x, dtype=float),
            np.array(info["lam"], dtype=float)[: level.rows],
            solved,
            f"exitflag {int(flag)}",
            int(info.get("iterations", 0)),
            time.perf_counter() - t0,
        )

    @property
    def has_hierarchy(self) -> bool:
        """Whether this daqp has per-constraint soft weights (``daqp.Model.soft_weights``),
        which :func:`qpcom.methods.qp` needs to pose its hierarchy in the problem's own units."""
        return hasattr(getattr(self._daqp, "Model", None), "soft_weights")

    def solve_hierarchy(
        self,
        A: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        break_points: np.ndarray,
        rho: np.ndarray,
    ) -> tuple[np.ndarray, int, dict, float]:
        """DAQP's hierarchical least-distance mode in one call.

        Rows ``lo <= A u <= hi`` (A: (m, p)); ``break_points`` (increasing, last = m) end
        the levels. Level 0 is hard; every later level is solved as soft rows whose
        violations ``s_i`` (in the rows' own units) minimise ``Σ s_i² / rho_i`` (rho: (m,),
        one value per row, entries of level 0 unused) without increasing those of the
        levels above; the remaining freedom is taken by ``min ½|u|²``. Returns ``(u,
        exitflag, info, seconds)``. ``H = I``, ``f = 0`` is passed explicitly (the same
        least-distance objective as ``H = None``, which ``daqp.Model.setup`` 0.11 rejects).
        """
        p = A.shape[1]
        big = INFINITY["daqp"]
        # The rows below level 0 are marked soft from the start (the hierarchy softens
        # them anyway): a zero row with a nonzero target (a task Jacobian row at a
        # singular posture) is otherwise "infeasible" to DAQP's setup.
        sense = np.zeros(A.shape[0], dtype=np.intc)
        sense[int(break_points[0]) :] = _DAQP_SOFT
        t0 = time.perf_counter()
        model = self._daqp.Model()
        model.settings = dict(self.settings)
        setup_flag, _ = model.setup(
            np.eye(p),
            np.zeros(p),
            np.ascontiguousarray(A, dtype=float),
            np.clip(hi, -big, big).astype(float),
            np.clip(lo, -big, big).astype(float),
            sense,
            np.ascontiguousarray(break_points, dtype=np.intc),
        )
        if int(setup_flag) < 0:
            return np.full(p, np.nan), int(setup_flag), {}, time.perf_counter() - t0
        model.settings = dict(self.settings)
        r = np.ascontiguousarray(rho, dtype=float)
        model.soft_weights(rho_l=r, rho_u=r)
        x, _, flag, info = model.solve()
        return np.array(x, dtype=float), int(flag), dict(info), time.perf_counter() - t0


class QpsolversBackend(Backend):
    """The generic path: ``qpsolvers.solve_problem`` with the solver named."""

    def __init__(self, solver: str, tolerance: str):
        self.name = f"qpsolvers:{solver}"
        self.solver = solver
        super().__init__(tolerance)
        import qpsolvers

        self._qps = qpsolvers
        # A solver that only takes sparse matrices gets them as CSC (qpsolvers would convert
        # them itself, with a SparseConversionWarning per call).
        self._sparse = solver in getattr(qpsolvers, "sparse_solvers", []) and solver not in (
            getattr(qpsolvers, "dense_solvers", [])
        )
        self._call_settings = dict(self.settings)
        if solver == "osqp" and _osqp_major() >= 1:
            # OSQP 1.x warns (PendingDeprecationWarning) when solve() gets no raise_error;
            # a failed solve is reported by the status, as on the fast path.
            self._call_settings["raise_error"] = False

    def _matrix(self, M: np.ndarray):
        if not self._sparse:
            return M
        import scipy.sparse as sp

        return sp.csc_matrix(M)

    def solve(self, level: LevelQP) -> QPAnswer:
        t0 = time.perf_counter()
        big = INFINITY["qpsolvers"]
        P, q = self._matrix(level.H), level.g
        if level.C is None:
            lb = np.where(np.isfinite(level.lo), level.lo, -big)
            ub = np.where(np.isfinite(level.hi), level.hi, big)
            prob = self._qps.Problem(P, q, lb=lb, ub=ub)
        else:
            up, dn = np.isfinite(level.hi), np.isfinite(level.lo)
            G = self._matrix(np.vstack((level.C[up], -level.C[dn])))
            h = np.concatenate((level.hi[up], -level.lo[dn]))
            prob = self._qps.Problem(P, q, G=G, h=h)
        try:
            sol = self._qps.solve_problem(prob, solver=self.solver, **self._call_settings)
        except Exception as e:  # noqa: BLE001 - any solver crash is a failed level
            return QPAnswer(
                np.zeros(level.p),
                None,
                False,
                f"{type(e).__name__}: {e}",
                0,
                time.perf_counter() - t0,
            )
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


def make_backend(backend: str | None, tolerance: str = "default") -> Backend:
    """Build the back end named ``backend`` (``None``: ProxSuite's fast path).

    Raises
    ------
    UnknownNameError
        ``backend`` is neither a fast path nor a solver qpsolvers knows.
    SolverNotInstalledError
        it is known but not installed (the message lists the installed ones and the
        pip command).
    """
    check_preset(tolerance)
    name = "proxsuite" if backend is None else backend
    if not isinstance(name, str):
        raise UnknownNameError("backend", name, list(available_backends()))
    if name in FAST_PATHS:
        if not _importable(FAST_PATHS[name]):
            raise _not_installed(name)
        cls = {"proxsuite": ProxSuiteBackend, "osqp": OSQPBackend, "daqp": DAQPBackend}[name]
        return cls(tolerance)
    solver = name.split(":", 1)[1] if name.startswith("qpsolvers:") else name
    known = available_backends()
    if f"qpsolvers:{solver}" not in known:
        raise UnknownNameError("backend", name, list(known))
    if not known[f"qpsolvers:{solver}"]:
        raise _not_installed(name)
    return QpsolversBackend(solver, tolerance)
