"""WGS-84 Earth model: radii of curvature, normal gravity, Earth rate, frame conversions.

Everything the strapdown mechanisation of thesis ch.6 needs about the Earth, in SI units
(angles in radians inside; ``_deg`` in a name means degrees). Local-level frame = ENU
(REP-103), as in thesis eq. 6-11 (velocity order E, N, U).

References: NIMA TR8350.2 (WGS-84 constants, Somigliana normal gravity and its height
expansion, eq. 4-1 and 4-3); Groves, *Principles of GNSS, Inertial, and Multisensor Integrated
Navigation Systems*, 2nd ed., ch. 2 (radii of curvature, ECEF <-> geodetic).
"""
from __future__ import annotations

import math

import numpy as np

# WGS-84 constants and the shared conversions: mwcv_msgs_py.geodesy (one definition with the
# simulator's); this module adds what only the strapdown mechanisation needs. The mechanisation
# uses the WGS-84 Earth rate (OMEGA_E_RADPS here), the GPS orbit models the IS-GPS-200 one.
from mwcv_msgs_py.geodesy import (A_M, B_M, E2, F_FLAT, G0_MPS2, GAMMA_E_MPS2, J2, K_SOMIGLIANA,  # noqa: F401
                                  M_GRAV, GM_WGS84_M3PS2 as GM_M3PS2, OMEGA_E_WGS84_RADPS as OMEGA_E_RADPS,
                                  ecef_to_geodetic, enu_to_geodetic, geodetic_to_ecef, geodetic_to_enu,
                                  normal_gravity, radii, rot_ecef_to_enu)

R_MEAN_M = 6371008.8  # mean Earth radius [m] (thesis eq. 6-22 "r")


def normal_gravity_dh(lat_rad: float, h_m: float) -> float:
    """Vertical gradient d(gamma)/dh of :func:`normal_gravity` [1/s^2] (about -3.09e-6).

    Thesis eq. 6-22 approximates it by ``-2 g / (r + h)``; this is its exact derivative.
    """
    s2 = math.sin(lat_rad) ** 2
    g0 = GAMMA_E_MPS2 * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2 * s2)
    return g0 * (-2.0 / A_M * (1.0 + F_FLAT + M_GRAV - 2.0 * F_FLAT * s2) + 6.0 / A_M**2 * h_m)


def earth_rate_enu(lat_rad: float) -> np.ndarray:
    """omega_ie^n: Earth rotation in the local ENU frame [rad/s] (thesis, below eq. 6-15)."""
    return np.array([0.0, OMEGA_E_RADPS * math.cos(lat_rad), OMEGA_E_RADPS * math.sin(lat_rad)])


def transport_rate_enu(lat_rad: float, h_m: float, v_enu_mps) -> np.ndarray:
    """omega_en^n: rotation of the ENU frame w.r.t. the Earth [rad/s].

    Thesis (below eq. 6-15) prints ``omega_el = [-phi_dot, lambda_dot cos(phi),
    lambda_dot sin(phi)]`` with ``phi_dot = v_n / (R_M + h)`` and
    ``lambda_dot = v_e / ((R_N + h) cos(phi))``.
    """
    R_M, R_N = radii(lat_rad)
    v_e, v_n = v_enu_mps[0], v_enu_mps[1]
    return np.array([-v_n / (R_M + h_m), v_e / (R_N + h_m),
                     v_e * math.tan(lat_rad) / (R_N + h_m)])


def gravitation_ecef_j2(r_ecef_m) -> np.ndarray:
    """Gravitational acceleration (no centrifugal term) of a J2 Earth in ECEF [m/s^2].

    Independent of :func:`normal_gravity` on purpose: the IMU simulator uses it, the
    mechanisation uses normal gravity, so a stationary-IMU test checks one against the other.
    """
    r = np.asarray(r_ecef_m, dtype=float)
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    rn = np.sqrt(x * x + y * y + z * z)
    k = 1.5 * J2 * (A_M / rn) ** 2
    zr2 = (z / rn) ** 2
    c = -GM_M3PS2 / rn**3
    return np.stack([c * x * (1.0 + k * (1.0 - 5.0 * zr2)), c * y * (1.0 + k * (1.0 - 5.0 * zr2)),
                     c * z * (1.0 + k * (3.0 - 5.0 * zr2))], axis=-1)
