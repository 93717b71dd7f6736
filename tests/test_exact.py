"""The exact evaluator against analytic geometry, its search reduction against the full search,
and its answers to bad input."""

import logging

import numpy as np
import pytest
import shapely

from rasterfield.inputs import prepare
from rasterfield.config import ConfigError, load_config
from rasterfield.exact import ExactField
from rasterfield.grid import EARTH_RADIUS, stereographic_crs

from conftest import write_coast, write_config

RAMP = {"f_min": 0.0, "size_min": 10.0, "size_max": 1000.0}


def field_of(tmp_path, geoms, names, bounds, fields, sets=None, resolution=100.0):
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    grid = {"crs": "EPSG:32634", "bounds": bounds, "resolution": resolution}
    return load_config(write_config(tmp_path / "c.toml", grid,
                                    {"path": "coast.gpkg", "id": "name"}, sets or {}, fields))


def random_points(bounds, n, seed=0):
    xmin, ymin, xmax, ymax = bounds
    return np.random.default_rng(seed).uniform((xmin, ymin), (xmax, ymax), (n, 2))


def sagitta(radius, quad_segs):
    """Largest gap between a circle and its buffer polygon (vertices on the circle)."""
    return radius * (1 - np.cos(np.pi / (4 * quad_segs)))


def test_distance_to_a_segment_is_analytic_whatever_the_spacing(tmp_path):
    a, b = np.array([300.0, 400.0]), np.array([1700.0, 650.0])
    bounds = [0.0, 0.0, 2000.0, 1000.0]
    cfg = field_of(tmp_path, [shapely.LineString([a, b])], ["s"], bounds,
                   [{"name": "d", "criterion": "proximity", "f_max": 500.0, **RAMP}])
    p = random_points(bounds, 5000)
    # rotate into the segment's frame: along-track u in [0, L] means the foot is on the segment
    L = np.hypot(*(b - a))
    e = (b - a) / L
    u = (p - a) @ e
    v = (p - a) @ np.array([-e[1], e[0]])
    expected = np.hypot(u - np.clip(u, 0.0, L), v)
    for spacing in (None, 37.0, 400.0):  # a quarter, a third and four cells
        got = ExactField.from_config(cfg, spacing=spacing).distance(p)
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_distance_to_a_circle_is_within_the_polygons_sagitta(tmp_path):
    centre, radius, quad_segs = np.array([1000.0, 500.0]), 300.0, 256
    bounds = [0.0, 0.0, 2000.0, 1000.0]
    cfg = field_of(tmp_path, [shapely.Point(centre).buffer(radius, quad_segs=quad_segs)],
                   ["disc"], bounds, [{"name": "d", "criterion": "proximity", "f_max": 500.0,
                                       **RAMP}])
    p = random_points(bounds, 5000, seed=1)
    expected = np.abs(np.hypot(*(p - centre).T) - radius)
    got = ExactField.from_config(cfg).distance(p)
    tol = sagitta(radius, quad_segs)
    assert tol < 2e-3 < 50.0 / 2  # far below the s/2 = 25 m of the samples alone
    assert np.abs(got - expected).max() <= tol + 1e-9


@pytest.mark.parametrize("width", ["sum", "alternative"])
def test_strait_width_equals_gap_between_parallel_coasts(channel, width):
    tmp_path, _, gap = channel
    n, f_max = 4.0, 1000.0
    bounds = [-5000.0, -1000.0, 5000.0, 2000.0]
    cfg = load_config(write_config(
        tmp_path / "c.toml", {"crs": "EPSG:32634", "bounds": bounds, "resolution": 100.0},
        {"path": "coast.gpkg", "id": "name"},
        {"port": {"ids": ["south"]}, "starboard": {"ids": ["north"]}},
        [{"name": "s", "criterion": "strait", "port": "port", "starboard": "starboard",
          "n": n, "f_max": f_max, "width": width, **RAMP}]))
    field = ExactField.from_config(cfg)
    p = random_points(bounds, 4000, seed=2)
    parts = field.parts("s", p)
    inside = (p[:, 1] > 0) & (p[:, 1] < gap)
    np.testing.assert_allclose(parts["width"][inside], gap, rtol=1e-12)
    np.testing.assert_allclose(parts["criterion"][inside], gap / n, rtol=1e-12)
    # outside the channel the two widths differ: d_P + d_S grows, |u - v| stays the gap
    below = p[:, 1] < 0
    expected = gap + 2 * np.abs(p[below, 1]) if width == "sum" else gap
    np.testing.assert_allclose(parts["width"][below], expected, rtol=1e-12)


DISCS = [((2000.0, 2000.0), 500.0), ((3500.0, 2200.0), 300.0), ((2600.0, 3300.0), 400.0)]


@pytest.mark.parametrize("reduce", [True, False])
def test_group_width_of_three_discs_is_the_two_nearest_circle_distances(tmp_path, reduce):
    quad_segs, n = 64, 2.0
    bounds = [0.0, 0.0, 5000.0, 5000.0]
    geoms = [shapely.Point(c).buffer(r, quad_segs=quad_segs) for c, r in DISCS]
    cfg = field_of(tmp_path, geoms, ["a", "b", "c"], bounds,
                   [{"name": "g", "criterion": "group", "set": "all", "n": n,
                     "f_max": 5000.0, **RAMP}], {"all": {"ids": ["a", "b", "c"]}})
    field = ExactField.from_config(cfg, reduce=reduce)
    p = random_points(bounds, 2000, seed=3)
    to_circle = np.sort([np.abs(np.hypot(*(p - c).T) - r) for c, r in DISCS], axis=0)
    tol = 2 * sagitta(500.0, quad_segs) + 1e-9
    parts = field.parts("g", p)
    assert np.abs(parts["d_near"] - to_circle[0]).max() <= tol
    assert np.abs(parts["width"] - to_circle[0] - to_circle[1]).max() <= tol
    assert np.abs(parts["criterion"] - (to_circle[0] + to_circle[1]) / n).max() <= tol / n
    d1, d2 = field.nearest_distinct(p, "all")
    assert np.abs(d2 - to_circle[1]).max() <= tol


def archipelago(tmp_path, k=40, seed=4):
    """Non-overlapping random discs, two coasts, a few rocks in no set, and three fields whose
    cut-offs are short against the spacing of the islands (so the reduction prunes)."""
    rng = np.random.default_rng(seed)
    geoms = [shapely.LineString([(-500, 300), (4000, 900), (8500, 500)]),
             shapely.LineString([(-500, 1900), (4000, 1500), (8500, 2100)])]
    discs = []
    while len(discs) < k:
        d = shapely.Point(rng.uniform((0, 2300), (8000, 6000))).buffer(rng.uniform(30, 200))
        if all(d.distance(g) > 60 for g in geoms + discs):
            discs.append(d)
    geoms += discs
    names = ["south", "north"] + [f"i{j}" for j in range(k)]
    sets = {"port": {"ids": ["south"]}, "starboard": {"ids": ["north"]},
            "islands": {"ids": names[2:-5]}}
    fields = [{"name": "coast", "criterion": "proximity", "f_max": 400.0, **RAMP},
              {"name": "strait", "criterion": "strait", "port": "port", "starboard": "starboard",
               "n": 3, "f_max": 300.0, **RAMP},
              {"name": "alt", "criterion": "strait", "port": "port", "starboard": "starboard",
               "n": 3, "f_max": 300.0, "width": "alternative", **RAMP},
              {"name": "group", "criterion": "group", "set": "islands", "n": 2, "f_max": 250.0,
               **RAMP}]
    bounds = [0.0, 0.0, 8000.0, 6000.0]
    return field_of(tmp_path, geoms, names, bounds, fields, sets, resolution=50.0), bounds


def test_search_reduction_gives_the_same_fields_as_the_full_search(tmp_path):
    cfg, bounds = archipelago(tmp_path)
    inputs = prepare(cfg)
    reduced, full = ExactField.from_inputs(inputs), ExactField.from_inputs(inputs, reduce=False)
    info = reduced.info("group")
    assert info["colours"] >= 2 and info["pairs_within_reach"] < info["pairs"] / 4
    p = random_points(bounds, 20000, seed=5)
    a, b = reduced.evaluate(p), full.evaluate(p)
    for fc in reduced.fields:
        np.testing.assert_allclose(a["criteria"][fc.name], b["criteria"][fc.name], rtol=1e-12,
                                   atol=1e-9, err_msg=fc.name)
        assert (a["criteria"][fc.name] < fc.f_max).any()
    np.testing.assert_allclose(a["final"], b["final"], rtol=1e-12, atol=1e-9)
    assert (a["criteria"]["group"] < 250.0).mean() > 0.05


def test_final_size_is_the_floored_minimum_of_the_ramped_criteria(tmp_path):
    cfg, bounds = archipelago(tmp_path, k=10)
    field = ExactField.from_config(cfg)
    p = random_points(bounds, 3000, seed=6)
    sizes = []
    for fc in field.fields:
        f = field.criterion(fc.name, p)
        expected = np.clip(10.0 + (f - fc.f_min) * (990.0 / (fc.f_max - fc.f_min)), 10.0, 1000.0)
        np.testing.assert_allclose(field.size(fc.name, p), expected, rtol=1e-6)
        sizes.append(expected)
    np.testing.assert_allclose(field.final_size(p),
                               np.maximum(np.min(sizes, axis=0), field.floor), rtol=1e-6)


def test_points_outside_the_grid_get_nan_and_a_count(tmp_path, caplog):
    cfg, _ = archipelago(tmp_path, k=8)
    field = ExactField.from_config(cfg)
    p = np.array([[100.0, 100.0], [-1.0, 100.0], [8000.0, 6000.0], [4000.0, 6000.5],
                  [7999.0, 10.0]])
    with caplog.at_level(logging.WARNING, logger="rasterfield.exact"):
        s = field.final_size(p)
    np.testing.assert_array_equal(field.inside(p), [True, False, True, False, True])
    assert np.isnan(s[[1, 3]]).all() and np.isfinite(s[[0, 2, 4]]).all()
    assert "2 of 5 query points lie outside the grid" in caplog.text
    for bad in (np.zeros((3, 3)), np.zeros(4), [[np.nan, 0.0]]):
        with pytest.raises(ValueError, match="points must be"):
            field.criterion("coast", bad)


def test_group_of_one_coastline_is_an_error(tmp_path):
    cfg = field_of(tmp_path, [shapely.Point(500, 500).buffer(100)], ["a"],
                   [0.0, 0.0, 1000.0, 1000.0],
                   [{"name": "g", "criterion": "group", "set": "one", "n": 2, "f_max": 100.0,
                     **RAMP}], {"one": {"ids": ["a"]}})
    with pytest.raises(ConfigError, match="two distinct coastlines"):
        ExactField.from_config(cfg)


def test_empty_set_is_an_error(tmp_path):
    cfg, _ = archipelago(tmp_path, k=8)
    inputs = prepare(cfg)
    inputs.sets["islands"] = np.empty(0, np.int64)
    with pytest.raises(ConfigError, match="set 'islands' has no coastline"):
        ExactField.from_inputs(inputs)


def test_port_and_starboard_sharing_a_coastline_is_an_error(tmp_path):
    cfg, _ = archipelago(tmp_path, k=8)
    inputs = prepare(cfg)
    inputs.sets["starboard"] = np.union1d(inputs.sets["starboard"], inputs.sets["port"])
    with pytest.raises(ConfigError, match=r"\['south'\].*disjoint"):
        ExactField.from_inputs(inputs)


def test_bathymetry_fields_are_left_out_with_a_clear_answer(tmp_path):
    write_coast(tmp_path / "coast.gpkg", [shapely.LineString([(0, 0), (1000, 0)])], ["s"])
    cfg = load_config(write_config(
        tmp_path / "c.toml", {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 1000.0, 1000.0],
                              "resolution": 100.0},
        {"path": "coast.gpkg", "id": "name"}, {},
        [{"name": "d", "criterion": "proximity", "f_max": 100.0, **RAMP},
         {"name": "depth", "criterion": "hessian", "h_ref": 10.0, "f_max": 100.0, **RAMP}],
        extra='\n[bathymetry]\npath = "dem.tif"\n'))
    field = ExactField.from_config(cfg)
    assert field.excluded == ("depth",) and [f.name for f in field.fields] == ["d"]
    with pytest.raises(KeyError, match="bathymetry field"):
        field.criterion("depth", np.array([[500.0, 500.0]]))


def test_stereographic_grid_gives_true_lengths_and_final_size_in_grid_units(tmp_path):
    crs = stereographic_crs(25.0, 38.0)
    a, b = np.array([1.0e6 + 500.0, 800.0]), np.array([1.0e6 + 3500.0, 1200.0])
    write_coast(tmp_path / "coast.gpkg", [shapely.LineString([a, b])], ["s"], crs=crs.to_wkt())
    bounds = [1.0e6, 0.0, 1.0e6 + 4000.0, 3000.0]
    cfg = load_config(write_config(
        tmp_path / "c.toml", {"crs": "stereographic", "centre": [25.0, 38.0], "bounds": bounds,
                              "resolution": 100.0},
        {"path": "coast.gpkg", "id": "name"}, {},
        [{"name": "d", "criterion": "proximity", "f_max": 2000.0, **RAMP}]))
    field = ExactField.from_config(cfg)
    p = random_points(bounds, 2000, seed=7)
    k = 1 + (p[:, 0] ** 2 + p[:, 1] ** 2) / (4 * EARTH_RADIUS ** 2)
    assert k.min() > 1.006
    planar = shapely.distance(shapely.points(p), shapely.LineString([a, b]))
    np.testing.assert_allclose(field.distance(p), planar, rtol=1e-12)
    f = np.minimum(planar / k, 2000.0)
    np.testing.assert_allclose(field.criterion("d", p), f, rtol=1e-12)
    size = np.maximum(10.0 + f * 990.0 / 2000.0, field.floor)
    np.testing.assert_allclose(field.final_size(p), size * k, rtol=1e-6)
