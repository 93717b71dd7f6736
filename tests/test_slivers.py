"""No slivers: features thinner than the local size and sharp corners removed before meshing,
the rest of the coast kept within the coarsening tolerance, every triangle of gamma >= 0.3."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
import shapely
from conftest import write_coast, write_config

from rasterfield.coastclean import coast_moved, remove_thin_features
from rasterfield.coastlines import _as_coastlines
from rasterfield.meshing import run_mesh
from rasterfield.quality import triangle_angles

CRS = "EPSG:32634"
S = 200.0
"""The size at the synthetic coast."""

DOMAIN = (0.0, 0.0, 10000.0, 10000.0)
SPIKE = shapely.box(1980, 2000, 2020, 3500)               # land 40 m wide, 1.5 km long
INLET = shapely.box(4970, 1000, 5030, 2001)               # water 60 m wide: the neck of a bay
BAY = shapely.Point(5000, 600).buffer(420, 64)
CAPE = shapely.Polygon([(7600, 2000), (8400, 2000), (8000, 5000)])  # a 15.2 degree tip
WEDGE = shapely.Polygon([(0, 1990), (300, 3000), (1000, 3000), (1000, 1990)])  # 16.7 degree sea
ISLAND = shapely.box(3000, 6000, 4500, 7000)              # nothing thin about it


def mainland():
    land = shapely.union_all([shapely.box(-1000, -1000, 11000, 2000), SPIKE, CAPE, WEDGE])
    return land.difference(shapely.union(INLET, BAY))


def size_at(value):
    return lambda x, y: np.full(np.shape(x), value, np.float64)


def sea_of(land):
    return shapely.box(*DOMAIN).difference(shapely.union_all(land))


def test_spike_neck_and_sharp_corners_are_removed_and_the_rest_is_untouched():
    land = [mainland(), ISLAND]
    coasts = _as_coastlines(np.array(land, dtype=object), ["main", "isle"], "test")
    sea, found = remove_thin_features(sea_of(land), size_at(S), DOMAIN, coasts)
    removed = [f for f in found if f["removed"]]
    # the spike became sea, the inlet land (the bay behind it is now a lake)
    assert shapely.intersection(sea, SPIKE.buffer(-1)).area == pytest.approx(
        SPIKE.buffer(-1).area)
    # (the inlet's lowest metres, where it opens into the bay, are as wide as the size)
    assert shapely.intersection(sea, shapely.box(4971, 1100, 5029, 1999)).area == 0
    assert shapely.intersection(sea, BAY).area == pytest.approx(BAY.area, rel=1e-3)
    # the cape's tip is cut where it is sharper than the limit (15.2 against 30 degrees): at
    # y = 5000 - 100 (1 / sin 7.6 - 1 / sin 15) = 4630, a width of 99 m; the cape stays below
    assert shapely.intersection(sea, shapely.box(7900, 4650, 8100, 5000)).area == pytest.approx(
        200 * 350)
    assert shapely.intersection(sea, shapely.box(7990, 4000, 8010, 4600)).area == 0
    # the 16.7 degree sea wedge at the domain edge is filled where it is thinner than the size
    assert shapely.intersection(sea, shapely.box(0, 2000, 50, 2100)).area < 1e-6
    kinds = {f["kind"] for f in removed}
    assert kinds == {"land", "water"}
    assert all(f["names"] == ["main"] for f in removed)
    # away from the features the sea is the same, to the buffer's rounding (1% of s / 2)
    features = shapely.union_all([SPIKE, INLET, BAY, CAPE, WEDGE]).buffer(S)
    rest = shapely.symmetric_difference(sea, sea_of(land)).difference(features)
    assert rest.area < 1e-3 * S ** 2
    assert shapely.hausdorff_distance(shapely.boundary(ISLAND),
                                      shapely.intersection(shapely.boundary(sea),
                                                           ISLAND.buffer(S))) < 0.01 * S


def test_sea_corners_sharper_than_the_limit_are_cut_on_the_mesh_boundary():
    land = [mainland(), ISLAND]
    sea, _ = remove_thin_features(sea_of(land), size_at(S), DOMAIN)
    smallest = 180.0
    for ring in shapely.get_rings(shapely.get_parts(sea)):
        xy = shapely.get_coordinates(ring)[:-1]
        # interior angles at every vertex, from the triangles (previous, vertex, next)
        n = len(xy)
        tri = np.column_stack([np.arange(n), (np.arange(n) + 1) % n, (np.arange(n) - 1) % n])
        a = triangle_angles(xy, tri)[:, 0]
        turning = a < 179.9
        smallest = min(smallest, a[turning].min())
    assert smallest > 30.0 - 1e-6


def test_a_strait_between_refined_coasts_is_kept_though_thinner_than_the_size():
    north = shapely.box(-1000, 2060, 11000, 11000)   # 60 m from the mainland
    south = shapely.box(-1000, -1000, 11000, 2000)
    coasts = _as_coastlines(np.array([south, north], dtype=object), ["s", "n"], "test")
    sea = sea_of([south, north])
    closed, _ = remove_thin_features(sea, size_at(S), DOMAIN, coasts)
    assert closed.is_empty or closed.area < 1e-6 * sea.area
    kept, _ = remove_thin_features(sea, size_at(S), DOMAIN, coasts,
                                   straits=[(np.array([0]), np.array([1]), S)])
    assert kept.area == pytest.approx(sea.area)
    # a field whose size_min is far below the size there does not refine this gap: it goes
    beyond, _ = remove_thin_features(sea, size_at(S), DOMAIN, coasts,
                                     straits=[(np.array([0]), np.array([1]), S / 10)])
    assert beyond.is_empty or beyond.area < 1e-6 * sea.area


def test_a_neck_of_land_is_left_not_cut_into_a_channel():
    # two blocks of land joined by an isthmus 60 m wide
    land = shapely.union_all([shapely.box(-1000, -1000, 4000, 11000),
                              shapely.box(6000, -1000, 11000, 11000),
                              shapely.box(3999, 5000, 6001, 5060)])
    sea = sea_of([land])
    out, found = remove_thin_features(sea, size_at(S), DOMAIN)
    assert [f["kind"] for f in found if f["kind"] == "neck"]
    assert not any(f["removed"] for f in found if f["kind"] == "neck")
    assert len(shapely.get_parts(out)) == 2  # still two seas, north and south of the isthmus


def test_coast_moved_is_the_offset_of_a_shifted_coast_relative_to_the_size():
    before = shapely.box(1000, 1000, 3000, 3000).exterior
    after = shapely.box(1000, 1000, 3030, 3000).exterior      # east side 30 m out
    m = coast_moved(before, after, None, size_at(S), 10.0)
    assert m["max"] == pytest.approx(30.0)
    assert m["max_relative"] == pytest.approx(30.0 / S)
    assert m["x"] == pytest.approx(3030.0, abs=1e-9) or m["x"] == pytest.approx(3000.0)
    # a removed feature is left out of the comparison
    spike = shapely.LineString([(2000, 3000), (2000, 3500)])
    with_spike = shapely.union(before, spike)
    m = coast_moved(with_spike, before, shapely.box(1990, 3001, 2010, 3600), size_at(S), 10.0)
    assert m["max"] == pytest.approx(0.0, abs=1e-9)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("slivers")
    write_coast(tmp / "coast.gpkg", [mainland(), ISLAND], ["main", "isle"])
    cfg = write_config(
        tmp / "slivers.toml", {"crs": CRS, "bounds": list(DOMAIN), "resolution": 50.0},
        {"path": "coast.gpkg", "id": "name"},
        fields=[{"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 5000.0,
                 "size_min": S, "size_max": 1000.0}])
    return run_mesh(cfg, tmp / "out"), tmp


def test_synthetic_spike_neck_and_corners_mesh_without_slivers(synthetic):
    report, _ = synthetic
    after = report["slivers"]["optimised"]
    assert after["min_gamma"] >= 0.3 and after["below"] == 0
    assert report["quality_gamma"]["min"] >= 0.3
    thin = report["geometry"]["thin_features"]
    assert thin["land_removed"] >= 2 and thin["water_removed"] >= 2


def test_synthetic_kept_coast_moved_by_less_than_the_coarsening_tolerance(synthetic):
    report, tmp = synthetic
    moved = report["geometry"]["coast_moved"]
    assert moved["points"] > 1000
    assert 0 < moved["max_relative"] <= moved["tolerance_relative"] * 1.01
    assert json.loads((tmp / "out" / "mesh.json").read_text())["slivers"]["meshed"]["triangles"]


def test_demo_meshes_without_slivers(tmp_path):
    demo = resources.files("rasterfield") / "data" / "demo.toml"
    with resources.as_file(demo) as cfg:
        report = run_mesh(cfg, tmp_path / "demo")
    assert report["slivers"]["optimised"]["min_gamma"] >= 0.3
    assert report["quality_gamma"]["min"] >= 0.3
    assert report["geometry"]["coast_moved"]["max_relative"] <= report["geometry"]["coarsen"] * 1.01
    # the Euripus (73 m at its narrowest, size 100 m there) is not closed
    assert {e["name"] for e in report["elements_across"]} == {"euripus", "islands"}
    euripus = next(e for e in report["elements_across"] if e["name"] == "euripus")
    assert min(s["width"] for s in euripus["sections"]) < 100
