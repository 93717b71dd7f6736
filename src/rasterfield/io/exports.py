"""Model formats of a rasterfield mesh in one call: ``mesh.nc`` (UGRID), ``fort.14`` (ADCIRC),
``mesh.2dm`` (SMS), for ``rasterfield mesh --export ugrid,fort14,2dm``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rasterfield.io.boundary import label_boundary, lonlat
from rasterfield.layout import EXPORT_FILES as FILES


def parse_formats(text: str) -> list[str]:
    """``"ugrid,fort14"`` -> ``["ugrid", "fort14"]`` (order kept, repeats dropped).

    Raises
    ------
    ValueError
        Naming any format that is not one of :data:`FILES`.
    """
    names = [s.strip().lower() for s in text.split(",") if s.strip()]
    unknown = [s for s in names if s not in FILES]
    if unknown or not names:
        raise ValueError(f"--export {text!r}: unknown format(s) {unknown}; choose any of "
                         f"{', '.join(FILES)}, separated by commas")
    return list(dict.fromkeys(names))


def write_exports(out_dir, formats, xy, triangles, coast_edges, crs, *, depth=None,
                  title="rasterfield mesh") -> dict:
    """Write a mesh in each of ``formats`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
    formats : iterable of str
        Any of ``"ugrid"``, ``"fort14"``, ``"2dm"`` (see :func:`parse_formats`).
    xy : array_like of float, shape (n, 2)
        Node coordinates in the grid CRS (``Mesh.xy``).
    triangles : array_like of int, shape (m, 3)
        0-based node indices (``Mesh.triangles``).
    coast_edges : array_like of int, shape (c, 2)
        The coast's 1D elements (``Mesh.boundary``); every other edge of the mesh boundary is
        the open boundary.
    crs : anything pyproj understands
        The grid CRS.
    depth : array_like of float, shape (n,), optional
        Depth at the nodes (m, positive down); each file says so when it is missing.
    title : str

    Returns
    -------
    dict
        Format -> ``{"path": file written, **counts}``.
    """
    from rasterfield.io.fort14 import write_fort14
    from rasterfield.io.twodm import write_2dm
    from rasterfield.io.ugrid import write_ugrid

    out_dir = Path(out_dir)
    edges, groups = label_boundary(triangles, coast_edges)
    written = {}
    for f in formats:
        path = out_dir / FILES[f]
        if f == "ugrid":
            counts = write_ugrid(path, xy, triangles, edges, groups, crs, depth=depth,
                                 title=title)
        elif f == "fort14":
            counts = write_fort14(path, lonlat(xy, crs), triangles, edges, groups,
                                  depth=depth, title=title)
        elif f == "2dm":
            counts = write_2dm(path, xy, triangles, edges, groups, depth=depth, title=title)
        else:
            raise ValueError(f"unknown export format {f!r}; choose any of {', '.join(FILES)}")
        written[f] = {"path": str(path), **counts}
    return written


def depth_at_nodes(depth, grid, xy) -> np.ndarray:
    """Depth at mesh nodes from a depth grid, for the exports.

    Coast nodes sit where wet and dry cells meet, and :func:`rasterfield.bathymetry.read_depth`
    leaves dry and nodata cells NaN: each of those first takes the depth of its nearest wet
    cell, so every node gets a finite depth, then the grid is sampled bilinearly between cell
    centres (constant beyond the outer ones), as the size field is.

    Parameters
    ----------
    depth : ndarray of float, shape ``grid.shape``
        Depth (m, positive down), NaN where dry or unknown.
    grid : rasterfield.grid.Grid
    xy : array_like of float, shape (n, 2)
        Node coordinates (grid CRS).

    Returns
    -------
    ndarray of float64, shape (n,)

    Raises
    ------
    ValueError
        If no cell of ``depth`` is wet.
    """
    from rasterfield.distance import nearest_point
    from rasterfield.grid import bilinear

    depth = np.asarray(depth)
    wet = np.isfinite(depth)
    if not wet.any():
        raise ValueError("the depth grid has no wet cell: no depth to give the mesh nodes")
    if not wet.all():
        _, nearest = nearest_point(wet, grid)
        depth = depth.ravel()[nearest].reshape(depth.shape)
    xy = np.asarray(xy, dtype=np.float64)
    return bilinear(depth, grid, xy[:, 0], xy[:, 1])
