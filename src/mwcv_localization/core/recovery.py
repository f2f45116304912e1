"""Recovery of a diverged filter from the GNSS track (issue 15 item 2; the ladder of
fusion-robustness.md b3/b4 collapsed into one bounded step). No rclpy.

:class:`~.divergence.DivergenceMonitor` says *when*; :func:`reinitialise` says *what*: it
re-sets the nominal state and the covariance of a :class:`~.navfilter.NavFilter` from the
latest fix, the latest GNSS velocity or the fix track's course, and the detector's IMU window.
The core counts, warns and restarts the monitor (:meth:`~.fusion.FusionCore.recover`).
"""
from __future__ import annotations

import logging
import math
from typing import Callable

import numpy as np

from .alignment import FixTrack, drive_direction, level_rp, wrap
from .ins import BA, BG, N_STATES, POS, VEL
from .navfilter import NavFilter
from .params import FusionParams
from .rotation import dcm_to_rpy, rpy_to_dcm
from .measurements import yaw_jacobian
from .types import GnssFix, GnssVelocity

from mwcv_msgs_py.units import NS_PER_S as _NS

LOG = logging.getLogger("mwcv_localization.fusion")


def reinitialise(nf: NavFilter, p: FusionParams, fix: GnssFix, last_vel: GnssVelocity | None,
                 track: FixTrack, window, lever_b: np.ndarray, warn: Callable) -> float:
    """Re-initialise attitude, velocity, biases and position from the GNSS track; returns the
    horizontal speed used (for the warning).

    Re-anchoring only the position keeps the attitude, velocity and biases that made the
    filter diverge (the unseen drive: NIS 59, 92, 234, 509 ... for good). So:

    * position: the fix (minus the lever arm), ``P_pos`` = the fix covariance;
    * velocity: a GNSS velocity within 0.5 s, else the fix track's (:mod:`.alignment`),
      with their honest variances; without either the estimate is kept at (1 m/s)^2;
    * yaw: the course when the track's speed is above ``heading_min_speed_mps`` (the body
      points along it, or against it when the filter's own velocity said the car was
      reversing and its yaw agrees with that within 45 deg), ``P_yaw`` from the course;
      else the yaw is kept with a (30 deg)^2 variance;
    * roll, pitch: kept, ``level_init_std_deg`` (:func:`relevel`); biases: kept (reset to zero
      when beyond 3 sigma of their turn-on priors), variances back to the priors;
    * no cross-covariances (the old ones belong to the inconsistent state); appended
      states (odometer scale, receiver clock) keep their own block.

    ``window``: the standstill detector's (t_ns, w_b, f_b) of the last ``zupt_window_s``.
    """
    nav = nf.nav
    tr = track.course(p.heading_min_baseline_m, p.heading_min_speed_mps,
                      math.radians(p.heading_init_std_deg))
    yaw_old, _ = yaw_jacobian(nav.C_bn)
    v_body_x = float((nav.C_bn.T @ nav.v_enu_mps)[0])
    n = nf.kf.n
    P_old = nf.kf.P
    P = np.zeros((n, n))
    if n > N_STATES:
        P[N_STATES:, N_STATES:] = P_old[N_STATES:, N_STATES:]
    lvl = math.radians(p.level_init_std_deg) ** 2
    P[6, 6] = P[7, 7] = lvl
    v = last_vel
    if v is not None and abs(v.stamp_ns - fix.stamp_ns) < 0.5 * _NS:
        nav.v_enu_mps = nav.v_enu_mps.copy()
        nav.v_enu_mps[v.axes] = v.v_enu_mps[v.axes]
        P[VEL, VEL] = np.diag(np.full(3, p.vel_default_std_mps**2))
        iv = VEL.start + v.axes  # the velocity rows (issue 15: this wrote onto POS)
        P[iv, iv] = v.var
        sp = math.hypot(v.v_enu_mps[0], v.v_enu_mps[1]) if (0 in v.axes and 1 in v.axes) \
            else 0.0
        course = math.atan2(v.v_enu_mps[1], v.v_enu_mps[0])
        sig = math.sqrt(max(v.var[0], v.var[1])) if sp > 0 else math.inf
        course_std = math.hypot(math.radians(p.heading_init_std_deg), sig / max(sp, 1e-3))
    elif tr is not None:
        nav.v_enu_mps = tr[0].copy()
        P[VEL, VEL] = np.diag(tr[1])
        course, course_std, sp = tr[2], tr[3], tr[4]
        if len(window) >= 10:
            sign = drive_direction(np.array([x[1] for x in window]),
                                   np.array([x[2] for x in window]), nav.C_bn, sp, tr[5])
            if sign:
                v_body_x = sign * sp  # the IMU's word on the direction beats the filter's
    else:
        P[VEL, VEL] = np.eye(3)
        sp, course, course_std = 0.0, 0.0, math.inf
    # body-x acceleration and forward speed carry the driving direction (reversing: the
    # fix track's speed grows while the body accelerates backwards)
    d_sign = -1.0 if v_body_x < -0.5 else 1.0
    relevel(nf, p, window, d_sign * (tr[5] if tr is not None else 0.0), d_sign * sp, warn)
    yaw_var = math.radians(30.0) ** 2
    if sp >= p.heading_min_speed_mps and course_std < math.radians(30.0):
        reverse = v_body_x < -0.5 and (abs(wrap(yaw_old - course - math.pi)) < math.radians(45)
                                       or len(window) >= 10)
        yaw_new = wrap(course + math.pi) if reverse else course
        nav.C_bn = rpy_to_dcm(0.0, 0.0, wrap(yaw_new - yaw_old)) @ nav.C_bn
        yaw_var = course_std ** 2
    P[8, 8] = yaw_var
    # position after the attitude (the lever arm rotates with it)
    la = nav.C_bn @ lever_b
    d = nav.position_error_to(math.radians(fix.lat_deg), math.radians(fix.lon_deg),
                              fix.alt_m) - la
    dx = np.zeros(N_STATES)
    dx[POS] = d
    nav.inject(dx)
    P[POS, POS] = fix.cov_enu_m2
    if np.any(np.abs(nav.b_a_mps2) > 3.0 * p.accel_bias_init_std):
        nav.b_a_mps2 = np.zeros(3)
    if np.any(np.abs(nav.b_g_radps) > 3.0 * p.gyro_bias_init_std):
        nav.b_g_radps = np.zeros(3)
    P[BA, BA] = np.eye(3) * p.accel_bias_init_std**2
    P[BG, BG] = np.eye(3) * max(p.gyro_bias_init_std**2, float(np.max(np.diag(P_old[BG, BG]))))
    nf.kf.P = P
    return sp


def relevel(nf: NavFilter, p: FusionParams, window, a_long: float, speed: float,
            warn: Callable) -> None:
    """Roll and pitch again from the accelerometers when the diverged filter's are far off
    (``a_long``, ``speed``: along body x, signed, negative when reversing).

    Keeping roll and pitch through a recovery assumes the divergence came from the yaw,
    velocity or biases. A filter run away in an outage can carry any tilt (a 30 deg initial
    heading error on a fresh drive ended at 56 deg of roll): then every recovery diverged
    again within 4 fixes (gravity leaking into the horizontal channels) and it never came
    back. The mean specific force over the detector's window (the last ``zupt_window_s``),
    minus the car's own acceleration (along track from the fix track, centripetal from the
    speed and the yaw rate, as the in-motion levelling of :mod:`.initialisation`), gives a
    tilt good to a few degrees; it replaces the filter's only when they differ by more than
    3 sigma of that (``3 level_init_std_deg``): an ordinary recovery keeps the better,
    filtered tilt."""
    win = window
    if len(win) < 10:
        return
    # only in steady driving: the fix track's acceleration is that of ~1.5 s ago (two
    # 1 Hz speed intervals), so in a pull-away it is off by jerk x lag (a fresh drive,
    # recovering right after a 30 s outage at 2.5 m/s^2: 4.8 deg of pitch from the
    # accelerometers, 5.3 deg wrong, instead of the filter's 1.5 deg, 1 deg wrong)
    Fw = np.array([x[2] for x in win])
    h = len(Fw) // 2
    if abs(a_long) > 0.5 or float(np.max(np.abs(Fw[:h].mean(axis=0) - Fw[h:].mean(axis=0)))
                                  ) > 0.3:
        return
    nav = nf.nav
    f = Fw.mean(axis=0) - nav.b_a_mps2
    yaw_rate = float(np.mean([x[1][2] for x in win])) - float(nav.b_g_radps[2])
    roll, pitch = level_rp(f - np.array([a_long, speed * yaw_rate, 0.0]))
    r0, p0, y0 = dcm_to_rpy(nav.C_bn)
    lim = 3.0 * math.radians(p.level_init_std_deg)
    if abs(wrap(roll - r0)) > lim or abs(wrap(pitch - p0)) > lim:
        nav.C_bn = rpy_to_dcm(roll, pitch, y0)
        nav.b_a_mps2 = np.zeros(3)  # the old bias explained the old tilt
        warn("relevelled", f"recovery: roll/pitch {math.degrees(r0):.1f}/"
             f"{math.degrees(p0):.1f} deg replaced by the accelerometers' "
             f"{math.degrees(roll):.1f}/{math.degrees(pitch):.1f} deg", count=False)


__all__ = ["reinitialise", "relevel"]
