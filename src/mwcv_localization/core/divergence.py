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

Both rules share a cooldown of ``recover_cooldown_s`` after a recovery (a re-initialised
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


class DivergenceMonitor:
    def __init__(self, window_s: float, probability: float, min_count: int,
                 reject_timeout_s: float, max_consecutive: int, cooldown_s: float,
                 min_ratio: float = 4.0) -> None:
        self.min_ratio = float(min_ratio)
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
