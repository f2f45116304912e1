"""Sensor outputs -> ROS messages, for rclpy (the plant node) and rosbags (the offline tools).

Every builder takes a type resolver ``T(name) -> message class`` (:func:`rclpy_types` or
:func:`bag_types`) and fills every field explicitly, so the node and the bags written without
DDS carry byte-for-byte the same content.

Conventions (contract / REP-145 / NavSatFix):

* ``imu/data``: angular velocity [rad/s] and specific force incl. gravity [m/s^2] in
  ``imu_link`` (= FLU ``base_link``); no orientation (``orientation_covariance[0] = -1``);
  the covariances are the per-sample white-noise variances (biases not included).
* ``compass/heading`` (HeadingReference): ENU yaw [rad], ``yaw_rate_radps = 0`` (none).
* ``gps/fix``: degrees, ellipsoidal altitude, ENU covariance [m^2] from the geometry,
  ``COVARIANCE_TYPE_KNOWN``, status ``STATUS_FIX`` (0) service GPS. Without a solution (fewer
  than 4 satellites, PDOP above the limit): published anyway with ``STATUS_NO_FIX`` (-1),
  latitude/longitude/altitude 0, zero covariance and ``COVARIANCE_TYPE_UNKNOWN``, NaN-free,
  so the outage is visible in the stream.
* ``gps/vel``: ENU linear velocity [m/s], covariance in the linear block; the angular block
  is marked not measured (-1 on its diagonal). Not published without a solution.
* ``gnss/raw``: one GnssMeasurement per tracked satellite, sorted by PRN (empty in an outage).
"""
from __future__ import annotations

import importlib
from functools import lru_cache
from typing import Any, Callable

import numpy as np

from mwcv_msgs_py import contract as C

from .core.gnss import GnssEpochOutput
from .core.imu import ImuSample

Types = Callable[[str], Any]
from mwcv_msgs_py.units import NS_PER_S as _NS
STATUS_NO_FIX, STATUS_FIX = -1, 0
SERVICE_GPS = 1
COV_UNKNOWN, COV_KNOWN = 0, 3


@lru_cache(maxsize=None)
def rclpy_types(name: str):
    """'pkg/msg/Name' -> the rclpy message class."""
    pkg, _, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), cls)


@lru_cache(maxsize=None)
def bag_types(name: str):
    """'pkg/msg/Name' -> the rosbags message class of :func:`mwcv_msgs_py.bag.typestore`."""
    from mwcv_msgs_py.bag import typestore
    return typestore().types[name]


def header(T: Types, stamp_ns: int, frame_id: str):
    t = int(stamp_ns)
    return T("std_msgs/msg/Header")(stamp=T("builtin_interfaces/msg/Time")(sec=t // _NS, nanosec=t % _NS),
                                    frame_id=frame_id)


def _vec3(T: Types, v):
    return T("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def _quat(T: Types, yaw_rad: float):
    return T("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=float(np.sin(0.5 * yaw_rad)),
                                             w=float(np.cos(0.5 * yaw_rad)))


def imu_msg(T: Types, stamp_ns: int, s: ImuSample):
    ocov = np.zeros(9)
    ocov[0] = -1.0
    gcov = np.diag([s.gyro_noise_sigma_radps ** 2] * 3).reshape(9)
    acov = np.diag([s.accel_noise_sigma_mps2 ** 2] * 3).reshape(9)
    return T("sensor_msgs/msg/Imu")(
        header=header(T, stamp_ns, C.IMU.frame_id),
        orientation=T("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=ocov,
        angular_velocity=_vec3(T, s.angular_velocity_radps), angular_velocity_covariance=gcov,
        linear_acceleration=_vec3(T, s.specific_force_mps2), linear_acceleration_covariance=acov)


def compass_msg(T: Types, stamp_ns: int, yaw_rad: float):
    return T("mwcv_msgs/msg/HeadingReference")(header=header(T, stamp_ns, C.COMPASS.frame_id),
                                               heading_rad=float(yaw_rad), yaw_rate_radps=0.0)


def fix_msg(T: Types, stamp_ns: int, ep: GnssEpochOutput):
    status = T("sensor_msgs/msg/NavSatStatus")
    if ep.fix is None:
        st, lat, lon, alt = STATUS_NO_FIX, 0.0, 0.0, 0.0
        cov, ctype = np.zeros(9), COV_UNKNOWN
    else:
        st = STATUS_FIX
        lat, lon, alt = ep.fix.lla
        cov, ctype = np.asarray(ep.fix.cov_enu_m2, dtype=float).reshape(9).copy(), COV_KNOWN
    return T("sensor_msgs/msg/NavSatFix")(
        header=header(T, stamp_ns, C.GPS_FIX.frame_id),
        status=status(status=st, service=SERVICE_GPS),
        latitude=float(lat), longitude=float(lon), altitude=float(alt),
        position_covariance=cov, position_covariance_type=ctype)


def vel_msg(T: Types, stamp_ns: int, ep: GnssEpochOutput):
    """TwistWithCovarianceStamped of the receiver velocity, or None without a solution."""
    if ep.velocity is None:
        return None
    cov = np.zeros((6, 6))
    cov[:3, :3] = ep.velocity.cov_enu_m2ps2
    cov[[3, 4, 5], [3, 4, 5]] = -1.0
    tw = T("geometry_msgs/msg/Twist")(linear=_vec3(T, ep.velocity.v_enu_mps), angular=_vec3(T, (0.0, 0.0, 0.0)))
    return T("geometry_msgs/msg/TwistWithCovarianceStamped")(
        header=header(T, stamp_ns, C.GPS_VEL.frame_id),
        twist=T("geometry_msgs/msg/TwistWithCovariance")(twist=tw, covariance=cov.reshape(36)))


def raw_msg(T: Types, stamp_ns: int, ep: GnssEpochOutput):
    M = T("mwcv_msgs/msg/GnssMeasurement")
    meas = [M(system=0, svid=int(o.prn), pseudorange_m=o.pseudorange_m,
              pseudorange_sigma_m=o.pseudorange_sigma_m, pseudorange_rate_mps=o.pseudorange_rate_mps,
              pseudorange_rate_sigma_mps=o.pseudorange_rate_sigma_mps, cn0_dbhz=o.cn0_dbhz,
              sat_position_ecef_m=np.asarray(o.sat_position_ecef_m, dtype=float),
              sat_velocity_ecef_mps=np.asarray(o.sat_velocity_ecef_mps, dtype=float),
              sat_clock_bias_s=o.sat_clock_bias_s, sat_clock_drift_sps=o.sat_clock_drift_sps,
              iono_delay_m=o.iono_delay_m, tropo_delay_m=o.tropo_delay_m) for o in ep.observations]
    return T("mwcv_msgs/msg/GnssRawEpoch")(header=header(T, stamp_ns, C.GNSS_RAW.frame_id),
                                           gps_week=int(ep.gps_week), gps_tow_s=float(ep.gps_tow_s),
                                           measurements=meas)


def odom_msg(T: Types, stamp_ns: int, x_m: float, y_m: float, yaw_rad: float, speed_mps: float,
             yaw_rate_radps: float):
    """Ground truth as the plant node publishes it (pose in map, twist in base_link)."""
    pose = T("geometry_msgs/msg/Pose")(position=T("geometry_msgs/msg/Point")(x=float(x_m), y=float(y_m), z=0.0),
                                       orientation=_quat(T, yaw_rad))
    tw = T("geometry_msgs/msg/Twist")(linear=_vec3(T, (speed_mps, 0.0, 0.0)),
                                      angular=_vec3(T, (0.0, 0.0, yaw_rate_radps)))
    return T("nav_msgs/msg/Odometry")(
        header=header(T, stamp_ns, C.GROUND_TRUTH.frame_id), child_frame_id=C.FRAME_BASE,
        pose=T("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=np.zeros(36)),
        twist=T("geometry_msgs/msg/TwistWithCovariance")(twist=tw, covariance=np.zeros(36)))


def wheel_cmd_msg(T: Types, stamp_ns: int, u, status: int = 0, controller: str = "excitation"):
    return T("mwcv_msgs/msg/WheelCommands")(header=header(T, stamp_ns, C.WHEEL_CMD.frame_id),
                                            r1=float(u[0]), r2=float(u[1]), l1=float(u[2]), l2=float(u[3]),
                                            status=int(status), controller=controller)


def sensor_messages(T: Types, stamp_ns: int, kind: str, data) -> list[tuple[str, Any]]:
    """(contract topic name, message) pairs for one :meth:`SensorSuite.step` output."""
    if kind == "imu":
        return [(C.IMU.name, imu_msg(T, stamp_ns, data))]
    if kind == "compass":
        return [(C.COMPASS.name, compass_msg(T, stamp_ns, data.yaw_rad))]
    if kind == "gnss":
        out = [(C.GNSS_RAW.name, raw_msg(T, stamp_ns, data)), (C.GPS_FIX.name, fix_msg(T, stamp_ns, data))]
        v = vel_msg(T, stamp_ns, data)
        if v is not None:
            out.append((C.GPS_VEL.name, v))
        return out
    raise ValueError(f"unknown sensor output kind {kind!r}")
