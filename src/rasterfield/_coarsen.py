"""The coarsening walk of Sec. 2.1 (numba): imported by :func:`rasterfield.geometry.coarsen_line`
only, so that numba loads where meshing needs it."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def coarsen_kernel(xy, gamma, starts):
    """Sec. 2.1 of the paper: walking along each piece, drop a point closer than gamma (at that
    point) to the last point kept; the ends of a piece stay, and the last point kept before the
    end goes if it is closer than gamma to the end."""
    keep = np.zeros(len(xy), np.bool_)
    for k in range(len(starts) - 1):
        a = starts[k]
        b = starts[k + 1] - 1
        keep[a] = True
        keep[b] = True
        last = a
        for i in range(a + 1, b):
            dx = xy[i, 0] - xy[last, 0]
            dy = xy[i, 1] - xy[last, 1]
            if dx * dx + dy * dy >= gamma[i] * gamma[i]:
                keep[i] = True
                last = i
        if last > a:
            dx = xy[b, 0] - xy[last, 0]
            dy = xy[b, 1] - xy[last, 1]
            if dx * dx + dy * dy < gamma[last] * gamma[last]:
                keep[last] = False
    return keep
