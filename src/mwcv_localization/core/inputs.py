"""The fusion core's input conventions (no rclpy): what a pushed fix, GNSS velocity or
forward speed becomes in the queue, or why it is refused.

Each function returns the queued payload (:mod:`.types`) or a ``(counter key, message)``
refusal that the core counts and warns about (nothing is dropped silently).
"""
from __future__ import annotations

import math

import numpy as np

from . import measurements as meas
from .params import FusionParams
from .types import GnssFix, GnssVelocity, OdometerSpeed

Refusal = tuple[str, str]


def gnss_fix(p: FusionParams, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
             cov_enu_m2=None, status: int = 0, cov_type: int | None = None,
             satellites: int = 0) -> GnssFix | Refusal:
    """A GNSS fix (NavSatFix semantics).

    ``lat_deg``, ``lon_deg``, ``alt_m``: the antenna; altitude above the WGS-84 ellipsoid [m].
    ``cov_enu_m2`` (9,) or (3, 3): ENU position covariance [m^2]; ``None``, all zeros or
    ``cov_type == 0`` (unknown) -> ``fix_default_std_h_m`` / ``fix_default_std_v_m``; each
    axis floored at ``fix_min_std_m`` (:func:`~.measurements.fix_covariance`). ``status`` -1
    (no fix) is refused, as are non-finite or out-of-range positions and covariances.
    """
    if status < 0:
        return "fix_no_fix", "fix with status NO_FIX (-1) dropped"
    vals = (lat_deg, lon_deg, alt_m)
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals) \
            or abs(lat_deg) > 90.0 or abs(lon_deg) > 180.0:
        return "fix_invalid", f"fix with invalid position {vals} dropped"
    cov = meas.fix_covariance(cov_enu_m2, cov_type, p.fix_default_std_h_m,
                              p.fix_default_std_v_m, p.fix_min_std_m)
    if cov is None:
        return "fix_invalid", "fix with a non-finite or negative covariance dropped"
    return GnssFix(int(stamp_ns), float(lat_deg), float(lon_deg), float(alt_m), cov,
                   int(satellites))


def gnss_velocity(p: FusionParams, stamp_ns: int, v_enu_mps, cov_enu_m2=None
                  ) -> GnssVelocity | Refusal:
    """A GNSS velocity over ground in ENU [m/s] (``/gps/vel``, linear part).

    Per-axis variance ``cov[i, i]``: > 0 used (floored at ``vel_min_std_mps``), 0 unknown ->
    ``vel_default_std_mps``, < 0 the axis is not measured (e.g. vertical from a speed +
    bearing receiver). Refused: NaN on a measured axis, or no measured axis.
    """
    v = np.asarray(v_enu_mps, dtype=float).reshape(3)
    if cov_enu_m2 is None:
        var = np.zeros(3)
    else:
        c = np.asarray(cov_enu_m2, dtype=float)
        var = np.diag(c.reshape(3, 3)) if c.size == 9 else c.reshape(-1)[:3]
    axes = np.flatnonzero(~(var < 0))
    if len(axes) == 0 or not np.all(np.isfinite(v[axes])) or not np.all(np.isfinite(var)):
        return "vel_invalid", "GNSS velocity with NaN or no measured axis dropped"
    d, lo = p.vel_default_std_mps, p.vel_min_std_mps
    vv = np.where(var[axes] == 0.0, d * d, np.maximum(var[axes], lo * lo))
    return GnssVelocity(int(stamp_ns), v, axes, vv)


def forward_speed(p: FusionParams, stamp_ns: int, speed_mps: float, var_mps2: float = 0.0
                  ) -> OdometerSpeed | Refusal:
    """A forward speed [m/s] of ``odom_point_m`` along ``base_link`` x (signed); variance 0 =
    unknown -> ``odom_std_mps``, and floored at it. Refused: NaN, negative variance."""
    v, var = float(speed_mps), float(var_mps2)
    if not (math.isfinite(v) and math.isfinite(var) and var >= 0.0):
        return "odom_invalid", f"forward speed {v} (variance {var}) dropped"
    return OdometerSpeed(int(stamp_ns), v, max(var, p.odom_std_mps**2))


__all__ = ["gnss_fix", "gnss_velocity", "forward_speed"]
