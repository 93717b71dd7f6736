"""A criterion is one module: a test registers its own, raster and exact sides, and runs build
and compare on it without touching the package; unknown names are refused in one place."""

import json

import numpy as np
import pytest
import shapely

import rasterfield
from rasterfield import criteria
from rasterfield.config import ConfigError, load_config

from conftest import write_coast, write_config

LENGTH = 500.0  # the toy criterion's length scale (CRS units)


class SquaredDistance(criteria.Criterion):
    """f = d^2 / length: the distance to one set, squared and scaled (a toy, not the paper's)."""

    name = "squared_distance"
    keys = {"set": criteria.Key("set", required=True),
            "length": criteria.Key("number", default=LENGTH, positive=True)}

    def reach(self, fc):
        # f reaches f_max at d = sqrt(f_max * length)
        return float(np.sqrt(fc.f_max * fc.params["length"]))

    def raster(self, fc, work):
        d = work.distance(fc.params["set"])
        # a coastline criterion saturates at f_max: only sources within its reach count
        return work.crop(np.minimum(d * d / np.float32(fc.params["length"]),
                                    np.float32(fc.f_max))), {}

    def lipschitz(self, fc):
        return None  # d^2 has no slope bound: no provable pixel bound

    def exact_plan(self, fc, ev):
        return {"near": ev.index(ev.positions(fc, fc.params["set"]))}

    def exact(self, fc, ev, plan, p):
        d = plan["near"].nearest(p, ev.reach(fc))[0] / ev.scale(p)
        return {"criterion": np.minimum(d * d / fc.params["length"], fc.f_max)}


@pytest.fixture
def toy():
    criteria.register(SquaredDistance())
    yield
    criteria.unregister(SquaredDistance.name)


def scene(tmp_path, criterion="squared_distance"):
    write_coast(tmp_path / "coast.gpkg",
                [shapely.LineString([(0, 1000), (4000, 1000)]),
                 shapely.Point(2000, 3000).buffer(300)],
                ["main", "isle"])
    return load_config(write_config(
        tmp_path / "c.toml", {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 4000.0, 4000.0],
                              "resolution": 20.0},
        {"path": "coast.gpkg", "id": "name"}, {"isle": {"ids": ["isle"]}},
        [{"name": "toy", "criterion": criterion, "set": "isle", "f_min": 0.0, "f_max": 800.0,
          "size_min": 20.0, "size_max": 400.0}]))


def test_registered_criterion_builds_and_compares_against_an_analytic_disk(tmp_path, toy):
    cfg = scene(tmp_path)
    report = rasterfield.build(cfg, tmp_path / "out")
    assert report["fields"][0]["criterion"] == "squared_distance"
    # the halo follows the criterion's own reach: sqrt(800 * 500) = 632 m = 32 cells (+1)
    assert report["halo_cells"] == 33
    result = rasterfield.size_grid(cfg, keep_fields=True)
    g = result.grid
    xs, ys = np.meshgrid(g.x, g.y)
    d = np.abs(np.hypot(xs - 2000, ys - 3000) - 300)  # distance to the island's circle
    got = result.fields[0].criterion
    # raster distances are within half a cell diagonal: d^2 / L within (2 d e + e^2) / L
    e = 20.0 * np.sqrt(0.5) * 1.01 + 1.0  # buffer(300) is a 64-gon, up to 1 m inside the circle
    expected = np.minimum(d * d / LENGTH, 800.0)
    assert (got <= 800.0).all() and (got == 800.0).any() and (got < 100.0).any()
    assert (np.abs(got - expected) <= (2 * d * e + e * e) / LENGTH).all()

    compare = rasterfield.compare(cfg, tmp_path / "out", grid_step=4)
    toy_report = compare["fields"][0]
    assert toy_report["criterion"] == "squared_distance"
    assert toy_report["criterion_error"]["points"] == compare["sampling"]["points"]
    # f saturates at f_max = 800 on both sides, so the error is bounded by the near-coast slope
    assert toy_report["criterion_error"]["max"] <= 2 * np.sqrt(800 * LENGTH) * e / LENGTH + 1
    assert json.loads((tmp_path / "out" / "compare.json").read_text())["fields"][0]["name"] \
        == "toy"


def test_unknown_criterion_is_refused_in_one_place(tmp_path):
    with pytest.raises(ConfigError, match="criterion must be one of .*got 'squared_distance'"):
        scene(tmp_path)


def test_criterion_keys_are_validated_from_their_declaration(tmp_path, toy):
    path = write_config(tmp_path / "c.toml", {"crs": "EPSG:32634", "bounds": [0, 0, 10, 10],
                                              "resolution": 1.0}, {"path": "x.gpkg"},
                        {"isle": {"ids": ["isle"]}},
                        [{"name": "toy", "criterion": "squared_distance", "set": "isle",
                          "length": -1.0, "f_min": 0.0, "f_max": 1.0, "size_min": 1.0,
                          "size_max": 2.0}])
    with pytest.raises(ConfigError, match="'toy'.*length must be > 0"):
        load_config(path)


def test_a_name_is_registered_once():
    with pytest.raises(ValueError, match="'strait' is registered already"):
        criteria.register(criteria.get("strait"))


def test_in_memory_coastlines_build_mesh_and_compare_like_the_same_file(tmp_path):
    """rasterfield.build(config_dict, out, coastlines=...) with shapely geometries and ids, no
    file written by the user: the same size grid as the config reading a file of them."""
    geoms = {"main": shapely.box(-500, -500, 4500, 800),
             "isle": shapely.Point(2000, 3000).buffer(300)}
    config = {"grid": {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 4000.0, 4000.0],
                       "resolution": 20.0},
              "coastlines": {"crs": "EPSG:32634"},
              "sets": {"isle": {"ids": ["isle"]}, "main": {"ids": ["main"]}},
              "fields": [{"name": "coast", "criterion": "proximity", "f_min": 0.0,
                          "f_max": 800.0, "size_min": 40.0, "size_max": 400.0},
                         {"name": "gap", "criterion": "strait", "port": "main",
                          "starboard": "isle", "n": 4, "f_min": 0.0, "f_max": 500.0,
                          "size_min": 0.0, "size_max": 400.0}]}
    report = rasterfield.build(config, tmp_path / "mem", coastlines=geoms)
    assert report["coastlines"]["kept"] == 2
    write_coast(tmp_path / "coast.gpkg", list(geoms.values()), list(geoms))
    from_file = {**config, "coastlines": {"path": str(tmp_path / "coast.gpkg"), "id": "name"}}
    rasterfield.build(from_file, tmp_path / "file")
    from rasterfield.io.geotiff import read_geotiff
    a, _ = read_geotiff(tmp_path / "mem" / "size.tif")
    b, _ = read_geotiff(tmp_path / "file" / "size.tif")
    np.testing.assert_array_equal(a, b)
    mesh = rasterfield.mesh(config, tmp_path / "mem", coastlines=geoms)
    assert mesh["build_reused"] and mesh["triangles"] > 0
    compare = rasterfield.compare(config, tmp_path / "mem", coastlines=geoms, points=2000)
    assert compare["final"]["size_error"]["points"] == 2000
    with pytest.raises(Exception, match="no CRS"):
        rasterfield.build({**config, "coastlines": {}}, tmp_path / "x", coastlines=geoms)


def test_a_geodataframe_gives_its_crs_and_the_id_column(tmp_path):
    gpd = pytest.importorskip("geopandas")
    frame = gpd.GeoDataFrame({"name": ["main", "isle"]},
                             geometry=[shapely.box(-500, -500, 4500, 800),
                                       shapely.Point(2000, 3000).buffer(300)],
                             crs="EPSG:32634").to_crs("EPSG:4326")  # reprojected on the way in
    config = {"grid": {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 4000.0, 4000.0],
                       "resolution": 40.0},
              "coastlines": {"id": "name"}, "sets": {"isle": {"ids": ["isle"]}},
              "fields": [{"name": "isle", "criterion": "proximity", "set": "isle",
                          "f_min": 0.0, "f_max": 800.0, "size_min": 40.0, "size_max": 400.0}]}
    result = rasterfield.size_grid(config, coastlines=frame, keep_fields=True)
    g = result.grid
    xs, ys = np.meshgrid(g.x, g.y)
    d = np.abs(np.hypot(xs - 2000, ys - 3000) - 300)
    got = result.fields[0].criterion
    near = d < 700
    # the round trip through lon/lat moves the coast by millimetres; the raster bound is 0.71 px
    assert np.abs(got[near] - d[near]).max() <= 0.71 * 40 + 2.0
