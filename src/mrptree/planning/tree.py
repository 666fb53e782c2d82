"""The MRPT tree: T_r and T_s stored together as preallocated arrays.

Each node holds the team reference (the formation centre ``c`` and UGV heading, from
which every robot's reference follows), the predicted team state, the parent, the tick
at which the state holds, the k that created it and its index j within that expansion,
the cost-to-come and the cost-to-go heuristic. There is no Python object per node.

Slots are append-only and in creation order, so parents always precede children and k
is non-decreasing along the slots; this makes the k_team cut a truncation and subtree
pruning a single forward pass. Dead slots are compacted away when they are more than
half of the storage. A node's identity is its key ``k * 4096 + j`` (never its slot), so
two robots that stored the same nodes in different slots still agree on every choice.

The fingerprint is a hash of (alive count, root key, XOR of the alive nodes' content
hashes); the XOR is updated as nodes come and go, so it costs O(1) per node.
"""

from __future__ import annotations

import hashlib

import numpy as np
from numba import njit

from mrptree.planning.kernels import hash_nodes
from mrptree.planning.nnindex import NearestIndex

J_BITS = 12
ROOT_J = (1 << J_BITS) - 1
"""j used for roots created by a reset (expansions use j < ROOT_J)."""


def make_key(k: int, j: int) -> int:
    return (int(k) << J_BITS) | int(j)


@njit(cache=True)
def _nearest_scan(C, alive, keys, n, q, groups):  # pragma: no cover - compiled
    best = -1
    bestd = np.inf
    bestk = np.int64(0)
    for i in range(n):
        if not alive[i]:
            continue
        d = 0.0
        for g in range(groups.shape[0]):
            a = int(groups[g, 0])
            b = int(groups[g, 1])
            acc = 0.0
            for m in range(a, b):
                t = C[i, m] - q[m]
                acc += t * t
            d += groups[g, 2] * np.sqrt(acc)
        if d < bestd or (d == bestd and keys[i] < bestk):
            best = i
            bestd = d
            bestk = keys[i]
    return best


@njit(cache=True)
def _beats(f, i, bestf, best, ticks, keys):  # pragma: no cover - compiled
    """Whether node ``i`` at value ``f`` beats the best so far (ties: earliest tick, then
    smallest key)."""
    if best < 0 or f < bestf:
        return True
    return f == bestf and (
        ticks[i] < ticks[best] or (ticks[i] == ticks[best] and keys[i] < keys[best])
    )


@njit(cache=True)
def _best_node(hgoal, ticks, keys, alive, n, root, time_weight):  # pragma: no cover - compiled
    """argmin over alive non-root nodes of hgoal + time_weight * (tick - root tick);
    ties: earliest tick, then smallest key."""
    best = -1
    bestf = np.inf
    t0 = ticks[root]
    for i in range(n):
        if not alive[i] or i == root:
            continue
        f = hgoal[i] + time_weight * (ticks[i] - t0)
        if _beats(f, i, bestf, best, ticks, keys):
            best = i
            bestf = f
    return best


@njit(cache=True)
def _best_in_largest_branch(
    parent, hgoal, ticks, keys, alive, n, root, time_weight
):  # pragma: no cover - compiled
    """The best node (as :func:`_best_node`) of the root's largest branch: the child of
    the root with the most alive descendants (ties: smallest key). -1 when the root has
    no child. Parents precede children in storage order."""
    top = np.full(n, -1, dtype=np.int64)
    count = np.zeros(n, dtype=np.int64)
    for i in range(n):
        if not alive[i] or i == root:
            continue
        p = parent[i]
        if p == root:
            top[i] = i
        elif p >= 0 and top[p] >= 0:
            top[i] = top[p]
        if top[i] >= 0:
            count[top[i]] += 1
    big = -1
    for i in range(n):
        if top[i] == i and (
            big < 0 or count[i] > count[big] or (count[i] == count[big] and keys[i] < keys[big])
        ):
            big = i
    if big < 0:
        return -1
    best = -1
    bestf = np.inf
    t0 = ticks[root]
    for i in range(n):
        if top[i] != big:
            continue
        f = hgoal[i] + time_weight * (ticks[i] - t0)
        if _beats(f, i, bestf, best, ticks, keys):
            best = i
            bestf = f
    return best


@njit(cache=True)
def _keep_subtree(parent, alive, n, root):  # pragma: no cover - compiled
    """Mark alive only the root's subtree (parents precede children)."""
    keep = np.zeros(n, dtype=np.bool_)
    keep[root] = alive[root]
    for i in range(root + 1, n):
        p = parent[i]
        if p >= 0 and keep[p] and alive[i]:
            keep[i] = True
    return keep


class Tree:
    """Struct-of-arrays tree for one mission stage (fixed D and team-state size)."""

    def __init__(
        self, dim: int, nx: int, groups, capacity: int = 1024, max_nodes: int = 50000, nf: int = 0
    ):
        self.dim = int(dim)
        self.nx = int(nx)
        self.nf = int(nf)
        self.groups = np.asarray(groups, dtype=np.float64).reshape(-1, 3)
        self.max_nodes = int(max_nodes)
        cap = max(16, int(capacity))
        self.C = np.zeros((cap, self.dim))
        self.H = np.zeros(cap)
        self.X = np.zeros((cap, self.nx))
        self.F = np.zeros((cap, self.nf))
        self.parent = np.full(cap, -1, dtype=np.int64)
        self.tick = np.zeros(cap, dtype=np.int64)
        self.k = np.zeros(cap, dtype=np.int64)
        self.key = np.zeros(cap, dtype=np.int64)
        self.cost = np.zeros(cap)
        self.hgoal = np.zeros(cap)
        self.alive = np.zeros(cap, dtype=np.bool_)
        self.hash = np.zeros(cap, dtype=np.uint64)
        self.n = 0
        self.n_alive = 0
        self.root = -1
        self._xor = np.uint64(0)
        self.index = NearestIndex(
            self.dim, [(int(a), int(b), float(w)) for a, b, w in self.groups], capacity=cap
        )

    # -- storage --------------------------------------------------------------------------
    def _grow(self, need: int) -> None:
        cap = self.C.shape[0]
        if need <= cap:
            return
        new = max(need, 2 * cap)
        for name in (
            "C",
            "H",
            "X",
            "F",
            "parent",
            "tick",
            "k",
            "key",
            "cost",
            "hgoal",
            "alive",
            "hash",
        ):
            old = getattr(self, name)
            arr = np.zeros((new, *old.shape[1:]), dtype=old.dtype)
            arr[:cap] = old
            if name == "parent":
                arr[cap:] = -1
            setattr(self, name, arr)

    @property
    def nbytes_per_node(self) -> int:
        names = ("C", "H", "X", "F", "parent", "tick", "k", "key", "cost", "hgoal", "alive", "hash")
        return int(sum(getattr(self, a)[0:1].nbytes for a in names))

    @property
    def full(self) -> bool:
        return self.n_alive >= self.max_nodes

    def add_nodes(self, parent: int, C, H, X, k: int, j0: int, hgoal, F=None) -> np.ndarray:
        """Append a chain of m nodes (each the parent of the next) below ``parent``.

        ``F`` (m, nf) are the nodes' constraint floors (see ``kernels.ratchet_ok``).
        """
        m = int(C.shape[0])
        if m == 0:
            return np.zeros(0, dtype=np.int64)
        self._grow(self.n + m)
        s = np.arange(self.n, self.n + m)
        self.C[s] = C
        self.H[s] = H
        self.X[s] = X
        if F is not None:
            self.F[s] = F
        par = np.empty(m, dtype=np.int64)
        par[0] = parent
        par[1:] = s[:-1]
        self.parent[s] = par
        base_tick = self.tick[parent] if parent >= 0 else 0
        self.tick[s] = base_tick + 1 + np.arange(m)
        self.k[s] = k
        keys = (np.int64(k) << J_BITS) | (j0 + np.arange(m, dtype=np.int64))
        self.key[s] = keys
        step = np.linalg.norm(np.diff(np.vstack([self.C[parent : parent + 1], C]), axis=0), axis=1)
        self.cost[s] = self.cost[parent] + np.cumsum(step)
        self.hgoal[s] = hgoal
        self.alive[s] = True
        pkeys = np.empty(m, dtype=np.int64)
        pkeys[0] = self.key[parent] if parent >= 0 else -1
        pkeys[1:] = keys[:-1]
        hashes = np.empty(m, dtype=np.uint64)
        hash_nodes(
            np.ascontiguousarray(C),
            np.ascontiguousarray(H),
            np.ascontiguousarray(X),
            keys,
            pkeys,
            hashes,
        )
        self.hash[s] = hashes
        self._xor ^= np.bitwise_xor.reduce(hashes)
        self.index.insert_many(s, np.ascontiguousarray(C, dtype=np.float64), keys)
        self.n += m
        self.n_alive += m
        return s

    def set_root(self, c, h: float, x, tick: int, k: int, hgoal: float, f=None) -> int:
        """Reset the tree to a single root node (safety action, stage switch, start)."""
        self.alive[: self.n] = False
        self.n = 0
        self.n_alive = 0
        self._xor = np.uint64(0)
        self._grow(1)
        self.C[0] = c
        self.H[0] = h
        self.X[0] = x
        self.F[0] = 0.0 if f is None else f
        self.parent[0] = -1
        self.tick[0] = tick
        self.k[0] = k
        self.key[0] = make_key(k, ROOT_J)
        self.cost[0] = 0.0
        self.hgoal[0] = hgoal
        self.alive[0] = True
        hashes = np.empty(1, dtype=np.uint64)
        hash_nodes(self.C[:1], self.H[:1], self.X[:1], self.key[:1], np.array([-1]), hashes)
        self.hash[0] = hashes[0]
        self._xor = hashes[0]
        self.n = 1
        self.n_alive = 1
        self.root = 0
        self.index.clear()
        self.index.insert(0, self.C[0], int(self.key[0]))
        return 0

    def _kill(self, mask: np.ndarray) -> None:
        """Kill the alive nodes where ``mask`` (length n) is True."""
        dead = mask & self.alive[: self.n]
        if dead.any():
            self._xor ^= np.bitwise_xor.reduce(self.hash[: self.n][dead])
            self.alive[: self.n][dead] = False
            self.n_alive -= int(dead.sum())
            self.index.remove_many(np.flatnonzero(dead))

    # -- operations of Alg. 2 --------------------------------------------------------------
    def cut_to_k(self, k_team: int) -> None:
        """Keep only nodes with k <= k_team (determinism rule 2). Slots are k-sorted."""
        cut = int(np.searchsorted(self.k[: self.n], k_team, side="right"))
        if cut < self.n:
            self._kill(np.arange(self.n) >= cut)
            self.alive[cut : self.n] = False
            self.n = max(cut, self.root + 1)

    def prune_to_subtree(self, node: int) -> None:
        """Keep only ``node`` and its descendants; ``node`` becomes the root."""
        keep = _keep_subtree(self.parent, self.alive, self.n, node)
        self._kill(~keep)
        self.root = node
        self.parent[node] = -1
        if self.n_alive * 2 < self.n and self.n > 256:
            self.compact()

    def remove_subtree(self, node: int) -> None:
        """Remove ``node`` and its descendants (lazy check)."""
        sub = _keep_subtree(self.parent, self.alive, self.n, node)
        self._kill(sub)

    def compact(self) -> None:
        """Drop dead slots, keeping creation order; remaps parents."""
        idx = np.flatnonzero(self.alive[: self.n])
        remap = np.full(self.n, -1, dtype=np.int64)
        remap[idx] = np.arange(idx.size)
        for name in ("C", "H", "X", "F", "tick", "k", "key", "cost", "hgoal", "hash"):
            arr = getattr(self, name)
            arr[: idx.size] = arr[idx]
        par = self.parent[idx]
        self.parent[: idx.size] = np.where(par >= 0, remap[np.maximum(par, 0)], -1)
        self.alive[: idx.size] = True
        self.alive[idx.size : self.n] = False
        self.root = int(remap[self.root])
        self.n = int(idx.size)
        self.index.clear()
        self.index.insert_many(
            np.arange(self.n), np.ascontiguousarray(self.C[: self.n]), self.key[: self.n].copy()
        )

    def nearest(self, q: np.ndarray) -> int:
        """Alive node minimising Eq. 20 to ``q``; exact ties go to the smallest key.

        Uses the exact k-d tree index (:mod:`mrptree.planning.nnindex`), whose query cost
        grows sublinearly with the tree.
        """
        return int(self.index.nearest(np.asarray(q, dtype=np.float64)))

    def nearest_scan(self, q: np.ndarray) -> int:
        """Reference brute-force scan (compiled) of :meth:`nearest`, for tests."""
        return int(
            _nearest_scan(self.C, self.alive, self.key, self.n, np.asarray(q, float), self.groups)
        )

    def best_node(self, time_weight: float = 0.0) -> int:
        """Non-root node minimising ``cost-to-go + time_weight * ticks from the root``.

        ``time_weight`` (m per tick) makes the choice prefer paths that get there sooner
        over detours that end a little closer (A*-like ``f = g + h``). The root is
        excluded: at a local minimum of the heuristic the team must still move along the
        most promising branch rather than stop. Returns the root when it has no
        descendants (the path is then empty). Ties: earliest tick, then smallest key.
        """
        b = int(
            _best_node(
                self.hgoal, self.tick, self.key, self.alive, self.n, self.root, float(time_weight)
            )
        )
        return self.root if b < 0 else b

    def best_node_of_largest_branch(self, time_weight: float = 0.0) -> int:
        """The best node (as :meth:`best_node`) among the descendants of the root's child
        with the most descendants; the root when it has no child."""
        b = int(
            _best_in_largest_branch(
                self.parent,
                self.hgoal,
                self.tick,
                self.key,
                self.alive,
                self.n,
                self.root,
                float(time_weight),
            )
        )
        return self.root if b < 0 else b

    def path_to(self, node: int) -> list[int]:
        """Slots from the root to ``node`` (inclusive)."""
        out = []
        i = node
        while i >= 0:
            out.append(i)
            if i == self.root:
                break
            i = int(self.parent[i])
        out.reverse()
        return out

    def fingerprint(self) -> int:
        """64-bit fingerprint of the tree's content (order- and slot-independent)."""
        rk = int(self.key[self.root]) if self.root >= 0 else -1
        h = hashlib.blake2b(digest_size=8)
        h.update(np.array([self.n_alive, rk, int(self._xor)], dtype=np.uint64).tobytes())
        return int.from_bytes(h.digest(), "little")

    def snapshot(self) -> dict[str, np.ndarray]:
        """Alive nodes (centres, parents as indices into the snapshot) for plotting."""
        idx = np.flatnonzero(self.alive[: self.n])
        remap = np.full(self.n, -1, dtype=np.int64)
        remap[idx] = np.arange(idx.size)
        par = self.parent[idx]
        return {
            "centres": self.C[idx].copy(),
            "parents": np.where(par >= 0, remap[np.maximum(par, 0)], -1),
        }

    def content_bytes(self) -> bytes:
        """Canonical bytes of the alive nodes ordered by key (for byte-identity tests)."""
        idx = np.flatnonzero(self.alive[: self.n])
        order = idx[np.argsort(self.key[idx], kind="stable")]
        pk = np.where(self.parent[order] >= 0, self.key[np.maximum(self.parent[order], 0)], -1)
        parts = [self.key[order], pk, self.tick[order], self.C[order], self.H[order], self.X[order]]
        return b"".join(np.ascontiguousarray(p).tobytes() for p in parts)
