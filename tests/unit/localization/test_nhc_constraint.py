"""Non-holonomic constraint (NHC): its measurement model against an independent computation,
the along-track consider update, the yaw Jacobian of the heading hold, and a simulated straight
drive through a GNSS outage."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.fusion import LooseFusion
from mwcv_localization.core.ins import ATT, BA, BG, POS, VEL, NavState
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000
OMEGA_E = 7.2921151467e-5  # WGS-84 Earth rate [rad/s], written out: independent of core.earth


def _params(**kw):
    m = S.ImuErrorModel()
    kw = {"zupt_enabled": False, "nhc_enabled": False, **kw}
    return FusionParams(accel_noise_density=m.accel_noise_density,
                        gyro_noise_density=m.gyro_noise_density, latency_window_s=0.0, **kw)


def _random_filter(rng, **kw):
    """A filter at a random attitude/velocity/bias state with a random SPD covariance."""
    C = Rotation.from_euler("ZYX", [rng.uniform(-3, 3), rng.uniform(-0.2, 0.2),
                                    rng.uniform(-0.2, 0.2)]).as_matrix()
    nav = NavState(math.radians(43.9), math.radians(-78.9), 100.0,
                   rng.normal(0, 8, 3), C, rng.normal(0, 0.05, 3), rng.normal(0, 1e-3, 3))
    A = rng.normal(size=(15, 15)) * 0.05
    P0 = A @ A.T + np.eye(15) * 1e-4
    fu = LooseFusion(_params(**kw))
    fu.initialize(0, nav, P0)
    return fu


def _lateral_vertical_true(nav: NavState, w_meas, lever):
    """Body velocity of the point ``lever`` from the definition, with scipy rotations and a
    locally written Earth rate: ``C^T v + (w_meas - b_g - C^T w_ie) x l``."""
    CT = Rotation.from_matrix(nav.C_bn).inv()
    w_ie = OMEGA_E * np.array([0.0, math.cos(nav.lat_rad), math.sin(nav.lat_rad)])
    w_eb = np.asarray(w_meas) - nav.b_g_radps - CT.apply(w_ie)
    return (CT.apply(nav.v_enu_mps) + np.cross(w_eb, lever))[1:3]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nhc_model_matches_the_definition_to_second_order(seed):
    """``y(x_hat) + H dx`` predicts ``-h(x_true)`` with a residual that shrinks as ``|dx|^2``:
    H is the exact Jacobian of the lateral/vertical velocity of the lever-arm point."""
    rng = np.random.default_rng(seed)
    lever = np.array([-1.4, 0.2, -0.6])
    fu = _random_filter(rng, nhc_enabled=True, nhc_point_m=lever.tolist())
    w_meas = rng.normal(0, 0.3, 3)
    fu.w_last = w_meas
    y, H = fu.nhc_measurement()
    assert H.shape == (2, 15) and y.shape == (2,)
    assert np.allclose(-y, _lateral_vertical_true(fu.nav, w_meas, lever), atol=1e-12)
    d = rng.normal(size=15) * np.r_[np.ones(3), np.full(3, 0.3), np.full(3, 0.01),
                                    np.full(3, 0.01), np.full(3, 1e-3)]
    res = []
    for scale in (1.0, 0.1):
        true = fu.nav.copy()
        true.inject(d * scale)
        h_true = _lateral_vertical_true(true, w_meas, lever)
        res.append(np.linalg.norm(-y + H @ (d * scale) - h_true))
        # first order is not trivially satisfied: the linear term is large
        assert np.linalg.norm(H @ (d * scale)) > 20 * res[-1]
    assert res[1] < res[0] / 50.0  # quadratic: /100 for a 10x smaller dx


def test_nhc_lateral_only_has_one_row_and_lever_term_on_the_gyro_bias():
    rng = np.random.default_rng(3)
    fu = _random_filter(rng, nhc_enabled=True, nhc_vertical=False, nhc_point_m=[-2.0, 0, 0])
    fu.nav.v_enu_mps = np.zeros(3)
    fu.w_last = fu.nav.b_g_radps + np.array([0.0, 0.0, 0.1])  # yaw rate 0.1 rad/s, at rest
    y, H = fu.nhc_measurement()
    assert H.shape == (1, 15)
    # the rear axle 2 m behind the IMU, turning at 0.1 rad/s (Earth rate aside), moves sideways
    # at omega_z * l_x = -0.2 m/s: y = -v_lat
    assert y[0] == pytest.approx(0.2, abs=2e-4)
    # v_lat = ((w - dbg) x l)_y = ... + (l x dbg)_y = l_z dbg_x - l_x dbg_z = 2 dbg_z
    assert np.allclose(H[0, BG], [0.0, 0.0, 2.0])


def test_nhc_consider_update_leaves_the_along_track_channel_alone():
    """The consider update (the vertical NHC row's) has no along-track gain components; with
    the Joseph form the covariance of those states is unchanged, the result is never better
    than the optimal update, and it is the true covariance of the estimation error (Monte
    Carlo)."""
    rng = np.random.default_rng(4)
    fu = _random_filter(rng, nhc_enabled=True)
    C = fu.nav.C_bn
    fu.nav.v_enu_mps = C @ np.array([8.0, 0.05, 0.03])  # near the constraint: passes the gate
    P = fu.P.copy()
    fu.w_last = fu.nav.b_g_radps.copy()
    y, H = fu.nhc_measurement()
    R = np.diag([0.1**2, 0.3**2])
    # directions of the along-track channel in the error state
    E = np.zeros((5, 15))
    E[0, POS], E[1, VEL], E[2, ATT] = C[:, 0], C[:, 0], C[:, 1]
    E[3, BA.start], E[4, BG.start + 1] = 1.0, 1.0
    r = fu.consider_update(y, H, R)
    assert r.accepted
    assert np.allclose(E @ r.dx, 0.0, atol=1e-12)
    # undo the ESKF reset after the injection, P <- G P G^T with G = I + [dphi x] / 2 on the
    # attitude block, to get the covariance of the update itself
    G = np.eye(15)
    ph = r.dx[ATT]
    G[ATT, ATT] += 0.5 * np.array([[0, -ph[2], ph[1]], [ph[2], 0, -ph[0]], [-ph[1], ph[0], 0]])
    Gi = np.linalg.inv(G)
    P1 = Gi @ fu.P @ Gi.T
    assert np.allclose(E @ P1 @ E.T, E @ P @ E.T, rtol=1e-9, atol=1e-14)
    S_ = H @ P @ H.T + R
    P_opt = P - P @ H.T @ np.linalg.solve(S_, H @ P)
    assert np.linalg.eigvalsh(P1 - P_opt).min() > -1e-12
    assert np.trace(P1) < np.trace(P)
    # Monte Carlo: error x - K y of x ~ N(0, P), y = H x + v has covariance P1
    n = 40000
    L = np.linalg.cholesky(P)
    x = rng.normal(size=(n, 15)) @ L.T
    yy = x @ H.T + rng.normal(size=(n, 2)) * np.sqrt(np.diag(R))
    # rebuild the gain exactly as documented (independently of the class)
    Kd = P @ H.T @ np.linalg.inv(S_)
    Px, Py = np.eye(3) - np.outer(C[:, 0], C[:, 0]), np.eye(3) - np.outer(C[:, 1], C[:, 1])
    Kd[POS], Kd[VEL], Kd[ATT] = Px @ Kd[POS], Px @ Kd[VEL], Py @ Kd[ATT]
    Kd[BA.start] = Kd[BG.start + 1] = 0.0
    assert np.allclose(Kd @ y, r.dx, atol=1e-12)
    err = x - yy @ Kd.T
    emp = err.T @ err / n
    d = np.sqrt(np.diag(P1))
    assert np.max(np.abs(emp - P1) / np.outer(d, d)) < 0.05


def test_yaw_jacobian_matches_finite_differences():
    rng = np.random.default_rng(6)
    fu = _random_filter(rng)
    yaw, h = fu.yaw_jacobian()
    C = fu.nav.C_bn
    assert yaw == pytest.approx(Rotation.from_matrix(C).as_euler("ZYX")[0], abs=1e-12)
    eps = 1e-6
    num = np.array([(Rotation.from_rotvec(eps * e).as_matrix() @ C, Rotation.from_rotvec(
        -eps * e).as_matrix() @ C) for e in np.eye(3)])
    fd = [(Rotation.from_matrix(a).as_euler("ZYX")[0] - Rotation.from_matrix(b).as_euler(
        "ZYX")[0]) / (2 * eps) for a, b in num]
    assert np.allclose(h, fd, atol=1e-7)


def _drive(traj, sim, fu, P0, gnss_until_s):
    S.feed_sim(fu, sim, P0, gnss_until_s)
    e = S.nav_error(traj, sim.t_s[-1], fu.nav)
    h = float(traj.rpy(np.array([sim.t_s[-1]]))[0, 2])
    return -e[0] * math.sin(h) + e[1] * math.cos(h)  # cross-track error [m]


def test_nhc_bounds_the_cross_track_drift_of_a_straight_drive_in_a_30s_outage():
    """10 m/s straight drive, fixes and velocities at 1 Hz for 45 s, then a 30 s outage.

    Bound 2.0 m on the RMS cross-track error at the end (4 seeds), from the constrained
    filter's error budget: with NHC the lateral velocity stays at the constraint's few cm/s,
    so cross-track comes from the heading error, ``v (dpsi_0 T + db_z T^2 / 2)``; after 45 s of
    GNSS velocity (0.1 m/s) at 10 m/s, ``dpsi_0 ~ 0.1 / (10 sqrt(45)) = 1.5 mrad`` and
    ``db_z ~ 1e-4 rad/s``: 10 (1.5e-3 * 30 + 1e-4 * 450) = 0.9 m, doubled. The unconstrained
    filter drifts sideways with its residual roll-gyro bias and tilt (``g db_x T^3 / 6`` =
    4.4 m for 1e-4 rad/s) and must exceed the bound.
    """
    cross = {"plain": [], "nhc": []}
    P0 = np.diag([1, 1, 4, .01, .01, .01, 1e-4, 1e-4, 3e-3, .01, .01, .01, 4e-6, 4e-6, 4e-6])
    for seed in range(4):
        rng = np.random.default_rng(seed)
        traj = S.standstill_then_drive(heading_rad=0.4, t_still_s=0.0, ramp_s=5.0,
                                       speed_mps=10.0, t_turn_s=1000.0, turn_radps=0.0)
        sim = S.make_sim(traj, 75.0, rng, fix_rate_hz=1.0, fix_std_enu_m=(1.0, 1.0, 2.0),
                         vel_std_mps=0.1)
        cross["plain"].append(_drive(traj, sim, LooseFusion(_params()), P0, 45.0))
        fu = LooseFusion(_params(nhc_enabled=True))
        cross["nhc"].append(_drive(traj, sim, fu, P0, 45.0))
        assert fu.counters.nhc > 600 and fu.counters.nhc_rejected < 10
    rms = {k: math.sqrt(np.mean(np.square(v))) for k, v in cross.items()}
    assert rms["nhc"] < 2.0 < rms["plain"], rms
