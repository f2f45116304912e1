"""A simulated urban car drive with what the unseen recording of issue 15 has.

:func:`make_drive` (:class:`DriveConfig`, everything parametrised and seeded) builds:

* **The route.** A standstill with the engine running (``standstill_s``, 40 s), then a seeded
  sequence of cruises (up to ``max_speed_mps``, 15 m/s), 90 deg turns at intersections and
  curves in both directions, stops (``stop_s``) and one reverse manoeuvre (backing into a
  parking space and pulling out again; ``reverse_first``: backing out of one right after the
  standstill). The car never moves sideways: body yaw = course (course + 180 deg reversing) and
  yaw rate = signed speed x path curvature, so there is no turning on the spot. Speed and
  curvature change along raised-cosine (smoothstep) ramps, so the acceleration is continuous.
  Flat road; the body pitches and rolls on its suspension (``suspension_pitch_deg_per_mps2``,
  ``suspension_roll_deg_per_mps2``): squat/dive ``pitch = -k_p a_long`` (0.5 deg per m/s^2,
  measured on the comma2k19 car against its reference orientation) and roll out of a turn
  ``roll = k_r a_lat`` (0.4 deg per m/s^2, a saloon's 4 deg/g). So the body's vertical velocity
  is ``-v sin(pitch)`` while the car accelerates or brakes, as on a real car: a filter that
  takes "no vertical body velocity" as exact meets here what it meets on a real recording.
* **Exact kinematics.** Speed and curvature are integrated on a 200 Hz grid into heading and
  ENU position; a cubic spline through the positions *is* the trajectory, with velocity and
  acceleration its exact derivatives, and the heading a spline with its derivative as yaw rate
  (:class:`~.simulate.Trajectory`). The ideal IMU then comes from
  :func:`~.simulate.ideal_imu` (ECEF, J2 gravity, Earth rate), independent of the
  filter's mechanisation.
* **The IMU** (:class:`ImuSpec`, defaults of the ICM-456xx class): datasheet white noise
  (ICM-45686: gyro 3.8 mdps/sqrt(Hz) = 6.6e-5 rad/s/sqrt(Hz), accel 70 ug/sqrt(Hz) = 6.9e-4
  m/s^2/sqrt(Hz)) and bias instability as first-order Gauss-Markov biases (assumed 10 deg/h and
  0.5 mg, tau 1000 s: the class figure, the datasheet gives none) through
  :func:`~.simulate.corrupt_imu`; turn-on biases of the issue's size (0.003 rad/s z gyro,
  0.14 m/s^2 z accel; x/y 0.002 rad/s, 0.08 m/s^2) with random signs and magnitudes (x U(0.5,
  1.5)) and, with ``permute_axes``, randomly permuted axes; engine vibration (:class:`Vibration`);
  optional spikes. 100 Hz, jitter-free stamps, in ``base_link`` (FLU). The message covariances
  are what a driver fills from the datasheet: per-sample variance = density^2 x rate.
* **The fixes.** 1 Hz RTK fixes of an antenna ``lever_arm_m`` (a few cm) from the IMU, white
  noise of ``fix_std_m`` (1 cm horizontal, 2 cm vertical), NavSatFix covariance type 2
  (diagonal known), status GBAS_FIX (RTK).

Options: a moving start (``start_s``: the recording begins that far into the drive), GNSS
outages in the bag (``fix_outages``), IMU spikes (``spike_rate``, ``gyro_spike_radps`` ...),
other seeds and noise levels. :func:`write_drive` writes the drive as a rosbag2 MCAP bag with
**only** ``/imu/data`` and ``/gps/fix``, and the truth beside it: a bag with ``/reference/fix``
(``base_link``, what ``/gps/filtered`` estimates) at the IMU stamps, which ``mwcv eval-fusion``
and :mod:`.score` read, and ``truth.npz`` (every array of :class:`Drive`).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from ..core import earth
from .simulate import ImuErrorModel, Trajectory, corrupt_imu, gnss_fixes, ideal_imu, \
    truth_many

from mwcv_msgs_py.units import NS_PER_S as _NS
STATUS_GBAS_FIX = 2  # NavSatStatus.STATUS_GBAS_FIX: RTK (as the walk importer marks Q=1/2)
SERVICE_GPS_GALILEO = 1 | 8
COV_TYPE_DIAGONAL_KNOWN = 2


@dataclass
class Vibration:
    """Engine vibration added to the IMU: a firing-frequency harmonic (and its second harmonic,
    aliased at 100 Hz) plus broadband white noise.

    ``gyro_std_radps``/``accel_std_mps2`` are the per-axis standard deviations at rest (engine
    idling): the issue's "at rest the gyro std is up to 0.05 rad/s and the accelerometer std up
    to 0.13 m/s^2". ``harmonic_share`` of the variance is in the harmonics (4:1 between first
    and second), the rest broadband. The firing frequency is ``idle_hz`` at rest (a four-
    cylinder at 800 rpm: 26.7 Hz) and rises by ``hz_per_mps`` with speed up to ``max_hz``;
    the amplitude grows by ``speed_gain`` x speed/15 m/s (road and engine load).
    """

    gyro_std_radps: tuple = (0.03, 0.05, 0.02)
    accel_std_mps2: tuple = (0.09, 0.07, 0.13)
    harmonic_share: float = 0.7
    idle_hz: float = 26.7
    hz_per_mps: float = 1.2
    max_hz: float = 45.0
    speed_gain: float = 0.5


@dataclass
class ImuSpec:
    """Consumer MEMS IMU of the TDK ICM-456xx class (module docstring for the sources).

    ``gyro_noise_density``/``accel_noise_density`` [rad/s/sqrt(Hz)], [m/s^2/sqrt(Hz)] also fill
    the message covariances (x rate). Bias instability as Gauss-Markov sigma and tau. Turn-on
    biases: per-axis magnitudes x U(1 - spread, 1 + spread), random sign;
    ``gyro_z_turn_on_radps`` (if set) fixes the z gyro turn-on bias exactly (sign included).
    """

    gyro_noise_density: float = 6.6e-5
    accel_noise_density: float = 6.9e-4
    gyro_bias_instability_radps: float = math.radians(10.0) / 3600.0
    accel_bias_instability_mps2: float = 0.5e-3 * earth.G0_MPS2
    bias_tau_s: float = 1000.0
    gyro_turn_on_radps: tuple = (0.002, 0.002, 0.003)
    accel_turn_on_mps2: tuple = (0.08, 0.08, 0.14)
    turn_on_spread: float = 0.5
    permute_axes: bool = False
    gyro_z_turn_on_radps: float | None = None
    noise_scale: float = 1.0  # multiplies both white noise densities (other noise levels)


@dataclass
class DriveConfig:
    """Everything of a simulated drive (module docstring); ``seed`` makes it reproducible."""

    seed: int = 0
    duration_s: float = 600.0  # from the start of the standstill to the end of the recording
    standstill_s: float = 40.0
    start_s: float = 0.0  # moving start: the recording begins this far into the drive
    max_speed_mps: float = 15.0
    min_cruise_speed_mps: float = 7.0
    turn_speed_mps: float = 5.0
    turn_radius_m: float = 12.0
    accel_mps2: tuple = (1.0, 2.0)  # range of the mean acceleration of a speed change
    stop_s: tuple = (4.0, 15.0)  # range of a stop's duration
    reverse: bool = True  # one reverse manoeuvre mid-drive
    reverse_first: bool = False  # ... or backing out of a parking space after the standstill
    reverse_speed_mps: float = 2.0
    reverse_after_s: float | None = None  # force the mid-drive reverse at this time (stop first)
    initial_heading_deg: float | None = None  # ENU yaw at the start; None: random
    suspension_pitch_deg_per_mps2: float = 0.5  # squat/dive: pitch = -k a_long (module doc)
    suspension_roll_deg_per_mps2: float = 0.4  # body roll out of a turn: roll = k a_lat
    imu_rate_hz: float = 100.0
    fix_rate_hz: float = 1.0
    fix_std_m: tuple = (0.01, 0.01, 0.02)  # ENU sigmas of the RTK fixes
    lever_arm_m: tuple = (0.04, -0.03, 0.05)  # antenna in base_link (FLU) [m]
    fix_outages: list = field(default_factory=list)  # [(start_s, len_s)] from the bag start
    spike_rate: float = 0.0  # share of IMU samples with a spike
    gyro_spike_radps: float = 5.0  # size of a gyro spike (random axis and sign)
    accel_spike_mps2: float = 0.0  # size of an accelerometer spike (0: none)
    lat_deg: float = 43.9
    lon_deg: float = -78.9
    h_m: float = 100.0
    t0_ns: int = 1_767_225_618 * _NS  # 2026-01-01 00:00:00 UTC on the GPS scale (+18 s)
    imu: ImuSpec = field(default_factory=ImuSpec)
    vibration: Vibration = field(default_factory=Vibration)

    def with_(self, **kw) -> "DriveConfig":
        """A copy with fields replaced; ``imu=dict(...)``/``vibration=dict(...)`` update those."""
        for k in ("imu", "vibration"):
            if isinstance(kw.get(k), dict):
                kw[k] = replace(getattr(self, k), **kw[k])
        return replace(self, **kw)


@dataclass
class Route:
    """Speed and curvature knots (smoothstep between them) and the events, sim time [s]."""

    speed_knots: list  # [(t, v)] signed speed [m/s]
    kappa_knots: list  # [(t, kappa)] path curvature [1/m] (yaw rate = v kappa)
    events: list  # [(t_start, t_end, name)]


def _smooth_knots(knots, t):
    """Piecewise smoothstep interpolation of ``[(t_i, x_i)]`` at ``t``: value and derivative."""
    tk = np.array([k[0] for k in knots])
    xk = np.array([k[1] for k in knots])
    j = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
    dt = np.maximum(tk[j + 1] - tk[j], 1e-12)
    u = np.clip((t - tk[j]) / dt, 0.0, 1.0)
    dx = xk[j + 1] - xk[j]
    x = xk[j] + dx * u * u * (3.0 - 2.0 * u)
    dxdt = np.where((t >= tk[j]) & (t <= tk[j + 1]), dx * 6.0 * u * (1.0 - u) / dt, 0.0)
    return x, dxdt


def plan_route(cfg: DriveConfig, rng: np.random.Generator) -> Route:
    """The seeded urban route (module docstring): knots of speed and curvature, and events."""
    sk: list = [(0.0, 0.0), (cfg.standstill_s, 0.0)]
    kk: list = [(0.0, 0.0), (cfg.standstill_s, 0.0)]
    ev: list = [(0.0, cfg.standstill_s, "standstill")]
    t, v = cfg.standstill_s, 0.0
    end = cfg.duration_s

    def hold(T, name=None):
        nonlocal t
        if name:
            ev.append((t, t + T, name))
        t += T
        sk.append((t, v))
        kk.append((t, 0.0))

    def speed_to(v1, name=None):
        nonlocal t, v
        a = rng.uniform(*cfg.accel_mps2)
        T = max(abs(v1 - v) / a, 1.0)
        if name:
            ev.append((t, t + T, name))
        t += T
        v = v1
        sk.append((t, v))
        kk.append((t, 0.0))

    def turn(angle_rad, radius_m, name):
        nonlocal t
        k = math.copysign(1.0 / radius_m, angle_rad)
        tr = 1.5
        th = abs(angle_rad) / (abs(v) / radius_m) - tr
        if th < 0.0:
            tr, th = abs(angle_rad) / (abs(v) / radius_m), 0.0
        ev.append((t, t + 2 * tr + th, name))
        kk.extend([(t + tr, k), (t + tr + th, k), (t + 2 * tr + th, 0.0)])
        t += 2 * tr + th
        sk.append((t, v))

    def stop():
        speed_to(0.0, "braking")
        hold(rng.uniform(*cfg.stop_s), "stop")

    def reverse_manoeuvre():
        speed_to(-cfg.reverse_speed_mps, "reversing")
        turn(math.copysign(math.radians(rng.uniform(60, 90)), rng.choice([-1, 1])), 6.0,
             "reverse turn")
        hold(rng.uniform(1.0, 3.0), "reversing")
        speed_to(0.0, "braking")
        hold(rng.uniform(2.0, 5.0), "stop")

    if cfg.reverse_first:
        reverse_manoeuvre()
    reversed_ = cfg.reverse_first
    margin = 25.0  # room for the final stop
    while t < end - margin:
        r = rng.uniform()
        if cfg.reverse and not reversed_ and cfg.reverse_after_s is not None and \
                t >= cfg.reverse_after_s and v != 0.0:
            stop()
            reverse_manoeuvre()
            reversed_ = True
        elif v == 0.0:
            speed_to(rng.uniform(cfg.min_cruise_speed_mps, cfg.max_speed_mps), "accelerating")
        elif r < 0.35:  # intersection: slow down, turn 90 deg left or right
            speed_to(cfg.turn_speed_mps, "slowing")
            turn(math.copysign(math.pi / 2, rng.choice([-1, 1])),
                 cfg.turn_radius_m * rng.uniform(0.8, 1.3), "turn 90")
            speed_to(rng.uniform(cfg.min_cruise_speed_mps, cfg.max_speed_mps), "accelerating")
        elif r < 0.55:  # a curve at speed
            turn(math.radians(rng.uniform(20, 60)) * rng.choice([-1, 1]),
                 rng.uniform(60.0, 150.0), "curve")
        elif r < 0.75:
            stop()
            if cfg.reverse and not reversed_ and cfg.reverse_after_s is None and \
                    t > cfg.standstill_s + 0.4 * (end - cfg.standstill_s):
                reverse_manoeuvre()
                reversed_ = True
        else:
            hold(rng.uniform(5.0, 20.0), "cruise")
            if rng.uniform() < 0.5:
                speed_to(rng.uniform(cfg.min_cruise_speed_mps, cfg.max_speed_mps),
                         "speed change")
    if v != 0.0:
        stop()
    if t < end + 1.0:
        hold(end + 1.0 - t, "stop")
    return Route(sk, kk, ev)


def route_trajectory(cfg: DriveConfig, route: Route, grid_hz: float = 200.0) -> Trajectory:
    """Integrate the route into an exact spline :class:`Trajectory` (module docstring)."""
    T = route.speed_knots[-1][0]
    tg = np.arange(0.0, T + 1e-9, 1.0 / grid_hz)
    v, a_long = _smooth_knots(route.speed_knots, tg)
    kap, _ = _smooth_knots(route.kappa_knots, tg)
    r = v * kap
    # suspension (module docstring): body pitch/roll from the longitudinal/lateral acceleration
    sr = CubicSpline(tg, math.radians(cfg.suspension_roll_deg_per_mps2) * v * r)
    spt = CubicSpline(tg, -math.radians(cfg.suspension_pitch_deg_per_mps2) * a_long)
    dsr, dspt = sr.derivative(1), spt.derivative(1)
    dt = np.diff(tg)
    yaw0 = math.radians(cfg.initial_heading_deg) if cfg.initial_heading_deg is not None else \
        float(np.random.default_rng([cfg.seed, 7]).uniform(-math.pi, math.pi))
    yaw = yaw0 + np.r_[0.0, np.cumsum(0.5 * (r[1:] + r[:-1]) * dt)]
    ve, vn = v * np.cos(yaw), v * np.sin(yaw)
    e = np.r_[0.0, np.cumsum(0.5 * (ve[1:] + ve[:-1]) * dt)]
    n = np.r_[0.0, np.cumsum(0.5 * (vn[1:] + vn[:-1]) * dt)]
    sp = CubicSpline(tg, np.stack([e, n, np.zeros_like(e)], axis=1), axis=0)
    sy = CubicSpline(tg, yaw)
    dsp, ddsp, dsy = sp.derivative(1), sp.derivative(2), sy.derivative(1)

    return Trajectory(pos=lambda t: sp(t), vel=lambda t: dsp(t), acc=lambda t: ddsp(t),
                      rpy=lambda t: np.stack([sr(t), spt(t), sy(t)], axis=1),
                      rpy_rate=lambda t: np.stack([dsr(t), dspt(t), dsy(t)], axis=1),
                      datum_lat_rad=math.radians(cfg.lat_deg),
                      datum_lon_rad=math.radians(cfg.lon_deg), datum_h_m=cfg.h_m)


def vibration(cfg: DriveConfig, t: np.ndarray, speed: np.ndarray, rng: np.random.Generator):
    """Engine vibration samples (gyro, accel) (N, 3) at times ``t`` (:class:`Vibration`)."""
    vb = cfg.vibration
    f = np.minimum(vb.idle_hz + vb.hz_per_mps * np.abs(speed), vb.max_hz)
    phase = 2.0 * math.pi * np.r_[0.0, np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(t))]
    gain = 1.0 + vb.speed_gain * np.abs(speed) / 15.0
    out = []
    for std in (vb.gyro_std_radps, vb.accel_std_mps2):
        std = np.asarray(std, dtype=float)
        h = vb.harmonic_share
        a1 = np.sqrt(2.0 * 0.8 * h) * std  # sinusoid amplitude: variance a^2 / 2
        a2 = np.sqrt(2.0 * 0.2 * h) * std
        p1, p2 = rng.uniform(0, 2 * math.pi, 3), rng.uniform(0, 2 * math.pi, 3)
        x = a1 * np.sin(phase[:, None] + p1) + a2 * np.sin(2.0 * phase[:, None] + p2)
        x += rng.normal(size=(len(t), 3)) * np.sqrt(1.0 - h) * std
        out.append(x * gain[:, None])
    return out[0], out[1]


def turn_on_biases(spec: ImuSpec, rng: np.random.Generator):
    """Turn-on gyro [rad/s] and accelerometer [m/s^2] biases (3,) each (:class:`ImuSpec`)."""
    res = []
    for mag in (spec.gyro_turn_on_radps, spec.accel_turn_on_mps2):
        m = np.asarray(mag, dtype=float) * rng.uniform(1 - spec.turn_on_spread,
                                                       1 + spec.turn_on_spread, 3)
        m = m * rng.choice([-1.0, 1.0], 3)
        if spec.permute_axes:
            m = m[rng.permutation(3)]
        res.append(m)
    if spec.gyro_z_turn_on_radps is not None:
        res[0][2] = spec.gyro_z_turn_on_radps
    return res[0], res[1]


@dataclass
class Drive:
    """A generated drive: the recorded samples (from ``start_s`` on) and the truth.

    Times ``t_s`` are sim time [s] (0 = start of the standstill); bag stamps are
    ``t0_ns + round(t_s * 1e9)``. Truth at every IMU sample: ``base_link`` geodetic position,
    ENU velocity, ZYX roll/pitch/yaw, the biases in the samples and the vibration added.
    """

    config: DriveConfig
    route: Route
    traj: Trajectory
    t_s: np.ndarray
    omega_radps: np.ndarray
    accel_mps2: np.ndarray
    omega_ideal_radps: np.ndarray
    accel_ideal_mps2: np.ndarray
    b_g_radps: np.ndarray  # total true gyro bias (turn-on + instability) (N, 3)
    b_a_mps2: np.ndarray
    vib_gyro_radps: np.ndarray
    vib_accel_mps2: np.ndarray
    spikes: np.ndarray  # bool (N,)
    truth_lat_deg: np.ndarray
    truth_lon_deg: np.ndarray
    truth_h_m: np.ndarray
    truth_v_enu_mps: np.ndarray
    truth_rpy_rad: np.ndarray
    fix_t_s: np.ndarray
    fix_lat_deg: np.ndarray
    fix_lon_deg: np.ndarray
    fix_alt_m: np.ndarray
    fix_cov_enu_m2: np.ndarray  # 3x3

    def stamp_ns(self, t_s) -> np.ndarray:
        return self.config.t0_ns + np.round(np.asarray(t_s) * _NS).astype(np.int64)

    @property
    def imu_var(self) -> tuple[float, float]:
        """Per-sample variances a driver writes from the datasheet densities (gyro, accel)."""
        s, r = self.config.imu, self.config.imu_rate_hz
        return (s.gyro_noise_density * s.noise_scale) ** 2 * r, \
            (s.accel_noise_density * s.noise_scale) ** 2 * r

    def motion_start_s(self, speed_mps: float = 0.5) -> float:
        """Sim time the car first exceeds ``speed_mps``."""
        sp = np.hypot(self.truth_v_enu_mps[:, 0], self.truth_v_enu_mps[:, 1])
        k = np.flatnonzero(sp > speed_mps)
        return float(self.t_s[k[0]]) if len(k) else math.inf

    def reference(self, rate_hz: float | None = 10.0):
        """Reference track for :mod:`.score`: (stamps [ns], lat/lon/alt (N, 3) [deg, deg, m])
        of ``base_link`` at ``rate_hz`` (a subset of the IMU stamps; None: every sample)."""
        step = 1 if rate_hz is None else max(1, int(round(self.config.imu_rate_hz / rate_hz)))
        sl = slice(0, None, step)
        return self.stamp_ns(self.t_s[sl]), np.stack(
            [self.truth_lat_deg[sl], self.truth_lon_deg[sl], self.truth_h_m[sl]], axis=1)

    def messages(self, frame_imu: str | None = None):
        """``(topic, t_rx_ns, msg)`` in receive (= stamp) order, as ``mwcv fuse`` reads a bag:
        ``/imu/data`` then ``/gps/fix`` at equal stamps."""
        from mwcv_msgs_py import contract as C

        from .. import msgconv as M

        frame_imu = frame_imu or C.FRAME_BASE
        gv, av = self.imu_var
        ti, tf = self.stamp_ns(self.t_s), self.stamp_ns(self.fix_t_s)
        items = [(int(t), 0, k) for k, t in enumerate(ti)] + \
                [(int(t), 1, k) for k, t in enumerate(tf)]
        items.sort()
        out = []
        for t, kind, k in items:
            if kind == 0:
                out.append((C.IMU.name, t, M.imu_msg(t, frame_imu, self.omega_radps[k],
                                                     self.accel_mps2[k], (gv,) * 3, (av,) * 3)))
            else:
                out.append((C.GPS_FIX.name, t, M.navsatfix_msg(
                    t, C.GPS_FIX.frame_id, self.fix_lat_deg[k], self.fix_lon_deg[k],
                    self.fix_alt_m[k], self.fix_cov_enu_m2, COV_TYPE_DIAGONAL_KNOWN,
                    STATUS_GBAS_FIX, SERVICE_GPS_GALILEO)))
        return out


def drive_rngs(seed: int) -> list:
    """The six independent generators of a drive (route, IMU noise, vibration, turn-on biases,
    fixes, spikes): changing one option never reshuffles the others' draws."""
    return [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(6)]


def make_drive(cfg: DriveConfig | None = None) -> Drive:
    """Generate a drive (module docstring). Deterministic in ``cfg`` (``cfg.seed``)."""
    cfg = cfg or DriveConfig()
    if not 0.0 <= cfg.start_s < cfg.duration_s:
        raise ValueError(f"start_s must be in [0, duration_s), got {cfg.start_s}")
    r_route, r_imu, r_vib, r_bias, r_fix, r_spk = drive_rngs(cfg.seed)
    route = plan_route(cfg, r_route)
    traj = route_trajectory(cfg, route)
    dt = 1.0 / cfg.imu_rate_hz
    t_all = np.arange(0, int(math.floor(cfg.duration_s * cfg.imu_rate_hz)) + 1) * dt
    w, f = ideal_imu(traj, t_all)
    s = cfg.imu
    model = ImuErrorModel(accel_noise_density=s.accel_noise_density * s.noise_scale,
                          gyro_noise_density=s.gyro_noise_density * s.noise_scale,
                          accel_bias_std=s.accel_bias_instability_mps2,
                          accel_bias_tau_s=s.bias_tau_s,
                          gyro_bias_std=s.gyro_bias_instability_radps,
                          gyro_bias_tau_s=s.bias_tau_s, accel_bias_init_std=0.0,
                          gyro_bias_init_std=0.0)
    wm, fm, bg, ba = corrupt_imu(w, f, t_all, model, r_imu)
    bg0, ba0 = turn_on_biases(s, r_bias)
    bg, ba = bg + bg0, ba + ba0
    vel = traj.vel(t_all)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    vg, va = vibration(cfg, t_all, speed, r_vib)
    wm = wm + bg0 + vg
    fm = fm + ba0 + va
    spikes = np.zeros(len(t_all), dtype=bool)
    if cfg.spike_rate > 0.0:
        spikes = r_spk.uniform(size=len(t_all)) < cfg.spike_rate
        ks = np.flatnonzero(spikes)
        if cfg.gyro_spike_radps:
            wm[ks, r_spk.integers(0, 3, len(ks))] += cfg.gyro_spike_radps * r_spk.choice(
                [-1.0, 1.0], len(ks))
        if cfg.accel_spike_mps2:
            fm[ks, r_spk.integers(0, 3, len(ks))] += cfg.accel_spike_mps2 * r_spk.choice(
                [-1.0, 1.0], len(ks))
    keep = t_all >= cfg.start_s - 1e-9
    lat, lon, h, v_enu, C = truth_many(traj, t_all[keep])
    rpy = np.stack([np.arctan2(C[:, 2, 1], C[:, 2, 2]), -np.arcsin(np.clip(C[:, 2, 0], -1, 1)),
                    np.arctan2(C[:, 1, 0], C[:, 0, 0])], axis=1)
    tf = np.arange(math.ceil(cfg.start_s * cfg.fix_rate_hz),
                   math.floor(cfg.duration_s * cfg.fix_rate_hz) + 1) / cfg.fix_rate_hz
    tf = tf[tf >= cfg.start_s - 1e-9]
    for a, ln in cfg.fix_outages:  # from the bag (recording) start, like mwcv fuse --outage
        rel = tf - cfg.start_s
        tf = tf[~((rel >= a) & (rel < a + ln))]
    la, lo, al, R = gnss_fixes(traj, tf, cfg.fix_std_m, r_fix, cfg.lever_arm_m)
    return Drive(cfg, route, traj, t_all[keep], wm[keep], fm[keep], w[keep], f[keep], bg[keep],
                 ba[keep], vg[keep], va[keep], spikes[keep], np.degrees(lat), np.degrees(lon), h,
                 v_enu, rpy, tf, la, lo, al, R)


def _config_json(cfg: DriveConfig) -> str:
    return json.dumps(asdict(cfg))


def write_drive(drive: Drive, out_dir: str | Path) -> dict:
    """Write ``out_dir/drive`` (rosbag2 MCAP: ``/imu/data`` and ``/gps/fix`` only),
    ``out_dir/truth`` (``/reference/fix`` of ``base_link`` at every IMU stamp) and
    ``out_dir/truth.npz``. Refuses an existing ``out_dir/drive``. Returns the paths."""
    from mwcv_msgs_py import contract as C
    from mwcv_msgs_py.bag import BagWriter

    from .. import msgconv as M

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"mwcv_sim_drive": _config_json(drive.config)}
    with BagWriter(out / "drive", custom_data=meta) as bw:
        for topic in (C.IMU, C.GPS_FIX):
            bw.add_topic(topic.name, topic.type, topic.qos)
        for topic, t, msg in drive.messages():
            bw.write(topic, t, msg)
    t_ref, lla = drive.reference(None)
    with BagWriter(out / "truth", custom_data=meta) as bw:
        bw.add_topic(C.REFERENCE_FIX.name, C.REFERENCE_FIX.type, C.REFERENCE_FIX.qos)
        for t, (la, lo, al) in zip(t_ref, lla):
            bw.write(C.REFERENCE_FIX.name, int(t), M.navsatfix_msg(
                int(t), C.FRAME_BASE, la, lo, al, None, 0, STATUS_GBAS_FIX, SERVICE_GPS_GALILEO))
    arrays = {k: v for k, v in vars(drive).items() if isinstance(v, np.ndarray)}
    np.savez_compressed(out / "truth.npz", stamp_ns=drive.stamp_ns(drive.t_s),
                        fix_stamp_ns=drive.stamp_ns(drive.fix_t_s), config=_config_json(
                            drive.config), **arrays)
    return {"drive": out / "drive", "truth": out / "truth", "npz": out / "truth.npz"}


def main(argv=None) -> int:
    """``python -m mwcv_localization.testing.drive OUT_DIR [--seed N] [--duration S]
    [--start S] [--spikes RATE] [--gyro-z-bias RADPS] [--reverse-first]``: write a drive."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m mwcv_localization.testing.drive",
                                 description="Write a simulated urban car drive (issue 15) as "
                                             "OUT_DIR/drive (bag), OUT_DIR/truth (bag), "
                                             "OUT_DIR/truth.npz.")
    ap.add_argument("out_dir")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=600.0, metavar="S")
    ap.add_argument("--start", type=float, default=0.0, metavar="S",
                    help="moving start: the recording begins S s into the drive")
    ap.add_argument("--spikes", type=float, default=0.0, metavar="RATE",
                    help="share of IMU samples with a 5 rad/s gyro spike")
    ap.add_argument("--gyro-z-bias", type=float, default=None, metavar="RADPS")
    ap.add_argument("--reverse-first", action="store_true")
    ap.add_argument("--noise-scale", type=float, default=1.0)
    a = ap.parse_args(argv)
    cfg = DriveConfig(seed=a.seed, duration_s=a.duration, start_s=a.start, spike_rate=a.spikes,
                      reverse_first=a.reverse_first).with_(
        imu=dict(gyro_z_turn_on_radps=a.gyro_z_bias, noise_scale=a.noise_scale))
    d = make_drive(cfg)
    paths = write_drive(d, a.out_dir)
    print(json.dumps({k: str(v) for k, v in paths.items()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
