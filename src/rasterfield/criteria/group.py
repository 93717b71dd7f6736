"""Local island group: w = d1 + d2, the distance to the nearest coastline of the group plus the
distance to the nearest *different* coastline of the group (Eq. 18); f = w / n with the cut-off
of Sec. 3.5. Needs two coastlines of the group in reach of the grid."""

from __future__ import annotations

import numpy as np
import shapely

from rasterfield._validate import ConfigError
from rasterfield.criteria import Criterion, Key
from rasterfield.criteria._cutoff import exact_width, nearest_outside, width_criterion


def group_width(d1, d2) -> np.ndarray:
    """w = d1 + d2 (Eq. 18), nearest plus nearest *different* coastline, in place in ``d1``."""
    d1 += d2
    return d1


class Group(Criterion):
    name = "group"
    is_width = True
    whole_coastlines = True  # pieces of one coastline would be "different" coastlines
    keys = {"set": Key("set", required=True, doc="the coastlines of the group"),
            "n": Key("number", required=True, positive=True, doc="elements across")}

    def reach(self, fc):
        return fc.params["n"] * fc.f_max

    def validate(self, fc, sets, ids):
        k = sets[fc.params["set"]].size
        if k < 2:
            raise ConfigError(f"field {fc.name!r}: set {fc.params['set']!r} has {k} coastline in "
                              "reach of the grid; a group needs two distinct coastlines")

    def lipschitz(self, fc):
        return 2.0 / fc.params["n"]  # f = (d1 + d2) / n

    def raster(self, fc, work):
        from rasterfield import distance

        labels, shared_index, shared_label = work.labels(fc.params["set"])
        d1, d2, info = distance.nearest_distinct(labels, work.grid, shared_index, shared_label)
        del labels
        d_all = work.distance()
        outside = nearest_outside(d_all, d1)
        w = group_width(d1, d2)
        del d2
        return work.crop(width_criterion(w, fc.params["n"], fc.f_max, outside, d_all)), info

    def exact_plan(self, fc, ev):
        group = ev.positions(fc, fc.params["set"])
        plan = {"near": ev.index(group), "other": ev.index(ev.complement(fc, group))}
        if ev.reduce:
            plan.update(_colour_trees(ev, group, ev.reach(fc)))
        return plan

    def exact(self, fc, ev, plan, p):
        reach = ev.reach(fc)
        w_max = fc.params["n"] * fc.f_max
        d_other = plan["other"].nearest(p, reach)[0]
        d_near, l1, _ = plan["near"].nearest(p, reach)
        # elsewhere the cut-off gives f_max whatever the second coastline is
        need = np.flatnonzero((d_near <= d_other) & (d_near <= w_max))
        d2 = np.full(len(p), np.inf)
        if ev.reduce:
            colour = plan["colour_of"][l1[need]]
            for c, index in enumerate(plan["colour_trees"]):
                mine = need[colour == c]
                if index is not None and mine.size:
                    d2[mine] = index.nearest(p[mine], reach)[0]
        else:
            d2[need] = plan["near"].nearest(p[need], reach, exclude=l1[need])[0]
        return exact_width(fc, ev, p, d_near + d2, d_near, d_other)

    def shores(self, fc, sets):
        return [(sets[fc.params["set"]], sets[fc.params["set"]])]

    def sides(self, fc, coastlines, sets, point):
        members = np.asarray(sets[fc.params["set"]])
        near = np.argsort(shapely.distance(point, coastlines.lines[members]))[:2]
        return list(coastlines.lines[members[near]]), [members[near[:1]], members[near[1:]]]


def _colour_trees(ev, group, reach) -> dict:
    """Colour the group so that coastlines within ``reach`` of each other differ, and build for
    each colour the tree of the neighbours of its coastlines (the paper's lists): a point whose
    nearest coastline has colour c searches that tree only (see :mod:`rasterfield.exact`)."""
    from rasterfield._colouring import greedy_colouring

    lines = ev.coastlines.lines[group]
    i, j = shapely.STRtree(lines).query(lines, predicate="dwithin", distance=reach)
    edges = np.unique(np.sort(np.column_stack([i, j])[i != j], axis=1), axis=0)
    colour = greedy_colouring(len(group), edges.reshape(-1, 2))
    colour_of = np.full(len(ev.coastlines), -1, np.int64)
    colour_of[group] = colour
    trees = []
    for c in range(int(colour.max()) + 1):
        mine = colour[edges] == c  # (e, 2): which end of each edge has colour c
        neighbours = np.concatenate([edges[mine[:, 0], 1], edges[mine[:, 1], 0]])
        trees.append(ev.index(group[neighbours]) if neighbours.size else None)
    return {"colour_of": colour_of, "colour_trees": trees,
            "info": {"colours": len(trees), "pairs_within_reach": len(edges),
                     "pairs": len(group) * (len(group) - 1) // 2}}
