"""The GNSS side of the fusion core behind a small interface (issue 15 item 6), and its
loosely coupled implementation. No rclpy.

Both filters (:class:`~.fusion.LooseFusion`, :class:`~.tight.TightFusion`) are the same
:class:`~.fusion.FusionCore` (queue, INS, self-initialisation, constraints, recovery,
outputs) and differ only by their :class:`GnssCoupling`:

* :class:`LooseGnss` - the receiver's fixes and velocities (``/gps/fix``, ``/gps/vel``):
  position rows with the lever arm and GNSS velocity rows (:mod:`.measurements`), gated at
  ``gate_probability`` with the floored gate noise, their NIS fed to the
  :class:`~.divergence.DivergenceMonitor`, which decides a recovery.
* :class:`~.tight.TightGnss` - raw epochs (pseudoranges and rates, the receiver clock as
  appended states), which runs a :class:`LooseGnss` for its loose epochs.

A coupling uses only the core's public part API: ``filter`` (the
:class:`~.navfilter.NavFilter`), ``advance_to``, ``gnss_ok``, ``recover``, ``align_fix`` /
``align_velocity`` (while initialising), ``warn``, ``counters``, ``monitor``, ``track``,
``noise``, ``init``, ``p``, ``lever_b``, ``w_last``, ``time_ns`` and the GNSS health fields
``last_nis``, ``last_nis_dof``, ``sats_used``.
"""
from __future__ import annotations

import math

from . import measurements as meas
from .eskf import chi2_gate
from .queue import KIND_FIX, KIND_VEL
from .types import FusionStatus, GnssFix, GnssVelocity, Mode


class GnssCoupling:
    """The interface: what the core asks of its GNSS side (defaults: nothing to do)."""

    kinds: tuple = ()  # queue kinds this coupling processes (:mod:`.queue`)

    def attach(self, core) -> None:
        """Called once by the core that owns this coupling."""
        self.core = core

    def refuse(self, what: str) -> bool:
        """True when pushed ``"fix"`` / ``"velocity"`` input is not this coupling's source."""
        return False

    def on_measurement(self, kind: int, stamp: int, payload) -> None:
        raise ValueError(f"unknown measurement kind {kind}")

    def on_start(self, **kw) -> None:
        """The filter (re)started (self-initialisation or ``initialize``): append states."""

    def mode(self, base: Mode) -> Mode:
        """The reported mode, given the core's (INITIALIZING / LOOSE / DEAD_RECKONING)."""
        return base

    def decorate_status(self, st: FusionStatus) -> FusionStatus:
        return st


class LooseGnss(GnssCoupling):
    """Fix and GNSS velocity updates (module docstring)."""

    kinds = (KIND_FIX, KIND_VEL)

    def on_measurement(self, kind: int, stamp: int, payload) -> None:
        if kind == KIND_FIX:
            self.on_fix(payload)
        elif kind == KIND_VEL:
            self.on_velocity(payload)
        else:
            super().on_measurement(kind, stamp, payload)

    def _ready(self, m, align, what: str) -> bool:
        """The guard every GNSS measurement passes first: no navigation state yet -> it goes to
        the alignment (``align(m)``); older than the filter time -> dropped and warned as
        ``late``; else the filter is advanced to its stamp. True when it is to be used."""
        core = self.core
        if core.filter.nav is None:
            align(m)
            return False
        if m.stamp_ns < core.time_ns:
            core.warn("late", f"{what} older than the filter time dropped")
            return False
        core.advance_to(m.stamp_ns)
        return True

    def on_fix(self, fix: GnssFix) -> None:
        """A position fix: gated update, then the divergence monitor (maybe a recovery)."""
        core = self.core
        nf = core.filter
        if not self._ready(fix, core.align_fix, "fix"):
            return
        core.track.add(fix.stamp_ns, fix.lat_deg, fix.lon_deg, fix.alt_m, fix.cov_enu_m2,
                       meas.yaw_jacobian(nf.nav.C_bn)[0])
        y, H, R = meas.fix_model(nf.nav, core.lever_b, nf.kf.n, fix.lat_deg, fix.lon_deg,
                                 fix.alt_m, fix.cov_enu_m2)
        res = nf.kf.update(y, H, R, chi2_gate(core.p.gate_probability, 3),
                           R_gate=meas.gate_floor(R, core.p.gate_min_std_m))
        core.last_nis, core.last_nis_dof = res.nis, 3
        c = core.counters
        if res.accepted:
            nf.inject(res.dx)
            c.fix_accepted += 1
            c.nis_fix_sum += res.nis
            c.nis_fix_dof_sum += 3
            core.gnss_ok(fix.stamp_ns)
            core.sats_used = fix.satellites
        else:
            c.fix_rejected += 1
            core.warn("fix_rejected", f"fix rejected by the innovation gate (NIS {res.nis:.1f})",
                      count=False)
        nis_dof = core.monitor.window_nis_per_dof
        why = core.monitor.add_fix(fix.stamp_ns, res.nis, 3, res.accepted)
        if why is not None:
            if why.startswith("windowed NIS") and nis_dof > 1.0:
                # accepted fixes but an over-confident filter: Q too small for this IMU (in
                # situ noise not seen at a standstill); sigma scales with sqrt(NIS / dof)
                core.noise.inflate(min(math.sqrt(nis_dof), 4.0))
            core.recover(fix, why)

    def on_velocity(self, vel: GnssVelocity) -> None:
        """A GNSS velocity of the antenna: gated update on the measured axes."""
        core = self.core
        nf = core.filter
        if not self._ready(vel, core.align_velocity, "GNSS velocity"):
            return
        ax = vel.axes
        y, H, R = meas.gnss_velocity_model(nf.nav, core.lever_b, nf.kf.n, core.w_last,
                                           vel.v_enu_mps, ax, vel.var)
        res = nf.kf.update(y, H, R, chi2_gate(core.p.gate_probability, len(ax)),
                           R_gate=meas.gate_floor(R, core.p.gate_min_std_mps))
        c = core.counters
        if res.accepted:
            nf.inject(res.dx)
            c.vel_accepted += 1
            # an accepted velocity does not end a run of rejected fixes (the monitor counts
            # fixes only): after a long outage the velocity is re-acquired at once while the
            # position may stay outside the gate
            core.gnss_ok(vel.stamp_ns)
        else:
            c.vel_rejected += 1
            core.warn("vel_rejected", f"GNSS velocity rejected by the gate (NIS {res.nis:.1f})",
                      count=False)
        core.monitor.add_velocity(vel.stamp_ns, "gnss_velocity", res.accepted)
        core.init.state.last_vel = vel


__all__ = ["GnssCoupling", "LooseGnss"]
