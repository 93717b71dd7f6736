"""Nested refinement windows: the fields recomputed on finer grids where the base grid
under-resolves them.

The raster sees nothing narrower than its cells: a width computed from two EDTs is off by up to
1.42 h (two half cell diagonals), and the floor of a tenth of a cell caps w / n. After the base
grid, the cells where a field is under-resolved (:func:`under_resolved`) are grouped into
rectangles (:func:`refine_boxes`); each becomes a window of half the cell size, on which every
field is computed again with its own exact, source-bounded halo
(:func:`rasterfield.inputs.nested_inputs`): inside a window the fields are those of a uniform
build at the finer resolution. Windows nest recursively, halving the cell size per level, until
nothing is under-resolved or the next level would be finer than ``[grid] finest``.

The rule (per coastline field, cells where its ramp is not flat, ``f_min < f < f_max``):

- a width field (strait, group) is under-resolved where ``w = n f < 14 h``: the raster width
  error, up to 1.42 h, is then above 10% of w, and elements across (w / size) carry the same
  relative error: 10% keeps the count within the 0.8 n the mesh report asks for, whatever n is;
- any other coastline field (proximity) where its size is below 2 h: the grid then cannot hold
  the variation of a size smaller than two of its cells.

Each level floors its sizes at ``[size] floor``, or when none is set at a tenth of its own cell
size. ``[size] gradation`` holds across levels (:func:`grade`): every window's sizes are pushed
into its parent as 2 x 2 block minima before the parent is graded, and every window is capped
by its graded parent before it is graded itself; so the base grid (``size.tif``) then holds the
finer levels' minima, graded outwards at its own cell size.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from dataclasses import dataclass

import numpy as np

from rasterfield import layout
from rasterfield.config import DEFAULT_FINEST_DIVISOR
from rasterfield.grid import Box, Grid
from rasterfield.timing import Timings

log = logging.getLogger(__name__)

WIDTH_CELLS = 14.0
"""A width is under-resolved below this many cells (error 1.42 h > 10% of w)."""
SIZE_CELLS = 2.0
"""Any other field's size is under-resolved below this many cells."""
MARGIN = 4
"""Cells of the parent level added around the under-resolved cells of a window."""
ACTIVE_BLOCK = 8
"""Cells a side of the blocks in which a field's activity is remembered (:func:`active_blocks`)."""


@dataclass
class Window:
    """One nested refinement window.

    ``level`` (1 for the first nesting), ``grid`` (its cells, half the parent's size),
    ``size`` (the window's size grid, grid CRS units, as the base grid's), ``parent`` (index of
    the parent window in the list :func:`refine` returns, None for the base grid), ``box``
    (its cells in the parent's grid), ``fields`` (summaries of its fields), ``criteria``
    (name -> criterion grid of each width field, true lengths, for the mesh report's narrowest
    sections), ``work_cells`` (cells its transforms ran on) and ``largest`` (its largest such
    array).
    """

    level: int
    grid: Grid
    size: np.ndarray
    parent: int | None
    box: Box
    fields: list
    criteria: dict
    work_cells: int
    largest: int


def finest_of(config, grid: Grid) -> float:
    """``[grid] finest``, else the base resolution / :data:`DEFAULT_FINEST_DIVISOR` (CRS
    units)."""
    return config.grid.finest or grid.resolution / DEFAULT_FINEST_DIVISOR


def nests(config, grid: Grid) -> bool:
    """Whether a build of ``config`` on ``grid`` refines at all: ``finest`` at most half the
    base cell (``finest = resolution`` turns nesting off)."""
    return finest_of(config, grid) < grid.resolution / 2 * (1 + 1e-9)


def under_resolved(result, h: float) -> np.ndarray:
    """Cells of a field (:class:`rasterfield.pipeline.FieldResult`) that a grid of cell size
    ``h`` (CRS units) under-resolves: bool, the field's shape (see the module's rule).
    Bathymetry fields never are: a grid finer than the DEM adds nothing."""
    from rasterfield import criteria

    fc = result.config
    c = criteria.of(fc)
    f = result.criterion
    if c.needs != "coastlines":
        return np.zeros(f.shape, bool)
    active = (f > np.float32(fc.f_min)) & (f < np.float32(fc.f_max))
    if c.is_width:
        return active & (f * np.float32(fc.params["n"]) < np.float32(WIDTH_CELLS * h))
    return active & (result.size < np.float32(SIZE_CELLS * h))


def active_blocks(result, block: int = ACTIVE_BLOCK) -> np.ndarray:
    """Where a field (:class:`rasterfield.pipeline.FieldResult`) is not saturated (f < f_max),
    per block of ``block`` x ``block`` cells (bool, the grid's shape divided by ``block``,
    rounded up): what :func:`refine` reads to leave out of a window the fields saturated all
    over it, without keeping every field's grid."""
    f = result.criterion
    ny, nx = f.shape
    out = np.zeros((-(-ny // block), nx), bool)
    for k, r in enumerate(range(0, ny, block)):  # a band of rows at a time: no grid-sized copy
        np.any(f[r:r + block] < np.float32(result.config.f_max), axis=0, out=out[k])
    return np.logical_or.reduceat(out, np.arange(0, nx, block), axis=1)


def _active_in(active: np.ndarray, box: Box, block: int = ACTIVE_BLOCK) -> bool:
    """Whether any block of ``active`` (:func:`active_blocks`) meets the cells of ``box``."""
    return bool(active[box.row0 // block:-(-box.row1 // block),
                       box.col0 // block:-(-box.col1 // block)].any())


def refine_boxes(flag: np.ndarray, margin: int = MARGIN, halo: int = 0) -> list[Box]:
    """Disjoint rectangles holding every flagged cell with ``margin`` cells around it, clipped to
    the grid, sorted north-west first: 8-connected clusters of flagged cells, each boxed and
    grown, boxes that overlap or touch merged until none do (:func:`merge_boxes`), and merged
    boxes mostly empty cut where it pays (:func:`cut_boxes`, ``halo``: the fields' reach).
    In the cells of ``flag``'s grid."""
    if not flag.any():
        return []
    ny, nx = flag.shape
    grown = [b.grown(margin) & Box(0, ny, 0, nx) for b in clusters(flag)]
    needed = np.zeros((-(-ny // ACTIVE_BLOCK), -(-nx // ACTIVE_BLOCK)), bool)
    gather(needed, needed_blocks(flag, margin))
    return cut_boxes(merge_boxes(grown), needed, halo)


def clusters(flag: np.ndarray, row0: int = 0, col0: int = 0) -> list[Box]:
    """The boxes of the 8-connected clusters of ``flag``, whose cells start at ``(row0, col0)``
    of the grid (a tile's, :mod:`rasterfield.tiles`), in the grid's cells."""
    from scipy import ndimage

    if not flag.any():
        return []
    labels, _ = ndimage.label(flag, structure=np.ones((3, 3), bool))
    return [Box(s[0].start + row0, s[0].stop + row0, s[1].start + col0, s[1].stop + col0)
            for s in ndimage.find_objects(labels)]


def merge_boxes(boxes) -> list[Box]:
    """Boxes that overlap or touch (8-connected: a shared edge or corner) merged into their
    bounding box, until none do; sorted north-west first, by their first row then column.

    On the boxes of the clusters of flagged cells grown by :data:`MARGIN` (and clipped to the
    grid) this gives the same boxes from any cut of the clusters into pieces (a tile's,
    :mod:`rasterfield.tiles`): the result is the smallest union of boxes, none touching
    another, that holds them all, and merging only ever stays inside it.
    """
    import shapely
    from scipy import sparse
    from scipy.sparse import csgraph

    b = np.array([[x.row0, x.row1, x.col0, x.col1] for x in boxes if not x.empty],
                 np.int64).reshape(-1, 4)
    while len(b) > 1:
        # closed rectangles of cell edges meet exactly when their cells are 8-connected
        geoms = shapely.box(b[:, 2], b[:, 0], b[:, 3], b[:, 1])
        i, j = shapely.STRtree(geoms).query(geoms, predicate="intersects")
        n, label = csgraph.connected_components(sparse.coo_matrix(
            (np.ones(i.size), (i, j)), shape=(len(b), len(b))), directed=False)
        if n == len(b):
            break
        lo = np.full((n, 2), np.iinfo(np.int64).max)
        hi = np.full((n, 2), np.iinfo(np.int64).min)
        np.minimum.at(lo, label, b[:, [0, 2]])
        np.maximum.at(hi, label, b[:, [1, 3]])
        b = np.column_stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]])
    order = np.lexsort((b[:, 2], b[:, 0]))
    return [Box(*map(int, r)) for r in b[order]]


def needed_blocks(flag: np.ndarray, margin: int = MARGIN, row0: int = 0,
                  col0: int = 0) -> tuple[int, int, np.ndarray]:
    """The :data:`ACTIVE_BLOCK` blocks of the grid holding a cell within ``margin`` cells
    (a square) of a flagged one: what a window must refine. ``flag`` is the cells from
    ``(row0, col0)`` of the grid on; the blocks are those of the whole grid's lattice, and
    may lie beyond the grid's edges. Returns ``(block row, block column, blocks)`` of the
    first block and the bool blocks, as a tile's are gathered (:mod:`rasterfield.tiles`):
    the union of the tiles' is the whole flag's."""
    k = ACTIVE_BLOCK
    if not 0 <= margin <= k:
        raise ValueError(f"margin {margin} must be between 0 and the block side {k}")
    ny, nx = flag.shape
    b0, c0 = (row0 - margin) // k, (col0 - margin) // k
    b1, c1 = -(-(row0 + ny + margin) // k), -(-(col0 + nx + margin) // k)
    a = np.zeros(((b1 - b0) * k, (c1 - c0) * k), bool)
    a[row0 - b0 * k:row0 - b0 * k + ny, col0 - c0 * k:col0 - c0 * k + nx] = flag
    for axis in (1, 0):
        # a block along ``axis`` is needed where it holds a flagged cell, or its neighbour
        # one within ``margin`` of their common edge
        a = np.moveaxis(a, axis, -1)
        cut = a.reshape(*a.shape[:-1], -1, k)
        full = cut.any(axis=-1)
        if margin:
            full[..., 1:] |= cut[..., :-1, k - margin:].any(axis=-1)
            full[..., :-1] |= cut[..., 1:, :margin].any(axis=-1)
        a = np.moveaxis(full, -1, axis)
    return b0, c0, a


def gather(blocks: np.ndarray, part: tuple[int, int, np.ndarray]) -> None:
    """``blocks`` (of the whole grid) |= ``part`` (``(block row, block column, blocks)``, as
    :func:`needed_blocks` gives them and a tile its active blocks), what lies beyond the grid
    left out."""
    r, c, a = part
    a = a[max(0, -r):, max(0, -c):]
    r, c = max(r, 0), max(c, 0)
    a = a[:blocks.shape[0] - r, :blocks.shape[1] - c]
    blocks[r:r + a.shape[0], c:c + a.shape[1]] |= a


EFFICIENCY = 0.5
"""A merged window is cut in two while fewer than this share of its blocks hold a cell it must
refine (:func:`needed_blocks`), and cutting pays (:func:`cut_boxes`): the under-resolved band
along a long coast, merged into one box, would otherwise also cover the land and open sea on
either side. Berger & Rigoutsos (1991) cut so: at a hole in the blocks' signature, else at the
middle of the longer side."""
CUT_ABOVE = 2 ** 26
"""A window of more than this many cells (its own, half the parent's size), mostly empty, is
cut whatever its halo: as one window its arrays would take more than about 2 GiB (32 B/cell;
Table 1's ramps read as km asked the Aegean for one of 21862 x 21936 cells at 31.25 m,
34 GiB)."""


def cut_boxes(boxes: list[Box], needed: np.ndarray, halo: int = 0) -> list[Box]:
    """``boxes`` (:func:`merge_boxes`'s, in cells of a grid) cut into disjoint pieces, every
    needed cell of a box (``needed``: the grid's :func:`needed_blocks`) in one piece. A piece
    in which fewer than :data:`EFFICIENCY` of the blocks are needed is cut in two when its
    window is larger than :data:`CUT_ABOVE`, or when the two halves, each grown by ``halo``
    (cells of this grid: the reach of the fields, which bounds the source-bounded halo of a
    window's arrays) on every side, hold fewer cells than the piece so grown: a field that
    needs the far shore of a wide strait makes every small window pay that shore, so its
    windows stay whole (printed-deg Indonesia's 18.8 M-cell window, 3.5 s whole, ran over
    10 min cut into hundreds of pieces), while a field that needs only the coast beside it
    gets windows that follow the coast. Pieces are cut along block edges and shrunk to the
    needed blocks they hold, within their box; a box never cut is returned as it is. Sorted
    north-west first."""
    k = ACTIVE_BLOCK
    out = []

    def shrunk(r0, r1, c0, c1):
        """The blocks ``r0:r1, c0:c1`` shrunk to those holding needed ones (None: none)."""
        sub = needed[r0:r1, c0:c1]
        rows, cols = np.flatnonzero(sub.any(axis=1)), np.flatnonzero(sub.any(axis=0))
        if not rows.size:
            return None
        return (r0 + int(rows[0]), r0 + int(rows[-1]) + 1,
                c0 + int(cols[0]), c0 + int(cols[-1]) + 1)

    def grown(box: Box, blocks) -> int:
        """Cells of the piece of ``box`` in ``blocks``, grown by ``halo``."""
        r0, r1, c0, c1 = blocks
        rows, cols = (Box(r0 * k, r1 * k, c0 * k, c1 * k) & box).shape
        return (rows + 2 * halo) * (cols + 2 * halo)

    def halves(blocks):
        """Where to cut ``blocks``: the two halves' blocks."""
        r0, r1, c0, c1 = blocks
        sub = needed[r0:r1, c0:c1]
        axis = 0 if sub.shape[0] >= sub.shape[1] else 1
        holes = [np.flatnonzero(~sub.any(axis=1 - a)) for a in (0, 1)]
        if holes[0].size or holes[1].size:  # a row or column of blocks nothing needs
            axis = 0 if holes[0].size else 1
            at = int(holes[axis][np.argmin(np.abs(holes[axis] - sub.shape[axis] / 2))])
        else:
            at = sub.shape[axis] // 2
        if axis == 0:
            return (r0, r0 + at, c0, c1), (r0 + at, r1, c0, c1)
        return (r0, r1, c0, c0 + at), (r0, r1, c0 + at, c1)

    def cut(box: Box, blocks, whole: bool):
        r0, r1, c0, c1 = blocks
        piece = box if whole else Box(r0 * k, r1 * k, c0 * k, c1 * k) & box
        sub = needed[r0:r1, c0:c1]
        parts = []
        if sub.mean() < EFFICIENCY and max(sub.shape) > 1:
            parts = [b for b in (shrunk(*h) for h in halves(blocks)) if b is not None]
        if parts and (4 * piece.size > CUT_ABOVE
                      or sum(grown(box, b) for b in parts) < grown(box, blocks)):
            for b in parts:
                cut(box, b, False)
        else:
            out.append(piece)

    for box in boxes:
        blocks = shrunk(box.row0 // k, -(-box.row1 // k), box.col0 // k, -(-box.col1 // k))
        if blocks is not None:
            cut(box, blocks, True)
    return sorted(out, key=lambda b: (b.row0, b.col0))


def reach_cells(config, resolution: float) -> int:
    """The fields' largest reach (:func:`rasterfield.inputs.reach_of`) in cells of
    ``resolution``: what :func:`cut_boxes` grows a window by to weigh its halo. The same for a
    tiled build's tasks as for one process (no tile's scale factor)."""
    from rasterfield.inputs import reach_of

    return math.ceil(reach_of(config) / resolution) if config.coastlines is not None else 0


def refine(inputs, flag: np.ndarray, active: dict, timings, finest: float,
           level_size, first=None) -> list[Window]:
    """Nested refinement windows below the base grid of ``inputs`` whose cells ``flag`` (bool,
    the grid's shape) are under-resolved, recursively, none finer than ``finest`` (CRS units).
    ``active``: per field, where it is not saturated on the base grid (:func:`active_blocks`);
    a window computes only the fields active in it, the others saturate (size_max) there.
    ``level_size``: how a level's size grid is computed (the pipeline's
    :func:`rasterfield.pipeline.level_size`, handed in so that this module does not import the
    pipeline that calls it). ``first``: the first level's windows as ``(box, only)`` pairs
    (cells of ``inputs.grid``; the fields to compute there), when they were planned elsewhere:
    a tiled build plans them on the whole grid (:mod:`rasterfield.tiles`); ``flag`` and
    ``active`` are then not read.

    Returns the windows, every parent before its children (the first level's in the order of
    ``first``).
    """
    from rasterfield import criteria
    from rasterfield.inputs import nested_inputs

    windows: list[Window] = []
    todo = [(0, inputs.grid, flag, None, active)]
    while todo:
        level, grid, flag, parent, active = todo.pop(0)
        # the next level's cells would be finer than ``finest``: stop (rounding aside)
        if grid.resolution / 2 < finest * (1 - 1e-9):
            if flag.any():
                log.info("level %d (cell %g): %d cells still under-resolved; [grid] finest = %g "
                         "stops the nesting", level, grid.resolution, int(flag.sum()), finest)
            continue
        if level == 0 and first is not None:
            planned = first
        else:
            # a field saturated all over the window at this level is left out of it (the
            # window's arrays would otherwise reach as far as its reach, for nothing)
            planned = [(box, [name for name, a in active.items() if _active_in(a, box)])
                       for box in refine_boxes(flag,
                                               halo=reach_cells(inputs.config, grid.resolution))]
        for box, only in planned:
            with timings.stage(f"nested level {level + 1}"):
                sub = nested_inputs(inputs, grid, box, only)
                floor = inputs.config.size.floor or sub.grid.resolution / 10
                widths = {}

                def keep_width(result, widths=widths):
                    if criteria.of(result.config).is_width:
                        widths[result.config.name] = result.criterion

                # own timings: the stages of a window are not those of the base grid
                done = level_size(sub, Timings(), floor, sink=keep_width, only=only,
                                  grade=False)
            cells = sum(done.field_cells.values()) + done.work.all_cells
            largest = max([*done.field_cells.values(), done.work.all_cells])
            windows.append(Window(level + 1, sub.grid, done.size, parent, box, done.fields,
                                  widths, cells, largest))
            log.info("nested level %d: window %d x %d cells of %g at %s", level + 1,
                     sub.grid.ny, sub.grid.nx, sub.grid.resolution, list(sub.grid.bounds))
            todo.append((level + 1, sub.grid, done.under_resolved, len(windows) - 1,
                         done.active))
    return windows


def grade(base: np.ndarray, grid: Grid, windows: list[Window], rate: float) -> None:
    """``[size] gradation`` across the levels, in place in ``base`` and every ``Window.size``
    (all floored, ungraded, grid CRS units).

    Finest first, each window's sizes go into its parent as the minimum of each 2 x 2 block
    (the parent's cell); then, coarsest first, each level is graded
    (:func:`rasterfield.sizefield.gradation`) after a window is capped by its graded parent,
    read bilinearly at its cell centres. A fine minimum thus spreads outwards at every level
    at ``rate``, and a window never exceeds the graded field around it: the limiter holds
    across window edges, to the parent level's chamfer and interpolation.
    """
    from rasterfield.grid import bilinear
    from rasterfield.sizefield import gradation

    def values_of(k):
        return base if k is None else windows[k].size

    for w in reversed(windows):
        b = w.box
        block = w.size.reshape(b.shape[0], 2, b.shape[1], 2).min(axis=(1, 3))
        parent = values_of(w.parent)[b.row0:b.row1, b.col0:b.col1]
        np.minimum(parent, block, out=parent)
    gradation(base, grid.resolution, rate)
    for w in windows:
        pgrid = grid if w.parent is None else windows[w.parent].grid
        xx, yy = np.meshgrid(w.grid.x, w.grid.y)
        cap = bilinear(values_of(w.parent), pgrid, xx, yy).astype(np.float32)
        np.minimum(w.size, cap, out=w.size)
        gradation(w.size, w.grid.resolution, rate)


def levels_of(windows: list[Window]) -> int:
    """The number of nested levels (0 without windows)."""
    return max((w.level for w in windows), default=0)


def children(windows: list[Window], parent: int | None) -> list[Window]:
    """The windows directly inside ``parent`` (an index into ``windows``; None: the base)."""
    return [w for w in windows if w.parent == parent]


def composite(levels: list, x, y) -> np.ndarray:
    """A nested field at points (``x``, ``y``, CRS units): bilinear in the finest level holding
    each point (a window holds the points of its bounds), as gmsh's PostView reads ``size.pos``.

    ``levels``: ``(values, grid)`` of the base grid first, then every window, each after its
    parent (as :func:`refine` and :func:`read_levels` give them). float64, the shape of ``x``.
    """
    from rasterfield.grid import bilinear

    x = np.asarray(x, float)
    y = np.asarray(y, float)
    values, grid = levels[0][:2]
    out = bilinear(values, grid, x, y)
    for values, grid, *_ in levels[1:]:  # parents first: finer levels overwrite coarser ones
        xmin, ymin, xmax, ymax = grid.bounds
        inside = (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax)
        if inside.any():
            out[inside] = bilinear(values, grid, x[inside], y[inside])
    return out


def nested_size_at(folder, built: dict, size: np.ndarray, grid: Grid):
    """The size gmsh meshes with at points, ``size_at(x, y) -> ndarray``: with nested windows
    in the build in ``folder`` (``built``, its ``build.json``; ``size``, ``grid``: its base
    level), the finest level at every point (:func:`composite`, as ``size.pos`` holds it), so
    that the geometry judges features and islands against the sizes the mesh will have, not
    the base grid's floor; None without windows (the base grid alone)."""
    levels = read_levels(folder, built)
    if not levels:
        return None
    levels = [(size, grid), *levels]
    return lambda x, y: composite(levels, x, y)


def finest_cells(levels: list) -> list:
    """For each level of ``levels`` (``(values, grid, parent)``, the base first with parent
    None, then the windows, ``parent`` an index among the windows), the bool mask of its cells
    that no finer level covers: where that level is the finest."""
    out = []
    for k, (values, grid, _) in enumerate(levels):
        own = np.ones(values.shape, bool)
        me = None if k == 0 else k - 1
        for child_values, child, parent in levels[1:]:
            if parent != me:
                continue
            xmin, ymin, xmax, ymax = child.bounds
            cols = (grid.x > xmin) & (grid.x < xmax)
            rows = (grid.y > ymin) & (grid.y < ymax)
            own[np.ix_(rows, cols)] = False
        out.append(own)
    return out


def report(windows: list[Window], finest: float) -> dict:
    """What ``build.json`` says of the nesting (files are added by the build)."""
    return {"finest": finest, "levels": levels_of(windows),
            "rule": {"width_cells": WIDTH_CELLS, "size_cells": SIZE_CELLS, "margin": MARGIN},
            "gradation": "across levels (rasterfield.nesting.grade)",
            "windows": [{"level": w.level, "bounds": list(w.grid.bounds),
                         "resolution": w.grid.resolution, "shape": list(w.grid.shape),
                         "parent": w.parent, "work_cells": w.work_cells,
                         "size_min": float(w.size.min()),
                         "size": layout.window_tif(w.level, k),
                         "structured": layout.window_structured(w.level, k),
                         "criteria": {name: layout.window_criterion_tif(w.level, k, name)
                                      for name in w.criteria}}
                        for k, w in enumerate(windows)]}


def read_levels(folder, report: dict, name: str | None = None) -> list:
    """The nested windows of a build in ``folder`` (its ``build.json`` report): for each
    window, coarsest first, ``(values, grid, parent)``, ``values`` its size grid (``name``
    None) or the criterion of width field ``name``."""
    from rasterfield.io.geotiff import read_geotiff

    out = []
    for w in report.get("nesting", {}).get("windows", []):
        if name is None or name in w["criteria"]:
            values, grid = read_geotiff(Path(folder) / (w["size"] if name is None
                                                         else w["criteria"][name]))
        else:  # the field was saturated all over the window, and left out of it
            _, grid = read_geotiff(Path(folder) / w["size"])
            values = np.full(grid.shape, np.inf, np.float32)
        out.append((values, grid, w["parent"]))
    return out
