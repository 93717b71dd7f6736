"""The cells that coastlines touch, in a frame fixed to the output grid, so that any window of it
gets the same source cells.

GDAL's ``all_touched`` line burner (what :mod:`rasterfield.rasterize` calls) steps along each
segment in floating point in the pixel frame of the raster it burns into, so a line through cell
corners can burn a different corner cell in a window than in the whole grid (seen on a line
through lattice points, 24 of 158 cells differing). A window must see exactly the sources the
whole grid sees, so here a cell is a source when its *closed* square meets the line (every cell
the line touches, corners included), computed once in cell units of the output grid. This keeps
raster distances within half a cell diagonal of the exact ones, as ``all_touched`` does: every
source cell's square holds a coastline point, and every coastline point lies in a source cell's
square.
"""

from __future__ import annotations

import numpy as np
import shapely

from rasterfield.grid import Box, Grid


def touched_cells(lines, grid: Grid, within: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells whose closed square meets each line, in ``grid``'s cell indices.

    Parameters
    ----------
    lines : array of shapely line geometries (m,)
        In the grid CRS; empty ones touch nothing.
    grid : Grid
        The frame: its cell (i, j) is the square ``[j, j + 1] x [i, i + 1]`` in cell units
        ``u = (x - xmin) / resolution``, ``v = (ymax - y) / resolution``.
    within : Box
        Only cells inside it are returned.

    Returns
    -------
    row, col : int64 arrays (k,)
        Cell indices (may repeat).
    line : int64 array (k,)
        Position in ``lines`` of the line that touches each cell.
    """
    parts, owner = shapely.get_parts(np.asarray(lines, dtype=object), return_index=True)
    xy, part = shapely.get_coordinates(parts, return_index=True)
    r = grid.resolution
    u = (xy[:, 0] - grid.xmin) / r
    v = (grid.ymax - xy[:, 1]) / r
    same = part[1:] == part[:-1]  # consecutive vertices of one part make a segment
    u0, v0, u1, v1 = u[:-1][same], v[:-1][same], u[1:][same], v[1:][same]
    seg_line = owner[part[:-1][same]]
    # single points (degenerate parts) would touch their cell; lines always have segments
    flip = u1 < u0
    u0, u1 = np.where(flip, u1, u0), np.where(flip, u0, u1)
    v0, v1 = np.where(flip, v1, v0), np.where(flip, v0, v1)

    # columns whose closed strip [j, j + 1] meets [u0, u1], and only those inside ``within``
    # (a long segment of a far coastline would otherwise make millions of them)
    with np.errstate(invalid="ignore"):
        j0 = np.maximum(np.ceil(u0) - 1, within.col0 - 1).astype(np.int64)
        j1 = np.minimum(np.floor(u1), within.col1).astype(np.int64)
    n_cols = j1 - j0 + 1
    keep = (n_cols > 0) & (np.maximum(v0, v1) >= within.row0 - 1)
    keep &= np.minimum(v0, v1) <= within.row1 + 1
    u0, v0, u1, v1, seg_line, j0, n_cols = (a[keep] for a in (u0, v0, u1, v1, seg_line, j0,
                                                               n_cols))
    seg = np.repeat(np.arange(len(u0)), n_cols)
    j = np.arange(len(seg)) - np.repeat(np.cumsum(n_cols) - n_cols, n_cols) + j0[seg]
    a = np.maximum(u0[seg], j)
    b = np.minimum(u1[seg], j + 1)
    du, dv = (u1 - u0)[seg], (v1 - v0)[seg]
    vertical = du == 0
    with np.errstate(invalid="ignore", divide="ignore"):
        # (a - u0) dv / du in this order is exact whenever the true value is representable, so
        # lines through lattice points meet them exactly
        va = np.where(vertical, v0[seg], v0[seg] + ((a - u0[seg]) * dv) / du)
        vb = np.where(vertical, v1[seg], v0[seg] + ((b - u0[seg]) * dv) / du)
    lo, hi = np.minimum(va, vb), np.maximum(va, vb)
    # rows whose closed strip [i, i + 1] meets [lo, hi], inside ``within``
    i0 = np.maximum(np.ceil(lo) - 1, within.row0 - 1).astype(np.int64)
    n_rows = np.maximum(np.minimum(np.floor(hi), within.row1).astype(np.int64) - i0 + 1, 0)
    cell = np.repeat(np.arange(len(i0)), n_rows)
    row = np.arange(len(cell)) - np.repeat(np.cumsum(n_rows) - n_rows, n_rows) + i0[cell]
    col = j[cell]
    line = seg_line[seg[cell]]
    inside = ((row >= within.row0) & (row < within.row1) & (col >= within.col0)
              & (col < within.col1))
    return row[inside], col[inside], line[inside].astype(np.int64)


class Sources:
    """The touched cells of a collection of coastlines, found once and cut into windows.

    Parameters
    ----------
    lines : array of shapely line geometries (m,)
    grid : Grid
        The output grid (the frame of every window).
    within : Box
        The cells that can hold sources (the padded grid).
    """

    def __init__(self, lines, grid: Grid, within: Box):
        self.n_lines = len(lines)
        self.row, self.col, self.line = touched_cells(lines, grid, within)

    def _select(self, box: Box, members):
        keep = ((self.row >= box.row0) & (self.row < box.row1) & (self.col >= box.col0)
                & (self.col < box.col1))
        if members is not None:
            member = np.zeros(self.n_lines, bool)
            member[members] = True
            keep &= member[self.line]
        flat = (self.row[keep] - box.row0) * box.shape[1] + (self.col[keep] - box.col0)
        return flat, self.line[keep]

    def mask(self, box: Box, members=None) -> np.ndarray:
        """Source cells of the lines at positions ``members`` (all for None) on the cells of
        ``box`` (bool array of ``box.shape``)."""
        out = np.zeros(box.shape, bool)
        out.ravel()[self._select(box, members)[0]] = True
        return out

    def labels(self, box: Box, members) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A label raster on the cells of ``box`` for the lines at positions ``members`` (line
        ``members[k]`` has label ``k + 1``): the smallest label
        through every cell (int32, 0 where none), and the flat indices and largest labels of
        the cells that two of them cross."""
        members = np.asarray(members, np.int64)
        label_of = np.zeros(self.n_lines, np.int32)
        label_of[members] = np.arange(1, len(members) + 1, dtype=np.int32)
        flat, line = self._select(box, members)
        lab = label_of[line]
        order = np.lexsort((lab, flat))
        flat, lab = flat[order], lab[order]
        first = np.ones(len(flat), bool)
        first[1:] = flat[1:] != flat[:-1]
        last = np.ones(len(flat), bool)
        last[:-1] = first[1:]
        labels = np.zeros(box.shape, np.int32)
        labels.ravel()[flat[first]] = lab[first]
        shared = lab[last] != lab[first]
        return labels, flat[last][shared].astype(np.int64), lab[last][shared]
