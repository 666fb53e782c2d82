from __future__ import annotations

import numpy as np

from mrptree.planning.tree import Tree


def _grow(tree, rng, n_chains=40):
    k = 0
    for _ in range(n_chains):
        k += 1
        alive = np.flatnonzero(tree.alive[: tree.n])
        parent = int(alive[rng.integers(alive.size)])
        m = int(rng.integers(1, 6))
        C = tree.C[parent] + np.cumsum(rng.normal(size=(m, tree.dim)), axis=0)
        X = rng.normal(size=(m, tree.nx))
        tree.add_nodes(parent, C, rng.normal(size=m), X, k, 0, np.abs(C[:, 0]))
    return k


def test_nearest_is_exact_and_prunes(rng):
    t = Tree(3, 8, [(0, 3, 2.0)], capacity=8)
    t.set_root(np.zeros(3), 0.0, np.zeros(8), tick=0, k=0, hgoal=1.0)
    _grow(t, rng, 200)
    for _ in range(50):
        q = rng.uniform(-10, 10, 3)
        alive = np.flatnonzero(t.alive[: t.n])
        d = 2.0 * np.linalg.norm(t.C[alive] - q, axis=1)
        assert t.nearest(q) == alive[np.argmin(d)]
    child = int(np.flatnonzero((t.parent[: t.n] == t.root) & t.alive[: t.n])[0])
    t.prune_to_subtree(child)
    alive = np.flatnonzero(t.alive[: t.n])
    # every alive node descends from the new root
    for i in alive:
        j = i
        while j != t.root:
            j = int(t.parent[j])
            assert j >= 0 and t.alive[j]
    assert t.n_alive == alive.size


def test_cut_to_k_and_fingerprint_order_independence(rng):
    t = Tree(2, 4, [(0, 2, 1.0)])
    t.set_root(np.zeros(2), 0.0, np.zeros(4), tick=0, k=0, hgoal=1.0)
    _grow(t, rng, 30)
    before = t.content_bytes()
    fp_before = t.fingerprint()
    # nodes of later samples, then the cut: the tree is back to what it was
    k = int(t.k[: t.n].max())
    for extra in range(1, 6):
        t.add_nodes(
            t.root,
            np.ones((2, 2)) * extra,
            np.zeros(2),
            np.zeros((2, 4)),
            k + extra,
            0,
            np.zeros(2),
        )
    assert t.fingerprint() != fp_before
    t.cut_to_k(k)
    assert t.content_bytes() == before
    assert t.fingerprint() == fp_before
    # compaction changes slots, not content
    t.remove_subtree(int(np.flatnonzero(t.alive[: t.n])[3]))
    fp = t.fingerprint()
    cb = t.content_bytes()
    t.compact()
    assert t.fingerprint() == fp and t.content_bytes() == cb


def test_memory_is_bounded_by_pruning(rng):
    t = Tree(2, 4, [(0, 2, 1.0)])
    t.set_root(np.zeros(2), 0.0, np.zeros(4), tick=0, k=0, hgoal=1.0)
    k = 0
    for _ in range(300):  # a long mission: grow, then commit to a child every cycle
        for _ in range(10):
            k += 1
            C = np.cumsum(rng.normal(size=(3, 2)), axis=0)
            t.add_nodes(t.root, C, np.zeros(3), np.zeros((3, 4)), k, 0, np.zeros(3))
        child = int(np.flatnonzero((t.parent[: t.n] == t.root) & t.alive[: t.n])[0])
        t.prune_to_subtree(child)
    assert t.C.shape[0] <= 1024  # storage did not grow with the mission length
