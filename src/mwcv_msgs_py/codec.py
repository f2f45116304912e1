"""The message codec of the contract topics: builders (plain values -> message) and readers
(message -> plain values), one definition each, for rclpy and rosbags alike.

Used by the plant node and the offline simulator (``mwcv_sim.plant_node``, ``mwcv_sim.msgs``),
the importers, the fusion node and ``mwcv fuse`` (``mwcv_localization.msgconv``), the bag player
and :mod:`mwcv_msgs_py.conv` (issue 19: before, header, Imu, NavSatFix, the velocity and raw-epoch
builders stood twice and ``/vehicle/speed`` three times).

Pure Python (no rclpy import; checked by the ``pure-cores`` import-linter contract): every
builder takes a *types handle* ``T(name) -> message class`` first, :func:`rclpy_types` (the node
wrappers: rclpy classes, imported on first use) or :func:`bag_types` (the offline tools:
rosbags' classes of :func:`mwcv_msgs_py.bag.typestore`), then the stamp [ns], the frame id (the
callers pass the contract's, ``mwcv_msgs_py.contract``), then the values in SI units. Every
field is filled explicitly, so a node and a bag written without DDS carry the same bytes
(tests/unit/msgs_py/test_codec.py serialises both with rosbags' CDR). The readers use attribute
access only, so they read rclpy messages and rosbags' decoded objects alike.

Covariance conventions (sensor_msgs / REP-145, as every publisher here writes them):

* ``COV_NOT_PROVIDED`` (-1) in element 0 of a 3x3 covariance: the quantity is not provided
  (an Imu without orientation; an Imu of unknown noise: its gyro/accel covariance).
* On a diagonal element: that axis is not measured (``gps/vel``'s angular block, every axis of
  ``vehicle/speed`` but linear.x). A variance of 0 means *unknown* (the reader's prior applies).
* NavSatFix: ENU covariance [m^2] with ``position_covariance_type`` (``COV_TYPE_*``); without a
  solution status ``STATUS_NO_FIX``, latitude/longitude/altitude 0, zero covariance of type
  ``COV_TYPE_UNKNOWN`` (NaN-free, so an outage stays visible in the stream).
"""
from __future__ import annotations

import importlib
import math
from functools import lru_cache
from typing import Any, Callable

import numpy as np

from .units import NS_PER_S, stamp_to_ns

#: ``T(name) -> message class`` for ``pkg/msg/Name``: :func:`rclpy_types` or :func:`bag_types`.
Types = Callable[[str], Any]

# sensor_msgs/NavSatStatus and NavSatFix constants
STATUS_NO_FIX, STATUS_FIX, STATUS_SBAS_FIX, STATUS_GBAS_FIX = -1, 0, 1, 2
SERVICE_GPS, SERVICE_GLONASS, SERVICE_COMPASS, SERVICE_GALILEO = 1, 2, 4, 8
COV_TYPE_UNKNOWN, COV_TYPE_APPROXIMATED, COV_TYPE_DIAGONAL_KNOWN, COV_TYPE_KNOWN = 0, 1, 2, 3
#: element 0 (or a diagonal element) of a covariance: not provided / that axis not measured
COV_NOT_PROVIDED = -1.0


@lru_cache(maxsize=None)
def rclpy_types(name: str):
    """'pkg/msg/Name' -> the rclpy message class (imported on first use, so this module stays
    importable without a ROS installation)."""
    pkg, _, cls = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), cls)


@lru_cache(maxsize=None)
def bag_types(name: str):
    """'pkg/msg/Name' -> the rosbags message class of :func:`mwcv_msgs_py.bag.typestore`."""
    from .bag import typestore
    return typestore().types[name]


# ----------------------------------------------------------------------------- pure helpers
def stamp_ns(header) -> int:
    """``std_msgs/Header`` -> its stamp in integer nanoseconds."""
    return stamp_to_ns(header.stamp)


def yaw_to_quaternion_xyzw(yaw_rad: float, roll_rad: float = 0.0,
                           pitch_rad: float = 0.0) -> tuple[float, float, float, float]:
    """ZYX (yaw-pitch-roll) Euler angles to a unit quaternion (x, y, z, w). Yaw only (the
    default) gives exactly ``(0, 0, sin(yaw/2), cos(yaw/2))``, with +0.0 in x and y."""
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    if roll_rad == 0.0 and pitch_rad == 0.0:
        return 0.0, 0.0, sy, cy
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def _cov3(var) -> np.ndarray:
    """Per-axis variances (scalar or 3) -> a flat 3x3 diagonal; None -> not provided."""
    c = np.zeros(9)
    if var is None:
        c[0] = COV_NOT_PROVIDED
    else:
        c[[0, 4, 8]] = var
    return c


# ----------------------------------------------------------------------------- builders
def stamp(T: Types, t_ns: int):
    """``builtin_interfaces/Time`` of integer nanoseconds (floor division: negative stamps keep
    ``0 <= nanosec < 1e9``)."""
    t = int(t_ns)
    return T("builtin_interfaces/msg/Time")(sec=t // NS_PER_S, nanosec=t % NS_PER_S)


def header(T: Types, t_ns: int, frame_id: str):
    return T("std_msgs/msg/Header")(stamp=stamp(T, t_ns), frame_id=frame_id)


def vector3(T: Types, v):
    return T("geometry_msgs/msg/Vector3")(x=float(v[0]), y=float(v[1]), z=float(v[2]))


def quaternion(T: Types, q_xyzw):
    return T("geometry_msgs/msg/Quaternion")(x=float(q_xyzw[0]), y=float(q_xyzw[1]),
                                             z=float(q_xyzw[2]), w=float(q_xyzw[3]))


def clock_msg(T: Types, t_ns: int):
    """``rosgraph_msgs/Clock``."""
    return T("rosgraph_msgs/msg/Clock")(clock=stamp(T, t_ns))


def imu_msg(T: Types, t_ns: int, frame_id: str, omega_radps, accel_mps2, gyro_var=None,
            accel_var=None):
    """``sensor_msgs/Imu`` (``imu/data``): angular velocity [rad/s] and specific force incl.
    gravity [m/s^2]; no orientation (identity with ``orientation_covariance[0] = -1``).

    ``gyro_var``/``accel_var``: per-axis white-noise variances (scalar or 3) on the diagonal, or
    None for "not provided" (covariance[0] = -1, REP-145)."""
    return T("sensor_msgs/msg/Imu")(
        header=header(T, t_ns, frame_id), orientation=quaternion(T, (0.0, 0.0, 0.0, 1.0)),
        orientation_covariance=_cov3(None), angular_velocity=vector3(T, omega_radps),
        angular_velocity_covariance=_cov3(gyro_var), linear_acceleration=vector3(T, accel_mps2),
        linear_acceleration_covariance=_cov3(accel_var))


def navsatfix_msg(T: Types, t_ns: int, frame_id: str, lat_deg: float, lon_deg: float,
                  alt_m: float, cov_enu_m2=None, cov_type: int = COV_TYPE_UNKNOWN,
                  status: int = STATUS_FIX, service: int = SERVICE_GPS):
    """``sensor_msgs/NavSatFix``: degrees, ellipsoidal altitude [m]; ``cov_enu_m2`` (3x3, ENU
    m^2) of ``cov_type``, or None: zeros (give ``COV_TYPE_UNKNOWN`` with it)."""
    c = np.zeros(9) if cov_enu_m2 is None else np.array(cov_enu_m2, dtype=float).reshape(9)
    return T("sensor_msgs/msg/NavSatFix")(
        header=header(T, t_ns, frame_id),
        status=T("sensor_msgs/msg/NavSatStatus")(status=int(status), service=int(service)),
        latitude=float(lat_deg), longitude=float(lon_deg), altitude=float(alt_m),
        position_covariance=c, position_covariance_type=int(cov_type))


def no_fix_msg(T: Types, t_ns: int, frame_id: str, service: int = SERVICE_GPS):
    """The NavSatFix of an epoch without a solution (see the module's conventions)."""
    return navsatfix_msg(T, t_ns, frame_id, 0.0, 0.0, 0.0, None, COV_TYPE_UNKNOWN, STATUS_NO_FIX,
                         service)


def _twist_cov_stamped(T: Types, t_ns: int, frame_id: str, linear, cov6: np.ndarray):
    tw = T("geometry_msgs/msg/Twist")(linear=vector3(T, linear), angular=vector3(T, (0.0, 0.0, 0.0)))
    return T("geometry_msgs/msg/TwistWithCovarianceStamped")(
        header=header(T, t_ns, frame_id),
        twist=T("geometry_msgs/msg/TwistWithCovariance")(twist=tw, covariance=cov6.reshape(36)))


def velocity_msg(T: Types, t_ns: int, frame_id: str, v_enu_mps, cov_enu):
    """``geometry_msgs/TwistWithCovarianceStamped`` of an ENU velocity (``gps/vel``), linear part.

    ``cov_enu``: a 3x3 covariance [m^2/s^2], or per-axis variances (scalar or 3) on the
    diagonal (0 = unknown, < 0 = axis not measured). The angular block is marked not measured
    (-1 on its diagonal)."""
    cov = np.zeros((6, 6))
    c = np.asarray(cov_enu, dtype=float)
    if c.ndim == 2:
        cov[:3, :3] = c
    else:
        cov[[0, 1, 2], [0, 1, 2]] = c
    cov[[3, 4, 5], [3, 4, 5]] = COV_NOT_PROVIDED
    return _twist_cov_stamped(T, t_ns, frame_id, v_enu_mps, cov)


def speed_msg(T: Types, t_ns: int, frame_id: str, speed_mps: float, var: float = 0.0):
    """``geometry_msgs/TwistWithCovarianceStamped`` of a forward speed (``vehicle/speed``, in
    base_link): linear.x [m/s] with variance ``var`` (0 = unknown); every other axis is marked
    not measured (-1 on its diagonal), as on ``gps/vel``."""
    cov = np.zeros((6, 6))
    cov[range(6), range(6)] = COV_NOT_PROVIDED
    cov[0, 0] = var
    return _twist_cov_stamped(T, t_ns, frame_id, (speed_mps, 0.0, 0.0), cov)


def heading_msg(T: Types, t_ns: int, frame_id: str, heading_rad: float, yaw_rate_radps: float = 0.0):
    """``mwcv_msgs/HeadingReference`` (``compass/heading``, ``heading_ref``): ENU yaw [rad] in the
    header frame, and a yaw rate [rad/s] (0 = none)."""
    return T("mwcv_msgs/msg/HeadingReference")(header=header(T, t_ns, frame_id),
                                               heading_rad=float(heading_rad),
                                               yaw_rate_radps=float(yaw_rate_radps))


#: The fields of one ``mwcv_msgs/GnssMeasurement`` in the .msg's order: a measurement is passed
#: to :func:`raw_epoch_msg` and returned by :func:`raw_epoch_from_msg` as a tuple in this order
#: (the simulator's ``GnssObservation`` and the estimator's ``RawMeasurement`` map onto it).
GNSS_MEASUREMENT_FIELDS = ("system", "svid", "pseudorange_m", "pseudorange_sigma_m", "pseudorange_rate_mps",
                           "pseudorange_rate_sigma_mps", "cn0_dbhz", "sat_position_ecef_m",
                           "sat_velocity_ecef_mps", "sat_clock_bias_s", "sat_clock_drift_sps", "iono_delay_m",
                           "tropo_delay_m")
_INT_FIELDS = ("system", "svid")
_VECTOR_FIELDS = ("sat_position_ecef_m", "sat_velocity_ecef_mps")


def _gnss_field(name: str, v):
    if name in _INT_FIELDS:
        return int(v)
    return np.array(v, dtype=float) if name in _VECTOR_FIELDS else float(v)


def raw_epoch_msg(T: Types, t_ns: int, frame_id: str, gps_week: int, gps_tow_s: float, measurements):
    """``mwcv_msgs/GnssRawEpoch`` (``gnss/raw``): one GnssMeasurement per satellite (a tuple in
    :data:`GNSS_MEASUREMENT_FIELDS` order), in the order given (the simulator sorts by PRN);
    stamp = receive time."""
    M = T("mwcv_msgs/msg/GnssMeasurement")
    meas = [M(**{f: _gnss_field(f, v) for f, v in zip(GNSS_MEASUREMENT_FIELDS, m, strict=True)})
            for m in measurements]
    return T("mwcv_msgs/msg/GnssRawEpoch")(header=header(T, t_ns, frame_id), gps_week=int(gps_week),
                                           gps_tow_s=float(gps_tow_s), measurements=meas)


def odometry_msg(T: Types, t_ns: int, frame_id: str, child_frame_id: str, position_m, q_xyzw,
                 velocity_mps, angular_velocity_radps, pose_cov=None, twist_cov=None):
    """``nav_msgs/Odometry``: pose of ``child_frame_id`` in ``frame_id``, twist in
    ``child_frame_id``; covariances 6x6 (None: zeros, i.e. unknown)."""
    pose = T("geometry_msgs/msg/Pose")(
        position=T("geometry_msgs/msg/Point")(x=float(position_m[0]), y=float(position_m[1]),
                                             z=float(position_m[2])),
        orientation=quaternion(T, q_xyzw))
    tw = T("geometry_msgs/msg/Twist")(linear=vector3(T, velocity_mps),
                                      angular=vector3(T, angular_velocity_radps))
    pc = np.zeros(36) if pose_cov is None else np.array(pose_cov, dtype=float).reshape(36)
    tc = np.zeros(36) if twist_cov is None else np.array(twist_cov, dtype=float).reshape(36)
    return T("nav_msgs/msg/Odometry")(
        header=header(T, t_ns, frame_id), child_frame_id=child_frame_id,
        pose=T("geometry_msgs/msg/PoseWithCovariance")(pose=pose, covariance=pc),
        twist=T("geometry_msgs/msg/TwistWithCovariance")(twist=tw, covariance=tc))


def wheel_cmd_msg(T: Types, t_ns: int, frame_id: str, u, status: int = 0, controller: str = ""):
    """``mwcv_msgs/WheelCommands``: ``u`` in the wheel order of ``contract.WHEELS`` (r1 r2 l1 l2)."""
    return T("mwcv_msgs/msg/WheelCommands")(header=header(T, t_ns, frame_id), r1=float(u[0]),
                                            r2=float(u[1]), l1=float(u[2]), l2=float(u[3]),
                                            status=int(status), controller=controller)


# ----------------------------------------------------------------------------- readers
def imu_from_msg(msg) -> tuple[int, np.ndarray, np.ndarray]:
    """sensor_msgs/Imu -> (stamp_ns, angular velocity [rad/s], specific force [m/s^2])."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    return stamp_ns(msg.header), np.array([w.x, w.y, w.z]), np.array([a.x, a.y, a.z])


def fix_from_msg(msg) -> dict:
    """sensor_msgs/NavSatFix -> dict(stamp_ns, lat_deg, lon_deg, alt_m, cov_enu_m2 (3x3),
    cov_type, status) (the keyword arguments of the fusion's ``push_fix``)."""
    return dict(stamp_ns=stamp_ns(msg.header), lat_deg=float(msg.latitude),
                lon_deg=float(msg.longitude), alt_m=float(msg.altitude),
                cov_enu_m2=np.asarray(msg.position_covariance, dtype=float).reshape(3, 3),
                cov_type=int(msg.position_covariance_type), status=int(msg.status.status))


def vel_from_msg(msg) -> tuple[int, np.ndarray, np.ndarray]:
    """geometry_msgs/TwistWithCovarianceStamped (ENU) -> (stamp_ns, v [m/s], 3x3 covariance);
    a negative variance marks an axis that is not measured, zero an unknown variance."""
    lin = msg.twist.twist.linear
    cov = np.asarray(msg.twist.covariance, dtype=float).reshape(6, 6)[:3, :3]
    return stamp_ns(msg.header), np.array([lin.x, lin.y, lin.z]), cov


def speed_from_msg(msg) -> tuple[int, float, float]:
    """``vehicle/speed`` -> (stamp_ns, forward speed linear.x [m/s], its variance; 0 = unknown).
    The other axes are not read."""
    return (stamp_ns(msg.header), float(msg.twist.twist.linear.x),
            float(msg.twist.covariance[0]))


def heading_from_msg(msg) -> tuple[int, float, float]:
    """HeadingReference -> (stamp_ns, heading [rad], yaw rate [rad/s])."""
    return stamp_ns(msg.header), float(msg.heading_rad), float(msg.yaw_rate_radps)


def raw_epoch_from_msg(msg) -> tuple[int, int, float, list[tuple]]:
    """GnssRawEpoch -> (stamp_ns, gps_week, gps_tow_s, measurements as tuples in
    :data:`GNSS_MEASUREMENT_FIELDS` order)."""
    ms = [tuple(_gnss_field(f, getattr(m, f)) for f in GNSS_MEASUREMENT_FIELDS) for m in msg.measurements]
    return stamp_ns(msg.header), int(msg.gps_week), float(msg.gps_tow_s), ms


def wheel_array(msg) -> np.ndarray:
    """WheelCommands -> np.array([r1, r2, l1, l2])."""
    return np.array([msg.r1, msg.r2, msg.l1, msg.l2], dtype=float)


def odometry_from_msg(msg) -> tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """nav_msgs/Odometry -> (stamp_ns, position [m], quaternion xyzw, velocity [m/s], angular
    velocity [rad/s])."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    v, w = msg.twist.twist.linear, msg.twist.twist.angular
    return (stamp_ns(msg.header), np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]),
            np.array([v.x, v.y, v.z]), np.array([w.x, w.y, w.z]))


# ------------------------------------------------------------ direct CDR (the offline hot path)
# ``mwcv fuse`` reads 100 Hz sensor_msgs/Imu and writes 20 Hz nav_msgs/Odometry + NavSatFix; rosbags'
# generic (de)serialiser and its message objects cost ~40 % of the whole run there (issue 18,
# docs/fusion.md). These read and write the same CDR bytes (little-endian XCDR1, the layout rosbags
# and rclpy use; tests/unit/msgs_py/test_codec.py compares them byte for byte with rosbags' own)
# straight from/into plain values, with fixed struct layouts after the variable-length frame id.
import struct as _struct

_CDR_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR little-endian, no options
_U32 = _struct.Struct("<I")
_STAMP = _struct.Struct("<iI")
_STAMP_BE = _struct.Struct(">iI")
_IMU_TAIL = _struct.Struct("<37d")  # orientation 4, its cov 9, omega 3, cov 9, accel 3, cov 9
_FIX_TAIL = _struct.Struct("<3d9dB")  # lat, lon, alt, covariance 9, covariance type
_ODOM_TAIL = _struct.Struct("<85d")  # pose 7, covariance 36, twist 6, covariance 36


def _pad8(pos: int) -> int:
    """Padding to the next multiple of 8 of a payload offset (CDR aligns on the payload start,
    after the 4-byte encapsulation header)."""
    return -pos % 8


def _cdr_string(s: str) -> bytes:
    b = s.encode() + b"\x00"
    return _U32.pack(len(b)) + b


def _cdr_header(t_ns: int, frame_id: str) -> bytes:
    t = int(t_ns)
    return _STAMP.pack(t // NS_PER_S, t % NS_PER_S) + _cdr_string(frame_id)


def _header_from_cdr(raw) -> tuple[int, str, int]:
    """(stamp_ns, frame_id, payload offset after it) of a CDR message starting with a Header."""
    sec, nsec = _STAMP.unpack_from(raw, 4)
    n = _U32.unpack_from(raw, 12)[0]
    frame = bytes(raw[16:16 + n - 1]).decode()
    return sec * NS_PER_S + nsec, frame, 12 + n  # payload offsets (raw offset - 4)


def stamp_from_cdr(raw) -> int:
    """The header stamp [ns] of a CDR message that starts with a std_msgs/Header (either byte
    order; the other readers here take little-endian CDR only)."""
    sec, nsec = (_STAMP if raw[1] == 1 else _STAMP_BE).unpack_from(raw, 4)
    return sec * NS_PER_S + nsec


def imu_from_cdr(raw) -> tuple[int, tuple, tuple, tuple, tuple]:
    """CDR bytes of sensor_msgs/Imu -> (stamp_ns, angular velocity (3), specific force (3), gyro
    covariance (9), accel covariance (9)), tuples of floats: :func:`imu_from_msg` and the two
    covariance fields, without building a message object (nor arrays: the fusion core takes
    the floats)."""
    t, _, pos = _header_from_cdr(raw)
    d = _IMU_TAIL.unpack_from(raw, 4 + pos + _pad8(pos))
    return t, d[13:16], d[25:28], d[16:25], d[28:37]


def fix_from_cdr(raw) -> dict:
    """CDR bytes of sensor_msgs/NavSatFix -> :func:`fix_from_msg`'s dict."""
    t, _, pos = _header_from_cdr(raw)
    status = _struct.unpack_from("<b", raw, 4 + pos)[0]  # NavSatStatus: int8 status, uint16 service
    pos += 1
    pos += -pos % 2 + 2
    d = _FIX_TAIL.unpack_from(raw, 4 + pos + _pad8(pos))
    return dict(stamp_ns=t, lat_deg=d[0], lon_deg=d[1], alt_m=d[2],
                cov_enu_m2=np.array(d[3:12]).reshape(3, 3), cov_type=d[12], status=status)


_QUAT_AT = 3 * 8  # pose.orientation after pose.position (3 doubles) in _ODOM_TAIL
_WZ_AT = (7 + 36 + 5) * 8  # twist.angular.z after pose 7, its covariance 36, linear 3, angular x y
_Q_XYZW = _struct.Struct("<4d")
_F64 = _struct.Struct("<d")
_WHEELS = _struct.Struct("<4dB")  # r1 r2 l1 l2, status
_CLOCK = _struct.Struct("<4siI")


def clock_cdr(t_ns: int) -> bytes:
    """The CDR bytes of :func:`clock_msg` (rosgraph_msgs/Clock)."""
    t = int(t_ns)
    return _CLOCK.pack(_CDR_LE, t // NS_PER_S, t % NS_PER_S)


def imu_cdr(t_ns: int, frame_id: str, omega_radps, accel_mps2, gyro_var: float, accel_var: float) -> bytes:
    """The CDR bytes of :func:`imu_msg` with scalar per-axis variances (the plant's IMU at every
    tick: rosbags' serialisation of the message, byte for byte, tests/unit/sim/test_msgs_cdr.py)."""
    head = _cdr_header(t_ns, frame_id)
    gv, av = float(gyro_var), float(accel_var)
    return _CDR_LE + head + bytes(_pad8(len(head))) + _IMU_TAIL.pack(
        0.0, 0.0, 0.0, 1.0, COV_NOT_PROVIDED, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        float(omega_radps[0]), float(omega_radps[1]), float(omega_radps[2]), gv, 0.0, 0.0, 0.0, gv, 0.0, 0.0, 0.0, gv,
        float(accel_mps2[0]), float(accel_mps2[1]), float(accel_mps2[2]), av, 0.0, 0.0, 0.0, av, 0.0, 0.0, 0.0, av)


def odometry_heading_from_cdr(raw) -> tuple[int, str, tuple[float, float, float, float], float]:
    """CDR bytes of nav_msgs/Odometry -> (stamp_ns, header frame_id, pose orientation (x, y, z,
    w), twist angular z): what the heading controller reads, without building the message (rclpy's
    Odometry cost 72 us to deserialize per fused heading against ~3 us for these reads, issue 18,
    docs/orchestration.md graph12; tests/unit/msgs_py/test_codec_ros.py against rclpy)."""
    t, frame, pos = _header_from_cdr(raw)
    pos += -pos % 4
    pos += 4 + _U32.unpack_from(raw, 4 + pos)[0]  # child_frame_id
    pos += _pad8(pos)
    q = _Q_XYZW.unpack_from(raw, 4 + pos + _QUAT_AT)
    return t, frame, q, _F64.unpack_from(raw, 4 + pos + _WZ_AT)[0]


def wheel_cmd_cdr(t_ns: int, frame_id: str, u, status: int, controller: str) -> bytes:
    """The CDR bytes of :func:`wheel_cmd_msg` (rclpy's serialisation byte for byte,
    tests/unit/msgs_py/test_codec_ros.py): the controller's command per fused heading, published
    as bytes (an rclpy message built field by field cost 15-20 us)."""
    head = _cdr_header(t_ns, frame_id)
    body = head + bytes(_pad8(len(head))) + _WHEELS.pack(float(u[0]), float(u[1]), float(u[2]), float(u[3]),
                                                          int(status))
    return _CDR_LE + body + bytes(-len(body) % 4) + _cdr_string(controller)


def wheel_cmd_from_cdr(raw) -> tuple[int, tuple[float, float, float, float]]:
    """CDR bytes of mwcv_msgs/WheelCommands -> (stamp_ns, (r1, r2, l1, l2)): what the fusion
    reads of a wheel command, without building the message (tests/unit/localization/
    test_node_inputs.py against rclpy's deserialisation)."""
    t, _, pos = _header_from_cdr(raw)
    return t, _WHEELS.unpack_from(raw, 4 + pos + _pad8(pos))[:4]


def odometry_cdr(t_ns: int, frame_id: str, child_frame_id: str, position_m, q_xyzw, velocity_mps,
                 angular_velocity_radps, pose_cov, twist_cov) -> bytes:
    """The CDR bytes of :func:`odometry_msg` (the same fields, covariances 6x6 given)."""
    head = _cdr_header(t_ns, frame_id)
    head += bytes(-len(head) % 4) + _cdr_string(child_frame_id)  # its length field: 4-aligned
    vals = (*np.asarray(position_m, dtype=float).tolist(), *(float(q) for q in q_xyzw),
            *np.asarray(pose_cov, dtype=float).reshape(36).tolist(),
            *np.asarray(velocity_mps, dtype=float).tolist(),
            *np.asarray(angular_velocity_radps, dtype=float).tolist(),
            *np.asarray(twist_cov, dtype=float).reshape(36).tolist())
    return _CDR_LE + head + bytes(_pad8(len(head))) + _ODOM_TAIL.pack(*vals)


_TRANSFORM = _struct.Struct("<7d")  # geometry_msgs/Transform: translation 3, rotation xyzw 4


def tf_message_cdr(t_ns: int, transforms) -> bytes:
    """The CDR bytes of a tf2_msgs/TFMessage of ``transforms`` = [(parent, child, translation
    (3), quaternion xyzw (4)), ...], all stamped ``t_ns`` (the fusion node's /tf at every output,
    issue 18: two rclpy TransformStamped objects and their conversion per output cost ~4x these
    bytes; byte for byte rosbags' serialisation, tests/unit/msgs_py/test_codec_tf.py)."""
    out = bytearray(_CDR_LE)
    out += _U32.pack(len(transforms))
    for parent, child, p, q in transforms:
        out += bytes(-(len(out) - 4) % 4)  # each TransformStamped (its stamp): 4-aligned
        out += _cdr_header(t_ns, parent)
        out += bytes(-(len(out) - 4) % 4) + _cdr_string(child)
        out += bytes(_pad8(len(out) - 4))
        out += _TRANSFORM.pack(*(float(v) for v in p), *(float(v) for v in q))
    return bytes(out)


def navsatfix_cdr(t_ns: int, frame_id: str, lat_deg: float, lon_deg: float, alt_m: float,
                  cov_enu_m2, cov_type: int, status: int = STATUS_FIX,
                  service: int = SERVICE_GPS) -> bytes:
    """The CDR bytes of :func:`navsatfix_msg` (covariance 3x3 given)."""
    head = _cdr_header(t_ns, frame_id)
    pos = len(head)
    st = _struct.pack("<b", int(status)) + bytes(-(pos + 1) % 2) + _struct.pack("<H", int(service))
    pos += len(st)
    return (_CDR_LE + head + st + bytes(_pad8(pos))
            + _FIX_TAIL.pack(float(lat_deg), float(lon_deg), float(alt_m),
                             *np.asarray(cov_enu_m2, dtype=float).reshape(9).tolist(), int(cov_type)))
