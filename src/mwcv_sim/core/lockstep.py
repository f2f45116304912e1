"""Lockstep of the clock source with the controller (issue 18 aim 4): the plant does not run
ahead of the wheel commands it receives by more than a bounded lag of simulated time.

Faster than real time on a loaded machine the clock source advances at its wall rate whatever
the rest of the graph does: a fusion or a controller that gets less CPU than the rate needs falls
behind in SIM time, and the controller's input goes stale (``stale_timeout_s`` 0.2 s of sim time
is 40 ms of wall time at 5x; measured: 12-74 % of the commands HOLD_STALE while tracking at 5x,
2026-12-18). Simulators with a controller in the loop step in lockstep with it instead (Gazebo's
and PX4 SITL's lockstep): overload then slows the simulation, not the control loop.

The rule (:class:`Lockstep`, one per input the plant locks to; it steps when all allow it):

* The inputs: the wheel commands, *fresh* ones only (status OK or SATURATED: computed on a fresh
  heading; HOLD_STALE and INVALID_INPUT do not count, a controller holding a safe command because
  its input is missing must not hold the simulation too), stamped with the controller's sim time
  when it computed them (``heading_ctrl`` stamps its ``now``); and, with
  ``lockstep_odometry_topic``, the fusion's output the controller closes on (its stamp is the IMU
  sample it is predicted to). The second bounds the fusion's lag directly, also while the
  controller holds (before the first reference: the planner solving, seconds of CPU).
* ``LOCKED``: the plant steps to sim time ``t`` only if ``t - newest_stamp <= bound_ns``.
  Otherwise it waits (the step is not taken; the node asks again at its next timer tick or when
  the input arrives), at most ``max_wait_s`` of WALL time per step; after that it takes the step
  anyway and runs ``FREE``.
* ``FREE`` (also the state before the input's first message: a graph without a controller, a
  fault test that kills it, a controller holding): every step is taken at once, until a message
  arrives that has caught up (it would allow the next step), then ``LOCKED`` again. A dead input
  costs one wait of ``max_wait_s``, not one per step; a publisher whose stamps lag by design
  (an odometry not predicted to the newest IMU sample, a test's fixed stamp) costs one wait and
  never re-locks.

With the wall time of each message (``on_input(..., wall_s=...)``, what the plant node gives;
2026-12-18, graph12) two more rules, for an input that is behind but working through a backlog
(the fusion at the start, or after a stall, at 5x: its output stamps are the IMU samples it has
consumed, and they advance while the plant waits):

* a wait runs out after ``max_wait_s`` of wall time *without progress* (no newer stamp), not
  after ``max_wait_s`` in all; a wait never lasts more than ``MAX_WAIT_FACTOR`` x ``max_wait_s``;
* ``FREE``, a message newer than the one before (the input is alive and progressing) locks again
  even when it has not caught up, unless the input stalled since it last caught up (a wait of
  it ran out): then, as before, only one that has caught up does. Without this a fusion that
  started, or fell, more than the bound behind never re-locked while the plant ran free at a
  rate it could not follow: its IMU queue overflowed (gaps of 1-5.6 s at the start in the
  bench at loads 8-24, main's tree as this one's) and 2 of 11 starts of this branch's tree never
  aligned (one IMU gap of 238 s), the controllers HOLD_STALE for the whole run
  (docs/orchestration.md, graph12).

A publisher whose stamps lag by design (a ``delay`` fault: its stamps follow the plant's, so
they do not advance while the plant waits) still costs one wait (it locks at its second message,
makes no progress, runs out) and never re-locks until it catches up; a dead input one wait.

The catch-up bound (``catch_up_ns``, 2026-12-18, graph13): a step the plant takes to make up
time it lost against its wall-clock schedule faster than the rate asked (:mod:`.pacing`; the node
decides which: ``may_step(..., catch_up=True)``) is allowed only within this tighter lead of the
input, so the plant runs faster than asked only while the input keeps up with it; any other step
has ``bound_ns`` as before.
Measured cause: the lead is the loop's delay in sim time (the controller closes on the fusion's
output of a sample the plant published ``lead`` ago), and a plant that made up its ticks
whatever the fusion's lag ran to the 70 ms bound and stayed there, beyond the 50 ms of delay
the mission's controller tolerates: its commands rang (docs/orchestration.md, graph13). A
catch-up refused is no wait (:meth:`within_catch_up`: the node asks the step again, under the
lockstep's bound a period after the last tick) unless every tick behind the schedule is a
catch-up (the node's ``pace_catch_up_hold``): then it is a wait like any other (``may_step(...,
catch_up=True)``, the same timeout without progress), so a dead input still costs one wait.

The lead of every step taken over the input's newest stamp is counted per tick of lead
(``lead_counts``, with ``tick_ns``: bin ``k`` holds the steps ``k`` ticks ahead, the last one
``LEAD_BINS - 1`` and more): the loop delay's distribution, on ``/diagnostics`` and in the run
summary.

No deadlock: every wait ends within ``max_wait_s`` of wall time after the input's last progress
and within ``MAX_WAIT_FACTOR`` x ``max_wait_s`` in all. Bounding the lag bounds the controller's
heading age: its clock is at most the plant's, which is at most ``bound_ns`` ahead of the
newest heading the plant has seen (odometry input) and of the newest fresh command.
"""
from __future__ import annotations

LOCKED, FREE = "locked", "free"
#: a wait with progress lasts at most this many ``max_wait_s`` (an input creeping forward forever
#: behind the bound, e.g. stamps from another time base, does not hold the plant for good)
MAX_WAIT_FACTOR = 10.0
#: bins of the lead histogram (``Lockstep.lead_counts``): 0 .. LEAD_BINS - 2 ticks, then "more"
LEAD_BINS = 12


class Lockstep:
    """The clock source's lockstep with one input (module docstring).

    ``bound_ns``: largest sim-time lead of a step over the input's newest stamp;
    ``max_wait_s``: largest wall time one step waits before the plant runs free;
    ``catch_up_ns``: the largest lead of a catch-up step (default ``bound_ns``);
    ``tick_ns``: the plant's tick, the bin width of :attr:`lead_counts` (None: not counted)."""

    def __init__(self, bound_ns: int, max_wait_s: float, catch_up_ns: int | None = None,
                 tick_ns: int | None = None) -> None:
        if bound_ns <= 0 or max_wait_s < 0 or (catch_up_ns is not None and catch_up_ns < 0):
            raise ValueError(f"lockstep bound {bound_ns} ns, catch-up bound {catch_up_ns} ns and max wait "
                             f"{max_wait_s} s must be positive")
        self.bound_ns = int(bound_ns)
        self.catch_up_ns = self.bound_ns if catch_up_ns is None else min(int(catch_up_ns), self.bound_ns)
        self.tick_ns = tick_ns
        self.lead_counts = [0] * LEAD_BINS  # steps taken by lead over the newest stamp, in ticks
        self.max_wait_s = float(max_wait_s)
        self.state = FREE
        self.newest_ns: int | None = None  # newest counted stamp
        self._wait_since: float | None = None  # wall s of the first refused try of the pending step
        self.waits = 0          # steps that had to wait
        self.waited_s = 0.0     # wall time spent waiting (finished waits)
        self.timeouts = 0       # waits that ran out: the plant went free
        self.locks = 0          # times it (re)locked
        self.stalled = False    # a wait ran out since the input last caught up: re-lock only caught up
        self._progress_s: float | None = None  # wall s of the newest stamp's arrival (wall_s given)

    def on_input(self, stamp_ns: int, next_step_ns: int, counted: bool = True, wall_s: float | None = None) -> None:
        """A message of the input (``counted``: it counts, e.g. a fresh command); ``next_step_ns``:
        the sim time the plant's next step goes to; ``wall_s``: its arrival on the monotonic wall
        clock of :meth:`may_step` (then the progress rules of the module docstring apply)."""
        if not counted:
            return
        progressed = self.newest_ns is not None and stamp_ns > self.newest_ns
        if self.newest_ns is None or stamp_ns > self.newest_ns:
            self.newest_ns = stamp_ns
            if wall_s is not None:
                self._progress_s = wall_s
        if self.state == FREE:
            caught_up = next_step_ns - self.newest_ns <= self.bound_ns
            if caught_up or (progressed and wall_s is not None and not self.stalled):
                self.state = LOCKED
                self.locks += 1
                if caught_up:
                    self.stalled = False

    def may_step(self, to_ns: int, wall_s: float, catch_up: bool = False) -> bool:
        """Whether the step to sim time ``to_ns`` is taken now (``wall_s``: a monotonic wall clock;
        ``catch_up``: a step that makes up lost time, within ``catch_up_ns``). A refused step must
        be asked again (it is the same step until it is taken)."""
        if self.state == FREE or to_ns - self.newest_ns <= (self.catch_up_ns if catch_up else self.bound_ns):
            self._end_wait(wall_s)
            return True
        if self._wait_since is None:
            self._wait_since = wall_s
            self.waits += 1
            return False
        since = self._wait_since  # the wait's start, or the input's last progress during it
        if self._progress_s is not None and self._progress_s > since:
            since = self._progress_s
        if wall_s - since < self.max_wait_s and wall_s - self._wait_since < MAX_WAIT_FACTOR * self.max_wait_s:
            return False
        self._end_wait(wall_s)  # the input did not follow: run free (said in /diagnostics)
        self.timeouts += 1
        self.state = FREE
        self.stalled = True
        return True

    def within_catch_up(self, to_ns: int) -> bool:
        """Whether a step to ``to_ns`` is within the catch-up bound (FREE: always), without the
        wait bookkeeping of :meth:`may_step`: for a catch-up the plant may simply not take now
        (it is asked again under the lockstep's bound a period after the last tick)."""
        return self.state == FREE or self.newest_ns is None or to_ns - self.newest_ns <= self.catch_up_ns

    def took(self, to_ns: int) -> None:
        """The step to ``to_ns`` was taken: its lead over the newest stamp counted (``tick_ns``)."""
        if self.tick_ns and self.newest_ns is not None:
            k = max(0, (to_ns - self.newest_ns) // self.tick_ns)
            self.lead_counts[min(int(k), LEAD_BINS - 1)] += 1

    @property
    def waiting(self) -> bool:
        return self._wait_since is not None

    def _end_wait(self, wall_s: float) -> None:
        if self._wait_since is not None:
            self.waited_s += max(0.0, wall_s - self._wait_since)
            self._wait_since = None
