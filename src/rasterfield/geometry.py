"""The sea to be meshed, as shapely geometry: domain minus land, split into coast and open-sea
pieces, small islands dropped, coastlines coarsened against the size field (paper Sec. 2.1) and
pairs of coastlines closer than the local size found (Sec. 2.3).

The sea is the mesh domain (a box) minus the union of the land polygons. Its rings are cut where
they run along the domain edge: those pieces are the open-sea boundary; the rest are coast pieces,
each of which later becomes one gmsh spline. A ring that never touches the domain edge (an island)
is one closed coast piece.

Coastlines given as lines, not polygons: a closed line is taken as the coast of an island (land
inside the ring); an open line inside the domain is refused, because nothing says which side is
land. Give such coastlines as polygons (or close them along the domain edge).

For gmsh to mesh on every core, :func:`cut_strips` cuts a large sea into strips of about equal
work along straight lines that cross the coast steeply (``"cut"`` pieces, shared by the two
surfaces they separate): gmsh meshes surfaces in parallel, one per thread.

Every length is in CRS units, every area in CRS units squared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
import shapely

from rasterfield.coastclean import CORNER_ANGLE, LandCaps, coast_moved, remove_thin_features
from rasterfield.config import MAX_STRIPS
from rasterfield.grid import Grid, bilinear

ISLAND_FACTOR = 4.0
"""Default ``min_island_area`` is this times the square of the smallest size along the island's
coast: an island of 4 s^2 has a perimeter of about 7 s, so its hole gets at least about seven
boundary edges; anything smaller would be a hole of three or four edges that resolves nothing."""

FOLD_RATIO = 2.0
"""Two points of one coast piece are two sides of an inlet (as close as two coastlines) when
the way between them along the coast is more than this times the straight distance; below it
they are one stretch of coast that merely bends (a corner of 60 degrees gives 2)."""

STRIP_TRIANGLES = 20_000
"""A sea expected to hold fewer triangles than this is not cut (gmsh meshes it in about 0.3 s)."""

STRIP_EACH = 10_000
"""``strips = "auto"`` cuts one strip per this many expected triangles (at most MAX_STRIPS).
gmsh's time per triangle grows with the surface (``benchmarks/bench_gmsh_surfaces.py``: one
thread, a unit square under a smooth MathEval size, 10-15 us per triangle in strips of 5,000,
14-15 in strips of 20,000, 19-21 in surfaces of 81,000, 28 in one of 324,000), so strips pay
even on one core, besides meshing on every core."""

CUT_ANGLE = 45.0
"""A cut crosses the coast at no less than this (degrees), the coast taken over the local size
either side of the crossing: the corners it makes are then 45-135 degrees. (At 60 degrees and
a search of a quarter strip, none of the 18 cuts "auto" asks on the tuned Aegean at N = 20
qualified, 3 of 25 on Indonesia; at 45 degrees and CUT_SEARCH 0.45, 3 and 6.)"""

CUT_SEARCH = 0.45
"""A cut is looked for within this fraction of a strip's width of the place that splits the
work equally, at CUT_CANDIDATES places, nearest first."""

CUT_CANDIDATES = 61

WORK_SAMPLES = 400
"""Lattice points per side on which the work (expected triangles) is estimated."""

_COARSEN_RETRIES = (1.0, 0.25, 0.0)
"""Fractions of ``coarsen`` tried, in order, on a ring whose coarsened version self-intersects or
touches another ring; 0 is the ring as read, which is refused if it is still bad."""


class GeometryError(ValueError):
    """A sea that cannot be meshed; the message names the coastlines and the place."""


@dataclass
class Piece:
    """One boundary curve of the sea.

    Attributes
    ----------
    kind : str
        ``"coast"``, ``"open"`` (the domain edge) or ``"cut"`` (between two strips,
        :func:`cut_strips`: one piece in each of their rings, the same line reversed).
    xy : ndarray of float64, shape (m, 2)
        Points from the start of the piece to its end, in ring order. A closed piece (an island
        or a coast ring that never meets the domain edge) repeats its first point last.
    names : tuple of str
        Ids of the coastlines the piece runs along (empty for open pieces).
    points_in : int
        Number of points before coarsening.
    """

    kind: str
    xy: np.ndarray
    names: tuple[str, ...] = ()
    points_in: int = 0


@dataclass
class SeaGeometry:
    """The sea as pieces grouped into rings and surfaces, ready for gmsh.

    Attributes
    ----------
    bounds : tuple of float
        The mesh domain ``(xmin, ymin, xmax, ymax)``.
    pieces : list of Piece
    surfaces : list of list of list of int
        For every connected part of the sea, its rings (exterior first, then the islands), each
        ring the indices into ``pieces`` of its pieces in order, end of one = start of the next.
    islands : dict
        What :func:`drop_small` kept and dropped: ``islands_kept``, ``islands_dropped`` (smaller
        than ``min_island_area``), ``islands_kept_as_members`` (below it, kept as set members'
        land), ``fragments_dropped`` (pieces the coast treatment split off an island, smaller
        than the threshold), ``islands_lost`` (islands large enough as read that the
        treatment left below :data:`PIECE_FLOOR` of it), ``members_lost`` (the set members'
        among them, by name), ``lakes_dropped`` (separate parts of the sea: lakes, enclosed
        bays).
    min_island_area : float or None
        The fixed threshold from the config, or None for the default (ISLAND_FACTOR s^2).
    coarsen : float
        gamma = coarsen * size (Sec. 2.1).
    repaired : list of str
        Coastlines whose coarsening was reduced because it made rings cross or touch.
    points_added : int
        Points added on coast segments longer than the local spacing (:func:`densify_pieces`).
    close : list of dict
        Pairs of coast pieces closer than the local size (Sec. 2.3): ``names`` (two tuples),
        ``x``, ``y`` (middle of the shortest gap), ``gap``, ``size``.
    corner_angle : float or None
        Corners sharper than this (degrees) were cut and features thinner than the local size
        removed; None: no such treatment.
    removed : list of dict
        The features removed (and necks of land and thin land of set members left), largest
        first, see :func:`rasterfield.coastclean.remove_thin_features`.
    caps : LandCaps
        The size caps around the thin land of set members kept (gmsh meshes with them).
    moved : dict
        How far the meshed coast lies from the coast as read, outside removed features and
        dropped islands, see :func:`rasterfield.coastclean.coast_moved`.
    """

    bounds: tuple[float, float, float, float]
    pieces: list[Piece]
    surfaces: list[list[list[int]]]
    islands: dict = field(default_factory=dict)
    min_island_area: float | None = None
    coarsen: float = 0.5
    repaired: list[str] = field(default_factory=list)
    points_added: int = 0
    close: list[dict] = field(default_factory=list)
    corner_angle: float | None = CORNER_ANGLE
    removed: list[dict] = field(default_factory=list)
    moved: dict = field(default_factory=dict)
    caps: LandCaps = field(default_factory=lambda: LandCaps([]))
    strips: dict = field(default_factory=lambda: {"strips": 1})
    points: tuple[int, int] | None = None

    def _coast_points(self) -> tuple[int, int]:
        """Coast points as read and kept, over the coast pieces as they are now."""
        coast = [p for p in self.pieces if p.kind == "coast"]
        return int(sum(p.points_in for p in coast)), int(sum(len(p.xy) for p in coast))

    def ring_xy(self, ring: list[int]) -> np.ndarray:
        """Closed coordinate array of a ring (first point repeated last)."""
        return _join([self.pieces[k].xy for k in ring])

    def polygons(self) -> shapely.Geometry:
        """The (coarsened) sea as shapely polygons, straight segments between kept points (the
        strips joined again)."""
        sea = shapely.MultiPolygon([
            shapely.Polygon(self.ring_xy(rings[0]), [self.ring_xy(r) for r in rings[1:]])
            for rings in self.surfaces])
        return shapely.union_all(sea.geoms) if self.strips["strips"] > 1 else sea

    def summary(self) -> dict:
        """JSON-ready counts for the mesh report."""
        coast = [p for p in self.pieces if p.kind == "coast"]
        points_in, kept = self.points or self._coast_points()
        return {
            "bounds": list(self.bounds),
            "surfaces": len(self.surfaces),
            "strips": self.strips,
            "coast_curves": len(coast),
            "open_curves": sum(p.kind == "open" for p in self.pieces),
            "cut_curves": sum(p.kind == "cut" for p in self.pieces),
            **self.islands,
            "min_island_area": self.min_island_area if self.min_island_area is not None
            else f"{ISLAND_FACTOR:g} x (smallest size on the island's coast)^2",
            "coarsen": self.coarsen,
            "coast_points_in": points_in,
            "coast_points_kept": kept - self.points_added,
            "coast_points_added": self.points_added,
            "coarsening_reduced_for": self.repaired,
            "close_coastlines": self.close,
            "thin_features": {**_removed_summary(self.removed, self.corner_angle),
                              "size_caps": self.caps.summary()},
            "coast_moved": {**self.moved, "tolerance_relative": self.coarsen},
        }


def _removed_summary(removed: list[dict], corner_angle) -> dict:
    """Counts by kind, the largest removed feature and the first few, for the report."""
    done = [f for f in removed if f["removed"]]
    return {
        "corner_angle_deg": corner_angle,
        "water_removed": sum(f["kind"] == "water" for f in done),
        "land_removed": sum(f["kind"] == "land" for f in done),
        "land_necks_left": sum(f["kind"] == "neck" for f in removed),
        "buffer_errors_refused": sum(f["kind"] == "buffer_error" for f in removed),
        "member_land_left": sum(f["kind"] == "member_land" for f in removed),
        "largest": done[0] if done else None,
        "first": [{k: v for k, v in f.items() if k not in ("points", "widths")}
                  for f in removed[:20]],
    }


def sea_geometry(coastlines, size: np.ndarray, grid: Grid, bounds=None,
                 min_island_area: float | None = None, coarsen: float = 0.5,
                 straits=(), corner_angle: float | None = CORNER_ANGLE, mesh_size_at=None,
                 strips: int | str = 1, keep=(), keep_member_land: bool = True) -> SeaGeometry:
    """The sea of the mesh domain, checked and coarsened.

    Parameters
    ----------
    coastlines : rasterfield.coastlines.Coastlines or None
        In the grid's CRS. None: the whole domain is sea.
    size : ndarray, shape ``grid.shape``
        The size field (CRS units).
    grid : Grid
    bounds : (xmin, ymin, xmax, ymax), optional
        The mesh domain; default ``grid.bounds``. Must lie inside the grid.
    min_island_area : float, optional
        Islands (and enclosed parts of the sea) smaller than this are dropped. Default:
        ISLAND_FACTOR times the square of the smallest size along their coast.
    coarsen : float
        Successive coastline points closer than ``coarsen * size`` collapse (0: none).
    straits : sequence of (indices, indices)
        Coastline sets whose water between them is never removed
        (:func:`rasterfield.coastclean.strait_sides` of the config).
    corner_angle : float or None
        Features thinner than the local size and corners sharper than this (degrees) are
        removed before coarsening (:func:`rasterfield.coastclean.remove_thin_features`);
        None: no such treatment.
    mesh_size_at : callable, optional
        ``mesh_size_at(x, y) -> ndarray``: the size gmsh meshes with, against which features
        are thin and islands small (default: ``size`` bilinearly; a nested build's finer
        levels, :func:`rasterfield.nesting.composite`, hold sizes the base grid floors).
        Coarsening, densifying and the coast's displacement use ``size``.
    keep : sequence of int
        Positions in ``coastlines`` of land never dropped as an island too small for the size
        (set members: a field was asked for them), unless the treatment left less than
        :data:`PIECE_FLOOR` of them; ``islands_kept_as_members`` counts those kept below the
        threshold, ``members_lost`` names those the treatment left below the floor.
    strips : int or "auto"
        The sea is cut into this many strips of about equal work (:func:`cut_strips`), the last
        step; 1: not cut.
    keep_member_land : bool
        The treatment keeps the thin land of set members (see
        :func:`rasterfield.coastclean.remove_thin_features`).

    Raises
    ------
    GeometryError
        The grid does not cover the domain, a land polygon is invalid, an open line lies in the
        domain, the domain holds no sea, or rings cross or touch even without coarsening.
    """
    bounds = _domain(bounds, grid)
    sea_in = sea_polygons(coastlines, bounds)
    sea, removed = sea_in, []

    def size_at(x, y):
        return bilinear(size, grid, x, y)

    judge = mesh_size_at or size_at
    if corner_angle is not None:
        sea, removed = remove_thin_features(sea_in, judge, bounds, coastlines, straits,
                                            corner_angle, keep_member_land)
    caps = LandCaps(removed)
    capped = caps.capped(judge)
    polys, islands = drop_small(sea, capped, bounds, min_island_area,
                                land_shapes(coastlines),
                                np.asarray(keep, np.int64),
                                coastlines.ids if coastlines is not None else ())
    if not polys:
        raise GeometryError(f"the mesh domain {list(bounds)} holds no sea: only "
                            f"{islands['lakes_dropped']} enclosed water bodies smaller than the "
                            "minimum island area")
    pieces, surfaces = split_rings(polys, bounds)
    _name_pieces(pieces, coastlines, bounds)
    repaired = coarsen_pieces(pieces, surfaces, size, grid, coarsen, corner_angle, caps)
    added = densify_pieces(pieces, size, grid, caps=caps)
    geometry = SeaGeometry(bounds, pieces, surfaces, min_island_area=min_island_area,
                           coarsen=coarsen, repaired=repaired, points_added=added,
                           corner_angle=corner_angle, removed=removed, islands=islands,
                           caps=caps)
    geometry.close = close_coastlines(geometry, size, grid)
    # what the mesh leaves out on purpose (removed features, dropped islands and lakes) is
    # not the coast moving
    left_out = shapely.symmetric_difference(sea_in, shapely.MultiPolygon(polys))
    geometry.moved = coast_moved(_coast_of(sea_in, bounds), _linestrings(
        [p.xy for p in pieces if p.kind == "coast"]) if any(p.kind == "coast" for p in pieces)
        else shapely.LineString(), left_out, size_at, grid.resolution / 2,
        cut=_coast_of(sea, bounds) if removed else None)
    return cut_strips(geometry, capped, strips)


def _coast_of(sea, bounds) -> shapely.Geometry:
    """The sea's boundary without the domain edge (the coast as read)."""
    edge = shapely.buffer(shapely.box(*bounds).exterior, 1e-9 * max(bounds[2] - bounds[0],
                                                                    bounds[3] - bounds[1]))
    return shapely.difference(shapely.boundary(sea), edge)


def _domain(bounds, grid: Grid) -> tuple[float, float, float, float]:
    gb = grid.bounds
    if bounds is None:
        return gb
    bounds = tuple(float(b) for b in bounds)
    tol = 1e-6 * grid.resolution
    if (bounds[0] < gb[0] - tol or bounds[1] < gb[1] - tol or bounds[2] > gb[2] + tol
            or bounds[3] > gb[3] + tol):
        raise GeometryError(
            f"the size grid {[round(b, 6) for b in gb]} does not cover the mesh domain "
            f"[mesh] bounds = {list(bounds)}; enlarge [grid] bounds or shrink [mesh] bounds")
    return bounds


def sea_polygons(coastlines, bounds) -> shapely.Geometry:
    """Domain box minus the union of the land polygons (closed lines count as islands).

    Raises GeometryError for invalid land polygons (named, with shapely's reason and place), open
    lines inside the domain, and a domain that land covers entirely.
    """
    domain = shapely.box(*bounds)
    if coastlines is None or not len(coastlines):
        return domain
    ids = np.array(coastlines.ids, dtype=object)
    # a land polygon may hold the whole domain without its coastline entering it
    shapes = np.where(shapely.is_missing(coastlines.land), coastlines.lines, coastlines.land)
    near = np.flatnonzero(shapely.intersects(shapes, domain))
    land = []
    for k in near:
        poly = coastlines.land[k]
        if poly is not None:
            land.append((k, poly))
            continue
        parts = shapely.get_parts(coastlines.lines[k])
        closed = shapely.is_closed(parts)
        open_inside = parts[~closed & shapely.intersects(parts, domain)]
        if open_inside.size:
            xy = shapely.get_coordinates(open_inside[0])[0]
            raise GeometryError(
                f"coastline {ids[k]!r} is an open line inside the mesh domain (starting at "
                f"x={xy[0]:.6g}, y={xy[1]:.6g}): nothing says which side is land; give it as a "
                "polygon, or as a closed ring around the land")
        land.extend((k, shapely.Polygon(p)) for p in parts[closed])
    if not land:
        return domain
    which = np.array([k for k, _ in land])
    polys = np.array([p for _, p in land], dtype=object)
    bad = ~shapely.is_valid(polys)
    # a polygon may be invalid only outside the domain (clipping a lon/lat box and reprojecting
    # can do that): what lies inside the domain is all that matters
    polys[bad] = shapely.clip_by_rect(polys[bad], *bounds)
    bad = ~shapely.is_valid(polys)
    if bad.any():
        reasons = shapely.is_valid_reason(polys[bad])
        named = [f"{ids[k]!r} ({r})" for k, r in zip(which[bad][:5], reasons[:5])]
        raise GeometryError(
            f"{int(bad.sum())} land polygon(s) are not valid, so the sea cannot be cut out of "
            f"the domain: {', '.join(named)}; fix the coastline file (e.g. shapely.make_valid)")
    sea = shapely.difference(domain, shapely.union_all(polys))
    if sea.is_empty or sea.area <= 0:
        raise GeometryError(f"the mesh domain {list(bounds)} holds no sea: land covers it all")
    return sea


def too_small_islands(coastlines, size: np.ndarray, grid: Grid, bounds,
                      min_island_area=None) -> np.ndarray:
    """Positions of the coastlines that the mesher would drop as islands too small for the size
    field (see :func:`drop_small`): land (a polygon or a closed line) inside the mesh domain,
    touching no other coastline's land (:func:`island_candidates`), smaller than
    ``min_island_area`` or, by default, :data:`ISLAND_FACTOR` times the square of the smallest
    size along its coast.

    The build drops them before its fields are final (:func:`rasterfield.pipeline.write_build`),
    so the size field is not refined around islands the mesh does not have.
    """
    candidates, area = island_candidates(coastlines, bounds)
    if not candidates.size:
        return candidates
    if min_island_area is None:
        xy, where = shapely.get_coordinates(coastlines.lines[candidates], return_index=True)
        smallest = np.full(len(candidates), np.inf)
        np.minimum.at(smallest, where, bilinear(size, grid, xy[:, 0], xy[:, 1]))
        threshold = ISLAND_FACTOR * smallest ** 2
    else:
        threshold = float(min_island_area)
    return candidates[area < threshold]


def land_shapes(coastlines) -> np.ndarray:
    """The land of every coastline as one shapely geometry each (its polygons, or the polygons
    of its closed lines; empty for an open line)."""
    if coastlines is None:
        return np.empty(0, dtype=object)
    return np.array([land if land is not None else
                     shapely.union_all([shapely.Polygon(p) for p in shapely.get_parts(line)
                                        if p.is_closed and len(p.coords) >= 4])
                     for line, land in zip(coastlines.lines, coastlines.land)], dtype=object)


def island_candidates(coastlines, bounds) -> tuple[np.ndarray, np.ndarray]:
    """The coastlines :func:`too_small_islands` judges by their size, and their areas: land (a
    polygon or a closed line) inside the mesh domain ``bounds`` touching no other coastline's
    land. Returns ``(positions, areas)`` (int64, float64)."""
    none = np.empty(0, np.int64), np.empty(0)
    if coastlines is None or not len(coastlines):
        return none
    shapes = land_shapes(coastlines)
    domain = shapely.box(*bounds)
    # invalid land is left to the mesher, which names it
    inside = (~shapely.is_empty(shapes) & shapely.is_valid(shapes)
              & shapely.within(shapes, domain) & ~shapely.intersects(shapes, domain.exterior))
    candidates = np.flatnonzero(inside)
    if not candidates.size:
        return none
    i, j = shapely.STRtree(shapes).query(shapes[candidates], predicate="intersects")
    touching = np.unique(candidates[i[candidates[i] != j]])
    candidates = np.setdiff1d(candidates, touching)
    return candidates, shapely.area(shapes[candidates])


PIECE_FLOOR = 0.1
"""An island is meshed only if the treatment before meshing left it at least this fraction of
the island threshold (about 0.6 s across), or of its area as read where that is smaller (a set
member's): below, it peeled the island, thinner than the local size, down to a speck no
triangle fits (one of GSHHS l, kept for its area as read, left 14 slivers on the Arctic of
Table 1 as printed). Reported as ``islands_lost`` (set members by name in ``members_lost``)."""


def drop_small(sea, size_at, bounds, min_island_area=None, land=(), members=(), names=()):
    """Drop islands (holes) and enclosed parts of the sea (lakes, bays cut off by land) smaller
    than the island threshold; parts that reach the domain edge are open sea and always kept.

    An island is judged as the build judged it (:func:`too_small_islands`): by the area of its
    land as read (``land``: :func:`land_shapes`), not by the area left after the treatment
    before meshing, which may shrink it, as long as that is at least :data:`PIECE_FLOOR` of the
    threshold. A hole is the island of the land it holds the most of; the other pieces the
    treatment split off that land are fragments, judged by their own area. The islands of set
    members (positions ``members`` in ``land``) are kept below the threshold, unless the
    treatment left less than :data:`PIECE_FLOOR` of their land.

    ``size_at(x, y) -> ndarray``: the size field (CRS units). Returns ``(polygons, counts)``,
    ``counts`` as :attr:`SeaGeometry.islands` (``members_lost`` by ``names``).
    """
    polys = [p for p in shapely.get_parts(sea) if p.area > 0]
    rings = np.array([p.exterior for p in polys] + [h for p in polys for h in p.interiors],
                     dtype=object)
    owner = np.array([k for k in range(len(polys))]
                     + [k for k, p in enumerate(polys) for _ in p.interiors], dtype=np.int64)
    filled = shapely.polygons(rings)
    area = shapely.area(filled)
    if min_island_area is None:
        xy, where = shapely.get_coordinates(rings, return_index=True)
        s = size_at(xy[:, 0], xy[:, 1])
        smallest = np.full(len(rings), np.inf)
        np.minimum.at(smallest, where, s)
        threshold = ISLAND_FACTOR * smallest ** 2
    else:
        threshold = np.full(len(rings), float(min_island_area))
    is_hole = np.arange(len(rings)) >= len(polys)
    open_sea = ~is_hole & shapely.intersects(rings, shapely.box(*bounds).exterior)
    read = np.zeros(len(rings))  # the land as read, for a hole that is an island's main piece
    fragment = np.zeros(len(rings), bool)
    member_of = np.full(len(rings), -1, np.int64)
    land = np.asarray(land, dtype=object)
    usable = np.flatnonzero(~shapely.is_empty(land) & shapely.is_valid(land)) if len(land) \
        else np.empty(0, np.int64)
    hole_at = np.flatnonzero(is_hole)
    if usable.size and hole_at.size:
        j, h = shapely.STRtree(filled[hole_at]).query(land[usable], predicate="intersects")
        h, j = hole_at[h], usable[j]
        overlap = shapely.area(shapely.intersection(filled[h], land[j]))
        # per land, its largest piece (stable: ties to the first hole)
        order = np.lexsort((-overlap, j))
        first = np.r_[True, j[order][1:] != j[order][:-1]]
        main_h, main_j = h[order][first], j[order][first]
        np.add.at(read, main_h, shapely.area(land[main_j]))
        fragment[np.setdiff1d(h, main_h)] = True
        is_member = np.isin(main_j, members)
        member_of[main_h[is_member]] = main_j[is_member]
    judged = np.maximum(area, read)
    member = member_of >= 0
    # not peeled down to a speck (an island smaller than the threshold as read, kept as a set
    # member, against its own area)
    whole = area >= PIECE_FLOOR * np.minimum(threshold, judged)
    big = ((judged >= threshold) & whole) | open_sea
    kept_member = member & ~big & whole
    kept_ring = big | kept_member
    owed = (judged >= threshold) | member  # kept by the build, or named: lost if dropped
    kept = []
    for k, p in enumerate(polys):
        if not kept_ring[k]:
            continue
        holes = [rings[j] for j in np.flatnonzero(is_hole & kept_ring & (owner == k))]
        kept.append(shapely.Polygon(p.exterior, holes))
    alive = is_hole & kept_ring[owner]
    dropped = alive & ~kept_ring
    return kept, {
        "islands_kept": int((alive & kept_ring).sum()),
        "islands_dropped": int((dropped & ~fragment & ~owed).sum()),
        "islands_kept_as_members": int((alive & kept_member).sum()),
        "islands_lost": int((dropped & owed).sum()),
        "fragments_dropped": int((dropped & fragment).sum()),
        "members_lost": sorted({str(names[k]) if len(names) else int(k)
                                for k in member_of[dropped & member]}),
        "lakes_dropped": int((~is_hole & ~kept_ring).sum())}


def split_rings(polys, bounds, cuts=None):
    """Cut every ring where it runs along the domain edge (and along the cut lines ``cuts``,
    ``(axis, coordinates)``: x = c for axis 0, y = c for axis 1).

    Returns ``(pieces, surfaces)`` as in :class:`SeaGeometry`, pieces not yet named. Points
    within a hair of the domain edge (or a cut) are snapped onto it, so the open (and cut)
    pieces are exactly straight.
    """
    xmin, ymin, xmax, ymax = bounds
    eps = 1e-9 * max(xmax - xmin, ymax - ymin)
    axis, at = cuts if cuts else (0, ())
    pieces, surfaces = [], []
    for poly in polys:
        rings = []
        for ring in [poly.exterior, *poly.interiors]:
            xy = shapely.get_coordinates(ring).copy()
            lines = [(0, xmin), (1, ymin), (0, xmax), (1, ymax)] + [(axis, c) for c in at]
            sides = np.column_stack([np.abs(xy[:, a] - c) <= eps for a, c in lines])
            for j, (a, c) in enumerate(lines):
                xy[sides[:, j], a] = c
            # a straight segment with both ends on one side of the box (or one cut) lies along it
            along = sides[:-1] & sides[1:]
            kind = np.where(along[:, 4:].any(axis=1), 2, np.where(along[:, :4].any(axis=1), 1, 0))
            rings.append(_runs(xy, kind, pieces))
        surfaces.append(rings)
    return pieces, surfaces


_KINDS = ("coast", "open", "cut")


def _runs(xy, kind, pieces) -> list[int]:
    """Append the runs of a closed ring (segments of ``kind``: 0 coast, 1 open, 2 cut) to
    ``pieces``."""
    n = len(kind)
    first = len(pieces)
    change = np.flatnonzero(kind != np.roll(kind, 1))
    if not change.size:
        pieces.append(Piece(_KINDS[kind[0]], xy, points_in=len(xy)))
        return [first]
    shift = change[0]
    ring = np.vstack([xy[shift:-1], xy[:shift + 1]])
    edge = np.roll(kind, -shift)
    starts = np.append(change - shift, n)
    for a, b in zip(starts[:-1], starts[1:]):
        part = ring[a:b + 1]
        if edge[a]:
            part = _straighten(part)
        pieces.append(Piece(_KINDS[edge[a]], part, points_in=len(part)))
    return list(range(first, len(pieces)))


def _straighten(xy: np.ndarray) -> np.ndarray:
    """An open piece with only its ends and the domain corners it turns round: every point of it
    becomes a gmsh point, hence a mesh node, and a node left a few metres from where the coast
    meets the domain edge (where a land polygon was clipped) made a sliver there."""
    d = np.diff(xy, axis=0)
    # a point stays where the piece turns: the domain edge changes from x = const to y = const
    turn = (np.abs(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0])
            > 1e-12 * (np.abs(d[:-1]).sum(1) * np.abs(d[1:]).sum(1)))
    return xy[np.concatenate([[True], turn, [True]])]


def cut_strips(geometry: SeaGeometry, size_at, strips: int | str) -> SeaGeometry:
    """The sea cut into ``strips`` strips of about equal work (``"auto"``: one per STRIP_EACH
    expected triangles), for gmsh to mesh in parallel (one surface per thread) and in smaller
    surfaces, which it meshes faster; ``geometry`` itself where it is not cut (``strips`` says
    why).

    The work is the expected number of triangles, 4 / (sqrt 3 s^2) per unit area of sea, on a
    lattice of WORK_SAMPLES points a side. The cuts are straight lines across the longer side
    of the domain at the places that split it equally, each moved (by up to CUT_SEARCH of a
    strip's width) to the nearest place where every crossing with the coast is steep
    (CUT_ANGLE over the local size either side), every stretch of it through the sea at least
    twice the local size long and through land at least the local size, and its inside at
    least half the local size from any coast; a cut that finds no such place is left out.
    Below STRIP_TRIANGLES the sea is not cut. The coast is cut at the crossings only (no point
    moves), so each strip's 1D mesh meets its neighbour's on the shared line.
    """
    if strips == 1:
        return geometry
    xmin, ymin, xmax, ymax = geometry.bounds
    axis = 0 if xmax - xmin >= ymax - ymin else 1
    lo, hi = geometry.bounds[axis], geometry.bounds[axis + 2]
    sea = geometry.polygons()
    n = WORK_SAMPLES
    dx, dy = (xmax - xmin) / n, (ymax - ymin) / n
    x, y = np.meshgrid(xmin + (np.arange(n) + 0.5) * dx, ymin + (np.arange(n) + 0.5) * dy)
    wet = shapely.contains_xy(sea, x, y)
    work = np.zeros((n, n))
    work[wet] = 4 / (np.sqrt(3) * size_at(x[wet], y[wet]) ** 2) * dx * dy
    total = float(work.sum())
    info = {"strips": 1, "triangles_expected": round(total)}
    if total < STRIP_TRIANGLES:
        geometry.strips = {**info, "reason": f"fewer than {STRIP_TRIANGLES:,} triangles expected"}
        return geometry
    if strips == "auto":
        strips = min(MAX_STRIPS, math.ceil(total / STRIP_EACH))
    share = np.concatenate([[0.0], np.cumsum(work.sum(axis=axis))]) / total
    edges = np.linspace(lo, hi, n + 1)
    width = (hi - lo) / strips
    shore = _Shore(sea)
    at = []
    for j in range(1, strips):
        middle = float(np.interp(j / strips, share, edges))
        offsets = np.linspace(-CUT_SEARCH, CUT_SEARCH, CUT_CANDIDATES) * width
        for c in middle + offsets[np.argsort(np.abs(offsets), kind="stable")]:
            if (at[-1] if at else lo) + width / 4 < c < hi - width / 4 and _cut_ok(
                    shore, axis, float(c), geometry.bounds, size_at):
                at.append(float(c))
                break
    if not at:
        geometry.strips = {**info, "reason": "no line crosses the coast steeply enough, clear of "
                                             "it and of land thinner than the size"}
        return geometry
    bounds = [lo, *at, hi]
    boxes = [shapely.box(*((a, ymin, b, ymax) if axis == 0 else (xmin, a, xmax, b)))
             for a, b in zip(bounds[:-1], bounds[1:])]
    polys = [p for b in boxes for p in shapely.get_parts(shapely.intersection(sea, b))
             if isinstance(p, shapely.Polygon) and p.area > 0]
    pieces, surfaces = split_rings(polys, geometry.bounds, (axis, at))
    _names_from(pieces, geometry.pieces, geometry.bounds)
    return replace(geometry, pieces=pieces, surfaces=surfaces,
                   strips={**info, "strips": len(at) + 1, "axis": "xy"[axis], "at": at},
                   points=geometry._coast_points())


class _Shore:
    """The sea's rings as numpy segments, for :func:`cut_strips` to test many lines quickly
    (a line's crossings from an STRtree of the segments, arc lengths by interpolation): on
    the tuned Aegean at N = 20, 18 cuts of 41 candidates each took 3.3 s with shapely's
    intersection, projection and interpolation on the whole rings (and threaded kd-tree
    queries for the size caps), 0.59 s so."""

    def __init__(self, sea):
        xy = [shapely.get_coordinates(r) for r in shapely.get_rings(shapely.get_parts(sea))]
        self.xy = xy
        self.a = np.concatenate([p[:-1] for p in xy])
        self.b = np.concatenate([p[1:] for p in xy])
        self.ring = np.repeat(np.arange(len(xy)), [len(p) - 1 for p in xy])
        self.arcs = [np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
                     for p in xy]
        self.start = np.concatenate([arc[:-1] for arc in self.arcs])
        self.tree = shapely.STRtree(shapely.linestrings(np.stack([self.a, self.b], axis=1)))
        self.sea = sea
        shapely.prepare(sea)

    def runs(self, axis: int, c: float, a: float, b: float):
        """The stretches of the line ``axis`` = c (from a to b) in the sea: their ends along
        the line (runs, 2), and the segment and its fraction at each end; None where a vertex
        of the rings lies on the line."""
        line = shapely.LineString([(c, a), (c, b)] if axis == 0 else [(a, c), (b, c)])
        k = self.tree.query(line)
        u, v = self.a[k, axis], self.b[k, axis]
        if np.any(u == c) or np.any(v == c):
            return None
        k = k[(u - c) * (v - c) < 0]
        t = (c - self.a[k, axis]) / (self.b[k, axis] - self.a[k, axis])
        w = self.a[k, 1 - axis] + t * (self.b[k, 1 - axis] - self.a[k, 1 - axis])
        order = np.argsort(w, kind="stable")
        w, k, t = w[order], k[order], t[order]
        mid = (w[:-1] + w[1:]) / 2
        wet = np.flatnonzero(shapely.contains_xy(
            self.sea, *((np.full_like(mid, c), mid) if axis == 0 else (mid, np.full_like(mid, c)))))
        pair = np.stack([wet, wet + 1], axis=1)
        return w[pair], k[pair], t[pair]

    def around(self, k: int, t: float, d: float) -> np.ndarray:
        """The points of segment ``k``'s ring at arc length ``d`` before and after the point
        at fraction ``t`` of the segment, (2, 2)."""
        arc, xy = self.arcs[self.ring[k]], self.xy[self.ring[k]]
        at = self.start[k] + t * float(np.hypot(*(self.b[k] - self.a[k])))
        u = np.array([at - d, at + d]) % arc[-1]
        return np.column_stack([np.interp(u, arc, xy[:, 0]), np.interp(u, arc, xy[:, 1])])


def _cut_ok(shore: _Shore, axis, c, bounds, size_at) -> bool:
    """Whether the line ``axis`` = c crosses the sea as :func:`cut_strips` asks."""
    a, b = bounds[1 - axis], bounds[3 - axis]
    found = shore.runs(axis, c, a, b)
    if found is None or not len(found[0]):
        return False
    ends, seg, frac = found
    exy = np.empty((*ends.shape, 2))
    exy[..., axis], exy[..., 1 - axis] = c, ends
    s_end = size_at(exy[..., 0].ravel(), exy[..., 1].ravel()).reshape(ends.shape)
    if np.any(ends[:, 1] - ends[:, 0] < 2 * s_end.max(axis=1)):
        return False
    # the land between two runs at least the local size across (a cut 600 m from the tip of a
    # land wedge, under a size of 7 km, left a sliver there on the tuned Indonesia at N = 20)
    if np.any(ends[1:, 0] - ends[:-1, 1] < np.maximum(s_end[1:, 0], s_end[:-1, 1])):
        return False
    direction = np.eye(2)[1 - axis]
    edge = (np.abs(ends - a) < 1e-9 * (b - a)) | (np.abs(ends - b) < 1e-9 * (b - a))
    for j, e in zip(*np.nonzero(~edge)):  # at the domain edge: a right angle
        # the coast's chords over the local size either side of the crossing
        v = shore.around(seg[j, e], frac[j, e], s_end[j, e]) - exy[j, e]
        norm = np.hypot(*v.T)
        if np.any(norm == 0) or np.any(np.degrees(np.arccos(np.minimum(
                1.0, np.abs(v @ direction) / np.maximum(norm, 1e-300)))) < CUT_ANGLE):
            return False
    # the inside of each run, beyond a size from either end, half a size from any coast
    for (w0, w1), (s0, s1) in zip(ends, s_end):
        u = np.arange(w0 + s0, w1 - s1, min(s0, s1) / 2)
        if len(u):
            xy = np.empty((len(u), 2))
            xy[:, axis], xy[:, 1 - axis] = c, u
            if shore.tree.query(shapely.points(xy), predicate="dwithin",
                                distance=0.5 * size_at(xy[:, 0], xy[:, 1])).size:
                return False
    return True


def _names_from(pieces, named, bounds) -> None:
    """Name each coast piece after the coast pieces of ``named`` it lies on (a hair's width)."""
    coast = [k for k, p in enumerate(pieces) if p.kind == "coast"]
    old = [p for p in named if p.kind == "coast"]
    if not coast or not old:
        return
    tol = 1e-7 * max(bounds[2] - bounds[0], bounds[3] - bounds[1])
    hit, line = shapely.STRtree(_linestrings([p.xy for p in old])).query(
        _linestrings([pieces[k].xy for k in coast]), predicate="dwithin", distance=tol)
    for j, k in enumerate(coast):
        pieces[k].names = tuple(sorted({n for i in line[hit == j] for n in old[i].names})) or (
            "?",)


def _name_pieces(pieces, coastlines, bounds) -> None:
    """Name each coast piece after the coastlines it runs along (a hair's width)."""
    coast = [k for k, p in enumerate(pieces) if p.kind == "coast"]
    if coastlines is None or not len(coastlines) or not coast:
        return
    tol = 1e-7 * max(bounds[2] - bounds[0], bounds[3] - bounds[1])
    tree = shapely.STRtree(coastlines.lines)
    lines = _linestrings([pieces[k].xy for k in coast])
    hit, line = tree.query(lines, predicate="dwithin", distance=tol)
    for j, k in enumerate(coast):
        pieces[k].names = tuple(sorted({coastlines.ids[i] for i in line[hit == j]})) or ("?",)


def coarsen_line(xy: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """Boolean mask of the points of a polyline kept by the coarsening of Sec. 2.1.

    Parameters
    ----------
    xy : ndarray, shape (m, 2)
        Points in order (CRS units); a closed ring repeats its first point last.
    gamma : ndarray, shape (m,)
        Collapse distance at each point (CRS units).

    Returns
    -------
    ndarray of bool, shape (m,)
        The two ends are always kept. A closed ring keeps at least three distinct points.
    """
    from rasterfield._coarsen import coarsen_kernel

    xy = np.ascontiguousarray(xy, np.float64)
    keep = coarsen_kernel(xy, np.ascontiguousarray(gamma, np.float64),
                           np.array([0, len(xy)], np.int64))
    if len(xy) > 3 and np.array_equal(xy[0], xy[-1]) and keep.sum() < 4:
        keep[[len(xy) // 3, 2 * len(xy) // 3]] = True
    return keep


def densify_pieces(pieces, size: np.ndarray, grid: Grid, passes: int = 6, caps=None) -> int:
    """Split the coast segments that are longer than the local spacing; returns points added.

    gmsh's spline through the kept points (a Catmull-Rom curve) overshoots at sharp corners by a
    fraction of the distance between points: with points kilometres apart (coarse coastline
    data) it loops across itself and its neighbours. The spacing is therefore at most the local
    size, and at most half the distance to the nearest other stretch of coast, so that the
    overshoot stays a fraction of the gap; but not below a tenth of a cell. Another stretch is
    another coast piece, or a part of the same piece more than ``FOLD_RATIO`` times farther
    along the curve than across: the two sides of an inlet or a fjord mouth, which are one piece
    (a spline through kilometre-spaced points at the sharp turn of a 100 m wide fjord mouth
    crossed the opposite side on GSHHS 'l' Ellesmere). A segment is cut into equal
    parts no longer than the smallest spacing at its ends and its middle, and the new segments
    are checked again (``passes`` times), so a dip between two far points is not missed. The
    polylines keep their shape: only points on their segments are added. ``caps``
    (:class:`rasterfield.coastclean.LandCaps`) cap the size and the floor near the thin land
    kept: a spline through points a tenth of a cell apart crossed itself on a thin island
    10 m wide (GSHHS i, Komodo).
    """
    coast = [k for k, p in enumerate(pieces) if p.kind == "coast"]
    if not coast:
        return 0
    # a tree of the segments, not of whole pieces: a point's distance to a long coastline is
    # costly, to the few short segments near it cheap
    xys = [pieces[k].xy for k in coast]
    ends = np.stack([np.vstack([xy[:-1] for xy in xys]), np.vstack([xy[1:] for xy in xys])], 1)
    segments = shapely.linestrings(ends)
    segment_owner = np.repeat(np.arange(len(coast)), [len(xy) - 1 for xy in xys])
    arc = _arc_lengths(xys)
    curves = _Curves(segment_owner, np.vstack([np.column_stack([t[:-1], t[1:]]) for t in arc]),
                     np.array([t[-1] for t in arc]),
                     np.array([np.array_equal(xy[0], xy[-1]) for xy in xys]))
    tree = shapely.STRtree(segments)
    before = sum(len(pieces[k].xy) for k in coast)
    for _ in range(passes):
        xys = [pieces[k].xy for k in coast]
        a = np.vstack([xy[:-1] for xy in xys])
        b = np.vstack([xy[1:] for xy in xys])
        owner = np.repeat(np.arange(len(coast)), [len(xy) - 1 for xy in xys])
        arc = _arc_lengths(xys)
        arc_a = np.concatenate([t[:-1] for t in arc])
        arc_b = np.concatenate([t[1:] for t in arc])
        probes = np.concatenate([a, (a + b) / 2, b])
        spacing = _spacing(probes, np.tile(owner, 3),
                           np.concatenate([arc_a, (arc_a + arc_b) / 2, arc_b]), segments, curves,
                           tree, size, grid, caps)
        local = spacing.reshape(3, -1).min(axis=0)
        parts = np.maximum(1, np.ceil(np.hypot(*(b - a).T) / local)).astype(np.int64)
        if (parts == 1).all():
            break
        seg = np.repeat(np.arange(len(a)), parts)
        t = (np.arange(len(seg)) - np.repeat(np.cumsum(parts) - parts, parts)) / parts[seg]
        new = a[seg] + t[:, None] * (b[seg] - a[seg])
        starts = np.cumsum([0] + [len(xy) - 1 for xy in xys])
        cut = np.cumsum(parts)[starts[1:] - 1]
        for j, (k, xy) in enumerate(zip(coast, xys)):
            lo = cut[j - 1] if j else 0
            pieces[k].xy = np.vstack([new[lo:cut[j]], xy[-1:]])
    return sum(len(pieces[k].xy) for k in coast) - before


@dataclass
class _Curves:
    """The coast segments' pieces, arc-length spans along them, piece lengths and closure."""

    owner: np.ndarray
    arc: np.ndarray
    length: np.ndarray
    closed: np.ndarray


def _arc_lengths(xys) -> list[np.ndarray]:
    """Arc length from the start of each polyline at each of its points."""
    return [np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))]) for xy in xys]


_SPACING_PAIRS = 1 << 22  # (point, segment) pairs per block of the spacing search: ~200 MB


def _nearest_other(gap, hit, seg, points, owner, arc, segments, curves, s) -> None:
    """``gap[i] = min(gap[i], distance to the nearest other stretch of coast)`` over the
    (point, segment) pairs ``hit, seg``."""
    d = shapely.distance(shapely.points(points[hit]), segments[seg])
    same = owner[hit] == curves.owner[seg]
    lo, hi = curves.arc[seg].T
    along = np.maximum(0.0, np.maximum(lo - arc[hit], arc[hit] - hi))
    # round a closed piece the other way
    other_way = curves.length[curves.owner[seg]] - (hi - lo) - along
    along = np.where(curves.closed[curves.owner[seg]], np.minimum(along, other_way), along)
    # the far side of an inlet counts only closer than the size, where the 1D mesh can cross
    # it: wider fjords are many (the Arctic), and a spline a size apart bulges far less
    # (the arc lengths of a point and of the segment it lies on differ by rounding)
    other = ~same | ((along > FOLD_RATIO * d + 1e-6 * s[hit]) & (d < s[hit]))
    np.minimum.at(gap, hit[other], d[other])


def _spacing(points, owner, arc, segments, curves: _Curves, tree, size, grid,
             caps=None) -> np.ndarray:
    """min(size, half the distance to the nearest other stretch of coast within twice that
    size), floored at a tenth of a cell or at the cap (``caps``), at each point (CRS units).
    ``arc`` is each point's arc length along its piece ``owner``."""
    s = bilinear(size, grid, points[:, 0], points[:, 1])
    floor = grid.resolution / 10
    if caps:
        cap = caps.at(points[:, 0], points[:, 1], np.maximum(s, floor))
        s, floor = np.minimum(s, cap), np.minimum(floor, cap)
    gap = np.full(len(points), np.inf)
    # by blocks of points: where sizes are hundreds of km, every segment is within reach of
    # every point, and all the pairs at once ran out of memory (the paper's Arctic read in deg)
    step = max(1, _SPACING_PAIRS // max(1, len(segments)))
    for lo in range(0, len(points), step):
        block = slice(lo, lo + step)
        hit, seg = tree.query(shapely.points(points[block]), predicate="dwithin",
                              distance=2 * s[block])
        hit += lo
        _nearest_other(gap, hit, seg, points, owner, arc, segments, curves, s)
    return np.maximum(np.minimum(s, gap / 2), floor)


def coarsen_pieces(pieces, surfaces, size, grid, coarsen: float,
                   corner_angle: float | None = None, caps=None) -> list[str]:
    """Coarsen every coast piece in place; rings that then cross or touch are redone with less
    coarsening (see _COARSEN_RETRIES). Returns the names of the coastlines so repaired.

    ``corner_angle``: where the coarsening makes a corner of the sea sharper than this
    (degrees), the points it dropped on either side come back (:func:`_keep_corners`): one
    kept point closer than the size to a corner cut before coarsening is dropped, and the cut
    corner turned back into a sharp one (the tip of a fjord of GSHHS l, bevelled 1.5 km wide
    under a size of 4 km, came back a 17 degree corner, with a sliver in it).

    ``caps`` (:class:`rasterfield.coastclean.LandCaps`): the size near the thin land kept is
    capped.

    Raises GeometryError naming the coastlines and the place when rings cross or touch even as
    read.
    """
    original = [p.xy for p in pieces]
    rings = [(s, r) for s, rs in enumerate(surfaces) for r in range(len(rs))]
    ring_of = np.empty(len(pieces), np.int64)
    for j, (s, r) in enumerate(rings):
        ring_of[surfaces[s][r]] = j
    coast = np.array([p.kind == "coast" for p in pieces])
    xy = np.vstack(original)
    s = bilinear(size, grid, xy[:, 0], xy[:, 1])
    if caps:
        s = np.minimum(s, caps.at(xy[:, 0], xy[:, 1], s))
    gamma0 = np.split(s, np.cumsum([len(p) for p in original])[:-1])
    factor = np.where(coast, coarsen, 0.0)
    todo = np.flatnonzero(coast & (factor > 0))
    level = np.zeros(len(pieces), np.int64)
    masks = [np.ones(len(p), bool) for p in original]
    while True:
        for k in todo:
            masks[k] = coarsen_line(original[k], factor[k] * gamma0[k])
        if corner_angle is not None:
            _keep_corners(original, masks, coast, surfaces, corner_angle)
        for k in np.flatnonzero(coast):
            pieces[k].xy = original[k][masks[k]]
        bad, where = _bad_rings([_join([pieces[k].xy for k in surfaces[s][r]]) for s, r in rings])
        if not bad.size:
            break
        todo = np.flatnonzero(np.isin(ring_of, bad) & coast & (factor > 0))
        if not todo.size:
            names = sorted({n for j in bad for k in surfaces[rings[j][0]][rings[j][1]]
                            for n in pieces[k].names})
            raise GeometryError(
                f"the sea's boundary crosses or touches itself near {where}, along coastline(s) "
                f"{names[:10]}: the polygons touch at a point or overlap; separate or merge them")
        level[todo] += 1
        factor[todo] = coarsen * np.array(_COARSEN_RETRIES)[np.minimum(level[todo],
                                                                       len(_COARSEN_RETRIES) - 1)]
    repaired = np.flatnonzero(coast & (level > 0))
    return sorted({n for k in repaired for n in pieces[k].names})


_CORNER_PASSES = 8
"""Times :func:`_keep_corners` looks again (each pass brings back the points around the
corners it found, which can leave a sharp corner next to them)."""


def _keep_corners(original, masks, coast, surfaces, corner_angle: float) -> None:
    """Where the coarsened rings have a corner of the sea sharper than ``corner_angle`` that
    the ring as read does not have there, keep again every point between the kept neighbours
    of that corner (``masks`` changed in place; only coast pieces)."""
    for _ in range(_CORNER_PASSES):
        changed = False
        for rings in surfaces:
            for r, ring in enumerate(rings):
                piece, index, xy = _ring_points(ring, original, masks)
                if len(xy) < 3:
                    continue
                angle = _sea_angles(xy, exterior=r == 0)
                for j in np.flatnonzero(angle < corner_angle):
                    k, i = piece[j], index[j]
                    if _sea_angle_as_read(original[k], i, xy, j, r == 0) < corner_angle:
                        continue  # sharp as read (no treatment, or the treatment left it)
                    changed |= _restore_around(piece, index, j, original, masks, coast)
        if not changed:
            return


def _ring_points(ring, original, masks):
    """The kept points of a ring, in order, as (piece, index in its original points, xy), each
    junction once."""
    kept = [np.flatnonzero(masks[k])[:-1] for k in ring]
    piece = np.repeat(np.asarray(ring), [len(i) for i in kept])
    return (piece, np.concatenate(kept),
            np.vstack([original[k][i] for k, i in zip(ring, kept)]))


def _sea_angles(xy: np.ndarray, exterior: bool) -> np.ndarray:
    """Interior angle of the sea (degrees) at every point of a closed ring given without its
    last point repeated: the sea lies inside an exterior ring, outside a hole."""
    sea_left = (_signed_area(xy) > 0) == exterior
    return _corner_angles(np.roll(xy, 1, axis=0), xy, np.roll(xy, -1, axis=0), sea_left)


def _corner_angles(prev, at, nxt, sea_left: bool) -> np.ndarray:
    """The sea's angle (degrees) at points ``at`` between their neighbours ``prev`` and ``nxt``
    along a ring with the sea on its left (``sea_left``) or right."""
    u, v = nxt - at, prev - at
    # with the sea on the left, its angle runs counterclockwise from u to v
    turn = np.arctan2(v[..., 1], v[..., 0]) - np.arctan2(u[..., 1], u[..., 0])
    angle = np.degrees(np.mod(turn, 2 * np.pi))
    return angle if sea_left else 360.0 - angle


def _signed_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _sea_angle_as_read(points, i, ring_xy, j, exterior) -> float:
    """The sea's angle at point ``i`` of a piece between its own neighbours as read (the ring's
    kept neighbours where ``i`` is an end of the piece), to tell a corner the coarsening made
    from one that was there; ``ring_xy``, the kept ring, of which it is point ``j``."""
    prev = points[i - 1] if i > 0 else ring_xy[j - 1]
    nxt = points[i + 1] if i + 1 < len(points) else ring_xy[(j + 1) % len(ring_xy)]
    sea_left = (_signed_area(ring_xy) > 0) == exterior
    return float(_corner_angles(prev, points[i], nxt, sea_left))


def _restore_around(piece, index, j, original, masks, coast) -> bool:
    """Keep every point of the piece between the kept points before and after ring point j;
    True if any came back."""
    n = len(piece)
    k = piece[j]
    if not coast[k]:
        return False
    lo = index[j - 1] if piece[j - 1] == k and index[j - 1] < index[j] else 0
    nj = (j + 1) % n
    hi = index[nj] if piece[nj] == k and index[nj] > index[j] else len(masks[k]) - 1
    before = int(masks[k][lo:hi + 1].sum())
    masks[k][lo:hi + 1] = True
    return int(masks[k][lo:hi + 1].sum()) > before


def _bad_rings(rings) -> tuple[np.ndarray, str]:
    """Rings that collapsed, are not simple, or intersect another ring; and one such place."""
    lr = np.array([shapely.linearrings(r) if len(r) >= 4 else None for r in rings], dtype=object)
    collapsed = np.array([g is None for g in lr])
    bad = set(np.flatnonzero(collapsed))
    ok = np.flatnonzero(~collapsed)
    not_simple = ok[~shapely.is_simple(lr[ok])]
    bad.update(not_simple)
    tree = shapely.STRtree(lr[ok])
    a, b = tree.query(lr[ok], predicate="intersects")
    cross = a < b
    bad.update(ok[a[cross]])
    bad.update(ok[b[cross]])
    where = ""
    if not_simple.size:
        where = shapely.is_valid_reason(shapely.polygons(lr[not_simple[0]]))
    elif cross.any():
        p = shapely.intersection(lr[ok[a[cross][0]]], lr[ok[b[cross][0]]]).representative_point()
        where = f"x={p.x:.6g}, y={p.y:.6g}"
    elif collapsed.any():
        xy = rings[np.flatnonzero(collapsed)[0]][0]
        where = f"x={xy[0]:.6g}, y={xy[1]:.6g}"
    return np.array(sorted(bad), np.int64), where


def _linestrings(xys) -> np.ndarray:
    """One shapely LineString per coordinate array, built in a single vectorised call."""
    return shapely.linestrings(np.vstack(xys), indices=np.repeat(np.arange(len(xys)),
                                                                 [len(xy) for xy in xys]))


def _join(parts) -> np.ndarray:
    """Concatenate consecutive pieces that share their end points into one closed ring."""
    if len(parts) == 1:
        return parts[0]
    return np.vstack([p[:-1] for p in parts] + [parts[0][:1]])


def close_coastlines(geometry: SeaGeometry, size: np.ndarray, grid: Grid) -> list[dict]:
    """Pairs of distinct coast pieces closer than the local size (the risk of Sec. 2.3: their 1D
    meshes may cross). Each kept point is tested against the other pieces within the size there.

    Returns a list of dicts, narrowest gap relative to size first: ``names`` (the two pieces'
    coastlines), ``x``, ``y`` (middle of the shortest segment between them), ``gap`` and
    ``size`` (the size field there).
    """
    coast = [k for k, p in enumerate(geometry.pieces) if p.kind == "coast"]
    if len(coast) < 2:
        return []
    lines = _linestrings([geometry.pieces[k].xy for k in coast])
    xy, owner = shapely.get_coordinates(lines, return_index=True)
    s = bilinear(size, grid, xy[:, 0], xy[:, 1])
    hit, other = shapely.STRtree(lines).query(shapely.points(xy), predicate="dwithin", distance=s)
    a, b = owner[hit], other
    pairs = np.unique(np.sort(np.column_stack([a, b])[a != b], axis=1), axis=0)
    out = []
    for i, j in pairs:
        seg = shapely.shortest_line(lines[i], lines[j])
        mid = seg.interpolate(0.5, normalized=True)
        s_mid = float(bilinear(size, grid, mid.x, mid.y))
        out.append({"names": [list(geometry.pieces[coast[i]].names),
                              list(geometry.pieces[coast[j]].names)],
                    "x": mid.x, "y": mid.y, "gap": seg.length, "size": s_mid})
    out.sort(key=lambda c: c["gap"] / c["size"])
    return out
