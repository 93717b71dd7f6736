"""A plain scipy build of the same three fields as a rasterfield config (proximity, strait,
group): what a user writes in an afternoon, the baseline of ``bench_windows.py``.

One ``scipy.ndimage.distance_transform_edt`` per coastline on the grid itself (no halo, so less
exact near the edges: a coastline beyond the grid is not seen), the paper's formulas and cut-off
(Eq. 8, 12, 18, 19) in numpy, the linear ramps, the minimum, and ``size.tif`` plus one GeoTIFF per
criterion written with rasterio.

    python benchmarks/baseline_scipy.py CONFIG.toml OUT_DIR
"""

from __future__ import annotations

import sys
import tomllib
from pathlib import Path

import numpy as np
import pyogrio
import rasterio
import shapely
from affine import Affine
from rasterio import features
from scipy import ndimage


def ramp(f, f_min, f_max, size_min, size_max):
    t = np.clip((f - f_min) / (f_max - f_min), 0.0, 1.0)
    return (size_min + t * (size_max - size_min)).astype(np.float32)


def write(path, a, transform, crs):
    with rasterio.open(path, "w", driver="GTiff", width=a.shape[1], height=a.shape[0], count=1,
                       dtype="float32", crs=crs, transform=transform, tiled=True,
                       compress="deflate") as dst:
        dst.write(a.astype(np.float32), 1)


def main(cfg_path, out):
    cfg_path, out = Path(cfg_path), Path(out)
    cfg = tomllib.loads(cfg_path.read_text())
    g = cfg["grid"]
    xmin, ymin, xmax, ymax = g["bounds"]
    r = g["resolution"]
    shape = (round((ymax - ymin) / r), round((xmax - xmin) / r))
    transform = Affine(r, 0, xmin, 0, -r, ymax)
    _, _, geometry, fields = pyogrio.raw.read(cfg_path.parent / cfg["coastlines"]["path"])
    names = list(fields[0])
    lines = [g.boundary if g.geom_type == "Polygon" else g
             for g in shapely.from_wkb(geometry)]

    def edt(k):
        mask = features.rasterize([(lines[k], 1)], out_shape=shape, transform=transform,
                                  all_touched=True, dtype=np.uint8)
        if not mask.any():
            return np.full(shape, np.inf, np.float32)
        return (ndimage.distance_transform_edt(mask == 0) * r).astype(np.float32)

    sets = {name: [names.index(i) for i in s["ids"]] for name, s in cfg["sets"].items()}
    wanted = sorted({k for s in sets.values() for k in s})
    d, d_all = {}, np.full(shape, np.inf, np.float32)
    first = second = None  # nearest and second nearest coastline of the group
    group = next(f for f in cfg["fields"] if f["criterion"] == "group")
    for k in range(len(lines)):
        dk = edt(k)
        np.minimum(d_all, dk, out=d_all)
        if k in sets[group["set"]]:
            if first is None:
                first, second = dk.copy(), np.full(shape, np.inf, np.float32)
            else:
                second = np.minimum(second, np.maximum(first, dk))
                np.minimum(first, dk, out=first)
        if k in wanted:
            d[k] = dk
    size = np.full(shape, np.inf, np.float32)
    out.mkdir(parents=True, exist_ok=True)
    for f in cfg["fields"]:
        if f["criterion"] == "proximity":
            crit = np.minimum(d_all, f["f_max"])
        elif f["criterion"] == "strait":
            dp = np.min([d[k] for k in sets[f["port"]]], axis=0)
            ds = np.min([d[k] for k in sets[f["starboard"]]], axis=0)
            crit = np.minimum((dp + ds) / f["n"], f["f_max"])
            crit[(d_all < np.minimum(dp, ds)) | (d_all > f["n"] * f["f_max"])] = f["f_max"]
        else:
            crit = np.minimum((first + second) / f["n"], f["f_max"])
            crit[(d_all < first) | (d_all > f["n"] * f["f_max"])] = f["f_max"]
        write(out / f"criterion_{f['name']}.tif", crit, transform, g["crs"])
        np.minimum(size, ramp(crit, f["f_min"], f["f_max"], f["size_min"], f["size_max"]),
                   out=size)
    write(out / "size.tif", size, transform, g["crs"])


if __name__ == "__main__":
    main(*sys.argv[1:3])
