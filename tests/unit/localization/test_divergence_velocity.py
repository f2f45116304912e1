"""The divergence monitor's rejected-velocity rule (core/divergence.py; the fault test's flake):
when it fires, and when one faulty source or a healthy filter's odd rejection must not."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from mwcv_localization.core.divergence import VELOCITY_RUN, DivergenceMonitor

NS = 1_000_000_000
T = 3.0  # reject_timeout_s


def monitor() -> DivergenceMonitor:
    m = DivergenceMonitor(window_s=20.0, probability=0.999, min_count=5, reject_timeout_s=T,
                          max_consecutive=10, cooldown_s=20.0)
    m.reset(0)  # a start: the fix rules' cooldown runs, not the velocity rule's
    return m


def run(m, t0_s, t1_s, speed_ok, vel_ok, fix_ok=lambda t: True):
    """Odometer at 10 Hz, GNSS velocity and fixes at 1 Hz from t0 to t1 (the fix after the
    velocity of its epoch, as the queue orders them); ``*_ok(t)``: the gate's outcome.
    Returns (stamp, reason) of the first reason, or None."""
    for k in range(int(round(t0_s * 10)), int(round(t1_s * 10)) + 1):
        t = k * NS // 10
        if speed_ok is not None:
            m.add_velocity(t, "speed", speed_ok(t / NS))
        if k % 10 == 0:
            if vel_ok is not None:
                m.add_velocity(t, "gnss_velocity", vel_ok(t / NS))
            why = m.add_fix(t, 2.0, 3, fix_ok(t / NS))
            if why is not None:
                return t / NS, why
    return None


def test_every_velocity_input_rejected_fires_at_the_first_fix_after_the_timeout():
    m = monitor()
    got = run(m, 0.0, 10.0, lambda t: t < 2.0, lambda t: t < 2.0)
    assert got is not None and got[1].startswith(VELOCITY_RUN), got
    # the first rejections at 2.0: the window's speeds are mostly rejected from ~3.6 s, its
    # GNSS velocities from 4.0 (2, 3, 4 of 2..5): at the fix of 4 s, within T + 1 s
    assert 3.0 < got[0] <= 2.0 + T + 1.0, got
    assert "gnss_velocity" in got[1] and "speed" in got[1]


def test_the_gnss_velocity_decides_where_there_is_one():
    # heading off: the speeds pass (right speed), the GNSS velocities do not: fires
    got = run(monitor(), 0.0, 10.0, lambda t: True, lambda t: t < 1.0)
    assert got is not None and got[0] <= 1.0 + T + 1.0, got
    # a faulty odometer (wrong units) beside a good GNSS velocity: never
    assert run(monitor(), 0.0, 60.0, lambda t: False, lambda t: True) is None
    # no GNSS velocity: the odometer alone decides, at most once per cooldown (20 s)
    m = monitor()
    got = run(m, 0.0, 10.0, lambda t: False, None)
    assert got is not None and got[0] <= T + 1.0
    m.reset(int(got[0] * NS))
    assert run(m, got[0] + 0.1, got[0] + 19.0, lambda t: False, None) is None
    assert run(m, got[0] + 19.1, got[0] + 25.0, lambda t: False, None) is not None


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 10_000), p=st.floats(0.0, 0.1))
def test_scattered_rejections_of_a_healthy_filter_never_fire(seed, p):
    """Up to 10 % of each source rejected at random (a healthy filter: 1e-4; the walk's
    hand-swing Doppler ~10 %), for 60 s: no window has both sources mostly rejected or every
    GNSS velocity rejected. (Derandomised: at 10 % four 1 Hz GNSS velocities in a row are all
    rejected once in 10^4 windows, a rate a random draw would hit now and then.)"""
    rng = np.random.default_rng(seed)
    assert run(monitor(), 0.0, 60.0, lambda t: rng.random() >= p, lambda t: rng.random() >= p
               ) is None


def test_the_rejected_fix_run_is_unchanged_and_comes_first():
    m = monitor()
    got = run(m, 0.0, 10.0, lambda t: t < 5.0, lambda t: t < 5.0, fix_ok=lambda t: t < 2.0)
    assert got is not None and "fixes rejected in a row" in got[1] and got[0] == 2.0 + T
