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
from qpcom.region.reference import INSIDE_TOL, RegionProblem, _reopen_holes


def test_a_reachable_hole_is_reopened():
    sc = qpcom.scenario("arm20-fixed-end")
    problem = RegionProblem(sc.model, sc.tasks)
    pixel = 2e-3
    ny = nx = 9
    c0 = sc.model.com(sc.q0)
    lo = c0 - pixel * (np.array([nx, ny]) / 2)
    xs = lo[0] + (np.arange(nx) + 0.5) * pixel
    ys = lo[1] + (np.arange(ny) + 0.5) * pixel

    def centre_of(iy, ix):
        return np.column_stack((xs[ix], ys[iy]))

    iy, ix = np.nonzero(np.ones((ny, nx), dtype=bool))
    Q, res = problem.gauss_newton(np.tile(sc.q0, (iy.size, 1)), centre_of(iy, ix), iters=60)
    assert np.all(res <= INSIDE_TOL * problem.scale)  # the whole patch is in the region
    state = np.ones((ny, nx), dtype=np.int8)
    inside_q = {(int(y), int(x)): q for y, x, q in zip(iy, ix, Q)}
    hole = [(y, x) for y in range(3, 6) for x in range(3, 6)]
    dist = np.zeros((ny, nx))
    near = np.full((ny, nx, 2), np.nan)
    bq = {}
    for k in hole:  # what a failed polish leaves: outside, a positive d*, no posture
        state[k] = -1
        dist[k] = pixel
        del inside_q[k]
        bq[k] = sc.q0
    reached, tried, left = _reopen_holes(
        problem, state, dist, near, inside_q, bq, centre_of, np.random.default_rng(0)
    )
    assert reached == len(hole)
    assert tried >= len(hole)
    assert left.shape == (0, problem.n)
    for y, x in hole:
        assert state[y, x] == 1 and dist[y, x] == 0.0 and (y, x) not in bq
        q = inside_q[(y, x)]
        x_, _, h, _ = problem.evaluate(q[None], jac=False)
        assert np.all(q >= problem.lower) and np.all(q <= problem.upper)
        assert np.linalg.norm(h[0]) <= INSIDE_TOL * problem.scale
        assert np.linalg.norm(x_[0] - centre_of(np.array([y]), np.array([x]))[0]) <= (
            INSIDE_TOL * problem.scale
        )
