"""ROS node + verb: record topics into a rosbag2 bag (MCAP storage), like ``ros2 bag record``.

``mwcv record [TOPIC...] [-a] [-e REGEX] [--exclude REGEX] [-o BAG]`` (or the ``recorder`` node in
a graph: parameters ``topics``, ``all``, ``regex``, ``exclude``, ``output``, ...).

* What is recorded: the listed topics, plus with ``all`` every topic discovered on the graph
  (``topics: [all]`` means the same), plus those matching ``regex``; ``exclude`` (a regex) takes
  topics out. Hidden topics (a name part starting with ``_``) are left out, as ``ros2 bag record``
  does without ``--include-hidden-topics``. The graph is looked at every ``discovery_period_s``,
  so topics that appear later (a namespaced vehicle, a fault relay) are recorded from then on.
* QoS: like rosbag2's adaptive QoS, the subscription is RELIABLE only when every publisher
  offers RELIABLE, TRANSIENT_LOCAL only when every publisher offers it (so a best-effort
  publisher is never missed and latched topics get their last message), re-created when a new
  publisher needs a weaker profile. Contract topics are subscribed before any publisher appears
  (with the contract's profile, weakened the same way when a publisher needs it) so a run bag
  has the first messages. The metadata records the publishers' offered profiles (queried when
  the topic's first message or publisher is seen), not the subscription's.
* Messages are written as received (serialized CDR, no decode/encode), stamped with the node
  clock at reception (sim time under ``use_sim_time``), as rosbag2 does. Decision (issue 18,
  ``take_period_s``): they are taken from the subscriptions' queues every ``take_period_s``
  (steady clock, default 20 ms: 10 messages of a 100 Hz topic at 5x, the queue holds 100), all
  that is queued at once, instead of one executor callback each: the subscriptions belong to a
  hidden helper node (``_<name>_take``, :func:`mwcv_msgs_py.node_util.take_node`) that no
  executor spins. The recorder takes every message of the graph (~800 per sim second in the
  mission); 3 x 300 Hz Odometry cost it 100-119 us of CPU per message with callbacks, 71-72 us
  taken (the 50 Hz take over ~30 subscriptions itself 0.014 cores; A B A B at load 8-9). The
  reception stamp is the node clock at the take (within ``take_period_s`` of the arrival; the
  messages of one take in arrival order per topic); ``take_period_s: 0`` goes back to one
  callback per message. The first message of each topic is logged (``<topic>: first message received``): the evidence that a subscription
  has matched, which tests and users wait for (a new subscription matches seconds late under load).
* Crash safety (issue 20): :class:`~mwcv_msgs_py.bag.BagWriter` writes a chunk at least every
  ``flush_period_s`` (a steady-clock timer here flushes when messages stop), so a SIGKILLed
  recorder leaves everything but the last < ``flush_period_s`` on disk; ``mwcv bag recover``
  makes such a bag whole. On SIGINT/SIGTERM the bag is finalised before the process exits.
* Splitting: ``max_bag_duration_s`` / ``max_bag_size_bytes`` start a new ``<bag>_<i>.mcap``.
* Readiness (issue 18, a flake: a bag that missed the first 2 s of a test's step): the recorder
  is "up" once it has the first message of each topic of ``ready_topics`` (the orchestrator
  gives it the ready topics of the graph's other nodes that it records,
  :func:`mwcv_bringup.launch.orchestrator.recorder_readiness`): from then on it publishes
  ``~/_ready`` (:data:`READY_TYPE`, every ``READY_PERIOD_S``, naming those topics), the
  recorder's ``ready_topic``; a hidden name, so that no recorder (``-a``) records it and a
  standalone ``mwcv record`` adds no visible topic to the graph. A received message, not a
  matched count, is the evidence: a RELIABLE writer sends only to readers *it* has matched,
  which can be later than the reader's own count says. What the graph published before that
  is not in the bag (docs/orchestration.md).
"""
from __future__ import annotations

import argparse
import re
import sys
import threading
import time
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagWriter
from mwcv_msgs_py.node_util import Param, declare_all, never_called, run, take_all, take_node
from mwcv_msgs_py.units import NS_PER_S

from mwcv_bringup.nodes.probe import msg_class

PARAMS = [
    Param("topics", [""], "", "topics to record (absolute names); ['all'] = every topic on the graph", read_only=True),
    Param("all", False, "", "record every topic discovered on the graph (ros2 bag record -a)", read_only=True),
    Param("regex", "", "", "also record every discovered topic matching this regex (ros2 bag record -e)", read_only=True),
    Param("exclude", "", "", "never record topics matching this regex (ros2 bag record --exclude)", read_only=True),
    Param("output", "", "", "bag directory to create (must not exist)", read_only=True),
    Param("discovery_period_s", 0.5, "s", "how often the graph is looked at for new topics and publishers",
          0.05, 60.0, read_only=True),
    Param("flush_period_s", 0.5, "s", "longest time a received message stays in memory (crash safety)",
          0.0, 10.0, read_only=True),
    Param("max_bag_duration_s", 0.0, "s", "split into a new storage file after this much time (0: never)",
          0.0, 1e9, read_only=True),
    Param("max_bag_size_bytes", 0, "B", "split into a new storage file at this size (0: never)", 0, 2**62,
          read_only=True),
    Param("ready_topics", [""], "", "recorded topics whose first message must be in the bag before ~/_ready is "
          "published (the orchestrator sets the graph's ready topics)", read_only=True),
    Param("take_period_s", 0.02, "s", "take every queued message this often (steady clock; 0: one executor "
          "callback per message)", 0.0, 1.0, read_only=True),
]

#: The recorder's readiness topic (``~/<READY_NAME>``, hidden): its name, its type, how often it
#: is published once ready, and how often readiness is checked before (steady clock; a check is
#: a few dict look-ups).
READY_NAME = "_ready"
READY_TYPE = "std_msgs/msg/String"
READY_PERIOD_S = 0.2
READY_CHECK_S = 0.05

_DEPTH = 100  # subscription queue: 1 s of a 100 Hz topic while the executor is busy
#: every this many looks at the graph the publishers' QoS of every topic is asked again, not only
#: of those whose publisher count changed (_discover: 5 s at the default 0.5 s period)
FULL_DISCOVERY_EVERY = 10


def hidden(name: str) -> bool:
    """rosbag2's rule: a topic with a name part starting with '_' is hidden."""
    return any(part.startswith("_") for part in name.split("/"))


def selects(name: str, topics: list[str], record_all: bool, regex: "re.Pattern | None",
            exclude: "re.Pattern | None") -> bool:
    """Whether a recorder with this selection records topic ``name`` (exclude first; listed
    topics even when hidden; then every visible topic under ``all``, or those ``regex`` finds)."""
    if exclude is not None and exclude.search(name):
        return False
    if name in topics:
        return True
    if hidden(name):
        return False
    return record_all or (regex is not None and regex.search(name) is not None)


def selection(topics: list[str], record_all: bool, regex: str, exclude: str) -> tuple:
    """A recorder's selection from its parameters, as :func:`selects` takes it: (the listed topics,
    each with its leading ``/``; whether it records every visible topic; the compiled ``regex``
    and ``exclude`` or None). ``all`` among the topics means ``record_all``, and nothing selected
    means everything (``ros2 bag record`` with nothing selected refuses; a graph's
    ``record: []`` never starts a recorder). ValueError on a bad regex."""
    record_all = bool(record_all) or "all" in topics
    topics = [t if t.startswith("/") else "/" + t for t in topics if t and t != "all"]
    record_all = record_all or not (topics or regex)
    try:
        return (topics, record_all, re.compile(regex) if regex else None,
                re.compile(exclude) if exclude else None)
    except re.error as exc:
        raise ValueError(f"recorder: bad regex: {exc}") from None


def records(params: dict, name: str) -> bool:
    """Whether a recorder given these node ``parameters`` (``topics``, ``all``, ``regex``,
    ``exclude``; the defaults of :data:`PARAMS` otherwise) records ``name``: the rule of
    :class:`RecorderNode`, for a launcher that knows the parameters but not the node."""
    return selects(name, *selection(params.get("topics") or [], params.get("all", False),
                                    params.get("regex") or "", params.get("exclude") or ""))


def adapted_qos(offered: list[QoSProfile], default: QoSProfile | None = None) -> QoSProfile:
    """rosbag2's adaptive subscription QoS for these publishers' offered profiles.

    RELIABLE only when every publisher is RELIABLE, TRANSIENT_LOCAL only when every one is;
    with no publisher, ``default`` (else RELIABLE VOLATILE).
    """
    if not offered:
        return default or QoSProfile(depth=_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                                     durability=DurabilityPolicy.VOLATILE)
    rel = (ReliabilityPolicy.RELIABLE if all(q.reliability == ReliabilityPolicy.RELIABLE for q in offered)
           else ReliabilityPolicy.BEST_EFFORT)
    dur = (DurabilityPolicy.TRANSIENT_LOCAL
           if all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offered)
           else DurabilityPolicy.VOLATILE)
    return QoSProfile(depth=_DEPTH, history=HistoryPolicy.KEEP_LAST, reliability=rel, durability=dur)


def _weaker(sub: QoSProfile, need: QoSProfile) -> bool:
    """True when a subscription ``sub`` would not match publishers that ``need`` adapts to."""
    return ((sub.reliability == ReliabilityPolicy.RELIABLE and need.reliability != ReliabilityPolicy.RELIABLE)
            or (sub.durability == DurabilityPolicy.TRANSIENT_LOCAL
                and need.durability != DurabilityPolicy.TRANSIENT_LOCAL))


def _contract_qos(name: str) -> QoSProfile:
    t = C.BY_NAME[name]
    if t.qos in (C.QosClass.SENSOR, C.QosClass.CLOCK):
        return QoSProfile(depth=_DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT, durability=DurabilityPolicy.VOLATILE)
    if t.qos == C.QosClass.LATCHED:
        # the same queue as every other topic: a latched topic can be a stream too (/heading_ref
        # at 50 Hz), and the first message's callback registers the topic (metadata.yaml written
        # and fsync'ed: 0.7 s seen under load), during which a depth of 10 overflowed and lost 34
        return QoSProfile(depth=_DEPTH, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    return QoSProfile(depth=_DEPTH, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def to_rosbags_qos(q: QoSProfile):
    """An rclpy QoSProfile as the rosbags Qos that rosbag2 writes into the metadata."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                    QosTime)

    def dur(d) -> QosTime:
        ns = d.nanoseconds
        return QosTime(*divmod(ns, NS_PER_S))

    return Qos(QosHistory(int(q.history)), int(q.depth), QosReliability(int(q.reliability)),
               QosDurability(int(q.durability)), dur(q.deadline), dur(q.lifespan),
               QosLiveliness(int(q.liveliness)), dur(q.liveliness_lease_duration),
               bool(q.avoid_ros_namespace_conventions))


class RecorderNode(Node):
    def __init__(self, topics: list[str] | None = None, output: str | None = None, *,
                 record_all: bool | None = None, regex: str | None = None, exclude: str | None = None) -> None:
        super().__init__("recorder")
        p = declare_all(self, PARAMS)
        self.topics, self.all, self.regex, self.exclude = selection(
            topics if topics is not None else list(p["topics"]),
            p["all"] if record_all is None else record_all,
            regex if regex is not None else p["regex"], exclude if exclude is not None else p["exclude"])
        out = output or p["output"]
        if not out:
            raise ValueError("recorder: parameter 'output' (bag directory) is required")
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self._take_node: Node | None = None
        # the bag (and its metadata.yaml) exists from the start, as with ros2 bag record
        self.writer: BagWriter | None = BagWriter(Path(out), flush_period_s=p["flush_period_s"],
                                                  max_bag_duration_s=p["max_bag_duration_s"],
                                                  max_bag_size_bytes=int(p["max_bag_size_bytes"]))
        self.writer.__enter__()
        try:
            self._start(p, out)
        except BaseException:
            self.close()  # a finalised bag whatever happens while starting
            raise

    def _start(self, p: dict, out: str) -> None:
        self._subs: dict[str, tuple] = {}  # name -> (subscription, qos, type)
        self._pub_counts: dict[str, int] = {}  # publishers per topic at the last look (_discover)
        self._looks = 0
        self._registered: set[str] = set()
        self._warned: set[str] = set()
        if p["take_period_s"] > 0:  # polled subscriptions (decision in the module docstring), before any
            self._take_node = take_node(self)
            self._clock_handle = self.get_clock().handle
            self.create_timer(p["take_period_s"], self._take_all, clock=Clock(clock_type=ClockType.STEADY_TIME))
        # contract topics asked for (or all of them under `all`) are subscribed at once (first messages)
        early = [t.name for t in C.ALL_TOPICS] if self.all else [t for t in self.topics if t in C.BY_NAME]
        for name in early:
            if self._wanted(name):
                self._subscribe(name, C.BY_NAME[name].type, _contract_qos(name))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._ready_topics = [t if t.startswith("/") else "/" + t for t in p["ready_topics"] if t]
        self._ready_since: float | None = None
        self._ready_published = -float("inf")
        self._ready_t0 = time.monotonic()
        self._ready_warned = False
        from std_msgs.msg import String
        self._ready_pub = self.create_publisher(String, f"~/{READY_NAME}", 1)
        self._ready_msg = String()
        self.create_timer(READY_CHECK_S, self._report_ready, clock=steady)
        self.create_timer(p["discovery_period_s"], self._discover, clock=steady)
        if p["flush_period_s"] > 0:
            self.create_timer(p["flush_period_s"], self._flush, clock=steady)
        what = (["every topic"] if self.all else []) + self.topics + (
            [f"/{self.regex.pattern}/"] if self.regex else [])
        self.get_logger().info(f"recording {', '.join(what)}"
                               + (f" except /{self.exclude.pattern}/" if self.exclude else "") + f" into {out}")
        self._discover()

    def _report_ready(self) -> None:
        """Publish ``~/_ready`` once the first message of every ``ready_topics`` entry is in the
        bag (and from then on, every READY_PERIOD_S: a stream the orchestrator's monitor
        catches whenever it matches, like any other node's ready topic)."""
        if self._ready_since is None:
            with self._lock:
                missing = [t for t in self._ready_topics if self.counts.get(t, 0) == 0]
            if missing:
                if not self._ready_warned and time.monotonic() - self._ready_t0 > 10.0:
                    self._ready_warned = True  # said once: what readiness still waits for
                    self.get_logger().warn(f"not ready after 10 s: no message yet on {', '.join(missing)}")
                return
            self._ready_since = time.monotonic()
            what = ", ".join(self._ready_topics) or "no ready topic"
            self._ready_msg.data = f"recording; first message of {what} in the bag"
            self.get_logger().info(f"ready after {self._ready_since - self._ready_t0:.2f} s: {self._ready_msg.data}")
        now = time.monotonic()
        if now - self._ready_published >= READY_PERIOD_S - 1e-3:
            self._ready_published = now
            self._ready_pub.publish(self._ready_msg)

    def _wanted(self, name: str) -> bool:
        return selects(name, self.topics, self.all, self.regex, self.exclude)

    def _subscribe(self, name: str, type_name: str, qos: QoSProfile) -> None:
        try:
            cls = msg_class(type_name)
        except (ImportError, AttributeError, ValueError):
            if name not in self._warned:
                self.get_logger().warn(f"{name}: type {type_name} cannot be imported here: not recorded")
                self._warned.add(name)
            return
        self.counts.setdefault(name, 0)
        owner = self._take_node or self
        old = self._subs.pop(name, None)
        if old is not None:
            if self._take_node is not None:
                with self._lock:
                    self._take(name, old[0], old[2])  # what the old subscription still holds
            owner.destroy_subscription(old[0])

        def cb(raw: bytes, _name=name, _type=type_name) -> None:
            with self._lock:
                self._write(_name, _type, self.get_clock().now().nanoseconds, raw)

        if self._take_node is not None:
            cb = never_called  # noqa: F811 (taken by _take_all)
        self._subs[name] = (owner.create_subscription(cls, name, cb, qos, raw=True), qos, type_name)

    def _write(self, name: str, type_name: str, t_ns: int, raw: bytes) -> None:
        """One received message into the bag (caller holds the lock)."""
        if self.writer is None:  # closed (or not open yet)
            return
        if name not in self._registered and not self._register(name, type_name):
            return
        self.writer.write_raw(name, t_ns, raw)
        self.counts[name] += 1
        if self.counts[name] == 1:
            # evidence of a matched subscription (rosbag2 only says "Subscribed to topic"):
            # under load a publisher matches a new subscription seconds after it exists
            self.get_logger().info(f"{name}: first message received")

    def _take(self, name: str, sub, type_name: str, t_ns: int | None = None) -> None:
        """Every message queued on ``sub``, stamped ``t_ns`` (default: the node clock now; caller
        holds the lock, executor thread)."""
        t_ns = self.get_clock().now().nanoseconds if t_ns is None else t_ns
        for raw in take_all(sub):
            self._write(name, type_name, t_ns, raw)

    def _take_all(self) -> None:
        t_ns = self._clock_handle.get_now().nanoseconds  # one stamp per take (Clock.now() builds a Time)
        with self._lock:
            for name, (sub, _qos, type_name) in self._subs.items():
                self._take(name, sub, type_name, t_ns)

    def _offered(self, name: str) -> list[QoSProfile]:
        return [i.qos_profile for i in self.get_publishers_info_by_topic(name)
                if i.node_name != self.get_name() or i.node_namespace != self.get_namespace()]

    def _register(self, name: str, type_name: str) -> bool:
        """Add the topic to the bag with its publishers' offered QoS (caller holds the lock)."""
        from mwcv_msgs_py.bag import BagError
        offered = [to_rosbags_qos(q) for q in self._offered(name)]
        try:
            self.writer.add_topic(name, type_name, offered_qos=offered or None,
                                  qos=C.BY_NAME[name].qos if name in C.BY_NAME else C.QosClass.RELIABLE)
        except (BagError, KeyError, ValueError) as exc:  # type unknown to the typestore
            if name not in self._warned:
                self.get_logger().warn(f"{name}: cannot be recorded ({type(exc).__name__}: {exc})")
                self._warned.add(name)
            return False
        self._registered.add(name)
        return True

    def _discover(self) -> None:
        """New topics and publishers (every ``discovery_period_s``). Decision (issue 18 aim 4,
        graph13): the publishers' QoS (``get_publishers_info_by_topic``: a Python object per
        endpoint with its profile) is asked only for a topic whose publisher count changed since
        the last look, and for all of them every ``FULL_DISCOVERY_EVERY`` looks (a publisher
        replaced by one with another profile between two looks); asked for all ~27 topics of the
        mission every 0.5 s it was 32 % of the recorder's main thread at 5x (graph12's profile),
        a count is one rcl call (the measurement: docs/orchestration.md, graph13)."""
        self._looks += 1
        full = self._looks % FULL_DISCOVERY_EVERY == 0
        for name, types in self.get_topic_names_and_types():
            if not types or not self._wanted(name):
                continue
            count = self.count_publishers(name)
            if not full and self._pub_counts.get(name) == count and (
                    name in self._warned or (name in self._subs and name in self._registered)):
                continue  # nothing new since the last look (a topic seen without publishers: looked at again)
            self._pub_counts[name] = count
            offered = self._offered(name)
            if not offered:
                continue
            need = adapted_qos(offered)
            cur = self._subs.get(name)
            if cur is None:
                if name in self._warned:
                    continue
                self._subscribe(name, types[0], need)
            elif _weaker(cur[1], need):
                self.get_logger().info(f"{name}: a publisher offers {need.reliability.name} "
                                       f"{need.durability.name}: subscription adapted")
                self._subscribe(name, cur[2], need)
            with self._lock:
                if name in self._subs and name not in self._registered and self.writer is not None:
                    self._register(name, self._subs[name][2])

    def _flush(self) -> None:
        with self._lock:
            if self.writer is not None:
                self.writer.flush()

    def close(self) -> None:
        if self._take_node is not None and self.writer is not None:
            try:
                self._take_all()  # what arrived since the last take
            except Exception:  # noqa: BLE001 (the context may be shutting down: the bag is closed anyway)
                pass
        with self._lock:
            if self.writer is not None:
                self.writer.close()
                total = sum(self.counts.values())
                print(f"recorder: bag closed, {total} messages: " +
                      ", ".join(f"{k} {v}" for k, v in self.counts.items() if v), file=sys.stderr, flush=True)
                self.writer = None
        if self._take_node is not None:
            self._take_node.destroy_node()
            self._take_node = None


def main(args=None) -> int:
    return run(RecorderNode, args)


def default_bag_name() -> str:
    """rosbag2's default bag name: rosbag2_YYYY_MM_DD-HH_MM_SS (local time)."""
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def record_cmd(ns: argparse.Namespace) -> int:
    """`mwcv record [TOPIC...] [-a] [-e REGEX] [--exclude REGEX] [-o BAG]`."""
    topics = list(ns.topics or [])
    if not topics and not ns.all and not ns.regex:
        print("error: give topics, -a (every topic) or -e REGEX, as `ros2 bag record` needs", file=sys.stderr)
        return 2
    out = Path(ns.out or default_bag_name())
    if out.exists():
        print(f"error: {out} exists; choose a new bag directory", file=sys.stderr)
        return 2
    ros_args = ["--ros-args"] + (["-p", "use_sim_time:=true"] if ns.use_sim_time else [])
    ros_args += ["-p", f"max_bag_duration_s:={float(ns.max_bag_duration)}",
                 "-p", f"max_bag_size_bytes:={int(ns.max_bag_size)}"]
    return run(lambda: RecorderNode(topics, str(out), record_all=ns.all, regex=ns.regex or "",
                                    exclude=ns.exclude or ""), [sys.argv[0], *ros_args])


def register_args(p: argparse.ArgumentParser) -> None:
    """The `mwcv record` options (rosbag2's names)."""
    p.add_argument("topics", nargs="*", help="topic names ('all' = -a)")
    p.add_argument("-a", "--all", action="store_true", help="every topic discovered on the graph")
    p.add_argument("-e", "--regex", default=None, help="also every topic matching this regex")
    p.add_argument("-x", "--exclude", "--exclude-regex", dest="exclude", default=None, help="leave out topics matching this regex")
    p.add_argument("-o", "--output", "--out", dest="out", default=None,
                   help="bag directory to create (default rosbag2_YYYY_MM_DD-HH_MM_SS)")
    p.add_argument("-d", "--max-bag-duration", type=float, default=0.0, metavar="S",
                   help="split into a new storage file every S seconds (0: never)")
    p.add_argument("-b", "--max-bag-size", type=int, default=0, metavar="BYTES",
                   help="split into a new storage file at this size (0: never)")
    p.add_argument("--use-sim-time", action="store_true", help="stamp with /clock time")
