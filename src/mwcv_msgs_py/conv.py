"""The codec's helpers bound to the rclpy message classes, for the node wrappers.

One definition each in :mod:`mwcv_msgs_py.codec` (pure, for rclpy and rosbags alike) and
:mod:`mwcv_msgs_py.units`; this module only binds them to :func:`codec.rclpy_types`.
"""
from __future__ import annotations

from . import codec
from .codec import wheel_array  # noqa: F401
from .units import NS_PER_S, quaternion_to_yaw, stamp_to_ns, wrap_pi  # noqa: F401


def ns_to_stamp(t_ns: int):
    """Integer nanoseconds -> rclpy ``builtin_interfaces/Time``."""
    return codec.stamp(codec.rclpy_types, t_ns)


def yaw_to_quaternion(yaw_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0):
    """ZYX (yaw-pitch-roll) Euler angles -> rclpy ``geometry_msgs/Quaternion``."""
    return codec.quaternion(codec.rclpy_types, codec.yaw_to_quaternion_xyzw(yaw_rad, roll_rad, pitch_rad))
