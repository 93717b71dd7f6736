"""The .pos view writer, checked on what gmsh reads back: probes, list data and a PostView field."""

import gmsh
import numpy as np
import pytest

from rasterfield.grid import Grid
from rasterfield.io import pos
from rasterfield.io.pos import write_pos

from gmsh_helpers import bilinear_between_centres, sample_background

CRS = "EPSG:32631"


def make_grid(ny, nx, res=10.0):
    return Grid.from_bounds((500_000.0, 4_000_000.0, 500_000.0 + nx * res,
                             4_000_000.0 + ny * res), res, CRS)


def smooth_sizes(grid):
    """A size field like the project's: a minimum plus the distance to a point (CRS units)."""
    cx, cy = np.meshgrid(grid.x, grid.y)
    xmin, ymin, xmax, ymax = grid.bounds
    return 20.0 + 0.5 * np.hypot(cx - (0.3 * xmin + 0.7 * xmax), cy - (0.6 * ymin + 0.4 * ymax))


def merged_view(path):
    gmsh.merge(str(path))
    (tag,) = gmsh.view.getTags()
    return tag


def probe(tag, x, y):
    return np.array([gmsh.view.probe(tag, a, b, 0.0)[0][0] for a, b in zip(x, y)])


def random_points(grid, n, seed):
    xmin, ymin, xmax, ymax = grid.bounds
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.uniform(xmin, xmax, n), [xmin, xmax, xmin, xmax]])
    y = np.concatenate([rng.uniform(ymin, ymax, n), [ymin, ymin, ymax, ymax]])
    return x, y


def quads_read_by_gmsh(tag):
    """The SQ records of a list view as gmsh holds them: (n, 16) = x[4], y[4], z[4], v[4]."""
    types, counts, data = gmsh.view.getListData(tag)
    assert list(types) == ["SQ"]
    return np.asarray(data[0]).reshape(counts[0], 16)


def max_rel_error_of_quads(quads, values, grid):
    """Largest |bilinear in the quad - reference| / reference over the nodes (cell centres and
    the grid-edge points level with them) inside or on the edge of each quad."""
    xmin, ymin, xmax, ymax = grid.bounds
    node_x = np.concatenate([[xmin], grid.x, [xmax]])
    node_y = np.concatenate([[ymin], grid.y[::-1], [ymax]])
    eps = 1e-6 * grid.resolution
    worst = 0.0
    for q in quads:
        xs, ys, vs = q[0:4], q[4:8], q[12:16]
        x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
        corner = {(a, b): v for a, b, v in zip(xs, ys, vs)}
        nx_ = node_x[(node_x >= x0 - eps) & (node_x <= x1 + eps)]
        ny_ = node_y[(node_y >= y0 - eps) & (node_y <= y1 + eps)]
        gx, gy = np.meshgrid(nx_, ny_)
        tx, ty = (gx - x0) / (x1 - x0), (gy - y0) / (y1 - y0)
        interp = ((1 - tx) * (1 - ty) * corner[x0, y0] + tx * (1 - ty) * corner[x1, y0]
                  + tx * ty * corner[x1, y1] + (1 - tx) * ty * corner[x0, y1])
        ref = bilinear_between_centres(values, grid, gx.ravel(), gy.ravel())
        worst = max(worst, float((np.abs(interp.ravel() - ref) / ref).max()))
    return worst


def test_uniform_view_equals_bilinear_interpolation_between_cell_centres(session, tmp_path):
    grid = make_grid(23, 37)
    values = np.random.default_rng(0).uniform(5.0, 25.0, grid.shape)
    report = write_pos(tmp_path / "size.pos", values, grid, adaptive=False)
    assert report["cells"] == 24 * 38
    assert report["max_rel_error"] == 0.0
    tag = merged_view(tmp_path / "size.pos")
    x, y = random_points(grid, 2000, seed=1)
    np.testing.assert_allclose(probe(tag, x, y), bilinear_between_centres(values, grid, x, y),
                               rtol=1e-6)


@pytest.mark.parametrize("axis", ["x", "y"])
def test_field_varying_along_one_axis_only_comes_out_along_that_axis(session, tmp_path, axis):
    grid = make_grid(31, 17)
    xmin, ymin, _, _ = grid.bounds
    cx, cy = np.meshgrid(grid.x, grid.y)
    values = 8.0 + 0.05 * ((cx - xmin) if axis == "x" else (cy - ymin))
    write_pos(tmp_path / "size.pos", values, grid, adaptive=False)
    tag = merged_view(tmp_path / "size.pos")
    x, y = random_points(grid, 500, seed=2)
    xc, yc = np.clip(x, grid.x[0], grid.x[-1]), np.clip(y, grid.y[-1], grid.y[0])
    expected = 8.0 + 0.05 * ((xc - xmin) if axis == "x" else (yc - ymin))
    np.testing.assert_allclose(probe(tag, x, y), expected, rtol=1e-9)


def test_adaptive_view_stays_within_tolerance_of_bilinear_interpolation(session, tmp_path):
    grid = make_grid(90, 120)
    values = smooth_sizes(grid)
    report = write_pos(tmp_path / "size.pos", values, grid, tolerance=0.01)
    assert report["cells"] < report["grid_cells"]
    tag = merged_view(tmp_path / "size.pos")
    x, y = random_points(grid, 3000, seed=3)
    ref = bilinear_between_centres(values, grid, x, y)
    rel = np.abs(probe(tag, x, y) - ref) / ref
    assert rel.max() <= 0.01 * (1 + 1e-9)
    assert rel.max() > 1e-4  # the blocks really were merged


def test_adaptive_view_of_smooth_field_has_ten_times_fewer_cells(tmp_path):
    grid = make_grid(300, 256)
    report = write_pos(tmp_path / "size.pos", smooth_sizes(grid), grid, tolerance=0.01)
    assert report["cells"] * 10 <= report["grid_cells"]
    assert report["max_rel_error"] <= 0.01


@pytest.mark.parametrize("shape", [(1, 1), (1, 9), (7, 1), (33, 17), (64, 64), (100, 37)])
def test_reported_max_rel_error_equals_recomputation_over_the_quads_gmsh_read(
        session, tmp_path, shape):
    grid = make_grid(*shape)
    rng = np.random.default_rng(4)
    values = smooth_sizes(grid) * rng.uniform(0.995, 1.005, grid.shape)
    report = write_pos(tmp_path / "size.pos", values, grid, tolerance=0.02)
    quads = quads_read_by_gmsh(merged_view(tmp_path / "size.pos"))
    assert len(quads) == report["cells"]
    assert report["grid_cells"] == grid.size
    # the quads tile grid.bounds
    xmin, ymin, xmax, ymax = grid.bounds
    area = np.ptp(quads[:, 0:4], axis=1) * np.ptp(quads[:, 4:8], axis=1)
    assert area.sum() == pytest.approx((xmax - xmin) * (ymax - ymin), rel=1e-12)
    assert quads[:, 0:4].min() >= xmin and quads[:, 0:4].max() <= xmax
    assert quads[:, 4:8].min() >= ymin and quads[:, 4:8].max() <= ymax
    assert report["max_rel_error"] <= 0.02
    assert report["max_rel_error"] == pytest.approx(max_rel_error_of_quads(quads, values, grid),
                                                    rel=1e-9, abs=1e-15)


def test_writing_in_small_pieces_keeps_the_report_exact(session, tmp_path, monkeypatch):
    """The piecewise path (quads written in chunks) that only grids of thousands of cells
    reach, forced on a small grid."""
    monkeypatch.setattr(pos, "_WRITE_CHUNK", 7)
    grid = make_grid(33, 50)
    values = smooth_sizes(grid)
    report = write_pos(tmp_path / "size.pos", values, grid, tolerance=0.01)
    quads = quads_read_by_gmsh(merged_view(tmp_path / "size.pos"))
    assert len(quads) == report["cells"] > 7
    assert report["max_rel_error"] == pytest.approx(max_rel_error_of_quads(quads, values, grid),
                                                    rel=1e-9)
    assert report["max_rel_error"] <= 0.01


def test_constant_field_is_a_single_quadrangle(tmp_path):
    grid = make_grid(45, 71)
    report = write_pos(tmp_path / "size.pos", np.full(grid.shape, 300.0), grid, tolerance=0.0)
    assert report["cells"] == 1
    assert report["max_rel_error"] == 0.0


def test_postview_background_field_gives_the_mesher_the_interpolated_sizes(session, tmp_path):
    grid = make_grid(60, 80)
    values = smooth_sizes(grid)
    write_pos(tmp_path / "size.pos", values, grid, tolerance=0.01)
    tag = merged_view(tmp_path / "size.pos")

    def add_field():
        field = gmsh.model.mesh.field.add("PostView")
        gmsh.model.mesh.field.setNumber(field, "ViewTag", tag)
        return field

    samples = sample_background(grid.bounds, add_field)
    x, y, size = np.array(samples).T
    assert len(x) > 1000
    ref = bilinear_between_centres(values, grid, x, y)
    assert (np.abs(size - ref) / ref).max() <= 0.01 * (1 + 1e-9)


def test_file_layout_matches_the_legacy_binary_format(tmp_path):
    grid = make_grid(3, 4)
    report = write_pos(tmp_path / "size.pos", np.full(grid.shape, 7.0), grid, adaptive=False)
    raw = (tmp_path / "size.pos").read_bytes()
    lines = raw.split(b"\n", 5)
    assert lines[:4] == [b"$PostFormat", b"1.3 1 8", b"$EndPostFormat", b"$View"]
    counts = lines[4].split()
    assert counts[0] == b"size" and len(counts) == 30
    assert counts[1] == b"1" and int(counts[11]) == report["cells"] == 20
    assert sum(int(c) for c in counts[1:]) == 21
    body = lines[5]
    assert np.frombuffer(body, "<i4", 1)[0] == 1
    assert body[4 + 8 + 20 * 128:] == b"\n$EndView\n"
    assert report["bytes"] == len(raw)


def test_view_name_with_spaces_is_kept(session, tmp_path):
    grid = make_grid(3, 3)
    write_pos(tmp_path / "size.pos", np.ones(grid.shape), grid, name="mesh size")
    tag = merged_view(tmp_path / "size.pos")
    assert gmsh.view.option.getString(tag, "Name") == "mesh size"


@pytest.mark.parametrize("bad, count_text", [
    (np.nan, "2 cells are NaN, 0 infinite and 0 <= 0"),
    (np.inf, "0 cells are NaN, 2 infinite and 0 <= 0"),
    (0.0, "0 cells are NaN, 0 infinite and 2 <= 0"),
    (-3.0, "0 cells are NaN, 0 infinite and 2 <= 0"),
])
def test_bad_sizes_raise_naming_the_count_and_leave_no_file(tmp_path, bad, count_text):
    grid = make_grid(6, 9)
    values = np.full(grid.shape, 10.0)
    values[0, 0] = values[4, 7] = bad
    with pytest.raises(ValueError, match=count_text):
        write_pos(tmp_path / "size.pos", values, grid)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("tolerance", [-0.01, np.nan, np.inf])
def test_bad_tolerance_raises(tmp_path, tolerance):
    grid = make_grid(6, 9)
    with pytest.raises(ValueError, match="tolerance"):
        write_pos(tmp_path / "size.pos", np.ones(grid.shape), grid, tolerance=tolerance)
    assert list(tmp_path.iterdir()) == []


def test_view_with_more_quadrangles_than_gmsh_can_count_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(pos, "_MAX_SQ", 35)
    grid = make_grid(5, 5)
    with pytest.raises(ValueError, match="36 quadrangles"):
        write_pos(tmp_path / "size.pos", np.ones(grid.shape), grid, adaptive=False)
    assert list(tmp_path.iterdir()) == []
