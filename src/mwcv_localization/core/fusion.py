"""Loosely coupled GPS/INS fusion (thesis ch.6, first mode): the core the ROS node calls.

Usage, robot_localization style (style guide, Applied 2)::

    fusion = LooseFusion(load_params("fusion.yaml"))
    # callbacks only convert and push (stamps in int ns, sensor time):
    fusion.push_imu(stamp_ns, omega_imu_radps, accel_imu_mps2)
    fusion.push_fix(stamp_ns, lat_deg, lon_deg, alt_m, cov_enu_m2, status)
    fusion.push_velocity(stamp_ns, v_enu_mps, cov_enu_m2)
    fusion.push_speed(stamp_ns, forward_speed_mps, variance)  # wheel odometer, optional
    # a timer drains the time-ordered queue and publishes what comes out:
    for item in fusion.process_until(now_ns):
        ...  # FusionOutput at output_rate_hz, FusionStatus at status_rate_hz

Design decisions (documented here, where they are made):

* **Queue and late data.** Measurements wait in a heap ordered by (stamp, kind, arrival).
  ``process_until(t)`` processes those stamped ``<= t - latency_window_s``, so data that
  arrives up to ``latency_window_s`` late (GNSS latency, interleaved IMU/GNSS callbacks) is
  still used in time order. Anything older than what was already processed is **rejected and
  counted** (``late``), not replayed: no state history is kept. Outputs are stamped with the
  filter time they are valid at (``now - latency_window_s``), never extrapolated.
* **IMU integration.** The mean rate over an interval is the mean of its two end samples
  (trapezoid). A measurement between two IMU samples is applied after integrating up to its
  stamp with the last sample held. Duplicated stamps are dropped (counted); long gaps are
  counted and integrated in sub-steps; non-finite samples are dropped (counted).
* **Covariance rate.** The mechanisation runs at the IMU rate; the covariance is propagated
  every ``cov_period_s`` (and right before every update) with ``F`` built from the mean
  specific force and attitude over the period (the same as accumulating ``Phi`` to first
  order, at a fraction of the cost): ``Phi = I + F T + (F T)^2 / 2`` and the matching ``Qd``
  (:func:`~.ins.discretize`).
* **Self-initialisation.** (1) the first ``align_window_s`` of IMU data levels the platform
  (roll, pitch from the mean specific force) and, if the IMU was static, estimates the gyro
  bias; while it stays static both keep being refined. (2) The attitude is then propagated by
  the gyros with an arbitrary yaw until a heading is available: the GNSS course once the speed
  exceeds ``heading_min_speed_mps`` (from ``/gps/vel``, else from two fixes at least
  ``heading_min_baseline_m`` apart) or a compass heading. The yaw is then rotated so the body
  x axis points along that heading (a vehicle moving forward), position comes from the latest
  fix (minus the lever arm), velocity from GNSS, and the covariance from the sources'
  uncertainties. No initial state is typed in by hand.
* **Room for the follow-up.** The error state is the 15-state layout of :mod:`.ins` (index
  slices POS, VEL, ATT, BA, BG); :class:`~.eskf.ErrorStateKF` has no fixed dimension and every
  measurement goes through ``update(y, H, R)`` (:meth:`LooseFusion.update` for new kinds:
  pseudoranges with clock offset/drift appended as states 15, 16; the zero-velocity and
  non-holonomic constraints use it too). H matrices are built with the
  filter's own dimension, so appended states only need their F/Q blocks.
* **Gating.** Every GNSS update is gated on its NIS at the ``gate_probability`` chi-square
  quantile. After ``gate_max_consecutive`` rejected fixes in a row the filter re-anchors its
  position (and velocity, when GNSS velocity is available) to GNSS with the measurement's
  covariance, so it cannot lock itself out after a long outage or a bad initialisation.
* **Constraints (ground vehicle; not in the thesis, on by default).** After every IMU step:
  (1) the standstill detector (:meth:`LooseFusion.standstill_test`, chi-square tests on a
  ``zupt_window_s`` IMU window with thresholds from the noise densities, vetoed by the
  filter's speed and by non-zero wheel commands, :meth:`LooseFusion.push_wheel_cmd`) at
  ``zupt_rate_hz``; at a standstill a zero-velocity update, a zero-angular-rate update
  (gyro bias) and the heading hold (:meth:`LooseFusion._heading_hold`). (2) Otherwise, above
  ``nhc_min_speed_mps``, the non-holonomic constraint at ``nhc_rate_hz``: zero lateral
  velocity of ``nhc_point_m`` (optimal update, or with ``nhc_lateral_consider_along_track``
  a consider update) and zero vertical velocity (a consider update that cannot move the
  along-track channel, :meth:`LooseFusion.consider_update`). All go
  through the same error-state update; ``zupt_active`` / ``nhc_active`` in the status say
  which applied last. ``base_link`` is the vehicle frame (``imu_mounting_rpy_deg``); its
  origin is the IMU.
* **Odometer (forward speed; not in the thesis).** :meth:`LooseFusion.push_speed` queues the
  forward speed of ``odom_point_m`` (``vehicle/speed``); at most ``odom_rate_hz`` samples per
  second update the filter (:meth:`LooseFusion._on_odom`, model in
  :meth:`LooseFusion.odom_measurement`: ``z = (1 + s) [C^T v + omega_eb x l]_x``), gated like
  the GNSS updates. The scale error ``s`` is a **state** (decision): a tyre's effective radius
  is known to ~2 % (``odom_scale_std``) and a constant scale error integrates into
  ``s x distance`` along track, so it must be estimated while GNSS is available, not just added
  to the noise. In mode ``loose`` it is appended as state 15 on the first odometer update
  (no speed source: the filter stays the 15-state one); in the raw modes (states 15-16 are the
  receiver clock, :mod:`.tight`) ``(odom_scale_std v)^2`` is added to the noise instead.
  Only the forward row depends on the mounting to second order (a mounting error ``e`` scales
  the speed by ``cos e``). A stale source is harmless: samples are used at their own stamp
  (older than the filter time: dropped as late), and the standstill detector only trusts a
  speed younger than ``odom_timeout_s``: at or below ``odom_still_mps`` it replaces the
  filter-speed guard (after an outage the INS speed may have drifted), above it vetoes a
  standstill.
"""
from __future__ import annotations

import bisect
import heapq
import logging
import math
from collections import deque
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from . import earth
from .alignment import FixTrack, drive_direction, level_in_motion, level_rp, wrap
from .divergence import DivergenceMonitor
from .eskf import ErrorStateKF, NonFiniteError, chi2_gate
from .imu_noise import ImuNoise, SpikeScreen
from . import measurements as meas
from .ins import (ATT, BA, BG, N_STATES, POS, VEL, NavState, discretize, error_dynamics,
                  mechanize, process_noise, reorthonormalize)
from .params import FusionParams
from .rotation import dcm_to_quat, dcm_to_rpy, exp_so3, rpy_to_dcm, skew

LOG = logging.getLogger("mwcv_localization.fusion")

from mwcv_msgs_py.units import NS_PER_S as _NS
_KIND_IMU, _KIND_HEADING, _KIND_VEL, _KIND_FIX = 0, 1, 2, 3
_KIND_ODOM = 5  # forward speed; after tight.py's _KIND_RAW = 4 (IMU first at equal stamps)


def _mahalanobis(r: np.ndarray, S: np.ndarray) -> float:
    """``r^T S^-1 r`` (inf when ``S`` is not positive definite)."""
    try:
        w = np.linalg.solve(np.linalg.cholesky(S), r)
    except np.linalg.LinAlgError:
        return math.inf
    return float(w @ w)


class Mode(IntEnum):
    """Same values as the MODE_* constants of mwcv_msgs/msg/LocalizationStatus."""

    INITIALIZING = 0
    LOOSE = 1
    TIGHT = 2  # reserved for the tightly coupled follow-up
    DEAD_RECKONING = 3


@dataclass
class GnssFix:
    stamp_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    cov_enu_m2: np.ndarray  # 3x3, already defaulted/floored
    satellites: int = 0


@dataclass
class GnssVelocity:
    stamp_ns: int
    v_enu_mps: np.ndarray  # (3,)
    axes: np.ndarray  # indices of measured axes
    var: np.ndarray  # variances of the measured axes


@dataclass
class OdometerSpeed:
    stamp_ns: int
    speed_mps: float  # forward speed of odom_point_m (signed: negative when reversing)
    var: float  # variance [m^2/s^2], already defaulted/floored


@dataclass
class FusionOutput:
    """Fused state at ``stamp_ns`` (what /odometry/filtered and /gps/filtered carry)."""

    stamp_ns: int
    position_map_m: np.ndarray  # base_link in map (ENU at the datum)
    orientation_map_xyzw: tuple[float, float, float, float]
    velocity_map_mps: np.ndarray  # over ground, map axes
    velocity_body_mps: np.ndarray  # base_link axes (Odometry twist is in the child frame)
    angular_velocity_body_radps: np.ndarray  # omega_nb^b, bias- and Earth-rate-corrected
    pose_covariance: np.ndarray  # 6x6: x y z (map) then rotation about map X Y Z
    twist_covariance: np.ndarray  # 6x6: linear then angular, base_link axes
    lat_deg: float
    lon_deg: float
    alt_m: float
    position_covariance_enu_m2: np.ndarray  # 3x3, local ENU
    mode: Mode


@dataclass
class FusionStatus:
    """What mwcv_msgs/msg/LocalizationStatus carries."""

    stamp_ns: int
    mode: Mode
    satellites_visible: int
    satellites_used: int
    time_since_gnss_s: float
    nis: float
    nis_dof: int
    updates_accepted: int
    updates_rejected: int
    horizontal_std_m: float
    yaw_std_rad: float
    covariance_ok: bool
    zupt_active: bool
    nhc_active: bool
    message: str
    odom_active: bool = False  # an odometer update was accepted within odom_timeout_s


@dataclass
class Standstill:
    """One evaluation of the standstill detector (:meth:`LooseFusion.standstill_test`).

    Each ``t_*`` is a chi-square statistic, each ``gate_*`` its threshold at
    ``zupt_detect_probability``; ``imu_still`` is all three below their gates.
    """

    imu_still: bool
    t_var: float  # scatter of gyro and accelerometer samples about their window means
    gate_var: float
    t_accel: float  # mean specific force vs gravity in the estimated attitude (+ a_b bias)
    gate_accel: float
    t_gyro: float  # mean rate vs gyro bias + Earth rate
    gate_gyro: float
    n: int  # samples in the window


@dataclass
class Counters:
    """Everything unusual the core saw, for the status message and the tests."""

    imu: int = 0
    imu_duplicate: int = 0
    imu_invalid: int = 0
    imu_gap: int = 0
    late: int = 0
    fix: int = 0
    fix_no_fix: int = 0
    fix_invalid: int = 0
    fix_accepted: int = 0
    fix_rejected: int = 0
    vel: int = 0
    vel_invalid: int = 0
    vel_accepted: int = 0
    vel_rejected: int = 0
    reanchor: int = 0
    cov_repair: int = 0
    zupt: int = 0  # accepted zero-velocity updates
    zupt_rejected: int = 0
    zaru: int = 0  # accepted zero-angular-rate updates
    heading_hold: int = 0
    standstill_vetoed: int = 0  # IMU looked still but speed or wheel commands said moving
    pull_away: int = 0  # standstill ended by the raw specific force leaving its stop mean
    nhc: int = 0
    nhc_rejected: int = 0
    nhc_vertical: int = 0  # accepted vertical NHC rows
    nhc_vertical_rejected: int = 0
    odom_speeds: int = 0  # forward-speed samples received
    odom_invalid: int = 0
    odom: int = 0  # accepted forward-speed updates
    odom_rejected: int = 0
    nis_fix_sum: float = 0.0
    nis_fix_dof_sum: int = 0
    recoveries: int = 0  # re-initialisations of attitude, velocity, biases from the GNSS track
    imu_rejected: int = 0  # IMU spikes replaced by the last accepted sample
    filter_reset: int = 0  # non-finite covariance/state: the filter started again

    def summary(self) -> str:
        keys = ("imu_duplicate", "imu_invalid", "imu_rejected", "imu_gap", "late", "fix_no_fix",
                "fix_invalid", "fix_rejected", "vel_invalid", "vel_rejected", "reanchor",
                "recoveries", "filter_reset", "cov_repair", "odom_invalid", "odom_rejected")
        parts = [f"{k}={getattr(self, k)}" for k in keys if getattr(self, k)]
        return ", ".join(parts) if parts else "ok"


@dataclass
class _Init:
    """Self-initialisation bookkeeping (module docstring, 'Self-initialisation')."""

    buf: list = field(default_factory=list)  # (t_s, w_b, f_b) of the alignment window
    levelled: bool = False
    C_bn: np.ndarray | None = None
    b_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    static: bool = False  # the platform was static at levelling (gyro bias estimated)
    still: bool = False  # ... and has not moved since (bias and levelling still refined)
    gnss_still_seen: bool = False  # a GNSS velocity confirmed the standstill
    up_b: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))  # while static
    static_n: int = 0
    static_w_sum: np.ndarray = field(default_factory=lambda: np.zeros(3))
    static_t0_s: float = 0.0
    static_t1_s: float = 0.0
    last_fix: GnssFix | None = None
    base_fix: GnssFix | None = None  # start of the fix-to-fix baseline (no /gps/vel)
    last_vel: GnssVelocity | None = None
    vel_hist: list = field(default_factory=list)  # recent GNSS velocities (in-motion levelling)
    since_check: int = 0
    gnss_still: bool | None = None  # what the GNSS (fix track or velocity) says now
    f_ref: np.ndarray | None = None  # mean specific force of the levelling window (static)
    wait_t0_s: float | None = None  # start of the levelling's wait for GNSS standstill evidence
    noise_t_s: float = -math.inf  # last standstill noise observation


class LooseFusion:
    """15-state closed-loop error-state GPS/INS filter with a time-ordered measurement queue.

    Parameters
    ----------
    params : FusionParams
        See :mod:`.params`; defaults are those of ``params/fusion.yaml``.
    """

    def __init__(self, params: FusionParams | None = None) -> None:
        self.p = params if params is not None else FusionParams()
        p = self.p
        self.R_mount = rpy_to_dcm(*(math.radians(a) for a in p.imu_mounting_rpy_deg))
        self._mounted = bool(np.any(p.imu_mounting_rpy_deg))
        self.lever_b = np.asarray(p.lever_arm_m, dtype=float)
        if p.imu_noise_source not in ("max", "parameter"):
            raise ValueError(f"fusion parameter 'imu_noise_source' must be 'max' or 'parameter', "
                             f"got {p.imu_noise_source!r}")
        # effective IMU noise densities (core/imu_noise.py): Qc is rebuilt when they change
        self.noise = ImuNoise(p.gyro_noise_density, p.accel_noise_density,
                              use_message=p.imu_noise_source == "max",
                              use_standstill=p.imu_noise_source == "max",
                              use_motion=p.imu_noise_source == "max" and p.imu_noise_in_motion)
        self._qc_version = -1
        self._refresh_qc()
        self.screen = SpikeScreen(p.imu_spike_gyro_radps, p.imu_spike_accel_mps2)
        self.monitor = DivergenceMonitor(p.nis_window_s, p.nis_alarm_probability,
                                         p.nis_min_count, p.reject_timeout_s,
                                         p.gate_max_consecutive, p.recover_cooldown_s,
                                         p.nis_alarm_ratio)
        self.track = FixTrack()  # recent fixes: standstill, speed and course from GNSS alone
        self.counters = Counters()
        self.mode = Mode.INITIALIZING
        self.nav: NavState | None = None
        self.kf: ErrorStateKF | None = None
        self.datum: tuple[float, float, float] | None = None  # rad, rad, m
        if p.datum_lla is not None:
            self._set_datum(math.radians(p.datum_lla[0]), math.radians(p.datum_lla[1]),
                            p.datum_lla[2])
        self._queue: list = []
        self._seq = 0
        self._horizon_ns: int | None = None  # everything stamped <= this has been processed
        self._t_ns: int | None = None  # filter (nominal state) time
        self._last_imu_ns: int | None = None
        self._w_last = np.zeros(3)
        self._f_last = np.zeros(3)
        self._T_acc = 0.0
        self._fn_acc = np.zeros(3)
        self._C_acc = np.zeros((3, 3))
        self._steps = 0
        self._init = _Init()
        self._last_gnss_ns: int | None = None
        self._last_nis = math.nan
        self._last_nis_dof = 0
        self._consecutive_rejects = 0
        self._sats_used = 0
        self._next_out_ns: int | None = None
        self._next_status_ns: int | None = None
        self._next_nhc_ns: int | None = None
        self._repairs_reported = 0
        self._zupt_active = False
        self._nhc_active = False
        self._static_buf: list = []  # unused; kept for subclasses written against it
        self.nhc_point_b = np.asarray(p.nhc_point_m, dtype=float)
        self.odom_point_b = np.asarray(p.odom_point_m, dtype=float)
        self.odom_scale = 0.0  # estimate of the odometer scale error s (measured = (1+s) true)
        self._sf: int | None = None  # index of the scale-factor state (None: not in the filter)
        self._next_odom_ns: int | None = None
        self._odom_w_sum = np.zeros(3)  # raw gyro sum / count since the last odometer update
        self._odom_n = 0
        self._odom_last: tuple[int, float] | None = None  # (stamp, speed) last processed
        self._odom_ok_ns: int | None = None  # stamp of the last accepted odometer update
        self._nhc_w_sum = np.zeros(3)  # raw gyro sum / count since the last NHC update
        self._nhc_n = 0
        self._motion_win_ns = -(1 << 62)  # end of the last window of observe_motion
        self._nhc_prev_v: tuple | None = None  # (stamp, v_enu) at the last vertical NHC row
        self._still_win: deque = deque()  # (t_ns, w_b, f_b) of the last zupt_window_s
        self._still_w_sum = np.zeros(3)  # raw gyro sum / count since the last rate update
        self._still_n = 0
        self._next_zupt_ns: int | None = None
        self._noise_win_ns = -(1 << 62)  # end of the last window the noise was estimated on
        self._hold_yaw: tuple[float, float] | None = None  # (yaw, var) when the stop began
        self._stop_f: list | None = None  # [sum, count] of the raw specific force of this stop
        self._cmds: list = []  # (stamp_ns, moving) of the wheel commands, sorted
        self.last_standstill: Standstill | None = None
        self._dt_imu_s = 0.01
        self._warned: dict[str, int] = {}
        self.last_warning = ""
        self._out_period_ns = int(round(_NS / p.output_rate_hz))
        self._status_period_ns = int(round(_NS / p.status_rate_hz))
        self._latency_ns = int(round(p.latency_window_s * _NS))

    def _refresh_qc(self) -> None:
        """Continuous process noise from the effective densities (:class:`ImuNoise`)."""
        if self._qc_version != self.noise.version:
            p = self.p
            self.Qc = process_noise(self.noise.accel, self.noise.gyro, p.accel_bias_std,
                                    p.accel_bias_tau_s, p.gyro_bias_std, p.gyro_bias_tau_s)
            self._qc_version = self.noise.version

    # ------------------------------------------------------------------ input side
    def push_imu(self, stamp_ns: int, omega_radps, accel_mps2, gyro_cov=None,
                 accel_cov=None) -> None:
        """Queue an IMU sample: angular rate [rad/s] and specific force incl. gravity [m/s^2]
        in ``imu_link`` (rotated to ``base_link`` by ``imu_mounting_rpy_deg`` here).

        ``gyro_cov`` / ``accel_cov``: the message's 9 covariance values (sensor_msgs/Imu
        conventions, :func:`~.imu_noise.density_from_covariance`); they can only raise the
        noise the filter assumes (``imu_noise_source``)."""
        if gyro_cov is not None or accel_cov is not None:
            self.noise.observe_message(gyro_cov, accel_cov, self._dt_imu_s)
        w0, w1, w2 = omega_radps
        f0, f1, f2 = accel_mps2
        if not (math.isfinite(w0 + w1 + w2) and math.isfinite(f0 + f1 + f2)):
            self._warn("imu_invalid", "IMU sample with NaN/Inf dropped")
            return
        w = np.array((w0, w1, w2), dtype=float)
        f = np.array((f0, f1, f2), dtype=float)
        if self._mounted:
            w = self.R_mount @ w
            f = self.R_mount @ f
        self._push(int(stamp_ns), _KIND_IMU, (w, f))

    def push_fix(self, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                 cov_enu_m2=None, status: int = 0, cov_type: int | None = None,
                 satellites: int = 0) -> None:
        """Queue a GNSS fix (NavSatFix semantics).

        Parameters
        ----------
        lat_deg, lon_deg, alt_m : float
            Antenna position; altitude above the WGS-84 ellipsoid [m].
        cov_enu_m2 : array_like (9,) or (3, 3), optional
            ENU position covariance [m^2]; ``None``, all zeros or ``cov_type == 0`` (unknown)
            -> ``fix_default_std_h_m`` / ``fix_default_std_v_m``. Each axis is floored at
            ``fix_min_std_m``.
        status : int
            NavSatStatus: -1 (no fix) is dropped and counted.
        """
        self.counters.fix += 1
        if status < 0:
            self._warn("fix_no_fix", "fix with status NO_FIX (-1) dropped")
            return
        vals = (lat_deg, lon_deg, alt_m)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) \
                or abs(lat_deg) > 90.0 or abs(lon_deg) > 180.0:
            self._warn("fix_invalid", f"fix with invalid position {vals} dropped")
            return
        cov = self._fix_covariance(cov_enu_m2, cov_type)
        if cov is None:
            self._warn("fix_invalid", "fix with a non-finite or negative covariance dropped")
            return
        self._push(int(stamp_ns), _KIND_FIX,
                   GnssFix(int(stamp_ns), float(lat_deg), float(lon_deg), float(alt_m), cov,
                           int(satellites)))

    def push_velocity(self, stamp_ns: int, v_enu_mps, cov_enu_m2=None) -> None:
        """Queue a GNSS velocity over ground in ENU [m/s] (``/gps/vel``, linear part).

        Per-axis variance ``cov[i, i]``: > 0 used (floored at ``vel_min_std_mps``), 0 unknown
        -> ``vel_default_std_mps``, < 0 the axis is not measured (e.g. vertical from a
        speed + bearing receiver).
        """
        self.counters.vel += 1
        if not self.p.use_gnss_velocity:
            return
        v = np.asarray(v_enu_mps, dtype=float).reshape(3)
        if cov_enu_m2 is None:
            var = np.zeros(3)
        else:
            c = np.asarray(cov_enu_m2, dtype=float)
            var = np.diag(c.reshape(3, 3)) if c.size == 9 else c.reshape(-1)[:3]
        axes = np.flatnonzero(~(var < 0))
        if len(axes) == 0 or not np.all(np.isfinite(v[axes])) or not np.all(np.isfinite(var)):
            self._warn("vel_invalid", "GNSS velocity with NaN or no measured axis dropped")
            return
        d, lo = self.p.vel_default_std_mps, self.p.vel_min_std_mps
        vv = np.where(var[axes] == 0.0, d * d, np.maximum(var[axes], lo * lo))
        self._push(int(stamp_ns), _KIND_VEL, GnssVelocity(int(stamp_ns), v, axes, vv))

    def push_heading(self, stamp_ns: int, yaw_rad: float, std_rad: float = 0.05) -> None:
        """Queue a compass heading (ENU yaw of base_link) [rad]; used to initialise the yaw."""
        if not (math.isfinite(yaw_rad) and math.isfinite(std_rad) and std_rad > 0):
            self._warn("heading_invalid", "heading with NaN or non-positive sigma dropped")
            return
        self._push(int(stamp_ns), _KIND_HEADING, (float(yaw_rad), float(std_rad)))

    def push_wheel_cmd(self, stamp_ns: int, commands) -> None:
        """Record the vehicle's wheel commands (``/wheel_cmd``: r1 r2 l1 l2) for the standstill
        detector: while the latest command (younger than ``zupt_cmd_timeout_s``) has any
        ``|value| > zupt_cmd_deadband`` the vehicle counts as driven and no standstill is
        declared, whatever the IMU says. Without this input the detector uses the IMU alone.

        Not queued with the measurements (it updates no state): looked up by stamp when the
        detector runs, so it may arrive in any order relative to the IMU.
        """
        c = np.asarray(commands, dtype=float).reshape(-1)
        if c.size == 0 or not np.all(np.isfinite(c)):
            self._warn("wheel_cmd_invalid", "wheel command with NaN/Inf ignored", count=False)
            return
        item = (int(stamp_ns), bool(np.max(np.abs(c)) > self.p.zupt_cmd_deadband))
        if not self._cmds or item[0] >= self._cmds[-1][0]:
            self._cmds.append(item)
        else:
            bisect.insort(self._cmds, item)
        if len(self._cmds) > 256:
            del self._cmds[:128]

    def push_speed(self, stamp_ns: int, speed_mps: float, var_mps2: float = 0.0) -> None:
        """Queue a forward speed [m/s] of ``odom_point_m`` along the ``base_link`` x axis
        (``vehicle/speed``, a wheel odometer: signed, negative when reversing).

        ``var_mps2``: its variance; 0 = unknown -> ``odom_std_mps``, and floored at it.
        Invalid samples (NaN, negative variance) are dropped and counted. Samples are
        processed in stamp order with the IMU and GNSS, at most ``odom_rate_hz`` of them per
        second (:meth:`_on_odom`); without any the filter is the 15-state one.
        """
        self.counters.odom_speeds += 1
        if not self.p.odom_enabled:
            return
        v, var = float(speed_mps), float(var_mps2)
        if not (math.isfinite(v) and math.isfinite(var) and var >= 0.0):
            self._warn("odom_invalid", f"forward speed {v} (variance {var}) dropped")
            return
        self._push(int(stamp_ns), _KIND_ODOM,
                   OdometerSpeed(int(stamp_ns), v, max(var, self.p.odom_std_mps**2)))

    def _odom_motion(self, stamp: int) -> bool | None:
        """The odometer at ``stamp`` says moving (True, above ``odom_still_mps``) / stopped
        (False); None without a sample younger than ``odom_timeout_s`` (stale or absent)."""
        o = self._odom_last
        if o is None or stamp - o[0] > self.p.odom_timeout_s * _NS or o[0] > stamp:
            return None
        return abs(o[1]) > self.p.odom_still_mps

    def _commanded_motion(self, stamp: int) -> bool | None:
        """The latest wheel command at ``stamp`` says moving (True) / zero (False); None when
        there is none younger than ``zupt_cmd_timeout_s``."""
        k = bisect.bisect_right(self._cmds, (stamp, True)) - 1
        if k < 0 or stamp - self._cmds[k][0] > self.p.zupt_cmd_timeout_s * _NS:
            return None
        return self._cmds[k][1]

    def _push(self, stamp_ns: int, kind: int, payload) -> None:
        if self._horizon_ns is not None and stamp_ns <= self._horizon_ns:
            if kind == _KIND_IMU and stamp_ns == self._last_imu_ns:
                self._warn("imu_duplicate", "IMU sample with a repeated stamp dropped")
                return
            if stamp_ns < self._horizon_ns:
                self._warn("late", f"measurement {(self._horizon_ns - stamp_ns) / 1e9:.3f} s "
                           "older than the processed time dropped (latency_window_s)")
                return
        self._seq += 1
        heapq.heappush(self._queue, (stamp_ns, kind, self._seq, payload))

    def _fix_covariance(self, cov, cov_type) -> np.ndarray | None:
        p = self.p
        default = np.diag([p.fix_default_std_h_m**2, p.fix_default_std_h_m**2,
                           p.fix_default_std_v_m**2])
        if cov is None or cov_type == 0:
            C = default
        else:
            C = np.asarray(cov, dtype=float).reshape(3, 3)
            if not np.all(np.isfinite(C)) or np.any(np.diag(C) < 0):
                return None
            if not np.any(C):
                C = default
            elif cov_type == 2:  # COVARIANCE_TYPE_DIAGONAL_KNOWN: only the diagonal counts
                C = np.diag(np.diag(C))
        C = 0.5 * (C + C.T)
        lo2 = p.fix_min_std_m**2
        C = C + np.diag(np.maximum(lo2 - np.diag(C), 0.0))
        try:
            np.linalg.cholesky(C)
        except np.linalg.LinAlgError:
            C = np.diag(np.diag(C))
        return C

    # ------------------------------------------------------------------ processing
    def process_until(self, t_ns: int) -> list:
        """Process every queued measurement stamped ``<= t_ns - latency_window_s``.

        Returns the :class:`FusionOutput` and :class:`FusionStatus` items that became due,
        in time order.
        """
        limit = int(t_ns) - self._latency_ns
        out: list = []
        q = self._queue
        while q and q[0][0] <= limit:
            stamp, kind, _, payload = heapq.heappop(q)
            self._horizon_ns = stamp if self._horizon_ns is None else max(self._horizon_ns, stamp)
            try:
                if kind == _KIND_IMU:
                    self._on_imu(stamp, payload[0], payload[1], out)
                elif kind == _KIND_FIX:
                    self._on_fix(payload)
                elif kind == _KIND_VEL:
                    self._on_vel(payload)
                elif kind == _KIND_HEADING:
                    self._on_heading(stamp, *payload)
                elif kind == _KIND_ODOM:
                    self._on_odom(payload)
                else:  # kinds > _KIND_FIX belong to subclasses (tight.py: raw GNSS epochs)
                    self._on_extra(kind, stamp, payload)
            except (NonFiniteError, np.linalg.LinAlgError) as e:
                self._filter_failed(stamp, str(e))
        if self._horizon_ns is None or limit > self._horizon_ns:
            self._horizon_ns = limit if self._horizon_ns is None else max(self._horizon_ns, limit)
        return out

    def _filter_failed(self, stamp: int, why: str) -> None:
        """A non-finite covariance or state, or a singular matrix inside the filter (issue 22):
        never crash, never publish NaN. The filter is dropped and self-initialises again from
        the next IMU window and fixes (the datum is kept, so the map frame does not move);
        counted (``filter_reset``) and reported in the status message."""
        self.counters.filter_reset += 1
        self._warn("filter_reset", f"filter failed ({why}): re-initialising", count=False)
        self.nav = None
        self.kf = None
        self._sf = None
        self._init = _Init()
        self.track.clear()
        self.mode = Mode.INITIALIZING
        self._zupt_active = self._nhc_active = False
        self._hold_yaw = None
        self._stop_f = None
        self._still_win.clear()
        self._T_acc, self._fn_acc, self._C_acc = 0.0, np.zeros(3), np.zeros((3, 3))

    def _on_extra(self, kind: int, stamp: int, payload) -> None:
        """Hook for measurement kinds a subclass queues with :meth:`_push`."""
        raise ValueError(f"unknown measurement kind {kind}")

    def flush(self) -> list:
        """Process everything queued, ignoring the latency window (end of a bag)."""
        if not self._queue:
            return []
        return self.process_until(max(s for s, *_ in self._queue) + self._latency_ns)

    @property
    def time_ns(self) -> int | None:
        """Time the nominal state is valid at (None before the first IMU sample)."""
        return self._t_ns

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def initialize(self, stamp_ns: int, nav: NavState, P0: np.ndarray) -> None:
        """Start from a given state and covariance (simulation, tests, a known start pose).

        The normal path is the self-initialisation; this skips it.
        """
        self.nav = nav.copy()
        self.kf = ErrorStateKF(P0)
        self._sf = None  # a new 15-state filter: the scale state is appended again when used
        self._t_ns = int(stamp_ns)
        if self.datum is None:
            self._set_datum(nav.lat_rad, nav.lon_rad, nav.h_m)
        self.mode = Mode.LOOSE
        self._last_gnss_ns = int(stamp_ns)
        self.monitor.reset(int(stamp_ns))

    # ------------------------------------------------------------------ IMU
    def _on_imu(self, stamp: int, w_b, f_b, out: list) -> None:
        c = self.counters
        c.imu += 1
        if self._last_imu_ns is not None and stamp <= self._last_imu_ns:
            self._warn("imu_duplicate", "IMU sample with a repeated stamp dropped")
            return
        w_b, f_b, spike = self.screen.screen(w_b, f_b)
        if spike:
            c.imu_rejected += 1
            self._warn("imu_rejected", "IMU spike replaced by the previous sample", count=False)
        gap_s = (stamp - self._last_imu_ns) / _NS if self._last_imu_ns is not None else 0.0
        if gap_s > self.p.imu_max_gap_s:
            self._warn("imu_gap", f"IMU gap of {gap_s:.3f} s (integrated with held rates)")
        elif gap_s > 0.0:  # running mean IMU interval (ZUPT window, twist covariance)
            self._dt_imu_s += 0.01 * (gap_s - self._dt_imu_s)
        if self.nav is None:
            self._init_imu(stamp, w_b, f_b, gap_s)
        else:
            dt = (stamp - self._t_ns) / _NS
            if dt > 0.0:
                self._propagate(dt, 0.5 * (self._w_last + w_b), 0.5 * (self._f_last + f_b))
            self._t_ns = stamp
            self._constraints(stamp, w_b, f_b)
        self._w_last, self._f_last = w_b, f_b
        self._last_imu_ns = stamp
        if self._t_ns is None:
            self._t_ns = stamp
        self._emit(stamp, out)

    def _propagate(self, dt: float, w_raw, f_raw) -> None:
        """Mechanise over ``dt`` with raw (biased) mean rates; sub-steps for long intervals."""
        nav = self.nav
        p = self.p
        n = 1 if dt <= 0.05 else int(math.ceil(dt / 0.02))
        h = dt / n
        for _ in range(n):
            f_n = mechanize(nav, w_raw - nav.b_g_radps, f_raw - nav.b_a_mps2, h)
            self._T_acc += h
            self._fn_acc += f_n * h
            self._C_acc += nav.C_bn * h
            self._steps += 1
            if self._steps % 128 == 0:
                nav.C_bn = reorthonormalize(nav.C_bn)
            if self._T_acc >= p.cov_period_s:
                self._propagate_cov()

    def _propagate_cov(self) -> None:
        T = self._T_acc
        if T <= 0.0:
            return
        nav = self.nav
        if not math.isfinite(nav.lat_rad + nav.lon_rad + nav.h_m + float(nav.v_enu_mps.sum())
                             + float(nav.C_bn.sum())):
            raise NonFiniteError("navigation state became non-finite")
        self._refresh_qc()
        F = error_dynamics(self.nav, self._fn_acc / T, self._C_acc / T, self.p.accel_bias_tau_s,
                           self.p.gyro_bias_tau_s)
        Phi, Qd = discretize(F, self.Qc, T)
        if self._sf is not None:  # the odometer scale factor: a random walk
            n, m = self.kf.n, Phi.shape[0]
            Phi_n, Qd_n = np.eye(n), np.zeros((n, n))
            Phi_n[:m, :m], Qd_n[:m, :m] = Phi, Qd
            Qd_n[self._sf, self._sf] = self.p.odom_scale_rw**2 * T
            Phi, Qd = Phi_n, Qd_n
        self.kf.predict(Phi, Qd)
        if not math.isfinite(float(self.kf.P.sum())):
            raise NonFiniteError("error covariance became non-finite")
        # Gauss-Markov mean decay of the bias estimates over T (consistent with F_baba, F_bgbg)
        nav = self.nav
        nav.b_a_mps2 = nav.b_a_mps2 * math.exp(-T / self.p.accel_bias_tau_s)
        nav.b_g_radps = nav.b_g_radps * math.exp(-T / self.p.gyro_bias_tau_s)
        self._T_acc = 0.0
        self._fn_acc = np.zeros(3)
        self._C_acc = np.zeros((3, 3))

    def _advance_to(self, stamp: int) -> bool:
        """Bring the nominal state and covariance to ``stamp`` (last IMU sample held)."""
        if self.nav is None:
            return False
        if stamp > self._t_ns:
            gap = (stamp - self._t_ns) / _NS
            if gap > self.p.imu_max_gap_s:
                self._warn("imu_gap", f"no IMU for {gap:.3f} s before a GNSS measurement")
            self._propagate(gap, self._w_last.copy(), self._f_last.copy())
            self._t_ns = stamp
        self._propagate_cov()
        return True

    # ------------------------------------------------------------------ GNSS updates
    def _gate(self, dof: int) -> float:
        return chi2_gate(self.p.gate_probability, dof)

    def _fix_model(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Innovation and H of a position fix of the antenna (:func:`.measurements.fix_model`)."""
        y, H, _ = meas.fix_model(self.nav, self.lever_b, self.kf.n, lat_deg, lon_deg, alt_m, None)
        return y, H

    def _gate_floor(self, R: np.ndarray, std: float) -> np.ndarray:
        """``R`` with its diagonal raised to ``std^2`` for the gate test only (b1 of
        fusion-robustness.md): a centimetre fix cannot lock out a filter a decimetre off."""
        lo = std * std
        d = np.diag(R)
        if np.all(d >= lo):
            return R
        return R + np.diag(np.maximum(lo - d, 0.0))

    def _track_add(self, fix: GnssFix, yaw: float) -> None:
        self.track.add(fix.stamp_ns, fix.lat_deg, fix.lon_deg, fix.alt_m, fix.cov_enu_m2, yaw)

    def _on_fix(self, fix: GnssFix) -> None:
        if self.nav is None:
            self._init_fix(fix)
            return
        if fix.stamp_ns < self._t_ns:
            self._warn("late", "fix older than the filter time dropped")
            return
        self._advance_to(fix.stamp_ns)
        self._track_add(fix, self.yaw_jacobian()[0])
        y, H = self._fix_model(fix.lat_deg, fix.lon_deg, fix.alt_m)
        res = self.kf.update(y, H, fix.cov_enu_m2, self._gate(3),
                             R_gate=self._gate_floor(fix.cov_enu_m2, self.p.gate_min_std_m))
        self._last_nis, self._last_nis_dof = res.nis, 3
        c = self.counters
        if res.accepted:
            self._inject(res.dx)
            c.fix_accepted += 1
            c.nis_fix_sum += res.nis
            c.nis_fix_dof_sum += 3
            self._gnss_ok(fix.stamp_ns)
            self._sats_used = fix.satellites
            self._consecutive_rejects = 0
        else:
            c.fix_rejected += 1
            self._consecutive_rejects += 1
            self._warn("fix_rejected", f"fix rejected by the innovation gate (NIS {res.nis:.1f})",
                       count=False)
        nis_dof = self.monitor.window_nis_per_dof
        why = self.monitor.add_fix(fix.stamp_ns, res.nis, 3, res.accepted)
        if why is not None:
            if why.startswith("windowed NIS") and nis_dof > 1.0:
                # accepted fixes but an over-confident filter: Q too small for this IMU (in
                # situ noise not seen at a standstill); sigma scales with sqrt(NIS / dof)
                self.noise.inflate(min(math.sqrt(nis_dof), 4.0))
            self.recover(fix, why)

    def _on_vel(self, vel: GnssVelocity) -> None:
        if self.nav is None:
            st = self._init
            st.last_vel = vel
            st.vel_hist.append(vel)
            while st.vel_hist and (vel.stamp_ns - st.vel_hist[0].stamp_ns) > 3 * _NS:
                st.vel_hist.pop(0)
            self._init_gnss_motion(self._gnss_moving(vel))
            self._try_heading_from_velocity(vel)
            return
        if vel.stamp_ns < self._t_ns:
            self._warn("late", "GNSS velocity older than the filter time dropped")
            return
        self._advance_to(vel.stamp_ns)
        ax = vel.axes
        y, H, R = meas.gnss_velocity_model(self.nav, self.lever_b, self.kf.n, self._w_last,
                                           vel.v_enu_mps, ax, vel.var)
        res = self.kf.update(y, H, R, self._gate(len(ax)),
                             R_gate=self._gate_floor(R, self.p.gate_min_std_mps))
        c = self.counters
        if res.accepted:
            self._inject(res.dx)
            c.vel_accepted += 1
            # an accepted velocity does not end a run of rejected fixes: after a long outage
            # the velocity is re-acquired at once while the position may stay outside the gate
            # (seen with the NHC: position locked out for good, no re-anchoring)
            self._gnss_ok(vel.stamp_ns, reset_rejects=False)
        else:
            c.vel_rejected += 1
            self._warn("vel_rejected", f"GNSS velocity rejected by the gate (NIS {res.nis:.1f})",
                       count=False)
        self._init.last_vel = vel

    def _gnss_ok(self, stamp: int, reset_rejects: bool = True) -> None:
        self._last_gnss_ns = stamp
        if reset_rejects:
            self._consecutive_rejects = 0
        if self.mode == Mode.DEAD_RECKONING:
            self.mode = Mode.LOOSE

    def recover(self, fix: GnssFix, why: str) -> None:
        """Re-initialise from the GNSS track (issue 15 item 2; the ladder of
        fusion-robustness.md b3/b4 collapsed into one bounded step, :mod:`.divergence` says when).

        Re-anchoring only the position keeps the attitude, velocity and biases that made the
        filter diverge (the unseen drive: NIS 59, 92, 234, 509 ... for good). So:

        * position: the fix (minus the lever arm), ``P_pos`` = the fix covariance;
        * velocity: a GNSS velocity within 0.5 s, else the fix track's (:mod:`.alignment`),
          with their honest variances; without either the estimate is kept at (1 m/s)^2;
        * yaw: the course when the track's speed is above ``heading_min_speed_mps`` (the body
          points along it, or against it when the filter's own velocity said the car was
          reversing and its yaw agrees with that within 45 deg), ``P_yaw`` from the course;
          else the yaw is kept with a (30 deg)^2 variance;
        * roll, pitch: kept, ``level_init_std_deg``; biases: kept (reset to zero when beyond
          3 sigma of their turn-on priors), variances back to the priors;
        * no cross-covariances (the old ones belong to the inconsistent state); appended
          states (odometer scale, receiver clock) keep their own block.

        Counted (``reanchor`` and ``recoveries``), warned and reported in the status.
        """
        nav = self.nav
        p = self.p
        c = self.counters
        tr = self.track.course(p.heading_min_baseline_m, p.heading_min_speed_mps,
                               math.radians(p.heading_init_std_deg))
        yaw_old, _ = self.yaw_jacobian()
        v_body_x = float((nav.C_bn.T @ nav.v_enu_mps)[0])
        n = self.kf.n
        P_old = self.kf.P
        P = np.zeros((n, n))
        if n > N_STATES:
            P[N_STATES:, N_STATES:] = P_old[N_STATES:, N_STATES:]
        lvl = math.radians(p.level_init_std_deg) ** 2
        P[6, 6] = P[7, 7] = lvl
        v = self._init.last_vel
        if v is not None and abs(v.stamp_ns - fix.stamp_ns) < 0.5 * _NS:
            nav.v_enu_mps = nav.v_enu_mps.copy()
            nav.v_enu_mps[v.axes] = v.v_enu_mps[v.axes]
            P[VEL, VEL] = np.diag(np.full(3, self.p.vel_default_std_mps**2))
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
            win = self._still_win
            if len(win) >= 10:
                sign = drive_direction(np.array([x[1] for x in win]),
                                       np.array([x[2] for x in win]), nav.C_bn, sp, tr[5])
                if sign:
                    v_body_x = sign * sp  # the IMU's word on the direction beats the filter's
        else:
            P[VEL, VEL] = np.eye(3)
            sp, course, course_std = 0.0, 0.0, math.inf
        # body-x acceleration and forward speed carry the driving direction (reversing: the
        # fix track's speed grows while the body accelerates backwards)
        d_sign = -1.0 if v_body_x < -0.5 else 1.0
        self._relevel_on_recovery(d_sign * (tr[5] if tr is not None else 0.0), d_sign * sp)
        yaw_var = math.radians(30.0) ** 2
        if sp >= p.heading_min_speed_mps and course_std < math.radians(30.0):
            reverse = v_body_x < -0.5 and (abs(wrap(yaw_old - course - math.pi)) < math.radians(45)
                                           or len(self._still_win) >= 10)
            yaw_new = wrap(course + math.pi) if reverse else course
            nav.C_bn = rpy_to_dcm(0.0, 0.0, wrap(yaw_new - yaw_old)) @ nav.C_bn
            yaw_var = course_std ** 2
        P[8, 8] = yaw_var
        # position after the attitude (the lever arm rotates with it)
        la = nav.C_bn @ self.lever_b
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
        self.kf.P = P
        c.reanchor += 1
        c.recoveries += 1
        self._hold_yaw = None
        self._warn("recoveries", f"{why}: attitude, velocity and biases re-initialised from the "
                   f"GNSS track (speed {sp:.1f} m/s)", count=False)
        self._consecutive_rejects = 0
        self.monitor.reset(fix.stamp_ns)
        self._gnss_ok(fix.stamp_ns)

    def _relevel_on_recovery(self, a_long: float, speed: float) -> None:
        # a_long, speed: along body x, signed (negative when reversing)
        """Roll and pitch again from the accelerometers when the diverged filter's are far off.

        Keeping roll and pitch through a recovery assumes the divergence came from the yaw,
        velocity or biases. A filter run away in an outage can carry any tilt (a 30 deg initial
        heading error on a fresh drive ended at 56 deg of roll): then every recovery diverged
        again within 4 fixes (gravity leaking into the horizontal channels) and it never came
        back. The mean specific force over the detector's window (the last ``zupt_window_s``),
        minus the car's own acceleration (along track from the fix track, centripetal from the
        speed and the yaw rate, as :meth:`_relevel_in_motion`), gives a tilt good to a few
        degrees; it replaces the filter's only when they differ by more than 3 sigma of that
        (``3 level_init_std_deg``): an ordinary recovery keeps the better, filtered tilt."""
        win = self._still_win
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
        nav = self.nav
        f = Fw.mean(axis=0) - nav.b_a_mps2
        yaw_rate = float(np.mean([x[1][2] for x in win])) - float(nav.b_g_radps[2])
        roll, pitch = level_rp(f - np.array([a_long, speed * yaw_rate, 0.0]))
        r0, p0, y0 = dcm_to_rpy(nav.C_bn)
        lim = 3.0 * math.radians(self.p.level_init_std_deg)
        if abs(wrap(roll - r0)) > lim or abs(wrap(pitch - p0)) > lim:
            nav.C_bn = rpy_to_dcm(roll, pitch, y0)
            nav.b_a_mps2 = np.zeros(3)  # the old bias explained the old tilt
            self._warn("relevelled", f"recovery: roll/pitch {math.degrees(r0):.1f}/"
                       f"{math.degrees(p0):.1f} deg replaced by the accelerometers' "
                       f"{math.degrees(roll):.1f}/{math.degrees(pitch):.1f} deg", count=False)

    def _inject(self, dx: np.ndarray) -> None:
        self.nav.inject(dx)
        if self._sf is not None:
            self.odom_scale += float(dx[self._sf])
        G = np.eye(self.kf.n)
        G[ATT, ATT] += 0.5 * skew(dx[ATT])
        self.kf.reset_jacobian(G)
        if not self.kf.check_and_repair():
            self.counters.cov_repair += 1

    # ------------------------------------------------------------------ constraints
    def update(self, y, H, R, gate: float = math.inf):
        """Generic error-state update (pseudorange, constraints, ...): inject on acceptance.

        Parameters as :meth:`ErrorStateKF.update`; the state must be initialised and the
        measurement valid at :attr:`time_ns`.
        """
        if self.nav is None:
            raise RuntimeError("update() before the filter is initialised")
        self._propagate_cov()
        res = self.kf.update(y, H, R, gate)
        if res.accepted:
            self._inject(res.dx)
        return res

    def _constraints(self, stamp: int, w_b, f_b) -> None:
        """Ground-vehicle constraints after an IMU step (module docstring, 'Constraints')."""
        p = self.p
        if p.zupt_enabled:
            win = self._still_win
            win.append((stamp, w_b, f_b))
            span_ns = int(p.zupt_window_s * _NS)
            while stamp - win[0][0] > span_ns:
                win.popleft()
            self._still_w_sum += w_b
            self._still_n += 1
            if self._next_zupt_ns is None or stamp >= self._next_zupt_ns:
                self._next_zupt_ns = stamp + int(_NS / p.zupt_rate_hz)
                self._standstill_step(stamp)
        else:
            self._zupt_active = False
        if p.nhc_enabled:
            self._nhc_w_sum += w_b
            self._nhc_n += 1
        self._odom_w_sum += w_b  # mean rate for the odometer's omega x l (like the NHC's)
        self._odom_n += 1
        if not p.nhc_enabled or self._zupt_active:  # at a standstill the ZUPT says more
            self._nhc_active = False
        elif self._next_nhc_ns is None or stamp >= self._next_nhc_ns:
            self._next_nhc_ns = stamp + int(_NS / p.nhc_rate_hz)
            w_mean = self._nhc_w_sum / max(self._nhc_n, 1)
            self._nhc_w_sum, self._nhc_n = np.zeros(3), 0
            v = self.nav.v_enu_mps
            self._nhc_active = math.hypot(v[0], v[1]) >= p.nhc_min_speed_mps
            if self._nhc_active:  # lateral row: the optimal (Kalman) update by default
                y, H = self.nhc_measurement(w_mean)
                up = self.consider_update if p.nhc_lateral_consider_along_track else self.update
                r = up(y[:1], H[:1], np.array([[p.nhc_std_mps**2]]), self._gate(1))
                self.counters.nhc += int(r.accepted)
                self.counters.nhc_rejected += int(not r.accepted)
                if p.nhc_vertical:  # vertical row, after the lateral injection
                    y, H = self.nhc_measurement(w_mean)
                    R = np.array([[self._nhc_vertical_var(stamp)]])
                    if p.nhc_vertical_consider_along_track:
                        r = self.consider_update(y[1:], H[1:], R, self._gate(1))
                    else:
                        r = self.update(y[1:], H[1:], R, self._gate(1))
                    self.counters.nhc_vertical += int(r.accepted)
                    self.counters.nhc_vertical_rejected += int(not r.accepted)

    def _nhc_vertical_var(self, stamp: int) -> float:
        """Variance of the vertical NHC row: ``nhc_vertical_std_mps^2 + (k a v)^2``.

        A car's body pitches on its suspension with the longitudinal acceleration ``a``
        (squat/dive, ``k = nhc_suspension_pitch_deg_per_mps2``: ~0.5 deg per m/s^2 measured on
        the comma2k19 car against its reference orientation), so its vertical body velocity is
        ``v sin(k a)``, not zero, while it accelerates or brakes. Decision (issue 15): the row is
        an optimal update by default, because between stops it is the only measurement of
        pitch in an outage (the engine vibration's broadband gyro part random-walks the pitch
        by ~1 deg in 30 s, and every 0.1 deg of pitch is 0.017 m/s^2 of gravity along track:
        53 m in one 30 s outage when the row was a consider update), and its sigma carries the
        suspension term so that the squat of a pull-away or the dive of a braking does not
        become a pitch error. ``a`` is the along-body-x change of the filter's velocity since
        the last NHC update (the raw specific force would need the pitch it is to correct).

        The term is x ``2 tau f`` (``tau = nhc_suspension_corr_s``, ``f = nhc_rate_hz``; at
        least 1): the squat lasts as long as the acceleration, so the rows see one error, not
        independent ones (a Gauss-Markov error of time constant ``tau`` weighs as white noise
        of variance x ``2 tau f`` at rate ``f``). Counted as white, a 3 s pull-away tilted the
        pitch by 1 deg in outages (issue 15, the early 10 s outages of test_fusion_drives).
        """
        nav = self.nav
        k = math.radians(self.p.nhc_suspension_pitch_deg_per_mps2)
        prev, self._nhc_prev_v = self._nhc_prev_v, (stamp, nav.v_enu_mps.copy())
        var = self.p.nhc_vertical_std_mps**2
        if k <= 0.0 or prev is None or stamp <= prev[0] or stamp - prev[0] > 0.5 * _NS:
            return var
        x_b = nav.C_bn[:, 0]
        a = float(x_b @ (nav.v_enu_mps - prev[1])) / ((stamp - prev[0]) / _NS)
        v = float(x_b @ nav.v_enu_mps)
        n_c = max(1.0, 2.0 * self.p.nhc_suspension_corr_s * self.p.nhc_rate_hz)
        return var + n_c * (k * a * v) ** 2

    # ------------------------------------------------------------------ odometer
    def _on_odom(self, m: OdometerSpeed) -> None:
        """Forward-speed update (module docstring, 'Odometer').

        Decimated to ``odom_rate_hz`` on a fixed time grid (the first sample of each period;
        the white-noise sigma of one sample stays honest, averaging would shift its time).
        Applied at the sample's stamp, gated at ``gate_probability`` (1 dof); a rejected sample
        changes nothing. In mode loose the scale-factor state is appended on the first update.
        """
        p = self.p
        if self.nav is not None and m.stamp_ns < self._t_ns:
            self._warn("late", "forward speed older than the filter time dropped")
            return
        self._odom_last = (m.stamp_ns, m.speed_mps)
        if self.nav is None:
            return
        period = int(round(_NS / p.odom_rate_hz))
        if self._next_odom_ns is not None and m.stamp_ns < self._next_odom_ns:
            return
        self._next_odom_ns = (m.stamp_ns // period + 1) * period
        self._advance_to(m.stamp_ns)
        if self._sf is None and p.odom_scale_state and p.mode == "loose":
            self._add_scale_state()
        w_mean = self._odom_w_sum / self._odom_n if self._odom_n else None
        self._odom_w_sum, self._odom_n = np.zeros(3), 0
        y, H, v_fwd = self.odom_measurement(m.speed_mps, w_mean)
        R = m.var
        if self._sf is None:  # the scale error as noise (raw modes, or odom_scale_state off)
            R += (p.odom_scale_std * v_fwd) ** 2
        if p.odom_consider_vertical:
            res = self.consider_update(y, H, np.array([[R]]), self._gate(1), channel="vertical")
        else:
            res = self.update(y, H, np.array([[R]]), self._gate(1))
        c = self.counters
        if res.accepted:
            c.odom += 1
            self._odom_ok_ns = m.stamp_ns
        else:
            c.odom_rejected += 1
            self._warn("odom_rejected", f"forward speed {m.speed_mps:.2f} m/s rejected by the gate "
                       f"(NIS {res.nis:.1f})", count=False)

    def _add_scale_state(self) -> None:
        """Append the odometer scale factor (prior ``odom_scale_std``, uncorrelated)."""
        n = self.kf.n
        P = np.zeros((n + 1, n + 1))
        P[:n, :n] = self.kf.P
        P[n, n] = max(self.p.odom_scale_std, 1e-6) ** 2
        self.kf = ErrorStateKF(P)
        self._sf = n
        self.odom_scale = 0.0

    def odom_measurement(self, speed_mps: float, omega_b_radps=None
                         ) -> tuple[np.ndarray, np.ndarray, float]:
        """Innovation, design matrix and predicted true forward speed of the odometer.

        The odometer measures the forward speed of ``l = odom_point_m`` (like the NHC rows,
        :meth:`nhc_measurement`), with a scale error ``s``:

            z = (1 + s) [C_b^n^T v^n + omega_eb^b x l]_x + noise

        ``omega_eb^b = omega_meas - b_g - C^T omega_ie^n`` (``omega_b_radps``: the raw mean rate
        since the last odometer update, as the NHC's; default the last IMU sample).
        With ``C_true = exp([phi x]) C``, ``v_true = v + dv``, ``b_g,true = b_g + dbg`` and
        ``s_true = s + ds`` the prediction changes by ``(1 + s) [C^T dv + C^T [v x] phi +
        [l x] dbg]_x + v_x ds``: the rows of ``H`` (the last on the scale-factor state when
        it is in the filter); ``y = z - (1 + s) v_x``. Returns ``v_x`` as the third item.
        """
        w = self._w_last if omega_b_radps is None else np.asarray(omega_b_radps, dtype=float)
        return meas.odom_model(self.nav, self.odom_point_b, self.kf.n, w, self.odom_scale,
                               self._sf, speed_mps)

    def nhc_measurement(self, omega_b_radps=None) -> tuple[np.ndarray, np.ndarray]:
        """Innovation and design matrix of the non-holonomic constraint: rows lateral (y) and,
        with ``nhc_vertical``, vertical (z).

        The point ``l = nhc_point_m`` of ``base_link`` (the rear-axle centre on the ground;
        the filter's origin is the IMU) moves only along the body x axis:

            v_l^b = C_b^n^T v^n + omega_eb^b x l,   z = [v_l^b]_yz = 0

        with ``omega_eb^b = omega_meas - b_g - C^T omega_ie^n`` (``omega_b_radps``: the raw mean
        rate since the last update; default the last IMU sample). With
        ``C_true = exp([phi x]) C``, ``v_true = v + dv``, ``b_g,true = b_g + dbg``, to first
        order ``v_l^b`` changes by ``C^T dv + C^T [v x] phi + [l x] dbg``: those are the rows of
        ``H`` (velocity, attitude, gyro bias); the innovation is ``y = -[v_l^b]_yz``.
        """
        w = self._w_last if omega_b_radps is None else np.asarray(omega_b_radps, dtype=float)
        return meas.nhc_model(self.nav, self.nhc_point_b, self.kf.n, w, self.p.nhc_vertical)

    def consider_update(self, y, H, R, gate: float = math.inf, channel: str = "along_track"):
        """Update that leaves the along-track channel alone (Schmidt "consider" states); used
        for the vertical NHC row (``nhc_vertical_consider_along_track``).

        The along-track channel is the forward position and velocity (body x), the pitch (body
        y attitude), the x accelerometer bias and the y gyro bias. A car's vertical body
        velocity is not zero but follows its suspension pitch, which is proportional to the
        longitudinal acceleration (squat and dive; measured on the comma2k19 drive against its
        reference orientation: ~0.5 deg per m/s^2, 0.1-0.3 m/s at highway speed). An optimal
        update turns that violation into pitch, i.e. into a forward acceleration error
        ``g dtheta``, exactly the channel an outage cannot observe; it doubled the 30 s outage
        error there. This update removes those components from the optimal gain ``K`` (body x
        from the position and velocity rows, body y from the attitude rows, the two bias
        rows) and keeps the covariance exact for that gain with the Joseph form
        ``P = (I - K H) P (I - K H)^T + K R K^T``; the vertical row then corrects the vertical
        velocity (and altitude), not the pitch.

        ``channel="vertical"`` (the odometer row with ``odom_consider_vertical``) leaves the
        vertical channel alone instead: up position and velocity, pitch, the y gyro bias and
        the z accelerometer bias.
        """
        self._propagate_cov()
        C = self.nav.C_bn
        M = np.eye(self.kf.n)  # the gain projection (ErrorStateKF.consider_update)
        M[ATT, ATT] = np.eye(3) - np.outer(C[:, 1], C[:, 1])
        M[BG.start + 1, BG.start + 1] = 0.0
        if channel == "vertical":
            M[POS.start + 2, POS.start + 2] = M[VEL.start + 2, VEL.start + 2] = 0.0  # ENU up
            M[BA.start + 2, BA.start + 2] = 0.0
        else:
            Px = np.eye(3) - np.outer(C[:, 0], C[:, 0])
            M[POS, POS] = Px
            M[VEL, VEL] = Px
            M[BA.start, BA.start] = 0.0
            if self._sf is not None:  # the odometer scale is along-track too
                M[self._sf, self._sf] = 0.0
        res = self.kf.consider_update(y, H, R, M, gate)
        if res.accepted:
            self._inject(res.dx)
        return res

    # ------------------------------------------------------------------ standstill
    def standstill_test(self, w_b: np.ndarray, f_b: np.ndarray) -> Standstill:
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
        the ZUPT's own innovation gate and the wheel commands (:meth:`push_wheel_cmd`).
        """
        p = self.p
        nav = self.nav
        P = self.kf.P
        n = len(w_b)
        k2 = p.zupt_noise_scale**2
        ng, na = self.noise.scatter
        va = k2 * na**2 / self._dt_imu_s
        vg = k2 * ng**2 / self._dt_imu_s
        fm = f_b.mean(axis=0)
        wm = w_b.mean(axis=0)
        t_var = float(((f_b - fm) ** 2).sum() / va + ((w_b - wm) ** 2).sum() / vg)
        CT = nav.C_bn.T
        g_up = np.array([0.0, 0.0, earth.normal_gravity(nav.lat_rad, nav.h_m)])
        w_ie = earth.earth_rate_enu(nav.lat_rad)
        H = np.zeros((3, self.kf.n))
        H[:, ATT] = CT @ skew(g_up)
        H[:, BA] = np.eye(3)
        t_f = _mahalanobis(fm - nav.b_a_mps2 - CT @ g_up, H @ P @ H.T + np.eye(3) * va / n)
        H = np.zeros((3, self.kf.n))
        H[:, ATT] = CT @ skew(w_ie)
        H[:, BG] = np.eye(3)
        t_w = _mahalanobis(wm - nav.b_g_radps - CT @ w_ie, H @ P @ H.T + np.eye(3) * vg / n)
        prob = p.zupt_detect_probability
        g_var, g3 = chi2_gate(prob, 6 * (n - 1)), chi2_gate(prob, 3)
        return Standstill(t_var < g_var and t_f < g3 and t_w < g3, t_var, g_var, t_f, g3, t_w,
                          g3, n)

    def _standstill_step(self, stamp: int) -> None:
        """Detector at ``zupt_rate_hz``; at a standstill: ZUPT, ZARU and the heading hold."""
        p = self.p
        nav = self.nav
        n_new, w_new = self._still_n, self._still_w_sum / max(self._still_n, 1)
        self._still_n, self._still_w_sum = 0, np.zeros(3)
        win = self._still_win
        still = False
        end_stop = True  # a "moving" verdict ends the stop, unless the pull-away test said it
        if len(win) >= 5 and win[-1][0] - win[0][0] >= 0.8 * p.zupt_window_s * _NS:
            W = np.array([x[1] for x in win])
            Fw = np.array([x[2] for x in win])
            st = self.standstill_test(W, Fw)
            self.last_standstill = st
            if win[-1][0] - self._motion_win_ns >= p.zupt_window_s * _NS:
                self._motion_win_ns = win[-1][0]  # disjoint windows: the in-motion noise
                self.noise.observe_motion(W, Fw, self._dt_imu_s)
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
            r = self.update(*meas.zupt_model(nav, self.kf.n, p.zupt_std_mps), self._gate(3))
            still = r.accepted
            if still and win[-1][0] - self._noise_win_ns >= p.zupt_window_s * _NS:
                self._noise_win_ns = win[-1][0]  # disjoint windows: the in-situ noise
                self.noise.observe_standstill(W, Fw, self._dt_imu_s)
            self.counters.zupt += int(r.accepted)
            self.counters.zupt_rejected += int(not r.accepted)
        self._zupt_active = still
        if not still:
            self._hold_yaw = None
            if end_stop:
                self._stop_f = None
            return
        nav = self.nav
        if n_new > 0:  # zero angular rate, on the samples since the last test (white noise)
            var = (p.zupt_noise_scale * self.noise.scatter[0])**2 / (n_new * self._dt_imu_s) \
                + p.zupt_rate_std_radps**2
            r = self.update(*meas.zaru_model(nav, self.kf.n, w_new, var), self._gate(3))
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
        wm = W.mean(axis=0) - self.nav.b_g_radps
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
        k = min(len(Fw), max(5, int(round(0.2 / max(self._dt_imu_s, 1e-4)))))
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
        stop began, pulling the estimate back toward that yaw.

        The stored yaw is itself an estimate whose error is correlated with the present one, so
        an ordinary "yaw = stored" update would shrink the yaw variance below what it was at
        the stop (overconfidence). Instead, with prior variance ``p`` and the variance ``p0``
        at the start of the stop, the update uses ``R = p p0 / (p - p0)``: the posterior
        variance is exactly ``p0`` and the estimate moves by ``(p - p0) / p`` of the change.
        """
        yaw, h = self.yaw_jacobian()
        var = float(h @ self.kf.P[ATT, ATT] @ h)
        if self._hold_yaw is None:
            self._hold_yaw = (yaw, var)
            return
        yaw0, var0 = self._hold_yaw
        if not var > var0 * (1.0 + 1e-9):
            return
        H = np.zeros((1, self.kf.n))
        H[0, ATT] = h
        y = (yaw0 - yaw + math.pi) % (2.0 * math.pi) - math.pi
        r = self.update(np.array([y]), H, np.array([[var * var0 / (var - var0)]]))
        self.counters.heading_hold += int(r.accepted)

    def yaw_jacobian(self) -> tuple[float, np.ndarray]:
        """Yaw of ``base_link`` (ZYX, ENU) and its derivative w.r.t. the attitude error phi.

        ``yaw = atan2(C_10, C_00)``; with ``C <- exp([phi x]) C`` the first column ``c``
        changes by ``phi x c``, so ``d yaw = phi_u - C_20 (C_00 phi_e + C_10 phi_n) /
        (C_00^2 + C_10^2)``.
        """
        C = self.nav.C_bn
        h2 = C[0, 0] ** 2 + C[1, 0] ** 2
        return (math.atan2(C[1, 0], C[0, 0]),
                np.array([-C[2, 0] * C[0, 0] / h2, -C[2, 0] * C[1, 0] / h2, 1.0]))

    def _is_quiet(self, w: np.ndarray, f: np.ndarray) -> bool:
        """The IMU variance test: every axis' std below the static_* thresholds (fails under
        engine vibration: 0.05 rad/s, 0.13 m/s^2 at idle)."""
        return bool(np.max(np.std(w, axis=0)) < self.p.static_gyro_std_radps
                    and np.max(np.std(f, axis=0)) < self.p.static_accel_std_mps2)

    def _mean_still(self, w: np.ndarray, f: np.ndarray) -> bool:
        """The vibration-proof IMU test on window *means*: no steady rotation
        (``|mean w| < static_gyro_mean_radps``) and no steady acceleration
        (``| |mean f| - g | < static_gravity_tol_mps2``). Constant velocity passes it too:
        it needs the GNSS to confirm (:meth:`_is_static`)."""
        wm = w.mean(axis=0)
        fm = f.mean(axis=0)
        ok = bool(math.sqrt(float(wm @ wm)) < self.p.static_gyro_mean_radps
                  and abs(math.sqrt(float(fm @ fm)) - earth.G0_MPS2)
                  < self.p.static_gravity_tol_mps2)
        ref = self._init.f_ref
        if ok and ref is not None:
            # after a static levelling the mean specific force of a standing car does not
            # change (vibration averages out: 0.13 m/s^2 over 100 samples -> 0.013); a car
            # pulling away at 0.3 m/s^2 changes it at once (|f| alone: only by a^2 / 2g)
            tol = max(0.03, 6.0 * float(np.max(np.std(f, axis=0))) / math.sqrt(len(f)))
            d = fm - ref
            ok = math.sqrt(float(d @ d)) < tol
        return ok

    def _is_static(self, w: np.ndarray, f: np.ndarray) -> bool:
        """Standing still (issue 15 item 1): never while the GNSS says moving; otherwise the
        IMU variance test, or the mean test confirmed by the GNSS (fix spread or velocity) or a
        fresh odometer speed at zero (engine vibration fails the variance test, not these)."""
        st = self._init
        if st.gnss_still is False:
            return False
        if self._is_quiet(w, f):
            return True
        odo = self._odom_motion(self._last_imu_ns or 0) if self._last_imu_ns else None
        return (st.gnss_still is True or odo is False) and self._mean_still(w, f)

    def _observe_init_noise(self, t_s: float, w: np.ndarray, f: np.ndarray) -> None:
        st = self._init
        if t_s - st.noise_t_s >= self.p.align_window_s:
            st.noise_t_s = t_s
            self.noise.observe_standstill(w, f, self._dt_imu_s)

    def _init_gnss_motion(self, moving: bool | None) -> None:
        """What the GNSS says about motion while initialising (velocity or fix track)."""
        st = self._init
        if moving is None:
            return
        st.gnss_still = not moving
        if st.static and moving and not st.gnss_still_seen:
            # the IMU looked still but GNSS says the vehicle moves and never said it stood
            # (constant velocity looks static to an IMU): the "gyro bias" was a turn rate.
            st.static = st.still = False
            st.b_g = np.zeros(3)
            self._warn("static_false", "IMU window looked static but GNSS shows motion: "
                       "in-motion alignment", count=False)
        elif st.static and moving:
            st.still = False  # started to move: stop refining the static estimates
        elif not moving:
            st.gnss_still_seen = True

    # ------------------------------------------------------------------ self-initialisation
    def _init_imu(self, stamp: int, w_b, f_b, gap_s: float) -> None:
        st = self._init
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
                if (st.gnss_still is None and not self._is_quiet(w, f)
                        and self._mean_still(w, f)
                        and t_s - st.wait_t0_s < self.p.static_wait_gnss_s):
                    while st.buf and t_s - st.buf[0][0] > self.p.align_window_s:
                        st.buf.pop(0)
                    return
                self._level()
            return
        # heading phase: gyro-propagated attitude, yaw arbitrary until a heading arrives
        dt = gap_s if self._last_imu_ns is not None else 0.0
        if dt > 0.0:
            st.C_bn = st.C_bn @ exp_so3((0.5 * (self._w_last + w_b) - st.b_g) * dt)
        st.buf.append((t_s, w_b, f_b))
        while st.buf and t_s - st.buf[0][0] > self.p.align_window_s:
            st.buf.pop(0)
        st.since_check += 1
        if st.still and st.since_check >= 10:
            st.since_check = 0
            w = np.array([b[1] for b in st.buf])
            f = np.array([b[2] for b in st.buf])
            if self._is_static(w, f):  # still static: refine gyro bias and levelling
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

        The latitude is the latest fix's (45 deg until there is one; :meth:`_finish_init`
        recomputes it with the fix it initialises from).
        """
        st = self._init
        st.up_b = st.C_bn.T @ np.array([0.0, 0.0, 1.0])
        lat = math.radians(st.last_fix.lat_deg) if st.last_fix else math.radians(45.0)
        st.b_g = st.static_w_sum / st.static_n - earth.OMEGA_E_RADPS * math.sin(lat) * st.up_b

    def _level(self) -> None:
        st = self._init
        w = np.array([b[1] for b in st.buf])
        f = np.array([b[2] for b in st.buf])
        st.static = st.still = self._is_static(w, f)
        self._relevel(f.mean(axis=0), keep_yaw=False)
        if st.static:
            st.f_ref = f.mean(axis=0)
            self._observe_init_noise(st.buf[-1][0], w, f)
            st.static_w_sum = w.sum(axis=0)
            st.static_n = len(w)
            st.static_t0_s, st.static_t1_s = st.buf[0][0], st.buf[-1][0]
            self._static_gyro_bias()
        else:  # a moving start: the vibration from the samples' second differences
            self.noise.observe_motion(w, f, self._dt_imu_s)
        st.levelled = True
        LOG.info("levelled (%s): roll %.2f deg, pitch %.2f deg", "static" if st.static else
                 "moving", *(math.degrees(a) for a in dcm_to_rpy(st.C_bn)[:2]))

    def _relevel(self, f_mean, keep_yaw: bool) -> None:
        st = self._init
        roll = math.atan2(f_mean[1], f_mean[2])
        pitch = math.atan2(-f_mean[0], math.hypot(f_mean[1], f_mean[2]))
        yaw = dcm_to_rpy(st.C_bn)[2] if (keep_yaw and st.C_bn is not None) else 0.0
        st.C_bn = rpy_to_dcm(roll, pitch, yaw)

    def _init_fix(self, fix: GnssFix) -> None:
        """A fix while initialising: standstill evidence and, without /gps/vel, the heading
        from the fix track (:class:`~.alignment.FixTrack`: course corrected by half the gyro
        yaw change over the baseline, speed extrapolated to the newest fix, honest sigmas)."""
        st = self._init
        st.last_fix = fix
        yaw_g = math.atan2(st.C_bn[1, 0], st.C_bn[0, 0]) if st.C_bn is not None else 0.0
        self._track_add(fix, yaw_g)
        if st.last_vel is not None:
            return  # with a velocity topic the course and motion come from /gps/vel
        still = self.track.motion()
        self._init_gnss_motion(None if still is None else not still)
        if not st.levelled:
            return
        tr = self.track.course(self.p.heading_min_baseline_m, self.p.heading_min_speed_mps,
                               math.radians(self.p.heading_init_std_deg))
        if tr is not None:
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
            self._finish_init(fix.stamp_ns, course, course_std, v, v_var)

    def _try_heading_from_velocity(self, vel: GnssVelocity) -> None:
        st = self._init
        if not st.levelled or st.last_fix is None or 0 not in vel.axes or 1 not in vel.axes:
            return
        if abs(vel.stamp_ns - st.last_fix.stamp_ns) > self.p.fix_max_age_s * _NS:
            return
        ve, vn = vel.v_enu_mps[0], vel.v_enu_mps[1]
        sp = math.hypot(ve, vn)
        sig = math.sqrt(max(vel.var[0], vel.var[1]))
        if sp < self.p.heading_min_speed_mps or sp < 5.0 * sig:
            return
        yaw_std = max(math.radians(self.p.heading_init_std_deg), sig / sp)
        if not st.static:
            self._relevel_in_motion(vel, sp)
        v = vel.v_enu_mps.copy()
        var = np.full(3, self.p.vel_default_std_mps**2)
        var[vel.axes] = vel.var
        if 2 not in vel.axes:
            v[2] = 0.0
            var[2] = 1.0
        self._finish_init(vel.stamp_ns, math.atan2(vn, ve), yaw_std, v, var)

    @staticmethod
    def _gnss_moving(vel: GnssVelocity) -> bool:
        """GNSS horizontal speed above 0.2 m/s and above 3 sigma of its noise."""
        if 0 not in vel.axes or 1 not in vel.axes:
            return False
        sp = math.hypot(vel.v_enu_mps[0], vel.v_enu_mps[1])
        return sp > max(0.2, 3.0 * math.sqrt(max(vel.var[0], vel.var[1])))

    def _relevel_in_motion(self, vel: GnssVelocity, speed: float) -> None:
        """Level again at the heading time, removing the vehicle's own acceleration.

        While moving, the mean specific force is ``f_b = C^T (a^n - g^n)``; levelling on it
        alone tilts the platform by ``a / g`` (10 deg for a car merging at 1.7 m/s^2). For a
        vehicle moving forward, ``a_b ~ [d(speed)/dt, speed * yaw_rate, 0]``: the speed change
        over the IMU window comes from the GNSS velocities, the yaw rate from the gyros.
        Without an older GNSS velocity in the window only the centripetal term is removed.
        """
        st = self._init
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

    def _on_heading(self, stamp: int, yaw: float, std: float) -> None:
        st = self._init
        if self.nav is not None or not st.levelled or st.last_fix is None:
            return
        if abs(stamp - st.last_fix.stamp_ns) > self.p.fix_max_age_s * _NS:
            return
        v = np.zeros(3)
        var = np.full(3, 0.05**2 if st.static else 1.0)
        lv = st.last_vel
        if lv is not None and abs(lv.stamp_ns - stamp) < self.p.fix_max_age_s * _NS:
            v[lv.axes] = lv.v_enu_mps[lv.axes]
            var[lv.axes] = lv.var
        self._finish_init(stamp, yaw, std, v, var)

    def _finish_init(self, stamp: int, yaw: float, yaw_std: float, v_enu, v_var) -> None:
        st = self._init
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
        if self.datum is None:
            self._set_datum(math.radians(fix.lat_deg), math.radians(fix.lon_deg), fix.alt_m)
        self.nav = nav
        self.kf = ErrorStateKF(P0)
        self._sf = None
        self._t_ns = max(stamp, self._last_imu_ns or stamp)
        self.mode = Mode.LOOSE
        self._last_gnss_ns = stamp
        self.monitor.reset(stamp)
        r, pch, yw = dcm_to_rpy(C)
        LOG.info("initialised: roll %.2f pitch %.2f yaw %.2f deg (+-%.1f), %s alignment",
                 math.degrees(r), math.degrees(pch), math.degrees(yw), math.degrees(yaw_std),
                 "static" if st.static else "in-motion")

    # ------------------------------------------------------------------ outputs
    def _set_datum(self, lat: float, lon: float, h: float) -> None:
        self.datum = (lat, lon, h)
        self._C_e_map = earth.rot_ecef_to_enu(lat, lon)
        self._r0_e = earth.geodetic_to_ecef(lat, lon, h)

    def _emit(self, stamp: int, out: list) -> None:
        if self._next_out_ns is None:
            self._next_out_ns = (stamp // self._out_period_ns) * self._out_period_ns
            self._next_status_ns = (stamp // self._status_period_ns) * self._status_period_ns
        if stamp >= self._next_out_ns:
            self._next_out_ns = (stamp // self._out_period_ns + 1) * self._out_period_ns
            if self.nav is not None:
                o = self.output()
                if math.isfinite(float(o.position_map_m.sum()) + float(o.pose_covariance.sum())
                                 + float(o.velocity_map_mps.sum()) + sum(o.orientation_map_xyzw)):
                    out.append(o)
                else:  # never publish NaN (issue 22)
                    self._filter_failed(stamp, "non-finite output")
        if stamp >= self._next_status_ns:
            self._next_status_ns = (stamp // self._status_period_ns + 1) * self._status_period_ns
            out.append(self.status())

    def _update_mode(self) -> None:
        if self.nav is None:
            self.mode = Mode.INITIALIZING
        elif self._last_gnss_ns is not None and self._t_ns is not None and \
                (self._t_ns - self._last_gnss_ns) / _NS > self.p.gnss_timeout_s:
            self.mode = Mode.DEAD_RECKONING
        else:
            self.mode = Mode.LOOSE

    def output(self) -> FusionOutput:
        """The fused state now (at :attr:`time_ns`)."""
        nav = self.nav
        self._update_mode()
        C_ne = earth.rot_ecef_to_enu(nav.lat_rad, nav.lon_rad).T
        C_nm = self._C_e_map @ C_ne  # local ENU -> map ENU (nearly identity)
        r_e = earth.geodetic_to_ecef(nav.lat_rad, nav.lon_rad, nav.h_m)
        pos = self._C_e_map @ (r_e - self._r0_e)
        C_bm = C_nm @ nav.C_bn
        P = self.kf.P
        pose_cov = np.zeros((6, 6))
        Rm = np.zeros((6, 6))
        Rm[:3, :3] = C_nm
        Rm[3:, 3:] = C_nm
        sel = np.r_[0:3, 6:9]
        pose_cov = Rm @ P[np.ix_(sel, sel)] @ Rm.T
        w_b = self._w_last - nav.b_g_radps
        w_in = earth.earth_rate_enu(nav.lat_rad) + earth.transport_rate_enu(nav.lat_rad, nav.h_m,
                                                                            nav.v_enu_mps)
        w_nb = w_b - nav.C_bn.T @ w_in
        twist_cov = np.zeros((6, 6))
        twist_cov[:3, :3] = nav.C_bn.T @ P[VEL, VEL] @ nav.C_bn
        # gyro bias uncertainty plus the white noise of one IMU sample
        twist_cov[3:, 3:] = P[BG, BG] + np.eye(3) * self.noise.gyro**2 / self._dt_imu_s
        return FusionOutput(
            stamp_ns=self._t_ns, position_map_m=pos, orientation_map_xyzw=dcm_to_quat(C_bm),
            velocity_map_mps=C_nm @ nav.v_enu_mps, velocity_body_mps=nav.C_bn.T @ nav.v_enu_mps,
            angular_velocity_body_radps=w_nb, pose_covariance=0.5 * (pose_cov + pose_cov.T),
            twist_covariance=twist_cov, lat_deg=math.degrees(nav.lat_rad),
            lon_deg=math.degrees(nav.lon_rad), alt_m=nav.h_m,
            position_covariance_enu_m2=P[POS, POS].copy(), mode=self.mode)

    def status(self) -> FusionStatus:
        """Health and mode now."""
        self._update_mode()
        c = self.counters
        if self.kf is not None:
            P = self.kf.P
            hstd = math.sqrt(max(P[0, 0] + P[1, 1], 0.0))
            ystd = math.sqrt(max(P[8, 8], 0.0))
            repairs = c.cov_repair
        else:
            hstd = ystd = math.inf
            repairs = 0
        cov_ok = repairs == self._repairs_reported
        self._repairs_reported = repairs
        since = math.inf
        if self._last_gnss_ns is not None and self._t_ns is not None:
            since = max(0.0, (self._t_ns - self._last_gnss_ns) / _NS)
        msg = c.summary()
        odom_active = self._odom_ok_ns is not None and self._t_ns is not None and \
            self._t_ns - self._odom_ok_ns <= self.p.odom_timeout_s * _NS
        if c.odom or c.odom_rejected:
            msg += (f"; odometer {c.odom} updates ({c.odom_rejected} rejected), scale "
                    f"{100.0 * self.odom_scale:+.2f} %" if self._sf is not None else
                    f"; odometer {c.odom} updates ({c.odom_rejected} rejected)")
        nz = self.noise
        if (nz.gyro, nz.accel) != (self.p.gyro_noise_density, self.p.accel_noise_density):
            msg += f"; {nz.describe()}"  # the densities in use differ from the parameters
        if self.mode == Mode.INITIALIZING:
            st = self._init
            msg = ("waiting for IMU levelling" if not st.levelled else
                   "waiting for a fix" if st.last_fix is None else
                   "waiting for a heading (GNSS course or compass)") + "; " + msg
        return FusionStatus(
            stamp_ns=self._t_ns if self._t_ns is not None else 0, mode=self.mode,
            satellites_visible=self._sats_used, satellites_used=self._sats_used,
            time_since_gnss_s=since, nis=self._last_nis, nis_dof=self._last_nis_dof,
            updates_accepted=c.fix_accepted + c.vel_accepted,
            updates_rejected=c.fix_rejected + c.vel_rejected, horizontal_std_m=hstd,
            yaw_std_rad=ystd, covariance_ok=cov_ok, zupt_active=self._zupt_active,
            nhc_active=self._nhc_active, message=msg, odom_active=odom_active)

    # ------------------------------------------------------------------ warnings
    def _warn(self, key: str, msg: str, count: bool = True) -> None:
        if count and hasattr(self.counters, key):
            setattr(self.counters, key, getattr(self.counters, key) + 1)
        n = self._warned.get(key, 0) + 1
        self._warned[key] = n
        self.last_warning = msg
        if n & (n - 1) == 0:  # 1st, 2nd, 4th, 8th ... occurrence
            LOG.warning("%s (x%d)", msg, n)
