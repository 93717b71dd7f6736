"""The paper's three archipelagos: configs, meshes, a Table-2-like table and Figures 3-8.

Terwisscha van Scheltinga, Myers & Pietrzak, "Mesh generation in archipelagos", Ocean Dynamics
62:1217-1228 (2012), Sec. 4: the Aegean Sea, the Indonesian Archipelago and the Canadian Arctic
Archipelago, each meshed with the background (proximity) field alone (N = 0) and with the
archipelago fields of its named regions at N = 5, 10 and 20 elements across.

    python examples/paper.py                  # build + mesh all three domains with every
                                              # parameter set, write RESULTS.md and figures/
                                              # (tuned alone: ~5 min on 2 cores)
    python examples/paper.py --params tuned   # some parameter sets only (see below)
    python examples/paper.py --quick          # GSHHS crude, grids 6x coarser, tuned ramps 1.5x
                                              # larger: out/paper-quick only, seconds
    python examples/paper.py --only aegean --n 0 10
    python examples/paper.py --report-only    # RESULTS.md and figures/ from existing outputs
    python examples/paper.py --write-configs  # regenerate examples/<domain>[-<params>].toml

Full settings (see ``DOMAINS``): Aegean GSHHS i on a 0.5 km grid, Indonesia GSHHS i and the
Arctic GSHHS l on 1.5 km grids, the default coarsening (0.5). Where the coast's 1D mesh crosses
itself at narrow inlets the mesher refines there and retries (``boundary_refinement`` in
``mesh.json``).

Parameter sets (``--params``): ``tuned``, our ramps (``DOMAINS``, km), chosen for element
counts of the paper's order; ``printed-deg`` and ``printed-km``, the paper's Table 1 as printed
(``TABLE_1``; the paper gives no unit) read as degrees of arc on the sphere (``KM_PER_DEGREE``)
or as km; ``printed-deg-n`` and ``printed-km-n``, the same with the f1 ramp giving N elements
across instead of the printed 5 N (``VARIANTS``). Every config is written in metres; on the
stereographic grids (``crs = "stereographic"``) its lengths are true lengths on the sphere. A
run whose size field predicts more than ``--max-elements`` triangles
(:func:`predicted_elements`) is built but not meshed, and RESULTS.md gives the prediction.

The committed ``examples/<domain>.toml`` (tuned) and ``examples/<domain>-printed-<unit>.toml``
are what :func:`config_text` writes for N = 10 at the full settings (a test checks that they do
not drift); every run writes its own variant into ``OUT/<params>/<domain>/n<N>/config.toml`` and
builds and meshes it there (``OUT`` defaults to ``out/paper``, or ``out/paper-quick`` with
``--quick``). Meshing reuses a build while its config is unchanged.
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import math
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
NS = (0, 5, 10, 20)
COMMITTED_N = 10


@dataclass(frozen=True)
class Ramp:
    """The ramp of Eq. 4-5, in km: size_min where f <= f_min, size_max where f >= f_max."""

    f_min: float
    f_max: float
    size_min: float
    size_max: float


@dataclass(frozen=True)
class Region:
    """A refinement region the paper names, with the criterion it uses there.

    ``box`` (lon_min, lat_min, lon_max, lat_max, degrees) is the group's set (every coastline
    that crosses its projected envelope) and, for both criteria, the region counted as "inside"
    in RESULTS.md; ``window`` is the zoom of its figure. A strait's sides are named islands.
    """

    key: str
    title: str
    criterion: str
    box: tuple[float, float, float, float]
    window: tuple[float, float, float, float]
    port: str | None = None
    starboard: str | None = None


@dataclass(frozen=True)
class Domain:
    key: str
    title: str
    lonlat_bounds: tuple[float, float, float, float]
    resolution: float  # grid cell (m) at the full settings
    gshhs: str  # GSHHS resolution at the full settings (``--quick``: "c")
    proximity: Ramp
    archipelago: Ramp
    islands: dict  # name -> (lon, lat) of a point on its land: the GSHHS polygon holding it
    regions: tuple[Region, ...]
    coarsen: float = 0.5
    """``[mesh] coarsen``: coast points closer than this times the size collapse (Sec. 2.1)."""
    halo_cap: float = 1000.0
    """Largest halo (true km) of a printed-parameter run. Read as degrees, Table 1's cut-offs
    reach thousands of km (w_max = 20 x 25 deg = 55,600 km at N = 20), a halo no grid here can
    hold. With a halo of H a computed distance is never below the true one (fewer coastlines are
    seen) and is exact where the nearest coastline lies within H: if the largest computed
    distance to the coast over the sea cells is below H, every one is exact. RESULTS.md reports
    that largest distance beside the cap."""


QUICK_COARSENING = 6.0
"""``--quick`` grids have cells this many times larger than the full ones ..."""

QUICK_SIZES = 1.5
"""... and every ramp length (f and size) is this many times larger: about half the triangles."""

DOMAINS = {
    "aegean": Domain(
        key="aegean", title="Aegean Sea",
        lonlat_bounds=(22.0, 34.8, 29.5, 41.0),
        resolution=500.0, gshhs="i", halo_cap=300.0,
        proximity=Ramp(0.0, 50.0, 1.5, 15.0),
        archipelago=Ramp(0.0, 15.0, 0.0, 15.0),
        islands={"mainland": (22.8, 39.3), "euboea": (23.9, 38.5)},
        regions=(
            Region("euboea", "Euboic Gulf and Euripus Strait", "strait",
                   box=(22.6, 37.9, 24.7, 39.1), window=(22.7, 37.85, 24.6, 39.05),
                   port="mainland", starboard="euboea"),
            Region("icarian", "Icarian Sea", "group",
                   box=(25.95, 37.0, 27.0, 37.9), window=(25.7, 36.85, 27.25, 38.0)),
        )),
    "indonesia": Domain(
        key="indonesia", title="Indonesian Archipelago",
        lonlat_bounds=(94.0, -11.5, 141.0, 7.0),
        resolution=1500.0, gshhs="i", halo_cap=1500.0,
        proximity=Ramp(0.0, 200.0, 7.0, 60.0),
        archipelago=Ramp(0.0, 60.0, 0.0, 60.0),
        islands={},
        regions=(
            Region("sunda", "Sunda Strait (Java - Sumatra)", "group",
                   box=(105.0, -6.9, 106.2, -5.5), window=(104.6, -7.2, 106.6, -5.2)),
            Region("komodo", "Komodo (Sumbawa - Flores)", "group",
                   box=(119.0, -9.0, 120.1, -8.2), window=(118.7, -9.2, 120.4, -8.0)),
        )),
    "arctic": Domain(
        key="arctic", title="Canadian Arctic Archipelago",
        lonlat_bounds=(-130.0, 66.0, -55.0, 84.0),
        resolution=1500.0, gshhs="l", halo_cap=1200.0,
        proximity=Ramp(0.0, 100.0, 4.0, 40.0),
        archipelago=Ramp(0.0, 40.0, 0.0, 40.0),
        islands={"ellesmere": (-80.0, 80.0), "greenland": (-45.0, 75.0),
                 "devon": (-88.0, 75.3)},
        regions=(
            Region("nares", "Nares Strait (Ellesmere - Greenland)", "strait",
                   box=(-76.0, 77.5, -58.0, 82.5), window=(-80.0, 77.0, -56.0, 83.0),
                   port="ellesmere", starboard="greenland"),
            Region("jones", "Jones Sound (Devon - Ellesmere)", "strait",
                   box=(-91.0, 75.3, -79.0, 76.9), window=(-92.0, 74.8, -78.0, 77.3),
                   port="devon", starboard="ellesmere"),
        )),
}


PARAMS = ("tuned", "printed-deg", "printed-km")
"""The parameter sets: our ramps, and the paper's Table 1 read as degrees of arc or as km."""

VARIANTS = ("printed-deg-n", "printed-km-n")
"""Table 1 read as degrees or km with the f1 ramp's size_max set to its f_max, so that
delta1 = w / N (N elements across, as Eq. 13 intends, instead of the 5 N the printed ramp gives):
what would reproduce Table 2 if the printed ramp is not what was run."""

NOT_NESTED = ("aegean", "indonesia")
"""Domains whose Table 1 runs read as km are built without nesting (their meshes predict 5-14 M
triangles, far above --max-elements, so they are not meshed either way): see
:data:`NOT_NESTED_WHY`."""
NOT_NESTED_WHY = ("Table 1 read as km asks for sizes of metres along every coast: nested, the "
                  "Aegean at N = 5 computes 111 windows on 5 levels in 9 min at a peak of "
                  "14.3 GiB (every window pays for the far shore of a strait whose cut-off "
                  "reaches tens of km)")


def nesting_off(domain: Domain, params: str) -> str | None:
    """Why a domain's runs with ``params`` are built without nesting, or None."""
    if params.startswith("printed-km") and domain.key in NOT_NESTED:
        return NOT_NESTED_WHY
    return None


PRINTED_GRADATION = 1.0
"""``[size] gradation`` of the Table 1 runs: as printed, the width fields' cut-offs step the size
by up to 1000x within a cell (a size_max of 5,560 km against a few km in the straits), steps no
mesher can follow (printed-deg Arctic N = 20 without it: 299 triangles below gamma 0.3); slope
1, the mildest limit a mesh can follow, changes the field near those steps only (there: none
below 0.3, 797,311 triangles against 891,808)."""

TABLE_1 = {
    "aegean": (Ramp(0.025, 25.0, 0.025, 5.0), Ramp(0.0, 25.0, 0.0, 5.0)),
    "indonesia": (Ramp(0.025, 25.0, 0.025, 5.0), Ramp(0.0, 25.0, 0.0, 5.0)),
    "arctic": (Ramp(5.0, 250.0, 5.0, 50.0), Ramp(0.0, 250.0, 0.0, 50.0)),
}
"""The paper's Table 1 as printed, no unit: (f0 ramp of the proximity criterion, f1 ramp of the
strait and group criteria) per domain, as ``Ramp(f_min, f_max, size_min, size_max)``."""

TABLE_2 = {
    "aegean": {0: (27.68, 58437), 5: (67.85, 62165), 10: (88.52, 79345), 20: (175.89, 154989)},
    "indonesia": {0: (80.68, 202724), 5: (197.61, 204678), 10: (212.08, 216765)},
    "arctic": {0: (60.0805, 94218), 5: (107.6585, 94845), 10: (135.3688, 99729),
               20: (203.8518, 125575)},
}
"""The paper's Table 2: domain -> N -> (cpu time s, elements), on "an early 2008 MacBook with a
2.4-GHz Intel processor" (no Indonesia N = 20 row in the paper)."""

PAPER_HARDWARE = "early 2008 MacBook, 2.4 GHz Intel"


def _km_per_degree() -> float:
    from rasterfield.grid import EARTH_RADIUS

    return math.pi * EARTH_RADIUS / 180.0 / 1000.0


KM_PER_DEGREE = _km_per_degree()
"""One degree of arc on the sphere of the stereographic grids, km (about 111.2)."""

MAX_ELEMENTS = 1_000_000
"""Default ``--max-elements``: a run whose size field predicts more triangles is not meshed."""


def ramps(domain: Domain, params: str) -> tuple[Ramp, Ramp]:
    """The (proximity, archipelago) ramps of a parameter set, in km."""
    if params == "tuned":
        return domain.proximity, domain.archipelago
    if params not in PARAMS + VARIANTS:
        raise ValueError(f"params must be one of {list(PARAMS + VARIANTS)}, got {params!r}")
    factor = KM_PER_DEGREE if params.startswith("printed-deg") else 1.0
    p, a = (scaled(r, factor) for r in TABLE_1[domain.key])
    if params in VARIANTS:
        a = Ramp(a.f_min, a.f_max, a.size_min, a.f_max)
    return p, a


# --- configs ---------------------------------------------------------------------------------

def stereographic_grid(domain: Domain, resolution: float):
    """The Grid ``rasterfield build`` makes of the domain's ``[grid]`` table."""
    from rasterfield.inputs import grid_of
    from rasterfield.config import GridConfig

    return grid_of(GridConfig(crs="stereographic", bounds=None, resolution=resolution,
                              lonlat_bounds=domain.lonlat_bounds))


def projected_box(box, crs) -> tuple[float, float, float, float]:
    """Envelope (grid CRS, m) of a lon/lat box, its edges densified."""
    from rasterio.warp import transform_bounds

    return tuple(float(v) for v in transform_bounds("EPSG:4326", crs, *box, densify_pts=101))


def island_id(gshhs: str, point) -> str:
    """Coastline id (``gshhs_<id><part>``) of the GSHHS land polygon that holds a lon/lat point.

    Ids differ between resolutions (Euboea is 150 at c, 151 at i, h and f), so they are looked up
    for the resolution at hand."""
    import shapely

    from rasterfield.gshhs import read_gshhs

    lon, lat = point
    for p in read_gshhs(gshhs, box=(lon - 0.01, lat - 0.01, lon + 0.01, lat + 0.01)):
        if p.polygon.contains(shapely.Point(lon, lat)):
            return f"gshhs_{p.id}{p.part}"
    raise ValueError(f"no GSHHS {gshhs} land polygon holds {point}")


def _km(v: float) -> str:
    return repr(float(v) * 1000.0)


def scaled(ramp: Ramp, factor: float) -> Ramp:
    return Ramp(*(factor * v for v in (ramp.f_min, ramp.f_max, ramp.size_min, ramp.size_max)))


def reach_km(domain: Domain, n: int, params: str, sizes: float = 1.0) -> float:
    """How far (true km) a coastline can change the size field: the proximity f_max, or the
    cut-off w_max = n f_max (Eq. 19) of the archipelago fields."""
    p, a = (scaled(r, sizes) for r in ramps(domain, params))
    return max(p.f_max, n * a.f_max if n else 0.0)


def config_text(domain: Domain, n: int, gshhs: str | None = None,
                resolution: float | None = None, sizes: float = 1.0,
                params: str = "tuned", nest: bool | None = None) -> str:
    """The TOML config of a domain with ``n`` elements across (0: the background field only),
    with the ramps of ``params`` (see :data:`PARAMS`); ``sizes`` multiplies every tuned ramp
    length (the printed ramps are always as printed); ``nest=False`` sets ``[grid] finest`` to
    the resolution (see :func:`run`), as the default does where :func:`nesting_off` says so."""
    resolution = resolution or domain.resolution
    gshhs = gshhs or domain.gshhs
    grid = stereographic_grid(domain, resolution)
    sizes = sizes if params == "tuned" else 1.0
    p, a = (scaled(r, sizes) for r in ramps(domain, params))
    if params == "tuned":
        origin = ["# Ramps: ours, chosen for element counts of the paper's order (Table 2); the",
                  "# paper's Table 1 as printed is in <domain>-printed-deg.toml and",
                  "# <domain>-printed-km.toml. See examples/RESULTS.md."]
    else:
        unit = (f"degrees of arc (1 deg = {KM_PER_DEGREE:.4f} km on the sphere)"
                if params.startswith("printed-deg") else "km")
        origin = ["# Ramps: the paper's Table 1 as printed (it states no unit), read as",
                  f"# {unit}. See examples/RESULTS.md."]
        if params in VARIANTS:
            origin += ["# Variant: the f1 ramp's size_max set to its f_max (N elements across,",
                       "# not the printed 5 N)."]
    lines = [
        f"# {domain.title}: the example of Terwisscha van Scheltinga et al. (2012), Sec. 4,",
        f"# with N = {n} elements across" + (" (background field only)." if not n else
                                            " in its refinement regions."),
        "# Written by examples/paper.py (do not edit by hand: edit DOMAINS or TABLE_1 there",
        "# and run `python examples/paper.py --write-configs`); paper.py derives N = 0, 5, 10,",
        "# 20. Lengths in metres; on the stereographic grid every length in this file is a",
        "# true length on the sphere.",
        *origin,
        "",
        "[grid]",
        'crs = "stereographic"',
        f"lonlat_bounds = {list(domain.lonlat_bounds)}",
        f"resolution = {float(resolution)!r}",
    ]
    if nest is None:
        nest = nesting_off(domain, params) is None
    if not nest:
        lines += ["# nesting off: examples/paper.py builds this without nested windows",
                  "# (nesting_off there, and the status.json of a run, say why)",
                  f"finest = {float(resolution)!r}"]
    if params != "tuned" and reach_km(domain, n, params) > domain.halo_cap:
        lines += [f"# the cut-off reaches {reach_km(domain, n, params):,.0f} km: halo capped "
                  f"(distances below {domain.halo_cap:g} km stay exact)",
                  f"halo = {_km(domain.halo_cap)}"]
    if params != "tuned":
        lines += ["", "[size]",
                  "# the cut-offs step the size by up to 1000x within a cell: limited to slope 1,",
                  "# the mildest limit a mesh can follow (examples/RESULTS.md)",
                  f"gradation = {PRINTED_GRADATION!r}"]
    lines += [
        "",
        "[coastlines]",
        f'path = "gshhs:{gshhs}"',
    ]
    lines += [""]
    lines += ["[mesh]", f"coarsen = {float(domain.coarsen)!r}", ""]
    if n:
        for name, point in domain.islands.items():
            lines += [f"# {name}: the GSHHS {gshhs} land polygon holding lon {point[0]}, "
                      f"lat {point[1]}",
                      f"[sets.{name}]", f'ids = ["{island_id(gshhs, point)}"]', ""]
        for r in domain.regions:
            if r.criterion != "group":
                continue
            box = projected_box(r.box, grid.crs)
            lines += [f"# {r.title}: every coastline crossing the projected envelope of",
                      f"# lon {r.box[0]} .. {r.box[2]}, lat {r.box[1]} .. {r.box[3]}",
                      f"[sets.{r.key}]", f"within = [{', '.join(f'{v:.1f}' for v in box)}]",
                      ""]
    lines += [
        f"# Background (Eq. 8): {p.size_min:g} km at the coast to {p.size_max:g} km at "
        f"{p.f_max:g} km from it.",
        "[[fields]]", 'name = "coast"', 'criterion = "proximity"',
        f"f_min = {_km(p.f_min)}", f"f_max = {_km(p.f_max)}",
        f"size_min = {_km(p.size_min)}", f"size_max = {_km(p.size_max)}", ""]
    if n:
        per_n = a.size_max / a.f_max if a.f_max else 0.0
        across = (f"size = width / {n}" if math.isclose(per_n, 1.0) else
                  f"size = {per_n:g} x width / {n}, {n / per_n:g} elements across")
        for r in domain.regions:
            lines += [f"# {r.title}: {across}",
                      f"# (Eq. 13; {r.criterion} width, Eq. "
                      f"{'12' if r.criterion == 'strait' else '18'}), at most {a.size_max:g} "
                      f"km; cut-off w_max = {n} x {a.f_max:g} km (Eq. 19).",
                      "[[fields]]", f'name = "{r.key}"', f'criterion = "{r.criterion}"']
            if r.criterion == "strait":
                lines += [f'port = "{r.port}"', f'starboard = "{r.starboard}"']
            else:
                lines += [f'set = "{r.key}"']
            lines += [f"n = {n}", f"f_min = {_km(a.f_min)}", f"f_max = {_km(a.f_max)}",
                      f"size_min = {_km(a.size_min)}", f"size_max = {_km(a.size_max)}", ""]
    return "\n".join(lines)


def config_path(domain: Domain, params: str) -> Path:
    """The committed config of a domain and parameter set (N = 10, full settings)."""
    return HERE / (f"{domain.key}.toml" if params == "tuned" else f"{domain.key}-{params}.toml")


def write_configs() -> list[Path]:
    """examples/<domain>[-<params>].toml for N = 10 at the full settings."""
    paths = []
    for d in DOMAINS.values():
        for params in PARAMS:
            path = config_path(d, params)
            _write_atomic(path, config_text(d, COMMITTED_N, params=params))
            paths.append(path)
    return paths


def _write_atomic(path: Path, text: str) -> None:
    """Write through a temporary name, so no reader sees a partial file."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


# --- runs ------------------------------------------------------------------------------------

def run(domain: Domain, n: int, out: Path, quick: bool, params: str = "tuned",
        mesh: bool = True, reuse: bool = False, max_elements: float = MAX_ELEMENTS,
        resume: bool = False) -> dict:
    """Build (and mesh) one domain at one N with one parameter set; returns its reports.

    The build comes first; its size field predicts the triangle count
    (:func:`predicted_elements`), and a prediction above ``max_elements`` is not meshed:
    ``refused`` then says why. A mesh that fails records its error in ``error``. With ``reuse``
    the reports already in the output folder are read instead (nothing runs); with ``resume``
    too, but only where the folder holds a finished run of this very config and build.
    """
    from rasterfield.config import load_config
    from rasterfield.grid import GridError
    from rasterfield.pipeline import build

    folder = out / params / domain.key / f"n{n}"
    result = {"domain": domain.key, "n": n, "params": params, "folder": str(folder)}
    gshhs = "c" if quick else domain.gshhs
    resolution = domain.resolution * (QUICK_COARSENING if quick else 1.0)
    text, flat = (config_text(domain, n, gshhs, resolution, QUICK_SIZES if quick else 1.0,
                              params, nest=nest) for nest in (None, False))
    off = nesting_off(domain, params)
    if resume and not reuse:
        # a run built without nesting (see below) holds that config
        reuse = any(_finished(folder, t, mesh) for t in (text, flat))
    if not reuse:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "config.toml"
        if not path.is_file() or path.read_text() != text:
            _write_atomic(path, text)
        if not (folder / "build.json").is_file() or not _reusable(folder, path):
            try:
                build(load_config(path), folder, plot=False)
            except GridError as e:
                # a printed ramp can ask for sizes far below the grid almost everywhere: the
                # nested windows then exceed the memory; build without them, and say so
                if "nested window" not in str(e):
                    raise
                off = str(e)
                _write_atomic(path, flat)
                build(load_config(path), folder, plot=False)
        predicted = predicted_elements(folder)
        capped = params != "tuned" and reach_km(domain, n, params) > domain.halo_cap
        status = {"predicted": predicted, "halo_capped": capped,
                  **({"nesting_off": off} if off else {}),
                  "max_coast_distance_km": max_sea_value(folder / "criteria" / "coast.tif")
                  / 1000.0}
        if predicted > max_elements:
            status["refused"] = (f"the size field predicts {predicted:,.0f} triangles, more "
                                 f"than --max-elements {max_elements:,.0f}")
        elif mesh:
            from shapely.errors import ShapelyError

            from rasterfield.meshing import run_mesh

            window = projected_box(domain.regions[0].window,
                                   stereographic_grid(domain, resolution).crs)
            try:
                run_mesh(path, folder, background="pos", window=window)
            # every rasterfield error (config, grid, geometry, mesh) is a ValueError; GEOS and
            # numpy report running out of memory (under ulimit -v) as the other two
            except (ValueError, ShapelyError, MemoryError) as e:
                status["error"] = f"{type(e).__name__}: {e}"
        _write_atomic(folder / "status.json", json.dumps(status, indent=2))
    status = json.loads((folder / "status.json").read_text())
    result.update(status)
    result["build"] = json.loads((folder / "build.json").read_text())
    if mesh and "refused" not in status and "error" not in status:
        result["mesh"] = json.loads((folder / "mesh.json").read_text())
    return result


def _finished(folder: Path, text: str, mesh: bool) -> bool:
    """Whether ``folder`` holds a finished run of the config ``text``: its build (matching the
    build's manifest), its status and, unless refused or failed, its mesh report (a new build
    removes the old mesh files, so a mesh report here is of this build)."""
    path, status = folder / "config.toml", folder / "status.json"
    if not (path.is_file() and path.read_text() == text and status.is_file()
            and _reusable(folder, path)):
        return False
    done = json.loads(status.read_text())
    return ("refused" in done or "error" in done or not mesh
            or (folder / "mesh.json").is_file())


def _reusable(folder: Path, path: Path) -> bool:
    from rasterfield.config import load_config
    from rasterfield.meshing import reusable

    return reusable(folder, load_config(path))[0]


def max_sea_value(path: Path) -> float:
    """Largest value of a build GeoTIFF over its sea cells (outside the land mask)."""
    import rasterio

    with rasterio.open(path) as src:
        values = src.read(1)
        sea = src.read_masks(1) > 0
    return float(values[sea].max())


def predicted_elements(folder: Path) -> float:
    """Triangles the build's size field asks for: the sum over sea cells of cell area over the
    area of an equilateral triangle whose side is the cell's size, ``A / (sqrt(3)/4 s^2)``.

    Both are in the grid's projected units (``size.tif`` holds projected sizes), so the
    stereographic scale factor cancels. RESULTS.md gives observed / predicted for every meshed
    run: the estimate's calibration.
    """
    import rasterio

    with rasterio.open(folder / "size.tif") as src:
        size = src.read(1).astype(np.float64)
        sea = src.read_masks(1) > 0
        cell = abs(src.res[0] * src.res[1])
    return float(np.sum(cell / (np.sqrt(3) / 4 * size[sea] ** 2)))


def total_s(res: dict) -> float:
    """Build plus mesh time (s) of a run, the same whether the mesh reused the build or not."""
    m = res.get("mesh")
    return res["build"]["total_s"] + (m["total_s"] - _stage(m, "size grid") if m else 0.0)


def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Node coordinates (n, 2) and triangles (m, 3) of a gmsh .msh file."""
    import gmsh

    owner = not gmsh.isInitialized()
    if owner:
        gmsh.initialize(readConfigFiles=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.zeros(int(tags.max()) + 1, np.int64)
        index[tags.astype(np.int64)] = np.arange(len(tags))
        _, nodes = gmsh.model.mesh.getElementsByType(2)
        gmsh.model.remove()
    finally:
        if owner:
            gmsh.finalize()
    return coords.reshape(-1, 3)[:, :2], index[nodes.astype(np.int64)].reshape(-1, 3)


def circumradius(xy: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Circumradius of each triangle, in the units of ``xy``."""
    a, b, c = (xy[tri[:, k]] for k in range(3))
    la, lb, lc = (np.hypot(*(q - r).T) for q, r in ((b, c), (c, a), (a, b)))
    area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                        - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
    return la * lb * lc / (4 * np.maximum(area, np.finfo(float).tiny))


def true_km(xy: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Projected stereographic lengths (m) at points ``xy`` as true lengths on the sphere (km)."""
    from rasterfield.grid import EARTH_RADIUS

    k = 1 + (xy[:, 0] ** 2 + xy[:, 1] ** 2) / (4 * EARTH_RADIUS ** 2)
    return length / k / 1000.0


def inside(xy: np.ndarray, box) -> np.ndarray:
    """Whether each point (n, 2) lies in ``box = (xmin, ymin, xmax, ymax)``."""
    return (xy[:, 0] >= box[0]) & (xy[:, 0] <= box[2]) & (xy[:, 1] >= box[1]) & (
        xy[:, 1] <= box[3])


def analyse(domain: Domain, runs: dict, quick: bool) -> dict:
    """Per N: triangles in each region, and how the mesh follows the width there."""
    from rasterfield.io.geotiff import read_geotiff

    grid = stereographic_grid(domain, domain.resolution * (QUICK_COARSENING if quick else 1.0))
    boxes = {r.key: projected_box(r.box, grid.crs) for r in domain.regions}
    out = {}
    for n, res in runs.items():
        folder = Path(res["folder"])
        xy, tri = read_mesh(folder / "mesh.msh")
        centre = xy[tri].mean(axis=1)
        radius = true_km(centre, circumradius(xy, tri))
        entry = {"triangles": int(len(tri)), "regions": {}}
        for r in domain.regions:
            box = boxes[r.key]
            mask = inside(centre, box)
            reg = {"triangles": int(mask.sum()),
                   "radius_median_km": float(np.median(radius[mask])) if mask.any() else None}
            if n:
                crit, cgrid = read_geotiff(folder / "criteria" / f"{r.key}.tif")
                row, col = cgrid.rowcol(centre[:, 0], centre[:, 1])
                row = np.clip(np.rint(row).astype(int), 0, cgrid.ny - 1)
                col = np.clip(np.rint(col).astype(int), 0, cgrid.nx - 1)
                f = crit[row, col] / 1000.0  # true km: w / n inside the field
                f_max = domain.archipelago.f_max * (QUICK_SIZES if quick else 1.0)
                active = mask & (f < f_max * (1 - 1e-6))
                # below the size floor the mesh follows the floor, not the width
                floored = active & (f < 2 * res["build"]["floor"] / 1000.0)
                active &= ~floored
                reg["floored"] = int(floored.sum())
                # an equilateral triangle of side s has circumradius s / sqrt(3)
                ratio = radius[active] * np.sqrt(3) / np.maximum(f[active], 1e-9)
                reg["in_field"] = int(active.sum())
                reg["side_over_width_per_n"] = (
                    {k: float(v) for k, v in zip(("p5", "median", "p95"),
                                                 np.percentile(ratio, [5, 50, 95]))}
                    if active.any() else None)
                across = [e for e in res["mesh"].get("elements_across", [])
                          if e["name"] == r.key]
                reg["elements_across"] = across[0] if across else None
            entry["regions"][r.key] = reg
        out[n] = entry
    return out


# --- figures ---------------------------------------------------------------------------------

def figure(path: Path, title: str, meshes: dict, window, boxes=(), width: float = 3.2) -> None:
    """One panel per N on ``window`` (grid CRS), triangles coloured by log10 circumradius (true
    km) on one colour scale for all panels, like the paper's Figures 3-8; ``boxes`` (grid CRS)
    are outlined. ``meshes``: N -> (xy, triangles)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Rectangle

    win = window
    margin = (win[0] - 0.05 * (win[2] - win[0]), win[1] - 0.05 * (win[3] - win[1]),
              win[2] + 0.05 * (win[2] - win[0]), win[3] + 0.05 * (win[3] - win[1]))
    shown = {}
    for n, (xy, tri) in meshes.items():
        centre = xy[tri].mean(axis=1)
        keep = inside(centre, margin)
        shown[n] = (xy, tri[keep], np.log10(true_km(centre[keep], circumradius(xy, tri[keep]))))
    values = np.concatenate([m[2] for m in shown.values()])
    vmin, vmax = np.percentile(values, [0.5, 99.5]) if values.size else (0.0, 1.0)
    aspect = (win[3] - win[1]) / (win[2] - win[0])
    fig, axes = plt.subplots(1, len(shown), figsize=(width * len(shown) + 0.8,
                                                     width * aspect + 0.7),
                             dpi=110, squeeze=False, layout="constrained")
    for ax, (n, (xy, tri, logr)) in zip(axes[0], shown.items()):
        polys = PolyCollection(xy[tri] / 1000.0, array=logr, cmap="viridis", clim=(vmin, vmax),
                               edgecolors="k" if len(tri) < 4000 else "face", linewidths=0.1)
        polys.set_rasterized(True)
        ax.add_collection(polys)
        for b in boxes:
            ax.add_patch(Rectangle((b[0] / 1000.0, b[1] / 1000.0), (b[2] - b[0]) / 1000.0,
                                   (b[3] - b[1]) / 1000.0, fill=False, ec="r", lw=0.6))
        ax.set_xlim(win[0] / 1000.0, win[2] / 1000.0)
        ax.set_ylim(win[1] / 1000.0, win[3] / 1000.0)
        ax.set_aspect("equal")
        ax.set_facecolor("0.8")
        ax.set_title(f"N = {n}" + (" (background only)" if not n else "")
                     + f", {len(tri):,} triangles shown", fontsize=7)
        ax.tick_params(labelsize=6)
        ax.set_xlabel("x (km)", fontsize=7)
    axes[0][0].set_ylabel("y (km)", fontsize=7)
    cbar = fig.colorbar(polys, ax=axes[0].tolist(), shrink=0.9)
    cbar.set_label("log10 circumradius (km)", fontsize=7)
    cbar.ax.tick_params(labelsize=6)
    fig.suptitle(title, fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png", bbox_inches="tight")
    plt.close(fig)
    _shrink_png(path)


def figures(domain: Domain, runs: dict, folder: Path, quick: bool) -> list[Path]:
    """``<domain>.png``: the whole domain at the smallest and largest N with the region boxes;
    ``<domain>_<region>.png``: each region at every N."""
    grid = stereographic_grid(domain, domain.resolution * (QUICK_COARSENING if quick else 1.0))
    meshes = {n: read_mesh(Path(res["folder"]) / "mesh.msh") for n, res in runs.items()}
    boxes = [projected_box(r.box, grid.crs) for r in domain.regions]
    ends = {n: meshes[n] for n in (min(meshes), max(meshes))}
    paths = [folder / f"{domain.key}.png"]
    figure(paths[0], f"{domain.title} (red: region boxes)", ends, grid.bounds, boxes, width=4.2)
    for r, box in zip(domain.regions, boxes):
        paths.append(folder / f"{domain.key}_{r.key}.png")
        figure(paths[-1], f"{domain.title}: {r.title}", meshes,
               projected_box(r.window, grid.crs), [box])
    return paths


def _shrink_png(path: Path, colours: int = 256) -> None:
    """Quantise a PNG to a palette: the figures stay well under 300 KB."""
    from PIL import Image

    with Image.open(path) as im:
        small = im.convert("RGB").quantize(colours, method=Image.Quantize.FASTOCTREE)
    small.save(path, optimize=True)


# --- RESULTS.md ------------------------------------------------------------------------------

def _stage(report: dict, *names) -> float:
    return sum(report.get("timings_s", {}).get(k, 0.0) for k in names)


def tuned_sections(all_runs: dict, analysis: dict, quick: bool) -> list[str]:
    """The sections of RESULTS.md on the tuned runs: set-up, elements and time, refinement
    confined to the regions, resolution in each region, figures. ``all_runs``: domain -> N ->
    run, every run meshed."""
    rows = ["| domain | N | triangles | nodes | size field (s) | mesh 1D + 2D (s) | "
            "total (s) | quality gamma mean / min | islands meshed / dropped |",
            "|---|---|---|---|---|---|---|---|---|"]
    for key, runs in all_runs.items():
        for n, res in runs.items():
            m, b = res["mesh"], res["build"]
            q, g = m["quality_gamma"], m["geometry"]
            rows.append(f"| {DOMAINS[key].title} | {n} | {m['triangles']:,} | {m['nodes']:,} | "
                        f"{b['total_s']:.1f} | {_stage(m, '1D', '2D'):.1f} | "
                        f"{total_s(res):.1f} | {q['mean']:.3f} / {q['min']:.3f} | "
                        f"{g['islands_kept']} / {g['islands_dropped']} |")
    setup = ["| domain | lon/lat box | GSHHS | grid | cells (+ halo at N = 20) | "
             "background ramp (km) | archipelago ramp (km) |", "|---|---|---|---|---|---|---|"]
    for key, runs in all_runs.items():
        d = DOMAINS[key]
        b0 = runs[min(runs)]["build"]
        bmax = runs[max(runs)]["build"]
        factor = QUICK_SIZES if quick else 1.0
        p, a = scaled(d.proximity, factor), scaled(d.archipelago, factor)
        setup.append(
            f"| {d.title} | {list(d.lonlat_bounds)} | {'c' if quick else d.gshhs} | "
            f"{b0['grid']['shape'][1]} x "
            f"{b0['grid']['shape'][0]} cells of {b0['grid']['resolution'] / 1000:g} km | "
            f"{b0['cells'] / 1e6:.1f} M ({bmax['work_cells'] / 1e6:.1f} M) | "
            f"f {p.f_min:g}-{p.f_max:g}, size {p.size_min:g}-{p.size_max:g} | "
            f"f {a.f_min:g}-{a.f_max:g}, size {a.size_min:g}-{a.size_max:g} |")
    regions = ["| region | criterion | N | triangles in region | added vs N = 0 | "
               "median circumradius (km) | across: asked / edges crossed / 2 / layers | "
               "side / (w/N) p5 / median / p95 | at the floor |",
               "|---|---|---|---|---|---|---|---|---|"]
    confined = ["| domain | N | triangles added vs N = 0 | of them inside the region boxes |",
                "|---|---|---|---|"]
    for key, per_n in analysis.items():
        d = DOMAINS[key]
        base = per_n.get(0)
        for n, entry in per_n.items():
            if base is not None and n:
                added = entry["triangles"] - base["triangles"]
                in_boxes = sum(entry["regions"][r.key]["triangles"]
                               - base["regions"][r.key]["triangles"] for r in d.regions)
                share = f"{in_boxes:,} ({100 * in_boxes / added:.0f}%)" if added > 0 else "-"
                confined.append(f"| {d.title} | {n} | {added:,} | {share} |")
        for r in d.regions:
            for n, entry in per_n.items():
                reg = entry["regions"][r.key]
                added = (f'{reg["triangles"] - base["regions"][r.key]["triangles"]:,}'
                         if base is not None and n else "-")
                ea = reg.get("elements_across")
                across = "-"
                if ea and ea.get("design"):
                    crossed = [c["edges_crossed"] / 2 for c in ea["sections"]]
                    across = (f"{ea['design']['median']:.1f} / {np.median(crossed):.1f} / "
                              + (f"{ea['layers']['median']:.1f}" if ea.get("layers") else "-"))
                ratio = reg.get("side_over_width_per_n")
                ratio = (f"{ratio['p5']:.2f} / {ratio['median']:.2f} / {ratio['p95']:.2f}"
                         if ratio else "-")
                rad = reg["radius_median_km"]
                floored = f"{reg['floored']:,}" if "floored" in reg else "-"
                regions.append(
                    f"| {r.title} | {r.criterion if n else 'background'} | {n} | "
                    f"{reg['triangles']:,} | {added} | "
                    f"{rad:.2f} | {across} | {ratio} | {floored} |" if rad is not None else
                    f"| {r.title} | - | {n} | 0 | - | - | - | - | - |")
    pngs = []
    for d in (DOMAINS[k] for k in all_runs):
        pngs.append(f"- `figures/{d.key}.png`: {d.title}, whole domain, N = {min(all_runs[d.key])}"
                    f" and {max(all_runs[d.key])}, region boxes in red")
        pngs += [f"- `figures/{d.key}_{r.key}.png`: {r.title}, every N" for r in d.regions]
    return [
        *summary(all_runs, analysis),
        "## Set-up of the tuned runs",
        "",
        *setup,
        "",
        "## Elements and time, tuned ramps",
        "",
        "Size field: the whole `rasterfield build` (GSHHS read, rasters, distance transforms, "
        "writers). Mesh: gmsh's 1D and 2D meshing. Total: build + sea geometry + mesh + mesh "
        "report + figure.",
        "",
        *rows,
        "",
        "## Refinement confined to the regions",
        "",
        *confined,
        "",
        "## Resolution in each region",
        "",
        RESOLUTION_LEGEND,
        "",
        *regions,
        "",
        "## Elements across the narrowest sections",
        "",
        ACROSS_LEGEND,
        "",
        *across_rows(all_runs, analysis),
        "",
        "## Figures (like the paper's Figures 3-8)",
        "",
        *pngs,
        "",
    ]


RESOLUTION_LEGEND = (
    "Triangles with their centroid in the region box. *Across*: medians over the 8 "
    "narrowest cross-sections of the field (`mesh.json` `elements_across`): the elements "
    "the size field asks for there (width / size at the middle; below N where the floor or "
    "the background caps it), half the mesh edges the section crosses (a layer of "
    "triangles is crossed about twice), and `layers`, the fewest edges on a coast-to-coast "
    "path in a corridor around the section, as mesh.py reports it. *side / (w/N)*: for "
    "the triangles where the region's field is below its cut-off and above twice the size "
    "floor, sqrt(3) x circumradius (the side of an equilateral triangle) over the field's "
    "criterion w / N: 1 means the mesh follows the width exactly; the size is "
    "min(background, w / N), so values below 1 are where the background is finer. *At the "
    "floor*: triangles of the field with w / N below twice the size floor (a tenth of a "
    "cell), left out of that ratio: there the raster cannot tell the width.")


ACROSS_TARGET = 0.8
"""Issue 11's target: layers counted across every narrowest section >= this times N."""

ACROSS_LEGEND = (
    "The narrowest cross-sections of each region's field (`mesh.json` `elements_across`, "
    "found on the finest nested level): width min / median, the elements the size field asks "
    "for (width / size at the middle) and the layers counted on the mesh, min / median. "
    f"*Short*: sections with fewer than {ACROSS_TARGET:g} N layers (or none counted), and how "
    "many of them are narrower than N times the finest level's size floor, where the field "
    "itself cannot ask for N. *Uncounted*: sections whose corridor is cut (layers None, with "
    "the reason) and candidate sections skipped because a shore has no mesh node (the "
    "coastlines the mesh lacks).")


def finest_floor(build: dict) -> float:
    """The size floor of a build's finest level (grid CRS units): a tenth of its finest cell
    (the base cell without nesting; the configs here set no ``[size] floor``)."""
    cells = [w["resolution"] for w in build.get("nesting", {}).get("windows", [])]
    return min(cells + [build["grid"]["resolution"]]) / 10


def across_stats(ea: dict, n: int, floor: float) -> dict:
    """Counts of one field's ``elements_across`` entry against N (see :data:`ACROSS_LEGEND`)."""
    sections = ea["sections"]
    short = [s for s in sections if s["layers"] is None or s["layers"] < ACROSS_TARGET * n]
    widths = [s["width"] for s in sections]
    return {
        "sections": len(sections),
        "width": (min(widths), float(np.median(widths))) if widths else None,
        "design": (ea["design"]["min"], ea["design"]["median"]) if ea.get("design") else None,
        "layers": (ea["layers"]["min"], ea["layers"]["median"]) if ea.get("layers") else None,
        "short": len(short),
        "short_below_floor": sum(s["width"] < n * floor for s in short),
        "cut": [(s["x"], s["y"], s.get("layers_reason", "")) for s in sections
                if s["layers"] is None],
        "unmeshed": ea.get("unmeshed_sections",
                           [{}] * ea.get("sections_without_meshed_shores", 0)),
    }


def across_rows(all_runs: dict, analysis: dict) -> list[str]:
    """The table of :data:`ACROSS_LEGEND`, one row per region and N > 0, then one line per
    uncounted section."""
    rows = ["| region | N | sections | width (m) min / median | asked min / median | "
            "layers min / median | short (narrower than N x floor) | uncounted |",
            "|---|---|---|---|---|---|---|---|"]
    notes = []
    for key, per_n in analysis.items():
        d = DOMAINS[key]
        for r in d.regions:
            for n, entry in per_n.items():
                ea = entry["regions"][r.key].get("elements_across")
                if not n or not ea:
                    continue
                floor = finest_floor(all_runs[key][n]["build"])
                st = across_stats(ea, n, floor)

                def pair(v, fmt):
                    return "-" if v is None else f"{v[0]:{fmt}} / {v[1]:{fmt}}"

                uncounted = len(st["cut"]) + len(st["unmeshed"])
                rows.append(f"| {r.title} | {n} | {st['sections']} | {pair(st['width'], '.0f')} "
                            f"| {pair(st['design'], '.1f')} | {pair(st['layers'], 'g')} | "
                            f"{st['short']} ({st['short_below_floor']}) | {uncounted} |")
                for x, y, why in st["cut"]:
                    notes.append(f"- {r.title}, N = {n}: no layers counted at x = {x:.0f}, "
                                 f"y = {y:.0f}: {why}")
                for u in st["unmeshed"]:
                    if u:
                        notes.append(f"- {r.title}, N = {n}: section {u['width']:.0f} m wide at "
                                     f"x = {u['x']:.0f}, y = {u['y']:.0f} skipped: no mesh node "
                                     f"on {', '.join(u['coastlines'])}")
    return rows + ([""] + notes if notes else [])


def summary(all_runs: dict, analysis: dict) -> list[str]:
    """The three claims of the paper, checked on this run's numbers."""
    out = ["## Summary of this run", ""]
    for key, runs in all_runs.items():
        d = DOMAINS[key]
        counts = [runs[n]["mesh"]["triangles"] for n in runs]
        grows = all(a < b for a, b in zip(counts, counts[1:]))
        per_n = analysis[key]
        top = max(per_n)
        line = (f"- **{d.title}**: triangles {' -> '.join(f'{c:,}' for c in counts)} for N = "
                f"{', '.join(str(n) for n in runs)} ({'grows' if grows else 'does not grow'} "
                f"with N, x{counts[-1] / counts[0]:.2f} from N = {min(runs)} to {top})")
        if 0 in per_n and top:
            base, last = per_n[0], per_n[top]
            added = last["triangles"] - base["triangles"]
            inside_boxes = sum(last["regions"][r.key]["triangles"]
                               - base["regions"][r.key]["triangles"] for r in d.regions)
            line += (f"; {100 * inside_boxes / max(added, 1):.0f}% of the triangles added at "
                     f"N = {top} lie in the region boxes")
        follows = []
        for r in d.regions:
            reg = per_n[top]["regions"][r.key]
            ratio, ea = reg.get("side_over_width_per_n"), reg.get("elements_across")
            if ratio and ea and ea.get("design"):
                follows.append(f"{r.title}: side / (w/N) median {ratio['median']:.2f}, "
                               f"{ea['design']['median']:.1f} elements asked across the "
                               f"narrowest sections (N = {top})")
        out.append(line + (". " + "; ".join(follows) + "." if follows else "."))
    return out + [""]


def results_markdown(all_runs: dict, analysis: dict, quick: bool, command: str,
                     halo: dict | None = None) -> str:
    """RESULTS.md of a run: every number and every sentence comes from ``all_runs`` (params ->
    domain -> N -> run) and ``analysis`` (the tuned runs), so a run never carries prose about
    another."""
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# The paper's examples, rerun with the raster size field",
        "",
        f"Written by `{command}` on {when} (pos background, gmsh Frontal-Delaunay, 2-core VM). "
        "Every number and every sentence below is generated from this run's outputs.",
        "",
    ]
    if quick:
        lines += ["This is a `--quick` run: GSHHS crude, grids "
                  f"{QUICK_COARSENING:g}x coarser and tuned ramps {QUICK_SIZES:g}x larger "
                  "than the full settings, so its element counts are not comparable with the "
                  "paper's.", ""]
    tuned = {key: runs for key, runs in all_runs.get("tuned", {}).items()
             if all("mesh" in r for r in runs.values())}
    lines += table2_section(all_runs)
    lines += table1_section(all_runs)
    lines += readings_section(all_runs, quick)
    lines += halo_section(halo or {})
    if tuned:
        lines += tuned_sections(tuned, analysis, quick)
        lines += caveats(tuned)
    return "\n".join(lines) + "\n"


HALO_N = 20
"""The N of issue 10's before/after of the windows (:func:`halo_builds`)."""


def halo_builds(all_runs: dict, out: Path, reuse: bool) -> dict:
    """Issue 10's before and after on the paper's domains: each tuned N = 20 config built once
    more, as a whole process, with the full halo (``RASTERFIELD_FULL_HALO=1``: every field on
    the grid grown by the largest cut-off) into ``OUT/full-halo/<domain>``. Returns domain ->
    (full-halo build.json, windowed build.json). Reused while the config is unchanged; with
    ``reuse`` (``--report-only``) nothing runs."""
    pairs = {}
    for key, per_n in all_runs.get("tuned", {}).items():
        after = per_n.get(HALO_N)
        if after is None:
            continue
        folder = out / "full-halo" / key
        config = Path(after["folder"]) / "config.toml"
        done = folder / "build.json"
        fresh = (done.is_file() and json.loads(done.read_text())["fingerprint"]
                 == after["build"]["fingerprint"])
        if not fresh and not reuse:
            subprocess.run([sys.executable, "-m", "rasterfield.cli", "-q", "build", str(config),
                            "--out", str(folder), "--no-figures"], check=True,
                           stdout=subprocess.DEVNULL,
                           env={**os.environ, "RASTERFIELD_FULL_HALO": "1"})
            fresh = True
        if fresh:
            pairs[key] = (json.loads(done.read_text()), after["build"])
    return pairs


def halo_section(pairs: dict) -> list[str]:
    """RESULTS.md's table of :func:`halo_builds`."""
    if not pairs:
        return []
    out = [f"## Work cells: the full halo against per-field windows (tuned, N = {HALO_N})", "",
           "| domain | grid cells | work cells, full halo | work cells, windows | largest array, "
           "full halo / windows | build s, full halo / windows |",
           "|---|---|---|---|---|---|"]
    for key, (full, win) in pairs.items():
        cells = win["cells"]
        out.append(
            f"| {DOMAINS[key].title} | {cells / 1e6:.1f} M | {full['work_cells'] / 1e6:.1f} M "
            f"({full['work_cells'] / cells:.1f}x) | {win['work_cells'] / 1e6:.1f} M "
            f"({win['work_cells'] / cells:.1f}x) | "
            f"{full['work_cells_detail']['largest'] / cells:.2f}x / "
            f"{win['work_cells_detail']['largest'] / cells:.2f}x | "
            f"{full['total_s']:.1f} / {win['total_s']:.1f} |")
    out += ["", "Work cells: the cells every distance transform of the base grid ran on, summed "
            "(nested windows apart). Build s: `build.json`'s total of each build (both nest the "
            "same windows); the full-halo build is the code as it ran before windows existed.",
            ""]
    return out


def _cell(res: dict | None) -> str:
    """One run in the Table 2 comparison."""
    if res is None:
        return "-"
    if res.get("nesting_off"):
        return _cell({k: v for k, v in res.items() if k != "nesting_off"}) + " (not nested)"
    if "refused" in res:
        return f"not meshed: predicts {res['predicted']:,.0f}"
    if "error" in res:
        return f"failed ({res['error'].split(':')[0]}); predicted {res['predicted']:,.0f}"
    if "mesh" not in res:
        return f"predicts {res['predicted']:,.0f}"
    return f"{res['mesh']['triangles']:,} ({total_s(res):.0f} s)"


def table2_section(all_runs: dict) -> list[str]:
    params = list(all_runs)
    keys = [k for k in DOMAINS if any(k in all_runs[p] for p in params)]
    out = ["## Table 2: the paper's elements beside ours", "",
           "| domain | N | paper: elements (t_cpu s) | "
           + " | ".join(f"{p}: triangles (wall s)" for p in params) + " |",
           "|---|---|---|" + "---|" * len(params)]
    for key in keys:
        ns = sorted(set(TABLE_2[key]) | {n for p in params for n in all_runs[p].get(key, {})})
        for n in ns:
            paper = TABLE_2[key].get(n)
            out.append(f"| {DOMAINS[key].title} | {n} | "
                       + (f"{paper[1]:,} ({paper[0]} s)" if paper else "- (no row)") + " | "
                       + " | ".join(_cell(all_runs[p].get(key, {}).get(n)) for p in params)
                       + " |")
    failed = [f"- {p}, {DOMAINS[key].title}, N = {n}: {r['error']}"
              for p in params for key, per_n in all_runs[p].items()
              for n, r in per_n.items() if "error" in r]
    if failed:
        out += ["", "Runs whose mesh failed (the message of each):", "", *failed]
    out += ["",
            f"The paper's t_cpu is the cpu time of its whole mesh generation on an "
            f"{PAPER_HARDWARE} processor, with the size field evaluated inside Gmsh by "
            "nearest-neighbour search (ANN) at every query point during 1D and 2D meshing. Ours "
            "is another kind of time: the wall time of a precomputed size field "
            "(`rasterfield build`: rasters and distance transforms) plus gmsh meshing against "
            "it as a background view, sea geometry and mesh report, on a 2-core VM shared "
            "with other work. The two are not comparable; only the element counts are. "
            "*Predicts*: the triangles the build's size field asks for, the sum over sea "
            "cells of cell area / (sqrt(3)/4 size^2) (an equilateral triangle of side size "
            "per sqrt(3)/4 size^2); a run predicting more than `--max-elements` is built but "
            "not meshed. *Not nested*: built with `[grid] finest` = the resolution, because "
            "its nested refinement windows would not fit in memory or, for Table 1 read as km "
            "on the Aegean and Indonesia, take too long (`nesting_off` in paper.py; the run's "
            "`status.json` has the reason).", ""]
    return out


def _ramp_text(r: Ramp, unit: str = "") -> str:
    return f"f {r.f_min:g}-{r.f_max:g}{unit}, size {r.size_min:g}-{r.size_max:g}{unit}"


def _per_unit(r: Ramp) -> float:
    """Slope of a ramp inside it: size per unit of f."""
    return (r.size_max - r.size_min) / (r.f_max - r.f_min)


def table1_section(all_runs: dict) -> list[str]:
    keys = [k for k in DOMAINS if any(k in runs for runs in all_runs.values())]
    out = ["## Table 1 as printed, and its two readings", "",
           "The paper gives no unit. *Degrees*: degrees of arc, 1 deg = "
           f"{KM_PER_DEGREE:.4f} km on the sphere of the stereographic grids (pi R / 180, "
           "R = 6371 km); *km*: as printed. The configs hold these in metres. Both runs "
           f"limit the size's slope to {PRINTED_GRADATION:g} (`[size] gradation`): as printed, "
           "the width fields' cut-offs step the size by up to 1000x within a cell, which no "
           "mesher follows without slivers; the limit changes the field near those steps "
           "only.", "",
           "| domain | criterion | as printed | read as degrees (km) | read as km |",
           "|---|---|---|---|---|"]
    for key in keys:
        d = DOMAINS[key]
        for i, what in enumerate(("f0 (proximity, Eq. 8)", "f1 (strait / group, Eq. 13)")):
            out.append(f"| {d.title} | {what} | {_ramp_text(TABLE_1[key][i])} | "
                       f"{_ramp_text(ramps(d, 'printed-deg')[i])} | "
                       f"{_ramp_text(ramps(d, 'printed-km')[i])} |")
    out.append("")
    for key in keys:
        p, a = TABLE_1[key]
        s1, s0 = _per_unit(a), _per_unit(p)
        out.append(
            f"- {DOMAINS[key].title}: the f1 ramp as printed (f_min {a.f_min:g}, f_max "
            f"{a.f_max:g}, size {a.size_min:g} to {a.size_max:g}) gives inside the ramp "
            f"delta1 = {a.size_min:g} + {a.size_max - a.size_min:g} (f1 - {a.f_min:g}) / "
            f"{a.f_max - a.f_min:g} = {s1:g} f1 = {s1:g} w / N: a width w holds w / delta1 = "
            f"N / {s1:g} = {1 / s1:g} N elements across, not N (in either unit: the ratio has "
            f"none). The background likewise: delta0 = {p.size_min:g} + "
            f"{p.size_max - p.size_min:g} (d - {p.f_min:g}) / {p.f_max - p.f_min:g}, about "
            f"{s0:.3g} d.")
    return out + [""]


def calibration(all_runs: dict, smallest: int = 10_000) -> np.ndarray:
    """Observed triangles over predicted, for every meshed run of at least ``smallest``
    triangles (on smaller meshes the coast's 1D mesh, not the size field, sets the count)."""
    return np.array([r["mesh"]["triangles"] / r["predicted"] for runs in all_runs.values()
                     for per_n in runs.values() for r in per_n.values()
                     if "mesh" in r and r["mesh"]["triangles"] >= smallest])


def _ratios(per_n: dict, key: str, calib: float) -> dict:
    """N -> (ours / paper's elements, how): observed triangles where meshed, else the prediction
    times the median calibration."""
    out = {}
    for n, r in sorted(per_n.items()):
        if n in TABLE_2[key]:
            paper = TABLE_2[key][n][1]
            out[n] = ((r["mesh"]["triangles"] / paper, "meshed") if "mesh" in r else
                      (r["predicted"] * calib / paper, "predicted"))
    return out


def _ratio_text(ratios: dict) -> str:
    return ", ".join(f"x{v:.2f}{'' if how == 'meshed' else ' (predicted)'} at N = {n}"
                     for n, (v, how) in ratios.items())


def readings_section(all_runs: dict, quick: bool) -> list[str]:
    out = ["## Which reading reproduces Table 2", ""]
    calib = calibration(all_runs)
    c = float(np.median(calib)) if calib.size else 1.0
    if calib.size:
        out += [f"The prediction against the meshes: observed / predicted triangles has a "
                f"median of {c:.2f} (range {calib.min():.2f}-{calib.max():.2f}) over the "
                f"{calib.size} meshed runs of 10,000 triangles or more; a prediction below is "
                f"the size field's count times {c:.2f}.", ""]
    closest, closest_variant = [], []
    for key in (k for k in DOMAINS if any(k in runs for runs in all_runs.values())):
        d = DOMAINS[key]
        paper = TABLE_2[key]
        out.append(f"- **{d.title}** (paper: " + ", ".join(
            f"{e:,}" for _, e in paper.values()) + " elements for N = "
            + ", ".join(str(n) for n in paper) + "); ours / paper's elements:")
        score = {}
        for params, runs in all_runs.items():
            ratios = _ratios(runs.get(key, {}), key, c)
            if not ratios:
                continue
            score[params] = float(np.median([abs(math.log(v)) for v, _ in ratios.values()]))
            text = f"  - {params}: {_ratio_text(ratios)}"
            if params in ("printed-deg", "printed-km"):
                text += "; " + _why(d, params, all_runs[params][key], c)
            out.append(text + ".")
        printed = {p: v for p, v in score.items() if p in ("printed-deg", "printed-km")}
        if printed:
            best = min(printed, key=printed.get)
            factor = math.exp(printed[best])
            closest.append(f"{d.title}: {best} (typical factor {factor:.2f}, "
                           + ("the same order as Table 2" if factor < 3 else
                              "not the same order as Table 2") + ")")
            out.append(f"  - Closer of the two printed readings: {best}, ours within a "
                       f"typical factor of {factor:.2f} of the paper's counts.")
        variants = {p: v for p, v in score.items() if p in VARIANTS}
        if variants:
            best = min(variants, key=variants.get)
            closest_variant.append(f"{d.title}: {best} (typical factor "
                                   f"{math.exp(variants[best]):.2f})")
            out.append(f"  - With N elements across instead of 5 N (the variants "
                       f"{', '.join(variants)}: Table 1 with f1 size_max = f1 f_max), {best} "
                       "comes within a typical "
                       f"factor of {math.exp(variants[best]):.2f} of the paper's counts.")
    if closest:
        out += ["", "Closer printed reading per domain: " + "; ".join(closest) + "."]
    if closest_variant:
        out += ["", "Closer reading per domain with N elements across: "
                + "; ".join(closest_variant) + "."]
    return out + [""]


def _why(d: Domain, params: str, per_n: dict, calib: float) -> str:
    """Why a printed reading lands where it does, and what sizes would reproduce Table 2."""
    p, a = ramps(d, params)
    parts = []
    base = per_n.get(0)
    if base is not None:
        paper = TABLE_2[d.key][0][1]
        floor = base["build"]["floor"] / 1000.0
        text = (f"{p.size_min:.3g} km at the coast"
                + (f" (below the size floor of {floor:.3g} km, which sets the size there)"
                   if p.size_min < floor else "")
                + f", {p.size_max:.3g} km at {p.f_max:.4g} km from it: at N = 0 the size field "
                f"predicts {base['predicted']:,.0f} triangles against the paper's {paper:,}")
        k = math.sqrt(base["predicted"] * calib / paper)
        if abs(math.log(k)) > math.log(1.5):
            text += ("; as the count goes as 1 / size^2, sizes "
                     + (f"{k:.2f}x larger" if k > 1 else f"{1 / k:.2f}x smaller")
                     + f" ({k * p.size_min:.3g} km at the coast) would give the paper's count")
        parts.append(text)
        tops = [n for n in per_n if n and n in TABLE_2[d.key]]
        if tops:
            top = max(tops)
            grow = per_n[top]["predicted"] / max(base["predicted"], 1.0)
            parts.append(f"from N = 0 to {top} the prediction grows x{grow:.2f} against the "
                         f"paper's x{TABLE_2[d.key][top][1] / paper:.2f}: the f1 ramp asks for "
                         f"{1 / _per_unit(a):g} N = {top / _per_unit(a):g} elements across")
    if any(r.get("halo_capped") for r in per_n.values()):
        dist = max(r["max_coast_distance_km"] for r in per_n.values())
        parts.append(f"halo capped at {d.halo_cap:g} km; the farthest sea cell is {dist:.0f} km "
                     "from a coast, so " + ("the cap changed no distance to the coast"
                                            if dist < d.halo_cap else
                                            "distances beyond the cap are lower bounds"))
    return "; ".join(parts)


def caveats(tuned: dict) -> list[str]:
    """What this run's tuned meshes show that the paper's would not: slivers, dropped islands,
    the size floor."""
    out = ["## Caveats measured in this run", ""]
    for key, runs in tuned.items():
        ms = [r["mesh"] for r in runs.values()]
        gmin = [m["quality_gamma"]["min"] for m in ms]
        dropped = [m["geometry"]["islands_dropped"] for m in ms]
        fragments = [m["geometry"].get("fragments_dropped", 0)
                     + m["geometry"].get("islands_lost", 0) for m in ms]
        lost = sorted({k for m in ms for k in m["geometry"].get("members_lost", [])})
        floors = {r["build"]["floor"] for r in runs.values()}
        out.append(f"- {DOMAINS[key].title}: minimum gamma {min(gmin):.3f}-{max(gmin):.3f} "
                   f"(mean {min(m['quality_gamma']['mean'] for m in ms):.3f}-"
                   f"{max(m['quality_gamma']['mean'] for m in ms):.3f}); "
                   f"{min(dropped)}-{max(dropped)} islands dropped by the mesher for their size "
                   "while the size field was computed with them, "
                   f"{min(fragments)}-{max(fragments)} fragments the coast treatment split off "
                   "islands, or islands it peeled to specks, dropped"
                   + (f", set members' islands the treatment left too small to mesh: "
                      f"{', '.join(lost)}" if lost else "")
                   + "; size floor "
                   + ", ".join(f"{f:g} m" for f in sorted(floors))
                   + " (a tenth of a cell), where w / N stops following the width.")
    return out + [""]


# --- main ------------------------------------------------------------------------------------

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="GSHHS crude and grids 6x coarser (seconds; the smoke test)")
    parser.add_argument("--out", type=Path, help="output folder (default out/paper[-quick])")
    parser.add_argument("--only", nargs="+", choices=sorted(DOMAINS), help="some domains only")
    parser.add_argument("--n", nargs="+", type=int, default=list(NS), help="values of N")
    parser.add_argument("--params", nargs="+", choices=PARAMS + VARIANTS,
                        default=list(PARAMS + VARIANTS),
                        help="parameter sets: our tuned ramps, Table 1 as printed read as "
                             "degrees of arc or as km, and those readings with N elements "
                             "across (default: all)")
    parser.add_argument("--max-elements", type=float, default=MAX_ELEMENTS,
                        help="do not mesh a run whose size field predicts more triangles "
                             f"(default {MAX_ELEMENTS:,})")
    parser.add_argument("--build-only", action="store_true", help="no meshes, no figures")
    parser.add_argument("--resume", action="store_true",
                        help="skip the runs whose folder in OUT already holds a finished run of "
                             "the same config")
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite RESULTS.md and the figures from the outputs in OUT")
    parser.add_argument("--write-configs", action="store_true",
                        help="rewrite examples/<domain>[-<params>].toml and stop")
    parser.add_argument("--results", type=Path, default=HERE / "RESULTS.md",
                        help="where to write the results (default examples/RESULTS.md)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(message)s")
    if args.write_configs:
        for p in write_configs():
            print(p)
        return 0
    out = args.out or HERE.parent / "out" / ("paper-quick" if args.quick else "paper")
    all_runs = {}
    for params in args.params:
        all_runs[params] = {}
        for key in args.only or list(DOMAINS):
            runs = {}
            for n in args.n:
                res = run(DOMAINS[key], n, out, args.quick, params, mesh=not args.build_only,
                          reuse=args.report_only, max_elements=args.max_elements,
                          resume=args.resume)
                m = res.get("mesh")
                print(f"{params:11s} {key:10s} N={n:<3d} build {res['build']['total_s']:6.1f} s"
                      f"  predicted {res['predicted']:>12,.0f}"
                      + (f"  triangles {m['triangles']:>8,}  1D+2D "
                         f"{_stage(m, '1D', '2D'):6.1f} s" if m else "")
                      + (f"  refused: {res['refused']}" if "refused" in res else "")
                      + (f"  failed: {res['error']}" if "error" in res else "")
                      + f"  total {total_s(res):6.1f} s", flush=True)
                runs[n] = res
            all_runs[params][key] = runs
    if args.build_only:
        return 0
    tuned = {key: runs for key, runs in all_runs.get("tuned", {}).items()
             if all("mesh" in r for r in runs.values())}
    analysis = {key: analyse(DOMAINS[key], runs, args.quick) for key, runs in tuned.items()}
    folder = HERE / "figures" if not args.quick else out / "figures"
    for key, runs in tuned.items():
        figures(DOMAINS[key], runs, folder, args.quick)
    _write_atomic(out / "analysis.json", json.dumps(
        {k: {str(n): v for n, v in a.items()} for k, a in analysis.items()}, indent=2,
        default=float))
    results = args.results if not args.quick or args.results != HERE / "RESULTS.md" \
        else out / "RESULTS.md"
    command = " ".join(["python examples/paper.py", *(argv if argv is not None else sys.argv[1:])])
    halo = halo_builds(all_runs, out, reuse=args.report_only)
    _write_atomic(results, results_markdown(all_runs, analysis, args.quick, command, halo))
    print(f"wrote {results} and figures in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
