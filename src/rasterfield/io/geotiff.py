"""float32 GeoTIFFs of grids, ready for a GIS: CRS, transform, units, a land mask, overviews.

Land is a GDAL internal mask band, not nodata: the values under land are kept, because gmsh
interpolates the size grid across the coast and a reader of the file may want them, while QGIS
or GDAL hide the masked cells. Grids larger than ``overviews_above`` cells a side get internal
overviews built with the *minimum* of each block (sea cells first): an average or a nearest
sample would wash out or skip a strait narrower than the block, which is exactly where the
sizes are small.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import warnings
from pathlib import Path

import numpy as np
import rasterio
from rasterio.enums import Resampling
from rasterio.errors import NotGeoreferencedWarning, RasterioIOError
from rasterio.windows import Window

from rasterfield.grid import Grid
from rasterfield.io._atomic import atomic_path
from rasterfield.io._diskfull import disk_full_error, disk_full_errors, is_disk_full
from rasterfield.progress import progress

# Rows written per block, so a cropped view of the grid is copied a block at a time.
_ROWS = 1024
_TILE = 256


def write_geotiff(path, values: np.ndarray, grid: Grid, description: str = "", *,
                  units: str | None = None, land: np.ndarray | None = None,
                  overviews_above: int = 2048) -> None:
    """Write ``values`` as a tiled, DEFLATE-compressed float32 GeoTIFF.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written under a temporary name and renamed, so a failure leaves no file.
    values : ndarray, shape ``grid.shape``
        Values per cell (row 0 north). ``inf`` is kept as it is (e.g. a criterion with no
        coastline in reach).
    grid : Grid
        The grid of ``values``: CRS and transform of the file.
    description : str, optional
        What the band holds (e.g. ``"size"``); stored as the band description with the units
        appended, ``"size (metre)"``.
    units : str, optional
        Units of the values, stored as the band's unit type (what QGIS shows) and as the band
        tag ``units``. Default: the linear unit of the grid's CRS (sizes, distances and widths
        are lengths in CRS units).
    land : bool ndarray, shape ``grid.shape``, optional
        Cells to mask (True = land, e.g. :func:`rasterfield.rasterize.land_mask`), written as
        a GDAL internal mask band. The values under the mask are written unchanged.
    overviews_above : int, optional
        Build internal overviews (factors 2, 4, ... down to one 256-cell tile) when the grid is
        larger than this many cells along either side. An overview cell holds the minimum of
        its sea cells (of all its cells where they are all land) and is masked only where all
        its cells are land.

    Raises
    ------
    ValueError
        If ``values`` or ``land`` do not have the grid's shape.
    OSError
        ``ENOSPC``, naming ``path``, when the device fills up: GDAL does not report every failed
        write (a failing flush of its block cache goes unreported), so a file that leaves less
        than 1 MiB free on the device is not trusted either.
    """
    if values.shape != grid.shape:
        raise ValueError(f"{path}: values of shape {values.shape} do not match the grid "
                         f"{grid.shape}")
    if land is not None:
        land = np.asarray(land, dtype=bool)
        if land.shape != grid.shape:
            raise ValueError(f"{path}: land mask of shape {land.shape} does not match the grid "
                             f"{grid.shape}")
    factors = _overview_factors(grid.shape) if max(grid.shape) > overviews_above else []
    with atomic_path(path) as tmp, disk_full_errors(path):
        with _create(tmp, grid, description, units) as dst:
            if land is not None:
                for r in range(0, grid.ny, _ROWS):
                    sea = ~land[r:r + _ROWS]
                    dst.write_mask(sea.view(np.uint8) * np.uint8(255),
                                   window=Window(0, r, grid.nx, sea.shape[0]))
            if factors:
                # Placeholders, built before the values are written so they compress to almost
                # nothing; _write_min_overviews fills them (rasterio offers no minimum here).
                dst.build_overviews(factors, Resampling.nearest)
            with progress(grid.ny, f"write {Path(path).name}", unit="rows") as bar:
                for r in range(0, grid.ny, _ROWS):
                    block = np.ascontiguousarray(values[r:r + _ROWS], dtype=np.float32)
                    dst.write(block, 1, window=Window(0, r, grid.nx, block.shape[0]))
                    bar.update(block.shape[0])
        if factors:
            _write_min_overviews(tmp, values, land, factors)
        if is_disk_full(path):
            raise disk_full_error(path)


def _create(tmp, grid: Grid, description: str, units: str | None):
    """A new tiled, DEFLATE-compressed float32 GeoTIFF of ``grid`` at ``tmp`` (open for
    writing), its units and description set."""
    units = units or grid.crs.linear_units or "CRS units"
    tiled = grid.nx >= _TILE and grid.ny >= _TILE
    dst = rasterio.open(tmp, "w", driver="GTiff", width=grid.nx, height=grid.ny, count=1,
                        dtype="float32", crs=grid.crs, transform=grid.transform,
                        compress="deflate", predictor=2, zlevel=1, tiled=tiled,
                        blockxsize=_TILE, blockysize=_TILE, BIGTIFF="IF_SAFER",
                        num_threads="ALL_CPUS")  # blocks compressed in parallel, same bytes
    dst.units = (units,)
    dst.update_tags(1, units=units)
    dst.set_band_description(1, f"{description} ({units})" if description else units)
    return dst


def read_geotiff(path) -> tuple[np.ndarray, Grid]:
    """Band 1 of a GeoTIFF written by :func:`write_geotiff` and the grid it lies on.

    The values under the land mask are returned as written (read the mask with rasterio's
    ``read_masks`` if needed).
    """
    with rasterio.open(path) as src:
        t = src.transform
        grid = Grid(t.c, t.f, t.a, (src.height, src.width), src.crs)
        return src.read(1), grid


def _overview_factors(shape) -> list[int]:
    """2, 4, 8, ... until the coarsest overview fits in one tile along its longer side."""
    factors = []
    f = 1
    while math.ceil(max(shape) / f) > _TILE:
        f *= 2
        factors.append(f)
    return factors


def _overview_dirs(tmp, shape, factors) -> tuple[dict, dict]:
    """factor -> GDAL ``GTIFF_DIR`` index of each overview of ``tmp``: of its values and of its
    mask, found by their shapes and types."""
    wanted = {(math.ceil(shape[0] / f), math.ceil(shape[1] / f)): f for f in factors}
    data_dirs, mask_dirs = {}, {}
    with _no_georeferencing_warning():
        k = 2
        while True:
            try:
                with rasterio.open(f"GTIFF_DIR:{k}:{tmp}") as d:
                    dshape, dtype = d.shape, d.dtypes[0]
            except RasterioIOError:
                break
            if dshape in wanted:
                (data_dirs if dtype == "float32" else mask_dirs)[wanted[dshape]] = k
            k += 1
    return data_dirs, mask_dirs


def _write_min_overviews(tmp, values, land, factors) -> None:
    """Overwrite the overviews of ``tmp`` with block minima of ``values`` (and its mask
    overviews with "all land"), through GDAL's ``GTIFF_DIR`` access to each image file
    directory of the TIFF, by bands of source rows."""
    data_dirs, mask_dirs = _overview_dirs(tmp, values.shape, factors)
    with _no_georeferencing_warning():
        missing = [f for f in factors if f not in data_dirs or (land is not None
                                                                and f not in mask_dirs)]
        if missing:
            raise RuntimeError(f"{tmp}: GDAL wrote no overview directory for factors {missing}")
        for f, low, all_land in _min_pyramid(values, land, len(factors)):
            with _open_dir(data_dirs[f], tmp) as dst:
                dst.write(low, 1)
            if land is not None:
                with _open_dir(mask_dirs[f], tmp) as dst:
                    dst.write((~all_land).view(np.uint8) * np.uint8(255), 1)


_WARNINGS = threading.Lock()


@contextlib.contextmanager
def _no_georeferencing_warning():
    """Without NotGeoreferencedWarning: an overview directory carries no georeferencing of its
    own. ``warnings.catch_warnings`` swaps the process's filters, so two threads writing
    GeoTIFFs at once (the build's writer thread) take turns here, or one would restore the
    filters the other has just changed."""
    with _WARNINGS, warnings.catch_warnings():
        warnings.simplefilter("ignore", NotGeoreferencedWarning)
        yield


class _DirWarning(logging.Filter):
    """GDAL warns "Opening a specific TIFF directory is not supported in update mode.
    Switching to read-only" for every ``GTIFF_DIR`` opened for update, yet writes the
    directory (``tests/test_geotiff.py`` reads every overview back against a brute-force
    minimum): the message is dropped, nothing else."""

    def filter(self, record):
        return "specific TIFF directory is not supported in update" not in record.getMessage()


@contextlib.contextmanager
def _open_dir(index: int, tmp):
    """Image file directory ``index`` of the TIFF ``tmp``, open for writing."""
    logger = logging.getLogger("rasterio._env")
    quiet = _DirWarning()
    logger.addFilter(quiet)
    try:
        with rasterio.open(f"GTIFF_DIR:{index}:{tmp}", "r+") as dst:
            yield dst
    finally:
        logger.removeFilter(quiet)


def _min_pyramid(values, land, levels):
    """Yield ``(f, low, all_land)`` for f = 2, 4, ... 2**levels: the overview of factor ``f``
    (float32, shape ``ceil(shape / f)``) and where its blocks are all land (None without
    ``land``). Each level halves the one before (a minimum of minima is the minimum), the first
    by bands of rows, so the extra memory is about a quarter of the grid's."""
    ny, nx = values.shape
    low = np.empty((-(-ny // 2), -(-nx // 2)), np.float32)
    all_land = None if land is None else np.empty(low.shape, bool)
    for r in range(0, ny, _ROWS):  # _ROWS is even: each band halves to whole rows
        v, a = _halve(values[r:r + _ROWS], None if land is None else land[r:r + _ROWS])
        low[r // 2:r // 2 + v.shape[0]] = v
        if a is not None:
            all_land[r // 2:r // 2 + a.shape[0]] = a
    yield 2, low, all_land
    for k in range(2, levels + 1):
        low, all_land = _halve(low, all_land)
        yield 2 ** k, low, all_land


def _halve(values, land):
    """Minimum of each 2 x 2 block, over its sea cells where it has any (``land`` True = land,
    cells beyond the edge count as land), and whether the block is all land (None without
    ``land``)."""
    from rasterfield.io._kernels import halve

    v = np.ascontiguousarray(values, dtype=np.float32)
    shape = (-(-v.shape[0] // 2), -(-v.shape[1] // 2))
    low, all_land = np.empty(shape, np.float32), np.empty(shape, bool)
    has_land = land is not None
    halve(v, np.ascontiguousarray(land, dtype=bool) if has_land else np.zeros((1, 1), bool),
          has_land, low, all_land)
    return low, all_land if has_land else None


class GeoTiffStream:
    """A GeoTIFF written window by window (tiled builds): open with :func:`geotiff_stream`,
    :meth:`write` every cell once; the whole grid is never held in memory."""

    def __init__(self, dst, grid: Grid, path, land: bool):
        self._dst, self.grid, self.path, self._land = dst, grid, Path(path), land
        self.written = 0

    def write(self, box, values: np.ndarray, land: np.ndarray | None = None) -> None:
        """Write ``values`` (shape ``box.shape``) and, when the stream has a land mask, ``land``
        (bool, True = land, same shape) at the cells ``box`` (a
        :class:`rasterfield.grid.Box` inside the grid)."""
        if (box & self.grid.box) != box or values.shape != box.shape:
            raise ValueError(f"{self.path}: window {box} of shape {values.shape} is not inside "
                             f"the grid {self.grid.shape}")
        if self._land and (land is None or land.shape != box.shape):
            raise ValueError(f"{self.path}: window {box} needs a land mask of its shape")
        w = Window(box.col0, box.row0, box.shape[1], box.shape[0])
        self._dst.write(np.ascontiguousarray(values, dtype=np.float32), 1, window=w)
        if self._land:
            self._dst.write_mask((~np.asarray(land, bool)).view(np.uint8) * np.uint8(255),
                                 window=w)
        self.written += box.size


@contextlib.contextmanager
def geotiff_stream(path, grid: Grid, description: str = "", *, units: str | None = None,
                   land: bool = False, overviews_above: int = 2048):
    """Open ``path`` as a :class:`GeoTiffStream`: the file :func:`write_geotiff` writes (tiled,
    DEFLATE, the band description and units, a land mask when ``land``, minimum overviews on
    grids larger than ``overviews_above`` a side), written window by window.

    On leaving the block the overviews are built from the file itself, a band of rows at a
    time, and the file is renamed into place, if every cell was written exactly once (else
    ValueError) and nothing failed (then no file is left). Raises ``OSError`` (ENOSPC, naming
    ``path``) when the device fills up.
    """
    factors = _overview_factors(grid.shape) if max(grid.shape) > overviews_above else []
    with atomic_path(path) as tmp, disk_full_errors(path):
        with _create(tmp, grid, description, units) as dst:
            if land:
                # the mask band must exist before the overviews, for GDAL to give it overviews
                for r in range(0, grid.ny, _ROWS):
                    n = min(_ROWS, grid.ny - r)
                    dst.write_mask(np.full((n, grid.nx), 255, np.uint8),
                                   window=Window(0, r, grid.nx, n))
            if factors:
                dst.build_overviews(factors, Resampling.nearest)  # placeholders, filled below
            stream = GeoTiffStream(dst, grid, path, land)
            yield stream
        if stream.written != grid.size:
            raise ValueError(f"{path}: {stream.written:,} cells written, the grid has "
                             f"{grid.size:,}: tiles overlap or are missing")
        if factors:
            _stream_min_overviews(tmp, grid.shape, land, factors)
        if is_disk_full(path):
            raise disk_full_error(path)


def _stream_min_overviews(tmp, shape, land: bool, factors) -> None:
    """Fill the overviews of ``tmp`` as :func:`_write_min_overviews` does, each level from the
    one before read back from the file by bands of rows (a minimum of minima is the minimum),
    so memory stays at a band of the full-resolution grid."""
    data_dirs, mask_dirs = _overview_dirs(tmp, shape, factors)
    data_dirs[1] = mask_dirs[1] = 1
    with _no_georeferencing_warning():
        missing = [f for f in factors if f not in data_dirs or (land and f not in mask_dirs)]
        if missing:
            raise RuntimeError(f"{tmp}: GDAL wrote no overview directory for factors {missing}")
        previous = 1
        for f in factors:
            # one handle in update mode at a time: two would overwrite each other's appended
            # blocks; the values first (they need the mask one level up), then the mask
            for part in ("values", "mask") if land else ("values",):
                _halve_level(tmp, previous, f, data_dirs, mask_dirs if land else None, part)
            previous = f


def _halve_level(tmp, previous, f, data_dirs, mask_dirs, part) -> None:
    """Write overview ``f``'s values (``part = "values"``) or mask (``"mask"``) from level
    ``previous`` (1: the full-resolution image), by bands of rows."""
    def at(level, dirs):
        return tmp if level == 1 else f"GTIFF_DIR:{dirs[level]}:{tmp}"

    target = data_dirs[f] if part == "values" else mask_dirs[f]
    with contextlib.ExitStack() as stack:
        src = stack.enter_context(rasterio.open(at(previous, data_dirs)))
        msrc = None
        if mask_dirs is not None:
            msrc = src if previous == 1 else stack.enter_context(
                rasterio.open(at(previous, mask_dirs)))
        dst = stack.enter_context(_open_dir(target, tmp))
        for r in range(0, src.height, _ROWS):  # _ROWS is even: bands halve exactly
            w = Window(0, r, src.width, min(_ROWS, src.height - r))
            is_land = None
            if msrc is not None:
                # the full image's mask is its internal mask band, an overview's mask a
                # directory of its own
                m = msrc.read_masks(1, window=w) if previous == 1 else msrc.read(1, window=w)
                is_land = m == 0
            if part == "values":
                low, _ = _halve(src.read(1, window=w), is_land)
            else:
                low = ~_halve(np.zeros(is_land.shape, np.float32), is_land)[1]
                low = low.view(np.uint8) * np.uint8(255)
            dst.write(low, 1, window=Window(0, r // 2, low.shape[1], low.shape[0]))
