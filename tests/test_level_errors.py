"""Every stack solve records each level's error after every step: no silent drift."""

from __future__ import annotations

import numpy as np
import pytest

import qpcom
from tests.tolerances import HELD_RTOL


@pytest.fixture(scope="module")
def fixed_end():
    return qpcom.scenario("arm20-fixed-end")


def test_level_errors_are_recorded_for_a_stack_and_read_by_drift(fixed_end):
    sc = fixed_end
    res = qpcom.solve(sc.model, sc.with_com_goal([0.5, 0.3]), sc.q0, "cic-active", finish=None,
                      **sc.solve_options)  # fmt: skip
    h = res.level_errors
    assert h.shape[1] == 2 and res.iterations <= h.shape[0] <= res.iterations + 1
    np.testing.assert_allclose(h[-1], res.error_norms, rtol=0, atol=1e-15)
    assert h[0, 0] <= HELD_RTOL * sc.model.reach  # the tip starts held
    # The raw two-row CIC loop lets the held tip go while it clamps joints: on the record.
    assert res.drift[0] == pytest.approx(h[:, 0].max() - h[0, 0], abs=0)
    assert res.drift[0] > HELD_RTOL * sc.model.reach
    assert "drift=" in repr(res)


@pytest.mark.parametrize("method", ["cic-active", "qp"])
def test_the_default_finish_never_lets_a_satisfiable_first_level_drift(fixed_end, method):
    sc = fixed_end
    for goal in ([0.5, 0.3], [0.9, -0.2], [0.6, 0.0]):
        res = qpcom.solve(sc.model, sc.with_com_goal(goal), sc.q0, method, **sc.solve_options)
        assert res.converged
        assert res.drift[0] <= HELD_RTOL * sc.model.reach
        assert res.error_norms[0] <= HELD_RTOL * sc.model.reach


def test_a_single_level_records_nothing():
    sc = qpcom.scenario("arm20")
    res = qpcom.solve(sc.model, sc.with_com_goal([0.3, 0.9]), sc.q0, max_iters=5)
    assert res.level_errors.shape[0] == 0 and res.drift == []
