"""Low-latency output: the last fused state carried forward over the IMU samples that arrived
after it (the filter itself stays ``latency_window_s`` behind, to take late GNSS data).

A controller closing a loop on the fused heading cannot afford the filter's latency (0.1 s by
default, 10 control periods). Between the fused state at ``t0`` and the newest IMU sample at
``t1`` the attitude is integrated with the gyro (corrected by the offset the filter itself
applied at ``t0``: bias and Earth/transport rate), the body-frame velocity is held (a ground
vehicle's body velocity changes little in 0.1 s) and the position integrates it. The filter
state is not touched.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from .types import FusionOutput
from .rotation import dcm_to_quat, exp_so3


def quat_to_dcm(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def extrapolate(out: FusionOutput, imu: Sequence[tuple[int, np.ndarray]], w_offset_body: np.ndarray,
                max_horizon_s: float = 0.5) -> FusionOutput:
    """Carry ``out`` forward over ``imu`` = [(stamp_ns, omega_body_radps), ...] (base_link axes).

    ``w_offset_body`` is raw gyro minus the filter's angular velocity at ``out.stamp_ns``
    (bias + Earth and transport rate). Samples at or before ``out.stamp_ns`` are ignored; at
    most ``max_horizon_s`` is extrapolated. Returns a new output stamped at the last sample used.
    """
    t0 = out.stamp_ns
    limit = t0 + int(max_horizon_s * 1e9)
    ts, ws = [], []
    for t_ns, w_raw in imu:  # the samples used: after the output, within the horizon, in order
        if t_ns <= (ts[-1] if ts else t0):
            continue
        if t_ns > limit:
            break
        ts.append(t_ns)
        ws.append(w_raw)
    if not ts:
        return out
    if len(ts) <= 2:  # too few for the batch to pay for its fixed cost: the plain recursion
        C_bm = quat_to_dcm(out.orientation_map_xyzw)
        v_b = np.asarray(out.velocity_body_mps, dtype=float)
        pos = np.asarray(out.position_map_m, dtype=float).copy()
        t_prev, off = t0, np.asarray(w_offset_body, dtype=float)
        for t_ns, w_raw in zip(ts, ws):
            dt = (t_ns - t_prev) * 1e-9
            w = np.asarray(w_raw, dtype=float) - off
            v_m0 = C_bm @ v_b
            C_bm = C_bm @ exp_so3(w * dt)
            pos += 0.5 * (v_m0 + C_bm @ v_b) * dt
            t_prev = t_ns
        return dataclasses.replace(out, stamp_ns=t_prev, position_map_m=pos, orientation_map_xyzw=dcm_to_quat(C_bm),
                                   velocity_map_mps=C_bm @ v_b, angular_velocity_body_radps=w)
    # issue 9: vectorised over the samples (was a Python loop of 5 numpy calls a sample): the
    # increments' Rodrigues closed form for all samples at once, then only the 3x3 chain of
    # products is sequential; positions by the trapezoid over the stacked map velocities.
    dt = np.diff(np.array([t0, *ts], dtype=np.int64)) * 1e-9
    W = np.asarray(ws, dtype=float).reshape(len(ts), 3) - np.asarray(w_offset_body, dtype=float)
    E = _exp_so3_batch(W * dt[:, None])
    C = np.empty((len(ts) + 1, 3, 3))
    C[0] = quat_to_dcm(out.orientation_map_xyzw)
    for k in range(len(ts)):
        C[k + 1] = C[k] @ E[k]
    v_b = np.asarray(out.velocity_body_mps, dtype=float)
    V = C @ v_b  # (n+1, 3) map velocities
    pos = np.asarray(out.position_map_m, dtype=float) + (0.5 * (V[:-1] + V[1:]) * dt[:, None]).sum(axis=0)
    C_bm = C[-1]
    return dataclasses.replace(out, stamp_ns=ts[-1], position_map_m=pos, orientation_map_xyzw=dcm_to_quat(C_bm),
                               velocity_map_mps=V[-1], angular_velocity_body_radps=W[-1])


_K_OF_THETA = np.zeros((3, 9))  # vec(skew(theta)) = theta @ _K_OF_THETA (row-major 3x3)
_K_OF_THETA[0, 5], _K_OF_THETA[0, 7] = -1.0, 1.0
_K_OF_THETA[1, 2], _K_OF_THETA[1, 6] = 1.0, -1.0
_K_OF_THETA[2, 1], _K_OF_THETA[2, 3] = -1.0, 1.0


def _exp_so3_batch(theta: np.ndarray) -> np.ndarray:
    """:func:`~.rotation.exp_so3` of every row of ``theta`` (n, 3) at once: (n, 3, 3),
    ``I + s K + c K^2`` with the same coefficients (series below 1e-8 rad)."""
    a2 = np.einsum("ij,ij->i", theta, theta)
    if np.all(a2 >= 1e-16):
        a = np.sqrt(a2)
        s = np.sin(a) / a
        c = (1.0 - np.cos(a)) / a2
    else:
        small = a2 < 1e-16
        a = np.sqrt(np.where(small, 1.0, a2))
        s = np.where(small, 1.0, np.sin(a) / a)
        c = np.where(small, 0.5, (1.0 - np.cos(a)) / np.where(small, 1.0, a2))
    K = (theta @ _K_OF_THETA).reshape(-1, 3, 3)
    return np.eye(3) + s[:, None, None] * K + c[:, None, None] * (K @ K)


class PredictionGyro:
    """The gyro samples a prediction is carried over (:func:`extrapolate`), screened as the filter
    screens them, and the prediction of an output over them (the node's ``predict_to_newest_imu``).

    Decision (issue 16, the frames test at load 15-22): the samples pass the filter's own
    :class:`~.imu_noise.SpikeScreen` (same thresholds, fed the same samples in the same order)
    before they are buffered. With raw samples, the offset ``raw - filter rate`` at the output's
    stamp took in whatever the screen had replaced there: a genuine yaw-rate step (the identified
    plant's rate steps with the command, 1.2-1.7 rad/s when the heading controller holds zero on
    a stale input, screened for ``max_run`` samples) put the whole step into the offset, i.e.
    ``step x horizon`` (0.86 rad at a 0.5 s horizon) into the predicted attitude, and the
    published odom track took it as a reset (a 0.29 m jump). Screened, the offset is the filter's
    bias and Earth rate only and the prediction does not turn with a spike either.
    """

    def __init__(self, screen, R_mount: np.ndarray | None = None, maxlen: int = 2000) -> None:
        import collections

        from .imu_noise import SpikeScreen

        self.screen = SpikeScreen(screen.gyro_jump, screen.accel_jump, screen.max_run)  # the filter's settings
        # an identity mounting is not multiplied (issue 18: per sample in the node's IMU callback):
        # the identity product is the sample itself, bar the sign of a zero component
        self.R_mount = None if R_mount is None or np.array_equal(R_mount, np.eye(3)) else \
            np.asarray(R_mount, dtype=float)
        self.samples: collections.deque = collections.deque(maxlen=maxlen)  # (stamp_ns, omega base_link)

    def add(self, stamp_ns: int, omega_radps, accel_mps2) -> None:
        """One IMU sample in the IMU frame, in arrival order (dropped as the filter drops it:
        non-finite, or not newer than the last)."""
        w0, w1, w2 = omega_radps  # the checks on floats (issue 18: fewer numpy calls a sample)
        f0, f1, f2 = accel_mps2
        if not math.isfinite((w0 + w1 + w2) + (f0 + f1 + f2)) or (self.samples and stamp_ns <= self.samples[-1][0]):
            return
        w = np.array((w0, w1, w2), dtype=float)
        f = np.array((f0, f1, f2), dtype=float)
        if self.R_mount is not None:
            w, f = self.R_mount @ w, self.R_mount @ f
        w, _, _ = self.screen.screen(w, f)
        self.samples.append((int(stamp_ns), w))

    def clear(self) -> None:
        self.samples.clear()
        s = self.screen
        self.screen = type(s)(s.gyro_jump, s.accel_jump, s.max_run)

    def predict(self, out: FusionOutput) -> FusionOutput:
        """``out`` carried forward over the samples after it (``out`` itself when its own sample
        is no longer, or not yet, buffered)."""
        g = self.samples  # in arrival (= stamp) order; older samples are no longer needed
        while g and g[0][0] < out.stamp_ns:
            g.popleft()
        if not g or g[0][0] != out.stamp_ns:
            return out
        return extrapolate(out, g, g[0][1] - np.asarray(out.angular_velocity_body_radps))
