"""Meshing the sea with gmsh, the size grid as background field, and the mesh report.

The only module that imports gmsh for meshing. :func:`run_mesh` is what ``rasterfield mesh``
calls: it reuses (or computes) the build of a config, builds the sea geometry
(:mod:`rasterfield.geometry`), hands it to gmsh with one spline per coast piece and lines along
the domain edge, meshes the curves, refuses crossing or overlapping boundary edges, meshes the
surfaces and writes ``mesh.msh``, ``mesh.json`` and ``mesh.png``.

Background fields
-----------------
``pos``: ``size.pos`` (adaptive binary view) merged and used through a PostView field.
``structured``: gmsh's Structured field on ``size.structured``. Both interpolate the size grid
bilinearly between cell centres and hold it constant in the half-cell strip along the grid edge.
``exact``: the kd-tree reference (:class:`rasterfield.exact.ExactField`) through
``gmsh.model.mesh.setSizeCallback``, one Python call per query point, so it is the slow path.

Elements across
---------------
For every strait or group field the narrowest cross-sections are sampled from its criterion grid
(``criteria/<name>.tif``: f = w / n inside the field, f_max beyond): the cells of smallest w in
the sea, at least two widths apart. Each cross-section is the segment between the nearest points
of the two coastlines (port and starboard, or the nearest and the nearest *different* coastline
of the group). Two counts are reported for each:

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

import json
import logging
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import shapely
from scipy import sparse
from scipy.sparse import csgraph

from rasterfield import build as _build
from rasterfield.coastclean import strait_sides
from rasterfield.config import Config, load_config
from rasterfield.geometry import SeaGeometry, sample_size, sea_geometry
from rasterfield.grid import Grid
from rasterfield.io._atomic import atomic_path
from rasterfield.io.geotiff import read_geotiff
from rasterfield.quality import quality_report

log = logging.getLogger(__name__)

BACKGROUNDS = ("pos", "structured", "exact")
ALGORITHMS = {"frontal": 6, "delaunay": 5}
MESH_FILES = ("mesh.msh", "mesh.json", "mesh.png")
SECTIONS_PER_FIELD = 8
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
        t = self.triangles
        e = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
        return np.unique(e, axis=0)


def run_mesh(config_path, out_dir, background: str = "pos", algorithm: str | None = None,
             window=None) -> dict:
    """Mesh the sea of a config: reuse or compute its build, mesh it, report.

    Parameters
    ----------
    config_path : str or Path
        The TOML config.
    out_dir : str or Path
        Output folder. A build of the same config (``build.json`` with the same fingerprint) is
        reused; otherwise :func:`rasterfield.build.build` runs first. The mesh files of an
        earlier run are removed first, so after a failure the folder holds no mesh at all.
    background : {"pos", "structured", "exact"}
        Size field handed to gmsh (see the module docstring).
    algorithm : {"frontal", "delaunay"}, optional
        gmsh 2D algorithm 6 or 5; default ``[mesh] algorithm`` of the config.
    window : (xmin, ymin, xmax, ymax), optional
        Zoom of ``mesh.png`` (CRS units).

    Returns
    -------
    dict
        The report written to ``mesh.json`` (see :func:`format_report`).

    Raises
    ------
    MeshError, rasterfield.geometry.GeometryError, ConfigError, GridError
        With nothing written to ``mesh.msh``.
    """
    t_start = time.perf_counter()
    config = load_config(config_path)
    algorithm = algorithm or config.mesh.algorithm
    if algorithm not in ALGORITHMS:
        raise MeshError(f"algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}")
    if background not in BACKGROUNDS:
        raise MeshError(f"background must be one of {list(BACKGROUNDS)}, got {background!r}")
    out_dir = Path(out_dir)
    # the folder then holds the mesh of this run or none: never an older one beside a new build
    for name in MESH_FILES:
        (out_dir / name).unlink(missing_ok=True)
    timings = _build.Timings()
    with timings.stage("size grid"):
        reused = _reusable(out_dir, config)
        if not reused:
            _build.build(config, out_dir)
    size, grid = read_geotiff(out_dir / "size.tif")
    with timings.stage("geometry"):
        inputs = _build.prepare(config)
        geometry = sea_geometry(inputs.coastlines, size, grid, config.mesh.bounds,
                                config.mesh.min_island_area, config.mesh.coarsen,
                                straits=strait_sides(config, inputs))  # issue 13: straits kept
    for c in geometry.close[:5]:
        log.warning("coastlines %s and %s are %.4g apart at x=%.6g, y=%.6g, where the size is "
                    "%.4g: their 1D meshes may cross (a strait or group field there resolves it)",
                    c["names"][0], c["names"][1], c["gap"], c["x"], c["y"], c["size"])
    sizer = None
    if background == "exact":
        from rasterfield.exact import ExactField

        with timings.stage("exact field"):
            sizer = ExactSizer(ExactField(inputs))
    mesh = mesh_sea(geometry, size, grid, out_dir / "mesh.msh", background=background,
                    algorithm=algorithm, files=out_dir, timings=timings, exact=sizer)
    with timings.stage("report"):
        edges = mesh.edges()
        report = {
            "config": str(config.path),
            "fingerprint": config.fingerprint(),
            "build_reused": reused,
            "background": background,
            "algorithm": algorithm,
            "nodes": int(len(mesh.xy)),
            "triangles": int(len(mesh.triangles)),
            "quality_gamma": _quality(mesh.quality),
            "slivers": mesh.slivers,  # issue 13: before / after gmsh's optimisation
            "size_conformity": size_conformity(mesh.xy, edges, size, grid),
            "elements_across": elements_across(config, inputs, out_dir, geometry, mesh, edges,
                                               size, grid),
            "geometry": geometry.summary(),
            "boundary_refinement": mesh.refinement,
            "gmsh_warnings": mesh.warnings[:20],
            **({"exact": {"surface_callbacks": sizer.calls,
                          "curve_samples": sizer.curve_samples,
                          # the evaluator has no bathymetry fields and no gradation limiter
                          "fields_left_out": list(sizer.field.excluded)
                          + (["[size] gradation"] if config.size.gradation else [])}}
               if sizer else {}),
            "size_grid": grid.to_dict(),
        }
    with timings.stage("figure"):
        from rasterfield.plot import plot_mesh
        plot_mesh(out_dir / "mesh.png", mesh.xy, mesh.triangles, grid.crs, geometry, window)
    report["timings_s"] = timings.stages
    report["total_s"] = time.perf_counter() - t_start
    report["peak_memory_bytes"] = _build.peak_memory()
    with atomic_path(out_dir / "mesh.json") as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=float))
    return report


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
            finest = float(sample_size(size, grid, xy[:, 0], xy[:, 1]).min())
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


def _reusable(out_dir: Path, config: Config) -> bool:
    """Whether ``out_dir`` holds a complete build of this very config."""
    try:
        done = json.loads((out_dir / "build.json").read_text())
    except (OSError, ValueError):
        return False
    files = ["size.tif", "size.pos", "size.structured"] + [
        f"criteria/{f.name}.tif" for f in config.fields]
    return (done.get("fingerprint") == config.fingerprint()
            and all((out_dir / f).is_file() for f in files))


def mesh_sea(geometry: SeaGeometry, size: np.ndarray, grid: Grid, path, background="pos",
             algorithm="frontal", files=None, timings=None, exact=None, proximity=None) -> Mesh:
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
    timings : rasterfield.build.Timings, optional
        Receives the wall time (s) of "load background", "1D", "2D" and "write".
    exact : ExactSizer, optional
        The exact evaluator, for ``background="exact"``.
    proximity : rasterfield.config.FieldConfig, optional
        The proximity field (ramp f_min, f_max, size_min, size_max) for ``"threshold"``.

    Raises
    ------
    MeshError
        Crossing or overlapping boundary edges after the 1D mesh and its refinements
        (coastlines and place named), an empty 2D mesh or a gmsh error.
    """
    import gmsh

    timings = timings or _build.Timings()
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
        for name, value in (("Mesh.MeshSizeExtendFromBoundary", 0), ("Mesh.MeshSizeFromPoints", 0),
                            ("Mesh.MeshSizeFromCurvature", 0),
                            ("Mesh.MeshSizeMax", float(np.max(size))),
                            ("Mesh.MaxNumThreads1D", 1), ("Mesh.Algorithm", ALGORITHMS[algorithm]),
                            ("Mesh.LcIntegrationPrecision", LC_INTEGRATION_PRECISION)):
            gmsh.option.setNumber(name, value)
        with timings.stage("1D"):
            refinement = mesh_curves(gmsh, curve_piece, geometry, field_tag, float(np.max(size)),
                                     exact)
        with timings.stage("2D"):
            _generate(gmsh, 2, exact)
        # issue 13: Relocate2D raised the demo's mean gamma 0.962 -> 0.967 in 0.25 s (Laplace2D
        # 0.965 in 0.68 s); neither moves boundary nodes, so neither mends a coastal sliver
        meshed = _read_mesh(gmsh, curve_piece, geometry)
        with timings.stage("optimise"):
            gmsh.model.mesh.optimize("Relocate2D")
        mesh = _read_mesh(gmsh, curve_piece, geometry)
        if len(mesh.triangles):
            mesh.slivers = {"meshed": quality_report(meshed.xy, meshed.triangles),
                            "optimised": quality_report(mesh.xy, mesh.triangles)}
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


def _add_geometry(gmsh, geometry: SeaGeometry) -> dict:
    """Points, curves, loops, surfaces and physical groups; returns curve tag -> piece index."""
    geo = gmsh.model.geo
    curve_piece = {}
    coast, open_ = [], []
    surfaces = []
    for rings in geometry.surfaces:
        loops = []
        for ring in rings:
            pieces = [geometry.pieces[k] for k in ring]
            starts = [geo.addPoint(p.xy[0, 0], p.xy[0, 1], 0.0) for p in pieces]
            curves = []
            for j, (k, p) in enumerate(zip(ring, pieces)):
                end = starts[(j + 1) % len(pieces)]
                tags = [starts[j], *(geo.addPoint(x, y, 0.0) for x, y in p.xy[1:-1]), end]
                if p.kind == "coast":
                    # one spline through all kept points: gmsh places the nodes by the size field
                    c = geo.addSpline(tags) if len(tags) > 2 else geo.addLine(*tags)
                    curves.append(c)
                    coast.append(c)
                    curve_piece[c] = k
                else:
                    for a, b in zip(tags[:-1], tags[1:]):
                        c = geo.addLine(a, b)
                        curves.append(c)
                        open_.append(c)
                        curve_piece[c] = k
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
        path = files / "size.pos"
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
        tag = f.add("Structured")
        f.setString(tag, "FileName", str(files / "size.structured"))
        f.setNumber(tag, "TextFormat", 0)
        # clamp beyond the outer nodes (the half-cell strip along the grid edge)
        f.setNumber(tag, "SetOutsideValue", 0)
        f.setAsBackgroundMesh(tag)
        return tag
    gmsh.model.mesh.setSizeCallback(exact.callback)
    return None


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


def _quality(q: np.ndarray) -> dict:
    return {"min": float(q.min()), "mean": float(q.mean()), "p5": float(np.percentile(q, 5))}


def size_conformity(xy: np.ndarray, edges: np.ndarray, size: np.ndarray, grid: Grid) -> dict:
    """Edge length over the size field at the edge's midpoint, for every mesh edge.

    The size is the bilinear interpolation of the size grid (what the backgrounds give).
    Returns ``{"median", "p5", "p95"}``: 1 is a mesh that follows the field exactly.
    """
    a, b = xy[edges[:, 0]], xy[edges[:, 1]]
    mid = (a + b) / 2
    ratio = np.hypot(*(b - a).T) / sample_size(size, grid, mid[:, 0], mid[:, 1])
    p5, median, p95 = np.percentile(ratio, [5, 50, 95])
    return {"median": float(median), "p5": float(p5), "p95": float(p95)}


def elements_across(config: Config, inputs, out_dir: Path, geometry: SeaGeometry, mesh: Mesh,
                    edges: np.ndarray, size: np.ndarray, grid: Grid,
                    per_field: int = SECTIONS_PER_FIELD) -> list[dict]:
    """Elements across the narrowest cross-sections of every strait and group field.

    Returns one dict per field: ``name``, ``criterion``, ``n``, ``sections`` (each with ``x``,
    ``y`` of its middle, ``width`` (CRS units), ``design`` = width / size at the middle, the
    count the size field asks for there (below n where size_min or the floor caps it), ``layers``
    and ``edges_crossed``, see the module docstring) and the ``min`` / ``median`` of each.
    """
    out = []
    fields = [f for f in config.fields if f.criterion in ("strait", "group")]
    if not fields:
        return out
    sea = geometry.polygons()
    shapely.prepare(sea)
    graph = _graph(mesh, edges)
    ids = np.array(inputs.coastlines.ids, dtype=object)
    for fc in fields:
        crit, cgrid = read_geotiff(out_dir / "criteria" / f"{fc.name}.tif")
        sections = []
        for p, s, p_ids, s_ids in narrowest_sections(crit, cgrid, fc, inputs, sea, per_field):
            mid = (p + s) / 2
            width = float(np.hypot(*(s - p)))
            sections.append({
                "x": float(mid[0]), "y": float(mid[1]), "width": width,
                "design": width / float(sample_size(size, grid, mid[0], mid[1])),
                "layers": _layers(graph, mesh.xy, _coast_nodes(mesh, geometry, ids[p_ids]),
                                  _coast_nodes(mesh, geometry, ids[s_ids]), p, s),
                "edges_crossed": _edges_crossed(mesh.xy, edges, p, s)})
        entry = {"name": fc.name, "criterion": fc.criterion, "n": fc.n, "sections": sections}
        for key in ("layers", "edges_crossed", "design"):
            v = [c[key] for c in sections if c[key] is not None]
            entry[key] = ({"min": min(v), "median": float(np.median(v))} if v else None)
        out.append(entry)
    return out


def narrowest_sections(crit: np.ndarray, grid: Grid, fc, inputs, sea, most: int,
                       candidates: int = 20000) -> list[tuple]:
    """Up to ``most`` cross-sections ``(p, s, p_coastlines, s_coastlines)``, narrowest first:
    the port and starboard points and the indices (into the coastlines) of each side.

    The cells of smallest criterion inside the field (f < f_max) and in the sea are taken in
    order, each at least two widths from those already taken; the section is the segment between
    the nearest points of the field's two coastlines to the cell. Sections that leave the sea
    (the two nearest points on either side of an island) are skipped.
    """
    inside = np.flatnonzero(crit.ravel() < fc.f_max * (1 - 1e-6))
    if not inside.size:
        return []
    values = crit.ravel()[inside]
    if values.size > candidates:
        smallest = np.argpartition(values, candidates)[:candidates]
        inside, values = inside[smallest], values[smallest]
    order = inside[np.argsort(values, kind="stable")]
    row, col = np.divmod(order, grid.nx)
    x, y = grid.x[col], grid.y[row]
    wet = shapely.contains_xy(sea, x, y)
    x, y, f = x[wet], y[wet], crit.ravel()[order][wet]
    lines = inputs.coastlines.lines
    if fc.criterion == "strait":
        members = [np.asarray(inputs.sets[fc.port]), np.asarray(inputs.sets[fc.starboard])]
        sides = [shapely.union_all(lines[m]) for m in members]
    else:
        in_group = np.asarray(inputs.sets[fc.set])
        group = lines[in_group]
    free = np.ones(len(x), bool)
    out = []
    while len(out) < most and free.any():
        k = int(np.argmax(free))
        point = shapely.Point(x[k], y[k])
        free &= np.hypot(x - x[k], y - y[k]) > 2 * f[k] * fc.n
        if fc.criterion == "group":
            near = np.argsort(shapely.distance(point, group))[:2]
            sides = list(group[near])
            members = [in_group[near[:1]], in_group[near[1:]]]
        p, s = (np.array(shapely.shortest_line(point, side).coords[1]) for side in sides)
        if np.array_equal(p, s):  # the two coastlines touch: no width to cross
            continue
        t = np.linspace(0.05, 0.95, 19)[:, None]
        along = p + t * (s - p)
        if shapely.contains_xy(sea, along[:, 0], along[:, 1]).all():
            out.append((p, s, *members))
    return out


def _graph(mesh: Mesh, edges: np.ndarray) -> sparse.csr_matrix:
    n = len(mesh.xy)
    ones = np.ones(len(edges), np.int8)
    return sparse.coo_matrix((ones, (edges[:, 0], edges[:, 1])), shape=(n, n)).tocsr()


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
    nodes = np.flatnonzero(corridor)
    src = np.flatnonzero(np.isin(nodes, port_nodes))
    dst = np.flatnonzero(np.isin(nodes, starboard_nodes))
    sub = graph[nodes][:, nodes]
    dist = csgraph.dijkstra(sub, directed=False, unweighted=True, indices=src, min_only=True)
    best = dist[dst].min()
    return int(best) if math.isfinite(best) else None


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
        f"{g['islands_kept']} island(s) kept, {g['islands_dropped']} dropped as too small, "
        f"{g['coast_points_kept']:,} of {g['coast_points_in']:,} coast points kept "
        f"(coarsen {g['coarsen']:g}), {g['coast_points_added']:,} added on segments longer "
        "than the size",
    ]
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
    lines += _build.format_timings(report)
    return "\n".join(lines)
