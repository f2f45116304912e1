"""The standstill detector lets go when the car pulls away (issue 15, fresh-seed matrix).

While the ZUPT holds the velocity at zero, a car starting to move shows its forward specific
force ``a`` to the filter as a pitch error ``a / g``: the attitude follows it, so the
detector's tests relative to the estimated attitude keep passing and the speed guard stays
shut. Under engine vibration (the detector's thresholds come from the in-situ noise) this
took up to 1.7 deg of pitch at a mid-drive pull-away, and 10 m along track in the next 10 s
of an outage on a fresh 10-minute drive. Here: simulated urban drives (:mod:`.drive`, engine
vibration, default parameters, ``mwcv fuse``'s feeding) up to 8.5 s after their first
pull-away from a stop of at least 3 s after 40 s, with the fixes withheld from 1 s before it.

Bound: what the INS itself does to the pitch in the 2.5 s between half a second before the
pull-away and 2 s after it is the random walk of the vibration's broadband gyro part (30 %
of the variance of 0.05 rad/s on the pitch axis at 100 Hz: 0.0027 rad/sqrt(s), 0.25 deg
over 2.5 s). The RMS over the drives of the pitch change must stay below 0.45 deg (1.8 x that);
the core before the pull-away test changed it by -0.58 and -1.73 deg on these drives (today
-0.02 and -0.27; drives with an earlier stop are more benign: 8, 21, 29, 31, 32 gave 0.31 deg
RMS before, 0.17 today).
"""
from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from mwcv_localization.core.fusion import FusionOutput
from mwcv_localization.core.params import FusionParams
from mwcv_localization.core.rotation import dcm_to_rpy, quat_to_dcm
from mwcv_localization.offline import GnssThinning, make_fusion, run_fusion
from mwcv_localization.testing.drive import (DriveConfig, drive_rngs, make_drive, plan_route,
                                             route_trajectory)

SEEDS = (4, 7)  # 200 s drives whose first mid-drive stop ends near 1 min (cheap)


def first_pull_away_s(cfg: DriveConfig, after_s: float = 30.0, stop_s: float = 3.0) -> float:
    """Sim time of the first pull-away after ``after_s`` that follows ``stop_s`` standing."""
    traj = route_trajectory(cfg, plan_route(cfg, drive_rngs(cfg.seed)[0]))
    t = np.arange(0.0, cfg.duration_s - 5.0, 0.01)
    v = traj.vel(t)
    sp = np.hypot(v[:, 0], v[:, 1])
    n = int(stop_s / 0.01)
    for k in range(max(n, int(after_s / 0.01)), len(t) - 1):
        if sp[k + 1] > 0.01 and np.all(sp[k - n:k + 1] < 0.01):
            return float(t[k])
    raise AssertionError(f"seed {cfg.seed}: no stop of {stop_s} s after {after_s} s")


#: seconds after the pull-away at which the squat test (below) samples the errors
SQUAT_AT_S = (2.0, 4.0, 6.0, 8.0)


@functools.lru_cache(maxsize=None)
def pull_away_errors(seed: int) -> tuple[dict, int]:
    """Pitch error [deg] and along-track velocity error [m/s] (filter minus truth) at 0.5 s
    before the first pull-away and at :data:`SQUAT_AT_S` after it, fixes withheld from 1 s
    before it; and the pull-away count."""
    cfg = DriveConfig(seed=seed, duration_s=200.0, standstill_s=10.0)
    t_m = first_pull_away_s(cfg, after_s=40.0)
    drive = make_drive(cfg)
    t_end = int(drive.stamp_ns(t_m + max(SQUAT_AT_S) + 0.5))
    msgs = [m for m in drive.messages() if m[1] <= t_end]  # the drive up to 8.5 s after it
    thin = GnssThinning(msgs[0][1], [(t_m - 1.0 - float(drive.t_s[0]), 30.0)])
    fu = make_fusion(FusionParams())
    err = {}
    for o in run_fusion(msgs, fu, thin):
        if isinstance(o, FusionOutput):
            t = (o.stamp_ns - cfg.t0_ns) / 1e9
            for at in (-0.5,) + SQUAT_AT_S:
                if at not in err and t >= t_m + at:
                    k = int(np.searchsorted(drive.t_s, t))
                    pitch = dcm_to_rpy(quat_to_dcm(*o.orientation_map_xyzw))[1]
                    v = drive.truth_v_enu_mps[k, :2]
                    u = v / max(float(np.hypot(*v)), 1e-9)
                    err[at] = (math.degrees(pitch - drive.truth_rpy_rad[k, 1]),
                               float(o.velocity_map_mps[:2] @ u - np.hypot(*v)))
    return err, fu.counters.pull_away


# the two tests that read pull_away_errors (3.0 CPU s for the seeds) from the cache: one worker
# (tests/conftest.py; dispatched apart, a second worker fused the drives again)
_SAME_WORKER = pytest.mark.xdist_group("fusion_pull_away:errors")


@_SAME_WORKER
def test_pull_away_does_not_tilt_the_filter():
    res = [(e[2.0][0] - e[-0.5][0], n) for e, n in map(pull_away_errors, SEEDS)]
    rms = math.sqrt(np.mean([d * d for d, _ in res]))
    assert rms < 0.45, res
    assert all(n >= 1 for _, n in res), res  # the pull-away test is what ended the ZUPT


@_SAME_WORKER
def test_pull_away_squat_does_not_tilt_the_filter_in_an_outage():
    """Pulling away, the body squats on its suspension (the simulated car: 0.5 deg of nose-up
    pitch per m/s^2), so its vertical body velocity is ``-v sin(k a)``, not the zero the
    vertical NHC row asserts, for as long as the car accelerates. Counted as white noise, the
    10 Hz rows pulled the pitch towards the velocity by up to 0.9 deg and left 0.5 m/s along
    track on these drives (the early 10 s outages of test_fusion_drives failed by it): the
    squat is one correlated error (``nhc_suspension_corr_s``).

    Bounds: what the free INS does in the 8.5 s from half a second before the pull-away, the
    random walk of the vibration's broadband pitch-axis gyro part (0.0027 rad/sqrt(s), module
    docstring): 0.45 deg of pitch and ``g q T^1.5 / sqrt(3)`` = 0.38 m/s along track (1
    sigma); RMS over the drives of the largest pitch change at 2, 4, 6 and 8 s and of the
    velocity error at 8 s. Measured: 0.86 deg and 0.47 m/s with the rows counted as white
    (``nhc_suspension_corr_s`` 0), 0.22 deg and 0.04 m/s with the default."""
    pitch, vel = [], []
    for e, _ in map(pull_away_errors, SEEDS):
        pitch.append(max(abs(e[t][0] - e[-0.5][0]) for t in SQUAT_AT_S))
        vel.append(e[SQUAT_AT_S[-1]][1])
    q = 0.0027  # rad/sqrt(s)
    T = SQUAT_AT_S[-1] + 0.5
    assert math.sqrt(np.mean(np.square(pitch))) < math.degrees(q * math.sqrt(T)), pitch
    assert math.sqrt(np.mean(np.square(vel))) < 9.81 * q * T**1.5 / math.sqrt(3.0), vel


def test_moving_start_still_sees_stops_under_vibration():
    """A recording that starts while driving has no standstill to measure the engine
    vibration on, so the detector's scatter test (noise from the datasheet) failed at every
    stop: no ZUPT, no zero-rate update, the in-motion alignment's gyro bias errors kept
    (8.8 m in a 10 s outage over a stop on a fresh drive). A stop the fix track confirms (the
    window means agreeing) must be used: ZUPTs at the first stop of a moving start."""
    from mwcv_localization.testing.matrix import moving_start_s

    cfg = DriveConfig(seed=SEEDS[0], duration_s=200.0, standstill_s=10.0)
    cfg = cfg.with_(start_s=moving_start_s(cfg, after_s=15.0))
    t_m = first_pull_away_s(cfg, after_s=cfg.start_s + 5.0)
    drive = make_drive(cfg)
    t_end = int(drive.stamp_ns(t_m))
    msgs = [m for m in drive.messages() if m[1] <= t_end]  # up to the end of that stop
    fu = make_fusion(FusionParams())
    for _ in run_fusion(msgs, fu):
        pass
    assert fu.counters.zupt >= 10, fu.counters  # 10 Hz: at least 1 s of the stop
    assert fu.counters.zaru >= 10, fu.counters


@pytest.mark.parametrize("direction", [1, -1])
def test_a_start_in_a_pull_away_is_levelled_without_the_cars_acceleration(direction):
    """A recording that begins while the car pulls away at 2.85 m/s^2 (issue 15's moving start:
    levelled on the mean specific force alone at 16.5 deg of pitch, and with that tilt taken
    for reversing). :func:`~.alignment.level_in_motion` on samples built independently from a
    tilted body (roll 1, pitch 2 deg on a grade), the fix track's speed 6 m/s growing at 2.85
    m/s^2 and a 0.1 rad/s turn, driving forward or backing up: roll and pitch within 3 sigma
    of the window means' vibration noise (specific force, and the yaw rate x speed of the
    centripetal term: 0.54 deg), the direction right; the tilt of the
    acceleration-blind levelling is off by atan(a / g), and with it the direction test sees no
    acceleration at all (levelled on an earlier window of a harder acceleration, as on that
    drive: reversing)."""
    from mwcv_localization.core.alignment import drive_direction, level_in_motion, level_rp
    from mwcv_localization.core.rotation import rpy_to_dcm

    rng = np.random.default_rng(11)
    g, a, v, wz = 9.80665, 2.85, 6.0, 0.1
    roll, pitch, yaw = math.radians(1.0), math.radians(2.0), 0.7
    C = rpy_to_dcm(roll, pitch, yaw)  # body -> ENU
    # the car's acceleration: along its body x (backing up: speed grows backwards) and
    # centripetal v_x omega_z, both horizontal; f = C^T (a_n - g_n)
    h = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
    a_n = direction * a * h + direction * v * wz * left
    f_b = C.T @ (a_n + np.array([0.0, 0.0, g]))
    n = 100
    f = f_b + rng.normal(0.0, 0.13, (n, 3))  # engine vibration at its issue level
    w = np.array([0.0, 0.0, wz]) + rng.normal(0.0, 0.05, (n, 3))
    r_est, p_est, sign = level_in_motion(w, f, v, a)
    assert sign == direction
    tol = 3.0 * math.hypot(0.13, v * 0.05) / math.sqrt(n) / g
    assert abs(r_est - roll) < tol and abs(p_est - pitch) < tol, \
        (math.degrees(r_est), math.degrees(p_est), math.degrees(tol))
    r0, p0 = level_rp(f.mean(axis=0))  # the acceleration-blind levelling
    assert abs(math.degrees(p0 - pitch)) > 15.0
    assert drive_direction(w, f, rpy_to_dcm(r0, p0, 0.0), v, a) != direction
