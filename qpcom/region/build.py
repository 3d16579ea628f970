"""The builder of the reference region: raster proven pixel by pixel, exact ``d*`` on its rim.

1. **Cloud** (:func:`qpcom.region.sampling.posture_cloud`), projected on the constraint
   manifold by Gauss-Newton when there are constraints (kept where the residual is below
   :data:`~qpcom.region.problem.CONSTRAINT_TOL` × scale).
2. **Extent**: the cloud's images and 32 support points (polished towards far goals),
   ``resolution`` pixels along the longer side, four pixels of margin.
3. **Raster**: a pixel is inside when Gauss-Newton on ``[h - h*; x - centre] = 0`` reaches
   :data:`~qpcom.region.problem.INSIDE_TOL` × scale. Starting from the pixels the cloud
   hits, every untested pixel next to an inside one is tested (flood fill); one not
   proven inside gets its exact ``d*`` and nearest point by a multi-start polish, and a
   nearest point in an untested pixel away from the region opens the fill there.
4. **Holes**: enclosed outside pixels are re-tried by Gauss-Newton from many perturbed
   inside postures around them, with continuation from the rim (:func:`reopen_holes`),
   then by the full multi-start polish; since ``d*`` is 1-Lipschitz, an outside centre
   whose ``d*`` exceeds a neighbour's plus their spacing is re-polished from the
   neighbour's nearest posture.
5. **Own accuracy**: a second, independent estimate of ``d*`` on test goals (another
   seed's cloud, no growth, SLSQP) and the largest disagreement, the stationarity of the
   boundary postures, the distance of the hit pixels.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from qpcom.errors import InvalidInputError, SolverError
from qpcom.region.problem import (
    CONSTRAINT_TOL,
    INSIDE_TOL,
    RegionProblem,
    Starts,
    nearest_point,
)
from qpcom.region.raster import ReferenceRegion
from qpcom.region.sampling import posture_cloud

__all__ = ["Grid", "build_region", "reopen_holes"]

Progress = Callable[[str, int, int], None]
"""``progress(stage, done, total)``, stages ``"cloud"``, ``"raster"``, ``"accuracy"``."""

_KERNEL = np.ones((3, 3), dtype=bool)  # 8-neighbourhood
_GN_CHUNK = 4000  # postures per batch Gauss-Newton call
_MAX_ROUNDS = 200  # flood-fill rounds

# Re-opening holes: starts per rim pixel (nearest inside postures), their perturbations
# (fractions of each joint's range; 0 = as they are), Gauss-Newton iterations, rounds.
_HOLE_STARTS = 128
_HOLE_PERTURB = (0.0, 0.04, 0.1)
_HOLE_ITERS = 60
_HOLE_ROUNDS = 12

Pixel = tuple[int, int]


def _pixels(iy: np.ndarray, ix: np.ndarray) -> list[Pixel]:
    """Return the pixels ``(iy[i], ix[i])`` as tuples of Python ints."""
    return list(zip(iy.tolist(), ix.tolist()))


@dataclass
class Grid:
    """The raster under construction.

    Attributes
    ----------
    lo : (2,) lower-left corner [length]; pixel : pixel size [length]; nx, ny : size.
    xs, ys : (nx,), (ny,) pixel-centre coordinates [length].
    state : (ny, nx) int8, 0 untested, 1 inside, -1 outside.
    dist : (ny, nx) ``d*`` of the tested centres (0 inside), NaN elsewhere [length].
    near : (ny, nx, 2) nearest region point of the outside centres, NaN elsewhere.
    inside_q : posture putting the task point on each inside centre.
    bq : posture of the nearest point of each outside centre.
    """

    lo: np.ndarray
    pixel: float
    nx: int
    ny: int
    xs: np.ndarray = field(init=False)
    ys: np.ndarray = field(init=False)
    state: np.ndarray = field(init=False)
    dist: np.ndarray = field(init=False)
    near: np.ndarray = field(init=False)
    inside_q: dict[Pixel, np.ndarray] = field(default_factory=dict)
    bq: dict[Pixel, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Lay the centres out, every pixel untested."""
        self.xs = self.lo[0] + (np.arange(self.nx) + 0.5) * self.pixel
        self.ys = self.lo[1] + (np.arange(self.ny) + 0.5) * self.pixel
        self.state = np.zeros((self.ny, self.nx), dtype=np.int8)
        self.dist = np.full((self.ny, self.nx), np.nan)
        self.near = np.full((self.ny, self.nx, 2), np.nan)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` [length]."""
        x0, y0 = float(self.lo[0]), float(self.lo[1])
        return (x0, float(x0 + self.nx * self.pixel), y0, float(y0 + self.ny * self.pixel))

    def centre_of(self, iy: np.ndarray, ix: np.ndarray) -> np.ndarray:
        """Centres (k, 2) of the pixels ``(iy[i], ix[i])``."""
        return np.column_stack((self.xs[ix], self.ys[iy]))

    def centres_of(self, keys: list[Pixel]) -> np.ndarray:
        """Centres (k, 2) of a list of pixels."""
        return self.centre_of(np.array([k[0] for k in keys]), np.array([k[1] for k in keys]))

    def pixel_of(self, p: np.ndarray) -> tuple[int, int, bool]:
        """Pixel ``(iy, ix)`` holding point ``p`` and whether it is in the raster."""
        ix = int(math.floor((p[0] - self.lo[0]) / self.pixel))
        iy = int(math.floor((p[1] - self.lo[1]) / self.pixel))
        return iy, ix, (0 <= ix < self.nx and 0 <= iy < self.ny)

    def set_inside(self, key: Pixel, q: np.ndarray) -> None:
        """Mark a pixel inside, reached by posture ``q``."""
        self.state[key] = 1
        self.dist[key] = 0.0
        self.near[key] = np.nan
        self.inside_q[key] = q
        self.bq.pop(key, None)

    def set_outside(self, key: Pixel, d: float, p: np.ndarray, q: np.ndarray) -> None:
        """Record that a pixel is outside, at distance ``d``, nearest point ``p`` by ``q``."""
        self.state[key] = -1
        self.dist[key] = d
        self.near[key] = p
        self.bq[key] = q

    def inside_starts(self) -> tuple[list[Pixel], np.ndarray]:
        """Return the inside pixels and their postures (k, n)."""
        keys = list(self.inside_q)
        return keys, np.array([self.inside_q[k] for k in keys])


# --------------------------------------------------------------------------- the build
def build_region(
    problem: RegionProblem,
    q0: np.ndarray,
    name: str,
    key: str,
    settings: dict,
    progress: Progress | None = None,
) -> ReferenceRegion:
    """Build the reference region of ``problem`` (steps 1-5 of the module docstring).

    Parameters
    ----------
    problem : RegionProblem
    q0 : (n,) the start posture (part of the cloud).
    name, key : the scenario's name and the cache key, stored in the region.
    settings : ``resolution``, ``samples``, ``seed``, ``check_goals`` (validated).
    progress : optional ``callback(stage, done, total)``.

    Raises
    ------
    InvalidInputError
        No sampled posture satisfies the constraint levels.
    SolverError
        No pixel centre could be shown inside.
    """
    t0 = time.perf_counter()
    report = progress or (lambda stage, done, total: None)
    rng = np.random.default_rng(settings["seed"])

    report("cloud", 0, 1)
    Q, X = _cloud(problem, q0, settings["samples"], rng)
    report("cloud", 1, 1)
    grid = _layout(problem, X, Q, settings["resolution"])

    report("raster", 0, 1)
    hy, hx, hit_idx = _hits(grid, X)
    conv, qq = _test_inside(problem, grid, hy, hx, Q[hit_idx])
    for y, x_, c, q in zip(hy.tolist(), hx.tolist(), conv, qq):
        if c:
            grid.set_inside((y, x_), q)
    extra_x, extra_q, rounds, polishes = _flood_fill(problem, grid, Starts(X, Q), report)
    report("raster", 1, 1)

    hole_reached, hole_tried, near_q = reopen_holes(problem, grid, rng)
    if len(near_q):  # the closest attempts start the multi-start polish of what is left
        extra_x.extend(problem.values(near_q))
        extra_q.extend(near_q)
    polishes += _polish_holes(problem, grid, extra_x, extra_q)
    polishes += _lipschitz_pass(problem, grid)

    raster = grid.state == 1
    if not raster.any():
        raise SolverError("reference: no pixel centre could be shown inside the region")
    boundary, boundary_q = _boundary(problem, grid, raster)
    # stored starts: one posture per inside pixel
    iy_in, ix_in = np.nonzero(raster)
    t_build = time.perf_counter() - t0
    region = ReferenceRegion(
        name=name,
        key=key,
        raster=raster,
        extent=grid.extent,
        pixel=float(grid.pixel),
        dist=grid.dist,
        near=grid.near,
        boundary=boundary,
        boundary_q=boundary_q,
        cloud_x=grid.centre_of(iy_in, ix_in),
        cloud_q=np.array([grid.inside_q[key] for key in _pixels(iy_in, ix_in)]),
        method="",
        accuracy={},
        settings=dict(settings),
        seconds=0.0,
        problem=problem,
    )
    report("accuracy", 0, 1)
    acc = _accuracy(region, problem, settings, rng, hit=(hy, hx))
    acc["polishes"] = polishes
    acc["hole_pixels_reopened"] = hole_reached
    acc["hole_pixels_tried"] = hole_tried
    acc["flood_rounds"] = rounds
    region.accuracy = acc
    region.seconds = time.perf_counter() - t0
    acc["build_seconds_without_check"] = t_build
    region.method = _method_text(problem, Q.shape[0], region)
    report("accuracy", 1, 1)
    return region


def _cloud(problem: RegionProblem, q0: np.ndarray, samples: int, rng: np.random.Generator):
    """Sample the start posture and the cloud on the constraint manifold: ``Q`` (N, n), ``X`` (N, 2)."""
    Q = np.concatenate((q0[None], posture_cloud(problem, samples, rng)))
    if problem.mc:
        Q, hres = problem.gauss_newton(Q, None, iters=60)
        Q = Q[hres <= CONSTRAINT_TOL * problem.scale]
        if Q.shape[0] == 0:
            raise InvalidInputError(
                "scenario.tasks: no sampled posture satisfies the levels above the CoM task "
                "(their targets look unreachable inside the joint limits)"
            )
    return Q, problem.values(Q)


def _layout(problem: RegionProblem, X: np.ndarray, Q: np.ndarray, resolution: int) -> Grid:
    """Lay the raster out around the cloud's images and 32 polished support points."""
    scale = problem.scale
    centre = X.mean(axis=0)
    sup_pts = []
    for a in np.linspace(0, 2 * np.pi, 32, endpoint=False):
        u = np.array([np.cos(a), np.sin(a)])
        i = int(np.argmax(X @ u))
        _, p, _, ok = problem.polish(Q[i], centre + 10.0 * scale * u)
        if ok:
            sup_pts.append(p)
    allp = np.concatenate((X, np.array(sup_pts).reshape(-1, 2)))
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    span = max(float((hi - lo).max()), 1e-6 * scale)
    pixel = span / (resolution - 8)
    lo = lo - 4 * pixel
    nx = int(math.ceil((hi[0] + 4 * pixel - lo[0]) / pixel))
    ny = int(math.ceil((hi[1] + 4 * pixel - lo[1]) / pixel))
    return Grid(lo, pixel, nx, ny)


def _hits(grid: Grid, X: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixels hit by the cloud ``(iy, ix)`` and, for each, the cloud point nearest its centre."""
    ix = np.floor((X[:, 0] - grid.lo[0]) / grid.pixel).astype(int)
    iy = np.floor((X[:, 1] - grid.lo[1]) / grid.pixel).astype(int)
    cx = grid.xs[ix] - X[:, 0]
    cy = grid.ys[iy] - X[:, 1]
    flat = iy * grid.nx + ix
    order = np.lexsort((cx**2 + cy**2, flat))
    flat = flat[order]
    idx = order[np.r_[True, flat[1:] != flat[:-1]]]
    return iy[idx], ix[idx], idx


def _test_inside(
    problem: RegionProblem, grid: Grid, py: np.ndarray, px: np.ndarray, starts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Newton from ``starts`` to the pixel centres: converged mask (k,), postures (k, n)."""
    C = grid.centre_of(py, px)
    out_q = np.empty((len(py), problem.n))
    conv = np.zeros(len(py), dtype=bool)
    for s in range(0, len(py), _GN_CHUNK):
        sl = slice(s, s + _GN_CHUNK)
        qq, rr = problem.gauss_newton(starts[sl], C[sl], iters=30)
        out_q[sl] = qq
        conv[sl] = rr <= INSIDE_TOL * problem.scale
    return conv, out_q


def _neighbour_start(grid: Grid, y: int, x_: int) -> np.ndarray | None:
    """Return the posture of the first inside 8-neighbour (row by row), if any."""
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            qn = grid.inside_q.get((y + dy, x_ + dx))
            if qn is not None:
                return qn
    return None


def _flood_fill(problem: RegionProblem, grid: Grid, cloud: Starts, report: Progress):
    """Grow the inside pixels by testing their untested neighbours, round after round.

    Returns the boundary points and postures found (lists), the rounds and the polishes.
    """
    tol_in = INSIDE_TOL * problem.scale
    extra_x: list[np.ndarray] = []
    extra_q: list[np.ndarray] = []
    rounds = polishes = 0
    while True:
        rounds += 1
        band = ndimage.binary_dilation(grid.state == 1, structure=_KERNEL) & (grid.state == 0)
        py, px = np.nonzero(band)
        if py.size == 0 or rounds > _MAX_ROUNDS:
            break
        C = grid.centre_of(py, px)
        if extra_x:  # candidate starts grow with the boundary postures found
            starts = Starts(
                np.concatenate((cloud.points, np.array(extra_x))),
                np.concatenate((cloud.postures, np.array(extra_q))),
            )
        else:
            starts = cloud
        # the nearest inside neighbour's posture is the best start; else the nearest cloud's
        S = np.empty((len(py), problem.n))
        keys = _pixels(py, px)
        for k, (y, x_) in enumerate(keys):
            best = _neighbour_start(grid, y, x_)
            S[k] = best if best is not None else starts.postures[int(starts.tree.query(C[k])[1])]
        conv, qq = _test_inside(problem, grid, py, px, S)
        for k, key in enumerate(keys):
            if conv[k]:
                grid.set_inside(key, qq[k])
                continue
            d, p, q, _, _ = nearest_point(problem, starts, C[k], grid.pixel, count=2, prune=2.0)
            polishes += 1
            if d <= tol_in:
                grid.set_inside(key, q)
                continue
            grid.set_outside(key, d, p, q)
            extra_x.append(p)
            extra_q.append(q)
            _open_at(problem, grid, p, q)
        done = int((grid.state != 0).sum())
        report("raster", done, done + int(band.sum()))
    return extra_x, extra_q, rounds, polishes


def _open_at(problem: RegionProblem, grid: Grid, p: np.ndarray, q: np.ndarray) -> None:
    """Test the pixel of a nearest point ``p`` if it is untested and away from the region."""
    iy, ix, ok = grid.pixel_of(p)
    if not ok or grid.state[iy, ix] != 0:
        return
    if (grid.state[max(iy - 1, 0) : iy + 2, max(ix - 1, 0) : ix + 2] == 1).any():
        return
    conv, q1 = _test_inside(problem, grid, np.array([iy]), np.array([ix]), q[None])
    if conv[0]:
        grid.set_inside((iy, ix), q1[0])


def reopen_holes(
    problem: RegionProblem, grid: Grid, rng: np.random.Generator
) -> tuple[int, int, np.ndarray]:
    """Try the enclosed outside pixels (holes) again by Gauss-Newton with continuation.

    A hole pixel next to the region is tested inside by Gauss-Newton from the
    ``_HOLE_STARTS`` nearest inside postures, as they are and perturbed by
    ``_HOLE_PERTURB`` of each joint's range; a pixel shown inside lends its posture to
    the next round (continuation), until a round shows nothing. This finds slivers of
    the region covered only by another branch of postures than the one of the inside
    pixels around them (``docs/region.md``).

    Returns
    -------
    the number of pixels shown inside, the number of attempts, and the closest attempt
    (k, n) at each pixel not reached (starts for the multi-start polish).
    """
    width = problem.shi - problem.slo
    reached = tried = 0
    closest: dict[Pixel, np.ndarray] = {}
    for _ in range(_HOLE_ROUNDS):
        inside = grid.state == 1
        holes = ndimage.binary_fill_holes(inside) & ~inside
        rim = holes & ndimage.binary_dilation(inside, structure=_KERNEL)
        if not rim.any() or not grid.inside_q:
            break
        keys, kq = grid.inside_starts()
        tree = Starts(grid.centres_of(keys), kq).tree
        kk = min(_HOLE_STARTS, len(keys))
        found = []
        for y, x_ in _pixels(*np.nonzero(rim)):
            if (y, x_) in grid.inside_q:
                continue
            c = grid.centre_of(np.array([y]), np.array([x_]))
            S0 = kq[np.atleast_1d(tree.query(c[0], k=kk)[1])]
            S = np.concatenate(
                [problem.clip(S0 + rng.normal(size=S0.shape) * f * width) for f in _HOLE_PERTURB]
            )
            Q, res = problem.gauss_newton(S, np.repeat(c, len(S), axis=0), iters=_HOLE_ITERS)
            tried += 1
            j = int(np.argmin(res))
            if res[j] <= INSIDE_TOL * problem.scale:
                found.append(((y, x_), Q[j]))
            else:
                closest[(y, x_)] = Q[j]
        if not found:
            break
        for key, q in found:
            grid.set_inside(key, q)
        reached += len(found)
    left = [q for key, q in closest.items() if grid.state[key] != 1]
    return reached, tried, np.array(left).reshape(-1, problem.n)


def _polish_holes(
    problem: RegionProblem, grid: Grid, extra_x: list[np.ndarray], extra_q: list[np.ndarray]
) -> int:
    """Multi-start polish of the enclosed pixels not proven inside; returns the polishes."""
    keys, kq = grid.inside_starts()
    starts = Starts(
        np.concatenate((grid.centres_of(keys), np.array(extra_x).reshape(-1, 2))),
        np.concatenate((kq, np.array(extra_q).reshape(-1, problem.n))),
    )
    holes = ndimage.binary_fill_holes(grid.state == 1) & (grid.state != 1)
    polishes = 0
    for y, x_ in _pixels(*np.nonzero(holes)):
        c = grid.centre_of(np.array([y]), np.array([x_]))[0]
        d, p, q, _, _ = nearest_point(problem, starts, c, grid.pixel)
        polishes += 1
        if d <= INSIDE_TOL * problem.scale:
            grid.set_inside((y, x_), q)
        elif d < grid.dist[y, x_]:
            grid.set_outside((y, x_), d, p, q)
    return polishes


def _lipschitz_pass(problem: RegionProblem, grid: Grid) -> int:
    """Re-polish outside centres whose ``d*`` exceeds a neighbour's plus their spacing.

    ``d*`` is 1-Lipschitz; up to three sweeps, each from the neighbour's nearest posture.
    Returns the polishes.
    """
    polishes = 0
    dist, bq = grid.dist, grid.bq
    for _ in range(3):
        changed = 0
        for y, x_ in list(bq):
            if grid.state[y, x_] != -1:
                continue
            c = grid.centre_of(np.array([y]), np.array([x_]))[0]
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    k2 = (y + dy, x_ + dx)
                    if (dy or dx) and k2 in bq and grid.state[k2] == -1:
                        lim = dist[k2] + grid.pixel * math.hypot(dy, dx)
                        if dist[y, x_] > lim + 1e-12 * problem.scale:
                            d, p, q, ok = problem.polish(bq[k2], c)
                            polishes += 1
                            if ok and d < dist[y, x_]:
                                grid.set_outside((y, x_), d, p, q)
                                changed += 1
        if not changed:
            break
    return polishes


def _boundary(problem: RegionProblem, grid: Grid, raster: np.ndarray):
    """Collect the exact boundary points (N, 2) and their postures (N, n).

    They are the nearest points of the outside pixels next to the region, without
    duplicates (to ``1e-9 × scale``).
    """
    edge = ~raster & ndimage.binary_dilation(raster, structure=_KERNEL)
    by, bx = np.nonzero(edge & np.isfinite(grid.dist))
    boundary = grid.near[by, bx]
    boundary_q = np.array([grid.bq[key] for key in _pixels(by, bx)]).reshape(-1, problem.n)
    if len(boundary):
        keyb = np.round(boundary / (1e-9 * problem.scale)).astype(np.int64)
        _, uniq = np.unique(keyb, axis=0, return_index=True)
        uniq.sort()
        boundary, boundary_q = boundary[uniq], boundary_q[uniq]
    return boundary, boundary_q


# --------------------------------------------------------------------------- accuracy
def _accuracy(
    region: ReferenceRegion, problem: RegionProblem, settings: dict, rng: np.random.Generator, hit
) -> dict:
    """Independent second estimate of ``d*`` on test goals, and self-consistency checks."""
    acc: dict = {"pixel": region.pixel}
    ys_, xs_ = np.nonzero(np.isfinite(region.dist) & ~region.raster)
    xsc, ysc = region.centres()
    # stationarity of the boundary postures against their centres
    stat = []
    for y, x_ in list(zip(ys_, xs_))[:: max(1, len(ys_) // 200)]:
        c = np.array([xsc[x_], ysc[y]])
        p = region.near[y, x_]
        j = np.flatnonzero(np.all(region.boundary == p, axis=1))
        if j.size:
            stat.append(problem.stationarity(region.boundary_q[j[0]], c))
    acc["boundary_stationarity_max"] = float(max(stat)) if stat else 0.0
    # hit pixels: a sample fell in the pixel, so d*(centre) <= pixel / sqrt(2)
    hy, hx = hit
    dd = region.dist[hy, hx]
    dd = dd[np.isfinite(dd)]
    acc["hit_pixel_max_distance_over_pixel"] = float(dd.max() / region.pixel) if dd.size else 0.0
    if settings["check_goals"] == 0:
        return acc
    k = settings["check_goals"]
    c0 = region.centroid
    ext = region.extent
    rad = 0.5 * math.hypot(ext[1] - ext[0], ext[3] - ext[2])
    ang = 2 * np.pi * (np.arange(k // 2) + 0.5 + 0.1234) / max(k // 2, 1)
    far = c0 + 1.2 * rad * np.column_stack((np.cos(ang), np.sin(ang)))
    near_out = np.column_stack((xsc[xs_], ysc[ys_]))
    pick = rng.choice(len(near_out), size=min(k - len(far), len(near_out)), replace=False)
    goals = np.concatenate((far, near_out[pick]))
    dA = region.query(goals).distance
    dB = _distance_b(problem, settings, goals)
    diff = dA - dB
    acc["check_goals"] = int(len(goals))
    acc["check_max_abs_difference"] = float(np.max(np.abs(diff)))
    acc["check_B_better_max"] = float(max(0.0, np.max(diff)))  # B found a closer point
    acc["check_far_goals"] = int(len(far))
    acc["check_method_B"] = (
        "independent cloud (seed + 7919, half size, no growth), SLSQP multi-start from 8 "
        "diverse nearest postures"
    )
    return acc


def _distance_b(problem: RegionProblem, settings: dict, goals: np.ndarray) -> np.ndarray:
    """Estimate ``d*`` by method B: another seed's cloud, no growth, SLSQP from 8 diverse starts."""
    rng = np.random.default_rng(settings["seed"] + 7919)
    QB = posture_cloud(problem, max(settings["samples"] // 2, 100), rng)
    if problem.mc:
        QB, hr = problem.gauss_newton(QB, None, iters=60)
        QB = QB[hr <= CONSTRAINT_TOL * problem.scale]
    tree = Starts(problem.values(QB), QB).tree
    dB = np.empty(len(goals))
    for i, g in enumerate(goals):
        _, idx = tree.query(g, k=min(64, len(QB)))
        best = math.inf
        used: list[int] = []
        for j in np.atleast_1d(idx):
            if any(np.abs(QB[j] - QB[u]).max() < 0.05 for u in used):
                continue
            used.append(int(j))
            d, _, _, ok = problem.polish(QB[j], g, method="slsqp")
            if ok:
                best = min(best, d)
            if len(used) >= 8:
                break
        dB[i] = best if best > INSIDE_TOL * problem.scale else 0.0
    return dB


def _method_text(problem: RegionProblem, ncloud: int, region: ReferenceRegion) -> str:
    """Say how the region was computed (stored as :attr:`ReferenceRegion.method`)."""
    acc = region.accuracy
    cons = (
        f"; constraints: {', '.join(c.kind for c in problem.constraints)} held at their "
        "targets (cloud projected on the manifold, SLSQP polish)"
        if problem.mc
        else ""
    )
    return (
        f"cloud of {ncloud} postures (n={problem.n}: "
        + ("full grid over the box" if problem.n <= 4 else "corners/structured runs/random")
        + f"){cons}; raster {region.raster.shape[1]}x{region.raster.shape[0]} of pixel "
        f"{region.pixel:.3g}, centres proven inside by Gauss-Newton to "
        f"{INSIDE_TOL:g}×scale, flood-filled; outside border centres polished "
        f"({'SLSQP' if problem.mc else 'L-BFGS-B'} + least_squares, multi-start); "
        f"independent check on {acc.get('check_goals', 0)} goals: max |d*_A - d*_B| = "
        f"{acc.get('check_max_abs_difference', float('nan')):.2e}; built in "
        f"{region.seconds:.1f} s"
    )
