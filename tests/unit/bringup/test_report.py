"""The run summary's command-smoothness figures (command_step_p999, command_jumps) and the
reference turned from odom into map (mwcv_bringup.launch.report), on generated series."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from mwcv_bringup.launch.report import command_steps, ref_in_map


def _cmd(u, status=None, dt=0.01):
    n = len(u)
    status = np.zeros(n) if status is None else np.asarray(status, dtype=float)
    return np.column_stack([np.arange(n) * dt, u, u * 0.5, -u, np.zeros(n), status])


@settings(max_examples=30, deadline=None)
@given(n_jumps=st.integers(0, 6), seed=st.integers(0, 1000))
def test_jumps_are_counted_and_the_percentile_is_the_per_step_change(n_jumps, seed):
    rng = np.random.default_rng(seed)
    du = rng.uniform(-0.05, 0.05, 3000)
    at = rng.choice(np.arange(100, 2900), n_jumps, replace=False)
    du[at] = rng.choice([-1.0, 1.0], n_jumps) * rng.uniform(0.6, 1.5, n_jumps)
    u = np.cumsum(du)
    r = command_steps(_cmd(u), np.zeros((0, 2)))
    assert r["command_jumps"] == n_jumps
    assert r["command_step_p999"] == pytest.approx(np.quantile(np.abs(np.diff(u)), 0.999))
    assert r["command_step_max"] == pytest.approx(np.abs(np.diff(u)).max())


def test_steps_into_or_out_of_hold_stale_and_after_a_reference_step_are_not_jumps():
    u = np.zeros(1000)
    u[300:] = 2.0          # a jump while tracking: counted
    u[500:600] = 0.0       # HOLD_STALE (status 2) to zero and back: the safety behaviour
    u[800:] = 3.0          # right after a reference step: the commands may move
    status = np.zeros(1000)
    status[500:600] = 2
    ref = np.array([(0.0, 0.0), (7.95, 0.0), (8.0, math.radians(10.0))])
    r = command_steps(_cmd(u, status), ref)
    assert r["command_jumps"] == 1 and r["command_step_max"] == pytest.approx(2.0)
    # the percentile over the smooth-reference steps leaves out the one after the reference step
    u2 = np.zeros(3000)
    u2[800:] = 3.0
    ref2 = np.array([(0.0, 0.0), (7.95, 0.0), (8.0, math.radians(10.0))])
    r2 = command_steps(_cmd(u2), ref2)
    assert r2["command_step_p999"] == pytest.approx(np.quantile(np.abs(np.diff(u2)), 0.999))
    assert r2["command_step_p999_smooth_ref"] == 0.0 and r2["command_step_max"] == pytest.approx(3.0)


def test_reference_in_odom_is_turned_into_map_with_the_transform_at_its_stamp():
    refs = [(0.5, 0.1, "odom"), (1.5, 0.2, "odom"), (2.5, 0.3, "map"), (0.1, 0.0, "odom")]
    map_yaw = {"odom": [(0.4, 0.01), (1.0, 0.05)]}
    out = ref_in_map(refs, map_yaw)
    # (0.1 s: no transform yet, left out); odom yaw + map -> odom yaw held from its stamp; map kept
    assert np.allclose(out, [[0.5, 0.11], [1.5, 0.25], [2.5, 0.3]])


def test_input_on_time_figures_leave_out_the_steps_during_and_after_a_gap_of_the_input():
    """A jump inside a gap of the heading input (and within 0.3 s after it) is the fusion's, not
    counted on time; the same jump with the input on time is."""
    u = np.zeros(2000)
    u[500:] = 1.0    # at 5.0 s, inside the input's gap 4.9-5.05 s
    u[1200:] = 0.0   # at 12.0 s, input on time
    stamps = np.arange(0.0, 20.0, 0.01)
    stamps = stamps[(stamps < 4.9) | (stamps > 5.05)]
    r = command_steps(_cmd(u), np.zeros((0, 2)), input_stamps=stamps)
    assert r["command_jumps"] == 2 and r["command_jumps_input_on_time"] == 1
    # the steps from the last stamp before the gap to 0.3 s after the first one after it are left out
    a, b = stamps[stamps < 5.0].max(), stamps[stamps > 5.0].min()
    t = np.arange(1, 2000) * 0.01
    assert r["command_steps_input_on_time"] == 1999 - np.sum((t >= a) & (t <= b + 0.3))


def test_a_jump_after_a_gap_of_the_controllers_own_output_is_not_on_time_but_the_gap_is_counted():
    """issue 16: the controller process stalled (no command for 0.15 s) while the bag's copy of
    its input shows no gap: the step after the stall is not on time, the stall is counted
    (command_gaps_input_on_time); a jump with both streams on time is still a jump, and command
    gaps up to own_gap_s (a missed heading, 20 ms) change nothing."""
    t = np.round(np.arange(0.0, 20.0, 0.01), 2)
    keep = (t < 5.0) | (t > 5.15)    # the controller published nothing from 5.0 to 5.15 s
    keep &= ~np.isin(t, (3.0, 8.0))  # two single missed commands
    u = np.where(t >= 5.15, 1.0, 0.0) + np.where(t >= 12.0, -1.0, 0.0)
    cmd = _cmd(u)[keep]
    cmd[:, 0] = t[keep]
    stamps = np.arange(0.0, 20.0, 0.01)  # the input, on time throughout
    r = command_steps(cmd, np.zeros((0, 2)), input_stamps=stamps)
    assert r["command_jumps"] == 2 and r["command_jumps_input_on_time"] == 1
    assert r["command_gaps_input_on_time"] == 1
    steps_t = cmd[1:, 0]
    a, b = steps_t[steps_t < 5.0].max(), steps_t[steps_t > 5.0].min()  # the gap 4.99 -> 5.16 s
    left_out = (steps_t >= a) & (steps_t <= b + 0.3)
    assert r["command_steps_input_on_time"] == len(steps_t) - left_out.sum()
    # a command gap inside a gap of the input is the input's: not counted as the controller's
    r2 = command_steps(cmd, np.zeros((0, 2)), input_stamps=stamps[(stamps < 4.95) | (stamps > 5.2)])
    assert r2["command_gaps_input_on_time"] == 0 and r2["command_jumps_input_on_time"] == 1


def test_clock_metrics_median_rate_and_the_lockstep_counters_at_the_end():
    from mwcv_bringup.launch.report import clock_metrics

    rng = np.random.default_rng(3)
    rates = rng.uniform(3.0, 5.0, 41)
    rows = [{"plant_steps": "10"}]  # the first report has no rate yet
    rows += [{"realtime_factor": f"{r:.6f}", "realtime_factor_target": "5.0", "lockstep /wheel_cmd waits": str(k),
              "lockstep /wheel_cmd waited_s": f"{0.01 * k:.3f}", "lockstep /wheel_cmd state": "locked"}
             for k, r in enumerate(rates)]
    m = clock_metrics(rows)
    assert m["realtime_factor_median"] == pytest.approx(np.median(rates), abs=1e-6)
    assert m["realtime_factor_target"] == 5.0
    assert m["lockstep_wheel_cmd_waits"] == 40.0 and m["lockstep_wheel_cmd_waited_s"] == pytest.approx(0.4)
    assert not any("state" in k for k in m)  # the state is not a number
    assert clock_metrics([]) == {}  # no clock source in the graph


@settings(max_examples=100, deadline=None)
@given(counts=st.lists(st.integers(0, 500), min_size=12, max_size=12).filter(lambda c: sum(c) > 0))
def test_the_lead_figures_are_the_histograms_percentiles_and_share(counts):
    """lockstep lead_ticks (the plant's lead over an input at each step, per tick of 10 ms) as the
    percentiles and the >= 50 ms share of the expanded sample of leads."""
    from mwcv_bringup.launch.report import lead_figures

    tick = 0.01
    leads = np.repeat(np.arange(len(counts)) * tick, counts)
    f = lead_figures(counts, tick)
    assert f["lead_steps"] == len(leads)
    assert f["lead_p50_s"] == pytest.approx(np.quantile(leads, 0.5, method="inverted_cdf"))
    assert f["lead_p99_s"] == pytest.approx(np.quantile(leads, 0.99, method="inverted_cdf"))
    assert f["lead_share_ge_50ms"] == pytest.approx(np.mean(leads >= 0.05 - 1e-9))


def test_clock_metrics_carry_the_lead_figures_of_each_input():
    from mwcv_bringup.launch.report import clock_metrics

    rows = [{"realtime_factor": "4.9", "lockstep_tick_s": "0.01",
             "lockstep /odometry/local lead_ticks": "0 90 5 3 1 1 0 0 0 0 0 0"}]
    m = clock_metrics(rows)
    assert (m["lockstep_odometrylocal_lead_p50_s"], m["lockstep_odometrylocal_lead_p99_s"]) == (0.01, 0.04)
    assert m["lockstep_odometrylocal_lead_share_ge_50ms"] == pytest.approx(0.01)
