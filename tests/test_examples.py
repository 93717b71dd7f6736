"""Smoke test of the paper's examples (examples/paper.py) on GSHHS crude and coarse grids.

The full runs (GSHHS i, l and c, 0.5-1.5 km grids, minutes) are not part of the test suite:
``python examples/paper.py`` writes examples/RESULTS.md.
"""

from __future__ import annotations

import importlib.util
import json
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
    """Every domain at N = 0, 5, 10, 20 built with --quick, and the Aegean meshed."""
    out = tmp_path_factory.mktemp("paper-quick")
    assert paper.main(["--quick", "--out", str(out), "--build-only"]) == 0
    assert paper.main(["--quick", "--out", str(out), "--only", MESHED]) == 0
    return out


def test_committed_configs_are_what_paper_py_writes_and_load(paper):
    from rasterfield.config import load_config

    for key, domain in paper.DOMAINS.items():
        path = EXAMPLES / f"{key}.toml"
        assert path.read_text() == paper.config_text(domain, paper.COMMITTED_N), (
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
                field, _ = read_geotiff(quick / key / f"n{n}" / "fields" / f"{region.key}.tif")
                width = float(field.min()) * n
                assert abs(width - gap.length / k) <= 1.42 * h + 1.0, (key, region.key, n)


def test_element_counts_grow_with_n_and_the_outputs_exist(paper, quick):
    domain = paper.DOMAINS[MESHED]
    triangles = [json.loads((quick / MESHED / f"n{n}" / "mesh.json").read_text())["triangles"]
                 for n in paper.NS]
    assert all(a < b for a, b in zip(triangles, triangles[1:])), triangles
    for name in [MESHED] + [f"{MESHED}_{r.key}" for r in domain.regions]:
        assert 0 < (quick / "figures" / f"{name}.png").stat().st_size < 300_000
    text = (quick / "RESULTS.md").read_text()
    assert "## Elements and time (Table 2)" in text and domain.title in text
