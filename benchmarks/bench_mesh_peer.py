"""`rasterfield mesh` against gmsh's own fields (issue 10, meshing target), whole processes.

The scene is bench_windows.py's (a 60 x 40 km UTM grid, proximity f_max 20 km, a strait n = 20,
f_max 3 km between a south and a north coast, a group of five islets) at 100 m cells (240,000
cells), with one change that meshing needs: the south and north coasts, open lines there, become
land polygons (each line closed 10 km beyond the grid, south of the south coast and north of the
north coast), since `rasterfield mesh` refuses an open line inside the domain (nothing says which
side is land). The raster fields are the same either way.

Timed, each as a whole process (wall clock, Python start and imports included; and its CPU
time, user + system, the steadier reading on a shared machine), in one run:

a. ``python -m rasterfield.cli -q mesh CONFIG --out FRESH_DIR`` (as it is, with
   ``--no-figures``, and with ``--no-figures --background structured``, the fast path): all
   three fields, a cold output folder (so the build runs too), numba's
   cache warmed by one earlier, untimed run;
b. ``python peer_gmsh_fields.py CONFIG OUT.msh``: gmsh's Distance + MathEval + Threshold fields
   for the proximity and strait fields, on the same coastline file and domain;
c. both again with every size_min and size_max halved (same grid, about 4x the triangles).
   Halved, the strait's 25 m is finer than the 100 m grid resolves, so the build nests
   refinement windows (issue 11) unless the config says ``[grid] finest = 100``; the table
   is for the config as bench_windows writes it, nesting on.

What the peer leaves out, so that the comparison is fair to read: the group criterion (Eq. 18,
nearest plus nearest *different* islet: gmsh's fields cannot express a second-nearest distinct
curve); the strait's cut-off where the nearest coastline of the whole collection is not a strait
coastline (only the d > w_max cut is there, and d_P + d_S >= 2 d makes it idle on this scene);
rasterfield's geometry work (coarsening the coasts against the size field, dropping islands
too small to resolve, mending slivers and narrow inlets, densifying close coastlines); the
Relocate2D optimisation pass; and the build's outputs (size.tif, criteria GeoTIFFs, .pos,
.structured, PNGs) and the mesh report. The peer keeps every coastline point as a gmsh point.

Each process is run ``--repeat`` times (default 3), peer and rasterfield in turn, and the
fastest of each is kept (the VM is shared: one slow run says nothing about the code).

    python benchmarks/bench_mesh_peer.py [--repeat 3]
"""

from __future__ import annotations

import json
import os
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pyogrio
import shapely

sys.path.insert(0, str(Path(__file__).parent))
from bench_windows import Y0, H, write_scene
from common import machine, table, timed_process

RES = 100.0
BEYOND = 10000.0
"""How far beyond the grid (m) the south and north land polygons are closed."""


def land_scene(folder: Path, halve: bool) -> Path:
    """bench_windows's scene with the two coasts as land polygons (scene_land.gpkg) and its
    config pointing there; with ``halve`` every size_min and size_max halved. Returns the
    config path."""
    cfg = write_scene(folder, RES)
    _, _, wkb, fields = pyogrio.raw.read(str(folder / "scene.gpkg"))
    names = fields[0]
    geoms = shapely.from_wkb(wkb)
    for k, name in enumerate(names):
        if name in ("south", "north"):
            xy = shapely.get_coordinates(geoms[k])
            edge = Y0 - BEYOND if name == "south" else Y0 + H + BEYOND
            geoms[k] = shapely.Polygon(np.vstack([xy, [[xy[-1, 0], edge], [xy[0, 0], edge]]]))
    land = folder / "scene_land.gpkg"
    if not land.exists():
        pyogrio.raw.write(str(land), shapely.to_wkb(geoms), [names], fields=["name"],
                          crs="EPSG:32634", driver="GPKG", geometry_type="Unknown")
    text = cfg.read_text().replace('path = "scene.gpkg"', 'path = "scene_land.gpkg"')
    if halve:
        text = re.sub(r"^(size_min|size_max) = (\S+)$",
                      lambda m: f"{m[1]} = {float(m[2]) / 2}", text, flags=re.MULTILINE)
    out = folder / f"scene_land_{'half' if halve else 'base'}.toml"
    out.write_text(text)
    return out


def _stages(timings: dict) -> str:
    return ", ".join(f"{k} {v:.2f}" for k, v in timings.items())


def fastest(cmd, repeat: int, before=None) -> tuple[float, float, str]:
    """The fastest of ``repeat`` runs of ``cmd`` (wall s, its CPU s, standard output);
    ``before()`` runs ahead of each (a fresh output folder)."""
    best = None
    for _ in range(repeat):
        if before is not None:
            before()
        seconds, cpu, _, stdout = timed_process(cmd)
        got = (seconds, cpu, stdout)
        if best is None or got[0] < best[0]:
            best = got
    return best


def main():
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    repeat = ap.parse_args().repeat
    here = Path(__file__).parent
    folder = here / "out" / "mesh_peer"
    folder.mkdir(parents=True, exist_ok=True)
    py = sys.executable
    peer = str(here / "peer_gmsh_fields.py")
    configs = {"base": land_scene(folder, False), "halved": land_scene(folder, True)}
    # untimed: fills numba's cache and the page cache for both
    warm = folder / "warm"
    shutil.rmtree(warm, ignore_errors=True)
    timed_process([py, "-m", "rasterfield.cli", "-q", "mesh", str(configs["base"]), "--out",
                   str(warm)])
    timed_process([py, peer, str(configs["base"]), str(folder / "warm_peer.msh")])
    print(machine())
    print("load average before: %.2f %.2f %.2f" % os.getloadavg())
    print(f"fastest of {repeat} runs of each process")
    rows, stages = [], []
    for label, cfg in configs.items():
        peer_s, peer_cpu, stdout = fastest([py, peer, str(cfg), str(folder / f"peer_{label}.msh")],
                                           repeat)
        peer_tri = int(stdout.split()[-1])
        for flags in ([], ["--no-figures"], ["--no-figures", "--background", "structured"]):
            out = folder / f"rf_{label}{''.join(flags)}"
            rf_s, rf_cpu, _ = fastest([py, "-m", "rasterfield.cli", "-q", "mesh", str(cfg),
                                       "--out", str(out), *flags], repeat,
                                      lambda out=out: shutil.rmtree(out, ignore_errors=True))
            report = json.loads((out / "mesh.json").read_text())
            rows.append([label, f"rasterfield mesh {' '.join(flags)}(3 fields)", f"{rf_s:.2f}",
                         f"{rf_cpu:.2f}", f"{report['triangles']:,}",
                         f"{rf_s / peer_s:.2f}x / {rf_cpu / peer_cpu:.2f}x"])
            stages.append([label, f"mesh.json {' '.join(flags)}", _stages(report["timings_s"]),
                           f"{report['total_s']:.2f}"])
        rows.append([label, "gmsh Distance + MathEval + Threshold (2 fields)", f"{peer_s:.2f}",
                     f"{peer_cpu:.2f}", f"{peer_tri:,}", "1.00x"])
        build = json.loads((out / "build.json").read_text())
        stages.append([label, "build.json (its 'size grid' stage)", _stages(build["timings_s"]),
                       f"{build['total_s']:.2f}"])
    print("load average after: %.2f %.2f %.2f" % os.getloadavg())
    print(table(["sizes", "process", "wall s", "cpu s", "triangles",
                 "rasterfield / peer (wall / cpu)"], rows))
    print(table(["sizes", "rasterfield report", "timings_s", "total_s"], stages))


if __name__ == "__main__":
    main()
