"""A commented starter config for a coastline file (``rasterfield init COASTFILE --out CONFIG``).

The config builds as written: a grid over the file's extent in a projected CRS chosen for it
(the UTM zone of its centre, or the project's stereographic projection for boxes too wide for one
zone or too close to a pole), about 1000 cells on the long side, and one proximity field. Strait
and island-group fields follow commented out, naming real coastlines of the file (the largest
ones), so that removing the leading ``# `` of their lines gives a config that builds too. Every
comment explains the key on its line.
"""

from __future__ import annotations

import functools
import json
import math
import os
from pathlib import Path

import numpy as np
import shapely
from pyproj import CRS
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info

from rasterfield.coastlines import CoastlineError, read_coastlines, vector_info
from rasterfield.io._atomic import atomic_path

TARGET_CELLS = 1000  # cells on the long side of the grid when no resolution is given
MAX_UTM_WIDTH = 6.0  # degrees of longitude: one UTM zone; wider boxes get a stereographic grid
MAX_UTM_LAT = 80.0  # UTM is defined up to 84 N / 80 S; the polar caps get a stereographic grid


def write_starter_config(coast_path, out_path, resolution=None, *, force=False,
                         layer=None) -> Path:
    """Write a commented TOML config for a coastline file that builds as written.

    Parameters
    ----------
    coast_path : str or Path
        Any vector file OGR reads (GeoJSON, Shapefile, GeoPackage, ...) with a CRS.
    out_path : str or Path
        The config to write; ``[coastlines] path`` is written relative to its folder.
    resolution : float, optional
        Cell size in the chosen CRS's units (m); default: a round number giving about
        :data:`TARGET_CELLS` cells on the long side of the file's extent.
    force : bool
        Overwrite ``out_path`` if it exists (refused otherwise).
    layer : str, optional
        Layer of a multi-layer file.

    Returns
    -------
    Path
        ``out_path``, written under a temporary name and renamed.

    Raises
    ------
    FileExistsError
        ``out_path`` exists and ``force`` is false.
    rasterfield.coastlines.CoastlineError
        The file is missing, unreadable, without a CRS, or holds no line or polygon.
    ValueError
        ``resolution`` is not a positive number.
    """
    coast_path, out_path = Path(coast_path), Path(out_path)
    if out_path.exists() and not force:
        raise FileExistsError(f"{out_path} exists; pass force=True (--force) to overwrite it")
    if resolution is not None and not (isinstance(resolution, (int, float))
                                       and math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number, got {resolution!r}")
    id_field = unique_string_column(coast_path, layer)
    coast = read_coastlines(coast_path, "EPSG:4326", id_field, layer=layer)
    if len(coast) == 0:
        raise CoastlineError(f"{coast_path}: no line or polygon feature to start a config from")
    lon_min, lat_min, lon_max, lat_max = shapely.total_bounds(coast.lines)
    lon0, lat0 = (lon_min + lon_max) / 2, (lat_min + lat_max) / 2

    stereographic = lon_max - lon_min > MAX_UTM_WIDTH or max(abs(lat_min),
                                                            abs(lat_max)) > MAX_UTM_LAT
    if stereographic:
        from rasterfield.grid import stereographic_crs
        crs = stereographic_crs(lon0, lat0)
        box = (math.floor(lon_min * 100) / 100, math.floor(lat_min * 100) / 100,
               math.ceil(lon_max * 100) / 100, math.ceil(lat_max * 100) / 100)
    else:
        crs = utm_crs(lon0, lat0)
    projected = read_coastlines(coast_path, crs, id_field, layer=layer)
    xmin, ymin, xmax, ymax = shapely.total_bounds(projected.lines)
    res = float(resolution) if resolution is not None else nice_number(
        max(xmax - xmin, ymax - ymin) / TARGET_CELLS)
    bounds = (math.floor(xmin / res) * res, math.floor(ymin / res) * res,
              math.ceil(xmax / res) * res, math.ceil(ymax / res) * res)
    long_side = max(bounds[2] - bounds[0], bounds[3] - bounds[1])
    nx, ny = round((bounds[2] - bounds[0]) / res), round((bounds[3] - bounds[1]) / res)

    size_min = nice_number(2 * res)  # two cells: the raster resolves the coast to 0.71 cells
    size_max = nice_number(long_side / 20)
    f_max = nice_number(long_side / 5)
    strait_max = nice_number(size_max / 4)  # the cut-off n * f_max stays well inside the grid
    ranked = _largest_first(projected)

    try:
        rel = os.path.relpath(coast_path.resolve(), out_path.resolve().parent)
    except ValueError:  # another drive (Windows): no relative path exists
        rel = str(coast_path.resolve())

    on, off = _line, functools.partial(_line, off=True)
    lines = [on("[grid]", "the raster on which the size field is computed")]
    if stereographic:
        lines += [
            on('crs = "stereographic"',
               "a stereographic projection of the sphere centred on the box: the coastlines "
               f"span {lon_max - lon_min:.1f} deg of longitude and reach "
               f"{max(abs(lat_min), abs(lat_max)):.1f} deg of latitude, too much for one UTM "
               "zone"),
            on(f"lonlat_bounds = {_toml(box)}",
               "lon/lat box (deg) of the coastlines; the grid covers its projected envelope"),
        ]
    else:
        lines += [
            on(f'crs = "EPSG:{crs.to_epsg()}"',
               f"{crs.name}: the UTM zone of the coastlines' centre ({lon0:.2f} E, "
               f"{lat0:.2f} N); lengths in metres"),
            on(f"bounds = {_toml(bounds)}",
               "xmin, ymin, xmax, ymax (m): the extent of the coastlines, in whole cells"),
        ]
    lines += [
        on(f"resolution = {_toml(res)}",
           f"cell size (m): about {nx} x {ny} cells; halving it quadruples time and memory "
           "(about 40 B per cell)"),
        off("halo = 10000.0",
            "how far outside the bounds coastlines count (m); default: the largest cut-off of "
            "the fields"),
        "",
        on("[coastlines]", "the vector file: each feature is one coastline"),
        on(f"path = {_toml(rel)}",
           "relative to this config file" + ("" if id_field else
                                             "; no attribute has unique text values, so the "
                                             "coastlines' ids are their feature positions "
                                             "0, 1, ...")),
    ]
    if id_field is not None:
        lines.append(on(f"id = {_toml(id_field)}",
                        "attribute naming each coastline (unique); the sets below use its "
                        "values"))
    if layer is not None:
        lines.append(on(f"layer = {_toml(layer)}", "the layer of the file to read"))
    lines += [
        "",
        on("[[fields]]",
           "proximity: the size grows with the distance to the nearest coastline (Eq. 8)"),
        on('name = "coast"', "names its output criteria/coast.tif"),
        on('criterion = "proximity"', "f = distance to the nearest coastline (m)"),
        on("f_min = 0.0", "ramp (Eq. 4-5): where f <= f_min the size is size_min ..."),
        on(f"f_max = {_toml(f_max)}", "... where f >= f_max it is size_max, linear between (m)"),
        on(f"size_min = {_toml(size_min)}", "mesh size at the coast (m)"),
        on(f"size_max = {_toml(size_max)}", "mesh size far from the coast (m)"),
        "",
        on("[size]", "the final size field: the minimum over the fields"),
        off(f"floor = {_toml(nice_number(res / 10))}",
            "smallest size handed to gmsh (m); default: resolution / 10"),
        off("gradation = 0.2", "limit |grad size| to 0.2, so sizes never jump (off by default)"),
    ]
    if len(ranked) >= 2:
        lines += [
            "",
            off("[sets.port]", "strait example: one side of a strait, here the largest coastline"),
            off(f"ids = {_toml(ranked[:1])}", "coastline ids (values of the id attribute)"),
            off("[sets.starboard]",
                "the other side, the second largest coastline; must not share a coastline "
                "with port (Eq. 11)"),
            off(f"ids = {_toml(ranked[1:2])}", "coastline ids of the other side"),
            off("[[fields]]", "strait: width w = d_port + d_starboard, f = w / n (Eq. 12-13)"),
            off('name = "strait"', "names its output criteria/strait.tif"),
            off('criterion = "strait"', "the two-set strait width"),
            off('port = "port"', "the set on one side"),
            off('starboard = "starboard"', "the set on the other side"),
            off("n = 10", "elements across the strait"),
            off("f_min = 0.0", "ramp: where w / n <= f_min the size is size_min ..."),
            off(f"f_max = {_toml(strait_max)}",
                f"... where w / n >= f_max it is size_max; beyond w = n f_max = "
                f"{_toml(10 * strait_max)} m the field is off (Eq. 19)"),
            off("size_min = 0.0", "smallest size in the strait (m; the [size] floor applies)"),
            off(f"size_max = {_toml(strait_max)}", "largest size the strait field asks for (m)"),
        ]
    group = ranked[2:10] if len(ranked) >= 4 else ranked[:8]
    if len(group) >= 2:
        lines += [
            "",
            off("[sets.islands]",
                "group example: the next largest coastlines as a local island group (or "
                "within = [xmin, ymin, xmax, ymax] for every coastline in a box)"),
            off(f"ids = {_toml(group)}", "coastline ids of the group"),
            off("[[fields]]",
                "group: w = d1 + d2, the nearest and the nearest different coastline of the "
                "group, f = w / n (Eq. 18)"),
            off('name = "islands"',
                "names its output criteria/islands.tif"),
            off('criterion = "group"', "the local island group criterion"),
            off('set = "islands"', "the set of the group"),
            off("n = 5", "elements across the gaps between coastlines of the group"),
            off("f_min = 0.0", "ramp: where w / n <= f_min the size is size_min ..."),
            off(f"f_max = {_toml(strait_max)}", "... where w / n >= f_max it is size_max"),
            off("size_min = 0.0",
                "smallest size between the islands (m; the [size] floor applies)"),
            off(f"size_max = {_toml(strait_max)}", "largest size the group field asks for (m)"),
        ]
    with atomic_path(out_path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return out_path


def unique_string_column(path, layer=None) -> str | None:
    """The first text attribute of a vector file whose values are all set, non-empty and
    unique (a usable ``[coastlines] id``), or None."""
    info = vector_info(Path(path), layer)
    for name, dtype in zip(info["fields"], info["dtypes"]):
        if dtype != "object":
            continue
        import pyogrio

        _, _, _, values = pyogrio.raw.read(path, layer=layer, columns=[name],
                                           read_geometry=False)
        v = values[0]
        if all(isinstance(s, str) and s.strip() for s in v) and len(set(v)) == len(v):
            return str(name)
    return None


def utm_crs(lon: float, lat: float) -> CRS:
    """The WGS 84 UTM zone (EPSG:326xx north, 327xx south) holding (lon, lat)."""
    found = query_utm_crs_info(datum_name="WGS 84",
                               area_of_interest=AreaOfInterest(lon, lat, lon, lat))
    codes = [c.code for c in found if c.auth_name == "EPSG" and c.code[:3] in ("326", "327")]
    if not codes:
        raise CoastlineError(f"no WGS 84 UTM zone holds lon {lon:.3f}, lat {lat:.3f}")
    return CRS.from_epsg(int(codes[0]))


def nice_number(v: float) -> float:
    """The number of the form {1, 2, 2.5, 5} x 10^k nearest ``v`` in ratio."""
    k = math.floor(math.log10(v))
    steps = np.array([1.0, 2.0, 2.5, 5.0, 10.0]) * 10.0 ** k
    return float(steps[np.argmin(np.abs(np.log(steps / v)))])


def _largest_first(coast) -> list[str]:
    """Coastline ids by land area, then by coastline length, largest first."""
    area = np.array([shapely.area(p) if p is not None else 0.0 for p in coast.land])
    length = shapely.length(coast.lines)
    order = np.lexsort((-length, -area))
    return [coast.ids[k] for k in order]


def _line(key: str, comment: str, off: bool = False) -> str:
    """One config line: a key (or table header) and the comment explaining it; ``off``
    comments the key out."""
    return f"{'# ' if off else ''}{key}  # {comment}"


def _toml(v) -> str:
    """A TOML literal of a float, string or list of them (JSON strings are TOML basic strings)."""
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(float(v))
