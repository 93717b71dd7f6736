"""Command line: argument parsing only; the work is done by the library functions."""

from __future__ import annotations

import argparse
import logging
import sys
from importlib import resources
from pathlib import Path

from rasterfield.coastlines import CoastlineError
from rasterfield.config import ConfigError, load_config
from rasterfield.grid import GridError
from rasterfield.timing import format_timings


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="rasterfield", description=__doc__)
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("build", help="compute the size grid of a config and write its outputs")
    p.add_argument("config", type=Path)
    p.add_argument("--out", type=_out_dir, required=True, help="output folder")
    p.add_argument("--pos-tolerance", type=float, default=0.01,
                   help="relative tolerance of the adaptive size.pos (default 0.01)")

    p = sub.add_parser("mesh", help="mesh the sea with gmsh, the size grid as background field")
    p.add_argument("config", type=Path)
    p.add_argument("--out", type=_out_dir, required=True, help="output folder (a build there of "
                   "the same config is reused)")
    p.add_argument("--background", choices=("pos", "structured", "exact"), default="pos")
    p.add_argument("--algorithm", choices=("frontal", "delaunay"), default=None,
                   help="gmsh 2D algorithm (default: [mesh] algorithm, else frontal)")
    p.add_argument("--window", type=float, nargs=4, metavar=("XMIN", "YMIN", "XMAX", "YMAX"),
                   help="zoom of mesh.png (grid CRS)")

    p = sub.add_parser("compare", help="raster against exact kd-tree fields, in numbers")
    p.add_argument("config", type=Path)
    p.add_argument("--out", type=_out_dir, required=True, help="output folder")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--points", type=int, help="number of random points (default 100000)")
    group.add_argument("--grid-step", type=int, help="every K-th cell centre instead")

    p = sub.add_parser("demo", help="the whole pipeline on the bundled Euboea coastline")
    p.add_argument("--out", type=_out_dir, default=Path("demo"), help="output folder (demo/)")

    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(asctime)s %(levelname)s %(message)s", datefmt="%H:%M:%S")
    try:
        if args.command == "build":
            return _build(args.config, args.out, args.pos_tolerance)
        if args.command == "mesh":
            return _mesh(args.config, args.out, args.background, args.algorithm, args.window)
        if args.command == "compare":
            from rasterfield.comparison import format_table, run_compare

            print(format_table(run_compare(args.config, args.out, points=args.points,
                                           grid_step=args.grid_step)))
            return 0
        if args.command == "demo":
            with resources.as_file(resources.files("rasterfield") / "data" / "demo.toml") as cfg:
                return _demo(cfg, args.out)
    except (ConfigError, GridError, CoastlineError, ValueError, OSError) as exc:
        print(f"rasterfield: error: {exc}", file=sys.stderr)
        return 2
    return 1


def _out_dir(text: str) -> Path:
    """``--out``: refused when empty, which ``Path`` would turn into the current folder."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder, got an empty string")
    return Path(text)


def _build(config_path, out, pos_tolerance) -> int:
    from rasterfield.pipeline import build

    report = build(load_config(config_path), out, pos_tolerance=pos_tolerance)
    print(summary(report))
    return 0


def _mesh(config_path, out, background, algorithm, window) -> int:
    from rasterfield.mesh_report import format_report
    from rasterfield.meshing import run_mesh

    print(format_report(run_mesh(config_path, out, background=background, algorithm=algorithm,
                                 window=window)))
    return 0


def _demo(config_path, out) -> int:
    _build(config_path, out, 0.01)
    return _mesh(config_path, out, "pos", None, None)


def summary(report: dict) -> str:
    """A short text summary of a build report."""
    g = report["grid"]
    lines = [f"grid {g['shape'][0]} x {g['shape'][1]} cells of {g['resolution']:g} "
             f"({g['crs']}), halo {report['halo_cells']} cells",
             f"coastlines: {report['coastlines']['kept']} kept, skipped: "
             f"{report['coastlines']['skipped'] or 'none'}",
             f"{'field':<16}{'criterion':<12}{'min size':>12}{'median size':>14}"]
    for f in report["fields"]:
        lines.append(f"{f['name']:<16}{f['criterion']:<12}{f['size_min']:>12.1f}"
                     f"{f['size_median']:>14.1f}")
    s = report["size"]
    lines.append(f"{'size (min of all)':<28}{s['min']:>12.1f}{s['median']:>14.1f}")
    pos = report["pos"]
    lines.append(f"size.pos: {pos['cells']:,} quads for {pos['grid_cells']:,} cells, "
                 f"max relative error {pos['max_rel_error']:.4f}")
    lines += format_timings(report)
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
