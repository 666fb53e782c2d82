"""Small statistics used by the reports (numpy only)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


def mean_std(xs: Sequence[float | None]) -> tuple[float | None, float | None, int]:
    """Mean, sample std (ddof 1; 0 for one value) and count of the non-None values."""
    v = np.array([x for x in xs if x is not None], dtype=float)
    if v.size == 0:
        return None, None, 0
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size)


def pct_improvement(without: float | None, with_: float | None) -> float | None:
    """(without - with) / without in percent (positive: the correction helps)."""
    if without is None or with_ is None or without == 0:
        return None
    return 100.0 * (without - with_) / without


@dataclass(frozen=True)
class PolyFit:
    degree: int
    coef: tuple[float, ...]
    """Highest power first (numpy.polyfit order)."""
    r2: float

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.polyval(self.coef, x)


def polyfit_r2(x: Sequence[float], y: Sequence[float], degree: int) -> PolyFit | None:
    """Least-squares polynomial and its R^2; None with too few distinct x."""
    xa = np.asarray(x, dtype=float)
    ya = np.asarray(y, dtype=float)
    if xa.size == 0 or np.unique(xa).size <= degree:
        return None
    coef = np.polyfit(xa, ya, degree)
    pred = np.polyval(coef, xa)
    ss_res = float(np.sum((ya - pred) ** 2))
    ss_tot = float(np.sum((ya - ya.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else (1.0 if ss_res == 0 else 0.0)
    return PolyFit(degree, tuple(float(c) for c in coef), r2)


QUAD_GAIN_MAX = 0.01


def linear_suffices(lin: PolyFit | None, quad: PolyFit | None) -> bool | None:
    """A line is enough when the quadratic term adds less than 0.01 to R^2.

    (The spread between trials lowers both R^2 alike, so only the gain is judged.)
    """
    if lin is None or quad is None or not math.isfinite(lin.r2):
        return None
    return (quad.r2 - lin.r2) < QUAD_GAIN_MAX
