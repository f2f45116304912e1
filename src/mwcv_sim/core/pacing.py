"""The clock source's pacing: simulated ticks against the wall clock from an absolute start
(issue 18 aim 4).

The plant as the graph's clock steps one tick (``substeps`` model steps, 10 ms of sim time) per
period ``P = tick / realtime_factor`` of wall time. Until 2026-12-18 it stepped once per call of
a wall-clock rcl timer, and an rcl timer whose call comes more than a period late skips the
periods it missed (``rcl_timer_call`` moves the next call time to the next multiple of ``P`` in
the future): every late call lost a tick for good, so the rate reached fell short of the one
asked whatever the rest of the graph did. Measured, the plant alone in one process (no
subscriber, ``/tmp`` script: ``PlantNode`` spun by the EventsExecutor, 6-8 s windows, load 2-5):
asked 5x it reached 4.63-4.97x (1.4-4.5 % of the timer's intervals longer than 1.5 periods,
p99 3.7-5.0 ms against the 2 ms period, max 12 ms), 10x 9.28x; 1x 1.000x, 2x 0.999x (a 10 or
5 ms period is rarely missed). Each lockstep wait (:mod:`.lockstep`) cost its wall time and,
as the refused step was taken at a later call, the rest of that period too.

:class:`Pacer` keeps the schedule instead: tick ``k`` is due at ``anchor + k P`` (the anchor is
the timer's creation, so its calls fall on the schedule), and each call takes every tick due
by then, the ticks a late call or a wait missed included (catch-up). The debt is bounded:
more than ``max_debt`` ticks behind, the schedule restarts (the anchor moves by the excess,
whole periods, so it stays on the timer's phase) and the excess is dropped: a stall longer
than the bound (an overloaded machine, a lockstep wait of a starved fusion) still slows the
simulation, by the stall minus the bound, instead of bunching seconds of sim time into a burst.
The catch-up is spread over the calls: at most ``max_burst`` ticks per call (the node's
``pace_max_burst``, 2). Within one call the plant holds one wheel command for every tick it
takes (the controller answers between calls), so a burst of ``n`` ticks is a sample-and-hold of
``n`` ticks for the loop: 7 ticks (the lockstep's bound at 5x) are 70 ms, beyond the 50 ms of
sampled-loop margin of the mission's controller (``alloc``, docs/controllers.md); 2 are 20 ms.
Who may catch up is the node's decision (``plant_node.PlantNode._lockstep_allows``): a plant
whose lockstep inputs have not spoken (no controller, no fusion) does; in the mission, catching
up ran the graph faster than asked whenever it was behind, which under load tracked worse and
raised no rate, so there one tick per call stays the default.
A lockstep wait that runs out (:meth:`Pacer.restart`: the input stalled for ``max_wait_s``,
the plant goes free) drops the debt: what follows is a free-running plant whose input is
late, and a burst would only make it later.
``max_debt = 1`` is the former behaviour (one tick per call, the missed ones dropped).

With the timer called twice a period (``pace_timer_calls_per_tick``, 2 above 2x real time since
2026-12-18, graph13) a lockstep graph's plant, still one tick per call, makes up the ticks a
late call or a wait left due at up to twice the asked rate. A tick is such a catch-up when
:attr:`Pacer.debt` is 2 or more (more than the current period's tick due) and it would come less
than a period after the last one; the node then asks the lockstep with its tighter catch-up
bound (:class:`~mwcv_sim.core.lockstep.Lockstep` ``catch_up_ns``): the plant runs faster than
asked only while its inputs keep up with it, and never slower than one call a period would.
Without that bound the lead's 5x missions reached 4.97-5.00x but the plant ran to the
lockstep's bound ahead of the fusion and the loop, closing over that delay, rang
(``tests/unit/sim/test_pacing.py`` has the rule on a fake consumer: the rate of two calls a
period, the lead of one; docs/orchestration.md, graph13).
"""
from __future__ import annotations

import math


class Pacer:
    """Ticks due against the wall clock (module docstring).

    ``period_s``: wall time per tick; ``max_debt``: largest number of ticks caught up (>= 1);
    ``anchor_s``: the wall time of tick 0 (the timer's creation: tick ``k`` is due at
    ``anchor_s + k period_s``); ``max_burst``: most ticks :meth:`due` gives per call (>= 1)."""

    def __init__(self, period_s: float, max_debt: int, anchor_s: float, max_burst: int | None = None) -> None:
        max_burst = max_debt if max_burst is None else max_burst
        if not period_s > 0 or max_debt < 1 or max_burst < 1:
            raise ValueError(f"pacing period {period_s} s must be positive, max debt {max_debt} and max burst "
                             f"{max_burst} at least 1 tick")
        self.period_s = float(period_s)
        self.max_debt = int(max_debt)
        self.max_burst = int(max_burst)
        self.anchor_s = float(anchor_s)
        self.taken = 0     # ticks taken since the anchor
        self.dropped = 0   # ticks dropped by restarts of the schedule (the simulation slowed)
        self.restarts = 0  # times the debt exceeded max_debt
        self.debt = 0      # ticks due and not taken at the last due() (before max_burst): >= 2 is behind

    def due(self, wall_s: float) -> int:
        """Ticks to take now: those due at ``wall_s`` and not taken yet, at most ``max_burst``
        (0 when on schedule or ahead); restarts the schedule when more than ``max_debt`` are due."""
        # a timer call comes at or just after its deadline: 1e-3 of a period absorbs the clock
        # reads' difference (the executor's and ours) without taking a tick early
        target = math.floor((wall_s - self.anchor_s) / self.period_s + 1e-3)
        debt = target - self.taken
        if debt > self.max_debt:
            excess = debt - self.max_debt
            self.anchor_s += excess * self.period_s
            self.dropped += excess
            self.restarts += 1
            debt = self.max_debt
        self.debt = max(0, debt)
        return max(0, min(debt, self.max_burst))

    def restart(self, wall_s: float) -> None:
        """Drop the ticks due at ``wall_s`` but not taken (a lockstep wait that ran out: an input
        stalled for longer than a jitter, so the time lost is not made up in a burst of free
        ticks); the schedule goes on from the last one taken, on the timer's phase."""
        target = math.floor((wall_s - self.anchor_s) / self.period_s + 1e-3)
        debt = min(target - self.taken, self.max_debt)
        if debt > 0:
            self.anchor_s += debt * self.period_s
            self.dropped += debt
            self.restarts += 1

    def took(self) -> None:
        """One tick was taken."""
        self.taken += 1


def max_debt_ticks(max_debt_s: float, tick_s: float) -> int:
    """``pace_max_debt_s`` (sim seconds) as whole ticks of ``tick_s`` (sim seconds), at least 1."""
    return max(1, int(math.floor(max_debt_s / tick_s + 1e-9)))
