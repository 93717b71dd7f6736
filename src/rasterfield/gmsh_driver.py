"""The gmsh driver: the only module that drives gmsh meshing.

:func:`mesh_sea` hands a sea geometry (:mod:`rasterfield.geometry`) to gmsh with one spline per
coast piece and lines along the domain edge, sets the background field, meshes the curves
(refining where their edges cross, else refusing them), meshes the surfaces, reads the mesh
back and writes it.

Background fields
-----------------
``pos``: ``size.pos`` (adaptive binary view) merged and used through a PostView field.
``structured``: gmsh's Structured field on ``size.structured`` (and, when the build nested, on
every window's file, combined by Box, Max and Min fields). Both interpolate the size grid
bilinearly between cell centres and hold it constant in the half-cell strip along the grid edge.
``exact``: the kd-tree reference (:class:`rasterfield.exact.ExactField`) through
``gmsh.model.mesh.setSizeCallback``, one Python call per query point, so it is the slow path.
``threshold``: gmsh's own Distance + Threshold fields on the coast curves, the peer a user would
pick for a proximity field alone (benchmarks compare against it).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import shapely

from rasterfield import layout
from rasterfield.geometry import SeaGeometry
from rasterfield.grid import Grid, bilinear
from rasterfield.io._atomic import atomic_path
from rasterfield.mesh_report import (Mesh, MeshError, boundary_crossings, check_boundary,
                                     sliver_sites)
from rasterfield.progress import progress
from rasterfield.quality import quality_report
from rasterfield.timing import Timings

BACKGROUNDS = ("pos", "structured", "exact", "threshold")
ALGORITHMS = {"frontal": 6, "delaunay": 5}
REFINE_RETRIES = 6
"""Times the 1D mesh is refined and redone where its edges cross before it is refused."""
REFINE_FACTOR = 0.25
"""Each refinement caps the size around a crossing at this times its shorter edge: six retries
reach 1/4096 of the size, below the 75-118 m fjord mouths of GSHHS 'l' under 5 km sizes."""
LC_INTEGRATION_PRECISION = 1e-3
"""gmsh's tolerance when it integrates 1 / size along a curve to place the 1D nodes. A raster
field has a kink at every cell edge, and the adaptive .pos small jumps at its quadtree's hanging
nodes, so a tight tolerance makes the adaptive quadrature subdivide for long: the 1D mesh of the
demo took 3.9 s (1e-9), 0.96 s (1e-5), 0.69 s (1e-3) with the Structured field, and that of the
4000^2 benchmark 12.3 s (1e-5) against 1.4 s (1e-3) with the PostView field, for the same number
of boundary edges (+-1 of 8712)."""



class ExactSizer:
    """The exact evaluator as gmsh's size, batched where gmsh allows it.

    Curves: before the 1D mesh, :meth:`set_curve_sizes` evaluates the exact size at many points
    of every curve in one vectorised call and hands them to gmsh as sizes at parametric points,
    which gmsh interpolates linearly along the curve; the callback then leaves curves alone. (The
    1D mesh would otherwise cost one callback per quadrature point: 126,058 of the 151,772
    queries on the demo, at about 0.6 ms each.) Surfaces: one callback per query point, exact.

    gmsh swallows exceptions raised in a callback and then uses size 0, so the first error is
    kept in ``error`` (and re-raised after meshing) while gmsh gets its own size ``lc``. Points
    outside the grid (NaN from the evaluator) keep ``lc`` too: the domain lies inside the grid,
    so only points gmsh probes a hair outside it see that.
    """

    def __init__(self, field):
        self.field = field
        self.error = None
        self.calls = 0
        self.curve_samples = 0
        self._point = np.empty((1, 2))

    def set_curve_sizes(self, gmsh, curve_piece: dict, geometry: SeaGeometry, size, grid):
        """Exact sizes at parametric points of every curve: at least 8 per interval between
        control points and at most a quarter of the raster size apart (CRS units)."""
        curves = list(curve_piece)
        params = []
        for c in curves:
            xy = geometry.pieces[curve_piece[c]].xy
            (lo,), (hi,) = gmsh.model.getParametrizationBounds(1, c)
            length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
            finest = float(bilinear(size, grid, xy[:, 0], xy[:, 1]).min())
            m = max(8 * (len(xy) - 1), math.ceil(4 * length / finest)) + 1
            params.append(np.linspace(lo, hi, m))
        xyz = [gmsh.model.getValue(1, c, u).reshape(-1, 3) for c, u in zip(curves, params)]
        sizes = self.field.final_size(np.vstack(xyz)[:, :2])
        np.nan_to_num(sizes, copy=False, nan=float(np.max(size)))
        offsets = np.cumsum([0] + [len(u) for u in params])
        for k, (c, u) in enumerate(zip(curves, params)):
            gmsh.model.mesh.setSizeAtParametricPoints(1, c, u, sizes[offsets[k]:offsets[k + 1]])
        self.curve_samples = int(offsets[-1])

    def callback(self, dim, tag, x, y, z, lc):
        if dim != 2:
            return lc
        self.calls += 1
        try:
            self._point[0] = x, y
            size = float(self.field.final_size(self._point)[0])
        except Exception as exc:  # noqa: BLE001 (gmsh would hide it and use size 0)
            if self.error is None:
                self.error = exc
            return lc
        return lc if math.isnan(size) else min(size, lc)

def mesh_sea(geometry: SeaGeometry, size: np.ndarray, grid: Grid, path, background="pos",
             algorithm="frontal", files=None, timings=None, exact=None, proximity=None,
             size_at=None, on_mesh=None) -> Mesh:
    """Mesh a sea geometry with gmsh and write it to ``path`` (gmsh .msh 4.1, atomically).

    Parameters
    ----------
    geometry : SeaGeometry
    size, grid
        The size grid (CRS units): its maximum caps gmsh's sizes.
    path : str or Path
        Output .msh file; nothing is written there unless meshing succeeds.
    background : {"pos", "structured", "exact", "threshold"}
        ``threshold`` is gmsh's own Distance + Threshold fields on the coast curves, for
        comparison: it can express a proximity field alone (``proximity``), nothing else.
    algorithm : {"frontal", "delaunay"}
    files : Path
        Folder holding ``size.pos`` and ``size.structured``.
    timings : rasterfield.timing.Timings, optional
        Receives the wall time (s) of "load background", "1D", "2D" and "write".
    exact : ExactSizer, optional
        The exact evaluator, for ``background="exact"``.
    proximity : rasterfield.config.FieldConfig, optional
        The proximity field (ramp f_min, f_max, size_min, size_max) for ``"threshold"``.
    size_at : callable, optional
        ``size_at(x, y)``: the size gmsh meshes with, caps around kept land included, for the
        sliver report (default: the build's nested levels in ``files``, else the base grid,
        capped by ``geometry.caps``).
    on_mesh : callable, optional
        ``on_mesh(mesh)``, called with the final mesh as soon as it is read back, before the
        sliver report and the write (the caller draws it meanwhile).

    Raises
    ------
    MeshError
        Crossing or overlapping boundary edges after the 1D mesh and its refinements
        (coastlines and place named), an empty 2D mesh or a gmsh error.
    """
    import gmsh

    if background not in BACKGROUNDS:
        raise MeshError(f"background must be one of {list(BACKGROUNDS)}, got {background!r}")
    if algorithm not in ALGORITHMS:
        raise MeshError(f"algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}")
    timings = timings or Timings()
    files = Path(files) if files is not None else Path(path).parent
    owner = not gmsh.isInitialized()
    if owner:
        gmsh.initialize(readConfigFiles=False)
    gmsh.model.add("sea")
    gmsh.logger.start()
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        curve_piece = _add_geometry(gmsh, geometry)
        with timings.stage("load background"):
            if background == "threshold":
                field_tag = _threshold(gmsh, curve_piece, geometry, proximity)
            else:
                field_tag = _background(gmsh, background, files, exact)
            if background == "exact":
                exact.set_curve_sizes(gmsh, curve_piece, geometry, size, grid)
            if geometry.caps:
                field_tag = _caps(gmsh, geometry.caps, field_tag, float(np.max(size)))
        # gmsh meshes surfaces in parallel, one per thread (the strips of cut_strips), the
        # same mesh on any number of threads (tested); a Python size callback would serialise
        # on the GIL. Curves stay on one thread: on two, the 1D mesh of the tuned Arctic at
        # N = 20 took 2.7 s instead of 4.5 s, the same mesh, but a Structured background with
        # Ball refinements failed there with "Wrong mesh element size lc = 0" (test_mesh's
        # cape and rock): gmsh's fields set themselves up at their first evaluation, not
        # safely from two threads; the 2D meshing comes after the 1D mesh has evaluated them.
        threads = 1 if background == "exact" else min(os.cpu_count() or 1,
                                                      len(geometry.surfaces))
        for name, value in (("Mesh.MeshSizeExtendFromBoundary", 0), ("Mesh.MeshSizeFromPoints", 0),
                            ("General.NumThreads", threads), ("Mesh.MaxNumThreads2D", threads),
                            ("Mesh.MeshSizeFromCurvature", 0),
                            ("Mesh.MeshSizeMax", float(np.max(size))),
                            ("Mesh.MaxNumThreads1D", 1),
                            ("Mesh.Algorithm", ALGORITHMS[algorithm]),
                            ("Mesh.LcIntegrationPrecision", LC_INTEGRATION_PRECISION)):
            gmsh.option.setNumber(name, value)
        # gmsh's logger hands its messages over only after each generate() call, so progress
        # is counted by stage (curves, surfaces, optimisation)
        with progress(3, "gmsh meshing", unit="stages") as bar:
            with timings.stage("1D"):
                refinement = mesh_curves(gmsh, curve_piece, geometry, field_tag,
                                         float(np.max(size)), exact)
            bar.update()
            with timings.stage("2D"):
                _generate(gmsh, 2, exact)
            bar.update()
            # Relocate2D raised the demo's mean gamma 0.962 -> 0.967 in 0.25 s (Laplace2D 0.965
            # in 0.68 s); neither moves boundary nodes, so coastal slivers are mended before
            # meshing (rasterfield.coastclean), not here
            meshed = _read_mesh(gmsh, curve_piece, geometry)
            with timings.stage("optimise"):
                gmsh.model.mesh.optimize("Relocate2D")
            bar.update()
        mesh = _read_mesh(gmsh, curve_piece, geometry)
        if on_mesh is not None and len(mesh.triangles):
            on_mesh(mesh)
        if len(mesh.triangles):
            optimised = quality_report(mesh.xy, mesh.triangles)
            # the sites only where there are slivers (their search reads the nested levels)
            mesh.slivers = {"meshed": quality_report(meshed.xy, meshed.triangles),
                            "optimised": optimised,
                            "sites": sliver_sites(
                                mesh.xy, mesh.triangles, mesh.boundary, mesh.boundary_piece,
                                None, size_at or geometry.caps.capped(
                                    _final_size(size, grid, files)),
                                removed=geometry.removed, balls=refinement["first"])[:20]
                            if optimised["below"] else []}
        mesh.refinement = refinement
        if not len(mesh.triangles):
            raise MeshError("gmsh made no triangles: " + "; ".join(mesh.warnings[-3:]))
        with timings.stage("write"):
            with atomic_path(path) as tmp:
                # gmsh picks the format from the extension, which the temporary name hides
                gtmp = tmp.with_name(tmp.name + ".msh")
                try:
                    gmsh.write(str(gtmp))
                    os.replace(gtmp, tmp)
                finally:
                    gtmp.unlink(missing_ok=True)
        mesh.warnings = _gmsh_warnings(gmsh)
        return mesh
    finally:
        gmsh.logger.stop()
        gmsh.model.remove()
        if owner:
            gmsh.finalize()

def _final_size(size, grid, files: Path):
    """``size_at(x, y)``: the size gmsh meshed with, nested levels and all (from the build in
    ``files``; the base grid where it holds none)."""
    import json

    from rasterfield.nesting import nested_size_at

    try:
        at = nested_size_at(files, json.loads((files / layout.BUILD_JSON).read_text()), size, grid)
    except (OSError, ValueError):
        at = None
    return at or (lambda x, y: bilinear(size, grid, x, y))


def _add_geometry(gmsh, geometry: SeaGeometry) -> dict:
    """Points, curves, loops, surfaces and physical groups; returns curve tag -> piece index.
    A cut between two strips (:func:`rasterfield.geometry.cut_strips`) is one line, in both
    surfaces' loops (reversed in the second), and in no physical group: it is inside the sea."""
    geo = gmsh.model.geo
    curve_piece = {}
    coast, open_ = [], []
    surfaces = []
    points, cuts = {}, {}

    def point(x, y) -> int:
        # the ends of pieces, shared by the rings of two strips where a cut meets the coast
        if (x, y) not in points:
            points[x, y] = geo.addPoint(x, y, 0.0)
        return points[x, y]

    for rings in geometry.surfaces:
        loops = []
        for ring in rings:
            pieces = [geometry.pieces[k] for k in ring]
            starts = [point(*map(float, p.xy[0])) for p in pieces]
            curves = []
            for j, (k, p) in enumerate(zip(ring, pieces)):
                end = starts[(j + 1) % len(pieces)]
                if p.kind == "coast":
                    # one spline through all kept points: gmsh places the nodes by the size field
                    tags = [starts[j], *(geo.addPoint(x, y, 0.0) for x, y in p.xy[1:-1]), end]
                    c = geo.addSpline(tags) if len(tags) > 2 else geo.addLine(*tags)
                    curves.append(c)
                    coast.append(c)
                    curve_piece[c] = k
                    continue
                tags = [starts[j], *(point(float(x), float(y)) for x, y in p.xy[1:-1]), end]
                for a, b in zip(tags[:-1], tags[1:]):
                    if (b, a) in cuts:
                        curves.append(-cuts[b, a])
                        continue
                    c = geo.addLine(a, b)
                    curves.append(c)
                    curve_piece[c] = k
                    if p.kind == "cut":
                        cuts[a, b] = c
                    else:
                        open_.append(c)
            loops.append(geo.addCurveLoop(curves))
        surfaces.append(geo.addPlaneSurface(loops))
    geo.synchronize()
    if coast:
        gmsh.model.setPhysicalName(1, gmsh.model.addPhysicalGroup(1, coast), "coast")
    if open_:
        gmsh.model.setPhysicalName(1, gmsh.model.addPhysicalGroup(1, open_), "open")
    gmsh.model.setPhysicalName(2, gmsh.model.addPhysicalGroup(2, surfaces), "sea")
    return curve_piece

def _background(gmsh, background: str, files: Path, exact) -> int | None:
    """Set the background field; returns its tag (None for the exact callback)."""
    f = gmsh.model.mesh.field
    if background == "pos":
        path = files / layout.SIZE_POS
        before = set(gmsh.view.getTags())
        gmsh.merge(str(path))
        tags = sorted(set(gmsh.view.getTags()) - before)
        if not tags:
            raise MeshError(f"{path}: gmsh read no view from it")
        tag = f.add("PostView")
        f.setNumber(tag, "ViewTag", tags[-1])
        f.setAsBackgroundMesh(tag)
        return tag
    elif background == "structured":
        tag = _structured(f, files)
        f.setAsBackgroundMesh(tag)
        return tag
    gmsh.model.mesh.setSizeCallback(exact.callback)
    return None


OUTSIDE = 1e30
"""What a nested level's field says beyond its window, and its parent's inside it."""


def _structured(f, files: Path) -> int:
    """gmsh fields reading ``size.structured`` and, for a nested build, every window's
    Structured file (build.json ``nesting.windows``): each level's field, raised to
    :data:`OUTSIDE` outside its window and inside its children's (Box fields), and the Min of
    them, so that each point gets the finest level holding it, bilinear in it, as ``size.pos``
    holds them (:func:`rasterfield.nesting.composite`). Returns the field's tag."""
    import json

    def structured(path: Path) -> int:
        if not path.is_file():
            raise MeshError(f"{path}: missing; build with size.structured among the outputs")
        tag = f.add("Structured")
        f.setString(tag, "FileName", str(path))
        f.setNumber(tag, "TextFormat", 0)
        # clamp beyond the outer nodes (the half-cell strip along the window's edge)
        f.setNumber(tag, "SetOutsideValue", 0)
        return tag

    def box(bounds, inside: float, outside: float) -> int:
        tag = f.add("Box")
        for key, value in zip(("XMin", "YMin", "XMax", "YMax"), bounds):
            f.setNumber(tag, key, value)
        for key, value in (("ZMin", -1.0), ("ZMax", 1.0), ("VIn", inside),
                           ("VOut", outside), ("Thickness", 0.0)):
            f.setNumber(tag, key, value)
        return tag

    base = structured(files / layout.SIZE_STRUCTURED)
    try:
        windows = json.loads((files / layout.BUILD_JSON).read_text())["nesting"]["windows"]
    except (OSError, ValueError, KeyError, TypeError):
        windows = []
    if not windows:
        return base
    levels = [[base]] + [[structured(files / w["structured"]),
                          box(w["bounds"], 0.0, OUTSIDE)] for w in windows]
    for w in windows:  # the parent is raised inside the window
        levels[0 if w["parent"] is None else w["parent"] + 1].append(
            box(w["bounds"], OUTSIDE, 0.0))
    least = []
    for fields in levels:
        if len(fields) == 1:
            least.append(fields[0])
            continue
        tag = f.add("Max")
        f.setNumbers(tag, "FieldsList", fields)
        least.append(tag)
    tag = f.add("Min")
    f.setNumbers(tag, "FieldsList", least)
    return tag


def _caps(gmsh, caps, background: int | None, size_max: float) -> int:
    """The Min of ``background`` and the size caps around kept thin land
    (:class:`rasterfield.coastclean.LandCaps`): per class of widths, a Distance field from
    free points on its coast (points in no curve or surface: they mesh nothing) through a
    linear Threshold, w at the coast to ``size_max`` at (size_max - w) / CAP_GRADE, as
    ``LandCaps.at`` computes it. Set as the background; returns its tag."""
    from rasterfield.coastclean import CAP_GRADE

    f = gmsh.model.mesh.field
    fields = [background] if background is not None else []
    per_class = [[gmsh.model.geo.addPoint(x, y, 0.0) for x, y in points]
                 for points in caps.points]
    gmsh.model.geo.synchronize()
    for w, tags in zip(caps.widths, per_class):
        distance = f.add("Distance")
        f.setNumbers(distance, "PointsList", tags)
        threshold = f.add("Threshold")
        f.setNumber(threshold, "InField", distance)
        for key, value in (("SizeMin", w), ("SizeMax", max(size_max, w)), ("DistMin", 0.0),
                           ("DistMax", max(size_max - w, 0.0) / CAP_GRADE)):
            f.setNumber(threshold, key, float(value))
        fields.append(threshold)
    least = f.add("Min")
    f.setNumbers(least, "FieldsList", fields)
    f.setAsBackgroundMesh(least)
    return least


def _threshold(gmsh, curve_piece: dict, geometry: SeaGeometry, fc) -> int:
    """gmsh's Distance field on the coast curves through a Threshold field: the ramp of Eq. 4-5
    on the distance to the nearest coastline. Each curve is sampled at about size_min / 2."""
    f = gmsh.model.mesh.field
    coast = [c for c, k in curve_piece.items() if geometry.pieces[k].kind == "coast"]
    longest = max(float(np.hypot(*np.diff(geometry.pieces[curve_piece[c]].xy, axis=0).T).sum())
                  for c in coast)
    distance = f.add("Distance")
    f.setNumbers(distance, "CurvesList", coast)
    # Sampling is one count for every curve: the longest sets it
    f.setNumber(distance, "Sampling", max(2, math.ceil(2 * longest / fc.size_min)))
    threshold = f.add("Threshold")
    f.setNumber(threshold, "InField", distance)
    for key, value in (("SizeMin", fc.size_min), ("SizeMax", fc.size_max),
                       ("DistMin", fc.f_min), ("DistMax", fc.f_max)):
        f.setNumber(threshold, key, value)
    f.setAsBackgroundMesh(threshold)
    return threshold

def _generate(gmsh, dim: int, exact) -> None:
    try:
        gmsh.model.mesh.generate(dim)
    except Exception as exc:
        raise MeshError(f"gmsh failed to mesh in {dim}D: {exc}; "
                        + "; ".join(_gmsh_warnings(gmsh)[-3:])) from None
    if exact is not None and exact.error is not None:
        raise MeshError(f"the exact size callback failed: {exact.error}")

def _gmsh_warnings(gmsh) -> list[str]:
    return [m for m in gmsh.logger.get() if m.startswith(("Warning", "Error"))]

def _nodes(gmsh) -> tuple[np.ndarray, np.ndarray]:
    """All mesh nodes: coordinates (n, 2) and a lookup array gmsh tag -> row."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    tags = tags.astype(np.int64)
    lookup = np.full(tags.max() + 1, -1, np.int64)
    lookup[tags] = np.arange(len(tags))
    return coords.reshape(-1, 3)[:, :2], lookup

def _curve_edges(gmsh, curve_piece: dict):
    """1D elements of every curve: node coordinates (n, 2), edges (e, 2) and piece of each."""
    xy, lookup = _nodes(gmsh)
    edges, piece = [], []
    for c, k in curve_piece.items():
        _, _, nodes = gmsh.model.mesh.getElements(1, c)
        if nodes:
            e = lookup[nodes[0].astype(np.int64)].reshape(-1, 2)
            edges.append(e)
            piece.append(np.full(len(e), k))
    return xy, np.concatenate(edges), np.concatenate(piece)

def mesh_curves(gmsh, curve_piece: dict, geometry: SeaGeometry, background: int | None,
                size_max: float, exact=None) -> dict:
    """The 1D mesh, refined where its edges cross or overlap (paper Sec. 2.3), else refused.

    Two coasts closer than the local size (an inlet, a fjord mouth, a rock off a cape) can give
    1D meshes that cross. Around every crossing a gmsh Ball field caps the size at
    ``REFINE_FACTOR`` times the shorter of the two edges, within the longer one's length (so
    both edges are inside) and grading back to ``size_max`` over as much again; the background
    becomes the Min of its field and all the balls, and the 1D mesh is redone, up to
    ``REFINE_RETRIES`` times. The cap is local, so the rest of the mesh is unchanged.

    Returns
    -------
    dict
        ``places`` (balls added), ``retries`` (1D meshes redone) and ``first``: up to ten
        places as ``x``, ``y``, ``radius``, ``size`` (the cap) and ``names`` (the coastlines).

    Raises
    ------
    MeshError
        Crossings left after the last retry (see :func:`check_boundary`).
    """
    f = gmsh.model.mesh.field
    balls, places = [], []
    for retry in range(REFINE_RETRIES + 1):
        _generate(gmsh, 1, exact)
        xy, edges, piece = _curve_edges(gmsh, curve_piece)
        lines, a, b = boundary_crossings(xy, edges)
        if not len(a) or retry == REFINE_RETRIES:
            break
        centre = shapely.get_coordinates(shapely.point_on_surface(
            shapely.intersection(lines[a], lines[b])))
        length = np.column_stack([shapely.length(lines[a]), shapely.length(lines[b])])
        radius, cap = length.max(axis=1), REFINE_FACTOR * length.min(axis=1)
        for k in _spread(centre, radius, cap):
            ball = f.add("Ball")
            for key, value in (("XCenter", centre[k, 0]), ("YCenter", centre[k, 1]),
                               ("Radius", radius[k]), ("Thickness", radius[k]),
                               ("VIn", cap[k]), ("VOut", size_max)):
                f.setNumber(ball, key, float(value))
            balls.append(ball)
            names = sorted({n for e in (a[k], b[k]) for n in geometry.pieces[piece[e]].names})
            places.append({"x": float(centre[k, 0]), "y": float(centre[k, 1]),
                           "radius": float(radius[k]), "size": float(cap[k]), "names": names})
        least = f.add("Min")
        f.setNumbers(least, "FieldsList", balls + ([background] if background else []))
        f.setAsBackgroundMesh(least)
        gmsh.model.mesh.clear()
    refinement = {"places": len(places), "retries": retry, "first": places[:10]}
    check_boundary(xy, edges, piece, geometry, refinement)
    return refinement

def _spread(centre: np.ndarray, radius: np.ndarray, cap: np.ndarray) -> list[int]:
    """Indices of the crossings that get a ball, finest cap first, skipping a crossing that
    lies inside a ball already taken (many crossing pairs share one place)."""
    taken = []
    for k in np.argsort(cap, kind="stable"):
        if not taken or (np.hypot(*(centre[taken] - centre[k]).T) > radius[taken]).all():
            taken.append(int(k))
    return taken

def _read_mesh(gmsh, curve_piece: dict, geometry: SeaGeometry) -> Mesh:
    xy, lookup = _nodes(gmsh)
    tri_tags, tri_nodes = gmsh.model.mesh.getElementsByType(2)
    triangles = lookup[tri_nodes.astype(np.int64)].reshape(-1, 3)
    quality = (gmsh.model.mesh.getElementQualities(tri_tags, "gamma") if len(tri_tags)
               else np.empty(0))
    coast = [c for c, k in curve_piece.items() if geometry.pieces[k].kind == "coast"]
    boundary = [lookup[gmsh.model.mesh.getElements(1, c)[2][0].astype(np.int64)].reshape(-1, 2)
                for c in coast]
    boundary_piece = np.repeat(np.array([curve_piece[c] for c in coast], np.int64),
                               [len(e) for e in boundary])
    boundary = np.concatenate(boundary) if boundary else np.empty((0, 2), np.int64)
    # the spline control points are geometric points with a node each but no element: keep
    # only the nodes of the triangles, as the .msh file (saving physical groups only) does
    used, triangles = np.unique(triangles, return_inverse=True)
    renumber = np.full(len(xy), -1, np.int64)
    renumber[used] = np.arange(len(used))
    return Mesh(xy[used], triangles.reshape(-1, 3), np.asarray(quality), renumber[boundary],
                boundary_piece, _gmsh_warnings(gmsh))
