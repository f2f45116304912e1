"""The fusion core's data types (issue 15 item 6): the mode, the queued measurements, the
outputs and status, the standstill verdict and the counters. No behaviour beyond formatting.

:class:`InitState` is the self-initialisation's bookkeeping (:mod:`.initialisation`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np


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
    """One evaluation of the standstill detector (:meth:`.standstill.StandstillDetector.test`).

    Each ``t_*`` is a chi-square statistic, each ``gate_*`` its threshold at
    ``zupt_detect_probability``; ``imu_still`` is all three below their gates. ``t_accel`` and
    ``t_gyro`` are NaN when the 10 Hz detector skipped them (the scatter test failed already).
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
    velocity_recoveries: int = 0  # ... of them by the rejected-velocity rule (core/divergence.py)
    imu_rejected: int = 0  # IMU spikes replaced by the last accepted sample
    filter_reset: int = 0  # non-finite covariance/state: the filter started again

    def summary(self) -> str:
        keys = ("imu_duplicate", "imu_invalid", "imu_rejected", "imu_gap", "late", "fix_no_fix",
                "fix_invalid", "fix_rejected", "vel_invalid", "vel_rejected", "reanchor",
                "recoveries", "velocity_recoveries", "filter_reset", "cov_repair", "odom_invalid", "odom_rejected")
        parts = [f"{k}={getattr(self, k)}" for k in keys if getattr(self, k)]
        return ", ".join(parts) if parts else "ok"


@dataclass
class InitState:
    """Self-initialisation bookkeeping (:mod:`.initialisation`)."""

    buf: list = field(default_factory=list)  # (t_s, w_b, f_b) of the alignment window
    levelled: bool = False
    C_bn: np.ndarray | None = None
    b_g: np.ndarray = field(default_factory=lambda: np.zeros(3))
    static: bool = False  # the platform was static at levelling (gyro bias estimated)
    still: bool = False  # ... and has not moved since (bias and levelling still refined)
    gnss_still_seen: bool = False  # a GNSS velocity confirmed the standstill
    odom_still_seen: bool = False  # a fresh odometer speed at zero confirmed it
    levelled_t_s: float | None = None  # when the levelling was done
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


@dataclass
class Residual:
    """One satellite's innovation in a tight epoch (for tests and diagnostics)."""

    svid: int
    kind: str  # "pr" or "prr"
    y: float
    H: np.ndarray
    R: float
    elevation_rad: float
