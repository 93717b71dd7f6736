"""Figures: the size map, the mesh with its quality, raster against exact.

Every figure is a :class:`matplotlib.figure.Figure` drawn by the Agg canvas, never pyplot: no
global matplotlib state is touched (a caller's backend and open figures stay as they were), and
matplotlib is imported only when a figure is made, so ``import rasterfield.plot`` is cheap.

What the figures share, so that they can be read side by side: axes in km, sizes as log10 of km
on the colour bars, land in grey, and a lon/lat graticule on stereographic grids.
"""

from __future__ import annotations

import math

import numpy as np

from rasterfield.grid import Grid, sphere_radius
from rasterfield.io._atomic import atomic_path
from rasterfield.io._diskfull import disk_full_errors
from rasterfield.quality import unique_edges

LAND = "0.82"
"""Grey of land (and of anything not meshed)."""

QUALITY_LINE = 0.3
"""gamma below which a triangle is marked as poor on the quality histogram."""

EDGE_INK = (0.12, 0.3)
"""Mesh edges drawn into a mesh image (:func:`edge_image`): black at this opacity per pixel of
edge length in a pixel, up to the second value (where edges are denser than the pixels)."""


def plot_size(path, size: np.ndarray, grid: Grid, coastlines=None, max_pixels: int = 1500, *,
              title: str | None = None, size_range: tuple[float, float] | None = None):
    """PNG map of log10 of the mesh size in km, land in grey, coastlines drawn.

    Parameters
    ----------
    path : str or Path
        Output PNG; written under a temporary name and renamed.
    size : ndarray, shape ``grid.shape``
        Mesh size (CRS units) per cell.
    grid : Grid
    coastlines : rasterfield.coastlines.Coastlines, optional
        Land polygons are filled grey, coastlines drawn in black.
    max_pixels : int
        Grids larger than this many cells a side are shown by the minimum of each block of
        cells, so a strait narrower than a block still shows its fine sizes (a stride would
        skip it).
    title : str, optional
        Default: "Mesh size" with the range and the grid's cells.
    size_range : (float, float), optional
        Colour range (km); pass the same to :func:`plot_mesh` to compare the two figures colour
        for colour. Default: the range of ``size``.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from skimage.measure import block_reduce

    km = _km_per_unit(grid.crs)
    step = max(1, math.ceil(max(grid.shape) / max_pixels))
    xmin, ymin, xmax, ymax = (v * km for v in grid.bounds)
    fig = _figure(8, 8 * grid.ny / grid.nx + 0.8, 150)
    ax = fig.add_subplot()
    shown = block_reduce(size, (step, step), np.min, cval=np.inf) if step > 1 else size
    lo, hi = size_range or size_range_km(size, grid.crs)
    im = ax.imshow(np.log10(shown * km), extent=(xmin, xmax, ymin, ymax), origin="upper",
                   cmap="viridis", interpolation="nearest", vmin=math.log10(lo),
                   vmax=math.log10(hi))
    _draw_coastlines(ax, coastlines, km)
    _frame(ax, (xmin, ymin, xmax, ymax), grid.crs, km)
    fig.colorbar(im, ax=ax, shrink=0.8, label="log10 size (km)")
    shown_note = f", minimum of {step} x {step} blocks shown" if step > 1 else ""
    ax.set_title(title or f"Mesh size: {lo:.3g} to {hi:.3g} km; {grid.nx:,} x {grid.ny:,} cells "
                          f"of {grid.resolution * km:.3g} km{shown_note}", fontsize=9)
    _save(fig, path, tight=True)
    return fig


def plot_mesh(path, xy: np.ndarray, triangles: np.ndarray, crs, geometry=None, window=None,
              edges_below: int = 2_000, *, quality: np.ndarray | None = None,
              title: str | None = None, size_range: tuple[float, float] | None = None):
    """PNG of a triangle mesh, each triangle coloured by log10 of its circumradius in km (as the
    paper's Figures 3-8), with the coast curves drawn and, given ``quality``, a histogram of
    gamma per triangle beside it.

    Parameters
    ----------
    path : str or Path
    xy : ndarray (n, 2)
        Node coordinates (CRS units).
    triangles : ndarray of int (m, 3)
        Node indices per triangle.
    crs : rasterio.crs.CRS
        The projected CRS of ``xy``; its unit converts to km.
    geometry : rasterfield.geometry.SeaGeometry, optional
        Its coast pieces are drawn.
    window : (xmin, ymin, xmax, ymax), optional
        Zoom (CRS units): only triangles with their centroid inside are drawn.
    edges_below : int
        Fewer triangles than this are drawn as polygons with their edges; from this many on,
        as an image of the triangles (:func:`triangle_image`) and their edges
        (:func:`edge_image`) at the figure's pixels (matplotlib draws one path per polygon:
        0.25 s of a figure of 38,000 triangles).
    quality : ndarray (m,), optional
        gmsh's gamma per triangle (1 = equilateral); shown as a histogram with a line at
        :data:`QUALITY_LINE`, over all triangles (not only the window's).
    title : str, optional
        Default: the number of triangles shown.
    size_range : (float, float), optional
        Colour range (km), e.g. the size grid's, as given to :func:`plot_size`.

    Returns
    -------
    matplotlib.figure.Figure

    Notes
    -----
    Land and anything else not meshed shows the grey background. The circumradius of an
    equilateral triangle of edge h is h / sqrt(3): a mesh that follows a size field h exactly
    shows colours 0.24 (log10 sqrt 3) below the size map's. The figure is a
    :class:`MeshFigure` drawn at once; ``rasterfield mesh`` makes its frame while gmsh meshes.
    """
    box = window if window is not None else (*xy.min(axis=0), *xy.max(axis=0))
    frame = MeshFigure(crs, box, coast_lines(geometry), quality is not None, size_range,
                       window is not None)
    return frame.draw(path, xy, triangles, edges_below, quality=quality, title=title)


_FRAMES: dict = {}
"""Frames made by :func:`make_frame`, by key, until :func:`draw_frame` draws them."""


def make_frame(key, *args, **kwargs) -> None:
    """A :class:`MeshFigure` of ``args`` kept under ``key`` (in the drawing process of
    ``rasterfield mesh``, while gmsh meshes)."""
    _FRAMES[key] = MeshFigure(*args, **kwargs)


def draw_frame(path, key, *args, **kwargs):
    """:meth:`MeshFigure.draw` of the frame made under ``key``."""
    return _FRAMES.pop(key).draw(path, *args, **kwargs)


def coast_lines(geometry) -> list:
    """The coast pieces' points of a sea geometry (none for None), for :class:`MeshFigure`."""
    return [p.xy for p in geometry.pieces if p.kind == "coast"] if geometry is not None else []


class MeshFigure:
    """:func:`plot_mesh` in two steps: the frame (figure, axes, colour bar, coast, labels, and
    the tight bounding box from one draw), which needs no mesh, then :meth:`draw` with the mesh
    (one more draw). ``box`` (CRS units) is the extent shown; ``window``: only the triangles
    with their centroid in it are drawn. With ``size_range`` None the colours span the
    triangles' and the box is measured when the figure is saved."""

    def __init__(self, crs, box, coast=(), quality: bool = False, size_range=None,
                 window: bool = False):
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        self.km = km = _km_per_unit(crs)
        self.bounds = xmin, ymin, xmax, ymax = tuple(float(v) for v in box)
        self.window = window
        self.box = tuple(v * km for v in self.bounds)
        height = min(max(8 * (ymax - ymin) / max(xmax - xmin, np.finfo(float).tiny), 2.0), 16.0)
        self.fig = fig = _figure(8 + (3.5 if quality else 0), height + 0.8, 150)
        if quality:
            self.ax, self.hist = fig.subplots(1, 2, gridspec_kw={"width_ratios": [8, 3]})
        else:
            self.ax, self.hist = fig.add_subplot(), None
        self.ax.set_facecolor(LAND)
        self.norm = Normalize(*(math.log10(v) for v in size_range)) if size_range else Normalize()
        fig.colorbar(ScalarMappable(self.norm, "viridis"), ax=self.ax, shrink=0.8,
                     label="log10 circumradius (km)")
        _draw_lines(self.ax, [xy * km for xy in coast], 0.4)
        _frame(self.ax, self.box, crs, km)
        self.ax.apply_aspect()
        self.bbox = None
        if size_range:
            # titles of the length they will have, for the tight bounding box
            self.ax.set_title("Mesh of 0,000,000 triangles; grey: land, not meshed", fontsize=9)
            if self.hist is not None:
                self.hist.set_title("Element quality: min 0.000, mean 0.000", fontsize=9)
                self.hist.set_xlabel(HIST_XLABEL)
            fig.canvas.draw()
            self.bbox = fig.get_tightbbox(fig.canvas.get_renderer()).padded(0.15)

    def draw(self, path, xy, triangles, edges_below: int = 2_000, *, quality=None,
             title=None):
        """Draw the mesh into the frame and save it to ``path`` (a file name, or a binary file
        object); returns the figure."""
        km, ax, fig = self.km, self.ax, self.fig
        a, b, c = (xy[triangles[:, k]] for k in range(3))
        la, lb, lc = (np.hypot(*(q - r).T) for q, r in ((b, c), (c, a), (a, b)))
        area = 0.5 * np.abs((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                            - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))
        radius_km = la * lb * lc / (4 * np.maximum(area, np.finfo(float).tiny)) * km
        shown = np.ones(len(triangles), bool)
        if self.window:
            xmin, ymin, xmax, ymax = self.bounds
            centre = (a + b + c) / 3
            shown = ((centre[:, 0] >= xmin) & (centre[:, 0] <= xmax)
                     & (centre[:, 1] >= ymin) & (centre[:, 1] <= ymax))
        if shown.any():
            colour = np.log10(radius_km[shown])
            if not self.norm.scaled():
                self.norm.vmin, self.norm.vmax = colour.min(), colour.max()
            box = self.box
            if shown.sum() < edges_below:
                ax.tripcolor(xy[:, 0] * km, xy[:, 1] * km, triangles[shown], facecolors=colour,
                             cmap="viridis", norm=self.norm, edgecolors="k", linewidth=0.05,
                             rasterized=True)
            else:  # images of the triangles and their edges, at the figure's pixels
                pos = ax.get_position()
                width, height = fig.get_size_inches() * fig.dpi
                pixels = (max(1, round(pos.height * height)), max(1, round(pos.width * width)))
                extent = (box[0], box[2], box[1], box[3])
                ax.imshow(triangle_image(xy * km, triangles[shown], colour, box, pixels),
                          origin="upper", extent=extent, cmap="viridis", norm=self.norm,
                          interpolation="nearest")
                ink = np.zeros((*pixels, 4))
                ink[..., 3] = np.minimum(EDGE_INK[0] * edge_image(
                    xy * km, triangles[shown], box, pixels), EDGE_INK[1])
                ax.imshow(ink, origin="upper", extent=extent, interpolation="nearest")
                ax.set_xlim(box[0], box[2])
                ax.set_ylim(box[1], box[3])
        ax.set_title(title or f"Mesh: {int(shown.sum()):,} triangles"
                              + (" in the window" if self.window else "")
                              + "; grey: land, not meshed", fontsize=9)
        if self.hist is not None:
            _quality_histogram(self.hist, np.asarray(quality, dtype=float))
        _save(fig, path, tight=True if self.bbox is None else self.bbox)
        return fig


def edge_image(xy: np.ndarray, triangles: np.ndarray, box, shape: tuple[int, int]) -> np.ndarray:
    """Length of the triangles' edges in each pixel (in pixels; each edge once), sampled every
    half pixel at most. ``box`` and ``shape`` as for :func:`triangle_image`: pixel (r, c)
    covers x in [c, c + 1), y in [r, r + 1) of pixel coordinates, row 0 at ymax."""
    ny, nx = shape
    xmin, ymin, xmax, ymax = box
    p = np.column_stack([(np.asarray(xy[:, 0], float) - xmin) * (nx / (xmax - xmin)),
                         (ymax - np.asarray(xy[:, 1], float)) * (ny / (ymax - ymin))])
    e = unique_edges(triangles)
    a, d = p[e[:, 0]], p[e[:, 1]] - p[e[:, 0]]
    length = np.hypot(*d.T)
    n = np.maximum(1, np.ceil(2 * length)).astype(np.int64)
    edge = np.repeat(np.arange(len(e)), n)
    t = (np.arange(len(edge)) - np.repeat(np.cumsum(n) - n, n) + 0.5) / n[edge]
    c = np.floor(a[edge, 0] + t * d[edge, 0]).astype(np.int64)
    r = np.floor(a[edge, 1] + t * d[edge, 1]).astype(np.int64)
    inside = (c >= 0) & (c < nx) & (r >= 0) & (r < ny)
    return np.bincount(r[inside] * nx + c[inside], weights=(length / n)[edge][inside],
                       minlength=nx * ny).reshape(ny, nx)


def triangle_image(xy: np.ndarray, triangles: np.ndarray, values: np.ndarray, box,
                   shape: tuple[int, int], chunk: int = 4_000_000) -> np.ndarray:
    """Image of flat-coloured triangles: at every pixel centre, ``values`` of a triangle that
    holds it (NaN where none does).

    ``box`` (xmin, ymin, xmax, ymax) is the image's extent in the units of ``xy``, ``shape``
    (rows, cols) its pixels, row 0 at ymax. Each triangle is tested at the pixel centres of
    its bounding box (``chunk`` such tests at a time), so the work is about the pixels covered,
    whatever the number of triangles: what :func:`plot_mesh` draws for meshes too large to draw
    as polygons (matplotlib builds one Path per triangle and draws each).
    """
    ny, nx = shape
    xmin, ymin, xmax, ymax = box
    # pixel coordinates: pixel (r, c) has its centre at (c, r)
    px = (np.asarray(xy[:, 0], float) - xmin) * (nx / (xmax - xmin)) - 0.5
    py = (ymax - np.asarray(xy[:, 1], float)) * (ny / (ymax - ymin)) - 0.5
    tx, ty = px[triangles], py[triangles]
    c0 = np.clip(np.ceil(tx.min(axis=1)), 0, nx).astype(np.int64)
    c1 = np.clip(np.floor(tx.max(axis=1)) + 1, 0, nx).astype(np.int64)
    r0 = np.clip(np.ceil(ty.min(axis=1)), 0, ny).astype(np.int64)
    r1 = np.clip(np.floor(ty.max(axis=1)) + 1, 0, ny).astype(np.int64)
    w, h = np.maximum(c1 - c0, 0), np.maximum(r1 - r0, 0)
    count = w * h
    out = np.full(shape, np.nan)
    ends = np.cumsum(count)
    start = 0
    while start < len(triangles):
        # the triangles whose tests fit in one chunk (at least one)
        stop = max(start + 1, int(np.searchsorted(ends, ends[start] - count[start] + chunk)))
        t = np.arange(start, stop)
        n = count[t]
        k = np.repeat(t, n)
        offset = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        col = c0[k] + offset % w[k]
        row = r0[k] + offset // w[k]
        # which side of each edge a -> b the pixel centre is on: inside, the same for all three
        e = [(tx[k, b] - tx[k, a]) * (row - ty[k, a]) - (ty[k, b] - ty[k, a]) * (col - tx[k, a])
             for a, b in ((0, 1), (1, 2), (2, 0))]
        inside = (((e[0] >= 0) & (e[1] >= 0) & (e[2] >= 0))
                  | ((e[0] <= 0) & (e[1] <= 0) & (e[2] <= 0)))
        out[row[inside], col[inside]] = values[k[inside]]
        start = stop
    return out


def plot_compare(path, points: np.ndarray, errors_px: dict, grid: Grid, coastlines=None,
                 lattice: tuple[int, int] | None = None, max_points: int = 200_000):
    """PNG of raster - exact: one map per entry of ``errors_px`` (name -> (n,) error in pixels at
    ``points`` (n, 2), CRS units) and a histogram of all of them.

    On a ``lattice`` (rows, cols) of cell centres the maps are images; otherwise scatter plots of
    at most ``max_points`` points. Map colours are clipped at the 99.5th percentile of |error| so
    that a few cut-off switches do not wash out the rest, and the histogram's range at the 99.9th
    percentile; both say so on the figure with the worst error, and the histogram's clipped
    values pile up in its end bins rather than vanish.

    Returns
    -------
    matplotlib.figure.Figure
    """
    km = _km_per_unit(grid.crs)
    names = list(errors_px)
    cols = min(3, len(names) + 1)
    rows = math.ceil((len(names) + 1) / cols)
    aspect = grid.ny / grid.nx
    fig = _figure(5 * cols, 4.5 * rows * max(0.5, min(aspect, 2)), 120)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    box = tuple(v * km for v in grid.bounds)
    stride = max(1, math.ceil(len(points) / max_points))
    for ax, name in zip(axes, names):
        e = errors_px[name]
        worst = float(np.nanmax(np.abs(e))) if np.isfinite(e).any() else 0.0
        lim = max(float(np.nanpercentile(np.abs(e), 99.5)), 1e-6)
        extend = "both" if worst > lim else "neither"
        if lattice is not None:
            x0, x1 = points[:, 0].min() * km, points[:, 0].max() * km
            y0, y1 = points[:, 1].min() * km, points[:, 1].max() * km
            im = ax.imshow(e.reshape(lattice), extent=(x0, x1, y0, y1), origin="upper",
                           cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
        else:
            im = ax.scatter(points[::stride, 0] * km, points[::stride, 1] * km, c=e[::stride],
                            s=1, cmap="RdBu_r", vmin=-lim, vmax=lim, linewidths=0)
        _draw_coastlines(ax, coastlines, km, lw=0.3)
        _frame(ax, box, grid.crs, km, labelsize=7)
        clipped = f"\ncolours clipped at +-{lim:.2g} px; worst {worst:.3g} px" \
            if worst > lim else ""
        ax.set_title(f"{name}: raster - exact (px){clipped}", fontsize=8)
        fig.colorbar(im, ax=ax, shrink=0.8, extend=extend, label="pixels")
    ax = axes[len(names)]
    finite = [e[np.isfinite(e)] for e in errors_px.values()]
    lim = max(max((float(np.percentile(np.abs(e), 99.9)) for e in finite if e.size),
                  default=0.0), 1e-3)
    worst = max((float(np.abs(e).max()) for e in finite if e.size), default=0.0)
    bins = np.linspace(-lim, lim, 101)
    for name, e in zip(names, finite):
        ax.hist(np.clip(e, -lim, lim), bins=bins, histtype="step", label=name)
    _log_counts(ax)
    ax.set_xlabel("raster - exact (pixels)")
    ax.set_ylabel("points")
    ax.legend(fontsize=7)
    if worst > lim:
        beyond = sum(int(np.count_nonzero(np.abs(e) > lim)) for e in finite)
        ax.set_title(f"clipped at +-{lim:.2g} px (99.9th percentile): {beyond:,} points beyond, "
                     f"in the end bins;\nworst |error| {worst:.3g} px", fontsize=8)
    else:
        ax.set_title("all errors", fontsize=8)
    for extra in axes[len(names) + 1:]:
        extra.set_visible(False)
    fig.tight_layout()
    _save(fig, path, tight=False)
    return fig


def _figure(width, height, dpi):
    """A Figure on its own Agg canvas (no pyplot, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, tight):
    """Write the figure to ``path`` atomically, or into ``path`` where it is a binary file
    object (the drawing process draws into memory, :mod:`rasterfield._drawer`). ``tight``:
    True crops to the tight bounding box (one more draw), or a box (inches) measured before."""
    # (zlib's level 1: a third of the encoding time of its default 6, files 10-20% larger)
    kw = {"format": "png", "bbox_inches": "tight" if tight is True else tight or None,
          "pil_kwargs": {"compress_level": 1}}
    if hasattr(path, "write"):
        fig.savefig(path, **kw)
        return
    with atomic_path(path) as tmp, disk_full_errors(path):
        fig.savefig(tmp, **kw)


def size_range_km(size: np.ndarray, crs) -> tuple[float, float]:
    """The smallest and largest size of a size grid in km: pass it to :func:`plot_size` and
    :func:`plot_mesh` so that their colours mean the same sizes."""
    km = _km_per_unit(crs)
    return float(np.min(size)) * km, float(np.max(size)) * km


def _km_per_unit(crs) -> float:
    """km per CRS unit (without a CRS the units are taken as metres)."""
    return (crs.linear_units_factor[1] if crs is not None else 1.0) / 1000.0


def _frame(ax, box, crs, km, labelsize=None):
    """Limits, equal aspect, km axes without offset, and the graticule on stereographic grids."""
    xmin, ymin, xmax, ymax = box
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    # a 1e6 offset on the axis is unreadable next to a map: plain km
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    if labelsize:
        ax.tick_params(labelsize=labelsize)
    if crs is not None and sphere_radius(crs) is not None:
        _graticule(ax, crs, box, km)


def _draw_lines(ax, lines, lw):
    from matplotlib.collections import LineCollection

    if lines:
        ax.add_collection(LineCollection(lines, colors="k", linewidths=lw))


def _draw_coastlines(ax, coastlines, km, lw=0.4):
    """Land polygons filled grey under the coastlines drawn in black."""
    import shapely
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path

    if coastlines is None or not len(coastlines):
        return
    land = np.array([g for g in coastlines.land if g is not None and not g.is_empty],
                    dtype=object)
    if land.size:
        # normalize orients every exterior one way and every hole the other, so the nonzero
        # winding rule of the fill cuts the holes (lakes) out of one compound path
        rings = shapely.get_rings(shapely.normalize(land))
        xy, ring = shapely.get_coordinates(rings, return_index=True)
        codes = np.full(len(xy), Path.LINETO, dtype=Path.code_type)
        starts = np.r_[0, np.flatnonzero(np.diff(ring)) + 1]
        codes[starts] = Path.MOVETO
        codes[np.r_[starts[1:] - 1, len(xy) - 1]] = Path.CLOSEPOLY
        ax.add_patch(PathPatch(Path(xy * km, codes), facecolor=LAND, edgecolor="none",
                               zorder=1.5))
    parts = shapely.get_parts(shapely.get_parts(coastlines.lines))
    _draw_lines(ax, [shapely.get_coordinates(p) * km for p in parts], lw)


_STEPS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.25, 0.5, 1, 2, 5, 10, 15, 30, 45)


def _graticule(ax, crs, box, km):
    """Meridians and parallels over the km box of a stereographic CRS, labelled at the edges."""
    from pyproj import CRS, Transformer

    proj = CRS.from_wkt(crs.to_wkt())
    to_lonlat = Transformer.from_crs(proj, proj.geodetic_crs, always_xy=True)
    to_xy = Transformer.from_crs(proj.geodetic_crs, proj, always_xy=True)
    xmin, ymin, xmax, ymax = (v / km for v in box)
    gx, gy = np.meshgrid(np.linspace(xmin, xmax, 41), np.linspace(ymin, ymax, 41))
    lon, lat = to_lonlat.transform(gx.ravel(), gy.ravel())
    lon0 = float(crs.to_dict().get("lon_0", 0.0))
    lon = (np.asarray(lon) - lon0 + 180) % 360 - 180 + lon0  # continuous across the antimeridian
    lat = np.asarray(lat)
    px, py = to_xy.transform(0.0, 90.0)
    if xmin <= px <= xmax and ymin <= py <= ymax:
        lon, lat = np.array([lon0 - 180, lon0 + 180]), np.r_[lat, 90.0]
    qx, qy = to_xy.transform(0.0, -90.0)
    if xmin <= qx <= xmax and ymin <= qy <= ymax:
        lon, lat = np.array([lon0 - 180, lon0 + 180]), np.r_[lat, -90.0]
    span = max(lon.max() - lon.min(), lat.max() - lat.min())
    step = next((s for s in _STEPS if s >= span / 8), 90)
    style = dict(color="0.35", lw=0.4, ls=(0, (4, 3)), zorder=2.5)
    label = dict(fontsize=6, color="0.25", zorder=2.6, clip_on=True,
                 bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none", alpha=0.7))
    inside = (lambda x, y: (x >= xmin) & (x <= xmax) & (y >= ymin) & (y <= ymax))
    lats = np.linspace(max(lat.min(), -89.9), min(lat.max(), 89.9), 200)
    for m in np.arange(math.ceil(lon.min() / step) * step, lon.max() + 1e-9, step):
        x, y = (np.asarray(v) for v in to_xy.transform(np.full_like(lats, m), lats))
        ok = inside(x, y)
        if ok.sum() < 2:
            continue
        ax.plot(x * km, y * km, **style)
        k = np.flatnonzero(ok)[np.argmin(y[ok])]
        ax.text(x[k] * km, y[k] * km, _degrees(m, "EW", step), **_anchor(x[k], y[k], box, km),
                **label)
    lons = np.linspace(lon.min(), lon.max(), 400)
    for p in np.arange(math.ceil(lat.min() / step) * step, lat.max() + 1e-9, step):
        if abs(p) >= 90:
            continue
        x, y = (np.asarray(v) for v in to_xy.transform(lons, np.full_like(lons, p)))
        ok = inside(x, y)
        if ok.sum() < 2:
            continue
        ax.plot(x * km, y * km, **style)
        k = np.flatnonzero(ok)[np.argmin(x[ok])]
        ax.text(x[k] * km, y[k] * km, _degrees(p, "NS", step), **_anchor(x[k], y[k], box, km),
                **label)


def _anchor(x, y, box, km) -> dict:
    """Text alignment that keeps a label at (x, y) (CRS units) inside the km ``box``."""
    xmin, ymin, xmax, ymax = box
    fx = (x * km - xmin) / (xmax - xmin)
    fy = (y * km - ymin) / (ymax - ymin)
    return dict(ha="left" if fx < 0.1 else "right" if fx > 0.9 else "center",
                va="bottom" if fy < 0.1 else "top" if fy > 0.9 else "center")


def _degrees(value, hemispheres, step) -> str:
    """``23.5°E``-style label with as many decimals as ``step`` needs."""
    value = (value + 180) % 360 - 180 if hemispheres == "EW" else value
    decimals = max(0, -math.floor(math.log10(step))) if step < 1 else 0
    side = hemispheres[0] if value >= 0 else hemispheres[1]
    return f"{abs(value):.{decimals}f}\N{DEGREE SIGN}{side if abs(value) > 1e-9 else ''}"


def _log_counts(ax):
    """A log y axis of counts with plain labels (1,000, 10,000): matplotlib's default labels
    (10^k) are mathtext, which cost 0.3 s of a 150,000-triangle mesh figure's 0.8 s."""
    from matplotlib.ticker import FuncFormatter, LogFormatter

    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:,.0f}" if v >= 1 else f"{v:g}"))
    ax.yaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False))


HIST_XLABEL = "gamma (1 = equilateral)"


def _quality_histogram(ax, quality):
    """Histogram of gamma in [0, 1] (log counts) with the :data:`QUALITY_LINE`."""
    ax.hist(quality, bins=np.linspace(0, 1, 51), color="0.4")
    _log_counts(ax)
    ax.axvline(QUALITY_LINE, color="tab:red", lw=1, ls="--")
    poor = int(np.count_nonzero(quality < QUALITY_LINE))
    share = poor / max(len(quality), 1)
    ax.text(QUALITY_LINE + 0.02, 0.97, f"{poor:,} below {QUALITY_LINE} ({share:.2%})",
            transform=ax.get_xaxis_transform(), fontsize=7, color="tab:red", va="top")
    ax.set_xlim(0, 1)
    ax.set_xlabel(HIST_XLABEL)
    ax.set_ylabel("triangles")
    low = f"min {quality.min():.3f}, " if len(quality) else ""
    ax.set_title(f"Element quality: {low}mean {quality.mean() if len(quality) else 0:.3f}",
                 fontsize=9)
