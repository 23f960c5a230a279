"""Nearest reconstructed point to each ground-truth sample: exact, the same answer brute force gives."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from colmap_bridge.evaluate.nearest import NearestPoints


def clustered_cloud(rng, n=3000):
    """Points in a few tight clumps and a thin sheet plus duplicates: boxes of every shape, ties."""
    clumps = rng.normal(size=(5, 3)) * 40
    pts = [clumps[rng.integers(0, 5, n // 2)] + rng.normal(0, 0.5, (n // 2, 3))]
    sheet = rng.uniform(-30, 30, (n // 2, 3))
    sheet[:, 2] = 1e-3 * sheet[:, 0]
    pts.append(sheet)
    cloud = np.vstack(pts)
    return np.vstack([cloud, cloud[:50]])  # exact duplicates


def brute(points, queries):
    d2 = ((queries[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
    return np.sqrt(d2.min(axis=1))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nearest_point_equals_brute_force(seed):
    rng = np.random.default_rng(seed)
    cloud = clustered_cloud(rng)
    q = np.vstack([rng.normal(size=(1500, 3)) * 45,  # among the clumps
                   rng.normal(size=(40, 3)) * 1e5,  # far away: every box about as near
                   cloud[rng.integers(0, len(cloud), 300)]])  # on the points: distance 0
    d, i = NearestPoints(cloud).query(q)
    np.testing.assert_array_equal(d, brute(cloud, q))
    np.testing.assert_array_equal(np.linalg.norm(cloud[i] - q, axis=1), d)  # the index is a nearest point
    assert np.all(d[-300:] == 0)


def test_nearest_point_agrees_with_a_kd_tree_and_its_upper_bound():
    rng = np.random.default_rng(3)
    cloud = clustered_cloud(rng, 20000)
    q = rng.normal(size=(20000, 3)) * 45
    tree = cKDTree(cloud)
    np.testing.assert_array_equal(NearestPoints(cloud).query(q)[0], tree.query(q)[0])
    d, i = NearestPoints(cloud).query(q, upper_bound=2.0)
    ref_d, ref_i = tree.query(q, distance_upper_bound=2.0)
    assert np.isinf(d).any() and np.isfinite(d).any()  # the bound cuts some queries, not all
    np.testing.assert_array_equal(d, ref_d)
    assert np.array_equal(i < 0, ref_i == len(cloud))


def test_single_point_and_no_queries():
    d, i = NearestPoints([[1.0, 2.0, 3.0]]).query([[1.0, 2.0, 7.0], [4.0, 6.0, 3.0]])
    np.testing.assert_array_equal(d, [4.0, 5.0])
    assert list(i) == [0, 0]
    assert NearestPoints([[0.0, 0, 0]]).query(np.empty((0, 3)))[0].shape == (0,)
    with pytest.raises(ValueError):
        NearestPoints(np.empty((0, 3)))
