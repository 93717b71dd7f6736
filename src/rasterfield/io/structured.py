"""gmsh Structured-field files: the size grid as a regular lattice of nodes at the cell centres.

The binary format gmsh reads (``Field "Structured"`` with ``TextFormat = 0``) is, little-endian:
origin ``(ox, oy, oz)`` as 3 float64, spacing ``(dx, dy, dz)`` as 3 float64, node counts
``(nx, ny, nz)`` as 3 int32, then ``nx * ny * nz`` float64 values with x varying slowest and z
fastest: the value of node ``(ix, iy, iz)`` is at index ``(ix * ny + iy) * nz + iz``.

gmsh interpolates bilinearly between the nodes and, unless ``SetOutsideValue`` is on, clamps
points beyond the outer nodes to the nearest node. With the nodes at the cell centres this gives a
value everywhere inside ``grid.bounds``: bilinear between centres, constant across the half-cell
strip along the edges. Leave ``SetOutsideValue`` off: with it on, gmsh treats those strips and
the last row and column of nodes as outside.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np

from rasterfield.io._atomic import atomic_path
from rasterfield.io._diskfull import disk_full_errors
from rasterfield.progress import progress

_HEADER = np.dtype([("origin", "<f8", 3), ("spacing", "<f8", 3), ("counts", "<i4", 3)])

# gmsh counts the nodes in a C int.
_MAX_NODES = 2**31 - 1

# Tiles of the row-flip + transpose into file order: 64 columns x 512 rows of float64 (256 KiB)
# keep both the strided reads and the writes in cache; a whole-column-block transpose is 3x slower.
_BLOCK_COLS = 64
_TILE_ROWS = 512



def _header(grid) -> np.ndarray:
    """The file's header for ``grid`` (origin at the first cell centre), after checking that
    gmsh can count its nodes."""
    if grid.size > _MAX_NODES:
        raise ValueError(f"a Structured field holds at most {_MAX_NODES:,} nodes (gmsh counts "
                         f"them in a C int), the grid has {grid.size:,}")
    xmin, ymin, _, _ = grid.bounds
    res = grid.resolution
    header = np.zeros(1, dtype=_HEADER)
    header["origin"] = (xmin + res / 2, ymin + res / 2, 0.0)
    header["spacing"] = (res, res, 1.0)
    header["counts"] = (grid.nx, grid.ny, 1)
    return header

def write_structured(path, values, grid) -> dict:
    """Write ``values`` as a binary gmsh Structured-field file, with nodes at the cell centres.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written under a temporary name and renamed, so a failure leaves no file.
    values : ndarray, shape ``grid.shape``
        Mesh size (CRS units) per cell, ``values[row, col]`` with row 0 north. Every value must
        be finite and > 0: gmsh's Structured field uses them as they are, and a NaN or a size
        <= 0 breaks the sizing without an error.
    grid : rasterfield.grid.Grid
        The grid of ``values``.

    Returns
    -------
    dict
        ``{"bytes": size of the file written}``.

    Raises
    ------
    ValueError
        If ``values`` does not have the grid's shape, holds NaN, infinite or non-positive values,
        or has more nodes than gmsh can count.
    OSError
        ``ENOSPC``, naming ``path``, when the device fills up (no partial file is left).

    Notes
    -----
    The origin is the south-west cell centre ``(xmin + res/2, ymin + res/2, 0)``, the spacing
    ``(res, res, 1)`` and the counts ``(nx, ny, 1)``. The rows are flipped (gmsh's y increases
    northwards) and transposed (x slowest) tile by tile, so the extra memory stays at a few MiB
    whatever the grid size.
    """
    values = np.asarray(values)
    check_sizes(values, grid, "gmsh's Structured field does not crop them and breaks sizing "
                              "silently")
    header = _header(grid)

    northwards = values[::-1]
    buf = np.empty((_BLOCK_COLS, grid.ny), dtype="<f8")
    with atomic_path(path) as tmp, disk_full_errors(path):
        with open(tmp, "wb") as f:
            header.tofile(f)
            with progress(grid.nx, f"write {Path(path).name}", unit="columns") as bar:
                for c0 in range(0, grid.nx, _BLOCK_COLS):
                    c1 = min(c0 + _BLOCK_COLS, grid.nx)
                    block = buf[: c1 - c0]
                    for r0 in range(0, grid.ny, _TILE_ROWS):
                        block[:, r0:r0 + _TILE_ROWS] = northwards[r0:r0 + _TILE_ROWS, c0:c1].T
                    block.tofile(f)
                    bar.update(c1 - c0)
        nbytes = Path(tmp).stat().st_size
    return {"bytes": nbytes}


def read_structured(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a binary gmsh Structured-field file with one layer of nodes (``nz = 1``).

    Parameters
    ----------
    path : str or os.PathLike
        A file in the binary format gmsh reads (see the module docstring).

    Returns
    -------
    values : ndarray of float64, shape ``(ny, nx)``
        Node values, ``values[row, col]`` with row 0 the northernmost nodes (the layout
        :func:`write_structured` takes).
    origin : ndarray of float64, shape (3,)
        Coordinates of the south-west node (CRS units).
    spacing : ndarray of float64, shape (3,)
        Distance between nodes along x, y, z (CRS units).

    Raises
    ------
    ValueError
        If the file is shorter or longer than its header says, or has more than one z layer.
    """
    path = Path(path)
    size = path.stat().st_size
    if size < _HEADER.itemsize:
        raise ValueError(f"{path}: {size} B is too short for a Structured-field header "
                         f"({_HEADER.itemsize} B)")
    header = np.fromfile(path, dtype=_HEADER, count=1)[0]
    nx, ny, nz = (int(n) for n in header["counts"])
    if nz != 1 or nx < 1 or ny < 1:
        raise ValueError(f"{path}: node counts {nx} x {ny} x {nz}; only nx, ny >= 1 and nz = 1 "
                         "are read")
    expected = _HEADER.itemsize + 8 * nx * ny
    if size != expected:
        raise ValueError(f"{path}: {size} B, but a {nx} x {ny} x 1 Structured field takes "
                         f"{expected} B")
    xslowest = np.memmap(path, dtype="<f8", mode="r", offset=_HEADER.itemsize, shape=(nx, ny))
    values = np.empty((ny, nx), dtype=np.float64)
    for c0 in range(0, nx, _BLOCK_COLS):
        c1 = min(c0 + _BLOCK_COLS, nx)
        values[:, c0:c1] = xslowest[c0:c1, ::-1].T
    return values, header["origin"].astype(np.float64), header["spacing"].astype(np.float64)


def check_sizes(values: np.ndarray, grid, why: str) -> None:
    """Refuse a size grid of the wrong shape or with NaN, infinite or non-positive cells.

    ``why`` says what the bad values would do to the reader of the file, for the error message.
    """
    if values.shape != tuple(grid.shape):
        raise ValueError(f"values have shape {values.shape}, the grid {tuple(grid.shape)}")
    if not (np.issubdtype(values.dtype, np.floating) or np.issubdtype(values.dtype, np.integer)):
        raise ValueError(f"values must be numbers, got dtype {values.dtype}")
    # min and max are two fast passes and propagate NaN; count the culprits only on failure.
    lo, hi = values.min(), values.max()
    if lo > 0 and np.isfinite(hi):
        return
    n_nan = int(np.count_nonzero(np.isnan(values)))
    n_inf = int(np.count_nonzero(np.isinf(values)))
    n_nonpos = int(np.count_nonzero(values <= 0))
    raise ValueError(
        f"mesh sizes must be finite and > 0, but {n_nan:,} cells are NaN, {n_inf:,} infinite and "
        f"{n_nonpos:,} <= 0 (of {values.size:,}); {why}")


class StructuredStream:
    """A Structured-field file written window by window (tiled builds), never holding the
    whole grid: open with :func:`structured_stream`, :meth:`write` every cell once.

    The file order has x slowest, so a window of rows ``r0..r1`` and columns ``c0..c1`` is
    ``c1 - c0`` runs of ``r1 - r0`` nodes, one per column, each at its own offset: written with
    ``os.pwrite`` into a file of the final length allocated up front.
    """

    def __init__(self, fd: int, grid, path):
        self._fd, self.grid, self.path = fd, grid, Path(path)
        self.written = 0

    def write(self, box, values) -> None:
        """Write ``values`` (shape ``box.shape``, finite sizes > 0, row 0 north) at the cells
        ``box`` (a :class:`rasterfield.grid.Box` inside the grid)."""
        g = self.grid
        if (box & g.box) != box or values.shape != box.shape:
            raise ValueError(f"{self.path}: window {box} of shape {values.shape} is not inside "
                             f"the grid {g.shape}")
        check_sizes(values, g.window(box), "gmsh's Structured field does not crop them and "
                                           "breaks sizing silently")
        # node (ix, iy) is at ix * ny + iy, iy counted northwards from the southern row
        columns = np.ascontiguousarray(values[::-1].T, dtype="<f8")
        iy0 = g.ny - box.row1
        for k, ix in enumerate(range(box.col0, box.col1)):
            os.pwrite(self._fd, columns[k].tobytes(), _HEADER.itemsize + 8 * (ix * g.ny + iy0))
        self.written += box.size


@contextlib.contextmanager
def structured_stream(path, grid):
    """Open ``path`` as a :class:`StructuredStream` for ``grid``; on leaving the block the file
    is renamed into place, if every cell was written exactly once (else ValueError) and nothing
    failed (then no file is left).

    Raises ValueError for grids with more nodes than gmsh can count, and ``OSError`` (ENOSPC,
    naming ``path``) when the device fills up.
    """
    header = _header(grid)
    with atomic_path(path) as tmp, disk_full_errors(path):
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        try:
            os.pwrite(fd, header.tobytes(), 0)
            # allocate now, so a full device fails here rather than after the grid is computed
            os.posix_fallocate(fd, 0, _HEADER.itemsize + 8 * grid.size)
            stream = StructuredStream(fd, grid, path)
            yield stream
        finally:
            os.close(fd)
        if stream.written != grid.size:
            raise ValueError(f"{path}: {stream.written:,} cells written, the grid has "
                             f"{grid.size:,}: tiles overlap or are missing")
