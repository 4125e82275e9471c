"""ksb.neighbours gives cKDTree's neighbours (without importing scipy.spatial)."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from ksb.neighbours import knn, nearest


def clustered(rng, n):
    """Points on a 2048^2 field, a third of them in tight clumps (several per cell)."""
    pts = rng.uniform(0, 2048, (n, 2))
    k = n // 3
    pts[:k] = pts[rng.integers(0, n - k, k) + k] + rng.normal(0, 0.5, (k, 2))
    return pts


@pytest.mark.parametrize("n, dmax", [(1, 3.0), (50, 3.0), (3000, 3.0), (3000, 40.0),
                                     (3000, np.inf)])
def test_nearest_matches_ckdtree(n, dmax):
    rng = np.random.default_rng(n)
    pts = clustered(rng, n)
    q = np.vstack([rng.uniform(-50, 2100, (2000, 2)), pts[:100] + 0.3, [[np.nan, 1.0]]])
    dist, idx = nearest(pts, q, dmax)
    ok = np.isfinite(q).all(axis=1)
    d_ref, i_ref = cKDTree(pts).query(q[ok], k=1, distance_upper_bound=dmax)
    np.testing.assert_array_equal(dist[ok], d_ref)
    np.testing.assert_array_equal(idx[ok], i_ref)
    assert np.isinf(dist[~ok]).all() and (idx[~ok] == n).all()


def test_nearest_other_point_matches_ckdtree():
    pts = clustered(np.random.default_rng(7), 5000)
    dist, _ = nearest(pts)
    d_ref, _ = cKDTree(pts).query(pts, k=2)
    np.testing.assert_array_equal(dist, d_ref[:, 1])


@pytest.mark.parametrize("n, dim, k", [(10, 2, 3), (900, 2, 20), (900, 1, 20), (900, 3, 20)])
def test_knn_matches_ckdtree(n, dim, k):
    pts = np.random.default_rng(n + dim).normal(0, 1, (n, dim))
    dist, idx = knn(pts, k)
    d_ref, i_ref = cKDTree(pts).query(pts, k=k)
    np.testing.assert_array_equal(dist, d_ref.reshape(n, -1))
    np.testing.assert_array_equal(idx, i_ref.reshape(n, -1))
