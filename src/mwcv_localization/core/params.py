"""Parameters of the GPS/INS fusion: the one table of names, defaults, units, ranges.

``PARAMS`` is the single source of the defaults. ``params/fusion.yaml`` mirrors it (checked by a
test); ``params/walk.yaml`` and ``params/comma.yaml`` override a few values for the two real
recordings. The ROS node turns the table into ``declare_parameter`` calls
(the rows are :class:`mwcv_msgs_py.param_table.Param`, as every node's); the offline tools use
:func:`load_params`. No rclpy here.

Noise defaults are those of a consumer MEMS IMU (InvenSense/TDK ICM-4xxxx, Bosch BMI-class data
sheets: accelerometer noise 70-300 ug/sqrt(Hz), gyro 0.004-0.01 deg/s/sqrt(Hz), turn-on bias
up to 20-60 mg and 0.5-1 deg/s). The thesis gives none (thesis-gaps.md, ch.6).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import yaml

from mwcv_msgs_py.param_table import Param as ParamSpec  # the table's row type, as every node's

NODE_NAME = "fusion"


PARAMS: tuple[ParamSpec, ...] = (
    # --- IMU error model (thesis eq. 6-26 and the gyro equation below it)
    # defaults: a consumer MEMS IMU (ICM-426xx/456xx class) in a car, not its datasheet
    # (fusion-robustness.md (c); docs/fusion.md "IMU parameters from a datasheet")
    ParamSpec("accel_noise_density", 3.0e-3, "m/s^2/sqrt(Hz)",
              "accelerometer white noise (velocity random walk)", 1e-6, 10.0),
    ParamSpec("gyro_noise_density", 1.0e-4, "rad/s/sqrt(Hz)",
              "gyro white noise (angle random walk)", 1e-8, 1.0),
    ParamSpec("accel_bias_std", 0.02, "m/s^2",
              "accelerometer bias Gauss-Markov steady-state sigma (eq. 6-26 sigma_f)", 1e-8, 10.0),
    ParamSpec("accel_bias_tau_s", 1000.0, "s", "accelerometer bias correlation time 1/beta_f",
              1.0, 1e9),
    ParamSpec("gyro_bias_std", 5.0e-4, "rad/s",
              "gyro bias Gauss-Markov steady-state sigma (sigma_omega)", 1e-10, 1.0),
    ParamSpec("gyro_bias_tau_s", 1000.0, "s", "gyro bias correlation time 1/beta_omega", 1.0, 1e9),
    ParamSpec("accel_bias_init_std", 0.15, "m/s^2", "initial (turn-on) accelerometer bias sigma",
              1e-6, 10.0),
    ParamSpec("gyro_bias_init_std", 0.01, "rad/s",
              "initial gyro bias sigma when no static alignment was possible", 1e-8, 1.0),
    ParamSpec("imu_mounting_rpy_deg", [0.0, 0.0, 0.0], "deg",
              "orientation of imu_link in base_link, ZYX roll pitch yaw (v_base = R v_imu)",
              read_only=True),
    ParamSpec("imu_noise_source", "max", "",
              "noise densities used: max = the largest of the parameters, the Imu message "
              "covariances and the standstill estimate; parameter = the parameters only",
              read_only=True),
    ParamSpec("imu_noise_in_motion", True, "",
              "with imu_noise_source max: also the in-motion estimate (Hadamard variance of "
              "0.1 s means) for the process noise; off where the body's own motion is not "
              "smooth over 0.3 s (a windscreen mount)", read_only=True),
    ParamSpec("imu_spike_gyro_radps", 1.0, "rad/s",
              "a gyro axis jumping more than this from the last accepted sample is a spike "
              "(replaced by that sample, counted)", 0.01, 1e4),
    ParamSpec("imu_spike_accel_mps2", 20.0, "m/s^2",
              "same for the accelerometer", 0.1, 1e5),
    ParamSpec("imu_max_gap_s", 0.5, "s",
              "IMU intervals longer than this are counted as gaps (still integrated)", 0.001, 60.0),
    # --- GNSS measurements
    ParamSpec("lever_arm_m", [0.0, 0.0, 0.0], "m", "GNSS antenna position in base_link (FLU)",
              read_only=True),
    ParamSpec("fix_default_std_h_m", 2.5, "m",
              "horizontal fix sigma when the NavSatFix covariance is unknown (type 0)", 0.001, 1e4),
    ParamSpec("fix_default_std_v_m", 5.0, "m", "vertical fix sigma when the covariance is unknown",
              0.001, 1e4),
    ParamSpec("fix_min_std_m", 0.02, "m", "floor on each fix sigma (no overconfident fixes)",
              1e-4, 100.0),
    ParamSpec("use_gnss_velocity", True, "", "fuse /gps/vel when present"),
    ParamSpec("vel_default_std_mps", 0.2, "m/s", "GNSS velocity sigma when its variance is 0",
              1e-4, 100.0),
    ParamSpec("vel_min_std_mps", 0.02, "m/s", "floor on each GNSS velocity sigma", 1e-5, 10.0),
    ParamSpec("gate_probability", 0.9999, "",
              "chi-square innovation gate: reject updates with NIS above this quantile", 0.5,
              0.99999999),
    ParamSpec("gate_max_consecutive", 10, "",
              "after this many consecutive rejected fixes, re-anchor position/velocity to GNSS", 1,
              100000),
    ParamSpec("gate_min_std_m", 0.3, "m",
              "fix gate floor: the NIS gate uses max(R, this^2) (a cm covariance cannot lock "
              "the filter out; the gain keeps R)", 0.0, 100.0),
    # 0 (off): on the walk recording a 0.2 m/s floor accepted the 47 of 475 hand-swing Doppler
    # velocities the plain gate rejects and doubled the 10 s outage error (0.7 -> 1.5 m)
    ParamSpec("gate_min_std_mps", 0.0, "m/s", "GNSS velocity gate floor (as gate_min_std_m; "
              "0 = off)", 0.0, 100.0),
    ParamSpec("reject_timeout_s", 3.0, "s",
              "fixes rejected for this long (or gate_max_consecutive in a row): re-initialise "
              "from the GNSS track", 0.1, 3600.0),
    ParamSpec("nis_window_s", 20.0, "s", "window of the fix NIS consistency check", 1.0, 3600.0),
    ParamSpec("nis_alarm_probability", 0.999, "",
              "windowed fix NIS above this chi-square quantile: re-initialise from the GNSS "
              "track", 0.5, 0.99999999),
    ParamSpec("nis_alarm_ratio", 4.0, "",
              "... and only when the window's mean NIS per dof is above this (GNSS errors are "
              "correlated in time)", 1.0, 1e6),
    ParamSpec("nis_min_count", 5, "", "fixes needed in the window before the NIS check", 1,
              100000),
    ParamSpec("recover_cooldown_s", 20.0, "s",
              "no NIS-triggered re-initialisation within this time of the last one", 0.0,
              3600.0),
    ParamSpec("gnss_timeout_s", 2.0, "s",
              "no accepted GNSS update for this long -> mode DEAD_RECKONING", 0.05, 3600.0),
    # --- self-initialisation
    ParamSpec("align_window_s", 1.0, "s", "IMU window for levelling and the static test", 0.05,
              60.0),
    ParamSpec("static_gyro_std_radps", 0.01, "rad/s",
              "static if every gyro axis std over the window is below this", 1e-6, 1.0),
    ParamSpec("static_accel_std_mps2", 0.1, "m/s^2",
              "static if every accelerometer axis std over the window is below this", 1e-5, 10.0),
    ParamSpec("static_gyro_mean_radps", 0.05, "rad/s",
              "still (vibration-proof): window-mean rate below this and GNSS fixes say still",
              1e-6, 10.0),
    ParamSpec("static_gravity_tol_mps2", 0.3, "m/s^2",
              "... and window-mean specific force within this of gravity", 1e-4, 10.0),
    ParamSpec("static_wait_gnss_s", 5.0, "s",
              "an IMU window too noisy for the variance test waits this long for the fixes to "
              "decide standstill before levelling as moving", 0.0, 600.0),
    ParamSpec("heading_min_speed_mps", 1.0, "m/s",
              "GNSS speed needed to take the initial heading from the course", 0.05, 100.0),
    ParamSpec("heading_min_baseline_m", 2.0, "m",
              "fix-to-fix distance needed for a course when there is no /gps/vel", 0.01, 1000.0),
    ParamSpec("heading_init_std_deg", 5.0, "deg",
              "sigma of the initial heading (course vs body axis: crab, mounting)", 0.01, 180.0),
    ParamSpec("level_init_std_deg", 2.0, "deg",
              "sigma of roll/pitch levelled while moving (static: from accelerometer bias)", 0.01,
              90.0),
    ParamSpec("fix_max_age_s", 1.0, "s",
              "a fix older than this is not used to initialise the position", 0.01, 60.0),
    # --- frames, timing, outputs
    ParamSpec("datum", "", "deg, deg, m",
              "map origin 'lat_deg, lon_deg, alt_m' (ellipsoidal); empty = first accepted fix",
              read_only=True),
    ParamSpec("output_rate_hz", 20.0, "Hz", "odometry / gps/filtered output rate", 0.1, 1000.0),
    ParamSpec("status_rate_hz", 2.0, "Hz", "LocalizationStatus rate", 0.01, 100.0),
    ParamSpec("cov_period_s", 0.05, "s",
              "covariance propagation period (Phi accumulated over IMU steps)", 0.0, 1.0),
    ParamSpec("latency_window_s", 0.1, "s",
              "measurements are processed this long after their stamp; older ones are late",
              0.0, 10.0),
    ParamSpec("latency_window_max_s", 0.4, "s",
              "the window follows 1.5x the largest delay of the last 10 s between a "
              "measurement and the IMU stream (a loaded machine, a graph faster than real "
              "time), gradually, up to this; <= latency_window_s: fixed",
              0.0, 10.0),
    # --- ground-vehicle constraints (not in the thesis; on by default: the MWCV is wheeled)
    ParamSpec("zupt_enabled", True, "",
              "at a detected standstill: zero-velocity, zero-angular-rate and heading-hold "
              "updates"),
    ParamSpec("zupt_std_mps", 0.02, "m/s", "sigma of the zero-velocity pseudo-measurement", 1e-5,
              10.0),
    ParamSpec("zupt_rate_std_radps", 1.0e-4, "rad/s",
              "sigma added to the window-mean noise of the zero-angular-rate update", 0.0, 1.0),
    ParamSpec("zupt_heading_hold", True, "",
              "while still, hold the yaw uncertainty at its value when the stop began"),
    ParamSpec("zupt_rate_hz", 10.0, "Hz", "rate of the standstill test and updates", 0.1, 1000.0),
    ParamSpec("zupt_window_s", 0.5, "s", "IMU window of the standstill detector", 0.05, 10.0),
    ParamSpec("zupt_noise_scale", 2.0, "",
              "standstill detector: IMU noise at rest as a multiple of the noise densities "
              "(vibration margin)", 1.0, 1000.0),
    ParamSpec("zupt_detect_probability", 0.999, "",
              "standstill detector: chi-square quantile of each test (a true standstill passes "
              "it with this probability)", 0.5, 0.999999),
    ParamSpec("zupt_max_speed_mps", 0.5, "m/s",
              "no standstill while the filter's horizontal speed is above this (an IMU cannot "
              "tell constant velocity from rest)", 0.0, 10.0),
    ParamSpec("zupt_cmd_deadband", 1.0e-3, "",
              "wheel commands with every |value| at or below this count as zero", 0.0, 1e6),
    ParamSpec("zupt_cmd_timeout_s", 0.5, "s",
              "wheel commands older than this are ignored by the standstill detector", 0.01,
              60.0),
    ParamSpec("nhc_enabled", True, "",
              "non-holonomic constraint: no lateral/vertical velocity of the nhc_point_m"),
    ParamSpec("nhc_std_mps", 0.1, "m/s", "sigma of the lateral body velocity", 1e-4, 100.0),
    ParamSpec("nhc_vertical_std_mps", 0.1, "m/s", "sigma of the vertical body velocity", 1e-4,
              100.0),
    ParamSpec("nhc_vertical", True, "",
              "constrain the vertical body velocity too (off: lateral only)"),
    ParamSpec("nhc_lateral_consider_along_track", False, "",
              "the lateral NHC row leaves the along-track channel uncorrected too (robust to "
              "model errors, loses what turns reveal of the along-track errors)"),
    ParamSpec("nhc_vertical_consider_along_track", False, "",
              "the vertical NHC row leaves forward velocity/position, pitch, x accelerometer "
              "and y gyro bias uncorrected (Schmidt consider states: suspension pitch)"),
    ParamSpec("nhc_suspension_pitch_deg_per_mps2", 0.5, "deg/(m/s^2)",
              "suspension pitch (squat/dive) per m/s^2 of longitudinal acceleration: the "
              "vertical NHC row's sigma grows by this x acceleration x speed", 0.0, 10.0),
    # 1 s (issue 15): the squat lasts as long as the acceleration of a speed change (2-6 s in
    # town) and a car's pitch mode (~1-1.5 Hz, damped) smooths it over about a second, so 1 s
    # is the short end; the variance term is x 2 tau f (fusion.LooseFusion._nhc_vertical_var)
    ParamSpec("nhc_suspension_corr_s", 1.0, "s",
              "correlation time of the suspension term of the vertical NHC row: its variance "
              "is x 2 x this x nhc_rate_hz (at least x1; 0 = white)", 0.0, 60.0),
    ParamSpec("nhc_rate_hz", 10.0, "Hz", "rate of the non-holonomic updates", 0.1, 1000.0),
    ParamSpec("nhc_min_speed_mps", 1.0, "m/s", "apply the constraint only above this speed", 0.0,
              100.0),
    ParamSpec("nhc_point_m", [0.0, 0.0, 0.0], "m",
              "point without lateral/vertical velocity (rear-axle centre on the ground) in "
              "base_link, from the IMU (the filter's origin)", read_only=True),
    # --- forward speed (wheel odometer, /vehicle/speed); used whenever a source publishes
    ParamSpec("odom_enabled", True, "",
              "forward-speed updates from vehicle/speed (nothing happens without a publisher)"),
    ParamSpec("odom_std_mps", 0.05, "m/s",
              "sigma of one speed sample: used when its variance is 0 (unknown), and a floor on "
              "a given variance", 1e-4, 100.0),
    ParamSpec("odom_rate_hz", 10.0, "Hz",
              "at most this many speed updates per second (the first sample of each period)",
              0.1, 1000.0),
    ParamSpec("odom_point_m", [0.0, 0.0, 0.0], "m",
              "point whose forward speed the odometer measures (e.g. the centre of the wheels "
              "it averages) in base_link, from the IMU", read_only=True),
    ParamSpec("odom_scale_state", True, "",
              "estimate the odometer scale factor as a 16th state (mode loose; the raw modes, "
              "whose states 15-16 are the clock, add odom_scale_std x speed to the noise)"),
    ParamSpec("odom_scale_std", 0.02, "",
              "odometer scale-factor error sigma (measured = (1 + s) x true): the state's "
              "prior, or the noise term without the state (tyre radius: wear, pressure, load)",
              0.0, 0.5),
    ParamSpec("odom_scale_rw", 2.0e-5, "1/sqrt(s)",
              "random walk of the scale-factor state (tyre warm-up, pressure)", 0.0, 0.1),
    ParamSpec("odom_consider_vertical", False, "",
              "the odometer row leaves up position/velocity, pitch, y gyro and z accelerometer "
              "bias uncorrected (consider states: a suspension-pitched body's speed says little "
              "about its climb)"),
    ParamSpec("odom_timeout_s", 0.5, "s",
              "a speed older than this is stale: no standstill evidence, odom_active false",
              0.01, 60.0),
    ParamSpec("odom_still_mps", 0.05, "m/s",
              "standstill detector: a fresh speed at or below this lifts the filter-speed veto, "
              "above it vetoes a standstill", 0.0, 10.0),
    # --- raw GNSS (issue 6): GPS KF (Sec. 6.3.1), tightly coupled mode, switching (Sec. 6.2)
    ParamSpec("mode", "loose", "",
              "GNSS coupling: loose (gps/fix + gps/vel), loose_raw (the 8-state GPS KF on "
              "gnss/raw, fused loosely), tight (per-satellite pseudorange/rate updates), "
              "switching (loose_raw with enough credible satellites, else tight)",
              read_only=True),
    ParamSpec("raw_elevation_mask_deg", 10.0, "deg",
              "satellites below this elevation (from the current estimate) are not used", -5.0,
              60.0),
    ParamSpec("raw_cn0_mask_dbhz", 20.0, "dB-Hz",
              "satellites below this C/N0 are not used (0 in a message = unknown: kept)", 0.0,
              60.0),
    ParamSpec("raw_pr_sigma_zenith_m", 1.0, "m",
              "pseudorange sigma model at zenith and C/N0 >= raw_cn0_ref_dbhz (floor on the "
              "message sigma; x sqrt(1/2 + 1/(2 sin^2 el)) x 10^((ref - cn0)/20))", 0.01, 1000.0),
    ParamSpec("raw_prr_sigma_zenith_mps", 0.05, "m/s",
              "pseudorange-rate sigma model at zenith (same elevation/C/N0 scaling)", 1e-4,
              100.0),
    ParamSpec("raw_cn0_ref_dbhz", 40.0, "dB-Hz",
              "C/N0 at and above which the sigma model has no C/N0 penalty", 0.0, 70.0),
    ParamSpec("raw_gate_probability", 0.999, "",
              "per-satellite chi-square(1) gate of each pseudorange and rate (outlier "
              "rejection)", 0.5, 0.99999999),
    ParamSpec("clock_h0", 2.0e-19, "s",
              "receiver clock Allan coefficient h0 (white frequency; TCXO)", 0.0, 1e-12),
    ParamSpec("clock_h_2", 2.0e-20, "1/s",
              "receiver clock Allan coefficient h_-2 (random-walk frequency; TCXO)", 0.0, 1e-12),
    ParamSpec("gpskf_accel_psd_h", 1.0, "m^2/s^3",
              "GPS KF constant-velocity model: horizontal white acceleration PSD", 1e-6, 1e4),
    ParamSpec("gpskf_accel_psd_v", 0.1, "m^2/s^3",
              "GPS KF constant-velocity model: vertical white acceleration PSD", 1e-6, 1e4),
    ParamSpec("gpskf_max_pdop", 50.0, "",
              "GPS KF solution credible only with PDOP at most this", 1.0, 1e6),
    ParamSpec("gpskf_max_hstd_m", 10.0, "m",
              "GPS KF solution credible only with a horizontal sigma at most this", 0.01, 1e5),
    ParamSpec("switch_min_satellites", 4, "",
              "switching: below this many usable satellites (or no credible, consistent GPS "
              "KF solution) go tight at once", 1, 32),
    ParamSpec("switch_up_margin", 1, "",
              "switching: back to loose only with switch_min_satellites + this many (hysteresis)",
              0, 16),
    ParamSpec("switch_up_epochs", 5, "",
              "switching: ... for this many consecutive epochs", 1, 10000),
    ParamSpec("raw_exclude_svids", "", "",
              "GPS PRNs not used, comma-separated, optionally '@S': from S seconds after the "
              "first raw epoch (experiments: withhold satellites, e.g. '27@20')",
              read_only=True),
)

BY_NAME: dict[str, ParamSpec] = {p.name: p for p in PARAMS}


class FusionParams:
    """Validated parameter values (attribute access), defaults from :data:`PARAMS`.

    Raises
    ------
    ValueError
        Unknown name, wrong type, or a value outside its range (the message names both).

    Examples
    --------
    >>> FusionParams(output_rate_hz=50.0).output_rate_hz
    50.0
    >>> FusionParams(output_rate_hz=-1.0)
    Traceback (most recent call last):
    ...
    ValueError: fusion parameter 'output_rate_hz' = -1.0 outside its range [0.1, 1000.0] [Hz]
    """

    def __init__(self, **overrides: Any) -> None:
        values = {p.name: p.default for p in PARAMS}
        for k, v in overrides.items():
            if k not in BY_NAME:
                raise ValueError(f"unknown fusion parameter '{k}'; known: {', '.join(BY_NAME)}")
            values[k] = _check(BY_NAME[k], v)
        self.__dict__.update(values)
        self.datum_lla = parse_datum(values["datum"])

    def as_dict(self) -> dict[str, Any]:
        return {p.name: getattr(self, p.name) for p in PARAMS}


def _check(spec: ParamSpec, v: Any) -> Any:
    d = spec.default
    if isinstance(d, bool):
        if not isinstance(v, bool):
            raise ValueError(f"fusion parameter '{spec.name}' must be true/false, got {v!r}")
        return v
    if isinstance(d, int):
        if isinstance(v, bool) or not isinstance(v, int):
            raise ValueError(f"fusion parameter '{spec.name}' must be an integer, got {v!r}")
    elif isinstance(d, float):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ValueError(f"fusion parameter '{spec.name}' must be a number, got {v!r}")
        v = float(v)
    elif isinstance(d, list):
        if not isinstance(v, (list, tuple)) or len(v) != len(d) or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                for x in v):
            raise ValueError(f"fusion parameter '{spec.name}' must be a list of {len(d)} finite "
                             f"numbers [{spec.unit}], got {v!r}")
        return [float(x) for x in v]
    elif isinstance(d, str):
        if not isinstance(v, str):
            raise ValueError(f"fusion parameter '{spec.name}' must be a string, got {v!r}")
        return v
    if isinstance(v, float) and not math.isfinite(v):
        raise ValueError(f"fusion parameter '{spec.name}' must be finite, got {v}")
    if (spec.lo is not None and v < spec.lo) or (spec.hi is not None and v > spec.hi):
        raise ValueError(f"fusion parameter '{spec.name}' = {v} outside its range "
                         f"[{spec.lo}, {spec.hi}] [{spec.unit}]")
    return v


def parse_datum(text: str) -> tuple[float, float, float] | None:
    """``"lat_deg, lon_deg, alt_m"`` -> tuple; ``""`` -> None (first fix)."""
    if not text.strip():
        return None
    try:
        lat, lon, alt = (float(x) for x in text.replace(",", " ").split())
    except ValueError:
        raise ValueError(f"fusion parameter 'datum' must be 'lat_deg, lon_deg, alt_m' or empty, "
                         f"got {text!r}") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and -1e4 < alt < 1e5):
        raise ValueError(f"fusion parameter 'datum' out of range (lat [-90, 90], lon [-180, 180] "
                         f"deg, alt (-1e4, 1e5) m): {text!r}")
    return lat, lon, alt


def read_yaml_overrides(path: str | Path) -> dict[str, Any]:
    """The ``ros__parameters`` mapping of a ROS parameter file (node key ``fusion`` or ``/**``)."""
    data = yaml.safe_load(Path(path).read_text())
    if not isinstance(data, Mapping):
        raise ValueError(f"{path}: not a ROS parameter file (expected 'fusion: ros__parameters:')")
    for key in (NODE_NAME, f"/{NODE_NAME}", "/**"):
        if key in data:
            sec = data[key]
            if not isinstance(sec, Mapping) or "ros__parameters" not in sec:
                raise ValueError(f"{path}: '{key}' has no 'ros__parameters' mapping")
            return dict(sec["ros__parameters"] or {})
    raise ValueError(f"{path}: no '{NODE_NAME}: ros__parameters:' section (keys: {list(data)})")


def load_params(*paths: str | Path, **overrides: Any) -> FusionParams:
    """Defaults <- each YAML file in order <- keyword overrides."""
    values: dict[str, Any] = {}
    for p in paths:
        values.update(read_yaml_overrides(p))
    values.update(overrides)
    return FusionParams(**values)


PARAMS_DIR = Path(__file__).resolve().parent.parent / "params"
