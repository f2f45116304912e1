"""The plant's sensor suite: IMU, compass, GNSS and wheel-odometer emulators stepped with the plant.

The emulators run inside the plant's step loop (``plant_node`` and the offline tools of
``mwcv_sim.cli`` call :meth:`SensorSuite.step` after every plant step), so the IMU can sample
at any divisor of the plant rate (200 Hz by default) from the exact plant state, not from
100 Hz ground-truth messages, and the noise depends only on the seed and the step count,
never on the wall clock or on DDS timing.

:data:`SENSOR_PARAMS` is the one place the sensor parameters and their defaults are spelled;
the plant node turns it into its ROS parameter table (``plant.yaml`` mirrors it, tested).
Sensor ``k`` samples at plant steps ``j`` with ``j % n_k == 0`` (``j >= 1``), ``n_k = rate_hz /
sensor_rate_hz``, so sample times are exact multiples of the sensor period in sim time.

The wheel odometer (``vehicle/speed``: forward speed with a scale error and white noise,
:class:`OdometerEmulator`) is stepped by :meth:`SensorSuite.step_odometer`, beside
:meth:`SensorSuite.step`, whose outputs (imu, compass, gnss) the offline tools map to their
topics one to one; ``mwcv_sim.msgs`` builds their messages (``vehicle/speed`` as kind ``odom``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mwcv_msgs_py.geodesy import Datum, GpsEpoch

from .compass import CompassEmulator, CompassModel
from .gnss import Almanac, GnssConfig, GnssEpochOutput, GnssReceiver
from .imu import ImuEmulator, ImuErrorModel, ImuSample
from .truth import TruthState, planar_truth

#: (name, default, unit, description, lo, hi) - the sensor part of the plant's parameter table.
SENSOR_PARAMS: list[tuple[str, Any, str, str, float | None, float | None]] = [
    ("seed", 0, "", "seed of all sensor noise (IMU, compass and GNSS draw from independent streams of it)", 0, 2**31 - 1),
    ("datum_lat_deg", 43.9455, "deg", "geodetic latitude of the map origin (default: UOIT, Oshawa ON)", -90.0, 90.0),
    ("datum_lon_deg", -78.8964, "deg", "longitude of the map origin", -180.0, 180.0),
    ("datum_alt_m", 84.0, "m", "ellipsoidal height of the map origin (approx. 120 m orthometric - 36 m geoid)", -1000.0, 100000.0),
    ("gps_start_week", 1987, "week", "GPS week at sim time 0 (full week number)", 0, 9999),
    ("gps_start_tow_s", 585000.0, "s", "GPS time of week at sim time 0 (default: 10 satellites above 10 deg)", 0.0, 604799.999),
    ("imu_enabled", True, "", "publish imu/data (sensor_msgs/Imu) from the plant state", None, None),
    ("imu_rate_hz", 100.0, "Hz", "IMU sample rate; a divisor of rate_hz", 0.1, 10000.0),
    ("imu_gyro_noise_density_radps_rthz", 8.7e-5, "rad/s/sqrt(Hz)", "gyro white noise (angle random walk)", 0.0, 1.0),
    ("imu_gyro_bias_sigma_radps", 8.7e-4, "rad/s", "gyro Gauss-Markov bias sigma (thesis eq. 6-26)", 0.0, 1.0),
    ("imu_gyro_bias_tau_s", 300.0, "s", "gyro bias correlation time 1/beta (eq. 6-26)", 1e-3, 1e9),
    ("imu_accel_noise_density_mps2_rthz", 3.9e-3, "m/s^2/sqrt(Hz)", "accelerometer white noise (velocity random walk)", 0.0, 10.0),
    ("imu_accel_bias_sigma_mps2", 0.05, "m/s^2", "accelerometer Gauss-Markov bias sigma (eq. 6-26)", 0.0, 10.0),
    ("imu_accel_bias_tau_s", 600.0, "s", "accelerometer bias correlation time 1/beta (eq. 6-26)", 1e-3, 1e9),
    ("compass_enabled", True, "", "publish compass/heading (CMPS11-like) from the plant yaw", None, None),
    ("compass_rate_hz", 20.0, "Hz", "compass output rate; a divisor of rate_hz", 0.1, 10000.0),
    ("compass_noise_sigma_deg", 0.5, "deg", "compass white noise", 0.0, 30.0),
    ("compass_bias_deg", 1.0, "deg", "compass constant bias (ENU-yaw sense)", -180.0, 180.0),
    ("compass_resolution_deg", 0.1, "deg", "output resolution of the native bearing (CMPS11: 0.1); 0 = none", 0.0, 10.0),
    ("compass_average_samples", 1, "", "moving average over the last N outputs (1 = none, see docs/sim.md)", 1, 1000),
    ("gnss_enabled", True, "", "publish gnss/raw, gps/fix and gps/vel from the simulated GPS receiver", None, None),
    ("gnss_rate_hz", 1.0, "Hz", "receiver epoch rate (thesis: 1 Hz SiRF IV); a divisor of rate_hz", 0.01, 100.0),
    ("gnss_almanac", "", "", "YAML almanac file; empty = mwcv_sim/data/almanac_gps.yaml", None, None),
    ("gnss_elevation_mask_deg", 10.0, "deg", "satellites below this elevation are not tracked", -5.0, 60.0),
    ("gnss_schedule_times_s", [0.0], "s", "start times of the visibility schedule (sim time)", None, None),
    ("gnss_schedule_counts", [-1], "", "satellites tracked from each time on: -1 all above mask, 0 outage, n highest", None, None),
    ("gnss_pr_sigma_m", 0.5, "m", "white pseudorange noise at zenith", 0.0, 1000.0),
    ("gnss_pr_correlated_sigma_m", 1.5, "m", "Gauss-Markov pseudorange error at zenith (residual atmosphere, multipath)", 0.0, 1000.0),
    ("gnss_pr_correlated_tau_s", 300.0, "s", "correlation time of the pseudorange error", 1e-3, 1e9),
    ("gnss_prr_sigma_mps", 0.05, "m/s", "white pseudorange-rate (Doppler) noise at zenith", 0.0, 100.0),
    ("gnss_iono_vertical_delay_m", 3.0, "m", "vertical ionospheric delay (x obliquity; published in iono_delay_m)", 0.0, 100.0),
    ("gnss_tropo_zenith_delay_m", 2.4, "m", "zenith tropospheric delay (x mapping; published in tropo_delay_m)", 0.0, 10.0),
    ("gnss_clock_bias0_s", 1.0e-4, "s", "receiver clock offset at sim time 0", -1.0, 1.0),
    ("gnss_clock_drift0_sps", 1.0e-7, "s/s", "receiver clock drift at sim time 0", -1e-3, 1e-3),
    ("gnss_clock_h0", 2.0e-19, "s", "clock Allan coefficient h0 (white frequency; TCXO, Brown & Hwang)", 0.0, 1e-12),
    ("gnss_clock_h_2", 2.0e-20, "1/s", "clock Allan coefficient h_-2 (random-walk frequency; TCXO)", 0.0, 1e-12),
    ("gnss_cn0_zenith_dbhz", 48.0, "dB-Hz", "C/N0 at zenith (linear in sin(elevation))", 1.0, 70.0),
    ("gnss_cn0_horizon_dbhz", 32.0, "dB-Hz", "C/N0 at the horizon", 1.0, 70.0),
    ("gnss_max_pdop", 50.0, "", "no fix above this PDOP (the 4 highest satellites can give PDOP ~20)", 1.0, 1e6),
    ("odom_enabled", True, "", "publish vehicle/speed (wheel odometer: forward speed) from the plant speed", None, None),
    ("odom_rate_hz", 20.0, "Hz", "wheel-speed output rate; a divisor of rate_hz (20 Hz also divides the 20 Hz sysid plant)", 0.1, 10000.0),
    ("odom_noise_sigma_mps", 0.02, "m/s", "white noise of each speed sample (encoder quantisation, vibration)", 0.0, 10.0),
    ("odom_scale_error", 0.01, "", "scale error e of the speed: measured = (1 + e) x true (tyre radius; unknown to the fusion)", -0.5, 0.5),
]

SENSOR_DEFAULTS: dict[str, Any] = {p[0]: p[1] for p in SENSOR_PARAMS}

# Independent random streams per emulator: default_rng([seed, STREAM]).
STREAM_IMU, STREAM_COMPASS, STREAM_GNSS, STREAM_ODOM = 1, 2, 3, 4


def sensor_period_steps(name: str, rate_hz: float, plant_rate_hz: float) -> int:
    """Plant steps per sensor sample; ValueError unless ``rate_hz`` divides the plant rate."""
    n = int(round(plant_rate_hz / rate_hz)) if rate_hz > 0 else 0
    if n < 1 or abs(n * rate_hz - plant_rate_hz) > 1e-9 * plant_rate_hz:
        divs = [plant_rate_hz / k for k in (1, 2, 4, 5, 10) if plant_rate_hz / k >= 1]
        raise ValueError(f"{name} = {rate_hz:g} Hz must divide the plant rate_hz ({plant_rate_hz:g} Hz) "
                         f"exactly; allowed e.g. {', '.join(f'{d:g}' for d in divs)} Hz")
    return n


def gnss_config(p: dict) -> GnssConfig:
    return GnssConfig(
        elevation_mask_deg=p["gnss_elevation_mask_deg"],
        schedule_times_s=tuple(float(t) for t in p["gnss_schedule_times_s"]),
        schedule_counts=tuple(int(c) for c in p["gnss_schedule_counts"]),
        pr_sigma_m=p["gnss_pr_sigma_m"], pr_correlated_sigma_m=p["gnss_pr_correlated_sigma_m"],
        pr_correlated_tau_s=p["gnss_pr_correlated_tau_s"], prr_sigma_mps=p["gnss_prr_sigma_mps"],
        iono_vertical_delay_m=p["gnss_iono_vertical_delay_m"],
        tropo_zenith_delay_m=p["gnss_tropo_zenith_delay_m"],
        clock_bias0_s=p["gnss_clock_bias0_s"], clock_drift0_sps=p["gnss_clock_drift0_sps"],
        clock_h0=p["gnss_clock_h0"], clock_h_2=p["gnss_clock_h_2"],
        cn0_zenith_dbhz=p["gnss_cn0_zenith_dbhz"], cn0_horizon_dbhz=p["gnss_cn0_horizon_dbhz"],
        max_pdop=p["gnss_max_pdop"])


@dataclass
class CompassSample:
    t_s: float
    yaw_rad: float


@dataclass
class SpeedSample:
    """One wheel-odometer output: forward speed of base_link [m/s] and its noise sigma."""

    t_s: float
    speed_mps: float
    sigma_mps: float


class OdometerEmulator:
    """Wheel odometer: ``v_meas = (1 + e) v_x + w`` with ``v_x`` the forward (body x) speed of
    ``base_link``, a constant scale error ``e`` (effective tyre radius vs the nominal one) and
    white ``w ~ N(0, sigma^2)``. Signed (negative when reversing; the plant only drives
    forward). The sigma is published as the message variance."""

    def __init__(self, noise_sigma_mps: float, scale_error: float, rng: np.random.Generator) -> None:
        if not (math.isfinite(noise_sigma_mps) and noise_sigma_mps >= 0.0):
            raise ValueError(f"odom_noise_sigma_mps must be >= 0, got {noise_sigma_mps}")
        if not (math.isfinite(scale_error) and abs(scale_error) <= 0.5):
            raise ValueError(f"odom_scale_error must be in [-0.5, 0.5], got {scale_error}")
        self.sigma = float(noise_sigma_mps)
        self.scale_error = float(scale_error)
        self.rng = rng

    def sample(self, truth: TruthState) -> SpeedSample:
        c, s = math.cos(truth.yaw_rad), math.sin(truth.yaw_rad)
        v_x = float(truth.vel_map_mps[0] * c + truth.vel_map_mps[1] * s)
        v = (1.0 + self.scale_error) * v_x + self.sigma * float(self.rng.normal())
        return SpeedSample(truth.t_s, v, self.sigma)


class SensorSuite:
    """All enabled emulators, stepped once per plant step.

    Parameters
    ----------
    params : dict
        Values for the :data:`SENSOR_PARAMS` names (missing ones take the defaults).
    plant_rate_hz : float
        The plant's integration rate (``rate_hz``); every sensor rate must divide it.
    """

    def __init__(self, params: dict | None = None, plant_rate_hz: float = 200.0) -> None:
        unknown = set(params or {}) - set(SENSOR_DEFAULTS)
        if unknown:
            raise ValueError(f"unknown sensor parameters {sorted(unknown)}")
        p = {**SENSOR_DEFAULTS, **(params or {})}
        self.params = p
        self.plant_rate_hz = float(plant_rate_hz)
        self.datum = Datum(p["datum_lat_deg"], p["datum_lon_deg"], p["datum_alt_m"])
        self.start = GpsEpoch(int(p["gps_start_week"]), float(p["gps_start_tow_s"]))
        seed = int(p["seed"])
        if not 0 <= seed < 2**63:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.imu = self.compass = self.gnss = self.odometer = None
        if p["imu_enabled"]:
            self.n_imu = sensor_period_steps("imu_rate_hz", p["imu_rate_hz"], self.plant_rate_hz)
            model = ImuErrorModel(p["imu_gyro_noise_density_radps_rthz"], p["imu_gyro_bias_sigma_radps"],
                                  p["imu_gyro_bias_tau_s"], p["imu_accel_noise_density_mps2_rthz"],
                                  p["imu_accel_bias_sigma_mps2"], p["imu_accel_bias_tau_s"])
            self.imu = ImuEmulator(model, p["imu_rate_hz"], self.datum,
                                   np.random.default_rng([seed, STREAM_IMU]))
        if p["compass_enabled"]:
            self.n_compass = sensor_period_steps("compass_rate_hz", p["compass_rate_hz"], self.plant_rate_hz)
            cm = CompassModel(math.radians(p["compass_noise_sigma_deg"]), math.radians(p["compass_bias_deg"]),
                              math.radians(p["compass_resolution_deg"]), int(p["compass_average_samples"]))
            self.compass = CompassEmulator(cm, np.random.default_rng([seed, STREAM_COMPASS]))
        if p["gnss_enabled"]:
            self.n_gnss = sensor_period_steps("gnss_rate_hz", p["gnss_rate_hz"], self.plant_rate_hz)
            alm = Almanac.load(p["gnss_almanac"] or None)
            self.gnss = GnssReceiver(alm, self.start, gnss_config(p),
                                     np.random.default_rng([seed, STREAM_GNSS]))
        if p["odom_enabled"]:
            self.n_odom = sensor_period_steps("odom_rate_hz", p["odom_rate_hz"], self.plant_rate_hz)
            self.odometer = OdometerEmulator(p["odom_noise_sigma_mps"], p["odom_scale_error"],
                                             np.random.default_rng([seed, STREAM_ODOM]))

    def step(self, k: int, truth: TruthState) -> list[tuple[str, Any]]:
        """Outputs due after plant step ``k`` (1-based), in the order imu, compass, gnss."""
        out: list[tuple[str, Any]] = []
        if k < 1:
            return out
        if self.imu is not None and k % self.n_imu == 0:
            out.append(("imu", self.imu.sample(truth)))
        if self.compass is not None and k % self.n_compass == 0:
            out.append(("compass", CompassSample(truth.t_s, self.compass.sample(truth.yaw_rad))))
        if self.gnss is not None and k % self.n_gnss == 0:
            R_me = self.datum.R_enu_ecef.T
            out.append(("gnss", self.gnss.epoch(truth.t_s, self.datum.map_to_ecef(truth.pos_map_m),
                                                R_me @ truth.vel_map_mps)))
        return out


    def step_odometer(self, k: int, truth: TruthState) -> list[SpeedSample]:
        """Wheel-speed samples due after plant step ``k`` (1-based; empty when disabled)."""
        if self.odometer is None or k < 1 or k % self.n_odom:
            return []
        return [self.odometer.sample(truth)]


def truth_from_plant(plant, t_s: float, prev_speed_mps: float | None = None) -> TruthState:
    """TruthState of a :class:`~mwcv_msgs_py.plant_model.HeadingPlant` after a step.

    ``dU/dt`` is the speed change over the last step (the plant's speed is a parameter that
    only changes by steps, so it is zero except on the step after a change).
    """
    U = plant.speed_mps
    a = 0.0 if prev_speed_mps is None else (U - prev_speed_mps) / plant.dt_s
    return planar_truth(t_s, float(plant.pos[0]), float(plant.pos[1]), plant.yaw_rad,
                        plant.yaw_rate_radps, U, a)


__all__ = ["SENSOR_PARAMS", "SENSOR_DEFAULTS", "SensorSuite", "CompassSample", "ImuSample",
           "GnssEpochOutput", "truth_from_plant", "sensor_period_steps", "gnss_config",
           "OdometerEmulator", "SpeedSample"]
