"""Bathymetry criteria of Sec. 2.2 of Terwisscha van Scheltinga et al. (2012).

Pure functions: :func:`read_depth` puts a DEM raster on a :class:`~rasterfield.grid.Grid` as a
depth grid ``H`` (> 0 in the sea, NaN = no constraint), :func:`hessian_criterion` is Eq. 1
(curvature of the sea bed, from the second differences of :func:`hessian`) and
:func:`wavelength_criterion` is Eq. 2 (gravity-wave resolution).
Both criteria return a length ``f`` in CRS units, to go through the ramp of Eq. 4-5 like every
other criterion; NaN means "no constraint" and ``inf`` saturates the ramp at ``size_max``.
"""

from __future__ import annotations

import logging
import math
import os

import numpy as np
import rasterio
from affine import Affine
from rasterio.enums import Resampling
from rasterio.errors import RasterioIOError
from rasterio.warp import reproject, transform_bounds
from rasterio.windows import Window, from_bounds
from scipy.ndimage import gaussian_filter

from rasterfield.grid import check_memory

log = logging.getLogger(__name__)

POSITIVE = ("down", "up")  # allowed values of [bathymetry] positive
# allowed values of [bathymetry] resampling: the rasterio Resampling methods GDAL's warper takes
RESAMPLING = ("nearest", "bilinear", "cubic", "cubic_spline", "lanczos", "average", "mode",
              "max", "min", "med", "q1", "q3", "sum", "rms")
VARIANTS = ("paper", "physical")

# Source pixels read beyond the grid's footprint, so that resampling kernels near the grid edge
# see real neighbours: lanczos, the widest GDAL kernel, reaches 3 source pixels.
_KERNEL_HALO = 3

# Peak bytes per source cell while reading: the band in its file dtype (up to 8 B), its mask
# (1 B) and the float32 copy handed to GDAL (4 B).
_READ_BYTES_PER_CELL = 13


def depth_of(config, grid):
    """The DEM of a config's ``[bathymetry]`` on ``grid``: ``(depth, report)`` as
    :func:`read_depth` gives them, logged."""
    b = config.bathymetry
    depth, report = read_depth(b["path"], grid, positive=b.get("positive", "down"),
                               resampling=b.get("resampling", "bilinear"),
                               min_depth=b.get("dry_depth", 0.0))
    log.info("depth from %s: %d wet, %d dry, %d nodata cells (dry and nodata: no constraint)",
             b["path"], report["wet"], report["dry"], report["nodata"])
    if not report["wet"]:
        report["warning"] = (f"{b['path']}: no wet cell on the grid (all dry or nodata): its "
                             "bathymetry fields constrain nothing; check [bathymetry] positive")
        log.warning("%s", report["warning"])
    return depth, report


def read_depth(path, grid, *, positive="down", resampling="bilinear", min_depth=0.0):
    """Read band 1 of a DEM raster onto ``grid`` as water depth.

    Parameters
    ----------
    path : str or os.PathLike
        Any raster GDAL reads (GeoTIFF, netCDF, ...), in any CRS; band 1 is used.
    grid : rasterfield.grid.Grid
        The grid to resample onto; depths stand for the cell centres.
    positive : {"down", "up"}
        ``"down"``: the values are depths, positive in the sea (``H = z``).
        ``"up"``: the values are elevations, negative in the sea (``H = -z``).
    resampling : str
        Name of a :class:`rasterio.enums.Resampling` method passed to
        :func:`rasterio.warp.reproject`. ``"bilinear"`` (default) is exact for planar sea beds
        and continuous. When the DEM is coarser than the grid, bilinear values are piecewise
        linear and their second differences (Eq. 1) vanish inside DEM cells and spike on their
        edges: use ``"cubic"``/``"cubic_spline"`` or the ``sigma`` of :func:`hessian_criterion`.
        Where the DEM is much finer than the grid, ``"average"`` avoids aliasing. Between
        CRSs, GDAL's approximate transformer places samples to within 1/8 of a DEM pixel.
    min_depth : float
        Cells with ``H <= min_depth`` (same unit as the DEM) are dry: land, or intertidal
        cells when a positive threshold is given. Default 0: every cell below the datum is sea.
        Not to be confused with the floor of :func:`wavelength_criterion`.

    Returns
    -------
    depth : numpy.ndarray of float32, shape ``grid.shape``
        ``H > min_depth`` in the sea, in the DEM's vertical unit; NaN on dry and nodata cells
        (no constraint).
    report : dict
        ``path``, ``cells`` (grid size), ``nodata`` (cells without a value: the DEM's nodata
        value or mask), ``dry`` (cells with ``H <= min_depth``) and ``wet`` (the rest).

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    ValueError
        A bad ``positive`` or ``resampling`` (not in :data:`POSITIVE`, :data:`RESAMPLING`), a
        file GDAL cannot open or read (truncated) or without a CRS, or a
        DEM that does not cover the grid (the message names the DEM, the grid bounds and the
        uncovered sides).
    """
    if positive not in POSITIVE:
        raise ValueError(f"[bathymetry] positive = {positive!r}: must be one of {list(POSITIVE)}")
    if resampling not in RESAMPLING:
        raise ValueError(f"[bathymetry] resampling = {resampling!r}: must be one of "
                         f"{list(RESAMPLING)}")
    method = Resampling[resampling]
    min_depth = _finite("min_depth", min_depth)
    try:
        src = rasterio.open(path)
    except RasterioIOError as exc:
        # GDAL's message does not always name the path, and a missing file deserves its own type.
        if not os.path.exists(path):
            raise FileNotFoundError(f"DEM {path} not found ({exc})") from None
        raise ValueError(f"DEM {path} is not a raster GDAL can read: {exc}") from None
    with src:
        if src.crs is None:
            raise ValueError(f"DEM {path} has no CRS; assign one (gdal_edit.py -a_srs ...)")
        window = _covering_window(src, grid, path)
        check_memory(window.width * window.height, _READ_BYTES_PER_CELL, f"reading DEM {path}")
        # A masked read honours every way a file marks missing values (nodata value, mask band,
        # alpha); GDAL then sees them as NaN.
        try:
            values = src.read(1, window=window, masked=True).astype(np.float32).filled(np.nan)
        except RasterioIOError as exc:
            raise ValueError(f"DEM {path}: its values cannot be read (a truncated or corrupt "
                             f"file?): {exc}") from None
        depth = np.full(grid.shape, np.nan, dtype=np.float32)
        # Built from the window's corner: rasterio's window_transform composes affines with
        # `*`, which affine 3 deprecates, and `@` is missing from older affine releases.
        t = src.transform
        x0, y0 = src.xy(window.row_off, window.col_off, offset="ul")
        window_transform = Affine(t.a, t.b, float(x0), t.d, t.e, float(y0))
        reproject(values, depth, src_transform=window_transform, src_crs=src.crs,
                  src_nodata=np.nan, dst_transform=grid.transform, dst_crs=grid.crs,
                  dst_nodata=np.nan, resampling=method)
    if positive == "up":
        np.negative(depth, out=depth)
    nodata = np.isnan(depth)
    dry = depth <= min_depth
    depth[dry] = np.nan
    report = {"path": str(path), "cells": grid.size, "nodata": int(nodata.sum()),
              "dry": int(dry.sum())}
    report["wet"] = report["cells"] - report["nodata"] - report["dry"]
    return depth, report


def _covering_window(src, grid, path) -> Window:
    """The window of ``src`` that holds the grid plus a kernel halo; ValueError if not covered.

    The grid's footprint is carried into the DEM's CRS, where the DEM is a rectangle, so the
    test is exact up to the densified edges. (Comparing the DEM's bounding box carried into the
    grid CRS would accept a rotated DEM footprint that leaves the grid's corners uncovered.)
    """
    if src.crs == grid.crs:
        left, bottom, right, top = grid.bounds
    else:
        left, bottom, right, top = transform_bounds(grid.crs, src.crs, *grid.bounds,
                                                    densify_pts=21)
    b = src.bounds
    dem_left, dem_right = sorted((b.left, b.right))
    dem_bottom, dem_top = sorted((b.bottom, b.top))
    # Transformed coordinates carry rounding; a millionth of a source pixel is not a gap.
    eps = 1e-6 * max(abs(r) for r in src.res)
    short = [side for side, uncovered in (("west", left < dem_left - eps),
                                          ("south", bottom < dem_bottom - eps),
                                          ("east", right > dem_right + eps),
                                          ("north", top > dem_top + eps)) if uncovered]
    if short:
        message = (f"DEM {path} does not cover the grid: the grid bounds {_fmt(grid.bounds)} "
                   f"({grid.crs.to_string()}) reach beyond the DEM to the {' and '.join(short)}; "
                   f"the DEM bounds are {_fmt((dem_left, dem_bottom, dem_right, dem_top))} "
                   f"({src.crs.to_string()})")
        if src.crs != grid.crs:
            dem_in_grid = transform_bounds(src.crs, grid.crs, *src.bounds, densify_pts=21)
            message += f", about {_fmt(dem_in_grid)} in the grid CRS"
        raise ValueError(message)
    fractional = from_bounds(left, bottom, right, top, transform=src.transform)
    col0 = max(0, math.floor(fractional.col_off) - _KERNEL_HALO)
    row0 = max(0, math.floor(fractional.row_off) - _KERNEL_HALO)
    col1 = min(src.width, math.ceil(fractional.col_off + fractional.width) + _KERNEL_HALO)
    row1 = min(src.height, math.ceil(fractional.row_off + fractional.height) + _KERNEL_HALO)
    return Window(col0, row0, col1 - col0, row1 - row0)


def _fmt(bounds) -> str:
    return "(" + ", ".join(f"{v:.6f}".rstrip("0").rstrip(".") for v in bounds) + ")"


def hessian(values, resolution):
    """Second derivatives of a grid by central differences, in CRS axes (x east, y north).

    Parameters
    ----------
    values : numpy.ndarray, shape (ny, nx), ny, nx >= 3
        Values at cell centres, row 0 north; NaN where unknown.
    resolution : float
        Cell size (CRS units).

    Returns
    -------
    hxx, hxy, hyy : numpy.ndarray of float64, shape (ny, nx)
        ``d2v/dx2``, ``d2v/dxdy``, ``d2v/dy2`` in units of ``values`` per CRS unit squared.
        NaN where the 3x3 stencil touches a NaN. The outermost rows and columns take the
        value of their nearest interior neighbour (exact for quadratics).
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 2 or min(v.shape) < 3:
        raise ValueError(f"values must be a 2-D grid of at least 3 x 3 cells, got shape {v.shape}")
    h2 = float(resolution) ** 2
    c = v[1:-1, 1:-1]
    hxx = (v[1:-1, 2:] - 2.0 * c + v[1:-1, :-2]) / h2
    hyy = (v[2:, 1:-1] - 2.0 * c + v[:-2, 1:-1]) / h2
    # Row index grows southwards, so d/dy = -d/drow / h: the mixed term changes sign.
    hxy = -(v[2:, 2:] - v[2:, :-2] - v[:-2, 2:] + v[:-2, :-2]) / (4.0 * h2)
    return tuple(np.pad(d, 1, mode="edge") for d in (hxx, hxy, hyy))


def hessian_criterion(depth, resolution, h_ref, *, sigma=0.0):
    """Eq. 1: ``f = 1 / sqrt(lambda_max)``, the curvature length scale of the sea bed.

    ``lambda_max`` is the largest absolute eigenvalue of the Hessian of ``H / H_ref``.
    ``H / H_ref`` is dimensionless, so its Hessian is in 1 / (CRS unit)^2 and ``f`` is a length
    in CRS units; the vertical unit of ``depth`` cancels against that of ``h_ref``.

    Parameters
    ----------
    depth : numpy.ndarray, shape (ny, nx), ny, nx >= 3
        ``H`` at cell centres, row 0 north (as :func:`read_depth` returns it); NaN = no data.
    resolution : float
        Cell size (CRS units, metres for UTM).
    h_ref : float
        Reference depth ``H_ref`` (> 0, the unit of ``depth``).
    sigma : float
        Standard deviation of a Gaussian smoothing of ``H`` before differencing (CRS units);
        0 (default) = none. Smoothing damps curvature at scales below ``sigma`` (DEM noise,
        the kinks of bilinear upsampling). It is normalised over the cells with data, so the
        coast does not drag depths towards zero.

    Returns
    -------
    f : numpy.ndarray of float32, shape (ny, nx)
        Length (CRS units). ``inf`` where the sea bed is flat (``lambda_max == 0``), so the
        ramp gives ``size_max``; NaN where the depth or one of its 8 neighbours is NaN (next to
        land or nodata the curvature is unknown; the coast-distance criterion governs there).
        Grid-edge cells take the second differences of their nearest interior neighbour.
    """
    resolution = _positive("resolution", resolution)
    h_ref = _positive("h_ref", h_ref)
    sigma = _finite("sigma", sigma)
    if sigma < 0:
        raise ValueError(f"sigma must be >= 0 (CRS units), got {sigma}")
    h = np.asarray(depth, dtype=np.float64)
    if sigma > 0:
        h = _smooth(h, sigma / resolution)
    # Differencing H before dividing by H_ref keeps exactly planar data exactly flat (inf).
    hxx, hxy, hyy = (d / h_ref for d in hessian(h, resolution))
    # Eigenvalues of the symmetric [[hxx, hxy], [hxy, hyy]] are mean +- radius; the largest in
    # magnitude is |mean| + radius.
    mean = 0.5 * (hxx + hyy)
    radius = np.hypot(0.5 * (hxx - hyy), hxy)
    lambda_max = np.abs(mean) + radius
    with np.errstate(divide="ignore"):  # flat sea bed: 1/0 = inf is the intended answer
        return (1.0 / np.sqrt(lambda_max)).astype(np.float32)


def _smooth(h, sigma_cells):
    """Gaussian smoothing normalised over finite cells (normalised convolution); NaN stays NaN."""
    finite = np.isfinite(h)
    weight = gaussian_filter(finite.astype(np.float64), sigma_cells, mode="nearest")
    total = gaussian_filter(np.where(finite, h, 0.0), sigma_cells, mode="nearest")
    out = np.full(h.shape, np.nan)
    np.divide(total, weight, out=out, where=finite)
    return out


def wavelength_criterion(depth, lambda_min, n, h_ref, *, variant="paper", min_depth=1.0):
    """Eq. 2: resolve a gravity wave of wavelength ``lambda_min`` (at depth ``H_ref``) by ``N``.

    ``variant="paper"``: Eq. 2 as printed, ``f = (lambda_min / N) * sqrt(H_ref / H)``; the size
    shrinks as the depth grows.

    ``variant="physical"``: ``f = (lambda_min / N) * sqrt(H / H_ref)``. A shallow-water wave of
    period ``T`` has wavelength ``T * sqrt(g H)``, which grows with depth; with
    ``T = lambda_min / sqrt(g H_ref)`` this is ``T * sqrt(g H) / N``, the wavelength function of
    OceanMesh2D. ``lambda_min`` is then the wavelength at depth ``H_ref``.

    Parameters
    ----------
    depth : numpy.ndarray
        ``H`` (> 0 in the sea); NaN = no constraint.
    lambda_min : float
        Wavelength (CRS units) at the reference depth.
    n : float
        Number of elements per wavelength ``N``.
    h_ref : float
        Reference depth ``H_ref`` (> 0, the unit of ``depth``).
    variant : {"paper", "physical"}
        Which form of Eq. 2, as above.
    min_depth : float
        Floor on ``H`` (> 0, the unit of ``depth``): ``H = max(H, min_depth)``. As ``H -> 0`` at
        the coast the paper form tends to ``inf`` and the physical form to 0, a size gmsh
        cannot use. Default 1.0 m: about the vertical uncertainty of coastal DEMs and less than
        most tidal ranges, so shallower depths carry no information Eq. 2 should act on.

    Returns
    -------
    f : numpy.ndarray of float32, shape of ``depth``
        Length (CRS units); NaN where ``depth`` is NaN.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
    lambda_min = _positive("lambda_min", lambda_min)
    n = _positive("n", n)
    h_ref = _positive("h_ref", h_ref)
    min_depth = _positive("min_depth", min_depth)
    h = np.maximum(np.asarray(depth, dtype=np.float64), min_depth)  # NaN passes through
    ratio = h_ref / h if variant == "paper" else h / h_ref
    return (lambda_min / n * np.sqrt(ratio)).astype(np.float32)


def _finite(name, value) -> float:
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {number}")
    return number


def _positive(name, value) -> float:
    number = _finite(name, value)
    if number <= 0:
        raise ValueError(f"{name} must be > 0, got {number}")
    return number
