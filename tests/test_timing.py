"""Sample period and rate from timestamps: the median spacing, and the fallback policy."""

import math

import numpy as np
import pytest

from fgposer.timing import sample_period, sample_rate_hz


def test_period_is_the_median_spacing():
    t = np.arange(100) / 60.0
    t[50:] += 0.5  # a gap does not move the median
    assert sample_period(t) == pytest.approx(1 / 60.0, rel=1e-12)
    assert sample_rate_hz(t) == 1.0 / sample_period(t)
    assert isinstance(sample_period(t), float)


def test_fewer_than_two_samples_raise_without_a_fallback():
    for t in (np.zeros(0), np.array([3.0])):
        with pytest.raises(ValueError, match="expected at least two sample times, got"):
            sample_period(t)
        with pytest.raises(ValueError, match="expected at least two sample times"):
            sample_rate_hz(t)


@pytest.mark.parametrize("fallback", [1.0, 1.0 / 60.0, math.inf, None, 0.0])
def test_fallback_is_returned_as_given(fallback):
    assert sample_period(np.array([0.5]), fallback=fallback) is fallback
    assert sample_rate_hz(np.array([0.5]), fallback=fallback) is fallback
    assert math.isnan(sample_period(np.zeros(0), fallback=math.nan))
    assert sample_period(np.array([0.0, 0.25]), fallback=fallback) == 0.25  # unused with two
