"""The ``Jlog6`` / ``Jexp6`` series qpcom sums where Pinocchio's closed forms lose digits.

Checked against an independent form: ``Jexp6(ξ) = ∫₀¹ exp(-s ad(ξ)) ds``, the top-right
block of the matrix exponential of ``[[-ad(ξ), I], [0, 0]]`` (scipy's ``expm``), and
``Jlog6(exp ξ) = Jexp6(ξ)⁻¹``; the trailing terms the sum leaves out change nothing.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from tolerances import EXACT_ATOL

from qpcom import robot
from qpcom.robot import _JEXP6_SERIES, _JLOG6_SERIES, ROUGH_ANGLE, TAYLOR_ANGLE, _twist_series


def _ad(xi: np.ndarray) -> np.ndarray:
    def hat(v):
        return np.array(((0.0, -v[2], v[1]), (v[2], 0.0, -v[0]), (-v[1], v[0], 0.0)))

    A = np.zeros((6, 6))
    A[:3, :3] = A[3:, 3:] = hat(xi[3:])
    A[:3, 3:] = hat(xi[:3])
    return A


def _jexp6(xi: np.ndarray) -> np.ndarray:
    M = np.zeros((12, 12))
    M[:6, :6] = -_ad(xi)
    M[:6, 6:] = np.eye(6)
    return scipy.linalg.expm(M)[:6, 6:]


twists = st.tuples(
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(
        lambda w: np.linalg.norm(w) > 0.1
    ),
    st.floats(np.log(TAYLOR_ANGLE), np.log(ROUGH_ANGLE)),
)


@settings(max_examples=60, deadline=None)
@given(twists)
def test_the_series_are_jexp6_and_its_inverse(twist):
    rho, w, log_angle = twist
    w = np.asarray(w) * (np.exp(log_angle) / np.linalg.norm(w))
    xi = np.concatenate((rho, w))
    reference = _jexp6(xi)
    np.testing.assert_allclose(_twist_series(_JEXP6_SERIES, xi), reference, rtol=0, atol=EXACT_ATOL)
    np.testing.assert_allclose(
        _twist_series(_JLOG6_SERIES, xi) @ reference, np.eye(6), rtol=0, atol=EXACT_ATOL
    )


@pytest.mark.parametrize("coefficients", [_JEXP6_SERIES, _JLOG6_SERIES], ids=["jexp6", "jlog6"])
def test_the_terms_left_out_change_nothing(monkeypatch, coefficients):
    rng = np.random.default_rng(7)
    for angle in (TAYLOR_ANGLE, 1e-3, 0.999 * ROUGH_ANGLE):
        w = rng.normal(size=3)
        xi = np.concatenate((rng.normal(size=3), angle * w / np.linalg.norm(w)))
        short = _twist_series(coefficients, xi)
        monkeypatch.setattr(robot, "SERIES_DROP", 0.0)
        full = _twist_series(coefficients, xi)
        monkeypatch.undo()
        np.testing.assert_allclose(short, full, rtol=0, atol=1e-16)
