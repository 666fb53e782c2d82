"""S(k): a pure function of (seed, k), identical across processes."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from mrptree.sampling import Sampler, goal_biased

LO = np.array([1.0, 1.0, 1.5])
HI = np.array([29.0, 39.0, 4.0])


def _free(c):
    return not (10 <= c[0] <= 20 and 10 <= c[1] <= 20)


@pytest.mark.parametrize("mode", ["philox", "halton"])
def test_random_access_and_purity(mode):
    s1 = Sampler(7, LO, HI, _free, mode=mode, goal=np.array([5.0, 5.0, 2.0]), goal_bias=0.1)
    s2 = Sampler(7, LO, HI, _free, mode=mode, goal=np.array([5.0, 5.0, 2.0]), goal_bias=0.1)
    ks = list(range(1, 300))
    a = [s1(k) for k in ks]
    b = [s2(k) for k in reversed(ks)][::-1]  # other order, fresh object
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    pts = np.array(a)
    assert (pts >= LO).all() and (pts <= HI).all()
    assert all(_free(p) for p in pts)  # drawn in W_free
    assert len({tuple(p) for p in pts}) > 250  # not constant
    s3 = Sampler(8, LO, HI, _free, mode=mode)
    assert not np.array_equal(s3(5), Sampler(7, LO, HI, _free, mode=mode)(5))


def test_goal_bias_rate():
    hits = sum(goal_biased(3, k, 0.1) for k in range(1, 20001))
    assert abs(hits / 20000 - 0.1) < 0.01
    assert not any(goal_biased(3, k, 0.0) for k in range(1, 1000))


def test_halton_is_low_discrepancy():
    s = Sampler(0, np.zeros(2), np.ones(2), lambda c: True, mode="halton")
    pts = np.array([s(k) for k in range(1, 1025)])
    hist, _, _ = np.histogram2d(pts[:, 0], pts[:, 1], bins=8, range=[[0, 1], [0, 1]])
    assert hist.min() >= 10 and hist.max() <= 22  # 16 per cell, far flatter than random


def test_identical_across_processes():
    code = (
        "import json, numpy as np\n"
        "from mrptree.sampling import Sampler\n"
        "for mode in ('philox', 'halton'):\n"
        "    s = Sampler(11, np.array([0.,0.,0.]), np.array([30.,40.,5.]), lambda c: True,"
        " mode=mode,"
        " goal=np.array([1.,2.,3.]), goal_bias=0.2)\n"
        "    print(json.dumps([s(k).tolist() for k in range(1, 200)]))\n"
    )
    outs = [
        subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120
        ).stdout
        for _ in range(2)
    ]
    assert outs[0] == outs[1]
    here = [
        Sampler(
            11,
            np.array([0.0, 0.0, 0.0]),
            np.array([30.0, 40.0, 5.0]),
            lambda c: True,
            mode=m,
            goal=np.array([1.0, 2.0, 3.0]),
            goal_bias=0.2,
        )
        for m in ("philox", "halton")
    ]
    lines = outs[0].strip().splitlines()
    for s, line in zip(here, lines, strict=True):
        assert json.loads(line) == [s(k).tolist() for k in range(1, 200)]
