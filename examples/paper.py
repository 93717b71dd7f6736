"""The paper's three archipelagos: configs, meshes, a Table-2-like table and Figures 3-8.

Terwisscha van Scheltinga, Myers & Pietrzak, "Mesh generation in archipelagos", Ocean Dynamics
62:1217-1228 (2012), Sec. 4: the Aegean Sea, the Indonesian Archipelago and the Canadian Arctic
Archipelago, each meshed with the background (proximity) field alone (N = 0) and with the
archipelago fields of its named regions at N = 5, 10 and 20 elements across.

    python examples/paper.py                  # build + mesh all (about 5 min on 2 cores),
                                              # write RESULTS.md and figures/
    python examples/paper.py --quick          # GSHHS crude, grids 6x coarser, ramps 1.5x
                                              # larger: about 40 s, out/paper-quick only
    python examples/paper.py --only aegean --n 0 10
    python examples/paper.py --report-only    # RESULTS.md and figures/ from existing outputs
    python examples/paper.py --write-configs  # regenerate examples/<domain>.toml (N = 10)

Full settings (see ``DOMAINS``): Aegean GSHHS i on a 0.5 km grid, Indonesia GSHHS i and the
Arctic GSHHS l on 1.5 km grids, the default coarsening (0.5). Where the coast's 1D mesh crosses
itself at narrow inlets the mesher refines there and retries (``boundary_refinement`` in
``mesh.json``).

The committed ``examples/<domain>.toml`` are what :func:`config_text` writes for N = 10 at the
full settings (a test checks that they do not drift); every run writes its own variant into
``OUT/<domain>/n<N>/config.toml`` and builds and meshes it there (``OUT`` defaults to
``out/paper``, or ``out/paper-quick`` with ``--quick``). Meshing reuses a build while its config
is unchanged.

The ramps in ``DOMAINS`` are in km (the paper's Table 1 is read as km; its values could not be
transcribed, so these are ours), written into the configs in metres. On the stereographic grids
(``crs = "stereographic"``) the configs' lengths are true lengths on the sphere.
"""

from __future__ import annotations

import argparse
import json
import logging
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


QUICK_COARSENING = 6.0
"""``--quick`` grids have cells this many times larger than the full ones ..."""

QUICK_SIZES = 1.5
"""... and every ramp length (f and size) is this many times larger: about half the triangles."""

DOMAINS = {
    "aegean": Domain(
        key="aegean", title="Aegean Sea",
        lonlat_bounds=(22.0, 34.8, 29.5, 41.0),
        resolution=500.0, gshhs="i",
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
        resolution=1500.0, gshhs="i",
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
        resolution=1500.0, gshhs="l",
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


def config_text(domain: Domain, n: int, gshhs: str | None = None,
                resolution: float | None = None, sizes: float = 1.0) -> str:
    """The TOML config of a domain with ``n`` elements across (0: the background field only);
    ``sizes`` multiplies every ramp length."""
    resolution = resolution or domain.resolution
    gshhs = gshhs or domain.gshhs
    grid = stereographic_grid(domain, resolution)
    p, a = scaled(domain.proximity, sizes), scaled(domain.archipelago, sizes)
    lines = [
        f"# {domain.title}: the example of Terwisscha van Scheltinga et al. (2012), Sec. 4,",
        f"# with N = {n} elements across" + (" (background field only)." if not n else
                                            " in its refinement regions."),
        "# Written by examples/paper.py (do not edit by hand: edit DOMAINS there and run",
        "# `python examples/paper.py --write-configs`); paper.py derives N = 0, 5, 10, 20.",
        "# Ramps: the paper's Table 1 is read as km (written here in metres). Its values could",
        "# not be transcribed (only the paper's first page was available): these are ours,",
        "# chosen for element counts of the paper's order; see examples/RESULTS.md. On the",
        "# stereographic grid every length in this file is a true length on the sphere.",
        "",
        "[grid]",
        'crs = "stereographic"',
        f"lonlat_bounds = {list(domain.lonlat_bounds)}",
        f"resolution = {float(resolution)!r}",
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
        for r in domain.regions:
            lines += [f"# {r.title}: size = width / {n} (Eq. 13; {r.criterion} width, "
                      f"Eq. {'12' if r.criterion == 'strait' else '18'}),",
                      f"# at most {a.size_max:g} km; cut-off w_max = {n} x {a.f_max:g} km "
                      "(Eq. 19).",
                      "[[fields]]", f'name = "{r.key}"', f'criterion = "{r.criterion}"']
            if r.criterion == "strait":
                lines += [f'port = "{r.port}"', f'starboard = "{r.starboard}"']
            else:
                lines += [f'set = "{r.key}"']
            lines += [f"n = {n}", f"f_min = {_km(a.f_min)}", f"f_max = {_km(a.f_max)}",
                      f"size_min = {_km(a.size_min)}", f"size_max = {_km(a.size_max)}", ""]
    return "\n".join(lines)


def write_configs() -> list[Path]:
    """examples/<domain>.toml for N = 10 at the full settings."""
    paths = []
    for d in DOMAINS.values():
        path = HERE / f"{d.key}.toml"
        path.write_text(config_text(d, COMMITTED_N))
        paths.append(path)
    return paths


# --- runs ------------------------------------------------------------------------------------

def run(domain: Domain, n: int, out: Path, quick: bool, mesh: bool = True,
        reuse: bool = False) -> dict:
    """Build (and mesh) one domain at one N; returns the build and mesh reports.

    With ``reuse`` the reports already in the output folder are read instead (nothing runs)."""
    from rasterfield.pipeline import build
    from rasterfield.config import load_config

    folder = out / domain.key / f"n{n}"
    result = {"domain": domain.key, "n": n, "folder": str(folder)}
    if not reuse:
        folder.mkdir(parents=True, exist_ok=True)
        gshhs = "c" if quick else domain.gshhs
        resolution = domain.resolution * (QUICK_COARSENING if quick else 1.0)
        path = folder / "config.toml"
        text = config_text(domain, n, gshhs, resolution, QUICK_SIZES if quick else 1.0)
        if not path.is_file() or path.read_text() != text:
            path.write_text(text)
        if mesh:
            from rasterfield.meshing import run_mesh

            window = projected_box(domain.regions[0].window,
                                   stereographic_grid(domain, resolution).crs)
            run_mesh(path, folder, background="pos", window=window)
        else:
            build(load_config(path), folder, plot=False)
    if mesh:
        result["mesh"] = json.loads((folder / "mesh.json").read_text())
    result["build"] = json.loads((folder / "build.json").read_text())
    return result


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


def results_markdown(all_runs: dict, analysis: dict, quick: bool) -> str:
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
    return "\n".join([
        "# The paper's examples, rerun with the raster size field",
        "",
        "Written by `python examples/paper.py" + (" --quick" if quick else "") + "` "
        "(pos background, gmsh Frontal-Delaunay, 2-core VM). The tables are this run's; the "
        "last section is prose kept in `examples/paper.py` (`NOTES`), written after the full "
        "run, and cites its numbers.",
        "",
        *summary(all_runs, analysis),
        "## Set-up (Table 1)",
        "",
        *setup,
        "",
        "## Elements and time (Table 2)",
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
        "cell), left out of that ratio: there the raster cannot tell the width.",
        "",
        *regions,
        "",
        "## Figures (like the paper's Figures 3-8)",
        "",
        *pngs,
        "",
        NOTES,
    ]) + "\n"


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


NOTES = """## What matches the paper, and what does not

The paper's own numbers could not be compared: the stored copy of the paper available to this
project shows only its first page, so neither Table 1 (the ramps per domain) nor Table 2 (its
element counts and times) could be transcribed. The ramps above are ours, read as km as the
paper's Table 1 is, and picked so that the element counts are of the paper's order (about 60,000
to 200,000 triangles). What is compared is what the paper claims of its figures.

**Matches.**
- *Element growth with N.* Every domain gains triangles at every step of N (Aegean x3.2,
  Indonesia x3.3, Arctic x1.25 from N = 0 to 20), faster than linearly: the element density in
  the fields grows as N^2 and their reach (where w / N undercuts the background, and the cut-off
  w_max = N f_max) grows with N. Between N = 0 and 5 the gain is small where the straits are
  wide (Nares Strait, about 20-40 km, Jones Sound, 40-80 km: w / 5 is no finer than the 4-6 km
  background near their coasts, hence a median side / (w/N) of 0.35-0.39 there at N = 5).
- *Refinement confined to the regions.* 89% or more of the triangles added lie inside the
  region boxes at N = 10 and 20 (in the Arctic at N = 5 only 256 are added and the share is
  noise); the
  whole-domain figures show the rest of each domain unchanged. What leaks out
  is the cut-off doing what Sec. 3.5 says: a strait or group field acts wherever the nearest
  coastline is one of its sets, and the sets are whole islands (mainland Greece, Euboea, Sumatra,
  Java, Sumbawa, Flores, Ellesmere, Greenland, Devon), so the width criterion reaches along their
  other coasts out to w_max = N f_max. Indonesia's groups hold all of Java, Sumatra, Sumbawa
  and Flores (94% inside at N = 20).
- *Resolution following the width.* Inside the fields the triangle side over w / N has a median
  of 0.88-0.96 at N = 10 and 0.97-0.99 at N = 20 (p95 at most 1.12), and the narrowest sections
  get N elements across where the floor does not cap them (21.4 and about 20 asked at N = 20 in
  the Nares and Jones sections, 20.5 layers counted across Nares; half the edges crossed is
  10-20% more, as expected for triangles that do not line up with the section).

**Does not match, or only partly.**
- *The size floor.* Where w / N falls below the floor (a tenth of a cell: 50 m in the Aegean,
  150 m elsewhere) the size is the floor, not w / N: at islets that nearly touch in GSHHS, and in
  the Euripus, 216 m wide in GSHHS i (11 m at N = 20). The Icarian Sea group at N = 20 gets
  84,000 triangles, 41% of the Aegean mesh, a third of them at the floor; the Euboea and Icarian
  sections ask for 12-13, not 20, elements across. The exact field of the paper follows the
  true gaps down to zero; ours stops at the floor (a finer grid lowers it).
- *Coastline resolution.* GSHHS i for the Aegean and Indonesia, l for the Arctic. These finer
  coasts have inlets narrower than the size at the coast (Ellesmere's fjord mouths about 100 m
  wide under 3-5 km; 9-19 places per Indonesian mesh under 7 km), where the 1D meshes of the
  two shores cross; mesh.py resolves them by spacing the coast points by the gap and capping
  the size with a gmsh Ball field at each remaining crossing (Indonesia: 10-14 places, 2
  retries per mesh; the Arctic: none needed). The finer coast also narrows the straits: islets
  in the Sunda Strait and around Komodo make the narrowest sections 5-7 elements wide where the
  floor (150 m) caps w / N, not N.
- *Islands dropped.* The mesher drops islands smaller than 4 x (smallest size on their coast)^2
  (194-205 of the Aegean's, 2471-2511 of Indonesia's, 336 of the Arctic's: "islands meshed /
  dropped"), but the size
  field was computed with them: a width next to a dropped islet is the width to the islet, and
  the mesh is refined around islets it does not contain (the dark spots without a hole in the
  Sunda Strait figure).
- *Slivers.* Every mesh has a few near-degenerate triangles (minimum gamma 0.000-0.043, while
  the mean is 0.94-0.975), with two or three nodes on the coast at sharp corners of the GSHHS
  coastline.
- *Cliffs at the cut-off.* These configs use no gradation (the paper has none), so the size
  jumps from w / N to the background where the cut-off switches the field off; the figures show
  these steps. `[size] gradation` would smooth them.
- *Times.* The paper timed gmsh evaluating the field at every query point; here the size field
  is precomputed (2-7 s per domain, growing with N through the halo) and gmsh only interpolates
  it (3-20 s for 1D + 2D; Indonesia's many coast points make its geometry and 1D the slowest). The two kinds of time are not comparable.
- *The plane, not the sphere.* The meshes are made in the stereographic plane with the sizes
  multiplied by the scale factor, so triangles have the intended size on the sphere, where the
  paper meshed on the sphere; circumradii above are converted back to true km.
- *Elements across at N = 5.* Nares Strait (20-40 km) and Jones Sound (40-80 km) gain almost
  nothing at N = 5: w / 5 is no finer than the 4-6 km background near their coasts.
"""


# --- main ------------------------------------------------------------------------------------

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="GSHHS crude and grids 6x coarser (seconds; the smoke test)")
    parser.add_argument("--out", type=Path, help="output folder (default out/paper[-quick])")
    parser.add_argument("--only", nargs="+", choices=sorted(DOMAINS), help="some domains only")
    parser.add_argument("--n", nargs="+", type=int, default=list(NS), help="values of N")
    parser.add_argument("--build-only", action="store_true", help="no meshes, no figures")
    parser.add_argument("--report-only", action="store_true",
                        help="rewrite RESULTS.md and the figures from the outputs in OUT")
    parser.add_argument("--write-configs", action="store_true",
                        help="rewrite examples/<domain>.toml and stop")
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
    for key in args.only or list(DOMAINS):
        runs = {}
        for n in args.n:
            res = run(DOMAINS[key], n, out, args.quick, mesh=not args.build_only,
                      reuse=args.report_only)
            m = res.get("mesh")
            print(f"{key:10s} N={n:<3d} build {res['build']['total_s']:6.1f} s"
                  + (f"  triangles {m['triangles']:>8,}  1D+2D {_stage(m, '1D', '2D'):6.1f} s"
                     if m else "") + f"  total {total_s(res):6.1f} s", flush=True)
            runs[n] = res
        all_runs[key] = runs
    if args.build_only:
        return 0
    analysis = {key: analyse(DOMAINS[key], runs, args.quick) for key, runs in all_runs.items()}
    folder = HERE / "figures" if not args.quick else out / "figures"
    for key, runs in all_runs.items():
        figures(DOMAINS[key], runs, folder, args.quick)
    (out / "analysis.json").write_text(json.dumps(
        {k: {str(n): v for n, v in a.items()} for k, a in analysis.items()}, indent=2,
        default=float))
    results = args.results if not args.quick or args.results != HERE / "RESULTS.md" \
        else out / "RESULTS.md"
    results.write_text(results_markdown(all_runs, analysis, args.quick))
    print(f"wrote {results} and figures in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
