"""UGRID 1.0 netCDF (``mesh.nc``): a triangle mesh with its boundary edges, lon/lat and depth.

Layout (CF-1.8, UGRID-1.0): a ``mesh`` topology variable (``cf_role = "mesh_topology"``,
``topology_dimension = 2``); node coordinates ``node_x`` / ``node_y`` in the grid CRS with a
``crs`` grid-mapping variable (``crs_wkt`` and the CF grid-mapping attributes pyproj gives);
``node_lon`` / ``node_lat`` in degrees (WGS 84); ``face_nodes`` (counterclockwise,
``start_index = 0``); ``edge_nodes``, the boundary edges only (the mesh on their left), with
``edge_group``, a flag variable whose ``flag_values`` / ``flag_meanings`` name the physical
group of each edge; and ``depth`` at the nodes, positive down.
"""

from __future__ import annotations

import numpy as np
from pyproj import CRS

from rasterfield.io._atomic import atomic_path
from rasterfield.io.boundary import lonlat as _lonlat
from rasterfield.io.boundary import node_depth, prepare_mesh


def write_ugrid(path, xy, triangles, boundary_edges, boundary_group, crs, *, depth=None,
                title="rasterfield mesh") -> dict:
    """Write a triangle mesh as a UGRID 1.0 netCDF-4 file.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (``mesh.nc``); written under a temporary name and renamed, so a failure
        leaves no file.
    xy : array_like of float, shape (n, 2)
        Node coordinates in the grid CRS (CRS units).
    triangles : array_like of int, shape (m, 3)
        0-based node indices, either orientation (written counterclockwise).
    boundary_edges : array_like of int, shape (k, 2)
        Every edge of the mesh boundary, once (see :func:`rasterfield.io.boundary.prepare_mesh`).
    boundary_group : array_like of str, shape (k,)
        Physical group of each boundary edge; the flag values 1, 2, ... follow the group names
        in sorted order.
    crs : anything pyproj understands
        The CRS of ``xy``.
    depth : array_like of float, shape (n,), optional
        Depth at the nodes (CRS vertical units, positive down). Without it, zeros are written
        and the variable says ``"no bathymetry configured"``.
    title : str
        Global ``title`` attribute.

    Returns
    -------
    dict
        ``{"nodes": ..., "triangles": ..., "boundary_edges": ...}`` as written; nodes no
        triangle uses are left out and the rest renumbered.

    Raises
    ------
    ValueError
        Bad mesh arrays (see :func:`~rasterfield.io.boundary.prepare_mesh`) or a ``depth``
        of the wrong length or with non-finite values.
    """
    import netCDF4

    mesh = prepare_mesh(xy, triangles, boundary_edges, boundary_group)
    depth_kept = node_depth(depth, mesh, len(xy))
    crs = CRS.from_user_input(crs)
    ll = _lonlat(mesh.xy, crs)
    names = sorted(set(mesh.groups.tolist()))
    flags = np.searchsorted(names, mesh.groups).astype(np.int8) + 1
    unit = crs.axis_info[0].unit_name if crs.axis_info else "unknown"

    with atomic_path(path) as tmp, netCDF4.Dataset(tmp, "w", format="NETCDF4") as nc:
        nc.Conventions = "CF-1.8 UGRID-1.0"
        nc.title = title
        nc.source = "rasterfield"
        nc.createDimension("node", len(mesh.xy))
        nc.createDimension("face", len(mesh.triangles))
        nc.createDimension("edge", len(mesh.edges))
        nc.createDimension("three", 3)
        nc.createDimension("two", 2)

        topo = nc.createVariable("mesh", "i4")
        topo.setncatts({
            "cf_role": "mesh_topology", "long_name": "triangle mesh of the sea",
            "topology_dimension": np.int32(2),
            "node_coordinates": "node_x node_y",
            "face_node_connectivity": "face_nodes",
            "edge_node_connectivity": "edge_nodes",
            "face_dimension": "face", "edge_dimension": "edge"})

        grid_mapping = nc.createVariable("crs", "i4")
        cf = {k: v for k, v in crs.to_cf().items() if v is not None}
        cf["crs_wkt"] = crs.to_wkt()
        cf["spatial_ref"] = cf["crs_wkt"]
        grid_mapping.setncatts(cf)

        for axis, name, std in ((0, "node_x", "projection_x_coordinate"),
                                (1, "node_y", "projection_y_coordinate")):
            v = nc.createVariable(name, "f8", ("node",))
            v.setncatts({"standard_name": std, "units": _cf_unit(unit),
                         "long_name": f"node {name[-1]} in the grid CRS",
                         "mesh": "mesh", "location": "node", "grid_mapping": "crs"})
            v[:] = mesh.xy[:, axis]
        for axis, name, std, units in ((0, "node_lon", "longitude", "degrees_east"),
                                       (1, "node_lat", "latitude", "degrees_north")):
            v = nc.createVariable(name, "f8", ("node",))
            v.setncatts({"standard_name": std, "units": units,
                         "long_name": f"node {std} (WGS 84)", "mesh": "mesh",
                         "location": "node"})
            v[:] = ll[:, axis]

        faces = nc.createVariable("face_nodes", "i4", ("face", "three"))
        faces.setncatts({"cf_role": "face_node_connectivity", "start_index": np.int32(0),
                         "long_name": "nodes of each triangle, counterclockwise"})
        faces[:] = mesh.triangles
        edges = nc.createVariable("edge_nodes", "i4", ("edge", "two"))
        edges.setncatts({"cf_role": "edge_node_connectivity", "start_index": np.int32(0),
                         "long_name": "nodes of each boundary edge, the mesh on the left",
                         "comment": "only the edges of the mesh boundary are listed"})
        edges[:] = mesh.edges
        group = nc.createVariable("edge_group", "i1", ("edge",))
        group.setncatts({"long_name": "physical group of each boundary edge",
                         "mesh": "mesh", "location": "edge",
                         "flag_values": np.arange(1, len(names) + 1, dtype=np.int8),
                         "flag_meanings": " ".join(names)})
        group[:] = flags

        d = nc.createVariable("depth", "f8", ("node",))
        d.setncatts({"standard_name": "sea_floor_depth_below_geoid", "units": "m",
                     "positive": "down", "long_name": "depth at the nodes, positive down",
                     "mesh": "mesh", "location": "node",
                     "coordinates": "node_x node_y"})
        if depth is None:
            d.comment = "no bathymetry configured: depth is 0 everywhere"
        d[:] = depth_kept
    return {"nodes": len(mesh.xy), "triangles": len(mesh.triangles),
            "boundary_edges": len(mesh.edges)}


def _cf_unit(unit_name: str) -> str:
    """CF/UDUNITS spelling of a pyproj axis unit name."""
    return {"metre": "m", "meter": "m", "kilometre": "km", "foot": "ft",
            "US survey foot": "US_survey_foot"}.get(unit_name, unit_name)
