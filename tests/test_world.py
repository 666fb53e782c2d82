from __future__ import annotations

import numpy as np
from scipy.spatial.distance import pdist

from mrptree.world import World, separation_violations


def test_clearance_matches_brute_force(rng):
    boxes = np.array([[5, 5, 0, 8, 9, 3.0], [20, 10, 0, 25, 12, 5.0], [10, 30, 2.0, 14, 33, 4.0]])
    w = World(obstacles=boxes)
    p = rng.uniform([0, 0, 0], [30, 40, 5], size=(2000, 3))
    d = np.full(len(p), np.inf)
    for b in boxes:
        q = np.clip(p, b[:3], b[3:])
        d = np.minimum(d, np.linalg.norm(p - q, axis=1))
    np.testing.assert_allclose(w.clearance(p), d, rtol=0, atol=1e-12)
    inside = np.array([[6.0, 6.0, 1.0], [22.0, 11.0, 4.9]])
    assert w.in_obstacle(inside).all()
    assert not w.is_free(inside).any()


def test_ground_footprint_ignores_raised_obstacles():
    w = World(obstacles=np.array([[10, 30, 2.0, 14, 33, 4.0], [5, 5, 0, 8, 9, 3.0]]))
    assert w.is_free(np.array([[12.0, 31.0]]), 0.3).all()  # under a raised box
    assert not w.is_free(np.array([[6.0, 6.0]]), 0.3).any()
    assert not w.is_free(np.array([[8.2, 7.0]]), 0.3).any()  # footprint overlaps the edge
    assert not w.is_free(np.array([[0.1, 7.0]]), 0.3).any()  # outside the workspace


def test_separation_matches_pairwise_count(rng):
    for n, dims, rho in ((5, 2, 1.0), (60, 3, 2.0), (300, 2, 0.8)):
        p = rng.uniform(0, 15, size=(n, dims))
        count, dmin = separation_violations(p, rho)
        d = pdist(p)
        assert count == int((d < rho).sum())
        assert dmin == d.min()
