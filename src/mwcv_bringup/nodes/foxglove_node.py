"""ROS node ``foxglove``: the graph, live, in Foxglove (``mwcv up ... --foxglove``).

A Foxglove WebSocket server (the Foxglove SDK's, ``foxglove.start_server``: the protocol, the
per-client queues and the binary framing are the SDK's) on ``address:port`` (127.0.0.1:8765 by
default: this machine only). The decisions are in :mod:`mwcv_bringup.nodes.foxglove_core`; this node:

* every ``discovery_period_s`` lists the graph's topics (all of them, not only the contract's)
  and advertises each as a channel with its full ``ros2msg`` schema, message encoding ``cdr``;
  a topic that left the graph is unadvertised;
* subscribes to a DDS topic (``raw=True``: the CDR bytes, never decoded) only while at least
  one client subscribes to its channel, with the publishers' QoS, and forwards every message
  unchanged, logged at the graph's time: under ``use_sim_time`` the sim time of the last
  ``/clock`` message (the server also broadcasts it every ``time_period_s``, Foxglove's "Time"
  capability), else the wall clock;
* lets clients publish ``/goal_pose`` and ``/heading_ref`` (CDR, the contract's type and latched
  QoS) and nothing else; a refused channel is answered with a status message to the clients;
* writes the bound port into ``port_file`` once the server listens (the orchestrator's readiness
  and the URL it prints).

Threads: the SDK calls the listener from its own threads; subscription changes are queued and
applied on the executor's thread by a ``request_period_s`` wall timer, so rclpy entities that the
executor waits on are only created and destroyed there. (A guard condition would wake it at once,
but the project's default EventsExecutor does not support guard conditions: "Guard conditions
not supported"; a 20 Hz timer that finds the queue empty costs a few us per tick.) Publishing from
the SDK's thread is safe in rclpy.

Decision (idle cost): under ``use_sim_time`` the bridge does not let rclpy's TimeSource follow
``/clock`` (100 Hz of sim time: a Python callback per message, the idle bridge's main cost); it
reads the graph's ``use_sim_time``, turns its own off, and subscribes ``/clock`` (raw, the stamp
read from the CDR bytes) only while it forwards at least one topic. The first subscription waits
for the first ``/clock`` message, so no frame is logged at time 0. Measured: see docs/foxglove.md
("A live view in Foxglove", ``mwcv bench --only graph.foxglove``).
"""
from __future__ import annotations

import os
import queue
import sys
import threading
import time
from pathlib import Path

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ClientChannel
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.node_util import Param, declare_all, run
from mwcv_msgs_py.qos import profile

from mwcv_bringup.nodes import foxglove_core as core
from mwcv_bringup.faults.plan import header_stamp_ns
from mwcv_bringup.nodes.probe import msg_class

PARAMS = [
    Param("address", core.DEFAULT_ADDRESS, "", "interface the server binds (127.0.0.1: this machine only)",
          read_only=True),
    Param("port", core.DEFAULT_PORT, "", "TCP port of the WebSocket server (0: any free port)", 0, 65535,
          read_only=True),
    Param("port_file", "", "", "write the bound port into this file once listening ('' = don't)", read_only=True),
    Param("discovery_period_s", 1.0, "s", "how often the graph's topics are listed (wall time)", 0.05, 60.0,
          read_only=True),
    Param("time_period_s", 0.1, "s", "how often the server time is sent to clients under use_sim_time (wall)",
          0.01, 10.0, read_only=True),
    Param("request_period_s", 0.05, "s", "how often client (un)subscriptions are applied (wall)", 0.001, 1.0,
          read_only=True),
    # 100 like the recorder: a 100 Hz topic survives a 1 s stall of this process on a loaded machine
    Param("queue_depth", 100, "", "history depth of the DDS subscriptions", 1, 10000, read_only=True),
    Param("message_backlog", 1024, "", "messages queued per client before the oldest is dropped", 16, 100000,
          read_only=True),
]


class _Listener(foxglove.websocket.ServerListener):
    """SDK callbacks (SDK threads) -> the node."""

    def __init__(self, bridge: "FoxgloveBridge") -> None:
        self.b = bridge

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.b.request(("subscribe", client.id, channel.id, channel.topic))

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.b.request(("unsubscribe", client.id, channel.id, channel.topic))

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        self.b.client_advertise(client.id, channel)

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        self.b.client_routes.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        pub = self.b.client_routes.get((client.id, client_channel_id))
        if pub is not None:
            pub.publish(data)  # CDR bytes as the client sent them (rclpy publishes bytes raw)


class FoxgloveBridge(Node):
    def __init__(self) -> None:
        super().__init__("foxglove")
        p = declare_all(self, PARAMS)
        self.p = p
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        if self.sim_time:  # the time comes from our own /clock subscription (decision above)
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, False)])
        self._sim_ns: int | None = None
        self._clock_sub = None
        self._time_timer = None
        self.ctx = foxglove.Context()
        self.channels: dict[str, foxglove.Channel] = {}  # topic -> channel
        self.types: dict[str, str] = {}  # topic -> type advertised
        self.channel_topic: dict[int, str] = {}  # channel id -> topic
        self.subs = core.Subscribers()
        self.dds: dict[str, object] = {}  # topic -> rclpy subscription (only while subscribed)
        self.client_routes: dict[tuple[int, int], object] = {}  # (client, client channel) -> publisher
        self._pubs: dict[str, object] = {}
        self._pub_lock = threading.Lock()
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._unknown: set[str] = set()
        caps = [Capability.ClientPublish] + ([Capability.Time] if self.sim_time else [])
        try:
            self.server = foxglove.start_server(
                name="mwcv", host=p["address"], port=int(p["port"]), capabilities=caps,
                server_listener=_Listener(self), supported_encodings=[core.MESSAGE_ENCODING],
                context=self.ctx, message_backlog_size=int(p["message_backlog"]))
        except Exception as exc:  # the SDK raises RuntimeError for a port in use, a bad address
            raise ValueError(f"foxglove: cannot listen on {p['address']}:{p['port']}: {exc}") from None
        self._wall = wall = Clock(clock_type=ClockType.STEADY_TIME)
        self._discover()
        self.create_timer(p["discovery_period_s"], self._discover, clock=wall)
        self.create_timer(p["request_period_s"], self._apply_requests, clock=wall)
        port = self.server.port
        if p["port_file"]:
            path = Path(p["port_file"])
            tmp = path.with_suffix(".tmp")
            tmp.write_text(f"{port}\n")
            os.replace(tmp, path)  # a reader never sees a half-written file
        self.get_logger().info(f"listening on {core.url(p['address'], port)} "
                               f"({len(self.channels)} topics advertised)")

    # ------------------------------------------------------------------ discovery
    def _discover(self) -> None:
        graph = {name: types for name, types in self.get_topic_names_and_types()}
        new, gone = core.topic_changes(self.types, graph)
        for name in gone:
            self._unadvertise(name)
        for name, type_name in new.items():
            try:
                text = core.schema_text(type_name)
            except KeyError as exc:
                if name not in self._unknown:
                    self._unknown.add(name)
                    self.get_logger().warning(f"{name} not advertised: {exc.args[0]}")
                continue
            ch = foxglove.Channel(name, message_encoding=core.MESSAGE_ENCODING, context=self.ctx,
                                  schema=foxglove.Schema(name=type_name, encoding=core.SCHEMA_ENCODING,
                                                         data=text.encode()))
            self.channels[name] = ch
            self.types[name] = type_name
            self.channel_topic[ch.id()] = name

    def _unadvertise(self, name: str) -> None:
        ch = self.channels.pop(name, None)
        self.types.pop(name, None)
        if ch is not None:
            self.channel_topic.pop(ch.id(), None)
            self.subs.drop_channel(ch.id())
            ch.close()
        self._drop_dds(name)

    # ------------------------------------------------------------------ client subscriptions
    def request(self, req: tuple) -> None:
        """From the SDK's threads: queue a (un)subscription for the executor's thread."""
        self._requests.put(req)

    def _apply_requests(self) -> None:
        if self.sim_time and self._sim_ns is None and not self._requests.empty():
            self._follow_clock(True)  # the first subscription waits for the graph's time
            return
        while True:
            try:
                op, client, chan, topic = self._requests.get_nowait()
            except queue.Empty:
                return
            if self.channel_topic.get(chan) != topic:
                continue  # a channel closed meanwhile
            if op == "subscribe" and self.subs.add(client, chan):
                self._subscribe_dds(topic)
            elif op == "unsubscribe" and self.subs.remove(client, chan):
                self._drop_dds(topic)

    def _subscribe_dds(self, topic: str) -> None:
        if topic in self.dds:
            return
        offered = [(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                    i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)
                   for i in self.get_publishers_info_by_topic(topic)]
        q = core.subscription_qos(offered, topic)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(self.p["queue_depth"]),
                         reliability=ReliabilityPolicy.RELIABLE if q.reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if q.transient_local
                         else DurabilityPolicy.VOLATILE)
        ch = self.channels[topic]

        def forward(raw: bytes, _ch=ch) -> None:
            _ch.log(raw, log_time=self._sim_ns if self.sim_time else time.time_ns())

        self.dds[topic] = self.create_subscription(msg_class(self.types[topic]), topic, forward, qos, raw=True)
        self._follow_clock(True)
        self.get_logger().debug(f"subscribed {topic}")

    def _drop_dds(self, topic: str) -> None:
        sub = self.dds.pop(topic, None)
        if sub is not None:
            self.destroy_subscription(sub)
            self.get_logger().debug(f"unsubscribed {topic}")
        if not self.dds:
            self._follow_clock(False)

    # ------------------------------------------------------------------ client publishing
    def client_advertise(self, client: int, channel: ClientChannel) -> None:
        why = core.check_client_channel(channel.topic, channel.encoding, channel.schema_name)
        if why is not None:
            self.get_logger().warning(f"client {client}: {why}")
            self.server.publish_status(why, foxglove.StatusLevel.Warning)
            return
        t = core.WRITABLE[channel.topic]
        with self._pub_lock:  # publishers are not waited on by the executor: created here
            pub = self._pubs.get(t.name)
            if pub is None:
                # kept for the bridge's life: a latched message stays deliverable to late joiners
                pub = self._pubs[t.name] = self.create_publisher(msg_class(t.type), t.name, profile(t))
        self.client_routes[(client, channel.id)] = pub
        self.get_logger().info(f"client {client} publishes {t.name}")

    # ------------------------------------------------------------------ time
    def _follow_clock(self, on: bool) -> None:
        """Under use_sim_time: /clock subscribed and the time broadcast, or neither (idle)."""
        if not self.sim_time or on == (self._clock_sub is not None):
            return
        if on:
            def on_clock(raw: bytes) -> None:
                # rosgraph_msgs/Clock starts with its Time, like a Header: the same CDR offset
                self._sim_ns = header_stamp_ns(raw)

            self._clock_sub = self.create_subscription(msg_class(C.CLOCK.type), C.CLOCK.name, on_clock,
                                                       profile(C.CLOCK), raw=True)
            self._time_timer = self.create_timer(self.p["time_period_s"], self._broadcast_time, clock=self._wall)
        else:
            self.destroy_subscription(self._clock_sub)
            self.destroy_timer(self._time_timer)
            self._clock_sub = self._time_timer = None

    def _broadcast_time(self) -> None:
        if self._sim_ns:
            self.server.broadcast_time(self._sim_ns)

    def close(self) -> None:
        try:
            self.server.stop()
        except Exception as exc:  # shutting down: report, go on
            print(f"foxglove: server stop: {exc}", file=sys.stderr, flush=True)


def main(args=None) -> int:
    return run(FoxgloveBridge, args)
