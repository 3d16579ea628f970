"""Border tracing protocols on arm3 (small K) against the reference."""

from __future__ import annotations

import numpy as np
import pytest
from tolerances import BATCH_ATOL, OUTLINE_PIXELS, SINGULAR_BORDER_ATOL, STATIONARITY

from qpcom.errors import InvalidInputError, UnknownNameError
from qpcom.region import metrics
from qpcom.region.border import (
    concave_goals,
    continuation_goals,
    doubly_curved_posture,
    limit_state_label,
    radial_goals,
    trace,
)


@pytest.fixture(scope="module")
def arm3(arm3_reference):
    return arm3_reference


def test_limit_state_label():
    assert limit_state_label([1, 0, -1]) == "Max1 Min3"
    assert limit_state_label([0, 0]) == "free"
    assert limit_state_label([0, 0], free="") == ""
    assert limit_state_label([-1, 1], names=["a", "b"]) == "Mina Maxb"


def test_limit_state_label_compact_and_read_back():
    assert limit_state_label([1] * 18 + [0, 0], compact=True) == "Max1\u201318"
    assert limit_state_label([-1] * 9 + [0, 0, 1], compact=True) == "Min1\u20139 Max12"
    assert limit_state_label([1, 1, 0, -1], compact=True) == "Max1 Max2 Min4"
    # a record's label string is read back (the figures compact saved records)
    assert limit_state_label("Max1 Max2 Max3 Max4 Min7", compact=True) == "Max1\u20134 Min7"
    assert limit_state_label("Min3 Max1") == "Max1 Min3"
    assert limit_state_label("", compact=True) == "free"
    assert limit_state_label("free", free="") == ""
    for bad in ("Max3 sideways", "Max0", "max3"):
        with pytest.raises(InvalidInputError, match="limits"):
            limit_state_label(bad)


def test_one_radial_placement_for_the_batched_trace(arm3):
    sc, ref = arm3
    out = trace(sc, goals=6, reference=ref, batched=True)
    np.testing.assert_array_equal(out.goals(), radial_goals(sc, 6, reference=ref))
    one = trace(sc, goals=6, reference=ref)
    np.testing.assert_allclose(out.points_xy(), one.points_xy(), atol=BATCH_ATOL)
    assert out.statuses() == one.statuses()


def test_radial_trace_lands_on_the_reference_border(arm3):
    sc, ref = arm3
    out = trace(sc, protocol="radial", goals=8, reference=ref)
    assert len(out) == 8 and out.protocol == "radial" and out.method == "cic-active"
    assert out.statuses() == ["converged"] * 8
    P, G = out.points_xy(), out.goals()
    # the recorded point is recomputed from the posture
    np.testing.assert_allclose(P, [sc.model.com(p.q) for p in out.points], atol=0)
    q = ref.query(G)
    assert np.all(q.distance > 0)
    ge = metrics.global_error(P, G, q.distance)
    assert np.all(np.abs(ge) <= SINGULAR_BORDER_ATOL)
    np.testing.assert_allclose(P, q.nearest, atol=1e-6)
    # on the border: reachable, and within a pixel of the reference outline points
    assert np.all(ref.distance(P) <= SINGULAR_BORDER_ATOL)
    assert metrics.directed_hausdorff(P, ref.outline_points()) <= OUTLINE_PIXELS * ref.pixel
    for bp in out.points:
        assert bp.stationarity <= STATIONARITY
        m = metrics.measure_point(bp, ref, sc)
        assert m.label == "ok" and m.success and bp.label == "ok"


def test_radial_goals_avoid_the_symmetry_axis(arm3):
    sc, ref = arm3
    G = radial_goals(sc, 8, reference=ref)
    c = ref.centroid
    r = np.linalg.norm(G - c, axis=1)
    np.testing.assert_allclose(r, r[0], rtol=1e-12)
    assert np.all(np.abs(G[:, 1] - c[1]) > 0.1 * r[0])
    assert np.all(ref.distance(G) > 0)


def test_continuation_path_just_outside_and_warm_started(arm3):
    sc, ref = arm3
    offset = 5 * ref.pixel
    G = continuation_goals(ref, 16, offset=offset)
    np.testing.assert_allclose(ref.distance(G), offset, atol=1.5 * ref.pixel)
    out = trace(sc, protocol="continuation", goals=16, reference=ref, offset=offset)
    assert [p.start for p in out.points] == ["warm"] * 16
    np.testing.assert_allclose(out.goals(), G, atol=0)
    for bp in out.points:
        assert bp.status in ("converged", "max_iters", "stalled", "failed")
        m = metrics.measure_point(bp, ref, sc, local=False)
        assert m.label in metrics.LABELS
        assert (m.label == "ok") == (m.global_error <= m.tol)
    labels = [bp.label for bp in out.points]
    assert labels.count("ok") >= 8


def test_concave_goals_and_doubly_curved_start(arm3):
    sc, ref = arm3
    G = concave_goals(ref, 6)
    assert 0 < len(G) <= 6
    assert np.all(ref.distance(G) > 0)
    q_dc = doubly_curved_posture(sc.model)
    np.testing.assert_allclose(q_dc, [sc.model.upper[0], sc.model.upper[1], sc.model.lower[2]])
    out = trace(sc, protocol="concave", goals=12, reference=ref)
    starts = [p.start for p in out.points]
    assert starts == ["q0"] * len(G) + ["doubly-curved"] * len(G)
    for bp in out.points:
        m = metrics.measure_point(bp, ref, sc, local=False)
        # in a concavity (goal outside) a point is the nearest one, a local one, or neither
        assert m.label in ("ok", "local", "not-stationary")
        assert (m.label == "ok") == (m.global_error <= m.tol)
        if m.label == "local":
            assert m.stationarity <= m.stationary_tol


def test_bad_arguments(arm3):
    sc, ref = arm3
    with pytest.raises(UnknownNameError, match="protocol"):
        trace(sc, protocol="spiral", reference=ref)
    with pytest.raises(InvalidInputError, match="goals"):
        trace(sc, goals=0, reference=ref)
    with pytest.raises(InvalidInputError, match="goal_points"):
        trace(sc, goal_points=np.zeros((2, 3)), reference=ref)
    for phase in (float("nan"), float("inf"), "0.1", None, True):
        with pytest.raises(InvalidInputError, match="phase"):
            trace(sc, phase=phase, reference=ref)
        with pytest.raises(InvalidInputError, match="phase"):
            continuation_goals(ref, 4, phase=phase)
    for centre in ([0.0, float("nan")], [1.0, 2.0, 3.0], "centre"):
        with pytest.raises(InvalidInputError, match="centre"):
            radial_goals(sc, 4, centre=centre)
