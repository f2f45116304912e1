"""Low-latency extrapolation of a fused state over later gyro samples, against a known motion."""
import math

import numpy as np

from mwcv_localization.core.fusion import FusionOutput, Mode
from mwcv_localization.core.predict import extrapolate, quat_to_dcm
from mwcv_localization.core.rotation import dcm_to_quat, rpy_to_dcm


def _out(yaw: float, speed: float, t_ns: int, w_z: float) -> FusionOutput:
    C = rpy_to_dcm(0.0, 0.0, yaw)
    z3, z6 = np.zeros(3), np.zeros((6, 6))
    return FusionOutput(stamp_ns=t_ns, position_map_m=np.zeros(3), orientation_map_xyzw=dcm_to_quat(C),
                        velocity_map_mps=C @ [speed, 0, 0], velocity_body_mps=np.array([speed, 0.0, 0.0]),
                        angular_velocity_body_radps=np.array([0.0, 0.0, w_z]), pose_covariance=z6,
                        twist_covariance=z6, lat_deg=0.0, lon_deg=0.0, alt_m=0.0,
                        position_covariance_enu_m2=np.zeros((3, 3)), mode=Mode.LOOSE)


def test_constant_turn_is_carried_along_the_circle():
    """Yaw rate r at speed U for T: yaw + rT, position on the circle of radius U/r."""
    r, U, T, bias = 0.3, 2.0, 0.2, np.array([0.01, -0.02, 0.05])
    out = _out(0.4, U, 1_000_000_000, r)
    imu = [(1_000_000_000 + k * 5_000_000, np.array([0.0, 0.0, r]) + bias) for k in range(0, 41)]
    p = extrapolate(out, imu, w_offset_body=bias)
    yaw = math.atan2(quat_to_dcm(p.orientation_map_xyzw)[1, 0], quat_to_dcm(p.orientation_map_xyzw)[0, 0])
    assert p.stamp_ns == 1_200_000_000
    assert abs(yaw - (0.4 + r * T)) < 1e-9
    R = U / r  # exact arc
    x = R * (math.sin(0.4 + r * T) - math.sin(0.4))
    y = R * (math.cos(0.4) - math.cos(0.4 + r * T))
    assert np.hypot(p.position_map_m[0] - x, p.position_map_m[1] - y) < 1e-4


def test_nothing_newer_returns_the_output_unchanged_and_horizon_is_capped():
    out = _out(0.0, 1.0, 10, 0.0)
    assert extrapolate(out, [(5, np.zeros(3)), (10, np.zeros(3))], np.zeros(3)) is out
    far = [(10 + k * 100_000_000, np.zeros(3)) for k in range(1, 20)]
    p = extrapolate(out, far, np.zeros(3), max_horizon_s=0.5)
    assert p.stamp_ns == 10 + 500_000_000
