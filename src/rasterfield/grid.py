"""The structured grid every raster of the pipeline lives on.

A :class:`Grid` is north-up: row 0 is the northern edge, column 0 the western edge, and the
value of a cell stands for its centre. Coordinates are in the units of the grid's CRS.
"""

from __future__ import annotations

import math
import resource
from dataclasses import dataclass

import numpy as np
from affine import Affine
from rasterio.crs import CRS


class GridError(ValueError):
    """A grid that cannot be built: bad bounds, resolution or CRS."""


MAX_CELLS_PER_SIDE = 2**31 - 1  # GDAL raster sizes are C ints


@dataclass(frozen=True)
class Grid:
    """A north-up raster grid of square cells.

    Parameters
    ----------
    xmin, ymax : float
        Coordinates of the north-west corner of the grid (CRS units).
    resolution : float
        Cell size (CRS units), the same along x and y.
    shape : tuple of int
        ``(ny, nx)``: rows, columns.
    crs : rasterio.crs.CRS
        A projected CRS.
    """

    xmin: float
    ymax: float
    resolution: float
    shape: tuple[int, int]
    crs: CRS

    def __post_init__(self):
        if not isinstance(self.crs, CRS):
            object.__setattr__(self, "crs", CRS.from_user_input(self.crs))

    @classmethod
    def from_bounds(cls, bounds, resolution, crs) -> "Grid":
        """Grid covering ``bounds = (xmin, ymin, xmax, ymax)`` with square cells.

        The grid extends east and south to a whole number of cells, so it covers the bounds.
        ``crs`` is anything :meth:`rasterio.crs.CRS.from_user_input` takes and must be projected.
        """
        try:
            xmin, ymin, xmax, ymax = (float(b) for b in bounds)
        except (TypeError, ValueError):
            raise GridError(f"bounds must be four numbers [xmin, ymin, xmax, ymax], got {bounds!r}")
        if not all(math.isfinite(b) for b in (xmin, ymin, xmax, ymax)):
            raise GridError(f"bounds must be finite, got {bounds!r}")
        if xmin >= xmax:
            raise GridError(f"bounds: xmin ({xmin}) must be smaller than xmax ({xmax})")
        if ymin >= ymax:
            raise GridError(f"bounds: ymin ({ymin}) must be smaller than ymax ({ymax})")
        try:
            resolution = float(resolution)
        except (TypeError, ValueError):
            raise GridError(f"resolution must be a number, got {resolution!r}")
        if not (math.isfinite(resolution) and resolution > 0):
            raise GridError(f"resolution must be > 0, got {resolution}")
        cells = []
        for axis, span in (("x", xmax - xmin), ("y", ymax - ymin)):
            n = span / resolution
            # GDAL and numpy index a raster side with a C int: refuse before ceil() overflows
            if not (math.isfinite(span) and n < MAX_CELLS_PER_SIDE):
                raise GridError(
                    f"bounds {list(bounds)!r} with resolution {resolution:g} give "
                    f"{n:.3g} cells along {axis} (at most {MAX_CELLS_PER_SIDE:,}); "
                    "use a coarser resolution or smaller bounds")
            cells.append(max(1, math.ceil(n - 1e-9)))
        nx, ny = cells
        return cls(xmin, ymax, resolution, (ny, nx), projected_crs(crs))

    @property
    def nx(self) -> int:
        return self.shape[1]

    @property
    def ny(self) -> int:
        return self.shape[0]

    @property
    def size(self) -> int:
        """Number of cells."""
        return self.shape[0] * self.shape[1]

    @property
    def transform(self) -> Affine:
        """Affine transform from (col, row) to (x, y) of cell corners, as rasterio uses it."""
        return Affine(self.resolution, 0.0, self.xmin, 0.0, -self.resolution, self.ymax)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the cell edges."""
        return (
            self.xmin,
            self.ymax - self.ny * self.resolution,
            self.xmin + self.nx * self.resolution,
            self.ymax,
        )

    @property
    def x(self) -> np.ndarray:
        """x of the cell centres, one per column (float64, length nx)."""
        return self.xmin + (np.arange(self.nx) + 0.5) * self.resolution

    @property
    def y(self) -> np.ndarray:
        """y of the cell centres, one per row, north first (float64, length ny)."""
        return self.ymax - (np.arange(self.ny) + 0.5) * self.resolution

    @property
    def box(self) -> "Box":
        """The grid's own cells as a :class:`Box`."""
        return Box(0, self.ny, 0, self.nx)

    def window(self, box: "Box") -> "Grid":
        """The grid of the cells of ``box`` (this grid's cell indices; it may reach beyond the
        grid), with the same CRS, resolution and alignment: cell (i, j) of the window is cell
        (box.row0 + i, box.col0 + j) of this grid."""
        r = self.resolution
        return Grid(self.xmin + box.col0 * r, self.ymax - box.row0 * r, r, box.shape, self.crs)

    def boxes_of(self, bounds) -> np.ndarray:
        """The cells that rectangles ``bounds`` (m, 4) ``(xmin, ymin, xmax, ymax)`` (CRS units)
        touch, grown by one cell on every side, as (m, 4) int64 rows ``(row0, row1, col0,
        col1)`` (half-open) of this grid's cell indices.

        The extra cell keeps every cell that a rasterisation with ``all_touched=True`` may burn
        for a line inside the rectangle, even one running along a cell edge.
        """
        b = np.asarray(bounds, dtype=float).reshape(-1, 4)
        r = self.resolution
        col0 = np.floor((b[:, 0] - self.xmin) / r) - 1
        col1 = np.floor((b[:, 2] - self.xmin) / r) + 2
        row0 = np.floor((self.ymax - b[:, 3]) / r) - 1
        row1 = np.floor((self.ymax - b[:, 1]) / r) + 2
        return np.column_stack([row0, row1, col0, col1]).astype(np.int64)

    def padded(self, cells: int) -> "Grid":
        """The grid grown by ``cells`` on every side (same CRS, resolution and alignment)."""
        r = self.resolution
        return Grid(self.xmin - cells * r, self.ymax + cells * r, r,
                    (self.ny + 2 * cells, self.nx + 2 * cells), self.crs)

    def rowcol(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """Fractional (row, col) of points, in cell units, with cell centres at whole numbers."""
        col = (np.asarray(x, dtype=float) - self.xmin) / self.resolution - 0.5
        row = (self.ymax - np.asarray(y, dtype=float)) / self.resolution - 0.5
        return row, col

    def to_dict(self) -> dict:
        xmin, ymin, xmax, ymax = self.bounds
        return {"crs": self.crs.to_string(), "bounds": [xmin, ymin, xmax, ymax],
                "resolution": self.resolution, "shape": [self.ny, self.nx]}


@dataclass(frozen=True)
class Box:
    """A rectangle of cells of a grid: rows ``row0 <= i < row1``, columns ``col0 <= j < col1``,
    in the grid's cell indices (negative or past its shape beyond its edges).

    ``a & b`` is the intersection, ``a | b`` the smallest box holding both (an empty box adds
    nothing), ``a.grown(k)`` the box grown by ``k`` cells on every side.
    """

    row0: int
    row1: int
    col0: int
    col1: int

    @classmethod
    def bounding(cls, boxes) -> "Box":
        """The smallest box holding the non-empty rows ``(row0, row1, col0, col1)`` of
        ``boxes`` (m, 4); an empty box when there are none."""
        b = np.asarray(boxes, dtype=np.int64).reshape(-1, 4)
        b = b[(b[:, 1] > b[:, 0]) & (b[:, 3] > b[:, 2])]
        if not len(b):
            return EMPTY
        return cls(int(b[:, 0].min()), int(b[:, 1].max()), int(b[:, 2].min()),
                   int(b[:, 3].max()))

    @property
    def shape(self) -> tuple[int, int]:
        return (max(0, self.row1 - self.row0), max(0, self.col1 - self.col0))

    @property
    def size(self) -> int:
        """Number of cells."""
        return self.shape[0] * self.shape[1]

    @property
    def empty(self) -> bool:
        return self.size == 0

    def grown(self, cells: int) -> "Box":
        return Box(self.row0 - cells, self.row1 + cells, self.col0 - cells, self.col1 + cells)

    def __and__(self, other: "Box") -> "Box":
        return Box(max(self.row0, other.row0), min(self.row1, other.row1),
                   max(self.col0, other.col0), min(self.col1, other.col1))

    def __or__(self, other: "Box") -> "Box":
        if other.empty:
            return self
        if self.empty:
            return other
        return Box(min(self.row0, other.row0), max(self.row1, other.row1),
                   min(self.col0, other.col0), max(self.col1, other.col1))

    def clip(self, boxes: np.ndarray) -> np.ndarray:
        """Rows ``(row0, row1, col0, col1)`` of ``boxes`` (m, 4) intersected with this box
        (empty ones have row1 <= row0 or col1 <= col0)."""
        b = np.array(boxes, dtype=np.int64).reshape(-1, 4)
        np.maximum(b[:, 0], self.row0, out=b[:, 0])
        np.minimum(b[:, 1], self.row1, out=b[:, 1])
        np.maximum(b[:, 2], self.col0, out=b[:, 2])
        np.minimum(b[:, 3], self.col1, out=b[:, 3])
        return b

    def slices(self, inner: "Box") -> tuple[slice, slice]:
        """Where ``inner`` (inside this box) lies in an array of this box's cells."""
        if (inner & self) != inner:
            raise ValueError(f"{inner} is not inside {self}")
        return (slice(inner.row0 - self.row0, inner.row1 - self.row0),
                slice(inner.col0 - self.col0, inner.col1 - self.col0))


EMPTY = Box(0, 0, 0, 0)


def projected_crs(crs) -> CRS:
    """Parse ``crs`` and insist that it is projected (distances in CRS units must be lengths)."""
    try:
        parsed = CRS.from_user_input(crs)
    except Exception as exc:
        raise GridError(f"crs {crs!r} is not a CRS rasterio understands: {exc}") from None
    if not parsed.is_projected:
        raise GridError(
            f"crs {crs!r} is not projected: distances in degrees are not lengths; "
            "use a projected CRS such as a UTM zone (EPSG:326xx)")
    return parsed


def check_memory(n_cells: int, bytes_per_cell: float, what: str, available: int | None = None,
                 remedy: str = "use a coarser resolution or smaller bounds"):
    """Refuse, before allocating, work whose estimated peak memory exceeds what is available
    (the message ends with ``remedy``).

    ``available`` defaults to :func:`available_memory`: the machine's available memory or, when
    smaller, what the process's address-space limit (``ulimit -v``) still allows.
    """
    need = n_cells * bytes_per_cell
    source = "is available"
    if available is None:
        available, source = _available()
    if available is not None and need > available:
        raise GridError(
            f"{what}: {n_cells:,} cells need about {need / 2**30:.1f} GiB "
            f"({bytes_per_cell:.0f} B/cell) but only {available / 2**30:.1f} GiB {source}; "
            f"{remedy}")
    return need


def available_memory() -> int | None:
    """Bytes this process can still allocate: the smaller of MemAvailable (/proc/meminfo) and
    the room left under RLIMIT_AS (``ulimit -v``) above the current address-space size; None
    where neither can be read."""
    return _available()[0]


def _available() -> tuple[int | None, str]:
    """(bytes, the phrase naming the limit that gives them) for :func:`check_memory`."""
    found = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    found.append((int(line.split()[1]) * 1024, "is available"))
    except OSError:
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        used = _address_space()
        if used is not None:
            found.append((max(0, soft - used),
                          f"is left under the address-space limit (ulimit -v {soft // 1024})"))
    if not found:
        return None, "is available"
    return min(found)


def _address_space() -> int | None:
    """Current virtual memory size of this process (VmSize, bytes), or None."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmSize:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


EARTH_RADIUS = 6371000.0  # m, the mean radius of the sphere the stereographic grid maps


def stereographic_crs(lon0: float, lat0: float) -> CRS:
    """A stereographic projection of the sphere (radius :data:`EARTH_RADIUS`) centred on
    (lon0, lat0), with the centre at x = y = 0 and scale 1 there. Conformal: shapes are kept
    locally, lengths are scaled by :func:`scale_factor`, as in the paper's meshes on the sphere."""
    return CRS.from_proj4(f"+proj=stere +lat_0={lat0} +lon_0={lon0} +k=1 +x_0=0 +y_0=0 "
                          f"+R={EARTH_RADIUS} +units=m +no_defs")


def sphere_radius(crs: CRS) -> float | None:
    """R of a :func:`stereographic_crs`, or None for any other CRS."""
    p = crs.to_dict()
    if p.get("proj") == "stere" and "R" in p and not p.get("x_0") and not p.get("y_0") \
            and float(p.get("k", p.get("k_0", 1.0))) == 1.0:
        return float(p["R"])
    return None


def scale_at(x, y, radius: float):
    """Projected length per true length on the sphere of ``radius`` at points of a
    :func:`stereographic_crs`: k = 1 + (x^2 + y^2) / (4 R^2), in the dtype of ``x`` and ``y``
    (broadcast)."""
    two_r = 2 * radius
    return 1 + (x / two_r) ** 2 + (y / two_r) ** 2


def scale_factor(grid: Grid, rows=slice(None)) -> np.ndarray | None:
    """The scale factor :func:`scale_at` at the cell centres of ``rows`` (float32, shape (rows,
    nx)); None when the grid is not stereographic (its CRS units are then taken as true
    lengths)."""
    radius = sphere_radius(grid.crs)
    if radius is None:
        return None
    return scale_at(grid.x.astype(np.float32)[None, :], grid.y[rows].astype(np.float32)[:, None],
                    radius)


def apply_scale(a: np.ndarray, grid: Grid, power: int) -> np.ndarray:
    """``a *= k ** power`` in place, by row blocks (k: :func:`scale_factor`); a no-op on grids
    that are not stereographic. ``power = -1`` turns projected lengths into true ones, ``+1``
    true lengths into projected ones."""
    if sphere_radius(grid.crs) is None:
        return a
    for r in range(0, grid.ny, 1024):
        a[r:r + 1024] *= scale_factor(grid, slice(r, r + 1024)) ** power
    return a


def bilinear(values: np.ndarray, grid: Grid, x, y) -> np.ndarray:
    """A grid of cell-centre values at points: bilinear between cell centres and constant beyond
    the outer centres, as gmsh's Structured and PostView backgrounds read a size grid. float64,
    shape of ``x``."""
    from scipy import ndimage

    row, col = grid.rowcol(x, y)
    # output= interpolates in float64 without a float64 copy of the whole grid
    return ndimage.map_coordinates(values, [np.ravel(row), np.ravel(col)], order=1,
                                   mode="nearest", output=np.float64).reshape(np.shape(row))
