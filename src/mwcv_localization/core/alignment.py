"""What the GNSS fix track says about motion and heading (issue 15 item 1). No rclpy.

The unseen drives of issue 15 have no GNSS velocity, no odometer and no compass: standstill,
speed and heading must come from the 1 Hz fixes. :class:`FixTrack` keeps the last few seconds
of fixes (local ENU about the first) and the gyro-propagated yaw at each fix, and answers:

* :meth:`FixTrack.motion`: standing (True: every fix of the last ``still_span_s`` within
  ``max(0.05 m, 3 sigma)`` of their mean *and* that spread over the span below 0.1 m/s, so a
  2 m-sigma receiver never calls a slowly moving car still), moving (False: the last interval's
  speed above ``max(0.3 m/s, 3 sigma_v)``), or None (undecided). Engine vibration cannot fool
  it, unlike an IMU variance test.
* :meth:`FixTrack.course`: velocity and heading at the newest fix from the shortest baseline
  of at least ``max(min_baseline, 10 sigma)`` within 2.5 s: the course of a baseline is the
  mean heading over it, so the gyro yaw change over the baseline corrects it by half
  (a car turning at 0.3 rad/s over 1 s: 8.6 deg otherwise); the speed change between two
  baselines extrapolates the speed from the baseline's middle to its end. The returned sigmas
  are honest: velocity ``2 sigma^2 / dt^2 + (a_unc dt / 2)^2`` with ``a_unc`` the measured
  acceleration change plus 0.5 m/s^2 (a baseline's mean velocity is not the velocity at its
  end), heading ``sqrt(heading_init_std^2 + (sigma_v / speed)^2)`` (the crab and mounting
  term plus the course noise).

The body heading is the course for a car driving forward; :meth:`FixTrack.course` returns the
course and the caller decides the direction (reversing: course + pi).
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from .ins import NavState

from mwcv_msgs_py.units import NS_PER_S as _NS


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class FixTrack:
    """The last ``keep_s`` of fixes: (stamp_ns, e, n, u, sigma_h, gyro yaw)."""

    def __init__(self, keep_s: float = 6.0) -> None:
        self.keep_ns = int(keep_s * _NS)
        self.fixes: deque = deque()
        self._ref: NavState | None = None

    def clear(self) -> None:
        self.fixes.clear()
        self._ref = None

    def add(self, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
            cov_enu_m2: np.ndarray, yaw_gyro: float) -> None:
        if self._ref is None or not self.fixes:
            self._ref = NavState(math.radians(lat_deg), math.radians(lon_deg), alt_m)
        if self.fixes and stamp_ns <= self.fixes[-1][0]:
            return
        d = self._ref.position_error_to(math.radians(lat_deg), math.radians(lon_deg), alt_m)
        sig = math.sqrt(0.5 * (cov_enu_m2[0, 0] + cov_enu_m2[1, 1]))
        self.fixes.append((int(stamp_ns), float(d[0]), float(d[1]), float(d[2]), sig,
                           float(yaw_gyro)))
        while self.fixes and stamp_ns - self.fixes[0][0] > self.keep_ns:
            self.fixes.popleft()

    def motion(self, still_span_s: float = 2.0) -> bool | None:
        """True standing, False moving, None undecided (module docstring)."""
        fx = self.fixes
        if len(fx) < 2:
            return None
        a, b = fx[-2], fx[-1]
        dt = (b[0] - a[0]) / _NS
        if 0.0 < dt <= 2.5:
            sp = math.hypot(b[1] - a[1], b[2] - a[2]) / dt
            sig_v = math.sqrt(a[4] ** 2 + b[4] ** 2) / dt
            if sp > max(0.3, 3.0 * sig_v):
                return False
        t_last = b[0]
        span = [f for f in fx if t_last - f[0] <= still_span_s * 1.5 * _NS]
        if len(span) < 3 or (t_last - span[0][0]) < still_span_s * _NS:
            return None
        e = np.array([f[1] for f in span])
        n = np.array([f[2] for f in span])
        spread = float(np.max(np.hypot(e - e.mean(), n - n.mean())))
        sig = max(f[4] for f in span)
        tol = max(0.05, 3.0 * sig)
        if spread <= tol and tol / ((t_last - span[0][0]) / _NS) <= 0.1:
            return True
        return None

    def course(self, min_baseline_m: float, min_speed_mps: float, heading_std_rad: float
               ) -> tuple[np.ndarray, np.ndarray, float, float, float, float] | None:
        """``(v_enu, v_var, course_rad, course_std_rad, speed, accel)`` at the newest fix (the
        speed's rate of change, 0 when unknown or not significant), or None."""
        fx = self.fixes
        if len(fx) < 2:
            return None
        b = fx[-1]
        pair = None
        for a in reversed(list(fx)[:-1]):
            dt = (b[0] - a[0]) / _NS
            if dt > 2.5:
                break
            base = math.hypot(b[1] - a[1], b[2] - a[2])
            sig = math.sqrt(a[4] ** 2 + b[4] ** 2)
            if dt > 0.0 and base >= max(min_baseline_m, 10.0 * sig / math.sqrt(2.0)):
                pair = (a, dt, base, sig)
                break
        if pair is None:
            return None
        a, dt, base, sig = pair
        speed_mid = base / dt
        if speed_mid < min_speed_mps:
            return None
        dpsi = wrap(b[5] - a[5])  # gyro yaw change over the baseline
        course = wrap(math.atan2(b[2] - a[2], b[1] - a[1]) + 0.5 * dpsi)
        # speed change: an interval of about the baseline's length before a (if any); used
        # only when significant (3 sigma), with 1 Hz RTK fixes: ~0.03 m/s^2
        acc, acc_std = 0.0, math.inf
        lst = list(fx)
        k = lst.index(a)
        for c in reversed(lst[:k]):
            dtc = (a[0] - c[0]) / _NS
            if dtc > 2.5:
                break
            if dtc >= min(dt, 1.0):
                sp_prev = math.hypot(a[1] - c[1], a[2] - c[2]) / dtc
                tm = 0.5 * (dt + dtc)
                acc_std = math.hypot(sig / dt, math.hypot(a[4], c[4]) / dtc) / tm
                acc = (speed_mid - sp_prev) / tm
                break
        if not abs(acc) > 3.0 * acc_std:
            acc = 0.0
        speed = max(speed_mid + 0.5 * acc * dt, 0.0)
        v = np.array([speed * math.cos(course), speed * math.sin(course),
                      (b[3] - a[3]) / dt])
        a_unc = abs(acc) + 0.5 + (min(acc_std, 3.0) if acc == 0.0 else 0.0)
        var_h = sig * sig / (dt * dt) + (0.5 * a_unc * dt) ** 2
        v_var = np.array([var_h, var_h, 2.0 * var_h + 0.1])
        std = math.sqrt(heading_std_rad ** 2 + var_h / max(speed, 1e-3) ** 2)
        return v, v_var, course, std, speed, acc


def drive_direction(w_b: np.ndarray, f_b: np.ndarray, C_bn: np.ndarray, speed_mps: float,
                    accel_mps2: float, g_mps2: float = 9.80665, min_mps2: float = 0.3) -> int:
    """+1 driving forward, -1 reversing, 0 undecided, from a window of raw IMU samples (N, 3)
    and what the fix track says (horizontal speed and its rate of change).

    The course is the body heading only for forward driving; reversing out of a parking space
    makes it 180 deg off. The IMU tells the sign: with the levelled attitude ``C_bn`` (yaw
    irrelevant) the mean body acceleration is ``a_b = mean f - C^T [0, 0, g]``. Forward,
    ``a_x = +d(speed)/dt`` and ``a_y = +speed * omega_z`` (centripetal); reversing both change
    sign. Each term counts when both its sides exceed ``min_mps2`` (turn-on accelerometer
    biases are ~0.1 m/s^2); the larger product decides.
    """
    if len(w_b) < 10:
        return 0
    up_b = C_bn.T @ np.array([0.0, 0.0, g_mps2])
    a_b = f_b.mean(axis=0) - up_b
    wz = float(w_b[:, 2].mean())
    votes = []
    if abs(accel_mps2) > min_mps2 and abs(a_b[0]) > min_mps2:
        votes.append(a_b[0] * accel_mps2)
    cen = speed_mps * wz
    if abs(cen) > min_mps2 and abs(a_b[1]) > min_mps2:
        votes.append(a_b[1] * cen)
    if not votes:
        return 0
    v = max(votes, key=abs)
    return 1 if v > 0 else -1


def level_rp(f_b: np.ndarray) -> tuple[float, float]:
    """Roll and pitch [rad] (ZYX, ENU/FLU) of a body whose mean specific force is ``f_b``
    (the reaction to gravity, the vehicle's own acceleration already removed)."""
    roll = math.atan2(float(f_b[1]), float(f_b[2]))
    return roll, math.atan2(-float(f_b[0]), math.hypot(float(f_b[1]), float(f_b[2])))


def level_in_motion(w_b: np.ndarray, f_b: np.ndarray, speed_mps: float, accel_mps2: float,
                    b_g: np.ndarray | None = None) -> tuple[float, float, int]:
    """Roll, pitch [rad] and driving direction (+1, -1, 0 as :func:`drive_direction`) of a car
    levelled while it moves, from a window of raw IMU samples (N, 3) and the fix track's speed
    and its rate of change (:meth:`FixTrack.course`).

    A window levelled on its mean specific force alone holds the car's own acceleration as
    tilt, ``atan(a / g)``: a recording that starts in a 2.85 m/s^2 pull-away (issue 15's
    moving start) was levelled at 16.5 deg of pitch, and with that tilt the direction test saw
    the car backing up: yaw 180 deg off, three recoveries and an unconverged y gyro bias in the
    first outage. So the direction is decided first against an untilted body (a car's tilt on
    a road is a few degrees, ``g sin`` of it below the 0.3 m/s^2 the test needs), then the
    tilt is levelled on the mean specific force minus the car's acceleration in the body,
    ``[d a, d v omega_z, 0]`` with ``d`` the direction (forward when undecided), as
    :meth:`~.fusion.LooseFusion._relevel_in_motion` does with a GNSS velocity. The fix
    track's acceleration is that of about half a second before the window's middle, so in a
    changing acceleration a jerk of 1 m/s^3 leaves ~3 deg: within what the filter's
    ``level_init_std_deg`` and its first fixes resolve, unlike 16 deg. For a wheeled vehicle
    only (the caller uses it with the NHC on): the body x axis must be the direction of travel,
    which a hand-held device on a pedestrian (the walk recording) is not."""
    sign = drive_direction(w_b, f_b, np.eye(3), speed_mps, accel_mps2)
    d = -1.0 if sign < 0 else 1.0
    wz = float(np.mean(w_b[:, 2])) - (float(b_g[2]) if b_g is not None else 0.0)
    roll, pitch = level_rp(f_b.mean(axis=0) - np.array([d * accel_mps2, d * speed_mps * wz,
                                                        0.0]))
    return roll, pitch, sign
