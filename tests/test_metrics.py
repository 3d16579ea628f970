"""SPEC-5 measures on cases with known answers."""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import DISTANCE_ATOL, EXACT_ATOL, FD_ATOL, FD_STEP, POLISH_ATOL, STATIONARITY

import qpcom
from qpcom.region import metrics
from qpcom.region.border import BorderPoint
from qpcom.region.reference import reference_region

TARGETS = np.array([[1.8, 0.3], [1.2, -0.7], [0.9, 1.9]])


def two_link_best(t):
    """θ1 at its 90° limit: the elbow sits at (0, 1), the tip on the unit circle around it."""
    e = np.array([0.0, 1.0])
    return e + (t - e) / np.linalg.norm(t - e)


@pytest.fixture(scope="module")
def two_link_ref(tmp_path_factory):
    sc = qpcom.scenario("two-link")
    return sc, reference_region(
        sc, resolution=40, samples=3000, check_goals=4, cache_dir=tmp_path_factory.mktemp("c")
    )


def test_two_link_reference_distance_is_analytic(two_link_ref):
    _, ref = two_link_ref
    q = ref.query(TARGETS)
    best = np.array([two_link_best(t) for t in TARGETS])
    np.testing.assert_allclose(q.nearest, best, atol=POLISH_ATOL)
    np.testing.assert_allclose(
        q.distance, np.linalg.norm(TARGETS - best, axis=1), atol=DISTANCE_ATOL
    )


def test_two_link_global_and_local_error(two_link_ref):
    sc, ref = two_link_ref
    t = TARGETS[0]
    tasks = [qpcom.EffectorTask(t)]
    res = qpcom.solve(sc.model, tasks, sc.q0, method="cic-clamp")
    p = sc.model.effector(res.q)
    g = metrics.global_error(p, t, ref.distance(t[None])[0])
    assert abs(g) <= POLISH_ATOL
    np.testing.assert_allclose(p, two_link_best(t), atol=POLISH_ATOL)
    # from the start posture the independent polish lands on the analytic point
    le, p_loc = metrics.local_error(sc.model, tasks, sc.q0)
    np.testing.assert_allclose(p_loc, two_link_best(t), atol=POLISH_ATOL)
    np.testing.assert_allclose(le, np.linalg.norm(sc.model.effector(sc.q0) - p_loc), rtol=1e-12)
    le2, _ = metrics.local_error(sc.model, tasks, res.q)
    assert le2 <= POLISH_ATOL


def test_global_error_formula_vectorised():
    p = np.array([[3.0, 4.0], [0.0, 1.0]])
    g = np.zeros((2, 2))
    np.testing.assert_allclose(metrics.global_error(p, g, [4.0, 1.0]), [1.0, 0.0], atol=0)
    assert metrics.global_error([3.0, 4.0], [0.0, 0.0], 5.0) == 0.0


def _grad_fd(model, q, g):
    f = lambda x: 0.5 * float(np.sum((model.com(x) - g) ** 2))  # noqa: E731
    out = np.zeros(model.n)
    for i in range(model.n):
        e = np.zeros(model.n)
        e[i] = FD_STEP
        out[i] = (f(q + e) - f(q - e)) / (2 * FD_STEP)
    return out


def test_stationarity_on_built_violation():
    """arm3 with joint 1 at Max: a free joint's gradient always counts, a limited joint's
    only when it points inside the box (finite-difference gradient, independent of J)."""
    sc = qpcom.scenario("arm3")
    m = sc.model
    q = np.array([m.upper[0], 0.3, -0.2])
    for g in (np.array([2.0, 2.0]), np.array([2.0, -2.0])):
        grad = _grad_fd(m, q, g)
        v = grad.copy()
        if grad[0] < 0:  # at Max, a negative gradient pushes outward: allowed
            v[0] = 0.0
        got = metrics.stationarity(m, [qpcom.CoMTask(g)], q)
        np.testing.assert_allclose(got, np.linalg.norm(v), atol=FD_ATOL)
    # at least one of the two goals has the limited joint's gradient pointing outward
    g0 = [_grad_fd(m, q, g)[0] for g in (np.array([2.0, 2.0]), np.array([2.0, -2.0]))]
    assert min(g0) < 0 < max(g0)


def test_limit_violation():
    m = qpcom.scenario("arm3").model
    q = np.array([m.upper[0] + 0.25, 0.0, m.lower[2] - 0.5])
    np.testing.assert_allclose(metrics.limit_violation(m, q), 0.5, atol=EXACT_ATOL)
    assert metrics.limit_violation(m, np.zeros(3)) == 0.0


SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)
PEAK = np.array([[0, 0], [1, 0], [1, 1], [0.5, 1.3], [0, 1], [0, 0]], dtype=float)


def test_hausdorff_synthetic_polygon():
    # vertices only: the peak vertex (0.5, 1.3) is sqrt(0.34) from the nearest square corner
    np.testing.assert_allclose(metrics.hausdorff(SQUARE, PEAK), np.sqrt(0.34), atol=EXACT_ATOL)
    # as curves: the peak is 0.3 above the square's top edge
    h = metrics.hausdorff([SQUARE], [PEAK], polyline=True, spacing=0.01)
    np.testing.assert_allclose(h, 0.3, atol=EXACT_ATOL)
    # the square's top midpoint is 0.15 / sqrt(0.34) from the peak's slanted edges
    d = metrics.directed_hausdorff([SQUARE], [PEAK], polyline=True, spacing=0.01)
    np.testing.assert_allclose(d, 0.15 / np.sqrt(0.34), atol=EXACT_ATOL)
    assert np.isnan(metrics.hausdorff(np.zeros((0, 2)), SQUARE))


def _bp(goal, q):
    return BorderPoint(
        goal=np.asarray(goal, float), q=np.asarray(q, float), point=np.zeros(2),
        status="converged", steps=0, seconds=0.0, passes=np.zeros(0, int),
        limits=np.zeros(len(q), int), stationarity=0.0, newton_steps=0,
        method="test", backend=None,
    )  # fmt: skip


@pytest.fixture(scope="module")
def arm3_ref(tmp_path_factory):
    sc = qpcom.scenario("arm3")
    return sc, reference_region(
        sc,
        resolution=40,
        samples=8000,
        check_goals=8,
        cache_dir=tmp_path_factory.getbasetemp() / "qpcom-arm3-ref",
    )


def test_measure_point_labels(arm3_ref):
    sc, ref = arm3_ref
    far = np.array([2.0, 3.0])
    res = qpcom.solve(sc.model, sc.with_com_goal(far), sc.q0)
    m = metrics.measure_point(_bp(far, res.q), ref, sc)
    assert m.label == "ok" and m.success
    assert m.stationarity <= STATIONARITY
    assert abs(m.global_error) <= m.tol
    assert m.tol == metrics.success_tolerance(sc.model, ref)
    # the start posture with the far goal is neither near the border nor stationary
    bp = _bp(far, sc.q0)
    assert metrics.measure_point(bp, ref, sc).label == "not-stationary"
    assert bp.label == "not-stationary"
    # the stretched posture is singular: stationary for a goal on its line, which is
    # reachable (bend the arm) -> a fold, not a border point
    inner = np.array([2.0, 0.0])
    assert ref.distance(inner[None])[0] == 0.0
    m = metrics.measure_point(_bp(inner, np.zeros(3)), ref, sc)
    assert m.label == "fold" and not m.success and m.goal_inside
    np.testing.assert_allclose(m.distance, 0.25, atol=EXACT_ATOL)
    # ... and on the axis of the mirror-symmetric arm3: kept out of accuracy tables
    assert metrics.mirror_symmetric(sc) and m.ambiguous
    # a reached goal
    qin = np.array([0.1, -0.2, 0.3])
    m = metrics.measure_point(_bp(sc.model.com(qin), qin), ref, sc)
    assert m.label == "ok" and m.success
    # no reference: no global error, no label but no-reference
    m = metrics.measure_point(_bp(far, res.q), None, sc, local=False)
    assert m.label == "no-reference" and np.isnan(m.global_error) and not m.success


def test_measure_points_is_measure_point_for_each(arm3_ref):
    sc, ref = arm3_ref
    goals = [np.array([2.0, 3.0]), np.array([2.0, 0.0])]
    qs = [sc.q0, np.zeros(3)]
    both = metrics.measure_points([_bp(g, q) for g, q in zip(goals, qs)], ref, sc, local=False)
    for g, q, m in zip(goals, qs, both):
        one = metrics.measure_point(_bp(g, q), ref, sc, local=False)
        assert one.as_dict().keys() == m.as_dict().keys()
        assert repr(one.as_dict()) == repr(m.as_dict())  # exactly, NaN included


def test_label_precedence_global_error_first():
    tol = 1e-6
    # within tolerance: ok, whatever the stationarity
    assert metrics.point_label(0.5 * tol, 1.0, False, tol) == "ok"
    assert metrics.point_label(-tol, 1.0, True, tol) == "ok"
    # missed: stationary -> fold (goal inside) or local (goal outside)
    assert metrics.point_label(2 * tol, 0.0, True, tol) == "fold"
    assert metrics.point_label(2 * tol, 0.0, False, tol) == "local"
    assert metrics.point_label(2 * tol, metrics.STATIONARY_TOL, False, tol) == "local"
    # missed and not stationary
    assert metrics.point_label(2 * tol, 2 * metrics.STATIONARY_TOL, False, tol) == "not-stationary"
    # no reference
    assert metrics.point_label(float("nan"), 0.0, False, tol) == "no-reference"
    assert set(metrics.LABELS) == {"ok", "fold", "local", "not-stationary", "no-reference"}
