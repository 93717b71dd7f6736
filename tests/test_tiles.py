"""Tiled builds on dask.distributed (issue 15) give the outputs of the one-process build.

The reference is the one-process build of the same config (itself checked against brute force
and closed forms by the other test modules): size.tif, fields/ and criteria/ must agree to the
last bit, with their land masks, on scenes whose coastlines cross the tile seams and whose field
windows span many tiles, with gradation reaching across several tiles, and with bathymetry
fields whose stencils straddle seams. size.pos is checked by gmsh reading it and against the
bilinear interpolation of the size grid between cell centres. All on one LocalCluster of two
worker processes.
"""

import json
from dataclasses import replace
import os
import re

import numpy as np
import pytest
import rasterio
import shapely
from rasterio.transform import from_origin

import rasterfield as rf
from rasterfield.config import load_config
from rasterfield.grid import Box, Grid
from rasterfield.io.geotiff import geotiff_stream, write_geotiff
from rasterfield.io.pos import pos_stream, tile_quads
from rasterfield.io.structured import read_structured, structured_stream, write_structured
from rasterfield.layout import OUTPUTS
from rasterfield.tiles import TileError, gradation_halo, tile_boxes

from conftest import write_coast, write_config
from test_pos import max_rel_error_of_quads, quads_read_by_gmsh
from test_windows import GRID, RES, fields_for, random_scene

F_MAX_FJORD = 600.0  # test_clip.F_MAX

# the random scenes nest two levels (tiled builds plan the windows on the whole grid); FLAT
# turns nesting off, for the checks of size.pos against the base grid alone
FLAT = {**GRID, "finest": RES}
GRID = {**GRID, "finest": RES / 4}

distributed = pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=":0") as cluster, \
            distributed.Client(cluster) as c:
        yield c


def read_tif(path):
    with rasterio.open(path) as src:
        return src.read(1), src.read_masks(1)


def assert_same_build(one, tiled, out_one, out_tiled):
    """Every GeoTIFF equal with its mask, size.structured equal, the report's numbers equal."""
    tifs = [f for f in one["manifest"] if f.endswith(".tif")]
    assert sorted(tifs) == sorted(f for f in tiled["manifest"] if f.endswith(".tif"))
    for f in tifs:
        (a, ma), (b, mb) = read_tif(out_one / f), read_tif(out_tiled / f)
        np.testing.assert_array_equal(a, b, err_msg=f)
        np.testing.assert_array_equal(ma, mb, err_msg=f"mask of {f}")
    sa, oa, da = read_structured(out_one / "size.structured")
    sb, ob, db = read_structured(out_tiled / "size.structured")
    np.testing.assert_array_equal(sa, sb)
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(da, db)
    assert one["size"] == tiled["size"]
    for a, b in zip(one["fields"], tiled["fields"]):
        for k in ("name", "size_min", "size_median", "size_max", "criterion_min"):
            assert a[k] == b[k] or (np.isnan(a[k]) and np.isnan(b[k])), (a["name"], k)


def scene(tmp_path, seed, size=None, grid=GRID):
    rng = np.random.default_rng(seed)
    geoms, names = random_scene(rng)
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    sets, fields = fields_for(names, rng)
    return load_config(write_config(tmp_path / "c.toml", grid, {"path": "coast.gpkg",
                                                               "id": "name"}, sets, fields,
                                    size=size)), geoms


@pytest.mark.parametrize("seed, grid", [(0, GRID), (3, FLAT)])
def test_tiled_build_equals_one_process_build_where_coastlines_cross_seams(
        tmp_path, client, session, seed, grid):
    side = 16
    cfg, geoms = scene(tmp_path, seed, grid=grid)
    # every output, fields/ too
    one = rf.build(cfg, tmp_path / "one", outputs=OUTPUTS)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=side, client=client, outputs=OUTPUTS)
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    assert bool(one["nesting"]["windows"]) == (grid is GRID)
    # not vacuous: coastlines cross seams, and a field's window spans many tiles
    grid = Grid.from_bounds(GRID["bounds"], RES, GRID["crs"])
    seams = shapely.multilinestrings(
        [[(x, -1e6), (x, 1e6)] for x in np.arange(side, grid.nx, side) * RES]
        + [[(-1e6, y), (1e6, y)] for y in grid.bounds[3] - np.arange(side, grid.ny, side) * RES])
    assert sum(shapely.intersects(g.boundary if g.geom_type == "Polygon" else g, seams)
               for g in geoms) >= 2
    windows = [f["window"]["cells"] for f in one["fields"] if f.get("window")]
    assert max(windows) >= 6 * side * side
    # the report: tiles, workers, per-tile time and peak memory
    t = tiled["tiles"]
    assert t["count"] == len(tile_boxes(grid, side)) == 20 and tiled["workers"] == 2
    assert 0 < t["seconds"]["median"] <= t["seconds"]["largest"]
    assert 0 < t["peak_memory_bytes"]["median"] <= t["peak_memory_bytes"]["largest"]
    assert json.loads((tmp_path / "tiled" / "build.json").read_text())["tiles"] == t
    # size.pos: gmsh reads every quadrangle; they tile the grid's bounds exactly once and stay
    # within the tolerance of the bilinear interpolation between cell centres
    import gmsh

    gmsh.merge(str(tmp_path / "tiled" / "size.pos"))
    quads = quads_read_by_gmsh(gmsh.view.getTags()[-1])
    assert len(quads) == tiled["pos"]["cells"]
    area = ((quads[:, 0:4].max(1) - quads[:, 0:4].min(1))
            * (quads[:, 4:8].max(1) - quads[:, 4:8].min(1))).sum()
    xmin, ymin, xmax, ymax = grid.bounds
    assert area == pytest.approx((xmax - xmin) * (ymax - ymin), rel=1e-12)
    if one["nesting"]["windows"]:
        assert_pos_is_the_nested_field(tmp_path / "one", one, tmp_path / "tiled", grid)
        return
    size, _ = read_tif(tmp_path / "tiled" / "size.tif")
    worst = max_rel_error_of_quads(quads, size.astype(np.float64), grid)
    assert worst <= 0.01 + 1e-9
    assert worst == pytest.approx(tiled["pos"]["max_rel_error"], abs=1e-7)


def assert_pos_is_the_nested_field(out_one, one, out_tiled, grid, seed=5):
    """What gmsh reads from the tiled size.pos, at points all over the grid and inside every
    window, is the one-process nested field (the composite of its levels, as gmsh reads its
    size.pos) within the tolerance (gmsh initialised)."""
    import gmsh

    from rasterfield.nesting import composite, read_levels

    windows = one["nesting"]["windows"]
    levels = [(read_tif(out_one / "size.tif")[0], grid)] + [
        (v, g) for v, g, _ in read_levels(out_one, one)]
    rng = np.random.default_rng(seed)
    pts = [rng.uniform(grid.bounds[:2], grid.bounds[2:], (300, 2))]
    pts += [rng.uniform(w["bounds"][:2], w["bounds"][2:], (60, 2)) for w in windows]
    pts = np.concatenate(pts)
    expected = composite(levels, pts[:, 0], pts[:, 1])
    gmsh.merge(str(out_tiled / "size.pos"))
    tag = gmsh.view.getTags()[-1]
    got = np.array([gmsh.view.probe(tag, x, y, 0.0)[0][0] for x, y in pts])
    np.testing.assert_allclose(got, expected, rtol=0.0101)


def test_gradation_is_exact_across_seams_and_reaches_over_several_tiles(tmp_path, client):
    rate, side = 0.15, 8
    # without nesting, to keep it fast (gradation across nested levels: the strait scene and
    # the stereographic grid below)
    cfg, _ = scene(tmp_path, 1, size={"gradation": rate}, grid=FLAT)
    grid = Grid.from_bounds(GRID["bounds"], RES, GRID["crs"])
    assert gradation_halo(cfg, grid) > 3 * side
    one = rf.build(cfg, tmp_path / "one", plot=False, outputs=OUTPUTS)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=side, client=client, plot=False,
                     outputs=OUTPUTS)
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    size, _ = read_tif(tmp_path / "tiled" / "size.tif")
    ungraded = np.min([read_tif(tmp_path / "tiled" / f"fields/{f.name}.tif")[0]
                       for f in cfg.fields], axis=0)
    ungraded = np.maximum(ungraded, cfg.size.floor or RES / 10)
    changed = size < ungraded
    assert changed.sum() > 0.1 * size.size  # gradation acts, on many tiles
    assert len({(r // side, c // side) for r, c in zip(*np.nonzero(changed))}) > 10
    # and limits the growth across every seam too (the chamfer steps are exact along axes)
    step = rate * RES * (1 + 1e-5)
    assert np.abs(np.diff(size, axis=1)).max() <= step
    assert np.abs(np.diff(size, axis=0)).max() <= step


def write_dem(path, depth, res):
    ny, nx = depth.shape
    with rasterio.open(path, "w", driver="GTiff", width=nx, height=ny, count=1,
                       dtype="float32", crs="EPSG:32634",
                       transform=from_origin(0.0, ny * res, res, res)) as dst:
        dst.write(depth.astype(np.float32), 1)


def bathymetry_config(tmp_path, dem):
    res, nx, ny = 50.0, 70, 45
    grid = {"crs": "EPSG:32634", "bounds": [0.0, 0.0, nx * res, ny * res], "resolution": res,
            "finest": res}
    ramp = {"f_min": 0.0, "f_max": 5000.0, "size_min": 100.0, "size_max": 5000.0}
    fields = [{"name": "waves", "criterion": "wavelength", "lambda_min": 10000.0, "n": 20,
               "h_ref": 100.0, **ramp},
              {"name": "slope", "criterion": "hessian", "h_ref": 100.0, "sigma": 120.0,
               **ramp}]
    return load_config(write_config(tmp_path / "b.toml", grid, fields=fields,
                                    extra=f'\n[bathymetry]\npath = "{dem}"\n'))


def bumpy_sea_bed(ny, nx, res):
    y, x = np.mgrid[0:ny, 0:nx] * res
    depth = 20.0 + 60.0 * np.exp(-((x - 1700) ** 2 + (y - 1100) ** 2) / 6e5) + x / 100.0
    depth[:, :6] = -2.0  # land: no data for the Hessian next to it
    return depth


def test_bathymetry_fields_with_stencils_across_seams_equal_the_one_process_build(
        tmp_path, client):
    write_dem(tmp_path / "dem.tif", bumpy_sea_bed(45, 70, 50.0), 50.0)
    cfg = bathymetry_config(tmp_path, "dem.tif")
    one = rf.build(cfg, tmp_path / "one", plot=False)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=16, client=client, plot=False)
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    slope, _ = read_tif(tmp_path / "one" / "criteria" / "slope.tif")
    assert np.isfinite(slope).sum() > 0.5 * slope.size  # the Hessian acts near the seams


def test_a_tile_with_bad_input_fails_the_build_naming_its_bounds(tmp_path, client):
    # a DEM that covers only the western 30 columns: the tiles east of it cannot be computed
    write_dem(tmp_path / "full.tif", bumpy_sea_bed(45, 70, 50.0), 50.0)
    write_dem(tmp_path / "west.tif", bumpy_sea_bed(45, 30, 50.0), 50.0)
    out = tmp_path / "out"
    before = rf.build(bathymetry_config(tmp_path, "full.tif"), out, plot=False)
    files = {f: (out / f).read_bytes() for f in [*before["manifest"], "build.json"]}
    with pytest.raises(TileError, match="does not cover the grid") as info:
        rf.build(bathymetry_config(tmp_path, "west.tif"), out, tiles=16, client=client)
    m = re.search(r"tile \d+ \(rows (\d+):(\d+), columns (\d+):(\d+); bounds \[([^\]]+)\]\)",
                  str(info.value))
    assert m, str(info.value)
    c0, c1 = int(m[3]), int(m[4])
    xmin, ymin, xmax, ymax = (float(v) for v in m[5].split(","))
    assert c1 > 30 and (xmin, xmax) == (c0 * 50.0, c1 * 50.0)
    assert (ymax - ymin) == (int(m[2]) - int(m[1])) * 50.0
    # the commit is one step: the previous build is there, whole
    assert {f: (out / f).read_bytes() for f in files} == files
    assert sorted(p.name for p in out.iterdir()) == sorted({f.split("/")[0] for f in files})


class KillOnce(distributed.WorkerPlugin):
    """Kills the worker process running the first tile it sees (once across the cluster: a
    marker file records it)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing" and "rasterfield-tile" in str(key):
            try:
                fd = os.open(self.marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            except FileExistsError:
                return
            os.write(fd, str(key).encode())
            os.close(fd)
            os._exit(1)


def test_a_killed_worker_has_its_tiles_rerun(tmp_path, client):
    cfg, _ = scene(tmp_path, 2)
    one = rf.build(cfg, tmp_path / "one", plot=False)
    marker = tmp_path / "killed"
    client.register_plugin(KillOnce(marker), name="kill-once")
    try:
        tiled = rf.build(cfg, tmp_path / "tiled", tiles=20, client=client, plot=False)
    finally:
        client.unregister_worker_plugin("kill-once")
    assert marker.exists()  # a worker did die, running a tile
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    client.wait_for_workers(2, timeout=60)


def test_geotiff_stream_writes_the_one_process_file_overviews_and_masks_included(tmp_path):
    g = Grid(0.0, 3000.0, 1.0, (1100, 1300), "EPSG:32634")
    rng = np.random.default_rng(0)
    values = rng.uniform(1, 100, g.shape).astype(np.float32)
    land = rng.uniform(size=g.shape) < 0.3
    land[:300, :500] = True
    write_geotiff(tmp_path / "one.tif", values, g, "size", land=land, overviews_above=256)
    with geotiff_stream(tmp_path / "tiled.tif", g, "size", land=True,
                        overviews_above=256) as s:
        for b in tile_boxes(g, 300)[::-1]:
            s.write(b, values[g.box.slices(b)], land[g.box.slices(b)])
    with rasterio.open(tmp_path / "one.tif") as a, rasterio.open(tmp_path / "tiled.tif") as b:
        assert a.profile == b.profile and a.descriptions == b.descriptions
        assert a.overviews(1) == b.overviews(1) == [2, 4, 8]
    for k in range(1, 8):  # every image file directory: the image, overviews, their masks
        with rasterio.open(f"GTIFF_DIR:{k}:{tmp_path / 'one.tif'}") as a, \
                rasterio.open(f"GTIFF_DIR:{k}:{tmp_path / 'tiled.tif'}") as b:
            np.testing.assert_array_equal(a.read(), b.read(), err_msg=f"directory {k}")


def test_streams_missing_a_tile_raise_and_leave_no_file(tmp_path):
    g = Grid(0.0, 100.0, 1.0, (40, 50), "EPSG:32634")
    boxes = tile_boxes(g, 16)
    for name, opener in (("a.tif", lambda p: geotiff_stream(p, g)),
                         ("a.structured", lambda p: structured_stream(p, g))):
        with pytest.raises(ValueError, match="cells written"), opener(tmp_path / name) as s:
            for b in boxes[:-1]:
                s.write(b, np.ones(b.shape, np.float32))
        assert not list(tmp_path.iterdir())


def test_structured_stream_equals_the_one_process_file(tmp_path):
    g = Grid(10.0, 100.0, 2.0, (37, 53), "EPSG:32634")
    values = np.random.default_rng(1).uniform(1, 5, g.shape).astype(np.float32)
    write_structured(tmp_path / "one", values, g)
    with structured_stream(tmp_path / "tiled", g) as s:
        for b in tile_boxes(g, 10)[::-1]:
            s.write(b, values[g.box.slices(b)])
    assert (tmp_path / "one").read_bytes() == (tmp_path / "tiled").read_bytes()


def test_pos_tiles_partition_the_lattice_and_gmsh_reads_the_stream(tmp_path, session):
    import gmsh

    g = Grid(0.0, 500.0, 10.0, (37, 45), "EPSG:32634")
    y, x = np.mgrid[0:g.ny, 0:g.nx]
    values = (50.0 + 30.0 * np.sin(x / 7.0) * np.cos(y / 5.0)).astype(np.float32)
    with pos_stream(tmp_path / "v.pos") as s:
        for b in tile_boxes(g, 16):
            ext = Box(b.row0, min(b.row1 + 1, g.ny), b.col0, min(b.col1 + 1, g.nx))
            s.write(*tile_quads(values[g.box.slices(ext)], g, b, 0.01))
    gmsh.merge(str(tmp_path / "v.pos"))
    quads = quads_read_by_gmsh(gmsh.view.getTags()[-1])
    assert len(quads) == s.count
    area = ((quads[:, 0:4].max(1) - quads[:, 0:4].min(1))
            * (quads[:, 4:8].max(1) - quads[:, 4:8].min(1))).sum()
    assert area == pytest.approx(450.0 * 370.0, rel=1e-12)
    assert max_rel_error_of_quads(quads, values.astype(np.float64), g) <= 0.01 + 1e-9


def test_outputs_writes_only_what_is_asked_and_the_same_numbers(tmp_path, client):
    from rasterfield.tiles import write_tiled_build

    cfg, _ = scene(tmp_path, 4)
    one = rf.build(cfg, tmp_path / "one", plot=False)
    (tmp_path / "tiled").mkdir()
    tiled = write_tiled_build(cfg, tmp_path / "tiled", 24, client=client,
                              outputs=["size.tif"])
    windows = ["windows"] if one["nesting"]["windows"] else []  # the nested levels of size.tif
    assert sorted(p.name for p in (tmp_path / "tiled").iterdir()) == ["build.json", "size.tif",
                                                                      *windows]
    assert [f for f in tiled["manifest"] if not f.startswith("windows/")] == ["size.tif"]
    assert tiled["pos"] is None
    np.testing.assert_array_equal(read_tif(tmp_path / "one" / "size.tif")[0],
                                  read_tif(tmp_path / "tiled" / "size.tif")[0])
    assert one["size"] == tiled["size"]
    with pytest.raises(ValueError, match=r"outputs \['size.tiff'\]"):
        write_tiled_build(cfg, tmp_path / "tiled", 24, client=client, outputs=["size.tiff"])


def test_tiles_out_of_reach_of_a_set_or_of_every_coastline_equal_the_one_process_build(
        tmp_path, client):
    # two islands in the north-west corner, a coast in the south-east one: most tiles have no
    # coastline in reach; the strait's two shores are never both in reach of one tile
    geoms = [shapely.Point(300, 5700).buffer(150), shapely.Point(700, 5600).buffer(120),
             shapely.LineString([(7600, -100), (8100, 400)])]
    names = ["a", "b", "se"]
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    sets = {"nw": {"ids": ["a", "b"]}, "se": {"ids": ["se"]}}
    ramp = {"f_min": 0.0, "size_min": 20.0, "size_max": 800.0}
    fields = [{"name": "coast", "criterion": "proximity", "f_max": 600.0, **ramp},
              {"name": "group", "criterion": "group", "set": "nw", "n": 2, "f_max": 300.0,
               **ramp},
              {"name": "strait", "criterion": "strait", "port": "nw", "starboard": "se",
               "n": 2, "f_max": 500.0, **ramp}]
    cfg = load_config(write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields))
    one = rf.build(cfg, tmp_path / "one", plot=False)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=16, client=client, plot=False)
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    coast, _ = read_tif(tmp_path / "tiled" / "criteria" / "coast.tif")
    assert (coast == 600.0).mean() > 0.8 and (coast < 600.0).any()


def test_bad_tile_side_or_a_client_without_tiles_is_refused_before_any_work(tmp_path, client):
    cfg, _ = scene(tmp_path, 5)
    for tiles in (0, -16, 2.5):
        with pytest.raises(ValueError, match=f"tiles must be a whole number of cells >= 1, "
                                             f"got {tiles}"):
            rf.build(cfg, tmp_path / "out", tiles=tiles, client=client)
    with pytest.raises(ValueError, match="give tiles= too"):
        rf.build(cfg, tmp_path / "out", client=client)
    assert not (tmp_path / "out").exists()


def test_stereographic_grid_with_gradation_equals_the_one_process_build(tmp_path, client):
    # lon/lat bounds: the grid's projected corners are not whole multiples of its cells, and
    # the scale factor grows to about 1.004 at the corners
    rng = np.random.default_rng(3)
    geoms, names = random_scene(rng, x0=20.0, y0=35.0, w=10.0, h=7.0, scale=1 / 150)
    write_coast(tmp_path / "coast.gpkg", geoms, names, crs="EPSG:4326")
    grid = {"crs": "stereographic", "lonlat_bounds": [20.0, 35.0, 30.0, 42.0],
            "resolution": 10000.0, "finest": 2500.0}
    sets, fields = fields_for(names, rng, f_scale=60.0)
    cfg = load_config(write_config(tmp_path / "c.toml", grid, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields,
                                   size={"gradation": 0.2}))
    one = rf.build(cfg, tmp_path / "one", plot=False)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=16, client=client, plot=False)
    assert tiled["tiles"]["count"] > 9
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    assert one["nesting"]["windows"]  # nested windows cut from a grid of unround corners


def strait_scene(tmp_path, gradation=None, min_island_area=None):
    """A strait 90 m wide (under a base cell of 100 m) running east across two tile seams
    between the south coast and a peninsula with a bend, open sea north of it with an island
    that is kept and an islet (80 m across, on a seam) too small for the size field."""
    gap = 90.0
    peninsula = shapely.Polygon([(-9000, 1000 + gap), (1200, 1000 + gap), (1700, 1000 + 1.4 * gap),
                                 (2200, 1000 + gap), (4000, 1000 + gap), (4000, 1600),
                                 (-9000, 1600)])
    geoms = [shapely.box(-9000, -9000, 9000, 1000), peninsula,
             shapely.Point(1000, 3500).buffer(250), shapely.Point(3200, 3030).buffer(40)]
    names = ["south", "north", "island", "islet"]
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    grid = {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 6400.0, 4800.0], "resolution": 100.0,
            "finest": 25.0}
    fields = [{"name": "channel", "criterion": "strait", "port": "south", "starboard": "north",
               "n": 6, "f_min": 0.0, "f_max": 600.0, "size_min": 0.0, "size_max": 600.0},
              {"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 3000.0,
               "size_min": 150.0, "size_max": 900.0}]
    extra = "" if min_island_area is None else f"\n[mesh]\nmin_island_area = {min_island_area}\n"
    return load_config(write_config(
        tmp_path / "s.toml", grid, {"path": "coast.gpkg", "id": "name"},
        {"south": {"ids": ["south"]}, "north": {"ids": ["north"]}}, fields,
        size=None if gradation is None else {"gradation": gradation}, extra=extra))


@pytest.mark.parametrize("gradation", [None, 0.3])
def test_nested_tiled_build_equals_the_one_process_build_windows_across_seams_included(
        tmp_path, client, session, gradation):
    side = 16
    cfg = strait_scene(tmp_path, gradation)
    one = rf.build(cfg, tmp_path / "one", plot=False)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=side, client=client, plot=False)
    # every GeoTIFF, the nested windows' included (same names: same order), bit for bit
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    keys = ("level", "bounds", "resolution", "shape", "parent", "size", "structured",
            "criteria", "size_min")
    assert [{k: w[k] for k in keys} for w in tiled["nesting"]["windows"]] == \
        [{k: w[k] for k in keys} for w in one["nesting"]["windows"]]
    # not vacuous: two levels, and a window across a seam
    windows = one["nesting"]["windows"]
    for w in windows:  # the Structured fast path's files too
        assert (tmp_path / "one" / w["structured"]).read_bytes() == \
            (tmp_path / "tiled" / w["structured"]).read_bytes()
    assert {w["level"] for w in windows} == {1, 2}
    seams = np.arange(side, 64, side) * 100.0
    assert any(((w["bounds"][0] < seams) & (seams < w["bounds"][2])).any() for w in windows)
    # the islet is dropped, as in one process, and counted
    assert one["islands"]["dropped_ids"] == tiled["islands"]["dropped_ids"] == ["islet"]
    assert tiled["coastlines"]["skipped"] == one["coastlines"]["skipped"]
    assert tiled["coastlines"]["kept"] == one["coastlines"]["kept"] == 3
    assert tiled["tiles"]["rounds"] == 3  # two rounds to settle the islands, then the tiles
    # size.pos: what gmsh reads at points all over and inside every window is the one-process
    # nested field (composite of its levels) within the tolerance
    grid = Grid.from_bounds([0.0, 0.0, 6400.0, 4800.0], 100.0, "EPSG:32634")
    assert_pos_is_the_nested_field(tmp_path / "one", one, tmp_path / "tiled", grid)
    assert tiled["pos"]["max_rel_error"] <= 0.01


def test_islands_dropped_by_a_fixed_area_need_no_plan_round(tmp_path, client):
    cfg = strait_scene(tmp_path, min_island_area=1e5)
    cfg = replace(cfg, grid=replace(cfg.grid, finest=100.0))  # no nesting: one round
    one = rf.build(cfg, tmp_path / "one", plot=False)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=16, client=client, plot=False)
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    assert one["islands"]["dropped_ids"] == tiled["islands"]["dropped_ids"] == ["islet"]
    assert tiled["tiles"]["rounds"] == 1


def test_boxes_planned_from_tile_clusters_and_blocks_equal_refine_boxes_of_the_whole_flag():
    from rasterfield.nesting import (ACTIVE_BLOCK, MARGIN, clusters, cut_boxes, gather,
                                     merge_boxes, needed_blocks, refine_boxes)


    rng = np.random.default_rng(0)
    grid = Grid(0.0, 1000.0, 1.0, (190, 230), "EPSG:32634")
    cuts = 0
    for trial in range(30):
        flag = np.zeros(grid.shape, bool)
        for _ in range(rng.integers(1, 12)):  # blobs and lines, some across seams
            r, c = rng.integers(0, grid.ny), rng.integers(0, grid.nx)
            h, w = rng.integers(1, 30), rng.integers(1, 30)
            flag[r:r + h, c:c + w] |= rng.uniform(size=flag[r:r + h, c:c + w].shape) < 0.3
        if trial % 2:  # a diagonal band, merged into one mostly empty box and cut
            t = np.arange(min(grid.shape))
            flag[t, (t * 1.1).astype(int) % grid.nx] = True
        side = int(rng.integers(5, 40))
        tiles = tile_boxes(grid, side)
        pieces = [b for t in tiles
                  for b in clusters(flag[grid.box.slices(t)], t.row0, t.col0)]
        needed = np.zeros((-(-grid.ny // ACTIVE_BLOCK), -(-grid.nx // ACTIVE_BLOCK)), bool)
        for t in tiles:
            gather(needed, needed_blocks(flag[grid.box.slices(t)], MARGIN, t.row0, t.col0))
        merged = merge_boxes([b.grown(MARGIN) & grid.box for b in pieces])
        got = cut_boxes(merged, needed)
        assert got == refine_boxes(flag), trial
        assert cut_boxes(merged, needed, 6) == refine_boxes(flag, halo=6), trial
        cuts += len(got) > len(merged)
    assert cuts >= 10


def test_cut_holes_keeps_the_field_outside_the_holes_and_nothing_inside():
    from rasterfield.tiles import cut_holes

    rng = np.random.default_rng(2)
    # quadrangles of a 6 x 5 lattice of unit cells merged into blocks, random corner values
    quads = [(0, 3, 0, 2), (3, 6, 0, 2), (0, 2, 2, 5), (2, 6, 2, 5)]
    records = np.zeros((len(quads), 16))
    for k, (x0, x1, y0, y1) in enumerate(quads):
        records[k, [0, 3]], records[k, [1, 2]] = x0, x1
        records[k, [4, 5]], records[k, [6, 7]] = y0, y1
        records[k, 12:16] = rng.uniform(1, 5, 4)
    holes = [(1.0, 1.0, 4.0, 3.0), (4.5, 3.5, 7.0, 6.0)]  # across quadrangle edges and beyond
    cut = cut_holes(records, holes)

    def field(recs, px, py):
        """The value at each point from the quadrangles holding it (NaN where none does)."""
        out = np.full(px.shape, np.nan)
        for r in recs:
            x0, x1, y0, y1 = r[0], r[1], r[4], r[6]
            at = (px >= x0) & (px <= x1) & (py >= y0) & (py <= y1)
            tx, ty = (px[at] - x0) / (x1 - x0), (py[at] - y0) / (y1 - y0)
            out[at] = ((r[12] * (1 - tx) + r[13] * tx) * (1 - ty)
                       + (r[15] * (1 - tx) + r[14] * tx) * ty)
        return out

    px, py = rng.uniform(0, 6, 4000), rng.uniform(0, 5, 4000)
    inside = np.zeros(px.shape, bool)
    for hx0, hy0, hx1, hy1 in holes:
        inside |= (px > hx0) & (px < hx1) & (py > hy0) & (py < hy1)
    np.testing.assert_allclose(field(cut, px[~inside], py[~inside]),
                               field(records, px[~inside], py[~inside]), rtol=1e-12)
    assert np.isnan(field(cut, px[inside], py[inside])).all()
    area = ((cut[:, 1] - cut[:, 0]) * (cut[:, 6] - cut[:, 4])).sum()
    assert area == pytest.approx(30.0 - 3 * 2 - 1.5 * 1.5, rel=1e-12)


@pytest.mark.parametrize("finest", [50.0, 25.0])
def test_clipped_sets_of_one_polygon_give_the_one_process_build(tmp_path, client, finest):
    # the fjord of test_clip: one polygon, its two shores clipped out of it; tiles cut the
    # fjord, and some hold no part of one clip or of either
    from test_clip import fjord_config

    cfg = load_config(fjord_config(tmp_path))
    cfg = replace(cfg, grid=replace(cfg.grid, finest=finest))
    one = rf.build(cfg, tmp_path / "one", plot=False)
    tiled = rf.build(cfg, tmp_path / "tiled", tiles=24, client=client, plot=False)
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    assert bool(one["nesting"]["windows"]) == (finest < 50.0)
    fjord, _ = read_tif(tmp_path / "tiled" / "criteria" / "fjord.tif")
    assert (fjord < F_MAX_FJORD).sum() > 100  # the clipped strait field acts


def test_coastlines_given_in_memory_reach_the_tiles(tmp_path, client):
    # the client reads the coastlines once and sends them: none need be in a file the workers
    # can read (here there is no file at all)
    geoms = {"south": shapely.box(-9000, -9000, 9000, 1000),
             "island": shapely.Point(2500, 3000).buffer(600)}
    raw = {"grid": {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 6400.0, 4800.0],
                    "resolution": 100.0, "finest": 100.0},
           "coastlines": {"crs": "EPSG:32634"},
           "fields": [{"name": "coast", "criterion": "proximity", "f_min": 0.0,
                       "f_max": 3000.0, "size_min": 150.0, "size_max": 900.0}]}
    one = rf.build(raw, tmp_path / "one", coastlines=geoms, plot=False)
    tiled = rf.build(raw, tmp_path / "tiled", coastlines=geoms, tiles=16, client=client,
                     plot=False)
    assert_same_build(one, tiled, tmp_path / "one", tmp_path / "tiled")
    assert tiled["coastlines"]["kept"] == 2
