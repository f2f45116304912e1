"""A small rclpy node, in its own context and thread, that watches and talks to a running graph.

Used by the orchestrator (readiness, clock, progress) and by the pytest plugin
(:mod:`mwcv_bringup.testing`): collect messages on a topic, wait for one that satisfies a
predicate, measure a rate, publish, get and set parameters of a running node. Subscriptions
are created with a QoS that matches the contract's publishers (BEST_EFFORT for streams,
TRANSIENT_LOCAL for latched topics), so a probe never fails to match silently.
"""
from __future__ import annotations

import collections
import importlib
import itertools
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from mwcv_msgs_py.contract import BY_NAME, QosClass


def msg_class(type_name: str):
    """'sensor_msgs/msg/Imu' -> the rclpy message class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class _Msg:
    """One message of a :class:`TopicLog`: decoded (``msg``), or its CDR (``raw``) until it is
    first read, then decoded once (the same values a decoding subscription gives: both are
    rclpy's deserialisation of the same bytes)."""

    __slots__ = ("raw", "msg")

    def __init__(self, raw: bytes | None, msg: Any) -> None:
        self.raw = raw
        self.msg = msg

    def value(self, cls) -> Any:
        m = self.msg
        if m is None:
            raw = self.raw
            if raw is None:  # a counting log's None, or decoded meanwhile by another thread (msg set first)
                return self.msg
            from rclpy.serialization import deserialize_message
            m = self.msg = deserialize_message(raw, cls)
            self.raw = None
        return m


class _Items:
    """``TopicLog.items`` as it was, a sequence of (receive time, message), the lazy ones decoded
    as they are read (len, index, slice, iteration: what the tests use)."""

    def __init__(self, log: "TopicLog") -> None:
        self._log = log

    def _snapshot(self) -> list:
        with self._log.cond:
            return list(self._log._items)

    def __len__(self) -> int:
        return len(self._log._items)

    def __bool__(self) -> bool:
        return bool(self._log._items)

    def __getitem__(self, k):
        cls = self._log.lazy_type
        if isinstance(k, slice):
            return [(t, c.value(cls)) for t, c in self._snapshot()[k]]
        with self._log.cond:
            t, c = self._log._items[k]
        return t, c.value(cls)

    def __iter__(self):
        cls = self._log.lazy_type
        return iter([(t, c.value(cls)) for t, c in self._snapshot()])


@dataclass(eq=False)
class TopicLog:
    """Messages seen on one topic: (receive time on the probe's clock [s], message).

    A lazy log (``lazy_type`` set: ``Probe.watch(lazy=True)``) keeps each message's raw CDR and
    decodes it when it is first read (``messages``, ``stamped``, ``latest``, ``items``,
    :meth:`since`), once. Decision (issue 18, suite13): the probe is a thread of the test
    process, and decoding every message in its callback (an Odometry: ~100 us of the ~230 us a
    message cost; docs/testing.md) paid for messages nobody reads: those a deep best-effort log
    drops off its end (a 100 Hz stream keeps its last 2000), those of a test that reads stamps
    (:meth:`times`) or one message. Who reads gets the same objects (one decode per message,
    kept)."""

    name: str
    type: str
    keep: int
    decoded: bool = True
    lazy_type: Any = None  # lazy log: items hold raw CDR until read, decoded into this class
    qos: Any = None  # the subscription's QoSProfile when the caller chose it (watch(qos=...))
    count: int = 0
    _items: collections.deque = field(default_factory=collections.deque, repr=False)
    cond: threading.Condition = field(default_factory=threading.Condition, repr=False)
    # polled log (watch(polled=True)): what its subscription holds is taken by the reader when
    # it reads (refresh), not by an executor callback per message
    poll: Callable[[], None] | None = None

    @property
    def items(self) -> _Items:
        """(receive time, message) of what the log holds, oldest first (a view: slice or list it)."""
        return _Items(self)

    def refresh(self) -> None:
        """A polled log: take what its subscription holds now (a no-op for the others)."""
        if self.poll is not None:
            self.poll()

    def _append(self, t_s: float, m: _Msg) -> None:
        with self.cond:
            self.count += 1
            self._items.append((t_s, m))
            while len(self._items) > self.keep:
                self._items.popleft()
            self.cond.notify_all()

    def add(self, t_s: float, msg: Any) -> None:
        """A decoded message (or None: a counting log)."""
        self._append(t_s, _Msg(None, msg))

    def add_raw(self, t_s: float, raw: bytes) -> None:
        """A message as CDR (a lazy log): decoded when first read."""
        self._append(t_s, _Msg(raw, None))

    def _held(self) -> list:
        self.refresh()
        with self.cond:
            return list(self._items)

    def messages(self) -> list[Any]:
        cls = self.lazy_type
        return [c.value(cls) for _, c in self._held()]

    def stamped(self) -> list[tuple[float, Any]]:
        cls = self.lazy_type
        return [(t, c.value(cls)) for t, c in self._held()]

    def times(self) -> list[float]:
        """The receive times alone (nothing decoded)."""
        return [t for t, _ in self._held()]

    def since(self, seen: int) -> tuple[int, list]:
        """(count now, the messages that arrived after the ``seen``-th, oldest first, as far as
        the log still holds them), undecoded: :meth:`value` decodes one (a wait that stops at
        its first match decodes no further)."""
        self.refresh()
        with self.cond:
            total = self.count
            new = list(itertools.islice(reversed(self._items), max(0, min(total - seen, len(self._items)))))
        new.reverse()
        return total, [c for _, c in new]

    def value(self, m: _Msg) -> Any:
        """The message of one of :meth:`since`'s items."""
        return m.value(self.lazy_type)

    def latest(self) -> Any | None:
        self.refresh()
        with self.cond:
            c = self._items[-1][1] if self._items else None
        return None if c is None else c.value(self.lazy_type)


class Probe:
    """An rclpy node in a private context, spun by a background thread."""

    def __init__(self, domain_id: int, use_sim_time: bool = False, name: str = "mwcv_probe") -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        from mwcv_msgs_py.node_util import make_executor

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain_id,
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = Node(name, context=self.ctx, parameter_overrides=[Parameter("use_sim_time", value=use_sim_time)])
        # the nodes' executor (EventsExecutor unless $MWCV_EXECUTOR says otherwise, see
        # mwcv_msgs_py.node_util): the orchestrator's probe takes /clock and the progress topics
        # at the graph's rate. Issue 18, `python -m mwcv_bringup.bench.scale mission --rate 5
        # --window 25`, A B A B at load 11-23: the orchestrator's CPU per sim s 0.043 and 0.059
        # against 0.092 and 0.095 with SingleThreadedExecutor
        self.exec = make_executor(context=self.ctx)
        self.exec.add_node(self.node)
        self.use_sim_time = use_sim_time
        self.logs: dict[str, TopicLog] = {}
        self._subs: dict[str, Any] = {}
        self._take_node = None  # the polled logs' subscriptions' node (no executor spins it)
        self._pubs: dict[str, Any] = {}
        self._lock = threading.RLock()
        self._stop = False
        # sim time: the node's own clock, which its time source sets from every /clock message
        # (issue 18: a second /clock subscription of our own cost one more executor callback per
        # message, ~90 us of the orchestrator's CPU each at --rate 5)
        self._clock = self.node.get_clock()
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()

    # --------------------------------------------------------------- spinning / time
    def _spin(self) -> None:
        while not self._stop and self.ctx.ok():
            try:
                with self._lock:
                    self.exec.spin_once(timeout_sec=0.02)
            except Exception:
                if self._stop:
                    return
            time.sleep(0)  # let other threads take the lock

    @property
    def sim_ns(self) -> int | None:
        """Sim time [ns] of the last /clock message (None before the first; the plant's first is
        one tick after 0)."""
        if not self.use_sim_time:
            return None
        ns = self._clock.now().nanoseconds
        return ns if ns > 0 else None

    def now_s(self) -> float | None:
        """Sim time [s] from /clock under use_sim_time (None before the first), else wall time."""
        if self.use_sim_time:
            ns = self.sim_ns
            return None if ns is None else ns * 1e-9
        return time.time()

    def close(self) -> None:
        self._stop = True
        self._thread.join(timeout=2.0)
        try:
            self.exec.shutdown(timeout_sec=1.0)
            if self._take_node is not None:
                for log in self.logs.values():
                    log.poll = None
                self._take_node.destroy_node()
            self.node.destroy_node()
        finally:
            self.ctx.try_shutdown()

    # --------------------------------------------------------------- topics
    @staticmethod
    def _type_of(topic: str, type_name: str | None) -> str:
        if type_name:
            return type_name
        t = BY_NAME.get(topic)
        if t is None:
            raise ValueError(f"{topic} is not a contract topic: give its type, e.g. 'std_msgs/msg/String'")
        return t.type

    @staticmethod
    def _sub_qos(topic: str):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        t = BY_NAME.get(topic)
        latched = t is not None and t.qos == QosClass.LATCHED
        return QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE if latched else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def watch(self, topic: str, type_name: str | None = None, decode: bool = True, keep: int = 100_000,
              lazy: bool = False, qos=None, polled: bool = False) -> TopicLog:
        """Start collecting ``topic`` (idempotent). ``decode=False`` counts raw messages only;
        ``lazy=True`` keeps each message's raw CDR and decodes it when it is first read
        (:class:`TopicLog`: a 100 Hz topic watched for a 1 Hz progress line costs no
        deserialisation, a test's history costs only what it reads). ``qos``: the subscription's
        QoSProfile instead of :meth:`_sub_qos` (the test plugin's deep and RELIABLE watches); a
        watched topic asked for with another ``qos`` is subscribed again, its log (count,
        messages) kept, as is a counting or polled log asked for decoded messages by a caller
        that does not poll.

        ``polled=True``: no executor callback per message; the subscription (on a helper node no
        executor spins, :func:`mwcv_msgs_py.node_util.take_node`) keeps the last ``keep`` (at most
        1000: its QoS depth) and the log takes them when it is read (``latest``, ``messages``,
        ``stamped``, ``refresh``), stamped with the time of that read; ``count`` counts what was
        taken. Decision (issue 18 aim 4, graph12): the orchestrator's progress topics (the truth
        and the fused odometry at 100 Hz of sim time: 1000 callbacks per wall s at 5x) are read
        once a second; measured in docs/orchestration.md."""
        with self._lock:
            old = self.logs.get(topic)
            if old is not None:
                requalify = qos is not None and (old.qos is None or (old.qos.reliability, old.qos.depth)
                                                 != (qos.reliability, qos.depth))
                if requalify or (decode and (not old.decoded or (old.poll is not None and not polled))):
                    # upgrade a counting or polled subscription to a decoding one (or to the asked QoS)
                    self._unsubscribe(topic)
                else:
                    old.keep = max(old.keep, keep if decode else 1)
                    return old
            tname = self._type_of(topic, type_name)
            lazy = lazy and decode
            log = TopicLog(topic, tname, keep if decode else 1, decoded=decode,
                           lazy_type=msg_class(tname) if lazy else None, qos=qos)
            if old is not None:
                log.count = old.count
                if old.decoded and log.decoded:  # history kept (what the old log holds is read now)
                    log._items.extend((t, c if lazy else _Msg(None, c.value(old.lazy_type))) for t, c in old._held())
            self.logs[topic] = log

            if polled:
                from rclpy.qos import HistoryPolicy, QoSProfile

                from mwcv_msgs_py.node_util import never_called, take_all, take_node
                if self._take_node is None:
                    self._take_node = take_node(self.node)
                base = qos or self._sub_qos(topic)
                deep = QoSProfile(depth=max(1, min(log.keep, 1000)), history=HistoryPolicy.KEEP_LAST,
                                  reliability=base.reliability, durability=base.durability)
                sub = self._take_node.create_subscription(msg_class(tname), topic, never_called, deep,
                                                          raw=lazy or not decode)

                add = log.add_raw if lazy else log.add if decode else (lambda t, _m: log.add(t, None))

                def poll(_sub=sub) -> None:
                    got = take_all(_sub)
                    if got:
                        t = self._recv_time()
                        for m in got:
                            add(t, m)

                log.poll = poll
                self._subs[topic] = sub
                return log

            add = log.add_raw if lazy else log.add

            def cb(msg) -> None:
                add(self._recv_time(), msg if decode else None)

            self._subs[topic] = self.node.create_subscription(msg_class(tname), topic, cb, qos or self._sub_qos(topic),
                                                              raw=lazy or not decode)
            return log

    def _unsubscribe(self, topic: str) -> None:
        """Destroy ``topic``'s subscription (a polled log takes what it still holds first)."""
        sub = self._subs.pop(topic, None)
        log = self.logs.get(topic)
        if log is not None and log.poll is not None:
            log.refresh()
            log.poll = None
            self._take_node.destroy_subscription(sub)
        elif sub is not None:
            self.node.destroy_subscription(sub)

    def unwatch(self, topic: str) -> None:
        """Stop collecting ``topic`` (its log is dropped)."""
        with self._lock:
            self._unsubscribe(topic)
            self.logs.pop(topic, None)

    def _recv_time(self) -> float:
        t = self.now_s()
        return time.time() if t is None else t

    def publisher(self, topic: str, type_name: str | None = None):
        from mwcv_msgs_py.qos import profile
        with self._lock:
            if topic not in self._pubs:
                tname = self._type_of(topic, type_name)
                t = BY_NAME.get(topic)
                qos = profile(t) if t is not None else 10
                self._pubs[topic] = self.node.create_publisher(msg_class(tname), topic, qos)
            return self._pubs[topic]

    def publish(self, topic: str, msg: Any, type_name: str | None = None) -> None:
        self.publisher(topic, type_name or self._type_name_of_msg(msg)).publish(msg)

    @staticmethod
    def _type_name_of_msg(msg: Any) -> str:
        mod = type(msg).__module__.split(".")  # e.g. mwcv_msgs.msg._heading_reference
        return f"{mod[0]}/{mod[1]}/{type(msg).__name__}"

    def wait_subscribers(self, topic: str, n: int = 1, timeout_s: float = 10.0) -> bool:
        """Wait until ``topic`` (published by this probe) has ``n`` matched subscribers."""
        pub = self._pubs[topic]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pub.get_subscription_count() >= n:
                return True
            time.sleep(0.02)
        return False

    # --------------------------------------------------------------- parameters
    def _param_client(self, node: str):
        from rclpy.parameter_client import AsyncParameterClient
        return AsyncParameterClient(self.node, node)

    def _wait_future(self, fut, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while not fut.done():
            if time.monotonic() > deadline:
                raise TimeoutError("parameter service did not answer")
            time.sleep(0.01)
        return fut.result()

    def get_parameter(self, node: str, name: str, timeout_s: float = 5.0) -> Any:
        from rclpy.parameter import parameter_value_to_python
        client = self._param_client(node)
        if not client.wait_for_services(timeout_sec=timeout_s):
            raise TimeoutError(f"node {node}: parameter services not available after {timeout_s} s")
        res = self._wait_future(client.get_parameters([name]), timeout_s)
        if not res.values:
            raise KeyError(f"node {node} has no parameter '{name}'")
        return parameter_value_to_python(res.values[0])

    def set_parameter(self, node: str, name: str, value: Any, timeout_s: float = 5.0) -> tuple[bool, str]:
        """Set one parameter; returns (successful, reason) as the node answered."""
        from rclpy.parameter import Parameter
        client = self._param_client(node)
        if not client.wait_for_services(timeout_sec=timeout_s):
            raise TimeoutError(f"node {node}: parameter services not available after {timeout_s} s")
        res = self._wait_future(client.set_parameters([Parameter(name, value=value)]), timeout_s)
        r = res.results[0]
        return bool(r.successful), str(r.reason)
