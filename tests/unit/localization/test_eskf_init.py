"""Self-initialisation: no hand-typed initial state (static levelling + gyro bias, heading from
the GNSS course once moving, in-motion start, fixes-only start, compass start)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.fusion import FusionOutput, LooseFusion, Mode
from mwcv_localization.core.params import FusionParams
from mwcv_localization.core.rotation import dcm_to_rpy

NS = 1_000_000_000


def _params(**kw):
    m = S.ImuErrorModel()
    base = dict(accel_noise_density=m.accel_noise_density, gyro_noise_density=m.gyro_noise_density,
                accel_bias_std=m.accel_bias_std, gyro_bias_std=m.gyro_bias_std,
                latency_window_s=0.0, output_rate_hz=10.0, gyro_bias_init_std=0.01,
                accel_bias_init_std=0.15)
    base.update(kw)
    return FusionParams(**base)


def feed(fu: LooseFusion, sim: S.SimData, until_s: float | None = None, velocity: bool = True,
         compass_std: float | None = None):
    """Push a simulated recording in time order; returns the outputs."""
    outs = []
    for t, kind, k in sim.events(with_velocity=velocity):
        if until_s is not None and t > until_s:
            break
        t_ns = int(round(t * NS))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
            if compass_std is not None and k % 10 == 0:
                yaw = dcm_to_rpy(S.truth(sim.traj, t).C_bn)[2]
                fu.push_heading(t_ns, yaw, compass_std)
        elif kind == 1:
            fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                        sim.fix_cov_enu_m2, cov_type=3)
        else:
            fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        outs += [o for o in fu.process_until(t_ns) if isinstance(o, FusionOutput)]
    return outs


def test_init_static_alignment_then_heading_from_course():
    rng = np.random.default_rng(0)
    traj = S.standstill_then_drive(heading_rad=2.3, t_still_s=6.0, speed_mps=5.0, t_turn_s=15.0)
    sim = S.make_sim(traj, 40.0, rng, fix_rate_hz=5.0, fix_std_enu_m=(0.5, 0.5, 1.0),
                     vel_std_mps=0.05)
    fu = LooseFusion(_params())
    feed(fu, sim, until_s=5.9)
    assert fu.mode == Mode.INITIALIZING and fu.nav is None  # still: no heading yet
    st = fu.status()
    assert "heading" in st.message
    # static levelling: roll/pitch to accelerometer-bias / g, gyro bias to ~noise / sqrt(T)
    # plus the horizontal Earth rate that cannot be separated without a heading (5.3e-5 rad/s)
    bg_true = sim.b_g_radps[500]
    assert np.all(np.abs(fu.init.state.b_g - bg_true) < 5.3e-5 + 5 * 1e-4 / math.sqrt(5.0))
    outs = feed(fu, sim)
    assert fu.mode == Mode.LOOSE
    first = outs[0]
    t_init = first.stamp_ns / NS
    assert 6.0 < t_init < 9.0  # as soon as the speed passes heading_min_speed_mps
    e_init = _error_of_output(traj, first)
    assert abs(e_init["yaw"]) < math.radians(3.0)
    assert abs(e_init["roll"]) < 0.15 / 9.8 + 0.005 and abs(e_init["pitch"]) < 0.15 / 9.8 + 0.005
    assert e_init["horizontal"] < 3 * 0.5
    end = S.nav_error(traj, 40.0, fu.nav)
    assert np.hypot(end[0], end[1]) < 3 * 0.5 / math.sqrt(2) + 0.3
    assert abs(end[8]) < math.radians(1.0)


def _error_of_output(traj, out: FusionOutput) -> dict:
    tr = S.truth(traj, out.stamp_ns / NS)
    from mwcv_localization.core.rotation import quat_to_dcm

    C = quat_to_dcm(*out.orientation_map_xyzw)
    r, p, y = dcm_to_rpy(C)
    rt, pt, yt = dcm_to_rpy(tr.C_bn)
    lat, lon = math.radians(out.lat_deg), math.radians(out.lon_deg)
    from mwcv_localization.core.ins import NavState

    d = NavState(lat, lon, out.alt_m).position_error_to(tr.lat_rad, tr.lon_rad, tr.h_m)
    return {"roll": r - rt, "pitch": p - pt, "yaw": (y - yt + math.pi) % (2 * math.pi) - math.pi,
            "horizontal": math.hypot(d[0], d[1])}


def test_init_in_motion_from_the_start():
    """Moving at t = 0 (no static window): levels on the mean specific force corrected by the
    GNSS-derived acceleration, takes the course, and converges."""
    rng = np.random.default_rng(1)
    traj = S.figure_eight(a_m=120.0, b_m=60.0, period_s=80.0)
    sim = S.make_sim(traj, 60.0, rng, fix_rate_hz=1.0, fix_std_enu_m=(1.0, 1.0, 2.0),
                     vel_std_mps=0.1)
    fu = LooseFusion(_params(heading_min_speed_mps=2.0))
    outs = feed(fu, sim)
    assert not fu.init.state.static
    assert outs and outs[0].stamp_ns / NS < 3.0
    e = _error_of_output(traj, outs[0])
    assert abs(e["roll"]) < math.radians(2.0) and abs(e["pitch"]) < math.radians(2.0)
    end = S.nav_error(traj, 60.0, fu.nav)
    assert np.hypot(end[0], end[1]) < 2.0 and abs(end[8]) < math.radians(2.0)


def test_init_heading_from_fixes_only():
    """No /gps/vel: the course comes from two fixes at least heading_min_baseline_m apart."""
    rng = np.random.default_rng(2)
    traj = S.standstill_then_drive(heading_rad=-0.7, t_still_s=3.0, speed_mps=8.0)
    sim = S.make_sim(traj, 30.0, rng, fix_rate_hz=5.0, fix_std_enu_m=(0.3, 0.3, 0.6),
                     vel_std_mps=None)
    fu = LooseFusion(_params())
    outs = feed(fu, sim, velocity=False)
    assert fu.mode == Mode.LOOSE and outs
    e = _error_of_output(traj, outs[0])
    # the baseline is >= 10 fix sigmas long: course sigma <= 0.1 rad; 3 sigma
    assert abs(e["yaw"]) < 0.3
    assert math.sqrt(fu.kf.P[8, 8]) < 0.2  # and the filter has learnt the yaw by the end
    end = S.nav_error(traj, 30.0, fu.nav)
    assert np.hypot(end[0], end[1]) < 1.5 and abs(end[8]) < math.radians(2.0)


def test_init_from_compass_while_still():
    rng = np.random.default_rng(3)
    traj = S.standstill_then_drive(heading_rad=1.0, t_still_s=10.0)
    sim = S.make_sim(traj, 12.0, rng, fix_rate_hz=5.0, fix_std_enu_m=(0.5, 0.5, 1.0))
    fu = LooseFusion(_params())
    outs = feed(fu, sim, compass_std=math.radians(2.0))
    assert outs and outs[0].stamp_ns / NS < 3.0  # no need to wait for motion
    e = _error_of_output(traj, outs[0])
    assert abs(e["yaw"]) < math.radians(6.0)
    assert np.all(np.isfinite(outs[-1].position_map_m))


def test_init_needs_no_initial_state():
    fu = LooseFusion()
    assert fu.nav is None and fu.mode == Mode.INITIALIZING
    st = fu.status()
    assert st.mode == Mode.INITIALIZING and math.isinf(st.horizontal_std_m)
    with pytest.raises(RuntimeError):
        fu.update(np.zeros(1), np.zeros((1, 15)), np.eye(1))
