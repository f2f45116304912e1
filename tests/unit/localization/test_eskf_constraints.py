"""Constraint updates through the generic error-state update: zero-velocity (ZUPT) and the
non-holonomic constraint (NHC). Not in the thesis; they must bound the drift without GNSS."""
from __future__ import annotations

import math

import numpy as np

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.fusion import LooseFusion
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000


def _params(**kw):
    """The simulation's noise model; constraints off unless asked for (they are on by default)."""
    m = S.ImuErrorModel()
    kw = {"zupt_enabled": False, "nhc_enabled": False, **kw}
    return FusionParams(accel_noise_density=m.accel_noise_density,
                        gyro_noise_density=m.gyro_noise_density, latency_window_s=0.0, **kw)


def _dead_reckon(traj, sim, fu, P0, gnss_until_s=0.0):
    S.feed_sim(fu, sim, P0, gnss_until_s)
    return S.nav_error(traj, sim.t_s[-1], fu.nav)


def test_zupt_holds_a_static_imu_without_gnss():
    rng = np.random.default_rng(0)
    traj = S.stationary()
    sim = S.make_sim(traj, 30.0, rng)
    P0 = np.diag([1, 1, 1, 1e-4, 1e-4, 1e-4, 1e-6, 1e-6, 1e-4, .01, .01, .01, 4e-6, 4e-6, 4e-6])
    free = _dead_reckon(traj, sim, LooseFusion(_params()), P0)
    fu = LooseFusion(_params(zupt_enabled=True))
    zupt = _dead_reckon(traj, sim, fu, P0)
    assert fu.counters.zupt > 100 and fu.status().zupt_active
    # a turn-on accelerometer bias of ~0.1 m/s^2 drifts the free INS by metres in 30 s
    assert np.linalg.norm(free[3:6]) > 0.3
    assert np.linalg.norm(zupt[3:6]) < 3 * 0.02  # the ZUPT sigma
    assert np.linalg.norm(zupt[0:3]) < 0.5


def test_nhc_bounds_the_drift_of_a_car_in_a_gnss_outage():
    """A car (no side slip, body x along the velocity) loses GNSS after 40 s for 20 s, in a
    turn: the lateral/vertical zero-velocity pseudo-measurements must reduce the drift."""
    rng = np.random.default_rng(1)
    traj = S.standstill_then_drive(heading_rad=0.3, t_still_s=0.0, ramp_s=3.0, speed_mps=12.0,
                                   t_turn_s=20.0, turn_radps=0.05)
    sim = S.make_sim(traj, 60.0, rng, fix_rate_hz=2.0, fix_std_enu_m=(0.5, 0.5, 1.0),
                     vel_std_mps=0.05)
    P0 = np.diag([.25, .25, 1, 1e-2, 1e-2, 1e-2, 1e-4, 1e-4, 1e-3, .01, .01, .01, 4e-6, 4e-6,
                  4e-6])
    plain = _dead_reckon(traj, sim, LooseFusion(_params()), P0, gnss_until_s=40.0)
    fu = LooseFusion(_params(nhc_enabled=True, nhc_std_mps=0.1))
    nhc = _dead_reckon(traj, sim, fu, P0, gnss_until_s=40.0)
    assert fu.counters.nhc > 500 and fu.status().nhc_active
    assert math.hypot(nhc[0], nhc[1]) < 0.7 * math.hypot(plain[0], plain[1])
    assert np.all(np.isfinite(nhc))


def test_accepted_velocities_do_not_block_the_position_reanchoring():
    """After a long outage (here: fixes that jump 300 m) the GNSS velocity is accepted at once
    while every fix fails the gate; the run of rejected fixes must still end in a re-anchor
    (it used to be reset by each accepted velocity: position locked out for good)."""
    rng = np.random.default_rng(2)
    traj = S.circle(radius_m=80.0, speed_mps=8.0)
    sim = S.make_sim(traj, 15.0, rng, fix_rate_hz=2.0, fix_std_enu_m=(0.5, 0.5, 1.0),
                     vel_std_mps=0.05)
    fu = LooseFusion(_params(nhc_enabled=True))
    P0 = np.diag([.25, .25, 1, 1e-2, 1e-2, 1e-2, 1e-4, 1e-4, 1e-3, .01, .01, .01, 4e-6, 4e-6,
                  4e-6])
    fu.initialize(0, S.truth(traj, 0.0), P0)
    jump_deg = 300.0 / 6.37e6 * 180.0 / math.pi  # 300 m north from 3 s on
    for t, kind, k in sim.events():
        if t == 0.0:
            continue
        t_ns = int(round(t * NS))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
        elif kind == 1:
            lat = sim.fix_lat_deg[k] + (jump_deg if t >= 3.0 else 0.0)
            fu.push_fix(t_ns, lat, sim.fix_lon_deg[k], sim.fix_alt_m[k], sim.fix_cov_enu_m2,
                        cov_type=3)
        else:
            fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        fu.process_until(t_ns)
    c = fu.counters
    assert c.vel_rejected == 0 and c.reanchor >= 1
    # the run ends after gate_max_consecutive fixes or reject_timeout_s (2 Hz: 7 fixes in 3 s)
    run = min(fu.p.gate_max_consecutive, int(round(fu.p.reject_timeout_s * 2.0)) + 1)
    assert c.fix_rejected == run * c.reanchor
    e = S.nav_error(traj, sim.t_s[-1], fu.nav)
    assert abs(e[1] + 300.0) < 3.0  # follows the (jumped) fixes after the re-anchor
