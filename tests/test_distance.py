import os
import subprocess
import sys

import numba
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import ndimage, spatial

from rasterfield import _fh
from rasterfield.distance import distance, nearest_distinct, nearest_point
from rasterfield.grid import Grid

GRID = Grid.from_bounds([0, 0, 1, 1], 1.0, "EPSG:32634")


def grid_of(shape, res=1.0):
    return Grid(0.0, shape[0] * res, res, shape, GRID.crs)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(ny=st.integers(1, 70), nx=st.integers(1, 70), density=st.floats(0.001, 0.3),
       seed=st.integers(0, 2**16))
def test_distance_matches_scipy_edt(ny, nx, density, seed):
    mask = np.random.default_rng(seed).random((ny, nx)) < density
    if not mask.any():
        mask[ny // 2, nx // 2] = True
    ref = ndimage.distance_transform_edt(~mask) * 2.5
    got = distance(mask, grid_of((ny, nx), 2.5))
    assert got.dtype == np.float32
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-4)


def test_distance_of_empty_mask_is_inf():
    assert np.isinf(distance(np.zeros((5, 7), bool), grid_of((5, 7)))).all()


def test_distance_from_single_source_is_euclidean_in_crs_units():
    mask = np.zeros((41, 61), bool)
    mask[10, 50] = True
    rows, cols = np.indices(mask.shape)
    ref = np.hypot(rows - 10, cols - 50) * 100.0
    np.testing.assert_allclose(distance(mask, grid_of(mask.shape, 100.0)), ref, rtol=1e-6)


def test_nearest_point_index_is_a_nearest_source():
    rng = np.random.default_rng(3)
    mask = rng.random((120, 90)) < 0.01
    d, index = nearest_point(mask, grid_of(mask.shape))
    rows, cols = np.indices(mask.shape)
    assert mask.ravel()[index.ravel()].all()
    via_index = np.hypot(index // 90 - rows, index % 90 - cols)
    ref = ndimage.distance_transform_edt(~mask)
    np.testing.assert_allclose(via_index, ref, atol=1e-5)
    np.testing.assert_allclose(d, ref, atol=1e-4)


def sparse_mask_with_empty_column_blocks(shape, seed):
    """~0.2% sources, none in a band of columns wider than a column block, so whole blocks of
    the column pass see no source, and every row's envelope spans several blocks."""
    mask = np.random.default_rng(seed).random(shape) < 0.002
    mask[:, 300:300 + 2 * _fh._BLOCK] = False
    mask[shape[0] // 2, 0] = True
    return mask


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_distance_split_into_column_and_row_blocks_matches_scipy_edt(threads, monkeypatch):
    monkeypatch.setattr(numba, "get_num_threads", lambda: threads)
    mask = sparse_mask_with_empty_column_blocks((413, 1300), threads)
    ref = ndimage.distance_transform_edt(~mask)
    got = distance(mask, grid_of(mask.shape))
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-4)


@pytest.mark.parametrize("threads", [1, 3])
def test_nearest_point_split_into_blocks_is_a_nearest_source(threads, monkeypatch):
    monkeypatch.setattr(numba, "get_num_threads", lambda: threads)
    mask = sparse_mask_with_empty_column_blocks((301, 1100), 7 + threads)
    d, index = nearest_point(mask, grid_of(mask.shape))
    rows, cols = np.indices(mask.shape)
    assert mask.ravel()[index.ravel()].all()
    via_index = np.hypot(index // mask.shape[1] - rows, index % mask.shape[1] - cols)
    ref = ndimage.distance_transform_edt(~mask)
    np.testing.assert_allclose(via_index, ref, atol=1e-5)
    np.testing.assert_allclose(d, ref, atol=1e-4)


def test_distance_of_non_contiguous_non_bool_mask_matches_scipy_edt():
    mask = np.random.default_rng(5).random((90, 300)) < 0.01
    ref = ndimage.distance_transform_edt(~mask.T)
    got = distance(mask.astype(np.uint8).T, grid_of(mask.T.shape))  # a Fortran-order view
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-4)


def test_each_kernel_compiles_one_specialisation_for_distances_and_features():
    mask = np.random.default_rng(6).random((40, 50)) < 0.05
    distance(mask, grid_of(mask.shape))
    nearest_point(mask[:, ::2], grid_of((40, 25)))
    distance(mask.astype(np.int8).T, grid_of((50, 40)))
    assert len(_fh._column_pass.signatures) == 1
    assert len(_fh._row_pass.signatures) == 1


def test_distance_of_a_3d_mask_is_refused_with_its_shape():
    with pytest.raises(ValueError, match=r"2D mask, not one of shape \(2, 3, 4\)"):
        _fh.edt(np.zeros((2, 3, 4), bool))


def test_import_rasterfield_does_not_import_the_numba_transform():
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    code = "import sys, rasterfield; assert 'rasterfield._fh' not in sys.modules, 'imported'"
    subprocess.run([sys.executable, "-c", code], check=True, env=env)


def brute_force_distinct(labels):
    """Nearest and nearest-different-label distance by a kd-tree over source cell centres."""
    src = np.argwhere(labels > 0)
    lab = labels[labels > 0]
    cells = np.indices(labels.shape).reshape(2, -1).T
    tree = spatial.cKDTree(src)
    d1, i1 = tree.query(cells)
    d2 = np.full(len(cells), np.inf)
    for k in np.unique(lab):
        other = spatial.cKDTree(src[lab != k])
        mine = lab[i1] == k
        d2[mine] = other.query(cells[mine])[0]
    return d1.reshape(labels.shape), d2.reshape(labels.shape)


def random_islands(shape, k, seed):
    rng = np.random.default_rng(seed)
    labels = np.zeros(shape, np.int32)
    rows, cols = np.indices(shape)
    for label in range(1, k + 1):
        cy, cx = rng.integers(0, shape[0]), rng.integers(0, shape[1])
        r = rng.uniform(0.5, 6)
        ring = np.abs(np.hypot(rows - cy, cols - cx) - r) < 0.75
        labels[ring & (labels == 0)] = label
    return labels


@pytest.mark.parametrize("k,seed", [(2, 0), (7, 1), (60, 2), (150, 3)])
def test_nearest_distinct_matches_brute_force(k, seed):
    labels = random_islands((150, 170), k, seed)
    d1, d2, info = nearest_distinct(labels.copy(), grid_of(labels.shape, 10.0))
    ref1, ref2 = brute_force_distinct(labels)
    np.testing.assert_allclose(d1, ref1 * 10.0, rtol=1e-5, atol=1e-3)
    np.testing.assert_allclose(d2, ref2 * 10.0, rtol=1e-5, atol=1e-3)
    assert info["coastlines"] == len(np.unique(labels[labels > 0]))
    assert info["colours"] <= 8


def test_nearest_distinct_counts_a_shared_cell_as_the_other_coastline():
    labels = np.zeros((30, 30), np.int32)
    labels[5, 5:25] = 1
    labels[20, 5:25] = 2
    shared_index = np.array([5 * 30 + 10])  # coastline 2 also crosses cell (5, 10)
    d1, d2, _ = nearest_distinct(labels, grid_of(labels.shape), shared_index,
                                 np.array([2], np.int32))
    assert d2[5, 10] == 0.0
    assert d2[6, 10] == pytest.approx(1.0)
    assert d2[5, 5] == pytest.approx(np.hypot(0, 5))


def test_nearest_distinct_with_one_coastline_gives_inf_second_distance():
    labels = np.zeros((10, 10), np.int32)
    labels[3, 3] = 1
    _, d2, info = nearest_distinct(labels, grid_of(labels.shape))
    assert np.isinf(d2).all() and info["coastlines"] == 1


def test_coastline_seen_only_in_shared_cells_counts_as_distinct():
    labels = np.zeros((30, 30), np.int32)
    labels[5, 5:25] = 1
    labels[20, 5:25] = 2
    # coastline 3 lies under coastline 1 along part of row 5: every one of its cells is shared
    shared_index = 5 * 30 + np.arange(8, 12)
    d1, d2, info = nearest_distinct(labels, grid_of(labels.shape), shared_index,
                                    np.full(4, 3, np.int32))
    assert info["coastlines"] == 3
    assert d2[5, 10] == 0.0 and d2[6, 10] == pytest.approx(1.0)  # coastline 3 is right there
    assert d2[5, 20] == pytest.approx(9.0)  # nearest different from 1: coastline 3 at (5, 11)
