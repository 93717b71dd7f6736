"""Land masks on a :class:`~rasterfield.grid.Grid` (the GeoTIFFs' masks).

The coastlines' source cells are burnt by :mod:`rasterfield._burn`, not by GDAL: GDAL's
``all_touched`` burner gives cells that depend on the raster's extent, which windows cannot allow.
"""

from __future__ import annotations

import numpy as np
from rasterio import features

from rasterfield.grid import Grid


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
