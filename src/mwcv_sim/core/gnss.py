"""Simulated GPS: constellation from a YUMA almanac, raw measurements, and the receiver's own fix.

Thesis ch.6 fuses a 1 Hz SiRF IV receiver (BU-353-S4) loosely (fixes) or tightly (pseudoranges
and rates) depending on how many satellites are visible (Sec. 6.2; Fig. 6-13: 8 satellites,
4 after 5 min, 3 after 6 min). The thesis simulated the raw data with the MATLAB SatNav
toolbox and gives no error budget; this module is the project's replacement, documented in
``docs/sim.md``.

Models (references in the docstrings):

* **Orbits** - IS-GPS-200 Table 20-IV user algorithm with the almanac parameters (no harmonic
  corrections, ``i = i0``, ``toc = toa``): mean motion, Kepler's equation by Newton iterations,
  argument of latitude, rotation to ECEF with the Earth rate. Velocity by the analytic time
  derivative of the same equations. Satellite clock ``af0 + af1 (t - toa)`` plus the
  relativistic term ``F e sqrt(A) sin E`` (IS-GPS-200 20.3.3.3.3.1); the broadcast clock is
  taken as exact (no clock or orbit error between "truth" and "broadcast").
* **Signal path** - light-time iteration ``tau = |R_z(w_e tau) r_s(t - tau) - r_r(t)| / c``
  with the Sagnac rotation of the transmit-time ECEF frame into the receive-time one
  (Misra & Enge, Sec. 5.1). The published satellite position/velocity are that rotated state.
* **Measurements** - ``P = rho + c (dt_r - dt_s) + I + T + k(el) (m + w)``, ``Pdot`` = the
  exact time derivative of ``rho`` (central difference of the light-time geometry) plus
  ``c (ddt_r - ddt_s) + k(el) n``; ``w``, ``n`` white, ``m`` a first-order Gauss-Markov process
  per satellite (residual atmosphere / multipath / orbit error, thesis eq. 6-26 form),
  ``k(el) = sqrt(1/2 + 1/(2 sin^2 el))`` (RTKLIB's elevation model with a = b).
  ``I`` = vertical delay x the Klobuchar obliquity factor, ``T`` = zenith delay x the
  RTCA DO-229 mapping ``1.001 / sqrt(0.002001 + sin^2 el)``; both are written into the message
  (``iono_delay_m``, ``tropo_delay_m``) so a consumer removes them exactly.
* **Receiver clock** - two-state bias/drift random walk driven by the Allan-variance
  coefficients ``h0`` (white frequency) and ``h_-2`` (random-walk frequency), exact
  discrete covariance (Brown & Hwang, *Introduction to Random Signals and Applied Kalman
  Filtering*, Sec. 9.3).
* **Visibility** - elevation mask, then a schedule (times, counts; -1 all, 0 outage) keeping
  the highest-elevation satellites.
* **Receiver solution** - iterative weighted least squares on the corrected pseudoranges
  (position + clock), covariance ``(H^T W H)^-1`` rotated to ENU; no fix below four
  satellites or above a PDOP limit; velocity + clock drift by weighted least squares on the
  pseudorange rates.

Times inside are float seconds relative to the almanac's time of applicability (``t_k``), so
that no precision is lost on ~1e9 s GPS seconds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np
import yaml

from mwcv_msgs_py.geodesy import (C_MPS, GM_GPS_M3PS2, OMEGA_E_GPS_RADPS, GpsEpoch, ecef_to_geodetic,
                                  rot_ecef_to_enu)
from mwcv_msgs_py.gnss_wls import PositionSolution, VelocitySolution, solve_position, solve_velocity  # noqa: F401

# The almanac orbit propagation below is the simulator's own model, deliberately separate from
# the estimator's broadcast-ephemeris one (mwcv_localization.core.satellite): the estimator's
# tests on simulated data then compare two independent implementations, not one with itself.

F_REL = -4.442807633e-10  # relativistic clock constant [s/m^0.5] (IS-GPS-200 20.3.3.3.3.1)
DEFAULT_ALMANAC = Path(__file__).resolve().parent.parent / "data" / "almanac_gps.yaml"

_FIELDS = ("e", "i0", "omega_dot", "sqrt_a", "omega0", "w", "m0", "af0", "af1")


# ----------------------------------------------------------------------------- almanac / orbits
@dataclass(frozen=True)
class Almanac:
    """GPS almanac (YUMA fields), one array entry per satellite.

    Attributes
    ----------
    week, toa_s : int, float
        Full GPS week and time of applicability [s] of all entries.
    prn, health : np.ndarray
        PRN numbers and health words (0 = healthy).
    e, i0, omega_dot, sqrt_a, omega0, w, m0, af0, af1 : np.ndarray
        Eccentricity [-], inclination [rad], rate of right ascension [rad/s], sqrt of the
        semi-major axis [m^0.5], longitude of the ascending node at the weekly epoch [rad],
        argument of perigee [rad], mean anomaly at toa [rad], clock bias [s] and drift [s/s].
    """

    week: int
    toa_s: float
    prn: np.ndarray
    health: np.ndarray
    e: np.ndarray
    i0: np.ndarray
    omega_dot: np.ndarray
    sqrt_a: np.ndarray
    omega0: np.ndarray
    w: np.ndarray
    m0: np.ndarray
    af0: np.ndarray
    af1: np.ndarray

    @classmethod
    def from_dict(cls, data: dict, source: str = "almanac") -> "Almanac":
        try:
            week, toa = int(data["week"]), float(data["toa_s"])
            sats = list(data["satellites"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source}: needs 'week', 'toa_s' and a 'satellites' list ({exc})") from exc
        if not sats:
            raise ValueError(f"{source}: no satellites")
        cols: dict[str, list[float]] = {k: [] for k in _FIELDS}
        prn, health = [], []
        for j, s in enumerate(sats):
            try:
                prn.append(int(s["prn"]))
                health.append(int(s.get("health", 0)))
                for k in _FIELDS:
                    cols[k].append(float(s[k]))
            except (KeyError, TypeError, ValueError) as exc:
                raise ValueError(f"{source}: satellite #{j} malformed ({exc})") from exc
        if len(set(prn)) != len(prn):
            raise ValueError(f"{source}: duplicate PRNs")
        arr = {k: np.array(v) for k, v in cols.items()}
        if np.any((arr["e"] < 0.0) | (arr["e"] >= 0.1)):
            raise ValueError(f"{source}: eccentricities must be in [0, 0.1) for GPS orbits")
        if np.any((arr["sqrt_a"] < 4000.0) | (arr["sqrt_a"] > 6000.0)):
            raise ValueError(f"{source}: sqrt_a must be in [4000, 6000] m^0.5 (GPS orbits)")
        return cls(week, toa, np.array(prn), np.array(health), **arr)

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Almanac":
        """Read a YAML almanac (default: ``mwcv_sim/data/almanac_gps.yaml``)."""
        p = Path(path) if path else DEFAULT_ALMANAC
        if not p.is_file():
            raise ValueError(f"almanac file {p} not found")
        return cls.from_dict(yaml.safe_load(p.read_text()), str(p))

    def select(self, mask: np.ndarray) -> "Almanac":
        return Almanac(self.week, self.toa_s, self.prn[mask], self.health[mask],
                       **{k: getattr(self, k)[mask] for k in _FIELDS})

    def healthy(self) -> "Almanac":
        return self.select(self.health == 0)

    def __len__(self) -> int:
        return int(self.prn.size)


def solve_kepler(M: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Eccentric anomaly E from ``E - e sin E = M`` (Newton, |error| < 1e-14 rad)."""
    M = np.asarray(M, dtype=float)
    E = M + e * np.sin(M)
    for _ in range(8):
        dE = (E - e * np.sin(E) - M) / (1.0 - e * np.cos(E))
        E = E - dE
        if np.all(np.abs(dE) < 1e-15):
            break
    return E


@dataclass
class SatStates:
    """ECEF states of the almanac's satellites at one time (arrays of length n)."""

    pos_m: np.ndarray  # (n, 3) ECEF position [m]
    vel_mps: np.ndarray  # (n, 3) ECEF velocity [m/s]
    clock_bias_s: np.ndarray  # (n,) satellite clock offset incl. relativistic term [s]
    clock_drift_sps: np.ndarray  # (n,) [s/s]
    E: np.ndarray  # (n,) eccentric anomaly [rad]


def sat_states(alm: Almanac, t_k_s) -> SatStates:
    """Satellite ECEF position, velocity and clock at ``t_k`` seconds after the almanac's toa.

    IS-GPS-200 Table 20-IV with the almanac (no harmonic corrections) and its analytic time
    derivative. ``t_k_s`` may be a scalar or an array of length ``len(alm)`` (one time per
    satellite, as needed by the light-time iteration).
    """
    tk = np.broadcast_to(np.asarray(t_k_s, dtype=float), alm.e.shape)
    A = alm.sqrt_a ** 2
    n = np.sqrt(GM_GPS_M3PS2 / A ** 3)  # mean motion [rad/s]
    e = alm.e
    M = alm.m0 + n * tk
    E = solve_kepler(M, e)
    sE, cE = np.sin(E), np.cos(E)
    den = 1.0 - e * cE
    nu = np.arctan2(np.sqrt(1.0 - e * e) * sE, cE - e)  # true anomaly
    u = nu + alm.w  # argument of latitude
    r = A * den
    i = alm.i0
    Om_dot = alm.omega_dot - OMEGA_E_GPS_RADPS
    Om = alm.omega0 + Om_dot * tk - OMEGA_E_GPS_RADPS * alm.toa_s
    su, cu, si, ci, sO, cO = np.sin(u), np.cos(u), np.sin(i), np.cos(i), np.sin(Om), np.cos(Om)
    xp, yp = r * cu, r * su
    x = xp * cO - yp * ci * sO
    y = xp * sO + yp * ci * cO
    z = yp * si
    # derivatives
    E_dot = n / den
    nu_dot = E_dot * np.sqrt(1.0 - e * e) / den
    r_dot = A * e * sE * E_dot
    xp_dot = r_dot * cu - r * nu_dot * su
    yp_dot = r_dot * su + r * nu_dot * cu
    vx = xp_dot * cO - yp_dot * ci * sO - y * Om_dot
    vy = xp_dot * sO + yp_dot * ci * cO + x * Om_dot
    vz = yp_dot * si
    rel = F_REL * e * alm.sqrt_a * sE
    rel_dot = F_REL * e * alm.sqrt_a * cE * E_dot
    return SatStates(np.stack([x, y, z], axis=1), np.stack([vx, vy, vz], axis=1),
                     alm.af0 + alm.af1 * tk + rel, alm.af1 + rel_dot, E)


def rot_z(theta) -> np.ndarray:
    """Rotation of ECEF coordinates by the Earth's rotation angle theta (array -> (n,3,3))."""
    th = np.asarray(theta, dtype=float)
    c, s = np.cos(th), np.sin(th)
    R = np.zeros(th.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1], R[..., 2, 2] = c, s, -s, c, 1.0
    return R


@dataclass
class Geometry:
    """Signal geometry of every almanac satellite for one receiver position and receive time."""

    tau_s: np.ndarray  # (n,) signal travel time [s]
    range_m: np.ndarray  # (n,) geometric range (Sagnac included) [m]
    sat_pos_m: np.ndarray  # (n, 3) transmit-time position in the receive-time ECEF frame
    sat_vel_mps: np.ndarray  # (n, 3) transmit-time velocity, same rotation
    sat_clock_bias_s: np.ndarray  # (n,) at transmit time
    sat_clock_drift_sps: np.ndarray
    elevation_rad: np.ndarray
    azimuth_rad: np.ndarray  # clockwise from north


def geometry(alm: Almanac, t_rx_k_s: float, r_rx_ecef_m) -> Geometry:
    """Light-time solution with the Sagnac rotation (4 fixed-point iterations, < 1e-9 m)."""
    r_rx = np.asarray(r_rx_ecef_m, dtype=float).reshape(3)
    tau = np.full(len(alm), 0.075)
    for _ in range(4):
        st = sat_states(alm, t_rx_k_s - tau)
        R = rot_z(OMEGA_E_GPS_RADPS * tau)
        pos = np.einsum("nij,nj->ni", R, st.pos_m)
        rng = np.linalg.norm(pos - r_rx, axis=1)
        tau = rng / C_MPS
    st = sat_states(alm, t_rx_k_s - tau)
    R = rot_z(OMEGA_E_GPS_RADPS * tau)
    pos = np.einsum("nij,nj->ni", R, st.pos_m)
    vel = np.einsum("nij,nj->ni", R, st.vel_mps)
    los = pos - r_rx
    rng = np.linalg.norm(los, axis=1)
    lat, lon, _ = ecef_to_geodetic(r_rx)
    enu = (rot_ecef_to_enu(lat, lon) @ (los / rng[:, None]).T).T
    el = np.arcsin(np.clip(enu[:, 2], -1.0, 1.0))
    az = np.arctan2(enu[:, 0], enu[:, 1]) % (2.0 * math.pi)
    return Geometry(rng / C_MPS, rng, pos, vel, st.clock_bias_s, st.clock_drift_sps, el, az)


def klobuchar_obliquity(el_rad) -> np.ndarray:
    """Ionospheric slant factor ``F = 1 + 16 (0.53 - E)^3``, E in semicircles (IS-GPS-200 20.3.3.5.2.5)."""
    E = np.asarray(el_rad) / math.pi
    return 1.0 + 16.0 * (0.53 - E) ** 3


def tropo_mapping(el_rad) -> np.ndarray:
    """Tropospheric mapping ``1.001 / sqrt(0.002001 + sin^2 el)`` (RTCA DO-229 A.4.2.4)."""
    return 1.001 / np.sqrt(0.002001 + np.sin(np.asarray(el_rad)) ** 2)


def elevation_factor(el_rad) -> np.ndarray:
    """Noise scale ``k(el) = sqrt(1/2 + 1/(2 sin^2 el))``: 1 at zenith, 4.1 at 10 deg."""
    s = np.maximum(np.sin(np.asarray(el_rad)), math.sin(math.radians(2.0)))
    return np.sqrt(0.5 + 0.5 / s ** 2)


# ----------------------------------------------------------------------------- clock, schedule
class ReceiverClock:
    """Receiver clock offset ``b`` [s] and drift ``d`` [s/s]: ``b' = d + w_f``, ``d' = w_g``.

    ``S_f = h0 / 2``, ``S_g = 2 pi^2 h_-2`` (Brown & Hwang Sec. 9.3); the discrete process
    noise over ``dt`` is ``Q = [[S_f dt + S_g dt^3/3, S_g dt^2/2], [S_g dt^2/2, S_g dt]]``.
    """

    def __init__(self, bias0_s: float, drift0_sps: float, h0: float, h_2: float,
                 rng: np.random.Generator) -> None:
        if h0 < 0.0 or h_2 < 0.0:
            raise ValueError(f"clock Allan coefficients must be >= 0, got h0={h0}, h_-2={h_2}")
        self.bias_s, self.drift_sps = float(bias0_s), float(drift0_sps)
        self.S_f, self.S_g = 0.5 * h0, 2.0 * math.pi ** 2 * h_2
        self.rng = rng

    def Q(self, dt_s: float) -> np.ndarray:
        Sf, Sg, h = self.S_f, self.S_g, dt_s
        return np.array([[Sf * h + Sg * h ** 3 / 3.0, Sg * h ** 2 / 2.0],
                         [Sg * h ** 2 / 2.0, Sg * h]])

    def advance(self, dt_s: float) -> None:
        z = self.rng.standard_normal(2)
        if dt_s <= 0.0:
            return
        Q = self.Q(dt_s)
        # Cholesky of a 2x2 PSD matrix, robust when one of the terms is zero
        l11 = math.sqrt(max(Q[0, 0], 0.0))
        l21 = Q[1, 0] / l11 if l11 > 0.0 else 0.0
        l22 = math.sqrt(max(Q[1, 1] - l21 * l21, 0.0))
        self.bias_s += self.drift_sps * dt_s + l11 * z[0]
        self.drift_sps += l21 * z[0] + l22 * z[1]


class VisibilitySchedule:
    """How many satellites the receiver tracks, piecewise constant in simulated time.

    Parameters
    ----------
    times_s : sequence of float
        Start times of the segments [s], strictly increasing, the first one <= 0 applies
        from the start (before ``times_s[0]`` the first count applies too).
    counts : sequence of int
        Satellites tracked from each time on: -1 = all above the mask, 0 = full outage,
        n > 0 = the n highest above the mask (fewer if fewer are up).

    Examples
    --------
    Thesis Fig. 6-13 (8, 4 after 5 min, 3 after 6 min):

    >>> s = VisibilitySchedule([0.0, 300.0, 360.0], [8, 4, 3])
    >>> s.count_at(299.9), s.count_at(300.0), s.count_at(1e4)
    (8, 4, 3)
    """

    def __init__(self, times_s: Sequence[float], counts: Sequence[int]) -> None:
        times = [float(t) for t in times_s]
        cnts = [int(c) for c in counts]
        if len(times) != len(cnts) or not times:
            raise ValueError(f"gnss schedule: times_s ({len(times)}) and counts ({len(cnts)}) "
                             "must be non-empty and of equal length")
        if any(not math.isfinite(t) for t in times) or any(b <= a for a, b in zip(times, times[1:])):
            raise ValueError(f"gnss schedule: times_s must be finite and strictly increasing, got {times}")
        if any(c < -1 for c in cnts):
            raise ValueError(f"gnss schedule: counts must be >= -1 (-1 = all above mask), got {cnts}")
        self.times_s, self.counts = times, cnts

    def count_at(self, t_s: float) -> int:
        c = self.counts[0]
        for t, n in zip(self.times_s, self.counts):
            if t_s >= t:
                c = n
        return c


# the least squares and its DOP: mwcv_msgs_py.gnss_wls (one solver with the estimator's)


# ----------------------------------------------------------------------------- the receiver
@dataclass(frozen=True)
class GnssConfig:
    """Parameters of the simulated receiver (defaults: docs/sim.md, "GNSS")."""

    elevation_mask_deg: float = 10.0
    schedule_times_s: tuple = (0.0,)
    schedule_counts: tuple = (-1,)
    pr_sigma_m: float = 0.5  # white pseudorange noise at zenith [m]
    pr_correlated_sigma_m: float = 1.5  # Gauss-Markov pseudorange error at zenith [m]
    pr_correlated_tau_s: float = 300.0
    prr_sigma_mps: float = 0.05  # white pseudorange-rate noise at zenith [m/s]
    iono_vertical_delay_m: float = 3.0
    tropo_zenith_delay_m: float = 2.4
    clock_bias0_s: float = 1.0e-4
    clock_drift0_sps: float = 1.0e-7
    clock_h0: float = 2.0e-19
    clock_h_2: float = 2.0e-20
    cn0_zenith_dbhz: float = 48.0
    cn0_horizon_dbhz: float = 32.0
    max_pdop: float = 50.0

    def __post_init__(self) -> None:
        def need(name, ok, rng):
            if not ok:
                raise ValueError(f"gnss parameter {name} = {getattr(self, name)!r} out of range {rng}")
        need("elevation_mask_deg", -5.0 <= self.elevation_mask_deg <= 60.0, "[-5, 60] deg")
        for n in ("pr_sigma_m", "pr_correlated_sigma_m", "prr_sigma_mps", "iono_vertical_delay_m",
                  "tropo_zenith_delay_m", "clock_h0", "clock_h_2"):
            need(n, math.isfinite(getattr(self, n)) and getattr(self, n) >= 0.0, "[0, inf)")
        need("pr_correlated_tau_s", self.pr_correlated_tau_s > 0.0, "(0, inf) s")
        need("max_pdop", self.max_pdop > 1.0, "(1, inf)")
        need("cn0_horizon_dbhz", 0.0 < self.cn0_horizon_dbhz <= self.cn0_zenith_dbhz <= 70.0,
             "0 < cn0_horizon_dbhz <= cn0_zenith_dbhz <= 70 dB-Hz")
        VisibilitySchedule(self.schedule_times_s, self.schedule_counts)  # validates
        if self.pr_sigma_m == 0.0 and self.pr_correlated_sigma_m == 0.0:
            pass  # noise-free pseudoranges are allowed (tests); sigmas published as a floor
        if self.prr_sigma_mps == 0.0:
            pass


@dataclass
class GnssObservation:
    """One tracked satellite's measurement (what GnssMeasurement.msg carries)."""

    prn: int
    pseudorange_m: float
    pseudorange_sigma_m: float
    pseudorange_rate_mps: float
    pseudorange_rate_sigma_mps: float
    cn0_dbhz: float
    sat_position_ecef_m: np.ndarray
    sat_velocity_ecef_mps: np.ndarray
    sat_clock_bias_s: float
    sat_clock_drift_sps: float
    iono_delay_m: float
    tropo_delay_m: float
    elevation_rad: float
    azimuth_rad: float


@dataclass
class GnssEpochOutput:
    t_s: float  # simulated receive time [s]
    gps_week: int
    gps_tow_s: float
    observations: list[GnssObservation]
    fix: PositionSolution | None
    velocity: VelocitySolution | None
    n_above_mask: int
    clock_bias_s: float  # true receiver clock state (for tests and evaluation)
    clock_drift_sps: float
    fix_status: str = field(default="")  # "", "too_few_satellites", "pdop", "no_convergence"


SIGMA_FLOOR_M = 1e-3  # published sigma floor when the noise is set to zero [m]
SIGMA_FLOOR_MPS = 1e-4


class GnssReceiver:
    """Simulated GPS receiver: raw measurements of the tracked satellites and its own fix.

    Parameters
    ----------
    almanac : Almanac
        The constellation (unhealthy satellites are dropped).
    start : GpsEpoch
        GPS time of simulated time zero.
    config : GnssConfig
    rng : numpy.random.Generator
        The receiver's only random source (draw order fixed per epoch, independent of which
        satellites are visible: the same seed gives the same measurements whatever the
        schedule).
    """

    def __init__(self, almanac: Almanac, start: GpsEpoch, config: GnssConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.alm = almanac.healthy()
        if len(self.alm) == 0:
            raise ValueError("almanac has no healthy satellite")
        self.start = start
        self.cfg = config or GnssConfig()
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.schedule = VisibilitySchedule(self.cfg.schedule_times_s, self.cfg.schedule_counts)
        c = self.cfg
        self.clock = ReceiverClock(c.clock_bias0_s, c.clock_drift0_sps, c.clock_h0, c.clock_h_2, self.rng)
        n = len(self.alm)
        self._m = c.pr_correlated_sigma_m * self.rng.standard_normal(n)  # stationary start
        self._t_last: float | None = None
        self._last_fix: np.ndarray | None = None

    def t_k(self, t_s: float) -> float:
        """Seconds from the almanac's toa to simulated time t."""
        return self.start.since(self.alm.week, self.alm.toa_s, t_s)

    def epoch(self, t_s: float, r_rx_ecef_m, v_rx_ecef_mps) -> GnssEpochOutput:
        """Measure at simulated receive time ``t_s`` for the antenna at ``r_rx`` moving at ``v_rx``."""
        c = self.cfg
        n = len(self.alm)
        dt = 0.0 if self._t_last is None else t_s - self._t_last
        if dt < 0.0:
            raise ValueError(f"gnss epochs must be in time order ({t_s} after {self._t_last})")
        self._t_last = t_s
        # --- random draws: fixed order and count per epoch
        self.clock.advance(dt)
        phi = math.exp(-dt / c.pr_correlated_tau_s)
        z_m = self.rng.standard_normal(n)
        z_w = self.rng.standard_normal(n)
        z_r = self.rng.standard_normal(n)
        self._m = phi * self._m + c.pr_correlated_sigma_m * math.sqrt(1.0 - phi * phi) * z_m
        # --- geometry (and its exact rate by a central difference of the light-time solution)
        r_rx = np.asarray(r_rx_ecef_m, dtype=float).reshape(3)
        v_rx = np.asarray(v_rx_ecef_mps, dtype=float).reshape(3)
        tk = self.t_k(t_s)
        g = geometry(self.alm, tk, r_rx)
        h = 1e-3
        rate = (geometry(self.alm, tk + h, r_rx + v_rx * h).range_m
                - geometry(self.alm, tk - h, r_rx - v_rx * h).range_m) / (2.0 * h)
        k = elevation_factor(g.elevation_rad)
        iono = c.iono_vertical_delay_m * klobuchar_obliquity(g.elevation_rad)
        tropo = c.tropo_zenith_delay_m * tropo_mapping(g.elevation_rad)
        pr = (g.range_m + C_MPS * (self.clock.bias_s - g.sat_clock_bias_s) + iono + tropo
              + k * (self._m + c.pr_sigma_m * z_w))
        prr = (rate + C_MPS * (self.clock.drift_sps - g.sat_clock_drift_sps) + k * c.prr_sigma_mps * z_r)
        sig = np.maximum(k * math.hypot(c.pr_sigma_m, c.pr_correlated_sigma_m), SIGMA_FLOOR_M)
        sig_r = np.maximum(k * c.prr_sigma_mps, SIGMA_FLOOR_MPS)
        s_el = np.sin(np.clip(g.elevation_rad, 0.0, None))
        cn0 = c.cn0_horizon_dbhz + (c.cn0_zenith_dbhz - c.cn0_horizon_dbhz) * s_el
        # --- visibility: mask, then the schedule keeps the highest satellites
        above = np.flatnonzero(g.elevation_rad >= math.radians(c.elevation_mask_deg))
        want = self.schedule.count_at(t_s)
        order = above[np.argsort(-g.elevation_rad[above], kind="stable")]
        used = order if want < 0 else order[:want]
        used = used[np.argsort(self.alm.prn[used], kind="stable")]
        obs = [GnssObservation(int(self.alm.prn[i]), float(pr[i]), float(sig[i]), float(prr[i]),
                               float(sig_r[i]), float(cn0[i]), g.sat_pos_m[i].copy(),
                               g.sat_vel_mps[i].copy(), float(g.sat_clock_bias_s[i]),
                               float(g.sat_clock_drift_sps[i]), float(iono[i]), float(tropo[i]),
                               float(g.elevation_rad[i]), float(g.azimuth_rad[i])) for i in used]
        fix, vel, status = self.solve(obs)
        week, tow = self.start.week_tow(t_s)
        return GnssEpochOutput(t_s, week, tow, obs, fix, vel, int(above.size), self.clock.bias_s,
                               self.clock.drift_sps, status)

    def solve(self, obs: list[GnssObservation]):
        """The receiver's own solution from its observations: (fix, velocity, status)."""
        if len(obs) < 4:
            return None, None, "too_few_satellites"
        S = np.array([o.sat_position_ecef_m for o in obs])
        pr = np.array([o.pseudorange_m + C_MPS * o.sat_clock_bias_s - o.iono_delay_m - o.tropo_delay_m
                       for o in obs])
        sig = np.array([o.pseudorange_sigma_m for o in obs])
        x0 = None if self._last_fix is None else self._last_fix
        fix = solve_position(S, pr, sig, x0)
        if fix is None and x0 is not None:
            fix = solve_position(S, pr, sig, None)
        if fix is None:
            return None, None, "no_convergence"
        if fix.dop["pdop"] > self.cfg.max_pdop:
            return None, None, "pdop"
        self._last_fix = np.append(fix.r_ecef_m, fix.clock_bias_m)
        V = np.array([o.sat_velocity_ecef_mps for o in obs])
        prr = np.array([o.pseudorange_rate_mps + C_MPS * o.sat_clock_drift_sps for o in obs])
        sig_r = np.array([o.pseudorange_rate_sigma_mps for o in obs])
        vel = solve_velocity(S, V, fix.r_ecef_m, prr, sig_r)
        return fix, vel, ""
