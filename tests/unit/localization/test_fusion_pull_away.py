"""The standstill detector lets go when the car pulls away (issue 15, fresh-seed matrix).

While the ZUPT holds the velocity at zero, a car starting to move shows its forward specific
force ``a`` to the filter as a pitch error ``a / g``: the attitude follows it, so the
detector's tests relative to the estimated attitude keep passing and the speed guard stays
shut. Under engine vibration (the detector's thresholds come from the in-situ noise) this
took up to 1.7 deg of pitch at a mid-drive pull-away, and 10 m along track in the next 10 s
of an outage on a fresh 10-minute drive. Here: simulated urban drives (:mod:`.drive`, engine
vibration, default parameters, ``mwcv fuse``'s feeding) up to a few seconds after their first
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

import math

import numpy as np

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


def pitch_change_at_pull_away(seed: int) -> tuple[float, int]:
    cfg = DriveConfig(seed=seed, duration_s=200.0, standstill_s=10.0)
    t_m = first_pull_away_s(cfg, after_s=40.0)
    drive = make_drive(cfg)
    t_end = int(drive.stamp_ns(t_m + 3.0))
    msgs = [m for m in drive.messages() if m[1] <= t_end]  # the drive up to 3 s after it
    thin = GnssThinning(msgs[0][1], [(t_m - 1.0 - float(drive.t_s[0]), 30.0)])
    fu = make_fusion(FusionParams())
    err = {}
    for o in run_fusion(msgs, fu, thin):
        if isinstance(o, FusionOutput):
            t = (o.stamp_ns - cfg.t0_ns) / 1e9
            for key, at in (("before", t_m - 0.5), ("after", t_m + 2.0)):
                if key not in err and t >= at:
                    k = int(np.searchsorted(drive.t_s, t))
                    pitch = dcm_to_rpy(quat_to_dcm(*o.orientation_map_xyzw))[1]
                    err[key] = math.degrees(pitch - drive.truth_rpy_rad[k, 1])
    return err["after"] - err["before"], fu.counters.pull_away


def test_pull_away_does_not_tilt_the_filter():
    res = [pitch_change_at_pull_away(s) for s in SEEDS]
    rms = math.sqrt(np.mean([d * d for d, _ in res]))
    assert rms < 0.45, res
    assert all(n >= 1 for _, n in res), res  # the pull-away test is what ended the ZUPT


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
