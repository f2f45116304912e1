"""Loosely coupled GPS/INS fusion (thesis ch.6, first mode): the core the ROS node calls.

The loop of the filter, composed of small parts (issue 15 item 6): :class:`FusionCore`
queues measurements (:mod:`.queue`), predicts (:mod:`.navfilter`: mechanisation and
covariance), updates (its GNSS coupling, :mod:`.gnss_loose` or :mod:`.tight`; the constraints,
:mod:`.standstill`, :mod:`.constraints`; all rows from :mod:`.measurements`) and outputs
(:mod:`.outputs`); before that it self-initialises (:mod:`.initialisation`), and it recovers
from divergence (:mod:`.divergence` says when, :mod:`.recovery` what). The data types are in
:mod:`.types` (re-exported here). :class:`LooseFusion` is the core on ``/gps/fix``.

Usage, robot_localization style (style guide, Applied 2)::

    fusion = LooseFusion(load_params("fusion.yaml"))
    # callbacks only convert and push (stamps in int ns, sensor time):
    fusion.push_imu(stamp_ns, omega_imu_radps, accel_imu_mps2)
    fusion.push_fix(stamp_ns, lat_deg, lon_deg, alt_m, cov_enu_m2, status)
    fusion.push_velocity(stamp_ns, v_enu_mps, cov_enu_m2)
    fusion.push_speed(stamp_ns, forward_speed_mps, variance)  # wheel odometer, optional
    # a timer drains the time-ordered queue and publishes what comes out:
    for item in fusion.process_until(now_ns):
        ...  # FusionOutput at output_rate_hz, FusionStatus at status_rate_hz

Design decisions (documented here, where they are made):

* **Queue and late data.** Measurements wait in a heap ordered by (stamp, kind, arrival).
  ``process_until(t)`` processes those stamped ``<= t - latency_window_s``, so data that
  arrives up to ``latency_window_s`` late (GNSS latency, interleaved IMU/GNSS callbacks) is
  still used in time order. Anything older than what was already processed is **rejected and
  counted** (``late``), not replayed: no state history is kept. The window widens with the
  delays it sees, up to ``latency_window_max_s`` (``_note_delay`` / ``_adapt_window`` say how).
  Outputs are stamped with the filter time they are valid at (``now`` minus the window), never
  extrapolated.
* **IMU integration.** The mean rate over an interval is the mean of its two end samples
  (trapezoid). A measurement between two IMU samples is applied after integrating up to its
  stamp with the last sample held. Duplicated stamps are dropped (counted); long gaps are
  counted and integrated in sub-steps; non-finite samples are dropped (counted).
* **Covariance rate.** The mechanisation runs at the IMU rate; the covariance is propagated
  every ``cov_period_s`` (and right before every update) with ``F`` built from the mean
  specific force and attitude over the period (the same as accumulating ``Phi`` to first
  order, at a fraction of the cost): ``Phi = I + F T + (F T)^2 / 2`` and the matching ``Qd``
  (:func:`~.ins.discretize`).
* **Self-initialisation.** (1) the first ``align_window_s`` of IMU data levels the platform
  (roll, pitch from the mean specific force) and, if the IMU was static, estimates the gyro
  bias; while it stays static both keep being refined. (2) The attitude is then propagated by
  the gyros with an arbitrary yaw until a heading is available: the GNSS course once the speed
  exceeds ``heading_min_speed_mps`` (from ``/gps/vel``, else from two fixes at least
  ``heading_min_baseline_m`` apart) or a compass heading. The yaw is then rotated so the body
  x axis points along that heading (a vehicle moving forward), position comes from the latest
  fix (minus the lever arm), velocity from GNSS, and the covariance from the sources'
  uncertainties. No initial state is typed in by hand.
* **Room for the follow-up.** The error state is the 15-state layout of :mod:`.ins` (index
  slices POS, VEL, ATT, BA, BG); :class:`~.eskf.ErrorStateKF` has no fixed dimension and every
  measurement goes through ``update(y, H, R)`` (:meth:`FusionCore.update` for new kinds:
  pseudoranges with clock offset/drift appended as states 15, 16; the zero-velocity and
  non-holonomic constraints use it too). H matrices are built with the
  filter's own dimension, so appended states only need their F/Q blocks
  (:class:`~.navfilter.StateBlock`).
* **Gating.** Every GNSS update is gated on its NIS at the ``gate_probability`` chi-square
  quantile. After ``gate_max_consecutive`` rejected fixes in a row the filter re-anchors its
  position (and velocity, when GNSS velocity is available) to GNSS with the measurement's
  covariance, so it cannot lock itself out after a long outage or a bad initialisation.
* **Constraints (ground vehicle; not in the thesis, on by default).** After every IMU step:
  (1) the standstill detector (:meth:`.standstill.StandstillDetector.test`, chi-square tests on a
  ``zupt_window_s`` IMU window with thresholds from the noise densities, vetoed by the
  filter's speed and by non-zero wheel commands, :meth:`FusionCore.push_wheel_cmd`) at
  ``zupt_rate_hz``; at a standstill a zero-velocity update, a zero-angular-rate update
  (gyro bias) and the heading hold (:func:`.measurements.heading_hold_model`). (2) Otherwise, above
  ``nhc_min_speed_mps``, the non-holonomic constraint at ``nhc_rate_hz``: zero lateral
  velocity of ``nhc_point_m`` (optimal update, or with ``nhc_lateral_consider_along_track``
  a consider update) and zero vertical velocity (a consider update that cannot move the
  along-track channel, :meth:`.navfilter.NavFilter.consider_update`). All go
  through the same error-state update; ``zupt_active`` / ``nhc_active`` in the status say
  which applied last. ``base_link`` is the vehicle frame (``imu_mounting_rpy_deg``); its
  origin is the IMU.
* **Odometer (forward speed; not in the thesis).** :meth:`FusionCore.push_speed` queues the
  forward speed of ``odom_point_m`` (``vehicle/speed``); at most ``odom_rate_hz`` samples per
  second update the filter (:meth:`.constraints.Odometer.on_speed`, model in
  :func:`.measurements.odom_model`: ``z = (1 + s) [C^T v + omega_eb x l]_x``), gated like
  the GNSS updates. The scale error ``s`` is a **state** (decision): a tyre's effective radius
  is known to ~2 % (``odom_scale_std``) and a constant scale error integrates into
  ``s x distance`` along track, so it must be estimated while GNSS is available, not just added
  to the noise. In mode ``loose`` it is appended as state 15 on the first odometer update
  (no speed source: the filter stays the 15-state one); in the raw modes (states 15-16 are the
  receiver clock, :mod:`.tight`) ``(odom_scale_std v)^2`` is added to the noise instead.
  Only the forward row depends on the mounting to second order (a mounting error ``e`` scales
  the speed by ``cos e``). A stale source is harmless: samples are used at their own stamp
  (older than the filter time: dropped as late), and the standstill detector only trusts a
  speed younger than ``odom_timeout_s``: at or below ``odom_still_mps`` it replaces the
  filter-speed guard (after an outage the INS speed may have drifted), above it vetoes a
  standstill.
"""
from __future__ import annotations

import collections
import logging
import math

import numpy as np

from . import inputs
from . import measurements as meas
from .alignment import FixTrack
from .batch import imu_run
from .divergence import VELOCITY_RUN, DivergenceMonitor
from .eskf import NonFiniteError
from .gnss_loose import GnssCoupling, LooseGnss
from .imu_noise import ImuNoise, SpikeScreen
from .initialisation import SelfInitialiser, Start
from .constraints import NonHolonomic, Odometer
from .navfilter import NavFilter
from . import jit as _jit
from .outputs import Datum, Schedule, finite_output, fused_output, fused_output_floats, \
    output_arrays
from .params import FusionParams
from .queue import KIND_FIX, KIND_HEADING, KIND_IMU, KIND_ODOM, KIND_VEL, MeasurementQueue
from .recovery import reinitialise
from .rotation import rpy_to_dcm
from .standstill import StandstillDetector, WheelCommands
from .types import (Counters, FusionOutput, FusionStatus, GnssFix, GnssVelocity, InitState,
                    Mode, OdometerSpeed, Standstill)  # noqa: F401 (re-exported: the public API)
from .ins import NavState

from mwcv_msgs_py.units import NS_PER_S as _NS

LOG = logging.getLogger("mwcv_localization.fusion")


class FusionCore:
    """The error-state GPS/INS filter loop with a time-ordered measurement queue; its GNSS side
    is a :class:`~.gnss_loose.GnssCoupling` (:class:`LooseFusion`, :class:`~.tight.TightFusion`).

    The parts (public attributes): ``queue`` (:class:`~.queue.MeasurementQueue`), ``filter``
    (:class:`~.navfilter.NavFilter`: ``nav``, ``kf``), ``init``
    (:class:`~.initialisation.SelfInitialiser`), ``standstill``
    (:class:`~.standstill.StandstillDetector`), ``nhc``, ``odometer`` (:mod:`.constraints`),
    ``monitor`` (:class:`~.divergence.DivergenceMonitor`), ``track``
    (:class:`~.alignment.FixTrack`), ``noise``, ``screen`` (:mod:`.imu_noise`), ``gnss``.

    Parameters
    ----------
    params : FusionParams
        See :mod:`.params`; defaults are those of ``params/fusion.yaml``.
    gnss : GnssCoupling
        The GNSS update (default: :class:`~.gnss_loose.LooseGnss`).
    reference : bool
        Run the straightforward numpy mechanisation instead of the float one
        (:meth:`~.navfilter.NavFilter.propagate`; the same outputs to rounding, issue 18): the
        slow path tests/unit/localization/test_fusion_fast.py compares against.
    jit : bool
        Run the fast path's kernels compiled by numba (:mod:`.jit`; the same arithmetic as
        their Python form, to rounding; ignored with ``reference``).
    """

    def __init__(self, params: FusionParams | None = None, gnss: GnssCoupling | None = None,
                 reference: bool = False, jit: bool = False, batch: bool | None = None) -> None:
        self.p = params if params is not None else FusionParams()
        p = self.p
        self.R_mount = rpy_to_dcm(*(math.radians(a) for a in p.imu_mounting_rpy_deg))
        self._mounted = bool(np.any(p.imu_mounting_rpy_deg))
        self.lever_b = np.asarray(p.lever_arm_m, dtype=float)
        if p.imu_noise_source not in ("max", "parameter"):
            raise ValueError(f"fusion parameter 'imu_noise_source' must be 'max' or 'parameter', "
                             f"got {p.imu_noise_source!r}")
        # effective IMU noise densities (core/imu_noise.py): Qc is rebuilt when they change
        self.noise = ImuNoise(p.gyro_noise_density, p.accel_noise_density,
                              use_message=p.imu_noise_source == "max",
                              use_standstill=p.imu_noise_source == "max",
                              use_motion=p.imu_noise_source == "max" and p.imu_noise_in_motion)
        self.counters = Counters()
        self.filter = NavFilter(p, self.noise, self.counters, reference=reference, jit=jit)
        self.screen = SpikeScreen(p.imu_spike_gyro_radps, p.imu_spike_accel_mps2)
        self.monitor = DivergenceMonitor(p.nis_window_s, p.nis_alarm_probability,
                                         p.nis_min_count, p.reject_timeout_s,
                                         p.gate_max_consecutive, p.recover_cooldown_s,
                                         p.nis_alarm_ratio)
        self.track = FixTrack()  # recent fixes: standstill, speed and course from GNSS alone
        self.queue = MeasurementQueue()
        self.wheel_cmds = WheelCommands(p.zupt_cmd_deadband, p.zupt_cmd_timeout_s)
        self.odometer = Odometer(p, self.filter, self.counters, self.warn, self.advance_to)
        self.nhc = NonHolonomic(p, self.filter, self.counters)
        self.standstill = StandstillDetector(p, self.filter, self.noise, self.track,
                                             self.counters, self.odometer.motion,
                                             self.wheel_cmds.moving)
        self.init = SelfInitialiser(p, self.noise, self.track, self.lever_b, self.warn,
                                    self.odometer.motion, lambda: self.odometer.last)
        self.mode = Mode.INITIALIZING
        self._map: Datum | None = None
        if p.datum_lla is not None:
            self._set_datum(math.radians(p.datum_lla[0]), math.radians(p.datum_lla[1]),
                            p.datum_lla[2])
        self._t_ns: int | None = None  # filter (nominal state) time
        self._last_imu_ns: int | None = None
        self.w_last = np.zeros(3)  # the last IMU sample (base_link, raw)
        self._f_last = np.zeros(3)
        self._last_floats: tuple = (None, None, None, None)  # (w_last, _f_last, as floats)
        self.dt_imu_s = 0.01  # running mean IMU interval (ZUPT window, twist covariance)
        # GNSS health (written by the coupling, read by mode and status)
        self.last_gnss_ns: int | None = None
        self.last_nis = math.nan
        self.last_nis_dof = 0
        self.sats_used = 0
        self._schedule = Schedule(p.output_rate_hz, p.status_rate_hz)
        self._output_kernel = _jit.pick(output_arrays, self.filter.jit)
        # the plain IMU samples in runs (core/batch.py): with the compiled kernels unless asked
        self.batch = self.filter.jit if batch is None else bool(batch) and not reference
        self._run_kernel = _jit.pick(imu_run, self.filter.jit)
        self.imu_batched = 0  # IMU samples taken by imu_run (not a counter: no output carries it)
        self._repairs_reported = 0
        self._warned: dict[str, int] = {}
        self.last_warning = ""
        self.latency_ns = int(round(p.latency_window_s * _NS))  # the window now (see _adapt_window)
        self._latency_base_ns = self.latency_ns
        self._latency_max_ns = max(self.latency_ns, int(round(p.latency_window_max_s * _NS)))
        self._latency_target_ns = self.latency_ns
        self._newest_imu_push_ns: int | None = None  # the newest IMU stamp pushed
        self._delays: collections.deque = collections.deque()  # (IMU stamp, delay): sliding max
        self._t_in_ns: int | None = None  # the previous process_until argument
        self.gnss = gnss if gnss is not None else LooseGnss()
        self.gnss.attach(self)

    # ------------------------------------------------------------------ the parts' views
    @property
    def nav(self) -> NavState | None:
        return self.filter.nav

    @nav.setter
    def nav(self, value: NavState) -> None:  # tests: a state to linearise at
        self.filter.nav = value

    @property
    def kf(self):
        return self.filter.kf

    @property
    def P(self) -> np.ndarray:
        return self.filter.kf.P

    @property
    def time_ns(self) -> int | None:
        """Time the nominal state is valid at (None before the first IMU sample)."""
        return self._t_ns

    @property
    def datum(self) -> tuple[float, float, float] | None:
        """The map origin (rad, rad, m), None until set or the first initialisation."""
        return self._map.lla if self._map is not None else None

    @property
    def odom_scale(self) -> float:
        """Estimate of the odometer scale error s (measured = (1 + s) true)."""
        return self.odometer.scale

    @odom_scale.setter
    def odom_scale(self, value: float) -> None:
        self.odometer.scale = float(value)

    @property
    def _sf(self) -> int | None:  # index of the scale state (offline.py, evaluate.py read it)
        return self.odometer.index

    @property
    def last_standstill(self) -> Standstill | None:
        return self.standstill.last

    # ------------------------------------------------------------------ input side
    def push_imu(self, stamp_ns: int, omega_radps, accel_mps2, gyro_cov=None,
                 accel_cov=None) -> None:
        """Queue an IMU sample: angular rate [rad/s] and specific force incl. gravity [m/s^2]
        in ``imu_link`` (rotated to ``base_link`` by ``imu_mounting_rpy_deg`` here).

        ``gyro_cov`` / ``accel_cov``: the message's 9 covariance values (sensor_msgs/Imu
        conventions, :func:`~.imu_noise.density_from_covariance`); they can only raise the
        noise the filter assumes (``imu_noise_source``)."""
        if gyro_cov is not None or accel_cov is not None:
            self.noise.observe_message(gyro_cov, accel_cov, self.dt_imu_s)
        w0, w1, w2 = omega_radps
        f0, f1, f2 = accel_mps2
        if not (math.isfinite(w0 + w1 + w2) and math.isfinite(f0 + f1 + f2)):
            self.warn("imu_invalid", "IMU sample with NaN/Inf dropped")
            return
        w = np.array((w0, w1, w2), dtype=float)
        f = np.array((f0, f1, f2), dtype=float)
        if self._mounted:
            w = self.R_mount @ w
            f = self.R_mount @ f
        self.push(int(stamp_ns), KIND_IMU, (w, f))

    def push_fix(self, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                 cov_enu_m2=None, status: int = 0, cov_type: int | None = None,
                 satellites: int = 0) -> None:
        """Queue a GNSS fix (NavSatFix semantics, :func:`~.inputs.gnss_fix`)."""
        if self.gnss.refuse("fix"):
            return
        self.counters.fix += 1
        self._push_or_warn(KIND_FIX, inputs.gnss_fix(self.p, stamp_ns, lat_deg, lon_deg, alt_m,
                                                      cov_enu_m2, status, cov_type, satellites))

    def fix_covariance(self, cov, cov_type) -> np.ndarray | None:
        """:func:`~.measurements.fix_covariance` with this filter's parameters."""
        p = self.p
        return meas.fix_covariance(cov, cov_type, p.fix_default_std_h_m, p.fix_default_std_v_m,
                                   p.fix_min_std_m)

    def push_velocity(self, stamp_ns: int, v_enu_mps, cov_enu_m2=None) -> None:
        """Queue a GNSS velocity over ground in ENU [m/s] (:func:`~.inputs.gnss_velocity`)."""
        if self.gnss.refuse("velocity"):
            return
        self.counters.vel += 1
        if self.p.use_gnss_velocity:
            self._push_or_warn(KIND_VEL, inputs.gnss_velocity(self.p, stamp_ns, v_enu_mps,
                                                              cov_enu_m2))

    def _push_or_warn(self, kind: int, item) -> None:
        if isinstance(item, tuple):  # (counter key, message): refused
            self.warn(*item)
        else:
            self.push(item.stamp_ns, kind, item)

    def push_heading(self, stamp_ns: int, yaw_rad: float, std_rad: float = 0.05) -> None:
        """Queue a compass heading (ENU yaw of base_link) [rad]; used to initialise the yaw."""
        if not (math.isfinite(yaw_rad) and math.isfinite(std_rad) and std_rad > 0):
            self.warn("heading_invalid", "heading with NaN or non-positive sigma dropped")
            return
        self.push(int(stamp_ns), KIND_HEADING, (float(yaw_rad), float(std_rad)))

    def push_wheel_cmd(self, stamp_ns: int, commands) -> None:
        """Record the vehicle's wheel commands (``/wheel_cmd``: r1 r2 l1 l2) for the standstill
        detector: while the latest command (younger than ``zupt_cmd_timeout_s``) has any
        ``|value| > zupt_cmd_deadband`` the vehicle counts as driven and no standstill is
        declared, whatever the IMU says. Without this input the detector uses the IMU alone.

        Not queued with the measurements (it updates no state): looked up by stamp when the
        detector runs (:class:`~.standstill.WheelCommands`).
        """
        c = np.asarray(commands, dtype=float).reshape(-1)
        if c.size == 0 or not np.all(np.isfinite(c)):
            self.warn("wheel_cmd_invalid", "wheel command with NaN/Inf ignored", count=False)
            return
        self.wheel_cmds.push(stamp_ns, c)

    def push_speed(self, stamp_ns: int, speed_mps: float, var_mps2: float = 0.0) -> None:
        """Queue a forward speed [m/s] of ``odom_point_m`` along the ``base_link`` x axis
        (``vehicle/speed``, a wheel odometer: signed, negative when reversing;
        :func:`~.inputs.forward_speed`). Processed in stamp order with the IMU and GNSS, at
        most ``odom_rate_hz`` of them per second (:meth:`~.constraints.Odometer.on_speed`);
        without any the filter is the 15-state one.
        """
        self.counters.odom_speeds += 1
        if self.p.odom_enabled:
            self._push_or_warn(KIND_ODOM, inputs.forward_speed(self.p, stamp_ns, speed_mps,
                                                               var_mps2))

    def push(self, stamp_ns: int, kind: int, payload) -> None:
        """Queue a measurement of any kind (:mod:`.queue`); refused ones are counted."""
        why = self.queue.push(stamp_ns, kind, payload, self._last_imu_ns)
        if kind == KIND_IMU:
            if self._newest_imu_push_ns is None or stamp_ns > self._newest_imu_push_ns:
                self._newest_imu_push_ns = stamp_ns
        elif self._latency_max_ns > self._latency_base_ns and self._newest_imu_push_ns is not None:
            self._note_delay(self._newest_imu_push_ns - stamp_ns)
        if why == "imu_duplicate":
            self.warn("imu_duplicate", "IMU sample with a repeated stamp dropped")
        elif why == "late":
            late_ns = self.queue.horizon_ns - stamp_ns
            self.warn("late", f"measurement {late_ns / 1e9:.3f} s "
                      "older than the processed time dropped (latency_window_s)")

    # ------------------------------------------------------------------ the loop
    def process_until(self, t_ns: int) -> list:
        """Process every queued measurement stamped ``<= t_ns - latency_window_s``.

        Returns the :class:`FusionOutput` and :class:`FusionStatus` items that became due,
        in time order.
        """
        out: list = []
        self._adapt_window(int(t_ns))
        items = self.queue.pop_until(int(t_ns) - self.latency_ns)
        if self.batch:  # runs of plain IMU samples in one kernel call (core/batch.py)
            items = list(items)  # (nothing reads the queue's horizon while they are processed)
            i, n = 0, len(items)
            while i < n:
                j = i
                while j < n and items[j][1] == KIND_IMU:
                    j += 1
                if j - i >= 2:  # a run of IMU samples: the plain ones batched, the others one by one
                    self._imu_stretch(items[i:j], out)
                    i = j
                else:
                    self._process(*items[i], out)
                    i += 1
            return out
        for stamp, kind, payload in items:
            self._process(stamp, kind, payload, out)
        return out

    def can_defer(self, t_ns: int, stamp_ns: int | None = None) -> bool:
        """Whether ``process_until(t_ns)``, due after the last push, may be left to a later
        ``process_until`` with the same outputs (a caller feeding IMU samples in runs, so that
        :attr:`batch` sees them together: ``mwcv fuse``, offline.run_fusion_runs). ``stamp_ns``:
        the IMU sample about to be pushed (None: the question is about the call just due).

        True when the skipped call could change nothing the next pushes see: the latency
        window is settled (``_adapt_window`` only moves it toward a different target), and the
        next sample is newer than both the horizon and the skipped call's limit (so the queue
        accepts it and the popped order is the same), and the IMU noise does not read the next
        message's covariances with the running IMU interval (one in 100:
        :meth:`~.imu_noise.ImuNoise.observe_message`). Non-IMU pushes are never deferred."""
        if self.latency_ns != self._latency_target_ns:
            return False
        if stamp_ns is None:
            return True
        h = self.queue.horizon_ns
        nz = self.noise
        return stamp_ns > t_ns - self.latency_ns and (h is None or stamp_ns > h) and \
            (not nz.use_message or nz._n_msg % 100 != 0)

    def _process(self, stamp: int, kind: int, payload, out: list) -> None:
        """One queued measurement (:meth:`process_until`)."""
        try:
            if kind == KIND_IMU:
                self._on_imu(stamp, payload[0], payload[1], out)
            elif kind == KIND_HEADING:
                if self.nav is None:
                    self._align(self.init.on_heading(stamp, *payload))
            elif kind == KIND_ODOM:
                self._on_speed(payload)
            else:  # fixes, velocities, raw epochs: the GNSS coupling
                self.gnss.on_measurement(kind, stamp, payload)
        except (NonFiniteError, np.linalg.LinAlgError) as e:
            self._filter_failed(stamp, str(e))

    def _imu_stretch(self, items: list, out: list) -> None:
        """Consecutive queued IMU samples ``items``: runs of plain ones through the kernel
        :func:`~.batch.imu_run` (:meth:`_imu_run`), each other one through :meth:`_on_imu`."""
        ts = np.array([it[0] for it in items], dtype=np.int64)
        W = np.array([it[2][0] for it in items])
        F = np.array([it[2][1] for it in items])
        m, n = 0, len(items)
        while m < n:
            m = self._imu_run(items, ts, W, F, m)
            if m < n:
                self._process(*items[m], out)
                m += 1

    def _imu_run(self, items: list, ts, W, F, m0: int) -> int:
        """The plain samples from ``items[m0]`` on in one call of :func:`~.batch.imu_run`, and
        their bookkeeping; returns the index of the first sample not taken (``m0``: none, the
        preconditions of a plain sample do not hold; e.g. before the start or with appended
        states, whose covariance step is Python's)."""
        nf, p, sc = self.filter, self.p, self.screen
        nav = nf.nav
        sch, ss, nhc = self._schedule, self.standstill, self.nhc
        if nav is None or nf.blocks or nf.reference or sch._next_out_ns is None or \
                sc._w is not self.w_last or sc._run >= sc.max_run or self._last_imu_ns is None:
            return m0
        t_stop = min(sch._next_out_ns, sch._next_status_ns)
        if p.zupt_enabled:
            if ss._next_ns is None:
                return m0
            t_stop = min(t_stop, ss._next_ns)
        if p.nhc_enabled and not ss.active:
            if nhc._next_ns is None:
                return m0
            t_stop = min(t_stop, nhc._next_ns)
        if int(ts[m0]) >= t_stop:
            return m0
        if nf._qc_version != self.noise.version:
            nf.refresh_qc()
        # the state as floats (the float caches of NavFilter._propagate_floats)
        cache = nf._floats
        C0 = cache[1] if cache[0] is nav.C_bn else tuple(nav.C_bn.ravel().tolist())
        if cache[2] is nav.b_g_radps and cache[4] is nav.b_a_mps2:
            bg, ba = cache[3], cache[5]
        else:
            bg, ba = tuple(nav.b_g_radps.tolist()), tuple(nav.b_a_mps2.tolist())
        va, vf = nf._v_floats
        ve, vn, vu = vf if va is nav.v_enu_mps else nav.v_enu_mps.tolist()
        fa, Ca = nf._fn_acc, nf._C_acc
        if isinstance(fa, np.ndarray):  # after a propagate_cov or a reset
            fa, Ca = tuple(fa.tolist()), tuple(Ca.ravel().tolist())
        lw, lf, lwl, lfl = self._last_floats
        wl, fl = (lwl, lfl) if lw is self.w_last and lf is self._f_last else \
            (tuple(self.w_last.tolist()), tuple(self._f_last.tolist()))
        use = (bool(p.zupt_enabled), bool(p.nhc_enabled), True)
        sums = np.array((ss._w_sum, nhc._w_sum, self.odometer._w_sum))
        m, t, dt_imu, steps, lat, lon, h, ve, vn, vu, C1, bg1, ba1, fa, Ca, T_acc, P, wl, fl, k = \
            self._run_kernel(ts, W, F, m0, t_stop, self._t_ns, self._last_imu_ns, tuple(wl),
                             tuple(fl), sc.gyro_jump, sc.accel_jump, float(p.imu_max_gap_s),
                             self.dt_imu_s, nf._steps, float(nav.lat_rad), float(nav.lon_rad),
                             float(nav.h_m), ve, vn, vu, C0, bg, ba, fa, Ca, nf._T_acc,
                             float(p.cov_period_s), nf.kf.P, nf.Qc, float(p.accel_bias_tau_s),
                             float(p.gyro_bias_tau_s), sums, use, ss._buf_w, ss._buf_f, ss._k)
        if m == m0:
            return m0
        self._commit_run(items, m0, m, t, dt_imu, wl, fl, sums, k)
        # the filter's state after the run (what _propagate_floats leaves after its last sample)
        nav.lat_rad, nav.lon_rad, nav.h_m = lat, lon, h
        v = (ve, vn, vu)
        nav.v_enu_mps = np.array(v)
        nf._v_floats = (nav.v_enu_mps, v)
        nav.C_bn = np.array(C1).reshape(3, 3)
        if bg1 != bg or ba1 != ba:  # a covariance step decayed the biases
            nav.b_a_mps2, nav.b_g_radps = np.array(ba1), np.array(bg1)
        nf._floats = (nav.C_bn, C1, nav.b_g_radps, bg1, nav.b_a_mps2, ba1)
        nf._fn_acc, nf._C_acc, nf._T_acc, nf._steps = fa, Ca, T_acc, steps
        nf.kf._P = P
        return m

    def _commit_run(self, items: list, m0: int, m: int, t: int, dt_imu: float, wl: tuple,
                    fl: tuple, sums, k: int) -> None:
        """The loop's per-sample state after the run ``items[m0:m]`` (:meth:`_imu_run`): what
        :meth:`_on_imu` and the constraints' bookkeeping leave after its last sample."""
        p, ss, nhc, odo = self.p, self.standstill, self.nhc, self.odometer
        n = m - m0
        self.counters.imu += n
        self.imu_batched += n
        w_b, f_b = items[m - 1][2]
        self.screen._run = 0
        self.screen._w, self.screen._f, self.screen._wl, self.screen._fl = w_b, f_b, list(wl), \
            list(fl)
        self.w_last, self._f_last = w_b, f_b
        self._last_floats = (w_b, f_b, self.screen._wl, self.screen._fl)
        self._last_imu_ns = self._t_ns = t
        self.dt_imu_s = dt_imu
        s0, s1, s2 = sums.tolist()
        odo._w_sum, odo._n = s2, odo._n + n
        if p.nhc_enabled:
            nhc._w_sum, nhc._n = s1, nhc._n + n
        if not p.nhc_enabled or ss.active:  # (NonHolonomic.step at every sample)
            nhc.active = False
        if p.zupt_enabled:  # StandstillDetector.step's window and sums
            ss.dt_imu_s = dt_imu
            ss._w_sum, ss._n, ss._k = s0, ss._n + n, k
            win = ss.window
            for stamp, _, (w, f) in items[m0:m]:
                win.append((stamp, w, f))
            span_ns = int(p.zupt_window_s * _NS)
            while t - win[0][0] > span_ns:
                win.popleft()
        else:
            ss.active = False

    def _on_speed(self, m: OdometerSpeed) -> None:
        """A forward speed (:meth:`~.constraints.Odometer.on_speed`); its gate outcome goes to
        the divergence monitor's rejected-velocity rule (:mod:`.divergence`)."""
        c = self.counters
        ok0, bad0 = c.odom, c.odom_rejected
        self.odometer.on_speed(m, self._t_ns, self.w_last)
        if c.odom != ok0 or c.odom_rejected != bad0:  # an update was tried (not decimated)
            self.monitor.add_velocity(m.stamp_ns, "speed", c.odom != ok0)

    # The latency window adapts (issue 18; decision): a fixed 0.1 s dropped every GNSS epoch and
    # compass message a loaded machine delivered 0.2-0.4 s after the IMU of the same instant (a
    # make test beside four engineers' work: 256 dropped, the mission's tracking RMS 19 deg), and
    # at 5x real time 0.1 s of stamps is 20 ms of wall. Every non-IMU measurement's delivery
    # delay (the newest IMU stamp pushed minus its stamp: how far behind the IMU stream it came,
    # refused ones included) goes into a 10 s sliding maximum; the window's target is 1.5x that
    # maximum (headroom for the next one), at least latency_window_s, at most
    # latency_window_max_s (0.4 s: the low-latency output carries the state over at most 0.5 s
    # of IMU, predict.extrapolate). The first measurements later than the window are still
    # dropped and counted (no state history is kept); the next ones arrive in time. The window
    # moves toward its target by at most half of each advance of the input time (while it
    # widens the processed time keeps moving at half speed: no output gap a controller would
    # see as stale). Delays below 2/3 of latency_window_s (an in-order bag, an unloaded graph)
    # never move it: the same outputs, emitted at the same calls.
    _DELAY_HOLD_NS = 10 * _NS
    _DELAY_HEADROOM = 1.5

    def _note_delay(self, delay_ns: int) -> None:
        now, dq = self._newest_imu_push_ns, self._delays
        while dq and dq[-1][1] <= delay_ns:
            dq.pop()
        dq.append((now, delay_ns))
        while dq[0][0] < now - self._DELAY_HOLD_NS:
            dq.popleft()
        want = min(self._latency_max_ns, max(self._latency_base_ns, int(self._DELAY_HEADROOM * dq[0][1])))
        if want > self._latency_target_ns and want > self.latency_ns + self._latency_base_ns // 2:
            self.warn("latency_window", f"latency window widening to {want / 1e9:.2f} s (measurements "
                      f"{dq[0][1] / 1e9:.2f} s behind the IMU; at most latency_window_max_s)", count=False)
        self._latency_target_ns = want

    def _adapt_window(self, t_ns: int) -> None:
        prev, self._t_in_ns = self._t_in_ns, t_ns
        if prev is None or t_ns <= prev or self.latency_ns == self._latency_target_ns:
            return
        step = (t_ns - prev) // 2
        if self._latency_target_ns > self.latency_ns:
            self.latency_ns = min(self._latency_target_ns, self.latency_ns + step)
        else:
            self.latency_ns = max(self._latency_target_ns, self.latency_ns - step)

    @property
    def latency_window_s(self) -> float:
        """The latency window now [s] (``latency_window_s`` until measurements arrive later than
        2/3 of it behind the IMU)."""
        return self.latency_ns / _NS

    def flush(self) -> list:
        """Process everything queued, ignoring the latency window (end of a bag)."""
        last = self.queue.last_stamp()
        return [] if last is None else self.process_until(last + self.latency_ns)

    def _on_imu(self, stamp: int, w_b, f_b, out: list) -> None:
        """Predict (mechanise, covariance every ``cov_period_s``), the constraints, outputs."""
        c = self.counters
        c.imu += 1
        if self._last_imu_ns is not None and stamp <= self._last_imu_ns:
            self.warn("imu_duplicate", "IMU sample with a repeated stamp dropped")
            return
        # the sample as floats too (issue 18: the screen, the trapezoid means and the rate
        # sums read them; the previous sample's are kept with it in _last_floats)
        w_b, f_b, wl, fl, spike = self.screen.screen_lists(w_b, f_b, w_b.tolist(), f_b.tolist())
        if spike:
            c.imu_rejected += 1
            self.warn("imu_rejected", "IMU spike replaced by the previous sample", count=False)
        gap_s = (stamp - self._last_imu_ns) / _NS if self._last_imu_ns is not None else 0.0
        if gap_s > self.p.imu_max_gap_s:
            self.warn("imu_gap", f"IMU gap of {gap_s:.3f} s (integrated with held rates)")
        elif gap_s > 0.0:  # running mean IMU interval (ZUPT window, twist covariance)
            self.dt_imu_s += 0.01 * (gap_s - self.dt_imu_s)
        if self.filter.nav is None:  # (not the property: per sample, issue 18)
            self.init.on_imu(stamp, w_b, f_b, gap_s, self.w_last, self._last_imu_ns,
                             self.dt_imu_s)
        else:
            dt = (stamp - self._t_ns) / _NS
            # the trapezoid means on floats (the same two roundings as numpy's per element)
            if dt > 0.0:
                if self.filter.reference:
                    self.filter.propagate(dt, 0.5 * (self.w_last + w_b),
                                          0.5 * (self._f_last + f_b))
                else:
                    lw, lf, lwl, lfl = self._last_floats
                    if lw is self.w_last and lf is self._f_last:
                        (w0, w1, w2), (f0, f1, f2) = lwl, lfl
                    else:  # w_last set from outside (tests), or the start
                        w0, w1, w2 = self.w_last.tolist()
                        f0, f1, f2 = self._f_last.tolist()
                    self.filter.propagate(dt, (0.5 * (w0 + wl[0]), 0.5 * (w1 + wl[1]),
                                               0.5 * (w2 + wl[2])),
                                          (0.5 * (f0 + fl[0]), 0.5 * (f1 + fl[1]),
                                           0.5 * (f2 + fl[2])))
            self._t_ns = stamp
            self._constraints(stamp, w_b, f_b, wl)
        self.w_last, self._f_last = w_b, f_b
        self._last_floats = (w_b, f_b, wl, fl)
        self._last_imu_ns = stamp
        if self._t_ns is None:
            self._t_ns = stamp
        self._emit(stamp, out)

    def _constraints(self, stamp: int, w_b, f_b, w_list) -> None:
        """Ground-vehicle constraints after an IMU step (module docstring, 'Constraints');
        ``w_list``: ``w_b`` as 3 floats (the rate sums)."""
        p = self.p
        if p.zupt_enabled:
            self.standstill.step(stamp, w_b, f_b, self.dt_imu_s, w_list)
        else:
            self.standstill.active = False
        # the NHC's and the odometer's rate sums (constraints.add_rate written out: two calls
        # per sample fewer, issue 18), then the NHC when it is due or has to say inactive
        a, b, c = w_list
        nhc = self.nhc
        if p.nhc_enabled:
            s = nhc._w_sum
            s[0] += a
            s[1] += b
            s[2] += c
            nhc._n += 1
        s = self.odometer._w_sum
        s[0] += a
        s[1] += b
        s[2] += c
        self.odometer._n += 1
        if not (p.nhc_enabled and nhc._next_ns is not None and stamp < nhc._next_ns
                and not self.standstill.active):  # (else NonHolonomic.step does nothing)
            nhc.step(stamp, self.standstill.active)

    def advance_to(self, stamp: int) -> bool:
        """Bring the nominal state and covariance to ``stamp`` (last IMU sample held)."""
        if self.nav is None:
            return False
        if stamp > self._t_ns:
            gap = (stamp - self._t_ns) / _NS
            if gap > self.p.imu_max_gap_s:
                self.warn("imu_gap", f"no IMU for {gap:.3f} s before a GNSS measurement")
            self.filter.propagate(gap, self.w_last.copy(), self._f_last.copy())
            self._t_ns = stamp
        self.filter.propagate_cov()
        return True

    # ------------------------------------------------------------------ start, failure
    def align_fix(self, fix: GnssFix) -> None:
        """A fix before the filter runs (:meth:`~.initialisation.SelfInitialiser.on_fix`)."""
        self._align(self.init.on_fix(fix))

    def align_velocity(self, vel: GnssVelocity) -> None:
        """A GNSS velocity before the filter runs."""
        self._align(self.init.on_velocity(vel))

    def _align(self, start: Start | None) -> None:
        if start is None:
            return
        fix = start.fix
        if self._map is None:
            self._set_datum(math.radians(fix.lat_deg), math.radians(fix.lon_deg), fix.alt_m)
        self.filter.start(start.nav, start.P0)
        self._t_ns = max(start.stamp_ns, self._last_imu_ns or start.stamp_ns)
        self._started(start.stamp_ns)
        self.gnss.on_start()

    def initialize(self, stamp_ns: int, nav: NavState, P0: np.ndarray, **coupling) -> None:
        """Start from a given state and covariance (simulation, tests, a known start pose).

        The normal path is the self-initialisation; this skips it. ``coupling``: passed to
        the GNSS coupling's ``on_start`` (the tight filter's clock).
        """
        self.filter.start(nav.copy(), P0)
        self._t_ns = int(stamp_ns)
        if self._map is None:
            self._set_datum(nav.lat_rad, nav.lon_rad, nav.h_m)
        self._started(int(stamp_ns))
        self.gnss.on_start(**coupling)

    def _started(self, stamp: int) -> None:
        self.mode = Mode.LOOSE
        self.last_gnss_ns = stamp
        self.monitor.reset(stamp)

    def _filter_failed(self, stamp: int, why: str) -> None:
        """A non-finite covariance or state, or a singular matrix inside the filter (issue 22):
        never crash, never publish NaN. The filter is dropped and self-initialises again from
        the next IMU window and fixes (the datum is kept, so the map frame does not move);
        counted (``filter_reset``) and reported in the status message."""
        self.counters.filter_reset += 1
        self.warn("filter_reset", f"filter failed ({why}): re-initialising", count=False)
        self.filter.drop()
        self.init.reset()
        self.track.clear()
        self.mode = Mode.INITIALIZING
        self.standstill.reset()
        self.nhc.active = False

    # ------------------------------------------------------------------ updates, recovery
    def gnss_ok(self, stamp: int) -> None:
        """A GNSS update was accepted at ``stamp`` (ends dead reckoning)."""
        self.last_gnss_ns = stamp
        if self.mode == Mode.DEAD_RECKONING:
            self.mode = Mode.LOOSE

    def update(self, y, H, R, gate: float = math.inf):
        """Generic error-state update (pseudorange, constraints, ...): inject on acceptance.

        Parameters as :meth:`ErrorStateKF.update`; the state must be initialised and the
        measurement valid at :attr:`time_ns`.
        """
        if self.nav is None:
            raise RuntimeError("update() before the filter is initialised")
        return self.filter.update(y, H, R, gate)

    def consider_update(self, y, H, R, gate: float = math.inf, channel: str = "along_track"):
        """:meth:`~.navfilter.NavFilter.consider_update` (the along-track or vertical channel
        left alone)."""
        return self.filter.consider_update(y, H, R, gate, channel)

    def recover(self, fix: GnssFix, why: str) -> None:
        """Re-initialise from the GNSS track (:func:`~.recovery.reinitialise`;
        :mod:`.divergence` says when). Counted (``reanchor`` and ``recoveries``), warned and
        reported in the status."""
        sp = reinitialise(self.filter, self.p, fix, self.init.state.last_vel, self.track,
                          self.standstill.window, self.lever_b, self.warn)
        self.counters.reanchor += 1
        self.counters.recoveries += 1
        self.standstill.end_hold()
        # the rejected-velocity rule counted and warned under its own key (its first one is
        # always logged, whatever the fix rules did before)
        key = "velocity_recoveries" if why.startswith(VELOCITY_RUN) else "recoveries"
        self.warn(key, f"{why}: attitude, velocity and biases re-initialised from the "
                  f"GNSS track (speed {sp:.1f} m/s)", count=key != "recoveries")
        self.monitor.reset(fix.stamp_ns)
        self.gnss_ok(fix.stamp_ns)

    # ------------------------------------------------------------------ measurement views
    def standstill_test(self, w_b: np.ndarray, f_b: np.ndarray) -> Standstill:
        """:meth:`~.standstill.StandstillDetector.test` at the current state."""
        self.standstill.dt_imu_s = self.dt_imu_s
        return self.standstill.test(w_b, f_b)

    def nhc_measurement(self, omega_b_radps=None) -> tuple[np.ndarray, np.ndarray]:
        """Innovation and design matrix of the non-holonomic constraint
        (:func:`~.measurements.nhc_model`; default rate: the last IMU sample)."""
        w = self.w_last if omega_b_radps is None else np.asarray(omega_b_radps, dtype=float)
        return self.nhc.measurement(w)

    def odom_measurement(self, speed_mps: float, omega_b_radps=None
                         ) -> tuple[np.ndarray, np.ndarray, float]:
        """Innovation, design matrix and predicted true forward speed of the odometer
        (:func:`~.measurements.odom_model`; default rate: the last IMU sample)."""
        w = self.w_last if omega_b_radps is None else np.asarray(omega_b_radps, dtype=float)
        return self.odometer.measurement(speed_mps, w)

    def yaw_jacobian(self) -> tuple[float, np.ndarray]:
        """:func:`~.measurements.yaw_jacobian` of the current attitude."""
        return meas.yaw_jacobian(self.nav.C_bn)

    # ------------------------------------------------------------------ outputs
    def _set_datum(self, lat: float, lon: float, h: float) -> None:
        self._map = Datum(lat, lon, h)

    def _emit(self, stamp: int, out: list) -> None:
        sch = self._schedule
        if sch._next_out_ns is not None and stamp < sch._next_out_ns and \
                stamp < sch._next_status_ns:  # nothing due (Schedule.due's test, per sample)
            return
        out_due, status_due = sch.due(stamp)
        if out_due and self.filter.nav is not None:
            o = self.output()
            if finite_output(o):
                out.append(o)
            else:  # never publish NaN (issue 22)
                self._filter_failed(stamp, "non-finite output")
        if status_due:
            out.append(self.status())

    def _update_mode(self) -> None:
        if self.nav is None:
            self.mode = Mode.INITIALIZING
        elif self.last_gnss_ns is not None and self._t_ns is not None and \
                (self._t_ns - self.last_gnss_ns) / _NS > self.p.gnss_timeout_s:
            self.mode = Mode.DEAD_RECKONING
        else:
            self.mode = Mode.LOOSE
        self.mode = self.gnss.mode(self.mode)

    def output(self) -> FusionOutput:
        """The fused state now (at :attr:`time_ns`, :func:`~.outputs.fused_output`)."""
        self._update_mode()
        if self.filter.reference:
            return fused_output(self._t_ns, self.nav, self.kf.P, self._map, self.w_last,
                                self.noise.gyro, self.dt_imu_s, self.mode)
        return fused_output_floats(self._t_ns, self.nav, self.kf.P, self._map, self.w_last,
                                   self.noise.gyro, self.dt_imu_s, self.mode,
                                   self._output_kernel)  # a kernel (issue 18)

    def status(self) -> FusionStatus:
        """Health and mode now."""
        self._update_mode()
        c = self.counters
        if self.kf is not None:
            P = self.kf.P
            hstd = math.sqrt(max(P[0, 0] + P[1, 1], 0.0))
            ystd = math.sqrt(max(P[8, 8], 0.0))
            repairs = c.cov_repair
        else:
            hstd = ystd = math.inf
            repairs = 0
        cov_ok = repairs == self._repairs_reported
        self._repairs_reported = repairs
        since = math.inf
        if self.last_gnss_ns is not None and self._t_ns is not None:
            since = max(0.0, (self._t_ns - self.last_gnss_ns) / _NS)
        msg = c.summary()
        if c.odom or c.odom_rejected:
            msg += (f"; odometer {c.odom} updates ({c.odom_rejected} rejected), scale "
                    f"{100.0 * self.odom_scale:+.2f} %" if self._sf is not None else
                    f"; odometer {c.odom} updates ({c.odom_rejected} rejected)")
        nz = self.noise
        if (nz.gyro, nz.accel) != (self.p.gyro_noise_density, self.p.accel_noise_density):
            msg += f"; {nz.describe()}"  # the densities in use differ from the parameters
        if self.mode == Mode.INITIALIZING:
            msg = self.init.describe() + "; " + msg
        st = FusionStatus(
            stamp_ns=self._t_ns if self._t_ns is not None else 0, mode=self.mode,
            satellites_visible=self.sats_used, satellites_used=self.sats_used,
            time_since_gnss_s=since, nis=self.last_nis, nis_dof=self.last_nis_dof,
            updates_accepted=c.fix_accepted + c.vel_accepted,
            updates_rejected=c.fix_rejected + c.vel_rejected, horizontal_std_m=hstd,
            yaw_std_rad=ystd, covariance_ok=cov_ok, zupt_active=self.standstill.active,
            nhc_active=self.nhc.active, message=msg,
            odom_active=self.odometer.active(self._t_ns))
        return self.gnss.decorate_status(st)

    # ------------------------------------------------------------------ warnings
    def warn(self, key: str, msg: str, count: bool = True) -> None:
        """Count ``key`` (when a counter of that name exists) and log the 1st, 2nd, 4th, 8th ...
        occurrence; the last message is :attr:`last_warning` (the node logs it)."""
        if count and hasattr(self.counters, key):
            setattr(self.counters, key, getattr(self.counters, key) + 1)
        n = self._warned.get(key, 0) + 1
        self._warned[key] = n
        self.last_warning = msg
        if n & (n - 1) == 0:  # 1st, 2nd, 4th, 8th ... occurrence
            LOG.warning("%s (x%d)", msg, n)


class LooseFusion(FusionCore):
    """15-state closed-loop error-state GPS/INS filter on ``/gps/fix`` and ``/gps/vel``: the
    :class:`FusionCore` with the loose GNSS coupling (:class:`~.gnss_loose.LooseGnss`).

    Parameters
    ----------
    params : FusionParams
        See :mod:`.params`; defaults are those of ``params/fusion.yaml``.
    """

    def __init__(self, params: FusionParams | None = None, reference: bool = False,
                 jit: bool = False, batch: bool | None = None) -> None:
        super().__init__(params, LooseGnss(), reference=reference, jit=jit, batch=batch)


__all__ = ["FusionCore", "LooseFusion", "Mode", "GnssFix", "GnssVelocity", "OdometerSpeed",
           "FusionOutput", "FusionStatus", "Standstill", "Counters", "InitState"]
