"""rasterfield: raster archipelago mesh size fields for gmsh.

The archipelago size field of Terwisscha van Scheltinga, Myers & Pietrzak, "Mesh generation in
archipelagos", Ocean Dynamics 62:1217-1228 (2012), computed on a structured grid.

>>> import rasterfield as rf                                   # doctest: +SKIP
>>> report = rf.build("demo.toml", "out/")                     # every output file
>>> report = rf.mesh("demo.toml", "out/")                      # gmsh mesh of the sea
>>> report = rf.compare("demo.toml", "out/", points=100_000)   # raster against exact
>>> result = rf.size_grid("demo.toml")                         # the size grid in memory

``config`` may be a path to a TOML file, a dict with the TOML's structure or a parsed
:class:`Config`. The lower-level functions stay importable from their modules
(:mod:`rasterfield.distance`, :mod:`rasterfield.criteria`, ...). Importing the package loads
neither gmsh, matplotlib nor numba: each is imported where it is used.
"""

from importlib import import_module

__version__ = "0.1.0"

_LAZY = {
    "Config": "rasterfield.config", "ConfigError": "rasterfield.config",
    "load_config": "rasterfield.config", "CoastlineError": "rasterfield.coastlines",
    "read_coastlines": "rasterfield.coastlines", "read_gshhs_coastlines": "rasterfield.coastlines",
    "ExactField": "rasterfield.exact", "Grid": "rasterfield.grid", "GridError": "rasterfield.grid",
    "MeshError": "rasterfield.mesh_report", "prepare": "rasterfield.inputs",
    "gradation": "rasterfield.sizefield", "ramp": "rasterfield.sizefield",
    "register": "rasterfield.criteria", "Criterion": "rasterfield.criteria",
    "Key": "rasterfield.criteria",
}

__all__ = sorted([*_LAZY, "build", "compare", "mesh", "size_grid"])


def build(config, out, coastlines=None, tiles=None, client=None, workers=2, **kwargs) -> dict:
    """Compute the size field of ``config`` and write every output into ``out``; returns the
    report written to ``build.json`` (see :func:`rasterfield.pipeline.build`).
    ``coastlines``: in-memory coastlines (see :func:`rasterfield.config.as_config`);
    ``tiles``: a tile side (cells) for a tiled build on ``client`` or a LocalCluster of
    ``workers`` processes (:func:`rasterfield.tiles.build`)."""
    from rasterfield.config import as_config

    config = as_config(config, coastlines)
    if tiles is not None:
        from rasterfield.tiles import build as tiled

        return tiled(config, out, tiles, client=client, workers=workers, **kwargs)
    if client is not None:
        raise ValueError("client= runs a tiled build: give tiles= too")
    from rasterfield.pipeline import build as _build

    return _build(config, out, **kwargs)


def mesh(config, out, coastlines=None, **kwargs) -> dict:
    """Mesh the sea of ``config`` with gmsh, reusing the build in ``out`` when it matches;
    returns the report written to ``mesh.json`` (see :func:`rasterfield.meshing.run_mesh`)."""
    from rasterfield.config import as_config
    from rasterfield.meshing import run_mesh

    return run_mesh(as_config(config, coastlines), out, **kwargs)


def compare(config, out, coastlines=None, **kwargs) -> dict:
    """Raster against exact fields of ``config``; returns the report written to
    ``compare.json`` (see :func:`rasterfield.comparison.run_compare`)."""
    from rasterfield.comparison import run_compare
    from rasterfield.config import as_config

    return run_compare(as_config(config, coastlines), out, **kwargs)


def size_grid(config, coastlines=None, **kwargs):
    """The size grid of ``config`` in memory (see :func:`rasterfield.pipeline.size_grid`)."""
    from rasterfield.config import as_config
    from rasterfield.pipeline import size_grid as _size_grid

    return _size_grid(as_config(config, coastlines), **kwargs)


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'rasterfield' has no attribute {name!r}")


def __dir__():
    return __all__
