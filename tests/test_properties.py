"""Invariants over random trees, stacks and goals (property-based, hypothesis)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from test_model import central_difference, plain_com
from tolerances import EXACT_ATOL, FD_ATOL, FD_RTOL, LIMIT_SLACK

import qpcom

SEEDS = st.integers(0, 2**32 - 1)
SIZES = st.integers(1, 8)
PROPERTY = settings(max_examples=60, deadline=None, derandomize=True)


def tree_with_offsets(seed: int, n: int, chain: bool) -> qpcom.PlanarTree:
    """A random tree whose every joint, roots included, has its own origin offset."""
    rng = np.random.default_rng(seed)
    parents = np.arange(n) - 1 if chain else [-1] + [int(rng.integers(-1, i)) for i in range(1, n)]
    lengths = rng.uniform(0.1, 1.0, n)
    lower = rng.uniform(-2.0, -0.1, n)
    upper = rng.uniform(0.1, 2.0, n)
    free = rng.random(n) < 0.2
    lower[free], upper[free] = -np.inf, np.inf
    return qpcom.PlanarTree(
        parents,
        lengths,
        rng.uniform(0.1, 2.0, n),
        lower,
        upper,
        coms=np.column_stack((rng.uniform(-0.5, 1.0, n), rng.normal(0, 0.2, n))),
        offsets=rng.normal(0, 0.7, (n, 2)),
        point_masses=[(int(rng.integers(0, n)), tuple(rng.normal(0, 0.5, 2)), 1.5)],
        base=rng.normal(0, 0.5, 2),
    )


def posture(seed: int, model: qpcom.PlanarTree) -> np.ndarray:
    rng = np.random.default_rng(seed + 1)
    lo = np.where(np.isfinite(model.lower), model.lower, -np.pi)
    hi = np.where(np.isfinite(model.upper), model.upper, np.pi)
    return rng.uniform(lo, hi)


@PROPERTY
@given(SEEDS, SIZES, st.booleans())
def test_com_is_the_mass_weighted_mean_with_offsets_everywhere(seed, n, chain):
    model = tree_with_offsets(seed, n, chain)
    q = posture(seed, model)
    np.testing.assert_allclose(model.com(q), plain_com(model, q), atol=EXACT_ATOL)


@PROPERTY
@given(SEEDS, SIZES, st.booleans())
def test_com_jacobian_is_the_derivative_with_offsets_everywhere(seed, n, chain):
    model = tree_with_offsets(seed, n, chain)
    q = posture(seed, model)
    np.testing.assert_allclose(
        model.com_jacobian(q), central_difference(model.com, q), rtol=FD_RTOL, atol=FD_ATOL
    )


@settings(max_examples=25, deadline=None, derandomize=True)
@given(SEEDS, SIZES, st.sampled_from(["naive", "cic", "cic-clamp", "cic-active", "qp"]))
def test_limits_are_never_violated(seed, n, method):
    model = tree_with_offsets(seed, n, chain=seed % 2 == 0)
    q0 = posture(seed, model)
    rng = np.random.default_rng(seed + 2)
    goal = model.com(q0) + rng.normal(0, 1.5, 2) * model.reach
    res = qpcom.solve(model, [qpcom.CoMTask(goal)], q0, method=method, max_iters=40)
    assert res.status is not qpcom.Status.FAILED
    assert np.all(res.q >= model.lower - LIMIT_SLACK)
    assert np.all(res.q <= model.upper + LIMIT_SLACK)


def test_the_model_and_tasks_copy_what_the_caller_hands_them():
    lengths = np.array([1.0, 1.0, 1.0])
    lower, upper = np.full(3, -1.0), np.full(3, 1.0)
    offsets = np.array([[0.0, 0.5], [1.0, 0.0], [1.0, 0.0]])
    model = qpcom.PlanarChain(lengths, np.ones(3), lower, upper, offsets=offsets)
    before = (model.com(np.zeros(3)), model.effector(np.zeros(3)))
    lengths[:] = 5.0
    lower[:] = 2.0
    offsets[:] = 9.0
    np.testing.assert_array_equal(model.com(np.zeros(3)), before[0])
    np.testing.assert_array_equal(model.effector(np.zeros(3)), before[1])
    assert np.all(model.lower == -1.0)
    goal = np.array([0.5, 0.5])
    task = qpcom.CoMTask(goal)
    goal[:] = 7.0
    np.testing.assert_array_equal(task.goal, [0.5, 0.5])
