"""The build end to end: analytic cases through the whole pipeline, outputs, failures."""

import json

import numpy as np
import pytest
import rasterio
import shapely

from rasterfield.pipeline import build, size_grid
from rasterfield.cli import main
from rasterfield.config import load_config
from rasterfield.io.geotiff import read_geotiff
from rasterfield.sizefield import ramp

from conftest import write_coast, write_config

RES = 50.0


def channel_config(tmp_path, gap=1000.0, n=10, width="sum"):
    # coasts along cell-centre rows, so the rasterised distance equals the true distance
    write_coast(tmp_path / "coast.gpkg",
                [shapely.LineString([(-20000, 0), (20000, 0)]),
                 shapely.LineString([(-20000, gap), (20000, gap)])], ["south", "north"])
    grid = {"crs": "EPSG:32634", "bounds": [-3000.0, -1025.0, 3000.0, 2025.0],
            "resolution": RES}
    f = {"name": "channel", "criterion": "strait", "port": "port", "starboard": "starboard",
         "n": n, "f_min": 0.0, "f_max": 500.0, "size_min": 5.0, "size_max": 500.0,
         "width": width}
    return load_config(write_config(tmp_path / "c.toml", grid,
                                    {"path": "coast.gpkg", "id": "name"},
                                    {"port": {"ids": ["south"]}, "starboard": {"ids": ["north"]}},
                                    [f]))


@pytest.mark.parametrize("width", ["sum", "alternative"])
def test_strait_width_equals_gap_between_parallel_coasts(tmp_path, width):
    gap, n = 1000.0, 10
    cfg = channel_config(tmp_path, gap, n, width)
    result = size_grid(cfg, keep_fields=True)
    y = result.grid.y
    inside = (y > 0) & (y < gap)
    f = result.fields[0].criterion
    np.testing.assert_allclose(f[inside], gap / n, rtol=1e-6)
    expected = ramp(np.float32(gap / n), 0.0, 500.0, 5.0, 500.0)
    np.testing.assert_allclose(result.size[inside], expected, rtol=1e-6)
    assert expected == pytest.approx(5.0 + 100.0 * 495.0 / 500.0)


def test_channel_with_unaligned_coasts_stays_within_raster_bound(tmp_path):
    gap, n = 1130.0, 10  # coasts cross cells anywhere: width within 1.42 cells of the gap
    cfg = channel_config(tmp_path, gap, n)
    result = size_grid(cfg, keep_fields=True)
    inside = (result.grid.y > 0) & (result.grid.y < gap)
    w = result.fields[0].criterion[inside] * n
    assert np.abs(w - gap).max() <= 1.42 * RES


def test_island_group_of_three_discs(tmp_path):
    # three discs of radius r on a line, centre gaps 2000 and 3000: between discs A and B the
    # group width at a point on the axis is the gap between their shores, 2000 - 2r
    r = 400.0
    discs = [shapely.Point(x, 0).buffer(r, 256) for x in (0.0, 2000.0, 5000.0)]
    write_coast(tmp_path / "coast.gpkg", discs, ["a", "b", "c"])
    grid = {"crs": "EPSG:32634", "bounds": [-1500.0, -1500.0, 6500.0, 1500.0],
            "resolution": 20.0}
    f = {"name": "g", "criterion": "group", "set": "all", "n": 4, "f_min": 0.0,
         "f_max": 2000.0, "size_min": 10.0, "size_max": 2000.0}
    cfg = load_config(write_config(tmp_path / "c.toml", grid, {"path": "coast.gpkg",
                                                               "id": "name"},
                                   {"all": {"ids": ["a", "b", "c"]}}, [f]))
    result = size_grid(cfg, keep_fields=True)
    crit = result.fields[0].criterion
    row = int(np.argmin(np.abs(result.grid.y)))
    x = result.grid.x
    ab = (x > r + 100) & (x < 2000 - r - 100)
    bc = (x > 2000 + r + 100) & (x < 5000 - r - 100)
    assert np.abs(crit[row, ab] * 4 - (2000 - 2 * r)).max() <= 1.42 * 20.0
    assert np.abs(crit[row, bc] * 4 - (3000 - 2 * r)).max() <= 1.42 * 20.0


def test_build_writes_every_output_on_the_grid(tmp_path):
    cfg = channel_config(tmp_path)
    report = build(cfg, tmp_path / "out")
    out = tmp_path / "out"
    for name in ("size.tif", "size.pos", "size.structured", "size.png", "build.json",
                 "criteria/channel.tif"):
        assert (out / name).is_file(), name
    assert not (out / "fields").exists()  # on request only
    size, grid = read_geotiff(out / "size.tif")
    with rasterio.open(out / "size.tif") as src:
        assert src.crs.to_epsg() == 32634 and src.dtypes == ("float32",)
    assert grid.shape == (61, 120) and grid.transform.almost_equals(
        size_grid(cfg).grid.transform)
    saved = json.loads((out / "build.json").read_text())
    assert saved["fingerprint"] == cfg.fingerprint()
    assert saved["cells"] == 61 * 120 and saved["size"]["min"] == pytest.approx(size.min())
    assert set(saved["timings_s"]) >= {"read coastlines", "write size.pos"}
    assert saved["pos"]["cells"] <= saved["pos"]["grid_cells"]
    assert report["coastlines"]["kept"] == 2


def test_outputs_writes_what_is_asked_and_refuses_an_unknown_name_before_any_work(tmp_path):
    cfg = channel_config(tmp_path)
    out = tmp_path / "out"
    report = build(cfg, out, outputs=["criteria", "fields"])
    written = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert written == ["build.json", "criteria/channel.tif", "fields/channel.tif"]
    assert sorted(report["manifest"]) == written[1:] and report["pos"] is None
    # the field's size is its criterion through its ramp
    fc = cfg.fields[0]
    np.testing.assert_array_equal(
        read_geotiff(out / "fields/channel.tif")[0],
        ramp(read_geotiff(out / "criteria/channel.tif")[0], fc.f_min, fc.f_max, fc.size_min,
             fc.size_max))
    with pytest.raises(ValueError, match=r"outputs \['sizes.tif'\]: not build outputs"):
        build(cfg, tmp_path / "other", outputs=["size.tif", "sizes.tif"])
    assert not (tmp_path / "other").exists()


def test_failed_build_leaves_no_partial_output(tmp_path, monkeypatch):
    cfg = channel_config(tmp_path)
    out = tmp_path / "out"
    import rasterfield.io.pos as pos

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(pos, "write_pos", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        build(cfg, out)
    assert list(out.rglob("*")) == []


@pytest.mark.parametrize("which", ["criterion", "figure"])
def test_a_writer_failing_on_the_writer_thread_fails_the_build_and_leaves_nothing(
        tmp_path, monkeypatch, which):
    """The criterion GeoTIFFs and size.png are written on a second thread: an error there is
    the build's error, raised before anything is committed."""
    cfg = channel_config(tmp_path)
    out = tmp_path / "out"
    import rasterfield.io.geotiff as geotiff
    import rasterfield.plot as plot

    if which == "criterion":
        real = geotiff.write_geotiff

        def broken(path, *args, **kwargs):
            if "criteria" in str(path):
                raise RuntimeError("criterion writer broke")
            return real(path, *args, **kwargs)

        monkeypatch.setattr(geotiff, "write_geotiff", broken)
    else:
        def broken(*args, **kwargs):
            raise RuntimeError("figure writer broke")

        monkeypatch.setattr(plot, "plot_size", broken)
    with pytest.raises(RuntimeError, match=f"{which} writer broke"):
        build(cfg, out)
    assert list(out.rglob("*")) == []


def test_cli_build_reports_bad_config_and_exits_2(tmp_path, capsys):
    (tmp_path / "c.toml").write_text("[grid]\ncrs = 'EPSG:32634'\n")
    assert main(["build", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "exactly one of 'bounds'" in capsys.readouterr().err


def test_demo_runs_end_to_end(tmp_path, capsys):
    assert main(["-q", "demo", "--out", str(tmp_path / "demo")]) == 0
    printed = capsys.readouterr().out
    assert "euripus" in printed and "islands" in printed
    report = json.loads((tmp_path / "demo" / "build.json").read_text())
    sizes = {f["name"]: f for f in report["fields"]}
    assert sizes["euripus"]["size_min"] < sizes["coast"]["size_min"]
    assert sizes["islands"]["colours"] >= 2
    assert report["coastlines"]["kept"] + report["islands"]["dropped"] > 100


def test_bathymetry_fields_from_config_follow_closed_forms(tmp_path):
    # a shelf deepening eastwards, 5 m to 105 m, with a strip of land in the west
    from rasterio.transform import from_origin

    nx, ny, res = 200, 50, 50.0
    x = (np.arange(nx) + 0.5) * res
    depth = np.tile(5.0 + 100.0 * x / (nx * res), (ny, 1)).astype(np.float32)
    depth[:, :10] = -3.0
    with rasterio.open(tmp_path / "dem.tif", "w", driver="GTiff", width=nx, height=ny,
                       count=1, dtype="float32", crs="EPSG:32634",
                       transform=from_origin(0.0, ny * res, res, res)) as dst:
        dst.write(depth, 1)
    grid = {"crs": "EPSG:32634", "bounds": [0.0, 0.0, nx * res, ny * res], "resolution": res}
    fields = [{"name": "waves", "criterion": "wavelength", "lambda_min": 10000.0, "n": 20,
               "h_ref": 100.0, "f_min": 0.0, "f_max": 5000.0, "size_min": 100.0,
               "size_max": 5000.0},
              {"name": "slope", "criterion": "hessian", "h_ref": 100.0, "f_min": 0.0,
               "f_max": 5000.0, "size_min": 100.0, "size_max": 5000.0}]
    cfg = load_config(write_config(tmp_path / "c.toml", grid, fields=fields,
                                   extra='\n[bathymetry]\npath = "dem.tif"\n'))
    result = size_grid(cfg, keep_fields=True)
    waves, slope = result.fields
    wet = np.s_[:, 12:]
    expected = 10000.0 / 20 * np.sqrt(100.0 / depth[wet])
    np.testing.assert_allclose(waves.criterion[wet], expected, rtol=1e-4)
    assert np.isnan(waves.criterion[:, :10]).all() and (waves.size[:, :10] == 5000.0).all()
    assert waves.info["depth"]["dry"] == 10 * ny
    assert np.isinf(slope.criterion[5:-5, 15:-5]).all()  # a plane has no curvature


def test_an_islet_too_small_for_the_mesh_leaves_no_refinement_around_it(tmp_path):
    """The mesher drops islands under 4 s^2; the build drops them first, so the size field is
    not refined around an islet the mesh does not have (issue 13: one set of islands)."""
    from rasterfield.meshing import run_mesh

    islet = shapely.Point(2500, 2500).buffer(30)  # 2,800 m^2 against 4 s^2 = 40,000 m^2 at s = 100
    shore = shapely.box(-1000, -1000, 6000, 500)  # land south of y = 500
    write_coast(tmp_path / "c.gpkg", [shore, islet], ["shore", "islet"])
    ramp_ = {"f_min": 0.0, "f_max": 2000.0, "size_min": 100.0, "size_max": 500.0}
    cfg = load_config(write_config(
        tmp_path / "c.toml", {"crs": "EPSG:32634", "bounds": [0.0, 0.0, 5000.0, 5000.0],
                              "resolution": 50.0},
        {"path": "c.gpkg", "id": "name"}, {}, [{"name": "coast", "criterion": "proximity",
                                                **ramp_}]))
    report = build(cfg, tmp_path / "out")
    assert report["islands"]["dropped_ids"] == ["islet"] and report["islands"]["settled"]
    size, grid = read_geotiff(tmp_path / "out" / "size.tif")
    xs, ys = np.meshgrid(grid.x, grid.y)
    # the analytic field of the shore alone: the ramp of the distance to y = 500
    expected = np.clip(100.0 + np.abs(ys - 500.0) * 400.0 / 2000.0, 100.0, 500.0)
    near_islet = np.hypot(xs - 2500, ys - 2500) < 600
    np.testing.assert_allclose(size[near_islet], expected[near_islet], atol=0.71 * 50 * 0.2 + 1e-3)
    mesh = run_mesh(cfg, tmp_path / "out")
    assert mesh["build_reused"] and mesh["islands_dropped_by_build"] == 1
    assert mesh["geometry"]["islands_dropped"] == 0 and mesh["geometry"]["islands_kept"] == 0


def test_no_figures_leaves_out_every_png_and_no_stale_one(tmp_path):
    """``--no-figures``: build and mesh write everything but the PNGs, and a mesh.png of an
    earlier run in the folder does not survive a mesh without figures (it would show another
    mesh)."""
    write_coast(tmp_path / "coast.gpkg", [shapely.Point(0, 0).buffer(800, quad_segs=16)],
                ["isle"])
    grid = {"crs": "EPSG:32634", "bounds": [-3000.0, -3000.0, 3000.0, 3000.0],
            "resolution": 100.0}
    f = {"name": "coast", "criterion": "proximity", "f_min": 0.0, "f_max": 2000.0,
         "size_min": 100.0, "size_max": 400.0}
    cfg = str(write_config(tmp_path / "c.toml", grid, {"path": "coast.gpkg", "id": "name"}, {},
                           [f]))
    built = tmp_path / "b"
    assert main(["-q", "build", cfg, "--out", str(built), "--no-figures"]) == 0
    assert (built / "size.tif").exists() and not list(built.rglob("*.png"))
    meshed = tmp_path / "m"
    assert main(["-q", "mesh", cfg, "--out", str(meshed)]) == 0
    assert (meshed / "mesh.png").exists() and (meshed / "size.png").exists()
    assert main(["-q", "mesh", cfg, "--out", str(meshed), "--no-figures"]) == 0
    report = json.loads((meshed / "mesh.json").read_text())
    assert report["build_reused"] and report["triangles"] > 100
    assert not (meshed / "mesh.png").exists()
    assert (meshed / "size.png").exists()  # the reused build's own figure
