"""REP-105 frame bookkeeping of the fusion: a continuous ``odom`` track and the ``map -> odom``
transform that absorbs the GNSS corrections (pure: numpy only, no rclpy).

REP-105 splits a vehicle's pose in two:

* ``odom -> base_link`` is *continuous*: it never jumps, so a controller can close its loop on
  it, but it drifts without bound (dead reckoning);
* ``map -> odom`` takes the corrections from absolute sensors (here GNSS): it moves in steps at
  every fix, re-anchoring, ``set_pose`` or re-initialisation, and ``map -> odom -> base_link``
  is the fused, drift-free but discontinuous pose of ``/odometry/filtered``.

One filter gives both here (as robot_localization's single-EKF "map" instance does not: it needs
a second EKF for odom). Decision: the odom track integrates the *filter's own* body-frame
velocity and angular rate between successive outputs (trapezoidal, on SE(3)): that motion comes
from the IMU mechanisation and the constraints and odometer that correct the velocity, and a
GNSS update changes it only by its small velocity correction, never by a position step. The
position and attitude corrections of the filter then show up only in ``map -> odom``, defined
at every output so that the composition equals the fused pose exactly:

    T_map_odom(k) = T_map_base(k) * T_odom_base(k)^-1

so ``map -> odom -> base_link`` == ``/odometry/filtered`` to rounding, and one odom step is at
most ``max |v| * dt`` (the motion between two outputs). This needs nothing from the filter core
but :class:`~.fusion.FusionOutput` (no new hook).

Start: ``odom`` coincides with ``map`` at the first output (``map -> odom`` = identity) unless
the caller gives another start. A gap longer than ``max_gap_s`` between outputs (filter
restarted, bag paused) is not integrated over: the odom pose holds and ``map -> odom`` takes up
the difference. A stamp that goes backwards (a bag looped, a simulator restarted) starts the
track again, like tf2 clears its buffer on a time jump.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .rotation import dcm_to_quat, exp_so3, log_so3, orthonormalize, quat_to_dcm

from mwcv_msgs_py.units import NS_PER_S as _NS


@dataclass(frozen=True)
class Pose:
    """A rigid transform parent <- child: ``x_parent = R @ x_child + p`` (a TF transform)."""

    R: np.ndarray  # 3x3 rotation child -> parent
    p: np.ndarray  # child origin in the parent frame [m]

    @staticmethod
    def identity() -> "Pose":
        return Pose(np.eye(3), np.zeros(3))

    @staticmethod
    def from_quat(p, q_xyzw) -> "Pose":
        return Pose(quat_to_dcm(*(float(v) for v in q_xyzw)), np.asarray(p, dtype=float).copy())

    def __mul__(self, other: "Pose") -> "Pose":
        return Pose(self.R @ other.R, self.R @ other.p + self.p)

    def inverse(self) -> "Pose":
        Rt = self.R.T
        return Pose(Rt, -Rt @ self.p)

    @property
    def quat_xyzw(self) -> tuple[float, float, float, float]:
        return dcm_to_quat(self.R)

    @property
    def yaw(self) -> float:
        return float(np.arctan2(self.R[1, 0], self.R[0, 0]))


def yaw_pose(x: float, y: float, yaw_rad: float) -> Pose:
    """Planar pose (z = 0, roll = pitch = 0)."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return Pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([x, y, 0.0]))


def body_increment(v0_b, w0_b, v1_b, w1_b, dt_s: float) -> Pose:
    """Motion of ``base_link`` over ``dt_s`` from the body-frame velocity and angular rate at its
    start (``v0_b``, ``w0_b``) and end (``v1_b``, ``w1_b``), trapezoidal: rotation by the mean
    rate, translation by the mean of the start velocity and the end velocity rotated into the
    start body axes (trapezoid). Exact for constant body rates to O(dt^3); never longer than
    ``max(|v0|, |v1|) dt``."""
    w = 0.5 * (np.asarray(w0_b, dtype=float) + np.asarray(w1_b, dtype=float))
    dR = exp_so3(w * dt_s)
    v = 0.5 * (np.asarray(v0_b, dtype=float) + dR @ np.asarray(v1_b, dtype=float))
    return Pose(dR, v * dt_s)


class OdomTracker:
    """Continuous ``odom -> base_link`` and ``map -> odom`` from successive filter outputs.

    :meth:`update` takes each output in stamp order (the filter's own, not a prediction) and
    returns ``(T_map_odom, T_odom_base)``; :meth:`odom_pose` expresses another ``map`` pose of
    ``base_link`` (e.g. the low-latency prediction of the same filter) in ``odom`` with the
    current ``map -> odom``.
    """

    def __init__(self, max_gap_s: float = 1.0) -> None:
        if not max_gap_s > 0.0:
            raise ValueError(f"max_gap_s must be > 0, got {max_gap_s}")
        self.max_gap_ns = int(max_gap_s * _NS)
        self.reset()

    def reset(self, T_odom_base: Pose | None = None) -> None:
        """Start the track again at the next output (at ``T_odom_base``, default: odom = map)."""
        self._start = T_odom_base
        self.T_odom_base: Pose | None = None
        self.T_map_odom: Pose | None = None
        self._last: tuple[int, np.ndarray, np.ndarray] | None = None  # stamp, v_b, w_b
        self._n = 0
        self.restarts = 0

    @property
    def started(self) -> bool:
        return self.T_odom_base is not None

    def update(self, stamp_ns: int, T_map_base: Pose, v_body_mps, w_body_radps) -> tuple[Pose, Pose]:
        v = np.asarray(v_body_mps, dtype=float)
        w = np.asarray(w_body_radps, dtype=float)
        # one sum of everything: NaN/Inf anywhere makes it non-finite (cheap at 100 Hz)
        if not math.isfinite(float(v.sum() + w.sum() + T_map_base.p.sum() + T_map_base.R.sum())):
            raise ValueError("OdomTracker.update: non-finite pose or twist")
        stamp_ns = int(stamp_ns)
        if self._last is not None and stamp_ns < self._last[0]:
            self.reset(self.T_odom_base)  # time went backwards: keep the pose, drop the history
            self.restarts += 1
        if self.T_odom_base is None:
            self.T_odom_base = self._start if self._start is not None else T_map_base
        elif self._last is not None:
            dt_ns = stamp_ns - self._last[0]
            if 0 < dt_ns <= self.max_gap_ns:
                inc = body_increment(self._last[1], self._last[2], v, w, dt_ns / _NS)
                T = self.T_odom_base * inc
                self._n += 1
                R = orthonormalize(T.R) if self._n % 256 == 0 else T.R
                self.T_odom_base = Pose(R, T.p)
        self._last = (stamp_ns, v, w)
        self.T_map_odom = T_map_base * self.T_odom_base.inverse()
        return self.T_map_odom, self.T_odom_base

    def odom_pose(self, T_map_base: Pose) -> Pose:
        """``T_map_base`` in ``odom`` with the current ``map -> odom`` (after an update)."""
        if self.T_map_odom is None:
            raise RuntimeError("OdomTracker.odom_pose before the first update")
        return self.T_map_odom.inverse() * T_map_base


class ContinuousPrediction:
    """The published low-latency ``odom -> base_link`` (the filter's output carried forward over
    the newest IMU samples, ``predict_to_newest_imu``) kept continuous.

    The prediction is the odom pose at the filter's time times the body motion since then, held at
    the filter's body velocity: when an update changes that velocity by dv, the predicted pose
    moves by dv x the prediction horizon (0.1 s idle; up to the 0.5 s cap when a loaded machine
    lets the IMU run ahead of the filter: 2-10 mm at each GNSS update in the frames test, where
    one 10 ms step of the vehicle is 15 mm). Decision: dead-reckon the *published* track itself
    from the published velocities and rates (:func:`body_increment`, output to output) and pull
    it towards the prediction by at most ``pull_mps`` / ``pull_radps`` (the most the track's
    speed and turn rate may differ from the filter's): a difference above ``reset_m`` /
    ``reset_rad`` (a re-initialisation, a gap) is taken at once, counted in ``resets``. Stamps
    not newer than the last published one give ``None`` (nothing to publish: the track's time
    never goes back). Pure: numpy only.
    """

    def __init__(self, max_gap_s: float = 1.0, pull_mps: float = 0.05, pull_radps: float = 0.01,
                 reset_m: float = 1.0, reset_rad: float = 0.2) -> None:
        for name, v in (("max_gap_s", max_gap_s), ("pull_mps", pull_mps), ("pull_radps", pull_radps),
                        ("reset_m", reset_m), ("reset_rad", reset_rad)):
            if not v > 0.0:
                raise ValueError(f"{name} must be > 0, got {v}")
        self.max_gap_ns = int(max_gap_s * _NS)
        self.pull_mps, self.pull_radps = float(pull_mps), float(pull_radps)
        self.reset_m, self.reset_rad = float(reset_m), float(reset_rad)
        self.resets = 0
        self._n = 0
        self.reset()

    def reset(self) -> None:
        """Take the next prediction as it is (after a time jump or a filter restart)."""
        self._last: tuple[int, Pose, np.ndarray, np.ndarray] | None = None  # stamp, pose, v_b, w_b

    def step(self, stamp_ns: int, T_target: Pose, v_body_mps, w_body_radps) -> Pose | None:
        """The odom pose to publish at ``stamp_ns`` for the prediction ``T_target`` (in odom)."""
        v = np.asarray(v_body_mps, dtype=float)
        w = np.asarray(w_body_radps, dtype=float)
        stamp_ns = int(stamp_ns)
        last = self._last
        if last is not None and stamp_ns <= last[0]:
            return None
        T = T_target
        if last is not None and stamp_ns - last[0] > self.max_gap_ns:
            self.resets += 1  # a gap: taken at once too (counted: the node reports it, issue 16)
        elif last is not None:
            dt = (stamp_ns - last[0]) / _NS
            T_dr = last[1] * body_increment(last[2], last[3], v, w, dt)
            E = T_dr.inverse() * T_target  # the prediction in the dead-reckoned body axes
            e_p, e_r = E.p, log_so3(E.R)
            n_p, n_r = float(np.linalg.norm(e_p)), float(np.linalg.norm(e_r))
            if n_p > self.reset_m or n_r > self.reset_rad:
                self.resets += 1
            else:
                a_p = 1.0 if n_p <= self.pull_mps * dt else self.pull_mps * dt / n_p
                a_r = 1.0 if n_r <= self.pull_radps * dt else self.pull_radps * dt / n_r
                T = T_dr * Pose(exp_so3(a_r * e_r), a_p * e_p)
                # re-orthonormalised every 256 outputs, as OdomTracker does (issue 18: an SVD
                # per output was the node's largest per-output cost after the messages; a
                # product of rotations drifts from SO(3) by ~1e-16 a step)
                self._n += 1
                if self._n % 256 == 0:
                    T = Pose(orthonormalize(T.R), T.p)
        self._last = (stamp_ns, T, v, w)
        return T


def nav_at_map_pose(datum_rad: tuple[float, float, float], p_map_m, C_bm, like=None):
    """The filter's nominal state with ``base_link`` at ``p_map_m`` (map ENU at the datum) and
    attitude ``C_bm`` (base_link -> map), for ``set_pose``: velocity and biases are those of
    ``like`` (a running filter's :class:`~.ins.NavState`: the vehicle keeps moving) or zero.

    The map axes are the ENU axes at the datum; the filter's are ENU at its own position, a
    rotation of a few microradians per 100 m away (taken into account, so the filter's
    :meth:`~.fusion.LooseFusion.output` gives back exactly this pose).
    """
    from . import earth
    from .ins import NavState

    lat0, lon0, h0 = datum_rad
    p = np.asarray(p_map_m, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)) or not np.all(np.isfinite(C_bm)):
        raise ValueError("set_pose: position and orientation must be finite")
    lat, lon, h = (float(v) for v in earth.enu_to_geodetic(p, lat0, lon0, h0))
    C_em = earth.rot_ecef_to_enu(lat0, lon0)
    C_ne = earth.rot_ecef_to_enu(lat, lon).T  # local ENU -> ECEF
    C_nm = C_em @ C_ne  # local ENU -> map
    C_bn = C_nm.T @ np.asarray(C_bm, dtype=float)
    if like is None:
        return NavState(lat, lon, h, np.zeros(3), C_bn)
    # the velocity keeps its direction relative to the body (the vehicle moves the way it faces)
    v_b = like.C_bn.T @ like.v_enu_mps
    return NavState(lat, lon, h, C_bn @ v_b, C_bn, like.b_a_mps2.copy(), like.b_g_radps.copy())
