"""Divergence detection for the fusion core (issue 15 item 2; fusion-robustness.md b1-b4). No rclpy.

:class:`DivergenceMonitor` watches the GNSS fix innovations and says when the filter must be
re-initialised from the GNSS track (:meth:`~.fusion.LooseFusion.recover`):

* **Rejected-fix run.** Fixes rejected for ``reject_timeout_s`` (or ``gate_max_consecutive``
  in a row, whichever comes first): an inconsistent filter gates out good fixes, and good fixes
  must never stay rejected for more than a few seconds.
* **Windowed NIS.** Over the last ``nis_window_s`` the sum of the fixes' NIS (computed with
  the measurement's own ``R``, accepted and rejected alike) is chi-square with the summed
  degrees of freedom for a consistent filter; above its ``nis_alarm_probability`` quantile the
  filter is over-confident (a ``Q`` too small for this IMU, a wrong attitude or bias): accepted
  fixes then pull the state but the errors that caused them stay. At least
  ``nis_min_count`` fixes are needed, and the mean NIS per degree of freedom must also exceed
  ``nis_alarm_ratio`` (4: the real error twice the filter's sigma). Decision: real GNSS errors
  are correlated in time (multipath, RTK ambiguity drift), so over 80 fixes of a 4 Hz receiver
  the chi-square bound alone fires on a healthy filter (the walk recording: NIS/dof 2.4-2.7 in
  20 s windows, and every reset before an outage cost metres).

* **Rejected velocity run** (issue 18 context, the fault test's flake): the velocity-type
  inputs rejected for ``reject_timeout_s``: over the last ``reject_timeout_s``, with three or
  more measurements, either every source that reported (odometer forward speed, GNSS
  velocity) had at least ``vel_reject_share`` of its measurements rejected, each spread over
  at least half that time, or every GNSS velocity (three or more over half that time) was
  rejected. A filter whose velocity is confidently wrong (started at rest while the vehicle
  drove at 1.5 m/s) rejects every speed and GNSS velocity at once, while the fixes, whose
  sigma is metres, still pass for ~10 s and the fixes' rules stay silent: the estimate lagged
  20 m behind and nothing re-initialised it (fusion-robustness.md b3: every reject path needs
  a timeout). A filter whose heading is wrong at the right speed has its speeds accepted and
  only its GNSS velocities (the one input that sees the heading) rejected. Checked at a fix
  (the recovery anchors the position on it). Decisions: a *share*, not a run of consecutive
  rejections, because a diverged filter's velocity swings through the truth and takes a few
  measurements on the way (the reproduced flake, with the old start: 26 of 30 speeds and 2 of
  3 GNSS velocities rejected over 2 s); *every* source for the share, so one faulty odometer
  (wrong units, a slipping wheel) beside a good GNSS velocity re-initialises nothing; the
  GNSS velocity alone only when it is rejected without exception (at 1 Hz a share of 2 of 4
  is what a filter rejecting a quarter of them at random shows every minute). A healthy
  filter rejects 1e-4 of them (``gate_probability``). Its own cooldown of
  ``recover_cooldown_s`` after it acted (a wrong odometer that is the only velocity source
  would otherwise reset every ``reject_timeout_s``); the start does not silence it (that is
  when it is needed).

The fix rules share a cooldown of ``recover_cooldown_s`` after a recovery (a re-initialised
filter needs a few fixes to settle; repeated resets during straight cruising would random-walk
the yaw, fusion-robustness.md b4 pitfalls).

The gates themselves cannot lock the filter out either: the NIS gate uses
``R_gate = max(R, gate_min_std^2)`` (b1): a centimetre fix covariance gives a centimetre
``R`` for the gain but a 0.3 m gate, so a filter that is a decimetre off still accepts it.
"""
from __future__ import annotations

from collections import deque

from .eskf import chi2_gate

from mwcv_msgs_py.units import NS_PER_S as _NS

VELOCITY_RUN = "velocity-type inputs rejected"  # the reason's prefix (counted apart)


class DivergenceMonitor:
    def __init__(self, window_s: float, probability: float, min_count: int,
                 reject_timeout_s: float, max_consecutive: int, cooldown_s: float,
                 min_ratio: float = 4.0, vel_reject_share: float = 0.5) -> None:
        self.min_ratio = float(min_ratio)
        self.vel_reject_share = float(vel_reject_share)
        self._vel: deque = deque()  # (stamp, source, accepted) of the last reject_timeout_s
        self._vel_quiet_until_ns: int | None = None
        self.window_ns = int(window_s * _NS)
        self.probability = probability
        self.min_count = int(min_count)
        self.reject_timeout_ns = int(reject_timeout_s * _NS)
        self.max_consecutive = int(max_consecutive)
        self.cooldown_ns = int(cooldown_s * _NS)
        self._win: deque = deque()  # (stamp, nis, dof)
        self._sum = 0.0
        self._dof = 0
        self.consecutive = 0
        self._first_reject_ns: int | None = None
        self._quiet_until_ns: int | None = None
        self.last_reason = ""

    def reset(self, stamp_ns: int) -> None:
        """After a recovery (or a new initialisation): empty window, cooldown starts."""
        self._win.clear()
        self._sum, self._dof = 0.0, 0
        self.consecutive = 0
        self._first_reject_ns = None
        self._quiet_until_ns = stamp_ns + self.cooldown_ns
        self._vel.clear()

    def add_velocity(self, stamp_ns: int, source: str, accepted: bool) -> None:
        """One velocity-type measurement's gate outcome (``source``: "speed", "gnss_velocity")."""
        self._vel.append((stamp_ns, source, accepted))
        lo = stamp_ns - self.reject_timeout_ns
        while self._vel and self._vel[0][0] < lo:
            self._vel.popleft()

    def velocity_run(self, stamp_ns: int) -> str | None:
        """The rejected-velocity rule (module docstring) at ``stamp_ns``: the reason, or None."""
        q = self._vel
        lo = stamp_ns - self.reject_timeout_ns
        while q and q[0][0] < lo:
            q.popleft()
        if len(q) < 3 or (self._vel_quiet_until_ns is not None
                          and stamp_ns < self._vel_quiet_until_ns):
            return None
        per: dict[str, list] = {}  # source: [n, rejected, first stamp, last stamp]
        for t, src, ok in q:
            e = per.setdefault(src, [0, 0, t, t])
            e[0] += 1
            e[1] += not ok
            e[3] = t
        half = self.reject_timeout_ns // 2
        # every source mostly rejected (velocity or speed confidently wrong) ...
        every = all(e[3] - e[2] >= half and e[1] >= self.vel_reject_share * e[0]
                    for e in per.values())
        # ... or every GNSS velocity rejected (the heading: its speeds may well pass)
        g = per.get("gnss_velocity")
        gnss = g is not None and g[0] >= 3 and g[1] == g[0] and g[3] - g[2] >= half
        if not (every or gnss):
            return None
        self._vel_quiet_until_ns = stamp_ns + self.cooldown_ns
        span = max(e[3] - e[2] for e in per.values()) / _NS
        self.last_reason = (f"{VELOCITY_RUN} over {span:.1f} s (" +
                            ", ".join(f"{e[1]} of {e[0]} {src}" for src, e in sorted(per.items()))
                            + ")")
        return self.last_reason

    def add_fix(self, stamp_ns: int, nis: float, dof: int, accepted: bool) -> str | None:
        """One fix's outcome; returns the reason to re-initialise, or None."""
        if accepted:
            self.consecutive = 0
            self._first_reject_ns = None
        else:
            self.consecutive += 1
            if self._first_reject_ns is None:
                self._first_reject_ns = stamp_ns
        if nis == nis and nis != float("inf"):
            self._win.append((stamp_ns, nis, dof))
            self._sum += nis
            self._dof += dof
        else:  # an unusable innovation covariance counts as a maximal inconsistency
            self._win.append((stamp_ns, 1e6, dof))
            self._sum += 1e6
            self._dof += dof
        lo = stamp_ns - self.window_ns
        win = self._win
        while win and win[0][0] < lo:
            _, n, d = win.popleft()
            self._sum -= n
            self._dof -= d
        run_s = 0.0 if self._first_reject_ns is None else (stamp_ns - self._first_reject_ns) / _NS
        if not accepted and (self.consecutive >= self.max_consecutive
                             or stamp_ns - self._first_reject_ns >= self.reject_timeout_ns):
            # the rejected run: always acted on (cooldown or not), the old re-anchoring rule
            self.last_reason = f"{self.consecutive} fixes rejected in a row over {run_s:.1f} s"
            return self.last_reason
        why = self.velocity_run(stamp_ns)
        if why is not None:
            return why
        if self._quiet_until_ns is not None and stamp_ns < self._quiet_until_ns:
            return None
        if len(win) >= self.min_count and self._sum > self.min_ratio * self._dof \
                and self._sum > chi2_gate(self.probability, self._dof):
            self.last_reason = (f"windowed NIS {self._sum:.0f} over {len(win)} fixes above its "
                                f"{self.probability} chi-square({self._dof}) bound "
                                f"{chi2_gate(self.probability, self._dof):.0f}")
            return self.last_reason
        return None

    @property
    def window_nis_per_dof(self) -> float:
        return self._sum / self._dof if self._dof else float("nan")
