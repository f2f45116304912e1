"""Units and conventions every package shares, pure Python (no rclpy): time in nanoseconds,
angles, the yaw of a quaternion, the speed of light.

One definition each (issue 19: the nanoseconds constant was defined in 19 files, the speed of
light in 4, ``quaternion_to_yaw`` three times). The readers use attribute access only, so they
take rclpy messages and rosbags' decoded objects alike; :mod:`mwcv_msgs_py.conv` builds the
rclpy messages on top of them.
"""
from __future__ import annotations

import math

#: Nanoseconds per second (ROS time stamps are integer nanoseconds).
NS_PER_S = 1_000_000_000

#: Speed of light in vacuum [m/s] (exact by the SI definition; IS-GPS-200 uses the same value).
C_MPS = 299792458.0


def stamp_to_ns(stamp) -> int:
    """``builtin_interfaces/Time`` (fields sec, nanosec) -> integer nanoseconds."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def quaternion_to_yaw(q) -> float:
    """Yaw (rotation about +z, ZYX convention) of a quaternion with fields x, y, z, w."""
    return xyzw_to_yaw(q.x, q.y, q.z, q.w)


def xyzw_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """:func:`quaternion_to_yaw` of the four components (a quaternion read from CDR bytes)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wrap_pi(a: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi
