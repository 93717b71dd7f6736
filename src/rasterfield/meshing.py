"""``rasterfield mesh``: reuse (or compute) the build of a config, build the sea geometry, mesh
it with gmsh (:mod:`rasterfield.gmsh_driver`) and write the report (:mod:`rasterfield.mesh_report`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from contextlib import nullcontext
from pathlib import Path

from rasterfield import layout
from rasterfield._drawer import Drawer
from rasterfield.coastclean import strait_sides
from rasterfield.config import Config, as_config
from rasterfield.geometry import sea_geometry
from rasterfield.grid import bilinear
from rasterfield.gmsh_driver import ALGORITHMS, ExactSizer, mesh_sea
from rasterfield.inputs import named, prepare, without
from rasterfield.nesting import nested_size_at
from rasterfield.pipeline import ISLANDS_DROPPED, record_files
from rasterfield.io.geotiff import read_geotiff
from rasterfield.mesh_report import (MeshError, elements_across, quality,
                                     size_conformity)
from rasterfield.timing import Timings, peak_memory

log = logging.getLogger(__name__)

MESH_BACKGROUNDS = ("pos", "structured", "exact")
"""The size fields ``rasterfield mesh`` hands to gmsh (see :mod:`rasterfield.gmsh_driver`)."""


def run_mesh(config, out_dir, background: str = "pos", algorithm: str | None = None,
             window=None, export=(), figures: bool = True) -> dict:
    """Mesh the sea of a config: reuse or compute its build, mesh it, report.

    Parameters
    ----------
    config : str, Path, dict or Config
        The config (see :func:`rasterfield.config.as_config`).
    out_dir : str or Path
        Output folder. A build of the same config (same fingerprint, every file it needs present
        and matching the build's manifest) is reused; otherwise the build is computed first and
        committed together with the mesh. Everything is committed as one step
        (:func:`rasterfield.transaction.writing`): after a failure the folder holds what it held
        before.
    background : {"pos", "structured", "exact"}
        Size field handed to gmsh (see :mod:`rasterfield.gmsh_driver`).
    algorithm : {"frontal", "delaunay"}, optional
        gmsh 2D algorithm 6 or 5; default ``[mesh] algorithm`` of the config.
    window : (xmin, ymin, xmax, ymax), optional
        Zoom of ``mesh.png`` (grid CRS units); must overlap the mesh domain.
    export : sequence of {"ugrid", "fort14", "2dm"}
        Model formats to write beside ``mesh.msh`` (:mod:`rasterfield.io.exports`).
    figures : bool
        Draw ``mesh.png`` (and ``size.png`` when this run builds).

    Returns
    -------
    dict
        The report written to ``mesh.json`` (see :func:`rasterfield.mesh_report.format_report`).

    Raises
    ------
    MeshError, rasterfield.geometry.GeometryError, ConfigError, GridError, FolderBusy
        With nothing changed in ``out_dir``.
    """
    from rasterfield import transaction
    from rasterfield.io.exports import parse_formats

    t_start = time.perf_counter()
    config = as_config(config)
    algorithm = algorithm or config.mesh.algorithm
    if algorithm not in ALGORITHMS:
        raise MeshError(f"algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}")
    if background not in MESH_BACKGROUNDS:
        raise MeshError(f"background must be one of {list(MESH_BACKGROUNDS)}, got "
                        f"{background!r}")
    export = parse_formats(",".join(export)) if export else []
    window = _check_window(window, config)
    out_dir = Path(out_dir)
    owns = [layout.is_mesh_output]  # becomes the build's when this run builds first
    with transaction.writing(out_dir, owns=lambda rel: owns[0](rel)) as stage:
        timings = Timings()
        with Drawer(timings) if figures else nullcontext() as drawer:
            with timings.stage("size grid"):
                reused, why = reusable(out_dir, config)
                src = out_dir
                if not reused:
                    from rasterfield.pipeline import write_build

                    log.info("building first: %s", why)
                    write_build(config, stage, plot=figures, drawer=drawer)
                    src, owns[0] = stage, layout.is_build_output
            report = _mesh(config, src, stage, background, algorithm, window, export, timings,
                           drawer)
            report["timings_s"] = timings.stages
        if figures and not reused:
            record_files(stage, [layout.SIZE_PNG])
        report["stages_beside"] = drawer.names if figures else []
        report["build_reused"] = reused
        if not reused:
            report["build_reason"] = why
        report["total_s"] = time.perf_counter() - t_start
        report["peak_memory_bytes"] = peak_memory()
        (stage / layout.MESH_JSON).write_text(json.dumps(report, indent=2, default=float))
    return report


def mesh_geometry(config, built: dict, size, grid, mesh_size_at=None):
    """The sea geometry gmsh meshes for a build (``built``: its build.json; its base size
    grid): the config's coastlines without the islands the build dropped for their size (the
    mesh and the field see one set), judged against the nested sizes ``mesh_size_at``
    (:func:`rasterfield.nesting.nested_size_at`; None: the base grid), set members kept.
    Returns ``(inputs, geometry, dropped_ids)``."""
    inputs = prepare(config)
    dropped = built.get("islands", {}).get("dropped_ids", [])
    if dropped:
        inputs = without(inputs, inputs.coastlines.index(dropped), ISLANDS_DROPPED)
    geometry = sea_geometry(inputs.coastlines, size, grid, config.mesh.bounds,
                            config.mesh.min_island_area, config.mesh.coarsen,
                            straits=strait_sides(config, inputs),
                            corner_angle=config.mesh.corner_angle or None,
                            mesh_size_at=mesh_size_at,
                            keep=named(inputs.sets), strips=config.mesh.strips,
                            keep_member_land=config.mesh.keep_member_land)
    return inputs, geometry, dropped


def _mesh(config, src: Path, stage: Path, background, algorithm, window, export, timings,
          drawer: Drawer | None) -> dict:
    """Mesh from the build in ``src``, writing the mesh files into ``stage``; mesh.png drawn
    on ``drawer`` (None: no figure)."""
    size, grid = read_geotiff(src / layout.SIZE_TIF)
    built = json.loads((src / layout.BUILD_JSON).read_text())
    with timings.stage("geometry"):
        # the nested windows are read once: for the geometry, the sliver sites, the sections
        mesh_size_at = nested_size_at(src, built, size, grid)
        inputs, geometry, dropped = mesh_geometry(config, built, size, grid, mesh_size_at)
    size_at = geometry.caps.capped(mesh_size_at or (lambda x, y: bilinear(size, grid, x, y)))
    for c in geometry.close[:5]:
        log.warning("coastlines %s and %s are %.4g apart at x=%.6g, y=%.6g, where the size is "
                    "%.4g: their 1D meshes may cross (a strait or group field there resolves it)",
                    c["names"][0], c["names"][1], c["gap"], c["x"], c["y"], c["size"])
    sizer = None
    if background == "exact":
        from rasterfield.exact import ExactField

        with timings.stage("exact field"):
            sizer = ExactSizer(ExactField.from_inputs(inputs))
    if drawer is not None:
        from rasterfield.plot import coast_lines, draw_frame, make_frame, size_range_km

        # mesh.png's frame is made while gmsh meshes, the mesh drawn into it after
        drawer.prepare("frame of mesh.png", make_frame, "mesh", grid.crs,
                       window or geometry.bounds, coast_lines(geometry), True,
                       size_range_km(size, grid.crs), window is not None)

    def draw(mesh) -> None:  # while the mesh is reported and written
        drawer.submit("figure", draw_frame, stage / layout.MESH_PNG, "mesh", mesh.xy,
                      mesh.triangles, quality=mesh.quality,
                      title=f"mesh of {config.path.name} ({len(mesh.triangles):,} triangles)")

    mesh = mesh_sea(geometry, size, grid, stage / layout.MESH_MSH, background=background,
                    algorithm=algorithm, files=src, timings=timings, exact=sizer,
                    size_at=size_at, on_mesh=draw if drawer is not None else None)
    with timings.stage("report"):
        edges = mesh.edges()
        report = {
            "config": str(config.path),
            "fingerprint": config.fingerprint(),
            "background": background,
            "algorithm": algorithm,
            "nodes": int(len(mesh.xy)),
            "triangles": int(len(mesh.triangles)),
            "quality_gamma": quality(mesh.quality),
            "slivers": mesh.slivers,
            "size_conformity": size_conformity(mesh.xy, edges, size_at),
            "elements_across": elements_across(config, inputs, src, built, geometry, mesh,
                                               edges, size_at),
            "geometry": geometry.summary(),
            "islands_dropped_by_build": len(dropped),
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
    if export:
        from rasterfield.io.exports import depth_at_nodes, write_exports

        with timings.stage("exports"):
            depth = None
            if config.bathymetry:
                from rasterfield.bathymetry import depth_of

                depth = depth_at_nodes(depth_of(config, grid)[0], grid, mesh.xy)
            report["exports"] = write_exports(stage, export, mesh.xy, mesh.triangles,
                                              mesh.boundary, grid.crs, depth=depth,
                                              title=f"rasterfield mesh of {config.path.name}")
    return report


def _check_window(window, config):
    """The ``--window`` zoom as four floats, refused before any meshing when it is not finite,
    inverted or outside the mesh domain."""
    if window is None:
        return None
    try:
        w = tuple(float(v) for v in window)
    except (TypeError, ValueError):
        raise MeshError(f"window must be four numbers XMIN YMIN XMAX YMAX, got {window!r}")
    if len(w) != 4 or not all(math.isfinite(v) for v in w):
        raise MeshError(f"window must be four finite numbers XMIN YMIN XMAX YMAX, got {window!r}")
    if not (w[0] < w[2] and w[1] < w[3]):
        raise MeshError(f"window {list(w)} is inverted: need XMIN < XMAX and YMIN < YMAX")
    from rasterfield.inputs import grid_of

    domain = config.mesh.bounds or grid_of(config.grid).bounds
    if w[2] <= domain[0] or w[0] >= domain[2] or w[3] <= domain[1] or w[1] >= domain[3]:
        raise MeshError(f"window {list(w)} lies outside the mesh domain {list(domain)} "
                        "(grid CRS units)")
    return w


def reusable(out_dir: Path, config: Config) -> tuple[bool, str]:
    """Whether ``out_dir`` holds a complete build of this very config, and if not, why: no
    build, another config or inputs (fingerprint), or files missing or not matching the build's
    manifest (a mixed or damaged folder)."""
    from rasterfield.transaction import verify

    try:
        done = json.loads((out_dir / layout.BUILD_JSON).read_text())
    except FileNotFoundError:
        return False, f"no {layout.BUILD_JSON} in {out_dir}"
    except (OSError, ValueError) as exc:
        return False, f"{out_dir / layout.BUILD_JSON} cannot be read ({exc})"
    if done.get("fingerprint") != config.fingerprint():
        return False, (f"the build in {out_dir} is of another config or other inputs "
                       "(fingerprint differs)")
    manifest = done.get("manifest", {})
    missing = [f for f in layout.reuse_files(config) if f not in manifest]
    bad = missing + verify(out_dir, manifest)
    if bad:
        return False, (f"the build in {out_dir} is incomplete or its files do not match its "
                       f"manifest: {sorted(set(bad))[:5]}")
    return True, "reused"
