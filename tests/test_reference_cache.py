"""The reference cache: damaged or foreign files warn and are rebuilt; writes are atomic."""

from __future__ import annotations

import builtins
import contextlib
import io
import json
import os
import struct
import warnings
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from qpcom.errors import InvalidInputError
from qpcom.region import cache
from qpcom.region.cache import REFERENCE_VERSION, CacheWarning
from qpcom.region.reference import load_cached, reference_region
from qpcom.scenarios import chain_scenario

KW = dict(resolution=16, samples=400, check_goals=0)


def tiny():
    return chain_scenario([1.0, 0.5], [1.0, 1.0], [-30, -60], [30, 60], name="tiny")


@pytest.fixture
def cached(tmp_path):
    """A tiny scenario, its region built into ``tmp_path`` and the ``.npz`` path."""
    sc = tiny()
    ref = reference_region(sc, cache_dir=tmp_path, **KW)
    (npz,) = tmp_path.glob("*.npz")
    return sc, ref, npz


def assert_rebuilt(sc, ref, folder):
    """A warning names the cache, the region is rebuilt as before, and the cache is good again."""
    with pytest.warns(CacheWarning, match="cache"):
        again = reference_region(sc, cache_dir=folder, **KW)
    assert again.key == ref.key
    np.testing.assert_array_equal(again.raster, ref.raster)
    np.testing.assert_array_equal(again.boundary, ref.boundary)
    with _no_warnings():
        loaded = load_cached(sc, cache_dir=folder, **KW)
    assert loaded is not None
    np.testing.assert_array_equal(loaded.raster, ref.raster)


@contextlib.contextmanager
def _no_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def _member_data(npz: Path, member: str) -> tuple[int, int]:
    """Offset and size of a member's compressed bytes inside a zip file."""
    data = npz.read_bytes()
    info = zipfile.ZipFile(io.BytesIO(data)).getinfo(member)
    name_len, extra_len = struct.unpack(
        "<HH", data[info.header_offset + 26 : info.header_offset + 30]
    )
    return info.header_offset + 30 + name_len + extra_len, info.compress_size


# --------------------------------------------------------------------------- unreadable
def test_truncated_npz(cached):
    sc, ref, npz = cached
    data = npz.read_bytes()
    npz.write_bytes(data[: len(data) // 2])
    with pytest.raises(zipfile.BadZipFile):
        np.load(npz)
    assert_rebuilt(sc, ref, npz.parent)


def test_empty_npz(cached):
    sc, ref, npz = cached
    npz.write_bytes(b"")
    with pytest.raises(EOFError):
        np.load(npz)
    assert_rebuilt(sc, ref, npz.parent)


def test_flipped_bytes(cached):
    sc, ref, npz = cached
    start, _ = _member_data(npz, "near.npy")
    data = bytearray(npz.read_bytes())
    for j in range(start, start + 8):  # the first deflate block's header
        data[j] ^= 0xFF
    npz.write_bytes(bytes(data))
    with pytest.raises(zlib.error), np.load(npz) as z:
        z["near"]
    assert_rebuilt(sc, ref, npz.parent)


@pytest.mark.parametrize("text", ["[1, 2, 3]", '"reference"', "null", "{", "\xff\xfe"])
def test_json_of_the_wrong_type_or_not_json(cached, text):
    sc, ref, npz = cached
    npz.with_suffix(".json").write_bytes(text.encode("latin-1"))
    assert_rebuilt(sc, ref, npz.parent)


def _deny(monkeypatch, folder: Path) -> None:
    """Make every file operation inside ``folder`` fail as in a mode-000 folder."""
    folder = str(folder)

    def inside(path) -> bool:
        return isinstance(path, (str, os.PathLike)) and os.fspath(path).startswith(folder)

    def denied(real):
        def call(path, *a, **k):
            if inside(path):
                raise PermissionError(13, "Permission denied", os.fspath(path))
            return real(path, *a, **k)

        return call

    for mod, name in (
        (os, "stat"),
        (os, "open"),
        (os, "mkdir"),
        (os, "listdir"),
        (builtins, "open"),
        (io, "open"),
    ):
        monkeypatch.setattr(mod, name, denied(getattr(mod, name)))


def test_unreadable_cache_folder(cached, monkeypatch):
    # tests run as root, which ignores mode bits: the folder's refusals are simulated
    sc, ref, npz = cached
    _deny(monkeypatch, npz.parent)
    with pytest.warns(CacheWarning) as seen:
        again = reference_region(sc, cache_dir=npz.parent, **KW)
    messages = [str(w.message) for w in seen]
    assert any("unreadable" in m and "PermissionError" in m for m in messages)
    assert any("could not write" in m for m in messages)
    np.testing.assert_array_equal(again.raster, ref.raster)
    with pytest.warns(CacheWarning, match="PermissionError"):
        assert load_cached(sc, cache_dir=npz.parent, **KW) is None


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root ignores mode bits")
def test_mode_000_cache_folder(cached):
    sc, ref, npz = cached
    npz.parent.chmod(0)
    try:
        with pytest.warns(CacheWarning):
            again = reference_region(sc, cache_dir=npz.parent, **KW)
    finally:
        npz.parent.chmod(0o755)
    np.testing.assert_array_equal(again.raster, ref.raster)


# --------------------------------------------------------------------------- wrong content
def _edit_json(npz: Path, **changes) -> None:
    path = npz.with_suffix(".json")
    meta = json.loads(path.read_text())
    meta.update(changes)
    path.write_text(json.dumps(meta))


def _edit_npz(npz: Path, **changes) -> None:
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    arrays.update(changes)
    np.savez_compressed(npz, **arrays)


@pytest.mark.parametrize(
    "edit",
    [
        pytest.param(lambda p: _edit_npz(p, raster=np.ones((3, 3), bool)), id="raster-3x3"),
        pytest.param(lambda p: _edit_json(p, pixel=-1), id="pixel-negative"),
        pytest.param(lambda p: _edit_json(p, pixel="0.1"), id="pixel-string"),
        pytest.param(lambda p: _edit_json(p, key="0" * 20), id="another-key"),
        pytest.param(lambda p: _edit_json(p, version=REFERENCE_VERSION + 1), id="future-version"),
        pytest.param(lambda p: _edit_json(p, settings={**KW, "seed": 1}), id="other-settings"),
        pytest.param(lambda p: _edit_json(p, extent=[0, 1, 0]), id="short-extent"),
        pytest.param(lambda p: _edit_json(p, accuracy=[]), id="accuracy-list"),
        pytest.param(lambda p: _edit_npz(p, raster=np.zeros((16, 10), bool)), id="empty-raster"),
        pytest.param(lambda p: _edit_npz(p, cloud_q=np.full((3, 2), 9.0)), id="cloud-mismatch"),
        pytest.param(lambda p: _edit_npz(p, boundary_q=np.full((2, 2), np.nan)), id="nan-postures"),
        pytest.param(lambda p: _edit_npz(p, dist=np.zeros((16, 10), int)), id="dist-dtype"),
    ],
)
def test_content_that_parses_but_is_wrong(cached, edit):
    sc, ref, npz = cached
    assert ref.raster.shape == (16, 10)  # the edits above are made for this shape
    edit(npz)
    assert_rebuilt(sc, ref, npz.parent)


# --------------------------------------------------------------------------- writing
def test_writes_use_unique_temporary_names(cached, monkeypatch):
    sc, ref, npz = cached
    moved = []
    real = os.replace

    def replace(src, dst):
        moved.append((os.fspath(src), os.fspath(dst)))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    for _ in range(2):
        assert cache.save(ref, npz)
    sources = [s for s, _ in moved]
    assert len(sources) == 4 and len(set(sources)) == 4
    assert {Path(d).name for _, d in moved} == {npz.name, npz.with_suffix(".json").name}
    assert all(Path(s).parent == npz.parent for s in sources)
    assert sorted(p.name for p in npz.parent.iterdir()) == sorted(
        [npz.name, npz.with_suffix(".json").name]
    )


def test_a_failed_write_warns_and_leaves_no_temporary_file(cached, monkeypatch):
    sc, ref, npz = cached
    before = sorted(npz.parent.iterdir())

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", full)
    with pytest.warns(CacheWarning, match="could not write"):
        assert not cache.save(ref, npz)
    assert sorted(npz.parent.iterdir()) == before


# --------------------------------------------------------------------------- load_cached
def test_load_cached_never_builds(tmp_path):
    sc = tiny()
    with _no_warnings():
        assert load_cached(sc, cache_dir=tmp_path, **KW) is None
    assert list(tmp_path.iterdir()) == []
    ref = reference_region(sc, cache_dir=tmp_path, **KW)
    got = load_cached(sc, cache_dir=tmp_path, **KW)
    assert got is not None and got.key == ref.key and got.method == ref.method
    np.testing.assert_array_equal(got.dist, ref.dist)
    np.testing.assert_array_equal(got.distance([[3.0, 3.0]]), ref.distance([[3.0, 3.0]]))
    assert load_cached(sc, cache_dir=tmp_path, **{**KW, "resolution": 17}) is None


def test_bad_cache_dir():
    with pytest.raises(InvalidInputError, match="cache_dir"):
        reference_region(tiny(), cache_dir=3, **KW)
    with pytest.raises(InvalidInputError, match="cache_dir"):
        load_cached(tiny(), cache_dir=3.5, **KW)


def test_content_that_differs_from_its_hash(cached):
    # a consistent edit (shapes, dtypes, d* = 0 inside still right): only the hash sees it
    sc, ref, npz = cached
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    iy, ix = np.argwhere(np.isfinite(arrays["dist"]) & ~arrays["raster"])[0]
    arrays["dist"][iy, ix] *= 1.5
    np.savez_compressed(npz, **arrays)
    with pytest.warns(CacheWarning, match="hash"):
        assert load_cached(sc, cache_dir=npz.parent, **KW) is None
    assert_rebuilt(sc, ref, npz.parent)


def test_the_json_records_version_key_and_content_hash(cached):
    sc, ref, npz = cached
    meta = json.loads(npz.with_suffix(".json").read_text())
    assert meta["version"] == REFERENCE_VERSION and meta["key"] == ref.key
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    assert meta["content_sha256"] == cache.content_hash(meta, arrays)
