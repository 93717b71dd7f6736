"""Gravity-wave criterion (Sec. 2.2, Eq. 2): f = (lambda_min / n) sqrt(h_ref / H) as printed, or
``variant = "physical"``: (lambda_min / n) sqrt(H / h_ref), a wave length growing as sqrt(g H).
From the DEM of ``[bathymetry]``; the raster is its own reference (no exact side)."""

from __future__ import annotations

from rasterfield.criteria import Criterion, Key


class Wavelength(Criterion):
    name = "wavelength"
    needs = "bathymetry"
    keys = {"lambda_min": Key("number", required=True, positive=True,
                              doc="shortest wave length resolved"),
            "n": Key("number", required=True, positive=True, doc="elements per wave length"),
            "h_ref": Key("number", required=True, positive=True, doc="reference depth"),
            "variant": Key("string", default="paper", choices=("paper", "physical"),
                           doc="'paper' (Eq. 2 as printed) or 'physical' (sqrt(g H))"),
            "min_depth": Key("number", positive=True,
                             doc="depth floor for Eq. 2 (H -> 0 at the coast)")}

    def raster(self, fc, work):
        from rasterfield.bathymetry import wavelength_criterion

        depth, report = work.depth()
        p = fc.params
        floor = {} if p["min_depth"] is None else {"min_depth": p["min_depth"]}
        f = wavelength_criterion(depth, p["lambda_min"], p["n"], p["h_ref"],
                                 variant=p["variant"], **floor)
        return f, {"depth": report}
