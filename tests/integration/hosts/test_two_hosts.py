"""The graph split over two "hosts" (issue 8): two network namespaces joined by a veth pair, the
plant with its sensor emulators on "sim", fusion + heading controllers + a step reference (and
the orchestrator's monitor, i.e. this test's probe) on "autonomy", real DDS over UDP across the
link (layout ``two_hosts``, :mod:`mwcv_bringup.launch.placement`, docs/two_hosts.md).

Asserted from the topics: the loop closes across the link (the plant's heading reaches the step
reference, commanded from the other host on the fused pose), the fused position is within the
GNSS error model of the truth; and that the traffic really crossed the veth: every node runs in
its namespace, no node maps a Fast DDS shared-memory segment, the veth counters carry the
streams, and the plant's topics stop while the link is down and resume when it is back.
Skipped (with the reason) only where network namespaces cannot be created."""
from __future__ import annotations

import math
import os
import subprocess
import time

import numpy as np
import pytest

from mwcv_bringup.launch.placement import Netns
from mwcv_bringup.launch.shm import mapped_files
from mwcv_msgs_py import contract as C

from .._graphs import yaw_deg

# netns_capable (tests/conftest.py) creates a scratch namespace when the test starts, not at
# collection time, and skips with the reason where that fails
pytestmark = [pytest.mark.integration, pytest.mark.usefixtures("netns_capable")]

RATE = 1.0  # sim speed: this graph's processes pay for UDP on a shared 2-core machine
STEP_S, STEP_DEG = 2.0, 10.0
OUTAGE_S = 2.0  # link down this long (wall s)
#: the plant's lockstep (``lockstep_max_wait_s``, plant.yaml): with the link down no wheel command
#: arrives, so the plant waits this long (wall) before it runs free: sim time the hole lacks
LOCKSTEP_MAX_WAIT_S = 0.5


def split_graph() -> dict:
    nodes = [
        {"name": "plant", "node": "plant", "params_files": ["pkg://mwcv_sim/params/plant.yaml"],
         "parameters": {"publish_clock": True, "realtime_factor": RATE, "speed_mps": 1.5, "seed": 5},
         "clock_source": True, "required": True, "ready_topic": "/ground_truth/odom", "host": "sim"},
        {"name": "fusion", "node": "fusion", "params_files": ["pkg://mwcv_localization/params/fusion.yaml"],
         "parameters": {"datum": "43.9455, -78.8964, 84.0", "output_rate_hz": 100.0, "predict_to_newest_imu": True},
         "required": True, "ready_topic": "/localization/status", "host": "autonomy"},
        {"name": "heading_ctrl", "node": "heading_ctrl",
         "params_files": ["pkg://mwcv_heading_ctrl/params/heading_ctrl.yaml"],
         # the controller as the mission configures it (mission.yaml): a stale fused heading holds
         # the last command 0.5 s before zero. With zero at once, a loaded machine's 0.2-1.1 s
         # fusion output gaps (measured in failing runs' bags, load 3.5-16) made the plant turn
         # back 3-6 deg off the step: the test is about the loop across the veth, not that gap
         "parameters": {"controller": "alloc", "stale_hold_last_s": 0.5},
         "required": True, "ready_topic": "/wheel_cmd"},  # default host
        {"name": "heading_reference", "node": "heading_reference",
         "parameters": {"step_times_s": [0.0, STEP_S], "step_values_deg": [0.0, STEP_DEG]},
         "required": True, "ready_topic": "/heading_ref"},
    ]
    return {"name": "two_hosts_loop", "use_sim_time": True, "hosts": "two_hosts",
            "progress": {"reference": "/heading_ref", "heading": "/ground_truth/odom"}, "nodes": nodes}


def _t(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _netns_ids() -> set[str]:
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True)
    return {line.split()[0] for line in r.stdout.splitlines() if line.strip()}


@pytest.mark.timeout(480)  # its waits: ready 60 s, a sim-time wait (wall guard 10 x 25 + 30 s), 15 s, shutdown
def test_loop_closes_across_the_veth_over_udp(mwcv_graph):
    g = mwcv_graph(split_graph(), ready_timeout=60.0)
    net = g.orch.placement
    assert isinstance(net, Netns) and set(net.ns.values()) <= _netns_ids()
    names = set(net.ns.values())
    for t in (C.GROUND_TRUTH.name, C.ODOM_FILTERED.name, C.GPS_FIX.name, C.WHEEL_CMD.name):
        g.topic(t)

    # every node runs in the namespace of its host; none maps a Fast DDS shared-memory segment
    expected = {"plant": "sim", "fusion": "autonomy", "heading_ctrl": "autonomy", "heading_reference": "autonomy"}
    for node, host in expected.items():
        pid = g.pid(node)
        assert os.stat(f"/proc/{pid}/ns/net").st_ino == os.stat(f"/run/netns/{net.ns[host]}").st_ino, node
        assert not (shm := mapped_files(pid, missing_ok=False)), f"{node} uses shared memory: {sorted(shm)}"
        assert f"ip netns exec {net.ns[host]} " in g.log(node).splitlines()[0]
    c0 = {h: net.counters(h) for h in net.hosts}

    # the loop closes across the link: truth (sim -> autonomy) reaches the step the controller,
    # on the fused heading, commands from the other host (autonomy -> sim)
    g.wait_for(C.GROUND_TRUTH.name, lambda m: _t(m) > STEP_S and abs(yaw_deg(m) - STEP_DEG) < 1.0, timeout=25.0,
               clock="sim", description=f"plant heading within 1 deg of the {STEP_DEG:g} deg step")
    g.sleep(2.0)
    # the controller holds the reference on the fused heading it is given, apart from the short
    # transients after a GNSS correction of map -> odom (the loop closes on the continuous odom
    # heading; a correction moves the reference there, then the loop re-tracks: 0.3 -> 1.56 ->
    # 0.24 deg within 0.3 s in a loaded fresh-clone run); the plant follows up to the estimate's
    # error, bounded by the filter's own 3 sigma (another run had the fused heading 1.9 deg off the
    # truth 6 s after the start while the loop held the estimate on the step)
    fused = g.messages(C.ODOM_FILTERED.name)[-100:]
    fused_err = np.abs(np.array([yaw_deg(m) for m in fused]) - STEP_DEG)
    yaw_sigma_deg = math.degrees(math.sqrt(max(m.pose.covariance[35] for m in fused)))
    assert np.percentile(fused_err, 90) < 1.0, \
        f"the loop did not hold the reference on the fused heading: {np.sort(fused_err)[-10:]} deg"
    assert fused_err.max() < 1.5 + 3.0 * yaw_sigma_deg, (fused_err.max(), yaw_sigma_deg)
    tail = [yaw_deg(m) for m in g.messages(C.GROUND_TRUTH.name)[-100:]]
    assert np.abs(np.array(tail) - STEP_DEG).max() < 1.5 + 3.0 * yaw_sigma_deg, \
        f"heading did not hold the reference: {np.abs(np.array(tail) - STEP_DEG).max():.2f} deg, yaw sigma {yaw_sigma_deg:.2f}"
    statuses = [m.status for m in g.messages(C.WHEEL_CMD.name)[-100:]]
    assert statuses.count(1) + statuses.count(0) > 50, f"controller mostly not active: {statuses[-20:]}"

    # fused position within the receiver's error model of the truth (3 sigma of the fix covariance)
    tr = np.array([(_t(m), m.pose.pose.position.x, m.pose.pose.position.y) for m in g.messages(C.GROUND_TRUTH.name)])
    od = np.array([(_t(m), m.pose.pose.position.x, m.pose.pose.position.y) for m in g.messages(C.ODOM_FILTERED.name)
                   if _t(m) > 1.0])
    assert len(od) > 50, f"only {len(od)} fused outputs reached the monitor"
    err = np.hypot(od[:, 1] - np.interp(od[:, 0], tr[:, 0], tr[:, 1]), od[:, 2] - np.interp(od[:, 0], tr[:, 0], tr[:, 2]))
    fixes = [m for m in g.messages(C.GPS_FIX.name) if m.status.status >= 0]
    bound = 3.0 * max(math.sqrt(m.position_covariance[0] + m.position_covariance[4]) for m in fixes)
    assert err.max() < bound, f"fused position {err.max():.2f} m from the truth > {bound:.2f} m"

    # the traffic crossed the veth: the autonomy end received the plant's streams (at least the
    # 100 Hz truth and IMU the monitor and fusion take) and sent the 100 Hz commands back
    c1 = {h: net.counters(h) for h in net.hosts}
    rx = c1["autonomy"]["rx_bytes"] - c0["autonomy"]["rx_bytes"]
    tx = c1["autonomy"]["tx_bytes"] - c0["autonomy"]["tx_bytes"]
    n_truth = len(tr)
    assert rx > n_truth * 300, f"autonomy veth received {rx} B for {n_truth} truth messages"
    assert tx > n_truth * 50, f"autonomy veth sent {tx} B"
    sim_tx = c1["sim"]["tx_bytes"] - c0["sim"]["tx_bytes"]  # the same bytes from the other end (read a bit apart)
    assert abs(sim_tx - rx) < 0.1 * rx, (sim_tx, rx)

    # link down for OUTAGE_S: the plant runs on (its sim time, on its host's wall clock, goes on)
    # but nothing it sends arrives; link up: its messages arrive again. Asserted on the plant's
    # own stamps, in arrival order, not on how long the probe took to drain what was in flight:
    # the messages from the link going down up to the first one after it came back show exactly
    # one hole, right before that first one, of at least the outage less the lockstep's one wait
    # and half a second of slack (the hole's sim time is the plant's free run while the link is
    # down). The first message "after it came back" is the first one stamped past where the hole
    # must end: on a loaded machine (load 15-18, a fresh clone beside four suites) the probe was
    # still draining messages sent before the link went down when the wait began, took one of
    # those as the first one back, and found no hole before it
    truth = g.topic(C.GROUND_TRUTH.name)
    n0, before = truth.count, truth.latest()
    net.set_link(False)
    try:
        time.sleep(OUTAGE_S)  # the outage itself (not an assertion)
        assert g.alive("plant")
    finally:
        net.set_link(True)
    min_hole = (OUTAGE_S - LOCKSTEP_MAX_WAIT_S - 0.5) * RATE
    back = g.wait_for(C.GROUND_TRUTH.name, lambda m: _t(m) > _t(before) + min_hole, timeout=15.0,
                      description="plant messages again after the link is back")
    with truth.cond:
        since = [m for _t_recv, m in list(truth.items)[-(truth.count - n0):]] if truth.count > n0 else []
    stamps = [_t(before)] + [_t(m) for m in since]
    k = stamps.index(_t(back))
    d = np.diff(stamps[:k + 1])
    assert np.all(d > 0), stamps[:k + 1]  # in order
    # exactly one hole (``back`` may be a few messages after the first one past the outage:
    # those arrived between the link coming back and the wait), as long as the outage less slack
    holes = int(np.sum(d > 0.5 * RATE))
    assert holes == 1 and d.max() >= min_hole, \
        f"{holes} holes, the largest {d.max():.2f} s sim: messages arrived during the outage"

    g.assert_exit_codes()
    assert not names & _netns_ids(), "namespaces left after the shutdown"
