"""Message <-> fusion-core conversions for bags (rosbags types) and, for reading, any ROS msg.

The ``*_from_msg`` readers only use attribute access, so they work on rclpy messages as well
as on rosbags' decoded objects: the ROS node can reuse them. The ``*_msg`` builders create
rosbags message objects from :func:`mwcv_msgs_py.bag.typestore` (for the offline tools).
"""
from __future__ import annotations

import math

import numpy as np

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore
from mwcv_msgs_py.units import stamp_to_ns

from .core.fusion import FusionOutput, FusionStatus, LooseFusion, Mode
from .core.raw import RawEpoch, RawMeasurement

from mwcv_msgs_py.units import NS_PER_S as _NS


def stamp_ns(header) -> int:
    return stamp_to_ns(header.stamp)


# ----------------------------------------------------------------------------- readers
def imu_from_msg(msg) -> tuple[int, np.ndarray, np.ndarray]:
    """sensor_msgs/Imu -> (stamp_ns, angular velocity [rad/s], specific force [m/s^2])."""
    w, a = msg.angular_velocity, msg.linear_acceleration
    return stamp_ns(msg.header), np.array([w.x, w.y, w.z]), np.array([a.x, a.y, a.z])


def fix_from_msg(msg) -> dict:
    """sensor_msgs/NavSatFix -> keyword arguments of :meth:`LooseFusion.push_fix`."""
    return dict(stamp_ns=stamp_ns(msg.header), lat_deg=float(msg.latitude),
                lon_deg=float(msg.longitude), alt_m=float(msg.altitude),
                cov_enu_m2=np.asarray(msg.position_covariance, dtype=float).reshape(3, 3),
                cov_type=int(msg.position_covariance_type), status=int(msg.status.status))


def vel_from_msg(msg) -> tuple[int, np.ndarray, np.ndarray]:
    """geometry_msgs/TwistWithCovarianceStamped (ENU) -> (stamp_ns, v [m/s], 3x3 covariance).

    Convention (documented in the importers): a negative variance marks an axis that is not
    measured, zero an unknown variance.
    """
    lin = msg.twist.twist.linear
    cov = np.asarray(msg.twist.covariance, dtype=float).reshape(6, 6)[:3, :3]
    return stamp_ns(msg.header), np.array([lin.x, lin.y, lin.z]), cov


def speed_from_msg(msg) -> tuple[int, float, float]:
    """geometry_msgs/TwistWithCovarianceStamped in base_link (``vehicle/speed``) -> (stamp_ns,
    forward speed linear.x [m/s], its variance; 0 = unknown). The other axes are not read."""
    return (stamp_ns(msg.header), float(msg.twist.twist.linear.x),
            float(msg.twist.covariance[0]))


def feed(fusion: LooseFusion, topic: str, msg) -> bool:
    """Push a contract-topic message into the fusion core; False if the topic is not an input."""
    if topic == C.IMU.name:
        t, w, f = imu_from_msg(msg)
        # the covariances as given (sensor_msgs/Imu conventions: core/imu_noise.py)
        fusion.push_imu(t, w, f, msg.angular_velocity_covariance,
                        msg.linear_acceleration_covariance)
    elif topic == C.GPS_FIX.name:
        fusion.push_fix(**fix_from_msg(msg))
    elif topic == C.GPS_VEL.name:
        t, v, cov = vel_from_msg(msg)
        fusion.push_velocity(t, v, cov)
    elif topic == C.COMPASS.name:
        fusion.push_heading(stamp_ns(msg.header), float(msg.heading_rad))
    elif topic == C.VEHICLE_SPEED.name:
        fusion.push_speed(*speed_from_msg(msg))
    elif topic == C.GNSS_RAW.name and hasattr(fusion, "push_raw_epoch"):  # TightFusion
        fusion.push_raw_epoch(raw_epoch_from_msg(msg))
    else:
        return False
    return True


# ----------------------------------------------------------------------------- builders
def _t():
    return typestore().types


def header(t_ns: int, frame_id: str):
    T = _t()
    t_ns = int(t_ns)
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // _NS, nanosec=t_ns % _NS),
        frame_id=frame_id)


def _vec(v):
    return _t()["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))


def imu_msg(t_ns: int, frame_id: str, omega_radps, accel_mps2, gyro_var=None, accel_var=None):
    """sensor_msgs/Imu without orientation (orientation_covariance[0] = -1).

    ``gyro_var``/``accel_var``: per-axis variances, or None for "not provided"
    (covariance[0] = -1, REP-145).
    """
    T = _t()

    def cov(var):
        c = np.zeros(9)
        if var is None:
            c[0] = -1.0
        else:
            c[[0, 4, 8]] = var
        return c

    ocov = np.zeros(9)
    ocov[0] = -1.0
    return T["sensor_msgs/msg/Imu"](
        header=header(t_ns, frame_id),
        orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=ocov, angular_velocity=_vec(omega_radps),
        angular_velocity_covariance=cov(gyro_var), linear_acceleration=_vec(accel_mps2),
        linear_acceleration_covariance=cov(accel_var))


def navsatfix_msg(t_ns: int, frame_id: str, lat_deg: float, lon_deg: float, alt_m: float,
                  cov_enu_m2=None, cov_type: int = 0, status: int = 0, service: int = 1):
    """sensor_msgs/NavSatFix; ``cov_enu_m2`` (3x3, ENU m^2) or None with type 0 (unknown)."""
    T = _t()
    c = np.zeros(9) if cov_enu_m2 is None else np.asarray(cov_enu_m2, dtype=float).reshape(9)
    return T["sensor_msgs/msg/NavSatFix"](
        header=header(t_ns, frame_id),
        status=T["sensor_msgs/msg/NavSatStatus"](status=int(status), service=int(service)),
        latitude=float(lat_deg), longitude=float(lon_deg), altitude=float(alt_m),
        position_covariance=c, position_covariance_type=int(cov_type))


def twist_enu_msg(t_ns: int, frame_id: str, v_enu_mps, var_enu):
    """geometry_msgs/TwistWithCovarianceStamped, linear ENU velocity; angular not measured.

    ``var_enu``: per-axis variance, 0 = unknown, < 0 = axis not measured. The angular block is
    marked not measured with -1 on its diagonal.
    """
    T = _t()
    cov = np.zeros((6, 6))
    cov[[0, 1, 2], [0, 1, 2]] = var_enu
    cov[[3, 4, 5], [3, 4, 5]] = -1.0
    tw = T["geometry_msgs/msg/Twist"](linear=_vec(v_enu_mps), angular=_vec((0.0, 0.0, 0.0)))
    return T["geometry_msgs/msg/TwistWithCovarianceStamped"](
        header=header(t_ns, frame_id),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=cov.reshape(36)))


def speed_msg(t_ns: int, frame_id: str, speed_mps: float, var: float = 0.0):
    """geometry_msgs/TwistWithCovarianceStamped of a forward speed (``vehicle/speed``):
    linear.x [m/s] with variance ``var`` (0 = unknown); every other axis is marked not
    measured (-1 on its diagonal), as on ``gps/vel``."""
    T = _t()
    cov = np.zeros((6, 6))
    cov[range(6), range(6)] = -1.0
    cov[0, 0] = var
    tw = T["geometry_msgs/msg/Twist"](linear=_vec((speed_mps, 0.0, 0.0)),
                                      angular=_vec((0.0, 0.0, 0.0)))
    return T["geometry_msgs/msg/TwistWithCovarianceStamped"](
        header=header(t_ns, frame_id),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=cov.reshape(36)))


def odometry_msg(out: FusionOutput, frame_id: str = C.FRAME_MAP, child_frame_id: str = C.FRAME_BASE):
    """nav_msgs/Odometry: pose of base_link in map (ENU at the datum), twist in base_link."""
    T = _t()
    q = out.orientation_map_xyzw
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(out.position_map_m[0]),
                                             y=float(out.position_map_m[1]),
                                             z=float(out.position_map_m[2])),
        orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]))
    twist = T["geometry_msgs/msg/Twist"](linear=_vec(out.velocity_body_mps),
                                         angular=_vec(out.angular_velocity_body_radps))
    return T["nav_msgs/msg/Odometry"](
        header=header(out.stamp_ns, frame_id), child_frame_id=child_frame_id,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose, covariance=np.asarray(out.pose_covariance, dtype=float).reshape(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=twist, covariance=np.asarray(out.twist_covariance, dtype=float).reshape(36)))


def filtered_fix_msg(out: FusionOutput, frame_id: str = C.GPS_FILTERED.frame_id):
    """sensor_msgs/NavSatFix of the fused base_link position (covariance type 3, known); its frame
    is base_link (the point it locates), as navsat_transform's /gps/filtered."""
    status = -1 if out.mode == Mode.INITIALIZING else 0
    return navsatfix_msg(out.stamp_ns, frame_id, out.lat_deg, out.lon_deg,
                         out.alt_m, out.position_covariance_enu_m2, 3, status)


def status_msg(st: FusionStatus):
    """mwcv_msgs/msg/LocalizationStatus."""
    T = _t()
    return T["mwcv_msgs/msg/LocalizationStatus"](
        header=header(st.stamp_ns, ""), mode=int(st.mode), mode_name=st.mode.name,
        satellites_visible=int(st.satellites_visible), satellites_used=int(st.satellites_used),
        time_since_gnss_s=float(st.time_since_gnss_s),
        nis=float(st.nis) if math.isfinite(st.nis) else float("nan"), nis_dof=int(st.nis_dof),
        updates_accepted=int(st.updates_accepted), updates_rejected=int(st.updates_rejected),
        horizontal_std_m=float(st.horizontal_std_m), yaw_std_rad=float(st.yaw_std_rad),
        covariance_ok=bool(st.covariance_ok), zupt_active=bool(st.zupt_active),
        nhc_active=bool(st.nhc_active), message=st.message)


# ------------------------------------------------------- mwcv_msgs/msg/GnssRawEpoch <-> RawEpoch
# (was rawconv.py, which borrowed header/stamp_ns from here while this module borrowed its
# reader: one codec, no circle; issue 19). :func:`raw_epoch_from_msg` reads rclpy messages
# (the node) and rosbags' decoded objects (``mwcv fuse``) alike; :func:`raw_epoch_msg` builds a
# rosbags object for the bag writers (importer, tests).
def raw_epoch_from_msg(msg) -> RawEpoch:
    """GnssRawEpoch -> RawEpoch (stamp = header stamp = receive time)."""
    ms = [RawMeasurement(int(m.system), int(m.svid), float(m.pseudorange_m),
                         float(m.pseudorange_sigma_m), float(m.pseudorange_rate_mps),
                         float(m.pseudorange_rate_sigma_mps), float(m.cn0_dbhz),
                         np.array(m.sat_position_ecef_m, dtype=float),
                         np.array(m.sat_velocity_ecef_mps, dtype=float),
                         float(m.sat_clock_bias_s), float(m.sat_clock_drift_sps),
                         float(m.iono_delay_m), float(m.tropo_delay_m))
          for m in msg.measurements]
    return RawEpoch(stamp_ns(msg.header), ms, int(msg.gps_week), float(msg.gps_tow_s))


def raw_epoch_msg(ep: RawEpoch, frame_id: str = C.GNSS_RAW.frame_id):
    """RawEpoch -> rosbags ``mwcv_msgs/msg/GnssRawEpoch``."""
    T = typestore().types
    M = T["mwcv_msgs/msg/GnssMeasurement"]
    meas = [M(system=int(m.system), svid=int(m.svid), pseudorange_m=float(m.pseudorange_m),
              pseudorange_sigma_m=float(m.pseudorange_sigma_m),
              pseudorange_rate_mps=float(m.pseudorange_rate_mps),
              pseudorange_rate_sigma_mps=float(m.pseudorange_rate_sigma_mps),
              cn0_dbhz=float(m.cn0_dbhz),
              sat_position_ecef_m=np.asarray(m.sat_pos_ecef_m, dtype=float),
              sat_velocity_ecef_mps=np.asarray(m.sat_vel_ecef_mps, dtype=float),
              sat_clock_bias_s=float(m.sat_clock_bias_s),
              sat_clock_drift_sps=float(m.sat_clock_drift_sps),
              iono_delay_m=float(m.iono_delay_m), tropo_delay_m=float(m.tropo_delay_m))
            for m in ep.measurements]
    return T["mwcv_msgs/msg/GnssRawEpoch"](header=header(ep.stamp_ns, frame_id),
                                           gps_week=int(ep.gps_week),
                                           gps_tow_s=float(ep.gps_tow_s), measurements=meas)
