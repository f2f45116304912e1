"""Standstill detector and the standstill updates (ZUPT, zero angular rate, heading hold):
behaviour at rest, at slow speed, with wheel commands, and on the real car recording."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.eskf import chi2_gate
from mwcv_localization.core.fusion import LooseFusion
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000
P0_STILL = np.diag([1, 1, 1, 1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-4, .01, .01, .01, 4e-6, 4e-6,
                    4e-6])


def _params(**kw):
    m = S.ImuErrorModel()
    return FusionParams(accel_noise_density=m.accel_noise_density,
                        gyro_noise_density=m.gyro_noise_density, latency_window_s=0.0, **kw)


def _run(traj, sim, fu, P0, gnss=True, velocity=True, cmd=None, trace=None):
    fu.initialize(0, S.truth(traj, 0.0), P0)
    for t, kind, k in sim.events():
        if t == 0.0:
            continue
        t_ns = int(round(t * NS))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
            if cmd is not None:
                fu.push_wheel_cmd(t_ns, cmd(t))
        elif gnss and kind == 1:
            fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                        sim.fix_cov_enu_m2, cov_type=3)
        elif gnss and velocity and kind == 2:
            fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        fu.process_until(t_ns)
        if trace is not None and kind == 0:
            trace.append((t, fu.counters.zupt, fu.status().zupt_active))
    return fu


@pytest.fixture(scope="module")
def still_60s():
    rng = np.random.default_rng(0)
    traj = S.stationary()
    return traj, S.make_sim(traj, 60.0, rng)


def test_zupt_standstill_is_detected_and_holds_velocity_rate_and_heading(still_60s):
    """60 s at rest, no GNSS. Without constraints the turn-on biases run the INS away (tens of
    m/s, the yaw by gyro bias x time); with them velocity, gyro bias and heading are held.

    Bounds from the sensor model (not from a run): velocity within 3 ZUPT sigmas (0.06 m/s);
    the gyro bias from the zero-rate updates to the white-noise limit over the stop,
    ``k d / sqrt(T) = 2 * 1e-4 / sqrt(60) = 2.6e-5 rad/s`` per axis, checked at 4x; yaw within
    the angle random walk over the stop ``d sqrt(T) = 0.044 deg`` plus the bias learnt in the
    first detector window (``2e-3 rad/s * 0.5 s = 0.06 deg``): 0.1 deg.
    """
    traj, sim = still_60s
    free = _run(traj, sim, LooseFusion(_params(zupt_enabled=False, nhc_enabled=False)),
                P0_STILL, gnss=False)
    trace = []
    fu = _run(traj, sim, LooseFusion(_params()), P0_STILL, gnss=False, trace=trace)
    e_free = S.nav_error(traj, 60.0, free.nav)
    e = S.nav_error(traj, 60.0, fu.nav, b_g=sim.b_g_radps[-1], b_a=sim.b_a_mps2[-1])
    assert np.linalg.norm(e_free[3:6]) > 1.0 and abs(math.degrees(e_free[8])) > 0.5
    assert np.linalg.norm(e[3:6]) < 0.06
    assert np.all(np.abs(e[12:15]) < 4 * 2.6e-5)
    assert abs(math.degrees(e[8])) < 0.1
    # detected within one window (0.5 s) plus one test period (0.1 s), then continuously
    first = next(t for t, _, active in trace if active)
    assert first <= 0.5 + 0.1 + 0.02
    assert all(active for t, _, active in trace if t > first + 0.2)
    c = fu.counters
    assert c.zupt >= 0.95 * 10 * (60.0 - first) and c.zaru == c.zupt and c.heading_hold > 0
    assert c.zupt_rejected == 0 and c.nhc == 0  # no NHC at a standstill (the ZUPT says more)
    st = fu.status()
    assert st.zupt_active and not st.nhc_active


def test_zupt_heading_hold_keeps_the_yaw_variance_of_the_stop(still_60s):
    """Heading hold: the yaw variance stays at its value when the stop began (to 1e-6
    relative); without it the yaw variance grows with the gyro noise."""
    traj, sim = still_60s
    var = {}
    for hold in (True, False):
        fu = LooseFusion(_params(zupt_heading_hold=hold))
        yaw_var = []  # right after each standstill step (ZUPT count changed)
        fu.initialize(0, S.truth(traj, 0.0), P0_STILL)
        n = 0
        for t, kind, k in sim.events():
            if kind != 0 or t == 0.0:
                continue
            fu.push_imu(int(round(t * NS)), sim.omega_radps[k], sim.accel_mps2[k])
            fu.process_until(int(round(t * NS)))
            if fu.counters.zupt != n:
                n = fu.counters.zupt
                _, h = fu.yaw_jacobian()
                yaw_var.append(float(h @ fu.P[6:9, 6:9] @ h))
        var[hold] = np.array(yaw_var)
    held, free = var[True], var[False]
    assert len(held) > 500
    assert held.max() <= held[0] * (1 + 1e-6)
    assert free[-1] > free[0] * (1 + 1e-3)


def test_zupt_no_false_stop_while_creeping_at_0_3_mps():
    """Still 5 s, then a 3 s ramp to 0.3 m/s, straight at constant speed: the IMU alone cannot
    tell constant velocity from rest (its window tests pass again), so the standstill must not
    be accepted: the ramp fails the mean-specific-force test and at constant speed the ZUPT's
    innovation gate rejects v = 0 (GNSS velocity 0.05 m/s)."""
    rng = np.random.default_rng(1)
    traj = S.standstill_then_drive(heading_rad=0.3, t_still_s=5.0, ramp_s=3.0, speed_mps=0.3,
                                   t_turn_s=1000.0, turn_radps=0.0)
    sim = S.make_sim(traj, 40.0, rng, fix_rate_hz=1.0, vel_std_mps=0.05)
    trace = []
    fu = _run(traj, sim, LooseFusion(_params()), P0_STILL, trace=trace)
    n_at = {round(t, 2): n for t, n, _ in trace}
    assert n_at[4.9] >= 40  # detected and applied while still
    # moving: from where the true speed exceeds half the ZUPT sigma (the raised-cosine start
    # has zero initial acceleration; a ZUPT below 1 cm/s is within its own noise)
    t_mov = next(t for t in sim.t_s if np.linalg.norm(traj.vel(np.array([t]))[0]) > 0.01)
    assert 5.0 < t_mov < 5.5
    moving = [(t, n, a) for t, n, a in trace if t >= t_mov]
    assert all(n == moving[0][1] for _, n, _ in moving)  # no ZUPT accepted once moving
    # the status flag shows the last decision (one test period, 0.1 s, old at most)
    assert not any(a for t, _, a in moving if t >= t_mov + 0.1)
    assert fu.counters.zupt_rejected > 100  # the IMU looked still at constant speed ...
    e = S.nav_error(traj, 40.0, fu.nav)
    assert np.linalg.norm(e[3:5]) < 0.05  # ... and the velocity was not pulled to zero


def test_zupt_wheel_commands_veto_the_standstill_and_stale_ones_are_ignored():
    """Creeping at 0.3 m/s with fixes only (no GNSS velocity): the IMU and the ZUPT gate cannot
    see the motion, the wheel commands can. Non-zero commands veto the standstill; commands
    older than zupt_cmd_timeout_s are ignored (the IMU decides again)."""
    rng = np.random.default_rng(2)
    traj = S.standstill_then_drive(heading_rad=0.3, t_still_s=5.0, ramp_s=3.0, speed_mps=0.3,
                                   t_turn_s=1000.0, turn_radps=0.0)
    sim = S.make_sim(traj, 30.0, rng, fix_rate_hz=1.0, vel_std_mps=0.05)
    driven = lambda t: [0.0, 0.0, 0.0, 0.0] if t < 5.0 else [0.4, 0.4, 0.4, 0.4]  # noqa: E731
    trace = []
    fu = _run(traj, sim, LooseFusion(_params()), P0_STILL, velocity=False, cmd=driven,
              trace=trace)
    n5 = next(n for t, n, _ in trace if t >= 5.0)
    assert n5 >= 40  # zero commands + still IMU: standstill
    assert all(n == n5 for t, n, _ in trace if t >= 5.05)
    assert fu.counters.standstill_vetoed > 50
    # stale commands: one "driving" command at 1 s, nothing after: ignored from 1.5 s on
    fu = LooseFusion(_params())
    fu.initialize(0, S.truth(traj, 0.0), P0_STILL)
    fu.push_wheel_cmd(int(1.0 * NS), [1.0, 0.0, 0.0, 0.0])
    assert fu.wheel_cmds.moving(int(1.2 * NS)) is True
    assert fu.wheel_cmds.moving(int(1.6 * NS)) is None
    assert fu.wheel_cmds.moving(int(0.9 * NS)) is None
    fu.push_wheel_cmd(int(0.5 * NS), [0.0, 0.0, 0.0, 0.0])  # out of order: sorted in
    assert fu.wheel_cmds.moving(int(0.9 * NS)) is False


def test_zupt_detector_tests_see_a_slow_turn_and_a_gentle_acceleration():
    """The detector's three chi-square tests on synthetic windows (densities of the model,
    independent of the simulator): at rest each passes with the configured probability
    (checked over 300 windows with the noise scale 1), a 0.01 rad/s turn fails the rate test
    and 0.05 m/s^2 of acceleration fails the specific-force test."""
    rng = np.random.default_rng(3)
    traj = S.stationary(rpy_rad=(0.0, 0.0, 0.7))
    fu = LooseFusion(_params(zupt_noise_scale=1.0, zupt_detect_probability=0.99))
    P = np.diag([1, 1, 1, 1e-4, 1e-4, 1e-4, 1e-8, 1e-8, 1e-4, 1e-8, 1e-8, 1e-8, 1e-12, 1e-12,
                 1e-12])
    nav = S.truth(traj, 0.0)
    fu.initialize(0, nav, P)
    fu.dt_imu_s = 0.01
    m = S.ImuErrorModel()
    w0, f0 = S.ideal_imu(traj, np.zeros(1))
    n = 50

    def window(dw=(0.0, 0.0, 0.0), df=(0.0, 0.0, 0.0)):
        w = w0 + np.asarray(dw) + rng.normal(size=(n, 3)) * m.gyro_noise_density / 0.1
        f = f0 + np.asarray(df) + rng.normal(size=(n, 3)) * m.accel_noise_density / 0.1
        return w, f

    fails = {"var": 0, "f": 0, "w": 0}
    for _ in range(300):
        st = fu.standstill_test(*window())
        fails["var"] += st.t_var >= st.gate_var
        fails["f"] += st.t_accel >= st.gate_accel
        fails["w"] += st.t_gyro >= st.gate_gyro
    assert st.gate_var == pytest.approx(chi2_gate(0.99, 6 * (n - 1)))
    assert all(v <= 12 for v in fails.values()), fails  # 1 % of 300 = 3 expected
    turn = fu.standstill_test(*window(dw=(0.0, 0.0, 0.01)))
    assert not turn.imu_still and turn.t_gyro > turn.gate_gyro
    accel = fu.standstill_test(*window(df=(0.05, 0.0, 0.0)))
    assert not accel.imu_still and accel.t_accel > accel.gate_accel


def test_zupt_never_declares_a_standstill_on_the_highway_drive():
    """The shipped car recording never stops: with the shipped parameters no ZUPT is applied
    and the IMU detector itself never says "still" (no veto needed)."""
    from pathlib import Path

    from mwcv_localization.core.params import PARAMS_DIR, load_params
    from mwcv_localization.offline import GnssThinning, load_inputs, run_fusion

    bag = Path(__file__).resolve().parents[3] / "bags" / "comma2k19_seg40"
    t0, msgs = load_inputs(bag)
    fu = LooseFusion(load_params(PARAMS_DIR / "comma.yaml"))
    for _ in run_fusion(msgs, fu, GnssThinning(t0, [(20.0, 10.0)], 1.0)):
        pass
    c = fu.counters
    assert c.nhc > 400 and c.zupt == 0 and c.zupt_rejected == 0 and c.standstill_vetoed == 0
    assert fu.last_standstill is not None and not fu.last_standstill.imu_still
