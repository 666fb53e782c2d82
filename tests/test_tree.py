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


def _two_branches(h_small: float) -> Tree:
    """Root (cost-to-go 10) with a one-node branch at ``h_small`` and a five-node branch
    whose nodes are all further from the goal (11)."""
    t = Tree(2, 1, [(0, 2, 1.0)])
    t.set_root(np.zeros(2), 0.0, np.zeros(1), 0, 0, 10.0)
    t.add_nodes(t.root, np.array([[0.1, 0.0]]), np.zeros(1), np.zeros((1, 1)), 1, 0, [h_small])
    C = np.stack([np.zeros(5), -0.1 * np.arange(1, 6)], axis=1)
    t.add_nodes(t.root, C, np.zeros(5), np.zeros((5, 1)), 2, 0, np.full(5, 11.0))
    return t


def test_best_node_of_the_largest_branch():
    t = _two_branches(9.95)
    assert t.best_node() == 1  # the one-node branch's node is the best of the tree
    # the root's largest branch is the five-node chain; its best node is its first
    assert t.best_node_of_largest_branch() == 2
    # with a time weight the chain's later nodes cost more: still its first node
    assert t.best_node_of_largest_branch(0.1) == 2


def test_agent_follows_the_largest_branch_only_at_a_local_minimum(monkeypatch):
    """Agent.best_path at a local minimum: the best node when it lowers the cost-to-go by
    more than STUCK_IMPROVEMENT_M, else the root's largest branch (with the option off, or
    while the team makes progress: always the best node)."""
    from mrptree.agent import STUCK_IMPROVEMENT_M, Agent

    class Fake:
        _time_weight = Agent._time_weight
        best_path = Agent.best_path

        def __init__(self, tree, on, stuck=True):
            self.tree = tree
            self._explore_when_stuck = on
            self._is_stuck = stuck

        def _stuck(self):
            return self._is_stuck

    monkeypatch.setattr(Fake, "_time_weight", lambda self: 0.0)
    near = 10.0 - 0.5 * STUCK_IMPROVEMENT_M
    assert Fake(_two_branches(near), True).best_path()[-1] != 1
    assert Fake(_two_branches(near), True, stuck=False).best_path()[-1] == 1
    assert Fake(_two_branches(near), False).best_path()[-1] == 1
    assert Fake(_two_branches(10.0 - 2.0 * STUCK_IMPROVEMENT_M), True).best_path()[-1] == 1


def test_stuck_after_no_progress_for_a_while():
    """Agent._stuck: the root's cost-to-go has not fallen by STUCK_PROGRESS_M for
    STUCK_AFTER_S (ticks of the root), counted from the stage's start or the last fall."""
    from mrptree.agent import STUCK_AFTER_S, STUCK_PROGRESS_M, Agent

    class Fake:
        _stuck = Agent._stuck
        cycle_s = 0.1

        def __init__(self):
            self.tree = Tree(2, 1, [(0, 2, 1.0)])
            self._progress = (float("inf"), 0)

        def at(self, tick, h):
            self.tree.set_root(np.zeros(2), 0.0, np.zeros(1), tick, 0, h)
            return self._stuck()

    f = Fake()
    n = int(round(STUCK_AFTER_S / f.cycle_s))
    assert not f.at(0, 20.0)
    assert not f.at(n - 1, 20.0 - 0.9 * STUCK_PROGRESS_M)  # not enough progress, not yet
    assert f.at(n, 20.0 - 0.9 * STUCK_PROGRESS_M)  # stuck
    assert not f.at(n + 1, 20.0 - 1.1 * STUCK_PROGRESS_M)  # progress: the clock restarts
    assert not f.at(2 * n, 20.0 - 1.1 * STUCK_PROGRESS_M)
    assert f.at(2 * n + 1, 20.0 - 1.1 * STUCK_PROGRESS_M)
