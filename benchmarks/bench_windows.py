"""Per-field windows and source-bounded halos (issue 10): the scene of the issue, built with the
full halo (before: ``RASTERFIELD_FULL_HALO=1``) and with windows (after), next to a plain scipy
script (``baseline_scipy.py``), each as a whole process, in one run.

The scene: a 60 x 40 km UTM grid; a south and a north coast running across it and 5 km beyond
its east and west edges; a group of five islets in a 16 x 12 km box; fields proximity
(f_max 20 km), strait south/north (n = 20, f_max 3 km, so w_max = 60 km) and group (n = 5,
f_max 1 km). The full halo is 60 km; no coastline lies more than 5 km beyond the grid.

    python benchmarks/bench_windows.py [--res 20 10]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pyogrio
import shapely

sys.path.insert(0, str(Path(__file__).parent))
from common import machine, table, timed_process  # noqa: E402

X0, Y0, W, H = 400000.0, 4400000.0, 60000.0, 40000.0


def write_scene(folder: Path, res: float) -> Path:
    """The coastlines (scene.gpkg, once) and the config at ``res`` metres (scene_<res>.toml)."""
    rng = np.random.default_rng(10)
    x = np.linspace(X0 - 5000, X0 + W + 5000, 400)
    south = np.column_stack([x, Y0 + 8000 + 1500 * np.sin((x - X0) / 7000)])
    north = np.column_stack([x, Y0 + 32000 + 1200 * np.cos((x - X0) / 5000)])
    geoms = [shapely.LineString(south), shapely.LineString(north)]
    names = ["south", "north"]
    box = (X0 + 22000, Y0 + 14000, X0 + 38000, Y0 + 26000)  # 16 x 12 km
    for k in range(5):
        cx, cy = rng.uniform(box[:2], box[2:])
        geoms.append(shapely.Point(cx, cy).buffer(rng.uniform(300, 900), quad_segs=16))
        names.append(f"islet{k}")
    path = folder / "scene.gpkg"
    if not path.exists():
        pyogrio.raw.write(str(path), shapely.to_wkb(np.array(geoms, dtype=object)),
                          [np.array(names, dtype=object)], fields=["name"], crs="EPSG:32634",
                          driver="GPKG", geometry_type="Unknown")
    cfg = folder / f"scene_{res:g}.toml"
    islets = ", ".join(f'"{n}"' for n in names[2:])
    cfg.write_text(f"""
[grid]
crs = "EPSG:32634"
bounds = [{X0}, {Y0}, {X0 + W}, {Y0 + H}]
resolution = {res}

[coastlines]
path = "scene.gpkg"
id = "name"

[sets.port]
ids = ["south"]
[sets.starboard]
ids = ["north"]
[sets.islets]
ids = [{islets}]

[[fields]]
name = "coast"
criterion = "proximity"
f_min = 0.0
f_max = 20000.0
size_min = 100.0
size_max = 2000.0

[[fields]]
name = "strait"
criterion = "strait"
port = "port"
starboard = "starboard"
n = 20
f_min = 0.0
f_max = 3000.0
size_min = 50.0
size_max = 2000.0

[[fields]]
name = "islets"
criterion = "group"
set = "islets"
n = 5
f_min = 0.0
f_max = 1000.0
size_min = 50.0
size_max = 2000.0
""")
    return cfg


def run(cmd, env=None) -> tuple[float, int, float]:
    """Wall time (s), peak resident memory (bytes) and CPU time (user + system, s) of a whole
    process."""
    seconds, cpu, peak, _ = timed_process(cmd, env)
    return seconds, peak, cpu


def _same_tif(a: Path, b: Path) -> bool:
    import rasterio

    with rasterio.open(a) as fa, rasterio.open(b) as fb:
        return bool(np.array_equal(fa.read(1), fb.read(1)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--res", type=float, nargs="+", default=[20.0])
    ap.add_argument("--no-full-halo", action="store_true",
                    help="leave out the 'before' build (the full halo: 2-4x the others' time)")
    args = ap.parse_args()
    folder = Path(__file__).parent / "out" / "windows"
    folder.mkdir(parents=True, exist_ok=True)
    py = sys.executable
    # the interpreter with what a build imports, before any grid exists
    _, base, _ = run([py, "-c", "import rasterfield.pipeline, rasterfield.inputs, rasterfield._fh, "
                   "rasterfield.io.geotiff, rasterfield.io.pos, rasterfield.plot, scipy.ndimage"])
    print(machine())
    print("load average before: %.2f %.2f %.2f" % os.getloadavg())
    print(f"interpreter after imports: {base / 2**20:.0f} MiB resident")
    rows, fields_rows = [], []
    for res in args.res:
        cfg = write_scene(folder, res)
        results = {}
        builds = (("after (windows)", {}),) if args.no_full_halo else (
            ("before (full halo)", {"RASTERFIELD_FULL_HALO": "1"}), ("after (windows)", {}))
        for label, env in builds:
            out = folder / f"build_{res:g}_{'full' if env else 'win'}"
            shutil.rmtree(out, ignore_errors=True)
            seconds, peak, cpu = run([py, "-m", "rasterfield.cli", "-q", "build", str(cfg),
                                      "--out", str(out)], env)
            r = json.loads((out / "build.json").read_text())
            results[label] = (seconds, peak, cpu, r)
        # the baseline as a user runs it, and with numpy's hugepage advice off as the CLI
        # turns it off for itself (rasterfield._process): both are fair readings
        scipy = {}
        for label, env in (("plain scipy (no halo)", {}),
                           ("plain scipy, NUMPY_MADVISE_HUGEPAGE=0",
                            {"NUMPY_MADVISE_HUGEPAGE": "0"})):
            out = folder / f"scipy_{res:g}"
            shutil.rmtree(out, ignore_errors=True)
            scipy[label] = run([py, str(Path(__file__).parent / "baseline_scipy.py"), str(cfg),
                                str(out)], env)
        scipy_s = [v[0] for v in scipy.values()]
        cells = results["after (windows)"][3]["cells"]
        for label, (seconds, peak, cpu, r) in results.items():
            d = r["work_cells_detail"]
            rows.append([f"{res:g} m", f"{cells / 1e6:.1f} M", label,
                         f"{r['work_cells'] / 1e6:.1f} M ({r['work_cells'] / cells:.2f}x)",
                         f"{d['largest'] / cells:.2f}x", f"{seconds:.1f}", f"{cpu:.1f}",
                         f"{peak / 2**30:.2f}", f"{(peak - base) / cells:.0f}",
                         " / ".join(f"{s / seconds:.2f}x" for s in scipy_s)])
            for f in r["fields"]:
                stage = f"field {f['name']!r} ({f['criterion']})"
                fields_rows.append([f"{res:g} m", label, f["name"],
                                    f"{f['work_cells'] / 1e6:.2f} M",
                                    f"{r['timings_s'][stage]:.2f}"])
            fields_rows.append([f"{res:g} m", label, "distance to all",
                                f"{d['distance_to_all']['cells'] / 1e6:.2f} M",
                                f"{sum(v for k, v in r['timings_s'].items() if 'all coast' in k):.2f}"])
        for label, (seconds, peak, cpu) in scipy.items():
            rows.append([f"{res:g} m", f"{cells / 1e6:.1f} M", label, "-", "-", f"{seconds:.1f}",
                         f"{cpu:.1f}", f"{peak / 2**30:.2f}", f"{(peak - base) / cells:.0f}", "-"])
        if not args.no_full_halo:
            same = _same_tif(folder / f"build_{res:g}_win" / "size.tif",
                             folder / f"build_{res:g}_full" / "size.tif")
            speedup = results["before (full halo)"][0] / results["after (windows)"][0]
            print(f"{res:g} m: windows {speedup:.2f}x faster than the full halo; size.tif "
                  f"{'identical' if same else 'DIFFERENT'}")
    print("load average after: %.2f %.2f %.2f" % os.getloadavg())
    print(table(["res", "grid", "build", "work cells (x grid)", "largest array (x grid)",
                 "wall s (process)", "cpu s", "peak GiB", "B/cell above imports",
                 "scipy s / this s (as run / advice off)"], rows))
    print(table(["res", "build", "field", "work cells", "field s"], fields_rows))


if __name__ == "__main__":
    main()
