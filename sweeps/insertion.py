"""Free spots for new particles: random sequential addition against the particles already there.

The exchanger inserts particles (the fill's top-up, the recycled stream, a pour) at random points of a slab,
lowest first so the holes of the surface fill before the layer above them. A point is taken when its centre
lies at least one diameter from every particle already in the slab and from every point taken before it, in
the order given: the classic random sequential addition, whose outcome depends on the order, so the order is
part of the contract.

Why k-d trees (:class:`scipy.spatial.cKDTree`): the test against the existing particles does not depend on
the order, so it runs for all points at once (the pairs within reach of a tree of the particles and one of the
points, as one array); only the points that pass it go through the sequential loop,
which tests each against the points taken before it in cells one diameter wide (never against the existing
particles, of which a full slab holds thousands). Distances are compared as ``dx² + dy² + dz² < d²`` in
float64, in that order, whichever way they are found.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

#: neighbour searches reach this much past the diameter; the exact test decides
_REACH = 1.0 + 1e-9


def _overlaps(p: np.ndarray, q: np.ndarray, d2: float) -> np.ndarray:
    """Whether each pair of rows of ``p`` and ``q`` lies closer than √d2 (the exact test, in this order)."""
    return (p[..., 0] - q[:, 0]) ** 2 + (p[..., 1] - q[:, 1]) ** 2 + (p[..., 2] - q[:, 2]) ** 2 < d2


def _clear_of(tree: cKDTree, points: np.ndarray, cand: np.ndarray, diameter: float) -> np.ndarray:
    """Whether each candidate keeps one diameter from all ``points`` (those in ``tree``).

    The pairs within reach come from a second tree, over the candidates, as one array: a top-up tries
    thousands of candidates, nearly all of them within reach of some particle, and a Python list of
    neighbours per candidate (``query_ball_point``) cost several times the test itself."""
    pairs = tree.sparse_distance_matrix(cKDTree(cand), diameter * _REACH, output_type="ndarray")
    if not len(pairs):
        return np.ones(len(cand), bool)
    pj, ci = pairs["i"], pairs["j"]
    hit = ci[_overlaps(cand[ci], points[pj], diameter * diameter)]
    return np.bincount(hit, minlength=len(cand)) == 0


def free_spots(existing: np.ndarray, candidates: np.ndarray, diameter: float, n: int) -> np.ndarray:
    """The first ``n`` candidates, in their order, that keep one ``diameter`` from the existing centres
    and from each other (random sequential addition).

    Parameters
    ----------
    existing : (m, 3) array
        Centres already there [m].
    candidates : (k, 3) array
        Points to try, in the order they are tried [m].
    diameter : float
        Least centre-to-centre distance [m].
    n : int
        At most this many are taken.

    Returns
    -------
    (j, 3) array
        The points taken, j <= n, in the order taken.
    """
    existing = np.asarray(existing, float).reshape(-1, 3)
    cand = np.asarray(candidates, float).reshape(-1, 3)
    if n <= 0 or not len(cand):
        return np.zeros((0, 3))
    if len(existing):
        cand = cand[_clear_of(cKDTree(existing), existing, cand, diameter)]
    if not len(cand):
        return np.zeros((0, 3))
    # the sequential part: each point against the points taken before it, in cells one diameter wide (a
    # point closer than a diameter lies in one of the 27 cells around), in plain floats as the exact test
    d2 = diameter * diameter
    cells = np.floor_divide(cand, diameter).astype(np.int64).tolist()
    taken: dict[tuple, list] = {}
    order: list[int] = []
    for i, (p, c) in enumerate(zip(cand.tolist(), cells, strict=True)):
        hit = False
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for q in taken.get((c[0] + dx, c[1] + dy, c[2] + dz), ()):
                        if (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2 < d2:
                            hit = True
                            break
                    if hit:
                        break
                if hit:
                    break
            if hit:
                break
        if hit:
            continue
        taken.setdefault(tuple(c), []).append(p)
        order.append(i)
        if len(order) >= n:
            break
    return cand[order]
