"""ROS node ``fault_injector``: the relay of :mod:`mwcv_bringup.faults.plan` (thin wrapper, no logic).

For every faulted contract topic ``T`` it subscribes ``/faults/in/T`` (the producer was
remapped there by ``mwcv up --faults`` / the test plugin) as serialized bytes and republishes
on ``T`` with the contract's QoS, after :meth:`TopicFaults.decide` for the message's header
stamp: passed as is (bytes, no decode), dropped, replaced by the last passed message (frozen),
decoded-corrupted-republished (NaN / spike), or held for a delay (released by a timer on the
node's clock, i.e. sim time under ``use_sim_time``). Parameter ``plan``: the relayed part of the
fault plan as JSON (:meth:`FaultPlan.relay_json`). It logs the first message each fault hits
and, at shutdown, per topic how many messages came in, passed, were dropped, frozen,
corrupted or delayed, and per fault kind on how many it was active and how many it hit
(``nan active 401, nan hit 83``).
"""
from __future__ import annotations

import collections
import heapq
import random

from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile
from rclpy.serialization import deserialize_message

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.node_util import Param, declare_all, run
from mwcv_msgs_py.qos import profile

from mwcv_bringup.faults.plan import FaultPlan, apply_corruption, header_stamp_ns, relay_name, with_stamp
from mwcv_bringup.nodes.probe import msg_class

PARAMS = [
    Param("plan", "{\"seed\": 0, \"faults\": []}", "", "relayed faults as JSON (written by mwcv up --faults)",
          read_only=True),
    Param("release_period_s", 0.005, "s", "how often delayed messages are checked for release (node clock)",
          0.0005, 1.0, read_only=True),
]


class FaultInjectorNode(Node):
    def __init__(self) -> None:
        super().__init__("fault_injector")
        p = declare_all(self, PARAMS)
        self.plan = FaultPlan.from_relay_json(p["plan"])
        # fault times are graph times: sim time (starts at 0) under use_sim_time, else seconds
        # since this node started (it is started first, with the graph)
        sim = self.get_parameter("use_sim_time").value
        self.t0_ns = 0 if sim else self.get_clock().now().nanoseconds
        self.rng = random.Random(self.plan.seed)
        self.stats: dict[str, collections.Counter] = {}
        self._held: list = []  # heap of (release_ns, seq, publisher, message)
        self._seq = 0
        self._announced: set[int] = set()
        for topic in self.plan.topics:
            t = C.BY_NAME[topic]
            cls = msg_class(t.type)
            out_qos = profile(t)
            # a deeper input queue than the contract's (sensor data: 5) so a busy relay does not
            # drop what the producer sent; same reliability/durability, so it always matches
            in_qos = QoSProfile(depth=max(out_qos.depth, 50), history=HistoryPolicy.KEEP_LAST,
                                reliability=out_qos.reliability, durability=out_qos.durability)
            pub = self.create_publisher(cls, t.rel, out_qos)
            tf = self.plan.for_topic(topic)
            self.stats[topic] = collections.Counter()
            state = {"last": None}
            self.create_subscription(
                cls, relay_name(topic),
                lambda raw, _tf=tf, _pub=pub, _cls=cls, _st=state, _c=self.stats[topic]:
                    self._on_msg(raw, _tf, _pub, _cls, _st, _c),
                in_qos, raw=True)
            self.get_logger().info(f"relaying /{relay_name(topic)} -> {topic}: "
                                   + "; ".join(f.label() for f in tf.faults))
        if any(f.delay_ns for f in self.plan.topic_faults):
            self.create_timer(p["release_period_s"], self._release)

    def _on_msg(self, raw: bytes, tf, pub, cls, state: dict, counts) -> None:
        stamp = header_stamp_ns(raw)
        d = tf.decide(stamp - self.t0_ns, self.rng)
        counts["in"] += 1
        # per fault kind: messages it was active on and messages it acted on (the tests check the
        # configured probabilities on these, whatever a best-effort observer caught)
        for f in tf.faults:
            if f.active(stamp - self.t0_ns):
                counts[f"{f.kind} active"] += 1
                if f.index in d.faults:
                    counts[f"{f.kind} hit"] += 1
        if d.passthrough:
            state["last"] = raw
            pub.publish(raw)
            counts["passed"] += 1
            return
        for i in d.faults:
            if i not in self._announced:
                self._announced.add(i)
                f = next(f for f in tf.faults if f.index == i)
                self.get_logger().info(f"{f.label()}: first message hit (stamp {(stamp - self.t0_ns) * 1e-9:.3f} s)")
        if d.drop:
            counts["dropped"] += 1
            return
        if d.freeze:
            if state["last"] is None:  # nothing to repeat yet: a frozen sensor says nothing
                counts["dropped"] += 1
                return
            out = with_stamp(state["last"], stamp) if d.restamp else state["last"]
            counts["frozen"] += 1
        elif d.corrupt:
            msg = apply_corruption(deserialize_message(raw, cls), d.corrupt)
            out = msg
            counts["corrupted"] += 1
            state["last"] = raw  # a frozen sensor repeats a good value
        else:
            out = raw
            state["last"] = raw
        if d.delay_ns:
            counts["delayed"] += 1
            self._seq += 1
            heapq.heappush(self._held, (self.get_clock().now().nanoseconds + d.delay_ns, self._seq, pub, out))
            return
        pub.publish(out)

    def _release(self) -> None:
        if not self._held:
            return
        now = self.get_clock().now().nanoseconds
        while self._held and self._held[0][0] <= now:
            _, _, pub, out = heapq.heappop(self._held)
            pub.publish(out)

    def close(self) -> None:
        # plain stdout (like the recorder): at shutdown the context, hence /rosout, is gone
        for topic, c in self.stats.items():
            print(f"fault_injector: {topic}: " + ", ".join(f"{k} {v}" for k, v in sorted(c.items())), flush=True)


def main(args=None) -> int:
    return run(FaultInjectorNode, args)
