"""Bad input gets a clear error naming the file, key or value at fault."""

import numpy as np
import pytest
import shapely

from rasterfield.inputs import prepare
from rasterfield.pipeline import size_grid
from rasterfield.coastlines import CoastlineError
from rasterfield.config import ConfigError, load_config
from rasterfield.grid import GridError

from conftest import write_coast, write_config

GRID = {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 5000.0, 4000.0], "resolution": 100.0}
RAMP = {"f_min": 0.0, "f_max": 500.0, "size_min": 50.0, "size_max": 500.0}
PROX = {"name": "coast", "criterion": "proximity", **RAMP}


@pytest.fixture
def coast(tmp_path):
    return write_coast(tmp_path / "coast.gpkg",
                       [shapely.LineString([(0, 1000), (5000, 1000)]),
                        shapely.Point(2500, 3000).buffer(300)], ["main", "isle"])


def cfg(tmp_path, grid=GRID, sets=None, fields=(PROX,), coastlines=None, extra=""):
    return write_config(tmp_path / "c.toml", grid,
                        coastlines or {"path": "coast.gpkg", "id": "name"}, sets, fields,
                        extra=extra)


def test_missing_config_file_is_named(tmp_path):
    with pytest.raises(ConfigError, match="not found.*nope.toml"):
        load_config(tmp_path / "nope.toml")


def test_toml_syntax_error_names_the_file(tmp_path):
    (tmp_path / "bad.toml").write_text("[grid\n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_config(tmp_path / "bad.toml")


def test_missing_coastline_file_is_named(tmp_path):
    c = load_config(cfg(tmp_path, coastlines={"path": "missing.geojson"}))
    with pytest.raises(CoastlineError, match="not found.*missing.geojson"):
        prepare(c)


def test_unknown_field_key_is_named(tmp_path, coast):
    with pytest.raises(ConfigError, match=r"'coast'.*unknown key\(s\) \['f_maxx'\]"):
        load_config(cfg(tmp_path, fields=[{**PROX, "f_maxx": 3}]))


def test_unknown_top_level_and_grid_keys_are_named(tmp_path, coast):
    with pytest.raises(ConfigError, match=r"\[grid\]: unknown key\(s\) \['resolutoin'\]"):
        load_config(cfg(tmp_path, grid={**GRID, "resolutoin": 3}))
    with pytest.raises(ConfigError, match=r"top level: unknown key\(s\) \['extra'\]"):
        load_config(cfg(tmp_path, extra="\n[extra]\na = 1\n"))


def test_unknown_set_is_named(tmp_path, coast):
    f = {"name": "g", "criterion": "group", "set": "nosuch", "n": 3, **RAMP}
    with pytest.raises(ConfigError, match=r"set = 'nosuch' is not a set"):
        load_config(cfg(tmp_path, fields=[f]))


def test_unknown_criterion_and_missing_key_are_named(tmp_path, coast):
    with pytest.raises(ConfigError, match="criterion must be one of"):
        load_config(cfg(tmp_path, fields=[{**PROX, "criterion": "curvature"}]))
    f = {"name": "g", "criterion": "group", "set": "s", **RAMP}
    with pytest.raises(ConfigError, match="missing key 'n'"):
        load_config(cfg(tmp_path, sets={"s": {"ids": ["isle"]}}, fields=[f]))


def test_set_ids_not_in_the_file_are_named(tmp_path, coast):
    c = load_config(cfg(tmp_path, sets={"s": {"ids": ["main", "atlantis"]}}))
    with pytest.raises(ConfigError, match=r"\[sets.s\]: ids not in .*coast.gpkg: \['atlantis'\]"):
        prepare(c)


def test_empty_set_is_an_error(tmp_path, coast):
    c = load_config(cfg(tmp_path, sets={"s": {"within": [9000.0, 9000.0, 9500.0, 9500.0]}}))
    with pytest.raises(ConfigError, match=r"\[sets.s\]: no coastline intersects"):
        prepare(c)


def test_set_entirely_outside_the_grid_is_an_error(tmp_path):
    write_coast(tmp_path / "coast.gpkg", [shapely.LineString([(0, 1000), (5000, 1000)]),
                                          shapely.LineString([(90000, 0), (95000, 0)])],
                ["main", "far"])
    c = load_config(cfg(tmp_path, sets={"s": {"ids": ["far"]}}))
    with pytest.raises(ConfigError, match=r"\[sets.s\]: all of its 1 coastline"):
        prepare(c)


def test_non_projected_crs_is_refused(tmp_path, coast):
    c = load_config(cfg(tmp_path, grid={**GRID, "crs": "EPSG:4326"}))
    with pytest.raises(GridError, match="not projected"):
        prepare(c)


def test_bounds_with_xmin_not_below_xmax_are_refused(tmp_path, coast):
    with pytest.raises(ConfigError, match=r"xmin \(5000.0\) must be smaller than xmax"):
        load_config(cfg(tmp_path, grid={**GRID, "bounds": [5000, 0, 5000, 4000]}))


@pytest.mark.parametrize("res", [0, -10])
def test_resolution_not_positive_is_refused(tmp_path, coast, res):
    with pytest.raises(ConfigError, match=r"\[grid\]: resolution must be > 0"):
        load_config(cfg(tmp_path, grid={**GRID, "resolution": res}))


def test_grid_too_large_is_refused_with_an_estimate_before_allocating(tmp_path, coast):
    huge = {**GRID, "bounds": [0.0, 0.0, 4e7, 4e7], "resolution": 10.0}
    c = load_config(cfg(tmp_path, grid=huge))
    with pytest.raises(GridError, match=r"cells need about [\d.]+ GiB"):
        prepare(c)


def test_nan_in_geometry_names_the_feature(tmp_path):
    write_coast(tmp_path / "coast.gpkg", [shapely.LineString([(0, 1000), (5000, 1000)]),
                                          shapely.LineString([(0, 0), (np.nan, 5)])],
                ["good", "broken"])
    with pytest.raises(CoastlineError, match=r"NaN or infinite coordinates.*\['broken'\]"):
        prepare(load_config(cfg(tmp_path)))


def test_unknown_id_attribute_lists_the_attributes(tmp_path, coast):
    c = load_config(cfg(tmp_path, coastlines={"path": "coast.gpkg", "id": "nom"}))
    with pytest.raises(CoastlineError, match=r"id = 'nom' is not an attribute.*\['name'\]"):
        prepare(c)


def test_skipped_coastlines_are_counted_by_reason(tmp_path):
    write_coast(tmp_path / "coast.gpkg",
                [shapely.LineString([(0, 1000), (5000, 1000)]), shapely.LineString(),
                 shapely.Point(100, 100), shapely.LineString([(9e5, 0), (9.1e5, 0)])],
                ["main", "empty", "point", "far"])
    inputs = prepare(load_config(cfg(tmp_path)))
    assert inputs.coastlines.ids == ["main"]
    assert inputs.skipped == {"empty geometry": 1, "not a line or polygon": 1,
                              "outside the grid and its halo": 1}


def test_coastline_just_outside_the_grid_shapes_distances_inside(tmp_path):
    write_coast(tmp_path / "coast.gpkg", [shapely.LineString([(-5000, -250), (10000, -250)])],
                ["outside"])
    result = size_grid(load_config(cfg(tmp_path)), keep_fields=True)
    d = result.fields[0].criterion
    # the southern row of cell centres lies at y = 50, 300 from the coast
    np.testing.assert_allclose(d[-1], 300.0, atol=1e-3)


def test_land_holding_the_whole_grid_is_kept_as_land(tmp_path):
    write_coast(tmp_path / "coast.gpkg", [shapely.box(-1e5, -1e5, 1e5, 1e5),
                                          shapely.LineString([(0, 1000), (5000, 1000)])],
                ["continent", "line"])
    inputs = prepare(load_config(cfg(tmp_path, grid={**GRID, "halo": 0.0})))
    assert inputs.coastlines.ids == ["continent", "line"]
    assert "outside the grid and its halo" not in inputs.skipped


def test_a_binary_config_is_named(tmp_path):
    (tmp_path / "c.toml").write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe")
    with pytest.raises(ConfigError, match=r"c.toml: not a text file"):
        load_config(tmp_path / "c.toml")


@pytest.mark.parametrize("grid, match", [
    ({**GRID, "resolution": 1e-300}, None),  # refused by the cell count (GridError) below
    ({**GRID, "bounds": [-1e308, 0.0, 5000.0, 4000.0]}, r"\[grid\]: bounds = -1e\+308 is out of range"),
    ({"crs": "stereographic", "lonlat_bounds": [20.0, 35.0, 30.0, 95.0], "resolution": 1000.0},
     r"lonlat_bounds latitudes must lie in \[-90, 90\]"),
    ({**GRID, "centre": [25.0, float("nan")]}, r"centre must be \[lon, lat\] in degrees"),
])
def test_numbers_out_of_range_are_named(tmp_path, coast, grid, match):
    if match is None:
        with pytest.raises(GridError, match=r"resolution|cells"):
            prepare(load_config(cfg(tmp_path, grid=grid)))
        return
    with pytest.raises(ConfigError, match=match):
        load_config(cfg(tmp_path, grid=grid))


def test_a_floor_too_large_for_float32_is_named(tmp_path, coast):
    path = write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg", "id": "name"}, None,
                        [PROX], size={"floor": 1e40})
    with pytest.raises(ConfigError, match=r"\[size\]: floor = 1e\+40 is out of range"):
        load_config(path)


@pytest.mark.parametrize("key, value", [("positive", "sideways"), ("resampling", "magic")])
def test_bad_bathymetry_choices_are_named_with_the_allowed_ones(tmp_path, coast, key, value):
    extra = f'\n[bathymetry]\npath = "dem.tif"\n{key} = "{value}"\n'
    with pytest.raises(ConfigError, match=rf"\[bathymetry\]: {key} must be one of \[.*got '{value}'"):
        load_config(cfg(tmp_path, extra=extra))


def test_no_coastline_in_reach_of_the_grid_is_refused_with_both_extents(tmp_path):
    write_coast(tmp_path / "coast.gpkg", [shapely.LineString([(1e6, 1e6), (1.1e6, 1e6)])],
                ["far"])
    with pytest.raises(ConfigError, match=r"none of the 1 coastline\(s\).*coastlines span x "
                                          r"1e\+06\.\.1\.1e\+06.*the grid with its halo spans "
                                          r".*check \[coastlines\] crs"):
        prepare(load_config(cfg(tmp_path)))
