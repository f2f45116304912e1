"""The simulated drive of issue 15 (mwcv_localization.testing.drive) against its own spec,
by computations independent of the generator:

* vibration at rest: sample standard deviation of the measured IMU over the standstill (the
  issue: "gyro std up to 0.05 rad/s, accelerometer std up to 0.13 m/s^2"), its spectrum (a peak
  at a few tens of Hz plus broadband);
* turn-on biases: the window mean at rest minus what an ideal IMU reads there (Earth rate and
  normal gravity in the true attitude, computed here from WGS-84);
* fixes: scatter about the true antenna position (truth + C_b^n lever arm, computed here);
* truth consistency: the ideal IMU integrated by a simple ECEF strapdown mechanisation written
  in this file reproduces the truth track, and the body never slips sideways;
* the bag: only /imu/data and /gps/fix, jitter-free 100 Hz stamps, datasheet covariances.

The tolerances are sampling bands (stated at each assert), not numbers read off the output.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mwcv_localization.core import earth
from mwcv_localization.core.rotation import exp_so3, rpy_to_dcm
from mwcv_localization.testing.drive import (DriveConfig, ImuSpec, make_drive, plan_route,
                                             route_trajectory, turn_on_biases, write_drive)

SPEC = DriveConfig()


@pytest.fixture(scope="module")
def drive():
    """A 120 s drive: the 40 s standstill with the engine running, then 80 s of driving."""
    return make_drive(DriveConfig(seed=11, duration_s=120.0).with_(
        imu=dict(gyro_z_turn_on_radps=0.003)))


def _rest(d):
    return d.t_s < d.config.standstill_s - 0.5


def test_engine_vibration_at_rest_has_the_stated_std(drive):
    rest = _rest(drive)
    g = drive.omega_radps[rest].std(axis=0)
    a = drive.accel_mps2[rest].std(axis=0)
    vb = drive.config.vibration
    # 4000 samples of a mostly harmonic signal: the sample std is within a few % of the set
    # one (plus the datasheet white noise, 50x smaller); 10 % band
    np.testing.assert_allclose(g, vb.gyro_std_radps, rtol=0.10)
    np.testing.assert_allclose(a, vb.accel_std_mps2, rtol=0.10)
    # the amplitudes: "up to" 0.05 rad/s and 0.13 m/s^2, and 50x the white noise
    assert 0.045 <= g.max() <= 0.055 and 0.117 <= a.max() <= 0.143
    white = SPEC.imu.gyro_noise_density * math.sqrt(SPEC.imu_rate_hz)
    assert g.max() > 30 * white


def test_engine_vibration_spectrum_peaks_at_tens_of_hz_plus_broadband(drive):
    rest = _rest(drive)
    x = drive.accel_mps2[rest, 2] - drive.accel_mps2[rest, 2].mean()
    p = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(len(x), 1.0 / drive.config.imu_rate_hz)
    f_peak = f[np.argmax(p)]
    assert 20.0 <= f_peak <= 50.0
    # broadband: the power more than 1 Hz away from the peak and its aliased 2nd harmonic
    f2 = drive.config.imu_rate_hz - 2 * f_peak
    far = (np.abs(f - f_peak) > 1.0) & (np.abs(f - abs(f2)) > 1.0)
    share = p[far].sum() / p.sum()
    assert 0.2 <= share <= 0.4  # 1 - harmonic_share = 0.3 of the variance is broadband


def _ideal_at_rest(d, k):
    """What a perfect IMU at rest reads at sample k: Earth rate and minus normal gravity (up),
    in the true attitude (WGS-84, computed here)."""
    lat = math.radians(d.truth_lat_deg[k])
    C_bn = rpy_to_dcm(*d.truth_rpy_rad[k])
    w_ie_n = earth.OMEGA_E_RADPS * np.array([0.0, math.cos(lat), math.sin(lat)])
    g = earth.normal_gravity(lat, d.truth_h_m[k])
    return C_bn.T @ w_ie_n, C_bn.T @ np.array([0.0, 0.0, g])


def test_turn_on_biases_seen_in_the_standstill_mean(drive):
    rest = _rest(drive)
    w0, f0 = _ideal_at_rest(drive, 0)
    bg = drive.omega_radps[rest].mean(axis=0) - w0
    ba = drive.accel_mps2[rest].mean(axis=0) - f0
    # std of a 4000-sample mean of the vibration: <= 0.05/sqrt(4000) = 8e-4 rad/s (less: the
    # harmonic averages out) -> 1e-3 tolerance; the z gyro bias is fixed at +0.003
    assert abs(bg[2] - 0.003) < 1e-3
    s = drive.config.imu
    lo, hi = 1 - s.turn_on_spread, 1 + s.turn_on_spread
    for k in range(2):
        assert lo * s.gyro_turn_on_radps[k] - 1e-3 <= abs(bg[k]) <= hi * s.gyro_turn_on_radps[
            k] + 1e-3
    # accel: J2 gravitation + centrifugal vs normal gravity differ by < 1e-4 m/s^2; 0.01 band
    for k in range(3):
        assert lo * s.accel_turn_on_mps2[k] - 0.01 <= abs(ba[k]) <= hi * s.accel_turn_on_mps2[
            k] + 0.01


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_turn_on_biases_sizes_and_random_signs(seed):
    rng = np.random.default_rng(seed)
    spec = ImuSpec(permute_axes=True)
    draws = [turn_on_biases(spec, rng) for _ in range(64)]
    g = np.array([d[0] for d in draws])
    a = np.array([d[1] for d in draws])
    mx = max(spec.gyro_turn_on_radps) * (1 + spec.turn_on_spread)
    assert np.all(np.abs(g) <= mx + 1e-12)
    assert np.all(np.abs(a) <= max(spec.accel_turn_on_mps2) * (1 + spec.turn_on_spread) + 1e-12)
    # 64 draws: each axis has both signs (probability of failure 2^-63) and, permuted, the
    # z axis sometimes carries the largest accelerometer bias and sometimes not
    assert np.all((g > 0).any(axis=0)) and np.all((g < 0).any(axis=0))
    big_z = np.argmax(np.abs(a), axis=1) == 2
    assert big_z.any() and (~big_z).any()


def test_fixes_scatter_is_the_stated_sigma_about_the_antenna():
    d = make_drive(DriveConfig(seed=12, duration_s=400.0, standstill_s=10.0))
    t_imu = np.round(d.t_s * 1000).astype(int)
    idx = np.searchsorted(t_imu, np.round(d.fix_t_s * 1000).astype(int))
    lat0, lon0, h0 = (math.radians(d.truth_lat_deg[0]), math.radians(d.truth_lon_deg[0]),
                      d.truth_h_m[0])
    res = []
    for j, k in enumerate(idx):
        ant = earth.geodetic_to_enu(math.radians(d.truth_lat_deg[k]),
                                    math.radians(d.truth_lon_deg[k]), d.truth_h_m[k],
                                    lat0, lon0, h0) + rpy_to_dcm(*d.truth_rpy_rad[k]) @ np.array(
            d.config.lever_arm_m)
        fix = earth.geodetic_to_enu(math.radians(d.fix_lat_deg[j]), math.radians(d.fix_lon_deg[j]),
                                    d.fix_alt_m[j], lat0, lon0, h0)
        res.append(fix - ant)
    res = np.array(res)
    # 400 fixes: the sample std of a Gaussian is within +-4 sigma_rel = 4/sqrt(800) = 14 %
    np.testing.assert_allclose(res.std(axis=0), d.config.fix_std_m, rtol=0.14)
    assert np.all(np.abs(res.mean(axis=0)) < 4 * np.array(d.config.fix_std_m) / math.sqrt(400))
    np.testing.assert_allclose(np.diag(d.fix_cov_enu_m2), np.square(d.config.fix_std_m))


def _ecef_strapdown(d, k0, k1):
    """Integrate the ideal IMU from the truth at k0 to k1 in ECEF (written here: attitude by
    the exact body increment and the Earth rotation, velocity with J2 gravitation, Coriolis and
    centrifugal terms, trapezoidal position); returns the ECEF position at k1."""
    from mwcv_localization.core.rotation import skew

    lat, lon = math.radians(d.truth_lat_deg[k0]), math.radians(d.truth_lon_deg[k0])
    r = earth.geodetic_to_ecef(lat, lon, d.truth_h_m[k0])
    C_ne = earth.rot_ecef_to_enu(lat, lon).T
    v = C_ne @ d.truth_v_enu_mps[k0]
    C = C_ne @ rpy_to_dcm(*d.truth_rpy_rad[k0])  # body -> ECEF
    wie = np.array([0.0, 0.0, earth.OMEGA_E_RADPS])
    W = skew(wie)
    for k in range(k0 + 1, k1 + 1):
        dt = d.t_s[k] - d.t_s[k - 1]
        w = 0.5 * (d.omega_ideal_radps[k] + d.omega_ideal_radps[k - 1])
        f = 0.5 * (d.accel_ideal_mps2[k] + d.accel_ideal_mps2[k - 1])
        C1 = exp_so3(-wie * dt) @ C @ exp_so3(w * dt)
        a = 0.5 * (C + C1) @ f + earth.gravitation_ecef_j2(r) - 2 * W @ v - W @ (W @ r)
        v1 = v + a * dt
        r = r + 0.5 * (v + v1) * dt
        v, C = v1, C1
    return r


def test_ideal_imu_integrated_independently_reproduces_the_truth(drive):
    """10 s windows over standstill, pull-away, turns and braking: within 2 cm. (A 1 % error
    in the yaw rate of a 90 deg turn would leave ~0.9 deg of heading: metres in 10 s.)"""
    n = int(10.0 * drive.config.imu_rate_hz)
    for k0 in range(0, len(drive.t_s) - n, n):
        k1 = k0 + n
        r = _ecef_strapdown(drive, k0, k1)
        rt = earth.geodetic_to_ecef(math.radians(drive.truth_lat_deg[k1]),
                                    math.radians(drive.truth_lon_deg[k1]), drive.truth_h_m[k1])
        assert np.linalg.norm(r - rt) < 0.02, (drive.t_s[k0], np.linalg.norm(r - rt))


def test_the_car_never_slips_sideways_and_yaw_rate_is_speed_times_curvature(drive):
    # the velocity over ground (the route's tangent plane) is horizontal and along the body's
    # yaw: no slip on the road (the body pitches and rolls on its suspension, so its own y/z
    # velocity is not zero: next test)
    yaw = drive.traj.rpy(drive.t_s)[:, 2]
    v = drive.traj.vel(drive.t_s)
    assert np.max(np.abs(v[:, 2])) < 1e-3
    assert np.max(np.abs(-v[:, 0] * np.sin(yaw) + v[:, 1] * np.cos(yaw))) < 1e-3
    still = np.hypot(v[:, 0], v[:, 1]) < 1e-3
    yaw_rate = np.gradient(np.unwrap(drive.truth_rpy_rad[:, 2]), drive.t_s)
    assert np.max(np.abs(yaw_rate[still])) < 1e-3  # no turning on the spot


def test_route_has_standstill_stops_turns_reverse_and_speeds_to_15():
    cfg = DriveConfig(seed=13)
    traj = route_trajectory(cfg, plan_route(cfg, np.random.default_rng(0)))
    t = np.arange(0.0, cfg.duration_s, 0.05)
    v = traj.vel(t)
    yaw = traj.rpy(t)[:, 2]
    fwd = v[:, 0] * np.cos(yaw) + v[:, 1] * np.sin(yaw)
    rate = traj.rpy_rate(t)[:, 2]
    assert np.all(np.abs(fwd[t < cfg.standstill_s - 1e-6]) < 1e-6)
    assert 12.0 <= fwd.max() <= cfg.max_speed_mps + 1e-6
    assert fwd.min() < -1.0  # reversing
    stopped = np.abs(fwd) < 0.01
    edges = np.flatnonzero(np.diff(stopped.astype(int)) == 1)
    assert len(edges) >= 3  # several stops after the standstill
    assert rate.max() > 0.2 and rate.min() < -0.2  # turns both ways
    acc = np.gradient(fwd, t)
    assert np.max(np.abs(acc)) < 5.0  # a car, not a step


def test_moving_start_spikes_and_determinism():
    cfg = DriveConfig(seed=14, duration_s=90.0, start_s=60.0, spike_rate=0.05)
    d = make_drive(cfg)
    assert abs(d.t_s[0] - 60.0) < 1e-9 and d.fix_t_s[0] >= 60.0
    spiky = np.any(np.abs(d.omega_radps - d.omega_ideal_radps) > 4.0, axis=1)
    n = len(spiky)
    # binomial(n, 0.05): within 5 sigma
    assert abs(spiky.sum() - 0.05 * n) < 5 * math.sqrt(n * 0.05 * 0.95)
    d2 = make_drive(cfg)
    np.testing.assert_array_equal(d.omega_radps, d2.omega_radps)
    d3 = make_drive(cfg.with_(seed=15))
    assert not np.allclose(d.omega_radps[:100], d3.omega_radps[:100])
    # jitter-free stamps
    assert np.all(np.diff(d.stamp_ns(d.t_s)) == 10_000_000)


def test_written_bag_has_only_imu_and_fix_with_datasheet_covariances(tmp_path):
    from mwcv_msgs_py import contract as C
    from mwcv_msgs_py.bag import bag_info, read_messages

    d = make_drive(DriveConfig(seed=16, duration_s=12.0, standstill_s=5.0))
    paths = write_drive(d, tmp_path / "sim")
    info = bag_info(paths["drive"])
    assert set(info["topics"]) == {C.IMU.name, C.GPS_FIX.name}
    assert info["topics"][C.IMU.name]["count"] == len(d.t_s)
    assert info["topics"][C.GPS_FIX.name]["count"] == len(d.fix_t_s)
    s = d.config.imu
    for topic, _, t, m in read_messages(paths["drive"]):
        if topic == C.IMU.name:
            assert m.header.frame_id == C.FRAME_BASE
            np.testing.assert_allclose(m.angular_velocity_covariance[[0, 4, 8]],
                                       s.gyro_noise_density**2 * 100.0)
            np.testing.assert_allclose(m.linear_acceleration_covariance[[0, 4, 8]],
                                       s.accel_noise_density**2 * 100.0)
        else:
            assert m.position_covariance_type == 2
            np.testing.assert_allclose(m.position_covariance[[0, 4]], 1e-4)
    ref = bag_info(paths["truth"])["topics"]
    assert ref[C.REFERENCE_FIX.name]["count"] == len(d.t_s)
    assert paths["npz"].is_file()


def test_the_body_squats_dives_and_rolls_on_its_suspension(drive):
    """pitch = -k_p a_long, roll = k_r a_lat (DriveConfig), from the truth's own velocity:
    the body-frame vertical velocity is then v sin(pitch), what a real car's NHC row sees."""
    cfg = drive.config
    t = drive.t_s
    v = drive.traj.vel(t)  # in the route's tangent plane (the truth's ENU turns with the Earth)
    rpy = drive.traj.rpy(t)
    yaw = np.unwrap(rpy[:, 2])
    fwd = v[:, 0] * np.cos(yaw) + v[:, 1] * np.sin(yaw)  # signed speed
    a_long = np.gradient(fwd, t)
    a_lat = fwd * np.gradient(yaw, t)
    k = slice(5, -5)
    np.testing.assert_allclose(rpy[k, 1],
                               -np.radians(cfg.suspension_pitch_deg_per_mps2) * a_long[k],
                               atol=2e-4)
    np.testing.assert_allclose(rpy[k, 0],
                               np.radians(cfg.suspension_roll_deg_per_mps2) * a_lat[k], atol=2e-4)
    assert np.max(np.abs(rpy[:, 1])) > np.radians(0.3)  # it does brake/accelerate
    v_b = np.einsum("nji,nj->ni", np.array([rpy_to_dcm(*x) for x in rpy]), v)
    np.testing.assert_allclose(v_b[:, 2], fwd * np.cos(rpy[:, 0])
                               * np.sin(rpy[:, 1]), atol=1e-6)
