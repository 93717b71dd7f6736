"""Gradation limiter: h(x) <- min(h(x), min_y h(y) + rate |x - y|), by a two-pass chamfer scan.

The 5x5 chamfer mask steps in 16 directions with their exact Euclidean lengths (1, sqrt 2,
sqrt 5), so a path is never shorter than the straight line and at most 2.7% longer (the largest
angle between mask directions is 26.6 degrees: 1 / cos 13.3 deg). The limited field therefore
never grows faster than ``rate``, and is within 2.7% of the exact cone envelope's growth. Two
passes suffice on a rectangle: the straight chain of steps from y to x uses the two mask
directions that bracket it, and can be reordered into forward steps then backward steps that
stay inside the bounding box of x and y.

One small serial kernel: each cell reads cells the same pass has just written, so the scan cannot
be split into blocks for threads. It compiles only when a config asks for gradation
(:func:`rasterfield.sizefield.gradation` imports this module on first use). Its first call in a
process took 0.45 s with an empty ``NUMBA_CACHE_DIR`` (a fresh install) and 0.2 s with a warm
cache, numba setting itself up: 0.25 s of compiling, too little to be worth reshaping.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

_S2 = math.sqrt(2.0)
_S5 = math.sqrt(5.0)
# (drow, dcol, length) of the neighbours already visited in raster order
_FORWARD = np.array([(-1, -1, _S2), (-1, 0, 1.0), (-1, 1, _S2), (0, -1, 1.0),
                     (-1, -2, _S5), (-1, 2, _S5), (-2, -1, _S5), (-2, 1, _S5)])


@nb.njit(cache=True)
def _scan(h, step, mask):
    ny, nx = h.shape
    for i in range(ny):
        for j in range(nx):
            best = h[i, j]
            for m in range(mask.shape[0]):
                ii = i + int(mask[m, 0])
                jj = j + int(mask[m, 1])
                if 0 <= ii < ny and 0 <= jj < nx:
                    v = h[ii, jj] + step * mask[m, 2]
                    if v < best:
                        best = v
            h[i, j] = best
    for i in range(ny - 1, -1, -1):
        for j in range(nx - 1, -1, -1):
            best = h[i, j]
            for m in range(mask.shape[0]):
                ii = i - int(mask[m, 0])
                jj = j - int(mask[m, 1])
                if 0 <= ii < ny and 0 <= jj < nx:
                    v = h[ii, jj] + step * mask[m, 2]
                    if v < best:
                        best = v
            h[i, j] = best


def limit_gradation(h: np.ndarray, step: float) -> np.ndarray:
    """In place: ``h`` limited so it grows by at most ``step`` per cell (``rate * resolution``)."""
    _scan(h, np.float32(step), _FORWARD)
    return h
