"""Shared fixtures: seeded random chains and trees."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import qpcom


def random_tree(rng: np.random.Generator, n: int, *, chain: bool = False) -> qpcom.PlanarTree:
    """A random planar tree (or chain) with point masses and some unlimited joints."""
    parents = (
        np.arange(n) - 1
        if chain
        else np.array([-1] + [int(rng.integers(-1, i)) for i in range(1, n)])
    )
    lengths = rng.uniform(0.1, 1.0, n)
    masses = rng.uniform(0.1, 2.0, n)
    lower = rng.uniform(-2.0, -0.2, n)
    upper = rng.uniform(0.2, 2.0, n)
    free = rng.random(n) < 0.25
    lower[free], upper[free] = -np.inf, np.inf
    coms = np.column_stack((lengths * rng.uniform(0, 1, n), rng.normal(0, 0.05, n)))
    pms = [
        (int(rng.integers(0, n)), tuple(rng.normal(0, 0.5, 2)), float(rng.uniform(0.1, 3.0)))
        for _ in range(2)
    ]
    return qpcom.PlanarTree(
        parents,
        lengths,
        masses,
        lower,
        upper,
        coms=coms,
        point_masses=pms,
        base=rng.normal(0, 0.5, 2),
    )


def random_posture(rng: np.random.Generator, model: qpcom.PlanarTree) -> np.ndarray:
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    return rng.uniform(lo, hi)


@pytest.fixture(params=[0, 1, 2, 3, 4, 5], ids=lambda s: f"seed{s}")
def rng(request) -> np.random.Generator:
    return np.random.default_rng(request.param)


# The fields issue 4 requires in every border-point record of `qpcom compare --format json`.
ISSUE_POINT_FIELDS = frozenset(
    {
        "scenario",
        "method",
        "backend",
        "protocol",
        "goal",
        "q",
        "point",
        "status",
        "steps",
        "seconds",
        "stationarity",
        "reference_distance",
        "global_error",
    }
)


@pytest.fixture(scope="session")
def arm3_reference(tmp_path_factory):
    """arm3 and a small independent reference region of it, built once per session."""
    from qpcom.region.reference import reference_region

    sc = qpcom.scenario("arm3")
    ref = reference_region(
        sc,
        resolution=40,
        samples=8000,
        check_goals=8,
        cache_dir=tmp_path_factory.getbasetemp() / "qpcom-arm3-ref",
    )
    return sc, ref


def run_comparison(script: str, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``comparisons/<script>`` with ``args`` in a fresh interpreter; its output captured."""
    path = Path(__file__).resolve().parents[1] / "comparisons" / script
    return subprocess.run(
        [sys.executable, str(path), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
