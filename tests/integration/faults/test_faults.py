"""Fault injection over DDS (issue 8): plant with sensors + GPS/INS fusion + heading controllers
(+ the fault_injector relay) as real processes through the orchestrator, at twice real time
(the kill under `mwcv up`: real time).

Each test asserts the behaviour the issue asks for, with bounds from the sensor models and the
nodes' parameters (mwcv_sim/params/plant.yaml, mwcv_localization/params/fusion.yaml,
mwcv_heading_ctrl/params/heading_ctrl.yaml), not from recorded outputs."""
from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from mwcv_msgs.msg import LocalizationStatus, WheelCommands

from mwcv_bringup.testing import assert_run_exit_codes
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import bag_info, read_messages

pytestmark = pytest.mark.integration

NS = 1_000_000_000
# twice real time (issue 18 aim 4). Before the plant's lockstep this ran at 1x: with another
# test worker on the second core, plant + fusion + controllers at 2x starved (the fusion fell
# behind, the controllers went stale before any fault: measured), and a fault test must see the
# fault's effect, not the machine's. Now the plant steps in lockstep with the controller's fresh
# commands and, with the controller, with the fused /odometry/local it closes on (as the
# mission: mwcv_sim/core/lockstep.py), so overload slows the simulation instead; a fault that
# stops an input (frozen, dropped, killed) costs one wait of lockstep_max_wait_s, then the plant
# runs free until the input catches up
RATE = 2.0
STALE_S = 0.2  # heading_ctrl stale_timeout_s (its default, params/heading_ctrl.yaml)
SPEED = 1.5  # plant speed_mps [m/s]
# plant sensor model (mwcv_sim/params/plant.yaml)
ACCEL_BIAS_SIGMA = 0.05  # imu_accel_bias_sigma_mps2 [m/s^2]
GYRO_BIAS_SIGMA = 8.7e-4  # imu_gyro_bias_sigma_radps [rad/s]
COMPASS_SIGMA_DEG, COMPASS_BIAS_DEG = 0.5, 1.0  # compass_noise_sigma_deg, compass_bias_deg
GATE_MAX_CONSECUTIVE, GNSS_RATE_HZ = 10, 1.0  # fusion gate_max_consecutive, plant gnss_rate_hz
OUTPUTS = (C.ODOM_FILTERED.name, C.GPS_FILTERED.name, C.WHEEL_CMD.name, C.HEADING_REF.name)


def small_graph(duration_s: float = 0.0, ctrl: bool = True, seed: int = 3, rate: float = RATE) -> dict:
    """Plant (clock, sensors) + fusion + heading_ctrl on the fused pose. With the controllers the
    fusion has the mission's settings (100 Hz output carried to the newest IMU sample); without,
    its defaults (20 Hz, un-predicted: less load on a shared machine)."""
    nodes = [
        {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
         "parameters": {"publish_clock": True, "realtime_factor": rate, "speed_mps": SPEED, "seed": seed,
                        **({"lockstep_odometry_topic": "odometry/local"} if ctrl else {})},
         "clock_source": True, "required": True, "ready_topic": "/ground_truth/odom"},
        {"name": "fusion", "node": "fusion", "params_files": ["pkg://mwcv_localization/params/fusion.yaml"],
         "parameters": {"datum": "43.9455, -78.8964, 84.0", **({"output_rate_hz": 100.0, "predict_to_newest_imu": True}
                                                               if ctrl else {})},
         "required": True, "ready_topic": "/localization/status"},
    ]
    if ctrl:
        nodes.append({"name": "heading_ctrl", "node": "heading_ctrl",
                      "params_files": ["pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml"],
                      # zero at once on stale input (stale_hold_last_s 0, the params file's default)
                      "parameters": {"controller": "alloc", "stale_hold_last_s": 0.0}, "required": False, "respawn": True,
                      "respawn_delay_s": 0.5, "ready_topic": "/wheel_cmd"})
    return {"name": "fault_small", "use_sim_time": True, "duration_s": duration_s, "ready_timeout_s": 60.0,
            "progress": {"heading": "/ground_truth/odom"}, "nodes": nodes}


def _t(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _ns(msg) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


def _floats(msg):
    """Every float of a message (recursively), for the no-NaN/Inf check."""
    if isinstance(msg, float):
        yield msg
    elif isinstance(msg, (list, tuple, np.ndarray)) or type(msg).__name__ == "array":
        for v in msg:
            yield from _floats(v)
    elif hasattr(msg, "get_fields_and_field_types"):
        for name in msg.get_fields_and_field_types():
            yield from _floats(getattr(msg, name))


def _assert_stopped(g, killed: str | None = None) -> dict:
    """Stop the graph: every process gone, exit codes by the plugin's one policy
    (mwcv_bringup.testing.check_exit_codes), a killed node respawned once, the others started once."""
    codes = g.assert_exit_codes(killed={killed: signal.SIGKILL} if killed else None)
    for name, p in g.orch.procs.items():
        assert not p.alive, name
    assert all(len(c) == (2 if name == killed else 1) for name, c in codes.items()), codes
    return codes


def _watch(g, *topics):
    """Watch ``topics``: the contract's RELIABLE ones with a RELIABLE subscription (every message
    caught, whatever the load), the sensor streams deep and best effort (the plugin's)."""
    for t in topics:
        g.topic(t, reliable=C.BY_NAME[t].qos == C.QosClass.RELIABLE)


def _relay_counts(g, topic: str) -> dict[str, int]:
    """The relay's own counts for ``topic`` (its shutdown line, after g.stop()): "in", "passed",
    "dropped", "frozen", "corrupted", "delayed" and per fault kind "<kind> active" (messages it
    was active on) and "<kind> hit" (messages it acted on). Exact, unlike a best-effort probe."""
    lines = [ln for ln in g.log("fault_injector").splitlines() if ln.startswith(f"fault_injector: {topic}: ")]
    assert lines, f"no relay counts for {topic} in the fault_injector log"
    return {k: int(v) for k, v in re.findall(r"([a-z][a-z ]*?) (\d+)(?:, |$)", lines[-1].split(": ", 2)[2])}


def _min_binomial_n(p: float, k_sigma: float = 5.0) -> int:
    """Smallest sample for which the k-sigma band of a Binomial(n, p) count excludes both 0 and
    2 p n (k sqrt(n p (1-p)) < p n): below it a check of the share at p cannot tell p from a
    fault that never acts or acts twice as often."""
    return math.floor(k_sigma ** 2 * (1 - p) / p) + 1


def _horizontal_errors(g):
    """(stamp s, |fused - truth| horizontal [m]): the truth (100 Hz) interpolated at each fused
    stamp, where a truth sample lies within 20 ms (the probe is best effort: it may miss some)."""
    tr = np.array([(_t(m), m.pose.pose.position.x, m.pose.pose.position.y) for m in g.messages(C.GROUND_TRUTH.name)])
    od = np.array([(_t(m), m.pose.pose.position.x, m.pose.pose.position.y) for m in g.messages(C.ODOM_FILTERED.name)])
    i = np.clip(np.searchsorted(tr[:, 0], od[:, 0]), 1, len(tr) - 1)
    near = np.minimum(np.abs(tr[i, 0] - od[:, 0]), np.abs(tr[i - 1, 0] - od[:, 0])) <= 0.02
    x = np.interp(od[:, 0], tr[:, 0], tr[:, 1])
    y = np.interp(od[:, 0], tr[:, 0], tr[:, 2])
    return np.column_stack([od[:, 0], np.hypot(od[:, 1] - x, od[:, 2] - y)])[near]


# ----------------------------------------------------------------------------- IMU NaN / spikes
def test_imu_nan_and_spikes_never_reach_an_output(mwcv_graph):
    t0, t1, p_nan, p_spike, mag, delay = 4.0, 8.0, 0.2, 0.05, 5.0, 0.3
    faults = {"seed": 1, "faults": [
        {"kind": "delay", "topic": "/gps/fix", "start_s": t0, "end_s": t1, "delay_s": delay},
        {"kind": "nan", "topic": "/imu/data", "start_s": t0, "end_s": t1, "probability": p_nan},
        {"kind": "spike", "topic": "/imu/data", "start_s": t0, "end_s": t1, "probability": p_spike,
         "magnitude": mag}]}
    g = mwcv_graph(small_graph(), faults=faults)
    _watch(g, C.IMU.name, C.LOC_STATUS.name, C.GPS_FIX.name, *OUTPUTS)
    raw_fix = g.topic("/faults/in/gps/fix", C.GPS_FIX.type)  # the plant's output before the relay
    g.publish_heading_ref(deg=10.0)
    g.sleep(t1 + 2.0 - g.now())
    # what the consumers saw: the probe's catch (best effort, deep) is a sample of the relay's
    # output that DDS took without looking at the values, so its NaN and spike shares are the
    # relay's rates (binomial, 5 sigma) whatever share of the stream it caught; the sample only
    # has to show that the wire carries NaN (n_wire). The rates themselves, with the power of
    # every sample of the window, on the relay's own exact counts below.
    imu = [m for m in g.messages(C.IMU.name) if t0 <= _t(m) <= t1]
    n, n_sent = len(imu), round(100 * (t1 - t0)) + 1  # plant imu_rate_hz 100, stamps on the 10 ms grid
    # (the probe caught 197 and 111 of 401 at load 18 and 24, however deep its reader: the loss
    # is in the transport; n_wire: a wire without NaN shows in such a sample, P < 1e-6)
    n_wire = math.ceil(math.log(1e-6) / math.log(1 - p_nan))
    assert n_wire <= n <= n_sent, (n, n_wire, n_sent)
    nan = sum(not all(math.isfinite(v) for v in _floats(m.angular_velocity)) for m in imu)
    assert nan > 0 and abs(nan - p_nan * n) < 5 * math.sqrt(n * p_nan * (1 - p_nan)), (nan, n)
    # a spike: |gyro x| >= mag - (true roll rate + noise, far below 1 rad/s)
    spikes = sum(math.isfinite(m.angular_velocity.x) and abs(m.angular_velocity.x) > mag - 1.0 for m in imu)
    p = p_spike * (1 - p_nan)
    assert abs(spikes - p * n) < 5 * math.sqrt(n * p * (1 - p)), (spikes, n)
    assert all(all(math.isfinite(v) for v in _floats(m.angular_velocity)) for m in g.messages(C.IMU.name)
               if not t0 <= _t(m) <= t1)
    # the fusion core's count of the NaN samples it dropped (checked against the relay's below);
    # a status stamped after the window (and its latency) has them all
    st = g.wait_for(C.LOC_STATUS.name, lambda s: _t(s) > t1 + 0.5, timeout=30.0, since_now=False,
                    description=f"a status stamped after {t1 + 0.5:g} s")
    dropped = int(re.search(r"imu_invalid=(\d+)", st.message).group(1))
    # ... and not a single NaN or Inf on any output topic, during or after the faults
    for topic in OUTPUTS:
        msgs = g.messages(topic)
        assert msgs, topic
        bad = [m for m in msgs if not all(math.isfinite(v) for v in _floats(m))]
        assert not bad, f"{topic}: {len(bad)} of {len(msgs)} messages carry NaN/Inf, first {bad[0]}"
    assert any(_t(m) > t1 for m in g.messages(C.ODOM_FILTERED.name))
    # the relay held the fixes of the window for delay_s (sim time; /clock resolution 10 ms + the hop).
    # Lower bound from each fix's stamp (when the plant made it: the relay cannot have it earlier;
    # the probe's lateness only adds to it). Upper bounds against the probe's own receipt of the same
    # fix before the relay: the probe's lateness under load is in both receipts and cancels, what
    # is left is the relay's hold (delay_s inside the window, none outside) plus its hop
    raw_recv = {_ns(m): t for t, m in raw_fix.stamped()}
    relayed = [(t, m) for t, m in g.topic(C.GPS_FIX.name).stamped() if _ns(m) in raw_recv]
    lag = {_t(m): t - _t(m) for t, m in relayed}
    held = {_t(m): t - raw_recv[_ns(m)] for t, m in relayed}
    inside = [k for k in lag if t0 <= k <= t1]
    outside = [k for k in lag if not t0 <= k <= t1]
    assert len(inside) >= 3 and all(lag[k] >= delay - 0.011 for k in inside), lag
    # upper bounds on the median: the relay's own lateness does not cancel (a relay starved on a
    # loaded machine publishes late in sim time: one fix held 0.3 s + a late hop in a fresh-clone
    # run beside another), but it hits single fixes, while a relay that holds for the wrong time
    # (or holds outside the window) shifts every one of them
    assert float(np.median([held[k] for k in inside])) <= delay + delay / 2, held
    assert outside and float(np.median([held[k] for k in outside])) < delay / 2, held
    _assert_stopped(g)
    # the relay's own counts (exact): it saw the window's samples (its 50-deep input may lose a
    # few under load, never more than the plant made) and hit them at the configured rates
    # (binomial, 5 sigma; P(no spike at all in 400 samples at 5 %) = 1e-9)
    rc = _relay_counts(g, C.IMU.name)
    assert max(n, _min_binomial_n(p_nan)) <= rc["nan active"] <= n_sent and rc["spike active"] == rc["nan active"], rc
    na = rc["nan active"]
    assert abs(rc["nan hit"] - p_nan * na) < 5 * math.sqrt(na * p_nan * (1 - p_nan)), rc
    assert 0 < rc.get("spike hit", 0) and abs(rc["spike hit"] - p_spike * na) < 5 * math.sqrt(na * p_spike * (1 - p_spike)), rc
    # the fusion dropped every NaN sample it got and counted it, and nothing else: at most what the
    # relay sent (a fusion that also counted spikes or repeats goes above it: 20 % of what it got
    # are NaN, the spikes add 4 %), and the NaN share of what reached it: the fusion's subscription
    # (best effort, 5 deep) loses samples under load as the probe does, without looking at them,
    # so dropped / nan hit is its reception share; more than half, as the former 5 sigma band
    # around p n_sent asked (a fusion that never counts, or counts once, fails it). Its own
    # reception per window is not reported, so this lower bound still leans on the fusion
    # receiving half of its IMU stream
    assert 0.5 * rc["nan hit"] < dropped <= rc["nan hit"], (st.message, rc)
    print(f"\nIMU window: probe caught {n} of {n_sent} ({nan} NaN, {spikes} spikes); relay {rc}; fusion dropped {dropped}")


# ----------------------------------------------------------------------------- GNSS outage
def test_estimation_error_bounded_through_a_gnss_outage_and_recovering(mwcv_graph):
    t0, t1 = 12.0, 20.0
    g = mwcv_graph(small_graph(ctrl=False), faults={"faults": [{"kind": "gnss_outage", "start_s": t0, "end_s": t1}]})
    _watch(g, C.ODOM_FILTERED.name, C.GROUND_TRUTH.name, C.GPS_FIX.name, C.GPS_VEL.name, C.GNSS_RAW.name,
           C.LOC_STATUS.name)
    g.sleep(t1 - g.now())
    g.wait_for(C.ODOM_FILTERED.name, lambda m: _t(m) > t1, timeout=20.0, since_now=False,
               description=f"a fused output stamped after {t1:g} s")
    # what the consumers saw: nothing from the receiver inside the window
    for topic in (C.GPS_FIX.name, C.GPS_VEL.name, C.GNSS_RAW.name):
        stamps = [_t(m) for m in g.messages(topic)]
        assert any(s < t0 for s in stamps), topic
        assert not [s for s in stamps if t0 <= s <= t1], topic
    # before the outage the fused error is within the receiver's own error model: 3 sigma of the
    # horizontal fix covariance (pseudorange white + correlated noise x DOP, mwcv_sim.core.gnss)
    fixes = [m for m in g.messages(C.GPS_FIX.name) if _t(m) < t0 and m.status.status >= 0]
    sig_h = max(math.sqrt(m.position_covariance[0] + m.position_covariance[4]) for m in fixes)
    vels = [m for m in g.messages(C.GPS_VEL.name) if _t(m) < t0]
    sig_v = math.sqrt(vels[-1].twist.covariance[0] + vels[-1].twist.covariance[7])
    bound_gnss = 3.0 * sig_h
    e = _horizontal_errors(g)
    pre = e[(e[:, 0] > t0 - 5.0) & (e[:, 0] < t0)]
    # (how many outputs the probe sees depends on the machine's load: it is best effort)
    assert len(pre) > 20, f"{len(pre)} fused outputs seen in the 5 s before the outage"
    assert pre[:, 1].max() < bound_gnss, (pre[:, 1].max(), bound_gnss)
    e_start = pre[-1, 1]
    # through the outage: dead reckoning from there, error growth bounded by 3 sigma of the
    # velocity at the start (GNSS velocity), the IMU's accelerometer bias (0.5 b tau^2), the
    # heading error (compass bias + noise) and the gyro bias (0.5 v b_g tau^2)
    inside = e[(e[:, 0] >= t0) & (e[:, 0] <= t1)]
    tau = inside[:, 0] - t0
    psi = math.radians(COMPASS_BIAS_DEG + 3 * COMPASS_SIGMA_DEG)
    growth = (3 * sig_v * tau + 0.5 * 3 * ACCEL_BIAS_SIGMA * tau ** 2 + SPEED * psi * tau
              + 0.5 * SPEED * 3 * GYRO_BIAS_SIGMA * tau ** 2)
    # outputs all through the window (their number depends on the load: the low-latency output
    # carries each filter output to the newest IMU sample, several may share a stamp)
    seen = [_t(m) for m in g.messages(C.ODOM_FILTERED.name) if t0 <= _t(m) <= t1]
    truth = [_t(m) for m in g.messages(C.GROUND_TRUTH.name) if t0 <= _t(m) <= t1]
    assert len(inside) > 20 and inside[0, 0] < t0 + 1.0 and inside[-1, 0] > t1 - 1.0, \
        (inside[[0, -1], 0], len(seen), seen[:1] + seen[-1:], len(truth), truth[:1] + truth[-1:])
    # (on the fused stamps themselves, caught by a reliable subscription: the errors are only
    # where the best-effort truth probe has a sample within 20 ms, and a loaded fresh clone, load
    # 15-18, had it miss 5 s of the truth while the outputs were there)
    assert np.diff(np.sort(seen)).max() < 2.0, np.sort(seen)
    worst = np.argmax(inside[:, 1] - growth)
    assert np.all(inside[:, 1] <= e_start + growth + 0.1), \
        f"error {inside[worst, 1]:.2f} m at {inside[worst, 0]:.2f} s > bound {e_start + growth[worst] + 0.1:.2f} m"
    # (a frozen estimate would be SPEED * (t1 - t0) = 12 m off by the end: the bound is tighter)
    assert e_start + growth[-1] + 0.1 < SPEED * (t1 - t0)
    modes = {m.mode for m in g.messages(C.LOC_STATUS.name) if t0 + 3.0 <= _t(m) <= t1}
    assert modes == {LocalizationStatus.MODE_DEAD_RECKONING}, modes
    # recovering: back within the receiver's error model once GNSS returns, at the latest after the
    # fusion's re-anchoring (gate_max_consecutive rejected fixes at the GNSS rate) plus two epochs
    recover_s = GATE_MAX_CONSECUTIVE / GNSS_RATE_HZ + 2.0

    def recovered(m):
        tr = [x for x in g.messages(C.GROUND_TRUTH.name)[-100:] if abs(_t(x) - _t(m)) < 0.006]
        return bool(tr) and _t(m) > t1 + 1.0 and math.hypot(m.pose.pose.position.x - tr[0].pose.pose.position.x,
                                                            m.pose.pose.position.y - tr[0].pose.pose.position.y) < bound_gnss
    m = g.wait_for(C.ODOM_FILTERED.name, recovered, timeout=recover_s, clock="sim",
                   description=f"horizontal error back below {bound_gnss:.2f} m")
    # 2 s of outputs after it: waited for on their stamps (a loaded fusion publishes behind the
    # clock, so a 2 s sleep left fewer than the 40 outputs of 2 s at 20 Hz to check)
    g.wait_for(C.ODOM_FILTERED.name, lambda o: _t(o) > _t(m) + 2.0, timeout=30.0, since_now=False,
               description=f"a fused output stamped after {_t(m) + 2.0:.2f} s")
    e = _horizontal_errors(g)
    after = e[e[:, 0] > _t(m)]
    assert len(after) > 20 and after[:, 1].max() < bound_gnss
    print(f"\noutage {t0:g}-{t1:g} s: error before <= {pre[:, 1].max():.2f} m (bound {bound_gnss:.2f}), at start "
          f"{e_start:.2f} m, max inside {inside[:, 1].max():.2f} m (bound at end {e_start + growth[-1] + 0.1:.2f}), "
          f"recovered at {_t(m):.2f} s, max after {after[:, 1].max():.2f} m")
    # and GNSS is fused again: loosely coupled, fresh accepted updates
    st_end = g.latest(C.LOC_STATUS.name)
    st_t1 = [x for x in g.messages(C.LOC_STATUS.name) if _t(x) <= t1][-1]
    assert st_end.mode == LocalizationStatus.MODE_LOOSE and st_end.time_since_gnss_s < 2.0 / GNSS_RATE_HZ
    assert st_end.updates_accepted > st_t1.updates_accepted, (st_t1.updates_accepted, st_end.updates_accepted)
    _assert_stopped(g)


# ----------------------------------------------------------------------------- stale input, respawn
def test_controllers_hold_zero_on_frozen_or_dropped_heading_and_recover_from_a_kill(mwcv_graph):
    fz, dr, kill_at = (7.0, 9.0), (11.0, 13.0), 15.0
    faults = {"faults": [
        {"kind": "freeze", "topic": "/odometry/local", "start_s": fz[0], "end_s": fz[1]},
        {"kind": "drop", "topic": "/odometry/local", "start_s": dr[0], "end_s": dr[1]},
        {"kind": "kill", "node": "heading_ctrl", "at_s": kill_at}]}
    g = mwcv_graph(small_graph(), faults=faults)
    _watch(g, C.WHEEL_CMD.name, C.ODOM_LOCAL.name)
    g.publish_heading_ref(deg=10.0)
    first_pid = g.pid("heading_ctrl")
    g.sleep(kill_at - g.now())
    deadline = time.monotonic() + 30.0
    while g.orch.procs["heading_ctrl"].starts < 2 and time.monotonic() < deadline:
        g.check_required()
        time.sleep(0.05)
    assert g.orch.procs["heading_ctrl"].starts == 2 and g.pid("heading_ctrl") != first_pid
    assert g.orch.procs["heading_ctrl"].exit_codes[0] == -signal.SIGKILL
    cmds_before_kill = [m for m in g.messages(C.WHEEL_CMD.name)]
    # the respawned controller gets the latched reference and the fused heading: commands flow again
    # (stamped after the kill: under load the probe can still be taking the killed controller's
    # last commands when the respawn is seen, and the respawn's imports take 6-12 s at load 15)
    g.wait_for(C.WHEEL_CMD.name, lambda m: _ns(m) > kill_at * NS
               and m.status in (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED),
               timeout=60.0, description="a tracking command from the respawned controller")
    # then until n_after of its commands, stamped over at least span_s, are in (the probe is
    # RELIABLE: each one is caught; how soon they come is the loaded machine's business, not a
    # window's; the span, for the headings it stepped on: 20 commands alone came within 40 ms
    # of stamps at load 16-24, over 4 headings)
    n_after, span_s = 20, 1.0

    def enough(_m) -> bool:
        after = [_ns(c) for c in g.messages(C.WHEEL_CMD.name) if _ns(c) > kill_at * NS]
        return len(after) >= n_after and max(after) - min(after) >= span_s * NS
    g.wait_for(C.WHEEL_CMD.name, enough, timeout=60.0, since_now=False,
               description=f"{n_after} commands stamped over {span_s:g} s after the kill")
    # the respawned controller steps on the headings it gets (compute_on: odometry, the default:
    # one command per new heading, decimated to rate_hz), from the stamps (the probe's receipt
    # rate would depend on the load): never faster than rate_hz over the span, and as often as
    # the headings come: the median command step at most a period above the median step of the
    # odometry/local stamps the same probe saw meanwhile (both best effort; under load the fusion
    # itself publishes at 46-79 Hz of its 100, so a fixed 10 ms would test the fusion's load)
    st = np.array([_ns(m) for m in g.messages(C.WHEEL_CMD.name) if _ns(m) > kill_at * NS])
    assert len(st) >= n_after and np.all(np.diff(st) >= 0), len(st)
    od = np.unique([_ns(m) for m in g.messages(C.ODOM_LOCAL.name) if st[0] <= _ns(m) <= st[-1]])
    dt_ns = 10_000_000  # small_graph's heading_ctrl rate_hz: 100
    # the rate bound is the event path's (tracking commands: status OK/SATURATED; the watchdog's
    # HOLD_STALE commands come on its own timer, and under load both can share a /clock instant:
    # 501 commands in 4.3 s at load 18, counted by the RELIABLE probe). (+0.2 s: commands are
    # stamped on arrival, and a late burst of headings compresses them)
    tr = np.array([_ns(m) for m in g.messages(C.WHEEL_CMD.name) if _ns(m) > kill_at * NS
                   and m.status in (WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED)])
    assert len(tr) >= 1 and len(tr) <= (tr[-1] - tr[0] + 200_000_000) / dt_ns + 1, (len(tr), (tr[-1] - tr[0]) / dt_ns)
    assert len(od) >= 5 and np.median(np.diff(st)) <= np.median(np.diff(od)) + dt_ns, \
        (np.median(np.diff(st)), np.median(np.diff(od)))
    _assert_stopped(g, killed="heading_ctrl")

    # what the controllers received: nothing stamped inside either window; in the frozen one, copies
    # of the last message before it instead: one per fusion output the relay got in the window
    # (the relay's own "frozen" count; how many outputs the fusion managed is the load's), and
    # the RELIABLE probe caught them (all of them, short of a writer's 10-deep history being
    # overrun: at least one, never more than the relay made)
    odom = g.messages(C.ODOM_LOCAL.name)
    for a, b in (fz, dr):
        assert not [m for m in odom if a * NS <= _ns(m) <= b * NS], (a, b)
    s_frozen = max(_ns(m) for m in odom if _ns(m) < fz[0] * NS)
    copies = [m for m in odom if _ns(m) == s_frozen]
    rc = _relay_counts(g, C.ODOM_LOCAL.name)
    assert rc.get("frozen", 0) == rc["freeze hit"] >= 1 and rc["drop hit"] >= 1, rc
    # the original (+ a twin: the fusion can publish one stamp twice) and at least one copy
    assert 2 <= len(copies) <= rc["frozen"] + 2, (len(copies), rc)
    print(f"\nfrozen: {len(copies)} copies caught, relay {rc}; {len(st)} commands after the kill")
    assert len({(m.pose.pose.position.x, m.pose.pose.orientation.z) for m in copies}) <= 2  # one message (+ a twin)
    # frozen (same message, same stamp) and dropped input: stale after stale_timeout_s -> exactly
    # zero commands with status HOLD_STALE for the rest of the window (whatever the transport lag:
    # nothing newer than the window's start exists before its end); tracking before and after.
    # "The rest of the window": the watchdog publishes on its timer, and the RELIABLE probe
    # caught each command, so commands stamped in both halves of the stale part (a controller
    # that goes silent on stale input, or sends one zero and stops, fails; how many per second
    # the loaded controller managed is a benchmark's figure)
    for (a, b) in (fz, dr):
        inside = [m for m in cmds_before_kill if a + STALE_S + 0.05 < _t(m) <= b]
        mid = (a + STALE_S + 0.05 + b) / 2
        assert any(_t(m) <= mid for m in inside) and any(_t(m) > mid for m in inside), \
            (a, b, [round(_t(m), 3) for m in inside][:20])
        assert all(m.status == WheelCommands.STATUS_HOLD_STALE for m in inside), {m.status for m in inside}
        assert all((m.r1, m.r2, m.l1, m.l2) == (0.0, 0.0, 0.0, 0.0) for m in inside)
        # tracking before the window and again after it (bumpless restart from the zero command),
        # wherever the heading reached the controllers fresh: an odometry/local the probe (beside
        # the controller, behind the same relay) received at most half of stale_timeout_s after
        # its stamp. On a loaded machine the fusion falls further behind than that for seconds
        # (load 18-24: 2 s after the freeze with every command HOLD_STALE, correctly), and there
        # a stale hold is the right answer, not a missed restart
        recv = [(t_rx, _t(m)) for t_rx, m in g.topic(C.ODOM_LOCAL.name).stamped()]
        for lo, hi in ((a - 1.9, a), (b, b + 1.9)):
            fresh = [ts for t_rx, ts in recv if lo < t_rx < hi - 0.1 and ts > lo and t_rx - ts <= STALE_S / 2]
            statuses = {m.status for m in cmds_before_kill if lo < _t(m) < hi}
            assert not fresh or statuses & {WheelCommands.STATUS_OK, WheelCommands.STATUS_SATURATED}, \
                (lo, hi, statuses, len(fresh))


# ----------------------------------------------------------------------------- required node death
def test_killing_a_required_node_ends_mwcv_up_cleanly_with_a_finalised_bag(tmp_path, mwcv_domain):
    # real time: the kill is asserted within 0.1 s of its scheduled sim time (the orchestrator's
    # schedule, a wall-clock poll; starved 2 s at load 16 once)
    graph = small_graph(duration_s=30.0, rate=1.0)
    graph["record"] = [C.GROUND_TRUTH.name, C.ODOM_FILTERED.name, C.WHEEL_CMD.name]
    (tmp_path / "graph.yaml").write_text(yaml.safe_dump(graph, sort_keys=False))
    (tmp_path / "kill.yaml").write_text("faults:\n  - {kind: kill, node: fusion, at_s: 5.0}\n")
    run = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "mwcv_bringup.cli", "up", str(tmp_path / "graph.yaml"),
                        "--faults", str(tmp_path / "kill.yaml"), "--domain", str(mwcv_domain), "--run-dir", str(run),
                        "--quiet"], capture_output=True, text=True, timeout=150)
    out = r.stdout + r.stderr
    assert r.returncode == 1, out[-3000:]
    assert re.search(r"fault: SIGKILL to fusion at t=5\.\d\d s \(scheduled 5 s\)", out), out[-3000:]
    assert "stopping: required node 'fusion' exited with code -9" in out
    info = json.loads((run / "run.json").read_text())
    assert info["failed"] and info["stop_reason"].startswith("required node 'fusion' exited with code -9")
    assert info["exit_codes"]["fusion"] == [-9]
    assert_run_exit_codes(info["exit_codes"], run, killed={"fusion": signal.SIGKILL})
    b = bag_info(run / "bag")  # finalised: metadata written, every message readable
    assert b["topics"][C.GROUND_TRUTH.name]["count"] > 0 and b["topics"][C.ODOM_FILTERED.name]["count"] > 0
    last_odom = max(_t(m) for topic, _ty, _t_ns, m in read_messages(run / "bag", [C.ODOM_FILTERED.name]))
    assert 3.0 < last_odom < 5.5  # fused output until the kill, none after
    assert (run / "faults.yaml").read_text().startswith("faults:")
