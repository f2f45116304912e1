"""Sensor outputs -> ROS messages, for rclpy (the plant node) and rosbags (the offline tools).

The simulator's side of the message codec: each function maps an emulator's output (core
dataclasses) onto a builder of :mod:`mwcv_msgs_py.codec` (one definition of every message and
convention), with the contract's frame ids; ``T`` is the codec's types handle
(``codec.bag_types`` in the plant node, which publishes them as serialized CDR, and in the
offline tools; ``codec.rclpy_types`` for rclpy messages), so the node and the bags written
without DDS carry byte-for-byte the same content.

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
* ``vehicle/speed``: linear.x [m/s] with variance sigma^2 (floored at 1e-12: 0 would mean
  unknown), every other axis not measured (-1), as the importers write it.
"""
from __future__ import annotations

from typing import Any

from mwcv_msgs_py import codec
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.codec import Types, bag_types, rclpy_types  # noqa: F401  (the types handles)

from .core.gnss import GnssEpochOutput
from .core.imu import ImuSample
from .core.sensors import SpeedSample


def imu_msg(T: Types, stamp_ns: int, s: ImuSample):
    return codec.imu_msg(T, stamp_ns, C.IMU.frame_id, s.angular_velocity_radps, s.specific_force_mps2,
                         s.gyro_noise_sigma_radps ** 2, s.accel_noise_sigma_mps2 ** 2)


def compass_msg(T: Types, stamp_ns: int, yaw_rad: float):
    return codec.heading_msg(T, stamp_ns, C.COMPASS.frame_id, yaw_rad, 0.0)


def fix_msg(T: Types, stamp_ns: int, ep: GnssEpochOutput):
    if ep.fix is None:
        return codec.no_fix_msg(T, stamp_ns, C.GPS_FIX.frame_id, codec.SERVICE_GPS)
    lat, lon, alt = ep.fix.lla
    return codec.navsatfix_msg(T, stamp_ns, C.GPS_FIX.frame_id, lat, lon, alt, ep.fix.cov_enu_m2,
                               codec.COV_TYPE_KNOWN, codec.STATUS_FIX, codec.SERVICE_GPS)


def vel_msg(T: Types, stamp_ns: int, ep: GnssEpochOutput):
    """TwistWithCovarianceStamped of the receiver velocity, or None without a solution."""
    if ep.velocity is None:
        return None
    return codec.velocity_msg(T, stamp_ns, C.GPS_VEL.frame_id, ep.velocity.v_enu_mps,
                              ep.velocity.cov_enu_m2ps2)


def raw_msg(T: Types, stamp_ns: int, ep: GnssEpochOutput):
    meas = [(0, o.prn, o.pseudorange_m, o.pseudorange_sigma_m, o.pseudorange_rate_mps,  # GPS (system 0)
             o.pseudorange_rate_sigma_mps, o.cn0_dbhz, o.sat_position_ecef_m, o.sat_velocity_ecef_mps,
             o.sat_clock_bias_s, o.sat_clock_drift_sps, o.iono_delay_m, o.tropo_delay_m)
            for o in ep.observations]  # in codec.GNSS_MEASUREMENT_FIELDS order
    return codec.raw_epoch_msg(T, stamp_ns, C.GNSS_RAW.frame_id, ep.gps_week, ep.gps_tow_s, meas)


def speed_msg(T: Types, stamp_ns: int, s: SpeedSample):
    """``vehicle/speed``: linear.x with variance sigma^2, floored at 1e-12 (0 would mean unknown)."""
    return codec.speed_msg(T, stamp_ns, C.VEHICLE_SPEED.frame_id, s.speed_mps, max(s.sigma_mps ** 2, 1e-12))


def odom_msg(T: Types, stamp_ns: int, x_m: float, y_m: float, yaw_rad: float, speed_mps: float,
             yaw_rate_radps: float, child_frame_id: str = C.FRAME_BASE):
    """Ground truth as the plant node publishes it (pose in map, twist in the child frame)."""
    return codec.odometry_msg(T, stamp_ns, C.GROUND_TRUTH.frame_id, child_frame_id, (x_m, y_m, 0.0),
                              codec.yaw_to_quaternion_xyzw(yaw_rad), (speed_mps, 0.0, 0.0),
                              (0.0, 0.0, yaw_rate_radps))


# ---------------------------------------------------------- the plant's per-tick messages as CDR
# Decision (issue 18 aim 4, graph12): the clock source's every-tick messages (the IMU, the truth,
# /clock: codec.clock_cdr) written straight as their little-endian CDR bytes (the layouts are the
# codec's, mwcv_msgs_py.codec), not built as rosbags objects and serialised by rosbags' Python
# CDR: byte for byte the same (tests/unit/sim/test_msgs_cdr.py
# against rosbags' serialisation of imu_msg, odom_msg and codec.clock_msg), measured in
# docs/orchestration.md (graph12). The other sensors (20 Hz and slower) keep the builders.
_IMU_HEAD_FRAME = C.IMU.frame_id


def imu_cdr(stamp_ns: int, s: ImuSample) -> bytes:
    """The CDR bytes of :func:`imu_msg` (:func:`mwcv_msgs_py.codec.imu_cdr`)."""
    return codec.imu_cdr(stamp_ns, _IMU_HEAD_FRAME, s.angular_velocity_radps, s.specific_force_mps2,
                         float(s.gyro_noise_sigma_radps) ** 2, float(s.accel_noise_sigma_mps2) ** 2)


_ZEROS36 = (0.0,) * 36


def odom_cdr(stamp_ns: int, x_m: float, y_m: float, yaw_rad: float, speed_mps: float, yaw_rate_radps: float,
             child_frame_id: str = C.FRAME_BASE) -> bytes:
    """The CDR bytes of :func:`odom_msg` (:func:`mwcv_msgs_py.codec.odometry_cdr`)."""
    return codec.odometry_cdr(stamp_ns, C.GROUND_TRUTH.frame_id, child_frame_id, (x_m, y_m, 0.0),
                              codec.yaw_to_quaternion_xyzw(yaw_rad), (speed_mps, 0.0, 0.0),
                              (0.0, 0.0, yaw_rate_radps), _ZEROS36, _ZEROS36)


def wheel_cmd_msg(T: Types, stamp_ns: int, u, status: int = 0, controller: str = "excitation"):
    return codec.wheel_cmd_msg(T, stamp_ns, C.WHEEL_CMD.frame_id, u, status, controller)


def sensor_messages(T: Types, stamp_ns: int, kind: str, data) -> list[tuple[str, Any]]:
    """(contract topic name, message) pairs for one :meth:`SensorSuite.step` output (``kind``
    imu, compass, gnss) or :meth:`SensorSuite.step_odometer` output (``kind`` odom)."""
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
    if kind == "odom":
        return [(C.VEHICLE_SPEED.name, speed_msg(T, stamp_ns, data))]
    raise ValueError(f"unknown sensor output kind {kind!r}")
