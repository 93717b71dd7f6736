"""Exact Euclidean distance transforms on the grid: distances, nearest points, nearest labels,
and the distance to the nearest *distinct* coastline.

All distances are float32 true lengths, measured between cell centres (a cell on a coastline is
at distance 0): CRS units, except on a stereographic grid, where the projected distance is divided
by the scale factor at the cell (metres on the sphere). Cells with no source at all get ``inf``.
Measured to source-cell centres, raster distances run about 0.3 cells below the exact distance
to the coastline on average, and never more than 0.71 cells off.
"""

from __future__ import annotations

import numpy as np

from rasterfield._colouring import greedy_colouring
from rasterfield.grid import Grid, apply_scale


def distance(mask: np.ndarray, grid: Grid) -> np.ndarray:
    """Distance from every cell centre to the nearest source cell of ``mask`` (CRS units).

    Parameters
    ----------
    mask : bool array of ``grid.shape``
        Source cells (the coastline raster).
    grid : Grid

    Returns
    -------
    float32 array of ``grid.shape``; ``inf`` everywhere when ``mask`` is empty.
    Extra peak memory: the output only (4 B/cell).
    """
    # imported here, not at the top: _fh imports numba, which `import rasterfield` should not pay
    from rasterfield._fh import edt

    d = edt(mask)
    d *= np.float32(grid.resolution)
    return apply_scale(d, grid, -1)


def nearest_point(mask: np.ndarray, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """Distance to, and flat index of, the nearest source cell of ``mask``.

    Returns ``(dist, index)``: float32 CRS units and int32 (int64 past 2**31 cells) flat indices
    into ``grid.shape``, -1 where ``mask`` is empty. This is the feature transform that the
    alternative width (Eq. 14) needs.
    """
    from rasterfield._fh import edt

    d, index = edt(mask, features=True)
    d *= np.float32(grid.resolution)
    return apply_scale(d, grid, -1), index


def nearest_distinct(labels: np.ndarray, grid: Grid, shared_index=None, shared_label=None):
    """Distance to the nearest coastline and to the nearest *different* coastline (Eq. 18).

    Uses about (2 + number of colours) transforms, however many coastlines there are:

    1. one feature transform gives ``d1`` and the label of the nearest coastline of every cell;
    2. coastlines whose nearest-label regions touch (8-neighbour cell pairs), or that cross the same
       cell, are joined in a graph, which is coloured greedily;
    3. for each colour ``c``, one transform to the sources of all coastlines *not* of colour ``c``
       gives ``d2`` in the cells whose nearest coastline has colour ``c``.

    Exact with respect to the rasterised sources: the straight walk from a cell to its second
    nearest coastline leaves the nearest coastline's region straight into the second one's, so the
    two regions touch and their colours differ. A contact between regions thinner than a cell could
    be missed by the 8-neighbour test.

    Parameters
    ----------
    labels : int32 array of ``grid.shape``
        0 where there is no source, ``k >= 1`` on the cells of coastline ``k``
        (:meth:`rasterfield._burn.Sources.labels`). Overwritten, to save 4 B/cell, with the
        label of every cell's nearest coastline.
    grid : Grid
    shared_index, shared_label : int arrays (m,), optional
        Cells crossed by a second coastline and its label.

    Returns
    -------
    d1, d2 : float32 arrays of ``grid.shape`` (CRS units); ``d2`` is ``inf`` when fewer than two
        coastlines have cells.
    info : dict
        ``colours`` (number used) and ``coastlines`` (number with cells).
    """
    from rasterfield._fh import edt

    if shared_index is None:
        shared_index = np.empty(0, np.int64)
        shared_label = np.empty(0, np.int32)
    d1, index = edt(labels > 0, features=True)
    if not labels.any():
        return d1, np.full(labels.shape, np.inf, np.float32), {"colours": 0, "coastlines": 0}
    nearest = labels
    flat, index = nearest.ravel(), index.ravel()
    for start in range(0, flat.size, 1 << 22):
        # In place: every index points at a source cell, whose own nearest is itself, so no
        # value that is read is ever overwritten first.
        block = slice(start, start + (1 << 22))
        flat[block] = flat[index[block]]
    del index, flat

    # a coastline may own no cell of its own, only cells it shares with a smaller label
    n_labels = int(max(labels.max(), shared_label.max(initial=0))) + 1
    colour = greedy_colouring(n_labels, _touching_pairs(nearest, shared_index, shared_label))
    present = np.zeros(n_labels, bool)
    present[nearest.ravel()] = True
    present[shared_label] = True
    n_colours = int(colour[present].max()) + 1
    colour_cells = colour.astype(np.int8 if n_colours < 127 else np.int32)[nearest]

    d2 = np.full(labels.shape, np.inf, np.float32)
    on_coast = d1 == 0
    for c in range(n_colours):
        sources = on_coast & (colour_cells != c)
        if shared_index.size:
            sources.ravel()[shared_index[colour[shared_label] != c]] = True
        mine = colour_cells == c
        np.copyto(d2, edt(sources), where=mine)
        del sources, mine
    scale = np.float32(grid.resolution)
    d1 *= scale
    d2 *= scale
    return apply_scale(d1, grid, -1), apply_scale(d2, grid, -1), {"colours": n_colours, "coastlines": int(present.sum())}


def _touching_pairs(nearest, shared_index, shared_label) -> np.ndarray:
    """Unique label pairs (a, b), a < b, of 8-neighbour cells or shared cells, as (m, 2) int64."""
    pairs = [np.stack([nearest.ravel()[shared_index], shared_label], axis=1).astype(np.int64)]
    for a, b in (
        (nearest[:, :-1], nearest[:, 1:]),
        (nearest[:-1, :], nearest[1:, :]),
        (nearest[:-1, :-1], nearest[1:, 1:]),
        (nearest[:-1, 1:], nearest[1:, :-1]),
    ):
        differ = a != b
        pairs.append(np.stack([a[differ], b[differ]], axis=1).astype(np.int64))
        del differ
    pairs = np.concatenate(pairs)
    pairs.sort(axis=1)
    return np.unique(pairs, axis=0)
