"""Tests for :mod:`mrptree.planning.nnindex` (exact nearest-neighbour index)."""

from __future__ import annotations

import numpy as np
import pytest

from mrptree.errors import MrptreeError
from mrptree.planning.nnindex import EmptyIndexError, NearestIndex

LAYOUTS = [
    pytest.param(3, [(0, 3, 1.0)], id="euclid3"),
    pytest.param(5, [(0, 3, 1.0), (3, 5, 4.0)], id="pos3+vel2"),
    pytest.param(4, [(0, 2, 1.0), (2, 3, 0.5), (3, 4, 2.0)], id="se2-like"),
    pytest.param(1, [(0, 1, 1.0)], id="line"),
    pytest.param(7, [(0, 1, 3.0), (1, 4, 1.0), (4, 7, 0.25)], id="three-groups7"),
]


def brute_distances(points: np.ndarray, q: np.ndarray, groups) -> np.ndarray:
    """Distance of ``q`` to every row, with the same operation order as the index."""
    total = np.zeros(points.shape[0])
    for a, b, w in groups:
        acc = np.zeros(points.shape[0])
        for c in range(a, b):
            diff = q[c] - points[:, c]
            acc = acc + diff * diff
        total = total + w * np.sqrt(acc)
    return total


class Reference:
    """Brute-force model of the index: dict slot -> (point, key)."""

    def __init__(self, groups) -> None:
        self.groups = groups
        self.items: dict[int, tuple[np.ndarray, int]] = {}

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        slots = np.array(sorted(self.items), dtype=np.int64)
        pts = np.array([self.items[s][0] for s in slots])
        keys = np.array([self.items[s][1] for s in slots], dtype=np.int64)
        return slots, pts, keys

    def nearest(self, q: np.ndarray, arrays=None) -> int:
        slots, pts, keys = self.arrays() if arrays is None else arrays
        d = brute_distances(pts, q, self.groups)
        best = np.lexsort((slots, keys, d))[0]  # distance, then key, then slot
        # sanity: agrees with an independently written formula up to rounding
        d2 = sum(w * np.linalg.norm(pts[:, a:b] - q[a:b], axis=1) for a, b, w in self.groups)
        assert d2[best] <= d2.min() * (1 + 1e-12) + 1e-300
        return int(slots[best])


def check_queries(idx: NearestIndex, ref: Reference, queries: np.ndarray) -> None:
    got = idx.nearest_many(queries)
    arrays = ref.arrays()
    for q, g in zip(queries, got, strict=True):
        want = ref.nearest(q, arrays)
        assert idx.nearest(q) == want
        assert g == want


@pytest.mark.parametrize(("dim", "groups"), LAYOUTS)
def test_random_against_brute_force(dim, groups):
    rng = np.random.default_rng(1234 + dim)
    # small buffer so that inserts, removals and queries cross many tree rebuilds
    idx = NearestIndex(dim, groups, capacity=8, leaf_size=4, min_buffer=16, rebuild_fraction=0.1)
    ref = Reference(groups)
    n = 1200
    keys = rng.permutation(10 * n)[:n].astype(np.int64)
    pts = rng.normal(size=(n, dim)) * rng.uniform(0.1, 3.0, size=dim)
    for s in range(n):
        idx.insert(s, pts[s], int(keys[s]))
        ref.items[s] = (pts[s], int(keys[s]))
    assert len(idx) == n
    # queries inside and well outside the cloud
    queries = np.concatenate([rng.normal(size=(150, dim)), 10 * rng.normal(size=(30, dim))])
    check_queries(idx, ref, queries)

    # remove about 60% (tree and buffer points alike), one by one and in bulk
    gone = rng.permutation(n)[: int(0.6 * n)]
    for s in gone[:200]:
        idx.remove(int(s))
        del ref.items[int(s)]
    idx.remove_many(gone[200:])
    for s in gone[200:]:
        del ref.items[int(s)]
    assert len(idx) == len(ref.items)
    check_queries(idx, ref, queries)

    # re-insert new points into freed slots (new keys), plus slots beyond the capacity
    fresh = np.concatenate([gone[:300], np.arange(n, n + 100)])
    fresh_pts = rng.normal(size=(fresh.size, dim))
    fresh_keys = np.arange(fresh.size, dtype=np.int64) + 20 * n
    idx.insert_many(fresh[:150], fresh_pts[:150], fresh_keys[:150])
    for j in range(150, fresh.size):
        idx.insert(int(fresh[j]), fresh_pts[j], int(fresh_keys[j]))
    for j, s in enumerate(fresh):
        ref.items[int(s)] = (fresh_pts[j], int(fresh_keys[j]))
    assert len(idx) == len(ref.items)
    check_queries(idx, ref, queries)
    # a query exactly on stored points
    on_points = np.array([ref.items[s][0] for s in list(ref.items)[:40]])
    check_queries(idx, ref, on_points)

    # clear, then reuse the index
    idx.clear()
    assert len(idx) == 0
    with pytest.raises(EmptyIndexError):
        idx.nearest(queries[0])
    ref.items.clear()
    for s in range(50):
        p = rng.normal(size=dim)
        idx.insert(s * 3, p, 1000 - s)
        ref.items[s * 3] = (p, 1000 - s)
    check_queries(idx, ref, queries[:50])


@pytest.mark.parametrize(("dim", "groups"), LAYOUTS[:3])
def test_integer_grid_with_many_exact_ties(dim, groups):
    """Grid points and half-integer queries give many bit-identical distances."""
    rng = np.random.default_rng(7)
    n = 1500
    pts = rng.integers(-3, 4, size=(n, dim)).astype(np.float64)  # lots of duplicates too
    keys = rng.permutation(n).astype(np.int64)
    idx = NearestIndex(dim, groups, leaf_size=3, min_buffer=32, rebuild_fraction=0.05)
    ref = Reference(groups)
    for s in range(n):
        idx.insert(s, pts[s], int(keys[s]))
        ref.items[s] = (pts[s], int(keys[s]))
    queries = rng.integers(-8, 9, size=(200, dim)) / 2.0
    check_queries(idx, ref, queries)
    idx.remove_many(np.arange(0, n, 3))
    for s in range(0, n, 3):
        del ref.items[s]
    check_queries(idx, ref, queries)


def test_duplicates_smallest_key_wins_in_tree_and_buffer():
    p = np.array([0.5, -1.0, 2.0])
    for tree_keys, buffer_keys in [([7, 3], [5]), ([5], [7, 3]), ([3], [5, 7]), ([], [9, 4, 8])]:
        idx = NearestIndex(3, [(0, 3, 1.0)])
        idx.insert(100, np.array([9.0, 9.0, 9.0]), -5)  # far away, smallest key
        slot_of = {}
        for s, k in enumerate(tree_keys):
            idx.insert(s, p, k)
            slot_of[k] = s
        idx.rebuild()  # the points so far go into the k-d tree
        for s, k in enumerate(buffer_keys, start=len(tree_keys)):
            idx.insert(s, p, k)  # these stay in the insert buffer
            slot_of[k] = s
        q = p + 0.25
        order = sorted(slot_of)
        for k in order:
            assert idx.nearest(q) == slot_of[k]
            assert idx.key(idx.nearest(q)) == k
            idx.remove(slot_of[k])
        assert idx.nearest(q) == 100


def test_equidistant_points_smallest_key_wins():
    # q = 0 is at exactly distance 1 from all six unit points
    unit = np.concatenate([np.eye(3), -np.eye(3)])
    keys = [40, 10, 60, 20, 50, 30]
    for perm in [range(6), [5, 4, 3, 2, 1, 0], [2, 0, 4, 1, 5, 3]]:
        idx = NearestIndex(3, [(0, 3, 1.0)], leaf_size=1, min_buffer=2, rebuild_fraction=0.0)
        for j, i in enumerate(perm):
            idx.insert(10 + j, unit[i], keys[i])
        assert idx.key(idx.nearest(np.zeros(3))) == 10


def test_same_key_for_different_slot_orders():
    """Two indexes fed the same (point, key) pairs in different slot orders agree."""
    rng = np.random.default_rng(99)
    dim, groups = 5, [(0, 3, 1.0), (3, 5, 4.0)]
    n = 2000
    pts = np.round(rng.normal(size=(n, dim)), 1)  # coarse values: plenty of exact ties
    keys = rng.permutation(n).astype(np.int64) * 3 - 1000
    a = NearestIndex(dim, groups, min_buffer=64)
    b = NearestIndex(dim, groups, capacity=4, leaf_size=5, min_buffer=7, rebuild_fraction=0.2)
    for i in range(n):
        a.insert(i, pts[i], int(keys[i]))
    perm = rng.permutation(n)
    slot_b = 5 * n - 4 * perm  # other slots, other order, other rebuild timing
    b.insert_many(slot_b[: n // 2], pts[perm[: n // 2]], keys[perm[: n // 2]])
    for j in range(n // 2, n):
        b.insert(int(slot_b[j]), pts[perm[j]], int(keys[perm[j]]))
    queries = np.round(rng.normal(size=(300, dim)), 1)
    ka = [a.key(s) for s in a.nearest_many(queries)]
    kb = [b.key(s) for s in b.nearest_many(queries)]
    assert ka == kb
    # and after removing the same points (by key) from both
    drop = keys[: n // 3]
    a.remove_many(np.arange(n)[: n // 3])
    where = {int(k): int(s) for k, s in zip(keys[perm], slot_b, strict=True)}
    b.remove_many(np.array([where[int(k)] for k in drop]))
    ka = [a.key(s) for s in a.nearest_many(queries)]
    kb = [b.key(s) for s in b.nearest_many(queries)]
    assert ka == kb


def test_empty_index_errors():
    idx = NearestIndex(2, [(0, 2, 1.0)])
    assert len(idx) == 0
    with pytest.raises(EmptyIndexError):
        idx.nearest(np.zeros(2))
    with pytest.raises(ValueError):
        idx.nearest_many(np.zeros((3, 2)))
    assert issubclass(EmptyIndexError, ValueError)
    assert issubclass(EmptyIndexError, MrptreeError)
    idx.insert(3, np.ones(2), 1)
    assert idx.nearest(np.zeros(2)) == 3
    idx.remove(3)
    with pytest.raises(EmptyIndexError):
        idx.nearest(np.zeros(2))
    idx.insert(3, np.ones(2), 1)  # a removed slot can be reused
    assert idx.nearest(np.zeros(2)) == 3


def test_invalid_arguments():
    with pytest.raises(ValueError):
        NearestIndex(3, [(0, 2, 1.0)])  # does not cover dim
    with pytest.raises(ValueError):
        NearestIndex(3, [(0, 2, 1.0), (1, 3, 1.0)])  # overlap
    with pytest.raises(ValueError):
        NearestIndex(3, [(0, 3, 0.0)])  # weight must be > 0
    idx = NearestIndex(3, [(0, 3, 1.0)])
    idx.insert(0, np.zeros(3), 5)
    with pytest.raises(ValueError):
        idx.insert(0, np.ones(3), 6)  # slot alive
    with pytest.raises(ValueError):
        idx.insert(-1, np.ones(3), 6)
    with pytest.raises(ValueError):
        idx.insert(1, np.ones(4), 6)
    with pytest.raises(ValueError):
        idx.insert(1, np.array([0.0, np.nan, 0.0]), 6)
    with pytest.raises(ValueError):
        idx.nearest(np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError):
        idx.nearest(np.zeros(2))
    with pytest.raises(KeyError):
        idx.remove(1)
    with pytest.raises(KeyError):
        idx.remove(10**6)
    # batch operations are all-or-nothing
    with pytest.raises(ValueError):
        idx.insert_many(np.array([1, 0]), np.ones((2, 3)), np.array([1, 2]))
    with pytest.raises(ValueError):
        idx.insert_many(np.array([1, 1]), np.ones((2, 3)), np.array([1, 2]))
    with pytest.raises(KeyError):
        idx.remove_many(np.array([0, 7]))
    assert len(idx) == 1
    assert 0 in idx
    assert 1 not in idx
    assert idx.nearest(np.ones(3)) == 0


def test_capacity_growth_and_accessors():
    idx = NearestIndex(2, [(0, 1, 1.0), (1, 2, 2.0)], capacity=2)
    idx.insert(5000, np.array([1.0, 2.0]), 42)
    assert idx.capacity >= 5001
    assert idx.key(5000) == 42
    np.testing.assert_array_equal(idx.point(5000), [1.0, 2.0])
    assert idx.groups == [(0, 1, 1.0), (1, 2, 2.0)]
    assert idx.nearest([0.0, 0.0]) == 5000  # lists are accepted


def test_tree_stays_balanced():
    rng = np.random.default_rng(3)
    n = 20000
    idx = NearestIndex(3, [(0, 3, 1.0)], leaf_size=12)
    # clustered, RRT-like: a random walk
    pts = np.cumsum(rng.normal(size=(n, 3)), axis=0)
    idx.insert_many(np.arange(n), pts, np.arange(n))
    assert idx._depth <= 2 * int(np.log2(n))
    ref = Reference([(0, 3, 1.0)])
    ref.items = {i: (pts[i], i) for i in range(n)}
    check_queries(idx, ref, pts[rng.integers(0, n, 50)] + rng.normal(size=(50, 3)))
