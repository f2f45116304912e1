"""`mwcv record` finalises a clean bag on SIGINT and on SIGTERM."""
from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from mwcv_bringup.testing import check_exit_codes
from mwcv_msgs_py.bag import bag_info, read_messages

from .._graphs import bag_so_far

pytestmark = pytest.mark.integration

REF_GRAPH = {"name": "ref", "nodes": [
    {"name": "heading_reference", "node": "heading_reference", "ready_topic": "/heading_ref",
     "parameters": {"step_times_s": [0.0], "step_values_deg": [3.0], "rate_hz": 50.0}}]}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_record_finalises_the_bag_on_signal(mwcv_graph, tmp_path, sig):
    g = mwcv_graph(REF_GRAPH)
    seen = g.topic("/heading_ref")  # reliable, like the recorder: what the graph published
    out = tmp_path / "bag"
    env = dict(os.environ, ROS_DOMAIN_ID=str(g.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-m", "mwcv_bringup.cli", "record", "/heading_ref", "/wheel_cmd",
                             "--out", str(out)], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        # the recorder is up once it received its first message (its own log line), then a few
        # dozen more at the probe: counts, not a wall-clock wait. Decision (a diagnosed flake:
        # 1 of ~30 recorded once, 0 in 9 of 20 runs at load 12): the subscription that the
        # probe's graph shows (count_subscribers) matches the publisher seconds later under
        # load, so the signal could come before the recorder had received anything
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None and \
                not any("/heading_ref: first message received" in ln for ln in list(lines)):
            time.sleep(0.05)
        assert any("/heading_ref: first message received" in ln for ln in list(lines)), \
            "the recorder received no /heading_ref message in 90 s:\n" + "".join(lines)[-2000:]
        # then until the bag on disk holds 30 (its complete chunks, flushed every 0.5 s): what the
        # recorder wrote, not what the probe saw (the recorder's executor can lag the probe's by
        # more than a history's worth under load)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None and \
                len(bag_so_far(out).get("/heading_ref", [])) < 30:
            time.sleep(0.2)
        on_disk = len(bag_so_far(out).get("/heading_ref", []))
        assert on_disk >= 30, (on_disk, "on disk after 60 s:\n" + "".join(lines)[-2000:])
        proc.send_signal(sig)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        reader.join(timeout=10)
    text = "".join(lines)
    problems = check_exit_codes({"record": [proc.returncode]}, {"record": "# start 1\n" + text})
    assert not problems, (problems, text)
    assert "bag closed" in text
    info = bag_info(out)  # metadata.yaml written, every message readable
    assert info["topics"].get("/wheel_cmd", {"count": 0})["count"] == 0
    # what was recorded is what the graph published while recording, in order: intact, header
    # stamps strictly increasing, mostly seen by the test's own reliable subscription too, and of
    # what that saw in the recorded span at most a history overflow's worth (10) is missing
    # (counts and order, not a rate on the wall clock: the publisher's timer slows under load)
    recorded = [m for *_x, m in read_messages(out, ["/heading_ref"])]
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in recorded]
    # what the graph publishes (its configuration: 3 deg in map), intact
    assert all(m.heading_rad == pytest.approx(math.radians(3.0), abs=1e-12) and m.header.frame_id == "map"
               for m in recorded), {(m.heading_rad, m.header.frame_id) for m in recorded}
    probe = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in seen.messages()]
    # what was on disk before the signal is all in the finalised bag (a recorder that stops
    # writing after 15 never gets here; one that loses its last chunks at the signal fails here)
    assert len(stamps) >= on_disk, (len(stamps), on_disk, "recorded of those on disk before the signal")
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    # seen by the probe too; not all of them: the publisher keeps one sample (/heading_ref is
    # latched, KEEP_LAST 1), so a reliable subscriber whose executor is late by a 20 ms period
    # under load loses one, the probe as well as the recorder (seen at load 21: the probe had
    # missed some the recorder holds)
    unseen = set(stamps) - set(probe)
    assert len(unseen) <= 0.25 * len(stamps), (len(unseen), len(stamps), sorted(unseen)[:5])
    span = [s for s in probe if stamps[0] <= s <= stamps[-1]]
    assert len(span) - len(stamps) <= 10, (len(span), len(stamps))


def test_record_refuses_an_existing_bag(tmp_path):
    (tmp_path / "bag").mkdir()
    r = subprocess.run([sys.executable, "-m", "mwcv_bringup.cli", "record", "/heading_ref", "--out",
                        str(tmp_path / "bag")], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "exists" in r.stderr


def test_recorder_discovers_the_type_of_a_non_contract_topic(mwcv_graph):
    """A topic the contract does not know (here std_msgs/String from the test) appears only after
    the recorder started: the recorder takes its type from the graph, subscribes, and records
    what follows, in order, next to a contract topic."""
    from std_msgs.msg import String

    g = mwcv_graph(REF_GRAPH, record=["/heading_ref", "/test/chatter"])
    g.sleep(1.0, clock="wall")  # a few of the recorder's discovery periods (0.5 s) with no such topic
    g.publish("/test/chatter", String(data="hello"), wait_subscribers=0)  # the topic appears
    if not g.probe.wait_subscribers("/test/chatter", 1, 15.0):
        raise AssertionError("the recorder never subscribed to /test/chatter (type not discovered)")
    n = 20
    for k in range(n):
        g.publish("/test/chatter", String(data=f"msg {k}"))
        time.sleep(0.02)
    # the last ones on their way: until the recorder's reader acknowledged every one (the
    # probe's publisher is RELIABLE, depth 10, and so the recorder's adapted subscription), not
    # a fixed 1 s; what it has not taken from its reader when SIGINT comes is not recorded
    from rclpy.duration import Duration
    assert g.probe.publisher("/test/chatter").wait_for_all_acked(Duration(seconds=30)), \
        "the recorder did not acknowledge /test/chatter within 30 s"
    g.assert_exit_codes()
    got = [(ty, m.data) for topic, ty, _t, m in read_messages(g.run_dir / "bag", ["/test/chatter"])]
    assert got and {ty for ty, _ in got} == {"std_msgs/msg/String"}, got[:3]
    data = [d for _, d in got if d != "hello"]
    ks = [int(d.split()[1]) for d in data]
    assert ks == sorted(ks) and len(set(ks)) == len(ks) and len(ks) >= 0.75 * n, data  # in order; KEEP_LAST 10 may drop
    assert bag_info(g.run_dir / "bag")["topics"]["/heading_ref"]["count"] > 0
