"""The independent reference region: arm3 against an exhaustive grid over the joint box."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import random_posture, random_tree
from tolerances import DISTANCE_ATOL, EXACT_ATOL, OUTLINE_PIXELS

import qpcom
from qpcom.errors import InvalidInputError
from qpcom.region.metrics import hausdorff
from qpcom.region.problem import INSIDE_TOL, RegionProblem
from qpcom.region.reference import reference_region
from qpcom.scenarios import chain_scenario

GRID = 41  # per joint: 68921 postures


@pytest.fixture(scope="module")
def arm3(arm3_reference):
    sc, ref = arm3_reference
    m = sc.model
    axes = [np.linspace(m.lower[i], m.upper[i], GRID) for i in range(3)]
    Q = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    X = np.array([m.com(q) for q in Q[::7]])  # the model's own kinematics, every 7th
    Xall = RegionProblem(m, sc.tasks).values(Q)
    # |G(θ) - G(θ_grid)| <= Σ_j max|J_j| h_j / 2 for the nearest grid posture
    J = np.array([np.linalg.norm(m.com_jacobian(q), axis=0) for q in Q[::97]]).max(axis=0)
    bound = float(np.sum(J * (m.upper - m.lower) / (GRID - 1) / 2)) * 1.05
    return sc, ref, Q, Xall, X, bound


def test_batch_kinematics_match_the_model(rng):
    model = random_tree(rng, 6)
    tasks = [qpcom.EffectorTask([0.0, 0.0], body=3, point=(0.2, -0.1)), qpcom.CoMTask([0, 0])]
    prob = RegionProblem(model, tasks)
    Q = np.array([random_posture(rng, model) for _ in range(5)])
    x, Jx, h, Jh = prob.evaluate(Q)
    for i, q in enumerate(Q):
        np.testing.assert_allclose(x[i], model.com(q), atol=EXACT_ATOL)
        np.testing.assert_allclose(Jx[i], model.com_jacobian(q), atol=EXACT_ATOL)
        np.testing.assert_allclose(h[i], model.effector(q, 3, (0.2, -0.1)), atol=EXACT_ATOL)
        np.testing.assert_allclose(
            Jh[i], model.effector_jacobian(q, 3, (0.2, -0.1)), atol=EXACT_ATOL
        )


def test_batch_values_match_model_on_grid(arm3):
    _, _, Q, Xall, X, _ = arm3
    np.testing.assert_allclose(Xall[::7], X, atol=EXACT_ATOL)


def test_distance_against_exhaustive_grid(arm3):
    sc, ref, _, Xall, _, bound = arm3
    from scipy.spatial import cKDTree

    tree = cKDTree(Xall)
    c = ref.centroid
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False) + 0.1
    far = c + 2.5 * np.column_stack((np.cos(a), np.sin(a)))
    xs, ys = ref.centres()
    oy, ox = np.nonzero(np.isfinite(ref.dist) & ~ref.raster)
    near = np.column_stack((xs[ox], ys[oy]))[:: max(1, len(ox) // 12)]
    goals = np.concatenate((far, near))
    d_ref = ref.distance(goals)
    d_grid = tree.query(goals)[0]
    # the reference is never worse than the best grid posture, and the grid is within
    # its interpolation bound of the reference
    assert np.all(d_ref <= d_grid + DISTANCE_ATOL)
    assert np.all(d_grid - d_ref <= bound)
    assert np.all(d_ref[: len(far)] > 0)


def test_raster_against_exhaustive_grid(arm3):
    _, ref, _, Xall, _, bound = arm3
    from scipy import ndimage
    from scipy.spatial import cKDTree

    iy, ix, ok = ref.pixel_of(Xall)
    assert ok.all()
    grown = ndimage.binary_dilation(ref.raster, structure=np.ones((3, 3), bool))
    # every grid image lies in an inside pixel or next to one
    assert grown[iy, ix].all()
    # every inside centre has a grid image within the grid's interpolation bound
    xs, ys = ref.centres()
    ry, rx = np.nonzero(ref.raster)
    d = cKDTree(Xall).query(np.column_stack((xs[rx], ys[ry])))[0]
    assert d.max() <= bound


def test_inside_points_have_zero_distance(arm3):
    _, ref, _, Xall, _, _ = arm3
    pts = Xall[np.random.default_rng(0).choice(len(Xall), 6, replace=False)]
    assert np.all(ref.distance(pts) == 0.0)
    assert np.all(ref.contains(pts, exact=True))


def test_outline_points_are_on_the_border(arm3):
    sc, ref, _, _, _, _ = arm3
    B = ref.outline_points()
    assert len(B) > 20
    # they are reachable ...
    prob = RegionProblem(sc.model, sc.tasks)
    np.testing.assert_allclose(prob.values(ref.boundary_q), B, atol=EXACT_ATOL)
    # ... and the raster's outline runs along them
    lines = ref.outline()
    assert all(np.allclose(ln[0], ln[-1]) for ln in lines)
    assert hausdorff(lines, B) <= OUTLINE_PIXELS * ref.pixel * np.sqrt(2)


def test_own_accuracy_is_measured(arm3):
    _, ref, *_ = arm3
    acc = ref.accuracy
    assert acc["check_goals"] == 8
    assert acc["check_max_abs_difference"] <= DISTANCE_ATOL
    assert acc["hit_pixel_max_distance_over_pixel"] <= np.sqrt(0.5)
    assert "raster" in ref.method and ref.pixel > 0


def test_cache_reused_and_rebuilt_on_change(tmp_path):
    sc = chain_scenario([1.0, 0.5], [1.0, 1.0], [-30, -60], [30, 60], name="tiny")
    kw = dict(resolution=16, samples=400, check_goals=0, cache_dir=tmp_path)
    r1 = reference_region(sc, **kw)
    r2 = reference_region(sc, **kw)
    assert r1.key == r2.key
    np.testing.assert_array_equal(r1.raster, r2.raster)
    np.testing.assert_array_equal(r1.boundary, r2.boundary)
    assert len(list(tmp_path.glob("*.npz"))) == 1
    sc2 = chain_scenario([1.0, 0.5], [1.0, 1.0], [-30, -61], [30, 60], name="tiny")
    r3 = reference_region(sc2, **kw)
    assert r3.key != r1.key
    assert len(list(tmp_path.glob("*.npz"))) == 2
    # a moved goal of the same stack does not change the region
    sc3 = chain_scenario([1.0, 0.5], [1.0, 1.0], [-30, -60], [30, 60], name="tiny")
    sc3.tasks = sc3.with_com_goal([5.0, 5.0])
    assert reference_region(sc3, **kw).key == r1.key


def test_fixed_end_region_respects_the_constraint(tmp_path):
    sc = chain_scenario(
        [0.25] * 4, [1.0] * 4, [-40] * 4, [40] * 4, q0_deg=[30, 30, -30, -30], name="fix4"
    )
    sc.tasks = [qpcom.EffectorTask(sc.model.effector(sc.q0)), qpcom.CoMTask([0.0, 0.0])]
    ref = reference_region(sc, resolution=16, samples=1000, check_goals=0, cache_dir=tmp_path)
    prob = RegionProblem(sc.model, sc.tasks)
    _, _, h, _ = prob.evaluate(ref.boundary_q, jac=False)
    assert np.abs(h).max() <= 1e3 * INSIDE_TOL
    q = ref.query(np.array([[0.0, 2.0]]))
    _, _, h, _ = prob.evaluate(q.posture, jac=False)
    assert np.abs(h).max() <= 1e3 * INSIDE_TOL
    assert q.distance[0] > 0


def test_bad_input():
    sc = qpcom.scenario("arm3")
    with pytest.raises(InvalidInputError, match="resolution"):
        reference_region(sc, resolution=3)
    with pytest.raises(InvalidInputError, match="scenario"):
        reference_region(object())


def test_bad_goals(arm3):
    _, ref, *_ = arm3
    with pytest.raises(InvalidInputError, match="goals"):
        ref.distance(np.zeros((3, 3)))
    with pytest.raises(InvalidInputError, match="goals"):
        ref.distance([[np.nan, 0.0]])
