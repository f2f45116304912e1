"""Strapdown IMU emulator: ideal rates and specific force from the truth motion, plus errors.

Truth (see :mod:`mwcv_sim.core.truth`): the plant moves on the ``map`` plane, the ENU tangent
plane at the datum, which is fixed to the rotating Earth. With the body attitude
``C_e^b`` (``base_link`` = ``map`` rotated by the yaw about its up axis; IMU axes = FLU
``base_link``, no lever arm) the ideal sensor outputs are

* angular rate ``w_ib^b = C_e^b w_ie^e + [0, 0, r]`` (Earth rate + yaw rate),
* specific force ``f^b = C_e^b (a^e + 2 w_ie^e x v^e - g^e(r^e))`` with ``a^e``, ``v^e`` the
  acceleration and velocity relative to the Earth and ``g^e`` WGS-84 normal gravity (it
  includes the centrifugal term) along the ellipsoid normal of the current point. At rest
  this is ``+gamma`` on the up axis (REP-145: specific force includes gravity).

The map is flat, so far from the datum the ellipsoid normal tilts away from the map's up
axis by ``d / R`` (16 urad at 100 m); this shows up in ``f^b`` exactly as it would for a
vehicle on a perfectly flat plane, which is the plant's assumption.

Errors per axis (thesis eq. 6-26 for the biases):

* white noise of density ``N`` [unit/sqrt(Hz)]: per-sample sigma ``N sqrt(rate)``;
* first-order Gauss-Markov bias ``b' = -b / tau + sqrt(2 sigma^2 / tau) w`` (eq. 6-26 with
  ``beta = 1/tau``), discretised exactly: ``b_k+1 = phi b_k + sigma sqrt(1 - phi^2) z``,
  ``phi = exp(-dt / tau)``, started from its stationary distribution ``N(0, sigma^2)`` (so
  each run also has a random turn-on bias of that size).

No scale factor, misalignment, g-sensitivity or quantisation (the thesis gives none).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mwcv_msgs_py.geodesy import OMEGA_E_GPS_RADPS, Datum, ecef_to_geodetic, normal_gravity
from .truth import TruthState


class GaussMarkov:
    """Vector first-order Gauss-Markov process, exact discretisation (thesis eq. 6-26).

    Parameters
    ----------
    sigma : float or array
        Stationary standard deviation per component (0: the process is identically zero).
    tau_s : float or array
        Correlation time(s) ``1 / beta`` [s], > 0.
    dt_s : float
        Sample interval [s].
    rng : numpy.random.Generator
    dim : int
    """

    def __init__(self, sigma, tau_s, dt_s: float, rng: np.random.Generator, dim: int = 3) -> None:
        self.sigma = np.broadcast_to(np.asarray(sigma, dtype=float), (dim,)).copy()
        tau = np.broadcast_to(np.asarray(tau_s, dtype=float), (dim,))
        if np.any(self.sigma < 0.0) or not np.all(np.isfinite(self.sigma)):
            raise ValueError(f"Gauss-Markov sigma must be finite and >= 0, got {sigma}")
        if np.any(tau <= 0.0) or not np.all(np.isfinite(tau)):
            raise ValueError(f"Gauss-Markov correlation time must be finite and > 0 s, got {tau_s}")
        if not dt_s > 0.0:
            raise ValueError(f"Gauss-Markov dt_s must be > 0, got {dt_s}")
        self.phi = np.exp(-dt_s / tau)
        self.q = self.sigma * np.sqrt(1.0 - self.phi ** 2)
        self.rng = rng
        self.x = self.sigma * rng.standard_normal(dim)

    def step(self) -> np.ndarray:
        self.x = self.phi * self.x + self.q * self.rng.standard_normal(self.x.size)
        return self.x


@dataclass(frozen=True)
class ImuErrorModel:
    """IMU error parameters (defaults: docs/sim.md, "IMU"; thesis gives none)."""

    gyro_noise_density_radps_rthz: float = 8.7e-5  # 0.005 deg/s/sqrt(Hz)
    gyro_bias_sigma_radps: float = 8.7e-4  # 0.05 deg/s
    gyro_bias_tau_s: float = 300.0
    accel_noise_density_mps2_rthz: float = 3.9e-3  # 400 ug/sqrt(Hz)
    accel_bias_sigma_mps2: float = 0.05  # ~5 mg
    accel_bias_tau_s: float = 600.0

    def __post_init__(self) -> None:
        for name in ("gyro_noise_density_radps_rthz", "gyro_bias_sigma_radps",
                     "accel_noise_density_mps2_rthz", "accel_bias_sigma_mps2"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"imu parameter {name} must be finite and >= 0, got {v}")
        for name in ("gyro_bias_tau_s", "accel_bias_tau_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"imu parameter {name} must be finite and > 0 s, got {v}")


@dataclass
class ImuSample:
    t_s: float
    angular_velocity_radps: np.ndarray  # (3,) measured, FLU body
    specific_force_mps2: np.ndarray  # (3,) measured, FLU body, incl. gravity
    gyro_bias_radps: np.ndarray  # (3,) true bias at this sample (for tests / evaluation)
    accel_bias_mps2: np.ndarray
    gyro_noise_sigma_radps: float  # per-sample white-noise sigma (the published covariance)
    accel_noise_sigma_mps2: float


def body_to_ecef(datum: Datum, yaw_rad: float) -> np.ndarray:
    """``C_b^e``: FLU body axes (map rotated by yaw about up) expressed in ECEF."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return datum.R_enu_ecef.T @ Rz


def ideal_imu(truth: TruthState, datum: Datum) -> tuple[np.ndarray, np.ndarray]:
    """Error-free ``(w_ib^b [rad/s], f^b [m/s^2])`` of an IMU at base_link for a truth state."""
    C_be = body_to_ecef(datum, truth.yaw_rad)
    R_me = datum.R_enu_ecef.T  # map -> ECEF
    r_e = datum.map_to_ecef(truth.pos_map_m)
    v_e = R_me @ truth.vel_map_mps
    a_e = R_me @ truth.acc_map_mps2
    lat, lon, h = ecef_to_geodetic(r_e)
    cl = math.cos(lat)
    up_e = np.array([cl * math.cos(lon), cl * math.sin(lon), math.sin(lat)])  # ellipsoid normal
    g_e = -normal_gravity(lat, h) * up_e
    w_ie = np.array([0.0, 0.0, OMEGA_E_GPS_RADPS])
    cor = 2.0 * OMEGA_E_GPS_RADPS * np.array([-v_e[1], v_e[0], 0.0])  # 2 w_ie x v_e
    f_e = a_e + cor - g_e
    w_b = C_be.T @ w_ie + np.array([0.0, 0.0, truth.yaw_rate_radps])
    return w_b, C_be.T @ f_e


class ImuEmulator:
    """IMU at ``rate_hz``: ideal outputs plus white noise and Gauss-Markov biases.

    Parameters
    ----------
    model : ImuErrorModel
    rate_hz : float
        Sample rate; biases are propagated by ``1 / rate_hz`` per :meth:`sample` call.
    datum : Datum
    rng : numpy.random.Generator
        The emulator's only random source (draw order: gyro bias, accel bias at start; per
        sample gyro bias, accel bias, gyro noise, accel noise).
    """

    def __init__(self, model: ImuErrorModel, rate_hz: float, datum: Datum,
                 rng: np.random.Generator) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise ValueError(f"imu rate_hz must be > 0, got {rate_hz}")
        self.model, self.rate_hz, self.datum, self.rng = model, float(rate_hz), datum, rng
        dt = 1.0 / self.rate_hz
        self.gyro_bias = GaussMarkov(model.gyro_bias_sigma_radps, model.gyro_bias_tau_s, dt, rng)
        self.accel_bias = GaussMarkov(model.accel_bias_sigma_mps2, model.accel_bias_tau_s, dt, rng)
        self.gyro_sigma = model.gyro_noise_density_radps_rthz * math.sqrt(self.rate_hz)
        self.accel_sigma = model.accel_noise_density_mps2_rthz * math.sqrt(self.rate_hz)

    def sample(self, truth: TruthState) -> ImuSample:
        w, f = ideal_imu(truth, self.datum)
        bg = self.gyro_bias.step().copy()
        ba = self.accel_bias.step().copy()
        nw = self.gyro_sigma * self.rng.standard_normal(3)
        nf = self.accel_sigma * self.rng.standard_normal(3)
        return ImuSample(truth.t_s, w + bg + nw, f + ba + nf, bg, ba, self.gyro_sigma, self.accel_sigma)
