"""The clock source's pacing (mwcv_sim.core.pacing): on a fake wall clock whose timer calls come
late as rcl's do (a call more than a period late skips the periods it missed), one tick per call
drifts behind the asked rate and the schedule does not; a lockstep wait is caught up; a stall
longer than the debt bound slows the simulation by the excess only; no tick is ever taken
before its deadline."""
from __future__ import annotations

import math
import random

import pytest
from hypothesis import given, settings, strategies as st

from mwcv_sim.core.pacing import Pacer, max_debt_ticks

P = 0.002  # 5x real time: one 10 ms tick every 2 ms of wall time


def rcl_timer_calls(period: float, t_end: float, late, anchor: float = 0.0):
    """Call times of an rcl timer created at ``anchor``: the call of deadline ``d`` comes at
    ``d + late()``; the next deadline is the previous one plus a period, moved to the next
    multiple of the period in the future when that has passed (rcl_timer_call)."""
    deadline = anchor + period
    while True:
        call = deadline + late()
        if call > t_end:
            return
        yield call
        deadline += period
        if deadline < call:  # missed periods are skipped
            deadline += math.ceil((call - deadline) / period) * period


def scheduler_late(rng: random.Random):
    """Lateness of a loaded machine: mostly tens of us, 3 % of the calls 1.5-6 periods late."""
    return lambda: rng.uniform(1.5, 6.0) * P if rng.random() < 0.03 else rng.uniform(0.0, 0.1) * P


def run(max_debt: int, seconds: float = 10.0, seed: int = 1, refuse=lambda call: False, burst=None) -> Pacer:
    pacer = Pacer(P, max_debt, anchor_s=0.0, max_burst=burst)
    for call in rcl_timer_calls(P, seconds, scheduler_late(random.Random(seed))):
        for _ in range(pacer.due(call)):
            if refuse(call):
                break
            pacer.took()
    return pacer


def test_one_tick_per_late_call_drifts_the_schedule_does_not():
    asked = round(10.0 / P)  # ticks in 10 s of wall time at the asked rate
    before = run(max_debt=1)  # the former pacing: a missed period is a lost tick
    after = run(max_debt=max_debt_ticks(0.1, 0.01))
    assert before.taken < 0.97 * asked  # measurably short of the rate asked (the 4.6-4.9x at 5x)
    assert asked - 1 <= after.taken <= asked  # the asked rate, to the last call's rounding
    assert after.dropped == 0


def test_lockstep_waits_are_caught_up_within_the_debt_bound():
    # every 50th period the consumer is 3 periods late: the steps are refused meanwhile
    def refuse(call):
        return (call / P) % 50 < 3
    asked = round(10.0 / P)
    after = run(max_debt=10, refuse=refuse)
    assert asked - 1 <= after.taken <= asked
    before = run(max_debt=1, refuse=refuse)  # one tick per call: each wait's ticks are lost
    assert before.taken < 0.93 * asked


def test_a_stall_longer_than_the_bound_slows_by_the_excess_only():
    pacer = Pacer(P, 10, anchor_s=0.0)
    for k in range(1, 101):  # on time for 100 periods
        assert pacer.due(k * P) == 1
        pacer.took()
    stall_end = 100 * P + 50 * P  # 50 periods without a call
    assert pacer.due(stall_end) == 10  # 10 caught up, 40 dropped
    assert (pacer.dropped, pacer.restarts) == (40, 1)
    for _ in range(10):
        pacer.took()
    # the schedule restarted on the timer's phase: the next period is one tick, nothing more
    assert pacer.due(stall_end + 0.5 * P) == 0
    assert pacer.due(stall_end + P) == 1


def test_one_tick_debt_is_the_former_behaviour():
    pacer = Pacer(P, 1, anchor_s=0.0)
    assert pacer.due(1 * P) == 1
    pacer.took()
    assert pacer.due(4.5 * P) == 1  # 3 periods late: one tick, the missed ones dropped
    assert pacer.dropped == 2


@settings(max_examples=200, deadline=None)
@given(gaps=st.lists(st.floats(0.0, 40 * P), min_size=1, max_size=300), debt=st.integers(1, 30),
       take=st.lists(st.floats(0.0, 1.0), min_size=1, max_size=50), burst=st.integers(1, 40))
def test_never_ahead_of_the_deadlines_and_the_debt_bounded(gaps, debt, take, burst):
    pacer = Pacer(P, debt, anchor_s=0.0, max_burst=burst)
    t = 0.0
    for i, g in enumerate(gaps):
        t += g
        n = pacer.due(t)
        assert 0 <= n <= min(debt, burst)
        k = int(n * take[i % len(take)])  # the lockstep may refuse the rest
        for _ in range(k):
            pacer.took()
        # ticks taken + dropped never pass the last deadline reached (no tick early)
        assert pacer.taken + pacer.dropped <= math.floor(t / P + 1e-3)
        # and what is not taken is at most the bound behind
        assert math.floor(t / P + 1e-3) - pacer.taken - pacer.dropped <= debt


@pytest.mark.parametrize("period, debt, burst", [(0.0, 1, 1), (-1.0, 1, 1), (P, 0, 1), (P, 1, 0)])
def test_bad_arguments_are_refused(period, debt, burst):
    with pytest.raises(ValueError, match="pacing period"):
        Pacer(period, debt, 0.0, burst)


def test_the_burst_bound_spreads_the_catch_up_without_losing_ticks():
    asked = round(10.0 / P)
    after = run(max_debt=10, burst=2)
    assert asked - 2 <= after.taken <= asked  # the same rate as with no burst bound
    pacer = Pacer(P, 10, anchor_s=0.0, max_burst=2)
    assert pacer.due(6 * P) == 2  # 6 due, 2 per call
    pacer.took(), pacer.took()
    assert pacer.due(6.5 * P) == 2
    assert pacer.dropped == 0


@pytest.mark.parametrize("debt_s, ticks", [(0.0, 1), (0.005, 1), (0.01, 1), (0.1, 10), (0.105, 10)])
def test_max_debt_ticks(debt_s, ticks):
    assert max_debt_ticks(debt_s, 0.01) == ticks


def test_a_restart_drops_the_debt_and_keeps_the_phase():
    pacer = Pacer(P, 10, anchor_s=0.0)
    assert pacer.due(8.5 * P) == 8  # 8 periods behind (a lockstep wait that ran out)
    pacer.took()  # the step the timeout lets go
    pacer.restart(8.5 * P)
    assert (pacer.dropped, pacer.restarts) == (7, 1)
    assert pacer.due(8.9 * P) == 0  # no burst after it
    assert pacer.due(9.0 * P) == 1  # the next deadline on the timer's phase
    pacer.restart(9.0 * P)  # (a restart with nothing taken drops that one too)
    assert pacer.due(9.5 * P) == 0


def run_one_per_call(calls_per_tick: int, seconds: float = 10.0, seed: int = 1) -> Pacer:
    """A lockstep graph's plant (plant_node._lockstep_allows: at most one tick a timer call once
    an input has spoken), its timer called ``calls_per_tick`` times a tick period
    (``pace_timer_calls_per_tick``), late as :func:`scheduler_late`."""
    pacer = Pacer(P, max_debt_ticks(0.1, 0.01), anchor_s=0.0, max_burst=2)
    for call in rcl_timer_calls(P / calls_per_tick, seconds, scheduler_late(random.Random(seed))):
        if pacer.due(call):
            pacer.took()  # the first tick only: the second of a burst is refused, it stays due
    return pacer


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_two_calls_a_period_keep_the_rate_with_one_tick_per_call(seed):
    asked = round(10.0 / P)
    once = run_one_per_call(1, seed=seed)
    twice = run_one_per_call(2, seed=seed)
    assert once.taken < 0.97 * asked  # a late call's tick lost (the mission's 4.66-4.89x at 5x)
    # made up by the next call: every tick taken but those a stall beyond the debt bound dropped
    # (3-7 of 5000 on these seeds, against 356-452 lost with one call a period)
    assert twice.taken + twice.dropped >= asked - 2, (twice.taken, twice.dropped, asked)
    assert twice.taken >= 0.99 * asked, (twice.taken, asked)
    # never more than one tick a call and none early: at most one due tick per half period, and
    # never ahead of the schedule
    assert twice.taken <= asked


def run_with_consumer(calls_per_tick: int, catch_up_ns: int | None, seed: int, seconds: float = 10.0):
    """The mission's loop in miniature: the plant (one tick a call once its input has spoken, as
    plant_node._pace; with 2+ calls a period a tick taken while more than one is due asks the
    lockstep with its catch-up bound) and a consumer, the fusion, that answers every tick's
    sample in order after a service of 0.96-1.56 ms (0.6 of a core at 5x) plus a 5-30 ms stall
    in 1 % of the samples. Returns (rate reached / asked, the plant's lead over the newest answer
    at each tick taken, ms): the lead is the loop's delay in sim time."""
    from mwcv_sim.core.lockstep import Lockstep

    rng = random.Random(seed)
    tick = 10_000_000
    pacer = Pacer(P, max_debt_ticks(0.1, 0.01), anchor_s=0.0, max_burst=2)
    lock = Lockstep(70_000_000, 0.5, catch_up_ns)
    sim, free_at, answers, k, leads, last = 0, 0.0, [], 0, [], None
    for call in rcl_timer_calls(P / calls_per_tick, seconds, scheduler_late(rng)):
        while k < len(answers) and answers[k][0] <= call:  # the consumer's answers by now
            lock.on_input(answers[k][1], sim + tick, wall_s=answers[k][0])
            k += 1
        if pacer.due(call):
            # a catch-up: behind the schedule and less than a period after the last tick
            behind = calls_per_tick > 1 and pacer.debt >= 2 and last is not None and call - last < 0.9 * P
            if lock.may_step(sim + tick, call, behind):
                sim += tick
                pacer.took()
                last = call
                start = max(call, free_at) + (rng.uniform(0.005, 0.03) if rng.random() < 0.01 else 0.0)
                free_at = start + rng.uniform(0.8, 1.3) * 0.0012
                answers.append((free_at, sim))
                leads.append((sim - (lock.newest_ns if lock.newest_ns is not None else sim)) / 1e6)
    return sim / 1e9 / seconds / (0.01 / P), leads


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_two_calls_a_period_catch_up_only_while_the_consumer_keeps_up(seed):
    """The rule of pace_catch_up_max_lead_s (graph13): two calls a period make up the ticks a late
    call or a lockstep wait left due, but at twice the asked rate a consumer at 0.6 of a core
    falls behind, and without a catch-up bound the plant ran to the lockstep's 70 ms bound ahead
    of it (the loop's delay beyond the mission controller's 50 ms: the lead's 5x missions rang,
    0-8 command jumps against 0-1). With the bound a tick faster than asked waits for the
    consumer to be within it (a tick a period after the last goes under the lockstep's bound,
    as with one call): the rate of two calls, the lead of one."""
    once_rate, once = run_with_consumer(1, None, seed)
    free_rate, free = run_with_consumer(2, None, seed)
    rate, bounded = run_with_consumer(2, 30_000_000, seed)
    share = lambda leads: sum(lead >= 50 for lead in leads) / len(leads)
    assert once_rate < 0.93 and free_rate > 0.98  # the ticks lost with one call, made up with two
    assert rate > 0.98 and rate > once_rate + 0.08  # the catch-up bound keeps that
    assert share(free) > 0.1  # without it: the plant at the lockstep's bound ahead of the consumer
    assert share(bounded) <= share(once) + 0.01 and share(bounded) < 0.5 * share(free), (
        share(bounded), share(once), share(free))
