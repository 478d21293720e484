"""Confidence intervals used by the evaluation and tuning reports (one definition)."""

from __future__ import annotations

import math

import numpy as np


def mean_ci(x: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean of ``x`` and the two ends of its Student-t confidence interval."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    m = float(np.mean(x))
    if n < 2:
        return m, m, m
    from scipy import stats

    half = float(stats.t.ppf(0.5 + level / 2, n - 1) * np.std(x, ddof=1) / math.sqrt(n))
    return m, m - half, m + half
