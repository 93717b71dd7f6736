"""Where the slivers of a mesh sit and what made them (issue 13): every triangle below gamma 0.3
of a mesh folder, with its place, the local size and what is near it.

    python scripts/slivers.py OUT_DIR [OUT_DIR ...] [--config CONFIG] [--json FILE]

``OUT_DIR`` holds a mesh (``mesh.msh``, ``mesh.json``) and its build (``size.tif``,
``build.json``); the config is ``OUT_DIR/config.toml`` (as examples/paper.py writes it) or
``mesh.json``'s. The sea geometry is built again from the config (the geometry stage, timed) for
the coast as read and the removed features. One line per sliver: centroid (CRS units, and
lon/lat), gamma, smallest angle, local size (nested, as gmsh meshed), the sea's angle at its
boundary nodes, the distance across to another stretch of coast, the size ratio at its nodes,
the distance of its coast nodes from the coast as read and the nearest removed feature (all
over the local size) and a first guess at the cause
(:func:`rasterfield.mesh_report.sliver_sites`).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def read_msh(path: Path):
    """Nodes, triangles, coast edges with their curve, open edges of a gmsh mesh file."""
    import gmsh

    owner = not gmsh.isInitialized()
    if owner:
        gmsh.initialize(readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 0)
    try:
        gmsh.open(str(path))
        tags, coords, _ = gmsh.model.mesh.getNodes()
        lookup = np.full(int(tags.max()) + 1, -1, np.int64)
        lookup[tags.astype(np.int64)] = np.arange(len(tags))
        xy = coords.reshape(-1, 3)[:, :2]
        _, tri = gmsh.model.mesh.getElementsByType(2)
        triangles = lookup[tri.astype(np.int64)].reshape(-1, 3)
        edges = {"coast": [], "open": []}
        curves = []
        for dim, tag in gmsh.model.getPhysicalGroups(1):
            name = gmsh.model.getPhysicalName(dim, tag)
            for c in gmsh.model.getEntitiesForPhysicalGroup(dim, tag):
                _, _, nodes = gmsh.model.mesh.getElements(1, c)
                if not len(nodes):
                    continue
                e = lookup[nodes[0].astype(np.int64)].reshape(-1, 2)
                edges.setdefault(name, []).append(e)
                if name == "coast":
                    curves.append(np.full(len(e), c))
        cat = {k: np.concatenate(v) if v else np.empty((0, 2), np.int64) for k, v in edges.items()}
        curve = np.concatenate(curves) if curves else np.empty(0, np.int64)
        return xy, triangles, cat["coast"], curve, cat["open"]
    finally:
        gmsh.model.remove()
        if owner:
            gmsh.finalize()


def diagnose(folder: Path, config_path: Path | None = None) -> dict:
    """The slivers of the mesh in ``folder`` (see the module docstring)."""
    from rasterfield.config import as_config
    from rasterfield.geometry import _coast_of, sea_polygons
    from rasterfield.grid import bilinear
    from rasterfield.io.geotiff import read_geotiff
    from rasterfield.mesh_report import sliver_sites
    from rasterfield.meshing import mesh_geometry
    from rasterfield.nesting import nested_size_at

    report = json.loads((folder / "mesh.json").read_text())
    config = as_config(config_path or (folder / "config.toml" if (folder / "config.toml").exists()
                                       else report["config"]))
    size, grid = read_geotiff(folder / "size.tif")
    built = json.loads((folder / "build.json").read_text())
    t0 = time.perf_counter()
    mesh_size_at = nested_size_at(folder, built, size, grid)
    inputs, geometry, _ = mesh_geometry(config, built, size, grid, mesh_size_at)  # as meshing did
    geometry_s = time.perf_counter() - t0
    coast_in = _coast_of(sea_polygons(inputs.coastlines, geometry.bounds), geometry.bounds)
    xy, triangles, coast, curve, open_ = read_msh(folder / "mesh.msh")
    size_at = mesh_size_at or (lambda x, y: bilinear(size, grid, x, y))
    sites = sliver_sites(xy, triangles, coast, curve, open_, size_at, coast_in,
                         geometry.removed, report.get("boundary_refinement", {}).get("first", []))
    lonlat = _lonlat(grid.crs, np.array([[s["x"], s["y"]] for s in sites]).reshape(-1, 2))
    for s, ll in zip(sites, lonlat):
        s["lon"], s["lat"] = float(ll[0]), float(ll[1])
    return {"folder": str(folder), "triangles": int(len(triangles)),
            "geometry_s": geometry_s, "slivers": sites}


def _lonlat(crs, xy):
    from pyproj import Transformer

    if not len(xy):
        return xy
    t = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    return np.column_stack(t.transform(xy[:, 0], xy[:, 1]))


def _fmt(v, spec=".2f"):
    return "-" if v is None else format(v, spec)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--config", type=Path, help="the config (default: see above)")
    parser.add_argument("--json", type=Path, help="write every site to this file too")
    args = parser.parse_args(argv)
    everything = []
    for folder in args.folders:
        d = diagnose(folder, args.config)
        everything.append(d)
        print(f"{folder}: {d['triangles']:,} triangles, {len(d['slivers'])} below gamma 0.3 "
              f"(geometry stage again: {d['geometry_s']:.1f} s)")
        for s in d["slivers"]:
            r = s["nearest_removed"]
            print(f"  x={s['x']:.0f} y={s['y']:.0f} ({s['lon']:.4f}, {s['lat']:.4f}) "
                  f"gamma {s['gamma']:.3f} angle {s['smallest_angle_deg']:.1f} size "
                  f"{s['size']:.4g} edges/s {s['edges_over_size'][0]:.2f}-"
                  f"{s['edges_over_size'][1]:.2f} nodes c{s['coast_nodes']}o{s['open_nodes']} "
                  f"sea {_fmt(s['sea_angle_deg'], '.0f')} deg across {_fmt(s['across'])} "
                  f"ratio {s['size_ratio']:.2f} step {s['size_step']:.1f} "
                  f"off {_fmt(s['coast_off'])} "
                  + (f"removed {r['kind']} at {r['distance']:.1f} " if r else "")
                  + f"-> {s['cause']}")
    if args.json:
        args.json.write_text(json.dumps(everything, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
