"""Marching squares, written once: closed curves of grid sets and sampled fields."""

from __future__ import annotations

import numpy as np

from qpcom.region.contours import boundary_curves, level_curves


def _grid(n: int, px: float):
    x0 = y0 = -0.5 * n * px
    c = x0 + (np.arange(n) + 0.5) * px
    X, Y = np.meshgrid(c, c)
    return X, Y, x0, y0


def test_level_curve_of_a_cone_is_the_circle():
    px = 0.05
    X, Y, x0, y0 = _grid(60, px)
    (curve,) = level_curves(np.hypot(X, Y), 1.0, x0, y0, px)
    np.testing.assert_array_equal(curve[0], curve[-1])  # closed, start repeated
    r = np.hypot(curve[:, 0], curve[:, 1])
    # linear interpolation of r along a cell edge errs by at most px² / (8 r)
    assert np.abs(r - 1.0).max() <= px**2 / 8 / 0.9
    ang = np.unwrap(np.arctan2(curve[:, 1], curve[:, 0]))
    assert abs(abs(ang[-1] - ang[0]) - 2 * np.pi) < 1e-9  # once around


def test_a_ring_has_two_curves_and_a_saddle_joins_inside_corners():
    px = 0.1
    X, Y, x0, y0 = _grid(40, px)
    R = np.hypot(X, Y)
    curves = level_curves(np.abs(R - 1.0), 0.3, x0, y0, px)
    radii = sorted(float(np.hypot(*c.T).mean()) for c in curves)
    assert len(curves) == 2 and abs(radii[0] - 0.7) < 0.02 and abs(radii[1] - 1.3) < 0.02
    # two diagonal inside nodes (a saddle cell) make one closed curve around both
    inside = np.zeros((4, 4), bool)
    inside[1, 1] = inside[2, 2] = True
    (curve,) = boundary_curves(inside, lambda a, b: 0.5 * (np.array(a) + np.array(b)))
    assert len(curve) == 9 and np.array_equal(curve[0], curve[-1])


def test_crossings_are_the_callers():
    inside = np.zeros((5, 6), bool)
    inside[1:4, 1:5] = True
    seen = []

    def crossing(a, b):
        assert a < b and inside[a] != inside[b]
        seen.append((a, b))
        return np.array([a[1] + b[1], a[0] + b[0]]) / 2.0

    (curve,) = boundary_curves(inside, crossing)
    assert len(set(seen)) == 2 * (3 + 4) == len(seen) - 1  # every mixed edge, start repeated
    xs, ys = curve[:, 0], curve[:, 1]
    assert xs.min() == 0.5 and xs.max() == 4.5 and ys.min() == 0.5 and ys.max() == 3.5
