"""SMS 2D mesh file (``mesh.2dm``), as SMS, TUFLOW FV and BASEMENT read it.

::

    MESH2D
    MESHNAME "title"
    E3T id n1 n2 n3 matid      one card per triangle, nodes counterclockwise
    ND id x y z                one card per node
    NS n1 n2 ... -nk           nodestrings, ten ids a card; the last id of a string is negative

Ids are numbered from 1. Coordinates are in the grid CRS; z is the bed elevation (positive up,
minus the depth), the convention of SMS and TUFLOW. One nodestring per contiguous boundary piece
(see :func:`rasterfield.io.boundary.boundary_pieces`); a closed ring repeats its first node last.
"""

from __future__ import annotations

import numpy as np

from rasterfield.io._atomic import atomic_path
from rasterfield.io.boundary import boundary_pieces, node_depth, prepare_mesh

_IDS_PER_CARD = 10  # SMS writes at most ten node ids per NS card


def write_2dm(path, xy, triangles, boundary_edges, boundary_group, *, depth=None,
              title="rasterfield mesh", material=1) -> dict:
    """Write a triangle mesh as an SMS ``.2dm`` file with one nodestring per boundary piece.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written under a temporary name and renamed, so a failure leaves no file.
    xy : array_like of float, shape (n, 2)
        Node coordinates in the grid CRS (CRS units).
    triangles : array_like of int, shape (m, 3)
        0-based node indices, either orientation (written counterclockwise).
    boundary_edges : array_like of int, shape (k, 2)
        Every edge of the mesh boundary, once.
    boundary_group : array_like of str, shape (k,)
        Physical group of each edge: a nodestring never mixes groups.
    depth : array_like of float, shape (n,), optional
        Depth at the nodes (m, positive down), written as z = -depth; z = 0 without it, and the
        mesh name says so.
    title : str
        The MESHNAME card (no double quotes or line breaks).
    material : int
        Material id of every triangle.

    Returns
    -------
    dict
        ``{"nodes", "triangles", "nodestrings"}`` as written, and ``"groups"``: the group of
        each nodestring in file order.

    Raises
    ------
    ValueError
        Bad mesh arrays (see :func:`~rasterfield.io.boundary.prepare_mesh`), a bad ``depth`` or
        a title with a double quote or line break.
    """
    if any(c in title for c in '"\n\r'):
        raise ValueError(f"title must be one line without double quotes, got {title!r}")
    mesh = prepare_mesh(xy, triangles, boundary_edges, boundary_group)
    z = 0.0 - node_depth(depth, mesh, len(np.asarray(xy)))  # 0.0 - 0.0 is +0.0, not -0
    if depth is None:
        title = f"{title} (no bathymetry configured: z 0)"
    pieces = boundary_pieces(mesh)
    n, m = len(mesh.xy), len(mesh.triangles)
    lines = ["MESH2D", f'MESHNAME "{title}"']
    lines += [f"E3T {k} {a} {b} {c} {material}"
              for k, (a, b, c) in zip(range(1, m + 1), (mesh.triangles + 1).tolist())]
    lines += [f"ND {k} {x:.17g} {y:.17g} {h:.17g}"
              for k, (x, y), h in zip(range(1, n + 1), mesh.xy.tolist(), z.tolist())]
    for p in pieces:
        ids = p.nodes + 1
        ids[-1] = -ids[-1]
        for i in range(0, len(ids), _IDS_PER_CARD):
            lines.append("NS " + " ".join(map(str, ids[i:i + _IDS_PER_CARD].tolist())))
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    return {"nodes": n, "triangles": m, "nodestrings": len(pieces),
            "groups": [p.group for p in pieces]}
