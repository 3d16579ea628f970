"""The reference re-opens enclosed outside pixels (holes) that are in fact reachable.

On arm20-fixed-end at resolution 200 the nearest-point polish left a 22-pixel slit inside
the region marked outside (d* up to 1.1e-3) although every one of its centres is reached
with the tip held to 1e-16. Here a hole is made by hand in the middle of the region around
the start CoM, and the re-opening step must show every one of its pixels inside, with a
posture that holds the constraint and puts the CoM on the pixel centre.
"""

from __future__ import annotations

import numpy as np

import qpcom
from qpcom.region.build import Grid, reopen_holes
from qpcom.region.problem import INSIDE_TOL, RegionProblem


def test_a_reachable_hole_is_reopened():
    sc = qpcom.scenario("arm20-fixed-end")
    problem = RegionProblem(sc.model, sc.tasks)
    pixel = 2e-3
    ny = nx = 9
    c0 = sc.model.com(sc.q0)
    lo = c0 - pixel * (np.array([nx, ny]) / 2)
    grid = Grid(lo, pixel, nx, ny)
    centre_of = grid.centre_of

    iy, ix = np.nonzero(np.ones((ny, nx), dtype=bool))
    Q, res = problem.gauss_newton(np.tile(sc.q0, (iy.size, 1)), centre_of(iy, ix), iters=60)
    assert np.all(res <= INSIDE_TOL * problem.scale)  # the whole patch is in the region
    for y, x, q in zip(iy, ix, Q):
        grid.set_inside((int(y), int(x)), q)
    hole = [(y, x) for y in range(3, 6) for x in range(3, 6)]
    for k in hole:  # what a failed polish leaves: outside, a positive d*, no posture
        del grid.inside_q[k]
        grid.set_outside(k, pixel, np.full(2, np.nan), sc.q0)
    assert (grid.state == -1).sum() == len(hole) and (grid.state == 1).sum() == nx * ny - len(hole)
    reached, tried, left = reopen_holes(problem, grid, np.random.default_rng(0))
    assert reached == len(hole)
    assert tried >= len(hole)
    assert left.shape == (0, problem.n)
    for y, x in hole:
        assert grid.state[y, x] == 1 and grid.dist[y, x] == 0.0 and (y, x) not in grid.bq
        q = grid.inside_q[(y, x)]
        x_, _, h, _ = problem.evaluate(q[None], jac=False)
        assert np.all(q >= problem.lower) and np.all(q <= problem.upper)
        assert np.linalg.norm(h[0]) <= INSIDE_TOL * problem.scale
        assert np.linalg.norm(x_[0] - centre_of(np.array([y]), np.array([x]))[0]) <= (
            INSIDE_TOL * problem.scale
        )
