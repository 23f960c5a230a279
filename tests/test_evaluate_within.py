"""Samples within a radius of a cloud (the report's waterfall): the same marks as scipy's k-d tree query
with that upper bound, for clouds given whole or in pieces, points far off the grid included."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from colmap_bridge.evaluate.within import SamplesWithin


def _tree_covered(points, samples, r):
    d, _ = cKDTree(points).query(samples, distance_upper_bound=r)
    return d <= r


@pytest.mark.parametrize("radius", [0.25, 1.0, 3.0])
def test_marks_match_the_kd_tree_query(radius):
    rng = np.random.default_rng(3)
    samples = rng.uniform(0, 20, (5000, 3))
    points = rng.uniform(-4, 24, (40000, 3))
    points[:100] *= 1e6  # far off the grid
    expected = _tree_covered(points, samples, radius)
    assert 0.05 < expected.mean() < 1.0 or radius == 3.0
    within = SamplesWithin(samples, radius)
    np.testing.assert_array_equal(within.covered(points), expected)
    np.testing.assert_array_equal(within.covered([points[:123], points[123:30000], points[30000:]]), expected)


def test_points_on_the_radius_do_not_count_and_just_inside_do():
    samples = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [20.0, 0.0, 0.0]])
    points = np.array([[1.0, 0.0, 0.0], [10.0, np.nextafter(1.0, 0.0), 0.0], [20.0, 0.0, 1.0 + 1e-9]])
    np.testing.assert_array_equal(SamplesWithin(samples, 1.0).covered(points), [False, True, False])
    np.testing.assert_array_equal(_tree_covered(points, samples, 1.0), [False, True, False])


def test_a_surface_cloud_and_a_huge_sparse_box():
    """Samples spread over a box too big for one-radius cells: wider cells, the same answer."""
    rng = np.random.default_rng(5)
    samples = np.concatenate([rng.uniform(0, 5, (3000, 3)), [[5e4, 5e4, 5e4]]])
    points = samples[:-1] + rng.normal(0, 0.3, (3000, 3))
    within = SamplesWithin(samples, 0.2)
    assert within.cell > 0.2 * 1000
    np.testing.assert_array_equal(within.covered(points), _tree_covered(points, samples, 0.2))


def test_empty_inputs():
    within = SamplesWithin(np.zeros((0, 3)), 1.0)
    assert within.covered(np.ones((4, 3))).shape == (0,)
    assert not SamplesWithin(np.ones((3, 3)), 1.0).covered(np.zeros((0, 3))).any()
    with pytest.raises(ValueError):
        SamplesWithin(np.ones((3, 3)), 0.0)
