"""The raster pipeline: inputs -> rasters -> distances -> criteria -> ramps -> min -> outputs.

Each field is computed on its own window (:func:`rasterfield.inputs.plan_windows`: the cells
where it can act and the sources that can decide them) and placed onto the output grid, f_max
elsewhere; each criterion module (:mod:`rasterfield.criteria`) computes its own field from a
:class:`FieldWork`, which :class:`Work` hands it.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rasterfield import criteria, layout
from rasterfield.config import Config, FieldConfig
from rasterfield.grid import Box, Grid
from rasterfield.inputs import Inputs, prepare
from rasterfield.sizefield import final_size, floor_of, gradation, ramp
from rasterfield.timing import Timings, peak_memory

log = logging.getLogger(__name__)


class Work:
    """What the fields of one build share: the inputs, the distance to all coastlines (computed
    once, on :attr:`Inputs.all_array`, when a field first reads it) and the depth; hands each
    field its window (:meth:`window`).
    """

    def __init__(self, inputs: Inputs, timings: Timings):
        self.inputs = inputs
        self.out = inputs.grid
        self._timings = timings
        self._d_all = None
        self._depth = None
        self._sources = None

    def sources(self):
        """The source cells of every coastline (:class:`rasterfield._burn.Sources`), found
        once, in the output grid's frame, within the padded grid."""
        if self._sources is None:
            from rasterfield._burn import Sources

            h, grid = self.inputs.halo, self.out
            with self._timings.stage("source cells"):
                self._sources = Sources(self.inputs.source_lines, grid,
                                        Box(-h, grid.ny + h, -h, grid.nx + h))
        return self._sources

    def window(self, fc: FieldConfig) -> "FieldWork":
        """What field ``fc`` is computed from: its window of the grid."""
        return FieldWork(self, fc, self.inputs.windows[fc.name])

    def distance_to_all(self) -> tuple[np.ndarray, Box]:
        """Distance (float32, true lengths) to all coastlines on the box ``Inputs.all_array``
        of the output grid's cells, and that box (shared: do not modify)."""
        from rasterfield import distance

        box = self.inputs.all_array
        if self._d_all is None:
            sources = self.sources()
            with self._timings.stage("distance (all coastlines)"):
                self._d_all = distance.distance(sources.mask(box), self.out.window(box))
        return self._d_all, box

    @property
    def all_cells(self) -> int:
        """Cells the distance to all coastlines was computed on (0 when no field read it)."""
        return 0 if self._d_all is None else self._d_all.size

    def depth(self):
        """The DEM on the output grid and its report (bathymetry criteria need no halo: they
        see no coastline), read once."""
        if self._depth is None:
            from rasterfield.bathymetry import depth_of

            self._depth = depth_of(self.inputs.config, self.out)
        return self._depth


class FieldWork:
    """One field's window: what its criterion computes it from.

    ``grid`` is the array the field's transforms run on (its box of the output grid and the
    cells holding the sources that can decide a value there); ``box`` the output-grid cells
    where the field can differ from f_max; ``out`` the output grid. Masks and distances are
    computed when asked and not kept.
    """

    def __init__(self, work: Work, fc: FieldConfig, window):
        self._work = work
        self.fc = fc
        self.window = window
        self.out = work.out
        self.box = window.box
        self.grid = work.out.window(window.array)
        self._rasterised = False  # whether the field ran transforms of its own

    def lines(self, set_name: str | None = None) -> np.ndarray:
        """The coastlines of a set (all of them for None), shapely lines in the grid CRS."""
        inputs = self._work.inputs
        lines = inputs.coastlines.lines
        return lines if set_name is None else inputs.source_lines[inputs.members[set_name]]

    def mask(self, set_name: str | None = None) -> np.ndarray:
        """Source cells of a set (all coastlines for None) on the window's grid (bool): the
        cells the coastlines touch (:mod:`rasterfield._burn`), the same in every window."""
        members = None if set_name is None else self._work.inputs.members[set_name]
        self._rasterised = True
        return self._work.sources().mask(self.window.array, members)

    def labels(self, set_name: str):
        """The coastlines of a set as a label raster on the window's grid
        (:meth:`rasterfield._burn.Sources.labels`): ``(labels, shared_index, shared_label)``,
        coastline k of the set labelled k + 1."""
        self._rasterised = True
        return self._work.sources().labels(self.window.array,
                                           self._work.inputs.members[set_name])

    def distance(self, set_name: str | None = None) -> np.ndarray:
        """Distance (float32, true lengths) on the window's grid to the coastlines of a set, or
        to all coastlines for None (a view of the shared grid: do not modify; exact on the box,
        where it is needed, only)."""
        from rasterfield import distance

        if set_name is not None:
            return distance.distance(self.mask(set_name), self.grid)
        d_all, box = self._work.distance_to_all()
        return d_all[box.slices(self.window.array)]

    def crop(self, a: np.ndarray) -> np.ndarray:
        """A window-grid array placed onto the output grid: its box, f_max of the field
        elsewhere (where nothing can change it). float32, a new array."""
        f = np.full(self.out.shape, np.float32(self.fc.f_max), np.float32)
        f[self.out.box.slices(self.box)] = a[self.window.array.slices(self.box)]
        return f

    def depth(self):
        """The DEM on the output grid and its report (:meth:`Work.depth`)."""
        return self._work.depth()

    def report(self) -> dict:
        """The field's window and work cells (those of the transforms it ran itself; a field
        that only reads the shared distance to all coastlines has none), for ``build.json``."""
        w = self.window
        if w.box.empty:
            return {"window": None, "work_cells": 0}
        return {"window": {"bounds": list(self.out.window(w.box).bounds), "cells": w.box.size},
                "work_cells": w.array.size if self._rasterised else 0,
                "work_bounds": list(self.grid.bounds)}


@dataclass
class FieldResult:
    """One field on the output grid: its criterion f and its size, as true lengths (CRS units;
    on a stereographic grid, metres on the sphere, see :func:`rasterfield.grid.scale_factor`),
    what its criterion reported and the wall time it took (s)."""

    config: FieldConfig
    criterion: np.ndarray
    size: np.ndarray
    info: dict
    seconds: float = 0.0


def iter_fields(inputs: Inputs, timings: Timings | None = None, work: Work | None = None,
                only=None):
    """Compute the fields one after the other (those named in ``only``, all for None),
    yielding a :class:`FieldResult` for each.

    Each field is computed on its window (:func:`rasterfield.inputs.plan_windows`) and is
    f_max elsewhere. Only one field's grids are alive at a time (plus the distance to all
    coastlines, which the coastline fields share, in ``work``), which keeps peak memory per
    cell constant in the number of fields.
    """
    from rasterfield.progress import progress

    timings = timings or Timings()
    work = work or Work(inputs, timings)
    fields = [fc for fc in inputs.config.fields if only is None or fc.name in only]
    with progress(len(fields), "size fields", unit="fields") as bar:
        yield from _fields(inputs, fields, timings, work, bar)


def _fields(inputs, fields, timings, work, bar):
    for fc in fields:
        t0 = time.perf_counter()
        with timings.stage(f"field {fc.name!r} ({fc.criterion})"):
            window = work.window(fc)
            if window.box.empty:
                log.info("field %r: no coastline of its sets within its reach of the grid; "
                         "f = f_max everywhere", fc.name)
                f, info = np.full(inputs.grid.shape, np.float32(fc.f_max), np.float32), {}
            else:
                f, info = criteria.of(fc).raster(fc, window)
            info = {**info, **window.report()}
            size = ramp(f, fc.f_min, fc.f_max, fc.size_min, fc.size_max)
        bar.update()
        yield FieldResult(fc, f, size, info, time.perf_counter() - t0)
        del f, size  # before the next field allocates its own


@dataclass
class SizeGrid:
    """The final size field on the output grid, in grid CRS units (what gmsh reads; on a
    stereographic grid the true size times the scale factor), and what was computed on the way.

    ``windows``: the nested refinement windows (:class:`rasterfield.nesting.Window`, coarsest
    level first), each with its own finer size grid; empty when nothing was under-resolved or
    nesting is off (``[grid] finest = resolution``)."""

    grid: Grid
    size: np.ndarray
    floor: float
    fields: list
    inputs: Inputs
    timings: Timings
    work_cells: dict
    windows: list = field(default_factory=list)
    finest: float = 0.0


def size_grid(config: Config, keep_fields: bool = False, sink=None, inputs=None,
              timings=None, nest: bool = True) -> SizeGrid:
    """The minimum over all fields of their ramped sizes, floored at ``[size] floor``, and the
    nested refinement windows where the grid under-resolves a field
    (:func:`rasterfield.nesting.refine`; not with ``nest=False``).

    ``sink(FieldResult)`` is called with each field of the base grid as it is computed (the
    build writes its GeoTIFFs there); with ``keep_fields`` the results are kept in
    ``SizeGrid.fields``, else a summary dict of each. ``inputs`` (from :func:`prepare`) saves
    reading the coastlines again.
    """
    from rasterfield import nesting

    timings = timings or Timings()
    inputs = inputs or prepare(config, timings)
    floor = floor_of(config, inputs.grid)
    nest = nest and nesting.nests(config, inputs.grid)
    # with nesting, the gradation is applied across the levels once they are all known
    level = level_size(inputs, timings, floor, sink=sink, keep_fields=keep_fields,
                       grade=not nest)
    return _with_windows(config, inputs, timings, level, floor, nest)


def _with_windows(config: Config, inputs: Inputs, timings: Timings, level: "LevelSize",
                  floor: float, nest: bool) -> SizeGrid:
    """The size grid of a computed base level and, with ``nest``, its nested refinement
    windows (graded across the levels)."""
    from rasterfield import nesting

    finest = nesting.finest_of(config, inputs.grid)
    windows = (nesting.refine(inputs, level.under_resolved, level.active, timings, finest,
                              level_size) if nest else [])
    if nest and config.size.gradation:
        with timings.stage("gradation"):
            nesting.grade(level.size, inputs.grid, windows, config.size.gradation)
    work_cells = _work_cells(level.field_cells, level.work)
    if windows:
        # "total" and "largest" stay the base grid's; the windows' are counted apart
        work_cells = {**work_cells, "nested_windows": {
            "total": sum(w.work_cells for w in windows),
            "largest": max(w.largest for w in windows)}}
    return SizeGrid(inputs.grid, level.size, floor, level.fields, inputs, timings, work_cells,
                    windows, finest)


@dataclass
class LevelSize:
    """The size grid of one level (the base grid or a nested window) and what came with it:
    the field results or summaries, the cells each field's transforms ran on, the shared
    :class:`Work`, and the cells a finer level should refine
    (:func:`rasterfield.nesting.under_resolved`; bool, the grid's shape)."""

    size: np.ndarray
    fields: list
    field_cells: dict
    work: Work
    under_resolved: np.ndarray
    active: dict


def level_size(inputs: Inputs, timings: Timings, floor: float, sink=None,
               keep_fields: bool = False, only=None, grade: bool = True) -> LevelSize:
    """The minimum over the fields of their ramped sizes on ``inputs.grid``, floored at
    ``floor`` (true length) and, with ``grade``, graded by ``[size] gradation`` on that grid
    alone, in grid CRS units; see :func:`size_grid`. ``only``: the names of the fields to compute (None: all);
    the others are taken as saturated (size_max) here. ``LevelSize.active`` holds, per field,
    where it is not saturated (:func:`rasterfield.nesting.active_blocks`)."""
    from rasterfield.nesting import active_blocks, under_resolved

    config = inputs.config
    grid = inputs.grid
    size = np.full(grid.shape, np.inf, np.float32)
    flag = np.zeros(grid.shape, bool)
    summaries = []
    work = Work(inputs, timings)
    field_cells = {}
    active = {}
    for result in iter_fields(inputs, timings, work, only):
        field_cells[result.config.name] = result.info["work_cells"]
        np.minimum(size, result.size, out=size)
        flag |= under_resolved(result, grid.resolution)
        active[result.config.name] = active_blocks(result)
        summaries.append(result if keep_fields else _summary(result))
        if sink is not None:
            sink(result)
        del result
    for fc in config.fields:
        if fc.name not in active:  # not computed: saturated here
            np.minimum(size, np.float32(fc.size_max), out=size)
    final_size(size, floor, grid)
    if config.size.gradation and grade:
        with timings.stage("gradation"):
            gradation(size, grid.resolution, config.size.gradation)
    return LevelSize(size, summaries, field_cells, work, flag, active)


def _work_cells(field_cells: dict, work: Work) -> dict:
    """Cells the transforms ran on: per field, for the distance to all coastlines, in total
    and the largest single array."""
    all_box = work.inputs.all_array
    return {"fields": field_cells,
            "distance_to_all": {"cells": work.all_cells,
                                **({"bounds": list(work.out.window(all_box).bounds)}
                                   if work.all_cells else {})},
            "total": sum(field_cells.values()) + work.all_cells,
            "largest": max([*field_cells.values(), work.all_cells])}


def _summary(result: FieldResult) -> dict:
    fc = result.config
    sample = _sample(result.size)
    return {"name": fc.name, "criterion": fc.criterion,
            "ramp": {k: getattr(fc, k) for k in ("f_min", "f_max", "size_min", "size_max")},
            **({"n": fc.n} if fc.n is not None else {}),
            "size_min": float(result.size.min()), "size_median": float(np.median(sample)),
            "size_max": float(result.size.max()),
            "criterion_min": float(np.min(result.criterion)), **result.info}


def _sample(a: np.ndarray, most: int = 4_000_000) -> np.ndarray:
    step = max(1, math.ceil(math.sqrt(a.size / most)))
    return a[::step, ::step]


def build(config: Config, out_dir, pos_tolerance: float = 0.01, plot: bool = True,
          outputs=None) -> dict:
    """Compute the size field of ``config`` and write its outputs into ``out_dir``.

    Outputs (:func:`rasterfield.layout.build_files`): ``outputs`` (names of
    :data:`rasterfield.layout.OUTPUTS`; default :data:`rasterfield.layout.DEFAULT_OUTPUTS`:
    ``size.tif``, ``criteria/<name>.tif``, ``size.pos`` (adaptive binary view),
    ``size.structured``, ``size.png``; ``fields/<name>.tif`` on request), size.png only with
    ``plot``, and ``build.json``. They are committed as one step
    (:func:`rasterfield.transaction.writing`): a reader sees the previous complete build or this
    one, the outputs of the previous build that this one does not write (and the mesh and
    compare files that depended on it) are removed, files rasterfield did not write stay, and a
    failed or killed build leaves the folder as it was. (Tiled builds:
    :func:`rasterfield.tiles.build`.)

    Returns the report that is written to ``build.json``.
    """
    from rasterfield.transaction import writing

    outputs = layout.outputs_of(outputs, plot)  # refused before any work
    with writing(out_dir, owns=layout.is_build_output) as stage:
        return write_build(config, stage, pos_tolerance, outputs=outputs)


ISLAND_PASSES = 4
"""Size grids computed at most to settle which islands the mesh drops (see
:func:`settled_size_grid`)."""
ISLANDS_DROPPED = "island too small for the mesh ([mesh] min_island_area)"


def settled_size_grid(config: Config, inputs: Inputs, timings: Timings, sink=None):
    """The size grid computed without the islands the mesher would drop for their size, so the
    field is not refined around islands the mesh does not have.

    Which islands are too small depends on the sizes, which depend on the islands kept:
    the size grid is computed, the islands too small for it
    (:func:`rasterfield.geometry.too_small_islands`) are dropped, and it is computed again,
    until none is dropped or after :data:`ISLAND_PASSES` grids. Coastlines named in a set are
    never dropped (the mesher may still drop them, and says so). Dropping islands only makes
    sizes larger, so the islands dropped only grow and this settles. Returns the size grid,
    the inputs it was computed from and a report (``dropped``: ids, ``passes``, ``settled``).
    """
    from rasterfield.geometry import too_small_islands
    from rasterfield.inputs import named, without
    from rasterfield.nesting import nests

    dropped, passes = [], 0
    bounds = config.mesh.bounds or inputs.grid.bounds
    floor = floor_of(config, inputs.grid)
    nest = nests(config, inputs.grid)
    while True:
        # the base level settles the islands; nested windows follow once, on the islands kept
        level = level_size(inputs, timings, floor, sink=sink, grade=not nest)
        passes += 1
        size = level.size
        if nest and config.size.gradation:
            # the islands are judged by the base level graded on its own, as without nesting
            size = gradation(size.copy(), inputs.grid.resolution, config.size.gradation)
        small = too_small_islands(inputs.coastlines, size, inputs.grid, bounds,
                                  config.mesh.min_island_area)
        # coastlines named in a set are kept: a field was asked for them
        small = np.setdiff1d(small, named(inputs.sets))
        if not small.size or passes == ISLAND_PASSES:
            break
        dropped += [inputs.coastlines.ids[k] for k in small]
        log.info("%d island(s) too small for the size field are dropped; computing the size "
                 "grid again without them", small.size)
        inputs = without(inputs, small, ISLANDS_DROPPED)
    result = _with_windows(config, inputs, timings, level, floor, nest)
    return result, inputs, {"dropped": len(dropped), "dropped_ids": dropped, "passes": passes,
                            "settled": not small.size,
                            "still_too_small": [inputs.coastlines.ids[k] for k in small]}


def write_build(config: Config, folder: Path, pos_tolerance: float = 0.01,
                plot: bool = True, outputs=None, drawer=None) -> dict:
    """Compute the size field and write the build's outputs (:func:`rasterfield.layout.
    outputs_of` of ``outputs`` and ``plot``) into ``folder`` (a staging folder: no transaction
    here), ``build.json`` last with the manifest of the others.

    ``drawer``: where size.png is drawn after this returns (``drawer.submit(stage, fn, path,
    *args, **kwargs)``: ``rasterfield mesh`` draws it in its drawing process,
    :class:`rasterfield._drawer.Drawer`, while gmsh meshes); build.json is then written
    without size.png's manifest entry, which the caller adds with :func:`record_files` once
    size.png is drawn."""
    from rasterfield import nesting
    from rasterfield.io.geotiff import write_geotiff
    from rasterfield.io.pos import write_pos
    from rasterfield.io.structured import write_structured
    from rasterfield.rasterize import land_mask
    from rasterfield.transaction import manifest

    folder = Path(folder)
    outputs = layout.outputs_of(outputs, plot)
    t_start = time.perf_counter()
    timings = Timings()
    inputs = prepare(config, timings)
    grid = inputs.grid
    # land is masked in the GeoTIFFs (values kept: gmsh interpolates across the coast)
    land = land_mask(inputs.coastlines, grid) if inputs.coastlines is not None else None
    with _Beside(timings) as beside:
        def sink(result: FieldResult):
            # the criterion beside, the size here: the field's grids are not held any longer
            name = result.config.name
            if layout.CRITERIA_DIR in outputs:
                beside.submit(f"write criterion {name!r}", write_geotiff,
                              folder / layout.criterion_tif(name), result.criterion, grid,
                              f"criterion {result.config.criterion}", land=land)
            if layout.FIELDS_DIR in outputs:
                with timings.stage(f"write field {name!r}"):
                    write_geotiff(folder / layout.field_tif(name), result.size, grid, "size",
                                  land=land)
            beside.wait()

        result, inputs, islands = settled_size_grid(config, inputs, timings, sink)
        size = result.size
        if layout.SIZE_PNG in outputs:
            from rasterfield.plot import plot_size

            (drawer or beside).submit("write size.png", plot_size, folder / layout.SIZE_PNG,
                                      size, grid, inputs.coastlines,
                                      title=f"size field of {config.path.name}")
        if layout.SIZE_TIF in outputs:
            with timings.stage("write size.tif"):
                write_geotiff(folder / layout.SIZE_TIF, size, grid, "size", land=land)
        if layout.SIZE_STRUCTURED in outputs:
            with timings.stage("write size.structured"):
                write_structured(folder / layout.SIZE_STRUCTURED, size, grid)
        windows = result.windows
        window_files = []
        for k, w in enumerate(windows if layout.SIZE_TIF in outputs else []):
            window_files.append(layout.window_tif(w.level, k))
            with timings.stage("write nested windows"):
                write_geotiff(folder / window_files[-1], w.size, w.grid,
                              f"size (level {w.level})")
                if layout.SIZE_STRUCTURED in outputs:
                    window_files.append(layout.window_structured(w.level, k))
                    write_structured(folder / window_files[-1], w.size, w.grid)
                for name, crit in w.criteria.items():
                    window_files.append(layout.window_criterion_tif(w.level, k, name))
                    write_geotiff(folder / window_files[-1], crit, w.grid,
                                  f"criterion of {name} (level {w.level})")
        pos = None
        if layout.SIZE_POS in outputs:
            with timings.stage("write size.pos"):
                if windows:
                    from rasterfield.io.pos import write_nested_pos

                    pos = write_nested_pos(folder / layout.SIZE_POS,
                                           _pos_levels(size, grid, windows),
                                           tolerance=pos_tolerance)
                else:
                    pos = write_pos(folder / layout.SIZE_POS, size, grid,
                                    tolerance=pos_tolerance)
    report = {
        "config": str(config.path),
        "fingerprint": config.fingerprint(),
        "grid": grid.to_dict(),
        "halo_cells": inputs.halo,
        "cells": grid.size,
        "work_cells": result.work_cells["total"],
        "work_cells_detail": result.work_cells,
        "floor": result.floor,
        "size": {"min": float(size.min()), "median": float(np.median(_sample(size))),
                 "max": float(size.max())},
        "fields": result.fields,
        "islands": islands,
        "coastlines": {"kept": len(inputs.coastlines) if inputs.coastlines else 0,
                       "invalid_polygons": inputs.coastlines.invalid if inputs.coastlines else 0,
                       "skipped": inputs.skipped,
                       "sets": {k: int(v.size) for k, v in inputs.sets.items()}},
        "nesting": nesting.report(windows, result.finest),
        "pos": pos,
        "timings_s": timings.stages,
        "stages_beside": beside.names,
        "peak_memory_after_stage_bytes": timings.peaks,
        "total_s": time.perf_counter() - t_start,
        "peak_memory_bytes": peak_memory(),
    }
    report["peak_memory_bytes_per_cell"] = report["peak_memory_bytes"] / grid.size
    report["outputs"] = sorted(outputs)
    if layout.SIZE_TIF not in outputs:  # the windows' GeoTIFFs come with size.tif
        for w in report["nesting"]["windows"]:
            del w["size"], w["criteria"]
    later = {layout.BUILD_JSON} | ({layout.SIZE_PNG} if drawer is not None else set())
    written = [f for f in layout.build_files(config, outputs) if f not in later]
    written += window_files
    report["manifest"] = manifest(folder, written)
    (folder / layout.BUILD_JSON).write_text(json.dumps(report, indent=2))
    return report


def record_files(folder: Path, relpaths) -> None:
    """Add files written after build.json (size.png drawn by a :func:`write_build` ``drawer``)
    to its manifest, so that the build in ``folder`` (a staging folder) is complete."""
    from rasterfield.transaction import manifest

    path = Path(folder) / layout.BUILD_JSON
    report = json.loads(path.read_text())
    report["manifest"].update(manifest(folder, relpaths))
    path.write_text(json.dumps(report, indent=2))


class _Beside:
    """Writers run on one thread beside the main one, each job a stage of ``timings`` (so
    stage times overlap; ``names`` lists the stages that ran here). GDAL compresses and writes
    with the GIL released, so on two cores a field's two GeoTIFFs are written at once, and
    size.png is drawn while the size grid's own files are written. Nothing is held for the
    writer longer than the main thread holds it: the build waits for a field's criterion
    before the next field, so peak memory is that of writing one file after the other.

    At most one job waits: :meth:`submit` first waits for the one before, and raises its
    error. Leaving the block waits for the last job; after an error in the block it waits too,
    so that nothing writes into a folder the caller is about to discard, and the block's error
    is the one raised."""

    def __init__(self, timings: Timings):
        from concurrent.futures import ThreadPoolExecutor

        self._timings = timings
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="rasterfield-writer")
        self._pending = None
        self.names: list[str] = []

    def submit(self, stage: str, fn, *args, **kwargs) -> None:
        self.wait()
        self.names.append(stage)
        self._pending = self._pool.submit(self._run, stage, fn, args, kwargs)

    def _run(self, stage, fn, args, kwargs):
        with self._timings.stage(stage):
            fn(*args, **kwargs)

    def wait(self) -> None:
        pending, self._pending = self._pending, None
        if pending is not None:
            pending.result()

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        try:
            if kind is None:
                self.wait()
            elif self._pending is not None:
                self._pending.exception()  # wait; the block's own error wins
        finally:
            self._pool.shutdown(wait=True)
        return False


def _pos_levels(size: np.ndarray, grid: Grid, windows: list) -> list:
    """The levels of :func:`rasterfield.io.pos.write_nested_pos`: the base grid and every
    window, each with the bounds of the windows directly inside it."""
    from rasterfield.nesting import children

    levels = [(size, grid, [c.grid.bounds for c in children(windows, None)])]
    for k, w in enumerate(windows):
        levels.append((w.size, w.grid, [c.grid.bounds for c in children(windows, k)]))
    return levels
