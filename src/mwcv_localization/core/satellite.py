"""GPS broadcast ephemerides: satellite position, velocity and clock at transmit time
(IS-GPS-200 Table 20-IV and 20.3.3.3.3), and the atmospheric models the walk importer needs.

Written here rather than taken from a library: the RINEX reader used (georinex, pinned) ships
``keplerian2ecef``, but it solves Kepler's equation with a single fixed-point step (errors of
hundreds of metres at e = 0.01), uses the WGS-84 GM instead of IS-GPS-200's, and gives neither
velocities nor the satellite clock; no other well-kept package on PyPI gives these without
pulling a whole positioning suite. The algorithm is short and is tested against the
simulator's independent almanac propagation and, end to end, by the single-point solution of
the real walk against its RTK reference.

Conventions: times are continuous GPS seconds since 1980-01-06 (``week * 604800 + tow``).
``transmit_state`` follows the RINEX/RTKLIB definition of the pseudorange
(``P = c (t_rx,receiver - t_tx,satellite)``), so the transmit time in satellite time is
``t_rx_tag - P / c`` whatever the receiver clock error; the satellite state is rotated into
the ECEF frame of the receive time by the Earth rotation during the travel time (Sagnac), as
``GnssMeasurement.msg`` requires.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# IS-GPS-200 values, one definition (mwcv_msgs_py.geodesy). This broadcast-ephemeris orbit model
# stays separate from the simulator's almanac propagation (mwcv_sim.core.gnss) on purpose: the
# estimator's tests on simulated data compare two independent implementations.
from mwcv_msgs_py.geodesy import C_MPS, GM_GPS_M3PS2, OMEGA_E_GPS_RADPS  # noqa: E402
F_REL = -4.442807633e-10  # relativistic clock constant [s/m^0.5]
from mwcv_msgs_py.geodesy import SECONDS_PER_WEEK as WEEK_S  # noqa: E402
L1_HZ, L2_HZ = 1575.42e6, 1227.60e6
GAMMA_L1L2 = (L1_HZ / L2_HZ) ** 2

# RTKLIB's default Klobuchar coefficients (rtkcmn.c ion_default, used when a navigation file
# carries none): alpha0..3, beta0..3
KLOBUCHAR_DEFAULT = (0.1118e-07, -0.7451e-08, -0.5961e-07, 0.1192e-06,
                     0.1167e+06, -0.2294e+06, -0.1311e+06, 0.1049e+07)


@dataclass(frozen=True)
class Ephemeris:
    """One GPS LNAV broadcast ephemeris (RINEX 3 navigation record)."""

    prn: int
    week: int  # GPS week of toe (continuous)
    toe_s: float  # time of ephemeris [s of week]
    toc_gps_s: float  # clock reference time, continuous GPS seconds
    af0: float
    af1: float
    af2: float
    crs: float
    delta_n: float
    m0: float
    cuc: float
    e: float
    cus: float
    sqrt_a: float
    cic: float
    omega0: float
    cis: float
    i0: float
    crc: float
    omega: float
    omega_dot: float
    idot: float
    tgd: float
    health: int = 0
    iode: int = 0
    fit_interval_h: float = 4.0

    @property
    def toe_gps_s(self) -> float:
        return self.week * WEEK_S + self.toe_s


def solve_kepler(M: float, e: float) -> float:
    E = M + e * math.sin(M)
    for _ in range(12):
        dE = (E - e * math.sin(E) - M) / (1.0 - e * math.cos(E))
        E -= dE
        if abs(dE) < 1e-15:
            break
    return E


def _tk(t: float, ref: float) -> float:
    """Time from a reference, wrapped to +-half a week (IS-GPS-200 20.3.3.4.3)."""
    d = t - ref
    return d - WEEK_S * round(d / WEEK_S)


def sat_position(eph: Ephemeris, t_gps_s: float) -> tuple[np.ndarray, float]:
    """ECEF position [m] at GPS time ``t`` (frame of that time) and eccentric anomaly E."""
    A = eph.sqrt_a**2
    n = math.sqrt(GM_GPS_M3PS2 / A**3) + eph.delta_n
    tk = _tk(t_gps_s, eph.toe_gps_s)
    E = solve_kepler(eph.m0 + n * tk, eph.e)
    nu = math.atan2(math.sqrt(1.0 - eph.e**2) * math.sin(E), math.cos(E) - eph.e)
    phi = nu + eph.omega
    s2, c2 = math.sin(2.0 * phi), math.cos(2.0 * phi)
    u = phi + eph.cus * s2 + eph.cuc * c2
    r = A * (1.0 - eph.e * math.cos(E)) + eph.crs * s2 + eph.crc * c2
    i = eph.i0 + eph.cis * s2 + eph.cic * c2 + eph.idot * tk
    xp, yp = r * math.cos(u), r * math.sin(u)
    Om = eph.omega0 + (eph.omega_dot - OMEGA_E_GPS_RADPS) * tk - OMEGA_E_GPS_RADPS * eph.toe_s
    cO, sO, ci = math.cos(Om), math.sin(Om), math.cos(i)
    return np.array([xp * cO - yp * ci * sO, xp * sO + yp * ci * cO, yp * math.sin(i)]), E


def sat_clock(eph: Ephemeris, t_gps_s: float, E: float | None = None) -> float:
    """Satellite clock offset for L1 C/A users [s]: polynomial + relativistic term - T_GD."""
    if E is None:
        E = sat_position(eph, t_gps_s)[1]
    dt = _tk(t_gps_s, eph.toc_gps_s)
    rel = F_REL * eph.e * eph.sqrt_a * math.sin(E)
    return eph.af0 + eph.af1 * dt + eph.af2 * dt * dt + rel - eph.tgd


def sat_state(eph: Ephemeris, t_gps_s: float, h_s: float = 0.05):
    """Position [m], velocity [m/s] (ECEF, frame of time t), clock [s] and drift [s/s].

    Velocity and drift by a central difference over ``+-h_s`` of the exact model (truncation
    below 1e-6 m/s for GPS orbits).
    """
    p, E = sat_position(eph, t_gps_s)
    pa, Ea = sat_position(eph, t_gps_s + h_s)
    pb, Eb = sat_position(eph, t_gps_s - h_s)
    v = (pa - pb) / (2.0 * h_s)
    drift = (sat_clock(eph, t_gps_s + h_s, Ea) - sat_clock(eph, t_gps_s - h_s, Eb)) / (2.0 * h_s)
    return p, v, sat_clock(eph, t_gps_s, E), drift


def rot_sagnac(theta: float) -> np.ndarray:
    """Coordinates in the ECEF frame rotated on by ``theta`` = omega_e * travel time."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def transmit_state(eph: Ephemeris, t_rx_tag_gps_s: float, pseudorange_m: float,
                   r_rx_ecef_m) -> dict:
    """Satellite state at the transmit time of a pseudorange, in the receive-time ECEF frame.

    Parameters
    ----------
    t_rx_tag_gps_s : float
        Receiver time tag of the observation (continuous GPS seconds, receiver clock).
    pseudorange_m : float
        The code pseudorange.
    r_rx_ecef_m : array_like (3,)
        Approximate receiver position (only for the travel time of the Sagnac rotation;
        100 m error -> < 1 mm).

    Returns
    -------
    dict with ``pos``, ``vel`` (ECEF, rotated), ``clock_s``, ``drift_sps``, ``t_tx`` (GPS s),
    ``tau_s`` (geometric travel time).
    """
    t_sv = t_rx_tag_gps_s - pseudorange_m / C_MPS  # transmit time, satellite clock
    dts = sat_clock(eph, t_sv)
    dts = sat_clock(eph, t_sv - dts)
    t_tx = t_sv - dts
    p, v, clk, drift = sat_state(eph, t_tx)
    r = np.asarray(r_rx_ecef_m, dtype=float)
    tau = float(np.linalg.norm(p - r)) / C_MPS
    for _ in range(3):
        R = rot_sagnac(OMEGA_E_GPS_RADPS * tau)
        tau = float(np.linalg.norm(R @ p - r)) / C_MPS
    R = rot_sagnac(OMEGA_E_GPS_RADPS * tau)
    return {"pos": R @ p, "vel": R @ v, "clock_s": clk, "drift_sps": drift, "t_tx": t_tx,
            "tau_s": tau}


def klobuchar_delay_m(lat_rad: float, lon_rad: float, az_rad: float, el_rad: float,
                      tow_s: float, coeffs=KLOBUCHAR_DEFAULT) -> float:
    """L1 ionospheric delay of the broadcast (Klobuchar) model, IS-GPS-200 20.3.3.5.2.5 [m]."""
    a, b = coeffs[:4], coeffs[4:]
    E = el_rad / math.pi  # semicircles
    psi = 0.0137 / (E + 0.11) - 0.022
    phi_u, lam_u = lat_rad / math.pi, lon_rad / math.pi
    phi_i = min(max(phi_u + psi * math.cos(az_rad), -0.416), 0.416)
    lam_i = lam_u + psi * math.sin(az_rad) / math.cos(phi_i * math.pi)
    phi_m = phi_i + 0.064 * math.cos((lam_i - 1.617) * math.pi)
    t = (4.32e4 * lam_i + tow_s) % 86400.0
    F = 1.0 + 16.0 * (0.53 - E) ** 3
    amp = max(0.0, sum(a[n] * phi_m**n for n in range(4)))
    per = max(72000.0, sum(b[n] * phi_m**n for n in range(4)))
    x = 2.0 * math.pi * (t - 50400.0) / per
    if abs(x) < 1.57:
        return C_MPS * F * (5e-9 + amp * (1.0 - x * x / 2.0 + x**4 / 24.0))
    return C_MPS * F * 5e-9


def tropo_delay_m(lat_rad: float, h_m: float, el_rad: float, humidity: float = 0.7) -> float:
    """Saastamoinen zenith delays of a standard atmosphere over 1/cos(z) (RTKLIB tropmodel)."""
    if el_rad <= 0.0 or h_m < -100.0 or h_m > 1e4:
        return 0.0
    hgt = max(h_m, 0.0)
    pres = 1013.25 * (1.0 - 2.2557e-5 * hgt) ** 5.2568
    temp = 15.0 - 6.5e-3 * hgt + 273.16
    e = 6.108 * humidity * math.exp((17.15 * temp - 4684.0) / (temp - 38.45))
    cz = math.cos(math.pi / 2.0 - el_rad)
    trph = 0.0022768 * pres / (1.0 - 0.00266 * math.cos(2.0 * lat_rad) - 0.00028 * hgt / 1e3) / cz
    trpw = 0.002277 * (1255.0 / temp + 0.05) * e / cz
    return trph + trpw
