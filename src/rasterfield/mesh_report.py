"""The mesh report: pure numpy and shapely on nodes, triangles and edges (no gmsh).

Quality, size conformity, the checks of the 1D mesh (crossing boundary edges, paper Sec. 2.3) and
the elements across every width field.

Elements across
---------------
For every width field (strait, group) the narrowest cross-sections are sampled from its criterion
grid (``criteria/<name>.tif``: f = w / n inside the field, f_max beyond): the cells of smallest w
in the sea, at least two widths apart (the cells, and the sections' middles). Each cross-section
is the segment between the nearest points of its two shores (as the criterion defines them: port
and starboard, or the nearest and the nearest *different* coastline of a group). Two counts are
reported for each:

``edges_crossed``
    mesh edges the segment crosses. A segment through a layer of triangles usually crosses two
    edges per layer (one between layers, one inside it), so this is about twice the number of
    elements across.
``layers``
    the fewest mesh edges on any path of edges from one coast to the other within a corridor one
    width wide around the segment: the number of element layers between the coasts. Equilateral
    triangles of side w / n give about 1.15 n, right triangles aligned with the strait n. This is
    the count to hold against the paper's "n elements across".
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely

from rasterfield import criteria
from rasterfield.config import Config
from rasterfield.geometry import SeaGeometry
from rasterfield.grid import Grid
from rasterfield.nesting import read_levels
from rasterfield.quality import edge_keys, unique_edges
from rasterfield.timing import format_timings

SECTIONS_PER_FIELD = 8
LAYERS_CUT = ("no path of mesh edges joins the two shores inside the corridor one width wide "
              "around the section (land or a dropped feature cuts it)")
SHORE_AWAY = ("the {side} shore's nearest mesh node lies {gap:.4g} from the section's end, beyond "
              "the corridor one width wide: that stretch of coast is not in the mesh (removed as "
              "a feature thinner than the local size, or coarsened away)")


class MeshError(ValueError):
    """Meshing refused or failed; the message says why and, for boundaries, where."""

@dataclass
class Mesh:
    """A triangle mesh read back from gmsh.

    Attributes
    ----------
    xy : ndarray of float64, shape (n, 2)
        Node coordinates (CRS units).
    triangles : ndarray of int64, shape (m, 3)
        Node indices (rows of ``xy``) of each triangle.
    quality : ndarray of float64, shape (m,)
        gmsh's gamma quality (inscribed / circumscribed radius, normalised to 1 for equilateral).
    boundary : ndarray of int64, shape (k, 2)
        Node indices of the 1D elements on the coast curves.
    boundary_piece : ndarray of int64, shape (k,)
        Index into the geometry's pieces of the coast piece of each boundary element.
    warnings : list of str
        gmsh's warnings and errors while meshing.
    refinement : dict
        Where the 1D mesh crossed itself and was refined (see :func:`mesh_curves`).
    """

    xy: np.ndarray
    triangles: np.ndarray
    quality: np.ndarray
    boundary: np.ndarray
    boundary_piece: np.ndarray
    warnings: list = field(default_factory=list)
    refinement: dict = field(default_factory=dict)
    slivers: dict = field(default_factory=dict)

    def edges(self) -> np.ndarray:
        """Unique edges (e, 2) of the triangles, as node index pairs (smaller first)."""
        return unique_edges(self.triangles)


def boundary_crossings(xy: np.ndarray, edges: np.ndarray):
    """Pairs of boundary edges that cross or overlap: ``(lines, a, b)``, the edges as shapely
    lines and the indices of the two edges of each pair (``a < b``)."""
    lines = shapely.linestrings(xy[edges])
    a, b = shapely.STRtree(lines).query(lines, predicate="intersects")
    a, b = a[a < b], b[a < b]
    ea, eb = edges[a], edges[b]
    shared = (ea[:, :1] == eb).any(axis=1) | (ea[:, 1:] == eb).any(axis=1)
    # edges sharing a node meet there and must meet nowhere else
    bad = ~shared | ~shapely.touches(lines[a], lines[b])
    return lines, a[bad], b[bad]

def check_boundary(xy: np.ndarray, edges: np.ndarray, piece: np.ndarray,
                   geometry: SeaGeometry, refinement: dict | None = None) -> None:
    """Refuse a 1D mesh whose edges cross or overlap (paper Sec. 2.3).

    Parameters
    ----------
    xy : ndarray (n, 2)
        Node coordinates.
    edges : ndarray of int (e, 2)
        Node indices of the boundary edges.
    piece : ndarray of int (e,)
        Piece of ``geometry`` each edge belongs to (names the coastlines in the message).
    refinement : dict, optional
        What :func:`mesh_curves` tried, for the message.

    Raises
    ------
    MeshError
        Naming the coastlines of the first crossings and where they are.
    """
    lines, a, b = boundary_crossings(xy, edges)
    if not len(a):
        return
    places = []
    for i, j in list(zip(a, b))[:5]:
        p = shapely.intersection(lines[i], lines[j]).representative_point()
        names = [", ".join(geometry.pieces[piece[k]].names) or "open boundary" for k in (i, j)]
        places.append(f"{names[0]} / {names[1]} at x={p.x:.6g}, y={p.y:.6g}")
    tried = (f" after {refinement['retries']} refinement(s) at {refinement['places']} place(s)"
             if refinement and refinement["retries"] else "")
    raise MeshError(
        f"the 1D mesh has {len(a)} pair(s) of crossing or overlapping boundary edges{tried}, "
        f"where coastlines are closer than the local size: {'; '.join(places)}. Refine there (a "
        "strait or group field between those coastlines, or a smaller size_min) or merge them")

def quality(q: np.ndarray) -> dict:
    """min / mean / 5th percentile of gmsh's gamma quality per triangle."""
    return {"min": float(q.min()), "mean": float(q.mean()), "p5": float(np.percentile(q, 5))}

def size_conformity(xy: np.ndarray, edges: np.ndarray, size_at) -> dict:
    """Edge length over the size field at the edge's midpoint, for every mesh edge.

    ``size_at(x, y)``: the size gmsh meshed with (the bilinear interpolation of the size grid,
    of the finest level holding the point where the build nested, capped near kept thin land).
    Returns ``{"median", "p5", "p95"}``: 1 is a mesh that follows the field exactly.
    """
    a, b = xy[edges[:, 0]], xy[edges[:, 1]]
    mid = (a + b) / 2
    ratio = np.hypot(*(b - a).T) / size_at(mid[:, 0], mid[:, 1])
    p5, median, p95 = np.percentile(ratio, [5, 50, 95])
    return {"median": float(median), "p5": float(p5), "p95": float(p95)}

def elements_across(config: Config, inputs, folder, built: dict, geometry: SeaGeometry,
                    mesh: Mesh, edges: np.ndarray, size_at,
                    per_field: int = SECTIONS_PER_FIELD) -> list[dict]:
    """Elements across the narrowest cross-sections of every width field (strait, group).

    ``folder``: the build's folder, from which each field's criterion grid is read (one at a
    time, to keep memory low), ``built`` its build.json; when the build nested, the sections
    are found on the finest level at every place (:func:`rasterfield.nesting.finest_cells`).
    ``size_at(x, y)``: the size gmsh meshed with (the nested field,
    :func:`rasterfield.nesting.nested_size_at`, where the build nested), which ``design`` reads.

    Returns one dict per field: ``name``, ``criterion``, ``n``,
    ``sections`` (each with ``x``, ``y`` of its middle, ``width`` (CRS units), ``design`` =
    width / size at the middle, the count the size field asks for there (below n where size_min
    or the floor caps it), ``layers`` (with ``layers_reason`` where it is None) and
    ``edges_crossed``, see the module docstring) and the ``min`` / ``median`` of each;
    ``unmeshed_sections`` (``x``, ``y``, ``width`` and ``coastlines``, those of the shore with
    no mesh node: a coastline the mesher left out) are candidates skipped for that, and
    ``sections_without_meshed_shores`` counts them.
    """
    out = []
    fields = [f for f in config.fields if criteria.of(f).is_width]
    if not fields:
        return out
    sea = geometry.polygons()
    shapely.prepare(sea)
    graph = _graph(mesh, edges)
    ids = np.array(inputs.coastlines.ids, dtype=object)
    from rasterfield import layout
    from rasterfield.io.geotiff import read_geotiff

    folder = Path(folder)
    nested = bool(built.get("nesting", {}).get("windows"))
    for fc in fields:
        crit, cgrid = read_geotiff(folder / layout.criterion_tif(fc.name))
        windows = read_levels(folder, built, fc.name) if nested else []
        sections, unmeshed = [], []
        # more candidates than kept: a section between islets the geometry dropped (too
        # small) has no shore in the mesh and is skipped, counted
        for p, s, p_ids, s_ids in narrowest_sections(crit, cgrid, fc, inputs, sea,
                                                     4 * per_field, windows=windows):
            if len(sections) == per_field:
                break
            mid = (p + s) / 2
            width = float(np.hypot(*(s - p)))
            p_nodes, s_nodes = _shore_nodes(mesh, geometry, inputs, ids, p_ids, s_ids)
            if not len(p_nodes) or not len(s_nodes):
                # the shore with no mesh node: its coastlines (the first ten)
                names = _source(inputs).ids
                missing = [str(names[k]) for side, nodes in ((p_ids, p_nodes), (s_ids, s_nodes))
                           if not len(nodes) for k in side]
                unmeshed.append({"x": float(mid[0]), "y": float(mid[1]), "width": width,
                                 "coastlines": missing[:10]})
                continue
            layers = _layers(graph, mesh.xy, p_nodes, s_nodes, p, s)
            sections.append({
                "x": float(mid[0]), "y": float(mid[1]), "width": width,
                "design": width / float(size_at(mid[0], mid[1])),
                "layers": layers,
                **({} if layers is not None else
                   {"layers_reason": _cut_reason(mesh.xy, p_nodes, s_nodes, p, s)}),
                "edges_crossed": _edges_crossed(mesh.xy, edges, p, s)})
        entry = {"name": fc.name, "criterion": fc.criterion, "n": fc.n, "sections": sections,
                 "sections_without_meshed_shores": len(unmeshed),
                 "unmeshed_sections": unmeshed}
        for key in ("layers", "edges_crossed", "design"):
            v = [c[key] for c in sections if c[key] is not None]
            entry[key] = ({"min": min(v), "median": float(np.median(v))} if v else None)
        out.append(entry)
    return out

def narrowest_sections(crit: np.ndarray, grid: Grid, fc, inputs, sea, most: int,
                       candidates: int = 20000, windows=()) -> list[tuple]:
    """Up to ``most`` cross-sections ``(p, s, p_coastlines, s_coastlines)``, narrowest first:
    the port and starboard points and the indices (into the coastlines) of each side.

    The cells of smallest criterion inside the field (f < f_max) and in the sea are taken in
    order, each at least two widths from those already taken; the section is the segment between
    the nearest points of the field's two coastlines to the cell. Sections that leave the sea
    (the two nearest points on either side of an island) are skipped, and so are sections whose
    middle lies within two widths of the middle of one kept before (the same section again).
    ``windows``: the field's criterion in nested refinement windows, ``(crit, grid, parent)`` as
    :func:`rasterfield.nesting.read_levels` gives them; each cell is then taken from the
    finest level that holds it.
    """
    from rasterfield.nesting import finest_cells

    levels = [(crit, grid, None), *windows]
    xs, ys, fs = [], [], []
    for (c, g, _), own in zip(levels, finest_cells(levels)):
        inside = np.flatnonzero(own.ravel() & (c.ravel() < fc.f_max * (1 - 1e-6)))
        values = c.ravel()[inside]
        if values.size > candidates:
            smallest = np.argpartition(values, candidates)[:candidates]
            inside, values = inside[smallest], values[smallest]
        row, col = np.divmod(inside, g.nx)
        xs.append(g.x[col])
        ys.append(g.y[row])
        fs.append(values)
    x, y, f = (np.concatenate(a) for a in (xs, ys, fs))
    if not f.size:
        return []
    order = np.argsort(f, kind="stable")
    x, y, f = x[order], y[order], f[order]
    wet = shapely.contains_xy(sea, x, y)
    x, y, f = x[wet], y[wet], f[wet]
    kind = criteria.of(fc)
    free = np.ones(len(x), bool)
    out, taken = [], []  # taken: (middle, width) of the sections kept
    while len(out) < most and free.any():
        k = int(np.argmax(free))
        point = shapely.Point(x[k], y[k])
        free &= np.hypot(x - x[k], y - y[k]) > 2 * kind.width(fc, f[k])
        sides, members = kind.sides(fc, _source(inputs), inputs.members, point)
        p, s = (np.array(shapely.shortest_line(point, side).coords[1]) for side in sides)
        if np.array_equal(p, s):  # the two coastlines touch: no width to cross
            continue
        mid = (p + s) / 2
        # cells two widths apart can still give one section: the nearest shore points of a
        # cell beside a neck between two rounded shores lie at the neck
        if any(np.hypot(*(mid - m)) < 2 * w for m, w in taken):
            continue
        t = np.linspace(0.05, 0.95, 19)[:, None]
        along = p + t * (s - p)
        if shapely.contains_xy(sea, along[:, 0], along[:, 1]).all():
            out.append((p, s, *members))
            taken.append((mid, float(np.hypot(*(s - p)))))
    return out

def _source(inputs):
    """The coastlines the fields were computed from: with clipped sets, their pieces too
    (:class:`rasterfield.inputs.Pieces`)."""
    if inputs.pieces is None:
        return inputs.coastlines
    from rasterfield.coastlines import Coastlines

    pieces = inputs.pieces
    return Coastlines(pieces.ids, pieces.lines, np.full(len(pieces.lines), None, dtype=object))


def _shore_nodes(mesh: Mesh, geometry: SeaGeometry, inputs, ids, p_ids, s_ids):
    """The mesh nodes on the port and on the starboard shore of a section (positions ``p_ids``,
    ``s_ids`` into the fields' source lines). Pieces of clipped sets are nodes of the
    coastline they are cut from; a node of a coastline both shores are cut from goes to the
    shore whose piece is nearer."""
    pieces = inputs.pieces
    if pieces is None:
        return (_coast_nodes(mesh, geometry, ids[p_ids]),
                _coast_nodes(mesh, geometry, ids[s_ids]))
    whole = np.array(inputs.coastlines.ids, dtype=object)
    p_nodes = _coast_nodes(mesh, geometry, whole[pieces.origin[p_ids]])
    s_nodes = _coast_nodes(mesh, geometry, whole[pieces.origin[s_ids]])
    shared = np.intersect1d(p_nodes, s_nodes)
    if shared.size:
        at = shapely.points(mesh.xy[shared])
        to_p = shapely.distance(at, shapely.union_all(pieces.lines[p_ids]))
        to_s = shapely.distance(at, shapely.union_all(pieces.lines[s_ids]))
        p_nodes = np.setdiff1d(p_nodes, shared[to_p > to_s])
        s_nodes = np.setdiff1d(s_nodes, shared[to_s >= to_p])
    return p_nodes, s_nodes


def _graph(mesh: Mesh, edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The mesh's nodes and edges (each once) as adjacency lists in CSR form: ``(indptr,
    indices)``, the neighbours of node k being ``indices[indptr[k]:indptr[k + 1]]``."""
    n = len(mesh.xy)
    a = np.concatenate([edges[:, 0], edges[:, 1]])
    b = np.concatenate([edges[:, 1], edges[:, 0]])
    indptr = np.zeros(n + 1, np.int64)
    np.cumsum(np.bincount(a, minlength=n), out=indptr[1:])
    return indptr, b[np.argsort(a, kind="stable")]


def _hops(graph, allowed: np.ndarray, src: np.ndarray, dst: np.ndarray) -> int | None:
    """Fewest edges from a node of ``src`` to a node of ``dst`` through ``allowed`` nodes
    (bool, per node; breadth first, one frontier at a time), None if none connects."""
    indptr, indices = graph
    seen = ~allowed
    goal = np.zeros(len(allowed), bool)
    goal[dst] = True
    frontier = np.unique(src[allowed[src]])
    seen[frontier] = True
    hops = 0
    while frontier.size:
        if goal[frontier].any():
            return hops
        count = indptr[frontier + 1] - indptr[frontier]
        at = np.repeat(indptr[frontier] - np.cumsum(count) + count, count) + np.arange(count.sum())
        near = indices[at]
        frontier = np.unique(near[~seen[near]])
        seen[frontier] = True
        hops += 1
    return None


def _coast_nodes(mesh: Mesh, geometry: SeaGeometry, coastline_ids) -> np.ndarray:
    """Mesh nodes on the coast pieces that run along any of these coastlines."""
    wanted = set(coastline_ids)
    along = np.array([bool(wanted & set(p.names)) for p in geometry.pieces])
    return np.unique(mesh.boundary[along[mesh.boundary_piece]])

def _layers(graph, xy, port_nodes, starboard_nodes, p, s) -> int | None:
    """Fewest mesh edges from the port coast's nodes to the starboard coast's nodes inside the
    corridor of half-width |s - p| / 2 around the segment ``p``-``s``; None if the corridor is
    cut. Only the section's own two coastlines count as ends: an island or a third coast inside
    the corridor is a node like any other (it once counted as an end, giving 0 or 1 layer)."""
    if not len(port_nodes) or not len(starboard_nodes):
        return None
    d = s - p
    length = float(np.hypot(*d))
    u = d / length
    rel = xy - p
    t = rel @ u / length
    perp = np.abs(rel @ np.array([-u[1], u[0]])) / length
    corridor = (t > -0.5) & (t < 1.5) & (perp <= 0.5)
    # the nodes nearest the section's ends are in, even where the corridor misses the coast
    corridor[port_nodes[np.argmin(np.hypot(*(xy[port_nodes] - p).T))]] = True
    corridor[starboard_nodes[np.argmin(np.hypot(*(xy[starboard_nodes] - s).T))]] = True
    return _hops(graph, corridor, port_nodes, starboard_nodes[corridor[starboard_nodes]])

def _cut_reason(xy, port_nodes, starboard_nodes, p, s) -> str:
    """Why :func:`_layers` found no path: a shore whose nearest mesh node lies outside the
    corridor (farther than half the width from its end of the section), else land across it."""
    half = float(np.hypot(*(s - p))) / 2
    for side, nodes, end in (("port", port_nodes, p), ("starboard", starboard_nodes, s)):
        gap = float(np.hypot(*(xy[nodes] - end).T).min())
        if gap > half:
            return SHORE_AWAY.format(side=side, gap=gap)
    return LAYERS_CUT


def _edges_crossed(xy, edges, p, s) -> int:
    """Number of mesh edges that the segment p-s properly crosses."""
    a, b = xy[edges[:, 0]], xy[edges[:, 1]]
    lo, hi = np.minimum(p, s), np.maximum(p, s)
    near = ((np.maximum(a, b) >= lo) & (np.minimum(a, b) <= hi)).all(axis=1)
    a, b = a[near], b[near]

    def side(o, q, r):
        return np.sign((q[..., 0] - o[..., 0]) * (r[..., 1] - o[..., 1])
                       - (q[..., 1] - o[..., 1]) * (r[..., 0] - o[..., 0]))

    crossed = (side(p, s, a) * side(p, s, b) < 0) & (side(a, b, p) * side(a, b, s) < 0)
    return int(crossed.sum())

def format_report(report: dict) -> str:
    """The mesh report as a few lines of text for the terminal."""
    q, c, g = report["quality_gamma"], report["size_conformity"], report["geometry"]
    lines = [
        f"mesh: {report['nodes']:,} nodes, {report['triangles']:,} triangles "
        f"(background {report['background']}, {report['algorithm']}; size grid "
        f"{'reused' if report['build_reused'] else 'built'})",
        f"quality gamma: min {q['min']:.3f}, mean {q['mean']:.3f}, 5th percentile {q['p5']:.3f}",
        f"size conformity (edge length / size at midpoint): median {c['median']:.3f}, "
        f"5th {c['p5']:.3f}, 95th {c['p95']:.3f}",
        f"geometry: {g['surfaces']} surface(s), {g['coast_curves']} coast curve(s), "
        f"{g['islands_kept']} island(s) kept, {g['islands_dropped']} dropped as too small "
        f"(and {report.get('islands_dropped_by_build', 0)} before the size field was final), "
        f"{g.get('fragments_dropped', 0)} fragment(s) the coast treatment split off islands "
        f"and {g.get('islands_lost', 0)} island(s) it peeled to specks dropped, "
        f"{g['coast_points_kept']:,} of {g['coast_points_in']:,} coast points kept "
        f"(coarsen {g['coarsen']:g}), {g['coast_points_added']:,} added on segments longer "
        "than the size",
    ]
    if g.get("members_lost"):
        lines.append(f"set members' islands left too small to mesh by the coast treatment "
                     f"(thinner than the local size): {', '.join(g['members_lost'][:10])}"
                     + (" ..." if len(g["members_lost"]) > 10 else ""))
    sl = report.get("slivers") or {}
    if sl:
        m, o = sl["meshed"], sl["optimised"]
        lines.append(f"slivers: min gamma {m['min_gamma']:.3f} as meshed, {o['min_gamma']:.3f} "
                     f"after gmsh's optimisation; {o['below']} triangle(s) below "
                     f"{o['threshold']:g}, smallest angle {o['smallest_angle_deg']:.1f} deg")
    thin, moved = g.get("thin_features"), g.get("coast_moved")
    if thin:
        largest = thin["largest"]
        lines.append(f"thin features removed before meshing (thinner than the local size, corners "
                     f"below {thin['corner_angle_deg']:g} deg): {thin['water_removed']} water, "
                     f"{thin['land_removed']} land"
                     + (f"; largest {largest['kind']} {largest['extent']:.4g} long at "
                        f"x={largest['x']:.6g}, y={largest['y']:.6g}" if largest else ""))
    if moved:
        lines.append(f"kept coast moved by at most {moved['max_relative']:.2f} x the local size "
                     f"(tolerance {moved['tolerance_relative']:g}) at x={moved['x']:.6g}, "
                     f"y={moved['y']:.6g}")
    if g["coarsening_reduced_for"]:
        lines.append(f"coarsening reduced for: {', '.join(g['coarsening_reduced_for'][:10])}")
    if g["close_coastlines"]:
        lines.append(f"{len(g['close_coastlines'])} pair(s) of coastlines closer than the local "
                     "size (see mesh.json close_coastlines)")
    r = report["boundary_refinement"]
    if r and r["places"]:
        lines.append(f"crossing coast 1D meshes resolved: size capped at {r['places']} place(s) "
                     f"in {r['retries']} retr{'y' if r['retries'] == 1 else 'ies'} (see mesh.json "
                     "boundary_refinement)")
    for e in report["elements_across"]:
        if e["layers"] is None:
            lines.append(f"elements across {e['name']!r}: no cross-section found in the sea")
            continue
        lines.append(
            f"elements across {e['name']!r} ({e['criterion']}, n = {e['n']:g}, "
            f"{len(e['sections'])} narrowest sections): layers min {e['layers']['min']}, median "
            f"{e['layers']['median']:g}; edges crossed min {e['edges_crossed']['min']}, median "
            f"{e['edges_crossed']['median']:g}; width / size there min "
            f"{e['design']['min']:.3g}, median {e['design']['median']:.3g}")
    if "exact" in report:
        x = report["exact"]
        lines.append(f"exact sizes: {x['curve_samples']:,} curve samples (one batch), "
                     f"{x['surface_callbacks']:,} surface callbacks; fields left out: "
                     f"{x['fields_left_out'] or 'none'}")
    lines += format_timings(report)
    return "\n".join(lines)


def sliver_sites(xy: np.ndarray, triangles: np.ndarray, coast_edges: np.ndarray,
                 coast_curve: np.ndarray, open_edges: np.ndarray | None, size_at, coast_in=None,
                 removed=(), balls=(), threshold: float | None = None) -> list[dict]:
    """Where every triangle below the sliver threshold sits, and what is near it: the
    diagnostic of issue 13 (``scripts/slivers.py`` runs it on a mesh folder).

    Parameters
    ----------
    xy, triangles
        The mesh (CRS units).
    coast_edges : ndarray of int (k, 2)
        Node pairs of the coast's 1D elements, in order along each curve.
    coast_curve : ndarray of int (k,)
        The curve (gmsh tag, or any id) of each coast edge.
    open_edges : ndarray of int (j, 2) or None
        Node pairs of the open boundary's (domain edge's) 1D elements; None: the edges of
        one triangle that are not coast edges.
    size_at : callable
        ``size_at(x, y) -> ndarray``: the size gmsh meshed with (CRS units).
    coast_in : shapely geometry, optional
        The coast as read: how far the meshed coast lies from it there.
    removed : sequence of dict
        Removed features (:func:`rasterfield.coastclean.remove_thin_features`), ``x``, ``y``,
        ``kind``: the nearest is named.
    balls : sequence of dict
        The 1D mesh's refinement balls (``boundary_refinement`` places): whether it lies in one.
    threshold : float, optional
        gamma below which a triangle is listed (default
        :data:`rasterfield.quality.SLIVER_GAMMA`).

    Returns
    -------
    list of dict
        Lowest gamma first: ``x``, ``y`` (centroid), ``gamma``, ``smallest_angle_deg``,
        ``size`` (at the centroid), ``edges_over_size`` (shortest and longest edge over the
        size), ``coast_nodes``, ``open_nodes`` (nodes on each boundary), ``junction`` (a node
        where the coast meets the domain edge), ``sea_angle_deg`` (the smallest angle of the
        sea at its boundary nodes: the sum of the triangle angles there), ``across`` (distance
        from the centroid to the nearest coast edge that is not the triangle's own stretch of
        coast, over the size: below 1 the triangle fills a gap narrower than the size),
        ``size_ratio`` (largest over smallest size at its nodes), ``size_step`` (the same over
        its nodes and 8 points two longest edges from its centroid), ``in_ball``, ``coast_off``
        (largest distance of its coast nodes from the coast as read, over the size),
        ``nearest_removed`` (kind and distance over the size) and ``cause``, a first guess
        from these numbers.
    """
    from rasterfield.quality import SLIVER_GAMMA, triangle_angles, triangle_gamma

    threshold = SLIVER_GAMMA if threshold is None else threshold
    xy = np.asarray(xy, np.float64)
    triangles = np.asarray(triangles)
    gamma = triangle_gamma(xy, triangles)
    bad = np.flatnonzero(gamma < threshold)
    bad = bad[np.argsort(gamma[bad], kind="stable")]
    if not len(bad):
        return []
    if open_edges is None:
        open_edges = _outer_edges(triangles, coast_edges)
    angles = triangle_angles(xy, triangles)
    sea_angle = np.zeros(len(xy))
    np.add.at(sea_angle, triangles.ravel(), angles.ravel())
    on_coast = np.zeros(len(xy), bool)
    on_coast[np.asarray(coast_edges).ravel()] = True
    on_open = np.zeros(len(xy), bool)
    on_open[np.asarray(open_edges).ravel()] = True
    coast_lines = shapely.linestrings(xy[coast_edges]) if len(coast_edges) else None
    tree = shapely.STRtree(coast_lines) if coast_lines is not None else None
    arc = _curve_arc(xy, coast_edges, coast_curve)
    removed_xy = np.array([[f["x"], f["y"]] for f in removed]).reshape(-1, 2)
    out = []
    for k in bad:
        t = triangles[k]
        p = xy[t]
        c = p.mean(axis=0)
        s = float(size_at(np.array([c[0]]), np.array([c[1]]))[0])
        s_nodes = size_at(p[:, 0], p[:, 1])
        lengths = np.hypot(*(p[[1, 2, 0]] - p).T)
        # the size around it, two longest edges off in 8 directions: a step in the field
        around = c + 2 * lengths.max() * _COMPASS
        s_around = np.concatenate([s_nodes, size_at(around[:, 0], around[:, 1])])
        boundary = t[on_coast[t] | on_open[t]]
        site = {
            "x": float(c[0]), "y": float(c[1]), "gamma": float(gamma[k]),
            "smallest_angle_deg": float(angles[k].min()), "size": s,
            "edges_over_size": [float(lengths.min() / s), float(lengths.max() / s)],
            "coast_nodes": int(on_coast[t].sum()), "open_nodes": int(on_open[t].sum()),
            "junction": bool((on_coast[t] & on_open[t]).any()),
            "sea_angle_deg": float(sea_angle[boundary].min()) if len(boundary) else None,
            "across": _across(c, t, tree, coast_edges, coast_curve, arc, s, xy),
            "size_ratio": float(s_nodes.max() / s_nodes.min()),
            "size_step": float(s_around.max() / s_around.min()),
            "in_ball": any(np.hypot(c[0] - b["x"], c[1] - b["y"]) <= 2 * b["radius"]
                           for b in balls),
            "coast_off": None, "nearest_removed": None,
        }
        coast_nodes = t[on_coast[t]]
        if coast_in is not None and len(coast_nodes):
            site["coast_off"] = float(max(shapely.distance(shapely.points(xy[coast_nodes]),
                                                           coast_in)) / s)
        if len(removed_xy):
            d = np.hypot(*(removed_xy - c).T)
            j = int(np.argmin(d))
            site["nearest_removed"] = {"kind": removed[j]["kind"], "distance": float(d[j] / s),
                                       "removed": bool(removed[j]["removed"])}
        site["cause"] = _sliver_cause(site)
        out.append(site)
    return out


_COMPASS = np.column_stack([np.cos(np.arange(8) * np.pi / 4), np.sin(np.arange(8) * np.pi / 4)])

SIZE_STEP = 3.0
"""A sliver whose size field changes more than this factor within two longest edges of it sits at
a step of the field (a cut-off without ``[size] gradation``), which no mesher grades."""


def _outer_edges(triangles, coast_edges) -> np.ndarray:
    """The edges of one triangle only that are not coast edges (the open boundary)."""
    key, n = edge_keys(triangles)
    change = key[1:] != key[:-1]
    once = key[np.r_[True, change] & np.r_[change, True]] if key.size else key
    outer = np.column_stack([once // n, once % n])
    if not len(coast_edges):
        return outer
    n = int(max(outer.max(initial=0), np.max(coast_edges))) + 1
    coast = np.sort(np.asarray(coast_edges), axis=1)
    return outer[~np.isin(outer[:, 0] * n + outer[:, 1], coast[:, 0] * n + coast[:, 1])]


def _curve_arc(xy, edges, curve) -> np.ndarray:
    """Arc length along its curve at the start of every coast edge (edges in curve order)."""
    if not len(edges):
        return np.empty(0)
    length = np.hypot(*(xy[edges[:, 1]] - xy[edges[:, 0]]).T)
    arc = np.cumsum(length) - length
    first = np.flatnonzero(np.r_[True, curve[1:] != curve[:-1]])
    start = np.repeat(arc[first], np.diff(np.r_[first, len(edges)]))
    return arc - start


def _across(c, t, tree, edges, curve, arc, s, xy) -> float | None:
    """The narrowest gap between two stretches of coast at a triangle, over s: from its
    centroid to the nearest coast edge within 3 s that is not the triangle's own stretch
    (another curve, or farther along its curve than twice as far across plus 2 s), and between
    two of its own coast nodes on different stretches (a triangle across a neck)."""
    if tree is None:
        return None
    gaps = []
    own = np.flatnonzero(np.isin(edges, t).any(axis=1))
    near = tree.query(shapely.Point(c), predicate="dwithin", distance=3 * s)
    if len(near):
        d = shapely.distance(shapely.Point(c), tree.geometries[near])
        other = np.ones(len(near), bool)
        for j in own:
            # (a closed curve's far side the other way round is not handled: a sliver's own
            # stretch is short against its curve)
            other &= (curve[near] != curve[j]) | (np.abs(arc[near] - arc[j]) > 2 * d + 2 * s)
        gaps += list(d[other])
    # an edge per node of the triangle: two nodes on different stretches of coast
    first = {}
    for j in own:
        for n in edges[j]:
            if n in t and n not in first:
                first[n] = j
    nodes = list(first)
    for i, a in enumerate(nodes):
        for b in nodes[i + 1:]:
            ja, jb = first[a], first[b]
            d = float(np.hypot(*(xy[a] - xy[b])))
            if curve[ja] != curve[jb] or abs(arc[ja] - arc[jb]) > 2 * d + 2 * s:
                gaps.append(d)
    return float(min(gaps) / s) if gaps else None


def _sliver_cause(site: dict) -> str:
    """A first guess at what made a sliver, from :func:`sliver_sites`'s numbers."""
    if site["junction"]:
        return "coast meets the domain edge"
    if site["sea_angle_deg"] is not None and site["sea_angle_deg"] < 45:
        return "sharp corner of the sea"
    if site["across"] is not None and site["across"] < 1:
        return "gap narrower than the size"
    if site["in_ball"]:
        return "1D refinement ball"
    if site["size_ratio"] > 2 or site.get("size_step", 0) > SIZE_STEP:
        return "size jump"
    if site["open_nodes"]:
        return "domain edge"
    if site["coast_nodes"]:
        return "coast (other)"
    return "interior"
