"""Standstill detection and the zero-velocity constraints of the fusion core (module
docstring of :mod:`.fusion`, 'Constraints'). No rclpy.

:class:`StandstillDetector` keeps the last ``zupt_window_s`` of raw IMU samples and, at
``zupt_rate_hz``, decides standstill (:meth:`StandstillDetector.test`: chi-square tests with
thresholds from the noise densities; or the fix track confirming a vibrating standstill),
vetoed by the filter's speed, a fresh odometer speed and non-zero wheel commands
(:class:`WheelCommands`), and ended by the pull-away test. At a standstill it applies a
zero-velocity update, a zero-angular-rate update (gyro bias) and the heading hold
(:mod:`.measurements`: ``zupt_model``, ``zaru_model``, ``heading_hold_model``) through the
:class:`~.navfilter.NavFilter`.
"""
from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Callable

import numpy as np

from . import earth
from . import measurements as meas
from .alignment import FixTrack
from .eskf import chi2_gate
from . import jit as _jit
from .imu_noise import ImuNoise
from .ins import ATT, BG
from .jit import kernel
from .measurements import hph3, mahalanobis3
from .navfilter import NavFilter
from .params import FusionParams
from .types import Counters, Standstill

from mwcv_msgs_py.units import NS_PER_S as _NS


_add = np.add.reduce  # what ndarray.sum and .mean reduce with


def _window_scatter_numba(W: np.ndarray, F: np.ndarray, va: float, vg: float) -> tuple:
    """:func:`window_scatter` as numba compiles it: numpy's summation orders written out (its
    axis-0 reduction of a C-ordered (N, 3) array adds the rows in turn; its 1-D reduction is a
    pairwise sum: blocks of at most 128 summed in 8 interleaved partial sums, halves split at
    a multiple of 8), so the sums are numpy's bit for bit (test_fusion_jit.py)."""
    n = W.shape[0]
    fm = np.empty(3)
    wm = np.empty(3)
    for j in range(3):
        sf, sw = F[0, j], W[0, j]
        for i in range(1, n):
            sf += F[i, j]
            sw += W[i, j]
        fm[j], wm[j] = sf / n, sw / n
    t = np.empty(2)
    for q in range(2):
        X = F if q == 0 else W
        m = wm if q == 1 else fm
        d = np.empty(3 * n)
        for i in range(n):
            for j in range(3):
                e = X[i, j] - m[j]
                d[3 * i + j] = e * e
        # numpy's pairwise_sum of d, without recursion: (start, length, stage) tasks
        tasks = [(0, 3 * n, 0)]
        vals = [0.0]
        vals.pop()
        while len(tasks) > 0:
            lo, k, stage = tasks.pop()
            if k <= 128:
                if k < 8:
                    r = 0.0
                    for i in range(lo, lo + k):
                        r += d[i]
                else:
                    r0, r1, r2, r3 = d[lo], d[lo + 1], d[lo + 2], d[lo + 3]
                    r4, r5, r6, r7 = d[lo + 4], d[lo + 5], d[lo + 6], d[lo + 7]
                    i = 8
                    while i < k - k % 8:
                        r0 += d[lo + i]
                        r1 += d[lo + i + 1]
                        r2 += d[lo + i + 2]
                        r3 += d[lo + i + 3]
                        r4 += d[lo + i + 4]
                        r5 += d[lo + i + 5]
                        r6 += d[lo + i + 6]
                        r7 += d[lo + i + 7]
                        i += 8
                    r = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
                    while i < k:
                        r += d[lo + i]
                        i += 1
                vals.append(r)
            elif stage == 0:
                k2 = k // 2
                k2 -= k2 % 8
                tasks.append((lo, k, 1))
                tasks.append((lo + k2, k - k2, 0))
                tasks.append((lo, k2, 0))
            else:
                b = vals.pop()
                a = vals.pop()
                vals.append(a + b)
        t[q] = vals[0]
    return fm, wm, t[0] / va + t[1] / vg


@kernel(twin=_window_scatter_numba)
def window_scatter(W: np.ndarray, F: np.ndarray, va: float, vg: float) -> tuple:
    """The window means of the rates ``W`` and specific forces ``F`` (N, 3) and the scatter
    statistic ``sum |f_i - f_mean|^2 / va + sum |w_i - w_mean|^2 / vg`` of the standstill
    detector's test 1 (a primitive of :func:`standstill_tests`, :mod:`.jit`: numpy's own
    reductions here, ndarray.mean's and .sum's without their Python wrappers, issue 18; the
    same orders written out for numba, :func:`_window_scatter_numba`)."""
    n = len(W)
    fm = _add(F, axis=0) / n
    wm = _add(W, axis=0) / n
    t_var = float(_add(((F - fm) ** 2).ravel()) / va + _add(((W - wm) ** 2).ravel()) / vg)
    return fm.tolist(), wm.tolist(), t_var  # (floats: the tests' arithmetic on Python floats)


@kernel(calls=(window_scatter, hph3, mahalanobis3))
def standstill_tests(W: np.ndarray, F: np.ndarray, va: float, vg: float, g_var: float,
                     full: bool, C, gam: float, wy: float, wz: float, Pb, ba, bg) -> tuple:
    """The three statistics of :meth:`StandstillDetector.test` (a kernel, :mod:`.jit`; issue 18,
    fifth pass): ``(t_var, t_f, t_w)``, the last two NaN when ``full`` is False and the scatter
    test failed. ``C``: ``C_b^n``; ``gam``: normal gravity; ``(0, wy, wz)``: the Earth rate in
    ENU; ``Pb``: the attitude, accelerometer-bias and gyro-bias block (9x9) of ``P``; ``ba``,
    ``bg``: the biases; as nested lists of floats for the Python form, arrays compiled.

    Tests 2 and 3 on floats (issue 18, third pass: numpy's calls on 3x3 and 3x6 arrays were ~5x
    the arithmetic; :func:`~.measurements.hph3` and :func:`~.measurements.mahalanobis3`, the
    same terms as ``H P H^T + d I`` with ``H = [H_att | I]`` on the attitude and one bias
    block, to rounding)."""
    n = W.shape[0]
    fm, wm, t_var = window_scatter(W, F, va, vg)
    if not full and not t_var < g_var:
        return t_var, math.nan, math.nan
    Paa = [row[0:3] for row in Pb[0:3]]
    # accelerometer: r = f_mean - b_a - C^T (0, 0, gamma); H_att = C^T [g_up x] (C^T v = sum_k
    # C[k] v_k)
    Ha = [[gam * C[1][i], -gam * C[0][i], 0.0] for i in range(3)]
    t_f = mahalanobis3(
        (fm[0] - ba[0] - gam * C[2][0], fm[1] - ba[1] - gam * C[2][1],
         fm[2] - ba[2] - gam * C[2][2]),
        hph3(Ha, Paa, [row[3:6] for row in Pb[0:3]], [row[3:6] for row in Pb[3:6]],
                  va / n))
    # gyro: r = w_mean - b_g - C^T omega_ie^n; H_att = C^T [omega_ie^n x]
    Ha = [[C[1][i] * wz - C[2][i] * wy, -C[0][i] * wz, C[0][i] * wy] for i in range(3)]
    t_w = mahalanobis3(
        (wm[0] - bg[0] - (C[1][0] * wy + C[2][0] * wz),
         wm[1] - bg[1] - (C[1][1] * wy + C[2][1] * wz),
         wm[2] - bg[2] - (C[1][2] * wy + C[2][2] * wz)),
        hph3(Ha, Paa, [row[6:9] for row in Pb[0:3]], [row[6:9] for row in Pb[6:9]],
                  vg / n))
    return t_var, t_f, t_w


class WheelCommands:
    """The vehicle's wheel commands (``/wheel_cmd``), looked up by stamp (not queued: they
    update no state, so they may arrive in any order relative to the IMU)."""

    def __init__(self, deadband: float, timeout_s: float) -> None:
        self.deadband = deadband
        self.timeout_ns = timeout_s * _NS
        self._cmds: list = []  # (stamp_ns, moving), sorted

    def push(self, stamp_ns: int, c: np.ndarray) -> None:
        item = (int(stamp_ns), bool(np.max(np.abs(c)) > self.deadband))
        if not self._cmds or item[0] >= self._cmds[-1][0]:
            self._cmds.append(item)
        else:
            bisect.insort(self._cmds, item)
        if len(self._cmds) > 256:
            del self._cmds[:128]

    def moving(self, stamp: int) -> bool | None:
        """The latest command at ``stamp`` says moving (True) / zero (False); None when there
        is none younger than ``zupt_cmd_timeout_s``."""
        k = bisect.bisect_right(self._cmds, (stamp, True)) - 1
        if k < 0 or stamp - self._cmds[k][0] > self.timeout_ns:
            return None
        return self._cmds[k][1]


class StandstillDetector:
    """The standstill detector and its ZUPT / ZARU / heading-hold updates.

    ``odom_motion(stamp)`` and ``commanded_motion(stamp)``: what a fresh odometer speed and
    the wheel commands say (None: nothing fresh).
    """

    def __init__(self, params: FusionParams, nf: NavFilter, noise: ImuNoise, track: FixTrack,
                 counters: Counters, odom_motion: Callable, commanded_motion: Callable) -> None:
        self.p = params
        self.nf = nf
        self.noise = noise
        self.track = track
        self.counters = counters
        self._odom_motion = odom_motion
        self._commanded_motion = commanded_motion
        self._tests = _jit.pick(standstill_tests, nf.jit)
        self.window: deque = deque()  # (t_ns, w_b, f_b) of the last zupt_window_s
        # the window's rates and specific forces also as rows of two buffers, the newest at
        # _k - 1 (issue 18, fourth pass: the two (N, 3) arrays of every 10 Hz test are views of
        # them instead of np.array of N small arrays, ~50 us a test; the same numbers)
        self._buf_w = np.empty((256, 3))
        self._buf_f = np.empty((256, 3))
        self._k = 0
        self.active = False  # the last test applied a ZUPT
        self.last: Standstill | None = None
        self.dt_imu_s = 0.01
        self._w_sum = [0.0, 0.0, 0.0]  # raw gyro sum / count since the last rate update
        self._n = 0
        self._next_ns: int | None = None
        self._motion_win_ns = -(1 << 62)  # end of the last window of observe_motion
        self._noise_win_ns = -(1 << 62)  # end of the last window the noise was estimated on
        self._hold_yaw: tuple[float, float] | None = None  # (yaw, var) when the stop began
        self._stop_f: list | None = None  # [sum, count, vetoes] of the raw specific force

    def reset(self) -> None:
        """The filter was dropped: no stop in progress."""
        self.active = False
        self._hold_yaw = None
        self._stop_f = None
        self.window.clear()

    def end_hold(self) -> None:
        """A recovery re-set the yaw: a heading hold in progress starts again."""
        self._hold_yaw = None

    def _gate(self, dof: int) -> float:
        return chi2_gate(self.p.gate_probability, dof)

    def step(self, stamp: int, w_b, f_b, dt_imu_s: float, w_list=None) -> None:
        """After an IMU step: add the sample, test at ``zupt_rate_hz`` (``w_list``: ``w_b`` as
        3 floats, when the caller has them)."""
        p = self.p
        self.dt_imu_s = dt_imu_s
        win = self.window
        win.append((stamp, w_b, f_b))
        span_ns = int(p.zupt_window_s * _NS)
        while stamp - win[0][0] > span_ns:
            win.popleft()
        k, m = self._k, len(win)
        if k >= self._buf_w.shape[0]:  # full: the window's older rows to the front
            if 2 * m > self._buf_w.shape[0]:  # a window longer than half the buffer: grow
                self._buf_w = np.concatenate((self._buf_w, np.empty_like(self._buf_w)))
                self._buf_f = np.concatenate((self._buf_f, np.empty_like(self._buf_f)))
            self._buf_w[:m - 1] = self._buf_w[k - m + 1:k].copy()
            self._buf_f[:m - 1] = self._buf_f[k - m + 1:k].copy()
            k = m - 1
        self._buf_w[k] = w_b
        self._buf_f[k] = f_b
        self._k = k + 1
        a, b, c = w_b.tolist() if w_list is None else w_list  # (add_rate written out)
        s = self._w_sum
        s[0] += a
        s[1] += b
        s[2] += c
        self._n += 1
        if self._next_ns is None or stamp >= self._next_ns:
            self._next_ns = stamp + int(_NS / p.zupt_rate_hz)
            self._test_and_update(stamp)

    def test(self, w_b: np.ndarray, f_b: np.ndarray, full: bool = True) -> Standstill:
        """IMU-only standstill detector on a window of raw samples (N, 3) in ``base_link``.

        Three chi-square tests, each passed by a vehicle at rest with probability
        ``zupt_detect_probability``, all from the noise densities (per-sample variance
        ``(k d)^2 / dt`` with ``k = zupt_noise_scale``, ``d`` the density, ``dt`` the IMU
        interval) and the filter's own uncertainty:

        1. scatter: ``sum |f_i - f_mean|^2 / s_a^2 + sum |w_i - w_mean|^2 / s_g^2`` with
           ``6 (N - 1)`` degrees of freedom (the variance test of Skog et al. 2010's GLRT):
           vibration, steps, manoeuvres;
        2. mean specific force against gravity seen in the estimated attitude,
           ``r = f_mean - b_a - C^T [0, 0, gamma]``, ``S = H_f P H_f^T + s_a^2 / N``
           (``H_f``: ``C^T [g x]`` on the attitude, ``I`` on the accelerometer bias), 3 dof:
           a steady acceleration or braking, which the scatter test cannot see;
        3. mean rate against bias plus Earth rate, ``r = w_mean - b_g - C^T omega_ie^n``,
           ``S = P_bg + s_g^2 / N``, 3 dof: a steady slow turn.

        A vehicle moving at constant velocity in a straight line is indistinguishable from one
        at rest for any IMU test: that case is left to the speed guard (``zupt_max_speed_mps``),
        the ZUPT's own innovation gate and the wheel commands (:class:`WheelCommands`).

        ``full=False`` (the 10 Hz detector in :meth:`step`): when the scatter test fails, tests
        2 and 3 are not evaluated (``t_accel``/``t_gyro`` NaN): the verdict is the same, and
        while driving the scatter test fails nearly always (issue 18: the two Mahalanobis
        tests with their 15-wide ``H P H^T`` were most of the detector's cost there).
        """
        p = self.p
        nav = self.nf.nav
        P = self.nf.kf.P
        n = len(w_b)
        k2 = p.zupt_noise_scale**2
        ng, na = self.noise.scatter
        va = k2 * na**2 / self.dt_imu_s
        vg = k2 * ng**2 / self.dt_imu_s
        prob = p.zupt_detect_probability
        g_var, g3 = chi2_gate(prob, 6 * (n - 1)), chi2_gate(prob, 3)
        gam = earth.normal_gravity(nav.lat_rad, nav.h_m)
        we = earth.OMEGA_E_RADPS
        wy, wz = we * math.cos(nav.lat_rad), we * math.sin(nav.lat_rad)  # omega_ie^n = (0, wy, wz)
        Pb = P[ATT.start:BG.stop, ATT.start:BG.stop]  # attitude, accel bias, gyro bias
        if self._tests is standstill_tests:  # the Python form reads nested lists of floats
            C, Pb, ba, bg = nav.C_bn.tolist(), Pb.tolist(), nav.b_a_mps2.tolist(), \
                nav.b_g_radps.tolist()
        else:  # the compiled one arrays
            C, ba, bg = nav.C_bn, nav.b_a_mps2, nav.b_g_radps
        t_var, t_f, t_w = self._tests(w_b, f_b, va, vg, g_var, full, C, gam, wy, wz, Pb, ba, bg)
        return Standstill(t_var < g_var and t_f < g3 and t_w < g3, t_var, g_var, t_f, g3, t_w,
                          g3, n)

    def _test_and_update(self, stamp: int) -> None:
        """Detector at ``zupt_rate_hz``; at a standstill: ZUPT, ZARU and the heading hold."""
        p = self.p
        nf = self.nf
        nav = nf.nav
        n_new, w_new = self._n, np.array(self._w_sum) / max(self._n, 1)
        self._n, self._w_sum = 0, [0.0, 0.0, 0.0]
        win = self.window
        still = False
        end_stop = True  # a "moving" verdict ends the stop, unless the pull-away test said it
        if len(win) >= 5 and win[-1][0] - win[0][0] >= 0.8 * p.zupt_window_s * _NS:
            n_win = len(win)
            W = self._buf_w[self._k - n_win:self._k]  # = np.array([x[1] for x in win])
            Fw = self._buf_f[self._k - n_win:self._k]
            st = self.test(W, Fw, full=False)
            self.last = st
            if win[-1][0] - self._motion_win_ns >= p.zupt_window_s * _NS:
                self._motion_win_ns = win[-1][0]  # disjoint windows: the in-motion noise
                self.noise.observe_motion(W, Fw, self.dt_imu_s)
            still = st.imu_still or self._gnss_confirms_still(stamp, W, Fw)
            odo = self._odom_motion(stamp)  # a fresh odometer speed replaces the speed guard
            fast = math.hypot(nav.v_enu_mps[0], nav.v_enu_mps[1]) > p.zupt_max_speed_mps
            if still and ((fast if odo is None else odo) or self._commanded_motion(stamp)):
                self.counters.standstill_vetoed += 1
                still = False
            if still and not self._stop_unchanged(Fw, n_new):
                self.counters.pull_away += 1
                still = end_stop = False
        if still:  # zero velocity (at rest every point of the body has v = 0: no lever arm)
            r = nf.update(*meas.zupt_model(nav, nf.kf.n, p.zupt_std_mps), self._gate(3))
            still = r.accepted
            if still and win[-1][0] - self._noise_win_ns >= p.zupt_window_s * _NS:
                self._noise_win_ns = win[-1][0]  # disjoint windows: the in-situ noise
                self.noise.observe_standstill(W, Fw, self.dt_imu_s)
            self.counters.zupt += int(r.accepted)
            self.counters.zupt_rejected += int(not r.accepted)
        self.active = still
        if not still:
            self._hold_yaw = None
            if end_stop:
                self._stop_f = None
            return
        nav = nf.nav
        if n_new > 0:  # zero angular rate, on the samples since the last test (white noise)
            var = (p.zupt_noise_scale * self.noise.scatter[0])**2 / (n_new * self.dt_imu_s) \
                + p.zupt_rate_std_radps**2
            r = nf.update(*meas.zaru_model(nav, nf.kf.n, w_new, var), self._gate(3))
            self.counters.zaru += int(r.accepted)
        if p.zupt_heading_hold:
            self._heading_hold()

    def _gnss_confirms_still(self, stamp: int, W: np.ndarray, Fw: np.ndarray) -> bool:
        """A standstill the IMU's scatter test cannot see (engine vibration above the noise it
        knows): the fix track says standing (fresh fixes over 2 s within their noise,
        :meth:`~.alignment.FixTrack.motion`) and the vibration-proof window means agree (no
        steady rotation, ``static_gyro_mean_radps``; specific force within
        ``static_gravity_tol_mps2`` of gravity), as in the self-initialisation.

        Without it a moving start never had a ZUPT under vibration: the in-situ noise is only
        estimated at detected standstills, so every stop failed the scatter test (drive 604301:
        no ZUPT/ZARU at a 5 s stop, gyro bias errors of 0.002 rad/s left, 8.8 m in a 10 s
        outage). Once one stop is confirmed the noise estimate lets the IMU test see the next
        ones alone, in outages too."""
        fx = self.track.fixes
        if not fx or stamp - fx[-1][0] > 1.5 * _NS or self.track.motion() is not True:
            return False
        wm = W.mean(axis=0) - self.nf.nav.b_g_radps
        fm = Fw.mean(axis=0)
        p = self.p
        return bool(math.sqrt(float(wm @ wm)) < p.static_gyro_mean_radps
                    and abs(math.sqrt(float(fm @ fm)) - earth.G0_MPS2)
                    < p.static_gravity_tol_mps2)

    def _stop_unchanged(self, Fw: np.ndarray, n_new: int) -> bool:
        """The pull-away test: False when the mean raw specific force of the last 0.2 s left
        the mean of this stop so far (``Fw``: the detector's window, newest last).

        The detector's own tests cannot see a car starting to move while the ZUPT is on: the
        ZUPT holds the velocity at zero, so the filter explains the new forward specific force
        ``a`` as a pitch error ``a / g`` and its attitude follows it (test 2 is relative to the
        estimated attitude), and the speed guard stays shut. Seen on fresh 10-minute drives:
        the pitch jumped by 1.2 deg when pulling away, 10 m along track in the next 10 s of an
        outage. The raw specific force of a standing car is constant (vibration averages out
        over 0.2 s: five periods of a 27 Hz engine; the 6-sigma tolerance is from the window's
        own scatter: 5 sigma per axis), and pulling away at 0.3 m/s^2 changes it at once. The
        reference is the running mean over the stop (the samples of every passed test), so it
        needs no window of its own; a new stop (the IMU or the speed guard said moving) starts
        a new mean."""
        k = min(len(Fw), max(5, int(round(0.2 / max(self.dt_imu_s, 1e-4)))))
        if self._stop_f is None:
            self._stop_f = [Fw.sum(axis=0), len(Fw), 0]
            return True
        s, n, vetoes = self._stop_f
        d = Fw[-k:].mean(axis=0) - s / n
        sd = np.maximum(np.std(Fw, axis=0), 1e-3)
        if float(np.max(np.abs(d) / sd)) * math.sqrt(k) > 5.0 and float(d @ d) > 0.02**2:
            # moving: the reference stays (a slow pull-away fails again at the next test)
            # unless the IMU has stood still for 2 s more: a stop whose first window held
            # the end of the braking (a car pulling away at 0.3 m/s^2 passes the 0.5 m/s
            # speed guard by then)
            vetoes += 1
            self._stop_f = [s, n, vetoes] if vetoes < 2.0 * self.p.zupt_rate_hz else None
            return False
        m = min(max(n_new, 0), len(Fw))
        self._stop_f = [s + Fw[-m:].sum(axis=0), n + m, 0] if m else [s, n, 0]
        return True

    def _heading_hold(self) -> None:
        """While still the yaw cannot change: hold its variance at the value it had when the
        stop began (:func:`~.measurements.heading_hold_model`)."""
        nf = self.nf
        if self._hold_yaw is None:
            yaw, h = meas.yaw_jacobian(nf.nav.C_bn)
            self._hold_yaw = (yaw, float(h @ nf.kf.P[ATT, ATT] @ h))
            return
        row = meas.heading_hold_model(nf.nav, nf.kf.n, *self._hold_yaw, nf.kf.P[ATT, ATT])
        if row is not None:
            r = nf.update(*row)
            self.counters.heading_hold += int(r.accepted)


__all__ = ["StandstillDetector", "WheelCommands"]
