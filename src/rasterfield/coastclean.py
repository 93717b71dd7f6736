"""Coastline features a triangle mesh cannot resolve, removed before meshing (the coarsening of
the paper's Sec. 2.1, generalised from points to features). gmsh-free: shapely on the sea polygon.

Every sliver of the project's meshes sat at the coast, on one of two kinds of feature:

- a feature thinner than the local size s: a spike of land, a narrow inlet, the neck of a bay,
  two rocks nearly touching. The 1D mesh puts nodes on both sides closer than s, and the
  triangles between them are flat;
- a corner sharper than about 30 degrees (between two coasts, or a coast and the domain edge):
  the 1D mesh leaves there a boundary angle that no 2D mesher can fill with good triangles.

Both are found by morphology with a mitred buffer of radius r = s / 2. The opening of the sea
(erode by r, dilate back) removes every part of the water narrower than 2 r = s; the closing
(dilate, erode back) every part of the land narrower than s. With mitre joins both give back
every other corner unchanged, up to the mitre limit: a corner sharper than ``corner_angle``
comes back bevelled, that is, cut. Each connected part that an opening or closing removes is a
candidate, and it is removed only when

- the size all along it is at least 2 r (the feature is thinner than its own local size); the
  radii are taken in steps of ``RADIUS_STEP`` from the smallest size on the coast up, so every
  place gets the radius of its own size;
- it is not water between the two sides of a strait or island group that a field refines
  (``straits``), a strait is never closed. Where the field refines, its size is w / n, below
  the width w, unless size_min caps it: so water between the two sides is kept where the size
  is at most ``STRAIT_SLACK`` times that field's size_min (the Euripus, 73 m wide under a
  size_min of 100 m). Where the size is larger the field does not refine there (beyond its
  cut-off, Sec. 3.5), and a gap of 70 m under a size of 10 km (GSHHS c, Sunda Strait) goes;
- it is not a neck of land (a part that the closing cuts in two or more places): removing it
  would open a channel through the land. Such necks are counted and left;
- it is not thin land of a set member (a spit, a thin island of a strait's side or a group):
  the field measures its strait from that shore, so peeling it away leaves the strait without
  its shore in the mesh (a spit 22 m wide and 1.5 km long of the Icarian group, GSHHS i, under
  sizes of 40-80 m). It is kept, its tips narrower than the smallest size on the coast cut
  off, and the size near it capped at its local width (:class:`LandCaps`), so that the mesh
  resolves it. Corners the closing cuts (at most about 3 r long, against 12-85 r for the thin
  land found on the paper's domains) and land thinner than the smallest size on the coast on
  average go as before.

Everywhere else the coast comes back as it was, to the buffer's own rounding (GEOS simplifies
its input by 1% of the radius), so the coast outside removed features moves by the coarsening
alone: by less than ``coarsen`` times the local size (:func:`coast_moved` measures it).

Found on the paper's meshes (``scripts/slivers.py`` lists every sliver with what is near it)
and treated:

- a neck whose two sides are wedges pointing at it comes back whole from a mitred opening (each
  wedge's tip regrows with its mitre): an opening with round joins, which regrows no tip but
  cuts every corner, finds it; of its parts only those cut in two or more places are taken
  (:func:`_necks`);
- a feature thinner than 2 NOISE r is the buffer's rounding at radius r, so a fjord 25 m wide
  under a size of 4 km was seen at no radius: two more radii, HAIRLINE_RADII, below the first;
- a strip of rounding hanging on a feature made it look like a scrap (:func:`_features` opens
  each part before judging it);
- the closing can take a piece of land next to water the opening had just closed, leaving a
  gap or a spike of water: each radius redoes the opening and the closing around what the
  other removed (REPEATS), ending with the opening;
- a cut corner that the coarsening turned back into a sharp one (it dropped one of the cut's
  two corners, closer than the coarsening distance): see
  :func:`rasterfield.geometry.coarsen_pieces`.

Each radius r treats only the coast whose size lies between 2 r and the size of BAND_SPAN
radii above, and the sea around it (:func:`_band_window`): where the size is below, nothing
can go, and where it is far above, the features thinner than 2 r go with the larger radius
that is that size's own. The hairline radii of r treat the same coast.

Known gap: a part is removed only if the size is at least 2 r all along it (and lies inside
the band window of that radius), so a long thin channel whose size varies along it can be
refused at every radius. None was left on the twelve tuned paper meshes.

Lengths in CRS units, areas in CRS units squared.
"""

from __future__ import annotations

import math

import numpy as np
import shapely

CORNER_ANGLE = 30.0
"""Sea or land corners sharper than this (degrees) are cut."""

RADIUS_STEP = 2 ** 0.5
"""Ratio between successive opening radii, the last being half the largest size on the coast:
a feature narrower than s is removed if it is narrower than s / sqrt(2), and narrower than s
where s is the largest size on the coast (each radius costs five buffers of the sea it treats,
:func:`_band_window`)."""

RADIUS_SLACK = 1e-3
"""The radii are half the sizes on the coast less this fraction."""

STRAIT_SLACK = 1.5
"""Water between a strait's sides is kept where the size is at most this times the field's
size_min: the size grid is bilinear between cells, so a narrow strait's size can sit a little
above size_min."""

NOISE = 0.02
"""Parts thinner than this times the radius are the buffer's own rounding, not features."""

NECK_AREA = 0.1
"""Parts that the round opening removes, smaller than this times r^2, are no necks (the corner
of 90 degrees it cuts has 0.21 r^2, one of 120 degrees 0.05 r^2)."""

NECK_QUAD_SEGS = 4
"""Segments per quarter circle of the round opening that finds necks (:func:`_necks`)."""

BAND_MARGIN = 6.0
"""Each radius r treats the sea within this times r of the coast of its size band
(:func:`_band_window`), in tiles of BAND_TILE r; where that is more than BAND_FRACTION of the
coast's points, the whole sea."""

BAND_TILE = 8.0
BAND_FRACTION = 0.5

BAND_SPAN = 3
"""Each radius treats the coast whose half size lies between it and the radius this many steps
of RADIUS_STEP above it (:func:`remove_thin_features`)."""

REPEATS = 2
"""Times the opening and closing of a radius are redone around what the other one removed
(and the opening once more)."""

REGROW = 3
"""Times a treatment in a window is done again around the features that reach its edge
(:func:`_treat`)."""

THIN_EXTENT = 6.0
"""A set member's land part reaching farther than this times the radius from the coast is thin
land (kept, :class:`LandCaps`), not a corner the closing cuts."""

CAP_GRADE = 0.3
"""Around kept thin land the size is at most its width plus this times the distance to it."""

HAIRLINE_RADII = (0.01, 0.1)
"""Radii below the first (half the smallest size on the coast), as fractions of it. A feature
thinner than 2 NOISE times a radius is taken for rounding at that radius, so without them a
fjord 25 m wide under a size of 4 km (GSHHS l, lon -109.8, lat 72.5) was seen at no radius;
each radius r sees widths from 4 NOISE r to 2 r, so these two see down to 0.0008 of the first
radius."""


def remove_thin_features(sea, size_at, bounds, coastlines=None, straits=(),
                         corner_angle: float = CORNER_ANGLE, keep_member_land: bool = True
                         ) -> tuple[shapely.Geometry, list]:
    """The sea without the features thinner than the local size and without sharp corners.

    Parameters
    ----------
    sea : shapely Polygon or MultiPolygon
        The sea inside the mesh domain (CRS units).
    size_at : callable
        ``size_at(x, y) -> ndarray``: the size field at points (CRS units), arrays of equal shape.
    bounds : (xmin, ymin, xmax, ymax)
        The mesh domain: the result is clipped to it, and its edge is the open boundary.
    coastlines : rasterfield.coastlines.Coastlines, optional
        Names the coastlines each removed feature touches, and is needed for ``straits``.
    straits : sequence of (indices, indices, float)
        Pairs of coastline sets (positions in ``coastlines``) a strait or group field refines,
        and the field's size_min: water touching one coastline of each side, where the size is
        at most ``STRAIT_SLACK`` times that size_min, is never removed. A group field is one
        pair of its set with itself, and then needs two *different* coastlines of the set.
    corner_angle : float
        Corners sharper than this (degrees), on the sea or the land side, are cut.
    keep_member_land : bool
        Keep the thin land of the straits' and groups' coastlines (``"member_land"``, with a
        size cap at its width: :class:`LandCaps`); False removes it like any other.

    Returns
    -------
    sea : shapely Polygon or MultiPolygon
    removed : list of dict
        One per feature removed or left, largest first: ``kind`` (``"water"``: the sea there
        became land; ``"land"``: the land became sea; ``"neck"``: a neck of land, left;
        ``"buffer_error"``: a part larger than an opening of its radius can remove, left),
        ``x``, ``y`` (a point in it), ``area``, ``extent`` (how far the coast moved there: the
        largest distance from the feature's coast to the new coast), ``size`` (the smallest
        size on it), ``radius`` (the opening radius that found it), ``removed`` (bool) and
        ``names`` (coastlines it touches).
    """
    box = shapely.box(*bounds)
    coast = shapely.difference(shapely.boundary(sea), box.exterior)
    xy = shapely.get_coordinates(coast)
    if not len(xy):
        return sea, []
    coast_size = size_at(xy[:, 0], xy[:, 1])
    mitre = 1.0 / math.sin(math.radians(corner_angle) / 2)
    tree = shapely.STRtree(coastlines.lines) if coastlines is not None and len(coastlines) else None
    protected = [(set(np.asarray(a).tolist()), set(np.asarray(b).tolist()), float(s))
                 for a, b, s in straits]
    found = []
    # (a hair below half the sizes: a part's smallest size, at its cut lines too, can be
    # below the coast's, and a channel under a size_min of 4 km all along was refused at
    # r = 2000.04 m, half the smallest size on the coast's points)
    lo, top = (float(np.min(coast_size)) / 2 * (1 - RADIUS_SLACK),
               float(np.max(coast_size)) / 2 * (1 - RADIUS_SLACK))
    steps = max(0, math.ceil(math.log(top / lo) / math.log(RADIUS_STEP) - 1e-9))
    ladder = np.append(lo * RADIUS_STEP ** np.arange(steps), top)
    # thin land of set members is kept down to the smallest size the field asks on the coast
    members = (set().union(*(a | b for a, b, _ in protected)) if keep_member_land else set(),
               float(np.min(coast_size)))
    args = (mitre, box, size_at, tree, protected, members, coastlines)
    for i, base in enumerate(ladder):
        # Radius r treats the coast where it is the largest radius below half the size, up to
        # BAND_SPAN steps more, and the sea around it (most of the coast has one size, and a
        # feature thinner than 2 r where the size is larger goes at that size's radius);
        # and its hairline radii the same coast
        above = ladder[i + BAND_SPAN] if i + BAND_SPAN < len(ladder) else np.inf
        window = _band_window(xy, coast_size, float(base), float(above))
        for r in [*(base * np.array(HAIRLINE_RADII)), base]:
            sea, parts = _radius(sea, float(r), window, args, hairline=r < base)
            found += parts
    found.sort(key=lambda f: -f["extent"])
    return sea, found


def _radius(sea, r, window, args, hairline):
    """The opening and closing of radius r in ``window``, then around what the other one
    removed, ending with the opening: a piece of land that the closing took can leave a gap
    narrower than 2 r where the opening had closed one (GSHHS l, lon -98.41, lat 68.19), or a
    spike of water (lon -52.33, lat 71.33). Returns the sea and what was found."""
    found, parts = [], []
    for j, kind in enumerate(["water", "land"] + ["water", "land"] * REPEATS + ["water"]):
        if j >= 2:
            window = _around([f for f in parts if f["removed"]], r)
            if window is None:
                break
        sea, parts = _treat(sea, r, kind, *args, window=window, hairline=hairline)
        found += parts
    return sea, found


def _band_window(xy, coast_size, r, above=np.inf):
    """The part of the domain within BAND_MARGIN r of a coast point whose size is at least
    2 r and below 2 ``above``, as a union of tiles, or None (the whole sea) where that is most
    of the coast."""
    at = xy[(coast_size >= 2 * r) & (coast_size < 2 * above)]
    if len(at) > BAND_FRACTION * len(xy):
        return None
    if not len(at):
        return shapely.Polygon()
    tile = BAND_TILE * r
    cells = np.unique(np.floor(at / tile).astype(np.int64), axis=0)
    lo = cells * tile - BAND_MARGIN * r
    hi = (cells + 1) * tile + BAND_MARGIN * r
    return shapely.union_all(shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]))


def _around(features, r):
    """The boxes around the features (their point, grown by BAND_MARGIN r plus their extent),
    or None if there are none."""
    if not features:
        return None
    d = np.array([BAND_MARGIN * r + f["extent"] for f in features])
    x = np.array([f["x"] for f in features])
    y = np.array([f["y"] for f in features])
    return shapely.union_all(shapely.box(x - d, y - d, x + d, y + d))


def _treat(sea, r, kind, mitre, box, size_at, tree, protected, members, coastlines,
           window=None, hairline=False, regrow=REGROW):
    """One opening (``kind="water"``) or closing (``"land"``) of radius r, applied where allowed;
    ``window``: only features inside it (a polygon; None: everywhere); ``hairline``: one of
    the HAIRLINE_RADII, where necks are not looked for (the radii above find them).

    A feature that reaches the window's edge may run on beyond it (a water wedge 0-53 m wide
    and 8 km long of GSHHS l, lon -87.5, lat 76.6, sized between two radius bands, was in
    neither band's window whole, and left 135 slivers): where such a part could go at this
    radius (the size on what the window holds of it is at least 2 r), the treatment is done
    again in boxes around it, grown by BAND_MARGIN r and twice its extent, up to ``regrow``
    times."""
    if window is not None and window.is_empty:
        return sea, []
    whole, whole_box = sea, box
    if window is not None:
        # the window's edge is no coast: features that reach it are left to the whole sea
        sea = _overlay(shapely.intersection, sea, window, r)
        box = _overlay(shapely.intersection, box, window, r)
        if sea.is_empty:
            return whole, []
    join = {"join_style": "mitre", "mitre_limit": mitre}
    edge = _segments(shapely.boundary(sea))
    edge_tree = shapely.STRtree(edge)
    if kind == "water":
        eroded = shapely.buffer(sea, -r, **join)
        morphed = _valid(shapely.buffer(eroded, r, **join))
        changed = _overlay(shapely.difference, sea, morphed, r)
        necks = _necks(sea, eroded, r, edge_tree) if not hairline else np.empty(0, object)
    else:
        # beyond the domain edge counts as land, as for the opening: a corner of water filled
        # at the edge by the opening is then no spike of land for the closing to reopen
        morphed = _overlay(shapely.intersection,
                           _valid(shapely.buffer(shapely.buffer(sea, r, **join), -r, **join)),
                           box, r)
        changed = _overlay(shapely.difference, morphed, sea, r)
    parts = _features(changed, r)
    if kind == "water" and len(necks):
        parts = _merge(parts, necks)
    sea, box = whole, whole_box
    if not len(parts):
        return sea, []
    # smallest size on each part (its vertices and a point inside)
    rep = shapely.point_on_surface(parts)
    xy, which = shapely.get_coordinates(parts, return_index=True)
    xy = np.vstack([xy, shapely.get_coordinates(rep)])
    which = np.concatenate([which, np.arange(len(parts))])
    smallest = np.full(len(parts), np.inf)
    np.minimum.at(smallest, which, size_at(xy[:, 0], xy[:, 1]))
    # a feature as wide as its own size is one a mesh resolves
    small = 2 * r <= smallest * (1 + 1e-9)
    again = None
    if window is not None:
        cut = shapely.dwithin(parts, window.boundary, NOISE * r)
        if regrow and (cut & small).any():
            again = _grown(parts[cut & small], r)
        small &= ~cut
    parts, rep, smallest = parts[small], rep[small], smallest[small]
    # Every point an opening or closing of radius r changes lies within mitre x r of the old
    # coast, so a part holds at most about that times its perimeter: a larger one is a buffer
    # that lost a polygon (GEOS, on the demo at r = 56 m: the Gulf of Corinth, 1,358 km^2, and
    # the Saronic Gulf went as "features"). Refused, and reported.
    bogus = shapely.area(parts) > mitre * r * shapely.length(parts)
    out = [{"kind": "buffer_error", "x": p.x, "y": p.y, "area": part.area, "extent": 0.0,
            "size": float(s), "radius": r, "removed": False, "names": []}
           for part, p, s in zip(parts[bogus], rep[bogus], smallest[bogus])]
    parts, rep, smallest = parts[~bogus], rep[~bogus], smallest[~bogus]
    sea, out = _apply(sea, r, kind, mitre, box, parts, rep, smallest, tree, protected, members,
                      coastlines, edge_tree, out)
    if again is not None:
        sea, more = _treat(sea, r, kind, mitre, box, size_at, tree, protected, members,
                           coastlines, window=again, hairline=hairline, regrow=regrow - 1)
        out += more
    return sea, out


def _grown(parts, r):
    """Boxes around ``parts``, grown by BAND_MARGIN r and twice the larger side of their
    bounds, as one polygon."""
    bounds = shapely.bounds(parts)
    lo, hi = bounds[:, :2], bounds[:, 2:]
    d = BAND_MARGIN * r + 2 * (hi - lo).max(axis=1, keepdims=True)
    lo, hi = lo - d, hi + d
    return shapely.union_all(shapely.box(lo[:, 0], lo[:, 1], hi[:, 0], hi[:, 1]))


def _apply(sea, r, kind, mitre, box, parts, rep, smallest, tree, protected, members,
           coastlines, edge_tree, out):
    """Remove the parts that are features (not a strait's water, not a neck of land, not thin
    land of a set member: ``members`` is the set of their positions and the smallest width
    kept) from the sea; returns the sea and ``out`` with a record of each."""
    accept = []
    for part, p, s, (on_coast, ring_xy), touched in zip(
            parts, rep, smallest, _old_coast(parts, edge_tree, r), _touched(parts, tree, r)):
        if kind == "water" and _is_strait(touched, s, protected):
            continue
        cuts = _runs(~on_coast)
        # a neck of land is cut twice: removing it would open a channel through the land
        neck = kind == "land" and cuts >= 2
        extent = _extent(ring_xy, on_coast, p)
        width = part.area / extent if extent > 0 else 0.0
        member = (kind == "land" and not neck and bool(touched & members[0])
                  and extent > THIN_EXTENT * r and width >= members[1])
        names = sorted(coastlines.ids[k] for k in touched) if coastlines is not None else []
        record = {"kind": "neck" if neck else "member_land" if member else kind, "x": p.x,
                  "y": p.y, "area": part.area, "extent": extent, "size": float(s), "radius": r,
                  "removed": not (neck or member), "names": names}
        if member:
            tips, widths = _thin_land(part, sea, ring_xy[on_coast], members[1], mitre, r)
            accept += tips
            record.update(width=width, points=ring_xy[on_coast], widths=widths,
                          tips_removed=len(tips))
        out.append(record)
        if record["removed"]:
            accept.append(part)
    if not accept:
        return sea, out
    # The buffers simplify their input by 1% of r, so a part's edge along the old coast is up
    # to that far off it. Hence each part is first opened by NOISE * r, which takes off the
    # strips of that rounding it drags along (one ran 1.4 km along the demo's domain edge and
    # moved it), with mitres that keep its sharpest tips (those are what it cuts off); then
    # grown by as much, so that no needle of sea is left between its edge and the old coast
    # (one of 0.8 m by 300 m was, at a corner cut at the domain edge).
    sharp = {"join_style": "mitre", "mitre_limit": 100.0}
    gone = shapely.buffer(shapely.buffer(shapely.buffer(np.array(accept, dtype=object),
                                                        -NOISE * r, **sharp), NOISE * r, **sharp),
                          NOISE * r, quad_segs=2)
    gone = shapely.union_all(gone)
    sea = (_overlay(shapely.difference, sea, gone, r) if kind == "water"
           else _overlay(shapely.intersection, _overlay(shapely.union, sea, gone, r), box, r))
    # overlay leaves zero-area scraps where the part's edges ran along the sea's
    sea = shapely.MultiPolygon([p for p in shapely.get_parts(sea)
                                if isinstance(p, shapely.Polygon) and p.area > 0])
    return (sea.geoms[0] if len(sea.geoms) == 1 else sea), out


def _thin_land(part, sea, coast_xy, floor, mitre, r):
    """For thin land of a set member that is kept: its tips narrower than ``floor`` (to remove:
    a tapering tip left a bevel 0.14 m wide under a size of 5 m, and a sliver, on the thin
    islands of GSHHS i Sunda), and the local width of the land at its coast points, from
    ``floor`` up to 2 r (the land within ``floor`` of a point is wider than 2 rho where an
    opening of radius rho keeps it). Mitred openings, as for the features: they give back every
    corner up to the mitre limit. Returns ``(tips, widths)``."""
    x0, y0, x1, y1 = part.bounds
    m = 2 * r + floor
    land = _valid(shapely.difference(shapely.box(x0 - m, y0 - m, x1 + m, y1 + m), sea))
    join = {"join_style": "mitre", "mitre_limit": mitre}

    def opened(rho):
        return _valid(shapely.buffer(shapely.buffer(land, -rho, **join), rho, **join))

    wide = opened(floor / 2)
    tips = []
    for piece in shapely.get_parts(_overlay(shapely.difference, land, wide, r)):
        # a tip meets the wider land once (a neck twice: removing it would cut the land)
        if piece.area > math.pi * (NOISE * floor) ** 2 and shapely.intersects(
                piece, part) and len(shapely.get_parts(
                shapely.intersection(piece.boundary, wide.buffer(NOISE * floor)))) <= 1:
            tips.append(piece)
    points = shapely.points(coast_xy)
    widths = np.full(len(coast_xy), float(floor))
    rho = floor / 2 * RADIUS_STEP
    while rho < r:
        kept = opened(rho)
        if kept.is_empty:
            break
        widths[shapely.dwithin(kept, points, floor)] = 2 * rho
        rho *= RADIUS_STEP
    return tips, widths


def _necks(sea, eroded, r, edge_tree) -> np.ndarray:
    """Necks of water narrower than 2 r: the parts that the opening with round joins removes
    and that are cut in two or more places. A mitred opening gives back a neck whose two sides
    are wedges pointing at it (each wedge's tip regrows with its mitre: the mouth of a bay of
    GSHHS i at lon 26.54, lat 39.01, 290 m wide under a size of 1.5 km); round joins regrow
    no tip, but cut every corner, so only what they cut twice is taken."""
    rounded = _valid(shapely.buffer(eroded, r, quad_segs=NECK_QUAD_SEGS))
    parts = _features(_overlay(shapely.difference, sea, rounded, r), r)
    # a neck holds both wedges' rounded tips; most cut corners are obtuse, far smaller
    parts = parts[shapely.area(parts) > NECK_AREA * r ** 2]
    return parts[_cut_runs(parts, edge_tree, r) >= 2]


def _merge(parts, more) -> np.ndarray:
    """``parts`` and ``more``, each of ``more`` that overlaps some of ``parts`` merged with them."""
    tree = shapely.STRtree(parts)
    a, b = tree.query(more, predicate="intersects")
    if not len(a):
        return np.concatenate([parts, more])
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n, m = len(parts), len(more)
    graph = coo_matrix((np.ones(len(a)), (b, n + a)), shape=(n + m, n + m))
    _, label = connected_components(graph, directed=False)
    every = np.concatenate([parts, more])
    return np.array([shapely.union_all(every[label == k]) for k in np.unique(label)],
                    dtype=object)


def _valid(polygons):
    """A buffer's output made valid: mitred buffers can cross themselves (one did on GSHHS c
    Indonesia at r = 6.3 km)."""
    if shapely.is_valid(polygons):
        return polygons
    return shapely.union_all([p for p in shapely.get_parts(shapely.make_valid(polygons))
                              if isinstance(p, shapely.Polygon)])


def _overlay(op, a, b, r):
    """``op(a, b)``, snapped to a grid of 1e-6 r where floating-point noding fails: GEOS can
    raise a TopologyException on a buffer's output against its input, whose edges nearly
    coincide (GSHHS c, Indonesia)."""
    try:
        return op(a, b)
    except shapely.errors.GEOSException:
        grid = 1e-6 * r
        return op(shapely.set_precision(a, grid), shapely.set_precision(b, grid), grid_size=grid)


def _features(changed, r) -> np.ndarray:
    """The parts of an opening's or closing's change that are features, not scraps of the
    buffer's rounding along the coast (thinner than 2 NOISE r: GEOS simplifies a buffer's input
    by 0.01 r, and a removed part is grown by NOISE r)."""
    parts = shapely.get_parts(changed)
    # a feature holds a disc of radius NOISE r: a cheap first sieve
    parts = parts[shapely.area(parts) > math.pi * (NOISE * r) ** 2]
    # Each part opened by NOISE * r and split again: a strip of rounding can hang on a
    # feature (one 40 km long on a fjord of GSHHS l at lon -87.5, lat 76.6, r = 2 km, whose mean
    # thickness it made look like a scrap's, and the fjord was kept)
    sharp = {"join_style": "mitre", "mitre_limit": 100.0}
    opened = shapely.buffer(shapely.buffer(parts, -NOISE * r, **sharp), NOISE * r, **sharp)
    parts = shapely.get_parts(opened)
    return parts[shapely.area(parts) > math.pi * (NOISE * r) ** 2]


def _touched(parts, tree, r) -> list[set]:
    """The coastlines (positions in the tree) within NOISE r of each part, in one query."""
    if tree is None:
        return [set() for _ in parts]
    part, line = tree.query(parts, predicate="dwithin", distance=NOISE * r)
    out = [set() for _ in parts]
    for a, b in zip(part.tolist(), line.tolist()):
        out[a].add(b)
    return out


def _is_strait(touched: set, size: float, protected) -> bool:
    """Whether water touching these coastlines lies between the two sides of a refined strait
    (or between two different coastlines of a refined group)."""
    return any((touched & a) and (touched & b) and len(touched & (a | b)) >= 2
               and size <= STRAIT_SLACK * size_min for a, b, size_min in protected)


def _ring_samples(parts, edge_tree, r, step):
    """The exterior ring of every part sampled every ``step`` (its closing point left out):
    ``(xy, which, d)``, the samples, the part of each and its distance to the sea's boundary
    before the change (NaN where the tree holds nothing), in one query."""
    rings = shapely.segmentize(shapely.get_exterior_ring(parts), step)
    xy, which = shapely.get_coordinates(rings, return_index=True)
    last = np.r_[which[1:] != which[:-1], True]
    xy, which = xy[~last], which[~last]
    (hit, _), d = edge_tree.query_nearest(shapely.points(xy), return_distance=True,
                                          all_matches=False)
    dist = np.full(len(xy), np.nan)
    dist[hit] = d
    return xy, which, dist


def _old_coast(parts, edge_tree, r) -> list:
    """The boundary of every part sampled at r / 8, and which samples lie on the sea's boundary
    before the change (the old coast; the others are on the cut lines, the new coast): a list
    of ``(on_coast, xy)``, in one query."""
    if not len(parts):
        return []
    xy, which, dist = _ring_samples(parts, edge_tree, r, r / 8)
    on = dist <= NOISE * r / 2
    cut = np.cumsum(np.bincount(which, minlength=len(parts)))[:-1]
    return list(zip(np.split(on, cut), np.split(xy, cut)))


def _cut_runs(parts, edge_tree, r) -> np.ndarray:
    """:func:`_runs` of the cut lines (not the old coast) of every part, in one query (one
    query per part took 36 of 119 s on GSHHS i Indonesia, 115,722 corners cut by the round
    opening)."""
    if not len(parts):
        return np.zeros(0, np.int64)
    xy, which, dist = _ring_samples(parts, edge_tree, r, r / 4)
    cut = dist > NOISE * r / 2
    # the point before each one along its ring (the last for the first)
    start = np.flatnonzero(np.r_[True, which[1:] != which[:-1]])
    end = np.r_[start[1:], len(xy)] - 1
    prev = np.arange(len(xy)) - 1
    prev[start] = end
    starts = cut & ~cut[prev]
    runs = np.bincount(which[starts], minlength=len(parts))
    whole = np.bincount(which, weights=cut, minlength=len(parts)) == np.bincount(
        which, minlength=len(parts))
    return np.where(whole & (runs == 0), 1, runs)


def _runs(flags: np.ndarray) -> int:
    """Number of runs of True in a closed (cyclic) sequence."""
    if flags.all():
        return 1 if len(flags) else 0
    return int((flags & ~np.roll(flags, 1)).sum())


def _extent(xy, on_coast, rep) -> float:
    """How far the coast moves where a part goes: the largest distance from its old coast to its
    cut lines; for a part removed whole (an island, a lake), from its coast to a point in it
    (CRS units)."""
    old = xy[on_coast]
    if not len(old):
        return 0.0
    from scipy.spatial import cKDTree

    new = xy[~on_coast] if (~on_coast).any() else shapely.get_coordinates(rep)
    # (a kd-tree, not the n x m distances: a part 258 km long at r / 8 has thousands a side)
    return float(cKDTree(new).query(old)[0].max())


def strait_sides(config, inputs) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The pairs of coastline sets whose water :func:`remove_thin_features` must keep, with the
    field's size_min: port and starboard of every strait field, and the set of every group
    field with itself.

    Parameters
    ----------
    config : rasterfield.config.Config
    inputs : rasterfield.inputs.Inputs
        Its ``sets`` map a set name to coastline positions.
    """
    from rasterfield import criteria

    return [(np.asarray(a), np.asarray(b), f.size_min) for f in config.fields
            if criteria.of(f).is_width for a, b in criteria.of(f).shores(f, inputs.sets)]


def coast_moved(before, after, removed, size_at, spacing: float, cut=None) -> dict:
    """How far the coast moved between two versions, outside removed features: the Hausdorff
    distance between the two coasts, relative to the local size.

    Parameters
    ----------
    before, after : shapely geometry
        The coast as read and the coast meshed (lines, CRS units).
    removed : shapely geometry or None
        The removed features (polygons): points of the coast as read within them are left out.
    size_at : callable
        ``size_at(x, y) -> ndarray``, the size field (CRS units).
    spacing : float
        Both coasts are sampled at least this finely (CRS units).
    cut : shapely geometry, optional
        The coast after the features were removed, before coarsening (lines): where a feature
        went, the meshed coast follows its cut line, which is no coast as read; each point of
        the meshed coast is measured to the nearer of the two. Without it, points of the
        meshed coast within ``removed`` are left out.

    Returns
    -------
    dict
        ``max_relative`` (the largest distance over the local size at that point), ``max`` (the
        largest distance, CRS units), ``x``, ``y`` (where the relative one is), ``points`` (how
        many were compared).
    """
    worst = {"max_relative": 0.0, "max": 0.0, "x": None, "y": None, "points": 0}
    for a, b, extra in ((before, after, None), (after, before, cut)):
        xy = shapely.get_coordinates(shapely.segmentize(a, spacing))
        pts = shapely.points(xy)
        if removed is not None and not removed.is_empty and (a is before or cut is None):
            # an index over the removed parts: one dwithin against the whole multipolygon per
            # point took 3.8 s on the demo
            hit, _ = shapely.STRtree(shapely.get_parts(removed)).query(
                pts, predicate="dwithin", distance=1e-6 * spacing)
            keep = np.ones(len(pts), bool)
            keep[hit] = False
            xy, pts = xy[keep], pts[keep]
        if not len(xy):
            continue
        segments = _segments(b)
        if extra is not None and not extra.is_empty:
            segments = np.concatenate([segments, _segments(extra)])
        tree = shapely.STRtree(segments)
        _, d = tree.query_nearest(pts, return_distance=True, all_matches=False)
        rel = d / size_at(xy[:, 0], xy[:, 1])
        k = int(np.argmax(rel))
        worst["points"] += len(xy)
        worst["max"] = max(worst["max"], float(d.max()))
        if rel[k] >= worst["max_relative"]:
            worst.update(max_relative=float(rel[k]), x=float(xy[k, 0]), y=float(xy[k, 1]))
    return worst


def _segments(lines) -> np.ndarray:
    """Every straight segment of a (multi)line geometry, as shapely LineStrings."""
    xy, part = shapely.get_coordinates(shapely.get_parts(lines), return_index=True)
    same = part[:-1] == part[1:]
    return shapely.linestrings(np.stack([xy[:-1][same], xy[1:][same]], axis=1))


def _workers(n: int) -> int:
    """Threads for a kd-tree query of ``n`` points: every core from 20,000 on, else one (the
    threads' start costs more than a small query: the cut search of tuned Aegean at N = 20
    asks 739 of them: 1.08 s with threads, 0.26 s without)."""
    return -1 if n >= 20_000 else 1


class LandCaps:
    """Size caps around the thin land of set members that :func:`remove_thin_features` kept
    (its ``"member_land"`` records): the size is at most w + CAP_GRADE d, d the distance to a
    coast point of the kept land and w the land's local width there, so that the mesh resolves
    the land it keeps. The points are taken in classes of widths RADIUS_STEP apart, each capped
    at its narrowest width (gmsh: one Distance and one Threshold field per class,
    :func:`rasterfield.gmsh_driver.mesh_sea`)."""

    def __init__(self, found):
        kept = [f for f in found if f["kind"] == "member_land"]
        points = np.vstack([f["points"] for f in kept]) if kept else np.empty((0, 2))
        widths = np.concatenate([f["widths"] for f in kept]) if kept else np.empty(0)
        # a point found at several radii keeps its narrowest width
        points, inverse = np.unique(points, axis=0, return_inverse=True)
        narrowest = np.full(len(points), np.inf)
        np.minimum.at(narrowest, inverse.ravel(), widths)
        group = np.floor(np.log(narrowest) / math.log(RADIUS_STEP)).astype(np.int64)
        self.widths = [float(narrowest[group == g].min()) for g in np.unique(group)]
        self.points = [points[group == g] for g in np.unique(group)]
        self._trees = None

    def __bool__(self) -> bool:
        return bool(self.widths)

    def at(self, x, y, below=None) -> np.ndarray:
        """The cap at points (arrays of equal shape; inf where there is none). With ``below``
        (the size there, same shape) the cap is computed only where it can be smaller: within
        (below - narrowest width) / CAP_GRADE of a point of the kept land, found by one bounded
        query per octave of that reach (the mesh report's 270,000 edges of tuned Indonesia
        asked all classes at every edge: 6.4 s); inf elsewhere."""
        from scipy.spatial import cKDTree

        if self._trees is None:
            self._trees = [cKDTree(p) for p in self.points]
            self._any = cKDTree(np.vstack(self.points))
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        xy = np.column_stack([x.ravel(), y.ravel()])
        cap = np.full(len(xy), np.inf)
        todo = np.arange(len(xy))
        if below is not None:
            reach = (np.ravel(np.broadcast_to(below, x.shape)) - min(self.widths)) / CAP_GRADE
            octave = np.floor(np.log2(np.maximum(reach, 1e-300)))
            near = np.zeros(len(xy), bool)
            for o in np.unique(octave[reach > 0]):
                sel = np.flatnonzero((octave == o) & (reach > 0))
                d = self._any.query(xy[sel], distance_upper_bound=2.0 ** (o + 1),
                                    workers=_workers(len(sel)))[0]
                near[sel[d < reach[sel]]] = True
            todo = np.flatnonzero(near)
        for w, tree in zip(self.widths, self._trees):
            cap[todo] = np.minimum(cap[todo], w + CAP_GRADE * tree.query(
                xy[todo], workers=_workers(len(todo)))[0])
        return cap.reshape(x.shape)

    def capped(self, size_at):
        """``size_at`` with the caps applied (itself when there are none)."""
        if not self:
            return size_at

        def at(x, y):
            s = np.asarray(size_at(x, y), float)
            return np.minimum(s, self.at(x, y, s))
        return at

    def summary(self) -> list[dict]:
        """JSON-ready: width and points of each class."""
        return [{"width": w, "points": len(p)} for w, p in zip(self.widths, self.points)]
