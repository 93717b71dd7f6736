"""Figures: files written, no pyplot, and what a reader sees checked on the returned Figure
against analytic geometry (circumradii, land and holes, the central meridian)."""

import subprocess
import sys
import textwrap

import numpy as np
import pytest
import shapely
from matplotlib.image import AxesImage
from matplotlib.patches import PathPatch

from rasterfield.coastlines import Coastlines
from rasterfield.grid import Grid, stereographic_crs
from rasterfield.plot import LAND, plot_compare, plot_mesh, plot_size

PNG = b"\x89PNG\r\n\x1a\n"


def _utm_grid(ny=200, nx=300, res=100.0):
    return Grid(500_000.0, 4_200_000.0, res, (ny, nx), "EPSG:32634")


def _island_with_lake(grid):
    cx, cy = grid.xmin + 0.5 * grid.nx * grid.resolution, grid.ymax - 0.5 * grid.ny * grid.resolution
    outer = shapely.Point(cx, cy).buffer(6000)
    island = shapely.Polygon(outer.exterior, [shapely.Point(cx, cy).buffer(2000).exterior])
    return (Coastlines(["isle"], np.array([island.boundary], dtype=object),
                       np.array([island], dtype=object)), cx, cy)


def _pixel_rgb(fig, ax, x, y):
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    px, py = ax.transData.transform((x, y))
    return rgba[int(rgba.shape[0] - py), int(px), :3] / 255.0


def test_importing_and_plotting_never_loads_pyplot(tmp_path):
    script = textwrap.dedent(f"""
        import sys
        import numpy as np
        import rasterfield.plot as plot
        assert "matplotlib" not in sys.modules, "import rasterfield.plot loaded matplotlib"
        from rasterfield.grid import Grid
        grid = Grid(0.0, 1000.0, 10.0, (100, 100), "EPSG:32634")
        plot.plot_size({str(tmp_path / "s.png")!r}, np.full(grid.shape, 50.0), grid)
        assert "matplotlib" in sys.modules
        assert "matplotlib.pyplot" not in sys.modules, "pyplot was imported"
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "s.png").read_bytes()[:8] == PNG


def test_size_map_is_log10_km_with_land_grey_and_lake_open(tmp_path):
    grid = _utm_grid()
    size = np.full(grid.shape, 2000.0)
    size[:, 10] = 100.0  # a one-cell strait
    coast, cx, cy = _island_with_lake(grid)
    fig = plot_size(tmp_path / "size.png", size, grid, coast, max_pixels=100)
    assert (tmp_path / "size.png").read_bytes()[:8] == PNG
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (km)" and ax.get_ylabel() == "y (km)"
    assert fig.axes[1].get_ylabel() == "log10 size (km)"
    assert ax.get_title().startswith("Mesh size: 0.1 to 2 km; 300 x 200 cells of 0.1 km")
    assert "minimum of 3 x 3 blocks" in ax.get_title()
    image = next(a for a in ax.get_children() if isinstance(a, AxesImage))
    shown = np.asarray(image.get_array())
    # 3 x 3 blocks: the strait (column 10) falls in block column 3 and keeps its 0.1 km
    assert shown.shape == (67, 100)
    np.testing.assert_allclose(shown[:, 3], np.log10(0.1))
    np.testing.assert_allclose(np.delete(shown, 3, axis=1), np.log10(2.0))
    assert ax.get_xlim() == (grid.bounds[0] / 1000, grid.bounds[2] / 1000)
    assert not any("\N{DEGREE SIGN}" in t.get_text() for t in ax.texts)  # UTM: no graticule
    grey = np.array([float(LAND)] * 3)
    land_rgb = _pixel_rgb(fig, ax, (cx + 4000) / 1000, cy / 1000)
    lake_rgb = _pixel_rgb(fig, ax, cx / 1000, cy / 1000)
    sea_rgb = _pixel_rgb(fig, ax, (cx + 9000) / 1000, cy / 1000)
    np.testing.assert_allclose(land_rgb, grey, atol=0.02)
    assert np.abs(lake_rgb - grey).max() > 0.1
    np.testing.assert_allclose(lake_rgb, sea_rgb, atol=0.02)
    assert sum(isinstance(p, PathPatch) for p in ax.patches) == 1


def test_stereographic_size_map_has_a_graticule_through_the_centre(tmp_path):
    crs = stereographic_crs(25.0, 38.0)
    grid = Grid(-200_000.0, 200_000.0, 2000.0, (200, 200), crs)
    fig = plot_size(tmp_path / "size.png", np.full(grid.shape, 5000.0), grid)
    ax = fig.axes[0]
    labels = {t.get_text() for t in ax.texts}
    assert "25\N{DEGREE SIGN}E" in labels and "38\N{DEGREE SIGN}N" in labels
    # the central meridian of a stereographic projection is the straight line x = 0
    lines = [line.get_xydata() for line in ax.get_lines()]
    assert any(np.abs(xy[:, 0]).max() < 1e-6 and np.ptp(xy[:, 1]) > 300 for xy in lines)
    # the 38 N parallel passes through the centre (25 E, 38 N), sampled every 0.5 km or so
    assert any(np.ptp(xy[:, 0]) > 300 and np.hypot(*xy.T).min() < 1.0 for xy in lines)
    central = next(t for t in ax.texts if t.get_text() == "25\N{DEGREE SIGN}E")
    assert abs(central.get_position()[0]) < 1e-6


def test_mesh_figure_colours_circumradius_in_km_and_shows_quality(tmp_path):
    crs = _utm_grid().crs
    leg = 3000.0  # m
    xy = np.array([[0, 0], [leg, 0], [0, leg], [leg, leg]], float) + (500_000, 4_000_000)
    triangles = np.array([[0, 1, 2], [1, 3, 2]])
    quality = np.array([0.2, 0.9])
    fig = plot_mesh(tmp_path / "mesh.png", xy, triangles, crs, quality=quality)
    assert (tmp_path / "mesh.png").read_bytes()[:8] == PNG
    ax, hist = fig.axes[0], fig.axes[1]
    assert ax.get_title() == "Mesh: 2 triangles; grey: land, not meshed"
    assert ax.get_xlabel() == "x (km)"
    assert any(a.get_ylabel() == "log10 circumradius (km)" for a in fig.axes[2:])
    colours = ax.collections[0].get_array()
    # right isosceles triangle: circumradius = half the hypotenuse
    np.testing.assert_allclose(colours, np.log10(leg * np.sqrt(2) / 2 / 1000))
    assert hist.get_xlabel() == "gamma (1 = equilateral)"
    assert hist.get_title() == "Element quality: min 0.200, mean 0.550"
    assert any(t.get_text() == "1 below 0.3 (50.00%)" for t in hist.texts)
    assert any(np.allclose(line.get_xdata(), 0.3) for line in hist.get_lines())


def test_mesh_figure_without_quality_has_one_panel(tmp_path):
    crs = _utm_grid().crs
    xy = np.array([[0, 0], [1000, 0], [0, 1000]], float)
    fig = plot_mesh(tmp_path / "mesh.png", xy, np.array([[0, 1, 2]]), crs)
    assert len(fig.axes) == 2  # the map and its colour bar


@pytest.mark.parametrize("outlier", [True, False])
def test_compare_histogram_says_when_it_is_clipped(tmp_path, outlier):
    grid = _utm_grid(50, 60)
    rng = np.random.default_rng(0)
    pts = np.column_stack([np.tile(grid.x, grid.ny), np.repeat(grid.y, grid.nx)])
    if outlier:
        e = rng.uniform(-0.3, 0.3, grid.size)
        e[17] = 14.5
    else:  # the 99.9th percentile of |e| is its maximum: nothing is clipped
        e = rng.choice([-0.2, 0.1, 0.2], grid.size)
    fig = plot_compare(tmp_path / "compare.png", pts, {"proximity": e}, grid,
                       lattice=grid.shape)
    assert (tmp_path / "compare.png").read_bytes()[:8] == PNG
    hist = next(a for a in fig.axes if a.get_xlabel() == "raster - exact (pixels)")
    lim = np.percentile(np.abs(e), 99.9)
    assert (np.abs(e).max() > lim) == outlier
    if outlier:
        assert "clipped at +-" in hist.get_title() and "worst |error| 14.5 px" in hist.get_title()
        beyond = int(np.count_nonzero(np.abs(e) > lim))
        assert f"{beyond:,} points beyond" in hist.get_title()
        assert "worst 14.5 px" in fig.axes[0].get_title()
    else:
        assert hist.get_title() == "all errors"
    assert fig.axes[0].get_xlabel() == "x (km)"


def test_triangle_image_matches_the_triangle_finder_at_every_pixel_centre():
    # reference: matplotlib's trapezoid-map triangle finder at each pixel centre
    from matplotlib.tri import Triangulation
    from scipy.spatial import Delaunay

    from rasterfield.plot import triangle_image

    rng = np.random.default_rng(3)
    xy = np.vstack([rng.uniform(0, 50, (400, 2)), [[0, 0], [50, 0], [0, 50], [50, 50]]])
    xy[:, 1] *= 0.6  # a 50 x 30 box
    triangles = Delaunay(xy).simplices
    values = rng.uniform(0, 1, len(triangles))
    # beyond the mesh: NaN there; no pixel centre on a vertex or an edge (a tie)
    box, shape = (-5.13, -3.07, 55.21, 33.11), (90, 150)
    image = triangle_image(xy, triangles, values, box, shape, chunk=500)  # many chunks
    cx = box[0] + (np.arange(shape[1]) + 0.5) * (box[2] - box[0]) / shape[1]
    cy = box[3] - (np.arange(shape[0]) + 0.5) * (box[3] - box[1]) / shape[0]
    gx, gy = np.meshgrid(cx, cy)
    found = Triangulation(xy[:, 0], xy[:, 1], triangles).get_trifinder()(gx, gy)
    expected = np.where(found >= 0, values[found], np.nan)
    assert np.isnan(image).sum() == np.isnan(expected).sum() > 0
    agree = np.isclose(image, expected) | (np.isnan(image) & np.isnan(expected))
    assert agree.all()


def test_edge_image_holds_each_edge_s_length_in_the_pixels_it_crosses():
    from rasterfield.plot import edge_image

    # pixels of 1 x 1 over (0, 0, 20, 10); a triangle with a horizontal edge along y = 7.5
    # (row 2) from x = 2 to 12, a vertical one along x = 12.5 (column 12) down to y = 2.5 and
    # the diagonal between them
    xy = np.array([[2.0, 7.5], [12.5, 7.5], [12.5, 2.5]])
    image = edge_image(xy, np.array([[0, 1, 2]]), (0.0, 0.0, 20.0, 10.0), (10, 20))
    lengths = [10.5, 5.0, np.hypot(10.5, 5.0)]
    assert image.sum() == pytest.approx(sum(lengths))
    assert image[2, :12].sum() > 9.5                      # the horizontal edge's row
    assert image[3:7, 12].sum() == pytest.approx(4.0, abs=0.6)  # the vertical one's column
    assert image[:2].sum() == 0 and image[8:].sum() == 0  # nothing beyond the triangle


def test_a_large_mesh_is_drawn_as_an_image_of_its_triangles(tmp_path):
    crs = _utm_grid().crs
    n = 60  # a 60 x 60 lattice of squares, each cut in two: 7,200 right isosceles triangles
    leg = 500.0
    gx, gy = np.meshgrid(np.arange(n + 1), np.arange(n + 1))
    xy = np.column_stack([gx.ravel(), gy.ravel()]) * leg + (500_000, 4_000_000)
    k = (gy[:-1, :-1] * (n + 1) + gx[:-1, :-1]).ravel()
    triangles = np.vstack([np.column_stack([k, k + 1, k + n + 1]),
                           np.column_stack([k + 1, k + n + 2, k + n + 1])])
    fig = plot_mesh(tmp_path / "mesh.png", xy, triangles, crs, edges_below=1000)
    ax = fig.axes[0]
    image = next(a for a in ax.get_children() if isinstance(a, AxesImage))
    data = np.asarray(image.get_array())
    # every pixel is inside the square mesh: all coloured by the one circumradius
    assert data.shape[0] > 100 and data.shape[1] > 100
    np.testing.assert_allclose(data, np.log10(leg * np.sqrt(2) / 2 / 1000))
    assert not ax.collections or not any(c.get_array() is not None for c in ax.collections)
