"""ADCIRC grid and boundary file (``fort.14``), written from the ADCIRC fort.14 specification.

::

    AGRID                                  title line
    NE NP                                  elements, nodes
    JN X Y DP                              NP lines: node number, lon, lat (degrees), depth
    JE NHY NM1 NM2 NM3                     NE lines: element number, 3, nodes counterclockwise
    NOPE                                   open boundary segments
    NETA                                   nodes on them in all
    NVDLL IBTYPEE                          per segment: its node count, type 0 (elevation)
    NBDV                                   its nodes, one a line
    NBOU                                   land (normal flow) boundary segments
    NVEL                                   nodes on them in all
    NVELL IBTYPE                           per segment: node count, 0 mainland or 1 island
    NBVV                                   its nodes, one a line

Nodes and elements are numbered from 1. Boundary segments follow the boundary with the domain
on the left, so the external ones run counterclockwise around the domain and come first, and
islands run clockwise. Closed segments (islands, or a mainland coast surrounding the whole
domain) repeat their first node last, as the specification asks.
"""

from __future__ import annotations

import numpy as np

from rasterfield.io._atomic import atomic_path
from rasterfield.io.boundary import boundary_pieces, node_depth, prepare_mesh

MAINLAND, ISLAND = 0, 1  # IBTYPE: external and internal no-normal-flow boundaries
ELEVATION = 0  # IBTYPEE: elevation specified open boundary


def write_fort14(path, lonlat, triangles, boundary_edges, boundary_group, *, depth=None,
                 title="rasterfield mesh", open_group="open", land_group="coast") -> dict:
    """Write a triangle mesh as an ADCIRC ``fort.14`` in longitude / latitude.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written under a temporary name and renamed, so a failure leaves no file.
    lonlat : array_like of float, shape (n, 2)
        Node longitude and latitude (degrees), as ADCIRC's spherical runs (ICS = 2) read them;
        :func:`rasterfield.io.boundary.lonlat` converts grid coordinates.
    triangles : array_like of int, shape (m, 3)
        0-based node indices, either orientation (written counterclockwise in lon/lat).
    boundary_edges : array_like of int, shape (k, 2)
        Every edge of the mesh boundary, once.
    boundary_group : array_like of str, shape (k,)
        ``open_group`` for open boundary edges, ``land_group`` for coast edges.
    depth : array_like of float, shape (n,), optional
        Depth at the nodes (m, positive down); zeros without it, and the title line says so.
    title : str
        The AGRID line (one line).
    open_group, land_group : str
        Group names of the open and the land boundary edges.

    Returns
    -------
    dict
        Counts written: nodes, triangles, open segments and nodes (NOPE, NETA), land segments
        and nodes (NBOU, NVEL), islands.

    Raises
    ------
    ValueError
        Bad mesh arrays (see :func:`~rasterfield.io.boundary.prepare_mesh`), a boundary group
        that is neither ``open_group`` nor ``land_group``, a bad ``depth``, or a title with a
        line break.
    """
    if "\n" in title or "\r" in title:
        raise ValueError(f"title must be one line, got {title!r}")
    groups = np.asarray(boundary_group, dtype=str)
    other = sorted(set(groups.tolist()) - {open_group, land_group})
    if other:
        raise ValueError(f"boundary groups {other} are neither the open group {open_group!r} "
                         f"nor the land group {land_group!r}")
    mesh = prepare_mesh(lonlat, triangles, boundary_edges, groups)
    dp = node_depth(depth, mesh, len(np.asarray(lonlat)))
    if depth is None:
        title = f"{title} (no bathymetry configured: depth 0)"
    pieces = boundary_pieces(mesh)
    opens = [p for p in pieces if p.group == open_group]
    # external (mainland) segments first, in boundary order, then the islands
    lands = ([p for p in pieces if p.group == land_group and not p.island]
             + [p for p in pieces if p.group == land_group and p.island])

    n, m = len(mesh.xy), len(mesh.triangles)
    lines = [title, f"{m} {n}"]
    lines += [f"{k} {x:.10f} {y:.10f} {d:.6f}"
              for k, (x, y), d in zip(range(1, n + 1), mesh.xy.tolist(), dp.tolist())]
    lines += [f"{k} 3 {a} {b} {c}"
              for k, (a, b, c) in zip(range(1, m + 1), (mesh.triangles + 1).tolist())]
    lines += [f"{len(opens)} ! NOPE", f"{sum(len(p.nodes) for p in opens)} ! NETA"]
    for p in opens:
        lines.append(f"{len(p.nodes)} {ELEVATION} ! NVDLL IBTYPEE")
        lines += [str(v) for v in (p.nodes + 1).tolist()]
    lines += [f"{len(lands)} ! NBOU", f"{sum(len(p.nodes) for p in lands)} ! NVEL"]
    for p in lands:
        lines.append(f"{len(p.nodes)} {ISLAND if p.island else MAINLAND} ! NVELL IBTYPE")
        lines += [str(v) for v in (p.nodes + 1).tolist()]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return {"nodes": n, "triangles": m, "NOPE": len(opens),
            "NETA": sum(len(p.nodes) for p in opens), "NBOU": len(lands),
            "NVEL": sum(len(p.nodes) for p in lands),
            "islands": sum(p.island for p in lands)}
