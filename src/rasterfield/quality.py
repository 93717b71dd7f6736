"""Triangle quality from node coordinates alone (no gmsh): the gamma measure gmsh reports, the
angles, and the summary the mesh report carries.

gamma = 2 r / R, the inscribed over the circumscribed radius normalised to 1 for the equilateral
triangle and 0 for a degenerate one; in edge lengths a, b, c:
gamma = (b + c - a)(c + a - b)(a + b - c) / (a b c). A triangle of gamma 0.3 has its smallest
angle between about 10 degrees (a sliver with one short edge) and 17 degrees (a flat needle).
"""

from __future__ import annotations

import numpy as np

SLIVER_GAMMA = 0.3
"""Triangles below this gamma count as slivers in the report (issue 13's target)."""


def edge_keys(triangles) -> tuple[np.ndarray, int]:
    """Every triangle edge as one integer, ``smaller node * n + larger``, sorted (as the node
    pairs would be), and ``n``: deduplicated by hand from there, since np.unique on 10^5-10^6
    integers took 70x a sort (numpy 2.4), and with ``axis=0`` longer still."""
    t = np.asarray(triangles).astype(np.int64, copy=False)
    a = np.concatenate([t[:, 0], t[:, 1], t[:, 2]])
    b = np.concatenate([t[:, 1], t[:, 2], t[:, 0]])
    n = max(int(t.max(initial=0)) + 1, 1)
    return np.sort(np.minimum(a, b) * n + np.maximum(a, b)), n


def unique_edges(triangles) -> np.ndarray:
    """Unique edges (e, 2) of the triangles, as node index pairs (smaller first), sorted."""
    key, n = edge_keys(triangles)
    key = key[np.r_[True, key[1:] != key[:-1]]] if key.size else key
    return np.column_stack([key // n, key % n])


def _edge_lengths(xy: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Lengths (m, 3) of the edges opposite each triangle's three corners (CRS units)."""
    p = np.asarray(xy, np.float64)[np.asarray(triangles)]
    return np.stack([np.hypot(*(p[:, 2] - p[:, 1]).T), np.hypot(*(p[:, 0] - p[:, 2]).T),
                     np.hypot(*(p[:, 1] - p[:, 0]).T)], axis=1)


def triangle_gamma(xy: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """gamma = 2 r / R of every triangle.

    Parameters
    ----------
    xy : ndarray of float, shape (n, 2)
        Node coordinates (any length unit).
    triangles : ndarray of int, shape (m, 3)
        Node indices of each triangle.

    Returns
    -------
    ndarray of float64, shape (m,)
        In [0, 1]: 1 for equilateral, 0 for degenerate (three collinear or two equal nodes).

    Examples
    --------
    >>> triangle_gamma(np.array([[0, 0], [1, 0], [0.5, 3 ** 0.5 / 2]]), np.array([[0, 1, 2]]))
    array([1.])
    """
    a, b, c = _edge_lengths(xy, triangles).T
    product = a * b * c
    with np.errstate(invalid="ignore", divide="ignore"):
        gamma = (b + c - a) * (c + a - b) * (a + b - c) / product
    # rounding can push a degenerate triangle's factors a hair below zero
    return np.clip(np.where(product > 0, gamma, 0.0), 0.0, 1.0)


def triangle_angles(xy: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Interior angles (m, 3) of every triangle at its three corners, in degrees.

    From the edge vectors with ``arctan2(|cross|, dot)``, accurate for angles near 0 and 180
    where the law of cosines loses digits. A degenerate triangle gives 0 (or 180).
    """
    p = np.asarray(xy, np.float64)[np.asarray(triangles)]
    out = np.empty(p.shape[:2])
    for k in range(3):
        u = p[:, (k + 1) % 3] - p[:, k]
        v = p[:, (k + 2) % 3] - p[:, k]
        cross = np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        out[:, k] = np.degrees(np.arctan2(cross, (u * v).sum(axis=1)))
    return out


def quality_report(xy: np.ndarray, triangles: np.ndarray, threshold: float = SLIVER_GAMMA,
                   worst: int = 5) -> dict:
    """The mesh quality the report carries.

    Parameters
    ----------
    xy : ndarray of float, shape (n, 2)
        Node coordinates (CRS units).
    triangles : ndarray of int, shape (m, 3), m >= 1
    threshold : float
        gamma below which a triangle is counted as a sliver.
    worst : int
        How many of the worst triangles to locate.

    Returns
    -------
    dict
        ``triangles``; ``min_gamma``, ``mean_gamma``, ``p5_gamma``; ``below`` (the number of
        triangles with gamma < threshold) and ``threshold``; ``smallest_angle_deg``; ``worst``:
        up to ``worst`` triangles below the threshold, lowest gamma first, as ``x``, ``y`` (the
        centroid, CRS units), ``gamma`` and ``smallest_angle_deg``.
    """
    triangles = np.asarray(triangles)
    if not len(triangles):
        raise ValueError("quality_report needs at least one triangle, got none")
    gamma = triangle_gamma(xy, triangles)
    smallest = triangle_angles(xy, triangles).min(axis=1)
    order = np.argsort(gamma, kind="stable")[:worst]
    order = order[gamma[order] < threshold]
    centre = np.asarray(xy, np.float64)[triangles[order]].mean(axis=1)
    return {
        "triangles": len(triangles),
        "min_gamma": float(gamma.min()),
        "mean_gamma": float(gamma.mean()),
        "p5_gamma": float(np.percentile(gamma, 5)),
        "threshold": float(threshold),
        "below": int((gamma < threshold).sum()),
        "smallest_angle_deg": float(smallest.min()),
        "worst": [{"x": float(c[0]), "y": float(c[1]), "gamma": float(gamma[k]),
                   "smallest_angle_deg": float(smallest[k])} for c, k in zip(centre, order)],
    }
