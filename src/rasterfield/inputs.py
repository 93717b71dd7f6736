"""What every field is computed from: the grid, its halo, the coastlines in reach and the sets.

Shared by the raster pipeline (:mod:`rasterfield.pipeline`), the exact evaluator
(:mod:`rasterfield.exact`) and meshing, so none of them imports another to read its inputs.
Coastlines outside the grid still shape distances inside it, so they are kept within a halo:
the largest reach of any field (f_max for proximity, w_max = n f_max for strait and group
fields), beyond which every criterion saturates.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import shapely

from rasterfield import criteria
from rasterfield.coastlines import (Coastlines, outside_message, read_coastlines,
                                    read_gshhs_coastlines)
from rasterfield.config import Config, ConfigError
from rasterfield.grid import Grid, check_memory, scale_factor, stereographic_crs
from rasterfield.timing import Timings

log = logging.getLogger(__name__)

# Estimated peak bytes per cell of the padded grid while a field is computed (measured by
# benchmarks/bench_build.py); used to refuse a grid before anything is allocated.
BYTES_PER_CELL = 32


@dataclass
class Inputs:
    """Everything the fields are computed from."""

    config: Config
    grid: Grid
    work: Grid
    halo: int
    coastlines: Coastlines | None
    sets: dict
    skipped: dict


def prepare(config: Config, timings: Timings | None = None) -> Inputs:
    """Grid, halo, coastlines and sets of a config, checked before any grid is allocated.

    Raises ConfigError for sets that name ids not in the file or that come out empty, and
    GridError for a bad grid or one too large for the available memory.
    """
    timings = timings or Timings()
    g = config.grid
    grid = grid_of(g)
    reach = max(f.cutoff for f in config.fields) if g.halo is None else g.halo
    if config.coastlines is None:
        reach = 0.0
    k = scale_factor(grid)
    if k is not None:
        reach *= float(max(k[0, 0], k[-1, 0], k[0, -1], k[-1, -1]))  # true -> projected
    halo = math.ceil(reach / grid.resolution) + 1 if reach > 0 else 0
    work = grid.padded(halo)
    check_memory(work.size, BYTES_PER_CELL,
                 f"grid {grid.ny} x {grid.nx} with a halo of {halo} cells "
                 f"({halo * grid.resolution:g} CRS units; set [grid] halo to limit it)")
    coast, sets, skipped = None, {}, {}
    if config.coastlines is not None:
        c = config.coastlines
        with timings.stage("read coastlines"):
            if c.gshhs:
                box = c.box or lonlat_envelope(work)
                coast = read_gshhs_coastlines(c.gshhs, box, grid.crs, c.levels)
            else:
                coast = read_coastlines(c.path, grid.crs, id_field=c.id, crs=c.crs,
                                        layer=c.layer)
        sets = {name: _resolve_set(config, coast, s) for name, s in config.sets.items()}
        coast, sets, skipped = _drop_outside(coast, sets, work, config)
        log.info("%d coastlines in reach of the grid; skipped: %s", len(coast),
                 skipped or "none")
        for fc in config.fields:
            criteria.of(fc).validate(fc, sets, coast.ids)
    return Inputs(config, grid, work, halo, coast, sets, skipped)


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


def _resolve_set(config, coast, s) -> np.ndarray:
    where = f"{config.path}: [sets.{s.name}]"
    if s.ids is not None:
        try:
            return coast.index(s.ids)
        except KeyError as exc:
            missing = exc.args[0]
            raise ConfigError(f"{where}: ids not in {coast.source}: {missing[:10]}"
                              f"{' ...' if len(missing) > 10 else ''}") from None
    found = coast.within(s.within)
    if not found.size:
        raise ConfigError(f"{where}: no coastline intersects within = {list(s.within)}")
    return found


def _drop_outside(coast, sets, work, config):
    """Keep the coastlines that reach the padded grid (or whose land does: a polygon holding the
    whole grid has no coastline in reach but is still land to mesh around); renumber the sets;
    count the rest."""
    box = shapely.box(*work.bounds)
    reach = np.flatnonzero(shapely.intersects(coast.lines, box)
                           | shapely.intersects(coast.land, box))
    if not reach.size:
        # every coastline field would be a constant: refuse rather than build it
        raise ConfigError(f"{config.path}: " + outside_message(coast, work.bounds, work.crs))
    skipped = dict(coast.skipped)
    n_out = len(coast) - reach.size
    if n_out:
        skipped["outside the grid and its halo"] = n_out
        log.warning("%s: %d coastline(s) lie outside the grid and its halo and are skipped",
                    coast.source, n_out)
    new_pos = np.full(len(coast), -1, np.int64)
    new_pos[reach] = np.arange(reach.size)
    kept = {}
    for name, pos in sets.items():
        kept[name] = new_pos[pos][new_pos[pos] >= 0]
        if not kept[name].size:
            raise ConfigError(f"{config.path}: " + outside_message(
                coast.subset(pos), work.bounds, work.crs,
                f"[sets.{name}]: all of its {pos.size} coastline(s)"))
    return coast.subset(reach), kept, skipped
