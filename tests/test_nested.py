"""Nested refinement windows (issue 11): equal to a uniform fine build inside each window, n
elements across a channel narrower than a base cell, every level in one .pos view, clear
errors for bad ``[grid] finest``."""

from __future__ import annotations

import json

import gmsh
import numpy as np
import pytest
import shapely
from conftest import write_coast, write_config
from scipy import sparse
from scipy.sparse import csgraph

from rasterfield import layout, nesting
from rasterfield.config import ConfigError, load_config
from rasterfield.meshing import run_mesh
from rasterfield.nesting import composite, refine_boxes
from rasterfield.pipeline import build, size_grid

CRS = "EPSG:32634"


def channel_config(tmp_path, gap, resolution, n=6, finest=None, name="c.toml", bounds=None,
                   extra_fields=()):
    """Land south of y = 0 and north of y = gap (a bend in the north shore so the channel is
    not aligned with the grid), a strait field asking for n across (f_min = size_min = 0) and a
    proximity field."""
    north = shapely.Polygon([(-20000, gap), (-1500, gap), (0, gap + 0.3 * gap),
                             (1500, gap), (20000, gap), (20000, gap + 5000),
                             (-20000, gap + 5000)])
    write_coast(tmp_path / "coast.gpkg", [shapely.box(-20000, -5000, 20000, 0), north],
                ["south", "north"])
    grid = {"crs": CRS, "bounds": bounds or [-4000.0, -1500.0, 4000.0, 1800.0],
            "resolution": resolution}
    if finest is not None:
        grid["finest"] = finest
    fields = [{"name": "channel", "criterion": "strait", "port": "south", "starboard": "north",
               "n": n, "f_min": 0.0, "f_max": 600.0, "size_min": 0.0, "size_max": 600.0},
              {"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 3000.0,
               "size_min": 150.0, "size_max": 900.0}, *extra_fields]
    return load_config(write_config(tmp_path / name, grid, {"path": "coast.gpkg", "id": "name"},
                                    {"south": {"ids": ["south"]}, "north": {"ids": ["north"]}},
                                    fields))


def test_inside_every_window_the_nested_sizes_equal_a_uniform_fine_build(tmp_path):
    base = channel_config(tmp_path, 90.0, 100.0, finest=25.0)
    nested = size_grid(base)
    assert {w.level for w in nested.windows} == {1, 2}
    xmin, _, _, ymax = nested.grid.bounds
    for level, h in ((1, 50.0), (2, 25.0)):
        # the reference: the whole grid at the level's cell size, nesting off
        uniform = size_grid(channel_config(tmp_path, 90.0, h, finest=h, name=f"u{level}.toml"))
        assert not uniform.windows
        for w in (w for w in nested.windows if w.level == level):
            r0 = round((ymax - w.grid.ymax) / h)
            c0 = round((w.grid.xmin - xmin) / h)
            ref = uniform.size[r0:r0 + w.grid.ny, c0:c0 + w.grid.nx]
            # the whole window: its halos are exact, so there is no edge effect to stay away from
            np.testing.assert_allclose(w.size, ref, rtol=2e-7, atol=0)


def test_a_channel_a_third_of_a_base_cell_wide_gets_n_elements_across(tmp_path):
    gap, n = 100.0, 6
    cfg = channel_config(tmp_path, gap, 3 * gap, n=n)
    report = run_mesh(cfg, tmp_path / "out")
    build_report = json.loads((tmp_path / "out" / layout.BUILD_JSON).read_text())
    assert build_report["nesting"]["levels"] >= 3
    across = report["elements_across"][0]
    # the narrowest sections come from the finest level: the true gap, not a cell multiple
    assert min(s["width"] for s in across["sections"]) == pytest.approx(gap, rel=1e-6)
    assert across["layers"]["min"] >= n
    # independent count: fewest mesh edges from the south to the north shore, read back from
    # mesh.msh, along the straight stretch of the channel (|x| > 2000)
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(tmp_path / "out" / layout.MESH_MSH))
        tags, coords, _ = gmsh.model.mesh.getNodes()
        _, tri = gmsh.model.mesh.getElementsByType(2)
    finally:
        gmsh.finalize()
    lookup = np.zeros(int(tags.max()) + 1, np.int64)
    lookup[tags.astype(np.int64)] = np.arange(len(tags))
    xy = coords.reshape(-1, 3)[:, :2]
    tri = lookup[tri.astype(np.int64)].reshape(-1, 3)
    e = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]),
                          axis=1), axis=0)
    straight = (np.abs(xy[:, 0]) > 2000) & (np.abs(xy[:, 0]) < 3500)
    keep = straight[e[:, 0]] & straight[e[:, 1]]
    graph = sparse.coo_matrix((np.ones(keep.sum()), e[keep].T), shape=(len(xy),) * 2)
    south = np.flatnonzero(straight & (np.abs(xy[:, 1]) < 1e-6))
    north = np.flatnonzero(straight & (np.abs(xy[:, 1] - gap) < 1e-6))
    hops = csgraph.dijkstra(graph, directed=False, unweighted=True, indices=south,
                            min_only=True)
    assert hops[north].min() >= n


def test_the_mesher_judges_the_coast_against_the_nested_sizes_not_the_base_floor(tmp_path):
    # a channel 100 wide on a 300 m grid, n = 6: 16.7 m across it, below the base floor of 30 m
    gap, n = 100.0, 6
    cfg = channel_config(tmp_path, gap, 3 * gap, n=n)
    report = build(cfg, tmp_path / "out", plot=False)
    from rasterfield.io.geotiff import read_geotiff
    from rasterfield.grid import bilinear
    from rasterfield.nesting import nested_size_at

    size, grid = read_geotiff(tmp_path / "out" / layout.SIZE_TIF)
    size_at = nested_size_at(tmp_path / "out", report, size, grid)
    x = np.linspace(2000.0, 3500.0, 7)  # the straight stretch, mid-channel
    y = np.full_like(x, gap / 2)
    assert bilinear(size, grid, x, y).min() >= 0.1 * 3 * gap * (1 - 1e-6)
    # w / n of the true gap, to the finest level's width error (1.42 cells of 300 / 32)
    np.testing.assert_allclose(size_at(x, y), gap / n, atol=1.42 * 3 * gap / 32 / n)
    # no windows: the mesher reads the base grid alone
    flat = channel_config(tmp_path, gap, 3 * gap, n=n, finest=3 * gap, name="flat.toml")
    assert nested_size_at(tmp_path / "flat", build(flat, tmp_path / "flat", plot=False),
                          size, grid) is None


def test_without_nesting_the_same_channel_gets_fewer_than_n(tmp_path):
    gap, n = 100.0, 6
    cfg = channel_config(tmp_path, gap, 3 * gap, n=n, finest=3 * gap)
    report = run_mesh(cfg, tmp_path / "out")
    assert json.loads((tmp_path / "out" / layout.BUILD_JSON).read_text())["nesting"][
        "levels"] == 0
    layers = report["elements_across"][0]["layers"]
    # the base grid's floor (a tenth of 300 m) and its width error leave the channel short
    assert layers is None or layers["min"] < n


def test_size_pos_holds_every_level_as_gmsh_reads_it(tmp_path):
    cfg = channel_config(tmp_path, 90.0, 100.0, finest=25.0)
    report = build(cfg, tmp_path / "out", pos_tolerance=0.01, plot=False)
    result = size_grid(cfg)
    levels = [(result.size, result.grid)] + [(w.size, w.grid) for w in result.windows]
    rng = np.random.default_rng(3)
    xmin, ymin, xmax, ymax = result.grid.bounds
    # points all over, and many inside the windows
    pts = [rng.uniform([xmin, ymin], [xmax, ymax], (400, 2))]
    for w in result.windows:
        b = w.grid.bounds
        pts.append(rng.uniform(b[:2], b[2:], (100, 2)))
    pts = np.concatenate(pts)
    expected = composite(levels, pts[:, 0], pts[:, 1])
    gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.merge(str(tmp_path / "out" / layout.SIZE_POS))
        tag = gmsh.view.getTags()[-1]
        got = np.array([gmsh.view.probe(tag, x, y, 0.0)[0][0] for x, y in pts])
    finally:
        gmsh.finalize()
    assert report["pos"]["levels"][0]["cells"] < result.grid.size
    np.testing.assert_allclose(got, expected, rtol=0.0101)


def test_build_json_lists_every_window_with_level_bounds_resolution_and_file(tmp_path):
    cfg = channel_config(tmp_path, 90.0, 100.0, finest=25.0)
    report = build(cfg, tmp_path / "out", plot=False)
    nesting = report["nesting"]
    assert nesting["finest"] == 25.0 and nesting["levels"] == 2
    from rasterfield.io.geotiff import read_geotiff

    for w in nesting["windows"]:
        values, grid = read_geotiff(tmp_path / "out" / w["size"])
        assert grid.resolution == w["resolution"] == 100.0 / 2 ** w["level"]
        assert list(grid.bounds) == pytest.approx(w["bounds"])
        assert w["size"] in report["manifest"]
        # each level floors at a tenth of its own cell size
        assert values.min() >= np.float32(w["resolution"] / 10)


def test_finest_defaults_to_a_32nd_of_the_resolution_and_equal_to_it_turns_nesting_off(
        tmp_path):
    on = size_grid(channel_config(tmp_path, 90.0, 100.0))
    assert on.finest == pytest.approx(100.0 / 32)
    assert on.windows and max(w.grid.resolution for w in on.windows) <= 50.0
    off = size_grid(channel_config(tmp_path, 90.0, 100.0, finest=100.0, name="off.toml"))
    assert not off.windows
    np.testing.assert_array_equal(on.size, off.size)  # the base level does not change


def test_the_structured_background_holds_every_level_as_the_pos_does(tmp_path):
    # the channel a third of a base cell wide: one Structured field per level, each raised
    # outside its window and inside its children (Box fields), their Min
    gap, n = 100.0, 6
    cfg = channel_config(tmp_path, gap, 3 * gap, n=n)
    pos = run_mesh(cfg, tmp_path / "out", figures=False)
    structured = run_mesh(cfg, tmp_path / "out", background="structured", figures=False)
    assert structured["build_reused"] and structured["background"] == "structured"
    built = json.loads((tmp_path / "out" / layout.BUILD_JSON).read_text())
    assert built["nesting"]["levels"] >= 3
    for w in built["nesting"]["windows"]:
        assert w["structured"] in built["manifest"]
    # n across from the finest level (the base grid alone gives fewer, test below), and no
    # fine level leaking beyond its window (the same number of triangles as the .pos gives)
    assert structured["elements_across"][0]["layers"]["min"] >= n
    assert structured["triangles"] == pytest.approx(pos["triangles"], rel=0.03)


@pytest.mark.parametrize("value, match", [
    (200.0, "finest .*must not exceed resolution"),
    (0.0, "finest"),
    (-5.0, "finest"),
    ('"fine"', "finest"),
])
def test_bad_finest_is_a_clear_error_naming_the_key(tmp_path, value, match):
    path = tmp_path / "bad.toml"
    path.write_text(f'[grid]\ncrs = "{CRS}"\nbounds = [0, 0, 1000, 1000]\nresolution = 100\n'
                    f'finest = {value}\n[[fields]]\nname = "c"\ncriterion = "proximity"\n'
                    'f_min = 0\nf_max = 10\nsize_min = 1\nsize_max = 2\n'
                    '[coastlines]\npath = "x.gpkg"\n')
    with pytest.raises(ConfigError, match=match):
        load_config(path)


def _cover(boxes, shape):
    cover = np.zeros(shape, int)
    for b in boxes:
        cover[b.row0:b.row1, b.col0:b.col1] += 1
    return cover


def test_refine_boxes_are_disjoint_and_hold_every_flagged_cell_with_its_margin():
    rng = np.random.default_rng(5)
    flag = rng.random((120, 90)) > 0.997
    cover = _cover(refine_boxes(flag, margin=3), flag.shape)
    assert cover.max() == 1  # disjoint
    rows, cols = np.nonzero(flag)
    for r, c in zip(rows, cols):  # brute force: the margin around every flagged cell
        assert (cover[max(0, r - 3):r + 4, max(0, c - 3):c + 4] == 1).all()


@pytest.mark.parametrize("margin", [0, 3, 4])
def test_a_long_diagonal_band_is_cut_into_disjoint_windows_that_hold_it_with_its_margin(
        margin, monkeypatch):
    """One merged box would hold a diagonal coast's band and the empty triangles on either side
    of it: the cut windows hold every flagged cell with its margin (brute force), each once,
    in a small part of the box. With a halo that dwarfs the box, cutting does not pay and the
    box stays whole, unless it is larger than CUT_ABOVE (here lowered to windows of 64 x 64 of
    the band's cells)."""
    from scipy import ndimage

    rng = np.random.default_rng(7)
    shape = (900, 1300)
    flag = np.zeros(shape, bool)
    t = np.arange(850)
    col = (t * 1.4 + 10 * np.sin(t / 40)).astype(int)
    for k in (-1, 0, 1):  # three cells wide: one 8-connected band
        flag[t + 20, col + k + 1] = True
    flag |= rng.random(shape) > 0.99995  # a few strays
    boxes = refine_boxes(flag, margin=margin)  # no halo
    cover = _cover(boxes, shape)
    assert cover.max() == 1
    needed = ndimage.binary_dilation(flag, np.ones((2 * margin + 1,) * 2, bool))
    assert (cover[needed] == 1).all()
    merged = nesting.merge_boxes([nesting.Box(r, r + 1, c, c + 1).grown(margin)
                                  & nesting.Box(0, shape[0], 0, shape[1])
                                  for r, c in zip(*np.nonzero(flag))])
    largest = max(b.size for b in merged)
    assert len(boxes) > 10 and cover.sum() < 0.2 * largest, (len(boxes), cover.sum(), largest)
    assert refine_boxes(flag, margin=margin, halo=5000) == merged
    monkeypatch.setattr(nesting, "CUT_ABOVE", 4 * 64 * 64)
    forced = refine_boxes(flag, margin=margin, halo=5000)
    assert len(forced) > len(merged)
    assert (_cover(forced, shape)[needed] == 1).all() and _cover(forced, shape).max() == 1


def test_a_diagonal_channel_gets_cut_windows_equal_to_a_uniform_fine_build(tmp_path):
    """A channel 90 m wide across a 20 x 12 km grid of 100 m cells, at 31 degrees: its band of
    under-resolved cells, merged into one box, would be most of the grid. The field's reach
    (w_max = 900 m) is small beside the box, so the windows are cut (written to build.json,
    disjoint, about half the grid) and inside each the sizes are those of the whole grid
    built at 50 m."""
    gap, slope = 90.0, 0.6
    up = gap * (1 + slope ** 2) ** 0.5  # vertical offset of the north shore
    south = shapely.Polygon([(-30000, -30000 * slope), (30000, 30000 * slope), (30000, -30000)])
    north = shapely.Polygon([(-30000, -30000 * slope + up), (30000, 30000 * slope + up),
                             (-30000, 30000)])
    write_coast(tmp_path / "coast.gpkg", [south, north], ["south", "north"])

    def config(h, name):
        fields = [{"name": "channel", "criterion": "strait", "port": "south",
                   "starboard": "north", "n": 6, "f_min": 0.0, "f_max": 150.0,
                   "size_min": 0.0, "size_max": 150.0}]
        return load_config(write_config(
            tmp_path / name, {"crs": CRS, "bounds": [-10000.0, -6000.0, 10000.0, 6000.0],
                              "resolution": h, "finest": 50.0},
            {"path": "coast.gpkg", "id": "name"},
            {"south": {"ids": ["south"]}, "north": {"ids": ["north"]}}, fields))

    report = build(config(100.0, "c.toml"), tmp_path / "out", plot=False)
    windows = report["nesting"]["windows"]
    assert len(windows) > 3 and {w["level"] for w in windows} == {1}
    cover = np.zeros((120 * 2, 200 * 2), int)  # 50 m cells of the grid
    from rasterfield.io.geotiff import read_geotiff

    uniform = size_grid(config(50.0, "u.toml"))
    for w in windows:
        values, grid = read_geotiff(tmp_path / "out" / w["size"])
        r0, c0 = round((6000.0 - grid.ymax) / 50.0), round((grid.xmin + 10000.0) / 50.0)
        cover[r0:r0 + grid.ny, c0:c0 + grid.nx] += 1
        np.testing.assert_allclose(values, uniform.size[r0:r0 + grid.ny, c0:c0 + grid.nx],
                                   rtol=2e-7, atol=0)
    assert cover.max() == 1 and cover.sum() < 0.6 * cover.size, cover.sum() / cover.size


def test_a_compact_cluster_keeps_its_one_box():
    flag = np.zeros((200, 300), bool)
    flag[50:90, 100:170] = np.random.default_rng(1).random((40, 70)) > 0.5
    flag[50, 100] = flag[89, 169] = True
    assert refine_boxes(flag) == [nesting.Box(50 - nesting.MARGIN, 90 + nesting.MARGIN,
                                              100 - nesting.MARGIN, 170 + nesting.MARGIN)]


def test_a_margin_wider_than_a_block_is_refused():
    with pytest.raises(ValueError, match="margin 9"):
        nesting.needed_blocks(np.ones((4, 4), bool), 9)


def test_compare_reports_each_level_against_the_exact_field_within_its_bound(tmp_path):
    from rasterfield.comparison import run_compare

    cfg = channel_config(tmp_path, 90.0, 100.0, finest=25.0)
    report = run_compare(cfg, tmp_path / "out", points=3000)
    levels = report["nesting"]
    assert [e["level"] for e in levels] == [1, 2]
    for e in levels:
        assert e["resolution"] == 100.0 / 2 ** e["level"] and e["points"] > 500
        assert e["within_bound"] and e["criteria"]["channel"]["within_bound"]
        # in the level's own pixels: the error shrinks with the cell size
        assert e["size_error_away_from_cutoff"]["max"] <= e["bound_px"] * e["resolution"]


def test_gradation_holds_within_every_level_and_across_window_edges_to_a_parent_cell(
        tmp_path):
    rate = 0.2
    cfg = channel_config(tmp_path, 90.0, 100.0, finest=25.0)
    graded = load_config(write_config(
        tmp_path / "graded.toml", {**cfg.raw["grid"]}, cfg.raw["coastlines"], cfg.raw["sets"],
        cfg.raw["fields"], size={"gradation": rate}))

    def steps(result):
        """The nested field as gmsh reads it, on a lattice of half the finest cell over the
        windows and 300 m around them (inside the grid): |differences| between neighbours
        along y, split into those within one level and those across a window edge."""
        levels = [(result.size, result.grid)] + [(w.size, w.grid) for w in result.windows]
        xmin, ymin, xmax, ymax = result.grid.bounds
        b = np.array([w.grid.bounds for w in result.windows])
        xs = np.arange(max(b[:, 0].min() - 300, xmin + 1), min(b[:, 2].max() + 300, xmax - 1),
                       STEP)
        ys = np.arange(max(b[:, 1].min() - 300, ymin + 1), min(b[:, 3].max() + 300, ymax - 1),
                       STEP)
        xx, yy = np.meshgrid(xs, ys)
        s = composite(levels, xx.ravel(), yy.ravel()).reshape(xx.shape)
        level = np.zeros(xx.shape, int)
        for w in result.windows:
            x0, y0, x1, y1 = w.grid.bounds
            level[(xx >= x0) & (xx <= x1) & (yy >= y0) & (yy <= y1)] = w.level
        d = np.abs(np.diff(s, axis=0))
        seam = level[1:] != level[:-1]
        return d[~seam], d[seam]

    STEP = 12.5
    within, across = steps(size_grid(graded))
    assert across.size
    assert within.max() <= rate * STEP * 1.0001
    # a window edge may step by what bilinear reading of the parent's graded cells adds
    assert across.max() <= rate * (STEP + 100.0)
    steep, _ = steps(size_grid(cfg))
    assert steep.max() > 1.5 * rate * STEP  # ungraded, the same lattice is steeper
