"""Raw GNSS observations (``mwcv_msgs/msg/GnssRawEpoch``) in the fusion core: types, the
pseudorange / pseudorange-rate measurement model, satellite selection and weighting.

Shared by the 8-state GPS Kalman filter (:mod:`.gnss_kf`, thesis Sec. 6.3.1) and the tightly
coupled INS filter (:mod:`.tight`, thesis Sec. 6.2 second mode). No rclpy here.

Measurement model (the producer's conventions, ``GnssMeasurement.msg``; IS-GPS-200 sign of the
satellite clock)::

    P    = |s - r| + b - c dt_s + I + T + e          (b = c dt_r, receiver clock offset [m])
    Pdot = u . (v_s - v) + d - c ddt_s + e'          (d = c ddt_r, receiver clock drift [m/s])

with ``s``, ``v_s`` the satellite position/velocity at transmit time already rotated into the
receive-time ECEF frame (Sagnac), ``u = (s - r) / |s - r|`` the unit line of sight from the
receiver. The *corrected* observables remove what the message models:
``P_c = P + c dt_s - I - T`` and ``Pdot_c = Pdot + c ddt_s``, so that
``P_c = |s - r| + b`` and ``Pdot_c = u . (v_s - v) + d``.

Decisions (the thesis gives no error model for the raw data, thesis-gaps.md ch.6):

* **GPS only.** Other systems would need an inter-system clock bias state each; their
  measurements are counted as ignored.
* **Weighting.** ``sigma = max(sigma_msg, sigma_model)``, the model
  ``sigma_zenith * sqrt(1/2 + 1/(2 sin^2 el)) * 10^(max(0, cn0_ref - cn0) / 20)``: RTKLIB's
  elevation model (a = b) times an amplitude penalty for a carrier-to-noise density below
  ``cn0_ref`` (the code tracking noise variance scales with ``10^(-cn0/10)``). A message sigma
  <= 0 (unknown, e.g. RINEX) leaves the model alone; a pseudorange-rate sigma <= 0 means "not
  measured" (message definition) and the rate is not used.
* **Selection.** Non-finite values, implausible orbits (|s| outside 1e7..5e7 m), satellites
  below the elevation mask (seen from the current estimate) or below the C/N0 mask
  (0 = unknown passes) are not usable. The count of usable satellites drives the switching.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import earth

from mwcv_msgs_py.gnss_wls import solve_position, solve_velocity
from mwcv_msgs_py.units import C_MPS  # speed of light (IS-GPS-200 uses the SI value) [m/s]
SYSTEM_GPS = 0  # GnssMeasurement.SYSTEM_GPS


@dataclass
class RawMeasurement:
    """One satellite of a raw epoch (the fields of ``GnssMeasurement.msg``)."""

    system: int
    svid: int
    pseudorange_m: float
    pseudorange_sigma_m: float
    pseudorange_rate_mps: float
    pseudorange_rate_sigma_mps: float
    cn0_dbhz: float
    sat_pos_ecef_m: np.ndarray
    sat_vel_ecef_mps: np.ndarray
    sat_clock_bias_s: float
    sat_clock_drift_sps: float
    iono_delay_m: float = 0.0
    tropo_delay_m: float = 0.0

    @property
    def pr_corrected_m(self) -> float:
        """``P + c dt_s - I - T`` = geometric range + receiver clock offset [m]."""
        return (self.pseudorange_m + C_MPS * self.sat_clock_bias_s - self.iono_delay_m
                - self.tropo_delay_m)

    @property
    def prr_corrected_mps(self) -> float:
        """``Pdot + c ddt_s`` = range rate + receiver clock drift [m/s]."""
        return self.pseudorange_rate_mps + C_MPS * self.sat_clock_drift_sps

    @property
    def has_rate(self) -> bool:
        s = self.pseudorange_rate_sigma_mps
        return math.isfinite(s) and s > 0.0 and math.isfinite(self.pseudorange_rate_mps)

    def valid(self) -> bool:
        vals = (self.pseudorange_m, self.sat_clock_bias_s, self.sat_clock_drift_sps,
                self.iono_delay_m, self.tropo_delay_m, self.cn0_dbhz)
        if not all(math.isfinite(v) for v in vals):
            return False
        s = np.asarray(self.sat_pos_ecef_m, dtype=float)
        v = np.asarray(self.sat_vel_ecef_mps, dtype=float)
        if s.shape != (3,) or v.shape != (3,) or not (np.all(np.isfinite(s))
                                                     and np.all(np.isfinite(v))):
            return False
        return 1e7 < float(np.linalg.norm(s)) < 5e7 and 1e7 < self.pseudorange_m < 1e8


@dataclass
class RawEpoch:
    """All satellites of one receiver epoch (``GnssRawEpoch.msg``); stamp = receive time."""

    stamp_ns: int
    measurements: list[RawMeasurement]
    gps_week: int = 0
    gps_tow_s: float = 0.0


@dataclass
class UsableSat:
    """A selected satellite with its geometry at the current estimate and its weights."""

    m: RawMeasurement
    elevation_rad: float
    sigma_pr_m: float
    sigma_prr_mps: float | None  # None: rate not measured


# ----------------------------------------------------------------------------- model
def predict_pseudorange(sat_pos_ecef_m, r_ecef_m, clock_bias_m: float):
    """Predicted corrected pseudorange ``|s - r| + b`` [m] and the unit line of sight ``u``.

    Examples
    --------
    >>> rho, u = predict_pseudorange([2e7, 0, 0], [6.4e6, 0, 0], 10.0)
    >>> float(rho), u.tolist()
    (13600010.0, [1.0, 0.0, 0.0])
    """
    d = np.asarray(sat_pos_ecef_m, dtype=float) - np.asarray(r_ecef_m, dtype=float)
    rng = float(np.linalg.norm(d))
    return rng + clock_bias_m, d / rng


def predict_pseudorange_rate(sat_pos_ecef_m, sat_vel_ecef_mps, r_ecef_m, v_ecef_mps,
                             clock_drift_mps: float):
    """Predicted corrected pseudorange rate ``u . (v_s - v) + d`` [m/s] and its gradient with
    respect to the receiver position ``-(I - u u^T)(v_s - v) / |s - r|`` (ECEF, [1/s])."""
    d = np.asarray(sat_pos_ecef_m, dtype=float) - np.asarray(r_ecef_m, dtype=float)
    rng = float(np.linalg.norm(d))
    u = d / rng
    dv = np.asarray(sat_vel_ecef_mps, dtype=float) - np.asarray(v_ecef_mps, dtype=float)
    rate = float(u @ dv) + clock_drift_mps
    grad = -(dv - u * float(u @ dv)) / rng
    return rate, grad


def elevation_factor(el_rad: float) -> float:
    """``sqrt(1/2 + 1/(2 sin^2 el))``: 1 at zenith, 4.1 at 10 deg (sin floored at 2 deg)."""
    s = max(math.sin(el_rad), math.sin(math.radians(2.0)))
    return math.sqrt(0.5 + 0.5 / (s * s))


@dataclass
class RawWeights:
    """Selection and weighting of raw measurements (module docstring, 'Weighting')."""

    elevation_mask_deg: float = 10.0
    cn0_mask_dbhz: float = 20.0
    pr_sigma_zenith_m: float = 1.0
    prr_sigma_zenith_mps: float = 0.05
    cn0_ref_dbhz: float = 40.0
    ignored: dict = field(default_factory=lambda: {"system": 0, "invalid": 0, "mask": 0,
                                                   "cn0": 0})

    def cn0_factor(self, cn0_dbhz: float) -> float:
        if not cn0_dbhz > 0.0:  # unknown
            return 1.0
        return 10.0 ** (max(0.0, self.cn0_ref_dbhz - cn0_dbhz) / 20.0)

    def select(self, epoch: RawEpoch, r_ecef_m, lat_rad: float, lon_rad: float
               ) -> list[UsableSat]:
        """Usable satellites of ``epoch`` seen from ``r_ecef_m``, highest elevation first."""
        C_en = earth.rot_ecef_to_enu(lat_rad, lon_rad)
        r = np.asarray(r_ecef_m, dtype=float)
        out: list[UsableSat] = []
        mask = math.radians(self.elevation_mask_deg)
        seen: set = set()
        for m in epoch.measurements:
            if m.system != SYSTEM_GPS:
                self.ignored["system"] += 1
                continue
            if not m.valid() or m.svid in seen:
                self.ignored["invalid"] += 1
                continue
            seen.add(m.svid)
            d = np.asarray(m.sat_pos_ecef_m, dtype=float) - r
            u_enu = C_en @ (d / np.linalg.norm(d))
            el = math.asin(max(-1.0, min(1.0, float(u_enu[2]))))
            if el < mask:
                self.ignored["mask"] += 1
                continue
            if 0.0 < m.cn0_dbhz < self.cn0_mask_dbhz:
                self.ignored["cn0"] += 1
                continue
            k = elevation_factor(el) * self.cn0_factor(m.cn0_dbhz)
            s_msg = m.pseudorange_sigma_m if math.isfinite(m.pseudorange_sigma_m) else 0.0
            sig = max(s_msg, self.pr_sigma_zenith_m * k)
            sig_r = None
            if m.has_rate:
                sig_r = max(m.pseudorange_rate_sigma_mps, self.prr_sigma_zenith_mps * k)
            out.append(UsableSat(m, el, sig, sig_r))
        out.sort(key=lambda s: -s.elevation_rad)
        return out


# ----------------------------------------------------------------------------- least squares
@dataclass
class LsSolution:
    """Weighted least-squares single-point solution (position + clock, velocity + drift)."""

    r_ecef_m: np.ndarray
    clock_bias_m: float
    cov_pos_clock: np.ndarray  # 4x4 over (x, y, z, b), ECEF
    pdop: float
    v_ecef_mps: np.ndarray | None = None
    clock_drift_mps: float = 0.0
    cov_vel_drift: np.ndarray | None = None  # 4x4 over (vx, vy, vz, d)
    residuals_m: np.ndarray | None = None


def solve_ls(sats: list[UsableSat], x0=None, max_iter: int = 20) -> LsSolution | None:
    """Gauss-Newton WLS on corrected pseudoranges (>= 4 satellites), then the linear WLS of
    the rates for velocity and drift (when >= 4 rates). None if singular or not converged."""
    if len(sats) < 4:
        return None
    S = np.array([s.m.sat_pos_ecef_m for s in sats], dtype=float)
    rho = np.array([s.m.pr_corrected_m for s in sats])
    pos = solve_position(S, rho, [s.sigma_pr_m for s in sats], x0, max_iter=max_iter, tol_m=1e-4,
                         max_cond=1e12)
    if pos is None:
        return None
    sol = LsSolution(pos.r_ecef_m, pos.clock_bias_m, pos.cov_ecef_m2, pos.dop["pdop"],
                     residuals_m=pos.residuals_m)
    rs = [k for k, s in enumerate(sats) if s.sigma_prr_mps is not None]
    if len(rs) >= 4:
        vel = solve_velocity(S[rs], [sats[k].m.sat_vel_ecef_mps for k in rs], pos.r_ecef_m,
                             [sats[k].m.prr_corrected_mps for k in rs], [sats[k].sigma_prr_mps for k in rs],
                             max_cond=1e12)
        if vel is not None:
            sol.v_ecef_mps, sol.clock_drift_mps, sol.cov_vel_drift = vel.v_ecef_mps, vel.clock_drift_mps, vel.cov_ecef
    return sol
