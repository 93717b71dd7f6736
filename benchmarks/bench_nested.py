"""Nested refinement windows (issue 11) against a uniform fine grid, for the same elements
across a narrow strait: time, peak memory and cells, side by side, each build in its own
process.

The scene: a 200 x 150 km UTM domain; two landmasses, south and north, whose coasts run 40 km
apart but close to a strait 180 m wide and 6 km long in the middle; a few islands; fields
proximity (f_max 20 km) and the strait (n = 10, f_min = size_min = 0, f_max 3 km). The nested
build has a 1 km base grid and ``finest`` = 62.5 m (4 levels); the uniform build is the whole
domain at 62.5 m, nesting off: inside the windows both give the same sizes
(tests/test_nested.py), so the same elements across.

    python benchmarks/bench_nested.py [--finest 62.5]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import shapely

sys.path.insert(0, str(Path(__file__).parent))
from common import in_child, machine, peak_rss, table  # noqa: E402

X0, Y0, W, H = 400000.0, 4400000.0, 200000.0, 150000.0
GAP = 180.0


def write_polygons(path: Path, geoms, names) -> None:
    import pyogrio

    pyogrio.raw.write(str(path), shapely.to_wkb(np.asarray(geoms, dtype=object)),
                      [np.array(names, dtype=object)], fields=["name"], crs="EPSG:32634",
                      driver="GPKG", geometry_type="Polygon")


def write_scene(folder: Path, base: float, finest: float) -> Path:
    """The coastlines and a config with a ``base`` grid and ``finest`` (CRS units)."""
    xm, ym = X0 + W / 2, Y0 + H / 2
    x = np.linspace(X0 - 30000, X0 + W + 30000, 600)
    # the coasts bulge towards the middle, where the strait is GAP wide over 6 km
    bulge = 20000 - (20000 - GAP / 2) * np.exp(-((x - xm) / 9000) ** 4)
    south = np.column_stack([x, ym - bulge])
    north = np.column_stack([x, ym + bulge])
    land_s = shapely.Polygon([*south, (x[-1], Y0 - 30000), (x[0], Y0 - 30000)])
    land_n = shapely.Polygon([*north, (x[-1], Y0 + H + 30000), (x[0], Y0 + H + 30000)])
    rng = np.random.default_rng(4)
    isles = [shapely.Point(p).buffer(r, quad_segs=8) for p, r in
             zip(rng.uniform([X0 + 10000, ym - 12000], [X0 + W - 10000, ym + 12000], (8, 2)),
                 rng.uniform(300, 1500, 8))
             if abs(p[0] - xm) > 20000]
    write_polygons(folder / "scene.gpkg", [land_s, land_n, *isles],
                ["south", "north", *[f"isle{k}" for k in range(len(isles))]])
    cfg = folder / f"scene_{base:g}_{finest:g}.toml"
    cfg.write_text(f"""
[grid]
crs = "EPSG:32634"
bounds = [{X0}, {Y0}, {X0 + W}, {Y0 + H}]
resolution = {base}
finest = {finest}

[coastlines]
path = "scene.gpkg"
id = "name"

[sets.south]
ids = ["south"]

[sets.north]
ids = ["north"]

[[fields]]
name = "coast"
criterion = "proximity"
f_min = 0.0
f_max = 20000.0
size_min = 500.0
size_max = 5000.0

[[fields]]
name = "strait"
criterion = "strait"
port = "south"
starboard = "north"
n = 10
f_min = 0.0
f_max = 3000.0
size_min = 0.0
size_max = 3000.0
""")
    return cfg


def child(config: str) -> dict:
    from rasterfield.config import load_config
    from rasterfield.pipeline import size_grid

    t0 = time.perf_counter()
    result = size_grid(load_config(config))
    seconds = time.perf_counter() - t0
    xm, ym = X0 + W / 2, Y0 + H / 2
    # the size at the middle of the strait, from the finest level that holds it
    from rasterfield.nesting import composite

    levels = [(result.size, result.grid)] + [(w.size, w.grid) for w in result.windows]
    size_mid = float(composite(levels, np.array([xm]), np.array([ym]))[0])
    detail = result.work_cells
    return {"seconds": seconds, "peak_bytes": peak_rss(), "grid_cells": result.grid.size,
            "window_cells": sum(w.grid.size for w in result.windows),
            "work_cells": detail["total"] + detail.get("nested_windows", {}).get("total", 0),
            "levels": max((w.level for w in result.windows), default=0),
            "windows": len(result.windows), "size_mid": size_mid,
            "across_mid": GAP / size_mid}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", nargs=1)
    parser.add_argument("--finest", type=float, default=62.5)
    parser.add_argument("--base", type=float, default=1000.0)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(args.child[0])))
        return
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        nested = in_child(__file__, write_scene(folder, args.base, args.finest))
        uniform = in_child(__file__, write_scene(folder, args.finest, args.finest))
    rows = []
    for name, r in (("nested", nested), ("uniform", uniform)):
        rows.append([name, f"{r['seconds']:.1f}", f"{r['peak_bytes'] / 2**20:.0f}",
                     f"{r['grid_cells']:,}", f"{r['window_cells']:,}", f"{r['work_cells']:,}",
                     str(r["levels"]), f"{r['size_mid']:.2f}", f"{r['across_mid']:.2f}"])
    rows.append(["uniform / nested", f"{uniform['seconds'] / nested['seconds']:.1f}x",
                 f"{uniform['peak_bytes'] / nested['peak_bytes']:.1f}x",
                 f"{uniform['grid_cells'] / nested['grid_cells']:.0f}x", "",
                 f"{uniform['work_cells'] / nested['work_cells']:.1f}x", "", "", ""])
    print(machine())
    print(f"domain {W / 1000:g} x {H / 1000:g} km, strait {GAP:g} m wide, n = 10; base "
          f"{args.base:g} m, finest {args.finest:g} m")
    print(table(["build", "time s", "peak MiB", "grid cells", "window cells", "work cells",
                 "levels", "size mid m", "across mid"], rows))


if __name__ == "__main__":
    main()
