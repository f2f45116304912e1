"""Bags users can trust (issue 20), as real processes over DDS.

* A recorder SIGKILLed at a random moment of a running graph: after `mwcv bag recover`, every
  message its complete chunks held on disk just before the kill is in the bag (byte for byte,
  same receive times, in order), each equal to what an independent subscriber (the test
  probe) received where it received it; the same for the run bag of `mwcv up` (which recovers
  it itself).
* `mwcv record -a`: every topic of the graph (a namespaced one too), read back with the mcap
  library and with rosbags, type hashes as the publishers advertise them, QoS as offered.
* `mwcv replay --loop` through the fusion: three passes, each fused, the 2nd and 3rd equal to
  the offline `mwcv fuse` of the same bag (and so to the 1st).
* Replaying a run bag with `--clock`: one clock (the recorded /clock is not played), the
  recorded fusion outputs only when asked for.
"""
from __future__ import annotations

import math
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import yaml

from mwcv_bringup.testing import check_exit_codes
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import (BagError, BagWriter, bag_info, copy_bag, read_messages, read_unfinished,
                              recover_bag, typestore, unfinished_files)

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[3]
COMMA = ROOT / "bags" / "comma2k19_seg40"
COMMA_PARAMS = ROOT / "src" / "mwcv_localization" / "params" / "comma.yaml"


def _ref(name="heading_reference", ns=""):
    n = {"name": name, "node": "heading_reference", "namespace": ns,
         "parameters": {"step_times_s": [0.0, 1.0], "step_values_deg": [3.0, 5.0], "rate_hz": 50.0}}
    if not ns:
        n["ready_topic"] = "/heading_ref"
    return n


def _stamp(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def _spawn(args: list[str], env: dict):
    """`mwcv ARGS` as a child process; its output lines collect in the returned list."""
    import threading
    proc = subprocess.Popen([sys.executable, "-m", "mwcv_bringup.cli", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True).start()
    return proc, lines


def _wait_line(lines: list[str], pattern: str, timeout: float = 60.0):
    import re
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for line in list(lines):
            m = re.search(pattern, line)
            if m:
                return m
        time.sleep(0.1)
    raise AssertionError(f"no line matching {pattern!r} in:\n" + "".join(lines)[-2000:])


def _wait_for_writes(bag: Path, log: Callable[[], str], timeout=90.0):
    """Until the recorder has received its first /heading_ref message (its own log line; its
    subscriptions match seconds after it starts on a loaded machine). ``log``: the recorder's log
    text so far. (It waited for 300 bytes of storage file before, and went on silently when
    they never came.)"""
    _wait_for_mcap(bag, timeout)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and "/heading_ref: first message received" not in log():
        time.sleep(0.05)
    assert "/heading_ref: first message received" in log(), \
        f"the recorder received no /heading_ref message in {timeout:g} s:\n" + log()[-2000:]


def _wait_for_mcap(bag: Path, timeout=30.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not list(bag.glob("*.mcap")):
        time.sleep(0.05)
    assert list(bag.glob("*.mcap")), f"no storage file in {bag}"


# Why no share of "messages stamped before the last second" (it was >= 95 %): /heading_ref is
# LATCHED (RELIABLE, KEEP_LAST 1), so a recorder not scheduled for one publish period (20 ms) on a
# loaded machine misses samples in DDS, before any writing, and how long its flush timer runs late
# is the load's. What the recorder itself guarantees, and what a crash must not undo, is exact:
# the complete chunks it had on disk when it was killed (read just before the SIGKILL with
# read_unfinished, read only) are all in the recovered bag. A recorder that kept messages in
# memory (no flush) never reaches the 40 on disk the test waits for; one whose recovery dropped a
# chunk fails the check.
_ON_DISK = 40


def _wait_on_disk(bag: Path, n: int, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and sum(1 for _m in read_unfinished(bag, ["/heading_ref"])) < n:
        time.sleep(0.1)
    have = sum(1 for _m in read_unfinished(bag, ["/heading_ref"]))
    assert have >= n, f"only {have} /heading_ref messages flushed to {bag} in {timeout:g} s"


def _check_kept(on_disk: list, recovered: list) -> None:
    """``on_disk``/``recovered``: [(topic, type, t_ns, cdr)] before the kill / after recovery
    (compared as multisets: the reader before the kill gives file order, the one after time order)."""
    from collections import Counter
    assert len(on_disk) >= _ON_DISK
    lost = Counter(on_disk) - Counter(recovered)
    assert not lost, (f"the recovered bag ({len(recovered)} messages) lost {sum(lost.values())} of the "
                      f"{len(on_disk)} on disk before the kill, e.g. {sorted((t, ns) for t, _y, ns, _r in lost)[:5]}")


def _check_content(got: dict, sent: dict) -> None:
    """Every recorded /heading_ref is one the reference node sends (its configured steps, map
    frame, stamps increasing), equal field by field to the probe's copy where the probe got it."""
    steps = {math.radians(3.0), math.radians(5.0)}  # _ref()'s step_values_deg
    assert all(m.heading_rad in steps and m.header.frame_id == C.FRAME_MAP for m in got.values()), \
        sorted({(m.heading_rad, m.header.frame_id) for m in got.values()})
    seen = [s for s in got if s in sent]
    assert seen, "the probe received none of the recorded messages"
    for s in seen:
        m = got[s]
        assert (m.heading_rad, m.yaw_rate_radps, m.header.frame_id) == \
            (sent[s].heading_rad, sent[s].yaw_rate_radps, sent[s].header.frame_id)


def test_a_killed_recorder_keeps_what_it_had_flushed(mwcv_graph):
    g = mwcv_graph({"name": "rec_kill", "nodes": [_ref()]}, record=["all"])
    log = g.topic("/heading_ref")
    bag = g.run_dir / "bag"
    _wait_for_writes(bag, lambda: g.log("recorder"))
    _wait_on_disk(bag, _ON_DISK)
    time.sleep(random.uniform(0.0, 1.5))  # a random moment
    on_disk = list(read_unfinished(bag))
    g.kill("recorder", signal.SIGKILL)
    time.sleep(0.5)
    sent = {_stamp(m): m for m in log.messages()}
    g.stop()
    assert unfinished_files(bag), "a killed recorder cannot have finished its bag"
    with pytest.raises(BagError, match="mwcv bag recover"):
        bag_info(bag)
    rep = recover_bag(bag)
    recovered = [(t, ty, ns, bytes(raw)) for t, ty, ns, raw in read_messages(bag, decode=False)]
    _check_kept([(t, ty, ns, bytes(raw)) for t, ty, ns, raw in on_disk], recovered)
    got = {_stamp(m): m for _t, _ty, _ns, m in read_messages(bag, ["/heading_ref"])}
    assert rep["topics"]["/heading_ref"] == len(got) >= _ON_DISK
    _check_content(got, sent)


def test_up_recovers_the_run_bag_of_a_killed_recorder(tmp_path):
    from mwcv_bringup.nodes.probe import Probe
    from mwcv_bringup.testing import next_domain_id
    graph = tmp_path / "g.yaml"
    graph.write_text(yaml.safe_dump({"name": "up_kill", "duration_s": 0, "record": "all", "nodes": [_ref()]}))
    run = tmp_path / "run"
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    domain = next_domain_id()  # the worker's range (``--isolated`` picks from the pid: may collide)
    probe = Probe(domain, name="up_kill_probe")
    try:
        log = probe.watch("/heading_ref")
        proc, lines = _spawn(["up", str(graph), "--domain", str(domain), "--run-dir", str(run)], env)
        try:
            pid = int(_wait_line(lines, r"started recorder \(pid (\d+)\)").group(1))
            rec_log = run / "logs" / "recorder.log"
            _wait_for_writes(run / "bag", lambda: rec_log.read_text(errors="replace") if rec_log.exists() else "")
            _wait_on_disk(run / "bag", _ON_DISK)
            time.sleep(random.uniform(0.0, 1.5))  # a random moment
            on_disk = [(t, ty, ns, bytes(raw)) for t, ty, ns, raw in read_unfinished(run / "bag")]
            os.kill(pid, signal.SIGKILL)
            proc.wait(timeout=60)
            text = "".join(lines)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        sent = {_stamp(m): m for m in log.messages()}
    finally:
        probe.close()
    assert "recovered" in text, text[-2000:]
    recovered = [(t, ty, ns, bytes(raw)) for t, ty, ns, raw in read_messages(run / "bag", decode=False)]
    _check_kept(on_disk, recovered)
    _check_content({_stamp(m): m for *_x, m in read_messages(run / "bag", ["/heading_ref"])}, sent)


def test_record_all_reads_back_with_mcap_and_rosbags_hashes_and_qos_as_offered(mwcv_graph, tmp_path):
    g = mwcv_graph({"name": "rec_all", "nodes": [_ref(), _ref("heading_reference2", "veh2")]})
    g.wait_for("/veh2/heading_ref", timeout=20, type="mwcv_msgs/msg/HeadingReference")
    out = tmp_path / "all"
    env = dict(os.environ, ROS_DOMAIN_ID=str(g.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc, lines = _spawn(["record", "-a", "-x", "^/parameter_events$", "-o", str(out)], env)
    try:
        _wait_line(lines, "recording every topic")
        # each reference received by the recorder (its subscriptions match seconds late under
        # load), then 60 more of each at the probe: counts, not a fixed 3 s window
        for t in ("/heading_ref", "/veh2/heading_ref"):
            _wait_line(lines, rf"\]: {t}: first message received", timeout=90.0)
        for t in ("/heading_ref", "/veh2/heading_ref"):
            log = g.topic(t, type="mwcv_msgs/msg/HeadingReference")
            n0 = log.count
            g.wait_for(t, lambda _m, _log=log, _n0=n0: _log.count >= _n0 + 60, timeout=60.0,
                       type="mwcv_msgs/msg/HeadingReference", description="60 more messages")
        node = g.probe.node
        graph_topics = {n: t for n, t in node.get_topic_names_and_types()
                        if node.get_publishers_info_by_topic(n) and not any(p.startswith("_") for p in n.split("/"))}
        offered = {n: [i for i in node.get_publishers_info_by_topic(n)] for n in graph_topics}
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        time.sleep(0.2)
        text = "".join(lines)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    problems = check_exit_codes({"record": [proc.returncode]}, {"record": "# start 1\n" + text})  # after SIGINT
    assert not problems, (problems, text[-2000:])
    want = set(graph_topics) - {"/parameter_events"}
    assert {"/heading_ref", "/veh2/heading_ref", "/rosout"} <= want
    # rosbags
    from rosbags.highlevel import AnyReader
    with AnyReader([out], default_typestore=typestore()) as r:
        conns = {c.topic: c for c in r.connections}
        assert set(conns) == want, (set(conns) ^ want)
        counts = {c.topic: c.msgcount for c in r.connections}
        for name, c in conns.items():
            assert c.msgtype == graph_topics[name][0]
            pubs = [i for i in offered[name] if i.node_name != "recorder"]
            hashes = {str(i.topic_type_hash) for i in pubs}
            assert c.digest in hashes, (name, c.digest, hashes)
            rec = c.ext.offered_qos_profiles
            # as offered: each recorded profile is one a publisher offers; the same list where the
            # publishers are fixed (/rosout gains one per node that starts after the recorder did)
            rec_q = sorted((q.reliability.name, q.durability.name) for q in rec)
            pub_q = sorted((i.qos_profile.reliability.name, i.qos_profile.durability.name) for i in pubs)
            if name == "/rosout":
                assert rec_q and set(rec_q) <= set(pub_q), (name, rec_q, pub_q)
            else:
                assert rec_q == pub_q, name
        for c, _t, raw in r.messages():
            r.deserialize(raw, c.msgtype)  # every message decodes
    assert counts["/heading_ref"] > 50 and counts["/veh2/heading_ref"] > 50
    # the mcap library (and mcap-ros2-support's own decoder), file by file
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    seen: dict[str, int] = {}
    for f in sorted(out.glob("*.mcap")):
        with open(f, "rb") as fh:
            for _s, ch, _m, dec in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                seen[ch.topic] = seen.get(ch.topic, 0) + 1
                if ch.topic.endswith("heading_ref"):
                    assert math.isfinite(dec.heading_rad)
    assert seen == {k: v for k, v in counts.items() if v}


def _passes(bag: Path) -> list[dict[int, tuple]]:
    out: list[dict] = []
    prev = None
    for _t, _ty, _ns, m in read_messages(bag, ["/odometry/filtered"]):
        s = _stamp(m)
        if prev is None or s < prev - 1_000_000_000:
            out.append({})
        p = m.pose.pose.position
        out[-1][s] = (p.x, p.y, p.z)
        prev = s
    return out


def test_replay_loop_through_the_fusion_gives_three_equal_passes(mwcv_graph, tmp_path):
    from mwcv_bringup.launch.replay import build_replay_graph
    from mwcv_localization.core.params import load_params
    from mwcv_localization.offline import fuse_bag
    bag = tmp_path / "short"
    copy_bag(COMMA, bag, duration_s=6.0)
    offline = tmp_path / "offline"
    fuse_bag(bag, offline, load_params(COMMA_PARAMS), progress=False)
    ref = _passes(offline)[0]
    # played at 2x (issue 18, itest13; was 1x): its length is bag time (three passes of 6 s), and
    # build_replay_graph scales the fusion's latency window with the rate (the same 0.1 s of wall
    # time as at 1x; fusion_replay plays at 2x too). A B A B B at load 8-11: 1x
    # 10.9, 9.5 CPU s, 48.7, 40.6 s; 2x 9.7, 8.9, 8.3 CPU s, 38.7, 35.8, 32.8 s (docs/testing.md
    # "(issue 18, itest13)")
    g_spec = build_replay_graph(bag, rate=2.0, loop=True, fusion_params=[COMMA_PARAMS])
    nodes = [{"name": n.name, "node": n.node, "parameters": n.parameters,
              "params_files": [str(f) for f in n.params_files], "required": n.required} for n in g_spec.nodes]
    g = mwcv_graph({"name": "loop", "nodes": nodes}, record=["/odometry/filtered", "/localization/status"])
    # the 4th pass starting means the 3rd one is complete (its tail flushed at the reset)
    st = g.wait_for("/localization/status", lambda m: "resets on time jump: 3" in m.message, timeout=90)
    assert st is not None
    g.stop()
    passes = _passes(g.run_dir / "bag")[:3]
    assert len(passes) == 3
    for k, p in enumerate(passes):
        common = set(p) & set(ref)
        # pass 1 from its first recorded output: under load the recorder matches /odometry/filtered
        # seconds after the fusion starts publishing (RELIABLE: everything from the match on)
        want = [s for s in ref if k > 0 or s >= min(p)]
        assert len(common) >= 0.9 * len(want), f"pass {k + 1}: {len(common)} of {len(want)} offline outputs"
        d = max(math.dist(p[s], ref[s]) for s in common)
        assert d < 0.05, f"pass {k + 1} differs from the offline fuse by {d:.3f} m"
    for k in (1, 2):
        common = set(passes[k]) & set(passes[0])
        assert max(math.dist(passes[k][s], passes[0][s]) for s in common) < 0.05


def _run_bag(tmp_path: Path) -> Path:
    """A run bag like `mwcv up` with `record: all` leaves: the fusion inputs, a recorded /clock
    1000 s ahead of the bag time and recorded fusion outputs marked by an impossible position."""
    src = tmp_path / "src"
    copy_bag(COMMA, src, duration_s=4.0, topics=["/imu/data", "/gps/fix", "/gps/vel"])
    from mwcv_msgs_py import codec
    out = tmp_path / "run_bag"
    from mwcv_msgs_py.bag import _open_reader
    r = _open_reader(src)
    with BagWriter(out) as w:
        for c in r.connections:
            w.add_topic(c.topic, c.msgtype)
        w.add_topic(C.CLOCK.name, C.CLOCK.type)
        w.add_topic(C.ODOM_FILTERED.name, C.ODOM_FILTERED.type)
        last_clock = 0
        for c, t, raw in r.messages():
            w.write_raw(c.topic, t, raw)
            if t - last_clock >= 50_000_000:
                last_clock = t
                w.write(C.CLOCK.name, t, codec.clock_msg(codec.bag_types, t + 1000 * 10**9))
                odom = codec.odometry_msg(codec.bag_types, t, "map", "recorded", (12345.0, 0.0, 0.0),
                                          (0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
                w.write(C.ODOM_FILTERED.name, t, odom)
    r.close()
    return out


@pytest.mark.parametrize("ask_outputs", [False, True])
def test_replaying_a_run_bag_with_clock_gives_one_clock_and_outputs_only_when_asked(mwcv_graph, tmp_path,
                                                                                 ask_outputs):
    from mwcv_bringup.launch.replay import FUSION_INPUTS, build_replay_graph
    bag = _run_bag(tmp_path)
    info = bag_info(bag)
    topics = ([*FUSION_INPUTS, "/odometry/filtered"] if ask_outputs else None)
    g_spec = build_replay_graph(bag, rate=1.0, clock=20.0, topics=topics, fusion_params=[COMMA_PARAMS])
    nodes = [{"name": n.name, "node": n.node, "parameters": n.parameters, "clock_source": n.clock_source,
              "params_files": [str(f) for f in n.params_files], "required": n.required} for n in g_spec.nodes]
    g = mwcv_graph({"name": "clock", "use_sim_time": True, "nodes": nodes})
    clock, odom = g.topic("/clock"), g.topic("/odometry/filtered")
    t0 = time.monotonic()
    while g.alive("player") and time.monotonic() - t0 < 60:
        time.sleep(0.2)
    n_pubs = len(g.probe.node.get_publishers_info_by_topic("/clock"))
    g.stop()
    ticks = [m.clock.sec * 10**9 + m.clock.nanosec for m in clock.messages()]
    assert len(ticks) > 20
    # one clock: the player's, in bag time (the recorded one is 1000 s ahead), never going back
    assert all(info["start_ns"] <= t <= info["end_ns"] + 10**9 for t in ticks), (min(ticks), max(ticks))
    assert all(b >= a for a, b in zip(ticks, ticks[1:]))
    assert n_pubs <= 1
    recorded = [m for m in odom.messages() if m.child_frame_id == "recorded"]
    assert (len(recorded) > 0) == ask_outputs, len(recorded)


def test_replay_cli_loop_clock_start_offset_remap_and_a_quiet_progress(tmp_path):
    """`mwcv replay` options end to end (issue 22): --loop, --clock HZ, --start-offset,
    --playback-duration, --remap, --topics; not a terminal: no progress line."""
    from mwcv_bringup.nodes.probe import Probe
    from mwcv_bringup.testing import next_domain_id
    bag = tmp_path / "b"
    copy_bag(COMMA, bag, duration_s=6.0, topics=["/imu/data", "/gps/fix"])
    info = bag_info(bag)
    t0 = info["start_ns"]
    domain = next_domain_id()
    probe = Probe(domain)
    try:
        imu2, imu, clock = (probe.watch("/imu2", "sensor_msgs/msg/Imu"), probe.watch("/imu/data"),
                            probe.watch("/clock"))
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        proc, lines = _spawn(["replay", str(bag), "--no-fusion", "--domain", str(domain), "--loop",
                              "--start-offset", "1.5", "--playback-duration", "1.0", "--topics", "/imu/data",
                              "--remap", "/imu/data:=/imu2", "--run-dir", str(tmp_path / "run"),
                              "--clock", "25"], env)
        try:
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                st = [_stamp(m) for m in imu2.messages()]
                if sum(b < a for a, b in zip(st, st[1:])) >= 2:  # two loops seen
                    break
                time.sleep(0.2)
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
            time.sleep(0.2)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        st = [_stamp(m) for m in imu2.messages()]
        assert sum(b < a for a, b in zip(st, st[1:])) >= 2, "no loop seen"
        assert min(st) >= t0 + 1.5e9 and max(st) <= t0 + 2.5e9 + 1, ((min(st) - t0) / 1e9, (max(st) - t0) / 1e9)
        assert imu.count == 0  # remapped away
        ticks = [m.clock.sec * 10**9 + m.clock.nanosec for m in clock.messages()]
        assert len(ticks) > 10 and min(ticks) >= t0 + 1.5e9 - 1 and max(ticks) <= t0 + 2.5e9 + 1
        text = "".join(lines)
        assert proc.returncode == 0, text[-2000:]
        assert "[RUNNING]" not in text and "Bag Time" not in text  # quiet when not a terminal
    finally:
        probe.close()


def test_replay_start_paused_resumes_and_changes_rate_from_the_control_channel(tmp_path):
    """--start-paused: nothing is played until 'toggle' (the word the keyboard's space sends);
    'faster' raises the rate by 10 %; the progress file shows the state in bag time."""
    import json
    from mwcv_bringup.nodes.probe import Probe
    from mwcv_bringup.testing import next_domain_id
    bag = tmp_path / "b"
    copy_bag(COMMA, bag, duration_s=4.0, topics=["/imu/data"])
    domain = next_domain_id()
    probe = Probe(domain)
    run = tmp_path / "run"
    try:
        imu = probe.watch("/imu/data")
        env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        proc, lines = _spawn(["replay", str(bag), "--no-fusion", "--domain", str(domain), "--start-paused",
                              "--delay", "0", "--run-dir", str(run)], env)
        try:
            prog = run / "player_progress.json"
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not prog.exists():
                time.sleep(0.1)
            time.sleep(2.0)
            state = json.loads(prog.read_text())
            assert state["paused"] and state["published"] == 0 and imu.count == 0, state
            with open(run / "player_control", "a") as f:
                f.write("faster\ntoggle\n")
            while time.monotonic() < deadline and imu.count < 50:
                time.sleep(0.1)
            state = json.loads(prog.read_text())
            assert not state["paused"] and state["rate"] == pytest.approx(1.1) and imu.count >= 50, state
            assert state["start_ns"] <= state["bag_time_ns"] <= state["end_ns"]
            # the schedule's anchors (mwcv_bringup.nodes.player): the pass's start, then the
            # resume at the bag time the pause held (the first message's) at the new rate
            from mwcv_bringup.nodes.player import parse_schedule
            anchors = parse_schedule((run / "logs" / "player.log").read_text())
            assert [(a[3], a[2]) for a in anchors] == [("start", 1.0), ("resume", pytest.approx(1.1))], anchors
            assert anchors[1][0] == anchors[0][0] == state["start_ns"] and anchors[1][1] > anchors[0][1], anchors
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    finally:
        probe.close()


def test_player_on_a_terminal_shows_bag_time_and_takes_the_keyboard(tmp_path):
    """On a terminal (a pty here) the player prints rosbag2's progress line in bag time and
    space resumes a --start-paused playback; it then plays to the end and exits 0."""
    import pty
    import select
    from mwcv_bringup.testing import next_domain_id
    bag = tmp_path / "b"
    copy_bag(COMMA, bag, duration_s=1.5, topics=["/imu/data"])
    t0 = bag_info(bag)["start_ns"]
    master, slave = pty.openpty()
    env = dict(os.environ, ROS_DOMAIN_ID=str(next_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-m", "mwcv_bringup.cli", "node", "player", "--ros-args",
                             "-p", f"bag:={bag}", "-p", "start_paused:=true", "-p", "start_delay_s:=0.0"],
                            stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    out = b""

    def read_until(token: bytes, timeout: float) -> bool:
        nonlocal out
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if select.select([master], [], [], 0.1)[0]:
                try:
                    out += os.read(master, 4096)
                except OSError:
                    return token in out
            if token in out:
                return True
        return False

    try:
        assert read_until(b"[PAUSED ]", 60), out[-500:]
        assert b"Bag Time: %.6f" % (t0 * 1e-9) in out  # paused at the first message's bag time
        os.write(master, b" ")
        assert read_until(b"[RUNNING]", 20), out[-500:]
        proc.wait(timeout=30)
        read_until(b"end of bag", 2)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)
    assert proc.returncode == 0, out[-1000:]
    assert b"end of bag" in out
