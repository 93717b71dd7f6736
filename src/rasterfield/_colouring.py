"""Greedy graph colouring: the raster's nearest-distinct-coastline transform and the exact
evaluator's search reduction both colour coastlines so that neighbours differ."""

from __future__ import annotations

import numpy as np


def greedy_colouring(n_nodes: int, edges: np.ndarray) -> np.ndarray:
    """Welsh-Powell greedy colouring of a graph of ``n_nodes`` nodes and ``edges`` (m, 2): nodes
    by decreasing degree take the smallest colour none of their neighbours has. Returns the
    colour (int64, from 0) of every node."""
    both = np.concatenate([edges, edges[:, ::-1]])
    both = both[np.argsort(both[:, 0], kind="stable")]
    starts = np.searchsorted(both[:, 0], np.arange(n_nodes + 1))
    degree = np.diff(starts)
    colour = np.full(n_nodes, -1, np.int64)
    for node in np.argsort(-degree, kind="stable"):
        taken = colour[both[starts[node]:starts[node + 1], 1]]
        free = np.ones(len(taken) + 1, bool)
        free[taken[(taken >= 0) & (taken <= len(taken))]] = False
        colour[node] = int(np.argmax(free))
    return colour
