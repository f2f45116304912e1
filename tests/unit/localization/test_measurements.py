"""The measurement models of core/measurements.py as pure functions: every ``H`` against
central differences of an independently written ``h(x)`` (scipy rotations, ECEF from the
WGS-84 constants written out here, a locally written Earth rate) through the error
convention itself (``NavState.inject``: true = estimate + dx, ``C_true = exp([phi x]) C``),
and the ``R`` / covariance conventions.

A sign or factor error in any block of any ``H`` moves the analytic column away from the
numerical one by the size of that block (O(1) for a unit vector, >= 1e-3 for the lever-arm
and Earth-rate blocks), far above the 1e-6 tolerance of the central differences."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mwcv_localization.core import measurements as M
from mwcv_localization.core.eskf import ErrorStateKF
from mwcv_localization.core.ins import ATT, N_STATES, NavState

OMEGA_E = 7.2921151467e-5  # WGS-84 Earth rate [rad/s], written out: independent of core.earth
A_WGS, E2_WGS = 6378137.0, 6.69437999014e-3


def _ecef(lat, lon, h):
    n = A_WGS / math.sqrt(1.0 - E2_WGS * math.sin(lat) ** 2)
    return np.array([(n + h) * math.cos(lat) * math.cos(lon), (n + h) * math.cos(lat) * math.sin(lon),
                     (n * (1.0 - E2_WGS) + h) * math.sin(lat)])


def _c_en(lat, lon):
    """ECEF -> local ENU rotation, written out."""
    sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


def _w_ie(lat):
    return OMEGA_E * np.array([0.0, math.cos(lat), math.sin(lat)])


def _random_nav(rng) -> NavState:
    C = Rotation.from_euler("ZYX", [rng.uniform(-3, 3), rng.uniform(-0.3, 0.3),
                                    rng.uniform(-0.3, 0.3)]).as_matrix()
    return NavState(math.radians(rng.uniform(-60, 60)), math.radians(rng.uniform(-180, 180)),
                    rng.uniform(-50, 500), rng.normal(0, 8, 3), C, rng.normal(0, 0.05, 3),
                    rng.normal(0, 2e-3, 3))


def _numeric_H(nav: NavState, h, n: int = N_STATES, eps: float = 1e-6) -> np.ndarray:
    """Central differences of ``h(nav)`` along every error-state axis (through inject); the
    position steps are 1 cm (ECEF coordinates of 6e6 m carry 1e-9 m of rounding)."""
    cols = []
    for i in range(N_STATES):
        dx = np.zeros(N_STATES)
        dx[i] = 1e-2 if i < 3 else eps
        a, b = nav.copy(), nav.copy()
        a.inject(dx)
        b.inject(-dx)
        cols.append((np.atleast_1d(h(a)) - np.atleast_1d(h(b))) / (2 * dx[i]))
    H = np.array(cols).T
    return np.hstack([H, np.zeros((H.shape[0], n - N_STATES))])


SEEDS = [0, 1, 2, 3]


@pytest.mark.parametrize("seed", SEEDS)
def test_fix_model_H_is_the_derivative_of_the_antenna_position(seed):
    """``h(x) = r + C l`` (the antenna), expressed as ENU metres at a fixed reference point
    through ECEF; ``y = z - h`` for a fix at that point."""
    rng = np.random.default_rng(seed)
    nav = _random_nav(rng)
    lever = rng.normal(0, 1.0, 3)
    lat0, lon0, h0 = nav.lat_rad, nav.lon_rad, nav.h_m
    C0, r0 = _c_en(lat0, lon0), _ecef(lat0, lon0, h0)

    def h(x: NavState):
        # the lever arm added after the difference (no 1e-9 m rounding of 6e6 m coordinates)
        return C0 @ (_ecef(x.lat_rad, x.lon_rad, x.h_m) - r0) + C0 @ (
            _c_en(x.lat_rad, x.lon_rad).T @ (x.C_bn @ lever))

    cov = np.diag([0.01, 0.02, 0.03])
    y, H, R = M.fix_model(nav, lever, 17, math.degrees(lat0), math.degrees(lon0), h0, cov)
    assert H.shape == (3, 17) and np.all(H[:, 15:] == 0.0)
    np.testing.assert_allclose(H, _numeric_H(nav, h, 17), atol=1e-6)
    np.testing.assert_allclose(y, -h(nav), atol=1e-6)  # the fix is at the reference point
    assert R is cov  # the fix covariance as given (fix_covariance conditions it beforehand)


@pytest.mark.parametrize("seed", SEEDS)
def test_gnss_velocity_model_H_is_the_derivative_of_the_antenna_velocity(seed):
    """``h(x) = v + C (omega x l)``, ``omega = w_raw - b_g``; rows and R on the measured axes."""
    rng = np.random.default_rng(seed)
    nav = _random_nav(rng)
    lever = rng.normal(0, 1.0, 3)
    w_raw = rng.normal(0, 0.5, 3)

    def h(x: NavState):
        return x.v_enu_mps + Rotation.from_matrix(x.C_bn).apply(np.cross(w_raw - x.b_g_radps, lever))

    z = rng.normal(0, 8, 3)
    y, H, R = M.gnss_velocity_model(nav, lever, 15, w_raw, z, np.arange(3), np.array([1., 2., 3.]))
    np.testing.assert_allclose(H, _numeric_H(nav, h), atol=1e-6)
    np.testing.assert_allclose(y, z - h(nav), atol=1e-9)
    np.testing.assert_array_equal(R, np.diag([1., 2., 3.]))
    axes = np.array([0, 1])  # a speed + bearing receiver: no vertical row
    y2, H2, R2 = M.gnss_velocity_model(nav, lever, 15, w_raw, z, axes, np.array([1., 2.]))
    np.testing.assert_allclose(H2, H[:2])
    np.testing.assert_allclose(y2, y[:2])
    np.testing.assert_array_equal(R2, np.diag([1., 2.]))


def _earth_rate_tol(point) -> np.ndarray:
    """The documented first-order model drops how the Earth rate seen in the body,
    ``C^T w_ie``, turns with the attitude error in ``omega x l``: at most ``|w_ie| |l|`` per
    attitude column (7e-5 rad/s x 1.5 m ~ 1e-4); every other block to 1e-6."""
    tol = np.full(N_STATES + 1, 1e-6)
    tol[ATT] = OMEGA_E * float(np.linalg.norm(point)) + 1e-6
    return tol


def _point_velocity(x: NavState, w_raw, point):
    """Body velocity of ``point``: ``C^T v + (w_raw - b_g - C^T w_ie) x l`` (scipy, local w_ie)."""
    CT = Rotation.from_matrix(x.C_bn).inv()
    return CT.apply(x.v_enu_mps) + np.cross(w_raw - x.b_g_radps - CT.apply(_w_ie(x.lat_rad)), point)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("vertical", [False, True])
def test_nhc_model_H_is_the_derivative_of_the_point_velocity(seed, vertical):
    rng = np.random.default_rng(seed)
    nav = _random_nav(rng)
    point, w_raw = rng.normal(0, 1.5, 3), rng.normal(0, 0.5, 3)
    rows = slice(1, 3) if vertical else slice(1, 2)
    y, H = M.nhc_model(nav, point, 16, w_raw, vertical)
    assert H.shape == (rows.stop - 1, 16)
    Hn = _numeric_H(nav, lambda x: _point_velocity(x, w_raw, point)[rows], 16)
    assert np.all(np.abs(H - Hn) <= _earth_rate_tol(point)), (H - Hn)
    np.testing.assert_allclose(y, -_point_velocity(nav, w_raw, point)[rows], atol=1e-9)


@pytest.mark.parametrize("seed", SEEDS)
def test_odom_model_H_is_the_derivative_of_the_scaled_forward_speed(seed):
    """``h(x, s) = (1 + s) [v_l^b]_x``, with the scale column against a difference in ``s``."""
    rng = np.random.default_rng(seed)
    nav = _random_nav(rng)
    point, w_raw = rng.normal(0, 1.5, 3), rng.normal(0, 0.5, 3)
    s = rng.uniform(-0.05, 0.05)
    z = rng.normal(0, 5)
    y, H, v_x = M.odom_model(nav, point, 16, w_raw, s, 15, z)

    def h(x, scale=s):
        return (1.0 + scale) * _point_velocity(x, w_raw, point)[0]

    Hn = _numeric_H(nav, h, 16)
    Hn[0, 15] = (h(nav, s + 1e-6) - h(nav, s - 1e-6)) / 2e-6
    assert np.all(np.abs(H - Hn) <= (1.0 + s) * _earth_rate_tol(point)), (H - Hn)
    np.testing.assert_allclose(y, [z - h(nav)], atol=1e-9)
    assert v_x == pytest.approx(_point_velocity(nav, w_raw, point)[0], abs=1e-9)
    _, H_noscale, _ = M.odom_model(nav, point, 15, w_raw, s, None, z)  # no scale state
    np.testing.assert_allclose(H_noscale, H[:, :15])


@pytest.mark.parametrize("seed", SEEDS)
def test_zupt_and_zaru_models(seed):
    """ZUPT ``h = v``, ``R = std^2 I``; ZARU ``h = b_g + C^T w_ie`` (the mean raw rate of a
    body at rest), ``R = var I``."""
    rng = np.random.default_rng(seed)
    nav = _random_nav(rng)
    y, H, R = M.zupt_model(nav, 15, 0.02)
    np.testing.assert_allclose(H, _numeric_H(nav, lambda x: x.v_enu_mps), atol=1e-6)
    np.testing.assert_allclose(y, -nav.v_enu_mps)
    np.testing.assert_allclose(R, np.eye(3) * 0.02**2)
    w_mean = rng.normal(0, 1e-3, 3)

    def h(x):
        return x.b_g_radps + Rotation.from_matrix(x.C_bn).inv().apply(_w_ie(x.lat_rad))

    y, H, R = M.zaru_model(nav, 15, w_mean, 3e-8)
    np.testing.assert_allclose(H, _numeric_H(nav, h), atol=1e-6)
    np.testing.assert_allclose(y, w_mean - h(nav), atol=1e-12)
    np.testing.assert_allclose(R, np.eye(3) * 3e-8)


@pytest.mark.parametrize("seed", SEEDS)
def test_heading_hold_H_and_its_R_keep_the_stop_variance(seed):
    """``h = yaw = atan2(C_10, C_00)``; ``y`` wraps; the update with the returned ``R`` leaves
    the yaw variance exactly at the stop's ``var0``; nothing to hold when it did not grow."""
    rng = np.random.default_rng(seed)
    nav = _random_nav(rng)
    yaw = lambda x: math.atan2(x.C_bn[1, 0], x.C_bn[0, 0])  # noqa: E731
    yaw_m, h = M.yaw_jacobian(nav.C_bn)
    assert yaw_m == pytest.approx(Rotation.from_matrix(nav.C_bn).as_euler("ZYX")[0], abs=1e-12)
    np.testing.assert_allclose(h, _numeric_H(nav, yaw)[0, ATT], atol=1e-6)
    A = rng.normal(size=(15, 15)) * 0.05
    P = A @ A.T + np.eye(15) * 1e-4
    var = float(h @ P[ATT, ATT] @ h)
    var0 = 0.4 * var
    yaw0 = yaw_m + math.pi - 0.01  # across the +-pi cut: the innovation must wrap
    y, H, R = M.heading_hold_model(nav, 15, math.atan2(math.sin(yaw0), math.cos(yaw0)), var0,
                                   P[ATT, ATT])
    assert y[0] == pytest.approx(math.pi - 0.01, abs=1e-9)
    np.testing.assert_allclose(H[0, ATT], h)
    kf = ErrorStateKF(P)
    r = kf.update(y, H, R)
    assert r.accepted
    assert float(h @ kf.P[ATT, ATT] @ h) == pytest.approx(var0, rel=1e-9)
    assert M.heading_hold_model(nav, 15, yaw0, var, P[ATT, ATT]) is None  # not grown


def test_fix_covariance_conventions():
    """NavSatFix rules: unknown (None, zeros, type 0) -> defaults; type 2 -> diagonal only;
    non-finite or negative -> refused; every axis floored; the result positive definite."""
    d = dict(default_std_h_m=2.0, default_std_v_m=4.0, min_std_m=0.01)
    default = np.diag([4.0, 4.0, 16.0])
    for cov, typ in ((None, None), (np.zeros(9), 2), (np.eye(3), 0)):
        np.testing.assert_array_equal(M.fix_covariance(cov, typ, **d), default)
    full = np.array([[1.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 2.0]])
    np.testing.assert_array_equal(M.fix_covariance(full, 2, **d), np.diag([1.0, 1.0, 2.0]))
    np.testing.assert_array_equal(M.fix_covariance(full, 3, **d), full)
    assert M.fix_covariance(np.diag([1.0, -1.0, 1.0]), 2, **d) is None
    assert M.fix_covariance(np.diag([1.0, np.nan, 1.0]), 2, **d) is None
    tiny = M.fix_covariance(np.diag([1e-8, 1e-8, 1.0]), 2, **d)
    np.testing.assert_allclose(np.diag(tiny), [1e-4, 1e-4, 1.0])  # floored at 1 cm
    bad = M.fix_covariance(np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]]), 3, **d)
    np.testing.assert_array_equal(bad, np.eye(3))  # not positive definite: the diagonal only
    np.linalg.cholesky(bad)


def test_gate_floor_raises_only_the_small_variances():
    R = np.diag([1e-4, 0.25, 4.0])
    Rg = M.gate_floor(R, 0.3)
    np.testing.assert_allclose(np.diag(Rg), [0.09, 0.25, 4.0])
    big = np.diag([1.0, 2.0])
    assert M.gate_floor(big, 0.3) is big  # nothing to raise: the same matrix
