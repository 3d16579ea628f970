"""The independent reference: the region a task point (the CoM) can reach, and ``d*(g)``.

Computed without the solvers under test: no :func:`qpcom.driver.solve`, no CIC, no QP
code, and not even the model's own forward kinematics. The design, one module each:

- :mod:`qpcom.region.problem`: the problem (``R = {x(θ) : θ in the box, h(θ) = h*}``)
  with its own batch kinematics, Gauss-Newton and the scipy polish of ``d*``;
- :mod:`qpcom.region.sampling`: the cloud of postures the build starts from;
- :mod:`qpcom.region.build`: the raster proven pixel by pixel, flood fill, holes
  re-opened, exact ``d*`` on the rim, the region's own accuracy check;
- :mod:`qpcom.region.raster`: :class:`ReferenceRegion`, the result and its queries;
- :mod:`qpcom.region.contours`: marching squares (the outline, the continuation path);
- :mod:`qpcom.region.cache`: the files the regions are kept in.

This module is the entry: :func:`reference_region` builds or loads a region,
:func:`load_cached` only loads one; the result is a
:class:`~qpcom.region.raster.ReferenceRegion`. Both look first at the regions shipped
with the package (:data:`SHIPPED`), then in the user's cache. How it is computed and how
accurate it is: ``docs/region.md``.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from qpcom.errors import InvalidInputError
from qpcom.model import PlanarTree
from qpcom.region.build import Progress, build_region
from qpcom.region.cache import (
    cache_key,
    cache_path,
    default_cache_dir,
    load,
    save,
    shipped_path,
    shipped_settings,
)
from qpcom.region.problem import RegionProblem, blas_single_thread
from qpcom.region.raster import ReferenceRegion
from qpcom.validation import check_int

__all__ = [
    "DEFAULT_SAMPLES",
    "SHIPPED",
    "load_cached",
    "reference_region",
    "stderr_progress",
]

DEFAULT_SAMPLES = 60000
"""Default size of the random parts of the posture cloud."""

SHIPPED = ("arm3", "arm20", "arm20-fixed-end")
"""Scenarios whose region is shipped with the package, at the default settings.

The border scenarios of ``qpcom compare`` (``resolution=200``, ``samples``
:data:`DEFAULT_SAMPLES`, ``seed=0``, ``check_goals=24``), written into
:data:`qpcom.region.cache.SHIPPED_DIR` by ``comparisons/build_references.py``.
"""


def stderr_progress(stage: str, done: int, total: int) -> None:
    """Progress callback for :func:`reference_region` writing a one-line counter to stderr."""
    sys.stderr.write(f"\rreference: {stage} {done}/{total}   ")
    if done >= total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _prepare(scenario, resolution, samples, seed, check_goals, cache_dir):
    """Validate the arguments; return the problem, q0, settings, key and cache path."""
    resolution = check_int("resolution", resolution, minimum=16)
    samples = DEFAULT_SAMPLES if samples is None else check_int("samples", samples, minimum=100)
    seed = check_int("seed", seed, minimum=0)
    check_goals = check_int("check_goals", check_goals, minimum=0)
    for attr in ("model", "q0", "tasks"):
        if not hasattr(scenario, attr):
            raise InvalidInputError(
                f"scenario: expected a Scenario (with model, q0, tasks), got "
                f"{type(scenario).__name__} without {attr!r}"
            )
    if not isinstance(scenario.model, PlanarTree):
        raise InvalidInputError(
            f"scenario: the reference region is built for planar figures, got "
            f"{type(scenario.model).__name__} (a standing figure's reference: "
            "qpcom.region.spatial.ground_reference)"
        )
    if cache_dir is not None and not isinstance(cache_dir, (str, os.PathLike)):
        raise InvalidInputError(
            f"cache_dir: expected a path (str or os.PathLike), got {type(cache_dir).__name__}"
        )
    problem = RegionProblem(scenario.model, scenario.tasks)
    q0 = scenario.model.check_posture(scenario.q0, "scenario.q0")
    settings = {
        "resolution": resolution,
        "samples": samples,
        "seed": seed,
        "check_goals": check_goals,
    }
    key = cache_key(problem, q0, settings)
    name = getattr(scenario, "name", "custom")
    path = cache_path(default_cache_dir() if cache_dir is None else Path(cache_dir), name, key)
    return problem, q0, settings, key, name, path


def _load(problem, settings, key, name, path) -> ReferenceRegion | None:
    """Return the shipped region of ``name`` if built with ``settings``, else the cached one.

    A shipped region built with other settings is not looked at; one built with these
    settings but holding another key (another scenario of that name, or an older
    :data:`~qpcom.region.cache.REFERENCE_VERSION`), or damaged, is rejected by
    :func:`~qpcom.region.cache.load` with a :class:`~qpcom.region.cache.CacheWarning`.
    """
    shipped = shipped_path(name)
    if shipped.with_suffix(".json").exists() and shipped_settings(name) in (settings, None):
        region = load(shipped, problem, key=key, settings=settings)
        if region is not None:
            return region
    return load(path, problem, key=key, settings=settings)


def reference_region(
    scenario,
    *,
    resolution: int = 200,
    samples: int | None = None,
    seed: int = 0,
    cache_dir: str | os.PathLike | None = None,
    refresh: bool = False,
    progress: Progress | None = None,
    check_goals: int = 24,
) -> ReferenceRegion:
    """Return the reference region of ``scenario``: shipped, cached, or built.

    Looked for, in this order: the region shipped with the package (the scenarios of
    :data:`SHIPPED`, at the default settings: ``resolution=200``, ``samples=60000``,
    ``seed=0``, ``check_goals=24``; any other setting or scenario is not shipped); the
    user's cache; else it is built (minutes for 20 joints) and written to the cache.
    Shipped and cached files are held to the same checks (key, version, content hash,
    shapes): one that fails them gives a :class:`~qpcom.region.cache.CacheWarning` and
    the next source is tried.

    Parameters
    ----------
    scenario : :class:`qpcom.scenarios.Scenario`
        Needs ``model``, ``q0``, ``tasks`` (the region of ``tasks``, see
        :class:`~qpcom.region.problem.RegionProblem`).
    resolution : int
        Pixels along the longer side of the raster (>= 16).
    samples : int, optional
        Size of the random parts of the posture cloud; default :data:`DEFAULT_SAMPLES`
        (a grid of about that many for ``n <= 4``).
    seed : int
        Seed of the random parts.
    cache_dir : path, optional
        Where the ``.npz`` + ``.json`` pair is kept; default
        :func:`~qpcom.region.cache.default_cache_dir`. The file name holds a hash of the
        model, the tasks, the start posture and these settings, so a changed scenario is
        rebuilt. A cache that cannot be used gives a
        :class:`~qpcom.region.cache.CacheWarning` and is rebuilt; one that cannot be
        written gives a warning too.
    refresh : bool
        Build even if shipped or cached (the result goes to the cache).
    progress : callable, optional
        ``callback(stage, done, total)`` called while building (e.g.
        :func:`stderr_progress`).
    check_goals : int
        Number of test goals of the independent accuracy check (0: skip).

    Returns
    -------
    ReferenceRegion

    Raises
    ------
    InvalidInputError
        Bad settings, not a scenario, or a task stack the reference cannot hold.
    """
    problem, q0, settings, key, name, path = _prepare(
        scenario, resolution, samples, seed, check_goals, cache_dir
    )
    if not refresh:
        region = _load(problem, settings, key, name, path)
        if region is not None:
            return region
    with blas_single_thread():
        region = build_region(problem, q0, name, key, settings, progress)
    save(region, path)
    return region


def load_cached(
    scenario,
    *,
    resolution: int = 200,
    samples: int | None = None,
    seed: int = 0,
    cache_dir: str | os.PathLike | None = None,
    check_goals: int = 24,
) -> ReferenceRegion | None:
    """Return the shipped or cached reference region of ``scenario``, or None; never builds.

    The parameters are those of :func:`reference_region` (same defaults, so
    ``load_cached(sc)`` finds what ``reference_region(sc)`` built or the package
    ships). None when neither holds such a region, or holds one that cannot be used
    (then with a :class:`~qpcom.region.cache.CacheWarning`).
    """
    problem, _, settings, key, name, path = _prepare(
        scenario, resolution, samples, seed, check_goals, cache_dir
    )
    return _load(problem, settings, key, name, path)
