"""rasterfield: archipelago mesh size fields (Terwisscha van Scheltinga et al. 2012) on a raster,
for gmsh.

  rasterfield init COAST.geojson --out config.toml   a commented starter config for a coastline file
  rasterfield build config.toml --out OUT/           the size grid, for gmsh and for GIS
  rasterfield mesh config.toml --out OUT/            gmsh mesh of the sea (reuses the build in OUT/)
  rasterfield compare config.toml --out OUT/         raster against exact kd-tree fields
  rasterfield demo                                   the whole pipeline on a bundled coastline

Lengths in a config are in units of the grid CRS (metres for UTM; true metres on the sphere for
crs = "stereographic"). See the README for every config key.
"""

from __future__ import annotations

import argparse
import logging
import sys
from importlib import resources
from pathlib import Path

from rasterfield import layout
from rasterfield.coastlines import CoastlineError
from rasterfield.config import ConfigError, load_config
from rasterfield.grid import GridError
from rasterfield.timing import format_timings

CONFIG_HELP = "the TOML config (see the README's config reference; `rasterfield init` writes one)"


def _out_dir(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("--out must name a folder (an empty path would write "
                                         "into the current folder)")
    return Path(text)


def _parser() -> argparse.ArgumentParser:
    from rasterfield import __version__

    parser = argparse.ArgumentParser(prog="rasterfield", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"rasterfield {__version__}")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="only warnings and errors, no progress")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("init", help="write a commented starter config for a coastline file")
    p.add_argument("coastfile", type=Path,
                   help="vector file of coastlines (GeoJSON, Shapefile, GeoPackage, ...)")
    p.add_argument("--out", type=_out_dir, required=True, help="config file to write (TOML)")
    p.add_argument("--resolution", type=float,
                   help="cell size in CRS units (default: about 1000 cells on the long side)")
    p.add_argument("--force", action="store_true", help="overwrite an existing config")

    p = sub.add_parser("build", help="compute the size grid of a config and write its outputs")
    p.add_argument("config", type=Path, help=CONFIG_HELP)
    p.add_argument("--out", type=_out_dir, required=True, help="output folder")
    p.add_argument("--pos-tolerance", type=float, default=0.01,
                   help="relative tolerance of the adaptive size.pos (default 0.01)")
    p.add_argument("--tiles", type=int, metavar="SIZE",
                   help="compute the grid in tiles of SIZE x SIZE cells on a dask.distributed "
                        "cluster (pip install rasterfield[tiles])")
    p.add_argument("--no-figures", dest="figures", action="store_false",
                   help="leave out size.png (drawing it takes 0.3-1.5 s)")
    p.add_argument("--outputs", metavar="NAMES",
                   help="write only these, comma-separated, of: " + ", ".join(layout.OUTPUTS)
                        + " (default: all but fields, each field's size, which is its "
                          "criterion through its ramp)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=2,
                       help="with --tiles: worker processes of a local cluster (default 2)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="with --tiles: the scheduler of a running cluster, tcp://host:8786")

    p = sub.add_parser("mesh", help="mesh the sea with gmsh, the size grid as background field")
    p.add_argument("config", type=Path, help=CONFIG_HELP)
    p.add_argument("--out", type=_out_dir, required=True,
                   help="output folder (a matching build there is reused, else built first)")
    p.add_argument("--background", choices=("pos", "structured", "exact"), default="pos",
                   help="size field handed to gmsh: pos = size.pos as a PostView field "
                        "(default), structured = size.structured as a Structured field (fast), "
                        "exact = the kd-tree evaluator through a size callback (slow)")
    p.add_argument("--algorithm", choices=("frontal", "delaunay"), default=None,
                   help="gmsh 2D algorithm (default: [mesh] algorithm, else frontal)")
    p.add_argument("--window", type=float, nargs=4, metavar=("XMIN", "YMIN", "XMAX", "YMAX"),
                   help="zoom of mesh.png (grid CRS units)")
    p.add_argument("--export", default="", metavar="FORMATS",
                   help="also write model formats, comma-separated: ugrid (mesh.nc), fort14 "
                        "(fort.14, ADCIRC/SCHISM), 2dm (mesh.2dm, SMS/TUFLOW)")
    p.add_argument("--no-figures", dest="figures", action="store_false",
                   help="leave out mesh.png (and size.png when it builds): drawing them "
                        "takes about 1-2 s")

    p = sub.add_parser("compare", help="raster against exact kd-tree fields, in numbers")
    p.add_argument("config", type=Path, help=CONFIG_HELP)
    p.add_argument("--out", type=_out_dir, required=True, help="output folder")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--points", type=int, help="number of random points (default 100000)")
    group.add_argument("--grid-step", type=int, help="every K-th cell centre instead")

    p = sub.add_parser("demo", help="the whole pipeline on the bundled Euboea coastline")
    p.add_argument("--out", type=_out_dir, default=Path("demo"), help="output folder (demo/)")
    return parser


def main(argv=None) -> int:
    """The command line: ``argv`` (default ``sys.argv[1:]``, in the command's own process);
    returns the exit code."""
    from rasterfield import _process

    own = argv is None  # the command's own process (console script, python -m)
    if own:
        _process.setup()
    try:
        return _main(argv)
    finally:
        if own:
            _process.finish()


def _main(argv) -> int:
    from rasterfield import progress
    from rasterfield.transaction import FolderBusy

    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING if args.quiet else logging.INFO,
                        format="%(asctime)s %(levelname)s %(message)s", datefmt="%H:%M:%S")
    progress.set_quiet(args.quiet)
    try:
        if args.command == "init":
            from rasterfield.starter import write_starter_config

            path = write_starter_config(args.coastfile, args.out, args.resolution,
                                        force=args.force)
            print(f"wrote {path}; build it with: rasterfield build {path} --out OUT/")
            return 0
        if args.command == "build":
            if args.scheduler and not args.tiles:
                raise ValueError("--scheduler runs a tiled build: give --tiles SIZE too")
            outputs = ([o.strip().rstrip("/") for o in args.outputs.split(",") if o.strip()]
                       if args.outputs else None)
            return _build(args.config, args.out, args.pos_tolerance, args.tiles, args.workers,
                          args.scheduler, args.figures, outputs)
        if args.command == "mesh":
            return _mesh(args.config, args.out, args.background, args.algorithm, args.window,
                         args.export, args.figures)
        if args.command == "compare":
            from rasterfield.comparison import format_table, run_compare

            print(format_table(run_compare(args.config, args.out, points=args.points,
                                           grid_step=args.grid_step)))
            print(f"outputs in {args.out}/: {', '.join(layout.COMPARE_FILES)}")
            return 0
        if args.command == "demo":
            with resources.as_file(resources.files("rasterfield") / "data" / "demo.toml") as cfg:
                return _demo(cfg, args.out)
    except (ConfigError, GridError, CoastlineError, FolderBusy, ValueError, OSError) as exc:
        print(f"rasterfield: error: {exc}", file=sys.stderr)
        return 2
    return 1


def _build(config_path, out, pos_tolerance, tiles=None, workers=2, scheduler=None,
           figures=True, outputs=None) -> int:
    from rasterfield import build

    config = load_config(config_path)
    # dask's own INFO lines would drown the build's
    logging.getLogger("distributed").setLevel(logging.WARNING)
    if scheduler:
        from distributed import Client

        with Client(scheduler) as client:
            report = build(config, out, pos_tolerance=pos_tolerance, tiles=tiles, client=client,
                           plot=figures, outputs=outputs)
    else:
        report = build(config, out, pos_tolerance=pos_tolerance, tiles=tiles, workers=workers,
                       plot=figures, outputs=outputs)
    print(summary(report))
    written = dict.fromkeys(f.split("/")[0] + ("/" if "/" in f else "")
                            for f in [*report["manifest"], layout.BUILD_JSON])
    print(f"outputs in {out}/: {', '.join(written)}")
    return 0


def _mesh(config_path, out, background, algorithm, window, export="", figures=True) -> int:
    from rasterfield.mesh_report import format_report
    from rasterfield.meshing import run_mesh

    report = run_mesh(config_path, out, background=background, algorithm=algorithm,
                      window=window, export=[e for e in export.split(",") if e.strip()],
                      figures=figures)
    print(format_report(report))
    files = [layout.MESH_MSH, layout.MESH_JSON] + [layout.MESH_PNG] * figures + [
        layout.EXPORT_FILES[f] for f in report.get("exports", {})]
    print(f"outputs in {out}/: {', '.join(files)}")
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
    warnings = {f["depth"]["warning"] for f in report["fields"]
                if f.get("depth", {}).get("warning")}
    lines += [f"warning: {w}" for w in sorted(warnings)]
    islands = report.get("islands")
    if islands and islands["dropped"]:
        lines.append(f"islands: {islands['dropped']} too small for the size field dropped before "
                     f"it was final ({islands['passes']} size grids)")
    pos = report.get("pos")
    if pos:
        lines.append(f"size.pos: {pos['cells']:,} quads for {pos['grid_cells']:,} cells, "
                     f"max relative error {pos['max_rel_error']:.4f}")
    if report.get("tiles"):
        t = report["tiles"]
        lines.append(f"tiles: {t['count']} of {t['side']} x {t['side']} cells on "
                     f"{report['workers']} worker(s)")
    lines += format_timings(report)
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
