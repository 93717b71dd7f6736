"""Full `build` of a proximity + strait + group config on an N x N grid (default 8000^2):
peak memory per cell (target <= 40 B/cell, issue 2) and time per stage.

The scene is synthetic: two wavy coasts facing each other across a strait, and a group of
random islands. The build runs in a fresh process so that the peak is its own.

    python benchmarks/bench_build.py [--n 8000] [--islands 300]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


sys.path.insert(0, str(Path(__file__).parent))
from common import in_child, machine, table, write_scene  # noqa: E402


def child(cfg, out):
    from rasterfield.pipeline import build
    from rasterfield.config import load_config

    report = build(load_config(cfg), out)
    print(json.dumps(report))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", nargs=2)
    ap.add_argument("--n", type=int, default=8000)
    ap.add_argument("--islands", type=int, default=300)
    args = ap.parse_args()
    if args.child:
        return child(*args.child)
    folder = Path(__file__).parent / "out" / f"build{args.n}"
    folder.mkdir(parents=True, exist_ok=True)
    cfg = write_scene(folder, args.n, args.islands)
    r = in_child(str(Path(__file__)), cfg, folder / "result")
    print(machine())
    cells, work = r["cells"], r["work_cells"]
    peak = r["peak_memory_bytes"]
    print(f"grid {args.n}^2 = {cells:,} cells, with halo {work:,} cells; "
          f"{r['coastlines']['kept']} coastlines, group colours "
          f"{[f.get('colours') for f in r['fields'] if f['criterion'] == 'group']}")
    print(table(["stage", "wall s"], [[k, f"{v:.2f}"] for k, v in r["timings_s"].items()]
                + [["total", f"{r['total_s']:.2f}"]]))
    print(table(["peak memory", "B per grid cell", "B per halo-padded cell", "target"],
                [[f"{peak / 2**30:.2f} GiB", f"{peak / cells:.1f}", f"{peak / work:.1f}",
                  "<= 40 B/cell"]]))
    print(f"size.pos: {r['pos']['cells']:,} quads, max relative error "
          f"{r['pos']['max_rel_error']:.4f}")


if __name__ == "__main__":
    main()
