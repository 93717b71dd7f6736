"""A tiled build (issue 15) of a grid the one-process build refuses by its memory check, on a
LocalCluster of 2 worker processes, against a one-process build at 10000^2 in the same run.

The scene is bench_build's (two wavy coasts across a strait, a group of islands; proximity +
strait + group), with the islands at the same density on both grids; both builds nest (the
default ``[grid] finest``) and settle small islands, the tiled one in rounds of tile tasks
(printed: each round's tasks and per-task seconds). Reported: wall time,
cells per second, peak memory of the client and of each worker (the largest and median tile,
and each worker process's peak), and the tiles. The tiled build writes only ``--outputs``
(default size.tif: at 30000^2 size.structured alone is 7.2 GB); the one-process build writes
everything it writes, so its time is also given without the outputs the tiled one skips.

    python benchmarks/bench_tiles.py [--n 30000] [--ref 10000] [--tile 5000] [--workers 2]
                                     [--outputs size.tif,size.pos]

To run the tiled build on a cluster instead, give the child a Client of it, e.g. with
dask-jobqueue: ``SLURMCluster(cores=2, memory="8GB", processes=1).scale(jobs=16)`` then
``Client(cluster)``, or ``--scheduler tcp://host:8786`` for a running scheduler. Every worker
must read the scene files at the same paths (a shared folder).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import in_child, machine, table, write_scene  # noqa: E402

ISLANDS_PER_8000 = 300  # bench_build's density: 300 islands on an 8000^2 grid of 10 m


def one_process(cfg, out):
    from rasterfield.config import load_config
    from rasterfield.pipeline import build

    print(json.dumps(build(load_config(cfg), out)))


def tiled(cfg, out, tile, workers, outputs, scheduler):
    from distributed import Client, LocalCluster

    from rasterfield.config import load_config
    from rasterfield.tiles import write_tiled_build
    from rasterfield.transaction import writing

    config = load_config(cfg)
    cluster = None
    if scheduler == "-":
        cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        with writing(out, owns=lambda p: True) as stage:
            report = write_tiled_build(config, stage, int(tile), client=client,
                                       outputs=outputs.split(","), plot=False)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    print(json.dumps(report))


def seam_cost(size_tif, sides, tolerance=0.01):
    """Quadrangles of size.pos as one quadtree against one per tile, on a built size grid."""
    from rasterfield.grid import Box
    from rasterfield.io.geotiff import read_geotiff
    from rasterfield.io.pos import _padded_lattice, _quadtree, tile_quads
    from rasterfield.tiles import tile_boxes

    values, grid = read_geotiff(size_tif)
    whole = _quadtree(*_padded_lattice(values, grid), tolerance)[0].size
    rows = [["one quadtree", f"{whole:,}", "1.000"]]
    for side in sides:
        count = 0
        for b in tile_boxes(grid, side):
            ext = Box(b.row0, min(b.row1 + 1, grid.ny), b.col0, min(b.col1 + 1, grid.nx))
            count += len(tile_quads(values[grid.box.slices(ext)], grid, b, tolerance)[0])
        rows.append([f"tiles of {side}^2", f"{count:,}", f"{count / whole:.3f}"])
    return table([f"size.pos of {grid.ny}^2", "quadrangles", "ratio"], rows)


def refusal(cfg) -> str:
    """The one-process build's memory check on the big grid: its message, or '' if it
    would run."""
    from rasterfield.config import load_config
    from rasterfield.grid import GridError
    from rasterfield.inputs import prepare

    try:
        prepare(load_config(cfg))
    except GridError as exc:
        return str(exc)
    return ""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--child", nargs="+")
    ap.add_argument("--n", type=int, default=30000)
    ap.add_argument("--ref", type=int, default=10000)
    ap.add_argument("--tile", type=int, default=5000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--outputs", default="size.tif")
    ap.add_argument("--seams", nargs="+", type=int, default=[5000, 2500, 1000],
                    help="tile sides at which the seam cost of size.pos is measured on the "
                    "one-process size grid")
    ap.add_argument("--seams-only", action="store_true",
                    help="only measure the seam cost, on the last run's one-process size.tif")
    ap.add_argument("--scheduler", default="-", help="a dask scheduler address; default a "
                    "LocalCluster of --workers processes")
    args = ap.parse_args()
    if args.child:
        kind, *rest = args.child
        return one_process(*rest) if kind == "one" else tiled(*rest)
    base = Path(__file__).parent / "out"
    scenes = {}
    for n in (args.ref, args.n):
        folder = base / f"tiles{n}"
        folder.mkdir(parents=True, exist_ok=True)
        scenes[n] = (write_scene(folder, n, round(ISLANDS_PER_8000 * (n / 8000) ** 2)), folder)
    if args.seams_only:
        return print(seam_cost(scenes[args.ref][1] / "one" / "size.tif", args.seams))
    refused = refusal(scenes[args.n][0])
    if not refused:
        print(f"warning: the one-process build would run {args.n}^2 here; choose a larger --n")
    one = in_child(__file__, "one", scenes[args.ref][0], scenes[args.ref][1] / "one")
    big = in_child(__file__, "tiled", scenes[args.n][0], scenes[args.n][1] / "tiled",
                   args.tile, args.workers, args.outputs, args.scheduler)
    print(machine())
    print(f"one-process build of {args.n}^2: {refused or 'not refused'}")
    skipped = [k for k in one["timings_s"] if k.startswith("write") and k != "write size.tif"
               and not any(k.endswith(o) for o in args.outputs.split(","))]
    one_compute = one["total_s"] - sum(one["timings_s"][k] for k in skipped)
    t = big["tiles"]
    rows = [
        ["one process, all outputs", f"{args.ref}^2", f"{one['cells']:,}",
         f"{one['total_s']:.1f}", f"{one['cells'] / one['total_s'] / 1e6:.2f}",
         f"{one['peak_memory_bytes'] / 2**30:.2f} GiB", "-"],
        [f"one process, without {len(skipped)} outputs the tiled run skips", f"{args.ref}^2",
         f"{one['cells']:,}", f"{one_compute:.1f}", f"{one['cells'] / one_compute / 1e6:.2f}",
         "", "-"],
        [f"tiled, {big['workers']} workers, {args.outputs}", f"{args.n}^2",
         f"{big['cells']:,}", f"{big['total_s']:.1f}",
         f"{big['cells'] / big['total_s'] / 1e6:.2f}",
         f"client {big['peak_memory_bytes'] / 2**30:.2f} GiB; a worker "
         f"{t['peak_memory_bytes']['largest'] / 2**30:.2f} GiB",
         f"{t['count']} of {t['side']}^2"],
    ]
    print(table(["case", "grid", "cells", "wall s", "M cells/s", "peak memory", "tiles"], rows))
    print(f"per tile: {t['seconds']['median']:.1f} s median, {t['seconds']['largest']:.1f} s "
          f"largest; peak memory {t['peak_memory_bytes']['median'] / 2**30:.2f} GiB median, "
          f"{t['peak_memory_bytes']['largest'] / 2**30:.2f} GiB largest; work cells "
          f"{big['work_cells'] / big['cells']:.2f}x (tiled) vs "
          f"{one['work_cells'] / one['cells']:.2f}x (one process)")
    print("tiled rounds: " + "; ".join(
        f"{r['what']}: {r['tasks']} tasks, {r['seconds']['median']:.1f} s median, "
        f"{r['seconds']['largest']:.1f} s largest" for r in t["every_round"]))
    for name, rep in (("tiled", big), ("one-process", one)):
        isl, nest = rep["islands"], rep["nesting"]
        print(f"{name}: {isl['dropped']} islands dropped in {isl['passes']} passes; "
              f"{nest['levels']} nested levels, {len(nest['windows'])} windows")
    print("tiled stages (s): " + ", ".join(f"{k} {v:.1f}" for k, v in big["timings_s"].items()))
    print("one-process stages (s): " + ", ".join(f"{k} {v:.1f}"
                                                  for k, v in one["timings_s"].items()))
    print(seam_cost(scenes[args.ref][1] / "one" / "size.tif", args.seams))


if __name__ == "__main__":
    main()
