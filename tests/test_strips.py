"""The sea cut into strips that gmsh meshes in parallel (geometry.cut_strips): equal work,
steep crossings, one shared line, and a conforming mesh equal in kind to the uncut one."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from conftest import read_msh, write_coast, write_config

from rasterfield.config import ConfigError, load_config
from rasterfield.geometry import CUT_ANGLE, STRIP_EACH, SeaGeometry, cut_strips, split_rings
from rasterfield.meshing import run_mesh

CRS = "EPSG:32634"
BOUNDS = (0.0, 0.0, 40000.0, 20000.0)


def sliced_sea(slope):
    """The domain north of a straight coast y = 1 km + slope x: every vertical line through the
    sea crosses it."""
    y = lambda x: 1000.0 + slope * x  # noqa: E731
    land = shapely.Polygon([(-1000, -30000), (41000, -30000), (41000, y(41000)),
                            (-1000, y(-1000))])
    return shapely.box(*BOUNDS).difference(land)


@pytest.mark.parametrize("slope, cut", [(0.3, True), (0.9, True), (1.1, False)])
def test_a_cut_crosses_the_coast_steeply_or_is_not_made(slope, cut):
    sea = sliced_sea(slope)
    pieces, surfaces = split_rings([sea], BOUNDS)
    geometry = SeaGeometry(BOUNDS, pieces, surfaces)
    size = 100.0
    out = cut_strips(geometry, lambda x, y: np.full(np.shape(x), size), 2)
    # the coast meets every vertical line through the sea at 90 - atan(slope): 73, 48 or 42
    # degrees
    assert (90 - np.degrees(np.arctan(slope)) >= CUT_ANGLE) == cut
    assert out.strips["triangles_expected"] == pytest.approx(
        sea.area * 4 / (np.sqrt(3) * size ** 2), rel=0.01)
    if not cut:
        assert out is geometry and out.strips["strips"] == 1 and "steeply" in out.strips["reason"]
        return
    assert out.strips["strips"] == 2 and out.strips["axis"] == "x"
    (c,) = out.strips["at"]
    # equal work: equal areas of sea either side (uniform size)
    west = shapely.intersection(sea, shapely.box(0, 0, c, 20000)).area
    assert west == pytest.approx(sea.area / 2, rel=0.01)
    # two surfaces, their union the sea; the cut is one line in both rings, reversed
    assert len(out.surfaces) == 2
    assert shapely.union_all(out.polygons()).symmetric_difference(sea).area < 1e-6 * sea.area
    cuts = [p for p in out.pieces if p.kind == "cut"]
    assert len(cuts) == 2 and np.array_equal(cuts[0].xy, cuts[1].xy[::-1])
    assert np.allclose(cuts[0].xy[:, 0], c)


@pytest.mark.parametrize("bar, cut", [(60.0, False), (300.0, True)])
def test_a_cut_crosses_no_land_thinner_than_the_size(bar, cut):
    # a bar of land across the whole domain, under a size of 100 m: every cut crosses it
    sea = sliced_sea(0.3).difference(shapely.box(-1000, 12000, 41000, 12000 + bar))
    pieces, surfaces = split_rings(list(sea.geoms), BOUNDS)
    geometry = SeaGeometry(BOUNDS, pieces, surfaces)
    out = cut_strips(geometry, lambda x, y: np.full(np.shape(x), 100.0), 2)
    assert (out.strips["strips"] == 2) == cut
    if not cut:
        assert out is geometry and "land thinner than the size" in out.strips["reason"]


def test_auto_cuts_one_strip_per_strip_each_triangles_of_equal_work():
    sea = sliced_sea(0.3)
    pieces, surfaces = split_rings([sea], BOUNDS)
    geometry = SeaGeometry(BOUNDS, pieces, surfaces)
    size = 100.0
    expected = sea.area * 4 / (np.sqrt(3) * size ** 2)  # about 116,000 triangles
    out = cut_strips(geometry, lambda x, y: np.full(np.shape(x), size), "auto")
    n = int(np.ceil(expected / STRIP_EACH))
    assert n >= 10 and out.strips["strips"] == n and len(out.surfaces) == n
    polys = [shapely.Polygon(out.ring_xy(rings[0]), [out.ring_xy(r) for r in rings[1:]])
             for rings in out.surfaces]
    assert shapely.union_all(polys).symmetric_difference(sea).area < 1e-6 * sea.area
    # equal work: equal areas under a uniform size
    areas = np.array([p.area for p in polys])
    assert np.allclose(areas, sea.area / n, rtol=0.02)


def test_too_small_a_sea_is_not_cut():
    sea = sliced_sea(0.3)
    pieces, surfaces = split_rings([sea], BOUNDS)
    geometry = SeaGeometry(BOUNDS, pieces, surfaces)
    out = cut_strips(geometry, lambda x, y: np.full(np.shape(x), 2000.0), 2)
    assert out is geometry and "fewer than" in out.strips["reason"]


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("strips")
    south = shapely.Polygon([(-1000, -1000), (41000, -1000), (41000, 3000), (26000, 4000),
                             (14000, 2500), (-1000, 3500)])
    isles = [shapely.Point(x, y).buffer(r, 64) for x, y, r in
             [(9000, 12000, 1500), (21000, 9000, 900), (31000, 14000, 2000)]]
    write_coast(tmp / "coast.gpkg", [south, *isles], ["south", "a", "b", "c"])
    fields = [{"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 6000.0,
               "size_min": 80.0, "size_max": 500.0}]
    grid = {"crs": CRS, "bounds": list(BOUNDS), "resolution": 100.0}
    coast = {"path": "coast.gpkg", "id": "name"}
    return {k: write_config(tmp / f"{k}.toml", grid, coast, fields=fields,
                            extra=f"\n[mesh]\nstrips = {k}\n") for k in (1, 2)}, tmp


def test_strips_mesh_conforming_with_the_triangles_of_the_uncut_sea(scene):
    cfgs, tmp = scene
    one = run_mesh(cfgs[1], tmp / "one")
    two = run_mesh(cfgs[2], tmp / "two")
    assert one["geometry"]["strips"]["strips"] == 1
    assert two["geometry"]["strips"]["strips"] == 2 and two["geometry"]["cut_curves"] >= 1
    (c,) = two["geometry"]["strips"]["at"]
    for report in (one, two):
        assert report["quality_gamma"]["min"] >= 0.3
    assert two["triangles"] == pytest.approx(one["triangles"], rel=0.03)
    # read back: no node twice, and the cut's edges are inside the mesh (two triangles each),
    # so the strips' meshes are one conforming mesh
    xy, tri, _ = read_msh(tmp / "two" / "mesh.msh")
    assert len(np.unique(xy, axis=0)) == len(xy)
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    edges, uses = np.unique(edges, axis=0, return_counts=True)
    on_cut = (np.abs(xy[edges, 0] - c) < 1e-6 * 40000).all(axis=1)
    inside = (xy[edges, 1] > 1e-6).all(axis=1) & (xy[edges, 1] < 20000 - 1e-6).all(axis=1)
    assert (on_cut & inside).sum() > 20
    assert (uses[on_cut & inside] == 2).all()
    # about equal work either side
    west = (xy[tri, 0].mean(axis=1) < c).sum()
    assert 0.8 <= west / (len(tri) - west) <= 1.25


def test_the_mesh_is_the_same_on_one_thread_as_on_two(scene, tmp_path, monkeypatch):
    # gmsh meshes curves and strips in parallel: the config, not the machine, makes the mesh
    import rasterfield.gmsh_driver as driver

    cfgs, _ = scene
    meshes = []
    for cores in (1, 2):
        monkeypatch.setattr(driver.os, "cpu_count", lambda: cores)
        report = run_mesh(cfgs[2], tmp_path / f"cores{cores}", figures=False)
        assert report["geometry"]["strips"]["strips"] == 2
        meshes.append(read_msh(tmp_path / f"cores{cores}" / "mesh.msh"))
    (xy1, tri1, _), (xy2, tri2, _) = meshes
    assert np.array_equal(xy1, xy2) and np.array_equal(tri1, tri2)


@pytest.mark.parametrize("key, value, says", [
    *(("strips", v, 'strips must be "auto" or a whole number') for v in (0, 65, 1.5, "2", "Auto",
                                                                       True)),
    *(("keep_member_land", v, "keep_member_land must be true or false") for v in ("yes", 1))])
def test_bad_mesh_keys_are_a_clear_error(tmp_path, key, value, says):
    from conftest import toml_value

    write_coast(tmp_path / "coast.gpkg", [shapely.box(0, 0, 1000, 1000)], ["c"])
    cfg = write_config(tmp_path / "bad.toml", {"crs": CRS, "bounds": list(BOUNDS),
                                               "resolution": 100.0},
                       {"path": "coast.gpkg", "id": "name"},
                       fields=[{"name": "c", "criterion": "proximity", "f_min": 0.0,
                                "f_max": 1000.0, "size_min": 100.0, "size_max": 500.0}],
                       extra=f"\n[mesh]\n{key} = {toml_value(value)}\n")
    with pytest.raises(ConfigError, match=r"bad.toml: \[mesh\]: " + says):
        load_config(cfg)
