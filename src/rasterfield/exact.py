"""The exact reference of the coastline criteria: kd-tree search on the coastline geometry itself.

The raster engine measures distances between cell centres and rasterised coastlines; this module
measures them from arbitrary points to the coastline polylines (point-to-segment), as the paper
does inside Gmsh with a nearest-neighbour search (Sec. 3.5). It takes coastlines, sets and field
definitions (:func:`rasterfield.inputs.prepare` reads them from a config, as for the raster) and
shares no distance, nearest-point or nearest-coastline code with the raster pipeline: that is what
makes it a reference. Each criterion module (:mod:`rasterfield.criteria`) holds its exact side
beside its raster side and builds on :class:`ExactField`'s nearest-point indexes; they can be
compared point by point (:mod:`rasterfield.comparison`).

Error bound of the reference
----------------------------
Every segment of every coastline is resampled at a spacing ``<= s`` (both ends included) and the
samples go into a :class:`scipy.spatial.cKDTree`. For a query point ``x``, the ``k`` nearest samples
propose their segments, and the exact point-to-segment distance to each of them is computed. The
best of these, ``d``, is accepted only when ``d**2 <= D_k**2 - s**2/4`` with ``D_k`` the distance
of the ``k``-th sample. Why that suffices: every other segment is made of pieces between
consecutive samples ``r1, r2`` (``|r1 - r2| <= s``), both at ``>= D_k`` from ``x``. If the foot of
the perpendicular from ``x`` to the piece falls between them, it is within ``s/2`` of one of them,
so the piece is at ``>= sqrt(D_k**2 - s**2/4)``; otherwise its nearest point is ``r1`` or ``r2``,
at ``>= D_k``. Points that fail the test are searched again with four times as many neighbours
(at worst all samples). The distances are therefore exact up to float64 rounding (about 1e-12
relative), whatever ``s``; ``s`` only trades tree size against the number of neighbours needed.
Without the refinement, the nearest sample alone would be at most
``sqrt(d**2 + s**2/4) - d <= s/2`` above the true distance ``d``, by the same argument.

Search reduction (Sec. 3.5)
---------------------------
A criterion only matters below f_max (proximity: ``d <= f_max``; widths: ``w <= w_max = n f_max``);
beyond, the ramp saturates. Every search therefore stops at a reach ``r`` a little past the
cut-off (:data:`REACH_SLACK` cells, so that distances at the cut-off itself are still known; times
the largest scale factor on a stereographic grid) and reports ``inf`` beyond it. For a group, the
second coastline ``j`` of a point whose nearest group coastline is ``k`` satisfies
``dist(k, j) <= d1 + d2 = w``; so only the coastlines within ``r`` of ``k`` need searching, as the
paper precomputes. To keep that vectorised, the group's coastlines are coloured (greedily) so that
any two within ``r`` of each other differ in colour, and for each colour ``c`` one tree holds the
neighbours of all coastlines of colour ``c``: a point whose nearest coastline has colour ``c``
searches that tree only. It never holds ``k`` itself and always holds ``j`` when ``w <= r``, so the
result is exact there and ``> r`` elsewhere. The second coastline is not searched at all where the
cut-off already decides (nearest coastline in no set, or beyond ``w_max``). For a strait the
per-coastline lists do not pay off: one bounded query of the starboard tree already visits only
samples within ``r``.

Points outside the grid
-----------------------
Coastlines farther than the halo from the grid are not kept by ``inputs.prepare``, so values outside the
grid bounds would be wrong without warning. Query points outside ``grid.bounds`` get NaN, and a
warning gives their count; :meth:`ExactField.inside` tells which they are.

Stereographic grids
-------------------
As in the raster engine, distances are measured in the projected plane and made true lengths by
dividing by the scale factor ``k = 1 + (x^2 + y^2) / (4 R^2)`` at the query point; the cut-off
compares those true lengths with w_max. The final size is in grid CRS units (true
size times ``k``), like the raster's size grid that gmsh reads.

Criteria without an exact counterpart (the bathymetry criteria hessian and wavelength, which see no
coastline) have the raster as their reference and are left out here (:attr:`ExactField.excluded`).
"""

from __future__ import annotations

import logging
import time

import numpy as np
import shapely
from scipy.spatial import cKDTree

from rasterfield import criteria
from rasterfield.config import ConfigError, FieldConfig, as_config
from rasterfield.grid import scale_at, scale_factor, sphere_radius
from rasterfield.inputs import prepare
from rasterfield.sizefield import floor_of, ramp

log = logging.getLogger(__name__)

REACH_SLACK = 4.0  # cells past the cut-off that every bounded search still measures exactly
_K0 = 8  # first number of neighbours: certifies nearly every point (measured at 2000^2)
_BUDGET = 1 << 20  # candidate (point, sample) pairs per round: ~100 MB of temporaries

BOUND = ("exact point-to-segment distance to the coastline polylines (float64 rounding only): "
         "the segments of the k nearest resampled vertices (spacing <= s) are measured exactly and "
         "the best one, d, is accepted only if d^2 <= D_k^2 - s^2/4 (D_k: distance of the k-th "
         "vertex), which proves no other segment is closer; otherwise k is multiplied by 4. "
         "Without the refinement the vertex distance alone would be <= sqrt(d^2 + s^2/4) - d "
         "<= s/2 above the true distance.")


def _segments(lines) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segments of (Multi)LineStrings: start (m, 2), end (m, 2) and coastline position (m,)."""
    parts, owner = shapely.get_parts(lines, return_index=True)
    xy, part = shapely.get_coordinates(parts, return_index=True)
    same = part[1:] == part[:-1]
    return xy[:-1][same], xy[1:][same], owner[part[:-1][same]].astype(np.int64)


def _resample(a, b, spacing) -> tuple[np.ndarray, np.ndarray, float]:
    """Points every ``<= spacing`` along each segment, ends included, their segment index, and
    the largest gap between consecutive points (0 without segments)."""
    length = np.hypot(*(b - a).T)
    pieces = np.maximum(1, np.ceil(length / spacing)).astype(np.int64)
    seg = np.repeat(np.arange(len(a)), pieces + 1)
    start = np.concatenate([[0], np.cumsum(pieces + 1)[:-1]])
    t = (np.arange(seg.size) - start[seg]) / pieces[seg]
    gap = float((length / pieces).max()) if len(a) else 0.0
    return a[seg] + t[:, None] * (b - a)[seg], seg, gap


class _Index:
    """Nearest point on a subset of the coastlines' segments (exact, see the module docstring)."""

    def __init__(self, segments, seg_ids, spacing):
        a, b, label = segments
        self.a, self.ab, self.label = a, b - a, label
        l2 = np.einsum("ij,ij->i", self.ab, self.ab)
        self.inv_l2 = np.divide(1.0, l2, out=np.zeros_like(l2), where=l2 > 0)
        # the certificate needs the largest actual gap, often well below the nominal spacing
        # where the coastline's own vertices are dense
        xy, local, self.gap = _resample(a[seg_ids], b[seg_ids], spacing)
        # one extra entry: cKDTree reports a missing neighbour as index n
        self.seg = np.append(seg_ids[local], 0)
        self.n = len(xy)
        self.tree = cKDTree(xy, balanced_tree=False, compact_nodes=False) if self.n else None

    def nearest(self, points, reach=np.inf, exclude=None):
        """Distance (m,), coastline position (m,) and nearest point (m, 2) from ``points``.

        Beyond ``reach`` the distance is ``inf``, the position -1 and the point NaN. With
        ``exclude`` (m,) coastline positions, each point ignores that coastline.
        """
        m = len(points)
        dist = np.full(m, np.inf)
        label = np.full(m, -1, np.int64)
        foot = np.full((m, 2), np.nan)
        if not self.n:
            return dist, label, foot
        todo, k = np.arange(m), _K0
        while todo.size:
            k = min(k, self.n)
            step = max(1, _BUDGET // k)
            left = []
            for lo in range(0, todo.size, step):
                idx = todo[lo:lo + step]
                ok, d, lab, f = self._round(points[idx], k, reach,
                                            None if exclude is None else exclude[idx])
                dist[idx[ok]], label[idx[ok]], foot[idx[ok]] = d[ok], lab[ok], f[ok]
                left.append(idx[~ok])
            todo = np.concatenate(left)
            k *= 4
        far = dist > reach
        dist[far], label[far], foot[far] = np.inf, -1, np.nan
        return dist, label, foot

    def _round(self, p, k, reach, exclude):
        dk, ik = self.tree.query(p, k=k, distance_upper_bound=reach + self.gap, workers=-1)
        dk, ik = dk.reshape(len(p), k), ik.reshape(len(p), k)
        seg = self.seg[ik]
        ap = p[:, None, :] - self.a[seg]
        ab = self.ab[seg]
        t = np.clip(np.einsum("ijk,ijk->ij", ap, ab) * self.inv_l2[seg], 0.0, 1.0)
        d = np.hypot(ap[..., 0] - t * ab[..., 0], ap[..., 1] - t * ab[..., 1])
        d[np.isinf(dk)] = np.inf
        if exclude is not None:
            d[self.label[seg] == exclude[:, None]] = np.inf
        j = np.argmin(d, axis=1)
        rows = np.arange(len(p))
        best, s = d[rows, j], seg[rows, j]
        # every sample not returned lies at >= D_k (or beyond the reach when fewer than k came
        # back), so no unexamined segment comes closer than sqrt(D_k^2 - s^2/4)
        ok = ((k >= self.n) | np.isinf(dk[:, -1])
              | (best * best <= dk[:, -1] ** 2 - self.gap ** 2 / 4))
        foot = self.a[s] + t[rows, j][:, None] * self.ab[s]
        return ok, best, np.where(np.isfinite(best), self.label[s], -1), foot


class ExactField:
    """Exact evaluation of every coastline field at arbitrary points.

    Parameters
    ----------
    coastlines : rasterfield.coastlines.Coastlines
        In the grid CRS.
    sets : dict of str -> int array
        Positions into ``coastlines`` of each set.
    fields : sequence of FieldConfig
        Fields whose criterion has no exact counterpart (bathymetry) are left out
        (:attr:`excluded`).
    grid : Grid
        Where points may lie (coastlines beyond its halo are not expected to be given), its
        resolution (default spacing, search slack) and CRS (stereographic scale factor).
    floor : float
        The size floor of the final size (CRS units).
    spacing : float, optional
        Resampling spacing ``s`` of the coastline segments (CRS units); default half a cell.
        It does not change the results (see the module docstring), only the speed.
    reduce : bool
        Use the search reduction (bounded searches and, for groups, only the coastlines within
        reach of the nearest one). ``False`` searches everything; for checking the reduction.

    Raises
    ------
    ConfigError
        No coastline field, or a field's set has no coastline.

    Examples
    --------
    >>> field = ExactField.from_config("archipelago.toml")          # doctest: +SKIP
    >>> field.final_size(np.array([[512300.0, 4251800.0]]))           # doctest: +SKIP
    """

    def __init__(self, coastlines, sets, fields, grid, floor, spacing: float | None = None,
                 reduce: bool = True, pieces=None):
        if pieces is not None:
            # clipped sets: their pieces and the rests of their coastlines are lines of their own
            from rasterfield.coastlines import Coastlines

            self.whole = len(coastlines)
            coastlines = Coastlines(pieces.ids, pieces.lines,
                                    np.full(len(pieces.lines), None, dtype=object))
            sets = pieces.members
        self._pieces = pieces
        self.coastlines = coastlines
        self.sets = sets
        self.grid = grid
        self.spacing = float(spacing) if spacing else grid.resolution / 2
        self.reduce = reduce
        self.floor = floor
        self._radius = sphere_radius(grid.crs)
        k = scale_factor(grid)
        # a true criterion below f_max can come from a projected distance up to k_max times its
        # reach, so that is how far the searches must go
        self._k_max = 1.0 if k is None else float(max(k[0, 0], k[0, -1], k[-1, 0], k[-1, -1]))
        # the whole coastlines (pieces of clipped sets are parts of them)
        self.everything = np.arange(len(coastlines) if pieces is None else self.whole)
        self._segments = _segments(coastlines.lines)
        self._indexes = {}
        self._plans = {}
        for fc in fields:
            plan = criteria.of(fc).exact_plan(fc, self)
            criteria.of(fc).validate(fc, sets, coastlines.ids)
            if plan is not None:
                self._plans[fc.name] = plan
        self.fields = tuple(f for f in fields if f.name in self._plans)
        self.excluded = tuple(f.name for f in fields if f.name not in self._plans)
        self._excluded_criteria = {f.name: f.criterion for f in fields
                                   if f.name not in self._plans}
        if not self.fields:
            raise ConfigError("no coastline field to evaluate exactly; bathymetry fields have "
                              "the raster as reference")

    @classmethod
    def from_inputs(cls, inputs, **kwargs) -> "ExactField":
        """From :func:`rasterfield.inputs.prepare`: the same coastlines, sets and grid as the
        raster pipeline reads."""
        return cls(inputs.coastlines, inputs.sets, inputs.config.fields, inputs.grid,
                   floor_of(inputs.config, inputs.grid), pieces=inputs.pieces, **kwargs)

    @classmethod
    def from_config(cls, config, **kwargs) -> "ExactField":
        """Read the config (a path, a dict or a :class:`Config`) and its coastlines."""
        return cls.from_inputs(prepare(as_config(config)), **kwargs)

    @property
    def bound(self) -> dict:
        """The reference's own error bound, for reports."""
        return {"method": "cKDTree over resampled coastline segments + exact point-to-segment "
                          "refinement, certified per point", "spacing": self.spacing,
                "max_error": "float64 rounding (about 1e-12 relative)", "statement": BOUND}

    # what criteria use to build their plans and evaluate

    def index(self, positions) -> _Index:
        """The exact nearest-point index over the coastlines at ``positions`` (cached)."""
        key = tuple(np.unique(positions).tolist())
        if key not in self._indexes:
            seg_ids = np.flatnonzero(np.isin(self._segments[2], key))
            self._indexes[key] = _Index(self._segments, seg_ids, self.spacing)
        return self._indexes[key]

    def positions(self, fc: FieldConfig, name: str | None) -> np.ndarray:
        """Positions of the coastlines of set ``name`` (all for None); ConfigError if empty."""
        if name is None:
            return self.everything
        pos = self.sets.get(name, np.empty(0, np.int64))
        pos = pos[np.isin(pos, self._segments[2])]
        if not pos.size:
            raise ConfigError(f"field {fc.name!r}: set {name!r} has no coastline in reach of "
                              "the grid")
        return pos

    def complement(self, fc: FieldConfig, positions) -> np.ndarray:
        """Positions of every coastline but those at ``positions`` (the field's sets), for its
        cut-off: a coastline the field's sets clip counts only by what is left of it outside
        the clips (:class:`rasterfield.inputs.Pieces`)."""
        other = np.setdiff1d(self.everything, positions)
        if self._pieces is not None and fc.name in self._pieces.rest:
            origins, rest = self._pieces.rest[fc.name]
            other = np.union1d(np.setdiff1d(other, origins), rest)
        return other

    def reach(self, fc: FieldConfig) -> float:
        """How far the searches of a field go (grid CRS units): its reach times the largest
        scale factor plus :data:`REACH_SLACK` cells; unbounded without the reduction."""
        if not self.reduce:
            return np.inf
        return fc.cutoff * self._k_max + REACH_SLACK * self.grid.resolution

    def scale(self, p) -> np.ndarray | float:
        """Scale factor k at points (n, 2): projected length per true length (1 if not
        stereographic)."""
        if self._radius is None:
            return 1.0
        return scale_at(p[:, 0], p[:, 1], self._radius)

    def info(self, name: str) -> dict:
        """What the search reduction of field ``name`` used (colours, pairs), if anything."""
        return dict(self._plans[name].get("info", {}))

    def inside(self, points) -> np.ndarray:
        """Which points (n, 2) lie within the grid bounds (cell edges included); bool (n,)."""
        p = _as_points(points)
        xmin, ymin, xmax, ymax = self.grid.bounds
        return (p[:, 0] >= xmin) & (p[:, 0] <= xmax) & (p[:, 1] >= ymin) & (p[:, 1] <= ymax)

    def _inside_only(self, points):
        p = _as_points(points)
        inside = self.inside(p)
        if not inside.all():
            log.warning("%d of %d query points lie outside the grid bounds %s: NaN there "
                        "(coastlines beyond the halo are not loaded)", int((~inside).sum()),
                        len(p), self.grid.bounds)
        return p[inside], inside

    @staticmethod
    def _scatter(values, inside):
        out = np.full(inside.shape, np.nan)
        out[inside] = values
        return out

    def distance(self, points, set: str | None = None) -> np.ndarray:
        """Exact distance (grid CRS units, in the projected plane; float64 (n,)) from ``points``
        (n, 2) to the nearest coastline of the whole collection or of ``set``; unbounded; NaN
        outside the grid."""
        p, inside = self._inside_only(points)
        pos = self.everything if set is None else self.sets[set]
        return self._scatter(self.index(pos).nearest(p)[0], inside)

    def nearest_distinct(self, points, set: str) -> tuple[np.ndarray, np.ndarray]:
        """Distances (CRS units, float64 (n,) each) to the nearest coastline of ``set`` and to the
        nearest point on a *different* coastline of ``set`` (Eq. 18); unbounded, no reduction."""
        p, inside = self._inside_only(points)
        index = self.index(self.sets[set])
        d1, l1, _ = index.nearest(p)
        d2 = index.nearest(p, exclude=l1)[0]
        return self._scatter(d1, inside), self._scatter(d2, inside)

    def parts(self, name: str, points) -> dict:
        """The pieces of field ``name`` at ``points`` (n, 2), each float64 (n,).

        ``criterion``: f (true length) clipped at f_max (beyond it the ramp saturates, and the
        reduced search does not measure it). For width criteria also, in grid CRS units as the
        cut-off compares them, ``width`` (w), ``d_near`` (distance to the nearest coastline of
        the field's sets), ``d_other`` (to the nearest coastline in none of them) and
        ``d_all``. With the reduced search, distances beyond the reach are ``inf``; a group's
        width is ``inf`` where the cut-off decides without it. NaN outside the grid.
        """
        fc = self._field(name)
        p, inside = self._inside_only(points)
        out = self._evaluate(fc, p)
        return {k: self._scatter(v, inside) for k, v in out.items()}

    def criterion(self, name: str, points) -> np.ndarray:
        """Criterion f of field ``name`` (true length, float64 (n,)) at ``points`` (n, 2), clipped
        at f_max; NaN outside the grid."""
        return self.parts(name, points)["criterion"]

    def size(self, name: str, points) -> np.ndarray:
        """Size of field ``name`` (ramp of Eq. 4-5, true length, float64 (n,)); NaN outside."""
        fc = self._field(name)
        p, inside = self._inside_only(points)
        return self._scatter(self._ramp(fc, self._evaluate(fc, p)["criterion"]), inside)

    def final_size(self, points) -> np.ndarray:
        """Minimum over the coastline fields of their sizes, floored at ``[size] floor``, in grid
        CRS units like the raster's size grid (float64 (n,)); NaN outside the grid.

        Bathymetry fields are not included, and neither is ``[size] gradation`` (a raster
        post-process on the final grid, not a criterion of the paper)."""
        return self.evaluate(points)["final"]

    def evaluate(self, points, keep_parts: bool = False) -> dict:
        """Every coastline field at once: ``criteria`` and ``sizes`` (name -> float64 (n,)),
        ``final`` (n,), ``seconds`` (name -> wall time of that field) and, with ``keep_parts``,
        ``parts`` (name -> the dict of :meth:`parts`); NaN outside the grid."""
        p, inside = self._inside_only(points)
        crit, sizes, seconds, parts = {}, {}, {}, {}
        final = np.full(len(p), np.inf)
        for fc in self.fields:
            t0 = time.perf_counter()
            out = self._evaluate(fc, p)
            s = self._ramp(fc, out["criterion"])
            seconds[fc.name] = time.perf_counter() - t0
            np.minimum(final, s, out=final)
            crit[fc.name] = self._scatter(out["criterion"], inside)
            sizes[fc.name] = self._scatter(s, inside)
            if keep_parts:
                parts[fc.name] = {k: self._scatter(v, inside) for k, v in out.items()}
        np.maximum(final, self.floor, out=final)
        final *= self.scale(p)
        return {"criteria": crit, "sizes": sizes, "final": self._scatter(final, inside),
                "seconds": seconds, **({"parts": parts} if keep_parts else {})}

    def _field(self, name: str) -> FieldConfig:
        for fc in self.fields:
            if fc.name == name:
                return fc
        if name in self.excluded:
            kind = criteria.get(self._excluded_criteria[name])
            raise KeyError(f"field {name!r} is a {kind.needs} field ({kind.name}) with no exact "
                           "counterpart: the raster is its reference")
        raise KeyError(f"no field {name!r}; fields: {[f.name for f in self.fields]}")

    @staticmethod
    def _ramp(fc, f):
        return ramp(f, fc.f_min, fc.f_max, fc.size_min, fc.size_max, out=np.empty(len(f)))

    def _evaluate(self, fc: FieldConfig, p) -> dict:
        return criteria.of(fc).exact(fc, self, self._plans[fc.name], p)


def _as_points(points) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must be an (n, 2) array of x, y in the grid CRS, got shape "
                         f"{p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("points must be finite")
    return p
