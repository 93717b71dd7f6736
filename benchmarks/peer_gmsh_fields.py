"""The peer of bench_mesh_peer.py: what a gmsh user writes to mesh the same sea with gmsh's own
fields, proximity and strait width, without rasterfield.

Reads a rasterfield config (TOML: grid bounds, coastline file and id column, the port and
starboard sets, the proximity and strait fields), cuts the land polygons out of the domain box
with shapely, adds every ring as gmsh points and straight lines (every coastline point kept),
and sets the background field to

    min( Threshold(d_all; proximity ramp),
         max( Threshold((d_port + d_starboard) / n; strait ramp),   paper Eq. 12-13
              size_max of the strait where d_all > w_max = n f_max ) )   Sec. 3.5, Eq. 19

with d_* gmsh Distance fields on the coast lines of each set. Frontal-Delaunay, with the size
options that fight a background field turned off. Writes the mesh and prints the triangle count.

    python peer_gmsh_fields.py CONFIG.toml OUT.msh
"""

from __future__ import annotations

import math
import os
import sys
import tomllib
from pathlib import Path

import gmsh
import numpy as np
import pyogrio
import shapely


def read_sea(config: dict, folder: Path):
    """Sea polygons (domain box minus land) and, per coastline id, its land polygon."""
    c = config["coastlines"]
    _, _, wkb, fields = pyogrio.raw.read(str(folder / c["path"]), columns=[c["id"]])
    land = dict(zip(fields[0], shapely.from_wkb(wkb)))
    domain = shapely.box(*config["grid"]["bounds"])
    sea = shapely.difference(domain, shapely.union_all(list(land.values())))
    return shapely.get_parts(sea), land


def add_sea(sea, land: dict) -> tuple[dict, float]:
    """gmsh points, lines, loops, surfaces; returns coastline id -> its line tags, and the
    length of the longest coast line (m). A line lies along a coastline when its midpoint is
    on that land's boundary."""
    geo = gmsh.model.geo
    ids = list(land)
    boundaries = shapely.boundary(np.array([land[i] for i in ids], dtype=object))
    shapely.prepare(boundaries)
    lines = {i: [] for i in ids}
    longest = 0.0
    for poly in sea:
        loops = []
        for ring in [poly.exterior, *poly.interiors]:
            xy = np.asarray(ring.coords)[:-1]
            pts = [geo.addPoint(x, y, 0.0) for x, y in xy]
            tags = [geo.addLine(a, b) for a, b in zip(pts, pts[1:] + pts[:1])]
            mid = shapely.points((xy + np.roll(xy, -1, axis=0)) / 2)
            length = np.hypot(*(np.roll(xy, -1, axis=0) - xy).T)
            for j, k in zip(*np.nonzero(shapely.dwithin(boundaries[:, None], mid[None], 1e-6))):
                lines[ids[j]].append(tags[k])
                longest = max(longest, float(length[k]))
            loops.append(geo.addCurveLoop(tags))
        geo.addPlaneSurface(loops)
    geo.synchronize()
    return lines, longest


def distance(curves: list[int], sampling: int) -> int:
    f = gmsh.model.mesh.field
    tag = f.add("Distance")
    f.setNumbers(tag, "CurvesList", curves)
    f.setNumber(tag, "Sampling", sampling)
    return tag


def threshold(infield: int, f_min, f_max, size_min, size_max) -> int:
    f = gmsh.model.mesh.field
    tag = f.add("Threshold")
    f.setNumber(tag, "InField", infield)
    for key, value in (("DistMin", f_min), ("DistMax", f_max), ("SizeMin", size_min),
                       ("SizeMax", size_max)):
        f.setNumber(tag, key, value)
    return tag


def main(config_path: str, out: str) -> None:
    config_path = Path(config_path)
    config = tomllib.loads(config_path.read_text())
    sea, land = read_sea(config, config_path.parent)
    fields = {f["criterion"]: f for f in config["fields"]}
    prox, strait = fields["proximity"], fields["strait"]
    port = config["sets"][strait["port"]]["ids"]
    starboard = config["sets"][strait["starboard"]]["ids"]
    gmsh.initialize(readConfigFiles=False)
    gmsh.option.setNumber("General.Terminal", 0)
    gmsh.model.add("peer")
    lines, longest = add_sea(sea, land)
    # Sampling is one count for every curve: about size_min / 2 along the longest coast line
    sampling = max(2, math.ceil(2 * longest / min(prox["size_min"], strait["size_min"])))
    f = gmsh.model.mesh.field
    d_all = distance([c for ls in lines.values() for c in ls], sampling)
    d_port = distance([c for i in port for c in lines[i]], sampling)
    d_starboard = distance([c for i in starboard for c in lines[i]], sampling)
    width = f.add("MathEval")
    f.setString(width, "F", f"(F{d_port} + F{d_starboard}) / {strait['n']}")
    strait_size = threshold(width, strait["f_min"], strait["f_max"], strait["size_min"],
                            strait["size_max"])
    w_max = strait["n"] * strait["f_max"]
    cut = threshold(d_all, w_max, w_max * (1 + 1e-9), 0.0, strait["size_max"])
    strait_cut = f.add("Max")
    f.setNumbers(strait_cut, "FieldsList", [strait_size, cut])
    proximity = threshold(d_all, prox["f_min"], prox["f_max"], prox["size_min"], prox["size_max"])
    least = f.add("Min")
    f.setNumbers(least, "FieldsList", [proximity, strait_cut])
    f.setAsBackgroundMesh(least)
    for name, value in (("Mesh.MeshSizeExtendFromBoundary", 0), ("Mesh.MeshSizeFromPoints", 0),
                        ("Mesh.MeshSizeFromCurvature", 0),
                        ("Mesh.MeshSizeMax", max(prox["size_max"], strait["size_max"])),
                        ("Mesh.Algorithm", 6)):
        gmsh.option.setNumber(name, value)
    gmsh.model.mesh.generate(2)
    # gmsh picks the format from the extension; rename so no partial mesh is left behind
    tmp = Path(out).with_name(Path(out).stem + ".part.msh")
    gmsh.write(str(tmp))
    os.replace(tmp, out)
    _, tags, _ = gmsh.model.mesh.getElements(2)
    print(sum(len(t) for t in tags))
    gmsh.finalize()


if __name__ == "__main__":
    main(*sys.argv[1:])
