"""The simulator's truth state as the sensor emulators see it (from the planar plant).

The plant (:mod:`mwcv_msgs_py.plant_model`) moves ``base_link`` on the ``map`` plane at speed
``U`` with yaw ``psi`` and yaw rate ``r``; its kinematics ``x' = U cos psi``,
``y' = U sin psi`` give the acceleration in the map ``a = U' [cos, sin] + U r [-sin, cos]``,
i.e. ``[U', U r, 0]`` in the FLU body frame. ``z = 0`` (the map plane), no roll or pitch.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class TruthState:
    """Kinematic truth of base_link at one instant."""

    t_s: float  # simulated time [s]
    pos_map_m: np.ndarray  # (3,) position in map (ENU at the datum) [m]
    vel_map_mps: np.ndarray  # (3,) velocity in map [m/s]
    acc_map_mps2: np.ndarray  # (3,) acceleration relative to the map (Earth) [m/s^2]
    yaw_rad: float  # yaw about map up, CCW from east [rad]
    yaw_rate_radps: float  # [rad/s]


def planar_truth(t_s: float, x_m: float, y_m: float, yaw_rad: float, yaw_rate_radps: float,
                 speed_mps: float, accel_mps2: float = 0.0) -> TruthState:
    """TruthState of the planar plant: position, yaw, yaw rate, speed U and dU/dt."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    U, r = speed_mps, yaw_rate_radps
    return TruthState(float(t_s), np.array([x_m, y_m, 0.0]), np.array([U * c, U * s, 0.0]),
                      np.array([accel_mps2 * c - U * r * s, accel_mps2 * s + U * r * c, 0.0]),
                      float(yaw_rad), float(r))
