"""The reference region as an object: its raster, exact boundary points and ``d*`` queries.

A :class:`ReferenceRegion` holds the raster of pixel centres proven inside, ``d*`` and
the exact nearest point of the outside centres next to the region, the exact boundary
points with their postures, and the starts of the nearest-point search. ``d*`` of any
goal is a multi-start polish (:func:`qpcom.region.problem.nearest_point`) from the
nearest of those points, memoised per goal; a far goal's through proxy goals on the way
to it (:data:`FAR`), where the polish is accurate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from qpcom.errors import InvalidInputError
from qpcom.region.contours import Node, boundary_curves
from qpcom.region.problem import RegionProblem, Starts, blas_single_thread, nearest_point

__all__ = ["FAR", "FAR_STEPS", "FAR_TOL", "Query", "ReferenceRegion", "check_points"]

FAR = 16.0
"""A goal farther than ``FAR × L`` (max norm) from the region's centroid is far [-]:
:meth:`ReferenceRegion.query` searches it through proxy goals ``FAR × L`` from the region
(``L``: the larger of the figure's reach and the raster's diagonal)."""
FAR_STEPS = 8
"""Most proxy goals tried for one far goal."""
FAR_TOL = 1e-9
"""The proxy iteration of a far goal stops when its nearest point moves less than
``FAR_TOL × L``."""


def _unit(w: np.ndarray) -> np.ndarray:
    """``w / |w|`` for a nonzero (2,) vector of any finite size (scaled first: no overflow)."""
    m = float(np.max(np.abs(w)))
    w = w / m
    return w / math.hypot(float(w[0]), float(w[1]))


def _norm(w: np.ndarray) -> float:
    """``|w|`` of a finite (2,) vector; ``inf`` only when it exceeds the largest float."""
    return math.hypot(float(w[0]), float(w[1]))


def check_points(name: str, value) -> np.ndarray:
    """Return ``value`` as finite (k, 2) points (a single (2,) point is one row).

    Raises
    ------
    InvalidInputError
        Not numeric, not of shape (k, 2), or not finite; the message names ``name``.
    """
    try:
        P = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise InvalidInputError(f"{name}: expected an array of (x, y) points, got {value!r}") from e
    if P.ndim == 1 and P.shape == (2,):
        P = P[None]
    if P.ndim != 2 or P.shape[1] != 2:
        raise InvalidInputError(f"{name}: expected shape (k, 2), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise InvalidInputError(f"{name}: expected finite coordinates, got NaN or inf")
    return P


@dataclass
class Query:
    """The reference answer for some goals.

    Attributes
    ----------
    distance : (k,) ``d*(g)`` [length], 0 inside.
    nearest : (k, 2) nearest reachable point (the goal itself inside).
    posture : (k, n) a feasible posture reaching ``nearest``.
    ambiguous : (k,) bool, two distinct nearest points within ``1e-6 × scale`` of the
        same distance (e.g. a goal on a symmetry axis): keep out of accuracy tables.
    second : (k,) distance of the best distinct second local optimum found (inf: none).
    """

    distance: np.ndarray
    nearest: np.ndarray
    posture: np.ndarray
    ambiguous: np.ndarray
    second: np.ndarray


@dataclass
class ReferenceRegion:
    """The reachable region of a scenario and the distance to it.

    Attributes
    ----------
    name : the scenario's name.
    key : the cache key (hash of the model, the tasks, the start posture, the settings).
    raster : (ny, nx) bool, pixel centre inside the region.
    extent : (xmin, xmax, ymin, ymax) of the raster [length] (as for ``imshow``).
    pixel : pixel size [length].
    dist : (ny, nx) ``d*`` of each centre where computed (0 inside), NaN elsewhere.
    near : (ny, nx, 2) nearest region point of the outside centres next to the region.
    boundary : (N, 2) exact boundary points; boundary_q : (N, n) their postures.
    cloud_x, cloud_q : points and postures of the candidate starts.
    method : text saying how the region was computed.
    accuracy : its own measured accuracy (see ``docs/region.md``).
    settings : the build settings; seconds : build time [s].
    problem : the :class:`~qpcom.region.problem.RegionProblem` (needed by :meth:`query`).
    """

    name: str
    key: str
    raster: np.ndarray
    extent: tuple
    pixel: float
    dist: np.ndarray
    near: np.ndarray
    boundary: np.ndarray
    boundary_q: np.ndarray
    cloud_x: np.ndarray
    cloud_q: np.ndarray
    method: str
    accuracy: dict
    settings: dict
    seconds: float
    problem: RegionProblem = field(repr=False)
    _starts: Starts | None = field(default=None, repr=False)
    _memo: dict = field(default_factory=dict, repr=False)

    # -- geometry ----------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)`` of the raster."""
        ny, nx = self.raster.shape
        return ny, nx

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel-centre coordinates: ``xs`` (nx,), ``ys`` (ny,) [length]."""
        ny, nx = self.raster.shape
        x0, _, y0, _ = self.extent
        return x0 + (np.arange(nx) + 0.5) * self.pixel, y0 + (np.arange(ny) + 0.5) * self.pixel

    def pixel_of(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel indices ``(iy, ix)`` of points (k, 2) (clipped) and whether they are in the raster.

        The indices are clipped as floats before they become integers, so a point of any
        size (``1e300``) gives a clipped index, not an overflowing cast.
        """
        P = np.atleast_2d(np.asarray(points, float))
        x0, _, y0, _ = self.extent
        with np.errstate(over="ignore", invalid="ignore"):  # beyond the float range: ±inf
            fx = np.floor((P[:, 0] - x0) / self.pixel)
            fy = np.floor((P[:, 1] - y0) / self.pixel)
        ny, nx = self.raster.shape
        ok = (fx >= 0) & (fx < nx) & (fy >= 0) & (fy < ny)
        iy = np.clip(np.nan_to_num(fy), 0, ny - 1).astype(int)
        ix = np.clip(np.nan_to_num(fx), 0, nx - 1).astype(int)
        return iy, ix, ok

    def contains(self, points, exact: bool = False) -> np.ndarray:
        """Whether points (k, 2) are in the region, (k,) bool.

        Default: the raster's answer for the pixel holding each point (resolution
        :attr:`pixel`). ``exact=True``: ``d*(p) == 0`` from :meth:`distance`.
        """
        P = check_points("points", points)
        if exact:
            return self.distance(P) == 0.0
        iy, ix, ok = self.pixel_of(P)
        return ok & self.raster[iy, ix]

    @property
    def area(self) -> float:
        """Area of the inside pixels [length²]."""
        return float(self.raster.sum()) * self.pixel**2

    @property
    def centroid(self) -> np.ndarray:
        """Mean (2,) of the inside pixel centres [length]."""
        xs, ys = self.centres()
        iy, ix = np.nonzero(self.raster)
        return np.array([xs[ix].mean(), ys[iy].mean()])

    # -- distance ----------------------------------------------------------------------
    def starts(self) -> Starts:
        """Return the starts of the nearest-point search: boundary points, then the cloud."""
        if self._starts is None:
            self._starts = Starts(
                np.concatenate((self.boundary, self.cloud_x)),
                np.concatenate((self.boundary_q, self.cloud_q)),
            )
        return self._starts

    def query(self, goals) -> Query:
        """``d*``, nearest point, posture and ambiguity for goals (k, 2), any finite goals.

        A goal farther than ``FAR × L`` from the region's centroid (:data:`FAR`) is
        searched through proxy goals near the region (:meth:`_query_far`), so a goal at
        ``1e300`` gets the right nearest point; its ``distance`` is ``|g − nearest|``
        (``inf`` only when that exceeds the largest float).

        Raises
        ------
        InvalidInputError
            ``goals`` not numeric, not of shape (k, 2), or not finite.
        SolverError
            No polished start satisfied the constraints for some goal.
        """
        G = check_points("goals", goals)
        with blas_single_thread():
            out = [self._query_one(g) for g in G]
        return Query(
            distance=np.array([o[0] for o in out]),
            nearest=np.array([o[1] for o in out]).reshape(-1, 2),
            posture=np.array([o[2] for o in out]).reshape(-1, self.problem.n),
            ambiguous=np.array([o[3] for o in out], dtype=bool),
            second=np.array([o[4] for o in out]),
        )

    def distance(self, goals) -> np.ndarray:
        """``d*(g)`` (k,) [length]: distance from each goal to the region, 0 inside."""
        return self.query(goals).distance

    def nearest(self, goals) -> np.ndarray:
        """(k, 2) nearest reachable point of each goal (the goal itself inside)."""
        return self.query(goals).nearest

    def _query_one(self, g: np.ndarray) -> tuple:
        key = (float(g[0]), float(g[1]))
        hit = self._memo.get(key)
        if hit is None:
            size, centre = self._size()
            if float(np.max(np.abs(g - centre))) > FAR * size:
                hit = self._query_far(g, size, centre)
            else:
                hit = nearest_point(self.problem, self.starts(), g, self.pixel)
            self._memo[key] = hit
        return hit

    def _size(self) -> tuple[float, np.ndarray]:
        """``L = max(scale, diagonal of the extent)`` [length] and the centroid (2,)."""
        x0, x1, y0, y1 = self.extent
        size = max(float(self.problem.scale), math.hypot(x1 - x0, y1 - y0))
        return size, self.centroid

    def _query_far(self, g: np.ndarray, size: float, centre: np.ndarray) -> tuple:
        """:func:`~qpcom.region.problem.nearest_point` of a far goal ``g`` through proxy goals.

        The nearest point ``p*`` of ``g`` is also the nearest point of every goal on the
        segment from ``p*`` to ``g``. So, with ``s = FAR × L`` (:meth:`_size`) and
        ``v(p) = (g − p) / |g − p|``: ``p_0`` is the start point nearest ``g``, ``p_{k+1}``
        the nearest point of the proxy ``p_k + s v(p_k)``, whose fixed point is ``p*``; the
        steps shrink by about ``ρ / (ρ + s)`` each (``ρ`` the border's radius of curvature
        at ``p*``), stopped below ``FAR_TOL × L`` or after ``FAR_STEPS``. The polish then
        works at distance ``s``, where it is accurate, instead of at ``|g|`` (where
        ``|x − g|²`` loses ``x`` to rounding, or overflows).

        The start nearest ``g`` maximises ``(x − c)·u − |x − c|² / (2D)`` with
        ``g − c = D u`` (``|x − g|² = D² − 2D`` times that, exactly): no ``D²`` is formed.

        Returns
        -------
        As :func:`~qpcom.region.problem.nearest_point`: ``d* = |g − p*|`` (computed without
        overflow), ``p*``, its posture, and the ambiguity and second optimum judged at the
        last proxy: ``second = d* + (second' − d')``, an upper bound on the second optimum's
        distance to ``g`` (a gap at the proxy is at least the gap at ``g``).
        """
        s = FAR * size
        u, D = _unit(g - centre), _norm(g - centre)
        X = self.starts().points - centre
        p = self.starts().points[int(np.argmax(X @ u - np.einsum("ij,ij->i", X, X) / (2 * D)))]
        for _ in range(FAR_STEPS):
            proxy = p + s * _unit(g - p)
            d, p_new, q, ambiguous, second = nearest_point(
                self.problem, self.starts(), proxy, self.pixel
            )
            step = float(np.max(np.abs(p_new - p)))
            p = p_new
            if step <= FAR_TOL * size:
                break
        dist = _norm(g - p)
        return dist, p, q, ambiguous, dist + (second - d)

    # -- outline -----------------------------------------------------------------------
    def outline_points(self) -> np.ndarray:
        """(N, 2) exact points of the region's boundary (outer and inner borders)."""
        return self.boundary.copy()

    def outline(self) -> list[np.ndarray]:
        """Boundary polylines of the raster, each (m, 2), longest first; closed ones repeat their start.

        Marching squares (:func:`qpcom.region.contours.boundary_curves`) over the pixel
        centres; a crossing between an inside centre ``a`` and an outside centre ``b`` is
        put where the edge meets the tangent line of the region at the exact nearest
        point of ``b`` (sub-pixel), at the edge's midpoint when ``b`` has none.
        """
        R = np.pad(self.raster, 1, constant_values=False)
        D = np.pad(self.dist, 1, constant_values=np.nan)
        N = np.pad(self.near, ((1, 1), (1, 1), (0, 0)), constant_values=np.nan)
        x0, _, y0, _ = self.extent
        px = self.pixel

        def centre(node: Node) -> np.ndarray:
            iy, ix = node
            return np.array([x0 + (ix - 1 + 0.5) * px, y0 + (iy - 1 + 0.5) * px])

        def tangent_crossing(a: Node, b: Node) -> np.ndarray:
            if not R[a]:
                a, b = b, a
            ca, cb = centre(a), centre(b)
            e = (ca - cb) / px
            d = D[b]
            p = N[b]
            t = 0.5
            if np.isfinite(d) and np.all(np.isfinite(p)) and d > 0:
                nrm = (cb - p) / d
                den = -float(e @ nrm)
                t = d / px / den if den > 1e-12 else 0.5
                t = min(max(t, 0.0), 1.0)
            return cb + t * px * e

        lines = boundary_curves(R, tangent_crossing)
        lines.sort(key=len, reverse=True)
        return lines
