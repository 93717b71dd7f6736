"""Straits within one landmass (issue 11): ``[sets.X] clip`` selects pieces of coastlines; the
piece and the rest of its coastline are different coastlines for the field's cut-off; checked
against the analytic width, the exact evaluator, and clear errors for bad clips."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import write_coast, write_config

from rasterfield.config import ConfigError, load_config
from rasterfield.exact import ExactField
from rasterfield.inputs import prepare
from rasterfield.pipeline import size_grid

CRS = "EPSG:32634"
RES = 50.0
N = 4
F_MAX = 600.0
# one polygon: land with a fjord 400 m wide (x in [-200, 200]) from y = -1000 to its head at
# y = 3000, opening south to the sea
LAND = shapely.difference(shapely.box(-6000, -1000, 6000, 8000),
                          shapely.box(-200, -1000, 200, 3000))
WEST = [-1000.0, -900.0, 0.0, 2900.0]
EAST = [0.0, -900.0, 1000.0, 2900.0]


def fjord_config(tmp_path, sets=None, fields=None, name="fjord.toml"):
    write_coast(tmp_path / "land.gpkg", [LAND], ["land"])
    sets = sets or {"west": {"clip": WEST}, "east": {"clip": EAST}}
    fields = fields or [{"name": "fjord", "criterion": "strait", "port": "west",
                         "starboard": "east", "n": N, "f_min": 0.0, "f_max": F_MAX,
                         "size_min": 0.0, "size_max": F_MAX}]
    grid = {"crs": CRS, "bounds": [-3000.0, -3000.0, 3000.0, 4000.0], "resolution": RES,
            "finest": RES}
    return write_config(tmp_path / name, grid, {"path": "land.gpkg", "id": "name"}, sets, fields)


def raster_and_exact(cfg_path):
    cfg = load_config(cfg_path)
    inputs = prepare(cfg)
    result = size_grid(cfg, keep_fields=True, inputs=inputs)
    crit = result.fields[0].criterion
    grid = inputs.grid
    xx, yy = np.meshgrid(grid.x, grid.y)
    pts = np.column_stack([xx.ravel(), yy.ravel()])
    exact = ExactField.from_inputs(inputs).criterion("fjord", pts).reshape(grid.shape)
    return crit, exact, xx, yy


def test_clipped_shores_of_one_polygon_give_the_fjord_width_and_match_the_exact_field(tmp_path):
    crit, exact, xx, yy = raster_and_exact(fjord_config(tmp_path))
    wet = ~shapely.contains_xy(LAND, xx, yy)
    bound = 2 * np.sqrt(0.5) * RES / N  # two half cell diagonals, per element across
    # inside the fjord, away from its mouth and head: w = d_P + d_S = 400 exactly
    inner = wet & (np.abs(xx) < 200) & (yy > -800) & (yy < 2700)
    assert inner.sum() > 100
    np.testing.assert_allclose(exact[inner], 400.0 / N, rtol=1e-9)
    assert np.abs(crit[inner] - 400.0 / N).max() <= bound + 1e-3
    # in the open sea the nearest coast is the rest of the polygon: cut off to f_max
    sea = wet & (yy < -1300)
    assert sea.sum() > 100
    assert (exact[sea] == F_MAX).all() and (crit[sea] == F_MAX).all()
    # everywhere both are below f_max, the raster is within its bound of the exact field
    both = (crit < F_MAX) & (exact < F_MAX) & wet
    assert np.abs(crit[both] - exact[both]).max() <= bound + 1e-3
    # and they disagree on the cut-off only within a cell or two of where it switches
    differ = ((crit < F_MAX) != (exact < F_MAX)) & wet
    assert differ.sum() <= 0.02 * (exact < F_MAX).sum()


def test_a_clip_polygon_file_gives_what_the_same_box_gives(tmp_path):
    write_coast(tmp_path / "west.gpkg", [shapely.box(*WEST)], ["w"])
    write_coast(tmp_path / "east.gpkg", [shapely.box(*EAST)], ["e"])
    by_file = raster_and_exact(fjord_config(
        tmp_path, {"west": {"clip": "west.gpkg"}, "east": {"clip": "east.gpkg"}},
        name="files.toml"))
    by_box = raster_and_exact(fjord_config(tmp_path))
    np.testing.assert_array_equal(by_file[0], by_box[0])
    np.testing.assert_array_equal(by_file[1], by_box[1])


def test_without_clip_one_polygon_cannot_be_both_shores(tmp_path):
    with pytest.raises(ConfigError, match="disjoint"):
        prepare(load_config(fjord_config(
            tmp_path, {"west": {"ids": ["land"]}, "east": {"ids": ["land"]}})))


@pytest.mark.parametrize("sets, match", [
    ({"west": {"clip": [0, 1, 2]}, "east": {"clip": EAST}}, r"clip must be \[xmin"),
    ({"west": {"clip": [5, 0, 1, 2]}, "east": {"clip": EAST}}, "xmin .* must be smaller"),
    ({"west": {"clip": "nowhere.gpkg"}, "east": {"clip": EAST}}, "no such polygon file"),
    ({"west": {"clip": 7}, "east": {"clip": EAST}}, "clip must be a box"),
    ({"west": {"ids": ["land"], "within": WEST}, "east": {"clip": EAST}}, "exactly one of"),
])
def test_bad_clip_values_are_clear_errors_naming_the_set(tmp_path, sets, match):
    with pytest.raises(ConfigError, match=r"\[sets\.west\].*" + match):
        load_config(fjord_config(tmp_path, sets))


def test_clip_holding_no_part_of_the_coastline_is_refused(tmp_path):
    sets = {"west": {"ids": ["land"], "clip": [-100.0, -500.0, 100.0, 500.0]},
            "east": {"clip": EAST}}
    with pytest.raises(ConfigError, match=r"\[sets\.west\]: clip holds no part"):
        prepare(load_config(fjord_config(tmp_path, sets)))


def test_overlapping_clips_of_one_coastline_break_eq_11(tmp_path):
    sets = {"west": {"clip": WEST}, "east": {"clip": [-500.0, -900.0, 1000.0, 2900.0]}}
    with pytest.raises(ConfigError, match="share a stretch of coastline 'land'.*Eq. 11"):
        prepare(load_config(fjord_config(tmp_path, sets)))


def test_group_sets_refuse_clip(tmp_path):
    fields = [{"name": "g", "criterion": "group", "set": "west", "n": 3, "f_min": 0.0,
               "f_max": 500.0, "size_min": 10.0, "size_max": 500.0}]
    with pytest.raises(ConfigError, match="field 'g'.*clipped set.*whole coastlines"):
        load_config(fjord_config(tmp_path, fields=fields))
