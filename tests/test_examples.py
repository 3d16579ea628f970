"""The examples run headless and do what they say."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
from tolerances import POSITION_ATOL, QP_BORDER_ATOL, STATIONARITY

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def test_quickstart(tmp_path):
    out = runpy.run_path(str(EXAMPLES / "quickstart.py"))["main"](str(tmp_path))
    assert out["figure"].exists() and out["figure"].stat().st_size > 0
    res = out["results"]["cic-active"]
    assert res.converged and res.max_stationarity <= STATIONARITY
    assert all(p.status == "converged" for p in out["outline"].points)


def test_own_model():
    out = runpy.run_path(str(EXAMPLES / "own_model.py"))["main"]()
    a, b = out["cic-active"], out["qp"]
    assert a.converged and b.converged
    # foot held (first level) by both; both end on the same stationary CoM distance
    assert a.error_norms[0] < POSITION_ATOL and b.error_norms[0] < POSITION_ATOL
    np.testing.assert_allclose(a.error_norms[1], b.error_norms[1], atol=QP_BORDER_ATOL)
