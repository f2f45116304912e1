"""Trajectory -> ideal IMU and GNSS measurements, for tests and offline experiments.

Independent of the mechanisation on purpose: the IMU is generated in the Earth-centred
Earth-fixed frame from the trajectory's analytic position, velocity and acceleration, with a
J2 gravitation model plus the centrifugal term (not WGS-84 normal gravity), and the body rates
from Euler-angle rates. The mechanisation (:mod:`..core.ins`) works in the local-level ENU frame with
normal gravity, so feeding it this IMU and comparing with :func:`truth` checks one against the
other.

A trajectory lives in the tangent plane (ENU) at a datum: ``pos(t)``, ``vel(t)``, ``acc(t)``
[m, m/s, m/s^2] and the body attitude relative to that fixed tangent frame as ZYX Euler angles
and their rates. Noise models follow the filter's: white noise densities and first-order
Gauss-Markov biases (thesis eq. 6-26), sampled exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core import earth
from ..core.ins import NavState
from ..core.rotation import rpy_to_dcm

Vec = Callable[[np.ndarray], np.ndarray]


@dataclass
class Trajectory:
    """Analytic trajectory in the tangent plane at a datum.

    Each callable takes a time array ``t`` (N,) [s] and returns (N, 3). ``rpy``/``rpy_rate``
    are ZYX Euler angles of ``base_link`` w.r.t. the datum's ENU axes [rad] and their rates
    [rad/s].
    """

    pos: Vec
    vel: Vec
    acc: Vec
    rpy: Vec
    rpy_rate: Vec
    datum_lat_rad: float
    datum_lon_rad: float
    datum_h_m: float


def _heading_from_velocity(vel: Vec, acc: Vec):
    def rpy(t):
        v = vel(t)
        return np.stack([np.zeros(len(t)), np.zeros(len(t)), np.arctan2(v[:, 1], v[:, 0])], axis=1)

    def rpy_rate(t):
        v, a = vel(t), acc(t)
        sp2 = v[:, 0] ** 2 + v[:, 1] ** 2
        r = (v[:, 0] * a[:, 1] - v[:, 1] * a[:, 0]) / sp2
        return np.stack([np.zeros(len(t)), np.zeros(len(t)), r], axis=1)

    return rpy, rpy_rate


def stationary(lat_deg: float = 43.9, lon_deg: float = -78.9, h_m: float = 100.0,
               rpy_rad=(0.02, -0.03, 0.7)) -> Trajectory:
    """A body at rest with a fixed attitude (default near UOIT, Oshawa, where the thesis was)."""
    rpy0 = np.asarray(rpy_rad, dtype=float)

    def zero(t):
        return np.zeros((len(t), 3))

    return Trajectory(zero, zero, zero, lambda t: np.tile(rpy0, (len(t), 1)), zero,
                      math.radians(lat_deg), math.radians(lon_deg), h_m)


def circle(radius_m: float = 50.0, speed_mps: float = 10.0, lat_deg: float = 43.9,
           lon_deg: float = -78.9, h_m: float = 100.0) -> Trajectory:
    """Counter-clockwise circle at constant speed starting at the datum heading north.

    The body x axis is tangent to the path (yaw = course), roll = pitch = 0 in the tangent plane.
    """
    R, w = radius_m, speed_mps / radius_m

    def pos(t):
        th = w * t
        return np.stack([R * np.cos(th) - R, R * np.sin(th), np.zeros_like(t)], axis=1)

    def vel(t):
        th = w * t
        return np.stack([-R * w * np.sin(th), R * w * np.cos(th), np.zeros_like(t)], axis=1)

    def acc(t):
        th = w * t
        return np.stack([-R * w * w * np.cos(th), -R * w * w * np.sin(th), np.zeros_like(t)],
                        axis=1)

    def rpy(t):
        return np.stack([np.zeros_like(t), np.zeros_like(t), w * t + math.pi / 2], axis=1)

    def rpy_rate(t):
        return np.stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, w)], axis=1)

    return Trajectory(pos, vel, acc, rpy, rpy_rate, math.radians(lat_deg), math.radians(lon_deg),
                      h_m)


def figure_eight(a_m: float = 80.0, b_m: float = 40.0, period_s: float = 60.0,
                 climb_mps: float = 0.0, lat_deg: float = 43.9, lon_deg: float = -78.9,
                 h_m: float = 100.0) -> Trajectory:
    """Lissajous figure eight ``x = a sin(w t)``, ``y = b sin(2 w t)``, heading along the path.

    Speed varies between ~a w and ~sqrt(a^2 + 4 b^2) w and never reaches zero; turns in both
    directions make attitude and biases observable from position fixes.
    """
    w = 2.0 * math.pi / period_s

    def pos(t):
        return np.stack([a_m * np.sin(w * t), b_m * np.sin(2 * w * t), climb_mps * t], axis=1)

    def vel(t):
        return np.stack([a_m * w * np.cos(w * t), 2 * b_m * w * np.cos(2 * w * t),
                         np.full_like(t, climb_mps)], axis=1)

    def acc(t):
        return np.stack([-a_m * w * w * np.sin(w * t), -4 * b_m * w * w * np.sin(2 * w * t),
                         np.zeros_like(t)], axis=1)

    rpy, rpy_rate = _heading_from_velocity(vel, acc)
    return Trajectory(pos, vel, acc, rpy, rpy_rate, math.radians(lat_deg), math.radians(lon_deg),
                      h_m)


def standstill_then_drive(heading_rad: float = 0.5, t_still_s: float = 5.0,
                          ramp_s: float = 4.0, speed_mps: float = 5.0, turn_radps: float = 0.1,
                          t_turn_s: float = 15.0, lat_deg: float = 43.9, lon_deg: float = -78.9,
                          h_m: float = 100.0) -> Trajectory:
    """Still for ``t_still_s``, then a smooth (raised-cosine) acceleration to ``speed_mps``
    along ``heading_rad`` (ENU yaw), straight until ``t_turn_s``, then a constant-rate turn.

    The start the self-initialisation is designed for: static levelling, heading from the
    GNSS course once moving. Acceleration is continuous; yaw follows the path.
    """
    a_max = speed_mps / ramp_s  # mean acceleration of the ramp
    t1 = t_still_s + ramp_s
    s1 = 0.5 * speed_mps * ramp_s  # distance covered during the ramp

    def speed_acc_dist(t):
        u = np.clip((t - t_still_s) / ramp_s, 0.0, 1.0)
        sp = speed_mps * 0.5 * (1 - np.cos(np.pi * u))
        ac = np.where((t > t_still_s) & (t < t1),
                      a_max * 0.5 * np.pi * np.sin(np.pi * u), 0.0)
        dist_ramp = speed_mps * 0.5 * (u * ramp_s - ramp_s / np.pi * np.sin(np.pi * u))
        dist = np.where(t <= t1, dist_ramp, s1 + speed_mps * (t - t1))
        return sp, ac, dist

    def heading(t):
        return heading_rad + turn_radps * np.clip(t - t_turn_s, 0.0, None)

    def pos(t):
        sp, _, d = speed_acc_dist(t)
        # straight part up to t_turn, then an arc of radius speed/turn_rate
        d_turn = np.minimum(d, s1 + speed_mps * (t_turn_s - t1))
        p = np.stack([d_turn * np.cos(heading_rad), d_turn * np.sin(heading_rad),
                      np.zeros_like(t)], axis=1)
        tt = np.clip(t - t_turn_s, 0.0, None)
        if turn_radps != 0.0:
            R = speed_mps / turn_radps
            ang = turn_radps * tt
            # arc starting tangent to the heading
            dx = R * (np.sin(heading_rad + ang) - np.sin(heading_rad))
            dy = -R * (np.cos(heading_rad + ang) - np.cos(heading_rad))
            p[:, 0] += dx
            p[:, 1] += dy
        return p

    def vel(t):
        sp, _, _ = speed_acc_dist(t)
        hd = heading(t)
        return np.stack([sp * np.cos(hd), sp * np.sin(hd), np.zeros_like(t)], axis=1)

    def acc(t):
        sp, ac, _ = speed_acc_dist(t)
        hd = heading(t)
        r = np.where(t > t_turn_s, turn_radps, 0.0)
        return np.stack([ac * np.cos(hd) - sp * r * np.sin(hd),
                         ac * np.sin(hd) + sp * r * np.cos(hd), np.zeros_like(t)], axis=1)

    def rpy(t):
        return np.stack([np.zeros_like(t), np.zeros_like(t), heading(t)], axis=1)

    def rpy_rate(t):
        return np.stack([np.zeros_like(t), np.zeros_like(t),
                         np.where(t > t_turn_s, turn_radps, 0.0)], axis=1)

    if t_turn_s < t1:
        raise ValueError(f"t_turn_s ({t_turn_s}) must be after the ramp ends ({t1} s)")
    return Trajectory(pos, vel, acc, rpy, rpy_rate, math.radians(lat_deg), math.radians(lon_deg),
                      h_m)


def _euler_rates_to_body(rpy: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """ZYX Euler angle rates to body angular velocity (N, 3)."""
    r, p = rpy[:, 0], rpy[:, 1]
    dr, dp, dy = rates[:, 0], rates[:, 1], rates[:, 2]
    return np.stack([dr - dy * np.sin(p),
                     dp * np.cos(r) + dy * np.cos(p) * np.sin(r),
                     -dp * np.sin(r) + dy * np.cos(p) * np.cos(r)], axis=1)


def _frames(traj: Trajectory, t: np.ndarray):
    C_n0e = earth.rot_ecef_to_enu(traj.datum_lat_rad, traj.datum_lon_rad).T  # ENU0 -> ECEF
    r0 = earth.geodetic_to_ecef(traj.datum_lat_rad, traj.datum_lon_rad, traj.datum_h_m)
    r_e = r0 + traj.pos(t) @ C_n0e.T
    v_e = traj.vel(t) @ C_n0e.T
    a_e = traj.acc(t) @ C_n0e.T
    rpy = traj.rpy(t)
    C_bn0 = np.array([rpy_to_dcm(*x) for x in rpy])
    C_be = np.einsum("ij,njk->nik", C_n0e, C_bn0)
    return r_e, v_e, a_e, C_be, rpy


def ideal_imu(traj: Trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Error-free gyro and accelerometer samples at times ``t`` [s].

    Returns
    -------
    omega_b_radps, f_b_mps2 : ndarray, shape (N, 3)
        ``omega_ib^b = C_e^b omega_ie^e + omega_eb^b`` and
        ``f^b = C_e^b (a^e + 2 omega_ie x v^e + omega_ie x (omega_ie x r^e) - G(r^e))``.
    """
    t = np.asarray(t, dtype=float)
    r_e, v_e, a_e, C_be, rpy = _frames(traj, t)
    w_ie = np.array([0.0, 0.0, earth.OMEGA_E_RADPS])
    f_e = (a_e + 2.0 * np.cross(w_ie, v_e) + np.cross(w_ie, np.cross(w_ie, r_e))
           - earth.gravitation_ecef_j2(r_e))
    f_b = np.einsum("nji,nj->ni", C_be, f_e)
    w_b = np.einsum("nji,j->ni", C_be, w_ie) + _euler_rates_to_body(rpy, traj.rpy_rate(t))
    return w_b, f_b


def truth(traj: Trajectory, t: float) -> NavState:
    """True navigation state at time ``t`` (biases zero), in the mechanisation's terms."""
    r_e, v_e, _, C_be, _ = _frames(traj, np.array([float(t)]))
    lat, lon, h = earth.ecef_to_geodetic(r_e[0])
    C_en = earth.rot_ecef_to_enu(float(lat), float(lon))
    return NavState(float(lat), float(lon), float(h), C_en @ v_e[0], C_en @ C_be[0])


def truth_many(traj: Trajectory, t: np.ndarray):
    """Vectorised :func:`truth`: lat, lon, h [rad, rad, m], ENU velocity (N, 3), C (N, 3, 3)."""
    r_e, v_e, _, C_be, _ = _frames(traj, np.asarray(t, dtype=float))
    lat, lon, h = earth.ecef_to_geodetic(r_e)
    C_en = np.array([earth.rot_ecef_to_enu(a, b) for a, b in zip(lat, lon)])
    return lat, lon, h, np.einsum("nij,nj->ni", C_en, v_e), np.einsum("nij,njk->nik", C_en, C_be)


@dataclass
class ImuErrorModel:
    """IMU error parameters (the filter's model): densities, Gauss-Markov biases, turn-on biases."""

    accel_noise_density: float = 2.0e-3  # [m/s^2/sqrt(Hz)]
    gyro_noise_density: float = 1.0e-4  # [rad/s/sqrt(Hz)]
    accel_bias_std: float = 0.02  # GM sigma [m/s^2]
    accel_bias_tau_s: float = 1000.0
    gyro_bias_std: float = 5.0e-4  # GM sigma [rad/s]
    gyro_bias_tau_s: float = 1000.0
    accel_bias_init_std: float = 0.1  # turn-on bias sigma [m/s^2]
    gyro_bias_init_std: float = 2.0e-3  # turn-on bias sigma [rad/s]


def corrupt_imu(omega_b, f_b, t, model: ImuErrorModel, rng: np.random.Generator):
    """Add white noise and Gauss-Markov biases (exact discrete sampling) to ideal samples.

    The sample at ``t_k`` is taken as the mean rate over ``(t_{k-1}, t_k]``, so its white-noise
    standard deviation is ``density / sqrt(dt)``.

    Returns
    -------
    omega_meas, f_meas, b_g, b_a : ndarray (N, 3)
        Corrupted samples and the true biases at each sample.
    """
    n = len(t)
    dt = np.diff(t, prepend=t[0] - (t[1] - t[0]))
    b_a = np.empty((n, 3))
    b_g = np.empty((n, 3))
    ba = rng.normal(0.0, model.accel_bias_init_std, 3)
    bg = rng.normal(0.0, model.gyro_bias_init_std, 3)
    for k in range(n):
        if k:
            ea = math.exp(-dt[k] / model.accel_bias_tau_s)
            eg = math.exp(-dt[k] / model.gyro_bias_tau_s)
            ba = ea * ba + model.accel_bias_std * math.sqrt(1 - ea * ea) * rng.normal(size=3)
            bg = eg * bg + model.gyro_bias_std * math.sqrt(1 - eg * eg) * rng.normal(size=3)
        b_a[k], b_g[k] = ba, bg
    sq = np.sqrt(dt)[:, None]
    f_meas = f_b + b_a + rng.normal(size=(n, 3)) * model.accel_noise_density / sq
    w_meas = omega_b + b_g + rng.normal(size=(n, 3)) * model.gyro_noise_density / sq
    return w_meas, f_meas, b_g, b_a


def gnss_fixes(traj: Trajectory, t: np.ndarray, std_enu_m, rng: np.random.Generator,
               lever_arm_b_m=(0.0, 0.0, 0.0)):
    """Noisy antenna fixes at times ``t``: (lat_deg, lon_deg, alt_m) arrays and the covariance.

    The antenna sits at ``lever_arm_b_m`` in ``base_link``; noise is Gaussian with the given
    ENU standard deviations, applied in the local ENU frame at the true position.
    """
    lat, lon, h, _, C = truth_many(traj, t)
    std = np.asarray(std_enu_m, dtype=float)
    out = np.empty((len(t), 3))
    for k in range(len(t)):
        d = C[k] @ np.asarray(lever_arm_b_m) + rng.normal(size=3) * std
        R_M, R_N = earth.radii(lat[k])
        out[k] = (math.degrees(lat[k] + d[1] / (R_M + h[k])),
                  math.degrees(lon[k] + d[0] / ((R_N + h[k]) * math.cos(lat[k]))), h[k] + d[2])
    return out[:, 0], out[:, 1], out[:, 2], np.diag(std**2)


def gnss_velocities(traj: Trajectory, t: np.ndarray, std_mps: float, rng: np.random.Generator,
                    lever_arm_b_m=(0.0, 0.0, 0.0)):
    """Noisy ENU velocities of the antenna at ``lever_arm_b_m`` at times ``t`` (N, 3) [m/s].

    ``v_ant = v + C_b^n (omega_eb^b x l)`` (rotation relative to the Earth).
    """
    _, _, _, v, C = truth_many(traj, t)
    w_eb = _euler_rates_to_body(traj.rpy(t), traj.rpy_rate(t))
    lv = np.cross(w_eb, np.asarray(lever_arm_b_m, dtype=float))
    v_ant = v + np.einsum("nij,nj->ni", C, lv)
    return v_ant + rng.normal(size=v.shape) * std_mps


@dataclass
class SimData:
    """A simulated recording: corrupted IMU, GNSS fixes and velocities, and the truth."""

    traj: Trajectory
    t_s: np.ndarray  # IMU sample times [s]
    omega_radps: np.ndarray  # measured (N, 3), base_link = imu_link
    accel_mps2: np.ndarray
    b_g_radps: np.ndarray  # true biases at each sample (N, 3)
    b_a_mps2: np.ndarray
    fix_t_s: np.ndarray
    fix_lat_deg: np.ndarray
    fix_lon_deg: np.ndarray
    fix_alt_m: np.ndarray
    fix_cov_enu_m2: np.ndarray  # 3x3, the same for every fix
    vel_t_s: np.ndarray
    vel_enu_mps: np.ndarray  # (M, 3)
    vel_std_mps: float

    def events(self, with_velocity: bool = True):
        """Time-sorted ``(t_s, kind, index)``; kind 0 IMU, 1 fix, 2 velocity (IMU first on ties)."""
        ev = [(t, 0, k) for k, t in enumerate(self.t_s)]
        ev += [(t, 1, k) for k, t in enumerate(self.fix_t_s)]
        if with_velocity:
            ev += [(t, 2, k) for k, t in enumerate(self.vel_t_s)]
        ev.sort()
        return ev


def make_sim(traj: Trajectory, duration_s: float, rng: np.random.Generator,
             model: ImuErrorModel | None = None, imu_rate_hz: float = 100.0,
             fix_rate_hz: float = 1.0, fix_std_enu_m=(1.0, 1.0, 2.0),
             vel_std_mps: float | None = 0.1, lever_arm_b_m=(0.0, 0.0, 0.0)) -> SimData:
    """Sample a trajectory into a noisy IMU (filter noise model) and GNSS (white noise)."""
    model = model or ImuErrorModel()
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / imu_rate_hz)
    w, f = ideal_imu(traj, t)
    wm, fm, bg, ba = corrupt_imu(w, f, t, model, rng)
    tf = np.arange(1.0 / fix_rate_hz, duration_s + 1e-9, 1.0 / fix_rate_hz)
    la, lo, al, R = gnss_fixes(traj, tf, fix_std_enu_m, rng, lever_arm_b_m)
    if vel_std_mps is None:
        tv, v, vs = np.zeros(0), np.zeros((0, 3)), 0.0
    else:
        tv, v, vs = tf.copy(), gnss_velocities(traj, tf, vel_std_mps, rng, lever_arm_b_m), \
            vel_std_mps
    return SimData(traj, t, wm, fm, bg, ba, tf, la, lo, al, R, tv, v, vs)


def nav_error(traj: Trajectory, t_s: float, nav: NavState, b_g=None, b_a=None) -> np.ndarray:
    """Error state ``truth - estimate`` (15,) in the filter's convention (see :mod:`.ins`)."""
    from ..core.rotation import log_so3

    tr = truth(traj, t_s)
    e = np.zeros(15)
    e[0:3] = nav.position_error_to(tr.lat_rad, tr.lon_rad, tr.h_m)
    e[3:6] = tr.v_enu_mps - nav.v_enu_mps
    e[6:9] = log_so3(tr.C_bn @ nav.C_bn.T)
    if b_a is not None:
        e[9:12] = b_a - nav.b_a_mps2
    if b_g is not None:
        e[12:15] = b_g - nav.b_g_radps
    return e


def feed_sim(fu, sim, P0, gnss_until_s: float = math.inf, velocity: bool = True) -> None:
    """Run a filter over a simulated drive: initialise at the truth, push every IMU sample and
    the GNSS fixes (and velocities) stamped ``<= gnss_until_s``, process after each event."""
    fu.initialize(0, truth(sim.traj, 0.0), P0)
    for t, kind, k in sim.events():
        if t == 0.0:
            continue
        t_ns = int(round(t * 1e9))
        if kind == 0:
            fu.push_imu(t_ns, sim.omega_radps[k], sim.accel_mps2[k])
        elif t <= gnss_until_s:
            if kind == 1:
                fu.push_fix(t_ns, sim.fix_lat_deg[k], sim.fix_lon_deg[k], sim.fix_alt_m[k],
                            sim.fix_cov_enu_m2, cov_type=3)
            elif velocity:
                fu.push_velocity(t_ns, sim.vel_enu_mps[k], np.eye(3) * sim.vel_std_mps**2)
        fu.process_until(t_ns)
