"""The lazy check removes the first infeasible node of the best path and its subtree.

An Agent (sar_1uav_4ugv without noise, stage 0: the UAV alone) has grown its initial
tree and run a few cycles. A tiny box is put (``set_extra_obstacles``) just ahead of
the reference of the k-th node of the best path, inside that reference's planning
radius but outside the radius of every earlier reference and far from the predicted
states before it; so the k-th node is the first infeasible one of the lazy check's
horizon. After one cycle (measured = predicted) that node and all its descendants must
be gone, the path nodes before it and the other branches kept (within the subtree the
cycle prunes to), and the new best path must avoid it.

The expectation is computed independently from the tree's public arrays (parent,
alive, key, k, tick, hgoal): subtrees by walking parents, the best node as the argmin of
hgoal + w * (tick - root tick) with ties on (tick, key), as documented in Tree.best_node.
"""

from __future__ import annotations

import numpy as np
import pytest

from mrptree.agent import Agent
from mrptree.team import Team


def _w(agent: Agent) -> float:
    sc = agent.team.scenario
    return sc.planner.path_time_weight * agent.stage.formation.speed * sc.timing.cycle_s


def _x_hat(agent: Agent) -> list[np.ndarray | None]:
    st = agent.stage
    flat = agent.tree.X[agent.tree.root]
    out: list[np.ndarray | None] = [None] * agent.team.n
    o = 0
    for t in st.activeA:
        out[t] = flat[o : o + 12].copy()
        o += 12
    for t in st.activeG:
        out[t] = flat[o : o + 5].copy()
        o += 5
    return out


def _measurements(agent: Agent) -> list[np.ndarray]:
    """Measured = predicted for the robots in the tree; initial states for the others."""
    x0 = agent.team.initial_states()
    return [x0[t] if p is None else p for t, p in enumerate(_x_hat(agent))]


def _subtree(parent: np.ndarray, alive: np.ndarray, n: int, node: int) -> np.ndarray:
    """Slots of the alive subtree of ``node`` (walking parents, no tree code)."""
    sub = np.zeros(n, dtype=bool)
    for i in range(n):
        if not alive[i]:
            continue
        j = i
        while j >= 0:
            if j == node:
                sub[i] = True
                break
            j = int(parent[j]) if j != node else -1
    return sub


def _best(tree, alive: np.ndarray, root: int, w: float) -> int:
    idx = [i for i in np.flatnonzero(alive) if i != root]
    t0 = tree.tick[root]
    f = {i: tree.hgoal[i] + w * (tree.tick[i] - t0) for i in idx}
    return min(idx, key=lambda i: (f[i], tree.tick[i], tree.key[i]))


def _path(parent: np.ndarray, root: int, node: int) -> list[int]:
    out = [node]
    while out[-1] != root:
        out.append(int(parent[out[-1]]))
    return out[::-1]


def _box_dist(p: np.ndarray, box: np.ndarray) -> float:
    return float(np.linalg.norm(np.maximum(np.maximum(box[:3] - p, p - box[3:]), 0.0)))


def _box_ahead_of(agent: Agent, path: list[int], k: int, R: float) -> np.ndarray:
    """A 2 cm cube 5 cm inside the planning radius of path[k]'s reference, ahead of it."""
    ref = lambda s: agent.node_refs(s)[0][0, :3]  # noqa: E731  (the single UAV)
    u = ref(path[k]) - ref(path[k - 1])
    u /= np.linalg.norm(u)
    q = ref(path[k]) + (R - 0.04) * u
    return np.concatenate([q - 0.01, q + 0.01])


def _assert_only_node_k_is_hit(agent, path, k, box, R, L) -> None:
    """Preconditions: path[k] is the first node of the horizon that the box makes
    infeasible (its reference within R, earlier references and states clear)."""
    ref = lambda s: agent.node_refs(s)[0][0, :3]  # noqa: E731
    pos = lambda s: agent.tree.X[s][:3]  # noqa: E731
    assert 1 <= k <= L
    assert _box_dist(ref(path[k]), box) < R
    for i in range(0, k):
        assert _box_dist(ref(path[i]), box) > R + 0.01
        assert _box_dist(pos(path[i]), box) > R + 0.2  # states lag behind the references


WARM_TICKS = 5


def _setup(sar1_quiet):
    team = Team(sar1_quiet)
    a = Agent(team, None)
    assert a.stage.index == 0 and a.stage.activeA.tolist() == [0] and a.stage.activeG.size == 0
    pl, tm = sar1_quiet.planner, sar1_quiet.timing
    L = int(round(pl.lazy_check_s / tm.cycle_s))  # nodes the lazy check looks ahead
    assert L == 10
    R = team.params[0].radius_m + sar1_quiet.constraints.obstacle_margin_m
    # a few quiet cycles first, so that branches hang off the start of the best path
    for tick in range(WARM_TICKS):
        assert not a.cycle(tick, _measurements(a), []).safety
    return a, L, R


def _old_alive_keys(tree, k_max: int) -> set[int]:
    """Keys of alive nodes created by samples <= k_max (not this cycle's expansion)."""
    n = tree.n
    m = tree.alive[:n] & (tree.k[:n] <= k_max)
    return {int(x) for x in tree.key[:n][m]}


@pytest.mark.timeout(180)
def test_without_obstacle_the_lazy_check_removes_nothing(sar1_quiet):
    """Control: measured = predicted and no new obstacle: the tree is only pruned."""
    a, _, _ = _setup(sar1_quiet)
    tree = a.tree
    n, w = tree.n, _w(a)
    alive = tree.alive[:n].copy()
    path = _path(tree.parent, tree.root, _best(tree, alive, tree.root, w))
    assert path == tree.path_to(tree.best_node(w))  # the oracle agrees with the tree
    keep = _subtree(tree.parent, alive, n, path[1])
    expect = {int(x) for x in tree.key[:n][keep]}
    root_key = int(tree.key[path[1]])
    k0 = a.k
    res = a.cycle(WARM_TICKS, _measurements(a), [])
    assert not res.safety
    assert int(a.tree.key[a.tree.root]) == root_key
    assert _old_alive_keys(a.tree, k0) == expect


@pytest.mark.timeout(180)
@pytest.mark.parametrize("k", [1, 5, 8])
def test_lazy_check_removes_the_first_infeasible_subtree(sar1_quiet, k):
    a, L, R = _setup(sar1_quiet)
    tree = a.tree
    n, w = tree.n, _w(a)
    alive = tree.alive[:n].copy()
    parent = tree.parent[:n].copy()
    keys = tree.key[:n].copy()
    path = _path(parent, tree.root, _best(tree, alive, tree.root, w))
    assert len(path) > L + 1
    box = _box_ahead_of(a, path, k, R)
    _assert_only_node_k_is_hit(a, path, k, box, R, L)

    # expectation: path[k] and its subtree removed, then the best path chosen again
    dead = _subtree(parent, alive, n, path[k])
    assert dead.sum() > L  # a whole subtree, not a leaf
    alive2 = alive & ~dead
    path2 = _path(parent, tree.root, _best(tree, alive2, tree.root, w))
    assert path[k] not in path2
    # ... and that new path is clear of the box over the whole horizon (else the lazy
    # check would cut again, which this test does not model)
    for s in path2[1 : 1 + L]:
        assert _box_dist(a.node_refs(s)[0][0, :3], box) > R + 0.01
        assert _box_dist(tree.X[s][:3], box) > R + 0.2
    keep = _subtree(parent, alive2, n, path2[1])
    expect = {int(x) for x in keys[keep]}
    dead_keys = {int(x) for x in keys[dead]}
    root2_key = int(keys[path2[1]])
    assert expect - {int(keys[s]) for s in path2}  # there are branches off the path to keep
    prefix_keys = [int(keys[s]) for s in path[1:k]]

    k0 = a.k
    a.set_extra_obstacles(box[None, :])
    res = a.cycle(WARM_TICKS, _measurements(a), [])
    assert not res.safety
    t2 = a.tree
    after = _old_alive_keys(t2, k0)
    assert not (after & dead_keys)  # the node and its whole subtree are gone
    assert after == expect  # everything else of the pruned-to subtree is kept
    assert int(t2.key[t2.root]) == root2_key
    if k >= 2:
        assert path2[1] == path[1]  # (so the root does not move to another branch)
        assert set(prefix_keys) <= after  # the path nodes before the infeasible one stay
    # the new best path does not go through the removed node
    best_path_keys = {int(t2.key[s]) for s in t2.path_to(t2.best_node(w))}
    assert int(keys[path[k]]) not in best_path_keys
    assert not (best_path_keys & dead_keys)
