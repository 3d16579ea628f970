"""The on-disk cache of reference regions: a ``.npz`` of arrays and a ``.json`` of the rest.

A region is stored as ``reference-<name>-<key>.npz`` and ``.json`` in the cache folder
(:func:`default_cache_dir`). The key (:func:`cache_key`) hashes the model, the tasks,
the start posture, the build settings and :data:`REFERENCE_VERSION`, so a changed
scenario or builder gets a new file. The ``.json`` also records
:func:`content_hash` of everything stored. Reading never trusts the files: a file that
cannot be read, does not parse, holds anything but the region of that key with
consistent shapes, or whose content does not match its recorded hash gives a
:class:`CacheWarning` and counts as absent (the caller rebuilds). Files are written
under a unique temporary name in the cache folder, then renamed over the target (atomic
on POSIX), so concurrent builders never see half a file.

The regions shipped with the package (:data:`SHIPPED_DIR`, one per scenario name:
:func:`shipped_path`) are files of the same format, read by the same :func:`load`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import warnings
import zipfile
import zlib
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

from qpcom.errors import QpcomWarning
from qpcom.region.problem import RegionProblem
from qpcom.region.raster import ReferenceRegion

__all__ = [
    "REFERENCE_VERSION",
    "CacheWarning",
    "default_cache_dir",
    "cache_key",
    "cache_path",
    "content_hash",
    "load",
    "save",
    "shipped_path",
    "shipped_settings",
    "SHIPPED_DIR",
]

REFERENCE_VERSION = 4
"""Version of the builder and of the file format: part of the key, checked on load."""

SHIPPED_DIR = Path(__file__).resolve().parent / "data"
"""Folder of the reference regions shipped with the package (``comparisons/build_references.py``)."""

_ARRAYS = ("raster", "dist", "near", "boundary", "boundary_q", "cloud_x", "cloud_q")

# everything reading a damaged or foreign file can raise
_READ_ERRORS = (
    OSError,
    EOFError,
    ValueError,
    KeyError,
    TypeError,
    zipfile.BadZipFile,
    zlib.error,
)


class CacheWarning(QpcomWarning):
    """A cached reference region could not be used or written (it is rebuilt or not kept)."""


class _Invalid(ValueError):
    """The cache files parse but do not hold the expected region."""


def default_cache_dir() -> Path:
    """``$QPCOM_CACHE`` or ``~/.cache/qpcom``."""
    env = os.environ.get("QPCOM_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "qpcom"


def cache_key(problem: RegionProblem, q0: np.ndarray, settings: dict) -> str:
    """Hash (20 hex digits) of the problem, the start posture, the settings and the version."""
    doc = {
        "problem": problem.describe(),
        "q0": [float(v) for v in q0],
        "settings": settings,
        "version": REFERENCE_VERSION,
    }
    blob = json.dumps(doc, sort_keys=True, default=float).encode()
    return hashlib.sha256(blob).hexdigest()[:20]


def cache_path(cache_dir: str | os.PathLike, name: str, key: str) -> Path:
    """Return the ``.npz`` path of a region (its ``.json`` sits beside it)."""
    return Path(cache_dir) / f"reference-{_safe(name)}-{key}.npz"


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in str(name))


def shipped_path(name: str) -> Path:
    """Return the ``.npz`` path of the shipped region of scenario ``name`` (it may not exist)."""
    return SHIPPED_DIR / f"reference-{_safe(name)}.npz"


def shipped_settings(name: str) -> dict | None:
    """Return the build settings recorded by the shipped region of ``name``.

    None when nothing is shipped under that name or its ``.json`` cannot be read as an
    object with settings (:func:`load` then says why, with a :class:`CacheWarning`).
    """
    try:
        with open(shipped_path(name).with_suffix(".json"), "rb") as fh:
            meta = json.load(fh)
    except _READ_ERRORS:
        return None
    settings = meta.get("settings") if isinstance(meta, dict) else None
    return settings if isinstance(settings, dict) else None


def content_hash(meta: dict, arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 (hex) of a region's stored content.

    Hashes ``meta`` (the ``.json`` fields but the hash itself, as sorted JSON) and, for
    each array of the ``.npz``, its name, dtype, shape and C-order bytes.
    """
    h = hashlib.sha256()
    body = {k: v for k, v in meta.items() if k != "content_sha256"}
    h.update(json.dumps(body, sort_keys=True, default=float).encode())
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"\n{name} {a.dtype.str} {a.shape}\n".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _warn(message: str) -> None:
    warnings.warn(message, CacheWarning, stacklevel=3)


# --------------------------------------------------------------------------- writing
def _write_atomic(path: Path, write: Callable[[IO[bytes]], Any]) -> None:
    """Write ``path`` through a unique temporary file in its folder, then rename it."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save(region: ReferenceRegion, path: str | os.PathLike) -> bool:
    """Write ``region`` to ``path`` (``.npz``) and its ``.json``.

    Returns
    -------
    True when written; False (with a :class:`CacheWarning`) when the folder or the files
    cannot be written.
    """
    path = Path(path)
    meta = {
        "name": region.name,
        "key": region.key,
        "extent": list(region.extent),
        "pixel": region.pixel,
        "method": region.method,
        "accuracy": region.accuracy,
        "settings": region.settings,
        "seconds": region.seconds,
        "version": REFERENCE_VERSION,
    }
    arrays = {k: getattr(region, k) for k in _ARRAYS}
    meta = json.loads(json.dumps(meta, default=float))  # as it will read back
    meta["content_sha256"] = content_hash(meta, arrays)
    text = json.dumps(meta, indent=2).encode()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))
        _write_atomic(path.with_suffix(".json"), lambda fh: fh.write(text))
    except OSError as e:
        _warn(f"reference: could not write the cache {path}: {e}")
        return False
    return True


# --------------------------------------------------------------------------- reading
def load(
    path: str | os.PathLike, problem: RegionProblem, *, key: str, settings: dict
) -> ReferenceRegion | None:
    """Read the region of ``key`` from ``path`` (``.npz``) and its ``.json``.

    Parameters
    ----------
    path : the ``.npz`` file (see :func:`cache_path`).
    problem : the region's problem (kept by the region for its queries; its joint count
        and bounds check the stored postures).
    key, settings : what the files must hold (see :func:`cache_key`).

    Returns
    -------
    The region, or None when the files are absent, or unusable: unreadable, damaged,
    not parsing, holding another key, version, settings or inconsistent arrays, or
    content that differs from its recorded :func:`content_hash` (each of these with a
    :class:`CacheWarning` naming the file and the reason).
    """
    path = Path(path)
    try:
        with open(path.with_suffix(".json"), "rb") as fh:
            meta = json.load(fh)
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            arrays = {k: z[k] for k in _ARRAYS}
    except FileNotFoundError:
        return None
    except _READ_ERRORS as e:
        _warn(f"reference: ignoring the unreadable cache {path}: {type(e).__name__}: {e}")
        return None
    try:
        _check(meta, arrays, problem, key, settings)
    except _Invalid as e:
        _warn(f"reference: ignoring the cache {path}: {e}")
        return None
    return ReferenceRegion(
        name=meta["name"],
        key=meta["key"],
        raster=arrays["raster"],
        extent=tuple(float(v) for v in meta["extent"]),
        pixel=float(meta["pixel"]),
        dist=arrays["dist"],
        near=arrays["near"],
        boundary=arrays["boundary"],
        boundary_q=arrays["boundary_q"],
        cloud_x=arrays["cloud_x"],
        cloud_q=arrays["cloud_q"],
        method=meta["method"],
        accuracy=meta["accuracy"],
        settings=meta["settings"],
        seconds=float(meta["seconds"]),
        problem=problem,
    )


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _expect(ok: bool, what: str) -> None:
    if not ok:
        raise _Invalid(what)


def _check(meta: Any, arrays: dict, problem: RegionProblem, key: str, settings: dict) -> None:
    """Raise :class:`_Invalid` unless the files hold the region of ``key``, consistently."""
    _expect(isinstance(meta, dict), f"expected a JSON object, got {type(meta).__name__}")
    version = meta.get("version")
    _expect(
        version == REFERENCE_VERSION and not isinstance(version, bool),
        f"expected version {REFERENCE_VERSION}, got {version!r}",
    )
    _expect(meta.get("key") == key, f"expected key {key!r}, got {meta.get('key')!r}")
    _expect(
        meta.get("settings") == settings,
        f"expected settings {settings}, got {meta.get('settings')!r}",
    )
    for field_, kind in (("name", str), ("method", str), ("accuracy", dict)):
        _expect(isinstance(meta.get(field_), kind), f"expected {field_} of type {kind.__name__}")
    seconds = meta.get("seconds")
    _expect(_number(seconds) and seconds >= 0, f"expected seconds >= 0, got {seconds!r}")
    pixel = meta.get("pixel")
    _expect(_number(pixel) and pixel > 0, f"expected a pixel size > 0, got {pixel!r}")
    ext = meta.get("extent")
    _expect(
        isinstance(ext, list) and len(ext) == 4 and all(_number(v) for v in ext),
        f"expected an extent of 4 finite numbers, got {ext!r}",
    )
    x0, x1, y0, y1 = (float(v) for v in ext)
    nx = round((x1 - x0) / pixel)
    ny = round((y1 - y0) / pixel)
    _expect(
        nx >= 1
        and ny >= 1
        and math.isclose(x0 + nx * pixel, x1, rel_tol=1e-9, abs_tol=1e-9 * pixel)
        and math.isclose(y0 + ny * pixel, y1, rel_tol=1e-9, abs_tol=1e-9 * pixel),
        f"extent {ext} is not a whole number of pixels {pixel}",
    )
    res = settings["resolution"]
    _expect(
        abs(max(nx, ny) - res) <= 1,
        f"expected about {res} pixels along the longer side, got {max(nx, ny)}",
    )
    n = problem.n
    shapes = {
        "raster": (ny, nx),
        "dist": (ny, nx),
        "near": (ny, nx, 2),
        "boundary": (None, 2),
        "boundary_q": (None, n),
        "cloud_x": (None, 2),
        "cloud_q": (None, n),
    }
    for name, shape in shapes.items():
        a = arrays[name]
        _expect(
            a.ndim == len(shape) and all(s is None or s == t for s, t in zip(shape, a.shape)),
            f"expected {name} of shape {shape}, got {a.shape}",
        )
        dtype = "b" if name == "raster" else "f"
        _expect(a.dtype.kind == dtype, f"expected {name} of dtype kind {dtype!r}, got {a.dtype}")
    raster = arrays["raster"]
    _expect(bool(raster.any()), "expected a raster with an inside pixel, got none")
    _expect(bool(np.all(arrays["dist"][raster] == 0.0)), "expected d* = 0 on the inside pixels")
    _expect(
        len(arrays["boundary"]) == len(arrays["boundary_q"]),
        "boundary and boundary_q differ in length",
    )
    _expect(
        len(arrays["cloud_x"]) == len(arrays["cloud_q"]) == int(raster.sum()),
        "expected one cloud point and posture per inside pixel",
    )
    for name in ("boundary", "boundary_q", "cloud_x", "cloud_q"):
        _expect(bool(np.all(np.isfinite(arrays[name]))), f"expected finite {name}")
    for name in ("boundary_q", "cloud_q"):
        q = arrays[name]
        _expect(
            bool(np.all(q >= problem.lower - 1e-9) and np.all(q <= problem.upper + 1e-9)),
            f"expected {name} within the joint limits",
        )
    recorded = meta.get("content_sha256")
    _expect(
        recorded == content_hash(meta, arrays),
        f"the content does not match its recorded hash {recorded!r}",
    )
