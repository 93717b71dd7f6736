"""Raster against exact: the raster engine stays within its proven bounds of the exact evaluator
on random coastlines, and `run_compare` reports it."""

import json

import numpy as np
import pytest
import shapely
from hypothesis import given, settings, strategies as st

from rasterfield.comparison import format_table, run_compare, sample_points
from rasterfield.grid import bilinear
from rasterfield.pipeline import size_grid
from rasterfield.config import load_config
from rasterfield.exact import ExactField
from rasterfield.grid import Grid, stereographic_crs

from conftest import write_coast, write_config

RES = 10.0
BOUNDS = [0.0, 0.0, 1000.0, 800.0]
HALF_DIAGONAL = 0.5 * np.sqrt(2)
SLACK = 1e-3  # pixels: float32 raster distances


def star(rng, centre, radius):
    k = rng.integers(10, 25)
    angle = np.sort(rng.uniform(0, 2 * np.pi, k))
    r = radius * rng.uniform(0.6, 1.3, k)
    return shapely.Polygon(np.column_stack([centre[0] + r * np.cos(angle),
                                            centre[1] + r * np.sin(angle)])).buffer(0)


def random_scene(folder, seed):
    """Two wavy coasts (port, starboard), random star-shaped islands at least 3 cells from
    each other and from the coasts, the last one a rock in no set."""
    rng = np.random.default_rng(seed)
    x = np.linspace(-300, 1300, 40)
    coasts = [shapely.LineString(np.column_stack([x, y0 + 40 * np.sin(x / rng.uniform(60, 200)
                                                                      + rng.uniform(0, 6))
                                                  + rng.normal(0, 5, x.size)]))
              for y0 in (rng.uniform(120, 200), rng.uniform(380, 460))]
    islands = []
    for _ in range(5000):
        g = star(rng, rng.uniform((0, 0), (1000, 800)), rng.uniform(25, 90))
        if g.is_valid and g.geom_type == "Polygon" and all(
                g.distance(o) > 3 * RES for o in coasts + islands):
            islands.append(g)
        if len(islands) == 5:
            break
    assert len(islands) >= 3, f"seed {seed}: the scene needs a group of two islands and a rock"
    names = ["south", "north"] + [f"i{k}" for k in range(len(islands))]
    write_coast(folder / "coast.gpkg", coasts + islands, names)
    ramp = {"f_min": 0.0, "size_min": 2.0, "size_max": 60.0}
    fields = [{"name": "coast", "criterion": "proximity", "f_max": 200.0, **ramp},
              {"name": "strait", "criterion": "strait", "port": "port",
               "starboard": "starboard", "n": 2, "f_max": 150.0, **ramp},
              {"name": "group", "criterion": "group", "set": "islands", "n": 2,
               "f_max": 120.0, **ramp}]
    sets = {"port": {"ids": ["south"]}, "starboard": {"ids": ["north"]},
            "islands": {"ids": names[2:-1]}}
    return load_config(write_config(folder / "c.toml",
                                    {"crs": "EPSG:32634", "bounds": BOUNDS, "resolution": RES},
                                    {"path": "coast.gpkg", "id": "name"}, sets, fields))


def away_from_cutoff(parts, fc, margin_px):
    """Points where the exact cut-off decision has a margin: there the raster, off by less than
    the margin, decides the same way."""
    with np.errstate(invalid="ignore"):
        gap = np.fmin(np.abs(parts["d_other"] - parts["d_near"]),
                      np.abs(parts["d_all"] - fc.n * fc.f_max))
    return np.nan_to_num(gap, nan=np.inf) >= margin_px * RES


@settings(max_examples=12, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1))
def test_raster_stays_within_half_a_cell_diagonal_per_distance_of_exact(tmp_path_factory, seed):
    """Cell centres: 0.71 px per distance, 1.42 px / n per width criterion. Random points
    (bilinear lookup): twice that. Points within 1.5 px (3 px) of a cut-off switch, where the two
    sides may decide differently, are left out; everything else is checked."""
    cfg = random_scene(tmp_path_factory.mktemp("scene"), seed)
    raster = size_grid(cfg, keep_fields=True)
    grid = raster.grid
    exact = ExactField.from_inputs(raster.inputs)
    for mode, (pts, lattice) in {"lattice": sample_points(grid, grid_step=1),
                                 "random": sample_points(grid, points=8000, seed=seed)}.items():
        factor, margin = (1, 1.5) if mode == "lattice" else (2, 3.0)
        checked = 0
        for r in raster.fields:
            fc = r.config
            got = np.minimum(r.criterion, np.float32(fc.f_max))
            got = got.ravel() if lattice else bilinear(got, grid, pts[:, 0], pts[:, 1])
            parts = exact.parts(fc.name, pts)
            err = np.abs(got - parts["criterion"]) / RES
            if fc.criterion == "proximity":
                assert err.max() <= factor * HALF_DIAGONAL + SLACK, (mode, fc.name)
                continue
            keep = away_from_cutoff(parts, fc, margin)
            assert keep.mean() > 0.5
            assert err[keep].max() <= factor * 2 * HALF_DIAGONAL / fc.n + SLACK, (mode, fc.name)
            checked += int((parts["criterion"][keep] < fc.f_max).sum())
        assert checked > 0.05 * len(pts)  # unsaturated width points were compared


def scene(tmp_path):
    geoms = [shapely.LineString([(-500, 800), (2500, 1300), (6500, 900)]),
             shapely.LineString([(-500, 2600), (3000, 2200), (6500, 3000)]),
             shapely.Point(1500, 3900).buffer(300), shapely.Point(2600, 4200).buffer(200),
             shapely.Point(3900, 3800).buffer(450), shapely.Point(4200, 1800).buffer(150)]
    write_coast(tmp_path / "coast.gpkg", geoms, ["south", "north", "i1", "i2", "i3", "rock"])
    ramp = {"f_min": 0.0, "f_max": 400.0, "size_min": 20.0, "size_max": 400.0}
    fields = [{"name": "coast", "criterion": "proximity", **ramp},
              {"name": "strait", "criterion": "strait", "port": "port",
               "starboard": "starboard", "n": 4, **ramp},
              {"name": "alt", "criterion": "strait", "port": "port", "starboard": "starboard",
               "n": 4, "width": "alternative", **ramp},
              {"name": "group", "criterion": "group", "set": "islands", "n": 3, **ramp}]
    sets = {"port": {"ids": ["south"]}, "starboard": {"ids": ["north"]},
            "islands": {"ids": ["i1", "i2", "i3"]}}
    return write_config(tmp_path / "c.toml", {"crs": "EPSG:32634",
                                              "bounds": [0.0, 0.0, 6000.0, 5000.0],
                                              "resolution": 50.0},
                        {"path": "coast.gpkg", "id": "name"}, sets, fields)


def test_run_compare_writes_its_report_and_the_errors_are_within_bounds(tmp_path):
    out = tmp_path / "out"
    report = run_compare(scene(tmp_path), out, grid_step=1)
    assert sorted(p.name for p in out.iterdir()) == ["compare.json", "compare.png"]
    assert json.loads((out / "compare.json").read_text()) == json.loads(json.dumps(report))
    assert report["sampling"] == {"mode": "lattice", "points": 12000, "grid_step": 1,
                                  "lattice": [100, 120], "points_outside_grid": 0}
    fields = {f["name"]: f for f in report["fields"]}
    assert fields["coast"]["criterion_error"]["max_px"] <= HALF_DIAGONAL + SLACK
    assert fields["coast"]["points_near_cutoff"] == 0
    for name in ("coast", "strait", "group"):
        assert fields[name]["within_bound"] is True, name
    assert fields["alt"]["bound_px"] == {"criterion": None, "size": None}
    # the rock in no set switches the strait's cut-off: errors of order f_max there only
    assert fields["strait"]["criterion_error"]["max_px"] > 1.0
    assert fields["strait"]["points_near_cutoff"] > 0
    assert fields["group"]["search"]["colours"] >= 2
    xmin, ymin, xmax, ymax = report["grid"]["bounds"]
    for f in report["fields"]:
        w = f["criterion_error"]["worst"]
        assert xmin <= w["x"] <= xmax and ymin <= w["y"] <= ymax
        assert f["criterion_error"]["mean_px"] <= f["criterion_error"]["p99_px"] \
            <= f["criterion_error"]["max_px"]
    t = report["seconds"]
    assert t["raster"] == pytest.approx(t["raster distance grids"] + t["raster lookup"])
    assert report["ratio_exact_over_raster"] == pytest.approx(t["exact"] / t["raster"])
    table = format_table(report)
    for name in ("coast", "strait", "alt", "group", "final size", "exact/raster"):
        assert name in table


def test_random_points_are_seeded_and_inside_the_cell_centres(tmp_path):
    cfg = scene(tmp_path)
    a = run_compare(cfg, tmp_path / "a", points=3000, seed=7)
    b = run_compare(cfg, tmp_path / "b", points=3000, seed=7)
    assert a["sampling"] == {"mode": "random", "points": 3000, "seed": 7,
                             "points_outside_grid": 0}
    assert [f["criterion_error"] for f in a["fields"]] == \
        [f["criterion_error"] for f in b["fields"]]
    assert all(f["within_bound"] is not False for f in a["fields"])
    grid = load_config(cfg)
    g = Grid.from_bounds(grid.grid.bounds, grid.grid.resolution, grid.grid.crs)
    pts, lattice = sample_points(g, points=1000, seed=1)
    assert lattice is None
    assert (pts[:, 0] >= g.x[0]).all() and (pts[:, 0] <= g.x[-1]).all()
    assert (pts[:, 1] >= g.y[-1]).all() and (pts[:, 1] <= g.y[0]).all()


def test_bilinear_lookup_reproduces_a_linear_field():
    g = Grid.from_bounds([0, 0, 700, 500], 10.0, "EPSG:32634")
    xs, ys = np.meshgrid(g.x, g.y)
    values = (3.0 * xs - 2.0 * ys + 7.0).astype(np.float32)
    pts, _ = sample_points(g, points=2000, seed=0)
    np.testing.assert_allclose(bilinear(values, g, pts[:, 0], pts[:, 1]), 3.0 * pts[:, 0] - 2.0 * pts[:, 1] + 7.0,
                               rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("kwargs, match", [
    ({"points": 10, "grid_step": 2}, "either points or grid_step"),
    ({"grid_step": 0}, "grid_step must be"),
    ({"points": 2.5}, "points must be"),
])
def test_bad_sampling_is_an_error(kwargs, match):
    g = Grid.from_bounds([0, 0, 100, 100], 10.0, "EPSG:32634")
    with pytest.raises(ValueError, match=match):
        sample_points(g, **kwargs)


def test_stereographic_grid_with_gradation_compares_true_sizes_within_bounds(tmp_path):
    crs, x0 = stereographic_crs(25.0, 38.0), 1.0e6  # scale factor ~1.006
    geoms = [shapely.LineString([(x0 - 500, 300), (x0 + 3000, 900), (x0 + 6500, 500)]),
             shapely.Point(x0 + 1500, 2500).buffer(300),
             shapely.Point(x0 + 2200, 3000).buffer(200),
             shapely.Point(x0 + 3900, 2300).buffer(450)]
    write_coast(tmp_path / "coast.gpkg", geoms, ["m", "a", "b", "c"], crs=crs.to_wkt())
    ramp = {"f_min": 0.0, "size_min": 20.0, "size_max": 400.0}
    cfg = write_config(
        tmp_path / "c.toml", {"crs": "stereographic", "centre": [25.0, 38.0],
                              "bounds": [x0, 0.0, x0 + 6000, 4000.0], "resolution": 50.0},
        {"path": "coast.gpkg", "id": "name"}, {"isl": {"ids": ["a", "b", "c"]}},
        [{"name": "coast", "criterion": "proximity", "f_max": 400.0, **ramp},
         {"name": "group", "criterion": "group", "set": "isl", "n": 2, "f_max": 300.0, **ramp}],
        size={"gradation": 0.2})
    report = run_compare(cfg, tmp_path / "out", grid_step=1)
    assert [f["within_bound"] for f in report["fields"]] == [True, True]
    assert report["final"]["within_bound"] is True
    assert "gradation" in report["final"]["gradation"]
    group = report["fields"][1]["criterion_error_away_from_cutoff"]
    assert group["max_px"] > 0.1  # the group is not saturated everywhere
