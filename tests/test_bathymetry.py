"""Bathymetry criteria (Sec. 2.2) against analytic sea beds written as GeoTIFF DEMs."""

import warnings

import numpy as np
import pytest
import rasterio
import rasterio.shutil
from affine import Affine
from rasterio.transform import from_origin
from rasterio.warp import transform

from rasterfield.bathymetry import (RESAMPLING, hessian, hessian_criterion, read_depth,
                                    wavelength_criterion)
from rasterfield.grid import Grid

UTM = "EPSG:32634"
RES = 100.0
NY, NX = 40, 50
GRID = Grid.from_bounds((500_000, 4_500_000, 500_000 + NX * RES, 4_500_000 + NY * RES), RES, UTM)


def centred_xy(grid=GRID):
    """Cell-centre coordinates relative to the grid centre (m), y north, shape grid.shape."""
    x = grid.x - grid.x.mean()
    y = grid.y - grid.y.mean()
    return np.meshgrid(x, y)


def write_dem(path, values, transform=GRID.transform, crs=UTM, nodata=None):
    values = np.asarray(values, dtype=np.float32)
    with rasterio.open(path, "w", driver="GTiff", width=values.shape[1], height=values.shape[0],
                       count=1, dtype="float32", crs=crs, transform=transform,
                       nodata=nodata) as dst:
        dst.write(values, 1)
    return path


def read_on_grid(tmp_path, values, **kwargs):
    depth, report = read_depth(write_dem(tmp_path / "dem.tif", values), GRID, **kwargs)
    return depth, report


def largest_abs_eigenvalue(a, b, c):
    """Of [[a, c], [c, b]], in closed form: (a + b) / 2 +- hypot((a - b) / 2, c)."""
    mean, radius = (a + b) / 2, np.hypot((a - b) / 2, c)
    return max(abs(mean + radius), abs(mean - radius))


def test_paraboloid_hessian_length_is_inverse_sqrt_of_largest_curvature(tmp_path):
    a, b, h0, h_ref = 4e-5, -1e-5, 200.0, 50.0
    x, y = centred_xy()
    depth, _ = read_on_grid(tmp_path, h0 + (a * x**2 + b * y**2) / 2)
    f = hessian_criterion(depth, RES, h_ref)
    assert f.dtype == np.float32 and f.shape == GRID.shape
    # Quadratics are exact for central differences, edges included.
    np.testing.assert_allclose(f, 1 / np.sqrt(max(abs(a), abs(b)) / h_ref), rtol=1e-3)


@pytest.mark.parametrize("a, b, c", [(3e-5, 1e-5, 2e-5),     # rotated bowl
                                     (-3e-5, -2e-5, 1e-5),   # rotated dome: negative eigenvalues
                                     (0.0, 0.0, 2e-5)])      # pure saddle: eigenvalues +-c
def test_rotated_paraboloid_with_mixed_term_gives_closed_form_eigenvalue(tmp_path, a, b, c):
    h0, h_ref = 300.0, 80.0
    x, y = centred_xy()
    depth, _ = read_on_grid(tmp_path, h0 + c * x * y + (a * x**2 + b * y**2) / 2)
    f = hessian_criterion(depth, RES, h_ref)
    expected = 1 / np.sqrt(largest_abs_eigenvalue(a, b, c) / h_ref)
    np.testing.assert_allclose(f, expected, rtol=2e-3)


def test_mixed_derivative_is_taken_with_y_pointing_north():
    c = 3e-4
    x, y = centred_xy()
    hxx, hxy, hyy = hessian(c * x * y, RES)
    # Row order runs south; a row-based d/dy would give -c.
    np.testing.assert_allclose(hxy, c, rtol=1e-9)
    np.testing.assert_allclose(hxx, 0, atol=1e-12)
    np.testing.assert_allclose(hyy, 0, atol=1e-12)


def test_linear_slope_gives_infinite_length_without_warnings(tmp_path):
    rows, cols = np.indices(GRID.shape)
    # Steps of 0.5 m and 0.25 m per cell are exact in float32, so second differences are 0.
    depth, _ = read_on_grid(tmp_path, 100.0 + 0.5 * cols + 0.25 * rows)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = hessian_criterion(depth, RES, 50.0)
    assert np.all(np.isposinf(f))


def test_nan_depth_leaves_its_stencil_unconstrained():
    x, y = centred_xy()
    depth = 200.0 + (4e-5 * x**2) / 2
    depth[10, 20] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f = hessian_criterion(depth, RES, 50.0)
    assert np.all(np.isnan(f[9:12, 19:22]))
    assert np.isnan(f).sum() == 9
    np.testing.assert_allclose(f[~np.isnan(f)], 1 / np.sqrt(4e-5 / 50.0), rtol=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        smoothed = hessian_criterion(depth, RES, 50.0, sigma=200.0)
    np.testing.assert_array_equal(np.isnan(smoothed), np.isnan(f))  # smoothing spreads no NaN


def test_smoothing_keeps_quadratic_curvature_and_damps_short_waves_by_gaussian_factor():
    sigma = 300.0  # m, three cells: checks that sigma is in CRS units, not cells
    x, y = centred_xy()
    bowl = 200.0 + (4e-5 * x**2 + 1e-5 * y**2) / 2
    f = hessian_criterion(bowl, RES, 50.0, sigma=sigma)
    inner = (slice(13, -13), slice(13, -13))  # beyond the 4-sigma kernel of mode="nearest" edges
    np.testing.assert_allclose(f[inner], 1 / np.sqrt(4e-5 / 50.0), rtol=1e-6)

    amplitude, wavelength = 5.0, 2000.0
    k = 2 * np.pi / wavelength
    wave = 200.0 + amplitude * np.cos(k * x)
    f = hessian_criterion(wave, RES, 1.0, sigma=sigma)
    # Peak of the discrete second difference of A cos(kx), times the Gaussian transfer function.
    peak = amplitude * (2 - 2 * np.cos(k * RES)) / RES**2 * np.exp(-(k * sigma) ** 2 / 2)
    np.testing.assert_allclose(np.nanmin(f[inner]), 1 / np.sqrt(peak), rtol=1e-2)


def test_shelf_wavelength_follows_closed_form_for_both_variants(tmp_path):
    h0, s = 20.0, 0.02  # depth 20 m at the western edge, sloping down 2 m per km eastwards
    x = GRID.x - GRID.xmin
    shelf = np.broadcast_to(h0 + s * x, GRID.shape)
    depth, _ = read_on_grid(tmp_path, shelf)
    lambda_min, n, h_ref = 50_000.0, 20.0, 100.0
    paper = wavelength_criterion(depth, lambda_min, n, h_ref)
    physical = wavelength_criterion(depth, lambda_min, n, h_ref, variant="physical")
    assert paper.dtype == physical.dtype == np.float32
    np.testing.assert_allclose(paper, lambda_min / n * np.sqrt(h_ref / shelf), rtol=1e-6)
    np.testing.assert_allclose(physical, lambda_min / n * np.sqrt(shelf / h_ref), rtol=1e-6)
    # The physical form is T sqrt(g H) / N for the period T of the wave lambda_min at H_ref.
    g = 9.81
    period = lambda_min / np.sqrt(g * h_ref)
    np.testing.assert_allclose(physical, period * np.sqrt(g * shelf) / n, rtol=1e-6)


def test_wavelength_floors_shallow_depth_and_passes_nan():
    depth = np.array([np.nan, 0.25, 1.0, 4.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paper = wavelength_criterion(depth, 1000.0, 10.0, 4.0)
        physical = wavelength_criterion(depth, 1000.0, 10.0, 4.0, variant="physical", min_depth=0.5)
    np.testing.assert_allclose(paper, [np.nan, 200.0, 200.0, 100.0])
    np.testing.assert_allclose(physical, [np.nan, 100 * np.sqrt(0.5 / 4), 50.0, 100.0])


def test_elevation_dem_gives_same_depth_as_depth_dem_and_counts_land(tmp_path):
    x, _ = centred_xy()
    sea_depth = 0.01 * x + 3.3  # land (negative depth) in the west; 3.3 m keeps cells off 0
    down, down_report = read_depth(write_dem(tmp_path / "depth.tif", sea_depth), GRID)
    up, up_report = read_depth(write_dem(tmp_path / "elev.tif", -sea_depth), GRID, positive="up")
    np.testing.assert_array_equal(up, down)
    land = sea_depth <= 0
    assert np.all(np.isnan(up[land]))
    np.testing.assert_allclose(up[~land], sea_depth[~land], rtol=1e-6)
    assert up_report["dry"] == down_report["dry"] == land.sum() > 0
    assert up_report["nodata"] == 0
    assert up_report["wet"] == GRID.size - land.sum()


def test_dry_threshold_drops_shallow_cells(tmp_path):
    x, _ = centred_xy()
    sea_depth = 0.01 * x + 3.3
    depth, report = read_on_grid(tmp_path, sea_depth, min_depth=2.0)
    assert report["dry"] == (sea_depth <= 2.0).sum()
    assert np.nanmin(depth) > 2.0


def test_nodata_cells_become_nan_and_are_counted(tmp_path):
    values = np.full(GRID.shape, 50.0)
    values[5:9, 10:13] = -9999.0
    values[30, 40] = -9999.0
    path = write_dem(tmp_path / "holes.tif", values, nodata=-9999.0)
    depth, report = read_depth(path, GRID)
    holes = values == -9999.0
    assert np.all(np.isnan(depth[holes]))
    np.testing.assert_array_equal(depth[~holes], 50.0)
    assert report == {"path": str(path), "cells": GRID.size, "nodata": holes.sum(), "dry": 0,
                      "wet": GRID.size - holes.sum()}


def test_dem_larger_than_grid_is_read_in_place(tmp_path):
    wide = GRID.padded(20)  # the read window starts 17 cells in: offsets must line up

    def ramp(grid):  # 0.5 m per column east, 0.25 m per row south of the wide grid's corner
        x, y = np.meshgrid(grid.x, grid.y)
        return 100.0 + 0.5 * (x - wide.xmin) / RES - 0.25 * (y - wide.ymax) / RES

    dem = write_dem(tmp_path / "wide.tif", ramp(wide), transform=wide.transform)
    depth, _ = read_depth(dem, GRID)
    np.testing.assert_array_equal(depth, ramp(GRID))


def test_geographic_dem_is_reprojected_onto_utm_grid(tmp_path):
    grid = Grid.from_bounds((480_000, 4_500_000, 520_000, 4_540_000), 1000.0, UTM)

    def planar(x, y):  # a sea bed that is planar in the grid CRS
        return 100.0 + 1e-3 * (x - 480_000) + 2e-3 * (y - 4_500_000)

    step = 0.005  # degrees, about 0.4-0.55 km: finer than the grid
    west, south, east, north = 20.70, 40.60, 21.30, 41.05  # grid footprint with a margin
    ny, nx = round((north - south) / step), round((east - west) / step)
    lon = west + (np.arange(nx) + 0.5) * step
    lat = north - (np.arange(ny) + 0.5) * step
    lon, lat = np.meshgrid(lon, lat)
    xs, ys = transform("EPSG:4326", UTM, lon.ravel(), lat.ravel())
    values = planar(np.array(xs), np.array(ys)).reshape(lon.shape)
    dem = write_dem(tmp_path / "geo.tif", values,
                    transform=Affine(step, 0, west, 0, -step, north), crs="EPSG:4326")

    depth, report = read_depth(dem, grid)
    gx, gy = np.meshgrid(grid.x, grid.y)
    assert report["nodata"] == 0
    # Bilinear interpolation itself is off by ~6e-6 m here (the map's curvature over one DEM
    # cell); the bound is GDAL's approximate transformer, which places samples to within 1/8
    # of a DEM pixel along each axis: |grad H| * (pixel diagonal in m) / 8 = 0.19 m.
    # Measured: 0.14 m, against a 120 m range.
    metres_per_degree = 111_320.0
    diagonal = step * metres_per_degree * np.hypot(np.cos(np.radians(40.6)), 1.0)
    bound = np.hypot(1e-3, 2e-3) * diagonal / 8
    np.testing.assert_allclose(depth, planar(gx, gy), atol=bound)


def test_dem_not_covering_grid_names_path_and_bounds(tmp_path):
    short = write_dem(tmp_path / "short.tif", np.full((NY, NX - 5), 50.0))
    with pytest.raises(ValueError) as err:
        read_depth(short, GRID)
    message = str(err.value)
    assert str(short) in message
    assert "to the east;" in message
    assert "grid bounds (500000, 4500000, 505000, 4504000)" in message
    assert "DEM bounds are (500000, 4500000, 504500, 4504000)" in message


def test_netcdf_dem_is_read_like_geotiff(tmp_path):
    values = np.full(GRID.shape, 25.0)
    values[0, :3] = -1.0
    tif = write_dem(tmp_path / "dem.tif", values, nodata=-1.0)
    nc = tmp_path / "dem.nc"
    rasterio.shutil.copy(tif, nc, driver="netCDF")  # the netCDF driver writes by copy only
    depth, report = read_depth(nc, GRID)
    assert report["nodata"] == 3
    np.testing.assert_array_equal(depth[values > 0], 25.0)


def test_dem_without_crs_is_refused(tmp_path):
    path = write_dem(tmp_path / "bare.tif", np.full(GRID.shape, 50.0), crs=None)
    with pytest.raises(ValueError, match="has no CRS"):
        read_depth(path, GRID)


def test_missing_file_names_path(tmp_path):
    missing = tmp_path / "nowhere.tif"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        read_depth(missing, GRID)


@pytest.mark.parametrize("kwargs, word", [
    ({"positive": "upward"}, r"\[bathymetry\] positive = 'upward': must be one of \['down', 'up'\]"),
    ({"resampling": "bicubic"}, (r"\[bathymetry\] resampling = 'bicubic': must be one of "
                                 r"\['nearest', 'bilinear', 'cubic'")),
    ({"resampling": "gauss"}, r"resampling = 'gauss': must be one of"),
                                          ({"min_depth": "shallow"}, "min_depth")])
def test_bad_options_are_named(tmp_path, kwargs, word):
    with pytest.raises(ValueError, match=word):
        read_depth(tmp_path / "never-opened.tif", GRID, **kwargs)


def test_bad_variant_and_parameters_are_named():
    with pytest.raises(ValueError, match="'wave'"):
        wavelength_criterion(np.ones(3), 1.0, 1.0, 1.0, variant="wave")
    with pytest.raises(ValueError, match="min_depth"):
        wavelength_criterion(np.ones(3), 1.0, 1.0, 1.0, min_depth=0.0)
    with pytest.raises(ValueError, match="h_ref"):
        hessian_criterion(np.ones((3, 3)), 1.0, -1.0)


def test_allowed_resampling_values_all_work_with_the_warper(tmp_path):
    path = write_dem(tmp_path / "flat.tif", np.full(GRID.shape, 50.0))
    for method in RESAMPLING:
        depth, _ = read_depth(path, GRID, resampling=method)
        assert np.nanmax(np.abs(depth - 50.0)) < 1e-3, method


def test_truncated_dem_names_the_file(tmp_path):
    x, _ = centred_xy()
    path = write_dem(tmp_path / "cut.tif", 50.0 + x * 1e-3)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match=rf"DEM {path}: its values cannot be read \(a truncated"):
        read_depth(path, GRID)


def test_a_dem_with_no_wet_cell_is_a_warning_in_the_report(tmp_path):
    from rasterfield.bathymetry import depth_of
    from rasterfield.config import load_config
    from rasterfield.grid import Grid

    grid = Grid.from_bounds((0, 0, 1000, 1000), 100.0, "EPSG:32634")
    dem = tmp_path / "dry.tif"
    with rasterio.open(dem, "w", driver="GTiff", width=12, height=12, count=1, dtype="float32",
                       crs="EPSG:32634", transform=from_origin(-100, 1100, 100, 100)) as d:
        d.write(np.full((1, 12, 12), -5.0, np.float32))  # depths <= 0: all dry
    (tmp_path / "c.toml").write_text(
        '[grid]\ncrs = "EPSG:32634"\nbounds = [0, 0, 1000, 1000]\nresolution = 100.0\n'
        f'[bathymetry]\npath = "{dem.name}"\n'
        '[[fields]]\nname = "w"\ncriterion = "wavelength"\nlambda_min = 1000.0\nn = 10\n'
        'h_ref = 10.0\nf_min = 0.0\nf_max = 100.0\nsize_min = 10.0\nsize_max = 100.0\n')
    _, report = depth_of(load_config(tmp_path / "c.toml"), grid)
    assert report["wet"] == 0 and "no wet cell" in report["warning"]
