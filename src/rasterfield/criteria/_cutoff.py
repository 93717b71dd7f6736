"""The paper's cut-off rules (Sec. 3.5), shared by every width criterion, raster and exact.

All functions work in place on their first argument where they can (it is returned), because at
fine resolution every extra float32 grid costs 4 B/cell.
"""

from __future__ import annotations

import numpy as np


def cut_off(f, outside, d_all, w_max, f_max) -> np.ndarray:
    """Sec. 3.5 step 2: f = f_max where the nearest coastline of the whole collection is not in
    the field's sets (``outside``) or is farther than ``w_max = n f_max`` (Eq. 19). In place.
    ``w_max`` may be an array (a cut-off in projected units on a stereographic grid).
    """
    f[outside | (d_all > w_max)] = f_max
    return f


def nearest_outside(d_all, *d_sets) -> np.ndarray:
    """Cells whose nearest coastline of the whole collection is in none of the sets.

    ``d_all`` and every ``d_set`` come from the same sources and the same exact transform, so a
    cell whose nearest coastline is in a set has ``d_all == d_set`` to the last bit.
    """
    outside = d_all < d_sets[0]
    for d in d_sets[1:]:
        outside &= d_all < d
    return outside


def width_criterion(w, n, f_max, outside, d_all) -> np.ndarray:
    """f1 = w / n (Eq. 13) with the cut-off of Sec. 3.5, clipped at f_max, in place in ``w``.

    Clipped because the ramp saturates there anyway, and then only distances below w_max can
    change f: the windows of :func:`rasterfield.inputs.plan_windows` rely on it.
    """
    w /= np.float32(n)
    np.minimum(w, np.float32(f_max), out=w)
    return cut_off(w, outside, d_all, n * f_max, f_max)


def exact_width(fc, ev, p, w, d_near, d_other) -> dict:
    """The exact width criterion from its pieces (grid CRS units): f = w / (n k) with the
    cut-off of Sec. 3.5 on the projected distances (w_max k)."""
    d_all = np.minimum(d_near, d_other)
    k = ev.scale(p)
    n = fc.params["n"]
    f = cut_off(w / (n * k), d_other < d_near, d_all, n * fc.f_max * k, fc.f_max)
    return {"criterion": np.minimum(f, fc.f_max), "width": w, "d_near": d_near,
            "d_other": d_other, "d_all": d_all}
