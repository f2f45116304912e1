"""WGS-84 geodesy and GPS time, one definition for the simulator and the estimator (pure numpy,
no rclpy; issue 19: ``mwcv_sim/core/geodesy.py`` and ``mwcv_localization/core/earth.py`` held
about 130 overlapping lines).

Geodetic <-> ECEF <-> ENU, the radii of curvature, WGS-84 normal gravity, the Earth rotation
rate, the geodetic origin of a ``map`` frame (REP-105: ``map`` is fixed to ``earth``) and GPS
time (week, time of week). The strapdown-specific parts (transport rate, the gradient of
gravity, the J2 gravitation of the IMU simulator) stay in ``mwcv_localization.core.earth``.

Conventions: angles in radians inside (``_deg`` in a name means degrees), ECEF = WGS-84
Earth-centred Earth-fixed, ENU = east-north-up (REP-103). Constants from NIMA TR8350.2 (WGS-84)
and IS-GPS-200 (the GPS values of GM and of the Earth rate, which GPS orbit computations from
broadcast parameters must use).

The two Earth-rate values, both named (they differ by 1.5e-14 rad/s, 2e-10 relative):

* :data:`OMEGA_E_WGS84_RADPS` = 7.292115e-5, the WGS-84 defining parameter: the estimator's
  strapdown mechanisation (``mwcv_localization.core.earth``: Earth and transport rates,
  alignment), normal gravity (its ``m``), and the thesis ("15 deg/h").
* :data:`OMEGA_E_GPS_RADPS` = 7.2921151467e-5, IS-GPS-200: the GPS orbit and Sagnac
  computations (``mwcv_localization.core.satellite``, ``mwcv_sim.core.gnss``) and the
  simulator's rotating world (``mwcv_sim.core.imu``: the Earth rate the simulated gyros sense,
  the same rotation its satellites are propagated in).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .units import C_MPS  # noqa: F401  (the GPS models take the speed of light from here too)

# WGS-84 (NIMA TR8350.2 Table 3.1 / 3.3 / 3.4)
A_M = 6378137.0  # semi-major axis [m]
F_FLAT = 1.0 / 298.257223563  # flattening [-]
B_M = A_M * (1.0 - F_FLAT)  # semi-minor axis [m]
E2 = F_FLAT * (2.0 - F_FLAT)  # first eccentricity squared [-]
EP2 = E2 / (1.0 - E2)  # second eccentricity squared [-]
GM_WGS84_M3PS2 = 3.986004418e14  # Earth's gravitational constant, WGS-84 [m^3/s^2]
J2 = 1.082626683e-3  # second zonal harmonic [-]
GAMMA_E_MPS2 = 9.7803253359  # normal gravity at the equator [m/s^2]
GAMMA_P_MPS2 = 9.8321849378  # normal gravity at the poles [m/s^2]
K_SOMIGLIANA = 0.00193185265241  # Somigliana constant (TR8350.2 Table 3.4) [-]
OMEGA_E_WGS84_RADPS = 7.292115e-5  # Earth rotation rate, WGS-84 [rad/s] (see the module note)
M_GRAV = OMEGA_E_WGS84_RADPS**2 * A_M**2 * B_M / GM_WGS84_M3PS2  # omega^2 a^2 b / GM [-]
G0_MPS2 = 9.80665  # standard gravity, the unit "g" of accelerometer data sheets [m/s^2]

# IS-GPS-200 (GPS orbits from broadcast parameters)
GM_GPS_M3PS2 = 3.986005e14  # Earth's gravitational constant for GPS orbits [m^3/s^2]
OMEGA_E_GPS_RADPS = 7.2921151467e-5  # Earth rotation rate, IS-GPS-200 [rad/s] (see the module note)

# GPS time
SECONDS_PER_WEEK = 604800.0
GPS_EPOCH_UNIX_S = 315964800  # 1980-01-06 00:00:00 UTC in seconds since 1970 (GPS scale: no leap seconds)


def radii(lat_rad: float) -> tuple[float, float]:
    """Meridian and prime-vertical radii of curvature ``(R_M, R_N)`` [m] at a geodetic latitude
    (thesis eq. 6-12; Groves 2nd ed. eq. 2.105/2.106).

    Examples
    --------
    >>> R_M, R_N = radii(0.0)
    >>> round(R_N) == round(A_M), R_M < R_N
    (True, True)
    """
    s2 = math.sin(lat_rad) ** 2
    den = 1.0 - E2 * s2
    R_N = A_M / math.sqrt(den)
    R_M = A_M * (1.0 - E2) / (den * math.sqrt(den))
    return R_M, R_N


def normal_gravity(lat_rad: float, h_m: float) -> float:
    """Magnitude of WGS-84 normal gravity at geodetic latitude and ellipsoidal height [m/s^2].

    Somigliana's closed formula at the ellipsoid with the second-order height expansion
    ``gamma(lat, h) = gamma_0(lat) * (1 - 2/a (1 + f + m - 2 f sin^2 lat) h + 3 h^2 / a^2)``
    (NIMA TR8350.2 eq. 4-1 and 4-3). Normal gravity is gravitation plus the centrifugal
    acceleration of the rotating level ellipsoid ("gravity", not "gravitation"), along the
    ellipsoid normal (down: the gravity vector in ENU is ``[0, 0, -gamma]``); its deflection
    from the normal off the ellipsoid (< 1e-8 m/s^2 per m of height) is neglected.

    Examples
    --------
    >>> 9.78 < normal_gravity(0.0, 0.0) < 9.781 < 9.83 < normal_gravity(math.pi / 2, 0.0)
    True
    """
    s2 = math.sin(lat_rad) ** 2
    g0 = GAMMA_E_MPS2 * (1.0 + K_SOMIGLIANA * s2) / math.sqrt(1.0 - E2 * s2)
    return g0 * (1.0 - 2.0 / A_M * (1.0 + F_FLAT + M_GRAV - 2.0 * F_FLAT * s2) * h_m
                 + 3.0 / A_M**2 * h_m * h_m)


def geodetic_to_ecef(lat_rad, lon_rad, h_m) -> np.ndarray:
    """Geodetic (rad, rad, m) to ECEF [m]; broadcasts over arrays (last axis = xyz).

    Examples
    --------
    >>> geodetic_to_ecef(0.0, 0.0, 0.0)[0] == A_M
    True
    """
    lat = np.asarray(lat_rad, dtype=float)
    lon = np.asarray(lon_rad, dtype=float)
    h = np.asarray(h_m, dtype=float)
    s = np.sin(lat)
    R_N = A_M / np.sqrt(1.0 - E2 * s * s)
    c = np.cos(lat)
    return np.stack([(R_N + h) * c * np.cos(lon), (R_N + h) * c * np.sin(lon),
                     (R_N * (1.0 - E2) + h) * s], axis=-1)


def ecef_to_geodetic(r_ecef_m):
    """ECEF [m] (..., 3) to geodetic latitude [rad], longitude [rad], ellipsoidal height [m].

    Bowring's initial value and 5 iterations on the latitude: converged to < 1e-11 rad and
    sub-micrometre anywhere near the Earth's surface (on the polar axis too: ``h = |z| - b``).
    One point gives numpy float scalars (floats), an array of points arrays.
    """
    r = np.asarray(r_ecef_m, dtype=float)
    if r.shape == (3,):
        # one point, the simulator's IMU at 100 Hz (issue 18): the same iteration in math
        # instead of numpy, 4 us instead of ~150 us of ufunc calls on 0-d arrays
        return _ecef_to_geodetic_point(float(r[0]), float(r[1]), float(r[2]))
    x, y, z = r[..., 0], r[..., 1], r[..., 2]
    lon = np.arctan2(y, x)
    p = np.hypot(x, y)
    theta = np.arctan2(z * A_M, p * B_M)
    lat = np.arctan2(z + EP2 * B_M * np.sin(theta) ** 3, p - E2 * A_M * np.cos(theta) ** 3)
    h = np.zeros_like(p)
    for _ in range(5):
        s = np.sin(lat)
        R_N = A_M / np.sqrt(1.0 - E2 * s * s)
        c = np.cos(lat)
        # height from whichever of p/cos or z/sin is better conditioned
        h = np.where(np.abs(c) > 0.5, p / np.where(c == 0, 1, c) - R_N,
                     z / np.where(s == 0, 1, s) - R_N * (1.0 - E2))
        lat = np.arctan2(z, p * (1.0 - E2 * R_N / (R_N + h)))
    return lat[()], lon[()], h[()]


def _ecef_to_geodetic_point(x: float, y: float, z: float) -> tuple:
    """:func:`ecef_to_geodetic` of one point, step by step the same (tested against it)."""
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    theta = math.atan2(z * A_M, p * B_M)
    lat = math.atan2(z + EP2 * B_M * math.sin(theta) ** 3, p - E2 * A_M * math.cos(theta) ** 3)
    h = 0.0
    for _ in range(5):
        s = math.sin(lat)
        R_N = A_M / math.sqrt(1.0 - E2 * s * s)
        c = math.cos(lat)
        h = p / c - R_N if abs(c) > 0.5 else z / (s if s != 0.0 else 1.0) - R_N * (1.0 - E2)
        lat = math.atan2(z, p * (1.0 - E2 * R_N / (R_N + h)))
    return np.float64(lat), np.float64(lon), np.float64(h)


def rot_ecef_to_enu(lat_rad: float, lon_rad: float) -> np.ndarray:
    """Rotation matrix C_e^n with ``v_enu = R @ v_ecef`` at a geodetic latitude/longitude.

    Rows are the east, north and up unit vectors expressed in ECEF.
    """
    sl, cl = math.sin(lat_rad), math.cos(lat_rad)
    so, co = math.sin(lon_rad), math.cos(lon_rad)
    return np.array([[-so, co, 0.0],
                     [-sl * co, -sl * so, cl],
                     [cl * co, cl * so, sl]])


def geodetic_to_enu(lat_rad, lon_rad, h_m, datum_lat_rad: float, datum_lon_rad: float,
                    datum_h_m: float) -> np.ndarray:
    """Geodetic to ENU [m] at a datum (exact, through ECEF); broadcasts, last axis = ENU."""
    r = geodetic_to_ecef(lat_rad, lon_rad, h_m) - geodetic_to_ecef(datum_lat_rad, datum_lon_rad,
                                                                    datum_h_m)
    return r @ rot_ecef_to_enu(datum_lat_rad, datum_lon_rad).T


def enu_to_geodetic(enu_m, datum_lat_rad: float, datum_lon_rad: float, datum_h_m: float):
    """ENU [m] at a datum back to geodetic (rad, rad, m); inverse of :func:`geodetic_to_enu`."""
    enu = np.asarray(enu_m, dtype=float)
    r = enu @ rot_ecef_to_enu(datum_lat_rad, datum_lon_rad) + geodetic_to_ecef(
        datum_lat_rad, datum_lon_rad, datum_h_m)
    return ecef_to_geodetic(r)
@dataclass(frozen=True)
class Datum:
    """Geodetic origin of the simulator's ``map`` frame (ENU tangent plane).

    Parameters
    ----------
    lat_deg, lon_deg : float
        Geodetic latitude [-90, 90] and longitude [-180, 180] [deg].
    alt_m : float
        Ellipsoidal height [m].
    """

    lat_deg: float
    lon_deg: float
    alt_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -90.0 <= self.lat_deg <= 90.0):
            raise ValueError(f"datum lat_deg must be in [-90, 90], got {self.lat_deg}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise ValueError(f"datum lon_deg must be in [-180, 180], got {self.lon_deg}")
        if not (math.isfinite(self.alt_m) and -1000.0 <= self.alt_m <= 100000.0):
            raise ValueError(f"datum alt_m must be in [-1000, 100000], got {self.alt_m}")

    @property
    def lat_rad(self) -> float:
        return math.radians(self.lat_deg)

    @property
    def lon_rad(self) -> float:
        return math.radians(self.lon_deg)

    @cached_property
    def origin_ecef(self) -> np.ndarray:
        return geodetic_to_ecef(self.lat_rad, self.lon_rad, self.alt_m)

    @cached_property
    def R_enu_ecef(self) -> np.ndarray:
        """``v_enu = R @ v_ecef`` at the datum (the map's axes in ECEF are its rows)."""
        return rot_ecef_to_enu(self.lat_rad, self.lon_rad)

    def map_to_ecef(self, p_map_m) -> np.ndarray:
        """A point of the map (ENU tangent plane at the datum) [m] -> ECEF [m]."""
        return self.origin_ecef + self.R_enu_ecef.T @ np.asarray(p_map_m, dtype=float).reshape(3)

    def ecef_to_map(self, r_ecef_m) -> np.ndarray:
        """ECEF [m] -> map (ENU at the datum) [m]."""
        return self.R_enu_ecef @ (np.asarray(r_ecef_m, dtype=float).reshape(3) - self.origin_ecef)


@dataclass(frozen=True)
class GpsEpoch:
    """GPS time of simulated time zero: week number (full, no 1024 roll-over) and time of week."""

    week: int
    tow_s: float

    def __post_init__(self) -> None:
        if not (0 <= int(self.week) <= 9999):
            raise ValueError(f"gps week must be in [0, 9999], got {self.week}")
        if not (math.isfinite(self.tow_s) and 0.0 <= self.tow_s < SECONDS_PER_WEEK):
            raise ValueError(f"gps tow_s must be in [0, 604800), got {self.tow_s}")

    def seconds(self, t_sim_s: float) -> float:
        """Continuous GPS seconds since the GPS epoch (1980-01-06) at simulated time t."""
        return self.week * SECONDS_PER_WEEK + self.tow_s + float(t_sim_s)

    def since(self, week: int, tow_s: float, t_sim_s: float = 0.0) -> float:
        """GPS seconds from (week, tow_s) to simulated time t, without the precision loss of
        differencing two ~1e9 s values (the orbit model needs sub-microsecond times)."""
        return (int(self.week) - int(week)) * SECONDS_PER_WEEK + (self.tow_s - tow_s) + float(t_sim_s)

    def week_tow(self, t_sim_s: float) -> tuple[int, float]:
        """(week, time of week [s]) at simulated time t, with the week roll-over."""
        s = self.seconds(t_sim_s)
        week = int(s // SECONDS_PER_WEEK)
        return week, s - week * SECONDS_PER_WEEK
