"""The writers' numba kernels: the .pos quadtree's block errors
(:func:`rasterfield.io.pos._block_errors`) and the GeoTIFF minimum overviews
(:func:`rasterfield.io.geotiff._halve`), each one pass over its cells without temporaries.

In the quadtree, each block's nodes are walked in place with the same float64 expressions as a vectorised
gather would use, so the errors and the quadrangles are the same; but a block stops at the
first row past the tolerance (its exact error is not needed once it is split), and nothing of a
block's size is allocated. Imported on first use: ``import rasterfield`` loads no numba.
"""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(nogil=True, cache=True)
def block_errors(nodes, x, y, r0, r1, c0, c1, tolerance, err):
    """``err[k]``: the largest ``|bilinear - value| / value`` over the nodes of block ``k``
    (node rows ``r0[k]..r1[k]``, columns ``c0[k]..c1[k]``, ends included), or a value above
    ``tolerance`` (the largest of the rows seen) once a row exceeds it. NaN counts as inf."""
    for k in range(r0.size):
        rn, rs, cw, ce = r0[k], r1[k], c0[k], c1[k]
        nw, ne, sw, se = nodes[rn, cw], nodes[rn, ce], nodes[rs, cw], nodes[rs, ce]
        e = 0.0
        for i in range(rn, rs + 1):
            ty = (y[i] - y[rn]) / (y[rs] - y[rn])
            for j in range(cw, ce + 1):
                tx = (x[j] - x[cw]) / (x[ce] - x[cw])
                # a + (b - a) t is exact where a == b, so constant blocks merge at tolerance 0
                north = nw + (ne - nw) * tx
                south = sw + (se - sw) * tx
                exact = nodes[i, j]
                rel = abs(north + (south - north) * ty - exact) / exact
                if not rel <= e:
                    e = rel if rel == rel else np.inf
            if e > tolerance:
                break
        err[k] = e


@nb.njit(nogil=True, cache=True)
def halve(values, land, has_land, low, all_land):
    """``low``: the minimum of each 2 x 2 block of ``values`` over its sea cells (``land``
    False), or over all its cells where they are all land (``all_land`` True); cells beyond an
    odd edge count as land. Without ``has_land`` every cell is sea (``land`` is not read)."""
    ny, nx = values.shape
    for i in range(low.shape[0]):
        for j in range(low.shape[1]):
            every = np.inf
            sea = np.inf
            any_sea = False
            for a in range(2 * i, min(2 * i + 2, ny)):
                for b in range(2 * j, min(2 * j + 2, nx)):
                    v = values[a, b]
                    # as np.minimum: NaN wins
                    if v < every or v != v:
                        every = v if every == every else every
                    if not has_land or not land[a, b]:
                        any_sea = True
                        if v < sea or v != v:
                            sea = v if sea == sea else sea
            low[i, j] = sea if any_sea else every
            all_land[i, j] = not any_sea
