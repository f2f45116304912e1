"""CMPS11-like compass: heading with a bias, white noise, averaging and 0.1 deg resolution.

The CMPS11 (Devantech; thesis Sec. 7.4, the heading sensor of the ch.7 road test) outputs a
tilt-compensated bearing 0-3599 (0.1 deg resolution, clockwise from magnetic north), updated
internally at 75 Hz through a 45-sample buffer, "accuracy better than 2 deg" after
calibration. Emulated here:

``yaw_meas = q(yaw + bias + w)`` with a constant ``bias`` (residual calibration error and
uncorrected declination, in the ENU-yaw sense), white ``w ~ N(0, sigma^2)``, an optional
moving average over the last ``average_samples`` outputs (circular mean), and ``q`` the
quantisation of the native clockwise-from-north bearing to ``resolution``. The output is the
contract's ENU yaw in ``[-pi, pi)``.

Default ``average_samples = 1``: the ch.7 transfer functions were identified from CMPS11
data, so the sensor's own filtering is already inside the identified plant; filtering again
would count it twice (see docs/sim.md).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


from mwcv_msgs_py.units import wrap_pi  # noqa: E402,F401


@dataclass(frozen=True)
class CompassModel:
    noise_sigma_rad: float = math.radians(0.5)
    bias_rad: float = math.radians(1.0)
    resolution_rad: float = math.radians(0.1)
    average_samples: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise_sigma_rad) and self.noise_sigma_rad >= 0.0):
            raise ValueError(f"compass noise sigma must be >= 0, got {self.noise_sigma_rad}")
        if not (math.isfinite(self.bias_rad) and abs(self.bias_rad) <= math.pi):
            raise ValueError(f"compass bias must be in [-pi, pi] rad, got {self.bias_rad}")
        if not (math.isfinite(self.resolution_rad) and 0.0 <= self.resolution_rad <= math.radians(10.0)):
            raise ValueError(f"compass resolution must be in [0, 10] deg (0: none), got "
                             f"{math.degrees(self.resolution_rad)} deg")
        if not (1 <= int(self.average_samples) <= 1000):
            raise ValueError(f"compass average_samples must be in [1, 1000], got {self.average_samples}")


class CompassEmulator:
    """Heading sensor; one :meth:`sample` call per output sample."""

    def __init__(self, model: CompassModel, rng: np.random.Generator) -> None:
        self.model = model
        self.rng = rng
        self._buf: deque = deque(maxlen=int(model.average_samples))

    def sample(self, yaw_true_rad: float) -> float:
        m = self.model
        raw = yaw_true_rad + m.bias_rad + m.noise_sigma_rad * self.rng.standard_normal()
        self._buf.append(raw)
        if len(self._buf) > 1:
            a = np.asarray(self._buf)
            raw = math.atan2(float(np.mean(np.sin(a))), float(np.mean(np.cos(a))))
        # native bearing: clockwise from north, [0, 360) deg, quantised
        bearing = (math.pi / 2.0 - raw) % (2.0 * math.pi)
        if m.resolution_rad > 0.0:
            bearing = round(bearing / m.resolution_rad) * m.resolution_rad
        return wrap_pi(math.pi / 2.0 - bearing)
