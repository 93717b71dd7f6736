"""Shared test helpers: synthetic coastline files and configs written into tmp_path."""

from __future__ import annotations

import gmsh
import numpy as np
import pyogrio
import pytest
import shapely

CRS = "EPSG:32634"


def write_coast(path, geoms, names=None, crs=CRS):
    """Write shapely geometries as a GeoPackage with a 'name' attribute; returns the path."""
    geoms = np.asarray(geoms, dtype=object)
    names = names or [f"c{k}" for k in range(len(geoms))]
    types = {shapely.get_type_id(g) for g in geoms}
    kind = "Unknown" if len(types) > 1 else geoms[0].geom_type
    pyogrio.raw.write(str(path), shapely.to_wkb(geoms), [np.array(names, dtype=object)],
                      fields=["name"], crs=crs, driver="GPKG", geometry_type=kind)
    return path


def toml_value(v):
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(float(v)) if isinstance(v, float) else str(v)


def write_config(path, grid, coastlines=None, sets=None, fields=(), size=None, extra=""):
    """Write a TOML config from dicts (one level of tables, [[fields]] as a list of dicts)."""
    out = []

    def table(name, d):
        out.append(f"[{name}]")
        out.extend(f"{k} = {toml_value(v)}" for k, v in d.items())
        out.append("")

    table("grid", grid)
    if coastlines:
        table("coastlines", coastlines)
    for name, s in (sets or {}).items():
        table(f"sets.{name}", s)
    if size:
        table("size", size)
    for f in fields:
        out.append("[[fields]]")
        out.extend(f"{k} = {toml_value(v)}" for k, v in f.items())
        out.append("")
    path.write_text("\n".join(out) + extra)
    return path


@pytest.fixture
def session():
    """An initialised, quiet gmsh, finalised after the test."""
    gmsh.initialize()
    gmsh.option.setNumber("General.Terminal", 0)
    yield
    gmsh.finalize()


@pytest.fixture
def channel(tmp_path):
    """Two parallel straight coasts y = 0 and y = gap, 20 km long, and a config around them."""
    gap = 1000.0
    coast = write_coast(tmp_path / "coast.gpkg",
                        [shapely.LineString([(-10000, 0), (10000, 0)]),
                         shapely.LineString([(-10000, gap), (10000, gap)])],
                        ["south", "north"])
    return tmp_path, coast, gap


def read_msh(path):
    """Nodes (n, 2), triangles (m, 3) and physical group name -> element count, read back."""
    gmsh.initialize(readConfigFiles=False, interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.open(str(path))
        tags, coords, _ = gmsh.model.mesh.getNodes()
        lookup = np.zeros(int(tags.max()) + 1, np.int64)
        lookup[tags.astype(np.int64)] = np.arange(len(tags))
        _, tri = gmsh.model.mesh.getElementsByType(2)
        groups = {}
        for dim, tag in gmsh.model.getPhysicalGroups():
            count = 0
            for entity in gmsh.model.getEntitiesForPhysicalGroup(dim, tag):
                count += sum(len(t) for t in gmsh.model.mesh.getElements(dim, entity)[1])
            groups[gmsh.model.getPhysicalName(dim, tag)] = count
        return (coords.reshape(-1, 3)[:, :2], lookup[tri.astype(np.int64)].reshape(-1, 3),
                groups)
    finally:
        gmsh.finalize()
