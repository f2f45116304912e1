"""IMU emulator: ideal outputs from independent kinematics, noise and Gauss-Markov statistics."""
import math

import numpy as np
import pytest
from scipy import stats

from mwcv_msgs_py.geodesy import Datum
from mwcv_sim.core.imu import GaussMarkov, ImuEmulator, ImuErrorModel, ideal_imu
from mwcv_sim.core.truth import planar_truth

DATUM = Datum(43.9455, -78.8964, 84.0)
OMEGA = 7.2921151467e-5


def _gamma(lat, h):
    """Somigliana closed form with the published WGS-84 constants, plus the free-air terms."""
    k, e2, a, f, m = 0.00193185265241, 0.00669437999013, 6378137.0, 1 / 298.257223563, 0.00344978650684
    s2 = math.sin(lat) ** 2
    g0 = 9.7803253359 * (1 + k * s2) / math.sqrt(1 - e2 * s2)
    return g0 * (1 - 2 / a * (1 + f + m - 2 * f * s2) * h + 3 * h * h / a**2)


def _quiet():
    return ImuErrorModel(0.0, 0.0, 300.0, 0.0, 0.0, 600.0)


@pytest.mark.parametrize("yaw_deg", [0.0, 90.0, -135.0])
def test_at_rest_the_gyro_sees_earth_rate_and_the_accelerometer_plus_g(yaw_deg):
    yaw, lat = math.radians(yaw_deg), DATUM.lat_rad
    w, f = ideal_imu(planar_truth(0.0, 0, 0, yaw, 0.0, 0.0), DATUM)
    # Earth rate in ENU is [0, W cos lat, W sin lat]; FLU body = ENU rotated by yaw about up
    w_enu = np.array([0.0, OMEGA * math.cos(lat), OMEGA * math.sin(lat)])
    c, s = math.cos(yaw), math.sin(yaw)
    to_body = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    assert np.allclose(w, to_body @ w_enu, atol=1e-15)
    assert np.allclose(f, [0.0, 0.0, _gamma(lat, DATUM.alt_m)], atol=1e-9)


def test_turning_gives_centripetal_force_plus_coriolis():
    U, r, yaw = 1.5, 0.2, math.radians(30.0)
    w, f = ideal_imu(planar_truth(0.0, 0, 0, yaw, r, U), DATUM)
    lat = DATUM.lat_rad
    v_enu = U * np.array([math.cos(yaw), math.sin(yaw), 0.0])
    cor_enu = 2 * np.cross(OMEGA * np.array([0, math.cos(lat), math.sin(lat)]), v_enu)
    c, s = math.cos(yaw), math.sin(yaw)
    to_body = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    expect = np.array([0.0, U * r, _gamma(lat, DATUM.alt_m)]) + to_body @ cor_enu
    assert np.allclose(f, expect, atol=1e-9)
    assert w[2] == pytest.approx(r + OMEGA * math.sin(lat), abs=1e-15)


def test_gravity_tilts_with_distance_on_the_flat_map():
    # 1 km east on the tangent plane the ellipsoid normal leans east by d / R_N
    _, f = ideal_imu(planar_truth(0.0, 1000.0, 0.0, 0.0, 0.0, 0.0), DATUM)
    e2 = 0.00669437999013
    RN = 6378137.0 / math.sqrt(1 - e2 * math.sin(DATUM.lat_rad) ** 2)
    assert f[0] == pytest.approx(_gamma(DATUM.lat_rad, 0) * 1000.0 / RN, rel=0.01)


def test_gauss_markov_is_stationary_with_exponential_autocorrelation():
    """Eq. 6-26 discretised: variance sigma^2 at all times, correlation exp(-m dt / tau)."""
    n, sigma, tau, dt = 4000, 2.0, 10.0, 0.1
    gm = GaussMarkov(sigma, tau, dt, np.random.default_rng(3), dim=n)
    x0 = gm.x.copy()
    for _ in range(50):
        gm.step()
    x50 = gm.x.copy()
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], n) / n
    for x in (x0, x50):
        assert lo < np.mean(x**2) / sigma**2 < hi
    rho = np.sum(x0 * x50) / math.sqrt(np.sum(x0**2) * np.sum(x50**2))
    expect = math.exp(-50 * dt / tau)
    se = (1 - expect**2) / math.sqrt(n)
    assert abs(rho - expect) < 4 * se


def test_white_noise_has_the_density_times_sqrt_rate_sigma():
    nd_g, nd_a, rate = 1e-3, 2e-2, 200.0
    imu = ImuEmulator(ImuErrorModel(nd_g, 0.0, 300.0, nd_a, 0.0, 600.0), rate, DATUM, np.random.default_rng(5))
    truth = planar_truth(0.0, 0, 0, 0.3, 0.0, 0.0)
    w0, f0 = ideal_imu(truth, DATUM)
    n = 3000
    eg = np.array([imu.sample(truth).angular_velocity_radps - w0 for _ in range(n)]).ravel()
    imu2 = ImuEmulator(ImuErrorModel(nd_g, 0.0, 300.0, nd_a, 0.0, 600.0), rate, DATUM, np.random.default_rng(6))
    ea = np.array([imu2.sample(truth).specific_force_mps2 - f0 for _ in range(n)]).ravel()
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], eg.size) / eg.size
    assert lo < np.mean(eg**2) / (nd_g**2 * rate) < hi
    assert lo < np.mean(ea**2) / (nd_a**2 * rate) < hi


def test_bias_is_what_separates_measurement_from_truth():
    model = ImuErrorModel(0.0, 1e-3, 100.0, 0.0, 0.05, 200.0)
    imu = ImuEmulator(model, 100.0, DATUM, np.random.default_rng(7))
    truth = planar_truth(0.0, 5, 5, 1.0, 0.1, 1.5)
    w0, f0 = ideal_imu(truth, DATUM)
    s = imu.sample(truth)
    assert np.allclose(s.angular_velocity_radps - w0, s.gyro_bias_radps, atol=1e-15)
    assert np.allclose(s.specific_force_mps2 - f0, s.accel_bias_mps2, atol=1e-12)
    assert np.all(s.gyro_bias_radps != 0.0)


def test_same_seed_same_samples_other_seed_different():
    def run(seed):
        imu = ImuEmulator(ImuErrorModel(), 100.0, DATUM, np.random.default_rng([seed, 1]))
        return np.array([imu.sample(planar_truth(k * 0.01, 0, 0, 0, 0, 1.0)).specific_force_mps2
                         for k in range(20)])
    assert np.array_equal(run(4), run(4))
    assert not np.allclose(run(4), run(5))


def test_bad_parameters_are_rejected_with_the_name():
    with pytest.raises(ValueError, match="gyro_bias_tau_s"):
        ImuErrorModel(gyro_bias_tau_s=0.0)
    with pytest.raises(ValueError, match="accel_noise_density"):
        ImuErrorModel(accel_noise_density_mps2_rthz=-1.0)
    with pytest.raises(ValueError, match="rate_hz"):
        ImuEmulator(ImuErrorModel(), 0.0, DATUM, np.random.default_rng(0))
