"""CMPS11-like compass: resolution, bias and noise statistics, wrap-around, averaging."""
import math

import numpy as np
import pytest
from scipy import stats

from mwcv_sim.core.compass import CompassEmulator, CompassModel


def _deg_err(a, b):
    return np.degrees(np.remainder(np.asarray(a) - np.asarray(b) + math.pi, 2 * math.pi) - math.pi)


def test_output_is_on_the_native_0p1_deg_bearing_grid():
    c = CompassEmulator(CompassModel(0.0, 0.0, math.radians(0.1), 1), np.random.default_rng(0))
    for yaw in np.random.default_rng(1).uniform(-math.pi, math.pi, 500):
        out = c.sample(yaw)
        bearing = (90.0 - math.degrees(out)) % 360.0  # clockwise from north
        assert abs(bearing * 10 - round(bearing * 10)) < 1e-6
        assert abs(_deg_err(out, yaw)) <= 0.05 + 1e-9
        assert -math.pi <= out < math.pi


def test_bias_and_noise_statistics():
    sigma, bias, q = 0.5, 1.0, 0.1
    c = CompassEmulator(CompassModel(math.radians(sigma), math.radians(bias), math.radians(q), 1),
                        np.random.default_rng(2))
    yaw = np.random.default_rng(3).uniform(-math.pi, math.pi, 20000)
    e = _deg_err([c.sample(y) for y in yaw], yaw)
    var = sigma**2 + q**2 / 12  # white noise plus uniform quantisation error
    assert abs(e.mean() - bias) < 4 * math.sqrt(var / e.size)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], e.size - 1) / (e.size - 1)
    assert lo < e.var(ddof=1) / var < hi


def test_wraps_at_plus_minus_pi():
    c = CompassEmulator(CompassModel(0.0, math.radians(2.0), 0.0, 1), np.random.default_rng(0))
    out = c.sample(math.pi - math.radians(1.0))
    assert out == pytest.approx(-math.pi + math.radians(1.0), abs=1e-12)


def test_moving_average_divides_the_noise_variance():
    n_avg, sigma = 5, 1.0
    c = CompassEmulator(CompassModel(math.radians(sigma), 0.0, 0.0, n_avg), np.random.default_rng(4))
    out = np.array([c.sample(0.2) for _ in range(20000)])[n_avg:]
    e = _deg_err(out, 0.2)
    # overlapping windows: neighbours are correlated, the variance is still sigma^2 / N
    assert abs(e.mean()) < 4 * sigma / math.sqrt(e.size / n_avg)
    assert e.var() == pytest.approx(sigma**2 / n_avg, rel=0.08)


def test_bad_parameters_are_rejected():
    with pytest.raises(ValueError, match="average_samples"):
        CompassModel(average_samples=0)
    with pytest.raises(ValueError, match="resolution"):
        CompassModel(resolution_rad=math.radians(20.0))
