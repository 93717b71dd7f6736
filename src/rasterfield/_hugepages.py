"""numpy's transparent-hugepage advice, turned off in the command-line tool's processes.

numpy asks the kernel for huge pages (``madvise(MADV_HUGEPAGE)``) on every large array. Where
the kernel's ``transparent_hugepage/defrag`` setting is ``madvise`` (a common default), each
page fault of such an array may stall in direct memory compaction until a huge page is free.
On the README's VM (defrag = madvise, 24 GiB, other work running) filling a fresh 24 M-cell
float64 array took 0.6-1.5 s with the advice and 0.09-0.12 s without: a build allocates dozens
of such arrays. Without the advice the kernel still gives huge pages where it has them free
(``enabled = always``) or the arrays use normal pages; the values are the same either way.

The setting is numpy's own environment variable ``NUMPY_MADVISE_HUGEPAGE``: the CLI sets it to
0 unless the user set it, for itself and the worker processes it starts (tiled builds). A
library user who wants the same sets the variable before starting Python.
"""

from __future__ import annotations

import os


def follow_environment() -> None:
    """Turn numpy's hugepage advice off for this process and its children unless
    ``NUMPY_MADVISE_HUGEPAGE`` says otherwise (numpy reads it only when it is imported)."""
    if os.environ.setdefault("NUMPY_MADVISE_HUGEPAGE", "0") != "0":
        return
    import numpy as np

    core = getattr(np, "_core", None) or np.core
    core.multiarray._set_madvise_hugepage(False)
