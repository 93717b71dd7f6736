"""Raster against exact: how far the raster size field is from the exact one, in numbers.

The raster side is what a mesher sees: the criteria and size grids of
:func:`rasterfield.pipeline.size_grid`, interpolated bilinearly at the sample points (gmsh's
Structured field does the same). The exact side is :class:`rasterfield.exact.ExactField` at the
same points. Both are timed: raster = distance grids (rasterise + EDTs + criteria + ramps) plus the
bilinear lookup; exact = its trees plus the evaluation.

What the errors can be (pixel size h), with ``all_touched=True`` rasters:

- at cell centres (``grid_step``), a raster distance is within 0.71 h of the exact one, a width
  ``d_P + d_S`` or ``d1 + d2`` within 1.42 h, so a width criterion ``f = w / n`` within 1.42 h / n;
- between cell centres (random points), bilinear interpolation of a function of slope L adds up to
  0.71 h L: 1.42 h for a distance, 2.84 h / n for a width criterion;
- sizes: the criterion bound times the ramp's slope; the final size: the largest of the fields';
- where the cut-off of Sec. 3.5 switches (the nearest coastline of the whole collection changes
  between a set and no set, or ``d_all`` crosses ``w_max``) the two sides can decide differently
  and differ by up to ``f_max``. Errors are therefore also given away from such points: those whose
  exact ``|d_other - d_near|`` and ``|d_all - w_max|`` exceed a margin (1.5 h at cell centres, 3 h
  between them, as the interpolation stencil reaches 0.71 h farther);
- the alternative width ``|u - v|`` (Eq. 14) has no such bound: the nearest point jumps across the
  medial axis of each set, and the raster's nearest cell can sit anywhere along the coast within
  0.71 h of the nearest distance.

Criteria are compared after clipping at f_max on both sides: beyond it the ramp saturates. The
final size is that of the coastline fields only (bathymetry fields have no exact reference) and
without ``[size] gradation`` (a post-process of the raster grid), on both sides.
"""

from __future__ import annotations

import json
import math
import time
from contextlib import contextmanager

import numpy as np

from rasterfield import criteria, layout
from rasterfield.config import as_config
from rasterfield.exact import ExactField
from rasterfield.grid import bilinear, scale_factor
from rasterfield.inputs import prepare
from rasterfield.pipeline import size_grid
from rasterfield.sizefield import final_size
from rasterfield.transaction import writing

DEFAULT_POINTS = 100_000
DISTANCE_BOUND_PX = 0.5 * math.sqrt(2)  # half a cell diagonal
CUTOFF_MARGIN_PX = {"lattice": 1.5, "random": 3.0}


def sample_points(grid, points: int | None = None, grid_step: int | None = None,
                  seed: int = 0) -> tuple[np.ndarray, tuple[int, int] | None]:
    """Points (n, 2) in the grid CRS where raster and exact are compared.

    ``points=N``: N points uniform over the hull of the cell centres (where bilinear interpolation
    needs no extrapolation), from ``numpy.random.default_rng(seed)``. ``grid_step=K``: every K-th
    cell centre along both axes; the lattice shape (rows, cols) is returned as well (else None).
    With neither, ``DEFAULT_POINTS`` random points.
    """
    if points is not None and grid_step is not None:
        raise ValueError("give either points or grid_step, not both")
    if grid_step is not None:
        if int(grid_step) != grid_step or grid_step < 1:
            raise ValueError(f"grid_step must be a whole number >= 1, got {grid_step!r}")
        xs, ys = np.meshgrid(grid.x[::int(grid_step)], grid.y[::int(grid_step)])
        return np.column_stack([xs.ravel(), ys.ravel()]), xs.shape
    points = DEFAULT_POINTS if points is None else points
    if int(points) != points or points < 1:
        raise ValueError(f"points must be a whole number >= 1, got {points!r}")
    rng = np.random.default_rng(seed)
    low, high = (grid.x[0], grid.y[-1]), (grid.x[-1], grid.y[0])
    return rng.uniform(low, high, (int(points), 2)), None


def error_stats(raster: np.ndarray, exact: np.ndarray, points: np.ndarray,
                resolution: float) -> dict:
    """max / mean / 99th percentile of ``|raster - exact|`` in CRS units and in pixels, and the
    worst point; ``None`` when there are no points."""
    if not raster.size:
        return None
    err = np.abs(raster - exact)
    k = int(np.argmax(err))
    stats = {"points": int(err.size), "max": float(err[k]), "mean": float(err.mean()),
             "p99": float(np.percentile(err, 99))}
    stats.update({f"{key}_px": stats[key] / resolution for key in ("max", "mean", "p99")})
    stats["worst"] = {"x": float(points[k, 0]), "y": float(points[k, 1]),
                      "raster": float(raster[k]), "exact": float(exact[k])}
    return stats


def _bounds_px(fc, mode) -> dict:
    """Provable bounds (pixels) on |raster - exact| away from cut-off switches, or None."""
    lipschitz = criteria.of(fc).lipschitz(fc)
    if lipschitz is None:
        return {"criterion": None, "size": None}
    # a distance is within 0.71 px at cell centres; f has slope `lipschitz` in the distances
    crit = DISTANCE_BOUND_PX * lipschitz
    if mode == "random":
        crit *= 2  # bilinear interpolation of a function of slope L is off by up to 0.71 px L
    slope = (fc.size_max - fc.size_min) / (fc.f_max - fc.f_min)
    return {"criterion": crit, "size": crit * slope}


def run_compare(config, out_dir, points: int | None = None, grid_step: int | None = None,
                seed: int = 0) -> dict:
    """Compare the raster and the exact size fields of a config; write ``compare.json`` and
    ``compare.png`` into ``out_dir`` and return the report.

    Parameters
    ----------
    config : str, Path, dict or Config
        The config (see :func:`rasterfield.config.as_config`).
    out_dir : str or Path
    points : int, optional
        Number of random points (seeded by ``seed``), uniform over the cell centres' hull.
    grid_step : int, optional
        Compare at every ``grid_step``-th cell centre instead (where the raster bounds are
        tightest). Default: ``DEFAULT_POINTS`` random points.

    Returns
    -------
    dict
        The report (see ``compare.json``): per field and for the final size, the error
        statistics over all points and away from cut-off switches, the provable bound, the worst
        point; the wall time of each side and their ratio.
    """
    from rasterfield.plot import plot_compare

    config = as_config(config)
    seconds = {}
    with _timed(seconds, "prepare (shared)"):
        inputs = prepare(config)
    grid, h = inputs.grid, inputs.grid.resolution
    pts, lattice = sample_points(grid, points, grid_step, seed)
    mode = "lattice" if lattice is not None else "random"
    with _timed(seconds, "raster distance grids"):
        raster = size_grid(config, keep_fields=True, inputs=inputs)
    with _timed(seconds, "exact build"):
        ef = ExactField.from_inputs(inputs)
    with _timed(seconds, "exact evaluation"):
        exact = ef.evaluate(pts, keep_parts=True)
    compared = [r for r in raster.fields if r.config.name not in ef.excluded]
    # at cell centres the raster's values are read as they are; between them, bilinearly
    step = int(grid_step) if lattice is not None else None
    with _timed(seconds, "raster lookup"):
        looked_up = {r.config.name: _look_up(r, grid, pts, step) for r in compared}
        raster_final = _at(_compared_final(raster, compared, config), grid, pts, step)
    seconds["raster"] = seconds["raster distance grids"] + seconds["raster lookup"]
    seconds["exact"] = seconds["exact build"] + seconds["exact evaluation"]

    margin = CUTOFF_MARGIN_PX[mode]
    near_any = np.zeros(len(pts), bool)
    field_reports, errors_px = [], {}
    for r in compared:
        name = r.config.name
        near = _near_cutoff(r.config, exact["parts"][name], margin * h)
        near_any |= near
        field_reports.append(_field_report(r, looked_up[name], exact, ef, pts, near, mode, h))
        errors_px[name] = (looked_up[name]["criterion"] - exact["criteria"][name]) / h
    errors_px["final size"] = (raster_final - exact["final"]) / h
    report = {
        "config": str(config.path),
        "fingerprint": config.fingerprint(),
        "grid": grid.to_dict(),
        "halo_cells": inputs.halo,
        "sampling": {"mode": mode, "points": int(len(pts)),
                     **({"grid_step": int(grid_step), "lattice": list(lattice)} if lattice
                        else {"seed": seed}),
                     "points_outside_grid": int((~ef.inside(pts)).sum())},
        "reference": ef.bound,
        "excluded_fields": [{"name": n, "reason": "no exact counterpart (the raster is its own "
                             "reference); left out of the final size on both sides"}
                            for n in ef.excluded],
        "cutoff_margin_px": margin,
        "fields": field_reports,
        "final": _final_report(raster_final, exact["final"], pts, near_any, field_reports, grid,
                               raster.floor, config),
        "nesting": _nested_report(raster, compared, ef, len(pts), mode, config, seed),
        "seconds": seconds,
        "raster_stages_s": raster.timings.stages,
        "ratio_exact_over_raster": seconds["exact"] / seconds["raster"],
        "microseconds_per_point": {"raster": 1e6 * seconds["raster"] / len(pts),
                                   "exact": 1e6 * seconds["exact"] / len(pts)},
    }
    with writing(out_dir, owns=lambda rel: rel in layout.COMPARE_FILES) as stage:
        plot_compare(stage / layout.COMPARE_PNG, pts, errors_px, grid, inputs.coastlines,
                     lattice)
        (stage / layout.COMPARE_JSON).write_text(json.dumps(report, indent=2))
    return report


def _nested_report(raster, compared, ef, points: int, mode: str, config, seed: int) -> list:
    """Raster against exact inside the nested refinement windows, per level: at random points
    of each level's windows that no finer window holds (``points`` per level at most), the
    finest level's final size and width criteria (bilinear in the window) against the exact
    ones with the level's floor, in that level's pixels, with the bounds of the fields at that
    cell size. Empty without windows; a level whose sizes hold fields or a gradation the exact
    side leaves out reports only why it is not compared."""
    out = []
    windows = raster.windows
    if not windows:
        return out
    rng = np.random.default_rng(seed + 1)
    margin = CUTOFF_MARGIN_PX["random"]
    comparable = len(compared) == len(config.fields) and not config.size.gradation
    for level in sorted({w.level for w in windows}):
        mine = [k for k, w in enumerate(windows) if w.level == level]
        h = windows[mine[0]].grid.resolution
        entry = {"level": level, "resolution": h, "windows": len(mine),
                 "cells": int(sum(windows[k].grid.size for k in mine))}
        if not comparable:
            entry["not_compared"] = ("the windows' sizes hold fields without an exact "
                                     "counterpart or [size] gradation")
            out.append(entry)
            continue
        area = np.array([windows[k].grid.size for k in mine], float)
        take = rng.multinomial(points, area / area.sum())
        pts, values, crits = [], [], {}
        for k, n_k in zip(mine, take):
            w = windows[k]
            g = w.grid
            p = rng.uniform((g.x[0], g.y[-1]), (g.x[-1], g.y[0]), (int(n_k), 2))
            for child in windows:  # keep the points where this level is the finest
                if child.parent == k:
                    cx0, cy0, cx1, cy1 = child.grid.bounds
                    p = p[~((p[:, 0] >= cx0) & (p[:, 0] <= cx1) & (p[:, 1] >= cy0)
                            & (p[:, 1] <= cy1))]
            pts.append(p)
            values.append(bilinear(w.size, g, p[:, 0], p[:, 1]))
            for fc in compared:
                if not criteria.of(fc.config).is_width:
                    continue
                f_max = fc.config.f_max
                c = w.criteria.get(fc.config.name)  # None: saturated all over the window
                crits.setdefault(fc.config.name, []).append(
                    np.full(len(p), f_max) if c is None else
                    bilinear(np.minimum(c, np.float32(f_max)), g, p[:, 0], p[:, 1]))
        pts = np.concatenate(pts)
        if not len(pts):
            out.append(entry)
            continue
        exact = ef.evaluate(pts, keep_parts=True)
        floor = config.size.floor or h / 10
        final = np.full(len(pts), np.inf)
        near = np.zeros(len(pts), bool)
        bounds = []
        for fc in ef.fields:
            np.minimum(final, exact["sizes"][fc.name], out=final)
            near |= _near_cutoff(fc, exact["parts"][fc.name], margin * h)
            bounds.append(_bounds_px(fc, mode)["size"])
        final = np.maximum(final, floor) * ef.scale(pts)
        raster_final = np.concatenate(values)
        away = error_stats(raster_final[~near], final[~near], pts[~near], h)
        bound = None if None in bounds else max(bounds)
        entry.update({"points": int(len(pts)), "points_near_cutoff": int(near.sum()),
                      "floor": floor,
                      "size_error": error_stats(raster_final, final, pts, h),
                      "size_error_away_from_cutoff": away, "bound_px": bound,
                      "within_bound": _within(away, bound), "criteria": {}})
        for name, parts in crits.items():
            fc = next(f for f in config.fields if f.name == name)
            r = np.concatenate(parts)
            stats = error_stats(r[~near], exact["criteria"][name][~near], pts[~near], h)
            entry["criteria"][name] = {
                "criterion_error_away_from_cutoff": stats,
                "within_bound": _within(stats, _bounds_px(fc, mode)["criterion"])}
        out.append(entry)
    return out


@contextmanager
def _timed(seconds: dict, name: str):
    t0 = time.perf_counter()
    yield
    seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - t0


def _at(values, grid, pts, step=None) -> np.ndarray:
    """A grid's values at the points (float64): every ``step``-th cell centre read directly
    (the points of :func:`sample_points` with ``grid_step``), else bilinear."""
    if step is not None:
        return values[::step, ::step].astype(np.float64).ravel()
    return bilinear(values, grid, pts[:, 0], pts[:, 1])


def _look_up(result, grid, pts, step=None) -> dict:
    """A raster field's criterion (clipped at f_max, as on the exact side) and size at points,
    and the time the lookup took."""
    t0 = time.perf_counter()
    fc = result.config
    out = {"criterion": _at(np.minimum(result.criterion, np.float32(fc.f_max)), grid, pts, step),
           "size": _at(result.size, grid, pts, step)}
    out["seconds"] = time.perf_counter() - t0
    return out


def _compared_final(raster, compared, config) -> np.ndarray:
    """The raster's final size over the compared fields alone, before any gradation, as on the
    exact side."""
    if len(compared) == len(raster.fields) and not config.size.gradation:
        return raster.size
    final = np.full(raster.grid.shape, np.inf, np.float32)
    for r in compared:
        np.minimum(final, r.size, out=final)
    return final_size(final, raster.floor, raster.grid)


def _near_cutoff(fc, parts, margin) -> np.ndarray:
    """Points within ``margin`` (CRS units) of a cut-off switch of a width field (exact side)."""
    if not criteria.of(fc).is_width:
        return np.zeros(len(parts["criterion"]), bool)
    with np.errstate(invalid="ignore"):  # inf - inf: both beyond reach, no switch
        gap = np.fmin(np.abs(parts["d_other"] - parts["d_near"]),
                      np.abs(parts["d_all"] - fc.n * fc.f_max))
    return np.nan_to_num(gap, nan=np.inf) < margin


def _field_report(result, raster, exact, ef, pts, near, mode, h) -> dict:
    fc = result.config
    ec, es = exact["criteria"][fc.name], exact["sizes"][fc.name]
    away = ~near
    bound = _bounds_px(fc, mode)
    crit_away = error_stats(raster["criterion"][away], ec[away], pts[away], h)
    raster_s = result.seconds + raster["seconds"]
    exact_s = exact["seconds"][fc.name]
    return {
        "name": fc.name, "criterion": fc.criterion, "params": fc.params,
        "criterion_error": error_stats(raster["criterion"], ec, pts, h),
        "criterion_error_away_from_cutoff": crit_away,
        "size_error": error_stats(raster["size"], es, pts, h),
        "size_error_away_from_cutoff": error_stats(raster["size"][away], es[away], pts[away], h),
        "points_near_cutoff": int(near.sum()),
        "bound_px": bound,
        "within_bound": _within(crit_away, bound["criterion"]),
        "search": ef.info(fc.name),
        "seconds": {"raster": raster_s, "exact": exact_s,
                    "ratio": exact_s / raster_s if raster_s > 0 else None},
    }


def _final_report(raster_final, exact_final, pts, near_any, field_reports, grid, floor,
                  config) -> dict:
    # min over fields and the floor are 1-Lipschitz: the final size inherits the worst bound,
    # in grid units (true size times the scale factor on a stereographic grid)
    size_bounds = [f["bound_px"]["size"] for f in field_reports]
    k = scale_factor(grid)
    k_max = 1.0 if k is None else float(k.max())
    bound = None if None in size_bounds else max(size_bounds) * k_max
    h = grid.resolution
    away = error_stats(raster_final[~near_any], exact_final[~near_any], pts[~near_any], h)
    return {"size_error": error_stats(raster_final, exact_final, pts, h),
            "size_error_away_from_cutoff": away,
            "points_near_cutoff": int(near_any.sum()), "bound_px": bound,
            "within_bound": _within(away, bound), "floor": floor,
            "gradation": None if not config.size.gradation else
            f"[size] gradation = {config.size.gradation:g} is a raster post-process: "
            "left out on both sides"}


def _within(stats, bound_px):
    if stats is None or bound_px is None:
        return None
    return bool(stats["max_px"] <= bound_px + 1e-3)


def format_table(report: dict) -> str:
    """The comparison as a text table: errors per field and for the final size, then times."""
    g = report["grid"]
    s = report["sampling"]
    where = "cell centres" if s["mode"] == "lattice" else "random points"
    lines = [f"raster vs exact on {s['points']:,} {where} of a {g['shape'][0]} x "
             f"{g['shape'][1]} grid ({g['resolution']:g} CRS units/px); errors |raster - exact|; "
             f"'away' excludes points within {report['cutoff_margin_px']:g} px of a cut-off "
             "switch",
             f"{'field':<16}{'quantity':<11}{'max px':>9}{'mean px':>9}{'p99 px':>9}"
             f"{'max':>11}{'away px':>9}{'bound':>8}  worst at (x, y)"]

    def row(name, what, all_, away, bound):
        if all_ is None:
            return f"{name:<16}{what:<11}{'no points':>9}"
        w = all_["worst"]
        return (f"{name:<16}{what:<11}{all_['max_px']:>9.3f}{all_['mean_px']:>9.3f}"
                f"{all_['p99_px']:>9.3f}{all_['max']:>11.4g}"
                f"{(away['max_px'] if away else float('nan')):>9.3f}"
                f"{('-' if bound is None else f'{bound:.3f}'):>8}  ({w['x']:.1f}, {w['y']:.1f})")

    for f in report["fields"]:
        lines.append(row(f["name"], "criterion", f["criterion_error"],
                         f["criterion_error_away_from_cutoff"], f["bound_px"]["criterion"]))
        lines.append(row("", "size", f["size_error"], f["size_error_away_from_cutoff"],
                         f["bound_px"]["size"]))
    fin = report["final"]
    lines.append(row("final size", "size", fin["size_error"], fin["size_error_away_from_cutoff"],
                     fin["bound_px"]))
    for e in report["excluded_fields"]:
        lines.append(f"{e['name']:<16}not compared: {e['reason']}")
    lines.append(f"{'field':<16}{'raster s':>10}{'exact s':>10}{'exact/raster':>14}")
    for f in report["fields"]:
        t = f["seconds"]
        ratio = "-" if t["ratio"] is None else f"{t['ratio']:.1f}"
        lines.append(f"{f['name']:<16}{t['raster']:>10.3f}{t['exact']:>10.3f}{ratio:>14}")
    t = report["seconds"]
    lines.append(f"{'total':<16}{t['raster']:>10.3f}{t['exact']:>10.3f}"
                 f"{report['ratio_exact_over_raster']:>14.1f}   (raster = distance grids "
                 f"{t['raster distance grids']:.3f} s + lookup {t['raster lookup']:.3f} s; "
                 f"exact = trees {t['exact build']:.3f} s + evaluation "
                 f"{t['exact evaluation']:.3f} s)")
    return "\n".join(lines)
