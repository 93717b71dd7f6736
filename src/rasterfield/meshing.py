"""``rasterfield mesh``: reuse (or compute) the build of a config, build the sea geometry, mesh
it with gmsh (:mod:`rasterfield.gmsh_driver`) and write the report (:mod:`rasterfield.mesh_report`).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from rasterfield import layout
from rasterfield.config import Config, as_config
from rasterfield.geometry import sea_geometry
from rasterfield.gmsh_driver import ALGORITHMS, ExactSizer, mesh_sea
from rasterfield.inputs import prepare
from rasterfield.io._atomic import atomic_path
from rasterfield.io.geotiff import read_geotiff
from rasterfield.mesh_report import (MeshError, elements_across, quality,
                                     size_conformity)
from rasterfield.timing import Timings, peak_memory

log = logging.getLogger(__name__)

MESH_BACKGROUNDS = ("pos", "structured", "exact")
"""The size fields ``rasterfield mesh`` hands to gmsh (see :mod:`rasterfield.gmsh_driver`)."""


def run_mesh(config, out_dir, background: str = "pos", algorithm: str | None = None,
             window=None) -> dict:
    """Mesh the sea of a config: reuse or compute its build, mesh it, report.

    Parameters
    ----------
    config : str, Path, dict or Config
        The config (see :func:`rasterfield.config.as_config`).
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
    config = as_config(config)
    algorithm = algorithm or config.mesh.algorithm
    if algorithm not in ALGORITHMS:
        raise MeshError(f"algorithm must be one of {list(ALGORITHMS)}, got {algorithm!r}")
    if background not in MESH_BACKGROUNDS:
        raise MeshError(f"background must be one of {list(MESH_BACKGROUNDS)}, got "
                        f"{background!r}")
    out_dir = Path(out_dir)
    # the folder then holds the mesh of this run or none: never an older one beside a new build
    for name in layout.MESH_FILES:
        (out_dir / name).unlink(missing_ok=True)
    timings = Timings()
    with timings.stage("size grid"):
        reused = _reusable(out_dir, config)
        if not reused:
            from rasterfield.pipeline import build

            build(config, out_dir)
    size, grid = read_geotiff(out_dir / layout.SIZE_TIF)
    with timings.stage("geometry"):
        inputs = prepare(config)
        geometry = sea_geometry(inputs.coastlines, size, grid, config.mesh.bounds,
                                config.mesh.min_island_area, config.mesh.coarsen)
    for c in geometry.close[:5]:
        log.warning("coastlines %s and %s are %.4g apart at x=%.6g, y=%.6g, where the size is "
                    "%.4g: their 1D meshes may cross (a strait or group field there resolves it)",
                    c["names"][0], c["names"][1], c["gap"], c["x"], c["y"], c["size"])
    sizer = None
    if background == "exact":
        from rasterfield.exact import ExactField

        with timings.stage("exact field"):
            sizer = ExactSizer(ExactField.from_inputs(inputs))
    mesh = mesh_sea(geometry, size, grid, out_dir / layout.MESH_MSH, background=background,
                    algorithm=algorithm, files=out_dir, timings=timings, exact=sizer)
    with timings.stage("report"):
        def read_criterion(name):
            return read_geotiff(out_dir / layout.criterion_tif(name))

        edges = mesh.edges()
        report = {
            "config": str(config.path),
            "fingerprint": config.fingerprint(),
            "build_reused": reused,
            "background": background,
            "algorithm": algorithm,
            "nodes": int(len(mesh.xy)),
            "triangles": int(len(mesh.triangles)),
            "quality_gamma": quality(mesh.quality),
            "size_conformity": size_conformity(mesh.xy, edges, size, grid),
            "elements_across": elements_across(config, inputs, read_criterion, geometry, mesh, edges,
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
        plot_mesh(out_dir / layout.MESH_PNG, mesh.xy, mesh.triangles, grid.crs, geometry, window)
    report["timings_s"] = timings.stages
    report["total_s"] = time.perf_counter() - t_start
    report["peak_memory_bytes"] = peak_memory()
    with atomic_path(out_dir / layout.MESH_JSON) as tmp:
        tmp.write_text(json.dumps(report, indent=2, default=float))
    return report

def _reusable(out_dir: Path, config: Config) -> bool:
    """Whether ``out_dir`` holds a complete build of this very config."""
    try:
        done = json.loads((out_dir / "build.json").read_text())
    except (OSError, ValueError):
        return False
    files = layout.reuse_files(config)
    return (done.get("fingerprint") == config.fingerprint()
            and all((out_dir / f).is_file() for f in files))
