"""The heading controllers as real processes over DDS (plant, heading_ctrl, ctrl_scenario through
the orchestrator, an isolated domain per test): each controller tracks a feasible reference like
its in-process twin, unstable or bad configurations are refused with clear errors, and NaN or
stale headings give zero commands and a recovery."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from mwcv_msgs.msg import WheelCommands

from mwcv_bringup.testing import assert_run_exit_codes
from mwcv_bringup.bench.ctrl_dds import run_dds
from mwcv_heading_ctrl.eval import run_inprocess, series_from_npz

pytestmark = pytest.mark.integration

RATES = {"pid": 100.0, "fuzzy": 100.0, "alloc": 100.0, "hinf_published": 500.0, "hinf_synth": 500.0, "mpc": 100.0}
# real time (issue 18 aim 4): in lockstep with the controller's samples (in_step) the loop is
# the twin's whatever the load, and the sim slows when a node starves. Except the 500 Hz
# H-infinity graphs: at 1x the plant publishes /clock every 3rd tick (clock_max_rate_hz 200),
# so the lockstep allows 3.5 samples of lead, and hinf_published (unstable at 100 Hz) ended
# 8.7 deg RMS off its twin in a whole-suite run at load 5-16 (2348 of 2500 samples): a quarter
# of real time, /clock every tick, as before the lockstep
RTF = 1.0
RTF_500HZ = 0.25


def in_step(rate_hz: float) -> dict:
    """The plant's lockstep (mwcv_sim/core/lockstep.py) held to about the controller's one
    sample: the plant steps at most 1.5 samples (more than the one-tick minimum, less than two)
    plus the /clock granularity (the controller stamps its commands with its /clock time: every
    tick at 100 Hz, every 3rd at 500 Hz and 1x, clock_max_rate_hz 200) ahead of the newest fresh
    command. Before the lockstep a quarter of real time gave these tests that (the node had 4x
    the wall time per sample); at 1x under load it was 1-3 samples late and the loop differed
    from its twin with one sample of delay. A starved controller now slows the simulation
    instead of lagging it: the graph runs as fast as the machine lets it, up to RTF."""
    return {"lockstep_max_lag_s": 1.5 / rate_hz}


@pytest.mark.parametrize("controller", list(RATES))
def test_controller_tracks_a_feasible_reference_like_its_inprocess_twin(controller, mwcv_domain, tmp_path):
    rate = RATES[controller]
    # 500 Hz over DDS in Python on a shared 2-core machine, and mpc's QP per 10 ms step, starved
    # the nodes at 1x before the lockstep (half real time lost commands under load; mpc 1.89 deg
    # off its twin in a fresh-clone run at load 18-20) and ran at a quarter of real time; in
    # lockstep with the controller's every sample (in_step) mpc runs at up to RTF (the 500 Hz
    # graphs: RTF_500HZ)
    dds = run_dds(controller, "step10", rate, 3.0, realtime_factor=RTF_500HZ if rate > 100 else RTF, domain_id=mwcv_domain,
                  run_dir=tmp_path, timeout_s=150.0, plant_params=in_step(rate))
    assert_run_exit_codes(dds.info["exit_codes"], tmp_path / "run")
    # the processes over DDS behave like the cores with one sample of transport delay, the twin
    # given the step when the scenario really published it (its timer is late under load)
    with np.load(tmp_path / "scenario.npz") as z:
        ref = z["ref"]
    stepped = ref[:, 1] > 5.0
    assert stepped.any() and not stepped[0], "the scenario never published the step"
    late = float(ref[np.argmax(stepped), 0]) - 0.5  # step10 steps at 0.5 s
    twin = run_inprocess(controller, "step10", rate, 3.0, delay_steps=1)
    y_twin = np.interp(dds.t - late, twin.t, twin.y)
    assert np.sqrt(np.mean((dds.y - y_twin) ** 2)) < 0.5
    last = dds.t > dds.t[-1] - 1.0
    assert abs(np.mean(dds.y[last]) - np.mean(twin.y[twin.t > twin.t[-1] - 1.0])) < 0.3
    assert dds.metrics["max_abs_u"] <= 3.0 + 1e-9  # the controller's clip holds over DDS
    assert dds.info["heading_samples"] > 0.8 * 5.0 * rate  # a sample lost here and there at most
    if controller != "fuzzy":  # the static fuzzy maps keep a steady-state error (unit-tested)
        assert abs(np.mean(dds.y[last]) - 10.0) < 0.5


def test_mpc_node_falls_back_to_alloc_on_late_solves_and_flags_them(mwcv_domain, tmp_path):
    """A time budget no solve can meet: every command is alloc's, flagged (controller
    'mpc:fallback'), and the loop still tracks like the alloc twin (one sample of delay), closer
    than two more samples of delay would move it.

    Load-proofing (issue 22, from the run data of loaded runs at 1x real time, where this failed
    with RMS 0.36-0.76 deg): two timing effects of the harness, not of the controller, moved the
    response off the twin: (1) the scenario node's timer published the step 30-75 ms late (a
    pure shift: 0.28 deg RMS from 30 ms, 0.025 deg after shifting the twin by it); (2) the
    commands reached the plant (a recorder's receipt times) 1-3 samples later than the twin's one sample (the node doing a
    failed QP and alloc per step, starved, while the plant kept real time: overshoot 6-17 %
    against the twin's none). So the twin is given the step when it was really published (the
    scenario's ``ref`` record), and the plant steps in lockstep with the node's every sample
    (``in_step``; before the lockstep: a quarter of real time, 40 ms of wall time per 10 ms sample)."""
    dds = run_dds("mpc", "step10", 100.0, 3.0, realtime_factor=RTF, domain_id=mwcv_domain, run_dir=tmp_path,
                  timeout_s=150.0, ctrl_params={"mpc_time_budget_s": 1e-6}, plant_params=in_step(100.0))
    with np.load(tmp_path / "scenario.npz") as z:
        cmd, ref = z["cmd"], z["ref"]
    active = np.isin(cmd[:, 5], [WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED])
    assert active.sum() > 300 and np.all(cmd[active, 6] == 1.0)
    # the step as published: the first reference message with the step in it
    stepped = ref[:, 1] > 5.0
    assert stepped.any() and not stepped[0], "the scenario never published the step"
    late = float(ref[np.argmax(stepped), 0]) - 0.5  # step10 steps at 0.5 s
    twin = run_inprocess("alloc", "step10", 100.0, 3.0, delay_steps=1)
    y_twin = np.interp(dds.t - late, twin.t, twin.y)
    rms = np.sqrt(np.mean((dds.y - y_twin) ** 2))
    # the bound from the design: what two more samples of transport delay move the alloc loop by
    # (0.19 deg; mpc's own loop is 0.41 deg from the twin, pid's 0.34: a fallback that is not
    # alloc's fails here, the flag check aside)
    slow = run_inprocess("alloc", "step10", 100.0, 3.0, delay_steps=3)
    bound = np.sqrt(np.mean((slow.y - twin.y) ** 2))
    assert rms < bound, (f"RMS {rms:.3f} deg against the alloc twin, more than two samples of delay "
                         f"({bound:.3f}); step published {late * 1e3:.0f} ms late")
    last = dds.t > dds.t[-1] - 1.0
    assert abs(np.mean(dds.y[last]) - 10.0) < 0.5  # alloc's integrator: no steady-state error
    assert dds.metrics["max_abs_u"] <= 3.0 + 1e-9
    assert "fallback(s) to alloc" in (tmp_path / "run" / "logs" / "heading_ctrl.log").read_text(errors="replace")


def _node(domain, *ros_args, timeout=90):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    return subprocess.run([sys.executable, "-m", "mwcv_bringup.cli", "node", "heading_ctrl", "--ros-args", *ros_args],
                          capture_output=True, text=True, timeout=timeout, env=env)


@pytest.mark.parametrize("args, words", [
    (["-p", "controller:=hinf_published"], ["unstable", "100 Hz", "largest stable sample time", "rate >"]),
    (["-p", "controller:=hinf_synth", "-p", "rate_hz:=200.0"], ["unstable", "200 Hz", "largest stable sample time"]),
    (["-p", "controller:=alloc", "-p", "alloc_method:=magic"], ["alloc_method", "magic", "minmax"]),
    (["-p", "controller:=alloc", "-p", "alloc_kp:=-1.0"], ["alloc_kp", "allowed range [0.0, 10000.0]"]),
    (["-p", "controller:=hinf_published", "-p", "hinf_discretization:=euler"], ["hinf_discretization", "euler"]),
    (["-p", "controller:=fuzzy", "-p", "fuzzy_design:=/nope.yaml"], ["fuzzy design file not found", "/nope.yaml"]),
    (["-p", "controller:=pid", "-p", "quantize_command:=-0.5"], ["quantize_command", "allowed range"]),
])
def test_unstable_or_bad_configurations_are_refused_with_clear_errors(mwcv_domain, args, words):
    r = _node(mwcv_domain, *args)
    assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
    for w in words:
        assert w in r.stderr, r.stderr[-2000:]


@pytest.mark.parametrize("fault, status", [("nan_heading", WheelCommands.STATUS_INVALID_INPUT),
                                           ("stale_heading", WheelCommands.STATUS_HOLD_STALE)])
def test_nan_or_stale_heading_gives_zero_commands_then_the_loop_recovers(fault, status, mwcv_domain, tmp_path):
    t0, t1 = 1.5, 2.2
    # the recovery after the fault is judged on sim time, and the loop should not depend on
    # whether the other test workers load the machine: in lockstep with the controller's every
    # fresh sample (in_step; before the lockstep: half real time). The safe commands of the fault
    # window are not fresh: the plant waits for one 0.5 s (wall) and runs free until the
    # recovery's first fresh command (mwcv_sim/core/lockstep.py)
    res = run_dds("alloc", "step10", 100.0, 3.0, realtime_factor=RTF, domain_id=mwcv_domain, run_dir=tmp_path,
                  timeout_s=90.0, scenario_params={"fault": fault, "fault_start_s": t0, "fault_end_s": t1},
                  plant_params=in_step(100.0))
    with np.load(tmp_path / "scenario.npz") as z:
        cmd = z["cmd"]
    t, u, st = cmd[:, 0], cmd[:, 1:5], cmd[:, 5]
    # NaN: flagged at once; stale: once the heading is older than stale_timeout_s (0.2 s)
    lo = t0 + (0.05 if fault == "nan_heading" else 0.25)
    inside = (t > lo) & (t < t1)
    # commands keep coming in the window (0.45-0.65 s of sim time: 45-65 ticks at 100 Hz): at
    # least half of them (a sim-time timer fires once for a late /clock step of several periods
    # under load: 39 of 45 seen on a loaded CI-like run), every one of them safe
    assert inside.sum() > 0.5 * 100.0 * (t1 - lo), (inside.sum(), t1 - lo)
    assert np.all(st[inside] == status), np.unique(st[inside])
    assert np.all(u[inside] == 0.0)  # neutral steering, exactly
    after = t > t1 + 0.1
    assert np.all(np.isin(st[after], [WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED]))
    s = series_from_npz(tmp_path / "scenario.npz")
    assert abs(s["y"][-1] - 10.0) < 0.5  # tracking again, bumplessly restarted
    assert res.metrics["max_abs_u"] <= 3.0 + 1e-9


def test_stale_heading_with_hold_last_bridges_then_zeroes(mwcv_domain, tmp_path):
    """stale_hold_last_s: a stale heading holds the command applied before the dropout for that
    long (frozen controller), then neutral steering; fresh input restarts bumplessly from it."""
    t0, t1, hold = 1.5, 2.5, 0.4
    run_dds("alloc", "step10", 100.0, 3.0, realtime_factor=RTF, domain_id=mwcv_domain, run_dir=tmp_path,
            timeout_s=90.0, ctrl_params={"stale_hold_last_s": hold}, plant_params=in_step(100.0),
            scenario_params={"fault": "stale_heading", "fault_start_s": t0, "fault_end_s": t1})
    with np.load(tmp_path / "scenario.npz") as z:
        cmd = z["cmd"]
    t, u, st = cmd[:, 0], cmd[:, 1:5], cmd[:, 5]
    stale = st == WheelCommands.STATUS_HOLD_STALE
    first = int(np.argmax(stale & (t > t0)))
    held, before = u[first], u[first - 1]
    assert np.any(held != 0.0) and np.array_equal(held, before)  # the last command, exactly
    # held while the heading is younger than stale_timeout + hold (0.2 + 0.4 s after its last sample)
    holding = stale & (t > t[first]) & (t < t0 + 0.2 + hold - 0.05)
    assert holding.sum() > 10 and np.all(u[holding] == held)
    zeroed = stale & (t > t0 + 0.2 + hold + 0.1) & (t < t1)
    assert zeroed.sum() > 10 and np.all(u[zeroed] == 0.0)
    after = t > t1 + 0.1
    assert np.all(np.isin(st[after], [WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED]))
    s = series_from_npz(tmp_path / "scenario.npz")
    assert abs(s["y"][-1] - 10.0) < 0.5
