"""Percentile bootstrap intervals of ratio metrics, resampling cases (docs/metrics.md).

Every interval metric of the report is a ratio of sums over cases, Σ num / Σ den, with each case's
seeds already summed into its num and den (a fraction of cases: num 1 or 0, den 1; a share of
frames: counts; a mean depth: its sum and frame count). A draw resamples the n cases with
replacement, so the seeds of a case stay together; the interval is the 2.5 and 97.5 percentiles
of the statistic over the draws. A paired difference uses the same draws for both methods.
"""

from __future__ import annotations

import numpy as np

DRAWS = 2000
LEVEL = 0.95


def _draws(n: int, draws: int, seed: int) -> np.ndarray:
    return np.random.default_rng(int(seed)).integers(0, n, size=(int(draws), n))


def _ratio(num: np.ndarray, den: np.ndarray, idx: np.ndarray) -> np.ndarray:
    top, bottom = num[idx].sum(axis=1), den[idx].sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(bottom > 0, top / np.where(bottom > 0, bottom, 1.0), np.nan)


def _summary(value, stats: np.ndarray, level: float) -> dict:
    finite = stats[np.isfinite(stats)]
    if value is None or finite.size == 0:
        return {"value": value, "low": None, "high": None}
    tail = 50.0 * (1.0 - level)
    low, high = np.percentile(finite, [tail, 100.0 - tail])
    return {"value": value, "low": float(low), "high": float(high)}


def point(num, den) -> float | None:
    """Σ num / Σ den, or None when Σ den is 0 (nothing to measure)."""
    total = float(np.sum(den))
    return float(np.sum(num)) / total if total > 0 else None


def ratio_interval(num, den, seed: int = 0, draws: int = DRAWS, level: float = LEVEL) -> dict:
    """{"value", "low", "high", "cases"} of Σ num / Σ den over cases (num, den: (n,) per case)."""
    num, den = np.asarray(num, np.float64), np.asarray(den, np.float64)
    if len(num) == 0:
        return {"value": None, "low": None, "high": None, "cases": 0}
    out = _summary(point(num, den), _ratio(num, den, _draws(len(num), draws, seed)), level)
    return {**out, "cases": int((den > 0).sum())}


def paired_interval(num_a, den_a, num_b, den_b, seed: int = 0, draws: int = DRAWS, level: float = LEVEL) -> dict:
    """{"value", "low", "high", "cases"} of ratio(a) − ratio(b) on the same n cases, both resampled
    by the same draws."""
    num_a, den_a, num_b, den_b = (np.asarray(x, np.float64) for x in (num_a, den_a, num_b, den_b))
    if len(num_a) == 0:
        return {"value": None, "low": None, "high": None, "cases": 0}
    a, b = point(num_a, den_a), point(num_b, den_b)
    idx = _draws(len(num_a), draws, seed)
    diff = _ratio(num_a, den_a, idx) - _ratio(num_b, den_b, idx)
    out = _summary(None if a is None or b is None else a - b, diff, level)
    return {**out, "cases": int(((den_a > 0) & (den_b > 0)).sum())}
