"""Per-field windows and source-bounded halos (issue 10) give the numbers of the full-halo build.

The reference is the build every field used before windows: each on the whole grid grown by the
largest reach of any field (``prepare(config, windows=False)``). The transforms are exact, so
criteria and sizes must agree to the last bit on random scenes: coastlines crossing the grid edge,
just inside and just outside a field's reach, sets far apart, the alternative width (whose far set
is needed up to 2 w_max), group fields and stereographic grids. The source cells themselves are
checked against shapely's exact predicates.
"""

import json

import numpy as np
import pytest
import shapely

from rasterfield._burn import Sources, touched_cells
from rasterfield.config import load_config
from rasterfield.grid import Box, Grid
from rasterfield.inputs import prepare
from rasterfield.pipeline import build, size_grid

from conftest import write_coast, write_config

RES = 100.0
GRID = {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 8000.0, 6000.0], "resolution": RES}


def ramp(f_max, size_min=20.0, size_max=800.0):
    return {"f_min": 0.0, "f_max": f_max, "size_min": size_min, "size_max": size_max}


def random_scene(rng, x0=0.0, y0=0.0, w=8000.0, h=6000.0, scale=1.0):
    """Islands scattered over and around the box (some across its edge, some far outside) and
    two wavy coasts running out of it; returns geometries and names."""
    geoms, names = [], []
    k = rng.integers(6, 12)
    centres = rng.uniform([x0 - 0.6 * w, y0 - 0.6 * h], [x0 + 1.6 * w, y0 + 1.6 * h], (k, 2))
    for j, (cx, cy) in enumerate(centres):
        geoms.append(shapely.Point(cx, cy).buffer(rng.uniform(100, 600) * scale, quad_segs=6))
        names.append(f"i{j}")
    for j, side in enumerate(("south", "north")):
        yb = y0 + (0.35 if side == "south" else 0.6) * h + rng.uniform(-0.03, 0.03) * h
        x = np.linspace(x0 - 0.4 * w, x0 + 1.4 * w, 40)
        y = yb + rng.uniform(-0.05, 0.05) * h * np.sin(x / w * rng.uniform(3, 9))
        geoms.append(shapely.LineString(np.column_stack([x, y])))
        names.append(side)
    return geoms, names


def fields_for(names, rng, f_scale=1.0):
    """Every coastline criterion, with random ramps, on sets drawn from ``names``."""
    islands = [n for n in names if n.startswith("i")]
    rng.shuffle(islands)
    half = len(islands) // 2
    sets = {"port": {"ids": ["south"]}, "starboard": {"ids": ["north"]},
            "group": {"ids": islands[:max(2, half)]},
            "few": {"ids": islands[max(2, half):] or islands[:1]}}
    f = lambda lo, hi: float(rng.uniform(lo, hi)) * f_scale  # noqa: E731
    fields = [
        {"name": "coast", "criterion": "proximity", **ramp(f(500, 2500))},
        {"name": "few", "criterion": "proximity", "set": "few", **ramp(f(200, 1500))},
        {"name": "strait", "criterion": "strait", "port": "port", "starboard": "starboard",
         "n": int(rng.integers(3, 7)), **ramp(f(500, 900))},
        {"name": "alt", "criterion": "strait", "port": "port", "starboard": "starboard",
         "width": "alternative", "n": int(rng.integers(3, 6)), **ramp(f(500, 800))},
        {"name": "group", "criterion": "group", "set": "group", "n": int(rng.integers(2, 6)),
         **ramp(f(100, 600))},
    ]
    return sets, fields


def both(cfg):
    """The windowed build and the full-halo reference of one config."""
    windowed = size_grid(cfg, keep_fields=True, inputs=prepare(cfg, windows=True))
    full = size_grid(cfg, keep_fields=True, inputs=prepare(cfg, windows=False))
    return windowed, full


def assert_same(windowed, full):
    for a, b in zip(windowed.fields, full.fields):
        name = a.config.name
        np.testing.assert_array_equal(a.criterion, b.criterion, err_msg=f"criterion {name}")
        np.testing.assert_array_equal(a.size, b.size, err_msg=f"size {name}")
        assert a.criterion.dtype == b.criterion.dtype == np.float32
    np.testing.assert_array_equal(windowed.size, full.size)
    assert windowed.work_cells["total"] <= full.work_cells["total"]


@pytest.mark.parametrize("seed", range(6))
def test_random_scenes_match_the_full_halo_build(tmp_path, seed):
    rng = np.random.default_rng(seed)
    geoms, names = random_scene(rng)
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    sets, fields = fields_for(names, rng)
    cfg = load_config(write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields))
    windowed, full = both(cfg)
    assert_same(windowed, full)
    # not vacuous: the fields act (the two coasts cross the grid), and the windows cut work
    acting = {r.config.name for r in windowed.fields if (r.criterion < r.config.f_max).any()}
    assert {"coast", "strait", "alt"} <= acting
    assert windowed.work_cells["total"] < full.work_cells["total"]


def test_coastlines_just_inside_and_just_outside_a_fields_reach(tmp_path):
    # proximity to "edge" has reach f_max = 1000: its east line burns cells whose centres lie
    # 900 m from the last column's, its north line cells 1100 m from the first row's; the far
    # line is 1400 m out; a wide strait field keeps all of them inside the full halo
    f_max = 1000.0
    geoms = [shapely.LineString([(8870, -3000), (8870, 9000)]),
             shapely.LineString([(-3000, 7030), (11000, 7030)]),
             shapely.LineString([(-3000, 7400), (11000, 7400)]),
             shapely.LineString([(-3000, 1000), (11000, 1500)]),
             shapely.LineString([(-3000, 4000), (11000, 3500)])]
    names = ["east", "north", "far", "south", "middle"]
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    sets = {"edge": {"ids": ["east", "north"]}, "north": {"ids": ["north"]},
            "far": {"ids": ["far"]}, "port": {"ids": ["south"]},
            "starboard": {"ids": ["middle"]}}
    fields = [{"name": "edge", "criterion": "proximity", "set": "edge", **ramp(f_max)},
              {"name": "north_only", "criterion": "proximity", "set": "north", **ramp(f_max)},
              {"name": "far", "criterion": "proximity", "set": "far", **ramp(f_max)},
              {"name": "strait", "criterion": "strait", "port": "port",
               "starboard": "starboard", "n": 8, **ramp(600.0)}]
    cfg = load_config(write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields))
    windowed, full = both(cfg)
    assert_same(windowed, full)
    edge, north_only, far = windowed.fields[:3]
    np.testing.assert_allclose(edge.criterion[:, -1], 900.0, rtol=1e-6)
    assert (north_only.criterion == f_max).all()
    assert far.info["window"] is None and far.info["work_cells"] == 0
    assert (far.criterion == f_max).all()
    assert full.fields[2].info["work_cells"] > 0  # the reference did transform it


def test_halo_reaches_as_far_as_the_edge_is_from_the_coast(tmp_path):
    # a ring of coast around the whole grid, 2-4 km beyond its edges: every cell's nearest
    # coast point lies straight out from the centre, so the array must reach the ring's far
    # side of every edge (the source halo is the largest distance from the edge to the coast)
    circle = shapely.Point(4000, 3000).buffer(7000, quad_segs=64)
    ring = shapely.LineString(circle.exterior.coords)
    write_coast(tmp_path / "coast.gpkg", [ring], ["ring"])
    fields = [{"name": "coast", "criterion": "proximity", **ramp(20000.0)}]
    cfg = load_config(write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg",
                                                              "id": "name"}, {}, fields))
    windowed, full = both(cfg)
    assert_same(windowed, full)
    grid = windowed.grid
    xs, ys = np.meshgrid(grid.x, grid.y)
    exact = 7000 - np.hypot(xs - 4000, ys - 3000)
    # raster distances to source-cell centres, within half a cell diagonal of the exact ones
    assert np.abs(windowed.fields[0].criterion - exact).max() <= 0.71 * RES
    # and the array stopped well short of the 20 km reach
    assert windowed.inputs.all_array.size < 0.2 * full.inputs.all_array.size


def test_alternative_width_reads_the_far_set_up_to_twice_w_max(tmp_path):
    # w_max = 20 x 400 = 8000. Both coasts lie north of the grid, 3000 apart: from the bottom
    # row (y = 50) the port coast is 6200 away, the starboard one 9200 > w_max, and the width
    # |u - v| between the nearest points themselves is 3000, so f = 3000 / 20 = 150 there
    geoms = [shapely.LineString([(-20000, 6230), (30000, 6230)]),
             shapely.LineString([(-20000, 9230), (30000, 9230)])]
    write_coast(tmp_path / "coast.gpkg", geoms, ["port", "starboard"])
    sets = {"port": {"ids": ["port"]}, "starboard": {"ids": ["starboard"]}}
    fields = [{"name": "alt", "criterion": "strait", "port": "port", "starboard": "starboard",
               "width": "alternative", "n": 20, **ramp(400.0)}]
    cfg = load_config(write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields))
    windowed, full = both(cfg)
    assert_same(windowed, full)
    np.testing.assert_allclose(windowed.fields[0].criterion, 150.0, rtol=1e-6)


def test_sets_far_apart_get_small_windows(tmp_path):
    # two island groups in opposite corners of a large grid, each its own field
    rng = np.random.default_rng(7)
    geoms, names = [], []
    for corner, (cx, cy) in {"a": (1500, 1500), "b": (18500, 13500)}.items():
        for j in range(4):
            p = shapely.Point(cx + rng.uniform(-800, 800), cy + rng.uniform(-800, 800))
            geoms.append(p.buffer(rng.uniform(80, 200)))
            names.append(f"{corner}{j}")
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    grid = {**GRID, "bounds": [0.0, 0.0, 20000.0, 15000.0]}
    sets = {"a": {"ids": names[:4]}, "b": {"ids": names[4:]}}
    fields = [{"name": "ga", "criterion": "group", "set": "a", "n": 3, **ramp(300.0)},
              {"name": "gb", "criterion": "group", "set": "b", "n": 4, **ramp(250.0)},
              {"name": "pa", "criterion": "proximity", "set": "a", **ramp(800.0)}]
    cfg = load_config(write_config(tmp_path / "c.toml", grid, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields))
    windowed, full = both(cfg)
    assert_same(windowed, full)
    cells = windowed.grid.size
    for r in windowed.fields:
        assert r.info["work_cells"] < 0.1 * cells
    # no coastline beyond the grid: no halo in any array
    for w in windowed.inputs.windows.values():
        assert (w.array & windowed.grid.box) == w.array
    assert (windowed.inputs.all_array & windowed.grid.box) == windowed.inputs.all_array


def test_stereographic_grid_matches_the_full_halo_build(tmp_path):
    # lon/lat islands over 10 x 7 degrees: the scale factor grows to about 1.004 at the corners
    rng = np.random.default_rng(3)
    geoms, names = random_scene(rng, x0=20.0, y0=35.0, w=10.0, h=7.0, scale=1 / 150)
    write_coast(tmp_path / "coast.gpkg", geoms, names, crs="EPSG:4326")
    grid = {"crs": "stereographic", "lonlat_bounds": [20.0, 35.0, 30.0, 42.0],
            "resolution": 10000.0}
    sets, fields = fields_for(names, rng, f_scale=60.0)
    cfg = load_config(write_config(tmp_path / "c.toml", grid, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields))
    windowed, full = both(cfg)
    assert_same(windowed, full)
    assert any(r.info["window"] is not None and (r.criterion < r.config.f_max).any()
               for r in windowed.fields if r.config.criterion == "group")


def test_build_json_reports_windows_and_work_cells(tmp_path):
    rng = np.random.default_rng(11)
    geoms, names = random_scene(rng)
    write_coast(tmp_path / "coast.gpkg", geoms, names)
    sets, fields = fields_for(names, rng)
    cfg = load_config(write_config(tmp_path / "c.toml", GRID, {"path": "coast.gpkg",
                                                              "id": "name"}, sets, fields))
    build(cfg, tmp_path / "out", plot=False)
    report = json.loads((tmp_path / "out" / "build.json").read_text())
    detail = report["work_cells_detail"]
    inputs = prepare(cfg)
    grid = inputs.grid
    for f in report["fields"]:
        w = inputs.windows[f["name"]]
        # a proximity to all coastlines only reads the shared distance grid
        own = 0 if f["criterion"] == "proximity" and f["name"] == "coast" else w.array.size
        assert f["work_cells"] == own == detail["fields"][f["name"]]
        if w.box.empty:
            assert f["window"] is None
        else:
            assert f["window"]["cells"] == w.box.size
            assert f["window"]["bounds"] == list(grid.window(w.box).bounds)
    assert detail["distance_to_all"]["cells"] == inputs.all_array.size
    assert report["work_cells"] == detail["total"] == (sum(detail["fields"].values())
                                                        + inputs.all_array.size)
    assert detail["largest"] == max([*detail["fields"].values(), inputs.all_array.size])


def closed_square_cells(lines, grid, box):
    """Brute force: the cells of ``box`` whose closed square meets each line (shapely)."""
    rows, cols = np.mgrid[box.row0:box.row1, box.col0:box.col1]
    r = grid.resolution
    x0 = grid.xmin + cols.ravel() * r
    y1 = grid.ymax - rows.ravel() * r
    squares = shapely.box(x0, y1 - r, x0 + r, y1)
    return [set(zip(rows.ravel()[m], cols.ravel()[m]))
            for m in (shapely.intersects(squares, g) for g in lines)]


def test_touched_cells_are_the_closed_squares_a_line_meets():
    grid = Grid(1000.0, 9000.0, 50.0, (60, 80), "EPSG:32634")
    rng = np.random.default_rng(5)
    lines = [shapely.LineString(rng.uniform([900, 5900], [5200, 9100], (5, 2)))
             for _ in range(6)]
    # through lattice points, along cell edges, vertical, and a ring
    lines += [shapely.LineString([(1000, 9000), (3000, 8000), (5000, 7500)]),
              shapely.LineString([(1200, 8500), (4000, 8500)]),
              shapely.LineString([(2050, 6100), (2050, 8800)]),
              shapely.Point(3000, 7000).buffer(400, quad_segs=4).exterior,
              shapely.MultiLineString([[(1100, 6200), (1500, 6600)], [(4500, 6100),
                                                                      (4520, 6130)]]),
              # far longer than the box: only its cells inside the box come out
              shapely.LineString([(-1e6, 8000), (1e6, 7000)]),
              shapely.LineString([(3020, -1e6), (3090, 1e6)])]
    box = Box(-3, 63, -2, 82)
    row, col, line = touched_cells(np.array(lines, dtype=object), grid, box)
    expected = closed_square_cells(lines, grid, box)
    for k in range(len(lines)):
        got = set(zip(row[line == k].tolist(), col[line == k].tolist()))
        assert got == expected[k], f"line {k}"


def test_sources_are_the_same_in_every_window():
    grid = Grid(0.0, 5000.0, 50.0, (100, 120), "EPSG:32634")
    lines = np.array([shapely.LineString([(-500, 800), (2500, 1300), (6500, 900)]),
                      shapely.Point(1500, 3900).buffer(300).exterior,
                      shapely.Point(2600, 4200).buffer(200).exterior], dtype=object)
    whole = Box(-30, 130, -30, 150)
    sources = Sources(lines, grid, whole)
    full = sources.mask(whole)
    labels, shared_index, shared_label = sources.labels(whole, [1, 2, 0])
    for window in (Box(39, 91, -11, 132), Box(5, 50, 20, 70), Box(-30, 1, -30, 1)):
        np.testing.assert_array_equal(sources.mask(window), full[whole.slices(window)])
        sub, _, _ = sources.labels(window, [1, 2, 0])
        np.testing.assert_array_equal(sub, labels[whole.slices(window)])
    # labels: smallest of the coastlines through a cell (members [1, 2, 0] -> labels 1, 2, 3)
    expected = closed_square_cells(lines, grid, whole)
    brute = np.zeros(whole.shape, np.int32)
    for label, k in ((3, 0), (2, 2), (1, 1)):  # smallest last, so it stays
        for i, j in expected[k]:
            brute[i - whole.row0, j - whole.col0] = label
    np.testing.assert_array_equal(labels, brute)
    crossed = {}
    for label, k in ((1, 1), (2, 2), (3, 0)):
        for i, j in expected[k]:
            crossed.setdefault((i - whole.row0) * whole.shape[1] + (j - whole.col0),
                               []).append(label)
    shared = {c: max(v) for c, v in crossed.items() if len(v) > 1}
    assert dict(zip(shared_index.tolist(), shared_label.tolist())) == shared
