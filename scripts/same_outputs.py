"""Does a change keep `rasterfield demo`'s outputs? Runs the demo at a git revision and with the
working tree, each in its own process, and compares size.tif, fields/, criteria/ cell by cell and
the mesh's triangle count.

    python scripts/same_outputs.py REVISION [--out DIR]

Prints one line per raster (identical, or the largest difference and where) and the triangle
counts; exits 1 if anything differs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import rasterio

ROOT = Path(__file__).resolve().parents[1]


def run_demo(src: Path, out: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(src)}
    subprocess.run([sys.executable, "-m", "rasterfield.cli", "-q", "demo", "--out", str(out)],
                   check=True, env=env, cwd=out.parent, stdout=subprocess.DEVNULL)


def rasters(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*.tif"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("revision", help="git revision to compare the working tree with")
    parser.add_argument("--out", type=Path, help="keep both demo folders here")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        work = args.out or tmp
        work.mkdir(parents=True, exist_ok=True)
        old_tree = tmp / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q",
                        str(old_tree), args.revision], check=True)
        try:
            run_demo(old_tree / "src", work / "before")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(old_tree)], check=True)
        run_demo(ROOT / "src", work / "after")
        before, after = work / "before", work / "after"
        names = rasters(before)
        differ = names != rasters(after)
        if differ:
            print(f"different files: before {names}, after {rasters(after)}")
        for name in names:
            if not (after / name).is_file():
                continue
            with rasterio.open(before / name) as a, rasterio.open(after / name) as b:
                x, y = a.read(1), b.read(1)
                same_grid = a.transform == b.transform and a.crs == b.crs
            if same_grid and x.shape == y.shape and np.array_equal(x, y, equal_nan=True):
                print(f"{name:<28} identical ({x.shape[0]} x {x.shape[1]} cells)")
                continue
            differ = True
            if x.shape != y.shape or not same_grid:
                print(f"{name:<28} DIFFERENT grids: {x.shape} vs {y.shape}")
                continue
            d = np.abs(x.astype(np.float64) - y)
            d[np.isnan(d)] = 0
            k = np.unravel_index(np.argmax(d), d.shape)
            ulp = d[k] / np.spacing(np.float32(abs(x[k]))) if x[k] else np.inf
            print(f"{name:<28} DIFFERENT: {int((x != y).sum())} cells, largest {d[k]:.3g} "
                  f"({ulp:.1f} float32 ulp) at row {k[0]}, col {k[1]}")
        tri = [json.loads((f / "mesh.json").read_text())["triangles"] for f in (before, after)]
        print(f"mesh triangles: before {tri[0]:,}, after {tri[1]:,}")
        differ |= tri[0] != tri[1]
    print("outputs differ" if differ else "outputs identical")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
