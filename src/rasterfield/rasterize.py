"""Coastline sets -> source masks and label rasters on a :class:`~rasterfield.grid.Grid`.

Every function burns lines with ``all_touched=True``: the true coastline then passes through every
source cell, which keeps raster distances within half a cell diagonal (0.71 cells) of the exact ones.
"""

from __future__ import annotations

import numpy as np
from rasterio import features

from rasterfield.grid import Grid


def source_mask(lines, grid: Grid) -> np.ndarray:
    """Cells that the coastlines ``lines`` (shapely line geometries) pass through.

    Returns a bool array of ``grid.shape``.
    """
    lines = [g for g in lines if not g.is_empty]
    if not lines:
        return np.zeros(grid.shape, dtype=bool)
    burnt = features.rasterize(((g, 1) for g in lines), out_shape=grid.shape,
                               transform=grid.transform, all_touched=True, fill=0,
                               dtype=np.uint8)
    return burnt.view(bool)


def label_raster(lines, grid: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Label of the coastline through every cell, and the cells that two coastlines share.

    Parameters
    ----------
    lines : sequence of shapely line geometries
        Coastline ``k`` (0-based) is burnt with label ``k + 1``.
    grid : Grid

    Returns
    -------
    labels : int32 array of ``grid.shape``
        0 where no coastline passes, else the smallest label among the coastlines through the cell.
    shared_index : int64 array (m,)
        Flat indices of the cells crossed by more than one coastline.
    shared_label : int32 array (m,)
        The largest label through each of those cells (a third coastline through the same cell is
        not recorded: with cells small against islands this does not happen in practice).
    """
    shapes = [(g, k + 1) for k, g in enumerate(lines) if not g.is_empty]
    if not shapes:
        empty = np.empty(0, np.int64)
        return np.zeros(grid.shape, np.int32), empty, empty.astype(np.int32)

    def burn(ordered):
        # later shapes overwrite earlier ones: ascending order keeps the largest label
        return features.rasterize(ordered, out_shape=grid.shape, transform=grid.transform,
                                  all_touched=True, fill=0, dtype=np.int32)

    largest = burn(shapes)
    smallest = burn(shapes[::-1])
    shared_index = np.flatnonzero(largest != smallest)
    shared_label = largest.ravel()[shared_index]
    return smallest, shared_index, shared_label


def land_mask(coastlines, grid: Grid) -> np.ndarray:
    """Cells whose centre lies in a land polygon of ``coastlines``.

    Parameters
    ----------
    coastlines : rasterfield.coastlines.Coastlines
        Its ``land`` polygons (in the grid CRS) are burnt; coastlines given as lines bound no
        land and are left out.
    grid : Grid

    Returns
    -------
    bool ndarray of ``grid.shape``
        True on land. Burnt with ``all_touched=False`` (cell centres), unlike the source masks:
        a land mask for display should not swallow the sea cells the coastline only touches.
    """
    polygons = [g for g in coastlines.land if g is not None and not g.is_empty]
    if not polygons:
        return np.zeros(grid.shape, dtype=bool)
    burnt = features.rasterize(((g, 1) for g in polygons), out_shape=grid.shape,
                               transform=grid.transform, all_touched=False, fill=0,
                               dtype=np.uint8)
    return burnt.view(bool)
