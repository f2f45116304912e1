"""The probe's polled logs (mwcv_bringup/nodes/probe.py ``watch(polled=True)``, issue 18 aim 4):
no callback per message, what the subscription holds taken when the log is read, the QoS depth
bounding what it holds; and the upgrade of a polled log to a callback one keeps what it held."""
from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from mwcv_bringup.nodes.probe import Probe  # noqa: E402
from mwcv_bringup.testing import next_domain_id  # noqa: E402


def _wait(pred, timeout_s=10.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_a_polled_log_takes_on_read_and_keeps_its_depth():
    from std_msgs.msg import String

    probe = Probe(next_domain_id(), name="polled_probe")
    try:
        last = probe.watch("/p_last", "std_msgs/msg/String", keep=1, lazy=True, polled=True)
        deep = probe.watch("/p_deep", "std_msgs/msg/String", keep=100, polled=True)
        for t in ("/p_last", "/p_deep"):
            probe.publisher(t, "std_msgs/msg/String")
            assert probe.wait_subscribers(t, 1)
        for k in range(5):
            probe.publish("/p_last", String(data=f"l{k}"))
            probe.publish("/p_deep", String(data=f"d{k}"))
        time.sleep(0.5)  # delivered by now (one process), and no callback has run
        assert last.count == 0 and not last.items and deep.count == 0 and not deep.items
        assert _wait(lambda: [m.data for m in deep.messages()] == [f"d{k}" for k in range(5)])
        assert deep.count == 5
        assert last.latest().data == "l4"  # depth 1: only the newest was held
        assert last.count == 1
        # a decoding watch of the same topic (the test plugin's) upgrades it to a callback log:
        # what the polled one held is kept, and new messages come without a read
        probe.publish("/p_last", String(data="l5"))
        time.sleep(0.3)
        full = probe.watch("/p_last", "std_msgs/msg/String")
        assert full.poll is None and full.latest().data == "l5"
        assert full.count == 2
        probe.wait_subscribers("/p_last", 1)
        probe.publish("/p_last", String(data="l6"))
        assert _wait(lambda: full.count == 3 and full.items[-1][1].data == "l6")
    finally:
        probe.close()
