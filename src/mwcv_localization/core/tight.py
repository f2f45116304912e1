"""Tightly coupled GPS/INS fusion and the automatic loose/tight switching (thesis ch.6).

:class:`TightFusion` is the same :class:`~.fusion.FusionCore` as
:class:`~.fusion.LooseFusion` (same queue, mechanisation, self-initialisation, constraints,
recovery and outputs) composed with a different GNSS coupling, :class:`TightGnss`
(:class:`~.gnss_loose.GnssCoupling`: raw epochs, ``mwcv_msgs/msg/GnssRawEpoch``,
:meth:`TightFusion.push_raw_epoch`; the receiver clock as an appended
:class:`~.navfilter.StateBlock`, :class:`ClockState`), with three couplings chosen by the
parameter ``mode``:

* ``loose_raw`` - thesis Fig. 6-1 (a): the 8-state GPS KF (:mod:`.gnss_kf`, Sec. 6.3.1)
  turns every epoch into an enhanced position/velocity solution; the credible ones are fused
  as GNSS fixes/velocities (the loose update, :class:`~.gnss_loose.LooseGnss`).
* ``tight`` - thesis Fig. 6-1 (b): the error state gets the receiver clock offset and drift
  (17 states: eq. 6-11 + ``[b, d]``, ``b = c dt_r`` [m], ``d = c ddt_r`` [m/s]) and every
  usable satellite's pseudorange and pseudorange rate updates it directly (:mod:`.raw`).
* ``switching`` - thesis Sec. 6.2: loosely coupled while enough credible satellites are
  there, tightly coupled below.

Decisions (the thesis gives no details; thesis-gaps.md, ch.6):

* **Clock states.** ``b_dot = d + w_b``, ``d_dot = w_d`` (Brown & Hwang Sec. 9.3, Allan
  coefficients ``clock_h0``, ``clock_h_2``), block-diagonal to the INS error model, so the
  15-state ``Phi``/``Qd`` of :mod:`.ins` are extended by the exact 2x2 clock blocks (the
  nominal ``b`` is propagated with ``d``; :class:`ClockState`). The clock states are always carried (also in the
  loose couplings); while loose they are slaved to the GPS KF's clock (value, variance, no
  cross-covariance) after every loose update, so a switch to tight starts from a clock that
  is consistent with the pseudoranges: no reset, no jump.
* **Tight measurement model.** Antenna ``r_a = r + C_b^n l`` (lever arm ``lever_arm_m``),
  ``v_a = v + C_b^n (omega x l)``; residuals ``P_c - (|s - r_a| + b)`` and
  ``Pdot_c - (u . (v_s - v_a) + d)``. Design rows (error "true minus estimated", attitude
  ``C_true = exp([phi x]) C``): pseudorange ``[-u^T, 0, u^T [C l x], 0, 0, 1, 0]``; rate
  ``[g^T, -u^T, u^T [C (omega x l) x] - g^T [C l x], 0, -u^T C [l x], 0, 1]`` with ``u`` the
  ENU unit line of sight and ``g`` the gradient of the rate with respect to position
  (:func:`.raw.predict_pseudorange_rate`); the rows are :func:`.measurements.raw_rows`.
* **Updates and outlier rejection.** One linearisation per epoch; sequential scalar updates
  (highest elevation first; identical to the batch update for uncorrelated noise), each gated
  on its own NIS at ``raw_gate_probability`` (chi-square, 1 dof): a bad satellite is dropped
  alone, the others are used. Pseudorange and rate of a satellite are gated separately. If
  every pseudorange (>= 2) of an epoch is rejected but they agree after removing their median,
  the receiver clock jumped: ``b`` is re-anchored (counted) and the epoch redone; the same for
  the rates and ``d``.
* **Switching rule** (:class:`CouplingSwitch`). "Usable" satellites: GPS, valid, above
  ``raw_elevation_mask_deg`` and ``raw_cn0_mask_dbhz``, seen from the INS position. A loose
  epoch needs a *credible* GPS KF solution (>= ``switch_min_satellites`` pseudoranges
  accepted, PDOP <= ``gpskf_max_pdop``, horizontal sigma <= ``gpskf_max_hstd_m``) that is
  *consistent* with the INS (NIS of the fix against the predicted antenna position below the
  fix gate, ``gate_probability``, 3 dof): this is how "the GPS signal lacks credibility"
  (Sec. 6.2) is read. LOOSE -> TIGHT at once when the usable count falls below
  ``switch_min_satellites`` or the loose epoch is not possible (the loose filter would have
  nothing to use). TIGHT -> LOOSE only after ``switch_up_epochs`` consecutive epochs with at
  least ``switch_min_satellites + switch_up_margin`` usable satellites and a possible loose
  epoch (hysteresis in count and time: no chattering at the threshold, and the GPS KF has
  re-converged before its solution is trusted again).
* **No jump at a switch.** Nothing is re-initialised at a switch: the INS state, its
  covariance and (thanks to the slaving) the clock carry over, so the output only moves by an
  ordinary measurement update. The loose re-entry waits for the consistency test above.
* **Modes in the outputs.** ``FusionOutput.mode`` / ``LocalizationStatus.mode`` are
  ``LOOSE`` or ``TIGHT`` (the coupling of the last GNSS epoch), ``DEAD_RECKONING`` when no GNSS
  update was accepted for ``gnss_timeout_s``, ``INITIALIZING`` before the first fix; switches
  are logged in :attr:`TightFusion.switch_log`.
* **Initialisation** uses the GPS KF's first credible solution as the fix/velocity of
  :mod:`.initialisation` (all modes): the tight filter starts once one
  epoch with >= 4 satellites was seen. ``gps/fix`` and ``gps/vel`` pushed into a
  :class:`TightFusion` are ignored (counted): the raw epochs are the only GNSS source.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from . import measurements as meas
from .eskf import chi2_gate
from .fusion import FusionCore
from .gnss_kf import GpsKF, GpsSolution, clock_qd
from .gnss_loose import GnssCoupling, LooseGnss
from .ins import N_STATES, POS, NavState
from .navfilter import StateBlock
from .params import FusionParams
from .queue import KIND_RAW
from .raw import RawEpoch, RawMeasurement, RawWeights, UsableSat
from .types import FusionStatus, GnssFix, GnssVelocity, Mode, Residual

from mwcv_msgs_py.units import C_MPS, NS_PER_S as _NS

CLK_B, CLK_D = N_STATES, N_STATES + 1  # indices of the clock states (15, 16)
N_TIGHT = N_STATES + 2
CLOCK = slice(N_STATES, N_TIGHT)
RAW_MODES = ("loose_raw", "tight", "switching")
_CLOCK_UNKNOWN_VAR = (1e-3 * C_MPS) ** 2  # +-1 ms when nothing better is known


def parse_svids(text: str) -> tuple[set[int], float]:
    """``"10, 27"`` -> ({10, 27}, 0.0); ``"27@20"`` -> ({27}, 20.0): excluded from 20 s after
    the first raw epoch on (``raw_exclude_svids``). ValueError names the bad entry."""
    text, _, after = text.partition("@")
    try:
        after_s = float(after) if after.strip() else 0.0
    except ValueError:
        raise ValueError(f"raw_exclude_svids: start {after!r} after '@' is not seconds") from None
    out = set()
    for tok in text.replace(",", " ").split():
        tok = tok.upper().lstrip("G")
        if not tok.isdigit() or not 1 <= int(tok) <= 63:
            raise ValueError(f"raw_exclude_svids: {tok!r} is not a GPS PRN (1..63)")
        out.add(int(tok))
    return out, after_s


class ClockState(StateBlock):
    """The receiver clock ``[b, d]`` appended to the INS error state (states 15, 16):
    ``Phi = [[1, T], [0, 1]]``, ``Qd`` from the Allan coefficients (:func:`~.gnss_kf.clock_qd`),
    the nominal ``b`` propagated with ``d``; the nominal values live in ``gnss.clk``."""

    size = 2

    def __init__(self, gnss: "TightGnss", h0: float, h_2: float) -> None:
        self.gnss = gnss
        self.h0, self.h_2 = h0, h_2

    def transition(self, T: float):
        return np.array([[1.0, T], [0.0, 1.0]]), clock_qd(self.h0, self.h_2, T)

    def propagate_nominal(self, T: float) -> None:
        self.gnss.clk[0] += self.gnss.clk[1] * T

    def inject(self, dx: np.ndarray) -> None:
        self.gnss.clk = self.gnss.clk + dx


class CouplingSwitch:
    """The switching rule with hysteresis (module docstring, 'Switching rule').

    Examples
    --------
    >>> s = CouplingSwitch(min_satellites=4, up_margin=1, up_epochs=2)
    >>> [s.step(n, True).name for n in (8, 4, 3, 4, 5, 5, 5)]
    ['LOOSE', 'LOOSE', 'TIGHT', 'TIGHT', 'TIGHT', 'LOOSE', 'LOOSE']
    """

    def __init__(self, min_satellites: int = 4, up_margin: int = 1, up_epochs: int = 5,
                 start: Mode = Mode.LOOSE) -> None:
        self.min_sats, self.up_margin, self.up_epochs = min_satellites, up_margin, up_epochs
        self.state = start
        self.good = 0

    def step(self, n_usable: int, loose_possible: bool) -> Mode:
        if self.state == Mode.LOOSE:
            if n_usable < self.min_sats or not loose_possible:
                self.state, self.good = Mode.TIGHT, 0
        else:
            if n_usable >= self.min_sats + self.up_margin and loose_possible:
                self.good += 1
            else:
                self.good = 0
            if self.good >= self.up_epochs:
                self.state, self.good = Mode.LOOSE, 0
        return self.state


@dataclass
class RawCounters:
    """What the raw-GNSS side saw (added to the summary of ``mwcv fuse``)."""

    epochs: int = 0
    epochs_invalid: int = 0
    late: int = 0
    fix_ignored: int = 0  # gps/fix, gps/vel pushed into a TightFusion
    loose_epochs: int = 0
    tight_epochs: int = 0
    no_update_epochs: int = 0
    pr_accepted: int = 0
    pr_rejected: int = 0
    prr_accepted: int = 0
    prr_rejected: int = 0
    clock_reanchor: int = 0
    switches_to_tight: int = 0
    switches_to_loose: int = 0
    nis_sum: float = 0.0
    nis_dof: int = 0
    ignored: dict = field(default_factory=dict)


class TightGnss(GnssCoupling):
    """Raw GNSS epochs: the GPS KF, the loose/tight coupling and its switch, the clock states
    and the per-satellite updates (module docstring). Its loose epochs go through a
    :class:`~.gnss_loose.LooseGnss` (``self.loose``) of the same core."""

    kinds = (KIND_RAW,)

    def __init__(self, p: FusionParams) -> None:
        self.p = p
        self.coupling_mode = p.mode

        def weights() -> RawWeights:
            return RawWeights(p.raw_elevation_mask_deg, p.raw_cn0_mask_dbhz,
                              p.raw_pr_sigma_zenith_m, p.raw_prr_sigma_zenith_mps,
                              p.raw_cn0_ref_dbhz)

        self.weights = weights()
        self.gkf = GpsKF(weights(), p.gpskf_accel_psd_h, p.gpskf_accel_psd_v, p.clock_h0,
                         p.clock_h_2, p.raw_gate_probability, p.switch_min_satellites,
                         p.gpskf_max_pdop, p.gpskf_max_hstd_m)
        start = Mode.TIGHT if p.mode == "tight" else Mode.LOOSE
        self.switch = CouplingSwitch(p.switch_min_satellites, p.switch_up_margin,
                                     p.switch_up_epochs, start)
        self.coupling = start
        self.clk = np.zeros(2)  # nominal [b, d]
        self.clock = ClockState(self, p.clock_h0, p.clock_h_2)
        self.raw_counters = RawCounters()
        self.switch_log: list[tuple] = []  # (stamp, from, to, n_usable, reason)
        self.last_residuals: list[Residual] = []
        self.last_gps: GpsSolution | None = None
        self.sat_gate = chi2_gate(p.raw_gate_probability, 1)
        self.sats_visible = 0
        self.n_usable = 0
        self._epoch_nis = 0.0
        self._tight_rejects = 0
        self._exclude, self._exclude_after_s = parse_svids(p.raw_exclude_svids)
        self._first_raw_ns: int | None = None
        self.loose = LooseGnss()

    def attach(self, core) -> None:
        super().attach(core)
        self.loose.attach(core)

    # ------------------------------------------------------------------ input side
    def push_raw_epoch(self, epoch: RawEpoch) -> None:
        """Queue a raw GNSS epoch (stamp = receive time, GPS time scale ns)."""
        if not isinstance(epoch, RawEpoch):
            raise TypeError("push_raw_epoch expects a core.raw.RawEpoch")
        if self._first_raw_ns is None:
            self._first_raw_ns = int(epoch.stamp_ns)
        if self._exclude and epoch.stamp_ns - self._first_raw_ns >= self._exclude_after_s * _NS:
            epoch = RawEpoch(epoch.stamp_ns, [m for m in epoch.measurements
                                              if not (m.system == 0 and m.svid in self._exclude)],
                             epoch.gps_week, epoch.gps_tow_s)
        if not epoch.measurements:
            self.raw_counters.epochs_invalid += 1
        self.core.push(int(epoch.stamp_ns), KIND_RAW, epoch)

    def refuse(self, what: str) -> bool:
        """gps/fix and gps/vel are not used: the raw epochs are the only GNSS source."""
        self.raw_counters.fix_ignored += 1
        if what == "fix":
            self.core.warn("fix_ignored", "gps/fix ignored: the raw epochs are the GNSS source "
                           f"in mode {self.coupling_mode}", count=False)
        return True

    def on_measurement(self, kind: int, stamp: int, payload) -> None:
        if kind == KIND_RAW:
            self.on_raw(payload)
        else:
            super().on_measurement(kind, stamp, payload)

    # ------------------------------------------------------------------ state extension
    def on_start(self, clock=None, cov=None, from_gps: bool = True) -> None:
        """Append the clock states to the 15-state filter the core started: the GPS KF's
        clock when there is one (``from_gps``), else ``clock``/``cov`` (default unknown,
        +-1 ms)."""
        g = self.last_gps
        if from_gps and g is not None:
            clock, cov = g.clock_m, g.cov_clock
        if clock is None:
            clock, cov = np.zeros(2), np.diag([_CLOCK_UNKNOWN_VAR, 1e4])
        self.core.filter.add_block(self.clock, cov)
        self.clk = np.asarray(clock, dtype=float).copy()

    # ------------------------------------------------------------------ raw epochs
    def on_raw(self, ep: RawEpoch) -> None:
        core = self.core
        rc = self.raw_counters
        rc.epochs += 1
        g = self.gkf.step(ep)
        if g is not None and g.stamp_ns == ep.stamp_ns:
            self.last_gps = g
        else:
            g = None
        self.sats_visible = sum(1 for m in ep.measurements if m.system == 0)
        if core.nav is None:
            if g is not None and g.credible:
                vel, fix = self._gnss_from_gps(g)
                self.loose.on_velocity(vel)  # same order as the queue: velocity, then fix
                self.loose.on_fix(fix)
            return
        if ep.stamp_ns < core.time_ns:
            rc.late += 1
            core.warn("late", "raw GNSS epoch older than the filter time dropped")
            return
        core.advance_to(ep.stamp_ns)
        r_a, v_a, la, lv = self.antenna()
        nav = core.nav
        sats = self.weights.select(ep, r_a, nav.lat_rad, nav.lon_rad)
        self.n_usable = len(sats)
        if self.coupling_mode == "loose_raw":
            coupling = Mode.LOOSE
            loose_ok = g is not None and g.credible
        else:
            loose_ok = g is not None and g.credible and self._consistent(g)
            if self.coupling_mode == "tight":
                coupling = Mode.TIGHT
            else:
                coupling = self.switch.step(len(sats), loose_ok)
        if coupling != self.coupling:
            why = ("satellites" if len(sats) < self.switch.min_sats else
                   "no GPS KF solution" if g is None else
                   "GPS KF not credible" if not g.credible else
                   "GPS KF inconsistent with the INS" if not loose_ok else "recovered")
            self.switch_log.append((ep.stamp_ns, self.coupling.name, coupling.name, len(sats),
                                    why))
            if coupling == Mode.TIGHT:
                rc.switches_to_tight += 1
            else:
                rc.switches_to_loose += 1
            self.coupling = coupling
        if coupling == Mode.LOOSE:
            if loose_ok:
                vel, fix = self._gnss_from_gps(g)
                self.loose.on_velocity(vel)
                self.loose.on_fix(fix)
                self._slave_clock(g)
                rc.loose_epochs += 1
            else:
                rc.no_update_epochs += 1
        else:
            if self._tight_update(ep.stamp_ns, sats):
                rc.tight_epochs += 1
            else:
                rc.no_update_epochs += 1
        rc.ignored = dict(self.weights.ignored)

    def antenna(self):
        """Antenna ECEF position and velocity; lever arm ``C l`` and ``C (omega x l)`` (ENU)
        (:func:`~.measurements.gnss_antenna`)."""
        core = self.core
        return meas.gnss_antenna(core.nav, core.lever_b, core.w_last)

    def _gnss_from_gps(self, g: GpsSolution) -> tuple[GnssVelocity, GnssFix]:
        cov = self.core.fix_covariance(g.cov_enu_m2, 3)
        lo = self.p.vel_min_std_mps**2
        var = np.maximum(np.diag(g.cov_v_enu), lo)
        return (GnssVelocity(g.stamp_ns, g.v_enu_mps.copy(), np.arange(3), var),
                GnssFix(g.stamp_ns, g.lat_deg, g.lon_deg, g.alt_m, cov, g.n_used))

    def _consistent(self, g: GpsSolution) -> bool:
        """GPS KF fix against the INS-predicted antenna position: NIS below the fix gate."""
        core = self.core
        R = core.fix_covariance(g.cov_enu_m2, 3)
        y, H, R = meas.fix_model(core.nav, core.lever_b, core.kf.n, g.lat_deg, g.lon_deg,
                                 g.alt_m, R)
        _, nis = core.kf.innovation(y, H, R)
        return nis <= chi2_gate(self.p.gate_probability, 3)

    def _slave_clock(self, g: GpsSolution) -> None:
        kf = self.core.kf
        P = kf.P.copy()
        P[CLOCK, :] = 0.0
        P[:, CLOCK] = 0.0
        P[CLOCK, CLOCK] = g.cov_clock
        kf.P = P
        self.clk = g.clock_m.copy()

    # ------------------------------------------------------------------ tight update
    def residuals(self, sats: list[UsableSat]) -> tuple[list[Residual], list[Residual]]:
        """Pseudorange and rate innovations and design rows at the current nominal state
        (:func:`~.measurements.raw_rows`)."""
        core = self.core
        return meas.raw_rows(core.nav, core.lever_b, core.kf.n, core.w_last, self.clk, CLK_B,
                             CLK_D, sats)

    def _sequential(self, rows: list[Residual], dx: np.ndarray, key: str):
        """Gated sequential scalar updates accumulating into ``dx``; accepted rows."""
        rc = self.raw_counters
        kf = self.core.kf
        acc = []
        for r in rows:
            H = r.H.reshape(1, -1)
            y = np.array([r.y - float(r.H @ dx)])
            res = kf.update(y, H, np.array([[r.R]]), self.sat_gate)
            if res.accepted:
                dx += res.dx
                acc.append(r)
                self._epoch_nis += res.nis
                rc.nis_sum += res.nis
                rc.nis_dof += 1
                setattr(rc, key + "_accepted", getattr(rc, key + "_accepted") + 1)
            else:
                setattr(rc, key + "_rejected", getattr(rc, key + "_rejected") + 1)
        return acc

    def _common_jump(self, rows: list[Residual], idx: int) -> bool:
        """All rows rejected but consistent among themselves: re-anchor clock state ``idx``."""
        y = np.array([r.y for r in rows])
        sig = np.sqrt(np.array([r.R for r in rows]))
        med = float(np.median(y))
        if not np.all(np.abs(y - med) < 5.0 * sig + (5.0 if idx == CLK_B else 0.5)):
            return False
        self.clk[idx - N_STATES] += med
        kf = self.core.kf
        P = kf.P.copy()
        P[idx, :] = 0.0
        P[:, idx] = 0.0
        P[idx, idx] = 4.0 * float(np.max(sig)) ** 2
        kf.P = P
        self.raw_counters.clock_reanchor += 1
        self.core.warn("clock_reanchor", f"receiver clock {'offset' if idx == CLK_B else 'drift'} "
                       f"re-anchored by {med:.1f} (all satellites agreed on a jump)", count=False)
        return True

    def _tight_update(self, stamp: int, sats: list[UsableSat]) -> bool:
        """Per-satellite pseudorange and rate updates of one epoch; True if any accepted."""
        core = self.core
        if not sats:
            self.last_residuals = []
            return False
        core.filter.propagate_cov()
        self._epoch_nis = 0.0
        pr, prr = self.residuals(sats)
        dx = np.zeros(core.kf.n)
        acc = self._sequential(pr, dx, "pr")  # rejected rows change neither P nor dx
        if not acc and len(pr) >= 2 and self._common_jump(pr, CLK_B):
            pr, prr = self.residuals(sats)  # at the re-anchored clock
            acc = self._sequential(pr, dx, "pr")
        acc_r = self._sequential(prr, dx, "prr")
        if not acc_r and len(prr) >= 2:
            adj = [Residual(r.svid, r.kind, r.y - float(r.H @ dx), r.H, r.R, r.elevation_rad)
                   for r in prr]
            if self._common_jump(adj, CLK_D):
                _, prr = self.residuals(sats)
                acc_r = self._sequential(prr, dx, "prr")
        self.last_residuals = pr + prr
        if not acc and pr:
            self._tight_rejects += 1
            if self._tight_rejects >= self.p.gate_max_consecutive:
                self._inflate(pr)
        else:
            self._tight_rejects = 0
        if not acc and not acc_r:
            return False
        core.filter.inject(dx)
        core.last_nis_dof = len(acc) + len(acc_r)
        core.last_nis = self._epoch_nis
        core.sats_used = len(acc)
        core.gnss_ok(stamp)
        return True

    def _inflate(self, pr: list[Residual]) -> None:
        """``gate_max_consecutive`` tight epochs with every pseudorange rejected (and no common
        clock jump): the INS drifted beyond its covariance (e.g. a long outage). Like the loose
        re-anchoring, stop trusting the prediction: the position variance grows by the largest
        squared residual, so the next epoch's satellites pass the gate and pull it back."""
        core = self.core
        y2 = max(r.y * r.y for r in pr)
        P = core.kf.P.copy()
        P[POS, POS] += np.eye(3) * y2
        P[CLK_B, CLK_B] += y2
        core.kf.P = P
        core.counters.reanchor += 1
        self._tight_rejects = 0
        core.warn("tight_inflate", f"{self.p.gate_max_consecutive} tight epochs rejected in a "
                  f"row: position variance inflated by {y2:.0f} m^2", count=False)

    # ------------------------------------------------------------------ outputs
    def mode(self, base: Mode) -> Mode:
        return Mode.TIGHT if base == Mode.LOOSE and self.coupling == Mode.TIGHT else base

    def decorate_status(self, st: FusionStatus) -> FusionStatus:
        rc = self.raw_counters
        st.satellites_visible = self.sats_visible
        st.updates_accepted += rc.pr_accepted + rc.prr_accepted
        st.updates_rejected += rc.pr_rejected + rc.prr_rejected
        st.message = (f"{self.coupling_mode}: coupling {self.coupling.name}, "
                      f"{self.n_usable} usable satellites; " + st.message)
        return st

    def raw_summary(self) -> dict:
        d = asdict(self.raw_counters)
        d["gps_kf"] = dict(self.gkf.counters)
        d["switch_log"] = [list(x) for x in self.switch_log]
        return d


class TightFusion(FusionCore):
    """17-state tightly coupled GPS/INS filter with the loose/tight switching of thesis ch.6:
    the :class:`~.fusion.FusionCore` composed with :class:`TightGnss` (``self.gnss``).

    Parameters
    ----------
    params : FusionParams
        ``mode`` must be one of ``loose_raw``, ``tight``, ``switching``; the ``raw_*``,
        ``clock_*``, ``gpskf_*`` and ``switch_*`` parameters configure this class.

    Examples
    --------
    Per raw epoch (``stamp_ns`` = receive time; measurements as in ``GnssMeasurement.msg``)::

        fusion = TightFusion(FusionParams(mode="switching"))
        fusion.push_imu(t_ns, omega, accel)
        fusion.push_raw_epoch(RawEpoch(t_ns, [RawMeasurement(...), ...]))
        for item in fusion.process_until(now_ns): ...
    """

    def __init__(self, params: FusionParams | None = None, jit: bool = False) -> None:
        params = params if params is not None else FusionParams(mode="switching")
        if params.mode not in RAW_MODES:
            raise ValueError(f"TightFusion needs mode in {RAW_MODES}, got {params.mode!r} "
                             "(mode 'loose' is LooseFusion on gps/fix)")
        super().__init__(params, TightGnss(params), jit=jit)

    def push_raw_epoch(self, epoch: RawEpoch) -> None:
        """Queue a raw GNSS epoch (stamp = receive time, GPS time scale ns)."""
        self.gnss.push_raw_epoch(epoch)

    def initialize(self, stamp_ns: int, nav: NavState, P0: np.ndarray, clock_m=None,
                   clock_cov=None) -> None:
        """Known start (tests, simulation): INS state, its 15x15 ``P0``, optional clock
        ``[b, d]`` [m, m/s] and its 2x2 covariance (default: unknown, +-1 ms)."""
        if clock_m is not None and clock_cov is None:
            clock_cov = np.diag([1.0, 0.01])
        super().initialize(stamp_ns, nav, P0[:N_STATES, :N_STATES], clock=clock_m,
                           cov=clock_cov, from_gps=False)

    # the coupling's state, for the tools and tests
    clk = property(lambda self: self.gnss.clk,
                   lambda self, v: setattr(self.gnss, "clk", np.asarray(v, dtype=float)))
    raw_counters = property(lambda self: self.gnss.raw_counters)
    switch_log = property(lambda self: self.gnss.switch_log)
    coupling = property(lambda self: self.gnss.coupling)
    coupling_mode = property(lambda self: self.gnss.coupling_mode)
    weights = property(lambda self: self.gnss.weights)
    last_residuals = property(lambda self: self.gnss.last_residuals)
    last_gps = property(lambda self: self.gnss.last_gps)

    def residuals(self, sats: list[UsableSat]) -> tuple[list[Residual], list[Residual]]:
        """:meth:`TightGnss.residuals`."""
        return self.gnss.residuals(sats)

    def raw_summary(self) -> dict:
        return self.gnss.raw_summary()


__all__ = ["TightFusion", "TightGnss", "ClockState", "CouplingSwitch", "RawCounters",
           "Residual", "RawEpoch", "RawMeasurement", "RAW_MODES", "N_TIGHT", "CLK_B", "CLK_D"]
