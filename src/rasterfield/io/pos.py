"""The size grid as a gmsh post-processing view (binary legacy .pos) for a PostView field.

The view holds scalar quadrangles (``SQ``) whose corners are cell centres, so gmsh's bilinear
interpolation inside a quadrangle is the bilinear interpolation between cell centres. To give a
value everywhere inside ``grid.bounds``, the lattice of centres is padded by one node on every
side, on the grid's outer edges, carrying the value of the nearest centre: a half-cell strip of
constant extension, the same field gmsh's Structured field gives (it clamps beyond the outer
nodes; see :mod:`rasterfield.io.structured`).

gmsh builds an octree over the view's elements on the first query, at about 1 us and 128 B of
file per element, so one quadrangle per cell does not scale. The adaptive writer merges blocks of
cells into single quadrangles wherever the bilinear interpolation of the block's corners stays
within a relative tolerance of every node inside the block.

File layout (gmsh ``PViewDataList::readPOS``, format 1.3, binary)::

    $PostFormat
    1.3 1 8
    $EndPostFormat
    $View
    <name> <nb time steps> <28 element and string counts>
    <int32 1, to detect the byte order>
    <nb time steps float64 times>
    <per SQ: x[4], y[4], z[4], v[4] float64>
    $EndView
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import numpy as np

from rasterfield.grid import Box
from rasterfield.io._atomic import atomic_path
from rasterfield.io._diskfull import disk_full_errors
from rasterfield.io.structured import check_sizes
from rasterfield.progress import progress

# gmsh reads the list of SQ doubles with a C int count: 16 doubles per quadrangle.
_DOUBLES_PER_SQ = 16
_MAX_SQ = (2**31 - 1) // _DOUBLES_PER_SQ

# Position of the SQ count among the 28 counts after the number of time steps
# (SP VP TP SL VL TL ST VT TT SQ ...).
_SQ_COUNT_INDEX = 9

# Quadrangles per write (256 Ki quadrangles: 32 MiB), so memory stays bounded on any grid.
_WRITE_CHUNK = 1 << 18


def write_pos(path, values, grid, tolerance=0.01, adaptive=True, name="size") -> dict:
    """Write ``values`` as a binary legacy .pos view of scalar quadrangles between cell centres.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; written under a temporary name and renamed, so a failure leaves no file.
    values : ndarray, shape ``grid.shape``
        Mesh size (CRS units) per cell, ``values[row, col]`` with row 0 north. Every value must
        be finite and > 0.
    grid : rasterfield.grid.Grid
        The grid of ``values``; the view covers ``grid.bounds``.
    tolerance : float, optional
        Largest relative error ``|interpolated - value| / value`` allowed at any node when
        blocks are merged (adaptive only).
    adaptive : bool, optional
        Merge cells into a quadtree of quadrangles (default). If False, write one quadrangle
        between every 2 x 2 nodes: ``(ny + 1) * (nx + 1)`` quadrangles, an exact copy.
    name : str, optional
        Name of the view (spaces are stored as ``^``, as gmsh does).

    Returns
    -------
    dict
        ``cells``: quadrangles written; ``grid_cells``: ``grid.size``; ``max_rel_error``: the
        largest ``|interpolated - value| / value`` over every node (cell centres and their
        copies on the grid edges), evaluated in every quadrangle that contains the node;
        ``bytes``: size of the file; ``tolerance``: the ``tolerance`` given.

    Raises
    ------
    ValueError
        If ``values`` does not fit the grid or holds NaN, infinite or non-positive values, if
        ``tolerance`` is not a finite number >= 0, if ``name`` cannot be stored, or if the view
        would have more quadrangles than gmsh can read.
    OSError
        ``ENOSPC``, naming ``path``, when the device fills up (no partial file is left).

    Notes
    -----
    The node-wise maximum bounds the relative error everywhere in ``grid.bounds``: on each cell
    of the node lattice the written field and the exact one are both bilinear, so at a point
    ``p`` of the cell, with the cell's non-negative bilinear weights ``w_k``, the error is
    ``e(p) = sum w_k e_k`` and ``|e(p)| <= sum w_k |e_k| <= max_rel_error * sum w_k v_k =
    max_rel_error * v(p)``.

    Where a large quadrangle meets small ones, the nodes on their common edge are interpolated
    on the large side and exact on the small side (hanging nodes), so the field jumps there by
    at most ``tolerance`` (relative).

    Examples
    --------
    >>> report = write_pos("size.pos", sizes, grid, tolerance=0.01)   # doctest: +SKIP
    >>> report["cells"] < report["grid_cells"]                        # doctest: +SKIP
    True
    """
    values = np.asarray(values)
    check_sizes(values, grid, "gmsh's PostView field crops sizes <= 0 (CropNegativeValues) and "
                              "NaN or infinite sizes break the sizing")
    tolerance = float(tolerance)
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance}")
    stored_name = _view_name(name)

    nodes, x, y = _padded_lattice(values, grid)
    if adaptive:
        r0, r1, c0, c1, max_err, _ = _quadtree(nodes, x, y, tolerance)
        count = r0.size
    else:
        count = (nodes.shape[0] - 1) * (nodes.shape[1] - 1)
        max_err = 0.0
    if count > _MAX_SQ:
        raise ValueError(f"{count:,} quadrangles, but gmsh reads at most {_MAX_SQ:,} in one view "
                         "(16 doubles each, counted in a C int); use adaptive=True, a larger "
                         "tolerance or a coarser grid")

    header = _header(stored_name, count)
    with atomic_path(path) as tmp, disk_full_errors(path):
        with open(tmp, "wb") as f:
            _begin(f, header)
            with progress(count, f"write {Path(path).name}", unit="quadrangles") as bar:
                for start in range(0, count, _WRITE_CHUNK):
                    stop = min(start + _WRITE_CHUNK, count)
                    if adaptive:
                        block = (r0[start:stop], r1[start:stop], c0[start:stop], c1[start:stop])
                    else:
                        block = _uniform_quads(start, stop, nodes.shape[1] - 1)
                    _quad_records(nodes, x, y, *block).tofile(f)
                    bar.update(stop - start)
            f.write(b"\n$EndView\n")
        nbytes = Path(tmp).stat().st_size
    return {"cells": int(count), "grid_cells": int(grid.size), "max_rel_error": float(max_err),
            "bytes": int(nbytes), "tolerance": tolerance}


def _view_name(name) -> str:
    """The view name as the .pos header stores it: one token, spaces as ``^``."""
    stored = str(name).replace(" ", "^")
    # gmsh reads the name with fscanf("%s") into 256 chars.
    if not stored or len(stored) > 255 or any(c.isspace() for c in stored) or not stored.isascii():
        raise ValueError(f"view name {name!r} must be 1 to 255 ASCII characters without tabs or "
                         "newlines")
    return stored


def _padded_lattice(values, grid):
    """Node values and coordinates: the cell centres plus a border of nodes on the grid edges.

    Returns ``nodes`` (float64, shape ``(ny + 2, nx + 2)``, row 0 north) and the node
    coordinates ``x`` (length ``nx + 2``, eastwards) and ``y`` (length ``ny + 2``, southwards),
    in CRS units.
    """
    xmin, ymin, xmax, ymax = grid.bounds
    nodes = np.pad(values.astype(np.float64, copy=False), 1, mode="edge")
    x = np.concatenate(([xmin], grid.x, [xmax]))
    y = np.concatenate(([ymax], grid.y, [ymin]))
    return nodes, x, y


def _quadtree(nodes, x, y, tolerance, holes=()):
    """Blocks of lattice cells whose corner bilinear interpolation is within ``tolerance``.

    Top-down: a block of level ``s`` (a power of two, in lattice cells) starts at a multiple of
    ``s`` and is truncated by the lattice edge. Every block is checked against all the nodes it
    holds, its edges included; a block that passes is written, one that fails is split into its
    (up to) four children. Blocks of one cell are exact and always pass.

    ``holes`` (``(xmin, ymin, xmax, ymax)`` each, CRS units) are left out: a block inside one is
    dropped, a block that meets one is split, down to the unit cells that a hole's edge runs
    through, which are returned apart (``crossing``) for :func:`cut_at_holes`.

    Returns
    -------
    r0, r1, c0, c1 : ndarray of int64
        Node indices of the blocks' northern and southern rows, western and eastern columns.
    max_err : float
        Largest relative error over the nodes of all the blocks.
    crossing : (ndarray, ndarray)
        Row and column (node indices of the north-west corner) of the unit cells crossed by a
        hole's edge.
    """
    my, mx = nodes.shape[0] - 1, nodes.shape[1] - 1
    top = max(1, math.ceil(math.log2(max(my, mx))))
    bi = bj = np.zeros(1, dtype=np.int64)
    holes = np.asarray(holes, float).reshape(-1, 4)
    found = []
    max_err = 0.0
    for level in range(top, -1, -1):
        s = 1 << level
        r0, c0 = bi * s, bj * s
        r1, c1 = np.minimum(r0 + s, my), np.minimum(c0 + s, mx)
        inside, meets = _against(holes, x[c0], x[c1], y[r1], y[r0])
        if inside.any():
            r0, r1, c0, c1, bi, bj, meets = (a[~inside] for a in (r0, r1, c0, c1, bi, bj, meets))
        if level == 0:
            found.append((r0[~meets], r1[~meets], c0[~meets], c1[~meets]))
            crossing = (r0[meets], c0[meets])
            break
        err = np.full(r0.size, np.inf)
        free = ~meets
        err[free] = _block_errors(nodes, x, y, r0[free], r1[free], c0[free], c1[free],
                                  tolerance)
        ok = err <= tolerance
        if ok.any():
            max_err = max(max_err, float(err[ok].max()))
        found.append((r0[ok], r1[ok], c0[ok], c1[ok]))
        bi = (2 * bi[~ok, None] + np.array([0, 0, 1, 1])).ravel()
        bj = (2 * bj[~ok, None] + np.array([0, 1, 0, 1])).ravel()
        keep = (bi * (s // 2) < my) & (bj * (s // 2) < mx)
        bi, bj = bi[keep], bj[keep]
    r0, r1, c0, c1 = (np.concatenate(parts) for parts in zip(*found))
    return r0, r1, c0, c1, max_err, crossing


def _against(holes, bx0, bx1, by0, by1):
    """Which blocks (bounds ``bx0..bx1`` x ``by0..by1``) lie inside a hole, and which meet one
    (overlap it with a positive area) without lying inside any."""
    inside = np.zeros(bx0.size, bool)
    meets = np.zeros(bx0.size, bool)
    for hx0, hy0, hx1, hy1 in holes:
        inside |= (bx0 >= hx0) & (bx1 <= hx1) & (by0 >= hy0) & (by1 <= hy1)
        meets |= (bx0 < hx1) & (bx1 > hx0) & (by0 < hy1) & (by1 > hy0)
    return inside, meets & ~inside


def _block_errors(nodes, x, y, r0, r1, c0, c1, tolerance):
    """Largest ``|bilinear - value| / value`` over the nodes of each block
    (:func:`rasterfield.io._kernels.block_errors`), or a value above ``tolerance`` for a block
    that exceeds it. Block ``k`` spans node rows ``r0[k]..r1[k]`` and columns ``c0[k]..c1[k]``
    (ends included, at most ``s + 1`` each)."""
    from rasterfield.io._kernels import block_errors

    err = np.empty(r0.size)
    block_errors(nodes, x, y, r0, r1, c0, c1, float(tolerance), err)
    return err


def _uniform_quads(start, stop, mx):
    """Node indices of quadrangles ``start`` to ``stop`` of the uniform view, row by row."""
    k = np.arange(start, stop)
    r0, c0 = np.divmod(k, mx)
    return r0, r0 + 1, c0, c0 + 1


def _begin(f, header: bytes) -> None:
    """Start a binary legacy view: its header, then the binary check (int 1) and the one time
    step (double 0.0); the SQ records follow."""
    f.write(header)
    np.array([1], dtype="<i4").tofile(f)
    np.array([0.0], dtype="<f8").tofile(f)


def _header(stored_name: str, count: int) -> bytes:
    """The ASCII header of a binary legacy view of ``count`` SQ records."""
    counts = [0] * 28
    counts[_SQ_COUNT_INDEX] = count
    return (f"$PostFormat\n1.3 1 8\n$EndPostFormat\n$View\n"
            f"{stored_name} 1 {' '.join(map(str, counts))}\n").encode("ascii")


def _quad_records(nodes, x, y, r0, r1, c0, c1):
    """The SQ records (float64, shape ``(n, 16)``): x[4], y[4], z[4], v[4] per quadrangle.

    Corners run counter-clockwise from the south-west: (c0, r1), (c1, r1), (c1, r0), (c0, r0)
    (rows are numbered southwards).
    """
    rec = np.zeros((r0.size, _DOUBLES_PER_SQ), dtype="<f8")
    rec[:, 0] = rec[:, 3] = x[c0]
    rec[:, 1] = rec[:, 2] = x[c1]
    rec[:, 4] = rec[:, 5] = y[r1]
    rec[:, 6] = rec[:, 7] = y[r0]
    rec[:, 12] = nodes[r1, c0]
    rec[:, 13] = nodes[r1, c1]
    rec[:, 14] = nodes[r0, c1]
    rec[:, 15] = nodes[r0, c0]
    return rec


def write_nested_pos(path, levels, tolerance=0.01, name="size") -> dict:
    """Write a base size grid and its nested refinement windows as one binary .pos view.

    Each level is merged into a quadtree as :func:`write_pos` does, and the quadrangles of a
    level stop at the bounds of its child windows, which the children's own quadrangles fill
    (their lattice is padded to their bounds); so every point of the base grid's bounds lies in
    the quadrangles of exactly one level, the finest one there, and gmsh's PostView field needs
    nothing else. The quadtree drops the blocks inside a child and splits those that meet one,
    down to the unit lattice cells that a child's edge runs through; those are cut into the
    rectangles on either side of the edge, keeping the outer ones with the level's bilinear
    values at their corners (exact: no error added).

    Parameters
    ----------
    path : str or os.PathLike
        Output file, written under a temporary name and renamed.
    levels : list of (values, grid, holes)
        ``values`` (``grid.shape``, CRS units, finite and > 0) and ``grid`` of each level, and
        ``holes``: the bounds ``(xmin, ymin, xmax, ymax)`` of its child windows, which must lie
        on the level's cell edges, inside its bounds, and not overlap one another.
    tolerance, name
        As for :func:`write_pos`.

    Returns
    -------
    dict
        As :func:`write_pos`, ``cells`` counting every level's quadrangles, with ``levels``:
        per level ``cells`` and ``max_rel_error``.
    """
    tolerance = float(tolerance)
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance}")
    stored_name = _view_name(name)
    parts, per_level = [], []
    for values, grid, holes in levels:
        values = np.asarray(values)
        check_sizes(values, grid, "gmsh's PostView field crops sizes <= 0 (CropNegativeValues) "
                                  "and NaN or infinite sizes break the sizing")
        nodes, x, y = _padded_lattice(values, grid)
        records, max_err = _lattice_records(nodes, x, y, tolerance, holes)
        parts.append(records)
        per_level.append({"cells": int(len(records)), "max_rel_error": float(max_err)})
    count = sum(len(p) for p in parts)
    if count > _MAX_SQ:
        raise ValueError(f"{count:,} quadrangles, but gmsh reads at most {_MAX_SQ:,} in one view; "
                         "use a larger tolerance or a coarser [grid] finest")
    header = _header(stored_name, count)
    with atomic_path(path) as tmp, disk_full_errors(path):
        with open(tmp, "wb") as f:
            _begin(f, header)
            for records in parts:
                records.tofile(f)
            f.write(b"\n$EndView\n")
        nbytes = Path(tmp).stat().st_size
    return {"cells": int(count), "grid_cells": int(levels[0][1].size),
            "max_rel_error": max(p["max_rel_error"] for p in per_level), "bytes": int(nbytes),
            "tolerance": tolerance, "levels": per_level}


def _lattice_records(nodes, x, y, tolerance, holes=()) -> tuple[np.ndarray, float]:
    """The SQ records of a lattice's quadtree (:func:`_quadtree`) without ``holes``, the unit
    cells their edges run through cut at them (:func:`cut_at_holes`), and the largest
    relative error."""
    r0, r1, c0, c1, max_err, crossing = _quadtree(nodes, x, y, tolerance, holes)
    records = _quad_records(nodes, x, y, r0, r1, c0, c1)
    if crossing[0].size:
        i, j = crossing
        records = np.concatenate(
            [records, cut_at_holes(_quad_records(nodes, x, y, i, i + 1, j, j + 1), holes)])
    return records, max_err


def cut_at_holes(records: np.ndarray, holes) -> np.ndarray:
    """SQ records (:func:`_quad_records`'s layout) cut at the edges of ``holes`` (bounds
    ``(xmin, ymin, xmax, ymax)``) that run through them, without the rectangles inside a hole;
    each rectangle gets its quadrangle's bilinear values at its corners, so the field outside
    the holes is the same (on lattice cells, the level's own values: exact, see
    :func:`write_nested_pos`)."""
    holes = np.asarray(holes, float).reshape(-1, 4)
    qx0, qx1, qy0, qy1 = records[:, 0], records[:, 1], records[:, 4], records[:, 6]
    sw, se, ne, nw = records[:, 12], records[:, 13], records[:, 14], records[:, 15]
    # cut each quadrangle at the hole edges that run through it
    xs = [qx0, qx1]
    ys = [qy0, qy1]
    for hx0, hy0, hx1, hy1 in holes:
        for e, lo, hi, cuts in ((hx0, qx0, qx1, xs), (hx1, qx0, qx1, xs),
                                (hy0, qy0, qy1, ys), (hy1, qy0, qy1, ys)):
            cuts.append(np.where((lo < e) & (e < hi), e, lo))
    xs = np.sort(np.column_stack(xs), axis=1)
    ys = np.sort(np.column_stack(ys), axis=1)
    out = []
    for a in range(xs.shape[1] - 1):
        for b in range(ys.shape[1] - 1):
            sx0, sx1, sy0, sy1 = xs[:, a], xs[:, a + 1], ys[:, b], ys[:, b + 1]
            cx, cy = (sx0 + sx1) / 2, (sy0 + sy1) / 2
            ok = (sx1 > sx0) & (sy1 > sy0)
            for hx0, hy0, hx1, hy1 in holes:
                ok &= ~((cx > hx0) & (cx < hx1) & (cy > hy0) & (cy < hy1))
            if not ok.any():
                continue

            def value(px, py):
                tx = (px - qx0) / (qx1 - qx0)
                ty = (py - qy0) / (qy1 - qy0)
                return ((sw * (1 - tx) + se * tx) * (1 - ty) + (nw * (1 - tx) + ne * tx) * ty)[ok]

            rec = np.zeros((int(ok.sum()), _DOUBLES_PER_SQ), dtype="<f8")
            rec[:, 0] = rec[:, 3] = sx0[ok]
            rec[:, 1] = rec[:, 2] = sx1[ok]
            rec[:, 4] = rec[:, 5] = sy0[ok]
            rec[:, 6] = rec[:, 7] = sy1[ok]
            rec[:, 12] = value(sx0, sy0)
            rec[:, 13] = value(sx1, sy0)
            rec[:, 14] = value(sx1, sy1)
            rec[:, 15] = value(sx0, sy1)
            out.append(rec)
    return np.concatenate(out) if out else np.zeros((0, _DOUBLES_PER_SQ), "<f8")


def tile_quads(values, grid, box, tolerance=0.01, holes=()) -> tuple[np.ndarray, float]:
    """The SQ records of one tile of an adaptive view, for :func:`pos_stream`: a quadtree of
    its own whose quadrangles never cross the tile's seams.

    The lattice of the whole view (cell centres padded by one node on the grid's edges, as
    :func:`write_pos` builds it) is cut along the tiles: a tile owns the lattice cells whose
    north-west node is one of its centres, or one of the padding nodes along its northern or
    western grid edge, so that the tiles of a partition of the grid own every lattice cell
    once, and the view covers ``grid.bounds`` as :func:`write_pos` does.

    Parameters
    ----------
    values : ndarray, shape ``(rows, cols)``
        Sizes (CRS units, finite and > 0) on the cells ``box.row0 .. min(box.row1 + 1, ny)``,
        ``box.col0 .. min(box.col1 + 1, nx)``: the tile and the first row south and column east
        of it, where the grid has them (the far nodes of the lattice cells across its seams).
    grid : rasterfield.grid.Grid
        The whole grid.
    box : rasterfield.grid.Box
        The tile, in ``grid``'s cell indices.
    tolerance : float, optional
        Largest relative error at any node of a merged block (see :func:`write_pos`).
    holes : sequence of (xmin, ymin, xmax, ymax), optional
        Bounds of nested windows (on the grid's cell edges) whose own quadrangles fill them:
        taken out of the tile's, as :func:`write_nested_pos` does (they may reach beyond the
        tile).

    Returns
    -------
    records : ndarray of float64, shape ``(n, 16)``
        x[4], y[4], z[4], v[4] per quadrangle.
    max_rel_error : float
        Largest ``|interpolated - value| / value`` over the tile's lattice nodes.
    """
    ny, nx = grid.shape
    r1, c1 = min(box.row1 + 1, ny), min(box.col1 + 1, nx)
    if values.shape != (r1 - box.row0, c1 - box.col0):
        raise ValueError(f"tile {box}: values of shape {values.shape}, expected "
                         f"{(r1 - box.row0, c1 - box.col0)} (the tile, one row south and one "
                         "column east)")
    check_sizes(values, grid.window(Box(box.row0, r1, box.col0, c1)),
                "gmsh's PostView field crops sizes <= 0 and NaN or infinite sizes break sizing")
    xmin, ymin, xmax, ymax = grid.bounds
    r = grid.resolution
    # the same expressions as Grid.x / Grid.y of the whole grid, so seams match bit for bit
    x = xmin + (np.arange(box.col0, c1) + 0.5) * r
    y = ymax - (np.arange(box.row0, r1) + 0.5) * r
    pad = ((int(box.row0 == 0), int(box.row1 == ny)), (int(box.col0 == 0), int(box.col1 == nx)))
    nodes = np.pad(values.astype(np.float64, copy=False), pad, mode="edge")
    x = np.concatenate(([xmin] if pad[1][0] else [], x, [xmax] if pad[1][1] else []))
    y = np.concatenate(([ymax] if pad[0][0] else [], y, [ymin] if pad[0][1] else []))
    return _lattice_records(nodes, x, y, float(tolerance), holes)


class PosStream:
    """An adaptive .pos view written tile by tile: open with :func:`pos_stream`, :meth:`write`
    the records of every tile (:func:`tile_quads`)."""

    def __init__(self, f, path):
        self._f, self.path = f, Path(path)
        self.count = 0
        self.max_rel_error = 0.0

    def write(self, records: np.ndarray, max_rel_error: float = 0.0) -> None:
        """Append SQ records (float64, shape ``(n, 16)``) and count their error."""
        if records.ndim != 2 or records.shape[1] != _DOUBLES_PER_SQ:
            raise ValueError(f"{self.path}: SQ records must have shape (n, 16), got "
                             f"{records.shape}")
        if self.count + len(records) > _MAX_SQ:
            raise ValueError(f"{self.path}: more than {_MAX_SQ:,} quadrangles, more than gmsh "
                             "reads in one view; use a larger tolerance or a coarser grid")
        np.ascontiguousarray(records, dtype="<f8").tofile(self._f)
        self.count += len(records)
        self.max_rel_error = max(self.max_rel_error, float(max_rel_error))


# The SQ count is written when the last tile is in: reserve room for it, space-padded (gmsh
# reads the counts with fscanf("%d"), which skips white space).
_COUNT_WIDTH = len(str(_MAX_SQ))


@contextlib.contextmanager
def pos_stream(path, name="size"):
    """Open ``path`` as a :class:`PosStream`; on leaving the block the SQ count is written into
    the header and the file renamed into place (no file is left when the block fails).

    The file is what :func:`write_pos` writes, except that the SQ count in the header is padded
    with spaces to a fixed width.
    """
    stored_name = _view_name(name)
    counts = ["0"] * 28
    counts[_SQ_COUNT_INDEX] = " " * _COUNT_WIDTH
    head = f"$PostFormat\n1.3 1 8\n$EndPostFormat\n$View\n{stored_name} 1 "
    at = len(head) + sum(len(c) + 1 for c in counts[:_SQ_COUNT_INDEX])
    header = (head + " ".join(counts) + "\n").encode("ascii")
    with atomic_path(path) as tmp, disk_full_errors(path):
        with open(tmp, "wb") as f:
            _begin(f, header)
            stream = PosStream(f, path)
            yield stream
            f.write(b"\n$EndView\n")
            f.seek(at)
            f.write(str(stream.count).rjust(_COUNT_WIDTH).encode("ascii"))
