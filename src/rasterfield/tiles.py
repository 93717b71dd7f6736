"""Tiled builds on dask.distributed: the output grid cut into tiles, each computed as a task.

Every coastline criterion saturates at f_max and only the sources within its reach can change it
(:func:`rasterfield.inputs.plan_windows`), so a tile computed on its own, as a grid of its own
with its own source-bounded windows and halo, gives the numbers of the one-process build there.
A task is a pure function of the config and the tile's box (:func:`compute_tile`): the worker
reads the coastlines (and the DEM) itself, by the paths in the config, so **every worker must
see the input files at those paths** (a shared or copied input folder); outputs need no shared
filesystem: the worker returns its tile's arrays to the client, which writes them window by
window into the staging folder (:func:`write_tiled_build`). On a cluster that does share a
filesystem, the client still writes every output; the workers only read.

Bathymetry fields are computed from the DEM read onto each tile, grown by the Hessian's stencil
and smoothing radius (:func:`stencil_halo`). Gradation (``[size] gradation``, rate r) is exact across tiles by a halo: a task computes the
sizes on its tile grown by ``G = (s_max - s_floor) / (r h)`` cells (and 2 more, for rounding)
and runs the chamfer scan there. Why it suffices: the limited size is ``min_y s(y) + r |x -
y|_chamfer``; a y farther than G cells gives at least ``s_floor + r G h = s_max >= s(x)``, so it
never wins, and for every y within G cells the scan's paths from y to x stay inside the bounding
box of x and y (two passes suffice on a rectangle, see :mod:`rasterfield._gradation`), inside
the grown tile. Float addition is monotone, so the scan's minimum over the same paths is the
same float. ``s_max`` is the smallest ``size_max`` of all fields (the final size is the minimum
of the fields, each at most its ``size_max``), times the largest scale factor on a stereographic
grid.

size.pos is built from one quadtree per tile (:func:`rasterfield.io.pos.tile_quads`): its
quadrangles never cross a seam, which costs some quadrangles along the seams (measured by
``benchmarks/bench_tiles.py``), not accuracy: every quadrangle still meets the tolerance.
"""

from __future__ import annotations

import json
import logging
import math
import time
import uuid
from contextlib import ExitStack
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import shapely

from rasterfield import criteria, layout
from rasterfield.config import Config, ConfigError
from rasterfield.grid import EMPTY, Box, Grid, GridError, check_memory
from rasterfield.inputs import (
    BYTES_PER_CELL,
    FieldWindow,
    Inputs,
    _drop_outside,
    _resolve_set,
    _scale_max,
    grid_of,
    lonlat_envelope,
    plan_windows,
)
from rasterfield.timing import Timings, peak_memory

log = logging.getLogger(__name__)

NOT_IN_TILES = ("tiled builds neither nest refinement windows ([grid] finest) nor drop the "
                "islands too small for the size field before it is final: size.tif is the base "
                "level with every island; the mesher drops small islands and counts them")

# A few cells more than the gradation halo needs, so float rounding of the path sums never
# lets a source beyond it tie with one inside.
_GRADATION_SLACK = 2

OUTPUTS = (layout.SIZE_TIF, layout.SIZE_STRUCTURED, layout.SIZE_POS, layout.SIZE_PNG,
           layout.FIELDS_DIR, layout.CRITERIA_DIR)
"""What :func:`write_tiled_build` can be asked to write (``outputs=``); build.json always."""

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
    from rasterfield.sizefield import floor_of

    floor = floor_of(config, grid)
    s_max = max(min(fc.size_max for fc in config.fields), floor) * _scale_max(grid)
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
    """The coastlines and sets of the one-process build (:func:`rasterfield.inputs.prepare`):
    read, resolved and kept in reach of the whole grid and its halo, then checked by every
    field's criterion. Returns ``(coastlines, sets, skipped, halo)``; coastlines None without
    ``[coastlines]``. Raises ConfigError as the one-process build does."""
    halo = _halo(config, grid)
    coast, sets = _read_coastlines(config, grid, halo)
    if coast is None:
        return None, {}, {}, 0
    coast, sets, skipped = _drop_outside(coast, sets, grid.padded(halo), config)
    for fc in config.fields:
        criteria.of(fc).validate(fc, sets, coast.ids)
    return coast, sets, skipped, halo


def _halo(config: Config, grid: Grid) -> int:
    """The halo (cells) of ``grid``, as :func:`rasterfield.inputs.prepare` sets it."""
    if config.coastlines is None:
        return 0
    reach = max(f.cutoff for f in config.fields) if config.grid.halo is None \
        else config.grid.halo
    return math.ceil(reach * _scale_max(grid) / grid.resolution) + 1 if reach > 0 else 0


def _read_coastlines(config: Config, grid: Grid, halo: int):
    """Every coastline of the config's file (GSHHS: of the lon/lat box the one-process build
    reads, so the clipped polygons are the same) and the sets resolved to their positions;
    (None, {}) without ``[coastlines]``."""
    c = config.coastlines
    if c is None:
        return None, {}
    if c.gshhs:
        from rasterfield.coastlines import read_gshhs_coastlines

        coast = read_gshhs_coastlines(c.gshhs, c.box or lonlat_envelope(grid.padded(halo)),
                                      grid.crs, c.levels)
    else:
        from rasterfield.coastlines import read_coastlines

        coast = read_coastlines(c.path, grid.crs, id_field=c.id, crs=c.crs, layer=c.layer)
    return coast, {name: _resolve_set(config, coast, s) for name, s in config.sets.items()}


def prepare_tile(config: Config, grid: Grid, box: Box) -> Inputs:
    """The :class:`rasterfield.inputs.Inputs` of the cells ``box`` of ``grid`` as a grid of
    their own: the coastlines in reach of it (none is not an error here: its coastline fields
    are then f_max), its halo and the windows of its fields. The config's checks are the
    client's (:func:`read_inputs`), once.

    Raises GridError when the tile's largest array does not fit in memory.
    """
    tile = grid.window(box)
    coast, sets = _read_coastlines(config, grid, _halo(config, grid))
    halo = _halo(config, tile)
    if coast is not None:
        coast, sets = _in_reach(coast, sets, tile.padded(halo))
    inputs = Inputs(config, tile, tile.padded(halo), halo, coast, sets, {})
    # a field with a set that has no coastline in reach of the tile is f_max on all of it
    # (plan_windows expects every set it reads to have one)
    active, none = [], {}
    for fc in config.fields:
        c = criteria.of(fc)
        if c.needs == "coastlines":
            members = [sets[s] for s in c.sets(fc).values()] or [np.arange(len(coast))]
            near = [tile.box if m.size else EMPTY for m in members]
            if any(not m.size for m in members) and c.box(fc, near).empty:
                none[fc.name] = FieldWindow(EMPTY, EMPTY)
                continue
        active.append(fc)
    planned = Inputs(replace(config, fields=tuple(active)), tile, inputs.work, halo, coast,
                     sets, {})
    windows, inputs.all_array = plan_windows(planned)
    inputs.windows = {**windows, **none}
    largest = max([w.array.size for w in inputs.windows.values()] + [inputs.all_array.size])
    check_memory(largest, BYTES_PER_CELL,
                 f"tile {tile.ny} x {tile.nx}: the largest array a field is computed on")
    return inputs


def _in_reach(coast, sets, work: Grid):
    """The coastlines (and their land) that reach ``work``, and the sets renumbered to them;
    unlike :func:`rasterfield.inputs._drop_outside`, none in reach is no error, and nothing is
    logged (every tile would repeat it)."""
    box = shapely.box(*work.bounds)
    keep = np.flatnonzero(shapely.intersects(coast.lines, box)
                          | shapely.intersects(coast.land, box))
    new_pos = np.full(len(coast), -1, np.int64)
    new_pos[keep] = np.arange(keep.size)
    kept = {name: new_pos[pos][new_pos[pos] >= 0] for name, pos in sets.items()}
    return coast.subset(keep), kept


@dataclass
class TileTask:
    """What a worker needs for one tile (sent with every task; a few hundred bytes)."""

    config: Config
    index: int
    tile: Box
    halo: int  # cells the tile is grown by: gradation and bathymetry stencils
    pos_tolerance: float
    sample_step: int
    plot_step: int  # block of the size.png minimum, 0: no plot
    outputs: frozenset = frozenset(OUTPUTS)  # what the client writes: the rest is not sent


def compute_tile(task: TileTask) -> dict:
    """One tile of a tiled build, computed from the config alone (a dask task).

    Returns a dict of the tile's arrays (float32, shape ``tile.shape``): ``size`` (the final,
    graded size), ``land`` (bool, or None without coastlines), ``fields`` (per field: name,
    criterion, size and the summary numbers), ``pos`` (the tile's SQ records and their
    largest relative error), the median samples, the seconds and peak memory it took.

    Raises TileError, naming the tile's rows, columns and bounds, when the inputs are bad
    (ConfigError, GridError, CoastlineError, ValueError, OSError); other exceptions get the
    same words as a note.
    """
    from rasterfield.coastlines import CoastlineError
    from rasterfield.pipeline import size_grid
    from rasterfield.rasterize import land_mask

    t0 = time.perf_counter()
    _reset_peak()
    config, tile = task.config, task.tile
    grid = grid_of(config.grid)
    where = (f"tile {task.index} (rows {tile.row0}:{tile.row1}, columns {tile.col0}:{tile.col1};"
             f" bounds {[round(b, 6) for b in grid.window(tile).bounds]})")
    try:
        # the tile, its gradation halo, and one row south and column east for size.pos
        grown = (tile.grown(task.halo) | Box(tile.row0, tile.row1 + 1, tile.col0,
                                             tile.col1 + 1)) & grid.box
        inputs = prepare_tile(config, grid, grown)
        inner = grown.slices(tile)
        fields = []

        def sink(result):
            f, s = result.criterion[inner], result.size[inner]
            fields.append({"name": result.config.name,
                           "criterion": f.copy() if layout.CRITERIA_DIR in task.outputs else None,
                           "size": s.copy() if layout.FIELDS_DIR in task.outputs else None,
                           "size_min": float(s.min()), "size_max": float(s.max()),
                           "criterion_min": float(f.min()), "sample": _sample(s, tile, task),
                           "work_cells": result.info["work_cells"]})

        sg = size_grid(config, sink=sink, inputs=inputs)
        land = None
        if inputs.coastlines is not None:
            land = land_mask(inputs.coastlines, inputs.grid)[inner]
        pos = None
        if layout.SIZE_POS in task.outputs:
            from rasterfield.io.pos import tile_quads

            pos_part = grown.slices(Box(tile.row0, min(tile.row1 + 1, grid.ny), tile.col0,
                                        min(tile.col1 + 1, grid.nx)))
            pos = tile_quads(sg.size[pos_part], grid, tile, task.pos_tolerance)
        size = sg.size[inner].copy()
    except (ConfigError, GridError, CoastlineError, ValueError, OSError) as exc:
        raise TileError(f"{where}: {exc}") from exc
    except Exception as exc:
        exc.add_note(where)
        raise
    plot = None
    if task.plot_step:
        from skimage.measure import block_reduce

        plot = block_reduce(size, (task.plot_step,) * 2, np.min, cval=np.inf)
    return {"index": task.index, "tile": tile, "size": size, "land": land, "fields": fields,
            "pos": pos, "sample": _sample(size, tile, task), "plot": plot,
            "cells": grown.size, "work_cells": sg.work_cells["total"],
            "seconds": time.perf_counter() - t0, "peak_bytes": _peak()}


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
          pos_tolerance: float = 0.01, plot: bool = True) -> dict:
    """:func:`rasterfield.pipeline.build` tile by tile on a dask.distributed cluster: ``client``,
    or a LocalCluster of ``workers`` processes (:func:`write_tiled_build`), with the same
    outputs and the same one-step commit."""
    from rasterfield.transaction import writing

    with writing(out_dir, owns=layout.is_build_output) as stage:
        return write_tiled_build(config, stage, tiles, client=client, workers=workers,
                                 pos_tolerance=pos_tolerance, plot=plot)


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
        Write only these of :data:`OUTPUTS` (file names, ``"fields"``, ``"criteria"``), when
        the disk or the time is the limit; default all (``plot`` still decides size.png). The
        manifest lists what was written; a build without size.pos, size.structured or the
        criteria is not one ``mesh`` reuses.

    Returns the report written to ``build.json``: the one-process report's keys, with
    ``tiles`` (side, count, halo for gradation and stencils, per-tile seconds and peak memory: largest and
    median) and ``workers``. The field summaries leave out the criteria's own notes and the
    windows (they are per tile).

    Raises TileError (naming the tile's bounds) when a tile fails, after cancelling the rest.
    """
    from distributed import Client, LocalCluster, as_completed

    log.warning("%s", NOT_IN_TILES)

    from rasterfield.progress import progress
    from rasterfield.sizefield import floor_of
    from rasterfield.transaction import manifest

    folder = Path(folder)
    t_start = time.perf_counter()
    outputs = frozenset(OUTPUTS if outputs is None else outputs)
    unknown = sorted(outputs - set(OUTPUTS))
    if unknown:
        raise ValueError(f"outputs {unknown}: not build outputs; choose from {list(OUTPUTS)}")
    plot = plot and layout.SIZE_PNG in outputs
    timings = Timings()
    grid = grid_of(config.grid)
    boxes = tile_boxes(grid, tiles)
    with timings.stage("read coastlines"):
        coast, sets, skipped, halo = read_inputs(config, grid)  # fail early, before a cluster
    g_halo = gradation_halo(config, grid) + stencil_halo(config, grid)
    sample_step = max(1, math.ceil(math.sqrt(grid.size / _SAMPLE_CELLS)))
    plot_step = max(1, math.ceil(max(grid.shape) / 1500)) if plot else 0
    plot_note = None
    if plot and tiles % plot_step:
        plot_note = (f"size.png left out: the tile side {tiles} is not a multiple of the "
                     f"{plot_step}-cell blocks it shows")
        log.warning("%s", plot_note)
        plot, plot_step = False, 0
    land = coast is not None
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
        with ExitStack() as files:
            with timings.stage("open outputs"):
                out = _open_outputs(files, folder, config, grid, outputs, land)
            tasks = [TileTask(config, i, b, g_halo, pos_tolerance, sample_step, plot_step,
                              outputs) for i, b in enumerate(boxes)]
            run = uuid.uuid4().hex[:12]  # keys of their own: no result of another build
            futures = client.map(compute_tile, tasks, pure=False,
                                 key=[f"rasterfield-tile-{i}-{run}" for i in range(len(tasks))])
            stats = _Stats(config, grid, plot_step)
            with timings.stage("tiles"), progress(len(tasks), "tiles", unit="tiles") as bar:
                try:
                    for future in as_completed(futures):
                        r = future.result()
                        future.release()
                        _write_tile(out, r)
                        stats.add(r)
                        bar.update(1)
                except BaseException:
                    client.cancel(futures)
                    raise
            del futures
            with timings.stage("overviews, close outputs"):
                files.close()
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
        "coastlines": {"kept": len(coast) if coast else 0,
                       "invalid_polygons": coast.invalid if coast else 0,
                       "skipped": skipped,
                       "sets": {k: int(v.size) for k, v in sets.items()}},
        "pos": ({"cells": out["pos"].count, "grid_cells": grid.size,
                 "max_rel_error": out["pos"].max_rel_error,
                 "bytes": (folder / layout.SIZE_POS).stat().st_size,
                 "tolerance": pos_tolerance, "quadtrees": "one per tile, none crossing a seam"}
                if "pos" in out else None),
        "tiles": {"side": int(tiles), "count": len(boxes), "halo_cells": g_halo,
                  "computed_cells": stats.computed_cells,
                  "seconds": _largest_median(stats.seconds),
                  "peak_memory_bytes": _largest_median(stats.peaks)},
        "workers": n_workers,
        "outputs": sorted(outputs),
        "left_out": [n for n in (plot_note, NOT_IN_TILES) if n],
        "timings_s": timings.stages,
        "peak_memory_after_stage_bytes": timings.peaks,
        "total_s": time.perf_counter() - t_start,
        "peak_memory_bytes": peak_memory(),
    }
    report["peak_memory_bytes_per_cell"] = report["peak_memory_bytes"] / grid.size
    written = [f for f in layout.build_files(config, plot) if f != layout.BUILD_JSON
               and (f in outputs or f.split("/")[0] in outputs)]
    report["manifest"] = manifest(folder, written)
    (folder / layout.BUILD_JSON).write_text(json.dumps(report, indent=2))
    return report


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
