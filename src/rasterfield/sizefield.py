"""From criteria to sizes: the linear ramp of Eq. 4-5 and the minimum over fields."""

from __future__ import annotations

import numpy as np


def ramp(f, f_min, f_max, size_min, size_max, out=None) -> np.ndarray:
    """Size from a criterion by the paper's linear ramp (Eq. 4-5).

    ``size_min`` where ``f <= f_min``, ``size_max`` where ``f >= f_max`` (``inf`` included),
    linear in between. NaN (no constraint, e.g. land for a bathymetry field) gives ``size_max``.
    Units: ``f``, ``f_min``, ``f_max`` in CRS units; sizes in CRS units. float32 out.
    """
    out = np.empty(np.shape(f), np.float32) if out is None else out
    slope = (size_max - size_min) / (f_max - f_min)
    np.subtract(f, np.float32(f_min), out=out)
    np.clip(out, 0.0, np.float32(f_max - f_min), out=out)
    out *= np.float32(slope)
    out += np.float32(size_min)
    np.nan_to_num(out, copy=False, nan=size_max)
    return out


def default_floor(resolution: float) -> float:
    """The smallest size handed to gmsh when the config sets no ``[size] floor``.

    The paper's Table 1 allows size_min = 0, but gmsh needs sizes > 0. A tenth of a cell: the
    raster cannot place a coastline closer than half a cell diagonal, and a tenth leaves room for
    n = 10 elements across a one-cell strait.
    """
    return resolution / 10.0


def floor_of(config, grid) -> float:
    """The floor of a build: ``[size] floor``, else :func:`default_floor` of the grid."""
    return config.size.floor or default_floor(grid.resolution)


def final_size(size: np.ndarray, floor: float, grid) -> np.ndarray:
    """The size gmsh reads from the minimum over fields (true lengths): floored, then in grid
    CRS units (times the scale factor on a stereographic grid). In place."""
    from rasterfield.grid import apply_scale

    np.maximum(size, np.float32(floor), out=size)
    return apply_scale(size, grid, +1)


def gradation(size: np.ndarray, resolution: float, rate: float) -> np.ndarray:
    """Limit how fast the size grows away from small sizes: ``|grad size| <= rate``, in place.

    ``size(x) <- min(size(x), min_y size(y) + rate |x - y|)``: sizes only shrink, and a fine
    strait does not end in a cliff to the coarse background (gmsh has no such limiter). Computed
    by a 5x5 chamfer scan (two passes, O(cells)); the growth rate is exact along 16 directions
    and at most 2.7% below ``rate`` between them. ``rate`` is dimensionless (0.1-0.3 is usual).
    """
    from rasterfield._gradation import limit_gradation

    return limit_gradation(size, rate * resolution)
