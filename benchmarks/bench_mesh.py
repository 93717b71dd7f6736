"""`rasterfield mesh` with each background field on the same config and machine, and gmsh's own
Distance + Threshold fields for the proximity part alone.

The scene is the bundled Euboea demo (GSHHS f coastlines, proximity + Euripus strait + Northern
Sporades group) on an N x N grid (default 4000^2, 44 m cells). Every measurement runs in a fresh
process so that its peak memory is its own; the build runs once and the meshes reuse it. Goal
(issue 3): the `pos` path within 1.3x of `structured` on a 4000^2 grid.

    python benchmarks/bench_mesh.py [--n 4000] [--no-exact]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import in_child, machine, table  # noqa: E402

# A square inside the demo's coastline box (the GeoJSON is clipped to 22.5-24.8 E, 37.8-39.45 N)
BOUNDS = (651000.0, 4191000.0, 827000.0, 4367000.0)
FIELDS = """
[[fields]]
name = "coast"
criterion = "proximity"
f_min = 0.0
f_max = 20000.0
size_min = 300.0
size_max = 5000.0
"""
WIDTH_FIELDS = """
[[fields]]
name = "euripus"
criterion = "strait"
port = "mainland"
starboard = "euboea"
n = 10
f_min = 100.0
f_max = 3000.0
size_min = 100.0
size_max = 3000.0

[[fields]]
name = "islands"
criterion = "group"
set = "islands"
n = 5
f_min = 100.0
f_max = 3000.0
size_min = 100.0
size_max = 3000.0
"""
MESH_STAGES = ("geometry", "exact field", "load background", "1D", "2D", "write")


def write_config(folder: Path, n: int, proximity_only: bool) -> Path:
    coast = resources.files("rasterfield") / "data" / "euboea.geojson"
    xmin, ymin, xmax, ymax = BOUNDS
    cfg = folder / ("proximity.toml" if proximity_only else "full.toml")
    cfg.write_text(f"""
[grid]
crs = "EPSG:32634"
bounds = [{xmin}, {ymin}, {xmax}, {ymax}]
resolution = {(xmax - xmin) / n}

[coastlines]
path = "{coast}"
id = "name"

[sets.mainland]
ids = ["mainland"]
[sets.euboea]
ids = ["Euboea"]
[sets.islands]
within = [705500.0, 4326000.0, 767100.0, 4363000.0]
{FIELDS}{"" if proximity_only else WIDTH_FIELDS}""")
    return cfg


def child(kind, cfg, out):
    if kind == "build":
        from rasterfield.pipeline import build
        from rasterfield.config import load_config

        r = build(load_config(cfg), out)
        print(json.dumps({"total_s": r["total_s"], "peak": r["peak_memory_bytes"],
                          "pos_quads": r["pos"]["cells"], "cells": r["cells"]}))
    elif kind == "threshold":
        print(json.dumps(_threshold(cfg, out)))
    else:
        from rasterfield.meshing import run_mesh

        r = run_mesh(cfg, out, background=kind)
        print(json.dumps({"stages": r["timings_s"], "total_s": r["total_s"],
                          "triangles": r["triangles"], "peak": r["peak_memory_bytes"],
                          "conformity": r["size_conformity"]["median"],
                          "quality": r["quality_gamma"]["mean"]}))


def _threshold(cfg, out):
    from rasterfield.config import load_config
    from rasterfield.geometry import sea_geometry
    from rasterfield.grid import bilinear
    from rasterfield.gmsh_driver import mesh_sea
    from rasterfield.inputs import prepare
    from rasterfield.io.geotiff import read_geotiff
    from rasterfield.mesh_report import size_conformity
    from rasterfield.timing import Timings, peak_memory

    t0 = time.perf_counter()
    config = load_config(cfg)
    size, grid = read_geotiff(Path(out) / "size.tif")
    timings = Timings()
    with timings.stage("geometry"):
        geometry = sea_geometry(prepare(config).coastlines, size, grid)
    mesh = mesh_sea(geometry, size, grid, Path(out) / "threshold.msh", background="threshold",
                    timings=timings, proximity=config.fields[0])
    return {"stages": timings.stages, "total_s": time.perf_counter() - t0,
            "triangles": len(mesh.triangles), "peak": peak_memory(),
            "conformity": size_conformity(mesh.xy, mesh.edges(),
                                           lambda x, y: bilinear(size, grid, x, y))["median"],
            "quality": float(mesh.quality.mean())}


def _row(name, build_s, r):
    mesh_s = sum(r["stages"].get(k, 0.0) for k in MESH_STAGES)
    return [name, f"{build_s:.1f}" if build_s is not None else "-", f"{mesh_s:.1f}",
            f"{r['total_s']:.1f}", f"{(build_s or 0) + r['total_s']:.1f}",
            f"{r['triangles']:,}", f"{r['conformity']:.3f}", f"{r['quality']:.3f}",
            f"{r['peak'] / 2**20:.0f}"]


HEADERS = ["background", "build s", "mesh s (geometry..write)", "run_mesh s (reusing build)",
           "build + mesh s", "triangles", "conformity median", "mean gamma", "peak MiB"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", nargs=3)
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--no-exact", action="store_true")
    args = ap.parse_args()
    if args.child:
        return child(*args.child)
    here = str(Path(__file__))
    folder = Path(__file__).parent / "out" / f"mesh{args.n}"
    folder.mkdir(parents=True, exist_ok=True)
    print(machine())

    full, prox = write_config(folder, args.n, False), write_config(folder, args.n, True)
    b = in_child(here, "build", full, folder / "full")
    print(f"grid {args.n}^2 = {b['cells']:,} cells; size.pos {b['pos_quads']:,} quads; build "
          f"{b['total_s']:.1f} s, peak {b['peak'] / 2**20:.0f} MiB")
    kinds = ["pos", "structured"] + ([] if args.no_exact else ["exact"])
    rows, results = [], {}
    for kind in kinds:
        results[kind] = in_child(here, kind, full, folder / "full")
        rows.append(_row(kind, b["total_s"], results[kind]))
    print("\nproximity + strait + group (the demo's fields, proximity size_min 300 m)")
    print(table(HEADERS, rows))

    bp = in_child(here, "build", prox, folder / "proximity")
    rows = []
    for kind in ("pos", "structured", "threshold"):
        r = in_child(here, kind, prox, folder / "proximity")
        rows.append(_row("gmsh Distance + Threshold" if kind == "threshold" else kind,
                         None if kind == "threshold" else bp["total_s"], r))
        results[f"proximity {kind}"] = r
    print("\nproximity field alone (Distance + Threshold needs no build)")
    print(table(HEADERS, rows))

    def seconds(r, stages=MESH_STAGES):
        return sum(r["stages"].get(k, 0.0) for k in stages)

    gmsh_stages = ("load background", "1D", "2D", "write")
    for name, build_s in (("", b["total_s"]), ("proximity ", bp["total_s"])):
        pos, structured = results[f"{name}pos"], results[f"{name}structured"]
        print(f"\n{name or 'full config '}pos / structured: gmsh stages (load, 1D, 2D, write) "
              f"{seconds(pos, gmsh_stages) / seconds(structured, gmsh_stages):.2f}x, mesh "
              f"stages (geometry..write) {seconds(pos) / seconds(structured):.2f}x, build + "
              f"run_mesh {(build_s + pos['total_s']) / (build_s + structured['total_s']):.2f}x "
              "(goal <= 1.3x)")


if __name__ == "__main__":
    main()
