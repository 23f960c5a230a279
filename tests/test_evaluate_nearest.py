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


def test_surface_samples_are_the_numpy_draw_and_lie_on_their_triangles():
    from colmap_bridge.evaluate.distance import sample_surface, triangle_areas

    rng = np.random.default_rng(4)
    v = rng.normal(size=(60, 3)) * 10
    f = rng.integers(0, 60, (90, 3))
    f[:5, 2] = f[:5, 1]  # zero area: never drawn
    pts, tri = sample_surface(v, f, 0.5, seed=7)
    # the same random numbers, drawn and placed with numpy
    areas = triangle_areas(v, f)
    r = np.random.default_rng(7)
    n = int(np.ceil(areas.sum() / 0.25))
    cdf = np.cumsum(areas / areas.sum())
    ref_tri = np.searchsorted(cdf / cdf[-1], r.random(n), side="right")
    u, w = r.random(n), r.random(n)
    flip = u + w > 1
    u[flip], w[flip] = 1 - u[flip], 1 - w[flip]
    a, b, c = (v[f[ref_tri, k]] for k in range(3))
    np.testing.assert_array_equal(tri, ref_tri)
    np.testing.assert_array_equal(pts, a + u[:, None] * (b - a) + w[:, None] * (c - a))
    assert not np.isin(tri, np.arange(5)).any()
    counts = np.bincount(tri, minlength=len(f))
    expected = n * areas / areas.sum()
    big = expected > 400
    assert big.sum() > 20 and np.all(np.abs(counts[big] - expected[big]) < 5 * np.sqrt(expected[big]))


def test_visiting_orders_change_nothing_but_speed():
    from colmap_bridge.evaluate.distance import MeshDistance, sample_surface, surface_order

    rng = np.random.default_rng(5)
    v = rng.normal(size=(80, 3)) * 10
    f = rng.integers(0, 80, (150, 3))
    pts, tri = sample_surface(v, f, 0.7, seed=1)
    order = surface_order(v, f, tri)
    assert np.array_equal(np.sort(order), np.arange(len(pts)))
    visited = tri[order]  # every face's samples one after another
    assert np.count_nonzero(np.diff(visited)) == len(np.unique(tri)) - 1
    cloud = rng.normal(size=(500, 3)) * 10
    near = NearestPoints(cloud)
    np.testing.assert_array_equal(near.query(pts, order=order)[0], near.query(pts)[0])
    md = MeshDistance(v, f)
    q = pts + rng.normal(0, 1, pts.shape)
    np.testing.assert_array_equal(md.query(q, order=order), md.query(q))
    with pytest.raises(ValueError, match="permutation"):
        near.query(pts, order=np.zeros(len(pts), np.int64))


def test_surface_sampling_search_is_numpys_on_repeated_and_boundary_values():
    """The bucketed search of sample_surface's draw: numpy's searchsorted(side="right") exactly, where
    zero-area faces repeat cdf values and draws fall on or just below them."""
    from colmap_bridge.evaluate.distance import _search_right

    rng = np.random.default_rng(8)
    for m in (1, 3, 1000, 50000):
        a = rng.random(m) ** 4
        a[rng.random(m) < 0.2] = 0.0
        a[0] = max(a[0], 1e-3)
        cdf = np.cumsum(a / a.sum())
        cdf /= cdf[-1]
        x = np.concatenate([rng.random(20000), cdf[:-1], np.nextafter(cdf[:-1], 0.0), [0.0, np.nextafter(1.0, 0.0)]])
        x = x[(x >= 0) & (x < 1)]
        out = np.empty(len(x), np.int64)
        _search_right(cdf, x, out)
        np.testing.assert_array_equal(out, np.searchsorted(cdf, x, side="right"))
