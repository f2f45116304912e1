"""The message codec (mwcv_msgs_py.codec): every contract builder -> CDR -> reader round trip,
with rclpy's classes and rosbags' alike, against messages built by hand here field by field.

The wire format is the check: the codec's rosbags message and a hand-built rosbags message
serialised by rosbags must be the same bytes, and the codec's rclpy message serialised by rclpy
(its C serialiser) the same fields, so a swapped axis, a wrong frame or a covariance off its
convention fails whichever class the caller uses. The readers then return the values that went
in, from the codec's objects and from the bytes decoded by both libraries.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from mwcv_msgs_py import codec
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore
from mwcv_msgs_py.units import quaternion_to_yaw, stamp_to_ns

TS = typestore()
H = TS.types  # the hand builds below use rosbags' classes directly, not the codec


def _hdr(t_ns: int, frame: str):
    return H["std_msgs/msg/Header"](stamp=H["builtin_interfaces/msg/Time"](sec=t_ns // 10**9,
                                                                          nanosec=t_ns % 10**9),
                                    frame_id=frame)


def _v(x, y, z):
    return H["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def _wire(build, hand, type_name: str) -> list:
    """The codec's message with both types handles and the hand build: one CDR; returns the
    messages to read back (the codec's two objects and the bytes decoded by both libraries)."""
    m_bag, m_rcl = build(codec.bag_types), build(codec.rclpy_types)
    want = bytes(TS.serialize_cdr(hand, type_name))
    assert bytes(TS.serialize_cdr(m_bag, type_name)) == want
    # rclpy's own (C) serialiser: its alignment padding is not zeroed, so its bytes are
    # compared field by field, decoded by rosbags and encoded again
    got = bytes(serialize_message(m_rcl))
    assert len(got) == len(want) and bytes(TS.serialize_cdr(TS.deserialize_cdr(got, type_name), type_name)) == want
    assert type(m_rcl).__module__.startswith(type_name.split("/")[0])
    return [m_bag, m_rcl, TS.deserialize_cdr(want, type_name), deserialize_message(want, type(m_rcl))]


T0 = 1_700_000_123_456_789_012  # a GPS-scale stamp (ns since 1970), nanosec not 0


def test_imu_round_trip_and_covariance_conventions():
    w, a = (0.01, -0.02, 0.3), (0.4, -0.5, 9.81)
    hand = H["sensor_msgs/msg/Imu"](
        header=_hdr(T0, "imu_link"), orientation=H["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=np.array([-1.0] + [0.0] * 8),
        angular_velocity=_v(*w), angular_velocity_covariance=np.diag([1e-6, 2e-6, 3e-6]).reshape(9),
        linear_acceleration=_v(*a), linear_acceleration_covariance=np.array([-1.0] + [0.0] * 8))
    for m in _wire(lambda T: codec.imu_msg(T, T0, C.IMU.frame_id, w, a, (1e-6, 2e-6, 3e-6), None),
                   hand, C.IMU.type):
        t, w2, a2 = codec.imu_from_msg(m)
        assert t == T0 and m.header.frame_id == "imu_link"
        assert w2.tolist() == list(w) and a2.tolist() == list(a)
    # scalar variance: the same on the three axes; none given: -1 in element 0, zeros elsewhere
    m = codec.imu_msg(codec.bag_types, 0, "imu_link", w, a, 0.5)
    assert m.angular_velocity_covariance.tolist() == [0.5, 0, 0, 0, 0.5, 0, 0, 0, 0.5]
    for cov in (m.orientation_covariance, m.linear_acceleration_covariance):
        assert cov[0] == codec.COV_NOT_PROVIDED == -1.0 and not np.any(cov[1:])


def test_navsatfix_round_trip_fix_and_no_fix():
    cov = np.array([[1.0, 0.1, 0.2], [0.1, 2.0, 0.3], [0.2, 0.3, 5.0]])
    hand = H["sensor_msgs/msg/NavSatFix"](
        header=_hdr(T0, "gps_link"), status=H["sensor_msgs/msg/NavSatStatus"](status=2, service=9),
        latitude=43.9, longitude=-78.9, altitude=84.5, position_covariance=cov.reshape(9),
        position_covariance_type=3)
    build = lambda T: codec.navsatfix_msg(T, T0, C.GPS_FIX.frame_id, 43.9, -78.9, 84.5, cov,  # noqa: E731
                                          codec.COV_TYPE_KNOWN, codec.STATUS_GBAS_FIX,
                                          codec.SERVICE_GPS | codec.SERVICE_GALILEO)
    for m in _wire(build, hand, C.GPS_FIX.type):
        f = codec.fix_from_msg(m)
        assert (f["stamp_ns"], f["lat_deg"], f["lon_deg"], f["alt_m"]) == (T0, 43.9, -78.9, 84.5)
        assert (f["cov_type"], f["status"]) == (3, 2) and np.array_equal(f["cov_enu_m2"], cov)
    # an epoch without a solution: NaN-free zeros, unknown covariance, status -1
    hand = H["sensor_msgs/msg/NavSatFix"](
        header=_hdr(T0, "gps_link"), status=H["sensor_msgs/msg/NavSatStatus"](status=-1, service=1),
        latitude=0.0, longitude=0.0, altitude=0.0, position_covariance=np.zeros(9),
        position_covariance_type=0)
    for m in _wire(lambda T: codec.no_fix_msg(T, T0, "gps_link"), hand, C.GPS_FIX.type):
        f = codec.fix_from_msg(m)
        assert f["status"] == -1 and f["cov_type"] == 0 and not np.any(f["cov_enu_m2"])


@pytest.mark.parametrize("full", [True, False], ids=["3x3", "per-axis"])
def test_velocity_round_trip_with_the_angular_block_not_measured(full):
    v = (1.5, -0.25, 0.05)
    c3 = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.16]]) if full else np.diag([0.04, 0.0, -1.0])
    cov = np.zeros((6, 6))
    cov[:3, :3] = c3
    cov[3, 3] = cov[4, 4] = cov[5, 5] = -1.0
    hand = H["geometry_msgs/msg/TwistWithCovarianceStamped"](
        header=_hdr(T0, "gps_link"), twist=H["geometry_msgs/msg/TwistWithCovariance"](
            twist=H["geometry_msgs/msg/Twist"](linear=_v(*v), angular=_v(0.0, 0.0, 0.0)),
            covariance=cov.reshape(36)))
    arg = c3 if full else (0.04, 0.0, -1.0)
    for m in _wire(lambda T: codec.velocity_msg(T, T0, C.GPS_VEL.frame_id, v, arg), hand, C.GPS_VEL.type):
        t, v2, c2 = codec.vel_from_msg(m)
        assert t == T0 and v2.tolist() == list(v) and np.array_equal(c2, c3)


def test_speed_round_trip_marks_every_other_axis_not_measured():
    cov = np.zeros((6, 6))
    np.fill_diagonal(cov, [2.5e-3, -1.0, -1.0, -1.0, -1.0, -1.0])
    hand = H["geometry_msgs/msg/TwistWithCovarianceStamped"](
        header=_hdr(T0, "base_link"), twist=H["geometry_msgs/msg/TwistWithCovariance"](
            twist=H["geometry_msgs/msg/Twist"](linear=_v(7.25, 0.0, 0.0), angular=_v(0.0, 0.0, 0.0)),
            covariance=cov.reshape(36)))
    for m in _wire(lambda T: codec.speed_msg(T, T0, C.VEHICLE_SPEED.frame_id, 7.25, 2.5e-3), hand,
                   C.VEHICLE_SPEED.type):
        assert codec.speed_from_msg(m) == (T0, 7.25, 2.5e-3)
    assert codec.speed_from_msg(codec.speed_msg(codec.bag_types, 1, "base_link", 3.0))[2] == 0.0  # unknown


def test_heading_and_wheel_commands_round_trip():
    hand = H["mwcv_msgs/msg/HeadingReference"](header=_hdr(T0, "base_link"), heading_rad=-2.5,
                                               yaw_rate_radps=0.125)
    for m in _wire(lambda T: codec.heading_msg(T, T0, C.COMPASS.frame_id, -2.5, 0.125), hand, C.COMPASS.type):
        assert codec.heading_from_msg(m) == (T0, -2.5, 0.125)
    hand = H["mwcv_msgs/msg/WheelCommands"](header=_hdr(T0, "base_link"), r1=0.5, r2=-1.0, l1=1.5, l2=-2.0,
                                            status=1, controller="pid")
    for m in _wire(lambda T: codec.wheel_cmd_msg(T, T0, C.WHEEL_CMD.frame_id, (0.5, -1.0, 1.5, -2.0), 1, "pid"),
                   hand, C.WHEEL_CMD.type):
        assert codec.stamp_ns(m.header) == T0 and codec.wheel_array(m).tolist() == [0.5, -1.0, 1.5, -2.0]


def test_raw_epoch_round_trip():
    ms = [(0, 27, 2.1e7 + k, 3.0, -450.5 + k, 0.1, 42.0 + k, np.array([1.5e7, -2.0e7, 5.0e6 + k]),
           np.array([100.0, -200.0, 3.0 + k]), 1e-5 * k, -1e-10, 2.5, 3.5) for k in range(3)]
    M = H["mwcv_msgs/msg/GnssMeasurement"]
    hand = H["mwcv_msgs/msg/GnssRawEpoch"](header=_hdr(T0, "gps_link"), gps_week=2384, gps_tow_s=345600.25,
                                           measurements=[M(
        system=0, svid=27, pseudorange_m=2.1e7 + k, pseudorange_sigma_m=3.0, pseudorange_rate_mps=-450.5 + k,
        pseudorange_rate_sigma_mps=0.1, cn0_dbhz=42.0 + k, sat_position_ecef_m=np.array([1.5e7, -2.0e7, 5.0e6 + k]),
        sat_velocity_ecef_mps=np.array([100.0, -200.0, 3.0 + k]), sat_clock_bias_s=1e-5 * k,
        sat_clock_drift_sps=-1e-10, iono_delay_m=2.5, tropo_delay_m=3.5) for k in range(3)])
    for m in _wire(lambda T: codec.raw_epoch_msg(T, T0, C.GNSS_RAW.frame_id, 2384, 345600.25, ms), hand,
                   C.GNSS_RAW.type):
        t, week, tow, back = codec.raw_epoch_from_msg(m)
        assert (t, week, tow, len(back)) == (T0, 2384, 345600.25, 3)
        for a, b in zip(back, ms):
            assert len(a) == len(codec.GNSS_MEASUREMENT_FIELDS) == 13
            assert all(np.array_equal(x, y) for x, y in zip(a, b)), (a, b)


def test_odometry_and_clock_round_trip():
    q = codec.yaw_to_quaternion_xyzw(2.0)
    pc, tc = np.diag(np.arange(1.0, 7.0)), np.diag(np.arange(7.0, 13.0))
    hand = H["nav_msgs/msg/Odometry"](
        header=_hdr(T0, "map"), child_frame_id="base_link",
        pose=H["geometry_msgs/msg/PoseWithCovariance"](pose=H["geometry_msgs/msg/Pose"](
            position=H["geometry_msgs/msg/Point"](x=10.0, y=-20.0, z=0.5),
            orientation=H["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(1.0), w=math.cos(1.0))),
            covariance=pc.reshape(36)),
        twist=H["geometry_msgs/msg/TwistWithCovariance"](
            twist=H["geometry_msgs/msg/Twist"](linear=_v(1.5, 0.1, 0.0), angular=_v(0.0, 0.0, 0.3)),
            covariance=tc.reshape(36)))
    for m in _wire(lambda T: codec.odometry_msg(T, T0, "map", "base_link", (10.0, -20.0, 0.5), q, (1.5, 0.1, 0.0),
                                                (0.0, 0.0, 0.3), pc, tc), hand, C.ODOM_FILTERED.type):
        t, p, q2, v, w = codec.odometry_from_msg(m)
        assert t == T0 and p.tolist() == [10.0, -20.0, 0.5] and v.tolist() == [1.5, 0.1, 0.0]
        assert w.tolist() == [0.0, 0.0, 0.3] and q2.tolist() == list(q)
        assert quaternion_to_yaw(m.pose.pose.orientation) == pytest.approx(2.0, abs=1e-15)
    hand = H["rosgraph_msgs/msg/Clock"](clock=H["builtin_interfaces/msg/Time"](sec=T0 // 10**9,
                                                                               nanosec=T0 % 10**9))
    for m in _wire(lambda T: codec.clock_msg(T, T0), hand, C.CLOCK.type):
        assert stamp_to_ns(m.clock) == T0


def test_yaw_quaternion_matches_the_general_euler_formula():
    """Yaw only is the ZYX formula with roll = pitch = 0 (up to the sign of zero); with roll and
    pitch it is the independent rotation-matrix route of scipy."""
    from scipy.spatial.transform import Rotation
    for yaw, roll, pitch in [(0.3, 0.0, 0.0), (-3.0, 0.0, 0.0), (1.0, 0.2, -0.4), (-2.0, -1.0, 0.5)]:
        q = np.array(codec.yaw_to_quaternion_xyzw(yaw, roll, pitch))
        ref = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()  # x, y, z, w
        assert np.allclose(q * np.sign(q[3]), ref * np.sign(ref[3]), atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.integers(min_value=0, max_value=2**31 * 10**9 - 1))
def test_stamp_round_trip_any_time(t_ns):
    for T in (codec.bag_types, codec.rclpy_types):
        h = codec.header(T, t_ns, "map")
        assert 0 <= h.stamp.nanosec < 10**9 and codec.stamp_ns(h) == t_ns


# ------------------------------------------------------------- direct CDR (mwcv fuse's hot path)
# every alignment; sampled characters joined, not st.text(alphabet=...), which builds hypothesis's
# Unicode tables on a fresh clone
_frames = st.lists(st.sampled_from("abcdefgh_/0123456789"), max_size=13).map("".join)
_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
_stamps = st.integers(min_value=-(2**31) * 10**9, max_value=2**31 * 10**9 - 1)


@settings(max_examples=60, deadline=None)
@given(_stamps, _frames, _frames, st.lists(_finite, min_size=85, max_size=85))
def test_odometry_cdr_is_rosbags_serialisation_byte_for_byte(t_ns, frame, child, x):
    p, q, v, w = x[0:3], x[3:7], x[7:10], x[10:13]
    pc, tc = np.array(x[13:49]).reshape(6, 6), np.array(x[49:85]).reshape(6, 6)
    want = bytes(TS.serialize_cdr(codec.odometry_msg(codec.bag_types, t_ns, frame, child, p, q, v, w, pc, tc),
                                  C.ODOM_FILTERED.type))
    assert codec.odometry_cdr(t_ns, frame, child, p, q, v, w, pc, tc) == want


@settings(max_examples=60, deadline=None)
@given(_stamps, _frames, st.lists(_finite, min_size=12, max_size=12), st.integers(0, 3),
       st.integers(-1, 2), st.sampled_from([1, 2, 4, 8, 9, 15]))
def test_navsatfix_cdr_both_ways_is_rosbags_byte_for_byte(t_ns, frame, x, cov_type, status, service):
    cov = np.array(x[3:12]).reshape(3, 3)
    msg = codec.navsatfix_msg(codec.bag_types, t_ns, frame, x[0], x[1], x[2], cov, cov_type, status, service)
    want = bytes(TS.serialize_cdr(msg, C.GPS_FIX.type))
    assert codec.navsatfix_cdr(t_ns, frame, x[0], x[1], x[2], cov, cov_type, status, service) == want
    got, ref = codec.fix_from_cdr(want), codec.fix_from_msg(TS.deserialize_cdr(want, C.GPS_FIX.type))
    assert got.keys() == ref.keys()
    for k in ref:
        assert np.array_equal(got[k], ref[k]) and type(got[k]) is type(ref[k]), k
    assert codec.stamp_from_cdr(want) == t_ns


@settings(max_examples=60, deadline=None)
@given(_stamps, _frames, st.lists(_finite, min_size=12, max_size=12))
def test_imu_from_cdr_reads_what_rosbags_decodes(t_ns, frame, x):
    msg = codec.imu_msg(codec.bag_types, t_ns, frame, x[0:3], x[3:6], x[6:9], x[9:12])
    raw = bytes(TS.serialize_cdr(msg, C.IMU.type))
    t, w, f, gc, ac = codec.imu_from_cdr(raw)
    m = TS.deserialize_cdr(raw, C.IMU.type)
    t2, w2, f2 = codec.imu_from_msg(m)
    assert t == t2 == t_ns and codec.stamp_from_cdr(raw) == t_ns
    assert list(w) == w2.tolist() == x[0:3] and list(f) == f2.tolist() == x[3:6]
    assert list(gc) == m.angular_velocity_covariance.tolist()
    assert list(ac) == m.linear_acceleration_covariance.tolist()
