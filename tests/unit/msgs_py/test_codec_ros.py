"""The codec's CDR reader of odometry/local and writer of wheel_cmd (mwcv_msgs_py/codec.py, which the
heading controller node uses: issue 18 aim 4) against rclpy's own (de)serialisation."""
from __future__ import annotations

import math

import pytest

rclpy = pytest.importorskip("rclpy")
from mwcv_msgs.msg import WheelCommands  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.serialization import deserialize_message, serialize_message  # noqa: E402

from mwcv_msgs_py.codec import odometry_heading_from_cdr, wheel_cmd_cdr  # noqa: E402
from mwcv_msgs_py.units import xyzw_to_yaw  # noqa: E402
from mwcv_msgs_py.units import quaternion_to_yaw  # noqa: E402

# frame names of every length mod 8: each puts the pose at another alignment
FRAMES = ["", "o", "od", "odo", "odom", "odom_", "v1/odom", "vehicle_2/odom", "a_much_longer_frame_name"]


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("child", ["", "base_link", "v1/base_link_x"])
def test_odom_heading_from_cdr_reads_what_rclpy_reads(frame, child):
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = 1234, 567_890_123
    m.header.frame_id, m.child_frame_id = frame, child
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = 1.5, -2.5, 3.5
    yaw = 2.2
    o = m.pose.pose.orientation
    o.x, o.y, o.z, o.w = 0.01, -0.02, math.sin(yaw / 2), math.cos(yaw / 2)
    m.pose.covariance = [float(i) for i in range(36)]
    m.twist.twist.linear.x, m.twist.twist.angular.x, m.twist.twist.angular.y = 7.0, 8.0, 9.0
    m.twist.twist.angular.z = -0.375
    m.twist.covariance = [-float(i) for i in range(36)]
    raw = serialize_message(m)
    t, f, q, wz = odometry_heading_from_cdr(raw)
    back = deserialize_message(raw, Odometry)
    assert t == 1234 * 1_000_000_000 + 567_890_123
    assert f == frame
    assert q == (o.x, o.y, o.z, o.w)
    assert wz == -0.375
    assert xyzw_to_yaw(*q) == quaternion_to_yaw(back.pose.pose.orientation)


@pytest.mark.parametrize("frame", ["", "base_link", "v2/base_link", "b" * 13])
@pytest.mark.parametrize("controller", ["", "alloc", "mpc:fallback", "x" * 11])
@pytest.mark.parametrize("status", [WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED,
                                    WheelCommands.STATUS_HOLD_STALE, WheelCommands.STATUS_INVALID_INPUT])
def test_wheel_cmd_cdr_is_rclpys_serialisation(frame, controller, status):
    m = WheelCommands()
    m.header.stamp.sec, m.header.stamp.nanosec = 42, 999_999_999
    m.header.frame_id = frame
    m.r1, m.r2, m.l1, m.l2 = 0.5, -3.0, 2.75, -1e-9
    m.status = status
    m.controller = controller
    ours = wheel_cmd_cdr(42 * 1_000_000_000 + 999_999_999, frame, (0.5, -3.0, 2.75, -1e-9), status, controller)
    theirs = serialize_message(m)
    # the same layout (length) and the same message read back; byte for byte except the padding,
    # which rclpy leaves uninitialised (seen: 0xe8 0xd2 0x84 after an empty frame_id) and ours zeroes
    assert len(ours) == len(theirs)
    assert deserialize_message(ours, WheelCommands) == m
    differ = [i for i, (a, b) in enumerate(zip(ours, theirs)) if a != b]
    assert all(ours[i] == 0 for i in differ)
