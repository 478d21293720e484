"""The statistics every report states, against textbook values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from diffsim_env.evaluate import paired
from diffsim_env.stats import mean_ci

# Student's t quantiles with 4 degrees of freedom, from the table: t(0.975) and t(0.95).
T975_4 = 2.7764451051977987
T95_4 = 2.1318467863266499


def test_the_interval_is_the_student_t_interval_of_the_mean():
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # mean 3, sample std sqrt(2.5)
    se = math.sqrt(2.5) / math.sqrt(5)
    m, lo, hi = mean_ci(x)
    assert m == 3.0
    assert (lo, hi) == pytest.approx((3 - T975_4 * se, 3 + T975_4 * se), rel=1e-12)
    assert hi - lo == pytest.approx(3.926486, abs=1e-6)  # 2 x 2.776 x 0.7071
    m, lo, hi = mean_ci(x, level=0.90)
    assert (lo, hi) == pytest.approx((3 - T95_4 * se, 3 + T95_4 * se), rel=1e-12)
    # One value has no interval.
    assert mean_ci(np.array([2.0])) == (2.0, 2.0, 2.0)


def test_a_difference_whose_interval_excludes_zero_is_significant_either_way():
    other = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    better = other - np.array([1.0, 2.0, 3.0, 4.0, 5.0])  # differences -1 .. -5, mean -3
    d = paired(better, other)
    lo, hi = d["tracking_cost_policy_minus_default"]["ci95"]
    se = math.sqrt(2.5) / math.sqrt(5)
    assert (lo, hi) == pytest.approx((-3 - T975_4 * se, -3 + T975_4 * se), rel=1e-12)
    assert d["significant"] and d["policy_better_fraction"] == 1.0
    assert d["relative_change"] == pytest.approx(-3 / 30)
    worse = paired(other + np.array([1.0, 2.0, 3.0, 4.0, 5.0]), other)
    assert worse["significant"] and worse["policy_better_fraction"] == 0.0
    # Differences of both signs whose interval holds zero: not significant.
    mixed = paired(other + np.array([-2.0, 1.0, -1.0, 2.0, 0.5]), other)
    lo, hi = mixed["tracking_cost_policy_minus_default"]["ci95"]
    assert lo < 0 < hi and not mixed["significant"]
