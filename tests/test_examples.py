"""Smoke test of the paper's examples (examples/paper.py) on GSHHS crude and coarse grids.

The full runs (GSHHS i, l and c, 0.5-1.5 km grids, minutes) are not part of the test suite:
``python examples/paper.py`` writes examples/RESULTS.md.
"""

from __future__ import annotations

import importlib.util
import itertools
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mpl_toolkits.basemap_data")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


@pytest.fixture(scope="module")
def paper():
    spec = importlib.util.spec_from_file_location("paper", EXAMPLES / "paper.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["paper"] = module
    spec.loader.exec_module(module)
    yield module
    sys.modules.pop("paper", None)


MESHED = "aegean"
"""The domain the smoke test meshes too (all three take about 25 s more)."""


@pytest.fixture(scope="module")
def quick(paper, tmp_path_factory):
    """Every domain at N = 0, 5, 10, 20 built with --quick and the tuned ramps, and the Aegean
    meshed; returns the folder of the tuned runs (RESULTS.md is in its parent)."""
    out = tmp_path_factory.mktemp("paper-quick")
    assert paper.main(["--quick", "--out", str(out), "--build-only", "--params", "tuned"]) == 0
    assert paper.main(["--quick", "--out", str(out), "--only", MESHED, "--params", "tuned"]) == 0
    return out / "tuned"


def test_committed_configs_are_what_paper_py_writes_and_load(paper):
    from rasterfield.config import load_config

    for (key, domain), params in itertools.product(paper.DOMAINS.items(), paper.PARAMS):
        path = paper.config_path(domain, params)
        assert path.read_text() == paper.config_text(domain, paper.COMMITTED_N,
                                                     params=params), (
            f"{path} is stale: run python examples/paper.py --write-configs")
        config = load_config(path)
        assert config.grid.crs == "stereographic"
        assert config.coastlines.gshhs == domain.gshhs
        assert {f.name for f in config.fields} == {"coast"} | {r.key for r in domain.regions}
        assert all(f.n == paper.COMMITTED_N for f in config.fields if f.criterion != "proximity")


def test_strait_sides_are_the_named_islands(paper):
    """The port and starboard ids hold the islands' interior points, at every resolution used."""
    import shapely

    from rasterfield.gshhs import read_gshhs

    for domain in paper.DOMAINS.values():
        for gshhs in ("c", domain.gshhs):
            for name, (lon, lat) in domain.islands.items():
                cid = paper.island_id(gshhs, (lon, lat))
                polys = [p for p in read_gshhs(gshhs, box=(lon - 1, lat - 1, lon + 1, lat + 1))
                         if f"gshhs_{p.id}{p.part}" == cid]
                assert len(polys) == 1 and polys[0].polygon.contains(shapely.Point(lon, lat))


def test_sizes_in_each_region_shrink_as_n_grows(paper, quick):
    """In every region box, over the cells its field reaches at N = 20, the mean final size (true
    km) falls at every step N = 0 (background only), 5, 10, 20, and by 30% at least overall."""
    from rasterfield.grid import scale_factor
    from rasterfield.io.geotiff import read_geotiff

    for key, domain in paper.DOMAINS.items():
        f_max = domain.archipelago.f_max * paper.QUICK_SIZES * 1000
        for region in domain.regions:
            crit, grid = read_geotiff(quick / key / "n20" / "criteria" / f"{region.key}.tif")
            box = paper.projected_box(region.box, grid.crs)
            in_box = np.ix_((grid.y >= box[1]) & (grid.y <= box[3]),
                            (grid.x >= box[0]) & (grid.x <= box[2]))
            reached = crit[in_box] < f_max * (1 - 1e-6)
            assert reached.sum() > 10, (key, region.key)
            means = []
            for n in paper.NS:
                size, _ = read_geotiff(quick / key / f"n{n}" / "size.tif")
                true_km = (size / scale_factor(grid))[in_box] / 1000.0
                means.append(float(np.mean(true_km[reached])))
            assert all(a > b for a, b in zip(means, means[1:])), (key, region.key, means)
            assert means[-1] < 0.7 * means[0], (key, region.key, means)


def test_strait_width_matches_the_gap_between_its_coastlines(paper, quick):
    """Eq. 12-13 on real coastlines: the strait field's smallest size times N is the narrowest
    width, i.e. the shortest distance between the port and starboard coastlines (shapely, on
    the sphere) within the raster's 1.42 cells, for every N."""
    import shapely

    from rasterfield.inputs import prepare
    from rasterfield.config import load_config
    from rasterfield.grid import EARTH_RADIUS
    from rasterfield.io.geotiff import read_geotiff

    for key, domain in paper.DOMAINS.items():
        for region in (r for r in domain.regions if r.criterion == "strait"):
            folder = quick / key / "n10"
            inputs = prepare(load_config(folder / "config.toml"))
            lines = inputs.coastlines.lines
            port = shapely.union_all(lines[inputs.sets[region.port]])
            starboard = shapely.union_all(lines[inputs.sets[region.starboard]])
            gap = shapely.shortest_line(port, starboard)
            (x0, y0), (x1, y1) = gap.coords
            k = 1 + (((x0 + x1) / 2) ** 2 + ((y0 + y1) / 2) ** 2) / (4 * EARTH_RADIUS ** 2)
            h = inputs.grid.resolution / k
            for n in paper.NS[1:]:
                field, _ = read_geotiff(quick / key / f"n{n}" / "criteria" / f"{region.key}.tif")
                width = float(field.min()) * n
                assert abs(width - gap.length / k) <= 1.42 * h + 1.0, (key, region.key, n)


def test_element_counts_grow_with_n_and_the_outputs_exist(paper, quick):
    domain = paper.DOMAINS[MESHED]
    triangles = [json.loads((quick / MESHED / f"n{n}" / "mesh.json").read_text())["triangles"]
                 for n in paper.NS]
    assert all(a < b for a, b in zip(triangles, triangles[1:])), triangles
    for name in [MESHED] + [f"{MESHED}_{r.key}" for r in domain.regions]:
        assert 0 < (quick.parent / "figures" / f"{name}.png").stat().st_size < 300_000
    text = (quick.parent / "RESULTS.md").read_text()
    assert "## Table 2: the paper's elements beside ours" in text and domain.title in text


def test_quick_meshes_have_no_sliver_and_keep_the_coast_within_the_tolerance(paper, quick):
    """Issue 13 on real coastlines (GSHHS c): no triangle below gamma 0.3 at any N, and the
    kept coast within the coarsening tolerance of the input."""
    for n in paper.NS:
        report = json.loads((quick / MESHED / f"n{n}" / "mesh.json").read_text())
        meshed = report["slivers"]["meshed"]
        assert meshed["below"] == 0 and meshed["min_gamma"] >= 0.3, (n, meshed["worst"][:3])
        moved = report["geometry"]["coast_moved"]
        assert moved["max_relative"] <= moved["tolerance_relative"], (n, moved)


TABLE_1_AS_PRINTED = {
    # domain: (f0 small, f0 large, delta0 min, delta0 max, f1 small, f1 large, delta1 min,
    # delta1 max), transcribed from the paper's Table 1 (shared/PAPER.md), no unit
    "aegean": (0.025, 25.0, 0.025, 5.0, 0.0, 25.0, 0.0, 5.0),
    "indonesia": (0.025, 25.0, 0.025, 5.0, 0.0, 25.0, 0.0, 5.0),
    "arctic": (5.0, 250.0, 5.0, 50.0, 0.0, 250.0, 0.0, 50.0),
}
METRES = {"printed-deg": math.pi * 6371000.0 / 180.0, "printed-km": 1000.0}
"""Metres per printed unit: a degree of arc on the 6371 km sphere, or a km."""


@pytest.mark.parametrize("params", sorted(METRES))
def test_printed_configs_carry_table_1_converted(paper, params, tmp_path):
    """The committed printed-parameter configs hold Table 1's values times the unit's length in
    metres (to float rounding, 1e-12) on every field: f0 on the background, f1 on every strait
    and group field; the N-across variant differs only in delta1 max = f1 large."""
    from rasterfield.config import load_config

    for key, domain in paper.DOMAINS.items():
        printed = [v * METRES[params] for v in TABLE_1_AS_PRINTED[key]]
        variant = tmp_path / f"{key}-{params}-n.toml"
        variant.write_text(paper.config_text(domain, paper.COMMITTED_N, params=params + "-n"))
        for path in (EXAMPLES / f"{key}-{params}.toml", variant):
            config = load_config(path)
            assert {f.name for f in config.fields} == {"coast"} | {r.key for r in domain.regions}
            for f in config.fields:
                got = [f.f_min, f.f_max, f.size_min, f.size_max]
                want = printed[:4] if f.criterion == "proximity" else printed[4:]
                if f.criterion != "proximity" and path == variant:
                    want = [*want[:3], want[1]]
                assert all(math.isclose(g, w, rel_tol=1e-12, abs_tol=1e-9)
                           for g, w in zip(got, want)), (path.name, f.name, got, want)


def test_predicted_elements_is_sea_area_over_equilateral_triangle_area(paper, tmp_path):
    """A uniform 20 m size over 50 x 80 sea cells of 10 m (the other half land): the sea's
    400,000 m^2 over sqrt(3)/4 x 20^2 m^2 per triangle."""
    from rasterfield.grid import Grid
    from rasterfield.io.geotiff import write_geotiff

    grid = Grid.from_bounds((0.0, 0.0, 1000.0, 800.0), 10.0, "EPSG:32634")
    land = np.zeros(grid.shape, bool)
    land[:, :50] = True
    write_geotiff(tmp_path / "size.tif", np.full(grid.shape, 20.0, np.float32), grid, "size",
                  land=land)
    assert paper.predicted_elements(tmp_path) == pytest.approx(
        50 * 80 * 100.0 / (math.sqrt(3) / 4 * 20.0 ** 2), rel=1e-9)


def test_a_run_predicting_too_many_elements_is_refused_before_meshing(paper, tmp_path):
    """Table 1 read as km puts 25 m at the Aegean's coast: the build's prediction exceeds a
    limit set below it, nothing is meshed, and the refusal names the prediction."""
    res = paper.run(paper.DOMAINS["aegean"], 0, tmp_path, quick=True, params="printed-km",
                    max_elements=10_000)
    assert res["predicted"] > 10_000 and "mesh" not in res
    assert f"{res['predicted']:,.0f}" in res["refused"]
    folder = tmp_path / "printed-km" / "aegean" / "n0"
    assert (folder / "size.tif").is_file() and not (folder / "mesh.msh").exists()
    # built without nesting (paper.nesting_off), and the table says so
    assert res["nesting_off"] == paper.NOT_NESTED_WHY
    assert res["build"]["nesting"]["windows"] == []
    assert paper._cell(res) == f"not meshed: predicts {res['predicted']:,.0f} (not nested)"


def test_quick_results_carry_only_this_runs_numbers(paper, quick):
    """A --quick RESULTS.md says it is a quick run, has no sentence about the full run, its
    element counts are this run's (mesh.json) beside Table 2's, and it shows the printed f1
    ramp's arithmetic (delta1 = 0.2 w / N: 5 N elements across)."""
    text = (quick.parent / "RESULTS.md").read_text()
    assert "`--quick` run" in text
    assert "full run" not in text.lower() and not hasattr(paper, "NOTES")
    title = paper.DOMAINS[MESHED].title
    rows = [line for line in text.splitlines()
            if line.startswith(f"| {title} |") and "(t_cpu" not in line and " s) |" in line]
    assert len(rows) == len(paper.NS), rows
    for line in rows:
        n = int(line.split("|")[2])
        triangles = json.loads((quick / MESHED / f"n{n}" / "mesh.json").read_text())["triangles"]
        paper_count = paper.TABLE_2[MESHED][n][1]
        assert re.search(rf"\| {paper_count:,} \([0-9.]+ s\) \| {triangles:,} \(", line), line
    assert "= 0.2 f1 = 0.2 w / N" in text and "5 N elements across, not N" in text


def test_across_counts_short_sections_and_those_narrower_than_n_floors(paper):
    """RESULTS.md's elements-across table: a section is short below 0.8 N layers or with none
    counted; those narrower than N x the finest level's floor are counted apart."""
    build = {"grid": {"resolution": 500.0},
             "nesting": {"windows": [{"resolution": 250.0}, {"resolution": 62.5}]}}
    floor = paper.finest_floor(build)
    assert floor == 6.25
    assert paper.finest_floor({"grid": {"resolution": 500.0}}) == 50.0

    def section(width, layers):
        return {"x": 0.0, "y": 0.0, "width": width, "design": 10.0, "layers": layers,
                **({"layers_reason": "cut"} if layers is None else {})}

    # n = 10: 0.8 n = 8 layers; n x floor = 62.5 m
    entry = {"sections": [section(40.0, None), section(80.0, 7), section(90.0, 8),
                          section(300.0, 12)],
             "design": {"min": 9.0, "median": 10.0}, "layers": {"min": 7, "median": 8},
             "unmeshed_sections": [{"x": 1.0, "y": 2.0, "width": 50.0, "coastlines": ["a"]}]}
    st = paper.across_stats(entry, 10, floor)
    assert (st["sections"], st["short"], st["short_below_floor"]) == (4, 2, 1)
    assert st["width"] == (40.0, 85.0) and len(st["cut"]) == 1 and len(st["unmeshed"]) == 1
