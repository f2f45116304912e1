"""Conversions between core data (floats, numpy) and ROS messages, used by the node wrappers."""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion

# the pure conventions (one definition, usable without rclpy): mwcv_msgs_py.units
from .units import NS_PER_S, quaternion_to_yaw, stamp_to_ns, wrap_pi  # noqa: F401


def ns_to_stamp(t_ns: int) -> Time:
    t_ns = int(t_ns)
    return Time(sec=t_ns // NS_PER_S, nanosec=t_ns % NS_PER_S)


def yaw_to_quaternion(yaw_rad: float, roll_rad: float = 0.0, pitch_rad: float = 0.0) -> Quaternion:
    """ZYX (yaw-pitch-roll) Euler angles to a unit quaternion (x, y, z, w)."""
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    return Quaternion(x=sr * cp * cy - cr * sp * sy, y=cr * sp * cy + sr * cp * sy,
                      z=cr * cp * sy - sr * sp * cy, w=cr * cp * cy + sr * sp * sy)


def wheel_array(msg) -> np.ndarray:
    """WheelCommands -> np.array([r1, r2, l1, l2])."""
    return np.array([msg.r1, msg.r2, msg.l1, msg.l2], dtype=float)
