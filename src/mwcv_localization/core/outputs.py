"""What the fusion core publishes, as pure functions of its state (no rclpy): the map datum,
the fused output (:class:`~.types.FusionOutput`: pose and twist with covariances in the
frames of ``nav_msgs/Odometry``, the geodetic fix) and the output/status schedule."""
from __future__ import annotations

import math

import numpy as np

from . import earth
from .ins import BG, POS, VEL, NavState
from .jit import kernel
from .earth import radii
from .rotation import dcm_to_quat, quat_from_rows
from .types import FusionOutput, Mode

from mwcv_msgs_py.units import NS_PER_S as _NS


_POSE_ROWS = np.ix_(np.r_[0:3, 6:9], np.r_[0:3, 6:9])  # position and attitude blocks of P
_I3 = np.eye(3)
_add = np.add.reduce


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
                        mode: Mode, kernel_fn=None) -> FusionOutput:
    """:func:`fused_output` with its 3-vector and 3x3 arithmetic on floats (the 20 Hz output
    path, issue 18: numpy's ~35 calls on 3-vectors were most of its cost): one call of the
    kernel :func:`output_arrays` (``kernel_fn``: its compiled version, :mod:`.jit`; default the
    Python one). The same equations; the 3x3 products sum in another order, so the results
    equal :func:`fused_output`'s to rounding (``FusionCore(reference=True)`` keeps that one:
    tests/unit/localization/test_fusion_fast.py compares both over a drive)."""
    fn = output_arrays if kernel_fn is None else kernel_fn
    C = nav.C_bn
    if not C.flags.c_contiguous:  # one array layout for the compiled kernel
        C = np.ascontiguousarray(C)
    if not P.flags.c_contiguous:
        P = np.ascontiguousarray(P)
    ve, vn, vu = nav.v_enu_mps.tolist()
    b0, b1, b2 = nav.b_g_radps.tolist()
    w0, w1, w2 = w_raw.tolist()
    lat, lon, h = float(nav.lat_rad), float(nav.lon_rad), float(nav.h_m)
    pos, quat, v_map, v_body, w_nb, pose_cov, twist_cov, pos_cov = fn(
        lat, lon, h, ve, vn, vu, C, b0, b1, b2, w0, w1, w2, P, datum.C_e_map, datum.r0_e,
        gyro_density**2 / dt_imu_s)
    return FusionOutput(
        stamp_ns=stamp_ns, position_map_m=pos, orientation_map_xyzw=quat,
        velocity_map_mps=v_map, velocity_body_mps=v_body, angular_velocity_body_radps=w_nb,
        pose_covariance=pose_cov, twist_covariance=twist_cov, lat_deg=math.degrees(lat),
        lon_deg=math.degrees(lon), alt_m=h, position_covariance_enu_m2=pos_cov, mode=mode)


@kernel(calls=(quat_from_rows, radii))
def output_arrays(lat: float, lon: float, h: float, ve: float, vn: float, vu: float,
                  C: np.ndarray, b0: float, b1: float, b2: float, w0: float, w1: float,
                  w2: float, P: np.ndarray, M: np.ndarray, r0: np.ndarray, q_gyro: float
                  ) -> tuple:
    """The arithmetic of :func:`fused_output_floats`, a kernel (:mod:`.jit`; issue 18, fifth
    pass: compiled in ``mwcv fuse``): the state as floats (``C``: ``C_b^n``; ``b``: the gyro
    bias; ``w``: the raw rate), ``P`` the error covariance, ``M``/``r0`` the datum's
    ``C_e^map`` and ECEF origin, ``q_gyro`` the white gyro variance of one sample
    (``density^2 / dt``). Returns ``(position, quaternion xyzw, velocity map, velocity body,
    omega_nb^b, pose covariance, twist covariance, position covariance ENU)`` as
    :func:`fused_output` defines them."""
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    # C_e^n, rows E N U
    n00, n01, n02 = -so, co, 0.0
    n10, n11, n12 = -sl * co, -sl * so, cl
    n20, n21, n22 = cl * co, cl * so, sl
    # C_nm = C_e^map (C_e^n)^T: local ENU -> map ENU (nearly identity)
    a00 = M[0, 0] * n00 + M[0, 1] * n01 + M[0, 2] * n02
    a01 = M[0, 0] * n10 + M[0, 1] * n11 + M[0, 2] * n12
    a02 = M[0, 0] * n20 + M[0, 1] * n21 + M[0, 2] * n22
    a10 = M[1, 0] * n00 + M[1, 1] * n01 + M[1, 2] * n02
    a11 = M[1, 0] * n10 + M[1, 1] * n11 + M[1, 2] * n12
    a12 = M[1, 0] * n20 + M[1, 1] * n21 + M[1, 2] * n22
    a20 = M[2, 0] * n00 + M[2, 1] * n01 + M[2, 2] * n02
    a21 = M[2, 0] * n10 + M[2, 1] * n11 + M[2, 2] * n12
    a22 = M[2, 0] * n20 + M[2, 1] * n21 + M[2, 2] * n22
    R_N = earth.A_M / math.sqrt(1.0 - earth.E2 * sl * sl)  # as _ecef
    d0 = (R_N + h) * cl * co - r0[0]
    d1 = (R_N + h) * cl * so - r0[1]
    d2 = (R_N * (1.0 - earth.E2) + h) * sl - r0[2]
    pos = np.array((M[0, 0] * d0 + M[0, 1] * d1 + M[0, 2] * d2,
                    M[1, 0] * d0 + M[1, 1] * d1 + M[1, 2] * d2,
                    M[2, 0] * d0 + M[2, 1] * d1 + M[2, 2] * d2))
    # C_bm = C_nm C_b^n
    rows = ((a00 * C[0, 0] + a01 * C[1, 0] + a02 * C[2, 0],
             a00 * C[0, 1] + a01 * C[1, 1] + a02 * C[2, 1],
             a00 * C[0, 2] + a01 * C[1, 2] + a02 * C[2, 2]),
            (a10 * C[0, 0] + a11 * C[1, 0] + a12 * C[2, 0],
             a10 * C[0, 1] + a11 * C[1, 1] + a12 * C[2, 1],
             a10 * C[0, 2] + a11 * C[1, 2] + a12 * C[2, 2]),
            (a20 * C[0, 0] + a21 * C[1, 0] + a22 * C[2, 0],
             a20 * C[0, 1] + a21 * C[1, 1] + a22 * C[2, 1],
             a20 * C[0, 2] + a21 * C[1, 2] + a22 * C[2, 2]))
    quat = quat_from_rows(rows)
    Cn = np.array(((a00, a01, a02), (a10, a11, a12), (a20, a21, a22)))
    Rm = np.zeros((6, 6))
    Rm[:3, :3] = Cn
    Rm[3:, 3:] = Cn
    Pp = np.empty((6, 6))  # the position and attitude blocks of P
    Pp[:3, :3] = P[0:3, 0:3]
    Pp[:3, 3:] = P[0:3, 6:9]
    Pp[3:, :3] = P[6:9, 0:3]
    Pp[3:, 3:] = P[6:9, 6:9]
    pose_cov = np.dot(np.dot(Rm, Pp), Rm.T)
    R_M, R_N = radii(lat)  # earth_rate_enu + transport_rate_enu
    we = earth.OMEGA_E_RADPS
    i0, i1, i2 = -vn / (R_M + h), we * cl + ve / (R_N + h), we * sl + ve * math.tan(lat) / (R_N + h)
    w_nb = np.array((w0 - b0 - (C[0, 0] * i0 + C[1, 0] * i1 + C[2, 0] * i2),
                     w1 - b1 - (C[0, 1] * i0 + C[1, 1] * i1 + C[2, 1] * i2),
                     w2 - b2 - (C[0, 2] * i0 + C[1, 2] * i1 + C[2, 2] * i2)))
    v_map = np.array((a00 * ve + a01 * vn + a02 * vu, a10 * ve + a11 * vn + a12 * vu,
                      a20 * ve + a21 * vn + a22 * vu))
    v_body = np.array((C[0, 0] * ve + C[1, 0] * vn + C[2, 0] * vu,
                       C[0, 1] * ve + C[1, 1] * vn + C[2, 1] * vu,
                       C[0, 2] * ve + C[1, 2] * vn + C[2, 2] * vu))
    twist_cov = np.zeros((6, 6))
    Pv = np.ascontiguousarray(P[3:6, 3:6])
    twist_cov[:3, :3] = np.dot(np.dot(C.T, Pv), C)
    Q = np.zeros((3, 3))
    Q[0, 0] = Q[1, 1] = Q[2, 2] = q_gyro
    twist_cov[3:, 3:] = P[12:15, 12:15] + Q
    return (pos, quat, v_map, v_body, w_nb, 0.5 * (pose_cov + pose_cov.T), twist_cov,
            P[0:3, 0:3].copy())


def finite_output(o: FusionOutput) -> bool:
    """Every published number finite (never publish NaN, issue 22)."""
    # ndarray.sum's own reduction called directly (its Python wrapper cost more than the sums)
    return math.isfinite(float(_add(o.position_map_m) + _add(o.pose_covariance.ravel())
                               + _add(o.velocity_map_mps)) + sum(o.orientation_map_xyzw))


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


__all__ = ["Datum", "fused_output", "fused_output_floats", "output_arrays", "finite_output",
           "Schedule"]
