"""Bathymetry slope criterion (Sec. 2.2, Eq. 1): f = 1 / sqrt(lambda_max) of the Hessian of
H / h_ref, from the DEM of ``[bathymetry]``. The raster is its own reference (no exact side)."""

from __future__ import annotations

from rasterfield.criteria import Criterion, Key


class Hessian(Criterion):
    name = "hessian"
    needs = "bathymetry"
    keys = {"h_ref": Key("number", required=True, positive=True, doc="reference depth"),
            "sigma": Key("number", default=0.0, minimum=0.0,
                         doc="Gaussian smoothing (CRS units) before differencing")}

    def raster(self, fc, work):
        from rasterfield.bathymetry import hessian_criterion
        from rasterfield.grid import apply_scale

        depth, report = work.depth()
        # second differences over projected cells: a projected length, made true like distances
        f = hessian_criterion(depth, work.out.resolution, fc.params["h_ref"],
                              sigma=fc.params["sigma"])
        return apply_scale(f, work.out, -1), {"depth": report}
