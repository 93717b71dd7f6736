"""Nested windows cut where a merged box is mostly empty (issue 11), against the same build with
every merged box whole: time, peak memory and cells, each build in its own process.

The scene: a 400 x 400 km UTM domain cut by one diagonal, wavy coastline (land to the south-east)
on a 1 km base grid, and one proximity field asking for 20 m at the coast (f_max 5 km,
size_max 1 km): under-resolved (size below two cells) along the coast at every level down to
``finest`` = 31.25 m. Every level's band of under-resolved cells is one 8-connected cluster
whose box is the whole domain: at 31.25 m, 12,800^2 = 164 M cells, of which the band holds a
fraction of a percent, and the field's reach (5 km) is small beside it, so the windows are cut
(``rasterfield.nesting.cut_boxes``); the reference sets ``EFFICIENCY`` to 0, so that no box is
cut. Inside the windows both builds give the same sizes (tests/test_nested.py), so the
comparison is of cost only.

    python benchmarks/bench_cut_windows.py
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

X0, Y0, W = 300000.0, 4300000.0, 400000.0


def write_scene(folder: Path) -> Path:
    import pyogrio

    t = np.linspace(-0.1, 1.1, 4000)
    x = X0 + t * W
    y = Y0 + t * W + 3000.0 * np.sin(t * 40)  # the diagonal, wavy
    far = 200000.0
    land = shapely.Polygon([*zip(x, y), (X0 + W + far, Y0 - far)])
    pyogrio.raw.write(str(folder / "coast.gpkg"), shapely.to_wkb(np.array([land], dtype=object)),
                      [np.array(["land"], dtype=object)], fields=["name"], crs="EPSG:32634",
                      driver="GPKG", geometry_type="Polygon")
    cfg = folder / "coast.toml"
    cfg.write_text(f"""
[grid]
crs = "EPSG:32634"
bounds = [{X0}, {Y0}, {X0 + W}, {Y0 + W}]
resolution = 1000.0

[coastlines]
path = "coast.gpkg"
id = "name"

[[fields]]
name = "coast"
criterion = "proximity"
f_min = 0.0
f_max = 5000.0
size_min = 20.0
size_max = 1000.0
""")
    return cfg


def child(config: str, cut: str) -> dict:
    from rasterfield import nesting
    from rasterfield.config import load_config
    from rasterfield.pipeline import size_grid

    if cut == "whole":
        nesting.EFFICIENCY = 0.0  # no box is less full than that: none is cut
    t0 = time.perf_counter()
    result = size_grid(load_config(config))
    seconds = time.perf_counter() - t0
    detail = result.work_cells
    levels = {}
    for w in result.windows:
        levels.setdefault(w.level, [0, 0])
        levels[w.level][0] += 1
        levels[w.level][1] += w.grid.size
    return {"seconds": seconds, "peak_bytes": peak_rss(),
            "window_cells": sum(w.grid.size for w in result.windows),
            "work_cells": detail["total"] + detail.get("nested_windows", {}).get("total", 0),
            "largest": max(w.grid.size for w in result.windows),
            "levels": {str(k): v for k, v in sorted(levels.items())},
            "size_min": float(min(w.size.min() for w in result.windows))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--child", nargs=2)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(child(*args.child)))
        return
    with tempfile.TemporaryDirectory() as tmp:
        cfg = write_scene(Path(tmp))
        runs = {name: in_child(__file__, cfg, name) for name in ("cut", "whole")}
    rows = []
    for name, r in runs.items():
        rows.append([name, f"{r['seconds']:.1f}", f"{r['peak_bytes'] / 2**30:.2f}",
                     f"{r['window_cells'] / 1e6:.1f} M", f"{r['largest'] / 1e6:.1f} M",
                     f"{r['work_cells'] / 1e6:.1f} M",
                     ", ".join(f"{k}: {n} ({c / 1e6:.1f} M)" for k, (n, c) in r["levels"].items()),
                     f"{r['size_min']:.2f}"])
    cut, whole = runs["cut"], runs["whole"]
    rows.append(["whole / cut", f"{whole['seconds'] / cut['seconds']:.1f}x",
                 f"{whole['peak_bytes'] / cut['peak_bytes']:.1f}x",
                 f"{whole['window_cells'] / cut['window_cells']:.1f}x", "",
                 f"{whole['work_cells'] / cut['work_cells']:.1f}x", "", ""])
    print(machine())
    print(f"domain {W / 1000:g} km square, one diagonal coast, proximity 20 m at the coast; base "
          "1000 m, finest 31.25 m")
    print(table(["windows", "build s", "peak GiB", "window cells", "largest window",
                 "work cells", "per level: windows (cells)", "smallest size m"], rows))


if __name__ == "__main__":
    main()
