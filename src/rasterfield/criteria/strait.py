"""Strait: w = d_P + d_S, the distances to the port-side and the starboard-side sets (Eq. 12), or
with ``width = "alternative"`` w = |u~ - v~|, the distance between the two nearest points
themselves (Eq. 14-16); f1 = w / n (Eq. 13) with the cut-off of Sec. 3.5. P and S must be
disjoint (Eq. 11)."""

from __future__ import annotations

import numpy as np
import shapely

from rasterfield._validate import ConfigError
from rasterfield.criteria import Criterion, Key
from rasterfield.criteria._cutoff import exact_width, nearest_outside, width_criterion


def strait_width(d_port, d_starboard) -> np.ndarray:
    """w = d_P + d_S (Eq. 12), in place in ``d_port``."""
    d_port += d_starboard
    return d_port


def alternative_width(index_port, index_starboard, shape, resolution) -> np.ndarray:
    """w = |u~ - v~| (Eq. 14): the distance between the nearest port and starboard points
    themselves (cell centres, from the feature transforms' flat indices). float32, CRS units."""
    nx = shape[1]
    w = np.empty(shape, np.float32)
    for r in range(0, shape[0], 512):
        # row blocks keep the int64 temporaries small
        a = index_port[r:r + 512].astype(np.int64)
        b = index_starboard[r:r + 512].astype(np.int64)
        dy, dx = a // nx - b // nx, a % nx - b % nx
        w[r:r + 512] = np.hypot(dy, dx) * resolution
        w[r:r + 512][(a < 0) | (b < 0)] = np.inf
    return w


class Strait(Criterion):
    name = "strait"
    is_width = True
    keys = {"port": Key("set", required=True, doc="the coastlines on one side"),
            "starboard": Key("set", required=True, doc="the coastlines on the other side"),
            "n": Key("number", required=True, positive=True, doc="elements across"),
            "width": Key("string", default="sum", choices=("sum", "alternative"),
                         doc="'sum' (Eq. 12) or 'alternative' (Eq. 14)")}

    def reach(self, fc):
        # the alternative width |u - v| can stay below w_max with the farther set up to
        # 2 w_max away
        w_max = fc.params["n"] * fc.f_max
        return 2 * w_max if fc.params["width"] == "alternative" else w_max

    def validate(self, fc, sets, ids):
        port, starboard = sets[fc.params["port"]], sets[fc.params["starboard"]]
        common = np.intersect1d(port, starboard)
        if common.size:
            names = [ids[k] for k in common[:5]]
            raise ConfigError(f"field {fc.name!r}: coastline(s) {names} are in both the port set "
                              f"{fc.params['port']!r} and the starboard set "
                              f"{fc.params['starboard']!r}; the sets must be disjoint (Eq. 11)")

    def lipschitz(self, fc):
        # f = (d_P + d_S) / n; the alternative width |u - v| has no such bound: the nearest
        # point jumps across the medial axis of each set
        return None if fc.params["width"] == "alternative" else 2.0 / fc.params["n"]

    def raster(self, fc, work):
        from rasterfield import distance
        from rasterfield.grid import apply_scale

        port_mask = work.mask(fc.params["port"])
        starboard_mask = work.mask(fc.params["starboard"])
        grid = work.grid
        if fc.params["width"] == "alternative":
            d_p, i_p = distance.nearest_point(port_mask, grid)
            d_s, i_s = distance.nearest_point(starboard_mask, grid)
            w = apply_scale(alternative_width(i_p, i_s, grid.shape, grid.resolution), grid, -1)
            del i_p, i_s
        else:
            d_p = distance.distance(port_mask, grid)
            d_s = distance.distance(starboard_mask, grid)
            w = None
        del port_mask, starboard_mask
        d_all = work.distance()
        outside = nearest_outside(d_all, d_p, d_s)
        if w is None:
            w = strait_width(d_p, d_s)
        del d_s
        return work.crop(width_criterion(w, fc.params["n"], fc.f_max, outside, d_all)), {}

    def exact_plan(self, fc, ev):
        port = ev.positions(fc, fc.params["port"])
        starboard = ev.positions(fc, fc.params["starboard"])
        return {"port": ev.index(port), "starboard": ev.index(starboard),
                "other": ev.index(ev.complement(fc, np.union1d(port, starboard)))}

    def exact(self, fc, ev, plan, p):
        reach = ev.reach(fc)
        d_other = plan["other"].nearest(p, reach)[0]
        # the alternative width |u - v| can stay below w_max while the farther set is up to
        # w_max + d_near away
        far = 2 * reach if fc.params["width"] == "alternative" else reach
        d_p, _, u = plan["port"].nearest(p, far)
        d_s, _, v = plan["starboard"].nearest(p, far)
        d_near = np.minimum(d_p, d_s)
        w = d_p + d_s if fc.params["width"] == "sum" else np.hypot(*(u - v).T)
        w[np.isnan(w)] = np.inf
        return exact_width(fc, ev, p, w, d_near, d_other)

    def shores(self, fc, sets):
        return [(sets[fc.params["port"]], sets[fc.params["starboard"]])]

    def sides(self, fc, coastlines, sets, point):
        members = [np.asarray(sets[fc.params["port"]]), np.asarray(sets[fc.params["starboard"]])]
        return ([shapely.union_all(coastlines.lines[m]) for m in members], members)

