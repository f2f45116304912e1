"""The recorder's look at the graph (nodes/recorder.py ``_discover``, graph13): the publishers'
QoS is asked only for a topic whose publisher count changed since the last look (and for every
topic every FULL_DISCOVERY_EVERY looks); a new publisher that needs a weaker profile still
adapts the subscription at the next look. Built in this process on a leased domain."""
from __future__ import annotations

import time

import pytest

from mwcv_bringup.testing import next_domain_id

TOPIC = "/disc_test/x"


@pytest.fixture()
def graph(tmp_path):
    import rclpy
    from rclpy.node import Node

    from mwcv_bringup.nodes import recorder as R

    rclpy.init(args=["x"], domain_id=next_domain_id())
    pubs = Node("disc_pubs")
    rec = R.RecorderNode([TOPIC], str(tmp_path / "bag"))
    yield R, rec, pubs
    rec.close()
    rec.destroy_node()
    pubs.destroy_node()
    rclpy.shutdown()


def _until(cond, timeout_s=10.0):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_the_qos_is_asked_when_the_publishers_change_and_a_weaker_one_adapts(graph):
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    R, rec, pubs = graph
    asked = []
    offered = rec._offered
    rec._offered = lambda name: (asked.append(name), offered(name))[1]
    pubs.create_publisher(String, TOPIC, QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE))
    assert _until(lambda: rec.count_publishers(TOPIC) == 1)
    rec._discover()
    assert TOPIC in rec._subs and rec._subs[TOPIC][1].reliability == ReliabilityPolicy.RELIABLE
    assert _until(lambda: (rec._discover(), TOPIC in rec._registered)[1])  # (registered at a look)
    asked.clear()
    rec._looks = 0
    for _ in range(R.FULL_DISCOVERY_EVERY - 1):  # nothing changed: the QoS is not asked
        rec._discover()
    assert TOPIC not in asked
    rec._discover()  # every FULL_DISCOVERY_EVERY looks: asked anyway
    assert asked.count(TOPIC) == 1
    # a best-effort publisher joins: the count changes, the next look asks and adapts
    pubs.create_publisher(String, TOPIC, QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT))
    assert _until(lambda: rec.count_publishers(TOPIC) == 2)
    asked.clear()
    rec._discover()
    assert asked == [TOPIC]
    assert rec._subs[TOPIC][1].reliability == ReliabilityPolicy.BEST_EFFORT
