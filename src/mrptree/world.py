"""Workspace, box obstacles and the inter-robot constraints G (paper Eqs. 18-19).

The workspace is the box ``[0, size_x] x [0, size_y] x [0, size_z]`` (m). Obstacles are
axis-aligned boxes ``[x0, y0, z0, x1, y1, z1]``. UAVs are spheres of radius
``radius_m`` in 3D; UGVs are discs (their footprint) in the plane, blocked by every
obstacle whose base is below ``ground_clearance_m``.

The inter-robot constraint of Eqs. 18-19 is ``||p_i - p_j|| - rho <= 0`` is a
*violation*; ``rho`` is the minimum separation. By default only same-type pairs are
constrained (UAV-UAV in 3D, UGV-UGV in 2D); ``pairs="all"`` also constrains UAV-UGV
pairs by their horizontal distance. Pair tests use a sort-and-sweep broad phase on x
compiled with numba, so the cost is ``O(n log n + pairs within rho)``, not ``O(n^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

GROUND_CLEARANCE_M = 0.5
"""Obstacles whose base is below this height block ground robots."""


@njit(cache=True)
def box_distance3(p, box):  # pragma: no cover - compiled
    """Euclidean distance from point p (3,) to box [x0,y0,z0,x1,y1,z1] (0 inside)."""
    acc = 0.0
    for a in range(3):
        lo = box[a] - p[a]
        hi = p[a] - box[a + 3]
        d = max(lo, hi, 0.0)
        acc += d * d
    return np.sqrt(acc)


@njit(cache=True)
def box_distance2(x, y, box):  # pragma: no cover - compiled
    dx = max(box[0] - x, x - box[3], 0.0)
    dy = max(box[1] - y, y - box[4], 0.0)
    return np.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def point_free3(p, radius, boxes, size):  # pragma: no cover - compiled
    """True when a sphere at p is inside the workspace and clear of every box."""
    for a in range(3):
        if p[a] - radius < 0.0 or p[a] + radius > size[a]:
            return False
    for b in range(boxes.shape[0]):
        if box_distance3(p, boxes[b]) < radius:
            return False
    return True


@njit(cache=True)
def point_free2(x, y, radius, boxes, size):  # pragma: no cover - compiled
    """True when a disc at (x, y) is inside the workspace and clear of every ground box."""
    if x - radius < 0.0 or x + radius > size[0] or y - radius < 0.0 or y + radius > size[1]:
        return False
    for b in range(boxes.shape[0]):
        if box_distance2(x, y, boxes[b]) < radius:
            return False
    return True


@njit(cache=True)
def sweep_violations(pos, rho, dims, count_only, first_only):  # pragma: no cover - compiled
    """Sort-and-sweep over x: pairs with distance < rho (in the first ``dims`` coords).

    Returns ``(count, min_distance)``; stops early when ``first_only``.
    ``count_only`` is kept for signature symmetry.
    """
    n = pos.shape[0]
    order = np.argsort(pos[:, 0], kind="mergesort")
    count = 0
    dmin = np.inf
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            dx = pos[j, 0] - pos[i, 0]
            if dx >= rho:
                break
            acc = dx * dx
            for d in range(1, dims):
                t = pos[j, d] - pos[i, d]
                acc += t * t
            dist = np.sqrt(acc)
            if dist < dmin:
                dmin = dist
            if dist < rho:
                count += 1
                if first_only:
                    return count, dmin
    return count, dmin


@njit(cache=True)
def min_pair_distance(pos, dims):  # pragma: no cover - compiled
    """Smallest pairwise distance (brute force, for metrics; inf for n < 2)."""
    n = pos.shape[0]
    dmin = np.inf
    for i in range(n):
        for j in range(i + 1, n):
            acc = 0.0
            for d in range(dims):
                t = pos[j, d] - pos[i, d]
                acc += t * t
            if acc < dmin:
                dmin = acc
    return np.sqrt(dmin)


@dataclass(frozen=True)
class World:
    """Workspace box and obstacles, with vectorised queries."""

    size_m: tuple[float, float, float] = (30.0, 40.0, 5.0)
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    ground_clearance_m: float = GROUND_CLEARANCE_M

    def __post_init__(self) -> None:
        obs = np.ascontiguousarray(np.asarray(self.obstacles, dtype=np.float64).reshape(-1, 6))
        obs.setflags(write=False)
        object.__setattr__(self, "obstacles", obs)
        size = np.asarray(self.size_m, dtype=np.float64)
        size.setflags(write=False)
        object.__setattr__(self, "_size", size)
        ground = np.ascontiguousarray(obs[obs[:, 2] < self.ground_clearance_m])
        ground.setflags(write=False)
        object.__setattr__(self, "_ground", ground)

    @property
    def size(self) -> np.ndarray:
        return self._size  # type: ignore[attr-defined,no-any-return]

    @property
    def ground_obstacles(self) -> np.ndarray:
        """Obstacles that block ground robots (base below ``ground_clearance_m``)."""
        return self._ground  # type: ignore[attr-defined,no-any-return]

    # -- vectorised queries -------------------------------------------------------------
    def in_bounds(self, points: np.ndarray, radius: float = 0.0) -> np.ndarray:
        """Points (..., 2 or 3) whose ball of ``radius`` lies inside the workspace."""
        p = np.asarray(points, dtype=np.float64)
        d = p.shape[-1]
        return np.all((p - radius >= 0.0) & (p + radius <= self.size[:d]), axis=-1)

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point (..., 3) to the nearest obstacle (0 inside); inf if none.

        Points with 2 coordinates are measured in the plane against ground obstacles.
        """
        p = np.asarray(points, dtype=np.float64)
        boxes = self.obstacles if p.shape[-1] == 3 else self.ground_obstacles
        if boxes.shape[0] == 0:
            return np.full(p.shape[:-1], np.inf)
        d = p.shape[-1]
        lo = boxes[:, :d]
        hi = boxes[:, 3 : 3 + d]
        q = p[..., None, :]
        gap = np.maximum(np.maximum(lo - q, q - hi), 0.0)
        return np.sqrt((gap**2).sum(-1)).min(-1)

    def in_obstacle(self, points: np.ndarray, radius: float = 0.0) -> np.ndarray:
        """Points (..., 3) in 3D, or (..., 2) footprints, that touch an obstacle."""
        return self.clearance(points) < max(radius, 1e-12)

    def is_free(self, points: np.ndarray, radius: float = 0.0) -> np.ndarray:
        """In bounds and clear of obstacles (3D for (..., 3), footprint for (..., 2))."""
        return self.in_bounds(points, radius) & ~self.in_obstacle(points, radius)


def separation_violations(positions: np.ndarray, rho: float) -> tuple[int, float]:
    """Number of pairs closer than ``rho`` and the minimum pair distance.

    ``positions`` (n, d) with d = 2 (UGVs) or 3 (UAVs).
    """
    pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64))
    if pos.shape[0] < 2:
        return 0, float("inf")
    count, _ = sweep_violations(pos, float(rho), pos.shape[1], True, False)
    return int(count), float(min_pair_distance(pos, pos.shape[1]))
