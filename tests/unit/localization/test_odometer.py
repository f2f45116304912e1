"""Wheel odometer (forward-speed) updates: the measurement model against finite differences of
its definition, the scale-factor state, a simulated straight drive through a 30 s GNSS outage,
the innovation gate, a stale source, the standstill evidence, and the simulated odometer."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.fusion import LooseFusion
from mwcv_localization.core.ins import N_STATES, NavState
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000
OMEGA_E = 7.2921151467e-5  # WGS-84 Earth rate [rad/s], written out: independent of core.earth


def _params(model=None, **kw):
    m = model or S.ImuErrorModel()
    kw = {"zupt_enabled": False, "nhc_enabled": False, **kw}
    return FusionParams(accel_noise_density=m.accel_noise_density,
                        gyro_noise_density=m.gyro_noise_density, accel_bias_std=m.accel_bias_std,
                        accel_bias_tau_s=m.accel_bias_tau_s, gyro_bias_std=m.gyro_bias_std,
                        gyro_bias_tau_s=m.gyro_bias_tau_s, latency_window_s=0.0, **kw)


def _random_filter(rng, **kw):
    C = Rotation.from_euler("ZYX", [rng.uniform(-3, 3), rng.uniform(-0.2, 0.2),
                                    rng.uniform(-0.2, 0.2)]).as_matrix()
    nav = NavState(math.radians(43.9), math.radians(-78.9), 100.0,
                   C @ np.array([12.0, 0.3, -0.2]) + rng.normal(0, 1, 3), C,
                   rng.normal(0, 0.05, 3), rng.normal(0, 1e-3, 3))
    A = rng.normal(size=(15, 15)) * 0.05
    fu = LooseFusion(_params(**kw))
    fu.initialize(0, nav, A @ A.T + np.eye(15) * 1e-4)
    return fu


def _speed_true(nav: NavState, scale: float, w_meas, lever) -> float:
    """The definition, written independently (scipy rotation, local Earth rate): the forward
    speed of ``lever`` times ``1 + scale``, ``(1 + s) [C^T v + (w - b_g - C^T w_ie) x l]_x``."""
    CT = Rotation.from_matrix(nav.C_bn).inv()
    w_ie = OMEGA_E * np.array([0.0, math.cos(nav.lat_rad), math.sin(nav.lat_rad)])
    w_eb = np.asarray(w_meas) - nav.b_g_radps - CT.apply(w_ie)
    return (1.0 + scale) * float((CT.apply(nav.v_enu_mps) + np.cross(w_eb, lever))[0])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_odometer_model_matches_finite_differences_of_the_definition(seed):
    """Each column of ``H`` is the central difference of the definition w.r.t. that error
    state (injected as the filter injects it), the scale-factor column included; ``y`` is
    ``z - h(x_hat)``."""
    rng = np.random.default_rng(seed)
    lever = np.array([-1.3, 0.4, -0.8])
    fu = _random_filter(rng, odom_point_m=lever.tolist())
    fu.odometer.add_scale_state()
    fu.odom_scale = 0.013
    assert fu.kf.n == N_STATES + 1 and fu._sf == N_STATES
    w_meas = rng.normal(0, 0.3, 3)
    fu.w_last = w_meas
    z = 11.7
    y, H, v_x = fu.odom_measurement(z)
    h0 = _speed_true(fu.nav, fu.odom_scale, w_meas, lever)
    assert y[0] == pytest.approx(z - h0, abs=1e-9)
    assert v_x * (1 + fu.odom_scale) == pytest.approx(h0, abs=1e-9)
    eps = np.r_[np.full(3, 1e-3), np.full(3, 1e-4), np.full(3, 1e-6), np.full(3, 1e-5),
                np.full(3, 1e-7), 1e-6]
    fd = np.zeros(N_STATES + 1)
    for j in range(N_STATES + 1):
        h = []
        for sgn in (1.0, -1.0):
            nav = fu.nav.copy()
            d = np.zeros(N_STATES + 1)
            d[j] = sgn * eps[j]
            nav.inject(d[:N_STATES])
            h.append(_speed_true(nav, fu.odom_scale + d[N_STATES], w_meas, lever))
        fd[j] = (h[0] - h[1]) / (2 * eps[j])
    # position does not enter; the earth-rate term of the attitude error is neglected
    # (omega_ie x l ~ 1e-4 m/s per rad)
    assert np.allclose(H[0], fd, rtol=1e-5, atol=2e-4), np.c_[H[0], fd]
    assert np.all(H[0, 0:3] == 0.0) and abs(H[0, N_STATES]) > 5.0


def test_odometer_scale_state_is_appended_on_the_first_update_only_in_mode_loose():
    rng = np.random.default_rng(5)
    fu = _random_filter(rng)
    assert fu.kf.n == N_STATES
    v_x = (fu.nav.C_bn.T @ fu.nav.v_enu_mps)[0]
    fu.push_speed(int(0.05 * NS), v_x)
    fu.process_until(int(0.05 * NS))
    assert fu.kf.n == N_STATES + 1 and fu.counters.odom == 1
    assert fu.P[N_STATES, N_STATES] <= 0.02**2
    fu2 = _random_filter(rng, odom_scale_state=False)
    fu2.push_speed(int(0.05 * NS), v_x)
    fu2.process_until(int(0.05 * NS))
    assert fu2.kf.n == N_STATES and fu2.counters.odom == 1
    assert "odometer 1 updates" in fu.status().message and fu.status().odom_active


# ---------------------------------------------------------------- simulated straight drive
#: A MEMS accelerometer whose bias wanders (bias instability 0.05 m/s^2, 100 s): what the real
#: car's 30 s outages suffer from; the filter is told the same model.
DRIFTY = S.ImuErrorModel(accel_bias_std=0.05, accel_bias_tau_s=100.0)
SCALE_ERR = 0.01  # the simulated odometer reads 1 % high (tyre radius), unknown to the filter
ODO_SIGMA = 0.02  # its white noise [m/s], 50 Hz


def _odometer(traj, t, lever, rng):
    """Forward speed of ``lever`` (1 + SCALE_ERR) with white noise, from the truth."""
    _, _, _, v, C = S.truth_many(traj, t)
    w = S._euler_rates_to_body(traj.rpy(t), traj.rpy_rate(t))
    v_b = np.einsum("nji,nj->ni", C, v) + np.cross(w, lever)
    return (1.0 + SCALE_ERR) * v_b[:, 0] + rng.normal(size=len(t)) * ODO_SIGMA


def _drive(sim, traj, fu, P0, gnss_until_s, speeds=None):
    """feed_sim plus the odometer samples (time-merged), returns the along-track error."""
    fu.initialize(0, S.truth(traj, 0.0), P0)
    ev = sim.events()
    if speeds is not None:
        ev = sorted(ev + [(t, 3, k) for k, t in enumerate(speeds[0])])
    for t, kind, k in ev:
        if t == 0.0:
            continue
        t_ns = int(round(t * NS))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
        elif kind == 3:
            fu.push_speed(t_ns, speeds[1][k], ODO_SIGMA**2)
        elif t <= gnss_until_s:
            if kind == 1:
                fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                            sim.fix_cov_enu_m2, cov_type=3)
            else:
                fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        fu.process_until(t_ns)
    e = S.nav_error(traj, sim.t_s[-1], fu.nav)
    h = float(traj.rpy(np.array([sim.t_s[-1]]))[0, 2])
    return e[0] * math.cos(h) + e[1] * math.sin(h)


def test_odometer_bounds_the_along_track_drift_of_a_straight_drive_in_a_30s_outage():
    """10 m/s straight drive, fixes (1 m) and velocities (0.1 m/s) at 1 Hz for 45 s, then a
    30 s outage; NHC on in both filters (it cannot see along-track errors).

    Bound 1.5 m on the RMS along-track error at the end (4 seeds), from the odometer-aided
    error budget: the scale-factor state after 45 s of GNSS velocity at 10 m/s is known to
    ``0.1 / (10 sqrt(40)) = 1.6e-3`` (and the fixes give ``1.4 m / 450 m = 3e-3``; together
    ~1.4e-3), i.e. 0.42 m over the 300 m of the outage; the along-track position at its start
    ~0.3 m (1 m fixes, good velocity); the odometer's white noise integrates to
    ``0.05 m/s x 0.1 s x sqrt(300) = 0.09 m`` (the filter's sigma): RSS 0.5 m, x3 = 1.5 m.
    The NHC-only filter integrates the accelerometer-bias wander along track,
    ``sigma_b sqrt(2 T / tau) T^2 / 3`` = 0.05 x 0.77 x 300 = 11 m at 1 sigma, plus the
    velocity error at the start (0.03 m/s x 30 s), and must exceed the bound.
    """
    along = {"nhc": [], "odometer": []}
    P0 = np.diag([1, 1, 4, .01, .01, .01, 1e-4, 1e-4, 3e-3, .0025, .0025, .0025, 4e-6, 4e-6,
                  4e-6])
    lever = np.array([-1.2, 0.0, -0.4])
    for seed in range(4):
        rng = np.random.default_rng(seed)
        traj = S.standstill_then_drive(heading_rad=-0.6, t_still_s=0.0, ramp_s=5.0,
                                       speed_mps=10.0, t_turn_s=1000.0, turn_radps=0.0)
        sim = S.make_sim(traj, 75.0, rng, model=DRIFTY, fix_rate_hz=1.0,
                         fix_std_enu_m=(1.0, 1.0, 2.0), vel_std_mps=0.1)
        t_odo = np.arange(0.02, 75.0, 0.02)
        speeds = (t_odo, _odometer(traj, t_odo, lever, rng))
        along["nhc"].append(_drive(sim, traj, LooseFusion(
            _params(DRIFTY, nhc_enabled=True)), P0, 45.0))
        fu = LooseFusion(_params(DRIFTY, nhc_enabled=True, odom_point_m=lever.tolist()))
        along["odometer"].append(_drive(sim, traj, fu, P0, 45.0, speeds))
        assert 740 < fu.counters.odom and fu.counters.odom_rejected < 8  # 10 Hz, gate 1e-4
        assert fu.odom_scale == pytest.approx(SCALE_ERR, abs=3 * math.sqrt(fu.P[15, 15]))
        assert math.sqrt(fu.P[15, 15]) < 3e-3
    rms = {k: math.sqrt(np.mean(np.square(v))) for k, v in along.items()}
    assert rms["odometer"] < 1.5 < rms["nhc"], rms


def _converged_straight_drive(rng, **kw):
    """A filter after 30 s of GNSS and odometer on a 10 m/s straight drive, and its inputs."""
    traj = S.standstill_then_drive(heading_rad=0.2, t_still_s=0.0, ramp_s=5.0, speed_mps=10.0,
                                   t_turn_s=1000.0, turn_radps=0.0)
    sim = S.make_sim(traj, 30.0, rng, fix_rate_hz=1.0, vel_std_mps=0.1)
    t_odo = np.arange(0.02, 30.0, 0.02)
    speeds = (t_odo, _odometer(traj, t_odo, np.zeros(3), rng))
    P0 = np.diag([1, 1, 4, .01, .01, .01, 1e-4, 1e-4, 3e-3, .01, .01, .01, 4e-6, 4e-6, 4e-6])
    fu = LooseFusion(_params(**kw))
    _drive(sim, traj, fu, P0, 30.0, speeds)
    return traj, sim, fu


def test_odometer_gate_rejects_a_wrong_speed_and_changes_nothing():
    """A wheel spinning on ice (+3 m/s) or a speed stuck at an old value: the chi-square gate
    (1 dof, gate_probability) rejects it and the state is untouched; a right one passes."""
    rng = np.random.default_rng(7)
    traj, sim, fu = _converged_straight_drive(rng)
    assert fu.counters.odom > 250
    n_ok, n_rej = fu.counters.odom, fu.counters.odom_rejected
    t_ns = fu.time_ns
    v_x = float((S.truth(traj, t_ns / NS).C_bn.T @ S.truth(traj, t_ns / NS).v_enu_mps)[0])
    before = (fu.nav.v_enu_mps.copy(), fu.P.copy(), fu.odom_scale)
    for k, wrong in enumerate((v_x + 3.0, 0.0, 0.5 * v_x)):  # slip, frozen at a stop, glitch
        t = t_ns + (k + 1) * NS // 10
        fu.push_imu(t, sim.omega_radps[-1], sim.accel_mps2[-1])
        fu.push_speed(t, wrong, ODO_SIGMA**2)
        fu.process_until(t)
    assert fu.counters.odom_rejected == n_rej + 3 and fu.counters.odom == n_ok
    # only the IMU steps changed the state (0.3 s of mechanisation), no update
    assert np.linalg.norm(fu.nav.v_enu_mps - before[0]) < 0.05
    assert fu.odom_scale == before[2]
    t = t_ns + 4 * NS // 10
    fu.push_imu(t, sim.omega_radps[-1], sim.accel_mps2[-1])
    fu.push_speed(t, (1 + SCALE_ERR) * v_x, ODO_SIGMA**2)
    fu.process_until(t)
    assert fu.counters.odom == n_ok + 1


def test_odometer_stale_or_late_speeds_are_ignored():
    """Samples stamped before the filter time are dropped (counted late, no update); a speed
    older than odom_timeout_s is no standstill evidence and the status goes inactive; after
    the source stops, the filter runs on without it; invalid samples are counted."""
    rng = np.random.default_rng(8)
    traj, sim, fu = _converged_straight_drive(rng)
    t_ns = fu.time_ns
    n_ok, late = fu.counters.odom, fu.counters.late
    assert fu.status().odom_active
    fu.push_speed(t_ns - NS, 0.0)  # one second old: late
    fu.push_imu(t_ns + NS // 100, sim.omega_radps[-1], sim.accel_mps2[-1])
    fu.process_until(t_ns + NS // 100)
    assert fu.counters.odom == n_ok and fu.counters.late == late + 1
    last = fu.odometer.last[0]
    assert fu.odometer.motion(last + NS // 10) is True  # 10 m/s, fresh
    assert fu.odometer.motion(last + NS) is None  # 1 s old: stale (odom_timeout_s 0.5 s)
    t = t_ns
    for _ in range(100):  # 1 s of IMU without the odometer
        t += NS // 100
        fu.push_imu(t, sim.omega_radps[-1], sim.accel_mps2[-1])
    fu.process_until(t)
    assert not fu.status().odom_active and fu.counters.odom == n_ok
    fu.push_speed(t, float("nan"))
    fu.push_speed(t, 1.0, -1.0)
    assert fu.counters.odom_invalid == 2
    off = LooseFusion(_params(odom_enabled=False))
    off.push_speed(0, 1.0)
    assert off.counters.odom_speeds == 1 and not off.queue


def test_odometer_speed_is_standstill_evidence_and_a_veto():
    """At rest after the INS drifted (no GNSS: the filter speed exceeds zupt_max_speed_mps,
    which alone would veto the standstill), a fresh zero speed lets the ZUPT in; a fresh
    non-zero speed vetoes it, a stale zero one does not count."""
    rng = np.random.default_rng(9)
    traj = S.stationary()
    sim = S.make_sim(traj, 8.0, rng)
    P0 = np.diag([1, 1, 1, .04, .04, .04, 1e-6, 1e-6, 1e-4, .01, .01, .01, 4e-6, 4e-6, 4e-6])

    def run(speed_of_t):
        # the odometer's own update made weak (1 m/s): what is tested is the detector's use of
        # it; speeds at the IMU rate, stale after 0.1 s
        fu = LooseFusion(_params(zupt_enabled=True, odom_scale_state=False, odom_std_mps=1.0,
                                 odom_timeout_s=0.1))
        nav = S.truth(traj, 0.0)
        nav.v_enu_mps = np.array([0.8, 0.0, 0.0])  # drifted: 0.8 m/s > zupt_max_speed 0.5
        fu.initialize(0, nav, P0)
        for t, kind, k in sim.events():
            if kind != 0 or t == 0.0:
                continue
            t_ns = int(round(t * NS))
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
            s = speed_of_t(t)
            if s is not None:
                fu.push_speed(t_ns, s)
            fu.process_until(t_ns)
        return fu

    none = run(lambda t: None)
    assert none.counters.zupt == 0 and none.counters.standstill_vetoed > 20
    zero = run(lambda t: 0.0)
    assert zero.counters.zupt > 50 and np.linalg.norm(zero.nav.v_enu_mps) < 0.1
    moving = run(lambda t: 0.8)
    assert moving.counters.zupt == 0 and moving.counters.standstill_vetoed > 20
    # stopped reporting at 0.3 s, before the detector's first full window (0.4 s): its last
    # "zero" is stale when the detector runs, the drifted filter speed vetoes as without it
    stale = run(lambda t: 0.0 if t < 0.3 else None)
    assert stale.counters.zupt == 0 and stale.counters.standstill_vetoed > 20


# ---------------------------------------------------------------- simulated odometer
def test_sim_odometer_reads_the_plant_speed_with_its_scale_error_and_noise():
    from mwcv_msgs_py.plant_model import HeadingPlant
    from mwcv_msgs_py.codec import bag_types
    from mwcv_sim.core.sensors import SensorSuite, truth_from_plant
    from mwcv_sim.msgs import speed_msg

    plant = HeadingPlant(dt_s=0.005, speed_mps=1.5)
    suite = SensorSuite({"odom_scale_error": 0.02, "odom_noise_sigma_mps": 0.01,
                         "odom_rate_hz": 50.0}, 200.0)
    out = []
    for k in range(1, 2001):
        plant.step((0.4, -0.2, 0.3, 0.1))
        out += [(k, s) for s in suite.step_odometer(k, truth_from_plant(plant, k * 0.005, 1.5))]
    assert len(out) == 500  # 50 Hz for 10 s, on exact sim times
    assert all(s.t_s == pytest.approx(k * 0.005, abs=1e-12) for k, s in out)
    v = np.array([s.speed_mps for _, s in out])
    assert v.mean() == pytest.approx(1.02 * 1.5, abs=3 * 0.01 / math.sqrt(500))
    assert v.std() == pytest.approx(0.01, rel=0.15)
    m = speed_msg(bag_types, 123, out[0][1])
    cov = np.asarray(m.twist.covariance).reshape(6, 6)
    assert m.header.frame_id == "base_link" and m.twist.twist.linear.x == out[0][1].speed_mps
    assert cov[0, 0] == pytest.approx(1e-4) and np.all(np.diag(cov)[1:] == -1.0)
    assert SensorSuite({"odom_enabled": False}, 200.0).step_odometer(4, None) == []
    with pytest.raises(ValueError, match="odom_rate_hz"):
        SensorSuite({"odom_rate_hz": 30.0}, 200.0)


def test_odometer_in_the_raw_modes_keeps_the_clock_states_and_adds_the_scale_to_the_noise():
    """TightFusion (loose_raw / tight / switching: states 15-16 are the receiver clock) uses the
    odometer without a scale state: 17 states stay 17, updates are accepted, and the scale
    sigma enters the noise (a 1 % scale error passes the gate)."""
    from mwcv_localization.core.tight import TightFusion

    rng = np.random.default_rng(11)
    traj = S.standstill_then_drive(heading_rad=0.2, t_still_s=0.0, ramp_s=5.0, speed_mps=10.0,
                                   t_turn_s=1000.0, turn_radps=0.0)
    sim = S.make_sim(traj, 10.0, rng, vel_std_mps=None)
    m = S.ImuErrorModel()
    fu = TightFusion(FusionParams(mode="tight", accel_noise_density=m.accel_noise_density,
                                  gyro_noise_density=m.gyro_noise_density,
                                  latency_window_s=0.0, zupt_enabled=False))
    P0 = np.diag([1, 1, 4, .01, .01, .01, 1e-4, 1e-4, 3e-3, .01, .01, .01, 4e-6, 4e-6, 4e-6])
    t_odo = np.arange(0.02, 10.0, 0.02)
    speeds = (t_odo, _odometer(traj, t_odo, np.zeros(3), rng))
    _drive(sim, traj, fu, P0, -1.0, speeds)  # no GNSS at all: INS + NHC + odometer
    assert fu.kf.n == N_STATES + 2 and fu._sf is None and fu.odom_scale == 0.0
    assert fu.counters.odom > 90 and fu.counters.odom_rejected == 0
    e = S.nav_error(traj, 10.0, fu.nav)
    assert np.linalg.norm(e[3:5]) < 0.3  # 1 % of 10 m/s, plus noise
