"""The 8-state GPS Kalman filter of thesis Sec. 6.3.1 ("Enhance GPS using Kalman filter").

State (eq. 6-1 .. 6-3): position and velocity and the receiver clock offset and drift,
``x = [e, n, u, v_e, v_n, v_u, b, d]`` with position in the ENU frame of a fixed datum (the
first least-squares fix) [m], velocity in the same axes [m/s], ``b = c dt_r`` [m] and
``d = c ddt_r`` [m/s]. Measurements: the corrected pseudoranges and pseudorange rates of every
usable satellite (:mod:`.raw`). Its solution is the "enhanced GNSS solution" that the loosely
coupled mode fuses (thesis Fig. 6-1 (a): two cascaded filters).

Decisions (thesis-gaps.md, ch.6):

* **Dynamic matrix.** Eq. 6-3 prints ones on the velocity diagonal (rows 4-6); a
  constant-velocity model has zeros there: ``F = [[0, I, 0], [0, 0, 0], [0, 0, F_clk]]``,
  ``F_clk = [[0, 1], [0, 0]]``. Velocity is driven by white acceleration noise (PSD ``q_h``
  east/north, ``q_v`` up [m^2/s^3]), the clock by the two-state model of Brown & Hwang
  Sec. 9.3 from the Allan coefficients ``h0``, ``h_-2``. The position rows of eq. 6-3's ``G``
  get no noise of their own (their noise would be a second, unphysical velocity).
* **Discretisation.** ``F^2 = 0``, so eq. 6-4's ``Phi = I + F dt`` is exact; eq. 6-5's ``Qd``
  is computed in closed form (``q dt^3/3, q dt^2/2, q dt``).
* **Initial state.** The thesis starts the *error* state at 0 with ``P0 = 10 I``; here the
  whole state starts at the first least-squares solution (>= 4 satellites) with the
  least-squares covariance (velocity + drift from the rates when >= 4, else 0 +- 10 m/s).
  With a position sigma above ``REINIT_STD_M`` (a long outage) it is re-initialised the same
  way.
* **Updates.** Extended KF, one linearisation per epoch, sequential scalar updates in order of
  decreasing elevation (equal to the batch update for uncorrelated noise), each gated on its
  own NIS (per-satellite outlier rejection). If *every* pseudorange of an epoch (>= 2) is
  rejected but they agree among themselves after removing their median, the receiver clock
  jumped (millisecond jumps of u-blox receivers): the clock is re-anchored and the epoch
  redone.
* **Credibility** (thesis Sec. 6.2, not defined there): the solution is credible when this
  epoch's update used >= ``min_satellites`` pseudoranges, the PDOP of those is <= ``max_pdop``
  and the horizontal position sigma is <= ``max_hstd_m``. Only a credible solution is fused
  loosely.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import earth
from .eskf import chi2_gate
from .raw import (C_MPS, RawEpoch, RawWeights, UsableSat, predict_pseudorange,
                  predict_pseudorange_rate, solve_ls)

from mwcv_msgs_py.units import NS_PER_S as _NS
N_GPS = 8
POS, VEL, CLK = slice(0, 3), slice(3, 6), slice(6, 8)
REINIT_STD_M = 1000.0  # position sigma above which a >= 4-satellite epoch re-initialises


def clock_psd(h0: float, h_2: float) -> tuple[float, float]:
    """Clock bias / drift driving-noise PSDs in metres: ``c^2 h0 / 2``, ``c^2 2 pi^2 h_-2``."""
    return C_MPS**2 * 0.5 * h0, C_MPS**2 * 2.0 * math.pi**2 * h_2


def clock_qd(h0: float, h_2: float, dt_s: float) -> np.ndarray:
    """Discrete process noise of ``[b, d]`` over ``dt_s`` [m^2, m^2/s, m^2/s^2]."""
    Sf, Sg = clock_psd(h0, h_2)
    h = dt_s
    return np.array([[Sf * h + Sg * h**3 / 3.0, Sg * h * h / 2.0], [Sg * h * h / 2.0, Sg * h]])


def transition(dt_s: float, q_h: float, q_v: float, h0: float, h_2: float):
    """``Phi`` (eq. 6-4, exact here) and ``Qd`` (eq. 6-5) of the 8-state model over ``dt_s``."""
    Phi = np.eye(N_GPS)
    Phi[POS, VEL] = np.eye(3) * dt_s
    Phi[6, 7] = dt_s
    Q = np.zeros((N_GPS, N_GPS))
    for i, q in enumerate((q_h, q_h, q_v)):
        Q[i, i] = q * dt_s**3 / 3.0
        Q[i, 3 + i] = Q[3 + i, i] = q * dt_s**2 / 2.0
        Q[3 + i, 3 + i] = q * dt_s
    Q[CLK, CLK] = clock_qd(h0, h_2, dt_s)
    return Phi, Q


@dataclass
class GpsSolution:
    """The GPS KF's state after an epoch, in the terms the INS filter uses."""

    stamp_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    cov_enu_m2: np.ndarray  # 3x3 local ENU at the solution
    v_enu_mps: np.ndarray  # local ENU
    cov_v_enu: np.ndarray
    clock_m: np.ndarray  # [b, d]
    cov_clock: np.ndarray  # 2x2
    n_usable: int  # usable satellites in the epoch (selection, before gating)
    n_used: int  # pseudoranges accepted in this epoch's update
    pdop: float
    hstd_m: float
    credible: bool
    initialised_now: bool = False


class GpsKF:
    """Eight-state GPS Kalman filter (thesis eq. 6-1 .. 6-10) on raw pseudoranges and rates.

    Parameters
    ----------
    weights : RawWeights
        Selection and weighting of the raw measurements.
    accel_psd_h, accel_psd_v : float
        White acceleration PSD of the constant-velocity model, horizontal / vertical
        [m^2/s^3].
    clock_h0, clock_h_2 : float
        Receiver clock Allan coefficients (TCXO defaults).
    gate_probability : float
        Per-satellite chi-square(1) gate.
    min_satellites, max_pdop, max_hstd_m :
        Credibility of the solution (module docstring).
    """

    def __init__(self, weights: RawWeights | None = None, accel_psd_h: float = 1.0,
                 accel_psd_v: float = 0.1, clock_h0: float = 2e-19, clock_h_2: float = 2e-20,
                 gate_probability: float = 0.999, min_satellites: int = 4,
                 max_pdop: float = 20.0, max_hstd_m: float = 10.0) -> None:
        self.w = weights or RawWeights()
        self.q_h, self.q_v = accel_psd_h, accel_psd_v
        self.h0, self.h_2 = clock_h0, clock_h_2
        self.gate = chi2_gate(gate_probability, 1)
        self.min_sats, self.max_pdop, self.max_hstd = min_satellites, max_pdop, max_hstd_m
        self.x = np.zeros(N_GPS)
        self.P = np.eye(N_GPS) * 10.0  # thesis P0 (replaced at initialisation)
        self.t_ns: int | None = None
        self.r0: np.ndarray | None = None  # datum ECEF
        self.C_en0: np.ndarray | None = None
        self.counters = {"epochs": 0, "init": 0, "reinit": 0, "pr_accepted": 0,
                         "pr_rejected": 0, "prr_accepted": 0, "prr_rejected": 0,
                         "clock_reanchor": 0}
        self.last: GpsSolution | None = None

    # ------------------------------------------------------------------ geometry
    @property
    def initialised(self) -> bool:
        return self.t_ns is not None

    def r_ecef(self, x=None) -> np.ndarray:
        x = self.x if x is None else x
        return self.r0 + self.C_en0.T @ x[POS]

    def v_ecef(self, x=None) -> np.ndarray:
        x = self.x if x is None else x
        return self.C_en0.T @ x[VEL]

    # ------------------------------------------------------------------ filter
    def predict(self, stamp_ns: int) -> None:
        """Eq. 6-7, 6-8 from the filter time to ``stamp_ns``."""
        dt = (stamp_ns - self.t_ns) / _NS
        if dt > 0.0:
            Phi, Q = transition(dt, self.q_h, self.q_v, self.h0, self.h_2)
            self.x = Phi @ self.x
            self.P = Phi @ self.P @ Phi.T + Q
            self.P = 0.5 * (self.P + self.P.T)
            self.t_ns = stamp_ns

    def _init_from_ls(self, stamp_ns: int, sats: list[UsableSat]) -> bool:
        x0 = None
        if self.initialised:
            x0 = np.append(self.r_ecef(), self.x[6])
        ls = solve_ls(sats, x0)
        if ls is None or ls.pdop > self.max_pdop * 5.0:
            return False
        if self.r0 is None:
            self.r0 = ls.r_ecef_m.copy()
            lat, lon, _ = earth.ecef_to_geodetic(self.r0)
            self.C_en0 = earth.rot_ecef_to_enu(float(lat), float(lon))
        C = self.C_en0
        x = np.zeros(N_GPS)
        P = np.zeros((N_GPS, N_GPS))
        x[POS] = C @ (ls.r_ecef_m - self.r0)
        x[6] = ls.clock_bias_m
        T4 = np.zeros((4, 4))
        T4[:3, :3] = C
        T4[3, 3] = 1.0
        Pp = T4 @ ls.cov_pos_clock @ T4.T
        P[np.ix_([0, 1, 2, 6], [0, 1, 2, 6])] = Pp
        if ls.v_ecef_mps is not None:
            x[VEL] = C @ ls.v_ecef_mps
            x[7] = ls.clock_drift_mps
            Pv = T4 @ ls.cov_vel_drift @ T4.T
            P[np.ix_([3, 4, 5, 7], [3, 4, 5, 7])] = Pv
        else:
            P[3, 3] = P[4, 4] = P[5, 5] = 100.0
            P[7, 7] = 100.0
        self.x, self.P = x, 0.5 * (P + P.T)
        self.t_ns = int(stamp_ns)
        return True

    def _rows(self, sats: list[UsableSat]):
        """Innovations, design rows and variances of all usable pseudoranges and rates."""
        r, v = self.r_ecef(), self.v_ecef()
        C = self.C_en0
        pr, prr = [], []
        for s in sats:
            m = s.m
            rho, u = predict_pseudorange(m.sat_pos_ecef_m, r, self.x[6])
            H = np.zeros(N_GPS)
            H[POS] = -(C @ u)
            H[6] = 1.0
            pr.append((m.pr_corrected_m - rho, H, s.sigma_pr_m**2, s))
            if s.sigma_prr_mps is not None:
                rate, g = predict_pseudorange_rate(m.sat_pos_ecef_m, m.sat_vel_ecef_mps, r, v,
                                                   self.x[7])
                Hr = np.zeros(N_GPS)
                Hr[POS] = C @ g
                Hr[VEL] = -(C @ u)
                Hr[7] = 1.0
                prr.append((m.prr_corrected_mps - rate, Hr, s.sigma_prr_mps**2, s))
        return pr, prr

    def _sequential(self, rows, key: str):
        """Gated sequential scalar updates (accumulated, one linearisation); accepted rows."""
        acc = []
        for y, H, R, s in rows:
            yy = y - H @ self._dx
            S = float(H @ self.P @ H) + R
            if yy * yy / S > self.gate:
                self.counters[key + "_rejected"] += 1
                continue
            K = self.P @ H / S
            self._dx = self._dx + K * yy
            IKH = np.eye(N_GPS) - np.outer(K, H)
            self.P = IKH @ self.P @ IKH.T + np.outer(K, K) * R  # Joseph form
            self.counters[key + "_accepted"] += 1
            acc.append(s)
        return acc

    def step(self, epoch: RawEpoch) -> GpsSolution | None:
        """Predict to the epoch and update with its satellites; the solution (None before the
        first initialisation)."""
        self.counters["epochs"] += 1
        stamp = int(epoch.stamp_ns)
        if self.initialised and stamp < self.t_ns:
            return self.last  # out of order: ignored
        init_now = False
        if self.initialised:
            self.predict(stamp)
            lat, lon, _ = earth.ecef_to_geodetic(self.r_ecef())
            sats = self.w.select(epoch, self.r_ecef(), float(lat), float(lon))
            if len(sats) >= self.min_sats and math.sqrt(np.trace(self.P[POS, POS])) > REINIT_STD_M:
                if self._init_from_ls(stamp, sats):
                    self.counters["reinit"] += 1
                    init_now = True
        else:
            # first solution: select with a rough position (Earth's centre -> no mask), then
            # again from the least-squares position with the mask
            sats = _select_without_position(self.w, epoch)
            if len(sats) < self.min_sats or not self._init_from_ls(stamp, sats):
                return None
            lat, lon, _ = earth.ecef_to_geodetic(self.r_ecef())
            sats = self.w.select(epoch, self.r_ecef(), float(lat), float(lon))
            if len(sats) < self.min_sats or not self._init_from_ls(stamp, sats):
                self.t_ns = None
                return None
            self.counters["init"] += 1
            init_now = True
        used = sats if init_now else self._update(sats)
        return self._solution(stamp, sats, used, init_now)

    def _update(self, sats: list[UsableSat]) -> list[UsableSat]:
        pr, prr = self._rows(sats)
        self._dx = np.zeros(N_GPS)
        P0 = self.P.copy()
        used = self._sequential(pr, "pr")
        if not used and len(pr) >= 2 and self._clock_jump(pr):
            self.P = P0
            pr, prr = self._rows(sats)
            self._dx = np.zeros(N_GPS)
            used = self._sequential(pr, "pr")
        self._sequential(prr, "prr")
        self.x = self.x + self._dx
        self.P = 0.5 * (self.P + self.P.T)
        return used

    def _clock_jump(self, pr) -> bool:
        y = np.array([r[0] for r in pr])
        sig = np.sqrt(np.array([r[2] for r in pr]))
        med = float(np.median(y))
        if np.all(np.abs(y - med) < 5.0 * sig + 5.0):
            self.x[6] += med
            self.P[6, :] = 0.0
            self.P[:, 6] = 0.0
            self.P[6, 6] = float(np.max(sig)) ** 2 * 4.0
            self.counters["clock_reanchor"] += 1
            return True
        return False

    def _solution(self, stamp: int, sats, used, init_now: bool) -> GpsSolution:
        r = self.r_ecef()
        lat, lon, h = (float(v) for v in earth.ecef_to_geodetic(r))
        R = earth.rot_ecef_to_enu(lat, lon) @ self.C_en0.T  # datum ENU -> local ENU
        cov = R @ self.P[POS, POS] @ R.T
        cov_v = R @ self.P[VEL, VEL] @ R.T
        pdop = math.inf
        if len(used) >= 4:
            u = np.array([(np.asarray(s.m.sat_pos_ecef_m) - r) for s in used])
            u /= np.linalg.norm(u, axis=1)[:, None]
            G = np.hstack([-u, np.ones((len(u), 1))])
            try:
                pdop = float(math.sqrt(np.trace(np.linalg.inv(G.T @ G)[:3, :3])))
            except np.linalg.LinAlgError:
                pdop = math.inf
        hstd = float(math.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))
        cred = len(used) >= self.min_sats and pdop <= self.max_pdop and hstd <= self.max_hstd
        sol = GpsSolution(stamp, math.degrees(lat), math.degrees(lon), h, 0.5 * (cov + cov.T),
                          R @ self.x[VEL], 0.5 * (cov_v + cov_v.T), self.x[CLK].copy(),
                          self.P[CLK, CLK].copy(), len(sats), len(used), pdop, hstd, cred,
                          init_now)
        self.last = sol
        return sol


def _select_without_position(w: RawWeights, epoch: RawEpoch) -> list[UsableSat]:
    """Selection for the very first fix: validity and C/N0 only (no elevation is known yet)."""
    mask = w.elevation_mask_deg
    w.elevation_mask_deg = -90.0
    try:
        sats = w.select(epoch, np.zeros(3), 0.0, 0.0)
    finally:
        w.elevation_mask_deg = mask
    for s in sats:  # unknown elevation: zenith weighting for the first fix
        s.sigma_pr_m = max(s.m.pseudorange_sigma_m, w.pr_sigma_zenith_m)
        if s.sigma_prr_mps is not None:
            s.sigma_prr_mps = max(s.m.pseudorange_rate_sigma_mps, w.prr_sigma_zenith_mps)
    return sats
