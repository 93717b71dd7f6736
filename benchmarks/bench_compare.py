"""Raster against exact, side by side on the same points, on an N x N grid (default 2000^2).

The scene: two wavy coasts facing each other across a strait ~120 cells wide (inside the strait's
w_max, so it is not saturated), and random islands north of it; those that stay south of the
group's box belong to no set (rocks for both width fields). Three fields: proximity, strait, group.

Runs `run_compare` at every cell centre (what the raster gives: the whole field), then at random
points, and the exact evaluator without its search reduction on a few points. The raster side is
warmed up first (numba loads its compiled transforms once per process).
Issue 4's expectation: the raster side >= 100x faster at 2000^2.

    python benchmarks/bench_compare.py [--n 2000] [--islands 300] [--points 1000000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


sys.path.insert(0, str(Path(__file__).parent))
from common import machine, peak_rss, table, write_scene  # noqa: E402

RES = 10.0


def main():
    from rasterfield.comparison import format_table, run_compare, sample_points
    from rasterfield.inputs import prepare
    from rasterfield.pipeline import size_grid
    from rasterfield.config import load_config
    from rasterfield.exact import ExactField

    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--islands", type=int, default=300)
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--full-search-points", type=int, default=20_000)
    args = ap.parse_args()
    folder = Path(__file__).parent / "out" / f"compare{args.n}"
    folder.mkdir(parents=True, exist_ok=True)
    # one level: the raster side is the base grid (size_min 0 would nest everywhere)
    cfg = write_scene(folder, args.n, args.islands, res=RES, gap=0.06, wave=0.01,
                      islands_from=0.40, group_from=0.42, coast_size_min=0.0, finest=RES)
    size_grid(load_config(cfg))  # warm-up

    print(machine())
    rows = []
    for label, kwargs in ((f"every cell centre ({args.n}^2)", {"grid_step": 1}),
                          (f"{args.points:,} random points", {"points": args.points})):
        report = run_compare(cfg, folder / f"out-{next(iter(kwargs))}", **kwargs)
        print(f"\n## {label}\n{format_table(report)}")
        t = report["seconds"]
        rows.append([label, f"{report['sampling']['points']:,}", f"{t['raster']:.2f}",
                     f"{t['exact']:.2f}", f"{report['ratio_exact_over_raster']:.1f}",
                     f"{report['microseconds_per_point']['exact']:.2f}"])

    inputs = prepare(load_config(cfg))
    pts, _ = sample_points(inputs.grid, points=args.full_search_points, seed=1)
    timing = {}
    for reduce in (True, False):
        t0 = time.perf_counter()
        ExactField.from_inputs(inputs, reduce=reduce).evaluate(pts)
        timing[reduce] = time.perf_counter() - t0
    print(f"\nexact evaluator on {len(pts):,} random points: {timing[True]:.2f} s with the "
          f"search reduction, {timing[False]:.2f} s without ({timing[False] / timing[True]:.1f}x)")
    print("\n" + table(["points", "n", "raster s (EDT grids + lookup)", "exact s",
                        "exact / raster", "exact us/point"], rows))
    print(f"peak memory {peak_rss() / 2**30:.2f} GiB")


if __name__ == "__main__":
    main()
