"""Triangle meshes prepared for the model-format writers: used nodes only, counterclockwise
triangles, boundary edges checked against the mesh and chained into ordered boundary pieces.

Shared by :mod:`rasterfield.io.ugrid`, :mod:`rasterfield.io.fort14` and :mod:`rasterfield.io.twodm`.
No gmsh here: everything is plain arrays, so meshes from any mesher can be written.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pyproj import CRS, Transformer


@dataclass(frozen=True)
class ExportMesh:
    """A mesh ready to be written.

    Attributes
    ----------
    xy : ndarray of float64, shape (n, 2)
        Coordinates (grid CRS units) of the nodes used by at least one triangle.
    triangles : ndarray of int64, shape (m, 3)
        0-based rows of ``xy``, counterclockwise.
    edges : ndarray of int64, shape (k, 2)
        Every edge of the mesh boundary, once, directed with the mesh on its left.
    groups : ndarray of str, shape (k,)
        Physical group of each edge (``"coast"``, ``"open"``, ...).
    source : ndarray of int64, shape (n,)
        Row of each node in the ``xy`` given to :func:`prepare_mesh`.
    """

    xy: np.ndarray
    triangles: np.ndarray
    edges: np.ndarray
    groups: np.ndarray
    source: np.ndarray


@dataclass(frozen=True)
class BoundaryPiece:
    """A contiguous run of boundary edges of one group.

    Attributes
    ----------
    group : str
        The physical group of its edges.
    nodes : ndarray of int64, shape (p,)
        Rows of :attr:`ExportMesh.xy` in order, the mesh on the left; a ring repeats its first
        node last.
    closed : bool
        The piece is a whole ring of the boundary (it meets no other group).
    island : bool
        A closed ring running clockwise (the mesh on its left): the coast of a hole in the mesh.
        A closed ring running counterclockwise is the outer edge of a basin with no other group.
    """

    group: str
    nodes: np.ndarray
    closed: bool
    island: bool


def prepare_mesh(xy, triangles, boundary_edges, boundary_group) -> ExportMesh:
    """Check a mesh, drop the nodes no triangle uses, orient triangles and boundary edges.

    Parameters
    ----------
    xy : array_like of float, shape (n, 2)
        Node coordinates (grid CRS units).
    triangles : array_like of int, shape (m, 3)
        0-based rows of ``xy``, either orientation.
    boundary_edges : array_like of int, shape (k, 2)
        0-based node pairs: every edge of the mesh boundary (an edge of exactly one triangle),
        each once, in either direction.
    boundary_group : array_like of str, shape (k,)
        Physical group of each boundary edge (``"coast"`` or ``"open"`` for rasterfield meshes).

    Returns
    -------
    ExportMesh
        Nodes renumbered to those the triangles use, in their original order.

    Raises
    ------
    ValueError
        Wrong shapes, node indices out of range, non-finite coordinates, a triangle of zero area,
        an edge shared by more than two triangles, a boundary edge that is not on the mesh
        boundary or is given twice, or a boundary edge left without a group (all named).
    """
    xy = np.asarray(xy, dtype=np.float64)
    triangles = np.asarray(triangles)
    edges = np.asarray(boundary_edges).reshape(-1, 2) if len(boundary_edges) else \
        np.empty((0, 2), np.int64)
    groups = np.asarray(boundary_group, dtype=str).reshape(-1)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy must have shape (n, 2), got {xy.shape}")
    if not np.isfinite(xy).all():
        raise ValueError(f"xy: non-finite coordinates at node(s) "
                         f"{np.flatnonzero(~np.isfinite(xy).all(axis=1))[:5].tolist()}")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise ValueError(f"triangles must have shape (m, 3) with m > 0, got {triangles.shape}")
    if not np.issubdtype(triangles.dtype, np.integer) or not np.issubdtype(edges.dtype,
                                                                            np.integer):
        raise ValueError("triangles and boundary_edges must hold integer node indices")
    if len(groups) != len(edges):
        raise ValueError(f"boundary_group has {len(groups)} entries for {len(edges)} edges")
    n = len(xy)
    for name, a in (("triangles", triangles), ("boundary_edges", edges)):
        bad = (a < 0) | (a >= n)
        if bad.any():
            row = int(np.flatnonzero(bad.any(axis=1))[0])
            raise ValueError(f"{name}[{row}] = {a[row].tolist()}: node index outside "
                             f"0..{n - 1}")
    triangles = triangles.astype(np.int64)
    edges = edges.astype(np.int64)

    p = xy[triangles]
    area2 = ((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
             - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1]))
    if (area2 == 0).any():
        k = int(np.flatnonzero(area2 == 0)[0])
        raise ValueError(f"triangles[{k}] = {triangles[k].tolist()} has zero area")
    triangles = np.where((area2 < 0)[:, None], triangles[:, [0, 2, 1]], triangles)

    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    key, first, count = np.unique(np.sort(directed, axis=1), axis=0, return_index=True,
                                  return_counts=True)
    if (count > 2).any():
        raise ValueError(f"edge {key[count > 2][0].tolist()} is shared by more than two "
                         "triangles")
    free_key, free = key[count == 1], directed[first[count == 1]]

    given = np.sort(edges, axis=1)
    gkey, gcount = np.unique(given, axis=0, return_counts=True)
    if (gcount > 1).any():
        raise ValueError(f"boundary edge {gkey[gcount > 1][0].tolist()} is given more than once")
    pos = _rows_in(given, free_key)
    if (pos < 0).any():
        k = int(np.flatnonzero(pos < 0)[0])
        raise ValueError(f"boundary_edges[{k}] = {edges[k].tolist()} is not on the mesh "
                         "boundary (it is not an edge of exactly one triangle)")
    missing = np.ones(len(free_key), bool)
    missing[pos] = False
    if missing.any():
        raise ValueError(f"{int(missing.sum())} edge(s) of the mesh boundary have no group, "
                         f"the first at nodes {free_key[missing][0].tolist()}")

    used = np.unique(triangles)
    renumber = np.full(n, -1, np.int64)
    renumber[used] = np.arange(len(used))
    return ExportMesh(xy[used], renumber[triangles], renumber[free[pos]], groups, used)


def label_boundary(triangles, coast_edges) -> tuple[np.ndarray, np.ndarray]:
    """Every edge of the mesh boundary, grouped ``"coast"`` if it is in ``coast_edges`` and
    ``"open"`` otherwise (the domain edge of rasterfield's sea geometry).

    Parameters
    ----------
    triangles : array_like of int, shape (m, 3)
    coast_edges : array_like of int, shape (c, 2)
        Node pairs of the coast's 1D elements (``Mesh.boundary`` of :mod:`rasterfield.mesh_report`).

    Returns
    -------
    edges : ndarray of int64, shape (k, 2)
    groups : ndarray of str, shape (k,)

    Raises
    ------
    ValueError
        If a coast edge is not on the mesh boundary.
    """
    t = np.asarray(triangles, dtype=np.int64)
    key, count = np.unique(np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]),
                                   axis=1), axis=0, return_counts=True)
    free = key[count == 1]
    coast = np.sort(np.asarray(coast_edges, dtype=np.int64).reshape(-1, 2), axis=1)
    pos = _rows_in(coast, free)
    if (pos < 0).any():
        k = int(np.flatnonzero(pos < 0)[0])
        raise ValueError(f"coast edge {coast[k].tolist()} is not on the mesh boundary")
    groups = np.full(len(free), "open", dtype="<U5")
    groups[pos] = "coast"
    return free, groups


def boundary_pieces(mesh: ExportMesh) -> list[BoundaryPiece]:
    """Chain the boundary edges into contiguous pieces, one group each, in boundary order.

    A piece ends where its group changes (a coast meeting the open boundary) or where more than
    one edge of its group leaves a node (two rings touching at a node). The pieces come ring by
    ring, each ring followed with the mesh on its left; rings running counterclockwise (outer
    boundaries) come before clockwise ones (islands), as ADCIRC lists external boundaries
    before internal ones. Within a ring, the first piece is the one starting at the lowest
    node number, so the output does not depend on the order of the input edges.

    Parameters
    ----------
    mesh : ExportMesh
        From :func:`prepare_mesh`.

    Returns
    -------
    list of BoundaryPiece
        Together they hold every boundary edge exactly once.
    """
    edges, groups, xy = mesh.edges, mesh.groups, mesh.xy
    pieces = []
    for g in np.unique(groups):
        e = edges[groups == g]
        n_out = np.bincount(e[:, 0], minlength=len(xy))
        n_in = np.bincount(e[:, 1], minlength=len(xy))
        # a node where a piece must end: its group's edges do not simply pass through it
        split = (n_out != 1) | (n_in != 1)
        order = np.argsort(e[:, 0], kind="stable")
        # the first edge leaving each node: the only one, away from split nodes
        leaving = order[np.minimum(np.searchsorted(e[order, 0], np.arange(len(xy))),
                                   len(e) - 1)]
        visited = np.zeros(len(e), bool)
        for k in order:
            if split[e[k, 0]] and not visited[k]:
                pieces.append((g, _walk(e, k, split, leaving, visited)))
        for k in order:
            if not visited[k]:
                pieces.append((g, _walk(e, k, split, leaving, visited)))

    # chain the pieces into rings: each piece ends where the next one starts
    by_start = {}
    for j, (_, nodes) in enumerate(pieces):
        by_start.setdefault(nodes[0], []).append(j)
    done = np.zeros(len(pieces), bool)
    rings = []
    for j in sorted(range(len(pieces)), key=lambda j: pieces[j][1][0]):
        if done[j]:
            continue
        ring = []
        while not done[j]:
            done[j] = True
            ring.append(j)
            nxt = [i for i in by_start.get(pieces[j][1][-1], []) if not done[i]]
            if not nxt:
                break
            j = nxt[0]
        area = sum(_twice_area(xy[pieces[i][1]]) for i in ring)
        rings.append((area <= 0, ring))
    out = []
    for _, ring in sorted(rings, key=lambda r: r[0]):
        for i in ring:
            g, nodes = pieces[i]
            closed = bool(nodes[0] == nodes[-1])
            out.append(BoundaryPiece(str(g), nodes, closed,
                                     closed and _twice_area(xy[nodes]) < 0))
    return out


def node_depth(depth, mesh: ExportMesh, n: int) -> np.ndarray:
    """Depth (positive down) of the nodes :func:`prepare_mesh` kept, from one value per input
    node; zeros when ``depth`` is None.

    Raises
    ------
    ValueError
        If ``depth`` does not have ``n`` values or is not finite at a kept node.
    """
    if depth is None:
        return np.zeros(len(mesh.source))
    depth = np.asarray(depth, dtype=np.float64).reshape(-1)
    if len(depth) != n:
        raise ValueError(f"depth has {len(depth)} values for {n} nodes")
    depth = depth[mesh.source]
    if not np.isfinite(depth).all():
        raise ValueError(f"depth is not finite at {int((~np.isfinite(depth)).sum())} node(s) "
                         "used by triangles")
    return depth


def lonlat(xy, crs) -> np.ndarray:
    """Longitude and latitude (degrees, WGS 84) of points given in ``crs``; shape (n, 2)."""
    xy = np.asarray(xy, dtype=np.float64)
    t = Transformer.from_crs(CRS.from_user_input(crs), CRS.from_epsg(4326), always_xy=True)
    lon, lat = t.transform(xy[:, 0], xy[:, 1])
    return np.column_stack([lon, lat])


def _walk(e, k, split, leaving, visited) -> np.ndarray:
    """Nodes along directed edges ``e`` from edge ``k`` to the next split node (or back to the
    start, for a ring); marks the edges walked in ``visited``."""
    nodes = [e[k, 0]]
    while True:
        visited[k] = True
        v = e[k, 1]
        nodes.append(v)
        if split[v] or v == nodes[0]:
            return np.array(nodes, np.int64)
        k = leaving[v]


def _twice_area(p: np.ndarray) -> float:
    """Twice the signed area swept by the polyline ``p`` (shoelace terms of its edges)."""
    return float(np.sum(p[:-1, 0] * p[1:, 1] - p[1:, 0] * p[:-1, 1]))


def _rows_in(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Position in ``b`` of each row of ``a`` (both (., 2) int arrays, ``b`` sorted unique by
    rows), or -1 where a row of ``a`` is not in ``b``."""
    if len(b) == 0:
        return np.full(len(a), -1, np.int64)
    base = max(int(a.max(initial=0)), int(b.max())) + 1
    ka = a[:, 0] * base + a[:, 1]
    kb = b[:, 0] * base + b[:, 1]
    pos = np.minimum(np.searchsorted(kb, ka), len(kb) - 1)
    return np.where(kb[pos] == ka, pos, -1)
