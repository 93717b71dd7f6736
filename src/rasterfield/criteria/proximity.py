"""Proximity: f0 = d(x), the distance to the nearest coastline of the whole collection or of one
set (Eq. 8). Its reach is f_max: beyond it the ramp saturates, and f is clipped there."""

from __future__ import annotations

import numpy as np

from rasterfield.criteria import Criterion, Key


def proximity(d: np.ndarray) -> np.ndarray:
    """f0 = d, the distance to the nearest coastline (Eq. 8)."""
    return d


class Proximity(Criterion):
    name = "proximity"
    keys = {"set": Key("set", doc="the set to measure to (default: every coastline)")}

    def reach(self, fc):
        return fc.f_max

    def lipschitz(self, fc):
        return 1.0

    def raster(self, fc, work):
        # crop() copies, so the shared distance to all coastlines is not changed; f saturates
        # at f_max, which the windows rely on (nothing beyond f_max of the set can change it)
        f = work.crop(proximity(work.distance(fc.params["set"])))
        return np.minimum(f, np.float32(fc.f_max), out=f), {}

    def exact_plan(self, fc, ev):
        return {"near": ev.index(ev.positions(fc, fc.params["set"]))}

    def exact(self, fc, ev, plan, p):
        d = plan["near"].nearest(p, ev.reach(fc))[0]
        return {"criterion": np.minimum(d / ev.scale(p), fc.f_max)}
