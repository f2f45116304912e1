"""When the heading node computes a command, and how a new reference enters (issue 18 aim 3, issue 16).

Two small pure pieces of the node's timing, kept out of the ROS wrapper so they are unit-tested:

* :func:`steps_due` - event-driven control: the command is computed when a new heading
  (odometry) arrives, not on a timer (a fresh heading waited up to a period: p99 10-20 ms from
  heading to command at 100 Hz). The controllers are fixed-sample-time designs, so a message is
  worth ``round(dt_stamp / dt)`` controller steps: a source faster than the control rate is
  decimated (a message less than 0.75 of a period after the last stepped one is only stored), a
  dropped or late message is covered by extra steps with the inputs held (what the timer did in
  that gap: the integrators see the elapsed time). The node's timer remains only as the watchdog
  for stale input.
* :func:`stale_gap` - a heading more than the stale timeout after the previous one restarts the
  controller bumplessly, also when the node itself stalled and its watchdog never ran.
* :class:`ReferenceBlend` - a small jump of the reference is blended in over ``tau_s`` instead of
  stepping the P term. Measured cause (mission run, ``docs/controllers.md``): the follower turns
  its plan from ``map`` into ``odom`` once per GNSS correction, so at every fix the lookahead point
  moves and its heading reference jumps by 0.5-0.9 deg (0.15-0.2 s after the fix); with ``alloc``'s
  kp = 15 that stepped each wheel by 0.6-1.4 units. A jump larger than ``max_deg`` is a commanded
  step (a user's, the step-profile reference) and is taken at once. Between references the
  reference is still carried forward with its own rate (node: ``ref_extrapolate_s``); only the
  discontinuity decays, so a smooth (ramp) reference gets no lag.
"""
from __future__ import annotations

import math


def steps_due(stamp_ns: int, last_ns: int | None, dt_ns: int, max_steps: int) -> int:
    """Controller steps a heading stamped ``stamp_ns`` is worth after the one stepped at ``last_ns``.

    0: too soon (a faster source, a duplicate or an older stamp; only stored); 1: the first
    heading or one a period on; n > 1: messages were missed, n - 1 steps hold the previous inputs.
    At most ``max_steps`` (beyond that the watchdog had taken over and the restart is bumpless).
    """
    if last_ns is None:
        return 1
    gap = stamp_ns - last_ns
    if gap < 0.75 * dt_ns:
        return 0
    return int(min(max(1, round(gap / dt_ns)), max(1, max_steps)))


def stale_gap(stamp_ns: int, prev_ns: int | None, stale_ns: int) -> bool:
    """Whether a heading stamped ``stamp_ns`` comes after a gap the node should have held as stale:
    more than ``stale_ns`` after the previous heading it received (``prev_ns``; None: the first).

    Then the controller restarts bumplessly from the command it last published (what it does after
    a HOLD_STALE) instead of stepping the gap's periods on held inputs. Measured cause (issue 16,
    ``docs/controllers.md``): under load the controller process itself stalls for 0.3 s now and
    then (no command published, the fusion's output on time in the bag); its depth-5 input queue
    keeps only the newest headings and its sim clock, a subscription too, stands still, so the
    watchdog never saw the input stale, and the first heading after the stall was worth
    ``steps_due``'s cap of 20 periods: up to 20 held-input steps of the integrator and the whole
    gap's heading change published in one step (0.31 and 0.49 units, the largest "on-time" steps of
    a loaded 1x mission: the bag shows the input on time, the controller never got it). A heading
    gap the watchdog did see turns stale at ``stale_timeout_s`` and restarts bumplessly already;
    this makes the two the same.
    """
    return prev_ns is not None and stamp_ns - prev_ns > stale_ns


def periods_elapsed(now_ns: int, last_ns: int, dt_ns: int, max_steps: int) -> int:
    """Whole control periods from the last step at ``last_ns`` to ``now_ns``: the steps the watchdog
    takes on a prediction, so that its last step instant ``last_ns + n dt`` is never after now.

    Not :func:`steps_due`, which rounds (a heading 1.6 periods after the last is worth two steps,
    its stamp being the sample instant): the watchdog rounding a gap of 1.6 periods stepped to
    0.4 periods in the future, and the headings stamped before that instant, arriving next, were
    only stored (0 steps), so their commands waited for the next watchdog tick. Measured: with the
    prediction starting at 15 ms that moved the event-driven p50 from heading to command to the
    timer-driven one (5.1 against 5.1 ms, ``control.dds_latency`` at load 10-13).
    """
    return int(min(max(now_ns - last_ns, 0) // dt_ns, max(1, max_steps)))


class ReferenceBlend:
    """An additive offset that makes a small reference jump continuous and lets it decay.

    ``on_new(before, after, t_ns)``: ``before`` is the reference the controller used up to now (as
    extrapolated to ``t_ns``), ``after`` the new one at ``t_ns`` [rad]; ``offset(t_ns)`` is added to
    the new reference afterwards: ``before - after`` at ``t_ns``, decaying with ``tau_s``.
    ``tau_s`` = 0 switches the blending off. ``max_rate`` [rad/s] bounds how fast the offset decays
    (issue 16): the exponential's initial slope is ``jump / tau``, so a 7.5 deg jump (the follower's
    goal heading) blended with 0.2 s moved the reference 0.37 deg in the first 10 ms step, 0.43
    units of alloc's commands; limited to 8 deg/s it moves at most 0.08 deg (0.09 units) per step.
    The offset is the larger in magnitude of the exponential and the linear decay at ``max_rate``,
    whose slope is bounded by ``max_rate`` (the exponential takes over where it is the slower).
    """

    def __init__(self, tau_s: float, max_jump_rad: float, max_rate: float = math.inf) -> None:
        if not (tau_s >= 0.0 and math.isfinite(tau_s)):
            raise ValueError(f"reference blend time constant must be >= 0 and finite, got {tau_s}")
        if not max_rate > 0.0:
            raise ValueError(f"reference blend rate limit must be > 0 (inf for none), got {max_rate}")
        self.tau_ns = tau_s * 1e9
        self.max_jump = max_jump_rad
        self.max_rate_ns = max_rate * 1e-9
        self._off0 = 0.0
        self._t0 = 0

    def offset(self, t_ns: int) -> float:
        if not self._off0 or not self.tau_ns:
            return 0.0
        dt = max(t_ns - self._t0, 0)
        mag = max(abs(self._off0) * math.exp(-dt / self.tau_ns), abs(self._off0) - self.max_rate_ns * dt)
        return math.copysign(mag, self._off0)

    def on_new(self, before: float | None, after: float, t_ns: int) -> None:
        jump = 0.0 if before is None or not self.tau_ns else math.remainder(before - after, math.tau)
        self._off0 = jump if math.isfinite(jump) and abs(jump) <= self.max_jump else 0.0
        self._t0 = t_ns
