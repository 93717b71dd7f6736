"""Every criterion of the raster engine against an independent brute-force reference: one
kd-tree per coastline over the centres of the cells it crosses (rasterised on its own)."""

import numpy as np
import pytest
import shapely
from scipy import spatial

from rasterfield.pipeline import size_grid
from rasterfield.config import ConfigError, load_config
from rasterfield.sizefield import ramp

from conftest import write_coast, write_config

GRID = {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 6000.0, 5000.0], "resolution": 50.0}
RAMP = {"f_min": 0.0, "f_max": 400.0, "size_min": 0.0, "size_max": 400.0}


def scene(tmp_path, fields, sets=None):
    geoms = [
        shapely.LineString([(-500, 800), (2500, 1300), (6500, 900)]),        # south coast
        shapely.LineString([(-500, 2600), (3000, 2200), (6500, 3000)]),      # north coast
        shapely.Point(1500, 3900).buffer(300),                              # islands
        shapely.Point(2600, 4200).buffer(200),
        shapely.Point(3900, 3800).buffer(450),
        shapely.Point(4200, 1800).buffer(150),                              # a rock in no set
    ]
    names = ["south", "north", "i1", "i2", "i3", "rock"]
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    sets = sets or {"port": {"ids": ["south"]}, "starboard": {"ids": ["north"]},
                    "islands": {"ids": ["i1", "i2", "i3"]}}
    cfg = write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg", "id": "name"}, sets,
                       fields)
    return load_config(cfg), dict(zip(names, geoms))


def reference_distances(work, geoms):
    """Distance (CRS units) from every work-grid cell centre to each coastline, by kd-tree over
    the centres of the cells whose closed square the coastline touches (shapely predicates)."""
    xs, ys = np.meshgrid(work.x, work.y)
    cells = np.column_stack([xs.ravel(), ys.ravel()])
    half = work.resolution / 2
    squares = shapely.box(cells[:, 0] - half, cells[:, 1] - half, cells[:, 0] + half,
                          cells[:, 1] + half)
    out = {}
    for name, g in geoms.items():
        line = g.boundary if g.geom_type == "Polygon" else g
        mask = shapely.intersects(squares, line).reshape(work.shape)
        tree = spatial.cKDTree(cells[mask.ravel()])
        out[name] = tree.query(cells)[0].reshape(work.shape)
    return out


def crop(a, inputs):
    h = inputs.halo
    return a[h:h + inputs.grid.ny, h:h + inputs.grid.nx]


def test_every_criterion_matches_brute_force(tmp_path):
    fields = [
        {"name": "coast", "criterion": "proximity", **RAMP},
        {"name": "islands_only", "criterion": "proximity", "set": "islands", **RAMP},
        {"name": "strait", "criterion": "strait", "port": "port", "starboard": "starboard",
         "n": 4, **RAMP},
        {"name": "group", "criterion": "group", "set": "islands", "n": 3, **RAMP},
    ]
    cfg, geoms = scene(tmp_path, fields)
    result = size_grid(cfg, keep_fields=True)
    D = {k: crop(v, result.inputs) for k, v in reference_distances(result.inputs.work,
                                                                   geoms).items()}
    d_all = np.min(list(D.values()), axis=0)
    got = {r.config.name: r for r in result.fields}
    tol = dict(rtol=1e-5, atol=1e-2)

    # every coastline criterion saturates at f_max = 400 (the ramp does beyond it)
    np.testing.assert_allclose(got["coast"].criterion, np.minimum(d_all, 400.0), **tol)
    islands = np.stack([D["i1"], D["i2"], D["i3"]])
    np.testing.assert_allclose(got["islands_only"].criterion, np.minimum(islands.min(0), 400.0),
                               **tol)

    d_p, d_s = D["south"], D["north"]
    f = np.minimum((d_p + d_s) / 4, 400.0)
    f[(d_all < np.minimum(d_p, d_s)) | (d_all > 4 * 400.0)] = 400.0
    np.testing.assert_allclose(got["strait"].criterion, f, **tol)
    assert (got["strait"].criterion == 400.0).any() and (got["strait"].criterion < 300).any()

    srt = np.sort(islands, axis=0)
    f = np.minimum((srt[0] + srt[1]) / 3, 400.0)
    f[(d_all < srt[0]) | (d_all > 3 * 400.0)] = 400.0
    np.testing.assert_allclose(got["group"].criterion, f, **tol)

    for r in result.fields:
        np.testing.assert_allclose(r.size, ramp(r.criterion, **RAMP), rtol=1e-6, atol=1e-3)
    final = np.min([r.size for r in result.fields], axis=0)
    np.testing.assert_allclose(result.size, np.maximum(final, result.floor), rtol=1e-6)


def test_rock_in_no_set_saturates_the_strait_criterion(tmp_path):
    cfg, geoms = scene(tmp_path, [{"name": "strait", "criterion": "strait", "port": "port",
                                   "starboard": "starboard", "n": 4, **RAMP}])
    result = size_grid(cfg, keep_fields=True)
    f = result.fields[0].criterion
    row, col = result.grid.rowcol(4200, 1800 + 160)  # just off the rock's shore
    assert f[int(round(row)), int(round(col))] == 400.0
    row, col = result.grid.rowcol(1000, 1700)  # mid-strait, far from the rock
    assert f[int(round(row)), int(round(col))] < 400.0


def test_w_max_cut_off_gives_f_max_far_from_every_coast(tmp_path):
    ramp_small = {"f_min": 0.0, "f_max": 100.0, "size_min": 10.0, "size_max": 100.0}
    cfg, _ = scene(tmp_path, [{"name": "strait", "criterion": "strait", "port": "port",
                               "starboard": "starboard", "n": 2, **ramp_small}])
    result = size_grid(cfg, keep_fields=True)
    r = result.fields[0]
    d_all = size_grid(load_config(write_config(
        tmp_path / "p.toml", GRID, {"path": "coast.gpkg", "id": "name"}, {},
        [{"name": "d", "criterion": "proximity", **RAMP}])), keep_fields=True).fields[0].criterion
    far = d_all > 2 * 100.0
    assert far.any()
    assert (r.criterion[far] == 100.0).all()
    assert (r.size[far] == 100.0).all()


def test_port_and_starboard_sharing_a_coastline_is_an_error(tmp_path):
    sets = {"port": {"ids": ["south", "rock"]}, "starboard": {"ids": ["north", "rock"]}}
    cfg, _ = scene(tmp_path, [{"name": "s", "criterion": "strait", "port": "port",
                               "starboard": "starboard", "n": 2, **RAMP}], sets)
    with pytest.raises(ConfigError, match=r"\[.rock.\].*disjoint"):
        size_grid(cfg)


def test_group_of_one_coastline_is_an_error(tmp_path):
    sets = {"one": {"ids": ["i1"]}}
    cfg, _ = scene(tmp_path, [{"name": "g", "criterion": "group", "set": "one", "n": 2,
                               **RAMP}], sets)
    with pytest.raises(ConfigError, match="two distinct coastlines"):
        size_grid(cfg)
