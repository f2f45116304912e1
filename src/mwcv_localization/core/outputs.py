"""What the fusion core publishes, as pure functions of its state (no rclpy): the map datum,
the fused output (:class:`~.types.FusionOutput`: pose and twist with covariances in the
frames of ``nav_msgs/Odometry``, the geodetic fix) and the output/status schedule."""
from __future__ import annotations

import math

import numpy as np

from . import earth
from .ins import BG, POS, VEL, NavState
from .rotation import dcm_to_quat, quat_from_rows
from .types import FusionOutput, Mode

from mwcv_msgs_py.units import NS_PER_S as _NS


_POSE_ROWS = np.ix_(np.r_[0:3, 6:9], np.r_[0:3, 6:9])  # position and attitude blocks of P
_I3 = np.eye(3)


class Datum:
    """The map frame: ENU at a geodetic point (rad, rad, m)."""

    def __init__(self, lat: float, lon: float, h: float) -> None:
        self.lla = (lat, lon, h)
        self.C_e_map = earth.rot_ecef_to_enu(lat, lon)
        self.r0_e = earth.geodetic_to_ecef(lat, lon, h)
        self.rows = self.C_e_map.tolist()  # the same as floats (fused_output_floats)
        self.r0 = self.r0_e.tolist()


def _ecef(lat: float, lon: float, h: float) -> np.ndarray:
    """:func:`~.earth.geodetic_to_ecef` of one point on floats (its broadcasting numpy version
    costs ~20 us a call; the same operations in the same order)."""
    s = math.sin(lat)
    R_N = earth.A_M / math.sqrt(1.0 - earth.E2 * s * s)
    c = math.cos(lat)
    return np.array(((R_N + h) * c * math.cos(lon), (R_N + h) * c * math.sin(lon),
                     (R_N * (1.0 - earth.E2) + h) * s))


def fused_output(stamp_ns: int, nav: NavState, P: np.ndarray, datum: Datum, w_raw: np.ndarray,
                 gyro_density: float, dt_imu_s: float, mode: Mode) -> FusionOutput:
    """The fused state: ``base_link`` in map (ENU at the datum), velocity in map and body axes,
    the bias- and Earth-rate-corrected body rate ``omega_nb^b`` (from the raw rate ``w_raw``),
    the 6x6 pose covariance (map x y z, rotation about map X Y Z), the twist covariance
    (body axes: velocity, then gyro bias uncertainty plus the white noise of one IMU sample).
    """
    C_ne = earth.rot_ecef_to_enu(nav.lat_rad, nav.lon_rad).T
    C_nm = datum.C_e_map @ C_ne  # local ENU -> map ENU (nearly identity)
    r_e = _ecef(nav.lat_rad, nav.lon_rad, nav.h_m)
    pos = datum.C_e_map @ (r_e - datum.r0_e)
    C_bm = C_nm @ nav.C_bn
    Rm = np.zeros((6, 6))
    Rm[:3, :3] = C_nm
    Rm[3:, 3:] = C_nm
    pose_cov = Rm @ P[_POSE_ROWS] @ Rm.T
    w_b = w_raw - nav.b_g_radps
    w_in = earth.earth_rate_enu(nav.lat_rad) + earth.transport_rate_enu(nav.lat_rad, nav.h_m,
                                                                        nav.v_enu_mps)
    w_nb = w_b - nav.C_bn.T @ w_in
    twist_cov = np.zeros((6, 6))
    twist_cov[:3, :3] = nav.C_bn.T @ P[VEL, VEL] @ nav.C_bn
    twist_cov[3:, 3:] = P[BG, BG] + np.eye(3) * gyro_density**2 / dt_imu_s
    return FusionOutput(
        stamp_ns=stamp_ns, position_map_m=pos, orientation_map_xyzw=dcm_to_quat(C_bm),
        velocity_map_mps=C_nm @ nav.v_enu_mps, velocity_body_mps=nav.C_bn.T @ nav.v_enu_mps,
        angular_velocity_body_radps=w_nb, pose_covariance=0.5 * (pose_cov + pose_cov.T),
        twist_covariance=twist_cov, lat_deg=math.degrees(nav.lat_rad),
        lon_deg=math.degrees(nav.lon_rad), alt_m=nav.h_m,
        position_covariance_enu_m2=P[POS, POS].copy(), mode=mode)


def fused_output_floats(stamp_ns: int, nav: NavState, P: np.ndarray, datum: Datum,
                        w_raw: np.ndarray, gyro_density: float, dt_imu_s: float,
                        mode: Mode) -> FusionOutput:
    """:func:`fused_output` with its 3-vector and 3x3 arithmetic on Python floats (the 20 Hz
    output path, issue 18: numpy's ~35 calls on 3-vectors were most of its cost); the
    covariances stay numpy products. The same equations; the 3x3 products sum in another order,
    so the results equal :func:`fused_output`'s to rounding (``FusionCore(reference=True)``
    keeps that one: tests/unit/localization/test_fusion_fast.py compares both over a drive)."""
    lat, lon, h = nav.lat_rad, nav.lon_rad, nav.h_m
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    Rn = ((-so, co, 0.0), (-sl * co, -sl * so, cl), (cl * co, cl * so, sl))  # C_e^n (rows E N U)
    M = datum.rows  # C_e^map
    # C_nm = C_e^map (C_e^n)^T: local ENU -> map ENU (nearly identity)
    Cnm = [[M[i][0] * Rn[j][0] + M[i][1] * Rn[j][1] + M[i][2] * Rn[j][2] for j in range(3)]
           for i in range(3)]
    R_N = earth.A_M / math.sqrt(1.0 - earth.E2 * sl * sl)  # as _ecef
    r0 = datum.r0
    d = ((R_N + h) * cl * co - r0[0], (R_N + h) * cl * so - r0[1],
         (R_N * (1.0 - earth.E2) + h) * sl - r0[2])
    pos = [M[i][0] * d[0] + M[i][1] * d[1] + M[i][2] * d[2] for i in range(3)]
    C = nav.C_bn.tolist()
    Cbm = [[Cnm[i][0] * C[0][j] + Cnm[i][1] * C[1][j] + Cnm[i][2] * C[2][j] for j in range(3)]
           for i in range(3)]
    Cn = np.array(Cnm)
    Rm = np.zeros((6, 6))
    Rm[:3, :3] = Cn
    Rm[3:, 3:] = Cn
    pose_cov = Rm @ P[_POSE_ROWS] @ Rm.T
    ve, vn, vu = nav.v_enu_mps.tolist()
    R_M, R_N = earth.radii(lat)  # earth_rate_enu + transport_rate_enu
    we = earth.OMEGA_E_RADPS
    w_in = (-vn / (R_M + h), we * cl + ve / (R_N + h), we * sl + ve * math.tan(lat) / (R_N + h))
    w0, w1, w2 = w_raw.tolist()
    b0, b1, b2 = nav.b_g_radps.tolist()
    w_nb = np.array((w0 - b0 - (C[0][0] * w_in[0] + C[1][0] * w_in[1] + C[2][0] * w_in[2]),
                     w1 - b1 - (C[0][1] * w_in[0] + C[1][1] * w_in[1] + C[2][1] * w_in[2]),
                     w2 - b2 - (C[0][2] * w_in[0] + C[1][2] * w_in[1] + C[2][2] * w_in[2])))
    twist_cov = np.zeros((6, 6))
    twist_cov[:3, :3] = nav.C_bn.T @ P[VEL, VEL] @ nav.C_bn
    twist_cov[3:, 3:] = P[BG, BG] + _I3 * gyro_density**2 / dt_imu_s
    return FusionOutput(
        stamp_ns=stamp_ns, position_map_m=np.array(pos), orientation_map_xyzw=quat_from_rows(Cbm),
        velocity_map_mps=np.array([Cnm[i][0] * ve + Cnm[i][1] * vn + Cnm[i][2] * vu
                                   for i in range(3)]),
        velocity_body_mps=np.array([C[0][i] * ve + C[1][i] * vn + C[2][i] * vu for i in range(3)]),
        angular_velocity_body_radps=w_nb, pose_covariance=0.5 * (pose_cov + pose_cov.T),
        twist_covariance=twist_cov, lat_deg=math.degrees(lat), lon_deg=math.degrees(lon),
        alt_m=h, position_covariance_enu_m2=P[POS, POS].copy(), mode=mode)


def finite_output(o: FusionOutput) -> bool:
    """Every published number finite (never publish NaN, issue 22)."""
    return math.isfinite(float(o.position_map_m.sum()) + float(o.pose_covariance.sum())
                         + float(o.velocity_map_mps.sum()) + sum(o.orientation_map_xyzw))


class Schedule:
    """Outputs at ``output_rate_hz`` and statuses at ``status_rate_hz`` on fixed time grids:
    :meth:`due` says which are due at an IMU stamp."""

    def __init__(self, output_rate_hz: float, status_rate_hz: float) -> None:
        self._out_period_ns = int(round(_NS / output_rate_hz))
        self._status_period_ns = int(round(_NS / status_rate_hz))
        self._next_out_ns: int | None = None
        self._next_status_ns: int | None = None

    def due(self, stamp: int) -> tuple[bool, bool]:
        """(output due, status due) at ``stamp``; each grid advances past ``stamp``."""
        if self._next_out_ns is None:
            self._next_out_ns = (stamp // self._out_period_ns) * self._out_period_ns
            self._next_status_ns = (stamp // self._status_period_ns) * self._status_period_ns
        out = stamp >= self._next_out_ns
        if out:
            self._next_out_ns = (stamp // self._out_period_ns + 1) * self._out_period_ns
        status = stamp >= self._next_status_ns
        if status:
            self._next_status_ns = (stamp // self._status_period_ns + 1) * self._status_period_ns
        return out, status


__all__ = ["Datum", "fused_output", "fused_output_floats", "finite_output", "Schedule"]
