"""The heading node's timing cores (mwcv_heading_ctrl.core.trigger): how many controller steps a
heading is worth (event-driven control, issue 18) and the blending of small reference jumps
(issue 16), on generated inputs."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mwcv_heading_ctrl.core import designs
from mwcv_heading_ctrl.core.predict import CommandModel
from mwcv_heading_ctrl.core.trigger import ReferenceBlend, periods_elapsed, stale_gap, steps_due

DT = 10_000_000  # 100 Hz


@settings(max_examples=200, deadline=None)
@given(gaps=st.lists(st.integers(0, 60_000_000), min_size=1, max_size=200))
def test_steps_cover_the_elapsed_time_of_the_stepped_headings(gaps):
    """Over any sequence of stamps, the steps taken equal the elapsed time in periods (to half a
    period per stepped message), a message < 0.75 period after the last stepped one is not
    stepped, and the first always is."""
    stamps = np.cumsum([1_000_000_000] + gaps)
    last, total, stepped = None, 0, []
    for s in stamps:
        n = steps_due(int(s), last, DT, max_steps=100)
        if last is None:
            assert n == 1
        elif s - last < 0.75 * DT:
            assert n == 0
        else:
            assert n >= 1 and abs(n * DT - (s - last)) <= 0.5 * DT
        if n:
            total += n
            stepped.append(s)
            last = int(s)
    assert abs((total - 1) * DT - (stepped[-1] - stepped[0])) <= 0.5 * DT * len(stepped)


def test_a_faster_source_is_decimated_and_long_gaps_are_capped():
    stamps = np.arange(0, 1_000_000_000, 5_000_000)  # 200 Hz headings, 100 Hz control
    last, steps = None, []
    for s in stamps:
        n = steps_due(int(s), last, DT, 20)
        if n:
            steps.append(n)
            last = int(s)
    assert len(steps) == 100 and set(steps) == {1}
    assert steps_due(2_000_000_000, 0, DT, max_steps=20) == 20
    assert steps_due(5, 10, DT, 20) == 0  # an older stamp


def _stalled_loop(stall: tuple[int, int], rule: bool, rate_dps: float = 8.0, depth: int = 5, n: int = 450):
    """The node's event path (node.py ``_on_odom`` / ``_control``: alloc, limit 3) closed on the
    ch.7 model, on a reference ramp; headings at 100 Hz, except that the node itself stalls over
    the periods ``stall`` (no command published, the plant holds the last one) and then receives
    only the newest ``depth`` of them (its keep-last input queue). ``rule``: a heading gap beyond
    the stale timeout restarts bumplessly (stale_gap). Returns the per-step command changes and
    the index of the step across the stall."""
    stale = 200_000_000
    bank = designs.build("alloc").make(0.01, 3.0)
    plant = CommandModel(limit=3.0)
    last = prev = held = None
    active, u_last, out = False, np.zeros(4), []
    for k in range(n):
        if stall[0] <= k < stall[1]:
            continue
        for j in (range(max(stall[1] - depth, stall[0]), k + 1) if k == stall[1] else [k]):
            s = j * DT
            y, r = plant.psi(s), rate_dps * max(s * 1e-9 - 1.0, 0.0)
            if rule and stale_gap(s, prev, stale):
                active = False
            prev = s
            m = steps_due(s, last, DT, stale // DT)
            if not m:
                continue
            last = s
            if not active:
                bank.reset_bumpless(u_last, r, y)
                active = True
            else:
                for _ in range(m - 1):  # the missed periods on the held inputs
                    bank.step(*held)
            held = (r, y)
            u_last = bank.step(r, y)
            plant.command(k * DT + 1_000_000, u_last)
            out.append((j, u_last))
    du = np.max(np.abs(np.diff(np.array([u for _, u in out]), axis=0)), axis=1)
    return du, next(i for i, (j, _) in enumerate(out) if j >= stall[1] - depth) - 1


@pytest.mark.parametrize("stall", [(300, 330), (200, 260)])
def test_a_stall_of_the_node_itself_restarts_bumplessly_instead_of_stepping_the_gap(stall):
    """issue 16: a loaded machine stalls the controller process for 0.3 s now and then; its
    watchdog never sees the input stale (its sim clock is a subscription too) and the bag shows the
    input on time. The first heading after it was worth 20 held-input periods plus the gap's
    heading change in one published step; restarted bumplessly (stale_gap), the step across the
    stall is no larger than the loop's own steps on the ramp."""
    du, i = _stalled_loop(stall, rule=True)
    others = np.delete(du, i)
    assert du[i] <= others.max(), (du[i], others.max())
    old, i_old = _stalled_loop(stall, rule=False)
    assert old[i_old] > 1.5 * np.delete(old, i_old).max()


def test_a_stale_gap_is_one_beyond_the_stale_timeout():
    assert not stale_gap(1_000, None, 200)
    assert not stale_gap(1_200, 1_000, 200) and stale_gap(1_201, 1_000, 200)


def _event_and_watchdog(arrivals_ns, phase_ns: int, watchdog_steps, after_ns: int = 15_000_000,
                        max_ns: int = 150_000_000):
    """The node's two paths (node.py ``_on_odom`` / ``_tick``): heading k stamped k*DT arrives at
    ``arrivals_ns[k]``; the watchdog ticks every DT at ``phase_ns`` and, once the newest heading is
    ``after_ns`` old, steps ``watchdog_steps(now, last)`` periods on its prediction. Returns, per
    heading, whether it was computed on arrival, and the watchdog's step instants with their tick."""
    events = sorted([(int(a), 1, k) for k, a in enumerate(arrivals_ns)]
                    + [(int(t), 0, -1) for t in range(phase_ns, int(max(arrivals_ns)) + DT, DT)])
    last, newest, on_arrival, ahead = None, None, [False] * len(arrivals_ns), []
    for now, kind, k in events:
        if kind == 1:
            newest = k * DT
            if steps_due(newest, last, DT, 20):
                last, on_arrival[k] = newest, True
        elif last is not None and after_ns <= now - newest <= max_ns:
            n = watchdog_steps(now, last)
            if n:
                last += n * DT
                ahead.append((last, now))
    return np.array(on_arrival), ahead


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), late_share=st.floats(0.05, 0.5), phase=st.integers(0, DT - 1))
def test_the_watchdog_never_steps_into_the_future_and_on_time_headings_are_computed_on_arrival(seed, late_share,
                                                                                               phase):
    """Headings at 100 Hz, a share of them 5-9 ms late (a loaded probe or fusion), the watchdog at
    any phase: its steps stay at or before the tick (periods_elapsed), and every heading except
    those right after a watchdog step is computed on arrival. Rounding the watchdog's periods
    (steps_due) steps up to half a period ahead and then drops on-time headings: the latency
    benchmark's event p50 equalled the timer's."""
    rng = np.random.default_rng(seed)
    n = 400
    delay = 1_000_000 + np.where(rng.random(n) < late_share, rng.integers(5_000_000, 9_000_000, n), 0)
    arrivals = np.maximum.accumulate(np.arange(n) * DT + delay)  # in order, as DDS delivers them
    on_arrival, ahead = _event_and_watchdog(arrivals, phase, lambda now, last: periods_elapsed(now, last, DT, 20))
    assert all(step <= tick for step, tick in ahead)
    after_watchdog = {k for k in range(n) for step, _tick in ahead if (k - 1) * DT < step <= k * DT + DT // 4}
    missed = [k for k in range(1, n) if not on_arrival[k] and k not in after_watchdog]
    assert not missed, missed[:10]
    # the rounding it replaces: ahead of the tick and more headings only stored
    on_r, ahead_r = _event_and_watchdog(arrivals, phase, lambda now, last: steps_due(now, last, DT, 20))
    if any(step > tick for step, tick in ahead_r):
        assert on_r.sum() < on_arrival.sum()


@settings(max_examples=100, deadline=None)
@given(jump_deg=st.floats(-2.9, 2.9), tau=st.floats(0.05, 1.0), rate=st.floats(-0.3, 0.3))
def test_a_small_jump_is_continuous_then_decays_and_a_ramp_keeps_its_slope(jump_deg, tau, rate):
    """Reference r(t) = rate t + jump (from t = 1 s): blended it is continuous at the jump and
    converges to the new reference with time constant tau; the ramp's slope is not delayed."""
    b = ReferenceBlend(tau, math.radians(3.0))
    t1 = 1_000_000_000
    before = rate * 1.0
    after = before + math.radians(jump_deg)
    b.on_new(before, after, t1)
    assert after + b.offset(t1) == pytest.approx(before, abs=1e-12)
    for k in (1, 2, 3):
        t = t1 + int(k * tau * 1e9)
        assert b.offset(t) == pytest.approx(-math.radians(jump_deg) * math.exp(-k), rel=1e-6, abs=1e-12)
    # the slope of the blended reference right after the jump: the ramp's plus the decay
    h = 1_000  # 1 us
    s = ((after + rate * 1e-6 + b.offset(t1 + h)) - (after + b.offset(t1))) / 1e-6
    assert s == pytest.approx(rate + math.radians(jump_deg) / tau, rel=1e-2, abs=1e-3)


def test_a_large_jump_is_a_commanded_step_and_the_circle_is_respected():
    b = ReferenceBlend(0.2, math.radians(3.0))
    b.on_new(0.0, math.radians(25.0), 0)
    assert b.offset(0) == 0.0  # a 25 deg step is taken at once
    b.on_new(math.pi - 0.01, -math.pi + 0.01, 0)  # 0.02 rad across the +-pi cut, not 2 pi
    assert b.offset(0) == pytest.approx(-0.02)
    off = ReferenceBlend(0.0, math.radians(3.0))
    off.on_new(0.0, 0.01, 0)
    assert off.offset(0) == 0.0
    with pytest.raises(ValueError, match="time constant"):
        ReferenceBlend(-1.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(jump=st.floats(-10.0, 10.0).filter(lambda v: abs(v) > 1e-6), tau=st.floats(0.01, 1.0),
       rate=st.floats(0.5, 50.0))
def test_a_blended_jump_never_moves_the_reference_faster_than_the_rate_limit(jump, tau, rate):
    """issue 16: the exponential's first step is jump * dt / tau (a 7.5 deg goal-heading jump: 0.37
    deg per 10 ms); with the rate limit the offset changes by at most rate * dt per step (1 ms grid),
    starts continuous and still decays to zero."""
    b = ReferenceBlend(tau, math.radians(10.0), math.radians(rate))
    b.on_new(math.radians(jump), 0.0, 0)
    # the horizon: a decay to 1e-3 of the jump takes ln(1000) = 6.9 tau on the exponential and
    # |jump| / rate at the rate limit (no faster: the slope is bounded by it), so 1.1 x the larger
    # of the two, on the same 1 ms grid. Was 10 x max(tau, |jump| / rate): up to 200 s (200 000
    # offsets) where 22 s shows it all, and an offset decaying at a fifth of the rate passed
    # (issue 18: 7x fewer points where the rate limit sets the time)
    ts = np.arange(0, int(1.1 * 1e9 * max(math.log(1e3) * tau, abs(jump) / rate)), 1_000_000)
    o = np.array([b.offset(int(t)) for t in ts])
    assert o[0] == pytest.approx(math.radians(jump))
    assert np.all(np.abs(np.diff(o)) <= math.radians(rate) * 1e-3 * (1 + 1e-9))
    assert abs(o[-1]) < 1e-3 * abs(o[0])
    fast = ReferenceBlend(tau, math.radians(10.0))  # without the limit: the exponential's slope
    fast.on_new(math.radians(jump), 0.0, 0)
    if abs(jump) / tau > 1.1 * rate:
        assert abs(fast.offset(0) - fast.offset(1_000_000)) > math.radians(rate) * 1e-3
