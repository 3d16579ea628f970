"""The model and its Jacobians: finite differences, augmented bodies, a plain mean."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_posture, random_tree
from tolerances import EXACT_ATOL, FD_ATOL, FD_RTOL, FD_STEP

import qpcom
from qpcom.kinematics import kinetic_jacobian_augmented


def central_difference(fun, q: np.ndarray) -> np.ndarray:
    """Central finite-difference Jacobian of ``fun`` at ``q``, shape (m, n)."""
    cols = []
    for j in range(q.size):
        dq = np.zeros_like(q)
        dq[j] = FD_STEP
        cols.append((np.atleast_1d(fun(q + dq)) - np.atleast_1d(fun(q - dq))) / (2 * FD_STEP))
    return np.column_stack(cols)


def plain_com(model: qpcom.PlanarTree, q: np.ndarray) -> np.ndarray:
    """CoM by an independent loop: walk the tree, place every segment and point mass."""
    n = model.n
    phi = np.zeros(n)
    origin = np.zeros((n, 2))
    for i in range(n):
        p = model.parents[i]
        if p < 0:
            phi[i] = q[i]
            origin[i] = model.base + model.offsets[i]
        else:
            phi[i] = phi[p] + q[i]
            c, s = np.cos(phi[p]), np.sin(phi[p])
            ox, oy = model.offsets[i]
            origin[i] = origin[p] + [c * ox - s * oy, s * ox + c * oy]

    def world(i, local):
        c, s = np.cos(phi[i]), np.sin(phi[i])
        return origin[i] + [c * local[0] - s * local[1], s * local[0] + c * local[1]]

    total, moment = 0.0, np.zeros(2)
    for i in range(n):
        total += model.masses[i]
        moment += model.masses[i] * world(i, model.coms[i])
    for pm in model.point_masses:
        total += pm.mass
        moment += pm.mass * world(pm.body, pm.point)
    return moment / total


@pytest.mark.parametrize("chain", [True, False], ids=["chain", "tree"])
def test_com_is_the_mass_weighted_mean(rng, chain):
    model = random_tree(rng, 7, chain=chain)
    q = random_posture(rng, model)
    np.testing.assert_allclose(model.com(q), plain_com(model, q), atol=EXACT_ATOL)


@pytest.mark.parametrize("chain", [True, False], ids=["chain", "tree"])
def test_kinetic_jacobian_matches_finite_differences(rng, chain):
    model = random_tree(rng, 8, chain=chain)
    q = random_posture(rng, model)
    np.testing.assert_allclose(
        model.com_jacobian(q), central_difference(model.com, q), atol=FD_ATOL, rtol=FD_RTOL
    )


@pytest.mark.parametrize("chain", [True, False], ids=["chain", "tree"])
def test_kinetic_jacobian_equals_augmented_body_form(rng, chain):
    """Eq. (7) built literally from augmented bodies equals the subtree-sum form."""
    model = random_tree(rng, 9, chain=chain)
    q = random_posture(rng, model)
    np.testing.assert_allclose(
        kinetic_jacobian_augmented(model, q), model.com_jacobian(q), atol=EXACT_ATOL
    )


def test_augmented_body_of_the_root_is_the_whole_figure(rng):
    model = random_tree(rng, 6, chain=True)
    q = random_posture(rng, model)
    ma, ga = model.augmented_bodies(q)
    np.testing.assert_allclose(ma[0], model.total_mass, atol=EXACT_ATOL)
    np.testing.assert_allclose(ga[0], model.com(q), atol=EXACT_ATOL)


@pytest.mark.parametrize("chain", [True, False], ids=["chain", "tree"])
def test_effector_jacobians_match_finite_differences(rng, chain):
    model = random_tree(rng, 8, chain=chain)
    q = random_posture(rng, model)
    for body in range(model.n):
        point = rng.normal(0, 0.3, 2)
        np.testing.assert_allclose(
            model.effector_jacobian(q, body, point),
            central_difference(lambda x, b=body, p=point: model.effector(x, b, p), q),
            atol=FD_ATOL,
            rtol=FD_RTOL,
        )
        np.testing.assert_allclose(
            model.orientation_jacobian(q, body),
            central_difference(lambda x, b=body: model.orientation(x, b), q),
            atol=FD_ATOL,
            rtol=FD_RTOL,
        )


@pytest.mark.parametrize("chain", [True, False], ids=["chain", "tree"])
def test_task_curvatures_match_finite_differences(rng, chain):
    """The Newton finish's Hessian terms: d/dq (J^T r) with r held fixed."""
    model = random_tree(rng, 7, chain=chain)
    q = random_posture(rng, model)
    r = rng.normal(size=2)
    tasks = [
        qpcom.CoMTask([0.0, 0.0]),
        qpcom.EffectorTask([0.0, 0.0], body=int(rng.integers(model.n))),
    ]
    for task in tasks:
        curvature = task.curvature(model, model.frames(q), r)

        def jtr(x, t=task):
            return t.evaluate(model, model.frames(x))[1].T @ r

        np.testing.assert_allclose(
            curvature, central_difference(jtr, q), atol=FD_ATOL, rtol=FD_RTOL
        )


def test_two_link_forward_kinematics_is_analytic():
    sc = qpcom.scenario("two-link")
    q = np.radians([135.0, -90.0])
    a1, a2 = q[0], q[0] + q[1]
    np.testing.assert_allclose(
        sc.model.effector(q), [np.cos(a1) + np.cos(a2), np.sin(a1) + np.sin(a2)], atol=EXACT_ATOL
    )
    np.testing.assert_allclose(
        sc.model.com(q),
        [0.75 * np.cos(a1) + 0.25 * np.cos(a2), 0.75 * np.sin(a1) + 0.25 * np.sin(a2)],
        atol=EXACT_ATOL,
    )


def test_arm3_com_at_zero_posture():
    """Rods of mass 1 at x = 0.5, 1.5, 2.5 and a point mass 3 at x = 3: G = 13.5 / 6."""
    model = qpcom.scenario("arm3").model
    np.testing.assert_allclose(model.com(np.zeros(3)), [2.25, 0.0], atol=EXACT_ATOL)


def test_limit_state_names_each_joint():
    model = qpcom.scenario("arm3").model
    q = np.array([model.upper[0], 0.0, model.lower[2]])
    np.testing.assert_array_equal(model.limit_state(q), [1, 0, -1])
