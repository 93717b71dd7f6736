"""Mesh exports read back by independent readers: xugrid for UGRID, and fort.14 / .2dm parsers
written here from the ADCIRC fort.14 and SMS 2dm specifications."""

from __future__ import annotations

import itertools
import os

import gmsh
import numpy as np
import pytest
from pyproj import Transformer

from rasterfield.io.boundary import label_boundary, lonlat, prepare_mesh
from rasterfield.io.exports import parse_formats, write_exports
from rasterfield.io.fort14 import write_fort14
from rasterfield.io.twodm import write_2dm
from rasterfield.io.ugrid import write_ugrid

CRS = "EPSG:32634"
X0, Y0 = 700000.0, 4200000.0


# ----------------------------------------------------------------------------- readers
def read_fort14(path):
    """ADCIRC fort.14, from its specification: AGRID; NE NP; NP node lines JN X Y DP; NE element
    lines JE NHY NM1 NM2 NM3; NOPE; NETA; per open segment NVDLL IBTYPEE then NVDLL node lines;
    NBOU; NVEL; per land segment NVELL IBTYPE then NVELL node lines. Text after '!' is a
    comment. Returns 1-based ids as written."""
    lines = path.read_text().splitlines()
    title = lines[0]
    rows = iter([ln.split("!")[0].split() for ln in lines[1:]])
    ne, np_ = map(int, next(rows))
    nodes = {}
    for _ in range(np_):
        jn, x, y, dp = next(rows)
        nodes[int(jn)] = (float(x), float(y), float(dp))
    elements = {}
    for _ in range(ne):
        je, nhy, *nm = next(rows)
        assert int(nhy) == 3
        elements[int(je)] = tuple(int(v) for v in nm)
    out = {"title": title, "nodes": nodes, "elements": elements}
    for key, count_key in (("open", "NETA"), ("land", "NVEL")):
        n_seg = int(next(rows)[0])
        total = int(next(rows)[0])
        segments = []
        for _ in range(n_seg):
            n, kind = map(int, next(rows)[:2])
            segments.append((kind, [int(next(rows)[0]) for _ in range(n)]))
        assert total == sum(len(s) for _, s in segments), count_key
        out[key] = segments
    assert next(rows, None) is None
    return out


def read_2dm(path):
    """SMS 2dm cards: MESH2D first; E3T id n1 n2 n3 mat; ND id x y z; NS ids, a string ending
    at its first negative id. Returns 1-based ids as written."""
    lines = path.read_text().splitlines()
    assert lines[0].split()[0] == "MESH2D"
    nodes, elements, strings, current = {}, {}, [], []
    for ln in lines[1:]:
        card, *rest = ln.split()
        if card == "ND":
            nodes[int(rest[0])] = tuple(float(v) for v in rest[1:4])
        elif card == "E3T":
            elements[int(rest[0])] = tuple(int(v) for v in rest[1:4])
        elif card == "NS":
            for v in map(int, rest):
                current.append(abs(v))
                if v < 0:
                    strings.append(current)
                    current = []
    assert current == []
    return {"title": lines[1], "nodes": nodes, "elements": elements, "strings": strings}


# ----------------------------------------------------------------------------- meshes
def square_with_island():
    """A 3 km square of 4 x 4 nodes with the middle cell as an island hole, two triangles per
    other cell, and one node (the island's centre) that no triangle uses. The south and east
    sides are open, the west and north sides mainland coast, the hole an island coast."""
    i, j = np.meshgrid(np.arange(4), np.arange(4), indexing="xy")
    xy = np.column_stack([X0 + 1000.0 * i.ravel(), Y0 + 1000.0 * j.ravel()])
    xy = np.vstack([xy, [[X0 + 1500.0, Y0 + 1500.0]]])
    tris = []
    for r in range(3):
        for c in range(3):
            if (r, c) != (1, 1):
                a = 4 * r + c
                # alternate orientations: the writers must make every triangle counterclockwise
                tris += [[a, a + 1, a + 5], [a, a + 4, a + 5]]
    coast = [[5, 6], [6, 10], [10, 9], [9, 5],          # island
             [12, 13], [13, 14], [14, 15], [0, 4], [4, 8], [8, 12]]   # north and west
    return xy, np.array(tris), np.array(coast)


def gmsh_mesh():
    """A 10 km x 6 km rectangle with a circular island, meshed by gmsh: nodes, triangles and the
    1D elements of physical groups 'coast' (west side, north side, island) and 'open'."""
    gmsh.model.add("exports")
    occ = gmsh.model.occ
    rect = occ.addRectangle(X0, Y0, 0, 10000, 6000)
    hole = occ.addDisk(X0 + 5000, Y0 + 3000, 0, 1500, 1500)
    occ.cut([(2, rect)], [(2, hole)])
    occ.synchronize()
    coast, open_ = [], []
    for _, c in gmsh.model.getEntities(1):
        xmin, ymin, _, xmax, ymax, _ = gmsh.model.getBoundingBox(1, c)
        west = xmax - X0 < 1
        north = ymin - (Y0 + 6000) > -1
        island = xmin > X0 + 1 and xmax < X0 + 9999 and ymin > Y0 + 1 and ymax < Y0 + 5999
        (coast if west or north or island else open_).append(c)
    gmsh.model.addPhysicalGroup(1, coast, name="coast")
    gmsh.model.addPhysicalGroup(1, open_, name="open")
    gmsh.model.addPhysicalGroup(2, [s for _, s in gmsh.model.getEntities(2)], name="sea")
    gmsh.option.setNumber("Mesh.MeshSizeMax", 700.0)
    gmsh.model.mesh.generate(2)
    tags, coords, _ = gmsh.model.mesh.getNodes()
    row = np.full(int(tags.max()) + 1, -1)
    row[tags.astype(int)] = np.arange(len(tags))
    xy = coords.reshape(-1, 3)[:, :2]
    _, tri = gmsh.model.mesh.getElementsByType(2)
    triangles = row[tri.astype(int)].reshape(-1, 3)

    def edges_of(curves):
        e = [row[gmsh.model.mesh.getElements(1, c)[2][0].astype(int)].reshape(-1, 2)
             for c in curves]
        return np.concatenate(e)

    return xy, triangles, edges_of(coast), edges_of(open_)


# ----------------------------------------------------------------------------- reference
def coordinate_key(p):
    return tuple(np.round(p, 6))


def reference(xy, triangles, coast):
    """What every file must hold, in coordinates so no writer numbering leaks in: the set of
    triangles (as frozensets of node coordinates), the used nodes, and the undirected coast
    and open edges (frozensets of two node coordinates)."""
    used = np.unique(triangles)
    tri = {frozenset(coordinate_key(xy[v]) for v in t) for t in triangles}
    t = triangles
    e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    key, count = np.unique(e, axis=0, return_counts=True)
    boundary = {frozenset(map(coordinate_key, xy[k])) for k in key[count == 1]}
    coast_set = {frozenset(map(coordinate_key, xy[k])) for k in coast}
    return {"nodes": {coordinate_key(xy[v]) for v in used}, "triangles": tri,
            "coast": coast_set, "open": boundary - coast_set}


def string_edges(strings, coords):
    """Undirected edges of consecutive nodes of each string, in coordinates."""
    return [{frozenset((coordinate_key(np.array(coords[a][:2])),
                       coordinate_key(np.array(coords[b][:2]))))
             for a, b in itertools.pairwise(s)} for s in strings]


def mesh_on_left(strings, coords, triangles):
    """True if along every string edge a -> b the triangle holding it lies to its left."""
    third = {}
    for t in triangles:
        for k in range(3):
            third[frozenset((t[k], t[(k + 1) % 3]))] = t[(k + 2) % 3]
    for s in strings:
        for a, b in itertools.pairwise(s):
            c = third[frozenset((a, b))]
            (ax, ay), (bx, by), (cx, cy) = coords[a][:2], coords[b][:2], coords[c][:2]
            if (bx - ax) * (cy - ay) - (by - ay) * (cx - ax) <= 0:
                return False
    return True


def ccw(elements, coords):
    p = np.array([[coords[v][:2] for v in t] for t in elements])
    area2 = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
             - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    return bool((area2 > 0).all())


def to_lonlat(xy):
    t = Transformer.from_crs(CRS, "EPSG:4326", always_xy=True)
    return np.column_stack(t.transform(xy[:, 0], xy[:, 1]))


@pytest.fixture(params=["square", "gmsh"])
def mesh(request):
    if request.param == "square":
        xy, tri, coast = square_with_island()
        return xy, tri, coast, 1
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        xy, tri, coast, open_ = gmsh_mesh()
    finally:
        gmsh.finalize()
    # the gmsh groups must be the mesh boundary exactly, or the test itself is wrong
    ref = reference(xy, tri, coast)
    assert ref["open"] == {frozenset(map(coordinate_key, xy[k])) for k in open_}
    return xy, tri, coast, 1


# ----------------------------------------------------------------------------- tests
def test_ugrid_read_by_xugrid_holds_nodes_triangles_boundary_groups_and_crs(mesh, tmp_path):
    xugrid = pytest.importorskip("xugrid")
    xy, tri, coast, _ = mesh
    edges, groups = label_boundary(tri, coast)
    depth = 10.0 + (xy[:, 0] - X0) / 100.0
    write_ugrid(tmp_path / "mesh.nc", xy, tri, edges, groups, CRS, depth=depth)
    ref = reference(xy, tri, coast)
    with xugrid.open_dataset(tmp_path / "mesh.nc") as uds:
        grid = uds.ugrid.grid
        nxy = np.column_stack([grid.node_x, grid.node_y])
        assert grid.n_node == len(ref["nodes"]) == len(np.unique(tri))
        assert {coordinate_key(p) for p in nxy} == ref["nodes"]
        faces = grid.face_node_connectivity
        assert {frozenset(coordinate_key(nxy[v]) for v in f) for f in faces} == ref["triangles"]
        assert ccw(faces, nxy)
        assert grid.crs.to_epsg() == 32634
        flag = uds["edge_group"]
        meanings = dict(zip(flag.attrs["flag_values"].tolist(),
                            flag.attrs["flag_meanings"].split()))
        en = grid.edge_node_connectivity
        for name in ("coast", "open"):
            got = {frozenset(map(coordinate_key, nxy[e]))
                   for e, f in zip(en, flag.values) if meanings[int(f)] == name}
            assert got == ref[name]
        ll = to_lonlat(nxy)
        np.testing.assert_allclose(uds["node_lon"].values, ll[:, 0], atol=1e-9)
        np.testing.assert_allclose(uds["node_lat"].values, ll[:, 1], atol=1e-9)
        np.testing.assert_allclose(uds["depth"].values, 10.0 + (nxy[:, 0] - X0) / 100.0)
        assert uds["depth"].attrs["positive"] == "down"


def test_ugrid_without_bathymetry_writes_zero_depth_and_says_so(tmp_path):
    xugrid = pytest.importorskip("xugrid")
    xy, tri, coast = square_with_island()
    write_ugrid(tmp_path / "mesh.nc", xy, tri, *label_boundary(tri, coast), CRS)
    with xugrid.open_dataset(tmp_path / "mesh.nc") as uds:
        assert (uds["depth"].values == 0).all()
        assert "no bathymetry configured" in uds["depth"].attrs["comment"]


def test_fort14_holds_lonlat_nodes_ccw_elements_open_mainland_and_island_segments(mesh,
                                                                                  tmp_path):
    xy, tri, coast, n_islands = mesh
    edges, groups = label_boundary(tri, coast)
    depth = 5.0 + (xy[:, 1] - Y0) / 1000.0
    info = write_fort14(tmp_path / "fort.14", lonlat(xy, CRS), tri, edges, groups, depth=depth)
    f = read_fort14(tmp_path / "fort.14")
    ll = to_lonlat(xy)
    ref = reference(ll, tri, coast)
    coords = f["nodes"]
    assert sorted(coords) == list(range(1, len(np.unique(tri)) + 1))
    assert {coordinate_key(np.array(c[:2])) for c in coords.values()} == ref["nodes"]
    assert {frozenset(coordinate_key(np.array(coords[v][:2])) for v in t)
            for t in f["elements"].values()} == ref["triangles"]
    assert ccw(f["elements"].values(), coords)
    # depth positive down, at the right node: y back from lat through the inverse projection
    back = Transformer.from_crs("EPSG:4326", CRS, always_xy=True)
    for x, y, dp in coords.values():
        _, yy = back.transform(x, y)
        assert dp == pytest.approx(5.0 + (yy - Y0) / 1000.0, abs=1e-5)

    assert all(kind == 0 for kind, _ in f["open"])          # IBTYPEE 0
    assert set().union(*string_edges([s for _, s in f["open"]], coords)) == ref["open"]
    land = f["land"]
    assert set().union(*string_edges([s for _, s in land], coords)) == ref["coast"]
    islands = [s for kind, s in land if kind == 1]
    mainland = [s for kind, s in land if kind == 0]
    assert len(islands) == n_islands == info["islands"]
    assert all(s[0] == s[-1] for s in islands)               # closed by repeating the first node
    open_nodes = {v for _, s in f["open"] for v in s}
    assert mainland and all(s[0] in open_nodes and s[-1] in open_nodes for s in mainland)
    # the external segments are listed before the internal ones
    kinds = [kind for kind, _ in land]
    assert kinds == sorted(kinds)
    all_strings = [s for _, s in f["open"]] + [s for _, s in land]
    assert mesh_on_left(all_strings, coords, f["elements"].values())
    elements = {frozenset(t) for t in f["elements"].values()}
    assert len(elements) == len(f["elements"])


def test_2dm_holds_nodes_elements_and_one_nodestring_per_boundary_piece(mesh, tmp_path):
    xy, tri, coast, n_islands = mesh
    edges, groups = label_boundary(tri, coast)
    info = write_2dm(tmp_path / "mesh.2dm", xy, tri, edges, groups, depth=np.full(len(xy), 7.5))
    d = read_2dm(tmp_path / "mesh.2dm")
    ref = reference(xy, tri, coast)
    coords = d["nodes"]
    assert sorted(coords) == list(range(1, len(np.unique(tri)) + 1))
    assert {coordinate_key(np.array(c[:2])) for c in coords.values()} == ref["nodes"]
    assert all(c[2] == -7.5 for c in coords.values())        # z is elevation
    assert {frozenset(coordinate_key(np.array(coords[v][:2])) for v in t)
            for t in d["elements"].values()} == ref["triangles"]
    assert ccw(d["elements"].values(), coords)
    per_string = string_edges(d["strings"], coords)
    # the two sides: open (south + east), mainland coast (west + north), and the island ring
    assert len(d["strings"]) == 2 + n_islands == info["nodestrings"]
    assert sum(len(s) for s in per_string) == len(ref["coast"]) + len(ref["open"])
    for s, g in zip(per_string, info["groups"]):
        assert s <= ref[g]
    for g in ("coast", "open"):
        assert set().union(*[s for s, gg in zip(per_string, info["groups"]) if gg == g]) \
            == ref[g]
    assert mesh_on_left(d["strings"], coords, d["elements"].values())


def test_2dm_long_nodestring_spans_cards_with_one_negative_id(tmp_path):
    xy, tri, coast = strip_mesh()
    write_2dm(tmp_path / "m.2dm", xy, tri, *label_boundary(tri, coast))
    cards = [ln.split()[1:] for ln in (tmp_path / "m.2dm").read_text().splitlines()
             if ln.startswith("NS")]
    assert max(len(c) for c in cards) == 10
    negatives = [v for c in cards for v in c if v.startswith("-")]
    assert len(negatives) == len(read_2dm(tmp_path / "m.2dm")["strings"]) == 2


def strip_mesh():
    """A strip of 30 x 1 cells: coast along the north side (31 nodes, a string over 4 cards),
    open on the other three sides."""
    n = 30
    xy = np.array([(X0 + 100.0 * i, Y0 + 100.0 * j) for j in range(2) for i in range(n + 1)])
    tri = [[i, i + 1, n + 2 + i] for i in range(n)] + [[i, n + 2 + i, n + 1 + i]
                                                        for i in range(n)]
    coast = [[n + 1 + i, n + 2 + i] for i in range(n)]
    return xy, np.array(tri), np.array(coast)


def test_exports_write_the_chosen_formats_only(tmp_path):
    xy, tri, coast = square_with_island()
    out = write_exports(tmp_path, parse_formats("fort14, 2dm"), xy, tri, coast, CRS)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fort.14", "mesh.2dm"]
    assert out["fort14"]["nodes"] == out["2dm"]["nodes"] == 16
    assert "no bathymetry configured" in read_fort14(tmp_path / "fort.14")["title"]


def test_parse_formats_names_the_unknown_format():
    with pytest.raises(ValueError, match="'shp'"):
        parse_formats("ugrid,shp")


def test_edge_not_on_the_mesh_boundary_is_refused_and_no_file_left(tmp_path):
    xy, tri, coast = square_with_island()
    edges, groups = label_boundary(tri, coast)
    edges = np.vstack([edges, [[1, 5]]])                     # an interior edge
    groups = np.append(groups, "coast")
    for writer, args in ((write_2dm, (xy,)), (write_ugrid, (xy,)),
                         (write_fort14, (lonlat(xy, CRS),))):
        path = tmp_path / writer.__name__
        extra = (CRS,) if writer is write_ugrid else ()
        with pytest.raises(ValueError, match=r"\[1, 5\] is not on the mesh boundary"):
            writer(path, *args, tri, edges, groups, *extra)
    assert os.listdir(tmp_path) == []


def test_boundary_edge_without_group_is_refused():
    xy, tri, coast = square_with_island()
    edges, groups = label_boundary(tri, coast)
    with pytest.raises(ValueError, match="1 edge\\(s\\) of the mesh boundary have no group"):
        prepare_mesh(xy, tri, edges[1:], groups[1:])


def test_failed_write_keeps_the_previous_file(tmp_path):
    xy, tri, coast = square_with_island()
    path = tmp_path / "fort.14"
    path.write_text("old")
    edges, groups = label_boundary(tri, coast)
    with pytest.raises(ValueError, match="depth has 3 values for 17 nodes"):
        write_fort14(path, lonlat(xy, CRS), tri, edges, groups, depth=[1.0, 2.0, 3.0])
    assert path.read_text() == "old"
    assert os.listdir(tmp_path) == ["fort.14"]


def test_fort14_refuses_a_group_that_is_neither_open_nor_land(tmp_path):
    xy, tri, coast = square_with_island()
    edges, groups = label_boundary(tri, coast)
    groups[0] = "river"
    with pytest.raises(ValueError, match="'river'"):
        write_fort14(tmp_path / "fort.14", lonlat(xy, CRS), tri, edges, groups)


def test_fort14_basin_enclosed_by_coast_is_one_closed_mainland_ring_and_the_hole_an_island(
        tmp_path):
    xy, tri, _ = square_with_island()
    edges, _ = label_boundary(tri, np.empty((0, 2), int))
    write_fort14(tmp_path / "fort.14", lonlat(xy, CRS), tri, edges, np.full(len(edges), "coast"))
    f = read_fort14(tmp_path / "fort.14")
    assert f["open"] == []
    (k0, outer), (k1, hole) = f["land"]
    assert (k0, k1) == (0, 1)
    assert outer[0] == outer[-1] and len(outer) == 13       # 12 edges around the square
    assert hole[0] == hole[-1] and len(hole) == 5           # 4 edges around the island


def test_depth_at_nodes_is_bilinear_in_the_sea_and_the_nearest_wet_cell_on_land():
    from rasterfield.grid import Grid
    from rasterfield.io.exports import depth_at_nodes

    grid = Grid(0.0, 1000.0, 100.0, (10, 10), CRS)
    x, y = np.meshgrid(grid.x, grid.y)
    depth = 2.0 + 0.01 * x + 0.02 * y
    depth[:, :4] = np.nan                                   # dry western columns
    rng = np.random.default_rng(3)
    sea = np.column_stack([rng.uniform(450, 950, 50), rng.uniform(50, 950, 50)])
    np.testing.assert_allclose(depth_at_nodes(depth, grid, sea),
                               2.0 + 0.01 * sea[:, 0] + 0.02 * sea[:, 1], rtol=1e-12)
    # on dry cell centres: the value of the nearest wet cell centre, by brute force
    land = np.column_stack([x[:, :4].ravel(), y[:, :4].ravel()])
    wet = np.column_stack([x[:, 4:].ravel(), y[:, 4:].ravel()])
    nearest = np.argmin(((land[:, None] - wet[None]) ** 2).sum(-1), axis=1)
    np.testing.assert_allclose(depth_at_nodes(depth, grid, land),
                               depth[:, 4:].ravel()[nearest], rtol=1e-12)
