"""The damped pseudo-inverse, eq. (8) and the two cascades."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_posture, random_tree
from tolerances import EXACT_ATOL, FIRST_ORDER_FACTOR

import qpcom
from qpcom.methods.pseudoinverse import (
    DEFAULT_RANK_TOL,
    cascade_optimal,
    cascade_printed,
    chain_scale,
    dls_pinv,
    inverse_kinetics,
    null_basis,
    null_step,
)


def test_undamped_pinv_is_moore_penrose(rng):
    J = rng.normal(size=(2, 7))
    np.testing.assert_allclose(dls_pinv(J, 0.0), np.linalg.pinv(J), atol=EXACT_ATOL)


def test_undamped_pinv_cuts_a_singular_direction(rng):
    u = rng.normal(size=(2, 1))
    J = u @ rng.normal(size=(1, 5))  # rank 1
    Jp = dls_pinv(J, 0.0)
    np.testing.assert_allclose(J @ Jp @ J, J, atol=EXACT_ATOL)
    np.testing.assert_allclose(Jp @ J @ Jp, Jp, atol=EXACT_ATOL)


def test_damped_pinv_solves_the_tikhonov_problem(rng):
    J = rng.normal(size=(2, 6))
    lam = 0.3
    dx = rng.normal(size=2)
    expected = np.linalg.solve(J.T @ J + lam**2 * np.eye(6), J.T @ dx)
    np.testing.assert_allclose(dls_pinv(J, lam) @ dx, expected, atol=EXACT_ATOL)


def test_null_basis_is_orthonormal_and_annihilated(rng):
    J = rng.normal(size=(3, 8))
    Z = null_basis(J)
    assert Z.shape == (8, 5)
    np.testing.assert_allclose(Z.T @ Z, np.eye(5), atol=EXACT_ATOL)
    np.testing.assert_allclose(J @ Z, 0.0, atol=EXACT_ATOL)


def test_eq8_null_space_step_leaves_com_unchanged_to_first_order(rng):
    model = random_tree(rng, 8, chain=True)
    q = random_posture(rng, model)
    J = model.com_jacobian(q)
    dz = rng.normal(size=model.n)
    dq = inverse_kinetics(J, np.zeros(2), dz)  # pure null-space motion
    np.testing.assert_allclose(J @ dq, 0.0, atol=EXACT_ATOL)
    moves = []
    for eps in (1e-2, 1e-3):
        moves.append(np.linalg.norm(model.com(q + eps * dq) - model.com(q)))
    # second order: dividing the step by 10 divides the CoM motion by about 100
    assert moves[1] <= moves[0] / FIRST_ORDER_FACTOR**2 * 1.5
    assert moves[1] > 0


def _random_levels(rng, model, q, k):
    """k task levels on a random tree: CoM, then effectors on random bodies."""
    fr = model.frames(q)
    tasks = [qpcom.CoMTask(rng.normal(size=2))] + [
        qpcom.EffectorTask(rng.normal(size=2), body=int(rng.integers(model.n)))
        for _ in range(k - 1)
    ]
    evals = [t.evaluate(model, fr) for t in tasks]
    return [J for _, J in evals], [0.05 * e / np.linalg.norm(e) for e, _ in evals]


@pytest.mark.parametrize("levels", [1, 2, 3])
@pytest.mark.parametrize("damping", [0.0, 0.05])
def test_lower_levels_never_change_what_higher_levels_achieve(rng, levels, damping):
    model = random_tree(rng, 9)
    q = random_posture(rng, model)
    Js, dxs = _random_levels(rng, model, q, levels)
    dz = rng.normal(size=model.n)
    full = cascade_optimal(Js, dxs, dz, damping)
    for k in range(1, levels + 1):
        upper_only = cascade_optimal(Js[:k], dxs[:k], None, damping)
        for J in Js[:k]:
            np.testing.assert_allclose(J @ full, J @ upper_only, atol=EXACT_ATOL)


def test_optimal_cascade_matches_the_projector_formula(rng):
    """Δθ₂ = Δθ₁ + (J₂P₁)⁺(Δx₂ − J₂Δθ₁) + P₁₂Δz, written with explicit projectors."""
    model = random_tree(rng, 9)
    q = random_posture(rng, model)
    (J1, J2), (x1, x2) = _random_levels(rng, model, q, 2)
    dz = rng.normal(size=model.n)
    lam = 0.02
    d1 = dls_pinv(J1, lam) @ x1
    P1 = np.eye(model.n) - np.linalg.pinv(J1) @ J1
    d2 = d1 + dls_pinv(J2 @ P1, lam) @ (x2 - J2 @ d1)
    J12 = np.vstack((J1, J2))
    P12 = np.eye(model.n) - np.linalg.pinv(J12) @ J12
    np.testing.assert_allclose(
        cascade_optimal([J1, J2], [x1, x2], dz, lam), d2 + P12 @ dz, atol=EXACT_ATOL
    )


def test_printed_cascade_is_eq9(rng):
    model = random_tree(rng, 9)
    q = random_posture(rng, model)
    (Je, JG), (xe, xg) = _random_levels(rng, model, q, 2)
    dz = rng.normal(size=model.n)
    Pe = np.eye(model.n) - np.linalg.pinv(Je) @ Je
    PG = np.eye(model.n) - np.linalg.pinv(JG) @ JG
    expected = np.linalg.pinv(Je) @ xe + Pe @ (np.linalg.pinv(JG) @ xg + PG @ dz)
    np.testing.assert_allclose(
        cascade_printed([Je, JG], [xe, xg], dz, 0.0), expected, atol=1e3 * EXACT_ATOL
    )


def test_printed_cascade_is_not_optimal_when_tasks_conflict(rng):
    """Eq. (9) does not minimise the second level in the first level's null space."""
    model = random_tree(rng, 9)
    q = random_posture(rng, model)
    Js, dxs = _random_levels(rng, model, q, 2)
    opt = cascade_optimal(Js, dxs, None, 0.0)
    printed = cascade_printed(Js, dxs, None, 0.0)
    np.testing.assert_allclose(Js[0] @ printed, Js[0] @ opt, atol=EXACT_ATOL)  # same first level
    assert np.linalg.norm(Js[1] @ opt - dxs[1]) < np.linalg.norm(Js[1] @ printed - dxs[1])


@pytest.mark.parametrize("levels", [1, 2, 3, 4])
def test_the_null_chain_spans_the_null_space_of_the_stack(rng, levels):
    """``Z_k = Z_{k-1} N_k`` level by level is an orthonormal basis of the null space of
    ``[J_1; …; J_k]``: the stacked SVD's projector and dimension."""
    model = random_tree(rng, 9)
    q = random_posture(rng, model)
    Js, _ = _random_levels(rng, model, q, min(levels, 3))
    if levels == 4:  # a level the ones above span: it adds no rank
        Js.append(rng.normal(size=(2, len(Js))) @ np.vstack([J[:1] for J in Js]))
    Z, scale = None, 0.0
    for k, J in enumerate(Js):
        N, scale = null_step(J if Z is None else J @ Z, scale, DEFAULT_RANK_TOL)
        Z = N if Z is None else Z @ N
        stack = np.vstack(Js[: k + 1])
        np.testing.assert_allclose(Z.T @ Z, np.eye(Z.shape[1]), atol=EXACT_ATOL)
        P = np.eye(model.n) - np.linalg.pinv(stack) @ stack
        np.testing.assert_allclose(Z @ Z.T, P, atol=EXACT_ATOL)
        assert Z.shape[1] == null_basis(stack).shape[1]


@pytest.mark.parametrize("size", [1.0, 1e2, 1e4, 1e6])
@pytest.mark.parametrize("damping", [0.0, 0.01])
def test_a_level_repeated_to_rounding_adds_no_rank(rng, size, damping):
    """A copy of a level, of any size, that differs from it by rounding is spanned by it:
    relative to the chain's scale (which holds the copy's own size) its ``J Z`` is
    rounding, so it adds neither rank nor a step, damped or not."""
    model = random_tree(rng, 9)
    q = random_posture(rng, model)
    (J1,), (x1,) = _random_levels(rng, model, q, 1)
    J2 = size * J1 * (1.0 + 4e-16 * rng.standard_normal(J1.shape))
    Z1, scale = null_step(J1, 0.0, DEFAULT_RANK_TOL)
    scale = chain_scale(scale, J2)
    Z2 = Z1 @ null_step(J2 @ Z1, scale, DEFAULT_RANK_TOL)[0]
    assert Z2.shape == Z1.shape
    dz = rng.normal(size=model.n)
    np.testing.assert_allclose(
        cascade_optimal([J1, J2], [x1, size * x1], dz, damping),
        cascade_optimal([J1], [x1], dz, damping),
        atol=EXACT_ATOL,
    )


@pytest.mark.parametrize(("part", "ranked"), [(1e-9, True), (1e-11, False)])
def test_a_level_counts_its_part_off_the_levels_above(part, ranked):
    """The rank rule below the first level: the part of ``J_k`` off the levels above
    (``J_k Z``) counts where it is above ``rank_tol`` times the chain's scale (here
    ``|J_2| = 100``), however small the stack's own last singular value (``part / 100``:
    the stacked SVD of 0.3.1 dropped both)."""
    J1, J2 = np.array([[1.0, 0.0]]), np.array([[100.0, part]])
    Z1, scale = null_step(J1, 0.0, DEFAULT_RANK_TOL)
    scale = chain_scale(scale, J2)
    N, _ = null_step(J2 @ Z1, scale, DEFAULT_RANK_TOL)
    assert N.shape[1] == (0 if ranked else 1)
    dq = cascade_optimal([J1, J2], [np.array([0.1]), np.array([10.0])], np.array([0.0, 0.3]))
    # ranked: the second level meets its target and leaves no freedom to the posture
    assert dq[1] == pytest.approx(0.0 if ranked else 0.3, abs=EXACT_ATOL)
