"""Exact nearest-neighbour index for the nodes of a planning tree.

Every robot of the team grows the same tree from the same samples, so every robot must pick
the *same* nearest node. This module therefore does exact search only, and breaks ties
between points at the same floating-point distance by an integer key (never by slot or
insertion order).

Metric
------
Points live in ``R^dim``. The distance is a weighted sum of Euclidean norms over contiguous
groups of coordinates::

    d(x, y) = sum_g w_g * || x[a_g:b_g] - y[a_g:b_g] ||_2

Design
------
* A static k-d tree (median splits, tight bounding boxes) built by a compiled kernel over an
  array snapshot of the alive points.
* A buffer of recently inserted points, scanned by a compiled loop on every query. When the
  buffer grows past ``max(min_buffer, rebuild_fraction * len(index))`` the tree is rebuilt
  over all alive points and the buffer is emptied.
* Removed tree points are masked (alive flag, plus alive counts per node so that fully dead
  subtrees are skipped); boxes are not shrunk, so box lower bounds stay valid. When more
  than half of the tree's points are dead the tree is rebuilt.

Exactness
---------
All kernels are compiled with ``@njit(cache=True)`` and without ``fastmath``, so every
operation is IEEE-754 round-to-nearest and nothing is re-associated. Tree points and buffer
points are compared with the same function (:func:`_dist`). The box lower bound uses the
very same sequence of operations with each coordinate difference replaced by the difference
to the nearest box face (or 0 inside the box); since IEEE rounding is monotonic, the
computed lower bound is never larger than the computed distance of any point in the box.
Subtrees are pruned only when their lower bound is *strictly* larger than the best distance
found so far, so points at an exactly tied distance are always visited and the smallest key
wins.
"""

from __future__ import annotations

import operator
from collections.abc import Sequence

import numpy as np
from numba import njit

from mrptree.errors import ConfigurationError, MrptreeError, NotFoundError

__all__ = ["EmptyIndexError", "NearestIndex"]

# Columns of the node table ``nodes`` (int64, shape (n_nodes, 5)). Nodes are stored in
# pre-order, so the left child of an internal node ``i`` is always ``i + 1``.
_START = 0  # first tree position of the node's points
_END = 1  # one past the last tree position
_RIGHT = 2  # right child, or -1 for a leaf
_ALIVE = 3  # number of alive points below the node
_PARENT = 4  # parent node, or -1 for the root

# Columns of ``tree_meta`` (int64, shape (n_tree, 3)) and ``buf_meta`` (shape (cap, 2)).
_KEY = 0
_SLOT = 1
_LIVE = 2  # tree only: 1 alive, 0 removed

_NO_SLOT = -1  # query result: index empty
_BAD_QUERY = -2  # query result: non-finite query coordinates
_OCCUPIED = -1  # insert result: slot already alive
_NOT_FINITE = -2  # insert result: non-finite point


class EmptyIndexError(MrptreeError, ValueError):
    """A nearest-neighbour query was made on an index holding no alive point."""


# --------------------------------------------------------------------------------------
# compiled kernels
# --------------------------------------------------------------------------------------


@njit(cache=True)
def _dist(q, pts, i, groups, weights):
    """Weighted group distance between ``q`` and row ``i`` of ``pts``.

    This is the single formula used for every final distance comparison (tree and buffer).
    """
    total = 0.0
    for g in range(groups.shape[0]):
        acc = 0.0
        for c in range(groups[g, 0], groups[g, 1]):
            diff = q[c] - pts[i, c]
            acc += diff * diff
        total += weights[g] * np.sqrt(acc)
    return total


@njit(cache=True)
def _box_lower_bound(q, box, node, groups, weights):
    """Lower bound of ``_dist(q, p)`` over all points ``p`` inside the box of ``node``.

    Same operation sequence as :func:`_dist`; each difference is taken to the nearest box
    face (0 if ``q`` is inside the slab), so by monotonic rounding the result is never
    larger than the computed distance of any point in the box.
    """
    total = 0.0
    for g in range(groups.shape[0]):
        acc = 0.0
        for c in range(groups[g, 0], groups[g, 1]):
            qc = q[c]
            lo = box[node, 0, c]
            if qc < lo:
                diff = qc - lo
            else:
                hi = box[node, 1, c]
                if qc > hi:
                    diff = qc - hi
                else:
                    diff = 0.0
            acc += diff * diff
        total += weights[g] * np.sqrt(acc)
    return total


@njit(cache=True)
def _better(d, k, s, best_d, best_k, best_s):
    """Total order used to pick the winner: distance, then key, then slot."""
    if best_s < 0:
        return True
    if d < best_d:
        return True
    if d == best_d:
        if k < best_k:
            return True
        if k == best_k and s < best_s:
            return True
    return False


@njit(cache=True)
def _nearest_core(
    q, groups, weights, tree_pts, tree_meta, nodes, box, depth, buf_pts, buf_meta, buf_n
):
    """Slot of the alive point nearest to ``q`` (ties: smallest key), or -1 if none."""
    for c in range(q.shape[0]):
        if not np.isfinite(q[c]):
            return _BAD_QUERY
    best_s = -1
    best_k = 0
    best_d = np.inf

    # buffer of recent inserts: plain compiled scan
    for i in range(buf_n):
        d = _dist(q, buf_pts, i, groups, weights)
        k = buf_meta[i, _KEY]
        s = buf_meta[i, _SLOT]
        if _better(d, k, s, best_d, best_k, best_s):
            best_d = d
            best_k = k
            best_s = s

    # k-d tree: depth first, nearer child first, farther child on an explicit stack
    if nodes.shape[0] > 0 and nodes[0, _ALIVE] > 0:
        stack_node = np.empty(depth + 2, np.int64)
        stack_lb = np.empty(depth + 2, np.float64)
        top = 0
        node = 0
        lb = _box_lower_bound(q, box, 0, groups, weights)
        while True:
            descended = False
            if best_s < 0 or lb <= best_d:
                right = nodes[node, _RIGHT]
                if right < 0:
                    for p in range(nodes[node, _START], nodes[node, _END]):
                        if tree_meta[p, _LIVE] != 0:
                            d = _dist(q, tree_pts, p, groups, weights)
                            k = tree_meta[p, _KEY]
                            s = tree_meta[p, _SLOT]
                            if _better(d, k, s, best_d, best_k, best_s):
                                best_d = d
                                best_k = k
                                best_s = s
                else:
                    left = node + 1
                    left_alive = nodes[left, _ALIVE] > 0
                    right_alive = nodes[right, _ALIVE] > 0
                    if left_alive and right_alive:
                        lb_l = _box_lower_bound(q, box, left, groups, weights)
                        lb_r = _box_lower_bound(q, box, right, groups, weights)
                        if lb_r < lb_l:
                            stack_node[top] = left
                            stack_lb[top] = lb_l
                            node = right
                            lb = lb_r
                        else:
                            stack_node[top] = right
                            stack_lb[top] = lb_r
                            node = left
                            lb = lb_l
                        top += 1
                        descended = True
                    elif left_alive:
                        node = left
                        lb = _box_lower_bound(q, box, left, groups, weights)
                        descended = True
                    elif right_alive:
                        node = right
                        lb = _box_lower_bound(q, box, right, groups, weights)
                        descended = True
            if descended:
                continue
            found = False
            while top > 0:
                top -= 1
                if best_s < 0 or stack_lb[top] <= best_d:
                    node = stack_node[top]
                    lb = stack_lb[top]
                    found = True
                    break
            if not found:
                break
    return best_s


@njit(cache=True)
def _nearest_one(
    q, groups, weights, tree_pts, tree_meta, nodes, box, depth, buf_pts, buf_meta, buf_n
):
    return _nearest_core(
        q, groups, weights, tree_pts, tree_meta, nodes, box, depth, buf_pts, buf_meta, buf_n
    )


@njit(cache=True)
def _nearest_batch(
    qs, groups, weights, tree_pts, tree_meta, nodes, box, depth, buf_pts, buf_meta, buf_n
):
    out = np.empty(qs.shape[0], np.int64)
    for j in range(qs.shape[0]):
        out[j] = _nearest_core(
            qs[j], groups, weights, tree_pts, tree_meta, nodes, box, depth, buf_pts, buf_meta, buf_n
        )
    return out


@njit(cache=True)
def _swap_rows(pts, order, i, j):
    tmp = order[i]
    order[i] = order[j]
    order[j] = tmp
    for c in range(pts.shape[1]):
        v = pts[i, c]
        pts[i, c] = pts[j, c]
        pts[j, c] = v


@njit(cache=True)
def _median3(a, b, c):
    if a < b:
        if b < c:
            return b
        if a < c:
            return c
        return a
    if a < c:
        return a
    if b < c:
        return c
    return b


@njit(cache=True)
def _partition(pts, order, axis, left, right, pivot):
    """Hoare partition of rows ``left..right`` (inclusive) around ``pivot``, which must be
    the value of one of those rows. Returns ``(j, i)``: rows ``left..j`` are <= pivot, rows
    ``i..right`` are >= pivot and rows strictly between equal it.
    """
    i = left
    j = right
    while i <= j:
        while pts[i, axis] < pivot:
            i += 1
        while pts[j, axis] > pivot:
            j -= 1
        if i <= j:
            _swap_rows(pts, order, i, j)
            i += 1
            j -= 1
    return j, i


@njit(cache=True)
def _select(pts, order, axis, lo, hi, k):
    """Reorder rows ``lo:hi`` of ``pts`` (and ``order`` alongside) by column ``axis`` so
    that row ``k`` holds the value it would hold if sorted (Hoare's FIND)."""
    left = lo
    right = hi - 1
    while right > left:
        pivot = _median3(pts[left, axis], pts[(left + right) >> 1, axis], pts[right, axis])
        j, i = _partition(pts, order, axis, left, right, pivot)
        if k <= j:
            right = j
        elif k >= i:
            left = i
        else:
            break


@njit(cache=True)
def _split(pts, order, axis, lo, hi):
    """Split rows ``lo:hi`` by column ``axis`` near the median; returns the split row ``s``.

    Every row in ``lo:s`` has a value <= every row in ``s:hi``, and both parts hold at
    least a quarter of the rows. A single partition around a ninther pivot is tried first;
    an exact median selection is the fallback. (The k-d tree stays correct whatever the
    split, because node boxes are computed from the points themselves; only its balance
    depends on it.)
    """
    count = hi - lo
    mid = lo + count // 2
    step = (count - 1) // 8
    pivot = _median3(
        _median3(pts[lo, axis], pts[lo + step, axis], pts[lo + 2 * step, axis]),
        _median3(pts[lo + 3 * step, axis], pts[lo + 4 * step, axis], pts[lo + 5 * step, axis]),
        _median3(pts[lo + 6 * step, axis], pts[lo + 7 * step, axis], pts[lo + 8 * step, axis]),
    )
    j, i = _partition(pts, order, axis, lo, hi - 1, pivot)
    # any s in [j + 1, i] separates the two sides; take the one closest to the median
    s = mid
    if s < j + 1:
        s = j + 1
    elif s > i:
        s = i
    quarter = count // 4
    if s - lo >= quarter and hi - s >= quarter and s > lo and s < hi:
        return s
    _select(pts, order, axis, lo, hi, mid)
    return mid


@njit(cache=True)
def _build_tree(pts, coord_w, leaf_size):
    """Build a median-split k-d tree over the rows of ``pts``, reordering them in place.

    Parameters
    ----------
    pts : (m, dim) float64
        Points; on return row ``p`` holds the point stored at tree position ``p``.
    coord_w : (dim,) float64
        Weight of each coordinate; the split axis maximises weight times box extent.
    leaf_size : int
        Largest leaf.

    Returns
    -------
    order : (m,) int64
        Original row of the point now at each tree position.
    nodes : (n_nodes, 5) int64
        Node table in pre-order (see module constants).
    box : (n_nodes, 2, dim) float64
        Tight bounding box (min, max) of each node's points.
    pos_leaf : (m,) int64
        Leaf node holding each tree position.
    depth : int
        Largest root-to-leaf edge count.
    """
    m = pts.shape[0]
    dim = pts.shape[1]
    order = np.arange(m)
    min_leaf = max(1, (leaf_size + 1) // 4)  # children hold >= a quarter (see _split)
    max_nodes = 2 * (m // min_leaf) + 1
    nodes = np.empty((max_nodes, 5), np.int64)
    box = np.empty((max_nodes, 2, dim), np.float64)
    pos_leaf = np.empty(m, np.int64)
    # work stack (start, end, parent, depth): grows by one per level and a child holds at most
    # 3/4 of its parent's points, so depth <= log(m) / log(4/3) < 160 for any m < 2**66
    work = np.empty((168, 4), np.int64)
    top = 0
    if m > 0:
        work[0, 0] = 0
        work[0, 1] = m
        work[0, 2] = -1
        work[0, 3] = 0
        top = 1
    n_nodes = 0
    max_depth = 0
    while top > 0:
        top -= 1
        start = work[top, 0]
        end = work[top, 1]
        parent = work[top, 2]
        dep = work[top, 3]
        node = n_nodes
        n_nodes += 1
        if parent >= 0 and node != parent + 1:
            nodes[parent, _RIGHT] = node
        nodes[node, _START] = start
        nodes[node, _END] = end
        nodes[node, _RIGHT] = -1
        nodes[node, _ALIVE] = end - start
        nodes[node, _PARENT] = parent
        if dep > max_depth:
            max_depth = dep
        for c in range(dim):
            box[node, 0, c] = pts[start, c]
            box[node, 1, c] = pts[start, c]
        for p in range(start + 1, end):
            for c in range(dim):
                v = pts[p, c]
                if v < box[node, 0, c]:
                    box[node, 0, c] = v
                elif v > box[node, 1, c]:
                    box[node, 1, c] = v
        count = end - start
        axis = -1
        if count > leaf_size:
            best_spread = 0.0
            for c in range(dim):
                spread = coord_w[c] * (box[node, 1, c] - box[node, 0, c])
                if spread > best_spread:
                    best_spread = spread
                    axis = c
        if axis < 0:  # small enough, or all points identical
            for p in range(start, end):
                pos_leaf[p] = node
            continue
        mid = _split(pts, order, axis, start, end)
        work[top, 0] = mid
        work[top, 1] = end
        work[top, 2] = node
        work[top, 3] = dep + 1
        top += 1
        work[top, 0] = start
        work[top, 1] = mid
        work[top, 2] = node
        work[top, 3] = dep + 1
        top += 1
    return order, nodes[:n_nodes].copy(), box[:n_nodes].copy(), pos_leaf, max_depth


@njit(cache=True)
def _rebuild(
    slot_pts, slot_key, slot_tree_pos, slot_buf_pos, tree_meta, buf_meta, buf_n, coord_w, leaf_size
):
    """Gather every alive point (tree and buffer) and build a fresh tree over them."""
    n_tree = tree_meta.shape[0]
    count = 0
    for p in range(n_tree):
        if tree_meta[p, _LIVE] != 0:
            count += 1
    total = count + buf_n
    slots = np.empty(total, np.int64)
    j = 0
    for p in range(n_tree):
        if tree_meta[p, _LIVE] != 0:
            slots[j] = tree_meta[p, _SLOT]
            j += 1
    for i in range(buf_n):
        slots[j] = buf_meta[i, _SLOT]
        j += 1
    dim = slot_pts.shape[1]
    pts = np.empty((total, dim), np.float64)
    for i in range(total):
        for c in range(dim):
            pts[i, c] = slot_pts[slots[i], c]
    order, nodes, box, pos_leaf, depth = _build_tree(pts, coord_w, leaf_size)
    meta = np.empty((total, 3), np.int64)
    for p in range(total):
        s = slots[order[p]]
        meta[p, _KEY] = slot_key[s]
        meta[p, _SLOT] = s
        meta[p, _LIVE] = 1
        slot_tree_pos[s] = p
        slot_buf_pos[s] = -1
    return pts, meta, nodes, box, pos_leaf, depth


@njit(cache=True)
def _insert_one(
    slot, point, key, slot_pts, slot_key, slot_tree_pos, slot_buf_pos, buf_pts, buf_meta, buf_n
):
    """Append one point to the buffer. Returns the new buffer size or a negative code."""
    if slot_tree_pos[slot] >= 0 or slot_buf_pos[slot] >= 0:
        return _OCCUPIED
    dim = point.shape[0]
    for c in range(dim):
        if not np.isfinite(point[c]):
            return _NOT_FINITE
    for c in range(dim):
        slot_pts[slot, c] = point[c]
        buf_pts[buf_n, c] = point[c]
    slot_key[slot] = key
    buf_meta[buf_n, _KEY] = key
    buf_meta[buf_n, _SLOT] = slot
    slot_buf_pos[slot] = buf_n
    return buf_n + 1


@njit(cache=True)
def _insert_batch(slots, points, keys, slot_pts, slot_key, slot_buf_pos, buf_pts, buf_meta, buf_n):
    """Append validated points (free, distinct slots; finite points) to the buffer."""
    dim = points.shape[1]
    for j in range(slots.shape[0]):
        s = slots[j]
        for c in range(dim):
            slot_pts[s, c] = points[j, c]
            buf_pts[buf_n, c] = points[j, c]
        slot_key[s] = keys[j]
        buf_meta[buf_n, _KEY] = keys[j]
        buf_meta[buf_n, _SLOT] = s
        slot_buf_pos[s] = buf_n
        buf_n += 1
    return buf_n


@njit(cache=True)
def _remove_core(
    slot, slot_tree_pos, slot_buf_pos, tree_meta, pos_leaf, nodes, buf_pts, buf_meta, buf_n
):
    """Remove one slot. Returns (new buffer size, 1 if it was a tree point); size -1: absent."""
    p = slot_tree_pos[slot]
    if p >= 0:
        tree_meta[p, _LIVE] = 0
        node = pos_leaf[p]
        while node >= 0:
            nodes[node, _ALIVE] -= 1
            node = nodes[node, _PARENT]
        slot_tree_pos[slot] = -1
        return buf_n, 1
    b = slot_buf_pos[slot]
    if b < 0:
        return -1, 0
    last = buf_n - 1
    if b != last:
        for c in range(buf_pts.shape[1]):
            buf_pts[b, c] = buf_pts[last, c]
        buf_meta[b, _KEY] = buf_meta[last, _KEY]
        moved = buf_meta[last, _SLOT]
        buf_meta[b, _SLOT] = moved
        slot_buf_pos[moved] = b
    slot_buf_pos[slot] = -1
    return last, 0


@njit(cache=True)
def _remove_one(
    slot, slot_tree_pos, slot_buf_pos, tree_meta, pos_leaf, nodes, buf_pts, buf_meta, buf_n
):
    return _remove_core(
        slot, slot_tree_pos, slot_buf_pos, tree_meta, pos_leaf, nodes, buf_pts, buf_meta, buf_n
    )


@njit(cache=True)
def _remove_batch(
    slots, slot_tree_pos, slot_buf_pos, tree_meta, pos_leaf, nodes, buf_pts, buf_meta, buf_n
):
    tree_removed = 0
    for j in range(slots.shape[0]):
        buf_n, t = _remove_core(
            slots[j],
            slot_tree_pos,
            slot_buf_pos,
            tree_meta,
            pos_leaf,
            nodes,
            buf_pts,
            buf_meta,
            buf_n,
        )
        tree_removed += t
    return buf_n, tree_removed


# --------------------------------------------------------------------------------------
# public class
# --------------------------------------------------------------------------------------


def _check_groups(
    dim: int, groups: Sequence[tuple[int, int, float]]
) -> tuple[np.ndarray, np.ndarray]:
    if dim < 1:
        raise ConfigurationError(f"dim must be >= 1, got {dim}")
    if len(groups) == 0:
        raise ConfigurationError("groups must not be empty")
    bounds = np.empty((len(groups), 2), np.int64)
    weights = np.empty(len(groups), np.float64)
    expect = 0
    for g, group in enumerate(groups):
        if len(group) != 3:
            raise ConfigurationError(f"group {g} must be (start, stop, weight), got {group!r}")
        a, b, w = group
        a = operator.index(a)
        b = operator.index(b)
        w = float(w)
        if a != expect or b <= a:
            raise ConfigurationError(
                f"groups must be contiguous, non-empty and in order starting at 0; group {g} "
                f"is ({a}, {b}) but should start at {expect}"
            )
        if not (np.isfinite(w) and w > 0.0):
            raise ConfigurationError(f"group {g} weight must be finite and > 0, got {w}")
        bounds[g] = (a, b)
        weights[g] = w
        expect = b
    if expect != dim:
        raise ConfigurationError(f"groups cover coordinates 0..{expect}, expected 0..{dim}")
    return bounds, weights


class NearestIndex:
    """Exact nearest-neighbour index for tree nodes under a weighted group metric.

    The distance between ``x`` and ``y`` is
    ``sum_g w_g * ||x[a_g:b_g] - y[a_g:b_g]||_2``. Points are addressed by a caller-chosen
    integer *slot* (e.g. the node id) and carry an int64 *key* used to break exact distance
    ties: among points at the same floating-point distance the smallest key wins, so two
    indexes holding the same (point, key) pairs return the node with the same key whatever
    the slots, the insertion order or the internal tree layout. Keys are expected to be
    unique; if two alive points share a key and tie, the smaller slot wins.

    Parameters
    ----------
    dim : int
        Dimension of the points.
    groups : sequence of (int, int, float)
        ``(start, stop, weight)`` triples; contiguous, in order, covering ``0..dim``;
        weights finite and > 0. ``[(0, dim, 1.0)]`` is the plain Euclidean metric.
    capacity : int, optional
        Initial number of slots; grows automatically. Default 1024.
    leaf_size : int, optional
        Largest number of points in a k-d tree leaf. Default 12.
    min_buffer : int, optional
        The tree is rebuilt when the insert buffer holds more than
        ``max(min_buffer, rebuild_fraction * len(self))`` points. Default 64.
    rebuild_fraction : float, optional
        See ``min_buffer``. Default 0.03.

    Raises
    ------
    ValueError
        If ``groups`` do not partition ``0..dim`` or a weight is not positive.

    Examples
    --------
    >>> idx = NearestIndex(5, [(0, 3, 1.0), (3, 5, 4.0)])
    >>> idx.insert(0, np.zeros(5), key=10)
    >>> idx.insert(1, np.ones(5), key=11)
    >>> idx.nearest(np.full(5, 0.2))
    0
    """

    def __init__(
        self,
        dim: int,
        groups: Sequence[tuple[int, int, float]],
        capacity: int = 1024,
        *,
        leaf_size: int = 12,
        min_buffer: int = 64,
        rebuild_fraction: float = 0.03,
    ) -> None:
        dim = operator.index(dim)
        self._groups, self._weights = _check_groups(dim, groups)
        self._dim = dim
        capacity = max(1, operator.index(capacity))
        self._leaf_size = operator.index(leaf_size)
        if self._leaf_size < 1:
            raise ConfigurationError(f"leaf_size must be >= 1, got {leaf_size}")
        self._min_buffer = max(1, operator.index(min_buffer))
        self._rebuild_fraction = float(rebuild_fraction)
        if not (0.0 <= self._rebuild_fraction <= 1.0):
            raise ConfigurationError(f"rebuild_fraction must lie in [0, 1], got {rebuild_fraction}")
        # weight of each coordinate (used to choose split axes)
        self._coord_w = np.empty(dim, np.float64)
        for (a, b), w in zip(self._groups, self._weights, strict=True):
            self._coord_w[a:b] = w
        # per-slot storage
        self._slot_pts = np.zeros((capacity, dim), np.float64)
        self._slot_key = np.zeros(capacity, np.int64)
        self._slot_tree_pos = np.full(capacity, -1, np.int64)
        self._slot_buf_pos = np.full(capacity, -1, np.int64)
        # buffer of recent inserts
        self._buf_pts = np.zeros((max(2 * self._min_buffer, 16), dim), np.float64)
        self._buf_meta = np.zeros((self._buf_pts.shape[0], 2), np.int64)
        self._buf_n = 0
        self._n_alive = 0
        self._reset_tree()

    # ------------------------------------------------------------------ properties
    @property
    def dim(self) -> int:
        """int : Dimension of the points."""
        return self._dim

    @property
    def groups(self) -> list[tuple[int, int, float]]:
        """list of (int, int, float) : The metric's ``(start, stop, weight)`` groups."""
        return [
            (int(a), int(b), float(w))
            for (a, b), w in zip(self._groups, self._weights, strict=True)
        ]

    @property
    def capacity(self) -> int:
        """int : Number of slots currently allocated (grows on demand)."""
        return int(self._slot_key.shape[0])

    @property
    def buffer_size(self) -> int:
        """int : Points in the insertion buffer (not yet in the k-d tree)."""
        return int(self._buf_n)

    def __len__(self) -> int:
        """Number of alive points."""
        return self._n_alive

    def __contains__(self, slot: object) -> bool:
        """Whether ``slot`` holds an alive point."""
        try:
            s = operator.index(slot)  # type: ignore[arg-type]
        except TypeError:
            return False
        if s < 0 or s >= self._slot_key.shape[0]:
            return False
        return bool(self._slot_tree_pos[s] >= 0 or self._slot_buf_pos[s] >= 0)

    def __repr__(self) -> str:
        return (
            f"NearestIndex(dim={self._dim}, groups={self.groups}, alive={self._n_alive}, "
            f"tree={self._tree_n - self._tree_dead}, buffer={self._buf_n})"
        )

    # ------------------------------------------------------------------ internals
    def _reset_tree(self) -> None:
        dim = self._dim
        self._tree_pts = np.zeros((0, dim), np.float64)
        self._tree_meta = np.zeros((0, 3), np.int64)
        self._nodes = np.zeros((0, 5), np.int64)
        self._box = np.zeros((0, 2, dim), np.float64)
        self._pos_leaf = np.zeros(0, np.int64)
        self._depth = 0
        self._tree_n = 0
        self._tree_dead = 0

    def _grow_slots(self, need: int) -> None:
        cap = self._slot_key.shape[0]
        if need <= cap:
            return
        new_cap = max(need, 2 * cap)
        pts = np.zeros((new_cap, self._dim), np.float64)
        pts[:cap] = self._slot_pts
        key = np.zeros(new_cap, np.int64)
        key[:cap] = self._slot_key
        tpos = np.full(new_cap, -1, np.int64)
        tpos[:cap] = self._slot_tree_pos
        bpos = np.full(new_cap, -1, np.int64)
        bpos[:cap] = self._slot_buf_pos
        self._slot_pts, self._slot_key = pts, key
        self._slot_tree_pos, self._slot_buf_pos = tpos, bpos

    def _grow_buffer(self, need: int) -> None:
        cap = self._buf_meta.shape[0]
        if need <= cap:
            return
        new_cap = max(need, 2 * cap)
        pts = np.zeros((new_cap, self._dim), np.float64)
        pts[: self._buf_n] = self._buf_pts[: self._buf_n]
        meta = np.zeros((new_cap, 2), np.int64)
        meta[: self._buf_n] = self._buf_meta[: self._buf_n]
        self._buf_pts, self._buf_meta = pts, meta

    def _maybe_rebuild(self) -> None:
        if self._n_alive == 0:
            if self._tree_n or self._buf_n:
                self._reset_tree()
                self._buf_n = 0
            return
        limit = max(self._min_buffer, int(self._rebuild_fraction * self._n_alive))
        if self._buf_n > limit or 2 * self._tree_dead > self._tree_n:
            self.rebuild()

    # ------------------------------------------------------------------ mutation
    def rebuild(self) -> None:
        """Rebuild the k-d tree over all alive points and empty the insert buffer.

        Called automatically; exposed to force a rebuild (e.g. before a query burst).
        """
        if self._n_alive == 0:
            self._reset_tree()
            self._buf_n = 0
            return
        tree_pts, tree_meta, nodes, box, pos_leaf, depth = _rebuild(
            self._slot_pts,
            self._slot_key,
            self._slot_tree_pos,
            self._slot_buf_pos,
            self._tree_meta,
            self._buf_meta,
            self._buf_n,
            self._coord_w,
            self._leaf_size,
        )
        self._tree_pts, self._tree_meta = tree_pts, tree_meta
        self._nodes, self._box, self._pos_leaf = nodes, box, pos_leaf
        self._depth = int(depth)
        self._tree_n = int(tree_meta.shape[0])
        self._tree_dead = 0
        self._buf_n = 0

    def insert(self, slot: int, point: np.ndarray, key: int) -> None:
        """Insert a point.

        Parameters
        ----------
        slot : int
            Caller-chosen id, ``>= 0``; must not currently hold an alive point (a removed
            slot can be reused). Capacity grows as needed.
        point : array_like, shape (dim,)
            Coordinates; converted to float64, must be finite.
        key : int
            int64 tie-break key (smaller wins among exact distance ties).

        Raises
        ------
        ValueError
            If ``slot`` is negative or already alive, or ``point`` has the wrong shape or
            non-finite values.
        """
        slot = operator.index(slot)
        key = operator.index(key)
        if slot < 0:
            raise ConfigurationError(f"slot must be >= 0, got {slot}")
        p = np.ascontiguousarray(point, dtype=np.float64)
        if p.shape != (self._dim,):
            raise ConfigurationError(f"point must have shape ({self._dim},), got {p.shape}")
        if slot >= self._slot_key.shape[0]:
            self._grow_slots(slot + 1)
        if self._buf_n >= self._buf_meta.shape[0]:
            self._grow_buffer(self._buf_n + 1)
        r = _insert_one(
            slot,
            p,
            key,
            self._slot_pts,
            self._slot_key,
            self._slot_tree_pos,
            self._slot_buf_pos,
            self._buf_pts,
            self._buf_meta,
            self._buf_n,
        )
        if r < 0:
            if r == _OCCUPIED:
                raise ConfigurationError(
                    f"slot {slot} already holds an alive point; remove it first"
                )
            raise ConfigurationError(f"point must be finite, got {p}")
        self._buf_n = r
        self._n_alive += 1
        if r > self._min_buffer:
            self._maybe_rebuild()

    def insert_many(self, slots: np.ndarray, points: np.ndarray, keys: np.ndarray) -> None:
        """Insert several points at once (all or nothing).

        Parameters
        ----------
        slots : array_like of int, shape (m,)
            Distinct free slots, ``>= 0``.
        points : array_like, shape (m, dim)
            Finite coordinates.
        keys : array_like of int, shape (m,)
            int64 tie-break keys.

        Raises
        ------
        ValueError
            If shapes disagree, a slot is negative, repeated or alive, or a point is not
            finite. Nothing is inserted in that case.
        """
        s = np.asarray(slots)
        if s.ndim != 1 or (s.size and not np.issubdtype(s.dtype, np.integer)):
            raise ConfigurationError("slots must be a 1-D integer array")
        s = s.astype(np.int64, copy=False)
        m = s.shape[0]
        p = np.ascontiguousarray(points, dtype=np.float64)
        if p.shape != (m, self._dim):
            raise ConfigurationError(f"points must have shape ({m}, {self._dim}), got {p.shape}")
        k = np.asarray(keys)
        if k.shape != (m,) or (m and not np.issubdtype(k.dtype, np.integer)):
            raise ConfigurationError(f"keys must be a 1-D integer array of length {m}")
        k = k.astype(np.int64, copy=False)
        if m == 0:
            return
        if s.min() < 0:
            raise ConfigurationError("slots must be >= 0")
        if np.unique(s).shape[0] != m:
            raise ConfigurationError("slots must be distinct")
        if not np.isfinite(p).all():
            raise ConfigurationError("points must be finite")
        cap = self._slot_key.shape[0]
        inside = s[s < cap]
        if (self._slot_tree_pos[inside] >= 0).any() or (self._slot_buf_pos[inside] >= 0).any():
            raise ConfigurationError("some slots already hold alive points; remove them first")
        self._grow_slots(int(s.max()) + 1)
        self._grow_buffer(self._buf_n + m)
        self._buf_n = int(
            _insert_batch(
                s,
                p,
                k,
                self._slot_pts,
                self._slot_key,
                self._slot_buf_pos,
                self._buf_pts,
                self._buf_meta,
                self._buf_n,
            )
        )
        self._n_alive += m
        self._maybe_rebuild()

    def remove(self, slot: int) -> None:
        """Remove the point held by ``slot``; the slot may be reused afterwards.

        Raises
        ------
        KeyError
            If ``slot`` holds no alive point.
        """
        slot = operator.index(slot)
        if slot < 0 or slot >= self._slot_key.shape[0]:
            raise NotFoundError(slot)
        buf_n, in_tree = _remove_one(
            slot,
            self._slot_tree_pos,
            self._slot_buf_pos,
            self._tree_meta,
            self._pos_leaf,
            self._nodes,
            self._buf_pts,
            self._buf_meta,
            self._buf_n,
        )
        if buf_n < 0:
            raise NotFoundError(slot)
        self._buf_n = buf_n
        self._tree_dead += in_tree
        self._n_alive -= 1
        self._maybe_rebuild()

    def remove_many(self, slots: np.ndarray) -> None:
        """Remove several slots at once (all or nothing).

        Raises
        ------
        KeyError
            If a slot is repeated or holds no alive point. Nothing is removed in that case.
        """
        s = np.asarray(slots)
        if s.ndim != 1 or (s.size and not np.issubdtype(s.dtype, np.integer)):
            raise ConfigurationError("slots must be a 1-D integer array")
        s = s.astype(np.int64, copy=False)
        m = s.shape[0]
        if m == 0:
            return
        cap = self._slot_key.shape[0]
        bad = (s < 0) | (s >= cap)
        if bad.any():
            raise NotFoundError(int(s[bad][0]))
        dead = (self._slot_tree_pos[s] < 0) & (self._slot_buf_pos[s] < 0)
        if dead.any():
            raise NotFoundError(int(s[dead][0]))
        if np.unique(s).shape[0] != m:
            raise NotFoundError("slots must be distinct")
        buf_n, in_tree = _remove_batch(
            s,
            self._slot_tree_pos,
            self._slot_buf_pos,
            self._tree_meta,
            self._pos_leaf,
            self._nodes,
            self._buf_pts,
            self._buf_meta,
            self._buf_n,
        )
        self._buf_n = int(buf_n)
        self._tree_dead += int(in_tree)
        self._n_alive -= m
        self._maybe_rebuild()

    def clear(self) -> None:
        """Remove every point (capacity is kept)."""
        self._slot_tree_pos.fill(-1)
        self._slot_buf_pos.fill(-1)
        self._buf_n = 0
        self._n_alive = 0
        self._reset_tree()

    # ------------------------------------------------------------------ queries
    def nearest(self, q: np.ndarray) -> int:
        """Slot of the alive point nearest to ``q``.

        Parameters
        ----------
        q : array_like, shape (dim,)
            Finite query point.

        Returns
        -------
        int
            Slot minimizing the distance; among exact (floating-point equal) ties the point
            with the smallest key wins.

        Raises
        ------
        EmptyIndexError
            If the index holds no alive point (subclass of ``ValueError``).
        ValueError
            If ``q`` has the wrong shape or non-finite values.
        """
        if self._n_alive == 0:
            raise EmptyIndexError("nearest() on an empty NearestIndex")
        qa = np.ascontiguousarray(q, dtype=np.float64)
        if qa.shape != (self._dim,):
            raise ConfigurationError(f"query must have shape ({self._dim},), got {qa.shape}")
        s = _nearest_one(
            qa,
            self._groups,
            self._weights,
            self._tree_pts,
            self._tree_meta,
            self._nodes,
            self._box,
            self._depth,
            self._buf_pts,
            self._buf_meta,
            self._buf_n,
        )
        if s < 0:
            raise ConfigurationError(f"query must be finite, got {qa}")
        return s

    def nearest_many(self, qs: np.ndarray) -> np.ndarray:
        """Nearest slot for each row of ``qs`` (same rule as :meth:`nearest`).

        Parameters
        ----------
        qs : array_like, shape (m, dim)
            Finite query points.

        Returns
        -------
        ndarray of int64, shape (m,)

        Raises
        ------
        EmptyIndexError
            If the index holds no alive point.
        ValueError
            If ``qs`` has the wrong shape or non-finite values.
        """
        if self._n_alive == 0:
            raise EmptyIndexError("nearest_many() on an empty NearestIndex")
        qa = np.ascontiguousarray(qs, dtype=np.float64)
        if qa.ndim != 2 or qa.shape[1] != self._dim:
            raise ConfigurationError(f"queries must have shape (m, {self._dim}), got {qa.shape}")
        out = _nearest_batch(
            qa,
            self._groups,
            self._weights,
            self._tree_pts,
            self._tree_meta,
            self._nodes,
            self._box,
            self._depth,
            self._buf_pts,
            self._buf_meta,
            self._buf_n,
        )
        if out.shape[0] and out.min() < 0:
            raise ConfigurationError("queries must be finite")
        return out

    def key(self, slot: int) -> int:
        """Tie-break key of the alive point in ``slot``.

        Raises
        ------
        KeyError
            If ``slot`` holds no alive point.
        """
        if slot not in self:
            raise NotFoundError(slot)
        return int(self._slot_key[slot])

    def point(self, slot: int) -> np.ndarray:
        """Copy of the coordinates of the alive point in ``slot``.

        Raises
        ------
        KeyError
            If ``slot`` holds no alive point.
        """
        if slot not in self:
            raise NotFoundError(slot)
        return self._slot_pts[slot].copy()
