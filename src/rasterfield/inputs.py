"""What every field is computed from: the grid, its halo, the coastlines in reach and the sets.

Shared by the raster pipeline (:mod:`rasterfield.pipeline`), the exact evaluator
(:mod:`rasterfield.exact`) and meshing, so none of them imports another to read its inputs.
Coastlines outside the grid still shape distances inside it, so they are kept within a halo:
the largest reach of any field (f_max for proximity, w_max = n f_max for strait and group
fields), beyond which every criterion saturates.

Each field is then computed only where it can act (:func:`plan_windows`): on the cells within
its reach of its sets (its *box*), on an array that adds to the box only the cells holding the
sources that can decide a value in it (source-bounded halos; no coastline beyond the grid, no
halo). Everywhere else the field is f_max without a transform. Because the transforms are exact,
this gives the same numbers as computing every field on the whole grid grown by the halo;
``prepare(config, windows=False)`` (or ``RASTERFIELD_FULL_HALO=1`` in the environment) does the
latter, and is kept only for tests and benchmarks that check this.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

from rasterfield import criteria
from rasterfield.coastlines import (Coastlines, coastlines_from, outside_message,
                                    read_coastlines, read_gshhs_coastlines)
from rasterfield.config import Config, ConfigError
from rasterfield.grid import EMPTY, Box, Grid, check_memory, scale_factor, stereographic_crs
from rasterfield.timing import Timings

log = logging.getLogger(__name__)

# Estimated peak bytes per cell of the padded grid while a field is computed (measured by
# benchmarks/bench_build.py); used to refuse a grid before anything is allocated.
BYTES_PER_CELL = 32


@dataclass(frozen=True)
class FieldWindow:
    """Where one field is computed, in the output grid's cell indices.

    ``box``: the cells where the field can differ from f_max (empty: nowhere; the field is then
    f_max without a transform). ``array``: the cells its transforms run on, the box and the
    cells holding the sources that can decide a value in it (it may reach beyond the grid).
    """

    box: Box
    array: Box


@dataclass
class Inputs:
    """Everything the fields are computed from.

    ``work`` is the grid grown by ``halo`` cells (the largest reach of any field): coastlines
    beyond it are not read. ``windows`` maps each field's name to its :class:`FieldWindow`,
    ``all_array`` is where the distance to all coastlines is computed (the union of what the
    fields need; empty when no field reads it).
    """

    config: Config
    grid: Grid
    work: Grid
    halo: int
    coastlines: Coastlines | None
    sets: dict
    skipped: dict
    windows: dict = field(default_factory=dict)
    all_array: Box = EMPTY
    full_halo: bool = False
    pieces: "Pieces | None" = None

    @property
    def source_lines(self) -> np.ndarray:
        """The lines the raster fields are computed from: every coastline, then the clipped
        pieces (:class:`Pieces`)."""
        return self.coastlines.lines if self.pieces is None else self.pieces.lines

    @property
    def members(self) -> dict:
        """Set name -> positions into :attr:`source_lines`: a clipped set's pieces, else its
        coastlines (as :attr:`sets`)."""
        return self.sets if self.pieces is None else self.pieces.members


@dataclass
class Pieces:
    """The coastlines cut by the ``clip`` of their sets (:func:`clip_sets`).

    ``lines``: every coastline (positions as in the Coastlines), then the pieces inside each
    clipped set's clip, then for every field the rest of each coastline it clips (outside the
    union of that field's clips). ``ids`` name them (``"<id> [clip <set>]"``,
    ``"<id> [rest of <field>]"``); ``origin`` is the coastline each line is from; ``members``
    maps each set to positions into ``lines`` (a clipped set's pieces, else its coastlines);
    ``rest`` maps each field that reads a clipped set to ``(origins, rest positions)``: the
    coastlines it clips and what is left of them, for the exact evaluator's cut-off (the
    raster needs no rest: the distance to all coastlines already holds it).
    """

    lines: np.ndarray
    ids: list
    origin: np.ndarray
    members: dict
    rest: dict


def prepare(config: Config, timings: Timings | None = None,
            windows: bool | None = None) -> Inputs:
    """Grid, halo, coastlines, sets and the window of every field, checked before any grid is
    allocated.

    ``windows=False`` computes every coastline field on the whole grid grown by the halo (what
    the windows are tested against; not for production use); the default, None, takes it from
    the environment: windows unless ``RASTERFIELD_FULL_HALO=1``.

    Raises ConfigError for sets that name ids not in the file or that come out empty, and
    GridError for a bad grid or one too large for the available memory.
    """
    timings = timings or Timings()
    if windows is None:
        windows = os.environ.get("RASTERFIELD_FULL_HALO", "") != "1"
    grid = grid_of(config.grid)
    halo = halo_cells(config, grid)
    work = grid.padded(halo)
    # windows never exceed the padded grid, but are known only once the coastlines are read
    check_memory(work.size if not windows else grid.size, BYTES_PER_CELL,
                 f"grid {grid.ny} x {grid.nx} with a halo of {halo} cells "
                 f"({halo * grid.resolution:g} CRS units; set [grid] halo to limit it)")
    coast, sets, skipped = None, {}, {}
    if config.coastlines is not None:
        with timings.stage("read coastlines"):
            coast = read_config_coastlines(config, grid, work)
        sets = {name: resolve_set(config, coast, s) for name, s in config.sets.items()}
        coast, sets, skipped = drop_outside(coast, sets, work, config)
        log.info("%d coastlines in reach of the grid; skipped: %s", len(coast),
                 skipped or "none")
    inputs = Inputs(config, grid, work, halo, coast, sets, skipped, full_halo=not windows)
    if coast is not None:
        _clip_and_validate(inputs)
    inputs.windows, inputs.all_array = plan_windows(inputs, full_halo=not windows)
    largest = max([w.array.size for w in inputs.windows.values()] + [inputs.all_array.size])
    if windows:
        check_memory(largest, BYTES_PER_CELL,
                     f"grid {grid.ny} x {grid.nx}: the largest array a field is computed on")
    return inputs


def halo_cells(config: Config, grid: Grid) -> int:
    """The halo of ``grid`` (cells): the largest reach of any field (or ``[grid] halo``) at the
    largest scale factor over the grid, one cell more; 0 without ``[coastlines]``."""
    if config.coastlines is None:
        return 0
    reach = reach_of(config)
    return math.ceil(reach * scale_max(grid) / grid.resolution) + 1 if reach > 0 else 0


def reach_of(config: Config) -> float:
    """The largest reach of any field (true length), or ``[grid] halo``."""
    return max(f.cutoff for f in config.fields) if config.grid.halo is None \
        else config.grid.halo


def read_config_coastlines(config: Config, grid: Grid, work: Grid) -> Coastlines:
    """The coastlines of ``[coastlines]`` in the grid CRS: given as data, read from GSHHS (the
    lon/lat box ``box``, else the envelope of ``work``, the grid and its halo) or from a vector
    file. Not yet kept in reach (:func:`drop_outside`). Raises CoastlineError for a bad file."""
    c = config.coastlines
    if c.data is not None:
        return coastlines_from(*c.data, c.crs, grid.crs)
    if c.gshhs:
        return read_gshhs_coastlines(c.gshhs, c.box or lonlat_envelope(work), grid.crs,
                                     c.levels)
    return read_coastlines(c.path, grid.crs, id_field=c.id, crs=c.crs, layer=c.layer)


def clip_sets(config: Config, coast: Coastlines, sets: dict, crs,
              some_only: bool = False) -> Pieces | None:
    """Cut the coastlines of every set with a ``clip`` to the parts inside it (None when no set
    has one).

    A clipped piece and the rest of its coastline are different coastlines for the fields that
    read the set: where the nearest coastline is the rest, the cut-off gives f_max. Eq. 11 is
    checked on the pieces: two sets of one field that share a coastline must not share a
    stretch of it (their pieces may meet at a point).

    ``some_only``: ``coast`` holds only some of the coastlines (those in reach of a tile, see
    :mod:`rasterfield.tiles`): a clip that holds no part of them is no error; the set then has
    no piece.

    Raises ConfigError naming the set when its clip holds no part of its coastlines, when a
    polygon file holds no polygon, or when two sets of a field overlap along a coastline.
    """
    clipped = {name: s for name, s in config.sets.items() if s.clip is not None}
    if not clipped:
        return None
    lines = list(coast.lines)
    ids = list(coast.ids)
    origin = list(range(len(coast)))
    members = dict(sets)
    regions = {}
    for name, s in clipped.items():
        region = _clip_region(config, s, crs)
        regions[name] = region
        pos = []
        for m in sets[name]:
            piece = _linear(shapely.intersection(coast.lines[m], region))
            if piece is not None:
                pos.append(len(lines))
                lines.append(piece)
                ids.append(f"{coast.ids[m]} [clip {name}]")
                origin.append(int(m))
        if not pos and not some_only:
            raise ConfigError(f"{config.path}: [sets.{name}]: clip holds no part of the set's "
                              f"{len(sets[name])} coastline(s)")
        members[name] = np.array(pos, np.int64)
    origin_of = np.array(origin, np.int64)
    rest = {}
    for fc in config.fields:
        roles = criteria.of(fc).sets(fc)
        _check_disjoint(config, fc, roles, members, origin_of, lines, ids)
        mine = [n for n in roles.values() if n in clipped]
        if not mine:
            continue
        origins = np.unique(np.concatenate([origin_of[members[n]] for n in mine]))
        pos = []
        for o in origins:
            cut = shapely.union_all([regions[n] for n in mine if o in origin_of[members[n]]])
            left = _linear(shapely.difference(coast.lines[o], cut))
            if left is not None:
                pos.append(len(lines))
                lines.append(left)
                ids.append(f"{coast.ids[o]} [rest of {fc.name}]")
                origin.append(int(o))
        rest[fc.name] = (origins, np.array(pos, np.int64))
    return Pieces(np.array(lines, dtype=object), ids, np.array(origin, np.int64), members, rest)


def _clip_region(config: Config, s, crs):
    """The clip of a set as a polygon in the grid CRS."""
    if not isinstance(s.clip, Path):
        return shapely.box(*s.clip)
    from rasterfield.coastlines import CoastlineError

    try:
        polygons = read_coastlines(s.clip, crs).land
    except CoastlineError as exc:
        raise ConfigError(f"{config.path}: [sets.{s.name}]: clip: {exc}") from None
    polygons = [p for p in polygons if p is not None]
    if not polygons:
        raise ConfigError(f"{config.path}: [sets.{s.name}]: clip = {str(s.clip)!r} holds no "
                          "polygon")
    return shapely.union_all(polygons)


def _linear(geom):
    """The line parts of a geometry as one (Multi)LineString, None when it has none."""
    parts = [p for p in shapely.get_parts(shapely.line_merge(geom) if geom.geom_type ==
                                          "MultiLineString" else geom)
             if p.geom_type in ("LineString", "LinearRing") and p.length > 0]
    if not parts:
        return None
    return parts[0] if len(parts) == 1 else shapely.multilinestrings(parts)


def _check_disjoint(config, fc, roles, members, origin_of, lines, ids):
    """Eq. 11 on pieces: no two sets of a field share a stretch of a coastline."""
    names = list(roles.items())
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            (ra, na), (rb, nb) = names[a], names[b]
            pa, pb = members[na], members[nb]
            for o in np.intersect1d(origin_of[pa], origin_of[pb]):
                ga = shapely.union_all([lines[k] for k in pa[origin_of[pa] == o]])
                gb = shapely.union_all([lines[k] for k in pb[origin_of[pb] == o]])
                if shapely.length(shapely.intersection(ga, gb)) > 0:
                    raise ConfigError(
                        f"{config.path}: field {fc.name!r}: the {ra} set {na!r} and the {rb} "
                        f"set {nb!r} share a stretch of coastline {ids[o]!r}; the sets must be "
                        "disjoint (Eq. 11): make their clips not overlap")


def nested_inputs(inputs: Inputs, parent: Grid, box: Box, only=None) -> Inputs:
    """The inputs of a nested refinement window: the cells ``box`` of ``parent`` (a grid of
    ``inputs`` or of a window of it), each cut into 2 x 2 cells of half the size.

    The coastlines and sets are those of ``inputs``: they were read within the reach of the
    whole grid, and a window lies inside the grid, so every source that can decide a value in
    it is there. Each field (of those named in ``only``; None: all) gets its own window of the
    finer grid and its own source-bounded halo (:func:`plan_windows`), so the window's fields
    are those a uniform build at the finer resolution would give on the same cells.

    Raises GridError when the largest array a field of the window is computed on does not fit
    in the available memory.
    """
    r = parent.resolution
    grid = Grid(parent.xmin + box.col0 * r, parent.ymax - box.row0 * r, r / 2,
                (2 * box.shape[0], 2 * box.shape[1]), parent.crs)
    reach = inputs.halo * inputs.grid.resolution  # what the base grid's halo covers
    halo = math.ceil(reach / grid.resolution) if reach > 0 else 0
    nested = Inputs(inputs.config, grid, grid.padded(halo), halo, inputs.coastlines,
                    inputs.sets, inputs.skipped, pieces=inputs.pieces)
    nested.windows, nested.all_array = plan_windows(nested, only=only)
    largest = max([w.array.size for w in nested.windows.values()] + [nested.all_array.size])
    check_memory(largest, BYTES_PER_CELL,
                 f"nested window {grid.ny} x {grid.nx} at {grid.resolution:g}: the largest "
                 "array a field is computed on",
                 remedy=f"set [grid] finest to {2 * grid.resolution:g} or more to stop the "
                        "nesting above this level (it refines where a width field's w < 14 "
                        "cells or a size is below 2 cells)")
    return nested


def _clip_and_validate(inputs: Inputs) -> None:
    """Cut the clipped sets' coastlines into pieces and check every field on them (Eq. 11 holds
    for clipped sets of one coastline that do not overlap)."""
    inputs.pieces = clip_sets(inputs.config, inputs.coastlines, inputs.sets, inputs.grid.crs)
    ids = inputs.coastlines.ids if inputs.pieces is None else inputs.pieces.ids
    for fc in inputs.config.fields:
        criteria.of(fc).validate(fc, inputs.members, ids)


def plan_windows(inputs: Inputs, full_halo: bool = False, only=None) -> tuple[dict, Box]:
    """The :class:`FieldWindow` of every field and where the distance to all coastlines is
    needed.

    A coastline field can differ from f_max only within its reach (``Criterion.reach``, true
    length) of every set it reads (``Criterion.box``): its box is the grid cells within that
    reach of the bounding boxes of those sets' coastlines. A value in the box can be decided
    only by sources within the reach of the box, so its array is the box plus, for every
    coastline of its sets, the part of its bounding box in reach of the box (source-bounded:
    no coastline out there, no halo). The distance to all coastlines is computed once, on the
    smallest box that holds the arrays of the fields that read it and every coastline in their
    reach. All boxes are clipped to the padded grid (no source lies beyond it).

    Lengths become cells with the largest scale factor over the grid (stereographic grids), one
    cell more for cells whose distance ties the reach. With ``full_halo`` every coastline field
    gets the whole grid as box and the padded grid as array (as before windows existed).

    Returns ``(windows, all_array)``: field name -> FieldWindow, and a Box (empty when no field
    reads the distance to all coastlines). Boxes are in the output grid's cell indices.
    ``only``: the names of the fields to plan (None: all); the others get no window.
    """
    grid, config = inputs.grid, inputs.config
    h = inputs.halo
    padded = Box(-h, grid.ny + h, -h, grid.nx + h)
    windows, all_array = {}, EMPTY
    coast = inputs.coastlines
    if coast is not None and len(coast):
        boxes = padded.clip(grid.boxes_of(shapely.bounds(inputs.source_lines)))
        everything = np.arange(len(coast))
        if not full_halo:
            pieces, piece_of = _pieces(inputs.source_lines)
    k_max = scale_max(grid)
    known = {}

    def far(box, members):
        # fields of one box and one set of coastlines (a proximity field's and the distance to
        # all coastlines) ask for the same halo
        key = (box, id(members))
        if key not in known:
            known[key] = _source_halo(grid, box, pieces, piece_of, members, sys.maxsize)
        return known[key]

    for fc in config.fields:
        c = criteria.of(fc)
        if only is not None and fc.name not in only:
            windows[fc.name] = FieldWindow(EMPTY, EMPTY)
            continue
        if c.needs != "coastlines":
            windows[fc.name] = FieldWindow(grid.box, grid.box)
            continue
        if coast is None or not len(coast):
            windows[fc.name] = FieldWindow(EMPTY, EMPTY)  # f = f_max everywhere
            continue
        if full_halo:
            windows[fc.name] = FieldWindow(grid.box, padded)
            if c.reads_all(fc):
                all_array = padded
            continue
        cells = math.ceil(c.reach(fc) * k_max / grid.resolution) + 1
        members = [inputs.members[s] for s in c.sets(fc).values()] or [everything]
        # a set with no source in the padded grid (none in reach: a tile's, a window's) is
        # near no cell
        near = [_grown(Box.bounding(boxes[m]), cells) for m in members]
        box = c.box(fc, near) & grid.box
        if box.empty:
            windows[fc.name] = FieldWindow(EMPTY, EMPTY)
            continue
        array = box
        for m in members:
            halo = min(cells, far(box, m))
            array = array | Box.bounding(box.grown(halo).clip(boxes[m]))
        windows[fc.name] = FieldWindow(box, array)
        if c.reads_all(fc):
            halo = min(cells, far(box, everything))
            all_array = all_array | array | Box.bounding(box.grown(halo).clip(boxes))
    return windows, all_array


def _grown(box: Box, cells: int) -> Box:
    """``box`` grown by ``cells``; an empty box stays empty."""
    return EMPTY if box.empty else box.grown(cells)


EDGE_SAMPLES = 64
"""Samples along each side of a box at most, in :func:`_source_halo`."""


def _source_halo(grid: Grid, box: Box, pieces, piece_of, members, most: int) -> int:
    """How far (cells) beyond ``box`` the sources of the coastlines ``members`` can be nearest
    to a cell of the box: at most ``most`` (the field's reach), and no farther than the
    largest distance from the box's edge to those coastlines.

    Why: if a source s outside the box is nearest to a cell x inside it, the segment from x to
    s leaves the box at an edge point e, and the ball around e through s lies inside the ball
    around x through s, which holds no source; so s is d(e) from e. The edge is sampled at
    every cell centre along it (a point between two samples is within half a cell of one, and
    distance is 1-Lipschitz), exact distances to the coastlines are taken, and a raster distance
    exceeds the exact one by at most half a cell diagonal. Long edges are sampled every
    ``step`` cells (at most :data:`EDGE_SAMPLES` a side, both ends kept): a point between two
    samples is then within ``step / 2`` cells of one, which the bound adds.
    """
    keep = np.zeros(max(piece_of.max(initial=-1), np.max(members, initial=-1)) + 1, bool)
    keep[members] = True
    mine = pieces[keep[piece_of]]
    if not len(mine):
        return 0
    step = max(1, math.ceil(max(box.shape) / EDGE_SAMPLES))
    rows = np.unique(np.r_[np.arange(box.row0, box.row1, step), box.row1 - 1])
    cols = np.unique(np.r_[np.arange(box.col0, box.col1, step), box.col1 - 1])
    edge_r = np.concatenate([np.full(cols.size, box.row0), np.full(cols.size, box.row1 - 1),
                             rows, rows])
    edge_c = np.concatenate([cols, cols, np.full(rows.size, box.col0),
                             np.full(rows.size, box.col1 - 1)])
    r = grid.resolution
    points = shapely.points(grid.xmin + (edge_c + 0.5) * r, grid.ymax - (edge_r + 0.5) * r)
    _, dist = shapely.STRtree(mine).query_nearest(points, return_distance=True)
    far = float(dist.max()) + (0.5 * step + math.sqrt(0.5)) * r
    return min(most, math.ceil(far / r) + 1)


def _pieces(lines, vertices: int = 32) -> tuple[np.ndarray, np.ndarray]:
    """The coastlines cut into lines of at most ``vertices`` vertices (consecutive pieces share
    an end), so that nearest-distance queries do not walk a whole continent's coastline, and
    the position of the coastline each piece is from."""
    parts, owner = shapely.get_parts(np.asarray(lines, dtype=object), return_index=True)
    xy, part = shapely.get_coordinates(parts, return_index=True)
    if not len(xy):
        return np.empty(0, dtype=object), np.empty(0, np.int64)
    start = np.flatnonzero(np.r_[True, part[1:] != part[:-1]])
    length = np.diff(np.r_[start, len(part)])
    ok = length >= 2
    start, length, part_of = start[ok], length[ok], part[start[ok]]
    step = vertices - 1
    n_pieces = (length - 2) // step + 1
    first = np.repeat(start, n_pieces) + step * (
        np.arange(n_pieces.sum()) - np.repeat(np.cumsum(n_pieces) - n_pieces, n_pieces))
    last = np.minimum(first + vertices, np.repeat(start + length, n_pieces))  # exclusive
    count = last - first
    index = np.repeat(np.arange(len(first)), count)
    at = np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count) + first[index]
    pieces = shapely.linestrings(xy[at], indices=index)
    return pieces, owner[np.repeat(part_of, n_pieces)]


def scale_max(grid: Grid) -> float:
    """The largest scale factor (projected per true length) over the grid: at a corner, as it
    grows away from the centre of a stereographic grid; 1 on other grids."""
    k = scale_factor(grid)
    if k is None:
        return 1.0
    return float(max(k[0, 0], k[-1, 0], k[0, -1], k[-1, -1]))


def grid_of(g) -> Grid:
    """The Grid of a ``[grid]`` table: bounds in the grid CRS, or the projected envelope of
    ``lonlat_bounds``; ``crs = "stereographic"`` is centred on ``centre`` or the lon/lat box."""
    crs = g.crs
    if crs == "stereographic":
        lon0, lat0 = g.centre or ((g.lonlat_bounds[0] + g.lonlat_bounds[2]) / 2,
                                  (g.lonlat_bounds[1] + g.lonlat_bounds[3]) / 2)
        crs = stereographic_crs(lon0, lat0)
    if g.bounds is not None:
        return Grid.from_bounds(g.bounds, g.resolution, crs)
    from rasterio.warp import transform_bounds

    # the projected crs is checked by Grid.from_bounds; checking first gives the clearer error
    Grid.from_bounds((0, 0, 1, 1), 1, crs)
    return Grid.from_bounds(transform_bounds("EPSG:4326", crs, *g.lonlat_bounds,
                                             densify_pts=101), g.resolution, crs)


def lonlat_envelope(grid: Grid) -> tuple[float, float, float, float]:
    """The lon/lat box (degrees) that holds the grid; lon_max > 180 across the antimeridian."""
    from rasterio.warp import transform_bounds

    lon_min, lat_min, lon_max, lat_max = transform_bounds(grid.crs, "EPSG:4326", *grid.bounds,
                                                          densify_pts=101)
    if lon_max < lon_min:
        lon_max += 360.0
    return (lon_min, lat_min, lon_max, lat_max)


def resolve_set(config: Config, coast: Coastlines, s) -> np.ndarray:
    """The positions of the coastlines of set ``s`` (a ``[sets.NAME]`` table): its ``ids``, or
    those intersecting its ``within`` (or rectangular ``clip``) box, or all of them. Raises
    ConfigError naming the set for ids not in the file or a box that holds none."""
    where = f"{config.path}: [sets.{s.name}]"
    if s.ids is not None:
        try:
            return coast.index(s.ids)
        except KeyError as exc:
            missing = exc.args[0]
            raise ConfigError(f"{where}: ids not in {coast.source}: {missing[:10]}"
                              f"{' ...' if len(missing) > 10 else ''}") from None
    box = s.within if s.within is not None else (s.clip if not isinstance(s.clip, Path)
                                                 else None)
    found = coast.within(box) if box is not None else np.arange(len(coast))
    if not found.size:
        raise ConfigError(f"{where}: no coastline intersects "
                          f"{'within' if s.within is not None else 'clip'} = {list(box)}")
    return found


def named(sets: dict) -> np.ndarray:
    """The positions of every coastline named in a set (sorted, once each): a field was asked
    for them, so no island among them is dropped for its size."""
    return np.unique(np.concatenate([np.empty(0, np.int64), *map(np.asarray, sets.values())]))


def renumbered(sets: dict, keep: np.ndarray, n: int) -> dict:
    """The sets' positions among the coastlines ``keep`` (positions of ``n``), those not kept
    left out."""
    new_pos = np.full(n, -1, np.int64)
    new_pos[keep] = np.arange(keep.size)
    return {name: new_pos[pos][new_pos[pos] >= 0] for name, pos in sets.items()}


def in_reach(coast: Coastlines, sets: dict, work: Grid):
    """The coastlines that reach ``work`` (or whose land does: a polygon holding the whole grid
    has no coastline in reach but is still land), the sets renumbered to them (positions of
    coastlines out of reach left out), and the positions kept."""
    box = shapely.box(*work.bounds)
    keep = np.flatnonzero(shapely.intersects(coast.lines, box)
                          | shapely.intersects(coast.land, box))
    return coast.subset(keep), renumbered(sets, keep, len(coast)), keep


def drop_outside(coast: Coastlines, sets: dict, work: Grid, config: Config):
    """The coastlines in reach of the padded grid ``work`` (:func:`in_reach`) and the sets
    renumbered, with the rest counted and logged: ``(coastlines, sets, skipped)``.

    Raises ConfigError when no coastline, or none of a set, reaches ``work``: every coastline
    field would be a constant.
    """
    kept_coast, kept, reach = in_reach(coast, sets, work)
    if not reach.size:
        # every coastline field would be a constant: refuse rather than build it
        raise ConfigError(f"{config.path}: " + outside_message(coast, work.bounds, work.crs))
    skipped = dict(coast.skipped)
    n_out = len(coast) - reach.size
    if n_out:
        skipped["outside the grid and its halo"] = n_out
        log.warning("%s: %d coastline(s) lie outside the grid and its halo and are skipped",
                    coast.source, n_out)
    for name, pos in sets.items():
        if not kept[name].size:
            raise ConfigError(f"{config.path}: " + outside_message(
                coast.subset(pos), work.bounds, work.crs,
                f"[sets.{name}]: all of its {pos.size} coastline(s)"))
    return kept_coast, kept, skipped


def without(inputs: Inputs, drop: np.ndarray, reason: str) -> Inputs:
    """The inputs without the coastlines at positions ``drop``, counted as skipped for
    ``reason``, with the sets renumbered and the windows planned again.

    Raises ConfigError for a set that would lose all its coastlines.
    """
    config, coast = inputs.config, inputs.coastlines
    keep = np.setdiff1d(np.arange(len(coast)), drop)
    sets = renumbered(inputs.sets, keep, len(coast))
    for name, pos in inputs.sets.items():
        if not sets[name].size:
            raise ConfigError(f"{config.path}: [sets.{name}]: all of its {pos.size} "
                              f"coastline(s) would be dropped ({reason}); set [mesh] "
                              "min_island_area = 0 to keep every island")
    skipped = dict(inputs.skipped)
    skipped[reason] = skipped.get(reason, 0) + int(np.asarray(drop).size)
    out = Inputs(config, inputs.grid, inputs.work, inputs.halo, coast.subset(keep), sets,
                 skipped, full_halo=inputs.full_halo)
    _clip_and_validate(out)
    out.windows, out.all_array = plan_windows(out, full_halo=inputs.full_halo)
    return out

