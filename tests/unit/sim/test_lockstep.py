"""The clock source's lockstep (mwcv_sim.core.lockstep): the plant never runs more than the
bound ahead of its input while locked, a wait ends within the wall bound, a dead input costs one
wait, a lagging-by-design input never re-locks, and a live one does once it catches up."""
from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from mwcv_sim.core.lockstep import FREE, LOCKED, Lockstep

TICK = 10_000_000  # 10 ms of sim time per step
BOUND = 70_000_000


def test_free_until_the_first_input_then_locked():
    lk = Lockstep(BOUND, 0.5)
    assert lk.state == FREE
    assert all(lk.may_step(k * TICK, 0.0) for k in range(1, 100))  # no input: steps at once
    lk.on_input(99 * TICK, 100 * TICK)
    assert lk.state == LOCKED
    assert lk.may_step(100 * TICK, 0.0)
    assert lk.may_step(99 * TICK + BOUND, 0.0)  # exactly the bound ahead: allowed
    assert not lk.may_step(99 * TICK + BOUND + TICK, 0.0)  # one tick more: waits


def test_not_counted_inputs_neither_lock_nor_advance():
    lk = Lockstep(BOUND, 0.5)
    lk.on_input(5 * TICK, 6 * TICK, counted=False)  # e.g. a HOLD_STALE command
    assert lk.state == FREE and lk.newest_ns is None
    lk.on_input(5 * TICK, 6 * TICK)
    lk.on_input(50 * TICK, 14 * TICK, counted=False)
    assert lk.newest_ns == 5 * TICK


def test_a_wait_ends_when_the_input_arrives_and_is_accounted():
    lk = Lockstep(BOUND, 0.5)
    lk.on_input(0, TICK)
    to = BOUND + TICK
    assert not lk.may_step(to, 10.0) and lk.waiting
    assert not lk.may_step(to, 10.2)  # still the same step, still within the wall bound
    lk.on_input(2 * TICK, to)
    assert lk.may_step(to, 10.3) and not lk.waiting
    assert (lk.waits, lk.timeouts, lk.state) == (1, 0, LOCKED)
    assert lk.waited_s == pytest.approx(0.3)


def test_a_dead_input_costs_one_wait_then_the_plant_runs_free():
    lk = Lockstep(BOUND, 0.5)
    lk.on_input(0, TICK)
    k, wall = 1, 0.0
    while lk.may_step(k * TICK, wall):
        k += 1
    assert k * TICK == BOUND + TICK  # the first step beyond the bound waits
    assert not lk.may_step(k * TICK, wall + 0.49)
    assert lk.may_step(k * TICK, wall + 0.5)  # the wall bound: taken anyway
    assert (lk.state, lk.timeouts) == (FREE, 1)
    assert all(lk.may_step(j * TICK, wall + 0.5) for j in range(k + 1, k + 1000))  # no more waits
    assert lk.waits == 1


def test_an_input_lagging_by_design_never_relocks_a_live_one_relocks_once_caught_up():
    lk = Lockstep(BOUND, 0.5)
    lk.on_input(0, TICK)
    assert not lk.may_step(BOUND + TICK, 0.0)
    assert lk.may_step(BOUND + TICK, 1.0) and lk.state == FREE
    for k in range(9, 200):  # stamps 0.3 s behind every step (a delayed relay): stays free
        lk.on_input((k - 30) * TICK, (k + 1) * TICK)
        assert lk.state == FREE and lk.may_step((k + 1) * TICK, 1.0)
    lk.on_input(200 * TICK, 201 * TICK)  # caught up
    assert lk.state == LOCKED and lk.locks == 2


@settings(max_examples=100, deadline=None)
@given(lat=st.lists(st.integers(0, 30), min_size=1, max_size=300),
       arrive=st.lists(st.booleans(), min_size=1, max_size=300),
       bound_ticks=st.integers(2, 12), wait_ms=st.integers(0, 600))
def test_while_locked_the_plant_never_leads_by_more_than_the_bound(lat, arrive, bound_ticks, wait_ms):
    """A simulated graph: each wall millisecond the plant asks for its next step; the input
    (a consumer with a varying lag in ticks) sometimes delivers the stamp of a step it processed."""
    lk = Lockstep(bound_ticks * TICK, wait_ms / 1e3)
    sim, wall, processed = 0, 0.0, 0
    for i in range(600):
        wall = i * 1e-3
        if arrive[i % len(arrive)]:
            processed = max(processed, sim - lat[i % len(lat)] * TICK, 0)
            lk.on_input(processed, sim + TICK)
        was_locked, timeouts, since = lk.state == LOCKED, lk.timeouts, lk._wait_since
        if lk.may_step(sim + TICK, wall):
            if was_locked and lk.timeouts == timeouts:
                assert sim + TICK - lk.newest_ns <= lk.bound_ns  # never beyond the bound while locked
            else:
                assert not was_locked or since is not None and wall - since >= lk.max_wait_s - 1e-12
            sim += TICK
        else:
            assert lk.waiting and wall - lk._wait_since <= lk.max_wait_s  # waits end within the bound


# ------------------------------------------------ with the wall time of each message (the plant node)
def test_a_progressing_input_behind_locks_and_holds_the_plant_while_it_progresses():
    """The fusion started 1 s behind (its first outputs at the plant's 100 ticks): it locks at its
    second message, and the plant waits for it as long as its stamps advance, longer than
    max_wait_s in all, until it is within the bound; no timeout."""
    lk = Lockstep(BOUND, 0.5)
    lk.on_input(0, 101 * TICK, wall_s=0.0)
    assert lk.state == FREE  # a first message behind: nothing to say it is alive
    lk.on_input(TICK, 101 * TICK, wall_s=0.01)
    assert lk.state == LOCKED and lk.locks == 1  # newer: alive and progressing
    wall = 0.02
    assert not lk.may_step(101 * TICK, wall)
    for k in range(2, 101 - BOUND // TICK):  # 0.04 s of wall time per consumed sample: 3.6 s in all
        wall += 0.04
        lk.on_input(k * TICK, 101 * TICK, wall_s=wall)
        assert not lk.may_step(101 * TICK, wall + 0.03)
    assert wall > 3 * lk.max_wait_s
    lk.on_input((101 - BOUND // TICK) * TICK, 101 * TICK, wall_s=wall + 0.04)
    assert lk.may_step(101 * TICK, wall + 0.04)
    assert (lk.timeouts, lk.waits, lk.state) == (0, 1, LOCKED)


def test_an_input_behind_that_stops_progressing_runs_out_and_relocks_only_caught_up():
    lk = Lockstep(BOUND, 0.5)
    lk.on_input(0, 101 * TICK, wall_s=0.0)
    lk.on_input(TICK, 101 * TICK, wall_s=0.0)
    assert not lk.may_step(101 * TICK, 0.0)
    lk.on_input(2 * TICK, 101 * TICK, wall_s=0.3)  # progress: the wait goes on past 0.5 s
    assert not lk.may_step(101 * TICK, 0.79)
    assert lk.may_step(101 * TICK, 0.8)  # 0.5 s without progress: runs out
    assert (lk.timeouts, lk.state, lk.stalled) == (1, FREE, True)
    for k in range(3, 50):  # progressing, still behind: stalled since, so no re-lock
        lk.on_input(k * TICK, (100 + k) * TICK, wall_s=1.0 + k)
        assert lk.state == FREE and lk.may_step((100 + k) * TICK, 1.0 + k)
    lk.on_input(150 * TICK, 151 * TICK, wall_s=60.0)  # caught up
    assert lk.state == LOCKED and not lk.stalled and lk.locks == 2


def test_a_wait_with_progress_still_ends():
    """An input that creeps forward forever, never within the bound: the wait ends after
    MAX_WAIT_FACTOR x max_wait_s."""
    from mwcv_sim.core.lockstep import MAX_WAIT_FACTOR
    lk = Lockstep(BOUND, 0.5)
    lk.on_input(0, 1000 * TICK, wall_s=0.0)
    lk.on_input(1, 1000 * TICK, wall_s=0.0)
    wall, k = 0.0, 1
    assert not lk.may_step(1000 * TICK, wall)
    while not lk.may_step(1000 * TICK, wall):
        wall += 0.1
        k += 1
        lk.on_input(k, 1000 * TICK, wall_s=wall)  # 1 ns of progress per 0.1 s
        assert wall < MAX_WAIT_FACTOR * 0.5 + 0.2
    assert wall >= MAX_WAIT_FACTOR * 0.5 - 1e-9 and lk.timeouts == 1


@settings(max_examples=100, deadline=None)
@given(lat=st.lists(st.integers(0, 60), min_size=1, max_size=300),
       arrive=st.lists(st.booleans(), min_size=1, max_size=300),
       bound_ticks=st.integers(2, 12), wait_ms=st.integers(1, 600))
def test_with_wall_times_locked_steps_stay_within_the_bound_and_waits_end(lat, arrive, bound_ticks, wait_ms):
    """The simulated graph of the test above, the messages with their wall times: while locked the
    plant never leads by more than the bound, and a wait ends within max_wait_s of the input's
    last progress (and within MAX_WAIT_FACTOR x max_wait_s in all)."""
    from mwcv_sim.core.lockstep import MAX_WAIT_FACTOR
    lk = Lockstep(bound_ticks * TICK, wait_ms / 1e3)
    sim, processed, last_progress = 0, 0, None
    for i in range(900):
        wall = i * 1e-3
        if arrive[i % len(arrive)]:
            new = max(processed, sim - lat[i % len(lat)] * TICK, 0)
            if lk.newest_ns is None or new > lk.newest_ns:
                last_progress = wall
            processed = new
            lk.on_input(processed, sim + TICK, wall_s=wall)
        was_locked, timeouts, since = lk.state == LOCKED, lk.timeouts, lk._wait_since
        if lk.may_step(sim + TICK, wall):
            if was_locked and lk.timeouts == timeouts:
                assert sim + TICK - lk.newest_ns <= lk.bound_ns
            elif was_locked:  # ran out: no progress for max_wait_s, or the cap
                assert since is not None
                assert (wall - max(since, last_progress or since) >= lk.max_wait_s - 1e-12
                        or wall - since >= MAX_WAIT_FACTOR * lk.max_wait_s - 1e-12)
            sim += TICK
        else:
            assert lk.waiting
            assert wall - max(lk._wait_since, last_progress or lk._wait_since) < lk.max_wait_s
            assert wall - lk._wait_since < MAX_WAIT_FACTOR * lk.max_wait_s
