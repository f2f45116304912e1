"""The published odom track through a genuine yaw-rate step (issue 16: the odom track never jumps).

The identified plant's yaw rate steps with the command (relative degree 1): when the heading
controller holds zero on a stale input the rate steps by 1.2-1.7 rad/s in one 10 ms sample,
which the filter's spike screen replaces for ``max_run`` samples. The node carries the filter's
output (0.1-0.5 s behind under load) forward over the newest gyro samples (core/predict.py
PredictionGyro) and keeps that prediction continuous (core/frames.py ContinuousPrediction).
Here the "filter" is the exact integral of the screened rates (what the core integrates), so the
prediction must follow it with no reset and no attitude step beyond the rates. With the raw
samples buffered (the old node), the offset at a screened sample carried the whole step over the
horizon: 0.6 rad at 0.4 s, a reset (a jump) of the published track; the last test plants it.
"""
from __future__ import annotations

import numpy as np
import pytest

from mwcv_localization.core.frames import ContinuousPrediction, OdomTracker, Pose, yaw_pose
from mwcv_localization.core.imu_noise import SpikeScreen
from mwcv_localization.core.predict import PredictionGyro
from mwcv_localization.core.types import FusionOutput, Mode

NS = 1_000_000_000
DT = 0.01
V = 1.5


def _out(stamp_ns: int, x: float, y: float, yaw: float, w: float) -> FusionOutput:
    T = yaw_pose(x, y, yaw)
    return FusionOutput(stamp_ns=stamp_ns, position_map_m=T.p, orientation_map_xyzw=T.quat_xyzw,
                        velocity_map_mps=T.R @ np.array([V, 0.0, 0.0]), velocity_body_mps=np.array([V, 0.0, 0.0]),
                        angular_velocity_body_radps=np.array([0.0, 0.0, w]), pose_covariance=np.eye(6),
                        twist_covariance=np.eye(6), lat_deg=0.0, lon_deg=0.0, alt_m=0.0,
                        position_covariance_enu_m2=np.eye(3), mode=Mode.LOOSE)


def _drive(gyro: PredictionGyro, horizon_samples: int = 40):
    """Yaw rate 0 -> 1.5 -> -0.2 -> 0 rad/s in steps (the plant's command steps); the filter's
    output ``horizon_samples`` behind the newest sample. Returns (track [(stamp, yaw)], filter
    yaw by stamp, ContinuousPrediction)."""
    n = 400
    raw = np.zeros(n)
    raw[100:200], raw[200:300] = 1.5, -0.2
    screen = SpikeScreen(1.0, 20.0)  # the filter's own screen, default thresholds
    scr = np.array([screen.screen(np.array([0.0, 0.0, r]), np.array([0.0, 0.0, 9.81]))[0][2] for r in raw])
    assert screen.rejected >= 3  # the step is screened for max_run samples (what the test is about)
    yaw = np.concatenate([[0.0], np.cumsum(0.5 * (scr[1:] + scr[:-1]) * DT)])  # the core's trapezoid
    x = np.concatenate([[0.0], np.cumsum(V * np.cos(0.5 * (yaw[1:] + yaw[:-1])) * DT)])
    y = np.concatenate([[0.0], np.cumsum(V * np.sin(0.5 * (yaw[1:] + yaw[:-1])) * DT)])
    tracker, cp = OdomTracker(), ContinuousPrediction(1.0, 0.05, 1.0)  # the node's defaults
    track = []
    for k in range(n):
        gyro.add(int(round(k * DT * NS)), (0.0, 0.0, raw[k]), (0.0, 0.0, 9.81))
        j = k - horizon_samples
        if j < 0:
            continue
        out = _out(int(round(j * DT * NS)), x[j], y[j], yaw[j], scr[j])
        pred = gyro.predict(out)
        tracker.update(out.stamp_ns, Pose.from_quat(out.position_map_m, out.orientation_map_xyzw),
                       out.velocity_body_mps, out.angular_velocity_body_radps)
        T = cp.step(pred.stamp_ns, tracker.odom_pose(Pose.from_quat(pred.position_map_m, pred.orientation_map_xyzw)),
                    pred.velocity_body_mps, pred.angular_velocity_body_radps)
        if T is not None:
            track.append((pred.stamp_ns, T.yaw))
    return track, {int(round(k * DT * NS)): yaw[k] for k in range(n)}, cp


def test_odom_track_follows_a_screened_yaw_rate_step_without_a_reset():
    track, filt, cp = _drive(PredictionGyro(SpikeScreen(1.0, 20.0)))
    assert len(track) > 300
    assert cp.resets == 0
    # between outputs the track turns at most as fast as the vehicle (1.5 rad/s) + the pull (1 rad/s)
    steps = [abs(np.angle(np.exp(1j * (b[1] - a[1])))) / ((b[0] - a[0]) / NS) for a, b in zip(track, track[1:])]
    assert max(steps) <= 1.5 + 1.0 + 1e-6, max(steps)
    # and it is the filter's own attitude at the newest sample (odom = map here: no corrections),
    # up to the prediction's rectangle rule against the core's trapezoid at the steps
    err = max(abs(np.angle(np.exp(1j * (yw - filt[s])))) for s, yw in track)
    assert err < 0.02, err


def test_raw_samples_in_the_prediction_reset_the_track():
    """The planted old behaviour: the samples buffered unscreened (a screen that never replaces)."""
    track, _, cp = _drive(PredictionGyro(SpikeScreen(1e9, 1e9)))
    assert cp.resets >= 1


def test_prediction_gyro_drops_what_the_filter_drops_and_clears():
    g = PredictionGyro(SpikeScreen(1.0, 20.0), R_mount=np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    g.add(10, (0.1, 0.0, 0.0), (0.0, 0.0, 9.81))
    g.add(10, (0.2, 0.0, 0.0), (0.0, 0.0, 9.81))  # repeated stamp
    g.add(20, (float("nan"), 0.0, 0.0), (0.0, 0.0, 9.81))  # non-finite
    g.add(30, (0.0, 0.0, 0.0), (0.0, 0.0, float("inf")))
    assert [s for s, _ in g.samples] == [10]
    assert g.samples[0][1] == pytest.approx([0.0, 0.1, 0.0])  # in base_link (mounting applied)
    g.add(40, (5.0, 0.0, 0.0), (0.0, 0.0, 9.81))  # a spike: the last accepted sample instead
    assert g.samples[-1][1] == pytest.approx([0.0, 0.1, 0.0])
    g.clear()
    g.add(50, (5.0, 0.0, 0.0), (0.0, 0.0, 9.81))  # a fresh screen: the first sample is accepted
    assert list(g.samples[-1][1]) == pytest.approx([0.0, 5.0, 0.0])
