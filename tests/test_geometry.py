"""The sea geometry: domain minus land, open boundary, small islands, coarsening, close coasts."""

from __future__ import annotations

import numpy as np
import pytest
import shapely

from rasterfield.coastlines import _as_coastlines
from rasterfield.geometry import (ISLAND_FACTOR, GeometryError, coarsen_line, drop_small,
                                  sea_geometry)
from rasterfield.grid import Grid, bilinear

CRS = "EPSG:32634"


def coasts(geoms, names):
    return _as_coastlines(np.array(geoms, dtype=object), list(names), "test")


def flat(grid, value):
    return np.full(grid.shape, value, np.float32)


@pytest.fixture
def grid():
    return Grid.from_bounds((0, 0, 10000, 10000), 50, CRS)


def test_sea_is_domain_minus_land_with_the_domain_edge_as_open_boundary(grid):
    island = shapely.Point(5000, 5000).buffer(1000, 64)
    mainland = shapely.box(-1000, -1000, 3000, 2000)  # crosses the south-west corner
    geo = sea_geometry(coasts([island, mainland], ["isle", "main"]), flat(grid, 200.0), grid,
                       coarsen=0.0)
    expected = shapely.box(0, 0, 10000, 10000).difference(shapely.union(island, mainland))
    assert geo.polygons().symmetric_difference(expected).area < 1e-6 * expected.area
    kinds = {p.kind: [] for p in geo.pieces}
    for p in geo.pieces:
        kinds[p.kind].append(p)
    assert sorted(n for p in kinds["coast"] for n in p.names) == ["isle", "main"]
    xmin, ymin, xmax, ymax = grid.bounds
    for p in kinds["open"]:
        x, y = p.xy.T
        on_edge = (x == xmin) | (x == xmax) | (y == ymin) | (y == ymax)
        assert on_edge.all()
    assert geo.islands["islands_kept"] == 1


def test_small_islands_are_dropped_below_a_few_times_size_squared_and_counted(grid):
    s = 100.0
    r_small = np.sqrt(0.5 * ISLAND_FACTOR * s**2 / np.pi)   # half the threshold area
    r_big = np.sqrt(2.0 * ISLAND_FACTOR * s**2 / np.pi)     # twice the threshold area
    isles = [shapely.Point(2000 + 1500 * k, 5000).buffer(r, 32)
             for k, r in enumerate([r_small, r_big, r_small, r_big])]
    geo = sea_geometry(coasts(isles, "abcd"), flat(grid, s), grid)
    assert (geo.islands["islands_kept"], geo.islands["islands_dropped"]) == (2, 2)
    kept = sorted(n for p in geo.pieces if p.kind == "coast" for n in p.names)
    assert kept == ["b", "d"]
    everything = sea_geometry(coasts(isles, "abcd"), flat(grid, s), grid, min_island_area=0.0)
    assert (everything.islands["islands_kept"], everything.islands["islands_dropped"]) == (4, 0)


def test_coarsening_keeps_points_at_least_gamma_apart_and_loses_none_by_more():
    rng = np.random.default_rng(3)
    xy = np.cumsum(rng.uniform(-30, 50, (500, 2)), axis=0)
    gamma = 120.0
    keep = coarsen_line(xy, np.full(len(xy), gamma))
    kept = xy[keep]
    assert keep[0] and keep[-1]
    assert (np.hypot(*np.diff(kept, axis=0).T) >= gamma).all()
    # every dropped point lies within gamma of a kept one (brute force over all pairs)
    d = np.hypot(*(xy[:, None, :] - kept[None, :, :]).transpose(2, 0, 1))
    assert (d.min(axis=1) < gamma).all()
    assert keep.sum() < len(xy) / 2


def test_coarsening_follows_the_local_size(grid):
    # size 50 in the west half, 400 in the east: the island spanning both keeps more points west
    size = flat(grid, 400.0)
    size[:, : grid.nx // 2] = 50.0
    isle = shapely.Point(5000, 5000).buffer(2000, 2048)
    geo = sea_geometry(coasts([isle], ["isle"]), size, grid, coarsen=0.5)
    xy = next(p.xy for p in geo.pieces if p.kind == "coast")
    west, east = (xy[:, 0] < 4500).sum(), (xy[:, 0] > 5500).sum()
    assert west > 4 * east


def test_coarsening_that_would_cross_a_neighbour_is_reduced_and_named(grid):
    # a narrow bay with a rock in its mouth: gamma = 500 would cut the bay off across the rock
    main = shapely.box(-5000, -5000, 15000, 4000).difference(shapely.box(4850, 3700, 5150, 4000))
    rock = shapely.box(4900, 3800, 5100, 4100)
    # (corner_angle=None: the thin-feature treatment would close the bay, rock and all)
    geo = sea_geometry(coasts([main, rock], ["main", "rock"]), flat(grid, 1000.0), grid,
                       min_island_area=0.0, corner_angle=None)
    assert set(geo.repaired) >= {"main"}
    poly = geo.polygons()
    assert poly.is_valid
    assert poly.contains(shapely.Point(5000, 4050).buffer(1)) is False  # the rock stays a hole
    assert len(poly.geoms[0].interiors) == 1


def test_self_intersecting_coastline_is_refused_naming_it(grid):
    bow = shapely.Polygon([(2000, 2000), (4000, 4000), (4000, 2000), (2000, 4000)])
    with pytest.raises(GeometryError, match=r"'bow'.*Self-intersection"):
        sea_geometry(coasts([bow], ["bow"]), flat(grid, 200.0), grid)


def test_domain_covered_by_land_is_refused(grid):
    with pytest.raises(GeometryError, match="holds no sea"):
        sea_geometry(coasts([shapely.box(-1, -1, 10001, 10001)], ["all"]), flat(grid, 200.0),
                     grid)


def test_mesh_domain_beyond_the_size_grid_is_refused(grid):
    with pytest.raises(GeometryError, match="does not cover the mesh domain"):
        sea_geometry(None, flat(grid, 200.0), grid, bounds=(0, 0, 12000, 10000))


def test_closed_line_is_an_island_and_open_line_in_the_domain_is_refused(grid):
    ring = shapely.Point(5000, 5000).buffer(1000, 64).exterior
    geo = sea_geometry(coasts([ring], ["ring"]), flat(grid, 200.0), grid, coarsen=0.0)
    assert geo.polygons().area == pytest.approx(1e8 - shapely.Polygon(ring).area)
    line = shapely.LineString([(-100, 3000), (10100, 3500)])
    with pytest.raises(GeometryError, match="'cut' is an open line"):
        sea_geometry(coasts([line], ["cut"]), flat(grid, 200.0), grid)


def test_coastlines_closer_than_the_local_size_are_named_with_the_place(grid):
    a = shapely.box(3000, 3000, 4950, 7000)
    b = shapely.box(5000, 3000, 7000, 7000)  # 50 apart along x = 4950..5000
    c = shapely.Point(5000, 9000).buffer(400, 32)
    # (corner_angle=None: the thin-feature treatment would close the 50 m gap)
    geo = sea_geometry(coasts([a, b, c], ["west", "east", "far"]), flat(grid, 200.0), grid,
                       corner_angle=None)
    assert len(geo.close) == 1
    pair = geo.close[0]
    assert sorted(n for names in pair["names"] for n in names) == ["east", "west"]
    assert pair["gap"] == pytest.approx(50.0)
    assert 4950 <= pair["x"] <= 5000 and 3000 <= pair["y"] <= 7000


def test_bilinear_size_is_bilinear_between_centres_and_constant_beyond():
    grid = Grid.from_bounds((0, 0, 1000, 800), 100, CRS)
    xc, yc = np.meshgrid(grid.x, grid.y)
    values = 3.0 + 0.01 * xc - 0.02 * yc  # linear: bilinear interpolation is exact
    rng = np.random.default_rng(0)
    x = rng.uniform(grid.x[0], grid.x[-1], 200)
    y = rng.uniform(grid.y[-1], grid.y[0], 200)
    np.testing.assert_allclose(bilinear(values, grid, x, y), 3.0 + 0.01 * x - 0.02 * y,
                               rtol=1e-12)
    edge = bilinear(values, grid, [1000.0, 0.0], [400.0, 800.0])
    np.testing.assert_allclose(edge, [3.0 + 0.01 * grid.x[-1] - 0.02 * 400.0,
                                      3.0 + 0.01 * grid.x[0] - 0.02 * grid.y[0]])


def test_densified_coasts_keep_their_shape_with_points_at_most_the_spacing_apart(grid):
    # a square island given by its corners, 60 m from a second one, at size 400
    a = shapely.box(2000, 2000, 4000, 4000)
    b = shapely.box(4060, 2500, 6000, 3500)
    geo = sea_geometry(coasts([a, b], ["a", "b"]), flat(grid, 400.0), grid, coarsen=0.0,
                       corner_angle=None)
    assert geo.points_added > 0
    for piece, land in zip([p for p in geo.pieces if p.kind == "coast"], [a, b]):
        ring = shapely.LinearRing(piece.xy)
        assert ring.hausdorff_distance(land.exterior) < 1e-6  # same polyline
        step = np.hypot(*np.diff(piece.xy, axis=0).T)
        assert step.max() <= 400.0 + 1e-9
        mid = (piece.xy[:-1] + piece.xy[1:]) / 2
        other = b if land is a else a
        gap = shapely.distance(shapely.points(mid), other.exterior)
        near = gap < 400
        assert near.any() and (step[near] <= gap[near] / 2 + 1e-9).all()


def test_close_coastlines_not_in_a_strait_are_joined_and_the_coast_moves_within_tolerance(grid):
    # the 50 m gap of the test above, under a size of 200: water thinner than the size goes
    a = shapely.box(3000, 3000, 4950, 7000)
    b = shapely.box(5000, 3000, 7000, 7000)
    geo = sea_geometry(coasts([a, b], ["west", "east"]), flat(grid, 200.0), grid)
    assert geo.close == []
    assert geo.polygons().area == pytest.approx(1e8 - shapely.box(3000, 3000, 7000, 7000).area,
                                                rel=1e-6)
    (joined,) = [f for f in geo.removed if f["removed"]]
    assert joined["kind"] == "water" and joined["names"] == ["east", "west"]
    assert joined["area"] == pytest.approx(50 * 4000, rel=1e-3)
    # the rest of the coast is where it was (the corners of the joined block, 90 degrees,
    # come back exactly), and the measure says so
    assert geo.moved["max_relative"] < 0.05
    assert geo.summary()["thin_features"]["water_removed"] == 1


def test_open_pieces_keep_only_their_ends_and_the_domain_corners(grid):
    # a land polygon clipped at the domain edge leaves points on it: they are not mesh nodes
    land = shapely.Polygon([(3000, -500), (3000, 20), (3500, 200), (4000, 20), (4000, -500)])
    geo = sea_geometry(coasts([land], ["cape"]), flat(grid, 200.0), grid, coarsen=0.0,
                       corner_angle=None)
    (edge,) = [p for p in geo.pieces if p.kind == "open"]
    xmin, ymin, xmax, ymax = grid.bounds
    corners = {(xmin, ymin), (xmin, ymax), (xmax, ymin), (xmax, ymax)}
    inner = {tuple(xy) for xy in edge.xy[1:-1]}
    assert inner == corners


def test_islands_are_judged_by_their_land_as_read_not_by_what_the_treatment_left():
    # the sea after a (pretend) coast treatment, beside the land as read: a uniform size of
    # 100 m, so the island threshold is 4 x 100^2 = 40,000 m^2
    def at(x, y):
        return np.full(np.shape(x), 100.0)

    domain = shapely.box(0, 0, 10000, 10000)
    read = {
        # 250 x 250 m as read (62,500 m^2), shrunk to 180 x 180 (32,400: below the threshold)
        "shrunk": (shapely.box(1000, 1000, 1250, 1250), shapely.box(1035, 1035, 1215, 1215)),
        # 400 x 400, split by the treatment into a main piece and a 40 x 40 m fragment
        "split": (shapely.box(3000, 3000, 3400, 3400),
                  shapely.union(shapely.box(3000, 3000, 3400, 3340),
                                shapely.box(3180, 3360, 3220, 3400))),
        # a set member: 120 x 120 as read, reduced to 120 x 40 off its centre (its inside
        # point is gone: 4,800 m^2, 12% of the threshold), and another member reduced to a
        # 1 x 1 m speck
        "member": (shapely.box(5000, 5000, 5120, 5120), shapely.box(5000, 5080, 5120, 5120)),
        "speck": (shapely.box(7000, 7000, 7050, 7050), shapely.box(7000, 7000, 7001, 7001)),
        # large enough as read (300 x 300), peeled to 60 x 60 (3,600 m^2: 9% of the threshold)
        "peeled": (shapely.box(8000, 1000, 8300, 1300), shapely.box(8000, 1000, 8060, 1060)),
        # too small as read (100 x 100): dropped as before
        "small": (shapely.box(9000, 9000, 9100, 9100), shapely.box(9000, 9000, 9100, 9100)),
    }
    names = list(read)
    land = np.array([read[n][0] for n in names], dtype=object)
    sea = shapely.difference(domain, shapely.union_all([read[n][1] for n in names]))
    kept, counts = drop_small(sea, at, domain.bounds, None, land, [2, 3], names)
    assert names[2:4] == ["member", "speck"]
    holes = [shapely.Polygon(h) for p in kept for h in p.interiors]
    assert sorted(round(h.area) for h in holes) == sorted(
        round(read[n][1].area) for n in ("shrunk", "member")) + [round(400 * 340)]
    assert counts == {"islands_kept": 3, "islands_dropped": 1, "islands_kept_as_members": 1,
                      "islands_lost": 2, "fragments_dropped": 1, "members_lost": ["speck"],
                      "lakes_dropped": 0}
    # without the land as read, each piece is judged by its own area
    _, alone = drop_small(sea, at, domain.bounds)
    assert (alone["islands_kept"], alone["islands_dropped"]) == (1, 6)
