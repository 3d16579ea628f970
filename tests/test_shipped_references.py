"""The reference regions shipped with the package: served without building, current, checked.

The shipped files are never edited here: the damage tests work on a copy
(``SHIPPED_DIR`` pointed at a temporary folder).
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
from tolerances import (
    EXACT_ATOL,
    POSITION_ATOL,
    REFERENCE_ACCURACY_RTOL,
    REFERENCE_POSTURE_ATOL,
)

from qpcom.cli import REFERENCE_OPTIONS
from qpcom.harness import compare as harness
from qpcom.region import cache
from qpcom.region import reference as reference_module
from qpcom.region.cache import REFERENCE_VERSION, CacheWarning, shipped_path
from qpcom.region.reference import SHIPPED, load_cached, reference_region
from qpcom.scenarios import chain_scenario, scenario

SMALLEST = "arm3"
SHIPPED_BYTES_MAX = 4 * 2**20  # keep the wheel small: the three regions are ~2.4 MiB


class BuildCalled(AssertionError):
    """The builder ran where a shipped region should have been served."""


def _no_build(*args, **kwargs):
    raise BuildCalled("build_region was called")


@contextlib.contextmanager
def _no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        yield


@pytest.fixture
def no_build(monkeypatch):
    monkeypatch.setattr(reference_module, "build_region", _no_build)


@pytest.fixture
def fake_build(monkeypatch):
    """The builder replaced by one returning the shipped arm3 region; its calls counted."""
    with _no_warnings():
        good = load_cached(scenario(SMALLEST), cache_dir=Path("/nonexistent-qpcom-cache"))
    assert good is not None
    calls = []

    def build(problem, q0, name, key, settings, progress):
        calls.append(key)
        return good

    monkeypatch.setattr(reference_module, "build_region", build)
    return calls


@pytest.fixture
def shipped_copy(tmp_path, monkeypatch):
    """A copy of the shipped folder that the package reads instead; returns its path."""
    folder = tmp_path / "data"
    shutil.copytree(cache.SHIPPED_DIR, folder)
    monkeypatch.setattr(cache, "SHIPPED_DIR", folder)
    return folder


# --------------------------------------------------------------------------- served
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_region_loads_without_building(name, tmp_path, no_build):
    sc = scenario(name)
    with _no_warnings():
        region = reference_region(sc, cache_dir=tmp_path)
        again = load_cached(sc, cache_dir=tmp_path)
    assert region.name == name and again is not None and again.key == region.key
    meta = json.loads(shipped_path(name).with_suffix(".json").read_text())
    assert meta["key"] == region.key and meta["version"] == REFERENCE_VERSION
    assert list(tmp_path.iterdir()) == []  # nothing built, nothing written
    assert region.raster.any() and len(region.boundary) > 0


def test_the_shipped_files_are_small():
    files = [p for n in SHIPPED for p in (shipped_path(n), shipped_path(n).with_suffix(".json"))]
    assert sum(p.stat().st_size for p in files) <= SHIPPED_BYTES_MAX


def test_compare_defaults_are_served_by_the_shipped_regions(tmp_path, no_build):
    # what `qpcom compare` asks for, with its own default settings: every reference it
    # needs is shipped and current (a changed setting, scenario or version would build)
    with _no_warnings():
        cmp = harness.compare(
            methods=["cic-active"],
            finishes=["raw"],
            goals=3,
            cache_dir=tmp_path,
            reference_options=REFERENCE_OPTIONS,
            jobs=1,  # a build, if any, here where the builder raises
        )
    keys = {name: ref.key for name, ref in cmp.references.items() if ref is not None}
    assert sorted(keys) == sorted(cmp.references) == sorted(SHIPPED)
    for name, key in keys.items():
        meta = json.loads(shipped_path(name).with_suffix(".json").read_text())
        assert meta["key"] == key, name
    assert list(tmp_path.iterdir()) == []


def test_shipped_arm3_equals_a_fresh_build(tmp_path):
    sc = scenario(SMALLEST)
    shipped = load_cached(sc, cache_dir=tmp_path)
    fresh = reference_region(sc, cache_dir=tmp_path, refresh=True)
    assert shipped is not None and fresh.key == shipped.key
    assert fresh.settings == shipped.settings and fresh.extent == shipped.extent
    assert fresh.pixel == shipped.pixel
    # The classification to the bit; positions and postures to the optimiser's accuracy
    # (another machine's rounding moves a converged optimum within it: numpy 2.4 moved
    # border points by 1.9e-9, postures along arm3's self-motion by 2.8e-8).
    np.testing.assert_array_equal(fresh.raster, shipped.raster)
    for name, atol in (("dist", POSITION_ATOL), ("near", POSITION_ATOL),
                       ("boundary", POSITION_ATOL), ("cloud_x", POSITION_ATOL),
                       ("boundary_q", REFERENCE_POSTURE_ATOL),
                       ("cloud_q", REFERENCE_POSTURE_ATOL)):  # fmt: skip
        a, b = getattr(fresh, name), getattr(shipped, name)
        np.testing.assert_allclose(a, b, rtol=0, atol=atol, err_msg=name)
    acc = {k: v for k, v in fresh.accuracy.items() if "seconds" not in k}
    old = {k: v for k, v in shipped.accuracy.items() if "seconds" not in k}
    assert sorted(acc) == sorted(old)
    for k, v in acc.items():
        if isinstance(v, float):
            assert math.isclose(v, old[k], rel_tol=REFERENCE_ACCURACY_RTOL, abs_tol=EXACT_ATOL), k
        else:
            assert v == old[k], k


# --------------------------------------------------------------------------- not served
def test_other_settings_do_not_look_at_the_shipped_region(tmp_path):
    with _no_warnings():
        assert load_cached(scenario(SMALLEST), cache_dir=tmp_path, resolution=199) is None
        assert load_cached(scenario(SMALLEST), cache_dir=tmp_path, seed=1) is None


def test_refresh_builds_even_when_shipped(tmp_path, fake_build):
    region = reference_region(scenario(SMALLEST), cache_dir=tmp_path, refresh=True)
    assert len(fake_build) == 1 and fake_build[0] == region.key
    assert len(list(tmp_path.glob("*.npz"))) == 1  # written to the user's cache


def test_a_version_bump_makes_the_shipped_region_unusable(tmp_path, monkeypatch, fake_build):
    monkeypatch.setattr(cache, "REFERENCE_VERSION", REFERENCE_VERSION + 1)
    with pytest.warns(CacheWarning, match=f"expected version {REFERENCE_VERSION + 1}"):
        reference_region(scenario(SMALLEST), cache_dir=tmp_path)
    assert len(fake_build) == 1


def test_another_scenario_of_a_shipped_name_is_built(tmp_path, fake_build):
    other = chain_scenario([1.0, 1.0, 1.0], [1.0, 1.0, 1.0], [-90] * 3, [90] * 3, name=SMALLEST)
    with pytest.warns(CacheWarning, match="expected key"):
        reference_region(other, cache_dir=tmp_path)
    assert len(fake_build) == 1


# --------------------------------------------------------------------------- damaged
def _flip_npz(folder: Path) -> None:
    npz = folder / shipped_path(SMALLEST).name
    data = bytearray(npz.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 16] = bytes(b ^ 0xFF for b in data[mid : mid + 16])
    npz.write_bytes(bytes(data))


def _truncate_npz(folder: Path) -> None:
    npz = folder / shipped_path(SMALLEST).name
    npz.write_bytes(npz.read_bytes()[:1000])


def _break_json(folder: Path) -> None:
    (folder / shipped_path(SMALLEST).name).with_suffix(".json").write_text("{")


def _edit_content(folder: Path) -> None:
    # a consistent edit (shapes, dtypes, d* = 0 inside all still right): only the hash sees it
    npz = folder / shipped_path(SMALLEST).name
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    iy, ix = np.argwhere(np.isfinite(arrays["dist"]) & ~arrays["raster"])[0]
    arrays["dist"][iy, ix] *= 1.5
    np.savez_compressed(npz, **arrays)


@pytest.mark.parametrize(
    "damage, reason",
    [
        (_flip_npz, "unreadable|hash|expected"),
        (_truncate_npz, "unreadable"),
        (_break_json, "unreadable"),
        (_edit_content, "hash"),
    ],
    ids=["flipped-bytes", "truncated", "broken-json", "edited-content"],
)
def test_a_damaged_shipped_region_warns_and_falls_back(
    damage, reason, tmp_path, shipped_copy, fake_build
):
    damage(shipped_copy)
    sc = scenario(SMALLEST)
    with pytest.warns(CacheWarning, match=reason):
        region = reference_region(sc, cache_dir=tmp_path / "user")
    assert len(fake_build) == 1  # built ...
    assert len(list((tmp_path / "user").glob("*.npz"))) == 1  # ... and kept in the user cache
    with pytest.warns(CacheWarning, match=reason):  # the shipped file is still damaged
        again = reference_region(sc, cache_dir=tmp_path / "user")
    assert len(fake_build) == 1 and again.key == region.key  # served by the user cache
