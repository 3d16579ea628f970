"""The QP back-end registry: names, tolerance presets, and the back end built on request.

Every back end solves the level QP of :mod:`qpcom.methods.qp.backends.base` behind one
call shape. Routes (the ``backend`` keyword of :func:`qpcom.solve`), one module each,
imported (with its solver) only when the back end is first requested:

``"proxsuite"`` (:mod:`~qpcom.methods.qp.backends.proxsuite`)
    ProxSuite's dense API, the default.
``"osqp"`` (:mod:`~qpcom.methods.qp.backends.osqp`)
    OSQP's own API.
``"daqp"`` (:mod:`~qpcom.methods.qp.backends.daqp`)
    DAQP, also its hierarchical mode (the ``"hierarchical"`` formulation).
``"qpsolvers:<name>"``, or any other solver name qpsolvers knows
    the generic path through ``qpsolvers.solve_problem``
    (:mod:`~qpcom.methods.qp.backends.qpsolvers`).

Tolerance presets (:data:`PRESETS`) map one name to each solver's own settings; they also
carry the acceptance thresholds that :mod:`qpcom.methods.qp.levels` applies to the
residuals it recomputes, and whether it polishes the answers. OSQP's and ProxSuite's own
defaults (``eps_abs = 1e-3``) are far too loose for border work and are never used.
"""

from __future__ import annotations

import importlib
import importlib.util
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from qpcom.errors import SolverNotInstalledError, UnknownNameError
from qpcom.methods.qp.backends.base import Backend

__all__ = [
    "DEFAULT_BACKEND",
    "FAST_PATHS",
    "PRESETS",
    "INSTALL",
    "available_backends",
    "check_preset",
    "install_hint",
    "installed_backends",
    "known_backends",
    "make_backend",
    "native_settings",
    "versions",
]

DEFAULT_BACKEND = "proxsuite"

# Fast paths: registry name -> the solver package its module imports (the module itself
# is qpcom.methods.qp.backends.<name>, and defines BACKEND, its Backend class).
FAST_PATHS = {"proxsuite": "proxsuite", "osqp": "osqp", "daqp": "daqp"}

# The qpsolvers name of a fast path's solver, where it differs from the fast path's.
_QPSOLVERS_NAME = {"proxsuite": "proxqp"}

# How to install each solver qpsolvers knows (qpsolvers 4.13, by its qpsolvers name): the
# PyPI package to pip install (qpsolvers' own extras name them), or, for the solvers
# that have none, where to get it. The one table behind every install hint.
INSTALL: dict[str, str] = {
    "clarabel": "pip:clarabel",
    "copt": "pip:coptpy",
    "cvxopt": "pip:cvxopt",
    "daqp": "pip:daqp",
    "ecos": "pip:ecos",
    "gurobi": "pip:gurobipy",
    "highs": "pip:highspy",
    "hpipm": "source:https://github.com/giaf/hpipm (its Python interface, hpipm_python)",
    "jaxopt_osqp": "pip:jaxopt",
    "kvxopt": "pip:kvxopt",
    "mosek": "pip:mosek",
    "nppro": "source:its vendor (NPPro is commercial)",
    "osqp": "pip:osqp",
    "pdhcg": "pip:pdhcg",
    "piqp": "pip:piqp",
    "proxqp": "pip:proxsuite",
    "pyqpmad": "pip:pyqpmad",
    "qpalm": "pip:qpalm",
    "qpax": "pip:qpax",
    "qpoases": "source:https://github.com/coin-or/qpOASES (its Python interface)",
    "qpswift": "source:https://github.com/qpSWIFT/qpSWIFT (its Python interface, qpSWIFT)",
    "qtqp": "pip:qtqp",
    "quadprog": "pip:quadprog",
    "scs": "pip:scs",
    "sip": "pip:sip-qp-python",
}
"""Solver name -> ``"pip:<PyPI package>"`` or ``"source:<where to get it>"``
(:func:`install_hint` words it)."""


def _solver_name(name: str) -> str:
    """Return the qpsolvers name of back end ``name`` (fast path, ``"qpsolvers:X"``, ``"X"``)."""
    solver = name.split(":", 1)[1] if name.startswith("qpsolvers:") else name
    return _QPSOLVERS_NAME.get(solver, solver)


def known_backends() -> list[str]:
    """Every back-end name qpcom knows, installed or not.

    The fast paths, then ``"qpsolvers:<name>"`` for every solver qpsolvers knows
    (:data:`INSTALL`), sorted; no solver is imported.
    """
    return list(FAST_PATHS) + [f"qpsolvers:{s}" for s in sorted(INSTALL)]


def install_hint(name: str) -> str:
    """How to install the solver of back end ``name``, as a phrase for a message.

    ``"install it with `pip install highspy`"`` for ``"highs"`` or ``"qpsolvers:highs"``
    (the PyPI package, which need not be the solver's name), ``"it has no pip package;
    get it from ..."`` for the solvers PyPI does not have.

    Raises
    ------
    UnknownNameError
        ``name`` is not in :func:`known_backends` (with or without ``"qpsolvers:"``).
    """
    solver = _solver_name(name) if isinstance(name, str) else None
    if solver not in INSTALL:
        raise UnknownNameError("backend", name, known_backends())
    kind, where = INSTALL[solver].split(":", 1)
    if kind == "pip":
        return f"install it with `pip install {where}`"
    return f"it has no pip package; get it from {where}"


# Distributions whose versions are reported.
_VERSIONED = ("qpsolvers", "proxsuite", "osqp", "daqp", "quadprog", "clarabel", "piqp")

# ProxSuite's infeasibility detection (relative, 1e-4 by default) switched down: every
# level QP is feasible by construction (the zero step) and bounded (docs/qp.md).
_PROXSUITE_NO_FALSE_INFEASIBLE = {"eps_primal_inf": 1e-12, "eps_dual_inf": 1e-12}


def _tight_solvers() -> dict[str, dict[str, Any]]:
    """Solver settings of the ``"high"`` and ``"raw"`` presets (a new table each call)."""
    return {
        "proxsuite": {
            "eps_abs": 1e-12,
            "eps_rel": 0.0,
            "max_iter": 100_000,
            **_PROXSUITE_NO_FALSE_INFEASIBLE,
        },
        "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": False, "max_iter": 200_000},
        "daqp": {"primal_tol": 1e-12, "dual_tol": 1e-14},
        "proxqp": {"eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 100_000},
        "piqp": {"eps_abs": 1e-11, "eps_rel": 0.0},
        "clarabel": {"tol_gap_abs": 1e-11, "tol_gap_rel": 1e-11, "tol_feas": 1e-11},
        "highs": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
        "quadprog": {},
    }


# Tolerance presets. ``accept_primal`` bounds the bound violation of a level's answer
# before projection, ``accept_dual`` its stationarity residual |H y + g + Cᵀz|_inf and its
# complementarity, both relative to max(1, |H|_max, |g|_max); ``polish`` turns on the
# active-set polish of qpcom.methods.qp.levels. Solver entries are in each solver's own
# setting names (OSQP's in those of OSQP 1.x; OSQP's own polish is off everywhere: OSQP
# 1.x prints from it whatever ``verbose`` says, and the level polish does that job for
# every back end). "raw" is the solvers' own answers, unpolished.
PRESETS: dict[str, dict[str, Any]] = {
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
        "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": False, "max_iter": 40_000},
        "daqp": {"primal_tol": 1e-10, "dual_tol": 1e-12},
        "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0, "max_iter": 10_000},
        "piqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
        "clarabel": {"tol_gap_abs": 1e-9, "tol_gap_rel": 1e-9, "tol_feas": 1e-9},
        "highs": {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9},
        "quadprog": {},
    },
    "high": {"accept_primal": 1e-11, "accept_dual": 1e-10, "polish": True, **_tight_solvers()},
    "raw": {"accept_primal": 1e-7, "accept_dual": 1e-6, "polish": False, **_tight_solvers()},
}


def check_preset(tolerance: str) -> dict[str, Any]:
    """Return the preset named ``tolerance``.

    Raises
    ------
    UnknownNameError
        ``tolerance`` is not a key of :data:`PRESETS`.
    """
    if not isinstance(tolerance, str) or tolerance not in PRESETS:
        raise UnknownNameError("tolerance preset", tolerance, list(PRESETS))
    return PRESETS[tolerance]


def native_settings(solver: str, tolerance: str) -> dict[str, Any]:
    """Return the preset ``tolerance`` in solver ``solver``'s own setting names (a copy).

    Solvers without an entry get ``{}`` (their defaults; the acceptance thresholds of the
    preset still apply to the recomputed residuals).
    """
    return dict(check_preset(tolerance).get(solver, {}))


def _importable(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def _qpsolvers_solvers() -> list[str]:
    """``qpsolvers.available_solvers`` (importing qpsolvers probes every solver)."""
    return list(importlib.import_module("qpsolvers").available_solvers)


def installed_backends() -> list[str]:
    """Every back-end name that works on this machine.

    The fast paths first, then ``"qpsolvers:<name>"`` for each solver qpsolvers finds.
    """
    names = [n for n, package in FAST_PATHS.items() if _importable(package)]
    return names + [f"qpsolvers:{s}" for s in _qpsolvers_solvers()]


def available_backends() -> dict[str, bool]:
    """Every known back-end name (:func:`known_backends`) -> installed or not.

    A solver that qpsolvers finds but :data:`INSTALL` does not list (a newer qpsolvers)
    is there too, after the known ones.
    """
    found = set(_qpsolvers_solvers())
    out = {n: _importable(package) for n, package in FAST_PATHS.items()}
    for s in sorted(INSTALL):
        out[f"qpsolvers:{s}"] = s in found
    for s in sorted(found - set(INSTALL)):
        out[f"qpsolvers:{s}"] = True
    return out


def versions() -> dict[str, str]:
    """Versions of the installed solver packages (for reports), package -> version."""
    out = {}
    for dist in _VERSIONED:
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            continue
    return out


def _not_installed(name: str) -> SolverNotInstalledError:
    return SolverNotInstalledError(
        f"backend: {name!r} is not installed on this machine; installed back ends: "
        f"{', '.join(installed_backends()) or 'none'}; {install_hint(name)}"
    )


def make_backend(backend: str | None, tolerance: str = "default") -> Backend:
    """Build the back end named ``backend`` (``None``: :data:`DEFAULT_BACKEND`).

    Its module (and solver) is imported here, on first use.

    Raises
    ------
    UnknownNameError
        ``backend`` is neither a fast path nor a solver qpsolvers knows, or ``tolerance``
        is not a preset.
    SolverNotInstalledError
        it is known but not installed (the message lists the installed ones and the
        pip command).
    """
    check_preset(tolerance)
    name = DEFAULT_BACKEND if backend is None else backend
    if not isinstance(name, str):
        raise UnknownNameError("backend", name, list(available_backends()))
    if name in FAST_PATHS:
        if not _importable(FAST_PATHS[name]):
            raise _not_installed(name)
        module = importlib.import_module(f"{__name__}.{name}")
        return module.BACKEND(native_settings(name, tolerance))
    solver = name.split(":", 1)[1] if name.startswith("qpsolvers:") else name
    known = available_backends()
    if f"qpsolvers:{solver}" not in known:
        raise UnknownNameError("backend", name, list(known))
    if not known[f"qpsolvers:{solver}"]:
        raise _not_installed(name)
    module = importlib.import_module(f"{__name__}.qpsolvers")
    return module.QpsolversBackend(solver, native_settings(solver, tolerance))
