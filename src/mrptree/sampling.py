"""The deterministic sample sequence S(k) (paper Eq. 6, Assumption 2).

``S(k)`` is a pure function of ``(seed, k)``: random access by k, identical across
processes, runs and machines (integer arithmetic and IEEE doubles only). Two modes:

* ``philox``-style counter-based pseudo-random numbers: uniform doubles from a keyed
  integer hash (SplitMix64 finaliser applied to ``(seed, k, draw)``). We use a hash
  rather than numpy's Philox bit generator because a generator object per k costs ~10 us,
  while the hash is a few ns inside compiled code; both are counter-based.
* ``halton``: the Halton sequence (radical inverse in the first primes) at index
  ``k + 1``, with a seed-dependent Cranley-Patterson rotation (a different one for
  each rejection retry).

Samples are drawn in W_free by rejection: draw j = 0, 1, ... of the same k is tried
until the formation placed at the sample is free (at most ``MAX_TRIES``). The goal bias
is decided by the same keyed draw (its own draw index), so it is deterministic too.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

MAX_TRIES = 64
_PRIMES = np.array([2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37, 41, 43, 47, 53], dtype=np.int64)
_GOAL_DRAW = 1000003  # draw index reserved for the goal-bias decision


@njit(cache=True)
def splitmix64(z):  # pragma: no cover - compiled
    z = uint64(z) + uint64(0x9E3779B97F4A7C15)
    z = (z ^ (z >> uint64(30))) * uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> uint64(27))) * uint64(0x94D049BB133111EB)
    return z ^ (z >> uint64(31))


@njit(cache=True)
def keyed_uniform(seed, k, draw):  # pragma: no cover - compiled
    """Uniform double in [0, 1) that depends only on (seed, k, draw)."""
    h = splitmix64(uint64(seed))
    h = splitmix64(h ^ uint64(k))
    h = splitmix64(h ^ uint64(draw))
    return float(h >> uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def radical_inverse(index, base):  # pragma: no cover - compiled
    f = 1.0
    r = 0.0
    i = index
    while i > 0:
        f /= base
        r += f * (i % base)
        i //= base
    return r


@njit(cache=True)
def unit_sample(seed, k, j, dim, mode, out):  # pragma: no cover - compiled
    """Unit-cube sample number ``j`` (rejection retry) of step ``k``; mode 0 hash, 1 Halton."""
    for d in range(dim):
        if mode == 0:
            out[d] = keyed_uniform(seed, k, j * 64 + d)
        else:
            # point k+1 of the sequence; retry j uses its own Cranley-Patterson shift
            v = radical_inverse(k + 1, _PRIMES[d]) + keyed_uniform(seed, j, d)
            out[d] = v - np.floor(v)


def goal_biased(seed: int, k: int, goal_bias: float) -> bool:
    """Whether step k samples the goal (same keyed draw on every robot)."""
    return bool(goal_bias > 0.0 and keyed_uniform(seed, k, _GOAL_DRAW) < goal_bias)


class Sampler:
    """S(k) over a box of the sample space, returning the first free candidate.

    Parameters
    ----------
    seed : int
        Team-wide seed.
    lo, hi : array (D,)
        Sample box (formation-centre space).
    free : callable(c) -> bool
        Whether the formation placed at centre ``c`` is in W_free.
    mode : "philox" | "halton"
    goal : array (D,) or None; goal_bias : float
    """

    def __init__(self, seed, lo, hi, free, mode="philox", goal=None, goal_bias=0.0):
        self.seed = int(seed)
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        self.free = free
        self.mode = 0 if mode == "philox" else 1
        self.goal = None if goal is None else np.asarray(goal, dtype=np.float64)
        self.goal_bias = float(goal_bias)
        self._buf = np.empty(self.lo.shape[0])

    def __call__(self, k: int) -> np.ndarray:
        """The sample S(k) (shape (D,))."""
        if self.goal is not None and goal_biased(self.seed, k, self.goal_bias):
            return self.goal.copy()
        span = self.hi - self.lo
        for j in range(MAX_TRIES):
            unit_sample(self.seed, k, j, self.lo.shape[0], self.mode, self._buf)
            c = self.lo + span * self._buf
            if self.free(c):
                return c
        return c  # a sample in an obstacle only makes expansion stop at once
