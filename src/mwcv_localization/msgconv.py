"""Message <-> fusion-core conversions: the fusion's side of the message codec.

Every message and convention is defined once in :mod:`mwcv_msgs_py.codec` (builders taking a
types handle, readers returning plain values, for rclpy messages and rosbags' objects alike);
this module maps them onto the fusion core's types: :func:`feed` pushes a contract-topic message
into a filter, :func:`raw_epoch_from_msg`/:func:`raw_epoch_msg` convert ``RawEpoch``, and the
output builders (:func:`odometry_msg`, :func:`filtered_fix_msg`, :func:`status_msg`) turn a
``FusionOutput``/``FusionStatus`` into rosbags objects, which the fusion node publishes as their
CDR bytes and ``mwcv fuse`` writes into its bag.
"""
from __future__ import annotations

import math
from functools import partial

from mwcv_msgs_py import codec
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.codec import (bag_types, fix_from_msg, imu_from_msg, speed_from_msg, stamp_ns,
                                vel_from_msg)

from .core.fusion import FusionOutput, FusionStatus, LooseFusion, Mode
from .core.raw import RawEpoch, RawMeasurement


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


def feed_cdr(fusion: LooseFusion, topic: str, msgtype: str, raw) -> bool:
    """:func:`feed` from the message's CDR bytes (``mwcv fuse``'s hot path, issue 18): the 100 Hz
    Imu and the fixes are read straight from the bytes (:func:`mwcv_msgs_py.codec.imu_from_cdr`,
    the same values as rosbags' decoding; tests/unit/msgs_py/test_codec.py), any other topic or
    a big-endian message is decoded by rosbags and fed as a message."""
    if raw[1] == 1:  # CDR little-endian (what every x86/ARM writer produces)
        if topic == C.IMU.name and msgtype == C.IMU.type:
            t, w, f, gyro_cov, accel_cov = codec.imu_from_cdr(raw)
            fusion.push_imu(t, w, f, gyro_cov, accel_cov)
            return True
        if topic == C.GPS_FIX.name and msgtype == C.GPS_FIX.type:
            fusion.push_fix(**codec.fix_from_cdr(raw))
            return True
    return feed(fusion, topic, _typestore().deserialize_cdr(raw, msgtype))


def _typestore():
    from mwcv_msgs_py.bag import typestore

    return typestore()


# ----------------------------------------------------------------------------- outputs
def odometry_cdr(out: FusionOutput, frame_id: str = C.FRAME_MAP,
                 child_frame_id: str = C.FRAME_BASE) -> bytes:
    """The CDR bytes of :func:`odometry_msg` (:func:`mwcv_msgs_py.codec.odometry_cdr`, byte for
    byte rosbags' serialisation of it; ``mwcv fuse`` writes these)."""
    return codec.odometry_cdr(out.stamp_ns, frame_id, child_frame_id, out.position_map_m,
                              out.orientation_map_xyzw, out.velocity_body_mps,
                              out.angular_velocity_body_radps, out.pose_covariance,
                              out.twist_covariance)


def filtered_fix_cdr(out: FusionOutput, frame_id: str = C.GPS_FILTERED.frame_id) -> bytes:
    """The CDR bytes of :func:`filtered_fix_msg` (:func:`mwcv_msgs_py.codec.navsatfix_cdr`)."""
    status = codec.STATUS_NO_FIX if out.mode == Mode.INITIALIZING else codec.STATUS_FIX
    return codec.navsatfix_cdr(out.stamp_ns, frame_id, out.lat_deg, out.lon_deg, out.alt_m,
                               out.position_covariance_enu_m2, codec.COV_TYPE_KNOWN, status)


def odometry_msg(out: FusionOutput, frame_id: str = C.FRAME_MAP, child_frame_id: str = C.FRAME_BASE):
    """nav_msgs/Odometry: pose of base_link in map (ENU at the datum), twist in base_link."""
    return codec.odometry_msg(bag_types, out.stamp_ns, frame_id, child_frame_id, out.position_map_m,
                              out.orientation_map_xyzw, out.velocity_body_mps,
                              out.angular_velocity_body_radps, out.pose_covariance,
                              out.twist_covariance)


def filtered_fix_msg(out: FusionOutput, frame_id: str = C.GPS_FILTERED.frame_id):
    """sensor_msgs/NavSatFix of the fused base_link position (covariance type 3, known); its frame
    is base_link (the point it locates), as navsat_transform's /gps/filtered."""
    status = codec.STATUS_NO_FIX if out.mode == Mode.INITIALIZING else codec.STATUS_FIX
    return codec.navsatfix_msg(bag_types, out.stamp_ns, frame_id, out.lat_deg, out.lon_deg, out.alt_m,
                               out.position_covariance_enu_m2, codec.COV_TYPE_KNOWN, status)


def status_msg(st: FusionStatus):
    """mwcv_msgs/msg/LocalizationStatus."""
    return bag_types("mwcv_msgs/msg/LocalizationStatus")(
        header=codec.header(bag_types, st.stamp_ns, ""), mode=int(st.mode), mode_name=st.mode.name,
        satellites_visible=int(st.satellites_visible), satellites_used=int(st.satellites_used),
        time_since_gnss_s=float(st.time_since_gnss_s),
        nis=float(st.nis) if math.isfinite(st.nis) else float("nan"), nis_dof=int(st.nis_dof),
        updates_accepted=int(st.updates_accepted), updates_rejected=int(st.updates_rejected),
        horizontal_std_m=float(st.horizontal_std_m), yaw_std_rad=float(st.yaw_std_rad),
        covariance_ok=bool(st.covariance_ok), zupt_active=bool(st.zupt_active),
        nhc_active=bool(st.nhc_active), message=st.message)


# ------------------------------------------------------- mwcv_msgs/msg/GnssRawEpoch <-> RawEpoch
def raw_epoch_from_msg(msg) -> RawEpoch:
    """GnssRawEpoch (rclpy or rosbags) -> RawEpoch (stamp = header stamp = receive time).
    ``RawMeasurement``'s fields are the message's, in its order (codec.GNSS_MEASUREMENT_FIELDS)."""
    t, week, tow, ms = codec.raw_epoch_from_msg(msg)
    return RawEpoch(t, [RawMeasurement(*m) for m in ms], week, tow)


def raw_epoch_msg(ep: RawEpoch, frame_id: str = C.GNSS_RAW.frame_id):
    """RawEpoch -> rosbags ``mwcv_msgs/msg/GnssRawEpoch``."""
    ms = [(m.system, m.svid, m.pseudorange_m, m.pseudorange_sigma_m, m.pseudorange_rate_mps,
           m.pseudorange_rate_sigma_mps, m.cn0_dbhz, m.sat_pos_ecef_m, m.sat_vel_ecef_mps,
           m.sat_clock_bias_s, m.sat_clock_drift_sps, m.iono_delay_m, m.tropo_delay_m)
          for m in ep.measurements]  # in codec.GNSS_MEASUREMENT_FIELDS order
    return codec.raw_epoch_msg(bag_types, ep.stamp_ns, frame_id, ep.gps_week, ep.gps_tow_s, ms)


# --------------------------------------------- the codec's builders bound to the rosbags types
# (no definition of their own: the test benches in testing/ and two fusion tests call them by
# these names, and stamp_ns above; new code calls mwcv_msgs_py.codec with codec.bag_types)
imu_msg = partial(codec.imu_msg, bag_types)
navsatfix_msg = partial(codec.navsatfix_msg, bag_types)

