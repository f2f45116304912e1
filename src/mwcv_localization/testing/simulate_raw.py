"""Seeded raw-GNSS scenarios for tests and benchmarks: a trajectory of :mod:`.simulate`, its
IMU, and the raw epochs of the project's simulated GPS receiver (:mod:`mwcv_sim.core.gnss`).

A small adapter: :mod:`mwcv_sim.core.gnss` is owned by the simulator; only its public
``Almanac`` / ``GnssConfig`` / ``GnssReceiver`` / ``GpsEpoch`` API is used here, and its
``GnssEpochOutput`` is turned into the fusion core's :class:`~.raw.RawEpoch` (the fields of
``GnssRawEpoch.msg``, as ``mwcv_sim.msgs.raw_msg`` writes them) by :func:`raw_epoch_from_sim`.

Time: simulated time 0 is GPS week ``gps_week``, time of week ``gps_tow_s``; stamps are GPS
time scale nanoseconds since 1970 (as in the project's bags).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mwcv_msgs_py.geodesy import GPS_EPOCH_UNIX_S, GpsEpoch
from mwcv_msgs_py.units import C_MPS
from mwcv_sim.core.gnss import Almanac, GnssConfig, GnssEpochOutput, GnssReceiver

from ..core import earth
from . import simulate
from ..core.raw import RawEpoch, RawMeasurement

from mwcv_msgs_py.units import NS_PER_S as _NS
DEFAULT_WEEK, DEFAULT_TOW_S = 1987, 585000.0  # the simulator's default start (10 satellites)


def raw_epoch_from_sim(stamp_ns: int, ep: GnssEpochOutput) -> RawEpoch:
    """The simulator's epoch as a core :class:`RawEpoch` (same fields as its raw message)."""
    ms = [RawMeasurement(0, int(o.prn), o.pseudorange_m, o.pseudorange_sigma_m,
                         o.pseudorange_rate_mps, o.pseudorange_rate_sigma_mps, o.cn0_dbhz,
                         np.asarray(o.sat_position_ecef_m, dtype=float).copy(),
                         np.asarray(o.sat_velocity_ecef_mps, dtype=float).copy(),
                         o.sat_clock_bias_s, o.sat_clock_drift_sps, o.iono_delay_m,
                         o.tropo_delay_m) for o in ep.observations]
    return RawEpoch(int(stamp_ns), ms, int(ep.gps_week), float(ep.gps_tow_s))


@dataclass
class RawScenario:
    """A simulated recording with raw GNSS: IMU samples, raw epochs and the truth."""

    traj: simulate.Trajectory
    t0_ns: int  # stamp of simulated time 0
    imu_t_s: np.ndarray
    omega_radps: np.ndarray
    accel_mps2: np.ndarray
    gnss_t_s: np.ndarray
    epochs: list[RawEpoch]
    clock_bias_m: np.ndarray  # true receiver clock c*dt_r at each epoch [m]
    clock_drift_mps: np.ndarray  # true c*ddt_r [m/s]
    n_tracked: np.ndarray  # satellites in each epoch
    receiver: list[GnssEpochOutput] = field(repr=False, default_factory=list)

    def stamp(self, t_s: float) -> int:
        return self.t0_ns + int(round(t_s * _NS))

    def events(self):
        """Time-sorted ``(stamp_ns, kind, index)``: kind 0 IMU, 1 raw epoch (IMU first)."""
        ev = [(self.stamp(t), 0, k) for k, t in enumerate(self.imu_t_s)]
        ev += [(e.stamp_ns, 1, k) for k, e in enumerate(self.epochs)]
        ev.sort()
        return ev

    def truth_enu(self, t_s) -> np.ndarray:
        """True base_link position in the trajectory's tangent plane (ENU at its datum)."""
        return self.traj.pos(np.atleast_1d(np.asarray(t_s, dtype=float)))


def antenna_ecef(traj: simulate.Trajectory, t_s: np.ndarray):
    """ECEF position and velocity of base_link (no lever arm) at times ``t_s``."""
    lat, lon, h, v_enu, _ = simulate.truth_many(traj, t_s)
    r = earth.geodetic_to_ecef(lat, lon, h)
    v = np.array([earth.rot_ecef_to_enu(a, b).T @ vv for a, b, vv in zip(lat, lon, v_enu)])
    return r, v


def make_raw_scenario(traj: simulate.Trajectory, duration_s: float, seed: int = 0,
                      schedule_times_s=(0.0,), schedule_counts=(-1,), imu_rate_hz: float = 100.0,
                      gnss_rate_hz: float = 1.0, imu_model: simulate.ImuErrorModel | None = None,
                      gps_week: int = DEFAULT_WEEK, gps_tow_s: float = DEFAULT_TOW_S,
                      **gnss_overrides) -> RawScenario:
    """Sample ``traj`` into a noisy IMU and the simulated receiver's raw epochs.

    ``schedule_times_s`` / ``schedule_counts``: the receiver's visibility schedule (thesis
    Fig. 6-13: ``(0, 300, 360)``, ``(8, 4, 3)``); ``gnss_overrides``: other
    :class:`~mwcv_sim.core.gnss.GnssConfig` fields (noise levels, clock, mask).
    Seeded: IMU noise from ``default_rng([seed, 1])``, GNSS from ``default_rng([seed, 3])``
    (the simulator's own stream convention), so the same seed gives the same satellites'
    measurements whatever the schedule.
    """
    rng_imu = np.random.default_rng([seed, 1])
    rng_gnss = np.random.default_rng([seed, 3])
    model = imu_model or simulate.ImuErrorModel()
    t = np.arange(0.0, duration_s + 1e-9, 1.0 / imu_rate_hz)
    w, f = simulate.ideal_imu(traj, t)
    wm, fm, _, _ = simulate.corrupt_imu(w, f, t, model, rng_imu)
    start = GpsEpoch(gps_week, gps_tow_s)
    cfg = GnssConfig(schedule_times_s=tuple(schedule_times_s),
                     schedule_counts=tuple(schedule_counts), **gnss_overrides)
    rx = GnssReceiver(Almanac.load(), start, cfg, rng_gnss)
    tg = np.arange(1.0 / gnss_rate_hz, duration_s + 1e-9, 1.0 / gnss_rate_hz)
    r, v = antenna_ecef(traj, tg)
    t0_ns = int(round((GPS_EPOCH_UNIX_S + gps_week * 604800.0 + gps_tow_s) * 1e3)) * 1_000_000
    epochs, outs = [], []
    for k, tk in enumerate(tg):
        ep = rx.epoch(float(tk), r[k], v[k])
        outs.append(ep)
        epochs.append(raw_epoch_from_sim(t0_ns + int(round(tk * _NS)), ep))
    c = C_MPS
    return RawScenario(traj, t0_ns, t, wm, fm, tg, epochs,
                       np.array([o.clock_bias_s * c for o in outs]),
                       np.array([o.clock_drift_sps * c for o in outs]),
                       np.array([len(e.measurements) for e in epochs]), outs)


def vehicle_route(lat_deg: float = 43.9455, lon_deg: float = -78.8964, h_m: float = 84.0
                  ) -> simulate.Trajectory:
    """The benchmark route: a 400 m x 160 m figure eight at 10.5-13.4 m/s (a 2-min lap),
    near UOIT, Oshawa (the thesis' field test area; the simulator's default datum)."""
    return simulate.figure_eight(a_m=200.0, b_m=80.0, period_s=120.0, lat_deg=lat_deg,
                                 lon_deg=lon_deg, h_m=h_m)


def horizontal_error(traj: simulate.Trajectory, t_s: np.ndarray, lat_deg, lon_deg) -> np.ndarray:
    """Horizontal distance [m] between estimated geodetic positions and the truth at ``t_s``."""
    lat, lon, h, _, _ = simulate.truth_many(traj, np.asarray(t_s, dtype=float))
    R_M, R_N = np.array([earth.radii(a) for a in lat]).T
    dn = (np.radians(lat_deg) - lat) * (R_M + h)
    de = (np.radians(lon_deg) - lon) * (R_N + h) * np.cos(lat)
    return np.hypot(de, dn)


@dataclass
class FusionRun:
    """Outputs of one filter over a scenario (output rate), plus the filter itself."""

    t_s: np.ndarray  # output times, simulated seconds
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    mode: np.ndarray  # Mode value of each output
    hstd_m: np.ndarray  # horizontal position sigma of each output
    err_h_m: np.ndarray  # horizontal error against the truth
    fusion: object


def _take(rows: list, items) -> None:
    """The output rows of :class:`FusionRun` from what ``process_until``/``flush`` yields."""
    from ..core.fusion import FusionOutput

    for it in items:
        if isinstance(it, FusionOutput):
            P = it.position_covariance_enu_m2
            rows.append((it.stamp_ns, it.lat_deg, it.lon_deg, int(it.mode),
                         math.sqrt(max(P[0, 0] + P[1, 1], 0.0))))


def run_fusion(fusion, sc: RawScenario, epoch_filter=None, resume=None) -> FusionRun:
    """Feed a scenario through ``fusion`` (a TightFusion) in time order, as a node would.

    ``epoch_filter(k, epoch) -> RawEpoch | None`` may alter or drop raw epochs (outliers).
    ``resume``: a :class:`RunPrefix` to continue (a deep copy of its fusion; ``fusion`` is then
    ignored), for runs that differ only from its epoch on.
    """
    rows = []
    events = sc.events()
    i0 = 0
    if resume is not None:
        import copy

        if epoch_filter is not None and any(
                epoch_filter(k, sc.epochs[k]) is not sc.epochs[k] for k in range(resume.epoch)):
            raise ValueError(f"epoch_filter changes an epoch before the prefix's {resume.epoch}")
        fusion, rows, i0 = copy.deepcopy(resume.fusion), list(resume.rows), resume.event

    for stamp, kind, k in events[i0:]:
        if kind == 0:
            fusion.push_imu(stamp, sc.omega_radps[k], sc.accel_mps2[k])
        else:
            ep = sc.epochs[k] if epoch_filter is None else epoch_filter(k, sc.epochs[k])
            if ep is not None:
                fusion.push_raw_epoch(ep)
        _take(rows, fusion.process_until(stamp))
    _take(rows, fusion.flush())
    a = np.array(rows) if rows else np.zeros((0, 5))
    t = (a[:, 0] - sc.t0_ns) / 1e9
    err = horizontal_error(sc.traj, t, a[:, 1], a[:, 2]) if len(t) else np.zeros(0)
    return FusionRun(t, a[:, 1], a[:, 2], a[:, 3].astype(int), a[:, 4], err, fusion)


@dataclass
class RunPrefix:
    """A fusion fed (by :func:`run_fusion`'s loop, unchanged epochs) up to, not including, the
    event of raw epoch ``epoch``: the common first part of runs whose ``epoch_filter`` alters
    only that epoch and later ones (issue 18: the tight tests' corrupted runs fork from the
    clean one instead of fusing its first 80 s again). Made by :func:`run_prefix`."""
    fusion: object
    rows: list
    event: int
    epoch: int


def run_prefix(fusion, sc: RawScenario, epoch: int) -> RunPrefix:
    """:class:`RunPrefix` of ``fusion`` (consumed) on ``sc`` before raw epoch ``epoch``."""
    rows = []
    events = sc.events()
    for i, (stamp, kind, k) in enumerate(events):
        if kind != 0 and k >= epoch:
            return RunPrefix(fusion, rows, i, epoch)
        if kind == 0:
            fusion.push_imu(stamp, sc.omega_radps[k], sc.accel_mps2[k])
        else:
            fusion.push_raw_epoch(sc.epochs[k])
        _take(rows, fusion.process_until(stamp))
    raise ValueError(f"the scenario has no raw epoch {epoch}")


__all__ = ["FusionRun", "run_fusion", "RunPrefix", "run_prefix", "RawScenario", "make_raw_scenario", "raw_epoch_from_sim", "vehicle_route",
           "horizontal_error", "antenna_ecef"]
