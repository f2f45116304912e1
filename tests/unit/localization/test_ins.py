"""Strapdown mechanisation (thesis eq. 6-12, 6-13) against an independent ECEF computation.

The ideal IMU comes from :mod:`mwcv_localization.testing.simulate`, which works in ECEF with a J2
gravitation model plus the centrifugal term; the mechanisation works in the local-level ENU
frame with WGS-84 normal gravity. The two gravity models agree to better than 1e-4 m/s^2
(J4 and higher terms), so over T = 60 s position errors must stay below
0.5 * 1e-4 * 60^2 = 0.18 m and velocity errors below 1e-4 * 60 = 6e-3 m/s. A mechanisation
that ignored the Earth rate would drift by g * omega_e * T^3 / 6 ~ 20 m; one without the
Coriolis term would be off by omega_e sin(lat) v T^2 ~ 1.8 m on the 10 m/s circle.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_localization.core import earth, ins
from mwcv_localization.testing import simulate as S
from mwcv_localization.core.rotation import (dcm_to_quat, dcm_to_rpy, exp_so3, log_so3,
                                             quat_to_dcm, rpy_to_dcm)

T_S = 60.0
RATE_HZ = 100.0
POS_BOUND_M = 0.5 * 1e-4 * T_S**2
VEL_BOUND_MPS = 1e-4 * T_S


def _run(traj, omega_bias=np.zeros(3)):
    t = np.arange(0.0, T_S + 1e-9, 1.0 / RATE_HZ)
    w, f = S.ideal_imu(traj, t)
    w = w + omega_bias
    nav = S.truth(traj, 0.0)
    for k in range(1, len(t)):
        ins.mechanize(nav, 0.5 * (w[k - 1] + w[k]), 0.5 * (f[k - 1] + f[k]), t[k] - t[k - 1])
    return nav, S.truth(traj, t[-1])


def _errors(nav, tr):
    dr = nav.position_error_to(tr.lat_rad, tr.lon_rad, tr.h_m)
    dv = tr.v_enu_mps - nav.v_enu_mps
    phi = log_so3(tr.C_bn @ nav.C_bn.T)
    return dr, dv, phi


def _assert_followed(traj):
    """Mechanise ``traj``'s ideal IMU for T_S and check the position and velocity bounds of the
    module doc; returns the attitude error [rad] and the truth at the end."""
    nav, tr = _run(traj)
    dr, dv, phi = _errors(nav, tr)
    assert np.linalg.norm(dr) < POS_BOUND_M
    assert np.linalg.norm(dv) < VEL_BOUND_MPS
    return phi, tr


def test_ins_stationary_stays_put_60s():
    phi, _ = _assert_followed(S.stationary())
    assert np.linalg.norm(phi) < 1e-6  # the Earth rate is compensated exactly


def test_ins_stationary_without_earth_rate_compensation_drifts():
    """The bound above is tight enough to catch a mechanisation that forgets the Earth rate."""
    traj = S.stationary()
    C_bn = S.truth(traj, 0.0).C_bn
    w_ie_b = C_bn.T @ earth.earth_rate_enu(traj.datum_lat_rad)
    nav, tr = _run(traj, omega_bias=-w_ie_b)  # as if the mechanisation ignored omega_ie
    dr, _, _ = _errors(nav, tr)
    assert np.hypot(dr[0], dr[1]) > 20 * POS_BOUND_M  # ~ g omega_e cos(lat) T^3 / 6 = 18 m


def test_ins_circle_is_followed():
    phi, tr = _assert_followed(S.circle(radius_m=50.0, speed_mps=10.0))
    assert abs(phi[2]) < 1e-5
    # it really went round: ~1.9 laps, heading = course
    assert math.hypot(*tr.v_enu_mps[:2]) == pytest.approx(10.0, rel=1e-6)


def test_ins_figure_eight_is_followed():
    _assert_followed(S.figure_eight())


def test_earth_geodetic_ecef_round_trip_and_enu():
    rng = np.random.default_rng(0)
    lat = rng.uniform(-1.5, 1.5, 50)
    lon = rng.uniform(-math.pi, math.pi, 50)
    h = rng.uniform(-500.0, 9000.0, 50)
    la, lo, hh = earth.ecef_to_geodetic(earth.geodetic_to_ecef(lat, lon, h))
    assert np.allclose(la, lat, atol=1e-12) and np.allclose(hh, h, atol=1e-6)
    assert np.allclose(np.angle(np.exp(1j * (lo - lon))), 0.0, atol=1e-12)
    # ENU of a point 1 km north of the datum, on the ellipsoid normal section
    d = (math.radians(43.9), math.radians(-78.9), 100.0)
    R_M, _ = earth.radii(d[0])
    enu = earth.geodetic_to_enu(d[0] + 1000.0 / (R_M + d[2]), d[1], d[2], *d)
    assert enu[1] == pytest.approx(1000.0, abs=1e-3)
    back = earth.enu_to_geodetic(enu, *d)
    assert back[0] == pytest.approx(d[0] + 1000.0 / (R_M + d[2]), abs=1e-13)


def test_earth_normal_gravity_wgs84_values():
    # WGS-84 defining values (NIMA TR8350.2 Table 3.4): equator and pole on the ellipsoid
    assert earth.normal_gravity(0.0, 0.0) == pytest.approx(9.7803253359, abs=1e-9)
    assert earth.normal_gravity(math.pi / 2, 0.0) == pytest.approx(9.8321849378, abs=1e-8)
    # free-air gradient -3.086e-6 1/s^2 and the derivative against a finite difference
    g_h = earth.normal_gravity_dh(0.8, 100.0)
    fd = (earth.normal_gravity(0.8, 101.0) - earth.normal_gravity(0.8, 99.0)) / 2.0
    assert g_h == pytest.approx(fd, rel=1e-6)
    assert g_h == pytest.approx(-3.086e-6, rel=0.01)


def test_rotation_helpers_are_consistent():
    rng = np.random.default_rng(0)
    for _ in range(20):
        rpy = rng.uniform(-1.4, 1.4, 3)
        C = rpy_to_dcm(*rpy)
        assert np.allclose(dcm_to_rpy(C), rpy, atol=1e-12)
        assert np.allclose(quat_to_dcm(*dcm_to_quat(C)), C, atol=1e-12)
        th = rng.normal(size=3)
        th *= min(1.0, 3.0 / np.linalg.norm(th))
        assert np.allclose(log_so3(exp_so3(th)), th, atol=1e-9)
        from scipy.spatial.transform import Rotation
        assert np.allclose(exp_so3(th), Rotation.from_rotvec(th).as_matrix(), atol=1e-12)
        assert np.allclose(C, Rotation.from_euler("ZYX", rpy[::-1]).as_matrix(), atol=1e-12)
