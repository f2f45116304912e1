"""The probe's lazy logs (mwcv_bringup/nodes/probe.py ``TopicLog``, the test plugin's default since
issue 18 suite13): a message is kept as its CDR and decoded when first read, once; what is read
is what a decoding subscription gives; what is never read (dropped off a deep log's end, or a
test that reads receive times only) is never decoded."""
from __future__ import annotations

import time

import pytest

pytest.importorskip("rclpy")

from mwcv_bringup.nodes.probe import Probe, TopicLog, msg_class  # noqa: E402
from mwcv_bringup.testing import next_domain_id  # noqa: E402

ODOM = "nav_msgs/msg/Odometry"


def _odom(k: int):
    from nav_msgs.msg import Odometry
    m = Odometry()
    m.header.stamp.sec, m.header.stamp.nanosec = divmod(k * 10_000_000, 1_000_000_000)
    m.header.frame_id, m.child_frame_id = "odom", "base_link"
    m.pose.pose.position.x, m.pose.pose.orientation.z = 0.1 * k, 0.01 * k
    m.pose.covariance[7] = float(k)
    m.twist.twist.angular.z = -0.5 * k
    return m


@pytest.fixture
def decodes(monkeypatch):
    """Counts rclpy's deserialisations (what a lazy log's read costs)."""
    import rclpy.serialization as ser
    calls = []
    real = ser.deserialize_message

    def counting(raw, cls):
        calls.append(cls)
        return real(raw, cls)
    monkeypatch.setattr(ser, "deserialize_message", counting)
    return calls


def _lazy_log(n: int, keep: int = 100) -> tuple[TopicLog, list]:
    from rclpy.serialization import serialize_message
    log = TopicLog("/o", ODOM, keep, lazy_type=msg_class(ODOM))
    sent = [_odom(k) for k in range(n)]
    for k, m in enumerate(sent):
        log.add_raw(1.0 + 0.01 * k, serialize_message(m))
    return log, sent


def test_a_lazy_log_decodes_what_is_read_once_and_gives_the_messages_sent(decodes):
    log, sent = _lazy_log(10, keep=4)
    assert log.count == 10 and decodes == []  # nothing decoded on arrival
    assert log.times() == pytest.approx([1.06, 1.07, 1.08, 1.09]) and decodes == []
    got = log.messages()
    assert got == sent[-4:] and len(decodes) == 4  # the six dropped off the end: never decoded
    again = log.stamped()
    assert all(a is b for a, (_t, b) in zip(got, again)) and len(decodes) == 4  # once per message
    assert log.latest() is got[-1] and log.items[-1][1] is got[-1] and list(log.items)[0][1] is got[0]
    assert [m for _t, m in log.items[1:3]] == sent[-3:-1] and len(log.items) == 4 and log.items
    assert len(decodes) == 4


def test_since_hands_out_undecoded_items_so_a_wait_decodes_only_up_to_its_match(decodes):
    log, sent = _lazy_log(10)
    total, new = log.since(6)  # the 7th to the 10th
    assert total == 10 and len(new) == 4 and decodes == []
    assert log.value(new[0]) == sent[6] and len(decodes) == 1
    assert log.since(10) == (10, [])
    total, new = log.since(0)
    assert [log.value(c) for c in new] == sent and len(decodes) == 10  # the 7th was decoded already


def test_a_lazy_watch_receives_the_same_messages_as_a_decoding_one():
    """Two probes in one domain, the same published Odometry stream, one watching eagerly and one
    lazily (RELIABLE both ways, so neither loses any): equal messages, field by field."""
    from nav_msgs.msg import Odometry
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    qos = QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
    dom = next_domain_id()
    pub_probe, eager_probe, lazy_probe = Probe(dom, name="pub"), Probe(dom, name="eager"), Probe(dom, name="lazy")
    try:
        eager = eager_probe.watch("/lz", ODOM, qos=qos)
        lazy = lazy_probe.watch("/lz", ODOM, qos=qos, lazy=True)
        assert eager.lazy_type is None and lazy.lazy_type is Odometry
        pub = pub_probe.node.create_publisher(Odometry, "/lz", qos)
        t_end = time.monotonic() + 30.0
        while pub.get_subscription_count() < 2 and time.monotonic() < t_end:
            time.sleep(0.02)
        sent = [_odom(k) for k in range(30)]
        for m in sent:
            pub.publish(m)
        while (eager.count < 30 or lazy.count < 30) and time.monotonic() < t_end:
            time.sleep(0.02)
        assert eager.messages() == sent and lazy.messages() == sent
        assert [type(m) for m in lazy.messages()] == [Odometry] * 30
    finally:
        for p in (pub_probe, eager_probe, lazy_probe):
            p.close()
