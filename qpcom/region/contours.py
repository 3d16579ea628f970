"""Marching squares: the closed boundary curves of a set of grid nodes.

Nodes are the pixel centres of a raster; a cell is four neighbouring nodes, and each cell
with inside and outside corners contributes one or two segments joining the midpoints of
its mixed edges (a saddle cell joins its inside corners). The segments are chained into
polylines; where the crossing lies on an edge is the caller's choice
(:func:`level_curves` interpolates a sampled field linearly; the reference's outline
puts it on the tangent line at the exact nearest point).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

__all__ = ["Node", "boundary_curves", "level_curves"]

Node = tuple[int, int]
"""Grid node ``(iy, ix)``."""

_Edge = tuple[Node, Node]

# cell case (bit 0: node (iy, ix), 1: (iy, ix+1), 2: (iy+1, ix+1), 3: (iy+1, ix)) ->
# segments between its edges: b(ottom), r(ight), t(op), l(eft)
_CASES: dict[int, tuple[tuple[str, str], ...]] = {
    1: (("l", "b"),),
    2: (("b", "r"),),
    3: (("l", "r"),),
    4: (("r", "t"),),
    5: (("l", "t"), ("b", "r")),  # saddle: inside corners joined
    6: (("b", "t"),),
    7: (("l", "t"),),
    8: (("t", "l"),),
    9: (("t", "b"),),
    10: (("t", "r"), ("l", "b")),  # saddle: inside corners joined
    11: (("t", "r"),),
    12: (("r", "l"),),
    13: (("r", "b"),),
    14: (("b", "l"),),
}


def boundary_curves(
    inside: np.ndarray, crossing: Callable[[Node, Node], np.ndarray]
) -> list[np.ndarray]:
    """Chain the boundary of the inside nodes of a grid into polylines.

    Parameters
    ----------
    inside : (ny, nx) bool
        The set; nodes on the grid's border should be outside for every curve to close.
    crossing : callable
        ``crossing(a, b)`` -> (2,) point where the curve crosses the edge between nodes
        ``a`` and ``b`` (``a < b`` in ``(iy, ix)`` order; one is inside, one outside).

    Returns
    -------
    list of (m, 2) arrays in discovery order (cells in row-major order); a closed curve
    repeats its first point at the end.
    """
    R = np.asarray(inside, dtype=bool)
    ny, nx = R.shape
    case = (
        R[:-1, :-1].astype(np.int8)
        | (R[:-1, 1:].astype(np.int8) << 1)
        | (R[1:, 1:].astype(np.int8) << 2)
        | (R[1:, :-1].astype(np.int8) << 3)
    )
    links: dict[_Edge, list[_Edge]] = {}
    for iy, ix in zip(*np.nonzero((case != 0) & (case != 15))):
        iy, ix = int(iy), int(ix)
        n00, n01, n11, n10 = (iy, ix), (iy, ix + 1), (iy + 1, ix + 1), (iy + 1, ix)
        edges = {"b": (n00, n01), "r": (n01, n11), "t": (n10, n11), "l": (n00, n10)}
        for e1, e2 in _CASES[int(case[iy, ix])]:
            k1, k2 = edges[e1], edges[e2]
            links.setdefault(k1, []).append(k2)
            links.setdefault(k2, []).append(k1)
    curves = []
    seen: set[_Edge] = set()
    for start in list(links):
        if start in seen:
            continue
        path = [start]
        seen.add(start)
        prev: _Edge | None = None
        cur = start
        while True:
            nxt = [k for k in links[cur] if k != prev and k not in seen]
            if not nxt:
                if prev is not None and start in links[cur]:  # closed
                    path.append(start)
                break
            prev, cur = cur, nxt[0]
            seen.add(cur)
            path.append(cur)
        curves.append(np.array([crossing(a, b) for a, b in path]))
    return curves


def level_curves(
    field: np.ndarray, level: float, x0: float, y0: float, pixel: float
) -> list[np.ndarray]:
    """Curves ``field == level`` of a field sampled at pixel centres.

    Parameters
    ----------
    field : (ny, nx) values at the centres ``(x0 + (ix + ½) pixel, y0 + (iy + ½) pixel)``.
    level : the level; the nodes with ``field < level`` are inside.
    x0, y0, pixel : lower-left corner of the grid and pixel size [length].

    Returns
    -------
    list of (m, 2) polylines (see :func:`boundary_curves`), crossings interpolated
    linearly along the edges.
    """
    F = np.asarray(field, dtype=float)

    def crossing(a: Node, b: Node) -> np.ndarray:
        (ay, ax), (by, bx) = a, b
        fa, fb = F[ay, ax], F[by, bx]
        t = (level - fa) / (fb - fa) if fb != fa else 0.5
        return np.array(
            [x0 + (ax + 0.5 + t * (bx - ax)) * pixel, y0 + (ay + 0.5 + t * (by - ay)) * pixel]
        )

    return boundary_curves(F < level, crossing)
