"""Felzenszwalb-Huttenlocher exact Euclidean distance and feature transform (2D, square pixels).

P. Felzenszwalb and D. Huttenlocher, "Distance Transforms of Sampled Functions", Theory of
Computing 8 (2012). A column pass finds the nearest source in each column; a row pass takes the
lower envelope of the parabolas ``(q - p)^2 + g(p)^2``. Checked against
``scipy.ndimage.distance_transform_edt`` in ``tests/test_distance.py``.

Why the kernels look like this (measured on the 2-core VM of the README, numba 0.68, each
figure a fresh process with an empty ``NUMBA_CACHE_DIR``):

- A pip install cannot fill numba's cache, so a fresh install's first transform compiles the
  kernels. They are plain ``nogil`` kernels over a range of columns (column pass) or of rows
  (row pass), run side by side on blocks by a thread pool, not ``parallel=True`` kernels:
  ``parallel=True`` took 2.4 s to compile (1.6 s column pass, 0.9 s row pass), these take
  0.65 s (0.33 s, 0.32 s), on top of the 0.2-0.3 s that numba's first call in a process pays,
  cache or not. Warm, both run a 5000^2 grid with 1% sources in 0.31 s.
- ``want_rows`` / ``want_feat`` are run-time flags and :func:`edt` hands the kernels one layout
  and dtype, so each kernel compiles one specialisation, with or without the features (int64
  indices, past 2**31 cells, add a second). Explicit signatures would add nothing but eager
  compilation at import.
- Tried and not adopted: one kernel doing both passes (1.00 s against 1.06 s for the first
  call, within noise); ``error_model="numpy"`` (no faster to compile or run); ``NUMBA_OPT=1``
  (0.08 s less, a global setting); compiling in a background thread while the CLI imports its
  modules (ready no sooner: numba compiles under one lock, mostly in Python holding the GIL).
- Importing this module imports numba; :mod:`rasterfield.distance` imports it on first use, so
  ``import rasterfield`` and commands that compute no distance compile and import nothing here.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numba as nb
import numpy as np

_BLOCK = 256  # columns walked together by one task in the column pass, so rows are read in order
_ROW_TASKS_PER_THREAD = 4  # row blocks per thread: a thread slowed by other work holds up less
_NONE = 1e30  # squared distance standing for "no source in this column"


@nb.njit(nogil=True, cache=True)
def _column_pass(mask, dist, row_of, want_rows, j0, j1):
    """Columns ``j0:j1``: distance (in rows) to the nearest source above or below, and its row."""
    ny, nx = mask.shape
    far = ny + nx + 1
    last = np.full(j1 - j0, -far, np.int64)
    for i in range(ny):
        for j in range(j0, j1):
            if mask[i, j]:
                last[j - j0] = i
            dist[i, j] = i - last[j - j0]
            if want_rows:
                row_of[i, j] = last[j - j0]
    last[:] = ny + far
    for i in range(ny - 1, -1, -1):
        for j in range(j0, j1):
            if mask[i, j]:
                last[j - j0] = i
            if last[j - j0] - i < dist[i, j]:
                dist[i, j] = last[j - j0] - i
                if want_rows:
                    row_of[i, j] = last[j - j0]


@nb.njit(nogil=True, cache=True)
def _row_pass(dist, feat, want_feat, i0, i1):
    """Rows ``i0:i1``: lower envelope of the column distances, in place; flat nearest index."""
    ny, nx = dist.shape
    far = ny + nx + 1
    f = np.empty(nx, np.float64)
    r = np.empty(nx, np.int64)
    v = np.empty(nx, np.int64)
    z = np.empty(nx + 1, np.float64)
    for i in range(i0, i1):
        for j in range(nx):
            g = dist[i, j]
            f[j] = g * g if g < far else _NONE
            if want_feat:
                r[j] = feat[i, j]
        k = 0
        v[0] = 0
        z[0] = -np.inf
        z[1] = np.inf
        for q in range(1, nx):
            while True:
                p = v[k]
                s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * (q - p))
                if s <= z[k] and k > 0:
                    k -= 1
                else:
                    break
            if s <= z[k]:
                v[0] = q
                z[1] = np.inf
                continue
            k += 1
            v[k] = q
            z[k] = s
            z[k + 1] = np.inf
        k = 0
        for q in range(nx):
            while z[k + 1] < q:
                k += 1
            p = v[k]
            d2 = (q - p) * (q - p) + f[p]
            if d2 < _NONE:
                dist[i, q] = np.sqrt(d2)
                if want_feat:
                    feat[i, q] = r[p] * nx + p
            else:
                dist[i, q] = np.inf
                if want_feat:
                    feat[i, q] = -1


def _blocks(n: int, size: int) -> list[tuple[int, int]]:
    """``[(start, stop), ...]`` covering ``range(n)`` in pieces of at most ``size``."""
    return [(a, min(n, a + size)) for a in range(0, n, size)]


def _run(pool, kernel, args, blocks) -> None:
    """``kernel(*args, start, stop)`` for every block: on the pool's threads, which the nogil
    kernels keep busy at once, or in this thread when there is a single block."""
    if len(blocks) == 1:
        kernel(*args, *blocks[0])
        return
    # list() waits for every block and re-raises the first exception of any of them
    list(pool.map(lambda block: kernel(*args, *block), blocks))


def edt(mask: np.ndarray, features: bool = False):
    """Distance in pixels from every cell to the nearest True cell of ``mask``.

    Parameters
    ----------
    mask : array of shape (ny, nx)
        Source cells (converted to a C-contiguous bool array if it is not one).
    features : bool
        Also return the nearest source cell of every cell.

    Returns
    -------
    dist : float32 array (ny, nx)
        Pixels; ``inf`` everywhere when ``mask`` has no True cell.
    index : int32 array (ny, nx), only with ``features``
        Flat index of a nearest True cell (int64 past 2**31 cells); -1 where there is none.

    Extra memory: the outputs only (4 B/cell, 8 with features), plus O(nx) per thread. Runs on
    ``numba.get_num_threads()`` threads (``NUMBA_NUM_THREADS``, ``numba.set_num_threads``).
    """
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    if mask.ndim != 2:
        raise ValueError(f"the distance transform needs a 2D mask, not one of shape {mask.shape}")
    dist = np.empty(mask.shape, np.float32)
    index = np.int32 if mask.size < 2**31 else np.int64
    feat = np.empty(mask.shape if features else (1, 1), index)
    if mask.size:
        ny, nx = mask.shape
        threads = nb.get_num_threads()
        rows = -(-ny // (threads * _ROW_TASKS_PER_THREAD))
        with ThreadPoolExecutor(threads) as pool:
            _run(pool, _column_pass, (mask, dist, feat, features), _blocks(nx, _BLOCK))
            _run(pool, _row_pass, (dist, feat, features), _blocks(ny, rows))
    return (dist, feat) if features else dist
