"""Proximity: f0 = d(x), the distance to the nearest coastline of the whole collection or of one
set (Eq. 8). Its reach is f_max: beyond it the ramp saturates."""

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
        # no copy of the shared distance grid: neither the ramp nor the writers change f
        return work.crop(proximity(work.distance(fc.params["set"]))), {}

    def exact_plan(self, fc, ev):
        return {"near": ev.index(ev.positions(fc, fc.params["set"]))}

    def exact(self, fc, ev, plan, p):
        d = plan["near"].nearest(p, ev.reach(fc))[0]
        return {"criterion": np.minimum(d / ev.scale(p), fc.f_max)}
