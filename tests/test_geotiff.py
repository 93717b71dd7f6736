"""GeoTIFF writer: read back with rasterio; overviews against a brute-force block minimum; a land
mask against analytic geometry; a full disk on a 1 MiB tmpfs."""

import errno
import subprocess

import numpy as np
import pytest
import rasterio
import shapely

from rasterfield.coastlines import Coastlines
from rasterfield.grid import Grid
from rasterfield.io.geotiff import read_geotiff, write_geotiff
from rasterfield.io.pos import write_pos
from rasterfield.io.structured import write_structured
from rasterfield.rasterize import land_mask


def _grid(ny, nx, res=10.0):
    return Grid(500_000.0, 4_200_000.0, res, (ny, nx), "EPSG:32634")


def _disc_coastlines(cx, cy, r):
    disc = shapely.Point(cx, cy).buffer(r, quad_segs=256)
    return Coastlines(["disc"], np.array([disc.exterior], dtype=object),
                      np.array([disc], dtype=object))


def test_land_mask_holds_the_cells_whose_centre_is_inside_the_polygon():
    grid = _grid(120, 150)
    cx, cy, r = grid.xmin + 700.0, grid.ymax - 500.0, 333.0
    land = land_mask(_disc_coastlines(cx, cy, r), grid)
    dist = np.hypot(grid.x[None, :] - cx, grid.y[:, None] - cy)
    # the 256-segment polygon lies within 0.01 m of the circle
    clear = np.abs(dist - r) > 0.05
    assert land.dtype == bool and land.shape == grid.shape
    np.testing.assert_array_equal(land[clear], (dist < r)[clear])
    assert land.sum() > 3000


def test_geotiff_keeps_values_and_writes_mask_units_and_description(tmp_path):
    grid = _grid(300, 280)
    rng = np.random.default_rng(1)
    values = rng.uniform(10, 1000, grid.shape).astype(np.float32)
    values[5, 7] = np.inf
    land = np.zeros(grid.shape, bool)
    land[100:160, 40:200] = True
    write_geotiff(tmp_path / "size.tif", values, grid, "size", land=land)
    with rasterio.open(tmp_path / "size.tif") as src:
        np.testing.assert_array_equal(src.read(1), values)  # values under land kept
        np.testing.assert_array_equal(src.read_masks(1), np.where(land, 0, 255))
        assert src.mask_flag_enums[0] == [rasterio.enums.MaskFlags.per_dataset]
        assert src.tags(1)["units"] == "metre"
        assert src.units == ("metre",)
        assert src.descriptions == ("size (metre)",)
        assert src.overviews(1) == []  # small grid: none
        assert src.profile["tiled"] and src.profile["blockxsize"] == 256
        assert src.crs == grid.crs and src.transform == grid.transform
    back, g = read_geotiff(tmp_path / "size.tif")
    np.testing.assert_array_equal(back, values)
    assert g.shape == grid.shape and g.resolution == grid.resolution
    assert [p.name for p in tmp_path.iterdir()] == ["size.tif"]


def test_geotiff_without_land_has_no_mask_and_takes_given_units(tmp_path):
    grid = _grid(40, 50)
    write_geotiff(tmp_path / "c.tif", np.ones(grid.shape), grid, "criterion strait", units="km")
    with rasterio.open(tmp_path / "c.tif") as src:
        assert src.mask_flag_enums[0] == [rasterio.enums.MaskFlags.all_valid]
        assert src.tags(1)["units"] == "km" and src.descriptions == ("criterion strait (km)",)


def test_overviews_hold_the_minimum_of_sea_cells_of_each_block(tmp_path):
    grid = _grid(530, 611)
    rng = np.random.default_rng(2)
    values = rng.uniform(50, 500, grid.shape).astype(np.float32)
    values[200:202, :] = 1.0  # a strait two cells wide: must survive every overview
    land = np.zeros(grid.shape, bool)
    land[300:420, 100:500] = True
    values[land] = 0.5  # smaller than any sea value: a plain minimum would show it
    write_geotiff(tmp_path / "size.tif", values, grid, "size", land=land, overviews_above=256)
    with rasterio.open(tmp_path / "size.tif") as src:
        factors = src.overviews(1)
    # 611 -> 306 -> 153 cells: the coarsest fits one 256-cell tile
    assert factors == [2, 4]
    for level, f in enumerate(factors):
        with rasterio.open(tmp_path / "size.tif", overview_level=level) as ov:
            low, low_mask = ov.read(1), ov.read_masks(1)
        ny, nx = -(-grid.ny // f), -(-grid.nx // f)
        assert low.shape == (ny, nx)
        expect = np.empty((ny, nx), np.float32)
        expect_mask = np.empty((ny, nx), np.uint8)
        for i in range(ny):
            for j in range(nx):
                block = values[i * f:(i + 1) * f, j * f:(j + 1) * f]
                sea = ~land[i * f:(i + 1) * f, j * f:(j + 1) * f]
                expect[i, j] = block[sea].min() if sea.any() else block.min()
                expect_mask[i, j] = 255 if sea.any() else 0
        np.testing.assert_array_equal(low, expect)
        np.testing.assert_array_equal(low_mask, expect_mask)
        assert (low[200 // f] == 1.0).all()
    back, _ = read_geotiff(tmp_path / "size.tif")
    np.testing.assert_array_equal(back, values)


def test_geotiff_refuses_a_land_mask_of_the_wrong_shape(tmp_path):
    grid = _grid(10, 12)
    with pytest.raises(ValueError, match=r"land mask of shape \(12, 10\)"):
        write_geotiff(tmp_path / "x.tif", np.ones(grid.shape), grid, land=np.zeros((12, 10), bool))
    assert not any(tmp_path.iterdir())


@pytest.fixture
def full_disk(tmp_path):
    """A 1 MiB tmpfs (needs root); the test is skipped when it cannot be mounted."""
    where = tmp_path / "tiny"
    where.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(where)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a 1 MiB tmpfs: {done.stderr.strip() or done.returncode}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=True)


def _incompressible(shape):
    return np.random.default_rng(3).uniform(1, 2, shape)


@pytest.mark.parametrize("writer", ["geotiff", "structured", "pos"])
def test_a_full_disk_gives_one_no_space_error_naming_the_file_and_leaves_nothing(full_disk,
                                                                                 writer):
    # 1200^2 cells: two row blocks of the GeoTIFF writer, ~5.8 MB compressed, for 1 MiB of room
    grid = _grid(1200, 1200) if writer == "geotiff" else _grid(500, 500)
    values = _incompressible(grid.shape)
    target = full_disk / f"size.{writer}"
    with pytest.raises(OSError, match="no space left on device") as info:
        if writer == "geotiff":
            write_geotiff(target, values, grid, "size")
        elif writer == "structured":
            write_structured(target, values, grid)
        else:
            write_pos(target, values, grid, adaptive=False)
    assert info.value.errno == errno.ENOSPC
    assert str(target) in str(info.value)
    assert list(full_disk.iterdir()) == []
