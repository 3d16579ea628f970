"""The back-end registry: what is installed, presets in native names, typed errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from tolerances import QP_PROXSUITE_ATOL

import qpcom
from qpcom.methods.qp import backends
from qpcom.methods.qp.backends import LevelQP, make_backend, native_settings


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
    step = qpcom.methods.qp.formulations._solve_level(
        make_backend(name, "default"), level, backends.PRESETS["default"]
    )
    assert step["ok"]
    np.testing.assert_allclose(step["y"], np.clip(c, lo, hi), rtol=0, atol=QP_PROXSUITE_ATOL)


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
