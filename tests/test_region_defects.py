"""Defects of the reference region found by probing: hostile cache files, far goals, raw errors.

- a cache that parses but holds absurd numbers, a deep or huge JSON, arrays of other
  dtypes or of huge declared shapes warns (:class:`CacheWarning`) and is rebuilt, never
  raises nor allocates what its header claims;
- :meth:`ReferenceRegion.query` answers any finite goal, with the right nearest point;
- the public functions of :mod:`qpcom.region.metrics` raise :class:`InvalidInputError`
  naming the parameter instead of numpy's or scipy's errors.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
import shutil
import types
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from tolerances import EXACT_ATOL, POLISH_ATOL, POSITION_ATOL

import qpcom
from qpcom.errors import InvalidInputError
from qpcom.region import cache, metrics
from qpcom.region.cache import CacheWarning
from qpcom.region.metrics import local_error
from qpcom.region.problem import RegionProblem
from qpcom.region.reference import load_cached, reference_region
from qpcom.scenarios import chain_scenario

KW = dict(resolution=16, samples=400, check_goals=0)


def tiny():
    return chain_scenario([1.0, 0.5], [1.0, 1.0], [-30, -60], [30, 60], name="tiny")


@contextlib.contextmanager
def _no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.fixture
def cached(tmp_path):
    """A tiny scenario, its region built into ``tmp_path`` and the ``.npz`` path."""
    sc = tiny()
    ref = reference_region(sc, cache_dir=tmp_path, **KW)
    (npz,) = tmp_path.glob("*.npz")
    assert ref.raster.shape == (16, 10)  # the edits below are made for this shape
    return sc, ref, npz


def _arrays(npz: Path) -> dict[str, np.ndarray]:
    with np.load(npz) as z:
        return {k: z[k] for k in z.files}


def _forge(npz: Path, meta: dict | None = None, arrays: dict | None = None) -> None:
    """Rewrite the files with ``meta`` / ``arrays`` changes and a matching content hash.

    A hostile file can recompute the (public) hash: only the loader's own checks see the
    change, not the hash.
    """
    path = npz.with_suffix(".json")
    m = json.loads(path.read_text())
    m.update(meta or {})
    a = {**_arrays(npz), **(arrays or {})}
    m["content_sha256"] = cache.content_hash(m, a)
    path.write_text(json.dumps(m))
    np.savez_compressed(npz, **a)


def _rejected(sc, ref, folder: Path, match: str) -> None:
    """Both loaders warn (``match``) and never raise; the build comes back and is good again."""
    with pytest.warns(CacheWarning, match=match):
        assert load_cached(sc, cache_dir=folder, **KW) is None
    with pytest.warns(CacheWarning, match=match):
        again = reference_region(sc, cache_dir=folder, **KW)
    assert again.key == ref.key
    np.testing.assert_array_equal(again.raster, ref.raster)
    with _no_warnings():
        loaded = load_cached(sc, cache_dir=folder, **KW)
    assert loaded is not None
    np.testing.assert_array_equal(loaded.boundary, ref.boundary)


def _meta(npz: Path) -> dict:
    return json.loads(npz.with_suffix(".json").read_text())


# --------------------------------------------------------------------------- cache: numbers
def _scaled_extent(npz: Path, factor: float) -> dict:
    """Extent and pixel scaled together: still a whole number of pixels, but not the region."""
    m = _meta(npz)
    return {"extent": [v * factor for v in m["extent"]], "pixel": m["pixel"] * factor}


def _shifted_extent(npz: Path, pixels: int) -> dict:
    m = _meta(npz)
    x0, x1, y0, y1 = m["extent"]
    dx = pixels * m["pixel"]
    return {"extent": [x0 + dx, x1 + dx, y0, y1]}


def _reversed_extent(npz: Path) -> dict:
    x0, x1, y0, y1 = _meta(npz)["extent"]
    return {"extent": [x1, x0, y0, y1]}


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        pytest.param(
            lambda p: {"extent": [-1e308, 1e308, -1e308, 1e308]}, "extent", id="ext-1e308"
        ),
        pytest.param(lambda p: {"extent": [-(10**400), 10**400, 0, 1]}, "extent", id="ext-int"),
        pytest.param(lambda p: {"extent": [0, 1, 0, float("nan")]}, "extent", id="ext-nan"),
        pytest.param(lambda p: {"pixel": 10**400}, "pixel", id="pixel-int"),
        pytest.param(lambda p: {"pixel": 1e-320}, "pixel", id="pixel-subnormal"),
        pytest.param(lambda p: {"pixel": 0.0}, "pixel", id="pixel-zero"),
        pytest.param(lambda p: {"pixel": float("inf")}, "pixel", id="pixel-inf"),
        pytest.param(lambda p: {"seconds": 10**400}, "seconds", id="seconds-int"),
        pytest.param(lambda p: {"seconds": -1.0}, "seconds", id="seconds-negative"),
        pytest.param(lambda p: _reversed_extent(p), "extent", id="ext-reversed"),
        pytest.param(lambda p: _scaled_extent(p, 1e300), "cloud_x", id="ext-scaled-1e300"),
        pytest.param(lambda p: _scaled_extent(p, 1.5), "cloud_x", id="ext-scaled"),
        pytest.param(lambda p: _shifted_extent(p, 3), "cloud_x", id="ext-shifted"),
        pytest.param(
            lambda p: {"accuracy": {"check_max_abs_difference": 10**400}},
            "accuracy",
            id="accuracy-int",
        ),
        pytest.param(
            lambda p: {"accuracy": {"check_max_abs_difference": "0.1"}},
            "accuracy",
            id="accuracy-string",
        ),
        pytest.param(
            lambda p: {"accuracy": {"check_max_abs_difference": -1.0}},
            "accuracy",
            id="accuracy-negative",
        ),
        pytest.param(lambda p: {"accuracy": {"pixel": [[1.0]]}}, "accuracy", id="accuracy-list"),
    ],
)
def test_absurd_numbers_in_the_json_warn_and_rebuild(cached, edit, match):
    sc, ref, npz = cached
    _forge(npz, meta=edit(npz))
    _rejected(sc, ref, npz.parent, match)


def test_a_deeply_nested_json_warns_and_rebuilds(cached):
    sc, ref, npz = cached
    npz.with_suffix(".json").write_text("[" * 100_000 + "]" * 100_000)
    _rejected(sc, ref, npz.parent, "RecursionError")


def test_an_oversized_json_is_refused_unread(cached):
    sc, ref, npz = cached
    _forge(npz, meta={"padding": "x" * (2 << 20)})
    _rejected(sc, ref, npz.parent, "bytes")


def test_a_deeply_nested_shipped_json_gives_no_settings(tmp_path, monkeypatch):
    folder = tmp_path / "shipped"
    shutil.copytree(cache.SHIPPED_DIR, folder)
    monkeypatch.setattr(cache, "SHIPPED_DIR", folder)
    cache.shipped_path("arm3").with_suffix(".json").write_text("[" * 100_000 + "]" * 100_000)
    assert cache.shipped_settings("arm3") is None


# --------------------------------------------------------------------------- cache: arrays
@pytest.mark.parametrize(
    ("change", "match"),
    [
        pytest.param(lambda a: {"dist": a["dist"].astype(np.float32)}, "dtype", id="dist-f32"),
        pytest.param(lambda a: {"near": a["near"].astype(np.float16)}, "dtype", id="near-f16"),
        pytest.param(
            lambda a: {"boundary": a["boundary"].astype(np.longdouble)}, "dtype", id="bnd-f128"
        ),
        pytest.param(lambda a: {"raster": a["raster"].astype(np.int8)}, "dtype", id="raster-i8"),
        pytest.param(
            lambda a: {"dist": np.where(np.isnan(a["dist"]), -1.0, a["dist"])},
            "d\\*",
            id="dist-negative",
        ),
        pytest.param(
            lambda a: {"dist": np.where(np.isnan(a["dist"]), np.inf, a["dist"])},
            "d\\*",
            id="dist-inf",
        ),
        pytest.param(
            lambda a: {"near": np.where(np.isnan(a["near"]), np.inf, a["near"])},
            "near",
            id="near-inf",
        ),
        pytest.param(lambda a: {"cloud_x": a["cloud_x"] + 1e-3}, "cloud_x", id="cloud-off-centres"),
        pytest.param(
            lambda a: {"boundary": a["boundary"] + 1e-3}, "boundary", id="boundary-off-postures"
        ),
        pytest.param(lambda a: {"cloud_q": 0.999 * a["cloud_q"]}, "cloud_q", id="cloud-q-moved"),
    ],
)
def test_arrays_of_other_dtypes_or_values_warn_and_rebuild(cached, change, match):
    sc, ref, npz = cached
    _forge(npz, arrays=change(_arrays(npz)))
    _rejected(sc, ref, npz.parent, match)


def _npy_header_only(shape: tuple[int, ...], descr: str) -> bytes:
    """A ``.npy`` whose header declares ``shape`` but which holds 64 bytes of data."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buf.getvalue() + b"\0" * 64


@pytest.mark.parametrize(
    ("member", "shape", "descr"),
    [
        pytest.param("raster", (10**6, 10**6), "|b1", id="raster-1TB"),
        pytest.param("boundary", (10**11, 2), "<f8", id="boundary-1.6TB"),
        pytest.param("cloud_q", (10**12, 2), "<f8", id="cloud-16TB"),
    ],
)
def test_a_huge_declared_array_is_refused_before_it_is_allocated(cached, member, shape, descr):
    sc, ref, npz = cached
    arrays = _arrays(npz)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, a in arrays.items():
            if name == member:
                zf.writestr(f"{name}.npy", _npy_header_only(shape, descr))
            else:
                b = io.BytesIO()
                np.save(b, a)
                zf.writestr(f"{name}.npy", b.getvalue())
    npz.write_bytes(buf.getvalue())
    _rejected(sc, ref, npz.parent, f"expected {member} of shape")


def test_a_valid_cache_still_loads_silently(cached):
    sc, ref, npz = cached
    with _no_warnings():
        got = load_cached(sc, cache_dir=npz.parent, **KW)
    assert got is not None
    np.testing.assert_array_equal(got.cloud_x, ref.cloud_x)
    assert got.extent == ref.extent and got.pixel == ref.pixel


# --------------------------------------------------------------------------- far goals
E = np.array([0.0, 1.0])  # two-link: θ1 at its 90° limit puts the elbow here


def _unit(w: np.ndarray) -> np.ndarray:
    w = w / np.max(np.abs(w))  # scaled first: any finite size
    return w / math.hypot(*w)


def two_link_best(g: np.ndarray) -> np.ndarray:
    """Nearest point of a far goal: the tip on the unit circle around the nearest elbow.

    The elbows ``(cos θ1, sin θ1)``, θ1 in [90°, 180°], are a quarter circle; θ2 is free, so
    the tip reaches ``e + (g − e) / |g − e|`` from the elbow ``e`` nearest ``g``.
    """
    t = math.atan2(g[1], g[0])
    if math.pi / 2 <= t <= math.pi:
        e = np.array([math.cos(t), math.sin(t)])
    else:
        e = E if g[0] / 2 + g[1] / 2 > 0 else np.array([-1.0, 0.0])
    return e + _unit(g - e)


@pytest.fixture(scope="module")
def two_link(tmp_path_factory):
    sc = qpcom.scenario("two-link")
    return reference_region(
        sc, resolution=40, samples=3000, check_goals=4, cache_dir=tmp_path_factory.mktemp("c")
    )


FAR_GOALS = [
    (1e6, 0.0),
    (1e16, 0.0),
    (1e50, 0.0),
    (1e300, 0.0),
    (1e300, 1e299),
    (1e300, -5e299),
    (1.7e308, 1.7e308),
    (-1e300, 1.7e308),
]


@pytest.mark.parametrize("goal", FAR_GOALS, ids=[f"{x:g},{y:g}" for x, y in FAR_GOALS])
def test_far_goals_get_the_analytic_nearest_point(two_link, goal):
    ref = two_link
    g = np.array(goal)
    with _no_warnings():
        q = ref.query(g)
    np.testing.assert_allclose(q.nearest[0], two_link_best(g), atol=POSITION_ATOL, rtol=0)
    # the meaning of the answer is kept: d* = |g − nearest|, the posture reaches nearest
    w = g - q.nearest[0]
    assert q.distance[0] == math.hypot(*w)  # inf only beyond the largest float
    assert q.distance[0] > 0.0 and not q.ambiguous[0]
    assert q.second[0] >= q.distance[0]
    np.testing.assert_allclose(ref.problem.values(q.posture), q.nearest, atol=EXACT_ATOL, rtol=0)
    with _no_warnings():
        assert ref.contains(g).tolist() == [False]


def test_the_nearest_point_settles_as_the_goal_recedes(two_link):
    # beyond 1e20 the direction of g − p is u itself in floats: one answer for all
    u = np.array([3.0, 4.0]) / 5.0
    res = [two_link.query(s * u).nearest[0] for s in (1e20, 1e100, 1e300)]
    for r in res[1:]:
        np.testing.assert_allclose(r, res[0], atol=EXACT_ATOL, rtol=0)
    np.testing.assert_allclose(res[0], E + u, atol=POLISH_ATOL, rtol=0)


def test_arm3_far_goal_of_the_probe():
    # fully stretched along x the CoM sits at (0.5 + 1.5 + 2.5 + 3 × 3) / 6 = 2.25
    ref = load_cached(qpcom.scenario("arm3"), cache_dir=Path("/nonexistent-qpcom-cache"))
    assert ref is not None  # the shipped region
    for x in (1e16, 1e50, 1e300):
        with _no_warnings():
            q = ref.query([[x, 0.0]])
        np.testing.assert_allclose(q.nearest[0], [2.25, 0.0], atol=POSITION_ATOL, rtol=0)
        np.testing.assert_allclose(q.distance[0], x - 2.25, rtol=EXACT_ATOL)


def test_far_points_are_outside_without_a_cast_warning(two_link):
    with _no_warnings():
        assert two_link.contains([[1e300, -1e300], [-1.7e308, 0.0]]).tolist() == [False, False]


# --------------------------------------------------------------------------- metrics
SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]], dtype=float)


@pytest.mark.parametrize(
    ("a", "b", "kw", "match"),
    [
        pytest.param([[np.nan, 0]], [[0, 0]], {}, "a", id="nan-list"),
        pytest.param(SQUARE, np.array([[0.0, np.inf]]), {}, "b", id="inf-array"),
        pytest.param([[1, 0, 0]], [[0, 0, 0]], {}, "a", id="3-columns-list"),
        pytest.param(np.zeros((3, 3)), SQUARE, {}, "a", id="3-columns-array"),
        pytest.param(SQUARE, [[[0, 0, 1]]], {}, "b", id="3-columns-polyline"),
        pytest.param(3.0, SQUARE, {}, "a", id="a-number"),
        pytest.param(SQUARE, "square", {}, "b", id="b-string"),
        pytest.param([["x", "y"]], SQUARE, {}, "a", id="not-numbers"),
        pytest.param([SQUARE], [SQUARE], {"polyline": True, "spacing": 0.0}, "spacing", id="sp0"),
        pytest.param(
            [SQUARE], [SQUARE], {"polyline": True, "spacing": math.nan}, "spacing", id="sp-nan"
        ),
        pytest.param(
            [SQUARE], [SQUARE], {"polyline": True, "spacing": "0.1"}, "spacing", id="sp-str"
        ),
        pytest.param(
            [SQUARE], [SQUARE], {"polyline": True, "spacing": 1e-300}, "spacing", id="sp-tiny"
        ),
    ],
)
def test_hausdorff_refuses_bad_sets(a, b, kw, match):
    for f in (metrics.hausdorff, metrics.directed_hausdorff):
        with pytest.raises(InvalidInputError, match=match):
            f(a, b, **kw)


def test_hausdorff_valid_inputs_unchanged():
    assert metrics.hausdorff(SQUARE + [0.3, 0.0], SQUARE) == pytest.approx(0.3, abs=EXACT_ATOL)
    assert metrics.hausdorff(SQUARE.tolist(), SQUARE) == 0.0
    assert metrics.hausdorff([SQUARE, np.zeros((0, 2))], [SQUARE]) == 0.0
    assert math.isnan(metrics.hausdorff([], SQUARE))


def test_limit_violation_refuses_bad_postures():
    m = qpcom.scenario("arm3").model
    with pytest.raises(InvalidInputError, match=r"q: expected shape \(3,\)"):
        metrics.limit_violation(m, [1.0, 0.0])
    with pytest.raises(InvalidInputError, match="q: expected finite"):
        metrics.limit_violation(m, [math.nan, 0.0, 0.0])  # max(0, nan) was 0: no violation
    with pytest.raises(InvalidInputError, match="q"):
        metrics.limit_violation(m, "abc")
    with pytest.raises(InvalidInputError, match="model"):
        metrics.limit_violation(None, [0.0, 0.0, 0.0])


def test_global_error_refuses_bad_shapes_and_values():
    with pytest.raises(InvalidInputError, match="goal"):
        metrics.global_error([[0.0, 0.0]] * 3, [[1.0, 0.0]] * 2, [0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="point"):
        metrics.global_error([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.0)
    with pytest.raises(InvalidInputError, match="point"):
        metrics.global_error([math.nan, 0.0], [1.0, 0.0], 0.0)
    with pytest.raises(InvalidInputError, match="d_star"):
        metrics.global_error([[0.0, 0.0]] * 3, [[1.0, 0.0]] * 3, [0.0, 0.0])
    with pytest.raises(InvalidInputError, match="d_star"):
        metrics.global_error([0.0, 0.0], [1.0, 0.0], -1.0)
    with pytest.raises(InvalidInputError, match="goal"):
        metrics.global_error([0.0, 0.0], "far", 0.0)
    assert math.isnan(metrics.global_error([0.0, 0.0], [1.0, 0.0], math.nan))  # no reference


def test_point_label_refuses_non_numbers():
    with pytest.raises(InvalidInputError, match="global_err"):
        metrics.point_label("0.1", 0.0, False, 1e-6)
    with pytest.raises(InvalidInputError, match="stat"):
        metrics.point_label(0.1, [0.0], False, 1e-6)
    with pytest.raises(InvalidInputError, match="goal_inside"):
        metrics.point_label(0.1, 0.0, "no", 1e-6)
    with pytest.raises(InvalidInputError, match="tol"):
        metrics.point_label(0.1, 0.0, False, math.nan)
    with pytest.raises(InvalidInputError, match="stationary_tol"):
        metrics.point_label(0.1, 0.0, False, 1e-6, stationary_tol=-1.0)
    assert metrics.point_label(np.float64(0.0), np.float64(1.0), np.bool_(True), 1e-6) == "ok"
    assert metrics.point_label(np.array(1.0), 1.0, False, math.inf) == "ok"  # 0-d, no bound


def test_reference_accuracy_and_tolerance_refuse_bad_values(two_link):
    bad = dataclasses.replace(two_link, accuracy={"check_max_abs_difference": "x"})
    with pytest.raises(InvalidInputError, match="check_max_abs_difference"):
        metrics.reference_accuracy(bad)
    huge = dataclasses.replace(two_link, accuracy={"check_max_abs_difference": 10**400})
    with pytest.raises(InvalidInputError, match="check_max_abs_difference"):
        metrics.success_tolerance(qpcom.scenario("two-link").model, huge)
    with pytest.raises(InvalidInputError, match="reference"):
        metrics.reference_accuracy("a region")
    with pytest.raises(InvalidInputError, match="model"):
        metrics.success_tolerance("a model", None)


def test_measure_points_refuses_bad_points_and_tolerances(two_link):
    sc = qpcom.scenario("two-link")
    good = types.SimpleNamespace(goal=np.array([1.8, 0.3]), q=sc.q0.copy(), label="")
    bad = types.SimpleNamespace(goal=np.array([1.8, 0.3, 0.0]), q=sc.q0.copy(), label="")
    with pytest.raises(InvalidInputError, match=r"points\[1\]\.goal"):
        metrics.measure_points([good, bad], two_link, sc, local=False)
    with pytest.raises(InvalidInputError, match=r"points\[0\]"):
        metrics.measure_points([object()], two_link, sc, local=False)
    with pytest.raises(InvalidInputError, match="tol"):
        metrics.measure_points([good], two_link, sc, tol=math.nan, local=False)
    with pytest.raises(InvalidInputError, match="stationary_tol"):
        metrics.measure_point(good, two_link, sc, stationary_tol="0", local=False)
    with pytest.raises(InvalidInputError, match="reference"):
        metrics.measure_point(good, "a region", sc, local=False)
    with pytest.raises(InvalidInputError, match="scenario"):
        metrics.measure_point(good, two_link, sc.model, local=False)
    (m,) = metrics.measure_points([good], two_link, sc, local=False)
    assert m.label in metrics.LABELS


def test_local_error_and_mirror_symmetric_refuse_non_models():
    sc = qpcom.scenario("two-link")
    with pytest.raises(InvalidInputError, match="model"):
        metrics.local_error("arm", sc.tasks, sc.q0)
    with pytest.raises(InvalidInputError, match="tasks"):
        metrics.local_error(sc.model, 3, sc.q0)
    with pytest.raises(InvalidInputError, match=r"tasks\[0\]"):
        metrics.local_error(sc.model, ["com"], sc.q0)
    with pytest.raises(InvalidInputError, match="scenario"):
        metrics.mirror_symmetric(sc.model)


def test_the_polish_of_a_goal_far_away_reaches_the_border_point():
    """arm20 with its end held, a goal 1e6 m away: SLSQP's absolute ftol was below the
    rounding of ``|x - g|²``, the polish stopped 0.18 m short of the converged solve's
    point, and ``local_error`` from a posture on the way raised SolverError."""
    sc = qpcom.scenario("arm20-fixed-end")
    goal = np.array([0.3, 1.0]) * 1e6
    tasks = sc.with_com_goal(goal)
    solved = qpcom.solve(sc.model, tasks, sc.q0)
    assert solved.converged
    d, _, _, ok = RegionProblem(sc.model, list(tasks)).polish(sc.q0, goal)
    assert ok
    assert abs(d - float(np.linalg.norm(solved.errors[-1]))) <= POSITION_ATOL
    partial = qpcom.solve(sc.model, tasks, sc.q0, max_iters=3)
    assert np.isfinite(local_error(sc.model, list(tasks), partial.q)[0])
