"""Settings of the command-line tool's own processes, made once at its start: numpy's
transparent-hugepage advice off, pyogrio imported without pandas and geopandas, and Python's
garbage collector run less often.

Hugepages. numpy asks the kernel for huge pages (``madvise(MADV_HUGEPAGE)``) on every large
array. Where the kernel's ``transparent_hugepage/defrag`` setting is ``madvise`` (a common
default), each page fault of such an array may stall in direct memory compaction until a huge
page is free. On the README's VM (defrag = madvise, 24 GiB, other work running) filling a fresh
24 M-cell float64 array took 0.6-1.5 s with the advice and 0.09-0.12 s without: a build
allocates dozens of such arrays. Without the advice the kernel still gives huge pages where it
has them free (``enabled = always``) or the arrays use normal pages; the values are the same
either way.

The setting is numpy's own environment variable ``NUMPY_MADVISE_HUGEPAGE``: the CLI sets it to 0
unless the user set it, for itself and the worker processes it starts (tiled builds). A library
user who wants the same sets the variable before starting Python.

pyogrio. Importing pyogrio imports geopandas, pandas, pyarrow and pyproj when they are installed
(to offer ``read_dataframe``): 0.7 s of a 1.3 s start on the README's VM with the test extra
installed. rasterfield reads vector files with ``pyogrio.raw`` only, so the CLI imports pyogrio
with the first three hidden (rasterfield needs pyproj itself); the modules stay importable
afterwards, but pyogrio's own ``read_dataframe`` is then unavailable in that process (the CLI
never calls it). A library user importing rasterfield is not affected.

Garbage collector. A command holds 130,000-150,000 Python objects once numba, scipy, rasterio
and gmsh are imported, and the collector walks them at each collection of the older generations
and once more as the interpreter exits. Measured on ``rasterfield mesh`` of the base scene of
``benchmarks/bench_mesh_peer.py`` (2.2 s): 371 + 34 + 3 collections took 0.13 s with Python's
thresholds (700, 10, 10), 4 + 0 + 0 took 0.04 s with (50,000, 20, 100); the exit took 0.15-0.2 s
of which :func:`finish` (``gc.freeze()``: what exists then is left to the exit, which frees it
without walking it) leaves 0.05 s. The large data are numpy arrays, freed by reference counts,
not by the collector, so the higher thresholds change no peak memory (mypy does the same).
"""

from __future__ import annotations

import gc
import os
import sys

_HIDDEN = ("geopandas", "pandas", "pyarrow")


def setup() -> None:
    """Both settings of the module docstring, for the process a command runs in (not for a
    caller of :func:`rasterfield.cli.main` with its own arguments, such as the tests, whose
    process may go on to use pyogrio's ``read_dataframe``)."""
    _hugepages_off()
    _light_pyogrio()
    gc.set_threshold(*GC_THRESHOLDS)


GC_THRESHOLDS = (50_000, 20, 100)
"""Python's collector thresholds in the command's process (its defaults are 700, 10, 10)."""


def finish() -> None:
    """At the end of the command's process: the objects that exist now are frozen, so the
    interpreter's exit frees them without a collection walking them (0.15 s)."""
    gc.freeze()


def _light_pyogrio() -> None:
    """Import pyogrio with the modules of :data:`_HIDDEN` that are not yet imported hidden."""
    if "pyogrio" in sys.modules:
        return
    hidden = [name for name in _HIDDEN if name not in sys.modules]
    for name in hidden:
        sys.modules[name] = None  # "import name" raises ImportError
    try:
        import pyogrio  # noqa: F401
    finally:
        for name in hidden:
            del sys.modules[name]


def _hugepages_off() -> None:
    """Turn numpy's hugepage advice off for this process and its children unless
    ``NUMPY_MADVISE_HUGEPAGE`` says otherwise (numpy reads it only when it is imported)."""
    if os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0") != "0":
        return
    import numpy as np

    core = getattr(np, "_core", None) or np.core
    core.multiarray._set_madvise_hugepage(False)
