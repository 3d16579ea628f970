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
    RecursionError,  # JSON nested deeper than the interpreter's stack
    OverflowError,  # numbers too large for a float (checked for, kept as a safety net)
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
            meta = _read_json(fh)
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
_MAX_JSON_BYTES = 1 << 20
"""Largest ``.json`` read [bytes] (a region's is about 1.5 kB): a bigger one is refused."""

_FLOAT = np.dtype(np.float64)
_BOOL = np.dtype(np.bool_)

_POINT_RTOL = 1e-8
"""The stored points must be the images of their stored postures to ``_POINT_RTOL × scale``
(the builder proves them to ``INSIDE_TOL = 1e-11 × scale``); ties extent and pixel to the
region."""


def _read_json(fh: IO[bytes]) -> Any:
    """Parse a ``.json`` of at most :data:`_MAX_JSON_BYTES` bytes."""
    text = fh.read(_MAX_JSON_BYTES + 1)
    if len(text) > _MAX_JSON_BYTES:
        raise _Invalid(f"expected a .json of at most {_MAX_JSON_BYTES} bytes, got more")
    return json.loads(text)


def load(
    path: str | os.PathLike, problem: RegionProblem, *, key: str, settings: dict
) -> ReferenceRegion | None:
    """Read the region of ``key`` from ``path`` (``.npz``) and its ``.json``.

    The ``.json`` is read first (at most :data:`_MAX_JSON_BYTES`) and checked; it fixes
    the raster's shape ``(ny, nx)``, so each array's ``.npy`` header (shape, dtype) is
    checked before its data is read: a hostile file cannot make the reader allocate more
    than the region of these settings holds.

    Parameters
    ----------
    path : the ``.npz`` file (see :func:`cache_path`).
    problem : the region's problem (kept by the region for its queries; its joint count
        and bounds check the stored postures, its kinematics the stored points).
    key, settings : what the files must hold (see :func:`cache_key`).

    Returns
    -------
    The region, or None when the files are absent, or unusable: unreadable, damaged,
    not parsing, holding another key, version, settings, non-finite or inconsistent
    numbers (extent, pixel, seconds, accuracy), arrays of other shapes or dtypes, points
    that are not the images of their postures, or content that differs from its
    recorded :func:`content_hash` (each of these with a :class:`CacheWarning` naming the
    file and the reason). It never raises.
    """
    path = Path(path)
    try:
        with open(path.with_suffix(".json"), "rb") as fj, open(path, "rb") as fz:
            meta = _read_json(fj)
            ny, nx = _check_meta(meta, key, settings)
            arrays = _read_arrays(fz, ny, nx, problem.n)
        _check_arrays(meta, arrays, problem)
    except FileNotFoundError:
        return None
    except _Invalid as e:
        _warn(f"reference: ignoring the cache {path}: {e}")
        return None
    except _READ_ERRORS as e:
        _warn(f"reference: ignoring the unreadable cache {path}: {type(e).__name__}: {e}")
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


def _real(value: Any) -> bool:
    """Tell whether ``value`` is a JSON number (not a bool) that converts to a float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        float(value)
    except OverflowError:
        return False
    return True


def _number(value: Any) -> bool:
    """Tell whether ``value`` is a JSON number (not a bool) whose float is finite."""
    return _real(value) and math.isfinite(float(value))


def _expect(ok: bool, what: str) -> None:
    if not ok:
        raise _Invalid(what)


def _check_meta(meta: Any, key: str, settings: dict) -> tuple[int, int]:
    """Raise :class:`_Invalid` unless ``meta`` describes the region of ``key``; return ``(ny, nx)``.

    The extent must be ``nx × ny`` whole pixels, ``max(nx, ny)`` within one of
    ``settings["resolution"]``, all numbers finite (``pixel > 0``, ``seconds >= 0``).
    """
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
    for name, value in meta["accuracy"].items():
        _expect(
            isinstance(value, str) or _real(value),
            f"expected accuracy[{name!r}] a string or a number, got {_short(value)}",
        )
    tol = meta["accuracy"].get("check_max_abs_difference", 0.0)  # inf: a check goal unsolved
    _expect(
        _real(tol) and float(tol) >= 0,
        f"expected accuracy['check_max_abs_difference'] a number >= 0, got {_short(tol)}",
    )
    seconds = meta.get("seconds")
    _expect(_number(seconds) and seconds >= 0, f"expected seconds >= 0, got {_short(seconds)}")
    pixel = meta.get("pixel")
    _expect(_number(pixel) and pixel > 0, f"expected a finite pixel size > 0, got {_short(pixel)}")
    ext = meta.get("extent")
    _expect(
        isinstance(ext, list) and len(ext) == 4 and all(_number(v) for v in ext),
        f"expected an extent of 4 finite numbers, got {_short(ext)}",
    )
    x0, x1, y0, y1 = (float(v) for v in ext)
    px = float(pixel)
    res = settings["resolution"]
    fx, fy = (x1 - x0) / px, (y1 - y0) / px  # inf or NaN when absurd: refused below
    _expect(
        all(math.isfinite(f) and 0.5 <= f <= res + 1.5 for f in (fx, fy)),
        f"expected an extent of 1 to {res + 1} pixels {_short(pixel)} a side, got {_short(ext)}",
    )
    nx, ny = round(fx), round(fy)
    _expect(
        min(nx, ny) >= 1
        and math.isclose(x0 + nx * px, x1, rel_tol=1e-9, abs_tol=1e-9 * px)
        and math.isclose(y0 + ny * px, y1, rel_tol=1e-9, abs_tol=1e-9 * px),
        f"extent {ext} is not a whole number of pixels {pixel}",
    )
    _expect(
        abs(max(nx, ny) - res) <= 1,
        f"expected about {res} pixels along the longer side, got {max(nx, ny)}",
    )
    return ny, nx


def _short(value: Any, limit: int = 80) -> str:
    """``repr`` of a value read from a file, cut to ``limit`` characters."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # ints of more than 4300 digits, deep nesting
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _npy_header(f: IO[bytes]) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype from the header of a ``.npy`` stream, without reading its data."""
    version = np.lib.format.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(f)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(f)
    else:
        raise _Invalid(f"expected a .npy of format 1.0 or 2.0, got {version}")
    return tuple(shape), dtype


def _read_arrays(fh: IO[bytes], ny: int, nx: int, n: int) -> dict[str, np.ndarray]:
    """Read the arrays of an ``.npz``, each after checking its header's shape and dtype.

    ``raster`` (ny, nx) bool, ``dist`` (ny, nx), ``near`` (ny, nx, 2); ``cloud_x`` (M, 2)
    and ``cloud_q`` (M, n) with M the raster's inside pixels; ``boundary`` (N, 2) and
    ``boundary_q`` (N, n) with N <= ny × nx; all but ``raster`` float64.
    """
    arrays: dict[str, np.ndarray] = {}
    with zipfile.ZipFile(fh) as zf:
        for name in _ARRAYS:
            if name == "raster":
                want: tuple[int | None, ...] = (ny, nx)
            elif name in ("dist", "near"):
                want = (ny, nx) if name == "dist" else (ny, nx, 2)
            else:
                rows = int(arrays["raster"].sum()) if name.startswith("cloud") else None
                want = (rows, 2) if name.endswith("x") or name == "boundary" else (rows, n)
            dtype = _BOOL if name == "raster" else _FLOAT
            with zf.open(f"{name}.npy") as f:
                shape, got = _npy_header(f)
            _expect(
                len(shape) == len(want)
                and all(w is None or s == w for s, w in zip(shape, want))
                and (shape[0] <= ny * nx),
                f"expected {name} of shape {want}, got {shape}",
            )
            _expect(got == dtype, f"expected {name} of dtype {dtype}, got {got}")
            with zf.open(f"{name}.npy") as f:
                a = np.lib.format.read_array(f, allow_pickle=False)
            _expect(a.shape == shape and a.dtype == dtype, f"{name} does not match its header")
            arrays[name] = a
    return arrays


def _check_arrays(meta: dict, arrays: dict, problem: RegionProblem) -> None:
    """Raise :class:`_Invalid` unless the arrays are consistent with ``meta`` and ``problem``.

    Values: an inside pixel, ``d* = 0`` inside and NaN (not computed) or finite >= 0
    elsewhere, no infinite ``near``, finite points, postures within the joint limits,
    ``cloud_x`` the centres of the inside pixels (row by row), stored points the images
    of their postures (:data:`_POINT_RTOL`), then the content hash.
    """
    raster, dist = arrays["raster"], arrays["dist"]
    _expect(bool(raster.any()), "expected a raster with an inside pixel, got none")
    _expect(bool(np.all(dist[raster] == 0.0)), "expected d* = 0 on the inside pixels")
    _expect(
        bool(np.all(np.isnan(dist) | (np.isfinite(dist) & (dist >= 0.0)))),
        "expected d* >= 0 or NaN (not computed) on every pixel",
    )
    _expect(not bool(np.isinf(arrays["near"]).any()), "expected no infinite value in near")
    _expect(
        len(arrays["boundary"]) == len(arrays["boundary_q"]),
        "boundary and boundary_q differ in length",
    )
    for name in ("boundary", "boundary_q", "cloud_x", "cloud_q"):
        _expect(bool(np.all(np.isfinite(arrays[name]))), f"expected finite {name}")
    for name in ("boundary_q", "cloud_q"):
        q = arrays[name]
        _expect(
            bool(np.all(q >= problem.lower - 1e-9) and np.all(q <= problem.upper + 1e-9)),
            f"expected {name} within the joint limits",
        )
    x0, _, y0, _ = (float(v) for v in meta["extent"])
    px = float(meta["pixel"])
    iy, ix = np.nonzero(raster)
    centres = np.column_stack((x0 + (ix + 0.5) * px, y0 + (iy + 0.5) * px))
    _expect(
        bool(np.all(np.abs(arrays["cloud_x"] - centres) <= 1e-9 * px)),
        "expected cloud_x at the centres of the inside pixels of the extent",
    )
    tol = _POINT_RTOL * problem.scale
    for pts, qs in (("cloud_x", "cloud_q"), ("boundary", "boundary_q")):
        if len(arrays[qs]):
            err = float(np.max(np.abs(problem.values(arrays[qs]) - arrays[pts])))
            _expect(err <= tol, f"expected {pts} the points of {qs}, off by {err:.3g}")
    recorded = meta.get("content_sha256")
    _expect(
        recorded == content_hash(meta, arrays),
        f"the content does not match its recorded hash {_short(recorded)}",
    )
