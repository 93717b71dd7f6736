"""Bad coastline inputs: each is one clear error naming the file and feature, or is skipped and
counted by reason; the config's CRS wins over GDAL's default for GeoJSON."""

from __future__ import annotations

import json
import logging

import numpy as np
import pytest
import shapely
from pyproj import Transformer

from rasterfield.coastlines import CoastlineError, outside_message, read_coastlines

UTM = "EPSG:32634"


def write_geojson(path, coordinates, kind="LineString", crs_member=None):
    """A GeoJSON written by hand from the RFC 7946 text (no GDAL in between)."""
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"name": f"f{k}"},
         "geometry": {"type": kind, "coordinates": c}} for k, c in enumerate(coordinates)]}
    if crs_member:
        doc["crs"] = {"type": "name", "properties": {"name": crs_member}}
    path.write_text(json.dumps(doc))
    return path


GOOD = [[500_000.0, 4_500_000.0], [501_000.0, 4_500_000.0]]


def test_line_of_one_vertex_is_skipped_and_counted_as_degenerate(tmp_path, caplog):
    path = write_geojson(tmp_path / "c.geojson", [GOOD, [[500_000.0, 4_500_000.0]]])
    with caplog.at_level(logging.WARNING):
        coast = read_coastlines(path, UTM, id_field="name", crs=UTM)
    assert coast.ids == ["f0"] and coast.skipped == {"degenerate line": 1}
    assert "f1" in caplog.text


def test_line_of_two_identical_points_is_skipped_and_counted_as_degenerate(tmp_path):
    path = write_geojson(tmp_path / "c.geojson", [[[5e5, 4.5e6], [5e5, 4.5e6]], GOOD])
    coast = read_coastlines(path, UTM, id_field="name", crs=UTM)
    assert coast.ids == ["f1"] and coast.skipped == {"degenerate line": 1}


def test_zero_length_part_of_a_multiline_is_dropped_and_counted(tmp_path):
    path = write_geojson(tmp_path / "c.geojson", [[GOOD, [[5e5, 4.6e6], [5e5, 4.6e6]]]],
                         kind="MultiLineString")
    coast = read_coastlines(path, UTM, id_field="name", crs=UTM)
    assert coast.ids == ["f0"] and coast.skipped == {"degenerate line part": 1}
    assert shapely.equals(coast.lines[0], shapely.LineString(GOOD))


@pytest.mark.parametrize("bad", [[23.0, 95.0], [1e300, 38.0]])
def test_coordinates_that_become_infinite_on_reprojection_name_the_feature(tmp_path, bad):
    lonlat = [[23.0, 38.0], [23.1, 38.0]]
    path = write_geojson(tmp_path / "c.geojson", [lonlat, [lonlat[0], bad]])
    with pytest.raises(CoastlineError, match=r"c\.geojson: NaN or infinite coordinates in "
                                             r"feature\(s\) \['f1'\] after reprojection from "
                                             r"EPSG:4326 to EPSG:32634"):
        read_coastlines(path, UTM, id_field="name")


def test_config_crs_wins_for_a_geojson_without_crs_member(tmp_path, caplog):
    path = write_geojson(tmp_path / "utm.geojson", [GOOD])
    with caplog.at_level(logging.WARNING):
        coast = read_coastlines(path, UTM, crs=UTM)
    # read as UTM, the coordinates stay as written (GDAL's EPSG:4326 default would have failed)
    np.testing.assert_array_equal(shapely.get_coordinates(coast.lines[0]), GOOD)
    assert "declares" not in caplog.text


def test_config_crs_wins_over_a_declared_crs_with_a_warning(tmp_path, caplog):
    path = write_geojson(tmp_path / "c.geojson", [GOOD], crs_member="urn:ogc:def:crs:EPSG::32635")
    with caplog.at_level(logging.WARNING):
        coast = read_coastlines(path, UTM, crs=UTM)
    np.testing.assert_array_equal(shapely.get_coordinates(coast.lines[0]), GOOD)
    assert "declares EPSG:32635 but [coastlines] crs = 'EPSG:32634' is used" in caplog.text


def test_geojson_without_config_crs_is_lonlat_as_rfc7946_says(tmp_path):
    lonlat = [[21.0, 40.0], [21.5, 40.0]]
    coast = read_coastlines(write_geojson(tmp_path / "c.geojson", [lonlat]), UTM)
    x, y = Transformer.from_crs("EPSG:4326", UTM, always_xy=True).transform(
        *np.array(lonlat).T)
    np.testing.assert_allclose(shapely.get_coordinates(coast.lines[0]), np.c_[x, y], atol=1e-6)


def test_bad_config_crs_is_named(tmp_path):
    with pytest.raises(CoastlineError, match=r"\[coastlines\] crs = 'EPSG:99999999'"):
        read_coastlines(write_geojson(tmp_path / "c.geojson", [GOOD]), UTM, crs="EPSG:99999999")


def test_outside_message_gives_both_extents_in_one_crs_and_suggests_the_crs(tmp_path):
    lonlat = [[21.0, 40.0], [21.5, 40.25]]
    # the user's lon/lat file read as UTM: a coast near x = 21 m, y = 40 m
    coast = read_coastlines(write_geojson(tmp_path / "c.geojson", [lonlat]), UTM, crs=UTM)
    msg = outside_message(coast, (4e5, 4.4e6, 6e5, 4.6e6), UTM,
                          "[sets.south]: all of its 1 coastline(s)")
    assert msg == ("[sets.south]: all of its 1 coastline(s) lie outside the grid and its halo: "
                   "coastlines span x 21..21.5, y 40..40.25; the grid with its halo spans "
                   "x 400000..600000, y 4.4e+06..4.6e+06 (both in EPSG:32634); check "
                   "[coastlines] crs and the CRS the coastline file declares")
    assert "none of the 1 coastline(s)" in outside_message(coast, (0, 0, 1, 1), UTM)
