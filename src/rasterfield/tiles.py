"""Tiled builds on dask.distributed: the output grid cut into tiles, each computed as a task.

Every coastline criterion saturates at f_max and only the sources within its reach can change it
(:func:`rasterfield.inputs.plan_windows`), so a tile computed on its own, as a grid of its own
with its own source-bounded windows and halo, gives the numbers of the one-process build there.
The client reads the coastlines once (:func:`read_inputs`) and sends each task only those in
reach of the cells it computes, so the coastline files need not be seen by the workers (the DEM
of bathymetry fields and a set's ``clip`` polygon file still are: **every worker must read them
at the paths in the config**).
Outputs need no shared filesystem: a worker returns its tile's arrays to the client, which
writes them window by window into the staging folder (:func:`write_tiled_build`). On a cluster
that does share a filesystem, the client still writes every output; the workers only read.

Bathymetry fields are computed from the DEM read onto each tile, grown by the Hessian's stencil
and smoothing radius (:func:`stencil_halo`). Gradation (``[size] gradation``, rate r) is exact
across tiles by a halo: a task computes the sizes on its tile grown by ``G = (s_max - s_floor) /
(r h)`` cells (and 2 more, for rounding) and runs the chamfer scan there. Why it suffices: the
limited size is ``min_y s(y) + r |x - y|_chamfer``; a y farther than G cells gives at least
``s_floor + r G h = s_max >= s(x)``, so it never wins, and for every y within G cells the scan's
paths from y to x stay inside the bounding box of x and y (two passes suffice on a rectangle,
see :mod:`rasterfield._gradation`), inside the grown tile. Float addition is monotone, so the
scan's minimum over the same paths is the same float. ``s_max`` is the smallest ``size_max`` of
all fields (the final size is the minimum of the fields, each at most its ``size_max``), times
the largest scale factor on a stereographic grid; ``s_floor`` the floor of the finest level
when the build nests (a window's minima are pushed into the base level before it is graded).

**Rounds.** A round is a map of :func:`compute_tile` over the tiles; each task computes its
tile's base level and returns, as asked, its outputs, the smallest sizes along the candidate
islands it reads, and its clusters of under-resolved cells with where each field is active.

- **Small islands** are settled as the one-process build settles them
  (:func:`rasterfield.pipeline.settled_size_grid`): which coastlines are candidates (land
  inside the mesh domain touching no other land, in no set) is geometry, decided by the client
  on all the coastlines (:func:`rasterfield.geometry.island_candidates`); the size an island is
  judged by is the smallest bilinear value of the base level (graded on its own) at the
  vertices of its coastline, and each vertex is read by the one tile holding the north-west
  cell of its bilinear stencil, with the whole grid's arithmetic, so the client's minimum over
  the tiles is the one-process value, bit for bit. The client drops the islands too small and
  runs another round, until none is dropped or after :data:`rasterfield.pipeline.ISLAND_PASSES`
  rounds, as the one-process build does. Each round writes the outputs (a round followed by
  another is overwritten by it, as the one-process build rewrites its fields every pass), so
  a build whose islands settle at once costs one round. With ``[mesh] min_island_area`` the
  threshold needs no size: the client drops those islands before the first round. The dropped
  count is in build.json (``islands``) and under the coastlines' ``skipped``.
- **Nesting** (:mod:`rasterfield.nesting`) is planned on the whole grid, not per tile: the
  last round's clusters (boxes) are merged across the seams into the first level's windows
  exactly as :func:`rasterfield.nesting.refine_boxes` makes them on the whole grid
  (:func:`~rasterfield.nesting.merge_boxes`, then :func:`~rasterfield.nesting.cut_boxes`
  on the blocks the tiles' flags need), each with the fields active in it, and each window
  is computed, with all its finer levels, by the one tile holding its north-west cell, in
  one more round of window-only tasks. Why not clip windows to the tiles: a cluster cut at a seam gives two
  smaller boxes, which cover less than the one-process window and may leave fields out of it,
  so the fine sizes would differ; a window planned on the whole grid is the one-process
  window, so its sizes (computed with its own exact, source-bounded halo,
  :func:`rasterfield.inputs.nested_inputs`) and its finer levels are the same, bit for bit.
  Windows are renamed, once all are in, to the one-process names and order.
- **Nesting with gradation**: the base level then takes in the windows' minima before it is
  graded (:func:`rasterfield.nesting.grade`), so the rounds that settle the islands return no
  outputs, and a last round computes every tile with the windows within its gradation halo (a
  window near several tiles is computed by each of them; only its owner returns it), on a
  base level that also covers the windows it owns (a window is capped by its graded parent):
  a window as long as the grid makes its tile's base level as long as the grid. Such a build
  computes its base level once more than the one-process build.

size.pos is built from one quadtree per tile (:func:`rasterfield.io.pos.tile_quads`), with the
first level's windows cut out of it, and one quadtree per window, with its children cut out,
as :func:`rasterfield.io.pos.write_nested_pos` does: its quadrangles never cross a seam, which
costs some quadrangles along the seams (measured by ``benchmarks/bench_tiles.py``), not
accuracy: every quadrangle still meets the tolerance. Without gradation the tiles' records are
written before the windows are known: they wait in a file in the staging folder and are cut
around the windows geometrically (:func:`cut_holes`: the same bilinear field, so the same
error) rather than into exact lattice cells as in one process.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import time
import uuid
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from rasterfield import criteria, layout
from rasterfield.config import Config, ConfigError
from rasterfield.grid import Box, Grid, GridError, check_memory
from rasterfield.inputs import (
    BYTES_PER_CELL,
    Inputs,
    clip_sets,
    drop_outside,
    grid_of,
    halo_cells,
    in_reach,
    named,
    plan_windows,
    read_config_coastlines,
    renumbered,
    resolve_set,
    scale_max,
)
from rasterfield.timing import Timings, peak_memory

log = logging.getLogger(__name__)

# A few cells more than the gradation halo needs, so float rounding of the path sums never
# lets a source beyond it tie with one inside.
_GRADATION_SLACK = 2


# Cells of the median sample, as the one-process build takes it (pipeline._sample).
_SAMPLE_CELLS = 4_000_000


class TileError(ValueError):
    """A tile that could not be computed; the message names its rows, columns and bounds."""


def tile_boxes(grid: Grid, size: int) -> list[Box]:
    """The grid cut into tiles of ``size`` x ``size`` cells (smaller along the south and east
    edges), row by row from the north-west, as Boxes of the grid's cell indices."""
    if isinstance(size, bool) or int(size) != size or size < 1:
        raise ValueError(f"tiles must be a whole number of cells >= 1, got {size!r}")
    size = int(size)
    return [Box(r, min(r + size, grid.ny), c, min(c + size, grid.nx))
            for r in range(0, grid.ny, size) for c in range(0, grid.nx, size)]


def gradation_halo(config: Config, grid: Grid) -> int:
    """Cells a tile is grown by so that gradation on it is exact (0 without ``[size]
    gradation``): ``(s_max - s_floor) / (rate h)`` plus a margin (see the module docstring)."""
    rate = config.size.gradation
    if not rate:
        return 0
    from rasterfield.nesting import finest_of, nests
    from rasterfield.sizefield import floor_of

    floor = floor_of(config, grid)
    if nests(config, grid):  # a window's floor, at most a tenth of its cells, goes in too
        floor = min(floor, config.size.floor or finest_of(config, grid) / 10)
    s_max = max(min(fc.size_max for fc in config.fields), floor) * scale_max(grid)
    return math.ceil((s_max - floor) / (rate * grid.resolution)) + _GRADATION_SLACK


def stencil_halo(config: Config, grid: Grid) -> int:
    """Cells a tile is grown by so that its bathymetry fields see the neighbours the
    one-process build sees: the Hessian's 3 x 3 stencil (and its copy to the edge cells) and
    the Gaussian smoothing's radius (scipy's, 4 sigma); 0 without Hessian fields. The
    coastline fields need none: their windows bring their own sources."""
    halo = 0
    for fc in config.fields:
        if fc.criterion == "hessian":
            sigma_cells = fc.params.get("sigma", 0.0) / grid.resolution
            halo = max(halo, 2 + int(4.0 * sigma_cells + 0.5))
    return halo


def read_inputs(config: Config, grid: Grid):
    """The coastlines and sets of the one-process build (:func:`rasterfield.inputs.prepare`),
    read once, on the client: read, resolved and kept in reach of the whole grid and its halo,
    then checked by every field's criterion. Returns ``(coastlines, sets, skipped, halo)``;
    coastlines None without ``[coastlines]``. Raises ConfigError as the one-process build
    does."""
    halo = halo_cells(config, grid)
    if config.coastlines is None:
        return None, {}, {}, 0
    work = grid.padded(halo)
    coast = read_config_coastlines(config, grid, work)
    sets = {name: resolve_set(config, coast, s) for name, s in config.sets.items()}
    coast, sets, skipped = drop_outside(coast, sets, work, config)
    # checked on the pieces of the clipped sets, as in one process (each task cuts its own)
    pieces = clip_sets(config, coast, sets, grid.crs)
    for fc in config.fields:
        criteria.of(fc).validate(fc, pieces.members if pieces else sets,
                                 pieces.ids if pieces else coast.ids)
    return coast, sets, skipped, halo


def prepare_tile(config: Config, grid: Grid, box: Box, coast, sets: dict) -> Inputs:
    """The :class:`rasterfield.inputs.Inputs` of the cells ``box`` of ``grid`` as a grid of
    their own: the coastlines of ``coast`` (the client's, at least those in reach of the box)
    that reach it (none is not an error here: its coastline fields are then f_max), its halo
    and the windows of its fields. The config's checks are the client's (:func:`read_inputs`),
    once.

    Raises GridError when the tile's largest array does not fit in memory.
    """
    tile = grid.window(box)
    halo = halo_cells(config, tile)
    if coast is not None:
        coast, sets, _ = in_reach(coast, sets, tile.padded(halo))
    inputs = Inputs(config, tile, tile.padded(halo), halo, coast, sets, {},
                    pieces=_pieces_of(config, coast, sets, grid))
    # a field with a set that has no coastline in reach of the tile is f_max on all of it
    inputs.windows, inputs.all_array = plan_windows(inputs)
    largest = max([w.array.size for w in inputs.windows.values()] + [inputs.all_array.size])
    check_memory(largest, BYTES_PER_CELL,
                 f"tile {tile.ny} x {tile.nx}: the largest array a field is computed on")
    return inputs


def _pieces_of(config: Config, coast, sets: dict, grid: Grid):
    """The clipped sets' pieces of the coastlines a task has (:func:`rasterfield.inputs.
    clip_sets`; a set may have none in reach), None without clips or coastlines."""
    if coast is None:
        return None
    return clip_sets(config, coast, sets, grid.crs, some_only=True)


@dataclass(frozen=True)
class WindowPlan:
    """A nested window of the first level, planned on the whole grid: its ``box`` (cells of the
    grid), the fields computed in it (``only``: those active there on the base level), its
    position among the first level's windows and the tile that computes and returns it."""

    index: int
    box: Box
    only: tuple
    owner: int


@dataclass
class TileTask:
    """What a worker needs for one tile: the config, the tile, the box its base level is
    computed on, the coastlines in reach (the client's, so the worker reads no coastline file)
    and what to return: the outputs (``write``), the smallest sizes along the candidate
    islands at ``vertices``, the under-resolved clusters and active blocks (``nest``); the
    first-level windows it computes (``windows``, only those with ``windows_only``) and the
    bounds of those its size.pos leaves out (``holes``)."""

    config: Config
    index: int
    tile: Box
    base: Box  # the cells the base level is computed on: the tile, its halos (and windows)
    coastlines: object  # rasterfield.coastlines.Coastlines in reach, or None
    sets: dict
    halo: int  # the whole grid's (cells): what nested windows reach
    pos_tolerance: float = 0.01
    sample_step: int = 1
    plot_step: int = 0  # block of the size.png minimum, 0: no plot
    outputs: frozenset = frozenset(layout.OUTPUTS)  # what the client writes: the rest is not sent
    write: bool = True  # return the tile's outputs
    vertices: tuple | None = None  # (x, y, candidate) of the island vertices read here
    nest: bool = False  # return the under-resolved clusters and the active blocks
    windows: tuple = ()  # WindowPlan of every window this task computes
    windows_only: bool = False  # compute the windows alone, no base level
    holes: tuple = ()  # bounds of the first-level windows that meet the tile


def _where(task: TileTask, grid: Grid) -> str:
    t = task.tile
    what = f"the windows of tile {task.index}" if task.windows_only else f"tile {task.index}"
    return (f"{what} (rows {t.row0}:{t.row1}, columns {t.col0}:{t.col1};"
            f" bounds {[round(b, 6) for b in grid.window(t).bounds]})")


def compute_tile(task: TileTask) -> dict:
    """One tile of a tiled build (a dask task), from the config and the coastlines sent.

    Returns a dict: with ``task.write``, the tile's arrays (float32, shape ``tile.shape``):
    ``size`` (the final, graded size), ``land`` (bool, or None without coastlines),
    ``fields`` (per field: name, criterion, size and the summary numbers), ``pos`` (the tile's
    SQ records and their largest relative error), the median samples; ``windows`` (the nested
    windows this tile owns, every level, with their sizes, width criteria and SQ records);
    ``smallest`` (per candidate island read here: ``(candidates, sizes)``, the smallest
    bilinear size at its vertices, on the base level graded on its own), ``clusters`` (boxes
    of the whole grid's cells: the 8-connected clusters of the tile's under-resolved cells)
    and ``active`` (per field, ``(row0, col0, blocks)``: where it is active, per
    :data:`rasterfield.nesting.ACTIVE_BLOCK` block of the whole grid) when asked; the seconds
    and peak memory it took.

    Raises TileError, naming the tile's rows, columns and bounds, when the inputs are bad
    (ConfigError, GridError, CoastlineError, ValueError, OSError); other exceptions get the
    same words as a note.
    """
    from rasterfield.coastlines import CoastlineError

    t0 = time.perf_counter()
    _reset_peak()
    grid = grid_of(task.config.grid)
    try:
        out = _windows_only(task, grid) if task.windows_only else _compute(task, grid)
    except (ConfigError, GridError, CoastlineError, ValueError, OSError) as exc:
        raise TileError(f"{_where(task, grid)}: {exc}") from exc
    except Exception as exc:
        exc.add_note(_where(task, grid))
        raise
    if task.write and not task.windows_only:
        out["sample"] = _sample(out["size"], task.tile, task)
        out["plot"] = None
        if task.plot_step:
            from skimage.measure import block_reduce

            out["plot"] = block_reduce(out["size"], (task.plot_step,) * 2, np.min,
                                       cval=np.inf)
    return {**out, "index": task.index, "tile": task.tile,
            "seconds": time.perf_counter() - t0, "peak_bytes": _peak()}


def _compute(task: TileTask, grid: Grid) -> dict:
    from rasterfield import nesting
    from rasterfield.pipeline import level_size
    from rasterfield.rasterize import land_mask
    from rasterfield.sizefield import floor_of

    config, tile, base = task.config, task.tile, task.base
    inputs = prepare_tile(config, grid, base, task.coastlines, task.sets)
    inner = base.slices(tile)
    k = nesting.ACTIVE_BLOCK
    fields, active, flag = [], {}, np.zeros(tile.shape, bool)

    def sink(result):
        f, s = result.criterion[inner], result.size[inner]
        if task.write:
            fields.append({"name": result.config.name,
                           "criterion": f.copy() if layout.CRITERIA_DIR in task.outputs
                           else None,
                           "size": s.copy() if layout.FIELDS_DIR in task.outputs else None,
                           "size_min": float(s.min()), "size_max": float(s.max()),
                           "criterion_min": float(f.min()), "sample": _sample(s, tile, task),
                           "work_cells": result.info["work_cells"]})
        if task.nest:
            rows, cols = np.nonzero(f < np.float32(result.config.f_max))
            blocks = np.zeros(((tile.row1 - 1) // k - tile.row0 // k + 1,
                               (tile.col1 - 1) // k - tile.col0 // k + 1), bool)
            blocks[(rows + tile.row0) // k - tile.row0 // k,
                   (cols + tile.col0) // k - tile.col0 // k] = True
            active[result.config.name] = (tile.row0 // k, tile.col0 // k, blocks)
            flag[:] |= nesting.under_resolved(result, grid.resolution)[inner]

    # with windows, the gradation is applied across the levels once they are all known
    level = level_size(inputs, Timings(), floor_of(config, inputs.grid), sink=sink,
                       grade=not task.windows)
    out = {"smallest": None, "clusters": nesting.clusters(flag, tile.row0, tile.col0) if task.nest else [],
           "needed": nesting.needed_blocks(flag, nesting.MARGIN, tile.row0, tile.col0)
           if task.nest else None,
           "active": active, "windows": [], "cells": base.size,
           "work_cells": sum(level.field_cells.values()) + level.work.all_cells}
    if task.vertices is not None:  # judged on the base level graded on its own
        out["smallest"] = _smallest(level.size, base, grid, *task.vertices)
    if task.windows:
        windows = _refine(task, grid)
        if config.size.gradation:
            shifted = [w if w.parent is not None else replace(w, box=Box(
                w.box.row0 - base.row0, w.box.row1 - base.row0, w.box.col0 - base.col0,
                w.box.col1 - base.col0)) for w in windows]
            nesting.grade(level.size, inputs.grid, shifted, config.size.gradation)
        out["windows"] = _owned(task, windows)
    if not task.write:
        return out
    land = None
    if inputs.coastlines is not None:
        land = land_mask(inputs.coastlines, inputs.grid)[inner]
    pos = None
    if layout.SIZE_POS in task.outputs:
        from rasterfield.io.pos import tile_quads

        ext = base.slices(_ext(grid, tile))
        pos = tile_quads(level.size[ext], grid, tile, task.pos_tolerance, holes=task.holes)
    return {**out, "size": level.size[inner].copy(), "land": land, "fields": fields,
            "pos": pos}


def _windows_only(task: TileTask, grid: Grid) -> dict:
    """The windows a task owns, every level, without a base level (no gradation: the base
    level is final without them)."""
    windows = _refine(task, grid)
    return {"windows": _owned(task, windows), "cells": 0,
            "work_cells": sum(w.work_cells for w in windows)}


def _refine(task: TileTask, grid: Grid) -> list:
    """:func:`rasterfield.nesting.refine` from the first-level windows ``task.windows``, on the
    whole grid's inputs (the same window grids, halos and numbers as in one process)."""
    from rasterfield import nesting
    from rasterfield.pipeline import level_size

    config = task.config
    whole = Inputs(config, grid, grid.padded(task.halo), task.halo, task.coastlines,
                   task.sets, {}, pieces=_pieces_of(config, task.coastlines, task.sets, grid))
    return nesting.refine(whole, None, None, Timings(), nesting.finest_of(config, grid),
                          level_size, first=[(w.box, list(w.only)) for w in task.windows])


def _smallest(size: np.ndarray, box: Box, grid: Grid, x, y, candidate):
    """The smallest bilinear value of ``size`` (the cells ``box`` of ``grid``) at the points
    (``x``, ``y``) of each ``candidate``, read as :func:`rasterfield.grid.bilinear` reads the
    whole grid: the same fractional coordinates less a whole offset, so the same weights."""
    from scipy import ndimage

    if not len(x):
        return np.empty(0, np.int64), np.empty(0)
    row, col = grid.rowcol(x, y)
    values = ndimage.map_coordinates(size, [row - box.row0, col - box.col0], order=1,
                                     mode="nearest", output=np.float64)
    ids, at = np.unique(candidate, return_inverse=True)
    smallest = np.full(ids.size, np.inf)
    np.minimum.at(smallest, at, values)
    return ids, smallest


def _owned(task: TileTask, windows: list) -> list[dict]:
    """The windows of ``windows`` (:func:`rasterfield.nesting.refine`'s, the first level's in
    the order of ``task.windows``) under a first-level window this task owns, parents first:
    what the client writes."""
    root = []
    for k, w in enumerate(windows):
        root.append(k if w.parent is None else root[w.parent])
    out = []
    for k, w in enumerate(windows):
        plan = task.windows[root[k]]
        if plan.owner != task.index:
            continue
        siblings = [j for j, v in enumerate(windows) if v.parent == w.parent
                    and root[j] == root[k]]
        pos = None
        if layout.SIZE_POS in task.outputs:
            from rasterfield.io.pos import tile_quads

            holes = [v.grid.bounds for v in windows if v.parent == k]
            pos = tile_quads(w.size, w.grid, w.grid.box, task.pos_tolerance, holes=holes)
        out.append({"key": (plan.index, k), "parent": None if w.parent is None
                    else (plan.index, w.parent), "sibling": siblings.index(k),
                    "level": w.level, "grid": w.grid, "size": w.size, "criteria": w.criteria,
                    "work_cells": w.work_cells, "largest": w.largest, "pos": pos})
    return out


def _ext(grid: Grid, tile: Box) -> Box:
    """The tile and the first row south and column east of it, where the grid has them: the
    far nodes of size.pos's lattice cells across its seams."""
    return Box(tile.row0, min(tile.row1 + 1, grid.ny), tile.col0, min(tile.col1 + 1, grid.nx))


def _sample(a: np.ndarray, tile: Box, task: TileTask) -> np.ndarray:
    """The cells of ``a`` (the tile's) that the one-process build's median sample takes: every
    ``sample_step``-th row and column of the whole grid."""
    s = task.sample_step
    return a[(-tile.row0) % s::s, (-tile.col0) % s::s].ravel()


def _reset_peak() -> None:
    """Reset this process's peak resident memory (Linux ``clear_refs``), so :func:`_peak`
    gives a task's own peak; where that is not possible the peak stays the process's."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def _peak() -> int:
    """Peak resident memory (bytes) since :func:`_reset_peak` (VmHWM), else of the process."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return peak_memory()


def build(config: Config, out_dir, tiles: int, client=None, workers: int = 2,
          pos_tolerance: float = 0.01, plot: bool = True, outputs=None) -> dict:
    """:func:`rasterfield.pipeline.build` tile by tile on a dask.distributed cluster: ``client``,
    or a LocalCluster of ``workers`` processes (:func:`write_tiled_build`), with the same
    outputs and the same one-step commit."""
    from rasterfield.transaction import writing

    outputs = layout.outputs_of(outputs, plot)  # refused before any work
    with writing(out_dir, owns=layout.is_build_output) as stage:
        return write_tiled_build(config, stage, tiles, client=client, workers=workers,
                                 pos_tolerance=pos_tolerance, outputs=outputs)


def write_tiled_build(config: Config, folder, tiles: int, client=None, workers: int = 2,
                      pos_tolerance: float = 0.01, plot: bool = True,
                      outputs=None) -> dict:
    """Compute the size field of ``config`` tile by tile on a dask.distributed cluster and
    write every build output into ``folder`` (a staging folder: the caller commits it), never
    holding the whole grid in this process; ``build.json`` last.

    Parameters
    ----------
    config : Config
    folder : path
        The staging folder (:func:`rasterfield.transaction.writing`).
    tiles : int
        Tile side (cells).
    client : distributed.Client, optional
        The cluster to run on (``Client("tcp://host:8786")``, or a dask-jobqueue cluster's
        client). Default: a LocalCluster of ``workers`` processes of one thread each, closed
        at the end.
    workers : int
        Worker processes of the default LocalCluster.
    pos_tolerance : float
        Relative tolerance of size.pos.
    plot : bool
        Write size.png (the minimum of the same blocks the one-process plot shows; left out,
        with a note in the report, when the tile side is not a multiple of that block).
    outputs : iterable of str, optional
        Write only these of :data:`rasterfield.layout.OUTPUTS` (file names, ``"fields"``,
        ``"criteria"``), when the disk or the time is the limit; default
        :data:`rasterfield.layout.DEFAULT_OUTPUTS` (``plot`` still decides size.png; the
        nested windows' GeoTIFFs come with size.tif). The manifest lists what was written; a
        build without size.pos, size.structured or the criteria is not one ``mesh`` reuses.

    Returns the report written to ``build.json``: the one-process report's keys (with
    ``islands`` and ``nesting`` as it writes them), with ``tiles`` (side, count, halo for
    gradation and stencils, rounds, per-tile seconds and peak memory: largest and median, of
    the last round and of the plan rounds) and ``workers``. The field summaries leave out the
    criteria's own notes and the windows (they are per tile).

    Raises TileError (naming the tile's bounds) when a tile fails, after cancelling the rest.
    """
    from distributed import Client, LocalCluster

    from rasterfield import nesting
    from rasterfield.sizefield import floor_of
    from rasterfield.transaction import manifest

    folder = Path(folder)
    t_start = time.perf_counter()
    outputs = layout.outputs_of(outputs, plot)
    plot = layout.SIZE_PNG in outputs
    timings = Timings()
    grid = grid_of(config.grid)
    boxes = tile_boxes(grid, tiles)
    with timings.stage("read coastlines"):
        coast, sets, skipped, halo = read_inputs(config, grid)  # fail early, before a cluster
    g_halo = gradation_halo(config, grid) + stencil_halo(config, grid)
    nest = nesting.nests(config, grid)
    plot_step = max(1, math.ceil(max(grid.shape) / 1500)) if plot else 0
    plot_note = None
    if plot and tiles % plot_step:
        plot_note = (f"size.png left out: the tile side {tiles} is not a multiple of the "
                     f"{plot_step}-cell blocks it shows")
        log.warning("%s", plot_note)
        plot, plot_step = False, 0
    # with nesting and gradation the base level takes in the windows: it is written only once
    # they are known; otherwise the rounds that settle the islands write it
    across_levels = nest and bool(config.size.gradation)
    writer = _Writer(folder, config, grid, outputs, coast is not None, plot_step,
                     spill_pos=nest and not across_levels)
    common = {"pos_tolerance": pos_tolerance, "outputs": outputs, "plot_step": plot_step,
              "sample_step": max(1, math.ceil(math.sqrt(grid.size / _SAMPLE_CELLS)))}
    with ExitStack() as stack:
        if client is None:
            with timings.stage("start cluster"):
                cluster = stack.enter_context(LocalCluster(
                    n_workers=workers, threads_per_worker=1, processes=True,
                    dashboard_address=":0"))
                client = stack.enter_context(Client(cluster))
        info = client.scheduler_info()
        n_workers = len(info.get("workers", {}))
        if "dashboard" in info.get("services", {}):
            log.info("dask dashboard: %s", client.dashboard_link)
        run = _Rounds(client, config, grid, tiles, boxes, halo, g_halo, common)
        stage = "tiles" if not (nest or _judged(config)) else "tiles: islands, nesting plan"
        with timings.stage(stage):
            coast, sets, islands, plan = _settle(run, coast, sets, nest,
                                                 None if across_levels else writer)
        if islands["dropped"]:
            from rasterfield.pipeline import ISLANDS_DROPPED

            skipped = {**skipped, ISLANDS_DROPPED: islands["dropped"]}
        first = _first_level(config, grid, tiles, plan) if nest else []
        windows = _Windows(folder, outputs)
        if across_levels:
            with timings.stage("tiles with their windows"):
                tasks = [_final_task(config, grid, i, b, halo, g_halo, coast, sets, first,
                                     **common) for i, b in enumerate(boxes)]
                with writer.round():
                    run.map(tasks, "tiles with their windows",
                            lambda r: (writer.tile(r), windows.write(r["windows"],
                                                                     writer.pos)))
        elif nest:
            with timings.stage("windows"), writer.nested_pos(first) as pos:
                tasks = _window_tasks(config, grid, halo, coast, sets, first, **common)
                if tasks:
                    run.map(tasks, "windows", lambda r: windows.write(r["windows"], pos))
        window_files, window_report = windows.finish(nesting.finest_of(config, grid))
    stats = writer.stats
    if plot:
        from rasterfield.plot import plot_size, size_range_km

        with timings.stage("write size.png"):
            coarse = Grid(grid.xmin, grid.ymax, grid.resolution * plot_step,
                          stats.plot.shape, grid.crs)
            plot_size(folder / layout.SIZE_PNG, stats.plot, coarse, coast,
                      title=f"size field of {config.path.name}",
                      size_range=size_range_km(np.array([stats.size_min, stats.size_max]),
                                               grid.crs))
    report = {
        "config": str(config.path),
        "fingerprint": config.fingerprint(),
        "grid": grid.to_dict(),
        "halo_cells": halo,
        "cells": grid.size,
        "work_cells": stats.work_cells,
        "floor": floor_of(config, grid),
        "size": {"min": stats.size_min, "median": float(np.median(np.concatenate(
            stats.samples))), "max": stats.size_max},
        "fields": stats.field_summaries(),
        "islands": islands,
        "coastlines": {"kept": len(coast) if coast else 0,
                       "invalid_polygons": coast.invalid if coast else 0,
                       "skipped": skipped,
                       "sets": {k: int(v.size) for k, v in sets.items()}},
        "nesting": window_report,
        "pos": ({"cells": writer.pos_count, "grid_cells": grid.size,
                 "max_rel_error": writer.pos_error,
                 "bytes": (folder / layout.SIZE_POS).stat().st_size,
                 "tolerance": pos_tolerance,
                 "quadtrees": "one per tile and one per window, none crossing a seam"}
                if layout.SIZE_POS in outputs else None),
        "tiles": {"side": int(tiles), "count": len(boxes), "halo_cells": g_halo,
                  "rounds": run.rounds, "computed_cells": stats.computed_cells,
                  "seconds": _largest_median(stats.seconds),
                  "peak_memory_bytes": _largest_median(stats.peaks),
                  "every_round": run.summary()},
        "workers": n_workers,
        "outputs": sorted(outputs),
        "left_out": [n for n in (plot_note,) if n],
        "timings_s": timings.stages,
        "peak_memory_after_stage_bytes": timings.peaks,
        "total_s": time.perf_counter() - t_start,
        "peak_memory_bytes": peak_memory(),
    }
    report["peak_memory_bytes_per_cell"] = report["peak_memory_bytes"] / grid.size
    written = [f for f in layout.build_files(config, outputs) if f != layout.BUILD_JSON]
    report["manifest"] = manifest(folder, written + window_files)
    (folder / layout.BUILD_JSON).write_text(json.dumps(report, indent=2))
    return report


class _Rounds:
    """Rounds of tile tasks on one client: each a map of :func:`compute_tile`, the results
    handled on the client as they come, a failure cancelling the rest."""

    def __init__(self, client, config, grid, side, boxes, halo, g_halo, common):
        self.client, self.config, self.grid, self.side = client, config, grid, side
        self.boxes, self.halo, self.g_halo, self.common = boxes, halo, g_halo, common
        self.rounds = 0
        self.every = []

    def map(self, tasks, what, handle) -> None:
        from distributed import as_completed

        from rasterfield.progress import progress

        self.rounds += 1
        run = uuid.uuid4().hex[:12]  # keys of their own: no result of another build
        futures = self.client.map(compute_tile, tasks, pure=False,
                                  key=[f"rasterfield-tile-{t.index}-{run}" for t in tasks])
        seconds = []
        with progress(len(tasks), f"round {self.rounds}: {what}", unit="tiles") as bar:
            try:
                for future in as_completed(futures):
                    r = future.result()
                    future.release()
                    handle(r)
                    seconds.append(r["seconds"])
                    bar.update(1)
            except BaseException:
                self.client.cancel(futures)
                raise
        self.every.append({"what": what, "tasks": len(tasks),
                           "seconds": _largest_median(seconds)})

    def base(self, coast, sets, vertices, nest: bool, candidates: int, writer) -> "_Plan":
        """A round of every tile's base level with the coastlines ``coast``: written by
        ``writer`` (None: not returned), the island vertices ``vertices`` (:func:`_vertices`,
        or None) of ``candidates`` islands read, and with ``nest`` the nesting planned."""
        from rasterfield.nesting import ACTIVE_BLOCK as k

        grid = self.grid
        blocks = (-(-grid.ny // k), -(-grid.nx // k))
        plan = _Plan(np.full(candidates, np.inf), [], np.zeros(blocks, bool) if nest else None,
                     {fc.name: np.zeros(blocks, bool) for fc in self.config.fields}
                     if nest else {})
        tasks = []
        for i, b in enumerate(self.boxes):
            base = (b.grown(self.g_halo) | _ext(grid, b)) & grid.box
            c, s = _sent(coast, sets, grid, base, self.halo)
            v = None
            if vertices is not None:
                mine = vertices[2] == i
                v = (vertices[0][mine], vertices[1][mine], vertices[3][mine])
            tasks.append(TileTask(self.config, i, b, base, c, s, self.halo, **self.common,
                                  write=writer is not None, vertices=v, nest=nest))

        def handle(r):
            plan.add(r)
            if writer is not None:
                writer.tile(r)

        what = "tiles" + (" (and the islands they judge)" if vertices is not None else "")
        if writer is None:
            self.map(tasks, what, handle)
        else:
            with writer.round():
                self.map(tasks, what, handle)
        return plan

    def summary(self) -> list:
        return self.every


@dataclass
class _Plan:
    """What a round of base levels found: the smallest size along each candidate island, the
    under-resolved clusters (boxes) and where each field is active (blocks of the grid)."""

    smallest: np.ndarray
    clusters: list
    needed: np.ndarray | None
    active: dict

    def add(self, r: dict) -> None:
        from rasterfield.nesting import gather

        if r["smallest"] is not None:
            ids, values = r["smallest"]
            np.minimum.at(self.smallest, ids, values)
        self.clusters += r["clusters"]
        if r["needed"] is not None:
            gather(self.needed, r["needed"])
        for name, part in r["active"].items():
            gather(self.active[name], part)


def _sent(coast, sets, grid: Grid, box: Box, halo: int):
    """The coastlines (and sets renumbered) in reach of the cells ``box``: what a task is sent."""
    if coast is None:
        return None, {}
    c, s, _ = in_reach(coast, sets, grid.window(box).padded(halo))
    return c, s


def _judged(config: Config) -> bool:
    """Whether islands are judged by the sizes (no ``[mesh] min_island_area``)."""
    return config.mesh.min_island_area is None


def _settle(run: _Rounds, coast, sets: dict, nest: bool, writer):
    """Rounds of the base level (written by ``writer``, None: not returned) until the islands
    too small for the size field are dropped, as :func:`rasterfield.pipeline.settled_size_grid`
    drops them (module docstring). A threshold of ``[mesh] min_island_area`` needs no sizes:
    those islands are dropped before the first round.

    Returns the coastlines and sets without them, the ``islands`` report and the last round's
    :class:`_Plan`.
    """
    from rasterfield.geometry import ISLAND_FACTOR
    from rasterfield.pipeline import ISLAND_PASSES

    config, grid = run.config, run.grid
    bounds = config.mesh.bounds or grid.bounds
    dropped, passes = [], 0
    while True:
        passes += 1
        cand, area = _candidates(coast, sets, bounds)
        if _judged(config) and cand.size:
            plan = run.base(coast, sets, _vertices(coast, cand, grid, run.side), nest,
                            cand.size, writer)
            small = cand[area < ISLAND_FACTOR * plan.smallest ** 2]
        else:
            plan = None
            small = cand[area < (config.mesh.min_island_area or 0.0)]
        if not small.size or passes == ISLAND_PASSES:
            break
        dropped += [coast.ids[k] for k in small]
        log.info("%d island(s) too small for the size field are dropped; computing the size "
                 "grid again without them", small.size)
        coast, sets = _without(coast, sets, small)
    if plan is None:
        plan = run.base(coast, sets, None, nest, 0, writer)
    return coast, sets, {"dropped": len(dropped), "dropped_ids": dropped, "passes": passes,
                         "settled": not small.size,
                         "still_too_small": [coast.ids[k] for k in small]}, plan


def _candidates(coast, sets: dict, bounds):
    """The islands judged by their size (:func:`rasterfield.geometry.island_candidates`) but
    those named in a set (a field was asked for them), and their areas."""
    from rasterfield.geometry import island_candidates

    cand, area = island_candidates(coast, bounds)
    keep = ~np.isin(cand, named(sets))
    return cand[keep], area[keep]


def _tile_of(grid: Grid, side: int, row, col):
    """The index (:func:`tile_boxes`) of the tile holding cell (``row``, ``col``)."""
    return (row // side) * -(-grid.nx // side) + col // side


def _vertices(coast, cand: np.ndarray, grid: Grid, side: int):
    """The vertices of the candidate islands' coastlines, each with the tile that reads it (the
    one holding the north-west cell of its bilinear stencil, clamped to the grid):
    ``(x, y, tile, candidate)``, ``candidate`` an index into ``cand``."""
    import shapely

    xy, where = shapely.get_coordinates(coast.lines[cand], return_index=True)
    row, col = grid.rowcol(xy[:, 0], xy[:, 1])
    r = np.clip(np.floor(row), 0, grid.ny - 1).astype(np.int64)
    c = np.clip(np.floor(col), 0, grid.nx - 1).astype(np.int64)
    return xy[:, 0], xy[:, 1], _tile_of(grid, side, r, c), where


def _without(coast, sets: dict, drop: np.ndarray):
    """The coastlines without those at positions ``drop`` (never a set's), sets renumbered."""
    keep = np.setdiff1d(np.arange(len(coast)), drop)
    return coast.subset(keep), renumbered(sets, keep, len(coast))


def _first_level(config: Config, grid: Grid, side: int, plan: _Plan) -> list[WindowPlan]:
    """The first level's windows of the whole grid (:func:`rasterfield.nesting.refine`'s),
    from a round's clusters and active blocks, each owned by the tile holding its north-west
    cell."""
    from rasterfield.nesting import ACTIVE_BLOCK as k
    from rasterfield.nesting import MARGIN, cut_boxes, merge_boxes, reach_cells

    merged = cut_boxes(merge_boxes([b.grown(MARGIN) & grid.box for b in plan.clusters]),
                       plan.needed, reach_cells(config, grid.resolution))
    out = []
    for i, b in enumerate(merged):
        only = tuple(fc.name for fc in config.fields if plan.active[fc.name][
            b.row0 // k:-(-b.row1 // k), b.col0 // k:-(-b.col1 // k)].any())
        out.append(WindowPlan(i, b, only, int(_tile_of(grid, side, b.row0, b.col0))))
    return out


def _final_task(config, grid, index, tile, halo, g_halo, coast, sets, first, **common):
    """The task of a tile when its base level takes in the windows (nesting with gradation):
    its base level on the tile and the windows it owns, grown by the gradation halo and
    holding every window within it, whose minima it takes in; the windows it computes and
    the coastlines they reach."""
    ext = _ext(grid, tile)
    owned = [w for w in first if w.owner == index]
    zone = ext
    for w in owned:
        zone = zone | w.box.grown(1)
    near = (zone & grid.box).grown(g_halo)
    needed = [w for w in first if not (w.box & near).empty]
    base = near & grid.box
    for w in needed:
        base = base | w.box
    c, s = _sent(coast, sets, grid, base, halo)
    holes = tuple(grid.window(w.box).bounds for w in first if not (w.box & ext).empty)
    return TileTask(config, index, tile, base, c, s, halo, windows=tuple(needed), holes=holes,
                    **common)


def _window_tasks(config, grid, halo, coast, sets, first, **common) -> list[TileTask]:
    """One task per tile owning windows, computing them alone (no gradation: the base level,
    already written, does not take them in), with the coastlines in reach of them."""
    owners = sorted({w.owner for w in first})
    tasks = []
    for owner in owners:
        mine = tuple(w for w in first if w.owner == owner)
        reach = mine[0].box
        for w in mine[1:]:
            reach = reach | w.box
        c, s = _sent(coast, sets, grid, reach, halo)
        tasks.append(TileTask(config, owner, reach, reach, c, s, halo, **common, write=False,
                              windows=mine, windows_only=True))
    return tasks


class _Writer:
    """The output streams of the base level, opened afresh by every round that writes it (a
    round whose islands are then dropped is overwritten by the next), and the statistics of
    the last such round. With ``spill_pos`` the tiles' size.pos records wait in a file until
    the windows are known (:meth:`nested_pos` cuts them out)."""

    def __init__(self, folder, config, grid, outputs, land, plot_step, spill_pos):
        self.folder, self.config, self.grid, self.outputs = folder, config, grid, outputs
        self.land, self.plot_step, self.spill_pos = land, plot_step, spill_pos
        self.out, self.pos, self.stats = {}, None, None
        self.pos_count, self.pos_error = 0, 0.0
        self._spill = folder / ".tiles-size-pos-records.tmp"
        self._spilled = None

    @contextlib.contextmanager
    def round(self):
        self.stats = _Stats(self.config, self.grid, self.plot_step)
        outputs = self.outputs - {layout.SIZE_POS} if self.spill_pos else self.outputs
        with ExitStack() as files:
            self.out = _open_outputs(files, self.folder, self.config, self.grid, outputs,
                                     self.land)
            self.pos = self.out.get("pos")
            if self.spill_pos and layout.SIZE_POS in self.outputs:
                self._spilled = files.enter_context(open(self._spill, "wb"))
                self.pos_error = 0.0
            yield self
        if self.pos is not None:
            self.pos_count, self.pos_error = self.pos.count, self.pos.max_rel_error
        self.pos = None

    def tile(self, r: dict) -> None:
        _write_tile(self.out, r)
        if self._spilled is not None and not self._spilled.closed:
            records, error = r["pos"]
            np.ascontiguousarray(records, "<f8").tofile(self._spilled)
            self.pos_error = max(self.pos_error, float(error))
        self.stats.add(r)

    @contextlib.contextmanager
    def nested_pos(self, first: list):
        """The size.pos stream with the spilled records of the base level written into it, the
        first level's windows (``first``) cut out of them (:func:`cut_holes`); yields it for
        the windows' own records (None without size.pos)."""
        if layout.SIZE_POS not in self.outputs:
            yield None
            return
        from rasterfield.io.pos import pos_stream

        holes = [self.grid.window(w.box).bounds for w in first]
        error = self.pos_error
        try:
            with pos_stream(self.folder / layout.SIZE_POS) as pos:
                chunk = 1 << 18
                with open(self._spill, "rb") as f:
                    while True:
                        records = np.fromfile(f, "<f8", chunk * 16).reshape(-1, 16)
                        if not len(records):
                            break
                        pos.write(cut_holes(records, holes), error)
                yield pos
            self.pos_count, self.pos_error = pos.count, pos.max_rel_error
        finally:
            self._spill.unlink(missing_ok=True)


def cut_holes(records: np.ndarray, holes) -> np.ndarray:
    """SQ records (:func:`rasterfield.io.pos.tile_quads`'s) with the parts inside ``holes``
    (bounds ``(xmin, ymin, xmax, ymax)``) taken out: the quadrangles that meet a hole are cut at
    its edges (:func:`rasterfield.io.pos.cut_at_holes`, their own bilinear values at the
    corners: the same field, so within the same tolerance; the one-process writer cuts such
    quadrangles into exact lattice cells instead, :func:`rasterfield.io.pos.write_nested_pos`)."""
    from rasterfield.io.pos import cut_at_holes

    if not len(holes) or not len(records):
        return records
    h = np.asarray(holes, float).reshape(-1, 4)
    x0, x1, y0, y1 = records[:, 0], records[:, 1], records[:, 4], records[:, 6]
    hit = np.zeros(len(records), bool)
    for hx0, hy0, hx1, hy1 in h:
        hit |= (x0 < hx1) & (x1 > hx0) & (y0 < hy1) & (y1 > hy0)
    return np.concatenate([records[~hit], cut_at_holes(records[hit], h)])


class _Windows:

    """The nested windows as the tiles return them: written under names of their own, then,
    once all are in, renamed to the one-process build's (:func:`rasterfield.layout.window_tif`,
    in the order :func:`rasterfield.nesting.refine` lists them: level by level, each parent's
    children in its order)."""

    def __init__(self, folder: Path, outputs):
        self.folder, self.outputs = folder, outputs
        self.windows = {}  # key -> summary

    def write(self, windows: list, pos) -> None:
        from rasterfield.io.geotiff import write_geotiff

        for w in windows:
            key = w["key"]
            files = {}
            if layout.SIZE_TIF in self.outputs:
                files["size"] = f"{layout.WINDOWS_DIR}/tile-{key[0]}-{key[1]}.tif"
                write_geotiff(self.folder / files["size"], w["size"], w["grid"],
                              f"size (level {w['level']})")
                if layout.SIZE_STRUCTURED in self.outputs:
                    from rasterfield.io.structured import write_structured

                    files["structured"] = f"{layout.WINDOWS_DIR}/tile-{key[0]}-{key[1]}.structured"
                    write_structured(self.folder / files["structured"], w["size"], w["grid"])
                for name, crit in w["criteria"].items():
                    files[name] = f"{layout.WINDOWS_DIR}/tile-{key[0]}-{key[1]}/{name}.tif"
                    write_geotiff(self.folder / files[name], crit, w["grid"],
                                  f"criterion of {name} (level {w['level']})")
            if pos is not None:
                pos.write(*w["pos"])
            self.windows[key] = {"key": key, "parent": w["parent"], "sibling": w["sibling"],
                                 "level": w["level"], "grid": w["grid"],
                                 "size_min": float(w["size"].min()), "files": files,
                                 "work_cells": w["work_cells"]}

    def finish(self, finest: float) -> tuple[list, dict]:
        """Rename the files into place; returns them and build.json's ``nesting``."""
        from rasterfield import nesting

        ordered, index = [], {}
        for level in sorted({w["level"] for w in self.windows.values()}):
            mine = [w for w in self.windows.values() if w["level"] == level]
            mine.sort(key=lambda w: (w["key"][0], 0) if w["parent"] is None
                      else (index[w["parent"]], w["sibling"]))
            for w in mine:
                index[w["key"]] = len(ordered)
                ordered.append(w)
        files, listed = [], []
        for k, w in enumerate(ordered):
            names = {"size": layout.window_tif(w["level"], k),
                     "structured": layout.window_structured(w["level"], k)}
            names.update({name: layout.window_criterion_tif(w["level"], k, name)
                          for name in w["files"] if name not in names})
            for name, tmp in w["files"].items():
                (self.folder / names[name]).parent.mkdir(parents=True, exist_ok=True)
                os.replace(self.folder / tmp, self.folder / names[name])
                files.append(names[name])
            tmp_dir = self.folder / layout.WINDOWS_DIR / f"tile-{w['key'][0]}-{w['key'][1]}"
            if tmp_dir.is_dir():
                tmp_dir.rmdir()
            g = w["grid"]
            listed.append({"level": w["level"], "bounds": list(g.bounds),
                           "resolution": g.resolution, "shape": list(g.shape),
                           "parent": None if w["parent"] is None else index[w["parent"]],
                           "work_cells": w["work_cells"], "size_min": w["size_min"],
                           "size": names["size"], "structured": names["structured"],
                           "criteria": {n: f for n, f in names.items()
                                        if n not in ("size", "structured")}})
        report = nesting.report([], finest)
        report["windows"] = listed
        report["levels"] = max((w["level"] for w in ordered), default=0)
        report["planned"] = "on the whole grid; each window computed by one tile"
        return files, report


def _open_outputs(stack: ExitStack, folder: Path, config: Config, grid: Grid, outputs,
                  land: bool) -> dict:
    """The output streams of ``outputs``, entered on ``stack``: ``"size"``, ``"structured"``,
    ``"pos"`` and ``("criterion" | "field", name)``."""
    from rasterfield.io.geotiff import geotiff_stream
    from rasterfield.io.pos import pos_stream
    from rasterfield.io.structured import structured_stream

    out = {}
    if layout.SIZE_TIF in outputs:
        out["size"] = stack.enter_context(geotiff_stream(folder / layout.SIZE_TIF, grid, "size",
                                                         land=land))
    if layout.SIZE_STRUCTURED in outputs:
        out["structured"] = stack.enter_context(structured_stream(
            folder / layout.SIZE_STRUCTURED, grid))
    if layout.SIZE_POS in outputs:
        out["pos"] = stack.enter_context(pos_stream(folder / layout.SIZE_POS))
    for fc in config.fields:
        if layout.CRITERIA_DIR in outputs:
            out[("criterion", fc.name)] = stack.enter_context(geotiff_stream(
                folder / layout.criterion_tif(fc.name), grid, f"criterion {fc.criterion}",
                land=land))
        if layout.FIELDS_DIR in outputs:
            out[("field", fc.name)] = stack.enter_context(geotiff_stream(
                folder / layout.field_tif(fc.name), grid, "size", land=land))
    return out


def _write_tile(out: dict, r: dict) -> None:
    """Write one tile's arrays into the open output streams."""
    box, land = r["tile"], r["land"]
    if "size" in out:
        out["size"].write(box, r["size"], land)
    if "structured" in out:
        out["structured"].write(box, r["size"])
    if "pos" in out:
        out["pos"].write(*r["pos"])
    for f in r["fields"]:
        for kind, key in (("criterion", "criterion"), ("field", "size")):
            if (kind, f["name"]) in out:
                out[(kind, f["name"])].write(box, f[key], land)


def _largest_median(values: list) -> dict:
    return {"largest": float(max(values)), "median": float(np.median(values))}


class _Stats:
    """What the report needs from every tile: extremes, median samples, times, memory, and
    the reduced size grid of size.png."""

    def __init__(self, config: Config, grid: Grid, plot_step: int):
        self.config = config
        self.size_min, self.size_max = math.inf, -math.inf
        self.samples, self.seconds, self.peaks = [], [], []
        self.work_cells = self.computed_cells = 0
        self.fields = {fc.name: {"size_min": math.inf, "size_max": -math.inf,
                                 "criterion_min": math.inf, "samples": [], "work_cells": 0}
                       for fc in config.fields}
        self.plot_step = plot_step
        self.plot = (np.full((-(-grid.ny // plot_step), -(-grid.nx // plot_step)), np.inf,
                             np.float32) if plot_step else None)

    def add(self, r: dict) -> None:
        self.size_min = min(self.size_min, float(r["size"].min()))
        self.size_max = max(self.size_max, float(r["size"].max()))
        self.samples.append(r["sample"])
        self.seconds.append(r["seconds"])
        self.peaks.append(r["peak_bytes"])
        self.work_cells += r["work_cells"]
        self.computed_cells += r["cells"]
        for f in r["fields"]:
            s = self.fields[f["name"]]
            s["size_min"] = min(s["size_min"], f["size_min"])
            s["size_max"] = max(s["size_max"], f["size_max"])
            # NaN (no constraint, e.g. on land) propagates, as np.min does in one process
            s["criterion_min"] = float(np.minimum(s["criterion_min"], f["criterion_min"]))
            s["samples"].append(f["sample"])
            s["work_cells"] += f["work_cells"]
        if self.plot is not None:
            b, k = r["tile"], self.plot_step
            p = r["plot"]
            self.plot[b.row0 // k:b.row0 // k + p.shape[0], b.col0 // k:b.col0 // k + p.shape[1]] = p

    def field_summaries(self) -> list:
        out = []
        for fc in self.config.fields:
            s = self.fields[fc.name]
            out.append({"name": fc.name, "criterion": fc.criterion,
                        "ramp": {k: getattr(fc, k) for k in ("f_min", "f_max", "size_min",
                                                             "size_max")},
                        **({"n": fc.n} if fc.n is not None else {}),
                        "size_min": s["size_min"],
                        "size_median": float(np.median(np.concatenate(s["samples"]))),
                        "size_max": s["size_max"], "criterion_min": s["criterion_min"],
                        "work_cells": s["work_cells"]})
        return out
