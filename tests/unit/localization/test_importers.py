"""Importers of the two real recordings (shared/data): counts, rates, units and frames, time
scale, and reference vs fix. Skipped when the data folder is not there."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import bag_info, custom_data, read_messages
from mwcv_localization import importers as I
from mwcv_msgs_py import codec
from mwcv_localization.core import earth
from mwcv_localization.core.params import PARAMS_DIR, load_params
from mwcv_localization.core.rotation import rpy_to_dcm

DATA = I.default_data_dir()
pytestmark = pytest.mark.skipif(
    not (DATA / I.WALK_DIR).is_dir() or not (DATA / I.COMMA_DIR).is_dir(),
    reason=f"recordings not found under {DATA}")
GPS_WEEK_S = 604800.0


@pytest.fixture(scope="module")
def walk_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("walk") / "bag"
    I.import_walk(DATA, out)
    return out


@pytest.fixture(scope="module")
def comma_bag(tmp_path_factory):
    out = tmp_path_factory.mktemp("comma") / "bag"
    I.import_comma(DATA, out)
    return out


def _topic(bag, name):
    return [(t, m) for _, _, t, m in read_messages(bag, [name])]


def _enu(lla, origin):
    lla = np.asarray(lla)
    return earth.geodetic_to_enu(np.radians(lla[:, 0]), np.radians(lla[:, 1]), lla[:, 2], *origin)


def test_import_walk_counts_rates_and_time_scale(walk_bag):
    info = bag_info(walk_bag)
    t = info["topics"]
    # 20455 complete rows, of which 6958 repeat the previous one (README: "about a third")
    assert t[C.IMU.name]["count"] == 20455 - 6958
    assert t[C.IMU.name]["rate_hz"] == pytest.approx(100.0, rel=0.01)
    assert t[C.GPS_FIX.name]["count"] == t[C.REFERENCE_FIX.name]["count"] == 536
    assert t[C.GPS_FIX.name]["rate_hz"] == pytest.approx(4.0, rel=1e-3)
    assert t[C.IMU.name]["qos"].startswith("BEST_EFFORT depth 5")
    # IMU stamps reproduce the source's own time column (imu_1730_sf.csv, GPST)
    sf = np.loadtxt(DATA / I.WALK_DIR / "imu_1730_sf.csv", delimiter=",", usecols=0)
    stamps = np.array([tt for tt, _ in _topic(walk_bag, C.IMU.name)]) / 1e9
    assert stamps[0] == pytest.approx(sf[0], abs=1e-6)
    j = np.clip(np.searchsorted(sf, stamps), 1, len(sf) - 1)
    near = np.minimum(np.abs(sf[j] - stamps), np.abs(sf[j - 1] - stamps))
    assert np.max(near) < 2e-6  # incl. the source's clock-drift scaling
    # GPS time scale: the first fix is 2025/08/28 17:30:39.749 GPST (.pos), 17:30:21.749 UTC
    t0, fix0 = _topic(walk_bag, C.GPS_FIX.name)[0]
    assert t0 == codec.stamp_ns(fix0.header)  # receive time = header stamp
    assert (t0 / 1e9) % 86400 == pytest.approx(17 * 3600 + 30 * 60 + 39.749, abs=1e-6)
    assert "GPS time" in custom_data(walk_bag)["mwcv_import"]


def test_import_walk_imu_units_and_gravity_at_rest_in_flu(walk_bag):
    imu = _topic(walk_bag, C.IMU.name)
    R = rpy_to_dcm(*(math.radians(a) for a in load_params(PARAMS_DIR / "walk.yaml")
                     .imu_mounting_rpy_deg))
    f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                  for _, m in imu[:500]])  # the first 5 s: standing still
    w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z]
                  for _, m in imu[:500]])
    f_base = f.mean(axis=0) @ R.T
    # +g on z in FLU (local gravity 9.80; the ICM45686 reads 1.2 % high here)
    assert 9.7 < f_base[2] < 10.0 and np.hypot(f_base[0], f_base[1]) < 0.3
    assert np.all(np.abs(w.mean(axis=0)) < 0.01)  # rad/s, not deg/s (bias ~0.2 deg/s)
    # provided fields, so never -1; the ICM-45686 data sheet (3.8 mdps/sqrt(Hz), 70 ug/sqrt(Hz))
    # over the 50 Hz Nyquist band of the 100 Hz samples, diagonal, per axis
    m = imu[0][1]
    gyro_sigma = 0.0038 * math.pi / 180 * math.sqrt(50.0)
    accel_sigma = 70e-6 * 9.80665 * math.sqrt(50.0)
    np.testing.assert_allclose(np.asarray(m.angular_velocity_covariance).reshape(3, 3),
                               np.eye(3) * gyro_sigma ** 2, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(m.linear_acceleration_covariance).reshape(3, 3),
                               np.eye(3) * accel_sigma ** 2, rtol=1e-9)
    assert m.orientation_covariance[0] == -1.0  # no orientation: not provided
    # the measured scatter at rest is not below the data sheet's white noise (a wrong unit or
    # a density used as a variance would be orders of magnitude off)
    assert np.all(w[:500].std(axis=0) > 0.5 * gyro_sigma)


def test_import_walk_heights_are_ellipsoidal_and_fix_equals_reference(walk_bag):
    fixes = _topic(walk_bag, C.GPS_FIX.name)
    refs = _topic(walk_bag, C.REFERENCE_FIX.name)
    pvt = I.parse_ubx_navpvt(DATA / I.WALK_DIR / "gnss_1730.ubx")
    h_pvt = np.median([e["height_m"] for e in pvt.values()])
    h_fix = np.median([m.altitude for _, m in fixes])
    assert h_fix == pytest.approx(h_pvt, abs=0.2)  # ~1580 m ellipsoidal, not 1601 m MSL
    assert all(a.latitude == b.latitude and a.altitude == b.altitude
               for (_, a), (_, b) in zip(fixes, refs))
    m = fixes[0][1]
    assert m.position_covariance_type == 3 and m.position_covariance[0] > 0
    assert m.status.status == I.STATUS_GBAS
    vel = _topic(walk_bag, C.GPS_VEL.name)
    assert vel[0][1].twist.covariance[0] > 0


def test_import_comma_counts_frames_and_time_scale(comma_bag):
    info = bag_info(comma_bag)
    t = info["topics"]
    assert t[C.IMU.name]["count"] == 6256
    assert t[C.IMU.name]["rate_hz"] == pytest.approx(104.3, rel=0.01)
    assert t[C.GPS_FIX.name]["count"] == t[C.GPS_VEL.name]["count"] == 579
    assert t[C.REFERENCE_FIX.name]["count"] == 1200
    assert info["duration_s"] == pytest.approx(60.0, abs=0.5)
    # GPS time scale: the recording is GPS week 2012 (README), 2018-08-02
    week = (info["start_ns"] / 1e9 - I.GPS_EPOCH_UNIX_S) // GPS_WEEK_S
    assert week == 2012
    imu = _topic(comma_bag, C.IMU.name)
    f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z]
                  for _, m in imu])
    # FLU: gravity reads +z; the car accelerates forward from 8 to 20 m/s (mean +0.2 m/s^2)
    assert 9.5 < f[:, 2].mean() < 9.9
    m = imu[0][1]  # IMU part not documented by the dataset: covariance unknown = all zeros
    assert np.all(np.asarray(m.angular_velocity_covariance) == 0.0)
    assert np.all(np.asarray(m.linear_acceleration_covariance) == 0.0)
    fix = _topic(comma_bag, C.GPS_FIX.name)[0][1]
    assert fix.position_covariance_type == 0  # unknown: no sigmas in the recording
    v = _topic(comma_bag, C.GPS_VEL.name)[0][1]
    cov = np.asarray(v.twist.covariance).reshape(6, 6)
    assert cov[0, 0] == 0.0 and cov[2, 2] == -1.0  # horizontal unknown, vertical not measured
    # CAN wheel speed: every 4th of the ~83 Hz samples, forward speed in base_link
    assert t[C.VEHICLE_SPEED.name]["count"] == 1244
    assert t[C.VEHICLE_SPEED.name]["rate_hz"] == pytest.approx(83.2 / I.COMMA_SPEED_EVERY, rel=0.02)
    spd = _topic(comma_bag, C.VEHICLE_SPEED.name)
    s0 = spd[0][1]
    assert s0.header.frame_id == C.FRAME_BASE
    cov = np.asarray(s0.twist.covariance).reshape(6, 6)
    assert cov[0, 0] == 0.0 and np.all(np.diag(cov)[1:] == -1.0)  # speed only, sigma unknown
    v = np.array([m.twist.twist.linear.x for _, m in spd])
    assert 7.5 < v.min() and v.max() < 20.5  # 8 -> 20 m/s, like the IMU says


def test_import_comma_fix_vs_reference_and_the_epoch_offset(comma_bag):
    """Fixes land within the receiver's accuracy of the reference (u-blox M8: 2.5 m CEP =
    3.0 m horizontal RMS); stamping them at the bare UTC label instead of the measurement epoch
    is measurably worse (the decision documented in the importer)."""
    refs = _topic(comma_bag, C.REFERENCE_FIX.name)
    fixes = _topic(comma_bag, C.GPS_FIX.name)
    tr = np.array([t for t, _ in refs])
    lla_r = np.array([(m.latitude, m.longitude, m.altitude) for _, m in refs])
    o = (math.radians(lla_r[0, 0]), math.radians(lla_r[0, 1]), lla_r[0, 2])
    xr = _enu(lla_r, o)
    tf = np.array([t for t, _ in fixes])
    xf = _enu([(m.latitude, m.longitude, m.altitude) for _, m in fixes], o)
    seg = I._comma_segment(DATA)
    off = I.comma_fix_epoch_offset_s(seg)
    assert off == pytest.approx(0.098, abs=0.005)

    def rms(shift_s):
        t = tf - int(shift_s * 1e9)
        ok = (t > tr[0]) & (t < tr[-1])
        xi = np.stack([np.interp(t[ok], tr, xr[:, i]) for i in range(2)], axis=1)
        return float(np.sqrt(np.mean(np.sum((xf[ok, :2] - xi) ** 2, axis=1))))

    assert rms(0.0) < 3.0
    assert rms(off) > rms(0.0) + 0.5  # the naive stamp lags by ~2 m along track at 20 m/s
    # altitude is ellipsoidal like the reference (geoid here is ~-32 m)
    dh = np.median(xf[:, 2] - np.interp(tf, tr, xr[:, 2]))
    assert abs(dh) < 5.0


def test_import_cli_refuses_existing_output(tmp_path, capsys):
    import argparse

    from mwcv_localization.cli import register

    ap = argparse.ArgumentParser()
    register(ap.add_subparsers(dest="verb"))
    (tmp_path / "exists").mkdir()
    args = ap.parse_args(["import", "comma", "--out", str(tmp_path / "exists"), "--data-dir",
                          str(DATA), "--quiet"])
    assert args.func(args) == 2
    assert "already exists" in capsys.readouterr().err
    args = ap.parse_args(["import", "walk", "--out", str(tmp_path / "w"), "--data-dir",
                          str(tmp_path), "--quiet"])
    assert args.func(args) == 2
    assert "missing" in capsys.readouterr().err
