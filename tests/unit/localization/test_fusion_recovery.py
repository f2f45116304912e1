"""Divergence recovery of the fusion core (issue 15 items 2, 5 and issue 22): re-anchoring
writes each covariance block where it belongs, a filter told a wrong state recovers from the
GNSS track, and a non-finite covariance re-initialises instead of crashing or publishing NaN."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_localization.testing import simulate as S
from mwcv_localization.core.fusion import FusionOutput, LooseFusion
from mwcv_localization.core.ins import POS, VEL
from mwcv_localization.core.params import FusionParams

NS = 1_000_000_000


def _drive(seed=0, dur=40.0, vel_std=None, fix_std=0.01):
    traj = S.standstill_then_drive(heading_rad=-0.6, t_still_s=2.0, speed_mps=8.0,
                                   t_turn_s=14.0, turn_radps=0.12)
    return S.make_sim(traj, dur, np.random.default_rng(seed), fix_rate_hz=1.0,
                      fix_std_enu_m=(fix_std, fix_std, 2 * fix_std), vel_std_mps=vel_std)


def test_reanchor_puts_velocity_variances_on_the_velocity_rows():
    """Issue 15 item 5: ``P[v.axes, v.axes] = v.var`` wrote the GNSS velocity variances onto the
    position diagonal. Start 500 m off with a tiny P so every fix is rejected until the
    position is re-anchored; right after it the position block must be the fix covariance and
    the velocity block the GNSS velocity variances (both distinct, so a swap is seen)."""
    sim = _drive(vel_std=0.3, fix_std=0.05)
    p = FusionParams(zupt_enabled=False, nhc_enabled=False)
    fu = LooseFusion(p)
    nav = S.truth(sim.traj, 0.0)
    nav.lat_rad += 500.0 / 6.4e6
    fu.initialize(0, nav, np.diag([1e-4] * 3 + [1e-4] * 3 + [1e-6] * 3 + [1e-4] * 3 + [1e-8] * 3))
    seen = None
    # at equal stamps the velocity first (as the core's queue orders them)
    for t, kind, k in sorted(sim.events(), key=lambda e: (e[0], (0, 2, 1)[e[1]])):
        if t == 0.0:
            continue
        t_ns = int(round(t * NS))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
        elif kind == 1:
            fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                        sim.fix_cov_enu_m2, cov_type=2)
        else:
            fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        before = fu.counters.reanchor
        fu.flush()  # process now: P seen right after the re-anchor
        if fu.counters.reanchor > before:
            seen = fu.P.copy()
            break
    assert seen is not None, "never re-anchored"
    pos_var = np.diag(seen[POS, POS])
    vel_var = np.diag(seen[VEL, VEL])
    np.testing.assert_allclose(pos_var, np.diag(sim.fix_cov_enu_m2), rtol=0.05)
    np.testing.assert_allclose(vel_var, [0.3**2] * 3, rtol=0.05)


def _feed(fu, sim, t_from=0.0, t_to=math.inf, hook=None):
    outs = []
    for t, kind, k in sim.events(with_velocity=False):
        if t <= t_from or t > t_to:
            continue
        t_ns = int(round(t * NS))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
        elif kind == 1:
            fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                        sim.fix_cov_enu_m2, cov_type=2)
        if hook is not None:
            hook(t)
        outs += [o for o in fu.process_until(t_ns) if isinstance(o, FusionOutput)]
    return outs


def _horizontal_error(sim, o):
    tr = S.truth(sim.traj, o.stamp_ns / NS)
    from mwcv_localization.core.ins import NavState

    d = NavState(math.radians(o.lat_deg), math.radians(o.lon_deg), o.alt_m).position_error_to(
        tr.lat_rad, tr.lon_rad, tr.h_m)
    return math.hypot(d[0], d[1])


def test_an_overconfident_wrong_heading_is_reinitialised_from_the_gnss_track():
    """Told a yaw 90 deg off with a tiny covariance (0.5 deg) while driving, the filter gates
    out every good 1 Hz RTK fix; re-anchoring the position alone (the old rule) keeps the yaw
    that caused it. The recovery must re-initialise the yaw from the fix track: within a few
    seconds the fixes are accepted again and the error is centimetres."""
    sim = _drive(seed=4, dur=45.0)
    t0 = 8.0  # moving at ~8 m/s
    nav = S.truth(sim.traj, t0)
    from mwcv_localization.core.rotation import rpy_to_dcm

    nav.C_bn = rpy_to_dcm(0.0, 0.0, math.radians(90.0)) @ nav.C_bn
    P0 = np.diag([1e-4] * 3 + [1e-4] * 3 + [math.radians(0.5) ** 2] * 3 + [1e-4] * 3
                 + [1e-8] * 3)
    fu = LooseFusion(FusionParams())
    fu.initialize(int(t0 * NS), nav, P0)
    outs = _feed(fu, sim, t_from=t0)
    c = fu.counters
    assert c.recoveries >= 1
    assert "recoveries=" in fu.status().message
    late = [o for o in outs if o.stamp_ns / NS > t0 + 15.0]
    err = np.array([_horizontal_error(sim, o) for o in late])
    assert np.all(np.isfinite(err)) and np.sqrt(np.mean(err**2)) < 0.1, err.max()
    assert c.fix_rejected <= 6  # good fixes rejected for a few seconds, not for good


def test_a_non_finite_covariance_reinitialises_instead_of_crashing():
    """Issue 22: a NaN in P (or a FloatingPointError inside the filter) must not raise out of
    process_until nor reach an output: the filter starts again, reports it, and converges."""
    sim = _drive(seed=5, dur=40.0)
    fu = LooseFusion(FusionParams())
    state = {"done": False}

    def poison(t):
        if not state["done"] and t >= 15.0 and fu.kf is not None:
            fu.kf.P[3, 3] = float("nan")  # what a numerical blow-up leaves behind
            state["done"] = True

    outs = _feed(fu, sim, hook=poison)
    assert state["done"] and fu.counters.filter_reset >= 1
    assert "filter_reset=" in fu.status().message
    for o in outs:
        assert np.all(np.isfinite(o.position_map_m)) and np.all(np.isfinite(o.pose_covariance))
    assert fu.nav is not None  # initialised again from the IMU and the fixes
    assert _horizontal_error(sim, outs[-1]) < 0.1


def _tilted_recovery(roll_error_deg: float):
    """A filter started from the truth of a standing car but with ``roll_error_deg`` of roll,
    fed 1 s of IMU, then told to recover (as the divergence monitor would)."""
    from mwcv_localization.core.fusion import GnssFix
    from mwcv_localization.core.rotation import dcm_to_rpy, rpy_to_dcm

    sim = _drive(dur=3.0)  # the car stands for 2 s
    fu = LooseFusion(FusionParams())
    nav = S.truth(sim.traj, 0.0)
    r, p, y = dcm_to_rpy(nav.C_bn)
    nav.C_bn = rpy_to_dcm(r + math.radians(roll_error_deg), p, y)
    fu.initialize(0, nav, np.diag([1e-4] * 6 + [math.radians(1.0) ** 2] * 3 + [1e-4] * 3
                                  + [1e-8] * 3))
    _feed(fu, sim, t_to=1.0, hook=None)
    tr = S.truth(sim.traj, fu.time_ns / NS)
    fix = GnssFix(fu.time_ns, math.degrees(tr.lat_rad), math.degrees(tr.lon_rad), tr.h_m,
                  np.diag([1e-4, 1e-4, 4e-4]))
    roll_before = dcm_to_rpy(fu.nav.C_bn)[0]
    fu.recover(fix, "test")
    return (math.degrees(roll_before - dcm_to_rpy(tr.C_bn)[0]),
            math.degrees(dcm_to_rpy(fu.nav.C_bn)[0] - dcm_to_rpy(tr.C_bn)[0]))


def test_recovery_relevels_a_filter_that_lost_its_tilt():
    """A 40 deg roll error (a filter run away in an outage ended at 56 deg on a fresh drive)
    survives a recovery that keeps roll and pitch: every later recovery diverged again. The
    accelerometers of the standing car give the roll to the size of the accelerometer bias
    (turn-on sigma 0.15 m/s^2: 0.9 deg): at most 2 deg after the recovery."""
    before, after = _tilted_recovery(40.0)
    assert abs(before) > 30.0  # the ZUPT alone did not fix it in that second
    assert abs(after) < 2.0, after


def test_recovery_keeps_a_good_tilt():
    """Within 3 sigma of the levelling (3 x level_init_std_deg = 6 deg) the filter's own roll
    is kept as it was: a 1 deg error stays exactly 1 deg (the accelerometers would change it)."""
    before, after = _tilted_recovery(1.0)
    assert after == pytest.approx(before, abs=1e-9)
