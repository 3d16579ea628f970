"""arm20-fixed-end through the QP: the lower level's degenerate QPs never fail when solvable.

Below the held tip the CoM level is ``lo <= Z y <= hi`` with ``Z`` (20, 18) orthonormal:
dependent rows, many of them active at once, a level of size ~1e-2. On this scenario the
QP route used to end steps as Status.FAILED although every level QP is feasible (the zero
step) and strictly convex: ProxSuite declared "primal infeasible" (its relative 1e-4
infeasibility test), then stopped "solved" 1e-2 rad from the optimum (absolute eps_abs on a
small objective), and OSQP stopped 3e-6 inside an active bound; the active-set polish did
not recover those. These tests replay that, and check the polish on its own.
"""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import QP_BOX_ATOL, QP_PROXSUITE_ATOL

import qpcom
from qpcom.methods.pseudoinverse import null_basis
from qpcom.methods.qp import backends, levels
from qpcom.methods.qp.backends.base import LevelQP
from qpcom.region import border
from qpcom.result import Status

# Radial goals of the default 16-goal outline whose solves failed before the fix (ProxSuite:
# 0, 1, 5, 9, 11, 13 at successive stages of it; OSQP: 10, 11), each solved long enough to
# pass the steps where they failed (1 to 70).
FAILED_GOALS = (0, 1, 5, 9, 10, 11, 13)
STEPS = 80


@pytest.fixture(scope="module")
def fixed_end():
    sc = qpcom.scenario("arm20-fixed-end")
    return sc, border.radial_goals(sc, 16)


@pytest.mark.parametrize("backend", ["proxsuite", "osqp"])
def test_fixed_end_steps_never_fail(fixed_end, backend):
    sc, goals = fixed_end
    for i in FAILED_GOALS:
        res = qpcom.solve(
            sc.model,
            sc.with_com_goal(goals[i]),
            sc.q0,
            method="qp",
            backend=backend,
            finish=None,
            max_iters=STEPS,
            **sc.solve_options,
        )
        assert res.status != Status.FAILED, (i, res.info.get("reason"))
        assert np.all(res.q >= sc.model.lower - QP_BOX_ATOL)
        assert np.all(res.q <= sc.model.upper + QP_BOX_ATOL)


def _degenerate_level(rng: np.random.Generator, scale: float) -> LevelQP:
    """A lower level like arm20-fixed-end's: rows ``Z y`` of a null space, lo <= 0 <= hi,
    some bounds exactly 0 (joints on a limit), objective of size ``scale``."""
    n, r = 20, 2
    Z = null_basis(rng.normal(size=(r, n)), 1e-12)
    J = rng.normal(size=(2, n)) @ Z
    H = scale * (J.T @ J + 1e-2 * np.eye(n - r))
    g = -scale * 1e-2 * (J.T @ rng.normal(size=2))
    lo = -0.02 * rng.uniform(0.0, 1.0, n)
    hi = 0.02 * rng.uniform(0.0, 1.0, n)
    lo[rng.uniform(size=n) < 0.2] = 0.0
    return LevelQP(H, g, Z, lo, hi)


def test_refined_active_set_is_certified_from_any_start():
    """The refinement ends at a KKT point (proof of optimality of a convex QP), whether it
    starts near the optimum, far from it, or from nothing (NaN: the zero step)."""
    rng = np.random.default_rng(3)
    preset = backends.PRESETS["high"]
    for _ in range(30):
        level = _degenerate_level(rng, 1.0)
        for y0 in (
            rng.normal(size=level.p) * 1e-3,
            np.zeros(level.p),
            np.full(level.p, np.nan),
        ):
            (y, z), *rest = list(levels.refine_active_set(level, y0))
            assert not rest
            cert = levels.certify(level, y, z)
            assert cert.within(preset), cert


def test_proxsuite_answer_does_not_depend_on_the_objective_size():
    """The same level with its objective multiplied by 1e-3 (the size of arm20-fixed-end's
    lower level) gets the same ProxSuite answer: its eps_abs is relative to the level's size
    (unscaled, measured: answers 1e-6 .. 1e-4 apart). After the polish, the level's answer
    equals the exact optimum (the refinement's KKT point) to the issue's bound."""
    be = backends.make_backend("proxsuite", "default")
    preset = backends.PRESETS["default"]
    for seed in range(10):
        unit = _degenerate_level(np.random.default_rng(seed), 1.0)
        small = _degenerate_level(np.random.default_rng(seed), 1e-3)
        a_unit, a_small = be.solve(unit), be.solve(small)
        assert a_unit.solved and a_small.solved, (a_unit.status, a_small.status)
        np.testing.assert_allclose(a_small.y, a_unit.y, atol=QP_PROXSUITE_ATOL, rtol=0)
        out = levels.solve_level(be, small, preset)
        assert out.ok
        (y, _), *_ = list(levels.refine_active_set(small, out.y))
        np.testing.assert_allclose(out.y, y, atol=QP_PROXSUITE_ATOL, rtol=0)
