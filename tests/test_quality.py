"""Triangle quality from coordinates: gamma and angles against hand-computed triangles and
against gmsh's own gamma."""

from __future__ import annotations

import gmsh
import numpy as np
import pytest

from rasterfield.quality import quality_report, triangle_angles, triangle_gamma

SQRT3 = np.sqrt(3.0)


def tri(*points):
    return np.array(points, np.float64), np.array([[0, 1, 2]])


@pytest.mark.parametrize("points, gamma", [
    # equilateral: r = a / (2 sqrt 3), R = a / sqrt 3, 2 r / R = 1
    (((0, 0), (2, 0), (1, SQRT3)), 1.0),
    # 3-4-5: r = (3 + 4 - 5) / 2 = 1, R = 5 / 2, 2 r / R = 0.8
    (((0, 0), (4, 0), (0, 3)), 0.8),
    # right isosceles 1-1-sqrt2: r = (2 - sqrt2) / 2, R = sqrt2 / 2, 2 r / R = 2 sqrt2 - 2
    (((0, 0), (1, 0), (0, 1)), 2 * np.sqrt(2) - 2),
    # isosceles with apex 120 degrees, sides 1, 1, sqrt3: r = (2 - sqrt3) / 2 * tan 30 ...
    # 2 r / R = (b + c - a)(c + a - b)(a + b - c) / (a b c) = (2 - sqrt3) * sqrt3 * sqrt3 / sqrt3
    (((0, 0), (SQRT3, 0), (SQRT3 / 2, 0.5)), (2 - SQRT3) * SQRT3),
    # collinear and repeated nodes: degenerate
    (((0, 0), (1, 0), (3, 0)), 0.0),
    (((0, 0), (0, 0), (3, 1)), 0.0),
])
def test_gamma_of_hand_computed_triangles(points, gamma):
    xy, t = tri(*points)
    assert triangle_gamma(xy, t)[0] == pytest.approx(gamma, abs=1e-12)


def test_gamma_ignores_orientation_translation_and_scale():
    xy, t = tri((0, 0), (4, 0), (0, 3))
    moved = 1e3 * xy[::-1] + [6.5e5, 4.2e6]
    assert triangle_gamma(moved, t)[0] == pytest.approx(0.8, abs=1e-9)


def test_angles_of_a_3_4_5_triangle_and_of_a_thin_sliver():
    xy, t = tri((0, 0), (4, 0), (0, 3))
    expected = [90.0, np.degrees(np.arctan2(3, 4)), np.degrees(np.arctan2(4, 3))]
    assert triangle_angles(xy, t)[0] == pytest.approx(expected, abs=1e-12)
    # apex angle 2 atan(1e-6): the law of cosines would lose it to rounding
    xy, t = tri((0, 0), (1, 1e-6), (1, -1e-6))
    assert triangle_angles(xy, t)[0, 0] == pytest.approx(np.degrees(2 * np.arctan(1e-6)),
                                                         rel=1e-9)
    assert triangle_angles(xy, t)[0].sum() == pytest.approx(180.0)


def test_gamma_equals_gmsh_gamma_on_a_mesh(session):
    gmsh.model.add("q")
    occ = gmsh.model.occ
    occ.addDisk(0, 0, 0, 3, 1)
    occ.cut([(2, 1)], [(2, occ.addRectangle(0.2, -0.4, 0, 2, 0.05))])
    occ.synchronize()
    gmsh.option.setNumber("Mesh.MeshSizeMax", 0.2)
    gmsh.option.setNumber("Mesh.Algorithm", 5)
    gmsh.model.mesh.generate(2)
    tags, coords, _ = gmsh.model.mesh.getNodes()
    lookup = np.zeros(int(tags.max()) + 1, np.int64)
    lookup[tags.astype(np.int64)] = np.arange(len(tags))
    tri_tags, nodes = gmsh.model.mesh.getElementsByType(2)
    triangles = lookup[nodes.astype(np.int64)].reshape(-1, 3)
    theirs = gmsh.model.mesh.getElementQualities(tri_tags, "gamma")
    mine = triangle_gamma(coords.reshape(-1, 3)[:, :2], triangles)
    assert theirs.min() < 0.9  # a thin slot: the mesh has some poor triangles to compare
    np.testing.assert_allclose(mine, theirs, atol=1e-9)


def test_report_counts_triangles_below_the_threshold_and_locates_the_worst():
    xy = np.array([[0, 0], [2, 0], [1, SQRT3], [10, 0], [14, 0], [10, 3], [20, 0], [21, 0],
                   [20.5, 0.01]], np.float64)
    triangles = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    q = quality_report(xy, triangles, threshold=0.85)
    assert q["below"] == 2 and q["triangles"] == 3
    assert q["min_gamma"] == pytest.approx(triangle_gamma(xy, triangles[2:])[0])
    # the sliver's smallest angle is at its two base corners: atan(0.01 / 0.5)
    assert q["smallest_angle_deg"] == pytest.approx(np.degrees(np.arctan2(0.01, 0.5)))
    assert [w["x"] for w in q["worst"]] == pytest.approx([20.5, 34 / 3])
    assert q["worst"][1]["gamma"] == pytest.approx(0.8)


def test_report_of_no_triangles_is_refused():
    with pytest.raises(ValueError, match="no"):
        quality_report(np.zeros((0, 2)), np.zeros((0, 3), np.int64))
