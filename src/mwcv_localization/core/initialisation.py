"""Self-initialisation of the fusion core (issue 15 item 1): levelling, gyro bias, standstill
evidence and the first heading, from the IMU and GNSS alone. No rclpy.

:class:`SelfInitialiser` is fed every IMU sample, fix, GNSS velocity and compass heading
until the filter runs; the call that completes the alignment returns a :class:`Start` (the
initial :class:`~.ins.NavState` and covariance) and the core starts its filter from it.

* **Levelling.** (1) the first ``align_window_s`` of IMU data levels the platform (roll,
  pitch from the mean specific force) and, if the IMU was static, estimates the gyro bias;
  while it stays static both keep being refined. A window too noisy for the variance test but
  passing the mean test (engine running) waits up to ``static_wait_gnss_s`` for the GNSS to
  decide standstill (:meth:`SelfInitialiser.is_static`).
* **Heading.** (2) The attitude is then propagated by the gyros with an arbitrary yaw until a
  heading is available: the GNSS course once the speed exceeds ``heading_min_speed_mps``
  (from ``/gps/vel``, else the fix track, :class:`~.alignment.FixTrack`, with the driving
  direction from the IMU, :func:`~.alignment.drive_direction`) or a compass heading. The yaw
  is then rotated so the body x axis points along that heading, position comes from the
  latest fix (minus the lever arm), velocity from GNSS, and the covariance from the sources'
  uncertainties (:meth:`SelfInitialiser.finish`). No initial state is typed in by hand.
* **What the start may not assume** (the fault test's flake, issue 18 context). An IMU cannot
  tell constant velocity from rest: a vehicle driving straight at 1.5 m/s passes the variance
  test like a parked one. When the GNSS velocity of the first epoch was missed (arriving late
  under load, its subscription matched after the others) the levelling was "static", and the
  compass started the filter at rest with a 0.05 m/s sigma while the odometer said 1.5 m/s:
  every speed and GNSS velocity was then rejected (NIS 440) and the fixes' metre sigma let the
  estimate lag 20 m behind. So: (1) a fresh odometer speed is motion evidence like the GNSS's
  (it vetoes a static levelling, and a static levelling it contradicts before the start
  becomes an in-motion one); a quiet IMU counts as static only with a window-mean rate and
  specific force of a standing vehicle, or a standstill confirmed by the GNSS or the
  odometer (a steady turn is quiet too); (2) the compass start takes its velocity from a GNSS
  velocity (its variance grown by its age times 1 m/s^2), else from a fresh odometer speed
  along the heading, else zero only when the GNSS or the odometer confirmed the standstill;
  without any of these it waits (the fix track decides within a few fixes) for at most
  ``static_wait_gnss_s`` after the levelling, then starts at zero with (1 m/s)^2, as a moving
  start does. The velocity-type inputs the start could still contradict re-initialise it
  within ``reject_timeout_s`` (:mod:`.divergence`, the rejected-velocity rule).
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import earth
from .alignment import FixTrack, drive_direction, level_in_motion, wrap
from .imu_noise import ImuNoise
from .ins import BA, BG, N_STATES, POS, VEL, NavState
from .params import FusionParams
from .rotation import dcm_to_rpy, exp_so3, rpy_to_dcm
from .types import GnssFix, GnssVelocity, InitState

from mwcv_msgs_py.units import NS_PER_S as _NS

LOG = logging.getLogger("mwcv_localization.fusion")


@dataclass
class Start:
    """What the alignment hands the filter: the state at ``stamp_ns`` and its covariance."""

    stamp_ns: int
    nav: NavState
    P0: np.ndarray
    fix: GnssFix  # the fix the position comes from (the datum when there is none yet)


def gnss_moving(vel: GnssVelocity) -> bool:
    """GNSS horizontal speed above 0.2 m/s and above 3 sigma of its noise."""
    if 0 not in vel.axes or 1 not in vel.axes:
        return False
    sp = math.hypot(vel.v_enu_mps[0], vel.v_enu_mps[1])
    return sp > max(0.2, 3.0 * math.sqrt(max(vel.var[0], vel.var[1])))


class SelfInitialiser:
    """The alignment state machine (module docstring).

    Parameters
    ----------
    params, noise, track :
        The core's parameters, IMU noise (observed during standstills) and fix track (shared:
        the running filter keeps adding to it).
    lever_b : ndarray (3,)
        Antenna lever arm in ``base_link``.
    warn : callable(key, msg, count=True)
        The core's rate-limited warning.
    odom_motion : callable(stamp_ns) -> bool | None
        What a fresh odometer speed says (moving / stopped / nothing).
    odom_last : callable() -> (stamp_ns, speed_mps) | None
        The latest forward speed processed (the compass start's velocity without a GNSS one).
    """

    def __init__(self, params: FusionParams, noise: ImuNoise, track: FixTrack,
                 lever_b: np.ndarray, warn: Callable, odom_motion: Callable,
                 odom_last: Callable | None = None) -> None:
        self.p = params
        self.noise = noise
        self.track = track
        self.lever_b = lever_b
        self._warn = warn
        self._odom_motion = odom_motion
        self._odom_last = odom_last if odom_last is not None else (lambda: None)
        self.state = InitState()
        self.dt_imu_s = 0.01
        self._last_imu_ns: int | None = None

    def reset(self) -> None:
        self.state = InitState()

    def describe(self) -> str:
        st = self.state
        return ("waiting for IMU levelling" if not st.levelled else
                "waiting for a fix" if st.last_fix is None else
                "waiting for a heading (GNSS course or compass)" if not st.static or
                st.gnss_still is True or st.odom_still_seen else
                "waiting for a heading (GNSS course, or a compass with motion evidence: an IMU "
                "alone cannot tell rest from constant velocity)")

    # ------------------------------------------------------------------ IMU tests
    def is_quiet(self, w: np.ndarray, f: np.ndarray) -> bool:
        """The IMU variance test: every axis' std below the static_* thresholds (fails under
        engine vibration: 0.05 rad/s, 0.13 m/s^2 at idle)."""
        return bool(np.max(np.std(w, axis=0)) < self.p.static_gyro_std_radps
                    and np.max(np.std(f, axis=0)) < self.p.static_accel_std_mps2)

    def mean_still(self, w: np.ndarray, f: np.ndarray) -> bool:
        """The vibration-proof IMU test on window *means*: no steady rotation
        (``|mean w| < static_gyro_mean_radps``) and no steady acceleration
        (``| |mean f| - g | < static_gravity_tol_mps2``). Constant velocity passes it too:
        it needs the GNSS to confirm (:meth:`is_static`)."""
        wm = w.mean(axis=0)
        fm = f.mean(axis=0)
        ok = bool(math.sqrt(float(wm @ wm)) < self.p.static_gyro_mean_radps
                  and abs(math.sqrt(float(fm @ fm)) - earth.G0_MPS2)
                  < self.p.static_gravity_tol_mps2)
        ref = self.state.f_ref
        if ok and ref is not None:
            # after a static levelling the mean specific force of a standing car does not
            # change (vibration averages out: 0.13 m/s^2 over 100 samples -> 0.013); a car
            # pulling away at 0.3 m/s^2 changes it at once (|f| alone: only by a^2 / 2g)
            tol = max(0.03, 6.0 * float(np.max(np.std(f, axis=0))) / math.sqrt(len(f)))
            d = fm - ref
            ok = math.sqrt(float(d @ d)) < tol
        return ok

    def is_static(self, w: np.ndarray, f: np.ndarray) -> bool:
        """Standing still (issue 15 item 1): never while the GNSS or a fresh odometer speed
        says moving; otherwise the IMU variance test with the mean test (a steady turn or a
        steady speed change is quiet too) or with a standstill confirmed by the GNSS (fix spread
        or velocity) or a fresh odometer speed at zero, or the mean test so confirmed (engine
        vibration fails the variance test, not these). Module docstring: what the start may
        not assume."""
        st = self.state
        if st.gnss_still is False:
            return False
        odo = self._odom_motion(self._last_imu_ns) if self._last_imu_ns is not None else None
        if odo is True:
            return False
        if odo is False:
            st.odom_still_seen = True
        confirmed = st.gnss_still is True or odo is False
        if self.is_quiet(w, f) and (confirmed or self.mean_still(w, f)):
            return True
        return confirmed and self.mean_still(w, f)

    def _still_confirmed(self, stamp_ns: int) -> bool:
        """The GNSS or a fresh odometer speed says standing now (not the IMU alone)."""
        return self.state.gnss_still is True or self._odom_motion(stamp_ns) is False

    def _motion_seen(self, source: str) -> None:
        """GNSS or odometer evidence of motion while initialising: a static levelling that no
        GNSS or odometer standstill confirmed was a vehicle at constant velocity (what an IMU
        cannot tell from rest): the "gyro bias" was a turn rate, the start is in motion."""
        st = self.state
        if st.static and not (st.gnss_still_seen or st.odom_still_seen):
            st.static = st.still = False
            st.b_g = np.zeros(3)
            st.f_ref = None
            self._warn("static_false", f"IMU window looked static but {source} shows motion: "
                       "in-motion alignment", count=False)
        elif st.static:
            st.still = False  # started to move: stop refining the static estimates

    def _observe_init_noise(self, t_s: float, w: np.ndarray, f: np.ndarray) -> None:
        st = self.state
        if t_s - st.noise_t_s >= self.p.align_window_s:
            st.noise_t_s = t_s
            self.noise.observe_standstill(w, f, self.dt_imu_s)

    def _gnss_motion(self, moving: bool | None) -> None:
        """What the GNSS says about motion while initialising (velocity or fix track)."""
        st = self.state
        if moving is None:
            return
        st.gnss_still = not moving
        if moving:
            # the IMU looked still but GNSS says the vehicle moves and nothing said it stood
            # (constant velocity looks static to an IMU): the "gyro bias" was a turn rate.
            self._motion_seen("GNSS")
        else:
            st.gnss_still_seen = True

    # ------------------------------------------------------------------ IMU
    def on_imu(self, stamp: int, w_b, f_b, gap_s: float, w_last, last_imu_ns: int | None,
               dt_imu_s: float) -> None:
        """One IMU sample before the filter runs (``w_last``: the previous sample's rate)."""
        self.dt_imu_s = dt_imu_s
        self._last_imu_ns = last_imu_ns
        st = self.state
        t_s = stamp / _NS
        if not st.levelled:
            st.buf.append((t_s, w_b, f_b))
            if t_s - st.buf[0][0] >= self.p.align_window_s:
                if st.wait_t0_s is None:
                    st.wait_t0_s = st.buf[0][0]  # first window: start of the GNSS wait
                w = np.array([b[1] for b in st.buf])
                f = np.array([b[2] for b in st.buf])
                # too noisy for the variance test but maybe standing (engine running): wait
                # up to static_wait_gnss_s for the fixes to decide, sliding the window
                if (st.gnss_still is None and not self.is_quiet(w, f)
                        and self.mean_still(w, f)
                        and t_s - st.wait_t0_s < self.p.static_wait_gnss_s):
                    while st.buf and t_s - st.buf[0][0] > self.p.align_window_s:
                        st.buf.pop(0)
                    return
                self._level()
            return
        # heading phase: gyro-propagated attitude, yaw arbitrary until a heading arrives
        dt = gap_s if last_imu_ns is not None else 0.0
        if dt > 0.0:
            st.C_bn = st.C_bn @ exp_so3((0.5 * (w_last + w_b) - st.b_g) * dt)
        st.buf.append((t_s, w_b, f_b))
        while st.buf and t_s - st.buf[0][0] > self.p.align_window_s:
            st.buf.pop(0)
        st.since_check += 1
        if st.static and st.since_check >= 10 and self._odom_motion(stamp) is True:
            self._motion_seen("the odometer")
        if st.still and st.since_check >= 10:
            st.since_check = 0
            w = np.array([b[1] for b in st.buf])
            f = np.array([b[2] for b in st.buf])
            if self.is_static(w, f):  # still static: refine gyro bias and levelling
                self._observe_init_noise(t_s, w, f)
                st.static_w_sum += w[-10:].sum(axis=0)
                st.static_n += 10
                st.static_t1_s = t_s
                self._relevel(f.mean(axis=0), keep_yaw=True)
                self._static_gyro_bias()
            else:
                st.still = False  # moved: freeze the gyro bias, levelling propagated by gyros

    def _static_gyro_bias(self) -> None:
        """Gyro bias = mean static rate minus the vertical Earth rate (the yaw-independent part;
        the horizontal part, <= omega_e cos(lat), stays in the bias and in its sigma).

        The latitude is the latest fix's (45 deg until there is one; :meth:`finish`
        recomputes it with the fix it initialises from).
        """
        st = self.state
        st.up_b = st.C_bn.T @ np.array([0.0, 0.0, 1.0])
        lat = math.radians(st.last_fix.lat_deg) if st.last_fix else math.radians(45.0)
        st.b_g = st.static_w_sum / st.static_n - earth.OMEGA_E_RADPS * math.sin(lat) * st.up_b

    def _level(self) -> None:
        st = self.state
        w = np.array([b[1] for b in st.buf])
        f = np.array([b[2] for b in st.buf])
        st.static = st.still = self.is_static(w, f)
        self._relevel(f.mean(axis=0), keep_yaw=False)
        if st.static:
            st.f_ref = f.mean(axis=0)
            self._observe_init_noise(st.buf[-1][0], w, f)
            st.static_w_sum = w.sum(axis=0)
            st.static_n = len(w)
            st.static_t0_s, st.static_t1_s = st.buf[0][0], st.buf[-1][0]
            self._static_gyro_bias()
        else:  # a moving start: the vibration from the samples' second differences
            self.noise.observe_motion(w, f, self.dt_imu_s)
        st.levelled = True
        st.levelled_t_s = st.buf[-1][0]
        LOG.info("levelled (%s): roll %.2f deg, pitch %.2f deg", "static" if st.static else
                 "moving", *(math.degrees(a) for a in dcm_to_rpy(st.C_bn)[:2]))

    def _relevel(self, f_mean, keep_yaw: bool) -> None:
        st = self.state
        roll = math.atan2(f_mean[1], f_mean[2])
        pitch = math.atan2(-f_mean[0], math.hypot(f_mean[1], f_mean[2]))
        yaw = dcm_to_rpy(st.C_bn)[2] if (keep_yaw and st.C_bn is not None) else 0.0
        st.C_bn = rpy_to_dcm(roll, pitch, yaw)

    # ------------------------------------------------------------------ GNSS, compass
    def on_fix(self, fix: GnssFix) -> Start | None:
        """A fix while initialising: standstill evidence and, without /gps/vel, the heading
        from the fix track (:class:`~.alignment.FixTrack`: course corrected by half the gyro
        yaw change over the baseline, speed extrapolated to the newest fix, honest sigmas)."""
        st = self.state
        st.last_fix = fix
        yaw_g = math.atan2(st.C_bn[1, 0], st.C_bn[0, 0]) if st.C_bn is not None else 0.0
        self.track.add(fix.stamp_ns, fix.lat_deg, fix.lon_deg, fix.alt_m, fix.cov_enu_m2, yaw_g)
        if st.last_vel is not None:
            return None  # with a velocity topic the course and motion come from /gps/vel
        still = self.track.motion()
        self._gnss_motion(None if still is None else not still)
        if not st.levelled:
            return None
        tr = self.track.course(self.p.heading_min_baseline_m, self.p.heading_min_speed_mps,
                               math.radians(self.p.heading_init_std_deg))
        if tr is None:
            return None
        v, v_var, course, course_std, speed, acc = tr
        w = np.array([b[1] for b in st.buf])
        f = np.array([b[2] for b in st.buf])
        if st.static or not self.p.nhc_enabled:  # no NHC: body x need not be the track
            sign = drive_direction(w, f, st.C_bn, speed, acc)
        else:  # a car levelled while moving: that tilt holds its acceleration (a / g)
            roll, pitch, sign = level_in_motion(w, f, speed, acc, st.b_g)
            st.C_bn = rpy_to_dcm(roll, pitch, dcm_to_rpy(st.C_bn)[2])
        if sign < 0:  # backing out: body = course + pi
            course = wrap(course + math.pi)
            LOG.info("initial heading: the IMU says reversing (course + 180 deg)")
        return self.finish(fix.stamp_ns, course, course_std, v, v_var)

    def on_velocity(self, vel: GnssVelocity) -> Start | None:
        """A GNSS velocity while initialising: motion evidence, and the heading when fast."""
        st = self.state
        st.last_vel = vel
        st.vel_hist.append(vel)
        while st.vel_hist and (vel.stamp_ns - st.vel_hist[0].stamp_ns) > 3 * _NS:
            st.vel_hist.pop(0)
        self._gnss_motion(gnss_moving(vel))
        if not st.levelled or st.last_fix is None or 0 not in vel.axes or 1 not in vel.axes:
            return None
        if abs(vel.stamp_ns - st.last_fix.stamp_ns) > self.p.fix_max_age_s * _NS:
            return None
        ve, vn = vel.v_enu_mps[0], vel.v_enu_mps[1]
        sp = math.hypot(ve, vn)
        sig = math.sqrt(max(vel.var[0], vel.var[1]))
        if sp < self.p.heading_min_speed_mps or sp < 5.0 * sig:
            return None
        yaw_std = max(math.radians(self.p.heading_init_std_deg), sig / sp)
        if not st.static:
            self._relevel_in_motion(vel, sp)
        v = vel.v_enu_mps.copy()
        var = np.full(3, self.p.vel_default_std_mps**2)
        var[vel.axes] = vel.var
        if 2 not in vel.axes:
            v[2] = 0.0
            var[2] = 1.0
        return self.finish(vel.stamp_ns, math.atan2(vn, ve), yaw_std, v, var)

    def _relevel_in_motion(self, vel: GnssVelocity, speed: float) -> None:
        """Level again at the heading time, removing the vehicle's own acceleration.

        While moving, the mean specific force is ``f_b = C^T (a^n - g^n)``; levelling on it
        alone tilts the platform by ``a / g`` (10 deg for a car merging at 1.7 m/s^2). For a
        vehicle moving forward, ``a_b ~ [d(speed)/dt, speed * yaw_rate, 0]``: the speed change
        over the IMU window comes from the GNSS velocities, the yaw rate from the gyros.
        Without an older GNSS velocity in the window only the centripetal term is removed.
        """
        st = self.state
        if len(st.buf) < 2:
            return
        t_lo = st.buf[0][0]
        a_long = 0.0
        if st.vel_hist:  # the GNSS velocity closest to the start of the IMU window
            v0 = min(st.vel_hist, key=lambda v: abs(v.stamp_ns / _NS - t_lo))
            dt = (vel.stamp_ns - v0.stamp_ns) / _NS
            if dt > 0.2 and abs(v0.stamp_ns / _NS - t_lo) < 0.5 * self.p.align_window_s:
                a_long = (speed - math.hypot(v0.v_enu_mps[0], v0.v_enu_mps[1])) / dt
        w = np.array([b[1] for b in st.buf])
        f = np.array([b[2] for b in st.buf]).mean(axis=0)
        yaw_rate = float(np.mean(w[:, 2] - st.b_g[2]))
        self._relevel(f - np.array([a_long, speed * yaw_rate, 0.0]), keep_yaw=True)

    def on_heading(self, stamp: int, yaw: float, std: float) -> Start | None:
        """A compass heading while initialising: the yaw, once levelled and with a fix."""
        st = self.state
        if not st.levelled or st.last_fix is None:
            return None
        if abs(stamp - st.last_fix.stamp_ns) > self.p.fix_max_age_s * _NS:
            return None
        vv = self.start_velocity(stamp, yaw, std)
        if vv is None:
            return None
        return self.finish(stamp, yaw, std, *vv)

    #: the acceleration a velocity's age is charged with at a compass start [m/s^2] (a car's
    #: ordinary pull-away; the plant's limit is 0.5)
    START_ACCEL_MPS2 = 1.0

    def start_velocity(self, stamp: int, yaw: float, yaw_std: float
                       ) -> tuple[np.ndarray, np.ndarray] | None:
        """The velocity (ENU) and its variances a compass start commits to at ``stamp``, or
        None to wait (module docstring, what the start may not assume): a GNSS velocity
        younger than ``fix_max_age_s`` (variance + (age x :attr:`START_ACCEL_MPS2`)^2), else a
        fresh odometer speed along ``yaw`` (its sigma, the scale prior and the heading sigma),
        else zero: +-0.05 m/s when the GNSS or the odometer confirmed the standstill, +-1 m/s
        after a moving levelling or after waiting ``static_wait_gnss_s`` for evidence."""
        st = self.state
        p = self.p
        v = np.zeros(3)
        lv = st.last_vel
        if lv is not None and abs(lv.stamp_ns - stamp) < p.fix_max_age_s * _NS:
            age = abs(stamp - lv.stamp_ns) / _NS
            var = np.full(3, 1.0)
            v[lv.axes] = lv.v_enu_mps[lv.axes]
            var[lv.axes] = lv.var + (age * self.START_ACCEL_MPS2) ** 2
            return v, var
        odo = self._odom_last()
        if odo is not None and 0 <= stamp - odo[0] <= p.odom_timeout_s * _NS:
            sp = float(odo[1])
            age = (stamp - odo[0]) / _NS
            v[:2] = sp * math.cos(yaw), sp * math.sin(yaw)
            h = (p.odom_std_mps**2 + (p.odom_scale_std * sp) ** 2 + (age * self.START_ACCEL_MPS2)
                 ** 2 + (sp * min(yaw_std, 1.0)) ** 2)
            return v, np.array([h, h, p.odom_std_mps**2 + p.nhc_vertical_std_mps**2])
        if st.static and self._still_confirmed(stamp):
            return v, np.full(3, 0.05**2)
        waited = st.levelled_t_s is not None and \
            stamp / _NS - st.levelled_t_s >= p.static_wait_gnss_s
        if st.static and not waited:
            return None  # an IMU-only "standstill": constant velocity looks the same
        return v, np.full(3, 1.0)

    # ------------------------------------------------------------------ the initial state
    def finish(self, stamp: int, yaw: float, yaw_std: float, v_enu, v_var) -> Start:
        """The initial state at ``stamp``: the levelled attitude turned to ``yaw``, the latest
        fix moved to ``stamp`` with the velocity ``v_enu`` (minus the lever arm), and the
        covariance from the sources (static: levelling from the accelerometer bias prior, gyro
        bias from the averaging time; moving: the in-motion priors)."""
        st = self.state
        p = self.p
        fix = st.last_fix
        if st.static:
            self._static_gyro_bias()  # with this fix's latitude
        C = st.C_bn
        C = rpy_to_dcm(0.0, 0.0, yaw - math.atan2(C[1, 0], C[0, 0])) @ C
        # position: latest fix moved to the init time with the GNSS velocity, minus lever arm
        nav = NavState(math.radians(fix.lat_deg), math.radians(fix.lon_deg), fix.alt_m,
                       np.asarray(v_enu, dtype=float).copy(), C, np.zeros(3), st.b_g.copy())
        dx = np.zeros(N_STATES)
        dx[POS] = nav.v_enu_mps * ((stamp - fix.stamp_ns) / _NS) - C @ self.lever_b
        nav.inject(dx)
        P0 = np.zeros((N_STATES, N_STATES))
        P0[POS, POS] = fix.cov_enu_m2
        P0[VEL, VEL] = np.diag(v_var)
        if st.static:
            lvl = max(p.accel_bias_init_std / earth.G0_MPS2, math.radians(0.05))
            T = max(st.static_t1_s - st.static_t0_s, 1e-3)
            bg_var = self.noise.gyro**2 / T + (earth.OMEGA_E_RADPS * math.cos(
                nav.lat_rad))**2 + p.gyro_bias_std**2 * min(1.0, 2.0 * T / p.gyro_bias_tau_s)
        else:
            lvl = math.radians(p.level_init_std_deg)
            bg_var = p.gyro_bias_init_std**2
        P0[6, 6] = P0[7, 7] = lvl * lvl
        P0[8, 8] = yaw_std * yaw_std
        P0[BA, BA] = np.eye(3) * p.accel_bias_init_std**2
        P0[BG, BG] = np.eye(3) * bg_var
        r, pch, yw = dcm_to_rpy(C)
        LOG.info("initialised: roll %.2f pitch %.2f yaw %.2f deg (+-%.1f), %s alignment",
                 math.degrees(r), math.degrees(pch), math.degrees(yw), math.degrees(yaw_std),
                 "static" if st.static else "in-motion")
        return Start(stamp, nav, P0, fix)


__all__ = ["SelfInitialiser", "Start", "gnss_moving"]
