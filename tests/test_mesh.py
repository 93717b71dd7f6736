"""Meshing with gmsh from the size grid: elements across straits, conformity, backgrounds,
physical groups, refusals."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import shapely
from conftest import read_msh, write_coast, write_config
from scipy import sparse
from scipy.sparse import csgraph

from rasterfield.coastlines import _as_coastlines
from rasterfield.geometry import GeometryError, Piece, SeaGeometry, sea_geometry
from rasterfield.grid import Grid
from rasterfield.io.structured import write_structured
from rasterfield.gmsh_driver import mesh_sea
from rasterfield.mesh_report import (MeshError, _coast_nodes, _cut_reason, _graph, _hops,
                                     _layers, check_boundary, format_report)
from rasterfield.meshing import run_mesh

CRS = "EPSG:32634"


def unique_edges(tri):
    e = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    return np.unique(e, axis=0)


@pytest.fixture
def strait(tmp_path):
    """Land south of y = 0 and north of y = gap; a strait field asking for n = 10 across."""
    gap = 1000.0
    write_coast(tmp_path / "coast.gpkg", [shapely.box(-20000, -5000, 20000, 0),
                                          shapely.box(-20000, gap, 20000, gap + 5000)],
                ["south", "north"])
    cfg = write_config(
        tmp_path / "strait.toml",
        {"crs": CRS, "bounds": [-5000.0, -2000.0, 5000.0, 3000.0], "resolution": 50.0},
        {"path": "coast.gpkg", "id": "name"},
        {"south": {"ids": ["south"]}, "north": {"ids": ["north"]}},
        [{"name": "channel", "criterion": "strait", "port": "south", "starboard": "north",
          "n": 10, "f_min": 10.0, "f_max": 1000.0, "size_min": 10.0, "size_max": 1000.0}])
    return cfg, gap


@pytest.fixture
def island(tmp_path):
    """A round island in open sea with a smooth proximity ramp: size = 150 + 0.10625 d."""
    centre, radius = (10000.0, 10000.0), 2000.0
    write_coast(tmp_path / "isle.gpkg", [shapely.Point(centre).buffer(radius, 256)], ["isle"])
    cfg = write_config(
        tmp_path / "isle.toml",
        {"crs": CRS, "bounds": [0.0, 0.0, 20000.0, 20000.0], "resolution": 50.0},
        {"path": "isle.gpkg", "id": "name"}, {},
        [{"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 8000.0,
          "size_min": 150.0, "size_max": 1000.0}])
    return cfg, centre, radius


def test_channel_has_at_least_n_elements_across_at_its_narrowest(strait, tmp_path):
    cfg, gap = strait
    report = run_mesh(cfg, tmp_path / "out")
    across = report["elements_across"][0]
    assert across["name"] == "channel" and across["sections"]
    assert across["layers"]["min"] >= 10
    for section in across["sections"]:
        assert section["width"] == pytest.approx(gap, rel=1e-6)
    # independent count: fewest mesh edges from the south coast to the north coast, away from
    # the open ends, by breadth-first search over the mesh read back from mesh.msh
    xy, tri, _ = read_msh(tmp_path / "out" / "mesh.msh")
    e = unique_edges(tri)
    inner = np.abs(xy[:, 0]) < 4000
    keep = inner[e[:, 0]] & inner[e[:, 1]]
    graph = sparse.coo_matrix((np.ones(keep.sum()), e[keep].T), shape=(len(xy),) * 2)
    south = np.flatnonzero(inner & (np.abs(xy[:, 1]) < 1e-6))
    north = np.flatnonzero(inner & (np.abs(xy[:, 1] - gap) < 1e-6))
    hops = csgraph.dijkstra(graph, directed=False, unweighted=True, indices=south,
                            min_only=True)
    assert hops[north].min() >= 10


def test_size_conformity_median_is_near_one_on_a_smooth_field(island, tmp_path):
    cfg, centre, radius = island
    report = run_mesh(cfg, tmp_path / "out")
    assert 0.8 <= report["size_conformity"]["median"] <= 1.25
    # independent: edge length over the analytic size at the midpoint, from mesh.msh
    xy, tri, _ = read_msh(tmp_path / "out" / "mesh.msh")
    e = unique_edges(tri)
    mid = xy[e].mean(axis=1)
    d = np.clip(np.hypot(mid[:, 0] - centre[0], mid[:, 1] - centre[1]) - radius, 0, 8000)
    ratio = np.hypot(*(xy[e[:, 1]] - xy[e[:, 0]]).T) / (150.0 + (1000.0 - 150.0) / 8000.0 * d)
    assert 0.8 <= np.median(ratio) <= 1.25
    assert report["size_conformity"]["median"] == pytest.approx(np.median(ratio), abs=0.03)


def test_backgrounds_give_triangle_counts_within_ten_percent(island, tmp_path):
    cfg, _, _ = island
    kinds = ["pos", "structured"]
    try:
        import rasterfield.exact  # noqa: F401
        kinds.append("exact")
    except ImportError:
        pass
    counts = {k: run_mesh(cfg, tmp_path / "out", background=k)["triangles"] for k in kinds}
    assert max(counts.values()) <= 1.1 * min(counts.values()), counts


def test_mesh_file_has_the_coast_open_and_sea_physical_groups(island, tmp_path):
    cfg, _, _ = island
    report = run_mesh(cfg, tmp_path / "out", algorithm="delaunay")
    xy, tri, groups = read_msh(tmp_path / "out" / "mesh.msh")
    assert set(groups) == {"coast", "open", "sea"}
    assert groups["sea"] == len(tri) == report["triangles"]
    assert groups["coast"] > 0 and groups["open"] > 0
    assert len(np.unique(tri)) == report["nodes"]
    assert (tmp_path / "out" / "mesh.png").stat().st_size > 0
    assert json.loads((tmp_path / "out" / "mesh.json").read_text())["algorithm"] == "delaunay"
    assert "triangles" in format_report(report)


def test_build_is_reused_when_the_config_is_unchanged(island, tmp_path):
    cfg, _, _ = island
    first = run_mesh(cfg, tmp_path / "out")
    second = run_mesh(cfg, tmp_path / "out", background="structured")
    assert not first["build_reused"] and second["build_reused"]


def test_figures_drawn_in_their_own_process_are_in_the_build_manifest(island, tmp_path):
    """From a cold folder, size.png and mesh.png are drawn in the drawing process while the
    mesh is made; size.png is in build.json's manifest, so the build is reused as complete."""
    from rasterfield.config import load_config
    from rasterfield.meshing import reusable

    cfg, _, _ = island
    out = tmp_path / "out"
    report = run_mesh(cfg, out)
    assert report["stages_beside"] == ["write size.png", "frame of mesh.png", "figure"]
    assert all(report["timings_s"][k] > 0 for k in report["stages_beside"])
    built = json.loads((out / "build.json").read_text())
    assert "size.png" in built["manifest"] and "size.png" in built["outputs"]
    for png in ("size.png", "mesh.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert reusable(out, load_config(cfg)) == (True, "reused")
    (out / "size.png").write_bytes(b"not the figure")
    assert not reusable(out, load_config(cfg))[0]


def _exit_3(png):
    """A figure whose drawing process dies (pickled by name, imported there)."""
    import os

    os._exit(3)


def _divide_by_zero(png):
    return 1 / 0


def test_a_drawing_process_that_dies_is_a_clear_error(tmp_path):
    from rasterfield._drawer import Drawer
    from rasterfield.timing import Timings

    with pytest.raises(RuntimeError, match=r"drawing process ended \(exit code 3\)"):
        with Drawer(Timings()) as drawer:
            drawer.submit("figure", _exit_3, tmp_path / "x.png")
    assert not list(tmp_path.iterdir())


def test_a_script_without_a_main_guard_meshes_with_its_figures(island, tmp_path):
    """The drawing process is a plain child, not a multiprocessing worker that would run the
    caller's script again."""
    import subprocess
    import sys

    cfg, _, _ = island
    script = tmp_path / "script.py"
    out = str(tmp_path / "o")
    script.write_text(f"import rasterfield\nrasterfield.mesh({str(cfg)!r}, {out!r})\n"
                      "print('meshed once')\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.count("meshed once") == 1
    assert (tmp_path / "o" / "mesh.png").is_file() and (tmp_path / "o" / "size.png").is_file()


def test_a_figure_failing_in_the_drawing_process_fails_the_mesh_and_leaves_nothing(
        island, tmp_path, monkeypatch):
    from rasterfield._drawer import Drawer

    cfg, _, _ = island
    real = Drawer.submit

    def failing(self, stage, fn, path, *args, **kwargs):
        if stage == "figure":  # 1 / 0 in the drawing process
            return real(self, stage, _divide_by_zero, path)
        return real(self, stage, fn, path, *args, **kwargs)

    monkeypatch.setattr(Drawer, "submit", failing)
    with pytest.raises(ZeroDivisionError):
        run_mesh(cfg, tmp_path / "out")
    assert list((tmp_path / "out").rglob("*")) == []


def bad_config(tmp_path, land, bounds=None):
    write_coast(tmp_path / "bad.gpkg", land, [f"c{k}" for k in range(len(land))])
    extra = f"\n[mesh]\nbounds = {list(bounds)}\n" if bounds else ""
    return write_config(
        tmp_path / "bad.toml",
        {"crs": CRS, "bounds": [0.0, 0.0, 10000.0, 10000.0], "resolution": 100.0},
        {"path": "bad.gpkg", "id": "name"}, {},
        [{"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 2000.0,
          "size_min": 200.0, "size_max": 1000.0}], extra=extra)


@pytest.mark.parametrize("case, land, bounds, message", [
    ("self-intersecting coastline",
     [shapely.Polygon([(2000, 2000), (4000, 4000), (4000, 2000), (2000, 4000)])], None,
     r"'c0'.*Self-intersection"),
    ("domain that holds no sea", [shapely.box(-100, -100, 10100, 10100)], None, "holds no sea"),
    ("size grid that does not cover the domain", [shapely.box(4000, 4000, 5000, 5000)],
     (0.0, 0.0, 10000.0, 12000.0), "does not cover the mesh domain"),
])
def test_bad_geometry_is_a_clear_error_and_leaves_no_mesh_file(tmp_path, case, land, bounds,
                                                              message):
    with pytest.raises(GeometryError, match=message):
        run_mesh(bad_config(tmp_path, land, bounds), tmp_path / "out")
    assert not (tmp_path / "out" / "mesh.msh").exists()


def cape_and_rock(tmp_path):
    """A triangular cape given by its three corners and a round rock 100 m off its east side, in
    a 10 km box, with a uniform size of 500 and its Structured file."""
    grid = Grid.from_bounds((0, 0, 10000, 10000), 100, CRS)
    size = np.full(grid.shape, 500.0, np.float32)
    write_structured(tmp_path / "size.structured", size, grid)
    cape = np.array([(2000, 2000), (6000, 2000), (4000, 5000), (2000, 2000)], float)
    normal = np.array([3000, 2000]) / np.hypot(3000, 2000)
    rock = shapely.Point(np.array([5000, 3500]) + 700 * normal).buffer(600, 16)
    assert shapely.Polygon(cape).distance(rock) == pytest.approx(100, abs=0.01)
    return grid, size, cape, np.asarray(rock.exterior.coords)


def test_crossing_boundary_meshes_are_refused_naming_the_coastlines(tmp_path):
    # handed to gmsh as they are, the cape's three corners make a spline that bulges across
    # the rock, so the two 1D meshes cross
    grid, size, cape, rock = cape_and_rock(tmp_path)
    box = np.array([(0, 0), (10000, 0), (10000, 10000), (0, 10000), (0, 0)], float)
    geometry = SeaGeometry((0, 0, 10000, 10000), [
        Piece("open", box), Piece("coast", cape, ("cape",)), Piece("coast", rock, ("rock",))],
        [[[0], [1], [2]]])
    with pytest.raises(MeshError, match="cape / rock at x="):
        mesh_sea(geometry, size, grid, tmp_path / "mesh.msh", background="structured",
                 files=tmp_path)
    assert not (tmp_path / "mesh.msh").exists()


def test_sea_geometry_densifies_coasts_so_the_same_cape_and_rock_mesh(tmp_path):
    grid, size, cape, rock = cape_and_rock(tmp_path)
    land = np.array([shapely.Polygon(cape), shapely.Polygon(rock)], dtype=object)
    # (corner_angle=None: the thin-feature treatment would join the rock to the cape)
    geometry = sea_geometry(_as_coastlines(land, ["cape", "rock"], "test"), size, grid,
                            corner_angle=None)
    assert geometry.close and geometry.points_added > 0
    mesh = mesh_sea(geometry, size, grid, tmp_path / "mesh.msh", background="structured",
                    files=tmp_path)
    # no fold: the triangles tile the sea, their areas summing to its area
    xy, tri, _ = read_msh(tmp_path / "mesh.msh")
    a, b, c = (xy[tri[:, k]] for k in range(3))
    area = 0.5 * np.abs((b - a)[:, 0] * (c - a)[:, 1] - (b - a)[:, 1] * (c - a)[:, 0])
    sea = 1e8 - shapely.union(shapely.Polygon(cape), shapely.Polygon(rock)).area
    assert area.sum() == pytest.approx(sea, rel=0.01)
    assert len(tri) == len(mesh.triangles)


def test_check_boundary_flags_crossing_and_overlapping_edges_only():
    geometry = sea_geometry(None, np.ones((2, 2), np.float32),
                            Grid.from_bounds((0, 0, 2, 2), 1, CRS))
    xy = np.array([[0, 0], [2, 0], [1, -1], [1, 1], [3, 0], [1, 0.0]])
    piece = np.zeros(2, np.int64)
    check_boundary(xy, np.array([[0, 1], [1, 4]]), piece, geometry)  # chain: fine
    with pytest.raises(MeshError, match="1 pair"):
        check_boundary(xy, np.array([[0, 1], [2, 3]]), piece, geometry)  # an X
    with pytest.raises(MeshError, match="1 pair"):
        check_boundary(xy, np.array([[0, 1], [5, 1]]), piece, geometry)  # folds back on itself


def test_demo_is_meshed_with_its_strait_and_group_reported(tmp_path):
    demo = resources.files("rasterfield") / "data" / "demo.toml"
    with resources.as_file(demo) as cfg:
        report = run_mesh(cfg, tmp_path / "demo", algorithm="delaunay")
    assert report["triangles"] > 10000
    assert {e["name"] for e in report["elements_across"]} == {"euripus", "islands"}
    assert 0.8 <= report["size_conformity"]["median"] <= 1.25
    _, tri, groups = read_msh(Path(tmp_path / "demo" / "mesh.msh"))
    assert set(groups) == {"coast", "open", "sea"} and len(tri) == report["triangles"]


def rock_in_bay(tmp_path, background):
    """A round bay of radius 2 km with a round rock 70 m off its shore, under a uniform size of
    3500 (the gap is 0.02 x size): the bay's 1D edges, chords of its arc, cut through the rock
    (refused before the refinement)."""
    s = 3500.0
    bay = shapely.box(-1000, -1000, 11000, 5000).difference(
        shapely.Point(5000, 5000).buffer(2000, 64))
    r0 = 2000 - 0.02 * s - 0.3 * s
    rock = shapely.Point(5000 + r0 * np.sin(0.5), 5000 - r0 * np.cos(0.5)).buffer(0.3 * s, 16)
    assert bay.distance(rock) == pytest.approx(0.02 * s, rel=0.01)
    write_coast(tmp_path / "bay.gpkg", [bay, rock], ["bay", "rock"])
    cfg = write_config(
        tmp_path / "bay.toml",
        {"crs": CRS, "bounds": [0.0, 0.0, 10000.0, 10000.0], "resolution": 100.0},
        {"path": "bay.gpkg", "id": "name"}, {},
        [{"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 1000.0,
          "size_min": s, "size_max": s}],
        # the refinement is the fallback for gaps the thin-feature treatment keeps (straits):
        # test it without the treatment (corner_angle = 0), which would join the rock to the bay
        extra="\n[mesh]\nmin_island_area = 0.0\ncorner_angle = 0.0\n")
    return run_mesh(cfg, tmp_path / background, background=background)


@pytest.mark.parametrize("background", ["structured", "exact"])
def test_coasts_closer_than_the_size_are_refined_until_their_1d_meshes_do_not_cross(
        tmp_path, background):
    report = rock_in_bay(tmp_path, background)
    refined = report["boundary_refinement"]
    assert refined["places"] >= 1 and refined["retries"] >= 1
    assert {"bay", "rock"} & set(refined["first"][0]["names"])
    # independent: no two coast edges of mesh.msh meet except at a shared node ...
    xy, tri, _ = read_msh(tmp_path / background / "mesh.msh")
    e = unique_edges(tri)
    tri_edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, once = np.unique(tri_edges, axis=0, return_counts=True)
    border = e[once == 1]
    lines = shapely.linestrings(xy[border])
    a, b = shapely.STRtree(lines).query(lines, predicate="intersects")
    a, b = a[a < b], b[a < b]
    assert (border[a][:, :, None] == border[b][:, None, :]).any(axis=(1, 2)).all()
    # ... and no triangle is folded over (gmsh orients a plane surface's triangles alike)
    p, q, r = (xy[tri[:, k]] for k in range(3))
    signed = (q - p)[:, 0] * (r - p)[:, 1] - (q - p)[:, 1] * (r - p)[:, 0]
    assert (signed > 0).all() or (signed < 0).all()


def test_hops_equal_scipy_shortest_paths_on_random_graphs():
    # reference: scipy's unweighted Dijkstra on the subgraph of the allowed nodes
    from types import SimpleNamespace

    from scipy import sparse
    from scipy.sparse import csgraph

    rng = np.random.default_rng(5)
    for trial in range(30):
        n = int(rng.integers(5, 200))
        edges = np.unique(np.sort(rng.integers(0, n, (2 * n, 2)), axis=1), axis=0)
        edges = edges[edges[:, 0] != edges[:, 1]]
        allowed = rng.random(n) < 0.8
        src = rng.choice(n, 3, replace=False)
        dst = rng.choice(n, 3, replace=False)
        dst = dst[allowed[dst]]
        got = _hops(_graph(SimpleNamespace(xy=np.zeros((n, 2))), edges), allowed, src, dst)
        keep = np.flatnonzero(allowed)
        where = np.full(n, -1)
        where[keep] = np.arange(keep.size)
        e = edges[allowed[edges].all(axis=1)]
        g = sparse.coo_matrix((np.ones(len(e)), (where[e[:, 0]], where[e[:, 1]])),
                              shape=(keep.size, keep.size))
        starts = where[src[allowed[src]]]
        if not starts.size or not dst.size:
            assert got is None
            continue
        d = csgraph.dijkstra(g, directed=False, unweighted=True, indices=starts, min_only=True)
        best = d[where[dst]].min()
        assert got == (int(best) if np.isfinite(best) else None), trial


def test_layers_count_from_the_two_coasts_of_the_section_not_an_island_between(tmp_path):
    # a channel 1000 wide under a uniform size of 100 with a rock inside the corridor of the
    # section x = 0, beside it: the rock's nodes are neither the port nor the starboard coast
    grid = Grid.from_bounds((-3000, -1000, 3000, 2000), 50, CRS)
    size = np.full(grid.shape, 100.0, np.float32)
    write_structured(tmp_path / "size.structured", size, grid)
    rock = shapely.Point(300, 500).buffer(150, 32)
    land = np.array([shapely.box(-4000, -2000, 4000, 0), shapely.box(-4000, 1000, 4000, 3000),
                     rock], dtype=object)
    geometry = sea_geometry(_as_coastlines(land, ["south", "north", "rock"], "test"), size, grid,
                            min_island_area=0.0)
    mesh = mesh_sea(geometry, size, grid, tmp_path / "mesh.msh", background="structured",
                    files=tmp_path)
    graph = _graph(mesh, mesh.edges())
    ids = np.array(["south", "north", "rock"], dtype=object)
    south, north = (_coast_nodes(mesh, geometry, [n]) for n in ids[:2])
    p, s = np.array([0.0, 0.0]), np.array([0.0, 1000.0])
    assert _layers(graph, mesh.xy, south, north, p, s) >= 10
    # the rock is in the way of the old count: any coast node below the middle a start
    rock_nodes = _coast_nodes(mesh, geometry, ["rock"])
    low = rock_nodes[mesh.xy[rock_nodes, 1] < 500]
    high = rock_nodes[mesh.xy[rock_nodes, 1] >= 500]
    assert _layers(graph, mesh.xy, np.union1d(south, low), np.union1d(north, high), p, s) < 10


def _mainland_and_islet(islet):
    """A mainland south of y = 0 and ``islet`` in the sea north of it, on a 100 m grid of
    uniform size 100 m (the island threshold 4 x 100^2 = 40,000 m^2)."""
    grid = Grid.from_bounds((-2000, -1000, 2000, 3000), 100, CRS)
    size = np.full(grid.shape, 100.0, np.float32)
    land = np.array([shapely.box(-3000, -2000, 3000, 0), islet], dtype=object)
    return _as_coastlines(land, ["main", "islet"], "test"), size, grid


def _islet_meshed(geometry) -> bool:
    return any("islet" in p.names for p in geometry.pieces)


def test_set_member_islands_are_kept_whatever_their_size():
    # 50 x 50 m: 2,500 m^2, far below the threshold of 40,000 m^2
    coast, size, grid = _mainland_and_islet(shapely.box(-25, 1000, 25, 1050))
    dropped = sea_geometry(coast, size, grid, corner_angle=None)
    assert (dropped.islands["islands_kept"], dropped.islands["islands_dropped"]) == (0, 1)
    assert not _islet_meshed(dropped)
    kept = sea_geometry(coast, size, grid, corner_angle=None, keep=[1])
    assert (kept.islands["islands_kept"], kept.islands["islands_dropped"]) == (1, 0)
    assert kept.summary()["islands_kept_as_members"] == 1
    assert _islet_meshed(kept)
    # the islet's coast is meshed where it is: its area back from the kept ring
    hole = kept.polygons().geoms[0].interiors[0]
    assert shapely.Polygon(hole).area == pytest.approx(2500.0, rel=1e-6)
    # keeping the mainland changes nothing: it is no island
    assert sea_geometry(coast, size, grid, corner_angle=None,
                        keep=[0]).islands["islands_kept"] == 0


def test_thin_islands_are_judged_against_the_size_at_points_not_the_base_grid():
    # 30 m wide, 600 m long: thinner than the grid's 100 m, not than a nested level's 10 m
    coast, size, grid = _mainland_and_islet(shapely.box(-300, 1000, 300, 1030))
    base = sea_geometry(coast, size, grid)
    assert not _islet_meshed(base)
    assert any(f["names"] == ["islet"] and f["kind"] == "land" and f["removed"]
               for f in base.removed)
    nested = sea_geometry(coast, size, grid,
                          mesh_size_at=lambda x, y: np.full(np.shape(x), 10.0))
    assert _islet_meshed(nested)
    assert not any("islet" in f["names"] for f in nested.removed)
    assert nested.islands["islands_kept"] == 1


def test_a_cut_section_says_which_shore_the_mesh_lacks_there():
    xy = np.array([[0.0, 0.0], [0.0, 100.0], [400.0, 100.0]])
    p, s = np.array([0.0, 0.0]), np.array([0.0, 100.0])
    # the starboard shore's only node is 400 from its end of the section, the corridor 50 wide
    reason = _cut_reason(xy, np.array([0]), np.array([2]), p, s)
    assert reason.startswith("the starboard shore's nearest mesh node lies 400 from")
    # both shores there: land across the corridor is the reason left
    assert "land or a dropped feature" in _cut_reason(xy, np.array([0]), np.array([1]), p, s)


def test_sections_beside_a_neck_between_two_round_islands_are_one_section(tmp_path):
    # two discs of radius 1500 m, 50 m apart at x = 0: every cell near the neck has its nearest
    # shore points at the neck, so cells two widths apart gave the neck's section again
    r, gap = 1500.0, 50.0
    discs = [shapely.Point(0, -(r + gap / 2)).buffer(r, 256),
             shapely.Point(0, r + gap / 2).buffer(r, 256)]
    write_coast(tmp_path / "coast.gpkg", discs, ["a", "b"])
    cfg = write_config(
        tmp_path / "c.toml", {"crs": CRS, "bounds": [-2500.0, -3500.0, 2500.0, 3500.0],
                              "resolution": 200.0},
        {"path": "coast.gpkg", "id": "name"}, {"pair": {"ids": ["a", "b"]}},
        [{"name": "pair", "criterion": "group", "set": "pair", "n": 4, "f_min": 0.0,
          "f_max": 1000.0, "size_min": 0.0, "size_max": 1000.0},
         {"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 2000.0,
          "size_min": 250.0, "size_max": 600.0}])
    sections = run_mesh(cfg, tmp_path / "out")["elements_across"][0]["sections"]
    assert len(sections) >= 2
    # the narrowest is the neck itself, to a cell of the finest level (200 / 32 m)
    assert sections[0]["width"] == pytest.approx(gap, rel=0.01)
    assert np.hypot(sections[0]["x"], sections[0]["y"]) < 200.0 / 32
    mids = np.array([(s["x"], s["y"]) for s in sections])
    for i, s in enumerate(sections):
        apart = np.hypot(*(mids[i + 1:] - mids[i]).T)
        assert (apart >= 2 * s["width"]).all(), (i, apart, s["width"])


@pytest.mark.parametrize("window, match", [
    ((20000.0, 0.0, 30000.0, 1000.0), "outside the mesh domain"),
    ((1000.0, 0.0, 0.0, 1000.0), "inverted"),
    ((0.0, 0.0, float("nan"), 1000.0), "finite"),
])
def test_a_bad_window_is_refused_before_meshing_and_writes_nothing(tmp_path, window, match):
    write_coast(tmp_path / "c.gpkg", [shapely.box(-100, -100, 10000, 200)], ["shore"])
    cfg = write_config(tmp_path / "c.toml", {"crs": CRS, "bounds": [0.0, 0.0, 5000.0, 5000.0],
                                             "resolution": 100.0},
                       {"path": "c.gpkg", "id": "name"}, {},
                       [{"name": "coast", "criterion": "proximity", "f_min": 0.0,
                         "f_max": 1000.0, "size_min": 100.0, "size_max": 500.0}])
    with pytest.raises(MeshError, match=match):
        run_mesh(cfg, tmp_path / "out", window=window)
    assert not (tmp_path / "out").exists()


def test_threshold_background_follows_the_ramp_of_the_distance_to_the_coast(tmp_path):
    """gmsh's own Distance + Threshold fields (the peer of the benchmarks): edge lengths follow
    the ramp of the analytic distance to a straight coast; an unknown background is refused."""
    from rasterfield.config import FieldConfig

    grid = Grid.from_bounds((0, 0, 10000, 10000), 100.0, CRS)
    size = np.full(grid.shape, 800.0, np.float32)
    land = np.array([shapely.box(-1000, -1000, 11000, 2000)], dtype=object)  # coast at y = 2000
    geometry = sea_geometry(_as_coastlines(land, ["shore"], "test"), size, grid,
                            corner_angle=None)
    fc = FieldConfig("coast", "proximity", 0.0, 4000.0, 100.0, 800.0)
    mesh = mesh_sea(geometry, size, grid, tmp_path / "mesh.msh", background="threshold",
                    proximity=fc)
    e = mesh.edges()
    mid = (mesh.xy[e[:, 0]] + mesh.xy[e[:, 1]]) / 2
    length = np.hypot(*(mesh.xy[e[:, 1]] - mesh.xy[e[:, 0]]).T)
    ramp_ = np.clip(100.0 + (mid[:, 1] - 2000.0) * 700.0 / 4000.0, 100.0, 800.0)
    assert 0.8 < np.median(length / ramp_) < 1.25
    near, far = mid[:, 1] < 2300, mid[:, 1] > 7000
    assert length[near].mean() < 0.35 * length[far].mean()
    with pytest.raises(MeshError, match="background must be one of"):
        mesh_sea(geometry, size, grid, tmp_path / "x.msh", background="nope")
