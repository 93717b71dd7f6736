"""``write_starter_config``: the starter config loads and builds as written, and with its
commented-out strait and group examples switched on."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pyogrio
import pytest
import shapely
from pyproj import Transformer

import rasterfield
from rasterfield.pipeline import build
from rasterfield.config import load_config
from rasterfield.starter import write_starter_config

DEMO = Path(rasterfield.__file__).parent / "data" / "euboea.geojson"

# a comment line is a key (or table header), optionally commented out, then its explanation
KEY_LINE = re.compile(r"^(# )?(\[\[?[\w.]+\]\]?|\w+ = .+?)  # \S.*$")


def write_geojson(path, geoms, columns):
    """Write lon/lat shapely geometries as GeoJSON with the given attribute columns."""
    geoms = np.asarray(geoms, dtype=object)
    pyogrio.raw.write(str(path), shapely.to_wkb(geoms),
                      [np.asarray(v, dtype=object) for v in columns.values()],
                      fields=list(columns), crs="EPSG:4326", driver="GeoJSON",
                      geometry_type="Unknown")
    return path


def archipelago(lon0=23.5, lat0=38.0, scale=1.0):
    """A mainland strip, a big island, and four islets south of it (lon/lat degrees); areas
    decrease in list order."""
    s = scale
    return [
        shapely.box(lon0 - 0.5 * s, lat0 + 0.20 * s, lon0 + 0.5 * s, lat0 + 0.40 * s),
        shapely.box(lon0 - 0.3 * s, lat0 + 0.02 * s, lon0 + 0.3 * s, lat0 + 0.15 * s),
        *[shapely.Point(lon0 - 0.3 * s + 0.2 * s * k, lat0 - 0.15 * s).buffer(0.04 * s - 0.005 * k)
          for k in range(4)],
    ]


def uncommented(path: Path, out: Path) -> Path:
    """The config with every commented-out key switched on."""
    text = path.read_text().splitlines()
    out.write_text("\n".join(ln.removeprefix("# ") for ln in text) + "\n")
    return out


def check_comments(path: Path):
    for ln in path.read_text().splitlines():
        if "#" in ln:
            assert KEY_LINE.match(ln), f"comment line that explains no key: {ln!r}"


def built(config_path: Path, out: Path) -> dict:
    report = build(load_config(config_path), out, plot=False)
    assert (out / "size.structured").is_file()
    return report


def test_starter_for_a_small_file_picks_its_utm_zone_extent_and_ids_and_builds(tmp_path):
    geoms = archipelago()
    names = ["mainland", "big island", "islet a", "islet b", "islet c", "islet d"]
    coast = write_geojson(tmp_path / "coast.geojson", geoms,
                          {"kind": ["land"] * 3 + ["rock"] * 3, "name": names})
    cfg_path = write_starter_config(coast, tmp_path / "cfg" / "start.toml")
    check_comments(cfg_path)
    cfg = load_config(cfg_path)

    zone = math.floor((23.5 + 180) / 6) + 1     # the UTM zone of the centre, northern hemisphere
    assert cfg.grid.crs == f"EPSG:{32600 + zone}"
    t = Transformer.from_crs("EPSG:4326", cfg.grid.crs, always_xy=True)
    xy = np.concatenate([np.column_stack(t.transform(*np.asarray(g.exterior.coords).T))
                         for g in geoms])
    res = cfg.grid.resolution
    xmin, ymin, xmax, ymax = cfg.grid.bounds
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    # the bounds are the extent, rounded outward to whole cells
    assert xmin <= lo[0] < xmin + res and ymin <= lo[1] < ymin + res
    assert xmax - res < hi[0] <= xmax and ymax - res < hi[1] <= ymax
    assert 700 <= max(xmax - xmin, ymax - ymin) / res <= 1500
    assert cfg.coastlines.id == "name"
    assert cfg.coastlines.path.resolve() == coast.resolve()
    assert [f.criterion for f in cfg.fields] == ["proximity"]

    report = built(cfg_path, tmp_path / "out")
    assert report["size"]["min"] >= cfg.fields[0].size_min

    on = load_config(uncommented(cfg_path, tmp_path / "cfg" / "all.toml"))
    assert on.sets["port"].ids == ("mainland",)
    assert on.sets["starboard"].ids == ("big island",)
    assert set(on.sets["islands"].ids) == {"islet a", "islet b", "islet c", "islet d"}
    assert [f.criterion for f in on.fields] == ["proximity", "strait", "group"]
    assert on.size.gradation == 0.2
    report = built(tmp_path / "cfg" / "all.toml", tmp_path / "out_all")
    assert {f["name"] for f in report["fields"]} == {"coast", "strait", "islands"}


def test_starter_for_the_demo_coastline_builds_with_and_without_the_examples(tmp_path):
    cfg_path = write_starter_config(DEMO, tmp_path / "demo.toml")
    check_comments(cfg_path)
    cfg = load_config(cfg_path)
    assert cfg.grid.crs == "EPSG:32634"
    built(cfg_path, tmp_path / "out")
    on = load_config(uncommented(cfg_path, tmp_path / "all.toml"))
    # the demo's two largest coastlines are the mainland and Euboea
    assert (on.sets["port"].ids, on.sets["starboard"].ids) == (("mainland",), ("Euboea",))
    names = {f["properties"]["name"] for f in json.loads(DEMO.read_text())["features"]}
    assert set(on.sets["islands"].ids) <= names - {"mainland", "Euboea"}
    report = built(tmp_path / "all.toml", tmp_path / "out_all")
    assert {f["name"] for f in report["fields"]} == {"coast", "strait", "islands"}


def test_starter_for_a_box_wider_than_a_utm_zone_is_stereographic(tmp_path):
    coast = write_geojson(tmp_path / "wide.geojson", archipelago(lon0=25.0, scale=8.0),
                          {"name": [f"c{k}" for k in range(6)]})
    cfg_path = write_starter_config(coast, tmp_path / "wide.toml", resolution=5000.0)
    cfg = load_config(cfg_path)
    assert cfg.grid.crs == "stereographic"
    assert cfg.grid.resolution == 5000.0
    lon_min, lat_min, lon_max, lat_max = cfg.grid.lonlat_bounds
    assert lon_min <= 25.0 - 4.0 and lon_max >= 25.0 + 4.0
    assert lat_min <= 38.0 - 1.2 - 0.32 and lat_max >= 38.0 + 3.2
    built(cfg_path, tmp_path / "out")


def test_starter_without_a_unique_text_attribute_names_coastlines_by_position(tmp_path):
    coast = write_geojson(tmp_path / "coast.geojson", archipelago(),
                          {"kind": ["land"] * 3 + ["rock"] * 3})
    cfg_path = write_starter_config(coast, tmp_path / "start.toml")
    check_comments(cfg_path)
    assert load_config(cfg_path).coastlines.id is None
    on = load_config(uncommented(cfg_path, tmp_path / "all.toml"))
    assert (on.sets["port"].ids, on.sets["starboard"].ids) == (("0",), ("1",))
    assert set(on.sets["islands"].ids) == {"2", "3", "4", "5"}
    report = built(tmp_path / "all.toml", tmp_path / "out_all")
    assert {f["name"] for f in report["fields"]} == {"coast", "strait", "islands"}


def test_starter_refuses_to_overwrite_unless_forced(tmp_path):
    cfg = tmp_path / "start.toml"
    cfg.write_text("keep me")
    with pytest.raises(FileExistsError, match="start.toml"):
        write_starter_config(DEMO, cfg)
    assert cfg.read_text() == "keep me"
    write_starter_config(DEMO, cfg, force=True)
    assert load_config(cfg).grid.crs == "EPSG:32634"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["start.toml"]


def test_starter_names_a_missing_coastline_file(tmp_path):
    with pytest.raises(rasterfield.CoastlineError, match="nowhere.geojson"):
        write_starter_config(tmp_path / "nowhere.geojson", tmp_path / "start.toml")
    assert not (tmp_path / "start.toml").exists()
