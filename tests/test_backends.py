"""The back-end registry: what is installed, presets in native names, typed errors."""

from __future__ import annotations

import ast
import subprocess
import sys
import warnings

import numpy as np
import pytest
from tolerances import QP_PROXSUITE_ATOL

import qpcom
from qpcom.methods.qp import backends
from qpcom.methods.qp.backends import make_backend, native_settings
from qpcom.methods.qp.backends.base import LevelQP
from qpcom.methods.qp.levels import solve_level
from qpcom.settings import TOLERANCE_PRESETS


def test_installed_lists_fast_paths_and_qpsolvers_solvers():
    names = backends.installed_backends()
    assert "proxsuite" in names and "osqp" in names
    assert any(n.startswith("qpsolvers:") for n in names)
    avail = backends.available_backends()
    assert all(avail[n] for n in names)


def test_presets_in_native_names():
    assert native_settings("proxsuite", "default")["eps_abs"] == 1e-9
    assert native_settings("proxsuite", "high")["eps_abs"] == 1e-12
    osqp = native_settings("osqp", "high")
    assert osqp["eps_abs"] == 1e-10 and osqp["eps_rel"] == 1e-10
    assert "polishing" in osqp or "polish" in osqp
    assert native_settings("daqp", "high")["primal_tol"] == 1e-12
    assert native_settings("some-other-solver", "default") == {}


def test_missing_solver_names_installed_ones_and_pip(monkeypatch):
    real = backends._importable
    monkeypatch.setattr(backends, "_importable", lambda m: False if m == "osqp" else real(m))
    with pytest.raises(qpcom.SolverNotInstalledError, match="pip install osqp") as info:
        make_backend("osqp")
    assert "proxsuite" in str(info.value)
    avail = backends.available_backends()
    missing = [n for n, ok in avail.items() if not ok and n.startswith("qpsolvers:")]
    if missing:
        with pytest.raises(qpcom.SolverNotInstalledError, match="pip install"):
            make_backend(missing[0])


def test_unknown_backend_and_preset():
    with pytest.raises(qpcom.UnknownNameError, match="proxsuite") as info:
        make_backend("cplexx")
    assert info.value.kind == "backend"
    with pytest.raises(qpcom.UnknownNameError, match="high"):
        make_backend("proxsuite", "ultra")


@pytest.mark.parametrize("name", backends.installed_backends())
def test_every_backend_solves_a_box_qp_with_infinite_bounds(name):
    """min ½|x - c|² on a box with an unlimited coordinate: x = clip(c, lo, hi)."""
    c = np.array([2.0, -3.0, 0.25, 5.0])
    lo = np.array([-1.0, -1.0, -1.0, -np.inf])
    hi = np.array([1.0, np.inf, 1.0, np.inf])
    level = LevelQP(np.eye(4), -c, None, lo, hi)
    ans = make_backend(name, "high").solve(level)
    assert ans.solved, ans.status
    np.testing.assert_allclose(ans.y, np.clip(c, lo, hi), rtol=0, atol=1e3 * QP_PROXSUITE_ATOL)
    step = solve_level(make_backend(name, "default"), level, backends.PRESETS["default"])
    assert step.ok
    np.testing.assert_allclose(step.y, np.clip(c, lo, hi), rtol=0, atol=QP_PROXSUITE_ATOL)


@pytest.mark.parametrize("name", backends.installed_backends())
def test_no_foreign_warnings(name):
    """OSQP's raise_error PendingDeprecationWarning and qpsolvers' SparseConversionWarning
    are avoided in the library (raise_error passed, CSC matrices for sparse solvers):
    any warning during a box level and a general-rows level fails here."""
    box = LevelQP(np.eye(3), -np.array([2.0, -3.0, 0.1]), None, -np.ones(3), np.ones(3))
    C = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, -1.0]])
    rows = LevelQP(np.eye(3), -np.array([2.0, -3.0, 0.1]), C, -np.ones(2), np.ones(2))
    be = make_backend(name, "default")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for level in (box, rows):
            assert be.solve(level).solved


SOLVER_PACKAGES = ("proxsuite", "osqp", "daqp", "qpsolvers")


def _loaded_after(code: str) -> list[str]:
    """The solver packages imported by ``code`` in a fresh interpreter."""
    probe = (
        f"{code}\nimport sys\n"
        f"print(sorted({{m.split('.')[0] for m in sys.modules}} & {set(SOLVER_PACKAGES)!r}))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


def test_importing_the_qp_layer_loads_no_solver():
    assert _loaded_after("import qpcom.methods.qp, qpcom.methods.qp.backends") == []


@pytest.mark.parametrize(
    "name", [n for n in backends.FAST_PATHS if n in backends.installed_backends()]
)
def test_a_fast_path_loads_only_its_own_solver(name):
    assert _loaded_after(
        f"from qpcom.methods.qp.backends import make_backend; make_backend({name!r})"
    ) == [backends.FAST_PATHS[name]]


def test_preset_names_are_the_settings_names():
    assert tuple(backends.PRESETS) == TOLERANCE_PRESETS


def _qpsolvers_names() -> set[str]:
    """Every solver name the installed qpsolvers knows (one ``<name>_solve_problem`` each)."""
    import qpsolvers.solvers

    suffix = "_solve_problem"
    return {n[: -len(suffix)] for n in dir(qpsolvers.solvers) if n.endswith(suffix)}


def test_one_install_table_covers_every_solver_qpsolvers_knows():
    """Issue 12 item 10: one hint table, the PyPI package where it is not the solver name."""
    assert _qpsolvers_names() <= set(backends.INSTALL)
    hint = backends.install_hint
    assert hint("qpsolvers:highs") == "install it with `pip install highspy`"
    assert hint("highs") == hint("qpsolvers:highs")
    assert hint("qpsolvers:gurobi") == "install it with `pip install gurobipy`"
    assert hint("qpsolvers:copt") == "install it with `pip install coptpy`"
    assert hint("qpsolvers:sip") == "install it with `pip install sip-qp-python`"
    assert hint("qpsolvers:jaxopt_osqp") == "install it with `pip install jaxopt`"
    for name in ("proxsuite", "qpsolvers:proxqp"):
        assert hint(name) == "install it with `pip install proxsuite`"
    for name in ("osqp", "daqp", "quadprog", "clarabel", "piqp", "cvxopt", "ecos", "scs"):
        assert hint(f"qpsolvers:{name}") == f"install it with `pip install {name}`"
    for name in ("hpipm", "qpoases", "qpswift", "nppro"):
        assert hint(f"qpsolvers:{name}").startswith("it has no pip package; get it from ")
    with pytest.raises(qpcom.UnknownNameError, match="quadprog"):
        hint("cplexx")


def test_unknown_backend_lists_every_known_name(monkeypatch):
    with pytest.raises(qpcom.UnknownNameError) as info:
        make_backend("cplexx")
    listed = set(info.value.valid)
    assert set(backends.FAST_PATHS) <= listed
    assert {f"qpsolvers:{n}" for n in _qpsolvers_names()} <= listed
    assert {"qpsolvers:quadprog", "qpsolvers:clarabel", "qpsolvers:piqp"} <= listed
    assert backends.known_backends() == list(info.value.valid)


def test_not_installed_message_uses_the_hint_table(monkeypatch):
    monkeypatch.setattr(backends, "_qpsolvers_solvers", lambda: ["osqp"])
    for name, says in (
        ("qpsolvers:highs", "`pip install highspy`"),
        ("gurobi", "`pip install gurobipy`"),
        ("qpsolvers:hpipm", "no pip package; get it from https://github.com/giaf/hpipm"),
    ):
        with pytest.raises(qpcom.SolverNotInstalledError, match="not installed") as info:
            make_backend(name)
        assert says in str(info.value)
